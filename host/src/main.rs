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
    /// Write a dataset as the replay container of the Cortex-M7 firmware (header + raw planes).
    ///
    /// Writes the first --frames frames of --dataset as one `.ivseq` file: a 48-byte header
    /// (magic IVSLAMSQ, version 1, width, height, frame count, fx fy cx cy baseline as f32 bits,
    /// 4 reserved zero bytes), then per frame the timestamp (i64 ns) and the raw left and right
    /// 8-bit planes, all little-endian. The firmware `replay` (firmware-sim/src/bin/replay.rs)
    /// reads it frame by frame through semihosting and prints the same per-frame and trajectory
    /// digests as x86-64 (`ivslam_core::tracking::replay`). Images are not cropped: the Qvga
    /// firmware takes at most 320x240. Example:
    ///   ivslam pack --dataset synth:clean/test/0/qvga@24 --out seq.ivseq
    Pack(cmd::pack::Args),
    /// Run the stereo tracker over a dataset; write trajectory, per-frame CSVs, metrics and plots.
    Replay(cmd::replay::Args),
    /// Render a sequence of the synthetic stereo world (KITTI layout, depth, challenge masks).
    ///
    /// Writes image_0/, image_1/ (rectified grey stereo), times.txt, calib.txt (P0/P1), poses.txt
    /// (world_from_cam0, first camera = world), depth/ (16-bit PNG, metres x 256, 0 = sky),
    /// challenge/ (8-bit labels: 0 none, 1 dynamic, 2 own shadow, 3 reflection, 4 glare, 5 lens
    /// flare, 6 low texture, 7 repetitive texture), frames.csv (exposure gain, noise, blur per
    /// frame) and sequence.json. Suites: clean and challenging, 20 train + 6 test sequences each
    /// (even index: car on a street, odd: robot in a room), 300-1000 frames. Same arguments give
    /// the same bytes. Frames render in parallel on all cores.
    Synth(cmd::synth::Args),
    /// Evaluate a trajectory against ground truth (RPE/APE exactly as evo, failures, MDBF).
    ///
    /// Timestamped trajectories (TUM, EuRoC CSV) are associated as evo does (nearest stamp within
    /// --max-diff); KITTI files need one pose per frame in both. RPE pairs are those of
    /// `evo_rpe --delta D --delta_unit m` (path length along the estimate, consecutive pairs);
    /// APE after SE(3) and Sim(3) Umeyama alignment. With --failures the trajectory is split at
    /// each failure, every segment is evaluated (and aligned) on its own, RMSEs are weighted by
    /// segment length, and MDBF = distance travelled / failures.
    Eval(cmd::eval::Args),
    /// Quantise an ONNX costmap model to the core's int8 blob (calibrate, check, verify).
    Export(cmd::export::Args),
    /// Run the core's int8 costmap inference on one image (CSV grid, overlay PNG).
    Costmap(cmd::costmap::Args),
    /// Write the seeded reference costmap network of a preset as ONNX.
    ReferenceModel(cmd::reference_model::Args),
}

/// The x86-64 build targets x86-64-v3 (`.cargo/config.toml`); on an older CPU, say so instead of
/// dying of an illegal instruction somewhere later.
#[cfg(target_arch = "x86_64")]
#[inline(never)]
fn check_cpu() {
    if !(std::arch::is_x86_feature_detected!("avx2")
        && std::arch::is_x86_feature_detected!("fma")
        && std::arch::is_x86_feature_detected!("bmi2"))
    {
        eprintln!(
            "error: this build of ivslam needs an x86-64-v3 CPU (AVX2, FMA, BMI2); rebuild for \
             this one with RUSTFLAGS=\"-C target-cpu=native\" cargo build --release -p ivslam-host"
        );
        std::process::exit(2);
    }
}

#[cfg(not(target_arch = "x86_64"))]
fn check_cpu() {}

fn main() {
    check_cpu();
    let cli = Cli::parse();
    let result = match &cli.command {
        Command::Audit(a) => cmd::audit::run(a),
        Command::Ba(a) => cmd::ba::run(a),
        Command::Demo(a) => cmd::demo::run(a),
        Command::Orb(a) => cmd::orb::run(a),
        Command::Stereo(a) => cmd::stereo::run(a),
        Command::Pack(a) => cmd::pack::run(a),
        Command::Replay(a) => cmd::replay::run(a),
        Command::Synth(a) => cmd::synth::run(a),
        Command::Eval(a) => cmd::eval::run(a),
        Command::Export(a) => cmd::export::run(a),
        Command::Costmap(a) => cmd::costmap::run(a),
        Command::ReferenceModel(a) => cmd::reference_model::run(a),
    };
    if let Err(e) = result {
        eprintln!("error: {e:#}");
        std::process::exit(1);
    }
}
