//! Deterministic replay of a packed stereo sequence: the one definition of the per-frame and
//! trajectory digests that the Cortex-M7 firmware (frames read through semihosting) and the
//! x86-64 tests compute and compare.
//!
//! **Container** (`.ivseq`, written by `ivslam pack`; all integers and floats little-endian):
//!
//! | offset | bytes | field |
//! |---|---|---|
//! | 0 | 8 | magic `IVSLAMSQ` |
//! | 8 | 4 | version, u32 = [`VERSION`] |
//! | 12 | 4 | width, px (u32) |
//! | 16 | 4 | height, px (u32) |
//! | 20 | 4 | frame count (u32, ≥ 1) |
//! | 24 | 20 | `fx, fy, cx, cy, baseline_m`: f32 bits of the rectified stereo camera |
//! | 44 | 4 | reserved, zero |
//! | 48 | … | per frame: `t_ns` (i64), left plane, right plane (`width·height` bytes each, rows packed) |
//!
//! The file is exactly `HEADER_BYTES + frames · (8 + 2·width·height)` bytes. The reader never
//! needs the whole sequence in memory: [`replay`] reads each frame's planes straight into
//! level 0 of the tracker's pyramids ([`crate::pyramid::Pyramid::level0_mut`]).
//!
//! **Output** (one `fmt::Write`, the same text on every target): a `seq = …` line, one `frame …`
//! line per frame (index, timestamp, status, digest of the `world_from_cam` f32 bits or `none`,
//! counts, keyframe and failure flags), then `digest.trajectory` — FNV-1a over `t_ns` (i64 LE)
//! and the 12 f32 of the row-major 3×4 `world_from_cam` of every posed frame, the same
//! definition as `ivslam replay`'s `trajectory_digest` — and the `replay.*` totals.
//!
//! **Errors**: a bad header, a file of the wrong length, a read failure, an image the preset
//! cannot hold or a frame the tracker rejects (timestamps not increasing) end the replay with a
//! [`ReplayError`] naming the frame. No panic on any input.

use super::{Config, ConfigError, NoProbe, TrackError, Tracker, Workspace};
use crate::camera::StereoCamera;
use crate::digest::Digest;
use core::fmt::{self, Write};

/// The container's magic bytes.
pub const MAGIC: [u8; 8] = *b"IVSLAMSQ";
/// The container version this code reads and writes.
pub const VERSION: u32 = 1;
/// Header size, bytes.
pub const HEADER_BYTES: usize = 48;
/// Bytes of a frame's timestamp.
pub const STAMP_BYTES: usize = 8;

/// A container header.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Header {
    /// Image width, px.
    pub width: u32,
    /// Image height, px.
    pub height: u32,
    /// Number of frames.
    pub frames: u32,
    /// The rectified stereo camera (level-0 intrinsics).
    pub camera: StereoCamera<f32>,
}

/// Why a container cannot be read.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ContainerError {
    /// Fewer than [`HEADER_BYTES`] bytes.
    TooShort {
        /// File length, bytes.
        len: u64,
    },
    /// The magic bytes are not [`MAGIC`].
    BadMagic,
    /// Another version.
    Version(u32),
    /// Width, height or frame count is zero, or the reserved word is not.
    BadHeader,
    /// A camera parameter is not finite, or fx, fy or the baseline is not positive.
    BadCamera,
    /// The file length is not what the header implies (truncated or trailing bytes).
    Length {
        /// Bytes the header implies.
        expected: u64,
        /// Bytes the file has.
        got: u64,
    },
}

impl fmt::Display for ContainerError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match *self {
            Self::TooShort { len } => write!(
                f,
                "{len} bytes, shorter than the {HEADER_BYTES}-byte header"
            ),
            Self::BadMagic => write!(f, "not an ivslam sequence (bad magic)"),
            Self::Version(v) => write!(f, "container version {v}, this build reads {VERSION}"),
            Self::BadHeader => write!(
                f,
                "header has a zero size or frame count, or reserved bytes set"
            ),
            Self::BadCamera => write!(
                f,
                "camera has a non-finite value or a non-positive fx, fy or baseline"
            ),
            Self::Length { expected, got } => write!(
                f,
                "file is {got} bytes, the header implies {expected} (truncated or corrupt)"
            ),
        }
    }
}

impl core::error::Error for ContainerError {}

fn u32_at(b: &[u8; HEADER_BYTES], at: usize) -> u32 {
    let mut w = [0u8; 4];
    w.copy_from_slice(&b[at..at + 4]);
    u32::from_le_bytes(w)
}

impl Header {
    /// Bytes of one frame record (saturating: a parsed header never saturates).
    pub fn record_bytes(&self) -> u64 {
        (2 * u64::from(self.width))
            .saturating_mul(u64::from(self.height))
            .saturating_add(STAMP_BYTES as u64)
    }

    /// Bytes of the whole container (saturating).
    pub fn file_bytes(&self) -> u64 {
        self.frame_offset(self.frames)
    }

    /// Offset of frame `i`'s record (saturating).
    pub fn frame_offset(&self, i: u32) -> u64 {
        u64::from(i)
            .saturating_mul(self.record_bytes())
            .saturating_add(HEADER_BYTES as u64)
    }

    /// Parses and validates a header; `file_len` is the container's length in bytes.
    pub fn parse(b: &[u8; HEADER_BYTES], file_len: u64) -> Result<Self, ContainerError> {
        if b[..8] != MAGIC {
            return Err(ContainerError::BadMagic);
        }
        let version = u32_at(b, 8);
        if version != VERSION {
            return Err(ContainerError::Version(version));
        }
        let (width, height, frames) = (u32_at(b, 12), u32_at(b, 16), u32_at(b, 20));
        if width == 0 || height == 0 || frames == 0 || u32_at(b, 44) != 0 {
            return Err(ContainerError::BadHeader);
        }
        let f = |at: usize| f32::from_bits(u32_at(b, at));
        let camera = StereoCamera::new(f(24), f(28), f(32), f(36), f(40))
            .map_err(|_| ContainerError::BadCamera)?;
        let h = Self {
            width,
            height,
            frames,
            camera,
        };
        // Saturated sizes (u32 fields can imply more than 2^64 bytes) never equal a real
        // file length below u64::MAX.
        let expected = h.file_bytes();
        if expected == file_len && expected != u64::MAX {
            Ok(h)
        } else {
            Err(ContainerError::Length {
                expected,
                got: file_len,
            })
        }
    }

    /// The header's bytes.
    pub fn encode(&self) -> [u8; HEADER_BYTES] {
        let mut b = [0u8; HEADER_BYTES];
        b[..8].copy_from_slice(&MAGIC);
        let c = &self.camera;
        let words = [
            VERSION,
            self.width,
            self.height,
            self.frames,
            c.fx().to_bits(),
            c.fy().to_bits(),
            c.cx().to_bits(),
            c.cy().to_bits(),
            c.baseline_m().to_bits(),
            0,
        ];
        for (k, w) in words.iter().enumerate() {
            b[8 + 4 * k..12 + 4 * k].copy_from_slice(&w.to_le_bytes());
        }
        b
    }
}

/// Random-access reads of the container (semihosting `SEEK`+`READ` on a board, a byte slice
/// or a file on a host).
pub trait ReadAt {
    /// The reader's error.
    type Error;
    /// Fills `buf` with the bytes at `offset` (all of them, or an error).
    fn read_exact_at(&mut self, offset: u64, buf: &mut [u8]) -> Result<(), Self::Error>;
}

impl ReadAt for &[u8] {
    type Error = ();
    fn read_exact_at(&mut self, offset: u64, buf: &mut [u8]) -> Result<(), ()> {
        let start = usize::try_from(offset).map_err(|_| ())?;
        let end = start.checked_add(buf.len()).ok_or(())?;
        buf.copy_from_slice(self.get(start..end).ok_or(())?);
        Ok(())
    }
}

/// Why a replay stopped.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum ReplayError<E> {
    /// The container is invalid.
    Container(ContainerError),
    /// Reading the header (`frame` = `None`) or frame `frame` failed.
    Read {
        /// The frame being read, if any.
        frame: Option<u32>,
        /// The reader's error.
        error: E,
    },
    /// The images are larger than the tracker's preset.
    TooLarge {
        /// Width, px.
        width: u32,
        /// Height, px.
        height: u32,
    },
    /// The tracker rejected the camera.
    Config(ConfigError),
    /// The tracker rejected frame `frame`.
    Track {
        /// The frame.
        frame: u32,
        /// Why.
        error: TrackError,
    },
    /// Writing the output failed.
    Write,
}

impl<E: fmt::Debug> fmt::Display for ReplayError<E> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::Container(e) => write!(f, "container: {e}"),
            Self::Read { frame: None, error } => write!(f, "reading the header failed: {error:?}"),
            Self::Read {
                frame: Some(i),
                error,
            } => write!(f, "reading frame {i} failed: {error:?}"),
            Self::TooLarge { width, height } => {
                write!(f, "images are {width}×{height}, larger than the preset")
            }
            Self::Config(e) => write!(f, "tracker: {e}"),
            Self::Track { frame, error } => write!(f, "frame {frame}: {error}"),
            Self::Write => write!(f, "writing the output failed"),
        }
    }
}

impl<E> From<fmt::Error> for ReplayError<E> {
    fn from(_: fmt::Error) -> Self {
        Self::Write
    }
}

/// Totals of a replay.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Summary {
    /// Frames tracked.
    pub frames: u32,
    /// Frames with a pose.
    pub posed: u32,
    /// Failure events.
    pub failures: u32,
    /// Keyframes made.
    pub keyframes: u32,
    /// The trajectory digest (`digest.trajectory`).
    pub trajectory_digest: u64,
}

/// Feeds `world_from_cam` (row-major 3×4, f32 bits) to `d`.
fn pose_into(d: &mut Digest, p: &crate::geometry::Se3<f32>) {
    let r = p.rot.matrix();
    for i in 0..3 {
        for j in 0..3 {
            d.f32(r[(i, j)]);
        }
        d.f32(p.trans[i]);
    }
}

/// Replays the container read through `src` (`file_len` bytes) with `tracker` (reconfigured
/// for the container's camera with [`Config::for_features`], the host's `--preset` setting; no
/// costmap: the baseline) and writes the report to `out` (see the module docs). Each frame's
/// planes are read straight into the workspace's pyramids.
#[allow(clippy::too_many_arguments)]
pub fn replay<
    R: ReadAt,
    const F: usize,
    const M: usize,
    const W: usize,
    const B: usize,
    const P: usize,
    const RB: usize,
    const WID: usize,
    const C: usize,
    const KF: usize,
    const BP: usize,
    const O: usize,
>(
    src: &mut R,
    file_len: u64,
    tracker: &mut Tracker<F, M, W>,
    ws: &mut Workspace<B, P, RB, WID, C, F, KF, BP, O>,
    out: &mut dyn Write,
) -> Result<Summary, ReplayError<R::Error>> {
    if file_len < HEADER_BYTES as u64 {
        return Err(ReplayError::Container(ContainerError::TooShort {
            len: file_len,
        }));
    }
    let mut hb = [0u8; HEADER_BYTES];
    src.read_exact_at(0, &mut hb)
        .map_err(|error| ReplayError::Read { frame: None, error })?;
    let h = Header::parse(&hb, file_len).map_err(ReplayError::Container)?;
    let (w, hh) = (h.width as usize, h.height as usize);
    let too_large = || ReplayError::TooLarge {
        width: h.width,
        height: h.height,
    };
    if w > WID || w.checked_mul(hh).is_none_or(|n| n > P) {
        return Err(too_large());
    }
    tracker
        .reconfigure(h.camera, Config::for_features(F))
        .map_err(ReplayError::Config)?;
    let (levels, scale) = (tracker.config().levels, tracker.config().scale_factor);
    writeln!(out, "seq = {}x{} frames={}", h.width, h.height, h.frames)?;
    let mut traj = Digest::new();
    let mut sum = Summary {
        frames: 0,
        posed: 0,
        failures: 0,
        keyframes: 0,
        trajectory_digest: 0,
    };
    for i in 0..h.frames {
        let read_err = |error| ReplayError::Read {
            frame: Some(i),
            error,
        };
        let at = h.frame_offset(i);
        let mut stamp = [0u8; STAMP_BYTES];
        src.read_exact_at(at, &mut stamp).map_err(read_err)?;
        let t_ns = i64::from_le_bytes(stamp);
        let plane = (w * hh) as u64;
        let left = ws.left_pyramid.level0_mut(w, hh).map_err(|_| too_large())?;
        src.read_exact_at(at + STAMP_BYTES as u64, left)
            .map_err(read_err)?;
        let right = ws
            .right_pyramid
            .level0_mut(w, hh)
            .map_err(|_| too_large())?;
        src.read_exact_at(at + STAMP_BYTES as u64 + plane, right)
            .map_err(read_err)?;
        for p in [&mut ws.left_pyramid, &mut ws.right_pyramid] {
            p.build_in_place(w, hh, levels, scale)
                .map_err(|_| too_large())?;
        }
        let r = tracker
            .track_pyramids(t_ns, None, ws, &mut NoProbe)
            .map_err(|error| ReplayError::Track { frame: i, error })?;
        sum.frames += 1;
        let c = r.counts;
        write!(
            out,
            "frame {i} t_ns={t_ns} status={} pose=",
            r.status.as_str()
        )?;
        match r.world_from_cam() {
            Some(p) => {
                let mut d = Digest::new();
                pose_into(&mut d, &p);
                write!(out, "{:#018x}", d.value())?;
                traj.bytes(&t_ns.to_le_bytes());
                pose_into(&mut traj, &p);
                sum.posed += 1;
            }
            None => write!(out, "none")?,
        }
        writeln!(
            out,
            " features={} stereo={} map_matches={} inliers={} map_points={} keyframes={} kf={} failure={}",
            c.features,
            c.stereo,
            c.map_matches,
            c.inliers,
            c.map_points,
            c.keyframes,
            u8::from(r.keyframe),
            u8::from(r.failure)
        )?;
        sum.failures += u32::from(r.failure);
    }
    sum.trajectory_digest = traj.value();
    sum.keyframes = tracker.stats().keyframes;
    writeln!(out, "digest.trajectory = {:#018x}", sum.trajectory_digest)?;
    writeln!(out, "replay.frames = {}", sum.frames)?;
    writeln!(out, "replay.posed = {}", sum.posed)?;
    writeln!(out, "replay.failures = {}", sum.failures)?;
    writeln!(out, "replay.keyframes = {}", sum.keyframes)?;
    Ok(sum)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn header() -> Header {
        Header {
            width: 4,
            height: 2,
            frames: 3,
            camera: StereoCamera::new(200.0, 201.0, 1.5, 0.5, 0.12).unwrap(),
        }
    }

    #[test]
    fn header_round_trips_and_sizes() {
        let h = header();
        assert_eq!(h.record_bytes(), 8 + 16);
        assert_eq!(h.file_bytes(), 48 + 3 * 24);
        assert_eq!(h.frame_offset(2), 48 + 48);
        assert_eq!(Header::parse(&h.encode(), h.file_bytes()), Ok(h));
    }

    #[test]
    fn rejects_corrupt_headers() {
        let h = header();
        let n = h.file_bytes();
        assert_eq!(
            Header::parse(&h.encode(), n - 1),
            Err(ContainerError::Length {
                expected: n,
                got: n - 1
            })
        );
        let mut b = h.encode();
        b[0] = b'X';
        assert_eq!(Header::parse(&b, n), Err(ContainerError::BadMagic));
        let mut b = h.encode();
        b[8] = 2;
        assert_eq!(Header::parse(&b, n), Err(ContainerError::Version(2)));
        let mut b = h.encode();
        b[20..24].copy_from_slice(&0u32.to_le_bytes());
        assert_eq!(Header::parse(&b, 48), Err(ContainerError::BadHeader));
        let mut b = h.encode();
        b[40..44].copy_from_slice(&f32::NAN.to_bits().to_le_bytes());
        assert_eq!(Header::parse(&b, n), Err(ContainerError::BadCamera));
        let mut b = h.encode();
        b[40..44].copy_from_slice(&(-0.1f32).to_bits().to_le_bytes());
        assert_eq!(Header::parse(&b, n), Err(ContainerError::BadCamera));
        // Sizes whose product overflows u64 are a length error, not an overflow.
        let mut b = h.encode();
        b[12..24].copy_from_slice(&[0xff; 12]);
        assert!(matches!(
            Header::parse(&b, n),
            Err(ContainerError::Length { .. })
        ));
    }

    #[test]
    fn slice_reader_checks_bounds() {
        let data = [1u8, 2, 3];
        let mut r: &[u8] = &data;
        let mut buf = [0u8; 2];
        assert_eq!(r.read_exact_at(1, &mut buf), Ok(()));
        assert_eq!(buf, [2, 3]);
        assert_eq!(r.read_exact_at(2, &mut buf), Err(()));
        assert_eq!(r.read_exact_at(u64::MAX, &mut buf), Err(()));
    }
}
