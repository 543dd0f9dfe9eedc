//! A synthetic sequence rendered on demand (no files): `synth:SUITE/SPLIT/INDEX[/RESOLUTION][@FRAMES]`,
//! e.g. `synth:clean/train/0/qvga@200`. Frames, camera and ground truth are exactly what
//! `ivslam synth` would write (ground truth with the first camera as world).

use super::{StereoFrame, StereoSequence, Trajectory};
use crate::synth::{render, Resolution, Sequence, SequenceId, Split, Suite};
use anyhow::{bail, Result};
use ivslam_core::camera::StereoCamera;

/// A synthetic sequence behind the dataset interface.
#[derive(Debug, Clone)]
pub struct SyntheticSequence {
    spec: String,
    seq: Sequence,
    gt: Trajectory,
}

impl SyntheticSequence {
    /// Parses `SUITE/SPLIT/INDEX[/RESOLUTION][@FRAMES]` and generates the sequence.
    pub fn open(spec: &str) -> Result<Self> {
        let (path, frames) = match spec.split_once('@') {
            Some((p, f)) => (
                p,
                Some(
                    f.parse::<usize>()
                        .map_err(|_| anyhow::anyhow!("synth:{spec}: '{f}' is not a frame count"))?,
                ),
            ),
            None => (spec, None),
        };
        let parts: Vec<&str> = path.split('/').collect();
        if parts.len() < 3 || parts.len() > 4 {
            bail!("synth:{spec}: expected SUITE/SPLIT/INDEX[/RESOLUTION][@FRAMES], e.g. synth:clean/train/0/qvga");
        }
        let suite = match parts[0] {
            "clean" => Suite::Clean,
            "challenging" => Suite::Challenging,
            s => bail!("synth:{spec}: unknown suite '{s}' (clean, challenging)"),
        };
        let split = match parts[1] {
            "train" => Split::Train,
            "test" => Split::Test,
            s => bail!("synth:{spec}: unknown split '{s}' (train, test)"),
        };
        let index: usize = parts[2]
            .parse()
            .map_err(|_| anyhow::anyhow!("synth:{spec}: '{}' is not an index", parts[2]))?;
        let resolution = match parts.get(3).copied().unwrap_or("qvga") {
            "qvga" => Resolution::Qvga,
            "kitti" => Resolution::Kitti,
            s => bail!("synth:{spec}: unknown resolution '{s}' (qvga, kitti)"),
        };
        let seq = Sequence::generate(SequenceId::new(suite, split, index)?, resolution, frames)?;
        let gt = Trajectory::from_se3(
            &seq.poses()
                .into_iter()
                .enumerate()
                .map(|(i, p)| (seq.frame_time(i), p))
                .collect::<Vec<_>>(),
        );
        Ok(Self {
            spec: spec.to_string(),
            seq,
            gt,
        })
    }

    /// The generated sequence (scene, motion, challenges).
    pub fn sequence(&self) -> &Sequence {
        &self.seq
    }
}

impl StereoSequence for SyntheticSequence {
    fn name(&self) -> String {
        format!("synth:{}", self.spec)
    }
    fn len(&self) -> usize {
        self.seq.frames
    }
    fn image_size(&self) -> (u32, u32) {
        (self.seq.width, self.seq.height)
    }
    fn timestamp(&self, i: usize) -> Option<f64> {
        (i < self.seq.frames).then(|| self.seq.frame_time(i))
    }
    fn frame(&self, i: usize) -> Result<StereoFrame> {
        if i >= self.seq.frames {
            bail!(
                "{}: frame {i} out of range (0..{})",
                self.name(),
                self.seq.frames
            );
        }
        let f = render::render_frame(&self.seq, i);
        let img = |v: render::View| {
            image::GrayImage::from_raw(v.width, v.height, v.image)
                .ok_or_else(|| anyhow::anyhow!("internal: rendered buffer size"))
        };
        Ok(StereoFrame {
            index: i,
            t_s: f.t_s,
            left: img(f.left)?,
            right: img(f.right)?,
        })
    }
    fn camera(&self) -> StereoCamera<f64> {
        self.seq.camera
    }
    fn ground_truth_trajectory(&self) -> Option<Trajectory> {
        Some(self.gt.clone())
    }
}
