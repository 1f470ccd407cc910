//! Writing synthetic samples to disk so a person can look at what the network is
//! trained on: image, mask, an overlay of label and keypoints, and a labels file.

use crate::SyntheticSample;
use image::{GrayImage, Luma, Rgb, RgbImage};
use imageproc::drawing::{draw_filled_circle_mut, draw_hollow_circle_mut, draw_line_segment_mut};
use pr3_types::GrayFrame;
use std::io::Write;
use std::path::Path;

/// Converts a [0, 1] frame to an 8-bit image.
pub fn to_gray8(frame: &GrayFrame) -> GrayImage {
    GrayImage::from_fn(frame.width, frame.height, |x, y| Luma([(frame.at(x, y).clamp(0.0, 1.0) * 255.0).round() as u8]))
}

/// Draws the pose (a cross and an arrow along θ) and the keypoints over the image,
/// with the foreground tinted green, scaled up by `zoom` for legibility.
pub fn overlay(sample: &SyntheticSample, zoom: u32) -> RgbImage {
    let (w, h) = (sample.image.width * zoom, sample.image.height * zoom);
    let mut out = RgbImage::from_fn(w, h, |x, y| {
        let (sx, sy) = (x / zoom, y / zoom);
        let g = sample.image.at(sx, sy).clamp(0.0, 1.0);
        let m = sample.mask.at(sx, sy).clamp(0.0, 1.0) * 0.35;
        let c = |tint: f32| ((g * (1.0 - m) + tint * m) * 255.0) as u8;
        Rgb([c(0.0), c(1.0), c(0.0)])
    });
    let z = zoom as f32;
    let (u, v) = (sample.pose.u as f32 * z, sample.pose.v as f32 * z);
    let t = sample.pose.theta_deg.to_radians() as f32;
    let length = 12.0 * z;
    let red = Rgb([255, 40, 40]);
    draw_line_segment_mut(&mut out, (u, v), (u + length * t.cos(), v - length * t.sin()), red);
    draw_line_segment_mut(&mut out, (u - 4.0, v), (u + 4.0, v), red);
    draw_line_segment_mut(&mut out, (u, v - 4.0), (u, v + 4.0), red);
    let colours = [Rgb([255, 220, 0]), Rgb([0, 200, 255]), Rgb([255, 0, 255]), Rgb([255, 255, 255])];
    for (i, &(ku, kv)) in sample.points.iter().enumerate().skip(1) {
        let c = (ku as f32 * z, kv as f32 * z);
        draw_hollow_circle_mut(&mut out, (c.0 as i32, c.1 as i32), 4, colours[(i - 1) % colours.len()]);
        draw_filled_circle_mut(&mut out, (c.0 as i32, c.1 as i32), 1, colours[(i - 1) % colours.len()]);
    }
    out
}

/// Writes samples as `NNNNNN.png`, `NNNNNN_mask.png`, `NNNNNN_overlay.png` and
/// one `labels.csv` (`file,u,v,theta_deg` in input-frame pixels, plus keypoints).
pub fn write_samples<'a>(
    dir: &Path,
    samples: impl IntoIterator<Item = (u64, &'a SyntheticSample)>,
) -> std::io::Result<usize> {
    std::fs::create_dir_all(dir)?;
    let mut labels = std::io::BufWriter::new(std::fs::File::create(dir.join("labels.csv"))?);
    writeln!(labels, "file,u,v,theta_deg,keypoints")?;
    let mut n = 0;
    for (index, s) in samples {
        let stem = format!("{index:06}");
        let io = |e: image::ImageError| std::io::Error::other(e.to_string());
        to_gray8(&s.image).save(dir.join(format!("{stem}.png"))).map_err(io)?;
        to_gray8(&s.mask).save(dir.join(format!("{stem}_mask.png"))).map_err(io)?;
        overlay(s, 3).save(dir.join(format!("{stem}_overlay.png"))).map_err(io)?;
        let kps: Vec<String> = s.points.iter().skip(1).map(|(u, v)| format!("{u:.3} {v:.3}")).collect();
        writeln!(labels, "{stem}.png,{:.4},{:.4},{:.4},{}", s.pose.u, s.pose.v, s.pose.theta_deg, kps.join(";"))?;
        n += 1;
    }
    labels.flush()?;
    Ok(n)
}
