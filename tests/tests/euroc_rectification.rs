//! After rectification, stereo matches of EuRoC lie on the same row (issue 3: median |dy| <
//! 0.5 px). Matches come from a small independent matcher (Shi–Tomasi corners in the left image,
//! ZNCC over a 2-D window in the right image, sub-pixel row by a parabola fit), not from the
//! core's ORB, so the check does not depend on the code it feeds.

use image::GrayImage;

#[path = "support/matcher.rs"]
mod matcher;
use ivslam_host::dataset::{self, StereoSequence};
use matcher::{best_match, corners, median_abs};

/// Rows searched above and below the corner's row.
const ROW_SEARCH: i32 = 6;
/// Disparities searched, px (EuRoC V1: f·b ≈ 48 px·m, scenes beyond 0.7 m).
const MAX_DISPARITY: i32 = 70;
/// Minimum corner score (Shi–Tomasi, squared grey-level gradients).
const CORNER_MIN_SCORE: f64 = 2000.0;
/// Minimum ZNCC of an accepted match.
const MIN_ZNCC: f64 = 0.9;

/// Row offsets (right − left, sub-pixel) of the accepted matches.
fn row_offsets(l: &GrayImage, r: &GrayImage) -> Vec<f64> {
    let mut dys = Vec::new();
    for (x, y) in corners(l, CORNER_MIN_SCORE) {
        if x < MAX_DISPARITY + 10 {
            continue;
        }
        let Some((s, _, yr)) = best_match(
            l,
            r,
            x,
            y,
            x - MAX_DISPARITY..=x + 1,
            y - ROW_SEARCH..=y + ROW_SEARCH,
        ) else {
            continue;
        };
        if s >= MIN_ZNCC {
            dys.push(yr - y as f64);
        }
    }
    dys
}

#[test]
fn rectified_euroc_matches_share_rows() {
    let Some(dir) = ivslam_tests::dataset("euroc_v101_micro") else {
        return;
    };
    let seq = dataset::euroc::EurocSequence::open(&dir, None).unwrap();
    let mut rect = Vec::new();
    let mut raw = Vec::new();
    for i in [0, 47, 94] {
        let f = seq.frame(i).unwrap();
        rect.extend(row_offsets(&f.left, &f.right));
        let (l, r) = seq.raw_frame(i).unwrap();
        raw.extend(row_offsets(&l, &r));
    }
    let (m_rect, m_raw) = (median_abs(&rect), median_abs(&raw));
    eprintln!(
        "EuRoC stereo matches: rectified median |dy| = {m_rect:.3} px ({} matches); raw = {m_raw:.3} px ({} matches)",
        rect.len(),
        raw.len()
    );
    assert!(
        rect.len() >= 100,
        "too few matches ({}) to judge",
        rect.len()
    );
    assert!(m_rect < 0.5, "rectified median |dy| = {m_rect} px");
    // The check can tell: raw images violate it.
    assert!(m_raw > 2.0 * m_rect, "raw {m_raw} vs rectified {m_rect}");
}
