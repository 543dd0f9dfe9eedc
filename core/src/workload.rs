//! Reference workloads: the same computation on every target, reduced to digests.
//!
//! The firmware under QEMU (Cortex-M7), the AArch64 probe under qemu-user and the x86-64 tests all
//! call these functions on the same input and print the same digests; equal digests are the
//! determinism contract of DESIGN.md §5 made testable. Later stages add their own workloads here.

use crate::camera::StereoCamera;
use crate::digest::Digest;
use crate::geometry::Se3;
use crate::image::ImageView;
use crate::pyramid::{Pyramid, PyramidError};
use crate::rng::Rng;
use nalgebra::{Vector3, Vector6};

/// Digests of the foundation workload.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct FoundationDigests {
    /// All levels of the image pyramid (8 levels, factor 1.2).
    pub pyramid: u64,
    /// A grid of points through a chain of SE(3) transforms, projected in stereo (f32).
    pub geometry_f32: u64,
    /// The same in f64 (soft-float on the Cortex-M7).
    pub geometry_f64: u64,
}

/// Transforms in the chain.
const CHAIN: usize = 12;
/// Grid of points, per side.
const GRID: usize = 16;

fn geometry_digest<T: crate::math::Real>() -> u64 {
    let mut rng = Rng::new(0x1D5_1A3);
    let mut d = Digest::new();
    let Ok(cam) = StereoCamera::new(
        T::lit(458.654),
        T::lit(457.296),
        T::lit(160.0),
        T::lit(120.0),
        T::lit(0.11),
    ) else {
        return 0;
    };
    // cam_from_world built as a chain of small random motions.
    let mut cam_from_world = Se3::<T>::identity();
    for _ in 0..CHAIN {
        let xi = Vector6::from_fn(|i, _| {
            let s = if i < 3 { 0.3 } else { 0.15 };
            T::lit(rng.uniform(-s, s))
        });
        cam_from_world = Se3::exp(&xi) * cam_from_world;
        let log = cam_from_world.log();
        for k in 0..6 {
            d.f64(log[k].to_f64());
        }
    }
    let world_from_cam = cam_from_world.inverse();
    for gy in 0..GRID {
        for gx in 0..GRID {
            let depth = 2.0 + 0.37 * (gx + gy) as f64;
            let uv = nalgebra::Vector2::new(T::lit(20.0 * gx as f64), T::lit(15.0 * gy as f64));
            let p_cam = cam.unproject(&uv, T::lit(depth));
            let p_world = world_from_cam.act(&p_cam);
            let back = cam_from_world.act(&p_world);
            match cam.project_stereo(&(back + Vector3::new(T::lit(0.01), T::zero(), T::zero()))) {
                Some(m) => {
                    d.f64(m.x.to_f64()).f64(m.y.to_f64()).f64(m.z.to_f64());
                }
                None => {
                    d.u8(0xff);
                }
            }
        }
    }
    d.value()
}

/// Builds the pyramid of `image` into `pyramid` and runs the geometry chain.
pub fn foundation<const B: usize>(
    image: &ImageView<'_>,
    pyramid: &mut Pyramid<B>,
) -> Result<FoundationDigests, PyramidError> {
    pyramid.build(image, crate::preset::LEVELS, crate::preset::SCALE_FACTOR)?;
    let mut d = Digest::new();
    pyramid.digest_into(&mut d);
    Ok(FoundationDigests {
        pyramid: d.value(),
        geometry_f32: geometry_digest::<f32>(),
        geometry_f64: geometry_digest::<f64>(),
    })
}

/// Keyframes of the bundle-adjustment workload.
const BA_KEYFRAMES: usize = 3;
/// Points of the bundle-adjustment workload.
const BA_POINTS: usize = 24;

/// A small stereo BA solved in `T`: 3 keyframes (the first fixed), 24 points, noisy
/// measurements with two gross outliers and one low-quality observation; the window BA with
/// ORB-SLAM2's schedule, then pose-only optimisation of the last keyframe. Digests the poses,
/// points, χ² values and outlier flags. Runs in a few KiB of stack.
pub fn bundle_adjustment_digest<T: crate::math::Real>() -> u64 {
    use crate::ba::{
        optimize_pose, Measurement, PoseConfig, PoseObservation, WindowBa, WindowConfig,
        WindowObservation,
    };
    let mut d = Digest::new();
    let Ok(cam) = StereoCamera::new(
        T::lit(458.654),
        T::lit(457.296),
        T::lit(160.0),
        T::lit(120.0),
        T::lit(0.11),
    ) else {
        return 0;
    };
    let mut rng = Rng::new(0xBA_5EED);
    let truth: [Se3<T>; BA_KEYFRAMES] = core::array::from_fn(|k| {
        let s = k as f64;
        Se3::exp(&Vector6::new(
            T::lit(0.05 * s),
            T::zero(),
            T::lit(-0.3 * s),
            T::zero(),
            T::lit(0.02 * s),
            T::zero(),
        ))
    });
    let mut ba: WindowBa<T, BA_KEYFRAMES, BA_POINTS, { BA_KEYFRAMES * BA_POINTS }> =
        WindowBa::new();
    for (k, t) in truth.iter().enumerate() {
        let xi = Vector6::from_fn(|i, _| T::lit(rng.normal() * if i < 3 { 0.02 } else { 0.004 }));
        let init = if k == 0 { *t } else { Se3::exp(&xi) * *t };
        if ba.add_keyframe(init, k == 0).is_err() {
            return 0;
        }
    }
    let mut points = [Vector3::zeros(); BA_POINTS];
    for p in points.iter_mut() {
        *p = Vector3::new(
            T::lit(rng.uniform(-1.5, 1.5)),
            T::lit(rng.uniform(-1.0, 1.0)),
            T::lit(rng.uniform(2.0, 6.0)),
        );
        let noisy = *p + Vector3::from_fn(|_, _| T::lit(rng.normal() * 0.05));
        if ba.add_point(noisy).is_err() {
            return 0;
        }
    }
    let mut pose_obs = [PoseObservation::new(
        Vector3::zeros(),
        Measurement::Mono {
            u: T::zero(),
            v: T::zero(),
        },
        0,
        T::one(),
    ); BA_POINTS];
    for (j, p) in points.iter().enumerate() {
        for (k, t) in truth.iter().enumerate() {
            let Some(z) = cam.project_stereo(&t.act(p)) else {
                continue;
            };
            let mut m = z + Vector3::from_fn(|_, _| T::lit(rng.normal() * 0.7));
            if j < 2 && k == 2 {
                m.x += T::lit(25.0);
            }
            let meas = Measurement::Stereo {
                u_l: m.x,
                v: m.y,
                u_r: m.z,
            };
            let level = (j % 3) as u8;
            let q = if j == 5 { T::lit(0.2) } else { T::one() };
            if ba
                .add_observation(WindowObservation::new(k as u16, j as u32, meas, level, q))
                .is_err()
            {
                return 0;
            }
            if k == BA_KEYFRAMES - 1 {
                pose_obs[j] = PoseObservation::new(*p, meas, level, q);
            }
        }
    }
    match ba.solve(&cam, &WindowConfig::default()) {
        Ok(stats) => {
            d.u32(stats.iterations)
                .u32(stats.outliers)
                .f64(stats.final_cost);
        }
        Err(_) => return 0,
    }
    for k in ba.keyframes() {
        let log = k.cam_from_world.log();
        for i in 0..6 {
            d.f64(log[i].to_f64());
        }
    }
    for p in ba.points() {
        d.f64(p.x.to_f64()).f64(p.y.to_f64()).f64(p.z.to_f64());
    }
    for (c, &o) in ba.chi2().iter().zip(ba.outliers()) {
        d.f64(c.to_f64()).u8(u8::from(o));
    }
    let mut chi2 = [T::zero(); BA_POINTS];
    let mut inlier = [false; BA_POINTS];
    let start = ba.keyframes()[BA_KEYFRAMES - 1].cam_from_world;
    match optimize_pose(
        &cam,
        &start,
        &pose_obs,
        &PoseConfig::default(),
        &mut chi2,
        &mut inlier,
    ) {
        Ok(r) => {
            d.u32(r.inliers);
            let log = r.cam_from_world.log();
            for i in 0..6 {
                d.f64(log[i].to_f64());
            }
        }
        Err(_) => return 0,
    }
    for (c, &f) in chi2.iter().zip(&inlier) {
        d.f64(c.to_f64()).u8(u8::from(f));
    }
    d.value()
}

/// Writes a deterministic textured test image (value noise at three octaves) into `out`.
///
/// Used where a real frame is not needed (firmware smoke inputs, unit tests).
pub fn test_pattern(out: &mut [u8], width: usize, height: usize, seed: u64) {
    let mut rng = Rng::new(seed);
    let mut lattice = [[0u8; 33]; 33];
    for row in lattice.iter_mut() {
        for v in row.iter_mut() {
            *v = (rng.next_u32() >> 24) as u8;
        }
    }
    for y in 0..height {
        for x in 0..width {
            if let Some(px) = out.get_mut(y * width + x) {
                let mut acc = 0u32;
                for (oct, cell) in [(0u32, 32usize), (1, 12), (2, 5)] {
                    let (cx, cy) = (x / cell, y / cell);
                    let (fx, fy) = ((x % cell) as u32, (y % cell) as u32);
                    let l = |i: usize, j: usize| {
                        u32::from(
                            lattice[(j + oct as usize * 7) % 33][(i + oct as usize * 11) % 33],
                        )
                    };
                    let c = cell as u32;
                    let top = l(cx % 32, cy % 32) * (c - fx) + l((cx + 1) % 32, cy % 32) * fx;
                    let bot =
                        l(cx % 32, (cy + 1) % 32) * (c - fx) + l((cx + 1) % 32, (cy + 1) % 32) * fx;
                    acc += ((top * (c - fy) + bot * fy) / (c * c)) >> oct;
                }
                *px = (acc * 4 / 7).min(255) as u8;
            }
        }
    }
}

/// Writes the foundation digests as `key = value` lines (the format every target prints).
pub fn write_foundation(w: &mut dyn core::fmt::Write, d: &FoundationDigests) -> core::fmt::Result {
    writeln!(w, "digest.pyramid = {:#018x}", d.pyramid)?;
    writeln!(w, "digest.geometry_f32 = {:#018x}", d.geometry_f32)?;
    writeln!(w, "digest.geometry_f64 = {:#018x}", d.geometry_f64)
}

/// The reference costmap network at 320×240 (seed 1, untrained), as exported by the host
/// (`models/reference/qvga-seed1.ivq`; a host test checks it is what the exporter writes).
pub const REFERENCE_QVGA_MODEL: &[u8] = include_bytes!("../../models/reference/qvga-seed1.ivq");

/// Cells of the `Qvga` costmap grid.
const QVGA_GRID: usize = crate::preset::qvga::COSTMAP_WIDTH * crate::preset::qvga::COSTMAP_HEIGHT;

/// Resources the reference workloads need, sized by the `Qvga` preset (the firmware's).
pub struct Workspace {
    /// Pyramid of the input image.
    pub pyramid: crate::preset::qvga::Pyramid,
    /// ORB extractor working memory; its region is also the CNN activation arena
    /// (`OrbScratch::arena_mut`), as in the tracker's workspace.
    pub orb_scratch: crate::preset::qvga::OrbScratch,
    /// ORB features of the input image.
    pub features: crate::preset::qvga::Features,
    /// Costmap grid.
    pub costmap: [u8; QVGA_GRID],
}

impl Default for Workspace {
    fn default() -> Self {
        Self::new()
    }
}

impl Workspace {
    /// An empty workspace (a `const fn`, so a firmware can hold it in a `static`).
    pub const fn new() -> Self {
        Self {
            pyramid: Pyramid::new(),
            orb_scratch: crate::orb::OrbScratch::new(),
            features: crate::orb::Features::new(),
            costmap: [0; QVGA_GRID],
        }
    }
}

/// Why a workload report could not be produced.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum WorkloadError {
    /// The input is not a usable PGM image.
    Input(crate::pgm::PgmError),
    /// The image does not fit the workspace.
    Pyramid(PyramidError),
    /// ORB extraction failed.
    Orb(crate::orb::OrbError),
    /// Writing the report failed.
    Format,
    /// The costmap model or its inference failed.
    Costmap(crate::cnn::Error),
}

impl core::fmt::Display for WorkloadError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            Self::Input(e) => write!(f, "input image: {e}"),
            Self::Pyramid(e) => write!(f, "{e}"),
            Self::Orb(e) => write!(f, "{e}"),
            Self::Format => write!(f, "could not write the report"),
            Self::Costmap(e) => write!(f, "costmap: {e}"),
        }
    }
}

impl core::error::Error for WorkloadError {}

impl From<core::fmt::Error> for WorkloadError {
    fn from(_: core::fmt::Error) -> Self {
        Self::Format
    }
}

/// Runs every reference workload on the PGM image in `pgm_bytes` and writes the report lines.
///
/// This is the exact computation and output format of the firmware, the AArch64 probe and the
/// x86-64 tests.
pub fn report(
    pgm_bytes: &[u8],
    ws: &mut Workspace,
    out: &mut dyn core::fmt::Write,
) -> Result<(), WorkloadError> {
    let image = crate::pgm::parse(pgm_bytes).map_err(WorkloadError::Input)?;
    writeln!(out, "input = {}x{}", image.width(), image.height())?;
    let d = foundation(&image, &mut ws.pyramid).map_err(WorkloadError::Pyramid)?;
    write_foundation(out, &d)?;
    writeln!(
        out,
        "digest.ba_f32 = {:#018x}",
        bundle_adjustment_digest::<f32>()
    )?;
    writeln!(
        out,
        "digest.ba_f64 = {:#018x}",
        bundle_adjustment_digest::<f64>()
    )?;
    let (orb, n) = orb_digest(ws)?;
    writeln!(out, "orb.features = {n}")?;
    writeln!(out, "digest.orb = {orb:#018x}")?;
    match costmap(&image, ws)? {
        Some(c) => {
            writeln!(out, "digest.costmap = {:#018x}", c.digest)?;
            writeln!(out, "costmap.macs = {}", c.macs)?;
            writeln!(out, "costmap.arena_bytes = {}", c.arena_bytes)?;
        }
        None => writeln!(out, "costmap = skipped (the reference model takes 320x240)")?,
    }
    Ok(())
}

/// Result of the costmap workload.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct CostmapDigest {
    /// Digest of the grid (width, height, then the cells row-major).
    pub digest: u64,
    /// Multiply-accumulates of the inference.
    pub macs: u64,
    /// Arena bytes the plan used (as `u32` for a width-independent report).
    pub arena_bytes: u32,
}

/// Runs the reference Qvga costmap network on `image` (when it is 320×240) into the workspace.
pub fn costmap(
    image: &ImageView<'_>,
    ws: &mut Workspace,
) -> Result<Option<CostmapDigest>, WorkloadError> {
    let model = crate::cnn::Model::parse_for(REFERENCE_QVGA_MODEL, &crate::preset::qvga::INFO)
        .map_err(WorkloadError::Costmap)?;
    if image.width() != usize::from(model.width()) || image.height() != usize::from(model.height())
    {
        return Ok(None);
    }
    let stats = model
        .run_into(
            image,
            ws.orb_scratch.arena_mut(),
            &mut ws.costmap,
            &crate::cnn::Config::default(),
        )
        .map_err(WorkloadError::Costmap)?;
    let g = model.output_shape();
    let mut d = Digest::new();
    d.u32(g.w as u32).u32(g.h as u32);
    d.bytes(ws.costmap.get(..g.w * g.h).unwrap_or(&[]));
    Ok(Some(CostmapDigest {
        digest: d.value(),
        macs: stats.macs,
        arena_bytes: stats.arena_bytes as u32,
    }))
}

/// Features the ORB workload extracts (the `Qvga` budget).
pub const ORB_WORKLOAD_FEATURES: usize = crate::preset::qvga::MAX_FEATURES;

/// ORB features (default configuration, no costmap) of the pyramid already in `ws`, reduced to a
/// digest of every keypoint and descriptor; also returns the feature count.
pub fn orb_digest(ws: &mut Workspace) -> Result<(u64, usize), WorkloadError> {
    let cfg = crate::orb::Config::new(ORB_WORKLOAD_FEATURES);
    crate::orb::extract_into(
        &ws.pyramid,
        None,
        &cfg,
        &mut ws.orb_scratch,
        &mut ws.features,
    )
    .map_err(WorkloadError::Orb)?;
    let mut d = Digest::new();
    ws.features.digest_into(&mut d);
    Ok((d.value(), ws.features.len()))
}

#[cfg(test)]
mod ba_workload_tests {
    use super::*;

    #[test]
    fn bundle_adjustment_workload_is_repeatable_and_nontrivial() {
        let a = bundle_adjustment_digest::<f32>();
        assert_ne!(a, 0, "the f32 workload failed");
        assert_eq!(a, bundle_adjustment_digest::<f32>());
        let b = bundle_adjustment_digest::<f64>();
        assert_ne!(b, 0, "the f64 workload failed");
        assert_eq!(b, bundle_adjustment_digest::<f64>());
        assert_ne!(a, b);
    }
}

/// What the tracking workload produced.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct TrackingDigests {
    /// Frames tracked.
    pub frames: u32,
    /// Frames with a pose.
    pub posed: u32,
    /// Failure events.
    pub failures: u32,
    /// FNV-1a over every frame's status, counts and pose bits (`cam_from_world`, f32).
    pub trajectory: u64,
}

/// Writes the tracking digests as `key = value` lines.
pub fn write_tracking(w: &mut dyn core::fmt::Write, d: &TrackingDigests) -> core::fmt::Result {
    writeln!(w, "tracking.frames = {}", d.frames)?;
    writeln!(w, "tracking.posed = {}", d.posed)?;
    writeln!(w, "tracking.failures = {}", d.failures)?;
    writeln!(w, "digest.tracking = {:#018x}", d.trajectory)
}

/// The tracking workload: tracks the stereo pairs `frames` yields (left, right, t_ns) with
/// `tracker` (already configured with the sequence's camera) and `ws`, and digests every frame's
/// report. Frames the tracker rejects (bad size, time not increasing) are digested as a marker
/// and skipped.
///
/// Not part of [`report`]: a Qvga tracker and its workspace take the whole 1 MiB budget
/// (`ivslam audit --preset qvga`), so the firmware cannot hold them next to [`Workspace`]; the
/// firmware must place `preset::qvga::Tracker` and `preset::qvga::TrackerWorkspace` itself.
pub fn tracking<
    'a,
    const F: usize,
    const M: usize,
    const W: usize,
    const B: usize,
    const P: usize,
    const R: usize,
    const WID: usize,
    const C: usize,
    const KF: usize,
    const BP: usize,
    const O: usize,
>(
    tracker: &mut crate::tracking::Tracker<F, M, W>,
    ws: &mut crate::tracking::Workspace<B, P, R, WID, C, F, KF, BP, O>,
    frames: impl Iterator<Item = (ImageView<'a>, ImageView<'a>, i64)>,
) -> TrackingDigests {
    let mut d = Digest::new();
    let mut out = TrackingDigests {
        frames: 0,
        posed: 0,
        failures: 0,
        trajectory: 0,
    };
    for (left, right, t_ns) in frames {
        out.frames += 1;
        match tracker.track(&left, &right, t_ns, None, ws) {
            Ok(r) => {
                d.u8(r.status as u8)
                    .u8(u8::from(r.failure))
                    .u8(u8::from(r.keyframe));
                d.u32(r.counts.features)
                    .u32(r.counts.stereo)
                    .u32(r.counts.inliers);
                out.failures += u32::from(r.failure);
                if let Some(p) = r.cam_from_world {
                    out.posed += 1;
                    for v in p.rot.matrix().iter().chain(p.trans.iter()) {
                        d.f32(*v);
                    }
                }
            }
            Err(_) => {
                d.u8(0xee);
            }
        }
    }
    out.trajectory = d.value();
    out
}

#[cfg(test)]
mod tracking_tests {
    use super::*;
    use std::vec::Vec;

    /// A textured plane 8 m ahead seen while the camera slides sideways: the right image is the
    /// left shifted by the disparity, each frame shifts the view by 2 px.
    fn pairs(n: usize) -> Vec<(Vec<u8>, Vec<u8>)> {
        let (w, h) = (320usize, 240usize);
        let big_w = w + 2 * n + 64;
        let mut tex = std::vec![0u8; big_w * h];
        test_pattern(&mut tex, big_w, h, 7);
        let disparity = 12; // bf/z = 300·0.32/8
        (0..n)
            .map(|k| {
                let crop = |x0: usize| {
                    let mut v = Vec::with_capacity(w * h);
                    for y in 0..h {
                        v.extend_from_slice(&tex[y * big_w + x0..y * big_w + x0 + w]);
                    }
                    v
                };
                (crop(2 * k), crop(disparity + 2 * k))
            })
            .collect()
    }

    fn run(frames: &[(Vec<u8>, Vec<u8>)]) -> TrackingDigests {
        let cam = StereoCamera::new(300.0f32, 300.0, 160.0, 120.0, 0.32).unwrap();
        let mut t = std::boxed::Box::new(crate::preset::qvga::Tracker::empty(cam));
        t.reconfigure(
            cam,
            crate::tracking::Config::for_features(crate::preset::qvga::MAX_FEATURES),
        )
        .unwrap();
        let mut ws = std::boxed::Box::new(crate::preset::qvga::TrackerWorkspace::new());
        let views = frames.iter().enumerate().map(|(k, (l, r))| {
            (
                ImageView::packed(l, 320, 240).unwrap(),
                ImageView::packed(r, 320, 240).unwrap(),
                k as i64 * 50_000_000,
            )
        });
        tracking(&mut t, &mut ws, views)
    }

    #[test]
    fn tracking_workload_is_repeatable_and_tracks() {
        let frames = pairs(12);
        let a = std::thread::Builder::new()
            .stack_size(64 << 20)
            .spawn({
                let f = frames.clone();
                move || run(&f)
            })
            .unwrap()
            .join()
            .unwrap();
        let b = std::thread::Builder::new()
            .stack_size(64 << 20)
            .spawn(move || run(&frames))
            .unwrap()
            .join()
            .unwrap();
        assert_eq!(a, b);
        assert_eq!(a.frames, 12);
        assert_eq!(a.posed, 12, "{a:?}");
        assert_eq!(a.failures, 0);
        let mut s = std::string::String::new();
        write_tracking(&mut s, &a).unwrap();
        assert!(s.contains("digest.tracking = 0x"));
    }
}
