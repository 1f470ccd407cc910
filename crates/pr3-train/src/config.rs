//! Training configuration and its presets.

use crate::heading::HeadingTrainConfig;
use pr3_align::AlignConfig;
use pr3_net::{NetConfig, PoseHead};
use pr3_synth::SynthConfig;
use serde::{Deserialize, Serialize};

/// A named starting configuration.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Preset {
    /// A CPU configuration that trains within 15 minutes on 2 cores.
    Quick,
    /// The paper's configuration (300×448, 5000/500 samples, 40 + 10 epochs, batch 2).
    Paper,
}

/// Parts switched off for an ablation (paper Table I).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct Ablation {
    pub no_coord_maps: bool,
    /// No auxiliary branch (and so the regression head).
    pub no_aux: bool,
    pub no_awl: bool,
    pub no_ssf: bool,
    /// No template alignment after the network at inference.
    pub no_align: bool,
    /// No parallax offset from the scene's heights.
    pub no_offset: bool,
}

/// Everything one training run needs.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct TrainConfig {
    pub preset: Preset,
    /// Architecture; keypoint geometry and heatmap count are filled in from the
    /// data set when training starts.
    pub net: NetConfig,
    pub synthesis: SynthConfig,
    /// Synthetic samples per supervised epoch.
    pub train_samples: u64,
    /// New samples every epoch (true) or the same set every epoch (the paper).
    pub fresh_samples: bool,
    /// Held-back synthetic validation samples (never trained on).
    pub val_samples: u64,
    pub epochs: usize,
    pub finetune_epochs: usize,
    /// Labeled synthetic samples per fine-tuning epoch (as many unlabeled images
    /// are drawn, with repetition, from the unlabeled set).
    pub finetune_samples: u64,
    pub batch_size: usize,
    pub learning_rate: f64,
    pub finetune_learning_rate: f64,
    /// λ of eq. 8.
    pub consistency_weight: f64,
    /// Largest translation of the consistency loss, as a fraction of the input size.
    pub max_shift: f64,
    pub awl: bool,
    pub ssf: bool,
    /// Extra weight of heatmap peaks in the map loss (0 = the paper's plain MSE).
    pub heatmap_positive_weight: f64,
    /// Factor on the heatmap loss before weighting (1 = the paper). A Gaussian
    /// peak covers a tiny share of the map, so its MSE is ~1e-3 while the pose
    /// loss is ~1e2 px; the learned σ of eq. 5 closes that gap only after many
    /// thousand steps, more than a CPU budget has.
    pub heatmap_loss_scale: f64,
    /// Template alignment at inference (`None`: the network's pose alone).
    pub align: Option<AlignConfig>,
    /// Unlabeled images the alignment's parallax is fitted on (0: none, flat).
    pub parallax_images: usize,
    /// Fit the parallax offset from the scene's heights in dataset.json
    /// (`pr3_align::fit_reference_offset`).
    #[serde(default)]
    pub reference_offset: bool,
    /// Set the alignment's angle weight from the annotated view's rotational
    /// ambiguity (`pr3_align::angle_weight_for`) rather than keep `align`'s.
    #[serde(default)]
    pub auto_angle_weight: bool,
    /// Whether the alignment decides the angle from the template's asymmetric part
    /// (`pr3_align::AlignConfig::angle_from_asymmetry`); `None`: from the annotated
    /// view's rotational ambiguity (`pr3_align::angle_from_asymmetry_for`).
    #[serde(default)]
    pub angle_from_part: Option<bool>,
    /// The heading stage trained after the network, which looks again at a
    /// window around the network's position when its pose is the answer
    /// (`None`: none; configs written before it existed have none).
    #[serde(default)]
    pub heading: Option<HeadingTrainConfig>,
    pub seed: u64,
    /// Synthesis worker threads.
    pub workers: usize,
}

impl TrainConfig {
    /// The configuration of a preset, with an ablation applied.
    pub fn preset(preset: Preset, ablation: Ablation, seed: u64) -> Self {
        let mut cfg = match preset {
            Preset::Quick => Self::quick(seed),
            Preset::Paper => Self::paper(seed),
        };
        if ablation.no_coord_maps {
            cfg.net.coord_maps = false;
        }
        if ablation.no_aux {
            cfg.net.auxiliary = false;
            cfg.net.head = PoseHead::Regression;
        }
        if ablation.no_awl {
            cfg.awl = false;
        }
        if ablation.no_offset {
            cfg.reference_offset = false;
        }
        if ablation.no_ssf {
            cfg.ssf = false;
        }
        if ablation.no_align {
            cfg.align = None;
        }
        cfg
    }

    fn net(
        width: u32,
        height: u32,
        encoder: [i64; 5],
        decoder: [i64; 4],
        regression: [i64; 4],
        fc: [i64; 2],
        head: PoseHead,
    ) -> NetConfig {
        NetConfig {
            input_width: width,
            input_height: height,
            encoder_widths: encoder,
            decoder_widths: decoder,
            regression_widths: regression,
            fc_hidden: fc,
            coord_maps: true,
            auxiliary: true,
            heatmaps: 0,
            head,
            symmetry_order: 1,
            keypoint_offsets_deg: vec![],
            keypoint_distances_px: vec![],
            heatmap_softmax: false,
        }
    }

    fn quick(seed: u64) -> Self {
        let (w, h) = (112, 75);
        Self {
            preset: Preset::Quick,
            net: Self::net(
                w,
                h,
                [8, 16, 32, 64, 128],
                [32, 16, 8, 8],
                [128, 128, 256, 256],
                [256, 64],
                PoseHead::Heatmap,
            ),
            synthesis: SynthConfig::extended(w, h),
            train_samples: 2000,
            fresh_samples: true,
            val_samples: 200,
            epochs: 5,
            finetune_epochs: 1,
            finetune_samples: 400,
            batch_size: 8,
            learning_rate: 1e-3,
            finetune_learning_rate: 4e-4,
            consistency_weight: 0.5,
            max_shift: 0.1,
            awl: true,
            ssf: true,
            heatmap_positive_weight: 10.0,
            heatmap_loss_scale: 1000.0,
            align: Some(AlignConfig::default()),
            parallax_images: 40,
            reference_offset: true,
            auto_angle_weight: true,
            angle_from_part: None,
            // The network's own pose (`--no-align`) needs it: PR3Net alone is at
            // chance on the angle (bench/RESULTS.md, session 27). The alignment
            // does not use it; about 3 of the 15 minutes.
            heading: Some(HeadingTrainConfig::quick()),
            seed,
            workers: 1,
        }
    }

    fn paper(seed: u64) -> Self {
        let (w, h) = (448, 300);
        Self {
            preset: Preset::Paper,
            net: Self::net(
                w,
                h,
                [16, 32, 64, 128, 256],
                [128, 64, 32, 16],
                [256, 256, 512, 512],
                [512, 128],
                PoseHead::Regression,
            ),
            synthesis: SynthConfig::paper(w, h),
            train_samples: 5000,
            fresh_samples: false,
            val_samples: 500,
            epochs: 40,
            finetune_epochs: 10,
            finetune_samples: 1268,
            batch_size: 2,
            learning_rate: 5e-4,
            finetune_learning_rate: 2e-4,
            consistency_weight: 0.5,
            max_shift: 0.1,
            awl: true,
            ssf: true,
            heatmap_positive_weight: 0.0,
            heatmap_loss_scale: 1.0,
            // The paper has no alignment step.
            align: None,
            parallax_images: 0,
            reference_offset: false,
            auto_angle_weight: false,
            angle_from_part: None,
            // The paper has no second look.
            heading: None,
            seed,
            workers: 2,
        }
    }
}
