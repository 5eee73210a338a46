//! Fuzzes the ONNX importer and the canonicalizing passes: any byte string must give a graph or an
//! error, never a panic, hang or unbounded allocation. Graphs that import are also run through
//! the float interpreter on zero inputs when they are small.
#![no_main]

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    if let Ok(mut g) = nfc::onnx::import_bytes(data, "fuzz", &Default::default()) {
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
