//! Fuzzes the TFLite importer and the canonicalizing passes: any byte string (given the `TFL3`
//! identifier, so the fuzzer starts inside the flatbuffer reader) must give a graph or an error,
//! never a panic, hang or unbounded allocation. Small graphs that import also run in the float
//! interpreter on zero inputs. Seed the corpus with the per-operator models of tests/tflite/cases.py.
#![no_main]

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let mut bytes = data.to_vec();
    if bytes.len() >= 8 {
        bytes[4..8].copy_from_slice(b"TFL3");
    }
    if let Ok(mut g) = nfc::tflite::import_bytes(&bytes, "fuzz", &Default::default()) {
        if nfc::passes::canonicalize(&mut g).is_ok() {
            let small = g.inputs.iter().all(|&i| nfc::ir::numel(&g.value(i).shape) <= 1 << 12)
                && g.values.iter().all(|v| nfc::ir::numel(&v.shape) <= 1 << 16);
            if small {
                let inputs: Vec<_> = g.inputs.iter().map(|&i| nfc::ir::Tensor::zeros(g.value(i).shape.clone())).collect();
                let _ = nfc::interp::run(&g, &inputs);
            }
        }
    }
});
