//! Steered BRIEF (rBRIEF): 256 intensity comparisons on a Gaussian-blurred level, with the
//! learned 31×31 sampling pattern of the ORB paper (Rublee et al., ICCV 2011; the same 256 point
//! pairs OpenCV and ORB-SLAM ship), rotated by the keypoint's orientation.
//!
//! Blur: a separable 7×7 Gaussian with σ = 2 (ORB-SLAM2's `GaussianBlur(7×7, 2, 2)`) in integer
//! arithmetic: the taps are the Gaussian rounded to a sum of 256 ([`BLUR_TAPS`]), the two passes
//! accumulate exactly in `u32` and the result is rounded half up from 16 fractional bits; borders
//! reflect without repeating the edge pixel (OpenCV's `BORDER_REFLECT_101`). Bit-identical on
//! every target.
//!
//! Steering: the pattern is rotated by the keypoint angle with `round(x cos θ − y sin θ)`,
//! `round(x sin θ + y cos θ)` (halves to even, as ORB-SLAM2's `cvRound`); the rotated offsets stay
//! within [`PATTERN_RADIUS`] px of the keypoint, which [`super::EDGE_THRESHOLD`] guarantees to be
//! inside the level.

use super::Descriptor;
use crate::image::ImageView;

/// Largest |offset| of a rotated pattern point: `ceil(13·√2)` px (the pattern spans ±13).
pub const PATTERN_RADIUS: usize = 19;

/// The 7-tap Gaussian, σ = 2: `exp(−i²/8)` normalised, ×256, rounded; the centre takes the
/// rounding remainder so the taps sum to exactly 256 (17.94, 33.56, 48.81, 55.3 → 18, 34, 49, 54).
pub const BLUR_TAPS: [u32; 7] = [18, 34, 49, 54, 49, 34, 18];
/// Half width of the blur kernel.
pub const BLUR_RADIUS: usize = 3;

/// Reflect-101 index for `i` in `-(BLUR_RADIUS)..n + BLUR_RADIUS` (requires `n > BLUR_RADIUS`).
#[inline]
pub(crate) fn reflect(i: isize, n: usize) -> usize {
    let n = n as isize;
    let r = if i < 0 {
        -i
    } else if i >= n {
        2 * n - 2 - i
    } else {
        i
    };
    r.clamp(0, n - 1) as usize
}

/// Source row of tap row `k` (0..7) for output row `y` of an `h`-row level, and its ring slot
/// (`row mod 7`: the ring of 7 horizontally filtered rows both blur kernels keep).
#[inline(always)]
pub(crate) fn ring_row(y: usize, k: usize, h: usize) -> (usize, usize) {
    let sy = reflect(y as isize + k as isize - BLUR_RADIUS as isize, h);
    (sy, sy % 7)
}

/// Fills the ring slots of output row `y`'s seven source rows that do not hold them yet
/// (`loaded[slot]` records the row in each slot), `hpass(row, slot_buffer)` filtering one row
/// into its `w`-entry slot.
#[inline(always)]
pub(crate) fn ring_refill(
    y: usize,
    h: usize,
    w: usize,
    ring: &mut [u16],
    loaded: &mut [isize; 7],
    mut hpass: impl FnMut(usize, &mut [u16]),
) {
    for k in 0..7 {
        let (sy, slot) = ring_row(y, k, h);
        if loaded[slot] != sy as isize {
            if let Some(buf) = ring.get_mut(slot * w..(slot + 1) * w) {
                hpass(sy, buf);
            }
            loaded[slot] = sy as isize;
        }
    }
}

/// Blurs `src` into the packed buffer `dst` (`src.width() × src.height()` bytes) with the 7×7,
/// σ = 2 integer Gaussian. `tmp` holds a ring of 7 rows of horizontal sums (≥ 7 × width
/// entries; a sum is at most 255 × 256, so `u16` holds it exactly).
///
/// Returns `false` (and writes nothing) when the buffers are too small or the image is narrower
/// or shorter than 4 px.
pub fn blur_7x7(src: &ImageView<'_>, dst: &mut [u8], tmp: &mut [u16]) -> bool {
    let (w, h) = (src.width(), src.height());
    if w <= BLUR_RADIUS || h <= BLUR_RADIUS || dst.len() < w * h || tmp.len() < w * 7 {
        return false;
    }
    // x86-64 with AVX2: the explicit kernel (same bytes) for rows it takes.
    #[cfg(all(target_arch = "x86_64", target_feature = "avx2"))]
    if w >= super::avx2::MIN_WIDTH {
        return super::avx2::blur_7x7(src, dst, tmp);
    }
    let t = BLUR_TAPS;
    // Horizontal pass of one source row into `out` (sums of u8 × taps, ≤ 255·256).
    let mut hpass = |y: usize, out: &mut [u16]| {
        let row = src.row(y);
        // Border columns with reflection (every column when the row is narrower than the
        // kernel).
        let interior = w > 2 * BLUR_RADIUS;
        let (left, right) = if interior {
            (BLUR_RADIUS, w - BLUR_RADIUS)
        } else {
            (w, w)
        };
        for x in (0..left).chain(right..w) {
            let mut s = 0u32;
            for (k, tap) in t.iter().enumerate() {
                let xi = reflect(x as isize + k as isize - BLUR_RADIUS as isize, w);
                s += u32::from(row[xi]) * tap;
            }
            out[x] = s as u16;
        }
        if !interior {
            return;
        }
        // Interior: symmetric taps over shifted slices (vectorisable).
        let m = w - 2 * BLUR_RADIUS;
        let sl = |k: usize| &row[k..k + m];
        let (a0, a1, a2, a3, a4, a5, a6) = (sl(0), sl(1), sl(2), sl(3), sl(4), sl(5), sl(6));
        let o = &mut out[BLUR_RADIUS..BLUR_RADIUS + m];
        let t16: [u16; 4] = [t[0] as u16, t[1] as u16, t[2] as u16, t[3] as u16];
        for i in 0..m {
            let v = |a: &[u8]| u16::from(a[i]);
            o[i] = t16[0] * (v(a0) + v(a6))
                + t16[1] * (v(a1) + v(a5))
                + t16[2] * (v(a2) + v(a4))
                + t16[3] * v(a3);
        }
    };
    // Ring of 7 horizontally filtered rows: slot (y mod 7) holds row y.
    let (ring, _) = tmp.split_at_mut(w * 7);
    let mut loaded: [isize; 7] = [-1; 7];
    for y in 0..h {
        ring_refill(y, h, w, ring, &mut loaded, &mut hpass);
        let r = |k: usize| {
            let slot = ring_row(y, k, h).1;
            &ring[slot * w..(slot + 1) * w]
        };
        let (r0, r1, r2, r3, r4, r5, r6) = (r(0), r(1), r(2), r(3), r(4), r(5), r(6));
        let out = &mut dst[y * w..(y + 1) * w];
        let (r0, r1, r2, r3, r4, r5, r6) = (
            &r0[..w],
            &r1[..w],
            &r2[..w],
            &r3[..w],
            &r4[..w],
            &r5[..w],
            &r6[..w],
        );
        for x in 0..w {
            let v = |r: &[u16]| u32::from(r[x]);
            let s = t[0] * (v(r0) + v(r6))
                + t[1] * (v(r1) + v(r5))
                + t[2] * (v(r2) + v(r4))
                + t[3] * v(r3);
            out[x] = ((s + (1 << 15)) >> 16) as u8;
        }
    }
    true
}

/// The learned pattern: per bit, `[x_a, y_a, x_b, y_b]`; bit `i` is set when the (blurred)
/// intensity at `a` is lower than at `b`.
pub const PATTERN: [[i8; 4]; 256] = [
    [8, -3, 9, 5],
    [4, 2, 7, -12],
    [-11, 9, -8, 2],
    [7, -12, 12, -13],
    [2, -13, 2, 12],
    [1, -7, 1, 6],
    [-2, -10, -2, -4],
    [-13, -13, -11, -8],
    [-13, -3, -12, -9],
    [10, 4, 11, 9],
    [-13, -8, -8, -9],
    [-11, 7, -9, 12],
    [7, 7, 12, 6],
    [-4, -5, -3, 0],
    [-13, 2, -12, -3],
    [-9, 0, -7, 5],
    [12, -6, 12, -1],
    [-3, 6, -2, 12],
    [-6, -13, -4, -8],
    [11, -13, 12, -8],
    [4, 7, 5, 1],
    [5, -3, 10, -3],
    [3, -7, 6, 12],
    [-8, -7, -6, -2],
    [-2, 11, -1, -10],
    [-13, 12, -8, 10],
    [-7, 3, -5, -3],
    [-4, 2, -3, 7],
    [-10, -12, -6, 11],
    [5, -12, 6, -7],
    [5, -6, 7, -1],
    [1, 0, 4, -5],
    [9, 11, 11, -13],
    [4, 7, 4, 12],
    [2, -1, 4, 4],
    [-4, -12, -2, 7],
    [-8, -5, -7, -10],
    [4, 11, 9, 12],
    [0, -8, 1, -13],
    [-13, -2, -8, 2],
    [-3, -2, -2, 3],
    [-6, 9, -4, -9],
    [8, 12, 10, 7],
    [0, 9, 1, 3],
    [7, -5, 11, -10],
    [-13, -6, -11, 0],
    [10, 7, 12, 1],
    [-6, -3, -6, 12],
    [10, -9, 12, -4],
    [-13, 8, -8, -12],
    [-13, 0, -8, -4],
    [3, 3, 7, 8],
    [5, 7, 10, -7],
    [-1, 7, 1, -12],
    [3, -10, 5, 6],
    [2, -4, 3, -10],
    [-13, 0, -13, 5],
    [-13, -7, -12, 12],
    [-13, 3, -11, 8],
    [-7, 12, -4, 7],
    [6, -10, 12, 8],
    [-9, -1, -7, -6],
    [-2, -5, 0, 12],
    [-12, 5, -7, 5],
    [3, -10, 8, -13],
    [-7, -7, -4, 5],
    [-3, -2, -1, -7],
    [2, 9, 5, -11],
    [-11, -13, -5, -13],
    [-1, 6, 0, -1],
    [5, -3, 5, 2],
    [-4, -13, -4, 12],
    [-9, -6, -9, 6],
    [-12, -10, -8, -4],
    [10, 2, 12, -3],
    [7, 12, 12, 12],
    [-7, -13, -6, 5],
    [-4, 9, -3, 4],
    [7, -1, 12, 2],
    [-7, 6, -5, 1],
    [-13, 11, -12, 5],
    [-3, 7, -2, -6],
    [7, -8, 12, -7],
    [-13, -7, -11, -12],
    [1, -3, 12, 12],
    [2, -6, 3, 0],
    [-4, 3, -2, -13],
    [-1, -13, 1, 9],
    [7, 1, 8, -6],
    [1, -1, 3, 12],
    [9, 1, 12, 6],
    [-1, -9, -1, 3],
    [-13, -13, -10, 5],
    [7, 7, 10, 12],
    [12, -5, 12, 9],
    [6, 3, 7, 11],
    [5, -13, 6, 10],
    [2, -12, 2, 3],
    [3, 8, 4, -6],
    [2, 6, 12, -13],
    [9, -12, 10, 3],
    [-8, 4, -7, 9],
    [-11, 12, -4, -6],
    [1, 12, 2, -8],
    [6, -9, 7, -4],
    [2, 3, 3, -2],
    [6, 3, 11, 0],
    [3, -3, 8, -8],
    [7, 8, 9, 3],
    [-11, -5, -6, -4],
    [-10, 11, -5, 10],
    [-5, -8, -3, 12],
    [-10, 5, -9, 0],
    [8, -1, 12, -6],
    [4, -6, 6, -11],
    [-10, 12, -8, 7],
    [4, -2, 6, 7],
    [-2, 0, -2, 12],
    [-5, -8, -5, 2],
    [7, -6, 10, 12],
    [-9, -13, -8, -8],
    [-5, -13, -5, -2],
    [8, -8, 9, -13],
    [-9, -11, -9, 0],
    [1, -8, 1, -2],
    [7, -4, 9, 1],
    [-2, 1, -1, -4],
    [11, -6, 12, -11],
    [-12, -9, -6, 4],
    [3, 7, 7, 12],
    [5, 5, 10, 8],
    [0, -4, 2, 8],
    [-9, 12, -5, -13],
    [0, 7, 2, 12],
    [-1, 2, 1, 7],
    [5, 11, 7, -9],
    [3, 5, 6, -8],
    [-13, -4, -8, 9],
    [-5, 9, -3, -3],
    [-4, -7, -3, -12],
    [6, 5, 8, 0],
    [-7, 6, -6, 12],
    [-13, 6, -5, -2],
    [1, -10, 3, 10],
    [4, 1, 8, -4],
    [-2, -2, 2, -13],
    [2, -12, 12, 12],
    [-2, -13, 0, -6],
    [4, 1, 9, 3],
    [-6, -10, -3, -5],
    [-3, -13, -1, 1],
    [7, 5, 12, -11],
    [4, -2, 5, -7],
    [-13, 9, -9, -5],
    [7, 1, 8, 6],
    [7, -8, 7, 6],
    [-7, -4, -7, 1],
    [-8, 11, -7, -8],
    [-13, 6, -12, -8],
    [2, 4, 3, 9],
    [10, -5, 12, 3],
    [-6, -5, -6, 7],
    [8, -3, 9, -8],
    [2, -12, 2, 8],
    [-11, -2, -10, 3],
    [-12, -13, -7, -9],
    [-11, 0, -10, -5],
    [5, -3, 11, 8],
    [-2, -13, -1, 12],
    [-1, -8, 0, 9],
    [-13, -11, -12, -5],
    [-10, -2, -10, 11],
    [-3, 9, -2, -13],
    [2, -3, 3, 2],
    [-9, -13, -4, 0],
    [-4, 6, -3, -10],
    [-4, 12, -2, -7],
    [-6, -11, -4, 9],
    [6, -3, 6, 11],
    [-13, 11, -5, 5],
    [11, 11, 12, 6],
    [7, -5, 12, -2],
    [-1, 12, 0, 7],
    [-4, -8, -3, -2],
    [-7, 1, -6, 7],
    [-13, -12, -8, -13],
    [-7, -2, -6, -8],
    [-8, 5, -6, -9],
    [-5, -1, -4, 5],
    [-13, 7, -8, 10],
    [1, 5, 5, -13],
    [1, 0, 10, -13],
    [9, 12, 10, -1],
    [5, -8, 10, -9],
    [-1, 11, 1, -13],
    [-9, -3, -6, 2],
    [-1, -10, 1, 12],
    [-13, 1, -8, -10],
    [8, -11, 10, -6],
    [2, -13, 3, -6],
    [7, -13, 12, -9],
    [-10, -10, -5, -7],
    [-10, -8, -8, -13],
    [4, -6, 8, 5],
    [3, 12, 8, -13],
    [-4, 2, -3, -3],
    [5, -13, 10, -12],
    [4, -13, 5, -1],
    [-9, 9, -4, 3],
    [0, 3, 3, -9],
    [-12, 1, -6, 1],
    [3, 2, 4, -8],
    [-10, -10, -10, 9],
    [8, -13, 12, 12],
    [-8, -12, -6, -5],
    [2, 2, 3, 7],
    [10, 6, 11, -8],
    [6, 8, 8, -12],
    [-7, 10, -6, 5],
    [-3, -9, -3, 9],
    [-1, -13, -1, 5],
    [-3, -7, -3, 4],
    [-8, -2, -8, 3],
    [4, 2, 12, 12],
    [2, -5, 3, 11],
    [6, -9, 11, -13],
    [3, -1, 7, 12],
    [11, -1, 12, 4],
    [-3, 0, -3, 6],
    [4, -11, 4, 12],
    [2, -4, 2, 1],
    [-10, -6, -8, 1],
    [-13, 7, -11, 1],
    [-13, 12, -11, -13],
    [6, 0, 11, -13],
    [0, -1, 1, 4],
    [-13, 3, -9, -2],
    [-9, 8, -6, -3],
    [-13, -6, -8, -2],
    [5, -9, 8, 10],
    [2, 7, 3, -9],
    [-1, -6, -1, -1],
    [9, 5, 11, -2],
    [11, -3, 12, -8],
    [3, 0, 3, 5],
    [-1, 4, 0, 10],
    [3, -6, 4, 5],
    [-13, 0, -10, 5],
    [5, 8, 12, 11],
    [8, 9, 9, -6],
    [7, -4, 8, -12],
    [-10, 4, -10, 9],
    [7, 3, 12, 4],
    [9, -7, 10, -2],
    [7, 0, 12, -2],
    [-1, -6, 0, -11],
];

/// `v` to the nearest integer, halves to even (as OpenCV's `cvRound`), for |v| < 2²²: adding
/// 1.5·2²³ leaves the rounded integer in the low mantissa bits (IEEE-754 round-to-nearest-even),
/// read back through the bit pattern. Only adds and integer ops, so the loop vectorises, and
/// the result is the same on every IEEE-754 target.
#[inline]
fn round_half_even(v: f32) -> i32 {
    const MAGIC: f32 = 12_582_912.0; // 1.5 · 2^23
    ((v + MAGIC).to_bits() as i32).wrapping_sub(MAGIC.to_bits() as i32)
}

/// Pattern coordinates as flat arrays: point `2i` is `a` of bit `i`, point `2i + 1` is `b`.
const fn pattern_coords(dim: usize) -> [f32; 512] {
    let mut o = [0f32; 512];
    let mut i = 0;
    while i < 256 {
        o[2 * i] = PATTERN[i][dim] as f32;
        o[2 * i + 1] = PATTERN[i][2 + dim] as f32;
        i += 1;
    }
    o
}
const PATTERN_XS: [f32; 512] = pattern_coords(0);
const PATTERN_YS: [f32; 512] = pattern_coords(1);

/// `(sin θ, cos θ)` of an angle in degrees, as every steering uses them.
#[inline]
fn sin_cos_deg(angle_deg: f32) -> (f32, f32) {
    let a = angle_deg * (crate::math::PI_F32 / 180.0);
    (crate::math::sin(a), crate::math::cos(a))
}

/// Pattern point `i` rotated by (`s`, `c`) = (sin θ, cos θ), rounded half to even.
#[inline(always)]
fn rotate(i: usize, s: f32, c: f32) -> (i32, i32) {
    let (x, y) = (PATTERN_XS[i], PATTERN_YS[i]);
    (
        round_half_even(x * c - y * s),
        round_half_even(x * s + y * c),
    )
}

/// The pattern rotated by one angle: the offset of every point (bit `i` compares points `2i`
/// and `2i + 1`).
#[derive(Clone, Copy)]
pub struct RotatedPattern {
    dx: [i8; 512],
    dy: [i8; 512],
}

impl RotatedPattern {
    /// The pattern rotated by `angle_deg` (degrees, counter-clockwise in image coordinates).
    pub fn new(angle_deg: f32) -> Self {
        let (s, c) = sin_cos_deg(angle_deg);
        let (mut dx, mut dy) = ([0i8; 512], [0i8; 512]);
        // Branch-free over flat arrays (vectorisable): |x|, |y| ≤ 13, so |rotated| ≤ 18.4 <
        // PATTERN_RADIUS and the i8 conversion is exact.
        for i in 0..512 {
            let (rx, ry) = rotate(i, s, c);
            dx[i] = rx as i8;
            dy[i] = ry as i8;
        }
        Self { dx, dy }
    }

    /// `[dx_a, dy_a, dx_b, dy_b]` of bit `i` (`i < 256`).
    pub fn pair(&self, i: usize) -> [i8; 4] {
        let i = i.min(255);
        [
            self.dx[2 * i],
            self.dy[2 * i],
            self.dx[2 * i + 1],
            self.dy[2 * i + 1],
        ]
    }
}

/// The descriptor of the keypoint at integer level coordinates (`x`, `y`) on the blurred level
/// `blurred` (packed, `width` px per row). The caller guarantees that (`x`, `y`) is at least
/// [`PATTERN_RADIUS`] px inside the level; out-of-range samples read as 0 instead of panicking.
pub fn describe(
    blurred: &[u8],
    width: usize,
    x: usize,
    y: usize,
    rot: &RotatedPattern,
) -> Descriptor {
    if !windowed(blurred, width, x, y) {
        return describe_checked(blurred, width, x, y, rot);
    }
    let mut idx = [0u16; 512];
    for ((o, &dx), &dy) in idx.iter_mut().zip(rot.dx.iter()).zip(rot.dy.iter()) {
        *o = window_index(i32::from(dx), i32::from(dy));
    }
    describe_window(blurred, width, x, y, &idx)
}

/// [`describe`] with the pattern rotated by `angle_deg`: the same bits as
/// `describe(…, &RotatedPattern::new(angle_deg))`. Where the windowed path applies, the
/// rotated points go straight to window indices (no `i8` offsets stored and re-read: the
/// steering was 6 % of an extraction).
pub fn describe_steered(
    blurred: &[u8],
    width: usize,
    x: usize,
    y: usize,
    angle_deg: f32,
) -> Descriptor {
    if !windowed(blurred, width, x, y) {
        return describe_checked(blurred, width, x, y, &RotatedPattern::new(angle_deg));
    }
    let (s, c) = sin_cos_deg(angle_deg);
    let mut idx = [0u16; 512];
    for (i, o) in idx.iter_mut().enumerate() {
        let (dx, dy) = rotate(i, s, c);
        *o = window_index(dx, dy);
    }
    describe_window(blurred, width, x, y, &idx)
}

/// Side of the window [`describe_window`] copies around a keypoint.
const WINDOW_SIDE: usize = 2 * PATTERN_RADIUS + 1;
/// The window buffer's length: a power of two, so masked indices are provably in it.
const WINDOW_LEN: usize = (WINDOW_SIDE * WINDOW_SIDE).next_power_of_two();

/// Whether the windowed path applies: a target with vector units (on Cortex-M the window copy
/// costs more than the bounds checks it saves) and the whole window inside the level.
#[inline]
fn windowed(blurred: &[u8], width: usize, x: usize, y: usize) -> bool {
    const R: usize = PATTERN_RADIUS;
    crate::VECTOR_UNITS
        && x >= R
        && y >= R
        && x + R < width
        && (y + R + 1)
            .checked_mul(width)
            .is_some_and(|e| e <= blurred.len())
}

/// Index into the keypoint's window of the sample at offset (`dx`, `dy`), `|dx|, |dy| ≤ R`.
#[inline(always)]
fn window_index(dx: i32, dy: i32) -> u16 {
    const R: i32 = PATTERN_RADIUS as i32;
    ((dy + R) * WINDOW_SIDE as i32 + dx + R) as u16
}

/// The descriptor from the `WINDOW_SIDE`² window around (`x`, `y`) (the caller checked
/// [`windowed`]) and the window index of every pattern point.
fn describe_window(
    blurred: &[u8],
    width: usize,
    x: usize,
    y: usize,
    idx: &[u16; 512],
) -> Descriptor {
    const R: usize = PATTERN_RADIUS;
    const S: usize = WINDOW_SIDE;
    const WIN: usize = WINDOW_LEN;
    // The window around the keypoint copied once, then every sample is an index into it that
    // is in range by construction (|offset| < R): no per-sample bounds checks. The indices
    // were computed first over flat arrays (vectorises) and stored, then read back one per
    // sample: cheaper than extracting them from vector registers.
    let mut win = [0u8; WIN];
    for (r, dst) in win[..S * S].chunks_exact_mut(S).enumerate() {
        let start = (y - R + r) * width + x - R;
        dst.copy_from_slice(&blurred[start..start + S]);
    }
    // Each pair compared as it is read (scalar loads and a flag per bit): LLVM's vectorised
    // form of "sample all 512, then compare" emulated the gather lane by lane, one serial
    // chain of byte inserts per 16 samples.
    let mut d = [0u8; 32];
    for (byte, pairs) in d.iter_mut().zip(idx.chunks_exact(16)) {
        let mut b = 0u8;
        for bit in 0..8 {
            let p = win[usize::from(pairs[2 * bit]) & (WIN - 1)];
            let q = win[usize::from(pairs[2 * bit + 1]) & (WIN - 1)];
            b |= u8::from(p < q) << bit;
        }
        *byte = b;
    }
    d
}

/// The comparison bits of the 256 sampled pairs `v[2i] < v[2i + 1]`.
#[inline]
fn pack_bits(v: &[u8; 512]) -> Descriptor {
    let mut d = [0u8; 32];
    for (byte, chunk) in d.iter_mut().zip(v.chunks_exact(16)) {
        let mut b = 0u8;
        for bit in 0..8 {
            b |= u8::from(chunk[2 * bit] < chunk[2 * bit + 1]) << bit;
        }
        *byte = b;
    }
    d
}

/// [`describe`] sample by sample with a checked read each (out-of-range samples read as 0):
/// keypoints closer than [`PATTERN_RADIUS`] to the border, and the reference in tests.
fn describe_checked(
    blurred: &[u8],
    width: usize,
    x: usize,
    y: usize,
    rot: &RotatedPattern,
) -> Descriptor {
    let w = width as isize;
    let centre = (y * width + x) as isize;
    // Flat offsets first (vectorises), then the samples; a negative index wraps to a huge
    // `usize` and, like one past the end, reads as 0.
    // (|offset| ≤ 19·width + 19 fits i32 for any width the core accepts.)
    let w32 = w as i32;
    let mut off = [0i32; 512];
    for ((o, &dx), &dy) in off.iter_mut().zip(rot.dx.iter()).zip(rot.dy.iter()) {
        *o = i32::from(dy) * w32 + i32::from(dx);
    }
    let mut v = [0u8; 512];
    for (o, &k) in v.iter_mut().zip(off.iter()) {
        let i = centre + k as isize;
        *o = blurred.get(i as usize).copied().unwrap_or(0);
    }
    pack_bits(&v)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pattern_spans_31x31() {
        let (mut lo, mut hi) = (0i8, 0i8);
        for p in PATTERN.iter() {
            for &v in p {
                lo = lo.min(v);
                hi = hi.max(v);
            }
        }
        assert_eq!((lo, hi), (-13, 12));
        assert_eq!(PATTERN[0], [8, -3, 9, 5]);
        assert_eq!(PATTERN[255], [-1, -6, 0, -11]);
        assert_eq!(BLUR_TAPS.iter().sum::<u32>(), 256);
    }

    #[test]
    fn rounding_is_half_to_even() {
        for (v, r) in [
            (0.5f32, 0),
            (1.5, 2),
            (2.5, 2),
            (-0.5, 0),
            (-1.5, -2),
            (0.49999997, 0),
            (18.4, 18),
            (-18.6, -19),
            (-0.2, 0),
        ] {
            assert_eq!(round_half_even(v), r, "{v}");
        }
    }

    #[test]
    fn rotation_by_zero_is_identity_and_by_90_swaps() {
        let r0 = RotatedPattern::new(0.0);
        let r90 = RotatedPattern::new(90.0);
        for (i, p) in PATTERN.iter().enumerate() {
            assert_eq!(r0.pair(i), *p);
            let o = r90.pair(i);
            assert_eq!([o[0], o[1], o[2], o[3]], [-p[1], p[0], -p[3], p[2]]);
        }
    }

    proptest::proptest! {
        #![proptest_config(proptest::prelude::ProptestConfig::with_cases(64))]
        /// The windowed fast path reads the same samples as the checked one, at every
        /// position (border ones take the checked path) and angle, and steering straight to
        /// window indices gives the same bits as the stored rotated pattern.
        #[test]
        fn windowed_describe_equals_checked(
            w in 1usize..90,
            h in 1usize..60,
            seed in 0u64..u64::MAX,
            angle in -400f32..400f32,
        ) {
            let mut rng = crate::rng::Rng::new(seed);
            let img: std::vec::Vec<u8> = (0..w * h).map(|_| (rng.next_u32() >> 24) as u8).collect();
            let rot = RotatedPattern::new(angle);
            for _ in 0..20 {
                let (x, y) = (rng.below(w as u32 + 4) as usize, rng.below(h as u32 + 4) as usize);
                let reference = describe_checked(&img, w, x, y, &rot);
                proptest::prop_assert_eq!(describe(&img, w, x, y, &rot), reference);
                proptest::prop_assert_eq!(describe_steered(&img, w, x, y, angle), reference);
            }
        }
        /// The blur equals the exact 2D sum on random sizes (rows narrower than the kernel
        /// included) and textures, saturated regions included (the largest sums).
        #[test]
        fn blur_equals_direct_2d_sum(w in 4usize..110, h in 4usize..30, seed in 0u64..u64::MAX) {
            let mut rng = crate::rng::Rng::new(seed);
            let src: std::vec::Vec<u8> = (0..w * h)
                .map(|_| match rng.below(4) {
                    0 => 255,
                    1 => 0,
                    _ => (rng.next_u32() >> 24) as u8,
                })
                .collect();
            check_blur(&src, w, h);
            check_blur(&std::vec![255u8; w * h], w, h);
        }
    }

    fn check_blur(src: &[u8], w: usize, h: usize) {
        let img = ImageView::packed(src, w, h).unwrap();
        let mut dst = std::vec![0u8; w * h];
        let mut tmp = std::vec![0u16; w * 7];
        assert!(blur_7x7(&img, &mut dst, &mut tmp));
        for y in 0..h {
            for x in 0..w {
                let mut s = 0u32;
                for (j, ty) in BLUR_TAPS.iter().enumerate() {
                    for (i, tx) in BLUR_TAPS.iter().enumerate() {
                        let sy = reflect(y as isize + j as isize - 3, h);
                        let sx = reflect(x as isize + i as isize - 3, w);
                        s += u32::from(src[sy * w + sx]) * tx * ty;
                    }
                }
                assert_eq!(
                    dst[y * w + x],
                    ((s + (1 << 15)) >> 16) as u8,
                    "({x},{y}) {w}x{h}"
                );
            }
        }
    }

    #[test]
    fn blur_keeps_constant_and_matches_direct_2d_sum() {
        let (w, h) = (23usize, 17usize);
        let mut src = [0u8; 23 * 17];
        let mut rng = crate::rng::Rng::new(7);
        for v in src.iter_mut() {
            *v = (rng.next_u32() >> 24) as u8;
        }
        check_blur(&src, w, h);
        let flat = [77u8; 23 * 17];
        let mut dst = [0u8; 23 * 17];
        let mut tmp = [0u16; 23 * 7];
        assert!(blur_7x7(
            &ImageView::packed(&flat, w, h).unwrap(),
            &mut dst,
            &mut tmp
        ));
        assert!(dst.iter().all(|&v| v == 77));
    }
}
