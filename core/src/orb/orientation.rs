//! Keypoint orientation by the intensity centroid (Rosin; ORB paper §3.2): over the disc of
//! radius [`HALF_PATCH`] around the keypoint, `θ = atan2(m01, m10)` with `m_pq = Σ x^p y^q I(x, y)`.
//!
//! The disc is the one ORB-SLAM2 uses: per row offset `v` the half width [`UMAX`]`[v]`, made
//! symmetric under transposition. Moments are exact integer sums; the angle is in degrees,
//! in `[0, 360)`, through `math::atan2` (libm), so bit-identical on every target.

use crate::image::ImageView;
use crate::VECTOR_UNITS;

/// Radius of the orientation disc, px (ORB's `HALF_PATCH_SIZE`: patch 31).
pub const HALF_PATCH: usize = 15;

const fn isqrt_round(n: usize) -> usize {
    let mut k = 0;
    while (k + 1) * (k + 1) <= n {
        k += 1;
    }
    // round(sqrt(n)): k + 1 when n > k² + k (since (k + ½)² = k² + k + ¼).
    if n > k * k + k {
        k + 1
    } else {
        k
    }
}

const fn umax_table() -> [usize; HALF_PATCH + 1] {
    let mut u = [0usize; HALF_PATCH + 1];
    // vmax = floor(15·√2/2 + 1) = 11, vmin = ceil(15·√2/2) = 11.
    let vmax = 11;
    let vmin = 11;
    let hp2 = HALF_PATCH * HALF_PATCH;
    let mut v = 0;
    while v <= vmax {
        u[v] = isqrt_round(hp2 - v * v);
        v += 1;
    }
    // Make the disc symmetric: rows above vmin mirror the columns below.
    let mut v = HALF_PATCH;
    let mut v0 = 0;
    while v >= vmin {
        while u[v0] == u[v0 + 1] {
            v0 += 1;
        }
        u[v] = v0;
        v0 += 1;
        v -= 1;
    }
    u
}

/// Half widths of the orientation disc per row offset `v = 0..=15`.
pub const UMAX: [usize; HALF_PATCH + 1] = umax_table();

/// Columns of one row read by [`ic_angle_deg`]: the disc's 31 plus one, for whole vectors.
const SPAN: usize = 32;

const fn disc_weights() -> ([[i32; SPAN]; HALF_PATCH + 1], [[i32; SPAN]; HALF_PATCH + 1]) {
    let mut uw = [[0i32; SPAN]; HALF_PATCH + 1];
    let mut vw = [[0i32; SPAN]; HALF_PATCH + 1];
    let mut v = 0;
    while v <= HALF_PATCH {
        let mut i = 0;
        while i < SPAN {
            let u = i as i32 - HALF_PATCH as i32;
            if u.unsigned_abs() as usize <= UMAX[v] {
                uw[v][i] = u;
                vw[v][i] = v as i32;
            }
            i += 1;
        }
        v += 1;
    }
    (uw, vw)
}
/// Per row offset `v` and column `i` of the span starting at `x − 15`: the weight `u` of the
/// disc pixel for `m10` (0 outside the disc), and `v` for `m01` (0 outside).
const DISC: ([[i32; SPAN]; HALF_PATCH + 1], [[i32; SPAN]; HALF_PATCH + 1]) = disc_weights();

/// Intensity-centroid angle in degrees `[0, 360)` at integer (`x`, `y`) of `img`.
///
/// The moments are summed lane-wise over 32-column spans with weights that are zero outside
/// the disc (vectorises); integer sums, so the result is that of [`ic_angle_deg_scalar`] (the
/// reference, also used where the span would leave the image, and on targets without vector
/// units).
///
/// Precondition (the caller's): (`x`, `y`) is at least [`HALF_PATCH`] px inside `img`.
pub fn ic_angle_deg(img: &ImageView<'_>, x: usize, y: usize) -> f32 {
    // Without vector units (Cortex-M) the zero-weighted lanes would be wasted scalar work.
    if !VECTOR_UNITS {
        return ic_angle_deg_scalar(img, x, y);
    }
    let x0 = x.wrapping_sub(HALF_PATCH);
    let span = |row: &[u8]| row.get(x0..).and_then(|r| r.first_chunk::<SPAN>()).copied();
    let (uw, vw) = (&DISC.0, &DISC.1);
    let Some(c) = span(img.row(y)) else {
        return ic_angle_deg_scalar(img, x, y);
    };
    let mut acc10 = [0i32; SPAN];
    let mut acc01 = [0i32; SPAN];
    for i in 0..SPAN {
        acc10[i] = uw[0][i] * i32::from(c[i]);
    }
    for v in 1..=HALF_PATCH {
        let (Some(p), Some(m)) = (span(img.row(y + v)), span(img.row(y - v))) else {
            return ic_angle_deg_scalar(img, x, y);
        };
        for i in 0..SPAN {
            let (p, m) = (i32::from(p[i]), i32::from(m[i]));
            acc10[i] += uw[v][i] * (p + m);
            acc01[i] += vw[v][i] * (p - m);
        }
    }
    let m10: i32 = acc10.iter().sum();
    let m01: i32 = acc01.iter().sum();
    angle_of(m01, m10)
}

/// [`ic_angle_deg`] pixel by pixel over the disc (the portable reference).
pub fn ic_angle_deg_scalar(img: &ImageView<'_>, x: usize, y: usize) -> f32 {
    let (mut m10, mut m01) = (0i32, 0i32);
    let r = HALF_PATCH as isize;
    let centre = img.row(y);
    for u in -r..=r {
        m10 += u as i32 * i32::from(centre[(x as isize + u) as usize]);
    }
    for (v, &half) in UMAX.iter().enumerate().skip(1) {
        let (below, above) = (img.row(y + v), img.row(y - v));
        let d = half as isize;
        let mut v_sum = 0i32;
        for u in -d..=d {
            let xi = (x as isize + u) as usize;
            let (p, m) = (i32::from(below[xi]), i32::from(above[xi]));
            v_sum += p - m;
            m10 += u as i32 * (p + m);
        }
        m01 += v as i32 * v_sum;
    }
    angle_of(m01, m10)
}

/// `atan2(m01, m10)` in degrees, in `[0, 360)`.
fn angle_of(m01: i32, m10: i32) -> f32 {
    let a = crate::math::atan2(m01 as f32, m10 as f32) * (180.0 / crate::math::PI_F32);
    if a < 0.0 {
        a + 360.0
    } else if a >= 360.0 {
        0.0
    } else {
        a
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn disc_table_is_orbslams() {
        assert_eq!(
            UMAX,
            [15, 15, 15, 15, 14, 14, 14, 13, 13, 12, 11, 10, 9, 8, 6, 3]
        );
    }

    #[test]
    fn blocked_moments_match_the_scalar_reference() {
        // Every position where the disc fits, including those 15 px from the border (where
        // the 32-column span may not fit on the right and the scalar path takes over).
        for (w, h, seed) in [(64usize, 40usize, 1u64), (47, 33, 2), (31, 31, 3)] {
            let mut px = std::vec![0u8; w * h];
            crate::workload::test_pattern(&mut px, w, h, seed);
            px[0] = 255;
            let img = ImageView::packed(&px, w, h).unwrap();
            for y in HALF_PATCH..h - HALF_PATCH {
                for x in HALF_PATCH..w - HALF_PATCH {
                    let (a, b) = (ic_angle_deg(&img, x, y), ic_angle_deg_scalar(&img, x, y));
                    assert_eq!(a.to_bits(), b.to_bits(), "({x},{y})");
                }
            }
        }
    }

    #[test]
    fn gradient_points_the_angle() {
        // Brighter to the right: angle 0; brighter downwards (+y): angle 90.
        let (w, h) = (41usize, 41usize);
        let mut px = [0u8; 41 * 41];
        for y in 0..h {
            for x in 0..w {
                px[y * w + x] = (x * 5) as u8;
            }
        }
        let img = ImageView::packed(&px, w, h).unwrap();
        assert!(ic_angle_deg(&img, 20, 20).abs() < 1e-3);
        for y in 0..h {
            for x in 0..w {
                px[y * w + x] = (y * 5) as u8;
            }
        }
        let img = ImageView::packed(&px, w, h).unwrap();
        assert!((ic_angle_deg(&img, 20, 20) - 90.0).abs() < 1e-3);
    }
}
