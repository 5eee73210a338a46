//! Static inner-loop instructions per MAC of the GAP8 kernel form, per kernel class with MACs
//! (per output element for the elementwise Mul, Add, tables and Resize, per input element for
//! the global average pool), for the shared NanoFlowNet at the deployment budgets and at
//! L2 = 256 KB: `make gap8-bare` (Debian's riscv64-unknown-elf-gcc, the GAP8 instructions as
//! `.insn` encodings), `objdump -d`, and per kernel function its hottest innermost loop
//! (`nfc::report::inner_loops`), weighted by each layer's MACs (or elements); the static
//! core balance of the 1x1 form's split; and from both an inner-loop bound on the cluster
//! cycles of the counted classes (`inner_loop_bound`). A layer whose function gcc folded into an
//! identical one (a jump to it) counts the loop of that one. A 1x1 layer's tiles of a shape with
//! a step function (`nfc_dot8x2_T_NK...`, `nfc::emit::kernel_contexts`) count that function's
//! loop and its pack function's (`nfc_pack2_NKxPLANE`, once per pixel pair of a work item), its
//! other tiles its own loop (the general 4x2 step), by MACs. Outside the MAC loops, the 1x1
//! step path's static instructions per output (`step_epilogues`: the call, the step function's
//! straight-line code, the caller's requantization loop for the sums form, the pack calls), per
//! form of the step function, and the bound with them. This is the proxy for the cluster's
//! MAC/cycle where no cycle-level simulator is at hand: RI5CY issues about one instruction per
//! cycle, so 8 cores at I instructions per MAC reach at most 8 / I MAC/cycle. A third build,
//! mixed precision (`--int16 auto --target-sqnr 31`, calibrated on all pairs), gives the
//! kernels that read 16-bit codes against the 8-bit form of their class in the same run: their
//! 4-way products come in pairs, one over the codes' low bytes and one over their high bytes,
//! so a loop does half the MACs its products count (`real_per_mac`), and a depthwise loop of
//! either width is counted by the outputs it stores.
//!
//! Static counts are the same on every machine for the same compiler, so "before" is a file:
//! `benches/gap8_form_baseline.json` (NFC_BENCH_WRITE_BASELINE=1 rewrites it with this run's
//! counts). Its 1x1 and depthwise rows are the GAP8 form before issue 17's kernels (commit
//! 981f6a5); its elementwise, Resize and global-pool rows the form of commit e99b997, the first
//! that counted them. Those were counted before the bench followed folded functions (over the
//! layers gcc had not folded: 20 of the 37 1x1 layers, 7 of the 24 depthwise ones). `cargo bench --bench gap8_form` (needs ../shared or NFC_SHARED and the
//! RISC-V gcc).

mod common;

use std::collections::BTreeMap;
use std::path::Path;
use std::process::Command;

use serde_json::{Value, json};

/// Per kernel class: (weighted instructions, weight, layers, weight unit).
type Classes = BTreeMap<String, (f64, f64, usize, &'static str)>;

/// What the measures read of one build directory, loaded once.
struct Build {
    /// per layer, the emitter's kernel context (its class, its input type, its step functions)
    kernels: Vec<nfc::emit::kernel::KernelCtx>,
    /// the GAP8 1x1 step functions the emitter gave this build
    steps: Vec<nfc::emit::PointwiseStep>,
    report: Value,
    schedule: nfc::plan::schedule::Schedule,
    /// `objdump -d` of the ELF's code
    dis: String,
}

impl Build {
    fn load(dir: &Path) -> Self {
        let text = |f: &str| std::fs::read_to_string(dir.join(f)).unwrap();
        let q = nfc::quant::QGraph::load(&dir.join("model.nfc.json")).expect("model.nfc.json");
        let families = nfc::ops::classify_all(&q).expect("families");
        let schedule: nfc::plan::schedule::Schedule =
            serde_json::from_str(&text("schedule.json")).unwrap();
        let make = Command::new("make")
            .arg("-C")
            .arg(dir)
            .arg("gap8-bare")
            .output()
            .expect("make");
        assert!(
            make.status.success(),
            "make gap8-bare: {}",
            String::from_utf8_lossy(&make.stderr)
        );
        let dis = Command::new("riscv64-unknown-elf-objdump")
            .args(["-d", "--section=.text"])
            .arg(dir.join("gap8-bare/nfc.elf"))
            .output()
            .expect("objdump");
        let (kernels, steps) = nfc::emit::kernel_contexts(&q, &schedule, &families);
        Build {
            kernels,
            steps,
            report: serde_json::from_str(&text("report.json")).unwrap(),
            schedule,
            dis: String::from_utf8_lossy(&dis.stdout).into_owned(),
        }
    }

    fn layers(&self) -> &[Value] {
        self.report["layers"].as_array().unwrap()
    }

    /// The step function that runs tile `t` of `layer`, if any: the kernel's lookup (its
    /// shape, and its place in an input-channel split).
    fn step_of(
        &self,
        layer: usize,
        t: &nfc::plan::schedule::KernelTile,
    ) -> Option<&nfc::emit::StepRef> {
        let k = &self.kernels[layer];
        let (nk, plane) = (
            t.in_channels.1 - t.in_channels.0,
            (t.in_rows.1 - t.in_rows.0) * k.w,
        );
        k.conv
            .steps
            .iter()
            .find(|s| s.nk == nk && s.plane == plane && s.last.is_none_or(|l| l == t.last))
    }

    /// The pack calls of tile `t` of `layer` when a step function runs it (the kernel's packed
    /// path: one per pixel pair of every item, `nfc::emit::steps::tile_split`), with the pack
    /// function's name and its loop's iterations (input channels / 4); None otherwise.
    fn packing(
        &self,
        layer: usize,
        t: &nfc::plan::schedule::KernelTile,
    ) -> Option<(&str, u64, u64)> {
        let f = self.step_of(layer, t)?;
        let k = &self.kernels[layer];
        let (cs, gs) = nfc::emit::steps::tile_split(k, t);
        if cs == 0 {
            return None;
        }
        let pairs: usize = (0..cs)
            .map(|sg| ((sg + 1) * k.ow / cs - sg * k.ow / cs) / 2)
            .sum();
        let calls = ((t.rows.1 - t.rows.0) * gs * pairs) as u64;
        let nq = ((t.in_channels.1 - t.in_channels.0) / 4) as u64;
        Some((f.pack.as_str(), calls, nq))
    }
}

/// Instructions per MAC of a loop of a kernel with MACs: over 16-bit codes (`wide_input`) every
/// 4-way product is one of a pair, over the codes' low bytes and over their high bytes, that
/// does 4 MACs together (`nfc_dot4_i16`, the 16-bit step functions), so the loop does half the
/// MACs its products count.
fn real_per_mac(
    l: &nfc::report::inner_loops::InnerLoop,
    wide_input: bool,
) -> Option<(f64, &'static str)> {
    let split = if wide_input { 2 * l.dots } else { 0 };
    let macs = l.macs - split;
    (macs > 0).then(|| (l.instructions as f64 / macs as f64, "MAC"))
}

/// A kernel's class as the tables name it: the emitter's class, marked where the kernel reads
/// 16-bit codes (a mixed-precision build's int16 tensors), which run their own loops.
fn class_of(k: &nfc::emit::kernel::KernelCtx) -> String {
    let class = k.class();
    if k.x.t == "i16" {
        format!("{class}, 16-bit in")
    } else {
        class
    }
}

/// The number of elements of a report shape (an array of dimensions).
fn elements(shape: &Value) -> u64 {
    shape
        .as_array()
        .map_or(0, |d| d.iter().map(|d| d.as_u64().unwrap()).product())
}

fn nfc(args: &[&str]) {
    let o = Command::new(env!("CARGO_BIN_EXE_nfc"))
        .args(args)
        .output()
        .expect("nfc");
    assert!(
        o.status.success(),
        "nfc {}: {}",
        args.join(" "),
        String::from_utf8_lossy(&o.stderr)
    );
}

/// The kernel classes of one build, from its GAP8 bare-metal ELF.
fn measure(build: &Build) -> Classes {
    let dis = &build.dis;
    let loops = nfc::report::inner_loops::inner_loops(dis, |n| {
        n.starts_with("nfc_layer_") || n.starts_with("nfc_dot8x2_") || n.starts_with("nfc_pack2_")
    });
    let step_macs = pointwise_step_macs(build);
    // per 1x1 layer, the instructions its tiles' pack calls run in the pack functions' loops
    let mut packing: BTreeMap<usize, f64> = BTreeMap::new();
    for step in &build.schedule.steps {
        let nfc::plan::schedule::Step::Kernel { layer, tile: t, .. } = step else {
            continue;
        };
        if let Some((pack, calls, nq)) = build.packing(*layer, t) {
            let per_turn = loops.get(pack).map_or(0, |l| l.instructions);
            *packing.entry(*layer).or_default() += (calls * nq * per_turn as u64) as f64;
        }
    }
    let mut classes = Classes::new();
    for (i, layer) in build.layers().iter().enumerate() {
        // gcc folds a layer's function into an identical one (the same constants) and leaves
        // a jump to it
        let own = format!("nfc_layer_{i}");
        let code = folded_into(dis, &own).unwrap_or(own);
        let Some(l) = loops.get(&code) else {
            continue;
        };
        let macs = layer["macs"].as_u64().unwrap();
        let class = class_of(&build.kernels[i]);
        let wide_input = build.kernels[i].x.t == "i16";
        let outputs = elements(&layer["output"]);
        // kernels with MACs, and the elementwise ones (one loop, counted per output element:
        // per byte stored, the 8-bit codes of these builds);
        // in pools the loop with the most work is not told apart from the edge paths by a static
        // count (an average pool's checked edge loop, with the edge function inlined, outweighs
        // its 24-instruction inside loop); rv32 counts measure them
        if macs == 0 {
            // the elementwise kernels and Resize per output element; a global pool per input
            // element (its 4-way sums count as 4 MACs, a scalar loop adds one element a turn)
            // (16-bit codes store 2 bytes an element: they are left out)
            let wide = wide_input || build.kernels[i].y.t == "i16";
            let counted = match class.as_str() {
                _ if wide => None,
                "mul" | "add" | "table" | "resize" => {
                    l.per_unit(false).map(|(per, _)| (per, outputs, "element"))
                }
                "global avg pool" => {
                    let sums = l.macs.max(1) as f64;
                    Some((
                        l.instructions as f64 / sums,
                        elements(&layer["input"]),
                        "input",
                    ))
                }
                _ => None,
            };
            if let Some((per, work, unit)) = counted {
                let e = classes.entry(class).or_insert((0.0, 0.0, 0, unit));
                e.0 += per * work as f64;
                e.1 += work as f64;
                e.2 += 1;
            }
            continue;
        }
        // a depthwise window row is a 4-way product with a zero weight: its loop is counted by
        // the outputs it stores times the real MACs of one output
        let per_unit = if class.contains("depthwise") && l.stores > 0 {
            let per_output = macs as f64 / outputs as f64;
            Some((
                l.instructions as f64 / (l.stores as f64 * per_output),
                "MAC",
            ))
        } else {
            real_per_mac(l, wide_input)
        };
        let Some((per, unit)) = per_unit else {
            continue;
        };
        // a 1x1 layer's tiles of a shape with a step function (`nfc_dot8x2_*`) count that
        // function's loop and the loop of its pack function (`nfc_pack2_*`, once per pixel pair
        // of every item), the others the layer's own (its general 4-channel step)
        let mut sum = per * macs as f64 + packing.get(&i).copied().unwrap_or(0.0);
        for (f, &m) in step_macs.get(&i).into_iter().flatten() {
            // a step over fewer than 4 input channels has no loop left (gcc writes its two or
            // three turns out): all its code is straight-line, which `step_epilogues` counts
            let step_per = loops
                .get(f)
                .map_or(0.0, |l| real_per_mac(l, wide_input).map_or(0.0, |(p, _)| p));
            sum += (step_per - per) * m as f64;
        }
        let e = classes.entry(class).or_insert((0.0, 0.0, 0, unit));
        e.0 += sum;
        e.1 += macs as f64;
        e.2 += 1;
    }
    classes
}

/// The 1x1 step path's static instructions per output outside the MAC loop, per form of the
/// step function ("finishing": it requantizes and stores its 16 outputs; "sums": it returns the
/// sums and the caller's loop requantizes them, once per channel): per call, the caller's loop
/// around the call and the step function's straight-line code (saving registers, the sums or
/// the requantization, returning), plus for the sums form 8 turns of the caller's
/// requantization loop, over the 16 outputs of a call; and per pack call (one per pixel pair of
/// an item) the pack function's straight-line code and the pixel-pair loop's own instructions;
/// weighted by the outputs of the tiles each form runs. Returns form -> (instructions per
/// output, outputs).
fn step_epilogues(build: &Build) -> BTreeMap<&'static str, (f64, u64)> {
    use nfc::report::inner_loops::{call_sites, straight_line};
    let dis = &build.dis;
    let calls = call_sites(dis, |n| n.starts_with("nfc_layer_"));
    let straight = straight_line(dis, |n| {
        n.starts_with("nfc_dot8x2_") || n.starts_with("nfc_pack2_")
    });
    let span = |r: (usize, usize)| (r.1 - r.0) as u64;
    let mut out: BTreeMap<&'static str, (f64, u64)> = BTreeMap::new();
    for step in &build.schedule.steps {
        let nfc::plan::schedule::Step::Kernel { layer, tile: t, .. } = step else {
            continue;
        };
        let Some(f) = build.step_of(*layer, t) else {
            continue;
        };
        let own = format!("nfc_layer_{layer}");
        let caller = folded_into(dis, &own).unwrap_or(own);
        let site = &calls[&caller];
        // the keeping form's first tile skips the partial sums' loads the count includes
        use nfc::emit::StepForm;
        let form = match f.form {
            StepForm::Sums => "sums",
            StepForm::Keep => "keeping the partial sums",
            StepForm::Finish { partial: true, .. } => "finishing after partial sums",
            StepForm::Finish { .. } => "finishing",
        };
        let caller_requantizes = if f.form.finishes() {
            0
        } else {
            8 * site.nested
        };
        let per_call = straight[&f.name] + site.instructions + caller_requantizes;
        // the outputs of the tile's groups of 8 channels, the step's
        let outputs = span(t.channels) / 8 * 8 * span(t.rows) * build.kernels[*layer].ow as u64;
        // per pack call, the pack function's straight-line code and the pixel-pair loop's own
        let pack = build.packing(*layer, t).map_or(0.0, |(pack, calls, _)| {
            (calls * (straight[pack] + site.enclosing) as u64) as f64
        });
        let e = out.entry(form).or_default();
        e.0 += per_call as f64 / 16.0 * outputs as f64 + pack;
        e.1 += outputs;
    }
    for e in out.values_mut() {
        e.0 /= e.1 as f64;
    }
    out
}

/// The step functions of a build, and the MACs they run of all its 1x1 MACs.
fn step_coverage(build: &Build) -> (usize, u64, u64) {
    let covered = pointwise_step_macs(build)
        .values()
        .flat_map(|m| m.values())
        .sum();
    let all = build
        .layers()
        .iter()
        .filter(|l| l["class"] == "Pointwise")
        .map(|l| l["macs"].as_u64().unwrap())
        .sum();
    (build.steps.len(), covered, all)
}

/// The function that `own` was folded into: the target of the one jump its body is, if so.
fn folded_into(dis: &str, own: &str) -> Option<String> {
    let header = format!("<{own}>:\n");
    let body = &dis[dis.find(&header)? + header.len()..];
    let body = &body[..body.find("\n\n").unwrap_or(body.len())];
    let lines: Vec<&str> = body.lines().collect();
    let last = lines.last()?;
    (lines.len() <= 2 && (last.contains("\tjr\t") || last.contains("\tj\t")))
        .then(|| {
            last.rsplit_once('<')?
                .1
                .split(['>', '+'])
                .next()
                .map(String::from)
        })
        .flatten()
        .filter(|target| target != own && target.starts_with("nfc_layer_"))
}

/// Per 1x1 layer, the MACs of its tiles per step function (by name) that runs them.
fn pointwise_step_macs(build: &Build) -> BTreeMap<usize, BTreeMap<String, u64>> {
    let mut out: BTreeMap<usize, BTreeMap<String, u64>> = BTreeMap::new();
    for step in &build.schedule.steps {
        let nfc::plan::schedule::Step::Kernel { layer, tile: t, .. } = step else {
            continue;
        };
        if let Some(f) = build.step_of(*layer, t) {
            let macs = nfc::emit::step_macs(t, build.kernels[*layer].ow) as u64;
            *out.entry(*layer)
                .or_default()
                .entry(f.name.clone())
                .or_default() += macs;
        }
    }
    out
}

/// The static core balance of the GAP8 1x1 form over a build's pointwise kernel steps: per tile,
/// the busiest core's channel-columns over the mean, weighted by MACs (1.0: every core has the
/// same work). A tile a step function runs is split as the kernel does
/// (`nfc::emit::steps::tile_split`: row segments x chunks of the 8-channel groups, its item the
/// largest chunk and, in the last chunk, the channels beyond whole groups); the others in items
/// of 4 channels x a row x the column segments of `nfc_column_split`. Without `split`, whole
/// rows: one segment per row, one chunk (the tiles of the step functions) or 4 channels.
fn pointwise_balance(build: &Build, split: bool) -> f64 {
    let span = |r: (usize, usize)| (r.1 - r.0) as u64;
    let (mut weighted, mut total) = (0.0, 0.0);
    for step in &build.schedule.steps {
        let nfc::plan::schedule::Step::Kernel { layer, tile: t, .. } = step else {
            continue;
        };
        let l = &build.layers()[*layer];
        if l["class"] != "Pointwise" {
            continue;
        }
        let (nc, nr, nk) = (span(t.channels), span(t.rows), span(t.in_channels));
        let ow = build.kernels[*layer].ow as u64;
        let packed = build.packing(*layer, t).is_some();
        let (items, cs, item) = if packed {
            let (cs, gs) = if split {
                let (cs, gs) = nfc::emit::steps::tile_split(&build.kernels[*layer], t);
                (cs as u64, gs as u64)
            } else {
                (1, 1)
            };
            (nr * cs * gs, cs, 8 * (nc / 8).div_ceil(gs) + nc % 8)
        } else {
            let items = nc.div_ceil(4) * nr;
            let cs = if split {
                nfc::plan::core_split::column_split(items, ow)
            } else {
                1
            };
            (items * cs, cs, nc.min(4))
        };
        let busiest = items.div_ceil(8) * ow.div_ceil(cs) * item;
        let mean = (nc * nr * ow) as f64 / 8.0;
        let work = (nc * nr * ow * nk) as f64;
        weighted += busiest as f64 / mean * work;
        total += work;
    }
    weighted / total
}

/// A lower bound on the cluster cycles of the counted kernel classes: every layer of a class
/// (fused depthwise layers too, at their class's count) does its work at the class's
/// instructions per unit, 8 cores at 1 instruction per cycle, the 1x1 layers times their static
/// core balance. It leaves out what the inner loops do not count (requantization epilogues,
/// edges, forks, DMA waits) and the classes without a count (average pools, copies): the
/// figure the whole-network target (10 M cycles) is to be read against, not a
/// measurement. Returns the bound and its parts per class.
fn inner_loop_bound(build: &Build, classes: &Classes, balance: f64) -> (f64, String) {
    let mut work: BTreeMap<String, f64> = BTreeMap::new();
    for (i, layer) in build.layers().iter().enumerate() {
        let class = class_of(&build.kernels[i]);
        let Some(&(_, _, _, unit)) = classes.get(&class) else {
            continue;
        };
        let w = match unit {
            "MAC" => layer["macs"].as_u64().unwrap(),
            "input" => elements(&layer["input"]),
            _ => elements(&layer["output"]),
        };
        *work.entry(class).or_default() += w as f64;
    }
    let mut total = 0.0;
    let mut parts = Vec::new();
    for (class, w) in work {
        let (sum, weight, _, _) = classes[&class];
        let per_unit = sum / weight;
        let factor = if class == "1x1 conv" { balance } else { 1.0 };
        let cycles = w * per_unit / 8.0 * factor;
        total += cycles;
        parts.push(format!("{class} {:.2} M", cycles / 1e6));
    }
    (total, parts.join(", "))
}

fn main() {
    let shared = common::shared();
    let model = shared.join("models/nanoflownet.onnx");
    let pairs = shared.join("data/pairs");
    let work = std::env::temp_dir().join(format!("nfc-bench-gap8-{}", std::process::id()));
    let mut current = serde_json::Map::new();
    // the third build keeps tensors in int16 (`--int16 auto`, as `tests/quantization.rs`'s
    // mixed method): its 16-bit kernels' loops against the 8-bit form of the same class
    let builds = [
        ("30 KB", "int8-30k", vec![]),
        ("256 KB", "int8-256k", vec!["--l2", "262144"]),
        (
            "30 KB, mixed",
            "mixed-30k",
            vec!["--int16", "auto", "--target-sqnr", "31"],
        ),
    ];
    let mut sixteen = Vec::new();
    for (label, dir, extra) in builds {
        let build = work.join(dir);
        let mut args = vec![
            "compile",
            model.to_str().unwrap(),
            "-o",
            build.to_str().unwrap(),
            "--calib",
            pairs.to_str().unwrap(),
            "--input-norm",
            "128,128",
            "-q",
        ];
        args.extend(extra);
        nfc(&args);
        let loaded = Build::load(&build);
        let classes = measure(&loaded);
        if label.ends_with("mixed") {
            sixteen = classes
                .iter()
                .filter(|(class, _)| class.ends_with("16-bit in"))
                .map(|(class, &(w, n, layers, unit))| (class.clone(), w / n, layers, unit))
                .collect();
            let balance = pointwise_balance(&loaded, true);
            let (bound, parts) = inner_loop_bound(&loaded, &classes, balance);
            println!(
                "L2 = {label}: inner-loop bound of the counted classes on 8 cores at 1 instruction/cycle: {:.2} M cycles ({parts})",
                bound / 1e6
            );
            continue;
        }
        let balance = pointwise_balance(&loaded, true);
        let (steps, covered, all) = step_coverage(&loaded);
        println!(
            "L2 = {label}: {steps} 1x1 tile shapes with a step function run {:.1}% of the 1x1 MACs ({covered} of {all})",
            100.0 * covered as f64 / all as f64
        );
        println!(
            "L2 = {label}: static core balance of the 1x1 form (busiest core / mean, MAC-weighted): one item a row {:.3}, with the kernel's split {balance:.3}",
            pointwise_balance(&loaded, false),
        );
        let (bound, parts) = inner_loop_bound(&loaded, &classes, balance);
        println!(
            "L2 = {label}: inner-loop bound of the counted classes on 8 cores at 1 instruction/cycle: {:.2} M cycles ({parts})",
            bound / 1e6
        );
        let epilogues = step_epilogues(&loaded);
        let mut extra = 0.0;
        for (form, &(per, outputs)) in &epilogues {
            println!(
                "L2 = {label}: 1x1 step path outside the MAC loop, {form} form: {per:.2} instructions per output ({outputs} outputs)"
            );
            extra += per * outputs as f64 / 8.0 * balance;
        }
        println!(
            "L2 = {label}: the bound with the step path's per-output instructions: {:.2} M cycles",
            (bound + extra) / 1e6
        );
        current.insert(
            label.to_string(),
            classes
                .iter()
                .map(|(k, &(w, n, layers, unit))| {
                    (
                        k.clone(),
                        json!({"per_unit": w / n, "unit": unit, "layers": layers}),
                    )
                })
                .collect::<serde_json::Map<_, _>>()
                .into(),
        );
    }
    let current = Value::Object(current);
    let base = common::baseline("gap8_form_baseline.json", &current);
    println!(
        "GAP8 kernel form (make gap8-bare, .insn Xpulp), shared NanoFlowNet: static instructions of\n\
         the hottest inner loop per MAC, weighted by the layers' MACs (elementwise kernels: per\n\
         output element, weighted by outputs); 8 cores at I per unit reach at most 8 / I units\n\
         per cycle\n"
    );
    for (budget, classes) in current.as_object().unwrap() {
        println!("L2 = {budget}");
        println!(
            "  {:<16} {:>6} {:>9} {:>9} {:>8}  per   bound after",
            "class", "layers", "before", "after", "ratio"
        );
        for (class, c) in classes.as_object().unwrap() {
            let after = c["per_unit"].as_f64().unwrap();
            let unit = c["unit"].as_str().unwrap();
            let before = base[budget][class]["per_unit"].as_f64();
            println!(
                "  {:<16} {:>6} {:>9} {:>9.2} {:>8}  {unit:<5} {:.2} {unit}/cycle",
                class,
                c["layers"],
                before.map_or("-".into(), |b| format!("{b:.2}")),
                after,
                before.map_or("-".into(), |b| format!("{:.3}", after / b)),
                8.0 / after,
            );
        }
    }
    println!(
        "\nL2 = 30 KB, mixed (--int16 auto --target-sqnr 31): kernels reading 16-bit codes, against\n\
         the 8-bit form of the same class at 30 KB in this run"
    );
    println!(
        "  {:<28} {:>6} {:>9} {:>9} {:>8}  per",
        "class", "layers", "8-bit", "16-bit", "ratio"
    );
    for (class, per, layers, unit) in sixteen {
        let base = class.trim_end_matches(", 16-bit in");
        let eight = current["30 KB"][base]["per_unit"].as_f64();
        println!(
            "  {class:<28} {layers:>6} {:>9} {per:>9.2} {:>8}  {unit}",
            eight.map_or("-".into(), |b| format!("{b:.2}")),
            eight.map_or("-".into(), |b| format!("{:.2}", per / b)),
        );
    }
    let _ = std::fs::remove_dir_all(&work);
}
