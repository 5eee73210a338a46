//! Front-end benchmark: import + passes of the shared NanoFlowNet, and one float inference,
//! against onnxruntime (one thread) on the same machine in the same run.
//!
//! `cargo bench --bench frontend` (needs ../shared, or NFC_SHARED; onnxruntime from NFC_PYTHON or
//! .venv/bin/python for the comparison).

mod common;

use std::time::Instant;

fn main() {
    let root = common::root();
    let shared = common::shared();
    let model = shared.join("models/nanoflownet.onnx");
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
    let (load, infer) = (common::median(load), common::median(infer));
    println!(
        "nanoflownet import + passes     {:8.2} ms (median of {repeats})",
        load * 1e3
    );
    println!(
        "nanoflownet float inference    {:8.2} ms (median of {repeats}, 1 thread)",
        infer * 1e3
    );
    let py = std::env::var_os("NFC_PYTHON")
        .map(std::path::PathBuf::from)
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
