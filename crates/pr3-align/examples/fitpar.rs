use pr3_align::*;
use pr3_types::{angle_error_deg, ImagePose};
fn main() {
    let a: Vec<String> = std::env::args().collect();
    let t0 = Template::load(std::path::Path::new(&a[1]), 1, Features::Opponent).unwrap();
    let root = std::path::Path::new(&a[2]);
    let rows: Vec<(String, f64, f64, f64)> = std::fs::read_to_string(root.join("labels.csv"))
        .unwrap()
        .lines()
        .skip(1)
        .take(60)
        .map(|l| {
            let f: Vec<&str> = l.split(',').collect();
            (f[0].into(), f[1].parse().unwrap(), f[2].parse().unwrap(), f[3].parse().unwrap())
        })
        .collect();
    let imgs: Vec<_> = rows.iter().map(|r| image::open(root.join(&r.0)).unwrap().to_rgb8()).collect();
    let whole = AlignConfig { search_radius_px: 1000.0, global_below: None, ..AlignConfig::default() };
    let starts: Vec<Alignment> =
        imgs.iter().map(|img| align(&t0, img, &ImagePose::new(448.0, 300.0, 0.0), &whole)).collect();
    let local = AlignConfig {
        search_radius_px: 24.0,
        angles: AngleSearch::Around { half_range_deg: 8.0 },
        global_below: None,
        candidates: 3,
        ..AlignConfig::default()
    };
    let steps = [-8.0, -6.0, -4.0, -2.0, 0.0, 2.0, 4.0, 6.0, 8.0];
    for gy in steps {
        let mut line = String::new();
        for gx in steps {
            let g = [gx * 1e-4, gy * 1e-4];
            let t = t0.clone().with_parallax(g);
            let (mut sc, mut ae) = (0.0, 0.0);
            let mut n = 0;
            for ((img, s), r) in imgs.iter().zip(&starts).zip(&rows) {
                if s.score < 0.45 {
                    continue;
                }
                let f = align(&t, img, &s.pose, &local);
                sc += f.score;
                n += 1;
                ae += angle_error_deg(f.pose.theta_deg, r.3, 1).min(10.0);
            }
            line += &format!(" {:.4}/{:.2}", sc / n as f64, ae / n as f64);
        }
        println!("gy {gy:+}: {line}");
    }
}
