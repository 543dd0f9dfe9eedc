//! `ivslam costmap`: the core's int8 inference on one image, as a CSV grid and an overlay PNG.

use crate::model;
use anyhow::{Context, Result};
use ivslam_core::cnn::Config;
use ivslam_core::costmap::CostmapView;
use ivslam_core::image::ImageView;
use std::fmt::Write as _;
use std::path::PathBuf;
use std::time::Instant;

/// Arguments of `ivslam costmap`.
///
/// The image (PGM/PNG/JPEG, converted to grey) must have the model's input size, unless
/// `--resize` scales it there first.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// The int8 model (.ivq, from `ivslam export`).
    #[arg(long)]
    pub model: PathBuf,
    /// The image.
    #[arg(long)]
    pub image: PathBuf,
    /// Write the grid here: one row per line, comma-separated u8 (0 = reliable, 255 = unreliable).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Write an overlay picture here: the image with cost shown in red (bilinear between cells).
    #[arg(long)]
    pub png: Option<PathBuf>,
    /// Resize the image to the model's input first (bilinear, as `ivslam export` does with its
    /// calibration and verification images); the overlay is then drawn at the model's size.
    /// Without it, an image of another size is an error.
    #[arg(long)]
    pub resize: bool,
    /// Run the inference this many times and print the median time (one thread).
    #[arg(long, default_value_t = 1)]
    pub repeat: usize,
}

/// The grid as CSV text.
pub fn csv(grid: &[u8], width: usize) -> String {
    let mut s = String::new();
    for row in grid.chunks(width) {
        for (i, v) in row.iter().enumerate() {
            if i > 0 {
                s.push(',');
            }
            let _ = write!(s, "{v}");
        }
        s.push('\n');
    }
    s
}

/// The overlay: grey image, red channel raised by cost (sampled bilinearly like keypoints).
pub fn overlay(img: &model::GreyImage, view: &CostmapView<'_>) -> image::RgbImage {
    image::RgbImage::from_fn(img.width as u32, img.height as u32, |x, y| {
        let g = f32::from(img.pixels[y as usize * img.width + x as usize]);
        let c = f32::from(view.sample(x as f32, y as f32)) / 255.0;
        let a = 0.6 * c;
        let r = g * (1.0 - a) + 255.0 * a;
        let gb = g * (1.0 - a);
        image::Rgb([r as u8, gb as u8, gb as u8])
    })
}

/// Runs `ivslam costmap`.
pub fn run(a: &Args) -> Result<()> {
    let blob = std::fs::read(&a.model).with_context(|| format!("reading {}", a.model.display()))?;
    let m = ivslam_core::cnn::Model::parse(&blob)
        .map_err(|e| anyhow::anyhow!("{}: {e}", a.model.display()))?;
    let img = model::read_grey(&a.image)?;
    let (mw, mh) = (usize::from(m.width()), usize::from(m.height()));
    let img = if a.resize {
        img.resized(mw, mh)
    } else {
        anyhow::ensure!(
            img.width == mw && img.height == mh,
            "{}: image is {}x{}, model {} takes {mw}x{mh} (pass --resize to scale it)",
            a.image.display(),
            img.width,
            img.height,
            a.model.display()
        );
        img
    };
    let view = ImageView::packed(&img.pixels, mw, mh).map_err(|e| anyhow::anyhow!("image: {e}"))?;
    let mut arena = vec![0i8; m.arena_bytes()];
    let g = m.output_shape();
    let (mut grid, gw) = (vec![0u8; g.h * g.w], g.w);
    let mut times = Vec::with_capacity(a.repeat.max(1));
    for _ in 0..a.repeat.max(1) {
        let t0 = Instant::now();
        m.run_into(&view, &mut arena, &mut grid, &Config::default())
            .map_err(|e| anyhow::anyhow!("inference on {}: {e}", a.image.display()))?;
        times.push(t0.elapsed().as_secs_f64() * 1e3);
    }
    let gh = grid.len() / gw;
    if a.repeat > 1 {
        let n = times.len();
        println!(
            "median inference time: {:.3} ms over {n} runs",
            crate::frontend::median_ms(&mut times)
        );
    }
    let mean = grid.iter().map(|&v| f64::from(v)).sum::<f64>() / grid.len() as f64;
    println!(
        "costmap {gw}x{gh} cells ({} MACs): mean cost {:.1}/255, min {}, max {}",
        m.macs(),
        mean,
        grid.iter().min().copied().unwrap_or(0),
        grid.iter().max().copied().unwrap_or(0)
    );
    if let Some(p) = &a.out {
        std::fs::write(p, csv(&grid, gw)).with_context(|| format!("writing {}", p.display()))?;
        println!("wrote {}", p.display());
    }
    if let Some(p) = &a.png {
        let view = CostmapView::new(&grid, gw, gh, ivslam_core::preset::COSTMAP_STRIDE)
            .map_err(|e| anyhow::anyhow!("{e}"))?;
        overlay(&img, &view)
            .save(p)
            .with_context(|| format!("writing {}", p.display()))?;
        println!("wrote {}", p.display());
    }
    Ok(())
}
