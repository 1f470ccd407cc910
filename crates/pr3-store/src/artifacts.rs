//! Artifacts: model folders by content (a model folder is stored under the SHA-256
//! of its weights file, so the same network is stored once, and a registry row
//! names it by that hash alone), data set revisions by name and number, and blobs
//! (the images recipes and inspection runs refer to) by the SHA-256 of their bytes.

use crate::StoreError;
use sha2::{Digest, Sha256};
use std::path::{Path, PathBuf};

/// The weights file whose hash identifies a model folder (`pr3_net`'s name for it).
pub const WEIGHTS_FILE: &str = "model.safetensors";
/// A model folder's network and alignment configuration, and its training metrics.
pub const CONFIG_FILE: &str = "config.json";
pub const METRICS_FILE: &str = "metrics.json";

/// Where model folders live. A local folder implements it; an S3-compatible store
/// would upload in `put_model_folder` and download into a cache in `model_folder`.
/// Blocking: call from a blocking thread.
pub trait ArtifactStore: Send + Sync {
    /// Stores a copy of the model folder `dir` (idempotent) and returns its hex
    /// SHA-256.
    fn put_model_folder(&self, dir: &Path) -> Result<String, StoreError>;
    /// A local folder holding the model stored under `sha256`.
    fn model_folder(&self, sha256: &str) -> Result<PathBuf, StoreError>;
    /// A new, empty folder of this process's own to build a revision of `dataset` in.
    fn stage_dataset(&self, dataset: &str) -> Result<PathBuf, StoreError>;
    /// Makes the folder `staged` revision `revision` of `dataset`; refused with
    /// [`StoreError::Conflict`] when that revision exists already.
    fn commit_dataset(&self, staged: &Path, dataset: &str, revision: u32) -> Result<PathBuf, StoreError>;
    /// A local folder holding revision `revision` of `dataset`.
    fn dataset_folder(&self, dataset: &str, revision: u32) -> Result<PathBuf, StoreError>;
    /// Removes a revision's or a staging folder's files: a change the database
    /// never recorded.
    fn discard_dataset(&self, folder: &Path) -> Result<(), StoreError>;
    /// Stores `bytes` under their hex SHA-256 (idempotent) and returns it.
    fn put_blob(&self, bytes: &[u8]) -> Result<String, StoreError>;
    /// The bytes stored under `sha256`.
    fn blob(&self, sha256: &str) -> Result<Vec<u8>, StoreError>;
    /// Whether a blob is stored under `sha256`.
    fn has_blob(&self, sha256: &str) -> bool;
}

/// The hex SHA-256 of a model folder's weights file.
pub fn model_folder_sha256(dir: &Path) -> Result<String, StoreError> {
    let weights = dir.join(WEIGHTS_FILE);
    let bytes = std::fs::read(&weights).map_err(|e| io_error(&weights, e))?;
    Ok(format!("{:x}", Sha256::digest(&bytes)))
}

/// Artifacts in a folder: `ROOT/models/<sha256>/`.
#[derive(Clone, Debug)]
pub struct LocalArtifacts {
    root: PathBuf,
}

impl LocalArtifacts {
    /// Uses (and creates) `root`.
    pub fn open(root: &Path) -> Result<Self, StoreError> {
        std::fs::create_dir_all(root.join("models")).map_err(|e| io_error(root, e))?;
        std::fs::create_dir_all(root.join("datasets")).map_err(|e| io_error(root, e))?;
        std::fs::create_dir_all(root.join("blobs")).map_err(|e| io_error(root, e))?;
        Ok(Self { root: root.to_owned() })
    }

    /// Where the blob `sha256` lives; `None` when `sha256` is not a hash (so no
    /// name can reach outside the folder).
    fn blob_path(&self, sha256: &str) -> Option<PathBuf> {
        crate::recipes::is_sha256(sha256).then(|| self.root.join("blobs").join(sha256))
    }

    fn dataset_root(&self, dataset: &str) -> Result<PathBuf, StoreError> {
        crate::registry::validate_name("dataset", dataset)?;
        Ok(self.root.join("datasets").join(dataset))
    }
}

/// Tells this process's staging folders apart.
static STAGED: std::sync::atomic::AtomicU64 = std::sync::atomic::AtomicU64::new(0);

impl ArtifactStore for LocalArtifacts {
    fn put_model_folder(&self, dir: &Path) -> Result<String, StoreError> {
        let sha256 = model_folder_sha256(dir)?;
        let target = self.root.join("models").join(&sha256);
        if target.is_dir() {
            return Ok(sha256);
        }
        // Copy beside it, then rename: a reader never sees half a model.
        let partial = self.root.join("models").join(format!("{sha256}.partial"));
        let _ = std::fs::remove_dir_all(&partial);
        copy_dir(dir, &partial)?;
        match std::fs::rename(&partial, &target) {
            Ok(()) => Ok(sha256),
            // Another writer got there first with the same content.
            Err(_) if target.is_dir() => {
                let _ = std::fs::remove_dir_all(&partial);
                Ok(sha256)
            }
            Err(e) => Err(io_error(&target, e)),
        }
    }

    fn model_folder(&self, sha256: &str) -> Result<PathBuf, StoreError> {
        let folder = self.root.join("models").join(sha256);
        if sha256.len() != 64 || !sha256.bytes().all(|b| b.is_ascii_hexdigit()) || !folder.is_dir() {
            return Err(StoreError::NotFound { kind: "model artifact", name: sha256.into() });
        }
        Ok(folder)
    }

    fn stage_dataset(&self, dataset: &str) -> Result<PathBuf, StoreError> {
        let n = STAGED.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
        let staged = self.dataset_root(dataset)?.join(format!(".staging-{}-{n}", std::process::id()));
        let _ = std::fs::remove_dir_all(&staged);
        std::fs::create_dir_all(&staged).map_err(|e| io_error(&staged, e))?;
        Ok(staged)
    }

    fn commit_dataset(&self, staged: &Path, dataset: &str, revision: u32) -> Result<PathBuf, StoreError> {
        let target = self.dataset_root(dataset)?.join(revision.to_string());
        if target.exists() {
            return Err(StoreError::Conflict(format!("{dataset} revision {revision} exists already")));
        }
        std::fs::rename(staged, &target).map_err(|e| io_error(&target, e))?;
        Ok(target)
    }

    fn dataset_folder(&self, dataset: &str, revision: u32) -> Result<PathBuf, StoreError> {
        let folder = self.dataset_root(dataset)?.join(revision.to_string());
        if !folder.is_dir() {
            return Err(StoreError::NotFound { kind: "data set files", name: format!("{dataset}@{revision}") });
        }
        Ok(folder)
    }

    fn discard_dataset(&self, folder: &Path) -> Result<(), StoreError> {
        if !folder.starts_with(self.root.join("datasets")) {
            return Err(StoreError::Invalid {
                field: "folder",
                reason: format!("{} is not a data set folder of this store", folder.display()),
            });
        }
        match std::fs::remove_dir_all(folder) {
            Err(e) if e.kind() != std::io::ErrorKind::NotFound => Err(io_error(folder, e)),
            _ => Ok(()),
        }
    }

    fn put_blob(&self, bytes: &[u8]) -> Result<String, StoreError> {
        self.write_blob(bytes)
    }

    fn blob(&self, sha256: &str) -> Result<Vec<u8>, StoreError> {
        let not_found = || StoreError::NotFound { kind: "image", name: sha256.into() };
        let path = self.blob_path(sha256).ok_or_else(not_found)?;
        match std::fs::read(&path) {
            Ok(bytes) => Ok(bytes),
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => Err(not_found()),
            Err(e) => Err(io_error(&path, e)),
        }
    }

    fn has_blob(&self, sha256: &str) -> bool {
        self.blob_path(sha256).is_some_and(|path| path.is_file())
    }
}

impl LocalArtifacts {
    fn write_blob(&self, bytes: &[u8]) -> Result<String, StoreError> {
        let sha256 = format!("{:x}", Sha256::digest(bytes));
        let target = self.blob_path(&sha256).expect("a digest is a hash");
        if target.is_file() {
            return Ok(sha256);
        }
        // Write beside it, then rename: a reader never sees half an image.
        let n = STAGED.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
        let partial = target.with_extension(format!("partial-{}-{n}", std::process::id()));
        std::fs::write(&partial, bytes).map_err(|e| io_error(&partial, e))?;
        std::fs::rename(&partial, &target).map_err(|e| io_error(&target, e))?;
        Ok(sha256)
    }
}

fn copy_dir(from: &Path, to: &Path) -> Result<(), StoreError> {
    std::fs::create_dir_all(to).map_err(|e| io_error(to, e))?;
    for entry in std::fs::read_dir(from).map_err(|e| io_error(from, e))? {
        let entry = entry.map_err(|e| io_error(from, e))?;
        let (source, target) = (entry.path(), to.join(entry.file_name()));
        if source.is_dir() {
            copy_dir(&source, &target)?;
        } else {
            std::fs::copy(&source, &target).map_err(|e| io_error(&source, e))?;
        }
    }
    Ok(())
}

fn io_error(path: &Path, source: std::io::Error) -> StoreError {
    StoreError::Internal { context: path.display().to_string(), source: Box::new(source) }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_folder_is_stored_once_under_its_weights_hash() {
        let tmp = tempfile::tempdir().unwrap();
        let model = tmp.path().join("model");
        std::fs::create_dir_all(model.join("template")).unwrap();
        std::fs::write(model.join(WEIGHTS_FILE), b"weights").unwrap();
        std::fs::write(model.join("template/label.json"), b"{}").unwrap();
        let store = LocalArtifacts::open(&tmp.path().join("artifacts")).unwrap();
        let sha = store.put_model_folder(&model).unwrap();
        assert_eq!(sha, format!("{:x}", Sha256::digest(b"weights")));
        assert_eq!(store.put_model_folder(&model).unwrap(), sha, "idempotent");
        let stored = store.model_folder(&sha).unwrap();
        assert_eq!(std::fs::read(stored.join("template/label.json")).unwrap(), b"{}");
        assert!(matches!(store.model_folder(&"0".repeat(64)), Err(StoreError::NotFound { .. })));
        assert!(store.model_folder("../../etc").is_err(), "only hashes name artifacts");
    }

    #[test]
    fn a_blob_is_stored_once_under_the_hash_of_its_bytes() {
        let tmp = tempfile::tempdir().unwrap();
        let store = LocalArtifacts::open(tmp.path()).unwrap();
        let sha = store.put_blob(b"an image").unwrap();
        assert_eq!(sha, format!("{:x}", Sha256::digest(b"an image")));
        assert_eq!(store.put_blob(b"an image").unwrap(), sha, "idempotent");
        assert_eq!(store.blob(&sha).unwrap(), b"an image");
        assert!(store.has_blob(&sha) && !store.has_blob(&"0".repeat(64)));
        assert!(matches!(store.blob(&"0".repeat(64)), Err(StoreError::NotFound { kind: "image", .. })));
        assert!(matches!(store.blob("../../etc/passwd"), Err(StoreError::NotFound { .. })), "only hashes name blobs");
        let leftovers = std::fs::read_dir(tmp.path().join("blobs")).unwrap().count();
        assert_eq!(leftovers, 1, "no partial files left");
    }
}
