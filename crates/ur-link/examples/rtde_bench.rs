//! RTDE benchmarks: codec throughput, and the receive loop against the simulator at
//! 500 Hz (packages received, packages missed by controller timestamp, CPU use).
//!
//!   cargo run -p ur-link --example rtde_bench [SECONDS]   (default 60)

use std::sync::Arc;
use std::time::{Duration, Instant};
use ur_link::{RtdeConfig, RtdeSession};
use ur_rtde::{decode, encode, Direction, FieldType, Package, Recipe, SetupAnswer, Value};
use ur_sim::{Ports, Simulator};

fn cpu_seconds() -> f64 {
    // utime + stime of this process, in clock ticks (100 per second on Linux).
    let stat = std::fs::read_to_string("/proc/self/stat").unwrap_or_default();
    let fields: Vec<&str> = stat.rsplit(')').next().unwrap_or("").split_whitespace().collect();
    let ticks = |i: usize| fields.get(i).and_then(|v| v.parse::<f64>().ok()).unwrap_or(0.0);
    (ticks(11) + ticks(12)) / 100.0
}

fn codec_throughput() {
    // The orchestrator recipe: 8 state fields + 4 registers, 241 payload bytes.
    let types = [
        FieldType::Double,
        FieldType::Vector6d,
        FieldType::Vector6d,
        FieldType::Vector6d,
        FieldType::Int32,
        FieldType::Int32,
        FieldType::Uint32,
        FieldType::Uint32,
        FieldType::Int32,
        FieldType::Int32,
        FieldType::Int32,
        FieldType::Int32,
    ];
    let names: Vec<String> = (0..types.len()).map(|i| format!("f{i}")).collect();
    let answers: Vec<SetupAnswer> = types.iter().map(|t| SetupAnswer::Type(*t)).collect();
    let recipe = Recipe::from_setup(&names, 1, &answers).unwrap();
    let values: Vec<Value> = types.iter().map(|t| ur_sim::state::zero(*t)).collect();
    let n = 200_000;
    let started = Instant::now();
    let mut bytes = Vec::new();
    for _ in 0..n {
        bytes = encode(&recipe.encode(&values).unwrap()).unwrap();
    }
    let encode_rate = n as f64 / started.elapsed().as_secs_f64();
    let started = Instant::now();
    for _ in 0..n {
        let (package, _) = decode(Direction::FromController, &bytes).unwrap().unwrap();
        let Package::Data { recipe_id, payload } = package else { unreachable!() };
        std::hint::black_box(recipe.decode(recipe_id, &payload).unwrap());
    }
    let decode_rate = n as f64 / started.elapsed().as_secs_f64();
    println!(
        "codec: {}-byte data package, encode {:.0} packages/s, decode {:.0} packages/s (values included)",
        bytes.len(),
        encode_rate,
        decode_rate
    );
}

#[tokio::main(flavor = "multi_thread", worker_threads = 2)]
async fn main() {
    let seconds: f64 = std::env::args().nth(1).and_then(|s| s.parse().ok()).unwrap_or(60.0);
    codec_throughput();
    let sim = Simulator::start(&Ports::ephemeral()).await.unwrap();
    let state = Arc::clone(&sim.state);
    let cfg = RtdeConfig::orchestrator(&sim.rtde_addr().to_string(), 500.0);
    let mut session = RtdeSession::connect(&cfg).await.unwrap();
    let sent0 = state.lock().unwrap().packages_sent;
    let (mut received, mut missed, mut repeated) = (0u64, 0u64, 0u64);
    let mut last: Option<f64> = None;
    let cpu0 = cpu_seconds();
    let started = Instant::now();
    let mut next_line = Duration::from_secs(10);
    while started.elapsed().as_secs_f64() < seconds {
        let sample = session.next().await.unwrap();
        received += 1;
        if let Some(Value::Double(t)) = sample.get("timestamp") {
            if let Some(prev) = last {
                // 2 ms per controller cycle: a larger step is a package never sent or lost.
                let cycles = ((t - prev) / 0.002).round() as i64;
                if cycles == 0 {
                    repeated += 1;
                } else if cycles > 1 {
                    missed += (cycles - 1) as u64;
                }
            }
            last = Some(*t);
        }
        if started.elapsed() >= next_line {
            eprintln!("rtde: {:.0} s, {received} packages", started.elapsed().as_secs_f64());
            next_line += Duration::from_secs(10);
        }
    }
    let wall = started.elapsed().as_secs_f64();
    let cpu = cpu_seconds() - cpu0;
    // Packages still in flight at the end are at most a few.
    let sent = state.lock().unwrap().packages_sent - sent0;
    println!(
        "receive at 500 Hz for {wall:.1} s: simulator sent {sent}, client received {received} ({:.1}/s), \
         {missed} controller cycles without a package (simulator timer), {repeated} repeated timestamps; \
         process CPU {:.1} % of one core (client and simulator together)",
        received as f64 / wall,
        100.0 * cpu / wall
    );
    drop(session);

    // State-to-watch latency: from the control cycle a package belongs to (its
    // controller timestamp, on the simulator's clock) to the receive loop's watch
    // channel showing it.
    let (mut rx, task) = ur_link::spawn_receiver(RtdeConfig::orchestrator(&sim.rtde_addr().to_string(), 500.0));
    let mut latencies = Vec::new();
    let until = Instant::now() + Duration::from_secs_f64(seconds.min(10.0));
    while Instant::now() < until {
        if rx.changed().await.is_err() {
            break;
        }
        let seen = Instant::now();
        let stamp = rx.borrow().sample.as_ref().and_then(|s| match s.get("timestamp") {
            Some(Value::Double(t)) => Some(*t),
            _ => None,
        });
        if let Some(t) = stamp {
            // Cycle k (timestamp 2k ms) ran (k − 1) × 2 ms after the clock started.
            let cycle_at = sim.started + Duration::from_secs_f64((t - 0.002).max(0.0));
            latencies.push(seen.saturating_duration_since(cycle_at).as_secs_f64() * 1e3);
        }
    }
    task.abort();
    latencies.sort_by(f64::total_cmp);
    let at = |q: f64| latencies[((latencies.len() - 1) as f64 * q) as usize];
    println!(
        "state-to-watch latency over {} packages: median {:.3} ms, p99 {:.3} ms, max {:.3} ms (includes the simulator's own cycle-to-send time)",
        latencies.len(),
        at(0.5),
        at(0.99),
        latencies[latencies.len() - 1]
    );
}
