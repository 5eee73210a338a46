//! gap8-sim: a cycle-level simulator of GreenWaves' GAP8 cluster, written for nfc to run the
//! bare-metal GAP8 ELF it builds (`make gap8-bare`) exactly as built.
//!
//! ```text
//! ELF ─elf──▶ Image (segments, entry, symbols) ─memory──▶ L1 / FC TCDM / L2 (+ external region)
//!                                                   │
//!  machine: the FC starts at the entry; cluster cores at boot address & ~0xFF | 0x80 on fetch
//!  enable; each cycle every ready core issues one instruction:
//!     fetch (devices::Icache, off at reset) ─▶ isa::decode (RV32IMC + Xpulpv2, cached)
//!       ─▶ scoreboard (timing) ─▶ alu (semantics) / memory access (TCDM banks, L2 port,
//!          peripherals: cluster control, timer, icache control, event unit, mchan, stdout, exit,
//!          the micro-DMA's HyperBus channel to HyperRAM and HyperFlash: hyper)
//!  ─▶ Stop::Exit (code, cycles) | Stop::Break (a hook for the caller) | SimError (fault, unknown
//!     instruction, hang with every core's state)
//! ```
//!
//! What it models and where each figure comes from is in `timing` (RI5CY's pipeline, the TCDM's
//! banks, the shared icache, L2 from the cluster, mchan, the barrier), `devices` and `hyper`.
#![deny(missing_docs)]

pub mod alu;
pub mod devices;
pub mod elf;
pub mod error;
pub mod hyper;
pub mod isa;
pub mod machine;
pub mod memory;
pub mod timing;

pub use elf::{Image, Symbol};
pub use error::SimError;
pub use machine::{FC, Machine, State, Stop};
