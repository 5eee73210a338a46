//! The cluster's timing, one constant per mechanism, each with its source. "Measured" means
//! `../shared/measurements/gap8-cluster-timing-2026-12-25/` (micro-benchmarks of GVSoC's
//! `gap8_revc` model, the cycle-level model of the GAP8 cluster the project calibrates against);
//! the manual is the RI5CY user manual. All figures are cluster cycles.

/// An instruction issues per cycle (RI5CY's 4-stage in-order pipeline; measured: ALU, lw/sw to
/// L1, compressed, post-increment loads all 1).
pub const ISSUE: u64 = 1;

/// A loaded value is usable two cycles after the load issues: one stall if the next instruction
/// uses it (measured: +1 stall, "dependent L1 load chain: 2 per load").
pub const LOAD_USE: u64 = 2;

/// A taken branch costs 3 cycles in all (measured: not taken 1, taken 3).
pub const BRANCH_TAKEN: u64 = 3;

/// jal and jalr cost 2 cycles (measured; no extra stall on a just-written base).
pub const JUMP: u64 = 2;

/// mul: one per cycle, the result usable 2 cycles after issue (measured: "latency 2, 1 stall if
/// used next").
pub const MUL_LATENCY: u64 = 2;

/// mulh, mulhu, mulhsu: 5 cycles, blocking (measured).
pub const MULH: u64 = 5;

/// Division: blocking, 3 + clz(divisor) for an unsigned or non-negative divisor, 2 + clz(-divisor)
/// for a negative one, 34 for a divisor of zero (measured).
pub fn divide(divisor: u32, signed: bool) -> u64 {
    if divisor == 0 {
        return 34;
    }
    if signed && (divisor as i32) < 0 {
        2 + (divisor as i32).wrapping_neg().leading_zeros() as u64
    } else {
        3 + divisor.leading_zeros() as u64
    }
}

/// A misaligned word access to L1 (or a halfword crossing a word) takes 3 cycles: two bank
/// accesses and the merge (measured: 3, +2).
pub const MISALIGNED_L1: u64 = 3;

/// A cluster core's load or store to L2: 9 cycles, the core stalled throughout (measured: lw 9,
/// sw 9, also blocking, no write buffer); the value is usable one cycle later ("a dependent
/// chain 10").
pub const L2_ACCESS: u64 = 9;

/// A misaligned word load from L2 (measured: 27, three accesses).
pub const L2_MISALIGNED: u64 = 27;

/// The cluster's port to L2 accepts one access every 23/16 cycles (measured: 1, 2 and 4 cores
/// stay at 9 cycles a load, 8 cores at 11.3 each, about 0.71 loads per cluster cycle in all).
/// In sixteenths of a cycle.
pub const L2_PORT_OCCUPANCY_16THS: u64 = 23;

/// Cluster peripheral registers (cluster control, event unit, timer, mchan): 1 cycle (measured),
/// the value usable as a load's.
pub const PERIPHERAL: u64 = 1;

/// The fabric controller's access to L2 (its own memory) and to the SoC's peripherals: one
/// cycle, as a load to a core's own TCDM (the FC only starts the cluster in the bare ELF, so no
/// figure of it enters a measurement).
pub const FC_MEMORY: u64 = 1;

/// L1 TCDM: 16 banks, word-interleaved (bank = (address >> 2) & 15); a bank serves one access a
/// cycle, arbitrated round robin (measured: n cores on one bank wait n - 1 cycles each).
pub const TCDM_BANKS: u32 = 16;

/// The shared instruction cache: 4 KiB as 64 sets of 4 ways of 16-byte lines (measured).
pub const ICACHE_SETS: u32 = 64;
/// Ways per set.
pub const ICACHE_WAYS: usize = 4;
/// Bytes per line.
pub const ICACHE_LINE: u32 = 16;

/// An instruction cache miss costs about 12 cycles per 16-byte line, refills one after another
/// (measured: "about 12 cycles per 16-byte line, no prefetch seen"; 8 cores missing the same
/// line cost what one does).
pub const ICACHE_REFILL: u64 = 12;

/// Each core keeps its last lines in a private fetch buffer (L0) in front of the shared icache;
/// a fetch from it does not reach the shared cache (measured: 8 cores in a warm 5-line loop run
/// as fast as one, 639 cycles for 512 loads, while 8 cores in straight-line code contend).
pub const L0_LINES: usize = 8;

/// The shared icache reads lines for the cores through 4 line-interleaved banks, each busy 36/16
/// cycles a line (in sixteenths of a cycle), requests served in order: fitted to the measured
/// fetch contention of 8 cores running the same warm 1 KiB straight-line block (295-308 cycles
/// each against 261 alone; this model gives 292-308 and 261), about 1.8 lines a cycle in all.
pub const ICACHE_BANKS: u32 = 4;
/// A bank's time per line, in sixteenths of a cycle.
pub const ICACHE_BANK_SERVICE_16THS: u64 = 36;

/// With the instruction cache off, a core reads each 16-byte line from L2 through the cluster's
/// L2 port, as the cache's refill does, into its prefetch buffer, which a taken branch or jump
/// flushes (measured only as a whole: the shared NanoFlowNet's ELF, 206.9 M cycles off against
/// 86.6 M on; this model: 179.2 M off, 86.3 M on).
pub const UNCACHED_FETCH: u64 = ICACHE_REFILL;

/// After the last core reaches a hardware barrier, the sleeping cores resume 9 cycles later
/// (measured: 9.06 cycles a barrier back to back with all 8 cores arriving together).
pub const BARRIER_WAKE: u64 = 9;

/// mchan: a transfer's first byte moves this many cycles after its last command word (measured:
/// L2 -> L1 about 13 + bytes / 8, L1 -> L2 about 15 + bytes x 33 / 256).
pub const MCHAN_SETUP_IN: u64 = 13;
/// The same, L1 -> L2.
pub const MCHAN_SETUP_OUT: u64 = 15;
/// A misaligned transfer costs 6 cycles more (measured).
pub const MCHAN_MISALIGNED: u64 = 6;

/// mchan's data time: L2 -> L1 at 8 bytes a cycle, L1 -> L2 at 256 bytes per 33 cycles (one more
/// cycle per 256-byte burst), and for a 2-D transfer to L2 one cycle more per line (measured).
/// Transfers in one direction run one after another, so only the first of a queue pays the
/// set-up; the two directions run at once.
pub fn mchan_data(bytes: u64, to_l1: bool, lines: u64) -> u64 {
    if to_l1 {
        bytes.div_ceil(8)
    } else {
        (bytes * 33).div_ceil(256) + if lines > 1 { lines } else { 0 }
    }
}

/// The pattern the cores' registers hold at reset (the chip's are undefined; GVSoC's model fills
/// with this byte), so a use of an uninitialised register faults rather than reading a
/// convenient zero.
pub const RESET_PATTERN: u32 = 0x5757_5757;

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn division_latency_follows_the_divisor() {
        assert_eq!(divide(0, true), 34);
        assert_eq!(divide(1, false), 34);
        assert_eq!(divide(0x8000_0000, false), 3);
        assert_eq!(divide(-1i32 as u32, true), 2 + 31);
    }

    #[test]
    fn mchan_rates_match_the_measured_table() {
        // measured L2 -> L1: 64 B 21, 1 KiB 141, 8 KiB 1041 (from the push, with its 7 cycles)
        for (bytes, measured) in [(64u64, 21u64), (1024, 141), (8192, 1041)] {
            let model = MCHAN_SETUP_IN + mchan_data(bytes, true, 1);
            assert!(
                model.abs_diff(measured) <= 8,
                "{bytes} B: {model} against {measured}"
            );
        }
        for (bytes, measured) in [(64u64, 21u64), (1024, 147), (8192, 1071)] {
            let model = MCHAN_SETUP_OUT + mchan_data(bytes, false, 1);
            assert!(
                model.abs_diff(measured) <= 8,
                "{bytes} B: {model} against {measured}"
            );
        }
    }
}
