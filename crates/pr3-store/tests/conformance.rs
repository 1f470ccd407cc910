//! One suite, every backend: each test body is written once (`suite`) and run on
//! SQLite (a temporary file) and on Postgres (the machine's 127.0.0.1:5432, a fresh
//! database per test, dropped afterwards; `PR3_TEST_POSTGRES` overrides the server).

use pr3_store::recipes::{CameraCalibration, PlacementWindow, ReferencePose, Viewpoint};
use pr3_store::testing::TestDatabase;
use pr3_store::{
    Database, DatasetContents, DatasetStore, JobState, JobStore, JobUpdate, Lineage, ModelRegistry, NewJob,
    NewModelVersion, NewRevision, NewRun, Recipe, RecipeStore, RunState, RunStore, StoreError,
};
use std::f64::consts::FRAC_PI_2;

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
    pub use super::recipe_suite::*;
    pub use super::run_suite::*;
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
        assert!(
            matches!(&other, StoreError::AlreadyExists { detail, .. } if detail.contains(&first.job.id)),
            "{other}"
        );
        let second = db.submit(job("duck", None, "{}")).await.unwrap().job;
        let claimed = db.claim_next().await.unwrap().unwrap();
        assert_eq!(
            (claimed.id.as_str(), claimed.state, claimed.attempts),
            (first.job.id.as_str(), JobState::Running, 1)
        );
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

    pub async fn jobs_submitted_within_one_millisecond_run_in_the_order_they_came(db: &Database) {
        db.create_dataset("duck").await.unwrap();
        // Back to back, many of them share a created_at_ms; their random ids must
        // not decide which runs first.
        let mut submitted = Vec::new();
        for n in 0..40 {
            submitted.push(db.submit(job("duck", None, &format!(r#"{{"seed":{n}}}"#))).await.unwrap().job);
        }
        let mut claimed = Vec::new();
        while let Some(next) = db.claim_next().await.unwrap() {
            claimed.push(next.id);
        }
        let ids: Vec<String> = submitted.iter().map(|j| j.id.clone()).collect();
        let shared = submitted.windows(2).filter(|w| w[0].created_at_ms == w[1].created_at_ms).count();
        assert_eq!(claimed, ids, "claimed in submission order ({shared} of 39 neighbours share a millisecond)");
        let listed: Vec<String> = db.list_jobs(Some("duck")).await.unwrap().into_iter().map(|j| j.id).collect();
        assert_eq!(listed, ids.into_iter().rev().collect::<Vec<_>>(), "listed newest first");
    }

    pub async fn a_restart_finds_its_running_jobs_interrupted(db: &Database) {
        db.create_dataset("duck").await.unwrap();
        let running = db.submit(job("duck", None, "{}")).await.unwrap().job;
        let queued = db.submit(job("duck", None, "{}")).await.unwrap().job;
        db.claim_next().await.unwrap();
        assert_eq!(db.interrupt_running("the process died").await.unwrap(), std::slice::from_ref(&running.id));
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

/// A recipe as teaching leaves it, with numbers whose decimal forms are awkward:
/// what is read back must be bit for bit what was written.
fn taught(viewpoints: usize) -> Recipe {
    let viewpoint = |i: usize| Viewpoint {
        name: format!("side-{i}"),
        tcp_pose: [0.1 + 0.2, -0.35 - i as f64 * 1e-3, 0.4, std::f64::consts::PI, 1e-300, -0.0],
        joints: [0.0, -FRAC_PI_2, 1.2, -1.1, -FRAC_PI_2, 0.3 * i as f64],
        speed: (i % 2 == 1).then_some(0.125),
        image_sha256: Some(sha(i as u8 + 10)),
    };
    Recipe {
        object: "duck".into(),
        model: "duck@production".into(),
        min_score: 0.6,
        window: Some(PlacementWindow { max_offset_m: 0.05, max_angle_deg: 180.0 }),
        calibration: Some(CameraCalibration {
            k: [2000.0 / 0.45, 1e-3, -2e-3, 2000.0 / 0.45],
            u0: 448.123456789,
            v0: 300.987654321,
            rms_residual_px: 0.0123,
            max_residual_px: 0.031,
            condition: 1.7,
            samples: 6,
            method: "arm moves around P0".into(),
            calibrated_at_ms: 1_781_000_000_000,
            camera_in_flange: Some([0.0, 0.0, 0.05, 0.0, 0.0, 0.0]),
        }),
        measurement: Some(Viewpoint { name: "P0".into(), ..viewpoint(0) }),
        reference: Some(ReferencePose {
            u: 410.25,
            v: 288.5,
            theta_deg: 33.3,
            score: 0.91,
            image_sha256: sha(9),
            model_id: "sha256:abc duck@3".into(),
            measured_at_ms: 1_781_000_000_500,
        }),
        viewpoints: (0..viewpoints).map(viewpoint).collect(),
    }
}

mod recipe_suite {
    use super::*;

    pub async fn recipe_revisions_count_up_and_a_stale_update_is_refused(db: &Database) {
        let empty = Recipe { object: "duck".into(), ..Recipe::default() };
        let first = db.create_recipe("duck-line-3", empty.clone(), "").await.unwrap();
        assert_eq!((first.revision, first.change.as_str(), first.recipe.missing().len()), (1, "created", 6));
        let again = db.create_recipe("duck-line-3", empty.clone(), "").await.unwrap_err();
        assert!(matches!(again, StoreError::AlreadyExists { kind: "recipe", .. }), "{again}");
        let second = db.update_recipe("duck-line-3", 1, taught(3), "taught 3 viewpoints").await.unwrap();
        assert_eq!((second.revision, second.recipe.missing().len()), (2, 0));
        // An update made on revision 1 after revision 2 landed would drop the viewpoints.
        let stale = db.update_recipe("duck-line-3", 1, taught(1), "one viewpoint").await.unwrap_err();
        assert!(matches!(&stale, StoreError::Conflict(m) if m.contains("at revision 2")), "{stale}");
        let latest = db.recipe("duck-line-3", None).await.unwrap();
        assert_eq!(latest, second);
        assert_eq!(latest.recipe, taught(3), "every number read back exactly");
        assert_eq!(latest.recipe.viewpoints[0].tcp_pose[5].to_bits(), (-0.0f64).to_bits());
        assert_eq!(db.recipe("duck-line-3", Some(1)).await.unwrap(), first);
        assert!(matches!(db.recipe("duck-line-3", Some(3)).await, Err(StoreError::NotFound { .. })));
        assert!(matches!(db.recipe("mug", None).await, Err(StoreError::NotFound { kind: "recipe", .. })));
        assert!(matches!(db.history("mug").await, Err(StoreError::NotFound { .. })));
        assert!(matches!(db.update_recipe("mug", 1, empty.clone(), "").await, Err(StoreError::NotFound { .. })));
        db.create_recipe("mug", Recipe { object: "mug".into(), ..Recipe::default() }, "").await.unwrap();
        let listed: Vec<(String, u32)> =
            db.list_recipes().await.unwrap().into_iter().map(|r| (r.name, r.revision)).collect();
        assert_eq!(listed, [("duck-line-3".into(), 2), ("mug".into(), 1)]);
        let history: Vec<(u32, String)> =
            db.history("duck-line-3").await.unwrap().into_iter().map(|r| (r.revision, r.change)).collect();
        assert_eq!(history, [(1, "created".into()), (2, "taught 3 viewpoints".into())]);
    }

    pub async fn a_rollback_is_a_new_revision_equal_to_an_old_one(db: &Database) {
        db.create_recipe("duck", taught(3), "taught").await.unwrap();
        db.update_recipe("duck", 1, taught(1), "re-taught with one viewpoint").await.unwrap();
        let stale = db.rollback_recipe("duck", 1, 1).await.unwrap_err();
        assert!(matches!(stale, StoreError::Conflict(_)), "a rollback also names the revision it is made on");
        let back = db.rollback_recipe("duck", 1, 2).await.unwrap();
        assert_eq!((back.revision, back.change.as_str()), (3, "rolled back to revision 1"));
        assert_eq!(back.recipe, taught(3));
        assert_eq!(db.history("duck").await.unwrap().len(), 3, "history is kept, never rewritten");
        assert!(matches!(db.rollback_recipe("duck", 7, 3).await, Err(StoreError::NotFound { .. })));
    }

    pub async fn a_bad_recipe_is_refused_with_its_field_path_and_nothing_is_written(db: &Database) {
        db.create_recipe("duck", taught(2), "").await.unwrap();
        let refused = |recipe: Recipe| async move { db.update_recipe("duck", 1, recipe, "").await.unwrap_err() };
        let path_of = |error: StoreError| match error {
            StoreError::InvalidPath { path, .. } => path,
            StoreError::Invalid { field, .. } => field.to_string(),
            other => panic!("not a validation error: {other}"),
        };
        let mut twin = taught(2);
        twin.viewpoints[1].name = "side-0".into();
        assert_eq!(path_of(refused(twin).await), "viewpoints[1].name");
        let mut nan = taught(2);
        nan.viewpoints[0].tcp_pose[2] = f64::NAN;
        assert_eq!(path_of(refused(nan).await), "viewpoints[0].tcp_pose");
        let mut singular = taught(2);
        singular.calibration.as_mut().unwrap().k = [1.0, 2.0, 2.0, 4.0];
        assert_eq!(path_of(refused(singular).await), "calibration.k");
        let mut slow = taught(2);
        slow.viewpoints[1].speed = Some(0.0);
        assert_eq!(path_of(refused(slow).await), "viewpoints[1].speed");
        let mut score = taught(2);
        score.min_score = 1.5;
        assert_eq!(path_of(refused(score).await), "min_score");
        let mut image = taught(2);
        image.reference.as_mut().unwrap().image_sha256 = "../../etc/passwd".into();
        assert_eq!(path_of(refused(image).await), "reference.image_sha256");
        let mut model = taught(2);
        model.model = "duck@".into();
        assert_eq!(path_of(refused(model).await), "model");
        let mut window = taught(2);
        window.window.as_mut().unwrap().max_angle_deg = 200.0;
        assert_eq!(path_of(refused(window).await), "window.max_angle_deg");
        assert_eq!(path_of(db.create_recipe("duck 2", taught(1), "").await.unwrap_err()), "name");
        let history = db.history("duck").await.unwrap();
        assert_eq!((history.len(), &history[0].recipe), (1, &taught(2)), "nothing half-written");
    }

    pub async fn concurrent_updates_on_one_revision_land_once(db: &Database) {
        db.create_recipe("duck", taught(1), "").await.unwrap();
        let tasks: Vec<_> = (2..=7)
            .map(|n| {
                let db = db.clone();
                tokio::spawn(async move { db.update_recipe("duck", 1, taught(n), &format!("{n} viewpoints")).await })
            })
            .collect();
        let mut landed = Vec::new();
        for task in tasks {
            match task.await.unwrap() {
                Ok(revision) => landed.push(revision),
                Err(StoreError::Conflict(_)) => {}
                Err(other) => panic!("{other}"),
            }
        }
        assert_eq!(landed.len(), 1, "exactly one of six updates on revision 1 lands");
        let latest = db.recipe("duck", None).await.unwrap();
        assert_eq!((latest.revision, &latest.recipe), (2, &landed[0].recipe));
    }
}

mod run_suite {
    use super::*;

    fn new_run(cell: &str, recipe: &str) -> NewRun {
        NewRun {
            cell: cell.into(),
            recipe: recipe.into(),
            revision: 3,
            model_id: String::new(),
            record_json: r#"{"phase":"started"}"#.into(),
        }
    }

    pub async fn a_run_is_recorded_as_it_goes_and_ends_once(db: &Database) {
        let run = db.start_run(new_run("cell-1", "duck")).await.unwrap();
        assert!(run.id.starts_with("run-") && run.state == RunState::Running && run.finished_at_ms.is_none());
        assert_eq!((run.revision, run.error.as_str()), (3, ""));
        db.save_run(&run.id, "sha256:ab duck@2", r#"{"phase":"measured"}"#).await.unwrap();
        let saved = db.run(&run.id).await.unwrap();
        assert_eq!(
            (saved.model_id.as_str(), saved.record_json.as_str()),
            ("sha256:ab duck@2", r#"{"phase":"measured"}"#)
        );
        let ended = db.finish_run(&run.id, RunState::Failed, "protective stop", r#"{"phase":"failed"}"#).await.unwrap();
        assert_eq!((ended.state, ended.error.as_str()), (RunState::Failed, "protective stop"));
        assert!(ended.finished_at_ms.is_some());
        // An ended run's record is final: neither a late save nor a second end lands.
        let late = db.save_run(&run.id, "x", "{}").await.unwrap_err();
        assert!(matches!(&late, StoreError::FailedPrecondition(m) if m.contains("FAILED")), "{late}");
        let twice = db.finish_run(&run.id, RunState::Succeeded, "", "{}").await.unwrap_err();
        assert!(matches!(twice, StoreError::FailedPrecondition(_)));
        assert_eq!(db.run(&run.id).await.unwrap(), ended);
        assert!(matches!(db.run("run-0").await, Err(StoreError::NotFound { .. })));
        assert!(matches!(
            db.start_run(new_run("cell 1", "duck")).await,
            Err(StoreError::Invalid { field: "cell", .. })
        ));
    }

    pub async fn runs_list_newest_first_by_recipe(db: &Database) {
        let mut ids = Vec::new();
        for recipe in ["duck", "mug", "duck", "duck"] {
            ids.push(db.start_run(new_run("cell-1", recipe)).await.unwrap().id);
            // Distinct start times, so that "newest" is well defined.
            tokio::time::sleep(std::time::Duration::from_millis(3)).await;
        }
        let listed: Vec<String> = db.list_runs(None, 50).await.unwrap().into_iter().map(|r| r.id).collect();
        assert_eq!(listed, [ids[3].clone(), ids[2].clone(), ids[1].clone(), ids[0].clone()]);
        let ducks: Vec<String> = db.list_runs(Some("duck"), 2).await.unwrap().into_iter().map(|r| r.id).collect();
        assert_eq!(ducks, [ids[3].clone(), ids[2].clone()]);
    }

    pub async fn a_restart_interrupts_only_its_own_cells_runs(db: &Database) {
        let mine = db.start_run(new_run("cell-1", "duck")).await.unwrap();
        let other = db.start_run(new_run("cell-2", "duck")).await.unwrap();
        let done = db.start_run(new_run("cell-1", "duck")).await.unwrap();
        db.finish_run(&done.id, RunState::Succeeded, "", "{}").await.unwrap();
        let interrupted = db.interrupt_runs("cell-1", "the orchestrator restarted").await.unwrap();
        assert_eq!(interrupted, std::slice::from_ref(&mine.id));
        let mine = db.run(&mine.id).await.unwrap();
        assert_eq!((mine.state, mine.error.as_str()), (RunState::Interrupted, "the orchestrator restarted"));
        assert_eq!(db.run(&other.id).await.unwrap().state, RunState::Running, "another cell's run goes on");
        assert_eq!(db.run(&done.id).await.unwrap().state, RunState::Succeeded);
    }
}

/// A migrated database for one test; the database itself goes when it drops.
struct Fixture {
    db: Database,
    _database: TestDatabase,
}

async fn fixture(database: TestDatabase) -> Fixture {
    let db = Database::connect(&database.url).await.unwrap();
    // Migrations are idempotent: a second start on the same database is fine.
    Database::connect(&database.url).await.unwrap().close().await;
    Fixture { db, _database: database }
}

async fn sqlite() -> Fixture {
    fixture(TestDatabase::sqlite()).await
}

async fn postgres() -> Fixture {
    fixture(TestDatabase::postgres().await).await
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
    jobs_submitted_within_one_millisecond_run_in_the_order_they_came,
    a_restart_finds_its_running_jobs_interrupted,
    concurrent_claims_take_each_job_once,
    recipe_revisions_count_up_and_a_stale_update_is_refused,
    a_rollback_is_a_new_revision_equal_to_an_old_one,
    a_bad_recipe_is_refused_with_its_field_path_and_nothing_is_written,
    concurrent_updates_on_one_revision_land_once,
    a_run_is_recorded_as_it_goes_and_ends_once,
    runs_list_newest_first_by_recipe,
    a_restart_interrupts_only_its_own_cells_runs,
);
