//! Stereo matching of ORB features on a rectified pair (ORB-SLAM2's `ComputeStereoMatches`,
//! DESIGN.md §6), giving each left keypoint a right-image column `u_r` and a depth.
//!
//! For each left keypoint: the right keypoints whose row band (±[`BAND_FACTOR`]`·s^level` px of
//! the *right* keypoint's level, in whole rows as ORB-SLAM2 indexes them) contains the left row,
//! whose octave is within ±1 and whose column gives a disparity in `[0, f]` (depth of at least
//! one baseline) are compared by Hamming distance; the best must be below [`MAX_HAMMING`]. Its
//! column is refined by the sum of absolute differences of 11×11 windows (each minus its centre
//! pixel) at the left keypoint's level, sliding ±[`SAD_SEARCH_RADIUS`] px; a best at either end
//! is rejected; a parabola through the best three SADs gives the sub-pixel offset, rejected
//! beyond ±1 px (or when the fit degenerates). The windows sit on the keypoints' pixels at the
//! level ([`crate::pyramid::LevelMap`]), so the disparity is that of the left keypoint's pixel,
//! in level-0 pixels, and `u_r` = the left keypoint's (sub-pixel) column minus it. Finally
//! matches whose SAD is at least
//! [`SAD_MEDIAN_FACTOR`] × the median SAD are dropped.
//!
//! Right keypoints are indexed by a sort on (y, index), so no per-row lists are needed; memory is
//! [`StereoScratch<N>`] (caller-owned). Empty inputs give an all-unmatched output. SADs are exact
//! integers; everything is deterministic.

use crate::camera::StereoCamera;
use crate::matcher::{hamming, TH_HIGH, TH_LOW};
use crate::orb::Features;
use crate::pyramid::{Pyramid, MAX_LEVELS};

/// Best Hamming distance must be below this (ORB-SLAM2: `(TH_HIGH + TH_LOW) / 2` = 75).
pub const MAX_HAMMING: u32 = (TH_HIGH + TH_LOW) / 2;
/// Row band half-height per unit of scale (ORB-SLAM2: `2·scale`).
pub const BAND_FACTOR: f32 = 2.0;
/// SAD window half side, px (11×11).
pub const SAD_HALF_WINDOW: usize = 5;
/// SAD search radius, px (ORB-SLAM2's `L`).
pub const SAD_SEARCH_RADIUS: usize = 5;
/// Matches with SAD ≥ this × median are dropped (ORB-SLAM2: 1.5 · 1.4).
pub const SAD_MEDIAN_FACTOR: f32 = 1.5 * 1.4;
/// Disparity assigned to a match whose refined disparity is ≤ 0 (ORB-SLAM2).
pub const MIN_DISPARITY_PX: f32 = 0.01;

/// The stereo measurement of one left keypoint.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct StereoMatch {
    /// Column in the right image, px (level 0); negative when unmatched.
    pub u_r: f32,
    /// Depth, m; negative when unmatched.
    pub depth_m: f32,
}

impl StereoMatch {
    /// No match.
    pub const NONE: Self = Self {
        u_r: -1.0,
        depth_m: -1.0,
    };
    /// Whether this keypoint has a stereo match.
    pub fn is_matched(&self) -> bool {
        self.depth_m > 0.0
    }
}

/// Per-left-keypoint stereo results (index `i` belongs to left feature `i`).
#[derive(Clone)]
pub struct StereoMatches<const N: usize> {
    matches: [StereoMatch; N],
    len: usize,
}

impl<const N: usize> Default for StereoMatches<N> {
    fn default() -> Self {
        Self::new()
    }
}

impl<const N: usize> StereoMatches<N> {
    /// All unmatched, length 0.
    pub const fn new() -> Self {
        Self {
            matches: [StereoMatch::NONE; N],
            len: 0,
        }
    }
    /// The results, one per left feature.
    pub fn as_slice(&self) -> &[StereoMatch] {
        &self.matches[..self.len]
    }
    /// Number of left features covered.
    pub fn len(&self) -> usize {
        self.len
    }
    /// Whether empty.
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }
    /// Matched count.
    pub fn matched(&self) -> usize {
        self.as_slice().iter().filter(|m| m.is_matched()).count()
    }
    /// Feeds the results to a digest.
    pub fn digest_into(&self, d: &mut crate::digest::Digest) {
        d.u32(self.len as u32);
        for m in self.as_slice() {
            d.f32(m.u_r).f32(m.depth_m);
        }
    }
}

/// Counters of one stereo matching run.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Stats {
    /// Left keypoints with at least one right candidate in their band.
    pub with_candidates: u32,
    /// Of those, with a best Hamming distance below [`MAX_HAMMING`].
    pub descriptor_matches: u32,
    /// Of those, refined by SAD + parabola with a disparity in range.
    pub refined: u32,
    /// Dropped by the median-SAD rule.
    pub median_rejected: u32,
    /// Final matches.
    pub matched: u32,
    /// Median SAD of the refined matches (0 when none).
    pub median_sad: u32,
}

/// Why stereo matching could not run.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum StereoError {
    /// The two pyramids differ in size or level count.
    PyramidMismatch,
}

impl core::fmt::Display for StereoError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            Self::PyramidMismatch => write!(f, "stereo: left and right pyramids differ in size"),
        }
    }
}

impl core::error::Error for StereoError {}

/// Working memory for `N` features per image.
pub struct StereoScratch<const N: usize> {
    order: [u16; N],
    band: [(f32, f32); N],
    dists: [(u32, u16); N],
}

impl<const N: usize> Default for StereoScratch<N> {
    fn default() -> Self {
        Self::new()
    }
}

impl<const N: usize> StereoScratch<N> {
    /// Zeroed scratch (`const fn`). `N` must fit `u16` indices (≤ 65535; larger sets are
    /// matched on their first 65535 features).
    pub const fn new() -> Self {
        Self {
            order: [0; N],
            band: [(0.0, 0.0); N],
            dists: [(0, 0); N],
        }
    }
}

/// Matches `left` against `right` features of a rectified pair into `out` (one entry per left
/// feature).
pub fn match_into<const B: usize, const N: usize>(
    left_pyr: &Pyramid<B>,
    right_pyr: &Pyramid<B>,
    left: &Features<N>,
    right: &Features<N>,
    camera: &StereoCamera<f32>,
    scratch: &mut StereoScratch<N>,
    out: &mut StereoMatches<N>,
) -> Result<Stats, StereoError> {
    out.len = 0;
    let levels = left_pyr.levels();
    if levels != right_pyr.levels() {
        return Err(StereoError::PyramidMismatch);
    }
    for l in 0..levels {
        match (left_pyr.level(l), right_pyr.level(l)) {
            (Some(a), Some(b)) if a.width() == b.width() && a.height() == b.height() => {}
            _ => return Err(StereoError::PyramidMismatch),
        }
    }
    let nl = left.len().min(usize::from(u16::MAX));
    let nr = right.len().min(usize::from(u16::MAX));
    out.len = nl;
    for m in out.matches[..nl].iter_mut() {
        *m = StereoMatch::NONE;
    }
    let mut stats = Stats::default();
    if nl == 0 || nr == 0 || levels == 0 {
        return Ok(stats);
    }
    let scales = *left_pyr.scales();
    let rkp = right.keypoints();
    let rdesc = right.descriptors();
    // Right keypoints sorted by (level, y, index), each level a contiguous segment, so that a
    // left keypoint scans only the levels it may match (its own ± 1) and, within each, only
    // the keypoints whose row band can reach its row.
    let order = &mut scratch.order[..nr];
    for (i, o) in order.iter_mut().enumerate() {
        *o = i as u16;
    }
    order.sort_unstable_by(|&a, &b| {
        let (ka, kb) = (&rkp[usize::from(a)], &rkp[usize::from(b)]);
        ka.level
            .cmp(&kb.level)
            .then(ka.y.total_cmp(&kb.y))
            .then(a.cmp(&b))
    });
    let mut seg = [0usize; MAX_LEVELS + 1];
    for (lv, s) in seg.iter_mut().enumerate() {
        *s = order.partition_point(|&j| usize::from(rkp[usize::from(j)].level) < lv);
    }
    // Row band of every right keypoint, in whole rows: [floor(y − r), ceil(y + r)].
    for (b, k) in scratch.band[..nr].iter_mut().zip(rkp) {
        let r = BAND_FACTOR * scales.scale(usize::from(k.level));
        *b = (crate::math::floor(k.y - r), crate::math::ceil(k.y + r));
    }
    let band = &scratch.band[..nr];
    // The keypoints of level `lv` whose band may hold `row`: y within r + 2 of it (the band
    // check itself is exact; the margin only has to cover the whole-row rounding).
    let window = |lv: usize, row: f32| -> &[u16] {
        let s = &order[seg[lv]..seg[lv + 1]];
        let r = BAND_FACTOR * scales.scale(lv) + 2.0;
        let a = s.partition_point(|&j| rkp[usize::from(j)].y < row - r);
        let b = s.partition_point(|&j| rkp[usize::from(j)].y <= row + r);
        &s[a..b.max(a)]
    };
    let in_band = |j: u16, row: f32| {
        let (lo_row, hi_row) = band[usize::from(j)];
        lo_row <= row && row <= hi_row
    };
    let min_d = 0.0f32;
    let max_d = camera.fx();
    let bf = camera.bf();
    let mut nd = 0usize;
    let w = SAD_HALF_WINDOW as isize;
    let lr = SAD_SEARCH_RADIUS as isize;
    let top = levels.min(MAX_LEVELS);
    for (il, (kl, dl)) in left
        .keypoints()
        .iter()
        .zip(left.descriptors())
        .enumerate()
        .take(nl)
    {
        let row = crate::math::floor(kl.y);
        let (u_l, level_l) = (kl.x, usize::from(kl.level));
        let (min_u, max_u) = (u_l - max_d, u_l - min_d);
        let mut best = (u32::MAX, usize::MAX);
        let mut any = false;
        let near = level_l.saturating_sub(1)..(level_l + 2).min(top);
        for lv in near.clone() {
            for &j in window(lv, row) {
                if !in_band(j, row) {
                    continue;
                }
                any = true;
                let kr = &rkp[usize::from(j)];
                if kr.x < min_u || kr.x > max_u {
                    continue;
                }
                let d = hamming(dl, &rdesc[usize::from(j)]);
                if d < best.0 || (d == best.0 && usize::from(j) < best.1) {
                    best = (d, usize::from(j));
                }
            }
        }
        // "Has candidates" counts a band on any level, matchable or not.
        if !any {
            any = (0..top)
                .filter(|lv| !near.contains(lv))
                .any(|lv| window(lv, row).iter().any(|&j| in_band(j, row)));
        }
        if any {
            stats.with_candidates += 1;
        }
        if best.0 >= MAX_HAMMING {
            continue;
        }
        stats.descriptor_matches += 1;
        // SAD refinement at the left keypoint's level.
        let lvl = usize::from(kl.level);
        let (Some(li), Some(ri)) = (left_pyr.level(lvl), right_pyr.level(lvl)) else {
            continue;
        };
        // The keypoints' pixels at the level (their sub-pixel offsets are below half a pixel).
        let map = left_pyr.level_map(lvl);
        let (xl, yl) = map.to_level(u_l, kl.y);
        let (xr, _) = map.to_level(rkp[best.1].x, rkp[best.1].y);
        let su_l = crate::math::round_to_i32(xl) as isize;
        let sv_l = crate::math::round_to_i32(yl) as isize;
        let su_r0 = crate::math::round_to_i32(xr) as isize;
        let (lw, lh) = (li.width() as isize, li.height() as isize);
        if su_l - w < 0 || su_l + w >= lw || sv_l - w < 0 || sv_l + w >= lh {
            continue;
        }
        if su_r0 - lr - w < 0 || su_r0 + lr + w >= lw {
            continue;
        }
        let sads = sad_scan(
            &li,
            &ri,
            su_l as usize,
            sv_l as usize,
            (su_r0 - lr) as usize,
        );
        let mut dists = [0u32; 2 * SAD_SEARCH_RADIUS + 1];
        let (mut best_sad, mut best_inc) = (u32::MAX, 0isize);
        for (k, inc) in (-lr..=lr).enumerate() {
            let sad = u32::from(sads[k]);
            dists[k] = sad;
            if sad < best_sad {
                best_sad = sad;
                best_inc = inc;
            }
        }
        if best_inc == -lr || best_inc == lr {
            continue;
        }
        let k = (best_inc + lr) as usize;
        let (d1, d2, d3) = (dists[k - 1] as f32, dists[k] as f32, dists[k + 1] as f32);
        let delta = (d1 - d3) / (2.0 * (d1 + d3 - 2.0 * d2));
        if !(-1.0..=1.0).contains(&delta) {
            continue;
        }
        // The SAD window is centred on the left keypoint's pixel, so the disparity is that
        // pixel's, in level-0 pixels; `u_r` carries the left keypoint's sub-pixel offset.
        let (rx, _) = map.ratios();
        let mut disparity = (su_l as f32 - (su_r0 as f32 + best_inc as f32 + delta)) * rx;
        let mut u_r = u_l - disparity;
        if !(disparity >= min_d && disparity < max_d) {
            continue;
        }
        if disparity <= 0.0 {
            disparity = MIN_DISPARITY_PX;
            u_r = u_l - MIN_DISPARITY_PX;
        }
        out.matches[il] = StereoMatch {
            u_r,
            depth_m: bf / disparity,
        };
        scratch.dists[nd] = (best_sad, il as u16);
        nd += 1;
        stats.refined += 1;
    }
    if nd > 0 {
        let dists = &mut scratch.dists[..nd];
        dists.sort_unstable();
        let median = dists[nd / 2].0;
        stats.median_sad = median;
        let th = SAD_MEDIAN_FACTOR * median as f32;
        for &(d, il) in dists.iter().rev() {
            if (d as f32) < th {
                break;
            }
            out.matches[usize::from(il)] = StereoMatch::NONE;
            stats.median_rejected += 1;
        }
    }
    stats.matched = stats.refined - stats.median_rejected;
    Ok(stats)
}

/// Lanes of [`sad_scan`]: the `2·SAD_SEARCH_RADIUS + 1` shifts, padded to a vector width where
/// there are vector units (x86-64, AArch64); exactly the shifts elsewhere (Cortex-M: scalar, so
/// padding lanes would be wasted work).
const SAD_LANES: usize = if crate::VECTOR_UNITS {
    16
} else {
    2 * SAD_SEARCH_RADIUS + 1
};
const _: () = assert!(2 * SAD_SEARCH_RADIUS < SAD_LANES);
const _: () = assert!(2 * SAD_HALF_WINDOW + SAD_LANES <= 2 * SAD_LANES);

/// The SAD of the centre-normalised `(2·SAD_HALF_WINDOW + 1)²` windows at (`u_l`, `v`) of `left`
/// and at (`u_r0 + k`, `v`) of `right`, for every shift `k ≤ 2·SAD_SEARCH_RADIUS` (lane `k`):
/// `Σ |(l − l_c) − (r − r_c)|` over the window, `l_c`, `r_c` the window centres (ORB-SLAM2's
/// normalisation). Lane-wise over the shifts, so it vectorises; each term is ≤ 510 and a window
/// has 121 of them, so `u16` holds the sums exactly. The caller keeps every window inside.
#[cfg_attr(all(target_arch = "x86_64", target_feature = "avx2"), allow(dead_code))]
fn sad_scan_lanes(
    left: &crate::image::ImageView<'_>,
    right: &crate::image::ImageView<'_>,
    u_l: usize,
    v: usize,
    u_r0: usize,
) -> [u16; SAD_LANES] {
    let w = SAD_HALF_WINDOW;
    let nk = 2 * SAD_SEARCH_RADIUS + 1;
    let span = nk - 1 + 2 * w + 1;
    let cl = i16::from(left.get(u_l, v));
    let mut cr = [0i16; SAD_LANES];
    for (k, c) in cr.iter_mut().enumerate().take(nk) {
        *c = i16::from(right.get(u_r0 + k, v));
    }
    let mut sad = [0u16; SAD_LANES];
    for y in v - w..=v + w {
        let mut lseg = [0u8; 2 * SAD_HALF_WINDOW + 1];
        if let Some(src) = left.row(y).get(u_l - w..=u_l + w) {
            lseg.copy_from_slice(src);
        }
        // The right row under every shifted window, zero-padded so that all lanes can read.
        let mut rbuf = [0u8; 2 * SAD_LANES];
        if let Some(src) = right.row(y).get(u_r0 - w..u_r0 - w + span) {
            rbuf[..span].copy_from_slice(src);
        }
        for (i, &a) in lseg.iter().enumerate() {
            let la = i16::from(a) - cl;
            let r = rbuf
                .get(i..)
                .and_then(|s| s.first_chunk::<SAD_LANES>())
                .unwrap_or(&[0; SAD_LANES]);
            for k in 0..SAD_LANES {
                let d = la + cr[k] - i16::from(r[k]);
                sad[k] = sad[k].wrapping_add(d.unsigned_abs());
            }
        }
    }
    sad
}

#[cfg(all(target_arch = "x86_64", target_feature = "avx2"))]
mod avx2;
#[cfg(all(target_arch = "x86_64", target_feature = "avx2"))]
use avx2::sad_scan;
#[cfg(not(all(target_arch = "x86_64", target_feature = "avx2")))]
use sad_scan_lanes as sad_scan;

#[cfg(test)]
mod tests;
