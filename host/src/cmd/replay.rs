//! `ivslam replay`: run the stereo tracker over a dataset and write what it did.

use crate::dataset;
use crate::eval::Delta;
use crate::replay::{self, Options, Summary};
use anyhow::{bail, Context, Result};
use std::path::PathBuf;

/// Arguments of `ivslam replay`.
///
/// Runs the core tracker (ORB-SLAM2-style stereo tracking, fixed memory, one thread,
/// deterministic) over every frame and writes into --out: trajectory.tum (one line per frame
/// with a pose, dataset timestamps), trajectory.kitti (only when every frame has a pose),
/// frames.csv (status, counts, per-stage ms), failures.csv (failure events and skipped frames),
/// metrics.json (RPE/APE/failures/MDBF as `ivslam eval` when the dataset has ground truth),
/// trajectory.svg and counts.svg; with --records also records.csv (one line per matched
/// feature: pixel, level, final χ², dof, cost). Unreadable frames are skipped and listed;
/// per-frame files are flushed as the run goes, so an interrupted run keeps its output.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// The sequence: kitti:DIR, euroc:DIR, euroc:DIR#gt=FILE, or a folder whose layout is
    /// recognised (ivslam synth writes the KITTI layout).
    #[arg(long)]
    pub dataset: String,
    /// Memory preset: qvga, vga or kitti (default: the smallest that holds the images; larger
    /// images are centre-cropped to the preset).
    #[arg(long)]
    pub preset: Option<String>,
    /// Introspection model (costmap network) — not available yet in this build.
    #[arg(long)]
    pub model: Option<PathBuf>,
    /// Output folder (created).
    #[arg(long)]
    pub out: PathBuf,
    /// Also write records.csv (per matched feature, for label generation).
    #[arg(long)]
    pub records: bool,
    /// Process only the first N frames.
    #[arg(long)]
    pub max_frames: Option<usize>,
    /// RPE pair distance in metres (default: 10 m from 50 m of travel, 1 m from 5 m, else 10
    /// frames).
    #[arg(long)]
    pub rpe_delta_m: Option<f64>,
    /// No progress bar.
    #[arg(long)]
    pub quiet: bool,
}

/// One line of the metrics table.
pub fn table_row(s: &Summary) -> String {
    match &s.metrics {
        Some(m) => format!(
            "{:<28} {:>6} {:>6} {:>5} {:>8.1} {:>9} {:>8.3} {:>9.3} {:>8.3} {:>8.2}",
            s.sequence,
            s.frames,
            s.posed,
            s.failures,
            m.length_m,
            if s.failures == 0 {
                format!(">{:.0}", m.mdbf_m)
            } else {
                format!("{:.1}", m.mdbf_m)
            },
            m.rpe_trans_pct,
            m.rpe_rot_deg_per_m,
            m.ape_se3_rmse_m,
            s.timing.median_ms
        ),
        None => format!(
            "{:<28} {:>6} {:>6} {:>5} {:>8} {:>9} {:>8} {:>9} {:>8} {:>8.2}",
            s.sequence, s.frames, s.posed, s.failures, "-", "-", "-", "-", "-", s.timing.median_ms
        ),
    }
}

/// Header of the metrics table.
pub const TABLE_HEADER: &str = "sequence                     frames  posed fails  dist[m]  MDBF[m]  RPE_t[%] RPE_r[°/m]  ATE[m]   ms/frm";

/// Runs `ivslam replay`.
pub fn run(a: &Args) -> Result<()> {
    if let Some(m) = &a.model {
        bail!(
            "--model {}: the costmap network runtime is not part of this build yet; replay runs the baseline without --model",
            m.display()
        );
    }
    let seq = dataset::open(&a.dataset).with_context(|| format!("cannot open {}", a.dataset))?;
    let opts = Options {
        out: a.out.clone(),
        records: a.records,
        progress: !a.quiet,
        max_frames: a.max_frames,
        rpe_delta: a.rpe_delta_m.map(Delta::Meters),
    };
    let s = replay::replay(seq.as_ref(), a.preset.as_deref(), &opts)?;
    print_summary(&s, &a.out);
    Ok(())
}

/// Prints what a replay did.
pub fn print_summary(s: &Summary, out: &std::path::Path) {
    println!("{TABLE_HEADER}");
    println!("{}", table_row(s));
    println!(
        "preset {}{}, {} skipped frames, trajectory digest {}",
        s.preset,
        s.crop
            .map(|c| format!(" (centre crop {}x{} at {},{})", c.2, c.3, c.0, c.1))
            .unwrap_or_default(),
        s.skipped.len(),
        s.trajectory_digest
    );
    let st: Vec<String> = s
        .timing
        .stage_mean_ms
        .iter()
        .map(|(k, v)| format!("{k} {v:.2}"))
        .collect();
    println!(
        "time per frame: median {:.2} ms, mean {:.2} ms; stages (mean ms): {}",
        s.timing.median_ms,
        s.timing.mean_ms,
        st.join(", ")
    );
    for sk in s.skipped.iter().take(5) {
        println!("skipped frame {}: {}", sk.frame, sk.reason);
    }
    println!("outputs in {}", out.display());
}
