//! [`RunStore`] on a [`Database`]: the same statements on Postgres and SQLite.

use crate::registry::validate_name;
use crate::runs::{NewRun, RunRecord, RunState, RunStore};
use crate::sql_registry::now_ms;
use crate::{Database, StoreError};
use sqlx::any::AnyRow;
use sqlx::Row;

const COLUMNS: &str = "id, cell, recipe, revision, model_id, state, error, record_json, started_at_ms, finished_at_ms";

fn run_from_row(row: &AnyRow) -> Result<RunRecord, StoreError> {
    let sql_error = |e| StoreError::from_sqlx("reading an inspection run", e);
    let text = |column: &str| row.try_get::<String, _>(column).map_err(sql_error);
    Ok(RunRecord {
        id: text("id")?,
        cell: text("cell")?,
        recipe: text("recipe")?,
        revision: row.try_get::<i64, _>("revision").map_err(sql_error)? as u32,
        model_id: text("model_id")?,
        state: RunState::parse(&text("state")?)?,
        error: text("error")?,
        record_json: text("record_json")?,
        started_at_ms: row.try_get("started_at_ms").map_err(sql_error)?,
        finished_at_ms: row.try_get("finished_at_ms").map_err(sql_error)?,
    })
}

fn run_not_found(id: &str) -> StoreError {
    StoreError::NotFound { kind: "inspection run", name: id.into() }
}

impl Database {
    /// Why a write to a run that is no longer RUNNING was refused.
    async fn not_running(&self, id: &str, wanted: &str) -> StoreError {
        match self.run(id).await {
            Ok(run) => {
                StoreError::FailedPrecondition(format!("{id} has ended ({}): it cannot {wanted}", run.state.as_str()))
            }
            Err(e) => e,
        }
    }
}

#[async_trait::async_trait]
impl RunStore for Database {
    async fn start_run(&self, new: NewRun) -> Result<RunRecord, StoreError> {
        validate_name("cell", &new.cell)?;
        let id = format!("run-{:016x}", rand::random::<u64>());
        sqlx::query(&self.sql(&format!(
            "INSERT INTO inspection_runs ({COLUMNS}) VALUES ($1, $2, $3, $4, $5, $6, '', $7, $8, NULL)"
        )))
        .bind(&id)
        .bind(&new.cell)
        .bind(&new.recipe)
        .bind(new.revision as i64)
        .bind(&new.model_id)
        .bind(RunState::Running.as_str())
        .bind(&new.record_json)
        .bind(now_ms())
        .execute(self.pool())
        .await
        .map_err(|e| StoreError::from_sqlx("recording an inspection run", e))?;
        self.run(&id).await
    }

    async fn save_run(&self, id: &str, model_id: &str, record_json: &str) -> Result<(), StoreError> {
        let saved = sqlx::query(
            &self.sql("UPDATE inspection_runs SET model_id = $1, record_json = $2 WHERE id = $3 AND state = $4"),
        )
        .bind(model_id)
        .bind(record_json)
        .bind(id)
        .bind(RunState::Running.as_str())
        .execute(self.pool())
        .await
        .map_err(|e| StoreError::from_sqlx("saving an inspection run", e))?;
        if saved.rows_affected() == 0 {
            return Err(self.not_running(id, "change").await);
        }
        Ok(())
    }

    async fn finish_run(
        &self,
        id: &str,
        state: RunState,
        error: &str,
        record_json: &str,
    ) -> Result<RunRecord, StoreError> {
        if state == RunState::Running {
            return Err(StoreError::Invalid {
                field: "state",
                reason: "a run ends in a state other than RUNNING".into(),
            });
        }
        let row = sqlx::query(&self.sql(&format!(
            "UPDATE inspection_runs SET state = $1, error = $2, record_json = $3, finished_at_ms = $4 \
             WHERE id = $5 AND state = $6 RETURNING {COLUMNS}"
        )))
        .bind(state.as_str())
        .bind(error)
        .bind(record_json)
        .bind(now_ms())
        .bind(id)
        .bind(RunState::Running.as_str())
        .fetch_optional(self.pool())
        .await
        .map_err(|e| StoreError::from_sqlx("ending an inspection run", e))?;
        match row {
            Some(row) => run_from_row(&row),
            None => Err(self.not_running(id, &format!("become {}", state.as_str())).await),
        }
    }

    async fn run(&self, id: &str) -> Result<RunRecord, StoreError> {
        let row = sqlx::query(&self.sql(&format!("SELECT {COLUMNS} FROM inspection_runs WHERE id = $1")))
            .bind(id)
            .fetch_optional(self.pool())
            .await
            .map_err(|e| StoreError::from_sqlx("reading an inspection run", e))?
            .ok_or_else(|| run_not_found(id))?;
        run_from_row(&row)
    }

    async fn list_runs(&self, recipe: Option<&str>, limit: u32) -> Result<Vec<RunRecord>, StoreError> {
        let order = "ORDER BY started_at_ms DESC, id DESC";
        let rows = match recipe {
            Some(r) => {
                sqlx::query(
                    &self.sql(&format!("SELECT {COLUMNS} FROM inspection_runs WHERE recipe = $1 {order} LIMIT $2")),
                )
                .bind(r)
                .bind(limit as i64)
                .fetch_all(self.pool())
                .await
            }
            None => {
                sqlx::query(&self.sql(&format!("SELECT {COLUMNS} FROM inspection_runs {order} LIMIT $1")))
                    .bind(limit as i64)
                    .fetch_all(self.pool())
                    .await
            }
        }
        .map_err(|e| StoreError::from_sqlx("listing inspection runs", e))?;
        rows.iter().map(run_from_row).collect()
    }

    async fn interrupt_runs(&self, cell: &str, reason: &str) -> Result<Vec<String>, StoreError> {
        let rows = sqlx::query(&self.sql(
            "UPDATE inspection_runs SET state = $1, error = $2, finished_at_ms = $3 \
             WHERE cell = $4 AND state = $5 RETURNING id",
        ))
        .bind(RunState::Interrupted.as_str())
        .bind(reason)
        .bind(now_ms())
        .bind(cell)
        .bind(RunState::Running.as_str())
        .fetch_all(self.pool())
        .await
        .map_err(|e| StoreError::from_sqlx("marking running inspection runs interrupted", e))?;
        rows.iter()
            .map(|row| row.try_get::<String, _>("id").map_err(|e| StoreError::from_sqlx("reading a run id", e)))
            .collect()
    }
}
