//! The angle searched again across the found pose's own band, the position following.
//!
//! The coarse-to-fine search refines each candidate within the coarser level's angle
//! step, and the coarse levels, which see a long straight edge better than a short
//! end, can settle on an occluder's edge lying a few degrees from the object's own (a
//! plate over a block's side): a local peak a few degrees from a higher one that the
//! refinement never reaches. Jenga's val 000095 ends 6.8° off at 0.590 where the
//! template turned 5° back and its position refined scores 0.617. So the found pose
//! is compared with the template turned in steps across the band the angle margin
//! leaves to the pose's own peak (closer than `MARGIN_TURN_DEG`), its position
//! refined at each angle, each less the cost of what it leaves on bare platform (a
//! pose turned onto an occluder's edge leaves a corner of the object on the felt:
//! jenga's val 000034, whose score prefers 3.5° off, 2.5 % of it bare): a better one
//! is refined and taken.

use crate::pyramid::Plane;
use crate::score::score_continuous;
use crate::search::{ascend, lattice_turns, refine_continuous, Candidate, MARGIN_TURN_DEG};
use crate::template::Template;
use pr3_types::angle_error_deg;
use rayon::prelude::*;

/// `best` (finest-level coordinates, on `plane`, the finest level) or the best pose
/// of its band of angles, by score less `cost`, where that is another peak.
pub(crate) fn turn_within_band(
    template: &Template,
    plane: &Plane,
    best: &Candidate,
    cost: impl Fn(&Candidate) -> f32 + Sync,
) -> Candidate {
    let k = template.finest;
    let level = template.level(k);
    let theta0 = template.pose.theta_deg;
    let step = level.angle_step_deg;
    let score =
        |u: f64, v: f64, t: f64| score_continuous(level, plane, u, v, t - theta0, &template.parallax_at(k, u, v));
    // Angles a step apart strictly inside the band, beyond those the search's last
    // lattice refinement tried (the coarser level's step either way): within them
    // the pose found is already the best, and a few thousandths' gain there only
    // trades one bump of a bumpy peak for another (measured on the duck's val
    // split: 8 poses moved, 7 of them by 0.3-1.9°, 5 away from the truth).
    let reach = lattice_turns(template, k);
    let n = (MARGIN_TURN_DEG / step).ceil() as i64 - 1;
    let turned = (-n..=n)
        .into_par_iter()
        .filter(|&j| j.abs() > reach)
        .map(|j| {
            let theta = best.theta + j as f64 * step;
            // The reference point stays put as the object turns, but an occluder's
            // pull or the parallax can have moved it: a pixel's stencil reaches 1.75.
            let (p, s) = ascend([best.u, best.v], score(best.u, best.v, theta), [1.0, 1.0], &[0, 1], |p| {
                score(p[0], p[1], theta)
            });
            let c = Candidate { u: p[0], v: p[1], theta, score: s };
            (c, s - cost(&c))
        })
        .reduce_with(|a, b| if b.1 > a.1 { b } else { a });
    let Some((rival, rival_net)) = turned else { return *best };
    let own_net = best.score - cost(best);
    if rival_net <= own_net {
        return *best;
    }
    let moved = refine_continuous(template, plane, k, &rival);
    // Refined back within the lattice's reach, it is the pose's own peak.
    let elsewhere = angle_error_deg(moved.theta, best.theta, template.symmetry_order) > reach as f64 * step;
    if elsewhere && moved.score - cost(&moved) > own_net {
        moved
    } else {
        *best
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::pyramid::Pyramid;
    use crate::AlignConfig;
    use image::{GrayImage, Luma, Rgb, RgbImage};
    use pr3_types::ImagePose;

    /// A 200 × 66 px block shaded across its width on a plain platform, its
    /// reference point at `pose`; and its mask.
    fn block(pose: ImagePose) -> (RgbImage, GrayImage) {
        let (s, c) = pose.theta_deg.to_radians().sin_cos();
        let mut image = RgbImage::from_pixel(320, 240, Rgb([90, 100, 120]));
        let mut mask = GrayImage::new(320, 240);
        for (x, y, p) in image.enumerate_pixels_mut() {
            let (du, dv) = (f64::from(x) + 0.5 - pose.u, f64::from(y) + 0.5 - pose.v);
            let (a, b) = (c * du - s * dv, s * du + c * dv);
            if a.abs() <= 100.0 && b.abs() <= 33.0 {
                let across = b.abs() / 33.0;
                *p = Rgb([(200.0 - 40.0 * across) as u8, (150.0 - 30.0 * across) as u8, 90]);
                mask.put_pixel(x, y, Luma([255]));
            }
        }
        (image, mask)
    }

    /// The template of the block, and the finest level of a view of it at `truth`.
    fn scene(truth: ImagePose) -> (Template, Pyramid) {
        let cfg = AlignConfig::default();
        let annotated = ImagePose::new(160.0, 120.0, 20.0);
        let (image, mask) = block(annotated);
        let template = Template::new(&image, &mask, annotated, 2, &cfg).unwrap();
        let (view, _) = block(truth);
        let pyramid = Pyramid::new(&view, None, template.features, template.finest, template.coarsest);
        (template, pyramid)
    }

    fn at(template: &Template, pyramid: &Pyramid, pose: ImagePose) -> Candidate {
        let k = template.finest;
        let scale = 0.5f64.powi(k as i32);
        let (u, v, theta) = (pose.u * scale, pose.v * scale, pose.theta_deg);
        let level = template.level(k);
        let parallax = template.parallax_at(k, u, v);
        let score = score_continuous(level, pyramid.level(k), u, v, theta - template.pose.theta_deg, &parallax);
        Candidate { u, v, theta, score }
    }

    #[test]
    fn a_pose_held_a_few_degrees_off_is_turned_onto_the_higher_peak_of_its_band() {
        let truth = ImagePose::new(165.0, 125.0, 110.0);
        let (template, pyramid) = scene(truth);
        let plane = pyramid.level(template.finest);
        let off = at(&template, &pyramid, ImagePose { theta_deg: 116.0, ..truth });
        let turned = turn_within_band(&template, plane, &off, |_| 0.0);
        assert!((turned.theta - 110.0).abs() < 0.3, "{turned:?}");
        assert!(turned.score > off.score, "{turned:?} against {off:?}");
    }

    #[test]
    fn a_pose_on_its_own_peak_or_whose_rivals_cost_more_than_they_gain_stays() {
        let truth = ImagePose::new(165.0, 125.0, 110.0);
        let (template, pyramid) = scene(truth);
        let plane = pyramid.level(template.finest);
        let found = refine_continuous(&template, plane, template.finest, &at(&template, &pyramid, truth));
        let kept = turn_within_band(&template, plane, &found, |_| 0.0);
        assert_eq!((kept.u, kept.v, kept.theta), (found.u, found.v, found.theta));
        // 6° off, but every other angle charged a whole score (bare platform under it).
        let off = at(&template, &pyramid, ImagePose { theta_deg: 116.0, ..truth });
        let charged = |c: &Candidate| if c.theta == off.theta { 0.0 } else { 1.0 };
        let kept = turn_within_band(&template, plane, &off, charged);
        assert_eq!((kept.u, kept.v, kept.theta), (off.u, off.v, off.theta));
    }
}
