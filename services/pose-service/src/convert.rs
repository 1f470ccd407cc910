//! proto ↔ domain, the only place the service touches prost types. A bad field
//! becomes [`PoseError::InvalidField`] with its full path.

use crate::error::PoseError;
use crate::models::{ModelRef, ServedModel};
use crate::outcome::{Outcome, PlacementWindow};
use crate::pipeline::{EncodedImage, PoseAnswer, PoseRequest};
use image::ImageFormat;
use pr3_grpc::time::timestamp;
use pr3_proto::v1 as proto;
use pr3_types::ImagePose;

impl TryFrom<proto::EstimatePoseRequest> for PoseRequest {
    type Error = PoseError;
    fn try_from(request: proto::EstimatePoseRequest) -> Result<Self, PoseError> {
        let Some(image) = request.image else {
            return Err(PoseError::InvalidField {
                field: "image",
                reason: "is missing: send {\"data\": <base64 PNG or JPEG>}".into(),
            });
        };
        let format = match proto::ImageEncoding::try_from(image.encoding) {
            Ok(proto::ImageEncoding::Unspecified) => None,
            Ok(proto::ImageEncoding::Png) => Some(ImageFormat::Png),
            Ok(proto::ImageEncoding::Jpeg) => Some(ImageFormat::Jpeg),
            Err(_) => {
                return Err(PoseError::InvalidField {
                    field: "image.encoding",
                    reason: format!("{} is not an ImageEncoding (0 unset, 1 PNG, 2 JPEG)", image.encoding),
                })
            }
        };
        let window = request.window.map(window_from_proto).transpose()?;
        Ok(PoseRequest {
            image: EncodedImage { data: image.data, format, declared_size: (image.width, image.height) },
            window,
        })
    }
}

fn window_from_proto(window: proto::PlacementWindow) -> Result<PlacementWindow, PoseError> {
    let Some(reference) = window.reference else {
        return Err(PoseError::InvalidField {
            field: "window.reference",
            reason: "is missing: the window's centre pose".into(),
        });
    };
    let finite = |field: &'static str, value: f64| {
        if value.is_finite() {
            Ok(value)
        } else {
            Err(PoseError::InvalidField { field, reason: format!("{value} is not a finite number") })
        }
    };
    let bound = |field: &'static str, value: f64| {
        finite(field, value).and_then(|v| {
            if v >= 0.0 {
                Ok(v)
            } else {
                Err(PoseError::InvalidField { field, reason: format!("{v} is negative (0 means no bound)") })
            }
        })
    };
    Ok(PlacementWindow {
        reference: ImagePose::new(
            finite("window.reference.u", reference.u)?,
            finite("window.reference.v", reference.v)?,
            finite("window.reference.theta_deg", reference.theta_deg)?,
        ),
        max_offset_px: bound("window.max_offset_px", window.max_offset_px)?,
        max_angle_deg: bound("window.max_angle_deg", window.max_angle_deg)?,
    })
}

fn pose_to_proto(pose: &ImagePose) -> proto::ImagePose {
    proto::ImagePose { u: pose.u, v: pose.v, theta_deg: pose.theta_deg }
}

impl From<&ModelRef> for proto::ModelRef {
    fn from(model: &ModelRef) -> Self {
        Self { name: model.name.clone(), version: model.version, id: model.id.clone() }
    }
}

impl From<Outcome> for proto::Outcome {
    fn from(outcome: Outcome) -> Self {
        match outcome {
            Outcome::Found => Self::Found,
            Outcome::NotFound => Self::NotFound,
            Outcome::Ambiguous => Self::Ambiguous,
            Outcome::OutOfRange => Self::OutOfRange,
            Outcome::Unjudged => Self::Unjudged,
        }
    }
}

impl From<PoseAnswer> for proto::EstimatePoseResponse {
    fn from(answer: PoseAnswer) -> Self {
        let alignment = answer.estimate.alignment;
        Self {
            pose: Some(pose_to_proto(&answer.estimate.pose)),
            score: alignment.map_or(0.0, |a| a.score.clamp(0.0, 1.0)),
            outcome: proto::Outcome::from(answer.outcome).into(),
            reason: answer.reason,
            model: Some(proto::ModelRef::from(&answer.model)),
            inference_time: prost_types::Duration::try_from(answer.elapsed).ok(),
            network_pose: Some(pose_to_proto(&answer.estimate.network)),
            angle_margin: alignment.and_then(|a| a.angle_margin),
            part_score: alignment.and_then(|a| a.part_score),
            batch_size: answer.batch_size as u32,
            twin_margin: alignment.and_then(|a| a.twin_margin),
            position_margin: alignment.and_then(|a| a.position_margin),
            magnification: alignment.and_then(|a| a.scale),
            bare_share: alignment.and_then(|a| a.bare_share),
        }
    }
}

impl From<&ServedModel> for proto::ServedModel {
    fn from(model: &ServedModel) -> Self {
        Self {
            model: Some(proto::ModelRef::from(&model.reference)),
            object: model.object.clone(),
            image_width: model.native_size.0,
            image_height: model.native_size.1,
            source: model.source.clone(),
            judged: model.aligner.is_some(),
            symmetry_order: model.symmetry_order(),
        }
    }
}

/// A registry version as the API shows it.
pub fn model_version_to_proto(version: pr3_store::ModelVersion, served: bool) -> proto::ModelVersion {
    let lineage = version.lineage;
    proto::ModelVersion {
        name: version.name,
        version: version.version,
        artifact_sha256: version.artifact_sha256,
        lineage: Some(proto::ModelLineage {
            object: lineage.object,
            dataset_revision: lineage.dataset_revision,
            config_json: lineage.config_json,
            metrics_json: lineage.metrics_json,
            code_version: lineage.code_version,
            source: lineage.source,
        }),
        created_at: Some(timestamp(version.created_at_ms)),
        served,
    }
}

/// An alias as the API shows it.
pub fn alias_to_proto(alias: pr3_store::Alias) -> proto::ModelAlias {
    proto::ModelAlias {
        name: alias.name,
        alias: alias.alias,
        version: alias.version,
        updated_at: Some(timestamp(alias.updated_at_ms)),
    }
}
