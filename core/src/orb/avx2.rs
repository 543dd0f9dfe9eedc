//! The BRIEF blur ([`super::brief::blur_7x7`]) and the FAST block score
//! ([`super::fast::score_row_blocks`]) with explicit AVX2 instructions for x86-64 built with AVX2
//! (the host's x86-64-v3 build), through `safe_arch`; the same bytes as the portable kernels
//! (the blur's proptest against the direct 2D sum runs on whichever the build uses; the FAST
//! block has its own proptest against the portable block).
//!
//! **FAST**: one 32-pixel block in registers, each of its seven image rows read as one 38-byte
//! window (one bounds check per row; the portable block's scratch rows, their aliasing checks
//! and scalar fallbacks are gone); the compass test gives per lane the side(s)
//! that can hold a corner, and when no lane can hold both, one pass scores every lane, the
//! dark lanes through `sat((p ^ 255) − (c ^ 255)) = sat(c − p)`; a pass builds its arc minima
//! from 8-windows at even starts only (each lies in two 9-arcs).
//!
//! **Blur**:
//! - Horizontal pass, `u8 → u16`: `vpmaddubsw` of the row bytes against tap pairs, four per
//!   parity (taps (0, 1), (2, 3), (4, 5), (6, –) from bases `x − 3, x − 1, x + 1, x + 3`, plus one
//!   for the odd outputs): each pair sum is at most `255 · 103 < 2¹⁵`, so nothing saturates, and
//!   the four-term sum (at most `255 · 256`) is exact in wrapping 16-bit lanes. Stored biased by
//!   `−2¹⁵` (`x ^ 0x8000`), so the vertical pass can use signed products.
//! - Vertical pass, `u16 → u8`: `vpmaddwd` of row pairs (0, 6), (1, 5), (2, 4) against the equal
//!   taps and (3, constant 512) against (54, 16 448), which adds back the bias and the rounding:
//!   `Σ t·r + 2¹⁵ = Σ t·(r − 2¹⁵) + 512 · 16 448`.

use safe_arch::*;

use super::brief::{ring_refill, ring_row, BLUR_RADIUS, BLUR_TAPS};
use super::fast::CIRCLE;
use crate::image::ImageView;

/// Narrowest row the vector passes take (one 32-pixel block plus the taps); narrower images
/// use the portable kernel.
pub const MIN_WIDTH: usize = 40;

const BIAS: u16 = 0x8000;

/// 32 bytes of `w` from `at` (constant bounds inside the fixed window: no runtime check).
#[inline(always)]
fn win32<const N: usize>(w: &[u8; N], at: usize) -> m256i {
    let mut a = [0u8; 32];
    a.copy_from_slice(&w[at..at + 32]);
    m256i::from(a)
}

/// Sixteen horizontal sums at `x + o, x + o + 2, …, x + o + 30` (`o` 0 or 1) from the window
/// `w = row[x − 3 .. x + 36]` (taps as byte pairs `ws`).
#[inline(always)]
fn hsum(w: &[u8; 39], o: usize, ws: &[m256i; 4]) -> m256i {
    let a = mul_u8i8_add_horizontal_saturating_m256i(win32(w, o), ws[0]);
    let c = mul_u8i8_add_horizontal_saturating_m256i(win32(w, o + 2), ws[1]);
    let d = mul_u8i8_add_horizontal_saturating_m256i(win32(w, o + 4), ws[2]);
    let e = mul_u8i8_add_horizontal_saturating_m256i(win32(w, o + 6), ws[3]);
    add_i16_m256i(add_i16_m256i(a, c), add_i16_m256i(d, e))
}

/// Sixteen vertical outputs from the seven rows' 16 lanes `v` as `u16`, in order (unpack puts
/// [0‥3, 8‥11] | [4‥7, 12‥15] in the lanes; the unsigned pack of the two halves restores the
/// order).
#[inline(always)]
fn vsum(v: [m256i; 7], ws: &[m256i; 4]) -> m256i {
    let c512 = set_splat_i16_m256i(512);
    let mut lo = zeroed_m256i();
    let mut hi = zeroed_m256i();
    for (i, (a, b)) in [(v[0], v[6]), (v[1], v[5]), (v[2], v[4]), (v[3], c512)]
        .into_iter()
        .enumerate()
    {
        lo = add_i32_m256i(
            lo,
            mul_i16_horizontal_add_m256i(unpack_low_i16_m256i(a, b), ws[i]),
        );
        hi = add_i32_m256i(
            hi,
            mul_i16_horizontal_add_m256i(unpack_high_i16_m256i(a, b), ws[i]),
        );
    }
    pack_i32_to_u16_m256i(shr_imm_u32_m256i::<16>(lo), shr_imm_u32_m256i::<16>(hi))
}

/// The 32 `u16` of each row from `x` as two 16-lane vectors, one bounds check per row (`None`
/// past a row's end).
#[inline(always)]
fn rows32(r: &[&[u16]; 7], x: usize) -> Option<([m256i; 7], [m256i; 7])> {
    let mut lo = [zeroed_m256i(); 7];
    let mut hi = [zeroed_m256i(); 7];
    for k in 0..7 {
        let s: &[u16; 32] = r[k].get(x..x + 32)?.try_into().ok()?;
        let mut a = [0u16; 16];
        a.copy_from_slice(&s[..16]);
        lo[k] = m256i::from(a);
        a.copy_from_slice(&s[16..]);
        hi[k] = m256i::from(a);
    }
    Some((lo, hi))
}

/// One row's horizontal sums, biased: `out[x] = (Σ_k t_k · row[reflect(x + k − 3)]) ^ 0x8000`.
fn hpass(row: &[u8], out: &mut [u16]) {
    let w = row.len();
    let t = BLUR_TAPS;
    let pairs = |a: u32, b: u32| -> m256i {
        let p: [i8; 32] = core::array::from_fn(|i| if i % 2 == 0 { a as i8 } else { b as i8 });
        m256i::from(p)
    };
    let ws = [
        pairs(t[0], t[1]),
        pairs(t[2], t[3]),
        pairs(t[4], t[5]),
        pairs(t[6], 0),
    ];
    let bias = set_splat_i16_m256i(BIAS as i16);
    // Outputs x .. x + 32 from the window row[x − 3 .. x + 36]: even outputs x + 2i and odd
    // outputs x + 2i + 1, interleaved back in order.
    let block = |win: &[u8; 39], x: usize, out: &mut [u16]| {
        let (e, o) = (hsum(win, 0, &ws), hsum(win, 1, &ws));
        let lo = unpack_low_i16_m256i(e, o);
        let hi = unpack_high_i16_m256i(e, o);
        let v0 = bitxor_m256i(permute2z_m256i::<0x20>(lo, hi), bias);
        let v1 = bitxor_m256i(permute2z_m256i::<0x31>(lo, hi), bias);
        if let Some(d) = out.get_mut(x..x + 32) {
            let (d0, d1) = d.split_at_mut(16);
            let a0: [u16; 16] = v0.into();
            let a1: [u16; 16] = v1.into();
            d0.copy_from_slice(&a0);
            d1.copy_from_slice(&a1);
        }
    };
    // The first and the last block read past the row ends: their windows are copies with the
    // reflected pixels in place (`reflect(−k) = k`, `reflect(w − 1 + k) = w − 1 − k`), so the
    // border outputs come out of the same vector code. Unreachable `None`s: w ≥ MIN_WIDTH.
    let (Some(head), Some(tail)) = (row.get(..36), row.get(w - 35..)) else {
        return;
    };
    let mut win = [0u8; 39];
    win[0] = row[3];
    win[1] = row[2];
    win[2] = row[1];
    win[3..].copy_from_slice(head);
    block(&win, 0, out);
    // Interior blocks x = 32, 64, …; the last interior one is clamped to end where the tail
    // block's window starts needing reflected pixels, and may overlap the one before it.
    let mut x = 32;
    let last = w - 36;
    while x < w - 32 {
        let xb = x.min(last);
        if let Some(win) = row
            .get(xb - 3..xb + 36)
            .and_then(|s| <&[u8; 39]>::try_from(s).ok())
        {
            block(win, xb, out);
        }
        x += 32;
    }
    win[..35].copy_from_slice(tail);
    win[35] = row[w - 2];
    win[36] = row[w - 3];
    win[37] = row[w - 4];
    win[38] = row[w - 5];
    block(&win, w - 32, out);
}

/// [`super::brief::blur_7x7`] (same contract) for rows of at least [`MIN_WIDTH`] px.
pub fn blur_7x7(src: &ImageView<'_>, dst: &mut [u8], tmp: &mut [u16]) -> bool {
    let (w, h) = (src.width(), src.height());
    if w < MIN_WIDTH || h <= BLUR_RADIUS || dst.len() < w * h || tmp.len() < w * 7 {
        return false;
    }
    let t = BLUR_TAPS;
    let tw = |a: u32, b: u32| {
        set_splat_i32_m256i(((a as u16 as u32) | ((b as u16 as u32) << 16)) as i32)
    };
    let (w06, w15, w24, w3c) = (
        tw(t[0], t[6]),
        tw(t[1], t[5]),
        tw(t[2], t[4]),
        tw(t[3], 16_448),
    );
    let ws = [w06, w15, w24, w3c];
    let (ring, _) = tmp.split_at_mut(w * 7);
    let mut loaded: [isize; 7] = [-1; 7];
    for y in 0..h {
        ring_refill(y, h, w, ring, &mut loaded, |sy, buf| {
            hpass(src.row(sy), buf)
        });
        let r: [&[u16]; 7] = core::array::from_fn(|k| {
            let slot = ring_row(y, k, h).1;
            // `[slot·w..][..w]`: every row's length is `w` by construction, so the per-block
            // bounds checks of `rows32` fold into one.
            &ring[slot * w..][..w]
        });
        let out = &mut dst[y * w..(y + 1) * w];
        let mut x = 0;
        while let Some((lo, hi)) = rows32(&r, x) {
            let v = pack_i16_to_u8_m256i(vsum(lo, &ws), vsum(hi, &ws));
            let v: [u8; 32] = shuffle_ai_i64_all_m256i::<0b11_01_10_00>(v).into();
            if let Some(d) = out.get_mut(x..x + 32) {
                d.copy_from_slice(&v);
            }
            if x + 32 >= w {
                break;
            }
            // The last block overlaps the one before it (w ≥ 32).
            x = (x + 32).min(w - 32);
        }
    }
    true
}

// ------------------------------------------------------------------------------------------
// FAST.

/// The best 9-arc minimum per lane of `sat((p_k ^ f) − (c ^ f))` over the 16 circular arcs
/// (`f = 0`: bright side, `f = 255`: dark side). Each 8-window starting at an even `k` lies in
/// two 9-arcs, `[k − 1, k + 7]` and `[k, k + 8]`, and those cover all 16 arcs, so windows are
/// built at even starts only: `m2_k = min(d_k, d_k+1)`, `m4_k = min(m2_k, m2_k+2)`,
/// `m8_k = min(m4_k, m4_k+4)` (8 each), then both arcs of each (72 operations after the
/// differences, against 112 for the 16 arcs by doubling windows as the portable kernel).
#[inline(always)]
fn arc_best(p: &[m256i; 16], c: m256i, f: m256i) -> m256i {
    let cf = bitxor_m256i(c, f);
    let mut d = [cf; 16];
    for k in 0..16 {
        d[k] = sub_saturating_u8_m256i(bitxor_m256i(p[k], f), cf);
    }
    // Index i holds the window starting at k = 2i.
    let mut m2 = [cf; 8];
    for i in 0..8 {
        m2[i] = min_u8_m256i(d[2 * i], d[2 * i + 1]);
    }
    let mut m4 = [cf; 8];
    for i in 0..8 {
        m4[i] = min_u8_m256i(m2[i], m2[(i + 1) % 8]);
    }
    let mut best = zeroed_m256i();
    for i in 0..8 {
        let m8 = min_u8_m256i(m4[i], m4[(i + 2) % 8]);
        let k = 2 * i;
        let arcs = max_u8_m256i(
            min_u8_m256i(m8, d[(k + 15) % 16]),
            min_u8_m256i(m8, d[(k + 8) % 16]),
        );
        best = max_u8_m256i(best, arcs);
    }
    best
}

/// Window row and byte offset of each circle pixel (`CIRCLE[k] = (dx, dy)` → `(3 + dy, 3 + dx)`),
/// checked against `CIRCLE` at compile time.
const WIN_AT: [(usize, usize); 16] = [
    (0, 3),
    (0, 4),
    (1, 5),
    (2, 6),
    (3, 6),
    (4, 6),
    (5, 5),
    (6, 4),
    (6, 3),
    (6, 2),
    (5, 1),
    (4, 0),
    (3, 0),
    (2, 0),
    (1, 1),
    (0, 2),
];
const _: () = {
    let mut k = 0;
    while k < 16 {
        let (dx, dy) = CIRCLE[k];
        assert!(WIN_AT[k].0 == (3 + dy) as usize && WIN_AT[k].1 == (3 + dx) as usize);
        k += 1;
    }
};

/// FAST scores of the 32 pixels at columns `j..j + 32` of `rows[3]`, where `rows` are the seven
/// image rows around them, each starting 3 px left of column 0 (so pixel `j` of the centre row
/// is `rows[3][j + 3]`), as [`super::fast`]'s portable block: the score where it is at least
/// `t`, else 0. Each row is read as one 38-byte window (one bounds check per row); `None` if a
/// row is too short.
#[inline(always)]
pub fn fast_block(rows: &[&[u8]; 7], j: usize, t: u8) -> Option<[u8; 32]> {
    let mut w: [&[u8; 38]; 7] = [&[0; 38]; 7];
    for (wr, r) in w.iter_mut().zip(rows) {
        *wr = r.get(j..j + 38)?.try_into().ok()?;
    }
    // Circle pixel k is window row `WIN_AT[k].0` at offset `WIN_AT[k].1`, spelled out with
    // constant indices so that every copy has constant bounds.
    let c = win32(w[3], 3);
    let at = |k: usize| win32(w[WIN_AT[k].0], WIN_AT[k].1);
    let p = [
        at(0),
        at(1),
        at(2),
        at(3),
        at(4),
        at(5),
        at(6),
        at(7),
        at(8),
        at(9),
        at(10),
        at(11),
        at(12),
        at(13),
        at(14),
        at(15),
    ];
    let tv = set_splat_i8_m256i(t as i8);
    let hi = add_saturating_u8_m256i(c, tv);
    let lo = sub_saturating_u8_m256i(c, tv);
    // Nonzero where the compass pixel is beyond `c ± t`; a pair test is the lane minimum.
    let b: [m256i; 4] = core::array::from_fn(|i| sub_saturating_u8_m256i(p[4 * i], hi));
    let d: [m256i; 4] = core::array::from_fn(|i| sub_saturating_u8_m256i(lo, p[4 * i]));
    let pairs = |v: &[m256i; 4]| {
        max_u8_m256i(
            max_u8_m256i(min_u8_m256i(v[0], v[1]), min_u8_m256i(v[1], v[2])),
            max_u8_m256i(min_u8_m256i(v[2], v[3]), min_u8_m256i(v[3], v[0])),
        )
    };
    let zero = zeroed_m256i();
    // 255 where the lane fails the bright (dark) compass test.
    let not_bright = cmp_eq_mask_i8_m256i(pairs(&b), zero);
    let not_dark = cmp_eq_mask_i8_m256i(pairs(&d), zero);
    let nb = move_mask_i8_m256i(not_bright) as u32;
    let nd = move_mask_i8_m256i(not_dark) as u32;
    let (any_bright, any_dark) = (nb != u32::MAX, nd != u32::MAX);
    if !any_bright && !any_dark {
        return Some([0; 32]);
    }
    let best = if nb | nd == u32::MAX {
        // No lane can hold both sides: dark-only lanes flipped, one pass.
        arc_best(&p, c, bitandnot_m256i(not_dark, not_bright))
    } else {
        let mut best = zero;
        if any_bright {
            best = arc_best(&p, c, zero);
        }
        if any_dark {
            best = max_u8_m256i(best, arc_best(&p, c, set_splat_i8_m256i(-1)));
        }
        best
    };
    let s = sub_saturating_u8_m256i(best, set_splat_i8_m256i(1));
    let keep = cmp_eq_mask_i8_m256i(max_u8_m256i(s, tv), s);
    Some(bitand_m256i(s, keep).into())
}
