//! Turning images into network input tensors; shared by training and inference.

use crate::NetConfig;
use image::DynamicImage;
use pr3_types::GrayFrame;
use tch::{Device, Tensor};

/// Resizes an image to the network input as a grayscale frame.
pub fn frame_for(config: &NetConfig, image: &DynamicImage) -> GrayFrame {
    GrayFrame::from_image(image, config.input_width, config.input_height)
}

/// Stacks frames of one size into an N×1×H×W float tensor on `device`.
pub fn frames_to_tensor(frames: &[&GrayFrame], device: Device) -> Tensor {
    assert!(!frames.is_empty(), "no frames to stack");
    let (w, h) = (frames[0].width as i64, frames[0].height as i64);
    let mut data = Vec::with_capacity(frames.len() * (w * h) as usize);
    for f in frames {
        assert_eq!((f.width as i64, f.height as i64), (w, h), "frames of different sizes");
        data.extend_from_slice(&f.data);
    }
    Tensor::from_slice(&data).view([frames.len() as i64, 1, h, w]).to_device(device)
}

/// Converts a C×H×W (or H×W) CPU float tensor channel into a frame.
pub fn tensor_to_frame(t: &Tensor) -> GrayFrame {
    let size = t.size();
    let (h, w) = (size[size.len() - 2], size[size.len() - 1]);
    let data = Vec::<f32>::try_from(t.to_device(Device::Cpu).contiguous().view([-1])).expect("float tensor");
    GrayFrame { width: w as u32, height: h as u32, data }
}
