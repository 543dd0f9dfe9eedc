//! `pgm::parse`, the firmware's and the cross-architecture tests' image reader, on arbitrary
//! bytes: it never panics, and an image it accepts survives a round trip through
//! `pgm::write_header` with the same size and pixels.
#![no_main]

use ivslam_core::pgm;
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let Ok(img) = pgm::parse(data) else {
        return;
    };
    let (w, h) = (img.width(), img.height());
    let mut file = vec![0u8; 64 + w * h];
    let n = pgm::write_header(&mut file, w, h).expect("a 64-byte buffer holds any PGM header");
    for y in 0..h {
        file[n + y * w..n + (y + 1) * w].copy_from_slice(img.row(y));
    }
    file.truncate(n + w * h);
    let back = pgm::parse(&file).expect("a written PGM parses");
    assert_eq!((back.width(), back.height()), (w, h));
    for y in 0..h {
        assert_eq!(back.row(y), img.row(y));
    }
});
