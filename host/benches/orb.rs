//! Criterion benchmarks of the ORB frontend (one thread): extraction (pyramid + keypoints +
//! descriptors) on a 640×480 image at 1000 features and a KITTI frame at 2000 features, and
//! stereo matching of a KITTI pair. `host/benches/orb_vs_opencv.py` times OpenCV on the same
//! images in the same run and prints the ratio.
//!
//! Images: a 640×480 crop (offset 80, 80) of Oxford graf img1 and KITTI seq 1 frame 0 from
//! `$IVSLAM_DATA` (default `../shared/data`); without the data, the core's test pattern at the
//! same sizes stands in (and the bench names say so).

use criterion::{criterion_group, criterion_main, Criterion};
use ivslam_core::camera::StereoCamera;
use ivslam_core::orb::Config;
use ivslam_core::stereo;
use ivslam_host::frontend::{load_gray, Extractor, Gray, StereoBuffers};
use std::hint::black_box;
use std::path::PathBuf;

fn data_dir() -> PathBuf {
    std::env::var_os("IVSLAM_DATA")
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../shared/data"))
}

fn pattern(w: usize, h: usize) -> Gray {
    let mut pixels = vec![0u8; w * h];
    ivslam_core::workload::test_pattern(&mut pixels, w, h, 2020);
    Gray {
        pixels,
        width: w,
        height: h,
    }
}

fn crop(g: &Gray, x0: usize, y0: usize, w: usize, h: usize) -> Gray {
    let mut pixels = Vec::with_capacity(w * h);
    for y in y0..y0 + h {
        pixels.extend_from_slice(&g.pixels[y * g.width + x0..y * g.width + x0 + w]);
    }
    Gray {
        pixels,
        width: w,
        height: h,
    }
}

fn images() -> (Gray, String, Gray, Gray, String) {
    let d = data_dir();
    let vga = load_gray(&d.join("oxford_affine/graf/img1.png"))
        .ok()
        .map(|g| (crop(&g, 80, 80, 640, 480), "graf 640x480".to_string()))
        .unwrap_or_else(|| (pattern(640, 480), "pattern 640x480 (no data)".into()));
    let kl = load_gray(&d.join("kitti_seq1/image_l/000000.png"));
    let kr = load_gray(&d.join("kitti_seq1/image_r/000000.png"));
    let (kl, kr, name) = match (kl, kr) {
        (Ok(l), Ok(r)) => {
            let n = format!("kitti {}x{}", l.width, l.height);
            (l, r, n)
        }
        _ => (
            pattern(1241, 376),
            pattern(1241, 376),
            "pattern 1241x376 (no data)".into(),
        ),
    };
    (vga.0, vga.1, kl, kr, name)
}

fn bench(c: &mut Criterion) {
    let (vga, vga_name, kl, kr, kitti_name) = images();
    let mut ex = Extractor::boxed();
    let mut ex_r = Extractor::boxed();
    let mut g = c.benchmark_group("orb");
    g.sample_size(30);
    let cfg1000 = Config::new(1000);
    g.bench_function(format!("extract {vga_name} 1000"), |b| {
        b.iter(|| black_box(ex.run(&vga, None, &cfg1000).map(|s| s.features).ok()))
    });
    let cfg2000 = Config::new(2000);
    g.bench_function(format!("extract {kitti_name} 2000"), |b| {
        b.iter(|| black_box(ex.run(&kl, None, &cfg2000).map(|s| s.features).ok()))
    });
    g.finish();
    let _ = ex.run(&kl, None, &cfg2000);
    let _ = ex_r.run(&kr, None, &cfg2000);
    let cam =
        StereoCamera::new(707.0912, 707.0912, 601.8873, 183.1104, 0.537_15).expect("KITTI camera");
    let mut sb = StereoBuffers::boxed();
    let mut g = c.benchmark_group("stereo");
    g.sample_size(30);
    g.bench_function(format!("match {kitti_name} 2000+2000"), |b| {
        b.iter(|| {
            black_box(
                stereo::match_into(
                    &ex.pyramid,
                    &ex_r.pyramid,
                    &ex.features,
                    &ex_r.features,
                    &cam,
                    &mut sb.scratch,
                    &mut sb.matches,
                )
                .map(|s| s.matched)
                .ok(),
            )
        })
    });
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
