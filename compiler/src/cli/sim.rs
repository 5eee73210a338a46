//! `nfc sim ELF`: runs a GAP8 ELF on the cluster simulator (gap8-sim) and prints what it
//! printed, its exit code, the cycles and the simulator's speed.

use std::path::Path;
use std::time::Instant;

use anyhow::{Context, bail};

/// Cycles after which `nfc sim` stops a run by default: about 8.7 s of the cluster at 230 MHz.
pub const DEFAULT_LIMIT: u64 = 2_000_000_000;

/// What one run of an ELF gave.
pub struct SimRun {
    /// the program's exit code
    pub code: u32,
    /// the cycle it exited at
    pub cycles: u64,
    /// instructions retired by every core
    pub instructions: u64,
    /// wall time of the run in seconds
    pub seconds: f64,
}

impl SimRun {
    /// The closing line: exit code, cycles, instructions and the simulator's speed.
    pub fn summary(&self) -> String {
        format!(
            "exit code {} after {} cycles ({:.3} ms at 230 MHz); {} instructions on all cores; {:.1} s wall time, {:.1} simulated MIPS",
            self.code,
            self.cycles,
            self.cycles as f64 / 230e3,
            self.instructions,
            self.seconds,
            self.instructions as f64 / self.seconds.max(1e-9) / 1e6
        )
    }
}

/// Reads and loads the ELF at `path`.
pub fn load(path: &Path) -> anyhow::Result<gap8_sim::Machine> {
    let bytes = read_bounded(path)?;
    Ok(gap8_sim::Machine::load(
        &path.display().to_string(),
        &bytes,
    )?)
}

/// The file's bytes, refusing one larger than any GAP8 program.
fn read_bounded(path: &Path) -> anyhow::Result<Vec<u8>> {
    let len = std::fs::metadata(path)
        .with_context(|| format!("reading {}", path.display()))?
        .len();
    if len > gap8_sim::elf::MAX_FILE as u64 {
        bail!(
            "{}: {len} bytes, larger than any GAP8 program ({} at most)",
            path.display(),
            gap8_sim::elf::MAX_FILE
        );
    }
    std::fs::read(path).with_context(|| format!("reading {}", path.display()))
}

/// Runs `m` to its exit (breakpoints are the caller's: this runs through them).
pub fn run_to_exit(m: &mut gap8_sim::Machine, limit: u64) -> anyhow::Result<SimRun> {
    let start = Instant::now();
    let code = loop {
        match m.run(limit)? {
            gap8_sim::Stop::Exit { code } => break code,
            gap8_sim::Stop::Break { .. } => {}
        }
    };
    Ok(SimRun {
        code,
        cycles: m.cycle,
        instructions: m.instructions(),
        seconds: start.elapsed().as_secs_f64(),
    })
}

/// The `nfc sim` command.
pub fn sim(elf: &Path, limit: u64) -> anyhow::Result<()> {
    let mut m = load(elf)?;
    let run = run_to_exit(&mut m, limit);
    // what it printed before any failure helps to find it
    print!("{}", String::from_utf8_lossy(m.stdout()));
    let run = run?;
    println!("nfc sim: {}", run.summary());
    if run.code != 0 {
        bail!("{} exited with code {}", elf.display(), run.code);
    }
    Ok(())
}
