//! Fusion beyond layer by layer: a depthwise convolution whose only reader is a pointwise
//! convolution is computed on the same L1 tile, so the intermediate never leaves L1.
//!
//! A fused tile covers `rows` output rows: the depthwise kernel computes those rows of every
//! intermediate channel into L1, then the pointwise kernel consumes them for its channel tiles.

use serde::{Deserialize, Serialize};

use super::tile::{Geometry, Homes, RowMap, TileCost};
use crate::target::CostModel;

/// A fused tile: output rows, and the pointwise output channels per inner tile.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct FusedTile {
    /// output rows per tile (of both kernels: the pointwise keeps the spatial size)
    pub rows: usize,
    /// pointwise output channels per inner tile
    pub channels: usize,
}

/// The cost of a fused tile for depthwise `dw` then pointwise `pw`; `homes` are the depthwise
/// input's and the pointwise output's.
pub fn cost(dw: &Geometry, pw: &Geometry, t: &FusedTile, cm: &CostModel, homes: Homes) -> TileCost {
    let [k, ih, iw] = dw.input;
    let [_, oh, ow] = dw.output;
    let m = pw.output[0];
    let n_r = oh.div_ceil(t.rows);
    let n_c = m.div_ceil(t.channels);
    let rows_in = |r: usize| dw.rows.input_rows(r).min(ih);
    let in_tile = k * rows_in(t.rows) * iw * dw.in_bytes;
    let dw_consts = k * (dw.weights_per_pair + dw.params_per_channel);
    let pw_tile = t.channels * (k * pw.weights_per_pair + pw.params_per_channel);
    let out_tile = t.channels * t.rows * ow * pw.out_bytes;
    // the pointwise weights stay in L1 when one channel tile holds them all
    let pw_streamed = n_c > 1;
    let l1_bytes = super::layout::fused(dw, pw, t).l1.bytes();
    let band = (oh / t.rows) * rows_in(t.rows)
        + if oh % t.rows > 0 {
            rows_in(oh % t.rows)
        } else {
            0
        };
    let in_bytes = (band * k * iw * dw.in_bytes) as u64;
    let all_pw = (m * (k * pw.weights_per_pair + pw.params_per_channel)) as u64;
    let pw_bytes = if pw_streamed {
        all_pw * n_r as u64
    } else {
        all_pw
    };
    let pw_loads = if pw_streamed { (n_r * n_c) as u64 } else { 1 };
    let out_bytes = (m * oh * ow * pw.out_bytes) as u64;
    let l2_l1_bytes = in_bytes + dw_consts as u64 + pw_bytes + out_bytes;
    let transfers = n_r as u64 + 1 + pw_loads + (n_r * n_c) as u64;
    let dma = cm.dma_cycles(l2_l1_bytes, transfers);
    let mut l3_bytes = dw_consts as u64 + pw_bytes;
    let mut l3_transfers = 1 + pw_loads;
    let mut l3_lines = l3_transfers;
    let in_lines = super::tile::tile_lines(k, rows_in(t.rows), dw.input[1]);
    let out_lines = super::tile::tile_lines(t.channels, t.rows, oh);
    if homes.input_l3 {
        l3_bytes += in_bytes;
        l3_transfers += n_r as u64;
        l3_lines += n_r as u64 * in_lines;
    }
    if homes.output_l3 {
        l3_bytes += out_bytes;
        l3_transfers += (n_r * n_c) as u64;
        l3_lines += (n_r * n_c) as u64 * out_lines;
    }
    let l3 = cm.l3_cycles(l3_bytes, l3_transfers, l3_lines);
    let tiles = n_r * (1 + n_c);
    // the executor walks every kernel and transfer step on one core, between the kernels
    let steps = tiles as u64 + transfers + l3_transfers;
    let compute = dw.compute_cycles(cm)
        + pw.tiled_compute_cycles(cm, t.channels, t.rows, pw.input[0])
        + cm.fork_cycles
        + tiles as f64 * (cm.launch_cycles + cm.release_cycles)
        + steps as f64 * cm.step_cycles;
    let (first, last) = super::tile::exposed(
        cm,
        homes,
        (in_tile, in_lines),
        dw_consts + pw_tile,
        2,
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

/// The cheapest fused tile that fits `l1`, over every balanced row count and channel tile (see
/// `tile::balanced` for why the others cannot win).
///
/// `staging` caps the L2 staging the tile may stream through, so fusing never takes L2 from the
/// arena.
pub fn solve(
    dw: &Geometry,
    pw: &Geometry,
    cm: &CostModel,
    homes: Homes,
    l1: usize,
    staging: usize,
) -> Option<(FusedTile, TileCost)> {
    let mut best: Option<(FusedTile, TileCost)> = None;
    for rows in super::tile::balanced(dw.output[1]) {
        for channels in super::tile::balanced(pw.output[0]) {
            let t = FusedTile { rows, channels };
            let c = cost(dw, pw, &t, cm, homes);
            if c.l1_bytes <= l1
                && super::layout::fused(dw, pw, &t).staging.bytes <= staging
                && best
                    .as_ref()
                    .is_none_or(|b| (c.cycles, c.l1_bytes) < (b.1.cycles, b.1.l1_bytes))
            {
                best = Some((t, c));
            }
        }
    }
    best
}

/// True if the pair can be fused: a channelwise 3x3-style window conv feeding a 1x1 conv.
pub fn fusable(dw: &Geometry, pw: &Geometry) -> bool {
    dw.channelwise
        && dw.weights_per_pair > 0
        && matches!(
            pw.rows,
            RowMap::Window {
                extent: 1,
                stride: 1
            }
        )
        && !pw.channelwise
        && pw.weights_per_pair == 1
        && pw.input == dw.output
}
