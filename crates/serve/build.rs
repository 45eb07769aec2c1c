//! Compiles the gRPC protos in `proto/` without a system `protoc`: protox parses them in Rust
//! and tonic-prost-build generates the messages and services (docs/api.md). The descriptor set is
//! also written out for server reflection.

use std::path::PathBuf;

const PROTOS: [&str; 2] = [
    "../../proto/aranet/v1/completion.proto",
    "../../proto/inference/open_inference.proto",
];

fn main() -> Result<(), Box<dyn std::error::Error>> {
    for proto in PROTOS {
        println!("cargo:rerun-if-changed={proto}");
    }
    let descriptors = protox::compile(PROTOS, ["../../proto"])?;
    let out = PathBuf::from(std::env::var("OUT_DIR")?);
    std::fs::write(
        out.join("aranet_descriptor.bin"),
        prost::Message::encode_to_vec(&descriptors),
    )?;
    tonic_prost_build::configure().compile_fds(descriptors)?;
    Ok(())
}
