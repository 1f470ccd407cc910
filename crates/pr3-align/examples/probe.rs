use pr3_align::*;
use pr3_types::ImagePose;
fn main() {
    let a: Vec<String> = std::env::args().collect();
    let t =
        Template::load(std::path::Path::new(&a[1]), 1, if a.len() > 6 { Features::Rgb } else { Features::Opponent })
            .unwrap();
    let img = image::open(&a[2]).unwrap().to_rgb8();
    let p: Vec<f64> = a[3..6].iter().map(|x| x.parse().unwrap()).collect();
    let truth = ImagePose::new(p[0], p[1], p[2]);
    for k in (t.finest..=t.coarsest).rev() {
        let pyr = Pyramid::new(&img, None, t.features, t.finest, t.coarsest);
        let s = 0.5f64.powi(k as i32);
        let sc = pr3_align::debug_score(&t, &pyr, k, truth.u * s, truth.v * s, truth.theta_deg);
        let fl = pr3_align::debug_score(&t, &pyr, k, truth.u * s, truth.v * s, truth.theta_deg + 180.0);
        println!("level {k}: points {} score at truth {sc:.4}, flipped {fl:.4}", t.level(k).points.len());
    }
    let found = align(&t, &img, &truth, &AlignConfig::default());
    println!("align from truth: {:?}", found);
}
