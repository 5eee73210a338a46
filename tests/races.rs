//! The dependency tokens and the race checker: the emitted schedules are race-free and overlap
//! as the simulation says; hand-made and mutated schedules with a missing wait are rejected; the
//! runtime before tokens (a wait for everything before each kernel, nothing before a transfer)
//! raced on the cross-engine chains.

mod common;

use nfc::plan::races::races_named;
use nfc::plan::schedule::{Engine, KernelTile, Region, Schedule, Space, Step, Strides, Waits};
use nfc::plan::{self, simulate};
use nfc::target::{Budgets, Target};

fn region(space: Space, offset: usize, bytes: usize) -> Region {
    Region {
        space,
        offset,
        bytes,
    }
}

fn dma(engine: Engine, from: Region, to: Region) -> Step {
    Step::Dma {
        engine,
        from,
        to,
        moved: from.bytes,
        strides: Strides::contiguous(from.bytes),
        tensor: None,
        store: false,
    }
}

fn kernel(reads: Vec<Region>, writes: Region) -> Step {
    Step::Kernel {
        layer: 0,
        tile: KernelTile {
            rows: (0, 1),
            channels: (0, 1),
            in_channels: (0, 1),
            in_rows: (0, 1),
            first: true,
            last: true,
            input: reads[0].offset,
            input2: None,
            weights: 0,
            output: writes.offset,
            acc: None,
        },
        reads,
        writes,
    }
}

fn schedule(steps: Vec<Step>, waits: Vec<Waits>) -> Schedule {
    Schedule {
        steps,
        waits,
        layer_start: vec![0],
        ..Schedule::default()
    }
}

const NONE: Waits = Waits {
    cluster: None,
    micro: None,
};

/// An L3 tile through staging into L1, then a kernel on it: each wait is needed.
#[test]
fn hand_made_schedules_with_a_missing_wait_are_rejected() {
    let (l3, st, l1) = (
        region(Space::L3, 0, 64),
        region(Space::L2, 100, 64),
        region(Space::L1, 0, 64),
    );
    let steps = vec![
        dma(Engine::Micro, l3, st),
        dma(Engine::Cluster, st, l1),
        kernel(vec![l1], region(Space::L1, 64, 16)),
        // the next tile's L3 leg overwrites the staging range the cluster leg read
        dma(Engine::Micro, region(Space::L3, 64, 64), st),
    ];
    let good = vec![
        NONE,
        Waits {
            micro: Some(0),
            ..NONE
        },
        Waits {
            cluster: Some(1),
            ..NONE
        },
        NONE,
    ];
    let names = ["layer"];
    assert_eq!(
        races_named(&names, &schedule(steps.clone(), good.clone()), 10),
        Vec::<String>::new()
    );
    // the cluster leg does not wait for the micro-DMA leg that fills its source
    let mut w = good.clone();
    w[1] = NONE;
    let r = races_named(&names, &schedule(steps.clone(), w), 10);
    assert!(
        r.iter()
            .any(|m| m.starts_with("step 1 ") && m.contains("wait for step 0")),
        "{r:?}"
    );
    // the kernel does not wait for the transfer that fills its input
    let mut w = good.clone();
    w[2] = NONE;
    let r = races_named(&names, &schedule(steps.clone(), w), 10);
    assert!(r.iter().any(|m| m.starts_with("step 2 ")), "{r:?}");
    // without the kernel's wait, the next L3 leg would also overwrite staging the cluster leg
    // may still be reading
    let mut w = good.clone();
    w[2] = NONE;
    let r = races_named(&names, &schedule(steps.clone(), w), 10);
    assert!(r.iter().any(|m| m.starts_with("step 3 ")), "{r:?}");
    // a token must name an earlier transfer of its engine
    let mut w = good;
    w[2] = Waits {
        micro: Some(1),
        ..NONE
    };
    let r = races_named(&names, &schedule(steps, w), 10);
    assert!(
        r.iter().any(|m| m.contains("not an earlier micro-DMA")),
        "{r:?}"
    );
}

fn layer_names(q: &nfc::quant::QGraph) -> Vec<&str> {
    q.layers.iter().map(|l| l.name.as_str()).collect()
}

fn deployment(l2: usize) -> Target {
    Target::gap8(Budgets {
        l2,
        ..Budgets::DEPLOYMENT
    })
}

/// Dropping any one wait of the NanoFlowNet schedule, deferring a transfer past the kernel that
/// waits for it, or moving a transfer before the kernel that reads the buffer it overwrites, is
/// a race the checker reports.
#[test]
fn mutated_nanoflownet_schedules_are_rejected() {
    let Some(q) = common::nanoflownet_q() else {
        return;
    };
    let names = layer_names(&q);
    let p = plan::plan(&q, &deployment(30_000), Default::default()).unwrap();
    let s = plan::schedule::build(&q, &p).unwrap();
    assert!(races_named(&names, &s, 1).is_empty());
    let mut dropped = 0;
    for n in 0..s.steps.len() {
        for engine in [Engine::Cluster, Engine::Micro] {
            let mut m = s.clone();
            let w = &mut m.waits[n];
            let slot = match engine {
                Engine::Cluster => &mut w.cluster,
                Engine::Micro => &mut w.micro,
            };
            if slot.take().is_none() {
                continue;
            }
            dropped += 1;
            let r = races_named(&names, &m, 1);
            assert!(
                !r.is_empty(),
                "dropping the {engine:?} wait of step {n} went unnoticed"
            );
        }
    }
    // defer the transfers from the last one a kernel waits for up to the kernel (when no
    // other kernel is between): the cores would start on its bytes
    let mut deferred = 0;
    for k in 0..s.steps.len() {
        let w = s.waits[k];
        let Some(t) = w.cluster.max(w.micro) else {
            continue;
        };
        if !matches!(s.steps[k], Step::Kernel { .. })
            || (t..k).any(|n| matches!(s.steps[n], Step::Kernel { .. }))
        {
            continue;
        }
        let mut m = s.clone();
        m.deferred[t..k].iter_mut().for_each(|d| *d = true);
        deferred += 1;
        assert!(
            !races_named(&names, &m, 1).is_empty(),
            "deferring steps {t}..{k} past the kernel that waits for step {t} went unnoticed"
        );
    }
    assert!(deferred > 100, "{deferred}");
    // move each transfer that follows a kernel it conflicts with to just before that kernel
    let access: Vec<_> = s.steps.iter().map(plan::access::Access::of).collect();
    let mut moved = 0;
    for n in 1..s.steps.len() {
        let Some(k) = (0..n).rev().find(|&k| access[k].engine.is_none()) else {
            continue;
        };
        let same_layer = s.layer_start.partition_point(|&x| x <= k)
            == s.layer_start.partition_point(|&x| x <= n);
        if access[n].engine.is_none() || !same_layer || !access[n].conflicts(&access[k]) {
            continue;
        }
        let mut order: Vec<usize> = (0..s.steps.len()).collect();
        order.remove(n);
        order.insert(k, n);
        let at: Vec<usize> = {
            let mut at = vec![0; order.len()];
            for (i, &o) in order.iter().enumerate() {
                at[o] = i;
            }
            at
        };
        let remap = |t: Option<usize>| t.map(|t| at[t]);
        let m = Schedule {
            steps: order.iter().map(|&o| s.steps[o].clone()).collect(),
            waits: order
                .iter()
                .map(|&o| Waits {
                    cluster: remap(s.waits[o].cluster),
                    micro: remap(s.waits[o].micro),
                })
                .collect(),
            // the moved transfer is issued where it now stands, before the kernel
            deferred: order.iter().map(|&o| o != n && s.deferred[o]).collect(),
            ..s.clone()
        };
        moved += 1;
        assert!(
            !races_named(&names, &m, 1).is_empty(),
            "moving step {n} before kernel {k} went unnoticed"
        );
    }
    eprintln!("{dropped} single waits dropped and {moved} transfers moved: every one a race");
    assert!(dropped > 1000 && moved > 100, "{dropped} {moved}");
}

/// The runtime before tokens waited for every transfer before each kernel and for nothing
/// before a transfer: on NanoFlowNet's schedule that races wherever a transfer on one engine
/// reads what the other engine's transfer just wrote (the L3 -> staging -> L1 and L1 ->
/// staging -> L3 chains).
#[test]
fn the_wait_all_runtime_races_on_cross_engine_chains() {
    let Some(q) = common::nanoflownet_q() else {
        return;
    };
    let names = layer_names(&q);
    for l2 in [30_000usize, 262_144] {
        let p = plan::plan(&q, &deployment(l2), Default::default()).unwrap();
        let mut s = plan::schedule::build(&q, &p).unwrap();
        // the last transfer started on each engine; that runtime also waited for everything at
        // the end of each layer
        let mut last: [Option<usize>; 2] = [None, None];
        for (n, st) in s.steps.iter().enumerate() {
            let all = Waits {
                cluster: last[0],
                micro: last[1],
            };
            s.waits[n] = match st {
                Step::Kernel { .. } => all,
                Step::Dma { .. } if s.layer_start.contains(&n) => all,
                Step::Dma { .. } => NONE,
            };
            if let Step::Dma { engine, .. } = st {
                last[usize::from(*engine == Engine::Micro)] = Some(n);
            }
        }
        let r = races_named(&names, &s, usize::MAX);
        let chains = r
            .iter()
            .filter(|m| {
                (m.contains("cluster-DMA transfer") && m.contains("micro-DMA transfer"))
                    && !m.contains("kernel")
            })
            .count();
        eprintln!(
            "L2 {l2}: the wait-all runtime has {} races, {chains} of them cross-engine transfer pairs",
            r.len()
        );
        assert!(chains >= 20, "{chains}");
    }
}

/// The runtime's queue depth and the simulation's are one number.
#[test]
fn the_simulated_queue_depth_is_the_runtimes() {
    let header = std::fs::read_to_string(common::root().join("runtime-c/nfc_runtime.h")).unwrap();
    let line = format!("#define NFC_DMA_QUEUE {}", nfc::target::DMA_QUEUE);
    assert!(
        header.lines().any(|l| l.trim() == line),
        "{line} not in nfc_runtime.h"
    );
}

/// The emitted schedule is race-free and its simulated time is close to the per-layer
/// estimate and well below the serial time, at every L2 budget.
#[test]
fn nanoflownet_schedules_overlap_as_estimated() {
    let Some(q) = common::nanoflownet_q() else {
        return;
    };
    let names = layer_names(&q);
    let mut rows = Vec::new();
    for l2 in [30_000usize, 65_536, 131_072, 262_144] {
        let p = plan::plan(&q, &deployment(l2), Default::default()).unwrap();
        let s = plan::schedule::build(&q, &p).unwrap();
        let r = races_named(&names, &s, 5);
        assert!(r.is_empty(), "L2 {l2}: {}", r.join("\n"));
        let t = simulate::simulate(&q, &p, &s).unwrap();
        let bound = p.totals.compute_bound_cycles;
        eprintln!(
            "L2 {l2:>7}: estimate {:.0} ({:.3}x), simulated {:.0} ({:.3}x), serial {:.0} ({:.3}x)",
            p.totals.cycles_est,
            p.totals.cycles_est / bound,
            t.cycles_sim,
            t.cycles_sim / bound,
            t.cycles_serial,
            t.cycles_serial / bound
        );
        assert!(
            (t.cycles_sim / p.totals.cycles_est - 1.0).abs() <= 0.05,
            "L2 {l2}: simulated {} vs estimate {}",
            t.cycles_sim,
            p.totals.cycles_est
        );
        assert!(t.cycles_sim < t.cycles_serial);
        // the next layer's first weights stream in while the current layer computes: loads of a
        // layer's constant blocks that sit in an earlier layer's steps
        let early = s
            .steps
            .iter()
            .enumerate()
            .filter(|(n, st)| {
                let Step::Dma { from, .. } = st else {
                    return false;
                };
                let range = s.layer_start.partition_point(|&x| x <= *n) - 1;
                from.space == Space::Flash
                    && s.blocks
                        .iter()
                        .any(|b| b.offset == from.offset && b.layer > range)
            })
            .count();
        eprintln!("           {early} constant loads issued during an earlier layer");
        assert!(early > 10, "{early}");
        rows.push(t.cycles_sim / bound);
    }
    assert!(rows[0] <= 1.25, "deployment budgets: {}x", rows[0]);
    assert!(rows[3] <= 1.08, "L2 = 256 KB: {}x", rows[3]);
}
