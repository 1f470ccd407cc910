//! The cell's whole story, as the main job tells it and the end-to-end tests
//! check it: a recipe, a model trained for it from the cell's own images, a
//! calibration, three viewpoints taught by hand, and inspections of the object
//! at random placements within the recipe's window, each scored against the
//! simulator's ground truth.

use crate::cell::{seconds, tcp, Cell, Sample, Taught};
use crate::score::{difference, ncc, relative, Regions, ViewpointScore};
use crate::train::spread;
use anyhow::{anyhow, Context, Result};
use nalgebra::{Translation3, UnitQuaternion};
use pr3_proto::v1 as pb;
use rand::{Rng, SeedableRng};
use std::collections::HashMap;
use std::path::PathBuf;
use std::time::Instant;
use ur_kinematics::TcpPose;
use ur_sim::scene::SceneGeometry;

#[derive(Clone, Debug)]
pub struct ScenarioOptions {
    /// The data set folder: its annotated view is the one annotation; the
    /// simulator's scene is made from it too.
    pub sample: PathBuf,
    pub recipe: String,
    pub model_name: String,
    pub training: pb::TrainingOptions,
    /// Unlabeled images captured at P0 for training.
    pub unlabeled: usize,
    /// Inspections, each at a random placement within the window.
    pub placements: usize,
    pub seed: u64,
    pub window: pb::PlatformWindow,
}

/// The taught viewpoints, relative to P0: beside and lower, turned, tilted.
pub fn taught_viewpoints(p0: &TcpPose) -> Vec<(String, TcpPose)> {
    let p0 = p0.to_isometry();
    let at = |x: f64, y: f64, z: f64, turn: f64, tilt: f64| {
        TcpPose::from_isometry(&(Translation3::new(x, y, z) * p0 * UnitQuaternion::from_euler_angles(tilt, 0.0, turn)))
    };
    vec![
        ("left".into(), at(-0.05, 0.0, -0.10, 0.0, 0.0)),
        ("right".into(), at(0.05, 0.02, -0.15, 0.5, 0.0)),
        ("front".into(), at(0.0, -0.04, -0.05, 0.0, 0.1)),
    ]
}

/// One inspection and its score.
pub struct Inspection {
    pub placement: pb::ObjectPlacement,
    pub run: pb::Run,
    pub scores: Vec<ViewpointScore>,
    /// The image at P0 the pose was measured on, then one per visited viewpoint.
    pub p0_png: Vec<u8>,
    pub viewpoint_pngs: Vec<Vec<u8>>,
    /// Wall time of the whole run as the client saw it.
    pub wall_s: f64,
}

pub struct Story {
    pub job: pb::Job,
    pub training_s: f64,
    pub calibration: pb::CalibrateResponse,
    pub taught: Taught,
    pub reference_png: Vec<u8>,
    pub teach_pngs: Vec<Vec<u8>>,
    pub inspections: Vec<Inspection>,
    pub steps: Vec<(String, f64)>,
}

/// A placement within `fraction` of the window around `reference`.
pub fn within_window(
    reference: &pb::ObjectPlacement,
    window: &pb::PlatformWindow,
    fraction: f64,
    rng: &mut impl Rng,
) -> pb::ObjectPlacement {
    let r = window.max_offset_m * fraction * rng.gen::<f64>().sqrt();
    let direction = rng.gen_range(0.0..std::f64::consts::TAU);
    let turn = window.max_angle_deg * fraction * rng.gen_range(-1.0..1.0);
    pb::ObjectPlacement {
        x_m: reference.x_m + r * direction.cos(),
        y_m: reference.y_m + r * direction.sin(),
        yaw_deg: reference.yaw_deg + turn,
    }
}

/// Says what an inspection event means, in a line.
pub fn describe(event: &pb::InspectionEvent) -> String {
    use pb::inspection_event::Event;
    match &event.event {
        Some(Event::AtMeasurementPose(_)) => "at P0".into(),
        Some(Event::Measured(m)) => {
            let p = m.pose.unwrap_or_default();
            let outcome = pb::Outcome::try_from(m.outcome).map_or("?", |o| o.as_str_name());
            format!(
                "measured u {:.1} v {:.1} θ {:.1}° score {:.2} {outcome}: object at x {:.4} y {:.4} m, {:.1}°",
                p.u, p.v, p.theta_deg, m.score, m.x_m, m.y_m, m.alpha_deg
            )
        }
        Some(Event::Planned(plan)) => {
            let passed = plan.viewpoints.iter().filter(|v| v.passed).count();
            format!(
                "planned: {passed} of {} viewpoints pass every check{}",
                plan.viewpoints.len(),
                if plan.refusal.is_empty() { String::new() } else { format!(" ({})", plan.refusal) }
            )
        }
        Some(Event::Visited(v)) => format!(
            "visited {} (move {:.2} s, capture {:.0} ms)",
            v.name,
            seconds(v.move_time.as_ref()),
            seconds(v.capture_time.as_ref()) * 1e3
        ),
        Some(Event::Ended(run)) => {
            let state = pb::RunState::try_from(run.state).map_or("?", |s| s.as_str_name());
            format!("ended {state}{}", if run.error.is_empty() { String::new() } else { format!(": {}", run.error) })
        }
        None => "an empty event".into(),
    }
}

impl Cell {
    /// Scores a run's visits against what was taught.
    pub async fn score(
        &self,
        taught: &Taught,
        placement: &pb::ObjectPlacement,
        run: &pb::Run,
        regions: &mut Regions,
        masks: &mut HashMap<String, image::GrayImage>,
    ) -> Result<(Vec<ViewpointScore>, Vec<Vec<u8>>)> {
        let mut scores = Vec::new();
        let mut pngs = Vec::new();
        for visit in &run.visits {
            let viewpoint = taught
                .viewpoints
                .iter()
                .find(|v| v.name == visit.name)
                .ok_or_else(|| anyhow!("run visited {:?}, which was not taught", visit.name))?;
            let taught_tcp = tcp(viewpoint.tcp_pose.as_ref().ok_or_else(|| anyhow!("a viewpoint without a pose"))?);
            let reached = tcp(visit.reached.as_ref().ok_or_else(|| anyhow!("a visit without a reached pose"))?);
            let (position, angle) = difference(&relative(placement, &reached), &relative(&taught.object, &taught_tcp));
            let png = self.run_image(&visit.image_sha256).await?;
            let teach_png = self.teach_image(&viewpoint.image_sha256).await?;
            let mask = masks.entry(visit.name.clone()).or_insert_with(|| regions.mask(&taught.object, &taught_tcp));
            let ncc = ncc(&png, &teach_png, mask).with_context(|| format!("viewpoint {}", visit.name))?;
            scores.push(ViewpointScore {
                name: visit.name.clone(),
                position_mm: position * 1e3,
                angle_deg: angle,
                ncc,
            });
            pngs.push(png);
        }
        Ok((scores, pngs))
    }

    /// The whole story (see the module's comment).
    pub async fn run_story(&mut self, options: &ScenarioOptions) -> Result<Story> {
        let mut steps = Vec::new();
        let mut clock = Instant::now();
        let mut lap = |name: &str, steps: &mut Vec<(String, f64)>| {
            steps.push((name.to_owned(), clock.elapsed().as_secs_f64()));
            clock = Instant::now();
        };
        let sample = Sample::read(&options.sample)?;
        let object = sample.facts["name"].as_str().unwrap_or("object").to_owned();
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(options.seed);
        self.power_on().await?;
        let home = self.truth().await?.object.ok_or_else(|| anyhow!("the simulator has no scene"))?;
        let p0 = SceneGeometry::default().nominal_tcp;

        self.say(&format!(
            "1. recipe {:?} for {object}: P0 {:?}, model {:?}",
            options.recipe, p0.0, options.model_name
        ));
        self.create_recipe(&options.recipe, &object, &p0, &options.model_name, options.window).await?;
        lap("recipe", &mut steps);

        self.say(&format!("2. capturing the empty platform and {} unlabeled images at P0", options.unlabeled));
        let placements = spread(&home, 0.10, 0.06, options.unlabeled, &mut rng);
        let captured = self.capture_training_images(&options.recipe, &home, &placements).await?;
        let revision = self.upload_dataset(&object, &sample, &captured).await?;
        self.say(&format!("  data set {object} revision {revision}: the sample's annotation, the cell's images"));
        lap("training images", &mut steps);

        self.say(&format!(
            "3. training {:?} on the training service (preset {:?})",
            options.model_name, options.training.preset
        ));
        let training_started = Instant::now();
        let job = self.train(&object, &options.model_name, options.training.clone(), 15.0).await?;
        let training_s = training_started.elapsed().as_secs_f64();
        let v = job.validation.unwrap_or_default();
        self.say(&format!(
            "  {} registered in {training_s:.0} s; synthetic validation {:.2} px / {:.2}° / {:.1} %",
            job.model, v.ape_px, v.aae_deg, v.sr_percent
        ));
        lap("training", &mut steps);

        self.say("4. calibrating the camera at P0 (7 arm poses)");
        let calibration = self.calibrate(&options.recipe).await?;
        let c = calibration.calibration.clone().unwrap_or_default();
        self.say(&format!(
            "  K {:?}, u0 {:.1}, v0 {:.1}; residual {:.3} px RMS, {:.3} px worst, condition {:.2}",
            c.k, c.u0, c.v0, c.rms_residual_px, c.max_residual_px, c.condition
        ));
        lap("calibration", &mut steps);

        self.say("5. teaching three viewpoints by hand-guiding");
        let taught = self.teach(&options.recipe, &taught_viewpoints(&p0)).await?;
        let reference_png = self.teach_image(&taught.reference.image_sha256).await?;
        let mut teach_pngs = Vec::new();
        for v in &taught.viewpoints {
            teach_pngs.push(self.teach_image(&v.image_sha256).await?);
        }
        self.say(&format!(
            "  recipe {} revision {}: reference u {:.1} v {:.1} θ {:.2}° (score {:.2})",
            taught.revision.name,
            taught.revision.revision,
            taught.reference.u,
            taught.reference.v,
            taught.reference.theta_deg,
            taught.reference.score
        ));
        lap("teaching", &mut steps);

        self.say(&format!("6. {} inspections at random placements within the window", options.placements));
        let mut regions = Regions::new(&options.sample)?;
        let mut masks = HashMap::new();
        let mut inspections = Vec::new();
        for i in 0..options.placements {
            let placement = within_window(&taught.object, &options.window, 0.8, &mut rng);
            self.place(&placement).await?;
            self.say(&format!(
                "  run {}/{}: object at x {:.4} y {:.4} m, {:.1}°",
                i + 1,
                options.placements,
                placement.x_m,
                placement.y_m,
                placement.yaw_deg
            ));
            let started = Instant::now();
            let progress = self.progress.clone();
            let run = self.inspect(&options.recipe, |e| progress(&format!("    {}", describe(e)))).await?;
            let wall_s = started.elapsed().as_secs_f64();
            let p0_png = match run.measurement.as_ref() {
                Some(m) if !m.image_sha256.is_empty() => self.run_image(&m.image_sha256).await?,
                _ => Vec::new(),
            };
            let (scores, viewpoint_pngs) = self.score(&taught, &placement, &run, &mut regions, &mut masks).await?;
            for s in &scores {
                self.say(&format!(
                    "    {}: {:.3} mm, {:.3}° from the taught relative pose; NCC {:.3}",
                    s.name, s.position_mm, s.angle_deg, s.ncc
                ));
            }
            inspections.push(Inspection { placement, run, scores, p0_png, viewpoint_pngs, wall_s });
        }
        lap("inspections", &mut steps);
        Ok(Story { job, training_s, calibration, taught, reference_png, teach_pngs, inspections, steps })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn placements_stay_inside_their_share_of_the_window() {
        let reference = pb::ObjectPlacement { x_m: 0.005, y_m: -0.387, yaw_deg: 20.0 };
        let window = pb::PlatformWindow { max_offset_m: 0.05, max_angle_deg: 60.0 };
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        let (mut farthest, mut widest) = (0.0f64, 0.0f64);
        for _ in 0..2000 {
            let p = within_window(&reference, &window, 0.8, &mut rng);
            farthest = farthest.max((p.x_m - reference.x_m).hypot(p.y_m - reference.y_m));
            widest = widest.max((p.yaw_deg - reference.yaw_deg).abs());
        }
        assert!(farthest <= 0.04 && farthest > 0.039, "{farthest}");
        assert!(widest <= 48.0 && widest > 47.5, "{widest}");
    }
}
