//! [`JobStore`] on a [`Database`]: the same statements on Postgres and SQLite.

use crate::jobs::{parse_state, JobRecord, JobState, JobStore, JobUpdate, NewJob, Submitted};
use crate::sql_registry::now_ms;
use crate::{Database, StoreError};
use sqlx::any::AnyRow;
use sqlx::Row;

const COLUMNS: &str = "id, idempotency_key, request_json, dataset, revision, model_name, state, progress_json, \
                       validation_json, error, model, attempts, created_at_ms, started_at_ms, finished_at_ms";

fn job_from_row(row: &AnyRow) -> Result<JobRecord, StoreError> {
    let sql_error = |e| StoreError::from_sqlx("reading a training job", e);
    let get_i64 = |column: &str| row.try_get::<i64, _>(column).map_err(sql_error);
    let get_text = |column: &str| row.try_get::<String, _>(column).map_err(sql_error);
    Ok(JobRecord {
        id: get_text("id")?,
        idempotency_key: row.try_get("idempotency_key").map_err(sql_error)?,
        request_json: get_text("request_json")?,
        dataset: get_text("dataset")?,
        revision: get_i64("revision")? as u32,
        model_name: get_text("model_name")?,
        state: parse_state(&get_text("state")?)?,
        progress_json: get_text("progress_json")?,
        validation_json: get_text("validation_json")?,
        error: get_text("error")?,
        model: get_text("model")?,
        attempts: get_i64("attempts")? as u32,
        created_at_ms: get_i64("created_at_ms")?,
        started_at_ms: row.try_get("started_at_ms").map_err(sql_error)?,
        finished_at_ms: row.try_get("finished_at_ms").map_err(sql_error)?,
    })
}

fn job_not_found(id: &str) -> StoreError {
    StoreError::NotFound { kind: "training job", name: id.into() }
}

/// "job-" and 16 random hex digits.
fn new_job_id() -> String {
    format!("job-{:016x}", rand::random::<u64>())
}

impl Database {
    async fn job_by_key(&self, key: &str) -> Result<Option<JobRecord>, StoreError> {
        let row = sqlx::query(&self.sql(&format!("SELECT {COLUMNS} FROM training_jobs WHERE idempotency_key = $1")))
            .bind(key)
            .fetch_optional(self.pool())
            .await
            .map_err(|e| StoreError::from_sqlx("reading a training job", e))?;
        row.as_ref().map(job_from_row).transpose()
    }

    fn same_request_or_conflict(job: JobRecord, new: &NewJob) -> Result<Submitted, StoreError> {
        if job.request_json != new.request_json {
            return Err(StoreError::AlreadyExists {
                kind: "idempotency key",
                name: new.idempotency_key.clone().unwrap_or_default(),
                detail: format!("it made {} with another request; use a new key for a new job", job.id),
            });
        }
        Ok(Submitted { job, created: false })
    }
}

#[async_trait::async_trait]
impl JobStore for Database {
    async fn submit(&self, new: NewJob) -> Result<Submitted, StoreError> {
        if let Some(key) = &new.idempotency_key {
            if let Some(job) = self.job_by_key(key).await? {
                return Self::same_request_or_conflict(job, &new);
            }
        }
        let id = new_job_id();
        let now = now_ms();
        let inserted = sqlx::query(&self.sql(&format!(
            "INSERT INTO training_jobs ({COLUMNS}) VALUES \
             ($1, $2, $3, $4, $5, $6, $7, '{{}}', '{{}}', '', '', 0, $8, NULL, NULL)"
        )))
        .bind(&id)
        .bind(&new.idempotency_key)
        .bind(&new.request_json)
        .bind(&new.dataset)
        .bind(new.revision as i64)
        .bind(&new.model_name)
        .bind(JobState::Queued.as_str())
        .bind(now)
        .execute(self.pool())
        .await;
        match inserted {
            Ok(_) => Ok(Submitted { job: self.job(&id).await?, created: true }),
            // A concurrent submit with the same key won the race: that is the job.
            Err(e) if StoreError::is_unique_violation(&e) && new.idempotency_key.is_some() => {
                let key = new.idempotency_key.as_deref().unwrap_or_default();
                let job = self.job_by_key(key).await?.ok_or_else(|| job_not_found(key))?;
                Self::same_request_or_conflict(job, &new)
            }
            Err(e) => Err(StoreError::from_sqlx("queueing a training job", e)),
        }
    }

    async fn job(&self, id: &str) -> Result<JobRecord, StoreError> {
        let row = sqlx::query(&self.sql(&format!("SELECT {COLUMNS} FROM training_jobs WHERE id = $1")))
            .bind(id)
            .fetch_optional(self.pool())
            .await
            .map_err(|e| StoreError::from_sqlx("reading a training job", e))?
            .ok_or_else(|| job_not_found(id))?;
        job_from_row(&row)
    }

    async fn list_jobs(&self, dataset: Option<&str>) -> Result<Vec<JobRecord>, StoreError> {
        let order = "ORDER BY submission DESC";
        let rows = match dataset {
            Some(d) => {
                sqlx::query(&self.sql(&format!("SELECT {COLUMNS} FROM training_jobs WHERE dataset = $1 {order}")))
                    .bind(d)
                    .fetch_all(self.pool())
                    .await
            }
            None => sqlx::query(&format!("SELECT {COLUMNS} FROM training_jobs {order}")).fetch_all(self.pool()).await,
        }
        .map_err(|e| StoreError::from_sqlx("listing training jobs", e))?;
        rows.iter().map(job_from_row).collect()
    }

    async fn claim_next(&self) -> Result<Option<JobRecord>, StoreError> {
        // One statement: the state check in the outer WHERE makes a second claimer
        // of the same row (Postgres re-checks it after the first commits) claim
        // nothing rather than the same job.
        let row = sqlx::query(&self.sql(&format!(
            "UPDATE training_jobs SET state = $1, attempts = attempts + 1, started_at_ms = $2, error = '' \
             WHERE state = $3 AND id = (SELECT id FROM training_jobs WHERE state = $3 \
             ORDER BY submission LIMIT 1) RETURNING {COLUMNS}"
        )))
        .bind(JobState::Running.as_str())
        .bind(now_ms())
        .bind(JobState::Queued.as_str())
        .fetch_optional(self.pool())
        .await
        .map_err(|e| StoreError::from_sqlx("claiming a training job", e))?;
        row.as_ref().map(job_from_row).transpose()
    }

    async fn transition(
        &self,
        id: &str,
        from: &[JobState],
        to: JobState,
        update: JobUpdate,
    ) -> Result<JobRecord, StoreError> {
        let states: Vec<String> = from.iter().map(|s| format!("'{}'", s.as_str())).collect();
        let finished = to.is_final().then(now_ms);
        let moved = sqlx::query(&self.sql(&format!(
            "UPDATE training_jobs SET state = $1, error = COALESCE($2, error), model = COALESCE($3, model), \
             progress_json = COALESCE($4, progress_json), validation_json = COALESCE($5, validation_json), \
             finished_at_ms = COALESCE($6, finished_at_ms) WHERE id = $7 AND state IN ({}) RETURNING {COLUMNS}",
            states.join(", ")
        )))
        .bind(to.as_str())
        .bind(update.error)
        .bind(update.model)
        .bind(update.progress_json)
        .bind(update.validation_json)
        .bind(finished)
        .bind(id)
        .fetch_optional(self.pool())
        .await
        .map_err(|e| StoreError::from_sqlx("changing a training job's state", e))?;
        match moved {
            Some(row) => job_from_row(&row),
            None => {
                let job = self.job(id).await?;
                let wanted: Vec<&str> = from.iter().map(|s| s.as_str()).collect();
                Err(StoreError::FailedPrecondition(format!(
                    "{id} is {}, not {}: it cannot become {}",
                    job.state.as_str(),
                    wanted.join(" or "),
                    to.as_str()
                )))
            }
        }
    }

    async fn save_progress(&self, id: &str, progress_json: &str) -> Result<(), StoreError> {
        sqlx::query(&self.sql("UPDATE training_jobs SET progress_json = $1 WHERE id = $2 AND state = $3"))
            .bind(progress_json)
            .bind(id)
            .bind(JobState::Running.as_str())
            .execute(self.pool())
            .await
            .map_err(|e| StoreError::from_sqlx("saving a training job's progress", e))?;
        Ok(())
    }

    async fn interrupt_running(&self, reason: &str) -> Result<Vec<String>, StoreError> {
        let rows =
            sqlx::query(&self.sql("UPDATE training_jobs SET state = $1, error = $2 WHERE state = $3 RETURNING id"))
                .bind(JobState::Interrupted.as_str())
                .bind(reason)
                .bind(JobState::Running.as_str())
                .fetch_all(self.pool())
                .await
                .map_err(|e| StoreError::from_sqlx("marking running jobs interrupted", e))?;
        rows.iter()
            .map(|row| row.try_get::<String, _>("id").map_err(|e| StoreError::from_sqlx("reading a job id", e)))
            .collect()
    }
}
