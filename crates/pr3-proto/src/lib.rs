//! The PR3 cell's gRPC API, generated from `proto/pr3/v1/*.proto` at build time.

pub mod v1 {
    tonic::include_proto!("pr3.v1");

    /// The encoded descriptor set of every PR3 proto file, for server reflection
    /// (`grpcurl list` without a local copy of the .proto files).
    pub const FILE_DESCRIPTOR_SET: &[u8] = include_bytes!(concat!(env!("OUT_DIR"), "/pr3_descriptor.bin"));
}
