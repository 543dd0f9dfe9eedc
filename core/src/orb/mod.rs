//! ORB extraction (ORB-SLAM2 conventions, IV-SLAM's costmap-guided grid; DESIGN.md §6).
//!
//! Per pyramid level: FAST-9 with non-maximum suppression on a grid of ~[`CELL_PX`] px cells
//! (threshold [`FAST_THRESHOLD`], retried at [`FAST_MIN_THRESHOLD`] in a cell that yields
//! nothing), a geometric per-level budget, a per-cell budget and best-per-cell selection, the
//! intensity-centroid orientation ([`orientation`]) and 256-bit steered BRIEF on the 7×7 σ = 2
//! blurred level ([`brief`]).
//!
//! **Costmap guidance** (optional): with quality `q = (1 − c)/(1 + c)` a cell's budget is
//! `max(1, ceil(N_level · q̄_cell / Σ q̄))` (q̄ of the cell's mean cost) and every FAST response
//! is multiplied by `q` of the cost sampled at the corner before ranking. Without a costmap every
//! cell weighs 1 (plain grid extraction).
//!
//! **Cell budgets** ([`Config::cell_budget`], [`Config::share_scale`]): by default every cell
//! weighs 1 as above (ORB-SLAM2). [`CellBudget::Corners`], [`CellBudget::SqrtCorners`] and
//! [`CellBudget::Mass`] weigh a cell by the corners it finds at the first threshold (their
//! count, its square root, or the sum of their FAST scores; an extra counting pass over the
//! level), multiplied by the costmap weight when guided: `max(1, ceil(s · N_level · w·a / Σ w·a))`
//! with `s` = `share_scale` (1 by default; more lets textured cells select more than their equal
//! share, and the level then keeps its strongest selected). Cells retried at the low threshold
//! found nothing at the first and get the equal share `max(1, ceil(s · N_level · w / Σ w))`.
//!
//! **Response**: the FAST score (an integer) plus the circle contrast `Σ|p − c|`/4096 (< 1), so
//! equal scores are ordered by contrast rather than by position.
//!
//! **Selection within a level**: each cell's corners are ranked by (response ↓, y, x); the first
//! `n_cell` are *selected*, the next [`Config::reserve_per_selected`]`·n_cell` (default
//! [`RESERVE_PER_SELECTED`]) are kept in reserve. The
//! level keeps its budget's worth by (selected first, response ↓, y, x): the weakest selected
//! corners go when the cells' minimum of one overshoots the budget, reserve corners fill in
//! when cells run dry. A level that still falls short passes the remainder to the next level.
//! Without a costmap, the retries of empty cells at the lower threshold run only when the cells
//! that found corners select fewer than the budget (otherwise every retry corner, scoring below
//! the first threshold, would be cut): the same features, less work.
//!
//! **Invariants**: keypoints lie at least [`EDGE_THRESHOLD`] px inside their level, so the
//! orientation disc and the rotated pattern never leave the image.
//!
//! **Position**: each kept corner is refined to sub-pixel precision at its level, per axis by
//! the vertex of the parabola through its FAST score and its two neighbours' (an offset in
//! (−½, ½)), and reported at level 0 through the pixel-centre map of the pyramid,
//! `(x + 0.5)·W₀/W_l − 0.5` ([`LevelMap`]), not ORB-SLAM2's `x·s^l`, which lies up to 1.8 px off
//! at level 7. Orientation and descriptor are computed at the corner's pixel. On the Oxford
//! pairs the two together raised the matching score from 0.321 to 0.335 (BENCHMARKS.md).
//!
//! Output order: by level, then (response ↓, y, x). Integer arithmetic except the sub-pixel
//! offsets, level map, per-keypoint angle, rotation and costmap weights (`f32`, libm): the
//! result is bit-identical on every target.
//!
//! **Capacity**: [`Features<N>`] holds at most `N` features (`Config::max_features ≤ N`, checked);
//! [`OrbScratch`] holds one blurred level of the largest image and `CANDS` candidates per level;
//! candidates beyond that are dropped in processing order and counted
//! ([`Stats::candidates_dropped`]). Levels narrower than `2·EDGE_THRESHOLD + 1` px are skipped
//! and counted.

#[cfg(all(target_arch = "x86_64", target_feature = "avx2"))]
pub mod avx2;
pub mod brief;
pub mod fast;
pub mod orientation;

use crate::costmap::{quality, CostmapView};
use crate::image::ImageView;
use crate::pyramid::{LevelMap, Pyramid, MAX_LEVELS};
use crate::VECTOR_UNITS;

/// A 256-bit binary descriptor (bit `i` of the pattern in bit `i % 8` of byte `i / 8`).
pub type Descriptor = [u8; 32];

/// Keypoints stay this far inside their level, px (ORB-SLAM2's `EDGE_THRESHOLD`).
pub const EDGE_THRESHOLD: usize = 19;
/// FAST threshold tried first (ORB-SLAM2's `iniThFAST`).
pub const FAST_THRESHOLD: u8 = 20;
/// FAST threshold retried in a cell where the first yields nothing (ORB-SLAM2's `minThFAST`).
pub const FAST_MIN_THRESHOLD: u8 = 7;
/// Nominal grid cell side, px (ORB-SLAM2 uses 30; cells are stretched to tile the level).
pub const CELL_PX: usize = 30;
/// Smallest allowed nominal cell side, px.
pub const MIN_CELL_PX: usize = 8;
/// Largest allowed nominal cell side, px (bounds the per-cell buffers).
pub const MAX_CELL_PX: usize = 32;
/// Largest actual cell side: `ceil(w / floor(w / c)) ≤ 2c − 1`.
const MAX_CELL_SPAN: usize = 2 * MAX_CELL_PX - 1;
/// Per-cell score buffer: the cell plus a one-pixel ring for non-maximum suppression.
const SCORE_BUF: usize = (MAX_CELL_SPAN + 2) * (MAX_CELL_SPAN + 2);
/// Corners that survive strict 3×3 suppression in one cell: at most one per 2×2 block.
const CELL_CANDIDATES: usize = MAX_CELL_SPAN.div_ceil(2) * MAX_CELL_SPAN.div_ceil(2);
/// Reserve corners a cell keeps per selected one (to refill a level whose cells ran dry).
pub const RESERVE_PER_SELECTED: usize = 3;
/// Words of the bitset of cells whose low-threshold retry is deferred (64 cells a word); levels
/// with more cells retry at once.
const DEFER_WORDS: usize = 128;
/// Smallest level-0 side the extractor accepts, px: one pixel inside the edge border.
pub const MIN_IMAGE_SIDE: usize = 2 * EDGE_THRESHOLD + 1;

/// One ORB keypoint.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Keypoint {
    /// Column at level 0, px.
    pub x: f32,
    /// Row at level 0, px.
    pub y: f32,
    /// Pyramid level it was detected at.
    pub level: u8,
    /// Orientation, degrees in `[0, 360)`.
    pub angle_deg: f32,
    /// FAST score (+ circle contrast / 4096 as tie-break) × costmap quality (1 without one).
    pub response: f32,
}

impl Keypoint {
    /// An all-zero keypoint (storage filler).
    pub const ZERO: Self = Self {
        x: 0.0,
        y: 0.0,
        level: 0,
        angle_deg: 0.0,
        response: 0.0,
    };
}

/// A fixed-capacity set of keypoints and their descriptors (index `i` of both belong together).
#[derive(Clone)]
pub struct Features<const N: usize> {
    keypoints: [Keypoint; N],
    descriptors: [Descriptor; N],
    len: usize,
}

impl<const N: usize> Default for Features<N> {
    fn default() -> Self {
        Self::new()
    }
}

impl<const N: usize> Features<N> {
    /// Capacity.
    pub const CAPACITY: usize = N;

    /// An empty set (a `const fn`, for statics).
    pub const fn new() -> Self {
        Self {
            keypoints: [Keypoint::ZERO; N],
            descriptors: [[0; 32]; N],
            len: 0,
        }
    }
    /// Number of features.
    pub fn len(&self) -> usize {
        self.len
    }
    /// Whether there are none.
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }
    /// Removes all features.
    pub fn clear(&mut self) {
        self.len = 0;
    }
    /// The keypoints.
    pub fn keypoints(&self) -> &[Keypoint] {
        &self.keypoints[..self.len]
    }
    /// The descriptors (same order as [`Features::keypoints`]).
    pub fn descriptors(&self) -> &[Descriptor] {
        &self.descriptors[..self.len]
    }
    /// Feature `i`, if present.
    pub fn get(&self, i: usize) -> Option<(&Keypoint, &Descriptor)> {
        if i < self.len {
            Some((&self.keypoints[i], &self.descriptors[i]))
        } else {
            None
        }
    }
    /// Appends a feature; hands it back when full.
    pub fn push(&mut self, kp: Keypoint, desc: Descriptor) -> Result<(), (Keypoint, Descriptor)> {
        if self.len >= N {
            return Err((kp, desc));
        }
        self.keypoints[self.len] = kp;
        self.descriptors[self.len] = desc;
        self.len += 1;
        Ok(())
    }
    /// Feeds every feature (coordinates, level, angle, response, descriptor) to a digest.
    pub fn digest_into(&self, d: &mut crate::digest::Digest) {
        d.u32(self.len as u32);
        for (k, desc) in self.keypoints().iter().zip(self.descriptors()) {
            d.f32(k.x)
                .f32(k.y)
                .u8(k.level)
                .f32(k.angle_deg)
                .f32(k.response);
            d.bytes(desc);
        }
    }
}

/// Extraction settings.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Config {
    /// Features wanted over all levels (≤ the feature set's capacity).
    pub max_features: usize,
    /// FAST threshold tried first ([`FAST_THRESHOLD`]).
    pub fast_threshold: u8,
    /// FAST threshold retried in empty cells ([`FAST_MIN_THRESHOLD`]; 0 disables the retry).
    pub fast_min_threshold: u8,
    /// Nominal cell side, px ([`CELL_PX`], within [`MIN_CELL_PX`]..=[`MAX_CELL_PX`]).
    pub cell_px: usize,
    /// How a level's budget is shared among its cells ([`CellBudget::Equal`]).
    pub cell_budget: CellBudget,
    /// Reserve corners a cell keeps per selected one ([`RESERVE_PER_SELECTED`], at most
    /// [`MAX_RESERVE_PER_SELECTED`]; the candidate buffer must be sized for it).
    pub reserve_per_selected: usize,
    /// Multiplier of every cell's share before rounding up (1: shares sum to the budget; more
    /// lets strong cells select more, the level then keeping its strongest selected).
    pub share_scale: u8,
}

/// Most reserve corners per selected one a [`Config`] may ask for.
pub const MAX_RESERVE_PER_SELECTED: usize = 15;

/// How a level's budget is shared among its cells (each gets at least 1; costmap weights
/// multiply the cell's share).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum CellBudget {
    /// Equal shares: `max(1, ceil(N_level · w / Σ w))` (ORB-SLAM2 / IV-SLAM).
    Equal,
    /// Shares proportional to the corners the cell found at the first threshold (an extra
    /// counting pass over the level): `max(1, ceil(N_level · w·k / Σ w·k))`.
    Corners,
    /// Shares proportional to √(corners found) at the first threshold.
    SqrtCorners,
    /// Shares proportional to the sum of the cell's first-threshold FAST scores.
    Mass,
}

impl Config {
    /// ORB-SLAM2 defaults for `max_features` features.
    pub const fn new(max_features: usize) -> Self {
        Self {
            max_features,
            fast_threshold: FAST_THRESHOLD,
            fast_min_threshold: FAST_MIN_THRESHOLD,
            cell_px: CELL_PX,
            cell_budget: CellBudget::Equal,
            reserve_per_selected: RESERVE_PER_SELECTED,
            share_scale: 1,
        }
    }

    /// Checks the settings.
    pub fn validate(&self) -> Result<(), OrbError> {
        if self.max_features == 0 {
            return Err(OrbError::BadConfig("max_features must be at least 1"));
        }
        if self.fast_threshold == 0 || self.fast_threshold > 254 {
            return Err(OrbError::BadConfig("fast_threshold must be in 1..=254"));
        }
        if self.fast_min_threshold > self.fast_threshold {
            return Err(OrbError::BadConfig(
                "fast_min_threshold must not exceed fast_threshold",
            ));
        }
        if !(MIN_CELL_PX..=MAX_CELL_PX).contains(&self.cell_px) {
            return Err(OrbError::BadConfig("cell_px must be in 8..=32"));
        }
        if self.reserve_per_selected > MAX_RESERVE_PER_SELECTED {
            return Err(OrbError::BadConfig(
                "reserve_per_selected must be at most 15",
            ));
        }
        if self.share_scale == 0 {
            return Err(OrbError::BadConfig("share_scale must be at least 1"));
        }
        Ok(())
    }
}

/// Per-level counters.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct LevelStats {
    /// Features this level was to deliver (its share plus what earlier levels left).
    pub budget: u32,
    /// Grid cells.
    pub cells: u32,
    /// Cells retried at the lower FAST threshold.
    pub fallback_cells: u32,
    /// Empty cells whose retry was skipped because the level's budget was already selected.
    pub fallback_skipped: u32,
    /// Corners that survived non-maximum suppression.
    pub corners: u32,
    /// Features kept.
    pub kept: u32,
}

/// What an extraction did.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Stats {
    /// Per level.
    pub levels: [LevelStats; MAX_LEVELS],
    /// Features delivered.
    pub features: u32,
    /// Candidates dropped because the scratch candidate buffer was full.
    pub candidates_dropped: u32,
    /// Levels too small to hold a keypoint.
    pub levels_skipped: u32,
    /// Whether a costmap guided the extraction.
    pub guided: bool,
}

/// Why extraction failed (the feature set is left empty).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum OrbError {
    /// The pyramid has no levels.
    EmptyPyramid,
    /// Level 0 is smaller than [`MIN_IMAGE_SIDE`] in some direction.
    ImageTooSmall {
        /// Width, px.
        width: usize,
        /// Height, px.
        height: usize,
    },
    /// Level 0 exceeds the scratch buffers (the preset).
    TooLarge {
        /// Width, px.
        width: usize,
        /// Height, px.
        height: usize,
    },
    /// `max_features` exceeds the feature set's capacity.
    CapacityTooSmall {
        /// Features asked for.
        requested: usize,
        /// Capacity of the set.
        capacity: usize,
    },
    /// An invalid [`Config`].
    BadConfig(&'static str),
}

impl core::fmt::Display for OrbError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match *self {
            Self::EmptyPyramid => write!(f, "ORB: the pyramid has no levels"),
            Self::ImageTooSmall { width, height } => write!(
                f,
                "ORB: image {width}×{height} is smaller than the {MIN_IMAGE_SIDE} px the patch border needs"
            ),
            Self::TooLarge { width, height } => write!(
                f,
                "ORB: image {width}×{height} exceeds the extractor's buffers (preset)"
            ),
            Self::CapacityTooSmall {
                requested,
                capacity,
            } => write!(
                f,
                "ORB: {requested} features asked for, the feature set holds {capacity}"
            ),
            Self::BadConfig(why) => write!(f, "ORB config: {why}"),
        }
    }
}

impl core::error::Error for OrbError {}

/// A FAST corner waiting for selection (level coordinates).
#[derive(Clone, Copy, Debug, Default)]
struct Candidate {
    x: u16,
    y: u16,
    response: f32,
    selected: bool,
    /// The FAST score (the sub-pixel refinement's centre value; `response` may be scaled).
    score: u8,
}

/// (selected first,) response ↓, then y, x: a total order (positions are unique per level).
fn by_strength(a: &Candidate, b: &Candidate) -> core::cmp::Ordering {
    b.selected
        .cmp(&a.selected)
        .then(b.response.total_cmp(&a.response))
        .then(a.y.cmp(&b.y))
        .then(a.x.cmp(&b.x))
}

/// Working memory of the extractor: one blurred level of up to `PIXELS` px (rows up to `WIDTH`
/// px) and `CANDS` candidates per level. Owned by the caller; contents are scratch, and the
/// blurred-level buffer may be lent to another stage between extractions
/// ([`Self::region_mut`]).
pub struct OrbScratch<const PIXELS: usize, const WIDTH: usize, const CANDS: usize> {
    blurred: [u8; PIXELS],
    blur_rows: [[u16; WIDTH]; 7],
    scores: [u8; SCORE_BUF],
    cell: [Candidate; CELL_CANDIDATES],
    pool: [Candidate; CANDS],
    deferred: [u64; DEFER_WORDS],
}

impl<const PIXELS: usize, const WIDTH: usize, const CANDS: usize> Default
    for OrbScratch<PIXELS, WIDTH, CANDS>
{
    fn default() -> Self {
        Self::new()
    }
}

impl<const PIXELS: usize, const WIDTH: usize, const CANDS: usize> OrbScratch<PIXELS, WIDTH, CANDS> {
    /// Zeroed scratch (a `const fn`, for statics).
    pub const fn new() -> Self {
        const C: Candidate = Candidate {
            x: 0,
            y: 0,
            response: 0.0,
            selected: false,
            score: 0,
        };
        Self {
            blurred: [0; PIXELS],
            blur_rows: [[0; WIDTH]; 7],
            scores: [0; SCORE_BUF],
            cell: [C; CELL_CANDIDATES],
            pool: [C; CANDS],
            deferred: [0; DEFER_WORDS],
        }
    }

    /// The blurred-level buffer, all `PIXELS` bytes, lent out between extractions.
    ///
    /// Nothing in it outlives an extraction: each one writes the bytes it reads, so another
    /// stage may use the region in between and the next extraction overwrites it. A preset sizes
    /// `PIXELS` to hold the CNN activation arena too, so the costmap inference and ORB share it
    /// (see `preset`).
    pub fn region_mut(&mut self) -> &mut [u8] {
        &mut self.blurred
    }

    /// [`Self::region_mut`] as the `i8` activation arena of [`crate::cnn::Model::run_into`].
    pub fn arena_mut(&mut self) -> &mut [i8] {
        bytemuck::cast_slice_mut(&mut self.blurred)
    }
}

/// Features per level: `n0 = N (1 − 1/s) / (1 − (1/s)^L)`, each next ×1/s (rounded half away
/// from zero), the remainder to the last level (ORB-SLAM2's `mnFeaturesPerLevel`).
pub fn level_budgets(n: usize, levels: usize, scale: f32) -> [usize; MAX_LEVELS] {
    let mut out = [0usize; MAX_LEVELS];
    let levels = levels.clamp(1, MAX_LEVELS);
    let f = 1.0 / scale;
    let mut f_l = 1.0f32;
    for _ in 0..levels {
        f_l *= f;
    }
    let mut want = n as f32 * (1.0 - f) / (1.0 - f_l);
    let mut sum = 0usize;
    for slot in out.iter_mut().take(levels - 1) {
        let k = crate::math::round_to_i32(want).max(0) as usize;
        *slot = k.min(n - sum.min(n));
        sum += *slot;
        want *= f;
    }
    out[levels - 1] = n.saturating_sub(sum);
    out
}

/// The grid of one level: `cols × rows` cells of `cw × ch` px starting at `EDGE_THRESHOLD`.
#[derive(Clone, Copy, Debug)]
struct Grid {
    cols: usize,
    rows: usize,
    cw: usize,
    ch: usize,
    x_end: usize,
    y_end: usize,
}

impl Grid {
    fn new(w: usize, h: usize, cell_px: usize) -> Option<Self> {
        let (rw, rh) = (
            w.checked_sub(2 * EDGE_THRESHOLD)?,
            h.checked_sub(2 * EDGE_THRESHOLD)?,
        );
        if rw == 0 || rh == 0 {
            return None;
        }
        let cols = (rw / cell_px).max(1);
        let rows = (rh / cell_px).max(1);
        Some(Self {
            cols,
            rows,
            cw: rw.div_ceil(cols),
            ch: rh.div_ceil(rows),
            x_end: w - EDGE_THRESHOLD,
            y_end: h - EDGE_THRESHOLD,
        })
    }
    /// Pixel rectangle `[x0, x1) × [y0, y1)` of cell (`i`, `j`) at its level (may be empty).
    fn cell(&self, i: usize, j: usize) -> (usize, usize, usize, usize) {
        let x0 = (EDGE_THRESHOLD + i * self.cw).min(self.x_end);
        let y0 = (EDGE_THRESHOLD + j * self.ch).min(self.y_end);
        (
            x0,
            y0,
            (x0 + self.cw).min(self.x_end),
            (y0 + self.ch).min(self.y_end),
        )
    }
}

/// Extracts up to `cfg.max_features` ORB features from `pyramid` into `out`, guided by
/// `costmap` when given (costmap cells in level-0 pixels).
///
/// Errors leave `out` empty. A textureless image gives `Ok` with zero features.
pub fn extract_into<
    const B: usize,
    const P: usize,
    const W: usize,
    const C: usize,
    const N: usize,
>(
    pyramid: &Pyramid<B>,
    costmap: Option<&CostmapView<'_>>,
    cfg: &Config,
    scratch: &mut OrbScratch<P, W, C>,
    out: &mut Features<N>,
) -> Result<Stats, OrbError> {
    out.clear();
    cfg.validate()?;
    if cfg.max_features > N {
        return Err(OrbError::CapacityTooSmall {
            requested: cfg.max_features,
            capacity: N,
        });
    }
    let levels = pyramid.levels();
    let l0 = pyramid.level(0).ok_or(OrbError::EmptyPyramid)?;
    let (w0, h0) = (l0.width(), l0.height());
    if w0 < MIN_IMAGE_SIDE || h0 < MIN_IMAGE_SIDE {
        return Err(OrbError::ImageTooSmall {
            width: w0,
            height: h0,
        });
    }
    if w0 > W || w0.saturating_mul(h0) > P || h0 > usize::from(u16::MAX) {
        return Err(OrbError::TooLarge {
            width: w0,
            height: h0,
        });
    }
    let scales = *pyramid.scales();
    let mut scale_f = 1.2f32;
    if levels > 1 {
        scale_f = scales.scale(1);
    }
    let budgets = level_budgets(cfg.max_features, levels, scale_f);
    let mut stats = Stats {
        guided: costmap.is_some(),
        ..Stats::default()
    };
    let mut carry = 0usize;
    for (l, &share) in budgets.iter().enumerate().take(levels) {
        let Some(img) = pyramid.level(l) else { break };
        let budget = share + carry;
        stats.levels[l].budget = budget as u32;
        let Some(grid) = Grid::new(img.width(), img.height(), cfg.cell_px) else {
            stats.levels_skipped += 1;
            carry = budget;
            continue;
        };
        let map = pyramid.level_map(l);
        let n = detect_level(
            &img,
            &grid,
            map,
            costmap,
            cfg,
            budget,
            scratch,
            &mut stats.levels[l],
            &mut stats.candidates_dropped,
        );
        carry = budget - n;
        stats.levels[l].kept = n as u32;
        // Blur the level; orientation on the level itself, descriptor on the blurred one.
        let (lw, lh) = (img.width(), img.height());
        let blurred_ok = brief::blur_7x7(
            &img,
            &mut scratch.blurred[..lw * lh],
            scratch.blur_rows.as_flattened_mut(),
        );
        if !blurred_ok {
            continue;
        }
        for c in scratch.pool[..n].iter() {
            let (x, y) = (usize::from(c.x), usize::from(c.y));
            let angle = orientation::ic_angle_deg(&img, x, y);
            let desc = brief::describe_steered(&scratch.blurred[..lw * lh], lw, x, y, angle);
            let (dx, dy) = subpixel_offset(&img, x, y, c.score);
            let (bx, by) = map.to_base(f32::from(c.x) + dx, f32::from(c.y) + dy);
            let kp = Keypoint {
                x: bx,
                y: by,
                level: l as u8,
                angle_deg: angle,
                response: c.response,
            };
            if out.push(kp, desc).is_err() {
                break;
            }
        }
    }
    stats.features = out.len() as u32;
    Ok(stats)
}

/// Sub-pixel offset of the corner at (`x`, `y`) of `img` whose FAST score is `score`, per axis
/// the vertex of the parabola through the scores of the corner and its two neighbours on that
/// axis. The corner survived non-maximum suppression, so it scores strictly more than both and
/// each offset lies in (−½, ½). Integer scores and one `f32` division per axis: the same bits
/// on every target. The caller keeps the corner at least [`EDGE_THRESHOLD`] px inside `img`.
fn subpixel_offset(img: &ImageView<'_>, x: usize, y: usize, score: u8) -> (f32, f32) {
    let b = i32::from(score);
    let [l, r, u, d] = fast::cross_scores(img, x, y);
    let vertex = |a: u8, c: u8| -> f32 {
        let (a, c) = (i32::from(a), i32::from(c));
        let den = a - 2 * b + c;
        if den >= 0 {
            return 0.0;
        }
        (0.5 * (a - c) as f32 / den as f32).clamp(-0.5, 0.5)
    };
    (vertex(l, r), vertex(u, d))
}

/// Detects and selects the corners of one level; leaves the kept ones in `scratch.pool[..n]`
/// ordered by (response ↓, y, x) and returns `n ≤ budget`.
#[allow(clippy::too_many_arguments)]
fn detect_level<const P: usize, const W: usize, const C: usize>(
    img: &ImageView<'_>,
    grid: &Grid,
    map: LevelMap,
    costmap: Option<&CostmapView<'_>>,
    cfg: &Config,
    budget: usize,
    scratch: &mut OrbScratch<P, W, C>,
    ls: &mut LevelStats,
    dropped: &mut u32,
) -> usize {
    let ncells = grid.cols * grid.rows;
    ls.cells = ncells as u32;
    if budget == 0 {
        return 0;
    }
    // Cell weights: q of the mean cost over the cell's level-0 rectangle (pixel edges map by
    // the ratio of the level sizes).
    let (rx, ry) = map.ratios();
    let weight = |i: usize, j: usize| -> f32 {
        match costmap {
            None => 1.0,
            Some(cm) => {
                let (x0, y0, x1, y1) = grid.cell(i, j);
                let to0 =
                    |v: usize, r: f32| crate::math::round_to_i32(v as f32 * r).max(0) as usize;
                quality(cm.mean_in_rect(to0(x0, rx), to0(y0, ry), to0(x1, rx), to0(y1, ry)))
            }
        }
    };
    // A cell's amount under `cfg.cell_budget` from its first-threshold corners in
    // `scratch.cell[..found]` (before costmap weighting).
    let amount = |cell: &[Candidate], found: usize| -> f32 {
        match cfg.cell_budget {
            CellBudget::Equal => 1.0,
            CellBudget::Corners => found as f32,
            CellBudget::SqrtCorners => crate::math::sqrt(found as f32),
            CellBudget::Mass => cell[..found]
                .iter()
                .map(|c| crate::math::floor(c.response))
                .sum(),
        }
    };
    let mut wsum_equal = 0f32;
    for j in 0..grid.rows {
        for i in 0..grid.cols {
            wsum_equal += weight(i, j);
        }
    }
    let mut wsum = 0f32;
    if cfg.cell_budget == CellBudget::Equal {
        wsum = wsum_equal;
    } else {
        // Counting pass: the first-threshold corners of every cell.
        first_threshold_cells(
            img,
            grid,
            cfg.fast_threshold,
            scratch,
            |i, j, _, found, s| {
                wsum += weight(i, j) * amount(&s.cell, found);
            },
        );
    }
    // A cell's budget; cells retried at the low threshold (nothing found at the first, so no
    // amount) get the equal share.
    let n_cell_of = |i: usize, j: usize, a: f32, retried: bool| -> usize {
        let (a, sum) = if retried {
            (1.0, wsum_equal)
        } else {
            (a, wsum)
        };
        if sum > 0.0 {
            let share = budget as f32 * f32::from(cfg.share_scale) * weight(i, j) * a / sum;
            (crate::math::ceil(share) as usize).max(1)
        } else {
            1
        }
    };
    // Without a costmap, the low-threshold retry of empty cells is deferred: when the cells
    // that found corners at the first threshold already select `budget` of them, every retry
    // corner (score < fast_threshold) would rank below all of those and be cut, so the retries
    // are skipped. The kept set is the same either way (the final order is total).
    let defer = costmap.is_none() && cfg.fast_min_threshold > 0 && ncells <= 64 * DEFER_WORDS;
    scratch.deferred = [0; DEFER_WORDS];
    let mut pooled = 0usize;
    let mut selected = 0usize;
    first_threshold_cells(
        img,
        grid,
        cfg.fast_threshold,
        scratch,
        |i, j, rect, found, s| {
            let mut found = found;
            let a = amount(&s.cell, found);
            let retried = found == 0 && cfg.fast_min_threshold > 0;
            if retried {
                if defer {
                    let k = j * grid.cols + i;
                    s.deferred[k / 64] |= 1 << (k % 64);
                    return;
                }
                ls.fallback_cells += 1;
                found = detect_cell(img, rect, cfg.fast_min_threshold, s);
            }
            let n_cell = n_cell_of(i, j, a, retried);
            selected += pool_cell(
                img,
                found,
                n_cell,
                cfg.reserve_per_selected,
                map,
                costmap,
                s,
                ls,
                &mut pooled,
                dropped,
            );
        },
    );
    if defer && selected < budget {
        // Run by run of adjacent retried cells in a row of cells: one band over each run's
        // columns (each pixel's score is its own, so the corners are the ones `detect_cell`
        // finds, with fewer and longer rows; on graf at level 0, 75 of 280 cells).
        let deferred = scratch.deferred;
        let is_deferred = |k: usize| deferred[k / 64] & (1 << (k % 64)) != 0;
        let t = cfg.fast_min_threshold;
        for j in 0..grid.rows {
            let mut i = 0;
            while i < grid.cols {
                if !is_deferred(j * grid.cols + i) {
                    i += 1;
                    continue;
                }
                let first = i;
                while i < grid.cols && is_deferred(j * grid.cols + i) {
                    i += 1;
                }
                let (fx0, by0, _, by1) = grid.cell(first, j);
                let (_, _, lx1, _) = grid.cell(i - 1, j);
                let band = by1 > by0 && fill_band(img, (fx0 - 1, lx1 + 1), by0, by1, t, scratch);
                for ci in first..i {
                    ls.fallback_cells += 1;
                    let rect = grid.cell(ci, j);
                    let found = if band {
                        detect_cell_in_band(img, rect, by0 - 1, scratch)
                    } else {
                        detect_cell(img, rect, t, scratch)
                    };
                    let n_cell = n_cell_of(ci, j, 1.0, true);
                    pool_cell(
                        img,
                        found,
                        n_cell,
                        cfg.reserve_per_selected,
                        map,
                        costmap,
                        scratch,
                        ls,
                        &mut pooled,
                        dropped,
                    );
                }
            }
        }
    } else if defer {
        ls.fallback_skipped = scratch.deferred.iter().map(|w| w.count_ones()).sum();
    }
    let pool = &mut scratch.pool[..pooled];
    let n = budget.min(pooled);
    // Only which candidates make the top `n` matters here (they are re-sorted below without
    // their selection flags); `by_strength` is a total order, so partitioning picks exactly
    // the set a full sort would.
    if n > 0 && n < pooled {
        pool.select_nth_unstable_by(n - 1, by_strength);
    }
    let kept = &mut pool[..n];
    for c in kept.iter_mut() {
        c.selected = false;
    }
    kept.sort_unstable_by(by_strength);
    n
}

/// FAST at threshold `t` with suppression in every non-empty cell of `grid`, row of cells by
/// row of cells: scores for the whole row at once (long rows for the vector kernel, each ring
/// pixel scored once; per-cell scoring if the band won't fit). `f(i, j, rect, found, scratch)`
/// sees each cell's corners in `scratch.cell[..found]`.
fn first_threshold_cells<const P: usize, const W: usize, const C: usize>(
    img: &ImageView<'_>,
    grid: &Grid,
    t: u8,
    scratch: &mut OrbScratch<P, W, C>,
    mut f: impl FnMut(usize, usize, (usize, usize, usize, usize), usize, &mut OrbScratch<P, W, C>),
) {
    for j in 0..grid.rows {
        let (_, by0, _, by1) = grid.cell(0, j);
        let span = (EDGE_THRESHOLD - 1, grid.x_end + 1);
        let band = by1 > by0 && fill_band(img, span, by0, by1, t, scratch);
        for i in 0..grid.cols {
            let rect = grid.cell(i, j);
            let (x0, y0, x1, y1) = rect;
            if x1 <= x0 || y1 <= y0 {
                continue;
            }
            let found = if band {
                detect_cell_in_band(img, rect, by0 - 1, scratch)
            } else {
                detect_cell(img, rect, t, scratch)
            };
            f(i, j, rect, found, scratch);
        }
    }
}

/// Ranks the `found` corners in `scratch.cell` (FAST score + circle contrast / 4096, × costmap
/// quality) and moves the best `n_cell` (selected) and up to `RESERVE_PER_SELECTED · n_cell`
/// more (reserve) into the pool. Returns how many were selected.
#[allow(clippy::too_many_arguments)]
fn pool_cell<const P: usize, const W: usize, const C: usize>(
    img: &ImageView<'_>,
    found: usize,
    n_cell: usize,
    reserve: usize,
    map: LevelMap,
    costmap: Option<&CostmapView<'_>>,
    scratch: &mut OrbScratch<P, W, C>,
    ls: &mut LevelStats,
    pooled: &mut usize,
    dropped: &mut u32,
) -> usize {
    if found == 0 {
        return 0;
    }
    ls.corners += found as u32;
    let keep = found.min(n_cell.saturating_mul(1 + reserve));
    let mut cell = &mut scratch.cell[..found];
    if let Some(cm) = costmap {
        for c in cell.iter_mut() {
            with_contrast(img, c);
            let (x0, y0) = map.to_base(f32::from(c.x), f32::from(c.y));
            let q = quality(cm.sample(x0, y0));
            c.response *= q;
        }
    } else if VECTOR_UNITS && keep > 0 && keep < found {
        // The contrast is a fraction below 1, so only the corners whose score reaches the
        // `keep`-th best score can be kept: move those to the front and give only them their
        // contrast (most NMS survivors of a textured KITTI cell are cut here). Not on Cortex-M:
        // at Qvga budgets few cells hold more corners than they keep, and the extra selection
        // cost more instructions than it saved there.
        cell.select_nth_unstable_by(keep - 1, |a, b| b.response.total_cmp(&a.response));
        let boundary = cell[keep - 1].response;
        let mut m = 0;
        for i in 0..found {
            if cell[i].response >= boundary {
                cell.swap(m, i);
                with_contrast(img, &mut cell[m]);
                m += 1;
            }
        }
        cell = &mut cell[..m];
    } else {
        for c in cell.iter_mut() {
            with_contrast(img, c);
        }
    }
    let found = cell.len();
    // The best `keep` in order: partition first (`by_strength` is a total order, so the prefix
    // equals a full sort's), then sort the prefix only.
    if keep > 0 && keep < found {
        cell.select_nth_unstable_by(keep - 1, by_strength);
    }
    cell[..keep].sort_unstable_by(by_strength);
    for (k, c) in cell[..keep].iter().enumerate() {
        if *pooled < C {
            scratch.pool[*pooled] = Candidate {
                selected: k < n_cell,
                ..*c
            };
            *pooled += 1;
        } else {
            *dropped += 1;
        }
    }
    keep.min(n_cell)
}

/// FAST at threshold `t` with suppression in one cell; the corners land in `scratch.cell[..n]`
/// (responses = the FAST score, contrast not yet added) and `n` is returned.
fn detect_cell<const P: usize, const W: usize, const C: usize>(
    img: &ImageView<'_>,
    (x0, y0, x1, y1): (usize, usize, usize, usize),
    t: u8,
    scratch: &mut OrbScratch<P, W, C>,
) -> usize {
    // Scores over the cell plus a one-pixel ring (inside the image: x0 ≥ EDGE_THRESHOLD > 4).
    let (sx0, sy0) = (x0 - 1, y0 - 1);
    let (sw, sh) = (x1 - x0 + 2, y1 - y0 + 2);
    if sw * sh > SCORE_BUF || t == 0 {
        return 0;
    }
    for r in 0..sh {
        fast::score_row(
            img,
            sy0 + r,
            sx0,
            sx0 + sw,
            t,
            &mut scratch.scores[r * sw..(r + 1) * sw],
        );
    }
    let sc = &scratch.scores[..sw * sh];
    let mut n = 0usize;
    for yy in 1..sh - 1 {
        let rows = [
            &sc[(yy - 1) * sw..yy * sw],
            &sc[yy * sw..(yy + 1) * sw],
            &sc[(yy + 1) * sw..(yy + 2) * sw],
        ];
        nms_row(rows, 1..sw - 1, sx0, sy0 + yy, &mut scratch.cell, &mut n);
    }
    n
}

/// Scores at threshold `t` of level rows `y0 − 1..=y1` (a row of cells and its ring) over the
/// columns `bx0..bx1` (for all cells and their ring, `EDGE_THRESHOLD − 1..=x_end`) into the
/// band: `scratch.blurred`, free until the level is blurred, with the level's stride (band row
/// `r` holds level row `y0 − 1 + r`, indexed by level column; at most `height − 36` rows, so it
/// always fits). `false` if it does not.
fn fill_band<const P: usize, const W: usize, const C: usize>(
    img: &ImageView<'_>,
    (bx0, bx1): (usize, usize),
    y0: usize,
    y1: usize,
    t: u8,
    scratch: &mut OrbScratch<P, W, C>,
) -> bool {
    let w = img.width();
    let rows = y1 - y0 + 2;
    if rows.saturating_mul(w) > P || bx1 > w || bx0 < fast::FAST_RADIUS || t == 0 {
        return false;
    }
    for (r, row) in scratch.blurred[..rows * w].chunks_exact_mut(w).enumerate() {
        fast::score_row(img, y0 - 1 + r, bx0, bx1, t, &mut row[bx0..bx1]);
    }
    true
}

/// [`detect_cell`] at the band's threshold, reading the scores [`fill_band`] left (band row 0 is
/// level row `band_y0`).
fn detect_cell_in_band<const P: usize, const W: usize, const C: usize>(
    img: &ImageView<'_>,
    (x0, y0, x1, y1): (usize, usize, usize, usize),
    band_y0: usize,
    scratch: &mut OrbScratch<P, W, C>,
) -> usize {
    let mut n = 0usize;
    let w = img.width();
    let OrbScratch { blurred, cell, .. } = scratch;
    for y in y0..y1 {
        let r = y - band_y0;
        let (Some(up), Some(mid), Some(dn)) = (
            blurred.get((r - 1) * w..r * w),
            blurred.get(r * w..(r + 1) * w),
            blurred.get((r + 1) * w..(r + 2) * w),
        ) else {
            break;
        };
        nms_row([up, mid, dn], x0..x1, 0, y, cell, &mut n);
    }
    n
}

/// Strict 3×3 non-maximum suppression of one row: `rows` are the scores above, at and below
/// it; index `i` in `cols` is level column `i + x_off` of level row `y`. Survivors are appended
/// to `cell[*n..]` (responses = the score; [`pool_cell`] adds the contrast), in column order.
#[inline(always)]
fn nms_row(
    [up, mid, dn]: [&[u8]; 3],
    cols: core::ops::Range<usize>,
    x_off: usize,
    y: usize,
    cell: &mut [Candidate; CELL_CANDIDATES],
    n: &mut usize,
) {
    let (lo, hi) = (cols.start, cols.end);
    if lo == 0 || hi + 1 > mid.len().min(up.len()).min(dn.len()) {
        return;
    }
    // Lane-wise suppression over blocks of NMS_BLOCK columns where there are vector units
    // (vectorises; a zero score never exceeds its neighbours). A block may read past `hi` (band
    // rows span the level; only lanes before `hi` count); where the rows end first, and on
    // targets without vector units, the same test runs column by column.
    let mut xx = lo;
    while VECTOR_UNITS && xx < hi && xx + NMS_BLOCK < mid.len().min(up.len()).min(dn.len()) {
        let m = |s: &[u8], o: usize| -> [u8; NMS_BLOCK] {
            s.get(o..)
                .and_then(|s| s.first_chunk::<NMS_BLOCK>())
                .copied()
                .unwrap_or([0; NMS_BLOCK])
        };
        let c = m(mid, xx);
        // Most blocks hold no corner at all (zero scores never survive): skip them.
        if u64::from_ne_bytes(fold_or(&c)) == 0 {
            xx += NMS_BLOCK;
            continue;
        }
        let (l, r) = (m(mid, xx - 1), m(mid, xx + 1));
        let (ul, u, ur) = (m(up, xx - 1), m(up, xx), m(up, xx + 1));
        let (dl, d, dr) = (m(dn, xx - 1), m(dn, xx), m(dn, xx + 1));
        let lanes = NMS_BLOCK.min(hi - xx);
        // Local maxima lane-wise (0/1 bytes), then visited lowest first through the nonzero
        // bytes of four u64 words (no lane-by-lane branch).
        let mut keep = [0u8; NMS_BLOCK];
        for i in 0..NMS_BLOCK {
            let v = c[i];
            keep[i] = u8::from(
                (v > l[i])
                    & (v > r[i])
                    & (v > ul[i])
                    & (v > u[i])
                    & (v > ur[i])
                    & (v > dl[i])
                    & (v > d[i])
                    & (v > dr[i]),
            );
        }
        for_each_set_lane(&keep, lanes, |i| {
            if let Some(&v) = c.get(i) {
                nms_push(xx + i, x_off, y, v, cell, n);
            }
        });
        xx += NMS_BLOCK;
    }
    for xx in xx..hi {
        let v = mid[xx];
        if v == 0 {
            continue;
        }
        if v > mid[xx - 1]
            && v > mid[xx + 1]
            && v > up[xx - 1]
            && v > up[xx]
            && v > up[xx + 1]
            && v > dn[xx - 1]
            && v > dn[xx]
            && v > dn[xx + 1]
        {
            nms_push(xx, x_off, y, v, cell, n);
        }
    }
}

/// Calls `f(i)` for every `i < lanes` with `flags[i] != 0`, in increasing order.
#[inline(always)]
pub(crate) fn for_each_set_lane(flags: &[u8; 32], lanes: usize, mut f: impl FnMut(usize)) {
    for (w, word) in flags.chunks_exact(8).enumerate() {
        let mut bits = u64::from_le_bytes([
            word[0], word[1], word[2], word[3], word[4], word[5], word[6], word[7],
        ]);
        while bits != 0 {
            let i = w * 8 + (bits.trailing_zeros() / 8) as usize;
            bits &= !(0xFFu64 << ((bits.trailing_zeros() / 8) * 8));
            if i < lanes {
                f(i);
            }
        }
    }
}

/// The four u64 words of a block OR-ed into one (nonzero iff any byte is).
#[inline(always)]
fn fold_or(b: &[u8; NMS_BLOCK]) -> [u8; 8] {
    core::array::from_fn(|i| b[i] | b[i + 8] | b[i + 16] | b[i + 24])
}

/// Columns per block of the lane-wise suppression in [`nms_row`].
const NMS_BLOCK: usize = 32; // bits of the u32 lane mask

/// Appends the local maximum of score `v` at column `xx + x_off` of row `y` (if there is room).
#[inline(always)]
fn nms_push(
    xx: usize,
    x_off: usize,
    y: usize,
    v: u8,
    cell: &mut [Candidate; CELL_CANDIDATES],
    n: &mut usize,
) {
    if *n >= CELL_CANDIDATES {
        return;
    }
    let x = x_off + xx;
    // The FAST score alone; [`pool_cell`] adds the circle-contrast tie-break where it can
    // matter ([`with_contrast`]).
    cell[*n] = Candidate {
        x: x as u16,
        y: y as u16,
        response: f32::from(v),
        selected: false,
        score: v,
    };
    *n += 1;
}

/// The response of a corner whose `response` holds its FAST score: the score plus its circle
/// contrast / 4096 (< 1, so it only orders equal scores).
#[inline]
fn with_contrast(img: &ImageView<'_>, c: &mut Candidate) {
    let contrast = fast::circle_contrast(img, usize::from(c.x), usize::from(c.y));
    c.response += contrast as f32 * (1.0 / 4096.0);
}

#[cfg(test)]
mod tests;
