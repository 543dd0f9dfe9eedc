//! Post-training quantisation: activation ranges from tract's float inference on calibration
//! images, per-channel symmetric int8 weights, and the `.ivq` blob.
//!
//! Rules (each documented in `models/README.md`):
//! - activation range `[min(0, lo), max(0, hi)]` over all calibration images (min/max
//!   calibration), rounded outward to multiples of 2⁻¹⁰, scale `(hi − lo)/255`, zero point `round(−128 − lo/scale)`;
//! - weights: per output channel `s_w = max|w| / 127`, `q = round(w / s_w)`;
//! - bias: `round(b / (s_in · s_w))` as `i32`; multiplier `s_in · s_w / s_out` (Q31 + shift),
//!   rounded to the most significant bits (at least ten) that keep `|acc| · mantissa` within
//!   `i32` for the channel's accumulator bound, so the x86-64 kernels requantise it with 32-bit
//!   products (`ivslam_core::cnn::quant::Multiplier::for_bound`);
//! - ReLU clamps at the zero point, ReLU6 also at `zp + round(6 / s_out)`;
//! - residual add: `i16` factors `round(2^shift · s_in / s_out)` ([`add_factors`]);
//! - the head's table: `table[q + 128] = round(255 · σ(s · (q − z)))` for the logit's (s, z).

use super::blob::{
    channel_record, WireAdd, WireConv, WireModel, WireOp, WireOut, WireSigmoid, MAGIC, VERSION,
};
use super::graph::{Act, ConvKind, Graph, Node};
use anyhow::{bail, ensure, Context, Result};
use ivslam_core::cnn::quant::Multiplier;

/// Smallest activation range kept (a constant tensor still gets a usable scale).
pub const MIN_RANGE: f32 = 1e-3;

/// Observed float range of every tensor (index = tensor id; 0 = the image).
#[derive(Clone, Debug)]
pub struct Ranges {
    /// `(min, max)` per tensor.
    pub minmax: Vec<(f32, f32)>,
    /// Images seen.
    pub images: usize,
}

impl Ranges {
    /// Empty ranges for `g`.
    pub fn new(g: &Graph) -> Self {
        let mut minmax = vec![(f32::INFINITY, f32::NEG_INFINITY); g.nodes.len() + 1];
        minmax[0] = (0.0, 1.0);
        Self { minmax, images: 0 }
    }

    /// Widens tensor `t`'s range by `values`.
    pub fn observe(&mut self, t: usize, values: &[f32]) {
        let r = &mut self.minmax[t];
        for &v in values {
            r.0 = r.0.min(v);
            r.1 = r.1.max(v);
        }
    }
}

/// Scale and zero point of one tensor.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct QParams {
    /// Real value of one step.
    pub scale: f64,
    /// Zero point.
    pub zero_point: i32,
}

/// Calibration ranges are rounded outward to multiples of this, so that exports do not depend
/// on the last bits of the float kernels (tract's SIMD paths differ between CPUs).
pub const RANGE_GRID: f64 = 1.0 / 1024.0;

/// Quantisation of a range.
pub fn qparams(lo: f32, hi: f32) -> QParams {
    let lo = (f64::from(lo.min(0.0)) / RANGE_GRID).floor() * RANGE_GRID;
    let mut hi = (f64::from(hi.max(0.0)) / RANGE_GRID).ceil() * RANGE_GRID;
    if hi - lo < f64::from(MIN_RANGE) {
        hi = lo + f64::from(MIN_RANGE);
    }
    let scale = (hi - lo) / 255.0;
    let zero_point = (-128.0 - lo / scale).round().clamp(-128.0, 127.0) as i32;
    QParams { scale, zero_point }
}

/// The stored multiplier for the real `m` of a channel whose accumulator is bounded by `bound`:
/// narrow (a few significant bits, so the x86-64 kernels requantise with 32-bit products) where
/// the bound leaves it ten bits or more, else Q31 ([`Multiplier::for_bound`]).
fn mult(m: f64, bound: u64, what: &str) -> Result<Multiplier> {
    Multiplier::for_bound(m, bound)
        .with_context(|| format!("{what}: multiplier {m:e} out of the representable range"))
}

/// The residual add's integer factors: `k = round(2^shift · r)` for the input-to-output scale
/// ratios `ra`, `rb`, with the largest `shift ≤ 30` that keeps both in `i16` (so the larger
/// carries 15 significant bits unless the shift stops at 30).
pub fn add_factors(ra: f64, rb: f64, what: &str) -> Result<(i16, i16, u8)> {
    if !(ra > 0.0 && rb > 0.0 && ra.is_finite() && rb.is_finite()) {
        bail!("{what}: input/output scale ratios {ra:e}, {rb:e} are not positive and finite");
    }
    for shift in (0..=ivslam_core::cnn::quant::MAX_ADD_SHIFT).rev() {
        let p = f64::from(1u32 << shift);
        let (ka, kb) = ((ra * p).round(), (rb * p).round());
        if ka <= f64::from(i16::MAX) && kb <= f64::from(i16::MAX) {
            return Ok((ka as i16, kb as i16, shift));
        }
    }
    bail!(
        "{what}: an input's scale is {:.0}× the output's, above the add's 32767",
        ra.max(rb)
    )
}

fn tensor_id(t: usize) -> Result<u8> {
    u8::try_from(t).context("more than 255 tensors")
}

/// Quantises `g` with `ranges` into the `.ivq` blob.
pub fn quantize(g: &Graph, ranges: &Ranges) -> Result<Vec<u8>> {
    let n = g.nodes.len();
    let mut q = vec![
        QParams {
            scale: 1.0 / 255.0,
            zero_point: 0
        };
        n + 1
    ];
    // Every tensor but the head's output (the costmap itself, not quantised).
    for (t, qt) in q.iter_mut().enumerate().take(n).skip(1) {
        let (lo, hi) = ranges.minmax[t];
        ensure!(
            lo.is_finite() && hi.is_finite(),
            "tensor '{}' was never observed during calibration",
            g.names[t]
        );
        *qt = qparams(lo, hi);
    }
    let mut ops = Vec::new();
    for (i, node) in g.nodes.iter().enumerate() {
        let t = i + 1;
        let name = &g.names[t];
        let out_q = q[t];
        let zp = out_q.zero_point as i8;
        let out = |act: Act| {
            let six = (f64::from(out_q.zero_point) + (6.0 / out_q.scale).round()).min(127.0) as i8;
            match act {
                Act::None => WireOut {
                    zero_point: zp,
                    lo: -128,
                    hi: 127,
                },
                Act::Relu => WireOut {
                    zero_point: zp,
                    lo: zp,
                    hi: 127,
                },
                Act::Relu6 => WireOut {
                    zero_point: zp,
                    lo: zp,
                    hi: six.max(zp),
                },
            }
        };
        match node {
            Node::Conv(c) => {
                let in_q = q[c.input];
                let per = c.weights.len() / c.cout;
                let (mut weights, mut channels) = (vec![0u8; c.weights.len()], Vec::new());
                for co in 0..c.cout {
                    let w = &c.weights[co * per..(co + 1) * per];
                    let wmax = w.iter().fold(0f32, |m, v| m.max(v.abs()));
                    let s_w = if wmax > 0.0 {
                        f64::from(wmax) / 127.0
                    } else {
                        1.0
                    };
                    let qw = |v: f32| (f64::from(v) / s_w).round().clamp(-127.0, 127.0) as i8 as u8;
                    match c.kind {
                        ConvKind::Full3x3 => {
                            // ONNX [co][ci][ky][kx] → core [co][ky][kx][ci].
                            for ci in 0..c.cin {
                                for k in 0..9 {
                                    weights[(co * 9 + k) * c.cin + ci] = qw(w[ci * 9 + k]);
                                }
                            }
                        }
                        ConvKind::Depthwise3x3 => {
                            // ONNX [c][1][ky][kx] → core [ky][kx][c].
                            for k in 0..9 {
                                weights[k * c.cout + co] = qw(w[k]);
                            }
                        }
                        ConvKind::Pointwise => {
                            for ci in 0..c.cin {
                                weights[co * c.cin + ci] = qw(w[ci]);
                            }
                        }
                    }
                    let s_acc = in_q.scale * s_w;
                    let bias = (f64::from(c.bias[co]) / s_acc)
                        .round()
                        .clamp(f64::from(i32::MIN), f64::from(i32::MAX))
                        as i32;
                    // The channel's quantised weights, and the largest input magnitude its kernel
                    // sums them over (the image's `u8` pixels, or int8 bytes).
                    let qws = w.iter().map(|&v| qw(v) as i8);
                    let x_max = if c.input == 0 {
                        ivslam_core::cnn::quant::X_MAX_IMAGE
                    } else {
                        ivslam_core::cnn::quant::X_MAX_I8
                    };
                    let bound =
                        ivslam_core::cnn::quant::acc_bound(bias, in_q.zero_point, qws, x_max);
                    let m = mult(
                        s_acc / out_q.scale,
                        bound,
                        &format!("tensor '{name}' channel {co}"),
                    )?;
                    channel_record(&mut channels, bias, m);
                }
                let wc = WireConv {
                    input: tensor_id(c.input)?,
                    stride: c.stride as u8,
                    cout: u16::try_from(c.cout).context("too many channels")?,
                    in_zp: in_q.zero_point as i8,
                    out: out(c.act),
                    weights,
                    channels,
                };
                ops.push(match c.kind {
                    ConvKind::Full3x3 => WireOp::Conv3x3(wc),
                    ConvKind::Depthwise3x3 => WireOp::Depthwise3x3(wc),
                    ConvKind::Pointwise => WireOp::Pointwise(wc),
                });
            }
            Node::Add { a, b } => {
                let (qa, qb) = (q[*a], q[*b]);
                let (a_k, b_k, shift) = add_factors(
                    qa.scale / out_q.scale,
                    qb.scale / out_q.scale,
                    &format!("add '{name}'"),
                )?;
                ops.push(WireOp::Add(WireAdd {
                    a: tensor_id(*a)?,
                    b: tensor_id(*b)?,
                    a_zp: qa.zero_point as i8,
                    b_zp: qb.zero_point as i8,
                    a_k,
                    b_k,
                    shift,
                    out: out(Act::None),
                }));
            }
            Node::Sigmoid { input } => {
                let lq = q[*input];
                let table = (0..256)
                    .map(|i| {
                        let x = lq.scale * f64::from(i - 128 - lq.zero_point);
                        (255.0 / (1.0 + (-x).exp())).round() as u8
                    })
                    .collect();
                ops.push(WireOp::Sigmoid(WireSigmoid {
                    input: tensor_id(*input)?,
                    table,
                }));
            }
        }
    }
    let model = WireModel {
        magic: MAGIC,
        version: VERSION,
        height: u16::try_from(g.height).context("input too tall")?,
        width: u16::try_from(g.width).context("input too wide")?,
        ops,
    };
    let bytes = model.to_bytes()?;
    // The core must accept what we wrote.
    if let Err(e) = ivslam_core::cnn::Model::parse(&bytes) {
        bail!("internal error: the core rejects the exported blob: {e}");
    }
    Ok(bytes)
}

#[cfg(test)]
mod tests {
    use super::add_factors;

    #[test]
    fn add_factors_keep_fifteen_bits_of_the_larger_ratio() {
        // Equal scales: the largest shift with 2^shift ≤ 32767 is 14.
        assert_eq!(add_factors(1.0, 1.0, "t").unwrap(), (16384, 16384, 14));
        // s_a = 0.1, s_b = 0.05, s_out = 0.1.
        assert_eq!(add_factors(1.0, 0.5, "t").unwrap(), (16384, 8192, 14));
        for (ra, rb) in [(0.37, 1.9), (3.3, 0.01), (1e-3, 2e-3), (700.0, 1.0)] {
            let (ka, kb, s) = add_factors(ra, rb, "t").unwrap();
            let big = ka.max(kb);
            assert!(big > 16383, "{ra} {rb}: {ka} {kb} {s}");
            let p = f64::from(1u32 << s);
            assert!((f64::from(ka) - ra * p).abs() <= 0.5);
            assert!((f64::from(kb) - rb * p).abs() <= 0.5);
        }
        // Out of range or nonsense ratios are errors naming the op.
        let e = add_factors(40000.0, 1.0, "add 'x'")
            .unwrap_err()
            .to_string();
        assert!(e.contains("add 'x'") && e.contains("32767"), "{e}");
        assert!(add_factors(0.0, 1.0, "t").is_err());
        assert!(add_factors(f64::NAN, 1.0, "t").is_err());
    }
}
