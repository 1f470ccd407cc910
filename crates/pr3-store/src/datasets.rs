//! Training data sets and their revisions. A revision is immutable: every change
//! (a new annotation, background, facts, more unlabeled images) makes the next one,
//! so a job names exactly what it trained on. The files of a revision live in the
//! [`crate::ArtifactStore`]; the database holds what each revision contains.

use crate::StoreError;

/// What a revision holds (its files are in the artifact store).
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct DatasetContents {
    pub has_annotation: bool,
    pub has_background: bool,
    pub has_facts: bool,
    pub unlabeled_images: u32,
    /// Native size of the annotated image (0 until there is one).
    pub width: u32,
    pub height: u32,
}

impl DatasetContents {
    /// What a job still needs before it can train on this revision, in words.
    pub fn missing(&self) -> Vec<&'static str> {
        let mut missing = Vec::new();
        if !self.has_annotation {
            missing.push("the annotated image with its label and mask (SetAnnotation)");
        }
        if !self.has_background {
            missing.push("the background image (SetBackground)");
        }
        if !self.has_facts {
            missing.push("dataset.json's facts, at least symmetry_order (SetFacts)");
        }
        if self.unlabeled_images == 0 {
            missing.push("unlabeled images for the fine-tuning (AddUnlabeledImages)");
        }
        missing
    }
}

/// One revision of a data set.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct DatasetRevision {
    pub dataset: String,
    /// From 1 (the empty data set), never reused.
    pub revision: u32,
    /// What it changed, in words.
    pub change: String,
    pub contents: DatasetContents,
    /// Milliseconds since the Unix epoch.
    pub created_at_ms: i64,
}

/// A revision to add on top of `parent`.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct NewRevision {
    pub dataset: String,
    /// The revision the change was made on: refused with [`StoreError::Conflict`]
    /// when another change got in first, so no change is silently lost.
    pub parent: u32,
    pub change: String,
    pub contents: DatasetContents,
}

/// The data set catalogue's operations, on any backend.
#[async_trait::async_trait]
pub trait DatasetStore: Send + Sync {
    /// Creates an empty data set: revision 1.
    async fn create_dataset(&self, name: &str) -> Result<DatasetRevision, StoreError>;
    /// One revision; `None`: the latest.
    async fn revision(&self, dataset: &str, revision: Option<u32>) -> Result<DatasetRevision, StoreError>;
    /// Every data set's latest revision, by name.
    async fn list_datasets(&self) -> Result<Vec<DatasetRevision>, StoreError>;
    /// Records the next revision; its files must already be in the artifact store.
    async fn add_revision(&self, new: NewRevision) -> Result<DatasetRevision, StoreError>;
}
