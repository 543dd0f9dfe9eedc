//! The `.ivq` wire format written with `postcard` + `serde` (spec: `models/FORMAT.md`).
//!
//! These structs mirror the layout the core decodes by hand (`ivslam_core::cnn::format`); the
//! golden-bytes test below and the core's own pin both sides to the same bytes.

use serde::Serialize;

/// Magic and version (the core's constants).
pub use ivslam_core::cnn::format::{MAGIC, VERSION};

/// Output quantisation and activation clamp.
#[derive(Serialize, Clone, Copy, Debug, PartialEq, Eq)]
pub struct WireOut {
    /// Zero point.
    pub zero_point: i8,
    /// Lower clamp.
    pub lo: i8,
    /// Upper clamp.
    pub hi: i8,
}

/// A weighted layer.
#[derive(Serialize, Clone, Debug, PartialEq, Eq)]
pub struct WireConv {
    /// Input tensor id.
    pub input: u8,
    /// Stride.
    pub stride: u8,
    /// Output channels.
    pub cout: u16,
    /// Input zero point.
    pub in_zp: i8,
    /// Output quantisation.
    pub out: WireOut,
    /// int8 weights (as bytes) in the core's layout.
    pub weights: Vec<u8>,
    /// Per-channel records: bias i32 LE, mantissa i32 LE, shift i8.
    pub channels: Vec<u8>,
}

/// Residual addition.
#[derive(Serialize, Clone, Debug, PartialEq, Eq)]
pub struct WireAdd {
    /// Skip input.
    pub a: u8,
    /// Other input.
    pub b: u8,
    /// Zero point of a.
    pub a_zp: i8,
    /// Zero point of b.
    pub b_zp: i8,
    /// Integer rescale of a (`≈ 2^shift · s_a / s_out`; zigzag varint on the wire).
    pub a_k: i16,
    /// Integer rescale of b.
    pub b_k: i16,
    /// Right shift of the sum (≤ 30), rounded half up.
    pub shift: u8,
    /// Output quantisation.
    pub out: WireOut,
}

/// The costmap head.
#[derive(Serialize, Clone, Debug, PartialEq, Eq)]
pub struct WireSigmoid {
    /// Input tensor id.
    pub input: u8,
    /// 256 entries: cost byte of logit q at index q + 128.
    pub table: Vec<u8>,
}

/// One op; variant order is the wire tag.
#[derive(Serialize, Clone, Debug, PartialEq, Eq)]
pub enum WireOp {
    /// Tag 0.
    Conv3x3(WireConv),
    /// Tag 1.
    Depthwise3x3(WireConv),
    /// Tag 2.
    Pointwise(WireConv),
    /// Tag 3.
    Add(WireAdd),
    /// Tag 4.
    Sigmoid(WireSigmoid),
}

/// Everything before the checksum.
#[derive(Serialize, Clone, Debug, PartialEq, Eq)]
pub struct WireModel {
    /// `IVQM`.
    pub magic: [u8; 4],
    /// Format version.
    pub version: u16,
    /// Input height, px.
    pub height: u16,
    /// Input width, px.
    pub width: u16,
    /// Ops in execution order.
    pub ops: Vec<WireOp>,
}

impl WireModel {
    /// The blob: postcard bytes of the model, then the FNV-1a 64 checksum of them (LE).
    pub fn to_bytes(&self) -> anyhow::Result<Vec<u8>> {
        let mut b = postcard::to_allocvec(self)?;
        let c = ivslam_core::cnn::format::checksum(&b);
        b.extend_from_slice(&c.to_le_bytes());
        Ok(b)
    }
}

/// Packs a per-channel record.
pub fn channel_record(out: &mut Vec<u8>, bias: i32, m: ivslam_core::cnn::quant::Multiplier) {
    out.extend_from_slice(&bias.to_le_bytes());
    out.extend_from_slice(&m.mantissa.to_le_bytes());
    out.push(m.shift as u8);
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The same tiny model and bytes as the core's `cnn::tests::golden_bytes`.
    #[test]
    fn golden_bytes_match_the_core() {
        let mut ch = Vec::new();
        channel_record(
            &mut ch,
            -300,
            ivslam_core::cnn::quant::Multiplier::new(1 << 30, -7).unwrap(),
        );
        let m = WireModel {
            magic: MAGIC,
            version: VERSION,
            height: 4,
            width: 300,
            ops: vec![
                WireOp::Conv3x3(WireConv {
                    input: 0,
                    stride: 2,
                    cout: 1,
                    in_zp: 0,
                    out: WireOut {
                        zero_point: -5,
                        lo: -128,
                        hi: 127,
                    },
                    weights: vec![1, 2, 3, 4, 5, 6, 7, 8, 0xff],
                    channels: ch,
                }),
                WireOp::Sigmoid(WireSigmoid {
                    input: 1,
                    table: (0..=255u8).collect(),
                }),
            ],
        };
        let mut expect: Vec<u8> = vec![
            b'I', b'V', b'Q', b'M', 0x03, 0x04, 0xac, 0x02, 0x02, 0x00, 0x00, 0x02, 0x01, 0x00,
            0xfb, 0x80, 0x7f, 0x09, 1, 2, 3, 4, 5, 6, 7, 8, 0xff, 0x09, 0xd4, 0xfe, 0xff, 0xff,
            0x00, 0x00, 0x00, 0x40, 0xf9, 0x04, 0x01, 0x80, 0x02,
        ];
        expect.extend(0..=255u8);
        let c = ivslam_core::cnn::format::checksum(&expect);
        expect.extend_from_slice(&c.to_le_bytes());
        let bytes = m.to_bytes().unwrap();
        assert_eq!(bytes, expect);
        let parsed = ivslam_core::cnn::Model::parse(&bytes).unwrap();
        assert_eq!(parsed.ops().len(), 2);
    }
}
