//! `ivslam export`: ONNX costmap model → the core's int8 `.ivq` blob.

use crate::model::{self, graph::Graph};
use anyhow::{bail, Context, Result};
use ivslam_core::preset::PresetInfo;
use std::path::PathBuf;

/// Arguments of `ivslam export`.
///
/// The ONNX model must follow the interchange convention: input `[1, 1, H, W]` float
/// (pixel / 255), output `[1, 1, ⌈H/8⌉, ⌈W/8⌉]` costs in [0, 1], built only from Conv
/// (3×3, depthwise 3×3, 1×1; stride 1 or 2; pads 1 for 3×3), Relu, Clip(0, 6), Add and a final
/// Sigmoid. Every node is checked; the first unsupported one is reported by name and op.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// The float ONNX model.
    #[arg(long)]
    pub onnx: PathBuf,
    /// Folder of calibration images (.pgm/.png/.jpg, resized to the model input).
    #[arg(long)]
    pub calib: PathBuf,
    /// Preset the model must fit (input size, costmap grid, activation arena): qvga, vga, kitti.
    #[arg(long, default_value = "qvga")]
    pub preset: String,
    /// Output blob (.ivq).
    #[arg(long)]
    pub out: PathBuf,
    /// Folder of images on which to compare the int8 output with tract's float output.
    #[arg(long)]
    pub verify: Option<PathBuf>,
    /// Fail when the verified mean absolute error exceeds this (costs in [0, 1]).
    #[arg(long)]
    pub max_mean_error: Option<f64>,
}

fn bar(n: usize, what: &str) -> indicatif::ProgressBar {
    let b = indicatif::ProgressBar::new(n as u64);
    if let Ok(s) = indicatif::ProgressStyle::with_template("{msg:12} [{bar:40}] {pos}/{len} images")
    {
        b.set_style(s);
    }
    b.set_message(what.to_string());
    b
}

/// The preset called `name`, or an error listing the choices.
pub fn preset(name: &str) -> Result<&'static PresetInfo> {
    PresetInfo::by_name(name).with_context(|| {
        let names: Vec<_> = ivslam_core::preset::ALL.iter().map(|p| p.name).collect();
        format!(
            "unknown preset '{name}'; choose one of: {}",
            names.join(", ")
        )
    })
}

/// Exports `onnx` (bytes) with calibration images; returns the blob.
pub fn export_bytes(
    onnx: &[u8],
    g: &Graph,
    calib: &[model::GreyImage],
    preset: &PresetInfo,
) -> Result<Vec<u8>> {
    let pb = bar(calib.len(), "calibrating");
    let ranges = model::calibrate(onnx, g, calib, &pb)?;
    pb.finish_and_clear();
    let blob = model::quantize::quantize(g, &ranges)?;
    ivslam_core::cnn::Model::parse_for(&blob, preset).map_err(|e| {
        anyhow::anyhow!(
            "the quantised model does not fit preset {}: {e}",
            preset.name
        )
    })?;
    Ok(blob)
}

/// Reads and checks an ONNX file into a graph.
pub fn load_onnx(path: &std::path::Path) -> Result<(Vec<u8>, Graph)> {
    let bytes = std::fs::read(path).with_context(|| format!("reading {}", path.display()))?;
    let proto = model::graph::decode_onnx(&bytes).with_context(|| format!("{}", path.display()))?;
    let g = Graph::from_onnx(&proto).with_context(|| format!("{}", path.display()))?;
    Ok((bytes, g))
}

/// Runs `ivslam export`.
pub fn run(a: &Args) -> Result<()> {
    let p = preset(&a.preset)?;
    let (onnx, g) = load_onnx(&a.onnx)?;
    if (g.width, g.height) != (p.width, p.height) {
        bail!(
            "{}: model input {}x{} is not the image size of preset {} ({}x{})",
            a.onnx.display(),
            g.width,
            g.height,
            p.name,
            p.width,
            p.height
        );
    }
    println!(
        "model {}: input {}x{}, {} nodes, {:.2} M MACs",
        a.onnx.display(),
        g.width,
        g.height,
        g.nodes.len(),
        g.macs() as f64 / 1e6
    );
    let calib = model::read_image_dir(&a.calib, g.width, g.height)?;
    let blob = export_bytes(&onnx, &g, &calib, p)?;
    let m = ivslam_core::cnn::Model::parse(&blob).map_err(|e| anyhow::anyhow!("{e}"))?;
    std::fs::write(&a.out, &blob).with_context(|| format!("writing {}", a.out.display()))?;
    println!(
        "wrote {}: {} bytes, {} ops, arena {} bytes (preset {} has {}), grid {}x{}, calibrated on {} images",
        a.out.display(),
        blob.len(),
        m.ops().len(),
        m.arena_bytes(),
        p.name,
        p.model_arena_bytes,
        m.output_shape().w,
        m.output_shape().h,
        calib.len()
    );
    if let Some(dir) = &a.verify {
        let imgs = model::read_image_dir(dir, g.width, g.height)?;
        let pb = bar(imgs.len(), "verifying");
        let acc = model::verify(&onnx, &blob, &g, &imgs, &pb)?;
        pb.finish_and_clear();
        println!(
            "verify on {} images ({} cells): int8 vs tract f32 mean |error| {:.4}, max {:.4} (target mean <= 0.02: {})",
            acc.images,
            acc.cells,
            acc.mean_abs,
            acc.max_abs,
            if acc.mean_abs <= 0.02 { "met" } else { "NOT met" }
        );
        if let Some(limit) = a.max_mean_error {
            if acc.mean_abs > limit {
                bail!(
                    "mean error {:.4} exceeds --max-mean-error {limit}",
                    acc.mean_abs
                );
            }
        }
    }
    Ok(())
}
