//! Running core work on a thread with a large stack.
//!
//! The core's state types hold their buffers inline (fixed capacity, `size_of` known at compile
//! time). A Kitti-preset state is several MiB, more than a default thread stack, and Rust does
//! not guarantee that `Box::new(T::new())` builds in place. The host therefore constructs and
//! runs core state on a thread whose stack is [`CORE_STACK_BYTES`].

/// Stack of the thread that runs core work, bytes (virtual: only touched pages cost memory).
pub const CORE_STACK_BYTES: usize = 512 * 1024 * 1024;

/// Runs `f` on a thread with a [`CORE_STACK_BYTES`] stack and returns its result.
///
/// A panic inside `f` is resumed on the caller's thread.
pub fn with_core_stack<R: Send + 'static>(f: impl FnOnce() -> R + Send + 'static) -> R {
    let handle = std::thread::Builder::new()
        .name("ivslam-core".into())
        .stack_size(CORE_STACK_BYTES)
        .spawn(f);
    match handle {
        Ok(h) => match h.join() {
            Ok(r) => r,
            Err(p) => std::panic::resume_unwind(p),
        },
        // Could not spawn (address space exhausted?): run in place rather than fail.
        Err(_) => unreachable_spawn_failure(),
    }
}

#[cold]
fn unreachable_spawn_failure() -> ! {
    eprintln!("error: could not spawn the core thread ({CORE_STACK_BYTES} bytes of stack)");
    std::process::exit(70)
}

/// A boxed value built on the large-stack thread (for core state too big for a normal stack).
pub fn boxed<T: Send + 'static>(make: impl FnOnce() -> T + Send + 'static) -> Box<T> {
    with_core_stack(move || Box::new(make()))
}
