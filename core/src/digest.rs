//! The digest every golden and cross-architecture test compares: FNV-1a 64.
//!
//! Values are fed as canonical little-endian bit patterns. Floats are fed by their IEEE bits with
//! every NaN mapped to one quiet NaN (payloads differ between FPUs); `-0.0` keeps its sign (it is
//! deterministic). There is deliberately no method for `usize`: its width differs between the
//! 32-bit Cortex-M7 and 64-bit hosts, so callers convert to `u32`/`u64` explicitly.

/// FNV-1a 64 offset basis.
const FNV_OFFSET: u64 = 0xcbf2_9ce4_8422_2325;
/// FNV-1a 64 prime.
const FNV_PRIME: u64 = 0x0000_0100_0000_01b3;

/// A running FNV-1a 64 digest.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Digest {
    state: u64,
}

impl Default for Digest {
    fn default() -> Self {
        Self::new()
    }
}

impl Digest {
    /// An empty digest.
    pub const fn new() -> Self {
        Self { state: FNV_OFFSET }
    }

    /// Feeds raw bytes.
    pub fn bytes(&mut self, bytes: &[u8]) -> &mut Self {
        let mut s = self.state;
        for &b in bytes {
            s ^= u64::from(b);
            s = s.wrapping_mul(FNV_PRIME);
        }
        self.state = s;
        self
    }

    /// Feeds one byte.
    pub fn u8(&mut self, v: u8) -> &mut Self {
        self.bytes(&[v])
    }
    /// Feeds a `u16`, little-endian.
    pub fn u16(&mut self, v: u16) -> &mut Self {
        self.bytes(&v.to_le_bytes())
    }
    /// Feeds a `u32`, little-endian.
    pub fn u32(&mut self, v: u32) -> &mut Self {
        self.bytes(&v.to_le_bytes())
    }
    /// Feeds a `u64`, little-endian.
    pub fn u64(&mut self, v: u64) -> &mut Self {
        self.bytes(&v.to_le_bytes())
    }
    /// Feeds an `i32`, little-endian two's complement.
    pub fn i32(&mut self, v: i32) -> &mut Self {
        self.bytes(&v.to_le_bytes())
    }
    /// Feeds a bool as one byte.
    pub fn bool(&mut self, v: bool) -> &mut Self {
        self.u8(u8::from(v))
    }

    /// Feeds an `f32` by its bits, NaN canonicalised.
    pub fn f32(&mut self, v: f32) -> &mut Self {
        let bits = if v.is_nan() { 0x7fc0_0000 } else { v.to_bits() };
        self.u32(bits)
    }

    /// Feeds an `f64` by its bits, NaN canonicalised.
    pub fn f64(&mut self, v: f64) -> &mut Self {
        let bits = if v.is_nan() {
            0x7ff8_0000_0000_0000
        } else {
            v.to_bits()
        };
        self.u64(bits)
    }

    /// Feeds a slice of `f32`.
    pub fn f32s(&mut self, v: &[f32]) -> &mut Self {
        for &x in v {
            self.f32(x);
        }
        self
    }

    /// The digest value so far.
    pub const fn value(&self) -> u64 {
        self.state
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fnv1a_reference_vectors() {
        // Published FNV-1a 64 test vectors.
        assert_eq!(Digest::new().value(), 0xcbf29ce484222325);
        assert_eq!(Digest::new().bytes(b"a").value(), 0xaf63dc4c8601ec8c);
        assert_eq!(Digest::new().bytes(b"foobar").value(), 0x85944171f73967e8);
    }

    #[test]
    fn nan_is_canonical() {
        let a = f32::from_bits(0x7fc0_0001);
        let b = f32::from_bits(0xffc0_0000);
        assert_eq!(Digest::new().f32(a).value(), Digest::new().f32(b).value());
        assert_ne!(
            Digest::new().f32(0.0).value(),
            Digest::new().f32(-0.0).value()
        );
    }
}
