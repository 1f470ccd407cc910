//! `pr3`: synthesise training samples, train PR3Net, evaluate it on a labeled
//! test split and predict poses of images.

mod bench;
mod commands;
mod progress;

use clap::{Parser, Subcommand, ValueEnum};
use std::path::PathBuf;
use std::process::ExitCode;

/// PR3Net: 3-DoF pose regression (u, v, θ) learnt from one annotated image.
#[derive(Parser)]
#[command(name = "pr3", version, about)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

/// The compute device.
#[derive(Clone, Copy, Debug, ValueEnum)]
pub enum DeviceArg {
    Cpu,
    Cuda,
}

/// The training preset.
#[derive(Clone, Copy, Debug, ValueEnum)]
pub enum PresetArg {
    /// CPU configuration: trains within 15 minutes on 2 cores.
    Quick,
    /// The paper's configuration (300×448, 5000/500, 40 + 10 epochs, batch 2).
    Paper,
}

impl From<PresetArg> for pr3_train::Preset {
    fn from(arg: PresetArg) -> Self {
        match arg {
            PresetArg::Quick => Self::Quick,
            PresetArg::Paper => Self::Paper,
        }
    }
}

/// Where the pose comes from at inference.
#[derive(Clone, Copy, Debug, ValueEnum)]
pub enum HeadArg {
    /// The paper's fully connected regression output.
    Regression,
    /// Reference-point and keypoint heatmaps of the auxiliary branch.
    Heatmap,
}

impl From<HeadArg> for pr3_net::PoseHead {
    fn from(arg: HeadArg) -> Self {
        match arg {
            HeadArg::Regression => Self::Regression,
            HeadArg::Heatmap => Self::Heatmap,
        }
    }
}

/// Which nuisances the synthesis adds.
#[derive(Clone, Copy, Debug, ValueEnum)]
pub enum SynthesisArg {
    /// Noise, blur, brightness, contrast and random blocks (the paper).
    Paper,
    /// The paper's set plus distractors, bars, shadows and lighting gradients.
    Extended,
}

/// How the heatmaps are trained.
#[derive(Clone, Copy, Debug, ValueEnum)]
pub enum HeatmapLossArg {
    /// MSE against the Gaussian (the paper's eq. 4).
    Mse,
    /// Cross-entropy of a spatial softmax against the normalised Gaussian.
    Softmax,
}

/// Which labeled split to score.
#[derive(Clone, Copy, Debug, ValueEnum)]
pub enum SplitArg {
    /// `val/`: for choosing thresholds, rules and settings.
    Val,
    /// `test/`: for reporting only.
    Test,
}

impl From<SplitArg> for pr3_synth::Split {
    fn from(arg: SplitArg) -> Self {
        match arg {
            SplitArg::Val => Self::Val,
            SplitArg::Test => Self::Test,
        }
    }
}

#[derive(Subcommand)]
enum Command {
    /// Train a model from a data set's annotated image, background and unlabeled images.
    Train(commands::TrainArgs),
    /// Evaluate a model on DATASET/test (or val) labels.csv: APE, AAE, SR and fps.
    Eval {
        /// Model folder written by `pr3 train`.
        #[arg(long)]
        model: PathBuf,
        /// Data set folder with test/labels.csv (val/labels.csv with --split val).
        #[arg(long)]
        dataset: PathBuf,
        /// The labeled split scored.
        #[arg(long, value_enum, default_value = "test")]
        split: SplitArg,
        /// Print exactly one JSON line {"ape","aae","sr","n","fps"} (sr in percent).
        #[arg(long)]
        json: bool,
        /// Also write per-image predictions and errors to this CSV.
        #[arg(long)]
        details: Option<PathBuf>,
        #[command(flatten)]
        inference: commands::InferenceArgs,
    },
    /// Predict poses of images; CSV `file,u,v,theta_deg` in each image's native pixels.
    Predict {
        #[arg(long)]
        model: PathBuf,
        /// Image files.
        #[arg(long, num_args = 1.., required = true)]
        images: Vec<PathBuf>,
        /// Output CSV (default: standard output).
        #[arg(long)]
        out: Option<PathBuf>,
        /// Also write each image's foreground and heatmap outputs as PNGs here.
        #[arg(long)]
        maps: Option<PathBuf>,
        #[command(flatten)]
        inference: commands::InferenceArgs,
    },
    /// Write N synthetic samples with labels, masks and overlay pictures.
    Synth {
        #[arg(long)]
        dataset: PathBuf,
        #[arg(long)]
        out: PathBuf,
        #[arg(long, default_value_t = 16)]
        n: u64,
        #[arg(long, value_enum, default_value = "quick")]
        preset: PresetArg,
        #[arg(long, value_enum)]
        synthesis: Option<SynthesisArg>,
        #[arg(long, default_value_t = 0)]
        seed: u64,
        /// Write the heading stage's training windows instead of the network's samples.
        #[arg(long)]
        heading: bool,
    },
    /// Train a heading stage for a model and write it in: a second small network
    /// that looks at a window around the network's position, the object at a fixed size,
    /// and gives the network's own angle (`pr3 eval --no-align`).
    Heading {
        #[arg(long)]
        model: PathBuf,
        /// The data set the model was trained on.
        #[arg(long)]
        dataset: PathBuf,
        /// Training steps (batches of 32 windows).
        #[arg(long, default_value_t = pr3_train::HeadingTrainConfig::quick().steps as u64,
              value_parser = clap::value_parser!(u64).range(1..))]
        steps: u64,
        #[arg(long, default_value_t = 1)]
        seed: u64,
    },
    /// Re-fit a model's alignment parallax on a data set's unlabeled images, and the
    /// object's typical score there, below which the whole image is searched.
    Calibrate {
        #[arg(long)]
        model: PathBuf,
        /// Data set folder whose unlabeled/ images are used.
        #[arg(long)]
        dataset: PathBuf,
        /// Unlabeled images to use at most (spread over the set).
        #[arg(long, default_value_t = 40)]
        images: usize,
    },
    /// Measure synthesis samples/s and inference GFLOP/s against matrix-multiply GFLOP/s.
    Bench(bench::BenchArgs),
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Train(args) => commands::train(args),
        Command::Eval { model, dataset, split, json, details, inference } => {
            commands::eval(&model, &dataset, split.into(), json, details.as_deref(), &inference)
        }
        Command::Predict { model, images, out, maps, inference } => {
            commands::predict(&model, &images, out.as_deref(), maps.as_deref(), &inference)
        }
        Command::Synth { dataset, out, n, preset, synthesis, seed, heading } => {
            commands::synth(&dataset, &out, n, preset, synthesis, seed, heading)
        }
        Command::Calibrate { model, dataset, images } => commands::calibrate(&model, &dataset, images),
        Command::Heading { model, dataset, steps, seed } => commands::heading(&model, &dataset, steps as usize, seed),
        Command::Bench(args) => bench::run(args),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        // The reader of stdout went away (`pr3 eval | head -1`): what it wanted it
        // has, as for any tool of a pipeline.
        Err(e) if is_broken_pipe(&e) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::FAILURE
        }
    }
}

fn is_broken_pipe(e: &anyhow::Error) -> bool {
    e.chain().any(|cause| {
        cause.downcast_ref::<std::io::Error>().is_some_and(|io| io.kind() == std::io::ErrorKind::BrokenPipe)
    })
}

#[cfg(test)]
mod tests {
    use super::is_broken_pipe;
    use anyhow::Context;
    use std::io::{Error, ErrorKind};

    #[test]
    fn a_broken_pipe_under_context_is_recognised_and_other_errors_are_not() {
        let closed: anyhow::Result<()> = Err(Error::from(ErrorKind::BrokenPipe)).context("cannot write the table");
        assert!(is_broken_pipe(&closed.unwrap_err()));
        let missing: anyhow::Result<()> = Err(Error::from(ErrorKind::NotFound)).context("cannot read the model");
        assert!(!is_broken_pipe(&missing.unwrap_err()));
        assert!(!is_broken_pipe(&anyhow::anyhow!("training failed")));
    }
}
