//! EstimatePose over gRPC on loopback against the in-process call: latency p50/p99
//! at 1 and 8 concurrent clients, throughput with and without dynamic batching,
//! and (with --train-dataset) the same while `pr3 train` runs beside it.
//!
//! cargo run -p pose-service --example pose_bench -- --model MODEL_DIR --images DIR [--requests N]
//!     [--train-dataset DATASET --pr3 target/debug/pr3]
//!
//! Prints one line per scenario; bench/RESULTS.md records them.

use anyhow::{bail, Context, Result};
use clap::Parser;
use pose_service::{Config, ModelArg};
use pr3_proto::v1::pose_service_client::PoseServiceClient;
use pr3_proto::v1::{EstimatePoseRequest, Image};
use std::path::PathBuf;
use std::time::{Duration, Instant};

#[derive(Parser)]
struct Args {
    /// A model folder written by `pr3 train`.
    #[arg(long)]
    model: PathBuf,
    /// A folder of images the model takes (a data set's test/).
    #[arg(long)]
    images: PathBuf,
    /// Requests per client per scenario.
    #[arg(long, default_value_t = 80)]
    requests: usize,
    /// Also measure 1 client while `pr3 train --dataset THIS` runs.
    #[arg(long)]
    train_dataset: Option<PathBuf>,
    /// The `pr3` binary for --train-dataset.
    #[arg(long, default_value = "target/debug/pr3")]
    pr3: PathBuf,
}

struct Stats {
    p50_ms: f64,
    p99_ms: f64,
    per_second: f64,
    mean_batch: f64,
    /// The server's own time (the answer's inference_time), p50.
    server_p50_ms: Option<f64>,
}

fn percentile(sorted: &[Duration], q: f64) -> f64 {
    let index = ((sorted.len() as f64 - 1.0) * q).round() as usize;
    sorted[index].as_secs_f64() * 1e3
}

fn stats(mut latencies: Vec<Duration>, wall: Duration, batches: &[u32], mut server: Vec<Duration>) -> Stats {
    latencies.sort();
    server.sort();
    Stats {
        server_p50_ms: (!server.is_empty()).then(|| percentile(&server, 0.5)),
        p50_ms: percentile(&latencies, 0.5),
        p99_ms: percentile(&latencies, 0.99),
        per_second: latencies.len() as f64 / wall.as_secs_f64(),
        mean_batch: batches.iter().map(|&b| b as f64).sum::<f64>() / batches.len().max(1) as f64,
    }
}

fn print(label: &str, s: &Stats) {
    let server = s.server_p50_ms.map(|ms| format!("  server p50 {ms:6.2} ms")).unwrap_or_default();
    println!(
        "{label:<44} p50 {:7.2} ms  p99 {:7.2} ms  {:6.1} req/s  mean batch {:.2}{server}",
        s.p50_ms, s.p99_ms, s.per_second, s.mean_batch
    );
}

fn load_images(dir: &PathBuf) -> Result<Vec<Vec<u8>>> {
    let mut paths: Vec<PathBuf> = std::fs::read_dir(dir)
        .with_context(|| format!("cannot read {}", dir.display()))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|x| x == "jpg" || x == "png"))
        .collect();
    paths.sort();
    paths.truncate(20);
    if paths.is_empty() {
        bail!("{}: no .jpg or .png images", dir.display());
    }
    paths.iter().map(|p| std::fs::read(p).with_context(|| p.display().to_string())).collect()
}

/// The in-process call: decode, network, alignment, one image at a time.
fn in_process(args: &Args, images: &[Vec<u8>]) -> Result<Stats> {
    tch::set_num_threads(1);
    let estimator = pr3_net::Estimator::load(&args.model, tch::Device::Cpu)?;
    estimator.estimate_one(&image::load_from_memory(&images[0])?)?;
    let mut latencies = Vec::new();
    let started = Instant::now();
    for i in 0..args.requests {
        let t = Instant::now();
        let decoded = image::load_from_memory(&images[i % images.len()])?;
        estimator.estimate_one(&decoded)?;
        latencies.push(t.elapsed());
    }
    let in_process = stats(latencies, started.elapsed(), &[1], Vec::new());

    // Where the time goes: the network alone at batch 1 and batch 8, per image.
    let model = pr3_net::Model::load(&args.model, tch::Device::Cpu)?;
    let decoded = images.iter().map(|d| image::load_from_memory(d)).collect::<Result<Vec<_>, _>>()?;
    let frames: Vec<_> = decoded.iter().map(|d| model.network.frame(d)).collect();
    for batch in [1usize, 8] {
        let refs: Vec<_> = (0..batch).map(|i| &frames[i % frames.len()]).collect();
        model.network.poses(&refs)?;
        let runs = 40;
        let t = Instant::now();
        for _ in 0..runs {
            model.network.poses(&refs)?;
        }
        let per_image = t.elapsed().as_secs_f64() * 1e3 / (runs * batch) as f64;
        println!("network alone, batch {batch}: {per_image:.2} ms per image");
    }
    let t = Instant::now();
    for d in images {
        image::load_from_memory(d)?;
    }
    println!("decoding alone: {:.2} ms per image", t.elapsed().as_secs_f64() * 1e3 / images.len() as f64);
    Ok(in_process)
}

async fn over_grpc(args: &Args, images: &[Vec<u8>], clients: usize, max_batch: usize) -> Result<Stats> {
    let state = tempfile::tempdir()?;
    let mut config = Config::new(vec![ModelArg { name: "bench".into(), dir: args.model.clone() }], state.path());
    config.batching.max_batch = max_batch;
    config.batching.queue_capacity = 256;
    let listener = tokio::net::TcpListener::bind("127.0.0.1:0").await?;
    let url = format!("http://{}", listener.local_addr()?);
    let (stop, stopped) = tokio::sync::oneshot::channel::<()>();
    let server = tokio::spawn(pose_service::serve(config, listener, async {
        let _ = stopped.await;
    }));
    // Ready when a request answers.
    let mut probe = loop {
        if let Ok(client) = PoseServiceClient::connect(url.clone()).await {
            break client;
        }
        tokio::time::sleep(Duration::from_millis(20)).await;
    };
    let request = |data: &Vec<u8>| EstimatePoseRequest {
        model: "bench".into(),
        image: Some(Image { data: data.clone(), ..Default::default() }),
        window: None,
    };
    while probe.estimate_pose(request(&images[0])).await.is_err() {
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
    let started = Instant::now();
    let mut tasks = Vec::new();
    for c in 0..clients {
        // Each client its own connection, as separate gateways would have.
        let mut client = PoseServiceClient::connect(url.clone()).await?;
        let images = images.to_vec();
        let requests = args.requests;
        tasks.push(tokio::spawn(async move {
            let mut latencies = Vec::new();
            let mut batches = Vec::new();
            let mut server = Vec::new();
            for i in 0..requests {
                let t = Instant::now();
                let data = &images[(i + c) % images.len()];
                let answer = client
                    .estimate_pose(EstimatePoseRequest {
                        model: "bench".into(),
                        image: Some(Image { data: data.clone(), ..Default::default() }),
                        window: None,
                    })
                    .await?
                    .into_inner();
                latencies.push(t.elapsed());
                batches.push(answer.batch_size);
                if let Some(d) = answer.inference_time.and_then(|d| Duration::try_from(d).ok()) {
                    server.push(d);
                }
            }
            Ok::<_, tonic::Status>((latencies, batches, server))
        }));
    }
    let (mut latencies, mut batches, mut server_times) = (Vec::new(), Vec::new(), Vec::new());
    for task in tasks {
        let (l, b, s) = task.await??;
        latencies.extend(l);
        batches.extend(b);
        server_times.extend(s);
    }
    let wall = started.elapsed();
    let _ = stop.send(());
    server.await??;
    Ok(stats(latencies, wall, &batches, server_times))
}

#[tokio::main]
async fn main() -> Result<()> {
    let args = Args::parse();
    let images = load_images(&args.images)?;
    print("in-process (decode + estimate_one, 1 thread)", &in_process(&args, &images)?);
    for (clients, max_batch) in [(1, 8), (1, 1), (8, 8), (8, 1)] {
        let label = format!("gRPC, {clients} client(s), max batch {max_batch}");
        print(&label, &over_grpc(&args, &images, clients, max_batch).await?);
    }
    if let Some(dataset) = &args.train_dataset {
        let out = tempfile::tempdir()?;
        let mut training = std::process::Command::new(&args.pr3)
            .args(["train", "--dataset"])
            .arg(dataset)
            .arg("--out")
            .arg(out.path().join("model"))
            .stderr(std::process::Stdio::null())
            .spawn()
            .with_context(|| format!("cannot run {}", args.pr3.display()))?;
        // Let the training get past its start-up into its epochs.
        tokio::time::sleep(Duration::from_secs(20)).await;
        let result = over_grpc(&args, &images, 1, 8).await;
        let still_training = training.try_wait()?.is_none();
        let _ = training.kill();
        let _ = training.wait();
        print("gRPC, 1 client, while `pr3 train` runs", &result?);
        if !still_training {
            println!("(the training ended before the measurement did: the line above is not under load)");
        }
    }
    Ok(())
}
