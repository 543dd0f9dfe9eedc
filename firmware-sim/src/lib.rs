//! What the firmware binaries share: semihosting I/O (command line, files, stdout, exit) and
//! the memory figures they report.
//!
//! Every failure prints `error: …` and `status = failed` and exits QEMU with a failure status
//! ([`fail`]): the firmware never hangs.

#![no_std]

use core::fmt::Write;
use core::ptr::addr_of_mut;
use cortex_m_semihosting::{debug, hprintln, nr, syscall};

/// Longest semihosting command line accepted, bytes.
pub const CMDLINE_CAPACITY: usize = 256;
/// The value cortex-m-rt paints the stack with at reset.
const STACK_PAINT: u32 = 0xcccc_cccc;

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
pub struct Out;

impl Write for Out {
    fn write_str(&mut self, s: &str) -> core::fmt::Result {
        cortex_m_semihosting::hprint!("{}", s);
        Ok(())
    }
}

/// Installs the HardFault and panic handlers every binary of this crate uses: print the cause and
/// exit QEMU with failure, so a fault or a panic never hangs the emulator. Invoke once per binary
/// (`ivslam_firmware_sim::fail_handlers!();`).
#[macro_export]
macro_rules! fail_handlers {
    () => {
        #[cortex_m_rt::exception]
        unsafe fn HardFault(frame: &cortex_m_rt::ExceptionFrame) -> ! {
            cortex_m_semihosting::hprintln!("error: HardFault at pc={:#010x}", frame.pc());
            $crate::fail("hardfault")
        }

        #[panic_handler]
        fn panic(info: &core::panic::PanicInfo) -> ! {
            cortex_m_semihosting::hprintln!("error: panic: {}", info);
            $crate::fail("panic")
        }
    };
}

/// Prints `error: msg` and `status = failed`, and exits with failure.
pub fn fail(msg: &str) -> ! {
    hprintln!("error: {}", msg);
    hprintln!("status = failed");
    debug::exit(debug::EXIT_FAILURE);
    #[allow(clippy::empty_loop)]
    loop {}
}

/// Prints `status = ok` and exits with success.
pub fn succeed() -> ! {
    hprintln!("status = ok");
    debug::exit(debug::EXIT_SUCCESS);
    #[allow(clippy::empty_loop)]
    loop {}
}

/// The second argument of the semihosting command line (the first is the program name).
pub fn input_path(buf: &mut [u8; CMDLINE_CAPACITY]) -> &[u8] {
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
        None => fail("no input file on the command line (usage: run.sh FIRMWARE INPUT)"),
    }
}

/// A host file opened read-only through semihosting.
pub struct File {
    fd: usize,
    len: u64,
}

impl File {
    /// Opens `path` ("rb"); fails (exits) with a message naming it when it cannot.
    pub fn open(path: &[u8]) -> File {
        let mut name = [0u8; CMDLINE_CAPACITY];
        if path.len() >= name.len() {
            fail("input path too long");
        }
        name[..path.len()].copy_from_slice(path);
        // SAFETY: `name` is NUL-terminated and outlives the call.
        let fd = unsafe { syscall!(OPEN, name.as_ptr() as usize, nr::open::R_BINARY, path.len()) }
            as isize;
        if fd < 0 {
            hprintln!(
                "error: cannot open input file {}",
                core::str::from_utf8(path).unwrap_or("?")
            );
            fail("input file missing or unreadable");
        }
        // SAFETY: a plain semihosting call on the handle just opened.
        let len = unsafe { syscall!(FLEN, fd as usize) } as isize;
        if len < 0 {
            fail("cannot get the input file's length");
        }
        File {
            fd: fd as usize,
            len: len as u64,
        }
    }

    /// Length, bytes.
    pub fn len(&self) -> u64 {
        self.len
    }

    /// Whether the file is empty.
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// Reads exactly `buf.len()` bytes at `offset`.
    pub fn read_exact_at(&mut self, offset: u64, buf: &mut [u8]) -> Result<(), ReadError> {
        let end = offset.checked_add(buf.len() as u64);
        if end.is_none_or(|e| e > self.len) {
            return Err(ReadError::PastEnd);
        }
        let pos = usize::try_from(offset).map_err(|_| ReadError::PastEnd)?;
        // SAFETY: SEEK on our handle; READ writes at most `buf.len()` bytes into `buf`.
        unsafe {
            if syscall!(SEEK, self.fd, pos) != 0 {
                return Err(ReadError::Seek);
            }
            if syscall!(READ, self.fd, buf.as_mut_ptr() as usize, buf.len()) != 0 {
                return Err(ReadError::Short);
            }
        }
        Ok(())
    }
}

impl Drop for File {
    fn drop(&mut self) {
        // SAFETY: closing the handle we own.
        unsafe { syscall!(CLOSE, self.fd) };
    }
}

/// Why a read failed.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ReadError {
    /// The range ends past the end of the file.
    PastEnd,
    /// Semihosting SEEK failed.
    Seek,
    /// Semihosting READ returned fewer bytes.
    Short,
}

impl ivslam_core::tracking::replay::ReadAt for File {
    type Error = ReadError;
    fn read_exact_at(&mut self, offset: u64, buf: &mut [u8]) -> Result<(), ReadError> {
        File::read_exact_at(self, offset, buf)
    }
}

/// Reads the whole file at `path` into `buf`; returns its length (fails when it does not fit).
pub fn read_file(path: &[u8], buf: &mut [u8]) -> usize {
    let mut f = File::open(path);
    let len = f.len() as usize;
    if f.len() > buf.len() as u64 {
        hprintln!(
            "error: input is {} bytes, the firmware accepts at most {}",
            f.len(),
            buf.len()
        );
        fail("input file too large");
    }
    if f.read_exact_at(0, &mut buf[..len]).is_err() {
        fail("input file could not be read completely");
    }
    len
}

fn addr(p: *const u32) -> usize {
    p as usize
}

/// Bytes of painted stack that were overwritten since reset (the high-water mark).
pub fn peak_stack_bytes() -> usize {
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

/// `.data + .bss + .uninit`, bytes.
pub fn static_ram_bytes() -> usize {
    let data = addr(addr_of_mut!(__edata)) - addr(addr_of_mut!(__sdata));
    let bss = addr(addr_of_mut!(__ebss)) - addr(addr_of_mut!(__sbss));
    let uninit = addr(addr_of_mut!(__euninit)) - addr(addr_of_mut!(__suninit));
    data + bss + uninit
}

/// The stack region's size, bytes.
pub fn stack_reserve_bytes() -> usize {
    addr(addr_of_mut!(_stack_start)) - addr(addr_of_mut!(_stack_end))
}

/// Prints the `mem.*` lines: static RAM, stack reserve, measured peak stack.
pub fn print_memory() {
    hprintln!("mem.static_ram_bytes = {}", static_ram_bytes());
    hprintln!("mem.stack_reserve_bytes = {}", stack_reserve_bytes());
    hprintln!("mem.peak_stack_bytes = {}", peak_stack_bytes());
}

/// Instruction counts from SysTick under QEMU's instruction counting (`-icount shift=0`: the
/// virtual clock advances 1 ns per guest instruction), calibrated against a loop of a known
/// instruction count so no clock frequency is assumed. Without `-icount` the figures are
/// meaningless (QEMU's clock is then host time).
pub mod clock {
    use core::sync::atomic::{AtomicU32, Ordering};
    use cortex_m::peripheral::syst::SystClkSource;
    use cortex_m::peripheral::SYST;

    /// Iterations of the calibration loop (2 instructions each, checked in the disassembly).
    pub const CAL_ITERS: u32 = 4_000_000;
    /// SysTick reload (24 bits).
    const RELOAD: u32 = 0x00ff_ffff;
    static WRAPS: AtomicU32 = AtomicU32::new(0);

    /// Call from the `SysTick` exception handler (counts wraps).
    pub fn on_systick() {
        WRAPS.fetch_add(1, Ordering::Relaxed);
    }

    /// Starts SysTick on the core clock with its interrupt, and zeroes the wrap count.
    pub fn start_systick(syst: &mut SYST) {
        syst.set_clock_source(SystClkSource::Core);
        syst.set_reload(RELOAD);
        syst.clear_current();
        syst.enable_interrupt();
        syst.enable_counter();
        // Let the counter load its reload value (it starts from the cleared 0), then count
        // wraps from zero.
        while SYST::get_current() == 0 {}
        WRAPS.store(0, Ordering::Relaxed);
    }

    /// SysTick ticks since [`start_systick`] (wraps included).
    pub fn ticks() -> u64 {
        loop {
            let w0 = WRAPS.load(Ordering::Relaxed);
            let cur = SYST::get_current();
            let w1 = WRAPS.load(Ordering::Relaxed);
            if w0 == w1 {
                return u64::from(w0) * u64::from(RELOAD + 1) + u64::from(RELOAD - cur);
            }
        }
    }

    /// `n` iterations of `subs r0, #1; bne` — two instructions per iteration.
    #[inline(never)]
    pub fn calibration_loop(n: u32) {
        // SAFETY: a register-only loop.
        unsafe {
            core::arch::asm!(
                "1:",
                "subs {0}, #1",
                "bne 1b",
                inout(reg) n => _,
                options(nomem, nostack)
            );
        }
    }

    /// A started, calibrated SysTick.
    pub struct Clock {
        cal_ticks: u64,
    }

    impl Clock {
        /// Takes the core peripherals, starts SysTick and calibrates it.
        pub fn start() -> Clock {
            let Some(mut p) = cortex_m::Peripherals::take() else {
                super::fail("core peripherals already taken");
            };
            start_systick(&mut p.SYST);
            let t0 = ticks();
            calibration_loop(CAL_ITERS);
            Clock {
                cal_ticks: ticks().wrapping_sub(t0),
            }
        }

        /// SysTick ticks so far.
        pub fn ticks(&self) -> u64 {
            ticks()
        }

        /// Instructions that `ticks` SysTick ticks stand for (`None` before calibration).
        pub fn instructions(&self, ticks: u64) -> Option<u64> {
            let n = u128::from(ticks) * 2 * u128::from(CAL_ITERS);
            n.checked_div(u128::from(self.cal_ticks))
                .and_then(|v| u64::try_from(v).ok())
        }
    }
}
