//! Bundle-adjustment benchmarks: the shipped problem (to convergence in f64 and f32, and the
//! boards' fixed 5 + 10 schedule in f32) and pose-only optimisation of 300 observations.
//!
//! `cargo bench -p ivslam-host --bench ba` (needs `IVSLAM_DATA` or `../shared/data` for the
//! shipped problem; the pose-only bench runs regardless). The Ceres comparison is
//! `host/benches/ba_vs_ceres.sh` (both solvers in the same run).

use criterion::{criterion_group, criterion_main, Criterion};
use ivslam_core::ba::{optimize_pose, Measurement, PoseConfig, PoseObservation, WindowConfig};
use ivslam_core::camera::StereoCamera;
use ivslam_core::geometry::Se3;
use ivslam_core::math::Real;
use ivslam_core::rng::Rng;
use ivslam_host::ba::{HostBa, Problem};
use nalgebra::{Vector3, Vector6};
use std::path::PathBuf;

fn problem() -> Option<Problem> {
    let data = std::env::var_os("IVSLAM_DATA")
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../shared/data"));
    let path = data.join("ba/problem_kf10_pts1000_seed1.txt");
    match Problem::load(&path) {
        Ok(p) => Some(p),
        Err(e) => {
            eprintln!("SKIPPED shipped-problem benches: {e:#}");
            None
        }
    }
}

fn bench_window<T: Real>(c: &mut Criterion, name: &str, p: &Problem, config: WindowConfig<T>) {
    let camera = p.camera::<T>().expect("camera");
    let mut ba = ivslam_host::stack::boxed(HostBa::<T>::new);
    c.bench_function(name, |b| {
        b.iter(|| {
            p.fill(&mut ba).expect("fill");
            ba.solve(&camera, &config).expect("solve")
        })
    });
}

fn window(c: &mut Criterion) {
    let Some(p) = problem() else { return };
    bench_window::<f64>(
        c,
        "ba/shipped/f64/converge",
        &p,
        WindowConfig::converge(100),
    );
    bench_window::<f32>(
        c,
        "ba/shipped/f32/converge",
        &p,
        WindowConfig::converge(100),
    );
    bench_window::<f32>(
        c,
        "ba/shipped/f32/orb_slam2_5+10",
        &p,
        WindowConfig::default(),
    );
}

fn pose_only(c: &mut Criterion) {
    let cam = StereoCamera::new(718.856f32, 718.856, 607.1928, 185.2157, 0.537_165).expect("cam");
    let mut rng = Rng::new(5);
    let truth = Se3::<f32>::exp(&Vector6::new(0.3, -0.1, 2.0, 0.02, -0.05, 0.01));
    let world_from_cam = truth.inverse();
    let obs: Vec<PoseObservation<f32>> = (0..300)
        .map(|i| {
            let p = Vector3::new(
                rng.uniform(-12.0, 12.0) as f32,
                rng.uniform(-3.0, 3.0) as f32,
                rng.uniform(4.0, 40.0) as f32,
            );
            let z = cam.project_stereo(&p).expect("in front");
            let e = if i % 10 == 0 { 30.0 } else { 1.0 };
            let n = Vector3::from_fn(|_, _| rng.normal() as f32 * e);
            let m = Measurement::Stereo {
                u_l: z.x + n.x,
                v: z.y + n.y,
                u_r: z.z + n.z,
            };
            PoseObservation::new(world_from_cam.act(&p), m, (i % 4) as u8, 1.0)
        })
        .collect();
    let init = Se3::exp(&Vector6::new(0.05, -0.03, 0.1, 0.01, 0.01, -0.01)) * truth;
    let (mut chi2, mut inl) = (vec![0.0f32; obs.len()], vec![false; obs.len()]);
    c.bench_function("ba/pose_only/f32/300obs", |b| {
        b.iter(|| {
            optimize_pose(
                &cam,
                &init,
                &obs,
                &PoseConfig::default(),
                &mut chi2,
                &mut inl,
            )
            .expect("pose")
        })
    });
}

criterion_group!(benches, window, pose_only);
criterion_main!(benches);
