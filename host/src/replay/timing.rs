//! Per-stage wall-clock timing of the tracker on the host (the core has no clock: it reports
//! stage boundaries through [`Probe`], and this probe reads [`Instant`] at each).

use ivslam_core::tracking::{Probe, Stage};
use std::time::Instant;

/// Stages timed, in `frames.csv` order.
pub const STAGES: [Stage; 6] = [
    Stage::Extract,
    Stage::Stereo,
    Stage::Motion,
    Stage::LocalMap,
    Stage::Keyframe,
    Stage::Ba,
];

/// Names of [`STAGES`].
pub const STAGE_NAMES: [&str; 6] = ["extract", "stereo", "motion", "local_map", "keyframe", "ba"];

fn slot(s: Stage) -> Option<usize> {
    STAGES.iter().position(|&x| x == s)
}

/// A probe that accumulates the time spent in each stage of one frame.
pub struct StageTimer {
    start: Instant,
    current: Option<(usize, Instant)>,
    /// Seconds per stage of the current frame.
    pub secs: [f64; 6],
}

impl Default for StageTimer {
    fn default() -> Self {
        Self::new()
    }
}

impl StageTimer {
    /// A timer; call [`StageTimer::begin`] at the start of each frame.
    pub fn new() -> Self {
        Self {
            start: Instant::now(),
            current: None,
            secs: [0.0; 6],
        }
    }
    /// Starts a frame.
    pub fn begin(&mut self) {
        self.start = Instant::now();
        self.current = None;
        self.secs = [0.0; 6];
    }
    /// Seconds since [`StageTimer::begin`].
    pub fn total(&self) -> f64 {
        self.start.elapsed().as_secs_f64()
    }
}

impl Probe for StageTimer {
    fn enter(&mut self, stage: Stage) {
        let now = Instant::now();
        if let Some((k, t)) = self.current.take() {
            self.secs[k] += (now - t).as_secs_f64();
        }
        if let Some(k) = slot(stage) {
            self.current = Some((k, now));
        }
    }
}

/// Per-stage totals over a run.
#[derive(Clone, Debug, Default, serde::Serialize)]
pub struct TimingSummary {
    /// Frames timed.
    pub frames: usize,
    /// Median total ms per frame.
    pub median_ms: f64,
    /// Mean total ms per frame.
    pub mean_ms: f64,
    /// Mean ms per stage (`STAGE_NAMES` order).
    pub stage_mean_ms: Vec<(String, f64)>,
}

/// Accumulates frame timings.
#[derive(Default)]
pub struct TimingLog {
    totals: Vec<f64>,
    stages: [f64; 6],
}

impl TimingLog {
    /// Adds a frame.
    pub fn push(&mut self, t: &StageTimer, total_s: f64) {
        self.totals.push(total_s);
        for k in 0..6 {
            self.stages[k] += t.secs[k];
        }
    }
    /// The summary.
    pub fn summary(&self) -> TimingSummary {
        let n = self.totals.len();
        let mut v = self.totals.clone();
        v.sort_by(f64::total_cmp);
        let median = if n == 0 { 0.0 } else { v[n / 2] * 1e3 };
        let mean = if n == 0 {
            0.0
        } else {
            v.iter().sum::<f64>() / n as f64 * 1e3
        };
        TimingSummary {
            frames: n,
            median_ms: median,
            mean_ms: mean,
            stage_mean_ms: STAGE_NAMES
                .iter()
                .zip(self.stages)
                .map(|(s, t)| (s.to_string(), if n == 0 { 0.0 } else { t / n as f64 * 1e3 }))
                .collect(),
        }
    }
}
