//! One suite, every backend: each test body is written once (`suite`) and run on
//! SQLite (a temporary file) and on Postgres (the machine's 127.0.0.1:5432, a fresh
//! database per test, dropped afterwards; `PR3_TEST_POSTGRES` overrides the server).

use pr3_store::{
    Database, DatasetContents, DatasetStore, JobState, JobStore, JobUpdate, Lineage, ModelRegistry, NewJob,
    NewModelVersion, NewRevision, StoreError,
};

fn sha(seed: u8) -> String {
    format!("{seed:02x}").repeat(32)
}

fn new_version(name: &str, seed: u8) -> NewModelVersion {
    NewModelVersion {
        name: name.into(),
        artifact_sha256: sha(seed),
        lineage: Lineage {
            object: "duck".into(),
            dataset_revision: format!("rev-{seed}"),
            config_json: r#"{"format":"pr3net/1"}"#.into(),
            metrics_json: "{}".into(),
            code_version: "0.1.0".into(),
            source: format!("/models/{seed}"),
        },
    }
}

mod suite {
    use super::*;

    pub async fn versions_count_from_one_and_registering_twice_adds_nothing(db: &Database) {
        let first = db.register(new_version("duck", 1)).await.unwrap();
        assert!(first.created);
        assert_eq!(first.version.version, 1);
        let again = db.register(new_version("duck", 1)).await.unwrap();
        assert!(!again.created, "the same artifact again is the same version");
        assert_eq!(again.version, first.version);
        assert_eq!(db.register(new_version("duck", 2)).await.unwrap().version.version, 2);
        assert_eq!(db.register(new_version("mug", 1)).await.unwrap().version.version, 1, "versions count per name");
        let got = db.get("duck", 2).await.unwrap();
        assert_eq!(got.lineage, new_version("duck", 2).lineage);
        assert_eq!(got.artifact_sha256, sha(2));
        let all: Vec<(String, u32)> = db.list(None).await.unwrap().into_iter().map(|v| (v.name, v.version)).collect();
        assert_eq!(all, [("duck".into(), 1), ("duck".into(), 2), ("mug".into(), 1)]);
        assert_eq!(db.list(Some("mug")).await.unwrap().len(), 1);
        assert!(db.list(Some("nothing")).await.unwrap().is_empty());
    }

    pub async fn a_deleted_version_is_gone_and_its_number_never_returns(db: &Database) {
        db.register(new_version("duck", 1)).await.unwrap();
        db.register(new_version("duck", 2)).await.unwrap();
        db.delete("duck", 2).await.unwrap();
        assert!(matches!(db.get("duck", 2).await, Err(StoreError::NotFound { .. })));
        assert!(matches!(db.delete("duck", 2).await, Err(StoreError::NotFound { .. })));
        assert_eq!(db.register(new_version("duck", 3)).await.unwrap().version.version, 3);
    }

    pub async fn aliases_move_between_versions_and_pin_what_they_point_at(db: &Database) {
        db.register(new_version("duck", 1)).await.unwrap();
        db.register(new_version("duck", 2)).await.unwrap();
        assert_eq!(db.set_alias("duck", "production", 1).await.unwrap().version, 1);
        assert_eq!(db.get_alias("duck", "production").await.unwrap().version, 1);
        db.set_alias("duck", "production", 2).await.unwrap();
        assert_eq!(db.get_alias("duck", "production").await.unwrap().version, 2, "moved");
        let refused = db.delete("duck", 2).await.unwrap_err();
        assert!(matches!(&refused, StoreError::FailedPrecondition(m) if m.contains("production")), "{refused}");
        assert!(matches!(db.set_alias("duck", "line-3", 9).await, Err(StoreError::NotFound { .. })));
        assert!(matches!(db.set_alias("duck", "42", 1).await, Err(StoreError::Invalid { field: "alias", .. })));
        db.set_alias("duck", "line-3", 1).await.unwrap();
        let aliases: Vec<String> = db.list_aliases(Some("duck")).await.unwrap().into_iter().map(|a| a.alias).collect();
        assert_eq!(aliases, ["line-3", "production"]);
        db.delete_alias("duck", "production").await.unwrap();
        assert!(matches!(db.get_alias("duck", "production").await, Err(StoreError::NotFound { .. })));
        db.delete("duck", 2).await.unwrap();
    }

    pub async fn bad_names_and_hashes_are_refused_with_the_field(db: &Database) {
        let mut bad = new_version("duck@2", 1);
        assert!(matches!(db.register(bad.clone()).await, Err(StoreError::Invalid { field: "name", .. })));
        bad.name = "duck".into();
        bad.artifact_sha256 = "not-a-hash".into();
        assert!(matches!(db.register(bad).await, Err(StoreError::Invalid { field: "artifact_sha256", .. })));
        assert!(db.list(None).await.unwrap().is_empty(), "nothing half-written");
    }

    pub async fn concurrent_registrations_get_distinct_versions(db: &Database) {
        let tasks: Vec<_> = (1..=6)
            .map(|seed| {
                let db = db.clone();
                tokio::spawn(async move { db.register(new_version("duck", seed)).await.unwrap().version.version })
            })
            .collect();
        let mut versions = Vec::new();
        for task in tasks {
            versions.push(task.await.unwrap());
        }
        versions.sort();
        assert_eq!(versions, [1, 2, 3, 4, 5, 6]);
    }

    fn change(dataset: &str, parent: u32, unlabeled: u32) -> NewRevision {
        let contents = DatasetContents { unlabeled_images: unlabeled, width: 896, height: 600, ..Default::default() };
        NewRevision { dataset: dataset.into(), parent, change: format!("{unlabeled} unlabeled"), contents }
    }

    pub async fn dataset_revisions_count_up_and_a_stale_change_is_refused(db: &Database) {
        let first = db.create_dataset("duck").await.unwrap();
        assert_eq!((first.revision, first.contents.missing().len()), (1, 4));
        assert!(matches!(db.create_dataset("duck").await, Err(StoreError::AlreadyExists { .. })));
        assert!(matches!(db.create_dataset("duck@1").await, Err(StoreError::Invalid { field: "name", .. })));
        let second = db.add_revision(change("duck", 1, 10)).await.unwrap();
        assert_eq!((second.revision, second.contents.unlabeled_images), (2, 10));
        // A change made on revision 1 after revision 2 landed would drop revision 2's.
        let stale = db.add_revision(change("duck", 1, 20)).await.unwrap_err();
        assert!(matches!(&stale, StoreError::Conflict(m) if m.contains("now at revision 2")), "{stale}");
        assert_eq!(db.revision("duck", None).await.unwrap(), second);
        assert_eq!(db.revision("duck", Some(1)).await.unwrap(), first);
        assert!(matches!(db.revision("duck", Some(3)).await, Err(StoreError::NotFound { .. })));
        assert!(matches!(db.revision("mug", None).await, Err(StoreError::NotFound { .. })));
        db.create_dataset("mug").await.unwrap();
        let latest: Vec<(String, u32)> =
            db.list_datasets().await.unwrap().into_iter().map(|r| (r.dataset, r.revision)).collect();
        assert_eq!(latest, [("duck".into(), 2), ("mug".into(), 1)]);
    }

    fn job(dataset: &str, key: Option<&str>, request: &str) -> NewJob {
        NewJob {
            idempotency_key: key.map(String::from),
            request_json: request.into(),
            dataset: dataset.into(),
            revision: 1,
            model_name: dataset.into(),
        }
    }

    pub async fn a_key_submits_one_job_and_jobs_run_oldest_first(db: &Database) {
        db.create_dataset("duck").await.unwrap();
        let first = db.submit(job("duck", Some("k-1"), r#"{"seed":1}"#)).await.unwrap();
        assert!(first.created && first.job.state == JobState::Queued && first.job.id.starts_with("job-"));
        let again = db.submit(job("duck", Some("k-1"), r#"{"seed":1}"#)).await.unwrap();
        assert_eq!((again.created, &again.job), (false, &first.job), "a retry returns the first job");
        let other = db.submit(job("duck", Some("k-1"), r#"{"seed":2}"#)).await.unwrap_err();
        assert!(matches!(&other, StoreError::AlreadyExists { detail, .. } if detail.contains(&first.job.id)), "{other}");
        let second = db.submit(job("duck", None, "{}")).await.unwrap().job;
        let claimed = db.claim_next().await.unwrap().unwrap();
        assert_eq!((claimed.id.as_str(), claimed.state, claimed.attempts), (first.job.id.as_str(), JobState::Running, 1));
        assert!(claimed.started_at_ms.is_some());
        assert_eq!(db.claim_next().await.unwrap().unwrap().id, second.id);
        assert!(db.claim_next().await.unwrap().is_none());
        db.save_progress(&second.id, r#"{"epoch":1}"#).await.unwrap();
        let done = JobUpdate { model: Some("duck@1".into()), ..JobUpdate::default() };
        let ended = db.transition(&second.id, &[JobState::Running], JobState::Succeeded, done).await.unwrap();
        assert_eq!((ended.model.as_str(), ended.progress_json.as_str()), ("duck@1", r#"{"epoch":1}"#));
        assert!(ended.finished_at_ms.is_some());
        let refused = db.transition(&second.id, &[JobState::Running], JobState::Failed, JobUpdate::default());
        assert!(matches!(refused.await, Err(StoreError::FailedPrecondition(m)) if m.contains("SUCCEEDED")));
        let listed: Vec<String> = db.list_jobs(Some("duck")).await.unwrap().into_iter().map(|j| j.id).collect();
        assert_eq!(listed.len(), 2);
        assert!(matches!(db.job("job-0000").await, Err(StoreError::NotFound { .. })));
    }

    pub async fn a_restart_finds_its_running_jobs_interrupted(db: &Database) {
        db.create_dataset("duck").await.unwrap();
        let running = db.submit(job("duck", None, "{}")).await.unwrap().job;
        let queued = db.submit(job("duck", None, "{}")).await.unwrap().job;
        db.claim_next().await.unwrap();
        assert_eq!(db.interrupt_running("the process died").await.unwrap(), [running.id.clone()]);
        let interrupted = db.job(&running.id).await.unwrap();
        assert_eq!((interrupted.state, interrupted.error.as_str()), (JobState::Interrupted, "the process died"));
        assert_eq!(db.job(&queued.id).await.unwrap().state, JobState::Queued, "a queued job just waits");
        let resumed = db.transition(&running.id, &[JobState::Interrupted], JobState::Queued, JobUpdate::default());
        assert_eq!(resumed.await.unwrap().state, JobState::Queued);
        assert_eq!(db.claim_next().await.unwrap().unwrap().attempts, 2, "the resumed job is the older one");
    }

    pub async fn concurrent_claims_take_each_job_once(db: &Database) {
        db.create_dataset("duck").await.unwrap();
        for _ in 0..6 {
            db.submit(job("duck", None, "{}")).await.unwrap();
        }
        let tasks: Vec<_> = (0..6)
            .map(|_| {
                let db = db.clone();
                tokio::spawn(async move {
                    let mut mine = Vec::new();
                    while let Some(job) = db.claim_next().await.unwrap() {
                        mine.push(job.id);
                    }
                    mine
                })
            })
            .collect();
        let mut claimed = Vec::new();
        for task in tasks {
            claimed.extend(task.await.unwrap());
        }
        let distinct: std::collections::BTreeSet<_> = claimed.iter().collect();
        assert_eq!((claimed.len(), distinct.len()), (6, 6), "{claimed:?}");
    }
}

/// A database for one test and what must outlive it.
struct Fixture {
    db: Database,
    cleanup: Option<Box<dyn FnOnce() + Send>>,
    _dir: Option<tempfile::TempDir>,
}

impl Drop for Fixture {
    fn drop(&mut self) {
        if let Some(cleanup) = self.cleanup.take() {
            cleanup();
        }
    }
}

async fn sqlite() -> Fixture {
    let dir = tempfile::tempdir().unwrap();
    let url = format!("sqlite:{}", dir.path().join("registry.db").display());
    let db = Database::connect(&url).await.unwrap();
    // Migrations are idempotent: a second start on the same file is fine.
    Database::connect(&url).await.unwrap().close().await;
    Fixture { db, cleanup: None, _dir: Some(dir) }
}

async fn postgres() -> Fixture {
    use sqlx::Connection;
    let server = std::env::var("PR3_TEST_POSTGRES").unwrap_or_else(|_| "postgres://postgres@127.0.0.1:5432".into());
    let admin_url = format!("{server}/postgres");
    let name = format!(
        "pr3_test_{}_{}",
        std::process::id(),
        std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).unwrap().as_nanos()
    );
    let mut admin = sqlx::PgConnection::connect(&admin_url)
        .await
        .unwrap_or_else(|e| panic!("Postgres at {admin_url} is needed for these tests ({e})"));
    sqlx::query(&format!("CREATE DATABASE {name}")).execute(&mut admin).await.unwrap();
    admin.close().await.unwrap();
    let url = format!("{server}/{name}");
    let db = Database::connect(&url).await.unwrap();
    Database::connect(&url).await.unwrap().close().await;
    let cleanup_db = db.clone();
    let cleanup = Box::new(move || {
        // Drop runs outside async; a thread of its own with its own runtime drops
        // the database.
        std::thread::spawn(move || {
            let runtime = tokio::runtime::Builder::new_current_thread().enable_all().build().unwrap();
            runtime.block_on(async move {
                cleanup_db.close().await;
                if let Ok(mut admin) = sqlx::PgConnection::connect(&admin_url).await {
                    let _ =
                        sqlx::query(&format!("DROP DATABASE IF EXISTS {name} WITH (FORCE)")).execute(&mut admin).await;
                }
            })
        })
        .join()
        .unwrap();
    });
    Fixture { db, cleanup: Some(cleanup), _dir: None }
}

macro_rules! backend_suite {
    ($backend:ident: $($test:ident),* $(,)?) => {
        mod $backend {
            $(
                #[tokio::test(flavor = "multi_thread", worker_threads = 2)]
                async fn $test() {
                    let fixture = super::$backend().await;
                    super::suite::$test(&fixture.db).await;
                }
            )*
        }
    };
}

macro_rules! every_backend {
    ($($test:ident),* $(,)?) => {
        backend_suite!(sqlite: $($test),*);
        backend_suite!(postgres: $($test),*);
    };
}

every_backend!(
    versions_count_from_one_and_registering_twice_adds_nothing,
    a_deleted_version_is_gone_and_its_number_never_returns,
    aliases_move_between_versions_and_pin_what_they_point_at,
    bad_names_and_hashes_are_refused_with_the_field,
    concurrent_registrations_get_distinct_versions,
    dataset_revisions_count_up_and_a_stale_change_is_refused,
    a_key_submits_one_job_and_jobs_run_oldest_first,
    a_restart_finds_its_running_jobs_interrupted,
    concurrent_claims_take_each_job_once,
);
