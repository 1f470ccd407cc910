//! `motion-orchestrator`: parses the flags, binds, serves until SIGTERM or Ctrl-C.

use anyhow::{Context, Result};
use clap::Parser;
use motion_orchestrator::{Config, OrchestratorArgs};

#[tokio::main]
async fn main() -> Result<()> {
    let args = OrchestratorArgs::parse();
    pr3_grpc::init_tracing(&args.grpc.log_filter).map_err(anyhow::Error::msg)?;
    let state_dir = pr3_store::state::default_state_dir(|key| std::env::var(key).ok());
    let config = Config::from_args(&args, &state_dir).map_err(anyhow::Error::msg)?;
    let listener = tokio::net::TcpListener::bind(args.grpc.listen)
        .await
        .with_context(|| format!("cannot listen on {}", args.grpc.listen))?;
    // The bound address on stdout: with --listen HOST:0 it is how a caller learns the port.
    println!("motion-orchestrator listening on {}", listener.local_addr()?);
    motion_orchestrator::serve(config, listener, pr3_grpc::shutdown_signal()).await?;
    Ok(())
}
