//! [`ModelRegistry`] on a [`Database`]: the same statements on Postgres and SQLite.

use crate::registry::{
    validate_alias, validate_name, Alias, Lineage, ModelRegistry, ModelVersion, NewModelVersion, Registered,
};
use crate::{Database, StoreError};
use sqlx::any::AnyRow;
use sqlx::Row;

const VERSION_COLUMNS: &str = "name, version, artifact_sha256, object, dataset_revision, config_json, \
                               metrics_json, code_version, source, created_at_ms";

pub(crate) fn now_ms() -> i64 {
    std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map_or(0, |d| d.as_millis() as i64)
}

fn version_from_row(row: &AnyRow) -> Result<ModelVersion, sqlx::Error> {
    Ok(ModelVersion {
        name: row.try_get("name")?,
        version: row.try_get::<i64, _>("version")? as u32,
        artifact_sha256: row.try_get("artifact_sha256")?,
        lineage: Lineage {
            object: row.try_get("object")?,
            dataset_revision: row.try_get("dataset_revision")?,
            config_json: row.try_get("config_json")?,
            metrics_json: row.try_get("metrics_json")?,
            code_version: row.try_get("code_version")?,
            source: row.try_get("source")?,
        },
        created_at_ms: row.try_get("created_at_ms")?,
    })
}

fn alias_from_row(row: &AnyRow) -> Result<Alias, sqlx::Error> {
    Ok(Alias {
        name: row.try_get("name")?,
        alias: row.try_get("alias")?,
        version: row.try_get::<i64, _>("version")? as u32,
        updated_at_ms: row.try_get("updated_at_ms")?,
    })
}

fn version_not_found(name: &str, version: u32) -> StoreError {
    StoreError::NotFound { kind: "model version", name: format!("{name}@{version}") }
}

#[async_trait::async_trait]
impl ModelRegistry for Database {
    async fn register(&self, new: NewModelVersion) -> Result<Registered, StoreError> {
        validate_name("name", &new.name)?;
        if new.artifact_sha256.len() != 64 || !new.artifact_sha256.bytes().all(|b| b.is_ascii_hexdigit()) {
            return Err(StoreError::Invalid {
                field: "artifact_sha256",
                reason: format!("{:?} is not a hex SHA-256 (64 hex digits)", new.artifact_sha256),
            });
        }
        // Two registrations racing for the same name both read the same next
        // version; the loser's insert violates the primary key and it tries again.
        for _attempt in 0..5 {
            let sql_error = |e| StoreError::from_sqlx("registering a model version", e);
            let mut tx = self.pool().begin().await.map_err(sql_error)?;
            let now = now_ms();
            // The first statement writes: on SQLite a transaction that reads first and
            // writes later fails at once ("database is locked") when another writer
            // got in between, while one that writes first waits its turn.
            sqlx::query(&self.sql(
                "INSERT INTO model_names (name, next_version, created_at_ms) VALUES ($1, 1, $2) \
                 ON CONFLICT (name) DO NOTHING",
            ))
            .bind(&new.name)
            .bind(now)
            .execute(&mut *tx)
            .await
            .map_err(sql_error)?;
            let existing = sqlx::query(&self.sql(&format!(
                "SELECT {VERSION_COLUMNS} FROM model_versions WHERE name = $1 AND artifact_sha256 = $2"
            )))
            .bind(&new.name)
            .bind(&new.artifact_sha256)
            .fetch_optional(&mut *tx)
            .await
            .map_err(sql_error)?;
            if let Some(row) = existing {
                return Ok(Registered { version: version_from_row(&row).map_err(sql_error)?, created: false });
            }
            let next: i64 = sqlx::query(&self.sql("SELECT next_version FROM model_names WHERE name = $1"))
                .bind(&new.name)
                .fetch_one(&mut *tx)
                .await
                .and_then(|row| row.try_get("next_version"))
                .map_err(sql_error)?;
            let lineage = &new.lineage;
            let inserted = sqlx::query(&self.sql(
                "INSERT INTO model_versions (name, version, artifact_sha256, object, dataset_revision, config_json, \
                 metrics_json, code_version, source, created_at_ms) VALUES ($1, $2, $3, $4, $5, $6, $7, $8, $9, $10)",
            ))
            .bind(&new.name)
            .bind(next)
            .bind(&new.artifact_sha256)
            .bind(&lineage.object)
            .bind(&lineage.dataset_revision)
            .bind(&lineage.config_json)
            .bind(&lineage.metrics_json)
            .bind(&lineage.code_version)
            .bind(&lineage.source)
            .bind(now)
            .execute(&mut *tx)
            .await;
            match inserted {
                Err(e) if StoreError::is_unique_violation(&e) => continue,
                other => other.map_err(sql_error)?,
            };
            sqlx::query(&self.sql("UPDATE model_names SET next_version = $1 WHERE name = $2"))
                .bind(next + 1)
                .bind(&new.name)
                .execute(&mut *tx)
                .await
                .map_err(sql_error)?;
            match tx.commit().await {
                Err(e) if StoreError::is_unique_violation(&e) => continue,
                other => other.map_err(sql_error)?,
            }
            let version = ModelVersion {
                name: new.name.clone(),
                version: next as u32,
                artifact_sha256: new.artifact_sha256.clone(),
                lineage: new.lineage.clone(),
                created_at_ms: now,
            };
            return Ok(Registered { version, created: true });
        }
        Err(StoreError::Unavailable(format!("registering {}: too many concurrent registrations", new.name)))
    }

    async fn get(&self, name: &str, version: u32) -> Result<ModelVersion, StoreError> {
        let sql_error = |e| StoreError::from_sqlx("reading a model version", e);
        let row = sqlx::query(
            &self.sql(&format!("SELECT {VERSION_COLUMNS} FROM model_versions WHERE name = $1 AND version = $2")),
        )
        .bind(name)
        .bind(version as i64)
        .fetch_optional(self.pool())
        .await
        .map_err(sql_error)?;
        let row = row.ok_or_else(|| version_not_found(name, version))?;
        version_from_row(&row).map_err(sql_error)
    }

    async fn list(&self, name: Option<&str>) -> Result<Vec<ModelVersion>, StoreError> {
        let sql_error = |e| StoreError::from_sqlx("listing model versions", e);
        let rows = match name {
            Some(name) => {
                let sql =
                    self.sql(&format!("SELECT {VERSION_COLUMNS} FROM model_versions WHERE name = $1 ORDER BY version"));
                sqlx::query(&sql).bind(name).fetch_all(self.pool()).await
            }
            None => {
                let sql = format!("SELECT {VERSION_COLUMNS} FROM model_versions ORDER BY name, version");
                sqlx::query(&sql).fetch_all(self.pool()).await
            }
        }
        .map_err(sql_error)?;
        rows.iter().map(|row| version_from_row(row).map_err(sql_error)).collect()
    }

    async fn delete(&self, name: &str, version: u32) -> Result<(), StoreError> {
        let sql_error = |e| StoreError::from_sqlx("deleting a model version", e);
        // One statement that writes, so SQLite needs no read-then-write transaction.
        let deleted = sqlx::query(&self.sql(
            "DELETE FROM model_versions WHERE name = $1 AND version = $2 \
             AND NOT EXISTS (SELECT 1 FROM model_aliases a WHERE a.name = $1 AND a.version = $2)",
        ))
        .bind(name)
        .bind(version as i64)
        .execute(self.pool())
        .await
        .map_err(sql_error)?;
        if deleted.rows_affected() == 1 {
            return Ok(());
        }
        let aliases = self.list_aliases(Some(name)).await?;
        let pointing: Vec<&str> = aliases.iter().filter(|a| a.version == version).map(|a| a.alias.as_str()).collect();
        if pointing.is_empty() {
            return Err(version_not_found(name, version));
        }
        Err(StoreError::FailedPrecondition(format!(
            "{name}@{version} is what alias {} points at: move or delete the alias first",
            pointing.join(", ")
        )))
    }

    async fn set_alias(&self, name: &str, alias: &str, version: u32) -> Result<Alias, StoreError> {
        validate_alias(alias)?;
        self.get(name, version).await?;
        let now = now_ms();
        sqlx::query(&self.sql(
            "INSERT INTO model_aliases (name, alias, version, updated_at_ms) VALUES ($1, $2, $3, $4) \
             ON CONFLICT (name, alias) DO UPDATE SET version = excluded.version, updated_at_ms = excluded.updated_at_ms",
        ))
        .bind(name)
        .bind(alias)
        .bind(version as i64)
        .bind(now)
        .execute(self.pool())
        .await
        .map_err(|e| StoreError::from_sqlx("setting an alias", e))?;
        Ok(Alias { name: name.into(), alias: alias.into(), version, updated_at_ms: now })
    }

    async fn get_alias(&self, name: &str, alias: &str) -> Result<Alias, StoreError> {
        let sql_error = |e| StoreError::from_sqlx("reading an alias", e);
        let row = sqlx::query(
            &self.sql("SELECT name, alias, version, updated_at_ms FROM model_aliases WHERE name = $1 AND alias = $2"),
        )
        .bind(name)
        .bind(alias)
        .fetch_optional(self.pool())
        .await
        .map_err(sql_error)?
        .ok_or_else(|| StoreError::NotFound { kind: "alias", name: format!("{name}@{alias}") })?;
        alias_from_row(&row).map_err(sql_error)
    }

    async fn list_aliases(&self, name: Option<&str>) -> Result<Vec<Alias>, StoreError> {
        let sql_error = |e| StoreError::from_sqlx("listing aliases", e);
        let rows = match name {
            Some(name) => {
                sqlx::query(&self.sql(
                    "SELECT name, alias, version, updated_at_ms FROM model_aliases WHERE name = $1 ORDER BY alias",
                ))
                .bind(name)
                .fetch_all(self.pool())
                .await
            }
            None => {
                sqlx::query("SELECT name, alias, version, updated_at_ms FROM model_aliases ORDER BY name, alias")
                    .fetch_all(self.pool())
                    .await
            }
        }
        .map_err(sql_error)?;
        rows.iter().map(|row| alias_from_row(row).map_err(sql_error)).collect()
    }

    async fn delete_alias(&self, name: &str, alias: &str) -> Result<(), StoreError> {
        let deleted = sqlx::query(&self.sql("DELETE FROM model_aliases WHERE name = $1 AND alias = $2"))
            .bind(name)
            .bind(alias)
            .execute(self.pool())
            .await
            .map_err(|e| StoreError::from_sqlx("deleting an alias", e))?;
        if deleted.rows_affected() == 0 {
            return Err(StoreError::NotFound { kind: "alias", name: format!("{name}@{alias}") });
        }
        Ok(())
    }
}
