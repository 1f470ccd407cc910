-- The motion orchestrators' audit records: one row per inspection run,
-- written when it starts and as it goes, never deleted. `cell` names the
-- orchestrator (one per robot cell) so that a restarted one marks only its own
-- runs INTERRUPTED. `record_json` is the run's whole story (measurement, plan,
-- each viewpoint's commanded and reached pose, image hashes, timings).
CREATE TABLE inspection_runs (
    id TEXT PRIMARY KEY,
    cell TEXT NOT NULL,
    recipe TEXT NOT NULL,
    revision BIGINT NOT NULL,
    model_id TEXT NOT NULL,
    state TEXT NOT NULL,
    error TEXT NOT NULL,
    record_json TEXT NOT NULL,
    started_at_ms BIGINT NOT NULL,
    finished_at_ms BIGINT
);

CREATE INDEX inspection_runs_by_recipe ON inspection_runs (recipe, started_at_ms);
CREATE INDEX inspection_runs_by_cell_state ON inspection_runs (cell, state);
