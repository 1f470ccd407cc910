//! Compiles proto/pr3/v1 with protox, a protobuf compiler in Rust, so that building
//! needs no `protoc` on the machine; keeps the descriptor set for server reflection.

use prost::Message;
use std::path::PathBuf;

const FILES: &[&str] = &[
    "pr3/v1/common.proto",
    "pr3/v1/camera.proto",
    "pr3/v1/pose.proto",
    "pr3/v1/registry.proto",
    "pr3/v1/training.proto",
    "pr3/v1/simulator.proto",
    "pr3/v1/teach.proto",
    "pr3/v1/orchestrator.proto",
];

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let root = PathBuf::from(std::env::var("CARGO_MANIFEST_DIR")?).join("../../proto");
    println!("cargo:rerun-if-changed={}", root.display());
    let descriptors = protox::compile(FILES, [&root])?;
    let out = PathBuf::from(std::env::var("OUT_DIR")?);
    std::fs::write(out.join("pr3_descriptor.bin"), descriptors.encode_to_vec())?;
    tonic_prost_build::configure().compile_fds(descriptors)?;
    Ok(())
}
