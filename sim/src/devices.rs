//! The cluster's devices the bare ELF touches, at gap_sdk's archi addresses: the event unit's
//! hardware barriers (`eu/eu_v3.h`), the cluster DMA (mchan v6, `dma/mchan_v6.h`), the shared
//! instruction cache and its control, and the cluster timer (`timer/timer_v2.h`).

use crate::timing;

/// One hardware barrier of the event unit.
#[derive(Clone, Copy, Debug, Default)]
pub struct Barrier {
    /// the cores whose arrival triggers it
    pub trigger_mask: u32,
    /// the cores it wakes
    pub target_mask: u32,
    /// who has arrived since it last fired
    pub arrived: u32,
}

/// The event unit's barriers.
pub const BARRIERS: usize = 8;

/// mchan's transfer counters (TIDs).
pub const MCHAN_COUNTERS: usize = 16;

/// One cluster-DMA transfer in flight.
#[derive(Clone, Debug)]
pub struct Transfer {
    /// when its last byte has moved
    pub done: u64,
    /// the counter it belongs to
    pub counter: usize,
    /// L2 -> L1 (ext2loc), else L1 -> L2
    pub to_l1: bool,
    /// the local (L1) address
    pub loc: u32,
    /// the external address
    pub ext: u32,
    /// bytes in all
    pub size: u32,
    /// bytes per line on the external side, and the external stride (2-D); `len == size` in 1-D
    pub len: u32,
    /// the external stride between lines
    pub stride: u32,
    /// the core that pushed it and its pc then (for messages)
    pub by: (usize, u32),
}

/// The cluster DMA: counters, each core's command being assembled, the transfers in flight and
/// when each direction's channel is free.
#[derive(Clone, Debug, Default)]
pub struct Mchan {
    /// allocated counters
    pub allocated: u32,
    /// transfers in flight per counter
    pub busy: [u32; MCHAN_COUNTERS],
    /// each core's last allocated counter
    pub last: [usize; 8],
    /// each core's command words so far
    pub words: [Vec<u32>; 8],
    /// in flight, in the order they complete
    pub flight: Vec<Transfer>,
    /// when the L2 -> L1 and L1 -> L2 channels are free
    pub free: [u64; 2],
}

impl Mchan {
    /// The status register: a busy bit per counter.
    pub fn status(&self) -> u32 {
        (0..MCHAN_COUNTERS).fold(0, |s, c| s | ((self.busy[c] > 0) as u32) << c)
    }

    /// Allocates the lowest free counter for `core`, if any.
    pub fn allocate(&mut self, core: usize) -> Option<usize> {
        let c = (!self.allocated).trailing_zeros() as usize;
        if c >= MCHAN_COUNTERS {
            return None;
        }
        self.allocated |= 1 << c;
        self.last[core] = c;
        Some(c)
    }

    /// Takes command word `w` from `core` at cycle `t`; a transfer when the command is whole.
    pub fn push(&mut self, core: usize, pc: u32, w: u32, t: u64) -> Option<Transfer> {
        self.words[core].push(w);
        let words = &self.words[core];
        let two_d = words[0] >> 18 & 1 != 0;
        if words.len() < if two_d { 4 } else { 3 } {
            return None;
        }
        let (cmd, loc, ext) = (words[0], words[1], words[2]);
        let size = cmd & 0xFFFF;
        let to_l1 = cmd >> 16 & 1 != 0;
        let (len, stride) = if two_d {
            (words[3] & 0xFFFF, words[3] >> 16)
        } else {
            (size, size)
        };
        self.words[core].clear();
        let misaligned = (loc | ext | size) & 3 != 0;
        let setup = if to_l1 {
            timing::MCHAN_SETUP_IN
        } else {
            timing::MCHAN_SETUP_OUT
        } + if misaligned {
            timing::MCHAN_MISALIGNED
        } else {
            0
        };
        let lines = if len == 0 { 1 } else { size.div_ceil(len) } as u64;
        let ch = usize::from(!to_l1);
        let start = (t + setup).max(self.free[ch]);
        let done = start + timing::mchan_data(size as u64, to_l1, lines);
        self.free[ch] = done;
        let counter = self.last[core];
        self.busy[counter] += 1;
        let tr = Transfer {
            done,
            counter,
            to_l1,
            loc,
            ext,
            size,
            len,
            stride,
            by: (core, pc),
        };
        let at = self.flight.partition_point(|f| f.done <= done);
        self.flight.insert(at, tr.clone());
        Some(tr)
    }

    /// When the next transfer completes.
    pub fn next_event(&self) -> u64 {
        self.flight.first().map_or(u64::MAX, |f| f.done)
    }
}

/// The shared instruction cache (4 KiB: 64 sets of 4 ways of 16-byte lines, pseudo-random
/// replacement from an 8-bit LFSR, as measured), off at reset.
#[derive(Clone, Debug)]
pub struct Icache {
    /// on (its control register's enable written non-zero)
    pub enabled: bool,
    /// per set and way: the line address held (u32::MAX: none)
    tags: Vec<[u32; timing::ICACHE_WAYS]>,
    /// per set and way: when the line's refill completes
    ready: Vec<[u64; timing::ICACHE_WAYS]>,
    lfsr: u8,
    /// when the refill port is free
    refill_free: u64,
    /// lines refilled
    pub misses: u64,
}

impl Default for Icache {
    fn default() -> Icache {
        Icache {
            enabled: false,
            tags: vec![[u32::MAX; timing::ICACHE_WAYS]; timing::ICACHE_SETS as usize],
            ready: vec![[0; timing::ICACHE_WAYS]; timing::ICACHE_SETS as usize],
            lfsr: 0xA5,
            refill_free: 0,
            misses: 0,
        }
    }
}

impl Icache {
    /// Forgets every line.
    pub fn flush(&mut self) {
        for t in &mut self.tags {
            *t = [u32::MAX; timing::ICACHE_WAYS];
        }
    }

    /// When line `line` (an address / 16) is available to a core fetching it at `t`: a hit (or
    /// a refill already under way, which every core waiting on it shares), else a refill after
    /// those before it.
    pub fn fetch(&mut self, line: u32, t: u64) -> u64 {
        let set = (line % timing::ICACHE_SETS) as usize;
        if let Some(w) = self.tags[set].iter().position(|&l| l == line) {
            return self.ready[set][w].max(t);
        }
        // x^8 + x^6 + x^5 + x^4 + 1, Galois form
        let lsb = self.lfsr & 1;
        self.lfsr >>= 1;
        if lsb != 0 {
            self.lfsr ^= 0xB8;
        }
        let way = (self.lfsr as usize) % timing::ICACHE_WAYS;
        let start = t.max(self.refill_free);
        let done = start + timing::ICACHE_REFILL;
        self.refill_free = done;
        self.tags[set][way] = line;
        self.ready[set][way] = done;
        self.misses += 1;
        done
    }
}

/// The cluster timer (timer 0, counting cluster cycles; it runs while cores sleep).
#[derive(Clone, Copy, Debug, Default)]
pub struct Timer {
    /// its configuration register (bit 0: enabled)
    pub cfg: u32,
    /// the count when it last started or was written
    pub base: u64,
    /// the cycle it last started
    pub since: u64,
}

impl Timer {
    /// The count at cycle `t`.
    pub fn count(&self, t: u64) -> u64 {
        if self.cfg & 1 != 0 {
            self.base + (t - self.since)
        } else {
            self.base
        }
    }

    /// Writes the configuration at cycle `t` (bit 0 enables, bit 1 resets the count).
    pub fn configure(&mut self, v: u32, t: u64) {
        self.base = self.count(t);
        if v & 2 != 0 {
            self.base = 0;
        }
        self.since = t;
        self.cfg = v & !2;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn queued_transfers_in_one_direction_pay_one_set_up() {
        // measured: k x 1 KiB L2 -> L1 back to back cost 25 + 128 k (with the push and poll)
        let mut m = Mchan::default();
        let c = m.allocate(0).unwrap();
        assert_eq!(c, 0);
        let mut done = 0;
        for k in 0..4u64 {
            let t = 7 * k;
            m.push(0, 0, 1024 | 1 << 16 | 1 << 17, t);
            m.push(0, 0, 0x1000_0000, t);
            done = m.push(0, 0, 0x1C00_0000, t).unwrap().done;
        }
        assert_eq!(done, 13 + 4 * 128);
        assert_eq!(m.status(), 1);
        // the other direction runs at once
        let out = {
            m.push(0, 0, 1024 | 1 << 17, 0);
            m.push(0, 0, 0x1000_0000, 0);
            m.push(0, 0, 0x1C00_0000, 0).unwrap()
        };
        assert_eq!(out.done, 15 + 132);
    }

    #[test]
    fn a_2d_command_takes_four_words() {
        let mut m = Mchan::default();
        m.allocate(3);
        assert!(
            m.push(3, 0, 1280 | 1 << 16 | 1 << 17 | 1 << 18, 0)
                .is_none()
        );
        assert!(m.push(3, 0, 0x1000_0000, 0).is_none());
        assert!(m.push(3, 0, 0x1C00_0000, 0).is_none());
        let t = m.push(3, 0, 160 << 16 | 40, 0).unwrap();
        assert_eq!((t.len, t.stride, t.size), (40, 160, 1280));
    }

    #[test]
    fn the_icache_keeps_a_small_loop_and_shares_refills() {
        let mut c = Icache {
            enabled: true,
            ..Icache::default()
        };
        assert_eq!(c.fetch(100, 0), 12);
        // another core on the same line during its refill waits for the same refill
        assert_eq!(c.fetch(100, 5), 12);
        assert_eq!(c.fetch(100, 50), 50);
        // 1 KiB of code (64 lines) stays resident after one pass
        for l in 0..64 {
            c.fetch(1000 + l, 100);
        }
        let misses = c.misses;
        for l in 0..64 {
            c.fetch(1000 + l, 10_000);
        }
        assert_eq!(c.misses, misses);
    }
}
