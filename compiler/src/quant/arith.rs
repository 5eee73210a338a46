//! The integer formulas of quantized inference, each written once.
//!
//! The integer interpreter calls these, and the generated C implements the same expressions
//! (same operand widths, same rounding), so they are the specification of both. Everything is
//! built from one rounding primitive, [`round_shift`]: an arithmetic right shift that rounds half
//! up (toward +infinity), i.e. `floor(x / 2^s + 1/2)`.
//!
//! Widths: accumulators and codes are i32; a product with a 31-bit multiplier is formed in i64
//! (on a 32-bit core: one `mul` and one `mulh`), once per output element, never in an inner loop.

use serde::{Deserialize, Serialize};

/// `floor(x / 2^shift + 1/2)`: division by a power of two, rounding half up. `shift` in 1..=62.
#[inline]
pub fn round_shift(x: i64, shift: u32) -> i64 {
    (x + (1i64 << (shift - 1))) >> shift
}

/// A positive real factor r as `multiplier * 2^-shift`, `multiplier` in [2^30, 2^31) (31 bits of
/// precision) and `shift` in 1..=62; r = 0 is multiplier 0.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct Requant {
    /// the integer multiplier
    pub multiplier: i32,
    /// the right shift applied after multiplying
    pub shift: u32,
}

/// The smallest rescale factor a [`Requant`] represents (a shift of at most 62, the multiplier
/// at least 2^30).
pub const MIN_RESCALE: f64 = 1.0 / (1u64 << 32) as f64;
/// The bound the rescale factors a [`Requant`] represents stay below (a shift of at least 1).
pub const MAX_RESCALE: f64 = (1u64 << 30) as f64;

impl Requant {
    /// The closest representation of `r`. Errors if r is negative, not finite, or outside
    /// [2^-32, 2^30) (no network needs factors beyond that).
    pub fn from_real(r: f64) -> Result<Requant, String> {
        if r == 0.0 {
            return Ok(Requant {
                multiplier: 0,
                shift: 1,
            });
        }
        if !(r.is_finite() && r > 0.0) {
            return Err(format!("rescale factor {r} is not a positive number"));
        }
        // r = f * 2^e with f in [0.5, 1)
        let e = r.log2().floor() as i32 + 1;
        let mut f = r / 2f64.powi(e);
        let mut e = e;
        if f >= 1.0 {
            f /= 2.0;
            e += 1;
        }
        if f < 0.5 {
            f *= 2.0;
            e -= 1;
        }
        let mut m = (f * 2f64.powi(31)).round() as i64;
        if m == 1i64 << 31 {
            m /= 2;
            e += 1;
        }
        let shift = 31 - e;
        if !(1..=62).contains(&shift) {
            return Err(format!(
                "rescale factor {r} is outside the supported range [2^-32, 2^30)"
            ));
        }
        Ok(Requant {
            multiplier: m as i32,
            shift: shift as u32,
        })
    }

    /// The real factor this represents.
    pub fn real(&self) -> f64 {
        self.multiplier as f64 / 2f64.powi(self.shift as i32)
    }

    /// `round_half_up(acc * multiplier / 2^shift)`, exact (no intermediate overflow for any i32
    /// accumulator).
    #[inline]
    pub fn apply(&self, acc: i32) -> i64 {
        round_shift(acc as i64 * self.multiplier as i64, self.shift)
    }
}

/// Saturates to [lo, hi] (the code range of the output type, or a fused activation's bounds).
#[inline]
pub fn clamp(x: i64, lo: i32, hi: i32) -> i32 {
    x.clamp(lo as i64, hi as i64) as i32
}

/// Two inputs at different scales added into one output scale:
/// `round_shift(a * a_mul + b * b_mul, shift)`, with both factors sharing the shift.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct AddRescale {
    /// factor of input A (s_a / s_out * 2^shift); negative for subtraction
    pub a_mul: i32,
    /// factor of input B (s_b / s_out * 2^shift); negative for subtraction
    pub b_mul: i32,
    /// the common right shift
    pub shift: u32,
}

impl AddRescale {
    /// Factors for `ra * a + rb * b` (ra, rb real, may be negative), with the largest shift that
    /// keeps both factors below 2^21 in magnitude: 21 bits of each factor (a relative error
    /// below 2^-21, far under an 8-bit output's step), and for 8-bit codes the whole sum
    /// `|a| a_mul + |b| b_mul + 2^(shift - 1)` stays below 2^31, so the kernels add in 32 bits
    /// (on a 32-bit core a 64-bit sum and shift cost twice the instructions).
    pub fn from_reals(ra: f64, rb: f64) -> Result<AddRescale, String> {
        let big = ra.abs().max(rb.abs());
        if !(big.is_finite() && big > 0.0) {
            return Err(format!("add rescale factors {ra}, {rb} are not usable"));
        }
        let e = big.log2().floor() as i32 + 1; // big < 2^e
        let shift = (21 - e).clamp(1, 40);
        let scale = 2f64.powi(shift);
        let (a, b) = ((ra * scale).round(), (rb * scale).round());
        if a.abs() >= 2f64.powi(31) || b.abs() >= 2f64.powi(31) {
            return Err(format!("add rescale factors {ra}, {rb} are too large"));
        }
        Ok(AddRescale {
            a_mul: a as i32,
            b_mul: b as i32,
            shift: shift as u32,
        })
    }

    /// The rescaled sum of two codes (|a|, |b| < 2^16, so the i64 sum cannot overflow).
    #[inline]
    pub fn apply(&self, a: i32, b: i32) -> i64 {
        round_shift(
            a as i64 * self.a_mul as i64 + b as i64 * self.b_mul as i64,
            self.shift,
        )
    }
}

/// Bits of the fixed-point interpolation weights of quantized Resize (linear): each axis weight
/// is a multiple of 2^-RESIZE_BITS, so x2 half-pixel weights (1/4, 3/4) are exact.
pub const RESIZE_BITS: u32 = 8;

/// An interpolation weight `w` in [0, 1] in fixed point; the two weights of a tap pair are
/// `(ONE - w1, w1)` so they always sum to exactly one.
pub fn resize_weight(w: f32) -> i32 {
    (w as f64 * (1 << RESIZE_BITS) as f64).round() as i32
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    /// Reference: round_half_up(acc * m / 2^s) computed exactly in i128.
    fn reference(acc: i32, rq: Requant) -> i128 {
        let p = acc as i128 * rq.multiplier as i128;
        let d = 1i128 << rq.shift;
        // floor((2p + d) / 2d)
        (2 * p + d).div_euclid(2 * d)
    }

    #[test]
    fn round_shift_ties_go_up() {
        assert_eq!(round_shift(1, 1), 1); // 0.5 -> 1
        assert_eq!(round_shift(-1, 1), 0); // -0.5 -> 0
        assert_eq!(round_shift(3, 1), 2); // 1.5 -> 2
        assert_eq!(round_shift(-3, 1), -1); // -1.5 -> -1
        assert_eq!(round_shift(5, 2), 1); // 1.25 -> 1
        assert_eq!(round_shift(6, 2), 2); // 1.5 -> 2
        assert_eq!(round_shift(-6, 2), -1); // -1.5 -> -1
        assert_eq!(round_shift(-7, 2), -2); // -1.75 -> -2
    }

    #[test]
    fn from_real_is_normalised_and_close() {
        for r in [
            1.0,
            0.5,
            0.75,
            1e-9,
            3.9e-3,
            123.456,
            0.999_999_999_9,
            2f64.powi(-31),
            1.5 * 2f64.powi(29),
        ] {
            let rq = Requant::from_real(r).unwrap();
            assert!((1 << 30..=i32::MAX).contains(&rq.multiplier), "{r}: {rq:?}");
            assert!(((rq.real() - r) / r).abs() < 1e-9, "{r}: {}", rq.real());
        }
        assert_eq!(Requant::from_real(0.0).unwrap().multiplier, 0);
        assert!(Requant::from_real(-1.0).is_err());
        assert!(Requant::from_real(f64::NAN).is_err());
        assert!(Requant::from_real(1e12).is_err());
        assert!(Requant::from_real(2f64.powi(30)).is_err());
    }

    #[test]
    fn largest_accumulators_do_not_overflow() {
        let rq = Requant {
            multiplier: i32::MAX,
            shift: 1,
        };
        assert_eq!(rq.apply(i32::MAX) as i128, reference(i32::MAX, rq));
        assert_eq!(rq.apply(i32::MIN) as i128, reference(i32::MIN, rq));
        let rq = Requant {
            multiplier: i32::MAX,
            shift: 62,
        };
        assert_eq!(rq.apply(i32::MIN), reference(i32::MIN, rq) as i64);
    }

    #[test]
    fn clamp_saturates() {
        assert_eq!(clamp(300, -128, 127), 127);
        assert_eq!(clamp(-300, -128, 127), -128);
        assert_eq!(clamp(i64::MAX, 0, 255), 255);
        assert_eq!(clamp(5, 0, 255), 5);
    }

    proptest! {
        #[test]
        fn requant_matches_128_bit_reference(acc in any::<i32>(), m in (1i32 << 30)..=i32::MAX, s in 1u32..=62) {
            let rq = Requant { multiplier: m, shift: s };
            prop_assert_eq!(rq.apply(acc) as i128, reference(acc, rq));
        }

        #[test]
        fn requant_is_within_half_a_step_of_the_real_product(acc in -(1i32 << 24)..(1i32 << 24), r in 1e-6f64..4.0) {
            let rq = Requant::from_real(r).unwrap();
            let exact = acc as f64 * r;
            // rounding (<= 0.5) plus the multiplier's 31-bit representation error
            prop_assert!((rq.apply(acc) as f64 - exact).abs() <= 0.5 + exact.abs() * 1e-9 + 1e-9);
        }

        #[test]
        fn add_rescale_is_within_a_step(a in -255i32..=255, b in -255i32..=255, ra in -4f64..4.0, rb in 0.01f64..4.0) {
            let ar = AddRescale::from_reals(ra, rb).unwrap();
            let exact = a as f64 * ra + b as f64 * rb;
            // rounding (<= 0.5) plus each factor's rounding to a multiple of 2^-shift
            let factors = (a.abs() + b.abs()) as f64 * 0.5 / 2f64.powi(ar.shift as i32);
            prop_assert!((ar.apply(a, b) as f64 - exact).abs() <= 0.5 + factors + 1e-9);
            // 8-bit codes add in 32 bits
            let sum = 255 * (ar.a_mul.unsigned_abs() as u64 + ar.b_mul.unsigned_abs() as u64)
                + (1u64 << (ar.shift - 1));
            prop_assert!(sum < 1 << 31);
        }
    }
}
