//! The executor's release rule: which of the transfers before a kernel core 0 issues only after
//! it has released the cores into that kernel, while they compute.
//!
//! The runtime walks a layer as runs of transfers, each followed by a kernel. Before a kernel,
//! core 0 issues the head of its run, waits for the kernel's tokens and releases the cores (a
//! barrier, or the layer's fork); the rest of the run, the cluster-DMA transfers the kernel does
//! not wait for (prefetches of later tiles), it issues after the release, before its own block
//! of the kernel (the last and smallest, `nfc_share`). Micro-DMA transfers are never deferred:
//! where a layer streams from L3 its time is the micro-DMA's, and a late start there costs
//! the layer (the simulation at the deployment budgets says so). Issuing a transfer later than
//! the table's order is always legal (it was already allowed to run while the kernel computes),
//! but the waits it carries are not: the schedule leaves out of a kernel's tokens what an
//! earlier step already waited for. So the kernel takes over the waits of the transfers issued
//! after its release ([`hoist_waits`]), and a transfer the kernel then waits for is not one of
//! them. The rule lives here, once: the step table carries its answer (`nfc_step.deferred`),
//! the runtime checks it, and the timing simulation walks by it.

use super::prefetch::layer_ranges;
use super::schedule::{Engine, Schedule, Step, Waits};

/// The most transfers one kernel issues after its release (a bound on the table's runs, so that
/// no kernel's release waits on an unbounded list).
pub const MAX_DEFERRED: usize = 64;

/// Per step: for a kernel, how many of the transfers directly before it (after the previous
/// kernel of its layer) are issued after the release; 0 for a transfer. Reads `s.waits` as
/// [`hoist_waits`] left them.
pub fn deferred(s: &Schedule) -> Vec<usize> {
    let mut out = vec![0; s.steps.len()];
    for (start, end) in layer_ranges(s) {
        let mut run = start;
        for k in start..end {
            if matches!(s.steps[k], Step::Kernel { .. }) {
                let w = s.waits.get(k).copied().unwrap_or_default();
                out[k] = (run..k)
                    .rev()
                    .take_while(|&n| !awaited(&s.steps[n], n, &w))
                    .count()
                    .min(MAX_DEFERRED);
                run = k + 1;
            }
        }
    }
    out
}

/// Per step: whether it is a transfer its kernel issues after the release (the step table's
/// `deferred` flags, from [`deferred`]).
pub fn deferred_flags(s: &Schedule) -> Vec<bool> {
    let mut flags = vec![false; s.steps.len()];
    for (k, m) in deferred(s).into_iter().enumerate() {
        flags[k - m..k].iter_mut().for_each(|f| *f = true);
    }
    flags
}

/// Makes every kernel's tokens cover the waits of the transfers it issues after its release
/// (the longest run's tail it does not wait for, growing it from the end while that holds).
pub fn hoist_waits(s: &mut Schedule) {
    for (start, end) in layer_ranges(s) {
        let mut run = start;
        for k in start..end {
            if !matches!(s.steps[k], Step::Kernel { .. }) {
                continue;
            }
            let mut w = s.waits[k];
            let mut n = k;
            while n > run && k - n < MAX_DEFERRED && !awaited(&s.steps[n - 1], n - 1, &w) {
                n -= 1;
                // the waits of a transfer name earlier steps only, so those already deferred
                // stay unawaited
                w = later(w, s.waits[n]);
            }
            s.waits[k] = w;
            run = k + 1;
        }
    }
}

/// Whether transfer `n` stays before the release: waits `w` cover it (a transfer's engine
/// completes in order), or it is on the micro-DMA, whose L3 streams are what a layer that
/// streams waits on, so they start as early as the table allows.
fn awaited(step: &Step, n: usize, w: &Waits) -> bool {
    match step {
        Step::Dma {
            engine: Engine::Micro,
            ..
        } => true,
        Step::Dma { engine, .. } => {
            let token = match engine {
                Engine::Cluster => w.cluster,
                Engine::Micro => w.micro,
            };
            token.is_some_and(|t| t >= n)
        }
        Step::Kernel { .. } => true,
    }
}

/// Per engine, the later of two waits.
fn later(a: Waits, b: Waits) -> Waits {
    let max = |x: Option<usize>, y: Option<usize>| x.max(y);
    Waits {
        cluster: max(a.cluster, b.cluster),
        micro: max(a.micro, b.micro),
    }
}
