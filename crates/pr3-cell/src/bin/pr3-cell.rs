//! `pr3-cell`: the main job. Runs the whole cell on this machine (the simulator
//! and the four services as processes, SQLite and local folders under --out) and
//! writes a report: trains a model for a new recipe from the cell's own captures
//! through the training service, calibrates, teaches three viewpoints and
//! inspects the object at random placements, scored against the ground truth.

use anyhow::{bail, Context, Result};
use clap::Parser;
use pr3_cell::report::{contact_sheet, markdown, MAX_ANGLE_DEG, MAX_POSITION_MM, MIN_NCC};
use pr3_cell::{Cell, ScenarioOptions, StackOptions};
use pr3_proto::v1 as pb;
use std::path::PathBuf;
use std::sync::Arc;
use std::time::Instant;

#[derive(Parser)]
#[command(name = "pr3-cell", version, about = "Runs the whole PR3 cell on the simulator and reports on it")]
struct Args {
    /// The data set whose annotated view is the one annotation and whose object
    /// and platform the simulated camera sees.
    #[arg(long, default_value = "data/duck")]
    sample: PathBuf,
    /// Report, contact sheet and the cell's state (databases, artifacts, logs).
    #[arg(long, default_value = "runs/cell")]
    out: PathBuf,
    /// Inspections, each at a random placement within the recipe's window.
    #[arg(long, default_value_t = 10)]
    placements: usize,
    /// Unlabeled images captured at P0 for training.
    #[arg(long, default_value_t = 40)]
    unlabeled: usize,
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// The training preset.
    #[arg(long, default_value = "quick")]
    preset: String,
    /// Overrides of the preset (0: the preset's), for a shorter try.
    #[arg(long, default_value_t = 0)]
    epochs: u32,
    #[arg(long, default_value_t = 0)]
    samples_per_epoch: u64,
    /// The placement window: largest offset (m) and turn (degrees) from the taught placement.
    #[arg(long, default_value_t = 0.05)]
    max_offset_m: f64,
    #[arg(long, default_value_t = 60.0)]
    max_angle_deg: f64,
    /// The loopback address the simulated controller takes (its standard ports).
    #[arg(long, default_value = "127.0.0.2")]
    robot_host: String,
    /// Where the service binaries are; default: beside this one.
    #[arg(long)]
    bin_dir: Option<PathBuf>,
}

#[tokio::main]
async fn main() -> std::process::ExitCode {
    match run(Args::parse()).await {
        Ok(true) => std::process::ExitCode::SUCCESS,
        Ok(false) => std::process::ExitCode::from(2),
        Err(e) => {
            eprintln!("pr3-cell: error: {e:#}");
            std::process::ExitCode::FAILURE
        }
    }
}

async fn run(args: Args) -> Result<bool> {
    let started = Instant::now();
    let progress: pr3_cell::Progress =
        Arc::new(move |text: &str| println!("[{:>6.1} s] {text}", started.elapsed().as_secs_f64()));
    let bin_dir = match args.bin_dir.clone() {
        Some(dir) => dir,
        None => std::env::current_exe()?.parent().context("this binary's folder")?.to_owned(),
    };
    if !args.sample.join("dataset.json").is_file() {
        bail!("--sample {}: no dataset.json there (a data set folder, e.g. data/duck)", args.sample.display());
    }
    let state_dir = args.out.join("state");
    let marker = state_dir.join(".pr3-cell");
    if state_dir.exists() {
        if !marker.is_file() {
            bail!("{} exists and is not a pr3-cell state folder: choose another --out", state_dir.display());
        }
        // A fresh cell every run: the previous run's databases and logs go.
        std::fs::remove_dir_all(&state_dir).with_context(|| state_dir.display().to_string())?;
    }
    std::fs::create_dir_all(&state_dir)?;
    std::fs::write(&marker, "state of a pr3-cell run; removed by the next one\n")?;

    let stack = StackOptions {
        bin_dir,
        state_dir,
        scene: args.sample.clone(),
        robot_host: args.robot_host.clone(),
        orchestrator_args: Vec::new(),
    };
    let mut cell = Cell::start(&stack, progress.clone()).await?;
    let options = ScenarioOptions {
        sample: args.sample.clone(),
        recipe: "inspection".into(),
        model_name: "cell-model".into(),
        training: pb::TrainingOptions {
            preset: args.preset.clone(),
            seed: args.seed,
            epochs: args.epochs,
            samples_per_epoch: args.samples_per_epoch,
            // The cell's pose service aligns, and the alignment searches every
            // angle: the heading stage (3 minutes) would go unused.
            no_heading: true,
            ..Default::default()
        },
        unlabeled: args.unlabeled,
        placements: args.placements,
        seed: args.seed,
        window: pb::PlatformWindow { max_offset_m: args.max_offset_m, max_angle_deg: args.max_angle_deg },
    };
    let story = cell.run_story(&options).await?;
    let command = std::env::args().collect::<Vec<_>>().join(" ");
    let report = args.out.join("report.md");
    std::fs::write(&report, markdown(&story, &command))?;
    let sheet = args.out.join("contact-sheet.png");
    contact_sheet(&story)?.save(&sheet)?;
    progress(&format!("report: {}, contact sheet: {}", report.display(), sheet.display()));
    let scores: Vec<_> = story.inspections.iter().flat_map(|i| &i.scores).collect();
    let good = scores
        .iter()
        .filter(|s| s.position_mm <= MAX_POSITION_MM && s.angle_deg <= MAX_ANGLE_DEG && s.ncc >= MIN_NCC)
        .count();
    let succeeded = story.inspections.iter().filter(|i| i.run.state == pb::RunState::Succeeded as i32).count();
    progress(&format!(
        "{succeeded} of {} runs succeeded; {good} of {} viewpoints within {MAX_POSITION_MM} mm, {MAX_ANGLE_DEG}° and NCC {MIN_NCC}",
        story.inspections.len(),
        scores.len()
    ));
    Ok(succeeded == story.inspections.len() && good == scores.len())
}
