//! A small generated data set in the standard layout: an arrow-shaped object on a
//! textured platform. Tests and examples use it where the rendered data sets would
//! be too big or must not be a dependency; its test split is drawn with the exact
//! geometry, so its labels are exact.

use image::{GrayImage, Luma, Rgb, RgbImage};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::io::Write;
use std::path::Path;

/// Native size of toy images.
pub const TOY_SIZE: (u32, u32) = (192, 128);
const BODY: (f64, f64) = (16.0, 8.0); // half-axes of the body ellipse, px
const HEAD_LENGTH: f64 = 12.0;

/// Object intensity at object-local coordinates (x forward, y to the left on
/// screen), `None` outside the object.
fn object_at(x: f64, y: f64) -> Option<f64> {
    if (x / BODY.0).powi(2) + (y / BODY.1).powi(2) <= 1.0 {
        return Some(0.85);
    }
    // Triangular head from the body's front (x = BODY.0 - 4) to the tip.
    let base = BODY.0 - 4.0;
    let tip = BODY.0 + HEAD_LENGTH;
    if x >= base && x <= tip && y.abs() <= 7.0 * (tip - x) / (tip - base) {
        return Some(0.35);
    }
    None
}

fn background_at(x: f64, y: f64) -> f64 {
    0.45 + 0.05 * (x * 0.21).sin() * (y * 0.17).cos() + 0.03 * ((x + 2.0 * y) * 0.6).sin()
}

/// The object placed at (u, v) with angle θ (counter-clockwise on screen): pixel
/// intensities (supersampled 3×3), mask and the points (tip, tail).
fn render(u: f64, v: f64, theta_deg: f64, noise: f64, rng: &mut impl Rng) -> (GrayImage, GrayImage) {
    let (w, h) = TOY_SIZE;
    let (s, c) = theta_deg.to_radians().sin_cos();
    let mut img = GrayImage::new(w, h);
    let mut mask = GrayImage::new(w, h);
    for py in 0..h {
        for px in 0..w {
            let (mut acc, mut cover) = (0.0, 0.0);
            for sy in 0..3 {
                for sx in 0..3 {
                    let x = px as f64 + (sx as f64 + 0.5) / 3.0;
                    let y = py as f64 + (sy as f64 + 0.5) / 3.0;
                    let (dx, dy) = (x - u, y - v);
                    // Screen (dx, dy) to object axes: forward = (c, -s), left = (-s, -c).
                    let (lx, ly) = (c * dx - s * dy, -s * dx - c * dy);
                    match object_at(lx, ly) {
                        Some(val) => {
                            acc += val;
                            cover += 1.0;
                        }
                        None => acc += background_at(x, y),
                    }
                }
            }
            let n: f64 = if noise > 0.0 { rng.gen_range(-noise..noise) } else { 0.0 };
            img.put_pixel(px, py, Luma([((acc / 9.0 + n).clamp(0.0, 1.0) * 255.0) as u8]));
            mask.put_pixel(px, py, Luma([if cover >= 4.5 { 255 } else { 0 }]));
        }
    }
    (img, mask)
}

fn points(u: f64, v: f64, theta_deg: f64) -> [[f64; 2]; 2] {
    let (s, c) = theta_deg.to_radians().sin_cos();
    let at = |d: f64| [u + d * c, v - d * s];
    [at(BODY.0 + HEAD_LENGTH), at(-BODY.0)]
}

fn gray_to_rgb(img: &GrayImage) -> RgbImage {
    RgbImage::from_fn(img.width(), img.height(), |x, y| {
        let g = img.get_pixel(x, y).0[0];
        Rgb([g, g, g])
    })
}

/// Writes the toy data set into `dir`: annotated view, background, `unlabeled`
/// unlabeled images and `test` labeled test images.
pub fn write_toy_dataset(dir: &Path, unlabeled: usize, test: usize, seed: u64) -> std::io::Result<()> {
    let io = |e: image::ImageError| std::io::Error::other(e.to_string());
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    for sub in ["annotated", "unlabeled", "test"] {
        std::fs::create_dir_all(dir.join(sub))?;
    }
    let (w, h) = TOY_SIZE;
    let (au, av, at) = (96.0, 64.0, 30.0);
    let (img, mask) = render(au, av, at, 0.0, &mut rng);
    gray_to_rgb(&img).save(dir.join("annotated/image.png")).map_err(io)?;
    mask.save(dir.join("annotated/mask.png")).map_err(io)?;
    let label = serde_json::json!({ "u": au, "v": av, "theta_deg": at, "keypoints": points(au, av, at) });
    std::fs::write(dir.join("annotated/label.json"), label.to_string())?;
    let bg = GrayImage::from_fn(w, h, |x, y| Luma([(background_at(x as f64 + 0.5, y as f64 + 0.5) * 255.0) as u8]));
    gray_to_rgb(&bg).save(dir.join("background.png")).map_err(io)?;
    let meta = serde_json::json!({
        "name": "toy-arrow", "symmetry_order": 1,
        "keypoints": [{"name": "tip"}, {"name": "tail"}],
    });
    std::fs::write(dir.join("dataset.json"), meta.to_string())?;
    let random_pose = |rng: &mut ChaCha8Rng| {
        (rng.gen_range(0.2..0.8) * w as f64, rng.gen_range(0.25..0.75) * h as f64, rng.gen_range(0.0..360.0))
    };
    for i in 0..unlabeled {
        let (u, v, t) = random_pose(&mut rng);
        let (img, _) = render(u, v, t, 0.05, &mut rng);
        gray_to_rgb(&img).save(dir.join(format!("unlabeled/{i:06}.png"))).map_err(io)?;
    }
    let mut labels = std::fs::File::create(dir.join("test/labels.csv"))?;
    writeln!(labels, "file,u,v,theta_deg")?;
    for i in 0..test {
        let (u, v, t) = random_pose(&mut rng);
        let (img, _) = render(u, v, t, 0.05, &mut rng);
        let name = format!("{i:06}.png");
        gray_to_rgb(&img).save(dir.join("test").join(&name)).map_err(io)?;
        writeln!(labels, "{name},{u:.4},{v:.4},{t:.4}")?;
    }
    Ok(())
}
