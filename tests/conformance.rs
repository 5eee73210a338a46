//! Conformance of nfc's float interpreter against onnxruntime on models nfc did not write.
//!
//! `tests/conformance/gen_cases.py` builds ~170 small models with the Python `onnx` helper (every
//! supported operator, attribute variant, opset form and broadcasting case; random shapes and data
//! from fixed seeds) and records onnxruntime's outputs. Each is run here twice: as imported, and
//! after the canonicalizing passes, so the passes are checked to keep the output too.

mod common;

use std::process::Command;

/// |nfc - ort| <= ATOL + RTOL * |ort| elementwise.
const RTOL: f32 = 1e-4;
const ATOL: f32 = 1e-5;

fn close(x: f32, y: f32) -> bool {
    (x.is_nan() && y.is_nan()) || (x - y).abs() <= ATOL + RTOL * y.abs()
}

const TO_NCHW: [usize; 4] = [0, 3, 1, 2];
const TO_NHWC: [usize; 4] = [0, 2, 3, 1];

/// `x` transposed by `perm` when that gives `shape` and `x` does not have it already (an NHWC
/// tensor for an NCHW input, an NCHW output for an NHWC reference), else `x` itself.
fn relaid(x: &nfc::ir::Tensor, shape: &[usize], perm: [usize; 4]) -> nfc::ir::Tensor {
    let permuted = |s: &[usize]| perm.iter().map(|&a| s[a]).collect::<Vec<_>>();
    if x.shape.len() == 4 && x.shape != shape && permuted(&x.shape) == shape {
        nfc::interp::transpose(x, &perm, shape)
    } else {
        x.clone()
    }
}

#[test]
fn float_interpreter_matches_onnxruntime() {
    let Some(py) = common::python() else { return };
    let dir = common::temp_dir("conformance");
    let generated = Command::new(&py)
        .arg(common::root().join("tests/conformance/gen_cases.py"))
        .arg(&dir)
        .output()
        .expect("python");
    assert!(
        generated.status.success(),
        "gen_cases.py failed:\n{}",
        String::from_utf8_lossy(&generated.stderr)
    );
    let manifest: serde_json::Value =
        serde_json::from_slice(&std::fs::read(dir.join("manifest.json")).unwrap()).unwrap();
    let cases = manifest.as_array().unwrap();
    assert!(cases.len() > 150, "only {} cases", cases.len());
    let mut failures = Vec::new();
    for case in cases {
        let name = case["name"].as_str().unwrap();
        let bytes = std::fs::read(dir.join(format!("{name}.onnx"))).unwrap();
        let raw = match nfc::onnx::import_bytes(&bytes, name, &Default::default()) {
            Ok(g) => g,
            Err(e) => {
                failures.push(format!("{name}: import failed: {e}"));
                continue;
            }
        };
        let mut canonical = raw.clone();
        if let Err(e) = nfc::passes::canonicalize(&mut canonical) {
            failures.push(format!("{name}: passes failed: {e}"));
            continue;
        }
        let inputs: Vec<_> = (0..raw.inputs.len())
            .map(|k| nfc::io::npy::read(&dir.join(format!("{name}.in{k}.npy"))).unwrap())
            .collect();
        if name.starts_with("tf2onnx")
            && let Some(n) = canonical.nodes.iter().find(|n| n.op.name() == "Transpose")
        {
            failures.push(format!("{name}: Transpose '{}' left by the passes", n.name));
        }
        // a channels-last model's canonical graph takes its 4-D inputs NCHW (and gives NCHW
        // outputs, compared below once transposed back)
        let canonical_inputs: Vec<_> = inputs
            .iter()
            .zip(&canonical.inputs)
            .map(|(x, &v)| relaid(x, &canonical.value(v).shape, TO_NCHW))
            .collect();
        for (label, g, inputs) in [
            ("imported", &raw, &inputs),
            ("canonical", &canonical, &canonical_inputs),
        ] {
            let outs = match nfc::interp::run(g, inputs) {
                Ok(o) => o,
                Err(e) => {
                    failures.push(format!("{name} ({label}): run failed: {e}"));
                    continue;
                }
            };
            for (k, out) in outs.iter().enumerate() {
                let want = nfc::io::npy::read(&dir.join(format!("{name}.out{k}.npy"))).unwrap();
                let out = &relaid(out, &want.shape, TO_NHWC);
                if out.shape != want.shape {
                    failures.push(format!(
                        "{name} ({label}): output {k} shape {:?}, onnxruntime {:?}",
                        out.shape, want.shape
                    ));
                    continue;
                }
                let (a, b) = (out.to_f32_vec(), want.to_f32_vec());
                if let Some((i, (x, y))) = a
                    .iter()
                    .zip(&b)
                    .enumerate()
                    .find(|(_, (x, y))| !close(**x, **y))
                {
                    failures.push(format!(
                        "{name} ({label}): output {k}[{i}] = {x}, onnxruntime {y}"
                    ));
                }
            }
        }
    }
    assert!(
        failures.is_empty(),
        "{} of {} cases differ:\n{}",
        failures.len(),
        cases.len(),
        failures.join("\n")
    );
    eprintln!(
        "{} conformance cases match onnxruntime (imported and canonical)",
        cases.len()
    );
}
