//! Ray casting of the scene: every pixel's ray meets the object's plane and the
//! platform; the object's texture, weighted by its mask, lies over the platform's.
//!
//! A ray through a pixel meets a plane at a point whose nominal-view texel is a
//! projective function of the pixel, so each plane's texture lookup is one 3×3
//! homography per pixel rather than a ray intersection and a reprojection.

use super::{ObjectPose, Scene};
use image::RgbImage;
use nalgebra::{Isometry3, Matrix3, Matrix4, Matrix4x3, Translation3, UnitQuaternion, Vector3};

/// What a ray that meets neither plane sees (above the horizon): a dark cell wall.
const WALL: [f64; 3] = [40.0, 40.0, 44.0];

pub(super) fn render(scene: &Scene, camera_pose: &Isometry3<f64>, frame: u64) -> RgbImage {
    let cam = &scene.camera;
    let (width, height) = (cam.width, cam.height);
    let mut light = scene.lighting.for_frame(frame, (width, height));
    let textures = &scene.textures;
    let object_z = scene.platform_z + scene.reference_height;
    // A point of the object where it is now lies, where the object was when it was
    // annotated, at annotated * object⁻¹ of it (a planar motion about the base z axis).
    let object_to_annotated = planar(&scene.annotated) * planar(&scene.object).inverse();
    let platform = PlaneMap::new(scene, camera_pose, scene.platform_z, &Isometry3::identity());
    let object = PlaneMap::new(scene, camera_pose, object_z, &object_to_annotated);
    let mut out = RgbImage::new(width, height);
    for (i, j, pixel) in out.enumerate_pixels_mut() {
        let (u, v) = (i as f64 + 0.5, j as f64 + 0.5);
        let mut colour = platform.texel(u, v).map_or(WALL, |(tu, tv)| textures.background(tu, tv));
        if let Some((tu, tv)) = object.texel(u, v) {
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

/// Pixel → texel of one horizontal plane, seen by the camera at one pose.
struct PlaneMap {
    homography: Matrix3<f64>,
    /// The z component of a pixel's ray direction, linear in (u, v, 1).
    ray_z: Vector3<f64>,
    /// The plane's height above the camera: the ray meets it ahead iff ray z has its sign.
    height_above_camera: f64,
}

impl PlaneMap {
    /// The plane z = `z`, its points carried by `motion` (base frame to base frame)
    /// before the nominal view projects them to texels.
    fn new(scene: &Scene, camera_pose: &Isometry3<f64>, z: f64, motion: &Isometry3<f64>) -> Self {
        let c = &scene.camera;
        let k = Matrix3::new(c.fx, 0.0, c.cx, 0.0, c.fy, c.cy, 0.0, 0.0, 1.0);
        let k_inv = k.try_inverse().expect("focal lengths are positive");
        // Pixel → ray direction in the base frame.
        let to_ray = camera_pose.rotation.to_rotation_matrix().matrix() * k_inv;
        // Ray direction d → the homogeneous point o·d_z + (z - o_z)·d where it meets the plane.
        let o = camera_pose.translation.vector;
        let mut meet = Matrix4x3::zeros();
        meet.fixed_view_mut::<3, 3>(0, 0).copy_from(&(Matrix3::identity() * (z - o.z)));
        let mut third = meet.fixed_view_mut::<3, 1>(0, 2);
        third += o;
        meet[(3, 2)] = 1.0;
        let world_to_nominal: Matrix4<f64> = scene.nominal_camera.inverse().to_homogeneous();
        let project = k * world_to_nominal.fixed_view::<3, 4>(0, 0);
        let homography = project * motion.to_homogeneous() * meet * to_ray;
        Self { homography, ray_z: to_ray.row(2).transpose(), height_above_camera: z - o.z }
    }

    fn texel(&self, u: f64, v: f64) -> Option<(f32, f32)> {
        let p = Vector3::new(u, v, 1.0);
        let ray_z = self.ray_z.dot(&p);
        // The ray meets the plane behind the camera, or never.
        if ray_z * self.height_above_camera <= 0.0 {
            return None;
        }
        // h is the texel in homogeneous form scaled by ray z: its depth in the
        // nominal view is h.z / ray z, which must be positive.
        let h = self.homography * p;
        (h.z * ray_z > 0.0).then(|| ((h.x / h.z) as f32, (h.y / h.z) as f32))
    }
}

/// The planar motion that takes the object's frame to the base frame, as a 3D isometry.
fn planar(pose: &ObjectPose) -> Isometry3<f64> {
    Isometry3::from_parts(
        Translation3::new(pose.x, pose.y, 0.0),
        UnitQuaternion::from_axis_angle(&Vector3::z_axis(), pose.alpha),
    )
}
