//! Front-end benchmark: import + passes of the shared NanoFlowNet, and one float inference,
//! against onnxruntime (one thread) on the same machine in the same run.
//!
//! `cargo bench --bench frontend` (needs ../shared, or NFC_SHARED; onnxruntime from NFC_PYTHON or
//! .venv/bin/python for the comparison).

use std::path::PathBuf;
use std::time::Instant;

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

fn main() {
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR"));
    let shared = std::env::var_os("NFC_SHARED")
        .map(PathBuf::from)
        .unwrap_or_else(|| root.join("../shared"));
    let model = shared.join("models/nanoflownet.onnx");
    if !model.is_file() {
        eprintln!("no model at {}; set NFC_SHARED", model.display());
        std::process::exit(2);
    }
    let repeats = 21;
    let load: Vec<f64> = (0..repeats)
        .map(|_| {
            let t = Instant::now();
            let g = nfc::load_model(&model, &Default::default()).expect("load");
            std::hint::black_box(&g);
            t.elapsed().as_secs_f64()
        })
        .collect();
    let g = nfc::load_model(&model, &Default::default()).expect("load");
    let inputs: Vec<_> = g
        .inputs
        .iter()
        .map(|&i| nfc::ir::Tensor::zeros(g.value(i).shape.clone()))
        .collect();
    let infer: Vec<f64> = (0..repeats)
        .map(|_| {
            let t = Instant::now();
            std::hint::black_box(nfc::interp::run(&g, &inputs).expect("run"));
            t.elapsed().as_secs_f64()
        })
        .collect();
    let (load, infer) = (median(load), median(infer));
    println!(
        "nanoflownet import + passes     {:8.2} ms (median of {repeats})",
        load * 1e3
    );
    println!(
        "nanoflownet float inference    {:8.2} ms (median of {repeats}, 1 thread)",
        infer * 1e3
    );
    let py = std::env::var_os("NFC_PYTHON")
        .map(PathBuf::from)
        .unwrap_or_else(|| root.join(".venv/bin/python"));
    let ort = std::process::Command::new(&py)
        .arg(root.join("benches/ort_time.py"))
        .arg(&model)
        .arg(repeats.to_string())
        .output();
    match ort {
        Ok(o) if o.status.success() => {
            let t: f64 = String::from_utf8_lossy(&o.stdout)
                .trim()
                .parse()
                .unwrap_or(f64::NAN);
            println!(
                "onnxruntime float inference    {:8.2} ms (median of {repeats}, 1 thread)",
                t * 1e3
            );
            println!("nfc interpreter / onnxruntime  {:8.2}x", infer / t);
        }
        _ => println!(
            "onnxruntime not available at {} (run .ci/run or set NFC_PYTHON)",
            py.display()
        ),
    }
}
