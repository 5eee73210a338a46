//! Prefetch order and dependency tokens: turns the schedule builder's step list (every transfer
//! just before the kernel that needs it, every store just after the kernel that made it) into the
//! order the runtime overlaps, and gives each step the transfers it must wait for.
//!
//! The runtime issues steps in table order from one core: a transfer starts on its engine's queue
//! and the walk goes on; a kernel is forked to the cluster and the walk resumes when it is done.
//! So a transfer placed before kernel i runs while kernel i computes. Within each layer:
//! - a transfer moves up past as many kernels as it can, at most [`DEPTH`] (in a layer whose
//!   tiles run two layers' kernels, a fused pair or an elementwise chain, also up to `DEPTH`
//!   tiles' worth, where the simulation finds that faster), as long as it conflicts with
//!   nothing it moves past: so tile i+1's input loads while tile i computes, and an L3 tile's
//!   micro-DMA leg runs two tiles ahead and its cluster-DMA leg one (the double buffers in L1
//!   and in staging stop them going further);
//! - a transfer that stays where it is but would have to wait there for a transfer issued just
//!   before it on the other engine (the L3 leg of a store) is issued after the next kernel
//!   instead, when that is legal, so the walk does not stall before that kernel.
//!
//! Between layers, only the micro-DMA legs that open a layer (its first weights and input tile,
//! from flash or L3 into staging) move back into the previous layer's last gaps
//! (`across_layers`); everything else stays in its layer, since the L1 layouts of consecutive
//! layers overlap. Then [`waits`] gives every step its tokens: for each engine, the last transfer
//! in flight that the step conflicts with, across layers too. The runtime does not wait at a
//! layer's end (only the debug build, before it dumps a layer's outputs, and the end of the
//! inference wait for everything), so a layer's last stores overlap the next layer's start.

use super::access::Access;
use super::schedule::{Engine, Schedule, Space, Step, Waits};
use super::tile::Geometry;
use crate::target::CostModel;

/// How many kernels a transfer may move ahead of: two, so that with double-buffered L1 slots
/// and staging the micro-DMA leg of an L3 load runs two tiles ahead, its cluster-DMA leg one.
pub const DEPTH: usize = 2;

/// How far a transfer moves up.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Policy {
    /// as far as it legally can: the walk may stall on a transfer it waits for, but every
    /// stream gets its full lead (best when the pipeline must first fill: a layer's first tiles)
    Earliest,
    /// not into a gap where it must wait for a transfer issued just before it
    AvoidStalls,
}

/// The steps of one layer between kernels: `gaps[g]` are the transfers issued before kernel g
/// (`kernels[g]`); the last gap follows the last kernel.
struct Gaps<'a> {
    access: &'a [Access],
    policy: Policy,
    /// how many kernels a transfer may move ahead of
    depth: usize,
    gaps: Vec<Vec<usize>>,
    kernels: Vec<usize>,
    /// transfers held back to be issued right after the next kernel
    deferred: Vec<usize>,
}

impl Gaps<'_> {
    fn clash(&self, s: usize, others: &[usize]) -> bool {
        others
            .iter()
            .any(|&o| self.access[s].conflicts(&self.access[o]))
    }

    /// Whether transfer `s` depends on a transfer of the other engine in gap `g`.
    fn stalls_in(&self, s: usize, g: usize) -> bool {
        self.gaps[g]
            .iter()
            .any(|&o| self.access[s].must_wait_for(&self.access[o]))
    }

    /// Places transfer `s`, which comes after everything placed so far.
    fn place_transfer(&mut self, s: usize) {
        if self.clash(s, &self.deferred) {
            // stays behind the deferred transfers it conflicts with
            self.deferred.push(s);
            return;
        }
        let cur = self.gaps.len() - 1;
        // the earliest gap it can move to without passing a step it conflicts with (and, when
        // avoiding stalls, without landing next to a transfer it must wait for)
        let mut best = cur;
        let mut g = cur;
        while g > 0 && cur - (g - 1) <= self.depth {
            let passes_kernel = self.access[s].conflicts(&self.access[self.kernels[g - 1]]);
            if passes_kernel || self.clash(s, &self.gaps[g]) {
                break;
            }
            g -= 1;
            if self.policy == Policy::Earliest || !self.stalls_in(s, g) {
                best = g;
            }
        }
        if best == cur && self.stalls_in(s, cur) {
            // would stall the walk: issue it after the next kernel instead, if that is legal
            // (decided when the kernel comes)
            self.deferred.push(s);
            return;
        }
        self.gaps[best].push(s);
    }

    /// Places kernel `k`: the deferred transfers it conflicts with go before it, the others
    /// right after it.
    fn place_kernel(&mut self, k: usize) {
        let mut after = std::mem::take(&mut self.deferred);
        // the deferred transfers up to the last one the kernel conflicts with go before it (in
        // their order), the rest right after it
        let before = after
            .iter()
            .rposition(|&d| self.access[d].conflicts(&self.access[k]))
            .map_or(0, |i| i + 1);
        let last = self.gaps.last_mut().expect("a gap");
        last.extend(after.drain(..before));
        self.kernels.push(k);
        self.gaps.push(after);
    }

    fn finish(mut self) -> Vec<usize> {
        let deferred = std::mem::take(&mut self.deferred);
        self.gaps.last_mut().expect("a gap").extend(deferred);
        let mut order = Vec::new();
        for (g, gap) in self.gaps.iter().enumerate() {
            order.extend(gap);
            if let Some(&k) = self.kernels.get(g) {
                order.push(k);
            }
        }
        order
    }
}

/// Reorders the steps of every layer into prefetch order (see the module comment) and sets
/// `s.waits`. Each layer takes whichever placement policy (and, where a tile runs several
/// kernels, depth) the simulation of its steps under `cm` finds faster (the first on a tie), so
/// the choice is the emitted code's time, not a guess.
pub fn reorder(s: &mut Schedule, cm: &CostModel, geos: &[Option<Geometry>]) {
    let access: Vec<Access> = s.steps.iter().map(Access::of).collect();
    let mut order = Vec::with_capacity(s.steps.len());
    for (start, end) in layer_ranges(s) {
        let mut best: Option<(f64, Vec<usize>)> = None;
        // a layer that runs several layers' kernels per tile (a fused pair, an elementwise
        // chain) may also let its transfers move DEPTH tiles ahead rather than DEPTH kernels
        let mut kernel_layers: Vec<usize> = (start..end)
            .filter_map(|n| match &s.steps[n] {
                Step::Kernel { layer, .. } => Some(*layer),
                Step::Dma { .. } => None,
            })
            .collect();
        kernel_layers.sort_unstable();
        kernel_layers.dedup();
        let depths = if kernel_layers.len() > 1 {
            vec![DEPTH, DEPTH * kernel_layers.len()]
        } else {
            vec![DEPTH]
        };
        let tries = depths.iter().flat_map(|&d| {
            [Policy::AvoidStalls, Policy::Earliest]
                .into_iter()
                .map(move |p| (p, d))
        });
        for (policy, depth) in tries {
            let candidate = layer_order(&access, (start, end), policy, depth);
            let trial_access: Vec<Access> = candidate.iter().map(|&n| access[n].clone()).collect();
            let mut trial = Schedule {
                steps: candidate.iter().map(|&n| s.steps[n].clone()).collect(),
                layer_start: vec![0],
                ..Schedule::default()
            };
            settle(&mut trial, &trial_access);
            let cycles = super::simulate::run(cm, geos, &trial).cycles_sim;
            if best.as_ref().is_none_or(|(c, _)| cycles < *c) {
                best = Some((cycles, candidate));
            }
        }
        order.extend(best.map(|b| b.1).unwrap_or_default());
    }
    // the steps and their accesses in the new order, each computed once
    let mut placed: Vec<Option<_>> = std::mem::take(&mut s.steps)
        .into_iter()
        .zip(access)
        .map(Some)
        .collect();
    let (steps, mut access): (Vec<Step>, Vec<Access>) = order
        .iter()
        .map(|&n| placed[n].take().expect("each step placed once"))
        .unzip();
    s.steps = steps;
    across_layers(s, &mut access);
    settle(s, &access);
}

/// Sets `s.waits` and `s.deferred` for steps with accesses `access`: the tokens of the table's
/// order decide which transfers are deferred ([`super::release::decide`]), and the tokens are
/// then those of the order the executor issues in, where a kernel's deferred transfers follow
/// it. (Transfers keep their order among themselves, so a token still means its engine's queue
/// up to it.)
fn settle(s: &mut Schedule, access: &[Access]) {
    s.waits = waits_of(access);
    s.deferred = super::release::decide(s);
    let order: Vec<usize> = super::release::issue_order(s)
        .into_iter()
        .map(|(n, _)| n)
        .collect();
    let issued: Vec<Access> = order.iter().map(|&n| access[n].clone()).collect();
    let at_issue = waits_of(&issued);
    let table = |t: Option<usize>| t.map(|p| order[p]);
    for (p, &n) in order.iter().enumerate() {
        s.waits[n] = Waits {
            cluster: table(at_issue[p].cluster),
            micro: table(at_issue[p].micro),
        };
    }
}

/// Moves the micro-DMA legs that open a layer (its first weights and input tile, flash or L3 to
/// staging, before its first kernel) back into the previous layer, ahead of up to [`DEPTH`] of
/// its last kernels, where they conflict with nothing they pass and land in no gap where they
/// must wait for a transfer on the other engine. Staging is laid out from opposite ends on
/// consecutive layers (`schedule::Builder::staged`), which is what usually leaves them room.
/// The moved steps become part of the previous layer's range of the table.
/// `access` is the steps' accesses, kept in the same order.
fn across_layers(s: &mut Schedule, access: &mut Vec<Access>) {
    for l in 1..s.layer_start.len() {
        let (prev, start) = (s.layer_start[l - 1], s.layer_start[l]);
        let end = s.layer_start.get(l + 1).copied().unwrap_or(s.steps.len());
        let mut n = start;
        while n < end && access[n].engine.is_some() {
            let opening_load = matches!(
                &s.steps[n],
                Step::Dma { engine: Engine::Micro, from, .. }
                    if matches!(from.space, Space::Flash | Space::L3)
            );
            let target = if opening_load {
                earliest_slot(access, prev, n)
            } else {
                None
            };
            if let Some(at) = target {
                let step = s.steps.remove(n);
                s.steps.insert(at, step);
                let a = access.remove(n);
                access.insert(at, a);
                // one step fewer in layer l, one more in layer l - 1
                s.layer_start[l] += 1;
            }
            n += 1;
        }
    }
}

/// The earliest position before one of the last [`DEPTH`] kernels in `lo..n` that transfer `n`
/// can move to: it passes nothing it conflicts with, and the gap it lands in (back to the kernel
/// before) holds no transfer on the other engine it depends on.
fn earliest_slot(access: &[Access], lo: usize, n: usize) -> Option<usize> {
    let mut best = None;
    let mut kernels = 0;
    let mut p = n;
    while p > lo && kernels < DEPTH {
        p -= 1;
        if access[n].conflicts(&access[p]) {
            break;
        }
        if access[p].engine.is_none() {
            kernels += 1;
            // the gap before kernel p: back to the previous kernel
            let gap = (lo..p)
                .rev()
                .take_while(|&q| access[q].engine.is_some())
                .any(|q| access[n].must_wait_for(&access[q]));
            if !gap {
                best = Some(p);
            }
        }
    }
    best
}

/// The order of steps `start..end` (one layer) under `policy`, transfers moving ahead of at most
/// `depth` kernels.
fn layer_order(
    access: &[Access],
    (start, end): (usize, usize),
    policy: Policy,
    depth: usize,
) -> Vec<usize> {
    let mut gaps = Gaps {
        access,
        policy,
        depth,
        gaps: vec![Vec::new()],
        kernels: Vec::new(),
        deferred: Vec::new(),
    };
    for n in start..end {
        if access[n].engine.is_none() {
            gaps.place_kernel(n);
        } else {
            gaps.place_transfer(n);
        }
    }
    gaps.finish()
}

/// `[start, end)` of every layer's steps.
pub fn layer_ranges(s: &Schedule) -> Vec<(usize, usize)> {
    (0..s.layer_start.len())
        .map(|l| {
            let end = s.layer_start.get(l + 1).copied().unwrap_or(s.steps.len());
            (s.layer_start[l], end)
        })
        .collect()
}

/// The transfers in flight at one point of the walk, per engine in issue order.
#[derive(Default)]
pub struct InFlight {
    queues: [Vec<usize>; 2],
}

fn queue(e: Engine) -> usize {
    match e {
        Engine::Cluster => 0,
        Engine::Micro => 1,
    }
}

impl InFlight {
    /// Marks transfer `n` on engine `e` and every earlier one on it complete.
    pub fn wait(&mut self, e: Engine, n: usize) {
        self.queues[queue(e)].retain(|&m| m > n);
    }

    /// Applies a step's waits.
    pub fn apply(&mut self, w: &Waits) {
        if let Some(n) = w.cluster {
            self.wait(Engine::Cluster, n);
        }
        if let Some(n) = w.micro {
            self.wait(Engine::Micro, n);
        }
    }

    /// Issues transfer `n` on engine `e`.
    pub fn start(&mut self, e: Engine, n: usize) {
        self.queues[queue(e)].push(n);
    }

    /// Every transfer still in flight.
    pub fn all(&self) -> impl Iterator<Item = usize> + '_ {
        self.queues.iter().flatten().copied()
    }
}

/// The tokens of every step: per engine, the last transfer in flight it must wait for. Layers
/// are not barriers: a layer's last stores may still be in flight while the next layer starts,
/// and whatever the next layer's steps conflict with, they wait for.
pub fn waits(s: &Schedule) -> Vec<Waits> {
    waits_of(&s.steps.iter().map(Access::of).collect::<Vec<_>>())
}

/// [`waits`] of steps given by their accesses, in step order.
fn waits_of(access: &[Access]) -> Vec<Waits> {
    let mut waits = vec![Waits::default(); access.len()];
    let mut flight = InFlight::default();
    for n in 0..access.len() {
        let mut w = Waits::default();
        for m in flight.all() {
            if access[n].must_wait_for(&access[m]) {
                let slot = match access[m].engine {
                    Some(Engine::Cluster) => &mut w.cluster,
                    _ => &mut w.micro,
                };
                *slot = Some(slot.map_or(m, |x: usize| x.max(m)));
            }
        }
        flight.apply(&w);
        if let Some(e) = access[n].engine {
            flight.start(e, n);
        }
        waits[n] = w;
    }
    waits
}
