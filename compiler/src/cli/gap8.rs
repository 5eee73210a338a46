//! The `--backend gap8` of `nfc verify`: `make gap8-bare`'s ELF on nfc's cluster simulator
//! (gap8-sim), once per sample. The sample's input codes go into the self-test's embedded
//! arrays and the interpreter's checksum of its outputs into `nfc_bare_expected_checksum`, so the
//! ELF checks itself as it would on a chip; the outputs are then read from its buffers and, with
//! `--layers`, every tensor the schedule keeps in L2 or L3 at the end of its layer (a breakpoint
//! on `nfc_layer_done`, reading the ELF's own dump table), and the cycles from the ELF's
//! per-layer clock.

use anyhow::{Context, bail};
use gap8_sim::{Machine, Stop};

use crate::quant::{QGraph, QType};
use crate::report::gap8::{LayerCycles, Profile};

/// Cycles after which a run is stopped: the shared NanoFlowNet at the deployment budgets takes
/// about 15 M with its construct; this leaves room for budgets that copy much more.
const LIMIT: u64 = 4_000_000_000;

/// The ELF of a build and what the runs need to know of it.
pub struct Gap8Elf {
    path: String,
    bytes: Vec<u8>,
    name: String,
}

/// One sample's run.
pub struct Gap8Sample {
    /// the output codes
    pub outputs: Vec<Vec<i32>>,
    /// with `--layers`: " N intermediate tensors exact;" or the first that differs
    pub layers: Option<(bool, String)>,
    /// the cycles
    pub profile: Profile,
    /// the simulator's wall time
    pub seconds: f64,
    /// instructions retired on all cores
    pub instructions: u64,
}

/// The layout of the runtime's structs on GAP8 (ilp32), as `runtime-c/nfc_runtime.h` declares
/// them: `nfc_network.dumps` and `n_dumps`, `nfc_dump`'s fields, `nfc_memory.base`.
mod layout {
    pub const NETWORK_DUMPS: u32 = 28;
    pub const NETWORK_N_DUMPS: u32 = 32;
    pub const DUMP_SIZE: u32 = 16;
    pub const DUMP_LAYER: u32 = 0;
    pub const DUMP_TENSOR: u32 = 2;
    pub const DUMP_SPACE: u32 = 4;
    pub const DUMP_OFFSET: u32 = 8;
    pub const DUMP_BYTES: u32 = 12;
    /// spaces below NFC_CALLER (L1, L2, L3, flash) have a base in nfc_memory
    pub const SPACES: u32 = 4;
    /// `NFC_L3` and `NFC_FLASH`: their bases are HyperRAM addresses
    pub const L3: u32 = 2;
    /// see `L3`
    pub const FLASH: u32 = 3;
}

impl Gap8Elf {
    /// Reads `BUILD/gap8-bare/nfc.elf` of the network `name`.
    pub fn read(build: &std::path::Path, name: &str) -> anyhow::Result<Gap8Elf> {
        let path = build.join("gap8-bare/nfc.elf");
        let bytes = std::fs::read(&path).with_context(|| format!("reading {}", path.display()))?;
        Ok(Gap8Elf {
            path: path.display().to_string(),
            bytes,
            name: name.to_string(),
        })
    }

    /// Runs the ELF on input codes `inputs`, expecting outputs `want`; `observed` (every
    /// tensor's codes from the interpreter) compares the layers too.
    pub fn run(
        &self,
        q: &QGraph,
        inputs: &[Vec<i32>],
        want: &[Vec<i32>],
        observed: Option<&[Option<Vec<i32>>]>,
    ) -> anyhow::Result<Gap8Sample> {
        let mut m = Machine::load(&self.path, &self.bytes)?;
        for (k, (&t, codes)) in q.inputs.iter().zip(inputs).enumerate() {
            let sym = format!("{}_selftest_input{k}", self.name);
            let addr = self.symbol(&m, &sym)?;
            if !m.write(addr, &to_bytes(codes, q.tensors[t].qtype)) {
                bail!("{}: cannot write input {k} at {sym}", self.path);
            }
        }
        let sum = crate::emit::selftest::checksum(q, want);
        let addr = self.symbol(&m, "nfc_bare_expected_checksum")?;
        m.write(addr, &sum.to_le_bytes());
        let (main, layer_done) = (
            self.symbol(&m, "nfc_bare_main")?,
            self.symbol(&m, "nfc_layer_done")?,
        );
        if observed.is_some() {
            m.add_breakpoint(main);
            m.add_breakpoint(layer_done);
        }
        let start = std::time::Instant::now();
        let (mut compared, mut first_bad) = (0, None::<String>);
        let code = loop {
            match m
                .run(LIMIT)
                .with_context(|| format!("running {} on the simulator", self.path))?
            {
                Stop::Exit { code } => break code,
                Stop::Break { pc, .. } if pc == main => {
                    // after .bss is cleared: any non-NULL dump directory makes the executor
                    // wait for each layer's transfers before nfc_layer_done
                    let dir = self.symbol(&m, "nfc_dump_dir")?;
                    m.write(dir, &dir.to_le_bytes());
                }
                Stop::Break { core, .. } => {
                    let (net, mem, layer) = (m.reg(core, 10), m.reg(core, 11), m.reg(core, 12));
                    let observed = observed.unwrap_or(&[]);
                    for (t, got) in self.layer_dumps(&m, q, net, mem, layer)? {
                        compared += 1;
                        let want = observed.get(t).and_then(Option::as_deref).unwrap_or(&[]);
                        if first_bad.is_none()
                            && let Some((i, g, w)) = super::verify::first_difference(&got, want)
                        {
                            let l = layer as usize;
                            first_bad = Some(format!(
                                " first differing layer {l} '{}' ({}) at index {i}: simulated {g}, interpreter {w};",
                                q.layers[l].name,
                                q.layers[l].op.name()
                            ));
                        }
                    }
                }
            }
        };
        let seconds = start.elapsed().as_secs_f64();
        let stdout = String::from_utf8_lossy(m.stdout()).into_owned();
        if code != 0 && code != 4 {
            bail!(
                "{} exited with code {code} on the simulator (2: the memories or the image do not fit, 3: a runtime check failed):\n{stdout}",
                self.path
            );
        }
        let outputs = q
            .outputs
            .iter()
            .map(|&o| {
                let t = &q.tensors[o];
                let sym = format!("nfc_bare_{}", crate::emit::c_ident(&t.name));
                let n = crate::ir::numel(&t.shape) as u32;
                let addr = self.symbol(&m, &sym)?;
                let bytes = m
                    .read(addr, n * t.qtype.bytes() as u32)
                    .with_context(|| format!("reading {sym}"))?;
                Ok(from_bytes(bytes, t.qtype))
            })
            .collect::<anyhow::Result<Vec<_>>>()?;
        let profile = self.profile(&m, q.layers.len())?;
        Ok(Gap8Sample {
            outputs,
            layers: observed.map(|_| match first_bad {
                Some(line) => (false, line),
                None => (true, format!(" {compared} intermediate tensors exact;")),
            }),
            profile,
            seconds,
            instructions: m.instructions(),
        })
    }

    fn symbol(&self, m: &Machine, name: &str) -> anyhow::Result<u32> {
        m.image.symbol(name).map(|s| s.addr).with_context(|| {
            format!(
                "{} has no symbol {name}: rebuild it with this nfc (make gap8-bare)",
                self.path
            )
        })
    }

    /// The tensors the ELF's dump table lists for `layer`, as codes, read where the schedule
    /// keeps them.
    fn layer_dumps(
        &self,
        m: &Machine,
        q: &QGraph,
        net: u32,
        mem: u32,
        layer: u32,
    ) -> anyhow::Result<Vec<(usize, Vec<i32>)>> {
        use layout::*;
        let word = |a: u32| {
            m.read_u32(a)
                .with_context(|| format!("{}: reading 0x{a:08x}", self.path))
        };
        let (dumps, n) = (word(net + NETWORK_DUMPS)?, word(net + NETWORK_N_DUMPS)?);
        let mut out = Vec::new();
        for k in 0..n.min(1 << 16) {
            let d = dumps + k * DUMP_SIZE;
            // layer and tensor: the two halves of the first word
            let head = word(d + DUMP_LAYER)?;
            let (l, tensor) = (head & 0xFFFF, (head >> (8 * DUMP_TENSOR)) as usize);
            let space = word(d + DUMP_SPACE)? & 0xFF;
            if l != layer || space >= SPACES {
                continue;
            }
            let (offset, bytes) = (word(d + DUMP_OFFSET)?, word(d + DUMP_BYTES)?);
            let base = word(mem + 4 * space)?;
            let qt = q
                .tensors
                .get(tensor)
                .with_context(|| format!("{}: dump of tensor {tensor}", self.path))?
                .qtype;
            let at = base.wrapping_add(offset);
            // L3 and the weight image are in HyperRAM, which only the micro-DMA reaches
            let data = if space == L3 || space == FLASH {
                m.hyperram(at, bytes)
            } else {
                m.read(at, bytes).map(<[u8]>::to_vec)
            }
            .with_context(|| format!("{}: tensor {tensor} at 0x{at:08x}", self.path))?;
            out.push((tensor, from_bytes(&data, qt)));
        }
        Ok(out)
    }

    /// The ELF's own per-layer clock after an inference.
    fn profile(&self, m: &Machine, n_layers: usize) -> anyhow::Result<Profile> {
        let (end, l3, start, total) = (
            self.symbol(m, "nfc_bare_layer_end")?,
            self.symbol(m, "nfc_bare_layer_l3")?,
            self.symbol(m, "nfc_bare_run_start")?,
            self.symbol(m, "nfc_bare_cycles")?,
        );
        let word = |a: u32| m.read_u32(a).unwrap_or(0);
        let (mut previous, mut previous_l3) = (word(start), 0);
        let mut layers = Vec::with_capacity(n_layers);
        for l in 0..n_layers as u32 {
            let (e, c) = (word(end + 4 * l), word(l3 + 4 * l));
            layers.push(LayerCycles {
                cycles: e.wrapping_sub(previous) as u64,
                l3: c.wrapping_sub(previous_l3) as u64,
            });
            (previous, previous_l3) = (e, c);
        }
        Ok(Profile {
            total: word(total) as u64,
            layers,
        })
    }
}

/// Codes as the C buffers hold them (int16 little-endian).
fn to_bytes(codes: &[i32], q: QType) -> Vec<u8> {
    match q {
        QType::I16 => codes
            .iter()
            .flat_map(|&c| (c as i16).to_le_bytes())
            .collect(),
        _ => codes.iter().map(|&c| c as u8).collect(),
    }
}

/// Codes from a C buffer of type `q`.
fn from_bytes(b: &[u8], q: QType) -> Vec<i32> {
    match q {
        QType::I8 => b.iter().map(|&v| v as i8 as i32).collect(),
        QType::U8 => b.iter().map(|&v| v as i32).collect(),
        QType::I16 => b
            .chunks_exact(2)
            .map(|c| i16::from_le_bytes([c[0], c[1]]) as i32)
            .collect(),
    }
}
