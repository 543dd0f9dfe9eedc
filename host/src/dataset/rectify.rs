//! Radial-tangential undistortion and stereo rectification (what OpenCV's `stereoRectify` +
//! `initUndistortRectifyMap` + `remap` do, re-derived).
//!
//! Frames: `cam1_from_cam0` maps points of the left camera into the right one
//! (`p1 = R p0 + T`). Rectification turns both cameras by the rotations `rect0_from_cam0`,
//! `rect1_from_cam1` so that they share an orientation whose x axis is the baseline:
//! 1. split the relative rotation in half, `r_half = exp(-log(R)/2)`, so that `r_half · R ·
//!    r_half = I` up to the order of application: the left camera turns by `r_halfᵀ`, the right by
//!    `r_half`, and both then look the same way;
//! 2. turn that common frame by the smallest rotation `w` that maps the baseline `t = r_half · T`
//!    onto the ±x axis.
//!
//! `rect0_from_cam0 = w · r_halfᵀ`, `rect1_from_cam1 = w · r_half`, and in rectified coordinates
//! the right camera sits at `(-b, 0, 0)` from the left (`b = |T|`): a point's rows agree and
//! `u_l − u_r = f·b/z`.
//!
//! The new intrinsics are shared by both images, with square pixels, chosen as OpenCV's
//! `alpha = 0`: the largest focal length for which every output pixel of both images comes from
//! inside both raw images (no black borders). The valid region is found by mapping the raw
//! images' borders through undistortion and the rectifying rotation.

use anyhow::{bail, Result};
use ivslam_core::camera::StereoCamera;
use ivslam_core::geometry::So3;
use nalgebra::{Matrix3, Vector3};
use rayon::prelude::*;

use super::GrayImage;

/// Newton iterations of the distortion inversion (converges to 1e-12 in < 8 on EuRoC corners).
pub const UNDISTORT_ITERATIONS: usize = 20;

/// Points per raw image side used to find the valid rectified region.
pub const BORDER_SAMPLES: usize = 200;

/// A pinhole camera with radial-tangential (plumb bob, k1 k2 p1 p2) distortion.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RadTanCamera {
    /// Focal lengths and principal point, px.
    pub fx: f64,
    /// See `fx`.
    pub fy: f64,
    /// See `fx`.
    pub cx: f64,
    /// See `fx`.
    pub cy: f64,
    /// Radial coefficients.
    pub k1: f64,
    /// See `k1`.
    pub k2: f64,
    /// Tangential coefficients.
    pub p1: f64,
    /// See `p1`.
    pub p2: f64,
}

impl RadTanCamera {
    /// Distorts a normalised point (x/z, y/z).
    pub fn distort(&self, x: f64, y: f64) -> (f64, f64) {
        let r2 = x * x + y * y;
        let radial = 1.0 + self.k1 * r2 + self.k2 * r2 * r2;
        let xd = x * radial + 2.0 * self.p1 * x * y + self.p2 * (r2 + 2.0 * x * x);
        let yd = y * radial + self.p1 * (r2 + 2.0 * y * y) + 2.0 * self.p2 * x * y;
        (xd, yd)
    }

    /// Inverts [`Self::distort`] by Newton's method (fixed iteration count).
    pub fn undistort(&self, xd: f64, yd: f64) -> (f64, f64) {
        let (mut x, mut y) = (xd, yd);
        for _ in 0..UNDISTORT_ITERATIONS {
            let (fx, fy) = self.distort(x, y);
            let (ex, ey) = (fx - xd, fy - yd);
            // Jacobian of distort at (x, y).
            let r2 = x * x + y * y;
            let radial = 1.0 + self.k1 * r2 + self.k2 * r2 * r2;
            let dradial = 2.0 * self.k1 + 4.0 * self.k2 * r2; // d radial / d(r2) * 2
            let j00 = radial + x * dradial * x + 2.0 * self.p1 * y + 6.0 * self.p2 * x;
            let j01 = x * dradial * y + 2.0 * self.p1 * x + 2.0 * self.p2 * y;
            let j10 = y * dradial * x + 2.0 * self.p1 * x + 2.0 * self.p2 * y;
            let j11 = radial + y * dradial * y + 6.0 * self.p1 * y + 2.0 * self.p2 * x;
            let det = j00 * j11 - j01 * j10;
            if det.abs() < 1e-12 {
                break;
            }
            x -= (j11 * ex - j01 * ey) / det;
            y -= (-j10 * ex + j00 * ey) / det;
        }
        (x, y)
    }

    /// Raw pixel of a normalised undistorted point.
    pub fn project(&self, x: f64, y: f64) -> (f64, f64) {
        let (xd, yd) = self.distort(x, y);
        (self.fx * xd + self.cx, self.fy * yd + self.cy)
    }

    /// Normalised undistorted point of a raw pixel.
    pub fn unproject(&self, u: f64, v: f64) -> (f64, f64) {
        self.undistort((u - self.cx) / self.fx, (v - self.cy) / self.fy)
    }
}

/// Undistortion + rectification maps of a stereo pair and the rectified camera.
#[derive(Clone, Debug)]
pub struct StereoRectifier {
    width: u32,
    height: u32,
    /// Raw (u, v) for every rectified pixel, row-major; left then right.
    maps: [Vec<[f32; 2]>; 2],
    /// `rect0_from_cam0`.
    pub rect0_from_cam0: Matrix3<f64>,
    /// `rect1_from_cam1`.
    pub rect1_from_cam1: Matrix3<f64>,
    camera: StereoCamera<f64>,
}

impl StereoRectifier {
    /// Builds the rectification of `cam0` (left) and `cam1` (right) of `width × height`
    /// images, with `p1 = r · p0 + t`.
    pub fn new(
        cam0: &RadTanCamera,
        cam1: &RadTanCamera,
        r_cam1_from_cam0: &Matrix3<f64>,
        t_cam1_from_cam0: &Vector3<f64>,
        width: u32,
        height: u32,
    ) -> Result<Self> {
        let Some(r) = So3::from_matrix(r_cam1_from_cam0) else {
            bail!("stereo extrinsic rotation is not a rotation: {r_cam1_from_cam0}");
        };
        let t = *t_cam1_from_cam0;
        let b = t.norm();
        if !b.is_finite() || b <= 0.0 || width < 2 || height < 2 {
            bail!("degenerate stereo rig (baseline {b} m, image {width}x{height})");
        }
        let r_half = So3::exp(&(r.log() * -0.5));
        let th = r_half.act(&t);
        // Smallest rotation taking th onto ±x (the sign of th.x is kept: x_r1 = R1 x0 and the
        // right camera at -b·x when th.x < 0, as for a right camera to the right).
        let target = Vector3::new(if th.x > 0.0 { 1.0 } else { -1.0 }, 0.0, 0.0);
        let axis = th.cross(&target);
        let n = axis.norm();
        let w = if n > 0.0 {
            let ang = (th.x.abs() / b).clamp(-1.0, 1.0).acos();
            So3::exp(&(axis * (ang / n)))
        } else {
            So3::identity()
        };
        let rect0_from_cam0 = *(w * r_half.inverse()).matrix();
        let rect1_from_cam1 = *(w * r_half).matrix();
        let rects = [rect0_from_cam0, rect1_from_cam1];
        let cams = [*cam0, *cam1];

        // Valid region (alpha = 0): intersection over both cameras of the inner bounds of the
        // raw borders mapped to rectified normalised coordinates.
        let (mut xmin, mut xmax, mut ymin, mut ymax) = (
            f64::NEG_INFINITY,
            f64::INFINITY,
            f64::NEG_INFINITY,
            f64::INFINITY,
        );
        let (w_px, h_px) = (width as f64, height as f64);
        // Raw samples stay half a pixel inside so that bilinear sampling has all 4 neighbours.
        let (u0, u1, v0, v1) = (0.5, w_px - 1.5, 0.5, h_px - 1.5);
        for k in 0..2 {
            let to_rect = |u: f64, v: f64| {
                let (x, y) = cams[k].unproject(u, v);
                let p = rects[k] * Vector3::new(x, y, 1.0);
                (p.x / p.z, p.y / p.z)
            };
            for s in 0..=BORDER_SAMPLES {
                let a = s as f64 / BORDER_SAMPLES as f64;
                let u = u0 + a * (u1 - u0);
                let v = v0 + a * (v1 - v0);
                xmin = xmin.max(to_rect(u0, v).0);
                xmax = xmax.min(to_rect(u1, v).0);
                ymin = ymin.max(to_rect(u, v0).1);
                ymax = ymax.min(to_rect(u, v1).1);
            }
        }
        if !(xmax > xmin && ymax > ymin) {
            bail!("rectification leaves no valid region (distortion or rotation too strong)");
        }
        let f = ((w_px - 1.0) / (xmax - xmin)).max((h_px - 1.0) / (ymax - ymin));
        let cx = (w_px - 1.0) / 2.0 - f * (xmin + xmax) / 2.0;
        let cy = (h_px - 1.0) / 2.0 - f * (ymin + ymax) / 2.0;
        let camera = StereoCamera::new(f, f, cx, cy, b)
            .map_err(|e| anyhow::anyhow!("rectified camera invalid: {e}"))?;

        let mut maps: [Vec<[f32; 2]>; 2] = [Vec::new(), Vec::new()];
        for k in 0..2 {
            let cam_from_rect = rects[k].transpose();
            let cam = cams[k];
            let mut map = vec![[0f32; 2]; (width * height) as usize];
            map.par_chunks_mut(width as usize)
                .enumerate()
                .for_each(|(v, row)| {
                    for (u, out) in row.iter_mut().enumerate() {
                        let pr = Vector3::new((u as f64 - cx) / f, (v as f64 - cy) / f, 1.0);
                        let pc = cam_from_rect * pr;
                        let (ur, vr) = cam.project(pc.x / pc.z, pc.y / pc.z);
                        *out = [ur as f32, vr as f32];
                    }
                });
            maps[k] = map;
        }
        Ok(Self {
            width,
            height,
            maps,
            rect0_from_cam0,
            rect1_from_cam1,
            camera,
        })
    }

    /// The rectified camera (shared intrinsics, baseline).
    pub fn camera(&self) -> StereoCamera<f64> {
        self.camera
    }

    /// The raw pixel that rectified pixel (u, v) of camera `k` (0 left, 1 right) samples.
    pub fn raw_of(&self, k: usize, u: u32, v: u32) -> Option<[f32; 2]> {
        if u >= self.width || v >= self.height || k > 1 {
            return None;
        }
        self.maps[k].get((v * self.width + u) as usize).copied()
    }

    /// Rectifies a raw image of camera `k` (0 left, 1 right) by bilinear sampling.
    pub fn rectify(&self, k: usize, raw: &GrayImage) -> Result<GrayImage> {
        if raw.dimensions() != (self.width, self.height) {
            bail!(
                "raw image is {}x{}, calibration is for {}x{}",
                raw.width(),
                raw.height(),
                self.width,
                self.height
            );
        }
        let map = &self.maps[k.min(1)];
        let (w, h) = (self.width as usize, self.height as usize);
        let src = raw.as_raw();
        let mut out = vec![0u8; w * h];
        out.par_chunks_mut(w).enumerate().for_each(|(v, row)| {
            for (u, o) in row.iter_mut().enumerate() {
                let [x, y] = map[v * w + u];
                *o = bilinear(src, w, h, x, y);
            }
        });
        GrayImage::from_raw(self.width, self.height, out)
            .ok_or_else(|| anyhow::anyhow!("internal: rectified buffer size"))
    }
}

/// Bilinear sample of an 8-bit image at (x, y); outside samples clamp to the border.
pub fn bilinear(src: &[u8], w: usize, h: usize, x: f32, y: f32) -> u8 {
    let xf = x.clamp(0.0, (w - 1) as f32);
    let yf = y.clamp(0.0, (h - 1) as f32);
    let x0 = (xf as usize).min(w - 2);
    let y0 = (yf as usize).min(h - 2);
    let ax = xf - x0 as f32;
    let ay = yf - y0 as f32;
    let p = |xx: usize, yy: usize| src[yy * w + xx] as f32;
    let top = p(x0, y0) * (1.0 - ax) + p(x0 + 1, y0) * ax;
    let bot = p(x0, y0 + 1) * (1.0 - ax) + p(x0 + 1, y0 + 1) * ax;
    let v = top * (1.0 - ay) + bot * ay + 0.5;
    v.clamp(0.0, 255.0) as u8
}

#[cfg(test)]
mod tests {
    use super::*;

    fn euroc_cam0() -> RadTanCamera {
        RadTanCamera {
            fx: 458.654,
            fy: 457.296,
            cx: 367.215,
            cy: 248.375,
            k1: -0.28340811,
            k2: 0.07395907,
            p1: 0.00019359,
            p2: 1.76187114e-05,
        }
    }

    #[test]
    fn undistort_inverts_distort_over_the_image() {
        let c = euroc_cam0();
        for &(u, v) in &[
            (0.0, 0.0),
            (751.0, 479.0),
            (367.0, 248.0),
            (10.0, 470.0),
            (740.0, 5.0),
        ] {
            let (x, y) = c.unproject(u, v);
            let (u2, v2) = c.project(x, y);
            assert!(
                (u - u2).abs() < 1e-9 && (v - v2).abs() < 1e-9,
                "({u},{v}) -> ({u2},{v2})"
            );
        }
    }

    #[test]
    fn rectified_rig_has_rows_aligned_and_x_baseline() {
        let c0 = euroc_cam0();
        let mut c1 = c0;
        c1.cx += 10.0;
        let r = *So3::exp(&Vector3::new(0.01, -0.02, 0.015)).matrix();
        let t = Vector3::new(-0.11, 0.002, -0.001);
        let rect = StereoRectifier::new(&c0, &c1, &r, &t, 752, 480).unwrap();
        let cam = rect.camera();
        assert!((cam.baseline_m() - t.norm()).abs() < 1e-12);
        // A 3D point in cam0 coordinates, projected through both raw cameras, must land on
        // rectified pixels with the same row and disparity f·b/z.
        for p0 in [Vector3::new(0.3, -0.2, 2.0), Vector3::new(-0.5, 0.4, 5.0)] {
            let p1 = r * p0 + t;
            let pr0 = rect.rect0_from_cam0 * p0;
            let pr1 = rect.rect1_from_cam1 * p1;
            let v0 = cam.fy() * pr0.y / pr0.z + cam.cy();
            let v1 = cam.fy() * pr1.y / pr1.z + cam.cy();
            let u0 = cam.fx() * pr0.x / pr0.z + cam.cx();
            let u1 = cam.fx() * pr1.x / pr1.z + cam.cx();
            assert!((v0 - v1).abs() < 1e-9, "rows {v0} {v1}");
            assert!((pr0.z - pr1.z).abs() < 1e-12);
            assert!(((u0 - u1) - cam.bf() / pr0.z).abs() < 1e-9);
        }
        // alpha = 0: every corner of the rectified image samples inside the raw image.
        for k in 0..2 {
            for (u, v) in [(0, 0), (751, 0), (0, 479), (751, 479), (375, 0), (0, 240)] {
                let [x, y] = rect.raw_of(k, u, v).unwrap();
                assert!(
                    (0.0..=751.0).contains(&x) && (0.0..=479.0).contains(&y),
                    "cam {k} ({u},{v}) -> ({x},{y})"
                );
            }
        }
    }
}
