//! The per-layer quantization error report, in the manner of NNTool's `qerror`: for every layer
//! output, SQNR (dB) and cosine similarity of the dequantized integer result against the float
//! interpreter, accumulated over a sample set.

use std::collections::HashMap;

use rayon::prelude::*;
use serde::Serialize;

use super::calibrate::Sample;
use super::interp;
use super::qgraph::QGraph;
use crate::error::Result;
use crate::ir::Graph;

/// Error of one tensor over a sample set.
#[derive(Clone, Debug, Default, Serialize)]
pub struct TensorError {
    /// layer (node) name
    pub layer: String,
    /// operator
    pub op: String,
    /// tensor name
    pub tensor: String,
    /// code type
    pub qtype: String,
    /// scale
    pub scale: f64,
    /// signal-to-quantization-noise ratio in dB (float signal power over error power, both
    /// summed over the samples: the samples with the most signal weigh most)
    pub sqnr_db: f64,
    /// the mean over the samples of each sample's SQNR in dB (each within +-100 dB), the figure
    /// `nfc verify` reports: every sample weighs the same
    pub mean_sample_sqnr_db: f64,
    /// cosine similarity of the float and the dequantized tensors
    pub cosine: f64,
    /// SQNR (dB) of this layer alone: fed the float inputs quantized at their scales, so it
    /// measures what the layer adds, not what it inherits
    pub isolated_sqnr_db: f64,
    /// the power sums behind `sqnr_db` and `cosine` (to pool several tensors)
    #[serde(skip)]
    pub sums: ErrorAcc,
}

/// The error of a graph's outputs over a sample set: every output's row, in output order, and
/// all of them pooled (their signal and error powers summed), so that no figure stands for one
/// output alone.
pub struct OutputErrors<'a> {
    /// each output's row
    pub outputs: Vec<&'a TensorError>,
    /// SQNR (dB) of all outputs pooled
    pub pooled_db: f64,
    /// cosine of all outputs pooled
    pub pooled_cosine: f64,
}

/// The outputs' rows of `rows` (from [`layer_errors`]) and their pooled figures; None if an
/// output has no row (a graph input passed through).
pub fn output_errors<'a>(q: &QGraph, rows: &'a [TensorError]) -> Option<OutputErrors<'a>> {
    let outputs = q
        .outputs
        .iter()
        .map(|&o| rows.iter().find(|r| r.tensor == q.tensors[o].name))
        .collect::<Option<Vec<_>>>()?;
    let mut pooled = ErrorAcc::default();
    for r in &outputs {
        pooled.merge(&r.sums);
    }
    Some(OutputErrors {
        outputs,
        pooled_db: pooled.sqnr(),
        pooled_cosine: pooled.cosine(),
    })
}

impl OutputErrors<'_> {
    /// One line for a set of samples: with one output its SQNR (pooled over the samples, and
    /// the mean of the samples' own); with several, all outputs pooled, then each output's SQNR
    /// and cosine.
    pub fn line(&self, set: &str) -> String {
        match self.outputs.as_slice() {
            [r] => format!(
                "{:.2} dB on the {set} set (mean per sample {:.2} dB)",
                r.sqnr_db, r.mean_sample_sqnr_db
            ),
            rows => {
                let each: Vec<String> = rows
                    .iter()
                    .map(|r| {
                        format!(
                            "'{}' {:.2} dB (cosine {:.4})",
                            r.tensor, r.sqnr_db, r.cosine
                        )
                    })
                    .collect();
                format!(
                    "{:.2} dB over all {} outputs on the {set} set (cosine {:.4}); per output {}",
                    self.pooled_db,
                    rows.len(),
                    self.pooled_cosine,
                    each.join(", ")
                )
            }
        }
    }
}

/// Running sums for the SQNR and cosine of test values against reference values.
#[derive(Default, Clone, Copy, Debug)]
pub struct ErrorAcc {
    signal: f64,
    noise: f64,
    dot: f64,
    qq: f64,
}

impl ErrorAcc {
    /// Adds reference values `f` and the matching test values `d`.
    pub fn add(&mut self, f: &[f32], d: &[f32]) {
        for (&a, &b) in f.iter().zip(d) {
            let (a, b) = (a as f64, b as f64);
            self.signal += a * a;
            self.noise += (a - b) * (a - b);
            self.dot += a * b;
            self.qq += b * b;
        }
    }

    /// Adds the sums of `other` (in a fixed order, the totals do not depend on how the samples
    /// were split between threads).
    pub fn merge(&mut self, other: &ErrorAcc) {
        self.signal += other.signal;
        self.noise += other.noise;
        self.dot += other.dot;
        self.qq += other.qq;
    }

    /// Signal (reference power) over noise (error power) in dB; infinite when exact.
    pub fn sqnr(&self) -> f64 {
        if self.noise == 0.0 {
            f64::INFINITY
        } else {
            10.0 * (self.signal / self.noise).log10()
        }
    }

    /// Cosine similarity of the reference and the test values.
    pub fn cosine(&self) -> f64 {
        let d = (self.signal * self.qq).sqrt();
        if d == 0.0 { 1.0 } else { self.dot / d }
    }
}

/// Samples whose per-tensor sums [`layer_errors`] holds at once (the sums are still added in
/// sample order, so the figures do not depend on it or on the thread count).
const SAMPLES_PER_ROUND: usize = 64;

/// SQNR and cosine of every layer output (in layer order) over `samples`.
pub fn layer_errors(g: &Graph, q: &QGraph, samples: &[Sample]) -> Result<Vec<TensorError>> {
    let by_name = float_values(g, q);
    // one sample per task; the per-sample sums are added in sample order, a round of samples
    // at a time (so memory does not grow with the number of samples)
    let bar = crate::progress::stage("error report", samples.len());
    let mut acc = vec![ErrorAcc::default(); q.tensors.len()];
    let mut isolated = vec![ErrorAcc::default(); q.tensors.len()];
    let mut per_sample_db = vec![0f64; q.tensors.len()];
    for round in samples.chunks(SAMPLES_PER_ROUND) {
        let partials = round
            .par_iter()
            .map(|s| {
                let e = sample_errors(g, q, &by_name, s);
                bar.step();
                e
            })
            .collect::<Result<Vec<_>>>()?;
        for (a, i) in &partials {
            for ((x, y), db) in acc.iter_mut().zip(a).zip(per_sample_db.iter_mut()) {
                x.merge(y);
                *db += y.sqnr().clamp(-100.0, 100.0);
            }
            for (x, y) in isolated.iter_mut().zip(i) {
                x.merge(y);
            }
        }
    }
    drop(bar);
    Ok(q.layers
        .iter()
        .map(|l| {
            let t = &q.tensors[l.output];
            let a = acc[l.output];
            TensorError {
                layer: l.name.clone(),
                op: l.op.name().to_string(),
                tensor: t.name.clone(),
                qtype: format!("{:?}", t.qtype).to_lowercase(),
                scale: t.scale,
                sqnr_db: a.sqnr(),
                mean_sample_sqnr_db: per_sample_db[l.output] / samples.len().max(1) as f64,
                cosine: a.cosine(),
                isolated_sqnr_db: isolated[l.output].sqnr(),
                sums: a,
            }
        })
        .collect())
}

/// The float value each quantized tensor is compared with, by tensor id: the float graph's value
/// of the same name, and for a copy the quantizer added (`ops::alias::insert_copies`: no float
/// value, a clamp of one tensor) the value it copies.
fn float_values(g: &Graph, q: &QGraph) -> Vec<Option<usize>> {
    let by_name: HashMap<&str, usize> = g
        .values
        .iter()
        .enumerate()
        .map(|(i, v)| (v.name.as_str(), i))
        .collect();
    let mut ids: Vec<Option<usize>> = q
        .tensors
        .iter()
        .map(|t| by_name.get(t.name.as_str()).copied())
        .collect();
    for l in &q.layers {
        if ids[l.output].is_none() && matches!(l.op, crate::quant::QOp::Clamp { .. }) {
            ids[l.output] = ids[l.inputs[0]];
        }
    }
    ids
}

/// One sample's error sums per tensor: the network up to each tensor, and each layer alone.
fn sample_errors(
    g: &Graph,
    q: &QGraph,
    by_name: &[Option<usize>],
    s: &Sample,
) -> Result<(Vec<ErrorAcc>, Vec<ErrorAcc>)> {
    let mut acc = vec![ErrorAcc::default(); q.tensors.len()];
    let mut isolated = vec![ErrorAcc::default(); q.tensors.len()];
    let mut float: HashMap<usize, Vec<f32>> = HashMap::new();
    let inputs = s.inputs()?;
    for (&id, t) in g.inputs.iter().zip(inputs.iter()) {
        float.insert(id.0, t.to_f32_vec());
    }
    crate::interp::run_observed(g, &inputs, |id, t| {
        float.insert(id.0, t.to_f32_vec());
    })?;
    let float_of = |tid: usize| by_name[tid].and_then(|v| float.get(&v));
    for l in &q.layers {
        let ins: Option<Vec<Vec<i32>>> = l
            .inputs
            .iter()
            .map(|&i| {
                let t = &q.tensors[i];
                t.data.clone().or_else(|| float_of(i).map(|f| t.codes(f)))
            })
            .collect();
        if let (Some(ins), Some(f)) = (ins, float_of(l.output)) {
            let y = interp::eval_layer(q, l, &ins)?;
            isolated[l.output].add(f, &interp::dequantize(q, l.output, &y).to_f32_vec());
        }
    }
    let codes = inputs
        .iter()
        .enumerate()
        .map(|(k, t)| interp::quantize_input(q, k, t))
        .collect::<Result<Vec<_>>>()?;
    interp::run_codes(q, codes, |tid, c| {
        if let Some(f) = float_of(tid) {
            acc[tid].add(f, &interp::dequantize(q, tid, c).to_f32_vec());
        }
    })?;
    Ok((acc, isolated))
}

/// SQNR (dB) of the graph's first output over `samples`.
pub fn output_sqnr(g: &Graph, q: &QGraph, samples: &[Sample]) -> Result<f64> {
    let partials = samples
        .par_iter()
        .map(|s| -> Result<ErrorAcc> {
            let inputs = s.inputs()?;
            let f = crate::interp::run(g, &inputs)?;
            let c = interp::run(q, &inputs)?;
            let mut acc = ErrorAcc::default();
            acc.add(
                &f[0].to_f32_vec(),
                &interp::dequantize(q, q.outputs[0], &c[0]).to_f32_vec(),
            );
            Ok(acc)
        })
        .collect::<Result<Vec<_>>>()?;
    let mut acc = ErrorAcc::default();
    for p in &partials {
        acc.merge(p);
    }
    Ok(acc.sqnr())
}

/// The error table as text; the `worst` lowest-SQNR layers are marked.
pub fn to_text(title: &str, rows: &[TensorError], worst: usize) -> String {
    let mut order: Vec<usize> = (0..rows.len()).collect();
    order.sort_by(|&a, &b| rows[a].sqnr_db.total_cmp(&rows[b].sqnr_db));
    let marked: Vec<usize> = order.into_iter().take(worst).collect();
    let w = rows.iter().map(|r| r.layer.len()).max().unwrap_or(5).max(5);
    let mut s = format!(
        "{title}\n(SQNR: the network up to this layer; alone: this layer fed exact inputs)\n{:>3}  {:<w$}  {:<14} {:<4} {:>12} {:>9} {:>9} {:>9}\n",
        "#", "layer", "op", "type", "scale", "SQNR dB", "alone dB", "cosine"
    );
    for (i, r) in rows.iter().enumerate() {
        s.push_str(&format!(
            "{:>3}  {:<w$}  {:<14} {:<4} {:>12.4e} {:>9.2} {:>9.2} {:>9.6}{}\n",
            i,
            r.layer,
            r.op,
            r.qtype,
            r.scale,
            r.sqnr_db,
            r.isolated_sqnr_db,
            r.cosine,
            if marked.contains(&i) {
                "  << worst"
            } else {
                ""
            }
        ));
    }
    s
}
