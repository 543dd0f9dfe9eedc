//! `ivslam pack`: write a dataset as the replay container of the Cortex-M7 firmware.

use crate::dataset;
use crate::replay::pack;
use anyhow::{Context, Result};
use std::path::PathBuf;

/// Arguments of `ivslam pack`.
///
/// Writes the first --frames frames of --dataset as one `.ivseq` file: a 48-byte header (magic
/// IVSLAMSQ, version, width, height, frame count, fx fy cx cy baseline as f32 bits), then per
/// frame the timestamp (i64 ns) and the raw left and right 8-bit planes; little-endian. The
/// Cortex-M7 firmware `replay` (firmware-sim/src/bin/replay.rs) reads it frame by frame
/// through semihosting and prints the same per-frame and trajectory digests as x86-64:
///
///   ivslam pack --dataset synth:clean/test/0/qvga@24 --out seq.ivseq
///   firmware-sim/run.sh firmware-sim/target/thumbv7em-none-eabihf/release/replay seq.ivseq
///
/// Images are not cropped (the Qvga firmware takes at most 320x240).
#[derive(clap::Args, Debug)]
pub struct Args {
    /// The sequence: `kitti:DIR`, `euroc:DIR`, `synth:SUITE/SPLIT/INDEX[/RES][@FRAMES]`, or a
    /// folder.
    #[arg(
        long,
        help = "The sequence: kitti:DIR, euroc:DIR, synth:SUITE/SPLIT/INDEX[/RES][@FRAMES], or a folder"
    )]
    pub dataset: String,
    /// Output file (.ivseq).
    #[arg(long)]
    pub out: PathBuf,
    /// Pack only the first N frames.
    #[arg(long)]
    pub frames: Option<usize>,
}

/// Runs `ivslam pack`.
pub fn run(a: &Args) -> Result<()> {
    let seq = dataset::open(&a.dataset).with_context(|| format!("open {}", a.dataset))?;
    let p = pack::pack(seq.as_ref(), a.frames, &a.out, true)?;
    let h = p.header;
    println!(
        "wrote {}: {} frames of {}x{}, {} bytes",
        a.out.display(),
        h.frames,
        h.width,
        h.height,
        p.bytes
    );
    Ok(())
}
