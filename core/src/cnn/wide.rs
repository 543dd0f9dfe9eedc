//! Kernels for hosts with wide SIMD (AArch64 NEON; on x86-64 the layers the explicit AVX2
//! kernels of `super::avx2` decline), bit-identical to the references in [`super::ops`].
//! Portable safe Rust shaped so LLVM vectorises it; the Cortex-M7 keeps the register-lean
//! kernels of [`super::fast`] (see [`ENABLED`]).
//!
//! Three ideas carry the speed:
//! - **Biased activations.** An int8 activation `x` enters every product as the byte
//!   `x ^ 0x80 = x + 128 ∈ [0, 255]`, zero-extended, and the zero point is folded into the bias:
//!   `bias + Σ w·(x − z) = (bias − (z + 128)·Σ w) + Σ w·(x + 128)` in wrapping `i32`, exactly.
//!   A product of a sign-extended `i8` weight and a zero-extended byte is one `vpmaddwd` lane
//!   (LLVM proves both fit 16 bits), twice the rate of the `vpmulld` that `i32 × i32` needs.
//! - **Register-blocked pointwise GEMM.** Output channels lie in vector lanes (8 per block, the
//!   weights transposed once per call to `[cin][cout]` in a stack buffer), several pixels share
//!   each weight load, and each pixel's byte is broadcast: `P × NB` vector accumulators stay in
//!   registers for the whole reduction over input channels.
//! - **Requantisation over a row of outputs.** `rq_hi` is the runtime's rounding rule
//!   ([`super::quant::requantize`], one rounding, half up) written without branches for the
//!   multipliers of a quantised network (`r − 1 ≥ 32`, i.e. `M < 1/4`: the 64-bit product's high
//!   word, one add and one shift), so a row of per-channel multipliers vectorises (`vpmuldq`,
//!   `vpsravd`).
//!   Layers with a larger multiplier take `rq_any`, the general branchless form on 64-bit lanes.
//!
//! Stack buffers per call: at most [`MAX_WIDE_WEIGHTS`] `i16` (8 KiB) of transposed weights and
//! per-channel tables of [`MAX_WIDE_CHANNELS`] entries; wider layers fall back to [`super::fast`].
//! No buffer lives across calls; the model blob and the arena are untouched.

use super::fast;
use super::ops::{self, w8, KernelError, Layer, Shape};
use super::quant::Multiplier;

/// Whether [`super::fast`]'s dispatchers use these kernels: everywhere but 32-bit ARM, whose
/// 16 registers and lack of wide vectors make the register blocks here spill (the Cortex-M7
/// instruction count is pinned by `firmware-sim`'s `count_costmap`).
pub const ENABLED: bool = !cfg!(target_arch = "arm");

/// Widest layer (channels in or out) these kernels take.
pub const MAX_WIDE_CHANNELS: usize = 128;
/// Largest transposed pointwise weight matrix, `cin × ⌈cout/8⌉·8` `i16` values.
pub const MAX_WIDE_WEIGHTS: usize = 4096;

/// Lanes of an output-channel block.
const LANES: usize = 8;
/// Most output-channel blocks one pass of the pointwise kernel keeps in registers (with 4 pixels:
/// 12 of AVX2's 16 vector registers; 6 blocks × 2 pixels measured 5× slower, spilling).
const MAX_BLOCKS: usize = 3;

/// The activation byte as a product operand: `x + 128`, zero-extended.
#[inline(always)]
fn biased(x: i8) -> i32 {
    i32::from((x as u8) ^ 0x80)
}

/// [`super::quant::requantize`] for `s = 30 − shift ≥ 32`: `sh = s − 32 ∈ [0, 29]`, `mant` the Q31
/// mantissa. No saturation can occur (`|result| < 2³⁰`).
#[inline(always)]
pub(crate) fn rq_hi(x: i32, mant: u32, sh: u32) -> i32 {
    rq_hi_s(x, mant as i32, 1 << (sh & 31), (sh & 31) + 1)
}

/// [`rq_hi`] with its rounding term and shift given: `rnd = 2^sh` and `sh1 = sh + 1` (a caller
/// may add `z·2^sh1` to `rnd` to have the zero point `z` added after the shift, while
/// `|rnd| < 2²⁹`; see `fast::MAX_ZFOLD_SHIFT`): the high word of the signed product, one add
/// and one arithmetic shift (`smull`, `add`, `asr` on the Cortex-M7).
#[inline(always)]
pub(crate) fn rq_hi_s(x: i32, mant: i32, rnd: i32, sh1: u32) -> i32 {
    // Both factors signed (the mantissa is below 2³¹): one `smull`.
    let p = i64::from(x) * i64::from(mant);
    // |p| < 2⁶², so the high word is below 2³⁰ in magnitude and adding `|rnd| < 2²⁹` cannot
    // overflow.
    (((p >> 32) as i32) + rnd) >> (sh1 & 31)
}

/// [`super::quant::requantize`] for any valid multiplier, branchless: `s = 30 − shift ∈ [0, 61]`.
#[inline(always)]
pub(crate) fn rq_any(x: i32, mant: u32, s: u32) -> i32 {
    let p = i64::from(x) * i64::from(mant);
    // |p| < 2^62 and 2^s ≤ 2^61, so the sum cannot overflow.
    let q = (p + (1i64 << (s & 63))) >> ((s & 63) + 1);
    q.clamp(i64::from(i32::MIN), i64::from(i32::MAX)) as i32
}

/// `s = 30 − shift` of a multiplier (in `[0, 61]` for a checked one).
#[inline(always)]
fn s_of(m: Multiplier) -> u32 {
    (30 - i32::from(m.shift)) as u32
}

/// Per-output-channel tables of a layer: folded bias and unpacked multipliers.
struct Requant {
    /// Bias with the activation offset folded in (see the module docs).
    fb: [i32; MAX_WIDE_CHANNELS],
    mant: [u32; MAX_WIDE_CHANNELS],
    /// `s − 32` when [`Self::hi`], else `s`.
    sh: [u32; MAX_WIDE_CHANNELS],
    /// Every channel has `s ≥ 32` (`rq_hi` applies).
    hi: bool,
    zp: i32,
    lo: i32,
    up: i32,
}

impl Requant {
    /// Tables for `n` channels; `wsum(c)` is channel `c`'s weight sum, folded with `fold`
    /// (`z + 128` for an int8 input). `None` when `n > MAX_WIDE_CHANNELS`.
    fn new(layer: &Layer<'_>, n: usize, fold: i32, wsum: impl Fn(usize) -> i32) -> Option<Self> {
        if n > MAX_WIDE_CHANNELS || layer.channels.len() != n {
            return None;
        }
        let mut r = Self {
            fb: [0; MAX_WIDE_CHANNELS],
            mant: [0; MAX_WIDE_CHANNELS],
            sh: [0; MAX_WIDE_CHANNELS],
            hi: true,
            zp: i32::from(layer.out.zero_point),
            lo: i32::from(layer.out.lo),
            up: i32::from(layer.out.hi),
        };
        for c in 0..n {
            let (b, m) = layer.channels.get(c);
            r.fb[c] = b.wrapping_sub(fold.wrapping_mul(wsum(c)));
            r.mant[c] = m.mantissa as u32;
            r.sh[c] = s_of(m);
            r.hi &= r.sh[c] >= 32;
        }
        if r.hi {
            for s in &mut r.sh[..n] {
                *s -= 32;
            }
        }
        Some(r)
    }

    /// `out[j] = to_i8(fb[c] + acc[j])`: one channel `c` over a row of pixels.
    #[inline(always)]
    fn uniform_row(&self, acc: &[i32], c: usize, out: &mut [i8]) {
        let (b, m, s) = (self.fb[c], self.mant[c], self.sh[c]);
        let (zp, lo, up) = (self.zp, self.lo, self.up);
        let acc = &acc[..out.len()];
        if self.hi {
            for (o, &a) in out.iter_mut().zip(acc) {
                let v = rq_hi(b.wrapping_add(a), m, s) + zp;
                *o = v.max(lo).min(up) as i8;
            }
        } else {
            for (o, &a) in out.iter_mut().zip(acc) {
                let v = rq_any(b.wrapping_add(a), m, s).saturating_add(zp);
                *o = v.max(lo).min(up) as i8;
            }
        }
    }

    /// `out[j] = to_i8(fb[c0 + j] + acc[j])` for the channels `c0 .. c0 + out.len()`.
    #[inline(always)]
    fn row(&self, acc: &[i32], c0: usize, out: &mut [i8]) {
        let n = out.len();
        let (fb, mant, sh) = (
            &self.fb[c0..c0 + n],
            &self.mant[c0..c0 + n],
            &self.sh[c0..c0 + n],
        );
        let acc = &acc[..n];
        let (zp, lo, up) = (self.zp, self.lo, self.up);
        if self.hi {
            for ((((o, &a), &b), &m), &s) in out.iter_mut().zip(acc).zip(fb).zip(mant).zip(sh) {
                let v = rq_hi(b.wrapping_add(a), m, s) + zp;
                *o = v.max(lo).min(up) as i8;
            }
        } else {
            for ((((o, &a), &b), &m), &s) in out.iter_mut().zip(acc).zip(fb).zip(mant).zip(sh) {
                let v = rq_any(b.wrapping_add(a), m, s).saturating_add(zp);
                *o = v.max(lo).min(up) as i8;
            }
        }
    }
}

/// [`ops::pointwise`] on wide SIMD: see the module docs.
pub fn pointwise(
    src: &[i8],
    s: Shape,
    out: &mut [i8],
    cout: usize,
    layer: &Layer<'_>,
) -> Result<Shape, KernelError> {
    let cin = s.c;
    let os = ops::check_pointwise(src.len(), s, out.len(), cout, layer)?;
    let (n_in, n_out) = (s.len().ok_or(KernelError)?, os.len().ok_or(KernelError)?);
    let cp = cout.div_ceil(LANES) * LANES;
    if cin > MAX_WIDE_CHANNELS || cout > MAX_WIDE_CHANNELS || cin * cp > MAX_WIDE_WEIGHTS {
        return fast::pointwise_mcu(src, s, out, cout, layer);
    }
    let w = layer.weights;
    let fold = layer.in_zp.wrapping_add(128);
    let wsum = |co: usize| {
        w[co * cin..(co + 1) * cin]
            .iter()
            .fold(0i32, |t, &v| t.wrapping_add(w8(v)))
    };
    let Some(rq) = Requant::new(layer, cout, fold, wsum) else {
        return fast::pointwise_mcu(src, s, out, cout, layer);
    };
    // Weights transposed to [ci][co], output channels padded with zeros to whole blocks.
    let mut wt = [0i16; MAX_WIDE_WEIGHTS];
    for co in 0..cout {
        for ci in 0..cin {
            wt[ci * cp + co] = i16::from(w[co * cin + ci] as i8);
        }
    }
    let g = Gemm {
        src: &src[..n_in],
        cin,
        wt: &wt[..cin * cp],
        cp,
        cout,
        rq: &rq,
    };
    let out = &mut out[..n_out];
    let blocks = cp / LANES;
    let mut b0 = 0;
    while b0 < blocks {
        let nb = (blocks - b0).min(MAX_BLOCKS);
        match nb {
            1 => g.run::<1, 4>(b0, out),
            2 => g.run::<2, 4>(b0, out),
            _ => g.run::<3, 4>(b0, out),
        }
        b0 += nb;
    }
    Ok(os)
}

/// One pointwise product: `out[p][co] = requant(Σ_ci wt[ci][co] · (x[p][ci] + 128))`.
struct Gemm<'a> {
    src: &'a [i8],
    cin: usize,
    wt: &'a [i16],
    cp: usize,
    cout: usize,
    rq: &'a Requant,
}

impl Gemm<'_> {
    /// Output-channel blocks `b0 .. b0 + NB` of every pixel, `P` pixels at a time.
    fn run<const NB: usize, const P: usize>(&self, b0: usize, out: &mut [i8]) {
        let (cin, cout) = (self.cin, self.cout);
        let c0 = b0 * LANES;
        let c1 = ((b0 + NB) * LANES).min(cout);
        let mut xt = [[0u8; P]; MAX_WIDE_CHANNELS];
        let xt = &mut xt[..cin];
        let mut px = self.src.chunks_exact(P * cin);
        let mut po = out.chunks_exact_mut(P * cout);
        for (x, o) in (&mut px).zip(&mut po) {
            for (ci, t) in xt.iter_mut().enumerate() {
                for (p, v) in t.iter_mut().enumerate() {
                    *v = (x[p * cin + ci] as u8) ^ 0x80;
                }
            }
            let acc = self.tile::<NB, P>(b0, xt);
            for (p, a) in acc.iter().enumerate() {
                let a = a.as_flattened();
                self.rq.row(a, c0, &mut o[p * cout + c0..p * cout + c1]);
            }
        }
        // Remaining pixels one at a time.
        let mut xt1 = [[0u8; 1]; MAX_WIDE_CHANNELS];
        let xt1 = &mut xt1[..cin];
        for (x, o) in px
            .remainder()
            .chunks_exact(cin)
            .zip(po.into_remainder().chunks_exact_mut(cout))
        {
            for (t, &v) in xt1.iter_mut().zip(x) {
                t[0] = (v as u8) ^ 0x80;
            }
            let acc = self.tile::<NB, 1>(b0, xt1);
            self.rq.row(acc[0].as_flattened(), c0, &mut o[c0..c1]);
        }
    }

    /// The register block: `P` pixels × `NB` blocks of 8 output channels, reduced over `cin`.
    #[inline(always)]
    fn tile<const NB: usize, const P: usize>(
        &self,
        b0: usize,
        xt: &[[u8; P]],
    ) -> [[[i32; LANES]; NB]; P] {
        let mut acc = [[[0i32; LANES]; NB]; P];
        let (lo, hi) = (b0 * LANES, (b0 + NB) * LANES);
        for (wrow, xr) in self.wt.chunks_exact(self.cp).zip(xt) {
            let wr = &wrow[lo..hi];
            for (a, &xv) in acc.iter_mut().zip(xr) {
                let xv = i32::from(xv);
                for (ab, wb) in a.iter_mut().zip(wr.chunks_exact(LANES)) {
                    for (l, &wv) in ab.iter_mut().zip(wb) {
                        *l = l.wrapping_add(i32::from(wv) * xv);
                    }
                }
            }
        }
        acc
    }
}

/// [`ops::depthwise3x3`] on wide SIMD: per output pixel a contiguous pass over channels, nine
/// taps per pass, the zero point folded into the bias for interior pixels (biased activations),
/// the border pixels accumulated as the reference does; requantised over the pixel's channels.
/// (A whole-row variant with staged, padded tap rows measured no faster at the reference
/// network's 4, 16 and 48 channels.)
pub fn depthwise3x3(
    src: &[i8],
    s: Shape,
    out: &mut [i8],
    layer: &Layer<'_>,
) -> Result<Shape, KernelError> {
    let c = s.c;
    let wlen = c.checked_mul(9).ok_or(KernelError)?;
    let os = ops::check_3x3(src, s.w * c, s, out, c, wlen, layer)?;
    let w = &layer.weights[..9 * c];
    let zp = layer.in_zp;
    let fold = zp.wrapping_add(128);
    let wsum = |ch: usize| (0..9).fold(0i32, |t, k| t.wrapping_add(w8(w[k * c + ch])));
    let Some(rq) = Requant::new(layer, c, fold, wsum) else {
        return fast::depthwise3x3_mcu(src, s, out, layer);
    };
    // The border path accumulates `bias + Σ w·(x − z)` (no fold); `rq.row` adds `fb`, so it
    // gets `bias − fb` added back first.
    let mut unfold = [0i32; MAX_WIDE_CHANNELS];
    for (ch, u) in unfold[..c].iter_mut().enumerate() {
        *u = layer.channels.get(ch).0.wrapping_sub(rq.fb[ch]);
    }
    let mut acc = [0i32; MAX_WIDE_CHANNELS];
    let acc = &mut acc[..c];
    let st = layer.stride;
    let row = s.w * c;
    let (w0, w1, w2, w3, w4, w5, w6, w7, w8_) = (
        &w[..c],
        &w[c..2 * c],
        &w[2 * c..3 * c],
        &w[3 * c..4 * c],
        &w[4 * c..5 * c],
        &w[5 * c..6 * c],
        &w[6 * c..7 * c],
        &w[7 * c..8 * c],
        &w[8 * c..9 * c],
    );
    for oy in 0..os.h {
        let y_inside = oy * st >= 1 && oy * st + 1 < s.h;
        for ox in 0..os.w {
            let o = &mut out[(oy * os.w + ox) * c..(oy * os.w + ox + 1) * c];
            if y_inside && ox * st >= 1 && ox * st + 1 < s.w {
                let b0 = (oy * st - 1) * row + (ox * st - 1) * c;
                let r0 = &src[b0..b0 + 3 * c];
                let r1 = &src[b0 + row..b0 + row + 3 * c];
                let r2 = &src[b0 + 2 * row..b0 + 2 * row + 3 * c];
                let (x0, x1, x2) = (&r0[..c], &r0[c..2 * c], &r0[2 * c..3 * c]);
                let (x3, x4, x5) = (&r1[..c], &r1[c..2 * c], &r1[2 * c..3 * c]);
                let (x6, x7, x8) = (&r2[..c], &r2[c..2 * c], &r2[2 * c..3 * c]);
                for (ch, a) in acc.iter_mut().enumerate() {
                    let t = |x: &[i8], w: &[u8]| w8(w[ch]) * biased(x[ch]);
                    *a = (t(x0, w0) + t(x1, w1) + t(x2, w2))
                        + (t(x3, w3) + t(x4, w4) + t(x5, w5))
                        + (t(x6, w6) + t(x7, w7) + t(x8, w8_));
                }
                rq.row(acc, 0, o);
                continue;
            }
            acc.copy_from_slice(&unfold[..c]);
            for ky in 0..3 {
                let iy = (oy * st + ky) as isize - 1;
                if iy < 0 || iy >= s.h as isize {
                    continue;
                }
                for kx in 0..3 {
                    let ix = (ox * st + kx) as isize - 1;
                    if ix < 0 || ix >= s.w as isize {
                        continue;
                    }
                    let base = (iy as usize * s.w + ix as usize) * c;
                    let x = &src[base..base + c];
                    let wk = &w[(ky * 3 + kx) * c..(ky * 3 + kx + 1) * c];
                    for ((a, &xv), &wv) in acc.iter_mut().zip(x).zip(wk) {
                        *a = a.wrapping_add(w8(wv) * (i32::from(xv) - zp));
                    }
                }
            }
            rq.row(acc, 0, o);
        }
    }
    Ok(os)
}

/// Longest stem output row [`conv3x3_image`] takes (Kitti's is 621); longer ones fall back.
pub const MAX_STEM_ROW: usize = 1024;

/// [`ops::conv3x3`] on the one-channel `u8` image (the stem), output pixels in vector lanes:
/// per output row, each input row is split once into the three tap rows (`kx = 0, 1, 2`; for
/// stride 2 the odd and even columns), zero-padded (the image's zero point is 0); then each
/// output channel is nine broadcast weights times contiguous tap rows, requantised over the row,
/// and the channel rows are interleaved into the `h × w × cout` output.
pub fn conv3x3_image(
    src: &[u8],
    row_stride: usize,
    s: Shape,
    out: &mut [i8],
    cout: usize,
    layer: &Layer<'_>,
) -> Result<Shape, KernelError> {
    let os = ops::check_3x3(src, row_stride, s, out, cout, 9 * cout, layer)?;
    if s.c != 1 || layer.in_zp != 0 || cout > MAX_WIDE_CHANNELS || os.w > MAX_STEM_ROW {
        return fast::conv3x3_mcu(src, row_stride, s, out, cout, layer);
    }
    let Some(rq) = Requant::new(layer, cout, 0, |_| 0) else {
        return fast::conv3x3_mcu(src, row_stride, s, out, cout, layer);
    };
    let (ow, st) = (os.w, layer.stride);
    // taps[ky][kx][ox] = image[oy·st + ky − 1][ox·st + kx − 1], 0 outside.
    let mut taps = [[[0u8; MAX_STEM_ROW]; 3]; 3];
    let mut acc = [0i32; MAX_STEM_ROW];
    let mut staged = [[0i8; MAX_STEM_ROW]; 8];
    for oy in 0..os.h {
        for (ky, t) in taps.iter_mut().enumerate() {
            let iy = (oy * st + ky) as isize - 1;
            if iy < 0 || iy >= s.h as isize {
                for r in t.iter_mut() {
                    r[..ow].fill(0);
                }
                continue;
            }
            let row = &src[iy as usize * row_stride..iy as usize * row_stride + s.w];
            split_row(row, st, ow, t);
        }
        let orow = &mut out[oy * ow * cout..(oy + 1) * ow * cout];
        let mut c0 = 0;
        while c0 < cout {
            let nc = (cout - c0).min(staged.len());
            for (k, stage) in staged[..nc].iter_mut().enumerate() {
                let c = c0 + k;
                let w = |t: usize| i32::from(layer.weights[c * 9 + t] as i8);
                let (w0, w1, w2, w3, w4, w5, w6, w7, w8_) =
                    (w(0), w(1), w(2), w(3), w(4), w(5), w(6), w(7), w(8));
                let [[t0, t1, t2], [t3, t4, t5], [t6, t7, t8]] = &taps;
                let (t0, t1, t2) = (&t0[..ow], &t1[..ow], &t2[..ow]);
                let (t3, t4, t5) = (&t3[..ow], &t4[..ow], &t5[..ow]);
                let (t6, t7, t8) = (&t6[..ow], &t7[..ow], &t8[..ow]);
                for (j, a) in acc[..ow].iter_mut().enumerate() {
                    let x = |t: &[u8]| i32::from(t[j]);
                    *a = (w0 * x(t0) + w1 * x(t1) + w2 * x(t2))
                        + (w3 * x(t3) + w4 * x(t4) + w5 * x(t5))
                        + (w6 * x(t6) + w7 * x(t7) + w8_ * x(t8));
                }
                rq.uniform_row(&acc[..ow], c, &mut stage[..ow]);
            }
            for (j, o) in orow.chunks_exact_mut(cout).enumerate() {
                for (k, v) in o[c0..c0 + nc].iter_mut().enumerate() {
                    *v = staged[k][j];
                }
            }
            c0 += nc;
        }
    }
    Ok(os)
}

/// The three tap rows of one image row: `t[kx][ox] = row[ox·st + kx − 1]`, 0 outside.
fn split_row(row: &[u8], st: usize, ow: usize, t: &mut [[u8; MAX_STEM_ROW]; 3]) {
    let w = row.len();
    let [t0, t1, t2] = t;
    if st == 1 {
        // ow == w.
        t1[..w].copy_from_slice(row);
        t0[0] = 0;
        t0[1..w].copy_from_slice(&row[..w - 1]);
        t2[..w - 1].copy_from_slice(&row[1..]);
        t2[w - 1] = 0;
        return;
    }
    // Stride 2: t1 = even columns, t0 = odd columns shifted right by one, t2 = odd columns.
    let half = w / 2;
    for (j, p) in row.chunks_exact(2).enumerate().take(ow) {
        t1[j] = p[0];
        t2[j] = p[1];
    }
    if w % 2 == 1 {
        // ow == half + 1: the last even column exists, its right neighbour does not.
        t1[half] = row[w - 1];
        t2[half] = 0;
    }
    t0[0] = 0;
    t0[1..ow].copy_from_slice(&t2[..ow - 1]);
}

/// [`ops::add`], branchless scalar code (the register-lean kernel on every target): per element
/// two multiply-accumulates and one rounding shift (on ARM: two `mla`, an `add` with a shifted
/// operand, an `asr`).
pub fn add(a: &[i8], b: &[i8], out: &mut [i8], q: &ops::AddQuant) -> Result<(), KernelError> {
    if a.len() != b.len() || a.len() != out.len() {
        return Err(KernelError);
    }
    let k = AddK::new(q);
    for ((o, &x), &y) in out.iter_mut().zip(a).zip(b) {
        *o = k.one(x, y);
    }
    Ok(())
}

/// [`ops::add_in_place`], as [`add`].
pub fn add_in_place(a: &mut [i8], b: &[i8], q: &ops::AddQuant) -> Result<(), KernelError> {
    if a.len() != b.len() {
        return Err(KernelError);
    }
    let k = AddK::new(q);
    for (x, &y) in a.iter_mut().zip(b) {
        *x = k.one(*x, y);
    }
    Ok(())
}

/// [`ops::AddQuant`] prepared. With `acc = (x − z_a)·a_k + (y − z_b)·b_k` (the zero points
/// folded into `c0`), [`super::quant::shift_round`] is `⌊(acc + 2^(s−1)) / 2^s⌋` for `s > 0` (an
/// arithmetic shift) and `acc` itself for `s = 0`. The output zero point rides in the rounding
/// constant as `zp · 2^s` (a multiple of `2^s`, so the floor is unchanged) where that cannot
/// overflow.
struct AddK {
    ak: i32,
    bk: i32,
    c0: i32,
    /// `2^(s−1)`, plus `zp · 2^s` when folded.
    half_zp: i32,
    /// The zero point when not folded, else 0.
    zp: i32,
    s: u32,
    lo: i32,
    up: i32,
}

impl AddK {
    fn new(q: &ops::AddQuant) -> Self {
        let (ak, bk) = (i32::from(q.a_k), i32::from(q.b_k));
        let s = u32::from(q.shift.min(super::quant::MAX_ADD_SHIFT));
        let zp = i32::from(q.out.zero_point);
        // |acc| < 2²⁴, 2^(s−1) ≤ 2²⁹ and, folded (s ≤ 22), |zp · 2^s| ≤ 2²⁹: no overflow.
        let fold = s <= 22;
        Self {
            ak,
            bk,
            c0: -(i32::from(q.a_zp) * ak + i32::from(q.b_zp) * bk),
            half_zp: ((1 << s) >> 1) + if fold { zp << s } else { 0 },
            zp: if fold { 0 } else { zp },
            s,
            lo: i32::from(q.out.lo),
            up: i32::from(q.out.hi),
        }
    }

    #[inline(always)]
    fn one(&self, x: i8, y: i8) -> i8 {
        let acc = i32::from(x) * self.ak + (i32::from(y) * self.bk + self.c0);
        let v = ((acc + self.half_zp) >> self.s) + self.zp;
        v.max(self.lo).min(self.up) as i8
    }
}

#[cfg(test)]
mod tests {
    use super::super::quant;
    use super::*;
    use proptest::prelude::*;

    proptest! {
        #[test]
        fn branchless_requantize_is_the_rule(x in any::<i32>(), mantissa in quant::MIN_MANTISSA..=i32::MAX, shift in quant::MIN_SHIFT..=quant::MAX_SHIFT) {
            let m = Multiplier::new(mantissa, shift).unwrap();
            let s = s_of(m);
            prop_assert_eq!(rq_any(x, mantissa as u32, s), quant::requantize(x, m));
            if s >= 32 {
                prop_assert_eq!(rq_hi(x, mantissa as u32, s - 32), quant::requantize(x, m));
                prop_assert_eq!(rq_hi_s(x, mantissa, 1 << (s - 32), s - 31), quant::requantize(x, m));
            }
        }
    }

    #[test]
    fn branchless_requantize_at_the_edges() {
        for shift in quant::MIN_SHIFT..=quant::MAX_SHIFT {
            for mantissa in [quant::MIN_MANTISSA, quant::MIN_MANTISSA + 1, i32::MAX] {
                let m = Multiplier::new(mantissa, shift).unwrap();
                let s = s_of(m);
                for x in [
                    0,
                    1,
                    -1,
                    3,
                    -3,
                    1 << 20,
                    -(1 << 20),
                    i32::MAX,
                    i32::MIN,
                    i32::MIN + 1,
                ] {
                    assert_eq!(rq_any(x, mantissa as u32, s), quant::requantize(x, m));
                    if s >= 32 {
                        assert_eq!(rq_hi(x, mantissa as u32, s - 32), quant::requantize(x, m));
                        assert_eq!(
                            rq_hi_s(x, mantissa, 1 << (s - 32), s - 31),
                            quant::requantize(x, m)
                        );
                    }
                }
            }
        }
        // Exact ties: with the mantissa 2³⁰, `x = ±3·2^j` puts `x·m` on an odd multiple of
        // `2^(s−1)` for `s = j + 31`, where rounding half up and half away from zero differ.
        for j in 1..=30u32 {
            let s = j + 31;
            let Some(m) = Multiplier::new(quant::MIN_MANTISSA, (30 - s as i32) as i8) else {
                continue;
            };
            for x in [
                3i32 << j.min(29),
                -(3i32 << j.min(29)),
                1 << j.min(30),
                -(1 << j.min(30)),
            ] {
                let want = quant::requantize(x, m);
                assert_eq!(rq_hi(x, m.mantissa as u32, s - 32), want, "x {x}, s {s}");
                assert_eq!(
                    rq_hi_s(x, m.mantissa, 1 << (s - 32), s - 31),
                    want,
                    "x {x}, s {s}"
                );
            }
        }
    }
}
