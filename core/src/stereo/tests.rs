use super::*;
use crate::image::ImageView;
use crate::orb::{extract_into, Config, OrbScratch};
use crate::pyramid::pyramid_bytes;
use std::boxed::Box;
use std::vec;
use std::vec::Vec;

const W: usize = 320;
const H: usize = 240;
type Pyr = Pyramid<{ pyramid_bytes(W, H, 8, 1.2) }>;

fn features(px: &[u8]) -> (Box<Pyr>, Box<Features<600>>) {
    let mut pyr = Box::new(Pyr::new());
    pyr.build(&ImageView::packed(px, W, H).unwrap(), 8, 1.2)
        .unwrap();
    let mut s = Box::new(OrbScratch::<{ W * H }, W, 4096>::new());
    let mut f = Box::new(Features::<600>::new());
    extract_into(&pyr, None, &Config::new(500), &mut s, &mut f).unwrap();
    (pyr, f)
}

fn camera() -> StereoCamera<f32> {
    StereoCamera::new(300.0, 300.0, 160.0, 120.0, 0.1).unwrap()
}

/// A left image and its right view under a constant disparity `d` (px, integer).
fn pair(d: usize) -> (Vec<u8>, Vec<u8>) {
    let wide = W + d;
    let mut base = vec![0u8; wide * H];
    crate::workload::test_pattern(&mut base, wide, H, 44);
    let left: Vec<u8> = (0..H)
        .flat_map(|y| base[y * wide..y * wide + W].to_vec())
        .collect();
    let right: Vec<u8> = (0..H)
        .flat_map(|y| base[y * wide + d..y * wide + d + W].to_vec())
        .collect();
    // left(x) = base(x) and right(x) = base(x + d): a point at left column u is at u − d on the right.
    (left, right)
}

#[test]
fn constant_disparity_is_recovered() {
    let d = 12usize;
    let (l, r) = pair(d);
    let (lp, lf) = features(&l);
    let (rp, rf) = features(&r);
    let mut s = Box::new(StereoScratch::<600>::new());
    let mut m = Box::new(StereoMatches::<600>::new());
    let st = match_into(&lp, &rp, &lf, &rf, &camera(), &mut s, &mut m).unwrap();
    assert_eq!(m.len(), lf.len());
    assert_eq!(st.matched as usize, m.matched());
    assert!(m.matched() * 10 >= lf.len() * 6, "{st:?} of {}", lf.len());
    let mut good = 0;
    for (k, sm) in lf.keypoints().iter().zip(m.as_slice()) {
        if sm.is_matched() {
            let disp = k.x - sm.u_r;
            let expected_depth = 300.0 * 0.1 / disp;
            assert!((sm.depth_m - expected_depth).abs() < 1e-4);
            if (disp - d as f32).abs() < 1.0 {
                good += 1;
            }
        }
    }
    assert!(
        good * 100 >= m.matched() * 95,
        "{good} of {} within 1 px",
        m.matched()
    );
}

#[test]
fn empty_and_mismatched_inputs_are_safe() {
    let (l, _) = pair(4);
    let (lp, lf) = features(&l);
    let empty = Box::new(Features::<600>::new());
    let mut s = Box::new(StereoScratch::<600>::new());
    let mut m = Box::new(StereoMatches::<600>::new());
    let st = match_into(&lp, &lp, &lf, &empty, &camera(), &mut s, &mut m).unwrap();
    assert_eq!((st.matched, m.len(), m.matched()), (0, lf.len(), 0));
    let st = match_into(&lp, &lp, &empty, &lf, &camera(), &mut s, &mut m).unwrap();
    assert_eq!((st.matched, m.len()), (0, 0));
    let other = Box::new(Pyr::new());
    assert_eq!(
        match_into(&lp, &other, &lf, &lf, &camera(), &mut s, &mut m).unwrap_err(),
        StereoError::PyramidMismatch
    );
}

proptest::proptest! {
    #![proptest_config(proptest::prelude::ProptestConfig::with_cases(200))]
    /// The SAD scan the build uses (AVX2 on x86-64) and the portable lane-wise one equal the
    /// per-window definition on random images, saturated pixels included, at every shift, with
    /// windows near the right border (the AVX2 scan's zero-padded path) and away from it.
    #[test]
    fn sad_scan_equals_the_definition(seed in 0u64..u64::MAX, u_l in 5usize..35, v in 5usize..15, u_r0 in 5usize..25) {
        let (w, h) = (40usize, 20usize);
        let mut rng = crate::rng::Rng::new(seed);
        let mut px = |_| match rng.below(5) {
            0 => 255u8,
            1 => 0,
            _ => (rng.next_u32() >> 24) as u8,
        };
        let l: Vec<u8> = (0..w * h).map(&mut px).collect();
        let r: Vec<u8> = (0..w * h).map(&mut px).collect();
        let (li, ri) = (ImageView::packed(&l, w, h).unwrap(), ImageView::packed(&r, w, h).unwrap());
        let sads = sad_scan(&li, &ri, u_l, v, u_r0);
        let lanes = sad_scan_lanes(&li, &ri, u_l, v, u_r0);
        let hw = SAD_HALF_WINDOW as isize;
        for (k, (&got, &portable)) in sads.iter().zip(&lanes).enumerate().take(2 * SAD_SEARCH_RADIUS + 1) {
            proptest::prop_assert_eq!(got, portable, "shift {}", k);
            let cu = u_r0 + k;
            let (cl, cr) = (i32::from(li.get(u_l, v)), i32::from(ri.get(cu, v)));
            let mut sad = 0u32;
            for dy in -hw..=hw {
                for dx in -hw..=hw {
                    let y = (v as isize + dy) as usize;
                    let a = i32::from(li.get((u_l as isize + dx) as usize, y));
                    let b = i32::from(ri.get((cu as isize + dx) as usize, y));
                    sad += ((a - cl) - (b - cr)).unsigned_abs();
                }
            }
            proptest::prop_assert_eq!(u32::from(got), sad, "shift {}", k);
        }
    }
}
