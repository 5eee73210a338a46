//! Timing by simulation of the step table: the time the emitted schedule takes on GAP8's three
//! resources under the plan's cost model, walked the way the runtime walks it.
//!
//! Core 0 issues the steps in order, `step_cycles` each. A transfer waits for its tokens, then
//! queues on its engine (the cluster DMA or the micro-DMA), which completes its transfers one
//! after another, each taking `bytes / rate + set-up`; an engine holds at most [`DMA_QUEUE`]
//! transfers, as the GAP8 runtime does, so issuing one more first waits for its oldest. A kernel
//! waits for its tokens, then releases the cores (the layer's fork for its first kernel, a
//! barrier for a later one when core 0 issued or waited for anything first), core 0 issues the
//! kernel's deferred transfers after their tokens ([`super::release`]), and the kernel holds the cluster for its
//! end barrier and its share of the layer's compute (its output and input-channel fraction of
//! the layer's work at the class's rate); the walk resumes when it ends. Layers are not barriers: a
//! layer's time runs from the walk reaching its first step to the walk reaching the next layer's;
//! the inference ends when every transfer is complete. The makespan is what nfc reports as `cycles_sim`; `cycles_serial` is
//! the same steps with nothing overlapped. The per-layer formula (`cycles_est`) stays the tiler's
//! objective.

use serde::{Deserialize, Serialize};

use super::schedule::{Engine, Schedule, Step, Waits};
use super::tile::Geometry;
use super::{Plan, PlanError};
use crate::quant::QGraph;
use crate::target::{CostModel, DMA_QUEUE, KernelClass};

/// What ran on a resource from `start` to `end` (cycles since the inference began).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Busy {
    /// the cluster's cores (a kernel), the cluster DMA or the micro-DMA
    pub resource: Resource,
    /// the step
    pub step: usize,
    /// first cycle
    pub start: f64,
    /// cycle after the last
    pub end: f64,
}

/// A resource of the simulation.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub enum Resource {
    /// the 8 cluster cores, running one kernel at a time
    Cores,
    /// the cluster DMA (L2 <-> L1)
    ClusterDma,
    /// the micro-DMA (L3/flash <-> L2)
    MicroDma,
}

/// The simulated times of one schedule.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Timing {
    /// per layer: simulated cycles from the layer's first step to the end of its last transfer
    pub layer_sim: Vec<f64>,
    /// per layer: the cycles of its steps one after another
    pub layer_serial: Vec<f64>,
    /// the makespan of the whole inference
    pub cycles_sim: f64,
    /// every step one after another
    pub cycles_serial: f64,
    /// what each resource did when
    pub busy: Vec<Busy>,
}

/// The cycles of one step alone on its resource.
fn duration(cm: &CostModel, geos: &[Option<Geometry>], step: &Step) -> f64 {
    match step {
        Step::Dma {
            engine,
            moved,
            strides,
            ..
        } => match engine {
            Engine::Cluster => cm.dma_cycles(*moved as u64, 1),
            Engine::Micro => cm.l3_cycles(*moved as u64, 1, strides.chunks as u64),
        },
        Step::Kernel { layer, tile, .. } => {
            let Some(g) = geos.get(*layer).and_then(|g| g.as_ref()) else {
                return cm.launch_cycles;
            };
            let [oc, oh, _] = g.output;
            let span = |(a, b): (usize, usize)| (b - a) as f64;
            let mut share = span(tile.channels) * span(tile.rows) / (oc * oh).max(1) as f64;
            if !g.channelwise {
                share *= span(tile.in_channels) / g.input[0].max(1) as f64;
            }
            let factor = g.tile_factor(
                cm,
                span(tile.channels) as usize,
                span(tile.rows) as usize,
                span(tile.in_channels) as usize,
            );
            cm.launch_cycles + g.compute_cycles(cm) * share * factor
        }
    }
}

/// One layer's compute under a cost model: what [`run`] charges its kernels for their work.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct LayerWork {
    /// per kernel class: its kernels' compute cycles (their share of the layer's work at the
    /// class's rate, times the tile factor; without the launch)
    pub compute: Vec<(KernelClass, f64)>,
    /// the layer's steps (transfers and kernels), each walked by core 0
    pub steps: usize,
    /// of them, kernels (each ending at a barrier)
    pub kernels: usize,
    /// per kernel class: its kernels' output units ([`Geometry::output_units`]), shared and
    /// factored as the compute is
    pub units: Vec<(KernelClass, f64)>,
}

/// The compute of every layer of schedule `s` under `cm`, by kernel class.
pub fn layer_work(cm: &CostModel, geos: &[Option<Geometry>], s: &Schedule) -> Vec<LayerWork> {
    super::prefetch::layer_ranges(s)
        .into_iter()
        .map(|(start, end)| {
            let mut w = LayerWork {
                steps: end - start,
                ..LayerWork::default()
            };
            for step in &s.steps[start..end] {
                let Step::Kernel { layer, .. } = step else {
                    continue;
                };
                w.kernels += 1;
                let Some(g) = geos.get(*layer).and_then(|g| g.as_ref()) else {
                    continue;
                };
                let c = duration(cm, geos, step) - cm.launch_cycles;
                // the compute scales with the work, the units with it: the same share and factor
                let whole = g.compute_cycles(cm);
                let u = if whole > 0.0 {
                    g.output_units() * c / whole
                } else {
                    0.0
                };
                for (list, v) in [(&mut w.compute, c), (&mut w.units, u)] {
                    match list.iter_mut().find(|(k, _)| *k == g.class) {
                        Some(e) => e.1 += v,
                        None => list.push((g.class, v)),
                    }
                }
            }
            w
        })
        .collect()
}

/// Core 0's block of a kernel, as a fraction of the busiest core's. The kernels split a tile's
/// rows x channels (or groups of them) into blocks of ceil(n / 8), core 0 taking the last
/// (`nfc_share`); the measured rates are the cluster's over whole layers, the busiest core's
/// pace, so a kernel takes the time of a full block and core 0 has the rest of it to issue the
/// deferred transfers in. Counted on rows x channels, the split most kernels use.
fn core0_block(step: &Step) -> f64 {
    let Step::Kernel { tile, .. } = step else {
        return 1.0;
    };
    let n = (tile.rows.1 - tile.rows.0) * (tile.channels.1 - tile.channels.0);
    let per = n.div_ceil(8).max(1);
    n.saturating_sub(7 * per) as f64 / per as f64
}

/// Simulates schedule `s` of plan `plan` under the plan's cost model.
pub fn simulate(q: &QGraph, plan: &Plan, s: &Schedule) -> Result<Timing, PlanError> {
    let (_, geos) = super::geometries(q)?;
    Ok(run(&plan.target.cost, &geos, s))
}

/// The state of the simulated walk: the issuing core's clock and the DMA engines.
struct Walk {
    clock: f64,
    /// when each engine is free
    free: [f64; 2],
    /// completion time of every step issued so far
    done: Vec<f64>,
    /// completion times of each engine's transfers still in flight, oldest first
    queued: [std::collections::VecDeque<f64>; 2],
}

impl Walk {
    /// Waits for the tokens `w`.
    fn wait(&mut self, w: Waits) {
        for m in [w.cluster, w.micro].into_iter().flatten() {
            self.clock = self.clock.max(self.done[m]);
        }
    }

    /// Core 0 decodes and issues transfer `n` (`d` cycles on its engine) and `t` records it;
    /// returns the cycles it adds to the serial time.
    fn issue(&mut self, t: &mut Timing, cm: &CostModel, n: usize, engine: Engine, d: f64) -> f64 {
        self.clock += cm.step_cycles;
        let (resource, start) = self.transfer(n, engine, d);
        t.busy.push(Busy {
            resource,
            step: n,
            start,
            end: start + d,
        });
        d + cm.step_cycles
    }

    /// Queues transfer `n` on `engine`, taking `d` cycles on it; returns when it starts.
    fn transfer(&mut self, n: usize, engine: Engine, d: f64) -> (Resource, f64) {
        let e = usize::from(engine == Engine::Micro);
        // a full queue: the walk first waits for the engine's oldest transfer
        let clock = self.clock;
        self.queued[e].retain(|&end| end > clock);
        if self.queued[e].len() >= DMA_QUEUE {
            self.clock = self.clock.max(self.queued[e].pop_front().unwrap_or(0.0));
        }
        let from = self.clock.max(self.free[e]);
        self.free[e] = from + d;
        self.done[n] = from + d;
        self.queued[e].push_back(from + d);
        ([Resource::ClusterDma, Resource::MicroDma][e], from)
    }
}

/// Simulates schedule `s` under `cm`, with the kernels' geometries by layer.
pub fn run(cm: &CostModel, geos: &[Option<Geometry>], s: &Schedule) -> Timing {
    let mut t = Timing::default();
    let mut walk = Walk {
        clock: 0.0,
        free: [0.0; 2],
        done: vec![0.0; s.steps.len()],
        queued: Default::default(),
    };
    let deferred = super::release::deferred(s);
    // the transfers a kernel issues after its release, skipped where the table has them
    let later = super::release::deferred_flags(s);
    let ranges = super::prefetch::layer_ranges(s);
    let mut began = 0.0;
    for (l, &(start, end)) in ranges.iter().enumerate() {
        let mut serial = 0.0;
        let mut forked = false;
        let mut run = start;
        for n in start..end {
            if later[n] {
                continue;
            }
            walk.wait(s.waits.get(n).copied().unwrap_or_default());
            let d = duration(cm, geos, &s.steps[n]);
            match &s.steps[n] {
                // core 0 decodes and issues it, the other cores waiting
                Step::Dma { engine, .. } => serial += walk.issue(&mut t, cm, n, *engine, d),
                Step::Kernel { .. } => {
                    // the release: the layer's fork for its first kernel, else a barrier
                    // when core 0 issued or waited for anything first
                    let waits = s.waits.get(n).copied().unwrap_or_default();
                    let sync = if !forked {
                        forked = true;
                        cm.fork_cycles
                    } else if run < n - deferred[n] || waits != Waits::default() {
                        cm.release_cycles
                    } else {
                        0.0
                    };
                    walk.clock += sync + cm.step_cycles;
                    serial += sync + cm.step_cycles + d;
                    let release = walk.clock;
                    // core 0 issues the deferred transfers while the others compute, then its
                    // own block of the kernel, the last and smallest
                    for m in n - deferred[n]..n {
                        let Step::Dma { engine, .. } = &s.steps[m] else {
                            continue;
                        };
                        let dm = duration(cm, geos, &s.steps[m]);
                        walk.wait(s.waits.get(m).copied().unwrap_or_default());
                        serial += walk.issue(&mut t, cm, m, *engine, dm);
                    }
                    let issuing = walk.clock - release;
                    let work = d - cm.launch_cycles;
                    let from = release;
                    walk.clock = release
                        + (issuing + work * core0_block(&s.steps[n])).max(work)
                        + cm.launch_cycles;
                    walk.done[n] = walk.clock;
                    t.busy.push(Busy {
                        resource: Resource::Cores,
                        step: n,
                        start: from,
                        end: walk.clock,
                    });
                    run = n + 1;
                }
            }
        }
        // a layer's time runs until the walk reaches the next layer (the last one's until every
        // transfer is done: the inference ends with a wait for all)
        if l + 1 == ranges.len() {
            walk.clock = walk.clock.max(walk.free[0]).max(walk.free[1]);
        }
        t.layer_sim.push(walk.clock - began);
        t.layer_serial.push(serial);
        began = walk.clock;
    }
    t.cycles_sim = walk.clock;
    t.cycles_serial = t.layer_serial.iter().sum();
    t
}
