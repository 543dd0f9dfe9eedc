//! Costmap models on the host: ONNX in (checked node by node), tract's float inference,
//! calibration, int8 quantisation to the core's `.ivq` blob, and accuracy checks.
//!
//! - [`graph`]: the float graph, the reference networks, ONNX writing and checked reading;
//! - [`float`]: tract's f32 inference (reference output, calibration ranges);
//! - [`quantize`]: post-training quantisation rules and the blob;
//! - [`blob`]: the wire structs written with postcard.

pub mod blob;
pub mod float;
pub mod graph;
pub mod quantize;

use anyhow::{bail, ensure, Context, Result};
use ivslam_core::cnn::{Config, Model};
use ivslam_core::image::ImageView;
use std::path::{Path, PathBuf};

/// A grey calibration or test image at the model's input size.
pub struct GreyImage {
    /// Where it came from.
    pub path: PathBuf,
    /// Width, px.
    pub width: usize,
    /// Height, px.
    pub height: usize,
    /// Row-major pixels.
    pub pixels: Vec<u8>,
}

/// Reads a PGM/PNG (any format the `image` crate reads plus binary PGM) as 8-bit grey.
pub fn read_grey(path: &Path) -> Result<GreyImage> {
    let bytes = std::fs::read(path).with_context(|| format!("reading {}", path.display()))?;
    if bytes.starts_with(b"P5") {
        let v = ivslam_core::pgm::parse(&bytes)
            .map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))?;
        let mut px = Vec::with_capacity(v.width() * v.height());
        for y in 0..v.height() {
            px.extend_from_slice(&v.row(y)[..v.width()]);
        }
        return Ok(GreyImage {
            path: path.to_path_buf(),
            width: v.width(),
            height: v.height(),
            pixels: px,
        });
    }
    let img = image::load_from_memory(&bytes)
        .with_context(|| format!("{}: not a readable image", path.display()))?
        .into_luma8();
    Ok(GreyImage {
        path: path.to_path_buf(),
        width: img.width() as usize,
        height: img.height() as usize,
        pixels: img.into_raw(),
    })
}

impl GreyImage {
    /// The image resized (bilinear, the core's `resize_bilinear`) to `width × height`.
    pub fn resized(&self, width: usize, height: usize) -> GreyImage {
        if self.width == width && self.height == height {
            return GreyImage {
                path: self.path.clone(),
                width,
                height,
                pixels: self.pixels.clone(),
            };
        }
        let mut px = vec![0u8; width * height];
        ivslam_core::pyramid::resize_bilinear(
            &self.pixels,
            self.width,
            self.height,
            &mut px,
            width,
            height,
        );
        GreyImage {
            path: self.path.clone(),
            width,
            height,
            pixels: px,
        }
    }
}

/// Every `.pgm`/`.png`/`.jpg` image in `dir` (sorted by name), resized to `width × height`.
pub fn read_image_dir(dir: &Path, width: usize, height: usize) -> Result<Vec<GreyImage>> {
    let mut paths: Vec<PathBuf> = std::fs::read_dir(dir)
        .with_context(|| format!("reading image folder {}", dir.display()))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| {
            p.extension()
                .and_then(|e| e.to_str())
                .map(|e| {
                    matches!(
                        e.to_ascii_lowercase().as_str(),
                        "pgm" | "png" | "jpg" | "jpeg"
                    )
                })
                .unwrap_or(false)
        })
        .collect();
    paths.sort();
    ensure!(
        !paths.is_empty(),
        "no .pgm/.png/.jpg images in {}",
        dir.display()
    );
    paths
        .iter()
        .map(|p| Ok(read_grey(p)?.resized(width, height)))
        .collect()
}

/// Runs the core's int8 inference of `blob` on `pixels`; returns the costmap grid (row-major)
/// and its width.
pub fn run_int8(
    blob: &[u8],
    pixels: &[u8],
    width: usize,
    height: usize,
) -> Result<(Vec<u8>, usize)> {
    let model = Model::parse(blob).map_err(|e| anyhow::anyhow!("model: {e}"))?;
    let img =
        ImageView::packed(pixels, width, height).map_err(|e| anyhow::anyhow!("image: {e}"))?;
    let mut arena = vec![0i8; model.arena_bytes()];
    let g = model.output_shape();
    let mut out = vec![0u8; g.h * g.w];
    model
        .run_into(&img, &mut arena, &mut out, &Config::default())
        .map_err(|e| anyhow::anyhow!("inference: {e}"))?;
    Ok((out, g.w))
}

/// Calibration over `images`: the float range of every tensor of `g`, from tract.
pub fn calibrate(
    onnx: &[u8],
    g: &graph::Graph,
    images: &[GreyImage],
    progress: &indicatif::ProgressBar,
) -> Result<quantize::Ranges> {
    let names: Vec<String> = g.names[1..g.names.len() - 1].to_vec();
    let fm = float::FloatModel::load(onnx, g.height, g.width, Some(&names))?;
    let mut r = quantize::Ranges::new(g);
    for img in images {
        let outs = fm
            .run(&img.pixels)
            .with_context(|| format!("float inference on {}", img.path.display()))?;
        if outs.len() != names.len() {
            bail!(
                "tract returned {} outputs, expected {}",
                outs.len(),
                names.len()
            );
        }
        for (i, (_, v)) in outs.iter().enumerate() {
            r.observe(i + 1, v);
        }
        r.images += 1;
        progress.inc(1);
    }
    Ok(r)
}

/// int8 versus float on the same images.
#[derive(Clone, Debug, serde::Serialize)]
pub struct Accuracy {
    /// Images compared.
    pub images: usize,
    /// Cells compared.
    pub cells: usize,
    /// Mean |int8/255 − float| over all cells.
    pub mean_abs: f64,
    /// Largest |int8/255 − float|.
    pub max_abs: f64,
}

/// Compares the core's int8 output of `blob` with tract's float output of `onnx`.
pub fn verify(
    onnx: &[u8],
    blob: &[u8],
    g: &graph::Graph,
    images: &[GreyImage],
    progress: &indicatif::ProgressBar,
) -> Result<Accuracy> {
    let fm = float::FloatModel::load(onnx, g.height, g.width, None)?;
    let (mut sum, mut max, mut cells) = (0f64, 0f64, 0usize);
    for img in images {
        let (q, _) = run_int8(blob, &img.pixels, g.width, g.height)
            .with_context(|| format!("int8 inference on {}", img.path.display()))?;
        let f = fm.run(&img.pixels)?;
        let f = &f.first().context("tract returned no output")?.1;
        ensure!(
            f.len() == q.len(),
            "float output has {} cells, int8 {}",
            f.len(),
            q.len()
        );
        for (&a, &b) in q.iter().zip(f) {
            let e = (f64::from(a) / 255.0 - f64::from(b)).abs();
            sum += e;
            max = max.max(e);
        }
        cells += q.len();
        progress.inc(1);
    }
    Ok(Accuracy {
        images: images.len(),
        cells,
        mean_abs: sum / cells.max(1) as f64,
        max_abs: max,
    })
}

/// Seeds of the synthetic calibration images of the reference models.
pub const REFERENCE_CALIBRATION_SEEDS: [u64; 8] = [11, 12, 13, 14, 15, 16, 17, 18];

/// The reference models' calibration set: the core's deterministic texture pattern
/// ([`ivslam_core::workload::test_pattern`]) for each of [`REFERENCE_CALIBRATION_SEEDS`].
pub fn reference_calibration_images(width: usize, height: usize) -> Vec<GreyImage> {
    REFERENCE_CALIBRATION_SEEDS
        .iter()
        .map(|&s| {
            let mut px = vec![0u8; width * height];
            ivslam_core::workload::test_pattern(&mut px, width, height, s);
            GreyImage {
                path: PathBuf::from(format!("<test_pattern seed {s}>")),
                width,
                height,
                pixels: px,
            }
        })
        .collect()
}
