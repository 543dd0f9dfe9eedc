//! `Model::parse`, the checked constructor of `.ivq` costmap models, on arbitrary bytes; and
//! every model it accepts run once with the reference and once with the fast kernels, which
//! must agree byte for byte.
//!
//! Input: a mode byte, two geometry bytes, then the blob. Mode bit 1 writes the geometry bytes
//! (each taken mod 128, at least 1) over the blob's input height and width. Those are one-byte
//! varints in every seed, so the fuzzer walks image sizes, kernel tails and borders in one
//! step. Mode bit 0 then rewrites the magic, version and trailing FNV-1a checksum to be valid,
//! so the input reaches the op parser, the shape checks and the arena planner. With bit 0
//! clear, the magic, version and checksum checks are fuzzed too.
#![no_main]

use ivslam_core::cnn::{format, Config, Kernels, Model};
use ivslam_core::image::ImageView;
use libfuzzer_sys::fuzz_target;

/// Largest input image the target runs (pixels): keeps one run well under a millisecond.
const MAX_RUN_PIXELS: usize = 64 * 64;
/// Largest arena the target allocates for a run.
const MAX_RUN_ARENA: usize = 1 << 20;

fuzz_target!(|data: &[u8]| {
    let [mode, gh, gw, rest @ ..] = data else {
        return;
    };
    let mut blob = rest.to_vec();
    if mode & 2 != 0 && blob.len() > 6 {
        // Header: magic (4), version (varint, 1), height and width (varints).
        blob[5] = (gh & 0x7f).max(1);
        blob[6] = (gw & 0x7f).max(1);
    }
    if mode & 1 != 0 {
        seal(&mut blob);
    }
    let Ok(m) = Model::parse(&blob) else {
        return;
    };
    let (w, h) = (usize::from(m.width()), usize::from(m.height()));
    if w * h > MAX_RUN_PIXELS || m.arena_bytes() > MAX_RUN_ARENA {
        return;
    }
    let Some(n) = m.output_shape().len() else {
        return;
    };
    let px: Vec<u8> = (0..w * h).map(|i| (i * 37 + i / w * 11) as u8).collect();
    let Ok(img) = ImageView::packed(&px, w, h) else {
        return;
    };
    let mut arena = vec![0i8; m.arena_bytes()];
    let mut outs = [vec![0u8; n], vec![0u8; n]];
    for (out, kernels) in outs.iter_mut().zip([Kernels::Reference, Kernels::Fast]) {
        m.run_into(&img, &mut arena, out, &Config { kernels })
            .expect("a model that parses runs on an image of its own size");
    }
    assert_eq!(outs[0], outs[1], "fast kernels differ from the reference");
});

/// Writes a valid magic, version and checksum over `blob` (when it is long enough to hold them).
fn seal(blob: &mut [u8]) {
    let n = blob.len();
    if n < format::MAGIC.len() + 1 + format::CHECKSUM_BYTES {
        return;
    }
    blob[..4].copy_from_slice(&format::MAGIC);
    // postcard writes the `u16` version as a varint: one byte below 128.
    const { assert!(format::VERSION < 128) };
    blob[4] = format::VERSION as u8;
    let body = n - format::CHECKSUM_BYTES;
    let c = format::checksum(&blob[..body]);
    blob[body..].copy_from_slice(&c.to_le_bytes());
}
