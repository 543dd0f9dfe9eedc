//! Image pyramids (ORB-SLAM2 conventions): `levels` images, each `1/scale` the size of the one
//! before, made by bilinear downscaling of the previous level.
//!
//! Level `l` has size `round(W / s^l) × round(H / s^l)` where `s^l` is accumulated by repeated
//! `f32` multiplication, exactly as [`level_dim`] computes it (a `const fn`, so presets size
//! their pyramid buffers at compile time with the same arithmetic used at run time).
//!
//! Downscaling is OpenCV's `INTER_LINEAR` geometry (pixel centres aligned, source coordinate
//! `(x + 0.5)·scale − 0.5`, clamped at the borders) computed in fixed point: weights are
//! quantised to 11 bits and the result is rounded half up from 22 fractional bits. It is pure
//! integer arithmetic after the per-column tables, hence bit-identical on every target.
//!
//! Capacity: all levels live in one `[u8; BYTES]`; [`pyramid_bytes`] gives the bytes a size
//! needs. Widths above [`MAX_IMAGE_WIDTH`] are rejected.

use crate::image::{ImageError, ImageView};

#[cfg(all(target_arch = "x86_64", target_feature = "avx2"))]
mod avx2;

/// Most pyramid levels any preset uses (ORB-SLAM2's default).
pub const MAX_LEVELS: usize = 8;
/// Widest image the core accepts (column tables of the resizer live on the stack).
pub const MAX_IMAGE_WIDTH: usize = 2048;
/// Fractional bits of the bilinear weights (OpenCV's `INTER_RESIZE_COEF_BITS`).
const COEF_BITS: u32 = 11;
const COEF_ONE: i32 = 1 << COEF_BITS;

/// `s^level`, accumulated in `f32` by repeated multiplication (ORB-SLAM2's `mvScaleFactor`).
pub const fn scale_factor(level: usize, scale: f32) -> f32 {
    let mut f = 1.0f32;
    let mut i = 0;
    while i < level {
        f *= scale;
        i += 1;
    }
    f
}

/// The size of dimension `dim` at `level`: `round(dim / s^level)`, at least 1.
pub const fn level_dim(dim: usize, level: usize, scale: f32) -> usize {
    let inv = 1.0f32 / scale_factor(level, scale);
    let v = (dim as f32 * inv + 0.5) as usize;
    if v == 0 {
        1
    } else {
        v
    }
}

/// Bytes all `levels` of a `width × height` pyramid need.
pub const fn pyramid_bytes(width: usize, height: usize, levels: usize, scale: f32) -> usize {
    let mut total = 0;
    let mut l = 0;
    while l < levels {
        total += level_dim(width, l, scale) * level_dim(height, l, scale);
        l += 1;
    }
    total
}

/// Why a pyramid could not be built.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum PyramidError {
    /// The level count is 0 or above [`MAX_LEVELS`].
    BadLevelCount(usize),
    /// The scale factor is not a finite number in (1, 4].
    BadScale,
    /// The source image is too large or otherwise unusable.
    Image(ImageError),
}

impl core::fmt::Display for PyramidError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            Self::BadLevelCount(n) => write!(f, "pyramid level count {n} not in 1..={MAX_LEVELS}"),
            Self::BadScale => write!(f, "pyramid scale factor must be finite and in (1, 4]"),
            Self::Image(e) => write!(f, "pyramid source: {e}"),
        }
    }
}

impl core::error::Error for PyramidError {}

impl From<ImageError> for PyramidError {
    fn from(e: ImageError) -> Self {
        Self::Image(e)
    }
}

#[derive(Clone, Copy, Debug, Default)]
struct Level {
    offset: usize,
    width: usize,
    height: usize,
}

/// The geometry between one pyramid level and level 0, as the resizer maps pixel centres:
/// `x₀ = (x + 0.5)·W₀/W_l − 0.5` (and the same with heights). Successive levels compose
/// exactly, since each is resized from the one before with the ratio of their sizes.
///
/// ORB-SLAM2 and OpenCV report `x·s^l` instead, which lies `0.5·(s^l − 1)` px up and left of
/// the pixel's centre (1.3 px at level 7 of 1.2) and drifts with the rounding of the level's
/// size.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LevelMap {
    rx: f32,
    ry: f32,
}

impl LevelMap {
    /// Level 0's map to itself.
    pub const IDENTITY: Self = Self { rx: 1.0, ry: 1.0 };

    /// `(W₀/W_l, H₀/H_l)`: level-0 pixels per level pixel, per axis.
    pub fn ratios(&self) -> (f32, f32) {
        (self.rx, self.ry)
    }

    /// Level-0 coordinates of the level point (`x`, `y`).
    pub fn to_base(&self, x: f32, y: f32) -> (f32, f32) {
        if *self == Self::IDENTITY {
            return (x, y);
        }
        ((x + 0.5) * self.rx - 0.5, (y + 0.5) * self.ry - 0.5)
    }

    /// Level coordinates of the level-0 point (`x`, `y`): the inverse of
    /// [`LevelMap::to_base`].
    pub fn to_level(&self, x: f32, y: f32) -> (f32, f32) {
        if *self == Self::IDENTITY {
            return (x, y);
        }
        ((x + 0.5) / self.rx - 0.5, (y + 0.5) / self.ry - 0.5)
    }
}

/// Per-level scale tables of a pyramid (ORB-SLAM2's `mvScaleFactor`, `mvLevelSigma2`…).
#[derive(Clone, Copy, Debug)]
pub struct Scales {
    levels: usize,
    scale: [f32; MAX_LEVELS],
    inv_scale: [f32; MAX_LEVELS],
    sigma2: [f32; MAX_LEVELS],
    inv_sigma2: [f32; MAX_LEVELS],
}

impl Scales {
    /// No levels, all tables zero (the state of an unbuilt pyramid; all-zero bytes so that a
    /// `static` pyramid lands in `.bss`, not `.data`).
    pub const EMPTY: Self = Self {
        levels: 0,
        scale: [0.0; MAX_LEVELS],
        inv_scale: [0.0; MAX_LEVELS],
        sigma2: [0.0; MAX_LEVELS],
        inv_sigma2: [0.0; MAX_LEVELS],
    };

    /// Tables for `levels` levels of factor `s` (unchecked: use [`Scales::checked`] on input).
    pub const fn new(levels: usize, s: f32) -> Self {
        let mut t = Self {
            levels,
            scale: [1.0; MAX_LEVELS],
            inv_scale: [1.0; MAX_LEVELS],
            sigma2: [1.0; MAX_LEVELS],
            inv_sigma2: [1.0; MAX_LEVELS],
        };
        let mut l = 0;
        while l < MAX_LEVELS {
            let f = scale_factor(l, s);
            t.scale[l] = f;
            t.inv_scale[l] = 1.0 / f;
            t.sigma2[l] = f * f;
            t.inv_sigma2[l] = 1.0 / (f * f);
            l += 1;
        }
        t
    }

    /// Tables after validating the level count and factor.
    pub fn checked(levels: usize, s: f32) -> Result<Self, PyramidError> {
        if levels == 0 || levels > MAX_LEVELS {
            return Err(PyramidError::BadLevelCount(levels));
        }
        if !(s > 1.0 && s <= 4.0) {
            return Err(PyramidError::BadScale);
        }
        Ok(Self::new(levels, s))
    }

    /// Number of levels.
    #[inline]
    pub fn levels(&self) -> usize {
        self.levels
    }
    /// `s^level` (level clamped to the table).
    #[inline]
    pub fn scale(&self, level: usize) -> f32 {
        self.scale[level.min(MAX_LEVELS - 1)]
    }
    /// `1 / s^level`.
    #[inline]
    pub fn inv_scale(&self, level: usize) -> f32 {
        self.inv_scale[level.min(MAX_LEVELS - 1)]
    }
    /// Measurement variance at `level`: `s^(2·level)` px².
    #[inline]
    pub fn sigma2(&self, level: usize) -> f32 {
        self.sigma2[level.min(MAX_LEVELS - 1)]
    }
    /// Information of one pixel coordinate at `level`: `1 / s^(2·level)`.
    #[inline]
    pub fn inv_sigma2(&self, level: usize) -> f32 {
        self.inv_sigma2[level.min(MAX_LEVELS - 1)]
    }
}

/// An image pyramid whose levels share one `[u8; BYTES]` buffer.
pub struct Pyramid<const BYTES: usize> {
    data: [u8; BYTES],
    levels: [Level; MAX_LEVELS],
    scales: Scales,
    built: usize,
}

impl<const BYTES: usize> Default for Pyramid<BYTES> {
    fn default() -> Self {
        Self::new()
    }
}

impl<const BYTES: usize> Pyramid<BYTES> {
    /// Capacity in bytes (all levels).
    pub const CAPACITY: usize = BYTES;

    /// An empty pyramid. All-zero bytes: a `static` one costs no flash and no start-up copy.
    pub const fn new() -> Self {
        Self {
            data: [0; BYTES],
            levels: [Level {
                offset: 0,
                width: 0,
                height: 0,
            }; MAX_LEVELS],
            scales: Scales::EMPTY,
            built: 0,
        }
    }

    /// Builds `levels` levels of factor `scale` from `src` (level 0 is a copy of `src`).
    ///
    /// On error the pyramid is left empty.
    pub fn build(
        &mut self,
        src: &ImageView<'_>,
        levels: usize,
        scale: f32,
    ) -> Result<(), PyramidError> {
        self.built = 0;
        let scales = Scales::checked(levels, scale)?;
        let (w, h) = (src.width(), src.height());
        self.layout(w, h, levels, scale)?;
        // Level 0: copy.
        for y in 0..h {
            self.data[y * w..(y + 1) * w].copy_from_slice(src.row(y));
        }
        self.build_upper(levels, scales);
        Ok(())
    }

    /// The buffer of a `width × height` level 0 (packed rows), for writing an image straight
    /// into the pyramid: a board reads its camera frame here and then calls
    /// [`Pyramid::build_in_place`], needing no separate image buffer. Empties the pyramid.
    pub fn level0_mut(&mut self, width: usize, height: usize) -> Result<&mut [u8], PyramidError> {
        self.built = 0;
        let n = width.checked_mul(height).filter(|&n| n <= BYTES && n > 0);
        match n {
            Some(n) if width <= MAX_IMAGE_WIDTH => Ok(&mut self.data[..n]),
            _ if width == 0 || height == 0 => Err(PyramidError::Image(ImageError::Empty)),
            _ => Err(PyramidError::Image(ImageError::TooLarge {
                width,
                height,
                capacity: BYTES,
            })),
        }
    }

    /// Builds `levels` levels of factor `scale` over the `width × height` level 0 already
    /// written through [`Pyramid::level0_mut`]. The result is bit-identical to
    /// [`Pyramid::build`] of the same image (both run the same code after level 0).
    ///
    /// On error the pyramid is left empty.
    pub fn build_in_place(
        &mut self,
        width: usize,
        height: usize,
        levels: usize,
        scale: f32,
    ) -> Result<(), PyramidError> {
        self.built = 0;
        let scales = Scales::checked(levels, scale)?;
        if width == 0 || height == 0 {
            return Err(PyramidError::Image(ImageError::Empty));
        }
        self.layout(width, height, levels, scale)?;
        self.build_upper(levels, scales);
        Ok(())
    }

    /// Checks that a `w × h` image of `levels` levels fits and records the level layout.
    fn layout(
        &mut self,
        w: usize,
        h: usize,
        levels: usize,
        scale: f32,
    ) -> Result<(), PyramidError> {
        let needed = pyramid_bytes(w, h, levels, scale);
        if w > MAX_IMAGE_WIDTH || needed > BYTES {
            return Err(PyramidError::Image(ImageError::TooLarge {
                width: w,
                height: h,
                capacity: BYTES,
            }));
        }
        let mut offset = 0;
        for l in 0..levels {
            let (lw, lh) = (level_dim(w, l, scale), level_dim(h, l, scale));
            self.levels[l] = Level {
                offset,
                width: lw,
                height: lh,
            };
            offset += lw * lh;
        }
        Ok(())
    }

    /// Levels 1.. from level 0 (layout recorded by [`Pyramid::layout`]).
    fn build_upper(&mut self, levels: usize, scales: Scales) {
        for l in 1..levels {
            let prev = self.levels[l - 1];
            let cur = self.levels[l];
            let (head, tail) = self.data.split_at_mut(cur.offset);
            let src_px = &head[prev.offset..prev.offset + prev.width * prev.height];
            let dst_px = &mut tail[..cur.width * cur.height];
            resize_bilinear(
                src_px,
                prev.width,
                prev.height,
                dst_px,
                cur.width,
                cur.height,
            );
        }
        self.scales = scales;
        self.built = levels;
    }

    /// Number of built levels (0 before a successful [`Pyramid::build`]).
    pub fn levels(&self) -> usize {
        self.built
    }

    /// Scale tables of the built pyramid.
    pub fn scales(&self) -> &Scales {
        &self.scales
    }

    /// Level `l`, or `None` if it was not built.
    pub fn level(&self, l: usize) -> Option<ImageView<'_>> {
        if l >= self.built {
            return None;
        }
        let lv = self.levels[l];
        ImageView::packed(
            &self.data[lv.offset..lv.offset + lv.width * lv.height],
            lv.width,
            lv.height,
        )
        .ok()
    }

    /// How the pixels of level `l` map to level 0 ([`LevelMap`]); the identity for level 0
    /// and for a level that was not built.
    pub fn level_map(&self, l: usize) -> LevelMap {
        if l == 0 || l >= self.built {
            return LevelMap::IDENTITY;
        }
        let (b, v) = (self.levels[0], self.levels[l]);
        LevelMap {
            rx: b.width as f32 / v.width as f32,
            ry: b.height as f32 / v.height as f32,
        }
    }

    /// Feeds every built level to a digest.
    pub fn digest_into(&self, d: &mut crate::digest::Digest) {
        d.u32(self.built as u32);
        for l in 0..self.built {
            if let Some(v) = self.level(l) {
                v.digest_into(d);
            }
        }
    }
}

/// Source index and 11-bit weight of the right neighbour, per destination coordinate.
#[inline]
fn coefficient(dst: usize, src_len: usize, ratio: f32) -> (usize, i32) {
    let f = (dst as f32 + 0.5) * ratio - 0.5;
    let fl = crate::math::floor(f);
    let mut i = fl as i64;
    let mut frac = f - fl;
    if i < 0 {
        i = 0;
        frac = 0.0;
    }
    if i as usize >= src_len - 1 {
        i = (src_len - 1) as i64;
        frac = 0.0;
    }
    let w1 = crate::math::round_to_i32(frac * COEF_ONE as f32).clamp(0, COEF_ONE);
    (i as usize, w1)
}

/// Bilinear resize of packed `src` (`sw × sh`) into packed `dst` (`dw × dh`), fixed point.
///
/// On targets with vector units (x86-64, AArch64) this is [`resize_bilinear_rows`], elsewhere
/// (Cortex-M, where its 40 KiB of row tables would weigh on the stack)
/// [`resize_bilinear_scalar`]; both give the same bytes (tested).
///
/// Preconditions (checked by the caller): `dw ≤ MAX_IMAGE_WIDTH`, buffers hold their images.
#[inline]
pub fn resize_bilinear(src: &[u8], sw: usize, sh: usize, dst: &mut [u8], dw: usize, dh: usize) {
    if crate::VECTOR_UNITS {
        resize_bilinear_rows(src, sw, sh, dst, dw, dh);
    } else {
        resize_bilinear_scalar(src, sw, sh, dst, dw, dh);
    }
}

/// [`resize_bilinear`] in two passes per destination row: the two source rows are blended
/// vertically over the whole row (`u8 × 11-bit` weights, exact in `u32`; vectorises), then each
/// destination pixel blends two of those sums horizontally (index tables masked to the buffer,
/// so no bounds checks; on x86-64 with AVX2 eight outputs at a time from lane permutes of a
/// 16-lane window, `avx2::hpass`). The bilinear form has no intermediate rounding, so
/// blending vertically first gives exactly the scalar kernel's integers: the same bytes.
pub fn resize_bilinear_rows(
    src: &[u8],
    sw: usize,
    sh: usize,
    dst: &mut [u8],
    dw: usize,
    dh: usize,
) {
    const MASK: usize = MAX_IMAGE_WIDTH - 1;
    const _: () = assert!(MAX_IMAGE_WIDTH.is_power_of_two());
    if sw == 0 || sh == 0 || dw == 0 || dh == 0 || dw > MAX_IMAGE_WIDTH || sw > MAX_IMAGE_WIDTH {
        return;
    }
    if src.len() < sw * sh || dst.len() < dw * dh {
        return;
    }
    let rx = sw as f32 / dw as f32;
    let ry = sh as f32 / dh as f32;
    let mut xi0 = [0u32; MAX_IMAGE_WIDTH];
    let mut xi1 = [0u32; MAX_IMAGE_WIDTH];
    let mut xw0 = [0u32; MAX_IMAGE_WIDTH];
    let mut xw1 = [0u32; MAX_IMAGE_WIDTH];
    for x in 0..dw {
        let (i, w) = coefficient(x, sw, rx);
        xi0[x] = i as u32;
        xi1[x] = (i + 1).min(sw - 1) as u32;
        xw1[x] = w as u32;
        xw0[x] = (COEF_ONE - w) as u32;
    }
    // Sixteen lanes of slack: the AVX2 pass reads 16-lane windows.
    let mut vsum = [0u32; MAX_IMAGE_WIDTH + 16];
    for (y, out) in dst[..dw * dh].chunks_exact_mut(dw).enumerate() {
        let (iy, wy1) = coefficient(y, sh, ry);
        let iy1 = (iy + 1).min(sh - 1);
        let (wy1, wy0) = (wy1 as u32, (COEF_ONE - wy1) as u32);
        let (r0, r1) = (&src[iy * sw..(iy + 1) * sw], &src[iy1 * sw..(iy1 + 1) * sw]);
        for ((v, &a), &b) in vsum[..sw].iter_mut().zip(r0).zip(r1) {
            *v = u32::from(a) * wy0 + u32::from(b) * wy1;
        }
        #[cfg(all(target_arch = "x86_64", target_feature = "avx2"))]
        let done = avx2::hpass(
            &vsum,
            (&xi0[..dw], &xi1[..dw]),
            (&xw0[..dw], &xw1[..dw]),
            out,
            COEF_BITS,
        );
        #[cfg(not(all(target_arch = "x86_64", target_feature = "avx2")))]
        let done = 0;
        let it = out[done..]
            .iter_mut()
            .zip(&xi0[done..dw])
            .zip(&xi1[done..dw]);
        let ws = xw0[done..dw].iter().zip(&xw1[done..dw]);
        for (((o, &i0), &i1), (&w0, &w1)) in it.zip(ws) {
            let (a, b) = (vsum[i0 as usize & MASK], vsum[i1 as usize & MASK]);
            *o = ((a * w0 + b * w1 + (1 << (2 * COEF_BITS - 1))) >> (2 * COEF_BITS)) as u8;
        }
    }
}

/// [`resize_bilinear`] pixel by pixel (the portable reference).
pub fn resize_bilinear_scalar(
    src: &[u8],
    sw: usize,
    sh: usize,
    dst: &mut [u8],
    dw: usize,
    dh: usize,
) {
    if sw == 0 || sh == 0 || dw == 0 || dh == 0 || dw > MAX_IMAGE_WIDTH {
        return;
    }
    let rx = sw as f32 / dw as f32;
    let ry = sh as f32 / dh as f32;
    let mut xi = [0u16; MAX_IMAGE_WIDTH];
    let mut xw = [0u16; MAX_IMAGE_WIDTH];
    for x in 0..dw {
        let (i, w) = coefficient(x, sw, rx);
        xi[x] = i as u16;
        xw[x] = w as u16;
    }
    for y in 0..dh {
        let (iy, wy1) = coefficient(y, sh, ry);
        let wy0 = COEF_ONE - wy1;
        let iy1 = (iy + 1).min(sh - 1);
        let r0 = &src[iy * sw..(iy + 1) * sw];
        let r1 = &src[iy1 * sw..(iy1 + 1) * sw];
        let out = &mut dst[y * dw..(y + 1) * dw];
        for x in 0..dw {
            let i0 = xi[x] as usize;
            let i1 = (i0 + 1).min(sw - 1);
            let wx1 = xw[x] as i32;
            let wx0 = COEF_ONE - wx1;
            let h0 = r0[i0] as i32 * wx0 + r0[i1] as i32 * wx1;
            let h1 = r1[i0] as i32 * wx0 + r1[i1] as i32 * wx1;
            let v = (h0 * wy0 + h1 * wy1 + (1 << (2 * COEF_BITS - 1))) >> (2 * COEF_BITS);
            out[x] = v as u8;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A bright Gaussian blob's intensity centroid, found at every level and mapped back by
    /// [`LevelMap::to_base`], lands where it was drawn at level 0; the ORB-SLAM2 mapping
    /// `x·s^l` misses it by `0.5·(s^l − 1)` px.
    #[test]
    fn level_map_puts_level_pixels_where_they_came_from() {
        const W: usize = 320;
        const H: usize = 240;
        let (cx, cy, sigma) = (150.3f32, 100.7f32, 7.0f32);
        let px: std::vec::Vec<u8> = (0..W * H)
            .map(|i| {
                let (x, y) = ((i % W) as f32 - cx, (i / W) as f32 - cy);
                let g = libm::expf(-(x * x + y * y) / (2.0 * sigma * sigma));
                (20.0 + 200.0 * g + 0.5) as u8
            })
            .collect();
        let mut pyr = std::boxed::Box::new(Pyramid::<{ pyramid_bytes(W, H, 8, 1.2) }>::new());
        pyr.build(&ImageView::packed(&px, W, H).unwrap(), 8, 1.2)
            .unwrap();
        for l in 0..8 {
            let img = pyr.level(l).unwrap();
            let (mut sw, mut sx, mut sy) = (0f64, 0f64, 0f64);
            for y in 0..img.height() {
                for x in 0..img.width() {
                    let v = f64::from(img.get(x, y)).max(20.0) - 20.0;
                    sw += v;
                    sx += v * x as f64;
                    sy += v * y as f64;
                }
            }
            let (lx, ly) = ((sx / sw) as f32, (sy / sw) as f32);
            let map = pyr.level_map(l);
            let (bx, by) = map.to_base(lx, ly);
            assert!(
                (bx - cx).abs() < 0.06 && (by - cy).abs() < 0.06,
                "level {l}: ({bx}, {by})"
            );
            let (ix, iy) = map.to_level(bx, by);
            assert!(
                (ix - lx).abs() < 1e-3 && (iy - ly).abs() < 1e-3,
                "level {l}"
            );
            let s = pyr.scales().scale(l);
            if l >= 5 {
                let miss = (lx * s - cx).abs().max((ly * s - cy).abs());
                assert!(miss > 0.8, "level {l}: x·s misses by {miss}");
            }
        }
        assert_eq!(pyr.level_map(0), LevelMap::IDENTITY);
        assert_eq!(pyr.level_map(0).to_base(10.3, 4.7), (10.3, 4.7));
        assert_eq!(pyr.level_map(8), LevelMap::IDENTITY);
        let (rx, ry) = pyr.level_map(3).ratios();
        let l3 = pyr.level(3).unwrap();
        assert_eq!(
            (rx, ry),
            (W as f32 / l3.width() as f32, H as f32 / l3.height() as f32)
        );
    }

    #[test]
    fn level_sizes_match_orbslam() {
        // ORB-SLAM2 on KITTI 1241×376 at s = 1.2.
        let w: [usize; 8] = core::array::from_fn(|l| level_dim(1241, l, 1.2));
        assert_eq!(w, [1241, 1034, 862, 718, 598, 499, 416, 346]);
        assert_eq!(level_dim(320, 7, 1.2), 89);
        assert_eq!(pyramid_bytes(4, 4, 1, 1.2), 16);
    }

    #[test]
    fn constant_image_stays_constant() {
        let src = [93u8; 64 * 48];
        let mut p = Pyramid::<{ pyramid_bytes(64, 48, 8, 1.2) }>::new();
        p.build(&ImageView::packed(&src, 64, 48).unwrap(), 8, 1.2)
            .unwrap();
        assert_eq!(p.levels(), 8);
        for l in 0..8 {
            let v = p.level(l).unwrap();
            for y in 0..v.height() {
                assert!(v.row(y).iter().all(|&b| b == 93));
            }
        }
        assert!(p.level(8).is_none());
    }

    #[test]
    fn build_in_place_equals_build() {
        const B: usize = pyramid_bytes(97, 61, 8, 1.2);
        let mut rng = crate::rng::Rng::new(7);
        let src: [u8; 97 * 61] = core::array::from_fn(|_| rng.below(256) as u8);
        let mut a = Pyramid::<B>::new();
        a.build(&ImageView::packed(&src, 97, 61).unwrap(), 8, 1.2)
            .unwrap();
        let mut b = Pyramid::<B>::new();
        b.level0_mut(97, 61).unwrap().copy_from_slice(&src);
        assert_eq!(b.levels(), 0);
        b.build_in_place(97, 61, 8, 1.2).unwrap();
        let (mut da, mut db) = (crate::digest::Digest::new(), crate::digest::Digest::new());
        a.digest_into(&mut da);
        b.digest_into(&mut db);
        assert_eq!(da.value(), db.value());
        assert!(b.level0_mut(0, 5).is_err());
        assert!(b.level0_mut(97, 61 * 8).is_err());
        assert!(b.level0_mut(usize::MAX, 2).is_err());
        assert!(b.build_in_place(97, 61, 0, 1.2).is_err());
        assert!(b.build_in_place(0, 61, 8, 1.2).is_err());
        assert_eq!(b.levels(), 0);
    }

    #[test]
    fn rejects_bad_input() {
        let src = [0u8; 64 * 48];
        let img = ImageView::packed(&src, 64, 48).unwrap();
        let mut small = Pyramid::<1000>::new();
        assert!(matches!(
            small.build(&img, 8, 1.2),
            Err(PyramidError::Image(_))
        ));
        assert_eq!(small.levels(), 0);
        let mut p = Pyramid::<{ 64 * 48 * 4 }>::new();
        assert_eq!(p.build(&img, 0, 1.2), Err(PyramidError::BadLevelCount(0)));
        assert_eq!(p.build(&img, 9, 1.2), Err(PyramidError::BadLevelCount(9)));
        assert_eq!(p.build(&img, 8, f32::NAN), Err(PyramidError::BadScale));
        assert_eq!(p.build(&img, 8, 1.0), Err(PyramidError::BadScale));
    }

    #[test]
    fn halving_averages_pairs() {
        // Scale 2 maps each output pixel to the midpoint of two inputs: exact average.
        let src: [u8; 8] = [0, 100, 50, 50, 200, 0, 10, 30];
        let mut dst = [0u8; 4];
        resize_bilinear(&src, 8, 1, &mut dst, 4, 1);
        assert_eq!(dst, [50, 50, 100, 20]);
    }

    proptest::proptest! {
        #![proptest_config(proptest::prelude::ProptestConfig::with_cases(300))]
        #[test]
        fn row_resize_is_bit_identical(
            sw in 1usize..90,
            sh in 1usize..40,
            dw in 1usize..90,
            dh in 1usize..40,
            seed in 0u64..u64::MAX,
        ) {
            let mut rng = crate::rng::Rng::new(seed);
            let src: std::vec::Vec<u8> = (0..sw * sh).map(|_| (rng.next_u32() >> 24) as u8).collect();
            let mut a = std::vec![0u8; dw * dh];
            let mut b = std::vec![1u8; dw * dh];
            resize_bilinear_rows(&src, sw, sh, &mut a, dw, dh);
            resize_bilinear_scalar(&src, sw, sh, &mut b, dw, dh);
            proptest::prop_assert_eq!(a, b);
        }
    }

    #[test]
    fn row_resize_matches_on_pyramid_sizes() {
        // The 1.2 chain from KITTI width, extreme pixels included.
        let (mut w, mut h) = (1241usize, 60usize);
        let mut src = std::vec![0u8; w * h];
        crate::workload::test_pattern(&mut src, w, h, 3);
        src[0] = 255;
        src[w * h - 1] = 255;
        for _ in 0..7 {
            let (dw, dh) = (
                (w as f32 / 1.2 + 0.5) as usize,
                (h as f32 / 1.2 + 0.5) as usize,
            );
            let mut a = std::vec![0u8; dw * dh];
            let mut b = std::vec![0u8; dw * dh];
            resize_bilinear_rows(&src, w, h, &mut a, dw, dh);
            resize_bilinear_scalar(&src, w, h, &mut b, dw, dh);
            assert_eq!(a, b);
            (src, w, h) = (a, dw, dh);
        }
    }

    #[test]
    fn scales_tables() {
        let s = Scales::checked(8, 1.2).unwrap();
        assert!((s.scale(7) - 3.583_18).abs() < 1e-4);
        assert!((s.sigma2(1) - 1.44).abs() < 1e-6);
        assert!((s.inv_sigma2(2) * s.sigma2(2) - 1.0).abs() < 1e-6);
    }
}
