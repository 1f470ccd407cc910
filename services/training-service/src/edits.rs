//! The changes a caller can make to a data set, each checked before anything is
//! written: images that decode, sizes that agree, a label inside the image, facts
//! that `pr3 train` accepts. Images are stored byte for byte where the layout's
//! format allows, so that training here and `pr3 train` on the same files give the
//! same model.

use crate::dataset_files::{replace_file, Edit, BACKGROUND, FACTS, IMAGE, LABEL, MASK, UNLABELED};
use crate::error::TrainingError;
use image::{DynamicImage, ImageFormat};
use pr3_types::ImagePose;
use std::path::Path;

/// Largest side of an image this service decodes (a bigger header is refused
/// before decoding: no decompression bombs).
const MAX_SIDE: u32 = 8192;

/// An uploaded image, decoded and checked.
pub struct Upload {
    pub bytes: Vec<u8>,
    pub format: ImageFormat,
    pub image: DynamicImage,
}

impl Upload {
    /// Decodes `bytes` (PNG or JPEG, told apart by their first bytes); `field`
    /// names the request field in the error.
    pub fn decode(field: &'static str, bytes: Vec<u8>) -> Result<Self, TrainingError> {
        if bytes.is_empty() {
            return Err(TrainingError::invalid(field, "is empty: send the image file's bytes"));
        }
        let format = match image::guess_format(&bytes) {
            Ok(f @ (ImageFormat::Png | ImageFormat::Jpeg)) => f,
            Ok(other) => return Err(TrainingError::invalid(field, format!("is {other:?}: send PNG or JPEG"))),
            Err(_) => return Err(TrainingError::invalid(field, "is not a PNG or JPEG image")),
        };
        let reader = image::ImageReader::with_format(std::io::Cursor::new(&bytes), format);
        let (w, h) =
            reader.into_dimensions().map_err(|e| TrainingError::invalid(field, format!("unreadable ({e})")))?;
        if w == 0 || h == 0 || w > MAX_SIDE || h > MAX_SIDE {
            return Err(TrainingError::invalid(field, format!("is {w}x{h}: each side must be 1 to {MAX_SIDE} pixels")));
        }
        let image = image::load_from_memory_with_format(&bytes, format)
            .map_err(|e| TrainingError::invalid(field, format!("does not decode ({e})")))?;
        Ok(Self { bytes, format, image })
    }

    fn size(&self) -> (u32, u32) {
        (self.image.width(), self.image.height())
    }

    /// The bytes as a PNG: the upload itself when it is one, else its pixels.
    fn png(&self) -> Result<Vec<u8>, TrainingError> {
        if self.format == ImageFormat::Png {
            return Ok(self.bytes.clone());
        }
        encode_png(&self.image)
    }
}

fn encode_png(image: &DynamicImage) -> Result<Vec<u8>, TrainingError> {
    let mut png = Vec::new();
    image
        .write_to(&mut std::io::Cursor::new(&mut png), ImageFormat::Png)
        .map_err(|e| TrainingError::Io { context: "encoding a PNG".into(), source: std::io::Error::other(e) })?;
    Ok(png)
}

fn same_size(field: &'static str, upload: &Upload, expected: (u32, u32), what: &str) -> Result<(), TrainingError> {
    if expected != (0, 0) && upload.size() != expected {
        let (w, h) = upload.size();
        return Err(TrainingError::invalid(
            field,
            format!(
                "is {w}x{h} but {what} is {}x{}: every image must come from the same camera",
                expected.0, expected.1
            ),
        ));
    }
    Ok(())
}

/// What SetAnnotation carries.
pub struct Annotation {
    pub image: Upload,
    pub label: ImagePose,
    pub keypoints: Vec<[f64; 2]>,
    pub mask: Option<Upload>,
    pub background: Option<Upload>,
}

/// The annotated image, its label and its mask (given, or derived from the
/// background: one-click annotation).
pub fn set_annotation(annotation: Annotation) -> Edit {
    Box::new(move |folder, _| {
        let Annotation { image, label, keypoints, mask, background } = annotation;
        let (w, h) = image.size();
        for (field, value, bound) in [("label.u", label.u, w), ("label.v", label.v, h)] {
            if !(value.is_finite() && value >= 0.0 && value < bound as f64) {
                return Err(TrainingError::invalid(field, format!("{value} lies outside the {w}x{h} image")));
            }
        }
        if !label.theta_deg.is_finite() {
            return Err(TrainingError::invalid("label.theta_deg", "is not a finite angle"));
        }
        if let Some(k) = keypoints.iter().position(|p| !p.iter().all(|x| x.is_finite())) {
            return Err(TrainingError::invalid("keypoints", format!("keypoint {k} is not finite")));
        }
        if let Some(b) = &background {
            same_size("background.data", b, (w, h), "the annotated image")?;
        }
        let mask_png = match (&mask, &background) {
            (Some(m), _) => {
                same_size("mask.data", m, (w, h), "the annotated image")?;
                let gray = m.image.to_luma8();
                if !gray.pixels().any(|p| p.0[0] >= 128) {
                    return Err(TrainingError::invalid("mask.data", "is empty: no pixel >= 128 marks the object"));
                }
                encode_png(&DynamicImage::ImageLuma8(gray))?
            }
            (None, given) => {
                let stored;
                let background = match given {
                    Some(b) => &b.image,
                    None if folder.join(BACKGROUND).is_file() => {
                        stored = image::open(folder.join(BACKGROUND)).map_err(|e| TrainingError::Io {
                            context: "reading the data set's background".into(),
                            source: std::io::Error::other(e),
                        })?;
                        &stored
                    }
                    None => return Err(TrainingError::invalid(
                        "mask",
                        "no mask given and the data set has no background to derive one from: send mask or background",
                    )),
                };
                let (bw, bh) = (background.width(), background.height());
                if (bw, bh) != (w, h) {
                    return Err(TrainingError::invalid(
                        "image.data",
                        format!("is {w}x{h} but the data set's background is {bw}x{bh}: every image must come from the same camera"),
                    ));
                }
                let derived = pr3_synth::derive_mask(&image.image, background)
                    .map_err(|e| TrainingError::invalid("mask", format!("cannot be derived: {e}")))?;
                encode_png(&DynamicImage::ImageLuma8(derived))?
            }
        };
        let label_json = serde_json::json!({
            "u": label.u, "v": label.v, "theta_deg": label.theta_deg, "keypoints": keypoints,
        });
        replace_file(&folder.join(IMAGE), &image.png()?)?;
        replace_file(&folder.join(MASK), &mask_png)?;
        replace_file(&folder.join(LABEL), serde_json::to_string_pretty(&label_json).expect("json").as_bytes())?;
        if let Some(b) = &background {
            replace_file(&folder.join(BACKGROUND), &b.png()?)?;
        }
        check_sizes(folder)?;
        let how = if mask.is_some() { "its mask" } else { "a mask derived from the background" };
        let with_background = if background.is_some() { " and the background" } else { "" };
        Ok(format!(
            "annotation at ({:.1}, {:.1}, {:.1} deg) with {how}{with_background}",
            label.u, label.v, label.theta_deg
        ))
    })
}

/// The empty platform.
pub fn set_background(background: Upload) -> Edit {
    Box::new(move |folder, contents| {
        same_size("image.data", &background, (contents.width, contents.height), "the annotated image")?;
        replace_file(&folder.join(BACKGROUND), &background.png()?)?;
        let (w, h) = background.size();
        Ok(format!("background {w}x{h}"))
    })
}

/// dataset.json's facts, checked the way `pr3 train` reads them.
pub fn set_facts(facts: serde_json::Value) -> Edit {
    Box::new(move |folder, _| {
        if !facts.is_object() {
            return Err(TrainingError::invalid("facts", "must be a JSON object (dataset.json's content)"));
        }
        let text = serde_json::to_string_pretty(&facts).expect("json");
        replace_file(&folder.join(FACTS), text.as_bytes())?;
        let meta = pr3_synth::dataset::read_meta(&folder.join(FACTS)).map_err(|e| {
            let reason = match e {
                pr3_synth::DatasetError::Invalid { what, .. } | pr3_synth::DatasetError::Unreadable { what, .. } => {
                    what
                }
            };
            TrainingError::invalid("facts", reason)
        })?;
        Ok(format!("facts: symmetry order {}, {} keypoints", meta.symmetry_order, meta.keypoint_names.len()))
    })
}

/// One unlabeled image of AddUnlabeledImages.
pub struct Unlabeled {
    pub file_name: String,
    pub image: Upload,
}

/// A file name for an unlabeled image: the caller's, checked, or its bytes' hash.
pub fn unlabeled_name(given: &str, upload: &Upload) -> Result<String, TrainingError> {
    if given.is_empty() {
        use sha2::Digest;
        let ext = if upload.format == ImageFormat::Png { "png" } else { "jpg" };
        return Ok(format!("{:x}.{ext}", sha2::Sha256::digest(&upload.bytes)));
    }
    let simple = given.chars().all(|c| c.is_ascii_alphanumeric() || matches!(c, '_' | '-' | '.'))
        && given.chars().next().is_some_and(|c| c.is_ascii_alphanumeric())
        && given.len() <= 128;
    let ext = Path::new(given).extension().map(|e| e.to_string_lossy().to_ascii_lowercase());
    let matches = match upload.format {
        ImageFormat::Png => ext.as_deref() == Some("png"),
        _ => matches!(ext.as_deref(), Some("jpg" | "jpeg")),
    };
    if !simple || !matches {
        return Err(TrainingError::invalid(
            "file_name",
            format!(
                "{given:?}: a plain file name (letters, digits, '_', '-', '.') ending in .png or .jpg as the bytes are {:?}",
                upload.format
            ),
        ));
    }
    Ok(given.to_owned())
}

/// Adds unlabeled images, stored byte for byte.
pub fn add_unlabeled(images: Vec<Unlabeled>) -> Edit {
    Box::new(move |folder, contents| {
        if images.is_empty() {
            return Err(TrainingError::invalid("image", "the stream held no image"));
        }
        let dir = folder.join(UNLABELED);
        std::fs::create_dir_all(&dir).map_err(TrainingError::io("creating unlabeled/"))?;
        for item in &images {
            same_size("image.data", &item.image, (contents.width, contents.height), "the annotated image")
                .map_err(|e| TrainingError::invalid("image.data", format!("{}: {e}", item.file_name)))?;
            let path = dir.join(&item.file_name);
            if path.exists() {
                return Err(TrainingError::AlreadyExists(format!(
                    "unlabeled/{} is in the data set already: give another file_name",
                    item.file_name
                )));
            }
            std::fs::write(&path, &item.image.bytes)
                .map_err(TrainingError::io(format!("writing {}", path.display())))?;
        }
        Ok(format!("{} unlabeled images", images.len()))
    })
}

/// The annotated image, its mask and the background are one camera's.
fn check_sizes(folder: &Path) -> Result<(), TrainingError> {
    let size = |file: &str| image::image_dimensions(folder.join(file)).ok();
    if let (Some(a), Some(b)) = (size(IMAGE), size(BACKGROUND)) {
        if a != b {
            return Err(TrainingError::invalid(
                "image.data",
                format!(
                    "is {}x{} but the data set's background is {}x{}: send the background of this camera",
                    a.0, a.1, b.0, b.1
                ),
            ));
        }
    }
    Ok(())
}
