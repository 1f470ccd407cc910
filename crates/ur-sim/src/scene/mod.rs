//! The simulated cell seen by the camera on the flange: a platform plane with the
//! data set's background texture, and one object of the data set's type, drawn as the
//! planar cut-out of the annotated image by its mask, at a world pose (x, y, α) that
//! tests and the demo change. The camera is a pinhole with the data set's intrinsics,
//! fixed on the flange; [`Scene::render`] draws its view from any TCP pose.
//!
//! The textures are laid onto the world the way a slide projector would: from the
//! *nominal view* P0, where the camera sees the platform exactly as the data set's
//! camera did (straight down from the data set's nominal height). Rendering from P0
//! with the object at its annotated pose gives back the annotated image; from any
//! other pose, the same world seen in correct perspective.
//!
//! The object is flat, at the height of its reference point (the point whose
//! projection the labels give), so its reference point and forward axis project
//! exactly as a solid object's would; its silhouette from oblique views is that of a
//! picture, not of a solid, which the planar model of the paper (eq. 9-10) assumes
//! anyway.

mod lighting;
mod pinhole;
mod render;
mod textures;

pub use lighting::Lighting;
pub use pinhole::Pinhole;

use image::RgbImage;
use nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion, Vector3};
use pr3_synth::Dataset;
use pr3_types::ImagePose;
use std::f64::consts::PI;
use ur_kinematics::TcpPose;

/// An object's pose on the platform, in the robot base frame: its reference point's
/// position (m) and its forward axis' angle α about the base z axis (rad, from +x
/// toward +y).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ObjectPose {
    pub x: f64,
    pub y: f64,
    pub alpha: f64,
}

/// Where the cell's parts are: the nominal view P0 and the camera on the flange.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SceneGeometry {
    /// The TCP pose P0 from which the camera sees the platform as the data set's
    /// camera did; the platform lies the data set's nominal height below the camera.
    pub nominal_tcp: TcpPose,
    /// The camera frame's pose in the flange frame (the simulator's TCP is the flange).
    pub camera_in_flange: Isometry3<f64>,
}

impl Default for SceneGeometry {
    /// P0 half a metre in front of the base with the flange pointing straight down
    /// (its x axis along base +x), and a camera 6 cm off the flange axis and 5 cm
    /// ahead of the flange, looking along the flange z axis; then image +u = base +x
    /// and image -v = base +y at P0, as the data sets' convention has it.
    fn default() -> Self {
        Self {
            nominal_tcp: TcpPose([0.0, -0.45, 0.35, PI, 0.0, 0.0]),
            camera_in_flange: Isometry3::from_parts(Translation3::new(0.0, -0.06, 0.05), UnitQuaternion::identity()),
        }
    }
}

/// What the scene is, as tests check it against an image: the truth of one view.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct GroundTruth {
    /// The object's pose in the robot base frame.
    pub object: ObjectPose,
    /// The object's reference point in the robot base frame (m).
    pub reference_point: Point3<f64>,
    /// The camera frame's pose in the robot base frame.
    pub camera: Isometry3<f64>,
    /// The object's pose in the image (u, v of the reference point, θ of the forward
    /// axis, as the data sets define them); `None` when the reference point is behind
    /// the camera.
    pub image: Option<ImagePose>,
    /// Whether (u, v) lies on the sensor.
    pub in_view: bool,
}

#[derive(Debug, thiserror::Error)]
pub enum SceneError {
    #[error("data set {0}: dataset.json has no camera (fx, fy, cx, cy, nominal_height_above_platform_m); the simulated camera needs it")]
    NoCamera(String),
    #[error(
        "data set {0}: dataset.json has no conventions.reference_point_object_frame_m; the object's height is needed"
    )]
    NoReferenceHeight(String),
    #[error("nominal view: the camera at P0 {0:?} does not look down at the platform (optical axis z component {1:.3}, must be below -0.99)")]
    NotLookingDown([f64; 6], f64),
}

/// The simulated scene and camera.
pub struct Scene {
    name: String,
    camera: Pinhole,
    geometry: SceneGeometry,
    /// The camera's world pose at P0: the projector of the textures.
    nominal_camera: Isometry3<f64>,
    platform_z: f64,
    reference_height: f64,
    /// The object's world pose in the annotated image.
    annotated: ObjectPose,
    textures: textures::Textures,
    /// Where the object is now.
    pub object: ObjectPose,
    pub lighting: Lighting,
}

impl Scene {
    /// The scene of data set `dataset` in a cell laid out as `geometry`, the object
    /// at its annotated pose, mild lighting variation.
    pub fn from_dataset(dataset: &Dataset, geometry: SceneGeometry) -> Result<Self, SceneError> {
        let name = dataset.meta.name.clone();
        let c = dataset.meta.camera.ok_or_else(|| SceneError::NoCamera(name.clone()))?;
        let reference_height =
            dataset.meta.reference_height_m.ok_or_else(|| SceneError::NoReferenceHeight(name.clone()))?;
        let (width, height) = dataset.native_size();
        let camera = Pinhole { fx: c.fx, fy: c.fy, cx: c.cx, cy: c.cy, width, height };
        let nominal_camera = geometry.nominal_tcp.to_isometry() * geometry.camera_in_flange;
        let axis_z = (nominal_camera.rotation * Vector3::z()).z;
        if axis_z > -0.99 {
            return Err(SceneError::NotLookingDown(geometry.nominal_tcp.0, axis_z));
        }
        let platform_z = nominal_camera.translation.vector.z - c.height_m;
        let label = &dataset.label;
        let annotated = pose_seen_by(
            &nominal_camera,
            &camera,
            platform_z + reference_height,
            &ImagePose::new(label.u, label.v, label.theta_deg),
        )
        .expect("the annotated pose lies in the nominal view (the data set checks it is inside the image)");
        Ok(Self {
            name,
            camera,
            geometry,
            nominal_camera,
            platform_z,
            reference_height,
            annotated,
            textures: textures::Textures::new(&dataset.image.to_rgb8(), &dataset.mask, &dataset.background.to_rgb8()),
            object: annotated,
            lighting: Lighting::default(),
        })
    }

    pub fn name(&self) -> &str {
        &self.name
    }

    pub fn camera(&self) -> &Pinhole {
        &self.camera
    }

    pub fn geometry(&self) -> &SceneGeometry {
        &self.geometry
    }

    /// The platform's height in the robot base frame (m).
    pub fn platform_z(&self) -> f64 {
        self.platform_z
    }

    /// The object's pose in the annotated image, in the robot base frame.
    pub fn annotated_pose(&self) -> ObjectPose {
        self.annotated
    }

    /// The camera frame's world pose when the TCP is at `tcp`.
    pub fn camera_pose(&self, tcp: &TcpPose) -> Isometry3<f64> {
        tcp.to_isometry() * self.geometry.camera_in_flange
    }

    /// The world pose of an object that the camera at P0 sees at image pose `seen`;
    /// `None` when that pixel's ray does not meet the object's plane.
    pub fn object_pose_seen_at_p0(&self, seen: &ImagePose) -> Option<ObjectPose> {
        pose_seen_by(&self.nominal_camera, &self.camera, self.platform_z + self.reference_height, seen)
    }

    /// The truth of the view from TCP pose `tcp`.
    pub fn ground_truth(&self, tcp: &TcpPose) -> GroundTruth {
        let camera = self.camera_pose(tcp);
        let o = self.object;
        let reference_point = Point3::new(o.x, o.y, self.platform_z + self.reference_height);
        // The forward axis over 1 mm, short enough that perspective does not bend it.
        let ahead = reference_point + Vector3::new(o.alpha.cos(), o.alpha.sin(), 0.0) * 1e-3;
        let to_camera = camera.inverse();
        let image = self.camera.project(&(to_camera * reference_point)).and_then(|(u, v)| {
            let (au, av) = self.camera.project(&(to_camera * ahead))?;
            let theta = (-(av - v)).atan2(au - u).to_degrees();
            Some(ImagePose::new(u, v, pr3_types::angle::wrap_deg_360(theta)))
        });
        let in_view = image.is_some_and(|p| self.camera.contains(p.u, p.v));
        GroundTruth { object: o, reference_point, camera, image, in_view }
    }

    /// The camera's image from TCP pose `tcp`, capture number `frame` (which picks
    /// the capture's light and noise).
    pub fn render(&self, tcp: &TcpPose, frame: u64) -> RgbImage {
        render::render(self, &self.camera_pose(tcp), frame)
    }
}

/// The pose on the plane at height `z` of an object that a camera at world pose
/// `pose` sees at image pose `seen`.
fn pose_seen_by(pose: &Isometry3<f64>, camera: &Pinhole, z: f64, seen: &ImagePose) -> Option<ObjectPose> {
    let at = |u: f64, v: f64| ray_to_plane(pose, camera, u, v, z);
    let centre = at(seen.u, seen.v)?;
    // One pixel along the image direction θ (counter-clockwise on screen).
    let theta = seen.theta_deg.to_radians();
    let forward = at(seen.u + theta.cos(), seen.v - theta.sin())? - centre;
    Some(ObjectPose { x: centre.x, y: centre.y, alpha: forward.y.atan2(forward.x) })
}

/// Where the ray through pixel (u, v) of a camera at world pose `pose` meets the
/// horizontal plane at height `z`; `None` if it never does (parallel, or behind).
fn ray_to_plane(pose: &Isometry3<f64>, camera: &Pinhole, u: f64, v: f64, z: f64) -> Option<Point3<f64>> {
    let direction = pose.rotation * camera.ray(u, v);
    let origin = Point3::from(pose.translation.vector);
    if direction.z.abs() < 1e-12 {
        return None;
    }
    let t = (z - origin.z) / direction.z;
    (t > 0.0).then(|| origin + direction * t)
}
