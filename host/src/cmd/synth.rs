//! `ivslam synth`: render one sequence of the synthetic world to a KITTI-layout folder.

use crate::synth::{self, Resolution, SequenceId, Split, Suite};
use anyhow::{Context, Result};
use std::path::PathBuf;

/// Arguments of `ivslam synth`.
///
/// Writes image_0/, image_1/ (rectified grey stereo), times.txt, calib.txt (P0/P1), poses.txt
/// (world_from_cam0, first camera = world), depth/ (16-bit PNG, metres × 256, 0 = sky),
/// challenge/ (8-bit labels: 0 none, 1 dynamic, 2 shadow, 3 reflection, 4 glare, 5 flare,
/// 6 low texture, 7 repetitive), frames.csv and sequence.json. Same arguments ⇒ same bytes.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// Suite: clean (easy for stereo VO) or challenging (several failure sources per sequence).
    #[arg(long, value_enum, default_value = "clean")]
    pub suite: Suite,
    /// Split: train (20 sequences) or test (6 sequences).
    #[arg(long, value_enum, default_value = "train")]
    pub split: Split,
    /// Sequence index within the split (even: car on a street, odd: robot in a room).
    #[arg(long, default_value_t = 0)]
    pub index: usize,
    /// Image size: qvga (320x240) or kitti (1241x376).
    #[arg(long, value_enum, default_value = "qvga")]
    pub resolution: Resolution,
    /// Output folder (created).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Render only the first N frames (the sequence's world and path are unchanged).
    #[arg(long)]
    pub frames: Option<usize>,
    /// Also write a contact sheet of sample frames with the challenge masks overlaid.
    #[arg(long)]
    pub preview: Option<PathBuf>,
    /// Frames on the contact sheet.
    #[arg(long, default_value_t = 12)]
    pub preview_frames: usize,
    /// Render frames with this many threads (default: all cores).
    #[arg(long)]
    pub threads: Option<usize>,
}

/// Runs `ivslam synth`.
pub fn run(a: &Args) -> Result<()> {
    if a.out.is_none() && a.preview.is_none() {
        anyhow::bail!("nothing to do: give --out DIR and/or --preview FILE.png");
    }
    let id = SequenceId::new(a.suite, a.split, a.index)?;
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(a.threads.unwrap_or(0))
        .build()
        .context("thread pool")?;
    pool.install(|| -> Result<()> {
        let seq = synth::Sequence::generate(id, a.resolution, a.frames)?;
        eprintln!(
            "sequence {:?}/{:?}/{} seed {:#018x}: {:?}, {} frames at {} Hz, {}x{}, {} static + {} dynamic objects, challenges {:?}",
            a.suite,
            a.split,
            a.index,
            seq.seed,
            seq.vehicle,
            seq.frames,
            seq.fps,
            seq.width,
            seq.height,
            seq.scene.objects.len(),
            seq.scene.dynamics.len(),
            seq.challenges
        );
        if let Some(out) = &a.out {
            let t0 = std::time::Instant::now();
            synth::write_sequence(&seq, out, true)?;
            let dt = t0.elapsed().as_secs_f64();
            eprintln!(
                "wrote {} frames to {} in {dt:.1} s ({:.2} stereo frames/s incl. PNG encoding, {} threads)",
                seq.frames,
                out.display(),
                seq.frames as f64 / dt,
                rayon::current_num_threads()
            );
        }
        if let Some(p) = &a.preview {
            let sheet = synth::preview(&seq, a.preview_frames, 4, 480.min(seq.width.max(320)));
            sheet.save(p).with_context(|| format!("cannot write {}", p.display()))?;
            eprintln!("wrote preview {}", p.display());
        }
        Ok(())
    })
}
