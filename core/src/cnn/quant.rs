//! Integer requantisation: the one rounding rule of the int8 runtime.
//!
//! A real multiplier `M > 0` (for a convolution `M = s_in · s_w[c] / s_out`) is stored as a Q31
//! mantissa `m ∈ [2³⁰, 2³¹)` and an exponent `shift ∈ [-31, 30]` with `M = m · 2^(shift − 31)`.
//! [`requantize`] computes `round(x · M)` **with one rounding step, rounding half away from
//! zero**, from the exact 64-bit product `x · m`:
//!
//! `requantize(x, m, shift) = sign(x·m) · ⌊(|x·m| + 2^(r−1)) / 2^r⌋` with `r = 31 − shift`.
//!
//! This differs from TFLite/gemmlowp (`SaturatingRoundingDoublingHighMul` followed by
//! `RoundingDivideByPOT`, which rounds twice) by at most one unit on exact ties; the exporter and
//! the runtime share this function, so the model and its runtime agree by construction. The
//! result saturates to `i32`. Everything here is integer arithmetic: bit-identical on every target.

/// Smallest accepted exponent of a multiplier (`M ≥ 2^-32`).
pub const MIN_SHIFT: i8 = -31;
/// Largest accepted exponent of a multiplier (`M < 2^30`).
pub const MAX_SHIFT: i8 = 30;
/// Smallest accepted Q31 mantissa (normalised: `m ≥ 2³⁰`).
pub const MIN_MANTISSA: i32 = 1 << 30;

/// A fixed-point multiplier `m · 2^(shift − 31)`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Multiplier {
    /// Q31 mantissa in `[2³⁰, 2³¹)`.
    pub mantissa: i32,
    /// Exponent in `[MIN_SHIFT, MAX_SHIFT]`.
    pub shift: i8,
}

impl Multiplier {
    /// A checked multiplier (normalised mantissa, exponent in range).
    pub fn new(mantissa: i32, shift: i8) -> Option<Self> {
        if mantissa >= MIN_MANTISSA && (MIN_SHIFT..=MAX_SHIFT).contains(&shift) {
            Some(Self { mantissa, shift })
        } else {
            None
        }
    }

    /// The nearest multiplier to the real `m` (`None` for `m` not finite, ≤ 0 or out of
    /// range). Host side: the exporter uses it; the runtime never touches floats.
    pub fn from_f64(m: f64) -> Option<Self> {
        if !(m > 0.0) || !m.is_finite() {
            return None;
        }
        // m = f · 2^e with f in [0.5, 1).
        let mut e = 0i32;
        let mut f = m;
        while f >= 1.0 {
            f *= 0.5;
            e += 1;
        }
        while f < 0.5 {
            f *= 2.0;
            e -= 1;
            if e < -64 {
                return None;
            }
        }
        let mut q = crate::math::round(f * 2_147_483_648.0) as i64;
        if q == 1 << 31 {
            q /= 2;
            e += 1;
        }
        let shift = i8::try_from(e).ok()?;
        Self::new(i32::try_from(q).ok()?, shift)
    }

    /// The real value (host side: reports and tests).
    pub fn to_f64(self) -> f64 {
        f64::from(self.mantissa) * crate::math::pow(2.0f64, f64::from(i32::from(self.shift) - 31))
    }
}

/// `round(x · m · 2^(shift − 31))`, half away from zero, saturated to `i32`.
///
/// Computed on the magnitude: with `k = ⌊|x·m| / 2^(r−1)⌋`, `⌊(|x·m| + 2^(r−1)) / 2^r⌋ =
/// ⌊(k + 1) / 2⌋` (the remainder below `2^(r−1)` never carries), which needs no 64-bit
/// addition; for `r − 1 ≥ 32` (multipliers below 2⁻¹, all of a quantised network's) `k` is a
/// 32-bit shift of the product's high word. The `tests` check it equals the direct formula.
#[inline(always)]
pub fn requantize(x: i32, m: Multiplier) -> i32 {
    let p = i64::from(x) * i64::from(m.mantissa);
    let neg = p < 0;
    let a = p.unsigned_abs();
    // s = r − 1 in [0, 61] for shift in [-31, 30].
    let s = (30 - i32::from(m.shift)) as u32;
    let q = if s >= 32 {
        // |p| < 2^62, so k < 2^30 and no saturation can occur.
        let k = ((a >> 32) as u32) >> (s - 32);
        let q = (k + 1) >> 1;
        return if neg { -(q as i32) } else { q as i32 };
    } else {
        ((a >> s) + 1) >> 1
    };
    if neg {
        if q >= 1 << 31 {
            i32::MIN
        } else {
            -(q as i32)
        }
    } else {
        q.min(i32::MAX as u64) as i32
    }
}

/// Largest right shift of [`shift_round`] (the residual add's `shift`).
pub const MAX_ADD_SHIFT: u8 = 30;

/// `round(x / 2^s)`, half away from zero: [`requantize`] by the multiplier `2^-s` exactly
/// (mantissa `2³⁰`, exponent `1 − s`), without the multiply. `s ≤` [`MAX_ADD_SHIFT`]; `|x| < 2³¹`
/// minus `2^(s−1)` (the residual add's sums are below `2²⁴`), so nothing overflows.
#[inline(always)]
pub fn shift_round(x: i32, s: u8) -> i32 {
    let s = u32::from(s.min(MAX_ADD_SHIFT));
    let half = (1u32 << s) >> 1;
    let q = (x.unsigned_abs().saturating_add(half) >> s) as i32;
    if x < 0 {
        q.wrapping_neg()
    } else {
        q
    }
}

/// Requantises an accumulator to an int8 activation: `clamp(requantize(acc) + zp, lo, hi)`.
#[inline(always)]
pub fn to_i8(acc: i32, m: Multiplier, zero_point: i8, lo: i8, hi: i8) -> i8 {
    let v = requantize(acc, m).saturating_add(i32::from(zero_point));
    v.clamp(i32::from(lo), i32::from(hi)) as i8
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn exact(x: i32, m: Multiplier) -> f64 {
        f64::from(x) * m.to_f64()
    }

    #[test]
    fn ties_round_away_from_zero() {
        // M = 0.5 exactly: m = 2^30, shift = 0.
        let half = Multiplier::new(1 << 30, 0).unwrap();
        assert_eq!(requantize(1, half), 1);
        assert_eq!(requantize(-1, half), -1);
        assert_eq!(requantize(3, half), 2);
        assert_eq!(requantize(-3, half), -2);
        assert_eq!(requantize(2, half), 1);
        assert_eq!(requantize(0, half), 0);
    }

    #[test]
    fn multiplier_round_trip_and_limits() {
        for &m in &[1e-9, 0.001, 0.37, 0.5, 0.999_999_999_9, 1.0, 3.0, 1000.0] {
            let q = Multiplier::from_f64(m).unwrap();
            assert!((q.to_f64() - m).abs() <= m * 1e-9, "{m}");
        }
        assert!(Multiplier::from_f64(0.0).is_none());
        assert!(Multiplier::from_f64(-1.0).is_none());
        assert!(Multiplier::from_f64(f64::NAN).is_none());
        assert!(Multiplier::from_f64(1e-30).is_none());
        assert!(Multiplier::from_f64(1e12).is_none());
        assert!(Multiplier::new(5, 0).is_none());
        assert!(Multiplier::new(1 << 30, 31).is_none());
        // Saturation.
        let big = Multiplier::from_f64(1e6).unwrap();
        assert_eq!(requantize(i32::MAX, big), i32::MAX);
        assert_eq!(requantize(i32::MIN, big), i32::MIN);
    }

    /// The defining formula, on `i64`.
    fn requantize_direct(x: i32, m: Multiplier) -> i32 {
        let p = i64::from(x) * i64::from(m.mantissa);
        let r = (31 - i32::from(m.shift)) as u32;
        let half = 1i64 << (r - 1);
        let q = if p >= 0 {
            (p + half) >> r
        } else {
            -((-p + half) >> r)
        };
        q.clamp(i64::from(i32::MIN), i64::from(i32::MAX)) as i32
    }

    #[test]
    fn fast_path_equals_formula_at_the_edges() {
        for shift in MIN_SHIFT..=MAX_SHIFT {
            for mantissa in [MIN_MANTISSA, MIN_MANTISSA + 1, i32::MAX - 1, i32::MAX] {
                let m = Multiplier::new(mantissa, shift).unwrap();
                for x in [
                    0,
                    1,
                    -1,
                    2,
                    -2,
                    3,
                    -3,
                    1 << 20,
                    -(1 << 20),
                    i32::MAX,
                    i32::MIN,
                    i32::MIN + 1,
                ] {
                    assert_eq!(requantize(x, m), requantize_direct(x, m), "x={x} m={m:?}");
                }
            }
        }
    }

    #[test]
    fn shift_round_is_requantize_by_a_power_of_two() {
        for s in 0..=MAX_ADD_SHIFT {
            let m = Multiplier::new(1 << 30, 1 - s as i8).unwrap();
            let h = 1i32 << s.max(1);
            for x in [
                0,
                1,
                -1,
                2,
                -2,
                3,
                -3,
                h / 2,
                -h / 2,
                h / 2 - 1,
                1 - h / 2,
                h,
                -h,
                1 << 24,
                -(1 << 24),
                (1 << 25) - 1,
                1 - (1 << 25),
            ] {
                assert_eq!(shift_round(x, s), requantize(x, m), "x={x} s={s}");
            }
        }
        assert_eq!(shift_round(5, 1), 3);
        assert_eq!(shift_round(-5, 1), -3);
        assert_eq!(shift_round(-7, 0), -7);
    }

    proptest! {
        #[test]
        fn shift_round_equals_requantize(x in -(1i32 << 25)..(1i32 << 25), s in 0..=MAX_ADD_SHIFT) {
            let m = Multiplier::new(1 << 30, 1 - s as i8).unwrap();
            prop_assert_eq!(shift_round(x, s), requantize(x, m));
        }

        #[test]
        fn fast_path_equals_formula(x in any::<i32>(), mantissa in MIN_MANTISSA..=i32::MAX, shift in MIN_SHIFT..=MAX_SHIFT) {
            let m = Multiplier::new(mantissa, shift).unwrap();
            prop_assert_eq!(requantize(x, m), requantize_direct(x, m));
        }

        #[test]
        fn requantize_is_nearest(x in -(1i32 << 24)..(1i32 << 24), m in 1e-6f64..4.0) {
            let q = Multiplier::from_f64(m).unwrap();
            let e = exact(x, q);
            let r = requantize(x, q);
            prop_assert!((f64::from(r) - e).abs() <= 0.5 + 1e-9, "x={x} m={m} r={r} e={e}");
            prop_assert_eq!(requantize(-x, q), -r);
        }
    }
}
