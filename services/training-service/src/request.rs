//! What a job was asked to do, stored with it as JSON: the key an idempotent retry
//! is compared on, and the training configuration it becomes, the same one
//! `pr3 train --preset P --seed S --epochs E ...` builds.

use crate::error::TrainingError;
use pr3_train::{Ablation, Preset, TrainConfig};
use serde::{Deserialize, Serialize};

/// TrainingOptions as stored (0 = the preset's value).
#[derive(Clone, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct Options {
    pub preset: String,
    pub seed: u64,
    pub epochs: u32,
    pub finetune_epochs: u32,
    pub samples_per_epoch: u64,
    pub val_samples: u64,
    pub finetune_samples: u64,
    pub parallax_images: u32,
    pub no_ssf: bool,
    /// Requests stored before the heading stage existed read as the preset's.
    #[serde(default)]
    pub heading_steps: u32,
    #[serde(default)]
    pub no_heading: bool,
}

/// A SubmitJob request as stored.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct JobRequest {
    pub dataset: String,
    /// As asked (0: the latest at submission); the job row holds the one resolved.
    pub revision: u32,
    pub model_name: String,
    pub options: Options,
}

impl JobRequest {
    /// Canonical JSON (field order fixed by the struct).
    pub fn to_json(&self) -> String {
        serde_json::to_string(self).expect("a job request serialises")
    }

    pub fn from_json(text: &str) -> Result<Self, TrainingError> {
        serde_json::from_str(text).map_err(|e| TrainingError::Io {
            context: "reading a stored job request".into(),
            source: std::io::Error::other(e),
        })
    }
}

impl Options {
    /// The training configuration: the preset with these overrides.
    pub fn train_config(&self) -> Result<TrainConfig, TrainingError> {
        let preset = match self.preset.as_str() {
            "" | "quick" => Preset::Quick,
            "paper" => Preset::Paper,
            other => {
                return Err(TrainingError::invalid(
                    "options.preset",
                    format!("{other:?} is not a preset: quick (CPU, minutes) or paper (the paper's, hours on a GPU)"),
                ))
            }
        };
        let ablation = Ablation { no_ssf: self.no_ssf, ..Ablation::default() };
        let mut cfg = TrainConfig::preset(preset, ablation, self.seed);
        let or = |asked: u64, preset: u64| if asked == 0 { preset } else { asked };
        cfg.epochs = or(self.epochs as u64, cfg.epochs as u64) as usize;
        cfg.finetune_epochs = or(self.finetune_epochs as u64, cfg.finetune_epochs as u64) as usize;
        cfg.train_samples = or(self.samples_per_epoch, cfg.train_samples);
        cfg.val_samples = or(self.val_samples, cfg.val_samples);
        cfg.finetune_samples = or(self.finetune_samples, cfg.finetune_samples);
        cfg.parallax_images = or(self.parallax_images as u64, cfg.parallax_images as u64) as usize;
        match (self.no_heading, self.heading_steps) {
            (true, 0) => cfg.heading = None,
            (true, _) => {
                return Err(TrainingError::invalid(
                    "options.heading_steps",
                    "sets the heading stage's training, which options.no_heading leaves out: give one of the two",
                ))
            }
            (false, 0) => {}
            (false, steps) => {
                let stage = cfg.heading.take().unwrap_or_else(pr3_train::HeadingTrainConfig::quick);
                cfg.heading = Some(pr3_train::HeadingTrainConfig { steps: steps as usize, ..stage });
            }
        }
        if cfg.train_samples < cfg.batch_size as u64 {
            return Err(TrainingError::invalid(
                "options.samples_per_epoch",
                format!("{} cannot fill one batch of {}", cfg.train_samples, cfg.batch_size),
            ));
        }
        Ok(cfg)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn options_become_the_configuration_pr3_train_builds() {
        let options = Options { seed: 7, epochs: 2, samples_per_epoch: 64, ..Options::default() };
        let mut expected = TrainConfig::preset(Preset::Quick, Ablation::default(), 7);
        expected.epochs = 2;
        expected.train_samples = 64;
        assert_eq!(options.train_config().unwrap(), expected);
        let paper = Options { preset: "paper".into(), no_ssf: true, ..Options::default() }.train_config().unwrap();
        assert_eq!((paper.preset, paper.ssf), (Preset::Paper, false));
        let error = Options { preset: "fast".into(), ..Options::default() }.train_config().unwrap_err();
        assert!(error.to_string().starts_with("options.preset: \"fast\" is not a preset"), "{error}");
    }

    #[test]
    fn the_heading_stage_follows_its_options() {
        let quick = Options::default().train_config().unwrap();
        assert_eq!(quick.heading.as_ref().map(|h| h.steps), Some(2000));
        assert_eq!(Options { no_heading: true, ..Options::default() }.train_config().unwrap().heading, None);
        let short = Options { heading_steps: 300, ..Options::default() }.train_config().unwrap();
        assert_eq!(short.heading.map(|h| h.steps), Some(300));
        // The paper preset has none; asking for steps adds one.
        let paper = Options { preset: "paper".into(), heading_steps: 300, ..Options::default() };
        assert_eq!(paper.train_config().unwrap().heading.map(|h| h.steps), Some(300));
        let both = Options { no_heading: true, heading_steps: 300, ..Options::default() }.train_config().unwrap_err();
        assert!(both.to_string().starts_with("options.heading_steps: "), "{both}");
    }

    #[test]
    fn a_request_stored_before_the_heading_options_reads_back() {
        let old = r#"{"dataset":"duck","revision":3,"model_name":"duck","options":{"preset":"quick","seed":1,"epochs":0,"finetune_epochs":0,"samples_per_epoch":0,"val_samples":0,"finetune_samples":0,"parallax_images":0,"no_ssf":false}}"#;
        assert_eq!(
            JobRequest::from_json(old).unwrap().options,
            Options { preset: "quick".into(), seed: 1, ..Options::default() }
        );
    }

    #[test]
    fn the_stored_request_reads_back() {
        let request =
            JobRequest { dataset: "duck".into(), revision: 3, model_name: "duck".into(), options: Options::default() };
        assert_eq!(JobRequest::from_json(&request.to_json()).unwrap(), request);
    }
}
