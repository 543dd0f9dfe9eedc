//! Bundle-adjustment problems in the plain-text format of `shared/data/ba/README.md`, solved by
//! the core's sliding-window BA (the same algorithm the robot runs, with a larger capacity).
//!
//! Format (one record a line, `#` comments): `camera fx fy cx cy bf`, `counts K N M`,
//! `pose i a0 a1 a2 t0 t1 t2 gt g0..g5` (T_cw as angle-axis + translation, initial then truth),
//! `point j x y z gt gx gy gz`, `obs i j octave uL v uR delta outlier`. Pose 0 is the gauge
//! (held fixed). The residual is `(1/1.2^octave)·(π − z)`, so an observation's information is
//! `1.2^(−2·octave)` and `delta` is its Huber threshold on that whitened norm — exactly the
//! core's `WindowObservation` with `huber_delta = delta`. The `outlier` column is ground truth
//! for reporting; the solver never reads it.

use anyhow::{bail, ensure, Context, Result};
use ivslam_core::ba::observation::inv_sigma2_for_level;
use ivslam_core::ba::{Measurement, WindowBa, WindowConfig, WindowObservation, WindowStats};
use ivslam_core::camera::StereoCamera;
use ivslam_core::geometry::{Se3, So3};
use ivslam_core::math::Real;
use nalgebra::Vector3;
use std::path::Path;

/// Keyframe slots of the host solver.
pub const HOST_BA_KEYFRAMES: usize = 64;
/// Point capacity of the host solver.
pub const HOST_BA_POINTS: usize = 1 << 16;
/// Observation capacity of the host solver.
pub const HOST_BA_OBSERVATIONS: usize = 1 << 19;

/// The host's BA: the core's [`WindowBa`] with room for offline problems.
pub type HostBa<T> = WindowBa<T, HOST_BA_KEYFRAMES, HOST_BA_POINTS, HOST_BA_OBSERVATIONS>;

/// One pose record.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PoseRecord {
    /// Initial T_cw: angle-axis (3), translation (3).
    pub init: [f64; 6],
    /// Ground truth, same form.
    pub truth: [f64; 6],
}

/// One point record.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PointRecord {
    /// Initial estimate, world frame, m.
    pub init: [f64; 3],
    /// Ground truth.
    pub truth: [f64; 3],
}

/// One observation record.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ObsRecord {
    /// Keyframe index.
    pub keyframe: u16,
    /// Point index.
    pub point: u32,
    /// Pyramid level.
    pub octave: u8,
    /// `(u_l, v, u_r)`, px.
    pub uv: [f64; 3],
    /// Huber threshold on the whitened norm.
    pub delta: f64,
    /// Ground-truth gross-outlier label (reporting only).
    pub outlier: bool,
}

/// A parsed problem.
#[derive(Clone, Debug, PartialEq)]
pub struct Problem {
    /// `fx fy cx cy bf`.
    pub camera: [f64; 5],
    /// Poses; pose 0 is fixed.
    pub poses: Vec<PoseRecord>,
    /// Points.
    pub points: Vec<PointRecord>,
    /// Observations.
    pub observations: Vec<ObsRecord>,
}

fn floats<const N: usize>(it: &mut std::str::SplitWhitespace<'_>, what: &str) -> Result<[f64; N]> {
    let mut out = [0.0; N];
    for (i, v) in out.iter_mut().enumerate() {
        let tok = it
            .next()
            .with_context(|| format!("{what}: value {} of {N} missing", i + 1))?;
        *v = tok
            .parse::<f64>()
            .with_context(|| format!("{what}: '{tok}' is not a number"))?;
        ensure!(v.is_finite(), "{what}: '{tok}' is not finite");
    }
    Ok(out)
}

fn int<T: std::str::FromStr>(it: &mut std::str::SplitWhitespace<'_>, what: &str) -> Result<T> {
    let tok = it.next().with_context(|| format!("{what} missing"))?;
    tok.parse::<T>()
        .ok()
        .with_context(|| format!("{what}: '{tok}' is not a valid index"))
}

fn keyword(it: &mut std::str::SplitWhitespace<'_>, expected: &str) -> Result<()> {
    match it.next() {
        Some(k) if k == expected => Ok(()),
        other => bail!("expected '{expected}', found {other:?}"),
    }
}

impl Problem {
    /// Parses the text of a problem file.
    pub fn parse(text: &str) -> Result<Self> {
        let mut camera = None;
        let mut counts: Option<(usize, usize, usize)> = None;
        let mut poses: Vec<Option<PoseRecord>> = Vec::new();
        let mut points: Vec<Option<PointRecord>> = Vec::new();
        let mut observations = Vec::new();
        for (n, line) in text.lines().enumerate() {
            let line_no = n + 1;
            let line = line.trim();
            if line.is_empty() || line.starts_with('#') {
                continue;
            }
            let mut it = line.split_whitespace();
            let kind = it.next().unwrap_or_default();
            let r: Result<()> = (|| {
                match kind {
                    "camera" => {
                        let c = floats::<5>(&mut it, "camera")?;
                        ensure!(
                            c[0] > 0.0 && c[1] > 0.0 && c[4] > 0.0,
                            "fx, fy, bf must be positive"
                        );
                        camera = Some(c);
                    }
                    "counts" => {
                        let k: usize = int(&mut it, "keyframe count")?;
                        let p: usize = int(&mut it, "point count")?;
                        let m: usize = int(&mut it, "observation count")?;
                        ensure!(
                            k <= HOST_BA_KEYFRAMES,
                            "{k} keyframes: this tool holds at most {HOST_BA_KEYFRAMES}"
                        );
                        ensure!(
                            p <= HOST_BA_POINTS,
                            "{p} points: this tool holds at most {HOST_BA_POINTS}"
                        );
                        ensure!(
                            m <= HOST_BA_OBSERVATIONS,
                            "{m} observations: this tool holds at most {HOST_BA_OBSERVATIONS}"
                        );
                        counts = Some((k, p, m));
                        poses = vec![None; k];
                        points = vec![None; p];
                        observations.reserve(m);
                    }
                    "pose" => {
                        ensure!(counts.is_some(), "'pose' before 'counts'");
                        let i: usize = int(&mut it, "pose index")?;
                        let init = floats::<6>(&mut it, "pose")?;
                        keyword(&mut it, "gt")?;
                        let truth = floats::<6>(&mut it, "pose ground truth")?;
                        let slot = poses
                            .get_mut(i)
                            .with_context(|| format!("pose index {i} out of range"))?;
                        ensure!(slot.is_none(), "pose {i} given twice");
                        *slot = Some(PoseRecord { init, truth });
                    }
                    "point" => {
                        ensure!(counts.is_some(), "'point' before 'counts'");
                        let j: usize = int(&mut it, "point index")?;
                        let init = floats::<3>(&mut it, "point")?;
                        keyword(&mut it, "gt")?;
                        let truth = floats::<3>(&mut it, "point ground truth")?;
                        let slot = points
                            .get_mut(j)
                            .with_context(|| format!("point index {j} out of range"))?;
                        ensure!(slot.is_none(), "point {j} given twice");
                        *slot = Some(PointRecord { init, truth });
                    }
                    "obs" => {
                        let (k, p, _) = counts.context("'obs' before 'counts'")?;
                        let keyframe: u16 = int(&mut it, "keyframe index")?;
                        let point: u32 = int(&mut it, "point index")?;
                        let octave: u8 = int(&mut it, "octave")?;
                        ensure!(
                            usize::from(keyframe) < k,
                            "keyframe index {keyframe} out of range"
                        );
                        ensure!((point as usize) < p, "point index {point} out of range");
                        ensure!(octave < 32, "octave {octave} out of range");
                        let v = floats::<4>(&mut it, "observation")?;
                        ensure!(v[3] >= 0.0, "negative Huber threshold {}", v[3]);
                        let outlier: u8 = int(&mut it, "outlier flag")?;
                        observations.push(ObsRecord {
                            keyframe,
                            point,
                            octave,
                            uv: [v[0], v[1], v[2]],
                            delta: v[3],
                            outlier: outlier != 0,
                        });
                    }
                    other => bail!("unknown record '{other}'"),
                }
                ensure!(it.next().is_none(), "trailing values");
                Ok(())
            })();
            r.with_context(|| format!("line {line_no}"))?;
        }
        let camera = camera.context("no 'camera' line")?;
        let (_, _, m) = counts.context("no 'counts' line")?;
        ensure!(
            observations.len() == m,
            "'counts' announces {m} observations, found {}",
            observations.len()
        );
        let poses = poses
            .into_iter()
            .enumerate()
            .map(|(i, p)| p.with_context(|| format!("pose {i} missing")))
            .collect::<Result<Vec<_>>>()?;
        let points = points
            .into_iter()
            .enumerate()
            .map(|(j, p)| p.with_context(|| format!("point {j} missing")))
            .collect::<Result<Vec<_>>>()?;
        ensure!(!poses.is_empty(), "no keyframes");
        Ok(Self {
            camera,
            poses,
            points,
            observations,
        })
    }

    /// Reads and parses a problem file.
    pub fn load(path: &Path) -> Result<Self> {
        let text = std::fs::read_to_string(path)
            .with_context(|| format!("cannot read {}", path.display()))?;
        Self::parse(&text).with_context(|| format!("{}", path.display()))
    }

    /// The stereo camera (`baseline = bf / fx`).
    pub fn camera<T: Real>(&self) -> Result<StereoCamera<T>> {
        let [fx, fy, cx, cy, bf] = self.camera;
        StereoCamera::new(
            T::lit(fx),
            T::lit(fy),
            T::lit(cx),
            T::lit(cy),
            T::lit(bf / fx),
        )
        .map_err(|e| anyhow::anyhow!("camera: {e}"))
    }

    /// Loads the problem (initial values) into `ba`, pose 0 fixed.
    pub fn fill<T: Real>(&self, ba: &mut HostBa<T>) -> Result<()> {
        ba.clear();
        for (i, p) in self.poses.iter().enumerate() {
            ba.add_keyframe(se3_from_record(&p.init), i == 0)
                .with_context(|| format!("pose {i}"))?;
        }
        for (j, p) in self.points.iter().enumerate() {
            ba.add_point(Vector3::new(
                T::lit(p.init[0]),
                T::lit(p.init[1]),
                T::lit(p.init[2]),
            ))
            .with_context(|| format!("point {j}"))?;
        }
        for (n, o) in self.observations.iter().enumerate() {
            ba.add_observation(WindowObservation {
                keyframe: o.keyframe,
                point: o.point,
                measurement: Measurement::Stereo {
                    u_l: T::lit(o.uv[0]),
                    v: T::lit(o.uv[1]),
                    u_r: T::lit(o.uv[2]),
                },
                inv_sigma2: inv_sigma2_for_level(o.octave),
                huber_delta: T::lit(o.delta),
            })
            .with_context(|| format!("observation {n}"))?;
        }
        Ok(())
    }
}

/// T_cw from angle-axis + translation.
pub fn se3_from_record<T: Real>(r: &[f64; 6]) -> Se3<T> {
    let w = Vector3::new(T::lit(r[0]), T::lit(r[1]), T::lit(r[2]));
    Se3::new(
        So3::exp(&w),
        Vector3::new(T::lit(r[3]), T::lit(r[4]), T::lit(r[5])),
    )
}

/// Errors against the ground truth.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct Accuracy {
    /// RMS rotation error of the free poses, degrees.
    pub rotation_rms_deg: f64,
    /// RMS camera-centre error of the free poses, m.
    pub position_rms_m: f64,
    /// RMS point error, m.
    pub point_rms_m: f64,
    /// Median point error, m.
    pub point_median_m: f64,
}

/// Accuracy of poses (`cam_from_world`) and points against the problem's truth.
pub fn accuracy(problem: &Problem, poses: &[Se3<f64>], points: &[Vector3<f64>]) -> Accuracy {
    let (mut rot, mut pos, mut n) = (0.0, 0.0, 0usize);
    for (i, (p, rec)) in poses.iter().zip(&problem.poses).enumerate() {
        if i == 0 {
            continue;
        }
        let gt: Se3<f64> = se3_from_record(&rec.truth);
        let d = (p.rot * gt.rot.inverse()).log();
        rot += d.norm_squared();
        pos += (p.inverse().trans - gt.inverse().trans).norm_squared();
        n += 1;
    }
    let mut errs: Vec<f64> = points
        .iter()
        .zip(&problem.points)
        .map(|(p, rec)| (p - Vector3::from(rec.truth)).norm())
        .collect();
    let point_rms_m = (errs.iter().map(|e| e * e).sum::<f64>() / errs.len().max(1) as f64).sqrt();
    errs.sort_by(f64::total_cmp);
    let point_median_m = errs.get(errs.len() / 2).copied().unwrap_or(0.0);
    let n = n.max(1) as f64;
    Accuracy {
        rotation_rms_deg: (rot / n).sqrt().to_degrees(),
        position_rms_m: (pos / n).sqrt(),
        point_rms_m,
        point_median_m,
    }
}

/// What a solve produced.
#[derive(Clone, Debug)]
pub struct Solution {
    /// Solver counters (costs in ½Σρ).
    pub stats: WindowStats,
    /// Wall time of `solve` alone, seconds.
    pub solve_seconds: f64,
    /// Final poses (cast to f64).
    pub poses: Vec<Se3<f64>>,
    /// Final points (cast to f64).
    pub points: Vec<Vector3<f64>>,
    /// Final χ² gate flags.
    pub outliers: Vec<bool>,
}

/// Solves `problem` in precision `T` with `config` (on the caller's thread; the solver must
/// already be allocated: see [`crate::stack::boxed`]).
pub fn solve<T: Real>(
    problem: &Problem,
    ba: &mut HostBa<T>,
    config: &WindowConfig<T>,
) -> Result<Solution> {
    let camera = problem.camera::<T>()?;
    problem.fill(ba)?;
    let t0 = std::time::Instant::now();
    let stats = ba.solve(&camera, config).context("bundle adjustment")?;
    let solve_seconds = t0.elapsed().as_secs_f64();
    Ok(Solution {
        stats,
        solve_seconds,
        poses: ba
            .keyframes()
            .iter()
            .map(|k| k.cam_from_world.cast())
            .collect(),
        points: ba.points().iter().map(|p| p.map(|x| x.to_f64())).collect(),
        outliers: ba.outliers().to_vec(),
    })
}

/// Floating-point precision of a solve.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Precision {
    /// Single (what a Cortex-M7's FPU computes).
    F32,
    /// Double.
    F64,
}

/// Which iteration schedule to run.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Schedule {
    /// The robust cost to convergence with Ceres' tolerances, at most this many iterations
    /// ([`WindowConfig::converge`]).
    Converge(u32),
    /// ORB-SLAM2's local-BA schedule: 5 robust, outlier removal, 10 plain
    /// ([`WindowConfig::default`]).
    OrbSlam2,
}

impl Schedule {
    fn config<T: Real>(self) -> WindowConfig<T> {
        match self {
            Self::Converge(n) => WindowConfig::converge(n),
            Self::OrbSlam2 => WindowConfig::default(),
        }
    }
}

/// Solves `problem` under `schedule` on a large-stack thread with a freshly allocated
/// [`HostBa`].
pub fn solve_problem(
    problem: &Problem,
    schedule: Schedule,
    precision: Precision,
) -> Result<Solution> {
    let p = problem.clone();
    crate::stack::with_core_stack(move || match precision {
        Precision::F32 => {
            let mut ba = Box::new(HostBa::<f32>::new());
            solve(&p, &mut ba, &schedule.config())
        }
        Precision::F64 => {
            let mut ba = Box::new(HostBa::<f64>::new());
            solve(&p, &mut ba, &schedule.config())
        }
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    const TINY: &str = "# comment\ncamera 500 500 320 240 50\ncounts 2 1 2\n\
        pose 0 0 0 0 0 0 0 gt 0 0 0 0 0 0\npose 1 0 0 0 -1 0 0 gt 0 0 0 -1 0 0\n\
        point 0 0 0 10 gt 0 0 10\nobs 0 0 0 320 240 315 1 0\nobs 1 0 1 270 240 265 2 1\n";

    #[test]
    fn parses_and_rejects_with_line_numbers() {
        let p = Problem::parse(TINY).unwrap();
        assert_eq!(p.poses.len(), 2);
        assert_eq!(p.observations[1].octave, 1);
        assert!(p.observations[1].outlier);
        let bad = TINY.replace("obs 1 0 1", "obs 5 0 1");
        let e = format!("{:#}", Problem::parse(&bad).unwrap_err());
        assert!(e.contains("line 8") && e.contains("out of range"), "{e}");
        let bad = TINY.replace("315 1 0", "nan 1 0");
        assert!(Problem::parse(&bad).is_err());
        let short = TINY.replace("counts 2 1 2", "counts 2 1 3");
        assert!(format!("{:#}", Problem::parse(&short).unwrap_err()).contains("announces"));
        assert!(Problem::parse("camera 1 1 1 1 1\n").is_err());
    }
}
