//! Descriptor matching helpers shared by stereo matching and tracking (ORB-SLAM2's
//! `ORBmatcher` conventions): Hamming distance, best/second-best search with the ratio test, and
//! the rotation-consistency histogram.
//!
//! Deterministic: ties keep the lowest candidate index; the histogram's dominant bins are ranked
//! by (count ↓, bin ↑). No allocation; the histogram is [`HISTO_LENGTH`] counters.

use crate::orb::Descriptor;

/// Strict Hamming threshold (ORB-SLAM2's `TH_HIGH`).
pub const TH_HIGH: u32 = 100;
/// Tight Hamming threshold (ORB-SLAM2's `TH_LOW`).
pub const TH_LOW: u32 = 50;
/// Bins of the rotation histogram (ORB-SLAM2's `HISTO_LENGTH`), 12° each.
pub const HISTO_LENGTH: usize = 30;
/// A secondary histogram peak survives if it holds at least this fraction of the first
/// (ORB-SLAM2's `ComputeThreeMaxima`).
pub const SECONDARY_PEAK_FRACTION: f32 = 0.1;

/// Bits that differ between two descriptors (0..=256).
#[inline]
pub fn hamming(a: &Descriptor, b: &Descriptor) -> u32 {
    let mut d = 0;
    for (x, y) in a.chunks_exact(8).zip(b.chunks_exact(8)) {
        let mut xa = [0u8; 8];
        let mut ya = [0u8; 8];
        xa.copy_from_slice(x);
        ya.copy_from_slice(y);
        d += (u64::from_le_bytes(xa) ^ u64::from_le_bytes(ya)).count_ones();
    }
    d
}

/// The best and second-best candidate of a search.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct BestTwo {
    /// Index (as given by the candidate iterator) of the best.
    pub index: usize,
    /// Its distance.
    pub best: u32,
    /// The second-best distance (`u32::MAX` with a single candidate).
    pub second: u32,
}

impl BestTwo {
    /// Lowe's ratio test: `best < ratio · second` (always true with a single candidate).
    pub fn passes_ratio(&self, ratio: f32) -> bool {
        self.second == u32::MAX || (self.best as f32) < ratio * self.second as f32
    }
}

/// The best two of `candidates` (index, descriptor) by Hamming distance to `query`; `None` when
/// there are none. Ties keep the earlier candidate.
pub fn best_two<'a, I>(query: &Descriptor, candidates: I) -> Option<BestTwo>
where
    I: IntoIterator<Item = (usize, &'a Descriptor)>,
{
    let mut out: Option<BestTwo> = None;
    for (i, d) in candidates {
        let h = hamming(query, d);
        match &mut out {
            None => {
                out = Some(BestTwo {
                    index: i,
                    best: h,
                    second: u32::MAX,
                })
            }
            Some(b) => {
                if h < b.best {
                    b.second = b.best;
                    b.best = h;
                    b.index = i;
                } else if h < b.second {
                    b.second = h;
                }
            }
        }
    }
    out
}

/// Histogram of keypoint rotation differences between matched pairs (ORB-SLAM2's rotation
/// consistency check): matches outside the three dominant bins are usually wrong.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct RotationHistogram {
    counts: [u32; HISTO_LENGTH],
}

/// The bin of the rotation `angle_a − angle_b` (degrees, wrapped to `[0, 360)`).
///
/// ORB-SLAM2 computes `round(rot · 1/HISTO_LENGTH)`, which uses only 13 of its 30 bins; we use
/// 12° bins, `floor(rot · HISTO_LENGTH / 360)`, as the histogram intends.
pub fn rotation_bin(angle_a_deg: f32, angle_b_deg: f32) -> usize {
    let mut rot = angle_a_deg - angle_b_deg;
    if !rot.is_finite() {
        return 0;
    }
    rot -= 360.0 * crate::math::floor(rot / 360.0);
    let b = crate::math::floor(rot * (HISTO_LENGTH as f32 / 360.0));
    (b.max(0.0) as usize).min(HISTO_LENGTH - 1)
}

impl RotationHistogram {
    /// An empty histogram.
    pub const fn new() -> Self {
        Self {
            counts: [0; HISTO_LENGTH],
        }
    }
    /// Counts one match; returns its bin.
    pub fn add(&mut self, angle_a_deg: f32, angle_b_deg: f32) -> usize {
        let b = rotation_bin(angle_a_deg, angle_b_deg);
        self.counts[b] += 1;
        b
    }
    /// Count of bin `b`.
    pub fn count(&self, b: usize) -> u32 {
        self.counts.get(b).copied().unwrap_or(0)
    }
    /// The up to three dominant bins (count ↓, bin ↑); the second and third only when they hold
    /// at least [`SECONDARY_PEAK_FRACTION`] of the first. Empty histogram: none.
    pub fn dominant(&self) -> [Option<usize>; 3] {
        let mut top: [Option<usize>; 3] = [None; 3];
        for b in 0..HISTO_LENGTH {
            let c = self.counts[b];
            if c == 0 {
                continue;
            }
            // Insert b into the ranked top 3.
            let mut cand = Some(b);
            for slot in top.iter_mut() {
                match (*slot, cand) {
                    (None, _) => {
                        *slot = cand;
                        cand = None;
                    }
                    (Some(s), Some(x)) if self.counts[x] > self.counts[s] => {
                        *slot = Some(x);
                        cand = Some(s);
                    }
                    _ => {}
                }
            }
        }
        if let Some(first) = top[0] {
            let min = SECONDARY_PEAK_FRACTION * self.counts[first] as f32;
            for slot in top.iter_mut().skip(1) {
                if let Some(s) = *slot {
                    if (self.counts[s] as f32) < min {
                        *slot = None;
                    }
                }
            }
            // ORB-SLAM2 drops the third with the second.
            if top[1].is_none() {
                top[2] = None;
            }
        }
        top
    }
    /// Whether a match in bin `b` is rotation-consistent (in a dominant bin).
    pub fn is_consistent(&self, b: usize) -> bool {
        self.dominant().contains(&Some(b))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn hamming_counts_bits() {
        let a = [0u8; 32];
        let mut b = [0u8; 32];
        assert_eq!(hamming(&a, &b), 0);
        b[0] = 0b1011;
        b[31] = 0x80;
        assert_eq!(hamming(&a, &b), 4);
        assert_eq!(hamming(&[0xff; 32], &a), 256);
    }

    #[test]
    fn best_two_and_ratio() {
        let q = [0u8; 32];
        let mut c = [[0u8; 32]; 4];
        c[0][0] = 0xff; // 8
        c[1][0] = 0x03; // 2
        c[2][0] = 0x0f; // 4
        c[3][0] = 0x03; // 2 (tie: the earlier wins)
        let b = best_two(&q, c.iter().enumerate()).unwrap();
        assert_eq!(
            b,
            BestTwo {
                index: 1,
                best: 2,
                second: 2
            }
        );
        assert!(!b.passes_ratio(0.9));
        let b = best_two(&q, c[..3].iter().enumerate()).unwrap();
        assert_eq!((b.best, b.second), (2, 4));
        assert!(b.passes_ratio(0.6));
        assert!(best_two(&q, core::iter::empty()).is_none());
    }

    #[test]
    fn rotation_histogram_peaks() {
        assert_eq!(rotation_bin(10.0, 350.0), 1); // +20°
        assert_eq!(rotation_bin(350.0, 10.0), 28); // −20° = 340°
        assert_eq!(rotation_bin(0.0, 0.0), 0);
        assert_eq!(rotation_bin(f32::NAN, 0.0), 0);
        let mut h = RotationHistogram::new();
        assert_eq!(h.dominant(), [None; 3]);
        for _ in 0..50 {
            h.add(30.0, 0.0); // bin 2
        }
        for _ in 0..10 {
            h.add(100.0, 0.0); // bin 8
        }
        for _ in 0..4 {
            h.add(200.0, 0.0); // bin 16: below 10 % of 50
        }
        assert_eq!(h.dominant(), [Some(2), Some(8), None]);
        assert!(h.is_consistent(2) && h.is_consistent(8) && !h.is_consistent(16));
    }
}
