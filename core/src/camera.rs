//! The rectified stereo pinhole camera.
//!
//! Both images share intrinsics `fx, fy, cx, cy`; the right camera sits `baseline_m` metres along
//! the left camera's +x axis. A point `p = (x, y, z)` in the left camera frame (z forward,
//! z > 0 in front) projects to
//!
//! - `u_l = fx·x/z + cx`, `v = fy·y/z + cy` (left image),
//! - `u_r = u_l − bf/z` with `bf = fx·baseline_m` (right image, same row).
//!
//! Projection returns `None` for points with `z ≤ MIN_DEPTH_M` (behind or on the camera plane).

use crate::math::{self, Real};
use nalgebra::{Matrix2x3, Matrix3, Vector2, Vector3};

/// Smallest depth a point may have to be projected, in metres.
pub const MIN_DEPTH_M: f64 = 1e-6;

/// Why a camera could not be made.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum CameraError {
    /// A parameter is NaN or infinite.
    NotFinite,
    /// A focal length is not positive.
    NonPositiveFocal,
    /// The baseline is not positive.
    NonPositiveBaseline,
}

impl core::fmt::Display for CameraError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.write_str(match self {
            Self::NotFinite => "camera parameter is not finite",
            Self::NonPositiveFocal => "focal length must be positive",
            Self::NonPositiveBaseline => "stereo baseline must be positive",
        })
    }
}

impl core::error::Error for CameraError {}

/// Rectified stereo pinhole intrinsics.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct StereoCamera<T: Real> {
    fx: T,
    fy: T,
    cx: T,
    cy: T,
    baseline_m: T,
}

impl StereoCamera<f32> {
    /// A valid placeholder (unit focal lengths and baseline, principal point at the origin) as
    /// a `const`, for a `static` tracker (`Tracker::empty`) that a firmware reconfigures with
    /// the real camera at run time.
    pub const PLACEHOLDER: Self = Self {
        fx: 1.0,
        fy: 1.0,
        cx: 0.0,
        cy: 0.0,
        baseline_m: 1.0,
    };
}

impl<T: Real> StereoCamera<T> {
    /// A camera after validating every parameter.
    pub fn new(fx: T, fy: T, cx: T, cy: T, baseline_m: T) -> Result<Self, CameraError> {
        if ![fx, fy, cx, cy, baseline_m]
            .iter()
            .all(|&v| math::is_finite(v))
        {
            return Err(CameraError::NotFinite);
        }
        if !(fx > T::zero() && fy > T::zero()) {
            return Err(CameraError::NonPositiveFocal);
        }
        if !(baseline_m > T::zero()) {
            return Err(CameraError::NonPositiveBaseline);
        }
        Ok(Self {
            fx,
            fy,
            cx,
            cy,
            baseline_m,
        })
    }

    /// Focal length along x, px.
    #[inline]
    pub fn fx(&self) -> T {
        self.fx
    }
    /// Focal length along y, px.
    #[inline]
    pub fn fy(&self) -> T {
        self.fy
    }
    /// Principal point x, px.
    #[inline]
    pub fn cx(&self) -> T {
        self.cx
    }
    /// Principal point y, px.
    #[inline]
    pub fn cy(&self) -> T {
        self.cy
    }
    /// Baseline, metres.
    #[inline]
    pub fn baseline_m(&self) -> T {
        self.baseline_m
    }
    /// `fx · baseline`, px·m: disparity × depth.
    #[inline]
    pub fn bf(&self) -> T {
        self.fx * self.baseline_m
    }

    /// The same camera in another precision.
    pub fn cast<U: Real>(&self) -> StereoCamera<U> {
        let c = |v: T| U::lit(v.to_f64());
        StereoCamera {
            fx: c(self.fx),
            fy: c(self.fy),
            cx: c(self.cx),
            cy: c(self.cy),
            baseline_m: c(self.baseline_m),
        }
    }

    /// The same camera for an image scaled by `s` (e.g. 0.5 for half resolution).
    pub fn scaled(&self, s: T) -> Result<Self, CameraError> {
        let h = T::lit(0.5);
        // Pixel centres: u' = (u + 0.5)·s − 0.5.
        Self::new(
            self.fx * s,
            self.fy * s,
            (self.cx + h) * s - h,
            (self.cy + h) * s - h,
            self.baseline_m,
        )
    }

    fn in_front(p: &Vector3<T>) -> bool {
        p.z > T::lit(MIN_DEPTH_M)
    }

    /// Left-image pixel `(u, v)` of `p_cam`.
    pub fn project(&self, p_cam: &Vector3<T>) -> Option<Vector2<T>> {
        if !Self::in_front(p_cam) {
            return None;
        }
        let iz = T::one() / p_cam.z;
        Some(Vector2::new(
            self.fx * p_cam.x * iz + self.cx,
            self.fy * p_cam.y * iz + self.cy,
        ))
    }

    /// Stereo measurement `(u_l, v, u_r)` of `p_cam`.
    pub fn project_stereo(&self, p_cam: &Vector3<T>) -> Option<Vector3<T>> {
        let uv = self.project(p_cam)?;
        Some(Vector3::new(uv.x, uv.y, uv.x - self.bf() / p_cam.z))
    }

    /// The point at `depth_m` along the ray of left pixel `(u, v)`.
    pub fn unproject(&self, uv: &Vector2<T>, depth_m: T) -> Vector3<T> {
        Vector3::new(
            (uv.x - self.cx) / self.fx * depth_m,
            (uv.y - self.cy) / self.fy * depth_m,
            depth_m,
        )
    }

    /// Depth from a disparity `u_l − u_r` (px); `None` unless the disparity is positive.
    pub fn depth_from_disparity(&self, disparity_px: T) -> Option<T> {
        if disparity_px > T::zero() {
            Some(self.bf() / disparity_px)
        } else {
            None
        }
    }

    /// The point measured by `(u_l, v, u_r)`; `None` unless `u_l > u_r`.
    pub fn unproject_stereo(&self, m: &Vector3<T>) -> Option<Vector3<T>> {
        let depth = self.depth_from_disparity(m.x - m.z)?;
        Some(self.unproject(&Vector2::new(m.x, m.y), depth))
    }

    /// `∂(u, v)/∂p_cam`, 2×3 (valid where `project` is `Some`).
    pub fn d_project_d_point(&self, p: &Vector3<T>) -> Matrix2x3<T> {
        let iz = T::one() / p.z;
        let iz2 = iz * iz;
        Matrix2x3::new(
            self.fx * iz,
            T::zero(),
            -self.fx * p.x * iz2,
            T::zero(),
            self.fy * iz,
            -self.fy * p.y * iz2,
        )
    }

    /// `∂(u_l, v, u_r)/∂p_cam`, 3×3 (valid where `project_stereo` is `Some`).
    pub fn d_project_stereo_d_point(&self, p: &Vector3<T>) -> Matrix3<T> {
        let iz = T::one() / p.z;
        let iz2 = iz * iz;
        let j = self.d_project_d_point(p);
        Matrix3::new(
            j[(0, 0)],
            j[(0, 1)],
            j[(0, 2)],
            j[(1, 0)],
            j[(1, 1)],
            j[(1, 2)],
            self.fx * iz,
            T::zero(),
            -self.fx * p.x * iz2 + self.bf() * iz2,
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn cam() -> StereoCamera<f64> {
        StereoCamera::new(718.856, 718.856, 607.1928, 185.2157, 0.537_165).unwrap()
    }

    #[test]
    fn constructor_validates() {
        assert_eq!(
            StereoCamera::new(f32::NAN, 1.0, 0.0, 0.0, 0.1).unwrap_err(),
            CameraError::NotFinite
        );
        assert_eq!(
            StereoCamera::new(-1.0f32, 1.0, 0.0, 0.0, 0.1).unwrap_err(),
            CameraError::NonPositiveFocal
        );
        assert_eq!(
            StereoCamera::new(1.0f32, 1.0, 0.0, 0.0, 0.0).unwrap_err(),
            CameraError::NonPositiveBaseline
        );
    }

    #[test]
    fn behind_camera_is_none() {
        let c = cam();
        assert!(c.project(&Vector3::new(0.0, 0.0, -1.0)).is_none());
        assert!(c.project_stereo(&Vector3::new(0.0, 0.0, 0.0)).is_none());
        assert!(c.unproject_stereo(&Vector3::new(10.0, 5.0, 10.0)).is_none());
    }

    proptest! {
        #[test]
        fn stereo_round_trip(x in -20.0..20.0f64, y in -5.0..5.0f64, z in 0.5..80.0f64) {
            let c = cam();
            let p = Vector3::new(x, y, z);
            let m = c.project_stereo(&p).unwrap();
            prop_assert!((c.unproject_stereo(&m).unwrap() - p).norm() < 1e-9 * z.max(1.0));
        }

        #[test]
        fn jacobians_match_central_differences(x in -20.0..20.0f64, y in -5.0..5.0f64, z in 0.5..80.0f64) {
            let c = cam();
            let p = Vector3::new(x, y, z);
            let j2 = c.d_project_d_point(&p);
            let j3 = c.d_project_stereo_d_point(&p);
            let h = 1e-6;
            for k in 0..3 {
                let mut d = Vector3::zeros();
                d[k] = h;
                let n2 = (c.project(&(p + d)).unwrap() - c.project(&(p - d)).unwrap()) / (2.0 * h);
                let n3 = (c.project_stereo(&(p + d)).unwrap() - c.project_stereo(&(p - d)).unwrap()) / (2.0 * h);
                prop_assert!((n2 - j2.column(k)).norm() < 1e-4 * (1.0 + j2.column(k).norm()));
                prop_assert!((n3 - j3.column(k)).norm() < 1e-4 * (1.0 + j3.column(k).norm()));
            }
        }
    }
}
