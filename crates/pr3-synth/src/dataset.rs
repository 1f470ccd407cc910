//! Reading a data set in the layout of `datasets/README.md`.
//!
//! Training reads only `annotated/`, `background.png` and `unlabeled/`;
//! [`Dataset::test_split`] reads `test/` and is for evaluation alone.

use crate::DatasetError;
use image::DynamicImage;
use pr3_types::ImagePose;
use serde::Deserialize;
use std::path::{Path, PathBuf};

/// Facts of `dataset.json` that the model needs. Everything is optional in the
/// file; a missing `dataset.json` means no symmetry and unnamed keypoints.
#[derive(Clone, Debug, PartialEq)]
pub struct DatasetMeta {
    pub name: String,
    /// Rotational symmetry order k (1 = none).
    pub symmetry_order: u32,
    pub keypoint_names: Vec<String>,
}

#[derive(Deserialize)]
struct MetaFile {
    name: Option<String>,
    symmetry_order: Option<u32>,
    #[serde(default)]
    keypoints: Vec<MetaKeypoint>,
}

#[derive(Deserialize)]
struct MetaKeypoint {
    name: String,
}

/// The label of the annotated image.
#[derive(Clone, Debug, PartialEq, Deserialize)]
pub struct AnnotatedLabel {
    pub u: f64,
    pub v: f64,
    pub theta_deg: f64,
    #[serde(default)]
    pub keypoints: Vec<[f64; 2]>,
}

/// One labeled test image.
#[derive(Clone, Debug, PartialEq)]
pub struct TestItem {
    /// The file name as `labels.csv` gives it, relative to `test/`.
    pub file: String,
    pub path: PathBuf,
    pub pose: ImagePose,
}

/// The training side of a data set, loaded and checked.
#[derive(Clone, Debug)]
pub struct Dataset {
    pub root: PathBuf,
    pub meta: DatasetMeta,
    pub image: DynamicImage,
    /// Foreground mask, in [0, 1], the size of `image`.
    pub mask: image::GrayImage,
    pub label: AnnotatedLabel,
    pub background: DynamicImage,
    /// Paths of the unlabeled images, sorted by name (read lazily).
    pub unlabeled: Vec<PathBuf>,
}

impl Dataset {
    /// Loads and checks the annotated image, its mask and label, the background and
    /// the list of unlabeled images. Never touches `test/`.
    pub fn load(root: &Path) -> Result<Self, DatasetError> {
        if !root.is_dir() {
            return Err(DatasetError::unreadable(root, "data set folder not found"));
        }
        let meta = read_meta(&root.join("dataset.json"))?;
        let image_path = root.join("annotated/image.png");
        let image = read_image(&image_path)?;
        let mask_path = root.join("annotated/mask.png");
        let mask = read_image(&mask_path)?.to_luma8();
        let (w, h) = (image.width(), image.height());
        if mask.dimensions() != (w, h) {
            return Err(DatasetError::invalid(
                &mask_path,
                format!("mask is {}x{} but the annotated image is {w}x{h}", mask.width(), mask.height()),
            ));
        }
        if !mask.pixels().any(|p| p.0[0] >= 128) {
            return Err(DatasetError::invalid(&mask_path, "mask is empty (no pixel >= 128 marks the object)"));
        }
        let label_path = root.join("annotated/label.json");
        let label = read_label(&label_path, (w, h))?;
        let background_path = root.join("background.png");
        let background = read_image(&background_path)?;
        if background.width() != w || background.height() != h {
            return Err(DatasetError::invalid(
                &background_path,
                format!(
                    "background is {}x{} but the annotated image is {w}x{h}",
                    background.width(),
                    background.height()
                ),
            ));
        }
        let unlabeled = list_images(&root.join("unlabeled"))?;
        Ok(Self { root: root.to_path_buf(), meta, image, mask, label, background, unlabeled })
    }

    /// The native image size (width, height).
    pub fn native_size(&self) -> (u32, u32) {
        (self.image.width(), self.image.height())
    }

    /// The annotated pose.
    pub fn annotated_pose(&self) -> ImagePose {
        ImagePose::new(self.label.u, self.label.v, self.label.theta_deg)
    }

    /// Reads `test/labels.csv` of the data set at `root`.
    pub fn test_split(root: &Path) -> Result<Vec<TestItem>, DatasetError> {
        let labels = root.join("test/labels.csv");
        let mut reader = csv::Reader::from_path(&labels).map_err(|e| DatasetError::unreadable(&labels, e))?;
        let mut items = Vec::new();
        for (row, record) in reader.deserialize::<(String, f64, f64, f64)>().enumerate() {
            let line = row + 2;
            let (file, u, v, theta) = record.map_err(|e| {
                DatasetError::invalid(&labels, format!("line {line}: expected file,u,v,theta_deg ({e})"))
            })?;
            if ![u, v, theta].iter().all(|x| x.is_finite()) {
                return Err(DatasetError::invalid(&labels, format!("line {line}: non-finite value")));
            }
            let path = root.join("test").join(&file);
            items.push(TestItem { file, path, pose: ImagePose::new(u, v, theta) });
        }
        if items.is_empty() {
            return Err(DatasetError::invalid(&labels, "no test images listed"));
        }
        Ok(items)
    }
}

/// Reads an image file, naming the file in the error.
pub fn read_image(path: &Path) -> Result<DynamicImage, DatasetError> {
    if !path.is_file() {
        return Err(DatasetError::unreadable(path, "file not found"));
    }
    let reader = image::ImageReader::open(path)
        .and_then(|r| r.with_guessed_format())
        .map_err(|e| DatasetError::unreadable(path, e))?;
    reader.decode().map_err(|e| DatasetError::unreadable(path, format!("not a readable image ({e})")))
}

fn read_meta(path: &Path) -> Result<DatasetMeta, DatasetError> {
    let fallback = || path.parent().and_then(|p| p.file_name()).map(|n| n.to_string_lossy().into_owned());
    if !path.exists() {
        return Ok(DatasetMeta { name: fallback().unwrap_or_default(), symmetry_order: 1, keypoint_names: vec![] });
    }
    let text = std::fs::read_to_string(path).map_err(|e| DatasetError::unreadable(path, e))?;
    let file: MetaFile = serde_json::from_str(&text)
        .map_err(|e| DatasetError::invalid(path, format!("not valid dataset JSON ({e})")))?;
    let symmetry_order = file.symmetry_order.unwrap_or(1);
    if symmetry_order == 0 {
        return Err(DatasetError::invalid(path, "symmetry_order must be at least 1"));
    }
    Ok(DatasetMeta {
        name: file.name.or_else(fallback).unwrap_or_default(),
        symmetry_order,
        keypoint_names: file.keypoints.into_iter().map(|k| k.name).collect(),
    })
}

fn read_label(path: &Path, (w, h): (u32, u32)) -> Result<AnnotatedLabel, DatasetError> {
    let text = std::fs::read_to_string(path).map_err(|e| DatasetError::unreadable(path, e))?;
    let label: AnnotatedLabel = serde_json::from_str(&text).map_err(|e| {
        DatasetError::invalid(path, format!("label does not parse as {{u, v, theta_deg, keypoints}} ({e})"))
    })?;
    let inside =
        |u: f64, v: f64| u.is_finite() && v.is_finite() && (0.0..w as f64).contains(&u) && (0.0..h as f64).contains(&v);
    if !inside(label.u, label.v) || !label.theta_deg.is_finite() {
        return Err(DatasetError::invalid(
            path,
            format!("pose ({}, {}, {}) is not inside the {w}x{h} image", label.u, label.v, label.theta_deg),
        ));
    }
    for (i, [u, v]) in label.keypoints.iter().enumerate() {
        if !inside(*u, *v) {
            return Err(DatasetError::invalid(path, format!("keypoint {i} ({u}, {v}) is outside the {w}x{h} image")));
        }
    }
    Ok(label)
}

/// Lists the image files of a folder, sorted; a missing folder is an empty list.
fn list_images(dir: &Path) -> Result<Vec<PathBuf>, DatasetError> {
    if !dir.exists() {
        return Ok(vec![]);
    }
    let entries = std::fs::read_dir(dir).map_err(|e| DatasetError::unreadable(dir, e))?;
    let mut paths: Vec<PathBuf> = entries
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| {
            let ext = p.extension().map(|e| e.to_string_lossy().to_ascii_lowercase());
            matches!(ext.as_deref(), Some("png" | "jpg" | "jpeg"))
        })
        .collect();
    paths.sort();
    Ok(paths)
}
