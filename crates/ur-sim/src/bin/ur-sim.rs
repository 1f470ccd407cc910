//! `ur-sim`: the UR controller simulator on the controller's standard ports of an
//! address, so that third-party clients (which assume those ports) connect to it.

use clap::Parser;
use ur_sim::{Ports, Simulator};

/// Simulated UR e-Series controller: RTDE, dashboard and script ports.
#[derive(Parser)]
#[command(name = "ur-sim", version, about)]
struct Args {
    /// Address to serve on; several simulators run side by side on 127.0.0.x.
    #[arg(long, default_value = "127.0.0.1")]
    bind: String,
    /// RTDE port (the controller's is 30004; 0 = any free port).
    #[arg(long, default_value_t = 30004)]
    rtde_port: u16,
    /// Dashboard port (the controller's is 29999; 0 = any free port).
    #[arg(long, default_value_t = 29999)]
    dashboard_port: u16,
}

#[tokio::main]
async fn main() -> std::process::ExitCode {
    let args = Args::parse();
    let ports = Ports { rtde: args.rtde_port, dashboard: args.dashboard_port, ..Ports::standard(&args.bind) };
    let sim = match Simulator::start(&ports).await {
        Ok(sim) => sim,
        Err(e) => {
            eprintln!("error: cannot start the simulator: {e}");
            return std::process::ExitCode::FAILURE;
        }
    };
    let script: Vec<String> = sim.script.iter().map(|s| s.local_addr().port().to_string()).collect();
    eprintln!(
        "ur-sim: RTDE on {}, dashboard on {}, script ports {}; Ctrl-C stops",
        sim.rtde_addr(),
        sim.dashboard_addr(),
        script.join(", ")
    );
    let _ = tokio::signal::ctrl_c().await;
    std::process::ExitCode::SUCCESS
}
