//! Decoding the auxiliary branch's heatmaps into a pose (the heatmap head).
//!
//! The reference point's heatmap gives (u, v) with sub-pixel precision. Each
//! keypoint's heatmap is read as a likelihood of the object's angle: its mass on
//! the ring where that keypoint can lie (at its annotated distance from the
//! reference point), binned by the angle its direction implies (less its annotated
//! offset, on the symmetry period). The keypoints are taken as independent, so the
//! angle is where the product of their likelihoods peaks.
//!
//! Why not each keypoint's peak: a network unsure of the angle spreads a keypoint
//! over an arc, or a whole ring, around the reference point (the duck's beak and
//! tail after the quick preset); the peak of such a ring lies anywhere on it, and
//! a mean of peaks is ruled by whichever ring is flattest. A block's corner drawn
//! as an arc over the whole end is off by the corner's offset at its peak, but
//! puts the end's direction where the other keypoints agree. The network's own SR
//! on the five val splits, peaks → likelihoods (bench/RESULTS.md, session 20):
//! 0-15 → 4-19 % after the quick preset, 2-61 → 17-85 % after 5000 softmax steps;
//! the aligned poses do not change (the alignment searches every angle).

use crate::preprocess::tensor_to_frame;
use crate::{NetConfig, NetError};
use pr3_types::peak::{find_peak, Peak};
use pr3_types::{GrayFrame, ImagePose};
use tch::Tensor;

/// Width of an angle bin of the likelihoods, degrees of the turn times the
/// symmetry order.
const BIN_DEG: f64 = 5.0;
const BINS: usize = (360.0 / BIN_DEG) as usize;
/// Bins either way of a box that smooths each keypoint's likelihood: a keypoint a
/// pixel off its place at 12 px moves its direction by about 5°.
const SMOOTH_BINS: usize = 2;
/// The least likelihood of a bin, as a share of the uniform one: a keypoint whose
/// mass misses an angle (hidden, or drawn on a look-alike) makes it unlikely, but
/// does not veto it alone.
const FLOOR_OF_UNIFORM: f64 = 0.1;
/// Mean-shift steps that make the angle precise: at most this many, and none
/// once a step moves it less than the tolerance.
const MEAN_SHIFT_STEPS: usize = 30;
const MEAN_SHIFT_TOLERANCE_DEG: f64 = 0.01;

/// Decodes one sample's maps (C×h×w: foreground, reference point, keypoints) into
/// a pose in input pixels. `fallback_theta` is used when no keypoint has mass on
/// its ring.
pub fn decode_maps(maps: &Tensor, config: &NetConfig, fallback_theta: f64) -> Result<ImagePose, NetError> {
    let reference = find_peak(&tensor_to_frame(&maps.get(1)), 2)
        .ok_or_else(|| NetError::InvalidInput("the reference point's heatmap is empty".into()))?;
    let k = config.symmetry_order.max(1);
    let rings: Vec<Vec<(f64, f64)>> = (config.keypoint_offsets_deg.iter().zip(&config.keypoint_distances_px))
        .enumerate()
        .map(|(i, (offset, distance))| {
            ring_mass(&tensor_to_frame(&maps.get(2 + i as i64)), &reference, *offset, *distance, k)
        })
        .collect();
    let mut log_likelihood = [0.0f64; BINS];
    let mut any = false;
    for likelihood in rings.iter().filter_map(|ring| angle_likelihood(ring)) {
        for (sum, l) in log_likelihood.iter_mut().zip(likelihood) {
            *sum += l.ln();
        }
        any = true;
    }
    let theta =
        if any { refined_angle(&rings, most_likely_angle(&log_likelihood)) / f64::from(k) } else { fallback_theta };
    Ok(ImagePose::new(reference.u, reference.v, theta))
}

/// A keypoint's heatmap mass on its ring (|r − distance| ≤ max(2 px, distance / 2)
/// around the reference point): (the angle its direction implies, degrees times
/// the symmetry order `k` in [0, 360), the mass) per pixel.
fn ring_mass(frame: &GrayFrame, reference: &Peak, offset: f64, distance: f64, k: u32) -> Vec<(f64, f64)> {
    let half_width = (0.5 * distance).max(2.0);
    let mut ring = Vec::new();
    for y in 0..frame.height {
        for x in 0..frame.width {
            let value = f64::from(frame.at(x, y));
            let (du, dv) = (f64::from(x) + 0.5 - reference.u, f64::from(y) + 0.5 - reference.v);
            let r = du.hypot(dv);
            // The reference point's own pixel has no direction.
            if value > 0.0 && r > 1.0 && (r - distance).abs() <= half_width {
                ring.push(((((-dv).atan2(du).to_degrees() - offset) * f64::from(k)).rem_euclid(360.0), value));
            }
        }
    }
    ring
}

/// One keypoint's likelihood of the angle per bin: its ring's mass binned,
/// normalised, smoothed and floored; `None` where the ring has no mass.
fn angle_likelihood(ring: &[(f64, f64)]) -> Option<[f64; BINS]> {
    let mut mass = [0.0f64; BINS];
    for &(angle, value) in ring {
        mass[(angle / BIN_DEG) as usize % BINS] += value;
    }
    let total: f64 = mass.iter().sum();
    if total <= 0.0 {
        return None;
    }
    let floor = FLOOR_OF_UNIFORM / BINS as f64;
    let window = (2 * SMOOTH_BINS + 1) as f64;
    Some(std::array::from_fn(|j| {
        let near = (0..=2 * SMOOTH_BINS).map(|d| mass[(j + BINS + d - SMOOTH_BINS) % BINS]).sum::<f64>();
        near / window / total + floor
    }))
}

/// The centre of the bin where `log_likelihood` peaks, degrees times the symmetry
/// order.
fn most_likely_angle(log_likelihood: &[f64; BINS]) -> f64 {
    let best = (0..BINS).max_by(|&a, &b| log_likelihood[a].total_cmp(&log_likelihood[b])).expect("bins");
    (best as f64 + 0.5) * BIN_DEG
}

/// The most likely angle made precise: mean shift on every ring's mass, with a
/// Gaussian kernel as wide as the smoothing box, from the best bin to the nearest
/// mode (the bins are a pixel grid's uneven samples of the direction, and a flat
/// window jumps over whole pixels: either leaves a clean blob a degree or two off).
fn refined_angle(rings: &[Vec<(f64, f64)>], mode: f64) -> f64 {
    let width = SMOOTH_BINS as f64 * BIN_DEG;
    // Beyond three kernel widths a pixel weighs under 1 % of one at the centre. The
    // shift from the best bin's centre to its mode is a fraction of a width on a
    // peak, so the pixels that can count are picked once, a width beyond the reach.
    let reach = 3.0 * width;
    let points: Vec<(f64, f64, f64)> = rings
        .iter()
        .flatten()
        .filter(|(angle, _)| pr3_types::angle_error_deg(*angle, mode, 1) <= reach + width)
        .map(|&(angle, value)| (angle, value * angle.to_radians().cos(), value * angle.to_radians().sin()))
        .collect();
    let mut centre = mode;
    for _ in 0..MEAN_SHIFT_STEPS {
        let (mut sx, mut sy) = (0.0f64, 0.0f64);
        for &(angle, x, y) in &points {
            let d = pr3_types::wrap_deg_signed(angle - centre);
            if d.abs() <= reach {
                let weight = (-0.5 * (d / width).powi(2)).exp();
                sx += weight * x;
                sy += weight * y;
            }
        }
        if sx.hypot(sy) == 0.0 {
            break;
        }
        let mean = sy.atan2(sx).to_degrees();
        let moved = pr3_types::wrap_deg_signed(mean - centre).abs();
        centre = mean;
        if moved < MEAN_SHIFT_TOLERANCE_DEG {
            break;
        }
    }
    centre.rem_euclid(360.0)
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
    fn a_keypoint_drawn_as_a_ring_leaves_the_angle_to_the_others() {
        // Annotated at θ = 0: keypoint 0 lies 12 px along the axis, keypoint 1 10 px
        // across it. The network is sure of keypoint 1 only (a blob, the object turned
        // 75°) and spreads keypoint 0 over its whole ring, every point of it as high
        // as the blob: a mean of peaks would take a random point of the ring.
        let config = heatmap_config(vec![0.0, 90.0], vec![12.0, 10.0]);
        let (u, v, t) = (31.2, 23.7, 75.0f64);
        let ys = Tensor::arange(48, (tch::Kind::Float, tch::Device::Cpu)).view([48, 1]) + 0.5 - v;
        let xs = Tensor::arange(64, (tch::Kind::Float, tch::Device::Cpu)).view([1, 64]) + 0.5 - u;
        let ring = (-((ys.square() + xs.square()).sqrt() - 12.0).square() / 8.0).exp();
        let across = (t + 90.0).to_radians();
        let blob = gaussian(48, 64, u + 10.0 * across.cos(), v - 10.0 * across.sin());
        let zeros = Tensor::zeros([48, 64], (tch::Kind::Float, tch::Device::Cpu));
        let maps = Tensor::stack(&[zeros, gaussian(48, 64, u, v), ring, blob], 0);
        let pose = decode_maps(&maps, &config, 0.0).unwrap();
        assert!(pr3_types::angle_error_deg(pose.theta_deg, t, 1) < 1.0, "{pose:?}");
    }

    #[test]
    fn a_block_with_two_alike_ends_decodes_on_its_half_turn() {
        // Symmetry order 2: the keypoint is drawn at both of its turned copies.
        let config = NetConfig { symmetry_order: 2, ..heatmap_config(vec![0.0], vec![12.0]) };
        let (u, v, t) = (30.6, 24.2, 160.0f64);
        let copy = |deg: f64| gaussian(48, 64, u + 12.0 * deg.to_radians().cos(), v - 12.0 * deg.to_radians().sin());
        let zeros = Tensor::zeros([48, 64], (tch::Kind::Float, tch::Device::Cpu));
        let maps = Tensor::stack(&[zeros, gaussian(48, 64, u, v), copy(t) + copy(t + 180.0)], 0);
        let pose = decode_maps(&maps, &config, 0.0).unwrap();
        assert!(pr3_types::angle_error_deg(pose.theta_deg, t, 2) < 0.5, "{pose:?}");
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
        let pose = decode_maps(&maps, &config, 0.0).unwrap();
        assert!((pose.u - u).abs() < 0.01 && (pose.v - v).abs() < 0.01, "{pose:?}");
        assert!(pr3_types::angle_error_deg(pose.theta_deg, t, 1) < 0.5, "{pose:?}");
    }
}
