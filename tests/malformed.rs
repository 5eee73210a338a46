//! Malformed and unsupported models: each gives exit code 2 and one line of error naming the file
//! (and node/op where there is one), never a panic, hang or unbounded allocation.

mod common;

use nfc::onnx::proto::{ModelProto, TensorProto};
use nfc::onnx::write::{Attr, ModelWriter};
use prost::Message;

/// A small valid model: x -> Conv -> Relu -> y.
fn valid() -> ModelWriter {
    let mut w = ModelWriter::new("tiny", 13, "test");
    w.input("x", &[1, 2, 4, 4]);
    w.init_f32("w", &[3, 2, 1, 1], &[0.5; 6]);
    w.node(
        "Conv",
        "conv",
        &["x", "w"],
        &["c"],
        &[("kernel_shape", Attr::Ints(vec![1, 1]))],
    );
    w.node("Relu", "relu", &["c"], &["y"], &[]);
    w.output("y", &[1, 3, 4, 4]);
    w
}

fn with_model(f: impl FnOnce(&mut ModelProto)) -> Vec<u8> {
    let mut m = valid().model();
    f(&mut m);
    m.encode_to_vec()
}

fn init_mut(m: &mut ModelProto) -> &mut TensorProto {
    &mut m.graph.as_mut().unwrap().initializer[0]
}

/// Runs `nfc inspect` on the bytes; asserts exit 2 and a one-line error containing `needles`.
fn rejects(label: &str, bytes: &[u8], needles: &[&str]) {
    let dir = common::temp_dir("malformed");
    let path = dir.join(format!("{label}.onnx"));
    std::fs::write(&path, bytes).unwrap();
    let (code, out, err) = common::nfc(&["inspect", path.to_str().unwrap()]);
    assert_eq!(code, 2, "{label}: exit {code}\nstdout {out}\nstderr {err}");
    let lines: Vec<&str> = err.lines().collect();
    assert_eq!(lines.len(), 1, "{label}: error is not one line: {err}");
    assert!(lines[0].starts_with("error: "), "{label}: {err}");
    assert!(
        err.contains(&format!("{label}.onnx")),
        "{label}: the error does not name the file: {err}"
    );
    for n in needles {
        assert!(err.contains(n), "{label}: error lacks '{n}': {err}");
    }
}

#[test]
fn the_valid_model_is_accepted() {
    let dir = common::temp_dir("valid");
    let path = dir.join("ok.onnx");
    std::fs::write(&path, valid().to_bytes()).unwrap();
    let (code, _, err) = common::nfc(&["inspect", path.to_str().unwrap()]);
    assert_eq!(code, 0, "{err}");
}

#[test]
fn structural_damage() {
    let good = valid().to_bytes();
    rejects("empty", &[], &["empty"]);
    rejects("truncated", &good[..good.len() / 2], &["malformed"]);
    let mut state = 0x1234_5678_u64;
    let random: Vec<u8> = (0..4096)
        .map(|_| {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            state as u8
        })
        .collect();
    rejects("random", &random, &["malformed"]);
    rejects("text", b"this is not a model\n", &["malformed"]);
    rejects(
        "no_graph",
        &ModelProto {
            opset_import: valid().model().opset_import,
            ..Default::default()
        }
        .encode_to_vec(),
        &["no graph"],
    );
    rejects(
        "old_opset",
        &with_model(|m| m.opset_import[0].version = 5),
        &["opset 5"],
    );
    rejects(
        "no_opset",
        &with_model(|m| m.opset_import.clear()),
        &["opset"],
    );
}

#[test]
fn bad_tensors() {
    rejects(
        "huge_dims",
        &with_model(|m| init_mut(m).dims = vec![1 << 20, 1 << 20, 1 << 20]),
        &["'w'", "limit"],
    );
    rejects(
        "negative_dims",
        &with_model(|m| init_mut(m).dims = vec![3, -2, 1, 1]),
        &["negative"],
    );
    rejects(
        "raw_data_length",
        &with_model(|m| init_mut(m).raw_data.truncate(10)),
        &["raw_data"],
    );
    rejects(
        "external_data",
        &with_model(|m| init_mut(m).data_location = 1),
        &["external"],
    );
    rejects(
        "bad_dtype",
        &with_model(|m| init_mut(m).data_type = 8),
        &["data type"],
    );
    rejects(
        "huge_input",
        &with_model(|m| {
            let g = m.graph.as_mut().unwrap();
            let mut big = ModelWriter::new("b", 13, "t");
            big.input("x", &[1, 1 << 20, 1 << 20, 1 << 20]);
            g.input = big.model().graph.unwrap().input;
        }),
        &["too large"],
    );
}

#[test]
fn bad_graphs() {
    rejects(
        "cyclic",
        &with_model(|m| {
            let g = m.graph.as_mut().unwrap();
            g.node[0].input[0] = "y".into(); // conv reads relu's output, relu reads conv's
        }),
        &["cycle"],
    );
    rejects(
        "missing_input",
        &with_model(|m| m.graph.as_mut().unwrap().node[1].input[0] = "nope".into()),
        &["'nope'", "relu"],
    );
    rejects(
        "missing_output",
        &with_model(|m| m.graph.as_mut().unwrap().output[0].name = "gone".into()),
        &["'gone'"],
    );
    rejects(
        "duplicate_name",
        &with_model(|m| m.graph.as_mut().unwrap().node[1].output[0] = "c".into()),
        &["'c'", "twice"],
    );
    rejects(
        "wrong_weights",
        &with_model(|m| init_mut(m).dims = vec![3, 1, 2, 1]),
        &["conv", "Conv"],
    );
    rejects(
        "unsupported_op",
        &with_model(|m| m.graph.as_mut().unwrap().node[1].op_type = "LSTM".into()),
        &["relu", "LSTM", "opset 13", "supported operators", "Conv"],
    );
    rejects(
        "custom_domain",
        &with_model(|m| m.graph.as_mut().unwrap().node[1].domain = "com.example".into()),
        &["com.example"],
    );
    rejects(
        "bad_attribute_type",
        &with_model(|m| {
            let a = &mut m.graph.as_mut().unwrap().node[0].attribute[0];
            a.r#type = 1; // FLOAT instead of INTS
        }),
        &["kernel_shape"],
    );
}

#[test]
fn dynamic_dims_need_input_shape() {
    let mut m = valid().model();
    let input = &mut m.graph.as_mut().unwrap().input[0];
    if let Some(nfc::onnx::proto::type_proto::Value::TensorType(t)) =
        input.r#type.as_mut().and_then(|t| t.value.as_mut())
    {
        t.shape.as_mut().unwrap().dim[0].value =
            Some(nfc::onnx::proto::tensor_shape_proto::dimension::Value::DimParam("batch".into()));
    }
    let bytes = m.encode_to_vec();
    // the hint is the model's own shape with the batch pinned, not a fixed example
    rejects(
        "dynamic",
        &bytes,
        &["'x'", "batch", "--input-shape x=1x2x4x4"],
    );
    let dir = common::temp_dir("dynamic-ok");
    let path = dir.join("dyn.onnx");
    std::fs::write(&path, &bytes).unwrap();
    let (code, out, err) = common::nfc(&[
        "inspect",
        path.to_str().unwrap(),
        "--input-shape",
        "x=1x2x4x4",
    ]);
    assert_eq!(code, 0, "{err}");
    assert!(out.contains("1x3x4x4"), "{out}");
    let (code, _, err) = common::nfc(&[
        "inspect",
        path.to_str().unwrap(),
        "--input-shape",
        "nothere=1x2",
    ]);
    assert_eq!(code, 2);
    assert!(err.contains("nothere"), "{err}");
    // a build made with --input-shape verifies with its accuracy figures: verify imports the
    // float model as the build did
    let samples = dir.join("samples");
    for k in 0..2 {
        let sample = samples.join(format!("s{k}"));
        std::fs::create_dir_all(&sample).unwrap();
        let data = (0..32)
            .map(|i| ((i * 7 + k * 3) % 11) as f32 / 11.0 - 0.4)
            .collect();
        nfc::io::npy::write_f32(
            &sample.join("x.npy"),
            &nfc::ir::Tensor::f32(vec![1, 2, 4, 4], data),
        )
        .unwrap();
    }
    let build = dir.join("build");
    let (code, _, err) = common::nfc(&[
        "compile",
        path.to_str().unwrap(),
        "--input-shape",
        "x=1x2x4x4",
        "--calib",
        samples.to_str().unwrap(),
        "-o",
        build.to_str().unwrap(),
    ]);
    assert_eq!(code, 0, "{err}");
    let (code, out, err) = common::nfc(&[
        "verify",
        build.to_str().unwrap(),
        "--inputs",
        samples.to_str().unwrap(),
    ]);
    assert_eq!(code, 0, "{out}{err}");
    assert!(
        out.contains("mean SQNR") && !out.contains("no accuracy figures"),
        "{out}"
    );
}

#[test]
fn bad_run_inputs() {
    let dir = common::temp_dir("run-inputs");
    let model = dir.join("m.onnx");
    std::fs::write(&model, valid().to_bytes()).unwrap();
    let m = model.to_str().unwrap();
    let out = dir.join("o.npy");
    let o = out.to_str().unwrap();
    // missing input
    let (code, _, err) = common::nfc(&["run", m, "--input", "zzz=a.npy", "-o", o]);
    assert_eq!(code, 2);
    assert!(err.contains("'x'"), "{err}");
    // a file that does not exist
    let (code, _, err) = common::nfc(&["run", m, "--input", "x=/nonexistent/a.npy", "-o", o]);
    assert_eq!(code, 2);
    assert!(err.contains("/nonexistent/a.npy"), "{err}");
    // wrong shape
    let bad = dir.join("bad.npy");
    std::fs::write(
        &bad,
        nfc::io::npy::encode(&[3], nfc::io::npy::NpyType::F32, &[0; 12]),
    )
    .unwrap();
    let (code, _, err) = common::nfc(&[
        "run",
        m,
        "--input",
        &format!("x={}", bad.display()),
        "-o",
        o,
    ]);
    assert_eq!(code, 2);
    assert!(err.contains("shape"), "{err}");
    // a corrupt .npy
    std::fs::write(&bad, b"\x93NUMPY\x01\x00\xff\xff{").unwrap();
    let (code, _, err) = common::nfc(&[
        "run",
        m,
        "--input",
        &format!("x={}", bad.display()),
        "-o",
        o,
    ]);
    assert_eq!(code, 2, "{err}");
    // an image for a non-image input
    let img = dir.join("i.pgm");
    std::fs::write(&img, b"P5\n4 4\n255\n0123456789abcdef").unwrap();
    let (code, _, err) = common::nfc(&[
        "run",
        m,
        "--input",
        &format!("x={}", img.display()),
        "-o",
        o,
    ]);
    assert_eq!(code, 2);
    assert!(err.contains("[1, 1, H, W]"), "{err}");
    // and a good run
    let good = dir.join("x.npy");
    let data: Vec<u8> = (0..32).flat_map(|i| (i as f32).to_le_bytes()).collect();
    std::fs::write(
        &good,
        nfc::io::npy::encode(&[1, 2, 4, 4], nfc::io::npy::NpyType::F32, &data),
    )
    .unwrap();
    let (code, _, err) = common::nfc(&[
        "run",
        m,
        "--input",
        &format!("x={}", good.display()),
        "-o",
        o,
    ]);
    assert_eq!(code, 0, "{err}");
    let y = nfc::io::npy::read(&out).unwrap();
    assert_eq!(y.shape, vec![1, 3, 4, 4]);
    assert_eq!(y.to_f32_vec()[0], 0.5 * (0.0 + 16.0));
}

/// A reader that closes the pipe early (`nfc inspect M | head -1`) ends nfc quietly, as it
/// ends other Unix tools: no panic in a later print (Rust ignores SIGPIPE; every print after
/// the close panicked with "failed printing to stdout").
#[test]
fn a_closed_pipe_ends_nfc_without_a_panic() {
    use std::io::Read;
    use std::process::{Command, Stdio};
    let model = common::root().join("examples/nanoflownet-s.onnx");
    let mut child = Command::new(env!("CARGO_BIN_EXE_nfc"))
        .args(["inspect", "--json"])
        .arg(&model)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("run nfc");
    // the read end closes before nfc has read the model
    drop(child.stdout.take());
    let mut err = String::new();
    child
        .stderr
        .take()
        .unwrap()
        .read_to_string(&mut err)
        .unwrap();
    let status = child.wait().unwrap();
    assert!(!err.contains("panicked"), "{status}: {err}");
}
