//! The `ivslam` command line.

use clap::{Parser, Subcommand};
use ivslam_host::cmd;

/// ivslam: introspective stereo visual SLAM for small robot boards.
///
/// Every subcommand prints what it does; `ivslam <command> --help` explains its options.
#[derive(Parser, Debug)]
#[command(name = "ivslam", version, about, long_about = None, propagate_version = true)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand, Debug)]
enum Command {
    /// Print the core's memory per component for a preset (what a board must hold).
    Audit(cmd::audit::Args),
    /// Solve a stereo bundle-adjustment problem file (Schur-complement LM, per-observation Huber).
    ///
    /// Reads the text format of shared/data/ba/README.md and solves it with the core's
    /// sliding-window BA: Levenberg-Marquardt, points eliminated by the Schur complement,
    /// per-observation Huber thresholds from the file, pose 0 fixed. By default it runs to
    /// convergence with Ceres' tolerances (function 1e-8, gradient 1e-12, parameter 1e-10) and
    /// prints the initial and final cost as ½Σρ (Ceres' convention), the iterations, the solve
    /// time and the accuracy against the file's ground truth. host/benches/ba_vs_ceres.sh runs
    /// it beside Ceres on the same file.
    Ba(cmd::ba::Args),
    /// Render a short clean and a short challenging synthetic sequence, replay both, print the metrics.
    Demo(cmd::demo::Args),
    /// Extract ORB features from one image (timed); write them as CSV or draw them.
    Orb(cmd::orb::Args),
    /// Match ORB features between a rectified stereo pair (timed); write u_r and depth per match.
    Stereo(cmd::stereo::Args),
    /// Run the stereo tracker over a dataset; write trajectory, per-frame CSVs, metrics and plots.
    Replay(cmd::replay::Args),
    /// Render a sequence of the synthetic stereo world (KITTI layout, depth, challenge masks).
    Synth(cmd::synth::Args),
}

fn main() {
    let cli = Cli::parse();
    let result = match &cli.command {
        Command::Audit(a) => cmd::audit::run(a),
        Command::Ba(a) => cmd::ba::run(a),
        Command::Demo(a) => cmd::demo::run(a),
        Command::Orb(a) => cmd::orb::run(a),
        Command::Stereo(a) => cmd::stereo::run(a),
        Command::Replay(a) => cmd::replay::run(a),
        Command::Synth(a) => cmd::synth::run(a),
    };
    if let Err(e) = result {
        eprintln!("error: {e:#}");
        std::process::exit(1);
    }
}
