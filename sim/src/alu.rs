//! What each instruction computes, as pure functions of its operands: the scalar ALU (RV32I/M
//! and Xpulpv2), the bit manipulation and clips, the 16-bit multiplies with normalisation and
//! the packed SIMD lanes. Semantics from the RISC-V specification and, for Xpulpv2, the RI5CY
//! user manual and GAP8's ISS (gap_sdk's GVSoC `pulp_v2.hpp`); each has a unit test against a
//! reference formula, the SIMD ones property tests.

use crate::isa::{Alu, Bits, Lanes, Simd};

/// `op` on two 32-bit operands.
pub fn alu(op: Alu, a: u32, b: u32) -> u32 {
    let (sa, sb) = (a as i32, b as i32);
    match op {
        Alu::Add => a.wrapping_add(b),
        Alu::Sub => a.wrapping_sub(b),
        Alu::Sll => a << (b & 31),
        Alu::Slt => (sa < sb) as u32,
        Alu::Sltu => (a < b) as u32,
        Alu::Xor => a ^ b,
        Alu::Srl => a >> (b & 31),
        Alu::Sra => (sa >> (b & 31)) as u32,
        Alu::Or => a | b,
        Alu::And => a & b,
        Alu::Mul => a.wrapping_mul(b),
        Alu::Mulh => ((sa as i64 * sb as i64) >> 32) as u32,
        Alu::Mulhsu => ((sa as i64 * b as i64) >> 32) as u32,
        Alu::Mulhu => ((a as u64 * b as u64) >> 32) as u32,
        // the RISC-V specification's results for division by zero and overflow
        Alu::Div => match (sa, sb) {
            (_, 0) => u32::MAX,
            (i32::MIN, -1) => i32::MIN as u32,
            _ => (sa / sb) as u32,
        },
        Alu::Divu => a.checked_div(b).unwrap_or(u32::MAX),
        Alu::Rem => match (sa, sb) {
            (_, 0) => a,
            (i32::MIN, -1) => 0,
            _ => (sa % sb) as u32,
        },
        Alu::Remu => a.checked_rem(b).unwrap_or(a),
        Alu::Avgu => ((a as u64 + b as u64) >> 1) as u32,
        Alu::Slet => (sa <= sb) as u32,
        Alu::Sletu => (a <= b) as u32,
        Alu::Min => sa.min(sb) as u32,
        Alu::Minu => a.min(b),
        Alu::Max => sa.max(sb) as u32,
        Alu::Maxu => a.max(b),
        Alu::Ror => a.rotate_right(b & 31),
        Alu::Abs => sa.unsigned_abs(),
    }
}

/// The mask of `size` bits from bit `pos` (clipped at bit 31).
fn field_mask(size: u32, pos: u32) -> u32 {
    let top = (size + pos).min(32);
    let high = if top >= 32 {
        u32::MAX
    } else {
        (1u32 << top) - 1
    };
    high & !((1u32 << pos) - 1)
}

/// A bit manipulation or clip: `a` = x[rs1], `b` = x[rs2] or the immediate, `d` = x[rd] (read by
/// insert). Bit-field operands: (size - 1) << 5 | position.
pub fn bits(op: Bits, a: u32, b: u32, d: u32) -> u32 {
    let (size, pos) = ((b >> 5 & 31) + 1, b & 31);
    match op {
        Bits::Extract => {
            let v = (a & field_mask(size, pos)) >> pos;
            let n = size.min(32 - pos);
            (((v << (32 - n)) as i32) >> (32 - n)) as u32
        }
        Bits::Extractu => (a & field_mask(size, pos)) >> pos,
        Bits::Insert => {
            let m = field_mask(size, pos);
            (d & !m) | ((a << pos) & m)
        }
        Bits::Bclr => a & !field_mask(size, pos),
        Bits::Bset => a | field_mask(size, pos),
        Bits::Ff1 => {
            if a == 0 {
                32
            } else {
                a.trailing_zeros()
            }
        }
        Bits::Fl1 => {
            if a == 0 {
                32
            } else {
                31 - a.leading_zeros()
            }
        }
        Bits::Clb => {
            if a == 0 {
                0
            } else if (a as i32) < 0 {
                a.leading_ones() - 1
            } else {
                a.leading_zeros() - 1
            }
        }
        Bits::Cnt => a.count_ones(),
        Bits::Exths => a as u16 as i16 as i32 as u32,
        Bits::Exthz => a as u16 as u32,
        Bits::Extbs => a as u8 as i8 as i32 as u32,
        Bits::Extbz => a as u8 as u32,
        Bits::Clip => {
            let v = a as i32 as i64;
            let (lo, hi) = clip_bounds(b, true);
            v.clamp(lo, hi) as i32 as u32
        }
        Bits::Clipu => {
            let v = a as i32 as i64;
            let (lo, hi) = clip_bounds(b, false);
            v.clamp(lo, hi) as i32 as u32
        }
    }
}

/// The bounds of `p.clipi` / `p.clipui` with exponent `n` (in the immediate's low 5 bits: codes
/// in [-2^(n-1), 2^(n-1) - 1], or [0, 2^(n-1) - 1] unsigned; n = 0 gives [-1, 0] and [0, 0]).
/// The register forms pass `b` = x[rs2] with bit 31 set to mean "bounds [-b-1, b]".
fn clip_bounds(b: u32, signed: bool) -> (i64, i64) {
    if b & REGISTER_BOUND != 0 {
        let hi = (b & !REGISTER_BOUND) as i32 as i64;
        return (if signed { -hi - 1 } else { 0 }, hi);
    }
    let n = b & 31;
    if n == 0 {
        // 2^-1 as a bound: the ISS's [-1, 0] (signed) and [0, 0]
        return (-(signed as i64), 0);
    }
    let half = 1i64 << (n - 1);
    (if signed { -half } else { 0 }, half - 1)
}

/// Marks a clip operand as a register bound (`p.clip rd, rs1, rs2`) rather than an exponent.
pub const REGISTER_BOUND: u32 = 1 << 31;

/// The 16-bit multiplies with normalisation (`p.mul*N[R]`, `p.mac*N[R]`): `func` bits 1 signed,
/// 2 the high halves, 4 accumulate into `d`, 8 round before the shift by `shift`.
pub fn mul_n(func: u8, a: u32, b: u32, d: u32, shift: u32) -> u32 {
    let (signed, high, acc, round) = (func & 1 != 0, func & 2 != 0, func & 4 != 0, func & 8 != 0);
    let half = |x: u32| -> i64 {
        let h = if high { x >> 16 } else { x & 0xFFFF };
        if signed {
            h as u16 as i16 as i64
        } else {
            h as i64
        }
    };
    let mut v = half(a) * half(b);
    if acc {
        v += if signed { d as i32 as i64 } else { d as i64 };
    }
    if round && shift > 0 {
        v += 1i64 << (shift - 1);
    }
    let v = v as i32;
    if signed {
        (v >> shift) as u32
    } else {
        (v as u32) >> shift
    }
}

/// Add or subtract with normalisation (`p.add[u][R]N[i]`, `p.sub...`): `func` bits 1 subtract,
/// 2 unsigned (logical shift), 4 round.
pub fn add_n(func: u8, a: u32, b: u32, shift: u32) -> u32 {
    let (sub, unsigned, round) = (func & 1 != 0, func & 2 != 0, func & 4 != 0);
    let mut v = if sub {
        a.wrapping_sub(b)
    } else {
        a.wrapping_add(b)
    };
    if round && shift > 0 {
        v = v.wrapping_add(1 << (shift - 1));
    }
    if unsigned {
        v >> shift
    } else {
        ((v as i32) >> shift) as u32
    }
}

/// Lane `k` of `w`, signed or not, for lanes of `bits` bits.
fn lane(w: u32, k: u32, bits: u32, signed: bool) -> i32 {
    let v = (w >> (k * bits)) & ((1u32 << bits) - 1);
    if signed {
        ((v << (32 - bits)) as i32) >> (32 - bits)
    } else {
        v as i32
    }
}

/// A packed SIMD operation: `a` = x[rs1], `b` = x[rs2] or the immediate (replicated per
/// `lanes`), `d` = x[rd] (read by the accumulating and inserting forms).
pub fn simd(op: Simd, lanes: Lanes, a: u32, b: u32, d: u32) -> u32 {
    let bits = if lanes.bytes { 8 } else { 16 };
    let n = 32 / bits;
    let mask = (1u32 << bits) - 1;
    // the second operand's lanes: a vector, or a scalar (register or immediate) in every lane
    let bl = |k: u32, signed: bool| -> i32 {
        if lanes.operand == 0 {
            lane(b, k, bits, signed)
        } else {
            lane(b, 0, bits, signed)
        }
    };
    let map = |f: &dyn Fn(u32) -> i32| -> u32 {
        (0..n).fold(0u32, |acc, k| acc | (((f(k) as u32) & mask) << (k * bits)))
    };
    let dot = |ua: bool, ub: bool| -> i32 {
        (0..n).fold(0i32, |acc, k| {
            acc.wrapping_add(lane(a, k, bits, !ua).wrapping_mul(bl(k, !ub)))
        })
    };
    let cmp = |f: &dyn Fn(i32, i32) -> bool, signed: bool| {
        map(&|k| {
            if f(lane(a, k, bits, signed), bl(k, signed)) {
                -1
            } else {
                0
            }
        })
    };
    match op {
        Simd::Add => map(&|k| lane(a, k, bits, true).wrapping_add(bl(k, true))),
        Simd::Sub => map(&|k| lane(a, k, bits, true).wrapping_sub(bl(k, true))),
        Simd::Avg => map(&|k| (lane(a, k, bits, true) + bl(k, true)) >> 1),
        Simd::Avgu => map(&|k| ((lane(a, k, bits, false) + bl(k, false)) as u32 >> 1) as i32),
        Simd::Min => map(&|k| lane(a, k, bits, true).min(bl(k, true))),
        Simd::Minu => map(&|k| lane(a, k, bits, false).min(bl(k, false))),
        Simd::Max => map(&|k| lane(a, k, bits, true).max(bl(k, true))),
        Simd::Maxu => map(&|k| lane(a, k, bits, false).max(bl(k, false))),
        Simd::Srl => map(&|k| lane(a, k, bits, false) >> (bl(k, false) as u32 & (bits - 1))),
        Simd::Sra => map(&|k| lane(a, k, bits, true) >> (bl(k, false) as u32 & (bits - 1))),
        Simd::Sll => map(&|k| lane(a, k, bits, false) << (bl(k, false) as u32 & (bits - 1))),
        Simd::Or => map(&|k| lane(a, k, bits, false) | bl(k, false)),
        Simd::Xor => map(&|k| lane(a, k, bits, false) ^ bl(k, false)),
        Simd::And => map(&|k| lane(a, k, bits, false) & bl(k, false)),
        Simd::Abs => map(&|k| lane(a, k, bits, true).wrapping_abs()),
        Simd::Extract => lane(a, b & (n - 1), bits, true) as u32,
        Simd::Extractu => lane(a, b & (n - 1), bits, false) as u32,
        Simd::Insert => {
            let k = b & (n - 1);
            (d & !(mask << (k * bits))) | ((a & mask) << (k * bits))
        }
        Simd::Dotup => dot(true, true) as u32,
        Simd::Dotusp => dot(true, false) as u32,
        Simd::Dotsp => dot(false, false) as u32,
        Simd::Sdotup => d.wrapping_add(dot(true, true) as u32),
        Simd::Sdotusp => d.wrapping_add(dot(true, false) as u32),
        Simd::Sdotsp => d.wrapping_add(dot(false, false) as u32),
        Simd::Shuffle => {
            if lanes.operand == 2 {
                // .sci.h: bit k of the immediate selects lane k's source
                map(&|k| lane(a, (b >> k) & 1, bits, false))
            } else {
                map(&|k| lane(a, lane(b, k, bits, false) as u32 & (n - 1), bits, false))
            }
        }
        Simd::ShuffleI => map(&|k| lane(a, (b >> (2 * k)) & 3, 8, false)),
        Simd::Shuffle2 => map(&|k| {
            let sel = lane(b, k, bits, false) as u32;
            let src = if sel & n != 0 { a } else { d };
            lane(src, sel & (n - 1), bits, false)
        }),
        Simd::Pack => (a & 0xFFFF) << 16 | (b & 0xFFFF),
        Simd::Packhi => (d & 0xFFFF) | (a & 0xFF) << 24 | (b & 0xFF) << 16,
        Simd::Packlo => (d & 0xFFFF_0000) | (a & 0xFF) << 8 | (b & 0xFF),
        Simd::Cmpeq => cmp(&|x, y| x == y, true),
        Simd::Cmpne => cmp(&|x, y| x != y, true),
        Simd::Cmpgt => cmp(&|x, y| x > y, true),
        Simd::Cmpge => cmp(&|x, y| x >= y, true),
        Simd::Cmplt => cmp(&|x, y| x < y, true),
        Simd::Cmple => cmp(&|x, y| x <= y, true),
        Simd::Cmpgtu => cmp(&|x, y| x > y, false),
        Simd::Cmpgeu => cmp(&|x, y| x >= y, false),
        Simd::Cmpltu => cmp(&|x, y| x < y, false),
        Simd::Cmpleu => cmp(&|x, y| x <= y, false),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    const B: Lanes = Lanes {
        bytes: true,
        operand: 0,
    };
    const H: Lanes = Lanes {
        bytes: false,
        operand: 0,
    };

    #[test]
    fn division_follows_the_specification_at_its_edges() {
        assert_eq!(alu(Alu::Div, 7, 0), u32::MAX);
        assert_eq!(alu(Alu::Divu, 7, 0), u32::MAX);
        assert_eq!(alu(Alu::Rem, 7, 0), 7);
        assert_eq!(alu(Alu::Div, i32::MIN as u32, u32::MAX), i32::MIN as u32);
        assert_eq!(alu(Alu::Rem, i32::MIN as u32, u32::MAX), 0);
        assert_eq!(alu(Alu::Div, -7i32 as u32, 2), -3i32 as u32);
        assert_eq!(alu(Alu::Rem, -7i32 as u32, 2), -1i32 as u32);
        assert_eq!(alu(Alu::Mulh, -1i32 as u32, -1i32 as u32), 0);
        assert_eq!(alu(Alu::Mulhu, u32::MAX, u32::MAX), 0xFFFF_FFFE);
        assert_eq!(alu(Alu::Mulhsu, -1i32 as u32, u32::MAX), u32::MAX);
    }

    #[test]
    fn the_pulp_alu_operations() {
        assert_eq!(alu(Alu::Abs, -5i32 as u32, 0), 5);
        assert_eq!(alu(Alu::Min, -5i32 as u32, 3), -5i32 as u32);
        assert_eq!(alu(Alu::Minu, -5i32 as u32, 3), 3);
        assert_eq!(alu(Alu::Slet, 3, 3), 1);
        assert_eq!(alu(Alu::Ror, 1, 1), 0x8000_0000);
        assert_eq!(alu(Alu::Avgu, u32::MAX, 1), 0x8000_0000);
    }

    #[test]
    fn clips_saturate_to_the_runtimes_ranges() {
        // p.clipi x, 8: int8; p.clipui x, 9: uint8; 16: int16 and non-negative int16
        for (x, want) in [(300, 127), (-300, -128), (5, 5)] {
            assert_eq!(bits(Bits::Clip, x as u32, 8, 0) as i32, want);
        }
        for (x, want) in [(300, 255), (-3, 0), (200, 200)] {
            assert_eq!(bits(Bits::Clipu, x as u32, 9, 0) as i32, want);
        }
        assert_eq!(bits(Bits::Clip, 40000, 16, 0) as i32, 32767);
        assert_eq!(bits(Bits::Clip, -40000i32 as u32, 16, 0) as i32, -32768);
        assert_eq!(bits(Bits::Clipu, 40000, 16, 0) as i32, 32767);
        // the register form: [-b - 1, b]
        assert_eq!(
            bits(Bits::Clip, -90i32 as u32, 63 | REGISTER_BOUND, 0) as i32,
            -64
        );
        assert_eq!(bits(Bits::Clipu, 90, 63 | REGISTER_BOUND, 0) as i32, 63);
    }

    #[test]
    fn bit_fields() {
        let f = |size: u32, pos: u32| (size - 1) << 5 | pos;
        assert_eq!(bits(Bits::Extract, 0x0000_0F00, f(4, 8), 0), u32::MAX);
        assert_eq!(bits(Bits::Extractu, 0x0000_0F00, f(4, 8), 0), 15);
        assert_eq!(bits(Bits::Insert, 0x5, f(4, 4), 0xFFFF_FFFF), 0xFFFF_FF5F);
        assert_eq!(bits(Bits::Bclr, 0xFF, f(4, 2), 0), 0xC3);
        assert_eq!(bits(Bits::Bset, 0, f(3, 29), 0), 0xE000_0000);
        assert_eq!(bits(Bits::Ff1, 0x18, 0, 0), 3);
        assert_eq!(bits(Bits::Fl1, 0x18, 0, 0), 4);
        assert_eq!(bits(Bits::Ff1, 0, 0, 0), 32);
        assert_eq!(bits(Bits::Clb, 0xFFFF_0000, 0, 0), 15);
        assert_eq!(bits(Bits::Clb, 1, 0, 0), 30);
        assert_eq!(bits(Bits::Cnt, 0xF0F0, 0, 0), 8);
        assert_eq!(bits(Bits::Extbs, 0x80, 0, 0), 0xFFFF_FF80);
    }

    #[test]
    fn normalised_arithmetic_rounds_and_shifts() {
        // p.addRNi: (a + b + 2^(s-1)) >> s
        assert_eq!(add_n(4, 5, 2, 2) as i32, 2);
        assert_eq!(add_n(4, -7i32 as u32, 0, 1) as i32, -3);
        assert_eq!(add_n(0, -8i32 as u32, 0, 2) as i32, -2);
        assert_eq!(add_n(2, -8i32 as u32, 0, 28), 15);
        // p.mulsN: signed low halves, shifted; p.mulhhuNR: unsigned high halves, rounded
        assert_eq!(mul_n(1, 0xFFFF, 3, 0, 1) as i32, -2);
        assert_eq!(mul_n(2 | 8, 0x0003_0000, 0x0005_0000, 0, 2), 4);
        assert_eq!(mul_n(1 | 4, 2, 3, 10, 0), 16);
    }

    /// The reference: lanes as arrays.
    fn lanes8(w: u32) -> [i32; 4] {
        std::array::from_fn(|k| (w >> (8 * k)) as u8 as i8 as i32)
    }
    fn ulanes8(w: u32) -> [i32; 4] {
        std::array::from_fn(|k| (w >> (8 * k)) as u8 as i32)
    }

    proptest! {
        #[test]
        fn dot_products_are_sums_of_lane_products(a: u32, b: u32, d: u32) {
            let (sa, sb, ua) = (lanes8(a), lanes8(b), ulanes8(a));
            let sp: i32 = (0..4).map(|k| sa[k] * sb[k]).sum();
            let usp: i32 = (0..4).map(|k| ua[k] * sb[k]).sum();
            let up: i32 = (0..4).map(|k| ua[k] * ulanes8(b)[k]).sum();
            prop_assert_eq!(simd(Simd::Dotsp, B, a, b, d), sp as u32);
            prop_assert_eq!(simd(Simd::Dotusp, B, a, b, d), usp as u32);
            prop_assert_eq!(simd(Simd::Dotup, B, a, b, d), up as u32);
            prop_assert_eq!(simd(Simd::Sdotsp, B, a, b, d), d.wrapping_add(sp as u32));
            prop_assert_eq!(simd(Simd::Sdotusp, B, a, b, d), d.wrapping_add(usp as u32));
            let h = |w: u32, k: u32| (w >> (16 * k)) as u16 as i16 as i32;
            let hsp = h(a, 0).wrapping_mul(h(b, 0)).wrapping_add(h(a, 1).wrapping_mul(h(b, 1)));
            prop_assert_eq!(simd(Simd::Dotsp, H, a, b, d), hsp as u32);
        }

        #[test]
        fn lane_arithmetic_wraps_and_compares_per_lane(a: u32, b: u32) {
            let (sa, sb) = (lanes8(a), lanes8(b));
            let pack = |f: &dyn Fn(usize) -> i32| (0..4).fold(0u32, |w, k| w | ((f(k) as u32 & 0xFF) << (8 * k)));
            prop_assert_eq!(simd(Simd::Add, B, a, b, 0), pack(&|k| sa[k] + sb[k]));
            prop_assert_eq!(simd(Simd::Sub, B, a, b, 0), pack(&|k| sa[k] - sb[k]));
            prop_assert_eq!(simd(Simd::Max, B, a, b, 0), pack(&|k| sa[k].max(sb[k])));
            prop_assert_eq!(simd(Simd::Minu, B, a, b, 0), pack(&|k| ulanes8(a)[k].min(ulanes8(b)[k])));
            prop_assert_eq!(simd(Simd::Avg, B, a, b, 0), pack(&|k| (sa[k] + sb[k]) >> 1));
            prop_assert_eq!(simd(Simd::Cmpgt, B, a, b, 0), pack(&|k| if sa[k] > sb[k] { -1 } else { 0 }));
            prop_assert_eq!(simd(Simd::Abs, B, a, 0, 0), pack(&|k| sa[k].abs()));
            // a scalar second operand is its lane 0 in every lane
            let sc = Lanes { bytes: true, operand: 1 };
            prop_assert_eq!(simd(Simd::Add, sc, a, b, 0), pack(&|k| sa[k] + sb[0]));
        }

        #[test]
        fn packs_extracts_and_shuffles_move_lanes(a: u32, b: u32, d: u32, sel in 0u32..256) {
            prop_assert_eq!(simd(Simd::Packhi, B, a, b, d), (d & 0xFFFF) | (a & 0xFF) << 24 | (b & 0xFF) << 16);
            prop_assert_eq!(simd(Simd::Packlo, B, a, b, d), (d & 0xFFFF_0000) | (a & 0xFF) << 8 | (b & 0xFF));
            for k in 0..4 {
                prop_assert_eq!(simd(Simd::Extract, B, a, k, 0) as i32, lanes8(a)[k as usize]);
                prop_assert_eq!(simd(Simd::Extractu, B, a, k, 0) as i32, ulanes8(a)[k as usize]);
            }
            let want = (0..4).fold(0u32, |w, k| w | (((a >> (8 * ((sel >> (2 * k)) & 3))) & 0xFF) << (8 * k)));
            prop_assert_eq!(simd(Simd::ShuffleI, B, a, sel, 0), want);
            let idx = (0..4).fold(0u32, |w, k| w | (((sel >> (2 * k)) & 3) << (8 * k)));
            prop_assert_eq!(simd(Simd::Shuffle, B, a, idx, 0), want);
        }

        #[test]
        fn clips_are_clamps(x: i32, n in 1u32..31) {
            let lo = -(1i64 << (n - 1));
            let hi = (1i64 << (n - 1)) - 1;
            prop_assert_eq!(bits(Bits::Clip, x as u32, n, 0) as i32 as i64, (x as i64).clamp(lo, hi));
            prop_assert_eq!(bits(Bits::Clipu, x as u32, n, 0) as i32 as i64, (x as i64).clamp(0, hi));
        }
    }
}
