//! Automatic mixed precision: which tensors to keep in int16.
//!
//! The error of 8-bit activations is spread over every layer of a deep network rather than
//! concentrated in a few, so promoting groups one at a time from int8 finds little. The search
//! goes the other way: start with every eligible tie group (tensors sharing one scale) in int16,
//! measure what demoting each group alone to 8 bits costs in output SQNR over the calibration
//! samples, then demote groups in order of least loss per byte saved while the output SQNR stays
//! at or above the target. A byte budget is a hard limit: groups keep being demoted in the same
//! order until the int16 tensors fit it. Groups feeding a table-driven activation (Sigmoid, ...)
//! and graph inputs stay 8-bit.

use std::collections::{BTreeMap, BTreeSet};

use super::calibrate::{ConvInputStats, Sample, Stats};
use super::quantize::{QuantOptions, quantize, tie_groups};
use super::{interp, qgraph::QGraph};
use crate::error::Result;
use crate::ir::{Graph, Op, Tensor, numel};

/// What the automatic mode decided, for the report.
#[derive(Clone, Debug, Default)]
pub struct Selection {
    /// the tensors promoted to int16
    pub int16: BTreeSet<String>,
    /// output SQNR over the calibration set with int8 only
    pub base_db: f64,
    /// output SQNR over the calibration set with the selection
    pub final_db: f64,
    /// extra bytes of activation memory the selection costs
    pub extra_bytes: usize,
    /// output SQNR over the calibration set with every eligible tensor in int16
    pub all_int16_db: f64,
    /// per group kept in int16: its tensors, the SQNR its demotion alone would cost (dB), bytes
    pub steps: Vec<(Vec<String>, f64, usize)>,
}

fn output_sqnr(q: &QGraph, samples: &[Sample], float: &[Tensor]) -> Result<f64> {
    let mut acc = super::report::ErrorAcc::default();
    for (s, f) in samples.iter().zip(float) {
        let c = interp::run(q, &s.inputs()?)?;
        let d = interp::dequantize(q, q.outputs[0], &c[0]);
        acc.add(&f.to_f32_vec(), &d.to_f32_vec());
    }
    Ok(acc.sqnr())
}

/// Chooses int16 tensors for `budget` extra bytes (None: no limit) aiming at `target_db`.
pub fn select_int16(
    g: &Graph,
    stats: &[Option<Stats>],
    conv_inputs: &BTreeMap<usize, ConvInputStats>,
    opts: &QuantOptions,
    samples: &[Sample],
    budget: Option<usize>,
    target_db: f64,
) -> Result<Selection> {
    let float: Vec<Tensor> = samples
        .iter()
        .map(|s| crate::interp::run(g, &s.inputs()?).map(|mut o| o.remove(0)))
        .collect::<Result<_>>()?;
    let measure = |int16: &BTreeSet<String>| -> Result<f64> {
        let o = QuantOptions {
            int16: int16.clone(),
            ..opts.clone()
        };
        let (q, _) = quantize(g, stats, conv_inputs, &o)?;
        output_sqnr(&q, samples, &float)
    };
    // tensors that must stay 8-bit: inputs of table lookups, graph inputs
    let mut pinned: BTreeSet<&str> = g.inputs.iter().map(|&i| g.value(i).name.as_str()).collect();
    for n in &g.nodes {
        if matches!(n.op, Op::Unary(ref u) if *u != crate::ir::Unary::Relu) {
            pinned.extend(n.inputs.iter().flatten().map(|&v| g.value(v).name.as_str()));
            pinned.extend(n.outputs.iter().map(|&v| g.value(v).name.as_str()));
        }
    }
    let size_of = |name: &str| {
        g.values
            .iter()
            .find(|v| v.name == name)
            .map_or(0, |v| numel(&v.shape))
    };
    let base = opts.int16.clone();
    let base_db = measure(&base)?;
    let groups: Vec<Vec<String>> = tie_groups(g)
        .into_iter()
        .filter(|grp| {
            !grp.iter()
                .any(|n| pinned.contains(n.as_str()) || base.contains(n))
        })
        .collect();
    let mut full = base.clone();
    full.extend(groups.iter().flatten().cloned());
    let all_int16_db = measure(&full)?;
    let bytes_of = |grp: &[String]| -> usize { grp.iter().map(|n| size_of(n)).sum() };
    // every group is measured twice: ranked, then demoted or kept
    let bar = crate::progress::stage("mixed precision", 2 * groups.len());
    let mut ranked = Vec::new();
    for grp in &groups {
        bar.step();
        let trial: BTreeSet<String> = full.iter().filter(|n| !grp.contains(n)).cloned().collect();
        let loss = (all_int16_db - measure(&trial)?).max(0.0);
        ranked.push((loss / bytes_of(grp).max(1) as f64, loss, grp.clone()));
    }
    // least loss per byte saved first; ties by name for determinism
    ranked.sort_by(|a, b| a.0.total_cmp(&b.0).then_with(|| a.2.cmp(&b.2)));
    let mut current = full;
    let mut current_db = all_int16_db;
    let mut extra: usize = groups.iter().map(|g| bytes_of(g)).sum();
    let mut kept = Vec::new();
    for (_, loss, grp) in ranked {
        bar.step();
        let over_budget = budget.is_some_and(|b| extra > b);
        let trial: BTreeSet<String> = current
            .iter()
            .filter(|n| !grp.contains(n))
            .cloned()
            .collect();
        let db = measure(&trial)?;
        if over_budget || db >= target_db {
            current = trial;
            current_db = db;
            extra -= bytes_of(&grp);
        } else {
            kept.push((grp.clone(), loss, bytes_of(&grp)));
        }
    }
    Ok(Selection {
        int16: current,
        base_db,
        final_db: current_db,
        all_int16_db,
        extra_bytes: extra,
        steps: kept,
    })
}
