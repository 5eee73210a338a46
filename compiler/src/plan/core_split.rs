//! How the GAP8 1x1 kernel shares a tile between the 8 cores, as the planner prices it.
//!
//! The kernel (`templates/kernels.c.j2`, the GAP8 pointwise form) cuts a tile of `channels` x
//! `rows` x `width` outputs into items of 8 channels x one row (the last group of a tile may
//! be partial), each item into 1, 2, 4 or 8 column segments (`nfc_column_split` of
//! `runtime/nfc_kernels.h`, mirrored by [`column_split`]), and gives each core a contiguous
//! block of ceil(n / 8) segments (`nfc_share`). The 8-channel step functions run whole groups;
//! a partial group's channels go through the general 4-channel and single-channel steps, which
//! cost more per MAC. A tile therefore takes the time of the busiest core's block, which
//! [`pointwise_factor`] gives relative to the tile's MACs spread evenly over the cores at the
//! step functions' speed.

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

/// The busiest core's time on a 1x1 tile of `channels` x `rows` x `width` outputs over its
/// work spread evenly on the 8 cores at the step functions' speed (1.0: perfect balance, every
/// channel in a whole group of 8); `partial` is the cost of a channel outside whole groups
/// relative to one inside. A core's block is taken as its segments at the costliest item's
/// time (a whole group, or a partial one where that costs more): the static count the bench
/// also gives (`benches/gap8_form.rs`), an upper bound of the block's time.
pub fn pointwise_factor(channels: usize, rows: usize, width: usize, partial: f64) -> f64 {
    if channels == 0 || rows == 0 || width == 0 {
        return 1.0;
    }
    let (groups, rest) = (channels / 8, channels % 8);
    let items = channels.div_ceil(8) as u64 * rows as u64;
    let cs = column_split(items, width as u64);
    let per_core = (items * cs).div_ceil(8) as f64;
    // the costliest item, in channel-columns at step speed
    let item = if groups > 0 { 8.0 } else { 0.0_f64 }.max(rest as f64 * partial);
    let busiest = per_core * (width as u64).div_ceil(cs) as f64 * item;
    let even = (channels * rows * width) as f64 / 8.0;
    (busiest / even).max(1.0)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Whole groups whose items fill the cores: no loss. 22 channels: a partial group of 6 at
    /// twice the cost (12 channel-columns) makes every block as slow as its costliest item.
    #[test]
    fn whole_groups_balance_and_partial_ones_cost() {
        assert_eq!(pointwise_factor(64, 4, 16, 2.0), 1.0);
        assert_eq!(pointwise_factor(16, 4, 20, 2.0), 1.0);
        // 3 items a row x 2 rows = 6 items, in 4 segments of 5 columns: 24 segments, 3 a core,
        // each 5 columns x 12 = 180, over 22 * 2 * 20 / 8 = 110
        let f = pointwise_factor(22, 2, 20, 2.0);
        assert!((f - 180.0 / 110.0).abs() < 1e-12, "{f}");
        // at 24 channels the same split costs 3 x 5 x 8 = 120 over 120: balanced
        assert_eq!(pointwise_factor(24, 2, 20, 2.0), 1.0);
        // fewer channels than a group: the partial group is the only item
        assert!(pointwise_factor(4, 8, 8, 2.0) >= 2.0);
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
