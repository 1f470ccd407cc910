//! The simulated scene and camera against the data set they are built from: at the
//! nominal view the camera gives back the annotated image; elsewhere the object and
//! its ground truth move as the camera geometry says.

use image::RgbImage;
use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
use pr3_synth::Dataset;
use std::path::Path;
use ur_kinematics::TcpPose;
use ur_sim::scene::{Lighting, ObjectPose, Scene, SceneError, SceneGeometry};

fn duck() -> Dataset {
    Dataset::load(&Path::new(env!("CARGO_MANIFEST_DIR")).join("../../data/duck")).expect("data/duck loads")
}

fn scene(dataset: &Dataset) -> Scene {
    let mut scene = Scene::from_dataset(dataset, SceneGeometry::default()).expect("scene");
    scene.lighting = Lighting::NONE;
    scene
}

fn p0(scene: &Scene) -> TcpPose {
    scene.geometry().nominal_tcp
}

/// Pixels per metre of the object's reference plane in the data set's top view,
/// from dataset.json's numbers alone: f / (camera height - reference height).
fn reference_scale(dataset: &Dataset) -> f64 {
    let camera = dataset.meta.camera.unwrap();
    camera.fx / (camera.height_m - dataset.meta.reference_height_m.unwrap())
}

fn channel_diff(a: &image::Rgb<u8>, b: &image::Rgb<u8>) -> u8 {
    (0..3).map(|c| a.0[c].abs_diff(b.0[c])).max().unwrap()
}

#[test]
fn the_nominal_view_of_the_annotated_pose_is_the_annotated_image() {
    let dataset = duck();
    let scene = scene(&dataset);
    let rendered = scene.render(&p0(&scene), 1);
    let (annotated, background) = (dataset.image.to_rgb8(), dataset.background.to_rgb8());
    let (mut object_px, mut platform_px) = (0, 0);
    for (x, y, mask) in dataset.mask.enumerate_pixels() {
        let near_edge = (x.saturating_sub(3)..=(x + 3).min(895))
            .any(|i| (y.saturating_sub(3)..=(y + 3).min(599)).any(|j| dataset.mask.get_pixel(i, j).0[0] != mask.0[0]));
        if near_edge {
            continue;
        }
        let pixel = rendered.get_pixel(x, y);
        if mask.0[0] == 255 {
            object_px += 1;
            assert!(channel_diff(pixel, annotated.get_pixel(x, y)) <= 1, "object pixel ({x}, {y}) differs");
        } else if mask.0[0] == 0 {
            // The annotated image has the object's shadow here; the background not.
            platform_px += 1;
            assert!(channel_diff(pixel, background.get_pixel(x, y)) <= 1, "platform pixel ({x}, {y}) differs");
        }
    }
    assert!(object_px > 5_000 && platform_px > 400_000, "{object_px} object, {platform_px} platform pixels compared");
    let truth = scene.ground_truth(&p0(&scene)).image.unwrap();
    let label = &dataset.label;
    assert!((truth.u - label.u).abs() < 1e-6 && (truth.v - label.v).abs() < 1e-6, "{truth:?} vs {label:?}");
    assert!((truth.theta_deg - label.theta_deg).abs() < 1e-6, "{truth:?} vs {label:?}");
}

/// The object's silhouette: pixels that change when the object is taken away.
fn silhouette(scene: &mut Scene, tcp: &TcpPose) -> Vec<bool> {
    let with = scene.render(tcp, 1);
    let object = scene.object;
    scene.object = ObjectPose { x: object.x + 50.0, ..object };
    let without = scene.render(tcp, 1);
    scene.object = object;
    with.pixels().zip(without.pixels()).map(|(a, b)| channel_diff(a, b) > 12).collect()
}

#[test]
fn moving_the_object_moves_its_image_as_the_top_view_geometry_says() {
    let dataset = duck();
    let mut scene = scene(&dataset);
    let tcp = p0(&scene);
    let a = scene.annotated_pose();
    let (dx, dy, dalpha) = (0.03, -0.02, 40f64.to_radians());
    scene.object = ObjectPose { x: a.x + dx, y: a.y + dy, alpha: a.alpha + dalpha };

    // Image +u = base +x, image -v = base +y at P0; θ turns with α.
    let s = reference_scale(&dataset);
    let label = &dataset.label;
    let (u, v, theta) = (label.u + s * dx, label.v - s * dy, label.theta_deg + dalpha.to_degrees());
    let truth = scene.ground_truth(&tcp);
    let seen = truth.image.unwrap();
    assert!(truth.in_view);
    assert!((seen.u - u).abs() < 1e-6 && (seen.v - v).abs() < 1e-6, "{seen:?}, expected ({u}, {v})");
    assert!((seen.theta_deg - theta).abs() < 1e-6, "{seen:?}, expected θ {theta}");

    // Every object pixel of the annotated mask, turned and moved on screen the same
    // way, lands inside the rendered silhouette.
    let inside = silhouette(&mut scene, &tcp);
    let (cos, sin) = (dalpha.cos(), dalpha.sin());
    let (mut hits, mut total) = (0, 0);
    for (x, y, m) in dataset.mask.enumerate_pixels() {
        if m.0[0] < 255 {
            continue;
        }
        let (du, dv) = (x as f64 + 0.5 - label.u, y as f64 + 0.5 - label.v);
        // Counter-clockwise on screen (v down): (du, dv) -> (c du + s dv, -s du + c dv).
        let (nu, nv) = (u + cos * du + sin * dv, v - sin * du + cos * dv);
        total += 1;
        hits += usize::from(inside[nv as usize * 896 + nu as usize]);
    }
    let area = inside.iter().filter(|&&b| b).count();
    assert!(hits as f64 > 0.97 * total as f64, "{hits} of {total} mask pixels inside the silhouette");
    assert!((area as f64 / total as f64 - 1.0).abs() < 0.05, "silhouette {area} px, mask {total} px");
}

#[test]
fn an_oblique_view_sees_the_object_texture_where_the_pinhole_projects_it() {
    let dataset = duck();
    let mut scene = scene(&dataset);
    let a = scene.annotated_pose();
    scene.object = ObjectPose { x: a.x - 0.02, y: a.y + 0.03, alpha: a.alpha - 1.0 };
    // The camera 0.8 m from the object, its optical axis through the reference point,
    // tilted 20° about its x axis and 10° about its y axis from looking straight down.
    let p0_camera = scene.camera_pose(&p0(&scene));
    let rotation = p0_camera.rotation * UnitQuaternion::from_euler_angles(20f64.to_radians(), 10f64.to_radians(), 0.0);
    let reference =
        Vector3::new(scene.object.x, scene.object.y, scene.platform_z() + dataset.meta.reference_height_m.unwrap());
    let camera = Isometry3::from_parts(Translation3::from(reference - rotation * Vector3::z() * 0.8), rotation);
    let tcp = TcpPose::from_isometry(&(camera * scene.geometry().camera_in_flange.inverse()));
    let truth = scene.ground_truth(&tcp);
    assert!(truth.in_view, "{truth:?}");
    let rendered = scene.render(&tcp, 1);

    // Texture points of the annotated image: their place on the object's plane by the
    // top view's scale, carried along with the object, projected by the pinhole.
    let s = reference_scale(&dataset);
    let (label, annotated) = (&dataset.label, dataset.image.to_rgb8());
    let (object, camera) = (scene.object, scene.camera());
    let to_camera = truth.camera.inverse();
    let colour_error = |shift: f64| {
        let mut sum = 0.0;
        let mut n = 0;
        for y in (4..596).step_by(3) {
            for x in (4..892).step_by(3) {
                let interior =
                    (x - 4..=x + 4).all(|i| (y - 4..=y + 4).all(|j| dataset.mask.get_pixel(i, j).0[0] == 255));
                if !interior {
                    continue;
                }
                let (du, dv) = (x as f64 + 0.5 - label.u, y as f64 + 0.5 - label.v);
                // Offset on the plane in the annotated pose, then turned by the object's motion.
                let (ox, oy) = (du / s, -dv / s);
                let turn = object.alpha - a.alpha;
                let (wx, wy) = (ox * turn.cos() - oy * turn.sin(), ox * turn.sin() + oy * turn.cos());
                let p = nalgebra::Point3::new(object.x + wx, object.y + wy, truth.reference_point.z);
                let (u, v) = camera.project(&(to_camera * p)).unwrap();
                let seen = rendered.get_pixel((u + shift) as u32, v as u32);
                sum += f64::from(channel_diff(seen, annotated.get_pixel(x, y)));
                n += 1;
            }
        }
        assert!(n > 500, "{n} texture points");
        sum / n as f64
    };
    let (aligned, shifted) = (colour_error(0.0), colour_error(6.0));
    assert!(aligned < 8.0 && shifted > 2.0 * aligned, "colour error {aligned:.1} DN aligned, {shifted:.1} DN 6 px off");
}

#[test]
fn captures_vary_mildly_and_reproducibly() {
    let dataset = duck();
    let mut scene = scene(&dataset);
    let tcp = p0(&scene);
    let nominal = scene.render(&tcp, 1);
    scene.lighting = Lighting { strength: 1.0, seed: 11 };
    let (first, again, second) = (scene.render(&tcp, 1), scene.render(&tcp, 1), scene.render(&tcp, 2));
    assert_eq!(first, again, "capture 1 of seed 11 is one image");
    assert_ne!(first, second);
    let mean = |img: &RgbImage| img.as_raw().iter().map(|&b| f64::from(b)).sum::<f64>() / img.as_raw().len() as f64;
    for img in [&first, &second] {
        let ratio = mean(img) / mean(&nominal);
        assert!((0.85..1.15).contains(&ratio), "brightness ratio {ratio:.3}");
    }
}

#[test]
fn a_scene_needs_the_camera_and_a_camera_that_looks_down() {
    let mut dataset = duck();
    let tilted = SceneGeometry { nominal_tcp: TcpPose([0.0, -0.45, 0.35, 2.0, 0.0, 0.0]), ..SceneGeometry::default() };
    let e = Scene::from_dataset(&dataset, tilted).err().unwrap();
    assert!(matches!(e, SceneError::NotLookingDown(..)), "{e}");
    assert!(e.to_string().contains("does not look down"), "{e}");
    dataset.meta.camera = None;
    let e = Scene::from_dataset(&dataset, SceneGeometry::default()).err().unwrap();
    assert!(e.to_string().contains("dataset.json has no camera"), "{e}");
}
