//! The robust kernel: Huber on the Mahalanobis norm with a per-observation threshold.
//!
//! With `s = e² = rᵀΩr` and threshold `δ ≥ 0`:
//! `ρ(s) = s` for `s ≤ δ²`, else `2δ·√s − δ²` (continuous with continuous first derivative);
//! `ρ'(s) = 1` inside, `δ/√s` outside. IV-SLAM's threshold is `δ_k = sqrt(χ²₀.₉₅(dof)) · q_k`
//! ([`huber_delta`]), `q_k = (1 − c_k)/(1 + c_k)` the costmap quality at the keypoint; q = 1
//! reproduces ORB-SLAM2's fixed thresholds.
//!
//! Weighting is IRLS (`ρ'` multiplies `JᵀΩJ` and `JᵀΩr`), not the Triggs correction; see
//! [`crate::ba`] for why this matches Ceres on Huber.
//!
//! `δ → 0` is safe: outside the threshold `√s > δ ≥ 0`, so the weight never divides by zero, and
//! `δ = 0` is handled first (`ρ = 0`, `ρ' = 0`: the observation carries no weight).

use crate::math::{self, Real};

/// χ² 95 % quantile, 3 degrees of freedom (stereo residual; ORB-SLAM2's `7.815`).
pub const CHI2_STEREO_95: f32 = 7.815;
/// χ² 95 % quantile, 2 degrees of freedom (mono residual; ORB-SLAM2's `5.991`).
pub const CHI2_MONO_95: f32 = 5.991;

/// χ²₀.₉₅ of a residual with `dof` degrees of freedom (3 → stereo, anything else → mono).
#[inline]
pub fn chi2_95<T: Real>(dof: u8) -> T {
    if dof >= 3 {
        <T as Real>::from_f32(CHI2_STEREO_95)
    } else {
        <T as Real>::from_f32(CHI2_MONO_95)
    }
}

/// `δ = sqrt(χ²₀.₉₅(dof)) · q`, q clamped to `[0, ∞)` (NaN → 0).
#[inline]
pub fn huber_delta<T: Real>(dof: u8, quality: T) -> T {
    let q = if quality > T::zero() && math::is_finite(quality) {
        quality
    } else {
        T::zero()
    };
    math::sqrt(chi2_95::<T>(dof)) * q
}

/// Huber loss value and IRLS weight at one squared error.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Huber<T> {
    /// `ρ(s)`.
    pub rho: T,
    /// `ρ'(s)`, the IRLS weight.
    pub weight: T,
}

/// `ρ(s)` and `ρ'(s)` of the Huber loss with threshold `delta` at `s = e²` (`s ≥ 0`).
#[inline]
pub fn huber<T: Real>(s: T, delta: T) -> Huber<T> {
    if !(delta > T::zero()) {
        return Huber {
            rho: T::zero(),
            weight: T::zero(),
        };
    }
    if s <= delta * delta {
        return Huber {
            rho: s,
            weight: T::one(),
        };
    }
    let e = math::sqrt(s);
    Huber {
        rho: T::lit(2.0) * delta * e - delta * delta,
        weight: delta / e,
    }
}

/// `ρ(s)` and weight with the kernel on (`huber`) or off (`ρ = s`, weight 1).
#[inline]
pub fn kernel<T: Real>(s: T, delta: T, robust: bool) -> Huber<T> {
    if robust {
        huber(s, delta)
    } else {
        Huber {
            rho: s,
            weight: T::one(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn huber_is_continuous_and_derivative_matches() {
        let d = 2.0f64;
        let inside = huber(d * d - 1e-9, d);
        let outside = huber(d * d + 1e-9, d);
        assert!((inside.rho - outside.rho).abs() < 1e-8);
        assert!((inside.weight - outside.weight).abs() < 1e-8);
        for s in [0.1, 3.0, 5.0, 40.0, 1e4] {
            let h = 1e-6 * s;
            let num = (huber(s + h, d).rho - huber(s - h, d).rho) / (2.0 * h);
            assert!((num - huber(s, d).weight).abs() < 1e-6, "s={s}");
        }
    }

    #[test]
    fn zero_threshold_is_safe() {
        for s in [0.0f32, 1e-30, 1.0, 1e30] {
            let h = huber(s, 0.0);
            assert_eq!(h.rho, 0.0);
            assert_eq!(h.weight, 0.0);
        }
        let tiny = huber(1.0f32, 1e-30);
        assert!(tiny.weight.is_finite() && tiny.rho.is_finite());
        assert_eq!(huber_delta::<f32>(3, f32::NAN), 0.0);
        assert_eq!(huber_delta::<f32>(2, -1.0), 0.0);
        assert!((huber_delta::<f64>(3, 1.0) - 7.815f64.sqrt()).abs() < 1e-6);
        assert!((huber_delta::<f64>(2, 0.5) - 0.5 * 5.991f64.sqrt()).abs() < 1e-6);
    }
}
