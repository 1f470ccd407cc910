//! Alignment of a rendered, asymmetric object: the pose is recovered from a prior
//! that is off in position and arbitrary in angle, under a change of light.

use image::{GrayImage, Rgb, RgbImage};
use pr3_align::{align, AlignConfig, Alignment, AngleSearch, Template};
use pr3_types::{angle_error_deg, ImagePose};

const W: u32 = 320;
const H: u32 = 240;

/// Paints the object (an ellipse body with a darker head disc and a red tip, so no
/// rotation but the identity maps it onto itself) at `pose`. Light: each channel is
/// `gain * value + offset`; the background is a vertical ramp of `background`.
fn render(pose: ImagePose, gain: f32, offset: f32, background: [f32; 3]) -> (RgbImage, GrayImage) {
    render_lifted(pose, gain, offset, background, [0.0; 2], 0.0)
}

/// As [`render`], with the parallax model of `Template::with_parallax` built in: a
/// point of the object at offset o (pixels, object at 0°) is drawn at
/// P + R·o + (P − c)·(lift + γ·o), the whole object standing `lift` (a parallax
/// height) above its reference point; the platform is flat.
fn render_lifted(
    pose: ImagePose,
    gain: f32,
    offset: f32,
    background: [f32; 3],
    gamma: [f64; 2],
    lift: f64,
) -> (RgbImage, GrayImage) {
    let (s, c) = pose.theta_deg.to_radians().sin_cos();
    let e = (pose.u - f64::from(W) / 2.0, pose.v - f64::from(H) / 2.0);
    // q − P − e·lift = M·o with M = R + e·γᵀ; drawn by inverting M.
    let m = [[c + e.0 * gamma[0], s + e.0 * gamma[1]], [-s + e.1 * gamma[0], c + e.1 * gamma[1]]];
    let det = m[0][0] * m[1][1] - m[0][1] * m[1][0];
    let mut image = RgbImage::new(W, H);
    let mut mask = GrayImage::new(W, H);
    for y in 0..H {
        for x in 0..W {
            let (du, dv) = (x as f64 + 0.5 - pose.u - e.0 * lift, y as f64 + 0.5 - pose.v - e.1 * lift);
            let ox = (m[1][1] * du - m[0][1] * dv) / det;
            let oy = (-m[1][0] * du + m[0][0] * dv) / det;
            // Object frame: forward axis +a, left axis +b (screen up at 0°).
            let (a, b) = (ox, -oy);
            let body = (a / 36.0).powi(2) + (b / 22.0).powi(2) <= 1.0;
            let head = (a - 18.0).powi(2) + b.powi(2) <= 13.0f64.powi(2);
            let eye = (a - 26.0).powi(2) + (b.abs() - 7.0).powi(2) <= 9.0;
            let tip = (a - 36.0).abs() < 6.0 && b.abs() < 4.0;
            let ramp = 0.8 + 0.2 * y as f32 / H as f32;
            let mut value = background.map(|v| v * ramp);
            if body || tip {
                value = if tip {
                    [0.9, 0.3, 0.1]
                } else if eye && body {
                    [0.1, 0.1, 0.15]
                } else if head {
                    [0.75, 0.65, 0.1]
                } else {
                    [0.95, 0.85, 0.2]
                };
                mask.put_pixel(x, y, image::Luma([255]));
            }
            let px = value.map(|v| ((gain * v + offset).clamp(0.0, 1.0) * 255.0).round() as u8);
            image.put_pixel(x, y, Rgb(px));
        }
    }
    (image, mask)
}

fn template() -> Template {
    let annotated = ImagePose::new(150.0, 110.0, 20.0);
    let (image, mask) = render(annotated, 1.0, 0.0, [0.35, 0.4, 0.5]);
    Template::new(&image, &mask, annotated, 1, &AlignConfig::default()).expect("template builds")
}

#[test]
fn full_search_recovers_pose_from_a_wrong_angle_and_shifted_position() {
    let template = template();
    let truth = ImagePose::new(201.3, 97.6, 237.4);
    let (image, _) = render(truth, 0.7, 0.08, [0.45, 0.35, 0.3]);
    let prior = ImagePose::new(truth.u + 17.0, truth.v - 11.0, 40.0);
    let found = align(&template, &image, &prior, &AlignConfig::default());
    let pos = (found.pose.u - truth.u).hypot(found.pose.v - truth.v);
    let ang = angle_error_deg(found.pose.theta_deg, truth.theta_deg, 1);
    assert!(pos < 0.5 && ang < 0.5, "found {:?}, truth {truth:?} ({pos:.2} px, {ang:.2} deg)", found.pose);
    // Against that brown platform one chromaticity's object edge turns round and
    // counts 0, so the score is well below 1 but far above a miss (see below).
    assert!(found.score > 0.6, "score {}", found.score);
}

#[test]
fn band_search_stays_near_the_prior_angle() {
    let template = template();
    let truth = ImagePose::new(120.0, 140.0, 95.0);
    let (image, _) = render(truth, 1.2, -0.05, [0.3, 0.3, 0.3]);
    let cfg = AlignConfig { angles: AngleSearch::Around { half_range_deg: 30.0 }, ..AlignConfig::default() };
    let found = align(&template, &image, &ImagePose::new(126.0, 133.0, 115.0), &cfg);
    // Gain 1.2 saturates the body's red and green: a little less precise.
    assert!(angle_error_deg(found.pose.theta_deg, truth.theta_deg, 1) < 1.0, "{:?}", found.pose);
    // Outside the band the true angle cannot be reached: the answer stays in it.
    let far = align(&template, &image, &ImagePose::new(120.0, 140.0, 275.0), &cfg);
    assert!(angle_error_deg(far.pose.theta_deg, 275.0, 1) <= 31.0, "{:?}", far.pose);
}

#[test]
fn a_window_that_misses_the_object_scores_low_unless_the_whole_image_is_searched() {
    let template = template();
    let truth = ImagePose::new(240.0, 170.0, 10.0);
    let (image, _) = render(truth, 1.0, 0.0, [0.35, 0.4, 0.5]);
    let wrong_prior = ImagePose::new(60.0, 50.0, 10.0);
    let window_only = AlignConfig { search_radius_px: 16.0, global_below: None, ..AlignConfig::default() };
    let missed = align(&template, &image, &wrong_prior, &window_only);
    assert!(missed.score < 0.45, "score {} at {:?}", missed.score, missed.pose);
    // With the fallback, the low score sends the search over the whole image.
    let fallback = AlignConfig { global_below: Some(0.45), ..window_only };
    let found = align(&template, &image, &wrong_prior, &fallback);
    let pos = (found.pose.u - truth.u).hypot(found.pose.v - truth.v);
    assert!(pos < 0.5 && angle_error_deg(found.pose.theta_deg, truth.theta_deg, 1) < 0.5, "{:?}", found.pose);
    assert!(found.score > 0.9, "score {}", found.score);
}

#[test]
fn another_resolution_of_the_same_camera_is_scaled() {
    let template = template();
    let truth = ImagePose::new(170.0, 120.0, 300.0);
    let (image, _) = render(truth, 1.0, 0.0, [0.35, 0.4, 0.5]);
    let small = image::imageops::resize(&image, W / 2, H / 2, image::imageops::FilterType::Triangle);
    let found = align(&template, &small, &ImagePose::new(88.0, 57.0, 0.0), &AlignConfig::default());
    let pos = (found.pose.u - truth.u / 2.0).hypot(found.pose.v - truth.v / 2.0);
    assert!(pos < 0.5 && angle_error_deg(found.pose.theta_deg, 300.0, 1) < 1.0, "{:?}", found.pose);
}

#[test]
fn bad_templates_are_refused_with_the_reason() {
    let (image, _) = render(ImagePose::new(150.0, 110.0, 0.0), 1.0, 0.0, [0.3, 0.3, 0.3]);
    let empty = GrayImage::new(W, H);
    let err = Template::new(&image, &empty, ImagePose::new(150.0, 110.0, 0.0), 1, &AlignConfig::default()).unwrap_err();
    assert!(err.contains("empty"), "{err}");
    let small = GrayImage::new(W / 2, H);
    let err = Template::new(&image, &small, ImagePose::new(150.0, 110.0, 0.0), 1, &AlignConfig::default()).unwrap_err();
    assert!(err.contains("160x240") && err.contains("320x240"), "{err}");
}

#[test]
fn occluding_a_quarter_of_the_object_keeps_the_pose() {
    let template = template();
    let truth = ImagePose::new(170.0, 125.0, 130.0);
    let (mut image, _) = render(truth, 0.9, 0.05, [0.35, 0.4, 0.5]);
    // A dark bar across the tail end.
    let (s, c) = truth.theta_deg.to_radians().sin_cos();
    let tail = (truth.u - 30.0 * c, truth.v + 30.0 * s);
    for y in 0..H {
        for x in 0..W {
            if (x as f64 - tail.0).hypot(y as f64 - tail.1) < 16.0 {
                image.put_pixel(x, y, Rgb([20, 20, 25]));
            }
        }
    }
    let found = align(&template, &image, &ImagePose::new(180.0, 118.0, 0.0), &AlignConfig::default());
    let pos = (found.pose.u - truth.u).hypot(found.pose.v - truth.v);
    let ang = angle_error_deg(found.pose.theta_deg, truth.theta_deg, 1);
    assert!(pos < 1.0 && ang < 1.0, "found {:?} ({pos:.2} px, {ang:.2} deg)", found.pose);
}

#[test]
fn parallax_is_learnt_from_unlabeled_views_and_removes_the_angle_bias() {
    // The annotated view at the image centre shows no parallax, like the real
    // annotated images; the unlabeled views off-centre do.
    let gamma = [9e-4, -6e-4];
    let annotated = ImagePose::new(f64::from(W) / 2.0, f64::from(H) / 2.0, 0.0);
    let (image, mask) = render(annotated, 1.0, 0.0, [0.35, 0.4, 0.5]);
    let cfg = AlignConfig::default();
    let flat = Template::new(&image, &mask, annotated, 1, &cfg).unwrap();
    let views: Vec<RgbImage> = [
        (60.0, 50.0, 30.0),
        (260.0, 60.0, 110.0),
        (70.0, 190.0, 200.0),
        (250.0, 180.0, 290.0),
        (160.0, 45.0, 250.0),
        (55.0, 120.0, 75.0),
        (265.0, 120.0, 160.0),
        (160.0, 195.0, 340.0),
    ]
    .iter()
    .map(|&(u, v, t)| render_lifted(ImagePose::new(u, v, t), 1.0, 0.0, [0.35, 0.4, 0.5], gamma, 0.0).0)
    .collect();
    let fit = pr3_align::fit_parallax(&flat, &views, &cfg, |_, _| {});
    assert_eq!(fit.used, views.len());
    for (found, planted) in fit.model.gamma.iter().zip(gamma) {
        assert!((found - planted).abs() < 0.35 * planted.abs(), "fitted {:?}, planted {gamma:?}", fit.model);
    }
    // On a new view across the axis from the centre, the flat template turns to
    // follow the displaced head; the fitted one does not.
    let truth = ImagePose::new(160.0, 40.0, 0.0);
    let (view, _) = render_lifted(truth, 1.0, 0.0, [0.35, 0.4, 0.5], gamma, 0.0);
    let error = |t: &Template| angle_error_deg(align(t, &view, &truth, &cfg).pose.theta_deg, truth.theta_deg, 1);
    let (before, after) = (error(&flat), error(&flat.clone().with_parallax(fit.model)));
    // Not to zero: here the outline moves too, while the model keeps the ring flat
    // (right for real objects, whose silhouette stands lower than their top).
    assert!(after < 0.6 * before, "angle error {before:.2} deg flat, {after:.2} deg fitted");
}

#[test]
fn an_annotated_view_off_the_axis_already_shows_its_parallax_and_the_model_allows_for_it() {
    // The annotated view 61 px from the image centre, the object standing `lift`
    // above its reference point, as a real camera shows it: the template already
    // holds that view's displacement, lift·(t₀ − c). Seen elsewhere and turned, the
    // object is displaced by lift·((t − c) − R·(t₀ − c)); taking the annotated view
    // as flat found it 1.8-2.1 px off in every one of these views (measured).
    let lift = 0.03;
    let scene = |pose: ImagePose| render_lifted(pose, 1.0, 0.0, [0.35, 0.4, 0.5], [0.0; 2], lift);
    let annotated = ImagePose::new(f64::from(W) / 2.0 + 50.0, f64::from(H) / 2.0 - 35.0, 0.0);
    let (image, mask) = scene(annotated);
    let model = pr3_align::ParallaxModel { offset: lift, ..Default::default() };
    let cfg = AlignConfig::default();
    let template = Template::new(&image, &mask, annotated, 1, &cfg).unwrap().with_parallax(model);
    for (u, v, t) in
        [(60.0, 50.0, 180.0), (250.0, 180.0, 90.0), (160.0, 40.0, 200.0), (70.0, 190.0, 300.0), (260.0, 60.0, 0.0)]
    {
        let truth = ImagePose::new(u, v, t);
        let found = align(&template, &scene(truth).0, &truth, &cfg).pose;
        let position = (found.u - truth.u).hypot(found.v - truth.v);
        let angle = angle_error_deg(found.theta_deg, truth.theta_deg, 1);
        assert!(
            position < 0.8 && angle < 1.0,
            "at {truth:?}: found {found:?}, {position:.2} px and {angle:.2} deg off"
        );
    }
}

/// A mug seen from above: a disc whose colour depends only on the distance from its
/// centre (it looks the same at every angle), and a small handle tab at +x.
fn mug(pose: ImagePose) -> (RgbImage, GrayImage) {
    paint_object(pose, |a, b, _| {
        let r = a.hypot(b);
        if r < 30.0 {
            Some([200.0 - 2.0 * r, 60.0 + 3.0 * r, 40.0])
        } else if (30.0..42.0).contains(&a) && b.abs() < 5.0 {
            Some([230.0, 220.0, 60.0])
        } else {
            None
        }
    })
}

/// An object at `pose` on a plain platform: `colour(a, b, (du, dv))` gives the RGB
/// (0-255) at object-frame offset (a forward, b to the left; screen up at 0°) and
/// image offset (du, dv) from the reference point, `None` off the object.
fn paint_object(pose: ImagePose, colour: impl Fn(f64, f64, (f64, f64)) -> Option<[f64; 3]>) -> (RgbImage, GrayImage) {
    let (s, c) = pose.theta_deg.to_radians().sin_cos();
    let mut image = RgbImage::from_pixel(W, H, Rgb([90, 100, 120]));
    let mut mask = GrayImage::new(W, H);
    for y in 0..H {
        for x in 0..W {
            let (du, dv) = (x as f64 + 0.5 - pose.u, y as f64 + 0.5 - pose.v);
            if let Some(rgb) = colour(c * du - s * dv, s * du + c * dv, (du, dv)) {
                image.put_pixel(x, y, Rgb(rgb.map(|v: f64| v as u8)));
                mask.put_pixel(x, y, image::Luma([255]));
            }
        }
    }
    (image, mask)
}

#[test]
fn angle_weighting_moves_the_weight_from_a_symmetric_body_to_the_handle() {
    let pose = ImagePose::new(160.0, 120.0, 0.0);
    let (image, mask) = mug(pose);
    // The handle's share of the template's total weight (its points and the ring
    // around it), without and with angle weighting.
    let share = |angle_weight: f64| {
        let cfg = AlignConfig { angle_weight, centre_weight: 1.0, sectors: 1, ..AlignConfig::default() };
        let template = Template::new(&image, &mask, pose, 1, &cfg).unwrap();
        let level = template.level(template.finest);
        let scale = 0.5f64.powi(template.finest as i32);
        let (mut handle, mut all) = (0.0, 0.0);
        for p in &level.points {
            let (a, b) = (f64::from(p.dx) / scale, f64::from(p.dy) / scale);
            all += f64::from(p.weight);
            if a > 31.0 && b.abs() < 8.0 {
                handle += f64::from(p.weight);
            }
        }
        handle / all
    };
    let (plain, weighted) = (share(0.0), share(1.0));
    assert!(plain < 0.1, "by area the handle has {plain:.3} of the weight");
    // The body's colour changes only along its radius: turning it changes nothing
    // but its outline, while the handle's edges all move.
    assert!(weighted > 3.0 * plain, "angle weighting gives the handle {weighted:.3} (by area {plain:.3})");
}

#[test]
fn the_default_angle_weighting_still_recovers_the_pose() {
    let cfg = AlignConfig { angle_weight: 0.25, ..AlignConfig::default() };
    let truth = ImagePose::new(180.0, 130.0, 131.0);
    let (annotated_image, annotated_mask) = mug(ImagePose::new(160.0, 120.0, 0.0));
    let template =
        Template::new(&annotated_image, &annotated_mask, ImagePose::new(160.0, 120.0, 0.0), 1, &cfg).unwrap();
    let (image, _) = mug(truth);
    let found = align(&template, &image, &ImagePose::new(170.0, 125.0, 0.0), &cfg);
    let pos = (found.pose.u - truth.u).hypot(found.pose.v - truth.v);
    let ang = angle_error_deg(found.pose.theta_deg, truth.theta_deg, 1);
    assert!(pos < 0.5 && ang < 1.0, "found {:?}, truth {truth:?} ({pos:.2} px, {ang:.2} deg)", found.pose);
}

#[test]
fn a_near_symmetric_view_is_ambiguous_under_rotation_and_gets_angle_weight() {
    use pr3_align::{angle_weight_for, rotation_ambiguity};
    let cfg = AlignConfig::default();
    let pose = ImagePose::new(160.0, 120.0, 30.0);
    let (image, mask) = mug(pose);
    let mug = rotation_ambiguity(&Template::new(&image, &mask, pose, 1, &cfg).unwrap(), &image, &cfg);
    let (image, mask) = render(pose, 1.0, 0.0, [0.35, 0.4, 0.5]);
    let asymmetric = rotation_ambiguity(&Template::new(&image, &mask, pose, 1, &cfg).unwrap(), &image, &cfg);
    assert!(mug.angle_off_deg >= 44.0 && asymmetric.angle_off_deg >= 44.0, "{mug:?} {asymmetric:?}");
    assert!(mug.score > 0.9, "the disc matches itself at any angle: {mug:?}");
    // The ellipse body matches itself head to tail (about 0.7); the head and tip do not.
    assert!(asymmetric.score < mug.score - 0.15, "{asymmetric:?} against {mug:?}");
    assert!(angle_weight_for(&mug) > 0.2 && angle_weight_for(&asymmetric) < angle_weight_for(&mug));
    let at = |score| angle_weight_for(&pr3_align::RotationAmbiguity { score, angle_off_deg: 90.0 });
    assert_eq!((at(0.41), at(0.5), at(0.95)), (0.0, 0.0, 0.25));
    assert!((at(0.7) - 0.125).abs() < 1e-12);
}

#[test]
fn the_angle_margin_and_score_say_when_a_pose_is_too_doubtful_to_act_on() {
    use pr3_align::{align_judged, Doubt};
    let cfg = AlignConfig::default();
    let annotated = ImagePose::new(160.0, 120.0, 0.0);
    let (image, mask) = mug(annotated);
    let template = Template::new(&image, &mask, annotated, 1, &cfg).unwrap();
    let truth = ImagePose::new(170.0, 115.0, 64.0);
    let prior = ImagePose::new(174.0, 112.0, 0.0);
    let (mut image, _) = mug(truth);
    let seen = align_judged(&template, &image, &prior, &cfg);
    assert!(angle_error_deg(seen.pose.theta_deg, truth.theta_deg, 1) < 1.0, "{:?}", seen.pose);
    assert!(seen.angle_margin.is_some_and(|m| m > 0.05), "with its handle in view the angle is clear: {seen:?}");
    assert_eq!(seen.doubt(&cfg.accept), None);
    // A grey card over the handle: the disc alone looks the same at every angle.
    let (s, c) = truth.theta_deg.to_radians().sin_cos();
    for y in 0..H {
        for x in 0..W {
            let (du, dv) = (x as f64 + 0.5 - truth.u, y as f64 + 0.5 - truth.v);
            let (a, b) = (c * du - s * dv, s * du + c * dv);
            if (29.0..48.0).contains(&a) && b.abs() < 10.0 {
                image.put_pixel(x, y, Rgb([150, 150, 150]));
            }
        }
    }
    let hidden = align_judged(&template, &image, &prior, &cfg);
    assert!(hidden.angle_margin.is_some_and(|m| m < cfg.accept.min_angle_margin), "handle hidden: {hidden:?}");
    assert!(hidden.score >= cfg.accept.min_score, "the body itself is found: {hidden:?}");
    assert_eq!(hidden.doubt(&cfg.accept), Some(Doubt::AmbiguousAngle));
    // The plain search measures no margin, so only the score can judge it.
    let unjudged = align(&template, &image, &prior, &cfg);
    assert_eq!((unjudged.angle_margin, unjudged.doubt(&cfg.accept)), (None, None));
    // No object at all: nothing scores well anywhere.
    let empty = RgbImage::from_pixel(W, H, Rgb([90, 100, 120]));
    let nothing = align_judged(&template, &empty, &prior, &cfg);
    assert_eq!(nothing.doubt(&cfg.accept), Some(Doubt::LowScore), "{nothing:?}");
}

#[test]
fn a_half_turn_twin_that_explains_the_image_as_well_makes_the_angle_doubtful() {
    use pr3_align::{align_judged, Doubt};
    let cfg = AlignConfig::default();
    let template = template();
    let truth = ImagePose::new(170.0, 120.0, 200.0);
    let prior = ImagePose::new(176.0, 114.0, 0.0);
    let (image, _) = render(truth, 1.0, 0.0, [0.35, 0.4, 0.5]);
    let clear = align_judged(&template, &image, &prior, &cfg);
    assert!(angle_error_deg(clear.pose.theta_deg, truth.theta_deg, 1) < 1.0, "{clear:?}");
    let margin = clear.twin_margin.expect("measured for an object without half-turn symmetry");
    assert!(margin > 2.0 * cfg.accept.min_twin_margin, "head and tail in view tell the angle: {clear:?}");
    assert_eq!(clear.doubt(&cfg.accept), None);
    // The head, eye and tip washed out (the body's colour, the tip the platform's):
    // a plain ellipse, which the object turned half a turn explains as well.
    let (mut hidden, mask) = render(truth, 1.0, 0.0, [0.35, 0.4, 0.5]);
    let (s, c) = truth.theta_deg.to_radians().sin_cos();
    for y in 0..H {
        for x in 0..W {
            if mask.get_pixel(x, y)[0] == 0 {
                continue;
            }
            let (du, dv) = (x as f64 + 0.5 - truth.u, y as f64 + 0.5 - truth.v);
            let (a, b) = (c * du - s * dv, s * du + c * dv);
            let ramp = 0.8 + 0.2 * y as f32 / H as f32;
            let colour = if (a / 36.0).powi(2) + (b / 22.0).powi(2) <= 1.0 {
                [0.95f32, 0.85, 0.2]
            } else {
                [0.35f32 * ramp, 0.4 * ramp, 0.5 * ramp]
            };
            hidden.put_pixel(x, y, Rgb(colour.map(|v| (v * 255.0).round() as u8)));
        }
    }
    let found = align_judged(&template, &hidden, &prior, &cfg);
    assert!(found.twin_margin.is_some_and(|m| m < cfg.accept.min_twin_margin), "{found:?}");
    assert!(matches!(found.doubt(&cfg.accept), Some(Doubt::HalfTurnTwin | Doubt::AmbiguousAngle)), "{found:?}");
    // A view whose half turn is a symmetry has no twin to measure.
    let annotated = ImagePose::new(150.0, 110.0, 20.0);
    let (annotated_image, mask) = render(annotated, 1.0, 0.0, [0.35, 0.4, 0.5]);
    let symmetric = Template::new(&annotated_image, &mask, annotated, 2, &cfg).unwrap();
    assert_eq!(align_judged(&symmetric, &image, &prior, &cfg).twin_margin, None);
}

/// A thin bar with a red tip at its forward end (no symmetry but the identity).
fn bar(a: f64, b: f64, _: (f64, f64)) -> Option<[f64; 3]> {
    match (a.abs() < 64.0 && b.abs() < 9.0, a > 50.0) {
        (true, true) => Some([220.0, 50.0, 30.0]),
        (true, false) => Some([230.0, 200.0, 120.0]),
        _ => None,
    }
}

#[test]
fn a_rival_angle_a_failure_away_that_explains_the_image_as_well_makes_the_angle_doubtful() {
    use pr3_align::{align_judged, Doubt};
    let cfg = AlignConfig::default();
    let annotated = ImagePose::new(160.0, 120.0, 0.0);
    let (image, mask) = paint_object(annotated, bar);
    let template = Template::new(&image, &mask, annotated, 1, &cfg).unwrap();
    let truth = ImagePose::new(165.0, 118.0, 30.0);
    let prior = ImagePose::new(170.0, 114.0, 0.0);
    let (alone, _) = paint_object(truth, bar);
    let clear = align_judged(&template, &alone, &prior, &cfg);
    assert!(angle_error_deg(clear.pose.theta_deg, truth.theta_deg, 1) < 1.0, "{clear:?}");
    assert_eq!(clear.doubt(&cfg.accept), None, "{clear:?}");
    // A second bar about the same point, 14° on: either explains the image as well,
    // and the one not found would be a failure (10° or more off) were it the truth.
    let (s, c) = (truth.theta_deg + 14.0).to_radians().sin_cos();
    let (crossed, _) = paint_object(truth, |a, b, (du, dv)| {
        let (first, second) = (bar(a, b, (du, dv)), bar(c * du - s * dv, s * du + c * dv, (du, dv)));
        // Each bar's tip over the other's body, so that neither is the one on top.
        let tip = |rgb: &Option<[f64; 3]>| rgb.is_some_and(|p| p[1] < 100.0);
        if tip(&second) {
            second
        } else {
            first.or(second)
        }
    });
    let found = align_judged(&template, &crossed, &prior, &cfg);
    assert!(found.angle_margin.is_some_and(|m| m < cfg.accept.min_angle_margin), "{found:?}");
    assert_eq!(found.doubt(&cfg.accept), Some(Doubt::AmbiguousAngle), "{found:?}");
}

/// A larger mug than [`mug`], closer to a real one: a disc of radius 60 whose colour
/// depends on the distance from its centre, a thin handle (24 × 12 px) in the colour
/// of its rim, and a light from `light_deg` (screen angle, counter-clockwise) whose
/// highlight on the body stays where the light is, whichever way the mug turns, as
/// on a real mug's glazed inside.
fn lit_mug(pose: ImagePose, light_deg: f64) -> (RgbImage, GrayImage) {
    let (ls, lc) = light_deg.to_radians().sin_cos();
    paint_object(pose, |a, b, (du, dv)| {
        let r = a.hypot(b);
        if r < 60.0 {
            let toward = ((du * lc - dv * ls) / r.max(1.0)).max(0.0);
            let lift = 160.0 * toward * r / 60.0;
            Some([200.0 - r, 60.0 + 1.5 * r, 40.0].map(|v| (v + lift).min(255.0)))
        } else if (60.0..84.0).contains(&a) && b.abs() < 6.0 {
            Some([140.0, 150.0, 40.0])
        } else {
            None
        }
    })
}

#[test]
fn the_asymmetric_part_is_where_the_silhouette_leaves_its_circle_empty() {
    let cfg = AlignConfig::default();
    let pose = ImagePose::new(160.0, 120.0, 0.0);
    let (image, mask) = mug(pose);
    let template = Template::new(&image, &mask, pose, 1, &cfg).unwrap();
    let part = template.asymmetric().expect("the handle breaks the disc's symmetry");
    let scale = f64::from(1u32 << template.finest);
    let handle = |p: &pr3_align::TemplatePoint| f64::from(p.dx) * scale > 29.0 && (f64::from(p.dy) * scale).abs() < 7.0;
    let on_handle = part.points.iter().filter(|p| handle(p)).count();
    assert!(on_handle >= 25, "{on_handle} of the part's {} points on the handle", part.points.len());
    // Nothing of the disc's inside: only the handle, and the platform around the
    // disc's edge and the handle, where the silhouette's circle is empty.
    let inside = part.points.iter().filter(|p| f64::from(p.dx).hypot(f64::from(p.dy)) * scale < 28.0).count();
    assert_eq!(inside, 0);
    // A plain disc has none.
    let disc = GrayImage::from_fn(W, H, |x, y| {
        image::Luma([if (x as f64 + 0.5 - 160.0).hypot(y as f64 + 0.5 - 120.0) < 30.0 { 255 } else { 0 }])
    });
    assert!(Template::new(&image, &disc, pose, 1, &cfg).unwrap().asymmetric().is_none());
}

#[test]
fn a_near_symmetric_object_under_another_light_gets_its_angle_from_the_part_that_breaks_the_symmetry() {
    use pr3_align::{align_judged, Doubt};
    let annotated = ImagePose::new(160.0, 120.0, 0.0);
    let (image, mask) = lit_mug(annotated, 200.0);
    let whole = AlignConfig::default();
    let by_part = AlignConfig { angle_from_asymmetry: true, ..whole };
    let template = Template::new(&image, &mask, annotated, 1, &whole).unwrap();
    let truth = ImagePose::new(173.4, 112.7, 64.0);
    let prior = ImagePose::new(178.0, 109.0, 0.0);
    let (image, _) = lit_mug(truth, 320.0);
    // The highlight turns with the template but not with the mug: the whole
    // template puts it where the image has it.
    let misled = align_judged(&template, &image, &prior, &whole);
    assert!(angle_error_deg(misled.pose.theta_deg, truth.theta_deg, 1) > 10.0, "{misled:?}");
    let found = align_judged(&template, &image, &prior, &by_part);
    let pos = (found.pose.u - truth.u).hypot(found.pose.v - truth.v);
    let ang = angle_error_deg(found.pose.theta_deg, truth.theta_deg, 1);
    assert!(pos < 0.5 && ang < 1.5, "found {found:?}, truth {truth:?} ({pos:.2} px, {ang:.2} deg)");
    assert!(found.angle_margin.is_some_and(|m| m > 0.1) && found.doubt(&by_part.accept).is_none(), "{found:?}");
    assert!(found.part_score.is_some_and(|s| s > 0.7), "the handle in full view: {found:?}");
    // A grey bar across the view over all but the handle's root (the mugs that the
    // whole template lost): the root still tells the angle.
    let covered = |image: &RgbImage, from: f64, colour: Rgb<u8>| {
        let mut image = image.clone();
        let (s, c) = truth.theta_deg.to_radians().sin_cos();
        for y in 0..H {
            for x in 0..W {
                let (du, dv) = (x as f64 + 0.5 - truth.u, y as f64 + 0.5 - truth.v);
                if (from..100.0).contains(&(c * du - s * dv)) {
                    image.put_pixel(x, y, colour);
                }
            }
        }
        image
    };
    let root = align_judged(&template, &covered(&image, 66.0, Rgb([150, 150, 150])), &prior, &by_part);
    assert!(angle_error_deg(root.pose.theta_deg, truth.theta_deg, 1) < 2.0, "{root:?}");
    assert_eq!(root.doubt(&by_part.accept), None, "{root:?}");
    // The handle gone (platform where it was): a plain disc, which no angle fits
    // better than another.
    let hidden = align_judged(&template, &covered(&image, 60.0, Rgb([90, 100, 120])), &prior, &by_part);
    assert!((hidden.pose.u - truth.u).hypot(hidden.pose.v - truth.v) < 1.0, "the body is still found: {hidden:?}");
    assert!(hidden.part_score.is_some_and(|s| s < 0.1), "{hidden:?}");
    assert_eq!(hidden.doubt(&by_part.accept), Some(Doubt::AnglePartUnseen), "{hidden:?}");
    // The handle under a dark bar across the view from the body's edge outward:
    // unseen, so the angle is where the bar hides it, the bar's middle at the
    // handle's radius, which is the handle's own angle here. (A grey, blue or
    // wooden bar there can pass for this yellow handle; bench/RESULTS.md.)
    let under = align_judged(&template, &covered(&image, 58.0, Rgb([40, 40, 50])), &prior, &by_part);
    assert_eq!(under.doubt(&by_part.accept), Some(Doubt::AnglePartUnseen), "{under:?}");
    assert!(angle_error_deg(under.pose.theta_deg, truth.theta_deg, 1) < 5.0, "{under:?}");
    // The whole template measures no part.
    assert_eq!(misled.part_score, None);
}

#[test]
fn the_asymmetric_part_stands_at_the_height_of_the_keypoints_on_it() {
    use pr3_align::{asymmetric_part_height, SceneHeights};
    let cfg = AlignConfig::default();
    let pose = ImagePose::new(160.0, 120.0, 0.0);
    let (image, mask) = mug(pose);
    let template = Template::new(&image, &mask, pose, 1, &cfg).unwrap();
    let heights = SceneHeights { camera_m: 1.4, object_top_m: 0.1, reference_m: 0.05 };
    // On the handle (36 px out at 0°) and its end; one on the body, which the part
    // does not hold, and one beyond the object.
    let handle = ([196.0, 120.0], 0.08);
    let end = ([201.0, 120.5], 0.06);
    let body = ([150.0, 110.0], 0.1);
    let outside = ([260.0, 60.0], 0.09);
    let expected = 0.5 * (heights.parallax_of(0.08) + heights.parallax_of(0.06));
    let found = asymmetric_part_height(&template, &[handle, end, body, outside], &heights).unwrap();
    assert!((found - expected).abs() < 1e-12, "{found} against {expected}");
    assert!((heights.parallax_of(0.08) - 0.03 / 1.32).abs() < 1e-12);
    assert_eq!(asymmetric_part_height(&template, &[body, outside], &heights), None);
}

/// A wooden block 100 × 30 px, alike after a half turn (its colour depends on the
/// distance from its long axis only), and `extension` px more of the same wood
/// beyond either end, as two bars of it lying on the ends would look.
fn block(pose: ImagePose, extension: f64) -> (RgbImage, GrayImage) {
    paint_object(pose, |a, b, _| {
        let across = b.abs() / 15.0;
        let on = a.abs() <= 50.0 + extension && b.abs() <= 15.0;
        on.then_some([200.0 - 40.0 * across, 150.0 - 30.0 * across, 90.0])
    })
}

#[test]
fn a_pose_slid_along_a_block_is_taken_back_and_one_the_image_cannot_place_is_doubtful() {
    use pr3_align::{align_judged, Doubt};
    let cfg = AlignConfig::default();
    let annotated = ImagePose::new(150.0, 110.0, 20.0);
    let (image, mask) = block(annotated, 0.0);
    let template = Template::new(&image, &mask, annotated, 2, &cfg).expect("template builds");
    let truth = ImagePose::new(165.0, 125.0, 110.0);
    let (s, c) = truth.theta_deg.to_radians().sin_cos();
    // 40 px along the block, and a window too narrow to reach its middle: the
    // window's best pose has the template's end on the block's middle.
    let prior = ImagePose::new(truth.u + 40.0 * c, truth.v - 40.0 * s, truth.theta_deg);
    let narrow = AlignConfig { search_radius_px: 6.0, global_below: None, ..cfg };
    let (image, _) = block(truth, 0.0);
    let found = align_judged(&template, &image, &prior, &narrow);
    let off = |p: &ImagePose| (p.u - truth.u).hypot(p.v - truth.v);
    assert!(off(&found.pose) < 1.0 && angle_error_deg(found.pose.theta_deg, truth.theta_deg, 2) < 1.0, "{found:?}");
    assert!(
        found.position_margin.is_some_and(|m| m > 2.0 * cfg.accept.min_position_margin),
        "both ends in view: {found:?}"
    );
    assert_eq!(found.doubt(&cfg.accept), None);
    // The same wood continued beyond both ends: nothing in the image says where
    // along it the block is.
    let (longer, _) = block(truth, 20.0);
    let found = align_judged(&template, &longer, &truth, &cfg);
    assert!(found.position_margin.is_some_and(|m| m < cfg.accept.min_position_margin), "{found:?}");
    assert_eq!(found.doubt(&cfg.accept), Some(Doubt::AmbiguousPosition), "{found:?}");
}

#[test]
fn the_search_on_several_threads_finds_exactly_what_one_thread_finds() {
    use pr3_align::align_judged;
    // The coarse search, the refinements and the judging run on rayon's pool; the
    // pose and every margin must not depend on how many threads it has, to the bit:
    // `pr3 eval` on a 2-core machine and a service on 16 give the same answers.
    let cfg = AlignConfig::default();
    let template = template();
    let truth = ImagePose::new(171.2, 126.4, 143.0);
    let (image, _) = render(truth, 0.85, 0.04, [0.35, 0.4, 0.5]);
    let prior = ImagePose::new(182.0, 118.0, 0.0);
    let on = |threads: usize| {
        let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().expect("a thread pool");
        pool.install(|| align_judged(&template, &image, &prior, &cfg))
    };
    let one = on(1);
    assert!(angle_error_deg(one.pose.theta_deg, truth.theta_deg, 1) < 1.0, "{one:?}");
    for threads in [2, 3, 8] {
        assert_eq!(on(threads), one, "{threads} threads");
    }
}

/// An elliptic body with a stripe and a spot off its axes (features on one side of
/// the reference point), drawn magnified by `scale` about its centre.
fn striped_body(pose: ImagePose, scale: f64) -> (RgbImage, GrayImage) {
    let (s, c) = pose.theta_deg.to_radians().sin_cos();
    paint_object(pose, |_, _, (du, dv)| {
        let (du, dv) = (du / scale, dv / scale);
        let (a, b) = (c * du - s * dv, s * du + c * dv);
        let body = (a / 36.0).powi(2) + (b / 22.0).powi(2) <= 1.0;
        let stripe = (b - 8.0).abs() < 3.0 && a.abs() < 30.0;
        let spot = (a - 20.0).hypot(b + 6.0) < 6.0;
        body.then_some(if spot {
            [40.0, 40.0, 60.0]
        } else if stripe {
            [220.0, 60.0, 40.0]
        } else {
            [230.0, 210.0, 80.0 + a]
        })
    })
}

#[test]
fn a_view_magnified_by_a_nearer_camera_is_found_at_its_centre_and_scale() {
    // The camera 3 % nearer than in the annotated view magnifies the object by 3 %.
    let annotated = ImagePose::new(150.0, 110.0, 20.0);
    let (image, mask) = striped_body(annotated, 1.0);
    let cfg = AlignConfig::default();
    let template = Template::new(&image, &mask, annotated, 1, &cfg).expect("template builds");
    let truth = ImagePose::new(165.0, 125.0, 45.0);
    let (image, _) = striped_body(truth, 1.03);
    let found = align(&template, &image, &truth, &cfg);
    assert!(found.scale.is_some_and(|s| (s - 1.03).abs() < 0.006), "{found:?}");
    // The template of the annotated size settles where its features line up best,
    // off the centre (here 0.21 px; the magnified one 0.13 px).
    let rigid = align(&template, &image, &truth, &AlignConfig { refine_scale: false, ..cfg });
    assert_eq!(rigid.scale, None);
    let off = |a: &Alignment| (a.pose.u - truth.u).hypot(a.pose.v - truth.v);
    assert!(off(&found) < 0.75 * off(&rigid), "magnified {found:?}, rigid {rigid:?}");
}

#[test]
fn a_large_object_is_searched_on_a_sub_grid_and_refined_last_on_every_pixel() {
    // A 240 × 120 px board (120 × 60 on the finest level, some 7000 pixels with its
    // ring) with stripes along it: more than the search's point budget.
    let pose = ImagePose::new(160.0, 120.0, 10.0);
    let (image, mask) = paint_object(pose, |a, b, _| {
        (a.abs() < 120.0 && b.abs() < 60.0).then(|| [150.0 + 60.0 * (b / 9.0).sin(), 110.0, 60.0 + a.abs() / 3.0])
    });
    let board = Template::new(&image, &mask, pose, 1, &AlignConfig::default()).unwrap();
    let (sparse, dense) = (board.level(board.finest), board.dense_finest().expect("a large object"));
    let ratio = dense.points.len() as f64 / sparse.points.len() as f64;
    assert!(
        (3.5..4.5).contains(&ratio),
        "{} dense points, {} on the sub-grid",
        dense.points.len(),
        sparse.points.len()
    );
    // Every pixel the mask covers fully, on the finest level, is a dense point.
    let inside = dense.points.iter().filter(|p| !p.ring).count();
    assert!((119 * 59..=121 * 61).contains(&inside), "{inside} of the board's ~7200 finest pixels");
    // An object within the budget is searched on all its pixels and has no second copy.
    assert!(template().dense_finest().is_none());
}

#[test]
fn rival_angles_pay_in_the_angle_margin_for_the_bare_platform_they_leave_the_object_on() {
    use pr3_align::{align_judged, Acceptance};
    let cfg = AlignConfig::default();
    // About a jenga block's size in the dev data (200 × 66 px): turned 10° about its
    // centre, its ends move 17 px sideways.
    let long_block = |pose: ImagePose| {
        paint_object(pose, |a, b, _| {
            let across = b.abs() / 33.0;
            (a.abs() <= 100.0 && b.abs() <= 33.0).then_some([200.0 - 40.0 * across, 150.0 - 30.0 * across, 90.0])
        })
    };
    let annotated = ImagePose::new(160.0, 120.0, 20.0);
    let (image, mask) = long_block(annotated);
    let platform = RgbImage::from_pixel(W, H, Rgb([90, 100, 120]));
    let template = Template::new(&image, &mask, annotated, 2, &cfg).unwrap().with_background(&platform).unwrap();
    let truth = ImagePose::new(165.0, 125.0, 110.0);
    let (image, _) = long_block(truth);
    let weighed = |bare_weight: f64| {
        let cfg = AlignConfig { accept: Acceptance { bare_weight, ..cfg.accept }, ..cfg };
        align_judged(&template, &image, &truth, &cfg)
    };
    let (plain, weighted) = (weighed(0.0), weighed(4.0));
    // The pose itself lies on the block: the same pose, the same share (none).
    assert_eq!((plain.pose, plain.bare_share), (weighted.pose, weighted.bare_share));
    assert_eq!(weighted.bare_share, Some(0.0));
    // Turned 10° or more about its centre, the block's corners reach onto the
    // platform, if mostly within the blur's reach: about 1 % of it bare at 10°.
    let (plain_margin, weighted_margin) = (plain.angle_margin.unwrap(), weighted.angle_margin.unwrap());
    assert!(weighted_margin > plain_margin + 0.02, "margin {plain_margin} unweighted, {weighted_margin} weighted");
    assert_eq!(weighted.doubt(&cfg.accept), None);
}

#[test]
fn a_block_slid_out_from_under_a_plate_onto_bare_platform_is_taken_back() {
    use pr3_align::{align_judged, Acceptance};
    let cfg = AlignConfig::default();
    let wood = |a: f64, b: f64| {
        let across = b.abs() / 33.0;
        (a.abs() <= 100.0 && b.abs() <= 33.0).then_some([200.0 - 40.0 * across, 150.0 - 30.0 * across, 90.0])
    };
    let annotated = ImagePose::new(160.0, 120.0, 20.0);
    let (image, mask) = paint_object(annotated, |a, b, _| wood(a, b));
    let platform = RgbImage::from_pixel(W, H, Rgb([90, 100, 120]));
    let template = Template::new(&image, &mask, annotated, 2, &cfg).unwrap().with_background(&platform).unwrap();
    // The block's lower 80 px under a plate in the wood's negative (its colours
    // and its shading across the block inverted), which costs the template more
    // than bare platform does.
    let truth = ImagePose::new(165.0, 125.0, 110.0);
    let (image, _) = paint_object(truth, |a, b, _| {
        let plate = a < -20.0 && a > -130.0 && b.abs() <= 60.0;
        if plate {
            Some(wood(0.0, b).unwrap_or([90.0, 100.0, 120.0]).map(|v| 255.0 - v))
        } else {
            wood(a, b)
        }
    });
    // The window's best slid 30 px out from under the plate, its far end on the
    // platform.
    let (s, c) = truth.theta_deg.to_radians().sin_cos();
    let prior = ImagePose::new(truth.u + 30.0 * c, truth.v - 30.0 * s, truth.theta_deg);
    let narrow = AlignConfig { search_radius_px: 6.0, global_below: None, ..cfg };
    let weighed = |bare_weight: f64| {
        let cfg = AlignConfig { accept: Acceptance { bare_weight, ..cfg.accept }, ..narrow };
        align_judged(&template, &image, &prior, &cfg)
    };
    let off = |p: &ImagePose| (p.u - truth.u).hypot(p.v - truth.v);
    let (plain, weighted) = (weighed(0.0), weighed(cfg.accept.bare_weight));
    assert!(off(&plain.pose) > 20.0, "by the score alone the slid pose stays: {plain:?}");
    assert!(plain.bare_share.is_some_and(|b| b > 0.05), "{plain:?}");
    assert!(off(&weighted.pose) < 1.0, "{weighted:?}");
    assert_eq!(weighted.bare_share, Some(0.0));
    assert_eq!(weighted.doubt(&cfg.accept), None, "{weighted:?}");
}

/// `image` with a long pale bar painted over it: 30 px wide, through `(u, v)` at
/// `theta_deg`, across the whole image. To a plain block's template any piece of
/// it is a look-alike: a straight-edged band of its width.
fn with_bar(mut image: RgbImage, u: f64, v: f64, theta_deg: f64) -> RgbImage {
    let (s, c) = theta_deg.to_radians().sin_cos();
    for y in 0..H {
        for x in 0..W {
            let (du, dv) = (x as f64 + 0.5 - u, y as f64 + 0.5 - v);
            if (s * du + c * dv).abs() <= 15.0 {
                image.put_pixel(x, y, Rgb([205, 210, 220]));
            }
        }
    }
    image
}

/// [`block`] with a dark stamp burned into its middle, which a plain bar lacks.
fn stamped_block(pose: ImagePose) -> (RgbImage, GrayImage) {
    paint_object(pose, |a, b, _| {
        let across = b.abs() / 15.0;
        let stamp = a.abs() <= 30.0 && b.abs() <= 9.0;
        (a.abs() <= 50.0 && b.abs() <= 15.0).then_some(if stamp {
            [90.0, 60.0, 40.0]
        } else {
            [200.0 - 40.0 * across, 150.0 - 30.0 * across, 90.0]
        })
    })
}

#[test]
fn a_look_alike_in_the_window_scoring_well_short_of_the_object_sends_the_search_over_the_whole_image() {
    use pr3_align::{typical_score, whole_image_below};
    let cfg = AlignConfig::default();
    let annotated = ImagePose::new(150.0, 110.0, 20.0);
    let (image, mask) = stamped_block(annotated);
    let template = Template::new(&image, &mask, annotated, 2, &cfg).expect("template builds");
    // The unlabeled images: the block alone, anywhere.
    let unlabeled: Vec<RgbImage> = [(90.0, 80.0, 0.0), (200.0, 150.0, 75.0), (160.0, 100.0, 140.0)]
        .map(|(u, v, t)| stamped_block(ImagePose::new(u, v, t)).0)
        .into();
    let typical = typical_score(&template, &unlabeled, &cfg).expect("three images");
    assert!(typical > 0.9, "the block alone matches itself: {typical}");
    assert_eq!(typical_score(&template, &[], &cfg), None);
    // The block at one end of the image, a bar at the other where the network looked.
    let truth = ImagePose::new(240.0, 170.0, 30.0);
    let image = with_bar(stamped_block(truth).0, 70.0, 60.0, 110.0);
    let prior = ImagePose::new(70.0, 60.0, 0.0);
    let window = AlignConfig { search_radius_px: 30.0, global_below: None, ..cfg };
    let off = |p: &ImagePose| (p.u - truth.u).hypot(p.v - truth.v);
    let on_the_bar = align(&template, &image, &prior, &window);
    assert!(off(&on_the_bar.pose) > 100.0, "{on_the_bar:?}");
    // Above the acceptance's least score, so the fixed threshold leaves it be...
    assert!(on_the_bar.score > cfg.accept.min_score, "{on_the_bar:?}");
    let fixed = align(&template, &image, &prior, &AlignConfig { global_below: Some(cfg.accept.min_score), ..window });
    assert!(off(&fixed.pose) > 100.0, "{fixed:?}");
    // ...but well short of what the block scores where it is seen.
    let below = whole_image_below(typical, &cfg.accept);
    assert!(on_the_bar.score < below, "{} against {below}", on_the_bar.score);
    let found = align(&template, &image, &prior, &AlignConfig { global_below: Some(below), ..window });
    assert!(off(&found.pose) < 1.0 && angle_error_deg(found.pose.theta_deg, truth.theta_deg, 2) < 1.0, "{found:?}");
}

#[test]
fn the_whole_image_threshold_is_a_share_of_the_typical_score_and_never_under_the_least_score_accepted() {
    use pr3_align::{whole_image_below, Acceptance, WHOLE_IMAGE_SHARE};
    let accept = Acceptance::default();
    assert!((whole_image_below(0.9, &accept) - WHOLE_IMAGE_SHARE * 0.9).abs() < 1e-12);
    assert_eq!(whole_image_below(0.3, &accept), accept.min_score);
}
