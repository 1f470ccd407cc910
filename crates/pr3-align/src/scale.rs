//! The last refinement: the view's magnification, free.
//!
//! The camera's height above the platform changes from image to image (the data
//! sets jitter it), and with it the object's size in the image by a few per cent.
//! A template of the annotated view's size fitted to a larger or smaller view
//! settles where its strongest features line up, the rest of it a few per cent
//! off: the position (and, for features off the reference point's axes, the angle)
//! is pulled toward them. So the found pose is refined once more with the
//! template's offsets scaled about its reference point as well.

use crate::newton::newton_steps;
use crate::pyramid::Plane;
use crate::score::{mean_score, score_placed, sector_scores, Placement};
use crate::search::{ascend, Candidate};
use crate::template::{Template, TemplateLevel};

/// Stencil of the magnification (its logarithm): the ascent reaches 1.75 stencils,
/// 3.5 %, and no farther, so a view it cannot explain does not swell the template
/// over its surroundings.
const LOG_SCALE_STEP: f64 = 0.02;

/// How far the last refinement may take the magnification, either way (its
/// logarithm): the coordinate ascent's reach (1.75 stencils) and a little more.
const MAX_LOG_SCALE: f64 = 2.0 * LOG_SCALE_STEP;

/// Newton steps of the last refinement, each at most `NEWTON_LIMIT` pixels, angle
/// steps and magnification stencils before its line search. Chosen on the dev
/// objects' val splits (bench/RESULTS.md, session 33): the duck's successes' mean
/// angle error 1.16° with the one round of coordinate ascent on every pixel that this
/// replaces, 0.95 / 0.89 / 0.85° after 2 / 3 / 5 steps; jenga's 0.098 → 0.090 /
/// 0.089 / 0.089°; shape_a's and shape_b's, whose sub-grid peak lies nearer the
/// dense one, within 0.01 px and 0.01° of before either way (the mug's angle is its
/// handle's, see below). The limit was not varied once the line search was in
/// (before it, limits of 1 and 3 gave the duck the same poses: the model's step
/// stays inside either).
const NEWTON_ITERATIONS: usize = 3;
const NEWTON_LIMIT: f64 = 4.0;

/// A sector (pie slice of the template about its reference point, see
/// `score::combine`) that correlates at under this share of the best sector's level
/// where the sub-grid's ascent ended is taken for hidden (a plate or bar over that
/// side of the object), and the Newton steps leave that side out. The occluder's
/// edges and colours pull the pose in that sector's correlation: on jenga's val
/// split the partly hidden blocks' correct angles averaged 0.29° against 0.06° for
/// the unhidden ones. The unhidden blocks' sectors correlate at 0.8-0.95, the hidden
/// ones' at 0.1-0.6. Chosen on the dev objects' val splits (bench/RESULTS.md,
/// session 34; successes' mean angle error): jenga 0.091 → 0.074°, the duck 0.883 →
/// 0.788°, shape_b 0.443 → 0.428° (its position 0.514 → 0.516 px), shape_a 0.233 →
/// 0.237° (a hair worse: its 10 hidden views move ±0.3° either way; its position
/// 0.291 → 0.284 px). The four sectors themselves with theirs left out:
/// jenga 0.086°, the duck 0.853°, at 0.6 or 0.7 × the best jenga's 0.079 / 0.072°
/// but the duck's 0.905 / 1.005° (a duck's sector carries more of its angle).
const HIDDEN_SECTOR_SHARE: f32 = 0.5;

/// Which of the sectors whose scores are `each` ([`sector_scores`]) correlate at
/// under `HIDDEN_SECTOR_SHARE` × the best sector's level.
pub(crate) fn hidden_sectors(each: &[Option<f32>]) -> Vec<bool> {
    let best = each.iter().flatten().copied().fold(f32::NEG_INFINITY, f32::max);
    each.iter().map(|z| z.is_some_and(|z| z < HIDDEN_SECTOR_SHARE * best)).collect()
}

/// The refined candidate (finest-level coordinates) and the magnification found.
pub(crate) struct Scaled {
    pub candidate: Candidate,
    pub scale: f64,
}

/// The template placed at p = [u, v, θ°, ln magnification] on the finest level,
/// with the parallax where it stands.
pub(crate) fn placement(template: &Template, p: &[f64; 4]) -> Placement {
    let parallax = template.parallax_at(template.finest, p[0], p[1]);
    Placement::magnified(p[0], p[1], p[2] - template.pose.theta_deg, p[3].exp(), &parallax)
}

/// `c` (on `plane`, the finest level, rigid) refined with the magnification free;
/// its score is the magnified template's. With `turn_fixed` (the angle decided
/// elsewhere, by the asymmetric part) the angle stays `c`'s.
pub(crate) fn refine_scale(template: &Template, plane: &Plane, c: &Candidate, turn_fixed: bool) -> Scaled {
    let k = template.finest;
    // p = [u, v, θ, ln magnification].
    let score_on = |level: &TemplateLevel, p: &[f64; 4]| score_placed(level, plane, &placement(template, p));
    let start = [c.u, c.v, c.theta, 0.0];
    let h = [0.5, 0.5, 0.5 * template.level(k).angle_step_deg, LOG_SCALE_STEP];
    let axes: &[usize] = if turn_fixed { &[0, 1, 3] } else { &[0, 1, 2, 3] };
    let sparse = |p: &[f64; 4]| score_on(template.level(k), p);
    let (mut p, mut score) = ascend(start, sparse(&start), h, axes, sparse);
    // Where the asymmetric part fixed the angle, the body's own patterns are what
    // cannot be trusted (a glaze's highlight stays with the light), and more of
    // them only pull the position: on the lit mug of tests/align.rs, 0.48 → 0.83 px.
    if !turn_fixed {
        // Every pixel of the object (where the search's finest level is a sub-grid of
        // it) for the last steps, from the sub-grid's peak: Newton steps over all four
        // parameters at once (see `newton.rs`; its score is the pose's, no threshold
        // was set on it).
        let level = template.last_refinement_level();
        let mut limit = [1.0, 1.0, template.level(k).angle_step_deg, LOG_SCALE_STEP].map(|x| NEWTON_LIMIT * x);
        let place = placement(template, &p);
        let each = sector_scores(level, plane, &place);
        let hidden = hidden_sectors(&each);
        if hidden.iter().any(|&h| h) {
            // The steps on what the view shows of the object: the level in slices
            // half as wide, those under the share left out, so that less of what is
            // seen goes with what is hidden (or, where the level has too few points
            // to split, its own hidden sectors); the magnification, which the hidden
            // side would have measured, held at the sub-grid's.
            let seen = match template.split_finest() {
                Some(split) => split.without_sectors(&hidden_sectors(&sector_scores(split, plane, &place))),
                None => level.without_sectors(&hidden),
            };
            limit[3] = 0.0;
            let at = score_on(&seen, &p);
            (p, _) = newton_steps(template, &seen, plane, (p, at), limit, MAX_LOG_SCALE, NEWTON_ITERATIONS);
            score = score_on(level, &p);
        } else {
            let at = mean_score(each);
            (p, score) = newton_steps(template, level, plane, (p, at), limit, MAX_LOG_SCALE, NEWTON_ITERATIONS);
        }
    }
    Scaled { candidate: Candidate { u: p[0], v: p[1], theta: p[2], score }, scale: p[3].exp() }
}
