//! Pre-quantized models: int8 TFLites (a small CNN and NanoFlowNet, written as TensorFlow's
//! converter lays them out) and a QDQ ONNX of NanoFlowNet (made by onnxruntime's
//! quantize_static) compile with no samples, from the models' own ranges, verify bit for bit, and
//! come within 1 dB of the SQNR of the runtimes' own int8 execution against the float model.

mod common;

use std::path::{Path, PathBuf};

const SANITIZE: &str = "-fsanitize=address,undefined -fno-sanitize-recover=all";

/// SQNR in dB of `got` against `want`.
fn sqnr(got: &nfc::ir::Tensor, want: &nfc::ir::Tensor) -> f64 {
    assert_eq!(got.shape, want.shape);
    let (a, b) = (got.as_f32().unwrap(), want.as_f32().unwrap());
    let signal: f64 = b.iter().map(|&y| (y as f64).powi(2)).sum();
    let noise: f64 = a
        .iter()
        .zip(b)
        .map(|(&x, &y)| (x as f64 - y as f64).powi(2))
        .sum();
    10.0 * (signal / noise).log10()
}

/// The build's output on one sample (`nfc run`, the integer interpreter), dequantized.
fn run_build(build: &Path, inputs: &[(&str, PathBuf)]) -> nfc::ir::Tensor {
    let out = common::temp_dir("run").join("y.npy");
    let mut args = vec!["run".to_string(), build.display().to_string()];
    for (name, file) in inputs {
        args.push("--input".into());
        args.push(format!("{name}={}", file.display()));
    }
    args.extend(["-o".into(), out.display().to_string()]);
    let args: Vec<&str> = args.iter().map(String::as_str).collect();
    let (code, stdout, err) = common::nfc(&args);
    assert_eq!(code, 0, "{stdout}{err}");
    nfc::io::npy::read(&out).unwrap()
}

/// `nfc verify` of a build on a folder of samples: every sample bit-exact, under the sanitizers.
fn verify_bit_exact(build: &Path, samples: &Path) {
    let (code, out, err) = common::nfc(&[
        "verify",
        build.to_str().unwrap(),
        "--inputs",
        samples.to_str().unwrap(),
        "--extra-cflags",
        SANITIZE,
    ]);
    assert_eq!(code, 0, "verify: {out}{err}");
    assert!(out.contains("bit-exact"), "{out}");
}

#[test]
fn an_int8_tflite_compiles_from_its_own_ranges_and_verifies_bit_exact() {
    let Some(py) = common::python() else { return };
    let dir = common::temp_dir("int8-tflite");
    let made = std::process::Command::new(py)
        .arg(common::root().join("tests/tflite/int8_case.py"))
        .arg(&dir)
        .output()
        .unwrap();
    assert!(
        made.status.success(),
        "int8_case.py: {}",
        String::from_utf8_lossy(&made.stderr)
    );
    let build = dir.join("build");
    let (code, out, err) = common::nfc(&[
        "compile",
        dir.join("model_int8.tflite").to_str().unwrap(),
        "-o",
        build.to_str().unwrap(),
    ]);
    assert_eq!(code, 0, "compile without samples: {out}{err}");
    assert!(out.contains("ranges from the model for 7 tensors"), "{out}");
    let report = std::fs::read_to_string(build.join("quant.txt")).unwrap();
    assert!(
        report.contains("calibration  the model's own ranges") && report.contains("zero point x"),
        "{report}"
    );
    verify_bit_exact(&build, &dir.join("inputs"));
    // nfc's integer output and TFLite's own int8 run, both against TFLite's float run
    let (mut nfc_db, mut tflite_db) = (0.0, 0.0);
    for k in 0..8 {
        let sample = dir.join(format!("inputs/{k:02}/x.npy"));
        let float = nfc::io::npy::read(&dir.join(format!("float/{k:02}.npy"))).unwrap();
        let int8 = nfc::io::npy::read(&dir.join(format!("int8/{k:02}.npy"))).unwrap();
        nfc_db += sqnr(&run_build(&build, &[("x", sample)]), &float) / 8.0;
        tflite_db += sqnr(&int8, &float) / 8.0;
    }
    eprintln!(
        "int8 TFLite CNN vs its float model: nfc {nfc_db:.2} dB, TFLite int8 {tflite_db:.2} dB"
    );
    assert!(
        nfc_db > tflite_db - 1.0,
        "nfc {nfc_db:.2} dB, TFLite {tflite_db:.2} dB"
    );
}

/// nfc's integer output of a NanoFlowNet build against the float model's references, mean SQNR
/// over the 16 shared pairs.
fn nanoflownet_sqnr(build: &Path, shared: &Path) -> f64 {
    let all = common::pairs(shared);
    let mut db = 0.0;
    for pair in &all {
        let y = run_build(
            build,
            &[
                ("frame0", pair.join("frame0.pgm")),
                ("frame1", pair.join("frame1.pgm")),
            ],
        );
        let reference = nfc::io::npy::read(&pair.join("flow_ref.npy")).unwrap();
        db += sqnr(&y, &reference) / all.len() as f64;
    }
    db
}

/// Makes a pre-quantized NanoFlowNet with `script` (arguments: the float model, the pairs, the
/// output; it prints its own runtime's mean SQNR), compiles it with no samples, verifies it
/// bit-exact, and holds nfc's mean SQNR against the float model to within 1 dB of the runtime's.
fn prequantized_nanoflownet(script: &str, float_model: &str, made_model: &str, runtime: &str) {
    let (Some(py), Some(shared)) = (common::python(), common::shared()) else {
        return;
    };
    let dir = common::temp_dir(made_model);
    let model = dir.join(made_model);
    let made = std::process::Command::new(py)
        .arg(common::root().join(script))
        .arg(shared.join("models").join(float_model))
        .arg(shared.join("data/pairs"))
        .arg(&model)
        .output()
        .unwrap();
    assert!(
        made.status.success(),
        "{script}: {}",
        String::from_utf8_lossy(&made.stderr)
    );
    let runtime_db: f64 = String::from_utf8_lossy(&made.stdout)
        .trim()
        .parse()
        .unwrap();
    let build = dir.join("build");
    // the TFLite names its inputs input_1, input_2 and the pairs have frame0, frame1 (the ONNX
    // already calls them so)
    let (code, out, err) = common::nfc(&[
        "compile",
        model.to_str().unwrap(),
        "--input-names",
        "frame0,frame1",
        "--input-norm",
        "128,128",
        "-o",
        build.to_str().unwrap(),
    ]);
    assert_eq!(code, 0, "compile without samples: {out}{err}");
    assert!(out.contains("ranges from the model for"), "{out}");
    verify_bit_exact(&build, &common::pairs(&shared)[0]);
    let nfc_db = nanoflownet_sqnr(&build, &shared);
    eprintln!(
        "{made_model} vs the float model (mean over 16 pairs): nfc {nfc_db:.2} dB, {runtime} {runtime_db:.2} dB"
    );
    assert!(
        nfc_db > runtime_db - 1.0,
        "nfc {nfc_db:.2} dB, {runtime} {runtime_db:.2} dB"
    );
}

#[test]
fn an_int8_tflite_nanoflownet_compiles_without_samples_within_1_db_of_tflite() {
    prequantized_nanoflownet(
        "tests/tflite/int8_nanoflownet.py",
        "nanoflownet.tflite",
        "nanoflownet_int8.tflite",
        "TensorFlow Lite",
    );
}

#[test]
fn a_qdq_nanoflownet_compiles_without_samples_within_1_db_of_onnxruntime() {
    prequantized_nanoflownet(
        "tests/qdq/make_qdq.py",
        "nanoflownet.onnx",
        "nanoflownet_qdq.onnx",
        "onnxruntime",
    );
}

#[test]
fn a_float_model_without_samples_is_told_to_give_them() {
    let Some(shared) = common::shared() else {
        return;
    };
    let out = common::temp_dir("no-calib");
    let (code, _, err) = common::nfc(&[
        "compile",
        shared.join("models/nanoflownet.tflite").to_str().unwrap(),
        "-o",
        out.to_str().unwrap(),
    ]);
    assert_eq!(code, 2, "{err}");
    assert!(
        err.contains("no calibration samples") && err.contains("--calib DIR"),
        "{err}"
    );
}
