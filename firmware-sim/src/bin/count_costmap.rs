//! Counts one Qvga costmap inference on the Cortex-M7 (QEMU `mps2-an500`).
//!
//! Run under QEMU's instruction counting, where the virtual clock advances exactly
//! 2^shift ns per guest instruction:
//!
//! ```sh
//! cd firmware-sim && cargo build --release
//! IVSLAM_QEMU_EXTRA="-icount shift=0" ./run.sh target/thumbv7em-none-eabihf/release/count_costmap
//! ```
//!
//! The firmware builds the reference input in memory (the core's test pattern, seed 2020, which
//! is exactly `tests/data/pattern_qvga.pgm`), then brackets `workload::costmap` with SysTick
//! reads (core clock, 24-bit, wraps counted by the SysTick exception) and DWT CYCCNT reads. It
//! first calibrates SysTick against a loop of a known instruction count (`CAL_ITERS` iterations
//! of a 2-instruction `subs`/`bne` loop, checked in the disassembly), so the printed
//! instruction count does not rest on an assumed clock frequency. It prints the costmap digest
//! too, which must equal the x86-64 one (`digest.costmap` of the workload report).

#![no_std]
#![no_main]

use core::ptr::addr_of_mut;
use cortex_m::peripheral::DWT;
use cortex_m_rt::{entry, exception};
use cortex_m_semihosting::hprintln;
use ivslam_core::image::ImageView;
use ivslam_core::workload::{self, Workspace};
use ivslam_firmware_sim::clock::{self, calibration_loop, ticks, CAL_ITERS};
use ivslam_firmware_sim::{fail, succeed};

/// Seed of the reference input pattern (`tests/tests/reference_input.rs`).
const PATTERN_SEED: u64 = 2020;
const W: usize = 320;
const H: usize = 240;

static mut WORKSPACE: Workspace = Workspace::new();
static mut IMAGE: [u8; W * H] = [0; W * H];

#[exception]
fn SysTick() {
    clock::on_systick();
}

#[entry]
fn main() -> ! {
    // SAFETY: single-threaded; the only references ever taken to these statics.
    let (ws, px) = unsafe { (&mut *addr_of_mut!(WORKSPACE), &mut *addr_of_mut!(IMAGE)) };
    workload::test_pattern(px, W, H, PATTERN_SEED);
    let Ok(img) = ImageView::packed(px, W, H) else {
        fail("image view");
    };
    let Some(mut p) = cortex_m::Peripherals::take() else {
        fail("peripherals");
    };
    p.DCB.enable_trace();
    p.DWT.enable_cycle_counter();
    clock::start_systick(&mut p.SYST);

    let (t0, c0) = (ticks(), DWT::cycle_count());
    calibration_loop(CAL_ITERS);
    let (t1, c1) = (ticks(), DWT::cycle_count());
    let r = workload::costmap(&img, ws);
    let (t2, c2) = (ticks(), DWT::cycle_count());

    // Per-kernel counts on the stride-8 block's shapes (40×30 cells): where the time goes.
    let kernel_ticks = kernels(ws);

    let d = match r {
        Ok(Some(d)) => d,
        Ok(None) => fail("costmap skipped"),
        Err(_) => fail("costmap failed"),
    };
    let cal_ticks = t1.wrapping_sub(t0);
    let cm_ticks = t2.wrapping_sub(t1);
    hprintln!("digest.costmap = {:#018x}", d.digest);
    hprintln!("costmap.macs = {}", d.macs);
    hprintln!("calibration.instructions = {}", 2 * u64::from(CAL_ITERS));
    hprintln!("calibration.systick_ticks = {}", cal_ticks);
    hprintln!("costmap.systick_ticks = {}", cm_ticks);
    // instructions = ticks × (calibration instructions / calibration ticks)
    if let Some(insns) = (cm_ticks * 2 * u64::from(CAL_ITERS)).checked_div(cal_ticks) {
        hprintln!("costmap.instructions_estimate = {}", insns);
    }
    for (name, macs, t) in kernel_ticks {
        let insns = t * 2 * u64::from(CAL_ITERS) / cal_ticks.max(1);
        hprintln!(
            "kernel.{}: macs = {}, instructions_estimate = {}",
            name,
            macs,
            insns
        );
    }
    hprintln!("dwt.calibration_cycles = {}", c1.wrapping_sub(c0));
    hprintln!("dwt.costmap_cycles = {}", c2.wrapping_sub(c1));
    succeed()
}

/// Runs the fast pointwise (48→16, 16→48) and depthwise (48 ch) kernels once each on the
/// block's shapes with synthetic weights, in the workspace arena; returns (name, MACs, ticks).
fn kernels(ws: &mut Workspace) -> [(&'static str, u64, u64); 3] {
    use ivslam_core::cnn::fast;
    use ivslam_core::cnn::ops::{Channels, Layer, OutQuant, Shape};
    static WEIGHTS: [u8; 48 * 16] = [3; 48 * 16];
    static mut CHANNELS: [u8; 48 * 9] = [0; 48 * 9];
    // SAFETY: single-threaded, only reference.
    let ch = unsafe { &mut *addr_of_mut!(CHANNELS) };
    for c in ch.chunks_exact_mut(9) {
        c[4..8].copy_from_slice(&(1i32 << 30).to_le_bytes());
        c[8] = (-8i8) as u8;
    }
    let (a, b) = ws.orb_scratch.arena_mut().split_at_mut(1200 * 48);
    let out = OutQuant {
        zero_point: -3,
        lo: -128,
        hi: 127,
    };
    let layer = |w: &'static [u8], n: usize| Layer {
        weights: w,
        channels: Channels::new(&ch[..n * 9], n).unwrap_or_else(|| fail("channels")),
        in_zp: 5,
        out,
        stride: 1,
    };
    let t0 = ticks();
    let _ = fast::pointwise(a, Shape::new(30, 40, 48), b, 16, &layer(&WEIGHTS, 16));
    let t1 = ticks();
    let _ = fast::pointwise(b, Shape::new(30, 40, 16), a, 48, &layer(&WEIGHTS, 48));
    let t2 = ticks();
    let _ = fast::depthwise3x3(a, Shape::new(30, 40, 48), b, &layer(&WEIGHTS[..432], 48));
    let t3 = ticks();
    [
        ("pointwise_48_16", 1200 * 48 * 16, t1 - t0),
        ("pointwise_16_48", 1200 * 48 * 16, t2 - t1),
        ("depthwise_48", 1200 * 48 * 9, t3 - t2),
    ]
}

ivslam_firmware_sim::fail_handlers!();
