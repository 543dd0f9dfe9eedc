//! Host side of the ORB frontend: image and costmap loading, a large-capacity extractor for
//! workstation images (the Oxford and Middlebury sets exceed every preset), keypoint CSV and
//! drawings. The computation is the core's, unchanged; only the capacities differ.

use anyhow::{bail, Context, Result};
use ivslam_core::costmap::CostmapView;
use ivslam_core::image::ImageView;
use ivslam_core::orb::{self, Config, Features, Keypoint, OrbScratch, Stats, CELL_PX};
use ivslam_core::pyramid::{pyramid_bytes, Pyramid};
use ivslam_core::stereo::{StereoMatches, StereoScratch};
use std::fmt::Write as _;
use std::path::Path;

/// `println!` that carries on quietly when stdout is closed (`ivslam orb … | head`) instead of
/// panicking, so the command's files are still written; other write errors go to stderr once
/// per line.
#[macro_export]
macro_rules! say {
    ($($arg:tt)*) => {{
        use std::io::Write as _;
        let mut out = std::io::stdout().lock();
        if let Err(e) = writeln!(out, $($arg)*) {
            if e.kind() != std::io::ErrorKind::BrokenPipe {
                eprintln!("warning: writing to stdout: {e}");
            }
        }
    }};
}
pub use say;

/// Widest image the host tools accept, px (the core's `MAX_IMAGE_WIDTH`).
pub const MAX_WIDTH: usize = ivslam_core::pyramid::MAX_IMAGE_WIDTH;
/// Tallest image the host tools accept, px.
pub const MAX_HEIGHT: usize = 1536;
/// Most features the host tools extract per image.
pub const MAX_FEATURES: usize = 8192;
/// Candidate buffer per level (the preset rule: 4 × (budget + 2 per default cell)).
pub const CANDIDATES: usize = (1 + orb::RESERVE_PER_SELECTED)
    * (MAX_FEATURES + 2 * MAX_WIDTH.div_ceil(CELL_PX) * MAX_HEIGHT.div_ceil(CELL_PX));

/// Pyramid of the largest host image.
pub type HostPyramid = Pyramid<{ pyramid_bytes(MAX_WIDTH, MAX_HEIGHT, 8, 1.2) }>;
/// Feature set of the host tools.
pub type HostFeatures = Features<MAX_FEATURES>;
/// Extractor scratch of the host tools.
pub type HostScratch = OrbScratch<{ MAX_WIDTH * MAX_HEIGHT }, MAX_WIDTH, CANDIDATES>;

/// A grey image owned by the host.
#[derive(Clone, Debug)]
pub struct Gray {
    /// Packed pixels.
    pub pixels: Vec<u8>,
    /// Width, px.
    pub width: usize,
    /// Height, px.
    pub height: usize,
}

impl Gray {
    /// A core view of the image.
    pub fn view(&self) -> Result<ImageView<'_>> {
        ImageView::packed(&self.pixels, self.width, self.height).map_err(|e| anyhow::anyhow!("{e}"))
    }
}

/// Reads a PNG/PGM/PPM/JPEG… file as 8-bit grey (colour converted by the `image` crate's luma
/// weights).
pub fn load_gray(path: &Path) -> Result<Gray> {
    let img = image::open(path)
        .with_context(|| format!("cannot read image {}", path.display()))?
        .into_luma8();
    let (w, h) = (img.width() as usize, img.height() as usize);
    if w == 0 || h == 0 {
        bail!("image {} is empty ({w}×{h})", path.display());
    }
    Ok(Gray {
        pixels: img.into_raw(),
        width: w,
        height: h,
    })
}

/// A costmap read from a grey image whose pixels are cell costs (0 reliable … 255 unreliable),
/// with the cell size that makes the grid cover an image of `width × height`.
#[derive(Clone, Debug)]
pub struct Costmap {
    /// Cells, row-major.
    pub cells: Vec<u8>,
    /// Grid width, cells.
    pub width: usize,
    /// Grid height, cells.
    pub height: usize,
    /// Pixels per cell side.
    pub cell_px: usize,
}

impl Costmap {
    /// Loads `path` for an image of `width × height` px.
    pub fn load(path: &Path, width: usize, height: usize) -> Result<Self> {
        let g = load_gray(path)?;
        let cell_px = width.div_ceil(g.width).max(1);
        if g.width * cell_px < width
            || g.height * cell_px < height
            || (g.height - 1) * cell_px >= height
        {
            bail!(
                "costmap {} is {}×{} cells, which does not tile a {width}×{height} image with square cells ({cell_px} px)",
                path.display(),
                g.width,
                g.height
            );
        }
        Ok(Self {
            cells: g.pixels,
            width: g.width,
            height: g.height,
            cell_px,
        })
    }
    /// A core view.
    pub fn view(&self) -> Result<CostmapView<'_>> {
        CostmapView::new(&self.cells, self.width, self.height, self.cell_px)
            .map_err(|e| anyhow::anyhow!("{e}"))
    }
}

/// A pyramid, scratch and feature set at host capacity (≈ 14 MiB; build with [`Extractor::boxed`]).
pub struct Extractor {
    /// Pyramid of the last image.
    pub pyramid: HostPyramid,
    /// Working memory.
    pub scratch: HostScratch,
    /// Features of the last image.
    pub features: HostFeatures,
}

impl Extractor {
    /// A boxed extractor, built on the large-stack thread.
    pub fn boxed() -> Box<Self> {
        crate::stack::boxed(|| Self {
            pyramid: HostPyramid::new(),
            scratch: HostScratch::new(),
            features: HostFeatures::new(),
        })
    }

    /// Builds the pyramid of `img` and extracts its features.
    pub fn run(
        &mut self,
        img: &Gray,
        costmap: Option<&CostmapView<'_>>,
        cfg: &Config,
    ) -> Result<Stats> {
        if img.width > MAX_WIDTH || img.height > MAX_HEIGHT {
            bail!(
                "image {}×{} exceeds the host tools' {MAX_WIDTH}×{MAX_HEIGHT}",
                img.width,
                img.height
            );
        }
        self.pyramid
            .build(&img.view()?, 8, 1.2)
            .map_err(|e| anyhow::anyhow!("{e}"))?;
        orb::extract_into(
            &self.pyramid,
            costmap,
            cfg,
            &mut self.scratch,
            &mut self.features,
        )
        .map_err(|e| anyhow::anyhow!("{e}"))
    }
}

/// Stereo results and scratch at host capacity.
pub struct StereoBuffers {
    /// Per left feature.
    pub matches: StereoMatches<MAX_FEATURES>,
    /// Working memory.
    pub scratch: StereoScratch<MAX_FEATURES>,
}

impl StereoBuffers {
    /// Boxed, built on the large-stack thread.
    pub fn boxed() -> Box<Self> {
        crate::stack::boxed(|| Self {
            matches: StereoMatches::new(),
            scratch: StereoScratch::new(),
        })
    }
}

/// The descriptor as 64 hex digits (byte 0 first).
pub fn hex(desc: &[u8; 32]) -> String {
    let mut s = String::with_capacity(64);
    for b in desc {
        let _ = write!(s, "{b:02x}");
    }
    s
}

/// `x,y,level,angle_deg,response,descriptor` lines (with a header) for a feature set.
pub fn keypoints_csv<const N: usize>(f: &Features<N>) -> String {
    let mut s = String::from("x,y,level,angle_deg,response,descriptor\n");
    for (k, d) in f.keypoints().iter().zip(f.descriptors()) {
        let _ = writeln!(
            s,
            "{},{},{},{},{},{}",
            k.x,
            k.y,
            k.level,
            k.angle_deg,
            k.response,
            hex(d)
        );
    }
    s
}

const LEVEL_COLOURS: [[u8; 3]; 8] = [
    [255, 40, 40],
    [255, 160, 0],
    [230, 230, 0],
    [40, 220, 40],
    [0, 200, 230],
    [60, 90, 255],
    [190, 60, 255],
    [255, 255, 255],
];

fn plot(img: &mut image::RgbImage, x: i64, y: i64, c: [u8; 3]) {
    if x >= 0 && y >= 0 && (x as u32) < img.width() && (y as u32) < img.height() {
        img.put_pixel(x as u32, y as u32, image::Rgb(c));
    }
}

/// Draws keypoints (circle of radius 3·s^level coloured by level, a line for the angle) on an
/// RGB copy of `gray`.
pub fn draw_keypoints(gray: &Gray, kps: &[Keypoint]) -> image::RgbImage {
    let mut img = image::RgbImage::from_fn(gray.width as u32, gray.height as u32, |x, y| {
        let v = gray.pixels[y as usize * gray.width + x as usize];
        image::Rgb([v, v, v])
    });
    for k in kps {
        let c = LEVEL_COLOURS[usize::from(k.level).min(7)];
        let r = 3.0 * 1.2f64.powi(i32::from(k.level));
        let steps = (r * 8.0).ceil() as usize;
        for i in 0..steps {
            let a = i as f64 / steps as f64 * std::f64::consts::TAU;
            plot(
                &mut img,
                (k.x as f64 + r * a.cos()).round() as i64,
                (k.y as f64 + r * a.sin()).round() as i64,
                c,
            );
        }
        let a = f64::from(k.angle_deg).to_radians();
        for t in 0..=(r.ceil() as i64) {
            let t = t as f64;
            plot(
                &mut img,
                (k.x as f64 + t * a.cos()).round() as i64,
                (k.y as f64 + t * a.sin()).round() as i64,
                c,
            );
        }
    }
    img
}

/// Median of durations in milliseconds.
pub fn median_ms(times: &mut [f64]) -> f64 {
    if times.is_empty() {
        return 0.0;
    }
    times.sort_by(f64::total_cmp);
    times[times.len() / 2]
}
