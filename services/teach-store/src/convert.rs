//! proto ↔ domain, the only module that touches both. A malformed field becomes
//! [`TeachError::InvalidField`] with its full path in the request; the recipe's
//! own rules (ranges, unique names) are [`Recipe::validate`]'s.

use crate::error::TeachError;
use pr3_grpc::time::{millis, timestamp};
use pr3_proto::v1 as pb;
use pr3_store::recipes::{CameraCalibration, PlacementWindow, ReferencePose, TcpPose, Viewpoint};
use pr3_store::{Recipe, RecipeRevision};

pub fn pose(p: &TcpPose) -> pb::Pose {
    pb::Pose { x: p[0], y: p[1], z: p[2], rx: p[3], ry: p[4], rz: p[5] }
}

fn tcp_pose(p: &pb::Pose) -> TcpPose {
    [p.x, p.y, p.z, p.rx, p.ry, p.rz]
}

fn required<'a, T>(value: &'a Option<T>, path: &str) -> Result<&'a T, TeachError> {
    value.as_ref().ok_or_else(|| TeachError::invalid(path, "missing"))
}

fn array<const N: usize>(values: &[f64], path: &str, what: &str) -> Result<[f64; N], TeachError> {
    values.try_into().map_err(|_| TeachError::invalid(path, format!("{N} {what} expected, got {}", values.len())))
}

fn optional_sha(sha: &str) -> Option<String> {
    (!sha.is_empty()).then(|| sha.to_owned())
}

fn viewpoint_from(v: &pb::Viewpoint, path: &str) -> Result<Viewpoint, TeachError> {
    Ok(Viewpoint {
        name: v.name.clone(),
        tcp_pose: tcp_pose(required(&v.tcp_pose, &format!("{path}.tcp_pose"))?),
        joints: array(&v.joints, &format!("{path}.joints"), "joint angles (rad, base to wrist 3)")?,
        speed: v.speed,
        image_sha256: optional_sha(&v.image_sha256),
    })
}

pub fn viewpoint_to(v: &Viewpoint) -> pb::Viewpoint {
    pb::Viewpoint {
        name: v.name.clone(),
        tcp_pose: Some(pose(&v.tcp_pose)),
        joints: v.joints.to_vec(),
        speed: v.speed,
        image_sha256: v.image_sha256.clone().unwrap_or_default(),
    }
}

/// The recipe a request's `recipe` field (at `path`) describes.
pub fn recipe_from(r: &pb::Recipe, path: &str) -> Result<Recipe, TeachError> {
    let calibration = match &r.calibration {
        None => None,
        Some(c) => Some(CameraCalibration {
            k: array(&c.k, &format!("{path}.calibration.k"), "entries of K (k11, k12, k21, k22)")?,
            u0: c.u0,
            v0: c.v0,
            rms_residual_px: c.rms_residual_px,
            max_residual_px: c.max_residual_px,
            condition: c.condition,
            samples: c.samples,
            method: c.method.clone(),
            calibrated_at_ms: c.calibrated_at.as_ref().map(millis).unwrap_or_default(),
            camera_in_flange: c.camera_in_flange.as_ref().map(tcp_pose),
        }),
    };
    let reference = r.reference.as_ref().map(|p| ReferencePose {
        u: p.u,
        v: p.v,
        theta_deg: p.theta_deg,
        score: p.score,
        image_sha256: p.image_sha256.clone(),
        model_id: p.model_id.clone(),
        measured_at_ms: p.measured_at.as_ref().map(millis).unwrap_or_default(),
    });
    Ok(Recipe {
        object: r.object.clone(),
        model: r.model.clone(),
        min_score: r.min_score,
        window: r
            .window
            .as_ref()
            .map(|w| PlacementWindow { max_offset_m: w.max_offset_m, max_angle_deg: w.max_angle_deg }),
        calibration,
        measurement: r.measurement.as_ref().map(|v| viewpoint_from(v, &format!("{path}.measurement"))).transpose()?,
        reference,
        viewpoints: r
            .viewpoints
            .iter()
            .enumerate()
            .map(|(i, v)| viewpoint_from(v, &format!("{path}.viewpoints[{i}]")))
            .collect::<Result<_, _>>()?,
    })
}

pub fn calibration_to(c: &CameraCalibration) -> pb::CameraCalibration {
    pb::CameraCalibration {
        k: c.k.to_vec(),
        u0: c.u0,
        v0: c.v0,
        rms_residual_px: c.rms_residual_px,
        max_residual_px: c.max_residual_px,
        condition: c.condition,
        samples: c.samples,
        method: c.method.clone(),
        calibrated_at: Some(timestamp(c.calibrated_at_ms)),
        camera_in_flange: c.camera_in_flange.as_ref().map(pose),
    }
}

pub fn reference_to(p: &ReferencePose) -> pb::ReferencePose {
    pb::ReferencePose {
        u: p.u,
        v: p.v,
        theta_deg: p.theta_deg,
        score: p.score,
        image_sha256: p.image_sha256.clone(),
        model_id: p.model_id.clone(),
        measured_at: Some(timestamp(p.measured_at_ms)),
    }
}

pub fn recipe_to(r: &Recipe) -> pb::Recipe {
    pb::Recipe {
        object: r.object.clone(),
        model: r.model.clone(),
        min_score: r.min_score,
        window: r
            .window
            .as_ref()
            .map(|w| pb::PlatformWindow { max_offset_m: w.max_offset_m, max_angle_deg: w.max_angle_deg }),
        calibration: r.calibration.as_ref().map(calibration_to),
        measurement: r.measurement.as_ref().map(viewpoint_to),
        reference: r.reference.as_ref().map(reference_to),
        viewpoints: r.viewpoints.iter().map(viewpoint_to).collect(),
    }
}

pub fn revision_to(r: &RecipeRevision) -> pb::RecipeRevision {
    pb::RecipeRevision {
        name: r.name.clone(),
        revision: r.revision,
        change: r.change.clone(),
        recipe: Some(recipe_to(&r.recipe)),
        created_at: Some(timestamp(r.created_at_ms)),
        missing: r.recipe.missing().into_iter().map(String::from).collect(),
    }
}

/// The Recipe fields an update mask may name.
pub const RECIPE_FIELDS: [&str; 8] =
    ["object", "model", "min_score", "window", "calibration", "measurement", "reference", "viewpoints"];

/// `old` with the fields `paths` names taken from `new` (all of them when `paths`
/// is empty), as AIP-134 defines an update mask.
pub fn merge(old: Recipe, new: Recipe, paths: &[String]) -> Result<Recipe, TeachError> {
    if paths.is_empty() {
        return Ok(new);
    }
    let mut merged = old;
    for (i, path) in paths.iter().enumerate() {
        match path.as_str() {
            "object" => merged.object = new.object.clone(),
            "model" => merged.model = new.model.clone(),
            "min_score" => merged.min_score = new.min_score,
            "window" => merged.window = new.window.clone(),
            "calibration" => merged.calibration = new.calibration.clone(),
            "measurement" => merged.measurement = new.measurement.clone(),
            "reference" => merged.reference = new.reference.clone(),
            "viewpoints" => merged.viewpoints = new.viewpoints.clone(),
            other => {
                return Err(TeachError::invalid(
                    format!("update_mask.paths[{i}]"),
                    format!("{other:?} is not a Recipe field; the fields are {}", RECIPE_FIELDS.join(", ")),
                ))
            }
        }
    }
    Ok(merged)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn proto_recipe() -> pb::Recipe {
        pb::Recipe {
            object: "duck".into(),
            model: "duck@production".into(),
            min_score: 0.5,
            window: Some(pb::PlatformWindow { max_offset_m: 0.04, max_angle_deg: 90.0 }),
            calibration: Some(pb::CameraCalibration {
                k: vec![4000.0, 1.0, -2.0, 4100.0],
                u0: 448.0,
                v0: 300.0,
                calibrated_at: Some(timestamp(1_781_000_000_123)),
                camera_in_flange: Some(pb::Pose { z: 0.05, ..Default::default() }),
                ..Default::default()
            }),
            measurement: Some(pb::Viewpoint {
                name: "P0".into(),
                tcp_pose: Some(pb::Pose { x: 0.4, y: -0.1, z: 0.45, rx: 3.1, ..Default::default() }),
                joints: vec![0.0, -1.5, 1.2, -1.2, -1.57, 0.0],
                speed: Some(0.2),
                image_sha256: String::new(),
            }),
            reference: Some(pb::ReferencePose {
                u: 400.5,
                theta_deg: 12.0,
                image_sha256: "ab".repeat(32),
                measured_at: Some(timestamp(1_781_000_000_500)),
                ..Default::default()
            }),
            viewpoints: vec![],
        }
    }

    #[test]
    fn a_recipe_survives_the_wire_both_ways() {
        let wire = proto_recipe();
        let domain = recipe_from(&wire, "recipe").unwrap();
        assert_eq!(domain.calibration.as_ref().unwrap().calibrated_at_ms, 1_781_000_000_123);
        assert_eq!(domain.measurement.as_ref().unwrap().image_sha256, None, "empty means none");
        assert_eq!(recipe_to(&domain), wire);
    }

    #[test]
    fn a_malformed_field_is_named_by_its_request_path() {
        let mut wire = proto_recipe();
        wire.viewpoints = vec![wire.measurement.clone().unwrap(), wire.measurement.clone().unwrap()];
        wire.viewpoints[1].joints.pop();
        let error = recipe_from(&wire, "recipe").unwrap_err().to_string();
        assert_eq!(error, "recipe.viewpoints[1].joints: 6 joint angles (rad, base to wrist 3) expected, got 5");
        wire.viewpoints[1].tcp_pose = None;
        let error = recipe_from(&wire, "recipe").unwrap_err().to_string();
        assert_eq!(error, "recipe.viewpoints[1].tcp_pose: missing");
        let mut wire = proto_recipe();
        wire.calibration.as_mut().unwrap().k.push(0.0);
        assert!(recipe_from(&wire, "recipe").unwrap_err().to_string().starts_with("recipe.calibration.k: 4 entries"));
    }

    #[test]
    fn an_update_mask_takes_only_the_fields_it_names() {
        let old = recipe_from(&proto_recipe(), "recipe").unwrap();
        let new = Recipe { object: "duck".into(), model: "duck@7".into(), min_score: 0.9, ..Recipe::default() };
        let merged = merge(old.clone(), new.clone(), &["model".into(), "window".into()]).unwrap();
        assert_eq!((merged.model.as_str(), merged.window.as_ref(), merged.min_score), ("duck@7", None, 0.5));
        assert_eq!(merged.calibration, old.calibration, "unnamed fields are kept");
        assert_eq!(merge(old.clone(), new.clone(), &[]).unwrap(), new, "no mask: the whole recipe");
        let error = merge(old, new, &["model".into(), "minScore".into()]).unwrap_err().to_string();
        assert!(error.starts_with("update_mask.paths[1]: \"minScore\" is not a Recipe field"), "{error}");
    }
}
