//! Integer requantisation: the one rounding rule of the int8 runtime.
//!
//! A real multiplier `M > 0` (for a convolution `M = s_in · s_w[c] / s_out`) is stored as a Q31
//! mantissa `m ∈ [2³⁰, 2³¹)` and an exponent `shift ∈ [-31, 30]` with `M = m · 2^(shift − 31)`.
//! [`requantize`] computes `round(x · M)` **with one rounding step, rounding half up** (ties
//! toward +∞), from the exact 64-bit product `x · m`:
//!
//! `requantize(x, m, shift) = ⌊(x·m + 2^(r−1)) / 2^r⌋` with `r = 31 − shift`.
//!
//! This is the single rounding of CMSIS-NN and XNNPACK's `rndnu` requantisation. It differs from
//! rounding half away from zero (model format 2) only on exact ties of negative products, and
//! from TFLite/gemmlowp (`SaturatingRoundingDoublingHighMul` then `RoundingDivideByPOT`, two
//! roundings) by at most one unit on ties. Rounding half up needs no sign: the kernels add one
//! constant and shift (with the bias and the output zero point folded into that constant), two
//! instructions fewer per output than the symmetric rule. The exporter and the runtime share
//! this function, so the model and its runtime agree by construction. The result saturates to
//! `i32`. Everything here is integer arithmetic: bit-identical on every target.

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

    /// The nearest multiplier to the real `m` with at most `bits` significant mantissa bits
    /// (`1 ≤ bits ≤ 31`; `None` as for [`Self::from_f64`]). Host side.
    pub fn from_f64_bits(m: f64, bits: u32) -> Option<Self> {
        let q = Self::from_f64(m)?;
        if !(1..=31).contains(&bits) {
            return None;
        }
        let t = 31 - bits;
        if t == 0 {
            return Some(q);
        }
        // The real mantissa on `q`'s scale (`m = f · 2^(shift − 31)`, `f ∈ [2³⁰, 2³¹]`), rounded
        // afresh to `bits` bits from the real value, not from `q`'s rounded one.
        let f = m / crate::math::pow(2.0f64, f64::from(i32::from(q.shift) - 31));
        let mut r = crate::math::round(f / f64::from(1u32 << t)) as i64;
        let mut shift = q.shift;
        if r == 1 << bits {
            r >>= 1;
            shift = shift.checked_add(1)?;
        }
        Self::new(i32::try_from(r << t).ok()?, shift)
    }

    /// The multiplier the exporter stores for the real `m` and a channel whose accumulator is
    /// bounded by `bound` ([`acc_bound`]): the nearest one with the most significant bits that
    /// still has a [`narrow`] form (the 32-bit requantisation of the x86-64 kernels), if that
    /// keeps at least [`MIN_NARROW_BITS`] bits; else the Q31 [`Self::from_f64`]. Host side.
    pub fn for_bound(m: f64, bound: u64) -> Option<Self> {
        for bits in (MIN_NARROW_BITS..=31).rev() {
            if let Some(q) = Self::from_f64_bits(m, bits) {
                if narrow(q, bound).is_some() {
                    return Some(q);
                }
            }
        }
        Self::from_f64(m)
    }

    /// The real value (host side: reports and tests).
    pub fn to_f64(self) -> f64 {
        f64::from(self.mantissa) * crate::math::pow(2.0f64, f64::from(i32::from(self.shift) - 31))
    }
}

/// `round(x · m · 2^(shift − 31))`, half up, saturated to `i32`.
///
/// With `s = r − 1 ≥ 32` (multipliers below 1/4, all of a quantised network's) only the
/// product's high word `h = ⌊x·m / 2³²⌋` matters: `⌊(x·m + 2^s) / 2^(s+1)⌋ = ⌊(h + 2^(s−32)) /
/// 2^(s−31)⌋` (the low word never carries past the shift), one 32-bit add and shift. The
/// `tests` check it equals the direct formula.
#[inline(always)]
pub fn requantize(x: i32, m: Multiplier) -> i32 {
    let p = i64::from(x) * i64::from(m.mantissa);
    // s = r − 1 in [0, 61] for shift in [-31, 30].
    let s = (30 - i32::from(m.shift)) as u32;
    if s >= 32 {
        // |p| < 2^62: |h| < 2^30, and 2^(s−32) ≤ 2^29, so nothing overflows or saturates.
        let h = (p >> 32) as i32;
        return (h + (1 << (s - 32))) >> (s - 31);
    }
    // |p| < 2^62 and 2^s ≤ 2^31: the sum fits `i64`.
    let q = (p + (1i64 << s)) >> (s + 1);
    q.clamp(i64::from(i32::MIN), i64::from(i32::MAX)) as i32
}

/// Largest magnitude of a kernel's input value for an int8 tensor (its raw byte; the zero point
/// is folded into the bias).
pub const X_MAX_I8: u64 = 128;
/// Largest input value of the stem's `u8` image.
pub const X_MAX_IMAGE: u64 = 255;
/// Fewest significant bits the exporter gives a narrow multiplier ([`Multiplier::for_bound`]);
/// below this it keeps the Q31 mantissa. Ten bits put the multiplier within 2⁻¹⁰ of its real
/// value: at most 0.13 of an output step off at the int8 range's ends.
pub const MIN_NARROW_BITS: u32 = 10;

/// A bound on the accumulator of one output channel, `|acc| ≤ |bias − zp·Σw| + x_max·Σ|w|`, for a
/// kernel that sums `w·x` over raw inputs `|x| ≤ x_max` onto the bias with the input zero point
/// `zp` folded in (`bias − zp·Σw`, as every kernel here does).
pub fn acc_bound(bias: i32, zp: i32, weights: impl IntoIterator<Item = i8>, x_max: u64) -> u64 {
    let (sum, abs) = weights.into_iter().fold((0i64, 0u64), |(s, a), w| {
        (s + i64::from(w), a + u64::from(w.unsigned_abs()))
    });
    acc_bound_of_sums(bias, zp, sum, abs, x_max)
}

/// [`acc_bound`] from the channel's weight sum `Σw` and absolute sum `Σ|w|`.
#[inline]
pub fn acc_bound_of_sums(bias: i32, zp: i32, sum: i64, abs: u64, x_max: u64) -> u64 {
    (i64::from(bias) - i64::from(zp) * sum)
        .unsigned_abs()
        .saturating_add(x_max.saturating_mul(abs))
}

/// A multiplier in a form that needs only a 32-bit product: `x · m · 2^(shift − 31) =
/// x · mant · 2^−k` exactly (`mant` is the mantissa without its trailing zero bits).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Narrow {
    /// The mantissa without its trailing zero bits (odd).
    pub mant: i32,
    /// The right shift, `1 ≤ k ≤ 23`.
    pub k: u32,
}

impl Narrow {
    /// [`requantize`]`(x, m) + z` for `|x| ≤` the bound `m` was narrowed for and `|z| ≤ 128`:
    /// `(x·mant + 2^(k−1) + z·2^k) >> k`, all in `i32` (the zero point, a multiple of `2^k`,
    /// leaves the floor's remainder alone). A kernel that sums products onto a bias `b` may
    /// fold `b·mant` into the constant too (wrapping: the true sum is within `i32`, so its value
    /// mod 2³² is the sum). (The AVX2 kernels' eight-lane form.)
    #[inline(always)]
    pub fn requantize_plus(self, x: i32, z: i32) -> i32 {
        x.wrapping_mul(self.mant).wrapping_add(self.rounding(z)) >> self.k
    }

    /// The constant [`Self::requantize_plus`] adds before its shift: `2^(k−1) + z·2^k`.
    #[inline(always)]
    pub fn rounding(self, z: i32) -> i32 {
        (1i32 << (self.k - 1)).wrapping_add(z << self.k)
    }
}

/// The narrow form of `m` for accumulators `|x| ≤ bound` (see [`acc_bound`]), if one exists: the
/// product `x · mant`, the rounding constant and an output zero point `|z| ≤ 128` folded in as
/// `z · 2^k` must together stay below `2³¹` in magnitude.
pub fn narrow(m: Multiplier, bound: u64) -> Option<Narrow> {
    let tz = m.mantissa.trailing_zeros();
    let mant = m.mantissa >> tz;
    let k = (31 - i32::from(m.shift)) - tz as i32;
    if !(1..=23).contains(&k) {
        return None;
    }
    let k = k as u32;
    let top = bound
        .checked_mul(mant as u64)?
        .checked_add((1u64 << (k - 1)) + (1u64 << (k + 7)) + 1)?;
    (top <= i32::MAX as u64).then_some(Narrow { mant, k })
}

/// Largest right shift of [`shift_round`] (the residual add's `shift`).
pub const MAX_ADD_SHIFT: u8 = 30;

/// `round(x / 2^s)`, half up: [`requantize`] by the multiplier `2^-s` exactly (mantissa `2³⁰`,
/// exponent `1 − s`), without the multiply: `⌊(x + 2^(s−1)) / 2^s⌋`, `x` itself for `s = 0`.
/// `s ≤` [`MAX_ADD_SHIFT`]. Exact for every `x` (the sum is formed in `i64`; a kernel whose sums
/// are bounded, as the residual add's below `2²⁴`, forms it in `i32`).
#[inline(always)]
pub fn shift_round(x: i32, s: u8) -> i32 {
    let s = u32::from(s.min(MAX_ADD_SHIFT));
    let half = (1i64 << s) >> 1;
    ((i64::from(x) + half) >> s) as i32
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
    fn ties_round_up() {
        // M = 0.5 exactly: m = 2^30, shift = 0.
        let half = Multiplier::new(1 << 30, 0).unwrap();
        assert_eq!(requantize(1, half), 1);
        assert_eq!(requantize(-1, half), 0);
        assert_eq!(requantize(3, half), 2);
        assert_eq!(requantize(-3, half), -1);
        assert_eq!(requantize(2, half), 1);
        assert_eq!(requantize(-2, half), -1);
        assert_eq!(requantize(0, half), 0);
        // The same at a network's scale (M = 2^-20, the high-word path): ±2^19 are ties.
        let small = Multiplier::new(1 << 30, -19).unwrap();
        assert_eq!(requantize(1 << 19, small), 1);
        assert_eq!(requantize(-(1 << 19), small), 0);
        assert_eq!(requantize((1 << 19) - 1, small), 0);
        assert_eq!(requantize(-(1 << 19) - 1, small), -1);
        assert_eq!(requantize(3 << 19, small), 2);
        assert_eq!(requantize(-(3 << 19), small), -1);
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
        let q = (p + half) >> r;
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

    /// The narrow form on every accumulator of a range, with few-bit mantissas and small shifts
    /// (exact ties every `2^k / gcd` steps), at the extreme zero points.
    #[test]
    fn narrow_form_at_every_tie() {
        for mant in [1i32, 3, 5, 7, 255] {
            for k in 1..=12u32 {
                let m = Multiplier::from_f64(f64::from(mant) / f64::from(1u32 << k)).unwrap();
                let bound = 1u64 << 13;
                let Some(n) = narrow(m, bound) else {
                    panic!("{mant}/2^{k}: no narrow form");
                };
                assert_eq!((n.mant, n.k), (mant, k), "{mant}/2^{k}");
                for z in [-128, 127, 0, 5] {
                    for x in -(1i32 << 13)..=(1 << 13) {
                        assert_eq!(
                            n.requantize_plus(x, z),
                            requantize(x, m) + z,
                            "x={x} {mant}/2^{k}"
                        );
                    }
                }
            }
        }
        // Past the bound's room: no narrow form.
        let m = Multiplier::from_f64(3.0 / 1024.0).unwrap();
        assert!(narrow(m, 1 << 29).is_some());
        assert!(narrow(m, 1 << 30).is_none());
        assert!(narrow(Multiplier::from_f64(1e-9).unwrap(), 1).is_none());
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
        assert_eq!(shift_round(-5, 1), -2);
        assert_eq!(shift_round(-6, 1), -3);
        assert_eq!(shift_round(-7, 0), -7);
        assert_eq!(shift_round(i32::MAX, MAX_ADD_SHIFT), 2);
        assert_eq!(shift_round(i32::MIN, MAX_ADD_SHIFT), -2);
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

        /// The exporter's narrow multipliers: near the real value, and their 32-bit form is
        /// the reference rounding plus the zero point for every accumulator within the bound.
        #[test]
        fn narrow_form_is_the_reference(m in prop_oneof![1e-7f64..1e-3, 1e-3f64..0.25], lb in 4u32..24, frac in 0.0f64..1.0,
                                        z in -128i32..=127, xs in proptest::collection::vec(any::<i32>(), 8)) {
            let bound = 1u64 << lb;
            let q = Multiplier::for_bound(m, bound).unwrap();
            prop_assert!((q.to_f64() - m).abs() <= m * 2f64.powi(-(MIN_NARROW_BITS as i32)), "{m} {q:?}");
            match narrow(q, bound) {
                Some(n) => {
                    let b = bound as i64;
                    let edge = [0, 1, -1, b, -b, b - 1, 1 - b, (b as f64 * frac) as i64];
                    for x in edge.into_iter().chain(xs.iter().map(|&x| i64::from(x) % (b + 1))) {
                        let x = x as i32;
                        prop_assert_eq!(n.requantize_plus(x, z), requantize(x, q) + z, "x={} q={:?}", x, q);
                    }
                }
                // Only a bound too large for ten bits, or a multiplier so small that its shift
                // leaves no room for the zero point (`k > 23`), keeps the Q31 mantissa.
                None => prop_assert!(bound >= (1 << 20) || m < 1.0 / 8192.0, "{m} {bound} {q:?}"),
            }
        }

        #[test]
        fn requantize_is_nearest(x in -(1i32 << 24)..(1i32 << 24), m in 1e-6f64..4.0) {
            let q = Multiplier::from_f64(m).unwrap();
            let e = exact(x, q);
            let r = requantize(x, q);
            prop_assert!((f64::from(r) - e).abs() <= 0.5 + 1e-9, "x={x} m={m} r={r} e={e}");
            // Mirrored, the same but on a tie (which rounds up either way).
            let n = requantize(-x, q);
            prop_assert!(n == -r || n == 1 - r, "x={x} m={m} r={r} -x: {n}");
        }
    }
}
