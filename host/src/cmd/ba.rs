//! `ivslam ba`: solve a stereo bundle-adjustment problem file with the core's window BA.

use crate::ba::{accuracy, solve_problem, Precision, Problem, Schedule};
use anyhow::{Context, Result};
use ivslam_core::ba::Termination;
use std::path::PathBuf;

/// Arguments of `ivslam ba`.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// The problem file.
    pub problem: PathBuf,
    /// Largest number of LM iterations (damped solves, accepted or not, as Ceres counts them).
    #[arg(long, default_value_t = 100)]
    pub max_iter: u32,
    /// Run ORB-SLAM2's local-BA schedule instead (5 robust iterations, drop χ² > 7.815,
    /// 10 without the kernel; the final cost is then the plain ½Σe² over the kept observations).
    #[arg(long)]
    pub orb_slam2: bool,
    /// Solve in single precision (what a Cortex-M7 would run) instead of double.
    #[arg(long)]
    pub f32: bool,
    /// Also write the report as JSON to this file.
    #[arg(long, value_name = "OUT")]
    pub json: Option<PathBuf>,
}

#[derive(serde::Serialize)]
struct Report {
    problem: String,
    precision: &'static str,
    schedule: &'static str,
    keyframes: usize,
    points: usize,
    observations: usize,
    initial_cost: f64,
    final_cost: f64,
    iterations: u32,
    accepted_steps: u32,
    termination: String,
    solve_ms: f64,
    flagged_outliers: usize,
    true_outliers: usize,
    flagged_true_outliers: usize,
    initial_accuracy: crate::ba::Accuracy,
    final_accuracy: crate::ba::Accuracy,
}

fn termination(t: Termination) -> &'static str {
    match t {
        Termination::Budget => "iteration budget spent",
        Termination::FunctionTolerance => "converged (function tolerance)",
        Termination::GradientTolerance => "converged (gradient tolerance)",
        Termination::ParameterTolerance => "converged (parameter tolerance)",
        Termination::TrustRegionCollapsed => "no further decrease (trust region collapsed)",
    }
}

/// Runs `ivslam ba`.
pub fn run(args: &Args) -> Result<()> {
    let problem = Problem::load(&args.problem)?;
    let (max_iter, use_f32) = (args.max_iter, args.f32);
    let precision = if use_f32 {
        Precision::F32
    } else {
        Precision::F64
    };
    let schedule = if args.orb_slam2 {
        Schedule::OrbSlam2
    } else {
        Schedule::Converge(max_iter)
    };
    let solution = solve_problem(&problem, schedule, precision)
        .with_context(|| format!("solving {}", args.problem.display()))?;
    let init_poses: Vec<_> = problem
        .poses
        .iter()
        .map(|r| crate::ba::se3_from_record::<f64>(&r.init))
        .collect();
    let init_points: Vec<_> = problem
        .points
        .iter()
        .map(|r| nalgebra::Vector3::from(r.init))
        .collect();
    let s = &solution.stats;
    let true_outliers = problem.observations.iter().filter(|o| o.outlier).count();
    let report = Report {
        problem: args.problem.display().to_string(),
        precision: if use_f32 { "f32" } else { "f64" },
        schedule: if args.orb_slam2 {
            "orb-slam2 5+10"
        } else {
            "converge"
        },
        keyframes: problem.poses.len(),
        points: problem.points.len(),
        observations: problem.observations.len(),
        initial_cost: s.initial_cost,
        final_cost: s.final_cost,
        iterations: s.iterations,
        accepted_steps: s.accepted_steps,
        termination: termination(s.termination).into(),
        solve_ms: solution.solve_seconds * 1e3,
        flagged_outliers: solution.outliers.iter().filter(|&&f| f).count(),
        true_outliers,
        flagged_true_outliers: solution
            .outliers
            .iter()
            .zip(&problem.observations)
            .filter(|(&f, o)| f && o.outlier)
            .count(),
        initial_accuracy: accuracy(&problem, &init_poses, &init_points),
        final_accuracy: accuracy(&problem, &solution.poses, &solution.points),
    };
    println!(
        "problem {}: {} keyframes (pose 0 fixed), {} points, {} stereo observations ({}, {})",
        report.problem,
        report.keyframes,
        report.points,
        report.observations,
        report.precision,
        report.schedule
    );
    println!("initial cost  {:.10e}  (½Σρ)", report.initial_cost);
    println!("final cost    {:.10e}  (½Σρ)", report.final_cost);
    println!(
        "iterations    {} ({} accepted), {}",
        report.iterations, report.accepted_steps, report.termination
    );
    println!("solve time    {:.3} ms (one thread)", report.solve_ms);
    let (a, b) = (&report.initial_accuracy, &report.final_accuracy);
    println!(
        "pose error    rotation RMS {:.4}° → {:.4}°, position RMS {:.4} m → {:.4} m",
        a.rotation_rms_deg, b.rotation_rms_deg, a.position_rms_m, b.position_rms_m
    );
    println!(
        "point error   RMS {:.4} m → {:.4} m, median {:.4} m → {:.4} m",
        a.point_rms_m, b.point_rms_m, a.point_median_m, b.point_median_m
    );
    println!(
        "χ² > 7.815    {} observations flagged, {} of the {} true outliers among them",
        report.flagged_outliers, report.flagged_true_outliers, report.true_outliers
    );
    if let Some(out) = &args.json {
        let text = serde_json::to_string_pretty(&report)?;
        std::fs::write(out, text + "\n")
            .with_context(|| format!("cannot write {}", out.display()))?;
    }
    Ok(())
}
