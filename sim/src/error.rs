//! Everything that stops a simulation, each naming what the user needs to find the cause.

/// Why a simulation could not be set up or did not finish.
#[derive(Debug, thiserror::Error)]
pub enum SimError {
    /// The file is not a GAP8 ELF the simulator can load.
    #[error("{path}: {msg}")]
    Elf {
        /// the file
        path: String,
        /// what is wrong with it
        msg: String,
    },
    /// A core met an instruction the model does not know.
    #[error("core {core} at pc 0x{pc:08x}{func}: unknown instruction 0x{encoding:08x}")]
    IllegalInstruction {
        /// which core (0-7 the cluster, "fc" the fabric controller)
        core: String,
        /// its address
        pc: u32,
        /// the function it is in, when the symbols say
        func: String,
        /// the word (a compressed one in the low 16 bits)
        encoding: u32,
    },
    /// A core accessed an address outside every memory and peripheral the model has.
    #[error("core {core} at pc 0x{pc:08x}{func}: {what} of {bytes} bytes at 0x{addr:08x}, {why}")]
    Fault {
        /// which core
        core: String,
        /// its pc
        pc: u32,
        /// the function it is in
        func: String,
        /// load, store or fetch
        what: &'static str,
        /// the address
        addr: u32,
        /// access size
        bytes: u32,
        /// why it is refused
        why: String,
    },
    /// The run did not end within its cycle limit, or every core waits on something that never
    /// comes.
    #[error("{why} after {cycles} cycles; the cores:\n{cores}")]
    Hang {
        /// the limit, or the deadlock
        why: String,
        /// when
        cycles: u64,
        /// what every core was doing (pc, function, waiting on what)
        cores: String,
    },
}
