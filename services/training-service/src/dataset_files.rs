//! Data set revisions on disk: each change builds the next revision's folder in
//! the layout `pr3 train --data` reads (annotated/, background.png, dataset.json,
//! unlabeled/), starting from hard links to the previous revision's files, and
//! records it in the database only once the folder is complete. Revisions are
//! never written in place, so the links are safe and a job's data never changes
//! under it.

use crate::error::TrainingError;
use pr3_store::{ArtifactStore, Database, DatasetContents, DatasetRevision, DatasetStore, NewRevision, StoreError};
use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};

pub const IMAGE: &str = "annotated/image.png";
pub const MASK: &str = "annotated/mask.png";
pub const LABEL: &str = "annotated/label.json";
pub const BACKGROUND: &str = "background.png";
pub const FACTS: &str = "dataset.json";
pub const UNLABELED: &str = "unlabeled";

/// A change to apply to a staged copy of the latest revision: the folder, and the
/// latest revision's contents. Returns the words for the change.
pub type Edit = Box<dyn FnOnce(&Path, &DatasetContents) -> Result<String, TrainingError> + Send>;

/// Data set revisions: the database's record and the artifact store's files.
pub struct DatasetFiles {
    db: Database,
    artifacts: Arc<dyn ArtifactStore>,
    /// One change at a time per data set in this process, so that a staged folder
    /// never races another for the same revision number.
    locks: Mutex<HashMap<String, Arc<tokio::sync::Mutex<()>>>>,
}

impl DatasetFiles {
    pub fn new(db: Database, artifacts: Arc<dyn ArtifactStore>) -> Self {
        Self { db, artifacts, locks: Mutex::new(HashMap::new()) }
    }

    fn lock(&self, dataset: &str) -> Arc<tokio::sync::Mutex<()>> {
        let mut locks = self.locks.lock().expect("dataset locks");
        Arc::clone(locks.entry(dataset.to_owned()).or_default())
    }

    /// Creates `name` with its empty revision 1.
    pub async fn create(&self, name: &str) -> Result<DatasetRevision, TrainingError> {
        pr3_store::registry::validate_name("name", name)?;
        let lock = self.lock(name);
        let _held = lock.lock().await;
        match self.db.revision(name, None).await {
            Ok(_) => {
                return Err(StoreError::AlreadyExists {
                    kind: "data set",
                    name: name.into(),
                    detail: "change it with SetAnnotation, SetBackground, SetFacts or AddUnlabeledImages".into(),
                }
                .into())
            }
            Err(StoreError::NotFound { .. }) => {}
            Err(e) => return Err(e.into()),
        }
        let artifacts = Arc::clone(&self.artifacts);
        let dataset = name.to_owned();
        let folder = blocking("creating the data set folder", move || {
            // A folder without a database row is what a crash between the two left.
            if let Ok(orphan) = artifacts.dataset_folder(&dataset, 1) {
                artifacts.discard_dataset(&orphan)?;
            }
            let staged = artifacts.stage_dataset(&dataset)?;
            std::fs::create_dir_all(staged.join(UNLABELED)).map_err(TrainingError::io("creating unlabeled/"))?;
            Ok(artifacts.commit_dataset(&staged, &dataset, 1)?)
        })
        .await?;
        match self.db.create_dataset(name).await {
            Ok(revision) => Ok(revision),
            Err(e) => {
                let _ = self.artifacts.discard_dataset(&folder);
                Err(e.into())
            }
        }
    }

    /// A revision (`None`: the latest) and its folder.
    pub async fn revision(
        &self,
        dataset: &str,
        revision: Option<u32>,
    ) -> Result<(DatasetRevision, PathBuf), TrainingError> {
        let record = self.db.revision(dataset, revision).await?;
        let folder = self.artifacts.dataset_folder(dataset, record.revision)?;
        Ok((record, folder))
    }

    /// Applies `edit` to a copy of the latest revision and records the result as the
    /// next one. Nothing is recorded when the edit fails.
    pub async fn change(&self, dataset: &str, edit: Edit) -> Result<DatasetRevision, TrainingError> {
        let lock = self.lock(dataset);
        let _held = lock.lock().await;
        let (latest, parent) = self.revision(dataset, None).await?;
        let artifacts = Arc::clone(&self.artifacts);
        let (name, next, contents) = (dataset.to_owned(), latest.revision + 1, latest.contents.clone());
        let (folder, change, contents) = blocking("building the data set revision", move || {
            if let Ok(orphan) = artifacts.dataset_folder(&name, next) {
                artifacts.discard_dataset(&orphan)?;
            }
            let staged = artifacts.stage_dataset(&name)?;
            let built = link_tree(&parent, &staged)
                .map_err(TrainingError::io(format!("copying {}", parent.display())))
                .and_then(|()| edit(&staged, &contents))
                .and_then(|change| Ok((change, summarize(&staged)?)));
            match built {
                Ok((change, contents)) => Ok((artifacts.commit_dataset(&staged, &name, next)?, change, contents)),
                Err(e) => {
                    let _ = artifacts.discard_dataset(&staged);
                    Err(e)
                }
            }
        })
        .await?;
        let new = NewRevision { dataset: dataset.to_owned(), parent: latest.revision, change, contents };
        match self.db.add_revision(new).await {
            Ok(revision) => Ok(revision),
            Err(e) => {
                let _ = self.artifacts.discard_dataset(&folder);
                Err(e.into())
            }
        }
    }
}

/// Runs blocking file work off the async threads.
pub async fn blocking<T: Send + 'static>(
    stage: &'static str,
    work: impl FnOnce() -> Result<T, TrainingError> + Send + 'static,
) -> Result<T, TrainingError> {
    tokio::task::spawn_blocking(work)
        .await
        .unwrap_or_else(|e| Err(TrainingError::Worker { stage, message: e.to_string() }))
}

/// Recreates `from`'s files under `to` as hard links (copies where the file system
/// has none).
fn link_tree(from: &Path, to: &Path) -> std::io::Result<()> {
    std::fs::create_dir_all(to)?;
    for entry in std::fs::read_dir(from)? {
        let entry = entry?;
        let (source, target) = (entry.path(), to.join(entry.file_name()));
        if entry.file_type()?.is_dir() {
            link_tree(&source, &target)?;
        } else if std::fs::hard_link(&source, &target).is_err() {
            std::fs::copy(&source, &target)?;
        }
    }
    Ok(())
}

/// What a revision folder holds.
fn summarize(folder: &Path) -> Result<DatasetContents, TrainingError> {
    let exists = |file: &str| folder.join(file).is_file();
    let has_annotation = exists(IMAGE) && exists(MASK) && exists(LABEL);
    let (width, height) = if exists(IMAGE) {
        image::image_dimensions(folder.join(IMAGE))
            .map_err(|e| TrainingError::Io { context: format!("reading {IMAGE}"), source: std::io::Error::other(e) })?
    } else {
        (0, 0)
    };
    let unlabeled = pr3_synth::dataset::list_images(&folder.join(UNLABELED))
        .map_err(|e| TrainingError::Io { context: "listing unlabeled/".into(), source: std::io::Error::other(e) })?;
    Ok(DatasetContents {
        has_annotation,
        has_background: exists(BACKGROUND),
        has_facts: exists(FACTS),
        unlabeled_images: unlabeled.len() as u32,
        width,
        height,
    })
}

/// Replaces `path` (a hard link into an older revision) with `bytes`, never writing
/// through the link.
pub fn replace_file(path: &Path, bytes: &[u8]) -> Result<(), TrainingError> {
    if let Some(parent) = path.parent() {
        std::fs::create_dir_all(parent).map_err(TrainingError::io(format!("creating {}", parent.display())))?;
    }
    match std::fs::remove_file(path) {
        Err(e) if e.kind() != std::io::ErrorKind::NotFound => {
            return Err(TrainingError::io(format!("replacing {}", path.display()))(e))
        }
        _ => {}
    }
    std::fs::write(path, bytes).map_err(TrainingError::io(format!("writing {}", path.display())))
}
