//! The static schedule: every DMA transfer and kernel call of one inference, in order, with the
//! buffer addresses, as data (the C emitter only prints it), and a checker that replays it.
//!
//! Activations move L2 -> L1 by cluster DMA; those in L3 first go L3 -> L2 staging by micro-DMA.
//! Weights always stream from the flash image through L2 staging. The L1 layout of a layer is:
//! two input slots, two output slots, one or two weight slots, then int32 accumulators (or, for a
//! fused pair, the intermediate rows).

use serde::Serialize;

use super::tile::{Footprint, Geometry, Order};
use super::{Plan, TensorHome, chw};
use crate::quant::{QGraph, QOp, qgraph::TensorId};

/// A memory space.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
pub enum Space {
    /// cluster L1 (TCDM)
    L1,
    /// L2 (arena, then staging)
    L2,
    /// L3 HyperRAM
    L3,
    /// the weight image in flash
    Flash,
    /// caller buffer `n` (graph input or output, `Plan::io` order)
    Caller(usize),
}

/// A byte range in a space; for a strided (2-D/3-D) transfer, the range it spans.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
pub struct Region {
    /// space
    pub space: Space,
    /// first byte
    pub offset: usize,
    /// bytes spanned
    pub bytes: usize,
}

/// The DMA engine of a transfer.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
pub enum Engine {
    /// cluster DMA, L2 <-> L1
    Cluster,
    /// micro-DMA, L3/flash <-> L2
    Micro,
}

/// One step of the schedule.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub enum Step {
    /// a transfer of `moved` bytes
    Dma {
        /// engine
        engine: Engine,
        /// source range
        from: Region,
        /// destination range
        to: Region,
        /// bytes moved
        moved: usize,
        /// the activation tensor read (on loads) or written (on stores), if any
        tensor: Option<TensorId>,
        /// true when this stores a layer's output
        store: bool,
    },
    /// a kernel call on one tile
    Kernel {
        /// layer index
        layer: usize,
        /// L1 ranges it reads
        reads: Vec<Region>,
        /// L1 range it writes
        writes: Region,
    },
}

/// The schedule of one inference.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct Schedule {
    /// steps in order
    pub steps: Vec<Step>,
    /// index of the first step of each layer
    pub layer_start: Vec<usize>,
    /// bytes of the weight image
    pub flash_bytes: usize,
}

/// The ranges that hold channels c0..c1, rows r0..r1 of tensor t: one range in its home, or, for
/// a concat whose inputs live apart (such as two caller frames), one per input it spans.
fn tensor_ranges(
    q: &QGraph,
    plan: &Plan,
    t: TensorId,
    c0: usize,
    c1: usize,
    r0: usize,
    r1: usize,
) -> Vec<(Region, TensorId, usize)> {
    let [_, h, w] = chw(&q.tensors[t].shape);
    let b = q.tensors[t].qtype.bytes();
    let span = |base: usize| {
        (
            base + (c0 * h + r0) * w * b,
            ((c1 - 1) * h + r1) * w * b - (c0 * h + r0) * w * b,
        )
    };
    let moved = (c1 - c0) * (r1 - r0) * w * b;
    let direct = |space: Space, base: usize| {
        let (offset, bytes) = span(base);
        vec![(
            Region {
                space,
                offset,
                bytes,
            },
            t,
            moved,
        )]
    };
    match plan.homes[t] {
        TensorHome::L2 { offset } => direct(Space::L2, offset),
        TensorHome::L3 { offset } => direct(Space::L3, offset),
        TensorHome::Caller { index, offset } => direct(Space::Caller(index), offset),
        TensorHome::L1 | TensorHome::Constant => {
            // resolve through the concat (or reshape) that makes t
            let Some(l) = q.layers.iter().find(|l| l.output == t) else {
                return vec![];
            };
            match l.op {
                QOp::Concat { .. } => {
                    let mut out = Vec::new();
                    let mut base = 0;
                    for &i in &l.inputs {
                        let ci = chw(&q.tensors[i].shape)[0];
                        let (lo, hi) = (c0.max(base), c1.min(base + ci));
                        if lo < hi {
                            out.extend(tensor_ranges(q, plan, i, lo - base, hi - base, r0, r1));
                        }
                        base += ci;
                    }
                    out
                }
                QOp::Reshape => tensor_ranges(q, plan, l.inputs[0], c0, c1, r0, r1),
                _ => vec![],
            }
        }
    }
}

/// Input rows [r0, r1) an output row range needs.
fn input_rows(g: &Geometry, pad_top: usize, o0: usize, o1: usize) -> (usize, usize) {
    let h = g.input[1];
    match g.rows {
        super::tile::RowMap::Window { extent, stride } => {
            let lo = (o0 * stride).saturating_sub(pad_top);
            let hi = ((o1 - 1) * stride + extent).saturating_sub(pad_top).min(h);
            (
                lo.min(h.saturating_sub(1)),
                hi.max(lo.min(h.saturating_sub(1)) + 1),
            )
        }
        super::tile::RowMap::Upsample { factor } => {
            let lo = (o0 / factor).saturating_sub(1);
            ((lo).min(h - 1), ((o1 - 1) / factor + 2).min(h))
        }
        super::tile::RowMap::Same => (o0, o1),
    }
}

struct Builder<'a> {
    q: &'a QGraph,
    plan: &'a Plan,
    steps: Vec<Step>,
    staging: usize,
}

impl Builder<'_> {
    /// A transfer of `moved` bytes (a strided range may span more than it moves).
    fn dma_moved(
        &mut self,
        engine: Engine,
        from: Region,
        to: Region,
        moved: usize,
        tensor: Option<TensorId>,
        store: bool,
    ) {
        self.steps.push(Step::Dma {
            engine,
            from,
            to,
            moved,
            tensor,
            store,
        });
    }

    /// A contiguous transfer between two ranges of equal size.
    fn dma(
        &mut self,
        engine: Engine,
        from: Region,
        to: Region,
        tensor: Option<TensorId>,
        store: bool,
    ) {
        self.dma_moved(engine, from, to, to.bytes, tensor, store);
    }

    /// The staging range `slot` bytes into the staging area.
    fn staged(&self, slot: usize, bytes: usize) -> Region {
        Region {
            space: Space::L2,
            offset: self.staging + slot,
            bytes,
        }
    }

    /// Loads channels c0..c1, rows r0..r1 of tensor t into L1 at `l1`, through staging when in L3.
    /// Returns the bytes loaded.
    fn load(
        &mut self,
        t: TensorId,
        (c0, c1): (usize, usize),
        (r0, r1): (usize, usize),
        l1: usize,
        slot: usize,
    ) -> usize {
        let mut at = l1;
        for (from, tensor, moved) in tensor_ranges(self.q, self.plan, t, c0, c1, r0, r1) {
            let to = Region {
                space: Space::L1,
                offset: at,
                bytes: moved,
            };
            if from.space == Space::L3 {
                let st = self.staged(slot, moved);
                self.dma_moved(Engine::Micro, from, st, moved, Some(tensor), false);
                self.dma(Engine::Cluster, st, to, None, false);
            } else {
                self.dma_moved(Engine::Cluster, from, to, moved, Some(tensor), false);
            }
            at += moved;
        }
        at - l1
    }

    /// Stores an output tile from L1 at `l1` to tensor t (through staging when in L3).
    fn store(
        &mut self,
        t: TensorId,
        (c0, c1): (usize, usize),
        (r0, r1): (usize, usize),
        l1: usize,
        slot: usize,
    ) {
        let mut at = l1;
        for (to, tensor, moved) in tensor_ranges(self.q, self.plan, t, c0, c1, r0, r1) {
            let from = Region {
                space: Space::L1,
                offset: at,
                bytes: moved,
            };
            if to.space == Space::L3 {
                let st = self.staged(slot, moved);
                self.dma(Engine::Cluster, from, st, None, false);
                self.dma_moved(Engine::Micro, st, to, moved, Some(tensor), true);
            } else {
                self.dma_moved(Engine::Cluster, from, to, moved, Some(tensor), true);
            }
            at += moved;
        }
    }

    /// Streams `bytes` of constants from the flash image at `flash` into L1 at `l1`.
    fn constants(&mut self, flash: usize, bytes: usize, l1: usize, slot: usize) {
        if bytes == 0 {
            return;
        }
        let st = self.staged(slot, bytes);
        self.dma(
            Engine::Micro,
            Region {
                space: Space::Flash,
                offset: flash,
                bytes,
            },
            st,
            None,
            false,
        );
        self.dma(
            Engine::Cluster,
            st,
            Region {
                space: Space::L1,
                offset: l1,
                bytes,
            },
            None,
            false,
        );
    }
}

fn pad_top(op: &QOp) -> usize {
    match op {
        QOp::Conv { window, .. } | QOp::AvgPool { window, .. } | QOp::MaxPool { window } => {
            window.pads[0]
        }
        _ => 0,
    }
}

/// Builds the schedule of a plan.
pub fn build(q: &QGraph, plan: &Plan) -> Schedule {
    let staging = plan.totals.l2_arena_bytes;
    let mut b = Builder {
        q,
        plan,
        steps: Vec::new(),
        staging,
    };
    let mut flash = 0usize;
    let mut layer_start = Vec::new();
    let geos: Vec<Option<Geometry>> = q.layers.iter().map(|l| super::geometry(q, l)).collect();
    for (li, (l, lp)) in q.layers.iter().zip(&plan.layers).enumerate() {
        layer_start.push(b.steps.len());
        let Some(g) = &geos[li] else { continue };
        let [oc, oh, _] = g.output;
        let ic = g.input[0];
        let per_channel =
            if g.channelwise { 1 } else { ic } * g.weights_per_pair + g.params_per_channel;
        let consts = oc * per_channel;
        let x = l.inputs[0];
        // a broadcast second operand travels with the constants
        let side = l
            .inputs
            .get(1)
            .copied()
            .filter(|&t| q.tensors[t].data.is_none());
        if let Some(fused) = lp.fused_tile {
            // the depthwise layer (li - 1 in order) was skipped; this is the pointwise layer
            let Some(dwi) = (0..li)
                .rev()
                .find(|&i| plan.layers[i].fused_with.as_deref() == Some(l.name.as_str()))
            else {
                continue;
            };
            let Some(dw) = &geos[dwi] else { continue };
            let fp = super::fuse::footprint(dw, g, &fused);
            let dw_consts = dw.input[0] * (dw.weights_per_pair + dw.params_per_channel);
            let dwx = q.layers[dwi].inputs[0];
            let (in0, out0, w0, mid) = (
                0,
                2 * fp.input,
                2 * fp.input + 2 * fp.output,
                2 * fp.input + 2 * fp.output + 2 * fp.weights,
            );
            let n_r = oh.div_ceil(fused.rows);
            let n_c = oc.div_ceil(fused.channels);
            let mut slot = 0;
            for r in 0..n_r {
                let (o0, o1) = (r * fused.rows, ((r + 1) * fused.rows).min(oh));
                let (i0, i1) = input_rows(dw, pad_top(&q.layers[dwi].op), o0, o1);
                let moved = b.load(
                    dwx,
                    (0, dw.input[0]),
                    (i0, i1),
                    in0 + slot * fp.input,
                    slot * fp.input,
                );
                if r == 0 {
                    // the depthwise weights stay in L1 for the whole layer
                    b.constants(flash, dw_consts, w0, 2 * fp.input + 2 * fp.output);
                }
                b.steps.push(Step::Kernel {
                    layer: dwi,
                    reads: vec![
                        Region {
                            space: Space::L1,
                            offset: in0 + slot * fp.input,
                            bytes: moved,
                        },
                        Region {
                            space: Space::L1,
                            offset: w0,
                            bytes: dw_consts,
                        },
                    ],
                    writes: Region {
                        space: Space::L1,
                        offset: mid,
                        bytes: fp.acc,
                    },
                });
                for cix in 0..n_c {
                    let (c0, c1) = (cix * fused.channels, ((cix + 1) * fused.channels).min(oc));
                    let wbytes = (c1 - c0) * per_channel;
                    if n_c > 1 || r == 0 {
                        b.constants(
                            flash + dw_consts + c0 * per_channel,
                            wbytes,
                            w0 + fp.weights,
                            2 * fp.input + 2 * fp.output + fp.weights,
                        );
                    }
                    let out = out0 + slot * fp.output;
                    b.steps.push(Step::Kernel {
                        layer: li,
                        reads: vec![
                            Region {
                                space: Space::L1,
                                offset: mid,
                                bytes: fp.acc,
                            },
                            Region {
                                space: Space::L1,
                                offset: w0 + fp.weights,
                                bytes: wbytes,
                            },
                        ],
                        writes: Region {
                            space: Space::L1,
                            offset: out,
                            bytes: (c1 - c0) * (o1 - o0) * g.output[2] * g.out_bytes,
                        },
                    });
                    b.store(
                        l.output,
                        (c0, c1),
                        (o0, o1),
                        out,
                        2 * fp.input + slot * fp.output,
                    );
                }
                slot ^= 1;
            }
            flash += dw_consts + consts;
            continue;
        }
        if lp.fused_with.is_some() {
            continue; // a depthwise layer computed on its pointwise layer's tiles
        }
        let Some(t) = lp.tile else { continue };
        let fp: Footprint = super::tile::footprint(g, &t);
        let (in0, out0, w0) = (0, 2 * fp.input, 2 * fp.input + 2 * fp.output);
        let (sin, sout, sw) = (0, 2 * fp.input, 2 * fp.input + 2 * fp.output);
        let n_r = oh.div_ceil(t.rows);
        let n_c = oc.div_ceil(t.channels);
        let n_k = if g.channelwise {
            1
        } else {
            ic.div_ceil(t.in_channels)
        };
        let mut tiles: Vec<(usize, usize, usize)> = Vec::new();
        match t.order {
            Order::ChannelsOuter => {
                for c in 0..n_c {
                    for r in 0..n_r {
                        for k in 0..n_k {
                            tiles.push((r, c, k));
                        }
                    }
                }
            }
            Order::RowsOuter => {
                for r in 0..n_r {
                    for c in 0..n_c {
                        for k in 0..n_k {
                            tiles.push((r, c, k));
                        }
                    }
                }
            }
        }
        let mut loaded_w: Option<(usize, usize)> = None;
        let mut loaded_in: Option<(usize, usize, usize)> = None;
        let (mut in_bytes, mut w_bytes) = (0usize, 0usize);
        let (mut in_slot, mut out_slot, mut w_slot) = (1usize, 1usize, 1usize);
        for (r, c, k) in tiles {
            let (o0, o1) = (r * t.rows, ((r + 1) * t.rows).min(oh));
            let (c0, c1) = (c * t.channels, ((c + 1) * t.channels).min(oc));
            let (k0, k1) = if g.channelwise {
                (c0, c1)
            } else {
                (k * t.in_channels, ((k + 1) * t.in_channels).min(ic))
            };
            if loaded_w != Some((c, k)) {
                w_slot = (w_slot + 1) % fp.weight_buffers;
                let wl1 = w0 + w_slot * fp.weights;
                let pairs = if g.channelwise { 1 } else { k1 - k0 };
                let wbytes = (c1 - c0) * (pairs * g.weights_per_pair + g.params_per_channel);
                w_bytes = match side {
                    Some(s) if g.params_per_channel > 0 => {
                        b.load(s, (c0, c1), (0, 1), wl1, sw + w_slot * fp.weights)
                    }
                    _ => {
                        b.constants(
                            flash + c0 * per_channel,
                            wbytes,
                            wl1,
                            sw + w_slot * fp.weights,
                        );
                        wbytes
                    }
                };
                loaded_w = Some((c, k));
            }
            // rows-outer without an input split keeps the whole band of input channels
            let need_in = if !g.channelwise && t.order == Order::RowsOuter && n_k == 1 {
                (r, 0, 0)
            } else {
                (r, c, k)
            };
            if loaded_in != Some(need_in) {
                in_slot ^= 1;
                let (i0, i1) = input_rows(g, pad_top(&l.op), o0, o1);
                let l1 = in0 + in_slot * fp.input;
                in_bytes = b.load(x, (k0, k1), (i0, i1), l1, sin + in_slot * fp.input);
                if let Some(s) = side.filter(|_| g.params_per_channel == 0) {
                    in_bytes += b.load(
                        s,
                        (k0, k1),
                        (i0, i1),
                        l1 + in_bytes,
                        sin + in_slot * fp.input + in_bytes,
                    );
                }
                loaded_in = Some(need_in);
            }
            if k == 0 {
                out_slot ^= 1;
            }
            let out = out0 + out_slot * fp.output;
            b.steps.push(Step::Kernel {
                layer: li,
                reads: vec![
                    Region {
                        space: Space::L1,
                        offset: in0 + in_slot * fp.input,
                        bytes: in_bytes,
                    },
                    Region {
                        space: Space::L1,
                        offset: w0 + w_slot * fp.weights,
                        bytes: w_bytes,
                    },
                ],
                writes: Region {
                    space: Space::L1,
                    offset: out,
                    bytes: (c1 - c0) * (o1 - o0) * g.output[2] * g.out_bytes,
                },
            });
            if k + 1 == n_k {
                b.store(
                    l.output,
                    (c0, c1),
                    (o0, o1),
                    out,
                    sout + out_slot * fp.output,
                );
            }
        }
        if side.is_none() || g.params_per_channel == 0 {
            flash += consts;
        }
    }
    Schedule {
        steps: b.steps,
        layer_start,
        flash_bytes: flash,
    }
}

/// Replays a schedule against the plan's budgets and lifetimes. Checks: every range lies inside
/// its space (L1, L2, L3 budgets; the weight image; each caller buffer); staging ranges lie in the
/// staging area and arena ranges inside a buffer alive at that layer; nothing is read from L1 or
/// staging before it was written in the same layer; a layer reads only tensors whose every byte
/// was stored before; live L2 buffers never overlap. Returns every violation found.
pub fn check(q: &QGraph, plan: &Plan, s: &Schedule) -> Vec<String> {
    let b = &plan.target.budgets;
    let mut errors = Vec::new();
    let staging = (
        plan.totals.l2_arena_bytes,
        plan.totals.l2_arena_bytes + plan.totals.l2_staging_bytes,
    );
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
        size: plan.totals.l2_arena_bytes,
    };
    if !super::arena::is_valid(&bufs, &arena) {
        errors.push("two L2 buffers alive at the same step overlap".into());
    }
    let io_bytes: Vec<usize> = plan.io.iter().map(|x| x.bytes).collect();
    let cap = |sp: Space| match sp {
        Space::L1 => b.l1,
        Space::L2 => b.l2,
        Space::L3 => b.l3,
        Space::Flash => s.flash_bytes,
        Space::Caller(i) => io_bytes.get(i).copied().unwrap_or(0),
    };
    let size_of =
        |t: TensorId| q.tensors[t].shape.iter().product::<usize>() * q.tensors[t].qtype.bytes();
    let mut written = vec![0usize; q.tensors.len()];
    for &i in &q.inputs {
        written[i] = size_of(i);
    }
    let mut l1_valid = vec![false; b.l1];
    let mut st_valid = vec![false; plan.totals.l2_staging_bytes];
    let mut layer = 0usize;
    for (n, step) in s.steps.iter().enumerate() {
        while layer + 1 < s.layer_start.len() && s.layer_start[layer + 1] <= n {
            layer += 1;
            l1_valid.iter_mut().for_each(|v| *v = false);
        }
        let outside = |r: &Region| {
            (r.offset + r.bytes > cap(r.space)).then(|| {
                format!(
                    "step {n}: {:?} range {}..{} is outside its {} bytes",
                    r.space,
                    r.offset,
                    r.offset + r.bytes,
                    cap(r.space)
                )
            })
        };
        match step {
            Step::Dma {
                from,
                to,
                moved,
                tensor,
                store,
                ..
            } => {
                if let Some(e) = outside(from).or_else(|| outside(to)) {
                    errors.push(e);
                    continue;
                }
                for (r, reading) in [(from, true), (to, false)] {
                    match r.space {
                        Space::L1 => {
                            let range = &mut l1_valid[r.offset..r.offset + r.bytes];
                            if reading && range.iter().any(|v| !v) {
                                errors.push(format!(
                                    "step {n}: reads L1 {}..{} before it is written",
                                    r.offset,
                                    r.offset + r.bytes
                                ));
                            }
                            if !reading {
                                range.iter_mut().for_each(|v| *v = true);
                            }
                        }
                        Space::L2 if r.offset >= staging.0 => {
                            if r.offset + r.bytes > staging.1 {
                                errors.push(format!(
                                    "step {n}: staging range {}..{} beyond the staging area",
                                    r.offset,
                                    r.offset + r.bytes
                                ));
                                continue;
                            }
                            let range =
                                &mut st_valid[r.offset - staging.0..r.offset - staging.0 + r.bytes];
                            if reading && range.iter().any(|v| !v) {
                                errors.push(format!(
                                    "step {n}: reads staging {}..{} before it is written",
                                    r.offset,
                                    r.offset + r.bytes
                                ));
                            }
                            if !reading {
                                range.iter_mut().for_each(|v| *v = true);
                            }
                        }
                        Space::L2 => {
                            let inside = plan.l2_buffers.iter().any(|(o, lt)| {
                                *o <= r.offset
                                    && r.offset + r.bytes <= o + lt.size
                                    && lt.start <= layer
                                    && layer <= lt.end
                            });
                            if !inside {
                                errors.push(format!("step {n}: L2 range {}..{} is not inside a buffer alive at layer {layer}", r.offset, r.offset + r.bytes));
                            }
                        }
                        _ => {}
                    }
                }
                if let Some(t) = tensor {
                    if *store {
                        written[*t] += moved;
                    } else if !complete(q, &written, *t, &size_of) {
                        errors.push(format!(
                            "step {n}: layer {layer} reads tensor '{}' before all of it is stored",
                            q.tensors[*t].name
                        ));
                    }
                }
            }
            Step::Kernel { reads, writes, .. } => {
                for r in reads.iter().chain(std::iter::once(writes)) {
                    if let Some(e) = outside(r) {
                        errors.push(e);
                    }
                }
                if errors.is_empty() {
                    for r in reads {
                        if l1_valid[r.offset..r.offset + r.bytes].iter().any(|v| !v) {
                            errors.push(format!(
                                "step {n}: kernel reads L1 {}..{} before it is loaded",
                                r.offset,
                                r.offset + r.bytes
                            ));
                        }
                    }
                    l1_valid[writes.offset..writes.offset + writes.bytes]
                        .iter_mut()
                        .for_each(|v| *v = true);
                }
            }
        }
        if errors.len() > 20 {
            break;
        }
    }
    for &o in &q.outputs {
        if !complete(q, &written, o, &size_of) {
            errors.push(format!(
                "output '{}' is not completely stored",
                q.tensors[o].name
            ));
        }
    }
    errors
}

/// True when every byte of t has been stored (a concat when all its inputs are, a reshape when
/// its input is).
fn complete(
    q: &QGraph,
    written: &[usize],
    t: TensorId,
    size_of: &dyn Fn(TensorId) -> usize,
) -> bool {
    if written[t] >= size_of(t) || q.tensors[t].data.is_some() {
        return true;
    }
    match q
        .layers
        .iter()
        .find(|l| l.output == t)
        .map(|l| (&l.op, &l.inputs))
    {
        Some((QOp::Concat { .. }, ins)) => ins.iter().all(|&i| complete(q, written, i, size_of)),
        Some((QOp::Reshape, ins)) => complete(q, written, ins[0], size_of),
        _ => false,
    }
}
