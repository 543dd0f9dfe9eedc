//! Grayscale images: borrowed views and fixed-capacity owned planes.
//!
//! An [`ImageView`] is a checked window onto caller-owned bytes (width, height, row stride).
//! Its constructor validates the sizes once; after that, every pixel access inside
//! `0..width × 0..height` is in bounds and no method panics on valid coordinates.
//! A [`Plane`] owns a `[u8; N]` and holds one image of at most `N` pixels (packed rows,
//! stride = width); it never grows.

use core::fmt;

/// Why an image could not be made or filled.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ImageError {
    /// Width or height is zero.
    Empty,
    /// The row stride is smaller than the width.
    StrideTooSmall {
        /// Image width in pixels.
        width: usize,
        /// Given row stride in bytes.
        stride: usize,
    },
    /// The buffer holds fewer bytes than `stride × (height − 1) + width`.
    BufferTooSmall {
        /// Bytes needed.
        needed: usize,
        /// Bytes given.
        got: usize,
    },
    /// The image exceeds a fixed capacity (of a plane, a pyramid or a preset).
    TooLarge {
        /// Width in pixels.
        width: usize,
        /// Height in pixels.
        height: usize,
        /// What the capacity allows, in pixels.
        capacity: usize,
    },
    /// Two images that must agree in size do not.
    SizeMismatch,
}

impl fmt::Display for ImageError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match *self {
            Self::Empty => write!(f, "image has zero width or height"),
            Self::StrideTooSmall { width, stride } => {
                write!(f, "row stride {stride} is smaller than the width {width}")
            }
            Self::BufferTooSmall { needed, got } => {
                write!(f, "image buffer holds {got} bytes, {needed} needed")
            }
            Self::TooLarge {
                width,
                height,
                capacity,
            } => write!(
                f,
                "image of {width}×{height} exceeds the capacity of {capacity} pixels"
            ),
            Self::SizeMismatch => write!(f, "image sizes do not match"),
        }
    }
}

impl core::error::Error for ImageError {}

/// Bytes a `width × height` image with row `stride` occupies (last row not padded).
fn required_len(width: usize, height: usize, stride: usize) -> Option<usize> {
    stride
        .checked_mul(height.checked_sub(1)?)?
        .checked_add(width)
}

fn check_dims(len: usize, width: usize, height: usize, stride: usize) -> Result<(), ImageError> {
    if width == 0 || height == 0 {
        return Err(ImageError::Empty);
    }
    if stride < width {
        return Err(ImageError::StrideTooSmall { width, stride });
    }
    let needed = required_len(width, height, stride).ok_or(ImageError::TooLarge {
        width,
        height,
        capacity: len,
    })?;
    if len < needed {
        return Err(ImageError::BufferTooSmall { needed, got: len });
    }
    Ok(())
}

/// A borrowed, read-only 8-bit grayscale image.
#[derive(Clone, Copy)]
pub struct ImageView<'a> {
    data: &'a [u8],
    width: usize,
    height: usize,
    stride: usize,
}

impl fmt::Debug for ImageView<'_> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "ImageView({}×{}, stride {})",
            self.width, self.height, self.stride
        )
    }
}

impl<'a> ImageView<'a> {
    /// A view of `width × height` pixels, rows `stride` bytes apart, over `data`.
    pub fn new(
        data: &'a [u8],
        width: usize,
        height: usize,
        stride: usize,
    ) -> Result<Self, ImageError> {
        check_dims(data.len(), width, height, stride)?;
        Ok(Self {
            data,
            width,
            height,
            stride,
        })
    }

    /// A view over packed rows (stride = width).
    pub fn packed(data: &'a [u8], width: usize, height: usize) -> Result<Self, ImageError> {
        Self::new(data, width, height, width)
    }

    /// Width in pixels.
    #[inline]
    pub fn width(&self) -> usize {
        self.width
    }
    /// Height in pixels.
    #[inline]
    pub fn height(&self) -> usize {
        self.height
    }
    /// Row stride in bytes.
    #[inline]
    pub fn stride(&self) -> usize {
        self.stride
    }
    /// The underlying bytes (from the first pixel to the end of the last row).
    #[inline]
    pub fn data(&self) -> &'a [u8] {
        self.data
    }

    /// Row `y` as exactly `width` bytes. `y` must be `< height`.
    #[inline]
    pub fn row(&self, y: usize) -> &'a [u8] {
        let start = y * self.stride;
        &self.data[start..start + self.width]
    }

    /// Pixel at column `x`, row `y` (both in range).
    #[inline]
    pub fn get(&self, x: usize, y: usize) -> u8 {
        self.data[y * self.stride + x]
    }

    /// Pixel at (`x`, `y`), or `None` outside the image.
    #[inline]
    pub fn get_checked(&self, x: i32, y: i32) -> Option<u8> {
        if x < 0 || y < 0 || x as usize >= self.width || y as usize >= self.height {
            return None;
        }
        Some(self.get(x as usize, y as usize))
    }

    /// Whether `(x, y)` lies at least `border` pixels inside every edge.
    #[inline]
    pub fn is_inside(&self, x: i32, y: i32, border: i32) -> bool {
        x >= border
            && y >= border
            && (x as i64) < self.width as i64 - border as i64
            && (y as i64) < self.height as i64 - border as i64
    }

    /// Feeds size and pixels to a digest.
    pub fn digest_into(&self, d: &mut crate::digest::Digest) {
        d.u32(self.width as u32).u32(self.height as u32);
        for y in 0..self.height {
            d.bytes(self.row(y));
        }
    }
}

/// A borrowed, writable 8-bit grayscale image.
pub struct ImageViewMut<'a> {
    data: &'a mut [u8],
    width: usize,
    height: usize,
    stride: usize,
}

impl<'a> ImageViewMut<'a> {
    /// A writable view of `width × height` pixels with row `stride` over `data`.
    pub fn new(
        data: &'a mut [u8],
        width: usize,
        height: usize,
        stride: usize,
    ) -> Result<Self, ImageError> {
        check_dims(data.len(), width, height, stride)?;
        Ok(Self {
            data,
            width,
            height,
            stride,
        })
    }
    /// Width in pixels.
    #[inline]
    pub fn width(&self) -> usize {
        self.width
    }
    /// Height in pixels.
    #[inline]
    pub fn height(&self) -> usize {
        self.height
    }
    /// Row `y` (in range), writable.
    #[inline]
    pub fn row_mut(&mut self, y: usize) -> &mut [u8] {
        let start = y * self.stride;
        &mut self.data[start..start + self.width]
    }
    /// Sets pixel (`x`, `y`) (in range).
    #[inline]
    pub fn set(&mut self, x: usize, y: usize, v: u8) {
        self.data[y * self.stride + x] = v;
    }
    /// A read-only view of the same pixels.
    pub fn as_view(&self) -> ImageView<'_> {
        ImageView {
            data: self.data,
            width: self.width,
            height: self.height,
            stride: self.stride,
        }
    }
}

/// An owned image of at most `N` pixels, rows packed.
#[derive(Clone)]
pub struct Plane<const N: usize> {
    data: [u8; N],
    width: usize,
    height: usize,
}

impl<const N: usize> Default for Plane<N> {
    fn default() -> Self {
        Self::new()
    }
}

impl<const N: usize> Plane<N> {
    /// Capacity in pixels.
    pub const CAPACITY: usize = N;

    /// An empty plane (zero size until [`Plane::resize`] or [`Plane::copy_from`]).
    pub const fn new() -> Self {
        Self {
            data: [0; N],
            width: 0,
            height: 0,
        }
    }

    /// Sets the size to `width × height` (contents unspecified but initialised).
    pub fn resize(&mut self, width: usize, height: usize) -> Result<(), ImageError> {
        if width == 0 || height == 0 {
            return Err(ImageError::Empty);
        }
        match width.checked_mul(height) {
            Some(n) if n <= N => {
                self.width = width;
                self.height = height;
                Ok(())
            }
            _ => Err(ImageError::TooLarge {
                width,
                height,
                capacity: N,
            }),
        }
    }

    /// Copies `src` into this plane, taking its size.
    pub fn copy_from(&mut self, src: &ImageView<'_>) -> Result<(), ImageError> {
        self.resize(src.width(), src.height())?;
        let w = src.width();
        for y in 0..src.height() {
            self.data[y * w..(y + 1) * w].copy_from_slice(src.row(y));
        }
        Ok(())
    }

    /// Width in pixels (0 when empty).
    pub fn width(&self) -> usize {
        self.width
    }
    /// Height in pixels (0 when empty).
    pub fn height(&self) -> usize {
        self.height
    }

    /// The image, or `None` while the plane is empty.
    pub fn view(&self) -> Option<ImageView<'_>> {
        ImageView::packed(
            &self.data[..self.width * self.height],
            self.width,
            self.height,
        )
        .ok()
    }

    /// The image, writable, or `None` while the plane is empty.
    pub fn view_mut(&mut self) -> Option<ImageViewMut<'_>> {
        let (w, h) = (self.width, self.height);
        ImageViewMut::new(&mut self.data[..w * h], w, h, w).ok()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn view_rejects_inconsistent_sizes() {
        let buf = [0u8; 100];
        assert_eq!(
            ImageView::new(&buf, 0, 10, 10).unwrap_err(),
            ImageError::Empty
        );
        assert_eq!(
            ImageView::new(&buf, 10, 0, 10).unwrap_err(),
            ImageError::Empty
        );
        assert_eq!(
            ImageView::new(&buf, 10, 10, 9).unwrap_err(),
            ImageError::StrideTooSmall {
                width: 10,
                stride: 9
            }
        );
        assert_eq!(
            ImageView::new(&buf, 10, 11, 10).unwrap_err(),
            ImageError::BufferTooSmall {
                needed: 110,
                got: 100
            }
        );
        assert!(matches!(
            ImageView::new(&buf, 10, usize::MAX, usize::MAX),
            Err(ImageError::TooLarge { .. })
        ));
        // The last row needs no padding.
        assert!(ImageView::new(&buf[..98], 8, 10, 10).is_ok());
    }

    #[test]
    fn view_access() {
        let buf: [u8; 12] = core::array::from_fn(|i| i as u8);
        let v = ImageView::new(&buf, 3, 3, 4).unwrap();
        assert_eq!(v.row(1), &[4, 5, 6]);
        assert_eq!(v.get(2, 2), 10);
        assert_eq!(v.get_checked(3, 0), None);
        assert_eq!(v.get_checked(-1, 0), None);
        assert!(v.is_inside(1, 1, 1));
        assert!(!v.is_inside(2, 1, 1));
    }

    #[test]
    fn plane_capacity() {
        let mut p = Plane::<16>::new();
        assert!(p.view().is_none());
        assert!(matches!(p.resize(5, 4), Err(ImageError::TooLarge { .. })));
        let src = [7u8; 12];
        p.copy_from(&ImageView::packed(&src, 4, 3).unwrap())
            .unwrap();
        let v = p.view().unwrap();
        assert_eq!((v.width(), v.height(), v.get(3, 2)), (4, 3, 7));
    }
}
