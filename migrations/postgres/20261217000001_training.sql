-- The training service's state: data sets with their immutable revisions (the files
-- of each revision live in the artifact store, under the data set's name and the
-- revision's number) and training jobs, which outlive the process that runs them.
CREATE TABLE datasets (
    name TEXT PRIMARY KEY,
    latest_revision BIGINT NOT NULL,
    created_at_ms BIGINT NOT NULL
);

CREATE TABLE dataset_revisions (
    dataset TEXT NOT NULL REFERENCES datasets (name),
    revision BIGINT NOT NULL,
    change TEXT NOT NULL,
    has_annotation BIGINT NOT NULL,
    has_background BIGINT NOT NULL,
    has_facts BIGINT NOT NULL,
    unlabeled_images BIGINT NOT NULL,
    width BIGINT NOT NULL,
    height BIGINT NOT NULL,
    created_at_ms BIGINT NOT NULL,
    PRIMARY KEY (dataset, revision)
);

CREATE TABLE training_jobs (
    id TEXT PRIMARY KEY,
    -- a caller's key for one intended job; NULL when none was given
    idempotency_key TEXT UNIQUE,
    -- what was asked, as canonical JSON: a retry under the same key must match it
    request_json TEXT NOT NULL,
    dataset TEXT NOT NULL,
    revision BIGINT NOT NULL,
    model_name TEXT NOT NULL,
    state TEXT NOT NULL,
    progress_json TEXT NOT NULL,
    validation_json TEXT NOT NULL,
    error TEXT NOT NULL,
    model TEXT NOT NULL,
    attempts BIGINT NOT NULL,
    created_at_ms BIGINT NOT NULL,
    started_at_ms BIGINT,
    finished_at_ms BIGINT,
    FOREIGN KEY (dataset, revision) REFERENCES dataset_revisions (dataset, revision)
);

CREATE INDEX training_jobs_by_state ON training_jobs (state, created_at_ms);
