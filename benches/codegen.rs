//! Host-build inference time of the generated C for the shared NanoFlowNet (deployment budgets),
//! against nfc's integer interpreter and onnxruntime's static int8 (QDQ) model of the same
//! network, all on one thread of this machine in the same run, on the same frame pair.
//!
//! `cargo bench --bench codegen` (needs ../shared or NFC_SHARED, and .venv for onnxruntime).

mod common;

use std::process::Command;
use std::time::Instant;

fn main() {
    let shared = common::shared();
    let root = std::path::PathBuf::from(env!("CARGO_MANIFEST_DIR"));
    let model = shared.join("models/nanoflownet.onnx");
    let pairs = shared.join("data/pairs");
    let build = std::env::temp_dir().join(format!("nfc-bench-codegen-{}", std::process::id()));
    let nfc = env!("CARGO_BIN_EXE_nfc");
    let ok = Command::new(nfc)
        .args([
            "compile",
            model.to_str().unwrap(),
            "-o",
            build.to_str().unwrap(),
        ])
        .args([
            "--calib",
            pairs.to_str().unwrap(),
            "--input-norm",
            "128,128",
        ])
        .output()
        .expect("nfc compile");
    assert!(
        ok.status.success(),
        "{}",
        String::from_utf8_lossy(&ok.stderr)
    );
    nfc::cli::verify_make(&build, "host", "cc", "").expect("host build");
    let repeats = 30;
    let pair = pairs.join("00-astronaut");
    let c = Command::new(build.join("host/run"))
        .arg(&pair)
        .arg(build.join("out.npy"))
        .args(["--repeat", &repeats.to_string()])
        .output()
        .expect("host/run");
    let text = String::from_utf8_lossy(&c.stdout);
    let c_ms: f64 = text
        .split_whitespace()
        .next()
        .and_then(|v| v.parse().ok())
        .expect("host/run timing");
    let q = nfc::quant::QGraph::load(&build.join("model.nfc.json")).expect("model.nfc.json");
    let norm = q.input_norm.unwrap_or_default();
    let inputs: Vec<_> = q
        .inputs
        .iter()
        .map(|&i| {
            let name = &q.tensors[i].name;
            nfc::io::read_input(
                &nfc::io::sample_file(&pair, name).unwrap(),
                &q.tensors[i].shape,
                norm,
            )
            .unwrap()
        })
        .collect();
    let interp = common::median(
        (0..repeats / 3)
            .map(|_| {
                let t = Instant::now();
                std::hint::black_box(nfc::quant::interp::run(&q, &inputs).unwrap());
                t.elapsed().as_secs_f64()
            })
            .collect(),
    ) * 1e3;
    let python = root.join(".venv/bin/python");
    let ort = Command::new(&python)
        .arg(root.join("benches/ort_int8.py"))
        .arg(&model)
        .arg(&pairs)
        .arg(repeats.to_string())
        .output()
        .ok()
        .filter(|o| o.status.success())
        .and_then(|o| {
            String::from_utf8_lossy(&o.stdout)
                .trim()
                .parse::<f64>()
                .ok()
        })
        .map(|s| s * 1e3);
    println!(
        "NanoFlowNet inference on this machine, one thread (median of {repeats} runs where repeated):"
    );
    println!("  generated C, host build (-O2)   {c_ms:8.2} ms");
    println!(
        "  nfc integer interpreter         {interp:8.2} ms   C is {:.2}x faster",
        interp / c_ms
    );
    match ort {
        Some(o) => println!(
            "  onnxruntime int8 (QDQ, static)  {o:8.2} ms   C takes {:.2}x its time",
            c_ms / o
        ),
        None => println!("  onnxruntime int8: not measured (no .venv with onnxruntime)"),
    }
    let _ = std::fs::remove_dir_all(&build);
}
