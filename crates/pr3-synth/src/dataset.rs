//! Reading a data set in the layout of `datasets/README.md`.
//!
//! Training reads only `annotated/`, `background.png` and `unlabeled/`;
//! [`Dataset::labeled_split`] reads `val/` (for choosing rules and settings) or
//! `test/` (for reporting alone); training never reads either.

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
    /// Each keypoint's height above the platform (m), where the file gives its
    /// object-frame position (`keypoints[].object_frame_m`, z up from the platform).
    pub keypoint_heights_m: Vec<Option<f64>>,
    /// The camera the images were taken with, when the file says.
    pub camera: Option<DatasetCamera>,
    /// Height of the object's reference point above the platform (m), when the
    /// file says: the point whose projection (u, v) is.
    pub reference_height_m: Option<f64>,
    /// Height of the object's highest point above the platform (m), when the file
    /// says (`object.height_m`).
    pub object_height_m: Option<f64>,
}

/// The pinhole camera of a data set (`dataset.json` `camera`): looking straight down
/// at the platform from `height_m`, image +u = platform +x, image -v = platform +y.
#[derive(Clone, Copy, Debug, PartialEq, Deserialize)]
pub struct DatasetCamera {
    pub fx: f64,
    pub fy: f64,
    pub cx: f64,
    pub cy: f64,
    #[serde(rename = "nominal_height_above_platform_m")]
    pub height_m: f64,
}

#[derive(Deserialize)]
struct MetaFile {
    name: Option<String>,
    symmetry_order: Option<u32>,
    #[serde(default)]
    keypoints: Vec<MetaKeypoint>,
    camera: Option<DatasetCamera>,
    conventions: Option<MetaConventions>,
    object: Option<MetaObject>,
}

#[derive(Deserialize)]
struct MetaObject {
    height_m: Option<f64>,
}

#[derive(Deserialize)]
struct MetaConventions {
    reference_point_object_frame_m: Option<[f64; 3]>,
}

#[derive(Deserialize)]
struct MetaKeypoint {
    name: String,
    object_frame_m: Option<[f64; 3]>,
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

/// A labeled split of a data set: `val/` to choose thresholds, rules and settings
/// on, `test/` to report on.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum Split {
    Val,
    #[default]
    Test,
}

impl Split {
    /// The split's folder name.
    pub fn dir(self) -> &'static str {
        match self {
            Self::Val => "val",
            Self::Test => "test",
        }
    }
}

/// One labeled image of a split.
#[derive(Clone, Debug, PartialEq)]
pub struct TestItem {
    /// The file name as `labels.csv` gives it, relative to the split's folder.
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
        Self::labeled_split(root, Split::Test)
    }

    /// Reads `SPLIT/labels.csv` of the data set at `root`.
    pub fn labeled_split(root: &Path, split: Split) -> Result<Vec<TestItem>, DatasetError> {
        if !root.is_dir() {
            return Err(DatasetError::unreadable(root, "data set folder not found"));
        }
        let dir = root.join(split.dir());
        if !dir.is_dir() {
            return Err(DatasetError::unreadable(&dir, format!("this data set has no {}/ split", split.dir())));
        }
        let labels = dir.join("labels.csv");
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
            let path = root.join(split.dir()).join(&file);
            items.push(TestItem { file, path, pose: ImagePose::new(u, v, theta) });
        }
        if items.is_empty() {
            return Err(DatasetError::invalid(&labels, "no images listed"));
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

/// Reads `dataset.json` (a missing file: no symmetry, unnamed keypoints).
pub fn read_meta(path: &Path) -> Result<DatasetMeta, DatasetError> {
    let fallback = || path.parent().and_then(|p| p.file_name()).map(|n| n.to_string_lossy().into_owned());
    if !path.exists() {
        return Ok(DatasetMeta {
            name: fallback().unwrap_or_default(),
            symmetry_order: 1,
            keypoint_names: vec![],
            keypoint_heights_m: vec![],
            camera: None,
            reference_height_m: None,
            object_height_m: None,
        });
    }
    let text = std::fs::read_to_string(path).map_err(|e| DatasetError::unreadable(path, e))?;
    let file: MetaFile = serde_json::from_str(&text)
        .map_err(|e| DatasetError::invalid(path, format!("not valid dataset JSON ({e})")))?;
    let symmetry_order = file.symmetry_order.unwrap_or(1);
    if symmetry_order == 0 {
        return Err(DatasetError::invalid(path, "symmetry_order must be at least 1"));
    }
    if let Some(c) = &file.camera {
        let positive = [c.fx, c.fy, c.height_m].iter().all(|x| x.is_finite() && *x > 0.0);
        if !positive || !c.cx.is_finite() || !c.cy.is_finite() {
            return Err(DatasetError::invalid(
                path,
                format!("camera needs finite fx, fy, cx, cy and positive fx, fy, nominal height; got {c:?}"),
            ));
        }
    }
    let reference_height_m = file.conventions.and_then(|c| c.reference_point_object_frame_m).map(|p| p[2]);
    if let (Some(h), Some(c)) = (reference_height_m, &file.camera) {
        if !(h.is_finite() && h >= 0.0 && h < c.height_m) {
            return Err(DatasetError::invalid(
                path,
                format!("reference point height {h} m must lie between the platform and the camera ({} m)", c.height_m),
            ));
        }
    }
    let object_height_m = file.object.and_then(|o| o.height_m);
    if let Some(h) = object_height_m {
        if !(h.is_finite() && h > 0.0) {
            return Err(DatasetError::invalid(path, format!("object height {h} m must be positive")));
        }
        if let Some(r) = reference_height_m.filter(|&r| r > h) {
            return Err(DatasetError::invalid(
                path,
                format!("object height {h} m is below its reference point ({r} m): the object's top must not be"),
            ));
        }
        if let Some(c) = &file.camera {
            if h >= c.height_m {
                return Err(DatasetError::invalid(
                    path,
                    format!("object height {h} m must lie below the camera ({} m)", c.height_m),
                ));
            }
        }
    }
    let keypoint_heights_m: Vec<Option<f64>> = file.keypoints.iter().map(|k| k.object_frame_m.map(|p| p[2])).collect();
    for (k, z) in file.keypoints.iter().zip(&keypoint_heights_m) {
        let top = object_height_m.unwrap_or(f64::INFINITY);
        if let Some(z) = z.filter(|z| !(z.is_finite() && (0.0..=top).contains(z))) {
            return Err(DatasetError::invalid(
                path,
                format!("keypoint {:?} stands {z} m above the platform: it must lie between the platform and the object's top ({top} m)", k.name),
            ));
        }
    }
    Ok(DatasetMeta {
        name: file.name.or_else(fallback).unwrap_or_default(),
        symmetry_order,
        keypoint_names: file.keypoints.into_iter().map(|k| k.name).collect(),
        keypoint_heights_m,
        camera: file.camera,
        reference_height_m,
        object_height_m,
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
pub fn list_images(dir: &Path) -> Result<Vec<PathBuf>, DatasetError> {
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
