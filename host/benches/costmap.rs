//! Costmap inference: the core's int8 runtime against tract's f32 inference of the same ONNX,
//! one thread each, at the Qvga and Vga presets. Run: `cargo bench -p ivslam-host --bench costmap`.
//!
//! Criterion measures both; afterwards the same process times both again, interleaved in
//! [`RATIO_PAIRS`] pairs (int8 then tract, back to back), and prints the speed ratio three ways:
//! the median of the per-pair ratios (robust to the machine's speed drifting during the run,
//! which on the shared VM swings it by ±30 % between seconds), the ratio of the medians and the
//! ratio of the minima; then a per-op breakdown of the int8 core (fast kernels; median per op
//! over [`RATIO_RUNS`] runs, timed through `Model::run_observed`).
//! `IVSLAM_BENCH_QUICK=1` skips the criterion part (ratio and breakdown only).

use criterion::Criterion;
use ivslam_core::cnn::format::Op;
use ivslam_core::cnn::{Config, Kernels, Model};
use ivslam_core::image::ImageView;
use ivslam_host::model::{self, float::FloatModel, graph};
use std::hint::black_box;
use std::time::Instant;

/// Runs of the per-op breakdown.
const RATIO_RUNS: usize = 15;
/// Interleaved (int8, tract) pairs for the printed ratio.
const RATIO_PAIRS: usize = 201;
/// Weight seed of the reference network.
const SEED: u64 = 1;

struct Case {
    name: &'static str,
    w: usize,
    h: usize,
    blob: Vec<u8>,
    float: FloatModel,
    pixels: Vec<u8>,
    macs: u64,
}

fn case(p: &ivslam_core::preset::PresetInfo) -> Case {
    let g = graph::reference(p.height, p.width, SEED);
    let onnx = g.to_onnx_bytes();
    let calib = model::reference_calibration_images(p.width, p.height);
    let ranges = model::calibrate(&onnx, &g, &calib, &indicatif::ProgressBar::hidden()).unwrap();
    let blob = model::quantize::quantize(&g, &ranges).unwrap();
    let float = FloatModel::load(&onnx, p.height, p.width, None).unwrap();
    let mut pixels = vec![0u8; p.width * p.height];
    ivslam_core::workload::test_pattern(&mut pixels, p.width, p.height, 2020);
    Case {
        name: p.name,
        w: p.width,
        h: p.height,
        blob,
        float,
        pixels,
        macs: g.macs(),
    }
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(|a, b| a.total_cmp(b));
    v[v.len() / 2]
}

fn main() {
    let mut c = Criterion::default().configure_from_args();
    let cases: Vec<Case> = [
        &ivslam_core::preset::qvga::INFO,
        &ivslam_core::preset::vga::INFO,
    ]
    .into_iter()
    .map(case)
    .collect();
    let quick = std::env::var_os("IVSLAM_BENCH_QUICK").is_some();
    for k in cases.iter().filter(|_| !quick) {
        let m = Model::parse(&k.blob).unwrap();
        let img = ImageView::packed(&k.pixels, k.w, k.h).unwrap();
        let mut arena = vec![0i8; m.arena_bytes()];
        let mut out = vec![0u8; m.output_shape().len().unwrap()];
        let input = k.float.input(&k.pixels).unwrap();
        let mut g = c.benchmark_group(format!("costmap_{}", k.name));
        g.sample_size(20);
        for (label, kernels) in [
            ("int8_core_fast", Kernels::Fast),
            ("int8_core_reference", Kernels::Reference),
        ] {
            let cfg = Config { kernels };
            g.bench_function(label, |b| {
                b.iter(|| {
                    m.run_into(black_box(&img), &mut arena, &mut out, &cfg)
                        .unwrap()
                })
            });
        }
        g.bench_function("tract_f32", |b| {
            b.iter(|| k.float.run_tensor(black_box(&input)).unwrap())
        });
        g.finish();
    }
    c.final_summary();

    println!("\nratio ({RATIO_PAIRS} interleaved pairs, one thread):");
    for k in &cases {
        let m = Model::parse(&k.blob).unwrap();
        let img = ImageView::packed(&k.pixels, k.w, k.h).unwrap();
        let mut arena = vec![0i8; m.arena_bytes()];
        let mut out = vec![0u8; m.output_shape().len().unwrap()];
        let input = k.float.input(&k.pixels).unwrap();
        let cfg = Config::default();
        let (mut ti, mut tf, mut r) = (Vec::new(), Vec::new(), Vec::new());
        for _ in 0..RATIO_PAIRS {
            let t = Instant::now();
            m.run_into(&img, &mut arena, &mut out, &cfg).unwrap();
            let a = t.elapsed().as_secs_f64();
            let t = Instant::now();
            k.float.run_tensor(&input).unwrap();
            let b = t.elapsed().as_secs_f64();
            ti.push(a);
            tf.push(b);
            r.push(b / a);
        }
        let min = |v: &[f64]| v.iter().copied().fold(f64::INFINITY, f64::min);
        let (ni, nf) = (min(&ti), min(&tf));
        let (mi, mf) = (median(ti), median(tf));
        println!(
            "  {:5} {}x{} ({:.2} M MACs): int8 core {:.3} ms, tract f32 {:.3} ms (medians); \
             tract/int8 = {:.2}x median of pair ratios, {:.2}x of medians, {:.2}x of minima \
             ({:.3} / {:.3} ms)",
            k.name,
            k.w,
            k.h,
            k.macs as f64 / 1e6,
            mi * 1e3,
            mf * 1e3,
            median(r),
            mf / mi,
            nf / ni,
            nf * 1e3,
            ni * 1e3,
        );
    }
    for k in &cases {
        breakdown(k);
    }
}

/// Median time of each op of the fast int8 inference, with its MACs.
fn breakdown(k: &Case) {
    let m = Model::parse(&k.blob).unwrap();
    let img = ImageView::packed(&k.pixels, k.w, k.h).unwrap();
    let mut arena = vec![0i8; m.arena_bytes()];
    let mut out = vec![0u8; m.output_shape().len().unwrap()];
    let n = m.ops().len();
    let mut per_op: Vec<Vec<f64>> = vec![Vec::new(); n];
    for _ in 0..RATIO_RUNS {
        let mut last = Instant::now();
        m.run_observed(&img, &mut arena, &mut out, &Config::default(), &mut |i| {
            let now = Instant::now();
            per_op[i].push((now - last).as_secs_f64());
            last = now;
        })
        .unwrap();
    }
    println!(
        "\nper-op, int8 core fast kernels, {} (median of {RATIO_RUNS}; on x86-64 with AVX2 an add \
         after a projection is fused into it, whose row then holds both):",
        k.name
    );
    let mut total = 0.0;
    for (i, (op, t)) in m.ops().iter().zip(per_op).enumerate() {
        let t = median(t);
        total += t;
        let s_in = |t: u8| m.tensor_shape(usize::from(t)).unwrap();
        let o = m.tensor_shape(i + 1).unwrap();
        let (what, macs) = match op {
            Op::Conv3x3 { input, .. } => {
                let s = s_in(*input);
                ("conv3x3", o.h * o.w * o.c * 9 * s.c)
            }
            Op::Depthwise3x3 { .. } => ("depthwise3x3", o.h * o.w * o.c * 9),
            Op::Pointwise { input, .. } => {
                let s = s_in(*input);
                ("pointwise", o.h * o.w * o.c * s.c)
            }
            Op::Add { .. } => ("add", 0),
            Op::Sigmoid { .. } => ("sigmoid lut", 0),
        };
        println!(
            "  op {i:2} {what:13} -> {:3}x{:3}x{:2}  {:7.1} k MACs  {:8.1} us",
            o.w,
            o.h,
            o.c,
            macs as f64 / 1e3,
            t * 1e6
        );
    }
    println!("  sum of medians {:.1} us", total * 1e6);
}
