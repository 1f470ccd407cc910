use pr3_align::*;
use pr3_types::ImagePose;
use std::time::Instant;
fn main() {
    let a: Vec<String> = std::env::args().collect();
    let t = Template::load(std::path::Path::new(&a[1]), 1, &AlignConfig::default()).unwrap();
    let root = std::path::Path::new(&a[2]);
    let mut rdr = std::fs::read_to_string(root.join("labels.csv")).unwrap();
    let rows: Vec<(String, f64, f64, f64)> = rdr
        .split_off(0)
        .lines()
        .skip(1)
        .take(40)
        .map(|l| {
            let f: Vec<&str> = l.split(',').collect();
            (f[0].into(), f[1].parse().unwrap(), f[2].parse().unwrap(), f[3].parse().unwrap())
        })
        .collect();
    let imgs: Vec<_> = rows.iter().map(|r| image::open(root.join(&r.0)).unwrap().to_rgb8()).collect();
    let cfg = AlignConfig { global_below: None, ..AlignConfig::default() };
    let t0 = Instant::now();
    for img in &imgs {
        let _ = Pyramid::new(img, None, t.features, t.finest, t.coarsest);
    }
    let pyr = t0.elapsed().as_secs_f64() / imgs.len() as f64;
    let t0 = Instant::now();
    for (img, r) in imgs.iter().zip(&rows) {
        let _ = align(&t, img, &ImagePose::new(r.1 + 20.0, r.2 - 20.0, 0.0), &cfg);
    }
    let al = t0.elapsed().as_secs_f64() / imgs.len() as f64;
    let whole = AlignConfig { search_radius_px: 1000.0, ..cfg };
    let t0 = Instant::now();
    for (img, r) in imgs.iter().zip(&rows).take(10) {
        let _ = align(&t, img, &ImagePose::new(r.1, r.2, 0.0), &whole);
    }
    let wh = t0.elapsed().as_secs_f64() / 10.0;
    println!(
        "pyramid {:.2} ms, windowed align {:.2} ms, whole-image align {:.2} ms; points per level {:?}",
        pyr * 1e3,
        al * 1e3,
        wh * 1e3,
        (0..=t.coarsest).map(|k| t.level(k).points.len()).collect::<Vec<_>>()
    );
}
