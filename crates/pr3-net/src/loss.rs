//! Training losses: pose smooth-L1 with the angle on the circle (eq. 2), map MSE
//! (eq. 3-4), the adaptive weighted loss (eq. 5) and translation consistency (eq. 7).

use tch::{nn, Kind, Reduction, Tensor};

/// The angle difference `predicted − target` in degrees, wrapped into
/// [−P/2, P/2) with the symmetry period P = 360/k, so a symmetric answer (or one
/// across 0/360) costs nothing extra.
pub fn angle_difference_deg(predicted: &Tensor, target: &Tensor, symmetry_order: u32) -> Tensor {
    let period = 360.0 / symmetry_order.max(1) as f64;
    let d = predicted - target;
    // `floor` has zero gradient, so the wrap passes the gradient of `d` unchanged.
    &d - ((&d / period) + 0.5).floor() * period
}

/// Per-sample smooth-L1 summed over (u, v, θ): eq. 2 for N×3 poses (input pixels
/// and degrees). Returns the batch mean.
pub fn pose_loss(predicted: &Tensor, target: &Tensor, symmetry_order: u32) -> Tensor {
    let duv = predicted.narrow(1, 0, 2) - target.narrow(1, 0, 2);
    let dtheta = angle_difference_deg(&predicted.narrow(1, 2, 1), &target.narrow(1, 2, 1), symmetry_order);
    let diffs = Tensor::cat(&[duv, dtheta], 1);
    diffs
        .smooth_l1_loss(&diffs.zeros_like(), Reduction::None, 1.0)
        .sum_dim_intlist(1, false, Kind::Float)
        .mean(Kind::Float)
}

/// MSE between predicted and target maps (eq. 3-4). With `positive_weight` > 0
/// each pixel is weighted by 1 + positive_weight·target, so that a small Gaussian
/// peak is not drowned by the empty rest of the map; 0 is the paper's plain MSE.
pub fn map_loss(predicted: &Tensor, target: &Tensor, positive_weight: f64) -> Tensor {
    if positive_weight <= 0.0 {
        return predicted.mse_loss(target, Reduction::Mean);
    }
    let weight = target.clamp_min(0.0) * positive_weight + 1.0;
    ((predicted - target).square() * weight).mean(Kind::Float)
}

/// Cross-entropy between each heatmap channel's spatial softmax (`logits`,
/// N×K×H×W) and the target Gaussian normalised to a distribution: the map is asked
/// where the point is, all its pixels competing, rather than to draw the Gaussian's
/// height at every pixel (MSE, whose empty majority drowns the small peak and
/// learns slowly). Channels whose target is empty (a keypoint outside the frame)
/// are left out. Returns the mean over the channels kept.
pub fn spatial_softmax_loss(logits: &Tensor, target: &Tensor) -> Tensor {
    let size = logits.size();
    let (n, k) = (size[0], size[1]);
    let log_p = logits.reshape([n, k, -1]).log_softmax(-1, Kind::Float);
    let t = target.reshape([n, k, -1]).clamp_min(0.0);
    let mass = t.sum_dim_intlist(-1, true, Kind::Float);
    let kept = mass.gt(1e-3).to_kind(Kind::Float).squeeze_dim(-1);
    let cross_entropy = -(t / mass.clamp_min(1e-6) * log_p).sum_dim_intlist(-1, false, Kind::Float);
    (cross_entropy * &kept).sum(Kind::Float) / kept.sum(Kind::Float).clamp_min(1.0)
}

/// Translation consistency (eq. 7): `shifted` is the output for the image moved
/// by (Δu, Δv) (N×2, input pixels), so u0 should equal u1 − Δu, v0 = v1 − Δv and
/// θ0 = θ1.
pub fn consistency_loss(original: &Tensor, shifted: &Tensor, shift: &Tensor, symmetry_order: u32) -> Tensor {
    let expected_uv = shifted.narrow(1, 0, 2) - shift;
    let expected = Tensor::cat(&[expected_uv, shifted.narrow(1, 2, 1)], 1);
    pose_loss(original, &expected, symmetry_order)
}

/// The adaptive weighted loss of eq. 5: L = Σ L_i / σ_i² + Σ log(1 + σ_i²), with
/// σ learned and initialised at 1.0.
#[derive(Debug)]
pub struct AdaptiveWeights {
    sigma: Tensor,
}

impl AdaptiveWeights {
    /// Creates `count` weights under `path` (saved with the model, as `sigma`).
    pub fn new(path: &nn::Path, count: i64) -> Self {
        Self { sigma: path.var("sigma", &[count], nn::Init::Const(1.0)) }
    }

    /// Combines the task losses (one per σ).
    pub fn combine(&self, losses: &[Tensor]) -> Tensor {
        let var = self.sigma.square();
        losses
            .iter()
            .enumerate()
            .map(|(i, loss)| {
                let vi = var.get(i as i64);
                loss / &vi + (vi + 1.0).log()
            })
            .reduce(|a, b| a + b)
            .expect("at least one loss")
    }

    /// One loss scaled by its weight 1/σ_i² alone, without the regulariser: for
    /// extra terms that should weigh like task i (such as its consistency term).
    pub fn scale(&self, index: i64, loss: &Tensor) -> Tensor {
        loss / self.sigma.get(index).square()
    }

    /// The current σ values.
    pub fn sigmas(&self) -> Vec<f64> {
        Vec::<f64>::try_from(self.sigma.to_kind(Kind::Double).detach()).unwrap_or_default()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn t(v: &[f32], rows: i64) -> Tensor {
        Tensor::from_slice(v).view([rows, -1])
    }

    #[test]
    fn angle_wraps_and_respects_symmetry() {
        let d = angle_difference_deg(&t(&[359.0, 1.0, 190.0], 3), &t(&[1.0, 359.0, 10.0], 3), 1);
        let d: Vec<f32> = Vec::try_from(d.view([-1])).unwrap();
        assert_eq!(d, vec![-2.0, 2.0, -180.0]);
        let d2 = angle_difference_deg(&t(&[190.0, 95.0], 2), &t(&[10.0, 0.0], 2), 2);
        let d2: Vec<f32> = Vec::try_from(d2.view([-1])).unwrap();
        assert_eq!(d2, vec![0.0, -85.0]);
    }

    #[test]
    fn pose_loss_matches_hand_computation() {
        // du = 0.5 (quadratic zone: 0.5·0.25 = 0.125), dv = -3 (linear: 2.5),
        // dθ = 359 - 1 wraps to -2 (linear: 1.5). Second sample exact.
        let pred = t(&[10.5, 20.0, 359.0, 5.0, 5.0, 90.0], 2);
        let target = t(&[10.0, 23.0, 1.0, 5.0, 5.0, 90.0], 2);
        let loss = pose_loss(&pred, &target, 1).double_value(&[]);
        assert!((loss - (0.125 + 2.5 + 1.5) / 2.0).abs() < 1e-6, "loss {loss}");
    }

    #[test]
    fn map_loss_plain_and_weighted() {
        let pred = t(&[0.0, 0.5], 1);
        let target = t(&[1.0, 0.5], 1);
        assert!((map_loss(&pred, &target, 0.0).double_value(&[]) - 0.5).abs() < 1e-6);
        // Weighted: pixel 0 has weight 1 + 4·1 = 5 → (5·1 + 0) / 2.
        assert!((map_loss(&pred, &target, 4.0).double_value(&[]) - 2.5).abs() < 1e-6);
    }

    #[test]
    fn spatial_softmax_loss_is_least_at_the_target_and_skips_empty_channels() {
        // One 1×2×3×3 target: channel 0 a peak at the centre, channel 1 empty (a
        // keypoint outside the frame).
        let mut peak = vec![0.0f32; 9];
        peak[4] = 1.0;
        let target = Tensor::from_slice(&[peak.clone(), vec![0.0; 9]].concat()).view([1, 2, 3, 3]);
        let logits = |centre: f32, other: f32| {
            let mut c0 = vec![0.0f32; 9];
            c0[4] = centre;
            Tensor::from_slice(&[c0, vec![other; 9]].concat()).view([1, 2, 3, 3])
        };
        let at = |centre, other| spatial_softmax_loss(&logits(centre, other), &target).double_value(&[]);
        // Uniform: −log(1/9); a sharper peak at the target costs less, whatever the
        // empty channel says.
        assert!((at(0.0, 0.0) - 9f64.ln()).abs() < 1e-5, "{}", at(0.0, 0.0));
        assert!(at(5.0, 0.0) < at(1.0, 0.0) && at(1.0, 0.0) < at(0.0, 0.0));
        assert!((at(5.0, 0.0) - at(5.0, 7.0)).abs() < 1e-9);
        // The peak anywhere else costs more than uniform.
        let mut wrong = vec![0.0f32; 9];
        wrong[0] = 5.0;
        let off = Tensor::from_slice(&[wrong, vec![0.0; 9]].concat()).view([1, 2, 3, 3]);
        assert!(spatial_softmax_loss(&off, &target).double_value(&[]) > at(0.0, 0.0));
    }

    #[test]
    fn consistency_sign_convention() {
        // The shifted image's object is Δ further right/down: a consistent network
        // answers u1 = u0 + Δu, and that must cost nothing.
        let original = t(&[50.0, 40.0, 30.0], 1);
        let shift = t(&[7.0, -4.0], 1);
        let consistent = t(&[57.0, 36.0, 30.0], 1);
        let wrong_sign = t(&[43.0, 44.0, 30.0], 1);
        assert!(consistency_loss(&original, &consistent, &shift, 1).double_value(&[]).abs() < 1e-9);
        assert!(consistency_loss(&original, &wrong_sign, &shift, 1).double_value(&[]) > 10.0);
    }

    #[test]
    fn adaptive_weights_start_as_plain_sum_plus_log2() {
        let vs = nn::VarStore::new(tch::Device::Cpu);
        let awl = AdaptiveWeights::new(&vs.root(), 3);
        let losses = [Tensor::from(1.0f32), Tensor::from(2.0f32), Tensor::from(3.0f32)];
        let total = awl.combine(&losses).double_value(&[]);
        assert!((total - (6.0 + 3.0 * 2f64.ln())).abs() < 1e-5, "total {total}");
        assert_eq!(awl.sigmas(), vec![1.0, 1.0, 1.0]);
    }
}
