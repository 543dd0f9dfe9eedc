//! FAST-9 corner detection (Rosten & Drummond) with 3×3 non-maximum suppression.
//!
//! A pixel `c` is a corner at threshold `t` when 9 contiguous pixels of the 16-pixel Bresenham
//! circle of radius 3 are all brighter than `c + t` or all darker than `c − t`. Its score is the
//! largest `t` for which it still is one (OpenCV's FAST score): `max over 9-arcs of
//! min |p − c| over the arc, minus 1`. Non-maximum suppression keeps a corner whose score is
//! strictly greater than the scores of its 8 neighbours (non-corners score 0).
//!
//! The segment test first rejects, branch-free over a whole row, pixels without a run of four
//! on both the even and the odd circle pixels (any 9-arc contains both), then checks the 9-run
//! exactly on 16-bit brightness masks; the score is computed for corners only. Everything is
//! integer arithmetic.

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

/// Scores of row `y` of `img` for `x` in `x0..x1` into `out[..x1 − x0]`: the FAST score where the
/// pixel is a corner at threshold `t` (score ≥ `t`), else 0.
///
/// Two passes: a branch-free prefilter over the whole row (vectorisable), then the full
/// segment test and score where it passed.
///
/// Precondition (the caller's): `FAST_RADIUS ≤ y < height − FAST_RADIUS`,
/// `FAST_RADIUS ≤ x0 ≤ x1 ≤ width − FAST_RADIUS`, `out.len() ≥ x1 − x0`, `t ≥ 1`.
pub fn score_row(img: &ImageView<'_>, y: usize, x0: usize, x1: usize, t: u8, out: &mut [u8]) {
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
