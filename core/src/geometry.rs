//! Rigid-body geometry: SO(3) and SE(3) with exp/log, composition, inverse and action on points.
//!
//! **Frame naming.** A transform named `a_from_b` maps coordinates of a point expressed in frame
//! `b` into frame `a`: `p_a = a_from_b * p_b`; they chain as `a_from_c = a_from_b * b_from_c`.
//! The camera frame is x right, y down, z forward (optical axis).
//!
//! **Tangent space.** A twist is `ξ = (ρ, ω)` ∈ ℝ⁶, translation part first, rotation part last
//! (Sophus/Basalt order). `Se3::exp(ξ)` = `[[exp(ω), V(ω)·ρ], [0, 1]]` with
//! `V(ω) = I + (1 − cos θ)/θ²·[ω]× + (θ − sin θ)/θ³·[ω]×²`, θ = |ω|. Optimisers perturb on the
//! **left**: `T ← exp(δ)·T`, so `∂(exp(δ)·T·p)/∂δ |₀ = [I | −[T·p]×]` ([`d_exp_act_d_delta`]).
//!
//! Small angles (θ² below a type-dependent threshold) use Taylor expansions, so exp/log are
//! smooth through 0 and never divide by zero; `log` is defined for every rotation, including
//! θ = π.

use crate::math::{self, Real};
use nalgebra::{Matrix3, Vector3, Vector6};

/// `[v]×`, the skew-symmetric matrix with `[v]× · p = v × p`.
#[inline]
pub fn skew<T: Real>(v: &Vector3<T>) -> Matrix3<T> {
    let z = T::zero();
    Matrix3::new(z, -v.z, v.y, v.z, z, -v.x, -v.y, v.x, z)
}

/// θ² below which exp/log use Taylor series.
fn small_angle_sq<T: Real>() -> T {
    // ~ (ε^(1/2)): series truncation error below rounding error.
    math::sqrt(T::EPS) * T::lit(10.0)
}

/// A rotation, stored as an orthonormal matrix.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct So3<T: Real> {
    m: Matrix3<T>,
}

impl<T: Real> Default for So3<T> {
    fn default() -> Self {
        Self::identity()
    }
}

impl<T: Real> So3<T> {
    /// The identity rotation.
    pub fn identity() -> Self {
        Self {
            m: Matrix3::identity(),
        }
    }

    /// A rotation from a matrix, re-orthonormalised; `None` if it is not finite or is far
    /// from a rotation (determinant not within 10 % of +1).
    pub fn from_matrix(m: &Matrix3<T>) -> Option<Self> {
        if !m.iter().all(|&x| math::is_finite(x)) {
            return None;
        }
        let det = m.determinant();
        if !(det > T::lit(0.9) && det < T::lit(1.1)) {
            return None;
        }
        Some(Self { m: *m }.normalized())
    }

    /// Gram–Schmidt re-orthonormalisation (keeps accumulated products on the manifold).
    pub fn normalized(&self) -> Self {
        let c0 = self.m.column(0).into_owned();
        let c1 = self.m.column(1).into_owned();
        let x = c0 / math::sqrt(c0.dot(&c0));
        let y0 = c1 - x * x.dot(&c1);
        let y = y0 / math::sqrt(y0.dot(&y0));
        let z = x.cross(&y);
        Self {
            m: Matrix3::from_columns(&[x, y, z]),
        }
    }

    /// The rotation matrix.
    #[inline]
    pub fn matrix(&self) -> &Matrix3<T> {
        &self.m
    }

    /// exp(ω): rotation by |ω| radians about ω/|ω| (Rodrigues).
    pub fn exp(w: &Vector3<T>) -> Self {
        let theta2 = w.dot(w);
        let k = skew(w);
        let (a, b) = if theta2 < small_angle_sq::<T>() {
            // sin θ/θ ≈ 1 − θ²/6, (1 − cos θ)/θ² ≈ 1/2 − θ²/24
            (
                T::one() - theta2 / T::lit(6.0),
                T::lit(0.5) - theta2 / T::lit(24.0),
            )
        } else {
            let theta = math::sqrt(theta2);
            (
                math::sin(theta) / theta,
                (T::one() - math::cos(theta)) / theta2,
            )
        };
        Self {
            m: Matrix3::identity() + k * a + k * k * b,
        }
    }

    /// log(R): the rotation vector ω with exp(ω) = R, |ω| ∈ [0, π].
    pub fn log(&self) -> Vector3<T> {
        let m = &self.m;
        let half = T::lit(0.5);
        let cos_theta = math::clamp((m.trace() - T::one()) * half, -T::one(), T::one());
        let axis_sin = Vector3::new(
            m[(2, 1)] - m[(1, 2)],
            m[(0, 2)] - m[(2, 0)],
            m[(1, 0)] - m[(0, 1)],
        ) * half;
        let sin_theta = math::sqrt(axis_sin.dot(&axis_sin));
        let theta = math::atan2(sin_theta, cos_theta);
        if theta * theta < small_angle_sq::<T>() {
            // θ/sin θ ≈ 1 + θ²/6
            return axis_sin * (T::one() + theta * theta / T::lit(6.0));
        }
        if cos_theta > T::lit(-0.7) {
            return axis_sin * (theta / sin_theta);
        }
        // Near π: recover the axis from the symmetric part, R + Rᵀ = 2 cos θ I + 2(1 − cos θ) a aᵀ.
        let one_minus = T::one() - cos_theta;
        let d = Vector3::new(m[(0, 0)], m[(1, 1)], m[(2, 2)]);
        let mut best = 0;
        for i in 1..3 {
            if d[i] > d[best] {
                best = i;
            }
        }
        let mut a = Vector3::zeros();
        let ab = math::sqrt(math::clamp(
            (d[best] - cos_theta) / one_minus,
            T::zero(),
            T::one(),
        ));
        a[best] = ab;
        for i in 0..3 {
            if i != best {
                a[i] = (m[(i, best)] + m[(best, i)]) * half / (one_minus * ab);
            }
        }
        let n = math::sqrt(a.dot(&a));
        a /= n;
        // Sign: align with the antisymmetric part (which is sin θ · a).
        if a.dot(&axis_sin) < T::zero() {
            a = -a;
        }
        a * theta
    }

    /// The inverse rotation (transpose).
    #[inline]
    pub fn inverse(&self) -> Self {
        Self {
            m: self.m.transpose(),
        }
    }

    /// R · p.
    #[inline]
    pub fn act(&self, p: &Vector3<T>) -> Vector3<T> {
        self.m * p
    }
}

impl<T: Real> core::ops::Mul for So3<T> {
    type Output = So3<T>;
    fn mul(self, rhs: So3<T>) -> So3<T> {
        So3 { m: self.m * rhs.m }
    }
}

impl So3<f32> {
    /// The identity rotation as a constant (for `const fn` constructors of fixed-size state).
    pub const IDENTITY: Self = Self {
        m: Matrix3::from_array_storage(nalgebra::ArrayStorage([
            [1.0, 0.0, 0.0],
            [0.0, 1.0, 0.0],
            [0.0, 0.0, 1.0],
        ])),
    };
}

/// A rigid transform `p ↦ R·p + t`. Name values by frames: `world_from_cam`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Se3<T: Real> {
    /// Rotation part.
    pub rot: So3<T>,
    /// Translation part.
    pub trans: Vector3<T>,
}

impl<T: Real> Default for Se3<T> {
    fn default() -> Self {
        Self::identity()
    }
}

/// `V(ω)` of the SE(3) exponential and its inverse.
fn v_matrix<T: Real>(w: &Vector3<T>) -> Matrix3<T> {
    let theta2 = w.dot(w);
    let k = skew(w);
    let (b, c) = if theta2 < small_angle_sq::<T>() {
        (
            T::lit(0.5) - theta2 / T::lit(24.0),
            T::lit(1.0 / 6.0) - theta2 / T::lit(120.0),
        )
    } else {
        let theta = math::sqrt(theta2);
        (
            (T::one() - math::cos(theta)) / theta2,
            (theta - math::sin(theta)) / (theta2 * theta),
        )
    };
    Matrix3::identity() + k * b + k * k * c
}

fn v_inverse<T: Real>(w: &Vector3<T>) -> Matrix3<T> {
    let theta2 = w.dot(w);
    let k = skew(w);
    let c = if theta2 < small_angle_sq::<T>() {
        T::lit(1.0 / 12.0) + theta2 / T::lit(720.0)
    } else {
        let theta = math::sqrt(theta2);
        let half = theta * T::lit(0.5);
        // (1 − (θ/2)·cot(θ/2)) / θ², written with sin/cos to be exact away from 0 and 2π.
        (T::one() - half * math::cos(half) / math::sin(half)) / theta2
    };
    Matrix3::identity() - k * T::lit(0.5) + k * k * c
}

impl Se3<f32> {
    /// The identity transform as a constant (for `const fn` constructors).
    pub const IDENTITY: Self = Self {
        rot: So3::IDENTITY,
        trans: Vector3::new(0.0, 0.0, 0.0),
    };
}

impl<T: Real> Se3<T> {
    /// The identity transform.
    pub fn identity() -> Self {
        Self {
            rot: So3::identity(),
            trans: Vector3::zeros(),
        }
    }

    /// From a rotation and a translation.
    pub fn new(rot: So3<T>, trans: Vector3<T>) -> Self {
        Self { rot, trans }
    }

    /// exp(ξ), ξ = (ρ, ω).
    pub fn exp(xi: &Vector6<T>) -> Self {
        let rho = Vector3::new(xi[0], xi[1], xi[2]);
        let w = Vector3::new(xi[3], xi[4], xi[5]);
        Self {
            rot: So3::exp(&w),
            trans: v_matrix(&w) * rho,
        }
    }

    /// log(T) = ξ = (ρ, ω) with exp(ξ) = T.
    pub fn log(&self) -> Vector6<T> {
        let w = self.rot.log();
        let rho = v_inverse(&w) * self.trans;
        Vector6::new(rho.x, rho.y, rho.z, w.x, w.y, w.z)
    }

    /// The inverse transform: `b_from_a` from `a_from_b`.
    pub fn inverse(&self) -> Self {
        let r = self.rot.inverse();
        Self {
            trans: -(r.act(&self.trans)),
            rot: r,
        }
    }

    /// T · p.
    #[inline]
    pub fn act(&self, p: &Vector3<T>) -> Vector3<T> {
        self.rot.act(p) + self.trans
    }

    /// The transform in another precision.
    pub fn cast<U: Real>(&self) -> Se3<U> {
        let m = self.rot.matrix().map(|x| U::lit(x.to_f64()));
        Se3 {
            rot: So3 { m },
            trans: self.trans.map(|x| U::lit(x.to_f64())),
        }
    }

    /// Whether every entry is finite.
    pub fn is_finite(&self) -> bool {
        self.rot
            .matrix()
            .iter()
            .chain(self.trans.iter())
            .all(|&x| math::is_finite(x))
    }
}

impl<T: Real> core::ops::Mul for Se3<T> {
    type Output = Se3<T>;
    /// Composition: `a_from_b * b_from_c = a_from_c`.
    fn mul(self, rhs: Se3<T>) -> Se3<T> {
        Se3 {
            rot: self.rot * rhs.rot,
            trans: self.rot.act(&rhs.trans) + self.trans,
        }
    }
}

/// `∂(exp(δ)·q)/∂δ` at δ = 0 for a transformed point `q = T·p`: the 3×6 matrix `[I | −[q]×]`.
pub fn d_exp_act_d_delta<T: Real>(q: &Vector3<T>) -> nalgebra::Matrix3x6<T> {
    let s = skew(q);
    let mut j = nalgebra::Matrix3x6::zeros();
    for r in 0..3 {
        j[(r, r)] = T::one();
        for c in 0..3 {
            j[(r, 3 + c)] = -s[(r, c)];
        }
    }
    j
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn vec3() -> impl Strategy<Value = Vector3<f64>> {
        (-3.0..3.0f64, -3.0..3.0f64, -3.0..3.0f64).prop_map(|(a, b, c)| Vector3::new(a, b, c))
    }
    fn rotvec() -> impl Strategy<Value = Vector3<f64>> {
        // |ω| < π so that log(exp(ω)) = ω holds.
        vec3().prop_map(|v| {
            let n = v.norm();
            if n > 3.1 {
                v * (3.1 / n)
            } else {
                v
            }
        })
    }
    fn twist() -> impl Strategy<Value = Vector6<f64>> {
        (vec3(), rotvec()).prop_map(|(r, w)| Vector6::new(r.x, r.y, r.z, w.x, w.y, w.z))
    }

    proptest! {
        #[test]
        fn so3_exp_log_round_trip(w in rotvec()) {
            let r = So3::exp(&w);
            prop_assert!((r.log() - w).norm() < 1e-9);
            let rtr = r.matrix().transpose() * r.matrix();
            prop_assert!((rtr - Matrix3::identity()).norm() < 1e-12);
        }

        #[test]
        fn se3_exp_log_round_trip(xi in twist()) {
            let t = Se3::exp(&xi);
            prop_assert!((t.log() - xi).norm() < 1e-8, "{:?} vs {:?}", t.log(), xi);
        }

        #[test]
        fn se3_inverse_is_identity(xi in twist(), p in vec3()) {
            let t = Se3::exp(&xi);
            let i = t * t.inverse();
            prop_assert!((i.rot.matrix() - Matrix3::identity()).norm() < 1e-12);
            prop_assert!(i.trans.norm() < 1e-12);
            prop_assert!((t.inverse().act(&t.act(&p)) - p).norm() < 1e-12);
        }

        #[test]
        fn se3_composition_acts_in_order(a in twist(), b in twist(), p in vec3()) {
            let (ta, tb) = (Se3::exp(&a), Se3::exp(&b));
            prop_assert!(((ta * tb).act(&p) - ta.act(&tb.act(&p))).norm() < 1e-10);
        }

        #[test]
        fn left_perturbation_jacobian(xi in twist(), p in vec3()) {
            let t = Se3::exp(&xi);
            let q = t.act(&p);
            let j = d_exp_act_d_delta(&q);
            let h = 1e-6;
            for k in 0..6 {
                let mut d = Vector6::zeros();
                d[k] = h;
                let plus = (Se3::exp(&d) * t).act(&p);
                let minus = (Se3::exp(&(-d)) * t).act(&p);
                let num = (plus - minus) / (2.0 * h);
                prop_assert!((num - j.column(k)).norm() < 1e-6);
            }
        }
    }

    #[test]
    fn log_near_pi_and_zero() {
        for axis in [
            Vector3::x(),
            Vector3::y(),
            Vector3::z(),
            Vector3::new(1.0, -2.0, 0.5).normalize(),
        ] {
            for theta in [
                core::f64::consts::PI,
                core::f64::consts::PI - 1e-7,
                1e-9,
                0.0,
            ] {
                let w: Vector3<f64> = axis * theta;
                let back = So3::exp(&w).log();
                assert!(
                    (So3::exp(&back).matrix() - So3::exp(&w).matrix()).norm() < 1e-9,
                    "θ={theta}"
                );
            }
        }
        let w = Vector3::new(1e-5f32, -2e-5, 3e-6);
        assert!((So3::exp(&w).log() - w).norm() < 1e-9);
    }

    #[test]
    fn from_matrix_rejects_garbage() {
        assert!(So3::<f32>::from_matrix(&Matrix3::zeros()).is_none());
        assert!(So3::<f32>::from_matrix(&Matrix3::from_element(f32::NAN)).is_none());
        assert!(So3::<f32>::from_matrix(&(-Matrix3::identity())).is_none());
        assert!(So3::<f32>::from_matrix(&Matrix3::identity()).is_some());
    }
}
