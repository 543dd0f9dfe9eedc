//! The SAD scan of stereo refinement ([`super::sad_scan`]) with explicit AVX2 instructions for
//! x86-64 built with AVX2, through `safe_arch`; the same sums as the portable lane-wise scan
//! (its proptest against the per-window definition runs on both).
//!
//! One 16-lane `i16` vector holds the running SAD of every shift. Per window pixel `(i, y)`:
//! `|(l − l_c) − (r − r_c)| = |(r_c − l_c + l) − r|`, so the per-call vector `r_c − l_c` plus the
//! broadcast left pixel, minus the right row's 16 bytes from column `i` (zero-extended by
//! `vpmovzxbw` straight from the image row), then `vpabsw` and a wrapping add (each term is
//! ≤ 510 and a window has 121, so the sums are exact in 16 bits). LLVM's form of the portable
//! scan spent ≈ 21 instructions per window column on slicing and lane shuffles; this is seven.

use safe_arch::*;

use super::{SAD_HALF_WINDOW, SAD_LANES, SAD_SEARCH_RADIUS};
use crate::image::ImageView;

const W: usize = SAD_HALF_WINDOW;
/// Columns of one window row.
const COLS: usize = 2 * W + 1;
/// Right-row bytes one window row reads: every shift's window plus the padding lanes.
const SPAN: usize = 2 * W + SAD_LANES;
const _: () = assert!(SAD_LANES == 16 && SPAN <= 32 && 2 * SAD_SEARCH_RADIUS < SAD_LANES);

/// [`super::sad_scan`]: the SAD of the centre-normalised windows at (`u_l`, `v`) of `left` and
/// (`u_r0 + k`, `v`) of `right` for every shift `k ≤ 2·SAD_SEARCH_RADIUS` (lane `k`; lanes
/// beyond are padding whose values differ from the portable scan's and are never read). The
/// caller keeps every window inside both images.
pub(super) fn sad_scan(
    left: &ImageView<'_>,
    right: &ImageView<'_>,
    u_l: usize,
    v: usize,
    u_r0: usize,
) -> [u16; SAD_LANES] {
    // The window rows are scattered over two large images (keypoints come in strength order,
    // not row order) and mostly miss the cache: request all of them first.
    for y in v - W..=v + W {
        if let Some(a) = left.row(y).get(u_l - W) {
            prefetch_t0(a);
        }
        let r = right.row(y);
        if let Some(a) = r.get(u_r0 - W) {
            prefetch_t0(a);
        }
        if let Some(a) = r.get(u_r0 - W + SPAN - 1) {
            prefetch_t0(a);
        }
    }
    let mut pad = [0u8; 32];
    let centre = right_span(right.row(v), u_r0 - W, &mut pad);
    let c_r = convert_to_i16_m256i_from_u8_m128i(load_unaligned_m128i(first16::<W>(centre)));
    let base = sub_i16_m256i(c_r, set_splat_i16_m256i(i16::from(left.get(u_l, v))));
    let mut sad = zeroed_m256i();
    for y in v - W..=v + W {
        let l = left
            .row(y)
            .get(u_l - W..u_l + W + 1)
            .and_then(|s| <&[u8; COLS]>::try_from(s).ok())
            .unwrap_or(&[0; COLS]);
        let mut pad = [0u8; 32];
        let r = right_span(right.row(y), u_r0 - W, &mut pad);
        macro_rules! column {
            ($i:literal) => {{
                let rv = convert_to_i16_m256i_from_u8_m128i(load_unaligned_m128i(first16::<$i>(r)));
                let t = sub_i16_m256i(
                    add_i16_m256i(base, set_splat_i16_m256i(i16::from(l[$i]))),
                    rv,
                );
                sad = add_i16_m256i(sad, abs_i16_m256i(t));
            }};
        }
        column!(0);
        column!(1);
        column!(2);
        column!(3);
        column!(4);
        column!(5);
        column!(6);
        column!(7);
        column!(8);
        column!(9);
        column!(10);
    }
    <[u16; SAD_LANES]>::from(sad)
}

/// The 32 bytes of `row` from column `x0`, in place, or copied into the zeroed `pad` where the
/// row ends first (right-border keypoints; the caller keeps the [`SPAN`] bytes the real shifts
/// read inside).
#[inline(always)]
fn right_span<'a>(row: &'a [u8], x0: usize, pad: &'a mut [u8; 32]) -> &'a [u8; 32] {
    let rest = row.get(x0..).unwrap_or(&[]);
    if let Some(s) = rest.first_chunk::<32>() {
        return s;
    }
    let n = rest.len().min(32);
    pad[..n].copy_from_slice(&rest[..n]);
    pad
}

/// Bytes `I..I + 16` of a 32-byte span.
#[inline(always)]
fn first16<const I: usize>(s: &[u8; 32]) -> &[u8; 16] {
    const { assert!(I + 16 <= 32) };
    s[I..].first_chunk::<16>().unwrap_or(&[0; 16])
}
