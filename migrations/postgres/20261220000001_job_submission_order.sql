-- Jobs run in the order they were submitted. created_at_ms alone cannot tell two
-- jobs submitted within one millisecond apart (the random id then decided which
-- ran first), so each job gets its place in the queue from a sequence. Rows that
-- exist already are numbered in created_at_ms order, and the sequence goes on
-- after them.
ALTER TABLE training_jobs ADD COLUMN submission BIGINT;
UPDATE training_jobs SET submission = ordered.n
FROM (SELECT id, row_number() OVER (ORDER BY created_at_ms, id) AS n FROM training_jobs) AS ordered
WHERE training_jobs.id = ordered.id;
CREATE SEQUENCE training_jobs_submission_seq OWNED BY training_jobs.submission;
SELECT setval('training_jobs_submission_seq', COALESCE((SELECT MAX(submission) FROM training_jobs), 0) + 1, false);
ALTER TABLE training_jobs ALTER COLUMN submission SET DEFAULT nextval('training_jobs_submission_seq');
ALTER TABLE training_jobs ALTER COLUMN submission SET NOT NULL;
CREATE INDEX training_jobs_by_submission ON training_jobs (state, submission);
