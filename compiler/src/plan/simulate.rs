//! Timing by simulation of the step table: the time the emitted schedule takes on GAP8's three
//! resources under the plan's cost model, walked the way the runtime walks it.
//!
//! One core issues the steps in order. A transfer waits for its tokens, then queues on its engine
//! (the cluster DMA or the micro-DMA), which completes its transfers one after another, each
//! taking `bytes / rate + set-up`; an engine holds at most [`DMA_QUEUE`] transfers, as the GAP8
//! runtime does, so issuing one more first waits for its oldest. A kernel waits for its tokens, then holds the cluster for the
//! fork and its share of the layer's compute (its output and input-channel fraction of the
//! layer's work at the class's rate); the walk resumes when it ends. Layers are not barriers: a
//! layer's time runs from the walk reaching its first step to the walk reaching the next layer's;
//! the inference ends when every transfer is complete. The makespan is what nfc reports as `cycles_sim`; `cycles_serial` is
//! the same steps with nothing overlapped. The per-layer formula (`cycles_est`) stays the tiler's
//! objective.

use serde::{Deserialize, Serialize};

use super::schedule::{Engine, Schedule, Step};
use super::tile::Geometry;
use super::{Plan, PlanError};
use crate::quant::QGraph;
use crate::target::{CostModel, DMA_QUEUE};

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
        Step::Dma { engine, moved, .. } => match engine {
            Engine::Cluster => cm.dma_cycles(*moved as u64, 1),
            Engine::Micro => cm.l3_cycles(*moved as u64, 1),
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
            cm.launch_cycles + g.compute_cycles(cm) * share
        }
    }
}

/// Simulates schedule `s` of plan `plan` under the plan's cost model.
pub fn simulate(q: &QGraph, plan: &Plan, s: &Schedule) -> Result<Timing, PlanError> {
    let (_, geos) = super::geometries(q)?;
    Ok(run(&plan.target.cost, &geos, s))
}

/// Simulates schedule `s` under `cm`, with the kernels' geometries by layer.
pub fn run(cm: &CostModel, geos: &[Option<Geometry>], s: &Schedule) -> Timing {
    let mut t = Timing::default();
    let mut clock = 0.0f64;
    let mut free = [0.0f64; 2];
    let mut done = vec![0.0f64; s.steps.len()];
    // completion times of each engine's transfers still in flight, oldest first
    let mut queued: [std::collections::VecDeque<f64>; 2] = Default::default();
    let ranges = super::prefetch::layer_ranges(s);
    let mut began = 0.0;
    for (l, &(start, end)) in ranges.iter().enumerate() {
        let mut serial = 0.0;
        for n in start..end {
            let w = s.waits.get(n).copied().unwrap_or_default();
            for m in [w.cluster, w.micro].into_iter().flatten() {
                clock = clock.max(done[m]);
            }
            // the executor decodes and issues the step on one core
            clock += cm.step_cycles;
            let d = duration(cm, geos, &s.steps[n]);
            serial += d + cm.step_cycles;
            let (resource, from) = match &s.steps[n] {
                Step::Dma { engine, .. } => {
                    let e = usize::from(*engine == Engine::Micro);
                    // a full queue: the walk first waits for the engine's oldest transfer
                    queued[e].retain(|&end| end > clock);
                    if queued[e].len() >= DMA_QUEUE {
                        clock = clock.max(queued[e].pop_front().unwrap_or(0.0));
                    }
                    let from = clock.max(free[e]);
                    free[e] = from + d;
                    done[n] = from + d;
                    queued[e].push_back(from + d);
                    let r = [Resource::ClusterDma, Resource::MicroDma][e];
                    (r, from)
                }
                Step::Kernel { .. } => {
                    let from = clock;
                    clock += d;
                    done[n] = clock;
                    (Resource::Cores, from)
                }
            };
            t.busy.push(Busy {
                resource,
                step: n,
                start: from,
                end: from + d,
            });
        }
        // a layer's time runs until the walk reaches the next layer (the last one's until every
        // transfer is done: the inference ends with a wait for all)
        if l + 1 == ranges.len() {
            clock = clock.max(free[0]).max(free[1]);
        }
        t.layer_sim.push(clock - began);
        t.layer_serial.push(serial);
        began = clock;
    }
    t.cycles_sim = clock;
    t.cycles_serial = t.layer_serial.iter().sum();
    t
}
