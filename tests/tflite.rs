//! TFLite import: one model per operator against TensorFlow Lite's own interpreter (before and
//! after the passes), the shared NanoFlowNet TFLite against the ONNX references on every pair, the
//! TFLite and ONNX files of NanoFlowNet compiling to the same build, and malformed files.

mod common;

use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use nfc::io::{self, InputNorm};

/// The per-operator cases written by `tests/tflite/cases.py` (once per test binary).
fn cases() -> Option<&'static PathBuf> {
    static DIR: OnceLock<Option<PathBuf>> = OnceLock::new();
    DIR.get_or_init(|| {
        let py = common::python()?;
        let dir = common::temp_dir("tflite-cases");
        let out = std::process::Command::new(py)
            .arg(common::root().join("tests/tflite/cases.py"))
            .arg(&dir)
            .output()
            .expect("python");
        assert!(
            out.status.success(),
            "cases.py: {}",
            String::from_utf8_lossy(&out.stderr)
        );
        Some(dir)
    })
    .as_ref()
}

fn case_dirs(root: &Path) -> Vec<PathBuf> {
    let mut v: Vec<PathBuf> = std::fs::read_dir(root)
        .unwrap()
        .map(|e| e.unwrap().path())
        .collect();
    v.sort();
    v
}

/// The largest difference relative to the reference's largest magnitude (at least 1).
fn relative_error(got: &nfc::ir::Tensor, want: &nfc::ir::Tensor) -> f32 {
    assert_eq!(got.shape, want.shape);
    let (a, b) = (got.as_f32().unwrap(), want.as_f32().unwrap());
    let scale = b.iter().fold(1f32, |m, v| m.max(v.abs()));
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y).abs() / scale)
        .fold(0f32, f32::max)
}

#[test]
fn every_operator_matches_tflite_before_and_after_the_passes() {
    let Some(root) = cases() else { return };
    let dirs = case_dirs(&root.join("cases"));
    assert!(dirs.len() >= 46, "{} cases", dirs.len());
    let mut seen = std::collections::BTreeSet::new();
    for dir in &dirs {
        let name = dir.file_name().unwrap().to_string_lossy().to_string();
        let bytes = std::fs::read(dir.join("model.tflite")).unwrap();
        let model = nfc::tflite::schema::Model::read(&bytes).unwrap();
        for c in &model.opcodes {
            if let nfc::tflite::schema::OpCode::Builtin { code, .. } = c {
                seen.insert(nfc::tflite::opcodes::BUILTIN_NAMES[*code as usize]);
            }
        }
        let mut g = nfc::tflite::import_bytes(&bytes, &name, &Default::default())
            .unwrap_or_else(|e| panic!("{name}: {e}"));
        let inputs: Vec<_> = (0..g.inputs.len())
            .map(|i| io::npy::read(&dir.join(format!("in{i}.npy"))).unwrap())
            .collect();
        let want: Vec<_> = (0..g.outputs.len())
            .map(|i| io::npy::read(&dir.join(format!("out{i}.npy"))).unwrap())
            .collect();
        let raw = nfc::interp::run(&g, &inputs).unwrap_or_else(|e| panic!("{name}: {e}"));
        nfc::passes::canonicalize(&mut g).unwrap();
        let canonical = nfc::interp::run(&g, &inputs).unwrap();
        for (i, want) in want.iter().enumerate() {
            let err = relative_error(&raw[i], want);
            assert!(
                err < 1e-5,
                "{name}: imported graph's output {i} differs by {err:e}"
            );
            let err = relative_error(&canonical[i], want);
            assert!(
                err < 1e-5,
                "{name}: canonical graph's output {i} differs by {err:e}"
            );
        }
    }
    // every operator the importer claims has a case (QUANTIZE only occurs in int8 models)
    for op in nfc::tflite::SUPPORTED_OPS {
        assert!(
            seen.contains(op) || *op == "QUANTIZE",
            "no TFLite case for {op}"
        );
    }
}

/// The TFLite NanoFlowNet's canonical graph computes exactly what the ONNX one does (the same f32
/// operations in the same order), so it meets onnxruntime's references as tests/shared_model.rs
/// holds the ONNX to them: within 1e-5 of the output's largest magnitude. (An absolute 1e-4 is
/// below the f32 noise of this network, whose activations reach ~100; onnxruntime itself differs
/// from its reference by up to 3.6e-4 without graph optimisations.)
#[test]
fn the_shared_tflite_computes_what_the_onnx_computes_on_every_pair() {
    let Some(shared) = common::shared() else {
        return;
    };
    let load = |f: &str| nfc::load_model(&shared.join("models").join(f), &Default::default());
    let (tfl, onnx) = (
        load("nanoflownet.tflite").unwrap(),
        load("nanoflownet.onnx").unwrap(),
    );
    let norm = InputNorm {
        mean: 128.0,
        scale: 128.0,
    };
    let (mut worst, mut worst_relative) = (0f32, 0f32);
    for pair in common::pairs(&shared) {
        let inputs: Vec<_> = ["frame0", "frame1"]
            .iter()
            .map(|n| io::read_input(&pair.join(format!("{n}.pgm")), &[1, 1, 112, 160], norm))
            .collect::<Result<_, _>>()
            .unwrap();
        let out = nfc::interp::run(&tfl, &inputs).unwrap();
        let same = nfc::interp::run(&onnx, &inputs).unwrap();
        assert!(
            out[0].as_f32() == same[0].as_f32(),
            "{}: the TFLite and ONNX graphs compute different values",
            pair.display()
        );
        let reference = io::npy::read(&pair.join("flow_ref.npy")).unwrap();
        let (a, b) = (out[0].as_f32().unwrap(), reference.as_f32().unwrap());
        let err = a
            .iter()
            .zip(b)
            .map(|(x, y)| (x - y).abs())
            .fold(0f32, f32::max);
        worst = worst.max(err);
        worst_relative = worst_relative.max(relative_error(&out[0], &reference));
    }
    eprintln!(
        "TFLite NanoFlowNet vs flow_ref.npy on 16 pairs: worst absolute {worst:e}, relative {worst_relative:e}"
    );
    assert!(
        worst_relative < 1e-5,
        "worst relative difference {worst_relative}"
    );
}

/// model.nfc.json without anything that names a tensor or the source file.
fn without_names(path: &Path) -> serde_json::Value {
    fn strip(v: &mut serde_json::Value) {
        match v {
            serde_json::Value::Object(m) => {
                m.remove("name");
                m.remove("source");
                m.values_mut().for_each(strip);
            }
            serde_json::Value::Array(a) => a.iter_mut().for_each(strip),
            _ => {}
        }
    }
    let mut v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap();
    strip(&mut v);
    v
}

#[test]
fn the_tflite_and_the_onnx_nanoflownet_compile_to_the_same_build() {
    let Some(shared) = common::shared() else {
        return;
    };
    let pairs = shared.join("data/pairs");
    let build = |model: &str| {
        let out = common::temp_dir(model);
        let (code, stdout, err) = common::nfc(&[
            "compile",
            shared.join("models").join(model).to_str().unwrap(),
            "--input-names",
            "frame0,frame1",
            "--calib",
            pairs.to_str().unwrap(),
            "--input-norm",
            "128,128",
            "-o",
            out.to_str().unwrap(),
        ]);
        assert_eq!(code, 0, "{model}: {stdout}{err}");
        out
    };
    let (tfl, onnx) = (build("nanoflownet.tflite"), build("nanoflownet.onnx"));
    for file in ["schedule.json", "nanoflownet_L3_Flash_Const.dat"] {
        assert!(
            std::fs::read(tfl.join(file)).unwrap() == std::fs::read(onnx.join(file)).unwrap(),
            "{file} differs between the TFLite and the ONNX build"
        );
    }
    assert_eq!(
        without_names(&tfl.join("model.nfc.json")),
        without_names(&onnx.join("model.nfc.json")),
        "the quantized graphs differ in more than names"
    );
}

/// `--input-shape` on a TFLite model gives the shape as the model declares it, NHWC: the
/// shared NanoFlowNet's inputs pinned at their own 1x112x160x1 import as 1x1x112x160.
#[test]
fn input_shape_is_given_as_the_tflite_model_declares_it() {
    let Some(shared) = common::shared() else {
        return;
    };
    let model = shared.join("models/nanoflownet.tflite");
    let (code, out, err) = common::nfc(&[
        "inspect",
        model.to_str().unwrap(),
        "--input-shape",
        "input_1=1x112x160x1",
        "--input-shape",
        "input_2=1x112x160x1",
    ]);
    assert_eq!(code, 0, "{err}");
    assert!(
        out.contains("inputs  input_1 1x1x112x160, input_2 1x1x112x160"),
        "{out}"
    );
}

#[test]
fn malformed_tflite_files_are_errors_not_panics() {
    let Some(shared) = common::shared() else {
        return;
    };
    let good = std::fs::read(shared.join("models/nanoflownet.tflite")).unwrap();
    let import = |bytes: &[u8]| nfc::tflite::import_bytes(bytes, "bad.tflite", &Default::default());
    // truncated at many points, including inside the header
    for cut in (0..good.len()).step_by(997).chain([0, 3, 7, 8, 9]) {
        let mut b = good[..cut].to_vec();
        if b.len() >= 8 {
            b[4..8].copy_from_slice(b"TFL3");
        }
        let e = import(&b).expect_err("a truncated file imported");
        assert!(e.to_string().starts_with("bad.tflite: "), "{e}");
    }
    // bytes flipped all over the flatbuffer's tables: any outcome but a panic or a hang
    let mut rng = 0x2545_f491_4f6c_dd1du64;
    for _ in 0..300 {
        let mut b = good.clone();
        for _ in 0..4 {
            rng ^= rng << 13;
            rng ^= rng >> 7;
            rng ^= rng << 17;
            // the tables sit after the weight buffers, at the end of the file
            let at = good.len() - 1 - (rng as usize % 40_000);
            b[at] ^= (rng >> 32) as u8 | 1;
        }
        let _ = import(&b);
    }
}

#[test]
fn an_unsupported_operator_is_named_with_its_index_and_exit_code_2() {
    let Some(root) = cases() else { return };
    let model = root.join("unsupported.tflite");
    let (code, _, err) = common::nfc(&["inspect", model.to_str().unwrap()]);
    assert_eq!(code, 2, "{err}");
    assert!(
        err.contains("operator 0")
            && err.contains("LOG_SOFTMAX")
            && err.contains("tflite")
            && err.contains("nfc imports these TFLite operators"),
        "{err}"
    );
    assert_eq!(err.lines().count(), 1, "{err}");
}

/// A STRIDED_SLICE form nfc does not take (a shrink-axis mask) is refused with the operator, its
/// index and what is refused, exit code 2.
#[test]
fn a_strided_slice_with_a_shrink_mask_is_refused_by_name() {
    let Some(root) = cases() else { return };
    let model = root.join("unsupported_strided_slice.tflite");
    let (code, _, err) = common::nfc(&["inspect", model.to_str().unwrap()]);
    assert_eq!(code, 2, "{err}");
    assert!(
        err.contains("STRIDED_SLICE") && err.contains("shrink-axis mask"),
        "{err}"
    );
    assert_eq!(err.lines().count(), 1, "{err}");
}

/// Random byte changes to every per-operator model (tables, options and data all small, so the
/// changes land in the flatbuffer's structure): each must import to a graph that survives the
/// passes and the float interpreter, or give an error; never a panic.
#[test]
fn corrupted_operator_models_never_panic() {
    let Some(root) = cases() else { return };
    let rounds: usize = std::env::var("NFC_TFLITE_MUTATIONS")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(150);
    let mut rng = 0x9e37_79b9_7f4a_7c15u64;
    let mut next = move || {
        rng ^= rng << 13;
        rng ^= rng >> 7;
        rng ^= rng << 17;
        rng
    };
    let (mut imported, mut total) = (0, 0);
    for dir in case_dirs(&root.join("cases")) {
        let good = std::fs::read(dir.join("model.tflite")).unwrap();
        for _ in 0..rounds {
            let mut b = good.clone();
            for _ in 0..1 + next() % 3 {
                let at = 8 + next() as usize % (b.len() - 8);
                b[at] = next() as u8;
            }
            let outcome = std::panic::catch_unwind(|| {
                let Ok(g) = nfc::tflite::import_bytes(&b, "mutant", &Default::default()) else {
                    return false;
                };
                common::canonicalize_and_run_small(g);
                true
            });
            let Ok(ok) = outcome else {
                let out = common::temp_dir("tflite-crash").join("crash.tflite");
                std::fs::write(&out, &b).unwrap();
                panic!(
                    "a corrupted {} panicked; saved as {}",
                    dir.display(),
                    out.display()
                );
            };
            imported += ok as usize;
            total += 1;
        }
    }
    eprintln!("{total} corrupted models: {imported} imported, the rest refused");
}
