//! EuRoC MAV ASL layout: `mav0/cam0` (left), `mav0/cam1` (right), each with `data.csv`
//! (`timestamp_ns,filename`), `data/` and `sensor.yaml` (pinhole + radial-tangential intrinsics,
//! resolution, `T_BS` = body_from_sensor).
//!
//! Frames are the timestamps present in both cameras' `data.csv` (rows of only one camera are
//! ignored: EuRoC's cam1 lists a few images that were never written); every paired image file
//! must exist. Raw images are undistorted and rectified with [`StereoRectifier`].
//!
//! Ground truth is the body pose `world_from_body` (from
//! `mav0/state_groundtruth_estimate0/data.csv`, or a TUM / EuRoC-CSV file given explicitly), turned
//! into the rectified left camera's pose: `world_from_rect0 = world_from_body · body_from_cam0 ·
//! cam0_from_rect0`.

use super::rectify::{RadTanCamera, StereoRectifier};
use super::text::read_text;
use super::trajectory::{guess_format, Format, Pose, Trajectory};
use super::{load_gray, StereoFrame, StereoSequence};
use anyhow::{bail, Context, Result};
use ivslam_core::camera::StereoCamera;
use nalgebra::{Matrix3, Matrix4, Vector3};
use std::path::{Path, PathBuf};

/// The calibration of one EuRoC camera (`sensor.yaml`).
#[derive(Clone, Debug, PartialEq)]
pub struct EurocCamera {
    /// Intrinsics and distortion.
    pub intrinsics: RadTanCamera,
    /// Image size, px.
    pub resolution: (u32, u32),
    /// `body_from_cam`.
    pub body_from_cam: Pose,
}

/// Extracts the bracketed list after `key:` (may span lines) from a YAML-ish text.
fn yaml_list(path: &Path, text: &str, key: &str, after: Option<&str>) -> Result<Vec<f64>> {
    let start = match after {
        Some(a) => text
            .find(a)
            .with_context(|| format!("{}: no '{a}' entry", path.display()))?,
        None => 0,
    };
    let body = &text[start..];
    let needle = format!("{key}:");
    let mut search_from = 0;
    let k = loop {
        let Some(pos) = body[search_from..].find(&needle) else {
            bail!("{}: no '{key}' entry", path.display());
        };
        let abs = search_from + pos;
        // Must be at a line start (after indentation) to avoid matching inside comments.
        let line_start = body[..abs].rfind('\n').map_or(0, |i| i + 1);
        if body[line_start..abs].trim().is_empty() {
            break abs;
        }
        search_from = abs + needle.len();
    };
    let rest = &body[k + needle.len()..];
    let (Some(open), Some(close)) = (rest.find('['), rest.find(']')) else {
        bail!("{}: '{key}' is not a [list]", path.display());
    };
    if close < open {
        bail!("{}: '{key}' is not a [list]", path.display());
    }
    let line_no = text[..start + k].lines().count().max(1);
    rest[open + 1..close]
        .split(',')
        .map(|s| {
            let s = s.split('#').next().unwrap_or("").trim();
            s.parse::<f64>()
                .ok()
                .filter(|v| v.is_finite())
                .with_context(|| {
                    format!(
                        "{}:{line_no}: '{key}' has a bad value '{s}'",
                        path.display()
                    )
                })
        })
        .collect()
}

fn yaml_scalar<'a>(text: &'a str, key: &str) -> Option<&'a str> {
    text.lines().find_map(|l| {
        let l = l.trim();
        l.strip_prefix(key)
            .and_then(|r| r.strip_prefix(':'))
            .map(|r| r.split('#').next().unwrap_or("").trim())
    })
}

impl EurocCamera {
    /// Reads `sensor.yaml`.
    pub fn read(path: &Path) -> Result<Self> {
        let text = read_text(path)?;
        if let Some(m) = yaml_scalar(&text, "camera_model") {
            if m != "pinhole" {
                bail!(
                    "{}: camera_model '{m}' is not supported (pinhole only)",
                    path.display()
                );
            }
        }
        if let Some(m) = yaml_scalar(&text, "distortion_model") {
            if m != "radial-tangential" && m != "radtan" {
                bail!(
                    "{}: distortion_model '{m}' is not supported (radial-tangential only)",
                    path.display()
                );
            }
        }
        let intr = yaml_list(path, &text, "intrinsics", None)?;
        let dist = yaml_list(path, &text, "distortion_coefficients", None)?;
        let res = yaml_list(path, &text, "resolution", None)?;
        let tbs = yaml_list(path, &text, "data", Some("T_BS"))?;
        if intr.len() != 4 || dist.len() != 4 || res.len() != 2 || tbs.len() != 16 {
            bail!(
                "{}: expected 4 intrinsics, 4 distortion coefficients, 2 resolution values and 16 T_BS values; found {}, {}, {}, {}",
                path.display(),
                intr.len(),
                dist.len(),
                res.len(),
                tbs.len()
            );
        }
        if !(intr[0] > 0.0 && intr[1] > 0.0 && res[0] >= 2.0 && res[1] >= 2.0) {
            bail!(
                "{}: non-positive focal length or resolution",
                path.display()
            );
        }
        let m = Matrix4::from_row_slice(&tbs);
        let r: Matrix3<f64> = m.fixed_view::<3, 3>(0, 0).into_owned();
        if ((r.transpose() * r) - Matrix3::identity()).norm() > 1e-4 {
            bail!("{}: T_BS rotation is not orthonormal", path.display());
        }
        Ok(Self {
            intrinsics: RadTanCamera {
                fx: intr[0],
                fy: intr[1],
                cx: intr[2],
                cy: intr[3],
                k1: dist[0],
                k2: dist[1],
                p1: dist[2],
                p2: dist[3],
            },
            resolution: (res[0] as u32, res[1] as u32),
            body_from_cam: Pose {
                r,
                t: Vector3::new(tbs[3], tbs[7], tbs[11]),
            },
        })
    }
}

/// Reads a camera's `data.csv`: (timestamp_ns, file name) rows, increasing.
pub fn read_image_csv(path: &Path) -> Result<Vec<(i64, String)>> {
    let text = read_text(path)?;
    let mut rows: Vec<(i64, String)> = Vec::new();
    for (i, line) in text.lines().enumerate() {
        let l = line.trim();
        if l.is_empty() || l.starts_with('#') {
            continue;
        }
        let mut it = l.split(',');
        let (Some(ts), Some(name)) = (it.next(), it.next()) else {
            bail!(
                "{}:{}: expected 'timestamp_ns,filename'",
                path.display(),
                i + 1
            );
        };
        let t: i64 = ts.trim().parse().map_err(|_| {
            anyhow::anyhow!(
                "{}:{}: '{}' is not an integer timestamp",
                path.display(),
                i + 1,
                ts.trim()
            )
        })?;
        if let Some(&(prev, _)) = rows.last() {
            if t <= prev {
                bail!(
                    "{}:{}: timestamp {t} does not increase (previous {prev})",
                    path.display(),
                    i + 1
                );
            }
        }
        rows.push((t, name.trim().to_string()));
    }
    if rows.is_empty() {
        bail!("{}: no images listed", path.display());
    }
    Ok(rows)
}

/// A EuRoC stereo sequence, rectified on the fly.
#[derive(Debug, Clone)]
pub struct EurocSequence {
    dir: PathBuf,
    t_ns: Vec<i64>,
    left: Vec<PathBuf>,
    right: Vec<PathBuf>,
    rectifier: StereoRectifier,
    cam0: EurocCamera,
    cam1: EurocCamera,
    gt: Option<Trajectory>,
    unpaired: usize,
}

impl EurocSequence {
    /// Opens `dir` (the folder holding `mav0/`); `gt` overrides the ground-truth file.
    pub fn open(dir: &Path, gt: Option<&Path>) -> Result<Self> {
        let mav = dir.join("mav0");
        if !mav.is_dir() {
            bail!("{}: no mav0/ folder (EuRoC ASL layout)", dir.display());
        }
        let cam0 = EurocCamera::read(&mav.join("cam0/sensor.yaml"))?;
        let cam1 = EurocCamera::read(&mav.join("cam1/sensor.yaml"))?;
        if cam0.resolution != cam1.resolution {
            bail!(
                "{}: cam0 is {:?} but cam1 is {:?}",
                mav.display(),
                cam0.resolution,
                cam1.resolution
            );
        }
        let rows0 = read_image_csv(&mav.join("cam0/data.csv"))?;
        let rows1 = read_image_csv(&mav.join("cam1/data.csv"))?;
        let mut t_ns = Vec::new();
        let mut left = Vec::new();
        let mut right = Vec::new();
        let mut j = 0;
        let mut unpaired = 0;
        for (t, name) in &rows0 {
            while j < rows1.len() && rows1[j].0 < *t {
                j += 1;
                unpaired += 1;
            }
            if j < rows1.len() && rows1[j].0 == *t {
                let lp = mav.join("cam0/data").join(name);
                let rp = mav.join("cam1/data").join(&rows1[j].1);
                for p in [&lp, &rp] {
                    if !p.is_file() {
                        bail!("{}: image listed in data.csv is missing", p.display());
                    }
                }
                t_ns.push(*t);
                left.push(lp);
                right.push(rp);
                j += 1;
            } else {
                unpaired += 1;
            }
        }
        unpaired += rows1.len() - j;
        if t_ns.is_empty() {
            bail!("{}: cam0 and cam1 share no timestamp", mav.display());
        }
        // cam1_from_cam0 = cam1_from_body · body_from_cam0.
        let c1_from_c0 = cam1.body_from_cam.inverse().compose(&cam0.body_from_cam);
        let (w, h) = cam0.resolution;
        let rectifier = StereoRectifier::new(
            &cam0.intrinsics,
            &cam1.intrinsics,
            &c1_from_c0.r,
            &c1_from_c0.t,
            w,
            h,
        )
        .with_context(|| format!("{}: stereo rectification", mav.display()))?;

        let gt_path = match gt {
            Some(p) => Some(p.to_path_buf()),
            None => {
                let p = mav.join("state_groundtruth_estimate0/data.csv");
                p.is_file().then_some(p)
            }
        };
        let gt = match gt_path {
            Some(p) => {
                let fmt = guess_format(&p)?;
                if fmt == Format::Kitti {
                    bail!(
                        "{}: EuRoC ground truth must be TUM or EuRoC CSV",
                        p.display()
                    );
                }
                let body = Trajectory::read(&p, fmt)?;
                let cam0_from_rect0 = Pose {
                    r: rectifier.rect0_from_cam0.transpose(),
                    t: Vector3::zeros(),
                };
                let body_from_rect0 = cam0.body_from_cam.compose(&cam0_from_rect0);
                Some(Trajectory {
                    stamps: body.stamps.clone(),
                    poses: body
                        .poses
                        .iter()
                        .map(|p| p.compose(&body_from_rect0))
                        .collect(),
                })
            }
            None => None,
        };
        Ok(Self {
            dir: dir.to_path_buf(),
            t_ns,
            left,
            right,
            rectifier,
            cam0,
            cam1,
            gt,
            unpaired,
        })
    }

    /// The rectifier (maps and rotations).
    pub fn rectifier(&self) -> &StereoRectifier {
        &self.rectifier
    }

    /// The raw calibrations (left, right).
    pub fn raw_cameras(&self) -> (&EurocCamera, &EurocCamera) {
        (&self.cam0, &self.cam1)
    }

    /// Timestamp of frame `i`, ns.
    pub fn t_ns(&self, i: usize) -> Option<i64> {
        self.t_ns.get(i).copied()
    }

    /// Rows of a single camera's `data.csv` that have no partner (ignored).
    pub fn unpaired_rows(&self) -> usize {
        self.unpaired
    }

    /// The raw (distorted, unrectified) pair of frame `i`.
    pub fn raw_frame(&self, i: usize) -> Result<(image::GrayImage, image::GrayImage)> {
        let (Some(lp), Some(rp)) = (self.left.get(i), self.right.get(i)) else {
            bail!(
                "{}: frame {i} out of range (0..{})",
                self.name(),
                self.len()
            );
        };
        let l = load_gray(lp)?;
        let r = load_gray(rp)?;
        for (p, img) in [(lp, &l), (rp, &r)] {
            if img.dimensions() != self.cam0.resolution {
                bail!(
                    "{}: image is {}x{}, sensor.yaml says {}x{}",
                    p.display(),
                    img.width(),
                    img.height(),
                    self.cam0.resolution.0,
                    self.cam0.resolution.1
                );
            }
        }
        Ok((l, r))
    }
}

impl StereoSequence for EurocSequence {
    fn name(&self) -> String {
        self.dir.display().to_string()
    }
    fn len(&self) -> usize {
        self.t_ns.len()
    }
    fn image_size(&self) -> (u32, u32) {
        self.cam0.resolution
    }
    fn timestamp(&self, i: usize) -> Option<f64> {
        self.t_ns.get(i).map(|&t| t as f64 / 1e9)
    }
    fn frame(&self, i: usize) -> Result<StereoFrame> {
        let (l, r) = self.raw_frame(i)?;
        Ok(StereoFrame {
            index: i,
            t_s: self.t_ns[i] as f64 / 1e9,
            left: self.rectifier.rectify(0, &l)?,
            right: self.rectifier.rectify(1, &r)?,
        })
    }
    fn camera(&self) -> StereoCamera<f64> {
        self.rectifier.camera()
    }
    fn ground_truth_trajectory(&self) -> Option<Trajectory> {
        self.gt.clone()
    }
}
