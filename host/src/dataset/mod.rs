//! Datasets: rectified stereo sequences with timestamps, calibration and ground truth.
//!
//! Every reader hands out **rectified** 8-bit grey pairs (the core never sees distortion) and a
//! [`StereoCamera`] for the rectified pair; ground truth is `world_from_cam` of the rectified left
//! camera. Readers validate everything when a sequence is opened (file counts, timestamps,
//! calibration); images are decoded lazily in [`StereoSequence::frame`], which checks their size.
//!
//! Open a sequence with [`open`] and a spec string:
//! - `kitti:DIR`: KITTI odometry layout ([`kitti`]): `image_0/`+`image_1/` or `image_l/`+`image_r/`,
//!   `calib.txt` (with or without `P0:` labels), optional `times.txt` (else 10 Hz), optional
//!   `poses.txt`. Also what `ivslam synth` writes.
//! - `euroc:DIR`: EuRoC ASL layout ([`euroc`]): `mav0/cam0`, `mav0/cam1` with `data.csv` and
//!   `sensor.yaml`; raw images are undistorted and rectified ([`rectify`]). Ground truth from
//!   `mav0/state_groundtruth_estimate0/data.csv` if present; `euroc:DIR#gt=FILE` names a TUM or
//!   EuRoC-CSV body trajectory instead.
//!
//! - `synth:SUITE/SPLIT/INDEX[/RESOLUTION][@FRAMES]`: a synthetic sequence rendered on demand
//!   ([`synthetic`]), e.g. `synth:clean/train/0/qvga@200`, identical to what `ivslam synth` writes.
//!
//! A bare directory is recognised by its layout.

pub mod euroc;
pub mod kitti;
pub mod rectify;
pub mod synthetic;
pub mod text;
pub mod trajectory;

use anyhow::{bail, Context, Result};
pub use image::GrayImage;
use ivslam_core::camera::StereoCamera;
use ivslam_core::geometry::Se3;
use std::path::{Path, PathBuf};
pub use trajectory::{Format, Pose, Trajectory};

/// One rectified stereo pair.
#[derive(Clone, Debug)]
pub struct StereoFrame {
    /// Index in the sequence.
    pub index: usize,
    /// Timestamp, s.
    pub t_s: f64,
    /// Left image (rectified, 8-bit grey).
    pub left: GrayImage,
    /// Right image (rectified, 8-bit grey), same size as `left`.
    pub right: GrayImage,
}

/// A rectified stereo sequence.
pub trait StereoSequence: Send + Sync {
    /// A short name for messages (the folder).
    fn name(&self) -> String;
    /// Number of frames.
    fn len(&self) -> usize;
    /// Whether there are no frames.
    fn is_empty(&self) -> bool {
        self.len() == 0
    }
    /// Image size (width, height) of every rectified frame.
    fn image_size(&self) -> (u32, u32);
    /// Timestamp of frame `i`, s (strictly increasing).
    fn timestamp(&self, i: usize) -> Option<f64>;
    /// Frame `i`, decoded (and rectified where needed).
    fn frame(&self, i: usize) -> Result<StereoFrame>;
    /// The rectified stereo camera.
    fn camera(&self) -> StereoCamera<f64>;
    /// Ground truth as `world_from_cam` of the rectified left camera, at the ground truth's own
    /// timestamps (for KITTI one per frame), exact as read.
    fn ground_truth_trajectory(&self) -> Option<Trajectory>;
    /// Ground truth as (t_s, world_from_cam) pairs (re-orthonormalised).
    fn ground_truth(&self) -> Option<Vec<(f64, Se3<f64>)>> {
        self.ground_truth_trajectory().and_then(|t| t.to_se3().ok())
    }
    /// Ground truth of frame `i`: the pose with the nearest timestamp within
    /// [`GT_ASSOCIATION_MAX_DIFF_S`].
    fn frame_ground_truth(&self, i: usize) -> Option<Se3<f64>> {
        let t = self.timestamp(i)?;
        let gt = self.ground_truth_trajectory()?;
        nearest(&gt.stamps, t, GT_ASSOCIATION_MAX_DIFF_S).and_then(|k| gt.poses[k].to_se3())
    }
}

/// Largest time difference for associating a frame with a ground-truth pose, s (evo's default
/// `--t_max_diff`).
pub const GT_ASSOCIATION_MAX_DIFF_S: f64 = 0.01;

/// Index of the stamp nearest to `t` within `max_diff` (stamps increasing).
pub fn nearest(stamps: &[f64], t: f64, max_diff: f64) -> Option<usize> {
    let k = stamps.partition_point(|&s| s <= t);
    let mut best: Option<(usize, f64)> = None;
    for c in [k.checked_sub(1), Some(k)].into_iter().flatten() {
        if let Some(&s) = stamps.get(c) {
            let d = (s - t).abs();
            if d <= max_diff && best.is_none_or(|(_, bd)| d < bd) {
                best = Some((c, d));
            }
        }
    }
    best.map(|(c, _)| c)
}

/// Opens a sequence from a spec (`kitti:DIR`, `euroc:DIR`, `euroc:DIR#gt=FILE`,
/// `synth:SUITE/SPLIT/INDEX[/RESOLUTION][@FRAMES]`, or a bare directory whose layout is
/// recognised).
pub fn open(spec: &str) -> Result<Box<dyn StereoSequence>> {
    if let Some(rest) = spec.strip_prefix("synth:") {
        return Ok(Box::new(synthetic::SyntheticSequence::open(rest)?));
    }
    let (kind, rest) = match spec.split_once(':') {
        Some((k, r)) if k == "kitti" || k == "euroc" => (Some(k), r),
        _ => (None, spec),
    };
    let (dir, gt) = match rest.split_once("#gt=") {
        Some((d, g)) => (PathBuf::from(d), Some(PathBuf::from(g))),
        None => (PathBuf::from(rest), None),
    };
    let kind = match kind {
        Some(k) => k,
        None => detect(&dir)?,
    };
    match kind {
        "kitti" => {
            if gt.is_some() {
                bail!("kitti sequences take ground truth from DIR/poses.txt, not #gt=");
            }
            Ok(Box::new(kitti::KittiSequence::open(&dir)?))
        }
        _ => Ok(Box::new(euroc::EurocSequence::open(&dir, gt.as_deref())?)),
    }
}

fn detect(dir: &Path) -> Result<&'static str> {
    if !dir.is_dir() {
        bail!("{} is not a directory", dir.display());
    }
    if dir.join("mav0").is_dir() {
        return Ok("euroc");
    }
    if dir.join("calib.txt").is_file() {
        return Ok("kitti");
    }
    bail!(
        "{}: neither a KITTI folder (calib.txt) nor a EuRoC folder (mav0/); use kitti:DIR or euroc:DIR",
        dir.display()
    )
}

/// Decodes an 8-bit grey image (colour images are converted with the `image` crate's luma
/// weights), naming the file on failure.
pub fn load_gray(path: &Path) -> Result<GrayImage> {
    let img =
        image::open(path).with_context(|| format!("cannot decode image {}", path.display()))?;
    Ok(match img {
        image::DynamicImage::ImageLuma8(g) => g,
        other => other.to_luma8(),
    })
}
