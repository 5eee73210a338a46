//! Per-layer L1 tiling: the tile (output rows x output channels, with an input-channel split and
//! int32 accumulators for dense convolutions) that fits the L1 budget and minimises the cost
//! model's cycles, found by searching the whole space.

use serde::{Deserialize, Serialize};

use crate::target::{CostModel, KernelClass};

/// How output rows map to the input rows a tile needs.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum RowMap {
    /// a sliding window: rows (t-1)*stride + extent
    Window {
        /// dilated kernel height
        extent: usize,
        /// row stride
        stride: usize,
    },
    /// upsampling by an integer factor (linear interpolation reads one more row on each side)
    Upsample {
        /// factor
        factor: usize,
    },
    /// a transposed convolution: output row `i * stride - pad + k` reads input row `i` for the
    /// taps `k < extent`
    Transposed {
        /// kernel height
        extent: usize,
        /// row stride (of the output)
        stride: usize,
    },
    /// output row r reads input row r
    Same,
}

impl RowMap {
    /// Input rows needed for `rows` output rows (not clipped to the input).
    pub fn input_rows(&self, rows: usize) -> usize {
        match *self {
            RowMap::Window { extent, stride } => (rows - 1) * stride + extent,
            RowMap::Upsample { factor } => rows.div_ceil(factor) + 2,
            RowMap::Transposed { extent, stride } => (rows + extent - 2) / stride + 1,
            RowMap::Same => rows,
        }
    }
}

/// What the tiler needs to know about one kernel.
#[derive(Clone, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub struct Geometry {
    /// cost class
    pub class: KernelClass,
    /// input channels, height, width
    pub input: [usize; 3],
    /// bytes per input element (sum over inputs that are tiled alongside, e.g. both Add inputs)
    pub in_bytes: usize,
    /// output channels, height, width
    pub output: [usize; 3],
    /// bytes per output element
    pub out_bytes: usize,
    /// input rows per output rows
    pub rows: RowMap,
    /// each output channel reads only its own input channel(s): depthwise, pooling, elementwise
    pub channelwise: bool,
    /// weight bytes per output channel and input channel (kh * kw for int8 weights; 0 if none)
    pub weights_per_pair: usize,
    /// constant bytes per output channel (bias, multiplier, shift; or a small broadcast operand)
    pub params_per_channel: usize,
    /// MACs, or elements for the elementwise class
    pub work: u64,
    /// an elementwise chain: the kernel computed on the same tile just before this one, whose
    /// output only this one reads (see [`super::chain`]); None for a layer on its own
    #[serde(default)]
    pub head: Option<ChainHead>,
    /// the kernel runs at the cost model's int16 rate: an operand has 16-bit codes, or the output
    /// of a kernel without MACs (a convolution's MAC loop does not depend on its output's type)
    #[serde(default)]
    pub wide: bool,
}

impl Geometry {
    /// The kernel's compute cycles (its own, without a chain's head) under `cm`, at its rate
    /// whatever the tiles: the compute bound, and a lower bound of [`Self::tiled_compute_cycles`].
    pub fn compute_cycles(&self, cm: &CostModel) -> f64 {
        cm.kernel_cycles(self.class, self.work, self.wide)
            + self.output_units() * cm.unit_cycles(self.class)
    }

    /// The units of output the cost model prices beside the work ([`CostModel::unit_cycles`]):
    /// output elements of a 1x1, output rows of one channel of a depthwise.
    pub fn output_units(&self) -> f64 {
        let [c, h, w] = self.output;
        match self.class {
            KernelClass::Pointwise => (c * h * w) as f64,
            KernelClass::Depthwise => (c * h) as f64,
            _ => 0.0,
        }
    }

    /// The cycles one tile of `channels` x `rows` outputs over `in_channels` input channels
    /// costs beyond its share of [`Self::compute_cycles`], as a factor: under a cost model that
    /// prices the GAP8 1x1 form's split between the cores (`CostModel::pointwise_partial_group_cost`),
    /// its busiest core over the even share, with the packing and the per-output work it
    /// repeats ([`super::core_split::pointwise_factor`]); 1.0 for other kernels and models.
    pub fn tile_factor(
        &self,
        cm: &CostModel,
        channels: usize,
        rows: usize,
        in_channels: usize,
    ) -> f64 {
        self.partial_group_cost(cm).map_or(1.0, |partial| {
            let counts = self.step_counts();
            super::core_split::pointwise_factor(
                [channels, rows, in_channels],
                [self.output[0], self.input[0], self.output[2]],
                counts.partial_cost(partial),
                counts,
            )
        })
    }

    /// The L1 bytes of the GAP8 1x1 form's packing buffers for tiles of `in_channels` input
    /// channels: [`super::core_split::pack_bytes`] for a pointwise convolution (the form the
    /// step functions take), else 0.
    pub fn pack_bytes(&self, in_channels: usize) -> usize {
        if self.takes_steps() {
            super::core_split::pack_bytes(in_channels, self.step_counts())
        } else {
            0
        }
    }

    /// A 1x1 kernel: the form the GAP8 step functions take, over 8-bit or 16-bit codes.
    fn takes_steps(&self) -> bool {
        self.class == KernelClass::Pointwise
    }

    /// The static counts of the GAP8 1x1 form's packed path for this kernel's input codes (a
    /// convolution is `wide` exactly when its input has 16-bit codes).
    fn step_counts(&self) -> super::core_split::StepCounts {
        super::core_split::StepCounts::of(if self.wide { 2 } else { 1 })
    }

    /// The cost model's price of a channel outside whole 8-channel groups of 8-bit codes, where
    /// it prices this kernel's split between the cores: a 1x1 kernel (the step functions' form).
    fn partial_group_cost(&self, cm: &CostModel) -> Option<f64> {
        cm.pointwise_partial_group_cost
            .filter(|_| self.takes_steps())
    }

    /// The kernel's compute cycles when tiled by `channels` x `rows` x `in_channels`: every
    /// tile (the whole ones and the remainders) at its share of [`Self::compute_cycles`] times
    /// its [`Self::tile_factor`].
    pub fn tiled_compute_cycles(
        &self,
        cm: &CostModel,
        channels: usize,
        rows: usize,
        in_channels: usize,
    ) -> f64 {
        let base = self.compute_cycles(cm);
        if self.partial_group_cost(cm).is_none() {
            return base;
        }
        let ([oc, oh, _], ic) = (self.output, self.input[0]);
        let (channels, rows) = (channels.clamp(1, oc.max(1)), rows.clamp(1, oh.max(1)));
        let in_channels = in_channels.clamp(1, ic.max(1));
        // (size, tiles of that size) along an axis: the whole tiles and the remainder
        let sizes = |n: usize, t: usize| {
            let whole = n / t;
            [(t, whole), (n - whole * t, 1)]
        };
        let mut weighted = 0.0;
        for (c, nc) in sizes(oc, channels) {
            for (r, nr) in sizes(oh, rows) {
                for (k, nk) in sizes(ic, in_channels) {
                    if c > 0 && r > 0 && k > 0 {
                        weighted +=
                            self.tile_factor(cm, c, r, k) * (c * r * k * nc * nr * nk) as f64;
                    }
                }
            }
        }
        base * weighted / (oc * oh * ic).max(1) as f64
    }
}

/// The first kernel of an elementwise chain, run on every tile before the layer's own kernel
/// into an L1 intermediate that never leaves L1.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub struct ChainHead {
    /// its cost class
    pub class: KernelClass,
    /// its work (elements)
    pub work: u64,
    /// bytes per element of the intermediate it writes
    pub mid_bytes: usize,
    /// it has 16-bit operands or output
    pub wide: bool,
}

impl Geometry {
    /// Whether a tile may hold some of the input channels only: a dense convolution keeps
    /// partial sums across input-channel tiles; a kernel without weights that reads across
    /// channels (a channel gather) needs all of them in every tile.
    pub fn splits_inputs(&self) -> bool {
        !self.channelwise && self.weights_per_pair > 0
    }
}

/// Loop order of a dense convolution's tiles.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum Order {
    /// weights loaded once per channel tile; the input is re-read for every channel tile
    ChannelsOuter,
    /// input rows loaded once per row tile; the weights are re-read for every row tile
    RowsOuter,
}

/// One tiling choice.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub struct Tile {
    /// output rows per tile
    pub rows: usize,
    /// output channels per tile
    pub channels: usize,
    /// input channels per tile (dense convolutions; equal to `channels` for channelwise kernels)
    pub in_channels: usize,
    /// loop order
    pub order: Order,
}

/// Where a layer's operands live, which decides what the micro-DMA moves.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub struct Homes {
    /// the input is in L3
    pub input_l3: bool,
    /// the output is in L3
    pub output_l3: bool,
}

/// The cost of one tiling choice.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct TileCost {
    /// estimated cycles: max(compute, cluster DMA, micro-DMA) + exposed first load and last store
    pub cycles: f64,
    /// compute cycles including one launch per tile
    pub compute: f64,
    /// cluster-DMA cycles
    pub dma: f64,
    /// micro-DMA cycles
    pub l3: f64,
    /// L1 bytes the tile's buffers take
    pub l1_bytes: usize,
    /// number of tiles
    pub tiles: usize,
    /// bytes moved between L2 and L1
    pub l2_l1_bytes: u64,
    /// bytes moved between L3 and L2
    pub l3_bytes: u64,
}

/// Input rows read by all row tiles of `rows` output rows each (the last tile may be shorter),
/// clipped to the input height.
fn band_rows(g: &Geometry, rows: usize) -> usize {
    let (oh, ih) = (g.output[1], g.input[1]);
    let full = oh / rows;
    let rest = oh % rows;
    let clip = |r: usize| g.rows.input_rows(r).min(ih);
    full * clip(rows) + if rest > 0 { clip(rest) } else { 0 }
}

/// The sizes of a tile's L1 buffers, in bytes; `plan::layout` lays them out (offsets, slots,
/// staging), and everything else reads that layout.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct Footprint {
    /// one input tile
    pub input: usize,
    /// one output tile
    pub output: usize,
    /// one weight (+ per-channel constants) tile
    pub weights: usize,
    /// int32 accumulators (input-channel split only)
    pub acc: usize,
    /// weight buffers: 2 when weights stream (double-buffered), else 1
    pub weight_buffers: usize,
    /// an elementwise chain's intermediate tile (0 for a layer on its own)
    pub mid: usize,
    /// the GAP8 1x1 form's per-core packing buffers (0 but for 8-bit pointwise convolutions;
    /// [`super::core_split::pack_bytes`])
    pub pack: usize,
}

/// Tile counts along rows, channels and input channels.
pub fn counts(g: &Geometry, t: &Tile) -> (usize, usize, usize) {
    let n_k = if g.channelwise {
        1
    } else {
        g.input[0].div_ceil(t.in_channels)
    };
    (
        g.output[1].div_ceil(t.rows),
        g.output[0].div_ceil(t.channels),
        n_k,
    )
}

/// The L1 buffers `t` needs.
pub fn footprint(g: &Geometry, t: &Tile) -> Footprint {
    let (n_r, n_c, n_k) = counts(g, t);
    let cin_tile = if g.channelwise {
        t.channels
    } else {
        t.in_channels
    };
    let w_pairs = if g.channelwise { 1 } else { t.in_channels };
    let streamed = if g.channelwise {
        n_c > 1
    } else {
        match t.order {
            Order::ChannelsOuter if n_k == 1 => n_c > 1,
            Order::ChannelsOuter => true,
            Order::RowsOuter => n_r * n_c * n_k > 1,
        }
    };
    Footprint {
        input: cin_tile * g.rows.input_rows(t.rows).min(g.input[1]) * g.input[2] * g.in_bytes,
        output: t.channels * t.rows * g.output[2] * g.out_bytes,
        weights: t.channels * w_pairs * g.weights_per_pair + t.channels * g.params_per_channel,
        acc: if n_k > 1 {
            4 * t.channels * t.rows * g.output[2]
        } else {
            0
        },
        weight_buffers: if streamed { 2 } else { 1 },
        mid: g
            .head
            .map_or(0, |h| t.channels * t.rows * g.output[2] * h.mid_bytes),
        pack: g.pack_bytes(cin_tile),
    }
}

/// The cycles outside the overlapped steady state, as (first, last): loading the first input
/// tile (`in_tile` bytes in `in_lines` runs where it is in L3) and `const_loads` constant tiles
/// (`consts` bytes, from the flash image) before compute starts, and storing the last output
/// tile (`out_tile` bytes, `out_lines` runs) after it ends.
pub fn exposed(
    cm: &CostModel,
    homes: Homes,
    (in_tile, in_lines): (usize, u64),
    consts: usize,
    const_loads: u64,
    (out_tile, out_lines): (usize, u64),
) -> (f64, f64) {
    let first = cm.dma_cycles((in_tile + consts) as u64, 1 + const_loads)
        + if homes.input_l3 {
            cm.l3_cycles(in_tile as u64, 1, in_lines)
        } else {
            0.0
        }
        + cm.l3_cycles(consts as u64, const_loads, const_loads);
    let last = cm.dma_cycles(out_tile as u64, 1)
        + if homes.output_l3 {
            cm.l3_cycles(out_tile as u64, 1, out_lines)
        } else {
            0.0
        };
    (first, last)
}

/// The runs a tile of `channels` channels and `rows` of a tensor's `height` rows is in its home
/// (channel-major): one when the rows are whole, else one per channel.
pub fn tile_lines(channels: usize, rows: usize, height: usize) -> u64 {
    if rows >= height { 1 } else { channels as u64 }
}

/// The cost of `t` for geometry `g` under cost model `cm`.
pub fn cost(g: &Geometry, t: &Tile, cm: &CostModel, homes: Homes) -> TileCost {
    let [ic, _, iw] = g.input;
    let [oc, oh, ow] = g.output;
    let (n_r, n_c, n_k) = counts(g, t);
    let tiles = n_r * n_c * n_k;
    let fp = footprint(g, t);
    let (in_tile, out_tile, w_tile) = (fp.input, fp.output, fp.weights);
    let band = band_rows(g, t.rows) as u64;
    let all_weights = (oc * if g.channelwise { 1 } else { ic } * g.weights_per_pair
        + oc * g.params_per_channel) as u64;
    let total_in_once = band * (iw * ic * g.in_bytes) as u64;
    // traffic and transfer counts for the loop order
    let (in_bytes, w_bytes, w_loads) = if g.channelwise {
        (total_in_once, all_weights, n_c as u64)
    } else if t.order == Order::ChannelsOuter && n_k == 1 {
        (total_in_once * n_c as u64, all_weights, n_c as u64)
    } else {
        (
            total_in_once * n_c as u64,
            all_weights * n_r as u64,
            tiles as u64,
        )
    };
    // rows-outer keeps a row band of all input channels in L1 and reuses it for every channel tile
    let in_bytes = if !g.channelwise && t.order == Order::RowsOuter && n_k == 1 {
        total_in_once
    } else {
        in_bytes
    };
    let l1_bytes = super::layout::plain_l1_bytes(&fp);
    let out_bytes = (oc * oh * ow * g.out_bytes) as u64;
    let in_loads = if !g.channelwise && t.order == Order::RowsOuter && n_k == 1 {
        (n_r * n_k) as u64
    } else {
        tiles as u64
    };
    let out_stores = (n_r * n_c) as u64;
    let l2_l1_bytes = in_bytes + w_bytes + out_bytes;
    let dma = cm.dma_cycles(l2_l1_bytes, in_loads + w_loads + out_stores);
    let mut l3_bytes = w_bytes;
    let mut l3_transfers = w_loads;
    let mut l3_lines = w_loads;
    let cin_tile = if g.channelwise {
        t.channels
    } else {
        t.in_channels
    };
    let in_lines = tile_lines(cin_tile, g.rows.input_rows(t.rows), g.input[1]);
    let out_lines = tile_lines(t.channels, t.rows, oh);
    if homes.input_l3 {
        l3_bytes += in_bytes;
        l3_transfers += in_loads;
        l3_lines += in_loads * in_lines;
    }
    if homes.output_l3 {
        l3_bytes += out_bytes;
        l3_transfers += out_stores;
        l3_lines += out_stores * out_lines;
    }
    let l3 = cm.l3_cycles(l3_bytes, l3_transfers, l3_lines);
    // the executor walks every kernel and transfer step on one core, between the kernels (a
    // chain runs two kernels per tile)
    let weight_loads = if w_tile > 0 { w_loads } else { 0 };
    let kernels = tiles as u64 * (1 + g.head.is_some() as u64);
    let steps = kernels + in_loads + weight_loads + out_stores + l3_transfers;
    let compute = g.tiled_compute_cycles(cm, t.channels, t.rows, t.in_channels)
        + g.head
            .map_or(0.0, |h| cm.kernel_cycles(h.class, h.work, h.wide))
        + cm.fork_cycles
        + kernels as f64 * (cm.launch_cycles + cm.release_cycles)
        + steps as f64 * cm.step_cycles;
    let (first, last) = exposed(
        cm,
        homes,
        (in_tile, in_lines),
        w_tile,
        1,
        (out_tile, out_lines),
    );
    TileCost {
        cycles: compute.max(dma).max(l3) + first + last,
        compute,
        dma,
        l3,
        l1_bytes,
        tiles,
        l2_l1_bytes,
        l3_bytes,
    }
}

/// The best tile, its cost and what bound the choice.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Choice {
    /// the tile
    pub tile: Tile,
    /// its cost
    pub cost: TileCost,
    /// what limits the chosen tile
    pub binding: Binding,
}

/// What limits a layer's chosen tile.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub enum Binding {
    /// a larger tile would be cheaper but does not fit L1
    L1Capacity,
    /// compute dominates (memory is hidden)
    Compute,
    /// cluster DMA L2 <-> L1 dominates
    ClusterDma,
    /// micro-DMA L3 <-> L2 dominates
    L3Traffic,
}

fn orders(g: &Geometry) -> &'static [Order] {
    if g.channelwise {
        &[Order::ChannelsOuter]
    } else {
        &[Order::ChannelsOuter, Order::RowsOuter]
    }
}

/// Strictly better: fewer cycles, then fewer L1 bytes, then larger tiles (for a stable answer).
fn better(a: &(Tile, TileCost), b: &(Tile, TileCost)) -> bool {
    let key = |x: &(Tile, TileCost)| {
        (
            x.1.cycles,
            x.1.l1_bytes,
            usize::MAX - x.0.rows,
            usize::MAX - x.0.channels,
            usize::MAX - x.0.in_channels,
            x.0.order == Order::RowsOuter,
        )
    };
    key(a).partial_cmp(&key(b)) == Some(std::cmp::Ordering::Less)
}

/// The largest row count in 1..=limit whose tile fits `l1`, by bisection: below the full height
/// (where weights may stop streaming) a tile's L1 bytes never decrease with its rows.
fn max_rows(
    g: &Geometry,
    cm: &CostModel,
    homes: Homes,
    l1: usize,
    base: Tile,
    limit: usize,
) -> usize {
    let fits = |rows: usize| cost(g, &Tile { rows, ..base }, cm, homes).l1_bytes <= l1;
    let (mut lo, mut hi) = (0, limit);
    while lo < hi {
        let mid = (lo + hi).div_ceil(2);
        if fits(mid) { lo = mid } else { hi = mid - 1 }
    }
    lo
}

/// The tile sizes worth trying along a dimension of `n`: for a given number of tiles k, the
/// smallest size that needs only k tiles, ceil(n / k), moves the same bytes with no more L1 and
/// no more exposed latency than any larger size with k tiles, so it dominates them.
pub fn balanced(n: usize) -> Vec<usize> {
    let mut v: Vec<usize> = (1..=n).map(|k| n.div_ceil(k)).collect();
    v.dedup();
    v.reverse();
    v
}

/// Finds the cheapest tile that fits `l1`: for every loop order and balanced channel and
/// input-channel tile, every balanced row count that fits (bounded by bisection) and the full
/// height are evaluated, except those whose compute lower bound already exceeds the best.
/// Returns Err with the smallest L1 budget any tile needs when none fits.
pub fn solve(g: &Geometry, cm: &CostModel, homes: Homes, l1: usize) -> Result<Choice, usize> {
    let [ic, _, _] = g.input;
    let [oc, oh, _] = g.output;
    let mut best: Option<(Tile, TileCost)> = None;
    let mut unconstrained: Option<(Tile, TileCost)> = None;
    let mut smallest = usize::MAX;
    // a lower bound of any tile's cycles, the first terms of `cost`'s compute sum in its order
    // (so never above it in floating point): a tile whose bound exceeds the best so far cannot
    // win, even on a tie-break, and is not costed
    let fixed = g.compute_cycles(cm)
        + g.head
            .map_or(0.0, |h| cm.kernel_cycles(h.class, h.work, h.wide));
    let kernels_per_tile = 1 + g.head.is_some() as u64;
    let consider = |tile: Tile, best: &mut Option<(Tile, TileCost)>| {
        if let Some((_, b)) = best {
            let (n_r, n_c, n_k) = counts(g, &tile);
            let kernels = (n_r * n_c * n_k) as u64 * kernels_per_tile;
            if fixed + kernels as f64 * cm.launch_cycles > b.cycles {
                return;
            }
        }
        let c = cost(g, &tile, cm, homes);
        if c.l1_bytes <= l1 && best.as_ref().is_none_or(|b| better(&(tile, c), b)) {
            *best = Some((tile, c));
        }
    };
    for &order in orders(g) {
        for channels in 1..=oc {
            let ks: Vec<usize> = if g.channelwise {
                vec![channels]
            } else if g.splits_inputs() {
                (1..=ic).collect()
            } else {
                vec![ic]
            };
            for in_channels in ks {
                let base = Tile {
                    rows: 1,
                    channels,
                    in_channels,
                    order,
                };
                smallest = smallest.min(cost(g, &base, cm, homes).l1_bytes);
                for rows in 1..=max_rows(g, cm, homes, l1, base, oh.saturating_sub(1)) {
                    consider(Tile { rows, ..base }, &mut best);
                }
                consider(Tile { rows: oh, ..base }, &mut best);
                // the best tile with unlimited L1, to tell whether L1 bound the choice
                let full = Tile { rows: oh, ..base };
                let c = cost(g, &full, cm, homes);
                if unconstrained.as_ref().is_none_or(|u| better(&(full, c), u)) {
                    unconstrained = Some((full, c));
                }
            }
        }
    }
    let (tile, cost) = best.ok_or(smallest)?;
    let free = unconstrained.map_or(cost.cycles, |u| u.1.cycles);
    let binding = if cost.cycles > free * (1.0 + 1e-9) {
        Binding::L1Capacity
    } else if cost.compute >= cost.dma && cost.compute >= cost.l3 {
        Binding::Compute
    } else if cost.dma >= cost.l3 {
        Binding::ClusterDma
    } else {
        Binding::L3Traffic
    };
    Ok(Choice {
        tile,
        cost,
        binding,
    })
}

/// What [`solve`]'s answer depends on besides the cost model: the geometry, the homes, the L1
/// budget.
type MemoKey = (Geometry, Homes, usize);

/// [`solve`] remembered: planning asks for the same layer's tile many times (the layer-by-layer
/// plan the fused one is judged against, every round of growing the staging, the fusion
/// decisions), with the same geometry, homes and L1 budget; the answer is computed once. One
/// memo serves one cost model (one planning run); it is shared between threads.
#[derive(Debug, Default)]
pub struct Memo {
    solved: std::sync::Mutex<std::collections::HashMap<MemoKey, Result<Choice, usize>>>,
}

impl Memo {
    /// [`solve`]`(g, cm, homes, l1)`, computed on the first call with these arguments.
    pub fn solve(
        &self,
        g: &Geometry,
        cm: &CostModel,
        homes: Homes,
        l1: usize,
    ) -> Result<Choice, usize> {
        let key = (g.clone(), homes, l1);
        let known = self.solved.lock().ok().and_then(|m| m.get(&key).copied());
        if let Some(answer) = known {
            return answer;
        }
        // (solved outside the lock: two threads asking at once both compute the same answer)
        let answer = solve(g, cm, homes, l1);
        if let Ok(mut m) = self.solved.lock() {
            m.insert(key, answer);
        }
        answer
    }
}
