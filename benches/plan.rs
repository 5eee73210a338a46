//! Planning benchmark: NanoFlowNet (quantized once) planned at the deployment budgets and at
//! L2 = 256 KB, with and without fusion; median wall time of the planner alone, plus the
//! schedule build and its replay check.
//!
//! `cargo bench --bench plan` (needs ../shared or NFC_SHARED).

mod common;

use std::time::Instant;

use nfc::plan::{self, schedule};
use nfc::target::{Budgets, Target};

fn main() {
    let shared = common::shared();
    let model = shared.join("models/nanoflownet.onnx");
    let norm = nfc::io::InputNorm {
        mean: 128.0,
        scale: 128.0,
    };
    let g = nfc::load_model(&model, &Default::default()).expect("load");
    let samples =
        nfc::quant::calibrate::load_samples(&shared.join("data/pairs/00-astronaut"), &g, norm)
            .expect("sample");
    let stats = nfc::quant::calibrate::collect(&g, &samples).expect("stats");
    let opts = nfc::quant::QuantOptions {
        method: nfc::quant::Method::Percentile(99.99),
        input_norm: Some(norm),
        int16: Default::default(),
    };
    let (q, _) = nfc::quant::quantize(&g, &stats, &Default::default(), &opts).expect("quantize");
    for l2 in [30_000usize, 262_144] {
        for fusion in [true, false] {
            let target = Target::gap8(Budgets {
                l2,
                ..Budgets::DEPLOYMENT
            });
            let times: Vec<f64> = (0..5)
                .map(|_| {
                    let t = Instant::now();
                    std::hint::black_box(
                        plan::plan(&q, &target, plan::PlanOptions { fusion }).expect("plan"),
                    );
                    t.elapsed().as_secs_f64()
                })
                .collect();
            let p = plan::plan(&q, &target, plan::PlanOptions { fusion }).expect("plan");
            let t = Instant::now();
            let s = schedule::build(&q, &p).unwrap();
            let problems = schedule::violations(&q, &p, &s);
            let t_sched = t.elapsed().as_secs_f64();
            println!(
                "L2 {l2:>7} fusion {fusion:<5}: plan {:6.1} ms (median of 5), schedule {} steps built and checked in {:5.1} ms ({} problems); {:.3}x the compute bound",
                common::median(times) * 1e3,
                s.steps.len(),
                t_sched * 1e3,
                problems.len(),
                p.totals.cycles_est / p.totals.compute_bound_cycles
            );
        }
    }
}
