//! The micro-DMA's HyperBus channel and the HyperRAM and HyperFlash behind it, at gap_sdk's
//! archi addresses (`udma/udma_v2.h`, `udma/hyper/udma_hyper_v1.h`): what the bare ELF's L3 goes
//! through.
//!
//! Registers (micro-DMA base 0x1A102000): the clock gate at +0x780 (bit 3: the hyper
//! peripheral); the hyper peripheral at +0x180 with the RX channel (memory -> L2) at +0x00 (L2
//! address, size, config) and TX (L2 -> memory) at +0x10, the external address at +0x20, one
//! register that both channels and both chip selects share, EXT_CFG at +0x24 and the memory
//! configurations 0-7 at +0x28..+0x44 (MEM_CFG0's low byte: the RAM's base >> 24, MEM_CFG4's:
//! the flash's; from that base on an external address is the flash's). A transfer is queued by
//! writing its channel's config with the enable bit (0x10); the enable bit reads 1 until every
//! transfer of that channel is done.
//!
//! Behaviour, as measured on GVSoC's GAP8 (`../shared/measurements/gap8-hyperram-2026-12-25/`):
//! one transfer on the bus at a time (RX and TX share it), each channel queueing two; the
//! external address is sampled when a transfer starts, not when it is queued (so a transfer
//! queued behind another goes to whatever the register holds then); a transfer moves 32-bit
//! words: its L2 address and size multiples of 4, its external address of 2. Its time is
//! [`soc_cycles`] of the SoC clock, converted to cluster cycles by [`cluster_cycles`]. The data
//! moves when the transfer completes (a write's source read then, a read's destination written
//! then), so a buffer used before its transfer was waited for shows.

use crate::memory::{self, Memory};

/// The micro-DMA's registers.
pub const UDMA_BASE: u32 = 0x1A10_2000;
/// Its clock-gate register: a peripheral's bit set lets it run.
pub const UDMA_CLOCK_GATE: u32 = UDMA_BASE + 0x780;
/// The hyper peripheral's bit in the clock gate (its udma peripheral id, 3 on GAP8).
pub const CLOCK_GATE_HYPER: u32 = 1 << 3;
/// The hyper peripheral's registers.
pub const HYPER_BASE: u32 = UDMA_BASE + 0x180;
/// One past its last register (MEM_CFG7 at +0x44).
pub const HYPER_END: u32 = HYPER_BASE + 0x48;

/// The HyperRAM of gapuino_v3 on chip select 0: 8 MiB.
pub const RAM_SIZE: u32 = 8 << 20;
/// The HyperFlash on chip select 1: 64 MiB.
pub const FLASH_SIZE: u32 = 64 << 20;

/// A config's enable bit: written, it queues a transfer; read, the channel is busy.
const CFG_EN: u32 = 1 << 4;
/// A config's pending bit (read): a second transfer is queued behind the running one.
const CFG_PENDING: u32 = 1 << 5;
/// How many transfers a channel holds, the running one included (measured: 2).
pub const QUEUE: usize = 2;
/// The largest transfer (measured: up to 128 KiB - 4 work).
pub const MAX_TRANSFER: u32 = (128 << 10) - 4;

/// The peripheral's time for one transfer of `bytes`, in SoC cycles: a fixed delay of about 83
/// cycles (72 of latency, the 6 command and address bytes and the turn-around; measured: 95.5 +
/// n cycles from the FC's first register write to its poll seeing the end, 12-14 of which are
/// the FC's programming and polling), then one byte a cycle (measured for 64 B to 128 KiB, max
/// residual 3 cycles; HyperBus is 8 bits DDR at half the SoC clock).
pub fn soc_cycles(bytes: u32) -> u64 {
    83 + bytes as u64
}

/// SoC cycles as cluster cycles: the SoC (fabric controller and micro-DMA) at 250 MHz, the
/// cluster at 230 MHz, the clocks of NanoFlowNet's deployment (nfc's cost model: `fc_hz`,
/// `cluster_hz`). The simulator steps the fabric controller at the cluster's clock; the
/// micro-DMA alone keeps its own.
pub fn cluster_cycles(soc: u64) -> u64 {
    (soc * 23).div_ceil(25)
}

/// A transfer's direction.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Dir {
    /// the RX channel: HyperRAM or HyperFlash -> L2
    Read,
    /// the TX channel: L2 -> HyperRAM
    Write,
}

/// One transfer, queued or on the bus.
#[derive(Clone, Debug)]
pub struct Transfer {
    /// its channel
    pub dir: Dir,
    /// its L2 address
    pub l2: u32,
    /// bytes
    pub size: u32,
    /// the external address it started with (sampled at its start)
    pub ext: u32,
    /// when its last byte has moved (cluster cycles)
    pub done: u64,
    /// the core that queued it and its pc then (for messages)
    pub by: (usize, u32),
}

/// The hyper peripheral, its two channels and the memories behind it.
#[derive(Clone, Debug, Default)]
pub struct Hyper {
    /// the micro-DMA's clock-gate register
    pub clock_gate: u32,
    /// each channel's L2 address and size registers (RX, TX)
    saddr: [u32; 2],
    size: [u32; 2],
    /// the shared external address
    ext_addr: u32,
    ext_cfg: u32,
    mem_cfg: [u32; 8],
    /// transfers queued and not started, in the order they were queued
    waiting: Vec<Transfer>,
    /// the transfer on the bus
    running: Option<Transfer>,
    /// the HyperRAM's and the HyperFlash's contents, as far as anything was written
    ram: Vec<u8>,
    flash: Vec<u8>,
    /// transfers and bytes moved so far
    pub transfers: u64,
    /// bytes moved so far
    pub bytes: u64,
}

fn channel(dir: Dir) -> usize {
    match dir {
        Dir::Read => 0,
        Dir::Write => 1,
    }
}

impl Hyper {
    /// When the running transfer completes.
    pub fn next_event(&self) -> u64 {
        self.running.as_ref().map_or(u64::MAX, |r| r.done)
    }

    /// Transfers of `dir` queued or running.
    fn busy(&self, dir: Dir) -> usize {
        self.waiting.iter().filter(|w| w.dir == dir).count()
            + self.running.iter().filter(|r| r.dir == dir).count()
    }

    /// A register access at `addr` (a word, in the micro-DMA's range) at cycle `t` by core
    /// `by`; the error says why the access or the transfer it starts is refused.
    pub fn access(
        &mut self,
        addr: u32,
        store: Option<u32>,
        t: u64,
        by: (usize, u32),
    ) -> Result<u32, String> {
        if addr == UDMA_CLOCK_GATE {
            if let Some(v) = store {
                self.clock_gate = v;
            }
            return Ok(self.clock_gate);
        }
        if !(HYPER_BASE..HYPER_END).contains(&addr) {
            return Err("this micro-DMA register is not modeled (only the clock gate and the hyper peripheral are)".into());
        }
        let off = addr - HYPER_BASE;
        let dir = if off < 0x10 { Dir::Read } else { Dir::Write };
        let ch = channel(dir);
        match (off, store) {
            (0x00 | 0x10, Some(v)) => self.saddr[ch] = v,
            (0x00 | 0x10, None) => return Ok(self.saddr[ch]),
            (0x04 | 0x14, Some(v)) => self.size[ch] = v,
            (0x04 | 0x14, None) => return Ok(self.size[ch]),
            (0x08 | 0x18, Some(v)) => {
                if v & CFG_EN != 0 {
                    self.queue(dir, t, by)?;
                }
            }
            (0x08 | 0x18, None) => {
                let n = self.busy(dir);
                return Ok(0x4
                    | if n > 0 { CFG_EN } else { 0 }
                    | if n > 1 { CFG_PENDING } else { 0 });
            }
            (0x20, Some(v)) => self.ext_addr = v,
            (0x20, None) => return Ok(self.ext_addr),
            (0x24, Some(v)) => self.ext_cfg = v,
            (0x24, None) => return Ok(self.ext_cfg),
            (0x28..=0x44, Some(v)) if off.is_multiple_of(4) => {
                self.mem_cfg[(off - 0x28) as usize / 4] = v
            }
            (0x28..=0x44, None) if off.is_multiple_of(4) => {
                return Ok(self.mem_cfg[(off - 0x28) as usize / 4]);
            }
            (o, _) => return Err(format!("hyper register +0x{o:02x} is not modeled")),
        }
        Ok(0)
    }

    /// Queues a transfer of channel `dir` from its registers at cycle `t`.
    fn queue(&mut self, dir: Dir, t: u64, by: (usize, u32)) -> Result<(), String> {
        if self.clock_gate & CLOCK_GATE_HYPER == 0 {
            return Err("a hyper transfer with the peripheral clock-gated (set bit 3 of the micro-DMA's clock gate at 0x1A102780 first)".into());
        }
        if self.busy(dir) >= QUEUE {
            return Err(format!(
                "a third {dir:?} transfer queued: a channel holds {QUEUE} (wait for its config's enable bit to clear)"
            ));
        }
        let (l2, size) = (self.saddr[channel(dir)], self.size[channel(dir)]);
        if !l2.is_multiple_of(4) || !size.is_multiple_of(4) || size == 0 || size > MAX_TRANSFER {
            return Err(format!(
                "a hyper transfer of {size} bytes at L2 0x{l2:08x}: the channel moves 32-bit words, so the L2 address and the size must be multiples of 4 (and the size 4..={MAX_TRANSFER})"
            ));
        }
        if memory::region_of(l2, size)
            .is_none_or(|r| !matches!(r, memory::Region::L2 | memory::Region::Ext))
        {
            return Err(format!(
                "a hyper transfer of {size} bytes at 0x{l2:08x}: the micro-DMA reaches L2 only"
            ));
        }
        self.waiting.push(Transfer {
            dir,
            l2,
            size,
            ext: 0,
            done: 0,
            by,
        });
        if self.running.is_none() {
            self.start_next(t)?;
        }
        Ok(())
    }

    /// Puts the oldest waiting transfer on the bus at cycle `t`, sampling the external address.
    fn start_next(&mut self, t: u64) -> Result<(), String> {
        if self.waiting.is_empty() {
            return Ok(());
        }
        let mut tr = self.waiting.remove(0);
        tr.ext = self.ext_addr;
        if !tr.ext.is_multiple_of(2) {
            return Err(format!(
                "a hyper transfer at external address 0x{:08x}: it must be a multiple of 2",
                tr.ext
            ));
        }
        let (flash, at) = self.decode(tr.ext);
        let limit = if flash { FLASH_SIZE } else { RAM_SIZE };
        if at.checked_add(tr.size).is_none_or(|end| end > limit) {
            return Err(format!(
                "a hyper transfer of {} bytes at external address 0x{:08x}: past the {} ({} MiB)",
                tr.size,
                tr.ext,
                if flash { "HyperFlash" } else { "HyperRAM" },
                limit >> 20
            ));
        }
        if flash && tr.dir == Dir::Write {
            return Err(format!(
                "a TX transfer to HyperFlash (external address 0x{:08x}): the flash is programmed by its command sequence, not written by the micro-DMA",
                tr.ext
            ));
        }
        tr.done = t + cluster_cycles(soc_cycles(tr.size));
        self.running = Some(tr);
        Ok(())
    }

    /// Whether external address `ext` is the flash's, and the offset in its memory.
    fn decode(&self, ext: u32) -> (bool, u32) {
        let ram = (self.mem_cfg[0] & 0xFF) << 24;
        let flash = (self.mem_cfg[4] & 0xFF) << 24;
        if flash > ram && ext >= flash {
            (true, ext - flash)
        } else {
            (false, ext.wrapping_sub(ram))
        }
    }

    /// Completes the running transfer (due now): its bytes move, and the next one starts. The
    /// L2 range written (a read's destination) is returned, for the decoded-instruction cache.
    pub fn complete(&mut self, mem: &mut Memory) -> Result<Option<(u32, u32)>, (Transfer, String)> {
        let Some(tr) = self.running.take() else {
            return Ok(None);
        };
        let (flash, at) = self.decode(tr.ext);
        let (l2, n) = (tr.l2, tr.size);
        let fail = |why: &str| (tr.clone(), why.to_string());
        let written = match tr.dir {
            Dir::Read => {
                let store = if flash { &self.flash } else { &self.ram };
                let mut data = vec![0u8; n as usize];
                let from = (at as usize).min(store.len());
                let to = (at as usize + n as usize).min(store.len());
                data[..to - from].copy_from_slice(&store[from..to]);
                mem.slice_mut(l2, n, false)
                    .ok_or_else(|| fail("its L2 range is outside the ELF's memory"))?
                    .copy_from_slice(&data);
                Some((l2, n))
            }
            Dir::Write => {
                let data = mem
                    .slice(l2, n, false)
                    .ok_or_else(|| fail("its L2 range is outside the ELF's memory"))?
                    .to_vec();
                let end = (at + n) as usize;
                if self.ram.len() < end {
                    self.ram.resize(end, 0);
                }
                self.ram[at as usize..end].copy_from_slice(&data);
                None
            }
        };
        self.transfers += 1;
        self.bytes += n as u64;
        self.start_next(tr.done).map_err(|why| (tr, why))?;
        Ok(written)
    }

    /// `len` bytes of the HyperRAM at `addr` (zeros where nothing was written), if in it.
    pub fn ram(&self, addr: u32, len: u32) -> Option<Vec<u8>> {
        let end = addr.checked_add(len).filter(|&e| e <= RAM_SIZE)?;
        let mut out = vec![0u8; len as usize];
        let from = (addr as usize).min(self.ram.len());
        let to = (end as usize).min(self.ram.len());
        out[..to - from].copy_from_slice(&self.ram[from..to]);
        Some(out)
    }

    /// Writes `bytes` into the HyperRAM at `addr`; false if past its end.
    pub fn write_ram(&mut self, addr: u32, bytes: &[u8]) -> bool {
        let Some(end) = addr
            .checked_add(bytes.len() as u32)
            .filter(|&e| e <= RAM_SIZE)
        else {
            return false;
        };
        if self.ram.len() < end as usize {
            self.ram.resize(end as usize, 0);
        }
        self.ram[addr as usize..end as usize].copy_from_slice(bytes);
        true
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const FC: (usize, u32) = (8, 0);

    fn enabled() -> Hyper {
        let mut h = Hyper::default();
        h.access(UDMA_CLOCK_GATE, Some(CLOCK_GATE_HYPER), 0, FC)
            .unwrap();
        h.access(HYPER_BASE + 0x38, Some(0x01), 0, FC).unwrap();
        h
    }

    fn program(h: &mut Hyper, dir: Dir, ext: u32, l2: u32, size: u32, t: u64) {
        let base = HYPER_BASE + if dir == Dir::Read { 0 } else { 0x10 };
        h.access(HYPER_BASE + 0x20, Some(ext), t, FC).unwrap();
        h.access(base, Some(l2), t, FC).unwrap();
        h.access(base + 4, Some(size), t, FC).unwrap();
        h.access(base + 8, Some(0x14), t, FC).unwrap();
    }

    #[test]
    fn transfer_times_follow_the_measured_fit() {
        // measured from the FC: 95.5 + n SoC cycles, 12-14 of them the FC's programming and poll
        for n in [64u32, 256, 1024, 4096, 65532] {
            let fc = 95.5 + n as f64;
            let model = soc_cycles(n) as f64 + 13.0;
            assert!((model - fc).abs() <= 3.0, "{n} B: {model} against {fc}");
        }
        // 250 MHz SoC, 230 MHz cluster
        assert_eq!(cluster_cycles(1000), 920);
    }

    #[test]
    fn a_write_then_a_read_round_trip_through_the_hyperram() {
        let mut mem = Memory::new(memory::L2_BASE + memory::L2_SIZE);
        let src: Vec<u8> = (0..64u8).collect();
        mem.slice_mut(memory::L2_BASE, 64, false)
            .unwrap()
            .copy_from_slice(&src);
        let mut h = enabled();
        program(&mut h, Dir::Write, 0x100, memory::L2_BASE, 64, 10);
        let done = h.next_event();
        assert_eq!(done, 10 + cluster_cycles(83 + 64));
        assert_eq!(
            h.access(HYPER_BASE + 0x18, None, 11, FC).unwrap() & CFG_EN,
            CFG_EN
        );
        h.complete(&mut mem).unwrap();
        assert_eq!(
            h.access(HYPER_BASE + 0x18, None, done, FC).unwrap() & CFG_EN,
            0
        );
        assert_eq!(h.ram(0x100, 64).unwrap(), src);
        program(&mut h, Dir::Read, 0x100, memory::L2_BASE + 0x1000, 64, done);
        h.complete(&mut mem).unwrap();
        assert_eq!(
            mem.slice(memory::L2_BASE + 0x1000, 64, false).unwrap(),
            &src[..]
        );
    }

    #[test]
    fn a_queued_transfer_takes_the_external_address_it_finds_at_its_start() {
        // the measured hazard: TX to A queued behind a running transfer, then B written for an
        // RX: the write went to B
        let mut mem = Memory::new(memory::L2_BASE + memory::L2_SIZE);
        mem.slice_mut(memory::L2_BASE, 4, false)
            .unwrap()
            .copy_from_slice(&[1, 2, 3, 4]);
        let mut h = enabled();
        program(&mut h, Dir::Read, 0x0, memory::L2_BASE + 0x100, 1024, 0);
        program(&mut h, Dir::Write, 0xA00, memory::L2_BASE, 4, 1);
        h.access(HYPER_BASE + 0x20, Some(0xB00), 2, FC).unwrap();
        h.complete(&mut mem).unwrap();
        h.complete(&mut mem).unwrap();
        assert_eq!(h.ram(0xB00, 4).unwrap(), [1, 2, 3, 4]);
        assert_eq!(h.ram(0xA00, 4).unwrap(), [0; 4]);
    }

    #[test]
    fn misuse_is_refused_by_name() {
        let mut h = Hyper::default();
        let e = h.access(HYPER_BASE + 0x08, Some(0x14), 0, FC).unwrap_err();
        assert!(e.contains("clock-gated"), "{e}");
        let mut h = enabled();
        h.access(HYPER_BASE, Some(memory::L2_BASE + 2), 0, FC)
            .unwrap();
        h.access(HYPER_BASE + 4, Some(8), 0, FC).unwrap();
        let e = h.access(HYPER_BASE + 0x08, Some(0x14), 0, FC).unwrap_err();
        assert!(e.contains("multiples of 4"), "{e}");
        h.access(HYPER_BASE, Some(memory::L1_BASE), 0, FC).unwrap();
        let e = h.access(HYPER_BASE + 0x08, Some(0x14), 0, FC).unwrap_err();
        assert!(e.contains("L2 only"), "{e}");
        let mut h = enabled();
        h.access(HYPER_BASE + 0x20, Some(0x0100_0000), 0, FC)
            .unwrap();
        h.access(HYPER_BASE + 0x10, Some(memory::L2_BASE), 0, FC)
            .unwrap();
        h.access(HYPER_BASE + 0x14, Some(8), 0, FC).unwrap();
        let e = h.access(HYPER_BASE + 0x18, Some(0x14), 0, FC).unwrap_err();
        assert!(e.contains("HyperFlash"), "{e}");
        let mut h = enabled();
        for k in 0..2 {
            program(&mut h, Dir::Read, 0, memory::L2_BASE, 4, k);
        }
        h.access(HYPER_BASE, Some(memory::L2_BASE), 3, FC).unwrap();
        let e = h.access(HYPER_BASE + 0x08, Some(0x14), 3, FC).unwrap_err();
        assert!(e.contains("third"), "{e}");
    }
}
