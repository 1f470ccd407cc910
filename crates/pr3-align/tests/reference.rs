//! The parallax offset: a tall object off the optical axis is found displaced
//! outward by its height unless the scene's heights anchor the template.

use image::{GrayImage, Rgb, RgbImage};
use pr3_align::{
    align, fit_parallax, fit_reference_offset, gamma_from_cells, plane_through_cells, silhouette_for, AlignConfig,
    Anchor, CellHeight, ParallaxFit, SceneHeights, Template,
};
use pr3_types::ImagePose;

const W: u32 = 400;
const H: u32 = 300;
const CENTRE: (f64, f64) = (W as f64 / 2.0, H as f64 / 2.0);

/// A textured disc (radius 50 px, a pattern in the object's frame so that every
/// part of it has structure and no rotation maps it onto itself), its reference
/// point at `pose`, its whole visible surface standing `lift` (as a parallax
/// height) above the reference point: drawn at P + (P − c)·lift.
fn render(pose: ImagePose, lift: f64) -> (RgbImage, GrayImage) {
    render_with(pose, lift, |a, b| {
        Some([
            0.5 + 0.35 * (a / 6.0).sin() * (b / 9.0).cos(),
            0.5 + 0.35 * (b / 5.0 + a / 11.0).sin(),
            0.35 + 0.25 * ((a + 2.0 * b) / 13.0).cos(),
        ])
    })
}

/// As [`render`] with `surface(a, b)` (object frame) the colour of the disc, `None`
/// for its plain colour.
fn render_with(pose: ImagePose, lift: f64, surface: impl Fn(f64, f64) -> Option<[f64; 3]>) -> (RgbImage, GrayImage) {
    let (s, c) = pose.theta_deg.to_radians().sin_cos();
    let centre = (pose.u + (pose.u - CENTRE.0) * lift, pose.v + (pose.v - CENTRE.1) * lift);
    let mut image = RgbImage::new(W, H);
    let mut mask = GrayImage::new(W, H);
    for y in 0..H {
        for x in 0..W {
            let (du, dv) = (f64::from(x) + 0.5 - centre.0, f64::from(y) + 0.5 - centre.1);
            // Object frame: forward +a, left +b (screen up at 0°).
            let (a, b) = (c * du - s * dv, -(s * du + c * dv));
            let mut value = [0.3, 0.35, 0.45];
            if a.hypot(b) <= 50.0 {
                value = surface(a, b).unwrap_or([0.85, 0.75, 0.2]);
                mask.put_pixel(x, y, image::Luma([255]));
            }
            image.put_pixel(x, y, Rgb(value.map(|v| (v * 255.0).round() as u8)));
        }
    }
    (image, mask)
}

#[test]
fn scene_heights_give_the_parallax_of_top_and_platform_and_refuse_impossible_scenes() {
    let heights = SceneHeights { camera_m: 1.4081, object_top_m: 0.1, reference_m: 0.05 };
    assert!((heights.top_parallax() - 0.05 / 1.3081).abs() < 1e-12);
    assert!((heights.platform_parallax() + 0.05 / 1.4081).abs() < 1e-12);
    assert!(heights.check().is_ok());
    let above = SceneHeights { reference_m: 0.2, ..heights };
    assert!(above.check().unwrap_err().contains("above the object's top"));
    let through = SceneHeights { object_top_m: 1.5, ..heights };
    assert!(through.check().unwrap_err().contains("not below the camera"));
    let nan = SceneHeights { camera_m: f64::NAN, ..heights };
    assert!(nan.check().is_err());
}

/// The views the offset is fitted on: off the axis in every direction, turned.
const VIEWS: [(f64, f64, f64); 8] = [
    (70.0, 60.0, 30.0),
    (330.0, 70.0, 110.0),
    (80.0, 235.0, 200.0),
    (320.0, 230.0, 290.0),
    (200.0, 60.0, 250.0),
    (65.0, 150.0, 75.0),
    (335.0, 150.0, 160.0),
    (200.0, 240.0, 340.0),
];

#[test]
fn the_offset_anchors_a_structured_top_and_removes_the_outward_displacement() {
    // The object's surface, all of it structured, stands at its top, 0.04 (as a
    // parallax height) above the reference point: 4 % of the distance from the image
    // centre, 5.6 px at 140 px out.
    let lift = 0.04;
    let heights = SceneHeights { camera_m: 1.04, object_top_m: 0.04, reference_m: 0.0 };
    assert!((heights.top_parallax() - lift).abs() < 1e-12);
    let annotated = ImagePose::new(CENTRE.0, CENTRE.1, 0.0);
    let (image, mask) = render(annotated, lift);
    let cfg = AlignConfig::default();
    let template = Template::new(&image, &mask, annotated, 1, &cfg).unwrap();
    let views: Vec<RgbImage> = VIEWS.iter().map(|&(u, v, t)| render(ImagePose::new(u, v, t), lift).0).collect();
    let parallax = fit_parallax(&template, &views, &cfg, |_, _| {});
    assert_eq!(parallax.aligned.len(), views.len(), "every view aligned");
    let fitted = template.clone().with_parallax(parallax.model);
    let aligned: Vec<_> = parallax.aligned.iter().map(|&(i, pose)| (&views[i], pose)).collect();
    let fit = fit_reference_offset(&fitted, &aligned, &heights).expect("cells fitted");
    assert_eq!(fit.anchor, Anchor::Top, "a structured view anchors at its top: {fit:?}");
    assert!((fit.offset - lift).abs() < 0.004, "offset {:.4}, planted {lift}: {fit:?}", fit.offset);

    // A new view off the axis: the flat model finds the surface, 140·0.04 px out;
    // with the offset, the reference point.
    let truth = ImagePose::new(CENTRE.0 + 140.0, CENTRE.1, 45.0);
    let (view, _) = render(truth, lift);
    let error = |t: &Template| {
        let p = align(t, &view, &truth, &cfg).pose;
        (p.u - truth.u).hypot(p.v - truth.v)
    };
    let anchored = fitted.clone().with_parallax(pr3_align::ParallaxModel { offset: fit.offset, ..parallax.model });
    let (before, after) = (error(&fitted), error(&anchored));
    assert!(before > 4.5, "the flat model is displaced outward: {before:.2} px");
    assert!(after < 0.8, "the anchored model finds the reference point: {after:.2} px (flat {before:.2})");
}

#[test]
fn a_flat_textured_patch_is_one_face_and_stands_at_the_top() {
    // A plain disc with one small printed patch: only the patch's cells can be
    // fitted, at one height: one face, which a camera above sees whole only as the
    // object's top.
    let lift = 0.02;
    let patch = |a: f64, b: f64| {
        ((20.0..40.0).contains(&a) && b.abs() < 10.0)
            .then(|| [0.5 + 0.4 * (a / 3.0).sin(), 0.5 + 0.4 * (b / 2.5).cos(), 0.4 + 0.3 * ((a - b) / 4.0).sin()])
    };
    let heights = SceneHeights { camera_m: 1.0, object_top_m: 0.1, reference_m: 0.05 };
    let annotated = ImagePose::new(CENTRE.0, CENTRE.1, 0.0);
    let (image, mask) = render_with(annotated, lift, patch);
    let cfg = AlignConfig::default();
    let template = Template::new(&image, &mask, annotated, 1, &cfg).unwrap();
    let views: Vec<RgbImage> =
        VIEWS.iter().map(|&(u, v, t)| render_with(ImagePose::new(u, v, t), lift, patch).0).collect();
    let parallax = fit_parallax(&template, &views, &cfg, |_, _| {});
    let fitted = template.clone().with_parallax(parallax.model);
    let aligned: Vec<_> = parallax.aligned.iter().map(|&(i, pose)| (&views[i], pose)).collect();
    let fit = fit_reference_offset(&fitted, &aligned, &heights).expect("the patch's cells fitted");
    assert!(fit.cells_used * 2 < fit.cells, "the plain rest is not fitted: {fit:?}");
    assert_eq!(fit.anchor, Anchor::Top, "one face: {fit:?}");
    let at_top = heights.top_parallax() - fit.highest_cell;
    assert!((fit.offset - at_top).abs() < 1e-12, "{fit:?}");
    // The face's edge is the outline facing away from the centre; the rest of it
    // stands where the appearance does.
    let outline = silhouette_for(&fit).expect("a top face gives the outline's height");
    assert_eq!((outline.outward, outline.inward), (heights.top_parallax(), fit.offset));
}

#[test]
fn cells_spread_over_the_body_stand_midway_between_platform_and_top() {
    // The textured surface is a ramp, 0.005 at its back to 0.035 at its front, under
    // a top at 0.04 (a point the camera does not resolve): its cells span most of the
    // object's height, so nothing says which of them is the top, and they are put in
    // the middle of platform (0) to top, which is where the ramp's middle, 0.02, is.
    let heights = SceneHeights { camera_m: 1.0, object_top_m: 0.04 / 1.04, reference_m: 0.0 };
    let (template, views, parallax) = ramp_fit();
    let fitted = template.clone().with_parallax(parallax.model);
    let aligned: Vec<_> = parallax.aligned.iter().map(|&(i, pose)| (&views[i], pose)).collect();
    let fit = fit_reference_offset(&fitted, &aligned, &heights).expect("cells fitted");
    let spread = (fit.highest_cell - fit.lowest_cell) / (fit.top_parallax - fit.platform_parallax);
    assert!(spread > 0.4, "the ramp's cells span much of the height: {spread:.2} ({fit:?})");
    assert_eq!(fit.anchor, Anchor::Middle, "{fit:?}");
    assert_eq!(silhouette_for(&fit), None, "the widest contour lies somewhere on the body");
    assert!((fit.offset - 0.02).abs() < 0.004, "offset {:.4}, the ramp's middle 0.02: {fit:?}", fit.offset);
}

#[test]
fn the_gradient_is_the_plane_through_the_cells_own_heights() {
    // The ramp rises 0.015 over 50 px toward the object's front, which at 0° is
    // image +u: γ = (3e-4, 0) per px.
    let (_, _, parallax) = ramp_fit();
    assert!(parallax.cells.len() >= 3, "cells enough for a plane: {:?}", parallax.cells);
    assert!(parallax.rounds >= 1, "measured again under its own plane: {} rounds", parallax.rounds);
    assert_eq!(Some(parallax.model.gamma), parallax.plane.map(|p| p.gamma), "γ is the cells' plane");
    let [gx, gy] = parallax.model.gamma;
    assert!((gx - 3e-4).abs() < 0.5e-4 && gy.abs() < 0.5e-4, "γ ({gx:.2e}, {gy:.2e}), the ramp's (3.00e-4, 0)");
}

#[test]
fn a_plane_needs_three_cells_off_one_line() {
    let cell = |x: f64, y: f64, points: usize| CellHeight {
        centre: [x, y],
        points,
        height: 0.01 + 2e-4 * x - 1e-4 * y,
        sharpness: 1.0,
        peak: 1.0,
        prominence: 1.0,
    };
    let cells = [cell(-40.0, -20.0, 30), cell(35.0, -25.0, 80), cell(0.0, 30.0, 50), cell(20.0, 10.0, 24)];
    let [gx, gy] = gamma_from_cells(&cells).expect("four cells span a plane");
    assert!((gx - 2e-4).abs() < 1e-12 && (gy + 1e-4).abs() < 1e-12, "({gx:e}, {gy:e})");
    assert_eq!(gamma_from_cells(&cells[..2]), None, "two cells");
    let on_a_line = [cell(-40.0, -20.0, 30), cell(0.0, 0.0, 30), cell(40.0, 20.0, 30)];
    assert_eq!(gamma_from_cells(&on_a_line), None, "the gradient across the line is unknown");
}

#[test]
fn the_plane_weighs_cells_by_sharpness_and_takes_faint_cells_only_without_a_clear_plane() {
    let plane = |x: f64, y: f64| 0.01 + 2e-4 * x - 1e-4 * y;
    let cell = |x: f64, y: f64, height: f64, sharpness: f64, peak: f64| CellHeight {
        centre: [x, y],
        points: 40,
        height,
        sharpness,
        peak,
        prominence: 0.2,
    };
    let clear: Vec<CellHeight> =
        [(-40.0, -20.0), (35.0, -25.0), (0.0, 30.0)].iter().map(|&(x, y)| cell(x, y, plane(x, y), 1.0, 0.8)).collect();
    assert!(clear.iter().all(CellHeight::is_clear));
    let close = |g: Option<[f64; 2]>, want: [f64; 2]| {
        let g = g.expect("a plane");
        assert!((g[0] - want[0]).abs() < 1e-12 && (g[1] - want[1]).abs() < 1e-12, "{g:?} against {want:?}");
    };
    // A cell whose curve has no curvature tells nothing, however far off it lies.
    let mut with_flat = clear.clone();
    with_flat.push(cell(20.0, 10.0, 0.5, 0.0, 0.8));
    close(gamma_from_cells(&with_flat), [2e-4, -1e-4]);
    // Faint cells off the clear plane do not move it where the clear cells span one...
    let faint = |x: f64, y: f64| cell(x, y, plane(x, y) + 1e-3 * x, 0.5, 0.3);
    let mut mixed = clear.clone();
    mixed.extend([faint(20.0, 10.0), faint(-20.0, 25.0), faint(40.0, 5.0)]);
    assert!(!mixed[3].is_clear());
    close(plane_through_cells(&mixed).map(|p| p.gamma), [2e-4, -1e-4]);
    assert_eq!(plane_through_cells(&mixed).map(|p| (p.cells, p.clear)), Some((3, 3)), "through the clear cells");
    // ...but give it where they do not: two clear cells and three faint ones, all on
    // one plane.
    let steep = |x: f64, _y: f64| 0.01 + 5e-4 * x;
    let few = [cell(-40.0, -20.0, steep(-40.0, -20.0), 1.0, 0.8), cell(35.0, -25.0, steep(35.0, -25.0), 1.0, 0.8)];
    let mut sparse = few.to_vec();
    sparse.extend([(20.0, 10.0), (-20.0, 25.0), (40.0, 5.0)].iter().map(|&(x, y)| cell(x, y, steep(x, y), 0.5, 0.3)));
    assert_eq!(gamma_from_cells(&few), None, "two clear cells span no plane");
    close(plane_through_cells(&sparse).map(|p| p.gamma), [5e-4, 0.0]);
    assert_eq!(plane_through_cells(&sparse).map(|p| (p.cells, p.clear)), Some((5, 2)), "through every cell");
}

/// The ramp of the two tests above, 0.005 at its back to 0.035 at its front: its
/// template (annotated at the image centre), the VIEWS, and the parallax fitted on
/// them.
fn ramp_fit() -> (Template, Vec<RgbImage>, ParallaxFit) {
    let ramp = |a: f64| 0.02 + 0.015 * a / 50.0;
    let annotated = ImagePose::new(CENTRE.0, CENTRE.1, 0.0);
    let (image, mask) = render_ramp(annotated, ramp);
    let cfg = AlignConfig::default();
    let template = Template::new(&image, &mask, annotated, 1, &cfg).unwrap();
    let views: Vec<RgbImage> = VIEWS.iter().map(|&(u, v, t)| render_ramp(ImagePose::new(u, v, t), ramp).0).collect();
    let parallax = fit_parallax(&template, &views, &cfg, |_, _| {});
    (template, views, parallax)
}

/// [`render`]'s textured disc with its surface at parallax height `height(a)` (a:
/// the object-frame forward coordinate): the point at object offset o is drawn at
/// P + R·o + (P − c)·height, found per pixel by a few fixed-point steps.
fn render_ramp(pose: ImagePose, height: impl Fn(f64) -> f64) -> (RgbImage, GrayImage) {
    let (s, c) = pose.theta_deg.to_radians().sin_cos();
    let e = (pose.u - CENTRE.0, pose.v - CENTRE.1);
    let mut image = RgbImage::new(W, H);
    let mut mask = GrayImage::new(W, H);
    for y in 0..H {
        for x in 0..W {
            let (qu, qv) = (f64::from(x) + 0.5 - pose.u, f64::from(y) + 0.5 - pose.v);
            let (mut a, mut b) = (0.0, 0.0);
            for _ in 0..6 {
                let h = height(a);
                let (du, dv) = (qu - e.0 * h, qv - e.1 * h);
                (a, b) = (c * du - s * dv, -(s * du + c * dv));
            }
            let mut value = [0.3, 0.35, 0.45];
            if a.hypot(b) <= 50.0 {
                value = [
                    0.5 + 0.35 * (a / 6.0).sin() * (b / 9.0).cos(),
                    0.5 + 0.35 * (b / 5.0 + a / 11.0).sin(),
                    0.35 + 0.25 * ((a + 2.0 * b) / 13.0).cos(),
                ];
                mask.put_pixel(x, y, image::Luma([255]));
            }
            image.put_pixel(x, y, Rgb(value.map(|v| (v * 255.0).round() as u8)));
        }
    }
    (image, mask)
}
