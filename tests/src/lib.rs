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
