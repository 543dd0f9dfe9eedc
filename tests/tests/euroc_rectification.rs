//! After rectification, stereo matches of EuRoC lie on the same row (issue 3: median |dy| <
//! 0.5 px). Matches come from a small independent matcher (Shi–Tomasi corners in the left image,
//! ZNCC over a 2-D window in the right image, sub-pixel row by a parabola fit), not from the
//! core's ORB, so the check does not depend on the code it feeds.

use image::GrayImage;
use ivslam_host::dataset::{self, StereoSequence};

/// Half size of the ZNCC patch (11×11).
const PATCH_R: i32 = 5;
/// Rows searched above and below the corner's row.
const ROW_SEARCH: i32 = 6;
/// Disparities searched, px (EuRoC V1: f·b ≈ 48 px·m, scenes beyond 0.7 m).
const MAX_DISPARITY: i32 = 70;
/// Minimum ZNCC of an accepted match.
const MIN_ZNCC: f64 = 0.9;
/// Corners kept per image.
const MAX_CORNERS: usize = 300;

fn px(img: &GrayImage, x: i32, y: i32) -> f64 {
    img.get_pixel(x as u32, y as u32)[0] as f64
}

/// Shi–Tomasi corners (min eigenvalue of the 5×5 structure tensor), 9×9 non-max suppression.
fn corners(img: &GrayImage) -> Vec<(i32, i32)> {
    let (w, h) = (img.width() as i32, img.height() as i32);
    let m = PATCH_R + ROW_SEARCH + 2;
    let mut score = vec![0f64; (w * h) as usize];
    for y in m..h - m {
        for x in m..w - m {
            let (mut a, mut b, mut c) = (0.0, 0.0, 0.0);
            for dy in -2..=2 {
                for dx in -2..=2 {
                    let gx = px(img, x + dx + 1, y + dy) - px(img, x + dx - 1, y + dy);
                    let gy = px(img, x + dx, y + dy + 1) - px(img, x + dx, y + dy - 1);
                    a += gx * gx;
                    b += gx * gy;
                    c += gy * gy;
                }
            }
            let tr = a + c;
            let det = a * c - b * b;
            score[(y * w + x) as usize] = tr / 2.0 - ((tr * tr / 4.0 - det).max(0.0)).sqrt();
        }
    }
    let mut out = Vec::new();
    for y in m..h - m {
        for x in m + MAX_DISPARITY..w - m {
            let s = score[(y * w + x) as usize];
            if s < 2000.0 {
                continue;
            }
            let mut is_max = true;
            'n: for dy in -4..=4 {
                for dx in -4..=4 {
                    let o = score[((y + dy) * w + x + dx) as usize];
                    if o > s || (o == s && (dy, dx) < (0, 0)) {
                        is_max = false;
                        break 'n;
                    }
                }
            }
            if is_max {
                out.push((s, x, y));
            }
        }
    }
    out.sort_by(|a, b| b.0.total_cmp(&a.0).then((a.1, a.2).cmp(&(b.1, b.2))));
    out.into_iter()
        .take(MAX_CORNERS)
        .map(|(_, x, y)| (x, y))
        .collect()
}

fn zncc(l: &GrayImage, r: &GrayImage, xl: i32, yl: i32, xr: i32, yr: i32) -> f64 {
    let n = ((2 * PATCH_R + 1) * (2 * PATCH_R + 1)) as f64;
    let (mut sl, mut sr, mut sll, mut srr, mut slr) = (0.0, 0.0, 0.0, 0.0, 0.0);
    for dy in -PATCH_R..=PATCH_R {
        for dx in -PATCH_R..=PATCH_R {
            let a = px(l, xl + dx, yl + dy);
            let b = px(r, xr + dx, yr + dy);
            sl += a;
            sr += b;
            sll += a * a;
            srr += b * b;
            slr += a * b;
        }
    }
    let cov = slr - sl * sr / n;
    let vl = sll - sl * sl / n;
    let vr = srr - sr * sr / n;
    if vl <= 1e-9 || vr <= 1e-9 {
        return -1.0;
    }
    cov / (vl * vr).sqrt()
}

/// Row offsets (right − left, sub-pixel) of the accepted matches.
fn row_offsets(l: &GrayImage, r: &GrayImage) -> Vec<f64> {
    let mut dys = Vec::new();
    for (x, y) in corners(l) {
        let mut best = (-2.0, 0, 0);
        for yr in y - ROW_SEARCH..=y + ROW_SEARCH {
            for d in 0..=MAX_DISPARITY {
                let s = zncc(l, r, x, y, x - d, yr);
                if s > best.0 {
                    best = (s, x - d, yr);
                }
            }
        }
        let (s, xr, yr) = best;
        if s < MIN_ZNCC || (yr - y).abs() == ROW_SEARCH {
            continue; // weak, or best at the window border (not a true maximum)
        }
        let up = zncc(l, r, x, y, xr, yr - 1);
        let dn = zncc(l, r, x, y, xr, yr + 1);
        let denom = up - 2.0 * s + dn;
        let sub = if denom < 0.0 {
            0.5 * (up - dn) / denom
        } else {
            0.0
        };
        dys.push((yr - y) as f64 + sub.clamp(-0.5, 0.5));
    }
    dys
}

fn median_abs(v: &[f64]) -> f64 {
    let mut a: Vec<f64> = v.iter().map(|x| x.abs()).collect();
    a.sort_by(|x, y| x.total_cmp(y));
    a[a.len() / 2]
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
