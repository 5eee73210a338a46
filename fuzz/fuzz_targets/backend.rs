//! The back end's differential fuzzer: the fuzzer's bytes choose a seed, the seed a random small
//! CNN (`tests/fuzzgen`), and the whole `nfc compile` + `nfc verify --layers --async-check` must
//! give a bit-exact build or a user-facing rejection, never wrong C, an internal error or a
//! crash.
//! Needs a release nfc: `cargo build --release` in the crate root, or NFC_BIN=path/to/nfc.
#![no_main]

use libfuzzer_sys::fuzz_target;

#[path = "../../tests/fuzzgen/mod.rs"]
mod fuzzgen;

fuzz_target!(|data: &[u8]| {
    let mut bytes = [0u8; 8];
    for (i, b) in data.iter().take(8).enumerate() {
        bytes[i] = *b;
    }
    let seed = u64::from_le_bytes(bytes);
    let nfc = std::env::var_os("NFC_BIN")
        .map(std::path::PathBuf::from)
        .unwrap_or_else(|| concat!(env!("CARGO_MANIFEST_DIR"), "/../target/release/nfc").into());
    let dir = std::env::temp_dir().join(format!("nfc-fuzz-backend-{}", std::process::id()));
    let case = fuzzgen::generate(seed);
    let outcome = fuzzgen::check(&nfc, &case, &dir, seed);
    let _ = std::fs::remove_dir_all(&dir);
    if let fuzzgen::Outcome::Bug(what) = outcome {
        panic!("seed {seed} ({}): {what}", case.ops.join(" -> "));
    }
});
