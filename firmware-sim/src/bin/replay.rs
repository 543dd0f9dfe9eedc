//! The Qvga stereo tracker on a Cortex-M7 (QEMU `mps2-an500`), replaying a packed sequence read
//! frame by frame through semihosting.
//!
//! From the repository root (run.sh resolves the input relative to it):
//!
//! ```sh
//! cargo run --release -p ivslam-host -- pack --dataset synth:clean/test/0/qvga@24 --out seq.ivseq
//! (cd firmware-sim && cargo build --release)
//! firmware-sim/run.sh firmware-sim/target/thumbv7em-none-eabihf/release/replay seq.ivseq
//! ```
//!
//! The container format and the printed lines are `ivslam_core::tracking::replay`'s: one
//! `frame …` line per frame (status, digest of the pose bits, counts) and `digest.trajectory`,
//! exactly what x86-64 prints for the same file. Then the memory figures (`mem.*`, as the main
//! firmware) and, from SysTick calibrated against a loop of known instruction count (see
//! `count_costmap`), `mcu.replay_instructions_estimate`: meaningful only under QEMU's
//! instruction counting (`IVSLAM_QEMU_EXTRA="-icount shift=0"`).
//!
//! Memory: the tracker and its workspace (pyramids, ORB, stereo, window BA) are `static`s;
//! each frame's planes are read straight into level 0 of the pyramids, so there is no image
//! or sequence buffer. No costmap (the baseline): the CNN arena's part of ORB's region is
//! counted in the workspace but not used.
//! A bad, truncated or unreadable container is an `error:` line and a failure exit.

#![no_std]
#![no_main]

use core::ptr::addr_of_mut;
use cortex_m_rt::{entry, exception};
use cortex_m_semihosting::hprintln;
use ivslam_core::camera::StereoCamera;
use ivslam_core::preset::qvga;
use ivslam_core::tracking::replay;
use ivslam_firmware_sim::{
    clock, fail, input_path, print_memory, succeed, File, Out, CMDLINE_CAPACITY,
};

static mut TRACKER: qvga::Tracker = qvga::Tracker::empty(StereoCamera::PLACEHOLDER);
static mut WORKSPACE: qvga::TrackerWorkspace = qvga::TrackerWorkspace::new_const();

#[entry]
fn main() -> ! {
    // SAFETY: `main` runs once, single-threaded; the only references ever taken to these
    // statics.
    let (tracker, ws) = unsafe { (&mut *addr_of_mut!(TRACKER), &mut *addr_of_mut!(WORKSPACE)) };
    let mut cmdline = [0u8; CMDLINE_CAPACITY];
    let path = input_path(&mut cmdline);
    let mut file = File::open(path);
    let len = file.len();
    let clock = clock::Clock::start();
    let t0 = clock.ticks();
    let r = replay::replay(&mut file, len, tracker, ws, &mut Out);
    let t1 = clock.ticks();
    let summary = match r {
        Ok(s) => s,
        Err(e) => {
            hprintln!("error: {}", e);
            fail("replay failed");
        }
    };
    print_memory();
    if let Some(insns) = clock.instructions(t1.wrapping_sub(t0)) {
        hprintln!("mcu.replay_instructions_estimate = {}", insns);
        if summary.frames > 0 {
            hprintln!(
                "mcu.instructions_per_frame_estimate = {}",
                insns / u64::from(summary.frames)
            );
        }
    }
    succeed()
}

#[exception]
fn SysTick() {
    clock::on_systick();
}

ivslam_firmware_sim::fail_handlers!();
