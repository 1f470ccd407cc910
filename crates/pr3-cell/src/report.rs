//! The main job's report: a markdown page (every step's figures, every run's
//! measured pose and per-viewpoint errors against the ground truth) and a PNG
//! contact sheet of every captured image with the measured pose drawn.

use crate::cell::seconds;
use crate::scenario::Story;
use crate::score::rgb;
use anyhow::Result;
use image::{imageops, Rgb, RgbImage};
use imageproc::drawing::{draw_hollow_circle_mut, draw_hollow_rect_mut, draw_line_segment_mut};
use imageproc::rect::Rect;
use pr3_proto::v1 as pb;
use std::fmt::Write;

/// Each capture is shrunk by this factor on the sheet.
const SHRINK: u32 = 4;
const GREEN: Rgb<u8> = Rgb([40, 200, 60]);
const RED: Rgb<u8> = Rgb([230, 40, 40]);
const YELLOW: Rgb<u8> = Rgb([255, 220, 0]);
/// The pose is drawn in a colour no object of the data sets has.
const MAGENTA: Rgb<u8> = Rgb([255, 0, 255]);

/// Targets the issue sets for every viewpoint.
pub const MAX_POSITION_MM: f64 = 2.0;
pub const MAX_ANGLE_DEG: f64 = 1.0;
pub const MIN_NCC: f64 = 0.8;

/// Mean and worst of `values` (0, 0 when empty).
pub fn mean_worst(values: impl Iterator<Item = f64>) -> (f64, f64, usize) {
    let (mut sum, mut worst, mut n) = (0.0, f64::NEG_INFINITY, 0);
    for v in values {
        sum += v;
        worst = worst.max(v);
        n += 1;
    }
    if n == 0 {
        (0.0, 0.0, 0)
    } else {
        (sum / n as f64, worst, n)
    }
}

fn state_name(state: i32) -> &'static str {
    pb::RunState::try_from(state).map_or("?", |s| s.as_str_name()).trim_start_matches("RUN_STATE_")
}

pub fn markdown(story: &Story, command: &str) -> String {
    let mut md = String::new();
    let _ = writeln!(md, "# PR3 cell: the main job's report\n");
    let _ = writeln!(md, "Made by `{command}`. The simulated cell (UR controller simulator with its flange camera) and the four services, each a process; everything through their gRPC APIs. Errors are against the simulator's ground truth.\n");
    let _ = writeln!(md, "## Steps\n\n| step | seconds |\n|---|---|");
    for (name, s) in &story.steps {
        let _ = writeln!(md, "| {name} | {s:.1} |");
    }
    let job = &story.job;
    let v = job.validation.unwrap_or_default();
    let o = job.options.clone().unwrap_or_default();
    let _ = writeln!(md, "\n## Training\n");
    let _ = writeln!(md, "Job `{}` on data set `{}` revision {}: preset `{}`, seed {}, epochs {} (0: the preset's); registered as `{}` after {:.0} s. Synthetic validation split: APE {:.2} px, AAE {:.2}°, SR {:.1} %.",
        job.id, job.dataset, job.revision, o.preset, o.seed, o.epochs, job.model, story.training_s, v.ape_px, v.aae_deg, v.sr_percent);
    if let Some(note) = job.progress.as_ref().map(|p| p.note.as_str()).filter(|n| !n.is_empty()) {
        let _ = writeln!(md, "Its last note: {note}");
    }
    let c = story.calibration.calibration.clone().unwrap_or_default();
    let _ = writeln!(md, "\n## Calibration at P0\n");
    let _ = writeln!(md, "K = {:?}, u0 = {:.2} px, v0 = {:.2} px over {} arm poses; residual {:.4} px RMS, {:.4} px worst; condition {:.2}.",
        c.k, c.u0, c.v0, c.samples, c.rms_residual_px, c.max_residual_px, c.condition);
    let t = &story.taught;
    let _ = writeln!(md, "\n## Teaching\n");
    let _ = writeln!(md, "Recipe `{}` revision {}: reference pose u {:.2}, v {:.2}, θ {:.2}° (score {:.3}) with the object at x {:.4} m, y {:.4} m, {:.2}° (ground truth). Viewpoints: {}.",
        t.revision.name, t.revision.revision, t.reference.u, t.reference.v, t.reference.theta_deg, t.reference.score,
        t.object.x_m, t.object.y_m, t.object.yaw_deg,
        t.viewpoints.iter().map(|v| format!("`{}`", v.name)).collect::<Vec<_>>().join(", "));

    let _ = writeln!(md, "\n## Inspections\n");
    let names: Vec<&str> = t.viewpoints.iter().map(|v| v.name.as_str()).collect();
    let _ = write!(md, "| run | placement x, y (m), angle (°) | measured u, v (px), θ (°), score | state |");
    for n in &names {
        let _ = write!(md, " {n}: mm / ° / NCC |");
    }
    let _ = writeln!(md, " overhead (ms) | wall (s) |");
    let _ = writeln!(md, "|{}", "---|".repeat(6 + names.len()));
    for (i, ins) in story.inspections.iter().enumerate() {
        let p = &ins.placement;
        let m = ins.run.measurement.clone().unwrap_or_default();
        let pose = m.pose.unwrap_or_default();
        let _ = write!(
            md,
            "| {} | {:.4}, {:.4}, {:.1} | {:.1}, {:.1}, {:.2}, {:.2} | {} |",
            i + 1,
            p.x_m,
            p.y_m,
            p.yaw_deg,
            pose.u,
            pose.v,
            pose.theta_deg,
            m.score,
            state_name(ins.run.state)
        );
        for n in &names {
            match ins.scores.iter().find(|s| s.name == *n) {
                Some(s) => {
                    let _ = write!(md, " {:.3} / {:.3} / {:.3} |", s.position_mm, s.angle_deg, s.ncc);
                }
                None => {
                    let _ = write!(md, " — |");
                }
            }
        }
        let _ = writeln!(md, " {:.0} | {:.1} |", seconds(ins.run.overhead.as_ref()) * 1e3, ins.wall_s);
    }
    let scores: Vec<_> = story.inspections.iter().flat_map(|i| i.scores.iter()).collect();
    let (pm, pw, n) = mean_worst(scores.iter().map(|s| s.position_mm));
    let (am, aw, _) = mean_worst(scores.iter().map(|s| s.angle_deg));
    let (nm, _, _) = mean_worst(scores.iter().map(|s| s.ncc));
    let nmin = scores.iter().map(|s| s.ncc).fold(f64::INFINITY, f64::min);
    let within = scores
        .iter()
        .filter(|s| s.position_mm <= MAX_POSITION_MM && s.angle_deg <= MAX_ANGLE_DEG && s.ncc >= MIN_NCC)
        .count();
    let succeeded = story.inspections.iter().filter(|i| i.run.state == pb::RunState::Succeeded as i32).count();
    let _ = writeln!(md, "\n{succeeded} of {} runs SUCCEEDED. Over {n} visited viewpoints, the camera's pose relative to the object against the taught one: position mean {pm:.3} mm, worst {pw:.3} mm; angle mean {am:.3}°, worst {aw:.3}°; NCC with the teach-time image on the object's region mean {nm:.3}, least {:.3}. Within {MAX_POSITION_MM} mm, {MAX_ANGLE_DEG}° and NCC ≥ {MIN_NCC}: {within} of {n}.",
        story.inspections.len(), if n == 0 { 0.0 } else { nmin });
    let _ = writeln!(md, "\n| viewpoint | position mean / worst (mm) | angle mean / worst (°) | NCC least | capture mean (ms) | move mean (s) |\n|---|---|---|---|---|---|");
    for n in &names {
        let of: Vec<_> = scores.iter().filter(|s| s.name == *n).collect();
        let visits: Vec<_> = story.inspections.iter().flat_map(|i| &i.run.visits).filter(|v| v.name == *n).collect();
        let (p, pw, _) = mean_worst(of.iter().map(|s| s.position_mm));
        let (a, aw, _) = mean_worst(of.iter().map(|s| s.angle_deg));
        let least = of.iter().map(|s| s.ncc).fold(f64::INFINITY, f64::min);
        let (capture, _, _) = mean_worst(visits.iter().map(|v| seconds(v.capture_time.as_ref()) * 1e3));
        let (moving, _, _) = mean_worst(visits.iter().map(|v| seconds(v.move_time.as_ref())));
        let _ = writeln!(md, "| {n} | {p:.3} / {pw:.3} | {a:.3} / {aw:.3} | {least:.3} | {capture:.0} | {moving:.2} |");
    }
    let (om, ow, _) = mean_worst(story.inspections.iter().map(|i| seconds(i.run.overhead.as_ref()) * 1e3));
    let (wm, _, _) = mean_worst(story.inspections.iter().map(|i| i.wall_s));
    let _ = writeln!(md, "\nCycle time outside robot motion (capture, pose, plan, checks, records), per run: mean {om:.0} ms, worst {ow:.0} ms; a whole run {wm:.1} s on average, motion included.");
    let _ = writeln!(md, "\n`contact-sheet.png`: the first row is the teach session (the reference image at P0 with the reference pose drawn, then each viewpoint's teach-time image), then one row per run (the P0 image with the measured pose drawn, then each viewpoint's capture); a green frame is a SUCCEEDED run, a red one any other.");
    md
}

/// The pose drawn on a shrunk capture: a circle at (u, v) and an arrow along θ.
fn draw_pose(image: &mut RgbImage, u: f64, v: f64, theta_deg: f64) {
    let s = f64::from(SHRINK);
    let (x, y) = ((u / s) as f32, (v / s) as f32);
    let t = theta_deg.to_radians();
    let (dx, dy) = ((28.0 * t.cos()) as f32, -(28.0 * t.sin()) as f32);
    draw_hollow_circle_mut(image, (x as i32, y as i32), 4, MAGENTA);
    draw_hollow_circle_mut(image, (x as i32, y as i32), 5, MAGENTA);
    // Two pixels wide: one line beside the other, across the arrow.
    let (nx, ny) = (-dy / 28.0, dx / 28.0);
    for k in [0.0, 1.0] {
        draw_line_segment_mut(image, (x + k * nx, y + k * ny), (x + dx + k * nx, y + dy + k * ny), MAGENTA);
    }
}

fn thumbnail(png: &[u8]) -> Result<RgbImage> {
    let image = rgb(png)?;
    Ok(imageops::resize(&image, image.width() / SHRINK, image.height() / SHRINK, imageops::FilterType::Triangle))
}

pub fn contact_sheet(story: &Story) -> Result<RgbImage> {
    let mut rows: Vec<(Vec<RgbImage>, Rgb<u8>)> = Vec::new();
    let mut teach = vec![thumbnail(&story.reference_png)?];
    let r = &story.taught.reference;
    draw_pose(&mut teach[0], r.u, r.v, r.theta_deg);
    for png in &story.teach_pngs {
        teach.push(thumbnail(png)?);
    }
    rows.push((teach, YELLOW));
    for ins in &story.inspections {
        let mut row = Vec::new();
        if !ins.p0_png.is_empty() {
            let mut p0 = thumbnail(&ins.p0_png)?;
            if let Some(p) = ins.run.measurement.as_ref().and_then(|m| m.pose) {
                draw_pose(&mut p0, p.u, p.v, p.theta_deg);
            }
            row.push(p0);
        }
        for png in &ins.viewpoint_pngs {
            row.push(thumbnail(png)?);
        }
        rows.push((row, if ins.run.state == pb::RunState::Succeeded as i32 { GREEN } else { RED }));
    }
    let (w, h) = rows[0].0.first().map_or((224, 150), |t| t.dimensions());
    let columns = rows.iter().map(|(r, _)| r.len()).max().unwrap_or(1) as u32;
    let gap = 4;
    let mut sheet =
        RgbImage::from_pixel(columns * (w + gap) + gap, rows.len() as u32 * (h + gap) + gap, Rgb([30, 30, 30]));
    for (j, (row, frame)) in rows.iter().enumerate() {
        for (i, tile) in row.iter().enumerate() {
            let (x, y) = (gap + i as u32 * (w + gap), gap + j as u32 * (h + gap));
            imageops::replace(&mut sheet, tile, i64::from(x), i64::from(y));
            let rect = Rect::at(x as i32, y as i32).of_size(tile.width(), tile.height());
            draw_hollow_rect_mut(&mut sheet, rect, *frame);
        }
    }
    Ok(sheet)
}
