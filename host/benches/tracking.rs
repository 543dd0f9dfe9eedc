//! Time per stereo frame of the whole core pipeline (pyramids, ORB on both images, stereo
//! matching, tracking, window BA on keyframes), one thread.
//!
//! - `kitti_seq1/kitti`: real KITTI frames (1226×370), Kitti preset (2000 features); needs
//!   `IVSLAM_DATA` (or `../shared/data`) to hold `kitti_seq1`, else it is skipped.
//! - `synthetic_qvga/qvga`: 60 frames of the clean synthetic street at 320×240, Qvga preset
//!   (rendered once into `target/bench-synth`).
//!
//! The frames are decoded into memory first; each measured iteration tracks the next frame of the
//! sequence (the tracker restarts, untimed, after the last one), so criterion's figure is the
//! mean over the sequence's mix of ordinary frames and keyframes. Afterwards the whole sequence
//! is replayed [`PASSES`] times (a fresh tracker each) and the **median time per frame** is
//! printed (the figure): over all frames of all passes, over the frames' best pass (robust
//! to the shared machine's speed swings), and split into keyframes and the others.
//!
//! Run: `cargo bench -p ivslam-host --bench tracking`; `IVSLAM_BENCH_QUICK=1` skips criterion
//! (medians only).

use criterion::{criterion_group, criterion_main, Criterion};
use ivslam_core::camera::StereoCamera;
use ivslam_core::image::ImageView;
use ivslam_core::tracking::NoProbe;
use ivslam_host::dataset;
use ivslam_host::replay::engine;
use ivslam_host::replay::Engine;
use ivslam_host::synth::{self, Resolution, SequenceId, Split, Suite};
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

struct Frames {
    cam: StereoCamera<f64>,
    size: (usize, usize),
    pairs: Vec<(i64, Vec<u8>, Vec<u8>)>,
}

fn load(spec: &str) -> Frames {
    let seq = dataset::open(spec).expect("open sequence");
    let (w, h) = seq.image_size();
    let pairs = (0..seq.len())
        .map(|i| {
            let f = seq.frame(i).expect("frame");
            (
                (f.t_s * 1e9).round() as i64,
                f.left.into_raw(),
                f.right.into_raw(),
            )
        })
        .collect();
    Frames {
        cam: seq.camera(),
        size: (w as usize, h as usize),
        pairs,
    }
}

/// Whole-sequence replays for the printed medians.
const PASSES: usize = 5;

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(|a, b| a.total_cmp(b));
    v.get(v.len() / 2).copied().unwrap_or(f64::NAN)
}

/// Times every frame of `PASSES` replays and prints the medians.
fn medians(group: &str, preset: &str, frames: &Frames) {
    let (w, h) = frames.size;
    let n = frames.pairs.len();
    let mut times = vec![Vec::new(); n];
    let mut keyframe = vec![false; n];
    for _ in 0..PASSES {
        let mut eng: Box<dyn Engine> = engine::make(preset, &frames.cam).expect("engine");
        for (i, (t, l, r)) in frames.pairs.iter().enumerate() {
            let lv = ImageView::packed(l, w, h).expect("left");
            let rv = ImageView::packed(r, w, h).expect("right");
            let start = Instant::now();
            let out = eng.step(&lv, &rv, *t, None, &mut NoProbe).expect("track");
            times[i].push(start.elapsed().as_secs_f64() * 1e3);
            keyframe[i] = out.keyframe;
            std::hint::black_box(out);
        }
    }
    let all: Vec<f64> = times.iter().flatten().copied().collect();
    let best: Vec<f64> = times
        .iter()
        .map(|t| t.iter().copied().fold(f64::INFINITY, f64::min))
        .collect();
    let split = |k: bool| -> Vec<f64> {
        best.iter()
            .zip(&keyframe)
            .filter(|(_, &kf)| kf == k)
            .map(|(&t, _)| t)
            .collect()
    };
    let (kf, other) = (split(true), split(false));
    println!(
        "{group}/{preset}: median per frame {:.2} ms over {PASSES} passes × {n} frames; \
         per-frame best pass: median {:.2} ms (keyframes {}: {:.2} ms, others {}: {:.2} ms)",
        median(all),
        median(best),
        kf.len(),
        median(kf.clone()),
        other.len(),
        median(other.clone()),
    );
}

fn bench_sequence(c: &mut Criterion, group: &str, preset: &str, frames: &Frames) {
    if std::env::var_os("IVSLAM_BENCH_QUICK").is_some() {
        return;
    }
    let mut eng: Box<dyn Engine> = engine::make(preset, &frames.cam).expect("engine");
    let (w, h) = frames.size;
    let mut next = 0usize;
    let mut g = c.benchmark_group(group);
    g.sample_size(20).measurement_time(Duration::from_secs(20));
    g.bench_function(preset, |b| {
        b.iter_custom(|iters| {
            let mut total = Duration::ZERO;
            for _ in 0..iters {
                if next == frames.pairs.len() {
                    eng = engine::make(preset, &frames.cam).expect("engine");
                    next = 0;
                }
                let (t, l, r) = &frames.pairs[next];
                let lv = ImageView::packed(l, w, h).expect("left");
                let rv = ImageView::packed(r, w, h).expect("right");
                let start = Instant::now();
                let out = eng.step(&lv, &rv, *t, None, &mut NoProbe).expect("track");
                total += start.elapsed();
                std::hint::black_box(out);
                next += 1;
            }
            total
        })
    });
    g.finish();
}

fn data_dir() -> PathBuf {
    std::env::var_os("IVSLAM_DATA").map_or_else(
        || Path::new(env!("CARGO_MANIFEST_DIR")).join("../../shared/data"),
        PathBuf::from,
    )
}

fn tracking(c: &mut Criterion) {
    let kitti = data_dir().join("kitti_seq1");
    if kitti.is_dir() {
        let f = load(&format!("kitti:{}", kitti.display()));
        bench_sequence(c, "kitti_seq1", "kitti", &f);
        medians("kitti_seq1", "kitti", &f);
    } else {
        eprintln!("SKIPPED kitti_seq1: not found at {}", kitti.display());
    }
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../target/bench-synth/clean-test-0-60");
    if !dir.join("image_1").is_dir() {
        let id = SequenceId::new(Suite::Clean, Split::Test, 0).expect("id");
        let seq = synth::Sequence::generate(id, Resolution::Qvga, Some(60)).expect("generate");
        synth::write_sequence(&seq, &dir, false).expect("render");
    }
    let f = load(&format!("kitti:{}", dir.display()));
    bench_sequence(c, "synthetic_qvga", "qvga", &f);
    medians("synthetic_qvga", "qvga", &f);
}

criterion_group!(benches, tracking);
criterion_main!(benches);
