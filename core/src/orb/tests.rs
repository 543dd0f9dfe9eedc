use super::*;
use crate::pyramid::{pyramid_bytes, Pyramid};
use std::boxed::Box;
use std::vec;
use std::vec::Vec;

const W: usize = 320;
const H: usize = 240;
type Pyr = Pyramid<{ pyramid_bytes(W, H, 8, 1.2) }>;
type Scratch = OrbScratch<{ W * H }, W, 4096>;

fn pattern(w: usize, h: usize, seed: u64) -> Vec<u8> {
    let mut px = vec![0u8; w * h];
    crate::workload::test_pattern(&mut px, w, h, seed);
    px
}

fn extract(
    px: &[u8],
    w: usize,
    h: usize,
    n: usize,
    cm: Option<&CostmapView<'_>>,
) -> (Result<Stats, OrbError>, Box<Features<1000>>) {
    let mut pyr = Box::new(Pyr::new());
    let img = ImageView::packed(px, w, h).unwrap();
    pyr.build(&img, 8, 1.2).unwrap();
    let mut scratch = Box::new(Scratch::new());
    let mut f = Box::new(Features::<1000>::new());
    let r = extract_into(&pyr, cm, &Config::new(n), &mut scratch, &mut f);
    (r, f)
}

#[test]
fn budgets_are_geometric_and_sum_to_n() {
    let b = level_budgets(1000, 8, 1.2);
    assert_eq!(b.iter().sum::<usize>(), 1000);
    // ORB-SLAM2 for 1000 features: 217, 181, 151, 126, 105, 87, 73, remainder 60.
    assert_eq!(b, [217, 181, 151, 126, 105, 87, 73, 60]);
    assert_eq!(level_budgets(5, 8, 1.2).iter().sum::<usize>(), 5);
}

#[test]
fn textured_image_fills_the_budget_deterministically() {
    let px = pattern(W, H, 2020);
    let (r1, f1) = extract(&px, W, H, 500, None);
    let s = r1.unwrap();
    assert!(f1.len() >= 450, "{} features, {s:?}", f1.len());
    assert!(f1.len() <= 500);
    assert_eq!(s.features as usize, f1.len());
    let (_, f2) = extract(&px, W, H, 500, None);
    let (mut d1, mut d2) = (crate::digest::Digest::new(), crate::digest::Digest::new());
    f1.digest_into(&mut d1);
    f2.digest_into(&mut d2);
    assert_eq!(d1.value(), d2.value());
    // Every keypoint inside its level's border; levels non-decreasing; angles in range.
    let mut last = 0u8;
    for k in f1.keypoints() {
        assert!(k.level >= last);
        last = k.level;
        // Back to the level through the pixel-centre map; the sub-pixel offset is below ½.
        let lw = crate::pyramid::level_dim(W, k.level as usize, 1.2) as f32;
        let lh = crate::pyramid::level_dim(H, k.level as usize, 1.2) as f32;
        let lx = (k.x + 0.5) * lw / W as f32 - 0.5;
        let ly = (k.y + 0.5) * lh / H as f32 - 0.5;
        let e = EDGE_THRESHOLD as f32 - 0.51;
        assert!(lx >= e && ly >= e && lx < lw - e && ly < lh - e, "{k:?}");
        assert!((0.0..360.0).contains(&k.angle_deg));
        assert!(k.response >= 1.0);
    }
    // Several levels contribute.
    assert!(last >= 5, "deepest level {last}");
}

#[test]
fn grid_spreads_features_over_the_image() {
    let px = pattern(W, H, 7);
    let (_, f) = extract(&px, W, H, 500, None);
    // Level-0 features: every 3×3 block of the detection region gets some.
    let mut blocks = [0u32; 9];
    for k in f.keypoints().iter().filter(|k| k.level == 0) {
        let bx = ((k.x - 19.0) / ((W - 38) as f32 / 3.0)) as usize;
        let by = ((k.y - 19.0) / ((H - 38) as f32 / 3.0)) as usize;
        blocks[by.min(2) * 3 + bx.min(2)] += 1;
    }
    assert!(blocks.iter().all(|&b| b >= 3), "{blocks:?}");
}

#[test]
fn flat_image_gives_no_features() {
    let px = vec![128u8; W * H];
    let (r, f) = extract(&px, W, H, 500, None);
    assert_eq!(r.unwrap().features, 0);
    assert!(f.is_empty());
}

#[test]
fn bad_input_is_an_error() {
    let px = pattern(38, 100, 1);
    let (r, _) = extract(&px, 38, 100, 100, None);
    assert_eq!(
        r.unwrap_err(),
        OrbError::ImageTooSmall {
            width: 38,
            height: 100
        }
    );
    // Larger than the scratch (the preset).
    let big = pattern(330, 200, 1);
    let mut pyr = Box::new(Pyramid::<{ pyramid_bytes(330, 200, 8, 1.2) }>::new());
    pyr.build(&ImageView::packed(&big, 330, 200).unwrap(), 8, 1.2)
        .unwrap();
    let mut scratch = Box::new(Scratch::new());
    let mut f = Box::new(Features::<1000>::new());
    let e = extract_into(&pyr, None, &Config::new(100), &mut scratch, &mut f);
    assert_eq!(
        e.unwrap_err(),
        OrbError::TooLarge {
            width: 330,
            height: 200
        }
    );
    // An unbuilt pyramid, too many features, a bad config.
    let empty = Box::new(Pyr::new());
    assert_eq!(
        extract_into(&empty, None, &Config::new(10), &mut scratch, &mut f).unwrap_err(),
        OrbError::EmptyPyramid
    );
    let (r, _) = extract(&pattern(W, H, 1), W, H, 1001, None);
    assert!(matches!(
        r,
        Err(OrbError::CapacityTooSmall {
            requested: 1001,
            capacity: 1000
        })
    ));
    let mut c = Config::new(10);
    c.cell_px = 100;
    assert!(c.validate().is_err());
    c = Config::new(10);
    c.fast_min_threshold = 30;
    assert!(c.validate().is_err());
}

#[test]
fn costmap_moves_features_to_reliable_regions() {
    let px = pattern(W, H, 2020);
    // Left half unreliable (cost 230), right half reliable (0).
    let (cw, ch) = (W / 8, H / 8);
    let cells: Vec<u8> = (0..cw * ch)
        .map(|i| if i % cw < cw / 2 { 230 } else { 0 })
        .collect();
    let cm = CostmapView::new(&cells, cw, ch, 8).unwrap();
    let (_, plain) = extract(&px, W, H, 500, None);
    let (r, guided) = extract(&px, W, H, 500, Some(&cm));
    assert!(r.unwrap().guided);
    let left = |f: &Features<1000>| {
        f.keypoints()
            .iter()
            .filter(|k| k.x < (W / 2) as f32)
            .count()
    };
    let (lp, lg) = (left(&plain), left(&guided));
    assert!(lg * 2 < lp, "left-half features: plain {lp}, guided {lg}");
    // Still at least one per cell: the left half is not emptied.
    assert!(lg > 0);
}

/// The region lent out between extractions (`region_mut`, the CNN arena in a preset's
/// workspace) may hold anything when an extraction starts: the features do not depend on it.
#[test]
fn lent_region_contents_do_not_change_features() {
    let digest = |f: &Features<1000>| {
        let mut d = crate::digest::Digest::new();
        f.digest_into(&mut d);
        d.value()
    };
    let (cw, ch) = (W / 8, H / 8);
    let cells: Vec<u8> = (0..cw * ch).map(|i| (i * 37 % 251) as u8).collect();
    let cm = CostmapView::new(&cells, cw, ch, 8).unwrap();
    for (w, h, seed) in [(W, H, 2020), (200, 150, 7), (W, 96, 11)] {
        let px = pattern(w, h, seed);
        let mut pyr = Box::new(Pyr::new());
        pyr.build(&ImageView::packed(&px, w, h).unwrap(), 8, 1.2)
            .unwrap();
        // The costmap grid is the full image's.
        let costmaps: &[Option<&CostmapView<'_>>] = if (w, h) == (W, H) {
            &[None, Some(&cm)]
        } else {
            &[None]
        };
        for &costmap in costmaps {
            let run = |fill: &dyn Fn(usize) -> u8| {
                let mut scratch = Box::new(Scratch::new());
                for (i, b) in scratch.region_mut().iter_mut().enumerate() {
                    *b = fill(i);
                }
                let mut f = Box::new(Features::<1000>::new());
                extract_into(&pyr, costmap, &Config::new(500), &mut scratch, &mut f).unwrap();
                assert!(f.len() > 100, "{w}x{h}: {} features", f.len());
                digest(&f)
            };
            let zeroed = run(&|_| 0);
            assert_eq!(run(&|_| 0xff), zeroed, "{w}x{h}, all 0xff");
            assert_eq!(run(&|_| 0x80), zeroed, "{w}x{h}, all 0x80");
            assert_eq!(
                run(&|i| (i as u64).wrapping_mul(0x9e37_79b9_7f4a_7c15).to_le_bytes()[7]),
                zeroed,
                "{w}x{h}, noise"
            );
        }
    }
    // The arena view is the same bytes.
    let mut s = Box::new(Scratch::new());
    s.arena_mut()[5] = -1;
    assert_eq!(s.region_mut()[5], 0xff);
    assert_eq!(s.region_mut().len(), W * H);
}

#[test]
fn descriptors_survive_a_small_shift() {
    // The same texture shifted by 2 px: most level-0 features find their twin at Hamming < 50.
    let (w, h) = (W, H);
    let base = pattern(w + 2, h, 5);
    let a: Vec<u8> = (0..h)
        .flat_map(|y| base[y * (w + 2)..y * (w + 2) + w].to_vec())
        .collect();
    let b: Vec<u8> = (0..h)
        .flat_map(|y| base[y * (w + 2) + 2..y * (w + 2) + 2 + w].to_vec())
        .collect();
    let (_, fa) = extract(&a, w, h, 500, None);
    let (_, fb) = extract(&b, w, h, 500, None);
    let mut found = 0;
    let mut total = 0;
    for (ka, da) in fa
        .keypoints()
        .iter()
        .zip(fa.descriptors())
        .filter(|(k, _)| k.level == 0)
    {
        total += 1;
        let twin = fb.keypoints().iter().zip(fb.descriptors()).find(|(kb, _)| {
            kb.level == 0 && (kb.x + 2.0 - ka.x).abs() < 0.5 && (kb.y - ka.y).abs() < 0.5
        });
        if let Some((_, db)) = twin {
            let hd: u32 = da.iter().zip(db).map(|(x, y)| (x ^ y).count_ones()).sum();
            if hd < 50 {
                found += 1;
            }
        }
    }
    assert!(total > 50 && found * 10 >= total * 7, "{found}/{total}");
}

#[test]
fn steering_makes_descriptors_rotation_invariant() {
    // A square texture and its exact 90° rotation (x' = n−1−y, y' = x): level-0 twins must
    // have angles 90° apart and close descriptors.
    let n = 200usize;
    let a = pattern(n, n, 11);
    let mut b = vec![0u8; n * n];
    for y in 0..n {
        for x in 0..n {
            b[x * n + (n - 1 - y)] = a[y * n + x];
        }
    }
    let (_, fa) = extract(&a, n, n, 400, None);
    let (_, fb) = extract(&b, n, n, 400, None);
    let (mut total, mut close, mut angle_ok) = (0, 0, 0);
    for (ka, da) in fa
        .keypoints()
        .iter()
        .zip(fa.descriptors())
        .filter(|(k, _)| k.level == 0)
    {
        let (ex, ey) = ((n - 1) as f32 - ka.y, ka.x);
        let Some((kb, db)) = fb
            .keypoints()
            .iter()
            .zip(fb.descriptors())
            .find(|(k, _)| k.level == 0 && (k.x - ex).abs() < 0.5 && (k.y - ey).abs() < 0.5)
        else {
            continue;
        };
        total += 1;
        let mut d = kb.angle_deg - ka.angle_deg - 90.0;
        while d < -180.0 {
            d += 360.0;
        }
        while d > 180.0 {
            d -= 360.0;
        }
        if d.abs() < 1.0 {
            angle_ok += 1;
        }
        if crate::matcher::hamming(da, db) < 40 {
            close += 1;
        }
    }
    assert!(total >= 30, "{total} twins");
    assert!(angle_ok * 10 >= total * 9, "angles {angle_ok}/{total}");
    assert!(close * 10 >= total * 8, "descriptors {close}/{total}");
}

#[test]
fn skipping_needless_retries_changes_nothing() {
    // A zero-cost costmap weighs every cell and response by exactly 1 but disables the deferred
    // retry: the features must be identical, while the plain run did skip retries.
    let (w, h) = (W, H);
    let mut px = pattern(w, h, 3);
    // Flatten a band so that some cells are empty at the first threshold.
    for y in 60..120 {
        for x in 0..w {
            px[y * w + x] = 100 + ((x / 40) as u8 & 1);
        }
    }
    let zeros = vec![0u8; (w / 8) * (h / 8)];
    let cm = CostmapView::new(&zeros, w / 8, h / 8, 8).unwrap();
    let (s_plain, plain) = extract(&px, w, h, 120, None);
    let (s_cm, guided) = extract(&px, w, h, 120, Some(&cm));
    let (s_plain, s_cm) = (s_plain.unwrap(), s_cm.unwrap());
    let skipped: u32 = s_plain.levels.iter().map(|l| l.fallback_skipped).sum();
    let retried: u32 = s_cm.levels.iter().map(|l| l.fallback_cells).sum();
    assert!(
        skipped > 0 && retried >= skipped,
        "skipped {skipped}, retried {retried}"
    );
    assert_eq!(plain.keypoints(), guided.keypoints());
    assert_eq!(plain.descriptors(), guided.descriptors());
}

#[test]
fn weighted_cell_budgets_fill_the_budget_deterministically() {
    let px = pattern(W, H, 2020);
    let img = ImageView::packed(&px, W, H).unwrap();
    let mut pyr = Box::new(Pyr::new());
    pyr.build(&img, 8, 1.2).unwrap();
    let mut scratch = Box::new(Scratch::new());
    let cm_cells: Vec<u8> = (0..20 * 15)
        .map(|i| if i % 20 < 10 { 0 } else { 200 })
        .collect();
    let cm = CostmapView::new(&cm_cells, 20, 15, 16).unwrap();
    let mut digests = Vec::new();
    for mode in [
        CellBudget::Equal,
        CellBudget::Corners,
        CellBudget::SqrtCorners,
        CellBudget::Mass,
    ] {
        for share_scale in [1u8, 4] {
            for guide in [None, Some(&cm)] {
                let mut cfg = Config::new(500);
                cfg.cell_budget = mode;
                cfg.share_scale = share_scale;
                let mut d = [0u64; 2];
                for slot in d.iter_mut() {
                    let mut f = Box::new(Features::<1000>::new());
                    let s = extract_into(&pyr, guide, &cfg, &mut scratch, &mut f).unwrap();
                    assert!(
                        f.len() >= 450,
                        "{mode:?} ×{share_scale}: {} features {:?}",
                        f.len(),
                        s.levels
                    );
                    assert_eq!(s.candidates_dropped, 0);
                    assert_eq!(s.guided, guide.is_some());
                    let mut dg = crate::digest::Digest::new();
                    f.digest_into(&mut dg);
                    *slot = dg.value();
                }
                assert_eq!(d[0], d[1], "{mode:?} ×{share_scale} not deterministic");
                digests.push(d[0]);
            }
        }
    }
    // The default is Equal ×1, unguided: the same features as `Config::new`.
    let (_, f) = extract(&px, W, H, 500, None);
    let mut dg = crate::digest::Digest::new();
    f.digest_into(&mut dg);
    assert_eq!(digests[0], dg.value());
    let mut bad = Config::new(10);
    bad.share_scale = 0;
    assert!(bad.validate().is_err());
    bad = Config::new(10);
    bad.reserve_per_selected = MAX_RESERVE_PER_SELECTED + 1;
    assert!(bad.validate().is_err());
}

/// An anti-aliased bright square whose top-left corner sits at `(x0, y0)`, on 96×96.
fn square_at(x0: f32, y0: f32) -> Vec<u8> {
    let cover = |i: usize, lo: f32| -> f32 { ((i as f32 + 0.5) - lo).clamp(0.0, 1.0) };
    (0..96 * 96)
        .map(|k| {
            let (x, y) = (k % 96, k / 96);
            let a = cover(x, x0) * cover(y, y0) * (1.0 - cover(x, x0 + 30.0));
            let a = a * (1.0 - cover(y, y0 + 30.0));
            (40.0 + 160.0 * a + 0.5) as u8
        })
        .collect()
}

/// The sub-pixel offset follows a corner that moves by fractions of a pixel, where the pixel
/// of the best FAST score cannot (it errs by up to ½ px): the refined column moves with the
/// corner, monotonically, within ¼ px of its shift, and by exactly one pixel when the image
/// does; the row stays.
#[test]
fn subpixel_offset_follows_a_moving_corner() {
    let refined = |f: f32| -> (f32, f32) {
        let px = square_at(40.0 + f, 30.3);
        let img = ImageView::packed(&px, 96, 96).unwrap();
        let mut best = (0u8, 0usize, 0usize);
        for y in 25..40 {
            for x in 35..50 {
                let s = fast::score_at(&img, x, y);
                if s > best.0 {
                    best = (s, x, y);
                }
            }
        }
        let (dx, dy) = subpixel_offset(&img, best.1, best.2, best.0);
        assert!(dx.abs() <= 0.5 && dy.abs() <= 0.5);
        (best.1 as f32 + dx, best.2 as f32 + dy)
    };
    let r0 = refined(0.0);
    let mut last = r0.0;
    for k in 1..=8 {
        let f = k as f32 / 8.0;
        let r = refined(f);
        assert!(r.0 >= last, "{f}: {r:?}");
        assert!((r.0 - r0.0 - f).abs() < 0.25, "{f}: {r:?} from {r0:?}");
        assert!((r.1 - r0.1).abs() < 0.25, "{f}: {r:?} from {r0:?}");
        last = r.0;
    }
    assert_eq!(last - r0.0, 1.0);
}

/// [`fast::score_at`] is the score the row kernels give at any threshold a pixel passes, and
/// [`fast::cross_scores`] gives it at the four neighbours.
#[test]
fn score_at_is_the_row_score() {
    let px = pattern(W, H, 77);
    let img = ImageView::packed(&px, W, H).unwrap();
    let mut row = vec![0u8; W];
    let mut corners = 0;
    for y in 3..H - 3 {
        fast::score_row(&img, y, 3, W - 3, 1, &mut row);
        for x in 3..W - 3 {
            assert_eq!(fast::score_at(&img, x, y), row[x - 3], "({x}, {y})");
            if (4..W - 4).contains(&x) && (4..H - 4).contains(&y) {
                let at = |x, y| fast::score_at(&img, x, y);
                let cross = [at(x - 1, y), at(x + 1, y), at(x, y - 1), at(x, y + 1)];
                assert_eq!(fast::cross_scores(&img, x, y), cross, "({x}, {y})");
            }
            corners += usize::from(row[x - 3] > 0);
        }
    }
    assert!(corners > 1000, "{corners}");
}

/// The low-threshold retries score runs of adjacent cells in one band: each cell's corners
/// (positions, scores, order) are the ones `detect_cell` finds alone, whatever the band holds
/// outside the run and its one-pixel ring (filled with 255 here, where a stale first-pass score
/// would sit).
#[test]
fn retry_bands_find_what_single_cells_find() {
    let px = pattern(W, H, 5);
    let img = ImageView::packed(&px, W, H).unwrap();
    let grid = Grid::new(W, H, CELL_PX).unwrap();
    let mut s = Box::new(Scratch::new());
    let (cols, mut cells, mut corners) = (grid.cols, 0, 0);
    for j in 0..grid.rows {
        for (a, b) in [(0, cols), (1, 3), (2, 3), (cols - 2, cols)] {
            let (fx0, by0, _, by1) = grid.cell(a, j);
            let (_, _, lx1, _) = grid.cell(b - 1, j);
            s.blurred.fill(255);
            assert!(fill_band(&img, (fx0 - 1, lx1 + 1), by0, by1, 7, &mut s));
            for i in a..b {
                let rect = grid.cell(i, j);
                let n = detect_cell_in_band(&img, rect, by0 - 1, &mut s);
                let band: Vec<_> = s.cell[..n].iter().map(|c| (c.x, c.y, c.score)).collect();
                let m = detect_cell(&img, rect, 7, &mut s);
                let alone: Vec<_> = s.cell[..m].iter().map(|c| (c.x, c.y, c.score)).collect();
                assert_eq!(band, alone, "cell ({i}, {j}) in run {a}..{b}");
                cells += 1;
                corners += n;
            }
        }
    }
    assert!(
        cells > 50 && corners > 1000,
        "{cells} cells, {corners} corners"
    );
}
