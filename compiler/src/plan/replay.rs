//! The schedule replay checker: walks the steps of a schedule in order against the plan's
//! budgets, lifetimes and layouts, the way the runtime will execute them. Checks: every range
//! lies inside its space (L1 within the bytes the layer's plan counted, L2, L3, the weight image,
//! each caller buffer); staging ranges lie in the staging area and arena ranges inside a buffer
//! alive at that layer; nothing is read from L1 or staging before it was written in the same
//! layer; a transfer's layout covers exactly the ranges it names; a load reads only bytes that its
//! tensor (or one aliased with it through a concat or reshape) stored before, byte by byte, so
//! the next layer may start on rows the current one has finished; live L2 buffers never
//! overlap; every output is stored.

use super::schedule::{Region, Schedule, Space, Step, Strides};
use super::{Plan, TensorHome};
use crate::quant::{QGraph, qgraph::TensorId};

/// Stop collecting after this many violations: the first ones say what is wrong.
const MAX_VIOLATIONS: usize = 20;

/// No tensor has stored this byte.
const NONE: u32 = u32::MAX;

/// The replay's state: what each byte of L1 and staging holds, how much of each tensor is stored.
struct Replay<'a> {
    q: &'a QGraph,
    plan: &'a Plan,
    s: &'a Schedule,
    errors: Vec<String>,
    /// [start, end) of the staging area in L2
    staging: (usize, usize),
    l1_valid: Vec<bool>,
    st_valid: Vec<bool>,
    /// per home space (L2, L3, then each caller buffer): the tensor that stored each byte, so
    /// that a load reads only bytes its own tensor (or one aliased with it) stored before
    owners: Vec<Vec<u32>>,
    /// the buffer group of each tensor (`ops::alias::groups`): bytes stored by one member may
    /// be read as any other's
    root: Vec<TensorId>,
    /// the layer the current step belongs to
    layer: usize,
}

/// Every violation found, in step order (at most a few dozen).
pub fn violations(q: &QGraph, plan: &Plan, s: &Schedule) -> Vec<String> {
    let mut r = Replay::new(q, plan, s);
    for (n, step) in s.steps.iter().enumerate() {
        r.enter(n);
        match step {
            Step::Dma {
                from,
                to,
                moved,
                strides,
                tensor,
                store,
                ..
            } => r.dma(n, (from, to), *moved, strides, *tensor, *store),
            Step::Kernel { reads, writes, .. } => r.kernel(n, reads, writes),
        }
        if r.errors.len() > MAX_VIOLATIONS {
            break;
        }
    }
    r.finish()
}

impl<'a> Replay<'a> {
    /// The replay before the first step: the arena checked, the inputs stored.
    fn new(q: &'a QGraph, plan: &'a Plan, s: &'a Schedule) -> Replay<'a> {
        let b = &plan.target.budgets;
        let mut errors = Vec::new();
        let staging = (plan.l2.staging.offset, plan.l2.staging.end());
        if staging.1 > b.l2 {
            errors.push(format!(
                "staging ends at {} beyond L2 = {}",
                staging.1, b.l2
            ));
        }
        // live L2 buffers never overlap
        let bufs: Vec<super::arena::Lifetime> = plan.l2_buffers.iter().map(|x| x.1).collect();
        let arena = super::arena::Arena {
            offsets: plan.l2_buffers.iter().map(|x| x.0).collect(),
            size: plan.l2.arena.bytes,
        };
        if !super::arena::is_valid(&bufs, &arena) {
            errors.push("two L2 buffers alive at the same step overlap".into());
        }
        let l3_used = q
            .tensors
            .iter()
            .enumerate()
            .filter_map(|(t, _)| match plan.homes[t] {
                TensorHome::L3 { offset } => Some(offset + size_of(q, t)),
                _ => None,
            })
            .max()
            .unwrap_or(0);
        let mut owners = vec![vec![NONE; b.l2], vec![NONE; l3_used.min(b.l3)]];
        owners.extend(plan.io.iter().map(|io| vec![NONE; io.bytes]));
        for &i in &q.inputs {
            if let TensorHome::Caller { index, offset } = plan.homes[i]
                && let Some(bytes) = owners[2 + index].get_mut(offset..offset + size_of(q, i))
            {
                bytes.fill(i as u32);
            }
        }
        let root = crate::ops::alias::groups(q, &crate::ops::alias::split_concats(q));
        Replay {
            q,
            plan,
            s,
            errors,
            staging,
            l1_valid: vec![false; b.l1],
            st_valid: vec![false; plan.l2.staging.bytes],
            owners,
            root,
            layer: 0,
        }
    }

    /// Moves to step `n`: a new layer starts with nothing valid in L1.
    fn enter(&mut self, n: usize) {
        let starts = &self.s.layer_start;
        while self.layer + 1 < starts.len() && starts[self.layer + 1] <= n {
            self.layer += 1;
            self.l1_valid.iter_mut().for_each(|v| *v = false);
        }
    }

    /// The bytes of a space the schedule may use; in L1, a layer stays within the bytes its plan
    /// counted (which the budget bounds).
    fn capacity(&self, space: Space) -> usize {
        let b = &self.plan.target.budgets;
        match space {
            Space::L1 => {
                let layer_l1 = self.plan.layers.get(self.layer).map_or(0, |lp| lp.l1_bytes);
                layer_l1.min(b.l1)
            }
            Space::L2 => b.l2,
            Space::L3 => b.l3,
            Space::Flash => self.s.flash_bytes,
            Space::Caller(i) => self.plan.io.get(i).map_or(0, |x| x.bytes),
        }
    }

    /// The violation of a range that leaves its space, if it does.
    fn outside(&self, n: usize, r: &Region) -> Option<String> {
        let limit = self.capacity(r.space);
        (r.offset + r.bytes > limit).then(|| {
            format!(
                "step {n}: {:?} range {}..{} is outside the {limit} bytes planned for it",
                r.space,
                r.offset,
                r.offset + r.bytes,
            )
        })
    }

    /// A transfer: its ranges and layout, what it reads being valid, what it writes becoming
    /// valid, and the tensor bytes it loads or stores.
    fn dma(
        &mut self,
        n: usize,
        (from, to): (&Region, &Region),
        moved: usize,
        strides: &Strides,
        tensor: Option<TensorId>,
        store: bool,
    ) {
        if let Some(e) = self.outside(n, from).or_else(|| self.outside(n, to)) {
            self.errors.push(e);
            return;
        }
        // the layout must cover exactly the ranges it names
        let span = |stride: usize| strides.chunks.saturating_sub(1) * stride + strides.chunk;
        if strides.chunks * strides.chunk != moved
            || span(strides.from_stride) != from.bytes
            || span(strides.to_stride) != to.bytes
            || strides.chunk > strides.from_stride.min(strides.to_stride)
        {
            self.errors.push(format!(
                "step {n}: transfer layout {strides:?} does not match its ranges"
            ));
            return;
        }
        self.touch(n, from, true);
        self.touch(n, to, false);
        if let Some(t) = tensor {
            let (home, stride) = if store {
                (to, strides.to_stride)
            } else {
                (from, strides.from_stride)
            };
            let runs = (0..strides.chunks).map(|i| home.offset + i * stride);
            for lo in runs {
                self.tensor_bytes(n, t, home.space, (lo, lo + strides.chunk), store);
            }
        }
    }

    /// Bytes `lo..hi` of tensor `t`'s home in `space`: a store marks them stored by `t`; a load
    /// needs every one stored by `t` or a tensor aliased with it (a concat's input, a reshape's).
    fn tensor_bytes(
        &mut self,
        n: usize,
        t: TensorId,
        space: Space,
        (lo, hi): (usize, usize),
        store: bool,
    ) {
        let slot = match space {
            Space::L2 => 0,
            Space::L3 => 1,
            Space::Caller(i) => 2 + i,
            Space::L1 | Space::Flash => return,
        };
        let Some(bytes) = self.owners.get_mut(slot).and_then(|o| o.get_mut(lo..hi)) else {
            self.errors.push(format!(
                "step {n}: tensor '{}' bytes {lo}..{hi} lie outside its {space:?} home",
                self.q.tensors[t].name
            ));
            return;
        };
        if store {
            bytes.fill(t as u32);
            return;
        }
        let root = &self.root;
        let missing = bytes
            .iter()
            .position(|&o| o == NONE || root.get(o as usize) != Some(&root[t]));
        if let Some(i) = missing {
            self.errors.push(format!(
                "step {n}: layer {} reads tensor '{}' at {space:?} byte {} before it is stored",
                self.layer,
                self.q.tensors[t].name,
                lo + i
            ));
        }
    }

    /// One side of a transfer: reading needs valid bytes, writing makes them valid (L1 and
    /// staging); an arena range must be inside a buffer alive at this layer.
    fn touch(&mut self, n: usize, r: &Region, reading: bool) {
        let (lo, hi) = (r.offset, r.offset + r.bytes);
        let valid = match r.space {
            Space::L1 => &mut self.l1_valid[lo..hi],
            Space::L2 if lo >= self.staging.0 => {
                if hi > self.staging.1 {
                    self.errors.push(format!(
                        "step {n}: staging range {lo}..{hi} beyond the staging area"
                    ));
                    return;
                }
                &mut self.st_valid[lo - self.staging.0..hi - self.staging.0]
            }
            Space::L2 => {
                let layer = self.layer;
                let inside = self.plan.l2_buffers.iter().any(|(o, lt)| {
                    *o <= lo && hi <= o + lt.size && lt.start <= layer && layer <= lt.end
                });
                if !inside {
                    self.errors.push(format!(
                        "step {n}: L2 range {lo}..{hi} is not inside a buffer alive at layer {layer}"
                    ));
                }
                return;
            }
            _ => return,
        };
        if reading && valid.iter().any(|v| !v) {
            let what = if r.space == Space::L1 {
                "L1"
            } else {
                "staging"
            };
            self.errors.push(format!(
                "step {n}: reads {what} {lo}..{hi} before it is written"
            ));
        }
        if !reading {
            valid.iter_mut().for_each(|v| *v = true);
        }
    }

    /// A kernel call: its ranges inside L1, what it reads loaded, what it writes becoming valid.
    fn kernel(&mut self, n: usize, reads: &[Region], writes: &Region) {
        for r in reads.iter().chain(std::iter::once(writes)) {
            if let Some(e) = self.outside(n, r) {
                self.errors.push(e);
            }
        }
        if !self.errors.is_empty() {
            return;
        }
        for r in reads {
            if self.l1_valid[r.offset..r.offset + r.bytes]
                .iter()
                .any(|v| !v)
            {
                self.errors.push(format!(
                    "step {n}: kernel reads L1 {}..{} before it is loaded",
                    r.offset,
                    r.offset + r.bytes
                ));
            }
        }
        self.l1_valid[writes.offset..writes.offset + writes.bytes]
            .iter_mut()
            .for_each(|v| *v = true);
    }

    /// After the last step: every output stored.
    fn finish(mut self) -> Vec<String> {
        for &o in &self.q.outputs {
            let stored = match self.plan.homes[o] {
                TensorHome::Caller { index, offset } => self.owners[2 + index]
                    .get(offset..offset + size_of(self.q, o))
                    .is_some_and(|b| {
                        b.iter()
                            .all(|&w| w != NONE && self.root.get(w as usize) == Some(&self.root[o]))
                    }),
                _ => false,
            };
            if !stored {
                self.errors.push(format!(
                    "output '{}' is not completely stored",
                    self.q.tensors[o].name
                ));
            }
        }
        self.errors
    }
}

/// Bytes of tensor `t`.
fn size_of(q: &QGraph, t: TensorId) -> usize {
    q.tensors[t].shape.iter().product::<usize>() * q.tensors[t].qtype.bytes()
}
