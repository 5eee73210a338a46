//! Reading a GAP8 ELF: its loadable segments, entry point and symbols (with the `object` crate).
//! Anything that is not a 32-bit little-endian RISC-V executable whose segments lie in GAP8's
//! memories is refused with a message naming the file and what is wrong.

use object::elf::{EM_RISCV, PT_LOAD};
use object::read::elf::{ElfFile32, FileHeader, ProgramHeader};
use object::{Endianness, Object, ObjectSymbol, SymbolKind};

use crate::error::SimError;

/// One loadable segment: where it goes, its bytes, and how much memory it takes (the rest
/// zero: `.bss`).
#[derive(Clone, Debug)]
pub struct Segment {
    /// physical address
    pub addr: u32,
    /// the file's bytes of it
    pub data: Vec<u8>,
    /// its size in memory (at least `data.len()`)
    pub mem_size: u32,
}

/// A symbol: name, address and size.
#[derive(Clone, Debug)]
pub struct Symbol {
    /// its name
    pub name: String,
    /// its address
    pub addr: u32,
    /// its size in bytes (0 where the ELF does not say)
    pub size: u32,
    /// a function (text) rather than data
    pub func: bool,
}

/// What the simulator needs of an ELF.
#[derive(Clone, Debug)]
pub struct Image {
    /// where the fabric controller starts
    pub entry: u32,
    /// the loadable segments
    pub segments: Vec<Segment>,
    /// the symbols, sorted by address
    pub symbols: Vec<Symbol>,
}

/// The largest ELF the loader reads: the bare build with its weight image is a few MB.
pub const MAX_FILE: usize = 256 << 20;

impl Image {
    /// Parses `bytes` (named `path` in messages).
    pub fn parse(path: &str, bytes: &[u8]) -> Result<Image, SimError> {
        let err = |msg: String| SimError::Elf {
            path: path.to_string(),
            msg,
        };
        if bytes.len() > MAX_FILE {
            return Err(err(format!(
                "{} bytes: larger than any GAP8 program ({MAX_FILE} bytes at most)",
                bytes.len()
            )));
        }
        if bytes.len() < 4 || &bytes[..4] != b"\x7fELF" {
            return Err(err("not an ELF file".into()));
        }
        if bytes.get(4) != Some(&1) {
            return Err(err(
                "not a 32-bit ELF (GAP8's cores are RV32: build with -march=rv32imc -mabi=ilp32)"
                    .into(),
            ));
        }
        if bytes.get(5) != Some(&1) {
            return Err(err("not a little-endian ELF".into()));
        }
        let file = ElfFile32::<Endianness>::parse(bytes)
            .map_err(|e| err(format!("a malformed ELF: {e}")))?;
        let header = file.elf_header();
        let endian = file.endian();
        if header.e_machine(endian) != EM_RISCV {
            return Err(err(format!(
                "an ELF for machine {}, not RISC-V (243)",
                header.e_machine(endian)
            )));
        }
        let mut segments = Vec::new();
        for (k, ph) in file.elf_program_headers().iter().enumerate() {
            if ph.p_type(endian) != PT_LOAD {
                continue;
            }
            let data = ph
                .data(endian, bytes)
                .map_err(|_| err(format!("segment {k} lies past the end of the file")))?;
            let (addr, mem_size) = (ph.p_paddr(endian), ph.p_memsz(endian));
            if (mem_size as usize) < data.len() {
                return Err(err(format!(
                    "segment {k} holds more bytes in the file ({}) than in memory ({mem_size})",
                    data.len()
                )));
            }
            if mem_size == 0 {
                continue;
            }
            if crate::memory::region_of(addr, mem_size).is_none() {
                return Err(err(format!(
                    "segment {k} at 0x{addr:08x} ({mem_size} bytes) lies outside GAP8's memories (L1 0x10000000 64 KiB, FC TCDM 0x1B000000 16 KiB, L2 0x1C000000 512 KiB and the simulator's external region after it up to 64 MiB)"
                )));
            }
            segments.push(Segment {
                addr,
                data: data.to_vec(),
                mem_size,
            });
        }
        if segments.is_empty() {
            return Err(err("no loadable segment".into()));
        }
        let mut symbols: Vec<Symbol> = file
            .symbols()
            .filter(|s| matches!(s.kind(), SymbolKind::Text | SymbolKind::Data) && s.address() != 0)
            .filter_map(|s| {
                Some(Symbol {
                    name: s.name().ok()?.to_string(),
                    addr: u32::try_from(s.address()).ok()?,
                    size: u32::try_from(s.size()).unwrap_or(0),
                    func: s.kind() == SymbolKind::Text,
                })
            })
            .collect();
        symbols.sort_by(|a, b| (a.addr, &a.name).cmp(&(b.addr, &b.name)));
        Ok(Image {
            entry: header.e_entry(endian),
            segments,
            symbols,
        })
    }

    /// The symbol named `name`.
    pub fn symbol(&self, name: &str) -> Option<&Symbol> {
        self.symbols.iter().find(|s| s.name == name)
    }

    /// The function containing `addr`, and the offset into it.
    pub fn function_at(&self, addr: u32) -> Option<(&str, u32)> {
        let k = self.symbols.partition_point(|s| s.addr <= addr);
        self.symbols[..k]
            .iter()
            .rev()
            .find(|s| s.func)
            .filter(|s| s.size == 0 || addr < s.addr.saturating_add(s.size))
            .map(|s| (s.name.as_str(), addr - s.addr))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn what_is_not_a_gap8_elf_is_refused_by_name() {
        let e = Image::parse("x.bin", b"hello").unwrap_err().to_string();
        assert!(e.contains("x.bin") && e.contains("not an ELF"), "{e}");
        let mut elf64 = b"\x7fELF\x02\x01\x01".to_vec();
        elf64.resize(64, 0);
        let e = Image::parse("a.elf", &elf64).unwrap_err().to_string();
        assert!(e.contains("not a 32-bit ELF"), "{e}");
        let mut trunc = b"\x7fELF\x01\x01\x01".to_vec();
        trunc.resize(20, 0);
        let e = Image::parse("t.elf", &trunc).unwrap_err().to_string();
        assert!(e.contains("malformed"), "{e}");
    }
}
