//! The Qvga tracker on the Cortex-M7 (QEMU `mps2-an500`) replays a short synthetic QVGA
//! sequence, frames fed through semihosting, and prints exactly the per-frame lines (status,
//! digest of the pose bits, counts) and the trajectory digest that x86-64 prints for the same
//! container, every frame tracked, within 1 MiB of RAM including the measured peak stack.
//!
//! The container is `ivslam pack`'s (`ivslam_host::replay::pack`); both sides run
//! `ivslam_core::tracking::replay::replay`, so there is one definition of the digests. The x86
//! trajectory digest is also checked against `ivslam replay`'s, which builds its pyramids from
//! image buffers (`Tracker::track`) instead of in place (`Tracker::track_pyramids`).
//!
//! A truncated, corrupt or out-of-order container is a clear `error:` line and a failure exit
//! on the board, never a fault.

use ivslam_core::preset::qvga;
use ivslam_core::tracking::replay::{self, ContainerError, ReplayError};
use ivslam_host::dataset;
use ivslam_host::replay::{pack, Options};
use ivslam_tests::{
    build_firmware_bin, check_firmware_memory, report_value, require_tool, run_firmware,
};
use std::path::{Path, PathBuf};

/// The sequence: clean street, test split, first frames at QVGA. QEMU runs the tracker at a
/// few frames per second, so the sequence stays short.
const SPEC: &str = "synth:clean/test/0/qvga@24";
const FRAMES: u32 = 24;

fn temp(name: &str) -> PathBuf {
    std::env::temp_dir().join(format!("ivslam-mcu-replay-{}-{name}", std::process::id()))
}

fn packed(name: &str) -> PathBuf {
    let seq = dataset::open(SPEC).unwrap();
    let path = temp(name);
    let p = pack::pack(seq.as_ref(), None, &path, false).unwrap();
    assert_eq!(p.header.frames, FRAMES);
    assert_eq!((p.header.width, p.header.height), (320, 240));
    assert_eq!(std::fs::metadata(&path).unwrap().len(), p.bytes);
    path
}

/// The x86-64 replay of a container: its text and the result.
fn native(bytes: Vec<u8>) -> (String, Result<replay::Summary, ReplayError<()>>) {
    ivslam_host::stack::with_core_stack(move || {
        let mut tracker = Box::new(qvga::Tracker::empty(
            ivslam_core::camera::StereoCamera::PLACEHOLDER,
        ));
        let mut ws = Box::new(qvga::TrackerWorkspace::new());
        let mut out = String::new();
        let len = bytes.len() as u64;
        let r = replay::replay(&mut bytes.as_slice(), len, &mut tracker, &mut ws, &mut out);
        (out, r)
    })
}

/// The lines both targets must print identically.
fn replay_lines(report: &str) -> String {
    report
        .lines()
        .filter(|l| {
            l.starts_with("seq = ")
                || l.starts_with("frame ")
                || l.starts_with("digest.")
                || l.starts_with("replay.")
        })
        .map(|l| format!("{l}\n"))
        .collect()
}

fn firmware() -> Option<PathBuf> {
    require_tool("qemu-system-arm", "Debian: apt-get install qemu-system-arm")
        .then(|| build_firmware_bin("replay"))
}

#[test]
fn cortex_m7_replay_matches_x86_and_fits_1_mib() {
    let Some(elf) = firmware() else { return };
    let path = packed("clean.ivseq");
    let (x86, r) = native(std::fs::read(&path).unwrap());
    let s = r.unwrap_or_else(|e| panic!("x86 replay failed: {e}\n{x86}"));
    println!("x86-64:\n{x86}");

    // Every frame tracked on the clean sequence: the first initialises, the rest track.
    assert_eq!(
        (s.frames, s.posed, s.failures),
        (FRAMES, FRAMES, 0),
        "{x86}"
    );
    let frame_lines: Vec<&str> = x86.lines().filter(|l| l.starts_with("frame ")).collect();
    assert_eq!(frame_lines.len(), FRAMES as usize);
    assert!(
        frame_lines[0].contains(" status=init "),
        "{}",
        frame_lines[0]
    );
    for l in &frame_lines[1..] {
        assert!(l.contains(" status=ok ") && l.contains(" failure=0"), "{l}");
    }

    // The same trajectory as `ivslam replay` (pyramids from image buffers, not in place).
    let seq = dataset::open(SPEC).unwrap();
    let out = temp("host-replay");
    let host = ivslam_host::replay::replay(
        seq.as_ref(),
        Some("qvga"),
        &Options {
            out: out.clone(),
            records: false,
            progress: false,
            max_frames: None,
            rpe_delta: None,
        },
    )
    .unwrap();
    let _ = std::fs::remove_dir_all(&out);
    assert_eq!(
        host.trajectory_digest,
        format!("{:#018x}", s.trajectory_digest),
        "packed replay and `ivslam replay` disagree"
    );

    let (ok, stdout, stderr) = run_firmware(&elf, &path);
    let _ = std::fs::remove_file(&path);
    println!("Cortex-M7:\n{stdout}");
    assert!(ok, "firmware failed:\n{stdout}\n{stderr}");
    assert_eq!(report_value(&stdout, "status"), Some("ok"), "{stdout}");
    assert_eq!(
        replay_lines(&stdout),
        replay_lines(&x86),
        "Cortex-M7 and x86-64 disagree"
    );

    let ram = check_firmware_memory(&stdout);
    // The statics are the tracker and its workspace, no image or sequence buffer: at most
    // their x86-64 size (which is at least the Cortex-M7's: 8-byte usize) plus 1 KiB.
    let state =
        std::mem::size_of::<qvga::Tracker>() + std::mem::size_of::<qvga::TrackerWorkspace>();
    assert!(
        ram <= state + 1024,
        "static RAM {ram} exceeds the tracker state {state} + 1 KiB"
    );
}

/// Runs the firmware on `bytes` written to a file; returns (success, stdout).
fn run_on(elf: &Path, name: &str, bytes: &[u8]) -> (bool, String) {
    let p = temp(name);
    std::fs::write(&p, bytes).unwrap();
    let (ok, stdout, _) = run_firmware(elf, &p);
    let _ = std::fs::remove_file(&p);
    (ok, stdout)
}

fn assert_clean_failure(ok: bool, stdout: &str, expect: &str) {
    assert!(!ok, "firmware accepted a bad container:\n{stdout}");
    assert_eq!(report_value(stdout, "status"), Some("failed"), "{stdout}");
    assert!(stdout.contains(expect), "expected '{expect}' in:\n{stdout}");
    assert!(
        !stdout.contains("HardFault") && !stdout.contains("panic"),
        "{stdout}"
    );
}

#[test]
fn cortex_m7_rejects_bad_containers_cleanly() {
    let Some(elf) = firmware() else { return };
    // A 3-frame container keeps this quick.
    let seq = dataset::open("synth:clean/test/0/qvga@3").unwrap();
    let path = temp("small.ivseq");
    pack::pack(seq.as_ref(), None, &path, false).unwrap();
    let good = std::fs::read(&path).unwrap();
    let _ = std::fs::remove_file(&path);
    let n = good.len();

    // Truncated in the last frame: rejected before any frame runs, on both targets.
    let cut = &good[..n - 1000];
    let (ok, out) = run_on(&elf, "cut.ivseq", cut);
    assert_clean_failure(ok, &out, "error: container: file is");
    assert!(!out.contains("frame 0"), "{out}");
    assert!(matches!(
        native(cut.to_vec()).1,
        Err(ReplayError::Container(ContainerError::Length { .. }))
    ));

    // Shorter than a header.
    let (ok, out) = run_on(&elf, "tiny.ivseq", &good[..20]);
    assert_clean_failure(ok, &out, "shorter than the 48-byte header");

    // Not a container at all.
    let mut bad = good.clone();
    bad[..8].copy_from_slice(b"P5\n320 2");
    let (ok, out) = run_on(&elf, "magic.ivseq", &bad);
    assert_clean_failure(ok, &out, "bad magic");

    // A NaN baseline.
    let mut bad = good.clone();
    bad[40..44].copy_from_slice(&f32::NAN.to_bits().to_le_bytes());
    let (ok, out) = run_on(&elf, "nan.ivseq", &bad);
    assert_clean_failure(ok, &out, "non-finite");

    // Frame 2's timestamp goes back to frame 0's: the error names the frame, after frames 0
    // and 1 were replayed.
    let mut bad = good.clone();
    let rec = 8 + 2 * 320 * 240;
    let t0: [u8; 8] = bad[48..56].try_into().unwrap();
    bad[48 + 2 * rec..56 + 2 * rec].copy_from_slice(&t0);
    let (ok, out) = run_on(&elf, "time.ivseq", &bad);
    assert_clean_failure(ok, &out, "error: frame 2: timestamp");
    assert!(out.contains("frame 1 t_ns="), "{out}");

    // A valid container of images larger than the preset (one 640×480 frame).
    let mut big = replay::Header {
        width: 640,
        height: 480,
        frames: 1,
        camera: ivslam_core::camera::StereoCamera::new(400.0, 400.0, 320.0, 240.0, 0.1).unwrap(),
    }
    .encode()
    .to_vec();
    big.resize(48 + 8 + 2 * 640 * 480, 0);
    let (ok, out) = run_on(&elf, "big.ivseq", &big);
    assert_clean_failure(ok, &out, "larger than the preset");

    // A missing file.
    let (ok, out, _) = run_firmware(&elf, &temp("does-not-exist.ivseq"));
    assert_clean_failure(ok, &out, "cannot open input file");
}
