//! Runs the core's reference workloads on PGM files given as arguments and prints the digests
//! in the same format as the firmware. Built for `aarch64-unknown-linux-gnu` and run under
//! qemu-user by the cross-architecture tests; it also runs natively.

use std::process::ExitCode;

fn main() -> ExitCode {
    let args: Vec<String> = std::env::args().skip(1).collect();
    if args.is_empty() {
        eprintln!("usage: ivslam-aarch64-probe IMAGE.pgm");
        return ExitCode::from(2);
    }
    let bytes = match std::fs::read(&args[0]) {
        Ok(b) => b,
        Err(e) => {
            eprintln!("error: cannot read {}: {e}", args[0]);
            return ExitCode::from(1);
        }
    };
    match ivslam_tests_report(&bytes) {
        Ok(s) => {
            print!("{s}");
            ExitCode::SUCCESS
        }
        Err(e) => {
            eprintln!("error: {}: {e}", args[0]);
            ExitCode::from(1)
        }
    }
}

fn ivslam_tests_report(bytes: &[u8]) -> Result<String, String> {
    let mut out = String::new();
    let mut ws = Box::new(ivslam_core::workload::Workspace::new());
    ivslam_core::workload::report(bytes, &mut ws, &mut out).map_err(|e| e.to_string())?;
    Ok(out)
}
