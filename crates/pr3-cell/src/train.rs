//! A model for a new recipe, as the cell makes one: the empty platform and the
//! object at placements across the view captured at P0, the one annotated view
//! (the bundled sample's image, label and mask), all sent to the training
//! service as a data set; one job trained there and watched to its end. The
//! unlabeled images are the cell's own so that the semi-supervised fine-tuning
//! and the alignment's parallax fit see this camera, this light and this scene.

use crate::cell::{proto_struct, Cell, Sample};
use anyhow::{anyhow, bail, Context, Result};
use pr3_proto::v1 as pb;
use rand::Rng;
use std::time::Instant;

/// The images captured for training.
pub struct Captured {
    pub background_png: Vec<u8>,
    pub unlabeled_png: Vec<Vec<u8>>,
}

/// Placements across the view around `centre`: within ±`half_x`, ±`half_y` metres,
/// any angle.
pub fn spread(
    centre: &pb::ObjectPlacement,
    half_x: f64,
    half_y: f64,
    n: usize,
    rng: &mut impl Rng,
) -> Vec<pb::ObjectPlacement> {
    (0..n)
        .map(|_| pb::ObjectPlacement {
            x_m: centre.x_m + rng.gen_range(-half_x..half_x),
            y_m: centre.y_m + rng.gen_range(-half_y..half_y),
            yaw_deg: rng.gen_range(0.0..360.0),
        })
        .collect()
}

impl Cell {
    /// The background (the object moved off the platform) and one image per
    /// placement, all at the recipe's P0; the object is put back at `home` after.
    pub async fn capture_training_images(
        &self,
        recipe: &str,
        home: &pb::ObjectPlacement,
        placements: &[pb::ObjectPlacement],
    ) -> Result<Captured> {
        let away = pb::ObjectPlacement { x_m: home.x_m + 2.0, ..*home };
        self.place(&away).await?;
        let background_png = self.capture_at_p0(recipe).await.context("capturing the empty platform")?;
        let mut unlabeled_png = Vec::new();
        for (i, placement) in placements.iter().enumerate() {
            self.place(placement).await?;
            unlabeled_png.push(self.capture_at_p0(recipe).await?);
            if (i + 1) % 10 == 0 || i + 1 == placements.len() {
                self.say(&format!("  captured {} of {} unlabeled images", i + 1, placements.len()));
            }
        }
        self.place(home).await?;
        Ok(Captured { background_png, unlabeled_png })
    }

    /// Creates data set `name` from the sample's annotation and facts and the
    /// cell's captures; returns its last revision.
    pub async fn upload_dataset(&self, name: &str, sample: &Sample, captured: &Captured) -> Result<u32> {
        let mut training = self.training.clone();
        let png = |data: &[u8]| {
            Some(pb::Image { data: data.to_vec(), encoding: pb::ImageEncoding::Png as i32, width: 0, height: 0 })
        };
        training.create_dataset(pb::CreateDatasetRequest { name: name.into() }).await.context("CreateDataset")?;
        let facts = sample.facts.as_object().ok_or_else(|| anyhow!("dataset.json is not a JSON object"))?;
        training
            .set_facts(pb::SetFactsRequest { dataset: name.into(), facts: Some(proto_struct(facts)) })
            .await
            .context("SetFacts")?;
        let background = pb::SetBackgroundRequest { dataset: name.into(), image: png(&captured.background_png) };
        training.set_background(background).await.context("SetBackground")?;
        let annotation = pb::SetAnnotationRequest {
            dataset: name.into(),
            image: png(&sample.image_png),
            label: Some(sample.label),
            keypoints: sample.keypoints.clone(),
            mask: png(&sample.mask_png),
            background: None,
        };
        training.set_annotation(annotation).await.context("SetAnnotation")?;
        let messages: Vec<_> = captured
            .unlabeled_png
            .iter()
            .enumerate()
            .map(|(i, data)| pb::AddUnlabeledImageRequest {
                dataset: name.into(),
                file_name: format!("cell-{i:04}.png"),
                image: png(data),
            })
            .collect();
        let revision = training
            .add_unlabeled_images(tokio_stream::iter(messages))
            .await
            .context("AddUnlabeledImages")?
            .into_inner();
        Ok(revision.revision)
    }

    /// Submits one job and watches it to its end, saying where it is every
    /// `every` seconds; a job that does not succeed is an error with its reason.
    pub async fn train(
        &self,
        dataset: &str,
        model_name: &str,
        options: pb::TrainingOptions,
        every: f64,
    ) -> Result<pb::Job> {
        let mut training = self.training.clone();
        let request = pb::SubmitJobRequest {
            dataset: dataset.into(),
            revision: 0,
            model_name: model_name.into(),
            options: Some(options),
            idempotency_key: format!("pr3-cell-{dataset}-{model_name}"),
        };
        let job = training.submit_job(request).await.context("SubmitJob")?.into_inner();
        self.say(&format!("  job {} submitted", job.id));
        let mut stream = training.watch_job(pb::WatchJobRequest { job_id: job.id.clone() }).await?.into_inner();
        let (mut last, mut said, mut stage) = (job, Instant::now(), String::new());
        while let Some(update) = stream.message().await? {
            let p = update.progress.clone().unwrap_or_default();
            if p.stage != stage || said.elapsed().as_secs_f64() >= every {
                let eta = if p.eta_s > 0.0 { format!(", about {:.0} s left", p.eta_s) } else { String::new() };
                let named = if p.stage.is_empty() { "queued" } else { &p.stage };
                let loss = if p.step == 0 { String::new() } else { format!(", loss {:.4}", p.mean_loss) };
                self.say(&format!(
                    "  {named}: epoch {}/{}, step {}/{}{loss}, {:.0} s{eta}",
                    p.epoch, p.epochs, p.step, p.steps, p.elapsed_s
                ));
                said = Instant::now();
                stage = p.stage.clone();
            }
            last = update;
        }
        if last.state != pb::JobState::Succeeded as i32 {
            let state = pb::JobState::try_from(last.state).map_or("unknown".into(), |s| s.as_str_name().to_owned());
            bail!("job {} ended {state}: {}", last.id, last.error);
        }
        Ok(last)
    }
}
