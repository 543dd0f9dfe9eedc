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

pub mod output;
pub mod plot;
pub mod timing;

use anyhow::{bail, Context, Result};
use ivslam_core::camera::StereoCamera;
use ivslam_core::geometry::Se3;
use ivslam_core::image::ImageView;
use ivslam_core::tracking::{Counts, FeatureRecord, Status, TrackError};
use output::{LineFile, Pose34};
use std::path::{Path, PathBuf};
use timing::{StageTimer, TimingLog, TimingSummary};

/// One stereo frame as loaded from a dataset (8-bit, rectified).
pub struct StereoFrame {
    /// Timestamp, ns.
    pub t_ns: i64,
    /// Left image width, px.
    pub width: usize,
    /// Left image height, px.
    pub height: usize,
    /// Left image, packed rows.
    pub left: Vec<u8>,
    /// Right image width, px.
    pub right_width: usize,
    /// Right image height, px.
    pub right_height: usize,
    /// Right image, packed rows.
    pub right: Vec<u8>,
}

/// A stereo sequence the replay can read.
pub trait Sequence {
    /// Name for messages.
    fn name(&self) -> String;
    /// Number of frames.
    fn len(&self) -> usize;
    /// Whether there are no frames.
    fn is_empty(&self) -> bool {
        self.len() == 0
    }
    /// The rectified stereo camera (level-0 intrinsics of the loaded images).
    fn camera(&self) -> Result<StereoCamera<f64>>;
    /// Loads frame `i` (errors name the file).
    fn load(&mut self, i: usize) -> Result<StereoFrame>;
    /// Ground truth `(t_ns, world_from_cam)` of the left camera, if any.
    fn ground_truth(&self) -> Option<Vec<(i64, Pose34)>>;
}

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
        probe: &mut StageTimer,
    ) -> std::result::Result<FrameOut, TrackError>;
    /// Tracker counters as `(name, value)`.
    fn stats(&self) -> Vec<(&'static str, u64)>;
}

/// Builds the engine for the (possibly cropped) camera.
pub type EngineFactory<'a> = dyn FnMut(&StereoCamera<f64>) -> Result<Box<dyn Engine>> + 'a;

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

/// Runs `engine` over `seq`, writing the outputs into `opts.out`.
///
/// `make_engine` receives the (possibly cropped) camera; a crop is applied when the images are
/// larger than the preset (centred, principal point shifted, so the calibration stays exact).
pub fn replay(
    seq: &mut dyn Sequence,
    make_engine: &mut EngineFactory<'_>,
    max_size: (usize, usize),
    opts: &Options,
) -> Result<Summary> {
    std::fs::create_dir_all(&opts.out)
        .with_context(|| format!("cannot create output folder {}", opts.out.display()))?;
    let n = opts.max_frames.map_or(seq.len(), |m| m.min(seq.len()));
    if n == 0 {
        bail!("sequence {} has no frames", seq.name());
    }
    let cam = seq
        .camera()
        .with_context(|| format!("calibration of {}", seq.name()))?;
    // Size from the first readable frame decides the crop.
    let mut first: Option<(usize, StereoFrame)> = None;
    let mut early_skips = Vec::new();
    for i in 0..n {
        match seq.load(i) {
            Ok(f) => {
                first = Some((i, f));
                break;
            }
            Err(e) => early_skips.push(Skip {
                frame: i,
                reason: format!("{e:#}"),
            }),
        }
    }
    let Some((first_i, first_f)) = first else {
        bail!(
            "no frame of {} could be read (first error: {})",
            seq.name(),
            early_skips
                .first()
                .map_or(String::new(), |s| s.reason.clone())
        );
    };
    let crop_c = crop_to_fit(first_f.width, first_f.height, max_size.0, max_size.1);
    let cam = cropped_camera(&cam, crop_c)?;
    let mut engine = make_engine(&cam)?;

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
    for s in &early_skips {
        failures_csv.line(&format!(
            "{},,skip,\"{}\"",
            s.frame,
            s.reason.replace('"', "'")
        ))?;
    }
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
    bar.set_position(first_i as u64);

    let mut skipped = early_skips;
    let mut trajectory = Vec::new();
    let mut failure_at = Vec::new();
    let mut failures = 0;
    let mut timing = TimingLog::default();
    let mut timer = StageTimer::new();
    let mut counts = Vec::new();
    let mut pending = Some((first_i, first_f));
    for i in first_i..n {
        let frame = match pending.take() {
            Some((_, f)) => Ok(f),
            None => seq.load(i),
        };
        let frame = match frame {
            Ok(f) => f,
            Err(e) => {
                let reason = format!("{e:#}");
                failures_csv.line(&format!("{i},,skip,\"{}\"", reason.replace('"', "'")))?;
                skipped.push(Skip { frame: i, reason });
                bar.inc(1);
                continue;
            }
        };
        let mut skip = |reason: String, failures_csv: &mut LineFile| -> Result<()> {
            failures_csv.line(&format!("{i},{},skip,\"{}\"", frame.t_ns, reason))?;
            skipped.push(Skip { frame: i, reason });
            Ok(())
        };
        if frame.right_width != frame.width || frame.right_height != frame.height {
            skip(
                format!(
                    "right image is {}x{}, left is {}x{}",
                    frame.right_width, frame.right_height, frame.width, frame.height
                ),
                &mut failures_csv,
            )?;
            bar.inc(1);
            continue;
        }
        let (lw, lh, l, r) = match crop_c {
            Some(c) if frame.width >= c.0 + c.2 && frame.height >= c.1 + c.3 => (
                c.2,
                c.3,
                crop(&frame.left, frame.width, c),
                crop(&frame.right, frame.width, c),
            ),
            Some(_) => {
                skip(
                    format!(
                        "image {}x{} is smaller than the first frame's",
                        frame.width, frame.height
                    ),
                    &mut failures_csv,
                )?;
                bar.inc(1);
                continue;
            }
            None => (frame.width, frame.height, frame.left, frame.right),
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
        let out = match engine.step(&lv, &rv, frame.t_ns, &mut timer) {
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
            failures_csv.line(&format!(
                "{i},{},failure,\"tracking lost ({} map matches, {} inliers)\"",
                frame.t_ns, out.counts.map_matches, out.counts.inliers
            ))?;
        }
        if let Some(p) = out.world_from_cam {
            let p34 = output::pose34(&p);
            tum.line(&output::tum_line(frame.t_ns, &p34))?;
            trajectory.push((frame.t_ns, p34));
        }
        let c = out.counts;
        counts.push((i, c));
        let st = timer.secs;
        frames_csv.line(&format!(
            "{i},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{}",
            frame.t_ns,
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
    };
    write_plots(&opts.out, &summary, seq.ground_truth().as_deref())?;
    write_counts_plot(&opts.out, &summary.sequence, &counts)?;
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
