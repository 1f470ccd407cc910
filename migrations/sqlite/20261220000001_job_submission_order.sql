-- Jobs run in the order they were submitted. created_at_ms alone cannot tell two
-- jobs submitted within one millisecond apart (the random id then decided which
-- ran first), so each job gets its place in the queue: here the row's rowid,
-- which grows with every insert (jobs are never deleted).
ALTER TABLE training_jobs ADD COLUMN submission INTEGER;
UPDATE training_jobs SET submission = rowid;
CREATE TRIGGER training_jobs_submission AFTER INSERT ON training_jobs
BEGIN
    UPDATE training_jobs SET submission = NEW.rowid WHERE rowid = NEW.rowid;
END;
CREATE INDEX training_jobs_by_submission ON training_jobs (state, submission);
