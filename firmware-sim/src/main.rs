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

use core::fmt::Write;
use core::ptr::addr_of_mut;
use cortex_m_rt::{entry, exception, ExceptionFrame};
use cortex_m_semihosting::{debug, hprintln, nr, syscall};
use ivslam_core::workload::{self, Workspace};

/// Largest input file accepted, bytes (a QVGA PGM is 76 815).
const INPUT_CAPACITY: usize = 96 * 1024;
/// Longest semihosting command line accepted, bytes.
const CMDLINE_CAPACITY: usize = 256;
/// The value cortex-m-rt paints the stack with at reset.
const STACK_PAINT: u32 = 0xcccc_cccc;

static mut WORKSPACE: Workspace = Workspace::new();
static mut INPUT: [u8; INPUT_CAPACITY] = [0; INPUT_CAPACITY];

extern "C" {
    static mut __sdata: u32;
    static mut __edata: u32;
    static mut __sbss: u32;
    static mut __ebss: u32;
    static mut __suninit: u32;
    static mut __euninit: u32;
    static mut _stack_start: u32;
    static mut _stack_end: u32;
}

/// Semihosting stdout as a `fmt::Write`.
struct Out;

impl Write for Out {
    fn write_str(&mut self, s: &str) -> core::fmt::Result {
        cortex_m_semihosting::hprint!("{}", s);
        Ok(())
    }
}

fn fail(msg: &str) -> ! {
    hprintln!("error: {}", msg);
    hprintln!("status = failed");
    debug::exit(debug::EXIT_FAILURE);
    #[allow(clippy::empty_loop)]
    loop {}
}

/// The second argument of the semihosting command line (the first is the program name).
fn input_path(buf: &mut [u8; CMDLINE_CAPACITY]) -> &[u8] {
    let mut block: [usize; 2] = [buf.as_mut_ptr() as usize, CMDLINE_CAPACITY - 1];
    // SAFETY: GET_CMDLINE writes at most block[1] bytes into buf and updates block[1].
    let r = unsafe { cortex_m_semihosting::syscall1(nr::GET_CMDLINE, block.as_mut_ptr() as usize) };
    if r != 0 {
        fail("semihosting GET_CMDLINE failed (run through run.sh)");
    }
    let line = &buf[..block[1].min(CMDLINE_CAPACITY - 1)];
    let mut parts = line.split(|&b| b == b' ').filter(|p| !p.is_empty());
    let _program = parts.next();
    match parts.next() {
        Some(p) => p,
        None => fail("no input file on the command line (usage: run.sh FIRMWARE INPUT.pgm)"),
    }
}

/// Reads the whole file at `path` into `buf`; returns its length.
fn read_file(path: &[u8], buf: &mut [u8]) -> usize {
    let mut name = [0u8; CMDLINE_CAPACITY];
    if path.len() >= name.len() {
        fail("input path too long");
    }
    name[..path.len()].copy_from_slice(path);
    // SAFETY: `name` is NUL-terminated and outlives the call; mode 1 = "rb".
    let fd =
        unsafe { syscall!(OPEN, name.as_ptr() as usize, nr::open::R_BINARY, path.len()) } as isize;
    if fd < 0 {
        hprintln!(
            "error: cannot open input file {}",
            core::str::from_utf8(path).unwrap_or("?")
        );
        fail("input file missing or unreadable");
    }
    // SAFETY: plain semihosting calls on the handle just opened.
    let len = unsafe { syscall!(FLEN, fd as usize) } as isize;
    if len < 0 {
        fail("cannot get the input file's length");
    }
    let len = len as usize;
    if len > buf.len() {
        hprintln!(
            "error: input is {} bytes, the firmware accepts at most {}",
            len,
            buf.len()
        );
        fail("input file too large");
    }
    // SAFETY: READ writes at most `len` bytes into `buf`, which holds at least that many.
    let not_read = unsafe { syscall!(READ, fd as usize, buf.as_mut_ptr() as usize, len) };
    // SAFETY: closing the handle we own.
    unsafe { syscall!(CLOSE, fd as usize) };
    if not_read != 0 {
        fail("input file could not be read completely");
    }
    len
}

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

fn addr(p: *const u32) -> usize {
    p as usize
}

/// Bytes of painted stack that were overwritten since reset (the high-water mark).
fn peak_stack_bytes() -> usize {
    let (bottom, top) = (
        addr(addr_of_mut!(_stack_end)),
        addr(addr_of_mut!(_stack_start)),
    );
    let mut p = bottom;
    while p < top {
        // SAFETY: every word in [_stack_end, _stack_start) is RAM reserved for the stack.
        let w = unsafe { core::ptr::read_volatile(p as *const u32) };
        if w != STACK_PAINT {
            break;
        }
        p += 4;
    }
    top - p
}

fn static_ram_bytes() -> usize {
    let data = addr(addr_of_mut!(__edata)) - addr(addr_of_mut!(__sdata));
    let bss = addr(addr_of_mut!(__ebss)) - addr(addr_of_mut!(__sbss));
    let uninit = addr(addr_of_mut!(__euninit)) - addr(addr_of_mut!(__suninit));
    data + bss + uninit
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
    hprintln!("mem.static_ram_bytes = {}", static_ram_bytes());
    hprintln!(
        "mem.stack_reserve_bytes = {}",
        addr(addr_of_mut!(_stack_start)) - addr(addr_of_mut!(_stack_end))
    );
    hprintln!("mem.peak_stack_bytes = {}", peak_stack_bytes());
    hprintln!("status = ok");
    debug::exit(debug::EXIT_SUCCESS);
    #[allow(clippy::empty_loop)]
    loop {}
}

#[exception]
unsafe fn HardFault(frame: &ExceptionFrame) -> ! {
    hprintln!("error: HardFault at pc={:#010x}", frame.pc());
    hprintln!("status = failed");
    debug::exit(debug::EXIT_FAILURE);
    #[allow(clippy::empty_loop)]
    loop {}
}

#[panic_handler]
fn panic(info: &core::panic::PanicInfo) -> ! {
    hprintln!("error: panic: {}", info);
    hprintln!("status = failed");
    debug::exit(debug::EXIT_FAILURE);
    #[allow(clippy::empty_loop)]
    loop {}
}
