//! Helpers shared by the benchmarks.
#![allow(dead_code)]

use std::path::PathBuf;

/// The crate root.
pub fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

/// `../shared` (or `$NFC_SHARED`); exits with a message when the trained model is not there.
pub fn shared() -> PathBuf {
    let shared = std::env::var_os("NFC_SHARED")
        .map(PathBuf::from)
        .unwrap_or_else(|| root().join("../shared"));
    if !shared.join("models/nanoflownet.onnx").is_file() {
        eprintln!(
            "no model at {}; set NFC_SHARED",
            shared.join("models/nanoflownet.onnx").display()
        );
        std::process::exit(2);
    }
    shared
}

/// The median of some timings.
pub fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

/// The baseline file `benches/NAME`: first rewritten with `current` when NFC_BENCH_WRITE_BASELINE
/// is set (static counts repeat run to run, so a baseline measured once is a file), then read.
pub fn baseline(name: &str, current: &serde_json::Value) -> serde_json::Value {
    let path = root().join("benches").join(name);
    if std::env::var_os("NFC_BENCH_WRITE_BASELINE").is_some() {
        std::fs::write(&path, serde_json::to_string_pretty(current).unwrap() + "\n").unwrap();
        println!("wrote {}", path.display());
    }
    serde_json::from_str(&std::fs::read_to_string(&path).expect("baseline file"))
        .expect("baseline JSON")
}
