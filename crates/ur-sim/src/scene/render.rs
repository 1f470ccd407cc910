//! Ray casting of the scene: every pixel's ray meets the object's plane and the
//! platform; the object's texture, weighted by its mask, lies over the platform's.

use super::{Scene, ObjectPose};
use image::RgbImage;
use nalgebra::{Isometry2, Isometry3, Point2, Point3, Vector2};

/// What a ray that meets neither plane sees (above the horizon): a dark cell wall.
const WALL: [f64; 3] = [40.0, 40.0, 44.0];

pub(super) fn render(scene: &Scene, camera_pose: &Isometry3<f64>, frame: u64) -> RgbImage {
    let cam = &scene.camera;
    let (width, height) = (cam.width, cam.height);
    let mut light = scene.lighting.for_frame(frame, (width, height));
    let textures = &scene.textures;
    let to_nominal = scene.nominal_camera.inverse();
    // A point of the object where it is now lies, where the object was when it was
    // annotated, at annotated * object⁻¹ of it (a planar motion about the base z axis).
    let object_to_annotated = planar(&scene.annotated) * planar(&scene.object).inverse();
    let object_z = scene.platform_z + scene.reference_height;
    let origin = camera_pose.translation.vector;
    // The texture coordinates of a world point: its pixel in the nominal view.
    let texel = |p: Point3<f64>| cam.project(&(to_nominal * p)).map(|(u, v)| (u as f32, v as f32));
    let meet = |direction: &nalgebra::Vector3<f64>, z: f64| {
        let t = (z - origin.z) / direction.z;
        (t > 0.0 && t.is_finite()).then(|| Point3::from(origin + direction * t))
    };
    let mut out = RgbImage::new(width, height);
    for (i, j, pixel) in out.enumerate_pixels_mut() {
        let (u, v) = (i as f64 + 0.5, j as f64 + 0.5);
        let direction = camera_pose.rotation * cam.ray(u, v);
        let platform = meet(&direction, scene.platform_z).and_then(texel).map(|(tu, tv)| textures.background(tu, tv));
        let mut colour = platform.unwrap_or(WALL);
        let on_object = meet(&direction, object_z).and_then(|p| {
            let q = object_to_annotated * Point2::new(p.x, p.y);
            texel(Point3::new(q.x, q.y, object_z))
        });
        if let Some((tu, tv)) = on_object {
            let alpha = textures.mask(tu, tv);
            if alpha > 0.0 {
                let object = textures.object(tu, tv);
                for c in 0..3 {
                    colour[c] = alpha * object[c] + (1.0 - alpha) * colour[c];
                }
            }
        }
        pixel.0 = light.apply(colour, u, v);
    }
    out
}

/// The planar isometry that takes the object's frame to the base frame.
fn planar(pose: &ObjectPose) -> Isometry2<f64> {
    Isometry2::new(Vector2::new(pose.x, pose.y), pose.alpha)
}
