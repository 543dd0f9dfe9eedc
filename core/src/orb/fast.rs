//! FAST-9 corner detection (Rosten & Drummond) with 3×3 non-maximum suppression.
//!
//! A pixel `c` is a corner at threshold `t` when 9 contiguous pixels of the 16-pixel Bresenham
//! circle of radius 3 are all brighter than `c + t` or all darker than `c − t`. Its score is the
//! largest `t` for which it still is one (OpenCV's FAST score): `max over 9-arcs of
//! min |p − c| over the arc, minus 1`. Non-maximum suppression keeps a corner whose score is
//! strictly greater than the scores of its 8 neighbours (non-corners score 0).
//!
//! Two kernels give the same bytes (tested, proptest): [`score_row_blocks`] (x86-64, AArch64)
//! computes the score itself lane-wise over blocks of 32 pixels (autovectorised; explicit AVX2
//! on x86-64 builds with AVX2), after a compass-pixel rejection per block (a pixel is a corner
//! at `t` exactly when its score is at least `t`); [`score_row_scalar`] (Cortex-M, and the
//! reference) first rejects, branch-free over the row, pixels without a run of four on both the
//! even and the odd circle pixels (any 9-arc contains both), then checks the 9-run exactly on
//! 16-bit brightness masks and scores the corners only. Everything is integer arithmetic.

use crate::image::ImageView;

/// Radius of the FAST circle, px.
pub const FAST_RADIUS: usize = 3;
/// Contiguous circle pixels a corner needs (FAST-9).
pub const ARC: usize = 9;

/// The circle as (dx, dy), contiguous order starting at the top.
pub const CIRCLE: [(i8, i8); 16] = [
    (0, -3),
    (1, -3),
    (2, -2),
    (3, -1),
    (3, 0),
    (3, 1),
    (2, 2),
    (1, 3),
    (0, 3),
    (-1, 3),
    (-2, 2),
    (-3, 1),
    (-3, 0),
    (-3, -1),
    (-2, -2),
    (-1, -3),
];

/// Whether a 16-bit circular mask holds a run of [`ARC`] set bits.
#[inline]
fn has_arc(mask: u32) -> bool {
    let m = mask | (mask << 16);
    let r2 = m & (m >> 1);
    let r4 = r2 & (r2 >> 2);
    let r8 = r4 & (r4 >> 4);
    (r8 & (m >> 8)) != 0
}

/// FAST score of the pixel whose 16 circle differences `p − c` are `d`: the largest `t` with a
/// 9-arc all `> t` or all `< −t`, i.e. `max over arcs of min |d| on the arc, minus 1`, clamped
/// to `0..=254`.
///
/// Arc minima (and maxima, for the dark side) by doubling windows over the circle unrolled to
/// 25 entries: windows of 2, 4, 8, then 9: 4 × 16 min/max operations instead of 9 × 16.
#[inline]
fn score_from_diffs(d: &[i16; 16]) -> u8 {
    let e: [i16; 32] = core::array::from_fn(|i| d[i & 15]);
    let m2: [(i16, i16); 24] = core::array::from_fn(|i| (e[i].min(e[i + 1]), e[i].max(e[i + 1])));
    let m4: [(i16, i16); 22] =
        core::array::from_fn(|i| (m2[i].0.min(m2[i + 2].0), m2[i].1.max(m2[i + 2].1)));
    let mut best_bright = i16::MIN;
    let mut best_dark = i16::MAX;
    for k in 0..16 {
        let lo = m4[k].0.min(m4[k + 4].0).min(e[k + 8]);
        let hi = m4[k].1.max(m4[k + 4].1).max(e[k + 8]);
        best_bright = best_bright.max(lo);
        best_dark = best_dark.min(hi);
    }
    // Bright arcs: all d ≥ lo; dark arcs: all −d ≥ −hi.
    let best = best_bright.max(-best_dark);
    (best - 1).clamp(0, 254) as u8
}

/// [`score_from_diffs`] of four pixels at once, lane-wise: `d[k][n]` is circle pixel `k` of
/// pixel `n` in lanes 0–3 and its negation in lanes 4–7, so that both sides take arc minima
/// (one 8-lane `i16` vector per step, the same doubling windows).
#[inline]
fn scores4_from_diffs(d: &[[i16; 8]; 16]) -> [u8; 4] {
    let m2: [[i16; 8]; 24] =
        core::array::from_fn(|i| core::array::from_fn(|n| d[i & 15][n].min(d[(i + 1) & 15][n])));
    let m4: [[i16; 8]; 20] =
        core::array::from_fn(|i| core::array::from_fn(|n| m2[i][n].min(m2[i + 2][n])));
    let mut best = [i16::MIN; 8];
    for k in 0..16 {
        for n in 0..8 {
            let arc = m4[k][n].min(m4[k + 4][n]).min(d[(k + 8) & 15][n]);
            best[n] = best[n].max(arc);
        }
    }
    core::array::from_fn(|n| (best[n].max(best[n + 4]) - 1).clamp(0, 254) as u8)
}

/// Pixels per block of the row kernel [`score_row_blocks`] (one AVX2 register of bytes).
pub const BLOCK: usize = 32;

/// Scores of row `y` of `img` for `x` in `x0..x1` into `out[..x1 − x0]`: the FAST score where the
/// pixel is a corner at threshold `t` (score ≥ `t`), else 0.
///
/// On targets with vector units (x86-64, AArch64) this is [`score_row_blocks`], elsewhere
/// (Cortex-M) [`score_row_scalar`]; both give the same bytes (tested).
///
/// Precondition (the caller's): `FAST_RADIUS ≤ y < height − FAST_RADIUS`,
/// `FAST_RADIUS ≤ x0 ≤ x1 ≤ width − FAST_RADIUS`, `out.len() ≥ x1 − x0`, `t ≥ 1`.
#[inline]
pub fn score_row(img: &ImageView<'_>, y: usize, x0: usize, x1: usize, t: u8, out: &mut [u8]) {
    if crate::VECTOR_UNITS {
        score_row_blocks(img, y, x0, x1, t, out);
    } else {
        score_row_scalar(img, y, x0, x1, t, out);
    }
}

/// [`score_row`] in blocks of [`BLOCK`] pixels, written for autovectorisation: blocks where no
/// pixel has two circle-adjacent of the pixels 0, 4, 8, 12 beyond `c ± t` on one side are
/// skipped (every 9-arc holds two of them); in the others the score runs lane-wise on the
/// saturated differences `sat(p − c)` and `sat(c − p)` (bytes), arc minima by doubling windows
/// (`m2 = min(d_k, d_k+1)`, `m4`, `m8`, `m9 = min(m8, d_k+8)`), the best arc per side, and
/// lanes scoring below `t` are zeroed. x86-64 builds with AVX2 run the block in registers
/// (`super::avx2::fast_block`, same bytes), where a lane needs only the side whose compass test
/// it passed, so a block where no lane passed both runs one pass. The last partial block
/// overlaps the one before it; rows shorter than a block use [`score_row_scalar`].
pub fn score_row_blocks(
    img: &ImageView<'_>,
    y: usize,
    x0: usize,
    x1: usize,
    t: u8,
    out: &mut [u8],
) {
    let n = x1.saturating_sub(x0).min(out.len());
    if n < BLOCK {
        score_row_scalar(img, y, x0, x1, t, out);
        return;
    }
    let out = &mut out[..n];
    let rows: [&[u8]; 7] = core::array::from_fn(|k| img.row(y + k - FAST_RADIUS));
    #[cfg(all(target_arch = "x86_64", target_feature = "avx2"))]
    {
        // The seven rows from 3 px left of x0 to 3 px right of x1 − 1 (inside the image by the
        // precondition), read by the AVX2 block one window per row.
        let mut r7: [&[u8]; 7] = [&[]; 7];
        for (d, r) in r7.iter_mut().zip(rows) {
            *d = r.get(x0 - FAST_RADIUS..x0 + n + FAST_RADIUS).unwrap_or(&[]);
        }
        for_blocks(out, |j, o| {
            *o = super::avx2::fast_block(&r7, j, t).unwrap_or([0; BLOCK])
        });
    }
    #[cfg(not(all(target_arch = "x86_64", target_feature = "avx2")))]
    {
        // Circle pixel `k` of column `x0 + j` is `circle[k][j]`; the centre is `centre[j]`.
        let circle: [&[u8]; 16] = core::array::from_fn(|k| {
            let (dx, dy) = CIRCLE[k];
            let r = rows[(3 + dy) as usize];
            r.get((x0 as isize + isize::from(dx)) as usize..)
                .unwrap_or(&[])
        });
        let centre = rows[3].get(x0..).unwrap_or(&[]);
        let mut scratch = Scratch {
            d: [[0; BLOCK]; 16],
            m2: [[0; BLOCK]; 16],
            m4: [[0; BLOCK]; 16],
        };
        for_blocks(out, |j, o| block(&circle, centre, j, t, &mut scratch, o));
    }
}

/// Calls `f(j, out[j..j + BLOCK])` for blocks covering `out` (`out.len() ≥ BLOCK`); the last
/// partial block overlaps the one before it.
#[inline(always)]
fn for_blocks(out: &mut [u8], mut f: impl FnMut(usize, &mut [u8; BLOCK])) {
    let n = out.len();
    let mut start = 0usize;
    loop {
        if let Some(o) = out
            .get_mut(start..start + BLOCK)
            .and_then(|s| s.first_chunk_mut::<BLOCK>())
        {
            f(start, o);
        }
        if start + BLOCK >= n {
            break;
        }
        start = (start + BLOCK).min(n - BLOCK);
    }
}

/// One block of [`score_row_blocks`] at offsets `j..j + BLOCK` of the row slices, portable:
/// the kernel of builds without AVX2 (x86-64 builds with AVX2 use `super::avx2::fast_block`,
/// tested equal to this).
#[cfg_attr(all(target_arch = "x86_64", target_feature = "avx2"), allow(dead_code))]
#[inline]
fn block(
    circle: &[&[u8]; 16],
    centre: &[u8],
    j: usize,
    t: u8,
    scratch: &mut Scratch,
    out: &mut [u8; BLOCK],
) {
    const Z: [u8; BLOCK] = [0; BLOCK];
    let at = |k: usize| -> &[u8; BLOCK] {
        circle[k]
            .get(j..)
            .and_then(|s| s.first_chunk::<BLOCK>())
            .unwrap_or(&Z)
    };
    let c = centre
        .get(j..)
        .and_then(|s| s.first_chunk::<BLOCK>())
        .unwrap_or(&Z);
    let hi = lanes(|i| c[i].saturating_add(t));
    let lo = lanes(|i| c[i].saturating_sub(t));
    // Quick rejection on the compass pixels 0, 4, 8, 12.
    let (p0, p4, p8, p12) = (at(0), at(4), at(8), at(12));
    let (mut any_bright, mut any_dark) = (0u8, 0u8);
    for i in 0..BLOCK {
        let b = [p0[i] > hi[i], p4[i] > hi[i], p8[i] > hi[i], p12[i] > hi[i]];
        let d = [p0[i] < lo[i], p4[i] < lo[i], p8[i] < lo[i], p12[i] < lo[i]];
        any_bright |= u8::from((b[0] & b[1]) | (b[1] & b[2]) | (b[2] & b[3]) | (b[3] & b[0]));
        any_dark |= u8::from((d[0] & d[1]) | (d[1] & d[2]) | (d[2] & d[3]) | (d[3] & d[0]));
    }
    if any_bright | any_dark == 0 {
        *out = Z;
        return;
    }
    // The score lane-wise on saturated differences: `sat(p − c)` for the bright side and
    // `sat(c − p)` for the dark one, arc minima by doubling windows, the best arc per side.
    // A pixel is a corner at `t` exactly when its score is at least `t` (an arc all `> c + t`
    // has minimum difference `≥ t + 1`), so no separate segment test is needed.
    // A side whose compass test failed on every lane has no corner in the block (its score is
    // below `t + 1` on every lane), so it is left at 0.
    let p: [&[u8; BLOCK]; 16] = core::array::from_fn(at);
    let mut bright = Z;
    let mut dark = Z;
    let Scratch { d, m2, m4 } = scratch;
    if any_bright != 0 {
        for k in 0..16 {
            for i in 0..BLOCK {
                d[k][i] = p[k][i].saturating_sub(c[i]);
            }
        }
        bright = best_arc_min(d, m2, m4);
    }
    if any_dark != 0 {
        for k in 0..16 {
            for i in 0..BLOCK {
                d[k][i] = c[i].saturating_sub(p[k][i]);
            }
        }
        dark = best_arc_min(d, m2, m4);
    }
    for i in 0..BLOCK {
        let s = bright[i].max(dark[i]).saturating_sub(1);
        out[i] = if s >= t { s } else { 0 };
    }
}

/// Working arrays of [`block`], kept across the blocks of a row (written before they are read,
/// so they are not cleared per block).
#[cfg_attr(all(target_arch = "x86_64", target_feature = "avx2"), allow(dead_code))]
struct Scratch {
    d: [[u8; BLOCK]; 16],
    m2: [[u8; BLOCK]; 16],
    m4: [[u8; BLOCK]; 16],
}

/// A block of lanes, lane `i` computed by `f(i)`.
#[cfg_attr(all(target_arch = "x86_64", target_feature = "avx2"), allow(dead_code))]
#[inline(always)]
fn lanes(f: impl FnMut(usize) -> u8) -> [u8; BLOCK] {
    core::array::from_fn(f)
}

/// Per lane, the largest minimum of `d` over the 16 circular 9-arcs (`d[k..k + 9]`), by
/// doubling windows: `m2 = min(d_k, d_k+1)`, `m4 = min(m2_k, m2_k+2)`, `m9 = min(m4_k, m4_k+4,
/// d_k+8)`; `m2` and `m4` are working space.
#[cfg_attr(all(target_arch = "x86_64", target_feature = "avx2"), allow(dead_code))]
#[inline(always)]
fn best_arc_min(
    d: &[[u8; BLOCK]; 16],
    m2: &mut [[u8; BLOCK]; 16],
    m4: &mut [[u8; BLOCK]; 16],
) -> [u8; BLOCK] {
    for k in 0..16 {
        for i in 0..BLOCK {
            m2[k][i] = d[k][i].min(d[(k + 1) % 16][i]);
        }
    }
    for k in 0..16 {
        for i in 0..BLOCK {
            m4[k][i] = m2[k][i].min(m2[(k + 2) % 16][i]);
        }
    }
    let mut r = [0u8; BLOCK];
    for k in 0..16 {
        for i in 0..BLOCK {
            r[i] = r[i].max(m4[k][i].min(m4[(k + 4) % 16][i]).min(d[(k + 8) % 16][i]));
        }
    }
    r
}

/// [`score_row`] pixel by pixel (the portable reference): a branch-free prefilter over the row
/// (vectorisable), then the full segment test and score where it passed.
pub fn score_row_scalar(
    img: &ImageView<'_>,
    y: usize,
    x0: usize,
    x1: usize,
    t: u8,
    out: &mut [u8],
) {
    let n = x1.saturating_sub(x0).min(out.len());
    if n == 0 {
        return;
    }
    let out = &mut out[..n];
    prefilter(img, y, x0, t, out);
    let stride = img.stride() as isize;
    let data = img.data();
    let offsets: [isize; 16] = core::array::from_fn(|i| {
        let (dx, dy) = CIRCLE[i];
        isize::from(dy) * stride + isize::from(dx)
    });
    let t16 = i16::from(t);
    let row0 = (y as isize) * stride + x0 as isize;
    for (i, o) in out.iter_mut().enumerate() {
        if *o == 0 {
            continue;
        }
        let ci = row0 + i as isize;
        let c = i16::from(data[ci as usize]);
        let mut d = [0i16; 16];
        let (mut bm, mut km) = (0u32, 0u32);
        for (k, off) in offsets.iter().enumerate() {
            let v = i16::from(data[(ci + off) as usize]) - c;
            d[k] = v;
            bm |= u32::from(v > t16) << k;
            km |= u32::from(v < -t16) << k;
        }
        *o = if has_arc(bm) || has_arc(km) {
            score_from_diffs(&d)
        } else {
            0
        };
    }
}

/// Whether the circular 8-bit pattern `b0..b7` holds four contiguous trues (branch-free).
#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn run4(b0: bool, b1: bool, b2: bool, b3: bool, b4: bool, b5: bool, b6: bool, b7: bool) -> bool {
    let (a01, a12, a23, a34) = (b0 & b1, b1 & b2, b2 & b3, b3 & b4);
    let (a45, a56, a67, a70) = (b4 & b5, b5 & b6, b6 & b7, b7 & b0);
    (a01 & a23)
        | (a12 & a34)
        | (a23 & a45)
        | (a34 & a56)
        | (a45 & a67)
        | (a56 & a70)
        | (a67 & a01)
        | (a70 & a12)
}

/// FAST score of the pixel (`x`, `y`) whatever the threshold (0 where no 9-arc differs from the
/// centre by more than 1): the value [`score_row`] gives it at any `t` it passes, and the
/// definition [`cross_scores`] is tested against. Same precondition as [`score_row`].
pub fn score_at(img: &ImageView<'_>, x: usize, y: usize) -> u8 {
    let c = i16::from(img.get(x, y));
    let d: [i16; 16] = core::array::from_fn(|k| {
        let (dx, dy) = CIRCLE[k];
        let p = img.get(
            (x as isize + isize::from(dx)) as usize,
            (y as isize + isize::from(dy)) as usize,
        );
        i16::from(p) - c
    });
    score_from_diffs(&d)
}

/// FAST scores ([`score_at`]) of the four neighbours of (`x`, `y`): left, right, up, down.
/// The 9×9 window around them is read once and the four scores run lane-wise (the sub-pixel
/// refinement of every kept corner needs them). Precondition: (`x`, `y`) at least
/// `FAST_RADIUS + 1` px inside `img` (else all four are 0).
pub fn cross_scores(img: &ImageView<'_>, x: usize, y: usize) -> [u8; 4] {
    const R: usize = FAST_RADIUS + 1;
    const CENTRES: [(usize, usize); 4] = [(R - 1, R), (R + 1, R), (R, R - 1), (R, R + 1)];
    if x < R || y < R || x + R >= img.width() || y + R >= img.height() {
        return [0; 4];
    }
    let mut win = [[0u8; 2 * R + 1]; 2 * R + 1];
    for (r, w) in win.iter_mut().enumerate() {
        let Some(row) = img.row(y + r - R).get(x - R..=x + R) else {
            return [0; 4];
        };
        w.copy_from_slice(row);
    }
    let mut d = [[0i16; 8]; 16];
    for (n, &(cx, cy)) in CENTRES.iter().enumerate() {
        let c = i16::from(win[cy][cx]);
        for (k, &(dx, dy)) in CIRCLE.iter().enumerate() {
            let (px, py) = (cx as isize + isize::from(dx), cy as isize + isize::from(dy));
            let v = i16::from(win[py as usize][px as usize]) - c;
            d[k][n] = v;
            d[k][n + 4] = -v;
        }
    }
    scores4_from_diffs(&d)
}

/// Total contrast of the circle around (`x`, `y`): `Σ |p − c|` over the 16 pixels (≤ 4080).
/// Used to order corners of equal FAST score. Same precondition as [`score_row`].
pub fn circle_contrast(img: &ImageView<'_>, x: usize, y: usize) -> u32 {
    let c = i32::from(img.get(x, y));
    let mut s = 0u32;
    for &(dx, dy) in CIRCLE.iter() {
        let p = img.get(
            (x as isize + isize::from(dx)) as usize,
            (y as isize + isize::from(dy)) as usize,
        );
        s += (i32::from(p) - c).unsigned_abs();
    }
    s
}

/// 1 where the pixel may be a corner at threshold `t`, else 0. Any 9-arc of the 16 circle pixels
/// contains four contiguous *even* pixels and four contiguous *odd* ones (every other pixel), so
/// a corner needs both runs on the same side (all brighter than `c + t` or all darker than
/// `c − t`). Branch-free over the row so that it vectorises; rejects most non-corners before
/// the exact test.
#[inline]
fn prefilter(img: &ImageView<'_>, y: usize, x0: usize, t: u8, out: &mut [u8]) {
    let n = out.len();
    let rows: [&[u8]; 7] = core::array::from_fn(|k| img.row(y + k - 3));
    // Circle pixel `i` of CIRCLE as a row slice aligned with x0..x0+n.
    let at = |i: usize| {
        let (dx, dy) = CIRCLE[i];
        let r = rows[(3 + dy) as usize];
        let s = (x0 as isize + isize::from(dx)) as usize;
        &r[s..s + n]
    };
    let c = &rows[3][x0..x0 + n];
    let (e0, e1, e2, e3, e4, e5, e6, e7) =
        (at(0), at(2), at(4), at(6), at(8), at(10), at(12), at(14));
    let (o0, o1, o2, o3, o4, o5, o6, o7) =
        (at(1), at(3), at(5), at(7), at(9), at(11), at(13), at(15));
    for i in 0..n {
        let hi = c[i].saturating_add(t);
        let lo = c[i].saturating_sub(t);
        let bright = run4(
            e0[i] > hi,
            e1[i] > hi,
            e2[i] > hi,
            e3[i] > hi,
            e4[i] > hi,
            e5[i] > hi,
            e6[i] > hi,
            e7[i] > hi,
        ) & run4(
            o0[i] > hi,
            o1[i] > hi,
            o2[i] > hi,
            o3[i] > hi,
            o4[i] > hi,
            o5[i] > hi,
            o6[i] > hi,
            o7[i] > hi,
        );
        let dark = run4(
            e0[i] < lo,
            e1[i] < lo,
            e2[i] < lo,
            e3[i] < lo,
            e4[i] < lo,
            e5[i] < lo,
            e6[i] < lo,
            e7[i] < lo,
        ) & run4(
            o0[i] < lo,
            o1[i] < lo,
            o2[i] < lo,
            o3[i] < lo,
            o4[i] < lo,
            o5[i] < lo,
            o6[i] < lo,
            o7[i] < lo,
        );
        out[i] = u8::from(bright | dark);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::vec;
    use std::vec::Vec;

    /// Reference segment test straight from the definition.
    fn is_corner_ref(img: &ImageView<'_>, x: usize, y: usize, t: i16) -> bool {
        let c = i16::from(img.get(x, y));
        let p: [i16; 16] = core::array::from_fn(|i| {
            let (dx, dy) = CIRCLE[i];
            i16::from(img.get(
                (x as isize + dx as isize) as usize,
                (y as isize + dy as isize) as usize,
            ))
        });
        (0..16).any(|k| {
            (0..ARC).all(|j| p[(k + j) % 16] > c + t) || (0..ARC).all(|j| p[(k + j) % 16] < c - t)
        })
    }

    /// Mixed test texture of `n` pixels: noise of amplitude `255 >> contrast` plus saturated,
    /// brightened (and with `dark`, darkened) pixels, so corners, near-corners and flat blocks
    /// all occur and the u8 bounds are tested.
    fn texture(rng: &mut crate::rng::Rng, n: usize, contrast: u32, dark: bool) -> Vec<u8> {
        (0..n)
            .map(|_| {
                let base = (rng.next_u32() >> 24) as u8 >> contrast.min(7);
                match rng.below(if dark { 10 } else { 8 }) {
                    0 => 255,
                    1 => 0,
                    2 => base.saturating_add(150),
                    3 if dark => base.saturating_sub(90),
                    _ => base,
                }
            })
            .collect()
    }

    /// Blocked and scalar row kernels give the same bytes on every row segment.
    fn blocks_match_scalar(px: &[u8], w: usize, h: usize, t: u8, x0: usize, x1: usize) {
        let img = ImageView::packed(px, w, h).unwrap();
        let mut a = vec![0u8; w];
        let mut b = vec![0u8; w];
        for y in 3..h - 3 {
            a.fill(0xAA);
            b.fill(0x55);
            score_row_blocks(&img, y, x0, x1, t, &mut a);
            score_row_scalar(&img, y, x0, x1, t, &mut b);
            assert_eq!(a[..x1 - x0], b[..x1 - x0], "row {y}, x {x0}..{x1}, t {t}");
        }
    }

    proptest::proptest! {
        #![proptest_config(proptest::prelude::ProptestConfig::with_cases(200))]
        #[test]
        fn blocked_kernel_is_bit_identical(
            w in 7usize..120,
            h in 7usize..20,
            seed in 0u64..u64::MAX,
            t in 1u8..=254,
            contrast in 0u32..=8,
            a in 0usize..1000,
            b in 0usize..1000,
        ) {
            let mut rng = crate::rng::Rng::new(seed);
            let px = texture(&mut rng, w * h, contrast, false);
            let (lo, hi) = (3, w - 3);
            let (mut x0, mut x1) = (lo + a % (hi - lo + 1), lo + b % (hi - lo + 1));
            if x0 > x1 {
                core::mem::swap(&mut x0, &mut x1);
            }
            blocks_match_scalar(&px, w, h, t, x0, x1);
            blocks_match_scalar(&px, w, h, t, lo, hi);
        }
    }

    /// The AVX2 block against the portable one on random 7-row windows: mixed textures and
    /// thresholds, so one-pass blocks, both-sides blocks and rejected blocks all occur.
    #[cfg(all(target_arch = "x86_64", target_feature = "avx2"))]
    #[test]
    fn avx2_block_equals_portable() {
        let w = 3 + BLOCK + 3 + 8;
        let mut rng = crate::rng::Rng::new(7);
        let mut kinds = [0usize; 3];
        for case in 0..20_000 {
            let px = texture(&mut rng, w * 7, (case % 9) as u32, true);
            let t = 1 + (rng.next_u32() % 80) as u8;
            let x0 = 3 + rng.below(8) as usize;
            let rows: [&[u8]; 7] = core::array::from_fn(|k| &px[k * w..(k + 1) * w]);
            let circle: [&[u8]; 16] = core::array::from_fn(|k| {
                let (dx, dy) = CIRCLE[k];
                &rows[(3 + dy) as usize][(x0 as isize + isize::from(dx)) as usize..]
            });
            let centre = &rows[3][x0..];
            let mut scratch = Scratch {
                d: [[0; BLOCK]; 16],
                m2: [[0; BLOCK]; 16],
                m4: [[0; BLOCK]; 16],
            };
            let mut want = [0u8; BLOCK];
            block(&circle, centre, 0, t, &mut scratch, &mut want);
            let r7: [&[u8]; 7] = core::array::from_fn(|k| &rows[k][x0 - 3..]);
            let got = super::super::avx2::fast_block(&r7, 0, t).unwrap();
            assert_eq!(got, want, "case {case}, t {t}");
            kinds[usize::from(want.iter().any(|&v| v > 0))
                + usize::from(want.iter().filter(|&&v| v > 0).count() > 4)] += 1;
        }
        // Every kind of block occurred: no corner, a few, many.
        assert!(kinds.iter().all(|&k| k > 100), "{kinds:?}");
    }

    #[test]
    fn blocked_kernel_on_real_texture() {
        // A synthetic test pattern wide enough for many blocks, every threshold class.
        let (w, h) = (333usize, 40usize);
        let mut px = vec![0u8; w * h];
        crate::workload::test_pattern(&mut px, w, h, 5);
        for t in [1u8, 7, 20, 60, 254] {
            blocks_match_scalar(&px, w, h, t, 3, w - 3);
            blocks_match_scalar(&px, w, h, t, 18, w - 18);
        }
    }

    #[test]
    fn arc_masks() {
        assert!(has_arc(0x01FF));
        assert!(!has_arc(0x00FF));
        assert!(has_arc(0xF01F)); // wraps around: bits 12..15 and 0..4
        assert!(!has_arc(0xAAAA));
    }

    #[test]
    fn scores_agree_with_the_definition() {
        let (w, h) = (40usize, 30usize);
        let mut px = [0u8; 40 * 30];
        let mut rng = crate::rng::Rng::new(99);
        for v in px.iter_mut() {
            *v = (rng.next_u32() >> 24) as u8 / 2 + if rng.below(5) == 0 { 120 } else { 0 };
        }
        let img = ImageView::packed(&px, w, h).unwrap();
        let mut out = [0u8; 40];
        let mut corners = 0;
        for y in 3..h - 3 {
            score_row(&img, y, 3, w - 3, 10, &mut out);
            for x in 3..w - 3 {
                let s = out[x - 3];
                assert_eq!(s > 0, is_corner_ref(&img, x, y, 10), "({x},{y})");
                if s > 0 {
                    corners += 1;
                    // The score is the largest threshold at which the pixel stays a corner.
                    assert!(is_corner_ref(&img, x, y, i16::from(s)));
                    assert!(!is_corner_ref(&img, x, y, i16::from(s) + 1));
                }
            }
        }
        assert!(corners > 20, "{corners}");
    }
}
