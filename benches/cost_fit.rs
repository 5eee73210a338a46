//! Cost model v3's fit, regenerated: NanoFlowNet-s compiled at 30 KB and 256 KB of L2 (cost
//! model v2's plans), run on nfc's GAP8 cluster simulator (`nfc verify --backend gap8`),
//! `plan::fit` from v2's rates with v3's mechanisms, and the result printed as the fields of
//! `target::COST_MODEL_V3` with each build's estimate against the simulated cycles (under the
//! checked-in v3 and the new fit). After a kernel or runtime change: run it, paste the fields,
//! and `tests/gap8_sim.rs` `cost_model_v3_is_the_simulators_fit` agrees again.
//! `cargo bench --bench cost_fit` (needs riscv64-unknown-elf-gcc).

mod common;

use std::path::Path;
use std::process::Command;

use nfc::report::gap8::MeasuredBuild;
use nfc::target::{COST_MODEL_V2, COST_MODEL_V3, CostModel, KernelClass};

fn nfc(args: &[&str]) {
    let o = Command::new(env!("CARGO_BIN_EXE_nfc"))
        .args(args)
        .output()
        .expect("nfc");
    assert!(
        o.status.success(),
        "nfc {args:?}: {}{}",
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    );
}

/// Compiles NanoFlowNet-s into `build` with `extra` and runs it on the simulator.
fn measured(build: &Path, extra: &[&str]) -> MeasuredBuild {
    let root = common::root();
    let frames = root.join("examples/frames");
    let (b, f) = (build.to_str().unwrap(), frames.to_str().unwrap());
    let model = root.join("examples/nanoflownet-s.onnx");
    let mut args = vec!["compile", model.to_str().unwrap(), "-o", b, "--calib", f];
    args.extend_from_slice(&["--input-norm", "128,128", "--quiet", "--cost-model", "v2"]);
    args.extend_from_slice(extra);
    nfc(&args);
    nfc(&["verify", b, "--inputs", f, "--backend", "gap8"]);
    MeasuredBuild::read(build).expect("the simulated build")
}

/// Estimate / simulated, and the layers above 1 % outside 20 %.
fn accuracy(cm: &CostModel, b: &MeasuredBuild) -> (f64, usize, usize) {
    let t = nfc::plan::simulate::run(cm, &b.geos, &b.schedule);
    let sim: u64 = b.layers.iter().sum();
    let large: Vec<(f64, u64)> = t
        .layer_sim
        .iter()
        .copied()
        .zip(b.layers.iter().copied())
        .filter(|&(_, g)| g * 100 >= sim)
        .collect();
    let outside = large
        .iter()
        .filter(|&&(e, g)| (e / g as f64 - 1.0).abs() > 0.2)
        .count();
    (t.cycles_sim / sim as f64, outside, large.len())
}

fn main() {
    let work = std::env::temp_dir().join(format!("nfc-bench-cost-fit-{}", std::process::id()));
    let builds = [
        measured(&work.join("l2-30000"), &[]),
        measured(&work.join("l2-256000"), &["--l2", "256000"]),
    ];
    let runs: Vec<_> = builds.iter().map(MeasuredBuild::measured).collect();
    let start = nfc::plan::fit::start(&COST_MODEL_V3, &COST_MODEL_V2);
    let mut fit = nfc::plan::fit::fit(&start, &runs);
    println!("fitted fields of COST_MODEL_V3:");
    for c in KernelClass::RATED {
        let unit = fit.unit_cycles(c);
        if let Some(rate) = fit.rate_mut(c) {
            print!("  {c:?}: {rate}");
        }
        if unit > 0.0 {
            print!(" + {unit} cycles per output unit");
        }
        println!();
    }
    println!(
        "  step_cycles: {}, launch_cycles: {}",
        fit.step_cycles, fit.launch_cycles
    );
    for (b, name) in builds.iter().zip(["30 KB", "256 KB"]) {
        for (cm, which) in [(&COST_MODEL_V3, "checked-in v3"), (&fit, "this fit")] {
            let (ratio, outside, large) = accuracy(cm, b);
            println!(
                "NanoFlowNet-s {name}, {which}: estimate / simulated {ratio:.3}, {outside} of {large} layers above 1 % outside 20 %"
            );
        }
    }
    std::fs::remove_dir_all(&work).ok();
}
