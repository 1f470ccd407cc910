//! The pose slid along the direction in which the image tells the position least.
//!
//! An elongated object is located along its length by its two ends only: its long
//! edges match as well wherever the template slides along them. Where an end is dim
//! (dark light, blur) or hidden (a bar, a plate over it), or the network's window
//! cut the object off, the coarse search, whose levels see an end as a pixel or two,
//! can keep a pose slid by a quarter of the length, and the refinement, a few pixels
//! per level, does not walk it back. So the found pose is compared with every pose
//! slid along that direction: a better one is taken, and how much better the pose
//! is than the best of them is its position margin (see `Doubt::AmbiguousPosition`).
//! Where the image is judged against the bare platform, each pose counts less what
//! it leaves on the felt: a slid pose with an end out on bare platform can outscore
//! the true one whose end is under a plate, but nothing could hide that end there.

use crate::pyramid::{Plane, Pyramid};
use crate::score::score_continuous;
use crate::search::{refine_continuous, Candidate};
use crate::template::Template;
use nalgebra::{Matrix2, SymmetricEigen};
use rayon::prelude::*;

/// Stencil of the score's curvature, level pixels: wide enough to see past the
/// pixel noise of the peak, narrow enough to stay on it.
const CURVATURE_STEP_PX: f64 = 1.0;

/// What sliding `best` (finest-level coordinates) showed.
pub(crate) struct Slide {
    /// The best slid pose, finest-level coordinates, its score the scan level's.
    pub(crate) rival: Candidate,
    /// `best`'s own score on the scan level.
    pub(crate) own_score: f32,
    /// What the cost took off each: `best`'s and the rival's.
    own_cost: f32,
    rival_cost: f32,
}

impl Slide {
    /// `best`'s score less its cost, less the rival's score less its cost.
    pub(crate) fn margin(&self) -> f32 {
        (self.own_score - self.own_cost) - (self.rival.score - self.rival_cost)
    }
}

/// The best pose at `best`'s angle slid `min_native_px` or more, as far as the
/// template's radius, either way along the direction in which the score falls
/// slowest from `best`, in steps of one pixel of the level above the finest (a
/// quarter of the cost of the finest, whose detail the comparison does not need);
/// best by its score less `cost` (of a pose in finest-level coordinates: what the
/// bare platform under it says against it, see `search.rs`).
pub(crate) fn slide(
    template: &Template,
    pyramid: &Pyramid,
    best: &Candidate,
    min_native_px: f64,
    cost: impl Fn(&Candidate) -> f32 + Sync,
) -> Slide {
    let k = (template.finest + 1).min(template.coarsest);
    let level = template.level(k);
    let plane = pyramid.level(k);
    let theta0 = template.pose.theta_deg;
    let down = 0.5f64.powi((k - template.finest) as i32);
    let score =
        |u: f64, v: f64| score_continuous(level, plane, u, v, best.theta - theta0, &template.parallax_at(k, u, v));
    let (u0, v0) = (best.u * down, best.v * down);
    let own_score = score(u0, v0);
    let (dx, dy) = flattest_direction(u0, v0, own_score, score);
    let reach = f64::from(level.radius);
    let mut shifts = Vec::new();
    for sign in [-1.0, 1.0] {
        let mut d = min_native_px * 0.5f64.powi(k as i32);
        while d <= reach {
            shifts.push(sign * d);
            d += 1.0;
        }
    }
    // The slid poses scored on rayon's threads (the slide runs alone), the best
    // taken in their order, as one thread would.
    let slid: Vec<(Candidate, f32)> = shifts
        .par_iter()
        .map(|&d| {
            let (u, v) = (u0 + d * dx, v0 + d * dy);
            let slid = Candidate { u: u / down, v: v / down, theta: best.theta, score: score(u, v) };
            (slid, cost(&slid))
        })
        .collect();
    let (mut rival, mut rival_cost) = (Candidate { score: f32::MIN, ..*best }, 0.0);
    for (slid, c) in slid {
        if slid.score - c > rival.score - rival_cost {
            (rival, rival_cost) = (slid, c);
        }
    }
    Slide { rival, own_score, own_cost: cost(best), rival_cost }
}

/// `best` moved to the slide's rival and refined there, on the finest level, when
/// the rival scores higher there too, each less its `cost`; else `best`.
pub(crate) fn take_if_better(
    template: &Template,
    plane: &Plane,
    best: &Candidate,
    slide: &Slide,
    cost: impl Fn(&Candidate) -> f32,
) -> Candidate {
    if slide.margin() >= 0.0 {
        return *best;
    }
    let moved = refine_continuous(template, plane, template.finest, &slide.rival);
    if moved.score - cost(&moved) > best.score - cost(best) {
        moved
    } else {
        *best
    }
}

/// The unit direction of the score's smallest curvature at (u, v) (the eigenvector
/// of the position Hessian, by central differences, whose eigenvalue is the least
/// negative).
fn flattest_direction(u: f64, v: f64, centre: f32, score: impl Fn(f64, f64) -> f32) -> (f64, f64) {
    let h = CURVATURE_STEP_PX;
    let f = |i: f64, j: f64| f64::from(score(u + i * h, v + j * h));
    let centre = f64::from(centre);
    let fxx = f(1.0, 0.0) - 2.0 * centre + f(-1.0, 0.0);
    let fyy = f(0.0, 1.0) - 2.0 * centre + f(0.0, -1.0);
    let fxy = 0.25 * (f(1.0, 1.0) - f(1.0, -1.0) - f(-1.0, 1.0) + f(-1.0, -1.0));
    let eigen = SymmetricEigen::new(Matrix2::new(fxx, fxy, fxy, fyy));
    // At a peak both eigenvalues are negative; the flattest is the larger one.
    let i = if eigen.eigenvalues[0] >= eigen.eigenvalues[1] { 0 } else { 1 };
    let e = eigen.eigenvectors.column(i);
    (e[0], e[1])
}
