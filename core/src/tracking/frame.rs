//! The current stereo frame as the tracker sees it: keypoints with stereo depth and cost, and a
//! cell grid that finds the keypoints near a pixel. Descriptors are not copied: they stay in the
//! extractor's feature set (same indices) and are passed to the tracker with the frame.
//!
//! Invariants: `len() ≤ F`; every keypoint lies inside `0..width × 0..height` of level 0; the grid
//! index is a permutation of `0..len()` grouped by cell (CSR layout, `cell_start` ascending), so a
//! window query visits each keypoint at most once and in ascending index order (deterministic).
//! Capacity: `F` keypoints (the preset's `MAX_FEATURES`); pushing more returns the feature back.

pub use crate::matcher::hamming;
/// A binary descriptor (256-bit rBRIEF).
pub type Desc = crate::orb::Descriptor;

/// Grid columns over the image (ORB-SLAM2 uses 64 × 48 at 640 × 480; 48 × 36 keeps cells near
/// the search window's size at QVGA and VGA and halves the index).
pub const GRID_COLS: usize = 48;
/// Grid rows over the image.
pub const GRID_ROWS: usize = 36;
const GRID_CELLS: usize = GRID_COLS * GRID_ROWS;

/// One left-image keypoint with its stereo measurement.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Feature {
    /// Level-0 pixel x.
    pub x: f32,
    /// Level-0 pixel y.
    pub y: f32,
    /// Pyramid level it was detected at.
    pub level: u8,
    /// Orientation, degrees in `[0, 360)` (for the rotation-consistency check).
    pub angle_deg: f32,
    /// Right-image x of the stereo match, or negative when there is none.
    pub u_r: f32,
    /// Depth from the stereo match, metres (0 when there is none).
    pub depth_m: f32,
    /// Costmap value at the keypoint (0 = reliable; 0 without a costmap).
    pub cost: u8,
}

impl Feature {
    /// Whether the feature has a stereo depth.
    #[inline]
    pub fn has_depth(&self) -> bool {
        self.depth_m > 0.0 && self.u_r >= 0.0
    }
}

const EMPTY: Feature = Feature {
    x: 0.0,
    y: 0.0,
    level: 0,
    angle_deg: 0.0,
    u_r: -1.0,
    depth_m: 0.0,
    cost: 0,
};

/// The features of one stereo frame (fixed capacity `F`).
pub struct Frame<const F: usize> {
    len: usize,
    width: usize,
    height: usize,
    features: [Feature; F],
    cell_start: [u16; GRID_CELLS + 1],
    cell_index: [u16; F],
}

impl<const F: usize> Default for Frame<F> {
    fn default() -> Self {
        Self::new()
    }
}

impl<const F: usize> Frame<F> {
    /// Feature capacity.
    pub const CAPACITY: usize = F;

    /// An empty frame (a `const fn`, so it can sit in a `static`).
    pub const fn new() -> Self {
        // Indices are u16: the capacity must fit.
        assert!(F <= u16::MAX as usize);
        Self {
            len: 0,
            width: 1,
            height: 1,
            features: [EMPTY; F],
            cell_start: [0; GRID_CELLS + 1],
            cell_index: [0; F],
        }
    }

    /// Empties the frame for an image of `width × height` (level 0).
    pub fn clear(&mut self, width: usize, height: usize) {
        self.len = 0;
        self.width = width.max(1);
        self.height = height.max(1);
        self.cell_start = [0; GRID_CELLS + 1];
    }

    /// Adds a feature; hands it back when the frame is full or the feature lies outside the
    /// image (or is not finite).
    pub fn push(&mut self, f: Feature) -> Result<(), Feature> {
        let inside = f.x >= 0.0
            && f.y >= 0.0
            && f.x < self.width as f32
            && f.y < self.height as f32
            && f.depth_m.is_finite()
            && f.u_r.is_finite();
        if self.len >= F || !inside {
            return Err(f);
        }
        self.features[self.len] = f;
        self.len += 1;
        Ok(())
    }

    /// Number of features.
    #[inline]
    pub fn len(&self) -> usize {
        self.len
    }
    /// Whether there are no features.
    #[inline]
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }
    /// Image width, px.
    pub fn width(&self) -> usize {
        self.width
    }
    /// Image height, px.
    pub fn height(&self) -> usize {
        self.height
    }
    /// The features.
    #[inline]
    pub fn features(&self) -> &[Feature] {
        &self.features[..self.len]
    }
    /// Mutable features (positions must stay inside the image; call [`Frame::build_grid`] after
    /// moving any).
    #[inline]
    pub fn features_mut(&mut self) -> &mut [Feature] {
        &mut self.features[..self.len]
    }
    /// Number of features with stereo depth.
    pub fn stereo_count(&self) -> usize {
        self.features().iter().filter(|f| f.has_depth()).count()
    }

    fn cell_of(&self, x: f32, y: f32) -> (usize, usize) {
        let cx = (x * GRID_COLS as f32 / self.width as f32) as usize;
        let cy = (y * GRID_ROWS as f32 / self.height as f32) as usize;
        (cx.min(GRID_COLS - 1), cy.min(GRID_ROWS - 1))
    }

    /// Builds the cell index (counting sort by cell, stable in feature order).
    pub fn build_grid(&mut self) {
        let mut counts = [0u16; GRID_CELLS + 1];
        for i in 0..self.len {
            let (cx, cy) = self.cell_of(self.features[i].x, self.features[i].y);
            counts[cy * GRID_COLS + cx + 1] += 1;
        }
        for c in 0..GRID_CELLS {
            counts[c + 1] += counts[c];
        }
        self.cell_start = counts;
        let mut fill = counts;
        for i in 0..self.len {
            let (cx, cy) = self.cell_of(self.features[i].x, self.features[i].y);
            let c = cy * GRID_COLS + cx;
            self.cell_index[fill[c] as usize] = i as u16;
            fill[c] += 1;
        }
    }

    /// Calls `visit(i)` for every feature within `radius` px (square window) of `(x, y)` whose
    /// level lies in `min_level..=max_level`, in cell order.
    pub fn for_each_near(
        &self,
        x: f32,
        y: f32,
        radius: f32,
        min_level: u8,
        max_level: u8,
        mut visit: impl FnMut(usize, &Feature),
    ) {
        if !(radius >= 0.0) || !x.is_finite() || !y.is_finite() {
            return;
        }
        let (x0, y0) = self.cell_of((x - radius).max(0.0), (y - radius).max(0.0));
        let xr = (x + radius).min(self.width as f32 - 1.0);
        let yr = (y + radius).min(self.height as f32 - 1.0);
        if xr < 0.0 || yr < 0.0 {
            return;
        }
        let (x1, y1) = self.cell_of(xr, yr);
        for cy in y0..=y1 {
            for cx in x0..=x1 {
                let c = cy * GRID_COLS + cx;
                let (s, e) = (self.cell_start[c] as usize, self.cell_start[c + 1] as usize);
                for &k in &self.cell_index[s..e] {
                    let i = k as usize;
                    let f = &self.features[i];
                    if f.level < min_level || f.level > max_level {
                        continue;
                    }
                    if crate::math::abs(f.x - x) > radius || crate::math::abs(f.y - y) > radius {
                        continue;
                    }
                    visit(i, f);
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn feat(x: f32, y: f32, level: u8) -> Feature {
        Feature {
            x,
            y,
            level,
            ..EMPTY
        }
    }

    #[test]
    fn grid_finds_exactly_the_window() {
        let mut f = Frame::<64>::new();
        f.clear(320, 240);
        for i in 0..60 {
            let x = (i * 37 % 320) as f32 + 0.5;
            let y = (i * 53 % 240) as f32 + 0.25;
            f.push(feat(x, y, (i % 3) as u8)).unwrap();
        }
        assert!(f.push(feat(400.0, 1.0, 0)).is_err());
        f.build_grid();
        for (qx, qy, r) in [(100.0, 100.0, 30.0), (0.0, 0.0, 15.0), (319.0, 239.0, 60.0)] {
            let mut got = std::vec::Vec::new();
            f.for_each_near(qx, qy, r, 1, 2, |i, _| got.push(i));
            got.sort();
            let want: std::vec::Vec<usize> = (0..f.len())
                .filter(|&i| {
                    let k = &f.features()[i];
                    (k.x - qx).abs() <= r && (k.y - qy).abs() <= r && (1..=2).contains(&k.level)
                })
                .collect();
            assert_eq!(got, want);
        }
    }

    #[test]
    fn full_frame_hands_back() {
        let mut f = Frame::<2>::new();
        f.clear(10, 10);
        f.push(feat(1.0, 1.0, 0)).unwrap();
        f.push(feat(2.0, 1.0, 0)).unwrap();
        assert!(f.push(feat(3.0, 1.0, 0)).is_err());
    }
}
