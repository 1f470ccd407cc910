-- The training service's state: data sets with their immutable revisions (the files
-- of each revision live in the artifact store, under the data set's name and the
-- revision's number) and training jobs, which outlive the process that runs them.
CREATE TABLE datasets (
    name TEXT PRIMARY KEY,
    latest_revision INTEGER NOT NULL,
    created_at_ms INTEGER NOT NULL
);

CREATE TABLE dataset_revisions (
    dataset TEXT NOT NULL REFERENCES datasets (name),
    revision INTEGER NOT NULL,
    change TEXT NOT NULL,
    has_annotation INTEGER NOT NULL,
    has_background INTEGER NOT NULL,
    has_facts INTEGER NOT NULL,
    unlabeled_images INTEGER NOT NULL,
    width INTEGER NOT NULL,
    height INTEGER NOT NULL,
    created_at_ms INTEGER NOT NULL,
    PRIMARY KEY (dataset, revision)
);

CREATE TABLE training_jobs (
    id TEXT PRIMARY KEY,
    -- a caller's key for one intended job; NULL when none was given
    idempotency_key TEXT UNIQUE,
    -- what was asked, as canonical JSON: a retry under the same key must match it
    request_json TEXT NOT NULL,
    dataset TEXT NOT NULL,
    revision INTEGER NOT NULL,
    model_name TEXT NOT NULL,
    state TEXT NOT NULL,
    progress_json TEXT NOT NULL,
    validation_json TEXT NOT NULL,
    error TEXT NOT NULL,
    model TEXT NOT NULL,
    attempts INTEGER NOT NULL,
    created_at_ms INTEGER NOT NULL,
    started_at_ms INTEGER,
    finished_at_ms INTEGER,
    FOREIGN KEY (dataset, revision) REFERENCES dataset_revisions (dataset, revision)
);

CREATE INDEX training_jobs_by_state ON training_jobs (state, created_at_ms);
