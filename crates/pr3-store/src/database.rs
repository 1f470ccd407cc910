//! Connecting to the database a `--database` URL names, and migrating it.

use crate::StoreError;
use sqlx::any::AnyPoolOptions;
use sqlx::AnyPool;
use std::time::Duration;

/// Which database engine a [`Database`] talks to.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Backend {
    Postgres,
    Sqlite,
}

/// A migrated database: one code path over both backends (sqlx's `Any` driver),
/// each with its own migrations.
#[derive(Clone, Debug)]
pub struct Database {
    pool: AnyPool,
    backend: Backend,
}

impl Database {
    /// Connects to `url` (`sqlite:PATH`, created if missing, or `postgres://...`)
    /// and applies the migrations that backend has not seen yet.
    pub async fn connect(url: &str) -> Result<Self, StoreError> {
        sqlx::any::install_default_drivers();
        let (backend, url) = parse_url(url)?;
        // SQLite takes one writer at a time; a small pool keeps its lock waits short.
        let max_connections = match backend {
            Backend::Postgres => 8,
            Backend::Sqlite => 4,
        };
        let pool = AnyPoolOptions::new()
            .max_connections(max_connections)
            .acquire_timeout(Duration::from_secs(10))
            .connect(&url)
            .await
            .map_err(|e| StoreError::Unavailable(format!("cannot connect to {}: {e}", redacted(&url))))?;
        let migrator = match backend {
            Backend::Postgres => sqlx::migrate!("../../migrations/postgres"),
            Backend::Sqlite => sqlx::migrate!("../../migrations/sqlite"),
        };
        migrator.run(&pool).await.map_err(|e| StoreError::Internal {
            context: format!("migrating {}", redacted(&url)),
            source: Box::new(e),
        })?;
        Ok(Self { pool, backend })
    }

    /// The engine.
    pub fn backend(&self) -> Backend {
        self.backend
    }

    pub(crate) fn pool(&self) -> &AnyPool {
        &self.pool
    }

    /// `sql` written with Postgres's `$1` placeholders, in this backend's syntax
    /// (SQLite's numbered `?1`).
    pub(crate) fn sql(&self, sql: &str) -> String {
        match self.backend {
            Backend::Postgres => sql.to_owned(),
            Backend::Sqlite => sql.replace('$', "?"),
        }
    }

    /// The row of revision `revision` of `name` in `table` (whose rows are keyed by
    /// `key` and `revision`), or of its latest revision (`latest_revision` of the
    /// row `name` in `parents`) when `revision` is `None`.
    pub(crate) async fn revision_row(
        &self,
        columns: &str,
        table: &str,
        key: &str,
        parents: &str,
        name: &str,
        revision: Option<u32>,
    ) -> Result<Option<sqlx::any::AnyRow>, sqlx::Error> {
        match revision {
            Some(r) => {
                sqlx::query(&self.sql(&format!("SELECT {columns} FROM {table} WHERE {key} = $1 AND revision = $2")))
                    .bind(name)
                    .bind(r as i64)
                    .fetch_optional(self.pool())
                    .await
            }
            None => {
                sqlx::query(&self.sql(&format!(
                    "SELECT {columns} FROM {table} WHERE {key} = $1 \
                     AND revision = (SELECT latest_revision FROM {parents} WHERE name = $1)"
                )))
                .bind(name)
                .fetch_optional(self.pool())
                .await
            }
        }
    }

    /// Creates the versioned thing `name` in `parents` at revision 1, inside `tx`;
    /// false when it exists already.
    pub(crate) async fn create_versioned(
        &self,
        tx: &mut sqlx::Transaction<'_, sqlx::Any>,
        parents: &str,
        name: &str,
        now_ms: i64,
    ) -> Result<bool, sqlx::Error> {
        let created = sqlx::query(&self.sql(&format!(
            "INSERT INTO {parents} (name, latest_revision, created_at_ms) VALUES ($1, 1, $2) \
             ON CONFLICT (name) DO NOTHING"
        )))
        .bind(name)
        .bind(now_ms)
        .execute(&mut **tx)
        .await?;
        Ok(created.rows_affected() == 1)
    }

    /// Moves `name`'s latest revision in `parents` from `expected` to the next,
    /// inside `tx`; false when the latest is no longer `expected`. It is the
    /// transaction's first statement (it writes, so SQLite takes its lock here): a
    /// change lands only on the revision it was made on.
    pub(crate) async fn advance_revision(
        &self,
        tx: &mut sqlx::Transaction<'_, sqlx::Any>,
        parents: &str,
        name: &str,
        expected: u32,
    ) -> Result<bool, sqlx::Error> {
        let moved = sqlx::query(&self.sql(&format!(
            "UPDATE {parents} SET latest_revision = latest_revision + 1 WHERE name = $1 AND latest_revision = $2"
        )))
        .bind(name)
        .bind(expected as i64)
        .execute(&mut **tx)
        .await?;
        Ok(moved.rows_affected() == 1)
    }

    /// Closes every connection (waits for those in use).
    pub async fn close(&self) {
        self.pool.close().await
    }
}

fn parse_url(url: &str) -> Result<(Backend, String), StoreError> {
    let invalid = |reason: String| StoreError::Invalid { field: "database", reason };
    if let Some(path) = url.strip_prefix("sqlite:") {
        let path = path.trim_start_matches("//");
        if path.is_empty() || path.contains('?') {
            return Err(invalid(format!("{url:?}: expected sqlite:PATH (a file, created when missing)")));
        }
        if let Some(parent) = std::path::Path::new(path).parent().filter(|p| !p.as_os_str().is_empty()) {
            std::fs::create_dir_all(parent).map_err(|e| invalid(format!("cannot create {}: {e}", parent.display())))?;
        }
        return Ok((Backend::Sqlite, format!("sqlite://{path}?mode=rwc")));
    }
    if url.starts_with("postgres://") || url.starts_with("postgresql://") {
        return Ok((Backend::Postgres, url.to_owned()));
    }
    Err(invalid(format!("{:?}: expected sqlite:PATH or postgres://USER@HOST:PORT/DATABASE", redacted(url))))
}

/// A URL with any password replaced, for messages and logs.
fn redacted(url: &str) -> String {
    match (url.find("://"), url.rfind('@')) {
        (Some(scheme), Some(at)) if at > scheme => {
            let credentials = &url[scheme + 3..at];
            match credentials.split_once(':') {
                Some((user, _)) => format!("{}{user}:***{}", &url[..scheme + 3], &url[at..]),
                None => url.to_owned(),
            }
        }
        _ => url.to_owned(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn urls_name_their_backend_or_the_mistake() {
        assert_eq!(parse_url("postgres://postgres@127.0.0.1:5432/x").unwrap().0, Backend::Postgres);
        let dir = tempfile::tempdir().unwrap();
        let file = dir.path().join("sub/registry.db");
        let (backend, url) = parse_url(&format!("sqlite:{}", file.display())).unwrap();
        assert_eq!(backend, Backend::Sqlite);
        assert!(url.ends_with("registry.db?mode=rwc") && file.parent().unwrap().is_dir(), "{url}");
        let error = parse_url("mysql://root@localhost/x").unwrap_err().to_string();
        assert!(error.starts_with("database: ") && error.contains("sqlite:PATH or postgres://"), "{error}");
        assert!(parse_url("sqlite:").is_err());
    }

    #[test]
    fn passwords_never_reach_a_message() {
        assert_eq!(redacted("postgres://pr3:s3cret@db:5432/pr3"), "postgres://pr3:***@db:5432/pr3");
        assert_eq!(redacted("postgres://pr3@db/pr3"), "postgres://pr3@db/pr3");
    }
}
