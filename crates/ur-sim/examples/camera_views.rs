//! Writes what the simulated camera sees from a few viewpoints, to look at:
//! `cargo run -p ur-sim --example camera_views -- data/duck /tmp/views`.
//! Views: P0 (the nominal top view), P0 with the object moved and turned, and three
//! oblique views aimed at the object, tilted 15°, 30° and 45°.

use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
use std::path::PathBuf;
use ur_kinematics::TcpPose;
use ur_sim::scene::{ObjectPose, Scene, SceneGeometry};

fn main() -> anyhow::Result<()> {
    let mut args = std::env::args().skip(1);
    let (Some(dataset), Some(out)) = (args.next(), args.next()) else {
        anyhow::bail!("usage: camera_views DATASET_DIR OUT_DIR");
    };
    let out = PathBuf::from(out);
    std::fs::create_dir_all(&out)?;
    let dataset = pr3_synth::Dataset::load(dataset.as_ref())?;
    let mut scene = Scene::from_dataset(&dataset, SceneGeometry::default())?;
    let p0 = scene.geometry().nominal_tcp;
    let a = scene.annotated_pose();
    let moved = ObjectPose { x: a.x + 0.04, y: a.y - 0.03, alpha: a.alpha + 1.2 };
    let mut views = vec![("p0_annotated".to_string(), a, p0), ("p0_moved".into(), moved, p0)];
    scene.object = moved;
    let reference = scene.ground_truth(&p0).reference_point.coords;
    for tilt in [15.0f64, 30.0, 45.0] {
        let rotation = scene.camera_pose(&p0).rotation * UnitQuaternion::from_euler_angles(tilt.to_radians(), 0.0, 0.0);
        let camera = Isometry3::from_parts(Translation3::from(reference - rotation * Vector3::z() * 0.5), rotation);
        let tcp = TcpPose::from_isometry(&(camera * scene.geometry().camera_in_flange.inverse()));
        views.push((format!("tilt_{tilt:.0}"), moved, tcp));
    }
    for (frame, (name, object, tcp)) in views.iter().enumerate() {
        scene.object = *object;
        let path = out.join(format!("{name}.png"));
        scene.render(tcp, frame as u64 + 1).save(&path)?;
        let truth = scene.ground_truth(tcp);
        println!("{}: TCP {:?}, object seen at {:?}", path.display(), tcp.0, truth.image);
    }
    Ok(())
}
