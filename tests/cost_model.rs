//! Cost model v2 against v1 on the shared NanoFlowNet: v2's compute bound is the kernel time the
//! cycle-level GAP8 cluster simulator measured for this network (19.6 M cycles, issue 17), the
//! schedule it plans verifies like any other, the per-step executor cost shows in the simulated
//! time, and the report gives frames/s at both L3 rates. Prints how the tiles change.

mod common;

use nfc::target::{Budgets, COST_MODEL_V1, COST_MODEL_V2, CostModel, Target};

fn build(q: &nfc::quant::QGraph, l2: usize, cm: &CostModel) -> nfc::pipeline::Backend {
    let target = Target::gap8_with(
        Budgets {
            l2,
            ..Budgets::DEPLOYMENT
        },
        cm.clone(),
    );
    nfc::pipeline::plan_and_emit(q, &target, Default::default(), "nanoflownet", None).unwrap()
}

#[test]
fn v2_replans_nanoflownet_at_the_measured_kernel_rates() {
    let Some(q) = common::nanoflownet_q() else {
        return;
    };
    for l2 in [30_000, 256_000] {
        let (v1, v2) = (build(&q, l2, &COST_MODEL_V1), build(&q, l2, &COST_MODEL_V2));
        let (t1, t2) = (&v1.plan.totals, &v2.plan.totals);
        eprintln!(
            "L2 {l2}: v1 compute bound {:.0}, estimate {:.0}, simulated {:.0}; v2 compute bound {:.0}, estimate {:.0}, simulated {:.0} ({:.2} frames/s), at L3 {:?}",
            t1.compute_bound_cycles,
            t1.cycles_est,
            t1.cycles_sim,
            t2.compute_bound_cycles,
            t2.cycles_est,
            t2.cycles_sim,
            t2.fps_est,
            t2.cycles_sim_at_l3
        );
        // the kernels' measured total on the cluster simulator: 19.6 M cycles
        assert!(
            (t2.compute_bound_cycles - 19.6e6).abs() < 0.15 * 19.6e6,
            "v2 compute bound {:.0} is not the measured 19.6 M",
            t2.compute_bound_cycles
        );
        assert!((t1.compute_bound_cycles - 5_743_512.0).abs() < 1.0);
        // every step costs the executor 300 cycles on core 0 while the other cores wait (a
        // deferred transfer's may fit in core 0's spare block of its kernel): the simulation
        // can beat the estimate only by overlap it finds, never by dropping that cost
        let deferred = nfc::plan::release::deferred_flags(&v2.schedule);
        let steps = deferred.iter().filter(|&&d| !d).count() as f64;
        assert!(
            t2.cycles_sim >= t2.compute_bound_cycles + 300.0 * steps * 0.99,
            "simulated {:.0} < compute bound {:.0} + 300 x {steps} steps",
            t2.cycles_sim,
            t2.compute_bound_cycles
        );
        // the report's frames/s at both L3 rates: the slower HyperRAM costs frames
        let at: Vec<(f64, f64)> = t2.cycles_sim_at_l3.clone();
        assert_eq!(at.iter().map(|a| a.0).collect::<Vec<_>>(), [0.17, 0.87]);
        assert!(at[0].1 >= at[1].1, "{at:?}");
        assert_eq!(at[0].1, t2.cycles_sim, "v2's own L3 rate is 0.17");
        let text = nfc::report::plan::to_text(&v2.plan);
        assert!(
            text.contains("at L3 0.17 B/cycle") && text.contains("at L3 0.87 B/cycle"),
            "{text}"
        );
        // how the tiles change
        let mut changed = Vec::new();
        for (a, b) in v1.plan.layers.iter().zip(&v2.plan.layers) {
            if a.tile != b.tile || a.fused_with != b.fused_with {
                changed.push(format!(
                    "{}: {:?} -> {:?}",
                    a.name,
                    a.tile.map(|t| (t.rows, t.channels, t.in_channels)),
                    b.tile.map(|t| (t.rows, t.channels, t.in_channels))
                ));
            }
        }
        eprintln!(
            "L2 {l2}: {} of {} layers change their tile under v2 (rows, channels, input channels); fused pairs {} under v1, {} under v2; steps {} under v1, {} under v2:\n  {}",
            changed.len(),
            v1.plan.layers.len(),
            t1.fused_pairs,
            t2.fused_pairs,
            v1.schedule.steps.len(),
            v2.schedule.steps.len(),
            changed.join("\n  ")
        );
    }
}

/// Cost model v2 takes a kernel with 16-bit operands at its class's int16 factor times its int8
/// cycles (the 1x1 and the 3x3 depthwise their own, from the GAP8 form's static counts; the
/// others twice); v1 (the design card's) has no int16 rate. On NanoFlowNet with a few int16
/// tensors: under v1 the compute bound is the int8 one, under v2 it grows by exactly those
/// factors on the layers that touch a 16-bit tensor.
#[test]
fn int16_kernels_cost_their_own_rate_under_v2() {
    use nfc::plan::tile::{Geometry, RowMap};
    use nfc::target::KernelClass;
    let narrow = Geometry {
        class: KernelClass::Pointwise,
        input: [16, 8, 8],
        in_bytes: 1,
        output: [16, 8, 8],
        out_bytes: 1,
        rows: RowMap::Window {
            extent: 1,
            stride: 1,
        },
        channelwise: false,
        weights_per_pair: 1,
        params_per_channel: 9,
        work: 16 * 16 * 64,
        head: None,
        wide: false,
    };
    let wide = Geometry {
        in_bytes: 2,
        out_bytes: 2,
        wide: true,
        ..narrow.clone()
    };
    assert_eq!(
        wide.compute_cycles(&COST_MODEL_V2),
        1.88 * narrow.compute_cycles(&COST_MODEL_V2)
    );
    assert_eq!(COST_MODEL_V2.int16_factor(KernelClass::Depthwise), 2.52);
    assert_eq!(COST_MODEL_V2.int16_factor(KernelClass::Add), 2.0);
    assert_eq!(COST_MODEL_V1.int16_factor(KernelClass::Pointwise), 1.0);
    assert_eq!(
        wide.compute_cycles(&COST_MODEL_V1),
        narrow.compute_cycles(&COST_MODEL_V1)
    );

    let Some(shared) = common::shared() else {
        return;
    };
    let g = nfc::load_model(&shared.join("models/nanoflownet.onnx"), &Default::default()).unwrap();
    let norm = nfc::io::InputNorm {
        mean: 128.0,
        scale: 128.0,
    };
    let samples =
        nfc::quant::calibrate::load_samples(&common::pairs(&shared)[0], &g, norm).unwrap();
    let stats = nfc::quant::calibrate::collect(&g, &samples).unwrap();
    let quantize = |int16: std::collections::BTreeSet<String>| {
        let opts = nfc::quant::QuantOptions {
            method: nfc::quant::Method::Percentile(99.99),
            input_norm: Some(norm),
            int16,
        };
        nfc::quant::quantize(&g, &stats, &Default::default(), &opts)
            .unwrap()
            .0
    };
    let int8 = quantize(Default::default());
    let names: std::collections::BTreeSet<String> = int8.layers[20..24]
        .iter()
        .map(|l| int8.tensors[l.output].name.clone())
        .collect();
    let mixed = quantize(names);
    assert!(mixed.tensors.iter().any(|t| t.qtype.bytes() == 2));
    let bound = |q: &nfc::quant::QGraph, cm: &CostModel| -> Vec<f64> {
        let (_, geos) = nfc::plan::geometries(q).unwrap();
        geos.iter()
            .map(|g| g.as_ref().map_or(0.0, |g| g.compute_cycles(cm)))
            .collect()
    };
    assert_eq!(bound(&mixed, &COST_MODEL_V1), bound(&int8, &COST_MODEL_V1));
    let (a, b) = (bound(&int8, &COST_MODEL_V2), bound(&mixed, &COST_MODEL_V2));
    let (_, geos) = nfc::plan::geometries(&mixed).unwrap();
    let mut wide_layers = 0;
    for ((x, y), g) in a.iter().zip(&b).zip(&geos) {
        let want = if let Some(g) = g.as_ref().filter(|g| g.wide) {
            wide_layers += 1;
            COST_MODEL_V2.int16_factor(g.class) * x
        } else {
            *x
        };
        assert!(
            (y - want).abs() <= 1e-9 * want.max(1.0),
            "{y} against {want}"
        );
    }
    assert!(wide_layers >= 4, "{wide_layers}");
    let plan = build(&mixed, 30_000, &COST_MODEL_V2).plan;
    let base = build(&int8, 30_000, &COST_MODEL_V2).plan;
    eprintln!(
        "v2 compute bound: int8 {:.0}, with {wide_layers} int16 layers {:.0}",
        base.totals.compute_bound_cycles, plan.totals.compute_bound_cycles
    );
    assert!(plan.totals.compute_bound_cycles > base.totals.compute_bound_cycles);
}
