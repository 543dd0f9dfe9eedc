//! The committed reference input is exactly the core's deterministic test pattern, so anyone
//! can regenerate it (`IVSLAM_BLESS=1 cargo test -p ivslam-tests --test reference_input`).

use ivslam_tests::{bless, reference_image};

const SEED: u64 = 2020;

fn pattern_pgm() -> Vec<u8> {
    let (w, h) = (320, 240);
    let mut header = [0u8; 32];
    let n = ivslam_core::pgm::write_header(&mut header, w, h).unwrap();
    let mut px = vec![0u8; w * h];
    ivslam_core::workload::test_pattern(&mut px, w, h, SEED);
    let mut out = header[..n].to_vec();
    out.extend_from_slice(&px);
    out
}

#[test]
fn reference_image_is_the_test_pattern() {
    let expected = pattern_pgm();
    let path = reference_image();
    if bless() {
        std::fs::write(&path, &expected).unwrap();
        return;
    }
    let actual = std::fs::read(&path).expect("tests/data/pattern_qvga.pgm missing");
    assert!(
        actual == expected,
        "{} is not the seed-{SEED} pattern; rerun with IVSLAM_BLESS=1",
        path.display()
    );
    // And it has texture: not a flat image.
    let px = &actual[actual.len() - 320 * 240..];
    let (lo, hi) = (px.iter().min().unwrap(), px.iter().max().unwrap());
    assert!(hi - lo > 100, "pattern range {lo}..{hi}");
}
