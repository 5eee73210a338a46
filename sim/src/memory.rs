//! GAP8's memories as the simulator holds them, at the addresses of gap_sdk's archi headers
//! (`chips/gap/memory_map.h`): the cluster's L1 TCDM, the fabric controller's TCDM, and L2 with
//! the simulator's external region after it (where the bare ELF keeps its L3 and weight image,
//! as the cluster model measured from outside had its L2 enlarged for them).

/// L1 TCDM (the cluster's shared data memory).
pub const L1_BASE: u32 = 0x1000_0000;
/// 64 KiB.
pub const L1_SIZE: u32 = 64 << 10;
/// The cluster cores also see L1 at 0: the same memory (measured: same cost).
pub const L1_ALIAS_BASE: u32 = 0;
/// The fabric controller's TCDM.
pub const FC_TCDM_BASE: u32 = 0x1B00_0000;
/// 16 KiB.
pub const FC_TCDM_SIZE: u32 = 16 << 10;
/// L2.
pub const L2_BASE: u32 = 0x1C00_0000;
/// The chip's L2: 512 KiB.
pub const L2_SIZE: u32 = 512 << 10;
/// The external region after L2 that stands for HyperRAM and HyperFlash in the bare ELF.
pub const EXT_SIZE: u32 = 64 << 20;

/// Which memory an address range lies in.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Region {
    /// cluster L1
    L1,
    /// the fabric controller's TCDM
    FcTcdm,
    /// L2 (the chip's 512 KiB)
    L2,
    /// the simulator's external region past L2
    Ext,
}

/// The region holding `[addr, addr + len)` whole, if any.
pub fn region_of(addr: u32, len: u32) -> Option<Region> {
    let end = addr.checked_add(len)?;
    let within = |base: u32, size: u32| addr >= base && end <= base + size;
    if within(L1_BASE, L1_SIZE) {
        Some(Region::L1)
    } else if within(FC_TCDM_BASE, FC_TCDM_SIZE) {
        Some(Region::FcTcdm)
    } else if within(L2_BASE, L2_SIZE) {
        Some(Region::L2)
    } else if within(L2_BASE, L2_SIZE + EXT_SIZE) {
        Some(Region::Ext)
    } else {
        None
    }
}

/// The memories' contents.
pub struct Memory {
    /// L1
    pub l1: Vec<u8>,
    /// the fabric controller's TCDM
    pub fc: Vec<u8>,
    /// L2 and as much of the external region as the ELF uses
    pub l2: Vec<u8>,
}

impl Memory {
    /// Zeroed memories, with L2 (and the external region) as large as `l2_end` (an address)
    /// needs, at least the chip's 512 KiB.
    pub fn new(l2_end: u32) -> Memory {
        let l2 = (l2_end.saturating_sub(L2_BASE)).clamp(L2_SIZE, L2_SIZE + EXT_SIZE);
        Memory {
            l1: vec![0; L1_SIZE as usize],
            fc: vec![0; FC_TCDM_SIZE as usize],
            l2: vec![0; l2.next_multiple_of(4) as usize],
        }
    }

    /// The bytes of a memory at `addr` (`len` of them), if it is in one. `cluster` selects the
    /// cluster cores' view (the L1 alias at 0).
    pub fn slice(&self, addr: u32, len: u32, cluster: bool) -> Option<&[u8]> {
        let (mem, off) = self.locate(addr, len, cluster)?;
        let m: &Vec<u8> = match mem {
            0 => &self.l1,
            1 => &self.fc,
            _ => &self.l2,
        };
        m.get(off..off + len as usize)
    }

    /// The same, writable.
    pub fn slice_mut(&mut self, addr: u32, len: u32, cluster: bool) -> Option<&mut [u8]> {
        let (mem, off) = self.locate(addr, len, cluster)?;
        let m: &mut Vec<u8> = match mem {
            0 => &mut self.l1,
            1 => &mut self.fc,
            _ => &mut self.l2,
        };
        m.get_mut(off..off + len as usize)
    }

    fn locate(&self, addr: u32, len: u32, cluster: bool) -> Option<(u8, usize)> {
        let end = addr.checked_add(len)?;
        if cluster && end <= L1_ALIAS_BASE + L1_SIZE {
            return Some((0, (addr - L1_ALIAS_BASE) as usize));
        }
        if addr >= L1_BASE && end <= L1_BASE + L1_SIZE {
            Some((0, (addr - L1_BASE) as usize))
        } else if addr >= FC_TCDM_BASE && end <= FC_TCDM_BASE + FC_TCDM_SIZE {
            Some((1, (addr - FC_TCDM_BASE) as usize))
        } else if addr >= L2_BASE && (end - L2_BASE) as usize <= self.l2.len() {
            Some((2, (addr - L2_BASE) as usize))
        } else {
            None
        }
    }
}
