//! Derives the annotated image's mask from the background (one-click annotation)
//! for data set folders, writes it beside the drawn one as `derived_mask.png` in
//! OUT, with `NAME_mask_difference.png` (red: only derived, green: only drawn),
//! and prints its overlap (IoU) with the drawn `annotated/mask.png`.
//!
//! `cargo run -p pr3-synth --example derive_mask -- OUT DATASET...` (`toy`: the
//! built-in toy data set)

use std::path::PathBuf;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let mut args = std::env::args_os().skip(1).map(PathBuf::from);
    let out = args.next().ok_or("usage: derive_mask OUT DATASET...")?;
    std::fs::create_dir_all(&out)?;
    for mut dir in args {
        if dir.as_os_str() == "toy" {
            // The built-in toy data set (monochrome).
            dir = out.join("toy");
            pr3_synth::toy::write_toy_dataset(&dir, 0, 0, 9)?;
        }
        let image = image::open(dir.join("annotated/image.png"))?;
        let background = image::open(dir.join("background.png"))?;
        let drawn = image::open(dir.join("annotated/mask.png"))?.to_luma8();
        let name = dir.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
        let started = std::time::Instant::now();
        match pr3_synth::derive_mask(&image, &background) {
            Ok(derived) => {
                let (mut both, mut either) = (0u64, 0u64);
                for (a, b) in derived.pixels().zip(drawn.pixels()) {
                    both += (a.0[0] >= 128 && b.0[0] >= 128) as u64;
                    either += (a.0[0] >= 128 || b.0[0] >= 128) as u64;
                }
                let path = out.join(format!("{name}_derived_mask.png"));
                derived.save(&path)?;
                // Where they disagree: red only derived, green only drawn.
                let mut diff = image.to_rgb8();
                for (x, y, p) in diff.enumerate_pixels_mut() {
                    match (derived.get_pixel(x, y).0[0] >= 128, drawn.get_pixel(x, y).0[0] >= 128) {
                        (true, false) => *p = image::Rgb([255, 0, 0]),
                        (false, true) => *p = image::Rgb([0, 255, 0]),
                        _ => {}
                    }
                }
                diff.save(out.join(format!("{name}_mask_difference.png")))?;
                println!(
                    "{name}: IoU {:.3} with the drawn mask ({} ms), {}",
                    both as f64 / either.max(1) as f64,
                    started.elapsed().as_millis(),
                    path.display()
                );
            }
            Err(e) => println!("{name}: {e}"),
        }
    }
    Ok(())
}
