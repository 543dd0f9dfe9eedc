//! The model blob (`.ivq`): a postcard-encoded layout, parsed by hand without allocation.
//!
//! The wire format is specified in `models/FORMAT.md` (the host writes it with `postcard` +
//! `serde`; this reader decodes the same bytes with checked reads and borrows weights from the
//! blob). In short, in postcard's encoding (varint = unsigned LEB128, zigzag for signed ints
//! wider than a byte, `i8`/`u8` as one raw byte, a byte string as a varint length then the bytes,
//! an enum as a varint variant index then its fields):
//!
//! ```text
//! magic "IVQM" (4 raw bytes) · version: u16 · input_height: u16 · input_width: u16
//! · ops: varint count, then each Op · checksum: 8 raw bytes, FNV-1a 64 (LE) of all bytes before it
//! ```
//!
//! No `usize` is on the wire. [`Model::parse`](super::Model::parse) never panics, whatever the
//! bytes: a proptest fuzzes random and mutated blobs in `cargo test`, and the libFuzzer target
//! `fuzz/fuzz_targets/model_blob.rs` (`bash fuzz/run.sh SECONDS`) fuzzes it with coverage
//! guidance, running every model it accepts with both kernel sets.

use super::ops::{AddQuant, Channels, Layer, OutQuant};
use super::quant;
use super::Error;

/// First four bytes of every blob.
pub const MAGIC: [u8; 4] = *b"IVQM";
/// The format version this runtime reads: 3, requantisation rounding half up (2 rounded half
/// away from zero, 1 rounded the residual add three times; both are refused, so an old blob is
/// never run under the wrong rule).
pub const VERSION: u16 = 3;
/// Bytes of the trailing checksum.
pub const CHECKSUM_BYTES: usize = 8;
/// Entries of the sigmoid table.
pub const LUT_ENTRIES: usize = 256;

/// Variant indices of `Op` on the wire.
pub mod tag {
    /// Full 3×3 convolution.
    pub const CONV3X3: u32 = 0;
    /// Depthwise 3×3 convolution.
    pub const DEPTHWISE3X3: u32 = 1;
    /// Pointwise 1×1 convolution.
    pub const POINTWISE: u32 = 2;
    /// Residual addition.
    pub const ADD: u32 = 3;
    /// Sigmoid table to the `u8` costmap (the last op).
    pub const SIGMOID: u32 = 4;
}

/// One operator as decoded from the blob (shapes not yet checked).
#[derive(Clone, Copy, Debug)]
pub enum Op<'a> {
    /// Full 3×3 convolution reading tensor `input`.
    Conv3x3 {
        /// Input tensor id.
        input: u8,
        /// Output channels.
        cout: u16,
        /// Parameters.
        layer: Layer<'a>,
    },
    /// Depthwise 3×3 convolution.
    Depthwise3x3 {
        /// Input tensor id.
        input: u8,
        /// Parameters.
        layer: Layer<'a>,
    },
    /// Pointwise convolution.
    Pointwise {
        /// Input tensor id.
        input: u8,
        /// Output channels.
        cout: u16,
        /// Parameters.
        layer: Layer<'a>,
    },
    /// `a + b`.
    Add {
        /// First input tensor id (the skip connection).
        a: u8,
        /// Second input tensor id.
        b: u8,
        /// Quantisation.
        quant: AddQuant,
    },
    /// The costmap head.
    Sigmoid {
        /// Input tensor id (one channel).
        input: u8,
        /// `table[q + 128]` = cost byte of logit `q`.
        table: &'a [u8; LUT_ENTRIES],
    },
}

impl Op<'_> {
    /// Wire name of the op (for errors and reports).
    pub fn name(&self) -> &'static str {
        match self {
            Self::Conv3x3 { .. } => "conv3x3",
            Self::Depthwise3x3 { .. } => "depthwise3x3",
            Self::Pointwise { .. } => "pointwise",
            Self::Add { .. } => "add",
            Self::Sigmoid { .. } => "sigmoid",
        }
    }
}

/// A checked cursor over the blob.
pub(crate) struct Reader<'a> {
    bytes: &'a [u8],
    pos: usize,
}

impl<'a> Reader<'a> {
    pub(crate) fn new(bytes: &'a [u8]) -> Self {
        Self { bytes, pos: 0 }
    }
    pub(crate) fn position(&self) -> usize {
        self.pos
    }
    pub(crate) fn take(&mut self, n: usize) -> Result<&'a [u8], Error> {
        let end = self.pos.checked_add(n).ok_or(Error::Truncated)?;
        let s = self.bytes.get(self.pos..end).ok_or(Error::Truncated)?;
        self.pos = end;
        Ok(s)
    }
    pub(crate) fn u8(&mut self) -> Result<u8, Error> {
        Ok(self.take(1)?[0])
    }
    fn i8(&mut self) -> Result<i8, Error> {
        Ok(self.u8()? as i8)
    }
    /// Unsigned LEB128 of at most `max_bits` bits; rejects overlong or overflowing encodings.
    fn varint(&mut self, max_bits: u32) -> Result<u64, Error> {
        let mut v = 0u64;
        let mut shift = 0u32;
        loop {
            let b = self.u8()?;
            let low = u64::from(b & 0x7f);
            if shift >= max_bits || (shift > 0 && (low << shift) >> shift != low) {
                return Err(Error::Malformed("varint overflows its type"));
            }
            v |= low << shift;
            if b & 0x80 == 0 {
                if max_bits < 64 && v >> max_bits != 0 {
                    return Err(Error::Malformed("varint overflows its type"));
                }
                return Ok(v);
            }
            shift += 7;
        }
    }
    pub(crate) fn u16(&mut self) -> Result<u16, Error> {
        Ok(self.varint(16)? as u16)
    }
    pub(crate) fn u32(&mut self) -> Result<u32, Error> {
        Ok(self.varint(32)? as u32)
    }
    fn i16(&mut self) -> Result<i16, Error> {
        let z = self.u16()?;
        Ok(((z >> 1) as i16) ^ -((z & 1) as i16))
    }
    /// A byte string: varint length (< 2³²) then the bytes, borrowed.
    fn bytes(&mut self) -> Result<&'a [u8], Error> {
        let n = usize::try_from(self.u32()?).map_err(|_| Error::Truncated)?;
        self.take(n)
    }
    fn out_quant(&mut self) -> Result<OutQuant, Error> {
        let q = OutQuant {
            zero_point: self.i8()?,
            lo: self.i8()?,
            hi: self.i8()?,
        };
        if q.lo > q.hi {
            return Err(Error::Malformed("activation clamp lo > hi"));
        }
        Ok(q)
    }
    /// `input: u8 · stride: u8 · cout: u16 · in_zp: i8 · out: OutQuant · weights: bytes ·
    /// channels: bytes` (the channel table is checked once the shapes are known).
    fn conv(&mut self) -> Result<(u8, u16, RawLayer<'a>), Error> {
        let input = self.u8()?;
        let stride = self.u8()?;
        let cout = self.u16()?;
        let in_zp = self.i8()?;
        let out = self.out_quant()?;
        let weights = self.bytes()?;
        let channels = self.bytes()?;
        Ok((
            input,
            cout,
            RawLayer {
                stride,
                in_zp,
                out,
                weights,
                channels,
            },
        ))
    }
}

/// A layer before its channel table is checked against `cout`.
pub(crate) struct RawLayer<'a> {
    stride: u8,
    in_zp: i8,
    out: OutQuant,
    weights: &'a [u8],
    channels: &'a [u8],
}

impl<'a> RawLayer<'a> {
    fn layer(&self, cout: usize) -> Result<Layer<'a>, Error> {
        Ok(Layer {
            weights: self.weights,
            channels: Channels::new(self.channels, cout)
                .ok_or(Error::Malformed("channel table length or multiplier"))?,
            in_zp: i32::from(self.in_zp),
            out: self.out,
            stride: usize::from(self.stride),
        })
    }
}

/// FNV-1a 64 of `bytes` (the blob checksum).
pub fn checksum(bytes: &[u8]) -> u64 {
    let mut d = crate::digest::Digest::new();
    d.bytes(bytes);
    d.value()
}

/// The header fields and the byte range holding the ops.
pub(crate) struct Header {
    pub(crate) height: u16,
    pub(crate) width: u16,
    pub(crate) op_count: u32,
}

/// Checks magic, version and checksum; returns the header and a reader positioned at the first op
/// (bounded to exclude the checksum).
pub(crate) fn open(bytes: &[u8]) -> Result<(Header, Reader<'_>), Error> {
    if bytes.len() < MAGIC.len() || bytes[..MAGIC.len()] != MAGIC {
        return Err(Error::BadMagic);
    }
    let body_len = bytes
        .len()
        .checked_sub(CHECKSUM_BYTES)
        .ok_or(Error::Truncated)?;
    let body = &bytes[..body_len.max(MAGIC.len())];
    let mut r = Reader::new(body);
    r.take(MAGIC.len())?;
    let version = r.u16()?;
    if version != VERSION {
        return Err(Error::UnsupportedVersion(version));
    }
    let mut stored = [0u8; CHECKSUM_BYTES];
    stored.copy_from_slice(bytes.get(body_len..).ok_or(Error::Truncated)?);
    if u64::from_le_bytes(stored) != checksum(body) {
        return Err(Error::BadChecksum);
    }
    let height = r.u16()?;
    let width = r.u16()?;
    let op_count = r.u32()?;
    Ok((
        Header {
            height,
            width,
            op_count,
        },
        r,
    ))
}

/// Decodes the next op.
pub(crate) fn next_op<'a>(r: &mut Reader<'a>) -> Result<Op<'a>, Error> {
    let t = r.u32()?;
    Ok(match t {
        tag::CONV3X3 | tag::DEPTHWISE3X3 | tag::POINTWISE => {
            let (input, cout, raw) = r.conv()?;
            let n = usize::from(cout);
            let layer = raw.layer(n)?;
            match t {
                tag::CONV3X3 => Op::Conv3x3 { input, cout, layer },
                tag::DEPTHWISE3X3 => Op::Depthwise3x3 { input, layer },
                _ => Op::Pointwise { input, cout, layer },
            }
        }
        tag::ADD => {
            let a = r.u8()?;
            let b = r.u8()?;
            let a_zp = r.i8()?;
            let b_zp = r.i8()?;
            let a_k = r.i16()?;
            let b_k = r.i16()?;
            let shift = r.u8()?;
            if shift > quant::MAX_ADD_SHIFT {
                return Err(Error::Malformed("add shift above 30"));
            }
            let out = r.out_quant()?;
            Op::Add {
                a,
                b,
                quant: AddQuant {
                    a_zp,
                    b_zp,
                    a_k,
                    b_k,
                    shift,
                    out,
                },
            }
        }
        tag::SIGMOID => {
            let input = r.u8()?;
            let table = <&[u8; LUT_ENTRIES]>::try_from(r.bytes()?)
                .map_err(|_| Error::Malformed("sigmoid table is not 256 bytes"))?;
            Op::Sigmoid { input, table }
        }
        other => return Err(Error::UnknownOp(other)),
    })
}
