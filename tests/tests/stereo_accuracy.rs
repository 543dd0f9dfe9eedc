//! Stereo matching accuracy on real rectified pairs, with thresholds a margin below the figures
//! measured when the matcher was written (BENCHMARKS.md, `## ORB frontend`):
//! * Middlebury Motorcycle (quarter size) against its dense ground-truth disparity: fraction of
//!   matches within 1 px and the median absolute error;
//! * KITTI: matches are consistent with rectification (descriptor matches found without any row
//!   constraint lie on the same row) and depths are those of the disparities.

use ivslam_core::camera::StereoCamera;
use ivslam_core::matcher::best_two;
use ivslam_core::orb::Config;
use ivslam_core::stereo::{self, StereoMatch};
use ivslam_host::frontend::{load_gray, Extractor, StereoBuffers};
use ivslam_tests::dataset;
use std::path::Path;

/// Little-endian PFM (one channel, bottom-to-top rows) as top-to-bottom `f32`s.
fn read_pfm(path: &Path) -> (Vec<f32>, usize, usize) {
    let bytes = std::fs::read(path).unwrap();
    let mut fields = Vec::new();
    let mut pos = 0;
    while fields.len() < 4 {
        let start = pos;
        while !bytes[pos].is_ascii_whitespace() {
            pos += 1;
        }
        fields.push(String::from_utf8_lossy(&bytes[start..pos]).into_owned());
        pos += 1;
    }
    assert_eq!(fields[0], "Pf");
    let (w, h): (usize, usize) = (fields[1].parse().unwrap(), fields[2].parse().unwrap());
    let scale: f32 = fields[3].parse().unwrap();
    assert!(scale < 0.0, "big-endian PFM not supported");
    let data = &bytes[pos..];
    let mut out = vec![0f32; w * h];
    for y in 0..h {
        for x in 0..w {
            let i = ((h - 1 - y) * w + x) * 4;
            out[y * w + x] = f32::from_le_bytes([data[i], data[i + 1], data[i + 2], data[i + 3]]);
        }
    }
    (out, w, h)
}

struct Run {
    left: Box<Extractor>,
    right: Box<Extractor>,
    sb: Box<StereoBuffers>,
    stats: stereo::Stats,
}

fn run(l: &Path, r: &Path, n: usize, cam: &StereoCamera<f32>) -> Run {
    let (li, ri) = (load_gray(l).unwrap(), load_gray(r).unwrap());
    let mut left = Extractor::boxed();
    let mut right = Extractor::boxed();
    left.run(&li, None, &Config::new(n)).unwrap();
    right.run(&ri, None, &Config::new(n)).unwrap();
    let mut sb = StereoBuffers::boxed();
    let stats = stereo::match_into(
        &left.pyramid,
        &right.pyramid,
        &left.features,
        &right.features,
        cam,
        &mut sb.scratch,
        &mut sb.matches,
    )
    .unwrap();
    Run {
        left,
        right,
        sb,
        stats,
    }
}

#[test]
fn middlebury_disparities_match_ground_truth() {
    let Some(dir) = dataset("middlebury_motorcycle") else {
        return;
    };
    let (gt, w, _h) = read_pfm(&dir.join("disp0.pfm"));
    let cam = StereoCamera::new(994.978, 994.978, 311.193, 254.877, 0.193001).unwrap();
    let r = run(
        &dir.join("motorcycle_left.png"),
        &dir.join("motorcycle_right.png"),
        1000,
        &cam,
    );
    let mut errors = Vec::new();
    for (k, m) in r
        .left
        .features
        .keypoints()
        .iter()
        .zip(r.sb.matches.as_slice())
    {
        if !m.is_matched() {
            continue;
        }
        let (x, y) = (k.x.round() as usize, k.y.round() as usize);
        let d = gt[y * w + x];
        if d.is_finite() {
            errors.push(((k.x - m.u_r) - d).abs());
        }
    }
    errors.sort_by(f32::total_cmp);
    let n = errors.len();
    let within1 = errors.iter().filter(|&&e| e <= 1.0).count() as f32 / n as f32;
    let median = errors[n / 2];
    eprintln!(
        "middlebury: {} matched, {n} with ground truth, {:.3} within 1 px, median error {median:.3} px ({:?})",
        r.stats.matched, within1, r.stats
    );
    assert!(n >= 300, "only {n} matches with ground truth");
    assert!(within1 >= 0.72, "within 1 px: {within1:.3}");
    assert!(median <= 0.6, "median error {median:.3} px");
}

#[test]
fn kitti_matches_are_row_consistent() {
    let Some(dir) = dataset("kitti_seq1") else {
        return;
    };
    // P0/P1 of calib.txt: fx 707.0912, baseline 379.8145 / 707.0912 m.
    let fx = 707.0912f32;
    let cam = StereoCamera::new(fx, fx, 601.8873, 183.1104, 379.8145 / 707.0912).unwrap();
    let mut checked = 0;
    for frame in ["000000", "000025", "000050"] {
        let l = dir.join("image_l").join(format!("{frame}.png"));
        let r = dir.join("image_r").join(format!("{frame}.png"));
        let run = run(&l, &r, 2000, &cam);
        let lf = &run.left.features;
        let rf = &run.right.features;
        // Stereo matches: disparities in [0, fx], depth = bf / disparity.
        let matched: Vec<(usize, &StereoMatch)> = run
            .sb
            .matches
            .as_slice()
            .iter()
            .enumerate()
            .filter(|(_, m)| m.is_matched())
            .collect();
        assert!(matched.len() >= 700, "{frame}: {:?}", run.stats);
        for &(i, m) in &matched {
            let disp = lf.keypoints()[i].x - m.u_r;
            assert!(disp > 0.0 && disp <= fx, "{frame}: disparity {disp}");
            assert!((m.depth_m * disp - cam.bf()).abs() < 1e-3 * cam.bf());
        }
        // Row consistency: unconstrained descriptor matches (ratio 0.7, Hamming < 50) between
        // the rectified images lie on the same row.
        let (mut same_row, mut total) = (0, 0);
        for (kl, dl) in lf.keypoints().iter().zip(lf.descriptors()) {
            let Some(b) = best_two(dl, rf.descriptors().iter().enumerate()) else {
                continue;
            };
            if b.best >= 50 || !b.passes_ratio(0.7) {
                continue;
            }
            total += 1;
            let kr = rf.keypoints()[b.index];
            if (kr.y - kl.y).abs() <= 2.0 * 1.2f32.powi(i32::from(kl.level)) {
                same_row += 1;
            }
        }
        let frac = same_row as f32 / total as f32;
        eprintln!(
            "kitti {frame}: {} stereo matches ({:?}); {same_row}/{total} = {frac:.3} unconstrained matches on the same row",
            matched.len(),
            run.stats
        );
        assert!(total >= 300 && frac >= 0.95, "{frame}: {same_row}/{total}");
        checked += 1;
    }
    assert_eq!(checked, 3);
}
