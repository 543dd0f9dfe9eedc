//! `ivslam stereo`: ORB stereo matches of a rectified pair (the core's matcher), timed.

use anyhow::{bail, Context, Result};
use ivslam_core::camera::StereoCamera;
use ivslam_core::orb::Config;
use ivslam_core::stereo;
use std::fmt::Write as _;
use std::path::PathBuf;
use std::time::Instant;

use crate::frontend::say;

use crate::frontend::{self, Extractor, StereoBuffers, MAX_FEATURES};

/// Arguments of `ivslam stereo`.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// Left image of a rectified pair.
    pub left: PathBuf,
    /// Right image (same size).
    pub right: PathBuf,
    /// Features per image.
    #[arg(long, default_value_t = 1000)]
    pub nfeatures: usize,
    /// Focal length, px (bounds the disparity search to [0, fx] and gives depth = fx·b/d).
    #[arg(long, default_value_t = 718.856)]
    pub fx: f32,
    /// Baseline, metres (default: KITTI's 0.537 m).
    #[arg(long, default_value_t = 0.537)]
    pub baseline_m: f32,
    /// Run the stereo matching this many times and print the median time.
    #[arg(long, default_value_t = 1)]
    pub repeat: usize,
    /// Write one line per matched left keypoint: index,x,y,level,u_r,disparity,depth_m.
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Write a PNG of the left image with matched keypoints drawn.
    #[arg(long)]
    pub draw: Option<PathBuf>,
}

/// Runs `ivslam stereo`.
pub fn run(a: &Args) -> Result<()> {
    let l = frontend::load_gray(&a.left)?;
    let r = frontend::load_gray(&a.right)?;
    if (l.width, l.height) != (r.width, r.height) {
        bail!(
            "{} is {}×{} but {} is {}×{}",
            a.left.display(),
            l.width,
            l.height,
            a.right.display(),
            r.width,
            r.height
        );
    }
    if a.nfeatures == 0 || a.nfeatures > MAX_FEATURES {
        bail!("--nfeatures must be in 1..={MAX_FEATURES}");
    }
    let cam = StereoCamera::new(
        a.fx,
        a.fx,
        l.width as f32 / 2.0,
        l.height as f32 / 2.0,
        a.baseline_m,
    )
    .map_err(|e| anyhow::anyhow!("camera (--fx, --baseline-m): {e}"))?;
    let cfg = Config::new(a.nfeatures);
    let mut el = Extractor::boxed();
    let mut er = Extractor::boxed();
    let t0 = Instant::now();
    el.run(&l, None, &cfg)
        .with_context(|| format!("extracting from {}", a.left.display()))?;
    er.run(&r, None, &cfg)
        .with_context(|| format!("extracting from {}", a.right.display()))?;
    let t_extract = t0.elapsed().as_secs_f64() * 1e3;
    let mut sb = StereoBuffers::boxed();
    let mut times = Vec::new();
    let mut st = stereo::Stats::default();
    for _ in 0..a.repeat.max(1) {
        let t = Instant::now();
        st = stereo::match_into(
            &el.pyramid,
            &er.pyramid,
            &el.features,
            &er.features,
            &cam,
            &mut sb.scratch,
            &mut sb.matches,
        )
        .map_err(|e| anyhow::anyhow!("{e}"))?;
        times.push(t.elapsed().as_secs_f64() * 1e3);
    }
    let n = times.len();
    let med = frontend::median_ms(&mut times);
    say!(
        "{} + {}: {}×{}, {} left / {} right features, {} matched ({} with candidates, {} by descriptor, {} refined, {} dropped by the median SAD {})",
        a.left.display(),
        a.right.display(),
        l.width,
        l.height,
        el.features.len(),
        er.features.len(),
        st.matched,
        st.with_candidates,
        st.descriptor_matches,
        st.refined,
        st.median_rejected,
        st.median_sad
    );
    say!("extraction of both images: {t_extract:.3} ms");
    say!("median stereo matching time: {med:.3} ms over {n} runs (one thread)");
    if let Some(p) = &a.out {
        let mut s = String::from("index,x,y,level,u_r,disparity,depth_m\n");
        for (i, (k, m)) in el
            .features
            .keypoints()
            .iter()
            .zip(sb.matches.as_slice())
            .enumerate()
        {
            if m.is_matched() {
                let _ = writeln!(
                    s,
                    "{i},{},{},{},{},{},{}",
                    k.x,
                    k.y,
                    k.level,
                    m.u_r,
                    k.x - m.u_r,
                    m.depth_m
                );
            }
        }
        std::fs::write(p, s).with_context(|| format!("cannot write {}", p.display()))?;
    }
    if let Some(p) = &a.draw {
        let kps: Vec<_> = el
            .features
            .keypoints()
            .iter()
            .zip(sb.matches.as_slice())
            .filter(|(_, m)| m.is_matched())
            .map(|(k, _)| *k)
            .collect();
        frontend::draw_keypoints(&l, &kps)
            .save(p)
            .with_context(|| format!("cannot write {}", p.display()))?;
    }
    Ok(())
}
