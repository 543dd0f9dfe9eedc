//! Shared helpers of the end-to-end tests: where data lives, golden files with an overwrite mode,
//! and how to build and run the firmware and the AArch64 probe under QEMU.

use std::path::{Path, PathBuf};
use std::process::Command;

/// The repository root.
pub fn repo_root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
}

/// Whether we run under CI (`CI=true`): missing tools or data are failures there, not skips.
pub fn under_ci() -> bool {
    std::env::var("CI")
        .map(|v| v == "true" || v == "1")
        .unwrap_or(false)
}

/// Third-party data: `$IVSLAM_DATA` or `../shared/data` beside the repository.
pub fn data_dir() -> PathBuf {
    match std::env::var_os("IVSLAM_DATA") {
        Some(p) => PathBuf::from(p),
        None => repo_root().join("../shared/data"),
    }
}

/// The dataset folder `name` under [`data_dir`], or `None` (with a clear message) when it is
/// absent. Under CI a missing dataset panics: the test fails instead of skipping.
pub fn dataset(name: &str) -> Option<PathBuf> {
    let p = data_dir().join(name);
    if p.is_dir() {
        return Some(p);
    }
    let msg = format!(
        "dataset '{name}' not found at {} (set IVSLAM_DATA to the folder holding it)",
        p.display()
    );
    if under_ci() {
        panic!("{msg}: required under CI");
    }
    eprintln!("SKIPPED: {msg}");
    None
}

/// Whether `tool` is on PATH; when it is not, says so (a failure under CI, a skip elsewhere).
pub fn require_tool(tool: &str, install_hint: &str) -> bool {
    let found = Command::new("sh")
        .arg("-c")
        .arg(format!("command -v {tool}"))
        .output()
        .map(|o| o.status.success())
        .unwrap_or(false);
    if !found {
        let msg = format!("'{tool}' is not installed ({install_hint})");
        if under_ci() {
            panic!("{msg}: required under CI");
        }
        eprintln!("SKIPPED: {msg}");
    }
    found
}

/// Whether golden files should be rewritten (`IVSLAM_BLESS=1`).
pub fn bless() -> bool {
    std::env::var("IVSLAM_BLESS")
        .map(|v| v == "1")
        .unwrap_or(false)
}

/// Compares `actual` with the golden file `tests/golden/<name>`; with `IVSLAM_BLESS=1` rewrites
/// it instead. Panics with a diff-friendly message on mismatch.
pub fn check_golden(name: &str, actual: &str) {
    let path = repo_root().join("tests/golden").join(name);
    if bless() {
        if let Some(parent) = path.parent() {
            std::fs::create_dir_all(parent).expect("create tests/golden");
        }
        std::fs::write(&path, actual).expect("write golden file");
        eprintln!("blessed {}", path.display());
        return;
    }
    let expected = std::fs::read_to_string(&path).unwrap_or_else(|e| {
        panic!(
            "golden file {} unreadable ({e}); run with IVSLAM_BLESS=1 to create it",
            path.display()
        )
    });
    assert_eq!(
        expected,
        actual,
        "output differs from {} (if the change is intended, rerun with IVSLAM_BLESS=1)",
        path.display()
    );
}

/// The reference input image of the cross-architecture tests.
pub fn reference_image() -> PathBuf {
    repo_root().join("tests/data/pattern_qvga.pgm")
}

/// Runs a command, returning (status success, stdout, stderr).
pub fn run(cmd: &mut Command) -> (bool, String, String) {
    let out = cmd
        .output()
        .unwrap_or_else(|e| panic!("cannot run {cmd:?}: {e}"));
    (
        out.status.success(),
        String::from_utf8_lossy(&out.stdout).into_owned(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

/// The x86-64 (native) report of the reference workloads on `image`.
pub fn native_report(image: &Path) -> String {
    let bytes = std::fs::read(image).unwrap_or_else(|e| panic!("read {}: {e}", image.display()));
    let mut ws = Box::new(ivslam_core::workload::Workspace::new());
    let mut out = String::new();
    ivslam_core::workload::report(&bytes, &mut ws, &mut out).expect("native workload");
    out
}

/// Only the `digest.*` and `input` lines of a report (what must agree between targets).
pub fn digest_lines(report: &str) -> String {
    report
        .lines()
        .filter(|l| l.starts_with("digest.") || l.starts_with("input ="))
        .map(|l| format!("{l}\n"))
        .collect()
}

/// The cargo binary driving this test run.
fn cargo() -> Command {
    Command::new(std::env::var_os("CARGO").unwrap_or_else(|| "cargo".into()))
}

/// Builds the Cortex-M7 firmware (release) and returns the ELF's path.
pub fn build_firmware() -> PathBuf {
    let dir = repo_root().join("firmware-sim");
    let (ok, _, err) = run(cargo()
        .current_dir(&dir)
        .args(["build", "--release", "--quiet", "--config"])
        .arg(firmware_remap_config()));
    assert!(ok, "firmware build failed:\n{err}");
    dir.join("target/thumbv7em-none-eabihf/release/ivslam-firmware-sim")
}

/// Builds the Cortex-M7 firmware (all its binaries) and returns the ELF of binary `bin`
/// (`firmware-sim/src/bin/<bin>.rs`).
pub fn build_firmware_bin(bin: &str) -> PathBuf {
    build_firmware().with_file_name(bin)
}

/// Cargo `--config` that strips machine paths from the firmware (panic locations name source
/// files): the repository root becomes `/ivslam` and `CARGO_HOME` becomes `/cargo`, so section
/// sizes do not depend on where the repository or the registry sits.
pub fn firmware_remap_config() -> String {
    let root = repo_root().canonicalize().unwrap_or_else(|_| repo_root());
    let cargo_home = std::env::var_os("CARGO_HOME")
        .map(PathBuf::from)
        .or_else(|| std::env::var_os("HOME").map(|h| PathBuf::from(h).join(".cargo")))
        .unwrap_or_default();
    format!(
        "target.thumbv7em-none-eabihf.rustflags=[\"--remap-path-prefix={}=/ivslam\", \"--remap-path-prefix={}=/cargo\"]",
        root.display(),
        cargo_home.display()
    )
}

/// Runs the firmware ELF in QEMU on `input` (through `firmware-sim/run.sh`):
/// (exit success, semihosting stdout, stderr).
pub fn run_firmware(elf: &Path, input: &Path) -> (bool, String, String) {
    run(Command::new(repo_root().join("firmware-sim/run.sh"))
        .env("IVSLAM_QEMU_TIMEOUT", "120")
        .arg(elf)
        .arg(input))
}

/// Builds the AArch64 probe (static, `aarch64-unknown-linux-gnu`) in its own target dir and
/// returns the binary's path.
pub fn build_aarch64_probe() -> PathBuf {
    let target_dir = repo_root().join("target/aarch64-probe");
    let (ok, _, err) = run(cargo()
        .current_dir(repo_root())
        .args([
            "build",
            "--release",
            "--quiet",
            "-p",
            "ivslam-aarch64-probe",
            "--target",
            "aarch64-unknown-linux-gnu",
            "--target-dir",
        ])
        .arg(&target_dir));
    assert!(ok, "aarch64 probe build failed:\n{err}");
    target_dir.join("aarch64-unknown-linux-gnu/release/ivslam-aarch64-probe")
}

/// Value of the `key = value` line `key` in a report.
pub fn report_value<'a>(report: &'a str, key: &str) -> Option<&'a str> {
    report.lines().find_map(|l| {
        let (k, v) = l.split_once(" = ")?;
        (k == key).then_some(v)
    })
}

/// The memory figures a firmware run prints, checked against the Qvga board budget: static RAM
/// plus the stack reserve within 1 MiB, the reserve the preset's, the painted peak stack inside
/// it. Returns the static RAM in bytes; panics (the test fails) naming the figure otherwise.
pub fn check_firmware_memory(stdout: &str) -> usize {
    const ONE_MIB: usize = 1024 * 1024;
    let num = |k: &str| -> usize {
        report_value(stdout, k)
            .and_then(|v| v.parse().ok())
            .unwrap_or_else(|| panic!("firmware printed no {k}:\n{stdout}"))
    };
    let (ram, reserve, peak) = (
        num("mem.static_ram_bytes"),
        num("mem.stack_reserve_bytes"),
        num("mem.peak_stack_bytes"),
    );
    assert_eq!(reserve, ivslam_core::preset::qvga::STACK_RESERVE_BYTES);
    assert!(
        ram + reserve <= ONE_MIB,
        "static RAM {ram} + stack reserve {reserve} exceeds 1 MiB"
    );
    assert!(
        peak > 0 && peak < reserve,
        "peak stack {peak} not within the {reserve}-byte reserve"
    );
    ram
}

/// Most `.text` of the firmware may differ from its golden size, in bytes per KiB (0.5 %).
///
/// Cargo hashes the absolute path of `core/` (outside `firmware-sim`'s workspace) into the core
/// crate's metadata, and fat LTO's code layout depends on that hash: the same sources built at
/// different paths were measured 120 bytes apart (of 232 KB). Every other section, the
/// firmware's output and its peak stack are path-independent and compared exactly.
pub const TEXT_SLACK_PER_KIB: u64 = 5;

/// [`check_golden`] for [`section_sizes`] output: equal, except `.text` within
/// [`TEXT_SLACK_PER_KIB`] of the golden size.
pub fn check_sections_golden(name: &str, actual: &str) {
    let path = repo_root().join("tests/golden").join(name);
    let expected = if bless() {
        None
    } else {
        std::fs::read_to_string(&path).ok()
    };
    let Some(expected) = expected else {
        return check_golden(name, actual);
    };
    let parse = |t: &str| -> Vec<(String, u64)> {
        t.lines()
            .filter_map(|l| l.split_once(" = "))
            .map(|(k, v)| (k.to_string(), v.trim().parse().unwrap_or(u64::MAX)))
            .collect()
    };
    let (e, a) = (parse(&expected), parse(actual));
    let names = |v: &[(String, u64)]| v.iter().map(|(k, _)| k.clone()).collect::<Vec<_>>();
    assert_eq!(
        names(&e),
        names(&a),
        "sections differ from {}",
        path.display()
    );
    for ((k, want), (_, got)) in e.iter().zip(&a) {
        let slack = if k == ".text" {
            want * TEXT_SLACK_PER_KIB / 1024
        } else {
            0
        };
        assert!(
            want.abs_diff(*got) <= slack,
            "{k} = {got} B, golden {want} B (allowed ±{slack}) in {} (if the change is intended, \
             rerun with IVSLAM_BLESS=1)",
            path.display()
        );
    }
}

/// Sizes of the ELF sections that matter for a board: `.text`, `.rodata`, `.data`, `.bss`,
/// `.uninit`, one `name = bytes` line each.
pub fn section_sizes(elf: &Path) -> String {
    use object::{Object, ObjectSection};
    let bytes = std::fs::read(elf).unwrap_or_else(|e| panic!("read {}: {e}", elf.display()));
    let file = object::File::parse(&*bytes).expect("parse firmware ELF");
    let mut out = String::new();
    for name in [
        ".vector_table",
        ".text",
        ".rodata",
        ".data",
        ".bss",
        ".uninit",
    ] {
        let size = file.section_by_name(name).map(|s| s.size()).unwrap_or(0);
        out += &format!("{name} = {size}\n");
    }
    out
}
