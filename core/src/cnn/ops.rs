//! The int8 operators, each with its portable reference kernel.
//!
//! Tensors are row-major `height × width × channels` (channels innermost), one `i8` per value;
//! the network input is the `u8` image itself (zero point 0, scale 1/255). A value `q` of a tensor
//! with scale `s` and zero point `z` stands for the real `s · (q − z)`. Weights are per-output-
//! channel symmetric int8 (zero point 0); a bias is `i32` at scale `s_in · s_w[c]`; accumulation is
//! `i32`; the result goes back to int8 through [`quant::to_i8`] (one rounding, half up),
//! with the fused activation (ReLU, ReLU6) as the clamp `[lo, hi]`.
//!
//! Every 3×3 operator pads by one pixel on each side with the input's zero point (a real 0),
//! ONNX `pads = [1, 1, 1, 1]`; with stride `s` the output is `⌈h/s⌉ × ⌈w/s⌉`.
//!
//! Weight layouts (chosen so the innermost loop walks contiguous bytes):
//! - conv 3×3: `[cout][ky][kx][cin]`;
//! - depthwise 3×3: `[ky][kx][c]`;
//! - pointwise: `[cout][cin]`.
//!
//! Each function here is the **reference**: plain loops, written to be obviously right. The
//! faster kernels in [`super::fast`] are tested bit-identical against these. Every kernel checks
//! its slice lengths against the shapes first and returns [`KernelError`] instead of panicking.

use super::quant::{self, Multiplier};

/// A tensor shape, `height × width × channels`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub struct Shape {
    /// Rows.
    pub h: usize,
    /// Columns.
    pub w: usize,
    /// Channels (innermost).
    pub c: usize,
}

impl Shape {
    /// A shape.
    pub const fn new(h: usize, w: usize, c: usize) -> Self {
        Self { h, w, c }
    }
    /// Number of values (`None` on overflow).
    pub fn len(&self) -> Option<usize> {
        self.h.checked_mul(self.w)?.checked_mul(self.c)
    }
    /// Whether any dimension is zero.
    pub fn is_empty(&self) -> bool {
        self.h == 0 || self.w == 0 || self.c == 0
    }
    /// The output shape of a padded 3×3 window at `stride` with `c` channels.
    pub const fn strided(&self, stride: usize, c: usize) -> Self {
        Self {
            h: self.h.div_ceil(stride),
            w: self.w.div_ceil(stride),
            c,
        }
    }
}

/// A kernel was called with slices that do not match its shapes.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct KernelError;

/// Bytes per output channel in a [`Channels`] table: bias `i32`, mantissa `i32`, shift `i8`.
pub const CHANNEL_RECORD_BYTES: usize = 9;

/// Per-output-channel bias and requantisation multipliers, borrowed from a model blob.
///
/// Records are [`CHANNEL_RECORD_BYTES`] long: `bias: i32 LE`, `mantissa: i32 LE`, `shift: i8`.
/// A table is only constructed through [`Channels::new`], which checks every multiplier.
#[derive(Clone, Copy, Debug)]
pub struct Channels<'a> {
    bytes: &'a [u8],
}

impl<'a> Channels<'a> {
    /// A checked table of exactly `count` records.
    pub fn new(bytes: &'a [u8], count: usize) -> Option<Self> {
        if bytes.len() != count.checked_mul(CHANNEL_RECORD_BYTES)? {
            return None;
        }
        let t = Self { bytes };
        for c in 0..count {
            let r = t.record(c);
            Multiplier::new(i32::from_le_bytes([r[4], r[5], r[6], r[7]]), r[8] as i8)?;
        }
        Some(t)
    }
    /// Number of channels.
    pub fn len(&self) -> usize {
        self.bytes.len() / CHANNEL_RECORD_BYTES
    }
    /// Whether the table is empty.
    pub fn is_empty(&self) -> bool {
        self.bytes.is_empty()
    }
    #[inline(always)]
    fn record(&self, c: usize) -> &'a [u8] {
        &self.bytes[c * CHANNEL_RECORD_BYTES..(c + 1) * CHANNEL_RECORD_BYTES]
    }
    /// Bias and multiplier of channel `c` (`c < len()`).
    #[inline(always)]
    pub fn get(&self, c: usize) -> (i32, Multiplier) {
        let r = self.record(c);
        (
            i32::from_le_bytes([r[0], r[1], r[2], r[3]]),
            // Checked in `new`.
            Multiplier {
                mantissa: i32::from_le_bytes([r[4], r[5], r[6], r[7]]),
                shift: r[8] as i8,
            },
        )
    }
}

/// Output quantisation of a layer: zero point and the fused-activation clamp.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct OutQuant {
    /// Zero point of the output.
    pub zero_point: i8,
    /// Lower clamp (the zero point for ReLU/ReLU6, −128 for none).
    pub lo: i8,
    /// Upper clamp (the quantised 6 for ReLU6, 127 otherwise).
    pub hi: i8,
}

/// Parameters of a weighted layer.
#[derive(Clone, Copy, Debug)]
pub struct Layer<'a> {
    /// Weights as int8 bytes, in the operator's layout.
    pub weights: &'a [u8],
    /// Per-output-channel bias and multiplier.
    pub channels: Channels<'a>,
    /// Zero point of the input.
    pub in_zp: i32,
    /// Output quantisation.
    pub out: OutQuant,
    /// Stride of a 3×3 window (1 or 2; 1 for pointwise).
    pub stride: usize,
}

/// Input value types: `i8` activations or the `u8` image.
pub trait Activation: Copy {
    /// The value as `i32`.
    fn v(self) -> i32;
}
impl Activation for i8 {
    #[inline(always)]
    fn v(self) -> i32 {
        i32::from(self)
    }
}
impl Activation for u8 {
    #[inline(always)]
    fn v(self) -> i32 {
        i32::from(self)
    }
}

#[inline(always)]
pub(crate) fn w8(b: u8) -> i32 {
    i32::from(b as i8)
}

fn check(cond: bool) -> Result<(), KernelError> {
    if cond {
        Ok(())
    } else {
        Err(KernelError)
    }
}

/// Checks the slices of a 3×3 operator; returns the output shape.
pub(crate) fn check_3x3<T>(
    src: &[T],
    row_stride: usize,
    src_shape: Shape,
    out: &[i8],
    cout: usize,
    weights: usize,
    layer: &Layer<'_>,
) -> Result<Shape, KernelError> {
    check(layer.stride == 1 || layer.stride == 2)?;
    let os = src_shape.strided(layer.stride, cout);
    check(!src_shape.is_empty() && cout > 0)?;
    let row = src_shape.w.checked_mul(src_shape.c).ok_or(KernelError)?;
    check(row_stride >= row)?;
    let need = (src_shape.h - 1)
        .checked_mul(row_stride)
        .and_then(|n| n.checked_add(row))
        .ok_or(KernelError)?;
    check(need <= src.len())?;
    check(os.len().is_some_and(|n| n <= out.len()))?;
    check(layer.weights.len() == weights && layer.channels.len() == cout)?;
    Ok(os)
}

/// Full 3×3 convolution, `src_shape.c → cout` channels, reference kernel.
///
/// `row_stride` is the distance between input rows in elements (`w · c` for a tensor, the
/// image's stride for the image).
pub fn conv3x3<T: Activation>(
    src: &[T],
    row_stride: usize,
    src_shape: Shape,
    out: &mut [i8],
    cout: usize,
    layer: &Layer<'_>,
) -> Result<Shape, KernelError> {
    let cin = src_shape.c;
    let wlen = cout.checked_mul(9 * cin).ok_or(KernelError)?;
    let os = check_3x3(src, row_stride, src_shape, out, cout, wlen, layer)?;
    let s = layer.stride;
    for oy in 0..os.h {
        for ox in 0..os.w {
            for co in 0..cout {
                let (bias, m) = layer.channels.get(co);
                let mut acc = bias;
                for ky in 0..3 {
                    for kx in 0..3 {
                        let iy = (oy * s + ky) as isize - 1;
                        let ix = (ox * s + kx) as isize - 1;
                        if iy < 0
                            || ix < 0
                            || iy >= src_shape.h as isize
                            || ix >= src_shape.w as isize
                        {
                            continue;
                        }
                        let base = iy as usize * row_stride + ix as usize * cin;
                        for ci in 0..cin {
                            let w = w8(layer.weights[((co * 3 + ky) * 3 + kx) * cin + ci]);
                            acc = acc.wrapping_add(w * (src[base + ci].v() - layer.in_zp));
                        }
                    }
                }
                out[(oy * os.w + ox) * cout + co] =
                    quant::to_i8(acc, m, layer.out.zero_point, layer.out.lo, layer.out.hi);
            }
        }
    }
    Ok(os)
}

/// Depthwise 3×3 convolution (one filter per channel), reference kernel.
pub fn depthwise3x3(
    src: &[i8],
    src_shape: Shape,
    out: &mut [i8],
    layer: &Layer<'_>,
) -> Result<Shape, KernelError> {
    let c = src_shape.c;
    let wlen = c.checked_mul(9).ok_or(KernelError)?;
    let os = check_3x3(src, src_shape.w * c, src_shape, out, c, wlen, layer)?;
    let s = layer.stride;
    for oy in 0..os.h {
        for ox in 0..os.w {
            for ch in 0..c {
                let (bias, m) = layer.channels.get(ch);
                let mut acc = bias;
                for ky in 0..3 {
                    for kx in 0..3 {
                        let iy = (oy * s + ky) as isize - 1;
                        let ix = (ox * s + kx) as isize - 1;
                        if iy < 0
                            || ix < 0
                            || iy >= src_shape.h as isize
                            || ix >= src_shape.w as isize
                        {
                            continue;
                        }
                        let x = src[(iy as usize * src_shape.w + ix as usize) * c + ch].v();
                        let w = w8(layer.weights[(ky * 3 + kx) * c + ch]);
                        acc = acc.wrapping_add(w * (x - layer.in_zp));
                    }
                }
                out[(oy * os.w + ox) * c + ch] =
                    quant::to_i8(acc, m, layer.out.zero_point, layer.out.lo, layer.out.hi);
            }
        }
    }
    Ok(os)
}

/// Validates a pointwise (1×1) convolution of `src_shape` (in `src_len` values) to `cout`
/// channels (into `out_len` values) against `layer`; returns the output shape. Shared by the
/// reference and the fast kernels so that all of them accept exactly the same calls.
pub(crate) fn check_pointwise(
    src_len: usize,
    src_shape: Shape,
    out_len: usize,
    cout: usize,
    layer: &Layer<'_>,
) -> Result<Shape, KernelError> {
    let os = Shape::new(src_shape.h, src_shape.w, cout);
    check(!src_shape.is_empty() && cout > 0 && layer.stride == 1)?;
    check(src_shape.len().is_some_and(|n| n <= src_len))?;
    check(os.len().is_some_and(|n| n <= out_len))?;
    check(
        Some(layer.weights.len()) == cout.checked_mul(src_shape.c) && layer.channels.len() == cout,
    )?;
    Ok(os)
}

/// Pointwise (1×1) convolution, `src_shape.c → cout`, reference kernel.
pub fn pointwise(
    src: &[i8],
    src_shape: Shape,
    out: &mut [i8],
    cout: usize,
    layer: &Layer<'_>,
) -> Result<Shape, KernelError> {
    let cin = src_shape.c;
    let os = check_pointwise(src.len(), src_shape, out.len(), cout, layer)?;
    for p in 0..src_shape.h * src_shape.w {
        for co in 0..cout {
            let (bias, m) = layer.channels.get(co);
            let mut acc = bias;
            for ci in 0..cin {
                let w = w8(layer.weights[co * cin + ci]);
                acc = acc.wrapping_add(w * (src[p * cin + ci].v() - layer.in_zp));
            }
            out[p * cout + co] =
                quant::to_i8(acc, m, layer.out.zero_point, layer.out.lo, layer.out.hi);
        }
    }
    Ok(os)
}

/// Quantisation of an elementwise addition `out = a + b` (the residual connection).
///
/// Both inputs are rescaled to the output by integer factors over one power of two, summed
/// exactly, and rounded once (half up, [`quant::shift_round`]):
/// `out = clamp(shift_round((a − z_a)·a_k + (b − z_b)·b_k, shift) + z_out, lo, hi)`, with
/// `a_k ≈ 2^shift · s_a / s_out` and `b_k ≈ 2^shift · s_b / s_out` (the exporter takes the largest
/// `shift` that keeps both in `i16`, so the larger factor carries 15 significant bits). The sum
/// is below `2 · 255 · 2¹⁵ < 2²⁴` in magnitude for any factors.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct AddQuant {
    /// Zero point of `a`.
    pub a_zp: i8,
    /// Zero point of `b`.
    pub b_zp: i8,
    /// Integer rescale of `a`.
    pub a_k: i16,
    /// Integer rescale of `b`.
    pub b_k: i16,
    /// Right shift of the sum, at most [`quant::MAX_ADD_SHIFT`].
    pub shift: u8,
    /// Output quantisation.
    pub out: OutQuant,
}

/// Elementwise `a + b` with rescaling, reference kernel (`a`, `b`, `out` of equal length).
pub fn add(a: &[i8], b: &[i8], out: &mut [i8], q: &AddQuant) -> Result<(), KernelError> {
    check(a.len() == b.len() && a.len() == out.len())?;
    for ((o, &x), &y) in out.iter_mut().zip(a).zip(b) {
        *o = add_one(x, y, q);
    }
    Ok(())
}

/// [`add`] writing over its first input: `a[i] = a[i] + b[i]` (the planner's in-place residual).
pub fn add_in_place(a: &mut [i8], b: &[i8], q: &AddQuant) -> Result<(), KernelError> {
    check(a.len() == b.len())?;
    for (x, &y) in a.iter_mut().zip(b) {
        *x = add_one(*x, y, q);
    }
    Ok(())
}

#[inline(always)]
pub(crate) fn add_one(x: i8, y: i8, q: &AddQuant) -> i8 {
    let acc = (i32::from(x) - i32::from(q.a_zp)) * i32::from(q.a_k)
        + (i32::from(y) - i32::from(q.b_zp)) * i32::from(q.b_k);
    let v = quant::shift_round(acc, q.shift) + i32::from(q.out.zero_point);
    v.clamp(i32::from(q.out.lo), i32::from(q.out.hi)) as i8
}

/// The output head: a 256-entry table from the int8 logit to the `u8` cost (the sigmoid,
/// tabulated by the exporter: `table[q + 128] = round(255 · σ(s · (q − z)))`).
pub fn lut(src: &[i8], table: &[u8; 256], out: &mut [u8]) -> Result<(), KernelError> {
    check(src.len() == out.len())?;
    for (o, &q) in out.iter_mut().zip(src) {
        *o = table[usize::from((q as u8) ^ 0x80)];
    }
    Ok(())
}
