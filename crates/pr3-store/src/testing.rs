//! Databases for tests (feature `testing`): a fresh SQLite file or a fresh Postgres
//! database on the machine's server (127.0.0.1:5432, or `PR3_TEST_POSTGRES`),
//! removed when the value is dropped, so every test starts empty and leaves nothing.

use sqlx::Connection;

/// A database URL for one test.
pub struct TestDatabase {
    /// What `--database` or [`crate::Database::connect`] takes.
    pub url: String,
    drop_postgres: Option<(String, String)>,
    _dir: Option<tempfile::TempDir>,
}

impl TestDatabase {
    /// A SQLite file in a temporary folder (created on first connect).
    pub fn sqlite() -> Self {
        let dir = tempfile::tempdir().expect("a temporary folder");
        let url = format!("sqlite:{}", dir.path().join("pr3.db").display());
        Self { url, drop_postgres: None, _dir: Some(dir) }
    }

    /// A new, empty Postgres database, dropped (with its connections) afterwards.
    pub async fn postgres() -> Self {
        let server = std::env::var("PR3_TEST_POSTGRES").unwrap_or_else(|_| "postgres://postgres@127.0.0.1:5432".into());
        let admin_url = format!("{server}/postgres");
        // The process, a count within it (two tests of one process read the same
        // nanosecond often enough: CREATE DATABASE then fails on the name) and the
        // time (a process id comes back, and a killed run leaves its databases).
        static COUNT: std::sync::atomic::AtomicU64 = std::sync::atomic::AtomicU64::new(0);
        let name = format!(
            "pr3_test_{}_{}_{}",
            std::process::id(),
            COUNT.fetch_add(1, std::sync::atomic::Ordering::Relaxed),
            std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).unwrap().as_nanos()
        );
        let mut admin = sqlx::PgConnection::connect(&admin_url)
            .await
            .unwrap_or_else(|e| panic!("Postgres at {admin_url} is needed for these tests ({e})"));
        sqlx::query(&format!("CREATE DATABASE {name}")).execute(&mut admin).await.unwrap();
        admin.close().await.unwrap();
        Self { url: format!("{server}/{name}"), drop_postgres: Some((admin_url, name)), _dir: None }
    }
}

impl Drop for TestDatabase {
    fn drop(&mut self) {
        let Some((admin_url, name)) = self.drop_postgres.take() else { return };
        // Drop runs outside async, maybe inside a runtime: a thread of its own with
        // its own runtime drops the database (FORCE: a pool may still hold connections).
        std::thread::spawn(move || {
            let runtime = tokio::runtime::Builder::new_current_thread().enable_all().build().unwrap();
            runtime.block_on(async move {
                if let Ok(mut admin) = sqlx::PgConnection::connect(&admin_url).await {
                    let _ =
                        sqlx::query(&format!("DROP DATABASE IF EXISTS {name} WITH (FORCE)")).execute(&mut admin).await;
                }
            })
        })
        .join()
        .unwrap();
    }
}
