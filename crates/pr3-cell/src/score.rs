//! How well an inspection did, from the simulator's ground truth: the camera's
//! pose relative to the object at each viewpoint against the relative pose that
//! was taught, and the image captured there against the teach-time image on the
//! object's region (zero-mean normalised cross-correlation).
//!
//! The object's region comes from the simulator's own renderer, used as an
//! oracle: the view from the taught TCP pose rendered without light variation
//! with the object where it was taught and with the object gone; where the two
//! differ is the object.

use anyhow::{anyhow, Context, Result};
use image::{GrayImage, RgbImage};
use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
use pr3_proto::v1 as pb;
use std::path::Path;
use ur_kinematics::TcpPose;
use ur_sim::scene::{Lighting, ObjectPose, Scene, SceneGeometry};

/// The object's frame in the base frame (at platform height 0: heights cancel in
/// a relative pose because the object only moves on the platform).
pub fn object_frame(o: &pb::ObjectPlacement) -> Isometry3<f64> {
    Isometry3::from_parts(
        Translation3::new(o.x_m, o.y_m, 0.0),
        UnitQuaternion::from_axis_angle(&Vector3::z_axis(), o.yaw_deg.to_radians()),
    )
}

/// The TCP's pose relative to the object.
pub fn relative(object: &pb::ObjectPlacement, tcp: &TcpPose) -> Isometry3<f64> {
    object_frame(object).inverse() * tcp.to_isometry()
}

/// Position (m) and angle (degrees) between two relative poses.
pub fn difference(a: &Isometry3<f64>, b: &Isometry3<f64>) -> (f64, f64) {
    ((a.translation.vector - b.translation.vector).norm(), a.rotation.angle_to(&b.rotation).to_degrees())
}

/// One visited viewpoint, scored.
#[derive(Clone, Debug)]
pub struct ViewpointScore {
    pub name: String,
    /// Relative-pose error against the taught relative pose.
    pub position_mm: f64,
    pub angle_deg: f64,
    /// ZNCC of the captured image with the teach-time one on the object's region.
    pub ncc: f64,
}

/// Where the object is in the view from each taught viewpoint.
pub struct Regions {
    scene: Scene,
}

/// Pixels whose rendering changes by more than this (sum over RGB) when the object
/// is removed belong to it.
const REGION_THRESHOLD: i32 = 24;

impl Regions {
    /// The scene the simulator renders for the data set folder `scene`.
    pub fn new(scene: &Path) -> Result<Self> {
        let dataset = pr3_synth::Dataset::load(scene).with_context(|| scene.display().to_string())?;
        let mut scene = Scene::from_dataset(&dataset, SceneGeometry::default())?;
        scene.lighting = Lighting { strength: 0.0, seed: 0 };
        Ok(Self { scene })
    }

    /// The object's mask in the view from `tcp` with the object at `object`.
    pub fn mask(&mut self, object: &pb::ObjectPlacement, tcp: &TcpPose) -> GrayImage {
        let placed = ObjectPose { x: object.x_m, y: object.y_m, alpha: object.yaw_deg.to_radians() };
        self.scene.object = placed;
        let with = self.scene.render(tcp, 0);
        self.scene.object = ObjectPose { x: placed.x + 10.0, ..placed };
        let without = self.scene.render(tcp, 0);
        GrayImage::from_fn(with.width(), with.height(), |x, y| {
            let (a, b) = (with.get_pixel(x, y).0, without.get_pixel(x, y).0);
            let change: i32 = (0..3).map(|c| (i32::from(a[c]) - i32::from(b[c])).abs()).sum();
            image::Luma([if change > REGION_THRESHOLD { 255 } else { 0 }])
        })
    }
}

fn gray(png: &[u8]) -> Result<GrayImage> {
    Ok(image::load_from_memory(png).context("an undecodable capture")?.to_luma8())
}

/// ZNCC of two images over the pixels where `mask` is set.
pub fn ncc(a_png: &[u8], b_png: &[u8], mask: &GrayImage) -> Result<f64> {
    let (a, b) = (gray(a_png)?, gray(b_png)?);
    if a.dimensions() != b.dimensions() || a.dimensions() != mask.dimensions() {
        return Err(anyhow!(
            "image sizes differ: {:?}, {:?}, mask {:?}",
            a.dimensions(),
            b.dimensions(),
            mask.dimensions()
        ));
    }
    let points: Vec<(f64, f64)> = mask
        .enumerate_pixels()
        .filter(|(_, _, m)| m.0[0] > 0)
        .map(|(x, y, _)| (f64::from(a.get_pixel(x, y).0[0]), f64::from(b.get_pixel(x, y).0[0])))
        .collect();
    if points.len() < 100 {
        return Err(anyhow!("the object covers only {} pixels of the view", points.len()));
    }
    let n = points.len() as f64;
    let (ma, mb) = points.iter().fold((0.0, 0.0), |(sa, sb), (a, b)| (sa + a / n, sb + b / n));
    let (mut ab, mut aa, mut bb) = (0.0, 0.0, 0.0);
    for (a, b) in &points {
        ab += (a - ma) * (b - mb);
        aa += (a - ma).powi(2);
        bb += (b - mb).powi(2);
    }
    Ok(ab / (aa * bb).sqrt().max(f64::EPSILON))
}

/// A capture as an RGB image (for the contact sheet).
pub fn rgb(png: &[u8]) -> Result<RgbImage> {
    Ok(image::load_from_memory(png).context("an undecodable capture")?.to_rgb8())
}

#[cfg(test)]
mod tests {
    use super::*;
    use image::Luma;

    fn png(image: &GrayImage) -> Vec<u8> {
        let mut bytes = Vec::new();
        image.write_to(&mut std::io::Cursor::new(&mut bytes), image::ImageFormat::Png).unwrap();
        bytes
    }

    #[test]
    fn a_camera_carried_with_the_object_keeps_its_relative_pose() {
        let object = pb::ObjectPlacement { x_m: 0.01, y_m: -0.39, yaw_deg: 20.0 };
        let tcp = TcpPose([0.05, -0.42, 0.2, 3.0, 0.3, 0.1]);
        // Turn the object by 35° about a point and translate it; the TCP the same.
        let motion = Isometry3::from_parts(
            Translation3::new(0.02, -0.01, 0.0),
            UnitQuaternion::from_axis_angle(&Vector3::z_axis(), 35f64.to_radians()),
        );
        let moved_frame = motion * object_frame(&object);
        let (_, _, yaw) = moved_frame.rotation.euler_angles();
        let moved = pb::ObjectPlacement {
            x_m: moved_frame.translation.x,
            y_m: moved_frame.translation.y,
            yaw_deg: yaw.to_degrees(),
        };
        let carried = TcpPose::from_isometry(&(motion * tcp.to_isometry()));
        let (position, angle) = difference(&relative(&moved, &carried), &relative(&object, &tcp));
        assert!(position < 1e-12 && angle < 1e-9, "{position} m, {angle}°");
        // Left where it was, the camera is off by the motion.
        let (position, angle) = difference(&relative(&moved, &tcp), &relative(&object, &tcp));
        assert!(position > 0.01 && (angle - 35.0).abs() < 1e-9, "{position} m, {angle}°");
    }

    #[test]
    fn ncc_is_one_for_the_same_pattern_under_another_light_and_minus_one_for_its_negative() {
        let pattern = GrayImage::from_fn(64, 48, |x, y| Luma([((x * 7 + y * 13) % 200) as u8]));
        let brighter = GrayImage::from_fn(64, 48, |x, y| Luma([pattern.get_pixel(x, y).0[0] / 2 + 40]));
        let negative = GrayImage::from_fn(64, 48, |x, y| Luma([255 - pattern.get_pixel(x, y).0[0]]));
        let mask = GrayImage::from_fn(64, 48, |x, _| Luma([if x < 32 { 255 } else { 0 }]));
        assert!((ncc(&png(&pattern), &png(&brighter), &mask).unwrap() - 1.0).abs() < 0.01);
        assert!((ncc(&png(&pattern), &png(&negative), &mask).unwrap() + 1.0).abs() < 1e-9);
        let tiny = GrayImage::from_fn(64, 48, |x, y| Luma([if x == 0 && y < 10 { 255 } else { 0 }]));
        let error = ncc(&png(&pattern), &png(&pattern), &tiny).unwrap_err().to_string();
        assert!(error.contains("covers only 10 pixels"), "{error}");
    }
}
