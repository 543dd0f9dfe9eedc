//! Accuracy of the stereo tracker on the synthetic world (no external data needed).
//!
//! The whole clean test split (streets 0, 2, 4 and rooms 1, 3, 5), first [`KITTI_SPLIT_FRAMES`]
//! frames of each rendered at KITTI resolution with the Kitti preset: no failure and
//! translational RPE ≤ 1 % on every sequence (10 m pairs on the streets, 1 m in the rooms).
//! Clean test streets 0, 2 and 4 (a car on a street, first 150 frames ≈ 100 m each) rendered at
//! QVGA with the Qvga preset (450 features, 4 window keyframes, 800 map points: what fits the
//! MCU): no failure, and regression bounds on the mean RPE and on each (QVGA's 228 px focal
//! length and the small map cost accuracy). Challenging test
//! sequence 0 (first 100 frames): the baseline's failures, MDBF and RPE are printed (the figures
//! the introspective mode must beat) and must be finite and repeat bit-for-bit.
//!
//! The whole test split (six sequences: streets 0, 2, 4 and rooms 1, 3, 5), first
//! [`SPLIT_FRAMES`] frames of each at QVGA with the Qvga preset: on the clean suite no sequence
//! may fail and each RPE stays within its regression bound; on the challenging suite the
//! baseline's per-sequence failures, MDBF and RPE are printed as a table (the introspective mode's
//! yardstick), must be finite, and most frames must be posed.
//!
//! Rendering dominates the run time (≈ 25 s for 150 KITTI-size frames on 2 cores), so sequences
//! are short and cached under the temp folder by (suite, index, frames, resolution). A test that
//! needs fewer frames replays a prefix of the longest render of that sequence (the world and the
//! motion do not depend on the length: `synth::Sequence::generate`). The renderer is
//! deterministic, but a cached copy predates any change to it: delete the cache folder after
//! changing the renderer (CI starts without one).

use ivslam_host::dataset;
use ivslam_host::replay::{self, Options, Summary};
use ivslam_host::synth::{self, Resolution, SequenceId, Split, Suite};
use std::path::PathBuf;
use std::sync::Mutex;

/// Frames of each test-split sequence replayed by the split tests (QVGA renders in ≈ 0.06 s
/// clean and ≈ 0.15 s challenging per frame on one core).
const SPLIT_FRAMES: usize = 200;

/// The first `frames` frames of test sequence (`suite`, `index`) at `res`, as a directory and the
/// frame count to replay from it: at QVGA the render is the split tests' [`SPLIT_FRAMES`], which
/// the shorter tests replay a prefix of, so no sequence is rendered twice.
fn rendered(suite: Suite, index: usize, frames: usize, res: Resolution) -> (PathBuf, usize) {
    let len = match res {
        Resolution::Qvga => frames.max(SPLIT_FRAMES),
        _ => frames,
    };
    (render_cached(suite, index, len, res), frames)
}

fn render_cached(suite: Suite, index: usize, frames: usize, res: Resolution) -> PathBuf {
    // Tests run on parallel threads and some share a sequence: one renders it, the others wait
    // (each render uses every core anyway).
    static RENDERING: Mutex<()> = Mutex::new(());
    let _one_at_a_time = RENDERING.lock().unwrap_or_else(|e| e.into_inner());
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
    // Rendered beside, then renamed into place: a run killed halfway, or another test process
    // rendering the same sequence, never leaves a partial copy under the final name.
    let part = dir.with_extension(format!("part-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&part);
    let id = SequenceId::new(suite, Split::Test, index).unwrap();
    let seq = synth::Sequence::generate(id, res, Some(frames)).unwrap();
    synth::write_sequence(&seq, &part, false).unwrap();
    let _ = std::fs::remove_dir_all(&dir);
    if std::fs::rename(&part, &dir).is_err() {
        // Another process put its (identical) copy there first.
        let _ = std::fs::remove_dir_all(&part);
    }
    dir
}

fn run(render: &(PathBuf, usize), preset: &str, name: &str) -> Summary {
    run_with(render, preset, name, None)
}

/// Replays the first frames of a render (as [`rendered`] returns it) with `preset`.
fn run_with(
    (dir, frames): &(PathBuf, usize),
    preset: &str,
    name: &str,
    rpe_delta: Option<ivslam_host::eval::Delta>,
) -> Summary {
    let seq = dataset::open(&format!("kitti:{}", dir.display())).unwrap();
    let out = std::env::temp_dir().join(format!("ivslam-test-{}-{name}", std::process::id()));
    let s = replay::replay(
        seq.as_ref(),
        Some(preset),
        &Options {
            out: out.clone(),
            records: false,
            progress: false,
            max_frames: Some(*frames),
            rpe_delta,
        },
    )
    .unwrap();
    assert_eq!(
        s.frames, *frames,
        "{name}: the render is shorter than the test"
    );
    let _ = std::fs::remove_dir_all(&out);
    eprintln!("{preset:>5}: {}", ivslam_host::cmd::replay::table_row(&s));
    s
}

/// Frames of each clean test sequence replayed at KITTI resolution (≈ 0.3 s per stereo frame
/// to render on 2 cores, so the six sequences cost ≈ 3 minutes of the suite).
const KITTI_SPLIT_FRAMES: usize = 100;

#[test]
fn clean_test_split_at_kitti_resolution_within_1_percent() {
    let mut rows = Vec::new();
    for index in 0..synth::TEST_SEQUENCES {
        let dir = rendered(Suite::Clean, index, KITTI_SPLIT_FRAMES, Resolution::Kitti);
        let s = run_with(
            &dir,
            "kitti",
            &format!("clean-kitti-{index}"),
            Some(ivslam_host::eval::Delta::Meters(split_delta_m(index))),
        );
        rows.push(s);
    }
    eprintln!("Clean test split, first {KITTI_SPLIT_FRAMES} frames, 1241×376, kitti preset:");
    print_split(&rows);
    for (i, s) in rows.iter().enumerate() {
        assert_eq!(s.failures, 0, "clean test {i} failed");
        assert_eq!(s.posed, s.frames, "clean test {i}");
        let rpe = s.metrics.as_ref().unwrap().rpe_trans_pct;
        assert!(rpe <= 1.0, "clean test {i}: RPE {rpe:.3} % above 1 %");
    }
}

/// Regression bounds on the Qvga preset's translational RPE over the first 150 frames of clean
/// test streets 0, 2 and 4 (10 m pairs), %: on their mean, and on each. Measured 2026-12-18
/// with 450 features and 800 map points (the CNN arena sharing ORB's region): 2.07, 1.58, 1.82
/// (mean 1.82); with 350 / 650 before it 2.52, 2.15, 2.95 (mean 2.54), and before sub-pixel
/// keypoints 2.50, 2.87, 3.56 (mean 2.97), which these bounds reject. One street alone moves by
/// ±20 % with any change to the features, so the mean carries the tight bound.
const QVGA_STREETS_MEAN_RPE_BOUND_PCT: f64 = 2.1;
const QVGA_STREET_RPE_BOUND_PCT: f64 = 2.5;

#[test]
fn clean_streets_at_qvga_within_their_bounds() {
    let mut sum = 0.0;
    for index in [0, 2, 4] {
        let dir = rendered(Suite::Clean, index, 150, Resolution::Qvga);
        let q = run(&dir, "qvga", &format!("clean-qvga-{index}"));
        assert_eq!(q.failures, 0, "street {index}");
        let mq = q.metrics.as_ref().unwrap();
        assert_eq!(mq.delta, 10.0);
        eprintln!("clean street {index}, qvga: RPE {:.3} %", mq.rpe_trans_pct);
        assert!(
            mq.rpe_trans_pct <= QVGA_STREET_RPE_BOUND_PCT,
            "street {index}: Qvga RPE {:.3} %",
            mq.rpe_trans_pct
        );
        sum += mq.rpe_trans_pct;
    }
    let mean = sum / 3.0;
    assert!(
        mean <= QVGA_STREETS_MEAN_RPE_BOUND_PCT,
        "mean Qvga RPE {mean:.3} % over streets 0, 2, 4"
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

/// Regression bounds on the Qvga preset's translational RPE per clean test sequence, %: the
/// figures measured on the first 200 frames (streets 10 m pairs, rooms 1 m pairs: 1.98, 1.17,
/// 1.67, 1.60, 1.94, 1.72 % on 2026-12-18 with 450 features and 800 map points; 2.67, 3.25,
/// 3.13, 1.82, 3.35, 2.45 % on 2026-12-12 with 350 / 650), plus 20 %.
/// The ≤ 1 % target is met at KITTI resolution (`clean_test_split_at_kitti_resolution_within_1_percent`);
/// QVGA's 228 px focal length and the MCU-sized map cost about 2×.
const CLEAN_SPLIT_RPE_BOUND_PCT: [f64; 6] = [2.4, 1.5, 2.0, 2.0, 2.4, 2.1];

fn split_table(suite: Suite) -> Vec<Summary> {
    let mut rows = Vec::new();
    for index in 0..synth::TEST_SEQUENCES {
        let dir = rendered(suite, index, SPLIT_FRAMES, Resolution::Qvga);
        rows.push(run_with(
            &dir,
            "qvga",
            &format!("{suite:?}-split-{index}"),
            Some(ivslam_host::eval::Delta::Meters(split_delta_m(index))),
        ));
    }
    eprintln!("{suite:?} test split, first {SPLIT_FRAMES} frames, qvga:");
    print_split(&rows);
    rows
}

/// RPE pair distance of test sequence `index`: streets 10 m (KITTI's shortest), rooms 1 m
/// (EuRoC's protocol), fixed so that a prefix just under 5 m does not switch to frame pairs.
fn split_delta_m(index: usize) -> f64 {
    if index.is_multiple_of(2) {
        10.0
    } else {
        1.0
    }
}

/// The per-sequence table of a split run.
fn print_split(rows: &[Summary]) {
    eprintln!("seq  frames posed fails  dist[m]  MDBF[m]  RPE_t[%]  ATE[m]");
    for (i, s) in rows.iter().enumerate() {
        let m = s
            .metrics
            .as_ref()
            .expect("synthetic sequences have ground truth");
        eprintln!(
            "{i:>3} {:>7} {:>5} {:>5} {:>8.1} {:>8.1} {:>9.3} {:>7.3}",
            s.frames, s.posed, s.failures, m.length_m, m.mdbf_m, m.rpe_trans_pct, m.ape_se3_rmse_m
        );
    }
}

#[test]
fn clean_test_split_has_no_failure_at_qvga() {
    let rows = split_table(Suite::Clean);
    for (i, s) in rows.iter().enumerate() {
        assert_eq!(s.failures, 0, "clean test {i} failed");
        assert_eq!(s.posed, s.frames, "clean test {i}");
        let rpe = s.metrics.as_ref().unwrap().rpe_trans_pct;
        assert!(
            rpe <= CLEAN_SPLIT_RPE_BOUND_PCT[i],
            "clean test {i}: RPE {rpe:.3} % above its bound {} %",
            CLEAN_SPLIT_RPE_BOUND_PCT[i]
        );
    }
}

#[test]
fn challenging_test_split_is_reported() {
    let rows = split_table(Suite::Challenging);
    for (i, s) in rows.iter().enumerate() {
        let m = s.metrics.as_ref().unwrap();
        assert!(m.rpe_trans_pct.is_finite(), "challenging test {i}");
        assert!(m.mdbf_m > 0.0, "challenging test {i}");
        assert!(
            s.posed > s.frames / 2,
            "challenging test {i}: {} of {} posed",
            s.posed,
            s.frames
        );
    }
}
