//! The evaluation plot: a top view of ground truth and estimate (SE(3)-aligned per segment)
//! with failures marked, and the errors over distance travelled.
//!
//! Text needs a TrueType font: `IVSLAM_FONT` names one, else the system's sans font is asked of
//! fontconfig (`fc-match`). Without a font the plot is drawn without text (and says so).

use super::Evaluation;
use anyhow::{Context, Result};
use plotters::prelude::*;
use std::path::Path;
use std::sync::OnceLock;

static FONT: OnceLock<bool> = OnceLock::new();

/// Registers a font for plotters once; whether one is available.
pub fn font_available() -> bool {
    *FONT.get_or_init(|| {
        let mut candidates: Vec<std::path::PathBuf> = Vec::new();
        if let Some(p) = std::env::var_os("IVSLAM_FONT") {
            candidates.push(p.into());
        }
        if let Ok(out) = std::process::Command::new("fc-match")
            .args(["-f", "%{file}", "sans"])
            .output()
        {
            if out.status.success() {
                candidates.push(String::from_utf8_lossy(&out.stdout).trim().into());
            }
        }
        for c in candidates {
            if let Ok(bytes) = std::fs::read(&c) {
                let leaked: &'static [u8] = Box::leak(bytes.into_boxed_slice());
                if plotters::style::register_font("sans-serif", FontStyle::Normal, leaked).is_ok() {
                    return true;
                }
            }
        }
        false
    })
}

fn range(v: impl Iterator<Item = f64>) -> (f64, f64) {
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    for x in v.filter(|x| x.is_finite()) {
        lo = lo.min(x);
        hi = hi.max(x);
    }
    if !lo.is_finite() {
        return (0.0, 1.0);
    }
    if hi - lo < 1e-9 {
        return (lo - 0.5, hi + 0.5);
    }
    (lo, hi)
}

/// Writes the plot to `path` (PNG).
pub fn plot(ev: &Evaluation, title: &str, path: &Path) -> Result<()> {
    let text = font_available();
    if !text {
        eprintln!("note: no font found (set IVSLAM_FONT to a .ttf): the plot has no text");
    }
    const W: u32 = 1600;
    const H: u32 = 760;
    let mut buf = vec![255u8; (W * H * 3) as usize];
    {
        let root = BitMapBackend::with_buffer(&mut buf, (W, H)).into_drawing_area();
        root.fill(&WHITE).context("plot: fill")?;
        let (left, right) = root.split_horizontally(800);

        // Top view: the plane across the axis along which the ground truth varies least.
        let gt = ev.gt.positions();
        let mut var = [0.0f64; 3];
        for k in 0..3 {
            let m = gt.iter().map(|p| p[k]).sum::<f64>() / gt.len().max(1) as f64;
            var[k] = gt.iter().map(|p| (p[k] - m).powi(2)).sum::<f64>();
        }
        let flat = (0..3)
            .min_by(|&a, &b| var[a].total_cmp(&var[b]))
            .unwrap_or(1);
        let (ax, ay) = match flat {
            0 => (1, 2),
            1 => (0, 2),
            _ => (0, 1),
        };
        let names = ["x", "y", "z"];
        let (x0, x1) = range(gt.iter().chain(ev.aligned_est.iter()).map(|p| p[ax]));
        let (y0, y1) = range(gt.iter().chain(ev.aligned_est.iter()).map(|p| p[ay]));
        // Equal scales.
        let span = (x1 - x0).max(y1 - y0) * 1.08;
        let (cx, cy) = ((x0 + x1) / 2.0, (y0 + y1) / 2.0);
        let mut b = ChartBuilder::on(&left);
        b.margin(20);
        if text {
            b.caption(
                format!("{title}: top view ({}-{})", names[ax], names[ay]),
                ("sans-serif", 22),
            )
            .x_label_area_size(40)
            .y_label_area_size(60);
        }
        let mut chart = b
            .build_cartesian_2d(
                cx - span / 2.0..cx + span / 2.0,
                cy - span / 2.0..cy + span / 2.0,
            )
            .context("plot: top view axes")?;
        if text {
            chart
                .configure_mesh()
                .x_desc(format!("{} [m]", names[ax]))
                .y_desc(format!("{} [m]", names[ay]))
                .draw()
                .context("plot: mesh")?;
        }
        let gt_series = chart
            .draw_series(LineSeries::new(
                gt.iter().map(|p| (p[ax], p[ay])),
                BLACK.stroke_width(2),
            ))
            .context("plot: gt")?;
        if text {
            gt_series
                .label("ground truth")
                .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], BLACK));
        }
        let blue = RGBColor(30, 90, 220);
        for (si, seg) in ev.segments.iter().enumerate() {
            let s = chart
                .draw_series(LineSeries::new(
                    ev.aligned_est[seg.clone()].iter().map(|p| (p[ax], p[ay])),
                    blue.stroke_width(2),
                ))
                .context("plot: estimate")?;
            if text && si == 0 {
                s.label("estimate (SE(3)-aligned per segment)")
                    .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], blue));
            }
        }
        let fails: Vec<(f64, f64)> = ev
            .segments
            .iter()
            .skip(1)
            .map(|s| (gt[s.start][ax], gt[s.start][ay]))
            .collect();
        let f = chart
            .draw_series(fails.iter().map(|&p| Cross::new(p, 9, RED.stroke_width(3))))
            .context("plot: failures")?;
        if text {
            f.label(format!("failure ({})", fails.len()))
                .legend(|(x, y)| Cross::new((x + 10, y), 6, RED.stroke_width(3)));
            chart
                .configure_series_labels()
                .background_style(WHITE.mix(0.8))
                .border_style(BLACK)
                .draw()
                .context("plot: legend")?;
        }

        // Errors over distance travelled.
        let mut dist = vec![0.0f64; gt.len()];
        for i in 1..gt.len() {
            dist[i] = dist[i - 1] + (gt[i] - gt[i - 1]).norm();
        }
        let ape: Vec<(f64, f64)> = dist
            .iter()
            .zip(&ev.ape_se3_m)
            .filter(|(_, e)| e.is_finite())
            .map(|(&d, &e)| (d, e))
            .collect();
        let rpe: Vec<(f64, f64)> = ev
            .rpe
            .iter()
            .flat_map(|r| {
                r.pairs
                    .iter()
                    .zip(&r.trans_m)
                    .map(|(&(_, j), &e)| (dist[j], e))
            })
            .collect();
        let ymax = ape
            .iter()
            .chain(rpe.iter())
            .map(|p| p.1)
            .fold(0.0f64, f64::max)
            .max(1e-6)
            * 1.1;
        let xmax = dist.last().copied().unwrap_or(1.0).max(1e-6);
        let mut b = ChartBuilder::on(&right);
        b.margin(20);
        if text {
            b.caption("error over distance travelled", ("sans-serif", 22))
                .x_label_area_size(40)
                .y_label_area_size(60);
        }
        let mut chart = b
            .build_cartesian_2d(0.0..xmax, 0.0..ymax)
            .context("plot: error axes")?;
        if text {
            chart
                .configure_mesh()
                .x_desc("distance travelled (ground truth) [m]")
                .y_desc("error [m]")
                .draw()
                .context("plot: mesh")?;
        }
        for s in ev.segments.iter().skip(1) {
            let d = dist[s.start];
            chart
                .draw_series(LineSeries::new(
                    vec![(d, 0.0), (d, ymax)],
                    RED.stroke_width(1),
                ))
                .context("plot: failure line")?;
        }
        let a = chart
            .draw_series(LineSeries::new(ape.iter().copied(), blue.stroke_width(2)))
            .context("plot: ape")?;
        if text {
            a.label("APE (SE(3)-aligned per segment)")
                .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], blue));
        }
        let green = RGBColor(20, 150, 60);
        let r = chart
            .draw_series(rpe.iter().map(|&p| Circle::new(p, 3, green.filled())))
            .context("plot: rpe")?;
        if text {
            r.label(format!(
                "RPE translation, delta {} {}",
                ev.metrics.delta, ev.metrics.delta_unit
            ))
            .legend(move |(x, y)| Circle::new((x + 10, y), 3, green.filled()));
            chart
                .configure_series_labels()
                .background_style(WHITE.mix(0.8))
                .border_style(BLACK)
                .draw()
                .context("plot: legend")?;
        }
        root.present().context("plot: render")?;
    }
    image::save_buffer(path, &buf, W, H, image::ExtendedColorType::Rgb8)
        .with_context(|| format!("cannot write {}", path.display()))?;
    Ok(())
}
