//! The core tracker of each preset behind one object-safe interface ([`super::Engine`]).
//!
//! The tracker and its workspace are built on the large-stack thread ([`crate::stack::boxed`])
//! because they hold their buffers inline.

use super::{Engine, FrameOut};
use anyhow::{bail, Result};
use ivslam_core::camera::StereoCamera;
use ivslam_core::costmap::CostmapView;
use ivslam_core::image::ImageView;
use ivslam_core::preset;
use ivslam_core::tracking::{Config, Probe, TrackError};

macro_rules! engine {
    ($name:ident, $p:ident) => {
        /// The tracker of this preset.
        pub struct $name {
            tracker: Box<preset::$p::Tracker>,
            ws: Box<preset::$p::TrackerWorkspace>,
        }

        impl $name {
            /// A tracker for `cam`.
            pub fn new(cam: StereoCamera<f32>, config: Config) -> Result<Self> {
                let mut tracker = crate::stack::boxed(move || preset::$p::Tracker::empty(cam));
                tracker
                    .reconfigure(cam, config)
                    .map_err(|e| anyhow::anyhow!("tracker configuration: {e}"))?;
                let ws = crate::stack::boxed(preset::$p::TrackerWorkspace::new);
                Ok(Self { tracker, ws })
            }
        }

        impl Engine for $name {
            fn preset(&self) -> &'static str {
                preset::$p::INFO.name
            }
            fn max_size(&self) -> (usize, usize) {
                (preset::$p::WIDTH, preset::$p::HEIGHT)
            }
            fn step(
                &mut self,
                left: &ImageView<'_>,
                right: &ImageView<'_>,
                t_ns: i64,
                costmap: Option<&CostmapView<'_>>,
                probe: &mut dyn Probe,
            ) -> std::result::Result<FrameOut, TrackError> {
                let r =
                    self.tracker
                        .track_probed(left, right, t_ns, costmap, &mut self.ws, probe)?;
                Ok(FrameOut {
                    status: r.status,
                    world_from_cam: r.world_from_cam(),
                    failure: r.failure,
                    keyframe: r.keyframe,
                    counts: r.counts,
                    records: r.records().to_vec(),
                })
            }
            fn stats(&self) -> Vec<(&'static str, u64)> {
                let s = self.tracker.stats();
                vec![
                    ("frames", u64::from(s.frames)),
                    ("posed", u64::from(s.posed)),
                    ("initializations", u64::from(s.initializations)),
                    ("failures", u64::from(s.failures)),
                    ("keyframes", u64::from(s.keyframes)),
                    ("points_created", u64::from(s.points_created)),
                    ("points_culled", u64::from(s.points_culled)),
                    ("points_dropped", u64::from(s.points_dropped)),
                    ("points_evicted", u64::from(s.points_evicted)),
                    ("obs_full", u64::from(s.obs_full)),
                    ("search_widened", u64::from(s.search_widened)),
                    ("search_no_velocity", u64::from(s.search_no_velocity)),
                    ("ba_runs", u64::from(s.ba_runs)),
                    ("ba_outliers", u64::from(s.ba_outliers)),
                ]
            }
        }
    };
}

engine!(QvgaEngine, qvga);
engine!(VgaEngine, vga);
engine!(KittiEngine, kitti);

/// The largest image of preset `name`.
pub fn preset_size(name: &str) -> Result<(usize, usize)> {
    match preset::PresetInfo::by_name(name) {
        Some(p) => Ok((p.width, p.height)),
        None => bail!("unknown preset '{name}'; choose one of: qvga, vga, kitti"),
    }
}

/// The smallest preset that holds a `w × h` image without cropping, else the one that loses the
/// fewest pixels to a centred crop.
pub fn auto_preset(w: usize, h: usize) -> &'static str {
    let mut best = ("kitti", 0usize);
    for p in preset::ALL {
        if p.accepts(w, h) {
            return p.name;
        }
        let kept = w.min(p.width) * h.min(p.height);
        if kept > best.1 {
            best = (p.name, kept);
        }
    }
    best.0
}

/// A tracker of preset `name` for `cam` (level-0 intrinsics of the images it will get).
pub fn make(name: &str, cam: &StereoCamera<f64>) -> Result<Box<dyn Engine>> {
    let c32: StereoCamera<f32> = cam.cast();
    Ok(match name {
        "qvga" => Box::new(QvgaEngine::new(
            c32,
            Config::for_features(preset::qvga::MAX_FEATURES),
        )?),
        "vga" => Box::new(VgaEngine::new(
            c32,
            Config::for_features(preset::vga::MAX_FEATURES),
        )?),
        "kitti" => Box::new(KittiEngine::new(
            c32,
            Config::for_features(preset::kitti::MAX_FEATURES),
        )?),
        other => bail!("unknown preset '{other}'; choose one of: qvga, vga, kitti"),
    })
}
