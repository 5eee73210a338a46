//! Instructions per MAC (convolutions) and per output element (the other kernels; a global pool
//! per input element) of the shared
//! NanoFlowNet at the deployment budgets on the rv32-qemu backend, per kernel class, against the
//! counts of the scalar kernels before the kernel work of issue 6 (`benches/rv32_baseline.json`).
//!
//! Instruction counts under `qemu -icount shift=0` are exact and the same on every run and
//! machine for the same build, so the baseline is a file rather than a second build in the same
//! run. `cargo bench --bench rv32` (needs ../shared or NFC_SHARED, riscv64-unknown-elf-gcc,
//! picolibc and qemu-system-riscv32). NFC_BENCH_WRITE_BASELINE=1 rewrites the baseline file
//! with this run's counts.

mod common;

use std::collections::BTreeMap;
use std::process::Command;

use serde_json::{Value, json};

/// Per kernel class: (kernel instructions, MACs, output elements, layers).
type Classes = BTreeMap<String, (u64, u64, u64, u64)>;

fn classes(m: &Value, plan: &Value) -> Classes {
    let mut c = Classes::new();
    for (l, p) in m["layers"]
        .as_array()
        .unwrap()
        .iter()
        .zip(plan.as_array().unwrap())
    {
        let kernel = l["kernel"].as_u64().unwrap();
        if kernel == 0 {
            continue;
        }
        let class = l["class"].as_str().unwrap();
        // a global pool is measured per element it reads, every other kernel per one it writes
        let shape = if class == "global avg pool" {
            "input"
        } else {
            "output"
        };
        let out: u64 = p[shape]
            .as_array()
            .unwrap()
            .iter()
            .map(|d| d.as_u64().unwrap())
            .product();
        let e = c.entry(class.to_string()).or_default();
        e.0 += kernel;
        e.1 += l["macs"].as_u64().unwrap();
        e.2 += out;
        e.3 += 1;
    }
    c
}

/// Instructions per MAC where the class has MACs, else per output element.
fn per_unit(instr: u64, macs: u64, elements: u64) -> (f64, &'static str) {
    if macs > 0 {
        (instr as f64 / macs as f64, "MAC")
    } else {
        (instr as f64 / elements.max(1) as f64, "element")
    }
}

fn main() {
    let shared = common::shared();
    let root = common::root();
    let model = shared.join("models/nanoflownet.onnx");
    let pairs = shared.join("data/pairs");
    let work = std::env::temp_dir().join(format!("nfc-bench-rv32-{}", std::process::id()));
    let build = work.join("build");
    let one = work.join("pairs/00-astronaut");
    std::fs::create_dir_all(&one).unwrap();
    for f in ["frame0.pgm", "frame1.pgm"] {
        std::fs::copy(pairs.join("00-astronaut").join(f), one.join(f)).unwrap();
    }
    let nfc = env!("CARGO_BIN_EXE_nfc");
    let run = |args: &[&str]| {
        let o = Command::new(nfc).args(args).output().expect("nfc");
        assert!(
            o.status.success(),
            "nfc {}: {}{}",
            args.join(" "),
            String::from_utf8_lossy(&o.stdout),
            String::from_utf8_lossy(&o.stderr)
        );
    };
    run(&[
        "compile",
        model.to_str().unwrap(),
        "-o",
        build.to_str().unwrap(),
        "--calib",
        pairs.to_str().unwrap(),
        "--input-norm",
        "128,128",
    ]);
    run(&[
        "verify",
        build.to_str().unwrap(),
        "--inputs",
        work.join("pairs").to_str().unwrap(),
        "--backend",
        "rv32",
    ]);
    let report: Value =
        serde_json::from_str(&std::fs::read_to_string(build.join("report.json")).unwrap()).unwrap();
    let m = &report["rv32_instructions"];
    let now = classes(m, &report["layers"]);
    let current = json!({
        "what": "kernel instructions per class of the shared NanoFlowNet, deployment budgets, sample 00-astronaut",
        "macs": m["macs"],
        "total": m["total"],
        "kernels": m["kernels"],
        "dma": m["dma"],
        "classes": now.iter().map(|(k, v)| (k.clone(), json!({"instructions": v.0, "macs": v.1, "elements": v.2, "layers": v.3}))).collect::<serde_json::Map<_, _>>(),
    });
    // the baseline records the commit whose kernels it measured
    let commit = Command::new("git")
        .args(["rev-parse", "--short", "HEAD"])
        .current_dir(&root)
        .output()
        .map(|o| String::from_utf8_lossy(&o.stdout).trim().to_string())
        .unwrap_or_default();
    let mut recorded = current.clone();
    recorded["kernels_of_commit"] = json!(commit);
    let base = common::baseline("rv32_baseline.json", &recorded);
    assert_eq!(
        base["macs"], current["macs"],
        "the baseline is of another network or plan; regenerate it at the baseline commit"
    );
    println!(
        "rv32-qemu, shared NanoFlowNet at the deployment budgets, sample 00-astronaut: kernel instructions\n\
         (plain RV32IMAC, all 8 cores' shares; an upper bound on GAP8 core work, not GAP8 cycles)\n"
    );
    println!(
        "{:<16} {:>6} {:>12} {:>12} {:>9} {:>9} {:>12}  per",
        "class", "layers", "before", "after", "before/u", "after/u", "after/before"
    );
    for (class, &(instr, macs, elements, layers)) in &now {
        let before = base["classes"][class]["instructions"].as_u64();
        let (after_u, unit) = per_unit(instr, macs, elements);
        let before_u = before.map(|b| per_unit(b, macs, elements).0);
        println!(
            "{:<16} {:>6} {:>12} {:>12} {:>9} {:>9.2} {:>12}  {unit}",
            class,
            layers,
            before.map_or("-".into(), |b| b.to_string()),
            instr,
            before_u.map_or("-".into(), |b| format!("{b:.2}")),
            after_u,
            before.map_or("-".into(), |b| format!("{:.3}", instr as f64 / b as f64)),
        );
    }
    let (bt, at) = (
        base["total"].as_u64().unwrap(),
        current["total"].as_u64().unwrap(),
    );
    let macs = current["macs"].as_u64().unwrap();
    println!(
        "\nwhole inference: before {bt} instructions ({:.2} per MAC), after {at} ({:.2} per MAC): {:.3}x\n\
         kernels: before {}, after {}; DMA copies: before {}, after {}",
        bt as f64 / macs as f64,
        at as f64 / macs as f64,
        at as f64 / bt as f64,
        base["kernels"],
        current["kernels"],
        base["dma"],
        current["dma"]
    );
    let _ = std::fs::remove_dir_all(&work);
}
