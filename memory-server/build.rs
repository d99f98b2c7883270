//! Compiles `proto/memmo_memory.proto` into the gRPC server and client code. The descriptor
//! set comes from protox, a pure-Rust protobuf compiler, so no system `protoc` is needed; it is
//! also written out encoded, for server reflection.

use prost::Message;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let proto = "proto/memmo_memory.proto";
    println!("cargo:rerun-if-changed={proto}");
    let fds = protox::compile([proto], ["proto"])?;
    let out = std::path::PathBuf::from(std::env::var("OUT_DIR")?);
    std::fs::write(out.join("memmo_memory_descriptor.bin"), fds.encode_to_vec())?;
    tonic_prost_build::configure().build_server(true).build_client(true).compile_fds(fds)?;
    Ok(())
}
