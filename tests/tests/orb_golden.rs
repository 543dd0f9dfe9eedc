//! The extractor's output on the committed reference image is a golden digest (the same one the
//! workload report prints on every target), and repeated runs agree bit for bit.

use ivslam_tests::{check_golden, reference_image};

fn orb_report() -> String {
    let bytes = std::fs::read(reference_image()).expect("tests/data/pattern_qvga.pgm");
    let mut ws = Box::new(ivslam_core::workload::Workspace::new());
    let img = ivslam_core::pgm::parse(&bytes).expect("reference PGM");
    ws.pyramid.build(&img, 8, 1.2).expect("pyramid");
    let (digest, n) = ivslam_core::workload::orb_digest(&mut ws).expect("ORB workload");
    // At least 90 % of the Qvga budget (the pattern is textured everywhere).
    let budget = ivslam_core::workload::ORB_WORKLOAD_FEATURES;
    assert!(
        n >= budget * 9 / 10,
        "only {n} of {budget} features on the reference pattern"
    );
    // Also the first features in text, so a golden diff shows what changed.
    let mut s = format!("orb.features = {n}\ndigest.orb = {digest:#018x}\n");
    for (k, d) in ws
        .features
        .keypoints()
        .iter()
        .zip(ws.features.descriptors())
        .take(8)
    {
        s += &format!(
            "{:.3},{:.3},{},{:.4},{:.3},{}\n",
            k.x,
            k.y,
            k.level,
            k.angle_deg,
            k.response,
            ivslam_host::frontend::hex(d)
        );
    }
    s
}

#[test]
fn orb_digest_is_golden_and_repeatable() {
    let a = orb_report();
    let b = orb_report();
    assert_eq!(a, b, "two runs differ");
    check_golden("orb_pattern_qvga.txt", &a);
}

#[test]
fn workload_report_carries_the_orb_digest() {
    let r = ivslam_tests::native_report(&reference_image());
    let line = r
        .lines()
        .find(|l| l.starts_with("digest.orb = "))
        .expect("report has digest.orb");
    assert!(
        orb_report().contains(line),
        "{line} not the extractor's digest"
    );
}
