//! Trajectories: timestamped poses `world_from_cam`, read and written in the TUM, KITTI and
//! EuRoC ground-truth formats.
//!
//! Poses are kept exactly as read ([`Pose`] holds the raw 3×3 matrix, not re-orthonormalised), as
//! evo does: this is what makes [`crate::eval`] reproduce evo's numbers to the last digit.
//! Quaternions are turned into matrices with evo's formula (`transformations.quaternion_matrix`,
//! which normalises the quaternion).
//!
//! Formats:
//! - TUM: `t tx ty tz qx qy qz qw` per line (seconds; separators spaces or commas; `#` comments).
//! - KITTI: 12 numbers per line, the row-major 3×4 matrix `[R | t]`; no timestamps (frame index,
//!   or a separate `times.txt`).
//! - EuRoC ground truth CSV: `t_ns, px, py, pz, qw, qx, qy, qz, ...` (extra columns ignored).

use super::text::{
    expect_columns, expect_increasing, expect_non_decreasing, parse_numeric, read_text,
};
use anyhow::{bail, Context, Result};
use ivslam_core::geometry::{Se3, So3};
use nalgebra::{Matrix3, Vector3};
use std::fmt::Write as _;
use std::path::Path;

/// A rigid pose `p ↦ r·p + t`, stored exactly as read (see the module docs).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Pose {
    /// Rotation part (not re-orthonormalised).
    pub r: Matrix3<f64>,
    /// Translation part, m.
    pub t: Vector3<f64>,
}

impl Default for Pose {
    fn default() -> Self {
        Self::identity()
    }
}

impl Pose {
    /// The identity.
    pub fn identity() -> Self {
        Self {
            r: Matrix3::identity(),
            t: Vector3::zeros(),
        }
    }

    /// Inverse as evo computes it (`R^T`, `-R^T t`).
    pub fn inverse(&self) -> Self {
        let ri = self.r.transpose();
        Self {
            t: -(ri * self.t),
            r: ri,
        }
    }

    /// Composition `self * rhs`.
    pub fn compose(&self, rhs: &Pose) -> Pose {
        Pose {
            r: self.r * rhs.r,
            t: self.r * rhs.t + self.t,
        }
    }

    /// `self^{-1} * other` (evo's `relative_se3`).
    pub fn relative(&self, other: &Pose) -> Pose {
        self.inverse().compose(other)
    }

    /// From the core's SE(3) type.
    pub fn from_se3(p: &Se3<f64>) -> Self {
        Self {
            r: *p.rot.matrix(),
            t: p.trans,
        }
    }

    /// To the core's SE(3) type (re-orthonormalised); `None` if the matrix is far from a
    /// rotation or not finite.
    pub fn to_se3(&self) -> Option<Se3<f64>> {
        if !self.t.iter().all(|v| v.is_finite()) {
            return None;
        }
        So3::from_matrix(&self.r).map(|r| Se3::new(r, self.t))
    }

    /// From a quaternion (w, x, y, z) exactly as evo's `quaternion_matrix`.
    pub fn from_quat_wxyz(t: Vector3<f64>, q: [f64; 4]) -> Self {
        let n = q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3];
        // transformations.py: _EPS = numpy.finfo(float).eps * 4.0
        if n < f64::EPSILON * 4.0 {
            return Self {
                r: Matrix3::identity(),
                t,
            };
        }
        let s = (2.0 / n).sqrt();
        let q = [q[0] * s, q[1] * s, q[2] * s, q[3] * s];
        let o = |i: usize, j: usize| q[i] * q[j];
        let r = Matrix3::new(
            1.0 - o(2, 2) - o(3, 3),
            o(1, 2) - o(3, 0),
            o(1, 3) + o(2, 0),
            o(1, 2) + o(3, 0),
            1.0 - o(1, 1) - o(3, 3),
            o(2, 3) - o(1, 0),
            o(1, 3) - o(2, 0),
            o(2, 3) + o(1, 0),
            1.0 - o(1, 1) - o(2, 2),
        );
        Self { r, t }
    }

    /// The unit quaternion (w, x, y, z) of the rotation (Shepperd's method, w ≥ 0).
    pub fn quat_wxyz(&self) -> [f64; 4] {
        let m = &self.r;
        let tr = m[(0, 0)] + m[(1, 1)] + m[(2, 2)];
        let q = if tr > 0.0 {
            let s = (tr + 1.0).sqrt() * 2.0;
            [
                0.25 * s,
                (m[(2, 1)] - m[(1, 2)]) / s,
                (m[(0, 2)] - m[(2, 0)]) / s,
                (m[(1, 0)] - m[(0, 1)]) / s,
            ]
        } else if m[(0, 0)] > m[(1, 1)] && m[(0, 0)] > m[(2, 2)] {
            let s = (1.0 + m[(0, 0)] - m[(1, 1)] - m[(2, 2)]).sqrt() * 2.0;
            [
                (m[(2, 1)] - m[(1, 2)]) / s,
                0.25 * s,
                (m[(0, 1)] + m[(1, 0)]) / s,
                (m[(0, 2)] + m[(2, 0)]) / s,
            ]
        } else if m[(1, 1)] > m[(2, 2)] {
            let s = (1.0 + m[(1, 1)] - m[(0, 0)] - m[(2, 2)]).sqrt() * 2.0;
            [
                (m[(0, 2)] - m[(2, 0)]) / s,
                (m[(0, 1)] + m[(1, 0)]) / s,
                0.25 * s,
                (m[(1, 2)] + m[(2, 1)]) / s,
            ]
        } else {
            let s = (1.0 + m[(2, 2)] - m[(0, 0)] - m[(1, 1)]).sqrt() * 2.0;
            [
                (m[(1, 0)] - m[(0, 1)]) / s,
                (m[(0, 2)] + m[(2, 0)]) / s,
                (m[(1, 2)] + m[(2, 1)]) / s,
                0.25 * s,
            ]
        };
        let n = (q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3]).sqrt();
        let sign = if q[0] < 0.0 { -1.0 } else { 1.0 };
        [
            q[0] * sign / n,
            q[1] * sign / n,
            q[2] * sign / n,
            q[3] * sign / n,
        ]
    }
}

/// Timestamped poses, `world_from_cam`. `stamps[i]` is in seconds (for KITTI files without
/// times: the frame index).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Trajectory {
    /// Timestamps, s.
    pub stamps: Vec<f64>,
    /// Poses, world_from_cam.
    pub poses: Vec<Pose>,
}

/// Trajectory file formats.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum Format {
    /// `t tx ty tz qx qy qz qw`.
    Tum,
    /// 12 numbers per line (row-major 3×4), no timestamps.
    Kitti,
    /// EuRoC `state_groundtruth_estimate0/data.csv` (`t_ns,px,py,pz,qw,qx,qy,qz,...`).
    Euroc,
}

impl Trajectory {
    /// Number of poses.
    pub fn len(&self) -> usize {
        self.poses.len()
    }

    /// Whether there are no poses.
    pub fn is_empty(&self) -> bool {
        self.poses.is_empty()
    }

    /// From (time, SE(3)) pairs.
    pub fn from_se3(items: &[(f64, Se3<f64>)]) -> Self {
        Self {
            stamps: items.iter().map(|(t, _)| *t).collect(),
            poses: items.iter().map(|(_, p)| Pose::from_se3(p)).collect(),
        }
    }

    /// As (time, SE(3)) pairs; fails on a pose that is not a rotation.
    pub fn to_se3(&self) -> Result<Vec<(f64, Se3<f64>)>> {
        self.stamps
            .iter()
            .zip(&self.poses)
            .enumerate()
            .map(|(i, (t, p))| {
                p.to_se3()
                    .map(|s| (*t, s))
                    .with_context(|| format!("pose {i} is not a rigid transform"))
            })
            .collect()
    }

    /// Positions, m.
    pub fn positions(&self) -> Vec<Vector3<f64>> {
        self.poses.iter().map(|p| p.t).collect()
    }

    /// Total path length (sum of distances between consecutive positions), m.
    pub fn path_length(&self) -> f64 {
        self.poses
            .windows(2)
            .map(|w| (w[1].t - w[0].t).norm())
            .sum()
    }

    /// Keeps the poses at `ids` (in that order).
    pub fn select(&self, ids: &[usize]) -> Trajectory {
        Trajectory {
            stamps: ids.iter().map(|&i| self.stamps[i]).collect(),
            poses: ids.iter().map(|&i| self.poses[i]).collect(),
        }
    }

    /// Reads a file in `format`.
    pub fn read(path: &Path, format: Format) -> Result<Self> {
        match format {
            Format::Tum => read_tum(path),
            Format::Kitti => read_kitti(path),
            Format::Euroc => read_euroc_csv(path),
        }
    }

    /// Writes a file in `format` (EuRoC CSV writes nanosecond stamps).
    pub fn write(&self, path: &Path, format: Format) -> Result<()> {
        let text = match format {
            Format::Tum => self.to_tum_string(),
            Format::Kitti => self.to_kitti_string(),
            Format::Euroc => self.to_euroc_string(),
        };
        std::fs::write(path, text).with_context(|| format!("cannot write {}", path.display()))
    }

    /// The TUM text (`%.9f` stamps, full-precision values).
    pub fn to_tum_string(&self) -> String {
        let mut s = String::from("# timestamp tx ty tz qx qy qz qw\n");
        for (t, p) in self.stamps.iter().zip(&self.poses) {
            let q = p.quat_wxyz();
            let _ = writeln!(
                s,
                "{t:.9} {:e} {:e} {:e} {:e} {:e} {:e} {:e}",
                p.t.x, p.t.y, p.t.z, q[1], q[2], q[3], q[0]
            );
        }
        s
    }

    /// The KITTI text (12 values per line, shortest round-trip representation).
    pub fn to_kitti_string(&self) -> String {
        let mut s = String::new();
        for p in &self.poses {
            let r = &p.r;
            let vals = [
                r[(0, 0)],
                r[(0, 1)],
                r[(0, 2)],
                p.t.x,
                r[(1, 0)],
                r[(1, 1)],
                r[(1, 2)],
                p.t.y,
                r[(2, 0)],
                r[(2, 1)],
                r[(2, 2)],
                p.t.z,
            ];
            let line: Vec<String> = vals.iter().map(|v| format!("{v:e}")).collect();
            s.push_str(&line.join(" "));
            s.push('\n');
        }
        s
    }

    fn to_euroc_string(&self) -> String {
        let mut s = String::from("#timestamp [ns],p_x [m],p_y [m],p_z [m],q_w,q_x,q_y,q_z\n");
        for (t, p) in self.stamps.iter().zip(&self.poses) {
            let q = p.quat_wxyz();
            let ns = (t * 1e9).round() as i64;
            let _ = writeln!(
                s,
                "{ns},{:e},{:e},{:e},{:e},{:e},{:e},{:e}",
                p.t.x, p.t.y, p.t.z, q[0], q[1], q[2], q[3]
            );
        }
        s
    }
}

fn pose_from_kitti_row(v: &[f64]) -> Pose {
    Pose {
        r: Matrix3::new(v[0], v[1], v[2], v[4], v[5], v[6], v[8], v[9], v[10]),
        t: Vector3::new(v[3], v[7], v[11]),
    }
}

/// Reads a TUM trajectory; timestamps must not decrease.
pub fn read_tum(path: &Path) -> Result<Trajectory> {
    let text = read_text(path)?;
    let lines = parse_numeric(path, &text, false)?;
    if lines.is_empty() {
        bail!("{}: no poses", path.display());
    }
    expect_columns(path, &lines, 8, "TUM: t tx ty tz qx qy qz qw")?;
    let mut tr = Trajectory::default();
    for l in &lines {
        let v = &l.values;
        tr.stamps.push(v[0]);
        tr.poses.push(Pose::from_quat_wxyz(
            Vector3::new(v[1], v[2], v[3]),
            [v[7], v[4], v[5], v[6]],
        ));
    }
    let nums: Vec<usize> = lines.iter().map(|l| l.line).collect();
    expect_non_decreasing(path, &nums, &tr.stamps)?;
    Ok(tr)
}

/// Reads a KITTI pose file; stamps are the frame indices.
pub fn read_kitti(path: &Path) -> Result<Trajectory> {
    let text = read_text(path)?;
    let lines = parse_numeric(path, &text, false)?;
    if lines.is_empty() {
        bail!("{}: no poses", path.display());
    }
    expect_columns(path, &lines, 12, "KITTI: row-major 3x4 [R|t]")?;
    Ok(Trajectory {
        stamps: (0..lines.len()).map(|i| i as f64).collect(),
        poses: lines
            .iter()
            .map(|l| pose_from_kitti_row(&l.values))
            .collect(),
    })
}

/// Reads a EuRoC ground-truth CSV (`t_ns,px,py,pz,qw,qx,qy,qz,...`); stamps become seconds as
/// evo computes them (`t_ns as f64 / 1e9`).
pub fn read_euroc_csv(path: &Path) -> Result<Trajectory> {
    let text = read_text(path)?;
    let lines = parse_numeric(path, &text, false)?;
    if lines.is_empty() {
        bail!("{}: no poses", path.display());
    }
    let mut tr = Trajectory::default();
    for l in &lines {
        let v = &l.values;
        if v.len() < 8 {
            bail!(
                "{}:{}: expected at least 8 values (t_ns,px,py,pz,qw,qx,qy,qz), found {}",
                path.display(),
                l.line,
                v.len()
            );
        }
        tr.stamps.push(v[0] / 1e9);
        tr.poses.push(Pose::from_quat_wxyz(
            Vector3::new(v[1], v[2], v[3]),
            [v[4], v[5], v[6], v[7]],
        ));
    }
    let nums: Vec<usize> = lines.iter().map(|l| l.line).collect();
    expect_non_decreasing(path, &nums, &tr.stamps)?;
    Ok(tr)
}

/// Reads a KITTI `times.txt` (one time in seconds per line, increasing).
pub fn read_times(path: &Path) -> Result<Vec<f64>> {
    let text = read_text(path)?;
    let lines = parse_numeric(path, &text, false)?;
    expect_columns(path, &lines, 1, "one time in seconds")?;
    let stamps: Vec<f64> = lines.iter().map(|l| l.values[0]).collect();
    let nums: Vec<usize> = lines.iter().map(|l| l.line).collect();
    expect_increasing(path, &nums, &stamps)?;
    Ok(stamps)
}

/// Guesses a format from the file name: `.csv` → EuRoC, a first data line of 12 values →
/// KITTI, else TUM.
pub fn guess_format(path: &Path) -> Result<Format> {
    if path
        .extension()
        .is_some_and(|e| e.eq_ignore_ascii_case("csv"))
    {
        return Ok(Format::Euroc);
    }
    let text = read_text(path)?;
    let lines = parse_numeric(path, &text, false)?;
    match lines.first().map(|l| l.values.len()) {
        Some(12) => Ok(Format::Kitti),
        Some(8) => Ok(Format::Tum),
        Some(n) => bail!(
            "{}:{}: cannot tell the format from {n} values per line (TUM has 8, KITTI 12)",
            path.display(),
            lines[0].line
        ),
        None => bail!("{}: no poses", path.display()),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn tmp(name: &str, text: &str) -> std::path::PathBuf {
        let dir = std::env::temp_dir().join(format!("ivslam-traj-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let p = dir.join(name);
        std::fs::write(&p, text).unwrap();
        p
    }

    #[test]
    fn tum_round_trip_keeps_poses() {
        let mut tr = Trajectory::default();
        for i in 0..5 {
            let xi = nalgebra::Vector6::new(0.1 * i as f64, -0.2, 0.3, 0.05 * i as f64, 0.4, -0.1);
            tr.stamps.push(1.5 + i as f64 * 0.05);
            tr.poses.push(Pose::from_se3(&Se3::exp(&xi)));
        }
        let p = tmp("rt.tum", &tr.to_tum_string());
        let back = read_tum(&p).unwrap();
        assert_eq!(back.len(), 5);
        for (a, b) in tr.poses.iter().zip(&back.poses) {
            assert!((a.r - b.r).norm() < 1e-12, "{} vs {}", a.r, b.r);
            assert!((a.t - b.t).norm() < 1e-12);
        }
        let p = tmp("rt.kitti", &tr.to_kitti_string());
        let back = read_kitti(&p).unwrap();
        assert_eq!(back.poses, tr.poses, "KITTI text is exact");
    }

    #[test]
    fn errors_name_file_and_line() {
        let p = tmp("bad.tum", "# c\n0 0 0 0 0 0 0 1\n1 0 0 x 0 0 0 1\n");
        let e = format!("{:#}", read_tum(&p).unwrap_err());
        assert!(e.contains("bad.tum:3") && e.contains("'x'"), "{e}");
        let p = tmp("nan.tum", "0 0 0 0 0 0 0 1\n1 0 NaN 0 0 0 0 1\n");
        let e = format!("{:#}", read_tum(&p).unwrap_err());
        assert!(e.contains("nan.tum:2") && e.contains("not finite"), "{e}");
        let p = tmp("mono.tum", "1 0 0 0 0 0 0 1\n0 0 0 0 0 0 0 1\n");
        let e = format!("{:#}", read_tum(&p).unwrap_err());
        assert!(e.contains("mono.tum:2") && e.contains("decreases"), "{e}");
        let p = tmp(
            "short.kitti",
            "1 0 0 0 0 1 0 0 0 0 1 0\n1 0 0 0 0 1 0 0 0 0 1\n",
        );
        let e = format!("{:#}", read_kitti(&p).unwrap_err());
        assert!(
            e.contains("short.kitti:2") && e.contains("expected 12"),
            "{e}"
        );
        let e = format!(
            "{:#}",
            read_tum(Path::new("/nonexistent/x.txt")).unwrap_err()
        );
        assert!(e.contains("/nonexistent/x.txt"), "{e}");
    }

    #[test]
    fn quaternion_matches_evo_formula() {
        // 90° about z: (w, x, y, z) = (cos 45°, 0, 0, sin 45°); unnormalised on purpose.
        let p = Pose::from_quat_wxyz(Vector3::zeros(), [2.0, 0.0, 0.0, 2.0]);
        let expect = Matrix3::new(0.0, -1.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0);
        assert!((p.r - expect).norm() < 1e-15);
        let q = p.quat_wxyz();
        assert!((q[0] - 0.5f64.sqrt()).abs() < 1e-15 && (q[3] - 0.5f64.sqrt()).abs() < 1e-15);
    }
}
