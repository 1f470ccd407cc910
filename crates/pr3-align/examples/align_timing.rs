//! The template alignment alone, timed: what `pr3 eval` spends after the network,
//! without the network, the image's preparation or file decoding beside it, so that
//! a change to the alignment is measured on its own work.
//!
//! ```text
//! cargo run --release -p pr3-align --example align_timing -- MODEL SPLIT_DIR DETAILS_CSV [REPS]
//! ```
//!
//! MODEL is a model folder (`config.json`, `template/`), SPLIT_DIR the folder of the
//! images, DETAILS_CSV a `pr3 eval --details` file of that split, whose network poses
//! (`net_u`, `net_v`, `net_theta_deg`) are the priors. Every image is aligned REPS
//! times (default 5) in turn; it prints the least mean time per image over the
//! passes (this VM's repeats vary by a fifth; the least is the steadiest figure) and
//! a checksum of the poses, which a change that should not move any pose keeps.
//! `RAYON_NUM_THREADS=1` measures the work rather than the two cores' wall time.

use pr3_align::{align_judged_prepared, AlignConfig, PreparedImage, Template};
use pr3_types::ImagePose;
use std::error::Error;
use std::path::Path;
use std::time::Instant;

fn main() -> Result<(), Box<dyn Error>> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let [model, split, details, rest @ ..] = args.as_slice() else {
        return Err("usage: align_timing MODEL SPLIT_DIR DETAILS_CSV [REPS]".into());
    };
    let reps: usize = match rest.first() {
        Some(r) => r.parse().map_err(|e| format!("REPS '{r}': {e}"))?,
        None => 5,
    };
    let model = Path::new(model);
    let config: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(model.join("config.json"))?)?;
    let align: AlignConfig = serde_json::from_value(config["align"].clone())
        .map_err(|e| format!("{}: no alignment settings ({e})", model.display()))?;
    let symmetry = config["net"]["symmetry_order"].as_u64().ok_or("config.json: no net.symmetry_order")? as u32;
    let template = Template::load(&model.join("template"), symmetry, &align)?;

    let text = std::fs::read_to_string(details).map_err(|e| format!("{details}: {e}"))?;
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().ok_or("empty details file")?.split(',').collect();
    let column = |name: &str| header.iter().position(|h| *h == name).ok_or(format!("{details}: no column {name}"));
    let (file, u, v, theta) = (column("file")?, column("net_u")?, column("net_v")?, column("net_theta_deg")?);
    let mut items = Vec::new();
    for line in lines {
        let row: Vec<&str> = line.split(',').collect();
        let number = |i: usize| row[i].parse::<f64>().map_err(|e| format!("{line}: {e}"));
        let image = image::open(Path::new(split).join(row[file]))?.to_rgb8();
        items.push((PreparedImage::new(&template, &image), ImagePose::new(number(u)?, number(v)?, number(theta)?)));
    }
    if items.is_empty() {
        return Err(format!("{details}: no images").into());
    }

    let (mut least, mut checksum) = (f64::MAX, 0.0);
    for _ in 0..reps {
        let started = Instant::now();
        checksum = 0.0;
        for (image, prior) in &items {
            let found = align_judged_prepared(&template, image, prior, &align);
            checksum += found.pose.u + found.pose.v + found.pose.theta_deg + found.score;
        }
        least = least.min(started.elapsed().as_secs_f64() * 1e3 / items.len() as f64);
    }
    println!(
        "alignment: {least:.3} ms per image (least of {reps} passes over {} images), poses' checksum {checksum:.9}",
        items.len()
    );
    Ok(())
}
