//! The one place where float functions are called.
//!
//! Every transcendental or rounding function the core uses goes through this module, which is
//! backed by [`libm`]. `libm` is pure Rust with a fixed algorithm per function, so the same input
//! gives the same bits on x86-64, AArch64 and the Cortex-M7 (DESIGN.md §5). nalgebra is built with
//! `libm-force`, so the few float functions it calls internally (`norm`, Cholesky's square root)
//! are libm's too.
//!
//! Rules kept here and everywhere in the core:
//! - no `mul_add` (fused results differ from unfused ones between targets);
//! - no `f32::sqrt`/`f64::sin`… methods from `std` (they may lower to platform intrinsics);
//! - plain `+ - * /` are IEEE-754 exact-rounded on every target and may be used freely.
//!
//! [`Real`] lets geometry and optimisation code be written once for `f32` (the Cortex-M7's FPU is
//! single precision) and `f64` (used where accuracy demands it; see the bundle adjustment docs).

/// A float type the core computes in: `f32` or `f64`.
///
/// The methods are named `r_*` so that they never clash with nalgebra's `ComplexField` methods;
/// call them through the free functions of this module (`math::sqrt(x)`).
pub trait Real: nalgebra::RealField + Copy + PartialOrd + core::fmt::Debug {
    /// Machine epsilon of the type.
    const EPS: Self;
    /// Converts an `f64` literal (rounding to nearest for `f32`).
    fn lit(v: f64) -> Self;
    /// Widens to `f64` exactly.
    fn to_f64(self) -> f64;
    /// Converts from `f32` exactly.
    fn from_f32(v: f32) -> Self;
    /// Narrows to `f32`, rounding to nearest.
    fn to_f32(self) -> f32;
    #[doc(hidden)]
    fn r_sqrt(self) -> Self;
    #[doc(hidden)]
    fn r_sin(self) -> Self;
    #[doc(hidden)]
    fn r_cos(self) -> Self;
    #[doc(hidden)]
    fn r_tan(self) -> Self;
    #[doc(hidden)]
    fn r_atan2(self, x: Self) -> Self;
    #[doc(hidden)]
    fn r_acos(self) -> Self;
    #[doc(hidden)]
    fn r_asin(self) -> Self;
    #[doc(hidden)]
    fn r_exp(self) -> Self;
    #[doc(hidden)]
    fn r_ln(self) -> Self;
    #[doc(hidden)]
    fn r_pow(self, e: Self) -> Self;
    #[doc(hidden)]
    fn r_floor(self) -> Self;
    #[doc(hidden)]
    fn r_ceil(self) -> Self;
    #[doc(hidden)]
    fn r_round(self) -> Self;
    #[doc(hidden)]
    fn r_abs(self) -> Self;
    #[doc(hidden)]
    fn r_is_finite(self) -> bool;
}

macro_rules! impl_real {
    ($t:ty, $eps:expr, $sqrt:path, $sin:path, $cos:path, $tan:path, $atan2:path, $acos:path,
     $asin:path, $exp:path, $ln:path, $pow:path, $floor:path, $ceil:path, $round:path, $abs:path) => {
        impl Real for $t {
            const EPS: Self = $eps;
            #[inline]
            fn lit(v: f64) -> Self {
                v as $t
            }
            #[inline]
            fn to_f64(self) -> f64 {
                self as f64
            }
            #[inline]
            fn from_f32(v: f32) -> Self {
                v as $t
            }
            #[inline]
            fn to_f32(self) -> f32 {
                self as f32
            }
            #[inline]
            fn r_sqrt(self) -> Self {
                $sqrt(self)
            }
            #[inline]
            fn r_sin(self) -> Self {
                $sin(self)
            }
            #[inline]
            fn r_cos(self) -> Self {
                $cos(self)
            }
            #[inline]
            fn r_tan(self) -> Self {
                $tan(self)
            }
            #[inline]
            fn r_atan2(self, x: Self) -> Self {
                $atan2(self, x)
            }
            #[inline]
            fn r_acos(self) -> Self {
                $acos(self)
            }
            #[inline]
            fn r_asin(self) -> Self {
                $asin(self)
            }
            #[inline]
            fn r_exp(self) -> Self {
                $exp(self)
            }
            #[inline]
            fn r_ln(self) -> Self {
                $ln(self)
            }
            #[inline]
            fn r_pow(self, e: Self) -> Self {
                $pow(self, e)
            }
            #[inline]
            fn r_floor(self) -> Self {
                $floor(self)
            }
            #[inline]
            fn r_ceil(self) -> Self {
                $ceil(self)
            }
            #[inline]
            fn r_round(self) -> Self {
                $round(self)
            }
            #[inline]
            fn r_abs(self) -> Self {
                $abs(self)
            }
            #[inline]
            fn r_is_finite(self) -> bool {
                // Exponent bits all ones means inf or NaN; no float function involved.
                self.to_bits() & <$t>::INFINITY.to_bits() != <$t>::INFINITY.to_bits()
            }
        }
    };
}

impl_real!(
    f32,
    f32::EPSILON,
    libm::sqrtf,
    libm::sinf,
    libm::cosf,
    libm::tanf,
    libm::atan2f,
    libm::acosf,
    libm::asinf,
    libm::expf,
    libm::logf,
    libm::powf,
    libm::floorf,
    libm::ceilf,
    libm::roundf,
    libm::fabsf
);
impl_real!(
    f64,
    f64::EPSILON,
    libm::sqrt,
    libm::sin,
    libm::cos,
    libm::tan,
    libm::atan2,
    libm::acos,
    libm::asin,
    libm::exp,
    libm::log,
    libm::pow,
    libm::floor,
    libm::ceil,
    libm::round,
    libm::fabs
);

/// Square root (libm; exact-rounded).
#[inline]
pub fn sqrt<T: Real>(x: T) -> T {
    x.r_sqrt()
}
/// Sine of radians.
#[inline]
pub fn sin<T: Real>(x: T) -> T {
    x.r_sin()
}
/// Cosine of radians.
#[inline]
pub fn cos<T: Real>(x: T) -> T {
    x.r_cos()
}
/// Tangent of radians.
#[inline]
pub fn tan<T: Real>(x: T) -> T {
    x.r_tan()
}
/// Four-quadrant arctangent of `y / x`, in (−π, π].
#[inline]
pub fn atan2<T: Real>(y: T, x: T) -> T {
    y.r_atan2(x)
}
/// Arccosine, in [0, π]; NaN outside [−1, 1] (clamp first).
#[inline]
pub fn acos<T: Real>(x: T) -> T {
    x.r_acos()
}
/// Arcsine, in [−π/2, π/2]; NaN outside [−1, 1].
#[inline]
pub fn asin<T: Real>(x: T) -> T {
    x.r_asin()
}
/// e^x.
#[inline]
pub fn exp<T: Real>(x: T) -> T {
    x.r_exp()
}
/// Natural logarithm.
#[inline]
pub fn ln<T: Real>(x: T) -> T {
    x.r_ln()
}
/// x^e.
#[inline]
pub fn pow<T: Real>(x: T, e: T) -> T {
    x.r_pow(e)
}
/// Largest integer ≤ x.
#[inline]
pub fn floor<T: Real>(x: T) -> T {
    x.r_floor()
}
/// Smallest integer ≥ x.
#[inline]
pub fn ceil<T: Real>(x: T) -> T {
    x.r_ceil()
}
/// Round half away from zero.
#[inline]
pub fn round<T: Real>(x: T) -> T {
    x.r_round()
}
/// |x|.
#[inline]
pub fn abs<T: Real>(x: T) -> T {
    x.r_abs()
}
/// Neither infinite nor NaN.
#[inline]
pub fn is_finite<T: Real>(x: T) -> bool {
    x.r_is_finite()
}
/// x clamped into [lo, hi]; NaN maps to `lo`.
#[inline]
pub fn clamp<T: Real>(x: T, lo: T, hi: T) -> T {
    if x > hi {
        hi
    } else if x >= lo {
        x
    } else {
        lo
    }
}

/// `x` as the nearest `i32` (half away from zero), saturating; NaN gives 0.
///
/// The one float→int conversion rule of the core (Rust's `as` saturates and maps NaN to 0 on
/// every target, so this is portable).
#[inline]
pub fn round_to_i32(x: f32) -> i32 {
    libm::roundf(x) as i32
}

/// π as `f32`.
pub const PI_F32: f32 = core::f32::consts::PI;

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn finite_detection() {
        assert!(is_finite(1.0f32));
        assert!(!is_finite(f32::NAN));
        assert!(!is_finite(f64::INFINITY));
        assert!(!is_finite(f64::NEG_INFINITY));
        assert!(is_finite(-0.0f64));
    }

    #[test]
    fn clamp_maps_nan_low() {
        assert_eq!(clamp(f32::NAN, -1.0, 1.0), -1.0);
        assert_eq!(clamp(2.0f64, -1.0, 1.0), 1.0);
        assert_eq!(round_to_i32(f32::NAN), 0);
        assert_eq!(round_to_i32(2.5), 3);
        assert_eq!(round_to_i32(-2.5), -3);
        assert_eq!(round_to_i32(1e20), i32::MAX);
    }
}
