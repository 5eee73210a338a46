//! The race checker: walks the schedule as the runtime issues it, with only the waits the steps
//! carry, and reports every pair of steps that may be in flight at the same time and touch a
//! common byte that one of them writes. A transfer is in flight from its issue until a step
//! waits for it (or for a later transfer on its engine, whose queue completes in order) or its
//! layer ends; a kernel is in flight only while it runs, since the walk waits for it. The walk
//! is the executor's ([`super::release::issue_order`]): a kernel's deferred transfers are issued
//! after its waits, while it runs, so their waits do not protect it and they must not touch
//! what it uses.
//!
//! It checks the tokens [`super::prefetch::waits`] computed, independently of how: a missing or
//! wrong token, a step moved past one it conflicts with, or a runtime that waits less than the
//! schedule assumes (the old wait-all-before-kernels runtime) all show up as races.

use super::access::Access;
use super::prefetch::InFlight;
use super::schedule::{Engine, Schedule, Space, Step};
use crate::quant::QGraph;

/// Stop collecting after this many races: the first ones say what is wrong.
const MAX_RACES: usize = 20;

/// Every race of `s` (the first few dozen), as messages naming both steps.
pub fn races(q: &QGraph, s: &Schedule) -> Vec<String> {
    let names: Vec<&str> = q.layers.iter().map(|l| l.name.as_str()).collect();
    races_named(&names, s, MAX_RACES)
}

/// The first `limit` races of `s`, naming layers by `names`.
pub fn races_named(names: &[&str], s: &Schedule, limit: usize) -> Vec<String> {
    let mut out = Vec::new();
    if s.waits.len() != s.steps.len() {
        out.push(format!(
            "the schedule has {} steps but {} wait entries",
            s.steps.len(),
            s.waits.len()
        ));
        return out;
    }
    let access: Vec<Access> = s.steps.iter().map(Access::of).collect();
    let mut flight = InFlight::default();
    for (n, beside) in super::release::issue_order(s) {
        let w = &s.waits[n];
        for (token, engine) in [(w.cluster, Engine::Cluster), (w.micro, Engine::Micro)] {
            if let Some(m) = token
                && !(m < n && access[m].engine == Some(engine))
            {
                out.push(format!(
                    "{} waits for step {m}, which is not an earlier {} transfer",
                    describe(names, s, n),
                    engine_name(engine)
                ));
            }
        }
        flight.apply(w);
        for m in flight.all() {
            if access[n].must_wait_for(&access[m]) {
                let writes = access[m].writes.iter().any(|b| {
                    access[n]
                        .reads
                        .iter()
                        .chain(&access[n].writes)
                        .any(|x| x.overlaps(b))
                });
                out.push(format!(
                    "{} touches bytes that {} (still in flight) {}: it must wait for step {m}",
                    describe(names, s, n),
                    describe(names, s, m),
                    if writes { "writes" } else { "reads" }
                ));
            }
        }
        // a deferred transfer is issued while its kernel runs
        if let Some(k) = beside
            && access[n].conflicts(&access[k])
        {
            out.push(format!(
                "{} is issued while {} runs and touches bytes it uses: it must not be deferred",
                describe(names, s, n),
                describe(names, s, k)
            ));
        }
        if let Some(e) = access[n].engine {
            flight.start(e, n);
        }
        if out.len() >= limit {
            return out;
        }
    }
    out
}

fn engine_name(e: Engine) -> &'static str {
    match e {
        Engine::Cluster => "cluster-DMA",
        Engine::Micro => "micro-DMA",
    }
}

fn space_name(s: Space) -> String {
    match s {
        Space::L1 => "L1".into(),
        Space::L2 => "L2".into(),
        Space::L3 => "L3".into(),
        Space::Flash => "flash".into(),
        Space::Caller(n) => format!("caller buffer {n}"),
    }
}

/// "step N (layer 'x': what it does)".
pub fn describe(names: &[&str], s: &Schedule, n: usize) -> String {
    let layer = s
        .layer_start
        .partition_point(|&st| st <= n)
        .saturating_sub(1);
    let name = names.get(layer).copied().unwrap_or("?");
    match &s.steps[n] {
        Step::Dma {
            engine,
            from,
            to,
            moved,
            ..
        } => format!(
            "step {n} (layer '{name}': {} transfer of {moved} B, {} @{} -> {} @{})",
            engine_name(*engine),
            space_name(from.space),
            from.offset,
            space_name(to.space),
            to.offset
        ),
        Step::Kernel { layer, tile, .. } => format!(
            "step {n} (layer '{name}': kernel of '{}', rows {}..{}, channels {}..{})",
            names.get(*layer).copied().unwrap_or("?"),
            tile.rows.0,
            tile.rows.1,
            tile.channels.0,
            tile.channels.1
        ),
    }
}
