//! Replay outputs, written incrementally so that an interrupted or failing run keeps every
//! frame processed so far: `trajectory.tum` and `frames.csv` get one flushed line per frame,
//! `failures.csv` one per failure event or skipped frame; `trajectory.kitti` is written at the
//! end only when every frame has a pose (the KITTI format has no timestamps, so a gap would
//! misalign it).

use anyhow::{Context, Result};
use ivslam_core::geometry::Se3;
use nalgebra::{Matrix3, Rotation3, UnitQuaternion};
use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};

/// A pose as 3×4 row-major `[R | t]` in f64.
pub type Pose34 = [[f64; 4]; 3];

/// `world_from_cam` as a row-major 3×4 matrix.
pub fn pose34(world_from_cam: &Se3<f32>) -> Pose34 {
    let r = world_from_cam.rot.matrix();
    let t = world_from_cam.trans;
    let mut m = [[0.0; 4]; 3];
    for (i, row) in m.iter_mut().enumerate() {
        for (j, v) in row.iter_mut().take(3).enumerate() {
            *v = f64::from(r[(i, j)]);
        }
        row[3] = f64::from(t[i]);
    }
    m
}

/// TUM line: `t x y z qx qy qz qw` (seconds, metres, Hamilton quaternion).
pub fn tum_line(t_ns: i64, p: &Pose34) -> String {
    let r = Matrix3::from_fn(|i, j| p[i][j]);
    let q = UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(r));
    format!(
        "{:.9} {:.6} {:.6} {:.6} {:.9} {:.9} {:.9} {:.9}",
        t_ns as f64 * 1e-9,
        p[0][3],
        p[1][3],
        p[2][3],
        q.i,
        q.j,
        q.k,
        q.w
    )
}

/// KITTI line: the 12 numbers of the row-major 3×4 pose.
pub fn kitti_line(p: &Pose34) -> String {
    let v: Vec<String> = p
        .iter()
        .flat_map(|r| r.iter())
        .map(|x| format!("{x:.9e}"))
        .collect();
    v.join(" ")
}

/// A CSV/text file with a line flushed per call.
pub struct LineFile {
    path: PathBuf,
    w: BufWriter<File>,
}

impl LineFile {
    /// Creates (truncates) `dir/name` and writes `header` if non-empty.
    pub fn create(dir: &Path, name: &str, header: &str) -> Result<Self> {
        let path = dir.join(name);
        let f = File::create(&path).with_context(|| format!("cannot create {}", path.display()))?;
        let mut s = Self {
            path,
            w: BufWriter::new(f),
        };
        if !header.is_empty() {
            s.line(header)?;
        }
        Ok(s)
    }

    /// Appends one line and flushes it to the OS.
    pub fn line(&mut self, l: &str) -> Result<()> {
        writeln!(self.w, "{l}")
            .and_then(|_| self.w.flush())
            .with_context(|| format!("cannot write {}", self.path.display()))
    }
}

/// Header of `frames.csv`.
pub const FRAMES_HEADER: &str = "frame,t_ns,status,failure,keyframe,features,stereo,map_matches,inliers,map_points,keyframes,extract_ms,stereo_ms,motion_ms,local_map_ms,keyframe_ms,ba_ms,total_ms";
/// Header of `failures.csv`.
pub const FAILURES_HEADER: &str = "frame,t_ns,kind,detail";
/// Header of `records.csv` (per matched feature, for label generation).
pub const RECORDS_HEADER: &str = "frame,x,y,level,chi2,dof,cost,inlier";

/// Writes `trajectory.kitti` from every frame's pose.
pub fn write_kitti(dir: &Path, poses: &[Pose34]) -> Result<PathBuf> {
    let path = dir.join("trajectory.kitti");
    let mut s = String::new();
    for p in poses {
        s += &kitti_line(p);
        s.push('\n');
    }
    std::fs::write(&path, s).with_context(|| format!("cannot write {}", path.display()))?;
    Ok(path)
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Vector6;

    #[test]
    fn tum_quaternion_round_trips() {
        let t = Se3::exp(&Vector6::new(1.0f32, -2.0, 3.0, 0.3, -0.2, 0.1));
        let p = pose34(&t);
        let l = tum_line(1_500_000_000, &p);
        let v: Vec<f64> = l.split(' ').map(|x| x.parse().unwrap()).collect();
        assert_eq!(v.len(), 8);
        assert!((v[0] - 1.5).abs() < 1e-12);
        let q = UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(v[7], v[4], v[5], v[6]));
        let r = q.to_rotation_matrix();
        for i in 0..3 {
            for j in 0..3 {
                assert!((r[(i, j)] - p[i][j]).abs() < 1e-6);
            }
        }
        assert_eq!(kitti_line(&p).split(' ').count(), 12);
    }
}
