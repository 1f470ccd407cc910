//! Decoding the auxiliary branch's heatmaps into a pose (the heatmap head).
//!
//! The reference point's heatmap gives (u, v) with sub-pixel precision; every
//! keypoint gives an angle estimate from its direction as seen from the reference
//! point, minus its annotated offset. Estimates are averaged on the circle (on the
//! symmetry period), weighted by peak height and keypoint distance: a far keypoint
//! fixes the angle more precisely than a near one.

use crate::preprocess::tensor_to_frame;
use crate::{NetConfig, NetError};
use pr3_types::peak::find_peak;
use pr3_types::ImagePose;
use tch::Tensor;

/// Decodes one sample's maps (C×h×w: foreground, reference point, keypoints) into
/// a pose in input pixels. `fallback_theta` is used when no keypoint is visible.
pub fn decode_maps(maps: &Tensor, config: &NetConfig, fallback_theta: f64) -> Result<ImagePose, NetError> {
    let reference = find_peak(&tensor_to_frame(&maps.get(1)), 2)
        .ok_or_else(|| NetError::InvalidInput("the reference point's heatmap is empty".into()))?;
    let k = config.symmetry_order.max(1) as f64;
    let (mut sx, mut sy) = (0.0f64, 0.0f64);
    for (i, (offset, distance)) in config.keypoint_offsets_deg.iter().zip(&config.keypoint_distances_px).enumerate() {
        let Some(peak) = find_peak(&tensor_to_frame(&maps.get(2 + i as i64)), 2) else {
            continue;
        };
        let weight = (peak.value as f64).max(0.0) * distance;
        let direction = (-(peak.v - reference.v)).atan2(peak.u - reference.u).to_degrees();
        let estimate = (direction - offset).to_radians() * k;
        sx += weight * estimate.cos();
        sy += weight * estimate.sin();
    }
    let theta = if sx.hypot(sy) > 1e-9 { sy.atan2(sx).to_degrees() / k } else { fallback_theta };
    Ok(ImagePose::new(reference.u, reference.v, theta))
}

/// The keypoint offsets and distances of the annotated view for [`NetConfig`]:
/// `points` are the reference point then keypoints, in input pixels.
pub fn keypoint_geometry(points: &[(f64, f64)], theta_deg: f64) -> (Vec<f64>, Vec<f64>) {
    let (u, v) = points[0];
    points[1..]
        .iter()
        .map(|&(ku, kv)| {
            let direction = (-(kv - v)).atan2(ku - u).to_degrees();
            (pr3_types::wrap_deg_signed(direction - theta_deg), (ku - u).hypot(kv - v))
        })
        .unzip()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{NetConfig, PoseHead};

    fn gaussian(h: i64, w: i64, u: f64, v: f64) -> Tensor {
        let ys = Tensor::arange(h, (tch::Kind::Float, tch::Device::Cpu)).view([h, 1]) + 0.5 - v;
        let xs = Tensor::arange(w, (tch::Kind::Float, tch::Device::Cpu)).view([1, w]) + 0.5 - u;
        (-(ys.square() + xs.square()) / 8.0).exp()
    }

    #[test]
    fn decodes_position_and_angle_from_keypoints() {
        // Annotated: reference (20, 20), keypoint 10 px along θ = 30°.
        let (t0, r) = (30.0f64, 10.0);
        let kp = (20.0 + r * t0.to_radians().cos(), 20.0 - r * t0.to_radians().sin());
        let (offsets, distances) = keypoint_geometry(&[(20.0, 20.0), kp], t0);
        assert!(offsets[0].abs() < 1e-9 && (distances[0] - r).abs() < 1e-9);
        let config = NetConfig {
            input_width: 64,
            input_height: 48,
            encoder_widths: [4; 5],
            decoder_widths: [8, 8, 4, 4],
            regression_widths: [4; 4],
            fc_hidden: [4, 4],
            coord_maps: true,
            auxiliary: true,
            heatmaps: 2,
            head: PoseHead::Heatmap,
            symmetry_order: 1,
            keypoint_offsets_deg: offsets,
            keypoint_distances_px: distances,
            heatmap_softmax: false,
        };
        // Observed: reference at (30.3, 25.6), keypoint at θ = 120°.
        let (u, v, t) = (30.3, 25.6, 120.0f64);
        let maps = Tensor::stack(
            &[
                Tensor::zeros([48, 64], (tch::Kind::Float, tch::Device::Cpu)),
                gaussian(48, 64, u, v),
                gaussian(48, 64, u + r * t.to_radians().cos(), v - r * t.to_radians().sin()),
            ],
            0,
        );
        let pose = decode_maps(&maps, &config, 0.0).unwrap();
        assert!((pose.u - u).abs() < 0.01 && (pose.v - v).abs() < 0.01, "{pose:?}");
        assert!(pr3_types::angle_error_deg(pose.theta_deg, t, 1) < 0.5, "{pose:?}");
    }
}
