//! Replay: runs the core tracker over a stereo sequence on the host and writes what it did.
//!
//! Outputs in the chosen folder (see [`output`]): `trajectory.tum` (one line per frame with a
//! pose, dataset timestamps), `trajectory.kitti` (when every frame has a pose), `frames.csv`
//! (status, counts and the per-stage timing of every frame), `failures.csv` (failure events and
//! skipped frames), optionally `records.csv` (one line per matched feature, for label
//! generation), `metrics.json` (the `ivslam eval` fields when ground truth exists) and SVG plots.
//! Every per-frame file is flushed frame by frame, so a run that stops early keeps its output.
//!
//! Bad input never panics: a frame that cannot be read, whose right image differs in size from
//! the left, or whose timestamp does not increase is skipped, counted and named in
//! `failures.csv`; a bad calibration is an error before the first frame.

pub mod engine;
pub mod output;
pub mod pack;
pub mod plot;
pub mod timing;

use crate::dataset::{StereoSequence, Trajectory};
use crate::eval;
use anyhow::{bail, Context, Result};
use ivslam_core::camera::StereoCamera;
use ivslam_core::costmap::CostmapView;
use ivslam_core::geometry::Se3;
use ivslam_core::image::ImageView;
use ivslam_core::tracking::{Counts, FeatureRecord, Probe, Status, TrackError};
use output::{LineFile, Pose34};
use std::path::{Path, PathBuf};
use timing::{StageTimer, TimingLog, TimingSummary};

/// What the tracker reported for one frame, owned (preset-independent).
#[derive(Clone, Debug)]
pub struct FrameOut {
    /// Status.
    pub status: Status,
    /// `world_from_cam`, if posed.
    pub world_from_cam: Option<Se3<f32>>,
    /// Failure event at this frame.
    pub failure: bool,
    /// Became a keyframe.
    pub keyframe: bool,
    /// Counts.
    pub counts: Counts,
    /// Matched-feature records.
    pub records: Vec<FeatureRecord>,
}

/// A tracker of some preset behind one interface.
pub trait Engine: Send {
    /// Preset name.
    fn preset(&self) -> &'static str;
    /// Largest image the preset accepts.
    fn max_size(&self) -> (usize, usize);
    /// Tracks one frame.
    fn step(
        &mut self,
        left: &ImageView<'_>,
        right: &ImageView<'_>,
        t_ns: i64,
        costmap: Option<&CostmapView<'_>>,
        probe: &mut dyn Probe,
    ) -> std::result::Result<FrameOut, TrackError>;
    /// Tracker counters as `(name, value)`.
    fn stats(&self) -> Vec<(&'static str, u64)>;
}

/// Replay settings.
#[derive(Clone, Debug)]
pub struct Options {
    /// Output folder (created).
    pub out: PathBuf,
    /// Write `records.csv`.
    pub records: bool,
    /// Show a progress bar.
    pub progress: bool,
    /// Process at most this many frames.
    pub max_frames: Option<usize>,
    /// RPE pair distance; `None` chooses from the ground truth's length (see [`rpe_delta`]).
    pub rpe_delta: Option<eval::Delta>,
}

/// A frame skipped because of bad input.
#[derive(Clone, Debug, serde::Serialize)]
pub struct Skip {
    /// Frame index in the sequence.
    pub frame: usize,
    /// Why.
    pub reason: String,
}

/// What a replay produced.
#[derive(Clone, Debug, serde::Serialize)]
pub struct Summary {
    /// Sequence name.
    pub sequence: String,
    /// Preset.
    pub preset: String,
    /// Frames in the sequence (or the `max_frames` cap).
    pub frames: usize,
    /// Frames with a pose.
    pub posed: usize,
    /// Failure events.
    pub failures: usize,
    /// Skipped frames.
    pub skipped: Vec<Skip>,
    /// Trajectory `(t_ns, world_from_cam)` of posed frames.
    #[serde(skip)]
    pub trajectory: Vec<(i64, Pose34)>,
    /// Frame indices (into `trajectory`) after which a failure split the trajectory.
    #[serde(skip)]
    pub failure_at: Vec<usize>,
    /// Digest of the trajectory (FNV-1a over the f32 bits of every pose, see [`digest`]).
    pub trajectory_digest: String,
    /// Timing.
    pub timing: TimingSummary,
    /// Tracker counters.
    pub stats: Vec<(String, u64)>,
    /// Crop applied to fit the preset `(x0, y0, width, height)`, if any.
    pub crop: Option<(usize, usize, usize, usize)>,
    /// Evaluation against ground truth, when the sequence has it.
    pub metrics: Option<eval::Metrics>,
    /// Largest distance of any pose from the first, m (motion of a static sequence).
    pub max_excursion_m: f64,
    /// Failure timestamps, ns.
    pub failure_t_ns: Vec<i64>,
}

/// FNV-1a of the trajectory's f32 pose bits and timestamps (the determinism check).
pub fn digest(traj: &[(i64, Pose34)]) -> u64 {
    let mut d = ivslam_core::digest::Digest::new();
    for (t, p) in traj {
        d.bytes(&t.to_le_bytes());
        for r in p {
            for v in r {
                d.f32(*v as f32);
            }
        }
    }
    d.value()
}

/// The centred crop that fits `(w, h)` into `(max_w, max_h)`; `None` when it already fits.
pub fn crop_to_fit(
    w: usize,
    h: usize,
    max_w: usize,
    max_h: usize,
) -> Option<(usize, usize, usize, usize)> {
    if w <= max_w && h <= max_h {
        return None;
    }
    let cw = w.min(max_w);
    let ch = h.min(max_h);
    Some(((w - cw) / 2, (h - ch) / 2, cw, ch))
}

fn crop(img: &[u8], w: usize, c: (usize, usize, usize, usize)) -> Vec<u8> {
    let (x0, y0, cw, ch) = c;
    let mut out = Vec::with_capacity(cw * ch);
    for y in y0..y0 + ch {
        out.extend_from_slice(&img[y * w + x0..y * w + x0 + cw]);
    }
    out
}

/// The camera after a crop (principal point shifted).
pub fn cropped_camera(
    cam: &StereoCamera<f64>,
    c: Option<(usize, usize, usize, usize)>,
) -> Result<StereoCamera<f64>> {
    let (x0, y0) = c.map_or((0, 0), |c| (c.0, c.1));
    StereoCamera::new(
        cam.fx(),
        cam.fy(),
        cam.cx() - x0 as f64,
        cam.cy() - y0 as f64,
        cam.baseline_m(),
    )
    .map_err(|e| anyhow::anyhow!("bad calibration: {e}"))
}

fn ms(s: f64) -> String {
    format!("{:.3}", s * 1e3)
}

/// Runs a tracker of preset `preset` (`None`: the smallest that fits) over `seq`, writing the
/// outputs into `opts.out`. Images larger than the preset are centre-cropped (principal point
/// shifted, so the calibration stays exact).
pub fn replay(seq: &dyn StereoSequence, preset: Option<&str>, opts: &Options) -> Result<Summary> {
    std::fs::create_dir_all(&opts.out)
        .with_context(|| format!("cannot create output folder {}", opts.out.display()))?;
    let n = opts.max_frames.map_or(seq.len(), |m| m.min(seq.len()));
    if n == 0 {
        bail!("sequence {} has no frames", seq.name());
    }
    let cam = seq.camera();
    let (w0, h0) = seq.image_size();
    let (w0, h0) = (w0 as usize, h0 as usize);
    let preset = match preset {
        Some(p) => p.to_ascii_lowercase(),
        None => engine::auto_preset(w0, h0).to_string(),
    };
    let max_size = engine::preset_size(&preset)?;
    let crop_c = crop_to_fit(w0, h0, max_size.0, max_size.1);
    let cam = cropped_camera(&cam, crop_c)?;
    let mut engine = engine::make(&preset, &cam)?;
    let mut tum = LineFile::create(&opts.out, "trajectory.tum", "")?;
    let mut frames_csv = LineFile::create(&opts.out, "frames.csv", output::FRAMES_HEADER)?;
    let mut failures_csv = LineFile::create(&opts.out, "failures.csv", output::FAILURES_HEADER)?;
    let mut records_csv = if opts.records {
        Some(LineFile::create(
            &opts.out,
            "records.csv",
            output::RECORDS_HEADER,
        )?)
    } else {
        None
    };
    let bar = if opts.progress {
        let b = indicatif::ProgressBar::new(n as u64);
        b.set_style(
            indicatif::ProgressStyle::with_template(
                "{prefix} [{bar:40}] {pos}/{len} frames {elapsed_precise} eta {eta} {msg}",
            )
            .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar())
            .progress_chars("=> "),
        );
        b.set_prefix(seq.name());
        b
    } else {
        indicatif::ProgressBar::hidden()
    };

    let mut skipped = Vec::new();
    let mut failure_t_ns = Vec::new();
    let mut trajectory = Vec::new();
    let mut failure_at = Vec::new();
    let mut failures = 0;
    let mut timing = TimingLog::default();
    let mut timer = StageTimer::new();
    let mut counts = Vec::new();
    for i in 0..n {
        let frame = match seq.frame(i) {
            Ok(f) => f,
            Err(e) => {
                let reason = format!("{e:#}");
                failures_csv.line(&format!("{i},,skip,\"{}\"", reason.replace('"', "'")))?;
                skipped.push(Skip { frame: i, reason });
                bar.inc(1);
                continue;
            }
        };
        let t_ns = (frame.t_s * 1e9).round() as i64;
        let (fw, fh) = (frame.left.width() as usize, frame.left.height() as usize);
        let mut skip = |reason: String, failures_csv: &mut LineFile| -> Result<()> {
            failures_csv.line(&format!("{i},{t_ns},skip,\"{}\"", reason.replace('"', "'")))?;
            skipped.push(Skip { frame: i, reason });
            Ok(())
        };
        if (frame.right.width() as usize, frame.right.height() as usize) != (fw, fh) {
            skip(
                format!(
                    "right image is {}x{}, left is {fw}x{fh}",
                    frame.right.width(),
                    frame.right.height()
                ),
                &mut failures_csv,
            )?;
            bar.inc(1);
            continue;
        }
        if (fw, fh) != (w0, h0) {
            skip(
                format!("image is {fw}x{fh}, the sequence's is {w0}x{h0}"),
                &mut failures_csv,
            )?;
            bar.inc(1);
            continue;
        }
        let (lw, lh, l, r) = match crop_c {
            Some(c) => (
                c.2,
                c.3,
                crop(frame.left.as_raw(), fw, c),
                crop(frame.right.as_raw(), fw, c),
            ),
            None => (fw, fh, frame.left.into_raw(), frame.right.into_raw()),
        };
        let views = ImageView::packed(&l, lw, lh)
            .and_then(|a| ImageView::packed(&r, lw, lh).map(|b| (a, b)));
        let (lv, rv) = match views {
            Ok(v) => v,
            Err(e) => {
                skip(format!("image buffer: {e}"), &mut failures_csv)?;
                bar.inc(1);
                continue;
            }
        };
        timer.begin();
        let out = match engine.step(&lv, &rv, t_ns, None, &mut timer) {
            Ok(o) => o,
            Err(e) => {
                skip(format!("{e}"), &mut failures_csv)?;
                bar.inc(1);
                continue;
            }
        };
        let total = timer.total();
        timing.push(&timer, total);
        if out.failure {
            failures += 1;
            failure_at.push(trajectory.len());
            failure_t_ns.push(t_ns);
            failures_csv.line(&format!(
                "{i},{t_ns},failure,\"tracking lost ({} map matches, {} inliers)\"",
                out.counts.map_matches, out.counts.inliers
            ))?;
        }
        if let Some(p) = out.world_from_cam {
            let p34 = output::pose34(&p);
            tum.line(&output::tum_line(t_ns, &p34))?;
            trajectory.push((t_ns, p34));
        }
        let c = out.counts;
        counts.push((i, c));
        let st = timer.secs;
        frames_csv.line(&format!(
            "{i},{t_ns},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{}",
            out.status.as_str(),
            u8::from(out.failure),
            u8::from(out.keyframe),
            c.features,
            c.stereo,
            c.map_matches,
            c.inliers,
            c.map_points,
            c.keyframes,
            ms(st[0]),
            ms(st[1]),
            ms(st[2]),
            ms(st[3]),
            ms(st[4]),
            ms(st[5]),
            ms(total)
        ))?;
        if let Some(rc) = records_csv.as_mut() {
            for r in &out.records {
                rc.line(&format!(
                    "{i},{:.2},{:.2},{},{:.4},{},{},{}",
                    r.x,
                    r.y,
                    r.level,
                    r.chi2,
                    r.dof,
                    r.cost,
                    u8::from(r.inlier)
                ))?;
            }
        }
        bar.set_message(format!("{} failures", failures));
        bar.inc(1);
    }
    bar.finish_and_clear();
    if trajectory.len() == n {
        let poses: Vec<Pose34> = trajectory.iter().map(|t| t.1).collect();
        output::write_kitti(&opts.out, &poses)?;
    }
    let summary = Summary {
        sequence: seq.name(),
        preset: engine.preset().to_string(),
        frames: n,
        posed: trajectory.len(),
        failures,
        skipped,
        trajectory_digest: format!("{:#018x}", digest(&trajectory)),
        trajectory,
        failure_at,
        timing: timing.summary(),
        stats: engine
            .stats()
            .into_iter()
            .map(|(k, v)| (k.to_string(), v))
            .collect(),
        crop: crop_c,
        metrics: None,
        max_excursion_m: 0.0,
        failure_t_ns,
    };
    let mut summary = summary;
    summary.max_excursion_m = max_excursion(&summary.trajectory);
    if let Some(gt) = seq.ground_truth_trajectory() {
        match evaluate(&gt, &summary, opts.rpe_delta) {
            Ok(m) => summary.metrics = Some(m),
            Err(e) => eprintln!("warning: no metrics for {}: {e:#}", seq.name()),
        }
    }
    let gt34 = seq.ground_truth().map(|g| {
        g.iter()
            .map(|(t, p)| ((t * 1e9).round() as i64, se3_f64_to_34(p)))
            .collect::<Vec<_>>()
    });
    write_plots(&opts.out, &summary, gt34.as_deref())?;
    write_counts_plot(&opts.out, &summary.sequence, &counts)?;
    let mpath = opts.out.join("metrics.json");
    std::fs::write(&mpath, serde_json::to_string_pretty(&summary)?)
        .with_context(|| format!("cannot write {}", mpath.display()))?;
    Ok(summary)
}

/// Positions relative to the first pose, as (x, z) of the first camera frame.
fn top_view(traj: &[(i64, Pose34)]) -> Vec<Option<(f64, f64)>> {
    let Some(first) = traj.first() else {
        return Vec::new();
    };
    let r0 = nalgebra::Matrix3::from_fn(|i, j| first.1[i][j]);
    let t0 = nalgebra::Vector3::new(first.1[0][3], first.1[1][3], first.1[2][3]);
    traj.iter()
        .map(|(_, p)| {
            let t = nalgebra::Vector3::new(p[0][3], p[1][3], p[2][3]);
            let rel = r0.transpose() * (t - t0);
            Some((rel.x, rel.z))
        })
        .collect()
}

/// Writes `trajectory.svg` (top view, with ground truth when given) and `counts.svg`.
pub fn write_plots(dir: &Path, s: &Summary, gt: Option<&[(i64, Pose34)]>) -> Result<()> {
    let mut est = top_view(&s.trajectory);
    // Break the line at failures (segments are separate trajectories).
    let mut markers = Vec::new();
    for &k in &s.failure_at {
        if let Some(Some(p)) = est.get(k) {
            markers.push(*p);
        }
        if k > 0 && k <= est.len() {
            est.insert(k, None);
        }
    }
    let gt_pts = gt.map(top_view).unwrap_or_default();
    let mut series = vec![plot::Series {
        label: "estimate",
        colour: "#0063c6",
        points: &est,
    }];
    if !gt_pts.is_empty() {
        series.push(plot::Series {
            label: "ground truth",
            colour: "#333333",
            points: &gt_pts,
        });
    }
    let svg = plot::line_plot(
        &format!("{} — trajectory (top view)", s.sequence),
        "x [m] (first camera frame)",
        "z [m] (forward)",
        &series,
        &markers,
        true,
    );
    let p = dir.join("trajectory.svg");
    std::fs::write(&p, svg).with_context(|| format!("cannot write {}", p.display()))?;
    Ok(())
}

/// Writes the per-frame counts plot from the frames' counts.
pub fn write_counts_plot(dir: &Path, name: &str, counts: &[(usize, Counts)]) -> Result<()> {
    let f: Vec<_> = counts
        .iter()
        .map(|(i, c)| Some((*i as f64, f64::from(c.features))))
        .collect();
    let st: Vec<_> = counts
        .iter()
        .map(|(i, c)| Some((*i as f64, f64::from(c.stereo))))
        .collect();
    let inl: Vec<_> = counts
        .iter()
        .map(|(i, c)| Some((*i as f64, f64::from(c.inliers))))
        .collect();
    let svg = plot::line_plot(
        &format!("{name} — features per frame"),
        "frame",
        "count",
        &[
            plot::Series {
                label: "keypoints",
                colour: "#888888",
                points: &f,
            },
            plot::Series {
                label: "stereo matches",
                colour: "#2a9d2a",
                points: &st,
            },
            plot::Series {
                label: "pose inliers",
                colour: "#0063c6",
                points: &inl,
            },
        ],
        &[],
        false,
    );
    let p = dir.join("counts.svg");
    std::fs::write(&p, svg).with_context(|| format!("cannot write {}", p.display()))
}

fn se3_f64_to_34(p: &Se3<f64>) -> Pose34 {
    let r = p.rot.matrix();
    let mut m = [[0.0; 4]; 3];
    for (i, row) in m.iter_mut().enumerate() {
        for (j, v) in row.iter_mut().take(3).enumerate() {
            *v = r[(i, j)];
        }
        row[3] = p.trans[i];
    }
    m
}

/// Largest distance of a pose from the first pose, m.
pub fn max_excursion(traj: &[(i64, Pose34)]) -> f64 {
    let Some(first) = traj.first() else {
        return 0.0;
    };
    traj.iter()
        .map(|(_, p)| {
            let d: f64 = (0..3).map(|k| (p[k][3] - first.1[k][3]).powi(2)).sum();
            d.sqrt()
        })
        .fold(0.0, f64::max)
}

/// The estimate as an evaluation trajectory (seconds, `world_from_cam`).
pub fn estimate_trajectory(traj: &[(i64, Pose34)]) -> Trajectory {
    let mut t = Trajectory::default();
    for (ns, p) in traj {
        t.stamps.push(*ns as f64 * 1e-9);
        t.poses.push(crate::dataset::Pose {
            r: nalgebra::Matrix3::from_fn(|i, j| p[i][j]),
            t: nalgebra::Vector3::new(p[0][3], p[1][3], p[2][3]),
        });
    }
    t
}

/// The RPE pair distance for a ground truth of `length_m`: 10 m pairs from 50 m of travel
/// (KITTI-like), 1 m pairs from 5 m (EuRoC's protocol), else every 10th frame.
pub fn rpe_delta(length_m: f64) -> eval::Delta {
    if length_m >= 50.0 {
        eval::Delta::Meters(10.0)
    } else if length_m >= 5.0 {
        eval::Delta::Meters(1.0)
    } else {
        eval::Delta::Frames(10)
    }
}

/// Evaluates a replay against `gt` with failure segments (the `ivslam eval` figures).
pub fn evaluate(gt: &Trajectory, s: &Summary, delta: Option<eval::Delta>) -> Result<eval::Metrics> {
    let est = estimate_trajectory(&s.trajectory);
    let (g, e) = eval::associate(gt, &est, crate::dataset::GT_ASSOCIATION_MAX_DIFF_S)?;
    let delta = delta.unwrap_or_else(|| rpe_delta(g.path_length()));
    let cfg = eval::EvalConfig {
        delta,
        failures: s.failure_t_ns.iter().map(|&t| t as f64 * 1e-9).collect(),
    };
    Ok(eval::evaluate(&g, &e, &cfg)?.metrics)
}
