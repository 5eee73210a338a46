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
//!
//! With a cycle budget ([`CyclePrices`]) the search goes up instead: a tight budget buys a few
//! groups, and which few is best measured where they will be. Each group is promoted alone from
//! the tensors as given and priced by the cycles it adds there (the estimate of the plan); groups
//! are then bought in order of most SQNR per cycle while the estimate fits the budget and the
//! SQNR rises. The pipeline plans the result and demotes the last bought while the plan is over.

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
    /// per group kept in int16, in the order it would be demoted next
    pub steps: Vec<Kept>,

    /// with a cycle budget: the estimates the choice was made with
    pub cycles: Option<SelectionCycles>,
}

/// A tie group the selection kept in int16.
#[derive(Clone, Debug)]
pub struct Kept {
    /// its tensors
    pub tensors: Vec<String>,
    /// output SQNR its int16 codes are worth (dB): what demoting it alone from every eligible
    /// group in int16 loses, or with a cycle budget what promoting it alone gains
    pub worth_db: f64,
    /// extra bytes of activation memory its int16 codes take
    pub bytes: usize,
    /// with a cycle budget: the estimated cycles its int16 codes add to the graph as given
    pub cycles: Option<f64>,
}

/// The cycle estimates of a selection made within a cycle budget.
#[derive(Clone, Debug, Default)]
pub struct SelectionCycles {
    /// the budget (cycles per inference, the plan's estimate)
    pub max: f64,
    /// the all-int8 graph's plan: its estimate and its compute bound
    pub int8: f64,
    /// the all-int8 graph's compute bound
    pub int8_compute_bound: f64,
    /// every eligible tensor in int16
    pub all_int16: f64,
    /// the selection, as [`CyclePrices::cycles`] estimates it
    pub estimated: f64,
    /// the selection as planned (set by the pipeline, which plans it and demotes further while
    /// the plan is over the budget)
    pub planned: f64,
}

/// Per-layer cycle estimates that price an int16 selection without planning it: each layer's
/// estimate in the plan of the graph quantized as given and in the plan with every eligible
/// tensor in int16. A selection pays the second wherever a layer's kernel runs at its int16 rate
/// (`ops::widening_tensors`: an int16 operand, or the int16 output of a kernel without MACs), the first
/// elsewhere.
#[derive(Clone, Debug, Default)]
pub struct CyclePrices {
    /// per layer: the names of the tensors whose int16 codes make it wide, its cycles as given,
    /// its cycles wide
    pub layers: Vec<(Vec<String>, f64, f64)>,
    /// the budget, cycles per inference
    pub max: f64,
    /// the compute bound of the plan as given (for the report)
    pub base_compute_bound: f64,
}

impl CyclePrices {
    /// Estimated cycles per inference with `int16` in int16.
    pub fn cycles(&self, int16: &BTreeSet<String>) -> f64 {
        self.layers
            .iter()
            .map(|(names, narrow, wide)| {
                if names.iter().any(|n| int16.contains(n)) {
                    *wide
                } else {
                    *narrow
                }
            })
            .sum()
    }
}

/// Output SQNR of `q` against the float graph `g` over `samples` (the whole set, as the
/// selection measures it).
pub fn output_sqnr_vs(g: &Graph, q: &QGraph, samples: &[Sample]) -> Result<f64> {
    output_sqnr(q, samples, &float_outputs(g, samples)?)
}

/// The float graph's (first) output for every sample.
fn float_outputs(g: &Graph, samples: &[Sample]) -> Result<Vec<Tensor>> {
    samples
        .iter()
        .map(|s| crate::interp::run(g, &s.inputs()?).map(|mut o| o.remove(0)))
        .collect()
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

/// The tie groups `--int16 auto` may promote: not already in `base`, and without a tensor that
/// must stay 8-bit (a graph input, an input or output of a table-driven activation, the input
/// of a layer whose int32 sums would not hold int16 codes: `ops::int16_input_fits`).
pub fn eligible_groups(g: &Graph, base: &BTreeSet<String>) -> Vec<Vec<String>> {
    let mut pinned: BTreeSet<&str> = g.inputs.iter().map(|&i| g.value(i).name.as_str()).collect();
    for n in &g.nodes {
        if !crate::ops::int16_input_fits(g, n)
            && let Some(x) = n.input(0)
        {
            pinned.insert(g.value(x).name.as_str());
        }
        if matches!(n.op, Op::Unary(ref u) if *u != crate::ir::Unary::Relu) {
            pinned.extend(n.inputs.iter().flatten().map(|&v| g.value(v).name.as_str()));
            pinned.extend(n.outputs.iter().map(|&v| g.value(v).name.as_str()));
        }
    }
    tie_groups(g)
        .into_iter()
        .filter(|grp| {
            !grp.iter()
                .any(|n| pinned.contains(n.as_str()) || base.contains(n))
        })
        .collect()
}

/// Chooses int16 tensors for `budget` extra bytes (None: no limit) aiming at `target_db`; with
/// `prices`, within their cycle budget too, ranking groups by SQNR per cycle.
#[allow(clippy::too_many_arguments)]
pub fn select_int16(
    g: &Graph,
    stats: &[Option<Stats>],
    conv_inputs: &BTreeMap<usize, ConvInputStats>,
    opts: &QuantOptions,
    samples: &[Sample],
    budget: Option<usize>,
    target_db: f64,
    prices: Option<&CyclePrices>,
) -> Result<Selection> {
    let float = float_outputs(g, samples)?;
    let measure = |int16: &BTreeSet<String>| -> Result<f64> {
        let o = QuantOptions {
            int16: int16.clone(),
            ..opts.clone()
        };
        let (q, _) = quantize(g, stats, conv_inputs, &o)?;
        output_sqnr(&q, samples, &float)
    };
    let base = opts.int16.clone();
    let base_db = measure(&base)?;
    let groups = eligible_groups(g, &base);
    let size_of = |name: &str| {
        g.values
            .iter()
            .find(|v| v.name == name)
            .map_or(0, |v| numel(&v.shape))
    };
    let mut full = base.clone();
    full.extend(groups.iter().flatten().cloned());
    let all_int16_db = measure(&full)?;
    let bytes_of = |grp: &[String]| -> usize { grp.iter().map(|n| size_of(n)).sum() };
    // without a cycle budget, down from every group in int16; with one, up from the tensors as
    // given (measured on NanoFlowNet's calibration pairs, the demotion search with cycle prices
    // chose sets 0.3-1.5 dB worse there: its ranking, each group's loss from every group in
    // int16, says little about which few groups a tight budget should buy)
    let (mut current, mut current_db, mut kept) = match prices {
        None => demote_from_all(
            &groups,
            &full,
            all_int16_db,
            target_db,
            budget,
            &measure,
            &bytes_of,
        )?,
        Some(p) => promote_within(
            &groups, &base, base_db, target_db, budget, p, &measure, &bytes_of,
        )?,
    };
    // a choice that measures worse than the tensors as given is not taken
    if current_db < base_db {
        current = base.clone();
        current_db = base_db;
        kept.clear();
    }
    let extra = kept.iter().map(|k| k.bytes).sum();
    let cycles = prices.map(|p| SelectionCycles {
        max: p.max,
        int8: p.cycles(&base),
        int8_compute_bound: p.base_compute_bound,
        all_int16: p.cycles(&full),
        estimated: p.cycles(&current),
        planned: f64::NAN,
    });
    Ok(Selection {
        int16: current,
        base_db,
        final_db: current_db,
        all_int16_db,
        extra_bytes: extra,
        steps: kept,
        cycles,
    })
}

/// A selection's tensors, its SQNR and the groups it keeps in int16 (in demotion order).
type Chosen = (BTreeSet<String>, f64, Vec<Kept>);

/// Without a cycle budget: from every eligible group in int16, demote groups in order of least
/// SQNR lost per byte saved while the output SQNR stays at or above the target (or while the
/// int16 tensors are over the byte budget).
fn demote_from_all(
    groups: &[Vec<String>],
    full: &BTreeSet<String>,
    all_int16_db: f64,
    target_db: f64,
    budget: Option<usize>,
    measure: &dyn Fn(&BTreeSet<String>) -> Result<f64>,
    bytes_of: &dyn Fn(&[String]) -> usize,
) -> Result<Chosen> {
    let without = |set: &BTreeSet<String>, grp: &[String]| -> BTreeSet<String> {
        set.iter().filter(|n| !grp.contains(n)).cloned().collect()
    };
    // every group is measured twice: ranked, then demoted or kept
    let bar = crate::progress::stage("mixed precision", 2 * groups.len());
    let mut ranked = Vec::new();
    for grp in groups {
        bar.step();
        let loss = (all_int16_db - measure(&without(full, grp))?).max(0.0);
        ranked.push((loss / bytes_of(grp).max(1) as f64, loss, grp.clone()));
    }
    // least loss per byte saved first; ties by name for determinism
    ranked.sort_by(|a, b| a.0.total_cmp(&b.0).then_with(|| a.2.cmp(&b.2)));
    let (mut current, mut current_db) = (full.clone(), all_int16_db);
    let mut extra: usize = groups.iter().map(|g| bytes_of(g)).sum();
    let mut kept = Vec::new();
    for (_, loss, grp) in ranked {
        bar.step();
        let over_budget = budget.is_some_and(|b| extra > b);
        let trial = without(&current, &grp);
        let db = measure(&trial)?;
        if over_budget || db >= target_db {
            current = trial;
            current_db = db;
            extra -= bytes_of(&grp);
        } else {
            kept.push(Kept {
                bytes: bytes_of(&grp),
                tensors: grp,
                worth_db: loss,
                cycles: None,
            });
        }
    }
    Ok((current, current_db, kept))
}

/// With a cycle budget: from the tensors as given, promote groups in order of most SQNR gained
/// alone per estimated cycle, each only if the estimate stays within the budget (and the int16
/// tensors within the byte budget) and the output SQNR rises, until the target is reached. A
/// tight budget buys few groups, and the demotion search's ranking (loss from every group in
/// int16) says little about which few: promoted alone, each group is measured where it will be.
#[allow(clippy::too_many_arguments)]
fn promote_within(
    groups: &[Vec<String>],
    base: &BTreeSet<String>,
    base_db: f64,
    target_db: f64,
    budget: Option<usize>,
    prices: &CyclePrices,
    measure: &dyn Fn(&BTreeSet<String>) -> Result<f64>,
    bytes_of: &dyn Fn(&[String]) -> usize,
) -> Result<Chosen> {
    let with = |set: &BTreeSet<String>, grp: &[String]| -> BTreeSet<String> {
        let mut s = set.clone();
        s.extend(grp.iter().cloned());
        s
    };
    let base_cycles = prices.cycles(base);
    let bar = crate::progress::stage("mixed precision", 2 * groups.len());
    let mut ranked = Vec::new();
    for grp in groups {
        bar.step();
        let alone = with(base, grp);
        let cycles = (prices.cycles(&alone) - base_cycles).max(0.0);
        // a group that alone does not fit is never bought
        if base_cycles + cycles > prices.max {
            continue;
        }
        let gain = measure(&alone)? - base_db;
        if gain > 0.0 {
            ranked.push((gain / cycles.max(1.0), gain, cycles, grp.clone()));
        }
    }
    // most gain per cycle first; ties by name for determinism
    ranked.sort_by(|a, b| b.0.total_cmp(&a.0).then_with(|| a.3.cmp(&b.3)));
    let (mut current, mut current_db) = (base.clone(), base_db);
    let mut extra = 0usize;
    let mut bought = Vec::new();
    for (_, gain, cycles, grp) in ranked {
        bar.step();
        if current_db >= target_db {
            break;
        }
        let trial = with(&current, &grp);
        let bytes = bytes_of(&grp);
        if prices.cycles(&trial) > prices.max || budget.is_some_and(|b| extra + bytes > b) {
            continue;
        }
        let db = measure(&trial)?;
        if db > current_db {
            current = trial;
            current_db = db;
            extra += bytes;
            bought.push(Kept {
                bytes,
                tensors: grp,
                worth_db: gain,
                cycles: Some(cycles),
            });
        }
    }
    // demotion order: the last bought (the least gain per cycle) first
    bought.reverse();
    Ok((current, current_db, bought))
}
