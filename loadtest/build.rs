//! Generates the aranet.v1 gRPC client (and a server trait, for the self-test's stub) from the
//! service's proto, parsed by protox so no system `protoc` is needed.

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let proto = "../proto/aranet/v1/completion.proto";
    println!("cargo:rerun-if-changed={proto}");
    let descriptors = protox::compile([proto], ["../proto"])?;
    tonic_prost_build::configure().compile_fds(descriptors)?;
    Ok(())
}
