//! The compiler driver: runs the stages in order and each stage's verifier after it, as
//! Cranelift's `Context` runs its verifier between passes, so no caller can forget a check.
//!
//! ```text
//! Graph + samples ─quantize─▶ QGraph ─verify: QGraph::validate, ops::classify_all
//!                 ─plan─────▶ Plan   ─schedule::build─▶ Schedule ─verify: schedule::check (replay,
//!                                                                      race check)
//!                                                           ─simulate─▶ Timing (cycles_sim in Plan)
//!                 ─emit─────▶ files  (emit checks that every tile's loaded rows cover its reads)
//! ```
//!
//! The CLI, the tests and the benchmarks call [`quantize`] and [`plan_and_emit`]; a verifier that
//! fails is an [`Error::Verify`] naming the stage, never a list of strings left to the caller.

use std::collections::BTreeMap;

use crate::error::{Error, Result};
use crate::ir::Graph;
use crate::ops::Family;
use crate::plan::schedule::{self, Schedule};
use crate::plan::{Plan, PlanOptions};
use crate::quant::calibrate::{self, Sample};
use crate::quant::equalize::Equalization;
use crate::quant::mixed::{CyclePrices, Selection};
use crate::quant::quantize::Warnings;
use crate::quant::{QGraph, QuantOptions};
use crate::target::Target;

/// How to quantize: the quantizer's options and the choices around it.
#[derive(Clone, Debug)]
pub struct QuantRequest {
    /// ranges, input normalisation, tensors named for int16
    pub options: QuantOptions,
    /// choose int16 tensors automatically, within an optional byte budget
    pub int16_auto: Option<Option<usize>>,
    /// output SQNR (dB, calibration set) the automatic int16 choice aims at
    pub target_sqnr: f64,
    /// data-aware weight rounding with bias correction (else round to nearest); needs samples
    pub data_aware: bool,
    /// take a pre-quantized model's own activation ranges (else calibrate everything from the
    /// samples)
    pub model_ranges: bool,
    /// equalize channel ranges before calibrating (`quant::equalize`); needs samples, and is
    /// skipped for a model whose own ranges are taken (they are the unscaled tensors') and
    /// where tensors are int16
    pub equalize: bool,
    /// a cycle budget for the automatic int16 choice (`--max-cycles`)
    pub max_cycles: Option<CycleLimit>,
}

/// A cycle budget for `--int16 auto`, with the target and plan options cycles are estimated for.
#[derive(Clone, Debug)]
pub struct CycleLimit {
    /// the target the build is planned for
    pub target: Target,
    /// the plan options it is planned with
    pub plan: PlanOptions,
    /// the budget
    pub max: MaxCycles,
}

/// `--max-cycles`: cycles per inference (the plan's estimate), or a multiple of the compute bound
/// of the plan with the tensors as given (all int8 unless `--int16` also names some).
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum MaxCycles {
    /// cycles per inference
    Cycles(f64),
    /// times the compute bound of the plan as given
    TimesComputeBound(f64),
}

/// The quantized graph and what the quantizer has to say about it.
#[derive(Clone, Debug)]
pub struct Quantized {
    /// the quantized graph, validated
    pub qgraph: QGraph,
    /// the float graph it was quantized from: the input graph, or its equalized form (same
    /// outputs, scaled intermediate tensors), which per-layer comparisons must use
    pub graph: Graph,
    /// what equalization did, when it ran
    pub equalization: Option<Equalization>,
    /// warnings (the build went on with a sane fallback)
    pub warnings: Warnings,
    /// the automatic int16 selection, when asked for
    pub mixed: Option<Selection>,
    /// the options the graph was quantized with (int16 names include the automatic choice)
    pub options: QuantOptions,
    /// how many tensors took the model's ranges and how many the samples'
    pub ranges: calibrate::RangeSources,
}

/// Calibrates `g` on `samples` (and, for a pre-quantized model, its own ranges) and quantizes
/// it; verifies the result (`QGraph::validate`) and that the C kernels cover every layer
/// (`ops::classify_all`), so an unsupported layer stops here with its name rather than in the
/// planner or the emitter. A pre-quantized model needs no samples.
pub fn quantize(g: &Graph, samples: &[Sample], req: &QuantRequest) -> Result<Quantized> {
    precheck(g)?;
    let mut options = req.options.clone();
    let own_ranges = req.model_ranges && !g.ranges.is_empty();
    let can_equalize = |int16: &std::collections::BTreeSet<String>| {
        req.equalize && int16.is_empty() && !own_ranges && !samples.is_empty()
    };
    // With a cycle budget the int16 choice is made on the equalized graph: the budget keeps the
    // int16 set small, so most tensors stay 8-bit and keep equalization's gain (on NanoFlowNet's
    // held-out pairs at 1.35x: 22.44 / 25.97 dB, against 21.20 / 23.69 choosing first). Without
    // one the choice goes first and equalization only follows an all-int8 result: equalizing
    // before a large int16 set measured worse (29.44 / 28.81 against 29.57 / 30.43 dB).
    let budgeted = req.int16_auto.is_some() && req.max_cycles.is_some();
    let (early, early_report) = if budgeted && can_equalize(&options.int16) {
        let (e, report) = crate::quant::equalize::equalize(g, samples, &options, req.data_aware)?;
        (Some(e), Some(report))
    } else {
        (None, None)
    };
    let g = equalized_graph(g, &early, &early_report);
    let mut mixed = match req.int16_auto {
        Some(_) if samples.is_empty() => {
            // a float model is told first that it needs samples at all (no runs without them)
            calibration(g, samples, req)?;
            return Err(Error::Usage(
                "--int16 auto measures the SQNR on calibration samples: give --calib DIR".into(),
            ));
        }
        Some(budget) => {
            let (stats, conv_inputs, _) = calibration(g, samples, req)?;
            let prices = req
                .max_cycles
                .as_ref()
                .map(|limit| cycle_prices(g, &stats, &conv_inputs, &options, limit))
                .transpose()?;
            let sel = crate::quant::mixed::select_int16(
                g,
                &stats,
                &conv_inputs,
                &options,
                samples,
                budget,
                req.target_sqnr,
                prices.as_ref(),
            )?;
            options.int16 = sel.int16.clone();
            Some(sel)
        }
        None => None,
    };
    // otherwise equalization is for all-int8 graphs: with int16 tensors chosen it raised
    // NanoFlowNet's calibration SQNR but lowered its held-out SQNR (26.5 against 29.6 dB on one
    // split)
    let (late, late_report) = if early_report.is_none() && can_equalize(&options.int16) {
        let (e, report) = crate::quant::equalize::equalize(g, samples, &options, req.data_aware)?;
        (Some(e), Some(report))
    } else {
        (None, None)
    };
    let g = equalized_graph(g, &late, &late_report);
    let equalization = early_report.clone().or_else(|| late_report.clone());
    let (stats, conv_inputs, ranges) = calibration(g, samples, req)?;
    let (mut qgraph, mut warnings) = crate::quant::quantize(g, &stats, &conv_inputs, &options)?;
    // the cycle budget holds for the plan itself, not only for the estimate the choice was made
    // with: while the plan is over it, the next kept group is demoted
    if let (Some(limit), Some(sel)) = (&req.max_cycles, mixed.as_mut()) {
        loop {
            let planned = planned_cycles(&qgraph, limit)?;
            let Some(c) = sel.cycles.as_mut() else { break };
            c.planned = planned;
            if planned <= c.max || sel.steps.is_empty() {
                break;
            }
            let next = sel.steps.remove(0);
            options.int16.retain(|n| !next.tensors.contains(n));
            sel.int16 = options.int16.clone();
            sel.extra_bytes -= next.bytes;
            (qgraph, warnings) = crate::quant::quantize(g, &stats, &conv_inputs, &options)?;
            sel.final_db = crate::quant::mixed::output_sqnr_vs(g, &qgraph, samples)?;
        }
        if let Some(c) = sel.cycles.as_ref().filter(|c| c.planned > c.max) {
            warnings.push(format!(
                "--max-cycles {:.0} is below what the plan needs with every tensor in int8 ({:.0} cycles): no tensor was kept in int16; raise the budget or the memory budgets",
                c.max, c.planned
            ));
        }
    }
    verify_qgraph(&qgraph)?;
    crate::ops::classify_all(&qgraph)?;
    Ok(Quantized {
        qgraph,
        graph: g.clone(),
        equalization,
        warnings,
        mixed,
        options,
        ranges,
    })
}

/// The graph to quantize after an equalization: its result where it chose scales (alpha > 0),
/// else the graph as it was.
fn equalized_graph<'a>(
    g: &'a Graph,
    equalized: &'a Option<Graph>,
    report: &Option<Equalization>,
) -> &'a Graph {
    match (equalized, report) {
        (Some(e), Some(r)) if r.alpha > 0.0 => e,
        _ => g,
    }
}

/// The plan's cycle estimate of `q` for the limit's target.
fn planned_cycles(q: &QGraph, limit: &CycleLimit) -> Result<f64> {
    crate::plan::plan(q, &limit.target, limit.plan)
        .map(|p| p.totals.cycles_est)
        .map_err(|e| e.into_error(&q.source, &limit.target.budgets))
}

/// Prices int16 selections for `--int16 auto` within a cycle budget: `g` quantized as `options`
/// give it and with every eligible tensor in int16, each planned for the limit's target.
fn cycle_prices(
    g: &Graph,
    stats: &[Option<calibrate::Stats>],
    conv_inputs: &calibrate::ConvStats,
    options: &QuantOptions,
    limit: &CycleLimit,
) -> Result<CyclePrices> {
    let plan_of = |int16: &std::collections::BTreeSet<String>| -> Result<(QGraph, Plan)> {
        let o = QuantOptions {
            int16: int16.clone(),
            ..options.clone()
        };
        let (q, _) = crate::quant::quantize(g, stats, conv_inputs, &o)?;
        let p = crate::plan::plan(&q, &limit.target, limit.plan)
            .map_err(|e| e.into_error(&q.source, &limit.target.budgets))?;
        Ok((q, p))
    };
    let base = options.int16.clone();
    let mut full = base.clone();
    full.extend(
        crate::quant::mixed::eligible_groups(g, &base)
            .into_iter()
            .flatten(),
    );
    let (q, narrow) = plan_of(&base)?;
    let (_, wide) = plan_of(&full)?;
    if narrow.layers.len() != q.layers.len() || wide.layers.len() != q.layers.len() {
        return Err(Error::Verify {
            file: q.source.clone(),
            stage: "mixed precision",
            problems: vec!["the int8 and int16 plans have different layers".into()],
        });
    }
    let widening = |i: usize| crate::ops::widening_tensors(&q.layers[i]);
    let layers = (0..q.layers.len())
        .map(|i| {
            let (n, w) = (&narrow.layers[i], &wide.layers[i]);
            // the tensors whose 16-bit codes put the layer's kernel at its int16 rate, and those
            // of a layer computed on its tiles (a fused depthwise layer, a chain's head), whose
            // cycles this layer's row carries
            let mut names: Vec<String> = [Some(i), n.fused_with, w.fused_with]
                .into_iter()
                .flatten()
                .flat_map(widening)
                .map(|t| q.tensors[t].name.clone())
                .collect();
            names.sort();
            names.dedup();
            (names, n.cycles_est, w.cycles_est)
        })
        .collect();
    let bound = narrow.totals.compute_bound_cycles;
    Ok(CyclePrices {
        layers,
        max: match limit.max {
            MaxCycles::Cycles(c) => c,
            MaxCycles::TimesComputeBound(r) => r * bound,
        },
        base_compute_bound: bound,
    })
}

/// The statistics `g` is quantized with: from the samples (ranges, and the patch moments of
/// data-aware rounding from the same runs), or a pre-quantized model's own ranges.
fn calibration(
    g: &Graph,
    samples: &[Sample],
    req: &QuantRequest,
) -> Result<(
    Vec<Option<calibrate::Stats>>,
    calibrate::ConvStats,
    calibrate::RangeSources,
)> {
    let (sampled, conv_inputs) = if samples.is_empty() {
        (None, BTreeMap::new())
    } else {
        let (stats, convs) = calibrate::collect_with_patches(g, samples, req.data_aware)?;
        (Some(stats), convs)
    };
    let (stats, ranges) = match sampled {
        _ if req.model_ranges && !g.ranges.is_empty() => calibrate::with_model_ranges(g, sampled)?,
        Some(stats) => {
            let from_samples = stats.iter().filter(|s| s.is_some()).count();
            let sources = calibrate::RangeSources {
                from_model: 0,
                from_samples,
            };
            (stats, sources)
        }
        None => {
            return Err(Error::Usage(format!(
                "{}: there are no calibration samples, and the model carries no quantization ranges of its own (it is a float model): give --calib DIR",
                g.source
            )));
        }
    };
    Ok((stats, conv_inputs, ranges))
}

/// Every node the back end cannot compile, at once, before any calibration: `ops::precheck` as
/// an [`Error::UnsupportedNodes`].
pub fn precheck(g: &Graph) -> Result<()> {
    let problems = crate::ops::precheck(g);
    if problems.is_empty() {
        Ok(())
    } else {
        Err(Error::UnsupportedNodes {
            file: g.source.clone(),
            problems,
        })
    }
}

/// The quantized-graph verifier: `QGraph::validate` as an [`Error::Verify`].
pub fn verify_qgraph(q: &QGraph) -> Result<()> {
    q.validate().map_err(|problem| Error::Verify {
        file: q.source.clone(),
        stage: "quantized graph",
        problems: vec![problem],
    })
}

/// Everything the back end made of a quantized graph.
#[derive(Clone, Debug)]
pub struct Backend {
    /// every layer's family, in layer order
    pub families: Vec<Family>,
    /// the plan: tiles, placement, cost estimate
    pub plan: Plan,
    /// the schedule, replayed clean and race-free
    pub schedule: Schedule,
    /// the schedule's simulated timing (its totals are also in `plan`)
    pub timing: crate::plan::simulate::Timing,
    /// the build directory's files, as (relative path, contents), in a fixed order
    pub files: Vec<(String, Vec<u8>)>,
}

/// Plans `q` for `target`, builds and replays the schedule, and emits the C sources of a
/// network called `name`, with `selftest` (one code vector per graph input; None: zero codes) as
/// the GAP8 application's embedded sample. Budgets that do not fit are the `Error::L1Budget`
/// family of errors; a schedule that fails its replay is `Error::Verify`.
pub fn plan_and_emit(
    q: &QGraph,
    target: &Target,
    opts: PlanOptions,
    name: &str,
    selftest: Option<Vec<Vec<i32>>>,
) -> Result<Backend> {
    verify_qgraph(q)?;
    let families = crate::ops::classify_all(q)?;
    let plan_error = |e: crate::plan::PlanError| e.into_error(&q.source, &target.budgets);
    let mut plan = crate::plan::plan(q, target, opts).map_err(plan_error)?;
    let schedule = schedule::build(q, &plan).map_err(plan_error)?;
    schedule::check(q, &plan, &schedule)?;
    // the kernels' geometries from the one classification, for every simulation below
    let geos: Vec<_> = q
        .layers
        .iter()
        .zip(&families)
        .map(|(l, f)| crate::ops::geometry(q, l, f))
        .collect();
    let timing = crate::plan::simulate::run(&target.cost, &geos, &schedule);
    plan.set_timing(&timing);
    (plan.totals.l3_transfers, plan.totals.l3_line_transfers) = schedule.l3_transfers();
    // what the same schedule takes at the L3 rates the report compares (HyperRAM measured with
    // blocking copies, and v1's figure): L3 time is the least certain constant
    plan.totals.cycles_sim_at_l3 = crate::target::L3_REPORT_RATES
        .iter()
        .map(|&r| {
            let cm = target.cost.with_l3_rate(r);
            (
                r,
                crate::plan::simulate::run(&cm, &geos, &schedule).cycles_sim,
            )
        })
        .collect();
    let files = crate::emit::emit(q, &plan, &schedule, name, selftest)?;
    Ok(Backend {
        families,
        plan,
        schedule,
        timing,
        files,
    })
}
