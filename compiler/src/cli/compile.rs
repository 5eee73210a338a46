//! `nfc compile`: calibrate and quantize (later stages add the plan and the C).

use std::collections::BTreeSet;
use std::path::{Path, PathBuf};

use anyhow::Context;

use super::ModelArgs;
use crate::io::InputNorm;
use crate::pipeline::{self, QuantRequest};
use crate::quant::{self, Method, calibrate, report};

/// Everything `nfc compile` is asked to do.
pub struct CompileArgs<'a> {
    /// the ONNX model
    pub model: &'a Path,
    /// the build directory
    pub out: &'a Path,
    /// folder of calibration samples (optional for a pre-quantized model)
    pub calib: Option<&'a Path>,
    /// take a pre-quantized model's own ranges
    pub model_ranges: bool,
    /// folder of evaluation samples
    pub eval: Option<&'a Path>,
    /// range choice
    pub method: Method,
    /// image normalisation
    pub input_norm: Option<InputNorm>,
    /// tensors to keep in int16, or the automatic choice
    pub int16: Int16,
    /// output SQNR (dB, calibration set) the automatic int16 choice aims at
    pub target_sqnr: f64,
    /// a cycle budget for the automatic int16 choice
    pub max_cycles: Option<crate::pipeline::MaxCycles>,
    /// round weights to nearest instead of data-aware rounding with bias correction
    pub plain_rounding: bool,
    /// equalize channel ranges before calibrating
    pub equalize: bool,
    /// memory budgets
    pub budgets: crate::target::Budgets,
    /// plan layer by layer, without depthwise -> pointwise fusion
    pub no_fusion: bool,
    /// the cost model to plan and time with
    pub cost: crate::target::CostModel,
    /// name of the generated network (default: from the model file name)
    pub name: Option<String>,
    /// model options
    pub model_args: &'a ModelArgs,
}

/// Where a tensor of the model that the canonical graph `g` no longer has went: ", which ..."
/// naming the tensor that took its place (a Conv output that a Relu, Clip or BatchNormalization
/// was folded into is that node's output now), or "" if it was never in the model.
fn folded_into(a: &CompileArgs, g: &crate::ir::Graph, name: &str) -> String {
    let Ok(raw) = crate::import_model(a.model, &a.model_args.import_options()) else {
        return String::new();
    };
    let Some(mut v) = raw.values.iter().position(|v| v.name == name) else {
        return String::new();
    };
    // follow single readers until a tensor the canonical graph has
    for _ in 0..8 {
        let readers = raw.consumers(crate::ir::ValueId(v));
        let [r] = readers.as_slice() else { break };
        let out = raw.nodes[*r].outputs[0];
        let out_name = &raw.value(out).name;
        if g.values.iter().any(|w| &w.name == out_name) {
            return format!(
                " once the passes have run: the node after it ({}) was folded into the one that makes it, so the layer's output is now '{out_name}'; name that instead",
                raw.nodes[*r].op.name()
            );
        }
        v = out.0;
    }
    " once the passes have run (it was folded away); `nfc inspect` lists the layers that remain"
        .to_string()
}

/// Writes `contents` to `dir/name` through a temporary file, so a failed build never leaves a
/// half-written file behind.
pub fn write_atomic(dir: &Path, name: &str, contents: &[u8]) -> anyhow::Result<()> {
    let tmp = dir.join(format!(".{name}.tmp"));
    std::fs::write(&tmp, contents).with_context(|| format!("writing {}", tmp.display()))?;
    std::fs::rename(&tmp, dir.join(name))
        .with_context(|| format!("writing {}", dir.join(name).display()))?;
    Ok(())
}

/// Runs the compile command: the library's pipeline (quantize, then plan, schedule and emit,
/// each verified), then the build directory and its reports.
pub fn compile(a: &CompileArgs) -> anyhow::Result<()> {
    let (g, layouts) = crate::load_model_noting_layouts(a.model, &a.model_args.import_options())?;
    for note in layouts {
        eprintln!("note: {note}");
    }
    let norm = a.input_norm.unwrap_or_default();
    let samples = match a.calib {
        Some(dir) => calibrate::load_samples(dir, &g, norm)?,
        None => Vec::new(),
    };
    let eval = a
        .eval
        .map(|d| calibrate::load_samples(d, &g, norm))
        .transpose()?;
    let names = match &a.int16 {
        Int16::Names(n) => n.clone(),
        _ => BTreeSet::new(),
    };
    if let Some(name) = names
        .iter()
        .find(|n| !g.values.iter().any(|v| &v.name == *n))
    {
        anyhow::bail!(
            "--int16 names '{name}', which is not a tensor of {}{}",
            a.model.display(),
            folded_into(a, &g, name)
        );
    }
    if a.max_cycles.is_some() && !matches!(a.int16, Int16::Auto(_)) {
        anyhow::bail!(
            "--max-cycles is the cycle budget of the automatic int16 choice: give --int16 auto too"
        );
    }
    let target = crate::target::Target::gap8_with(a.budgets, a.cost.clone());
    let plan_options = crate::plan::PlanOptions {
        fusion: !a.no_fusion,
    };
    let request = QuantRequest {
        options: quant::QuantOptions {
            method: a.method,
            input_norm: a.input_norm,
            int16: names,
        },
        int16_auto: match a.int16 {
            Int16::Auto(budget) => Some(budget),
            _ => None,
        },
        target_sqnr: a.target_sqnr,
        data_aware: !a.plain_rounding,
        model_ranges: a.model_ranges,
        equalize: a.equalize,
        max_cycles: a.max_cycles.map(|max| pipeline::CycleLimit {
            target: target.clone(),
            plan: plan_options,
            max,
        }),
    };
    let mut quantized = pipeline::quantize(&g, &samples, &request)?;
    quantized.qgraph.import = a.model_args.import_options();
    let q = &quantized.qgraph;
    for w in &quantized.warnings {
        eprintln!("warning: {w}");
    }
    let (text, summary) = quant_report(a, &g, &quantized, &samples, eval.as_deref())?;
    let name = crate::emit::c_ident(a.name.as_deref().unwrap_or_else(|| {
        a.model
            .file_stem()
            .and_then(|s| s.to_str())
            .unwrap_or("network")
    }));
    // generate everything before writing anything, so a failure leaves BUILD untouched
    // the GAP8 application's self-test runs the first calibration sample (else zero codes)
    let selftest = samples
        .first()
        .map(|first| -> crate::Result<Vec<Vec<i32>>> {
            first
                .inputs()?
                .iter()
                .enumerate()
                .map(|(k, t)| crate::quant::interp::quantize_input(q, k, t))
                .collect()
        })
        .transpose()?;
    let built = pipeline::plan_and_emit(q, &target, plan_options, &name, selftest)?;
    let (plan, schedule) = (&built.plan, &built.schedule);
    write_build(a.out, &built.files)?;
    write_atomic(a.out, "model.nfc.json", q.to_json().as_bytes())?;
    write_atomic(a.out, "quant.txt", text.as_bytes())?;
    write_atomic(
        a.out,
        "report.json",
        serde_json::to_string_pretty(plan)?.as_bytes(),
    )?;
    write_atomic(
        a.out,
        "report.txt",
        crate::report::plan::to_text(plan).as_bytes(),
    )?;
    write_atomic(
        a.out,
        "memory.svg",
        crate::report::svg::memory(plan).as_bytes(),
    )?;
    write_atomic(
        a.out,
        "timeline.svg",
        crate::report::svg::timeline(plan, &built.timing).as_bytes(),
    )?;
    write_atomic(
        a.out,
        "schedule.json",
        serde_json::to_string(schedule)?.as_bytes(),
    )?;
    let t = &plan.totals;
    println!(
        "{}: {name}.c, {name}.h and a {}-byte weight image for {} layers; {summary}\nplan: {} fused pairs, L1 peak {} B, L2 peak {} B, L3 {} B; {:.0} cycles ({:.2}x the compute bound), {:.2} frames/s ({} estimate); the emitted schedule simulated: {:.0} cycles ({:.2}x), {:.0} with nothing overlapped{}",
        a.out.display(),
        schedule.flash_bytes,
        q.layers.len(),
        t.fused_pairs,
        t.l1_peak_bytes,
        t.l2_peak_bytes,
        t.l3_bytes,
        t.cycles_est,
        t.cycles_est / t.compute_bound_cycles.max(1.0),
        t.fps_est,
        t.cost_model,
        t.cycles_sim,
        t.cycles_sim / t.compute_bound_cycles.max(1.0),
        t.cycles_serial,
        t.cycles_sim_at_l3
            .iter()
            .map(|&(r, c)| format!(
                "; {:.2} frames/s at L3 {r} B/cycle",
                plan.target.cost.fps(c)
            ))
            .collect::<String>()
    );
    Ok(())
}

/// Writes the emitted files under `out`, each through a temporary file.
fn write_build(out: &Path, files: &[(String, Vec<u8>)]) -> anyhow::Result<()> {
    std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
    for (path, bytes) in files {
        let full = out.join(path);
        let dir = full.parent().unwrap_or(out);
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
        let file = full.file_name().and_then(|f| f.to_str()).unwrap_or(path);
        write_atomic(dir, file, bytes)?;
    }
    Ok(())
}

/// The text of `quant.txt` (header, the mixed-precision choice, per-layer error over the
/// calibration and evaluation sets, warnings) and the one-line accuracy summary.
fn quant_report(
    a: &CompileArgs,
    g: &crate::ir::Graph,
    quantized: &pipeline::Quantized,
    samples: &[calibrate::Sample],
    eval: Option<&[calibrate::Sample]>,
) -> anyhow::Result<(String, String)> {
    let q = &quantized.qgraph;
    let r = &quantized.ranges;
    let sampled = match a.calib {
        Some(dir) => format!(
            "{} samples from {}, method {}",
            samples.len(),
            dir.display(),
            a.method
        ),
        None => "no samples".to_string(),
    };
    let calibration = if r.from_model > 0 {
        format!(
            "the model's own ranges (its scales and zero points) for {} tensors, the samples' for {} ({sampled})",
            r.from_model, r.from_samples
        )
    } else {
        sampled
    };
    let mut text = format!(
        "nfc quantization report\nmodel        {}\ncalibration  {calibration}\ninput norm   {}\n\n",
        a.model.display(),
        a.input_norm.map_or(
            "none (inputs quantized from calibration)".to_string(),
            |n| format!("{},{}", n.mean, n.scale)
        ),
    );
    if let (Some(sel), Int16::Auto(budget)) = (&quantized.mixed, &a.int16) {
        text.push_str(&format!(
            "mixed precision (--int16 auto{}): output SQNR over the calibration set (pooled) {:.2} dB with int8 only, {:.2} dB with all eligible tensors in int16, {:.2} dB with {} tensors in int16 (+{} bytes of activations); target {:.1} dB\n",
            budget.map_or(String::new(), |b| format!(":{b}")),
            sel.base_db,
            sel.all_int16_db,
            sel.final_db,
            sel.int16.len(),
            sel.extra_bytes,
            a.target_sqnr
        ));
        if let Some(c) = &sel.cycles {
            let x = |v: f64| v / c.int8_compute_bound;
            text.push_str(&format!(
                "cycle budget (--max-cycles) {:.0} cycles ({:.2}x the int8 plan's compute bound {:.0}): int8 plan {:.0} ({:.2}x), every eligible tensor in int16 {:.0} ({:.2}x), the choice estimated {:.0} ({:.2}x) and planned {:.0} ({:.2}x); groups ranked by SQNR per cycle\n",
                c.max, x(c.max), c.int8_compute_bound, c.int8, x(c.int8), c.all_int16, x(c.all_int16), c.estimated, x(c.estimated), c.planned, x(c.planned)
            ));
        }
        for k in &sel.steps {
            let cycles = k
                .cycles
                .map_or(String::new(), |c| format!(", {c:.0} cycles"));
            text.push_str(&format!(
                "  int16 {:<40} worth {:.2} dB, costs {} bytes{cycles}\n",
                k.tensors.join(","),
                k.worth_db,
                k.bytes
            ));
        }
        text.push('\n');
    }
    if r.from_model > 0 {
        text.push_str(&widened_ranges(g, q));
    }
    // per-layer errors compare with the graph that was quantized (the equalized one, whose
    // intermediate tensors are scaled)
    let quantized_from = &quantized.graph;
    let calib_rows = report::layer_errors(quantized_from, q, samples)?;
    if let Some(eq) = &quantized.equalization {
        text.push_str(&equalization_text(g, eq, &calib_rows, samples)?);
    } else if a.equalize && !quantized.options.int16.is_empty() {
        text.push_str("range equalization: not applied, as there are int16 tensors (measured on NanoFlowNet, it raised the calibration set's SQNR of a mixed build and lowered a held-out set's)\n\n");
    }
    // every output's SQNR over a set (pooled over the samples, and the mean of the samples'
    // own, which `nfc verify` prints), and with several outputs all of them pooled: no figure
    // stands for output 0 alone
    let output_row = |rows: &[report::TensorError], set: &str| {
        report::output_errors(q, rows).map_or_else(
            || format!("no output row on the {set} set"),
            |e| e.line(set),
        )
    };
    if !samples.is_empty() {
        text.push_str(&report::to_text(
            "per-layer error over the calibration set",
            &calib_rows,
            5,
        ));
    }
    // the output's SQNR against the float graph (for a pre-quantized model: its own, dequantized)
    let mut measured = Vec::new();
    if !samples.is_empty() {
        measured.push(output_row(&calib_rows, "calibration"));
    }
    if let (Some(eval), Some(dir)) = (eval, a.eval) {
        let rows = report::layer_errors(quantized_from, q, eval)?;
        text.push('\n');
        text.push_str(&report::to_text(
            &format!(
                "per-layer error over the evaluation set ({} samples from {})",
                eval.len(),
                dir.display()
            ),
            &rows,
            5,
        ));
        measured.push(output_row(&rows, "evaluation"));
    }
    let mut summary = if measured.is_empty() {
        "no samples, so no SQNR (--eval DIR measures it against the model's float graph)"
            .to_string()
    } else {
        format!("output SQNR {}", measured.join(", "))
    };
    if r.from_model > 0 {
        summary = format!(
            "ranges from the model for {} tensors; {summary}",
            r.from_model
        );
    }
    if !measured.is_empty() {
        text.push_str(&format!("\noutput SQNR {}\n", measured.join(", ")));
    }
    for w in &quantized.warnings {
        text.push_str(&format!("warning: {w}\n"));
    }
    Ok((text, summary))
}

/// The equalization section of quant.txt: the exponents measured, the convolutions whose
/// channels were scaled, and per layer the error before and after (the limiting layers after it
/// are the table's marked rows).
fn equalization_text(
    g: &crate::ir::Graph,
    eq: &crate::quant::equalize::Equalization,
    after: &[report::TensorError],
    samples: &[calibrate::Sample],
) -> anyhow::Result<String> {
    let tried = eq
        .tried
        .iter()
        .map(|(a, db)| format!("alpha {a} {db:.2} dB"))
        .collect::<Vec<_>>()
        .join(", ");
    let mut s = format!(
        "range equalization (--no-equalize turns it off): {} of {} output channels of convolutions can carry a scale ({} are pinned to 1: a reader does not commute with a scale, or the tensor is int16); ",
        eq.free_channels - eq.pinned_channels,
        eq.free_channels,
        eq.pinned_channels
    );
    if eq.tried.is_empty() {
        s.push_str(
            "no channel gains from a scale

",
        );
        return Ok(s);
    }
    s.push_str(&format!(
        "mean output SQNR per sample over {} calibration samples: {tried}; chosen alpha {}
",
        eq.search_samples, eq.alpha
    ));
    for (conv, scales) in &eq.scaled {
        let mut v = scales.clone();
        v.sort_by(f32::total_cmp);
        let moved = v.iter().filter(|&&x| x != 1.0).count();
        s.push_str(&format!(
            "  {conv:<24} {moved:>3} of {:>3} channels scaled, x{:.2} to x{:.2} (median x{:.2})
",
            v.len(),
            v[0],
            v[v.len() - 1],
            v[v.len() / 2]
        ));
    }
    if let (Some(before), true) = (&eq.before, eq.alpha > 0.0) {
        let rows = report::layer_errors(g, before, samples)?;
        let w = rows.iter().map(|r| r.layer.len()).max().unwrap_or(5).max(5);
        s.push_str(&format!(
            "per-layer error before -> after equalization, over the calibration set
{:>3}  {:<w$}  {:>17} {:>17}
",
            "#", "layer", "SQNR dB", "alone dB"
        ));
        for (i, (b, a)) in rows.iter().zip(after).enumerate() {
            s.push_str(&format!(
                "{i:>3}  {:<w$}  {:>7.2} -> {:>6.2} {:>7.2} -> {:>6.2}
",
                a.layer, b.sqnr_db, a.sqnr_db, b.isolated_sqnr_db, a.isolated_sqnr_db
            ));
        }
    }
    s.push('\n');
    Ok(s)
}

/// Where nfc's quantization is coarser than a pre-quantized model's own: per tensor, the step
/// nfc's codes have against the model's, split into what the missing zero point costs (an
/// asymmetric range becomes symmetric int8, or uint8 from zero) and what sharing one scale with
/// tied tensors costs (a Concat's inputs, an alias); 20 log10(ratio) dB of that tensor's SQNR.
fn widened_ranges(g: &crate::ir::Graph, q: &crate::quant::QGraph) -> String {
    use crate::quant::QType;
    let mut rows: Vec<(f64, String)> = Vec::new();
    let mut kept = 0;
    for t in &q.tensors {
        let Some(r) = g.ranges.get(&t.name) else {
            continue;
        };
        let (lo, hi) = (r.min as f64, r.max as f64);
        let own = match t.qtype {
            QType::U8 if t.zero_point != 0 => (hi - lo.min(0.0)) / 255.0,
            QType::U8 => hi.max(0.0) / 255.0,
            QType::I8 => lo.abs().max(hi.abs()) / 127.0,
            QType::I16 => lo.abs().max(hi.abs()) / 32767.0,
        };
        let model = r.step() as f64;
        let (total, zero_point, tie) = (t.scale / model, own / model, t.scale / own);
        if total <= 1.0 + 1e-3 {
            kept += 1;
            continue;
        }
        rows.push((
            20.0 * total.log10(),
            format!(
                "  {:<40} model [{lo:.4}, {hi:.4}] -> nfc {} step x{total:.2} (zero point x{zero_point:.2}, shared scale x{tie:.2})",
                t.name,
                format!("{:?}", t.qtype).to_lowercase()
            ),
        ));
    }
    rows.sort_by(|a, b| b.0.total_cmp(&a.0));
    let mut s = format!(
        "model ranges: {kept} tensors keep the model's step; {} get a coarser one (nfc has no zero point, and tied tensors share one scale)\n",
        rows.len()
    );
    for (db, line) in &rows {
        s.push_str(&format!("{line}: {db:.2} dB\n"));
    }
    s.push('\n');
    s
}

/// The `--int16` choice.
#[derive(Clone, Debug, Default)]
pub enum Int16 {
    /// everything 8-bit
    #[default]
    None,
    /// these tensors
    Names(BTreeSet<String>),
    /// chosen by measured gain, within an optional budget of extra bytes
    Auto(Option<usize>),
}

/// Parses `--max-cycles N` (cycles) or `--max-cycles Rx` (times the int8 plan's compute bound).
pub fn parse_max_cycles(s: &str) -> Result<crate::pipeline::MaxCycles, String> {
    use crate::pipeline::MaxCycles;
    let positive = |v: f64| v.is_finite() && v > 0.0;
    if let Some(r) = s.strip_suffix('x') {
        return r
            .parse::<f64>()
            .ok()
            .filter(|&r| positive(r))
            .map(MaxCycles::TimesComputeBound)
            .ok_or_else(|| format!("'{r}' is not a positive ratio (e.g. 1.35x)"));
    }
    s.replace('_', "")
        .parse::<f64>()
        .ok()
        .filter(|&c| positive(c))
        .map(MaxCycles::Cycles)
        .ok_or_else(|| format!("'{s}' is not a cycle count or a ratio like 1.35x"))
}

/// Parses `--int16 a,b,c`, `--int16 auto` or `--int16 auto:BYTES`.
pub fn parse_int16(s: &str) -> Result<Int16, String> {
    if s == "auto" {
        return Ok(Int16::Auto(None));
    }
    if let Some(b) = s.strip_prefix("auto:") {
        return b
            .parse()
            .map(|b| Int16::Auto(Some(b)))
            .map_err(|_| format!("'{b}' is not a byte count"));
    }
    let names: BTreeSet<String> = s
        .split(',')
        .map(str::trim)
        .filter(|n| !n.is_empty())
        .map(String::from)
        .collect();
    if names.is_empty() {
        Err("give tensor names separated by commas, or auto[:BYTES]".into())
    } else {
        Ok(Int16::Names(names))
    }
}

/// The build's model file.
pub fn build_model_file(dir: &Path) -> PathBuf {
    dir.join("model.nfc.json")
}

/// `nfc sweep`: quantize once (int8, percentile), plan at each L2 budget, write an SVG and print a
/// table.
pub fn sweep(
    model: &Path,
    calib: &Path,
    (from, to, steps): (usize, usize, usize),
    input_norm: Option<InputNorm>,
    svg: &Path,
    (l1, cost): (usize, crate::target::CostModel),
    model_args: &ModelArgs,
) -> anyhow::Result<()> {
    let g = crate::load_model(model, &model_args.import_options())?;
    let samples = calibrate::load_samples(calib, &g, input_norm.unwrap_or_default())?;
    let stats = calibrate::collect(&g, &samples)?;
    let opts = quant::QuantOptions {
        method: Method::Percentile(99.99),
        input_norm,
        int16: BTreeSet::new(),
    };
    let (q, _) = quant::quantize(&g, &stats, &Default::default(), &opts)?;
    println!(
        "{:>10} {:>12} {:>10} {:>9}  ({} estimates, not measurements)",
        "L2 bytes", "cycles", "x bound", "frames/s", cost.version
    );
    let mut points = Vec::new();
    for k in 0..steps {
        let l2 = from + (to - from) * k / (steps - 1);
        let target = crate::target::Target::gap8_with(
            crate::target::Budgets {
                l1,
                l2,
                ..Default::default()
            },
            cost.clone(),
        );
        match crate::plan::plan(&q, &target, Default::default()) {
            Ok(p) => {
                let t = &p.totals;
                let ratio = t.cycles_est / t.compute_bound_cycles.max(1.0);
                println!(
                    "{l2:>10} {:>12.0} {ratio:>10.3} {:>9.2}",
                    t.cycles_est, t.fps_est
                );
                points.push((l2, t.fps_est, ratio));
            }
            Err(e) => println!(
                "{l2:>10} does not fit: {}",
                e.into_error(&model.display().to_string(), &target.budgets)
            ),
        }
    }
    std::fs::write(svg, crate::report::svg::sweep(&points))
        .with_context(|| format!("writing {}", svg.display()))?;
    println!("wrote {}", svg.display());
    Ok(())
}
