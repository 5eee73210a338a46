//! Static inner-loop instructions per MAC of the GAP8 kernel form, per kernel class with MACs
//! (per output element for the elementwise Mul, Add, tables and Resize, per input element for
//! the global average pool), for the shared NanoFlowNet at the deployment budgets and at
//! L2 = 256 KB: `make gap8-bare` (Debian's riscv64-unknown-elf-gcc, the GAP8 instructions as
//! `.insn` encodings), `objdump -d`, and per kernel function its hottest innermost loop
//! (`nfc::report::inner_loops`), weighted by each layer's MACs (or elements); the static
//! core balance of the 1x1 form's split; and from both an inner-loop bound on the cluster
//! cycles of the counted classes (`inner_loop_bound`). A 1x1 layer with a step function for its usual tile
//! shape (`nfc_layer_K_dot8x2`) counts that function's loop (it does about 97% of the layer's
//! MACs; the remainder tiles' general 4x2 step is left out). This is the proxy for the cluster's
//! MAC/cycle where no cycle-level simulator is at hand: RI5CY issues about one instruction per
//! cycle, so 8 cores at I instructions per MAC reach at most 8 / I MAC/cycle.
//!
//! Static counts are the same on every machine for the same compiler, so "before" is a file:
//! `benches/gap8_form_baseline.json` (NFC_BENCH_WRITE_BASELINE=1 rewrites it with this run's
//! counts). Its 1x1 and depthwise rows are the GAP8 form before issue 17's kernels (commit
//! 981f6a5); its elementwise, Resize and global-pool rows the form of commit e99b997, the first
//! that counted them. `cargo bench --bench gap8_form` (needs ../shared or NFC_SHARED and the
//! RISC-V gcc).

mod common;

use std::collections::BTreeMap;
use std::path::Path;
use std::process::Command;

use serde_json::{Value, json};

/// Per kernel class: (weighted instructions, weight, layers, weight unit).
type Classes = BTreeMap<String, (f64, f64, usize, &'static str)>;

/// What the measures read of one build directory, loaded once.
struct Build<'a> {
    dir: &'a Path,
    /// per layer, the emitter's kernel context (its class, its input type)
    kernels: Vec<nfc::emit::kernel::KernelCtx>,
    report: Value,
    schedule: nfc::plan::schedule::Schedule,
}

impl<'a> Build<'a> {
    fn load(dir: &'a Path) -> Self {
        let text = |f: &str| std::fs::read_to_string(dir.join(f)).unwrap();
        let q = nfc::quant::QGraph::load(&dir.join("model.nfc.json")).expect("model.nfc.json");
        let families = nfc::ops::classify_all(&q).expect("families");
        let kernels = (0..q.layers.len())
            .map(|i| nfc::emit::kernel::kernel(&q, i, &families[i]))
            .collect();
        Build {
            dir,
            kernels,
            report: serde_json::from_str(&text("report.json")).unwrap(),
            schedule: serde_json::from_str(&text("schedule.json")).unwrap(),
        }
    }

    fn layers(&self) -> &[Value] {
        self.report["layers"].as_array().unwrap()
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
    let make = Command::new("make")
        .arg("-C")
        .arg(build.dir)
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
        .arg(build.dir.join("gap8-bare/nfc.elf"))
        .output()
        .expect("objdump");
    let dis = String::from_utf8_lossy(&dis.stdout).into_owned();
    let loops = nfc::report::inner_loops::inner_loops(&dis, |n| n.starts_with("nfc_layer_"));
    let mut classes = Classes::new();
    for (i, layer) in build.layers().iter().enumerate() {
        // a step function of the layer's own (`nfc_layer_{i}_dot8x2`: the 1x1 loop of the
        // usual tile, where its MACs are) where it has one, else the layer's function
        // (gcc folds identical step functions of layers with the same shapes into one: the one
        // the layer's function calls)
        let own = format!("nfc_layer_{i}");
        let helper = step_function_called(&dis, &own).and_then(|f| loops.get(&f));
        let Some(l) = helper.or_else(|| loops.get(&own)) else {
            continue;
        };
        let macs = layer["macs"].as_u64().unwrap();
        let class = build.kernels[i].class();
        let outputs = elements(&layer["output"]);
        // kernels with MACs, and the elementwise ones (one loop, counted per output element:
        // per byte stored, the 8-bit codes of these builds);
        // in pools the loop with the most work is not told apart from the edge paths by a static
        // count (an average pool's checked edge loop, with the edge function inlined, outweighs
        // its 24-instruction inside loop); rv32 counts measure them
        if macs == 0 {
            // the elementwise kernels and Resize per output element; a global pool per input
            // element (its 4-way sums count as 4 MACs, a scalar loop adds one element a turn)
            let counted = match class.as_str() {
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
        let per_unit = if class.ends_with("depthwise") && l.stores > 0 {
            let per_output = macs as f64 / outputs as f64;
            Some((
                l.instructions as f64 / (l.stores as f64 * per_output),
                "MAC",
            ))
        } else {
            l.per_unit(true)
        };
        let Some((per, unit)) = per_unit else {
            continue;
        };
        let weight = macs as f64;
        let e = classes.entry(class).or_insert((0.0, 0.0, 0, unit));
        e.0 += per * weight;
        e.1 += weight;
        e.2 += 1;
    }
    classes
}

/// The step function (`nfc_layer_*_dot8x2`) the disassembled function `own` calls, if any.
fn step_function_called(dis: &str, own: &str) -> Option<String> {
    let header = format!("<{own}>:");
    let body = &dis[dis.find(&header)? + header.len()..];
    let body = &body[..body.find(">:\n").unwrap_or(body.len())];
    body.lines().find_map(|line| {
        let name = line.rsplit_once('<')?.1.split(['>', '+']).next()?;
        name.ends_with("_dot8x2").then(|| name.to_string())
    })
}

/// `nfc_column_split` of `runtime/nfc_kernels.h`: the column segments the GAP8 1x1 form splits
/// each row of `items` into.
fn column_split(items: u64, width: u64) -> u64 {
    let (mut best, mut best_cost) = (1, items.div_ceil(8) * width);
    let mut cs = 2;
    while cs <= 8 && width / cs >= 2 {
        let cost = (items * cs).div_ceil(8) * width.div_ceil(cs);
        if cost < best_cost {
            (best, best_cost) = (cs, cost);
        }
        cs *= 2;
    }
    best
}

/// The static core balance of the GAP8 1x1 form over a build's pointwise kernel steps: per tile,
/// the busiest core's columns of 4 channels (8 in a layer's usual tile, `main_pointwise_tiles`)
/// over the mean of its real channels, weighted by MACs (1.0: every core has the same work);
/// with `split`, the column segments the kernel chooses, else whole rows.
fn pointwise_balance(build: &Build, split: bool) -> f64 {
    let main: BTreeMap<usize, [usize; 2]> =
        nfc::emit::main_pointwise_tiles(&build.schedule, &build.kernels)
            .into_iter()
            .collect();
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
        // the width: the last dimension of a layer's shape
        let width = |f: &str| l[f].as_array().unwrap().last().unwrap().as_u64().unwrap();
        let (ow, w) = (width("output"), width("input"));
        let usual = main.get(layer) == Some(&[nk as usize, (span(t.in_rows) * w) as usize])
            && build.kernels[*layer].x.t != "i16";
        let group = if usual { 8 } else { 4 };
        let items = nc.div_ceil(group) * nr;
        let cs = if split { column_split(items, ow) } else { 1 };
        let busiest = (items * cs).div_ceil(8) * ow.div_ceil(cs) * group;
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
        let class = build.kernels[i].class();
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
    for (label, extra) in [("30 KB", vec![]), ("256 KB", vec!["--l2", "262144"])] {
        let build = work.join(label.replace(' ', ""));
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
        let balance = pointwise_balance(&loaded, true);
        println!(
            "L2 = {label}: static core balance of the 1x1 form (busiest core / mean, MAC-weighted): whole rows {:.3}, with the column split {balance:.3}",
            pointwise_balance(&loaded, false),
        );
        let (bound, parts) = inner_loop_bound(&loaded, &classes, balance);
        println!(
            "L2 = {label}: inner-loop bound of the counted classes on 8 cores at 1 instruction/cycle: {:.2} M cycles ({parts})",
            bound / 1e6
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
    let _ = std::fs::remove_dir_all(&work);
}
