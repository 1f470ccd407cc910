//! Deciding a near-symmetric object's angle from the part of its view that breaks
//! the symmetry (`Template::asymmetric`: a mug's handle), once the whole view has
//! found the position; and, where that part is not seen, the likeliest angle for it.

use crate::pyramid::Plane;
use crate::score::{score_continuous, Parallax, Placement};
use crate::search::{refine_axes, Candidate, MARGIN_TURN_DEG};
use crate::template::{Template, TemplateLevel};
use pr3_types::angle_error_deg;

/// The angle at `best`'s position decided by the asymmetric `part` alone: every
/// angle of the period in steps of twice the part's angle step, the best refined by
/// parabola; then the position refined at that angle with the whole template (whose
/// score the result carries). Also how the part judges it. Where the part scores
/// under `min_part_score` it is not in view, and the angle is where it is most
/// likely hidden instead ([`hidden_part_angle`]).
pub(crate) fn angle_from_part(
    template: &Template,
    part: &TemplateLevel,
    plane: &Plane,
    best: &Candidate,
    min_part_score: f32,
) -> (Candidate, PartJudgement) {
    let k = template.finest;
    let theta0 = template.pose.theta_deg;
    let mut parallax = template.parallax_at(k, best.u, best.v);
    if let Some(offset) = template.parallax.asymmetric_offset {
        // The part (a handle) stands at its own height, its ring with it.
        parallax = Parallax { offset: offset as f32, gamma: [0.0; 2], silhouette: None, ..parallax };
    }
    let part_score = |t: f64| score_continuous(part, plane, best.u, best.v, t - theta0, &parallax);
    let period = 360.0 / f64::from(template.symmetry_order);
    let n = (period / (2.0 * part.angle_step_deg)).ceil() as usize;
    let sweep: Vec<(f64, f32)> = (0..n)
        .map(|j| {
            let theta = best.theta + j as f64 * period / n as f64;
            (theta, part_score(theta))
        })
        .collect();
    let &(theta, score) = sweep.iter().max_by(|a, b| a.1.total_cmp(&b.1)).expect("the sweep has angles");
    let start = Candidate { theta, score, ..*best };
    let turned = refine_axes(&start, [0.0, 0.0, part.angle_step_deg], &[2], |_, _, t| part_score(t));
    let rival = sweep
        .iter()
        .filter(|(t, _)| angle_error_deg(*t, turned.theta, template.symmetry_order) >= MARGIN_TURN_DEG)
        .map(|&(_, s)| s)
        .fold(-1.0, f32::max);
    let judged = PartJudgement { score: turned.score, margin: turned.score - rival };
    let hidden = (turned.score < min_part_score)
        .then(|| {
            let angles: Vec<f64> = sweep.iter().map(|&(t, _)| t).collect();
            hidden_part_angle(template, part, plane, best, &parallax, &angles)
        })
        .flatten();
    let turned = hidden.map_or(turned, |theta| Candidate { theta, ..turned });
    let level = template.level(k);
    let whole =
        |u: f64, v: f64, t: f64| score_continuous(level, plane, u, v, t - theta0, &template.parallax_at(k, u, v));
    let at_angle = Candidate { score: whole(turned.u, turned.v, turned.theta), ..turned };
    (refine_axes(&at_angle, [0.5, 0.5, 0.0], &[0, 1], whole), judged)
}

/// The asymmetric part's score at the angle it chose, and that score less the
/// best of its sweep at least `MARGIN_TURN_DEG` away.
#[derive(Clone, Copy)]
pub(crate) struct PartJudgement {
    pub(crate) score: f32,
    pub(crate) margin: f32,
}

/// Smoothing of the hidden part's profile over angle, degrees either way.
const HIDDEN_SMOOTH_DEG: f64 = 10.0;

/// Where the part most likely is when it is not seen: not where the image shows
/// plain platform. The platform's look is the per-channel median of the whole
/// template's outline ring at the pose found (platform beside the body, mostly in
/// view). For each of `angles` (evenly spaced over the period), how unlike the
/// platform the image is under the part's own points (the median over them of the
/// channel-weighted feature distance), smoothed over ±10°; the answer is the middle
/// of the run of angles around the most unlike one that stay above half of it. An
/// occluder over the part covers such a run, the part may be anywhere in it, and its
/// middle is the guess whose worst case is least wrong. `None` where the whole
/// period is one run (nothing tells platform from the rest).
fn hidden_part_angle(
    template: &Template,
    part: &TemplateLevel,
    plane: &Plane,
    best: &Candidate,
    parallax: &Parallax,
    angles: &[f64],
) -> Option<f64> {
    let k = template.finest;
    let theta0 = template.pose.theta_deg;
    let weights = part.sectors[0].channel_weights;
    let level = template.level(k);
    let whole_parallax = template.parallax_at(k, best.u, best.v);
    let outline = Placement::new(best.u, best.v, best.theta - theta0, &whole_parallax);
    let ring: Vec<[f32; 4]> = level.points.iter().filter(|p| p.ring).map(|p| outline.sample(plane, p)).collect();
    if ring.is_empty() {
        return None;
    }
    let platform: [f32; 3] = std::array::from_fn(|c| median(ring.iter().map(|x| x[c]).collect()));
    let unlike: Vec<f32> = angles
        .iter()
        .map(|&theta| {
            let place = Placement::new(best.u, best.v, theta - theta0, parallax);
            let distances = part
                .points
                .iter()
                .filter(|p| !p.ring)
                .map(|p| {
                    let x = place.sample(plane, p);
                    (0..3).map(|c| weights[c] * (x[c] - platform[c]).abs()).sum()
                })
                .collect();
            median(distances)
        })
        .collect();
    let n = angles.len();
    let step = 360.0 / f64::from(template.symmetry_order) / n as f64;
    let half = (HIDDEN_SMOOTH_DEG / step).round() as isize;
    let at = |i: isize| i.rem_euclid(n as isize) as usize;
    let smooth: Vec<f32> = (0..n as isize)
        .map(|i| (-half..=half).map(|d| unlike[at(i + d)]).sum::<f32>() / (2 * half + 1) as f32)
        .collect();
    let peak = (0..n).max_by(|&a, &b| smooth[a].total_cmp(&smooth[b]))? as isize;
    let floor = 0.5 * smooth[peak as usize];
    let (mut lo, mut hi) = (peak, peak);
    while smooth[at(lo - 1)] > floor && hi - lo + 1 < n as isize {
        lo -= 1;
    }
    while smooth[at(hi + 1)] > floor && hi - lo + 1 < n as isize {
        hi += 1;
    }
    if hi - lo + 1 >= n as isize {
        return None;
    }
    Some(angles[0] + 0.5 * (lo + hi) as f64 * step)
}

/// The median of `values` (the upper one of an even count); 0 for none.
fn median(mut values: Vec<f32>) -> f32 {
    if values.is_empty() {
        return 0.0;
    }
    let mid = values.len() / 2;
    *values.select_nth_unstable_by(mid, f32::total_cmp).1
}
