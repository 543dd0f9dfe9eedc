//! The synthetic stereo world: our stand-in for the paper's AirSim sequences.
//!
//! A [`Sequence`] is fixed by its seed: the camera path ([`motion`]), the scene placed around it
//! ([`generate`]: a street for a car, a room for a robot), the challenge intensities and the
//! camera. Frames are pure functions of (sequence, index), rendered in parallel by [`render`]:
//! rectified grey stereo pairs, exact `world_from_cam` poses, per-pixel z-depth and a per-pixel
//! challenge label ([`world::Label`]). Same seed ⇒ same bytes.
//!
//! Suites ([`Suite`]): `clean` (no challenge but mild sensor noise: easy for stereo VO) and
//! `challenging` (each sequence draws several challenges with random intensities), each with a
//! fixed split of [`TRAIN_SEQUENCES`] training and [`TEST_SEQUENCES`] test sequences of 300–1000
//! frames; even indices are car/street sequences, odd ones robot/room sequences. Resolutions:
//! QVGA (320×240) and KITTI-like (1241×376); the world and path do not depend on the resolution.
//!
//! Output ([`write_sequence`]): KITTI odometry layout (`image_0/`, `image_1/`, `times.txt`,
//! `calib.txt`, `poses.txt` = `world_from_cam0` with the first camera as world) plus `depth/`
//! (16-bit PNG, depth × [`DEPTH_SCALE`], 0 = sky), `challenge/` (8-bit PNG labels of the left
//! image), `frames.csv` (per-frame global effects) and `sequence.json` (the spec).

pub mod generate;
pub mod motion;
pub mod noise;
pub mod render;
pub mod world;

use anyhow::{bail, Context, Result};
use ivslam_core::camera::StereoCamera;
use ivslam_core::geometry::{Se3, So3};
use ivslam_core::math;
use ivslam_core::rng::Rng;
use motion::{Motion, Vehicle};
use nalgebra::Vector3;
use std::io::Write as _;
use std::path::Path;
use world::{Scene, V3};

/// Training sequences per suite.
pub const TRAIN_SEQUENCES: usize = 20;
/// Test sequences per suite.
pub const TEST_SEQUENCES: usize = 6;
/// Shortest sequence, frames.
pub const MIN_FRAMES: usize = 300;
/// Longest sequence, frames.
pub const MAX_FRAMES: usize = 1000;
/// Depth PNG units per metre (KITTI depth convention: value / 256 = metres).
pub const DEPTH_SCALE: f32 = 256.0;
/// Frame rate of car sequences, Hz (KITTI).
pub const CAR_FPS: f64 = 10.0;
/// Frame rate of robot sequences, Hz.
pub const ROBOT_FPS: f64 = 20.0;
/// Stereo baseline of car sequences, m (KITTI).
pub const CAR_BASELINE_M: f64 = 0.54;
/// Stereo baseline of robot sequences, m.
pub const ROBOT_BASELINE_M: f64 = 0.12;

/// A named suite.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum, serde::Serialize)]
pub enum Suite {
    /// No challenge but mild sensor noise.
    Clean,
    /// Several challenges per sequence.
    Challenging,
}

/// Train or test.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum, serde::Serialize)]
pub enum Split {
    /// Training sequences (0..TRAIN_SEQUENCES).
    Train,
    /// Test sequences (0..TEST_SEQUENCES).
    Test,
}

/// Image size.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum, serde::Serialize)]
pub enum Resolution {
    /// 320×240, 70° horizontal field of view.
    Qvga,
    /// 1241×376 with KITTI's intrinsics (f = 718.856).
    Kitti,
}

impl Resolution {
    /// (width, height, fx = fy, cx, cy).
    pub fn intrinsics(self) -> (u32, u32, f64, f64, f64) {
        match self {
            // f = 160 / tan(35°).
            Resolution::Qvga => (320, 240, 228.5, 159.5, 119.5),
            Resolution::Kitti => (1241, 376, 718.856, 607.1928, 185.2157),
        }
    }
}

/// Challenge intensities in [0, 1] (0 = off).
#[derive(Clone, Copy, Debug, Default, PartialEq, serde::Serialize)]
pub struct Challenges {
    /// Pedestrians, cars, a vehicle or person moving ahead.
    pub dynamic: f32,
    /// The vehicle's own shadow on the ground ahead.
    pub shadow: f32,
    /// Wet / polished floor mirroring the scene.
    pub reflection: f32,
    /// Specular glare spots of the sun / lamps on the wet floor.
    pub glare: f32,
    /// Lens flare and sun glare.
    pub flare: f32,
    /// Share of low-texture surfaces.
    pub low_texture: f32,
    /// Share of repetitive-texture surfaces.
    pub repetitive: f32,
    /// Motion blur (exposure time up to [`render::MAX_EXPOSURE_S`]).
    pub motion_blur: f32,
    /// Exposure changes.
    pub exposure: f32,
    /// Sensor noise (σ up to [`render::MAX_NOISE_DN`]).
    pub noise: f32,
}

/// Sensor noise intensity of the clean suite (σ ≈ 0.6 grey levels).
pub const CLEAN_NOISE: f32 = 0.08;

/// What identifies a sequence.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize)]
pub struct SequenceId {
    /// Suite.
    pub suite: Suite,
    /// Split.
    pub split: Split,
    /// Index within the split.
    pub index: usize,
}

impl SequenceId {
    /// Validates the index against the split size.
    pub fn new(suite: Suite, split: Split, index: usize) -> Result<Self> {
        let n = match split {
            Split::Train => TRAIN_SEQUENCES,
            Split::Test => TEST_SEQUENCES,
        };
        if index >= n {
            bail!("index {index} out of range: the {split:?} split has {n} sequences (0..{n})");
        }
        Ok(Self {
            suite,
            split,
            index,
        })
    }

    /// The seed: a hash of suite, split and index (train and test never share a seed).
    pub fn seed(&self) -> u64 {
        let s = match self.suite {
            Suite::Clean => 0x636c_6561_6e00_0000u64,
            Suite::Challenging => 0x6368_616c_6c00_0000u64,
        };
        let sp = match self.split {
            Split::Train => 0x1000u64,
            Split::Test => 0x2000u64,
        };
        let mut r = Rng::new(s ^ sp ^ self.index as u64);
        r.next_u64()
    }
}

/// A generated sequence: everything needed to render any frame.
#[derive(Clone, Debug)]
pub struct Sequence {
    /// Identity.
    pub id: SequenceId,
    /// Seed.
    pub seed: u64,
    /// Car or robot.
    pub vehicle: Vehicle,
    /// Frames.
    pub frames: usize,
    /// Frame rate, Hz.
    pub fps: f64,
    /// Image width, px.
    pub width: u32,
    /// Image height, px.
    pub height: u32,
    /// Rectified stereo camera.
    pub camera: StereoCamera<f64>,
    /// Challenge intensities.
    pub challenges: Challenges,
    /// Camera motion.
    pub motion: Motion,
    /// The scene.
    pub scene: Scene,
    /// Unit direction towards the sun (world).
    pub sun: V3,
    exposure: [(f64, f64, f64); 3],
}

impl Sequence {
    /// Generates sequence `id` at `resolution`; `frames` overrides the length (tests, previews).
    pub fn generate(id: SequenceId, resolution: Resolution, frames: Option<usize>) -> Result<Self> {
        let seed = id.seed();
        let mut rng = Rng::new(seed);
        let vehicle = if id.index.is_multiple_of(2) {
            Vehicle::Car
        } else {
            Vehicle::Robot
        };
        let natural = MIN_FRAMES + rng.below((MAX_FRAMES - MIN_FRAMES + 1) as u32) as usize;
        let n = frames.unwrap_or(natural);
        if n == 0 {
            bail!("a sequence needs at least one frame");
        }
        let fps = match vehicle {
            Vehicle::Car => CAR_FPS,
            Vehicle::Robot => ROBOT_FPS,
        };
        let challenges = match id.suite {
            Suite::Clean => Challenges {
                noise: CLEAN_NOISE,
                ..Default::default()
            },
            Suite::Challenging => draw_challenges(&mut rng),
        };
        // Everything below draws from its own stream so that the length override does not
        // change the world.
        let duration = natural.max(n) as f64 / fps + 1.0;
        let mut mrng = Rng::new(seed ^ 0x6d6f_7469_6f6e);
        let motion = Motion::generate(vehicle, duration, &mut mrng);
        let mut srng = Rng::new(seed ^ 0x0073_6365_6e65);
        let scene = match vehicle {
            Vehicle::Car => generate::street(&motion, &challenges, duration, &mut srng),
            Vehicle::Robot => generate::room(&motion, &challenges, duration, &mut srng),
        };
        let az = srng.uniform(-core::f64::consts::PI, core::f64::consts::PI);
        let el = srng.uniform(8.0, 20.0).to_radians();
        let sun = V3::new(
            (math::cos(el) * math::sin(az)) as f32,
            math::sin(el) as f32,
            (math::cos(el) * math::cos(az)) as f32,
        );
        let exposure = [
            (srng.uniform(3.0, 9.0), srng.uniform(0.0, 6.3), 0.35),
            (srng.uniform(11.0, 23.0), srng.uniform(0.0, 6.3), 0.5),
            (srng.uniform(0.8, 1.6), srng.uniform(0.0, 6.3), 0.15),
        ];
        let (width, height, f, cx, cy) = resolution.intrinsics();
        let baseline = match vehicle {
            Vehicle::Car => CAR_BASELINE_M,
            Vehicle::Robot => ROBOT_BASELINE_M,
        };
        let camera = StereoCamera::new(f, f, cx, cy, baseline)
            .map_err(|e| anyhow::anyhow!("synthetic camera: {e}"))?;
        Ok(Self {
            id,
            seed,
            vehicle,
            frames: n,
            fps,
            width,
            height,
            camera,
            challenges,
            motion,
            scene,
            sun,
            exposure,
        })
    }

    /// Time of frame `i`, s.
    pub fn frame_time(&self, i: usize) -> f64 {
        i as f64 / self.fps
    }

    /// `left_from_right`: the right camera sits `baseline` along the left camera's x.
    pub fn left_from_right(&self) -> Se3<f64> {
        Se3::new(
            So3::identity(),
            Vector3::new(self.camera.baseline_m(), 0.0, 0.0),
        )
    }

    /// Exposure gain at time t (1 without the challenge).
    pub fn exposure_gain(&self, t: f64) -> f32 {
        let s = self.challenges.exposure as f64;
        if s <= 0.0 {
            return 1.0;
        }
        let x: f64 = self
            .exposure
            .iter()
            .map(|&(period, phase, amp)| {
                amp * math::sin(2.0 * core::f64::consts::PI * t / period + phase)
            })
            .sum();
        math::exp(1.2 * s * x) as f32
    }

    /// Unit directions from `p` towards the light sources whose glare the wet floor mirrors:
    /// the sun outdoors, the nearest ceiling lamps indoors.
    pub fn lights(&self, p: &V3) -> Vec<V3> {
        match self.scene.ceiling_m {
            None => vec![self.sun],
            Some(hc) => {
                // Lamps at the centres of the ceiling's lamp panels (every 4 m, see
                // `Material::Ceiling`).
                let mut v = Vec::with_capacity(4);
                let bx = (p.x / 4.0).floor() * 4.0;
                let bz = (p.z / 4.0).floor() * 4.0;
                for dx in [0.0f32, 4.0] {
                    for dz in [0.0f32, 4.0] {
                        let l = V3::new(bx + dx, hc, bz + dz) - p;
                        v.push(l / l.norm());
                    }
                }
                v
            }
        }
    }

    /// Ground truth `world_from_cam0` of every frame with the first camera as world (KITTI).
    pub fn poses(&self) -> Vec<Se3<f64>> {
        let first_inv = self.motion.world_from_cam(0.0).inverse();
        (0..self.frames)
            .map(|i| first_inv * self.motion.world_from_cam(self.frame_time(i)))
            .collect()
    }
}

fn draw_challenges(rng: &mut Rng) -> Challenges {
    let mut c = [0f32; 10];
    // At least 3 challenges active, each otherwise with probability 0.6.
    loop {
        for v in c.iter_mut() {
            *v = if rng.next_f64() < 0.6 {
                rng.uniform(0.35, 1.0) as f32
            } else {
                0.0
            };
        }
        if c.iter().filter(|&&v| v > 0.0).count() >= 3 {
            break;
        }
    }
    Challenges {
        dynamic: c[0],
        shadow: c[1],
        reflection: c[2],
        glare: c[3],
        flare: c[4],
        low_texture: c[5],
        repetitive: c[6],
        motion_blur: c[7],
        exposure: c[8],
        noise: c[9].max(CLEAN_NOISE),
    }
}

/// The spec written to `sequence.json`.
#[derive(serde::Serialize)]
struct SequenceJson<'a> {
    id: SequenceId,
    seed: String,
    vehicle: Vehicle,
    frames: usize,
    fps: f64,
    width: u32,
    height: u32,
    fx: f64,
    fy: f64,
    cx: f64,
    cy: f64,
    baseline_m: f64,
    challenges: Challenges,
    labels: &'a [&'a str],
    depth_scale: f32,
    static_objects: usize,
    dynamic_objects: usize,
    path_length_m: f64,
}

fn write_png_gray(path: &Path, w: u32, h: u32, data: &[u8]) -> Result<()> {
    image::save_buffer(path, data, w, h, image::ExtendedColorType::L8)
        .with_context(|| format!("cannot write {}", path.display()))
}

fn write_png_u16(path: &Path, w: u32, h: u32, data: &[u16]) -> Result<()> {
    let img: image::ImageBuffer<image::Luma<u16>, Vec<u16>> =
        image::ImageBuffer::from_raw(w, h, data.to_vec())
            .with_context(|| format!("internal: depth buffer size for {}", path.display()))?;
    img.save(path)
        .with_context(|| format!("cannot write {}", path.display()))
}

/// Depth in PNG units (× [`DEPTH_SCALE`], rounded, clamped to u16; 0 = sky).
pub fn depth_to_u16(d: f32) -> u16 {
    (d * DEPTH_SCALE).round().clamp(0.0, 65535.0) as u16
}

/// Writes frame `f` into the sequence folder `out`.
fn write_frame(out: &Path, f: &render::RenderedFrame) -> Result<()> {
    let name = format!("{:06}.png", f.index);
    let (w, h) = (f.left.width, f.left.height);
    write_png_gray(&out.join("image_0").join(&name), w, h, &f.left.image)?;
    write_png_gray(&out.join("image_1").join(&name), w, h, &f.right.image)?;
    let depth: Vec<u16> = f.left.depth.iter().map(|&d| depth_to_u16(d)).collect();
    write_png_u16(&out.join("depth").join(&name), w, h, &depth)?;
    write_png_gray(&out.join("challenge").join(&name), w, h, &f.left.label)
}

/// Renders and writes the whole sequence to `out` (KITTI layout, see the module docs), frames in
/// parallel, with a progress bar.
pub fn write_sequence(seq: &Sequence, out: &Path, progress: bool) -> Result<()> {
    use rayon::prelude::*;
    for d in ["image_0", "image_1", "depth", "challenge"] {
        std::fs::create_dir_all(out.join(d))
            .with_context(|| format!("cannot create {}", out.join(d).display()))?;
    }
    let bar = if progress {
        indicatif::ProgressBar::new(seq.frames as u64)
    } else {
        indicatif::ProgressBar::hidden()
    };
    bar.set_style(
        indicatif::ProgressStyle::with_template(
            "{msg} [{bar:40}] {pos}/{len} frames ({per_sec}, eta {eta})",
        )
        .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
    );
    bar.set_message("rendering");
    let effects: Vec<Result<render::FrameEffects>> = (0..seq.frames)
        .into_par_iter()
        .map(|i| {
            let f = render::render_frame(seq, i);
            write_frame(out, &f).with_context(|| format!("frame {i}"))?;
            bar.inc(1);
            Ok(f.effects)
        })
        .collect();
    bar.finish_and_clear();
    let mut csv = String::from("frame,t_s,gain,noise_dn,blur_px_p95,flare\n");
    for (i, e) in effects.into_iter().enumerate() {
        let e = e?;
        csv.push_str(&format!(
            "{i},{:.6},{:.6},{:.3},{:.3},{}\n",
            seq.frame_time(i),
            e.gain,
            e.noise_dn,
            e.blur_px_p95,
            u8::from(e.flare)
        ));
    }
    let write = |name: &str, text: &str| {
        std::fs::write(out.join(name), text)
            .with_context(|| format!("cannot write {}", out.join(name).display()))
    };
    write("frames.csv", &csv)?;
    let mut times = String::new();
    for i in 0..seq.frames {
        times.push_str(&format!("{:.6e}\n", seq.frame_time(i)));
    }
    write("times.txt", &times)?;
    let c = &seq.camera;
    let p = |tx: f64| {
        format!(
            "{:e} 0 {:e} {:e} 0 {:e} {:e} 0 0 0 1 0",
            c.fx(),
            c.cx(),
            tx,
            c.fy(),
            c.cy()
        )
    };
    write(
        "calib.txt",
        &format!("P0: {}\nP1: {}\n", p(0.0), p(-c.fx() * c.baseline_m())),
    )?;
    let traj = crate::dataset::Trajectory::from_se3(
        &seq.poses()
            .into_iter()
            .enumerate()
            .map(|(i, p)| (seq.frame_time(i), p))
            .collect::<Vec<_>>(),
    );
    write("poses.txt", &traj.to_kitti_string())?;
    let spec = SequenceJson {
        id: seq.id,
        seed: format!("{:#018x}", seq.seed),
        vehicle: seq.vehicle,
        frames: seq.frames,
        fps: seq.fps,
        width: seq.width,
        height: seq.height,
        fx: c.fx(),
        fy: c.fy(),
        cx: c.cx(),
        cy: c.cy(),
        baseline_m: c.baseline_m(),
        challenges: seq.challenges,
        labels: &world::LABEL_NAMES,
        depth_scale: DEPTH_SCALE,
        static_objects: seq.scene.objects.len(),
        dynamic_objects: seq.scene.dynamics.len(),
        path_length_m: seq.motion.arc_at(seq.frame_time(seq.frames - 1)),
    };
    let json = serde_json::to_string_pretty(&spec).context("serialise sequence.json")?;
    let mut f = std::fs::File::create(out.join("sequence.json"))
        .with_context(|| format!("cannot write {}", out.join("sequence.json").display()))?;
    f.write_all(json.as_bytes())?;
    f.write_all(b"\n")?;
    Ok(())
}

/// Colours of the labels in previews (RGB), index = label.
pub const LABEL_COLORS: [[u8; 3]; 8] = [
    [0, 0, 0],
    [255, 40, 40],
    [60, 60, 255],
    [0, 220, 220],
    [255, 255, 0],
    [255, 140, 0],
    [200, 0, 255],
    [0, 220, 0],
];

/// A contact sheet: `n` frames evenly spread, each the left image with the challenge mask
/// blended in colour, in a grid of `cols` columns scaled to `tile_w` px wide.
pub fn preview(seq: &Sequence, n: usize, cols: usize, tile_w: u32) -> image::RgbImage {
    let n = n.clamp(1, seq.frames);
    let cols = cols.clamp(1, n);
    let rows = n.div_ceil(cols);
    let tile_h = (tile_w as u64 * seq.height as u64 / seq.width as u64).max(1) as u32;
    let mut sheet = image::RgbImage::new(tile_w * cols as u32, tile_h * rows as u32);
    for k in 0..n {
        let i = if n == 1 {
            0
        } else {
            k * (seq.frames - 1) / (n - 1)
        };
        let f = render::render_frame(seq, i);
        let mut rgb = image::RgbImage::new(seq.width, seq.height);
        for (idx, px) in rgb.pixels_mut().enumerate() {
            let g = f.left.image[idx] as f32;
            let l = f.left.label[idx] as usize;
            *px = if l == 0 || l >= LABEL_COLORS.len() {
                image::Rgb([g as u8; 3])
            } else {
                let c = LABEL_COLORS[l];
                let mix = |a: u8| (0.55 * g + 0.45 * a as f32) as u8;
                image::Rgb([mix(c[0]), mix(c[1]), mix(c[2])])
            };
        }
        let small =
            image::imageops::resize(&rgb, tile_w, tile_h, image::imageops::FilterType::Triangle);
        let (cx, cy) = ((k % cols) as u32 * tile_w, (k / cols) as u32 * tile_h);
        image::imageops::replace(&mut sheet, &small, cx as i64, cy as i64);
    }
    sheet
}
