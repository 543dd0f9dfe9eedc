//! Kernels for x86-64 built with AVX2 (the host's x86-64-v3 build), bit-identical to the
//! references in [`super::ops`]; written with explicit 256-bit instructions through
//! `safe_arch` (safe wrappers over `core::arch`, compiled only where the target has the
//! feature), because LLVM does not form the pair-summing `vpmaddwd` from portable code.
//!
//! Every product is one lane of `vpmaddwd` (`i16 × i16`, adjacent pairs summed into an `i32`),
//! exact for any int8 operands, with both halves of each lane used:
//! - **pointwise**: a lane holds an output channel, its pair two input channels
//!   (`[cin/2][cout]` weight vectors built once per call); each pixel's input pair is one
//!   broadcast `i32`, and `P × NB` accumulators stay in registers over the reduction;
//! - **depthwise**: a lane holds a `(pixel, channel)` of a flattened output row, its pair two
//!   taps. At stride 1 the input rows are staged once as `i16` rows (padded by a pixel of zero
//!   point, so border pixels need no special case) and the pairs formed in registers by
//!   `vpunpck{l,h}wd` of the row and the row one pixel on; two output rows are computed a pass
//!   over their four input rows, every piece loaded serving both, and the third tap column is
//!   paired vertically (the rows' 18 taps in ten `vpmaddwd` per eight lanes, not twelve). At
//!   stride 2 the rows are staged as pair rows straight from the tensor's odd and even columns
//!   (tap rows interleaved bytewise, then sign-extended), so the taps of consecutive outputs are
//!   contiguous: four pairs and one tap paired with zero;
//! - **projection + residual add**: a pointwise layer whose output only feeds the in-place add
//!   onto a skip input is run with the add applied to each packed 32-byte piece before it is
//!   stored (over the skip input), so the projection is never written nor re-read;
//! - **residual add**: a lane holds an output, its pair the two input bytes, against the pair of
//!   the add's integer factors (one `vpmaddwd` per eight sums, one add of the zero points and
//!   the rounding term, one shift);
//! - **stem** (the one-channel `u8` image, four output channels): a lane holds an output pixel,
//!   its pair two taps; the four channel vectors are transposed into `h × w × 4` bytes. At
//!   stride 2 the image rows are staged as `i16` rows, whose lanes are already the horizontal
//!   tap pairs ([`Stem::run_s2`]);
//! - **head** (3×3 to a few channels): a lane holds two input channels of one tap of an output
//!   pixel, the eight lanes of each output summed across at the end; with eight channels in,
//!   from `i16` rows, two outputs a pass sharing their two loads per row ([`Head::run8`]).
//!
//! The activation zero point is folded into the bias (`bias − z·Σw`, wrapping `i32`, exact).
//! Requantisation is [`super::quant::requantize`] for multipliers `M < 1/4` (`s ≥ 32`, every
//! channel of a quantised network: see `super::wide::rq_hi`) on eight lanes at a time, in one of
//! two forms chosen per layer: where every channel's multiplier has a [`Narrow`] form for its
//! accumulator bound (the exporter's multipliers, [`Multiplier::for_bound`]), three instructions
//! with a 32-bit product of the bare sum of products (`vpmulld`; one add of `fb·mant`, the
//! rounding term and the output zero point, folded into one constant; `vpsravd`), so the bias is
//! never added; otherwise the bias, then seven from the signed 64-bit products of the Q31
//! mantissa (`vpmuldq` twice, the high words blended, the rounding add and shift). A layer
//! with a larger multiplier, a channel count these kernels do not cover, or rows wider than the
//! stack buffers goes to [`super::wide`] (each kernel returns `None` then).
//!
//! Stack per call (host only; this module is not compiled for the Cortex-M7): the depthwise
//! staging is sized to the row in three classes, at most ≈ 97 KiB for Kitti-width rows
//! (stride 1: four 8 KiB-lane `i16` rows; stride 2: three `i32` pair rows);
//! the 3×3 head ≈ 35 KiB (13 KiB with eight channels in), the stem ≈ 13 KiB, pointwise
//! ≈ 13 KiB. No buffer lives across calls.

use safe_arch::*;

use super::ops::{self, w8, KernelError, Layer, Shape};
use super::quant::{self, Multiplier, Narrow};

/// Widest layer (channels in or out) these kernels take.
pub const MAX_CHANNELS: usize = 64;
/// Largest padded, staged input row of a depthwise layer, bytes (`(w + 2) · c`; Kitti's widest
/// is 7 584).
pub const MAX_ROW_BYTES: usize = 8192;
/// Longest stem output row (Kitti's is 621).
pub const MAX_STEM_ROW: usize = 1024;
/// Bytes of slack after a staged row: the last 16-lane chunk may read past the row's end.
const SLACK: usize = 64;

const MAX_VECS: usize = MAX_CHANNELS / 8;
/// Largest pointwise weight table, vectors: `⌈cin/2⌉ · cout/8`.
const MAX_PW_VECS: usize = MAX_CHANNELS / 2 * MAX_VECS;

/// Eight-lane requantisation parameters: folded bias, Q31 mantissa, the mantissa of the
/// neighbouring lane (for the odd lanes' `vpmuldq`), and the rounding as one add and shift of
/// the product's high word: `rnd = 2^sh`, `sh1 = sh + 1` with `sh = s − 32`. For a narrow layer
/// ([`Narrow`]): `fb` zero (a kernel starts its sums at [`Self::start`]), the narrow mantissa,
/// `rnd = fb·mant + 2^(k−1) + z·2^k` (wrapping: the folded bias and the output zero point in the
/// rounding term, [`Narrow::requantize_plus`]) and `sh1 = k`; `mant_sw` unused.
#[derive(Clone, Copy)]
struct RqV {
    fb: m256i,
    mant: m256i,
    mant_sw: m256i,
    rnd: m256i,
    sh1: m256i,
}

impl RqV {
    /// Where a kernel starts its sums of products: the folded bias, or, narrow (`N`), zero (the
    /// bias rides in the rounding term). A constant zero, so the compiler drops the add.
    #[inline(always)]
    fn start<const N: bool>(&self) -> m256i {
        if N {
            zeroed_m256i()
        } else {
            self.fb
        }
    }

    fn zero() -> Self {
        Self {
            fb: zeroed_m256i(),
            mant: zeroed_m256i(),
            mant_sw: zeroed_m256i(),
            rnd: zeroed_m256i(),
            sh1: zeroed_m256i(),
        }
    }
}

fn s_of(m: Multiplier) -> i32 {
    30 - i32::from(m.shift)
}

/// Whether every channel's multiplier is below 1/4 (`s ≥ 32`).
fn all_hi(layer: &Layer<'_>, n: usize) -> bool {
    n <= MAX_CHANNELS
        && layer.channels.len() == n
        && (0..n).all(|c| s_of(layer.channels.get(c).1) >= 32)
}

/// Every channel's narrow multiplier ([`Narrow`]); the exporter chooses such multipliers
/// ([`Multiplier::for_bound`]), and a layer with one for each channel is requantised with
/// 32-bit products.
type Narrows = [Narrow; MAX_CHANNELS];

/// A layer's per-channel requantisation, from one pass over each channel's weights: the bias
/// with the input zero point folded in (`bias − z·Σw`, wrapping `i32`, exact), and the narrow
/// multipliers if every channel has one for its accumulator bound ([`quant::acc_bound`]).
struct Prep {
    fb: [i32; MAX_CHANNELS],
    nar: Option<Narrows>,
}

impl Prep {
    /// The `n ≤ MAX_CHANNELS` output channels of a layer with `per` weights each, laid out
    /// `[c][per]` (pointwise, 3×3 convolution) or, `depthwise`, `[per][c]`; inputs of magnitude
    /// `≤ x_max`.
    fn new(layer: &Layer<'_>, n: usize, per: usize, depthwise: bool, x_max: u64) -> Self {
        let w = layer.weights;
        let zp = layer.in_zp;
        let n = n.min(MAX_CHANNELS);
        let (mut sum, mut abs) = ([0i32; MAX_CHANNELS], [0u32; MAX_CHANNELS]);
        if depthwise {
            for tap in w.chunks_exact(n).take(per) {
                for ((s, a), &v) in sum.iter_mut().zip(abs.iter_mut()).zip(tap) {
                    *s += i32::from(v as i8);
                    *a += u32::from((v as i8).unsigned_abs());
                }
            }
        } else {
            for ((s, a), row) in sum
                .iter_mut()
                .zip(abs.iter_mut())
                .zip(w.chunks_exact(per))
                .take(n)
            {
                for &v in row {
                    *s += i32::from(v as i8);
                    *a += u32::from((v as i8).unsigned_abs());
                }
            }
        }
        let mut fb = [0i32; MAX_CHANNELS];
        let mut nar = [Narrow { mant: 0, k: 1 }; MAX_CHANNELS];
        let mut all = true;
        for c in 0..n {
            let (bias, m) = layer.channels.get(c);
            fb[c] = bias.wrapping_sub(zp.wrapping_mul(sum[c]));
            let b = quant::acc_bound_of_sums(bias, zp, i64::from(sum[c]), u64::from(abs[c]), x_max);
            match quant::narrow(m, b) {
                Some(v) => nar[c] = v,
                None => all = false,
            }
        }
        Self {
            fb,
            nar: all.then_some(nar),
        }
    }
}

/// Whether a layer's channels all have narrow multipliers, by the kernels' own test (arguments
/// as [`Prep::new`]).
#[cfg(test)]
pub(crate) fn layer_narrows(
    layer: &Layer<'_>,
    n: usize,
    per: usize,
    depthwise: bool,
    x_max: u64,
) -> Option<()> {
    Prep::new(layer, n, per, depthwise, x_max).nar.map(|_| ())
}

/// The parameters of eight lanes, lane `l` carrying channel `ch(l)`; with narrow multipliers,
/// of the narrow requantisation (and the layer's output zero point folded in).
fn rq_lanes(layer: &Layer<'_>, prep: &Prep, ch: impl Fn(usize) -> usize) -> RqV {
    let (mut b, mut m, mut ms, mut s) = ([0i32; 8], [0i32; 8], [0i32; 8], [0i32; 8]);
    let z = i32::from(layer.out.zero_point);
    let mut rnd = [0i32; 8];
    for l in 0..8 {
        let c = ch(l) % MAX_CHANNELS;
        if let Some(nv) = &prep.nar {
            let n = nv[c];
            m[l] = n.mant;
            s[l] = n.k as i32;
            rnd[l] = prep.fb[c].wrapping_mul(n.mant).wrapping_add(n.rounding(z));
        } else {
            b[l] = prep.fb[c];
            let (_, mc) = layer.channels.get(c);
            let (_, mn) = layer.channels.get(ch(l ^ 1));
            m[l] = mc.mantissa;
            ms[l] = mn.mantissa;
            s[l] = s_of(mc) - 32 + 1;
            rnd[l] = 1i32 << (s[l] - 1);
        }
    }
    RqV {
        fb: m256i::from(b),
        mant: m256i::from(m),
        mant_sw: m256i::from(ms),
        rnd: m256i::from(rnd),
        sh1: m256i::from(s),
    }
}

/// Runs `$body` with the constant `$r` set to `$nar`: the kernel instance requantising narrow
/// (`true`) or from the Q31 mantissa (`false`, see [`rq`]).
macro_rules! with_rq {
    ($nar:expr, $r:ident => $body:expr) => {
        if $nar {
            const $r: bool = true;
            $body
        } else {
            const $r: bool = false;
            $body
        }
    };
}

/// Eight lanes requantised (`acc` summed from [`RqV::start`]): `N`, a narrow layer, by
/// [`Narrow::requantize_plus`] with the bias and the output zero point in the rounding term;
/// otherwise `super::wide::rq_hi` on the signed products (the zero point added by
/// [`Out::pack4`]).
#[inline(always)]
fn rq<const N: bool>(acc: m256i, r: &RqV) -> m256i {
    if N {
        // |(acc + fb)·mant + rnd| < 2³¹ (the narrow bound): the low words, wrapping, are exact.
        let p = mul_i32_keep_low_m256i(acc, r.mant);
        return shr_each_i32_m256i(add_i32_m256i(p, r.rnd), r.sh1);
    }
    // Signed 64-bit products of the even lanes, then of the odd ones moved down; their high
    // words (`|h| < 2³⁰`) side by side.
    let pe = mul_i64_low_bits_m256i(acc, r.mant);
    let po = mul_i64_low_bits_m256i(shr_imm_u64_m256i::<32>(acc), r.mant_sw);
    let hi = blend_imm_i32_m256i::<0b1010_1010>(shr_imm_u64_m256i::<32>(pe), po);
    // `rnd ≤ 2²⁹`: no overflow; `sh1 ≤ 30`.
    shr_each_i32_m256i(add_i32_m256i(hi, r.rnd), r.sh1)
}

/// Output zero point and clamp, splatted.
#[derive(Clone, Copy)]
struct Out {
    zp: m256i,
    lo: m256i,
    hi: m256i,
    /// The clamp is the whole `i8` range (a linear output, or a ReLU/ReLU6 whose zero point is
    /// −128 and whose 6 lies at or past 127: every layer the exporter writes), which the
    /// saturating packs already apply, so [`Self::clamp`] is nothing.
    full: bool,
}

impl Out {
    fn new(layer: &Layer<'_>) -> Self {
        Self::of(&layer.out)
    }

    fn of(q: &ops::OutQuant) -> Self {
        Self {
            zp: set_splat_i16_m256i(i16::from(q.zero_point)),
            lo: set_splat_i8_m256i(q.lo),
            hi: set_splat_i8_m256i(q.hi),
            full: q.lo == i8::MIN && q.hi == i8::MAX,
        }
    }

    /// The activation clamp of packed bytes (a predictable branch, which costs no vector
    /// instruction, where the two it skips would).
    #[inline(always)]
    fn clamp(&self, x: m256i) -> m256i {
        if self.full {
            x
        } else {
            min_i8_m256i(max_i8_m256i(x, self.lo), self.hi)
        }
    }

    /// Four vectors of requantised `i32` → 32 bytes `a0‥7 b0‥7 c0‥7 d0‥7`, zero point added
    /// (`N`: already in them) and clamped. `|q| < 2³¹`, so the saturating packs only move values
    /// already outside the clamp, which then lands them on the same bound as the reference's
    /// `i32` clamp.
    #[inline(always)]
    fn pack4<const N: bool>(&self, a: m256i, b: m256i, c: m256i, d: m256i) -> m256i {
        self.pack_in::<N>(a, b, c, d, [0, 4, 1, 5, 2, 6, 3, 7])
    }

    /// The halves ([`half_lane`]) of two 16-lane chunks a and b, requantised `i32` → 32 bytes
    /// `a0‥15 b0‥15`, as [`Self::pack4`]. Per 128-bit half, the halves' low (high) four lanes
    /// are chunk lanes 0‥7 (8‥15).
    #[inline(always)]
    fn pack_halves<const N: bool>(&self, a0: m256i, a1: m256i, b0: m256i, b1: m256i) -> m256i {
        self.pack_in::<N>(a0, a1, b0, b1, [0, 1, 4, 5, 2, 3, 6, 7])
    }

    /// [`Self::pack4`]'s packs and clamp, the packed dwords put in the order `perm`.
    #[inline(always)]
    fn pack_in<const N: bool>(
        &self,
        a: m256i,
        b: m256i,
        c: m256i,
        d: m256i,
        perm: [i32; 8],
    ) -> m256i {
        let (ab, cd) = (pack_i32_to_i16_m256i(a, b), pack_i32_to_i16_m256i(c, d));
        let (ab, cd) = if N {
            (ab, cd)
        } else {
            (
                add_saturating_i16_m256i(ab, self.zp),
                add_saturating_i16_m256i(cd, self.zp),
            )
        };
        let x = pack_i16_to_i8_m256i(ab, cd);
        self.clamp(shuffle_av_i32_all_m256i(x, m256i::from(perm)))
    }

    /// Two vectors of requantised `i32` → 16 bytes `a0‥7 b0‥7`: the first half of
    /// [`Self::pack4`] of `a, b, a, b`.
    #[inline(always)]
    fn pack2<const N: bool>(&self, a: m256i, b: m256i) -> m128i {
        extract_m128i_m256i::<0>(self.pack4::<N>(a, b, a, b))
    }
}

#[inline(always)]
fn ld128(s: &[i8], at: usize) -> m128i {
    match s.get(at..at + 16).map(<&[i8; 16]>::try_from) {
        Some(Ok(a)) => m128i::from(*a),
        // Unreachable: every caller's slices were checked (or padded) for the reads it makes.
        _ => zeroed_m128i(),
    }
}

#[inline(always)]
fn ld128u(s: &[u8], at: usize) -> m128i {
    match s.get(at..at + 16).map(<&[u8; 16]>::try_from) {
        Some(Ok(a)) => m128i::from(*a),
        _ => zeroed_m128i(),
    }
}

/// Stores the first `n ≤ 32` bytes of `v` at `o[at..]`.
#[inline(always)]
fn store(o: &mut [i8], at: usize, n: usize, v: m256i) {
    if n == 32 {
        if let Some(Ok(d)) = o.get_mut(at..at + 32).map(<&mut [i8; 32]>::try_from) {
            store_unaligned_m256i(d, v);
            return;
        }
    }
    let t: [i8; 32] = v.into();
    // Constant lengths for the common cases, so these are single moves, not `memcpy` calls.
    match (n, o.get_mut(at..at + n)) {
        (16, Some(d)) => d.copy_from_slice(&t[..16]),
        (8, Some(d)) => d.copy_from_slice(&t[..8]),
        (_, Some(d)) => d.copy_from_slice(&t[..n]),
        (_, None) => {}
    }
}

/// An `i16` pair as one `i32` lane (`a` low, `b` high).
fn pair(a: i32, b: i32) -> i32 {
    ((a as u16 as u32) | ((b as u16 as u32) << 16)) as i32
}

fn ok<T>(r: Result<T, KernelError>) -> Result<T, Option<Result<T, KernelError>>> {
    r.map_err(|e| Some(Err(e)))
}

// ------------------------------------------------------------------------------------------
// Pointwise.

/// Bytes `src` (whole pixels of an even channel count) sign-extended into `i16` pairs, one
/// pair per `i32` of `dst`.
#[inline(always)]
fn stage_pairs(dst: &mut [i32], src: &[i8]) {
    let (src16, rest) = src.as_chunks::<16>();
    let (head, tail) = dst.split_at_mut((src16.len() * 8).min(dst.len()));
    for (d, s) in head.as_chunks_mut::<8>().0.iter_mut().zip(src16) {
        let d: &mut [i8; 32] = bytemuck::cast_mut(d);
        store_unaligned_m256i(d, convert_to_i16_m256i_from_i8_m128i(m128i::from(*s)));
    }
    for (d, v) in tail.iter_mut().zip(rest.as_chunks::<2>().0) {
        *d = pair(i32::from(v[0]), i32::from(v[1]));
    }
}

/// [`ops::pointwise`] with AVX2 (see the module docs); `None` when the layer is not covered.
pub fn pointwise(
    src: &[i8],
    s: Shape,
    out: &mut [i8],
    cout: usize,
    layer: &Layer<'_>,
) -> Option<Result<Shape, KernelError>> {
    pointwise_impl(src, s, out, cout, layer, None)
}

/// `add_in_place(acc, pointwise(src))` fused (the residual add of an inverted residual block,
/// which the planner runs in place over its skip input `acc`): each 32-byte piece of the
/// projection is added to `acc` in registers and stored there, and the projection itself is
/// never written. The same bytes as [`ops::pointwise`] then [`ops::add_in_place`]`(acc, ·, q)`;
/// `None` when either kernel is not covered (the caller then runs them apart).
pub fn pointwise_add(
    src: &[i8],
    s: Shape,
    acc: &mut [i8],
    cout: usize,
    layer: &Layer<'_>,
    q: &ops::AddQuant,
) -> Option<Result<Shape, KernelError>> {
    let k = AddV::new(q);
    if acc.len() != s.h.checked_mul(s.w)?.checked_mul(cout)? {
        return Some(Err(KernelError));
    }
    pointwise_impl(src, s, acc, cout, layer, Some(k))
}

fn pointwise_impl(
    src: &[i8],
    s: Shape,
    out: &mut [i8],
    cout: usize,
    layer: &Layer<'_>,
    res: Option<AddV>,
) -> Option<Result<Shape, KernelError>> {
    let os = match ok(ops::check_pointwise(src.len(), s, out.len(), cout, layer)) {
        Ok(os) => os,
        Err(e) => return e,
    };
    let cin = s.c;
    let kp = cin.div_ceil(2);
    let nb = cout / 8;
    if !cout.is_multiple_of(8) || cout > MAX_CHANNELS || cin > MAX_CHANNELS || !all_hi(layer, cout)
    {
        return None;
    }
    let w = layer.weights;
    let prep = Prep::new(layer, cout, cin, false, quant::X_MAX_I8);
    let nar = prep.nar.is_some();
    let mut rqs = [RqV::zero(); MAX_VECS];
    for (j, r) in rqs[..nb].iter_mut().enumerate() {
        *r = rq_lanes(layer, &prep, |l| 8 * j + l);
    }
    // wv[k·nb + j], lane l: (w[8j + l][2k], w[8j + l][2k + 1]), built channel by channel; only
    // for the channel counts without a constant-size tile (those build their blocks' weights
    // straight from the layer, `Pw::block_weights`).
    let mut lanes;
    let wv: &[[i32; 8]] = if const_tile(cin) {
        &[]
    } else {
        lanes = [[0i32; 8]; MAX_PW_VECS];
        for (co, row) in w.chunks_exact(cin).take(cout).enumerate() {
            let (j, l) = (co / 8, co % 8);
            for (k, pr) in row.chunks(2).enumerate() {
                let b = pr.get(1).map_or(0, |&v| w8(v));
                if let Some(d) = lanes.get_mut(k * nb + j) {
                    d[l] = pair(w8(pr[0]), b);
                }
            }
        }
        &lanes[..kp * nb]
    };
    let n = s.h * s.w;
    let out = &mut out[..n * cout];
    let fused = res.is_some();
    with_rq!(nar, R => {
        let g = |res| Pw::<R, false> {
            res,
            src: &src[..n * cin],
            cin,
            kp,
            nb,
            cout,
            w,
            wv,
            rq: &rqs,
            out: Out::new(layer),
        };
        if fused {
            g(res).fused().run_all(out)
        } else {
            g(None).run_all(out)
        }
    });
    Some(Ok(os))
}

/// Whether [`Pw::run`] has a constant-size tile for `cin` input channels.
fn const_tile(cin: usize) -> bool {
    matches!(cin, 4 | 8 | 16 | 32 | 48 | 64)
}

/// A pointwise layer prepared for [`pointwise_impl`]; `N`: requantised narrow ([`rq`]); `F`:
/// the residual add fused into the stores (`res` is `Some`), a constant so that the plain
/// layer's loops carry no branch on it.
struct Pw<'a, const N: bool, const F: bool> {
    /// The residual add fused into the stores, if any: `out` holds the skip input `a`, and each
    /// piece `v` of the projection is stored as `a + v`.
    res: Option<AddV>,
    src: &'a [i8],
    cin: usize,
    kp: usize,
    nb: usize,
    cout: usize,
    /// The layer's weights, `[cout][cin]`.
    w: &'a [u8],
    /// For `cin` without a constant-size tile ([`const_tile`]), the weight vectors, `[i32; 8]`
    /// pairs (loaded as they are used).
    wv: &'a [[i32; 8]],
    rq: &'a [RqV; MAX_VECS],
    out: Out,
}

impl<'a, const N: bool> Pw<'a, N, false> {
    /// The same layer with the residual add fused (`F`).
    fn fused(self) -> Pw<'a, N, true> {
        Pw {
            res: self.res,
            src: self.src,
            cin: self.cin,
            kp: self.kp,
            nb: self.nb,
            cout: self.cout,
            w: self.w,
            wv: self.wv,
            rq: self.rq,
            out: self.out,
        }
    }
}

impl<const N: bool, const F: bool> Pw<'_, N, F> {
    /// Every output block of every pixel, in register tiles sized to the blocks left.
    fn run_all(&self, out: &mut [i8]) {
        let g = self;
        let nb = self.nb;
        let mut b0 = 0;
        while b0 < nb {
            let left = nb - b0;
            b0 += match left {
                // Accumulators P·NB, plus NB weights (shared by the P pixels) and a broadcast,
                // within AVX2's sixteen registers (a spilling tile measured 1.5× slower).
                // Six blocks (48 channels) as one pixel-wide tile: each pixel's outputs are then a
                // 32- and a 16-byte store, where two 3 × 2 tiles stored two 24-byte pieces each
                // (37.4 against 39.2 µs for the Qvga expansion; 6 × 2 measured 42 µs). Two blocks
                // (the projection) as six pixels: each weight pair loaded serves six (48→16 with
                // the add at 80×60: 76.3 µs with four pixels, 71.5 with six).
                6 => g.run::<6, 1>(b0, out),
                7.. => g.run::<3, 2>(b0, out),
                4 | 5 => g.run::<4, 2>(b0, out),
                3 => g.run::<3, 3>(b0, out),
                2 => g.run::<2, 6>(b0, out),
                _ => g.run::<1, 8>(b0, out),
            };
        }
    }

    /// Output blocks `b0 .. b0 + NB` of every pixel, `P` pixels per register tile; returns `NB`.
    /// The channel counts of [`const_tile`] take `run_k`.
    fn run<const NB: usize, const P: usize>(&self, b0: usize, out: &mut [i8]) -> usize {
        // The network's channel counts get a tile whose pair count is a constant: every index
        // of the reduction is then fixed, with no bounds check or reloaded base in the loop.
        match self.cin {
            4 => self.run_k::<NB, P, 2>(b0, out),
            8 => self.run_k::<NB, P, 4>(b0, out),
            16 => self.run_k::<NB, P, 8>(b0, out),
            32 => self.run_k::<NB, P, 16>(b0, out),
            48 => self.run_k::<NB, P, 24>(b0, out),
            64 => self.run_k::<NB, P, 32>(b0, out),
            _ => self.run_any::<NB, P>(b0, out),
        }
        NB
    }

    /// [`Self::run`] for `cin = 2·KP`.
    fn run_k<const NB: usize, const P: usize, const KP: usize>(&self, b0: usize, out: &mut [i8]) {
        let wb = self.block_weights::<NB, KP>(b0);
        let cin = 2 * KP;
        // Pixels are staged (sign-extended into pairs) a block at a time, ahead of the tiles
        // that read them: a tile's broadcasts then never wait on its own staging stores.
        const BLOCK: usize = 32;
        let mut xs = [[0i32; KP]; BLOCK];
        let mut p0 = 0;
        // Whole tiles a block (the last block may end in single pixels).
        let block = BLOCK / P * P;
        for blk in self.src.chunks(block * cin) {
            let n = blk.len() / cin;
            stage_pairs(xs.as_flattened_mut(), blk);
            // Through memory: without the barrier LLVM forwards the stores above into one
            // `vpermd` per broadcast (a shuffle-port instruction), where a broadcast from memory
            // is a plain load.
            let xb = core::hint::black_box(&xs);
            let mut tiles = xb[..n].chunks_exact(P);
            for t in tiles.by_ref() {
                let q = self.tile_k::<NB, P, KP>(&wb, t, b0);
                self.emit::<NB, P>(&q, b0, p0, out);
                p0 += P;
            }
            for t in tiles.remainder().chunks_exact(1) {
                let q = self.tile_k::<NB, 1, KP>(&wb, t, b0);
                self.emit::<NB, 1>(&q, b0, p0, out);
                p0 += 1;
            }
        }
    }

    /// The weights of output blocks `b0 .. b0 + NB` (`cin = 2·KP`), contiguous: `wb[k][j]`, lane
    /// `l` = `(w[co][2k], w[co][2k + 1])` for channel `co = 8(b0 + j) + l`.
    #[inline(always)]
    fn block_weights<const NB: usize, const KP: usize>(&self, b0: usize) -> [[m256i; NB]; KP] {
        let mut t = [[[0i32; 8]; NB]; KP];
        for j in 0..NB {
            for l in 0..8 {
                let co = 8 * (b0 + j) + l;
                let Some(row) = self.w.get(co * 2 * KP..(co + 1) * 2 * KP) else {
                    continue;
                };
                for (tk, p) in t.iter_mut().zip(row.as_chunks::<2>().0) {
                    tk[j][l] = pair(w8(p[0]), w8(p[1]));
                }
            }
        }
        t.map(|r| r.map(m256i::from))
    }

    /// The requantised outputs of `P` pixels (`xs`: their staged pairs).
    #[inline(always)]
    fn tile_k<const NB: usize, const P: usize, const KP: usize>(
        &self,
        wb: &[[m256i; NB]; KP],
        xs: &[[i32; KP]],
        b0: usize,
    ) -> [[m256i; NB]; P] {
        let mut acc = self.biases::<NB, P>(b0);
        for (k, wk) in wb.iter().enumerate() {
            for (a, x) in acc.iter_mut().zip(xs) {
                let xv = set_splat_i32_m256i(x[k]);
                for (v, &wj) in a.iter_mut().zip(wk) {
                    *v = add_i32_m256i(*v, mul_i16_horizontal_add_m256i(xv, wj));
                }
            }
        }
        self.requant(&acc, b0)
    }

    /// [`Self::run`] for any `cin` (pairs staged per tile, indexed at run time).
    fn run_any<const NB: usize, const P: usize>(&self, b0: usize, out: &mut [i8]) {
        // The tile's input pairs, sign-extended: pixel p's pair k is xs[p·kp + k] (P ≤ 8).
        let mut xs = [[0i32; MAX_CHANNELS / 2]; 8];
        let n = self.src.len() / self.cin;
        let mut p0 = 0;
        while p0 + P <= n {
            let q = self.tile::<NB, P>(b0, p0, &mut xs);
            self.emit::<NB, P>(&q, b0, p0, out);
            p0 += P;
        }
        while p0 < n {
            let q = self.tile::<NB, 1>(b0, p0, &mut xs);
            self.emit::<NB, 1>(&q, b0, p0, out);
            p0 += 1;
        }
    }

    #[inline(always)]
    fn tile<const NB: usize, const P: usize>(
        &self,
        b0: usize,
        p0: usize,
        xs: &mut [[i32; MAX_CHANNELS / 2]; 8],
    ) -> [[m256i; NB]; P] {
        let (cin, kp) = (self.cin, self.kp);
        // The tile's input pairs, sign-extended: pixel p's pair k is xs[p·kp + k].
        // Every pair read below is written first (the buffer lives across tiles).
        let xs = xs.as_flattened_mut();
        let tile = &self.src[p0 * cin..(p0 + P) * cin];
        if cin.is_multiple_of(2) {
            // Pixels are whole pairs, so the tile's bytes sign-extended sixteen at a time
            // are the pair array itself.
            let (src16, rest) = tile.as_chunks::<16>();
            let (dst, _) = xs.as_chunks_mut::<8>();
            for (d, s) in dst.iter_mut().zip(src16) {
                let d: &mut [i8; 32] = bytemuck::cast_mut(d);
                store_unaligned_m256i(d, convert_to_i16_m256i_from_i8_m128i(m128i::from(*s)));
            }
            let done = src16.len() * 8;
            let (pairs, _) = rest.as_chunks::<2>();
            for (d, v) in xs[done..].iter_mut().zip(pairs) {
                *d = pair(i32::from(v[0]), i32::from(v[1]));
            }
        } else {
            for (p, px) in tile.chunks_exact(cin).enumerate() {
                let x = &mut xs[p * kp..(p + 1) * kp];
                let (pairs, rest) = px.as_chunks::<2>();
                for (d, v) in x.iter_mut().zip(pairs) {
                    *d = pair(i32::from(v[0]), i32::from(v[1]));
                }
                if let [v] = rest {
                    x[pairs.len()] = pair(i32::from(*v), 0);
                }
            }
        }
        let xs = &xs[..P * kp];
        let mut acc = self.biases::<NB, P>(b0);
        for k in 0..kp {
            let wk = &self.wv[k * self.nb + b0..k * self.nb + b0 + NB];
            for (p, a) in acc.iter_mut().enumerate() {
                let xv = set_splat_i32_m256i(xs[p * kp + k]);
                for (v, wj) in a.iter_mut().zip(wk) {
                    let wj = m256i::from(*wj);
                    *v = add_i32_m256i(*v, mul_i16_horizontal_add_m256i(xv, wj));
                }
            }
        }
        self.requant(&acc, b0)
    }

    /// A tile's accumulators, each starting at its lane's folded bias.
    #[inline(always)]
    fn biases<const NB: usize, const P: usize>(&self, b0: usize) -> [[m256i; NB]; P] {
        let mut acc = [[zeroed_m256i(); NB]; P];
        for a in acc.iter_mut() {
            for (j, v) in a.iter_mut().enumerate() {
                *v = self.rq[b0 + j].start::<N>();
            }
        }
        acc
    }

    /// A tile's accumulators requantised.
    #[inline(always)]
    fn requant<const NB: usize, const P: usize>(
        &self,
        acc: &[[m256i; NB]; P],
        b0: usize,
    ) -> [[m256i; NB]; P] {
        let mut q = [[zeroed_m256i(); NB]; P];
        for (qp, a) in q.iter_mut().zip(acc) {
            for (j, v) in qp.iter_mut().enumerate() {
                *v = rq::<N>(a[j], &self.rq[b0 + j]);
            }
        }
        q
    }

    /// Packs and stores the requantised blocks `b0 .. b0 + NB` of pixels `p0 .. p0 + P`.
    #[inline(always)]
    fn emit<const NB: usize, const P: usize>(
        &self,
        q: &[[m256i; NB]; P],
        b0: usize,
        p0: usize,
        out: &mut [i8],
    ) {
        if NB == self.nb {
            // Whole pixels: the tile's outputs are contiguous, packed 32 bytes at a time. The
            // tile's vector count is a constant, so these loops unroll into straight stores.
            let q = q.as_flattened();
            let base = p0 * self.cout;
            let (full, rest) = q.as_chunks::<4>();
            for (i, c) in full.iter().enumerate() {
                self.put(
                    out,
                    base + 32 * i,
                    32,
                    self.out.pack4::<N>(c[0], c[1], c[2], c[3]),
                );
            }
            let at = base + 32 * full.len();
            match *rest {
                [a, b, c] => self.put(out, at, 24, self.out.pack4::<N>(a, b, c, c)),
                [a, b] => self.put(out, at, 16, self.out.pack4::<N>(a, b, a, b)),
                [a] => self.put(out, at, 8, self.out.pack4::<N>(a, a, a, a)),
                _ => {}
            }
            return;
        }
        for (p, q) in q.iter().enumerate() {
            let base = (p0 + p) * self.cout + 8 * b0;
            let mut j = 0;
            while j < NB {
                let m = (NB - j).min(4);
                let v = match m {
                    4 => self.out.pack4::<N>(q[j], q[j + 1], q[j + 2], q[j + 3]),
                    3 => self.out.pack4::<N>(q[j], q[j + 1], q[j + 2], q[j + 2]),
                    2 => self.out.pack4::<N>(q[j], q[j + 1], q[j], q[j + 1]),
                    _ => self.out.pack4::<N>(q[j], q[j], q[j], q[j]),
                };
                self.put(out, base + 8 * j, 8 * m, v);
                j += m;
            }
        }
    }

    /// Stores `n ≤ 32` output bytes at `out[at..]`; fused, adds them to the skip input there.
    #[inline(always)]
    fn put(&self, out: &mut [i8], at: usize, n: usize, v: m256i) {
        match &self.res {
            Some(k) if F => {
                if n == 32 {
                    if let Some(Ok(d)) = out.get_mut(at..at + 32).map(<&mut [i8; 32]>::try_from) {
                        // The skip input's 32 bytes, then the projection's.
                        let (x, y): ([i8; 32], [i8; 32]) = (*d, v.into());
                        let v =
                            k.add32_of(ld128(&x, 0), ld128(&x, 16), ld128(&y, 0), ld128(&y, 16));
                        store_unaligned_m256i(d, v);
                        return;
                    }
                }
                let a = out.get(at..(at + 32).min(out.len())).unwrap_or(&[]);
                let v = k.add32_onto(a, v);
                store(out, at, n, v);
            }
            _ => store(out, at, n, v),
        }
    }
}

// ------------------------------------------------------------------------------------------
// Depthwise.

/// [`ops::depthwise3x3`] with AVX2 (see the module docs); `None` when the layer is not covered
/// (channels neither a divisor nor a multiple of 16, or more than [`MAX_CHANNELS`]).
pub fn depthwise3x3(
    src: &[i8],
    s: Shape,
    out: &mut [i8],
    layer: &Layer<'_>,
) -> Option<Result<Shape, KernelError>> {
    let c = s.c;
    let os = match ok(c
        .checked_mul(9)
        .ok_or(KernelError)
        .and_then(|wl| ops::check_3x3(src, s.w * c, s, out, c, wl, layer)))
    {
        Ok(os) => os,
        Err(e) => return e,
    };
    let period = if c.is_multiple_of(16) {
        c
    } else if 16_usize.is_multiple_of(c) {
        16
    } else {
        return None;
    };
    let st = layer.stride;
    if (s.w + 2) * c > MAX_ROW_BYTES || !all_hi(layer, c) {
        return None;
    }
    let w = &layer.weights[..9 * c];
    let zp = layer.in_zp;
    let prep = Prep::new(layer, c, 9, true, quant::X_MAX_I8);
    // Per 16-lane chunk of the period: requantisation and weights of both halves.
    let sets = period / 16;
    let mut rqs = [[RqV::zero(); 2]; MAX_CHANNELS / 16];
    // Stride 2, wv[g][ky][j][h]: j = 0 pairs taps (ky, 0) and (ky, 1), j = 1 pairs (ky, 2) with
    // zero; half h is lanes 8h‥8h + 8 of the chunk.
    let mut wv = [[[[zeroed_m256i(); 2]; 2]; 3]; MAX_CHANNELS / 16];
    // Stride 1, wv1[g][h]: the weights of `dw16_rows2`, half h being lanes `half_lane(h, ·)`.
    let mut wv1 = [[[zeroed_m256i(); 7]; 2]; MAX_CHANNELS / 16];
    // Eight lanes' `(a, b)` weight pairs as one vector.
    let pv = |a: &[i32; 8], b: &[i32; 8]| {
        m256i::from(core::array::from_fn::<i32, 8, _>(|k| pair(a[k], b[k])))
    };
    let z = [0i32; 8];
    for g in 0..sets {
        for h in 0..2 {
            // The half's channel per lane, and its nine taps t = 3·ky + kx.
            let idx: [usize; 8] = core::array::from_fn(|k| {
                let l = if st == 1 { half_lane(h, k) } else { 8 * h + k };
                (16 * g + l) % c
            });
            rqs[g][h] = rq_lanes(layer, &prep, |k| idx[k % 8]);
            let mut t = [[0i32; 8]; 9];
            for (tap, row) in t.iter_mut().enumerate() {
                for (v, &ch) in row.iter_mut().zip(&idx) {
                    *v = w8(w[tap * c + ch]);
                }
            }
            if st == 1 {
                let d = &mut wv1[g][h];
                for (ky, d) in d[..3].iter_mut().enumerate() {
                    *d = pv(&t[3 * ky], &t[3 * ky + 1]);
                }
                // Tap (·, 2): a's kernel rows 1, 2 and b's 0, 1 on input rows 1, 2; a's row 0
                // and b's row 2 on input rows 0, 3.
                d[3] = pv(&t[5], &t[8]);
                d[4] = pv(&t[2], &t[5]);
                d[5] = pv(&t[2], &z);
                d[6] = pv(&z, &t[8]);
            } else {
                for (ky, d) in wv[g].iter_mut().enumerate() {
                    d[0][h] = pv(&t[3 * ky], &t[3 * ky + 1]);
                    // Lane f + c holds (x0, x1)[f + c]: tap (ky, 2) is its x0 (the next even
                    // pixel).
                    d[1][h] = pv(&t[3 * ky + 2], &z);
                }
            }
        }
    }
    let nar = prep.nar.is_some();
    with_rq!(nar, R => {
        DwLayer::<R> {
            c,
            st,
            sets,
            zp8: zp as i8,
            wv: &wv,
            wv1: &wv1,
            rqs: &rqs,
            out: Out::new(layer),
        }
        .run_sized(src, s, os, out)
    });
    Some(Ok(os))
}

/// A depthwise layer's prepared weights and requantisation; `R`: requantised narrow ([`rq`]).
struct DwLayer<'a, const R: bool> {
    c: usize,
    st: usize,
    sets: usize,
    zp8: i8,
    wv: &'a [[[[m256i; 2]; 2]; 3]; MAX_CHANNELS / 16],
    /// Stride 1: per set and half ([`half_lane`]), the weights of [`dw16_rows2`].
    wv1: &'a [[[m256i; 7]; 2]; MAX_CHANNELS / 16],
    rqs: &'a [[RqV; 2]; MAX_CHANNELS / 16],
    out: Out,
}

impl<const R: bool> DwLayer<'_, R> {
    /// Runs over rows staged in stack buffers sized to the row (each call zero-fills its own).
    fn run_sized(&self, src: &[i8], s: Shape, os: Shape, out: &mut [i8]) {
        let need = (s.w + 2) * self.c + SLACK;
        if need <= 2048 + SLACK {
            self.run::<{ 2048 + SLACK }>(src, s, os, out);
        } else if need <= 4096 + SLACK {
            self.run::<{ 4096 + SLACK }>(src, s, os, out);
        } else {
            self.run::<{ MAX_ROW_BYTES + SLACK }>(src, s, os, out);
        }
    }

    /// Runs over rows staged in `N`-byte buffers.
    fn run<const N: usize>(&self, src: &[i8], s: Shape, os: Shape, out: &mut [i8]) {
        if self.st == 1 {
            self.run_s1::<N>(src, s, os, out);
        } else {
            self.run_s2::<N>(src, s, os, out);
        }
    }

    /// Bytes of an output row and of an input row, the output row's 16-lane chunks, and the
    /// lanes of a staged pair row (those chunks plus the `c` lanes of tap kx 2, whole chunks).
    fn geometry(&self, s: Shape, os: Shape) -> (usize, usize, usize, usize) {
        let flat = os.w * self.c;
        let nch = flat.div_ceil(16);
        (
            flat,
            s.w * self.c,
            nch,
            (16 * nch + self.c).div_ceil(16) * 16,
        )
    }

    /// Stride 2, one output row a pass.
    fn run_s2<const N: usize>(&self, src: &[i8], s: Shape, os: Shape, out: &mut [i8]) {
        let (c, sets, zp8) = (self.c, self.sets, self.zp8);
        let (wv, rqs, out_q) = (self.wv, self.rqs, &self.out);
        // Staged rows as sign-extended tap pairs, in a ring indexed by (iy + 1) mod 3: lane f of a
        // row holds (x0[f], x1[f]), x0 / x1 the padded row's even / odd pixels (built from the
        // tensor by `stage_pairs_s2`).
        // Taps (ky, 0), (ky, 1) of output lane f are lane f of row ky; tap (ky, 2) is lane f + c.
        let mut hp = [[0i32; N]; 3];
        let mut tag = [isize::MIN; 3];
        let (flat, row, nch, lanes) = self.geometry(s, os);
        for oy in 0..os.h {
            ring_update(oy, 2, s.h, &mut tag, |r, iy| {
                let line = iy.map(|iy| &src[iy * row..(iy + 1) * row]);
                let (dst, _) = hp[r][..lanes].as_chunks_mut::<8>();
                stage_pairs_s2(dst, line, s.w, c, zp8);
            });
            // Per ky the pair rows at lane 0 and lane c, as 8-lane chunks cut to one length.
            let pr: [&[[i32; 8]]; 6] = core::array::from_fn(|t| {
                let rr = &hp[(2 * oy + t / 2) % 3];
                let off = if t % 2 == 0 { 0 } else { c };
                let (ch, _) = rr[off..].as_chunks::<8>();
                ch.get(..2 * nch).unwrap_or(&[])
            });
            let n = pr.iter().map(|t| t.len() / 2).min().unwrap_or(0);
            let pr: [&[[i32; 8]]; 6] = core::array::from_fn(|t| &pr[t][..2 * n]);
            let orow = &mut out[oy * flat..(oy + 1) * flat];
            if sets == 1 {
                self.row_s2_halves(&pr, n, orow);
                continue;
            }
            // Two 16-lane chunks per pass (the chunk's weight set cycles through the `sets` of
            // a period): one pack and one 32-byte store. The whole pairs of chunks whose
            // 32 output bytes are all in the row walk the six pair rows and the output row in
            // lockstep, as fixed-size pieces, so the loop has no index to check.
            let next = |g: usize| if g + 1 == sets { 0 } else { g + 1 };
            let mut g = 0;
            let (orow32, _) = orow.as_chunks_mut::<32>();
            let whole = (n / 2).min(orow32.len());
            let mut done = 0;
            for (o, x) in orow32.iter_mut().zip(pair_pieces(&pr, whole)) {
                let g1 = next(g);
                let (q0, q1) = dw_pair::<R, 4>(&x, 0, &wv[g & 3], &rqs[g & 3]);
                let (q2, q3) = dw_pair::<R, 4>(&x, 2, &wv[g1 & 3], &rqs[g1 & 3]);
                g = next(g1);
                store_unaligned_m256i(o, out_q.pack4::<R>(q0, q1, q2, q3));
                done += 1;
            }
            // The rest, one chunk or two, the last cut to the row.
            let mut i = 2 * done;
            while i < n {
                let g1 = next(g);
                let (q0, q1) = dw_chunk::<R>(&pr, i, &wv[g & 3], &rqs[g & 3]);
                let (q2, q3) = if i + 1 < n {
                    dw_chunk::<R>(&pr, i + 1, &wv[g1 & 3], &rqs[g1 & 3])
                } else {
                    (q0, q1)
                };
                g = next(g1);
                let f0 = 16 * i;
                store(
                    orow,
                    f0,
                    (flat - f0).min(32),
                    out_q.pack4::<R>(q0, q1, q2, q3),
                );
                i += 2;
            }
        }
    }

    /// One stride-2 output row of `n` 16-lane chunks when a single weight set covers every
    /// chunk (`c` dividing 16): one half of every chunk at a time, so the half's six weight
    /// vectors and its requantisation stay in registers (12 loads per 16 outputs, where both
    /// halves a pass load their weights too: 32).
    #[inline(always)]
    fn row_s2_halves(&self, pr: &[&[[i32; 8]]; 6], n: usize, orow: &mut [i8]) {
        let flat = orow.len();
        for h in 0..2 {
            let wg: [m256i; 6] = core::array::from_fn(|t| self.wv[0][t / 2][t % 2][h]);
            let rg = &self.rqs[0][h];
            let one = |x: [&[i32; 8]; 6]| {
                let mut a = rg.start::<R>();
                for (x, w) in x.iter().zip(&wg) {
                    a = add_i32_m256i(a, mul_i16_horizontal_add_m256i(m256i::from(**x), *w));
                }
                rq::<R>(a, rg)
            };
            // Pairs of chunks whose 32 output bytes are in the row: the six pair rows and the
            // output row walked in lockstep as fixed-size pieces.
            let (o32, _) = orow.as_chunks_mut::<32>();
            let whole = (n / 2).min(o32.len());
            for (o, x) in o32.iter_mut().zip(pair_pieces(pr, whole)) {
                let q0 = one(x.map(|t| &t[h]));
                let q1 = one(x.map(|t| &t[2 + h]));
                let v: [i8; 16] = self.out.pack2::<R>(q0, q1).into();
                o[8 * h..8 * h + 8].copy_from_slice(&v[..8]);
                o[16 + 8 * h..24 + 8 * h].copy_from_slice(&v[8..]);
            }
            // The rest, chunk by chunk, cut to the row.
            for i in 2 * whole..n {
                // `i < n`, every row's chunk count: the zero piece is never taken.
                let x: [&[i32; 8]; 6] =
                    core::array::from_fn(|t| pr[t].get(2 * i + h).unwrap_or(&[0; 8]));
                let q = one(x);
                let v: [i8; 16] = self.out.pack2::<R>(q, q).into();
                let f0 = (16 * i + 8 * h).min(flat);
                let m = (flat - f0).min(8);
                orow[f0..f0 + m].copy_from_slice(&v[..m]);
            }
        }
    }

    /// Stride 1, two output rows a pass: rows `oy` and `oy + 1` read the four input rows
    /// `oy − 1 ‥ oy + 2`, staged once each as `i16` rows; each piece loaded serves both rows,
    /// and the pairs are formed in registers ([`dw16_rows2`]).
    fn run_s1<const N: usize>(&self, src: &[i8], s: Shape, os: Shape, out: &mut [i8]) {
        let (c, sets, zp8) = (self.c, self.sets, self.zp8);
        let (wv, rqs, out_q) = (self.wv1, self.rqs, &self.out);
        // Staged rows, sign-extended, in a ring indexed by (iy + 1) mod 4: the row padded by one
        // pixel of zero point each side; past it the zero point too (set here, never written).
        let mut hp = [[i16::from(zp8); N]; 4];
        let mut tag = [isize::MIN; 4];
        let (flat, row, nch, _) = self.geometry(s, os);
        let padded = (s.w + 2) * c;
        let next = |g: usize| if g + 1 == sets { 0 } else { g + 1 };
        for oy in (0..os.h).step_by(2) {
            ring_update(oy, 1, s.h, &mut tag, |r, iy| {
                let line = iy.map(|iy| &src[iy * row..(iy + 1) * row]);
                stage16(&mut hp[r][..padded], line, c, zp8);
            });
            let (ra, rb) = out[oy * flat..].split_at_mut(flat);
            // The second row is computed past the last output row too (from the zero-point pad
            // below the tensor), and not stored.
            let rb = rb.get_mut(..flat).unwrap_or(&mut []);
            if rb.len() == flat {
                let rows: [&[i16]; 4] = core::array::from_fn(|t| &hp[(oy + t) % 4][..]);
                let done = match c {
                    16 => self.pass_px::<16>(&rows, os.w, ra, rb),
                    32 => self.pass_px::<32>(&rows, os.w, ra, rb),
                    48 => self.pass_px::<48>(&rows, os.w, ra, rb),
                    64 => self.pass_px::<64>(&rows, os.w, ra, rb),
                    _ => false,
                };
                if done {
                    continue;
                }
            }
            // Per input row r (oy − 1 + r) the row at lanes 0, c and 2c (taps kx 0, 1, 2), as
            // 16-lane pieces cut to one length.
            let pr: [&[[i16; 16]]; 12] = core::array::from_fn(|t| {
                let rr = &hp[(oy + t / 3) % 4];
                rr[(t % 3) * c..].as_chunks::<16>().0
            });
            let n = pr.iter().map(|t| t.len()).min().unwrap_or(0).min(nch);
            let (a16, _) = ra.as_chunks_mut::<16>();
            let mut g = 0;
            let mut i = 0;
            if rb.len() == flat {
                let (b16, _) = rb.as_chunks_mut::<16>();
                let whole = n.min(a16.len());
                let p: [&[[i16; 16]]; 12] = pr.map(|t| t.get(..whole).unwrap_or(&[]));
                let [p0, p1, p2, p3, p4, p5, p6, p7, p8, p9, p10, p11] = p;
                let rows = p0
                    .iter()
                    .zip(p1)
                    .zip(p2)
                    .zip(p3)
                    .zip(p4)
                    .zip(p5)
                    .zip(p6)
                    .zip(p7)
                    .zip(p8)
                    .zip(p9)
                    .zip(p10)
                    .zip(p11);
                for (
                    (oa, ob),
                    (((((((((((x0, x1), x2), x3), x4), x5), x6), x7), x8), x9), x10), x11),
                ) in a16.iter_mut().zip(b16.iter_mut()).zip(rows)
                {
                    let x = [x0, x1, x2, x3, x4, x5, x6, x7, x8, x9, x10, x11];
                    let t: [i8; 32] = dw16_rows2::<R>(&x, &wv[g & 3], &rqs[g & 3], out_q).into();
                    oa.copy_from_slice(&t[..16]);
                    ob.copy_from_slice(&t[16..]);
                    g = next(g);
                    i += 1;
                }
            }
            // The rest (the row's ragged last chunk, or every chunk of a lone last row).
            while i < n {
                // `i < n`, every row's piece count: the zero piece is never taken.
                let x: [&[i16; 16]; 12] =
                    core::array::from_fn(|t| pr[t].get(i).unwrap_or(&[0; 16]));
                let t: [i8; 32] = dw16_rows2::<R>(&x, &wv[g & 3], &rqs[g & 3], out_q).into();
                let f0 = 16 * i;
                let m = (flat - f0).min(16);
                if let Some(d) = ra.get_mut(f0..f0 + m) {
                    d.copy_from_slice(&t[..m]);
                }
                if let Some(d) = rb.get_mut(f0..f0 + m) {
                    d.copy_from_slice(&t[16..16 + m]);
                }
                g = next(g);
                i += 1;
            }
        }
    }

    /// One stride-1 pass (output rows a and b, both in the tensor) for `c = C`, a multiple of
    /// 16, pixel by pixel: each pixel's `C / 16` chunks are one of each weight set, so every
    /// weight and tap offset is a constant (`false` if the rows are shorter than the pass needs,
    /// which the caller then runs generically).
    #[inline(always)]
    fn pass_px<const C: usize>(
        &self,
        rows: &[&[i16]; 4],
        ow: usize,
        ra: &mut [i8],
        rb: &mut [i8],
    ) -> bool {
        let (wv, rqs, out_q) = (self.wv1, self.rqs, &self.out);
        // Each staged row as padded pixels: output pixel x reads pixels x, x + 1, x + 2.
        let px: [&[[i16; C]]; 4] = rows.map(|r| r.as_chunks::<C>().0.get(..ow + 2).unwrap_or(&[]));
        let (a, _) = ra.as_chunks_mut::<C>();
        let (b, _) = rb.as_chunks_mut::<C>();
        if px.iter().any(|p| p.len() != ow + 2) || a.len() != ow || b.len() != ow {
            return false;
        }
        for (x, (oa, ob)) in a.iter_mut().zip(b.iter_mut()).enumerate() {
            for g in 0..C / 16 {
                // The zero piece is unreachable: 16·g + 16 ≤ C.
                let piece = |r: usize, kx: usize| -> &[i16; 16] {
                    px[r][x + kx][16 * g..16 * g + 16]
                        .try_into()
                        .unwrap_or(&[0; 16])
                };
                let xs: [&[i16; 16]; 12] = core::array::from_fn(|t| piece(t / 3, t % 3));
                let t: [i8; 32] = dw16_rows2::<R>(&xs, &wv[g], &rqs[g], out_q).into();
                oa[16 * g..16 * g + 16].copy_from_slice(&t[..16]);
                ob[16 * g..16 * g + 16].copy_from_slice(&t[16..]);
            }
        }
        true
    }
}

/// Lane `k` of half `h` of a 16-lane chunk, in the order `vpunpck{l,h}wd` pair it (within each
/// 128-bit half: lanes 0‥3 and 8‥11 from the low unpack, 4‥7 and 12‥15 from the high).
const fn half_lane(h: usize, k: usize) -> usize {
    (k / 4) * 8 + 4 * h + k % 4
}

/// One 16-lane chunk of two output rows a and b (stride 1) from `i16` rows: `x[3r + kx]` is input
/// row r's piece at tap kx (row a's kernel row r, row b's r − 1). Per half (lanes
/// [`half_lane`]): taps (ky, 0), (ky, 1) paired horizontally; tap (·, 2) of rows 1 and 2 paired
/// vertically (a's kernel rows 1, 2 and b's 0, 1); rows 0 and 3 at tap 2 paired too (a's tap
/// (0, 2) and b's (2, 2), each against a zero weight): ten `vpmaddwd` per half for the two
/// rows' 18 taps. `wg[h]`: the three horizontal weight pairs, a's and b's vertical pair, a's and
/// b's corner pair. Returns the chunk packed: row a's 16 bytes, then row b's.
#[inline(always)]
fn dw16_rows2<const R: bool>(
    x: &[&[i16; 16]; 12],
    wg: &[[m256i; 7]; 2],
    rg: &[RqV; 2],
    out: &Out,
) -> m256i {
    let ld = |t: usize| m256i::from(*x[t]);
    let (u, v, w): ([m256i; 4], [m256i; 4], [m256i; 4]) = (
        core::array::from_fn(|r| ld(3 * r)),
        core::array::from_fn(|r| ld(3 * r + 1)),
        core::array::from_fn(|r| ld(3 * r + 2)),
    );
    let mut q = [zeroed_m256i(); 4];
    for h in 0..2 {
        let un = |a: m256i, b: m256i| {
            if h == 0 {
                unpack_low_i16_m256i(a, b)
            } else {
                unpack_high_i16_m256i(a, b)
            }
        };
        let hz: [m256i; 4] = core::array::from_fn(|r| un(u[r], v[r]));
        let vt = un(w[1], w[2]);
        let cn = un(w[0], w[3]);
        let k = &wg[h];
        let md = mul_i16_horizontal_add_m256i;
        let a0 = rg[h].start::<R>();
        let a = add_i32_m256i(
            add_i32_m256i(add_i32_m256i(a0, md(hz[0], k[0])), md(hz[1], k[1])),
            add_i32_m256i(add_i32_m256i(md(hz[2], k[2]), md(vt, k[3])), md(cn, k[5])),
        );
        let b = add_i32_m256i(
            add_i32_m256i(add_i32_m256i(a0, md(hz[1], k[0])), md(hz[2], k[1])),
            add_i32_m256i(add_i32_m256i(md(hz[3], k[2]), md(vt, k[4])), md(cn, k[6])),
        );
        q[h] = rq::<R>(a, &rg[h]);
        q[2 + h] = rq::<R>(b, &rg[h]);
    }
    out.pack_halves::<R>(q[0], q[1], q[2], q[3])
}

/// Stages one input row for the stride-1 depthwise: `a` (`(w + 2)·c` lanes) = the row
/// sign-extended to `i16`, padded by one pixel of zero point each side (`None`: all zero point).
fn stage16(a: &mut [i16], line: Option<&[i8]>, c: usize, zp: i8) {
    let z = i16::from(zp);
    let Some(line) = line else {
        a.fill(z);
        return;
    };
    let Some((head, rest)) = a.split_at_mut_checked(c) else {
        return;
    };
    head.fill(z);
    let Some((mid, tail)) = rest.split_at_mut_checked(line.len()) else {
        return;
    };
    tail.fill(z);
    let (d16, dr) = mid.as_chunks_mut::<16>();
    let (s16, sr) = line.as_chunks::<16>();
    for (d, s) in d16.iter_mut().zip(s16) {
        *d = convert_to_i16_m256i_from_i8_m128i(m128i::from(*s)).into();
    }
    for (d, &s) in dr.iter_mut().zip(sr) {
        *d = i16::from(s);
    }
}

/// The six pair rows of a stride-2 output row, `whole` pairs of 16-lane chunks each, walked in
/// lockstep as fixed-size pieces (so the loops over them have no index to check).
#[inline(always)]
fn pair_pieces<'a>(
    pr: &[&'a [[i32; 8]]; 6],
    whole: usize,
) -> impl Iterator<Item = [&'a [[i32; 8]; 4]; 6]> + 'a {
    let [p0, p1, p2, p3, p4, p5] = pr.map(|t| t.as_chunks::<4>().0.get(..whole).unwrap_or(&[]));
    p0.iter()
        .zip(p1)
        .zip(p2)
        .zip(p3)
        .zip(p4)
        .zip(p5)
        .map(|(((((a, b), c), d), e), f)| [a, b, c, d, e, f])
}

/// One 16-lane chunk `i` of a depthwise output row: per kernel row, the pair (kx 0, 1) and the
/// tap kx 2 with a zero weight beside it, each one `vpmaddwd` per eight lanes.
#[inline(always)]
fn dw_chunk<const R: bool>(
    pr: &[&[[i32; 8]]; 6],
    i: usize,
    wg: &[[[m256i; 2]; 2]; 3],
    rg: &[RqV; 2],
) -> (m256i, m256i) {
    let piece = |t: usize| -> [[i32; 8]; 2] {
        match pr[t].get(2 * i..2 * i + 2) {
            Some(&[a, b]) => [a, b],
            // Unreachable: `i` is below every row's chunk count.
            _ => [[0; 8]; 2],
        }
    };
    let x: [[[i32; 8]; 2]; 6] = core::array::from_fn(piece);
    dw_pair::<R, 2>(&x.each_ref(), 0, wg, rg)
}

/// [`dw_chunk`] on the chunk whose two eight-lane halves are `x[t][at]` and `x[t][at + 1]`
/// of each of the six pair rows `t`.
#[inline(always)]
fn dw_pair<const R: bool, const K: usize>(
    x: &[&[[i32; 8]; K]; 6],
    at: usize,
    wg: &[[[m256i; 2]; 2]; 3],
    rg: &[RqV; 2],
) -> (m256i, m256i) {
    let mut a = [rg[0].start::<R>(), rg[1].start::<R>()];
    for (h, acc) in a.iter_mut().enumerate() {
        for ky in 0..3 {
            let x0 = m256i::from(x[2 * ky][at + h]);
            let x1 = m256i::from(x[2 * ky + 1][at + h]);
            *acc = add_i32_m256i(*acc, mul_i16_horizontal_add_m256i(x0, wg[ky][0][h]));
            *acc = add_i32_m256i(*acc, mul_i16_horizontal_add_m256i(x1, wg[ky][1][h]));
        }
    }
    (rq::<R>(a[0], &rg[0]), rq::<R>(a[1], &rg[1]))
}

/// The `R` input rows from `oy·st − 1` on (the three of output row `oy`, stride `st`; at stride
/// 1 with `R = 4`, those of output rows `oy` and `oy + 1`; input height `h`) live in a ring of
/// `R` slots, slot `(iy + 1) mod R` for row `iy`; calls `load(slot, row)` for each not staged
/// there yet (`row` is `None` for the padding rows above and below the tensor).
#[inline(always)]
fn ring_update<const R: usize>(
    oy: usize,
    st: usize,
    h: usize,
    tag: &mut [isize; R],
    mut load: impl FnMut(usize, Option<usize>),
) {
    for ky in 0..R {
        let iy = (oy * st + ky) as isize - 1;
        let r = (iy + 1) as usize % R;
        if tag[r] != iy {
            tag[r] = iy;
            load(r, (iy >= 0 && (iy as usize) < h).then_some(iy as usize));
        }
    }
}

/// Stride 2: the pair row of one input row straight from the tensor: lane `j·c + ch` is
/// `(x[2j − 1][ch], x[2j][ch])`, input pixels outside the row (and every pixel of a `None` row)
/// being the zero point. `c` a multiple of 16: 16 channels of one output pixel per 16 lanes, two
/// 16-byte loads; `c` dividing 16: `16 / c` output pixels per 16 lanes from one 32-byte window
/// of input pixels, each `2c`-byte group `[x(2j − 1) | x(2j)]` interleaved by a byte shuffle.
fn stage_pairs_s2(dst: &mut [[i32; 8]], line: Option<&[i8]>, w: usize, c: usize, zp: i8) {
    let zp16 = [zp; 16];
    // Input pixel `p`'s 16 channels from `ch0` (the zero point outside the row).
    let px16 = |p: usize, ch0: usize| -> m128i {
        let at = p.wrapping_mul(c).wrapping_add(ch0);
        match line.filter(|_| p < w).and_then(|l| l.get(at..at + 16)) {
            Some(v) => ld128(v, 0),
            None => m128i::from(zp16),
        }
    };
    if c.is_multiple_of(16) {
        // Output pixel j's 16-channel groups in turn (no index divided per group), `c / 16`
        // groups a pixel.
        let per = c / 16;
        let edge = |d: &mut [[i32; 8]], j0: usize| {
            let (mut j, mut ch0) = (j0, 0);
            for d in d.chunks_exact_mut(2) {
                // Pixel 2j − 1 wraps to a huge index for j = 0: the pad.
                put_pairs(d, px16((2 * j).wrapping_sub(1), ch0), px16(2 * j, ch0));
                ch0 += 16;
                if ch0 == c {
                    (j, ch0) = (j + 1, 0);
                }
            }
        };
        // Pixel 0 (pad on its left), then the interior: pixel j ≥ 1 reads the 2c bytes
        // [x(2j − 1) | x(2j)], whole in the row for j ≤ (w − 1) / 2, without a check per group;
        // then the rest (the right pad and the lanes past the row).
        let (first, rest) = dst.split_at_mut((2 * per).min(dst.len()));
        edge(first, 0);
        let wins = line
            .and_then(|l| l.get(c..))
            .unwrap_or(&[])
            .chunks_exact(2 * c);
        let mut done = 0;
        for (win, d) in wins.zip(rest.chunks_exact_mut(2 * per)) {
            let (a, b) = win.split_at(c);
            let pairs = a.as_chunks::<16>().0.iter().zip(b.as_chunks::<16>().0);
            for (d, (a, b)) in d.chunks_exact_mut(2).zip(pairs) {
                put_pairs(d, m128i::from(*a), m128i::from(*b));
            }
            done += 1;
        }
        edge(&mut rest[2 * per * done..], 1 + done);
        return;
    }
    match c {
        1 => pairs_s2_window::<1>(dst, line, w, zp),
        2 => pairs_s2_window::<2>(dst, line, w, zp),
        4 => pairs_s2_window::<4>(dst, line, w, zp),
        8 => pairs_s2_window::<8>(dst, line, w, zp),
        // Unreachable: `depthwise3x3` takes only divisors and multiples of 16.
        _ => {}
    }
}

/// Sixteen pair lanes `(a[i], b[i])`, sign-extended to `i16`, into the two 8-lane pieces `d`.
#[inline(always)]
fn put_pairs(d: &mut [[i32; 8]], a: m128i, b: m128i) {
    if let [d0, d1] = d {
        *d0 = convert_to_i16_m256i_from_i8_m128i(unpack_low_i8_m128i(a, b)).into();
        *d1 = convert_to_i16_m256i_from_i8_m128i(unpack_high_i8_m128i(a, b)).into();
    }
}

/// [`stage_pairs_s2`] for `C` dividing 16: output pixels `(16 / C)·k‥` of lane group `k` read
/// the 32-byte window of input pixels from `(32 / C)·k − 1`.
fn pairs_s2_window<const C: usize>(dst: &mut [[i32; 8]], line: Option<&[i8]>, w: usize, zp: i8) {
    // Byte t of a 128-bit half takes, of its 2C-byte group [x(2j − 1) | x(2j)], channel
    // (t mod 2C) / 2 of the first pixel (t even) or the second (t odd).
    let order = const {
        let mut o = [0i8; 32];
        let mut t = 0;
        while t < 32 {
            let (g, r) = ((t % 16) / (2 * C), t % (2 * C));
            o[t] = (g * 2 * C + (r % 2) * C + r / 2) as i8;
            t += 1;
        }
        o
    };
    let order = m256i::from(order);
    let span = 32 / C;
    let put = |d: &mut [[i32; 8]], win: m256i| {
        let v = shuffle_av_i8z_half_m256i(win, order);
        if let [d0, d1] = d {
            *d0 = convert_to_i16_m256i_from_i8_m128i(extract_m128i_m256i::<0>(v)).into();
            *d1 = convert_to_i16_m256i_from_i8_m128i(extract_m128i_m256i::<1>(v)).into();
        }
    };
    // Group k's window pixel by pixel, the zero point outside the row (the row's ends).
    let edge = |k: usize| {
        let p0 = span * k;
        let mut b = [zp; 32];
        for (i, px) in b.as_chunks_mut::<C>().0.iter_mut().enumerate() {
            let p = (p0 + i).wrapping_sub(1);
            if let Some(x) = line.filter(|_| p < w).and_then(|l| l.get(p * C..p * C + C)) {
                px.copy_from_slice(x);
            }
        }
        m256i::from(b)
    };
    let mut groups = dst.chunks_exact_mut(2);
    if let Some(d) = groups.next() {
        put(d, edge(0));
    }
    // Groups k ≥ 1 whose window (bytes 32k − C ‥ 32k − C + 32) is whole in the row, straight
    // from it without a check per group; then the rest.
    let wins = line.and_then(|l| l.get(32 - C..)).unwrap_or(&[]);
    let mut k = 1;
    // The windows first in the zip: when they run out, no group is taken and dropped.
    for (win, d) in wins.as_chunks::<32>().0.iter().zip(groups.by_ref()) {
        put(d, m256i::from(*win));
        k += 1;
    }
    for d in groups {
        put(d, edge(k));
        k += 1;
    }
}

/// Stages one input row (`None`: outside the tensor, all zero point) at stride 1 for
/// [`depthwise3x3`] and [`conv3x3`]: `a` = the row padded by one pixel of `zp` on each side.
/// Bytes past the row keep `zp` (set at creation).
fn stage(a: &mut [i8], line: Option<&[i8]>, w: usize, c: usize, zp: i8) {
    let Some(line) = line else {
        a[..(w + 2) * c].fill(zp);
        return;
    };
    a[..c].fill(zp);
    a[c..(w + 1) * c].copy_from_slice(line);
    a[(w + 1) * c..(w + 2) * c].fill(zp);
}

// ------------------------------------------------------------------------------------------
// Stem.

/// [`ops::conv3x3`] of the one-channel `u8` image to four channels with AVX2 (see the module
/// docs); `None` for other layers.
pub fn conv3x3_image(
    src: &[u8],
    row_stride: usize,
    s: Shape,
    out: &mut [i8],
    cout: usize,
    layer: &Layer<'_>,
) -> Option<Result<Shape, KernelError>> {
    let os = match ok(ops::check_3x3(
        src,
        row_stride,
        s,
        out,
        cout,
        9 * cout,
        layer,
    )) {
        Ok(os) => os,
        Err(e) => return e,
    };
    if s.c != 1 || cout != 4 || layer.in_zp != 0 || os.w > MAX_STEM_ROW || !all_hi(layer, 4) {
        return None;
    }
    let st = layer.stride;
    // `in_zp = 0`: the folded biases are the biases.
    let prep = Prep::new(layer, 4, 9, false, quant::X_MAX_IMAGE);
    let nar = prep.nar.is_some();
    let rqs: [RqV; 4] = core::array::from_fn(|c| rq_lanes(layer, &prep, |_| c));
    // wv[c][k], every lane: channel c's k-th tap pair (tap t = 3·ky + kx; tap 9 is the zero).
    // Stride 1 (byte rows): taps (2k, 2k + 1). Stride 2 (`i16` rows, [`Stem::run_s2`]): the
    // three rows' (kx 0, kx 1), the kx 2 column of rows 0 and 1, row 2's kx 2 with the zero.
    let taps = if st == 2 {
        [(0, 1), (3, 4), (6, 7), (2, 5), (8, 9)]
    } else {
        [(0, 1), (2, 3), (4, 5), (6, 7), (8, 9)]
    };
    let wt = |c: usize, t: usize| {
        layer
            .weights
            .get(c * 9 + t)
            .filter(|_| t < 9)
            .map_or(0, |&v| i32::from(v as i8))
    };
    let k = Stem {
        wv: core::array::from_fn(|c| {
            taps.map(|(a, b)| set_splat_i32_m256i(pair(wt(c, a), wt(c, b))))
        }),
        rqs,
        out: Out::new(layer),
    };
    let img = StemIn { src, row_stride, s };
    if st == 2 {
        with_rq!(nar, R => k.run_s2::<R>(img, os, out));
    } else {
        with_rq!(nar, R => k.run_s1::<R>(img, os, out));
    }
    Some(Ok(os))
}

/// The stem's prepared weights and requantisation.
struct Stem {
    wv: [[m256i; 5]; 4],
    rqs: [RqV; 4],
    out: Out,
}

/// The stem's input: the image rows (`row_stride` bytes apart) of an `s.h × s.w` image.
#[derive(Clone, Copy)]
struct StemIn<'a> {
    src: &'a [u8],
    row_stride: usize,
    s: Shape,
}

impl StemIn<'_> {
    /// Image row `iy`.
    fn line(&self, iy: usize) -> &[u8] {
        &self.src[iy * self.row_stride..iy * self.row_stride + self.s.w]
    }
}

/// Pixel-major transpose of the 4 × 4 channel-major bytes in each 128-bit half (the stem's
/// outputs, [`stem_half`]).
const STEM_TRANSPOSE: [i8; 32] = [
    0, 4, 8, 12, 1, 5, 9, 13, 2, 6, 10, 14, 3, 7, 11, 15, 0, 4, 8, 12, 1, 5, 9, 13, 2, 6, 10, 14,
    3, 7, 11, 15,
];

impl Stem {
    /// The rows of the stem's output at stride 1, each tap a byte row at its offset; `R`:
    /// requantised narrow ([`rq`]).
    fn run_s1<const R: bool>(&self, img: StemIn<'_>, os: Shape, out: &mut [i8]) {
        let (wv, rqs, out_q) = (&self.wv, &self.rqs, &self.out);
        let (ow, s) = (os.w, img.s);
        let tr = m256i::from(STEM_TRANSPOSE);
        // Staged image rows `[0, row, 0]` in a ring indexed by (iy + 1) mod 3 (zero, the image's
        // zero point, in the pad).
        let mut ra = [[0u8; MAX_STEM_ROW + SLACK]; 3];
        let mut tag = [isize::MIN; 3];
        let zero = [0u8; 16 + SLACK];
        for oy in 0..os.h {
            ring_update(oy, 1, s.h, &mut tag, |r, iy| {
                let line = iy.map(|iy| img.line(iy));
                stage_image(&mut ra[r], line);
            });
            // Tap t = 3·ky + kx of output pixel j is byte j of `taps[t]`; a tenth, zero tap.
            let taps: [&[u8]; 10] = core::array::from_fn(|t| {
                if t == 9 {
                    return &zero[..];
                }
                let (ky, kx) = (t / 3, t % 3);
                &ra[(oy + ky) % 3][kx..]
            });
            let orow = &mut out[oy * ow * 4..(oy + 1) * ow * 4];
            // Whole blocks of 8 pixels: the nine tap rows and the output row as fixed-size pieces
            // cut to one length, so the loop indexes them unchecked (eight pixels a pass keeps the
            // tap pairs in registers).
            let (o32, _) = orow.as_chunks_mut::<32>();
            let whole = o32.len();
            let tc: [&[[u8; 8]]; 9] =
                core::array::from_fn(|t| taps[t].as_chunks::<8>().0.get(..whole).unwrap_or(&[]));
            let fast = if tc.iter().all(|t| t.len() == whole) {
                whole
            } else {
                0
            };
            for (j, o) in o32[..fast].iter_mut().enumerate() {
                let v: [m128i; 10] = core::array::from_fn(|t| {
                    tc.get(t).map_or(zeroed_m128i(), |r| {
                        m128i::from([u64::from_le_bytes(r[j]), 0])
                    })
                });
                store_unaligned_m256i(o, stem_half::<R>(&tap_pairs(&v), wv, rqs, out_q, tr));
            }
            // The rest of the row, 8 pixels at a time, the last block cut to the row.
            let mut j0 = 8 * fast;
            while j0 < ow {
                let v: [m128i; 10] =
                    core::array::from_fn(|t| ld128u(taps[t], if t == 9 { 0 } else { j0 }));
                let x = stem_half::<R>(&tap_pairs(&v), wv, rqs, out_q, tr);
                store(orow, j0 * 4, (ow - j0).min(8) * 4, x);
                j0 += 8;
            }
        }
    }

    /// Stride 2 from `i16` rows: each image row zero-extended once, padded by a zero pixel in
    /// front, so lane `j` of the row read as `i32` is the pair `(x[2j − 1], x[2j])` (taps kx 0
    /// and 1 of output `j`) and lane `j` of the row one lane on is `(x[2j + 1], x[2j + 2])`,
    /// whose first is tap kx 2. Rows 0 and 1's kx 2 are paired by one shift and blend, row 2's
    /// goes with a zero weight: six loads and two instructions form the five tap pairs of eight
    /// pixels, where the byte rows take nine loads, five unpacks and five extensions. `wv`
    /// holds the pairs in that order (`conv3x3_image`).
    fn run_s2<const R: bool>(&self, img: StemIn<'_>, os: Shape, out: &mut [i8]) {
        let (ow, s) = (os.w, img.s);
        let tr = m256i::from(STEM_TRANSPOSE);
        // Rows in a ring indexed by (iy + 1) mod 3; element e is pixel e − 1, zero outside
        // the image. A pass reads elements 2·j0 ‥ 2·j0 + 18 for j0 < ow, below 2·ow + 17 ≤
        // s.w + 18.
        const LEN: usize = 2 * MAX_STEM_ROW + SLACK;
        let mut rows = [[0i16; LEN]; 3];
        let mut tag = [isize::MIN; 3];
        let used = (s.w + 32).min(LEN);
        for oy in 0..os.h {
            ring_update(oy, 2, s.h, &mut tag, |r, iy| {
                let line = iy.map(|iy| img.line(iy));
                stage_image16(&mut rows[r][..used], line);
            });
            let rs: [&[i16]; 3] = core::array::from_fn(|ky| &rows[(2 * oy + ky) % 3][..used]);
            let orow = &mut out[oy * ow * 4..(oy + 1) * ow * 4];
            let mut j0 = 0;
            while j0 < ow {
                // Rows' pairs at lane j0 (a) and j0 + 1 (b); in the row (see above).
                let ld = |r: &[i16], e: usize| -> m256i {
                    match r.get(e..e + 16).map(<&[i16; 16]>::try_from) {
                        Some(Ok(v)) => m256i::from(*v),
                        _ => zeroed_m256i(),
                    }
                };
                let a: [m256i; 3] = core::array::from_fn(|ky| ld(rs[ky], 2 * j0));
                let b: [m256i; 3] = core::array::from_fn(|ky| ld(rs[ky], 2 * j0 + 2));
                // (x0[2j + 1], x1[2j + 1]): row 0's low half of each lane, row 1's moved up.
                let v = blend_imm_i16_m256i::<0b1010_1010>(b[0], shl_imm_u32_m256i::<16>(b[1]));
                let px = [a[0], a[1], a[2], v, b[2]];
                let x = stem_half::<R>(&px, &self.wv, &self.rqs, &self.out, tr);
                store(orow, j0 * 4, (ow - j0).min(8) * 4, x);
                j0 += 8;
            }
        }
    }
}

/// Stages one image row for [`Stem::run_s2`]: `a[0] = 0`, `a[1..=w]` the row
/// zero-extended, zero after (`None`: all zero).
fn stage_image16(a: &mut [i16], line: Option<&[u8]>) {
    a.fill(0);
    let Some(line) = line else {
        return;
    };
    let Some(mid) = a.get_mut(1..1 + line.len()) else {
        return;
    };
    let (d16, dr) = mid.as_chunks_mut::<16>();
    let (s16, sr) = line.as_chunks::<16>();
    for (d, s) in d16.iter_mut().zip(s16) {
        *d = convert_to_i16_m256i_from_u8_m128i(m128i::from(*s)).into();
    }
    for (d, &s) in dr.iter_mut().zip(sr) {
        *d = i16::from(s);
    }
}

/// The five tap pairs of eight stem pixels from the low eight bytes of each tap vector.
#[inline(always)]
fn tap_pairs(v: &[m128i; 10]) -> [m256i; 5] {
    core::array::from_fn(|k| {
        convert_to_i16_m256i_from_u8_m128i(unpack_low_i8_m128i(v[2 * k], v[2 * k + 1]))
    })
}

/// Eight stem output pixels from their five tap pairs: 32 pixel-major bytes.
#[inline(always)]
fn stem_half<const R: bool>(
    px: &[m256i; 5],
    wv: &[[m256i; 5]; 4],
    rqs: &[RqV; 4],
    out_q: &Out,
    tr: m256i,
) -> m256i {
    let mut q = [zeroed_m256i(); 4];
    for (c, q) in q.iter_mut().enumerate() {
        let mut a = rqs[c].start::<R>();
        for k in 0..5 {
            a = add_i32_m256i(a, mul_i16_horizontal_add_m256i(px[k], wv[c][k]));
        }
        *q = rq::<R>(a, &rqs[c]);
    }
    // Channel-major bytes (c0 p0‥3, c1 p0‥3, … | c0 p4‥7, …), then pixel-major.
    let (ab, cd) = (
        pack_i32_to_i16_m256i(q[0], q[1]),
        pack_i32_to_i16_m256i(q[2], q[3]),
    );
    let (ab, cd) = if R {
        (ab, cd)
    } else {
        (
            add_saturating_i16_m256i(ab, out_q.zp),
            add_saturating_i16_m256i(cd, out_q.zp),
        )
    };
    let x = pack_i16_to_i8_m256i(ab, cd);
    let x = out_q.clamp(x);
    shuffle_av_i8z_half_m256i(x, tr)
}

/// Stages one image row (`None`: outside the image) for [`Stem::run_s1`]: `a` =
/// `[0, row, 0]`.
fn stage_image(a: &mut [u8; MAX_STEM_ROW + SLACK], line: Option<&[u8]>) {
    let Some(line) = line else {
        a.fill(0);
        return;
    };
    let w = line.len();
    a[0] = 0;
    a[1..w + 1].copy_from_slice(line);
    a[w + 1] = 0;
}

// ------------------------------------------------------------------------------------------
// Residual add.

/// [`ops::AddQuant`] on eight lanes: the inputs' bytes interleaved and sign-extended are
/// `(x, y)` pairs, so one `vpmaddwd` against `(a_k, b_k)` gives `x·a_k + y·b_k` exactly (at most
/// `2²³` in magnitude), the zero points and the rounding term are one folded constant, and the
/// sum is rounded once by its shift, half up, as [`super::quant::shift_round`]. Every add is
/// covered.
struct AddV {
    /// `(a_k, b_k)` as the `i16` pair of each lane.
    k: m256i,
    /// `−(z_a·a_k + z_b·b_k) + 2^(shift − 1)` (no rounding term for shift 0).
    c0_half: m256i,
    sh: m128i,
    out: Out,
}

impl AddV {
    fn new(q: &ops::AddQuant) -> Self {
        let (ak, bk) = (i32::from(q.a_k), i32::from(q.b_k));
        let s = q.shift.min(super::quant::MAX_ADD_SHIFT);
        Self {
            k: set_splat_i32_m256i(pair(ak, bk)),
            c0_half: set_splat_i32_m256i(
                ((1 << s) >> 1) - (i32::from(q.a_zp) * ak + i32::from(q.b_zp) * bk),
            ),
            sh: m128i::from([i64::from(s), 0]),
            out: Out::of(&q.out),
        }
    }

    /// Eight sums, rounded, from sixteen bytes `x0 y0 x1 y1 … x7 y7`.
    #[inline(always)]
    fn sum8(&self, xy: m128i) -> m256i {
        let p = convert_to_i16_m256i_from_i8_m128i(xy);
        // |acc| < 2²⁴ and the rounding term ≤ 2²⁹: no overflow.
        let acc = add_i32_m256i(mul_i16_horizontal_add_m256i(p, self.k), self.c0_half);
        shr_all_i32_m256i(acc, self.sh)
    }

    /// 32 outputs of `x[..32] + y[..32]`.
    #[inline(always)]
    fn add32(&self, x: &[i8], y: &[i8]) -> m256i {
        self.add32_of(ld128(x, 0), ld128(x, 16), ld128(y, 0), ld128(y, 16))
    }

    /// [`Self::add32`] of 32 bytes of `x` (fewer at its end: the lanes past it are computed
    /// from zeros and not stored) and 32 bytes in a register.
    #[inline(always)]
    fn add32_onto(&self, x: &[i8], y: m256i) -> m256i {
        let (x0, x1) = if x.len() >= 32 {
            (ld128(x, 0), ld128(x, 16))
        } else {
            let mut t = [0i8; 32];
            t[..x.len()].copy_from_slice(x);
            (ld128(&t, 0), ld128(&t, 16))
        };
        let y: [i8; 32] = y.into();
        self.add32_of(x0, x1, ld128(&y, 0), ld128(&y, 16))
    }

    #[inline(always)]
    fn add32_of(&self, x0: m128i, x1: m128i, y0: m128i, y1: m128i) -> m256i {
        self.out.pack4::<false>(
            self.sum8(unpack_low_i8_m128i(x0, y0)),
            self.sum8(unpack_high_i8_m128i(x0, y0)),
            self.sum8(unpack_low_i8_m128i(x1, y1)),
            self.sum8(unpack_high_i8_m128i(x1, y1)),
        )
    }
}

/// [`ops::add`] with AVX2 (every add).
pub fn add(a: &[i8], b: &[i8], out: &mut [i8], q: &ops::AddQuant) -> Result<(), KernelError> {
    if a.len() != b.len() || a.len() != out.len() {
        return Err(KernelError);
    }
    let k = AddV::new(q);
    let n = a.len();
    let mut i = 0;
    while i + 32 <= n {
        store(out, i, 32, k.add32(&a[i..], &b[i..]));
        i += 32;
    }
    if i < n {
        let (mut ta, mut tb) = ([0i8; 32], [0i8; 32]);
        ta[..n - i].copy_from_slice(&a[i..]);
        tb[..n - i].copy_from_slice(&b[i..]);
        store(out, i, n - i, k.add32(&ta, &tb));
    }
    Ok(())
}

/// [`ops::add_in_place`] with AVX2 (every add).
pub fn add_in_place(a: &mut [i8], b: &[i8], q: &ops::AddQuant) -> Result<(), KernelError> {
    if a.len() != b.len() {
        return Err(KernelError);
    }
    let k = AddV::new(q);
    let n = a.len();
    let mut i = 0;
    while i + 32 <= n {
        let v = k.add32(&a[i..], &b[i..]);
        store(a, i, 32, v);
        i += 32;
    }
    if i < n {
        let (mut ta, mut tb) = ([0i8; 32], [0i8; 32]);
        ta[..n - i].copy_from_slice(&a[i..]);
        tb[..n - i].copy_from_slice(&b[i..]);
        let v = k.add32(&ta, &tb);
        store(a, i, n - i, v);
    }
    Ok(())
}

// ------------------------------------------------------------------------------------------
// 3×3 convolution of an int8 tensor to a few channels (the decoder's 8 → 1 head).

/// Most output channels [`conv3x3`] takes (each is a dot product over the 3 × 3 patch).
pub const MAX_CONV_OUT: usize = 8;
const MAX_SEG_CHUNKS: usize = (3 * MAX_CHANNELS).div_ceil(16);

/// [`ops::conv3x3`] of an int8 tensor at stride 1 to at most [`MAX_CONV_OUT`] channels with
/// AVX2: per output pixel and channel, the patch is three contiguous `3·cin`-byte segments of
/// the staged padded rows (zero point in the pad, folded into the bias), sign-extended sixteen
/// at a time against zero-padded weights, summed across lanes, requantised. `None` for other
/// layers.
pub fn conv3x3(
    src: &[i8],
    row_stride: usize,
    s: Shape,
    out: &mut [i8],
    cout: usize,
    layer: &Layer<'_>,
) -> Option<Result<Shape, KernelError>> {
    let cin = s.c;
    let os = match ok(cout
        .checked_mul(9 * cin)
        .ok_or(KernelError)
        .and_then(|wl| ops::check_3x3(src, row_stride, s, out, cout, wl, layer)))
    {
        Ok(os) => os,
        Err(e) => return e,
    };
    if layer.stride != 1
        || cin > MAX_CHANNELS
        || cout > MAX_CONV_OUT
        || (s.w + 2) * cin > MAX_ROW_BYTES
        || !all_hi(layer, cout)
    {
        return None;
    }
    let w = layer.weights;
    let zp = layer.in_zp;
    let prep = Prep::new(layer, cout, 9 * cin, false, quant::X_MAX_I8);
    let nar = prep.nar.is_some();
    let rqs: [RqV; MAX_CONV_OUT] = core::array::from_fn(|co| {
        let c = co.min(cout - 1);
        rq_lanes(layer, &prep, |_| c)
    });
    with_rq!(nar, R => {
        let head = Head::<R> {
            cin,
            cout,
            zp8: zp as i8,
            rqs: &rqs,
            out: Out::new(layer),
        };
        if cin == 8 && (s.w + 2) * 8 <= HEAD8_ROW {
            head.run8(w, src, row_stride, s, os, out);
        } else {
            head.run_any(&head_weights(w, cin, cout), src, row_stride, s, os, out);
        }
    });
    Some(Ok(os))
}

/// Longest padded `i16` row of [`Head::run8`] (Kitti's head input is 157 × 8).
const HEAD8_ROW: usize = 2048;

/// [`head_weights`]' table.
type HeadWeights = [[[m256i; MAX_SEG_CHUNKS]; 3]; MAX_CONV_OUT];

/// A head's weight chunks for [`Head::run_any`]: `wv[co][ky][k]`, the weights of bytes
/// `16k .. 16k + 16` of row ky's segment (`3·cin` bytes), zero past its end.
fn head_weights(w: &[u8], cin: usize, cout: usize) -> HeadWeights {
    let seg = 3 * cin;
    let nc = seg.div_ceil(16);
    let mut wv = [[[zeroed_m256i(); MAX_SEG_CHUNKS]; 3]; MAX_CONV_OUT];
    for co in 0..cout.min(MAX_CONV_OUT) {
        let wc = &w[co * 9 * cin..(co + 1) * 9 * cin];
        for (ky, wk) in wv[co].iter_mut().enumerate() {
            for (k, v) in wk[..nc].iter_mut().enumerate() {
                let lanes: [i16; 16] = core::array::from_fn(|l| {
                    let i = 16 * k + l;
                    if i < seg {
                        i16::from(wc[ky * seg + i] as i8)
                    } else {
                        0
                    }
                });
                *v = m256i::from(lanes);
            }
        }
    }
    wv
}

/// A 3×3 head layer's requantisation and input zero point; `R`: requantised narrow ([`rq`]).
struct Head<'a, const R: bool> {
    cin: usize,
    cout: usize,
    zp8: i8,
    rqs: &'a [RqV; MAX_CONV_OUT],
    out: Out,
}

impl<const R: bool> Head<'_, R> {
    /// The layer for eight input channels (the network's decoder → head), two output pixels a
    /// pass from `i16` rows: pixels `x, x + 1` of a staged row are one vector `P0` and `x + 2,
    /// x + 3` the next, `P1`, so output `x`'s three taps of the row are `P0·(w0, w1) +
    /// P1·(w2, 0)` and output `x + 1`'s `P0·(0, w0) + P1·(w1, w2)` (each `wk` the tap's eight
    /// channels): two loads and four `vpmaddwd` per row for the pair, where the generic path
    /// loads, sign-extends and multiplies four overlapping chunks. `w`: the layer's weights.
    fn run8(&self, w: &[u8], src: &[i8], row_stride: usize, s: Shape, os: Shape, out: &mut [i8]) {
        let (cout, zp8) = (self.cout, self.zp8);
        // Weight vectors per output channel and kernel row: (w0, w1), (w2, 0), (0, w0), (w1, w2).
        let mut wq = [[[zeroed_m256i(); 4]; 3]; MAX_CONV_OUT];
        for (co, wc) in wq.iter_mut().enumerate().take(cout) {
            for (ky, v) in wc.iter_mut().enumerate() {
                let tap = |kx: usize| -> [i16; 8] {
                    core::array::from_fn(|c| {
                        w.get(co * 72 + ky * 24 + kx * 8 + c)
                            .map_or(0, |&b| i16::from(b as i8))
                    })
                };
                let (t0, t1, t2, z) = (tap(0), tap(1), tap(2), [0i16; 8]);
                let two = |a: [i16; 8], b: [i16; 8]| -> m256i {
                    m256i::from(core::array::from_fn::<i16, 16, _>(|l| {
                        if l < 8 {
                            a[l]
                        } else {
                            b[l - 8]
                        }
                    }))
                };
                *v = [two(t0, t1), two(t2, z), two(z, t0), two(t1, t2)];
            }
        }
        // Three padded `i16` rows in a ring; past a row's end the zero point (read by the pass
        // pairs past the output row, which are not stored).
        let mut rows = [[i16::from(zp8); HEAD8_ROW + 64]; 3];
        let mut tag = [isize::MIN; 3];
        let row = s.w * 8;
        for oy in 0..os.h {
            ring_update(oy, 1, s.h, &mut tag, |r, iy| {
                let line = iy.map(|iy| &src[iy * row_stride..iy * row_stride + row]);
                stage16(&mut rows[r][..(s.w + 2) * 8 + 64], line, 8, zp8);
            });
            let rs: [&[i16]; 3] = core::array::from_fn(|ky| &rows[(oy + ky) % 3][..]);
            let orow = &mut out[oy * os.w * cout..(oy + 1) * os.w * cout];
            for (co, (wc, rc)) in wq.iter().zip(self.rqs).take(cout).enumerate() {
                let mut ox0 = 0;
                while ox0 < os.w {
                    // Eight outputs, four pairs; lane sums reduced across lanes at the end.
                    let mut accs = [zeroed_m256i(); 8];
                    for p in 0..4 {
                        let at = (ox0 + 2 * p) * 8;
                        for (r, wk) in rs.iter().zip(wc) {
                            // `ox0 ≤ os.w − 1` and `(os.w + 2)·8 ≤ HEAD8_ROW`, so `at + 32 ≤
                            // (os.w + 9)·8 < HEAD8_ROW + 64`: always in the buffer.
                            let Some(win) = r.get(at..at + 32) else {
                                continue;
                            };
                            let (pv, _) = win.as_chunks::<16>();
                            let (p0, p1) = (m256i::from(pv[0]), m256i::from(pv[1]));
                            let md = mul_i16_horizontal_add_m256i;
                            accs[2 * p] = add_i32_m256i(
                                accs[2 * p],
                                add_i32_m256i(md(p0, wk[0]), md(p1, wk[1])),
                            );
                            accs[2 * p + 1] = add_i32_m256i(
                                accs[2 * p + 1],
                                add_i32_m256i(md(p0, wk[2]), md(p1, wk[3])),
                            );
                        }
                    }
                    self.put8(&accs, rc, orow, ox0, os.w, co);
                    ox0 += 8;
                }
            }
        }
    }

    /// Outputs `ox0 ‥ ox0 + 8` of channel `co` (those below `ow`) of an output row, from the
    /// eight outputs' lane sums.
    #[inline(always)]
    fn put8(&self, accs: &[m256i; 8], rc: &RqV, orow: &mut [i8], ox0: usize, ow: usize, co: usize) {
        let q = rq::<R>(add_i32_m256i(hsum8(accs), rc.start::<R>()), rc);
        let v: [i8; 32] = self.out.pack4::<R>(q, q, q, q).into();
        let n = (ow - ox0).min(8);
        if self.cout == 1 {
            orow[ox0..ox0 + n].copy_from_slice(&v[..n]);
        } else {
            for (l, &b) in v[..n].iter().enumerate() {
                orow[(ox0 + l) * self.cout + co] = b;
            }
        }
    }

    /// Any input channel count, the weights as [`head_weights`]; the segment's chunk count
    /// `nc` a constant for up to 4 chunks (21 channels in), so each patch is read through one
    /// checked window and fixed offsets.
    fn run_any(
        &self,
        wv: &HeadWeights,
        src: &[i8],
        row_stride: usize,
        s: Shape,
        os: Shape,
        out: &mut [i8],
    ) {
        match (3 * self.cin).div_ceil(16) {
            1 => self.run::<1>(wv, src, row_stride, s, os, out),
            2 => self.run::<2>(wv, src, row_stride, s, os, out),
            3 => self.run::<3>(wv, src, row_stride, s, os, out),
            4 => self.run::<4>(wv, src, row_stride, s, os, out),
            _ => self.run::<MAX_SEG_CHUNKS>(wv, src, row_stride, s, os, out),
        }
    }

    /// The layer with `NC` 16-byte chunks per row segment; `NC = MAX_SEG_CHUNKS` takes any
    /// count (read at run time). The last chunk's bytes past the segment have zero weights and
    /// read staged bytes or the slack.
    fn run<const NC: usize>(
        &self,
        wv: &HeadWeights,
        src: &[i8],
        row_stride: usize,
        s: Shape,
        os: Shape,
        out: &mut [i8],
    ) {
        let (cin, cout, zp8) = (self.cin, self.cout, self.zp8);
        // The segment's chunks: the constant, except in the catch-all instance.
        let nc = if NC == MAX_SEG_CHUNKS {
            (3 * cin).div_ceil(16)
        } else {
            NC
        };
        // Stride 1: three padded rows in the ring (no even/odd split, so no second buffer).
        let mut rows = [[zp8; MAX_ROW_BYTES + SLACK]; 3];
        let mut tag = [isize::MIN; 3];
        let row = s.w * cin;
        for oy in 0..os.h {
            ring_update(oy, 1, s.h, &mut tag, |r, iy| {
                let line = iy.map(|iy| &src[iy * row_stride..iy * row_stride + row]);
                stage(&mut rows[r], line, s.w, cin, zp8);
            });
            let rs: [&[i8]; 3] = core::array::from_fn(|ky| &rows[(oy + ky) % 3][..]);
            let orow = &mut out[oy * os.w * cout..(oy + 1) * os.w * cout];
            for (co, (wc, rc)) in wv.iter().zip(self.rqs).take(cout).enumerate() {
                let wc: [&[m256i]; 3] = core::array::from_fn(|ky| &wc[ky][..NC]);
                // Eight output pixels at a time (the last group repeats its last pixel), each a
                // dot product over its patch, reduced across lanes into one vector.
                let mut ox0 = 0;
                while ox0 < os.w {
                    let mut accs = [zeroed_m256i(); 8];
                    for (l, acc) in accs.iter_mut().enumerate() {
                        let at = (ox0 + l).min(os.w - 1) * cin;
                        for (r, wk) in rs.iter().zip(wc) {
                            // One checked window per row; the chunks are fixed offsets in it.
                            let (win, _) = r.get(at..at + 16 * nc).unwrap_or(&[]).as_chunks::<16>();
                            for (x, &wv) in win.iter().zip(wk) {
                                let x = convert_to_i16_m256i_from_i8_m128i(m128i::from(*x));
                                *acc = add_i32_m256i(*acc, mul_i16_horizontal_add_m256i(x, wv));
                            }
                        }
                    }
                    self.put8(&accs, rc, orow, ox0, os.w, co);
                    ox0 += 8;
                }
            }
        }
    }
}

/// Lane `l` of the result is the sum of the eight lanes of `a[l]`.
#[inline(always)]
fn hsum8(a: &[m256i; 8]) -> m256i {
    let h01 = add_horizontal_i32_m256i(a[0], a[1]);
    let h23 = add_horizontal_i32_m256i(a[2], a[3]);
    let h45 = add_horizontal_i32_m256i(a[4], a[5]);
    let h67 = add_horizontal_i32_m256i(a[6], a[7]);
    // [a0 a1 a2 a3 | a0 a1 a2 a3] halves, and the same for a4‥a7.
    let lo = add_horizontal_i32_m256i(h01, h23);
    let hi = add_horizontal_i32_m256i(h45, h67);
    add_i32_m256i(
        permute2z_m256i::<0x20>(lo, hi),
        permute2z_m256i::<0x31>(lo, hi),
    )
}
