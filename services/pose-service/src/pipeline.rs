//! One request from bytes to verdict: decode and check the image, the network on
//! the model's inference thread, the alignment, the outcome.

use crate::batcher::NetworkAnswer;
use crate::error::PoseError;
use crate::models::{ModelRef, ServedModel};
use crate::outcome::{judge, Outcome, PlacementWindow};
use image::{DynamicImage, ImageFormat};
use pr3_grpc::Deadline;
use pr3_net::Estimate;
use pr3_types::GrayFrame;
use std::io::Cursor;
use std::sync::Arc;
use std::time::{Duration, Instant};
use tokio::sync::Semaphore;

/// An encoded image as a request carries it.
#[derive(Clone, Debug, Default)]
pub struct EncodedImage {
    pub data: Vec<u8>,
    /// The encoding the caller declared; `None`: detect it from the bytes.
    pub format: Option<ImageFormat>,
    /// The size the caller declared, (0, 0) when unset.
    pub declared_size: (u32, u32),
}

/// A pose request in domain terms.
#[derive(Clone, Debug)]
pub struct PoseRequest {
    pub image: EncodedImage,
    pub window: Option<PlacementWindow>,
}

/// A pose answer in domain terms.
#[derive(Clone, Debug)]
pub struct PoseAnswer {
    pub model: ModelRef,
    pub estimate: Estimate,
    pub outcome: Outcome,
    pub reason: String,
    pub batch_size: usize,
    pub elapsed: Duration,
}

/// The CPU side of every request: decoding and alignment share `cpu_workers`
/// threads of the blocking pool, so that 8 concurrent callers do not run 8
/// alignments on 2 cores beside the network's thread.
pub struct Pipeline {
    cpu: Semaphore,
}

impl Pipeline {
    pub fn new(cpu_workers: usize) -> Self {
        Self { cpu: Semaphore::new(cpu_workers.max(1)) }
    }

    /// Estimates the pose in `request` with `model`.
    pub async fn estimate(
        &self,
        model: Arc<ServedModel>,
        request: PoseRequest,
        deadline: Option<Deadline>,
    ) -> Result<PoseAnswer, PoseError> {
        let started = Instant::now();
        let PoseRequest { image, window } = request;
        let for_decoding = Arc::clone(&model);
        let (decoded, frame, heading) = self
            .blocking("decoding the image", move || {
                let decoded = decode(&image, for_decoding.native_size, &for_decoding.reference)?;
                let frame = pr3_net::preprocess::frame_for(&for_decoding.net_config, &decoded);
                let heading = for_decoding.heading_source.map(|(w, h)| GrayFrame::from_image(&decoded, w, h));
                Ok((decoded, frame, heading))
            })
            .await?;
        let native = (decoded.width(), decoded.height());
        let input = (model.net_config.input_width, model.net_config.input_height);
        // The image's pyramid needs no prior: it is built while the network runs.
        let (answer, prepared) = match model.aligner.clone() {
            None => (model.batcher.infer(frame, heading, deadline).await, None),
            Some(aligner) => {
                let preparing = Arc::clone(&aligner);
                let (answer, prepared) = tokio::join!(
                    model.batcher.infer(frame, heading, deadline),
                    self.blocking("preparing the image", move || Ok(preparing.prepare(&decoded)))
                );
                (answer, Some((aligner, prepared?)))
            }
        };
        let NetworkAnswer { pose, batch_size } = answer?;
        let network = pose.rescaled(input, native);
        let estimate = match prepared {
            None => Estimate::unaligned(network),
            Some((aligner, prepared)) => {
                self.blocking("aligning the template", move || Ok(aligner.estimate_prepared(&prepared, network)))
                    .await?
            }
        };
        let accept = model.aligner.as_ref().map(|a| a.config().accept);
        let (outcome, reason) = judge(&estimate, accept.as_ref(), window.as_ref(), model.symmetry_order());
        Ok(PoseAnswer {
            model: model.reference.clone(),
            estimate,
            outcome,
            reason,
            batch_size,
            elapsed: started.elapsed(),
        })
    }

    /// Runs `work` on the blocking pool once a CPU worker is free.
    async fn blocking<T: Send + 'static>(
        &self,
        stage: &'static str,
        work: impl FnOnce() -> Result<T, PoseError> + Send + 'static,
    ) -> Result<T, PoseError> {
        let _permit = self.cpu.acquire().await.map_err(|e| PoseError::Worker { stage, message: e.to_string() })?;
        tokio::task::spawn_blocking(work).await.map_err(|e| PoseError::Worker { stage, message: e.to_string() })?
    }
}

/// Decodes `image`, refusing anything but a PNG or JPEG of exactly the model's
/// image size: the size is read from the header before any pixel is decoded, so
/// a small file that claims a huge image costs nothing.
pub fn decode(image: &EncodedImage, expected: (u32, u32), model: &ModelRef) -> Result<DynamicImage, PoseError> {
    let invalid = |field: &'static str, reason: String| PoseError::InvalidField { field, reason };
    if image.data.is_empty() {
        return Err(invalid("image.data", "is empty: send the PNG or JPEG file's bytes".into()));
    }
    let found = image::guess_format(&image.data).map_err(|_| {
        let head: Vec<String> = image.data.iter().take(4).map(|b| format!("{b:02x}")).collect();
        invalid("image.data", format!("is neither PNG nor JPEG (it starts with bytes {})", head.join(" ")))
    })?;
    if !matches!(found, ImageFormat::Png | ImageFormat::Jpeg) {
        return Err(invalid("image.data", format!("is a {found:?} image; PNG or JPEG expected")));
    }
    if let Some(declared) = image.format.filter(|&declared| declared != found) {
        return Err(invalid("image.encoding", format!("says {declared:?} but the bytes are {found:?}")));
    }
    let reader = || image::ImageReader::with_format(Cursor::new(&image.data), found);
    let (width, height) = reader()
        .into_dimensions()
        .map_err(|e| invalid("image.data", format!("is not a readable {found:?} image ({e})")))?;
    if width == 0 || height == 0 {
        return Err(invalid("image.data", format!("is {width}×{height} px: an image without pixels")));
    }
    let declared = image.declared_size;
    if declared != (0, 0) && declared != (width, height) {
        return Err(invalid(
            "image.width",
            format!("the request says {}×{} px but the image is {width}×{height} px", declared.0, declared.1),
        ));
    }
    if (width, height) != expected {
        return Err(invalid(
            "image.data",
            format!(
                "the image is {width}×{height} px; model {model} takes {}×{} px, the size of the camera images it was trained on",
                expected.0, expected.1
            ),
        ));
    }
    reader().decode().map_err(|e| invalid("image.data", format!("is not a readable {found:?} image ({e})")))
}
