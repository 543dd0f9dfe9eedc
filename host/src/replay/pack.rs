//! Packs any [`StereoSequence`] into the core's replay container (`.ivseq`, format in
//! `ivslam_core::tracking::replay`): the input of the Cortex-M7 replay firmware, which reads it
//! frame by frame through semihosting, and of the same replay on x86-64.
//!
//! Frames are written as they are decoded (no whole-sequence buffer). Every frame must have the
//! first frame's size (left and right) and a later timestamp than the one before; otherwise the
//! error names the frame and the partial file is removed. Images are not cropped: the firmware
//! rejects a size its preset cannot hold.

use crate::dataset::StereoSequence;
use anyhow::{bail, Context, Result};
use ivslam_core::tracking::replay::Header;
use std::io::Write;
use std::path::Path;

/// What was written.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Packed {
    /// The container's header.
    pub header: Header,
    /// File size, bytes.
    pub bytes: u64,
}

/// Writes the first `max_frames` frames (all by default) of `seq` to `out`.
pub fn pack(
    seq: &dyn StereoSequence,
    max_frames: Option<usize>,
    out: &Path,
    progress: bool,
) -> Result<Packed> {
    let r = write(seq, max_frames, out, progress);
    if r.is_err() {
        let _ = std::fs::remove_file(out);
    }
    r
}

fn write(
    seq: &dyn StereoSequence,
    max_frames: Option<usize>,
    out: &Path,
    progress: bool,
) -> Result<Packed> {
    let n = max_frames.map_or(seq.len(), |m| m.min(seq.len()));
    if n == 0 {
        bail!("{}: no frames to pack", seq.name());
    }
    let frames = u32::try_from(n).context("more than 2^32 frames")?;
    let (w, h) = seq.image_size();
    let header = Header {
        width: w,
        height: h,
        frames,
        camera: seq.camera().cast(),
    };
    let hb = header.encode();
    // The reader's own validation (camera finite and positive, sizes); the length is ours.
    Header::parse(&hb, header.file_bytes())
        .map_err(|e| anyhow::anyhow!("{}: cannot pack: {e}", seq.name()))?;
    let file = std::fs::File::create(out).with_context(|| format!("create {}", out.display()))?;
    let mut f = std::io::BufWriter::new(file);
    f.write_all(&hb)?;
    let bar = if progress {
        indicatif::ProgressBar::new(n as u64)
    } else {
        indicatif::ProgressBar::hidden()
    };
    let mut last_t: Option<i64> = None;
    for i in 0..n {
        let fr = seq
            .frame(i)
            .with_context(|| format!("{}: frame {i}", seq.name()))?;
        for (side, img) in [("left", &fr.left), ("right", &fr.right)] {
            if (img.width(), img.height()) != (w, h) {
                bail!(
                    "{}: frame {i}: {side} image is {}x{}, the sequence's is {w}x{h}",
                    seq.name(),
                    img.width(),
                    img.height()
                );
            }
        }
        let t_ns = (fr.t_s * 1e9).round() as i64;
        if last_t.is_some_and(|p| t_ns <= p) {
            bail!(
                "{}: frame {i}: timestamp {t_ns} ns is not after the previous frame's",
                seq.name()
            );
        }
        last_t = Some(t_ns);
        f.write_all(&t_ns.to_le_bytes())?;
        f.write_all(fr.left.as_raw())?;
        f.write_all(fr.right.as_raw())?;
        bar.inc(1);
    }
    f.flush()
        .with_context(|| format!("write {}", out.display()))?;
    bar.finish_and_clear();
    Ok(Packed {
        header,
        bytes: header.file_bytes(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn packs_frames_as_the_core_reads_them() {
        let seq = crate::dataset::open("synth:clean/test/0/qvga@3").unwrap();
        let path = std::env::temp_dir().join(format!("ivslam-pack-{}.ivseq", std::process::id()));
        let p = pack(seq.as_ref(), Some(2), &path, false).unwrap();
        let bytes = std::fs::read(&path).unwrap();
        let _ = std::fs::remove_file(&path);
        assert_eq!(bytes.len() as u64, p.bytes);
        let hb: [u8; 48] = bytes[..48].try_into().unwrap();
        let h = Header::parse(&hb, p.bytes).unwrap();
        assert_eq!((h.width, h.height, h.frames), (320, 240, 2));
        let f1 = seq.frame(1).unwrap();
        let at = h.frame_offset(1) as usize;
        let t = i64::from_le_bytes(bytes[at..at + 8].try_into().unwrap());
        assert_eq!(t, (f1.t_s * 1e9).round() as i64);
        let plane = 320 * 240;
        assert_eq!(&bytes[at + 8..at + 8 + plane], f1.left.as_raw().as_slice());
        assert_eq!(&bytes[at + 8 + plane..], f1.right.as_raw().as_slice());
    }
}
