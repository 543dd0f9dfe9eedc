//! ORB quality on real data, with thresholds (set a margin below the figures measured when
//! the extractor was written; BENCHMARKS.md has the full table beside OpenCV's):
//! repeatability and matching score under the Oxford ground-truth homographies.
//!
//! Definitions (the same as host/benches/orb_vs_opencv.py): a keypoint of image 1 is visible when
//! its projection by H lands inside image N (and vice versa); repeatability = one-to-one pairs
//! within EPS_PX / min(visible counts); matching score = mutual-nearest Hamming matches whose
//! projection error is below EPS_PX / the same denominator.

use ivslam_core::matcher::hamming;
use ivslam_core::orb::{CellBudget, Config};
use ivslam_host::frontend::{load_gray, Extractor};
use ivslam_tests::dataset;
use std::path::Path;

const EPS_PX: f64 = 3.0;
const NFEATURES: usize = 1000;

type Feat = (Vec<(f64, f64)>, Vec<[u8; 32]>, (usize, usize));

fn extract(ex: &mut Extractor, path: &Path) -> Feat {
    extract_with(ex, path, &Config::new(NFEATURES))
}

fn extract_with(ex: &mut Extractor, path: &Path, cfg: &Config) -> Feat {
    let img = load_gray(path).unwrap();
    ex.run(&img, None, cfg).unwrap();
    let xy = ex
        .features
        .keypoints()
        .iter()
        .map(|k| (f64::from(k.x), f64::from(k.y)))
        .collect();
    (
        xy,
        ex.features.descriptors().to_vec(),
        (img.width, img.height),
    )
}

fn homography(path: &Path) -> [[f64; 3]; 3] {
    let text = std::fs::read_to_string(path).unwrap();
    let v: Vec<f64> = text
        .split_whitespace()
        .map(|t| t.parse().unwrap())
        .collect();
    assert_eq!(v.len(), 9, "{}", path.display());
    [[v[0], v[1], v[2]], [v[3], v[4], v[5]], [v[6], v[7], v[8]]]
}

fn apply(h: &[[f64; 3]; 3], (x, y): (f64, f64)) -> (f64, f64) {
    let w = h[2][0] * x + h[2][1] * y + h[2][2];
    (
        (h[0][0] * x + h[0][1] * y + h[0][2]) / w,
        (h[1][0] * x + h[1][1] * y + h[1][2]) / w,
    )
}

fn inverse(m: &[[f64; 3]; 3]) -> [[f64; 3]; 3] {
    let c =
        |r0: usize, c0: usize, r1: usize, c1: usize| m[r0][c0] * m[r1][c1] - m[r0][c1] * m[r1][c0];
    let det = m[0][0] * c(1, 1, 2, 2) - m[0][1] * c(1, 0, 2, 2) + m[0][2] * c(1, 0, 2, 1);
    let a = [
        [c(1, 1, 2, 2), -c(0, 1, 2, 2), c(0, 1, 1, 2)],
        [-c(1, 0, 2, 2), c(0, 0, 2, 2), -c(0, 0, 1, 2)],
        [c(1, 0, 2, 1), -c(0, 0, 2, 1), c(0, 0, 1, 1)],
    ];
    a.map(|r| r.map(|v| v / det))
}

fn inside((x, y): (f64, f64), (w, h): (usize, usize)) -> bool {
    x >= 0.0 && y >= 0.0 && x <= (w - 1) as f64 && y <= (h - 1) as f64
}

fn dist(a: (f64, f64), b: (f64, f64)) -> f64 {
    ((a.0 - b.0).powi(2) + (a.1 - b.1).powi(2)).sqrt()
}

/// (repeatability, matching score).
fn evaluate(a: &Feat, b: &Feat, h: &[[f64; 3]; 3]) -> (f64, f64) {
    let hinv = inverse(h);
    let pa: Vec<_> = a.0.iter().map(|&p| apply(h, p)).collect();
    let va: Vec<bool> = pa.iter().map(|&p| inside(p, b.2)).collect();
    let vb: Vec<bool> = b.0.iter().map(|&p| inside(apply(&hinv, p), a.2)).collect();
    let denom = va
        .iter()
        .filter(|&&v| v)
        .count()
        .min(vb.iter().filter(|&&v| v).count())
        .max(1) as f64;
    // Repeatability: greedy one-to-one by distance.
    let mut pairs = Vec::new();
    for (i, &p) in pa.iter().enumerate().filter(|(i, _)| va[*i]) {
        for (j, &q) in b.0.iter().enumerate().filter(|(j, _)| vb[*j]) {
            let d = dist(p, q);
            if d < EPS_PX {
                pairs.push((d, i, j));
            }
        }
    }
    pairs.sort_by(|x, y| x.0.total_cmp(&y.0).then(x.1.cmp(&y.1)).then(x.2.cmp(&y.2)));
    let (mut ua, mut ub) = (vec![false; pa.len()], vec![false; b.0.len()]);
    let mut rep = 0;
    for &(_, i, j) in &pairs {
        if !ua[i] && !ub[j] {
            ua[i] = true;
            ub[j] = true;
            rep += 1;
        }
    }
    // Matching score: mutual nearest neighbours (first index on ties, as numpy's argmin).
    let nn = |q: &[u8; 32], set: &[[u8; 32]]| {
        (0..set.len())
            .min_by_key(|&j| (hamming(q, &set[j]), j))
            .unwrap()
    };
    let mut good = 0;
    for (i, da) in a.1.iter().enumerate() {
        let j = nn(da, &b.1);
        if nn(&b.1[j], &a.1) == i && va[i] && dist(pa[i], b.0[j]) < EPS_PX {
            good += 1;
        }
    }
    (rep as f64 / denom, good as f64 / denom)
}

fn check(set: &str, k: usize, min_rep: f64, min_ms: f64) {
    let Some(root) = dataset("oxford_affine") else {
        return;
    };
    let dir = root.join(set);
    let mut ex = Extractor::boxed();
    let a = extract(&mut ex, &dir.join("img1.png"));
    let b = extract(&mut ex, &dir.join(format!("img{k}.png")));
    assert_eq!(a.0.len(), NFEATURES);
    let (rep, ms) = evaluate(&a, &b, &homography(&dir.join(format!("H1to{k}p"))));
    eprintln!("{set} 1->{k}: repeatability {rep:.3}, matching score {ms:.3}");
    assert!(
        rep >= min_rep,
        "{set} 1->{k}: repeatability {rep:.3} < {min_rep}"
    );
    assert!(
        ms >= min_ms,
        "{set} 1->{k}: matching score {ms:.3} < {min_ms}"
    );
}

#[test]
fn graf_viewpoint_1_to_2() {
    check("graf", 2, 0.55, 0.33);
}

#[test]
fn bikes_blur_1_to_2() {
    check("bikes", 2, 0.55, 0.40);
}

#[test]
fn leuven_light_1_to_4() {
    check("leuven", 4, 0.47, 0.33);
}

/// OpenCV's mean matching score over the ten pairs below (ORB, 1000 features, scaleFactor 1.2,
/// nlevels 8, fastThreshold 20; OpenCV 5.1.0), as `host/benches/orb_vs_opencv.py` measures it
/// with the same definitions. The bench prints both sides in one run; this is its figure.
const OPENCV_MEAN_MS: f64 = 0.3648;

/// Mean (repeatability, matching score) over graf, boat, bikes, leuven and wall, pairs 1→2
/// and 1→4 (the bench's table), with `cfg`.
fn mean_over_sets(cfg: &Config) -> Option<(f64, f64)> {
    let root = dataset("oxford_affine")?;
    let mut ex = Extractor::boxed();
    let (mut rep, mut ms) = (0.0, 0.0);
    for set in ["graf", "boat", "bikes", "leuven", "wall"] {
        let dir = root.join(set);
        let a = extract_with(&mut ex, &dir.join("img1.png"), cfg);
        for k in [2, 4] {
            let b = extract_with(&mut ex, &dir.join(format!("img{k}.png")), cfg);
            let (r, m) = evaluate(&a, &b, &homography(&dir.join(format!("H1to{k}p"))));
            rep += r / 10.0;
            ms += m / 10.0;
        }
    }
    eprintln!(
        "{cfg:?}: mean repeatability {rep:.4}, matching score {ms:.4} ({:.3} of OpenCV's)",
        ms / OPENCV_MEAN_MS
    );
    Some((rep, ms))
}

/// ORB-SLAM2's grid (30 px cells, equal shares: what tracking uses): measured 0.540 / 0.335
/// (0.917 of OpenCV's matching score).
#[test]
fn default_grid_mean_over_all_pairs() {
    let Some((rep, ms)) = mean_over_sets(&Config::new(NFEATURES)) else {
        return;
    };
    assert!(rep >= 0.53 && ms >= 0.33, "{rep:.4} / {ms:.4}");
}

/// The grid kept, at or above OpenCV's matching score: 30 px cells whose shares follow the
/// corner mass they found (at least one each), twice the level's budget selected; measured
/// 0.594 / 0.375 (1.028 of OpenCV's).
#[test]
fn mass_budget_grid_matches_opencv() {
    let cfg = Config {
        cell_budget: CellBudget::Mass,
        share_scale: 2,
        ..Config::new(NFEATURES)
    };
    let Some((_, ms)) = mean_over_sets(&cfg) else {
        return;
    };
    assert!(ms >= OPENCV_MEAN_MS, "{ms:.4} < OpenCV's {OPENCV_MEAN_MS}");
}

/// The plain equal-share grid on 8 px cells, at or above OpenCV's matching score: measured
/// 0.595 / 0.374 (1.026 of OpenCV's).
#[test]
fn fine_grid_matches_opencv() {
    let cfg = Config {
        cell_px: 8,
        ..Config::new(NFEATURES)
    };
    let Some((_, ms)) = mean_over_sets(&cfg) else {
        return;
    };
    assert!(ms >= OPENCV_MEAN_MS, "{ms:.4} < OpenCV's {OPENCV_MEAN_MS}");
}
