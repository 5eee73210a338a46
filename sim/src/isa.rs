//! Decoding: RV32IMC, Zicsr and GAP8's Xpulpv2 into one compact [`Insn`].
//!
//! The Xpulpv2 encodings are those of GreenWaves' GAP8 ISS (`isa_pulpv2.py` in gap_sdk's GVSoC,
//! the table the runtime's `.insn` encodings were checked against), the base ISA the RISC-V
//! unprivileged specification's. A word that is none of them decodes to `None`, and the
//! simulator stops naming the core, pc and encoding: it never guesses.

/// What an instruction does; the operands are in [`Insn`].
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[allow(missing_docs)]
pub enum Op {
    /// not decoded yet (the decode cache's empty slot)
    Undecoded,
    Lui,
    Auipc,
    Jal,
    Jalr,
    /// conditional branch: `func` is a [`Cond`]; `p.beqimm`/`p.bneimm` compare with `rs2` as a
    /// signed 5-bit immediate (`imm2`)
    Branch,
    BranchImm,
    /// load: `func` is the [`Width`]; address `rs1 + imm`, or `rs1 + x[rs2]` (`LoadRr`);
    /// post-increment forms add the offset to `rs1` after the access
    Load,
    LoadRr,
    LoadPost,
    LoadRrPost,
    /// store of `x[rs2]`: address `rs1 + imm`, `rs1 + x[rd]` (`StoreRr`), post-increment forms
    Store,
    StoreRr,
    StorePost,
    StoreRrPost,
    /// `func` is an [`Alu`] on `rs1` and `rs2` (or `imm` when `rs2` is [`IMM`])
    Alu,
    /// `p.mac` (`func` 0) / `p.msu` (1): `rd +/- rs1 * rs2`
    Mac,
    /// 16-bit multiplies and macs with normalisation (0x5B, funct3 0, 1, 4, 5): `func` bits:
    /// 1 signed, 2 high halves, 4 accumulate, 8 round; `imm` the shift
    MulN,
    /// add/sub with normalisation (0x5B, funct3 2, 3, 6, 7): `func` bits: 1 subtract, 2
    /// unsigned, 4 round, 8 register form (`rd = (rd +/- rs1) >> x[rs2]`); `imm` the shift
    AddN,
    /// `func` is a [`Bits`] operation: bit-fields with `imm` = (size - 1) << 5 | position
    /// (or taken from `x[rs2]`), clips, extends, counts
    Bits,
    /// packed SIMD (0x57): `func` the [`Simd`] operation, `mode` the [`Lanes`]
    Simd,
    /// hardware loop set-up: `func` 0 starti, 1 endi, 2 count, 3 counti, 4 setup, 5 setupi;
    /// `rd` the loop (0 or 1), `imm` the 12-bit field, `imm2` the 5-bit field
    HwLoop,
    /// CSR access: `func` is funct3 (1 rw, 2 rs, 3 rc, 5-7 the immediate forms), `imm` the CSR
    Csr,
    Fence,
    Ecall,
    Ebreak,
    Mret,
    Wfi,
}

/// `rs2` value meaning "the second operand is `imm`".
pub const IMM: u8 = 32;

/// One decoded instruction.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Insn {
    /// what it does
    pub op: Op,
    /// sub-operation (see [`Op`])
    pub func: u8,
    /// SIMD lane mode, load/store width, ...
    pub mode: u8,
    /// destination (also an input for accumulating forms)
    pub rd: u8,
    /// first source
    pub rs1: u8,
    /// second source, or [`IMM`]
    pub rs2: u8,
    /// bytes: 2 (compressed) or 4
    pub len: u8,
    /// a breakpoint is set on this instruction's address
    pub hook: bool,
    /// the registers it reads: 1 `rs1`, 2 `rs2`, 4 `rd` (for the pipeline's scoreboard)
    pub reads: u8,
    /// immediate
    pub imm: i32,
    /// second immediate (branch-immediate compare value, hardware loop's 5-bit field)
    pub imm2: i32,
}

impl Insn {
    /// The empty slot of the decode cache.
    pub const UNDECODED: Insn = Insn {
        op: Op::Undecoded,
        func: 0,
        mode: 0,
        rd: 0,
        rs1: 0,
        rs2: 0,
        len: 4,
        hook: false,
        reads: 0,
        imm: 0,
        imm2: 0,
    };

    fn new(op: Op) -> Insn {
        Insn {
            op,
            ..Insn::UNDECODED
        }
    }
}

/// Branch conditions.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[repr(u8)]
#[allow(missing_docs)]
pub enum Cond {
    Eq,
    Ne,
    Lt,
    Ge,
    Ltu,
    Geu,
}

/// Load and store widths (`Insn::mode`): bytes, and whether a load sign-extends.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[repr(u8)]
#[allow(missing_docs)]
pub enum Width {
    B,
    H,
    W,
    Bu,
    Hu,
}

impl Width {
    /// Bytes accessed.
    pub fn bytes(self) -> u32 {
        match self {
            Width::B | Width::Bu => 1,
            Width::H | Width::Hu => 2,
            Width::W => 4,
        }
    }

    fn from_u8(v: u8) -> Width {
        [Width::B, Width::H, Width::W, Width::Bu, Width::Hu][v as usize]
    }

    /// The width an `Insn::mode` holds.
    pub fn of(insn: &Insn) -> Width {
        Width::from_u8(insn.mode)
    }
}

/// Scalar ALU operations (RV32I/M and Xpulpv2's register-register ones).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[repr(u8)]
#[allow(missing_docs)]
pub enum Alu {
    Add,
    Sub,
    Sll,
    Slt,
    Sltu,
    Xor,
    Srl,
    Sra,
    Or,
    And,
    Mul,
    Mulh,
    Mulhsu,
    Mulhu,
    Div,
    Divu,
    Rem,
    Remu,
    Avgu,
    Slet,
    Sletu,
    Min,
    Minu,
    Max,
    Maxu,
    Ror,
    Abs,
}

const ALUS: [Alu; 27] = [
    Alu::Add,
    Alu::Sub,
    Alu::Sll,
    Alu::Slt,
    Alu::Sltu,
    Alu::Xor,
    Alu::Srl,
    Alu::Sra,
    Alu::Or,
    Alu::And,
    Alu::Mul,
    Alu::Mulh,
    Alu::Mulhsu,
    Alu::Mulhu,
    Alu::Div,
    Alu::Divu,
    Alu::Rem,
    Alu::Remu,
    Alu::Avgu,
    Alu::Slet,
    Alu::Sletu,
    Alu::Min,
    Alu::Minu,
    Alu::Max,
    Alu::Maxu,
    Alu::Ror,
    Alu::Abs,
];

impl Alu {
    /// The operation an `Insn::func` holds.
    pub fn of(insn: &Insn) -> Alu {
        ALUS[insn.func as usize]
    }
}

/// Xpulpv2 bit manipulation and clips (`Op::Bits`).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[repr(u8)]
#[allow(missing_docs)]
pub enum Bits {
    Extract,
    Extractu,
    Insert,
    Bclr,
    Bset,
    Ff1,
    Fl1,
    Clb,
    Cnt,
    Exths,
    Exthz,
    Extbs,
    Extbz,
    /// clip to a power of two given as an immediate (`p.clipi`), or to [-x[rs2]-1, x[rs2]]
    Clip,
    Clipu,
}

const BITS: [Bits; 15] = [
    Bits::Extract,
    Bits::Extractu,
    Bits::Insert,
    Bits::Bclr,
    Bits::Bset,
    Bits::Ff1,
    Bits::Fl1,
    Bits::Clb,
    Bits::Cnt,
    Bits::Exths,
    Bits::Exthz,
    Bits::Extbs,
    Bits::Extbz,
    Bits::Clip,
    Bits::Clipu,
];

impl Bits {
    /// The operation an `Insn::func` holds.
    pub fn of(insn: &Insn) -> Bits {
        BITS[insn.func as usize]
    }
}

/// Packed SIMD operations (`Op::Simd`), by the encoding's funct6 (bits 31..26).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[repr(u8)]
#[allow(missing_docs)]
pub enum Simd {
    Add,
    Sub,
    Avg,
    Avgu,
    Min,
    Minu,
    Max,
    Maxu,
    Srl,
    Sra,
    Sll,
    Or,
    Xor,
    And,
    Abs,
    Extract,
    Extractu,
    Insert,
    Dotup,
    Dotusp,
    Dotsp,
    Sdotup,
    Sdotusp,
    Sdotsp,
    Shuffle,
    /// `pv.shuffleI{k}.sci.b`: `Insn::imm` holds the whole 8-bit selector
    ShuffleI,
    Shuffle2,
    Pack,
    Packhi,
    Packlo,
    Cmpeq,
    Cmpne,
    Cmpgt,
    Cmpge,
    Cmplt,
    Cmple,
    Cmpgtu,
    Cmpgeu,
    Cmpltu,
    Cmpleu,
}

const SIMDS: [Simd; 40] = [
    Simd::Add,
    Simd::Sub,
    Simd::Avg,
    Simd::Avgu,
    Simd::Min,
    Simd::Minu,
    Simd::Max,
    Simd::Maxu,
    Simd::Srl,
    Simd::Sra,
    Simd::Sll,
    Simd::Or,
    Simd::Xor,
    Simd::And,
    Simd::Abs,
    Simd::Extract,
    Simd::Extractu,
    Simd::Insert,
    Simd::Dotup,
    Simd::Dotusp,
    Simd::Dotsp,
    Simd::Sdotup,
    Simd::Sdotusp,
    Simd::Sdotsp,
    Simd::Shuffle,
    Simd::ShuffleI,
    Simd::Shuffle2,
    Simd::Pack,
    Simd::Packhi,
    Simd::Packlo,
    Simd::Cmpeq,
    Simd::Cmpne,
    Simd::Cmpgt,
    Simd::Cmpge,
    Simd::Cmplt,
    Simd::Cmple,
    Simd::Cmpgtu,
    Simd::Cmpgeu,
    Simd::Cmpltu,
    Simd::Cmpleu,
];

impl Simd {
    /// The operation an `Insn::func` holds.
    pub fn of(insn: &Insn) -> Simd {
        SIMDS[insn.func as usize]
    }

    /// Whether the operation reads its destination (accumulates or inserts into it).
    pub fn reads_rd(self) -> bool {
        matches!(
            self,
            Simd::Sdotup
                | Simd::Sdotusp
                | Simd::Sdotsp
                | Simd::Insert
                | Simd::Shuffle2
                | Simd::Packhi
                | Simd::Packlo
        )
    }
}

/// How a SIMD instruction's lanes and second operand are formed (`Insn::mode`): funct3.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Lanes {
    /// 4 lanes of 8 bits (`.b`), else 2 of 16 (`.h`)
    pub bytes: bool,
    /// the second operand: 0 a vector, 1 a scalar replicated (`.sc`), 2 an immediate (`.sci`)
    pub operand: u8,
}

impl Lanes {
    /// The lane mode an `Insn::mode` holds.
    pub fn of(insn: &Insn) -> Lanes {
        Lanes {
            bytes: insn.mode & 1 != 0,
            operand: insn.mode >> 1,
        }
    }
}

fn bits(w: u32, lo: u32, n: u32) -> u32 {
    (w >> lo) & ((1u32 << n) - 1)
}

fn sext(v: u32, n: u32) -> i32 {
    ((v << (32 - n)) as i32) >> (32 - n)
}

fn i_imm(w: u32) -> i32 {
    (w as i32) >> 20
}

fn s_imm(w: u32) -> i32 {
    sext(bits(w, 7, 5) | bits(w, 25, 7) << 5, 12)
}

fn b_imm(w: u32) -> i32 {
    sext(
        bits(w, 8, 4) << 1 | bits(w, 25, 6) << 5 | bits(w, 7, 1) << 11 | bits(w, 31, 1) << 12,
        13,
    )
}

fn j_imm(w: u32) -> i32 {
    sext(
        bits(w, 21, 10) << 1 | bits(w, 20, 1) << 11 | bits(w, 12, 8) << 12 | bits(w, 31, 1) << 20,
        21,
    )
}

fn regs(op: Op, w: u32) -> Insn {
    Insn {
        rd: bits(w, 7, 5) as u8,
        rs1: bits(w, 15, 5) as u8,
        rs2: bits(w, 20, 5) as u8,
        ..Insn::new(op)
    }
}

/// Decodes one 32-bit instruction word (not a compressed one: see [`expand_compressed`]).
pub fn decode(w: u32) -> Option<Insn> {
    decode_fields(w).map(|mut i| {
        i.reads = sources(&i);
        i
    })
}

/// The registers `i` reads (see [`Insn::reads`]).
fn sources(i: &Insn) -> u8 {
    let rs2 = if i.rs2 == IMM { 0 } else { 2 };
    match i.op {
        Op::Jalr | Op::BranchImm | Op::Load | Op::LoadPost => 1,
        Op::Branch | Op::LoadRr | Op::LoadRrPost | Op::Store | Op::StorePost => 3,
        Op::StoreRr | Op::StoreRrPost | Op::Mac => 7,
        Op::Alu => 1 | rs2,
        Op::MulN => 3 | if i.func & 4 != 0 { 4 } else { 0 },
        Op::AddN => 3 | if i.func & 8 != 0 { 4 } else { 0 },
        Op::Bits => 1 | rs2 | if Bits::of(i) == Bits::Insert { 4 } else { 0 },
        Op::Simd => 1 | rs2 | if Simd::of(i).reads_rd() { 4 } else { 0 },
        Op::HwLoop if matches!(i.func, 2 | 4) => 1,
        Op::Csr if i.func <= 3 => 1,
        _ => 0,
    }
}

fn decode_fields(w: u32) -> Option<Insn> {
    let (funct3, funct7) = (bits(w, 12, 3), bits(w, 25, 7));
    let mut i = regs(Op::Undecoded, w);
    match w & 0x7F {
        0x37 => {
            i.op = Op::Lui;
            i.imm = (w & 0xFFFF_F000) as i32;
        }
        0x17 => {
            i.op = Op::Auipc;
            i.imm = (w & 0xFFFF_F000) as i32;
        }
        0x6F => {
            i.op = Op::Jal;
            i.imm = j_imm(w);
        }
        0x67 if funct3 == 0 => {
            i.op = Op::Jalr;
            i.imm = i_imm(w);
        }
        0x63 => {
            i.imm = b_imm(w);
            match funct3 {
                2 | 3 => {
                    i.op = Op::BranchImm;
                    i.func = (funct3 - 2) as u8;
                    i.imm2 = sext(bits(w, 20, 5), 5);
                }
                0 | 1 | 4..=7 => {
                    i.op = Op::Branch;
                    i.func = [0, 1, 0, 0, 2, 3, 4, 5][funct3 as usize];
                }
                _ => return None,
            }
        }
        0x03 => match funct3 {
            0..=2 | 4 | 5 => {
                i.op = Op::Load;
                i.mode = load_width(funct3)?;
                i.imm = i_imm(w);
            }
            7 => {
                i.op = Op::LoadRr;
                i.mode = rr_width(funct7)?;
            }
            6 => {
                // p.elw: a load that sleeps until the event unit answers; the ELF's event
                // waits are plain loads of the wait registers, which the same path handles
                i.op = Op::Load;
                i.mode = Width::W as u8;
                i.imm = i_imm(w);
            }
            _ => return None,
        },
        0x0B => match funct3 {
            0..=2 | 4 | 5 => {
                i.op = Op::LoadPost;
                i.mode = load_width(funct3)?;
                i.imm = i_imm(w);
            }
            7 => {
                i.op = Op::LoadRrPost;
                i.mode = rr_width(funct7)?;
            }
            _ => return None,
        },
        0x23 => match funct3 {
            0..=2 => {
                i.op = Op::Store;
                i.mode = store_width(funct3);
                i.imm = s_imm(w);
            }
            4..=6 if funct7 == 0 => {
                i.op = Op::StoreRr;
                i.mode = store_width(funct3 - 4);
            }
            _ => return None,
        },
        0x2B => match funct3 {
            0..=2 => {
                i.op = Op::StorePost;
                i.mode = store_width(funct3);
                i.imm = s_imm(w);
            }
            4..=6 if funct7 == 0 => {
                i.op = Op::StoreRrPost;
                i.mode = store_width(funct3 - 4);
            }
            _ => return None,
        },
        0x13 => {
            i.op = Op::Alu;
            i.imm = i_imm(w);
            i.rs2 = IMM;
            i.func = match funct3 {
                0 => Alu::Add,
                1 if funct7 == 0 => Alu::Sll,
                2 => Alu::Slt,
                3 => Alu::Sltu,
                4 => Alu::Xor,
                5 if funct7 == 0 => Alu::Srl,
                5 if funct7 == 0x20 => Alu::Sra,
                6 => Alu::Or,
                7 => Alu::And,
                _ => return None,
            } as u8;
            if matches!(funct3, 1 | 5) {
                i.imm &= 31;
            }
        }
        0x33 => return decode_op(w, i),
        0x5B => return decode_mul_add(w, i),
        0x57 => return decode_simd(w, i),
        0x7B => {
            if bits(w, 8, 4) != 0 {
                return None;
            }
            i.op = Op::HwLoop;
            i.func = funct3 as u8;
            if funct3 > 5 {
                return None;
            }
            i.rd = bits(w, 7, 1) as u8;
            i.imm = bits(w, 20, 12) as i32;
            i.imm2 = bits(w, 15, 5) as i32;
        }
        0x0F => i.op = Op::Fence,
        0x73 => match funct3 {
            0 => {
                i.op = match w {
                    0x0000_0073 => Op::Ecall,
                    0x0010_0073 => Op::Ebreak,
                    0x3020_0073 => Op::Mret,
                    0x1050_0073 => Op::Wfi,
                    _ => return None,
                }
            }
            4 => return None,
            _ => {
                i.op = Op::Csr;
                i.func = funct3 as u8;
                i.imm = bits(w, 20, 12) as i32;
            }
        },
        _ => return None,
    }
    Some(i)
}

fn load_width(funct3: u32) -> Option<u8> {
    Some(match funct3 {
        0 => Width::B,
        1 => Width::H,
        2 => Width::W,
        4 => Width::Bu,
        5 => Width::Hu,
        _ => return None,
    } as u8)
}

fn rr_width(funct7: u32) -> Option<u8> {
    Some(match funct7 {
        0x00 => Width::B,
        0x08 => Width::H,
        0x10 => Width::W,
        0x20 => Width::Bu,
        0x28 => Width::Hu,
        _ => return None,
    } as u8)
}

fn store_width(funct3: u32) -> u8 {
    [Width::B, Width::H, Width::W][funct3 as usize] as u8
}

/// OP (0x33): RV32I/M, and Xpulpv2's ALU, clip, bit-field and mac operations.
fn decode_op(w: u32, mut i: Insn) -> Option<Insn> {
    let (funct3, funct7) = (bits(w, 12, 3), bits(w, 25, 7));
    i.op = Op::Alu;
    let alu = |a: Alu| Some(a as u8);
    let func = match (funct7, funct3) {
        (0x00, 0) => alu(Alu::Add),
        (0x20, 0) => alu(Alu::Sub),
        (0x00, 1) => alu(Alu::Sll),
        (0x00, 2) => alu(Alu::Slt),
        (0x00, 3) => alu(Alu::Sltu),
        (0x00, 4) => alu(Alu::Xor),
        (0x00, 5) => alu(Alu::Srl),
        (0x20, 5) => alu(Alu::Sra),
        (0x00, 6) => alu(Alu::Or),
        (0x00, 7) => alu(Alu::And),
        (0x01, f) => alu(ALUS[10 + f as usize]),
        (0x02, 0) if bits(w, 20, 5) == 0 => alu(Alu::Abs),
        (0x02, 1) => alu(Alu::Avgu),
        (0x02, 2) => alu(Alu::Slet),
        (0x02, 3) => alu(Alu::Sletu),
        (0x02, 4) => alu(Alu::Min),
        (0x02, 5) => alu(Alu::Minu),
        (0x02, 6) => alu(Alu::Max),
        (0x02, 7) => alu(Alu::Maxu),
        (0x04, 5) => alu(Alu::Ror),
        (0x08, f) if bits(w, 20, 5) == 0 => {
            i.op = Op::Bits;
            Some(Bits::Ff1 as u8 + f as u8)
        }
        (0x0A, 1 | 2) => {
            // p.clipi / p.clipui: the bound's exponent in the rs2 field
            i.op = Op::Bits;
            i.imm = bits(w, 20, 5) as i32;
            i.rs2 = IMM;
            Some(if funct3 == 1 { Bits::Clip } else { Bits::Clipu } as u8)
        }
        (0x0A, 5 | 6) => {
            i.op = Op::Bits;
            Some(if funct3 == 5 { Bits::Clip } else { Bits::Clipu } as u8)
        }
        (0x21, 0 | 1) => {
            i.op = Op::Mac;
            Some(funct3 as u8)
        }
        (0x40, 0..=4) => {
            // register forms of the bit-field operations: size and position from x[rs2]
            i.op = Op::Bits;
            Some(
                [
                    Bits::Extract,
                    Bits::Extractu,
                    Bits::Insert,
                    Bits::Bclr,
                    Bits::Bset,
                ][funct3 as usize] as u8,
            )
        }
        (f7, 0..=4) if f7 >> 5 == 3 => {
            i.op = Op::Bits;
            i.imm = (bits(w, 25, 5) << 5 | bits(w, 20, 5)) as i32;
            i.rs2 = IMM;
            Some(
                [
                    Bits::Extract,
                    Bits::Extractu,
                    Bits::Insert,
                    Bits::Bclr,
                    Bits::Bset,
                ][funct3 as usize] as u8,
            )
        }
        _ => None,
    };
    i.func = func?;
    Some(i)
}

/// 0x5B: 16-bit multiplies and macs with normalisation, and add/sub with normalisation.
fn decode_mul_add(w: u32, mut i: Insn) -> Option<Insn> {
    let (funct3, top) = (bits(w, 12, 3), bits(w, 30, 2));
    i.imm = bits(w, 25, 5) as i32;
    match funct3 {
        0 | 1 | 4 | 5 => {
            i.op = Op::MulN;
            // bits 31:30: 00 unsigned low halves, 01 unsigned high halves, 10 signed low,
            // 11 signed high
            let signed = top & 2 != 0;
            let high = top & 1 != 0;
            i.func = signed as u8
                | (high as u8) << 1
                | ((funct3 & 1) as u8) << 2
                | ((funct3 >> 2) as u8) << 3;
        }
        _ => {
            i.op = Op::AddN;
            let sub = funct3 & 1 != 0;
            let round = funct3 & 4 != 0;
            let (unsigned, register) = match top {
                0 => (false, false),
                2 => (true, false),
                1 | 3 if bits(w, 25, 5) == 0 => (top == 3, true),
                _ => return None,
            };
            i.func = sub as u8 | (unsigned as u8) << 1 | (round as u8) << 2 | (register as u8) << 3;
        }
    }
    Some(i)
}

/// 0x57: packed SIMD.
fn decode_simd(w: u32, mut i: Insn) -> Option<Insn> {
    let (funct3, funct6) = (bits(w, 12, 3), bits(w, 26, 6));
    if matches!(funct3, 2 | 3) {
        return None;
    }
    i.op = Op::Simd;
    // funct3: 000 .h, 001 .b, 100 .sc.h, 101 .sc.b, 110 .sci.h, 111 .sci.b
    i.mode = (funct3 & 1) as u8
        | match funct3 >> 1 {
            0 => 0,
            2 => 1 << 1,
            _ => 2 << 1,
        };
    let imm6 = bits(w, 25, 1) | bits(w, 20, 5) << 1;
    let op = match funct6 {
        0b000000 => Simd::Add,
        0b000010 => Simd::Sub,
        0b000100 => Simd::Avg,
        0b000110 => Simd::Avgu,
        0b001000 => Simd::Min,
        0b001010 => Simd::Minu,
        0b001100 => Simd::Max,
        0b001110 => Simd::Maxu,
        0b010000 => Simd::Srl,
        0b010010 => Simd::Sra,
        0b010100 => Simd::Sll,
        0b010110 => Simd::Or,
        0b011000 => Simd::Xor,
        0b011010 => Simd::And,
        0b011100 if bits(w, 25, 1) == 0 && funct3 <= 1 => Simd::Abs,
        0b011110 if funct3 >= 6 => Simd::Extract,
        0b100100 if funct3 >= 6 => Simd::Extractu,
        0b101100 if funct3 >= 6 => Simd::Insert,
        0b100000 => Simd::Dotup,
        0b100010 => Simd::Dotusp,
        0b100110 => Simd::Dotsp,
        0b101000 => Simd::Sdotup,
        0b101010 => Simd::Sdotusp,
        0b101110 => Simd::Sdotsp,
        0b110000 if funct3 == 7 => {
            i.imm = imm6 as i32;
            Simd::ShuffleI
        }
        0b111010 | 0b111100 | 0b111110 if funct3 == 7 => {
            i.imm = (imm6 | (((funct6 - 0b111000) / 2) << 6)) as i32;
            Simd::ShuffleI
        }
        0b110000 if matches!(funct3, 0 | 1 | 6) => Simd::Shuffle,
        0b110010 if funct3 <= 1 => Simd::Shuffle2,
        0b110100 if funct3 == 0 && bits(w, 25, 1) == 0 => Simd::Pack,
        0b110110 if funct3 == 1 => Simd::Packhi,
        0b111000 if funct3 == 1 => Simd::Packlo,
        0b000001 => Simd::Cmpeq,
        0b000011 => Simd::Cmpne,
        0b000101 => Simd::Cmpgt,
        0b000111 => Simd::Cmpge,
        0b001001 => Simd::Cmplt,
        0b001011 => Simd::Cmple,
        0b001101 => Simd::Cmpgtu,
        0b001111 => Simd::Cmpgeu,
        0b010001 => Simd::Cmpltu,
        0b010011 => Simd::Cmpleu,
        _ => return None,
    };
    // the vector-vector and scalar forms have bit 25 clear
    if funct3 < 6 && bits(w, 25, 1) != 0 && op != Simd::Abs {
        return None;
    }
    if funct3 >= 6 && op != Simd::ShuffleI {
        let unsigned_imm = matches!(
            op,
            Simd::Avgu
                | Simd::Minu
                | Simd::Maxu
                | Simd::Srl
                | Simd::Sll
                | Simd::Dotup
                | Simd::Sdotup
                | Simd::Extract
                | Simd::Extractu
                | Simd::Insert
                | Simd::Shuffle
                | Simd::Cmpgtu
                | Simd::Cmpgeu
                | Simd::Cmpltu
                | Simd::Cmpleu
        );
        i.imm = if unsigned_imm {
            imm6 as i32
        } else {
            sext(imm6, 6)
        };
        i.rs2 = IMM;
    }
    if op == Simd::ShuffleI {
        i.rs2 = IMM;
    }
    i.func = op as u8;
    Some(i)
}

/// Expands a 16-bit compressed instruction (RV32C) to the 32-bit instruction it stands for.
pub fn expand_compressed(h: u16) -> Option<u32> {
    let h = h as u32;
    let rdp = 8 + bits(h, 2, 3); // rd' / rs2'
    let rs1p = 8 + bits(h, 7, 3);
    let rd = bits(h, 7, 5);
    let rs2 = bits(h, 2, 5);
    let funct3 = bits(h, 13, 3);
    let r_type = |f7: u32, rs2: u32, rs1: u32, f3: u32, rd: u32, op: u32| {
        f7 << 25 | rs2 << 20 | rs1 << 15 | f3 << 12 | rd << 7 | op
    };
    let i_type = |imm: i32, rs1: u32, f3: u32, rd: u32, op: u32| {
        ((imm as u32) & 0xFFF) << 20 | rs1 << 15 | f3 << 12 | rd << 7 | op
    };
    let s_type = |imm: i32, rs2: u32, rs1: u32, f3: u32, op: u32| {
        let imm = imm as u32;
        (imm >> 5 & 0x7F) << 25 | rs2 << 20 | rs1 << 15 | f3 << 12 | (imm & 0x1F) << 7 | op
    };
    let b_type = |imm: i32, rs2: u32, rs1: u32, f3: u32| {
        let imm = imm as u32;
        (imm >> 12 & 1) << 31
            | (imm >> 5 & 0x3F) << 25
            | rs2 << 20
            | rs1 << 15
            | f3 << 12
            | (imm >> 1 & 0xF) << 8
            | (imm >> 11 & 1) << 7
            | 0x63
    };
    let j_type = |imm: i32, rd: u32| {
        let imm = imm as u32;
        (imm >> 20 & 1) << 31
            | (imm >> 1 & 0x3FF) << 21
            | (imm >> 11 & 1) << 20
            | (imm >> 12 & 0xFF) << 12
            | rd << 7
            | 0x6F
    };
    let cj_imm = || {
        sext(
            bits(h, 3, 3) << 1
                | bits(h, 11, 1) << 4
                | bits(h, 2, 1) << 5
                | bits(h, 7, 1) << 6
                | bits(h, 6, 1) << 7
                | bits(h, 9, 2) << 8
                | bits(h, 8, 1) << 10
                | bits(h, 12, 1) << 11,
            12,
        )
    };
    let cb_imm = || {
        sext(
            bits(h, 3, 2) << 1
                | bits(h, 10, 2) << 3
                | bits(h, 2, 1) << 5
                | bits(h, 5, 2) << 6
                | bits(h, 12, 1) << 8,
            9,
        )
    };
    let ci_imm = || sext(bits(h, 2, 5) | bits(h, 12, 1) << 5, 6);
    Some(match (h & 3, funct3) {
        (0, 0) => {
            // c.addi4spn
            let imm =
                bits(h, 6, 1) << 2 | bits(h, 5, 1) << 3 | bits(h, 11, 2) << 4 | bits(h, 7, 4) << 6;
            if imm == 0 {
                return None;
            }
            i_type(imm as i32, 2, 0, rdp, 0x13)
        }
        (0, 2) => {
            let imm = bits(h, 6, 1) << 2 | bits(h, 10, 3) << 3 | bits(h, 5, 1) << 6;
            i_type(imm as i32, rs1p, 2, rdp, 0x03)
        }
        (0, 6) => {
            let imm = bits(h, 6, 1) << 2 | bits(h, 10, 3) << 3 | bits(h, 5, 1) << 6;
            s_type(imm as i32, rdp, rs1p, 2, 0x23)
        }
        (1, 0) => i_type(ci_imm(), rd, 0, rd, 0x13), // c.addi (c.nop)
        (1, 1) => j_type(cj_imm(), 1),               // c.jal
        (1, 2) => i_type(ci_imm(), 0, 0, rd, 0x13),  // c.li
        (1, 3) if rd == 2 => {
            // c.addi16sp
            let imm = sext(
                bits(h, 6, 1) << 4
                    | bits(h, 2, 1) << 5
                    | bits(h, 5, 1) << 6
                    | bits(h, 3, 2) << 7
                    | bits(h, 12, 1) << 9,
                10,
            );
            if imm == 0 {
                return None;
            }
            i_type(imm, 2, 0, 2, 0x13)
        }
        (1, 3) => {
            let imm = ci_imm();
            if imm == 0 {
                return None;
            }
            ((imm as u32) << 12) | rd << 7 | 0x37 // c.lui
        }
        (1, 4) => {
            let shamt = bits(h, 2, 5) | bits(h, 12, 1) << 5;
            match bits(h, 10, 2) {
                0 if shamt < 32 => i_type(shamt as i32, rs1p, 5, rs1p, 0x13),
                1 if shamt < 32 => i_type((shamt | 0x400) as i32, rs1p, 5, rs1p, 0x13),
                2 => i_type(ci_imm(), rs1p, 7, rs1p, 0x13),
                3 if bits(h, 12, 1) == 0 => {
                    let (f7, f3) = [(0x20, 0), (0, 4), (0, 6), (0, 7)][bits(h, 5, 2) as usize];
                    r_type(f7, rdp, rs1p, f3, rs1p, 0x33)
                }
                _ => return None,
            }
        }
        (1, 5) => j_type(cj_imm(), 0),
        (1, 6) => b_type(cb_imm(), 0, rs1p, 0),
        (1, 7) => b_type(cb_imm(), 0, rs1p, 1),
        (2, 0) => {
            let shamt = bits(h, 2, 5) | bits(h, 12, 1) << 5;
            if shamt >= 32 {
                return None;
            }
            i_type(shamt as i32, rd, 1, rd, 0x13)
        }
        (2, 2) if rd != 0 => {
            let imm = bits(h, 4, 3) << 2 | bits(h, 12, 1) << 5 | bits(h, 2, 2) << 6;
            i_type(imm as i32, 2, 2, rd, 0x03)
        }
        (2, 4) => match (bits(h, 12, 1), rd, rs2) {
            (0, 0, _) => return None,
            (0, _, 0) => i_type(0, rd, 0, 0, 0x67), // c.jr
            (0, _, _) => r_type(0, rs2, 0, 0, rd, 0x33), // c.mv
            (1, 0, 0) => 0x0010_0073,               // c.ebreak
            (1, _, 0) => i_type(0, rd, 0, 1, 0x67), // c.jalr
            (1, _, _) => r_type(0, rs2, rd, 0, rd, 0x33), // c.add
            _ => return None,
        },
        (2, 6) => {
            let imm = bits(h, 9, 4) << 2 | bits(h, 7, 2) << 6;
            s_type(imm as i32, rs2, 2, 2, 0x23)
        }
        _ => return None,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_runtimes_insn_encodings_decode_to_their_operations() {
        // .insn r opcode, funct3, funct7, rd, rs1, rs2 as the runtime writes them
        let r = |op: u32, f3: u32, f7: u32, rd: u32, rs1: u32, rs2: u32| {
            f7 << 25 | rs2 << 20 | rs1 << 15 | f3 << 12 | rd << 7 | op
        };
        let simd = |f7| Simd::of(&decode(r(0x57, 1, f7, 10, 11, 12)).unwrap());
        assert_eq!(simd(0x5C), Simd::Sdotsp);
        assert_eq!(simd(0x54), Simd::Sdotusp);
        assert_eq!(simd(0x4C), Simd::Dotsp);
        assert_eq!(simd(0x44), Simd::Dotusp);
        assert_eq!(simd(0x6C), Simd::Packhi);
        assert_eq!(simd(0x70), Simd::Packlo);
        let clip = decode(r(0x33, 1, 0x0A, 10, 11, 8)).unwrap();
        assert_eq!((Bits::of(&clip), clip.imm, clip.rs2), (Bits::Clip, 8, IMM));
        let clipu = decode(r(0x33, 2, 0x0A, 10, 11, 9)).unwrap();
        assert_eq!((Bits::of(&clipu), clipu.imm), (Bits::Clipu, 9));
        let lw = decode(r(0x03, 7, 0x10, 10, 11, 12)).unwrap();
        assert_eq!((lw.op, Width::of(&lw)), (Op::LoadRr, Width::W));
        for (f7, rs2, k) in [(0x3C, 0, 0), (0x3D, 0, 1), (0x3C, 1, 2), (0x3D, 1, 3)] {
            let e = decode(r(0x57, 7, f7, 10, 11, rs2)).unwrap();
            assert_eq!((Simd::of(&e), e.imm), (Simd::Extract, k));
            let u = decode(r(0x57, 7, f7 + 0x0C, 10, 11, rs2)).unwrap();
            assert_eq!((Simd::of(&u), u.imm), (Simd::Extractu, k));
        }
        let addrni = decode(r(0x5B, 6, 17, 10, 11, 12)).unwrap();
        assert_eq!((addrni.op, addrni.func, addrni.imm), (Op::AddN, 4, 17));
        let addrn = decode(r(0x5B, 6, 0x20, 10, 0, 12)).unwrap();
        assert_eq!((addrn.op, addrn.func), (Op::AddN, 4 | 8));
    }

    #[test]
    fn compressed_instructions_expand_to_their_32_bit_forms() {
        // c.addi a0, 1 = addi a0, a0, 1; c.lw a0, 0(a1); c.j -2; c.mv a0, a1; c.swsp ra, 12(sp)
        assert_eq!(expand_compressed(0x0505), Some(0x0015_0513));
        assert_eq!(expand_compressed(0x4188), Some(0x0005_a503));
        assert_eq!(expand_compressed(0xbffd), Some(0xfffff06f));
        assert_eq!(expand_compressed(0x852e), Some(0x00b0_0533));
        assert_eq!(expand_compressed(0xc606), Some(0x0011_2623));
        // as GNU as encodes them (with .option norvc for the 32-bit forms)
        for (c, w) in [
            (0x0001, 0x0000_0013),
            (0x757d, 0xfffff537),
            (0x858d, 0x4035d593),
            (0x9a71, 0xffc67613),
            (0x7139, 0xfc010113),
            (0x0808, 0x01010513),
            (0x9782, 0x000780e7),
            (0x050a, 0x00251513),
            (0x45a2, 0x00812583),
        ] {
            assert_eq!(expand_compressed(c), Some(w), "0x{c:04x}");
        }
        // c.beqz a0, -4 = beq a0, x0, -4
        assert_eq!(expand_compressed(0xdd75), Some(0xfe05_0ee3));
        assert_eq!(expand_compressed(0x0000), None);
    }

    #[test]
    fn unknown_encodings_are_refused() {
        assert_eq!(decode(0xFFFF_FFFF), None);
        assert_eq!(decode(0x0000_007F), None);
        // OP with funct7 0x03 is nothing
        assert_eq!(decode(0x0600_0033), None);
    }
}
