//! Accuracy of the stereo tracker on real data (KITTI, EuRoC), and replay determinism.
//!
//! Thresholds (issue 6): kitti_seq1 (51 frames, ~60 m): no failure, translational RPE over 10 m
//! ≤ 2 %; euroc_v101_micro (the MAV stands still): no failure and every pose within 1 cm of the
//! first. The same sequence replayed twice must give the same trajectory digest.

use ivslam_host::dataset;
use ivslam_host::replay::{self, Options, Summary};
use std::path::PathBuf;

fn out_dir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("ivslam-test-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

fn run(spec: &str, preset: Option<&str>, name: &str) -> Summary {
    let seq = dataset::open(spec).unwrap_or_else(|e| panic!("open {spec}: {e:#}"));
    let out = out_dir(name);
    let s = replay::replay(
        seq.as_ref(),
        preset,
        &Options {
            out: out.clone(),
            records: true,
            progress: false,
            max_frames: None,
            rpe_delta: None,
        },
    )
    .unwrap_or_else(|e| panic!("replay {spec}: {e:#}"));
    for f in [
        "trajectory.tum",
        "frames.csv",
        "failures.csv",
        "metrics.json",
        "trajectory.svg",
    ] {
        assert!(out.join(f).is_file(), "{f} missing");
    }
    let _ = std::fs::remove_dir_all(&out);
    s
}

#[test]
fn kitti_seq1_no_failure_and_rpe_within_2_percent() {
    let Some(dir) = ivslam_tests::dataset("kitti_seq1") else {
        return;
    };
    let spec = format!("kitti:{}", dir.display());
    let s = run(&spec, None, "kitti");
    eprintln!("{}", ivslam_host::cmd::replay::table_row(&s));
    assert_eq!(s.preset, "kitti");
    assert_eq!(s.failures, 0, "failures: {:?}", s.failure_t_ns);
    assert_eq!(s.posed, 51);
    assert!(s.skipped.is_empty());
    let m = s.metrics.as_ref().expect("kitti_seq1 has ground truth");
    assert_eq!(m.delta, 10.0);
    assert!(m.pairs >= 4, "{} RPE pairs", m.pairs);
    assert!(
        m.rpe_trans_pct <= 2.0,
        "RPE {:.3} % over 10 m",
        m.rpe_trans_pct
    );
    assert!(m.ape_se3_rmse_m < 0.5, "ATE {:.3} m", m.ape_se3_rmse_m);
    // Determinism: the same input replayed again gives the same bits.
    let again = run(&spec, None, "kitti-again");
    assert_eq!(s.trajectory_digest, again.trajectory_digest);
}

#[test]
fn euroc_v101_micro_stays_put() {
    let Some(dir) = ivslam_tests::dataset("euroc_v101_micro") else {
        return;
    };
    let s = run(&format!("euroc:{}", dir.display()), None, "euroc");
    eprintln!(
        "euroc: {} frames, {} posed, {} failures, max excursion {:.4} m",
        s.frames, s.posed, s.failures, s.max_excursion_m
    );
    assert_eq!(s.preset, "vga");
    assert_eq!(s.crop, Some((56, 0, 640, 480)));
    assert_eq!(s.failures, 0);
    assert_eq!(s.posed, s.frames);
    assert!(
        s.max_excursion_m < 0.01,
        "estimated motion {:.4} m for a static MAV",
        s.max_excursion_m
    );
}
