//! KITTI odometry layout (also what `ivslam synth` writes).
//!
//! - `image_0/` + `image_1/` (or `image_l/` + `image_r/`): the same number of PNG files in both,
//!   paired in name order; images are already rectified.
//! - `calib.txt`: the 3×4 projection matrices of the left (`P0`) and right (`P1`) cameras, either
//!   labelled (`P0: ...`, as KITTI ships it, more lines allowed) or as the first two unlabelled
//!   lines. `fx = P0[0]`, `fy = P0[5]`, `cx = P0[2]`, `cy = P0[6]`, baseline `= -P1[3] / P1[0]`.
//! - `times.txt` (optional): one time per frame, s; without it frames are [`DEFAULT_FRAME_DT_S`]
//!   apart.
//! - `poses.txt` (optional): KITTI poses `world_from_cam0`, one per frame.

use super::text::{parse_labelled, read_text};
use super::trajectory::{read_kitti, read_times, Trajectory};
use super::{load_gray, StereoFrame, StereoSequence};
use anyhow::{bail, Context, Result};
use ivslam_core::camera::StereoCamera;
use std::path::{Path, PathBuf};

/// Frame spacing when `times.txt` is absent, s (KITTI records at 10 Hz).
pub const DEFAULT_FRAME_DT_S: f64 = 0.1;

/// Largest relative difference between the intrinsics of P0 and P1 of a rectified pair.
pub const RECTIFIED_INTRINSICS_REL_TOL: f64 = 1e-6;

/// A KITTI odometry sequence.
#[derive(Debug, Clone)]
pub struct KittiSequence {
    dir: PathBuf,
    left: Vec<PathBuf>,
    right: Vec<PathBuf>,
    stamps: Vec<f64>,
    camera: StereoCamera<f64>,
    size: (u32, u32),
    gt: Option<Trajectory>,
}

fn png_files(dir: &Path) -> Result<Vec<PathBuf>> {
    let mut v: Vec<PathBuf> = std::fs::read_dir(dir)
        .with_context(|| format!("cannot list {}", dir.display()))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| {
            p.extension()
                .is_some_and(|e| e.eq_ignore_ascii_case("png") || e.eq_ignore_ascii_case("pgm"))
        })
        .collect();
    v.sort();
    Ok(v)
}

/// Reads `calib.txt` into the rectified camera.
pub fn read_calib(path: &Path) -> Result<StereoCamera<f64>> {
    let text = read_text(path)?;
    let lines = parse_labelled(path, &text)?;
    let labelled = lines.iter().any(|(l, _)| l.is_some());
    let find = |name: &str, idx: usize| {
        if labelled {
            lines
                .iter()
                .find(|(l, _)| l.as_deref() == Some(name))
                .map(|(_, n)| n)
        } else {
            lines.get(idx).map(|(_, n)| n)
        }
    };
    let (Some(p0), Some(p1)) = (find("P0", 0), find("P1", 1)) else {
        bail!(
            "{}: needs the projection matrices P0 and P1 (labelled 'P0:'/'P1:' or the first two lines)",
            path.display()
        );
    };
    for p in [p0, p1] {
        if p.values.len() != 12 {
            bail!(
                "{}:{}: a projection matrix has 12 values, found {}",
                path.display(),
                p.line,
                p.values.len()
            );
        }
    }
    let (a, b) = (&p0.values, &p1.values);
    for k in [0usize, 2, 5, 6] {
        let tol = RECTIFIED_INTRINSICS_REL_TOL * a[k].abs().max(1.0);
        if (a[k] - b[k]).abs() > tol {
            bail!(
                "{}:{}: P1 intrinsics differ from P0 (entry {k}: {} vs {}): not a rectified pair",
                path.display(),
                p1.line,
                b[k],
                a[k]
            );
        }
    }
    if a[0] <= 0.0 {
        bail!(
            "{}:{}: focal length {} is not positive",
            path.display(),
            p0.line,
            a[0]
        );
    }
    let baseline = -(b[3] - a[3]) / a[0];
    StereoCamera::new(a[0], a[5], a[2], a[6], baseline).map_err(|e| {
        anyhow::anyhow!(
            "{}: invalid camera (fx {}, fy {}, baseline {baseline} m): {e}",
            path.display(),
            a[0],
            a[5]
        )
    })
}

impl KittiSequence {
    /// Opens and validates a KITTI folder.
    pub fn open(dir: &Path) -> Result<Self> {
        if !dir.is_dir() {
            bail!("{} is not a directory", dir.display());
        }
        let (ld, rd) = if dir.join("image_0").is_dir() {
            (dir.join("image_0"), dir.join("image_1"))
        } else if dir.join("image_l").is_dir() {
            (dir.join("image_l"), dir.join("image_r"))
        } else {
            bail!("{}: no image_0/ or image_l/ folder", dir.display());
        };
        if !rd.is_dir() {
            bail!(
                "{}: right image folder {} missing",
                dir.display(),
                rd.display()
            );
        }
        let left = png_files(&ld)?;
        let right = png_files(&rd)?;
        if left.is_empty() {
            bail!("{}: no images", ld.display());
        }
        if left.len() != right.len() {
            bail!(
                "{}: {} left images but {} right images",
                dir.display(),
                left.len(),
                right.len()
            );
        }
        for (l, r) in left.iter().zip(&right) {
            if l.file_name() != r.file_name() {
                bail!(
                    "{}: left {} has no right image of the same name (found {})",
                    dir.display(),
                    l.display(),
                    r.display()
                );
            }
        }
        let camera = read_calib(&dir.join("calib.txt"))?;
        let times_path = dir.join("times.txt");
        let stamps = if times_path.is_file() {
            let t = read_times(&times_path)?;
            if t.len() != left.len() {
                bail!(
                    "{}: {} times for {} frames",
                    times_path.display(),
                    t.len(),
                    left.len()
                );
            }
            t
        } else {
            (0..left.len())
                .map(|i| i as f64 * DEFAULT_FRAME_DT_S)
                .collect()
        };
        let poses_path = dir.join("poses.txt");
        let gt = if poses_path.is_file() {
            let mut g = read_kitti(&poses_path)?;
            if g.len() != left.len() {
                bail!(
                    "{}: {} poses for {} frames",
                    poses_path.display(),
                    g.len(),
                    left.len()
                );
            }
            g.stamps = stamps.clone();
            Some(g)
        } else {
            None
        };
        let first = image::image_dimensions(&left[0])
            .with_context(|| format!("cannot read image header of {}", left[0].display()))?;
        Ok(Self {
            dir: dir.to_path_buf(),
            left,
            right,
            stamps,
            camera,
            size: first,
            gt,
        })
    }
}

impl StereoSequence for KittiSequence {
    fn name(&self) -> String {
        self.dir.display().to_string()
    }
    fn len(&self) -> usize {
        self.left.len()
    }
    fn image_size(&self) -> (u32, u32) {
        self.size
    }
    fn timestamp(&self, i: usize) -> Option<f64> {
        self.stamps.get(i).copied()
    }
    fn frame(&self, i: usize) -> Result<StereoFrame> {
        let (Some(lp), Some(rp)) = (self.left.get(i), self.right.get(i)) else {
            bail!(
                "{}: frame {i} out of range (0..{})",
                self.name(),
                self.len()
            );
        };
        let left = load_gray(lp)?;
        let right = load_gray(rp)?;
        for (p, img) in [(lp, &left), (rp, &right)] {
            if img.dimensions() != self.size {
                bail!(
                    "{}: frame {i} is {}x{}, the sequence is {}x{}",
                    p.display(),
                    img.width(),
                    img.height(),
                    self.size.0,
                    self.size.1
                );
            }
        }
        Ok(StereoFrame {
            index: i,
            t_s: self.stamps[i],
            left,
            right,
        })
    }
    fn camera(&self) -> StereoCamera<f64> {
        self.camera
    }
    fn ground_truth_trajectory(&self) -> Option<Trajectory> {
        self.gt.clone()
    }
}
