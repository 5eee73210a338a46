//! Generates the ONNX protobuf types with prost from `compiler/proto/onnx.proto3`.
//! protox parses the .proto in pure Rust, so no `protoc` binary and no network are needed.

fn main() {
    let proto = "compiler/proto/onnx.proto3";
    println!("cargo:rerun-if-changed={proto}");
    let descriptors = protox::compile([proto], ["compiler/proto"]).expect("onnx.proto3 must parse");
    prost_build::Config::new()
        .compile_fds(descriptors)
        .expect("prost-build must generate the ONNX types");
}
