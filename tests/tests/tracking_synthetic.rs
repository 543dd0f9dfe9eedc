//! Accuracy of the stereo tracker on the synthetic world (no external data needed).
//!
//! Clean test sequence 0 (a car on a street, first 150 frames ≈ 100 m): rendered at KITTI
//! resolution with the Kitti preset, no failure and translational RPE over 10 m ≤ 1 %; rendered
//! at QVGA with the Qvga preset (400 features, 4 window keyframes, 720 map points: what fits the
//! MCU), no failure and RPE ≤ 2.5 % (a regression bound: QVGA's 228 px focal length and the
//! small map cost accuracy). Challenging test
//! sequence 0 (first 100 frames): the baseline's failures, MDBF and RPE are printed (the figures
//! the introspective mode must beat) and must be finite and repeat bit-for-bit.
//!
//! Rendering dominates the run time (≈ 25 s for 150 KITTI-size frames on 2 cores), so sequences
//! are short and cached under the temp folder by (suite, index, frames, resolution). The renderer is
//! deterministic, but a cached copy predates any change to it: delete the cache folder after
//! changing the renderer (CI starts without one).

use ivslam_host::dataset;
use ivslam_host::replay::{self, Options, Summary};
use ivslam_host::synth::{self, Resolution, SequenceId, Split, Suite};
use std::path::PathBuf;

fn rendered(suite: Suite, index: usize, frames: usize, res: Resolution) -> PathBuf {
    let dir = std::env::temp_dir().join(format!(
        "ivslam-synth-cache-{}/{suite:?}-test-{index}-{frames}-{res:?}",
        env!("CARGO_PKG_VERSION")
    ));
    if dir.join("poses.txt").is_file() && dir.join("image_1").is_dir() {
        let n = std::fs::read_dir(dir.join("image_1")).map_or(0, |d| d.count());
        if n == frames {
            return dir;
        }
    }
    let _ = std::fs::remove_dir_all(&dir);
    let id = SequenceId::new(suite, Split::Test, index).unwrap();
    let seq = synth::Sequence::generate(id, res, Some(frames)).unwrap();
    synth::write_sequence(&seq, &dir, false).unwrap();
    dir
}

fn run(dir: &std::path::Path, preset: &str, name: &str) -> Summary {
    let seq = dataset::open(&format!("kitti:{}", dir.display())).unwrap();
    let out = std::env::temp_dir().join(format!("ivslam-test-{}-{name}", std::process::id()));
    let s = replay::replay(
        seq.as_ref(),
        Some(preset),
        &Options {
            out: out.clone(),
            records: false,
            progress: false,
            max_frames: None,
            rpe_delta: None,
        },
    )
    .unwrap();
    let _ = std::fs::remove_dir_all(&out);
    eprintln!("{preset:>5}: {}", ivslam_host::cmd::replay::table_row(&s));
    s
}

#[test]
fn clean_street_no_failure_and_rpe_within_1_percent() {
    let dir = rendered(Suite::Clean, 0, 150, Resolution::Kitti);
    let s = run(&dir, "kitti", "clean-kitti");
    assert_eq!(s.failures, 0);
    assert_eq!(s.posed, s.frames);
    let m = s
        .metrics
        .as_ref()
        .expect("synthetic sequences have ground truth");
    assert_eq!(m.delta, 10.0);
    assert!(m.rpe_trans_pct <= 1.0, "RPE {:.3} %", m.rpe_trans_pct);

    let dir = rendered(Suite::Clean, 0, 150, Resolution::Qvga);
    let q = run(&dir, "qvga", "clean-qvga");
    assert_eq!(q.failures, 0);
    let mq = q.metrics.as_ref().unwrap();
    assert!(
        mq.rpe_trans_pct <= 2.5,
        "Qvga RPE {:.3} %",
        mq.rpe_trans_pct
    );
}

#[test]
fn challenging_street_is_reported_and_repeats() {
    let dir = rendered(Suite::Challenging, 0, 100, Resolution::Qvga);
    for preset in ["qvga", "vga"] {
        let a = run(&dir, preset, &format!("hard-{preset}"));
        let m = a.metrics.as_ref().expect("ground truth");
        eprintln!(
            "challenging/{preset}: failures {}, MDBF {:.1} m, RPE {:.3} %, ATE {:.3} m",
            a.failures, m.mdbf_m, m.rpe_trans_pct, m.ape_se3_rmse_m
        );
        assert!(m.rpe_trans_pct.is_finite() && m.mdbf_m > 0.0);
        assert!(
            a.posed > a.frames / 2,
            "{} of {} frames posed",
            a.posed,
            a.frames
        );
        let b = run(&dir, preset, &format!("hard-{preset}-again"));
        assert_eq!(a.trajectory_digest, b.trajectory_digest);
    }
}
