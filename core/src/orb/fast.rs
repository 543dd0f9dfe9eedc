//! FAST-9 corner detection (Rosten & Drummond) with 3×3 non-maximum suppression.
//!
//! A pixel `c` is a corner at threshold `t` when 9 contiguous pixels of the 16-pixel Bresenham
//! circle of radius 3 are all brighter than `c + t` or all darker than `c − t`. Its score is the
//! largest `t` for which it still is one (OpenCV's FAST score): `max over 9-arcs of
//! min |p − c| over the arc, minus 1`. Non-maximum suppression keeps a corner whose score is
//! strictly greater than the scores of its 8 neighbours (non-corners score 0).
//!
//! The segment test first rejects on the four compass pixels (any 9-arc contains two adjacent
//! ones), then checks the 9-run on 16-bit brightness masks; the score is computed for corners
//! only. Everything is integer arithmetic.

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
/// 9-arc all `> t` or all `< −t`; −1 when there is none even at `t = 0`... clamped to 0..=254.
#[inline]
fn score_from_diffs(d: &[i16; 16]) -> u8 {
    let mut best: i16 = 0;
    for k in 0..16 {
        let (mut bright, mut dark) = (i16::MAX, i16::MAX);
        for j in 0..ARC {
            let v = d[(k + j) & 15];
            bright = bright.min(v);
            dark = dark.min(-v);
        }
        best = best.max(bright).max(dark);
    }
    (best - 1).clamp(0, 254) as u8
}

/// Scores of row `y` of `img` for `x` in `x0..x1` into `out[..x1 − x0]`: the FAST score where the
/// pixel is a corner at threshold `t` (score ≥ `t`), else 0.
///
/// Precondition (the caller's): `FAST_RADIUS ≤ y < height − FAST_RADIUS`,
/// `FAST_RADIUS ≤ x0 ≤ x1 ≤ width − FAST_RADIUS`, `out.len() ≥ x1 − x0`, `t ≥ 1`.
pub fn score_row(img: &ImageView<'_>, y: usize, x0: usize, x1: usize, t: u8, out: &mut [u8]) {
    let rows: [&[u8]; 7] = core::array::from_fn(|k| img.row(y + k - FAST_RADIUS));
    let t16 = i16::from(t);
    let centre = rows[3];
    for (x, o) in (x0..x1).zip(out.iter_mut()) {
        let c = i16::from(centre[x]);
        let at = |dx: i8, dy: i8| {
            i16::from(rows[(3 + dy) as usize][(x as isize + dx as isize) as usize])
        };
        // Compass pixels: top, right, bottom, left.
        let (n, e, s, w) = (at(0, -3), at(3, 0), at(0, 3), at(-3, 0));
        let hi = c + t16;
        let lo = c - t16;
        let b = [n > hi, e > hi, s > hi, w > hi];
        let k = [n < lo, e < lo, s < lo, w < lo];
        // Two adjacent compass pixels on one side: (n∧e) ∨ (e∧s) ∨ (s∧w) ∨ (w∧n).
        let adj = |m: [bool; 4]| (m[0] || m[2]) && (m[1] || m[3]);
        if !adj(b) && !adj(k) {
            *o = 0;
            continue;
        }
        let mut d = [0i16; 16];
        let (mut bm, mut km) = (0u32, 0u32);
        for (i, &(dx, dy)) in CIRCLE.iter().enumerate() {
            let v = at(dx, dy) - c;
            d[i] = v;
            bm |= u32::from(v > t16) << i;
            km |= u32::from(v < -t16) << i;
        }
        *o = if has_arc(bm) || has_arc(km) {
            score_from_diffs(&d)
        } else {
            0
        };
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
