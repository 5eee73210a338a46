//! The static schedule: every DMA transfer and kernel call of one inference, in order, with the
//! buffer addresses, as data (the C emitter only prints it), and a checker that replays it.
//!
//! Activations move L2 -> L1 by cluster DMA; those in L3 first go L3 -> L2 staging by micro-DMA.
//! Weights always stream from the flash image through L2 staging. The L1 layout of a layer is:
//! two input slots, two output slots, one or two weight slots, then int32 accumulators (or, for a
//! fused pair, the intermediate rows).

use serde::{Deserialize, Serialize};

use super::fuse::FusedTile;
use super::tile::{Geometry, Order, Tile};
use super::{Plan, TensorHome, chw};
use crate::ops::SecondInput;
use crate::quant::{QGraph, QOp, qgraph::TensorId};

/// A memory space.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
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
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct Region {
    /// space
    pub space: Space,
    /// first byte
    pub offset: usize,
    /// bytes spanned
    pub bytes: usize,
}

/// The DMA engine of a transfer.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub enum Engine {
    /// cluster DMA, L2 <-> L1
    Cluster,
    /// micro-DMA, L3/flash <-> L2
    Micro,
}

/// The shape of a transfer: `chunks` runs of `chunk` bytes, the source advancing by
/// `from_stride` and the destination by `to_stride` between runs (a 1-D copy is one chunk).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct Strides {
    /// number of runs
    pub chunks: usize,
    /// bytes per run
    pub chunk: usize,
    /// source bytes from one run to the next
    pub from_stride: usize,
    /// destination bytes from one run to the next
    pub to_stride: usize,
}

impl Strides {
    /// One contiguous run.
    pub fn contiguous(bytes: usize) -> Strides {
        Strides {
            chunks: 1,
            chunk: bytes,
            from_stride: bytes,
            to_stride: bytes,
        }
    }
}

/// What a kernel call computes and where its operands sit in L1: the tile's output rows and
/// channels, the input channels and rows loaded, and the L1 byte offsets of its buffers.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct KernelTile {
    /// output rows [start, end)
    pub rows: (usize, usize),
    /// output channels [start, end)
    pub channels: (usize, usize),
    /// input channels [start, end) in the input tile
    pub in_channels: (usize, usize),
    /// input rows [start, end) in the input tile
    pub in_rows: (usize, usize),
    /// first input-channel tile of this output tile (accumulators start at zero)
    pub first: bool,
    /// last input-channel tile (the output is requantized and written)
    pub last: bool,
    /// L1 offset of the input tile
    pub input: usize,
    /// L1 offset of a same-shape second operand (elementwise Add/Mul), right after the input
    pub input2: Option<usize>,
    /// L1 offset of the weights and per-channel constants (or a per-channel second operand)
    pub weights: usize,
    /// L1 offset of the output tile
    pub output: usize,
    /// L1 offset of the int32 accumulators (input-channel split only)
    pub acc: Option<usize>,
}

/// A block of a layer's constants in the weight image: the weights of output channels
/// `channels` over input channels `in_channels`, then their per-channel constants.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct ConstBlock {
    /// layer index
    pub layer: usize,
    /// output channels [start, end)
    pub channels: (usize, usize),
    /// input channels [start, end) (equal to `channels` for a channelwise layer)
    pub in_channels: (usize, usize),
    /// byte offset in the weight image
    pub offset: usize,
    /// bytes
    pub bytes: usize,
}

/// One step of the schedule.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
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
        /// how the bytes are laid out on both sides
        strides: Strides,
        /// the activation tensor read (on loads) or written (on stores), if any
        tensor: Option<TensorId>,
        /// true when this stores a layer's output
        store: bool,
    },
    /// a kernel call on one tile
    Kernel {
        /// layer index
        layer: usize,
        /// the tile and its L1 buffers
        tile: KernelTile,
        /// L1 ranges it reads
        reads: Vec<Region>,
        /// L1 range it writes
        writes: Region,
    },
}

/// What a step waits for before it is issued: per engine, the last transfer (a step index) that
/// must be complete. Each engine completes its queue in order, so a token also covers every
/// earlier transfer on that engine. A kernel needs no token: the runtime's walk resumes only when
/// a kernel is done, so every later step is issued after it.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct Waits {
    /// the last cluster-DMA transfer to wait for
    pub cluster: Option<usize>,
    /// the last micro-DMA transfer to wait for
    pub micro: Option<usize>,
}

/// The schedule of one inference.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Schedule {
    /// steps in issue order (prefetch order, see [`super::prefetch`])
    pub steps: Vec<Step>,
    /// each step's tokens, in step order
    #[serde(default)]
    pub waits: Vec<Waits>,
    /// per step: a transfer core 0 issues only after releasing the cores into the next kernel,
    /// while they compute ([`super::release`]); the tokens are those of that issue order
    #[serde(default)]
    pub deferred: Vec<bool>,
    /// index of the first step of each layer
    pub layer_start: Vec<usize>,
    /// bytes of the weight image
    pub flash_bytes: usize,
    /// the weight image's blocks, in image order
    pub blocks: Vec<ConstBlock>,
}

impl Schedule {
    /// The micro-DMA's work per inference: (transfers, line transfers). GAP8's HyperRAM driver
    /// runs a 2-D transfer as one transfer per line, so a transfer of `chunks` runs is
    /// `chunks` line transfers, a contiguous one is one.
    pub fn l3_transfers(&self) -> (u64, u64) {
        self.steps
            .iter()
            .filter_map(|s| match s {
                Step::Dma {
                    engine: Engine::Micro,
                    strides,
                    ..
                } => Some(strides.chunks as u64),
                _ => None,
            })
            .fold((0, 0), |(n, lines), c| (n + 1, lines + c))
    }
}

/// A piece of a tensor's channels c0..c1, rows r0..r1 in one home: the range it spans, the
/// tensor it belongs to, and its layout there (one run per channel unless the rows are whole).
struct Piece {
    region: Region,
    tensor: TensorId,
    chunks: usize,
    chunk: usize,
    stride: usize,
}

impl Piece {
    fn moved(&self) -> usize {
        self.chunks * self.chunk
    }
}

/// The pieces that hold channels c0..c1, rows r0..r1 of tensor t: one in its home, or, for a
/// concat whose inputs live apart (such as two caller frames), one per input it spans.
fn tensor_ranges(
    q: &QGraph,
    plan: &Plan,
    t: TensorId,
    c0: usize,
    c1: usize,
    r0: usize,
    r1: usize,
) -> Vec<Piece> {
    let [_, h, w] = chw(&q.tensors[t].shape);
    let b = q.tensors[t].qtype.bytes();
    let direct = |space: Space, base: usize| {
        let start = base + (c0 * h + r0) * w * b;
        let end = base + ((c1 - 1) * h + r1) * w * b;
        let whole_rows = r0 == 0 && r1 == h;
        let (chunks, chunk) = if whole_rows {
            (1, end - start)
        } else {
            (c1 - c0, (r1 - r0) * w * b)
        };
        vec![Piece {
            region: Region {
                space,
                offset: start,
                bytes: end - start,
            },
            tensor: t,
            chunks,
            chunk,
            stride: if whole_rows { chunk } else { h * w * b },
        }]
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
        super::tile::RowMap::Transposed { extent, stride } => {
            // input rows i with o0 <= i * stride - pad_top + k < o1 for some tap k < extent
            let lo = (o0 + pad_top).saturating_sub(extent - 1).div_ceil(stride);
            let hi = ((o1 - 1 + pad_top) / stride + 1).min(h);
            let lo = lo.min(h.saturating_sub(1));
            (lo, hi.max(lo + 1))
        }
        super::tile::RowMap::Same => (o0, o1),
    }
}

/// The head of an elementwise chain (see [`super::chain`]), computed on its tail's tiles.
struct Head<'g> {
    /// its layer
    layer: usize,
    /// where its second operand travels
    side: SecondInput,
    /// its own geometry
    geometry: &'g Geometry,
    /// the tail's second operand is the head's first, read in place (`chain::rereads_input`)
    rereads: bool,
}

/// A constant block's identity: layer, output channels, input channels.
type BlockKey = (usize, (usize, usize), (usize, usize));

struct Builder<'a> {
    q: &'a QGraph,
    plan: &'a Plan,
    steps: Vec<Step>,
    /// lay this layer's staging ranges out from the top of the staging area down (every other
    /// layer with steps), so that the next layer's first streams can fill staging while this
    /// layer's last ones still use it
    mirrored: bool,
    staging: usize,
    blocks: Vec<ConstBlock>,
    /// offset of each block already in the image, by (layer, channels, input channels)
    block_at: std::collections::BTreeMap<BlockKey, usize>,
    flash: usize,
}

impl Builder<'_> {
    /// A transfer laid out as `strides`.
    fn dma(
        &mut self,
        engine: Engine,
        (from, to): (Region, Region),
        strides: Strides,
        tensor: Option<TensorId>,
        store: bool,
    ) {
        self.steps.push(Step::Dma {
            engine,
            from,
            to,
            moved: strides.chunks * strides.chunk,
            strides,
            tensor,
            store,
        });
    }

    /// The staging range `slot` bytes into the staging area.
    fn staged(&self, slot: usize, bytes: usize) -> Region {
        let area = self.plan.l2.staging.bytes;
        let slot = match area.checked_sub(slot + bytes) {
            Some(mirror) if self.mirrored => mirror,
            _ => slot,
        };
        Region {
            space: Space::L2,
            offset: self.staging + slot,
            bytes,
        }
    }

    /// Moves channels c0..c1, rows r0..r1 of tensor t between its home and L1 at `l1`: loads
    /// it (packed in L1), or with `store` stores a packed L1 tile into it. A tensor in L3 goes
    /// through the staging range `slot` (micro-DMA on the L3 leg, cluster DMA on the L1 leg).
    /// Returns the bytes moved.
    fn transfer(
        &mut self,
        t: TensorId,
        (c0, c1): (usize, usize),
        (r0, r1): (usize, usize),
        l1: usize,
        slot: usize,
        store: bool,
    ) -> usize {
        // (home side, L1 side) as (from, to) in the direction of the transfer
        let ordered = |home: Region, near: Region| if store { (near, home) } else { (home, near) };
        let mut at = l1;
        for p in tensor_ranges(self.q, self.plan, t, c0, c1, r0, r1) {
            let moved = p.moved();
            let near = Region {
                space: Space::L1,
                offset: at,
                bytes: moved,
            };
            // strided in the tensor's home, packed in L1 and in staging
            let (from_stride, to_stride) = if store {
                (p.chunk, p.stride)
            } else {
                (p.stride, p.chunk)
            };
            let layout = Strides {
                chunks: p.chunks,
                chunk: p.chunk,
                from_stride,
                to_stride,
            };
            if p.region.space == Space::L3 {
                let st = self.staged(slot, moved);
                let l3_leg = (ordered(p.region, st), layout);
                let l1_leg = (ordered(st, near), Strides::contiguous(moved));
                if store {
                    self.dma(Engine::Cluster, l1_leg.0, l1_leg.1, None, false);
                    self.dma(Engine::Micro, l3_leg.0, l3_leg.1, Some(p.tensor), true);
                } else {
                    self.dma(Engine::Micro, l3_leg.0, l3_leg.1, Some(p.tensor), false);
                    self.dma(Engine::Cluster, l1_leg.0, l1_leg.1, None, false);
                }
            } else {
                self.dma(
                    Engine::Cluster,
                    ordered(p.region, near),
                    layout,
                    Some(p.tensor),
                    store,
                );
            }
            at += moved;
        }
        at - l1
    }

    /// Loads channels c0..c1, rows r0..r1 of tensor t into L1 at `l1`; returns the bytes loaded.
    fn load(
        &mut self,
        t: TensorId,
        channels: (usize, usize),
        rows: (usize, usize),
        l1: usize,
        slot: usize,
    ) -> usize {
        self.transfer(t, channels, rows, l1, slot, false)
    }

    /// Stores a packed output tile from L1 at `l1` to tensor t.
    fn store(
        &mut self,
        t: TensorId,
        channels: (usize, usize),
        rows: (usize, usize),
        l1: usize,
        slot: usize,
    ) {
        self.transfer(t, channels, rows, l1, slot, true);
    }

    /// The image offset of a constant block, appending the block on its first use.
    fn block(
        &mut self,
        layer: usize,
        channels: (usize, usize),
        in_ch: (usize, usize),
        bytes: usize,
    ) -> usize {
        if let Some(&offset) = self.block_at.get(&(layer, channels, in_ch)) {
            return offset;
        }
        let offset = self.flash;
        self.block_at.insert((layer, channels, in_ch), offset);
        self.blocks.push(ConstBlock {
            layer,
            channels,
            in_channels: in_ch,
            offset,
            bytes,
        });
        self.flash += bytes;
        offset
    }

    /// Streams a constant block from the weight image into L1 at `l1` through staging.
    fn constants(
        &mut self,
        (layer, channels, in_ch): (usize, (usize, usize), (usize, usize)),
        bytes: usize,
        l1: usize,
        slot: usize,
    ) {
        if bytes == 0 {
            return;
        }
        let flash = self.block(layer, channels, in_ch, bytes);
        let st = self.staged(slot, bytes);
        let image = Region {
            space: Space::Flash,
            offset: flash,
            bytes,
        };
        let l1 = Region {
            space: Space::L1,
            offset: l1,
            bytes,
        };
        self.dma(
            Engine::Micro,
            (image, st),
            Strides::contiguous(bytes),
            None,
            false,
        );
        self.dma(
            Engine::Cluster,
            (st, l1),
            Strides::contiguous(bytes),
            None,
            false,
        );
    }

    fn kernel(&mut self, layer: usize, tile: KernelTile, reads: Vec<Region>, writes: Region) {
        self.steps.push(Step::Kernel {
            layer,
            tile,
            reads,
            writes,
        });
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

/// An L1 range.
fn l1(offset: usize, bytes: usize) -> Region {
    Region {
        space: Space::L1,
        offset,
        bytes,
    }
}

/// Builds the schedule of a plan (of a graph whose every layer [`crate::ops::classify`] accepts,
/// as [`super::plan`] checks).
pub fn build(q: &QGraph, plan: &Plan) -> Result<Schedule, super::PlanError> {
    let mut b = Builder {
        q,
        plan,
        steps: Vec::new(),
        staging: plan.l2.staging.offset,
        mirrored: true,
        blocks: Vec::new(),
        block_at: Default::default(),
        flash: 0,
    };
    let mut layer_start = Vec::new();
    let (families, geos) = super::geometries(q)?;
    for (li, lp) in plan.layers.iter().enumerate() {
        layer_start.push(b.steps.len());
        let Some(g) = &geos[li] else { continue };
        if lp.fused_tile.is_some() || lp.tile.is_some() {
            b.mirrored = !b.mirrored;
        }
        match (lp.fused_tile, lp.fused_with, lp.tile) {
            // the pointwise layer of a fused pair computes its depthwise partner too
            (Some(t), Some(dwi), _) => {
                if let Some(dw) = &geos[dwi] {
                    b.fused_layer(dwi, li, dw, g, &t);
                }
            }
            // the tail of an elementwise chain computes its head too
            (None, Some(hi), Some(t)) => {
                if let (Some(cg), Some(hg)) = (
                    super::chain::geometry(q, &families, &geos, hi, li),
                    &geos[hi],
                ) {
                    let side = crate::ops::second_input(&q.layers[li], &families[li]);
                    let head = Head {
                        layer: hi,
                        side: crate::ops::second_input(&q.layers[hi], &families[hi]),
                        geometry: hg,
                        rereads: super::chain::rereads_input(q, hi, li),
                    };
                    b.plain_layer(li, &cg, &t, side, Some(head));
                }
            }
            // a layer computed on another layer's tiles
            (None, Some(_), None) => {}
            (_, _, Some(t)) => {
                let side = crate::ops::second_input(&q.layers[li], &families[li]);
                b.plain_layer(li, g, &t, side, None);
            }
            _ => {}
        }
    }
    let mut s = Schedule {
        steps: b.steps,
        waits: Vec::new(),
        deferred: Vec::new(),
        layer_start,
        flash_bytes: b.flash,
        blocks: b.blocks,
    };
    super::prefetch::reorder(&mut s, &plan.target.cost, &geos);
    Ok(s)
}

/// The tiles of a layer-by-layer tile `t` in loop order, as (row, channel, input-channel) tile
/// indices.
fn tile_order(g: &Geometry, t: &Tile) -> Vec<(usize, usize, usize)> {
    let (n_r, n_c, n_k) = super::tile::counts(g, t);
    let mut tiles = Vec::with_capacity(n_r * n_c * n_k);
    for a in 0..if t.order == Order::ChannelsOuter {
        n_c
    } else {
        n_r
    } {
        for b in 0..if t.order == Order::ChannelsOuter {
            n_r
        } else {
            n_c
        } {
            for k in 0..n_k {
                tiles.push(match t.order {
                    Order::ChannelsOuter => (b, a, k),
                    Order::RowsOuter => (a, b, k),
                });
            }
        }
    }
    tiles
}

impl Builder<'_> {
    /// The steps of layer `li` tiled on its own (or, with `head`, of the elementwise chain
    /// `head` -> `li` on `li`'s tiles, `g` the chain's geometry): for every tile, its weights
    /// (when they change; a chain's head's constants first), its input (when it changes; a
    /// same-shape second operand right after it, a chain's head's then its tail's), the kernel
    /// (a chain's head into the L1 intermediate, then the tail from it), and the store of a
    /// finished output tile; every address from `layout::plain`.
    fn plain_layer(
        &mut self,
        li: usize,
        g: &Geometry,
        t: &Tile,
        side: SecondInput,
        head: Option<Head>,
    ) {
        let l = &self.q.layers[li];
        let first_layer = head.as_ref().map_or(li, |h| h.layer);
        let rereads = head.as_ref().is_some_and(|h| h.rereads);
        let (x, output) = (self.q.layers[first_layer].inputs[0], l.output);
        let top = pad_top(&l.op);
        let [oc, oh, ow] = g.output;
        let ic = g.input[0];
        let lay = super::layout::plain(g, t);
        let (_, _, n_k) = super::tile::counts(g, t);
        let mut loaded_w: Option<(usize, usize)> = None;
        let mut loaded_in: Option<(usize, usize, usize)> = None;
        // bytes of the input slot's parts: the first operand, the head's second operand, the
        // (tail's) second operand; and of the weight slot's: the head's constants, the layer's
        let (mut x_bytes, mut head_side, mut side_bytes) = (0usize, 0usize, 0usize);
        let (mut head_w, mut w_bytes) = (0usize, 0usize);
        let (mut in_slot, mut out_slot, mut w_slot) = (1usize, 1usize, 1usize);
        for (r, c, k) in tile_order(g, t) {
            let (o0, o1) = (r * t.rows, ((r + 1) * t.rows).min(oh));
            let (c0, c1) = (c * t.channels, ((c + 1) * t.channels).min(oc));
            let (k0, k1) = if g.channelwise {
                (c0, c1)
            } else {
                (k * t.in_channels, ((k + 1) * t.in_channels).min(ic))
            };
            if loaded_w != Some((c, k)) {
                w_slot = (w_slot + 1) % lay.l1.weight_slots;
                let (wl1, wst) = (
                    lay.l1.weights[w_slot].offset,
                    lay.staging.weights[w_slot].offset,
                );
                (head_w, w_bytes) = self.tile_constants(
                    li,
                    g,
                    side,
                    head.as_ref(),
                    ((c0, c1), (k0, k1)),
                    (wl1, wst),
                );
                loaded_w = Some((c, k));
            }
            // rows-outer without an input split keeps the whole band of input channels
            let need_in = if !g.channelwise && t.order == Order::RowsOuter && n_k == 1 {
                (r, 0, 0)
            } else {
                (r, c, k)
            };
            let (i0, i1) = input_rows(g, top, o0, o1);
            if loaded_in != Some(need_in) {
                in_slot ^= 1;
                let (at, st) = (
                    lay.l1.input[in_slot].offset,
                    lay.staging.input[in_slot].offset,
                );
                x_bytes = self.load(x, (k0, k1), (i0, i1), at, st);
                head_side = 0;
                if let Some(Head {
                    side: SecondInput::WithInput(s),
                    ..
                }) = head
                {
                    let (at, st) = (at + x_bytes, st + x_bytes);
                    head_side = self.load(s, (k0, k1), (i0, i1), at, st);
                }
                side_bytes = 0;
                if let SecondInput::WithInput(s) = side {
                    let before = x_bytes + head_side;
                    side_bytes = if rereads {
                        // the chain's tail reads the head's first operand again, in place
                        x_bytes
                    } else {
                        self.load(s, (k0, k1), (i0, i1), at + before, st + before)
                    };
                }
                loaded_in = Some(need_in);
            }
            if k == 0 {
                out_slot ^= 1;
            }
            let input = lay.l1.input[in_slot].offset;
            let out = lay.l1.output[out_slot].offset;
            let weights = lay.l1.weights[w_slot].offset;
            let out_bytes = (c1 - c0) * (o1 - o0) * ow * g.out_bytes;
            let tile = KernelTile {
                rows: (o0, o1),
                channels: (c0, c1),
                in_channels: (k0, k1),
                in_rows: (i0, i1),
                first: k == 0,
                last: k + 1 == n_k,
                input,
                input2: None,
                weights,
                output: out,
                acc: lay.l1.acc.map(|a| a.offset),
            };
            let side_at = match side {
                SecondInput::WithInput(_) if rereads => input,
                _ => input + x_bytes + head_side,
            };
            let input2 = matches!(side, SecondInput::WithInput(_)).then_some(side_at);
            // the accumulators are scratch that only this layer's kernels touch
            match (&head, lay.l1.mid) {
                (Some(h), Some(mid)) => {
                    let mid_bytes = (c1 - c0) * (o1 - o0) * ow * h.geometry.out_bytes;
                    let head_tile = KernelTile {
                        input2: matches!(h.side, SecondInput::WithInput(_))
                            .then_some(input + x_bytes),
                        output: mid.offset,
                        ..tile
                    };
                    self.kernel(
                        h.layer,
                        head_tile,
                        vec![l1(input, x_bytes + head_side), l1(weights, head_w)],
                        l1(mid.offset, mid_bytes),
                    );
                    let reads = vec![
                        l1(mid.offset, mid_bytes),
                        l1(side_at, side_bytes),
                        l1(weights + head_w, w_bytes - head_w),
                    ];
                    let tail = KernelTile {
                        input: mid.offset,
                        input2,
                        weights: weights + head_w,
                        ..tile
                    };
                    self.kernel(li, tail, reads, l1(out, out_bytes));
                }
                _ => {
                    let reads = vec![l1(input, x_bytes + side_bytes), l1(weights, w_bytes)];
                    self.kernel(li, KernelTile { input2, ..tile }, reads, l1(out, out_bytes));
                }
            }
            if k + 1 == n_k {
                let st = lay.staging.output[out_slot].offset;
                self.store(output, (c0, c1), (o0, o1), out, st);
            }
        }
    }

    /// Loads a tile's constants (output channels and input channels `key`) into the weight slot
    /// at L1 offset `wl1` through staging `wst`: a chain's head's first, then layer `li`'s; the
    /// head's bytes and the slot's.
    fn tile_constants(
        &mut self,
        li: usize,
        g: &Geometry,
        side: SecondInput,
        head: Option<&Head>,
        key: ((usize, usize), (usize, usize)),
        (wl1, wst): (usize, usize),
    ) -> (usize, usize) {
        let ((c0, c1), (k0, k1)) = key;
        let pairs = if g.channelwise { 1 } else { k1 - k0 };
        let wbytes = (c1 - c0) * (pairs * g.weights_per_pair + g.params_per_channel);
        let mut head_w = 0;
        if let Some(h) = head {
            let own = (c1 - c0) * h.geometry.params_per_channel;
            head_w = self.consts_of((h.layer, h.side), key, own, (wl1, wst));
        }
        let head_params = head.map_or(0, |h| h.geometry.params_per_channel);
        let own = wbytes - (c1 - c0) * head_params;
        let at = (wl1 + head_w, wst + head_w);
        (head_w, head_w + self.consts_of((li, side), key, own, at))
    }

    /// Loads layer `layer`'s part of the constants slot for output channels `channels` (input
    /// channels `in_ch`) at L1 offset `wl1` through staging `wst`: its per-channel second operand
    /// (an activation), or its block of `bytes` from the weight image. Returns the bytes loaded.
    fn consts_of(
        &mut self,
        (layer, side): (usize, SecondInput),
        (channels, in_ch): ((usize, usize), (usize, usize)),
        bytes: usize,
        (wl1, wst): (usize, usize),
    ) -> usize {
        match side {
            SecondInput::InConstSlot(s) => self.load(s, channels, (0, 1), wl1, wst),
            _ => {
                self.constants((layer, channels, in_ch), bytes, wl1, wst);
                bytes
            }
        }
    }

    /// The steps of the fused pair depthwise `dwi` -> pointwise `li`: per row tile, the
    /// depthwise input, the depthwise constants (once), the depthwise kernel into the
    /// intermediate rows, then per pointwise channel tile its weights (when they stream), the
    /// pointwise kernel and the store; every address from `layout::fused`.
    fn fused_layer(&mut self, dwi: usize, li: usize, dw: &Geometry, pw: &Geometry, t: &FusedTile) {
        let q = self.q;
        let (dwx, output) = (q.layers[dwi].inputs[0], q.layers[li].output);
        let top = pad_top(&q.layers[dwi].op);
        let [oc, oh, ow] = pw.output;
        let k = dw.input[0];
        let lay = super::layout::fused(dw, pw, t);
        let (dwc, mid) = match (lay.l1.dw_consts, lay.l1.mid) {
            (Some(d), Some(m)) => (d, m),
            _ => return,
        };
        let dw_staged = lay.staging.dw_consts.map_or(0, |s| s.offset);
        let n_r = oh.div_ceil(t.rows);
        let n_c = oc.div_ceil(t.channels);
        let mut pw_slot = lay.l1.weight_slots - 1;
        let mut slot = 0;
        for r in 0..n_r {
            let (o0, o1) = (r * t.rows, ((r + 1) * t.rows).min(oh));
            let (i0, i1) = input_rows(dw, top, o0, o1);
            let input = lay.l1.input[slot].offset;
            let moved = self.load(dwx, (0, k), (i0, i1), input, lay.staging.input[slot].offset);
            if r == 0 {
                // the depthwise weights stay in L1 for the whole layer
                self.constants((dwi, (0, k), (0, k)), dwc.bytes, dwc.offset, dw_staged);
            }
            let mid_bytes = k * (o1 - o0) * ow * dw.out_bytes;
            self.kernel(
                dwi,
                KernelTile {
                    rows: (o0, o1),
                    channels: (0, k),
                    in_channels: (0, k),
                    in_rows: (i0, i1),
                    first: true,
                    last: true,
                    input,
                    input2: None,
                    weights: dwc.offset,
                    output: mid.offset,
                    acc: None,
                },
                vec![l1(input, moved), l1(dwc.offset, dwc.bytes)],
                l1(mid.offset, mid_bytes),
            );
            for cix in 0..n_c {
                let (c0, c1) = (cix * t.channels, ((cix + 1) * t.channels).min(oc));
                let wbytes = (c1 - c0) * (k * pw.weights_per_pair + pw.params_per_channel);
                if n_c > 1 || r == 0 {
                    pw_slot = (pw_slot + 1) % lay.l1.weight_slots;
                    let at = lay.l1.weights[pw_slot].offset;
                    let st = lay.staging.weights[pw_slot].offset;
                    self.constants((li, (c0, c1), (0, k)), wbytes, at, st);
                }
                let w = lay.l1.weights[pw_slot].offset;
                let out = lay.l1.output[slot].offset;
                self.kernel(
                    li,
                    KernelTile {
                        rows: (o0, o1),
                        channels: (c0, c1),
                        in_channels: (0, k),
                        in_rows: (o0, o1),
                        first: true,
                        last: true,
                        input: mid.offset,
                        input2: None,
                        weights: w,
                        output: out,
                        acc: None,
                    },
                    vec![l1(mid.offset, mid_bytes), l1(w, wbytes)],
                    l1(out, (c1 - c0) * (o1 - o0) * ow * pw.out_bytes),
                );
                let st = lay.staging.output[slot].offset;
                self.store(output, (c0, c1), (o0, o1), out, st);
            }
            slot ^= 1;
        }
    }
}

/// Every violation the replay of the schedule finds (the first few dozen); see
/// [`super::replay`]. [`check`] is the verifier form the pipeline runs.
pub fn violations(q: &QGraph, plan: &Plan, s: &Schedule) -> Vec<String> {
    super::replay::violations(q, plan, s)
}

/// The schedule verifier: `Error::Verify` with every violation the replay ([`violations`]) or
/// the race checker ([`super::races`]) finds.
pub fn check(q: &QGraph, plan: &Plan, s: &Schedule) -> crate::Result<()> {
    for (stage, problems) in [
        ("schedule replay", violations(q, plan, s)),
        ("race check", super::races::races(q, s)),
    ] {
        if !problems.is_empty() {
            return Err(crate::Error::Verify {
                file: q.source.clone(),
                stage,
                problems,
            });
        }
    }
    Ok(())
}
