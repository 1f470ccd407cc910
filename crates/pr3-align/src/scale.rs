//! The last refinement: the view's magnification, free.
//!
//! The camera's height above the platform changes from image to image (the data
//! sets jitter it), and with it the object's size in the image by a few per cent.
//! A template of the annotated view's size fitted to a larger or smaller view
//! settles where its strongest features line up, the rest of it a few per cent
//! off: the position (and, for features off the reference point's axes, the angle)
//! is pulled toward them. So the found pose is refined once more with the
//! template's offsets scaled about its reference point as well.

use crate::pyramid::Plane;
use crate::score::{score_placed, Placement};
use crate::search::{ascend, Candidate};
use crate::template::Template;

/// Stencil of the magnification (its logarithm): the ascent reaches 1.75 stencils,
/// 3.5 %, and no farther, so a view it cannot explain does not swell the template
/// over its surroundings.
const LOG_SCALE_STEP: f64 = 0.02;

/// The refined candidate (finest-level coordinates) and the magnification found.
pub(crate) struct Scaled {
    pub candidate: Candidate,
    pub scale: f64,
}

/// `c` (finest level `k`, rigid) refined with the magnification free; its score is
/// the magnified template's. With `turn_fixed` (the angle decided elsewhere, by the
/// asymmetric part) the angle stays `c`'s.
pub(crate) fn refine_scale(template: &Template, plane: &Plane, k: usize, c: &Candidate, turn_fixed: bool) -> Scaled {
    let level = template.level(k);
    let theta0 = template.pose.theta_deg;
    // p = [u, v, θ, ln magnification].
    let score = |p: &[f64; 4]| {
        let parallax = template.parallax_at(k, p[0], p[1]);
        score_placed(level, plane, &Placement::magnified(p[0], p[1], p[2] - theta0, p[3].exp(), &parallax))
    };
    let start = [c.u, c.v, c.theta, 0.0];
    let h = [0.5, 0.5, 0.5 * level.angle_step_deg, LOG_SCALE_STEP];
    let axes: &[usize] = if turn_fixed { &[0, 1, 3] } else { &[0, 1, 2, 3] };
    let (p, score) = ascend(start, score(&start), h, axes, score);
    Scaled { candidate: Candidate { u: p[0], v: p[1], theta: p[2], score }, scale: p[3].exp() }
}
