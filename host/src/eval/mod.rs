//! Trajectory evaluation, identical to evo 1.38 where evo defines the metric.
//!
//! - [`associate`]: evo's nearest-timestamp association (`--t_max_diff`, default 0.01 s).
//! - [`rpe`]: relative pose error. Pairs as evo: [`Delta::Frames`] takes indices `0, d, 2d, …`
//!   and pairs consecutive ones; [`Delta::Meters`] walks the **estimate's** positions (evo's
//!   default, `pairs_from_reference = False`), accumulating path length from index 0, marks an
//!   index when the accumulated length reaches `D` and resets to 0; consecutive marks (starting at
//!   0) form the pairs. The error pose is `E = (Q_i⁻¹ Q_j)⁻¹ (P_i⁻¹ P_j)` (Q ground truth,
//!   P estimate, inverse as `Rᵀ`); translation error `|t(E)|`, rotation error the angle of `R(E)`
//!   as scipy computes it (the matrix is first projected onto SO(3) with an SVD, as
//!   `Rotation.from_matrix` does, then converted to a quaternion).
//! - [`ape`]: absolute position error after no / SE(3) / Sim(3) Umeyama alignment
//!   ([`umeyama`], as evo's `geometry.umeyama_alignment`).
//! - [`Stats`]: rmse, mean, median, std (population), min, max, sse, as evo prints.
//! - [`evaluate`]: the paper's protocol on top: the trajectory is split at tracking failures into
//!   segments, each segment is evaluated on its own (RPE pairs never straddle a failure, each
//!   segment gets its own alignment), and segment RMSEs are combined weighted by segment length
//!   (ground-truth path length). Without failures this is exactly evo on the whole trajectory.
//!   MDBF = distance travelled / number of failures.

pub mod plot;

use crate::dataset::trajectory::{Pose, Trajectory};
use anyhow::{bail, Result};
use nalgebra::{Matrix3, Vector3};
use std::ops::Range;

/// evo's default maximum time difference for association, s.
pub const EVO_T_MAX_DIFF_S: f64 = 0.01;

/// Summary statistics of an error array (as evo's `get_all_statistics`).
#[derive(Clone, Copy, Debug, Default, PartialEq, serde::Serialize)]
pub struct Stats {
    /// sqrt(mean(e²)).
    pub rmse: f64,
    /// Mean.
    pub mean: f64,
    /// Median (mean of the two middle values for an even count, as numpy).
    pub median: f64,
    /// Population standard deviation (numpy's default ddof = 0).
    pub std: f64,
    /// Minimum.
    pub min: f64,
    /// Maximum.
    pub max: f64,
    /// Sum of squares.
    pub sse: f64,
    /// Number of values.
    pub n: usize,
}

/// Statistics of `e`; all zero for an empty slice.
pub fn stats(e: &[f64]) -> Stats {
    if e.is_empty() {
        return Stats::default();
    }
    let n = e.len() as f64;
    let sse: f64 = e.iter().map(|v| v * v).sum();
    let mean = e.iter().sum::<f64>() / n;
    let var = e.iter().map(|v| (v - mean) * (v - mean)).sum::<f64>() / n;
    let mut s = e.to_vec();
    s.sort_by(|a, b| a.total_cmp(b));
    let m = s.len();
    let median = if m % 2 == 1 {
        s[m / 2]
    } else {
        0.5 * (s[m / 2 - 1] + s[m / 2])
    };
    Stats {
        rmse: (sse / n).sqrt(),
        mean,
        median,
        std: var.sqrt(),
        min: s[0],
        max: s[m - 1],
        sse,
        n: e.len(),
    }
}

/// evo's `matching_time_indices` (sorted case: binary search; else linear search).
pub fn matching_time_indices(s1: &[f64], s2: &[f64], max_diff: f64) -> (Vec<usize>, Vec<usize>) {
    let mut i1 = Vec::new();
    let mut i2 = Vec::new();
    if s2.is_empty() {
        return (i1, i2);
    }
    let sorted = s2.windows(2).all(|w| w[1] - w[0] >= 0.0);
    for (a, &t) in s1.iter().enumerate() {
        if !sorted {
            let mut best = 0;
            for (k, &s) in s2.iter().enumerate() {
                if (s - t).abs() < (s2[best] - t).abs() {
                    best = k;
                }
            }
            if (s2[best] - t).abs() <= max_diff {
                i1.push(a);
                i2.push(best);
            }
            continue;
        }
        if t < s2[0] - max_diff || t > s2[s2.len() - 1] + max_diff {
            continue;
        }
        let mut k = s2.partition_point(|&s| s <= t); // searchsorted side="right"
        if k >= s2.len() {
            k = s2.len() - 1;
        }
        let diff_ub = s2[k] - t;
        let diff_lb = if k > 0 { t - s2[k - 1] } else { f64::INFINITY };
        let best = if diff_ub <= max_diff && diff_ub < diff_lb {
            k
        } else if diff_lb <= max_diff && diff_lb <= diff_ub {
            k - 1
        } else {
            continue;
        };
        i1.push(a);
        i2.push(best);
    }
    (i1, i2)
}

/// evo's `associate_trajectories(ref, est)`: the shorter trajectory is matched into the
/// longer one. Returns (ref, est) of equal length.
pub fn associate(
    reference: &Trajectory,
    estimate: &Trajectory,
    max_diff: f64,
) -> Result<(Trajectory, Trajectory)> {
    let second_longer = estimate.len() > reference.len();
    let (short, long) = if second_longer {
        (reference, estimate)
    } else {
        (estimate, reference)
    };
    let (is, il) = matching_time_indices(&short.stamps, &long.stamps, max_diff);
    if is.is_empty() {
        bail!("found no matching timestamps between reference and estimate with max. time diff {max_diff} s");
    }
    let s = short.select(&is);
    let l = long.select(&il);
    Ok(if second_longer { (s, l) } else { (l, s) })
}

/// How far apart the two poses of an RPE pair are.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Delta {
    /// Every `n`-th pose.
    Frames(usize),
    /// Path length along the estimate, m.
    Meters(f64),
}

/// evo's consecutive-pair selection (see the module docs) on `poses`.
pub fn rpe_pairs(poses: &[Pose], delta: Delta) -> Vec<(usize, usize)> {
    let ids: Vec<usize> = match delta {
        Delta::Frames(n) => (0..poses.len()).step_by(n.max(1)).collect(),
        Delta::Meters(d) => {
            if poses.is_empty() {
                return Vec::new();
            }
            let mut ids = vec![0];
            let mut prev = poses[0].t;
            let mut path = 0.0;
            for (i, p) in poses.iter().enumerate().skip(1) {
                path += (p.t - prev).norm();
                prev = p.t;
                if path >= d {
                    ids.push(i);
                    path = 0.0;
                }
            }
            ids
        }
    };
    ids.windows(2).map(|w| (w[0], w[1])).collect()
}

/// The rotation angle of `r` in radians, as `scipy.spatial.transform.Rotation.from_matrix(r)
/// .magnitude()` (scipy ≥ 1.16 projects a non-orthogonal matrix onto SO(3) with an SVD first).
pub fn rotation_angle_rad(r: &Matrix3<f64>) -> f64 {
    // Orthogonality test of scipy: isclose(R Rᵀ, I, atol = 1e-12) with numpy's rtol = 1e-5.
    let g = r * r.transpose();
    let mut orthogonal = true;
    for i in 0..3 {
        for j in 0..3 {
            let e = if i == j { 1.0 } else { 0.0 };
            if (g[(i, j)] - e).abs() > 1e-12 + 1e-5 * f64::abs(e) {
                orthogonal = false;
            }
        }
    }
    let m = if orthogonal {
        *r
    } else {
        let svd = r.svd(true, true);
        match (svd.u, svd.v_t) {
            (Some(u), Some(vt)) => u * vt,
            _ => *r,
        }
    };
    // Markley's method as scipy: pick the largest of diag and trace.
    let tr = m[(0, 0)] + m[(1, 1)] + m[(2, 2)];
    let dec = [m[(0, 0)], m[(1, 1)], m[(2, 2)], tr];
    let mut choice = 0;
    for (k, &d) in dec.iter().enumerate() {
        if d > dec[choice] {
            choice = k;
        }
    }
    let mut q = [0.0f64; 4]; // x, y, z, w
    if choice == 3 {
        q[0] = m[(2, 1)] - m[(1, 2)];
        q[1] = m[(0, 2)] - m[(2, 0)];
        q[2] = m[(1, 0)] - m[(0, 1)];
        q[3] = 1.0 + tr;
    } else {
        let i = choice;
        let j = (i + 1) % 3;
        let k = (j + 1) % 3;
        q[i] = 1.0 - tr + 2.0 * m[(i, i)];
        q[j] = m[(j, i)] + m[(i, j)];
        q[k] = m[(k, i)] + m[(i, k)];
        q[3] = m[(k, j)] - m[(j, k)];
    }
    let n = (q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3]).sqrt();
    let v = (q[0] * q[0] + q[1] * q[1] + q[2] * q[2]).sqrt() / n;
    let w = (q[3] / n).abs();
    2.0 * v.atan2(w)
}

/// Per-pair relative errors.
#[derive(Clone, Debug, Default)]
pub struct RpeResult {
    /// The (i, j) index pairs.
    pub pairs: Vec<(usize, usize)>,
    /// Translation error per pair, m.
    pub trans_m: Vec<f64>,
    /// Rotation error per pair, deg.
    pub rot_deg: Vec<f64>,
    /// Ground-truth distance between the two poses of each pair, m.
    pub gt_dist_m: Vec<f64>,
}

/// RPE of `est` against `gt` (same length, already associated).
pub fn rpe(gt: &Trajectory, est: &Trajectory, delta: Delta) -> Result<RpeResult> {
    if gt.len() != est.len() {
        bail!(
            "trajectories must have the same number of poses ({} vs {})",
            gt.len(),
            est.len()
        );
    }
    let pairs = rpe_pairs(&est.poses, delta);
    let mut out = RpeResult {
        pairs: pairs.clone(),
        ..Default::default()
    };
    for &(i, j) in &pairs {
        let q_rel = gt.poses[i].relative(&gt.poses[j]);
        let p_rel = est.poses[i].relative(&est.poses[j]);
        let e = q_rel.relative(&p_rel);
        out.trans_m.push(e.t.norm());
        out.rot_deg.push(rotation_angle_rad(&e.r).to_degrees());
        out.gt_dist_m.push((gt.poses[j].t - gt.poses[i].t).norm());
    }
    Ok(out)
}

/// Alignment before APE.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Align {
    /// None (evo without `-a`).
    None,
    /// Rotation + translation (evo `-a`).
    Se3,
    /// Rotation + translation + scale (evo `-as`).
    Sim3,
}

/// Umeyama (1991) least-squares alignment `y ≈ s·R·x + t`, as evo's `umeyama_alignment`.
/// `None` when fewer than 2 points or the SVD fails.
pub fn umeyama(
    x: &[Vector3<f64>],
    y: &[Vector3<f64>],
    with_scale: bool,
) -> Option<(Matrix3<f64>, Vector3<f64>, f64)> {
    if x.len() != y.len() || x.len() < 2 {
        return None;
    }
    let n = x.len() as f64;
    let mean_x = x.iter().fold(Vector3::zeros(), |a, v| a + v) / n;
    let mean_y = y.iter().fold(Vector3::zeros(), |a, v| a + v) / n;
    let sigma_x = x.iter().map(|v| (v - mean_x).norm_squared()).sum::<f64>() / n;
    let mut outer = Matrix3::zeros();
    for (a, b) in x.iter().zip(y) {
        outer += (b - mean_y) * (a - mean_x).transpose();
    }
    let cov = outer / n;
    let svd = cov.svd(true, true);
    let (u, vt) = (svd.u?, svd.v_t?);
    let d = svd.singular_values;
    // numpy orders singular values descending and flips the last (smallest) one.
    let mut smallest = 0;
    for k in 1..3 {
        if d[k] < d[smallest] {
            smallest = k;
        }
    }
    let mut s = Matrix3::identity();
    if u.determinant() * vt.determinant() < 0.0 {
        s[(smallest, smallest)] = -1.0;
    }
    let r = u * s * vt;
    let c = if with_scale {
        (0..3).map(|k| d[k] * s[(k, k)]).sum::<f64>() / sigma_x
    } else {
        1.0
    };
    let t = mean_y - r * mean_x * c;
    Some((r, t, c))
}

/// Absolute errors after alignment.
#[derive(Clone, Debug)]
pub struct ApeResult {
    /// Position error per pose, m.
    pub errors_m: Vec<f64>,
    /// The alignment `gt ≈ s·R·est + t`.
    pub r: Matrix3<f64>,
    /// See `r`.
    pub t: Vector3<f64>,
    /// See `r`.
    pub s: f64,
}

/// APE (translation part) of `est` against `gt` (same length).
pub fn ape(gt: &Trajectory, est: &Trajectory, align: Align) -> Result<ApeResult> {
    if gt.len() != est.len() {
        bail!(
            "trajectories must have the same number of poses ({} vs {})",
            gt.len(),
            est.len()
        );
    }
    let x = est.positions();
    let y = gt.positions();
    let (r, t, s) = match align {
        Align::None => (Matrix3::identity(), Vector3::zeros(), 1.0),
        Align::Se3 | Align::Sim3 => match umeyama(&x, &y, align == Align::Sim3) {
            Some(a) => a,
            None => bail!("Umeyama alignment failed ({} poses)", x.len()),
        },
    };
    let errors_m = x
        .iter()
        .zip(&y)
        .map(|(p, q)| ((r * (p * s) + t) - q).norm())
        .collect();
    Ok(ApeResult { errors_m, r, t, s })
}

/// Splits `0..stamps.len()` into segments: a failure at time `f` starts a new segment at the
/// first stamp ≥ `f`. Failures outside the trajectory's span, or that would leave an empty
/// segment, are ignored. Returns the segments and the number of failures applied.
pub fn split_at_failures(stamps: &[f64], failures: &[f64]) -> (Vec<Range<usize>>, usize) {
    let mut cuts: Vec<usize> = failures
        .iter()
        .map(|&f| stamps.partition_point(|&s| s < f))
        .filter(|&k| k > 0 && k < stamps.len())
        .collect();
    cuts.sort_unstable();
    cuts.dedup();
    let mut segs = Vec::new();
    let mut start = 0;
    for &c in &cuts {
        segs.push(start..c);
        start = c;
    }
    if !stamps.is_empty() {
        segs.push(start..stamps.len());
    }
    (segs, cuts.len())
}

/// What [`evaluate`] does.
#[derive(Clone, Debug)]
pub struct EvalConfig {
    /// RPE pair spacing.
    pub delta: Delta,
    /// Failure times (same clock as the trajectories; for KITTI files, the frame index).
    pub failures: Vec<f64>,
}

/// One segment's figures.
#[derive(Clone, Debug, serde::Serialize)]
pub struct SegmentMetrics {
    /// First pose index.
    pub start: usize,
    /// One past the last pose index.
    pub end: usize,
    /// Ground-truth path length, m.
    pub length_m: f64,
    /// RPE pairs.
    pub pairs: usize,
    /// RPE translation stats, m.
    pub rpe_trans_m: Stats,
    /// RPE rotation stats, deg.
    pub rpe_rot_deg: Stats,
    /// APE after SE(3) alignment, m (None below 3 poses).
    pub ape_se3_m: Option<Stats>,
    /// APE after Sim(3) alignment, m (None below 3 poses).
    pub ape_sim3_m: Option<Stats>,
    /// APE without alignment, m.
    pub ape_unaligned_m: Stats,
}

/// The figures of one evaluation (JSON field names are part of the interface).
#[derive(Clone, Debug, serde::Serialize)]
pub struct Metrics {
    /// RPE translation RMSE, m (length-weighted over segments with pairs).
    pub rpe_trans_rmse_m: f64,
    /// RPE translation RMSE in % of the pair distance (`Delta::Meters`: of D; frames: of the
    /// mean ground-truth pair distance).
    pub rpe_trans_pct: f64,
    /// RPE rotation RMSE, deg.
    pub rpe_rot_rmse_deg: f64,
    /// RPE rotation RMSE per metre of pair distance, deg/m.
    pub rpe_rot_deg_per_m: f64,
    /// APE RMSE after per-segment SE(3) alignment, m.
    pub ape_se3_rmse_m: f64,
    /// APE RMSE after per-segment Sim(3) alignment, m.
    pub ape_sim3_rmse_m: f64,
    /// Tracking failures applied (splits).
    pub failures: usize,
    /// Ground-truth distance travelled over the evaluated poses, m.
    pub length_m: f64,
    /// Mean distance between failures, m (= `length_m` when there is no failure: a lower bound).
    pub mdbf_m: f64,
    /// RPE pairs over all segments.
    pub pairs: usize,
    /// Poses evaluated (after association).
    pub poses: usize,
    /// RPE pair distance, as given (m, or frames).
    pub delta: f64,
    /// "m" or "frames".
    pub delta_unit: &'static str,
    /// Per-segment figures.
    pub segments: Vec<SegmentMetrics>,
}

/// Everything [`evaluate`] computed, for tables and plots.
#[derive(Clone, Debug)]
pub struct Evaluation {
    /// The summary.
    pub metrics: Metrics,
    /// The associated ground truth.
    pub gt: Trajectory,
    /// The associated estimate.
    pub est: Trajectory,
    /// Segment ranges.
    pub segments: Vec<Range<usize>>,
    /// Per segment: RPE pair results with indices into the full trajectory.
    pub rpe: Vec<RpeResult>,
    /// Per pose: the SE(3)-aligned estimate position (per-segment alignment), for plots.
    pub aligned_est: Vec<Vector3<f64>>,
    /// Per pose: SE(3) APE, m.
    pub ape_se3_m: Vec<f64>,
}

fn weighted(items: &[(f64, f64)]) -> f64 {
    let wsum: f64 = items.iter().map(|(w, _)| w).sum();
    if wsum > 0.0 {
        items.iter().map(|(w, v)| w * v).sum::<f64>() / wsum
    } else if items.is_empty() {
        0.0
    } else {
        items.iter().map(|(_, v)| v).sum::<f64>() / items.len() as f64
    }
}

/// Evaluates `est` against `gt` (already associated, same length) with failure segments.
pub fn evaluate(gt: &Trajectory, est: &Trajectory, cfg: &EvalConfig) -> Result<Evaluation> {
    if gt.len() != est.len() {
        bail!(
            "trajectories must have the same number of poses ({} vs {})",
            gt.len(),
            est.len()
        );
    }
    if gt.len() < 2 {
        bail!("need at least 2 poses to evaluate, have {}", gt.len());
    }
    let (segments, failures) = split_at_failures(&est.stamps, &cfg.failures);
    let mut seg_metrics = Vec::new();
    let mut rpes = Vec::new();
    let mut aligned_est = est.positions();
    let mut ape_se3_all = vec![f64::NAN; gt.len()];
    let (mut w_rt, mut w_rr, mut w_a3, mut w_as) = (vec![], vec![], vec![], vec![]);
    let mut total_pairs = 0;
    let mut pair_dist_sum = 0.0;
    for seg in &segments {
        let ids: Vec<usize> = seg.clone().collect();
        let g = gt.select(&ids);
        let e = est.select(&ids);
        let length = g.path_length();
        let mut r = rpe(&g, &e, cfg.delta)?;
        for p in r.pairs.iter_mut() {
            p.0 += seg.start;
            p.1 += seg.start;
        }
        let st = stats(&r.trans_m);
        let sr = stats(&r.rot_deg);
        if !r.pairs.is_empty() {
            w_rt.push((length, st.rmse));
            w_rr.push((length, sr.rmse));
        }
        total_pairs += r.pairs.len();
        pair_dist_sum += r.gt_dist_m.iter().sum::<f64>();
        let (a3, a_s) = if ids.len() >= 3 {
            let a3 = ape(&g, &e, Align::Se3)?;
            let a_s = ape(&g, &e, Align::Sim3)?;
            for (k, &i) in ids.iter().enumerate() {
                aligned_est[i] = a3.r * est.poses[i].t + a3.t;
                ape_se3_all[i] = a3.errors_m[k];
            }
            let s3 = stats(&a3.errors_m);
            let ss = stats(&a_s.errors_m);
            w_a3.push((length, s3.rmse));
            w_as.push((length, ss.rmse));
            (Some(s3), Some(ss))
        } else {
            (None, None)
        };
        seg_metrics.push(SegmentMetrics {
            start: seg.start,
            end: seg.end,
            length_m: length,
            pairs: r.pairs.len(),
            rpe_trans_m: st,
            rpe_rot_deg: sr,
            ape_se3_m: a3,
            ape_sim3_m: a_s,
            ape_unaligned_m: stats(&ape(&g, &e, Align::None)?.errors_m),
        });
        rpes.push(r);
    }
    let length_m = gt.path_length();
    let rpe_trans_rmse_m = weighted(&w_rt);
    let rpe_rot_rmse_deg = weighted(&w_rr);
    let (d, unit, dist) = match cfg.delta {
        Delta::Meters(d) => (d, "m", d),
        Delta::Frames(n) => (
            n as f64,
            "frames",
            if total_pairs > 0 {
                pair_dist_sum / total_pairs as f64
            } else {
                0.0
            },
        ),
    };
    let per = |v: f64| if dist > 0.0 { v / dist } else { 0.0 };
    let metrics = Metrics {
        rpe_trans_rmse_m,
        rpe_trans_pct: 100.0 * per(rpe_trans_rmse_m),
        rpe_rot_rmse_deg,
        rpe_rot_deg_per_m: per(rpe_rot_rmse_deg),
        ape_se3_rmse_m: weighted(&w_a3),
        ape_sim3_rmse_m: weighted(&w_as),
        failures,
        length_m,
        mdbf_m: length_m / failures.max(1) as f64,
        pairs: total_pairs,
        poses: gt.len(),
        delta: d,
        delta_unit: unit,
        segments: seg_metrics,
    };
    Ok(Evaluation {
        metrics,
        gt: gt.clone(),
        est: est.clone(),
        segments,
        rpe: rpes,
        aligned_est,
        ape_se3_m: ape_se3_all,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use ivslam_core::geometry::Se3;
    use nalgebra::Vector6;

    fn straight(n: usize, step: f64) -> Trajectory {
        Trajectory {
            stamps: (0..n).map(|i| i as f64 * 0.1).collect(),
            poses: (0..n)
                .map(|i| Pose {
                    r: Matrix3::identity(),
                    t: Vector3::new(i as f64 * step, 0.0, 0.0),
                })
                .collect(),
        }
    }

    #[test]
    fn stats_match_numpy_conventions() {
        let s = stats(&[1.0, 2.0, 3.0, 4.0]);
        assert_eq!(s.median, 2.5);
        assert!((s.std - 1.25f64.sqrt()).abs() < 1e-15);
        assert!((s.rmse - 7.5f64.sqrt()).abs() < 1e-15);
        assert_eq!((s.min, s.max, s.sse, s.n), (1.0, 4.0, 30.0, 4));
    }

    #[test]
    fn path_pairs_reset_after_each_mark() {
        let t = straight(11, 0.4);
        // Marks at path ≥ 1.0: 0.4, 0.8, 1.2 → index 3, then 6, 9.
        let p = rpe_pairs(&t.poses, Delta::Meters(1.0));
        assert_eq!(p, vec![(0, 3), (3, 6), (6, 9)]);
        assert_eq!(rpe_pairs(&t.poses, Delta::Frames(4)), vec![(0, 4), (4, 8)]);
    }

    #[test]
    fn umeyama_recovers_a_similarity() {
        let x: Vec<Vector3<f64>> = (0..20)
            .map(|i| Vector3::new((i as f64).sin(), (i as f64 * 0.7).cos(), i as f64 * 0.1))
            .collect();
        let tr = Se3::exp(&Vector6::new(1.0, -2.0, 0.5, 0.3, -0.2, 0.9));
        let y: Vec<Vector3<f64>> = x
            .iter()
            .map(|p| tr.rot.act(&(p * 2.5)) + tr.trans)
            .collect();
        let (r, t, s) = umeyama(&x, &y, true).unwrap();
        assert!((s - 2.5).abs() < 1e-10);
        assert!((r - tr.rot.matrix()).norm() < 1e-10 && (t - tr.trans).norm() < 1e-10);
        let (_, _, s1) = umeyama(&x, &y, false).unwrap();
        assert_eq!(s1, 1.0);
    }

    #[test]
    fn perfect_estimate_has_zero_error_and_failures_split() {
        let gt = straight(50, 0.5);
        let mut est = gt.clone();
        // A rigidly moved estimate: APE after alignment is zero, RPE is zero.
        let m = Pose::from_se3(&Se3::exp(&Vector6::new(3.0, 1.0, 0.0, 0.0, 0.0, 0.4)));
        for p in est.poses.iter_mut() {
            *p = m.compose(p);
        }
        let cfg = EvalConfig {
            delta: Delta::Meters(2.0),
            failures: vec![2.0, 3.5],
        };
        let ev = evaluate(&gt, &est, &cfg).unwrap();
        assert_eq!(ev.metrics.failures, 2);
        assert_eq!(ev.segments, vec![0..20, 20..35, 35..50]);
        assert!(ev.metrics.rpe_trans_rmse_m < 1e-12 && ev.metrics.ape_se3_rmse_m < 1e-9);
        assert!((ev.metrics.length_m - 24.5).abs() < 1e-12);
        assert!((ev.metrics.mdbf_m - 12.25).abs() < 1e-12);
        // No pair straddles a failure.
        for (seg, r) in ev.segments.iter().zip(&ev.rpe) {
            for &(i, j) in &r.pairs {
                assert!(seg.contains(&i) && seg.contains(&j));
            }
        }
    }

    #[test]
    fn association_is_nearest_within_max_diff() {
        let a = vec![0.0, 0.1, 0.2, 0.3];
        let b = vec![0.004, 0.098, 0.25, 0.301, 0.5];
        let (i1, i2) = matching_time_indices(&a, &b, 0.01);
        assert_eq!(i1, vec![0, 1, 3]);
        assert_eq!(i2, vec![0, 1, 3]);
    }

    #[test]
    fn rotation_angle_of_known_rotation() {
        let r = Se3::exp(&Vector6::new(0.0, 0.0, 0.0, 0.1, -0.2, 0.3));
        let ang = rotation_angle_rad(r.rot.matrix());
        assert!((ang - (0.01f64 + 0.04 + 0.09).sqrt()).abs() < 1e-14);
        assert!(rotation_angle_rad(&Matrix3::identity()) == 0.0);
    }
}
