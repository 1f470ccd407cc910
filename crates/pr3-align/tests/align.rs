//! Alignment of a rendered, asymmetric object: the pose is recovered from a prior
//! that is off in position and arbitrary in angle, under a change of light.

use image::{GrayImage, Rgb, RgbImage};
use pr3_align::{align, AlignConfig, AngleSearch, Template};
use pr3_types::{angle_error_deg, ImagePose};

const W: u32 = 320;
const H: u32 = 240;

/// Paints the object (an ellipse body with a darker head disc and a red tip, so no
/// rotation but the identity maps it onto itself) at `pose`. Light: each channel is
/// `gain * value + offset`; the background is a vertical ramp of `background`.
fn render(pose: ImagePose, gain: f32, offset: f32, background: [f32; 3]) -> (RgbImage, GrayImage) {
    let (s, c) = pose.theta_deg.to_radians().sin_cos();
    let mut image = RgbImage::new(W, H);
    let mut mask = GrayImage::new(W, H);
    for y in 0..H {
        for x in 0..W {
            // Into the object frame: forward axis +a, left axis +b (screen up at 0°).
            let (du, dv) = (x as f64 + 0.5 - pose.u, y as f64 + 0.5 - pose.v);
            let a = c * du - s * dv;
            let b = -s * du - c * dv;
            let body = (a / 36.0).powi(2) + (b / 22.0).powi(2) <= 1.0;
            let head = (a - 18.0).powi(2) + b.powi(2) <= 13.0f64.powi(2);
            let tip = (a - 36.0).abs() < 6.0 && b.abs() < 4.0;
            let ramp = 0.8 + 0.2 * y as f32 / H as f32;
            let mut value = background.map(|v| v * ramp);
            if body || tip {
                value = if tip {
                    [0.9, 0.3, 0.1]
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
