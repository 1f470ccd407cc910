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

/// The network's pose and how far its keypoints agree on the angle.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct NetworkPose {
    pub pose: ImagePose,
    /// How far, input pixels, the keypoint farthest from where this pose places it
    /// lies (each keypoint's peak against the reference point plus its annotated
    /// offset and distance turned by the pose's angle). Small: every keypoint sits
    /// where the angle says; large: some keypoint is elsewhere (hidden, or taken on a
    /// look-alike), and the angle is an average of disagreeing votes. `None` where no
    /// keypoint was found, and for the regression head.
    pub keypoint_residual_px: Option<f64>,
}

impl NetworkPose {
    /// A pose with nothing known of its keypoints (the regression head).
    pub fn bare(pose: ImagePose) -> Self {
        Self { pose, keypoint_residual_px: None }
    }

    /// The pose rescaled from an image of size `from` to one of size `to`; the
    /// residual stays in input pixels, where the network measured it.
    pub fn rescaled(&self, from: (u32, u32), to: (u32, u32)) -> Self {
        Self { pose: self.pose.rescaled(from, to), ..*self }
    }
}

/// Decodes one sample's maps (C×h×w: foreground, reference point, keypoints) into
/// a pose in input pixels. `fallback_theta` is used when no keypoint is visible.
pub fn decode_maps(maps: &Tensor, config: &NetConfig, fallback_theta: f64) -> Result<NetworkPose, NetError> {
    let reference = find_peak(&tensor_to_frame(&maps.get(1)), 2)
        .ok_or_else(|| NetError::InvalidInput("the reference point's heatmap is empty".into()))?;
    let k = config.symmetry_order.max(1) as f64;
    let (mut sx, mut sy) = (0.0f64, 0.0f64);
    let mut peaks = Vec::with_capacity(config.keypoint_offsets_deg.len());
    for (i, (offset, distance)) in config.keypoint_offsets_deg.iter().zip(&config.keypoint_distances_px).enumerate() {
        let Some(peak) = find_peak(&tensor_to_frame(&maps.get(2 + i as i64)), 2) else {
            continue;
        };
        let weight = (peak.value as f64).max(0.0) * distance;
        let direction = (-(peak.v - reference.v)).atan2(peak.u - reference.u).to_degrees();
        let estimate = (direction - offset).to_radians() * k;
        sx += weight * estimate.cos();
        sy += weight * estimate.sin();
        peaks.push((peak, offset, distance));
    }
    let theta = if sx.hypot(sy) > 1e-9 { sy.atan2(sx).to_degrees() / k } else { fallback_theta };
    // On a symmetric object a keypoint sits at its place turned by any multiple of
    // the period: the nearest counts.
    let residual = peaks.iter().map(|(peak, offset, distance)| {
        (0..config.symmetry_order.max(1))
            .map(|j| {
                let at = (theta + *offset + f64::from(j) * 360.0 / k).to_radians();
                let (u, v) = (reference.u + *distance * at.cos(), reference.v - *distance * at.sin());
                (peak.u - u).hypot(peak.v - v)
            })
            .fold(f64::INFINITY, f64::min)
    });
    let residual = residual.reduce(f64::max);
    Ok(NetworkPose { pose: ImagePose::new(reference.u, reference.v, theta), keypoint_residual_px: residual })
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

    fn heatmap_config(offsets: Vec<f64>, distances: Vec<f64>) -> NetConfig {
        NetConfig {
            input_width: 64,
            input_height: 48,
            encoder_widths: [4; 5],
            decoder_widths: [8, 8, 4, 4],
            regression_widths: [4; 4],
            fc_hidden: [4, 4],
            coord_maps: true,
            auxiliary: true,
            heatmaps: 1 + offsets.len(),
            head: PoseHead::Heatmap,
            symmetry_order: 1,
            keypoint_offsets_deg: offsets,
            keypoint_distances_px: distances,
            heatmap_softmax: false,
        }
    }

    #[test]
    fn the_keypoint_residual_is_how_far_a_keypoint_lies_from_where_the_pose_puts_it() {
        // Annotated at θ = 0: one keypoint 12 px along the object's axis, one 10 px
        // across it (offsets 0° and 90°).
        let config = heatmap_config(vec![0.0, 90.0], vec![12.0, 10.0]);
        let (u, v) = (32.0, 24.0);
        let at = |r: f64, deg: f64| gaussian(48, 64, u + r * deg.to_radians().cos(), v - r * deg.to_radians().sin());
        let zeros = || Tensor::zeros([48, 64], (tch::Kind::Float, tch::Device::Cpu));
        // Turned 40°: both where the pose puts them.
        let agree = Tensor::stack(&[zeros(), gaussian(48, 64, u, v), at(12.0, 40.0), at(10.0, 130.0)], 0);
        let found = decode_maps(&agree, &config, 0.0).unwrap();
        assert!(found.keypoint_residual_px.unwrap() < 0.2, "{found:?}");
        assert!(pr3_types::angle_error_deg(found.pose.theta_deg, 40.0, 1) < 0.5, "{found:?}");
        // The second taken 30° off its place: the angle, a weighted mean of the two
        // votes (weights 12 and 10), lies between them, each keypoint about 2.8 px off it.
        let disagree = Tensor::stack(&[zeros(), gaussian(48, 64, u, v), at(12.0, 40.0), at(10.0, 160.0)], 0);
        let found = decode_maps(&disagree, &config, 0.0).unwrap();
        let residual = found.keypoint_residual_px.unwrap();
        assert!((2.3..3.4).contains(&residual), "residual {residual} px: {found:?}");
    }

    #[test]
    fn decodes_position_and_angle_from_keypoints() {
        // Annotated: reference (20, 20), keypoint 10 px along θ = 30°.
        let (t0, r) = (30.0f64, 10.0);
        let kp = (20.0 + r * t0.to_radians().cos(), 20.0 - r * t0.to_radians().sin());
        let (offsets, distances) = keypoint_geometry(&[(20.0, 20.0), kp], t0);
        assert!(offsets[0].abs() < 1e-9 && (distances[0] - r).abs() < 1e-9);
        let config = heatmap_config(offsets, distances);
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
        let found = decode_maps(&maps, &config, 0.0).unwrap();
        let pose = found.pose;
        // One keypoint fixes the angle by itself: only its distance can be off.
        assert!(found.keypoint_residual_px.unwrap() < 0.2, "{found:?}");
        assert!((pose.u - u).abs() < 0.01 && (pose.v - v).abs() < 0.01, "{pose:?}");
        assert!(pr3_types::angle_error_deg(pose.theta_deg, t, 1) < 0.5, "{pose:?}");
    }
}
