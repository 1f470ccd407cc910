//! Gauss-Newton steps on the correlation: the last refinement, converged.
//!
//! The coordinate ascent of `search.rs` moves one parameter at a time, and the pose's
//! parameters are coupled (the angle turns the template about the reference point,
//! which is not where its edges' weight lies, so the best angle moves the best
//! position): with a few rounds from a small stencil it stops short of the peak, by
//! up to degrees on the every-pixel level that only the last refinement reads (the
//! duck's val split: 1.16° mean angle error of its successes after one round, 0.87°
//! after four restarts of three). So the last refinement models the score instead, as
//! the enhanced correlation coefficient method does (Evangelidis & Psarakis 2008,
//! OpenCV's `findTransformECC`): the image linearised about the placement, each
//! sector's and channel's ZNCC a ratio of a linear and the root of a quadratic form in
//! the step, whose gradient and Hessian at the placement give a Newton step over all
//! four parameters at once.

use crate::pyramid::Plane;
use crate::scale::placement;
use crate::score::{score_placed_parallel, Placement};
use crate::template::{Sector, Template, TemplateLevel};
use nalgebra::{Matrix4, Vector4};
use rayon::prelude::*;

/// How many times a step that raised the score is doubled while it keeps raising
/// it (at most 8 × the model's step, itself within the caller's limit).
const MAX_DOUBLINGS: usize = 3;

/// The score's gradient and Hessian over (u, v, θ°, ln magnification), from the
/// image linearised about the placement.
struct Quadratic {
    gradient: Vector4<f64>,
    hessian: Matrix4<f64>,
}

/// Per sector and channel: the sums the ZNCC and its derivatives are made of.
#[derive(Default)]
struct ChannelSums {
    x: f64,
    xx: f64,
    tx: f64,
    /// Σ value·g, Σ w·g, Σ w·x·g and Σ w·g·gᵀ, g = ∂x/∂parameters.
    tg: Vector4<f64>,
    g: Vector4<f64>,
    xg: Vector4<f64>,
    gg: Matrix4<f64>,
}

/// The sectors on rayon's threads (the steps run alone, and this is most of their
/// time); their terms are added in the sectors' and channels' order, as one thread
/// would, so the model is bit for bit the serial sum's.
fn quadratic(level: &TemplateLevel, plane: &Plane, place: &Placement) -> Quadratic {
    let terms: Vec<Vec<(Vector4<f64>, Matrix4<f64>)>> =
        level.sectors.par_iter().filter(|s| s.usable).map(|sector| sector_terms(level, plane, place, sector)).collect();
    let (mut gradient, mut hessian) = (Vector4::zeros(), Matrix4::zeros());
    for (g, h) in terms.iter().flatten() {
        gradient += g;
        hessian += h;
    }
    let usable = f64::from(terms.len().max(1) as u32);
    Quadratic { gradient: gradient / usable, hessian: hessian / usable }
}

/// One sector's terms of the score's gradient and Hessian, one per channel that
/// counts, each already weighted by the channel's share (not yet by the sectors').
fn sector_terms(
    level: &TemplateLevel,
    plane: &Plane,
    place: &Placement,
    sector: &Sector,
) -> Vec<(Vector4<f64>, Matrix4<f64>)> {
    let mut terms = Vec::with_capacity(3);
    let mut sums: [ChannelSums; 3] = Default::default();
    for p in &level.points[sector.start..sector.end] {
        let ((x, y), jacobian) = place.locate(p);
        let [value, along_x, along_y] = plane.bilinear_with_gradient(x, y);
        let w = f64::from(p.weight);
        for (c, s) in sums.iter_mut().enumerate() {
            if sector.channel_weights[c] == 0.0 {
                continue;
            }
            let xi = f64::from(value[c]);
            let g = Vector4::from_fn(|k, _| {
                f64::from(along_x[c]) * f64::from(jacobian[k].0) + f64::from(along_y[c]) * f64::from(jacobian[k].1)
            });
            let t = f64::from(p.value[c]);
            s.x += w * xi;
            s.xx += w * xi * xi;
            s.tx += t * xi;
            s.tg += t * g;
            s.g += w * g;
            s.xg += (w * xi) * g;
            s.gg += (w * g) * g.transpose();
        }
    }
    let n = f64::from(sector.weight_sum);
    let total: f64 = sector.channel_weights.iter().map(|&c| f64::from(c)).sum();
    for (c, s) in sums.iter().enumerate() {
        let variance = s.xx - s.x * s.x / n;
        // As in the score: a flat patch and a flipped contrast count 0.
        if sector.channel_weights[c] == 0.0 || variance <= 1e-8 || s.tx <= 0.0 {
            continue;
        }
        // ZNCC(Δ) ≈ (T + aᵀΔ) / √(V + 2bᵀΔ + ΔᵀCΔ); its gradient and Hessian at 0.
        let (t, a) = (s.tx, s.tg);
        let b = s.xg - (s.x / n) * s.g;
        let cov = s.gg - (s.g * s.g.transpose()) / n;
        let root = variance.sqrt();
        let (v3, v5) = (variance * root, variance * variance * root);
        let weight = f64::from(sector.channel_weights[c]) / total;
        terms.push((
            weight * (a / root - (t / v3) * b),
            weight
                * (-(a * b.transpose() + b * a.transpose()) / v3 - (t / v3) * cov
                    + (3.0 * t / v5) * (b * b.transpose())),
        ));
    }
    terms
}

/// Newton steps from `p` = (u, v, θ°, ln magnification) on the finest level
/// (`level` is it or its every-pixel version, `plane` the image's finest level),
/// `at_p` its score: each the modelled peak, shrunk to within `limit` per parameter
/// (a parameter whose limit is 0 stays where it is),
/// then searched along: doubled while the score rises, halved once where it does not
/// rise at all; the magnification kept within ±`max_log_scale`. At most `iterations`
/// steps, fewer where one is lost or the model has no peak (a Hessian that is not
/// negative definite). The score is `score_placed`'s, as the search measures it.
pub(crate) fn newton_steps(
    template: &Template,
    level: &TemplateLevel,
    plane: &Plane,
    (p, at_p): ([f64; 4], f32),
    limit: [f64; 4],
    max_log_scale: f64,
    iterations: usize,
) -> ([f64; 4], f32) {
    let score = |q: &[f64; 4]| score_placed_parallel(level, plane, &placement(template, q));
    let (mut p, mut best) = (p, at_p);
    for _ in 0..iterations {
        let Quadratic { mut gradient, mut hessian } = quadratic(level, plane, &placement(template, &p));
        // A parameter whose limit is 0 is held: its row and column out of the step.
        for k in (0..4).filter(|&k| limit[k] == 0.0) {
            gradient[k] = 0.0;
            hessian.row_mut(k).fill(0.0);
            hessian.column_mut(k).fill(0.0);
            hessian[(k, k)] = -1.0;
        }
        let Some(cholesky) = (-hessian).cholesky() else { break };
        let mut step = cholesky.solve(&gradient);
        let over = (0..4).filter(|&k| limit[k] > 0.0).map(|k| step[k].abs() / limit[k]).fold(0.0, f64::max);
        if over > 1.0 {
            step /= over;
        }
        // The linearised image is sharper than the score over a step (texture,
        // noise), so the model's peak lies short of the score's: the step doubled
        // while the score rises, halved once where it does not.
        let at = |step: &Vector4<f64>| {
            let mut q: [f64; 4] = std::array::from_fn(|k| p[k] + step[k]);
            q[3] = q[3].clamp(-max_log_scale, max_log_scale);
            (q, score(&q))
        };
        let (q, s) = at(&step);
        let moved = if s > best {
            let mut moved = (q, s);
            for _ in 0..MAX_DOUBLINGS {
                step *= 2.0;
                let further = at(&step);
                if further.1 <= moved.1 {
                    break;
                }
                moved = further;
            }
            Some(moved)
        } else {
            Some(at(&(0.5 * step))).filter(|halved| halved.1 > best)
        };
        let Some((q, s)) = moved else { break };
        (p, best) = (q, s);
    }
    (p, best)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::pyramid::Pyramid;
    use crate::score::score_placed;
    use crate::AlignConfig;
    use image::{GrayImage, Luma, Rgb, RgbImage};
    use pr3_types::ImagePose;

    /// A 160 × 60 px block (times `magnification`) on a plain platform, its reference point at `pose`,
    /// shaded along and across it (so that every parameter changes the score); and
    /// its mask.
    fn block(pose: ImagePose, magnification: f64) -> (RgbImage, GrayImage) {
        let (s, c) = pose.theta_deg.to_radians().sin_cos();
        let mut image = RgbImage::from_pixel(320, 240, Rgb([90, 100, 120]));
        let mut mask = GrayImage::new(320, 240);
        for (x, y, p) in image.enumerate_pixels_mut() {
            let (du, dv) = (f64::from(x) + 0.5 - pose.u, f64::from(y) + 0.5 - pose.v);
            let (a, b) = ((c * du - s * dv) / magnification, (s * du + c * dv) / magnification);
            if a.abs() <= 80.0 && b.abs() <= 30.0 {
                let (along, across) = (a / 80.0, b / 30.0);
                *p = Rgb([
                    (190.0 + 40.0 * along) as u8,
                    (140.0 - 40.0 * across) as u8,
                    (80.0 + 20.0 * along * across) as u8,
                ]);
                mask.put_pixel(x, y, Luma([255]));
            }
        }
        (image, mask)
    }

    fn scene(truth: ImagePose, magnification: f64) -> (Template, Pyramid) {
        let cfg = AlignConfig::default();
        let annotated = ImagePose::new(160.0, 120.0, 20.0);
        let (image, mask) = block(annotated, 1.0);
        let template = Template::new(&image, &mask, annotated, 1, &cfg).unwrap();
        let (view, _) = block(truth, magnification);
        let pyramid = Pyramid::new(&view, None, template.features, template.finest, template.coarsest);
        (template, pyramid)
    }

    /// The score and the model at p (finest-level coordinates, θ in degrees).
    fn at(template: &Template, plane: &Plane, p: [f64; 4]) -> (f32, Quadratic) {
        let (level, place) = (template.level(template.finest), placement(template, &p));
        (score_placed(level, plane, &place), quadratic(level, plane, &place))
    }

    #[test]
    fn the_models_gradient_is_the_scores_slope() {
        let truth = ImagePose::new(170.0, 115.0, 32.0);
        let (template, pyramid) = scene(truth, 1.0);
        let plane = pyramid.level(template.finest);
        let scale = 0.5f64.powi(template.finest as i32);
        // Off the peak on every parameter, so that each slope is well away from 0.
        let p = [truth.u * scale + 0.6, truth.v * scale - 0.4, truth.theta_deg + 1.5, 0.015];
        let (_, model) = at(&template, plane, p);
        for (k, h) in [0.05, 0.05, 0.05, 0.001].into_iter().enumerate() {
            let shifted = |d: f64| {
                let mut q = p;
                q[k] += d;
                f64::from(at(&template, plane, q).0)
            };
            let slope = (shifted(h) - shifted(-h)) / (2.0 * h);
            let modelled = model.gradient[k];
            assert!(
                (modelled - slope).abs() <= 0.1 * slope.abs().max(1e-3),
                "parameter {k}: modelled {modelled}, measured {slope}"
            );
        }
    }

    /// Newton steps (4-pixel, 4-angle-step, 0.08 limits, the magnification within
    /// ±0.04, 6 at most) from the truth displaced by `off` (finest-level pixels, °,
    /// ln magnification) on a view `magnification` times the annotated size: the
    /// start's score, the end's, and where the end lies from the truth (native
    /// pixels, °, ln magnification).
    fn climb(magnification: f64, off: [f64; 4]) -> (f32, f32, [f64; 4]) {
        let truth = ImagePose::new(170.0, 115.0, 32.0);
        let (template, pyramid) = scene(truth, magnification);
        let k = template.finest;
        let plane = pyramid.level(k);
        let scale = 0.5f64.powi(k as i32);
        let at_truth = [truth.u * scale, truth.v * scale, truth.theta_deg, 0.0];
        let start: [f64; 4] = std::array::from_fn(|i| at_truth[i] + off[i]);
        let (at_start, _) = at(&template, plane, start);
        let limit = [4.0, 4.0, 4.0 * template.level(k).angle_step_deg, 0.08];
        let (p, score) = newton_steps(&template, template.level(k), plane, (start, at_start), limit, 0.04, 6);
        let error = std::array::from_fn(|i| (p[i] - at_truth[i]) / if i < 2 { scale } else { 1.0 });
        (at_start, score, error)
    }

    #[test]
    fn the_steps_climb_to_the_peak_from_a_pose_off_on_every_parameter() {
        let (at_start, score, error) = climb(1.0, [0.8, -0.7, -1.2, 0.02]);
        assert!(score > at_start, "{score} against {at_start}");
        assert!(error[0].hypot(error[1]) < 0.25, "{error:?}");
        assert!(error[2].abs() < 0.15 && error[3].abs() < 0.005, "{error:?}");
    }

    #[test]
    fn a_plate_over_one_end_is_left_out_of_the_steps() {
        let truth = ImagePose::new(170.0, 115.0, 32.0);
        let (template, _) = scene(truth, 1.0);
        // A blue plate over the block's right end and the platform beyond it.
        let (mut view, _) = block(truth, 1.0);
        let (s, c) = truth.theta_deg.to_radians().sin_cos();
        for (x, y, p) in view.enumerate_pixels_mut() {
            let (du, dv) = (f64::from(x) + 0.5 - truth.u, f64::from(y) + 0.5 - truth.v);
            let (a, b) = (c * du - s * dv, s * du + c * dv);
            if a > 40.0 && b.abs() < 50.0 {
                *p = Rgb([40, 60, 160]);
            }
        }
        let k = template.finest;
        let pyramid = Pyramid::new(&view, None, template.features, k, template.coarsest);
        let plane = pyramid.level(k);
        let scale = 0.5f64.powi(k as i32);
        let start = [truth.u * scale + 0.5, truth.v * scale - 0.4, truth.theta_deg + 0.8, 0.0];
        let level = template.last_refinement_level();
        let each = crate::score::sector_scores(level, plane, &placement(&template, &start));
        let hidden = crate::scale::hidden_sectors(&each);
        let count = hidden.iter().filter(|&&h| h).count();
        assert!(count >= 1 && count < hidden.len(), "{hidden:?}");
        // Where the ends lie from the truth: native pixels and degrees.
        let error =
            |p: [f64; 4]| ((p[0] / scale - truth.u).hypot(p[1] / scale - truth.v), (p[2] - truth.theta_deg).abs());
        let limit = [4.0, 4.0, 4.0 * template.level(k).angle_step_deg, 0.08];
        let all = score_placed(level, plane, &placement(&template, &start));
        let (with_all, _) = newton_steps(&template, level, plane, (start, all), limit, 0.04, 3);
        let found = crate::scale::refine_scale(&template, plane, &candidate(start), false);
        let c = &found.candidate;
        let (position, angle) = error([c.u, c.v, c.theta, 0.0]);
        let (position_all, angle_all) = error(with_all);
        // With the plate's sector the steps end 0.7 px and 0.7° off, without it
        // 0.11 px and 0.10° (measured: the smooth block's slices, half as wide,
        // tell the angle less well than its four sectors).
        let against =
            format!("{position} px, {angle}° against {position_all} px, {angle_all}° with the plate's sector");
        assert!(position < 0.25 && angle < 0.2, "{against}");
        assert!(angle < angle_all && position < position_all, "{against}");
    }

    fn candidate(p: [f64; 4]) -> crate::search::Candidate {
        crate::search::Candidate { u: p[0], v: p[1], theta: p[2], score: 0.0 }
    }

    #[test]
    fn the_magnification_stops_at_its_bound_where_the_view_is_larger() {
        // The view 8 % larger than the annotated one, beyond the bound of 4 %.
        let (at_start, score, error) = climb(1.08, [0.0; 4]);
        assert!(score > at_start, "{score} against {at_start}");
        assert!(error[3] > 0.03 && error[3] <= 0.04, "{error:?}");
    }
}
