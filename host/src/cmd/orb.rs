//! `ivslam orb`: ORB features of one image (the core's extractor), timed.

use anyhow::{Context, Result};
use ivslam_core::orb::{CellBudget, Config};
use std::path::PathBuf;
use std::time::Instant;

use crate::frontend::say;

use crate::frontend::{self, Costmap, Extractor, MAX_FEATURES};

/// Arguments of `ivslam orb`.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// The image (PNG, PGM, PPM, JPEG; colour is converted to grey).
    pub image: PathBuf,
    /// Features to extract over all 8 pyramid levels (ORB-SLAM2 budgets per level).
    #[arg(long, default_value_t = 1000)]
    pub nfeatures: usize,
    /// FAST threshold tried first in every grid cell.
    #[arg(long, default_value_t = ivslam_core::orb::FAST_THRESHOLD)]
    pub fast_threshold: u8,
    /// FAST threshold retried in cells where the first finds nothing (0: no retry).
    #[arg(long, default_value_t = ivslam_core::orb::FAST_MIN_THRESHOLD)]
    pub fast_min_threshold: u8,
    /// Nominal grid cell side, px (8..=32).
    #[arg(long, default_value_t = ivslam_core::orb::CELL_PX)]
    pub cell_px: usize,
    /// How a level's budget is shared among its cells: equal, corners (∝ corners found),
    /// sqrt-corners (∝ √corners) or mass (∝ sum of FAST scores); each cell gets at least 1.
    /// For matching across views, `--cell-budget mass --share-scale 2` or `--cell-px 8` score
    /// above OpenCV's ORB on the Oxford pairs (BENCHMARKS.md); tracking uses the default.
    #[arg(long, value_enum, default_value_t = CellBudgetArg::Equal)]
    pub cell_budget: CellBudgetArg,
    /// Reserve corners a cell keeps per selected one (refill levels whose cells ran dry).
    #[arg(long, default_value_t = ivslam_core::orb::RESERVE_PER_SELECTED)]
    pub reserve: usize,
    /// Multiplier of every cell's share before rounding up (1: shares sum to the budget).
    #[arg(long, default_value_t = 1)]
    pub share_scale: u8,
    /// Run the extraction (pyramid + features) this many times and print the median time.
    #[arg(long, default_value_t = 1)]
    pub repeat: usize,
    /// Costmap: a grey image of per-cell costs (0 reliable … 255 unreliable) whose grid tiles
    /// the image with square cells; guides the per-cell budgets and the responses.
    #[arg(long)]
    pub costmap: Option<PathBuf>,
    /// Write the features as CSV: x,y,level,angle_deg,response,descriptor (64 hex digits).
    /// x, y are level-0 pixels (pixel centres at integers), refined to sub-pixel precision.
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Write a PNG of the image with the keypoints drawn (colour = level).
    #[arg(long)]
    pub draw: Option<PathBuf>,
}

/// `--cell-budget` values (see [`CellBudget`]).
#[derive(clap::ValueEnum, Clone, Copy, Debug, PartialEq, Eq)]
pub enum CellBudgetArg {
    /// Equal shares (ORB-SLAM2 / IV-SLAM).
    Equal,
    /// Proportional to the corners a cell found.
    Corners,
    /// Proportional to √(corners found).
    SqrtCorners,
    /// Proportional to the sum of the cell's FAST scores.
    Mass,
}

/// Runs `ivslam orb`.
pub fn run(a: &Args) -> Result<()> {
    let img = frontend::load_gray(&a.image)?;
    if a.nfeatures == 0 || a.nfeatures > MAX_FEATURES {
        anyhow::bail!("--nfeatures must be in 1..={MAX_FEATURES}");
    }
    let cfg = Config {
        max_features: a.nfeatures,
        fast_threshold: a.fast_threshold,
        fast_min_threshold: a.fast_min_threshold,
        cell_px: a.cell_px,
        cell_budget: match a.cell_budget {
            CellBudgetArg::Equal => CellBudget::Equal,
            CellBudgetArg::Corners => CellBudget::Corners,
            CellBudgetArg::SqrtCorners => CellBudget::SqrtCorners,
            CellBudgetArg::Mass => CellBudget::Mass,
        },
        reserve_per_selected: a.reserve,
        share_scale: a.share_scale,
    };
    let cm = match &a.costmap {
        Some(p) => Some(Costmap::load(p, img.width, img.height)?),
        None => None,
    };
    let cmv = cm.as_ref().map(|c| c.view()).transpose()?;
    let mut ex = Extractor::boxed();
    let mut times = Vec::with_capacity(a.repeat.max(1));
    let mut stats = None;
    for _ in 0..a.repeat.max(1) {
        let t0 = Instant::now();
        let s = ex
            .run(&img, cmv.as_ref(), &cfg)
            .with_context(|| format!("extracting ORB features from {}", a.image.display()))?;
        times.push(t0.elapsed().as_secs_f64() * 1e3);
        stats = Some(s);
    }
    let n = times.len();
    let med = frontend::median_ms(&mut times);
    let s = stats.unwrap_or_default();
    say!(
        "{}: {}×{}, {} features ({} levels skipped, {} candidates dropped{})",
        a.image.display(),
        img.width,
        img.height,
        s.features,
        s.levels_skipped,
        s.candidates_dropped,
        if s.guided { ", costmap-guided" } else { "" }
    );
    for (l, ls) in s.levels.iter().enumerate().filter(|(_, ls)| ls.cells > 0) {
        say!(
            "  level {l}: budget {:>5}  kept {:>5}  corners {:>6}  cells {:>4} ({} retried at the low threshold, {} retries skipped)",
            ls.budget, ls.kept, ls.corners, ls.cells, ls.fallback_cells, ls.fallback_skipped
        );
    }
    say!("median extraction time: {med:.3} ms over {n} runs (pyramid + features, one thread)");
    if let Some(p) = &a.out {
        std::fs::write(p, frontend::keypoints_csv(&ex.features))
            .with_context(|| format!("cannot write {}", p.display()))?;
    }
    if let Some(p) = &a.draw {
        frontend::draw_keypoints(&img, ex.features.keypoints())
            .save(p)
            .with_context(|| format!("cannot write {}", p.display()))?;
    }
    Ok(())
}
