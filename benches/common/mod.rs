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
