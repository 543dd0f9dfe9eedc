//! `ivslam eval`: RPE / APE of an estimated trajectory against ground truth, as evo computes
//! them, with the paper's failure segments and MDBF.

use crate::dataset::text::{parse_numeric, read_text};
use crate::dataset::trajectory::{guess_format, Format, Trajectory};
use crate::eval::{self, Delta, EvalConfig};
use anyhow::{bail, Context, Result};
use std::path::{Path, PathBuf};

/// Arguments of `ivslam eval`.
///
/// Timestamped trajectories (TUM, EuRoC CSV) are associated as evo does (nearest stamp within
/// --max-diff); KITTI files must have one pose per frame in both. RPE pairs are chosen as
/// `evo_rpe --delta D --delta_unit m` (path length along the estimate, consecutive pairs).
/// With --failures the trajectory is split at each failure, every segment is evaluated on its
/// own and RMSEs are weighted by segment length; MDBF = distance / failures.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// Ground-truth trajectory.
    #[arg(long)]
    pub gt: PathBuf,
    /// Estimated trajectory.
    #[arg(long)]
    pub est: PathBuf,
    /// Format of both files (default: guessed per file: .csv = EuRoC, 12 columns = KITTI,
    /// 8 = TUM).
    #[arg(long, value_enum)]
    pub format: Option<Format>,
    /// Format of the ground truth only (overrides --format for it).
    #[arg(long, value_enum)]
    pub gt_format: Option<Format>,
    /// RPE pair distance (default: the largest of 1, 2, 5, 10, 20, 50, 100 m that is at most a
    /// fifth of the path).
    #[arg(long)]
    pub delta: Option<f64>,
    /// Unit of --delta: m (path length) or f (frames).
    #[arg(long, default_value = "m", value_parser = ["m", "f"])]
    pub delta_unit: String,
    /// Failure times, one per line (`#` comments): a new segment starts at the first pose at or
    /// after each (seconds; for KITTI files, frame indices).
    #[arg(long)]
    pub failures: Option<PathBuf>,
    /// Largest time difference when associating timestamps, s (evo's default).
    #[arg(long, default_value_t = eval::EVO_T_MAX_DIFF_S)]
    pub max_diff: f64,
    /// Write the metrics as JSON here.
    #[arg(long)]
    pub json: Option<PathBuf>,
    /// Write the plot (top view + error over distance) here (PNG).
    #[arg(long)]
    pub plot: Option<PathBuf>,
}

/// Reads a failures file.
pub fn read_failures(path: &Path) -> Result<Vec<f64>> {
    let text = read_text(path)?;
    let lines = parse_numeric(path, &text, false)?;
    lines
        .iter()
        .map(|l| match l.values.as_slice() {
            [v] => Ok(*v),
            _ => bail!(
                "{}:{}: expected one failure time per line",
                path.display(),
                l.line
            ),
        })
        .collect()
}

/// The default RPE distance for a path of `length_m`.
pub fn default_delta_m(length_m: f64) -> f64 {
    [100.0, 50.0, 20.0, 10.0, 5.0, 2.0, 1.0]
        .into_iter()
        .find(|&d| d <= length_m / 5.0)
        .unwrap_or(1.0)
}

/// Loads and associates the two trajectories as `ivslam eval` does.
pub fn load_pair(a: &Args) -> Result<(Trajectory, Trajectory)> {
    let est_fmt = match a.format {
        Some(f) => f,
        None => guess_format(&a.est)?,
    };
    let gt_fmt = match (a.gt_format, a.format) {
        (Some(f), _) | (None, Some(f)) => f,
        (None, None) => guess_format(&a.gt)?,
    };
    let gt = Trajectory::read(&a.gt, gt_fmt)?;
    let est = Trajectory::read(&a.est, est_fmt)?;
    if gt_fmt == Format::Kitti || est_fmt == Format::Kitti {
        if gt_fmt != est_fmt {
            bail!("KITTI files have no timestamps: both trajectories must be KITTI ({gt_fmt:?} vs {est_fmt:?})");
        }
        if gt.len() != est.len() {
            bail!(
                "{} has {} poses but {} has {}: KITTI trajectories must have one pose per frame",
                a.gt.display(),
                gt.len(),
                a.est.display(),
                est.len()
            );
        }
        return Ok((gt, est));
    }
    eval::associate(&gt, &est, a.max_diff)
        .with_context(|| format!("associating {} with {}", a.gt.display(), a.est.display()))
}

/// Runs `ivslam eval`.
pub fn run(a: &Args) -> Result<()> {
    let (gt, est) = load_pair(a)?;
    let delta = match (a.delta, a.delta_unit.as_str()) {
        (Some(d), "f") => {
            if d < 1.0 || d.fract() != 0.0 {
                bail!("--delta in frames must be a positive integer, got {d}");
            }
            Delta::Frames(d as usize)
        }
        (Some(d), _) => {
            if !(d.is_finite() && d > 0.0) {
                bail!("--delta must be a positive distance, got {d}");
            }
            Delta::Meters(d)
        }
        (None, "f") => Delta::Frames(1),
        (None, _) => Delta::Meters(default_delta_m(gt.path_length())),
    };
    let failures = match &a.failures {
        Some(p) => read_failures(p)?,
        None => Vec::new(),
    };
    let ev = eval::evaluate(&gt, &est, &EvalConfig { delta, failures })?;
    let m = &ev.metrics;
    println!("ivslam eval: {} vs {}", a.est.display(), a.gt.display());
    println!(
        "  poses {}   length {:.3} m   segments {}",
        m.poses,
        m.length_m,
        m.segments.len()
    );
    println!("  {:<28} {:>14}", "metric", "value");
    let rows: [(&str, String); 10] = [
        ("RPE pairs", format!("{}", m.pairs)),
        ("RPE delta", format!("{} {}", m.delta, m.delta_unit)),
        ("RPE trans RMSE [m]", format!("{:.6}", m.rpe_trans_rmse_m)),
        ("RPE trans [%]", format!("{:.4}", m.rpe_trans_pct)),
        ("RPE rot RMSE [deg]", format!("{:.6}", m.rpe_rot_rmse_deg)),
        ("RPE rot [deg/m]", format!("{:.6}", m.rpe_rot_deg_per_m)),
        ("APE SE(3) RMSE [m]", format!("{:.6}", m.ape_se3_rmse_m)),
        ("APE Sim(3) RMSE [m]", format!("{:.6}", m.ape_sim3_rmse_m)),
        ("failures", format!("{}", m.failures)),
        ("MDBF [m]", format!("{:.3}", m.mdbf_m)),
    ];
    for (k, v) in rows {
        println!("  {k:<28} {v:>14}");
    }
    if m.segments.len() > 1 {
        println!("  per segment: start..end  length[m]  pairs  rpe_trans_rmse[m]  ape_se3_rmse[m]");
        for s in &m.segments {
            println!(
                "    {:>5}..{:<5} {:>10.3} {:>6} {:>18.6} {:>16}",
                s.start,
                s.end,
                s.length_m,
                s.pairs,
                s.rpe_trans_m.rmse,
                s.ape_se3_m
                    .map_or("-".to_string(), |x| format!("{:.6}", x.rmse))
            );
        }
    }
    if let Some(p) = &a.json {
        let json = serde_json::to_string_pretty(m).context("serialise metrics")?;
        std::fs::write(p, json + "\n").with_context(|| format!("cannot write {}", p.display()))?;
    }
    if let Some(p) = &a.plot {
        let title = a
            .est
            .file_name()
            .map_or("estimate".into(), |n| n.to_string_lossy().into_owned());
        eval::plot::plot(&ev, &title, p)?;
    }
    Ok(())
}
