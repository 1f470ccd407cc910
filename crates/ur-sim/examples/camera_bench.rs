//! Capture latency of the simulated camera through its gRPC API, PNG and JPEG:
//! `cargo run --release -p ur-sim --example camera_bench -- data/duck 50`.
//! Also times rendering alone, to show where the time goes.

use pr3_proto::v1::camera_service_client::CameraServiceClient;
use pr3_proto::v1::{CaptureRequest, ImageEncoding};
use std::time::{Duration, Instant};
use ur_sim::scene::{Lighting, Scene, SceneGeometry};
use ur_sim::{Ports, Simulator};

fn time<T>(f: impl FnOnce() -> T) -> Duration {
    let t = Instant::now();
    std::hint::black_box(f());
    t.elapsed()
}

fn summary(name: &str, mut times: Vec<Duration>, bytes: usize) {
    times.sort();
    let ms = |d: Duration| d.as_secs_f64() * 1e3;
    let p95 = times[(times.len() * 95 / 100).min(times.len() - 1)];
    println!(
        "{name:<32} median {:7.2} ms   p95 {:7.2} ms   {:>5.0} kB/image   n = {}",
        ms(times[times.len() / 2]),
        ms(p95),
        bytes as f64 / 1e3,
        times.len()
    );
}

#[tokio::main]
async fn main() -> anyhow::Result<()> {
    let mut args = std::env::args().skip(1);
    let dataset = args.next().ok_or_else(|| anyhow::anyhow!("usage: camera_bench DATASET_DIR [CAPTURES]"))?;
    let n: usize = match args.next() {
        Some(text) => text.parse().map_err(|e| anyhow::anyhow!("CAPTURES {text:?}: {e}"))?,
        None => 50,
    };
    let dataset = pr3_synth::Dataset::load(dataset.as_ref())?;
    let mut scene = Scene::from_dataset(&dataset, SceneGeometry::default())?;
    let tcp = scene.geometry().nominal_tcp;
    let (w, h) = (scene.camera().width, scene.camera().height);
    for (name, lighting) in [("render, no light/noise", Lighting::NONE), ("render", Lighting::default())] {
        scene.lighting = lighting;
        let render = (0..n).map(|i| time(|| scene.render(&tcp, i as u64))).collect();
        summary(&format!("{name} {w}x{h}"), render, w as usize * h as usize * 3);
    }

    let sim = Simulator::start_with_scene(&Ports::ephemeral(), scene).await?;
    // The same render with the controller's 500 Hz clock running beside it.
    let scene = sim.scene.clone().expect("started with a scene");
    let times = (0..n).map(|i| time(|| scene.lock().unwrap().render(&tcp, i as u64))).collect();
    summary("render, simulator running", times, w as usize * h as usize * 3);
    let mut client = CameraServiceClient::connect(format!("http://{}", sim.camera_addr().unwrap())).await?;
    client = client.max_decoding_message_size(64 << 20);
    for (name, encoding) in [
        ("capture JPEG", ImageEncoding::Jpeg),
        ("capture PNG", ImageEncoding::Png),
        ("capture JPEG", ImageEncoding::Jpeg),
    ] {
        let (mut times, mut bytes) = (Vec::new(), 0);
        for _ in 0..n {
            let t = Instant::now();
            let reply = client.capture(CaptureRequest { encoding: encoding.into(), jpeg_quality: 0 }).await?;
            times.push(t.elapsed());
            bytes = reply.into_inner().image.map_or(0, |i| i.data.len());
        }
        summary(name, times, bytes);
    }
    Ok(())
}
