//! Faster kernels, bit-identical to the references in [`super::ops`].
//!
//! Same arithmetic, reorganised for speed without `unsafe` or SIMD intrinsics: the input patch
//! (or pixel) is centred once (`x − z_in` into a small `i16` buffer on the stack, padding taps
//! are 0, which equals skipping them), and the innermost loop is a contiguous dot product over
//! input channels (conv, pointwise) or a contiguous pass over channels (depthwise) that compilers
//! vectorise. Accumulation wraps like the reference (`i32` modular sums are order-independent),
//! so results are bit-identical; the tests in `cnn::tests` check it on random tensors.
//!
//! Per-channel biases and multipliers are decoded once per op, and output channels are computed
//! four at a time (one pass over the centred input per block of four weight rows).
//!
//! The Cortex-M7 kernels:
//! - **Pointwise**: the weights of two output channels share one word, `w₀ + w₁·2²²`, so one
//!   `i32 × i32 → i64` multiply-accumulate (`smlal`) per input forms both channels' products in
//!   two fields of one sum, exact up to 64 inputs. Wider layers pack weights and the centred
//!   pixel into `i16` pairs, so each 32-bit load feeds two multiply-accumulates (`smlabb` /
//!   `smlatt`).
//! - **3×3 convolution**: as the wider pointwise, on the centred patch.
//! - **Depthwise**: one channel at a time along an output row, one pass per kernel row with its
//!   three weights in registers and each input value loaded once per pass, into accumulators
//!   that one pass then requantises.
//! - **Stem** (a 3×3 convolution of the one-channel image): as the depthwise, two output
//!   channels a pass with their weights packed into fields as in the pointwise kernel.
//!
//! The residual add is the tabulated [`super::wide::add`] on every target. The Cortex-M7
//! kernels are not inlined into the network loop, so their stack buffers never share one frame.
//! Layers wider than [`MAX_FAST_CHANNELS`] (input or output) fall back to the reference kernels.
//!
//! The public `conv3x3_image`, `conv3x3`, `depthwise3x3`, `pointwise`, `add` and
//! `add_in_place` dispatch: on x86-64 built with AVX2 (the host's x86-64-v3 build) first to
//! `super::avx2` (explicit 256-bit kernels; each declines, returning `None`, the layers it does
//! not cover); then to [`super::wide`] where [`super::wide::ENABLED`] (every target but 32-bit
//! ARM), else to the register-lean `*_mcu` kernels here, which the Cortex-M7 runs
//! (`firmware-sim`'s `count_costmap` pins their instruction count). All are tested against the
//! references.

use super::ops::{self, w8, Activation, KernelError, Layer, Shape};
use super::quant::{self, Multiplier};
use super::wide;

/// Widest layer (input channels of a conv/pointwise, channels of a depthwise) the fast kernels
/// take; its stack buffers are `9 · MAX_FAST_CHANNELS` `i16` (2.3 KiB) and as many `i32`.
pub const MAX_FAST_CHANNELS: usize = 128;

/// Bias and multiplier of every output channel, decoded once per op (not once per output).
struct Decoded {
    /// Every channel's multiplier is below 1/4 and at least 2⁻²² (`32 ≤ s = 30 − shift ≤
    /// 31 + MAX_ZFOLD_SHIFT`, as in every exported network): [`Self::out`] then takes the
    /// one-word form of the rounding rule with the zero point folded into its rounding term.
    hi: bool,
    /// Per channel `[bias, mantissa, e, r]` side by side (the requantisation passes read them
    /// through one pointer, adjacent words). When [`Self::hi`], `e = s − 31` and `r` is
    /// `2^(s−32)` plus `z·2^e`: [`wide::rq_hi_s`]'s shift and rounding term, with the output
    /// zero point `z` added after the shift, exactly (`⌊(h + r + z·2^e) / 2^e⌋ = ⌊(h + r) /
    /// 2^e⌋ + z`). Otherwise `e` is the multiplier's shift (as `i8` bits). One table instead
    /// of three keeps the Cortex-M7 kernels' frames (which hold it) small enough for immediate
    /// stack offsets.
    rq: [[u32; 4]; MAX_FAST_CHANNELS],
}

impl Decoded {
    /// `None` when the layer has more than [`MAX_FAST_CHANNELS`] output channels.
    #[inline(always)]
    fn new(layer: &Layer<'_>) -> Option<Self> {
        let mut d = Self {
            hi: true,
            rq: [[0; 4]; MAX_FAST_CHANNELS],
        };
        d.fill(layer).then_some(d)
    }

    /// Decodes `layer`'s channels into `self` (in the caller's frame: returning the table from
    /// a call copied it through a second one); `false` when there are more than
    /// [`MAX_FAST_CHANNELS`].
    #[inline(never)]
    fn fill(&mut self, layer: &Layer<'_>) -> bool {
        let n = layer.channels.len();
        if n > MAX_FAST_CHANNELS {
            return false;
        }
        self.hi = (0..n).all(|c| {
            let s = 30 - i32::from(layer.channels.get(c).1.shift);
            (32..=31 + MAX_ZFOLD_SHIFT).contains(&s)
        });
        let z = i32::from(layer.out.zero_point);
        for c in 0..n {
            let (b, m) = layer.channels.get(c);
            self.rq[c] = if self.hi {
                let sh = (30 - i32::from(m.shift) - 32) as u32;
                let r = (1i32 << sh).wrapping_add(z << (sh + 1));
                [b as u32, m.mantissa as u32, sh + 1, r as u32]
            } else {
                [b as u32, m.mantissa as u32, u32::from(m.shift as u8), 0]
            };
        }
        true
    }

    /// Channel `c`'s bias.
    #[inline(always)]
    fn bias(&self, c: usize) -> i32 {
        self.rq[c][0] as i32
    }

    /// Channel `c`'s mantissa, rounding term (with the zero point) and shift for
    /// [`wide::rq_hi_s`] (when [`Self::hi`]).
    #[inline(always)]
    fn hi_params(&self, c: usize) -> (i32, i32, u32) {
        let [_, mant, sh1, rnd] = self.rq[c];
        (mant as i32, rnd as i32, sh1)
    }

    /// [`quant::to_i8`] of channel `c`'s accumulator: when [`Self::hi`], the rounding rule on
    /// the product's high word with the zero point in the rounding term ([`wide::rq_hi_s`]:
    /// same value; see [`MAX_ZFOLD_SHIFT`] for why nothing overflows).
    #[inline(always)]
    fn out(&self, c: usize, acc: i32, q: &ops::OutQuant) -> i8 {
        let [_, mant, e, rnd] = self.rq[c];
        if self.hi {
            let v = wide::rq_hi_s(acc, mant as i32, rnd as i32, e);
            v.clamp(i32::from(q.lo), i32::from(q.hi)) as i8
        } else {
            let m = Multiplier {
                mantissa: mant as i32,
                shift: e as u8 as i8,
            };
            quant::to_i8(acc, m, q.zero_point, q.lo, q.hi)
        }
    }
}

/// Largest shift `e = s − 31` of the one-word requantisation with the zero point folded in
/// ([`Decoded::hi`]): the high word `h` of the product is below 2³⁰ in magnitude, the rounding
/// term at most 2^(e−1) and `|z·2^e| ≤ 2^(e+7)`, so with `e ≤ 21` their sum stays below 2³¹.
/// Smaller multipliers (below 2⁻²², i.e. `s > 52`) take the general rule.
const MAX_ZFOLD_SHIFT: i32 = 21;

/// Two dot products of `x` with two weight rows (each as long as `x`).
#[inline(always)]
fn dot2(w0: &[u8], w1: &[u8], x: &[i16]) -> [i32; 2] {
    let mut a = [0i32; 2];
    for ((&xv, &p0), &p1) in x.iter().zip(w0).zip(w1) {
        let xv = i32::from(xv);
        a[0] = a[0].wrapping_add(w8(p0) * xv);
        a[1] = a[1].wrapping_add(w8(p1) * xv);
    }
    a
}

/// Four dot products of `x` with four weight rows (each as long as `x`).
#[inline(always)]
fn dot4(w0: &[u8], w1: &[u8], w2: &[u8], w3: &[u8], x: &[i16]) -> [i32; 4] {
    let mut a = [0i32; 4];
    for ((((&xv, &p0), &p1), &p2), &p3) in x.iter().zip(w0).zip(w1).zip(w2).zip(w3) {
        let xv = i32::from(xv);
        a[0] = a[0].wrapping_add(w8(p0) * xv);
        a[1] = a[1].wrapping_add(w8(p1) * xv);
        a[2] = a[2].wrapping_add(w8(p2) * xv);
        a[3] = a[3].wrapping_add(w8(p3) * xv);
    }
    a
}

/// Output channels per block in [`project`]: 2 on 32-bit ARM (register pressure of 4 blocks
/// spills on the Cortex-M7), 4 elsewhere.
const BLOCK: usize = if cfg!(target_arch = "arm") { 2 } else { 4 };

/// All output channels of one pixel: `out[co] = requant(bias[co] + w[co] · x)`, in blocks of
/// four channels (one pass over `x` per block).
#[inline(always)]
fn project<const B: usize>(
    weights: &[u8],
    x: &[i16],
    d: &Decoded,
    q: &ops::OutQuant,
    out: &mut [i8],
) {
    let k = x.len();
    let cout = out.len();
    let mut co = 0;
    while co + B <= cout {
        let w = &weights[co * k..(co + B) * k];
        let a = if B == 4 {
            let (w0, rest) = w.split_at(k);
            let (w1, rest) = rest.split_at(k);
            let (w2, w3) = rest.split_at(k);
            dot4(w0, w1, w2, w3, x)
        } else {
            let (w0, w1) = w.split_at(k);
            let [a0, a1] = dot2(w0, w1, x);
            [a0, a1, 0, 0]
        };
        for (j, &a) in a.iter().enumerate().take(B) {
            emit(d, q, out, co + j, a);
        }
        co += B;
    }
    while co < cout {
        emit(d, q, out, co, dot(&weights[co * k..(co + 1) * k], x));
        co += 1;
    }
}

#[inline(always)]
fn dot(w: &[u8], x: &[i16]) -> i32 {
    let mut acc = 0i32;
    for (&a, &b) in w.iter().zip(x) {
        acc = acc.wrapping_add(w8(a) * i32::from(b));
    }
    acc
}

/// [`ops::conv3x3`] on the `u8` image or an int8 tensor, the register-lean kernel (the
/// Cortex-M7's; AArch64's for the int8 head): a one-channel input by row passes, as the
/// depthwise kernel; others on packed `i16` pairs up to 256 weight pairs, beyond that on a
/// centred `i16` patch per pixel.
pub fn conv3x3_mcu<T: Activation>(
    src: &[T],
    row_stride: usize,
    s: Shape,
    out: &mut [i8],
    cout: usize,
    layer: &Layer<'_>,
) -> Result<Shape, KernelError> {
    let cin = s.c;
    let Some(d) = Decoded::new(layer).filter(|_| cin <= MAX_FAST_CHANNELS) else {
        return ops::conv3x3(src, row_stride, s, out, cout, layer);
    };
    let wlen = cout.checked_mul(9 * cin).ok_or(KernelError)?;
    let os = ops::check_3x3(src, row_stride, s, out, cout, wlen, layer)?;
    if cin == 1 {
        stem_rows(src, row_stride, s, os, out, cout, layer, &d);
    } else {
        conv3x3_patches(src, row_stride, s, os, out, cout, layer, &d);
    }
    Ok(os)
}

/// Largest 3×3 convolution (`⌈9·cin/2⌉ · cout` weight pairs) [`conv3x3_mcu`] packs into
/// pairs on the stack (1 KiB, as much again for the pixel's pairs; the reference network's
/// head has 36 · 1).
const MAX_CONV_PAIR_WEIGHTS: usize = 256;

/// Output pixel `(oy, ox)`'s centred patch (`x − z_in`, in `(ky, kx, ci)` order) when its
/// 3×3 window lies inside the input: three contiguous row segments of `3·cin` values. Returns
/// `false`, leaving `patch` as it was, for a border pixel.
#[inline(always)]
fn centred_interior<T: Activation>(
    src: &[T],
    row_stride: usize,
    s: Shape,
    layer: &Layer<'_>,
    oy: usize,
    ox: usize,
    patch: &mut [i16],
) -> bool {
    let (st, cin) = (layer.stride, s.c);
    if !(oy * st >= 1 && oy * st + 1 < s.h && ox * st >= 1 && ox * st + 1 < s.w) {
        return false;
    }
    let b = (oy * st - 1) * row_stride + (ox * st - 1) * cin;
    for ky in 0..3 {
        let seg = &src[b + ky * row_stride..b + ky * row_stride + 3 * cin];
        let dst = &mut patch[ky * 3 * cin..(ky + 1) * 3 * cin];
        for (d, &v) in dst.iter_mut().zip(seg) {
            *d = (v.v() - layer.in_zp) as i16;
        }
    }
    true
}

/// Output pixel `(oy, ox)`'s centred patch gathered tap by tap; padding taps are 0.
fn centred_border<T: Activation>(
    src: &[T],
    row_stride: usize,
    s: Shape,
    layer: &Layer<'_>,
    oy: usize,
    ox: usize,
    patch: &mut [i16],
) {
    let cin = s.c;
    for ky in 0..3 {
        let iy = (oy * layer.stride + ky) as isize - 1;
        for kx in 0..3 {
            let ix = (ox * layer.stride + kx) as isize - 1;
            let dst = &mut patch[(ky * 3 + kx) * cin..(ky * 3 + kx + 1) * cin];
            if iy < 0 || ix < 0 || iy >= s.h as isize || ix >= s.w as isize {
                dst.fill(0);
            } else {
                let base = iy as usize * row_stride + ix as usize * cin;
                for (d, &v) in dst.iter_mut().zip(&src[base..base + cin]) {
                    *d = (v.v() - layer.in_zp) as i16;
                }
            }
        }
    }
}

/// [`conv3x3_mcu`] on each pixel's centred patch (flattened `(ky, kx, ci)`). Up to
/// [`MAX_CONV_PAIR_WEIGHTS`], as [`pointwise_mcu`]: the weights of each output channel and the
/// patch two values to a word (a zero after an odd length), so one word load feeds two
/// multiply-accumulates; larger layers one dot product per output channel on the `i16` patch.
#[allow(clippy::too_many_arguments)]
#[inline(never)] // its buffers are not added to the caller's frame
fn conv3x3_patches<T: Activation>(
    src: &[T],
    row_stride: usize,
    s: Shape,
    os: Shape,
    out: &mut [i8],
    cout: usize,
    layer: &Layer<'_>,
    d: &Decoded,
) {
    let k = 9 * s.c;
    let kp = k.div_ceil(2);
    let packed = kp * cout <= MAX_CONV_PAIR_WEIGHTS;
    let mut wp = [0u32; MAX_CONV_PAIR_WEIGHTS];
    if packed {
        pack_rows(layer.weights, k, &mut wp[..kp * cout]);
    }
    let wp = &wp[..if packed { kp * cout } else { 0 }];
    // `patch[k]` is never written: an odd patch ends on a zero.
    let mut patch = [0i16; 9 * MAX_FAST_CHANNELS + 1];
    let mut xs = [0u32; MAX_CONV_PAIR_WEIGHTS];
    let mut acc = [0i32; MAX_FAST_CHANNELS];
    for oy in 0..os.h {
        for ox in 0..os.w {
            let o = &mut out[(oy * os.w + ox) * cout..(oy * os.w + ox + 1) * cout];
            if !centred_interior(src, row_stride, s, layer, oy, ox, &mut patch[..k]) {
                centred_border(src, row_stride, s, layer, oy, ox, &mut patch[..k]);
            }
            if !packed {
                project::<BLOCK>(layer.weights, &patch[..k], d, &layer.out, o);
                continue;
            }
            let xs = &mut xs[..kp];
            let (pairs, _) = patch[..2 * kp].as_chunks::<2>();
            for (x, v) in xs.iter_mut().zip(pairs) {
                *x = pack_i16(i32::from(v[0]), i32::from(v[1]));
            }
            let acc = &mut acc[..cout];
            project_pairs(wp, xs, acc);
            requant_pixel(d, &layer.out, acc, o);
        }
    }
}

/// [`ops::conv3x3`] on the `u8` image, fast: [`wide::conv3x3_image`] where
/// [`wide::ENABLED`], else [`conv3x3_mcu`].
pub fn conv3x3_image(
    src: &[u8],
    row_stride: usize,
    s: Shape,
    out: &mut [i8],
    cout: usize,
    layer: &Layer<'_>,
) -> Result<Shape, KernelError> {
    #[cfg(all(target_arch = "x86_64", target_feature = "avx2"))]
    if let Some(r) = super::avx2::conv3x3_image(src, row_stride, s, out, cout, layer) {
        return r;
    }
    if wide::ENABLED {
        wide::conv3x3_image(src, row_stride, s, out, cout, layer)
    } else {
        conv3x3_mcu(src, row_stride, s, out, cout, layer)
    }
}

/// [`ops::conv3x3`] on an int8 tensor, fast.
pub fn conv3x3(
    src: &[i8],
    row_stride: usize,
    s: Shape,
    out: &mut [i8],
    cout: usize,
    layer: &Layer<'_>,
) -> Result<Shape, KernelError> {
    #[cfg(all(target_arch = "x86_64", target_feature = "avx2"))]
    if let Some(r) = super::avx2::conv3x3(src, row_stride, s, out, cout, layer) {
        return r;
    }
    conv3x3_mcu(src, row_stride, s, out, cout, layer)
}

/// [`ops::depthwise3x3`], fast: [`wide::depthwise3x3`] where [`wide::ENABLED`], else
/// [`depthwise3x3_mcu`].
pub fn depthwise3x3(
    src: &[i8],
    s: Shape,
    out: &mut [i8],
    layer: &Layer<'_>,
) -> Result<Shape, KernelError> {
    #[cfg(all(target_arch = "x86_64", target_feature = "avx2"))]
    if let Some(r) = super::avx2::depthwise3x3(src, s, out, layer) {
        return r;
    }
    if wide::ENABLED {
        wide::depthwise3x3(src, s, out, layer)
    } else {
        depthwise3x3_mcu(src, s, out, layer)
    }
}

/// [`ops::depthwise3x3`], register-lean (Cortex-M7): channel by channel along each output row,
/// one pass per kernel row over its input row, then one requantisation pass.
#[inline(never)] // its buffers are not added to the caller's frame
pub fn depthwise3x3_mcu(
    src: &[i8],
    s: Shape,
    out: &mut [i8],
    layer: &Layer<'_>,
) -> Result<Shape, KernelError> {
    let c = s.c;
    let Some(d) = Decoded::new(layer).filter(|_| c <= MAX_FAST_CHANNELS) else {
        return ops::depthwise3x3(src, s, out, layer);
    };
    let wlen = c.checked_mul(9).ok_or(KernelError)?;
    let os = ops::check_3x3(src, s.w * c, s, out, c, wlen, layer)?;
    let zp = layer.in_zp;
    // The zero point folded into the bias: bias − zp·Σw + Σ w·x equals the reference's
    // bias + Σ w·(x − zp) in wrapping i32 (padding taps read as zp).
    let mut folded = [0i32; MAX_FAST_CHANNELS];
    for (ch, f) in folded[..c].iter_mut().enumerate() {
        let sw = (0..9).fold(0i32, |t, k| t.wrapping_add(w8(layer.weights[k * c + ch])));
        *f = d.bias(ch).wrapping_sub(zp.wrapping_mul(sw));
    }
    // `check_3x3` admits strides 1 and 2 only; each has its own copy of the row kernel.
    if layer.stride == 1 {
        depthwise_rows::<1>(src, s, os, out, layer, &d, &folded[..c]);
    } else {
        depthwise_rows::<2>(src, s, os, out, layer, &d, &folded[..c]);
    }
    Ok(os)
}

/// The depthwise of [`depthwise3x3_mcu`], one channel at a time along each output row: the
/// row's accumulators start at the channel's bias with the zero point folded in (`folded`),
/// then each kernel row inside the tensor adds its three taps in one pass over its input row
/// ([`row_pass`]: the three weights and a sliding window of two values in registers, each
/// input value loaded once), then one pass requantises. A padding tap contributes `w·z`: the
/// padding columns are read as `z`, the padding rows (above the first, below the last) add
/// `z·Σ_kx w` to the bias.
fn depthwise_rows<const ST: usize>(
    src: &[i8],
    s: Shape,
    os: Shape,
    out: &mut [i8],
    layer: &Layer<'_>,
    d: &Decoded,
    folded: &[i32],
) {
    let c = s.c;
    let wt = &layer.weights[..9 * c];
    let cols = ChannelRows {
        px: c,
        n: c,
        chan: |ch| ch,
        weight: |ch, t| w8(wt[t * c + ch]),
        folded: |ch| folded[ch],
    };
    cols.run::<i8, ST>(src, s.w * c, s, os, out, layer, d);
}

/// A 3×3 layer whose output channel reads one input channel: a depthwise layer, or a
/// convolution of a one-channel input (the stem). `px` input and `n` output values per pixel;
/// output channel `co` reads input channel `chan(co)` with tap `t = 3·ky + kx` weighted
/// `weight(co, t)`, from the bias `folded(co)` with the zero point folded in.
struct ChannelRows<C, W, F> {
    px: usize,
    n: usize,
    chan: C,
    weight: W,
    folded: F,
}

impl<C, W, F> ChannelRows<C, W, F>
where
    C: Fn(usize) -> usize,
    W: Fn(usize, usize) -> i32,
    F: Fn(usize) -> i32,
{
    /// Every output row, one channel at a time (see [`depthwise_rows`]).
    #[inline(always)]
    #[allow(clippy::too_many_arguments)]
    fn run<T: Activation, const ST: usize>(
        &self,
        src: &[T],
        row_stride: usize,
        s: Shape,
        os: Shape,
        out: &mut [i8],
        layer: &Layer<'_>,
        d: &Decoded,
    ) {
        let (h, st, px, n) = (s.h, ST, self.px, self.n);
        let row = s.w * px;
        let orow_len = os.w * n;
        let zp = layer.in_zp;
        let mut buf = [0i32; ROW_SEGMENT];
        for oy in 0..os.h {
            // Input rows st·oy − 1 ‥ st·oy + 1; the centre one always exists.
            let cy = st * oy;
            let valid = [cy >= 1, true, cy + 1 < h];
            let rows: [&[T]; 3] = core::array::from_fn(|ky| {
                let iy = if valid[ky] { cy + ky - 1 } else { cy };
                &src[iy * row_stride..iy * row_stride + row]
            });
            let orow = &mut out[oy * orow_len..(oy + 1) * orow_len];
            for co in 0..n {
                let ci = (self.chan)(co);
                // The weights of the rows inside the tensor; a padding row reads as zp, so its
                // taps go to the bias.
                let mut f = (self.folded)(co);
                let mut wk = [[0i32; 3]; 3];
                for ((ky, &ok), wr) in valid.iter().enumerate().zip(&mut wk) {
                    for (kx, wv) in wr.iter_mut().enumerate() {
                        let v = (self.weight)(co, 3 * ky + kx);
                        if ok {
                            *wv = v;
                        } else {
                            f = f.wrapping_add(zp.wrapping_mul(v));
                        }
                    }
                }
                // Up to ROW_SEGMENT outputs at a time: accumulators first, one pass per kernel
                // row with its three weights in registers, then one requantisation pass with
                // the channel's parameters in registers (one pass doing all of it spilled).
                for j0 in (0..os.w).step_by(ROW_SEGMENT) {
                    let j1 = (j0 + ROW_SEGMENT).min(os.w);
                    let acc = &mut buf[..j1 - j0];
                    acc.fill(f);
                    for (ky, &ok) in valid.iter().enumerate() {
                        if ok {
                            row_pass::<T, _, ST>(rows[ky], px, ci, j0, zp, acc, taps_i32(wk[ky]));
                        }
                    }
                    let outs = orow[j0 * n..j1 * n].chunks_exact_mut(n).map(|o| &mut o[co]);
                    requant_channel(outs.zip(acc.iter().copied()), d, co, &layer.out);
                }
            }
        }
    }

    /// [`Self::run`] when every output channel reads the same input channel (the stem): two
    /// output channels per pass, their weights packed as `w₀ + w₁·2²²` so that one `smlal` per
    /// tap forms both channels' products in two fields of one sum ([`taps_fields`]); each
    /// field is then requantised in its own pass.
    #[inline(always)]
    #[allow(clippy::too_many_arguments)]
    fn run_pairs<T: Activation, const ST: usize>(
        &self,
        src: &[T],
        row_stride: usize,
        s: Shape,
        os: Shape,
        out: &mut [i8],
        layer: &Layer<'_>,
        d: &Decoded,
    ) {
        let (h, st, px, n) = (s.h, ST, self.px, self.n);
        let row = s.w * px;
        let orow_len = os.w * n;
        let zp = layer.in_zp;
        let ci = (self.chan)(0);
        let mut buf = [0i64; ROW_SEGMENT];
        for oy in 0..os.h {
            // Input rows st·oy − 1 ‥ st·oy + 1; the centre one always exists.
            let cy = st * oy;
            let valid = [cy >= 1, true, cy + 1 < h];
            let rows: [&[T]; 3] = core::array::from_fn(|ky| {
                let iy = if valid[ky] { cy + ky - 1 } else { cy };
                &src[iy * row_stride..iy * row_stride + row]
            });
            let orow = &mut out[oy * orow_len..(oy + 1) * orow_len];
            for c0 in (0..n).step_by(2) {
                let pair = [c0, c0 + 1];
                // Biases with the padding rows' taps (read as zp) folded in, and the packed
                // weights of the rows inside the tensor; a lone last channel pairs with zeros.
                let mut f = [0i32; 2];
                let mut wk = [[0i32; 3]; 3];
                for (k, &co) in pair.iter().enumerate().filter(|&(_, &co)| co < n) {
                    f[k] = (self.folded)(co);
                    for ((ky, &ok), wr) in valid.iter().enumerate().zip(&mut wk) {
                        for (kx, wv) in wr.iter_mut().enumerate() {
                            let v = (self.weight)(co, 3 * ky + kx);
                            if ok {
                                *wv = wv.wrapping_add(v << (k as u32 * FIELD_SHIFT));
                            } else {
                                f[k] = f[k].wrapping_add(zp.wrapping_mul(v));
                            }
                        }
                    }
                }
                for j0 in (0..os.w).step_by(ROW_SEGMENT) {
                    let j1 = (j0 + ROW_SEGMENT).min(os.w);
                    let acc = &mut buf[..j1 - j0];
                    acc.fill(0);
                    for (ky, &ok) in valid.iter().enumerate() {
                        if ok {
                            row_pass::<T, _, ST>(
                                rows[ky],
                                px,
                                ci,
                                j0,
                                zp,
                                acc,
                                taps_fields(wk[ky]),
                            );
                        }
                    }
                    // The low fields, then the high ones (the split differs).
                    let seg = &mut orow[j0 * n..j1 * n];
                    let outs = seg.chunks_exact_mut(n).map(|o| &mut o[c0]);
                    let sums = acc.iter().map(|&a| f[0].wrapping_add(split_fields(a).0));
                    requant_channel(outs.zip(sums), d, c0, &layer.out);
                    if c0 + 1 < n {
                        let outs = seg.chunks_exact_mut(n).map(|o| &mut o[c0 + 1]);
                        let sums = acc.iter().map(|&a| f[1].wrapping_add(split_fields(a).1));
                        requant_channel(outs.zip(sums), d, c0 + 1, &layer.out);
                    }
                }
            }
        }
    }
}

/// Channel `co`'s outputs from their accumulators (with the bias), the channel's
/// requantisation parameters in registers.
#[inline(always)]
fn requant_channel<'a>(
    accs: impl Iterator<Item = (&'a mut i8, i32)>,
    d: &Decoded,
    co: usize,
    q: &ops::OutQuant,
) {
    if d.hi {
        let (mant, rnd, sh1) = d.hi_params(co);
        let (lo, up) = (i32::from(q.lo), i32::from(q.hi));
        if full_range(q) {
            for (o, a) in accs {
                *o = clamp8::<true>(wide::rq_hi_s(a, mant, rnd, sh1), lo, up);
            }
        } else {
            for (o, a) in accs {
                *o = clamp8::<false>(wide::rq_hi_s(a, mant, rnd, sh1), lo, up);
            }
        }
    } else {
        for (o, a) in accs {
            *o = d.out(co, a, q);
        }
    }
}

/// Accumulators per output pixel before requantisation (1 KiB of stack); longer output rows
/// go in segments of this many.
const ROW_SEGMENT: usize = 256;

/// Adds one kernel row's three taps to the accumulators of outputs `j0 ‥ j0 + acc.len()` of
/// an output row: `acc[j − j0] = mac(acc[j − j0], x(st·j − 1), x(st·j), x(st·j + 1))` with
/// `x(i)` channel `ci` of pixel `i` of `row` (`px` values a pixel) and `x(−1)`, `x(w)` the zero
/// point (padding columns); `mac` adds the three weighted taps ([`taps_i32`] for one channel,
/// [`taps_fields`] for a channel pair). Each input value is loaded once; the three weights and
/// the two previous values stay in registers.
// Inlined: as a call, 0.7 M more Cortex-M7 instructions per Qvga inference for 7 KB less
// `.text`.
#[inline(always)]
fn row_pass<T: Activation, A: Copy, const ST: usize>(
    row: &[T],
    px: usize,
    ci: usize,
    j0: usize,
    zp: i32,
    acc: &mut [A],
    mac: impl Fn(A, i32, i32, i32) -> A,
) {
    let x = |i: usize| row.get(i * px + ci).map_or(zp, |v| v.v());
    let Some((last, body)) = acc.split_last_mut() else {
        return;
    };
    if ci >= px {
        return;
    }
    let i0 = ST * j0;
    let (mut a, mut b) = (if i0 == 0 { zp } else { x(i0 - 1) }, x(i0));
    let rest = row.get((i0 + 1) * px..).unwrap_or(&[]);
    if ST == 1 {
        for (o, p) in body.iter_mut().zip(rest.chunks_exact(px)) {
            let c = p[ci].v();
            *o = mac(*o, a, b, c);
            (a, b) = (b, c);
        }
    } else {
        for (o, p) in body.iter_mut().zip(rest.chunks_exact(2 * px)) {
            let c = p[ci].v();
            *o = mac(*o, a, b, c);
            (a, b) = (c, p[px + ci].v());
        }
    }
    // The last output's right tap: the next pixel, or the padding past the row's end.
    *last = mac(*last, a, b, x(ST * (j0 + body.len()) + 1));
}

/// One kernel row's three taps of one channel, added to its `i32` accumulator (wrapping, as the
/// reference).
#[inline(always)]
fn taps_i32([w0, w1, w2]: [i32; 3]) -> impl Fn(i32, i32, i32, i32) -> i32 {
    move |o, a, b, c| o.wrapping_add(w0 * a + w1 * b + w2 * c)
}

/// One kernel row's three taps of a channel pair, weights packed as `w₀ + w₁·2²²`, added to the
/// pair's field sum: both factors of every product sign-extended from `i32`, one `smlal` each.
/// Exact: nine products of `|x| ≤ 255` and `|w| ≤ 128` stay below 2²¹ in either field.
#[inline(always)]
fn taps_fields([w0, w1, w2]: [i32; 3]) -> impl Fn(i64, i32, i32, i32) -> i64 {
    move |o, a, b, c| {
        o + i64::from(w0) * i64::from(a)
            + i64::from(w1) * i64::from(b)
            + i64::from(w2) * i64::from(c)
    }
}

/// [`conv3x3_mcu`] of a one-channel input (the stem on the image) by row passes, as
/// [`depthwise_rows`] with every output channel reading channel 0.
#[inline(never)]
#[allow(clippy::too_many_arguments)]
fn stem_rows<T: Activation>(
    src: &[T],
    row_stride: usize,
    s: Shape,
    os: Shape,
    out: &mut [i8],
    cout: usize,
    layer: &Layer<'_>,
    d: &Decoded,
) {
    let wt = &layer.weights[..9 * cout];
    let weight = |co: usize, t: usize| w8(wt[co * 9 + t]);
    let zp = layer.in_zp;
    let cols = ChannelRows {
        px: 1,
        n: cout,
        chan: |_| 0,
        weight,
        folded: |co| {
            let sw = (0..9).fold(0i32, |a, t| a.wrapping_add(weight(co, t)));
            d.bias(co).wrapping_sub(zp.wrapping_mul(sw))
        },
    };
    if layer.stride == 1 {
        cols.run_pairs::<T, 1>(src, row_stride, s, os, out, layer, d);
    } else {
        cols.run_pairs::<T, 2>(src, row_stride, s, os, out, layer, d);
    }
}

/// [`pointwise_mcu`].
pub fn pointwise(
    src: &[i8],
    s: Shape,
    out: &mut [i8],
    cout: usize,
    layer: &Layer<'_>,
) -> Result<Shape, KernelError> {
    #[cfg(all(target_arch = "x86_64", target_feature = "avx2"))]
    if let Some(r) = super::avx2::pointwise(src, s, out, cout, layer) {
        return r;
    }
    if wide::ENABLED {
        wide::pointwise(src, s, out, cout, layer)
    } else {
        pointwise_mcu(src, s, out, cout, layer)
    }
}

/// Whether [`pointwise_add`] has a kernel on this target (else it always declines).
pub const FUSED_PROJECTION_ADD: bool = cfg!(all(target_arch = "x86_64", target_feature = "avx2"));

/// `add_in_place(acc, pointwise(src))` as one pass where a fused kernel covers the layer
/// (x86-64 with AVX2); `None` otherwise, and then nothing was written.
#[allow(unused_variables)]
pub fn pointwise_add(
    src: &[i8],
    s: Shape,
    acc: &mut [i8],
    cout: usize,
    layer: &Layer<'_>,
    q: &ops::AddQuant,
) -> Option<Result<Shape, KernelError>> {
    #[cfg(all(target_arch = "x86_64", target_feature = "avx2"))]
    if let Some(r) = super::avx2::pointwise_add(src, s, acc, cout, layer, q) {
        return Some(r);
    }
    None
}

/// [`ops::add`], fast: the AVX2 kernel on x86-64, else [`wide::add`] (on every other target,
/// the Cortex-M7 included).
pub fn add(a: &[i8], b: &[i8], out: &mut [i8], q: &ops::AddQuant) -> Result<(), KernelError> {
    #[cfg(all(target_arch = "x86_64", target_feature = "avx2"))]
    return super::avx2::add(a, b, out, q);
    #[cfg(not(all(target_arch = "x86_64", target_feature = "avx2")))]
    wide::add(a, b, out, q)
}

/// [`ops::add_in_place`], fast: as [`add`].
pub fn add_in_place(a: &mut [i8], b: &[i8], q: &ops::AddQuant) -> Result<(), KernelError> {
    #[cfg(all(target_arch = "x86_64", target_feature = "avx2"))]
    return super::avx2::add_in_place(a, b, q);
    #[cfg(not(all(target_arch = "x86_64", target_feature = "avx2")))]
    wide::add_in_place(a, b, q)
}

/// [`ops::pointwise`], register-lean (Cortex-M7): the pixel is centred once, then one dot
/// product per output channel. Up to 64 input channels with two output channels' weights per
/// word (`smlal` on two fields of one sum), wider by packed `i16` pairs, and layers whose packed
/// weights would not fit 4 KiB by bytes. Each is its own call, so only one of their buffers is
/// on the stack at a time and each is compiled on its own.
pub fn pointwise_mcu(
    src: &[i8],
    s: Shape,
    out: &mut [i8],
    cout: usize,
    layer: &Layer<'_>,
) -> Result<Shape, KernelError> {
    let cin = s.c;
    if cin > MAX_FAST_CHANNELS || layer.channels.len() > MAX_FAST_CHANNELS {
        return ops::pointwise(src, s, out, cout, layer);
    }
    let os = ops::check_pointwise(src.len(), s, out.len(), cout, layer)?;
    let (n_in, n_out) = (s.len().ok_or(KernelError)?, os.len().ok_or(KernelError)?);
    let (src, out) = (&src[..n_in], &mut out[..n_out]);
    let done = if cin <= MAX_FIELD_TERMS && cout.div_ceil(2) * cin <= MAX_PAIR_WEIGHTS {
        pointwise_fields(src, cin, out, cout, layer)
    } else if cin.div_ceil(2) * cout <= MAX_PAIR_WEIGHTS {
        pointwise_pairs(src, cin, out, cout, layer)
    } else {
        pointwise_bytes(src, cin, out, cout, layer)
    };
    if done {
        Ok(os)
    } else {
        ops::pointwise(src, s, out, cout, layer)
    }
}

/// [`pointwise_mcu`] for at most [`MAX_FIELD_TERMS`] input channels: two output channels'
/// weights per word, `w₀ + w₁·2²²`, so one `i32 × i32 → i64` multiply-accumulate (`smlal` on
/// the Cortex-M7) per input channel forms both channels' products, in two fields of one sum
/// ([`split_fields`]). `false` (nothing written) when the layer does not decode.
#[inline(never)]
fn pointwise_fields(
    src: &[i8],
    cin: usize,
    out: &mut [i8],
    cout: usize,
    layer: &Layer<'_>,
) -> bool {
    let Some(d) = Decoded::new(layer) else {
        return false;
    };
    let op = cout.div_ceil(2);
    let mut wp = [0i32; MAX_PAIR_WEIGHTS];
    pack_fields(layer.weights, cin, cout, &mut wp[..op * cin]);
    let wp = &wp[..op * cin];
    let mut xs = [0i32; MAX_FIELD_TERMS];
    let xs = &mut xs[..cin];
    let mut acc = [0i32; MAX_FAST_CHANNELS];
    for (px, o) in src.chunks_exact(cin).zip(out.chunks_exact_mut(cout)) {
        for (d, &v) in xs.iter_mut().zip(px) {
            *d = i32::from(v) - layer.in_zp;
        }
        // The network's widths (48, 16 and 4 input channels) with the count a constant (the
        // reduction unrolled, its loads at fixed offsets); any other through the run-time loop.
        let acc = &mut acc[..2 * op];
        match cin {
            48 => project_fields_k::<48>(wp, xs, acc),
            16 => project_fields_k::<16>(wp, xs, acc),
            4 => project_fields_k::<4>(wp, xs, acc),
            _ => project_fields(wp, xs, acc),
        }
        requant_pixel(&d, &layer.out, &acc[..cout], o);
    }
    true
}

/// [`pointwise_mcu`] for wider layers whose packed weights fit [`MAX_PAIR_WEIGHTS`]: weights and
/// the centred pixel as packed `i16` pairs, so one 32-bit load feeds two multiply-accumulates
/// (`smlabb` / `smlatt` on the Cortex-M7) instead of a byte load and a halfword load per
/// product. An odd channel count pads with a zero weight.
#[inline(never)]
fn pointwise_pairs(src: &[i8], cin: usize, out: &mut [i8], cout: usize, layer: &Layer<'_>) -> bool {
    let Some(d) = Decoded::new(layer) else {
        return false;
    };
    let (kp, zp) = (cin.div_ceil(2), layer.in_zp);
    let mut wp = [0u32; MAX_PAIR_WEIGHTS];
    pack_rows(layer.weights, cin, &mut wp[..kp * cout]);
    let wp = &wp[..kp * cout];
    let mut xs = [0u32; MAX_FAST_CHANNELS / 2];
    let xs = &mut xs[..kp];
    let mut acc = [0i32; MAX_FAST_CHANNELS];
    for (px, o) in src.chunks_exact(cin).zip(out.chunks_exact_mut(cout)) {
        let (pairs, rest) = px.as_chunks::<2>();
        for (d, v) in xs.iter_mut().zip(pairs) {
            *d = pack_i16(i32::from(v[0]) - zp, i32::from(v[1]) - zp);
        }
        if let [v] = rest {
            xs[kp - 1] = pack_i16(i32::from(*v) - zp, 0);
        }
        let acc = &mut acc[..cout];
        project_pairs(wp, xs, acc);
        requant_pixel(&d, &layer.out, acc, o);
    }
    true
}

/// [`pointwise_mcu`] on the weight bytes as stored (layers too large to pack on the stack).
#[inline(never)]
fn pointwise_bytes(src: &[i8], cin: usize, out: &mut [i8], cout: usize, layer: &Layer<'_>) -> bool {
    let Some(d) = Decoded::new(layer) else {
        return false;
    };
    let mut x = [0i16; MAX_FAST_CHANNELS];
    let x = &mut x[..cin];
    for (px, o) in src.chunks_exact(cin).zip(out.chunks_exact_mut(cout)) {
        for (d, &v) in x.iter_mut().zip(px) {
            *d = (i32::from(v) - layer.in_zp) as i16;
        }
        project::<BLOCK>(layer.weights, x, &d, &layer.out, o);
    }
    true
}

/// Largest pointwise layer (`⌈cin/2⌉ · cout` weight pairs) [`pointwise_mcu`] packs into pairs
/// on the stack (4 KiB; the reference network's largest is 24 · 16 = 384). Larger ones take
/// the byte path.
const MAX_PAIR_WEIGHTS: usize = 1024;

/// Weight rows of length `k` (`u8`-stored int8) as packed pairs, `⌈k/2⌉` words a row (an odd
/// row pads with a zero weight); `wp` holds whole rows. Inlined: as a call, LLVM compiled
/// [`pointwise_mcu`]'s inner loop into 5 % more Cortex-M7 instructions.
#[inline(always)]
fn pack_rows(w: &[u8], k: usize, wp: &mut [u32]) {
    let kp = k.div_ceil(2);
    for (row, wr) in wp.chunks_exact_mut(kp).zip(w.chunks_exact(k)) {
        let (pairs, rest) = wr.as_chunks::<2>();
        for (d, v) in row.iter_mut().zip(pairs) {
            *d = pack_i16(w8(v[0]), w8(v[1]));
        }
        if let [v] = rest {
            row[kp - 1] = pack_i16(w8(*v), 0);
        }
    }
}

/// Bit offset of the second field of a [`pack_fields`] word and of the sums it feeds.
const FIELD_SHIFT: u32 = 22;

/// Most input channels one field sum may hold: every product of a centred input
/// (`|x − z| ≤ 255`) and a weight (`|w| ≤ 128`) is at most 32 640 in magnitude, and 64 of them
/// stay below 2²¹, the first field's signed range.
const MAX_FIELD_TERMS: usize = 64;

/// Weight rows of length `k` as field words: output channels `2p` and `2p + 1` in word
/// `p·k + i` as `w[2p][i] + w[2p+1][i]·2^FIELD_SHIFT` (an odd last channel pairs with zeros).
/// Inlined, as [`pack_rows`].
#[inline(always)]
fn pack_fields(w: &[u8], k: usize, cout: usize, wp: &mut [i32]) {
    for (p, row) in wp.chunks_exact_mut(k).enumerate() {
        let r0 = w.get(2 * p * k..(2 * p + 1) * k).unwrap_or(&[]);
        let r1 = w
            .get((2 * p + 1) * k..(2 * p + 2) * k)
            .filter(|_| 2 * p + 1 < cout);
        for (i, d) in row.iter_mut().enumerate() {
            let lo = r0.get(i).map_or(0, |&v| w8(v));
            let hi = r1.and_then(|r| r.get(i)).map_or(0, |&v| w8(v));
            *d = lo.wrapping_add(hi << FIELD_SHIFT);
        }
    }
}

/// The two dot products held by one field sum `Σ x·(w₀ + w₁·2^FIELD_SHIFT)`, exact when each
/// lies in `[−2²¹, 2²¹)` ([`MAX_FIELD_TERMS`]): the low field sign-extended, then the rest.
#[inline(always)]
fn split_fields(a: i64) -> (i32, i32) {
    let lo = (a as i32) << (32 - FIELD_SHIFT) >> (32 - FIELD_SHIFT);
    // a = lo + hi·2^FIELD_SHIFT, so a >> FIELD_SHIFT (floor) is hi − 1 exactly when lo < 0.
    // a = lo + hi·2^FIELD_SHIFT, so a >> FIELD_SHIFT (floor) is hi − 1 exactly when lo < 0.
    (lo, ((a >> FIELD_SHIFT) as i32).wrapping_sub(lo >> 31))
}

/// [`project_fields`] for `K` input channels.
#[inline(always)]
fn project_fields_k<const K: usize>(wp: &[i32], xs: &[i32], acc: &mut [i32]) {
    let Ok(xs) = <&[i32; K]>::try_from(xs) else {
        return project_fields(wp, xs, acc);
    };
    let (rows, _) = wp.as_chunks::<K>();
    // Two field rows (four output channels) per pass over the pixel: with more, LLVM spilled
    // the accumulators (measured with `count_costmap`).
    let mut twos = rows.chunks_exact(2);
    let mut dq = acc.chunks_exact_mut(4);
    for (r, d) in twos.by_ref().zip(dq.by_ref()) {
        let (mut a0, mut a1) = (0i64, 0i64);
        for k in 0..K {
            let x = i64::from(xs[k]);
            a0 += x * i64::from(r[0][k]);
            a1 += x * i64::from(r[1][k]);
        }
        let ((l0, h0), (l1, h1)) = (split_fields(a0), split_fields(a1));
        d.copy_from_slice(&[l0, h0, l1, h1]);
    }
    if let ([r], [d0, d1]) = (twos.remainder(), dq.into_remainder()) {
        let a = (0..K).fold(0i64, |a, k| a + i64::from(xs[k]) * i64::from(r[k]));
        (*d0, *d1) = split_fields(a);
    }
}

/// The dot products of a pixel's centred inputs `xs` (at most [`MAX_FIELD_TERMS`]) with the
/// field rows `wp` ([`pack_fields`]), two output channels per row, into `acc` (two entries a
/// row).
#[inline(always)]
fn project_fields(wp: &[i32], xs: &[i32], acc: &mut [i32]) {
    for (r, d) in wp
        .chunks_exact(xs.len().max(1))
        .zip(acc.chunks_exact_mut(2))
    {
        let a = xs
            .iter()
            .zip(r)
            .fold(0i64, |a, (&x, &w)| a + i64::from(x) * i64::from(w));
        (d[0], d[1]) = split_fields(a);
    }
}

/// Two `i16` values (each in range) as one word, `lo` in the low half.
#[inline(always)]
fn pack_i16(lo: i32, hi: i32) -> u32 {
    u32::from(lo as i16 as u16) | (u32::from(hi as i16 as u16) << 16)
}

/// The low and high `i16` halves of a packed pair, sign-extended.
#[inline(always)]
fn lo16(v: u32) -> i32 {
    (v as i32) << 16 >> 16
}

#[inline(always)]
fn hi16(v: u32) -> i32 {
    (v as i32) >> 16
}

/// `a + x · w` over one packed pair (two products, exact: each `|product| ≤ 255 · 128`).
#[inline(always)]
fn pair_mac(a: i32, x: u32, w: u32) -> i32 {
    a.wrapping_add(lo16(x) * lo16(w))
        .wrapping_add(hi16(x) * hi16(w))
}

/// Output channel `co` of a pixel from its dot product `a`.
#[inline(always)]
fn emit(d: &Decoded, q: &ops::OutQuant, out: &mut [i8], co: usize, a: i32) {
    out[co] = d.out(co, d.bias(co).wrapping_add(a), q);
}

/// The dot products of a pixel's packed pairs `xs` with `acc.len()` rows of `xs.len()` weight
/// pairs in `wp`, into `acc`; two rows at a time (one pass over the pixel's pairs per two
/// rows).
#[inline(always)]
fn project_pairs(wp: &[u32], xs: &[u32], acc: &mut [i32]) {
    let kp = xs.len();
    let mut rows = wp.chunks_exact(2 * kp);
    let mut dst = acc.chunks_exact_mut(2);
    for (r, d) in rows.by_ref().zip(dst.by_ref()) {
        let (w0, w1) = r.split_at(kp);
        let (mut a0, mut a1) = (0i32, 0i32);
        for ((&x, &p0), &p1) in xs.iter().zip(w0).zip(w1) {
            a0 = pair_mac(a0, x, p0);
            a1 = pair_mac(a1, x, p1);
        }
        d[0] = a0;
        d[1] = a1;
    }
    if let (Some(w0), [d]) = (rows.remainder().get(..kp), dst.into_remainder()) {
        *d = xs.iter().zip(w0).fold(0, |a, (&x, &p)| pair_mac(a, x, p));
    }
}

/// A pixel's outputs from its dot products `acc` (one per output channel): one pass after the
/// products, so the reduction loops keep their registers and this one the layer's output
/// parameters.
#[inline(always)]
fn requant_pixel(d: &Decoded, q: &ops::OutQuant, acc: &[i32], out: &mut [i8]) {
    if !d.hi {
        for (co, &a) in acc.iter().enumerate() {
            emit(d, q, out, co, a);
        }
    } else if full_range(q) {
        requant_pixel_hi::<true>(d, q, acc, out);
    } else {
        requant_pixel_hi::<false>(d, q, acc, out);
    }
}

/// [`requant_pixel`] when every multiplier is below 1/4 ([`Decoded::hi`]); `FULL`: the clamp
/// is `[−128, 127]` ([`full_range`]).
#[inline(always)]
fn requant_pixel_hi<const FULL: bool>(d: &Decoded, q: &ops::OutQuant, acc: &[i32], out: &mut [i8]) {
    let (lo, up) = (i32::from(q.lo), i32::from(q.hi));
    for ((o, &a), &[b, mant, sh1, rnd]) in out.iter_mut().zip(acc).zip(&d.rq) {
        let v = wide::rq_hi_s((b as i32).wrapping_add(a), mant as i32, rnd as i32, sh1);
        *o = clamp8::<FULL>(v, lo, up);
    }
}

/// Whether an output's clamp is the whole `i8` range (a linear output, and the ReLU / ReLU6
/// outputs the exporter calibrates, whose zero point is −128 and whose 6 lies at or past 127).
#[inline(always)]
fn full_range(q: &ops::OutQuant) -> bool {
    q.lo == i8::MIN && q.hi == i8::MAX
}

/// `v.clamp(lo, up)` as `i8`. With `FULL` the caller checked [`full_range`], so the bounds are
/// the constants −128 and 127: the same value, in one `ssat` on the Cortex-M7 instead of two
/// compares and selects.
#[inline(always)]
fn clamp8<const FULL: bool>(v: i32, lo: i32, up: i32) -> i8 {
    if FULL {
        v.clamp(-128, 127) as i8
    } else {
        v.clamp(lo, up) as i8
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rng::Rng;
    use std::vec::Vec;

    /// Both channel blockings (2 on ARM, 4 elsewhere) give the same bytes.
    #[test]
    fn project_blocks_agree() {
        let mut rng = Rng::new(9);
        for (k, cout) in [(16usize, 48usize), (48, 16), (9, 5), (72, 1), (3, 7)] {
            let w: Vec<u8> = (0..k * cout).map(|_| rng.next_u32() as u8).collect();
            let x: Vec<i16> = (0..k)
                .map(|_| (rng.below(511) as i32 - 255) as i16)
                .collect();
            let mut ch = Vec::new();
            for _ in 0..cout {
                let b = rng.below(4001) as i32 - 2000;
                ch.extend_from_slice(&b.to_le_bytes());
                ch.extend_from_slice(&((1i32 << 30) + rng.below(1 << 29) as i32).to_le_bytes());
                ch.push((-(rng.below(12) as i8) - 6) as u8);
            }
            let layer = Layer {
                weights: &w,
                channels: super::super::ops::Channels::new(&ch, cout).unwrap(),
                in_zp: 0,
                out: ops::OutQuant {
                    zero_point: 3,
                    lo: -100,
                    hi: 120,
                },
                stride: 1,
            };
            let d = Decoded::new(&layer).unwrap();
            let (mut a, mut b) = (std::vec![0i8; cout], std::vec![0i8; cout]);
            project::<2>(&w, &x, &d, &layer.out, &mut a);
            project::<4>(&w, &x, &d, &layer.out, &mut b);
            assert_eq!(a, b);
            assert!(a.iter().any(|&v| v != a[0]) || cout == 1);
        }
    }

    /// The two dot products of every field row, exactly, up to [`MAX_FIELD_TERMS`] inputs at
    /// the extremes of both operands (`|x − z| = 255`, `w ∈ {−128, 127}`) in every sign
    /// combination of the two fields, and on random values; both reduction forms, every
    /// remainder of the two-row blocks.
    #[test]
    fn field_sums_are_exact_at_the_bound() {
        let mut rng = Rng::new(21);
        let check = |k: usize, cout: usize, x: &[i32], w: &[u8]| {
            let op = cout.div_ceil(2);
            let mut wp = std::vec![0i32; op * k];
            pack_fields(w, k, cout, &mut wp);
            let want: Vec<i32> = (0..cout)
                .map(|o| (0..k).map(|i| x[i] * w8(w[o * k + i])).sum())
                .collect();
            let mut got = std::vec![0i32; 2 * op];
            project_fields(&wp, x, &mut got);
            assert_eq!(&got[..cout], &want[..], "runtime form, {k}->{cout}");
            let mut got_k = std::vec![0i32; 2 * op];
            match k {
                48 => project_fields_k::<48>(&wp, x, &mut got_k),
                16 => project_fields_k::<16>(&wp, x, &mut got_k),
                4 => project_fields_k::<4>(&wp, x, &mut got_k),
                _ => project_fields(&wp, x, &mut got_k),
            }
            assert_eq!(&got_k[..cout], &want[..], "constant form, {k}->{cout}");
        };
        for k in [4usize, 16, 48, MAX_FIELD_TERMS] {
            for cout in [1usize, 2, 3, 4, 5, 6, 7, 8] {
                for xv in [255i32, -255] {
                    for (a, b) in [(0x80u8, 0x80u8), (0x80, 0x7f), (0x7f, 0x80), (0x7f, 0x7f)] {
                        let x = std::vec![xv; k];
                        let w: Vec<u8> = (0..cout * k)
                            .map(|i| if (i / k) % 2 == 0 { a } else { b })
                            .collect();
                        check(k, cout, &x, &w);
                    }
                }
                for _ in 0..20 {
                    let x: Vec<i32> = (0..k)
                        .map(|_| match rng.below(4) {
                            0 => 255,
                            1 => -255,
                            _ => rng.below(511) as i32 - 255,
                        })
                        .collect();
                    let w: Vec<u8> = (0..cout * k)
                        .map(|_| match rng.below(4) {
                            0 => 0x80,
                            1 => 0x7f,
                            _ => rng.next_u32() as u8,
                        })
                        .collect();
                    check(k, cout, &x, &w);
                }
            }
        }
    }
}
