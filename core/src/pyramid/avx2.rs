//! The horizontal pass of [`super::resize_bilinear_rows`] with explicit AVX2 instructions for
//! x86-64 built with AVX2 (the host's x86-64-v3 build), through `safe_arch`; the same bytes
//! (the row kernel's proptest against the scalar reference runs on whichever the build uses).
//!
//! Eight outputs at a time: their two taps lie in a 16-lane window of the vertical sums that
//! starts at the first output's left tap (a downscale by less than 15/7 keeps them there), so
//! each tap vector is two lane permutes of the window and a blend instead of eight scalar
//! loads; the blend and the rounding shift are the scalar kernel's integers, and four groups
//! are packed into 32 bytes.

use safe_arch::*;

/// Lanes of one tap window.
const WINDOW: usize = 16;

/// Eight `u32` of a fixed 8-lane array as a vector.
#[inline(always)]
fn v8(a: &[u32; 8]) -> m256i {
    m256i::from(a.map(|v| v as i32))
}

/// Outputs `0..n` of one destination row (`n` a multiple of 32, returned) from the vertical sums
/// `vsum` and the per-column taps `xi0`, `xi1` and weights `xw0`, `xw1` of the scalar loop:
/// `out[x] = (vsum[xi0[x]]·xw0[x] + vsum[xi1[x]]·xw1[x] + 2^(2·bits − 1)) >> 2·bits`.
/// Stops (returning the outputs done) at the first group whose taps leave their window; the
/// caller finishes the row with the scalar loop.
pub fn hpass(
    vsum: &[u32],
    taps: (&[u32], &[u32]),
    weights: (&[u32], &[u32]),
    out: &mut [u8],
    coef_bits: u32,
) -> usize {
    let ((xi0, xi1), (xw0, xw1)) = (taps, weights);
    let dw = out
        .len()
        .min(xi0.len())
        .min(xi1.len())
        .min(xw0.len())
        .min(xw1.len());
    let round = set_splat_i32_m256i(1 << (2 * coef_bits - 1));
    let shift = m128i::from([i64::from(2 * coef_bits), 0]);
    let seven = set_splat_i32_m256i(7);
    let group = |x: usize| -> Option<m256i> {
        let i0: &[u32; 8] = xi0.get(x..x + 8)?.try_into().ok()?;
        let i1: &[u32; 8] = xi1.get(x..x + 8)?.try_into().ok()?;
        let w0: &[u32; 8] = xw0.get(x..x + 8)?.try_into().ok()?;
        let w1: &[u32; 8] = xw1.get(x..x + 8)?.try_into().ok()?;
        let b = i0[0] as usize;
        if i1[7] as usize >= b + WINDOW {
            return None;
        }
        let win: &[u32; WINDOW] = vsum.get(b..b + WINDOW)?.try_into().ok()?;
        let (mut lo, mut hi) = ([0u32; 8], [0u32; 8]);
        lo.copy_from_slice(&win[..8]);
        hi.copy_from_slice(&win[8..]);
        let (v0, v1) = (v8(&lo), v8(&hi));
        let base = set_splat_i32_m256i(b as i32);
        let tap = |i: &[u32; 8]| {
            let r = sub_i32_m256i(v8(i), base);
            blend_varying_i8_m256i(
                shuffle_av_i32_all_m256i(v0, r),
                shuffle_av_i32_all_m256i(v1, r),
                cmp_gt_mask_i32_m256i(r, seven),
            )
        };
        let s = add_i32_m256i(
            add_i32_m256i(
                mul_i32_keep_low_m256i(tap(i0), v8(w0)),
                mul_i32_keep_low_m256i(tap(i1), v8(w1)),
            ),
            round,
        );
        Some(shr_all_u32_m256i(s, shift))
    };
    // Dword order after the two packs: [g0 0‥3, g1 0‥3, g2 0‥3, g3 0‥3 | g0 4‥7, …].
    let order = m256i::from([0i32, 4, 1, 5, 2, 6, 3, 7]);
    let mut x = 0;
    while x + 32 <= dw {
        let (Some(a), Some(b), Some(c), Some(d)) =
            (group(x), group(x + 8), group(x + 16), group(x + 24))
        else {
            break;
        };
        let p = pack_i16_to_u8_m256i(pack_i32_to_u16_m256i(a, b), pack_i32_to_u16_m256i(c, d));
        let v: [u8; 32] = shuffle_av_i32_all_m256i(p, order).into();
        if let Some(o) = out.get_mut(x..x + 32) {
            o.copy_from_slice(&v);
        }
        x += 32;
    }
    x
}
