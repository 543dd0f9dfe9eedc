//! Costmap inference: the core's int8 runtime against tract's f32 inference of the same ONNX,
//! one thread each, at the Qvga and Vga presets. Run: `cargo bench -p ivslam-host --bench costmap`.
//!
//! Criterion measures both; afterwards the same process times both again, interleaved in
//! [`RATIO_PAIRS`] pairs (int8 then tract, back to back), and prints the speed ratio three ways:
//! the median of the per-pair ratios (robust to the machine's speed drifting during the run,
//! which on the shared VM swings it by ±30 % between seconds), the ratio of the medians and the
//! ratio of the minima; then a per-op breakdown of both (median per op over [`RATIO_RUNS`] runs:
//! the int8 core's fast kernels timed through `Model::run_observed`, tract's plan nodes through
//! `FloatModel::run_profiled`, each charged to the layer it belongs to).
//! `IVSLAM_BENCH_QUICK=1` skips the criterion part (ratio and breakdown only).

use criterion::Criterion;
use ivslam_core::cnn::format::Op;
use ivslam_core::cnn::{Config, Kernels, Model};
use ivslam_core::image::ImageView;
use ivslam_host::model::{self, float, float::FloatModel, graph};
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

/// Median time of each op of the fast int8 inference, with its MACs, beside the median time
/// tract spends on the same layer (each plan node charged to the layer its name numbers, see
/// [`float::layer_of_node`]). tract fuses activations and adds into its convolutions and the
/// core fuses an add into its projection on x86-64 with AVX2, so an add is shown together with
/// the projection before it.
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
    // tract[run][op]: seconds of the plan nodes charged to `op` in that run.
    let mut tract: Vec<Vec<f64>> = vec![vec![0.0; n]; RATIO_RUNS];
    let input = k.float.input(&k.pixels).unwrap();
    for run in &mut tract {
        k.float
            .run_profiled(&input, &mut |name, t| run[op_of_node(name, n)] += t)
            .unwrap();
    }
    println!(
        "\nper op, {} (median of {RATIO_RUNS} runs each; the int8 core's fast kernels against \
         tract's plan nodes for the same layer; an add is shown with its projection):",
        k.name
    );
    println!(
        "  {:>5} {:26} {:>11} {:>10} {:>10} {:>7}",
        "op", "layer -> output", "k MACs", "int8 us", "tract us", "ratio"
    );
    let (mut sum_i, mut sum_t) = (0.0, 0.0);
    let mut i = 0;
    while i < n {
        let s_in = |t: u8| m.tensor_shape(usize::from(t)).unwrap();
        let o = m.tensor_shape(i + 1).unwrap();
        let (what, macs) = match &m.ops()[i] {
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
        let with_add = matches!(m.ops().get(i + 1), Some(Op::Add { .. }));
        let last = if with_add { i + 1 } else { i };
        let ti = median(
            (0..RATIO_RUNS)
                .map(|r| (i..=last).map(|j| per_op[j][r]).sum())
                .collect(),
        );
        let tt = median(
            (0..RATIO_RUNS)
                .map(|r| (i..=last).map(|j| tract[r][j]).sum())
                .collect(),
        );
        sum_i += ti;
        sum_t += tt;
        let label = format!(
            "{what}{} -> {}x{}x{}",
            if with_add { "+add" } else { "" },
            o.w,
            o.h,
            o.c
        );
        let ops = if with_add {
            format!("{i}-{last}")
        } else {
            format!("{i}")
        };
        println!(
            "  {ops:>5} {label:26} {:11.1} {:10.1} {:10.1} {:6.2}x",
            macs as f64 / 1e3,
            ti * 1e6,
            tt * 1e6,
            tt / ti
        );
        i = last + 1;
    }
    println!(
        "  sum of medians: int8 {:.1} us, tract {:.1} us, {:.2}x",
        sum_i * 1e6,
        sum_t * 1e6,
        sum_t / sum_i
    );
}

/// The core op a tract plan node belongs to (layer `l` is op `l − 1`); `head`, the unnumbered
/// sigmoid, is the last op.
fn op_of_node(name: &str, ops: usize) -> usize {
    float::layer_of_node(name)
        .filter(|&l| (1..=ops).contains(&l))
        .map_or(ops - 1, |l| l - 1)
}
