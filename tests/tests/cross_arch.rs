//! Determinism across architectures (DESIGN.md §5): the core's reference workloads give the
//! same digests on x86-64 (this process), on the Cortex-M7 firmware under QEMU `mps2-an500`,
//! and on AArch64 under qemu-user. Golden files pin the digests, the firmware's whole
//! semihosting output and its section sizes (`.text` within 0.5 %: it depends on the checkout's
//! path, see `TEXT_SLACK_PER_KIB`); rerun with `IVSLAM_BLESS=1` after an intended change.

use ivslam_tests::*;

#[test]
fn x86_digests_match_golden() {
    let report = native_report(&reference_image());
    check_golden("digests.txt", &digest_lines(&report));
}

#[test]
fn cortex_m7_matches_x86_and_fits_budget() {
    if !require_tool("qemu-system-arm", "Debian: apt-get install qemu-system-arm") {
        return;
    }
    let elf = build_firmware();
    let (ok, stdout, stderr) = run_firmware(&elf, &reference_image());
    assert!(ok, "firmware failed:\n{stdout}\n{stderr}");
    assert_eq!(report_value(&stdout, "status"), Some("ok"), "{stdout}");
    println!("Cortex-M7 firmware output:\n{stdout}");

    let native = native_report(&reference_image());
    assert_eq!(
        digest_lines(&stdout),
        digest_lines(&native),
        "Cortex-M7 and x86-64 disagree"
    );

    check_firmware_memory(&stdout);

    check_golden("firmware_stdout.txt", &stdout);
    check_sections_golden("firmware_sections.txt", &section_sizes(&elf));
}

#[test]
fn aarch64_matches_x86() {
    if !require_tool("qemu-aarch64", "Debian: apt-get install qemu-user")
        || !require_tool(
            "aarch64-linux-gnu-gcc",
            "Debian: apt-get install gcc-aarch64-linux-gnu",
        )
    {
        return;
    }
    let probe = build_aarch64_probe();
    let (ok, stdout, stderr) = run(std::process::Command::new("qemu-aarch64")
        .arg(&probe)
        .arg(reference_image()));
    assert!(ok, "aarch64 probe failed:\n{stdout}\n{stderr}");
    let native = native_report(&reference_image());
    assert!(!digest_lines(&native).is_empty());
    assert_eq!(
        digest_lines(&stdout),
        digest_lines(&native),
        "AArch64 and x86-64 disagree"
    );
}

#[test]
fn firmware_rejects_missing_and_truncated_input() {
    if !require_tool("qemu-system-arm", "Debian: apt-get install qemu-system-arm") {
        return;
    }
    let elf = build_firmware();
    let dir = std::env::temp_dir().join(format!("ivslam-fw-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();

    let (ok, stdout, _) = run_firmware(&elf, &dir.join("does-not-exist.pgm"));
    assert!(!ok, "missing input must fail");
    assert!(stdout.contains("cannot open input file"), "{stdout}");

    let full = std::fs::read(reference_image()).unwrap();
    let truncated = dir.join("truncated.pgm");
    std::fs::write(&truncated, &full[..full.len() / 2]).unwrap();
    let (ok, stdout, _) = run_firmware(&elf, &truncated);
    assert!(!ok, "truncated input must fail");
    assert!(stdout.contains("truncated"), "{stdout}");
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn firmware_exits_on_hardfault_and_stack_overflow() {
    if !require_tool("qemu-system-arm", "Debian: apt-get install qemu-system-arm") {
        return;
    }
    let elf = build_firmware();
    // A bus fault escalates to HardFault, whose handler reports and exits with failure.
    let (ok, stdout, _) = run_firmware(&elf, std::path::Path::new("@fault"));
    assert!(!ok);
    assert!(stdout.contains("HardFault"), "{stdout}");
    // The stack sits below the statics: running off its bottom faults (QEMU reports a lockup
    // and exits non-zero) instead of silently corrupting .bss, and never hangs.
    let t0 = std::time::Instant::now();
    let (ok, stdout, stderr) = run_firmware(&elf, std::path::Path::new("@overflow"));
    assert!(!ok, "stack overflow must not exit successfully:\n{stdout}");
    assert!(
        stdout.contains("HardFault") || stderr.contains("Lockup"),
        "stdout:\n{stdout}\nstderr:\n{stderr}"
    );
    assert!(t0.elapsed().as_secs() < 300, "QEMU took too long to stop");
}
