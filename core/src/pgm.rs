//! A checked reader for binary PGM (`P5`, 8-bit) images, the interchange format of the firmware
//! and the cross-architecture tests.
//!
//! [`parse`] never panics on any bytes: it returns a view over the pixel data or says what is
//! wrong. Only `maxval ≤ 255` is supported (one byte per pixel); comments (`#` to end of line)
//! are allowed in the header.

use crate::image::{ImageError, ImageView};

/// Why bytes are not a usable PGM image.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum PgmError {
    /// The file does not start with `P5`.
    BadMagic,
    /// The header ends early or a number in it is malformed.
    BadHeader,
    /// `maxval` is 0 or above 255 (16-bit PGM is not supported).
    UnsupportedMaxval(u32),
    /// Fewer pixel bytes than `width × height`.
    Truncated {
        /// Bytes needed.
        needed: usize,
        /// Bytes present.
        got: usize,
    },
    /// The size is not a valid image.
    Image(ImageError),
}

impl core::fmt::Display for PgmError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            Self::BadMagic => write!(f, "not a binary PGM (P5) file"),
            Self::BadHeader => write!(f, "malformed PGM header"),
            Self::UnsupportedMaxval(m) => write!(f, "PGM maxval {m} unsupported (need 1..=255)"),
            Self::Truncated { needed, got } => {
                write!(f, "PGM pixel data truncated: {got} of {needed} bytes")
            }
            Self::Image(e) => write!(f, "PGM size: {e}"),
        }
    }
}

impl core::error::Error for PgmError {}

struct Cursor<'a> {
    b: &'a [u8],
    i: usize,
}

impl Cursor<'_> {
    fn skip_space_and_comments(&mut self) {
        while let Some(&c) = self.b.get(self.i) {
            if c == b'#' {
                while let Some(&c) = self.b.get(self.i) {
                    self.i += 1;
                    if c == b'\n' {
                        break;
                    }
                }
            } else if c.is_ascii_whitespace() {
                self.i += 1;
            } else {
                break;
            }
        }
    }

    fn number(&mut self) -> Result<u32, PgmError> {
        self.skip_space_and_comments();
        let start = self.i;
        let mut v: u32 = 0;
        while let Some(&c) = self.b.get(self.i) {
            if !c.is_ascii_digit() {
                break;
            }
            v = v
                .checked_mul(10)
                .and_then(|v| v.checked_add(u32::from(c - b'0')))
                .ok_or(PgmError::BadHeader)?;
            self.i += 1;
        }
        if self.i == start {
            return Err(PgmError::BadHeader);
        }
        Ok(v)
    }
}

/// Parses a `P5` PGM and returns a view of its pixels.
pub fn parse(bytes: &[u8]) -> Result<ImageView<'_>, PgmError> {
    if bytes.len() < 2 || &bytes[..2] != b"P5" {
        return Err(PgmError::BadMagic);
    }
    let mut c = Cursor { b: bytes, i: 2 };
    let w = c.number()? as usize;
    let h = c.number()? as usize;
    let maxval = c.number()?;
    if maxval == 0 || maxval > 255 {
        return Err(PgmError::UnsupportedMaxval(maxval));
    }
    // Exactly one whitespace byte separates the header from the pixels.
    match bytes.get(c.i) {
        Some(b) if b.is_ascii_whitespace() => c.i += 1,
        _ => return Err(PgmError::BadHeader),
    }
    let needed = w
        .checked_mul(h)
        .ok_or(PgmError::Image(ImageError::TooLarge {
            width: w,
            height: h,
            capacity: usize::MAX,
        }))?;
    let pixels = &bytes[c.i..];
    if pixels.len() < needed {
        return Err(PgmError::Truncated {
            needed,
            got: pixels.len(),
        });
    }
    ImageView::packed(&pixels[..needed], w, h).map_err(PgmError::Image)
}

/// Writes the PGM header for a `width × height` 8-bit image into `out`; returns its length,
/// or `None` if `out` is too small. Pixels follow the header, rows packed.
pub fn write_header(out: &mut [u8], width: usize, height: usize) -> Option<usize> {
    use core::fmt::Write;
    struct Buf<'a> {
        b: &'a mut [u8],
        n: usize,
    }
    impl Write for Buf<'_> {
        fn write_str(&mut self, s: &str) -> core::fmt::Result {
            let end = self.n.checked_add(s.len()).ok_or(core::fmt::Error)?;
            let dst = self.b.get_mut(self.n..end).ok_or(core::fmt::Error)?;
            dst.copy_from_slice(s.as_bytes());
            self.n = end;
            Ok(())
        }
    }
    let mut buf = Buf { b: out, n: 0 };
    write!(buf, "P5\n{width} {height}\n255\n").ok()?;
    Some(buf.n)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_with_comments() {
        let mut f = std::vec::Vec::from(&b"P5\n# made by hand\n3 2\n255\n"[..]);
        f.extend_from_slice(&[1, 2, 3, 4, 5, 6]);
        let v = parse(&f).unwrap();
        assert_eq!((v.width(), v.height(), v.get(2, 1)), (3, 2, 6));
    }

    #[test]
    fn rejects_bad_files() {
        assert_eq!(parse(b"").unwrap_err(), PgmError::BadMagic);
        assert_eq!(parse(b"P6\n1 1\n255\n\0").unwrap_err(), PgmError::BadMagic);
        assert_eq!(parse(b"P5\n1").unwrap_err(), PgmError::BadHeader);
        assert_eq!(
            parse(b"P5 99999999999 1 255\n").unwrap_err(),
            PgmError::BadHeader
        );
        assert_eq!(
            parse(b"P5 1 1 65535\n\0\0").unwrap_err(),
            PgmError::UnsupportedMaxval(65535)
        );
        assert_eq!(
            parse(b"P5 4 4 255\n\0\0\0").unwrap_err(),
            PgmError::Truncated { needed: 16, got: 3 }
        );
        assert!(matches!(
            parse(b"P5 0 4 255\n"),
            Err(PgmError::Image(ImageError::Empty))
        ));
    }

    #[test]
    fn header_round_trip() {
        let mut buf = [0u8; 64];
        let n = write_header(&mut buf, 320, 240).unwrap();
        let mut f = std::vec::Vec::from(&buf[..n]);
        f.resize(n + 320 * 240, 9);
        assert_eq!(parse(&f).unwrap().width(), 320);
        assert!(write_header(&mut [0u8; 4], 320, 240).is_none());
    }

    #[test]
    fn never_panics_on_prefixes() {
        let mut f = std::vec::Vec::from(&b"P5\n# c\n5 3\n255\n"[..]);
        f.extend_from_slice(&[7; 15]);
        for n in 0..f.len() {
            assert!(parse(&f[..n]).is_err());
        }
    }
}
