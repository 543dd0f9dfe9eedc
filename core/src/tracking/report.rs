//! What the tracker says about each frame: pose, status, counts and one record per matched
//! feature (the input of training-label generation, DESIGN.md §6 "Training labels").
//!
//! Capacity: `F` feature records (the preset's feature budget); a frame never has more matched
//! features than keypoints, so the records never overflow.

use crate::geometry::Se3;

/// Tracking status of a frame.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Status {
    /// The map was (re-)initialised from this frame; the pose continues the trajectory.
    Initialized,
    /// Tracked against the map.
    Ok,
    /// No pose for this frame: tracking was lost and the frame could not re-initialise.
    Lost,
}

impl Status {
    /// Short name for CSV files.
    pub fn as_str(&self) -> &'static str {
        match self {
            Self::Initialized => "init",
            Self::Ok => "ok",
            Self::Lost => "lost",
        }
    }
}

/// Per-frame counts.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Counts {
    /// Left keypoints.
    pub features: u32,
    /// Left keypoints with a stereo depth.
    pub stereo: u32,
    /// Features matched to map (or last-frame) points before the final pose optimisation.
    pub map_matches: u32,
    /// Matches that are inliers after the final pose optimisation.
    pub inliers: u32,
    /// Live map points after the frame.
    pub map_points: u32,
    /// Keyframes in the window after the frame.
    pub keyframes: u32,
}

/// One matched feature of the final pose optimisation (outliers included).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FeatureRecord {
    /// Level-0 pixel x.
    pub x: f32,
    /// Level-0 pixel y.
    pub y: f32,
    /// Pyramid level.
    pub level: u8,
    /// Final χ² (`e²`) at the frame's pose.
    pub chi2: f32,
    /// Degrees of freedom of the residual (3 stereo, 2 mono).
    pub dof: u8,
    /// Costmap value at the keypoint (0 without a costmap).
    pub cost: u8,
    /// Whether it passed the χ² gate.
    pub inlier: bool,
}

const EMPTY_RECORD: FeatureRecord = FeatureRecord {
    x: 0.0,
    y: 0.0,
    level: 0,
    chi2: 0.0,
    dof: 0,
    cost: 0,
    inlier: false,
};

/// The tracker's account of one frame.
pub struct FrameReport<const F: usize> {
    /// Frame index (0-based, counting every frame given to the tracker).
    pub frame: u32,
    /// Timestamp, ns.
    pub t_ns: i64,
    /// Status.
    pub status: Status,
    /// `cam_from_world`, when the frame has a pose.
    pub cam_from_world: Option<Se3<f32>>,
    /// Whether tracking was lost at this frame (a failure event).
    pub failure: bool,
    /// Whether the frame became a keyframe.
    pub keyframe: bool,
    /// Counts.
    pub counts: Counts,
    len: usize,
    records: [FeatureRecord; F],
}

impl<const F: usize> Default for FrameReport<F> {
    fn default() -> Self {
        Self::new()
    }
}

impl<const F: usize> FrameReport<F> {
    /// An empty report.
    pub const fn new() -> Self {
        Self {
            frame: 0,
            t_ns: 0,
            status: Status::Lost,
            cam_from_world: None,
            failure: false,
            keyframe: false,
            counts: Counts {
                features: 0,
                stereo: 0,
                map_matches: 0,
                inliers: 0,
                map_points: 0,
                keyframes: 0,
            },
            len: 0,
            records: [EMPTY_RECORD; F],
        }
    }

    pub(crate) fn reset(&mut self, frame: u32, t_ns: i64) {
        self.frame = frame;
        self.t_ns = t_ns;
        self.status = Status::Lost;
        self.cam_from_world = None;
        self.failure = false;
        self.keyframe = false;
        self.counts = Counts::default();
        self.len = 0;
    }

    pub(crate) fn len_reset(&mut self) {
        self.len = 0;
    }

    pub(crate) fn push(&mut self, r: FeatureRecord) {
        if let Some(slot) = self.records.get_mut(self.len) {
            *slot = r;
            self.len += 1;
        }
    }

    /// One record per matched feature.
    pub fn records(&self) -> &[FeatureRecord] {
        &self.records[..self.len]
    }

    /// `world_from_cam` (the trajectory's pose), when the frame has one.
    pub fn world_from_cam(&self) -> Option<Se3<f32>> {
        self.cam_from_world.map(|t| t.inverse())
    }
}
