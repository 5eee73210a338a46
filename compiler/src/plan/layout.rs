//! The memory layout of one layer's tiles: every L1 buffer with its offset and size, and the L2
//! staging ranges its streams pass through. [`plain`] (a layer tiled on its own) and [`fused`]
//! (a depthwise -> pointwise pair on one tile) are the only places that lay buffers out; the cost
//! model (`l1_bytes`), the staging size, the schedule's addresses and the replay checker's L1
//! bound all read them, so they cannot disagree.

use serde::{Deserialize, Serialize};

use super::fuse::FusedTile;
use super::tile::{Footprint, Geometry, Tile};

/// A byte range: `bytes` bytes from `offset`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct Slot {
    /// first byte
    pub offset: usize,
    /// size in bytes
    pub bytes: usize,
}

impl Slot {
    /// The first byte after the slot.
    pub fn end(&self) -> usize {
        self.offset + self.bytes
    }

    /// The `i`-th of `n` equal slots of `bytes` from `offset`.
    fn nth(offset: usize, bytes: usize, i: usize) -> Slot {
        Slot {
            offset: offset + i * bytes,
            bytes,
        }
    }
}

/// Every L1 buffer of a layer's tiles.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct L1Layout {
    /// the two input tiles (double-buffered); a same-shape second operand sits right after the
    /// first operand inside each
    pub input: [Slot; 2],
    /// the two output tiles (double-buffered)
    pub output: [Slot; 2],
    /// the weight tiles with their per-channel constants (or a per-channel second operand):
    /// `weight_slots` of them (one, or two when they stream); on a fused pair, the pointwise
    /// layer's
    pub weights: [Slot; 2],
    /// how many of `weights` are used (1 or 2)
    pub weight_slots: usize,
    /// a fused pair's depthwise constants, loaded once per layer
    pub dw_consts: Option<Slot>,
    /// int32 partial sums, when the input channels are split
    pub acc: Option<Slot>,
    /// a fused pair's intermediate (the depthwise output rows of every channel), or an
    /// elementwise chain's (its first kernel's output tile)
    pub mid: Option<Slot>,
    /// the GAP8 1x1 form's packing buffers, one per core (8-bit pointwise convolutions), at
    /// [`PACK_OFFSET`]
    #[serde(default)]
    pub pack: Option<Slot>,
}

impl L1Layout {
    /// L1 bytes of the layout: the end of its last buffer.
    pub fn bytes(&self) -> usize {
        self.input
            .iter()
            .chain(&self.output)
            .chain(&self.weights[..self.weight_slots])
            .chain(self.dw_consts.iter())
            .chain(self.acc.iter())
            .chain(self.mid.iter())
            .chain(self.pack.iter())
            .map(Slot::end)
            .max()
            .unwrap_or(0)
    }
}

/// The L2 staging ranges of a layer's streams, as offsets into the staging area: each L1 input,
/// output and weight slot has its staging twin (an L3 activation or a flash constant goes
/// through it on its way to L1).
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct Staging {
    /// staging of the two input tiles
    pub input: [Slot; 2],
    /// staging of the two output tiles
    pub output: [Slot; 2],
    /// staging of the weight slots (a fused pair: both pointwise weight tiles pass through one)
    pub weights: [Slot; 2],
    /// a fused pair's depthwise constants
    pub dw_consts: Option<Slot>,
    /// bytes reserved: every input, output and weight slot double-buffered
    pub bytes: usize,
}
/// A layer's L1 layout and its staging.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct TileLayout {
    /// the L1 buffers
    pub l1: L1Layout,
    /// the L2 staging ranges
    pub staging: Staging,
}

/// Staging with one twin per input and output slot and two weight slots of `weights` bytes each,
/// in that order (double-buffered everything: the staging does not know what streams).
fn staging(fp: &Footprint, weights: usize) -> Staging {
    let (i, o) = (fp.input, fp.output);
    let w0 = 2 * i + 2 * o;
    Staging {
        input: [Slot::nth(0, i, 0), Slot::nth(0, i, 1)],
        output: [Slot::nth(2 * i, o, 0), Slot::nth(2 * i, o, 1)],
        weights: [Slot::nth(w0, weights, 0), Slot::nth(w0, weights, 1)],
        dw_consts: None,
        bytes: 2 * (i + o + weights),
    }
}

/// The layout of layer-by-layer tile `t` of geometry `g`: the 1x1 form's packing buffers (8-bit
/// pointwise convolutions), two inputs, two outputs, one or two weight slots, then the
/// accumulators, then an elementwise chain's intermediate.
pub fn plain(g: &Geometry, t: &Tile) -> TileLayout {
    plain_of(&super::tile::footprint(g, t))
}

/// The L1 bytes of [`plain`]'s layout, `plain_of(fp).l1.bytes()`, in closed form for the tiler's
/// inner loop (which evaluates millions of tiles); `tests/plan.rs` holds the two equal.
pub fn plain_l1_bytes(fp: &Footprint) -> usize {
    fp.pack + 2 * fp.input + 2 * fp.output + fp.weight_buffers * fp.weights + fp.acc + fp.mid
}

/// Where every layout that has the GAP8 1x1 form's packing buffers puts them in L1: one place
/// for all layers, so the kernels take it as a constant (`emit` gives it to the templates) and
/// layers with the same constants still compile to the same code, which gcc folds.
pub const PACK_OFFSET: usize = 0;

/// The packing buffers of `bytes` (a multiple of 4: the cores read and write them by words), at
/// [`PACK_OFFSET`]; the other buffers follow them.
fn pack_slot(bytes: usize) -> Option<Slot> {
    debug_assert!(bytes.is_multiple_of(4));
    (bytes > 0).then_some(Slot {
        offset: PACK_OFFSET,
        bytes,
    })
}

/// [`plain`] from the tile's buffer sizes.
pub fn plain_of(fp: &Footprint) -> TileLayout {
    let (i, o, w) = (fp.input, fp.output, fp.weights);
    // everything after the packing buffers
    let b = fp.pack;
    let w0 = b + 2 * i + 2 * o;
    let acc = (fp.acc > 0).then(|| Slot {
        offset: w0 + fp.weight_buffers * w,
        bytes: fp.acc,
    });
    // an elementwise chain's intermediate, after everything else (it never leaves L1)
    let mid = (fp.mid > 0).then(|| Slot {
        offset: w0 + fp.weight_buffers * w + fp.acc,
        bytes: fp.mid,
    });
    TileLayout {
        l1: L1Layout {
            input: [Slot::nth(b, i, 0), Slot::nth(b, i, 1)],
            output: [Slot::nth(b + 2 * i, o, 0), Slot::nth(b + 2 * i, o, 1)],
            weights: [Slot::nth(w0, w, 0), Slot::nth(w0, w, 1)],
            weight_slots: fp.weight_buffers,
            dw_consts: None,
            acc,
            mid,
            pack: pack_slot(fp.pack),
        },
        staging: staging(fp, w),
    }
}

/// The layout of fused tile `t` of depthwise `dw` then pointwise `pw`: two depthwise inputs, two
/// pointwise outputs, the depthwise constants (kept for the whole layer), one or (when streamed)
/// two pointwise weight tiles, then the intermediate rows, all after the pointwise form's packing
/// buffers. The staging holds the depthwise
/// constants and one pointwise weight tile side by side where plain tiles keep two weight slots.
pub fn fused(dw: &Geometry, pw: &Geometry, t: &FusedTile) -> TileLayout {
    let [k, ih, iw] = dw.input;
    let ow = dw.output[2];
    let m = pw.output[0];
    let input = k * dw.rows.input_rows(t.rows).min(ih) * iw * dw.in_bytes;
    let output = t.channels * t.rows * ow * pw.out_bytes;
    let dw_consts = k * (dw.weights_per_pair + dw.params_per_channel);
    let pw_tile = t.channels * (k * pw.weights_per_pair + pw.params_per_channel);
    let pw_slots = if m.div_ceil(t.channels) > 1 { 2 } else { 1 };
    let mid = k * t.rows * ow * dw.out_bytes;
    // everything after the pointwise form's packing buffers
    let pack = pw.pack_bytes(k);
    let w0 = pack + 2 * input + 2 * output;
    let w1 = w0 + dw_consts;
    let fp = Footprint {
        input,
        output,
        weights: dw_consts.max(pw_tile),
        acc: 0,
        weight_buffers: 2,
        mid: 0,
        pack: 0,
    };
    // the depthwise constants pass through the first weight slot once, before the first
    // pointwise tile; the pointwise tiles then alternate between both slots, so that one tile's
    // weights can stream in while the previous tile's leave staging
    let mut st = staging(&fp, fp.weights);
    st.dw_consts = Some(Slot {
        offset: w0 - pack,
        bytes: dw_consts,
    });
    // (the first pointwise tile in the second slot, away from the depthwise constants)
    let [first, second] = st.weights;
    st.weights = [second, first].map(|s| Slot {
        offset: s.offset,
        bytes: pw_tile,
    });
    TileLayout {
        l1: L1Layout {
            input: [Slot::nth(pack, input, 0), Slot::nth(pack, input, 1)],
            output: [
                Slot::nth(pack + 2 * input, output, 0),
                Slot::nth(pack + 2 * input, output, 1),
            ],
            weights: [Slot::nth(w1, pw_tile, 0), Slot::nth(w1, pw_tile, 1)],
            weight_slots: pw_slots,
            dw_consts: Some(Slot {
                offset: w0,
                bytes: dw_consts,
            }),
            acc: None,
            mid: Some(Slot {
                offset: w1 + pw_slots * pw_tile,
                bytes: mid,
            }),
            pack: pack_slot(pack),
        },
        staging: st,
    }
}

/// The L2 memory of a plan: the arena of resident activation buffers from offset 0, then the
/// staging area the L3 and flash streams pass through. The graph inputs and outputs are the
/// caller's buffers, outside this budget (as with AutoTiler). The schedule, the replay checker
/// and the emitter read the ranges from here.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct L2Layout {
    /// the arena: every resident buffer at its offset (`Plan::l2_buffers`)
    pub arena: Slot,
    /// the staging area
    pub staging: Slot,
}

impl L2Layout {
    /// The arena from 0, the staging right after it.
    pub fn new(arena: usize, staging: usize) -> L2Layout {
        L2Layout {
            arena: Slot {
                offset: 0,
                bytes: arena,
            },
            staging: Slot {
                offset: arena,
                bytes: staging,
            },
        }
    }

    /// L2 bytes used.
    pub fn bytes(&self) -> usize {
        self.staging.end().max(self.arena.end())
    }
}
