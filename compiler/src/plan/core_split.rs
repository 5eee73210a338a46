//! How the GAP8 1x1 kernel shares a tile between the 8 cores, as the planner prices it and the
//! emitter writes it into the schedule table.
//!
//! The kernel (`templates/kernels.c.j2`, the GAP8 pointwise form) runs a tile with whole groups
//! of 8 channels pixel-major, over channel-contiguous data: each item is one column segment of
//! one row and one chunk of the groups ([`packed_split`] chooses the segments per row and the
//! chunks; the emitter puts both in the tile's table entry). Per pixel pair, the core first
//! packs the pair's input bytes into words of 4 channels in its own L1 buffer ([`pack_bytes`]),
//! then every group of the chunk runs its 8x2 step function over those words, two loads per 4
//! input channels (16-bit codes: a word of their low bytes and one of their high bytes per
//! pixel, four loads; [`StepCounts`] gives both widths' counts). The channels beyond whole
//! groups go with the last chunk, through the general 4-channel and single-channel steps, which
//! cost more per MAC. A tile of fewer than 8 channels
//! (or of a shape without a step function) is cut into items of 4 channels x one row, each into
//! column segments (`nfc_column_split` of `runtime/nfc_kernels.h`, mirrored by
//! [`column_split`]). Each core takes a contiguous block of ceil(n / 8) items (`nfc_share`), so
//! a tile takes the time of the busiest core's block, which [`pointwise_factor`] gives relative
//! to the tile's share of the layer at the layer's least overhead.

/// The cores of the GAP8 cluster (`NFC_CORES`).
pub const CORES: usize = 8;

/// Static instructions of the GAP8 form's packed path per pixel pair and 4 input channels, for
/// one input code width; `benches/gap8_form.rs` counts both in the disassembly. [`packed_split`]
/// weighs the groups of a chunk against the packing every chunk repeats with them.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct StepCounts {
    /// one group of 8 channels in its step function's loop
    pub step: usize,
    /// the packing of the pair
    pub pack: usize,
    /// L1 bytes of a core's packing buffer per input channel (of whole groups of 4): the two
    /// pixels' words, one word of 4 channels a pixel for 8-bit codes, two for 16-bit ones
    pub pack_bytes_per_channel: usize,
    /// the general step's loop (4 channels x 2 pixels, the input read in place), whose MACs
    /// cost `general / 32` against the step function's `step / 64`
    pub general: usize,
}

/// 8-bit codes: the step loop's 2 input words, 8 weight words, 16 4-way dot products and the
/// loop's 3; the packing's 8 byte loads, 4 packs, 2 word stores and the loop's 3; the general
/// step 41 per 32 MACs (the 2.8 of cost model v2's `pointwise_partial_group_cost`).
pub const STEP_COUNTS_8: StepCounts = StepCounts {
    step: 29,
    pack: 17,
    pack_bytes_per_channel: 2,
    general: 41,
};

/// 16-bit codes, each split into its bytes (the low bytes unsigned, the high ones signed): the
/// step function runs its 8 channels as two halves of 4 (16 accumulators each), a half's loop
/// 4 input words (each pixel's low and high bytes), 4 weight words, 16 4-way dot products and
/// the loop's 3 (27 per 32 MACs); the packing 16 byte loads, 8 packs, 4 word stores and the
/// loop's 3; the general step (4 channels x 2 pixels, each code loaded, shifted and packed in
/// the loop) 92 per 32 MACs. Counted in the mixed-precision build of `benches/gap8_form.rs`.
pub const STEP_COUNTS_16: StepCounts = StepCounts {
    step: 54,
    pack: 31,
    pack_bytes_per_channel: 4,
    general: 92,
};

impl StepCounts {
    /// The cost of a MAC outside whole groups relative to one inside, given that cost for 8-bit
    /// codes (`CostModel::pointwise_partial_group_cost`): scaled by the two widths' ratios of
    /// the general step's count to the step function's.
    pub fn partial_cost(&self, partial_8: f64) -> f64 {
        let ratio = |c: &StepCounts| c.general as f64 / c.step as f64;
        partial_8 * ratio(self) / ratio(&STEP_COUNTS_8)
    }

    /// The counts of the packed path over codes of `code_bytes` (1 or 2) bytes.
    pub fn of(code_bytes: usize) -> StepCounts {
        if code_bytes > 1 {
            STEP_COUNTS_16
        } else {
            STEP_COUNTS_8
        }
    }
}

/// L1 bytes of the packing buffers of a 1x1 tile of `in_channels` input channels: per core,
/// the two pixels' words of every whole 4 input channels (the rest are read in place).
pub fn pack_bytes(in_channels: usize, counts: StepCounts) -> usize {
    CORES * counts.pack_bytes_per_channel * (in_channels / 4 * 4)
}

/// How the GAP8 1x1 form splits a tile of `groups` (at least 1) whole groups of 8 channels and
/// `rows` rows of `width` columns between the cores: (segments per row, chunks of the groups),
/// each a power of two up to 8 (segments at least 2 columns wide, no more chunks than groups),
/// the pair whose busiest core has the fewest static instructions (every item's columns, each
/// column costing its chunk's groups and the packing); the fewest items among equals.
pub fn packed_split(
    groups: usize,
    rows: usize,
    width: usize,
    counts: StepCounts,
) -> (usize, usize) {
    let mut best = (1, 1);
    let mut best_cost = usize::MAX;
    let mut gs = 1;
    while gs <= 8 && gs <= groups.max(1) {
        let mut cs = 1;
        while cs <= 8 && (cs == 1 || width / cs >= 2) {
            let per_core = (rows * cs * gs).div_ceil(CORES);
            let column = counts.step * groups.div_ceil(gs) + counts.pack;
            let cost = per_core * width.div_ceil(cs) * column;
            if cost < best_cost {
                (best, best_cost) = ((cs, gs), cost);
            }
            cs *= 2;
        }
        gs *= 2;
    }
    best
}

/// The column segments (1, 2, 4 or 8, each at least 2 columns wide) the GAP8 1x1 kernel cuts
/// each of `items` rows of `width` columns into: the fewest that make the 8 cores' largest
/// share of columns smallest. The same rule as `nfc_column_split` in `runtime/nfc_kernels.h`.
pub fn column_split(items: u64, width: u64) -> u64 {
    let (mut best, mut best_cost) = (1, items.div_ceil(8) * width);
    let mut cs = 2;
    while cs <= 8 && width / cs >= 2 {
        let cost = (items * cs).div_ceil(8) * width.div_ceil(cs);
        if cost < best_cost {
            (best, best_cost) = (cs, cost);
        }
        cs *= 2;
    }
    best
}

/// Static instructions of the GAP8 form's step path per output and per pass over the input
/// channels, outside the MAC loop: the call, the requantization and store, or the partial sums'
/// load, add and store (`benches/gap8_form.rs` on NanoFlowNet: 10.8 finishing, 10.9 keeping,
/// 13.7 finishing after partial sums; 12 stands for all of them).
/// A tile that splits the input channels runs it once per input-channel tile.
pub const OUTPUT_INSTRUCTIONS: usize = 12;

/// The busiest core's time on a 1x1 tile of `[channels, rows, in_channels]` of a layer of
/// `[channels, in_channels, width]`, over the tile's share of the layer's work spread evenly on
/// the 8 cores with the layer's least overhead (1.0: perfect balance, every channel in a whole
/// group of 8, the packing of a pixel shared by all the layer's channels, one pass over the
/// input channels); `partial` is the cost of a MAC outside whole groups relative to one inside.
/// In static instructions of the GAP8 form: per output channel and pixel, the MAC loop
/// ([`StepCounts::step`] per 64 MACs) and the step path ([`OUTPUT_INSTRUCTIONS`] per pass); per
/// pixel and chunk of groups, the packing ([`StepCounts::pack`] per pixel pair and 4 input
/// channels). A core's block is taken as its items at the costliest item's time (a chunk of
/// whole groups with the other channels, or 4 of the other channels where the tile has no whole
/// group): an upper bound of the block's time, the static count the bench also gives. So a
/// tile of fewer channels than the layer pays for repeating the packing, one of fewer input
/// channels for repeating the step path, and an uneven split for its busiest core.
pub fn pointwise_factor(
    tile: [usize; 3],
    layer: [usize; 3],
    partial: f64,
    counts: StepCounts,
) -> f64 {
    let ([channels, rows, kt], [layer_channels, ic, width]) = (tile, layer);
    if channels == 0 || rows == 0 || width == 0 || kt == 0 {
        return 1.0;
    }
    let step = counts.step as f64 / 64.0;
    let out = OUTPUT_INSTRUCTIONS as f64;
    // per output of a whole group: the MAC loop over the tile's input channels and the step
    // path; of another channel, its MAC loop at `partial` times
    let per_output = step * kt as f64 + out;
    let per_other = partial * step * kt as f64 + out;
    // per pixel of a chunk: the packing of the tile's input channels
    let pack = counts.pack as f64 / 8.0 * kt as f64;
    let (groups, rest) = (channels / 8, channels % 8);
    let (items, cs, item) = if groups > 0 {
        let (cs, gs) = packed_split(groups, rows, width, counts);
        let chunk = 8.0 * groups.div_ceil(gs) as f64;
        let item = chunk * per_output + rest as f64 * per_other + pack;
        (rows * cs * gs, cs, item)
    } else {
        let items = channels.div_ceil(4) * rows;
        let cs = column_split(items as u64, width as u64) as usize;
        let item = channels.min(4) as f64 * per_other;
        (items * cs, cs, item)
    };
    let busiest = items.div_ceil(CORES) as f64 * width.div_ceil(cs) as f64 * item;
    // the tile's share of the layer at its least overhead
    let share = kt as f64 / ic.max(kt) as f64;
    let ideal = step * kt as f64
        + share * out
        + if layer_channels >= 8 {
            pack / (layer_channels / 8 * 8) as f64
        } else {
            0.0
        };
    let even = (channels * rows * width) as f64 / CORES as f64 * ideal;
    (busiest / even).max(1.0)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The factor of a tile over `ic` input channels: its busiest core over the even share,
    /// in static instructions per output.
    fn factor_of(busiest_per_output: f64, ideal_per_output: f64) -> f64 {
        busiest_per_output / ideal_per_output
    }

    /// Whole groups whose items fill the cores: no loss. 22 channels: the 6 beyond whole groups
    /// at twice the MAC loop make every block as slow as its costliest item.
    #[test]
    fn whole_groups_balance_and_partial_ones_cost() {
        // all of a layer's channels and input channels, evenly split: no loss
        for (tile, layer) in [([64, 4, 32], [64, 32, 16]), ([16, 4, 32], [16, 32, 20])] {
            let f = pointwise_factor(tile, layer, 2.0, STEP_COUNTS_8);
            assert!((f - 1.0).abs() < 1e-12, "{tile:?} {layer:?}: {f}");
        }
        // 2 groups and 6 channels, 2 rows of 20: 4 segments a row of both groups, one item a
        // core of 5 columns; per column 16 outputs at the step, 6 at twice the MAC loop, the
        // packing; over 22 x 40 / 8 outputs at the layer's least (its packing over 16 channels)
        assert_eq!(packed_split(2, 2, 20, STEP_COUNTS_8), (4, 1));
        let (step, out, pack) = (29.0 / 64.0 * 32.0, 12.0, 17.0 / 8.0 * 32.0);
        let busiest = 5.0 * (16.0 * (step + out) + 6.0 * (2.0 * step + out) + pack);
        let even = 110.0 * (step + out + pack / 16.0);
        let f = pointwise_factor([22, 2, 32], [22, 32, 20], 2.0, STEP_COUNTS_8);
        assert!((f - busiest / even).abs() < 1e-12, "{f}");
        // fewer channels than a group: items of 4 channels, the MAC loop at twice the cost
        let (step, out) = (29.0 / 64.0 * 32.0, 12.0);
        let f = pointwise_factor([4, 8, 32], [4, 32, 8], 2.0, STEP_COUNTS_8);
        assert!((f - (2.0 * step + out) / (step + out)).abs() < 1e-12, "{f}");
    }

    /// A tile of a quarter of the layer's channels packs its pixels four times as often; a tile
    /// of half its input channels runs the step path twice per output.
    #[test]
    fn narrow_tiles_pay_for_what_they_repeat() {
        let (step, out, pack) = (29.0 / 64.0 * 64.0, 12.0, 17.0 / 8.0 * 64.0);
        let f = pointwise_factor([16, 8, 64], [64, 64, 16], 2.0, STEP_COUNTS_8);
        let want = factor_of(step + out + pack / 16.0, step + out + pack / 64.0);
        assert!((f - want).abs() < 1e-9, "{f} {want}");
        let (step, pack) = (29.0 / 64.0 * 32.0, 17.0 / 8.0 * 32.0);
        let f = pointwise_factor([64, 8, 32], [64, 64, 16], 2.0, STEP_COUNTS_8);
        let want = factor_of(step + out + pack / 64.0, step + out / 2.0 + pack / 64.0);
        assert!((f - want).abs() < 1e-9, "{f} {want}");
    }

    /// One row of few columns: the groups are chunked to give every core an item; many rows:
    /// whole rows with every group (the packing done once per pixel pair).
    #[test]
    fn packed_split_chunks_groups_only_where_segments_are_too_few() {
        assert_eq!(packed_split(8, 16, 40, STEP_COUNTS_8), (1, 1));
        assert_eq!(packed_split(4, 1, 10, STEP_COUNTS_8), (4, 2));
        assert_eq!(packed_split(1, 1, 40, STEP_COUNTS_8), (8, 1));
        assert_eq!(packed_split(8, 1, 4, STEP_COUNTS_8), (2, 4));
    }

    /// The kernel's split rule: the fewest segments that make the busiest share smallest.
    #[test]
    fn column_split_matches_the_kernel_rule() {
        assert_eq!(column_split(8, 40), 1);
        assert_eq!(column_split(1, 40), 8);
        assert_eq!(column_split(3, 20), 8);
        assert_eq!(
            column_split(4, 3),
            1,
            "segments are at least 2 columns wide"
        );
        assert_eq!(column_split(12, 10), 2);
    }
}
