//! The machine: GAP8's fabric controller and the cluster's 8 cores over the memories and
//! devices, stepped cycle by cycle.
//!
//! Every core issues at most one instruction a cycle, at the cycle its scoreboard, its fetch
//! and its memory access allow (see `timing`). Cycles advance in order; within a cycle the
//! cluster cores go in a rotating order, which is the TCDM's round-robin arbitration: a core
//! whose bank was taken this cycle retries the next. Idle stretches (everyone stalled, asleep or
//! waiting on the DMA) are skipped to the next event.

use crate::alu;
use crate::devices::{BARRIERS, Barrier, Icache, Mchan, Timer};
use crate::elf::Image;
use crate::error::SimError;
use crate::hyper::{self, Hyper};
use crate::isa::{self, Alu, Bits, Cond, IMM, Insn, Lanes, Op, Simd, Width};
use crate::memory::{self, L2_BASE, L2_SIZE, Memory};
use crate::timing;

/// The fabric controller's index among the cores.
pub const FC: usize = 8;

/// What a core is doing.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum State {
    /// not started (cluster cores until fetch enable)
    Off,
    /// issuing
    Run,
    /// asleep at a hardware barrier
    Barrier(u8),
    /// asleep in `wfi`
    Wfi,
}

/// A hardware loop's registers.
#[derive(Clone, Copy, Debug, Default)]
struct HwLoop {
    start: u32,
    end: u32,
    count: u32,
}

/// One RI5CY core.
#[derive(Clone, Debug)]
pub struct Core {
    /// 0-7 the cluster's cores, 8 the fabric controller
    pub id: usize,
    /// mhartid: cluster id << 5 | core id
    pub hartid: u32,
    /// program counter
    pub pc: u32,
    /// registers
    pub x: [u32; 32],
    /// when each register's value is available
    ready: [u64; 32],
    /// the next cycle it may issue
    pub time: u64,
    /// what it is doing
    pub state: State,
    loops: [HwLoop; 2],
    /// the 16-byte lines its private fetch buffer (L0) holds, most recent first
    l0: [u32; timing::L0_LINES],
    /// resume past a breakpoint once
    skip_hook: bool,
    /// instructions retired
    pub instret: u64,
    /// PCER, PCMR and the cycle counter PCCR0 (which stops while the core sleeps)
    pcer: u32,
    pcmr: u32,
    pccr0: u64,
    pccr0_since: Option<u64>,
    /// when it went to sleep
    sleep_start: u64,
    /// machine CSRs kept as plain storage (mstatus, mie, mtvec, mscratch, mepc, mcause, mtval)
    mcsr: [u32; 7],
}

impl Core {
    fn new(id: usize) -> Core {
        let mut x = [timing::RESET_PATTERN; 32];
        x[0] = 0;
        Core {
            id,
            hartid: if id == FC { 32 << 5 } else { id as u32 },
            pc: 0,
            x,
            ready: [0; 32],
            time: 0,
            state: State::Off,
            loops: [HwLoop::default(); 2],
            l0: [u32::MAX; timing::L0_LINES],
            skip_hook: false,
            instret: 0,
            pcer: 0,
            pcmr: 0,
            pccr0: 0,
            pccr0_since: None,
            sleep_start: 0,
            mcsr: [0; 7],
        }
    }

    fn name(&self) -> String {
        core_name(self.id)
    }

    fn counting(&self) -> bool {
        self.pcmr & 1 != 0 && self.pcer & 1 != 0
    }

    /// Settles PCCR0 at `t`; `awake` says whether it counts from `t` on.
    fn settle_pccr(&mut self, t: u64, awake: bool) {
        if let Some(s) = self.pccr0_since.take() {
            self.pccr0 += t.saturating_sub(s);
        }
        if awake && self.counting() {
            self.pccr0_since = Some(t);
        }
    }

    fn sleep(&mut self, state: State, t: u64) {
        self.settle_pccr(t, false);
        self.state = state;
        self.sleep_start = t;
    }

    fn wake(&mut self, at: u64) {
        self.state = State::Run;
        self.time = at;
        self.settle_pccr(at, true);
    }

    fn set(&mut self, rd: u8, v: u32, ready: u64) {
        if rd != 0 {
            self.x[rd as usize] = v;
            self.ready[rd as usize] = ready;
        }
    }
}

/// Why `run` returned.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Stop {
    /// the program wrote the exit register
    Exit {
        /// its exit code
        code: u32,
    },
    /// a core reached a breakpoint (it executes the instruction when run resumes)
    Break {
        /// which core
        core: usize,
        /// the breakpoint's address
        pc: u32,
    },
}

/// The result of a memory access attempt.
enum Access {
    /// the bank is taken this cycle: try again next cycle
    Retry,
    /// the core sleeps (a barrier wait)
    Sleep(State),
    /// done: the value (loads), when the core may issue again and when the value is usable
    Done { value: u32, next: u64, ready: u64 },
}

/// Everything but the cores.
struct Sys {
    mem: Memory,
    /// decoded instructions of L2, per halfword
    decoded: Vec<Insn>,
    hooks: Vec<u32>,
    hit: Option<usize>,
    fetch_enable: u32,
    boot: [u32; 8],
    starting: Vec<(usize, u64)>,
    icache: Icache,
    barriers: [Barrier; BARRIERS],
    event_mask: [u32; 8],
    mchan: Mchan,
    /// the micro-DMA's HyperBus channel and the HyperRAM and HyperFlash
    hyper: Hyper,
    timer: Timer,
    /// when the cluster's L2 port is next free, in sixteenths of a cycle
    l2_port: u64,
    /// when each of the icache's read banks is next free, in sixteenths of a cycle
    icache_banks: [u64; timing::ICACHE_BANKS as usize],
    /// the cycle each TCDM bank was last granted
    banks: [u64; timing::TCDM_BANKS as usize],
    stdout: Vec<u8>,
    exit: Option<u32>,
    /// cluster-control registers kept as plain storage
    cluster_regs: [u32; 32],
    /// where an unwoken wake list goes (cores the last barrier woke)
    wakes: Vec<(usize, u64)>,
}

/// GAP8 with an ELF loaded.
pub struct Machine {
    /// the ELF
    pub image: Image,
    cores: Vec<Core>,
    sys: Sys,
    /// the current cycle
    pub cycle: u64,
}

const CLUSTER_CTRL: u32 = 0x1020_0000;
const TIMER: u32 = 0x1020_0400;
const ICACHE_CTRL: u32 = 0x1020_1400;
const EU_DEMUX: u32 = 0x1020_4000;
const MCHAN_DEMUX: u32 = 0x1020_4400;
const STDOUT: u32 = 0x1A11_0000;
const STDOUT_END: u32 = 0x1A11_2000;
const EXIT: u32 = 0x1A10_40A0;

impl Machine {
    /// Loads `bytes` (the ELF at `path`, for messages): segments into their memories, the
    /// fabric controller at the entry point, the cluster cores off until fetch enable.
    pub fn load(path: &str, bytes: &[u8]) -> Result<Machine, SimError> {
        let image = Image::parse(path, bytes)?;
        let l2_end = image
            .segments
            .iter()
            .filter(|s| s.addr >= L2_BASE)
            .map(|s| s.addr + s.mem_size)
            .max()
            .unwrap_or(L2_BASE);
        let mut mem = Memory::new(l2_end);
        for s in &image.segments {
            let dst = mem
                .slice_mut(s.addr, s.data.len() as u32, false)
                .ok_or_else(|| SimError::Elf {
                    path: path.into(),
                    msg: format!("segment at 0x{:08x} does not fit its memory", s.addr),
                })?;
            dst.copy_from_slice(&s.data);
        }
        let mut cores: Vec<Core> = (0..=FC).map(Core::new).collect();
        cores[FC].pc = image.entry;
        cores[FC].state = State::Run;
        Ok(Machine {
            image,
            cores,
            sys: Sys {
                mem,
                decoded: vec![Insn::UNDECODED; (L2_SIZE / 2) as usize],
                hooks: Vec::new(),
                hit: None,
                fetch_enable: 0,
                boot: [0; 8],
                starting: Vec::new(),
                icache: Icache::default(),
                barriers: [Barrier::default(); BARRIERS],
                event_mask: [0; 8],
                mchan: Mchan::default(),
                hyper: Hyper::default(),
                timer: Timer::default(),
                l2_port: 0,
                icache_banks: [0; timing::ICACHE_BANKS as usize],
                banks: [u64::MAX; timing::TCDM_BANKS as usize],
                stdout: Vec::new(),
                exit: None,
                cluster_regs: [0; 32],
                wakes: Vec::new(),
            },
            cycle: 0,
        })
    }

    /// Reads `len` bytes at `addr` (as the fabric controller sees memory).
    pub fn read(&self, addr: u32, len: u32) -> Option<&[u8]> {
        self.sys.mem.slice(addr, len, false)
    }

    /// Writes `bytes` at `addr`; false if that is not memory.
    pub fn write(&mut self, addr: u32, bytes: &[u8]) -> bool {
        match self.sys.mem.slice_mut(addr, bytes.len() as u32, false) {
            Some(d) => {
                d.copy_from_slice(bytes);
                self.sys.invalidate(addr, bytes.len() as u32);
                true
            }
            None => false,
        }
    }

    /// The word at `addr`.
    pub fn read_u32(&self, addr: u32) -> Option<u32> {
        self.read(addr, 4)
            .map(|b| u32::from_le_bytes([b[0], b[1], b[2], b[3]]))
    }

    /// Stops every core that reaches `addr` (see [`Stop::Break`]).
    pub fn add_breakpoint(&mut self, addr: u32) {
        self.sys.hooks.push(addr);
        self.sys.invalidate(addr, 2);
    }

    /// Register `r` of core `core`.
    pub fn reg(&self, core: usize, r: usize) -> u32 {
        self.cores[core].x[r]
    }

    /// What the program printed.
    pub fn stdout(&self) -> &[u8] {
        &self.sys.stdout
    }

    /// Instructions retired by every core.
    pub fn instructions(&self) -> u64 {
        self.cores.iter().map(|c| c.instret).sum()
    }

    /// Instruction cache refills so far.
    pub fn icache_misses(&self) -> u64 {
        self.sys.icache.misses
    }

    /// `len` bytes of the HyperRAM at `addr` (what the micro-DMA wrote there), if in it.
    pub fn hyperram(&self, addr: u32, len: u32) -> Option<Vec<u8>> {
        self.sys.hyper.ram(addr, len)
    }

    /// Micro-DMA transfers completed and the bytes they moved.
    pub fn micro_dma(&self) -> (u64, u64) {
        (self.sys.hyper.transfers, self.sys.hyper.bytes)
    }

    /// The cluster timer's count (cluster cycles while enabled).
    pub fn timer(&self) -> u64 {
        self.sys.timer.count(self.cycle)
    }

    /// Runs until the program exits or a core reaches a breakpoint; a run past cycle `limit`,
    /// or one where every core waits on something that never comes, is an error saying what
    /// every core was doing.
    pub fn run(&mut self, limit: u64) -> Result<Stop, SimError> {
        loop {
            if let Some(code) = self.sys.exit {
                return Ok(Stop::Exit { code });
            }
            let next = self
                .cores
                .iter()
                .filter(|c| c.state == State::Run)
                .map(|c| c.time)
                .min()
                .unwrap_or(u64::MAX)
                .min(self.sys.mchan.next_event())
                .min(self.sys.hyper.next_event())
                .min(
                    self.sys
                        .starting
                        .iter()
                        .map(|s| s.1)
                        .min()
                        .unwrap_or(u64::MAX),
                );
            if next == u64::MAX {
                return Err(self.hang("every core waits and nothing is in flight (a deadlock)"));
            }
            if next > limit {
                self.cycle = limit;
                return Err(self.hang(&format!("no exit within the limit of {limit} cycles")));
            }
            let t = next;
            self.cycle = t;
            self.sys.advance(t, &mut self.cores)?;
            let first = (t % 8) as usize;
            for k in 0..=8 {
                let c = if k < 8 { (first + k) % 8 } else { FC };
                if self.cores[c].state != State::Run || self.cores[c].time != t {
                    continue;
                }
                self.sys.step(&mut self.cores[c], t, &self.image)?;
                for (w, at) in std::mem::take(&mut self.sys.wakes) {
                    self.cores[w].wake(at);
                }
                if let Some(core) = self.sys.hit.take() {
                    return Ok(Stop::Break {
                        core,
                        pc: self.cores[core].pc,
                    });
                }
                if self.sys.exit.is_some() {
                    break;
                }
            }
        }
    }

    /// A hang or deadlock, with what every core was doing.
    fn hang(&self, why: &str) -> SimError {
        let mut cores = String::new();
        for c in &self.cores {
            let doing = match c.state {
                State::Off => "off (fetch enable not set)".to_string(),
                State::Run => "running".to_string(),
                State::Wfi => "asleep in wfi".to_string(),
                State::Barrier(b) => {
                    let bar = &self.sys.barriers[b as usize];
                    format!(
                        "asleep at hardware barrier {b} (arrived 0x{:02x} of trigger mask 0x{:02x})",
                        bar.arrived, bar.trigger_mask
                    )
                }
            };
            cores.push_str(&format!(
                "  core {:>2}: pc 0x{:08x}{} {doing}\n",
                c.name(),
                c.pc,
                func_suffix(&self.image, c.pc)
            ));
        }
        SimError::Hang {
            why: why.into(),
            cycles: self.cycle,
            cores,
        }
    }
}

/// "fc" or the cluster core's number.
fn core_name(id: usize) -> String {
    if id == FC {
        "fc".into()
    } else {
        id.to_string()
    }
}

/// " (function+0xoff)" for `pc`, or nothing.
fn func_suffix(image: &Image, pc: u32) -> String {
    image
        .function_at(pc)
        .map_or(String::new(), |(f, off)| format!(" ({f}+0x{off:x})"))
}

impl Sys {
    fn invalidate(&mut self, addr: u32, len: u32) {
        if addr.wrapping_add(len) > L2_BASE && addr < L2_BASE + L2_SIZE {
            let from = (addr.saturating_sub(L2_BASE + 2) / 2) as usize;
            let to = (((addr + len - L2_BASE) / 2) as usize + 1).min(self.decoded.len());
            for d in &mut self.decoded[from.min(to)..to] {
                *d = Insn::UNDECODED;
            }
        }
    }

    /// Completes what is due at cycle `t`: DMA transfers, cores being started.
    fn advance(&mut self, t: u64, cores: &mut [Core]) -> Result<(), SimError> {
        while self.hyper.next_event() <= t {
            match self.hyper.complete(&mut self.mem) {
                Ok(Some((addr, len))) => self.invalidate(addr, len),
                Ok(None) => {}
                Err((tr, why)) => {
                    return Err(SimError::Fault {
                        core: format!("{} (micro-DMA)", core_name(tr.by.0)),
                        pc: tr.by.1,
                        func: String::new(),
                        what: "micro-DMA transfer",
                        addr: tr.l2,
                        bytes: tr.size,
                        why,
                    });
                }
            }
        }
        while self.mchan.next_event() <= t {
            let tr = self.mchan.flight.remove(0);
            let (src, dst) = if tr.to_l1 {
                (tr.ext, tr.loc)
            } else {
                (tr.loc, tr.ext)
            };
            let len = tr.len.max(1);
            let mut off = 0;
            while off < tr.size {
                let n = len.min(tr.size - off);
                let line = off / len;
                let ext_at = tr.ext.wrapping_add(line * tr.stride + off % len);
                let loc_at = tr.loc.wrapping_add(off);
                let (s, d) = if tr.to_l1 {
                    (ext_at, loc_at)
                } else {
                    (loc_at, ext_at)
                };
                let data = self.mem.slice(s, n, true).map(<[u8]>::to_vec);
                let ok = match data {
                    Some(data) => match self.mem.slice_mut(d, n, true) {
                        Some(out) => {
                            out.copy_from_slice(&data);
                            true
                        }
                        None => false,
                    },
                    None => false,
                };
                if !ok {
                    let (core, pc) = tr.by;
                    return Err(SimError::Fault {
                        core: format!("{core} (mchan)"),
                        pc,
                        func: String::new(),
                        what: "cluster-DMA copy",
                        addr: if self.mem.slice(s, n, true).is_none() {
                            s
                        } else {
                            d
                        },
                        bytes: n,
                        why: format!(
                            "outside L1 and L2 (a transfer of {} bytes from 0x{src:08x} to 0x{dst:08x})",
                            tr.size
                        ),
                    });
                }
                self.invalidate(d, n);
                off += n;
            }
            self.mchan.busy[tr.counter] -= 1;
        }
        let (due, later): (Vec<_>, Vec<_>) = self.starting.iter().partition(|s| s.1 <= t);
        self.starting = later;
        for (c, at) in due {
            let core = &mut cores[c];
            core.pc = (self.boot[c] & !0xFF) + 0x80;
            core.state = State::Run;
            core.time = at;
        }
        Ok(())
    }

    /// The instruction at `pc`, decoded (and cached for L2).
    fn insn_at(&mut self, core: &Core, image: &Image) -> Result<Insn, SimError> {
        let pc = core.pc;
        let slot = pc.wrapping_sub(L2_BASE);
        let cached = slot < L2_SIZE && pc & 1 == 0;
        if cached {
            let i = self.decoded[(slot / 2) as usize];
            if i.op != Op::Undecoded {
                return Ok(i);
            }
        }
        let fault = |why: &str, bytes| SimError::Fault {
            core: core.name(),
            pc,
            func: func_suffix(image, pc),
            what: "instruction fetch",
            addr: pc,
            bytes,
            why: why.into(),
        };
        if pc & 1 != 0 {
            return Err(fault("a misaligned pc", 2));
        }
        let cluster = core.id != FC;
        let lo = self
            .mem
            .slice(pc, 2, cluster)
            .ok_or_else(|| fault("outside every memory", 2))?;
        let lo = u16::from_le_bytes([lo[0], lo[1]]);
        let (word, len) = if lo & 3 == 3 {
            let b = self
                .mem
                .slice(pc, 4, cluster)
                .ok_or_else(|| fault("outside every memory", 4))?;
            (u32::from_le_bytes([b[0], b[1], b[2], b[3]]), 4)
        } else {
            (isa::expand_compressed(lo).unwrap_or(0), 2)
        };
        let decoded = if word == 0 { None } else { isa::decode(word) };
        let mut i = decoded.ok_or_else(|| SimError::IllegalInstruction {
            core: core.name(),
            pc,
            func: func_suffix(image, pc),
            encoding: if len == 2 { lo as u32 } else { word },
        })?;
        i.len = len;
        i.hook = self.hooks.contains(&pc);
        if cached {
            self.decoded[(slot / 2) as usize] = i;
        }
        Ok(i)
    }

    /// Whether a cluster core's instruction at its pc is fetched by cycle `t`; if not, the core
    /// waits until it is. With the icache on: from the core's private line buffer (L0), else
    /// through the shared cache's banks (and a refill on a miss). With it off, every new 32-bit
    /// fetch word comes from L2 (the buffer is part of the cache).
    fn fetched(&mut self, core: &mut Core, t: u64) -> bool {
        let pc = core.pc;
        let at = if self.icache.enabled {
            let line = pc >> 4;
            if core.l0[0] == line {
                return true;
            }
            if let Some(k) = core.l0.iter().position(|&l| l == line) {
                core.l0[..=k].rotate_right(1);
                return true;
            }
            core.l0.rotate_right(1);
            core.l0[0] = line;
            let bank = &mut self.icache_banks[(line % timing::ICACHE_BANKS) as usize];
            let start16 = (t * 16).max(*bank);
            *bank = start16 + timing::ICACHE_BANK_SERVICE_16THS;
            self.icache.fetch(line, start16.div_ceil(16))
        } else {
            let line = pc >> 4 | 1 << 31;
            if core.l0[0] == line {
                return true;
            }
            core.l0[0] = line;
            self.l2_port_access(t) + timing::UNCACHED_FETCH
        };
        if at > t {
            core.time = at;
            return false;
        }
        true
    }

    /// The cycle an L2 access from the cluster at `t` starts, through the shared port.
    fn l2_port_access(&mut self, t: u64) -> u64 {
        let start16 = (t * 16).max(self.l2_port);
        self.l2_port = start16 + timing::L2_PORT_OCCUPANCY_16THS;
        start16.div_ceil(16)
    }

    /// Executes one instruction of `core` at cycle `t` (or stalls it).
    fn step(&mut self, core: &mut Core, t: u64, image: &Image) -> Result<(), SimError> {
        let pc = core.pc;
        if core.id != FC && !self.fetched(core, t) {
            return Ok(());
        }
        let i = self.insn_at(core, image)?;
        if i.hook {
            if core.skip_hook {
                core.skip_hook = false;
            } else {
                core.skip_hook = true;
                self.hit = Some(core.id);
                return Ok(());
            }
        }
        // the scoreboard: wait for the operands
        let mut wait = t;
        if i.reads & 1 != 0 {
            wait = wait.max(core.ready[i.rs1 as usize]);
        }
        if i.reads & 2 != 0 {
            wait = wait.max(core.ready[i.rs2 as usize]);
        }
        if i.reads & 4 != 0 {
            wait = wait.max(core.ready[i.rd as usize]);
        }
        if wait > t {
            core.time = wait;
            return Ok(());
        }
        let (a, r2, d) = (
            core.x[i.rs1 as usize],
            core.x[i.rs2 as usize & 31],
            core.x[i.rd as usize],
        );
        let b = if i.rs2 == IMM { i.imm as u32 } else { r2 };
        let mut next_pc = pc.wrapping_add(i.len as u32);
        let mut next = t + timing::ISSUE;
        let mut redirected = false;
        match i.op {
            Op::Undecoded => unreachable!("insn_at decodes"),
            Op::Lui => core.set(i.rd, i.imm as u32, t + 1),
            Op::Auipc => core.set(i.rd, pc.wrapping_add(i.imm as u32), t + 1),
            Op::Jal => {
                core.set(i.rd, next_pc, t + 1);
                next_pc = pc.wrapping_add(i.imm as u32);
                next = t + timing::JUMP;
                redirected = true;
            }
            Op::Jalr => {
                let target = a.wrapping_add(i.imm as u32) & !1;
                core.set(i.rd, next_pc, t + 1);
                next_pc = target;
                next = t + timing::JUMP;
                redirected = true;
            }
            Op::Branch | Op::BranchImm => {
                let rhs = if i.op == Op::BranchImm {
                    i.imm2 as u32
                } else {
                    r2
                };
                let cond =
                    [Cond::Eq, Cond::Ne, Cond::Lt, Cond::Ge, Cond::Ltu, Cond::Geu][i.func as usize];
                let taken = match cond {
                    Cond::Eq => a == rhs,
                    Cond::Ne => a != rhs,
                    Cond::Lt => (a as i32) < (rhs as i32),
                    Cond::Ge => (a as i32) >= (rhs as i32),
                    Cond::Ltu => a < rhs,
                    Cond::Geu => a >= rhs,
                };
                if taken {
                    next_pc = pc.wrapping_add(i.imm as u32);
                    next = t + timing::BRANCH_TAKEN;
                    redirected = true;
                }
            }
            Op::Load | Op::LoadRr | Op::LoadPost | Op::LoadRrPost => {
                let offset = match i.op {
                    Op::Load => i.imm as u32,
                    Op::LoadRr => r2,
                    _ => 0,
                };
                let addr = a.wrapping_add(offset);
                let w = Width::of(&i);
                match self.access(core, image, addr, w, None, t)? {
                    Access::Retry => {
                        core.time = t + 1;
                        return Ok(());
                    }
                    Access::Sleep(state) => {
                        // the wait's value: the barrier's event bit
                        core.set(i.rd, 1 << 16, t + 1);
                        core.pc = next_pc;
                        core.instret += 1;
                        core.sleep(state, t);
                        return Ok(());
                    }
                    Access::Done {
                        value,
                        next: n,
                        ready,
                    } => {
                        if matches!(i.op, Op::LoadPost | Op::LoadRrPost) {
                            let inc = if i.op == Op::LoadPost {
                                i.imm as u32
                            } else {
                                r2
                            };
                            core.set(i.rs1, a.wrapping_add(inc), t + 1);
                        }
                        let v = match w {
                            Width::B => value as u8 as i8 as i32 as u32,
                            Width::H => value as u16 as i16 as i32 as u32,
                            _ => value,
                        };
                        core.set(i.rd, v, ready);
                        next = n;
                    }
                }
            }
            Op::Store | Op::StoreRr | Op::StorePost | Op::StoreRrPost => {
                let offset = match i.op {
                    Op::Store => i.imm as u32,
                    Op::StoreRr => d,
                    _ => 0,
                };
                let addr = a.wrapping_add(offset);
                let value = r2;
                match self.access(core, image, addr, Width::of(&i), Some(value), t)? {
                    Access::Retry => {
                        core.time = t + 1;
                        return Ok(());
                    }
                    Access::Sleep(_) => unreachable!("stores do not sleep"),
                    Access::Done { next: n, .. } => next = n,
                }
                if matches!(i.op, Op::StorePost | Op::StoreRrPost) {
                    let inc = if i.op == Op::StorePost {
                        i.imm as u32
                    } else {
                        d
                    };
                    core.set(i.rs1, a.wrapping_add(inc), t + 1);
                }
            }
            Op::Alu => {
                let op = Alu::of(&i);
                let v = alu::alu(op, a, b);
                match op {
                    Alu::Mul => core.set(i.rd, v, t + timing::MUL_LATENCY),
                    Alu::Mulh | Alu::Mulhsu | Alu::Mulhu => {
                        next = t + timing::MULH;
                        core.set(i.rd, v, next);
                    }
                    Alu::Div | Alu::Divu | Alu::Rem | Alu::Remu => {
                        let signed = matches!(op, Alu::Div | Alu::Rem);
                        next = t + timing::divide(b, signed);
                        core.set(i.rd, v, next);
                    }
                    _ => core.set(i.rd, v, t + 1),
                }
            }
            Op::Mac => {
                let p = a.wrapping_mul(b);
                let v = if i.func == 0 {
                    d.wrapping_add(p)
                } else {
                    d.wrapping_sub(p)
                };
                core.set(i.rd, v, t + timing::MUL_LATENCY);
            }
            Op::MulN => {
                let v = alu::mul_n(i.func, a, r2, d, i.imm as u32);
                core.set(i.rd, v, t + timing::MUL_LATENCY);
            }
            Op::AddN => {
                let v = if i.func & 8 != 0 {
                    alu::add_n(i.func, d, a, r2 & 31)
                } else {
                    alu::add_n(i.func, a, r2, i.imm as u32)
                };
                core.set(i.rd, v, t + 1);
            }
            Op::Bits => {
                let op = Bits::of(&i);
                let operand = if i.rs2 == IMM {
                    i.imm as u32
                } else if matches!(op, Bits::Clip | Bits::Clipu) {
                    r2 | alu::REGISTER_BOUND
                } else {
                    // register forms: size - 1 in bits 9..5, position in bits 4..0
                    r2 & 0x3FF
                };
                core.set(i.rd, alu::bits(op, a, operand, d), t + 1);
            }
            Op::Simd => {
                let v = alu::simd(Simd::of(&i), Lanes::of(&i), a, b, d);
                core.set(i.rd, v, t + 1);
            }
            Op::HwLoop => {
                let l = &mut core.loops[i.rd as usize & 1];
                let half = |v: i32| pc.wrapping_add((v as u32) << 1);
                match i.func {
                    0 => l.start = half(i.imm),
                    1 => l.end = half(i.imm),
                    2 => l.count = a,
                    3 => l.count = i.imm as u32,
                    4 => {
                        l.start = next_pc;
                        l.end = half(i.imm);
                        l.count = a;
                    }
                    _ => {
                        l.start = next_pc;
                        l.end = half(i.imm2);
                        l.count = i.imm as u32;
                    }
                }
            }
            Op::Csr => {
                let v = self.csr(core, &i, a, t, image)?;
                core.set(i.rd, v, t + 1);
            }
            Op::Fence => {}
            Op::Wfi => {
                core.pc = next_pc;
                core.instret += 1;
                core.sleep(State::Wfi, t);
                return Ok(());
            }
            Op::Ecall | Op::Ebreak | Op::Mret => {
                return Err(SimError::IllegalInstruction {
                    core: core.name(),
                    pc,
                    func: func_suffix(image, pc),
                    encoding: match i.op {
                        Op::Ecall => 0x73,
                        Op::Ebreak => 0x0010_0073,
                        _ => 0x3020_0073,
                    },
                });
            }
        }
        // zero-overhead hardware loops: the instruction at a loop's end goes back to its start
        // (the end names the body's last instruction, as measured); the inner loop (0) first
        if !redirected {
            for l in &mut core.loops {
                if l.count > 0 && pc == l.end {
                    if l.count > 1 {
                        l.count -= 1;
                        next_pc = l.start;
                        break;
                    }
                    l.count = 0;
                }
            }
        }
        if redirected && !self.icache.enabled {
            // a taken branch or jump flushes the prefetch buffer
            core.l0[0] = u32::MAX;
        }
        core.pc = next_pc;
        core.time = next;
        core.instret += 1;
        Ok(())
    }

    /// A CSR instruction: reads the old value, writes the new one.
    fn csr(
        &mut self,
        core: &mut Core,
        i: &Insn,
        a: u32,
        t: u64,
        image: &Image,
    ) -> Result<u32, SimError> {
        let num = i.imm as u32;
        let operand = if i.func >= 5 { i.rs1 as u32 } else { a };
        let writes = matches!(i.func, 1 | 5) || i.rs1 != 0;
        let machine = |n: u32| match n {
            0x300 => Some(0),
            0x304 => Some(1),
            0x305 => Some(2),
            0x340 => Some(3),
            0x341 => Some(4),
            0x342 => Some(5),
            0x343 => Some(6),
            _ => None,
        };
        let old = match num {
            0xF14 => core.hartid,
            // RV32IMC
            0x301 => 0x4000_1104,
            0x7A0 => core.pcer,
            0x7A1 => core.pcmr,
            0x780 => {
                core.settle_pccr(t, true);
                core.pccr0 as u32
            }
            0x781 => core.instret as u32,
            0x7B0..=0x7B5 => {
                let l = &core.loops[((num - 0x7B0) / 3) as usize];
                [l.start, l.end, l.count][((num - 0x7B0) % 3) as usize]
            }
            n if machine(n).is_some() => core.mcsr[machine(n).unwrap_or(0)],
            _ => {
                return Err(SimError::IllegalInstruction {
                    core: core.name(),
                    pc: core.pc,
                    func: format!(
                        "{} (CSR 0x{num:03x} is not modeled)",
                        func_suffix(image, core.pc)
                    ),
                    encoding: (num << 20)
                        | (i.rs1 as u32) << 15
                        | (i.func as u32) << 12
                        | (i.rd as u32) << 7
                        | 0x73,
                });
            }
        };
        if writes {
            let new = match i.func & 3 {
                1 => operand,
                2 => old | operand,
                _ => old & !operand,
            };
            match num {
                0x7A0 => {
                    core.settle_pccr(t, false);
                    core.pcer = new;
                    core.settle_pccr(t, true);
                }
                0x7A1 => {
                    core.settle_pccr(t, false);
                    core.pcmr = new;
                    core.settle_pccr(t, true);
                }
                0x780 => {
                    core.pccr0_since = None;
                    core.pccr0 = new as u64;
                    core.settle_pccr(t, true);
                }
                0x7B0..=0x7B5 => {
                    let l = &mut core.loops[((num - 0x7B0) / 3) as usize];
                    *[&mut l.start, &mut l.end, &mut l.count][((num - 0x7B0) % 3) as usize] = new;
                }
                n if machine(n).is_some() => core.mcsr[machine(n).unwrap_or(0)] = new,
                _ => {}
            }
        }
        Ok(old)
    }

    /// A load (`store` None) or store of width `w` at `addr` by `core` at cycle `t`.
    fn access(
        &mut self,
        core: &mut Core,
        image: &Image,
        addr: u32,
        w: Width,
        store: Option<u32>,
        t: u64,
    ) -> Result<Access, SimError> {
        let bytes = w.bytes();
        let cluster = core.id != FC;
        let what = if store.is_some() { "store" } else { "load" };
        let (id, pc) = (core.id, core.pc);
        let fault = |why: String| SimError::Fault {
            core: core_name(id),
            pc,
            func: func_suffix(image, pc),
            what,
            addr,
            bytes,
            why,
        };
        let in_l1 = (cluster && addr < memory::L1_SIZE)
            || (memory::L1_BASE..memory::L1_BASE + memory::L1_SIZE).contains(&addr);
        let crosses = (addr & 3) + bytes > 4;
        let (next, ready) = if in_l1 {
            let bank = ((addr >> 2) % timing::TCDM_BANKS) as usize;
            let bank2 = (((addr + bytes - 1) >> 2) % timing::TCDM_BANKS) as usize;
            if self.banks[bank] == t || self.banks[bank2] == t {
                return Ok(Access::Retry);
            }
            self.banks[bank] = t;
            self.banks[bank2] = t;
            if crosses {
                (t + timing::MISALIGNED_L1, t + timing::MISALIGNED_L1 + 1)
            } else {
                (t + timing::ISSUE, t + timing::LOAD_USE)
            }
        } else if (L2_BASE..L2_BASE + memory::L2_SIZE + memory::EXT_SIZE).contains(&addr) {
            if !cluster {
                (t + timing::FC_MEMORY, t + timing::FC_MEMORY + 1)
            } else {
                let start = self.l2_port_access(t);
                let cost = if crosses && store.is_none() {
                    timing::L2_MISALIGNED
                } else {
                    timing::L2_ACCESS
                };
                (start + cost, start + cost + 1)
            }
        } else if (memory::FC_TCDM_BASE..memory::FC_TCDM_BASE + memory::FC_TCDM_SIZE)
            .contains(&addr)
        {
            (t + timing::FC_MEMORY, t + timing::FC_MEMORY + 1)
        } else {
            return self.peripheral(core, addr, bytes, store, t).map_err(fault);
        };
        let mem = self.mem.slice_mut(addr, bytes, cluster).ok_or_else(|| {
            fault("outside the memory the ELF has (past its external region)".into())
        })?;
        let value = match store {
            Some(v) => {
                mem.copy_from_slice(&v.to_le_bytes()[..bytes as usize]);
                self.invalidate(addr, bytes);
                0
            }
            None => {
                let mut b = [0u8; 4];
                b[..bytes as usize].copy_from_slice(mem);
                u32::from_le_bytes(b)
            }
        };
        Ok(Access::Done { value, next, ready })
    }

    /// An access to a peripheral register; the error says why it is refused.
    fn peripheral(
        &mut self,
        core: &mut Core,
        addr: u32,
        bytes: u32,
        store: Option<u32>,
        t: u64,
    ) -> Result<Access, String> {
        let done = |value| {
            Ok(Access::Done {
                value,
                next: t + timing::PERIPHERAL,
                ready: t + timing::PERIPHERAL + 1,
            })
        };
        let c = core.id;
        if (STDOUT..STDOUT_END).contains(&addr) {
            return match store {
                Some(v) => {
                    self.stdout.push(v as u8);
                    done(0)
                }
                None => Err("stdout is write-only".into()),
            };
        }
        if addr == EXIT {
            return match store {
                Some(v) => {
                    self.exit = Some(v & 0x7FFF_FFFF);
                    done(0)
                }
                None => done(0),
            };
        }
        if (hyper::UDMA_BASE..hyper::UDMA_BASE + 0x800).contains(&addr) {
            if bytes != 4 || addr & 3 != 0 {
                return Err("a peripheral register takes aligned word accesses".into());
            }
            // the SoC's peripherals are a bus away from the cluster: an L2 access's time
            let cost = if c == FC {
                timing::FC_MEMORY
            } else {
                timing::L2_ACCESS
            };
            let value = self.hyper.access(addr, store, t, (c, core.pc))?;
            return Ok(Access::Done {
                value,
                next: t + cost,
                ready: t + cost + 1,
            });
        }
        let known = (CLUSTER_CTRL..CLUSTER_CTRL + 0x80).contains(&addr)
            || (TIMER..TIMER + 0x40).contains(&addr)
            || (ICACHE_CTRL..ICACHE_CTRL + 0x40).contains(&addr)
            || (c < 8 && (EU_DEMUX..EU_DEMUX + 0x400).contains(&addr))
            || (c < 8 && (MCHAN_DEMUX..MCHAN_DEMUX + 8).contains(&addr));
        if !known {
            return Err("no memory or modeled peripheral is there".into());
        }
        if bytes != 4 || addr & 3 != 0 {
            return Err("a peripheral register takes aligned word accesses".into());
        }
        let off = addr.wrapping_sub(CLUSTER_CTRL);
        if off < 0x80 {
            return match (off, store) {
                (0x08, Some(v)) => {
                    let new = v & !self.fetch_enable & 0xFF;
                    self.fetch_enable |= v & 0xFF;
                    for k in 0..8 {
                        if new >> k & 1 != 0 {
                            self.starting.push((k, t + 1));
                        }
                    }
                    done(0)
                }
                (0x08, None) => done(self.fetch_enable),
                (0x40..=0x5C, Some(v)) => {
                    self.boot[((off - 0x40) / 4) as usize] = v;
                    done(0)
                }
                (0x40..=0x5C, None) => done(self.boot[((off - 0x40) / 4) as usize]),
                (_, Some(v)) => {
                    self.cluster_regs[(off / 4) as usize] = v;
                    done(0)
                }
                (_, None) => done(self.cluster_regs[(off / 4) as usize]),
            };
        }
        if (TIMER..TIMER + 0x40).contains(&addr) {
            return match (addr - TIMER, store) {
                (0x00, Some(v)) => {
                    self.timer.configure(v, t);
                    done(0)
                }
                (0x00, None) => done(self.timer.cfg),
                (0x08, None) => done(self.timer.count(t) as u32),
                (0x0C, None) => done((self.timer.count(t) >> 32) as u32),
                (o, _) => Err(format!("cluster timer register +0x{o:02x} is not modeled")),
            };
        }
        if (ICACHE_CTRL..ICACHE_CTRL + 0x40).contains(&addr) {
            return match (addr - ICACHE_CTRL, store) {
                (0x00, Some(v)) => {
                    self.icache.enabled = v != 0;
                    done(0)
                }
                (0x00, None) => done(if self.icache.enabled { u32::MAX } else { 0 }),
                (0x04, Some(_)) => {
                    self.icache.flush();
                    done(0)
                }
                (o, _) => Err(format!(
                    "instruction cache control register +0x{o:02x} is not modeled"
                )),
            };
        }
        if c < 8 && (EU_DEMUX..EU_DEMUX + 0x400).contains(&addr) {
            let off = addr - EU_DEMUX;
            return match (off, store) {
                (0x00, None) => done(self.event_mask[c]),
                (0x00, Some(v)) => {
                    self.event_mask[c] = v;
                    done(0)
                }
                (0x04, Some(v)) => {
                    self.event_mask[c] &= !v;
                    done(0)
                }
                (0x08, Some(v)) => {
                    self.event_mask[c] |= v;
                    done(0)
                }
                (0x200..=0x2FF, _) => {
                    let b = ((off - 0x200) / 0x20) as usize;
                    let bar = &mut self.barriers[b];
                    match (off & 0x1F, store) {
                        (0x00, Some(v)) => bar.trigger_mask = v,
                        (0x00, None) => return done(bar.trigger_mask),
                        (0x04, None) => return done(bar.arrived),
                        (0x0C, Some(v)) => bar.target_mask = v,
                        (0x0C, None) => return done(bar.target_mask),
                        (0x18 | 0x1C, None) => {
                            bar.arrived |= 1 << c;
                            if bar.trigger_mask != 0
                                && bar.arrived & bar.trigger_mask == bar.trigger_mask
                            {
                                bar.arrived = 0;
                                let targets = bar.target_mask | 1 << c;
                                self.fire_barrier(b, targets, c, t);
                            }
                            return Ok(Access::Sleep(State::Barrier(b as u8)));
                        }
                        (o, _) => {
                            return Err(format!(
                                "event unit barrier {b} register +0x{o:02x} is not modeled"
                            ));
                        }
                    }
                    done(0)
                }
                (o, _) => Err(format!("event unit register +0x{o:03x} is not modeled")),
            };
        }
        if c < 8 && (MCHAN_DEMUX..MCHAN_DEMUX + 8).contains(&addr) {
            return match (addr - MCHAN_DEMUX, store) {
                (0, None) => match self.mchan.allocate(c) {
                    Some(k) => done(k as u32),
                    None => Err("every mchan counter is allocated (a counter is freed by writing its bit to the status register)".into()),
                },
                (0, Some(v)) => {
                    self.mchan.push(c, core.pc, v, t);
                    done(0)
                }
                (4, None) => done(self.mchan.status()),
                (4, Some(v)) => {
                    self.mchan.allocated &= !v;
                    done(0)
                }
                _ => unreachable!("the range holds two registers"),
            };
        }
        Err("no memory or modeled peripheral is there".into())
    }

    /// Barrier `b` fires at cycle `t` (core `last` arrived last): the sleeping target cores,
    /// and the last one, resume after the wake latency.
    fn fire_barrier(&mut self, b: usize, targets: u32, last: usize, t: u64) {
        let _ = (b, last);
        for k in 0..8 {
            if targets >> k & 1 != 0 {
                self.wakes.push((k, t + timing::BARRIER_WAKE));
            }
        }
    }
}
