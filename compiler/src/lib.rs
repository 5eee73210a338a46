//! nfc: an open model compiler for the GAP8 microcontroller.
//!
//! ```text
//!  model.onnx ──onnx::import_bytes──┐
//!  model.tflite ─tflite::import_bytes┴▶ Graph (f32, NCHW, static shapes, constants folded)
//!                               │ passes::canonicalize (Pad/BN/activation folding, reshapes, global pools,
//!                               │   FC heads as Conv, written-out activations, channel gathers)
//!                               ▼
//!                        canonical Graph ──interp::run──▶ f32 outputs (the quantizer's reference)
//!                               │
//!                               │ quant::equalize (per-channel scales moved into the weights;
//!                               │   same outputs) then quant (calibrate, or the model's own
//!                               │   ranges; int8/u8/int16)
//!                               ▼
//!                           QGraph ──(integer interpreter: the golden model)
//!                               │ ops::classify (one Family per layer) ─ verify: QGraph::validate
//!                               │ plan (L1/L2/L3 tiling, fusion, cost model v2)
//!                               │ schedule (steps in prefetch order, a wait token per engine)
//!                               │   ─ verify: schedule replay, race check; simulate: cycles_sim
//!                               ▼
//!                   Plan + Schedule ──emit──▶ build/ (C kernels, step table, weight image,
//!                               │                      runtime-c, Makefiles, reports)
//!                               │                         ├─host cc─▶ host/run ══bit-exact══ integer interpreter
//!                               │                         ├─host cc─▶ host/run-async (adversarial DMA) ══bit-exact══ (same)
//!                               │                         ├─host cc─▶ host/run-threads (8 cores at once, TSan) ══bit-exact══ (same)
//!                               │                         ├─rv32 gcc─▶ rv32/run on qemu ══bit-exact══ (same)
//!                               │                         │               └─ instructions per layer ─▶ report
//!                               │                         └─rv32 gcc─▶ gap8-bare/nfc.elf on gap8-sim (the GAP8
//!                               │                                         cluster, cycle level) ══bit-exact══ (same)
//!                               │                                         └─ cycles per layer ─▶ report
//!                               └─(nfc verify compares them on every sample)
//! ```
//!
//! Module map: [`onnx`] reads ONNX models (prost types generated at build time; QDQ pairs become
//! the model's ranges), [`tflite`] reads TFLite models (a checked flatbuffer reader; NHWC to NCHW),
//! [`ir`] is the graph with its operators and shape inference, [`passes`] rewrites it into
//! canonical form, [`interp`] runs it in f32, [`quant`] calibrates and quantizes it and holds the
//! integer interpreter, [`ops`] classifies every quantized layer into its operator family and
//! holds each family's rules, [`pipeline`] runs the stages from quantization to the C with their
//! verifiers, [`target`] describes GAP8 and its cost model, [`plan`] tiles and places every layer
//! and builds the schedule, [`emit`] prints the C and the weight image, [`io`] reads and writes
//! tensors and images, [`report`] describes graphs, plans, accuracy, the rv32 instruction
//! counts and the GAP8 cluster simulator's cycles (the simulator is the `gap8-sim` crate in
//! `sim/`), [`progress`] reports the long stages, and [`cli`] is the `nfc` command line. See
//! `ARCHITECTURE.md` for the invariants.

// Kernels index several parallel arrays with one loop variable; iterator chains would hide that.
#![allow(clippy::needless_range_loop)]

pub mod cli;
pub mod emit;
pub mod error;
pub mod interp;
pub mod io;
pub mod ir;
pub mod onnx;
pub mod ops;
pub mod passes;
pub mod pipeline;
pub mod plan;
pub mod progress;
pub mod quant;
pub mod report;
pub mod target;
pub mod tflite;

pub use error::{Error, Result};

/// Imports a model file, ONNX or TFLite (told apart by content, not by the file name), into the
/// IR as the model defines it, with `--input-names` applied.
pub fn import_model(path: &std::path::Path, opts: &onnx::ImportOptions) -> Result<ir::Graph> {
    let bytes = std::fs::read(path).map_err(|e| Error::io(path, e))?;
    let file = path.display().to_string();
    let mut g = if tflite::is_tflite(&bytes) {
        tflite::import_bytes(&bytes, &file, opts)?
    } else {
        // external data files are named relative to the model's folder
        let dir = path.parent().unwrap_or(std::path::Path::new(""));
        onnx::import_bytes_in(&bytes, &file, opts, Some(dir))?
    };
    opts.rename_inputs(&mut g)?;
    Ok(g)
}

/// Imports a model and canonicalizes it: the front end every command starts with.
pub fn load_model(path: &std::path::Path, opts: &onnx::ImportOptions) -> Result<ir::Graph> {
    Ok(load_model_noting_layouts(path, opts)?.0)
}

/// [`load_model`], and one line per graph input or output whose shape the passes changed (a
/// channels-last export's NHWC input or output, which nfc takes and gives NCHW), for the
/// commands to tell the user.
pub fn load_model_noting_layouts(
    path: &std::path::Path,
    opts: &onnx::ImportOptions,
) -> Result<(ir::Graph, Vec<String>)> {
    let mut g = import_model(path, opts)?;
    let declared = |g: &ir::Graph, ids: &[ir::ValueId]| -> Vec<(String, Vec<usize>)> {
        ids.iter()
            .map(|&v| (g.value(v).name.clone(), g.value(v).shape.clone()))
            .collect()
    };
    let before = [declared(&g, &g.inputs), declared(&g, &g.outputs)];
    passes::canonicalize(&mut g)?;
    let after = [declared(&g, &g.inputs), declared(&g, &g.outputs)];
    let mut notes = Vec::new();
    for (kind, (was, now)) in ["input", "output"].iter().zip(before.iter().zip(&after)) {
        for ((name, old), (_, new)) in was.iter().zip(now) {
            if old != new {
                let layout = if new.len() == 4 {
                    "NCHW"
                } else {
                    "channels first"
                };
                notes.push(format!(
                    "{kind} '{name}' is {new:?} ({layout}), not the model's {old:?}: nfc takes and gives tensors channels first, 4-D ones NCHW (a channels-last model's Transposes are gone)"
                ));
            }
        }
    }
    Ok((g, notes))
}
