-- The model registry: every name's versions (immutable once written), its aliases,
-- and the next version number, so that a deleted version's number is never reused.
CREATE TABLE model_names (
    name TEXT PRIMARY KEY,
    next_version INTEGER NOT NULL,
    created_at_ms INTEGER NOT NULL
);

CREATE TABLE model_versions (
    name TEXT NOT NULL REFERENCES model_names (name),
    version INTEGER NOT NULL,
    -- hex SHA-256 of the artifact (the model folder's weights file): its content id
    artifact_sha256 TEXT NOT NULL,
    object TEXT NOT NULL,
    dataset_revision TEXT NOT NULL,
    config_json TEXT NOT NULL,
    metrics_json TEXT NOT NULL,
    code_version TEXT NOT NULL,
    source TEXT NOT NULL,
    created_at_ms INTEGER NOT NULL,
    PRIMARY KEY (name, version),
    UNIQUE (name, artifact_sha256)
);

CREATE TABLE model_aliases (
    name TEXT NOT NULL,
    alias TEXT NOT NULL,
    version INTEGER NOT NULL,
    updated_at_ms INTEGER NOT NULL,
    PRIMARY KEY (name, alias),
    FOREIGN KEY (name, version) REFERENCES model_versions (name, version)
);
