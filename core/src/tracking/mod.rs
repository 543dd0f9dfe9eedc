//! Stereo tracking, the V-SLAM baseline (ORB-SLAM2's tracking and local mapping, single thread,
//! fixed memory; DESIGN.md §6 "Tracking").
//!
//! One call per stereo frame. Its steps:
//!
//! 1. **Initialise** (first frame, or after a loss): with at least `init_min_features` keypoints,
//!    every keypoint with stereo depth becomes a map point and the frame the first keyframe. The
//!    pose continues the trajectory from the last pose (identity at the start).
//! 2. **Predict** with a constant-velocity model: `T_pred = V·T_last`, `V = T_last·T_prev⁻¹`.
//! 3. **Motion search**: the last frame's matched map points are projected with `T_pred` and
//!    matched (with the point's descriptor, as ORB-SLAM2) within `search_radius_px · scale(level)` (7 px for stereo), at levels ±1, Hamming
//!    ≤ `TH_HIGH`, with the rotation-consistency histogram; fewer than 20 matches doubles the
//!    radius; a second failure retries from the last pose without velocity; fewer than 20
//!    matches then is a loss. Pose-only optimisation must keep ≥ 10 map inliers.
//! 4. **Local map**: every live map point not yet matched is projected (frustum, distance and
//!    viewing-angle checks, predicted level), matched with the 0.8 ratio test, and the pose is
//!    optimised again; ≥ 30 inliers is success, fewer a loss.
//! 5. **Keyframe decision** (ORB-SLAM2 `NeedNewKeyFrame` with local mapping always idle, so only
//!    condition c2 decides): fewer inliers than 0.75 × the reference keyframe's tracked points, or
//!    fewer than 100 tracked close points while more than 70 close points are untracked; and more
//!    than 15 inliers. Ours adds: fewer than 60 inliers (see [`KF_LOW_INLIER_FACTOR`]).
//! 6. **New keyframe**: it observes its inlier points; stereo keypoints without a point become
//!    points (every close one, and at least the 100 nearest); recently created points are culled
//!    (found/visible < 0.25, or seen by a single keyframe two keyframes later); the oldest
//!    keyframe leaves a full window and points no keyframe observes are removed; then the
//!    sliding-window BA runs and drops its outlier observations.
//! 7. **Loss**: a failure event is reported and counted, the map and window are cleared and the
//!    tracker re-initialises from the current frame (or the next one that has enough keypoints).
//!
//! **Memory.** `Tracker<F, M, W>`: `F` features per frame, `M` map points, `W` window keyframes
//! (the preset's `MAX_FEATURES`, `MAX_MAP_POINTS`, `WINDOW_KEYFRAMES`); `size_of` is fixed
//! and listed in the preset's components. The map evicts by the rule of [`map`] when full.
//! **Work** per frame is bounded by `O(F·(W+1) + M)` projections plus the fixed optimiser passes.
//! **Determinism**: all loops run in index order; the only sort has a total key ending in the
//! feature index.

pub mod frame;
pub mod frontend;
pub mod map;
pub mod pose;
pub mod replay;
pub mod report;
pub mod window;

use crate::ba::{huber_delta, Measurement, WindowBa, WindowConfig, WindowObservation};
use crate::camera::StereoCamera;
use crate::costmap::{quality, CostmapView};
use crate::geometry::Se3;
use crate::math;
use crate::pyramid::Scales;
use frame::{hamming, Desc, Frame};
pub use frontend::Workspace;
use map::{MapPoint, MapPoints, NO_POINT};
use pose::{optimize_pose, PoseObs, PoseOut};
pub use report::{Counts, FeatureRecord, FrameReport, Status};
use window::{KfObs, Window};

/// Descriptor distance accepted by projection searches (ORB-SLAM2 `ORBmatcher::TH_HIGH`).
pub use crate::matcher::TH_HIGH;
/// Search radius of the motion-model search, px at level 0 (ORB-SLAM2 stereo `th = 7`).
pub const SEARCH_RADIUS_PX: f32 = 7.0;
/// Motion-search matches below which the radius is doubled, and below which tracking fails
/// (ORB-SLAM2 `TrackWithMotionModel`).
pub const MIN_MOTION_MATCHES: usize = 20;
/// Map inliers needed after the motion-model pose optimisation (ORB-SLAM2).
pub const MIN_MOTION_INLIERS: usize = 10;
/// Inliers needed after local-map tracking (ORB-SLAM2 `TrackLocalMap`).
pub const MIN_LOCAL_INLIERS: usize = 30;
/// Keypoints needed to initialise, per 2000 of the feature budget (ORB-SLAM2: 500 of 2000).
pub const INIT_MIN_FEATURES_PER_2000: usize = 500;
/// Close-point threshold in baselines (ORB-SLAM2 `ThDepth` of its stereo settings).
pub const CLOSE_DEPTH_BASELINES: f32 = 35.0;
/// Keyframe decision: tracked close points below this … (ORB-SLAM2 `NeedNewKeyFrame`).
pub const KF_TRACKED_CLOSE_MAX: usize = 100;
/// … while untracked close points exceed this (ORB-SLAM2).
pub const KF_UNTRACKED_CLOSE_MIN: usize = 70;
/// Keyframe decision: inliers below this fraction of the reference keyframe's points (stereo).
pub const KF_REF_RATIO: f32 = 0.75;
/// The same ratio while the map has a single keyframe (ORB-SLAM2).
pub const KF_REF_RATIO_FIRST: f32 = 0.4;
/// Inliers a frame needs to become a keyframe (ORB-SLAM2 `mnMatchesInliers > 15`).
pub const KF_MIN_INLIERS: usize = 15;
/// A keyframe is also made when inliers fall below this multiple of [`MIN_LOCAL_INLIERS`]
/// (ours, not ORB-SLAM2's: without its local-mapping triangulation the map grows only from
/// keyframes' stereo points, so it must be refreshed before tracking drops to the loss threshold).
pub const KF_LOW_INLIER_FACTOR: usize = 2;
/// New points per keyframe beyond the close ones (ORB-SLAM2 `CreateNewKeyFrame`: 100).
pub const NEW_POINTS_MIN: usize = 100;
/// Local-map ratio test between the best and second-best descriptor (ORB-SLAM2 `0.8`).
pub const NN_RATIO: f32 = 0.8;
/// Local-map search radius factor when the viewing angle is nearly frontal (ORB-SLAM2
/// `RadiusByViewingCos`: 2.5 for cos > 0.998, else 4.0).
pub const RADIUS_FRONTAL: f32 = 2.5;
/// See [`RADIUS_FRONTAL`].
pub const RADIUS_OBLIQUE: f32 = 4.0;
/// `cos` above which a view counts as frontal (ORB-SLAM2).
pub const FRONTAL_COS: f32 = 0.998;
/// Smallest cosine between the mean viewing direction and the current one (ORB-SLAM2 `0.5`).
pub const MIN_VIEW_COS: f32 = 0.5;
/// Scale-invariance distance band slack (ORB-SLAM2 `0.8·min`, `1.2·max`).
pub const DIST_SLACK_MIN: f32 = 0.8;
/// See [`DIST_SLACK_MIN`].
pub const DIST_SLACK_MAX: f32 = 1.2;
/// Culling: found/visible below this removes a recent point (ORB-SLAM2 `MapPointCulling`).
pub const CULL_FOUND_RATIO: f32 = 0.25;
/// Culling: a point this many keyframes old seen by at most [`CULL_MAX_OBS`] keyframes goes.
pub const CULL_AGE_KF: u32 = 2;
/// See [`CULL_AGE_KF`] (ORB-SLAM2's 3 observations with stereo counted twice ≈ 1 keyframe).
pub const CULL_MAX_OBS: u8 = 1;
/// Points older than this many keyframes are no longer culled (ORB-SLAM2 `>= 3`).
pub const CULL_RECENT_KF: u32 = 3;

/// Tracker settings. Defaults are ORB-SLAM2's stereo settings.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Config {
    /// Keypoints needed to (re-)initialise.
    pub init_min_features: usize,
    /// Motion-search radius, px at level 0.
    pub search_radius_px: f32,
    /// Close-point threshold, baselines.
    pub close_depth_baselines: f32,
    /// Check rotation consistency in the motion search.
    pub check_orientation: bool,
    /// Pyramid levels of the features.
    pub levels: usize,
    /// Pyramid scale factor.
    pub scale_factor: f32,
}

impl Config {
    /// ORB-SLAM2 defaults for a feature budget of `max_features`.
    pub const fn for_features(max_features: usize) -> Self {
        Self {
            init_min_features: max_features * INIT_MIN_FEATURES_PER_2000 / 2000,
            search_radius_px: SEARCH_RADIUS_PX,
            close_depth_baselines: CLOSE_DEPTH_BASELINES,
            check_orientation: true,
            levels: crate::preset::LEVELS,
            scale_factor: crate::preset::SCALE_FACTOR,
        }
    }
}

/// Counters over the tracker's life.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Stats {
    /// Frames given to the tracker (accepted ones).
    pub frames: u32,
    /// Frames with a pose.
    pub posed: u32,
    /// (Re-)initialisations.
    pub initializations: u32,
    /// Failure events (tracking lost).
    pub failures: u32,
    /// Keyframes made.
    pub keyframes: u32,
    /// Map points created.
    pub points_created: u32,
    /// Map points removed by culling.
    pub points_culled: u32,
    /// Map points removed because no window keyframe observes them any more.
    pub points_dropped: u32,
    /// Map points evicted because the map was full.
    pub points_evicted: u32,
    /// New points not made because a keyframe's observation list was full.
    pub obs_full: u32,
    /// Motion searches that needed the doubled radius.
    pub search_widened: u32,
    /// Motion searches that fell back to the last pose without velocity.
    pub search_no_velocity: u32,
    /// Observations dropped as outliers by the sliding-window BA.
    pub ba_outliers: u32,
    /// Sliding-window BA runs.
    pub ba_runs: u32,
}

/// Why a frame was rejected (the tracker's state is unchanged).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum TrackError {
    /// The timestamp is not after the previous frame's.
    TimeNotIncreasing {
        /// The previous frame's timestamp, ns.
        previous_ns: i64,
        /// This frame's, ns.
        got_ns: i64,
    },
    /// The right image's size differs from the left's.
    StereoSizeMismatch,
    /// The image exceeds the preset.
    TooLarge {
        /// Width, px.
        width: usize,
        /// Height, px.
        height: usize,
    },
    /// The costmap grid does not cover the image.
    CostmapMismatch,
    /// Feature extraction or stereo matching failed.
    Frontend,
    /// Fewer descriptors than features were given.
    MissingDescriptors,
    /// [`Tracker::track_pyramids`]: a pyramid is not built, or not with the tracker's levels
    /// and scale factor.
    PyramidMismatch,
}

impl core::fmt::Display for TrackError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match *self {
            Self::TimeNotIncreasing {
                previous_ns,
                got_ns,
            } => write!(
                f,
                "timestamp {got_ns} ns is not after the previous frame's {previous_ns} ns"
            ),
            Self::StereoSizeMismatch => write!(f, "right image size differs from the left"),
            Self::TooLarge { width, height } => {
                write!(f, "image {width}×{height} exceeds the preset")
            }
            Self::CostmapMismatch => write!(f, "costmap grid does not cover the image"),
            Self::Frontend => write!(f, "feature extraction failed"),
            Self::MissingDescriptors => write!(f, "fewer descriptors than features"),
            Self::PyramidMismatch => {
                write!(f, "pyramid not built with the tracker's levels and scale")
            }
        }
    }
}

impl core::error::Error for TrackError {}

/// Why a tracker could not be made.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ConfigError {
    /// Levels outside `1..=8` or scale factor outside `(1, 4]`.
    Pyramid,
    /// A threshold is not finite or not positive.
    Threshold,
}

impl core::fmt::Display for ConfigError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.write_str(match self {
            Self::Pyramid => "pyramid levels or scale factor out of range",
            Self::Threshold => "tracker threshold is not a positive finite number",
        })
    }
}

impl core::error::Error for ConfigError {}

/// Stages of a frame, for host-side timing (the core has no clock).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Stage {
    /// ORB extraction, both images.
    Extract,
    /// Stereo matching.
    Stereo,
    /// Motion-model search and pose optimisation.
    Motion,
    /// Local-map search and pose optimisation.
    LocalMap,
    /// Keyframe creation and culling.
    Keyframe,
    /// Sliding-window bundle adjustment.
    Ba,
    /// The frame is done.
    Done,
}

/// Receives stage boundaries (the host times them; the core does not).
pub trait Probe {
    /// Called when `stage` starts (and with [`Stage::Done`] at the end).
    fn enter(&mut self, stage: Stage);
}

/// A probe that does nothing.
pub struct NoProbe;
impl Probe for NoProbe {
    fn enter(&mut self, _stage: Stage) {}
}

/// A matched point of the last frame, kept for the motion-model search.
#[derive(Clone, Copy, Debug)]
struct LastPoint {
    /// Map point id.
    point: u16,
    /// Level of the keypoint it was matched to.
    level: u8,
    /// Orientation of that keypoint, degrees.
    angle_deg: f32,
}

const EMPTY_LAST: LastPoint = LastPoint {
    point: NO_POINT,
    level: 0,
    angle_deg: 0.0,
};

/// The stereo tracker with `F` features per frame, `M` map points and `W` window keyframes.
pub struct Tracker<const F: usize, const M: usize, const W: usize> {
    cam: StereoCamera<f32>,
    config: Config,
    scales: Scales,
    log_scale: f32,
    frame: Frame<F>,
    map: MapPoints<M>,
    window: Window<F, W>,
    report: FrameReport<F>,
    /// Per current feature: matched map point id or [`NO_POINT`].
    match_id: [u16; F],
    /// Per current feature: rotation bin of its motion-search match.
    match_bin: [u8; F],
    /// Pose optimisation scratch: observations, the feature each came from, outputs.
    pose_obs: [PoseObs; F],
    pose_src: [u16; F],
    pose_out: [PoseOut; F],
    /// New-point candidates: (depth bits, feature index), sorted.
    order: [(u32, u16); F],
    last: [LastPoint; F],
    last_len: usize,
    last_pose: Se3<f32>,
    velocity: Option<Se3<f32>>,
    initialized: bool,
    frame_index: u32,
    last_t_ns: Option<i64>,
    /// Per map slot: its index in the window-BA problem (or [`NO_POINT`]).
    ba_index: [u16; M],
    stats: Stats,
}

#[inline]
fn q_of(cost: u8, use_cost: bool) -> f32 {
    if use_cost {
        quality(cost)
    } else {
        1.0
    }
}

#[inline]
fn is_match(id: u16) -> bool {
    id != NO_POINT
}

impl<const F: usize, const M: usize, const W: usize> Tracker<F, M, W> {
    /// `size_of` of the tracker's parts, for the preset's memory audit: map points, keyframe
    /// window, current frame, frame report, and the rest (match tables, optimiser scratch, the
    /// last frame's points).
    pub const MEMORY: [(&'static str, usize); 5] = {
        let map = core::mem::size_of::<MapPoints<M>>();
        let window = core::mem::size_of::<Window<F, W>>();
        let frame = core::mem::size_of::<Frame<F>>();
        let report = core::mem::size_of::<FrameReport<F>>();
        let total = core::mem::size_of::<Self>();
        [
            ("tracker: map points", map),
            ("tracker: keyframe window", window),
            ("tracker: frame features", frame),
            ("tracker: frame report", report),
            (
                "tracker: match tables, scratch, last frame",
                total - map - window - frame - report,
            ),
        ]
    };

    /// A tracker for `cam` (rectified, level-0 intrinsics of the images it will get).
    pub fn new(cam: StereoCamera<f32>, config: Config) -> Result<Self, ConfigError> {
        let mut t = Self::empty(cam);
        t.reconfigure(cam, config)?;
        Ok(t)
    }

    /// An unconfigured tracker with the default configuration for `F` features (a `const fn`
    /// for `static` placement; [`Tracker::reconfigure`] sets another camera or configuration).
    pub const fn empty(cam: StereoCamera<f32>) -> Self {
        Self {
            cam,
            config: Config::for_features(F),
            scales: Scales::new(crate::preset::LEVELS, crate::preset::SCALE_FACTOR),
            log_scale: 0.182_321_56, // ln 1.2
            frame: Frame::new(),
            map: MapPoints::new(),
            window: Window::new(),
            report: FrameReport::new(),
            match_id: [NO_POINT; F],
            match_bin: [0; F],
            pose_obs: [pose::EMPTY_OBS; F],
            pose_src: [0; F],
            pose_out: [PoseOut {
                chi2: 0.0,
                inlier: false,
            }; F],
            order: [(0, 0); F],
            last: [EMPTY_LAST; F],
            last_len: 0,
            last_pose: Se3::IDENTITY,
            velocity: None,
            initialized: false,
            frame_index: 0,
            last_t_ns: None,
            ba_index: [NO_POINT; M],
            stats: Stats {
                frames: 0,
                posed: 0,
                initializations: 0,
                failures: 0,
                keyframes: 0,
                points_created: 0,
                points_culled: 0,
                points_dropped: 0,
                points_evicted: 0,
                obs_full: 0,
                search_widened: 0,
                search_no_velocity: 0,
                ba_outliers: 0,
                ba_runs: 0,
            },
        }
    }

    /// Sets the camera and configuration and resets all state.
    pub fn reconfigure(
        &mut self,
        cam: StereoCamera<f32>,
        config: Config,
    ) -> Result<(), ConfigError> {
        let scales = Scales::checked(config.levels, config.scale_factor)
            .map_err(|_| ConfigError::Pyramid)?;
        let ok = |v: f32| v > 0.0 && v.is_finite();
        if !(ok(config.search_radius_px) && ok(config.close_depth_baselines)) {
            return Err(ConfigError::Threshold);
        }
        self.cam = cam;
        self.config = config;
        self.scales = scales;
        self.log_scale = math::ln(config.scale_factor);
        self.reset();
        Ok(())
    }

    /// Forgets the map, the trajectory and the counters.
    pub fn reset(&mut self) {
        self.map.clear();
        self.map.evicted = 0;
        self.window.clear();
        self.last_len = 0;
        self.last_pose = Se3::IDENTITY;
        self.velocity = None;
        self.initialized = false;
        self.frame_index = 0;
        self.last_t_ns = None;
        self.stats = Stats::default();
    }

    /// The camera.
    pub fn camera(&self) -> &StereoCamera<f32> {
        &self.cam
    }
    /// The configuration.
    pub fn config(&self) -> &Config {
        &self.config
    }
    /// Counters so far.
    pub fn stats(&self) -> Stats {
        let mut s = self.stats;
        s.points_evicted = self.map.evicted;
        s
    }
    /// The map.
    pub fn map(&self) -> &MapPoints<M> {
        &self.map
    }
    /// The keyframe window.
    pub fn window(&self) -> &Window<F, W> {
        &self.window
    }
    /// The last frame's report.
    pub fn report(&self) -> &FrameReport<F> {
        &self.report
    }
    /// The current frame's features (fill it, then call [`Tracker::track_frame`]).
    pub fn frame_mut(&mut self) -> &mut Frame<F> {
        &mut self.frame
    }
    /// The current frame's features.
    pub fn frame(&self) -> &Frame<F> {
        &self.frame
    }

    /// Checks a frame's timestamp before it is processed.
    pub fn check_time(&self, t_ns: i64) -> Result<(), TrackError> {
        match self.last_t_ns {
            Some(p) if t_ns <= p => Err(TrackError::TimeNotIncreasing {
                previous_ns: p,
                got_ns: t_ns,
            }),
            _ => Ok(()),
        }
    }

    /// Tracks the features already in [`Tracker::frame_mut`] (keypoints, stereo, costs; the grid
    /// is rebuilt here), whose descriptors are `descs` (same indices). `use_cost` scales each
    /// observation's Huber threshold by the quality of its cost (the introspective mode).
    pub fn track_frame(
        &mut self,
        descs: &[Desc],
        t_ns: i64,
        use_cost: bool,
        probe: &mut dyn Probe,
    ) -> Result<&FrameReport<F>, TrackError> {
        self.check_time(t_ns)?;
        let n = self.frame.len();
        let Some(descs) = descs.get(..n) else {
            return Err(TrackError::MissingDescriptors);
        };
        self.last_t_ns = Some(t_ns);
        let fi = self.frame_index;
        self.frame_index = self.frame_index.wrapping_add(1);
        self.stats.frames += 1;
        self.report.reset(fi, t_ns);
        self.frame.build_grid();
        self.match_id[..n].fill(NO_POINT);
        self.report.counts.features = n as u32;
        self.report.counts.stereo = self.frame.stereo_count() as u32;

        if self.initialized {
            probe.enter(Stage::Motion);
            match self.track_with_map(descs, fi, use_cost, probe) {
                Some(pose) => {
                    self.report.status = Status::Ok;
                    self.report.cam_from_world = Some(pose);
                    self.velocity = Some(pose * self.last_pose.inverse());
                    self.last_pose = pose;
                    probe.enter(Stage::Keyframe);
                    if self.need_keyframe() {
                        self.insert_keyframe(descs, fi, &pose);
                        self.report.keyframe = true;
                    }
                }
                None => {
                    self.report.failure = true;
                    self.stats.failures += 1;
                    self.initialized = false;
                    self.map.clear();
                    self.window.clear();
                    self.velocity = None;
                    self.last_len = 0;
                }
            }
        }
        if !self.initialized {
            self.match_id[..n].fill(NO_POINT);
            self.report.counts.map_matches = 0;
            self.report.counts.inliers = 0;
            self.report.len_reset();
            probe.enter(Stage::Keyframe);
            if self.initialize(descs, fi) {
                self.report.status = Status::Initialized;
                self.report.cam_from_world = Some(self.last_pose);
                self.report.keyframe = true;
            }
        }
        if self.report.cam_from_world.is_some() {
            self.stats.posed += 1;
            self.remember_last();
        }
        self.report.counts.map_points = self.map.live() as u32;
        self.report.counts.keyframes = self.window.len() as u32;
        probe.enter(Stage::Done);
        Ok(&self.report)
    }

    /// Stereo initialisation from the current frame at `self.last_pose`.
    fn initialize(&mut self, descs: &[Desc], fi: u32) -> bool {
        if self.frame.len() < self.config.init_min_features.max(1) {
            return false;
        }
        self.map.clear();
        self.window.clear();
        let pose = self.last_pose;
        let seq = self.window.push(fi, pose).seq;
        let mut made = 0u32;
        for i in 0..self.frame.len() {
            if self.frame.features()[i].has_depth() && self.create_point(descs, i, &pose, seq) {
                made += 1;
            }
        }
        if made == 0 {
            self.window.clear();
            return false;
        }
        self.stats.initializations += 1;
        self.stats.keyframes += 1;
        self.initialized = true;
        self.velocity = None;
        true
    }

    /// Makes a map point from stereo feature `i` seen at `cam_from_world` and adds the
    /// observation to the newest keyframe (`seq`). Returns whether it was made.
    fn create_point(
        &mut self,
        descs: &[Desc],
        i: usize,
        cam_from_world: &Se3<f32>,
        seq: u32,
    ) -> bool {
        let f = self.frame.features()[i];
        let p_c = self
            .cam
            .unproject(&nalgebra::Vector2::new(f.x, f.y), f.depth_m);
        let world_from_cam = cam_from_world.inverse();
        let p_w = world_from_cam.act(&p_c);
        let dir = p_w - world_from_cam.trans;
        let dist = math::sqrt(dir.dot(&dir));
        if !(dist > 0.0) || !dist.is_finite() {
            return false;
        }
        let mut mp = MapPoint {
            pos_w: p_w,
            normal_q: [0, 0, 127],
            desc: descs[i],
            max_dist_m: dist * self.scales.scale(usize::from(f.level)),
            visible: 1,
            found: 1,
            n_obs: 1,
            first_kf: seq,
            last_kf: seq,
            stamp: u32::MAX,
            outlier: false,
        };
        mp.set_normal(&(dir / dist));
        let Some(kf) = self.window.get_mut(self.window.len().wrapping_sub(1)) else {
            return false;
        };
        if kf.obs().len() >= F {
            self.stats.obs_full += 1;
            return false;
        }
        let Ok(id) = self.map.insert(mp) else {
            return false;
        };
        let _ = kf.push(KfObs {
            point: id,
            u: f.x,
            v: f.y,
            u_r: f.u_r,
            level: f.level,
            cost: f.cost,
        });
        self.match_id[i] = id;
        self.stats.points_created += 1;
        true
    }

    /// Motion-model and local-map tracking; the optimised pose on success.
    fn track_with_map(
        &mut self,
        descs: &[Desc],
        fi: u32,
        use_cost: bool,
        probe: &mut dyn Probe,
    ) -> Option<Se3<f32>> {
        let last = self.last_pose;
        let predicted = match self.velocity {
            Some(v) => v * last,
            None => last,
        };
        let r = self.config.search_radius_px;
        let mut init = predicted;
        let mut nm = self.search_last(descs, &predicted, r);
        if nm < MIN_MOTION_MATCHES {
            self.stats.search_widened += 1;
            nm = self.search_last(descs, &predicted, 2.0 * r);
        }
        if nm < MIN_MOTION_MATCHES && self.velocity.is_some() {
            self.stats.search_no_velocity += 1;
            init = last;
            nm = self.search_last(descs, &last, 2.0 * r);
        }
        if nm < MIN_MOTION_MATCHES {
            return None;
        }
        let pose = self.optimize(&init, use_cost, false)?;
        if self.drop_outliers() < MIN_MOTION_INLIERS {
            return None;
        }
        probe.enter(Stage::LocalMap);
        self.search_local(descs, fi, &pose);
        let pose = self.optimize(&pose, use_cost, true)?;
        // Found counters for inlier map points (visible was counted in the search).
        for i in 0..self.frame.len() {
            if let Some(p) = self.map.get_mut(self.match_id[i]) {
                if !p.outlier {
                    p.found = p.found.saturating_add(1);
                }
            }
        }
        if self.drop_outliers() < MIN_LOCAL_INLIERS {
            return None;
        }
        Some(pose)
    }

    /// Optimises the pose over the current matches and marks outlier map points. With
    /// `report`, writes the feature records and counts. `None` when the optimiser rejects the
    /// problem (too few observations in front of the camera).
    fn optimize(&mut self, init: &Se3<f32>, use_cost: bool, report: bool) -> Option<Se3<f32>> {
        let mut k = 0;
        for i in 0..self.frame.len() {
            let Some(p) = self.map.get(self.match_id[i]) else {
                continue;
            };
            let f = self.frame.features()[i];
            self.pose_obs[k] = PoseObs {
                p_w: p.pos_w,
                u: f.x,
                v: f.y,
                u_r: if f.has_depth() { f.u_r } else { -1.0 },
                inv_sigma2: self.scales.inv_sigma2(usize::from(f.level)),
                q: q_of(f.cost, use_cost),
            };
            self.pose_src[k] = i as u16;
            k += 1;
        }
        let (pose, inliers) = optimize_pose(
            &self.cam,
            init,
            &self.pose_obs[..k],
            &mut self.pose_out[..k],
        );
        if !pose.is_finite() {
            return None;
        }
        if report {
            self.report.counts.map_matches = k as u32;
            self.report.counts.inliers = inliers as u32;
        }
        for j in 0..k {
            let i = usize::from(self.pose_src[j]);
            let out = self.pose_out[j];
            if report {
                let f = self.frame.features()[i];
                self.report.push(FeatureRecord {
                    x: f.x,
                    y: f.y,
                    level: f.level,
                    chi2: out.chi2,
                    dof: self.pose_obs[j].dof(),
                    cost: f.cost,
                    inlier: out.inlier,
                });
            }
            if let Some(p) = self.map.get_mut(self.match_id[i]) {
                p.outlier = !out.inlier;
            }
        }
        Some(pose)
    }

    /// Removes outlier matches; returns the number of remaining matches.
    fn drop_outliers(&mut self) -> usize {
        let mut n = 0;
        for i in 0..self.frame.len() {
            let id = self.match_id[i];
            if !is_match(id) {
                continue;
            }
            match self.map.get_mut(id) {
                Some(p) if !p.outlier => n += 1,
                Some(p) => {
                    p.outlier = false;
                    self.match_id[i] = NO_POINT;
                }
                None => self.match_id[i] = NO_POINT,
            }
        }
        n
    }

    /// Projects the last frame's points with `pose` and matches them (ORB-SLAM2
    /// `SearchByProjection(Frame, LastFrame)`). Returns the match count.
    fn search_last(&mut self, descs: &[Desc], pose: &Se3<f32>, radius: f32) -> usize {
        let n = self.frame.len();
        self.match_id[..n].fill(NO_POINT);
        let mut hist = crate::matcher::RotationHistogram::new();
        let mut count = 0;
        for li in 0..self.last_len {
            let lp = self.last[li];
            let Some(mp) = self.map.get(lp.point) else {
                continue;
            };
            let p_c = pose.act(&mp.pos_w);
            let Some(m) = self.cam.project_stereo(&p_c) else {
                continue;
            };
            if m.x < 0.0
                || m.y < 0.0
                || m.x >= self.frame.width() as f32
                || m.y >= self.frame.height() as f32
            {
                continue;
            }
            let r = radius * self.scales.scale(usize::from(lp.level));
            let lo = lp.level.saturating_sub(1);
            let hi = lp.level.saturating_add(1);
            let mut best = (u32::MAX, usize::MAX);
            let match_id = &self.match_id;
            self.frame.for_each_near(m.x, m.y, r, lo, hi, |i, f| {
                if is_match(match_id[i]) {
                    return;
                }
                if f.has_depth() && math::abs(m.z - f.u_r) > r {
                    return;
                }
                let dist = hamming(&mp.desc, &descs[i]);
                if dist < best.0 {
                    best = (dist, i);
                }
            });
            if best.0 <= TH_HIGH {
                let i = best.1;
                self.match_id[i] = lp.point;
                let bin = hist.add(lp.angle_deg, self.frame.features()[i].angle_deg);
                self.match_bin[i] = bin as u8;
                count += 1;
            }
        }
        if self.config.check_orientation && count > 0 {
            for i in 0..n {
                if is_match(self.match_id[i]) && !hist.is_consistent(usize::from(self.match_bin[i]))
                {
                    self.match_id[i] = NO_POINT;
                    count -= 1;
                }
            }
        }
        count
    }

    /// Projects every unmatched live map point and matches it (ORB-SLAM2 `SearchLocalPoints`).
    fn search_local(&mut self, descs: &[Desc], fi: u32, pose: &Se3<f32>) {
        let n = self.frame.len();
        // Points already matched are stamped so they are not searched again.
        for i in 0..n {
            if let Some(p) = self.map.get_mut(self.match_id[i]) {
                p.stamp = fi;
                p.visible = p.visible.saturating_add(1);
            }
        }
        let world_from_cam = pose.inverse();
        let centre = world_from_cam.trans;
        let (w, h) = (self.frame.width() as f32, self.frame.height() as f32);
        let levels = self.config.levels;
        let log_scale = self.log_scale;
        let scales = self.scales;
        let min_factor = DIST_SLACK_MIN / scales.scale(levels - 1);
        let cam = self.cam;
        let frame = &self.frame;
        let match_id = &mut self.match_id;
        self.map.for_each_mut(|id, p| {
            if p.stamp == fi {
                return;
            }
            let p_c = pose.act(&p.pos_w);
            let Some(m) = cam.project_stereo(&p_c) else {
                return;
            };
            if m.x < 0.0 || m.y < 0.0 || m.x >= w || m.y >= h {
                return;
            }
            let po = p.pos_w - centre;
            let dist = math::sqrt(po.dot(&po));
            if dist < min_factor * p.max_dist_m || dist > DIST_SLACK_MAX * p.max_dist_m {
                return;
            }
            let view_cos = po.dot(&p.normal()) / dist;
            if view_cos < MIN_VIEW_COS {
                return;
            }
            p.visible = p.visible.saturating_add(1);
            let lvl = p.predict_level(dist, log_scale, levels);
            let r = if view_cos > FRONTAL_COS {
                RADIUS_FRONTAL
            } else {
                RADIUS_OBLIQUE
            } * scales.scale(usize::from(lvl));
            let mut best = (u32::MAX, usize::MAX, 0u8);
            let mut second = (u32::MAX, 0u8);
            frame.for_each_near(m.x, m.y, r, lvl.saturating_sub(1), lvl, |i, f| {
                if is_match(match_id[i]) {
                    return;
                }
                if f.has_depth() && math::abs(m.z - f.u_r) > r {
                    return;
                }
                let dist = hamming(&p.desc, &descs[i]);
                if dist < best.0 {
                    second = (best.0, best.2);
                    best = (dist, i, f.level);
                } else if dist < second.0 {
                    second = (dist, f.level);
                }
            });
            if best.0 > TH_HIGH {
                return;
            }
            if best.2 == second.1
                && second.0 != u32::MAX
                && best.0 as f32 > NN_RATIO * second.0 as f32
            {
                return;
            }
            match_id[best.1] = id;
            p.stamp = fi;
        });
    }

    /// ORB-SLAM2 `NeedNewKeyFrame` (single thread: local mapping is always idle).
    fn need_keyframe(&self) -> bool {
        let inliers = self.real_matches();
        let th_depth = self.cam.baseline_m() * self.config.close_depth_baselines;
        let (mut tracked_close, mut untracked_close) = (0usize, 0usize);
        for (i, f) in self.frame.features().iter().enumerate() {
            if f.has_depth() && f.depth_m < th_depth {
                if is_match(self.match_id[i]) {
                    tracked_close += 1;
                } else {
                    untracked_close += 1;
                }
            }
        }
        let need_close = (tracked_close < KF_TRACKED_CLOSE_MAX
            && untracked_close > KF_UNTRACKED_CLOSE_MIN)
            || inliers < KF_LOW_INLIER_FACTOR * MIN_LOCAL_INLIERS;
        let ratio = if self.window.len() < 2 {
            KF_REF_RATIO_FIRST
        } else {
            KF_REF_RATIO
        };
        let ref_tracked = self.reference_tracked();
        ((inliers as f32) < ref_tracked as f32 * ratio || need_close) && inliers > KF_MIN_INLIERS
    }

    /// Matches of the current frame to map points.
    fn real_matches(&self) -> usize {
        self.match_id[..self.frame.len()]
            .iter()
            .filter(|&&id| is_match(id))
            .count()
    }

    /// Points of the newest keyframe seen by enough keyframes (ORB-SLAM2 `TrackedMapPoints`).
    fn reference_tracked(&self) -> usize {
        let min_obs: u8 = if self.window.len() > 2 { 2 } else { 1 };
        let Some(kf) = self.window.newest() else {
            return 0;
        };
        kf.obs()
            .iter()
            .filter(|o| self.map.get(o.point).is_some_and(|p| p.n_obs >= min_obs))
            .count()
    }

    /// Makes the current frame a keyframe: window slide, observations, culling, new points.
    fn insert_keyframe(&mut self, descs: &[Desc], fi: u32, pose: &Se3<f32>) {
        // 1. The oldest keyframe leaves a full window: release its observations.
        if let Some(old) = self.window.oldest_if_full() {
            for o in old.obs() {
                if let Some(p) = self.map.get_mut(o.point) {
                    p.n_obs = p.n_obs.saturating_sub(1);
                }
            }
            let dropped = self.map.retain(|_, p| p.n_obs > 0);
            self.stats.points_dropped += dropped;
            if dropped > 0 {
                self.clear_dead_matches();
            }
        }
        let seq = self.window.push(fi, *pose).seq;
        self.stats.keyframes += 1;
        let centre = pose.inverse().trans;
        // 2. Observations of the tracked points.
        let n = self.frame.len();
        for i in 0..n {
            let id = self.match_id[i];
            let f = self.frame.features()[i];
            let Some(p) = self.map.get_mut(id) else {
                continue;
            };
            let Some(kf) = self.window.get_mut(self.window.len() - 1) else {
                continue;
            };
            let o = KfObs {
                point: id,
                u: f.x,
                v: f.y,
                u_r: if f.has_depth() { f.u_r } else { -1.0 },
                level: f.level,
                cost: f.cost,
            };
            if kf.push(o).is_err() {
                self.stats.obs_full += 1;
                continue;
            }
            p.n_obs = p.n_obs.saturating_add(1);
            p.last_kf = seq;
            // Running mean of the viewing direction.
            let dir = p.pos_w - centre;
            let d = math::sqrt(dir.dot(&dir));
            if d > 0.0 {
                let k = f32::from(p.n_obs);
                let nm = p.normal() * ((k - 1.0) / k) + dir * (1.0 / (k * d));
                let nn = math::sqrt(nm.dot(&nm));
                if nn > 0.0 {
                    p.set_normal(&(nm / nn));
                }
            }
        }
        // 3. Cull recent points (before making new ones, so slots are free).
        self.cull(seq);
        // 4. New points from stereo features without a point, nearest first.
        let th_depth = self.cam.baseline_m() * self.config.close_depth_baselines;
        let mut k = 0;
        for i in 0..n {
            let f = self.frame.features()[i];
            if f.has_depth() && !is_match(self.match_id[i]) {
                self.order[k] = (f.depth_m.to_bits(), i as u16);
                k += 1;
            }
        }
        // Positive floats order as their bits; the index makes the key total.
        self.order[..k].sort_unstable();
        let mut wanted = 0;
        for &(bits, _) in &self.order[..k] {
            if f32::from_bits(bits) > th_depth && wanted >= NEW_POINTS_MIN {
                break;
            }
            wanted += 1;
        }
        if self.map.free() < wanted {
            let ev = self.map.evict_for(wanted.min(M / 2));
            if ev > 0 {
                self.purge_dead_observations();
            }
        }
        for j in 0..wanted {
            let i = usize::from(self.order[j].1);
            if !self.create_point(descs, i, pose, seq) {
                break;
            }
        }
    }

    /// ORB-SLAM2 `MapPointCulling` for points younger than [`CULL_RECENT_KF`] keyframes.
    fn cull(&mut self, seq: u32) {
        let culled = self.map.retain(|_, p| {
            let age = seq.wrapping_sub(p.first_kf);
            if age >= CULL_RECENT_KF {
                return true;
            }
            if p.found_ratio() < CULL_FOUND_RATIO {
                return false;
            }
            !(age >= CULL_AGE_KF && p.n_obs <= CULL_MAX_OBS)
        });
        if culled > 0 {
            self.stats.points_culled += culled;
            self.purge_dead_observations();
        }
    }

    /// Removes keyframe observations and current matches of points that no longer live.
    fn purge_dead_observations(&mut self) {
        for k in 0..self.window.len() {
            let map = &self.map;
            if let Some(kf) = self.window.get_mut(k) {
                kf.retain(|o| map.get(o.point).is_some());
            }
        }
        self.clear_dead_matches();
    }

    fn clear_dead_matches(&mut self) {
        for i in 0..self.frame.len() {
            let id = self.match_id[i];
            if is_match(id) && self.map.get(id).is_none() {
                self.match_id[i] = NO_POINT;
            }
        }
    }

    /// Sliding-window BA over the keyframe window (ORB-SLAM2 local BA schedule), run after a new
    /// keyframe: the oldest window keyframe is held fixed (the gauge), the others and every map
    /// point move; observations the BA flags as outliers are removed (points left without
    /// observations go), and the newest keyframe's refined pose becomes the current pose.
    /// `use_cost` scales each observation's Huber threshold by its cost's quality. Returns
    /// whether the BA ran.
    pub fn refine_window<const KF: usize, const BP: usize, const O: usize>(
        &mut self,
        ba: &mut WindowBa<f32, KF, BP, O>,
        use_cost: bool,
    ) -> bool {
        if self.window.len() < 2 || !self.initialized {
            return false;
        }
        ba.clear();
        // Points in slot order; `ba_index[id]` is the point's index in the problem.
        self.ba_index.fill(NO_POINT);
        let mut np = 0u16;
        let mut full = false;
        let (map, ba_index) = (&self.map, &mut self.ba_index);
        map.for_each(|id, p| {
            if full {
                return;
            }
            match ba.add_point(p.pos_w) {
                Ok(_) => {
                    ba_index[usize::from(id)] = np;
                    np += 1;
                }
                Err(_) => full = true,
            }
        });
        for k in 0..self.window.len() {
            let Some(kf) = self.window.get(k) else {
                continue;
            };
            if ba.add_keyframe(kf.cam_from_world, k == 0).is_err() {
                return false;
            }
            for o in kf.obs() {
                let bi = self.ba_index[usize::from(o.point)];
                if bi == NO_POINT {
                    continue;
                }
                let measurement = if o.u_r >= 0.0 {
                    Measurement::Stereo {
                        u_l: o.u,
                        v: o.v,
                        u_r: o.u_r,
                    }
                } else {
                    Measurement::Mono { u: o.u, v: o.v }
                };
                let obs = WindowObservation {
                    keyframe: k as u16,
                    point: u32::from(bi),
                    measurement,
                    inv_sigma2: self.scales.inv_sigma2(usize::from(o.level)),
                    huber_delta: huber_delta(measurement.dof(), q_of(o.cost, use_cost)),
                };
                if ba.add_observation(obs).is_err() {
                    return false;
                }
            }
        }
        if ba.solve(&self.cam, &WindowConfig::default()).is_err() {
            return false;
        }
        self.stats.ba_runs += 1;
        // Write back poses and points.
        for k in 1..self.window.len() {
            if let (Some(kf), Some(b)) = (self.window.get_mut(k), ba.keyframes().get(k)) {
                if b.cam_from_world.is_finite() {
                    kf.cam_from_world = b.cam_from_world;
                }
            }
        }
        let pts = ba.points();
        let ba_index = &self.ba_index;
        self.map.for_each_mut(|id, p| {
            let bi = ba_index[usize::from(id)];
            if let Some(q) = pts.get(usize::from(bi)) {
                if q.iter().all(|v| v.is_finite()) {
                    p.pos_w = *q;
                }
            }
        });
        // Drop outlier observations, in the order they were added.
        let outliers = ba.outliers();
        let mut j = 0usize;
        let mut dropped = 0u32;
        for k in 0..self.window.len() {
            let (map, ba_index) = (&mut self.map, &self.ba_index);
            let Some(kf) = self.window.get_mut(k) else {
                continue;
            };
            kf.retain(|o| {
                if ba_index[usize::from(o.point)] == NO_POINT {
                    return true;
                }
                let out = outliers.get(j).copied().unwrap_or(false);
                j += 1;
                if out {
                    if let Some(p) = map.get_mut(o.point) {
                        p.n_obs = p.n_obs.saturating_sub(1);
                    }
                    dropped += 1;
                }
                !out
            });
        }
        self.stats.ba_outliers += dropped;
        if dropped > 0 {
            let gone = self.map.retain(|_, p| p.n_obs > 0);
            self.stats.points_culled += gone;
            if gone > 0 {
                self.purge_dead_observations();
            }
        }
        if let Some(kf) = self.window.newest() {
            self.last_pose = kf.cam_from_world;
            if self.report.keyframe && self.report.cam_from_world.is_some() {
                self.report.cam_from_world = Some(kf.cam_from_world);
            }
        }
        // The last frame's points moved: nothing to redo, they are looked up by id.
        true
    }

    /// Keeps the current frame's matched points for the next motion search.
    fn remember_last(&mut self) {
        let mut k = 0;
        for i in 0..self.frame.len() {
            let id = self.match_id[i];
            if self.map.get(id).is_none() {
                continue;
            }
            let f = self.frame.features()[i];
            self.last[k] = LastPoint {
                point: id,
                level: f.level,
                angle_deg: f.angle_deg,
            };
            k += 1;
        }
        self.last_len = k;
    }
}

/// The cost at a level-0 pixel (0 without a costmap).
pub fn cost_at(costmap: Option<&CostmapView<'_>>, x: f32, y: f32) -> u8 {
    costmap.map_or(0, |c| c.sample(x, y))
}

#[cfg(test)]
mod tests;
