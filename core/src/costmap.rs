//! The costmap: the introspection function's output, a coarse grid of per-region costs.
//!
//! Cost `c ∈ [0, 1]` is stored as a `u8` (`c = v / 255`): 0 = reliable, 255 = unreliable. A cell
//! covers `cell_px × cell_px` pixels of the level-0 image (8 for the shipped networks, whose output
//! stride is 8); the grid may overhang the image at the right and bottom edges.
//!
//! Producers: the int8 CNN runtime (or a file, on the host). Consumers: the ORB extractor
//! (per-cell budgets and response weighting) and bundle adjustment (per-observation Huber
//! thresholds), both through [`quality`]: `q = (1 − c)/(1 + c)` ∈ [0, 1].

/// Why a costmap view could not be made.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum CostmapError {
    /// Zero-sized grid or zero cell size.
    Empty,
    /// Fewer bytes than `width × height`.
    BufferTooSmall,
}

impl core::fmt::Display for CostmapError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.write_str(match self {
            Self::Empty => "costmap grid or cell size is zero",
            Self::BufferTooSmall => "costmap buffer smaller than its grid",
        })
    }
}

impl core::error::Error for CostmapError {}

/// `q = (1 − c)/(1 + c)` for a cost byte `v` (`c = v/255`): 1 for reliable, 0 for unreliable.
#[inline]
pub fn quality(v: u8) -> f32 {
    let c = f32::from(v) * (1.0 / 255.0);
    (1.0 - c) / (1.0 + c)
}

/// A borrowed costmap grid (row-major, one byte per cell).
#[derive(Clone, Copy, Debug)]
pub struct CostmapView<'a> {
    data: &'a [u8],
    width: usize,
    height: usize,
    cell_px: usize,
}

impl<'a> CostmapView<'a> {
    /// A view over `width × height` cells of `cell_px` pixels each.
    pub fn new(
        data: &'a [u8],
        width: usize,
        height: usize,
        cell_px: usize,
    ) -> Result<Self, CostmapError> {
        if width == 0 || height == 0 || cell_px == 0 {
            return Err(CostmapError::Empty);
        }
        match width.checked_mul(height) {
            Some(n) if n <= data.len() => Ok(Self {
                data: &data[..n],
                width,
                height,
                cell_px,
            }),
            _ => Err(CostmapError::BufferTooSmall),
        }
    }

    /// Grid width, cells.
    pub fn width(&self) -> usize {
        self.width
    }
    /// Grid height, cells.
    pub fn height(&self) -> usize {
        self.height
    }
    /// Pixels per cell side (level 0).
    pub fn cell_px(&self) -> usize {
        self.cell_px
    }
    /// The cells, row-major.
    pub fn cells(&self) -> &'a [u8] {
        self.data
    }

    /// Cell (`cx`, `cy`), clamped into the grid.
    #[inline]
    pub fn cell(&self, cx: usize, cy: usize) -> u8 {
        self.data[cy.min(self.height - 1) * self.width + cx.min(self.width - 1)]
    }

    /// Cost at level-0 pixel (`x`, `y`), bilinear between cell centres, clamped at the edges.
    /// Cell `i` has its centre at pixel `(i + 0.5)·cell_px − 0.5`. Rounds half up.
    pub fn sample(&self, x: f32, y: f32) -> u8 {
        let s = self.cell_px as f32;
        let gx = crate::math::clamp((x + 0.5) / s - 0.5, 0.0, (self.width - 1) as f32);
        let gy = crate::math::clamp((y + 0.5) / s - 0.5, 0.0, (self.height - 1) as f32);
        let (x0, y0) = (gx as usize, gy as usize);
        let (fx, fy) = (gx - x0 as f32, gy - y0 as f32);
        let v = |cx: usize, cy: usize| f32::from(self.cell(cx, cy));
        let top = v(x0, y0) * (1.0 - fx) + v(x0 + 1, y0) * fx;
        let bot = v(x0, y0 + 1) * (1.0 - fx) + v(x0 + 1, y0 + 1) * fx;
        let r = top * (1.0 - fy) + bot * fy + 0.5;
        r as u8
    }

    /// Mean cost over the level-0 pixel rectangle `[x0, x1) × [y0, y1)`, by cells touched
    /// (rounded half up); 0 for an empty rectangle.
    pub fn mean_in_rect(&self, x0: usize, y0: usize, x1: usize, y1: usize) -> u8 {
        if x1 <= x0 || y1 <= y0 {
            return 0;
        }
        let (cx0, cy0) = (x0 / self.cell_px, y0 / self.cell_px);
        let (cx1, cy1) = ((x1 - 1) / self.cell_px, (y1 - 1) / self.cell_px);
        let (mut sum, mut n) = (0u32, 0u32);
        for cy in cy0..=cy1.min(self.height - 1) {
            for cx in cx0..=cx1.min(self.width - 1) {
                sum += u32::from(self.data[cy * self.width + cx]);
                n += 1;
            }
        }
        (sum + n / 2).checked_div(n).unwrap_or(0) as u8
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn quality_endpoints() {
        assert_eq!(quality(0), 1.0);
        assert_eq!(quality(255), 0.0);
        assert!((quality(128) - (1.0 - 128.0 / 255.0) / (1.0 + 128.0 / 255.0)).abs() < 1e-6);
    }

    #[test]
    fn sampling_and_means() {
        let g = [0u8, 100, 200, 50];
        let c = CostmapView::new(&g, 2, 2, 8).unwrap();
        assert_eq!(c.sample(3.5, 3.5), 0); // centre of cell (0,0)
        assert_eq!(c.sample(11.5, 3.5), 100); // centre of cell (1,0)
        assert_eq!(c.sample(7.5, 3.5), 50); // halfway
        assert_eq!(c.sample(-100.0, 1000.0), 200); // clamped
        assert_eq!(c.mean_in_rect(0, 0, 16, 16), 88);
        assert_eq!(c.mean_in_rect(0, 0, 8, 8), 0);
        assert_eq!(c.mean_in_rect(5, 5, 5, 9), 0);
        assert!(CostmapView::new(&g, 3, 2, 8).is_err());
        assert!(CostmapView::new(&g, 2, 2, 0).is_err());
    }
}
