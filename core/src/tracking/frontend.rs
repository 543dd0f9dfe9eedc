//! The tracker's front end: one stereo pair → pyramids → ORB on both images (guided by the
//! costmap when given) → stereo matches → the tracker's [`Frame`].
//!
//! All buffers live in a caller-owned [`Workspace`] (sized by a preset, see
//! `preset::*::TrackerWorkspace`); nothing is allocated. The costmap (if any) is the left image's
//! and is used for both images' extraction (DESIGN.md §6) and for every feature's cost.

use super::frame::{Feature, Frame};
use super::{cost_at, NoProbe, Probe, Stage, TrackError, Tracker};
use crate::ba::WindowBa;
use crate::costmap::CostmapView;
use crate::image::ImageView;
use crate::orb::{self, Features, OrbScratch};
use crate::pyramid::Pyramid;
use crate::stereo::{self, StereoMatches, StereoScratch};

/// Working memory of the front end for images of up to `P` pixels, `WID` px wide, with
/// pyramids of `B` bytes, ORB's region of `R ≥ P` bytes (checked at compile time), `C` FAST
/// candidates and `F` features per image, and a window BA of `KF` keyframes, `BP` points and
/// `O` observations.
pub struct Workspace<
    const B: usize,
    const P: usize,
    const R: usize,
    const WID: usize,
    const C: usize,
    const F: usize,
    const KF: usize,
    const BP: usize,
    const O: usize,
> {
    /// Left pyramid.
    pub left_pyramid: Pyramid<B>,
    /// Right pyramid.
    pub right_pyramid: Pyramid<B>,
    /// Left features.
    pub left: Features<F>,
    /// Right features.
    pub right: Features<F>,
    /// ORB working memory (shared by both images, one after the other), its blurred-level
    /// buffer `R ≥ P` bytes so that it can also lend the CNN activation arena
    /// ([`OrbScratch::arena_mut`]) between extractions.
    pub orb: OrbScratch<R, WID, C>,
    /// Stereo results per left feature.
    pub matches: StereoMatches<F>,
    /// Stereo working memory.
    pub stereo: StereoScratch<F>,
    /// The sliding-window BA problem (rebuilt at every keyframe).
    pub ba: WindowBa<f32, KF, BP, O>,
    /// Extraction settings.
    pub orb_config: orb::Config,
}

impl<
        const B: usize,
        const P: usize,
        const R: usize,
        const WID: usize,
        const C: usize,
        const F: usize,
        const KF: usize,
        const BP: usize,
        const O: usize,
    > Default for Workspace<B, P, R, WID, C, F, KF, BP, O>
{
    fn default() -> Self {
        Self::new()
    }
}

impl<
        const B: usize,
        const P: usize,
        const R: usize,
        const WID: usize,
        const C: usize,
        const F: usize,
        const KF: usize,
        const BP: usize,
        const O: usize,
    > Workspace<B, P, R, WID, C, F, KF, BP, O>
{
    /// An empty workspace extracting `F` features per image (see also [`Workspace::new_const`]).
    pub fn new() -> Self {
        const { assert!(R >= P, "ORB's region must hold the largest image") };
        Self {
            left_pyramid: Pyramid::new(),
            right_pyramid: Pyramid::new(),
            left: Features::new(),
            right: Features::new(),
            orb: OrbScratch::new(),
            matches: StereoMatches::new(),
            stereo: StereoScratch::new(),
            ba: WindowBa::new(),
            orb_config: orb::Config::new(F),
        }
    }

    /// [`Workspace::new`] as a `const fn`, for a firmware's `static` (uses
    /// [`WindowBa::new_const`]).
    pub const fn new_const() -> Self {
        const { assert!(R >= P, "ORB's region must hold the largest image") };
        Self {
            left_pyramid: Pyramid::new(),
            right_pyramid: Pyramid::new(),
            left: Features::new(),
            right: Features::new(),
            orb: OrbScratch::new(),
            matches: StereoMatches::new(),
            stereo: StereoScratch::new(),
            ba: WindowBa::<f32, KF, BP, O>::new_const(),
            orb_config: orb::Config::new(F),
        }
    }
}

/// Fills `frame` from the left features, their stereo matches and the costmap.
pub fn fill_frame<const N: usize, const F: usize>(
    left: &Features<N>,
    matches: &StereoMatches<N>,
    costmap: Option<&CostmapView<'_>>,
    width: usize,
    height: usize,
    frame: &mut Frame<F>,
) {
    frame.clear(width, height);
    let sm = matches.as_slice();
    for (i, kp) in left.keypoints().iter().enumerate() {
        let m = sm.get(i).copied().unwrap_or(stereo::StereoMatch::NONE);
        let (u_r, depth_m) = if m.is_matched() {
            (m.u_r, m.depth_m)
        } else {
            (-1.0, 0.0)
        };
        let f = Feature {
            x: kp.x,
            y: kp.y,
            level: kp.level,
            angle_deg: kp.angle_deg,
            u_r,
            depth_m,
            cost: cost_at(costmap, kp.x, kp.y),
        };
        if frame.push(f).is_err() {
            break;
        }
    }
}

impl<const F: usize, const M: usize, const W: usize> Tracker<F, M, W> {
    /// Tracks one rectified stereo pair taken at `t_ns` (strictly increasing). With a costmap
    /// (the left image's), extraction spends its budget where the map is reliable and each
    /// observation's Huber threshold is scaled by `q = (1 − c)/(1 + c)`.
    pub fn track<
        const B: usize,
        const P: usize,
        const R: usize,
        const WID: usize,
        const C: usize,
        const KF: usize,
        const BP: usize,
        const O: usize,
    >(
        &mut self,
        left: &ImageView<'_>,
        right: &ImageView<'_>,
        t_ns: i64,
        costmap: Option<&CostmapView<'_>>,
        ws: &mut Workspace<B, P, R, WID, C, F, KF, BP, O>,
    ) -> Result<&super::FrameReport<F>, TrackError> {
        self.track_probed(left, right, t_ns, costmap, ws, &mut NoProbe)
    }

    /// [`Tracker::track`] reporting stage boundaries to `probe` (for host-side timing).
    pub fn track_probed<
        const B: usize,
        const P: usize,
        const R: usize,
        const WID: usize,
        const C: usize,
        const KF: usize,
        const BP: usize,
        const O: usize,
    >(
        &mut self,
        left: &ImageView<'_>,
        right: &ImageView<'_>,
        t_ns: i64,
        costmap: Option<&CostmapView<'_>>,
        ws: &mut Workspace<B, P, R, WID, C, F, KF, BP, O>,
        probe: &mut dyn Probe,
    ) -> Result<&super::FrameReport<F>, TrackError> {
        self.check_time(t_ns)?;
        let (w, h) = (left.width(), left.height());
        Self::check_input::<P, WID>(w, h, right.width(), right.height(), costmap)?;
        probe.enter(Stage::Extract);
        let cfg = self.config();
        let (levels, scale) = (cfg.levels, cfg.scale_factor);
        ws.left_pyramid
            .build(left, levels, scale)
            .map_err(|_| TrackError::Frontend)?;
        ws.right_pyramid
            .build(right, levels, scale)
            .map_err(|_| TrackError::Frontend)?;
        self.track_built(w, h, t_ns, costmap, ws, probe)
    }

    /// [`Tracker::track`] of the stereo pair already in the workspace's pyramids, built (for
    /// instance with [`crate::pyramid::Pyramid::build_in_place`], the image read straight into
    /// level 0) with the tracker's levels and scale factor. The result is bit-identical to
    /// [`Tracker::track`] of the same images: both run the same code after the pyramids.
    pub fn track_pyramids<
        const B: usize,
        const P: usize,
        const R: usize,
        const WID: usize,
        const C: usize,
        const KF: usize,
        const BP: usize,
        const O: usize,
    >(
        &mut self,
        t_ns: i64,
        costmap: Option<&CostmapView<'_>>,
        ws: &mut Workspace<B, P, R, WID, C, F, KF, BP, O>,
        probe: &mut dyn Probe,
    ) -> Result<&super::FrameReport<F>, TrackError> {
        self.check_time(t_ns)?;
        let (Some(l), Some(r)) = (ws.left_pyramid.level(0), ws.right_pyramid.level(0)) else {
            return Err(TrackError::PyramidMismatch);
        };
        let (w, h) = (l.width(), l.height());
        Self::check_input::<P, WID>(w, h, r.width(), r.height(), costmap)?;
        let cfg = self.config();
        let scale1 = self.scales.scale(1);
        for p in [&ws.left_pyramid, &ws.right_pyramid] {
            if p.levels() != cfg.levels || p.scales().scale(1) != scale1 {
                return Err(TrackError::PyramidMismatch);
            }
        }
        probe.enter(Stage::Extract);
        self.track_built(w, h, t_ns, costmap, ws, probe)
    }

    /// The input checks of a `w × h` left and `rw × rh` right image with an optional costmap.
    fn check_input<const P: usize, const WID: usize>(
        w: usize,
        h: usize,
        rw: usize,
        rh: usize,
        costmap: Option<&CostmapView<'_>>,
    ) -> Result<(), TrackError> {
        if rw != w || rh != h {
            return Err(TrackError::StereoSizeMismatch);
        }
        if w > WID || w.saturating_mul(h) > P {
            return Err(TrackError::TooLarge {
                width: w,
                height: h,
            });
        }
        if let Some(c) = costmap {
            if c.width() * c.cell_px() < w || c.height() * c.cell_px() < h {
                return Err(TrackError::CostmapMismatch);
            }
        }
        Ok(())
    }

    /// Everything after the pyramids: extraction, stereo, tracking, window BA.
    fn track_built<
        const B: usize,
        const P: usize,
        const R: usize,
        const WID: usize,
        const C: usize,
        const KF: usize,
        const BP: usize,
        const O: usize,
    >(
        &mut self,
        w: usize,
        h: usize,
        t_ns: i64,
        costmap: Option<&CostmapView<'_>>,
        ws: &mut Workspace<B, P, R, WID, C, F, KF, BP, O>,
        probe: &mut dyn Probe,
    ) -> Result<&super::FrameReport<F>, TrackError> {
        orb::extract_into(
            &ws.left_pyramid,
            costmap,
            &ws.orb_config,
            &mut ws.orb,
            &mut ws.left,
        )
        .map_err(|_| TrackError::Frontend)?;
        orb::extract_into(
            &ws.right_pyramid,
            costmap,
            &ws.orb_config,
            &mut ws.orb,
            &mut ws.right,
        )
        .map_err(|_| TrackError::Frontend)?;
        probe.enter(Stage::Stereo);
        let cam = *self.camera();
        stereo::match_into(
            &ws.left_pyramid,
            &ws.right_pyramid,
            &ws.left,
            &ws.right,
            &cam,
            &mut ws.stereo,
            &mut ws.matches,
        )
        .map_err(|_| TrackError::Frontend)?;
        fill_frame(&ws.left, &ws.matches, costmap, w, h, self.frame_mut());
        let use_cost = costmap.is_some();
        let keyframe = {
            let r = self.track_frame(
                ws.left.descriptors(),
                t_ns,
                use_cost,
                &mut NoStageDone(probe),
            )?;
            r.keyframe && r.status == super::Status::Ok
        };
        if keyframe {
            probe.enter(Stage::Ba);
            self.refine_window(&mut ws.ba, use_cost);
        }
        probe.enter(Stage::Done);
        Ok(self.report())
    }
}

/// Passes stage boundaries on, except [`Stage::Done`] (the caller ends the frame after BA).
struct NoStageDone<'a>(&'a mut dyn Probe);

impl Probe for NoStageDone<'_> {
    fn enter(&mut self, stage: Stage) {
        if stage != Stage::Done {
            self.0.enter(stage);
        }
    }
}
