//! ivslam-core on a Cortex-M7 under QEMU (`mps2-an500`), fed through semihosting.
//!
//! The firmware reads the image named on its semihosting command line, runs the core's
//! reference workloads (`ivslam_core::workload::report`) on it, and prints, over semihosting
//! stdout, exactly the report lines the x86-64 and AArch64 builds print, followed by its memory
//! figures:
//!
//! ```text
//! input = 320x240
//! digest.pyramid = 0x…
//! …
//! mem.static_ram_bytes = …   (.data + .bss + .uninit)
//! mem.stack_reserve_bytes = 65536
//! mem.peak_stack_bytes = …   (measured: the painted stack's high-water mark)
//! status = ok
//! ```
//!
//! It exits through semihosting with success or failure, never hangs: a missing or truncated
//! input is a clear message and a failure exit, and a HardFault exits with failure too.
//! All core state lives in one `static` [`Workspace`] (the integrator owns the memory).

#![no_std]
#![no_main]

use core::ptr::addr_of_mut;
use cortex_m_rt::entry;
use cortex_m_semihosting::hprintln;
use ivslam_core::workload::{self, Workspace};
use ivslam_firmware_sim::{
    fail, input_path, print_memory, read_file, succeed, Out, CMDLINE_CAPACITY,
};

/// Largest input file accepted, bytes (a QVGA PGM is 76 815).
const INPUT_CAPACITY: usize = 96 * 1024;

static mut WORKSPACE: Workspace = Workspace::new();
static mut INPUT: [u8; INPUT_CAPACITY] = [0; INPUT_CAPACITY];

/// Deliberate faults, so tests can check that the firmware always exits (never hangs):
/// `@fault` reads unmapped memory (a bus fault escalated to HardFault); `@overflow` recurses
/// until the stack runs off the bottom of its region.
fn selftest(arg: &[u8]) {
    match arg {
        b"@fault" => {
            // SAFETY: deliberately invalid; the HardFault handler exits.
            let v = unsafe { core::ptr::read_volatile(0xF000_0000 as *const u32) };
            hprintln!("unreachable: read {}", v);
        }
        b"@overflow" => {
            hprintln!("recursed {}", recurse(0));
        }
        _ => {}
    }
}

#[inline(never)]
fn recurse(depth: u32) -> u32 {
    let pad = core::hint::black_box([depth; 64]);
    if depth == u32::MAX {
        return pad[0];
    }
    recurse(depth + 1).wrapping_add(core::hint::black_box(pad[1]))
}

#[entry]
fn main() -> ! {
    // SAFETY: `main` runs once, single-threaded, with no interrupts using these statics; these
    // are the only references ever taken to them.
    let (ws, input) = unsafe { (&mut *addr_of_mut!(WORKSPACE), &mut *addr_of_mut!(INPUT)) };
    let mut cmdline = [0u8; CMDLINE_CAPACITY];
    let path = input_path(&mut cmdline);
    selftest(path);
    let n = read_file(path, input);
    let mut out = Out;
    if let Err(e) = workload::report(&input[..n], ws, &mut out) {
        hprintln!("error: {}", e);
        fail("workload failed");
    }
    print_memory();
    succeed()
}

ivslam_firmware_sim::fail_handlers!();
