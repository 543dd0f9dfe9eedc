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
