//! The shipped stereo BA problem (`shared/data/ba/`): our window BA must reach Ceres' final cost
//! (README: 47823.54998, ½Σρ) within 1e-6 relative, in f64; f32 must stay close (the boards'
//! precision), and both must improve the poses against the ground truth.

use ivslam_host::ba::{
    accuracy, se3_from_record, solve_problem, Precision, Problem, Schedule, Solution,
};
use ivslam_tests::dataset;

/// Ceres 2.1.0's final cost on the problem (shared/data/ba/README.md).
const CERES_FINAL_COST: f64 = 47823.54998;
/// Ceres' cost after 10 iterations (same README).
const CERES_COST_10_ITER: f64 = 47852.84;
/// Ceres' initial cost (same README).
const CERES_INITIAL_COST: f64 = 226256.3694;

fn load() -> Option<Problem> {
    let dir = dataset("ba")?;
    Some(Problem::load(&dir.join("problem_kf10_pts1000_seed1.txt")).expect("problem parses"))
}

fn run(problem: &Problem, max_iter: u32, f32: bool) -> Solution {
    let precision = if f32 { Precision::F32 } else { Precision::F64 };
    solve_problem(problem, Schedule::Converge(max_iter), precision).expect("solve")
}

#[test]
fn shipped_problem_matches_ceres() {
    let Some(problem) = load() else { return };
    let s64 = run(&problem, 100, false);
    let rel = |a: f64, b: f64| (a - b).abs() / b;
    assert!(
        rel(s64.stats.initial_cost, CERES_INITIAL_COST) < 1e-9,
        "initial cost {} vs {CERES_INITIAL_COST}",
        s64.stats.initial_cost
    );
    assert!(
        rel(s64.stats.final_cost, CERES_FINAL_COST) < 1e-6,
        "final cost {} vs Ceres {CERES_FINAL_COST}",
        s64.stats.final_cost
    );
    assert_ne!(s64.stats.termination, ivslam_core::ba::Termination::Budget);
    // Ten iterations land where Ceres' ten do (same LM strategy; not bit-equal steps).
    let s10 = run(&problem, 10, false);
    assert_eq!(s10.stats.iterations, 10);
    assert!(
        rel(s10.stats.final_cost, CERES_COST_10_ITER) < 1e-5,
        "{}",
        s10.stats.final_cost
    );

    // Accuracy against the ground truth improves by an order of magnitude for the poses.
    let init_poses: Vec<_> = problem
        .poses
        .iter()
        .map(|r| se3_from_record(&r.init))
        .collect();
    let init_pts: Vec<_> = problem.points.iter().map(|r| r.init.into()).collect();
    let a0 = accuracy(&problem, &init_poses, &init_pts);
    let a1 = accuracy(&problem, &s64.poses, &s64.points);
    assert!(
        a1.position_rms_m < 0.1 * a0.position_rms_m,
        "{a0:?} → {a1:?}"
    );
    assert!(
        a1.rotation_rms_deg < 0.1 * a0.rotation_rms_deg,
        "{a0:?} → {a1:?}"
    );
    assert!(
        a1.point_median_m < 0.5 * a0.point_median_m,
        "{a0:?} → {a1:?}"
    );
    // Every generated gross outlier ends above the χ² gate.
    let caught = s64
        .outliers
        .iter()
        .zip(&problem.observations)
        .filter(|(&f, o)| f && o.outlier)
        .count();
    let truth = problem.observations.iter().filter(|o| o.outlier).count();
    assert_eq!(caught, truth);

    // f32 (what a Cortex-M7 computes): the figures BENCHMARKS.md quotes.
    let s32 = run(&problem, 100, true);
    let cost_rel = rel(s32.stats.final_cost, s64.stats.final_cost);
    let mut max_pos = 0.0f64;
    let mut max_rot = 0.0f64;
    for (a, b) in s32.poses.iter().zip(&s64.poses) {
        max_pos = max_pos.max((a.inverse().trans - b.inverse().trans).norm());
        max_rot = max_rot.max((a.rot * b.rot.inverse()).log().norm().to_degrees());
    }
    let max_pt = s32
        .points
        .iter()
        .zip(&s64.points)
        .map(|(a, b)| (a - b).norm())
        .fold(0.0, f64::max);
    eprintln!(
        "f32 vs f64: final cost rel {cost_rel:.2e}, pose position max {max_pos:.2e} m, \
         rotation max {max_rot:.2e} deg, point max {max_pt:.2e} m"
    );
    assert!(
        cost_rel < 5e-6,
        "f32 final cost {} vs f64 {}",
        s32.stats.final_cost,
        s64.stats.final_cost
    );
    assert!(
        max_pos < 1e-3 && max_rot < 1e-3,
        "f32 poses off by {max_pos} m / {max_rot}°"
    );
}

/// Pose-only optimisation of every free keyframe of the shipped problem against the true
/// points, from the file's initial pose, in f32 and f64: the precision the tracker runs in.
#[test]
fn pose_only_f32_matches_f64_on_shipped_problem() {
    use ivslam_core::ba::observation::inv_sigma2_for_level;
    use ivslam_core::ba::{optimize_pose, Measurement, PoseConfig, PoseObservation};
    use ivslam_core::math::Real;
    let Some(problem) = load() else { return };
    fn observations<T: Real>(problem: &Problem, kf: usize) -> Vec<PoseObservation<T>> {
        problem
            .observations
            .iter()
            .filter(|o| usize::from(o.keyframe) == kf)
            .map(|o| {
                let p = problem.points[o.point as usize].truth;
                PoseObservation {
                    point_world: nalgebra::Vector3::new(T::lit(p[0]), T::lit(p[1]), T::lit(p[2])),
                    measurement: Measurement::Stereo {
                        u_l: T::lit(o.uv[0]),
                        v: T::lit(o.uv[1]),
                        u_r: T::lit(o.uv[2]),
                    },
                    inv_sigma2: inv_sigma2_for_level(o.octave),
                    huber_delta: T::lit(o.delta),
                }
            })
            .collect()
    }
    let cam64 = problem.camera::<f64>().unwrap();
    let cam32 = problem.camera::<f32>().unwrap();
    let cfg = PoseConfig::default();
    let (mut worst_pos, mut worst_rot, mut flips, mut total) = (0.0f64, 0.0f64, 0usize, 0usize);
    for kf in 1..problem.poses.len() {
        let o64 = observations::<f64>(&problem, kf);
        let o32 = observations::<f32>(&problem, kf);
        let init: ivslam_core::geometry::Se3<f64> = se3_from_record(&problem.poses[kf].init);
        let (mut c64, mut i64_) = (vec![0.0; o64.len()], vec![false; o64.len()]);
        let (mut c32, mut i32_) = (vec![0.0f32; o32.len()], vec![false; o32.len()]);
        let r64 = optimize_pose(&cam64, &init, &o64, &cfg, &mut c64, &mut i64_).unwrap();
        let r32 = optimize_pose(&cam32, &init.cast(), &o32, &cfg, &mut c32, &mut i32_).unwrap();
        let (a, b) = (r32.cam_from_world.cast::<f64>(), r64.cam_from_world);
        worst_pos = worst_pos.max((a.inverse().trans - b.inverse().trans).norm());
        worst_rot = worst_rot.max((a.rot * b.rot.inverse()).log().norm().to_degrees());
        flips += i64_.iter().zip(&i32_).filter(|(x, y)| x != y).count();
        total += o64.len();
        // And the pose is close to the truth (points are exact, pixel noise only).
        let gt: ivslam_core::geometry::Se3<f64> = se3_from_record(&problem.poses[kf].truth);
        let err = (b.inverse().trans - gt.inverse().trans).norm();
        assert!(
            err < 0.05,
            "keyframe {kf}: pose-only position error {err} m"
        );
    }
    eprintln!(
        "pose-only f32 vs f64: position max {worst_pos:.2e} m, rotation max {worst_rot:.2e} deg, \
         inlier flags differing {flips} of {total}"
    );
    assert!(
        worst_pos < 1e-4 && worst_rot < 1e-3,
        "{worst_pos} m, {worst_rot}°"
    );
    assert!(
        flips * 1000 <= total,
        "{flips} of {total} inlier flags differ"
    );
}
