//! The trained NanoFlowNet from ../shared: import, inspection and the float interpreter against
//! onnxruntime's outputs on all 16 real frame pairs.

mod common;

use nfc::io::{self, InputNorm};

#[test]
fn inspect_reports_the_papers_parameter_and_mac_counts() {
    let Some(shared) = common::shared() else {
        return;
    };
    let g = nfc::load_model(&shared.join("models/nanoflownet.onnx"), &Default::default())
        .expect("import");
    let ins = nfc::report::inspect::inspect(&g);
    assert_eq!(ins.total_params, 167_548);
    assert_eq!(ins.total_macs, 36_333_888);
    // and through the CLI, as JSON a program can parse
    let (code, out, err) = common::nfc(&[
        "inspect",
        shared.join("models/nanoflownet.onnx").to_str().unwrap(),
        "--json",
    ]);
    assert_eq!(code, 0, "{err}");
    let v: serde_json::Value = serde_json::from_str(&out).expect("json");
    assert_eq!(v["total_params"], 167_548);
    assert_eq!(v["total_macs"], 36_333_888);
}

/// nfc's float interpreter against onnxruntime's reference output on every shared pair.
///
/// The bound is 1e-5 of the output's largest magnitude. An absolute 1e-4 is below the f32
/// accumulation noise of this network (its activations reach ~100): onnxruntime itself, with graph
/// optimisations switched off, differs from its own reference by up to 3.6e-4 on pair 04.
#[test]
fn float_interpreter_matches_onnxruntime_on_all_pairs() {
    let Some(shared) = common::shared() else {
        return;
    };
    let g = nfc::load_model(&shared.join("models/nanoflownet.onnx"), &Default::default())
        .expect("import");
    let norm = InputNorm {
        mean: 128.0,
        scale: 128.0,
    };
    let mut worst = 0f32;
    let pairs = common::pairs(&shared);
    assert_eq!(pairs.len(), 16);
    for pair in &pairs {
        let inputs: Vec<_> = ["frame0", "frame1"]
            .iter()
            .map(|n| {
                io::read_input(&pair.join(format!("{n}.pgm")), &[1, 1, 112, 160], norm)
                    .expect("frame")
            })
            .collect();
        let out = nfc::interp::run(&g, &inputs).expect("run");
        let reference = io::npy::read(&pair.join("flow_ref.npy")).expect("ref");
        assert_eq!(out[0].shape, reference.shape);
        let (a, b) = (out[0].as_f32().unwrap(), reference.as_f32().unwrap());
        let max_ref = b.iter().fold(0f32, |m, v| m.max(v.abs()));
        let err = a
            .iter()
            .zip(b)
            .map(|(x, y)| (x - y).abs())
            .fold(0f32, f32::max);
        let rel = err / max_ref;
        eprintln!(
            "{}: max |nfc - ort| = {err:.2e}, max |ref| = {max_ref:.1}, relative {rel:.1e}",
            pair.display()
        );
        assert!(
            rel <= 1e-5,
            "{}: error {err} is {rel:.1e} of the output range",
            pair.display()
        );
        worst = worst.max(rel);
    }
    eprintln!("worst relative error over 16 pairs: {worst:.1e}");
}

#[test]
fn nfc_run_writes_the_flow_for_a_pair() {
    let Some(shared) = common::shared() else {
        return;
    };
    let dir = common::temp_dir("run");
    let pair = &common::pairs(&shared)[0];
    let out = dir.join("out.npy");
    let (code, _, err) = common::nfc(&[
        "run",
        shared.join("models/nanoflownet.onnx").to_str().unwrap(),
        "--input",
        &format!("frame0={}", pair.join("frame0.pgm").display()),
        "--input",
        &format!("frame1={}", pair.join("frame1.pgm").display()),
        "--input-norm",
        "128,128",
        "-o",
        out.to_str().unwrap(),
    ]);
    assert_eq!(code, 0, "{err}");
    let a = io::npy::read(&out).unwrap();
    let b = io::npy::read(&pair.join("flow_ref.npy")).unwrap();
    assert_eq!(a.shape, vec![1, 2, 28, 40]);
    let err = a
        .to_f32_vec()
        .iter()
        .zip(b.to_f32_vec())
        .map(|(x, y)| (x - y).abs())
        .fold(0f32, f32::max);
    assert!(err < 1e-3, "{err}");
}
