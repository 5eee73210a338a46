//! The executor's release rule: which of the transfers before a kernel core 0 issues only after
//! it has released the cores into that kernel, while they compute.
//!
//! The runtime walks a layer as runs of transfers, each followed by a kernel. Before a kernel,
//! core 0 issues the head of its run, waits for the kernel's tokens and releases the cores (a
//! barrier, or the layer's fork); the rest of the run, the cluster-DMA transfers the kernel does
//! not wait for (prefetches of later tiles), it issues after the release, before its own block
//! of the kernel (the last and smallest, `nfc_share`). Micro-DMA transfers are never deferred:
//! where a layer streams from L3 its time is the micro-DMA's, and a late start there costs
//! the layer (the simulation at the deployment budgets says so).
//!
//! Issuing a transfer later than the table's order is legal when the kernel does not touch what
//! it touches (which is why the kernel did not wait for it), but its waits then come after the
//! kernel has started, and the schedule leaves out of a kernel's tokens what an earlier step
//! already waited for. So the decision ([`decide`]) is made on the tokens of the table's order,
//! stored in the schedule (`Schedule::deferred`, the step table's `nfc_step.deferred`), and the
//! tokens are then computed again for the order the executor issues in ([`issue_order`]), which
//! the race checker walks, the runtime checks and the timing simulation follows.

use super::prefetch::layer_ranges;
use super::schedule::{Engine, Schedule, Step, Waits};

/// The most transfers one kernel issues after its release (a bound on what core 0 does beside
/// one kernel).
pub const MAX_DEFERRED: usize = 64;

/// Decides, from tokens computed for the table's order, which transfers are deferred: per
/// kernel, the longest tail of cluster-DMA transfers of its run (after the previous kernel of its
/// layer) that it does not wait for, at most [`MAX_DEFERRED`]. Such a transfer touches nothing
/// the kernel touches (else the kernel would wait for it).
pub fn decide(s: &Schedule) -> Vec<bool> {
    let mut flags = vec![false; s.steps.len()];
    for (start, end) in layer_ranges(s) {
        let mut run = start;
        for k in start..end {
            if matches!(s.steps[k], Step::Kernel { .. }) {
                let w = s.waits.get(k).copied().unwrap_or_default();
                for n in (run..k)
                    .rev()
                    .take_while(|&n| !stays(&s.steps[n], n, &w))
                    .take(MAX_DEFERRED)
                {
                    flags[n] = true;
                }
                run = k + 1;
            }
        }
    }
    flags
}

/// Per step: whether it is a deferred transfer (the schedule's decision; none where the
/// schedule has none).
pub fn deferred_flags(s: &Schedule) -> Vec<bool> {
    if s.deferred.len() == s.steps.len() {
        s.deferred.clone()
    } else {
        vec![false; s.steps.len()]
    }
}

/// Per step: for a kernel, how many transfers directly before it are deferred; 0 for a
/// transfer.
pub fn deferred(s: &Schedule) -> Vec<usize> {
    let flags = deferred_flags(s);
    let mut out = vec![0; s.steps.len()];
    let mut pending = 0;
    for (n, step) in s.steps.iter().enumerate() {
        if flags[n] {
            pending += 1;
        } else {
            if matches!(step, Step::Kernel { .. }) {
                out[n] = pending;
            }
            pending = 0;
        }
    }
    out
}

/// The steps in the order the executor issues them: the table's, but each kernel's deferred
/// transfers right after the kernel (they are issued while it runs), each with the kernel it
/// runs beside. Transfers keep their order among themselves, so each engine's queue is the
/// table's.
pub fn issue_order(s: &Schedule) -> Vec<(usize, Option<usize>)> {
    let flags = deferred_flags(s);
    let mut order = Vec::with_capacity(s.steps.len());
    let mut pending = Vec::new();
    for (n, step) in s.steps.iter().enumerate() {
        if flags[n] {
            pending.push(n);
            continue;
        }
        order.push((n, None));
        if matches!(step, Step::Kernel { .. }) {
            order.extend(pending.drain(..).map(|m| (m, Some(n))));
        }
    }
    // a deferred transfer always has a kernel after it; none is left, unless a hand-made
    // schedule says otherwise
    order.extend(pending.into_iter().map(|m| (m, None)));
    order
}

/// Whether transfer `n` stays before the release: waits `w` cover it (a transfer's engine
/// completes in order), or it is on the micro-DMA, whose L3 streams are what a layer that
/// streams waits on, so they start as early as the table allows.
fn stays(step: &Step, n: usize, w: &Waits) -> bool {
    match step {
        Step::Dma {
            engine: Engine::Cluster,
            ..
        } => w.cluster.is_some_and(|t| t >= n),
        Step::Dma { .. } | Step::Kernel { .. } => true,
    }
}
