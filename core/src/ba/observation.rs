//! Observation models: stereo `(u_l, v, u_r)` and mono `(u, v)` reprojection with analytic
//! Jacobians.
//!
//! For a point `p_w` (world) seen from `cam_from_world = T`, `q = T·p_w` (camera frame) and the
//! residual is `r = π(q) − z`, prediction minus measurement, in pixels. Stereo residuals have 3
//! rows; mono residuals use rows 0..2 and keep row 2 at zero (so one 3-row code path serves both;
//! the zero row adds nothing to any sum).
//!
//! Jacobians (valid where the projection exists, i.e. `q.z > MIN_DEPTH_M`):
//! - `d_res_d_pose = ∂π/∂q · [I | −[q]×]` for the left perturbation `T ← exp(ξ)·T`,
//!   `ξ = (ρ, ω)` (translation first, as in [`crate::geometry`]);
//! - `d_res_d_point = ∂π/∂q · R` for the world point.
//!
//! The information of an observation at pyramid level `l` is `I/σ²`, `σ = 1.2^l`
//! ([`inv_sigma2_for_level`]).

use crate::camera::StereoCamera;
use crate::geometry::{d_exp_act_d_delta, Se3};
use crate::math::{self, Real};
use nalgebra::{Matrix3, Matrix3x6, Vector3};

/// Pyramid scale factor whose powers give the per-level σ (ORB-SLAM2).
pub const LEVEL_SCALE_FACTOR: f64 = 1.2;

/// A measured image position.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Measurement<T: Real> {
    /// Left pixel and right column: `(u_l, v, u_r)`.
    Stereo {
        /// Left column, px.
        u_l: T,
        /// Row (both images), px.
        v: T,
        /// Right column, px.
        u_r: T,
    },
    /// Left pixel only: `(u, v)`.
    Mono {
        /// Column, px.
        u: T,
        /// Row, px.
        v: T,
    },
}

impl<T: Real> Measurement<T> {
    /// Degrees of freedom of the residual (3 stereo, 2 mono).
    #[inline]
    pub fn dof(&self) -> u8 {
        match self {
            Self::Stereo { .. } => 3,
            Self::Mono { .. } => 2,
        }
    }

    /// Whether every coordinate is finite.
    pub fn is_finite(&self) -> bool {
        match *self {
            Self::Stereo { u_l, v, u_r } => {
                math::is_finite(u_l) && math::is_finite(v) && math::is_finite(u_r)
            }
            Self::Mono { u, v } => math::is_finite(u) && math::is_finite(v),
        }
    }

    /// The measurement as a 3-vector (mono: third entry 0).
    #[inline]
    pub fn as_vector(&self) -> Vector3<T> {
        match *self {
            Self::Stereo { u_l, v, u_r } => Vector3::new(u_l, v, u_r),
            Self::Mono { u, v } => Vector3::new(u, v, T::zero()),
        }
    }

    /// The same measurement in another precision.
    pub fn cast<U: Real>(&self) -> Measurement<U> {
        let c = |x: T| U::lit(x.to_f64());
        match *self {
            Self::Stereo { u_l, v, u_r } => Measurement::Stereo {
                u_l: c(u_l),
                v: c(v),
                u_r: c(u_r),
            },
            Self::Mono { u, v } => Measurement::Mono { u: c(u), v: c(v) },
        }
    }
}

/// `1/σ²` of pyramid level `level`, `σ = 1.2^level` (by repeated multiplication, exact order).
pub fn inv_sigma2_for_level<T: Real>(level: u8) -> T {
    let s2 = T::lit(LEVEL_SCALE_FACTOR * LEVEL_SCALE_FACTOR);
    let mut sigma2 = T::one();
    for _ in 0..level {
        sigma2 *= s2;
    }
    T::one() / sigma2
}

/// A residual with its Jacobians.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Linearization<T: Real> {
    /// `π(T·p_w) − z`, px (mono: row 2 is zero).
    pub residual: Vector3<T>,
    /// `∂r/∂ξ` for `T ← exp(ξ)·T`, ξ = (ρ, ω).
    pub d_res_d_pose: Matrix3x6<T>,
    /// `∂r/∂p_w`.
    pub d_res_d_point: Matrix3<T>,
    /// The point in the camera frame, `T·p_w`.
    pub point_cam: Vector3<T>,
}

/// Prediction of `m`'s kind for a camera-frame point, or `None` behind the camera.
#[inline]
fn predict<T: Real>(
    camera: &StereoCamera<T>,
    point_cam: &Vector3<T>,
    m: &Measurement<T>,
) -> Option<Vector3<T>> {
    match m {
        Measurement::Stereo { .. } => camera.project_stereo(point_cam),
        Measurement::Mono { .. } => camera
            .project(point_cam)
            .map(|uv| Vector3::new(uv.x, uv.y, T::zero())),
    }
}

/// The residual `π(cam_from_world · p_w) − z`, or `None` when the point is not in front of the
/// camera.
#[inline]
pub fn residual<T: Real>(
    camera: &StereoCamera<T>,
    cam_from_world: &Se3<T>,
    point_world: &Vector3<T>,
    m: &Measurement<T>,
) -> Option<Vector3<T>> {
    let q = cam_from_world.act(point_world);
    Some(predict(camera, &q, m)? - m.as_vector())
}

/// The residual and its analytic Jacobians, or `None` when the point is not in front of the
/// camera.
pub fn linearize<T: Real>(
    camera: &StereoCamera<T>,
    cam_from_world: &Se3<T>,
    point_world: &Vector3<T>,
    m: &Measurement<T>,
) -> Option<Linearization<T>> {
    let q = cam_from_world.act(point_world);
    let residual = predict(camera, &q, m)? - m.as_vector();
    let d_proj = match m {
        Measurement::Stereo { .. } => camera.d_project_stereo_d_point(&q),
        Measurement::Mono { .. } => {
            let j = camera.d_project_d_point(&q);
            let z = T::zero();
            Matrix3::new(
                j[(0, 0)],
                j[(0, 1)],
                j[(0, 2)],
                j[(1, 0)],
                j[(1, 1)],
                j[(1, 2)],
                z,
                z,
                z,
            )
        }
    };
    Some(Linearization {
        residual,
        d_res_d_pose: d_proj * d_exp_act_d_delta(&q),
        d_res_d_point: d_proj * cam_from_world.rot.matrix(),
        point_cam: q,
    })
}

/// Squared Mahalanobis error `rᵀ(I/σ²)r`.
#[inline]
pub fn chi2<T: Real>(residual: &Vector3<T>, inv_sigma2: T) -> T {
    residual.dot(residual) * inv_sigma2
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Vector6;
    use proptest::prelude::*;

    fn cam() -> StereoCamera<f64> {
        StereoCamera::new(718.856, 718.856, 607.1928, 185.2157, 0.537_165).unwrap()
    }

    fn check_jacobians(xi: Vector6<f64>, p_cam: Vector3<f64>, stereo: bool) {
        let c = cam();
        let t = Se3::exp(&xi);
        let p_w = t.inverse().act(&p_cam);
        let m = if stereo {
            Measurement::Stereo {
                u_l: 300.0,
                v: 100.0,
                u_r: 280.0,
            }
        } else {
            Measurement::Mono { u: 300.0, v: 100.0 }
        };
        let lin = linearize(&c, &t, &p_w, &m).unwrap();
        assert!((lin.residual - residual(&c, &t, &p_w, &m).unwrap()).norm() < 1e-12);
        let h = 1e-6;
        for k in 0..6 {
            let mut d = Vector6::zeros();
            d[k] = h;
            let plus = residual(&c, &(Se3::exp(&d) * t), &p_w, &m).unwrap();
            let minus = residual(&c, &(Se3::exp(&(-d)) * t), &p_w, &m).unwrap();
            let num = (plus - minus) / (2.0 * h);
            let ana = lin.d_res_d_pose.column(k);
            assert!(
                (num - ana).norm() < 1e-5 * (1.0 + ana.norm()),
                "pose col {k}: {num:?} vs {ana:?}"
            );
        }
        for k in 0..3 {
            let mut d = Vector3::zeros();
            d[k] = h;
            let plus = residual(&c, &t, &(p_w + d), &m).unwrap();
            let minus = residual(&c, &t, &(p_w - d), &m).unwrap();
            let num = (plus - minus) / (2.0 * h);
            let ana = lin.d_res_d_point.column(k);
            assert!(
                (num - ana).norm() < 1e-5 * (1.0 + ana.norm()),
                "point col {k}: {num:?} vs {ana:?}"
            );
        }
        if !stereo {
            assert_eq!(lin.residual.z, 0.0);
            assert!(lin.d_res_d_pose.row(2).iter().all(|&x| x == 0.0));
        }
    }

    proptest! {
        #[test]
        fn jacobians_match_central_differences(
            r in proptest::array::uniform3(-2.0..2.0f64),
            w in proptest::array::uniform3(-1.0..1.0f64),
            x in -10.0..10.0f64, y in -4.0..4.0f64, z in 1.0..60.0f64,
            stereo in proptest::bool::ANY,
        ) {
            check_jacobians(
                Vector6::new(r[0], r[1], r[2], w[0], w[1], w[2]),
                Vector3::new(x, y, z),
                stereo,
            );
        }
    }

    #[test]
    fn behind_camera_has_no_residual() {
        let c = cam();
        let m = Measurement::Mono { u: 1.0, v: 1.0 };
        let t = Se3::identity();
        assert!(linearize(&c, &t, &Vector3::new(0.0, 0.0, -2.0), &m).is_none());
        assert!(residual(&c, &t, &Vector3::new(0.0, 0.0, 0.0), &m).is_none());
    }

    #[test]
    fn level_information() {
        assert_eq!(inv_sigma2_for_level::<f64>(0), 1.0);
        assert!((inv_sigma2_for_level::<f64>(3) - 1.0 / 1.2f64.powi(6)).abs() < 1e-15);
        let m = Measurement::Stereo {
            u_l: 1.0f32,
            v: f32::NAN,
            u_r: 0.0,
        };
        assert!(!m.is_finite());
        assert_eq!(m.dof(), 3);
    }
}
