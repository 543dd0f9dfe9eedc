//! Tests of the runtime: kernels against references, the format's errors, fuzzing, golden bytes.

use super::format::{self, tag, Op};
use super::ops::{self, AddQuant, Channels, Layer, OutQuant, Shape};
use super::quant::Multiplier;
use super::*;
use crate::rng::Rng;
use proptest::prelude::*;
use std::vec;
use std::vec::Vec;

/// A minimal encoder of the wire format (the host's is postcard + serde; the golden-bytes test
/// pins both to the same bytes).
#[derive(Default)]
pub(crate) struct Enc(pub Vec<u8>);

impl Enc {
    fn varint(&mut self, mut v: u64) -> &mut Self {
        loop {
            let b = (v & 0x7f) as u8;
            v >>= 7;
            if v == 0 {
                self.0.push(b);
                return self;
            }
            self.0.push(b | 0x80);
        }
    }
    fn u8(&mut self, v: u8) -> &mut Self {
        self.0.push(v);
        self
    }
    fn i8(&mut self, v: i8) -> &mut Self {
        self.u8(v as u8)
    }
    fn i16(&mut self, v: i16) -> &mut Self {
        self.varint(u64::from(((v << 1) ^ (v >> 15)) as u16))
    }
    fn bytes(&mut self, b: &[u8]) -> &mut Self {
        self.varint(b.len() as u64);
        self.0.extend_from_slice(b);
        self
    }
}

#[derive(Clone, Debug)]
pub(crate) struct ConvSpec {
    pub kind: u32,
    pub input: u8,
    pub stride: u8,
    pub cout: u16,
    pub in_zp: i8,
    pub out: OutQuant,
    pub weights: Vec<u8>,
    pub channels: Vec<u8>,
}

#[derive(Clone, Debug)]
pub(crate) enum OpSpec {
    Conv(ConvSpec),
    Add(u8, u8, AddQuant),
    Sigmoid(u8, Vec<u8>),
}

pub(crate) fn encode(h: u16, w: u16, ops: &[OpSpec]) -> Vec<u8> {
    let mut e = Enc::default();
    e.0.extend_from_slice(&format::MAGIC);
    e.varint(u64::from(format::VERSION))
        .varint(u64::from(h))
        .varint(u64::from(w))
        .varint(ops.len() as u64);
    let outq = |e: &mut Enc, q: OutQuant| {
        e.i8(q.zero_point).i8(q.lo).i8(q.hi);
    };
    for op in ops {
        match op {
            OpSpec::Conv(c) => {
                e.varint(u64::from(c.kind))
                    .u8(c.input)
                    .u8(c.stride)
                    .varint(u64::from(c.cout))
                    .i8(c.in_zp);
                outq(&mut e, c.out);
                e.bytes(&c.weights).bytes(&c.channels);
            }
            OpSpec::Add(a, b, q) => {
                e.varint(u64::from(tag::ADD))
                    .u8(*a)
                    .u8(*b)
                    .i8(q.a_zp)
                    .i8(q.b_zp)
                    .i16(q.a_k)
                    .i16(q.b_k)
                    .u8(q.shift);
                outq(&mut e, q.out);
            }
            OpSpec::Sigmoid(t, table) => {
                e.varint(u64::from(tag::SIGMOID)).u8(*t).bytes(table);
            }
        }
    }
    let c = format::checksum(&e.0);
    e.0.extend_from_slice(&c.to_le_bytes());
    e.0
}

/// Re-seals a (mutated) blob with a correct checksum so the fuzzer reaches the op parser.
fn reseal(blob: &mut [u8]) {
    if blob.len() >= 8 {
        let n = blob.len() - 8;
        let c = format::checksum(&blob[..n]);
        blob[n..].copy_from_slice(&c.to_le_bytes());
    }
}

fn channel_table(rng: &mut Rng, n: usize, m_lo: f64, m_hi: f64, bias: i32) -> Vec<u8> {
    let mut v = Vec::new();
    for _ in 0..n {
        let b = rng.below(2 * bias as u32 + 1) as i32 - bias;
        let m = Multiplier::from_f64(m_lo + (m_hi - m_lo) * f64::from(rng.next_f32())).unwrap();
        v.extend_from_slice(&b.to_le_bytes());
        v.extend_from_slice(&m.mantissa.to_le_bytes());
        v.push(m.shift as u8);
    }
    v
}

/// Re-rounds each channel's multiplier of a conv spec as the exporter does
/// ([`Multiplier::for_bound`]: narrow where the channel's accumulator bound allows), for inputs
/// of magnitude `≤ x_max`; `per` weights a channel, laid out `[c][per]` or (`depthwise`)
/// `[per][c]`.
fn narrow_spec(spec: &mut ConvSpec, per: usize, depthwise: bool, x_max: u64) {
    narrow_spec_bits(spec, per, depthwise, x_max, 31);
}

/// [`narrow_spec`] with at most `bits` significant mantissa bits: few bits make exact ties of
/// the rounding (`x·mant ≡ 2^(k−1) mod 2^k`) common, where random Q31 multipliers almost never
/// give one.
fn narrow_spec_bits(spec: &mut ConvSpec, per: usize, depthwise: bool, x_max: u64, bits: u32) {
    let n = usize::from(spec.cout);
    for c in 0..n {
        let at = |i: usize| if depthwise { i * n + c } else { c * per + i };
        let ws = (0..per).map(|i| spec.weights[at(i)] as i8);
        let r = &mut spec.channels[9 * c..9 * c + 9];
        let bias = i32::from_le_bytes([r[0], r[1], r[2], r[3]]);
        let m = Multiplier::new(i32::from_le_bytes([r[4], r[5], r[6], r[7]]), r[8] as i8).unwrap();
        let bound = super::quant::acc_bound(bias, i32::from(spec.in_zp), ws, x_max);
        let mut q = Multiplier::for_bound(m.to_f64(), bound).unwrap();
        if bits < 31 {
            q = Multiplier::from_f64_bits(q.to_f64(), bits).unwrap();
        }
        r[4..8].copy_from_slice(&q.mantissa.to_le_bytes());
        r[8] = q.shift as u8;
    }
}

fn rand_bytes(rng: &mut Rng, n: usize) -> Vec<u8> {
    (0..n).map(|_| (rng.next_u32() >> 24) as u8).collect()
}

fn rand_out(rng: &mut Rng, relu: bool) -> OutQuant {
    let zp = (rng.below(80) as i32 - 40) as i8;
    if relu {
        OutQuant {
            zero_point: zp,
            lo: zp,
            hi: (i32::from(zp) + 60 + rng.below(60) as i32).min(127) as i8,
        }
    } else {
        OutQuant {
            zero_point: zp,
            lo: -128,
            hi: 127,
        }
    }
}

pub(crate) fn conv_spec(
    rng: &mut Rng,
    kind: u32,
    input: u8,
    cin: usize,
    cout: usize,
    stride: u8,
    in_zp: i8,
) -> ConvSpec {
    let (wn, cn) = match kind {
        tag::CONV3X3 => (9 * cin * cout, cout),
        tag::DEPTHWISE3X3 => (9 * cin, cin),
        _ => (cin * cout, cout),
    };
    // Multipliers that keep outputs mostly in range: ~1 / (sqrt(fan_in) · 200).
    let fan = (wn / cn) as f64;
    let m = 1.0 / (fan.sqrt() * 200.0);
    ConvSpec {
        kind,
        input,
        stride,
        cout: cn as u16,
        in_zp,
        out: {
            let relu = rng.below(2) == 0;
            rand_out(rng, relu)
        },
        weights: rand_bytes(rng, wn),
        channels: channel_table(rng, cn, m * 0.5, m * 2.0, 2000),
    }
}

/// A random pointwise layer `cin → cout` over `n` pixels with a network's multipliers: its
/// input and its spec (`out`, when given, replaces the spec's output quantisation).
fn pointwise_case(
    rng: &mut Rng,
    n: usize,
    cin: usize,
    cout: usize,
    zp: i8,
    out: Option<OutQuant>,
) -> (Vec<i8>, ConvSpec) {
    let src = rand_bytes(rng, n * cin)
        .into_iter()
        .map(|b| b as i8)
        .collect();
    let mut spec = conv_spec(rng, tag::POINTWISE, 1, cin, cout, 1, zp);
    if let Some(out) = out {
        spec.out = out;
    }
    let m = 1.0 / ((cin as f64).sqrt() * 200.0);
    spec.channels = channel_table(rng, cout, m * 0.5, m * 2.0, 2000);
    (src, spec)
}

/// The kernels' view of `spec`.
fn layer_of(spec: &ConvSpec) -> Layer<'_> {
    Layer {
        weights: &spec.weights,
        channels: Channels::new(&spec.channels, usize::from(spec.cout)).unwrap(),
        in_zp: i32::from(spec.in_zp),
        out: spec.out,
        stride: usize::from(spec.stride),
    }
}

fn sigmoid_table() -> Vec<u8> {
    (0..256)
        .map(|i| {
            let x = (i as f64 - 128.0) / 16.0;
            (255.0 / (1.0 + libm::exp(-x)) + 0.5) as u8
        })
        .collect()
}

/// An exporter's residual add: factors near `2^shift` (scales within 4× of the output's).
fn add_quant(rng: &mut Rng, a_zp: i8, b_zp: i8) -> AddQuant {
    let shift = 12 + rng.below(4) as u8;
    let k = |rng: &mut Rng| (rng.below(1 << shift) + (1 << (shift - 1))) as i16;
    AddQuant {
        a_zp,
        b_zp,
        a_k: k(rng),
        b_k: k(rng),
        shift,
        out: rand_out(rng, false),
    }
}

/// Any residual add the format admits: factors over all of `i16`, any shift.
fn add_quant_any(rng: &mut Rng, a_zp: i8, b_zp: i8) -> AddQuant {
    let k = |rng: &mut Rng| (rng.next_u64() >> 48) as u16 as i16;
    AddQuant {
        a_zp,
        b_zp,
        a_k: k(rng),
        b_k: k(rng),
        shift: rng.below(u32::from(quant::MAX_ADD_SHIFT) + 1) as u8,
        out: rand_out(rng, false),
    }
}

/// A small MobileNetV2-shaped network: stem s2, dw s2, pw, inverted residual, dw s2, head.
pub(crate) fn small_net(seed: u64, h: u16, w: u16) -> Vec<u8> {
    let mut rng = Rng::new(seed);
    let c1 = conv_spec(&mut rng, tag::CONV3X3, 0, 1, 6, 2, 0);
    let c2 = conv_spec(&mut rng, tag::DEPTHWISE3X3, 1, 6, 6, 2, c1.out.zero_point);
    let c3 = conv_spec(&mut rng, tag::POINTWISE, 2, 6, 8, 1, c2.out.zero_point);
    let c4 = conv_spec(&mut rng, tag::POINTWISE, 3, 8, 16, 1, c3.out.zero_point);
    let c5 = conv_spec(&mut rng, tag::DEPTHWISE3X3, 4, 16, 16, 1, c4.out.zero_point);
    let c6 = conv_spec(&mut rng, tag::POINTWISE, 5, 16, 8, 1, c5.out.zero_point);
    let add = add_quant(&mut rng, c3.out.zero_point, c6.out.zero_point);
    let c8 = conv_spec(&mut rng, tag::DEPTHWISE3X3, 7, 8, 8, 2, add.out.zero_point);
    let c9 = conv_spec(&mut rng, tag::CONV3X3, 8, 8, 1, 1, c8.out.zero_point);
    encode(
        h,
        w,
        &[
            OpSpec::Conv(c1),
            OpSpec::Conv(c2),
            OpSpec::Conv(c3),
            OpSpec::Conv(c4),
            OpSpec::Conv(c5),
            OpSpec::Conv(c6),
            OpSpec::Add(3, 6, add),
            OpSpec::Conv(c8),
            OpSpec::Conv(c9),
            OpSpec::Sigmoid(9, sigmoid_table()),
        ],
    )
}

fn image(w: usize, h: usize, seed: u64) -> Vec<u8> {
    let mut px = vec![0u8; w * h];
    crate::workload::test_pattern(&mut px, w, h, seed);
    px
}

fn run(blob: &[u8], px: &[u8], w: usize, h: usize, kernels: Kernels) -> Vec<u8> {
    let m = Model::parse(blob).unwrap();
    let img = ImageView::packed(px, w, h).unwrap();
    let mut arena = vec![0i8; m.arena_bytes()];
    let mut out = vec![0u8; m.output_shape().len().unwrap()];
    let st = m
        .run_into(&img, &mut arena, &mut out, &Config { kernels })
        .unwrap();
    assert_eq!(st.macs, m.macs());
    out
}

#[test]
fn small_net_runs_fast_equals_reference() {
    let (w, h) = (40usize, 24usize);
    let blob = small_net(7, h as u16, w as u16);
    let m = Model::parse(&blob).unwrap();
    assert_eq!(m.output_shape(), Shape::new(3, 5, 1));
    let px = image(w, h, 3);
    let a = run(&blob, &px, w, h, Kernels::Reference);
    let b = run(&blob, &px, w, h, Kernels::Fast);
    assert_eq!(a, b);
    // Not degenerate: the grid varies.
    assert!(a.iter().max() != a.iter().min(), "{a:?}");
    // The grid is a costmap: sampled bilinearly at keypoints, exact at cell centres.
    let view = crate::costmap::CostmapView::new(&a, 5, 3, 8).unwrap();
    assert_eq!(view.sample(8.0 + 3.5, 3.5), a[1]);
    assert_eq!(view.sample(16.0 + 3.5, 8.0 + 3.5), a[5 + 2]);
}

#[test]
fn arena_plan_keeps_live_tensors_disjoint() {
    let blob = small_net(1, 24, 40);
    let m = Model::parse(&blob).unwrap();
    let n = m.ops().len();
    let mut last = [0usize; MAX_TENSORS];
    for (i, op) in m.ops().iter().enumerate() {
        for t in op_inputs(op).into_iter().flatten() {
            last[usize::from(t)] = i;
        }
    }
    let mut need = 0;
    for t in 1..n {
        let (a0, a1) = m.range(t);
        need = need.max(a1);
        for u in 1..t {
            let (b0, b1) = m.range(u);
            let together = u - 1 <= last[t].max(t - 1) && t - 1 <= last[u].max(u - 1);
            // The in-place residual: the add's output reuses its skip input, which dies there.
            let in_place = matches!(m.ops()[t - 1], Op::Add { a, .. } if usize::from(a) == u && last[u] == t - 1);
            if in_place {
                assert_eq!((a0, a1), (b0, b1));
            } else if together {
                assert!(
                    a1 <= b0 || b1 <= a0,
                    "tensors {u} and {t} overlap while alive"
                );
            }
        }
    }
    assert_eq!(need, m.arena_bytes());
    // Smaller than keeping every tensor.
    let all: usize = (1..n)
        .map(|t| m.tensor_shape(t).unwrap().len().unwrap())
        .sum();
    assert!(m.arena_bytes() < all);
}

#[test]
fn conv_reference_matches_hand_computation() {
    // 1-channel 3×3 image, one output channel, all weights 1, bias 0, multiplier 1/2.
    let px = [1u8, 2, 3, 4, 5, 6, 7, 8, 9];
    let ch = {
        let mut v = Vec::new();
        v.extend_from_slice(&0i32.to_le_bytes());
        v.extend_from_slice(&(1i32 << 30).to_le_bytes());
        v.push(0);
        v
    };
    let layer = Layer {
        weights: &[1u8; 9],
        channels: Channels::new(&ch, 1).unwrap(),
        in_zp: 0,
        out: OutQuant {
            zero_point: -10,
            lo: -128,
            hi: 127,
        },
        stride: 1,
    };
    let mut out = [0i8; 9];
    ops::conv3x3(&px, 3, Shape::new(3, 3, 1), &mut out, 1, &layer).unwrap();
    // Centre: sum 45 → 22.5 → 23 (half up) − 10 = 13. Corner (0,0): 1+2+4+5 = 12 → 6 − 10.
    assert_eq!(out[4], 13);
    assert_eq!(out[0], -4);
    // Stride 2 on a 3×3 input gives 2×2, top-left equal to stride 1's.
    let mut o2 = [0i8; 4];
    let l2 = Layer { stride: 2, ..layer };
    let s = ops::conv3x3(&px, 3, Shape::new(3, 3, 1), &mut o2, 1, &l2).unwrap();
    assert_eq!(s, Shape::new(2, 2, 1));
    assert_eq!(o2, [out[0], out[2], out[6], out[8]]);
    // Wrong sizes are an error, not a panic.
    assert!(ops::conv3x3(&px[..8], 3, Shape::new(3, 3, 1), &mut out, 1, &layer).is_err());
    assert!(ops::pointwise(&[0i8; 3], Shape::new(1, 1, 3), &mut [0i8; 1], 2, &layer).is_err());
}

/// Every pair of input bytes through every add kernel, at shifts where exact ties are common
/// (factors ±1, ±3 at shift 1, …), against the definition evaluated on `i64`: one rounding, half
/// up, then the zero point and the clamp.
#[test]
fn add_kernels_round_ties_up() {
    // (a_k, b_k, shift) and [a_zp, b_zp, zp, lo, hi].
    let cases: [((i16, i16, u8), [i8; 5]); 7] = [
        ((1, 1, 1), [0, 0, 0, -128, 127]),
        ((3, -1, 1), [5, -7, 3, -128, 127]),
        ((-5, 7, 2), [-128, 127, -20, -100, 90]),
        ((1, 1, 0), [0, 0, 0, -128, 127]),
        ((16384, 8192, 14), [10, -20, -3, -128, 127]),
        ((-32768, 32767, 23), [1, -1, 100, -128, 127]),
        ((12345, -23456, 30), [-128, 127, -128, -128, 127]),
    ];
    let xs: Vec<i8> = (0..65536u32).map(|i| (i & 255) as u8 as i8).collect();
    let ys: Vec<i8> = (0..65536u32).map(|i| (i >> 8) as u8 as i8).collect();
    for ((a_k, b_k, shift), [a_zp, b_zp, zp, lo, hi]) in cases {
        let q = AddQuant {
            a_zp,
            b_zp,
            a_k,
            b_k,
            shift,
            out: OutQuant {
                zero_point: zp,
                lo,
                hi,
            },
        };
        let want: Vec<i8> = xs
            .iter()
            .zip(&ys)
            .map(|(&x, &y)| {
                let acc = (i64::from(x) - i64::from(a_zp)) * i64::from(a_k)
                    + (i64::from(y) - i64::from(b_zp)) * i64::from(b_k);
                let half = (1i64 << shift) >> 1;
                let r = (acc + half) >> shift;
                (r + i64::from(zp)).clamp(i64::from(lo), i64::from(hi)) as i8
            })
            .collect();
        let mut got = vec![0i8; xs.len()];
        ops::add(&xs, &ys, &mut got, &q).unwrap();
        assert_eq!(got, want, "reference, {q:?}");
        wide::add(&xs, &ys, &mut got, &q).unwrap();
        assert_eq!(got, want, "wide, {q:?}");
        fast::add(&xs, &ys, &mut got, &q).unwrap();
        assert_eq!(got, want, "fast, {q:?}");
        let mut inplace = xs.clone();
        fast::add_in_place(&mut inplace, &ys, &q).unwrap();
        assert_eq!(inplace, want, "fast in place, {q:?}");
    }
}

#[test]
fn add_rescales_both_inputs() {
    // s_a = 0.1, s_b = 0.05, s_out = 0.1: out = a_real + b_real in units of 0.1, so
    // a_k = 2^14 · 1 and b_k = 2^14 · 0.5.
    let q = AddQuant {
        a_zp: 10,
        b_zp: -20,
        a_k: 1 << 14,
        b_k: 1 << 13,
        shift: 14,
        out: OutQuant {
            zero_point: 0,
            lo: -128,
            hi: 127,
        },
    };
    let a = [20i8, 10, -100, 127];
    let b = [0i8, -20, 100, 127];
    let mut o = [0i8; 4];
    ops::add(&a, &b, &mut o, &q).unwrap();
    let mut in_place = a;
    ops::add_in_place(&mut in_place, &b, &q).unwrap();
    assert_eq!(in_place, o);
    // a: (20−10)·0.1 = 1.0, b: 20·0.05 = 1.0 → 2.0 = 20. Then 0, (−110·0.1 + 120·0.05) = −5 → −50.
    assert_eq!(o, [20, 0, -50, 127]);
}

#[test]
fn image_stem_fast_equals_reference() {
    let mut rng = Rng::new(77);
    for (h, w, stride, cout) in [
        (24usize, 40usize, 2u8, 4usize),
        (9, 7, 1, 3),
        (5, 6, 2, 8),
        (1, 1, 2, 4),
    ] {
        let stride_px = w + 5;
        let img = rand_bytes(&mut rng, h * stride_px);
        let spec = conv_spec(&mut rng, tag::CONV3X3, 0, 1, cout, stride, 0);
        let layer = Layer {
            weights: &spec.weights,
            channels: Channels::new(&spec.channels, cout).unwrap(),
            in_zp: 0,
            out: spec.out,
            stride: usize::from(stride),
        };
        let shape = Shape::new(h, w, 1);
        let n = shape.strided(usize::from(stride), cout).len().unwrap();
        let (mut a, mut b) = (vec![0i8; n], vec![0i8; n]);
        ops::conv3x3(&img, stride_px, shape, &mut a, cout, &layer).unwrap();
        fast::conv3x3_image(&img, stride_px, shape, &mut b, cout, &layer).unwrap();
        assert_eq!(a, b, "{h}x{w} s{stride}");
    }
}

/// The Cortex-M7 depthwise and one-channel stem kernels against the reference on output rows
/// around and past their 256-output accumulator segment (one, two and three segments, odd and
/// even input widths), both strides, a multiplier of 1/4 or more (the general rounding path),
/// and both clamp forms. Exhaustive where the proptest's rows (under 9 px) never reach.
#[test]
fn mcu_row_passes_long_rows() {
    let mut rng = Rng::new(31);
    for (w, stride) in [
        (511usize, 2u8),
        (512, 2),
        (513, 2),
        (256, 1),
        (257, 1),
        (600, 1),
    ] {
        for (relu, scale) in [(false, 1.0), (true, 1.0), (false, 3000.0)] {
            let (h, c) = (3usize, 3usize);
            let zp = (rng.below(256) as i32 - 128) as i8;
            let shape = Shape::new(h, w, c);
            let src: Vec<i8> = rand_bytes(&mut rng, h * w * c)
                .into_iter()
                .map(|b| b as i8)
                .collect();
            let mut spec = conv_spec(&mut rng, tag::DEPTHWISE3X3, 1, c, c, stride, zp);
            spec.out = rand_out(&mut rng, relu);
            let m = scale / (3.0 * 200.0);
            spec.channels = channel_table(&mut rng, c, m * 0.5, m * 2.0, 2000);
            let layer = layer_of(&spec);
            let n = shape.strided(usize::from(stride), c).len().unwrap();
            let (mut a, mut b) = (vec![0i8; n], vec![0i8; n]);
            ops::depthwise3x3(&src, shape, &mut a, &layer).unwrap();
            fast::depthwise3x3_mcu(&src, shape, &mut b, &layer).unwrap();
            assert_eq!(
                a, b,
                "depthwise {w} px, stride {stride}, relu {relu}, scale {scale}"
            );
            // The stem: one channel of the u8 image, a padded row stride; channel pairs share a
            // pass, so odd output counts leave a lone last channel.
            for cout in [4usize, 1, 3, 5] {
                let zp = (rng.below(256) as i32 - 128) as i8;
                let img = rand_bytes(&mut rng, h * (w + 3));
                let mut spec = conv_spec(&mut rng, tag::CONV3X3, 0, 1, cout, stride, zp);
                spec.out = rand_out(&mut rng, relu);
                spec.channels = channel_table(&mut rng, cout, m * 0.5, m * 2.0, 2000);
                let what = std::format!("{w} px, stride {stride}, relu {relu}, scale {scale}");
                let o = check_stem(&img, w, h, &spec, &what);
                assert!(varies(&o), "stem {what}: constant output");
            }
        }
    }
    // The stem's field sums at their bound: every pixel 0 or 255 and every weight −128 or 127,
    // both signs in either channel of a pair, with multipliers that keep the ±2.9·10⁵ sums
    // inside the output range (a wrong field would not hide in the clamp).
    for (w, stride) in [(9usize, 1u8), (10, 2), (300, 1)] {
        for (pix, wa, wb) in [
            (255u8, 0x80u8, 0x7fu8),
            (255, 0x7f, 0x80),
            (0, 0x80, 0x80),
            (255, 0x80, 0x80),
        ] {
            let (h, cout) = (4usize, 5usize);
            let img: Vec<u8> = (0..h * (w + 3))
                .map(|i| if i % 7 == 3 { 255 - pix } else { pix })
                .collect();
            let mut spec = conv_spec(&mut rng, tag::CONV3X3, 0, 1, cout, stride, -128);
            spec.weights = (0..9 * cout)
                .map(|i| if (i / 9) % 2 == 0 { wa } else { wb })
                .collect();
            spec.out = rand_out(&mut rng, false);
            spec.channels = channel_table(&mut rng, cout, 1.0 / 4000.0, 1.0 / 3000.0, 20);
            let what = std::format!("extremes {w} px, stride {stride}, pixel {pix}");
            let o = check_stem(&img, w, h, &spec, &what);
            assert!(varies(&o), "stem {what}: constant output");
        }
    }
}

/// [`fast::conv3x3_mcu`] of a one-channel `w × h` image (row stride `w + 3`) against the
/// reference; returns the output.
fn check_stem(img: &[u8], w: usize, h: usize, spec: &ConvSpec, what: &str) -> Vec<i8> {
    let layer = layer_of(spec);
    let cout = usize::from(spec.cout);
    let shape = Shape::new(h, w, 1);
    let n = shape.strided(usize::from(spec.stride), cout).len().unwrap();
    let (mut a, mut b) = (vec![0i8; n], vec![0i8; n]);
    ops::conv3x3(img, w + 3, shape, &mut a, cout, &layer).unwrap();
    fast::conv3x3_mcu(img, w + 3, shape, &mut b, cout, &layer).unwrap();
    assert_eq!(a, b, "stem {cout} channels, {what}");
    a
}

/// Whether `v` holds at least two different values.
fn varies(v: &[i8]) -> bool {
    v.iter().any(|&x| x != v[0])
}

/// The AVX2 depthwise on rows that need its larger staging buffers (4 096 and 8 192 bytes),
/// both strides, and a row too wide for them (declined, so the caller falls back).
#[cfg(all(target_arch = "x86_64", target_feature = "avx2"))]
#[test]
fn avx2_depthwise_wide_rows() {
    use super::avx2;
    let mut rng = Rng::new(5);
    for (w, c, stride, taken, narrow) in [
        (60usize, 64usize, 1u8, true, false),
        (120, 64, 2, true, false),
        (126, 64, 1, true, false),
        (170, 48, 1, false, false),
        (60, 64, 1, true, true),
        (120, 64, 2, true, true),
        (126, 64, 1, true, true),
        (30, 48, 1, true, true),
        (31, 16, 2, true, true),
        (33, 4, 2, true, true),
    ] {
        let h = 3;
        let shape = Shape::new(h, w, c);
        let src: Vec<i8> = rand_bytes(&mut rng, h * w * c)
            .into_iter()
            .map(|b| b as i8)
            .collect();
        let zp = -7i8;
        let mut spec = conv_spec(&mut rng, tag::DEPTHWISE3X3, 1, c, c, stride, zp);
        if narrow {
            // Two significant bits: many exact ties.
            narrow_spec_bits(&mut spec, 9, true, super::quant::X_MAX_I8, 2);
        }
        let layer = Layer {
            weights: &spec.weights,
            channels: Channels::new(&spec.channels, c).unwrap(),
            in_zp: i32::from(zp),
            out: spec.out,
            stride: usize::from(stride),
        };
        let nf = avx2::layer_narrows(&layer, c, 9, true, super::quant::X_MAX_I8);
        assert_eq!(nf.is_some(), narrow, "{w}x{c}: narrow form");
        let n = shape.strided(usize::from(stride), c).len().unwrap();
        let (mut a, mut b) = (vec![0i8; n], vec![0i8; n]);
        ops::depthwise3x3(&src, shape, &mut a, &layer).unwrap();
        match avx2::depthwise3x3(&src, shape, &mut b, &layer) {
            Some(r) => {
                assert!(taken, "{w}x{c}: expected a decline");
                r.unwrap();
                assert_eq!(a, b, "{w}x{c} s{stride}");
            }
            None => assert!(!taken, "{w}x{c} s{stride} declined"),
        }
        // Whatever the AVX2 kernel declines, the dispatcher still computes exactly.
        fast::depthwise3x3(&src, shape, &mut b, &layer).unwrap();
        assert_eq!(a, b);
    }
}

/// The AVX2 stem with the multipliers as drawn, as the exporter narrows them, and narrowed to
/// two significant bits (many exact ties), both strides, rows with ragged tails.
#[cfg(all(target_arch = "x86_64", target_feature = "avx2"))]
#[test]
fn avx2_stem_every_requantisation() {
    use super::avx2;
    use super::quant::X_MAX_IMAGE;
    let mut rng = Rng::new(17);
    for bits in [0u32, 31, 2] {
        for stride in [1u8, 2] {
            for (h, w) in [(5usize, 37usize), (4, 70), (3, 9)] {
                let img = rand_bytes(&mut rng, h * (w + 3));
                let mut spec = conv_spec(&mut rng, tag::CONV3X3, 0, 1, 4, stride, 0);
                let m = 1.0 / (3.0 * 200.0);
                spec.channels = channel_table(&mut rng, 4, m * 0.5, m * 2.0, 2000);
                if bits > 0 {
                    narrow_spec_bits(&mut spec, 9, false, X_MAX_IMAGE, bits);
                }
                let layer = layer_of(&spec);
                let nf = avx2::layer_narrows(&layer, 4, 9, false, X_MAX_IMAGE);
                assert_eq!(nf.is_some(), bits > 0, "stem: narrow form");
                let shape = Shape::new(h, w, 1);
                let n = shape.strided(usize::from(stride), 4).len().unwrap();
                let (mut a, mut b) = (vec![0i8; n], vec![0i8; n]);
                ops::conv3x3(&img, w + 3, shape, &mut a, 4, &layer).unwrap();
                avx2::conv3x3_image(&img, w + 3, shape, &mut b, 4, &layer)
                    .expect("a network-sized stem")
                    .unwrap();
                assert_eq!(a, b, "stem {h}x{w} s{stride}, {bits} bits");
                assert!(varies(&a), "stem {h}x{w}: constant output");
            }
        }
    }
}

/// Every convolution of the committed reference model has narrow multipliers (the exporter's
/// rule), so on x86-64 the 32-bit requantisation is what runs it.
#[cfg(all(target_arch = "x86_64", target_feature = "avx2"))]
#[test]
fn reference_model_requantises_narrow() {
    use super::avx2::layer_narrows;
    use super::quant::{X_MAX_I8, X_MAX_IMAGE};
    let m = Model::parse(crate::workload::REFERENCE_QVGA_MODEL).unwrap();
    let mut convs = 0;
    for op in m.ops() {
        let (input, n, per, dw, layer) = match op {
            Op::Conv3x3 { input, cout, layer } => {
                let cin = m.tensor_shape(usize::from(*input)).unwrap().c;
                (*input, usize::from(*cout), 9 * cin, false, layer)
            }
            Op::Depthwise3x3 { input, layer } => {
                let c = m.tensor_shape(usize::from(*input)).unwrap().c;
                (*input, c, 9, true, layer)
            }
            Op::Pointwise { input, cout, layer } => {
                let cin = m.tensor_shape(usize::from(*input)).unwrap().c;
                (*input, usize::from(*cout), cin, false, layer)
            }
            _ => continue,
        };
        let x_max = if input == 0 { X_MAX_IMAGE } else { X_MAX_I8 };
        assert!(
            layer_narrows(layer, n, per, dw, x_max).is_some(),
            "op {convs}: not narrow"
        );
        convs += 1;
    }
    assert_eq!(convs, 16);
}

/// The Cortex-M7 requantisation folds the output zero point into its rounding term for
/// multipliers down to 2⁻²² and takes the general rule below: pointwise, depthwise and stem
/// kernels against the references on both sides of that edge and far below it (2⁻³⁰, where a
/// folded zero point would overflow), at the extreme zero points, with biases large enough
/// that the outputs span their range.
#[test]
fn mcu_zero_point_fold_edges() {
    let mut rng = Rng::new(41);
    let (p22, p30) = (4194304.0, 1073741824.0);
    for (m_lo, m_hi, bias) in [
        (1.05 / p22, 1.95 / p22, 1 << 28),
        (0.55 / p22, 0.95 / p22, 1 << 28),
        (1.05 / p30, 1.95 / p30, 1 << 30),
    ] {
        for zp_out in [-128i8, 127, 0, -3] {
            let out = OutQuant {
                zero_point: zp_out,
                lo: -128,
                hi: 127,
            };
            let table = |rng: &mut Rng, n: usize| channel_table(rng, n, m_lo, m_hi, bias);
            // Pointwise 16 → 5 over 7 pixels.
            let (n, cin, cout) = (7usize, 16usize, 5usize);
            let (src, mut spec) = pointwise_case(&mut rng, n, cin, cout, 9, Some(out));
            spec.channels = table(&mut rng, cout);
            let layer = layer_of(&spec);
            let shape = Shape::new(1, n, cin);
            let (mut a, mut b) = (vec![0i8; n * cout], vec![0i8; n * cout]);
            ops::pointwise(&src, shape, &mut a, cout, &layer).unwrap();
            fast::pointwise_mcu(&src, shape, &mut b, cout, &layer).unwrap();
            assert_eq!(
                a, b,
                "pointwise, multipliers {m_lo:e}.., zero point {zp_out}"
            );
            if zp_out.unsigned_abs() < 100 {
                assert!(
                    varies(&a),
                    "pointwise, zero point {zp_out}: constant output"
                );
            }
            // Depthwise and stem, 5 × 9, both strides.
            for stride in [1u8, 2] {
                let (h, w, c) = (5usize, 9usize, 3usize);
                let shape = Shape::new(h, w, c);
                let src: Vec<i8> = rand_bytes(&mut rng, h * w * c)
                    .into_iter()
                    .map(|b| b as i8)
                    .collect();
                let mut spec = conv_spec(&mut rng, tag::DEPTHWISE3X3, 1, c, c, stride, -5);
                spec.out = out;
                spec.channels = table(&mut rng, c);
                let layer = layer_of(&spec);
                let n = shape.strided(usize::from(stride), c).len().unwrap();
                let (mut a, mut b) = (vec![0i8; n], vec![0i8; n]);
                ops::depthwise3x3(&src, shape, &mut a, &layer).unwrap();
                fast::depthwise3x3_mcu(&src, shape, &mut b, &layer).unwrap();
                assert_eq!(a, b, "depthwise stride {stride}, zero point {zp_out}");
                let img = rand_bytes(&mut rng, h * (w + 3));
                let mut spec = conv_spec(&mut rng, tag::CONV3X3, 0, 1, 3, stride, 0);
                spec.out = out;
                spec.channels = table(&mut rng, 3);
                check_stem(
                    &img,
                    w,
                    h,
                    &spec,
                    &std::format!("zero point {zp_out}, multipliers {m_lo:e}.."),
                );
            }
        }
    }
}

/// The Cortex-M7 pointwise kernels against the reference: the field kernel at every width it
/// has a constant instance for (4, 16 and 48 input channels) and on its run-time loop up to
/// 64, with every remainder of its two-row blocks; the pair kernel beyond 64 inputs and the
/// byte kernel beyond the packed weights' buffer; both clamp forms. Exhaustive where the
/// proptest samples.
#[test]
fn mcu_pointwise_every_constant_width() {
    let mut rng = Rng::new(12);
    let zp = -17i8;
    // 4, 16 and 48 input channels (and the odd counts beside them) are the field kernel's
    // constant widths, 64 its widest; 65 and 96 take the pair kernel, 128 with 21 outputs the
    // byte kernel.
    for cin in [3usize, 4, 15, 16, 47, 48, 5, 20, 63, 64, 65, 96, 128] {
        for cout in [1usize, 2, 3, 4, 5, 6, 7, 16, 21] {
            for relu in [false, true] {
                let n = 3;
                let shape = Shape::new(1, n, cin);
                let out = rand_out(&mut rng, relu);
                let (src, spec) = pointwise_case(&mut rng, n, cin, cout, zp, Some(out));
                let layer = layer_of(&spec);
                let (mut a, mut b) = (vec![0i8; n * cout], vec![0i8; n * cout]);
                ops::pointwise(&src, shape, &mut a, cout, &layer).unwrap();
                fast::pointwise_mcu(&src, shape, &mut b, cout, &layer).unwrap();
                assert_eq!(a, b, "pointwise {cin}->{cout}, relu {relu}");
            }
        }
    }
}

/// The AVX2 pointwise kernel at every input width it has a constant-pair-count tile for (and
/// beside them), every output block split and pixel tails, alone and fused with the residual
/// add; the 3×3 head at every segment chunk
/// count it has a constant instance for, and the catch-all. Each with the multipliers as they
/// are (Q31) and re-rounded as the exporter does (narrow). Exhaustive where the proptest samples.
#[cfg(all(target_arch = "x86_64", target_feature = "avx2"))]
#[test]
fn avx2_pointwise_and_head_every_tile() {
    // Q31 multipliers; the exporter's narrow ones; two-bit narrow ones (many exact ties).
    for bits in [0, 31, 2] {
        avx2_pointwise_and_head_tiles(bits);
    }
}

/// [`avx2_pointwise_and_head_every_tile`] with the multipliers as drawn (`bits = 0`) or
/// narrowed to at most `bits` significant bits.
#[cfg(all(target_arch = "x86_64", target_feature = "avx2"))]
fn avx2_pointwise_and_head_tiles(bits: u32) {
    let narrow = bits > 0;
    use super::avx2;
    use super::quant::X_MAX_I8;
    let mut rng = Rng::new(11);
    let zp = 23i8;
    for cin in [4usize, 8, 16, 32, 48, 64, 3, 6, 17] {
        for cout in [8usize, 16, 24, 32, 40, 48, 64] {
            for n in [1usize, 2, 3, 4, 5, 7, 9, 13] {
                let shape = Shape::new(1, n, cin);
                let (src, mut spec) = pointwise_case(&mut rng, n, cin, cout, zp, None);
                if narrow {
                    narrow_spec_bits(&mut spec, cin, false, X_MAX_I8, bits);
                }
                let layer = layer_of(&spec);
                assert_eq!(
                    avx2::layer_narrows(&layer, cout, cin, false, X_MAX_I8).is_some(),
                    narrow,
                    "pointwise {cin}->{cout}: narrow form"
                );
                let (mut a, mut b) = (vec![0i8; n * cout], vec![0i8; n * cout]);
                ops::pointwise(&src, shape, &mut a, cout, &layer).unwrap();
                avx2::pointwise(&src, shape, &mut b, cout, &layer)
                    .expect("a network-sized pointwise layer")
                    .unwrap();
                assert_eq!(a, b, "pointwise {cin}->{cout}, {n} px");
                // Fused with the residual add onto a skip input (in place, as the planner runs it).
                let skip: Vec<i8> = rand_bytes(&mut rng, n * cout)
                    .into_iter()
                    .map(|b| b as i8)
                    .collect();
                let q = add_quant(&mut rng, -9, spec.out.zero_point);
                let mut want = skip.clone();
                ops::add_in_place(&mut want, &a, &q).unwrap();
                let mut got = skip.clone();
                avx2::pointwise_add(&src, shape, &mut got, cout, &layer, &q)
                    .expect("a network-sized fused projection")
                    .unwrap();
                assert_eq!(want, got, "pointwise+add {cin}->{cout}, {n} px");
            }
        }
    }
    // Segment chunks (3·cin bytes in 16s): 1, 2, 3, 4, and the catch-all at 5, 9 and 12.
    for cin in [5usize, 8, 16, 20, 24, 48, 64] {
        for cc in [1usize, 3, 8] {
            for (h, w) in [(1usize, 1usize), (2, 7), (3, 9), (4, 17)] {
                let shape = Shape::new(h, w, cin);
                let src: Vec<i8> = rand_bytes(&mut rng, h * w * cin)
                    .into_iter()
                    .map(|b| b as i8)
                    .collect();
                let mut spec = conv_spec(&mut rng, tag::CONV3X3, 1, cin, cc, 1, zp);
                let m = 1.0 / ((9.0 * cin as f64).sqrt() * 200.0);
                spec.channels = channel_table(&mut rng, cc, m * 0.5, m * 2.0, 2000);
                if narrow {
                    narrow_spec_bits(&mut spec, 9 * cin, false, X_MAX_I8, bits);
                }
                let layer = Layer {
                    weights: &spec.weights,
                    channels: Channels::new(&spec.channels, cc).unwrap(),
                    in_zp: i32::from(zp),
                    out: spec.out,
                    stride: 1,
                };
                // Up to 16 inputs (the network's head has 8) the bound of these random weights
                // leaves the multiplier ten bits or more; wider, it may not.
                if cin <= 16 || !narrow {
                    assert_eq!(
                        avx2::layer_narrows(&layer, cc, 9 * cin, false, X_MAX_I8).is_some(),
                        narrow,
                        "head {cin}->{cc}: narrow form"
                    );
                }
                let (mut a, mut b) = (vec![0i8; h * w * cc], vec![0i8; h * w * cc]);
                ops::conv3x3(&src, w * cin, shape, &mut a, cc, &layer).unwrap();
                avx2::conv3x3(&src, w * cin, shape, &mut b, cc, &layer)
                    .expect("a network-sized head")
                    .unwrap();
                assert_eq!(a, b, "head {cin}->{cc}, {h}x{w}");
            }
        }
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(64))]

    #[test]
    fn fast_kernels_are_bit_identical(seed in any::<u64>(), h in 1usize..9, w in 1usize..11,
                                      cin in 1usize..20, cout in 1usize..20, s2 in any::<bool>()) {
        let mut rng = Rng::new(seed);
        let stride = if s2 { 2 } else { 1 };
        let src: Vec<i8> = rand_bytes(&mut rng, h * w * cin).into_iter().map(|b| b as i8).collect();
        let img = rand_bytes(&mut rng, h * (w + 3));
        let zp = (rng.below(256) as i32 - 128) as i8;
        let shape = Shape::new(h, w, cin);
        for kind in [tag::CONV3X3, tag::DEPTHWISE3X3, tag::POINTWISE] {
            let st = if kind == tag::POINTWISE { 1 } else { stride };
            let spec = conv_spec(&mut rng, kind, 1, cin, cout, st, zp);
            let layer = Layer {
                weights: &spec.weights,
                channels: Channels::new(&spec.channels, usize::from(spec.cout)).unwrap(),
                in_zp: i32::from(zp),
                out: spec.out,
                stride: usize::from(st),
            };
            let co = usize::from(spec.cout);
            let n = shape.strided(usize::from(st), co).len().unwrap();
            let (mut a, mut b) = (vec![0i8; n], vec![0i8; n]);
            match kind {
                tag::CONV3X3 => {
                    ops::conv3x3(&src, w * cin, shape, &mut a, co, &layer).unwrap();
                    fast::conv3x3(&src, w * cin, shape, &mut b, co, &layer).unwrap();
                    prop_assert_eq!(&a, &b);
                    // The u8 image path, with a row stride wider than the image.
                    if cin == 1 {
                        let l0 = Layer { in_zp: 0, ..layer };
                        ops::conv3x3(&img, w + 3, shape, &mut a, co, &l0).unwrap();
                        fast::conv3x3_image(&img, w + 3, shape, &mut b, co, &l0).unwrap();
                        prop_assert_eq!(&a, &b);
                    }
                }
                tag::DEPTHWISE3X3 => {
                    ops::depthwise3x3(&src, shape, &mut a, &layer).unwrap();
                    fast::depthwise3x3(&src, shape, &mut b, &layer).unwrap();
                    prop_assert_eq!(&a, &b);
                }
                _ => {
                    ops::pointwise(&src, shape, &mut a, co, &layer).unwrap();
                    fast::pointwise(&src, shape, &mut b, co, &layer).unwrap();
                    prop_assert_eq!(&a, &b);
                }
            }
        }
    }

    /// The wide-SIMD kernels and the register-lean (Cortex-M7) kernels against the references,
    /// over random shapes (channel counts across the 8-lane blocks and the 6-block passes),
    /// weights, zero points, and multipliers on both sides of the `M < 1/4` fast requantisation.
    #[test]
    fn wide_and_mcu_kernels_are_bit_identical(seed in any::<u64>(), h in 1usize..7, w in 1usize..9,
                                              cin in 1usize..70, cout in 1usize..70, s2 in any::<bool>(),
                                              big in 0usize..3) {
        let mut rng = Rng::new(seed);
        let stride = if s2 { 2 } else { 1 };
        let src: Vec<i8> = rand_bytes(&mut rng, h * w * cin).into_iter().map(|b| b as i8).collect();
        let zp = (rng.below(256) as i32 - 128) as i8;
        let shape = Shape::new(h, w, cin);
        // Multiplier scale: 1 (a network's), or large enough that some channels need `rq_any`.
        let scale = [1.0, 60.0, 3000.0][big];
        for kind in [tag::DEPTHWISE3X3, tag::POINTWISE, tag::CONV3X3] {
            let st = if kind == tag::POINTWISE { 1 } else { stride };
            let mut spec = conv_spec(&mut rng, kind, 1, cin, cout, st, zp);
            let fan = match kind {
                tag::POINTWISE => cin as f64,
                tag::CONV3X3 => 9.0 * cin as f64,
                _ => 9.0,
            };
            let m = scale / (fan.sqrt() * 200.0);
            spec.channels = channel_table(&mut rng, usize::from(spec.cout), m * 0.5, m * 2.0, 2000);
            let layer = Layer {
                weights: &spec.weights,
                channels: Channels::new(&spec.channels, usize::from(spec.cout)).unwrap(),
                in_zp: i32::from(zp),
                out: spec.out,
                stride: usize::from(st),
            };
            let co = usize::from(spec.cout);
            let n = shape.strided(usize::from(st), co).len().unwrap();
            let (mut a, mut b, mut c) = (vec![0i8; n], vec![0i8; n], vec![0i8; n]);
            if kind == tag::DEPTHWISE3X3 {
                ops::depthwise3x3(&src, shape, &mut a, &layer).unwrap();
                wide::depthwise3x3(&src, shape, &mut b, &layer).unwrap();
                fast::depthwise3x3_mcu(&src, shape, &mut c, &layer).unwrap();
            } else if kind == tag::CONV3X3 {
                // No wide kernel: the register-lean one (packed pairs up to 512 weight pairs,
                // the byte path beyond) serves AArch64 too.
                ops::conv3x3(&src, w * cin, shape, &mut a, co, &layer).unwrap();
                fast::conv3x3_mcu(&src, w * cin, shape, &mut c, co, &layer).unwrap();
            } else {
                ops::pointwise(&src, shape, &mut a, co, &layer).unwrap();
                wide::pointwise(&src, shape, &mut b, co, &layer).unwrap();
                fast::pointwise_mcu(&src, shape, &mut c, co, &layer).unwrap();
            }
            if kind != tag::CONV3X3 {
                prop_assert_eq!(&a, &b);
            }
            prop_assert_eq!(&a, &c);
        }
        // The one-channel stem on the u8 image, with a row stride wider than the image.
        let img = rand_bytes(&mut rng, h * (w + 3));
        let mut spec = conv_spec(&mut rng, tag::CONV3X3, 0, 1, cout, stride, 0);
        let m = scale / (3.0 * 200.0);
        spec.channels = channel_table(&mut rng, cout, m * 0.5, m * 2.0, 2000);
        let layer = Layer {
            weights: &spec.weights,
            channels: Channels::new(&spec.channels, cout).unwrap(),
            in_zp: 0,
            out: spec.out,
            stride: usize::from(stride),
        };
        let s1 = Shape::new(h, w, 1);
        let n = s1.strided(usize::from(stride), cout).len().unwrap();
        let (mut a, mut b, mut c) = (vec![0i8; n], vec![0i8; n], vec![0i8; n]);
        ops::conv3x3(&img, w + 3, s1, &mut a, cout, &layer).unwrap();
        wide::conv3x3_image(&img, w + 3, s1, &mut b, cout, &layer).unwrap();
        fast::conv3x3_mcu(&img, w + 3, s1, &mut c, cout, &layer).unwrap();
        prop_assert_eq!(&a, &b);
        prop_assert_eq!(&a, &c);
        // The residual add, out of place and in place, with random multipliers.
        let len = h * w * cin;
        let (xa, xb) = (&src[..len], rand_bytes(&mut rng, len));
        let xb: Vec<i8> = xb.into_iter().map(|v| v as i8).collect();
        let bz = (rng.below(256) as i32 - 128) as i8;
        let q = if big == 2 {
            add_quant_any(&mut rng, zp, bz)
        } else {
            add_quant(&mut rng, zp, bz)
        };
        let (mut a, mut b) = (vec![0i8; len], vec![0i8; len]);
        ops::add(xa, &xb, &mut a, &q).unwrap();
        wide::add(xa, &xb, &mut b, &q).unwrap();
        prop_assert_eq!(&a, &b);
        let mut c = xa.to_vec();
        wide::add_in_place(&mut c, &xb, &q).unwrap();
        prop_assert_eq!(&a, &c);
    }

    /// The AVX2 kernels against the references, at the channel counts they cover (depthwise:
    /// divisors and multiples of 16; pointwise: any input, outputs in whole 8-lane blocks;
    /// stem: one channel to four), rows wider than one 16-lane chunk with ragged tails, both
    /// strides; with network-sized multipliers they must take the layer (`Some`), with large
    /// ones (some `M ≥ 1/4`) they may decline it. `nar`: the multipliers re-rounded as the
    /// exporter does, so network-sized layers take the 32-bit (narrow) requantisation.
    #[cfg(all(target_arch = "x86_64", target_feature = "avx2"))]
    #[test]
    fn avx2_kernels_are_bit_identical(seed in any::<u64>(), h in 1usize..8, w in 1usize..45,
                                      ci in 0usize..8, cin_pw in 1usize..66, co in 1usize..9,
                                      s2 in any::<bool>(), big in 0usize..3, nar in any::<bool>()) {
        use super::avx2;
        use super::quant::{X_MAX_I8, X_MAX_IMAGE};
        // Narrowed network-sized layers must have the narrow form (so that path is the one
        // checked); `avx2::layer_narrows` is the kernels' own test.
        let narrowed = |layer: &Layer<'_>, n: usize, per: usize, dw: bool, x_max: u64| {
            !(nar && big == 0) || avx2::layer_narrows(layer, n, per, dw, x_max).is_some()
        };
        let mut rng = Rng::new(seed);
        let stride = if s2 { 2 } else { 1 };
        let zp = (rng.below(256) as i32 - 128) as i8;
        let scale = [1.0, 60.0, 3000.0][big];
        let cdw = [1usize, 2, 4, 8, 16, 32, 48, 64][ci];
        let cout = 8 * co;
        for (kind, cin) in [(tag::DEPTHWISE3X3, cdw), (tag::POINTWISE, cin_pw)] {
            let shape = Shape::new(h, w, cin);
            let src: Vec<i8> = rand_bytes(&mut rng, h * w * cin).into_iter().map(|b| b as i8).collect();
            let st = if kind == tag::POINTWISE { 1 } else { stride };
            let mut spec = conv_spec(&mut rng, kind, 1, cin, cout, st, zp);
            let fan = if kind == tag::POINTWISE { cin as f64 } else { 9.0 };
            let m = scale / (fan.sqrt() * 200.0);
            spec.channels = channel_table(&mut rng, usize::from(spec.cout), m * 0.5, m * 2.0, 2000);
            let (per, dw) = if kind == tag::POINTWISE { (cin, false) } else { (9, true) };
            if nar {
                narrow_spec(&mut spec, per, dw, X_MAX_I8);
            }
            let layer = Layer {
                weights: &spec.weights,
                channels: Channels::new(&spec.channels, usize::from(spec.cout)).unwrap(),
                in_zp: i32::from(zp),
                out: spec.out,
                stride: usize::from(st),
            };
            let oc = usize::from(spec.cout);
            prop_assert!(narrowed(&layer, oc, per, dw, X_MAX_I8), "no narrow form");
            let n = shape.strided(usize::from(st), oc).len().unwrap();
            let (mut a, mut b) = (vec![0i8; n], vec![0i8; n]);
            let taken = if kind == tag::DEPTHWISE3X3 {
                ops::depthwise3x3(&src, shape, &mut a, &layer).unwrap();
                avx2::depthwise3x3(&src, shape, &mut b, &layer)
            } else {
                ops::pointwise(&src, shape, &mut a, oc, &layer).unwrap();
                avx2::pointwise(&src, shape, &mut b, oc, &layer)
            };
            match taken {
                Some(r) => { r.unwrap(); prop_assert_eq!(&a, &b); }
                None => prop_assert!(big > 0 || cin > avx2::MAX_CHANNELS, "declined a network-sized layer"),
            }
        }
        let img = rand_bytes(&mut rng, h * (w + 3));
        let mut spec = conv_spec(&mut rng, tag::CONV3X3, 0, 1, 4, stride, 0);
        let m = scale / (3.0 * 200.0);
        spec.channels = channel_table(&mut rng, 4, m * 0.5, m * 2.0, 2000);
        if nar {
            narrow_spec(&mut spec, 9, false, X_MAX_IMAGE);
        }
        let layer = Layer {
            weights: &spec.weights,
            channels: Channels::new(&spec.channels, 4).unwrap(),
            in_zp: 0,
            out: spec.out,
            stride: usize::from(stride),
        };
        prop_assert!(narrowed(&layer, 4, 9, false, X_MAX_IMAGE), "stem: no narrow form");
        let s1 = Shape::new(h, w, 1);
        let n = s1.strided(usize::from(stride), 4).len().unwrap();
        let (mut a, mut b) = (vec![0i8; n], vec![0i8; n]);
        ops::conv3x3(&img, w + 3, s1, &mut a, 4, &layer).unwrap();
        match avx2::conv3x3_image(&img, w + 3, s1, &mut b, 4, &layer) {
            Some(r) => { r.unwrap(); prop_assert_eq!(&a, &b); }
            None => prop_assert!(big > 0, "declined the stem"),
        }
        // A 3×3 convolution of an int8 tensor to a few channels (the decoder head).
        let cc = 1 + co % avx2::MAX_CONV_OUT;
        let cin = [1usize, 3, 8, 16, 24, 48, 5, 64][ci];
        let shape = Shape::new(h, w, cin);
        let src: Vec<i8> = rand_bytes(&mut rng, h * w * cin).into_iter().map(|b| b as i8).collect();
        let mut spec = conv_spec(&mut rng, tag::CONV3X3, 1, cin, cc, 1, zp);
        let m = scale / ((9.0 * cin as f64).sqrt() * 200.0);
        spec.channels = channel_table(&mut rng, cc, m * 0.5, m * 2.0, 2000);
        if nar {
            narrow_spec(&mut spec, 9 * cin, false, X_MAX_I8);
        }
        let layer = Layer {
            weights: &spec.weights,
            channels: Channels::new(&spec.channels, cc).unwrap(),
            in_zp: i32::from(zp),
            out: spec.out,
            stride: 1,
        };
        // Wider heads' random weights may bound their accumulators beyond a ten-bit multiplier.
        prop_assert!(cin > 16 || narrowed(&layer, cc, 9 * cin, false, X_MAX_I8), "head: no narrow form");
        let n = h * w * cc;
        let (mut a, mut b) = (vec![0i8; n], vec![0i8; n]);
        ops::conv3x3(&src, w * cin, shape, &mut a, cc, &layer).unwrap();
        match avx2::conv3x3(&src, w * cin, shape, &mut b, cc, &layer) {
            Some(r) => { r.unwrap(); prop_assert_eq!(&a, &b); }
            None => prop_assert!(big > 0, "declined the head conv"),
        }
        // The residual add, out of place and in place, with ragged lengths.
        let len = h * w * cin_pw;
        let xa: Vec<i8> = rand_bytes(&mut rng, len).into_iter().map(|v| v as i8).collect();
        let xb: Vec<i8> = rand_bytes(&mut rng, len).into_iter().map(|v| v as i8).collect();
        let bz = (rng.below(256) as i32 - 128) as i8;
        let q = if big == 2 {
            add_quant_any(&mut rng, zp, bz)
        } else {
            add_quant(&mut rng, zp, bz)
        };
        let (mut a, mut b) = (vec![0i8; len], vec![0i8; len]);
        ops::add(&xa, &xb, &mut a, &q).unwrap();
        avx2::add(&xa, &xb, &mut b, &q).unwrap();
        prop_assert_eq!(&a, &b);
        let mut c = xa.clone();
        avx2::add_in_place(&mut c, &xb, &q).unwrap();
        prop_assert_eq!(&a, &c);
    }

    /// Random bytes never panic the parser.
    #[test]
    fn fuzz_random_bytes(bytes in proptest::collection::vec(any::<u8>(), 0..512), magic in any::<bool>()) {
        let mut b = bytes;
        if magic && b.len() >= 6 {
            b[..4].copy_from_slice(&format::MAGIC);
            b[4] = 1;
            reseal(&mut b);
        }
        let _ = Model::parse(&b);
    }

    /// Mutated valid blobs (resealed, so the op parser and shape checks are reached) never
    /// panic the parser, and whatever parses also runs without panicking.
    #[test]
    fn fuzz_mutated_blobs(seed in any::<u64>(), edits in proptest::collection::vec((any::<u16>(), any::<u8>()), 1..6),
                          cut in any::<u16>(), truncate in any::<bool>()) {
        let mut b = small_net(seed % 4, 16, 16);
        for (pos, v) in edits {
            let n = b.len() - 8;
            let i = usize::from(pos) % n;
            b[i] = v;
        }
        if truncate {
            let n = usize::from(cut) % b.len();
            b.truncate(n.max(8));
        }
        reseal(&mut b);
        let parsed = Model::parse(&b);
        if let Ok(m) = parsed {
            let (w, h) = (usize::from(m.width()), usize::from(m.height()));
            if w * h <= 4096 && m.arena_bytes() <= 1 << 20 {
                let px = image(w, h, 1);
                let img = ImageView::packed(&px, w, h).unwrap();
                let mut arena = vec![0i8; m.arena_bytes()];
                let mut out = vec![0u8; m.output_shape().len().unwrap_or(0)];
                for kernels in [Kernels::Reference, Kernels::Fast] {
                    m.run_into(&img, &mut arena, &mut out, &Config { kernels }).unwrap();
                }
            }
        }
    }
}

#[test]
fn format_errors_are_clear() {
    let good = small_net(3, 16, 16);
    assert!(Model::parse(&good).is_ok());

    let mut b = good.clone();
    b[0] = b'X';
    assert_eq!(Model::parse(&b).unwrap_err(), Error::BadMagic);
    assert_eq!(Model::parse(&[]).unwrap_err(), Error::BadMagic);

    let mut b = good.clone();
    b[4] = 4;
    assert_eq!(Model::parse(&b).unwrap_err(), Error::UnsupportedVersion(4));
    // Version 2 blobs (rounding half away from zero) and version 1 (three-rounding residual
    // adds) are refused, not misread.
    b[4] = 2;
    assert_eq!(Model::parse(&b).unwrap_err(), Error::UnsupportedVersion(2));
    b[4] = 1;
    assert_eq!(Model::parse(&b).unwrap_err(), Error::UnsupportedVersion(1));

    let mut b = good.clone();
    let n = b.len();
    b[n / 2] ^= 1;
    assert_eq!(Model::parse(&b).unwrap_err(), Error::BadChecksum);

    let mut b = good[..good.len() - 20].to_vec();
    reseal(&mut b);
    assert!(matches!(
        Model::parse(&b).unwrap_err(),
        Error::Truncated | Error::Malformed(_)
    ));

    // Unknown op tag.
    let mut e = Enc::default();
    e.0.extend_from_slice(&format::MAGIC);
    e.varint(u64::from(format::VERSION))
        .varint(8)
        .varint(8)
        .varint(1)
        .varint(9);
    let c = format::checksum(&e.0);
    e.0.extend_from_slice(&c.to_le_bytes());
    assert_eq!(Model::parse(&e.0).unwrap_err(), Error::UnknownOp(9));

    // Shape mismatch: a pointwise whose weights do not match cin × cout.
    let mut rng = Rng::new(5);
    let c1 = conv_spec(&mut rng, tag::CONV3X3, 0, 1, 4, 2, 0);
    let mut c2 = conv_spec(&mut rng, tag::POINTWISE, 1, 4, 1, 1, 0);
    c2.weights.pop();
    let b = encode(
        8,
        8,
        &[
            OpSpec::Conv(c1.clone()),
            OpSpec::Conv(c2),
            OpSpec::Sigmoid(2, sigmoid_table()),
        ],
    );
    assert_eq!(
        Model::parse(&b).unwrap_err(),
        Error::ShapeMismatch {
            op: 1,
            what: "weight count does not match the shapes"
        }
    );
    // Sigmoid on four channels.
    let b = encode(
        8,
        8,
        &[
            OpSpec::Conv(c1.clone()),
            OpSpec::Sigmoid(1, sigmoid_table()),
        ],
    );
    assert!(matches!(
        Model::parse(&b).unwrap_err(),
        Error::ShapeMismatch { op: 1, .. }
    ));
    // No head.
    let b = encode(8, 8, &[OpSpec::Conv(c1.clone())]);
    assert_eq!(Model::parse(&b).unwrap_err(), Error::NoOutput);
    // Reading a future tensor.
    let c3 = conv_spec(&mut rng, tag::POINTWISE, 3, 4, 1, 1, 0);
    let b = encode(
        8,
        8,
        &[
            OpSpec::Conv(c1),
            OpSpec::Conv(c3),
            OpSpec::Sigmoid(2, sigmoid_table()),
        ],
    );
    assert!(matches!(
        Model::parse(&b).unwrap_err(),
        Error::ShapeMismatch { op: 1, .. }
    ));
    // The error text names the problem.
    let msg = std::format!("{}", Error::ArenaTooSmall { need: 10, have: 5 });
    assert!(msg.contains("10") && msg.contains("arena"));
}

#[test]
fn arena_and_input_checks() {
    let blob = small_net(2, 240, 320);
    let m = Model::parse(&blob).unwrap();
    let mut p = crate::preset::qvga::INFO;
    p.model_arena_bytes = m.arena_bytes();
    assert!(Model::parse_for(&blob, &p).is_ok());
    p.model_arena_bytes = m.arena_bytes() - 1;
    assert_eq!(
        Model::parse_for(&blob, &p).unwrap_err(),
        Error::ArenaTooSmall {
            need: m.arena_bytes(),
            have: m.arena_bytes() - 1
        }
    );
    // Too large for the preset.
    let big = small_net(2, 480, 640);
    assert_eq!(
        Model::parse_for(&big, &crate::preset::qvga::INFO).unwrap_err(),
        Error::PresetMismatch
    );
    // Run-time checks: image size, arena, output.
    let px = image(320, 240, 1);
    let img = ImageView::packed(&px, 320, 240).unwrap();
    let small = ImageView::packed(&px, 160, 240).unwrap();
    let mut arena = vec![0i8; m.arena_bytes()];
    let mut out = vec![0u8; 40 * 30];
    let cfg = Config::default();
    assert!(matches!(
        m.run_into(&small, &mut arena, &mut out, &cfg),
        Err(Error::InputSize { .. })
    ));
    let n = arena.len() - 1;
    assert!(matches!(
        m.run_into(&img, &mut arena[..n], &mut out, &cfg),
        Err(Error::ArenaTooSmall { .. })
    ));
    assert!(matches!(
        m.run_into(&img, &mut arena, &mut out[..10], &cfg),
        Err(Error::OutputTooSmall { .. })
    ));
    assert!(m.run_into(&img, &mut arena, &mut out, &cfg).is_ok());
}

/// The exact bytes of a tiny model (one pointwise-free net: conv3x3 s2 → sigmoid head). The
/// host's postcard writer is checked against the same bytes (`host/src/model/blob.rs`).
#[test]
fn golden_bytes() {
    let ch = {
        let mut v = Vec::new();
        v.extend_from_slice(&(-300i32).to_le_bytes());
        v.extend_from_slice(&(1i32 << 30).to_le_bytes());
        v.push((-7i8) as u8);
        v
    };
    let conv = ConvSpec {
        kind: tag::CONV3X3,
        input: 0,
        stride: 2,
        cout: 1,
        in_zp: 0,
        out: OutQuant {
            zero_point: -5,
            lo: -128,
            hi: 127,
        },
        weights: vec![1, 2, 3, 4, 5, 6, 7, 8, 0xff],
        channels: ch,
    };
    let table: Vec<u8> = (0..=255u8).collect();
    let blob = encode(4, 300, &[OpSpec::Conv(conv), OpSpec::Sigmoid(1, table)]);
    let mut expect: Vec<u8> = vec![
        b'I', b'V', b'Q', b'M', // magic
        0x03, // version 3
        0x04, // height 4
        0xac, 0x02, // width 300 (varint)
        0x02, // two ops
        0x00, // Conv3x3
        0x00, 0x02, 0x01, 0x00, // input 0, stride 2, cout 1, in_zp 0
        0xfb, 0x80, 0x7f, // out: zp −5, lo −128, hi 127
        0x09, 1, 2, 3, 4, 5, 6, 7, 8, 0xff, // weights
        0x09, 0xd4, 0xfe, 0xff, 0xff, 0x00, 0x00, 0x00, 0x40,
        0xf9, // bias −300, m 2^30, shift −7
        0x04, 0x01, 0x80, 0x02, // Sigmoid, input 1, 256-byte table
    ];
    expect.extend(0..=255u8);
    let c = format::checksum(&expect);
    expect.extend_from_slice(&c.to_le_bytes());
    assert_eq!(blob, expect);
    let m = Model::parse(&blob).unwrap();
    assert_eq!(m.output_shape(), Shape::new(2, 150, 1));
    assert_eq!(m.arena_bytes(), 300);
}

/// The fuzz target's committed seeds (`fuzz/seeds/model_blob`: a mode byte, two geometry bytes,
/// then a blob) are this module's small networks as they encode today, so the fuzzer starts
/// from valid models of the current format version (`IVSLAM_BLESS=1` rewrites them). Each one
/// parses and runs with equal outputs from both kernel sets, which is what the target checks.
#[test]
fn fuzz_seeds_are_current() {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../fuzz/seeds/model_blob");
    // Mode 0: the blob as is; 1: resealed; 2, 3: the geometry bytes written over its size
    // (here the size it has), then as is or resealed.
    let nets = [
        (0u64, 16u16, 16u16, 0u8),
        (1, 16, 16, 1),
        (2, 24, 40, 2),
        (3, 8, 8, 3),
    ];
    let seeds: Vec<(std::string::String, Vec<u8>)> = nets
        .iter()
        .map(|&(seed, h, w, mode)| {
            let blob = small_net(seed, h, w);
            // The target's geometry bytes land on one-byte varints.
            assert_eq!((blob[5], blob[6]), (h as u8, w as u8));
            let m = Model::parse(&blob).unwrap();
            let px = image(usize::from(w), usize::from(h), seed);
            let a = run(
                &blob,
                &px,
                usize::from(w),
                usize::from(h),
                Kernels::Reference,
            );
            assert_eq!(
                a,
                run(&blob, &px, usize::from(w), usize::from(h), Kernels::Fast)
            );
            assert!(m.arena_bytes() <= 1 << 20);
            let mut bytes = vec![mode, h as u8, w as u8];
            bytes.extend_from_slice(&blob);
            (
                std::format!("small_net-{seed}-{w}x{h}-mode{mode}.bin"),
                bytes,
            )
        })
        .collect();
    if std::env::var("IVSLAM_BLESS").as_deref() == Ok("1") {
        std::fs::create_dir_all(&dir).unwrap();
        for (name, bytes) in &seeds {
            std::fs::write(dir.join(name), bytes).unwrap();
        }
    }
    for (name, bytes) in &seeds {
        let path = dir.join(name);
        let got = std::fs::read(&path)
            .unwrap_or_else(|e| panic!("{}: {e} (IVSLAM_BLESS=1 creates it)", path.display()));
        assert!(
            got == *bytes,
            "{} is stale; rerun with IVSLAM_BLESS=1",
            path.display()
        );
    }
}
