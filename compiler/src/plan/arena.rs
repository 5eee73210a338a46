//! The static L2 arena: every buffer lives from its first to its last step of the schedule, and
//! gets an offset so that no two buffers alive at the same step overlap.

use serde::{Deserialize, Serialize};

/// A buffer to place: size in bytes and the inclusive range of steps it is alive.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct Lifetime {
    /// bytes
    pub size: usize,
    /// first step
    pub start: usize,
    /// last step (inclusive)
    pub end: usize,
}

impl Lifetime {
    /// True if the two are alive at a common step.
    pub fn overlaps_in_time(&self, o: &Lifetime) -> bool {
        self.start <= o.end && o.start <= self.end
    }
}

/// Offsets for each buffer and the arena size.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct Arena {
    /// offset of each buffer, in input order
    pub offsets: Vec<usize>,
    /// bytes from 0 to the end of the highest buffer
    pub size: usize,
}

/// Perturbed orders tried after the four greedy ones.
const RESTARTS: usize = 300;

/// Bytes every buffer is aligned to (GAP8 DMA and 4-byte loads).
pub const ALIGN: usize = 4;

fn aligned(n: usize) -> usize {
    n.div_ceil(ALIGN) * ALIGN
}

/// The live-set lower bound: the largest sum of (aligned) sizes alive at one step.
pub fn lower_bound(bufs: &[Lifetime]) -> usize {
    let steps = bufs.iter().map(|b| b.end + 1).max().unwrap_or(0);
    (0..steps)
        .map(|t| {
            bufs.iter()
                .filter(|b| b.start <= t && t <= b.end)
                .map(|b| aligned(b.size))
                .sum()
        })
        .max()
        .unwrap_or(0)
}

/// Places buffers in `order`, each at the lowest offset (`best_fit` false) or in the smallest gap
/// that holds it (`best_fit` true) among the placed buffers alive at the same time.
fn place_in_order(bufs: &[Lifetime], order: &[usize], best_fit: bool) -> Arena {
    let mut offsets = vec![0usize; bufs.len()];
    let mut placed: Vec<usize> = Vec::new();
    for &i in order {
        let b = &bufs[i];
        let size = aligned(b.size);
        let mut busy: Vec<(usize, usize)> = placed
            .iter()
            .filter(|&&j| bufs[j].overlaps_in_time(b) && bufs[j].size > 0)
            .map(|&j| (offsets[j], offsets[j] + aligned(bufs[j].size)))
            .collect();
        busy.sort_unstable();
        // gaps between busy intervals; the last one is unbounded
        let mut gaps = Vec::new();
        let mut at = 0;
        for (lo, hi) in busy {
            if lo > at {
                gaps.push((at, lo - at));
            }
            at = at.max(hi);
        }
        let fitting = gaps.iter().filter(|g| g.1 >= size);
        let chosen = if best_fit {
            fitting.min_by_key(|g| (g.1, g.0)).map(|g| g.0)
        } else {
            fitting.map(|g| g.0).next()
        };
        offsets[i] = chosen.unwrap_or(at);
        placed.push(i);
    }
    let size = bufs
        .iter()
        .zip(&offsets)
        .map(|(b, &o)| o + aligned(b.size))
        .max()
        .unwrap_or(0);
    Arena { offsets, size }
}

/// Places the buffers: greedy placement (first fit and best fit) in several orders (largest
/// first, as TFLite Micro's planner does; longest-lived first; largest size x lifetime first;
/// earliest first), keeping the smallest arena. With few buffers it searches every order.
pub fn place(bufs: &[Lifetime]) -> Arena {
    place_with(bufs, RESTARTS)
}

/// As [`place`] with `restarts` perturbed orders (0: only the four greedy orders, for the inner
/// loops of spilling).
pub fn place_with(bufs: &[Lifetime], restarts: usize) -> Arena {
    let n = bufs.len();
    let life = |i: usize| bufs[i].end - bufs[i].start + 1;
    let keys: [&dyn Fn(usize) -> (usize, usize); 4] = [
        &|i| (usize::MAX - bufs[i].size, bufs[i].start),
        &|i| (usize::MAX - life(i), usize::MAX - bufs[i].size),
        &|i| (usize::MAX - bufs[i].size * life(i), bufs[i].start),
        &|i| (bufs[i].start, usize::MAX - bufs[i].size),
    ];
    let mut orders: Vec<Vec<usize>> = keys
        .iter()
        .map(|k| {
            let mut o: Vec<usize> = (0..n).collect();
            o.sort_by_key(|&i| (k(i), i));
            o
        })
        .collect();
    if n <= 7 {
        orders = permutations(n);
    } else {
        // and a fixed set of shuffles of the largest-first order, each swapping a few
        // neighbours (xorshift with a fixed seed, so the result is deterministic)
        let mut state = 0x2545_F491_4F6C_DD1Du64;
        for _ in 0..restarts {
            let mut o = orders[0].clone();
            for _ in 0..n / 2 {
                state ^= state << 13;
                state ^= state >> 7;
                state ^= state << 17;
                let i = (state % n as u64) as usize;
                let j = (i + 1 + (state >> 32) as usize % 3).min(n - 1);
                o.swap(i, j);
            }
            orders.push(o);
        }
    }
    let mut best: Option<Arena> = None;
    for o in &orders {
        for best_fit in [false, true] {
            let a = place_in_order(bufs, o, best_fit);
            if best.as_ref().is_none_or(|b| a.size < b.size) {
                best = Some(a);
            }
        }
    }
    best.unwrap_or(Arena {
        offsets: vec![],
        size: 0,
    })
}

/// All orders of 0..n (n small).
fn permutations(n: usize) -> Vec<Vec<usize>> {
    if n == 0 {
        return vec![vec![]];
    }
    let mut out = Vec::new();
    for p in permutations(n - 1) {
        for at in 0..=p.len() {
            let mut q = p.clone();
            q.insert(at, n - 1);
            out.push(q);
        }
    }
    out
}

/// True if no two buffers alive at the same step share a byte.
pub fn is_valid(bufs: &[Lifetime], arena: &Arena) -> bool {
    for i in 0..bufs.len() {
        for j in i + 1..bufs.len() {
            let (a, b) = (&bufs[i], &bufs[j]);
            if a.size == 0 || b.size == 0 || !a.overlaps_in_time(b) {
                continue;
            }
            let (oa, ob) = (arena.offsets[i], arena.offsets[j]);
            if oa < ob + b.size && ob < oa + a.size {
                return false;
            }
        }
    }
    true
}
