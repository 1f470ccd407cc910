-- The teach store: recipes per object type with their immutable revisions. A
-- revision's content (calibration, P0, model, acceptance, reference pose, taught
-- viewpoints) is one JSON document: it is read and written whole, never queried by
-- field. Images are named by content hash (the artifact store's blobs), never stored
-- here.
CREATE TABLE recipes (
    name TEXT PRIMARY KEY,
    latest_revision BIGINT NOT NULL,
    created_at_ms BIGINT NOT NULL
);

CREATE TABLE recipe_revisions (
    recipe TEXT NOT NULL REFERENCES recipes (name),
    revision BIGINT NOT NULL,
    change TEXT NOT NULL,
    content_json TEXT NOT NULL,
    created_at_ms BIGINT NOT NULL,
    PRIMARY KEY (recipe, revision)
);
