//! `ivslam demo`: render a short clean and a short challenging synthetic sequence, replay both
//! and print the metrics table.

use crate::cmd::replay::{table_row, TABLE_HEADER};
use crate::dataset;
use crate::replay::{self, Options};
use crate::synth::{self, Resolution, SequenceId, Split, Suite};
use anyhow::{Context, Result};
use std::path::PathBuf;

/// Arguments of `ivslam demo`.
///
/// Needs nothing but the repository: renders test sequence 0 (a car on a street) of the clean
/// and of the challenging suite with the synthetic world (`ivslam synth`), replays both with the
/// baseline tracker (`ivslam replay`) and prints RPE, ATE, failures and MDBF; each replay's
/// outputs (trajectories, CSVs, metrics.json, SVG plots) are in OUT/clean and OUT/challenging.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// Output folder (created).
    #[arg(long, default_value = "demo-out")]
    pub out: PathBuf,
    /// Frames per sequence.
    #[arg(long, default_value_t = 150)]
    pub frames: usize,
    /// Image size: qvga (320x240, the MCU preset) or kitti (1241x376).
    #[arg(long, value_enum, default_value = "qvga")]
    pub resolution: Resolution,
    /// Test-split sequence index (even: car on a street, odd: robot in a room).
    #[arg(long, default_value_t = 0)]
    pub index: usize,
}

/// Runs `ivslam demo`.
pub fn run(a: &Args) -> Result<()> {
    let mut rows = Vec::new();
    for (suite, name) in [(Suite::Clean, "clean"), (Suite::Challenging, "challenging")] {
        let id = SequenceId::new(suite, Split::Test, a.index)?;
        let seq = synth::Sequence::generate(id, a.resolution, Some(a.frames))?;
        let data = a.out.join(format!("{name}-data"));
        eprintln!(
            "rendering {name} test sequence {} ({} frames) …",
            a.index, seq.frames
        );
        synth::write_sequence(&seq, &data, true)?;
        let ds = dataset::open(&format!("kitti:{}", data.display()))
            .with_context(|| format!("cannot reopen {}", data.display()))?;
        let out = a.out.join(name);
        let s = replay::replay(
            ds.as_ref(),
            None,
            &Options {
                out: out.clone(),
                records: false,
                progress: true,
                max_frames: None,
                rpe_delta: None,
            },
        )?;
        rows.push((s, out));
    }
    println!("{TABLE_HEADER}");
    for (s, _) in &rows {
        println!("{}", table_row(s));
    }
    for (s, out) in &rows {
        println!(
            "{}: plots {} and {}",
            s.sequence,
            out.join("trajectory.svg").display(),
            out.join("counts.svg").display()
        );
    }
    Ok(())
}
