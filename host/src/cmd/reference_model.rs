//! `ivslam reference-model`: writes the seeded reference costmap network of a preset as ONNX.

use crate::model::graph;
use anyhow::{Context, Result};
use std::path::PathBuf;

/// Arguments of `ivslam reference-model`.
///
/// The network is untrained (seeded He-initialised weights): it fixes the architecture, the
/// interchange convention and the runtime's cost; trained weights come from `ivslam train`.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// Preset whose input size to use: qvga, vga, kitti.
    #[arg(long, default_value = "qvga")]
    pub preset: String,
    /// Weight seed.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Output ONNX file.
    #[arg(long)]
    pub out: PathBuf,
}

/// Runs `ivslam reference-model`.
pub fn run(a: &Args) -> Result<()> {
    let p = super::export::preset(&a.preset)?;
    let g = graph::reference(p.height, p.width, a.seed);
    std::fs::write(&a.out, g.to_onnx_bytes())
        .with_context(|| format!("writing {}", a.out.display()))?;
    let (gh, gw) = g.output_hw();
    println!(
        "wrote {}: reference network for {} ({}x{} → {gw}x{gh}), {} nodes, {:.2} M MACs",
        a.out.display(),
        p.name,
        p.width,
        p.height,
        g.nodes.len(),
        g.macs() as f64 / 1e6
    );
    Ok(())
}
