//! The fixed-capacity map: 3-D points with a descriptor, a viewing direction, a scale-invariance
//! distance range, and the counters that culling uses.
//!
//! Invariants: a slot is either free or holds a live point; `live()` counts live slots; every
//! live point is observed by at least one keyframe of the window (`n_obs ≥ 1`) or was created in
//! the newest keyframe. Ids are slot indices ([`PointId`]), stable while the point lives, and
//! slots are reused lowest-first (deterministic).
//!
//! **Capacity and eviction.** `M` points (`MAX_MAP_POINTS` of the preset). When a keyframe needs
//! more slots than are free, [`MapPoints::evict_for`] frees the points whose *newest observing
//! keyframe is oldest* (they are the ones about to leave the window anyway), lowest slot first
//! within the same keyframe; each eviction is counted in [`MapPoints::evicted`].

use super::frame::Desc;
use nalgebra::Vector3;

/// A map point's id: its slot index.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord)]
pub struct PointId(pub u16);

/// No point (used in per-feature match tables).
pub const NO_POINT: u16 = u16::MAX;

/// One map point.
#[derive(Clone, Copy, Debug)]
pub struct MapPoint {
    /// Position in the world frame, metres.
    pub pos_w: Vector3<f32>,
    /// Mean unit viewing direction (from the observing cameras to the point), world frame,
    /// quantised to `i8` per axis (×127; the viewing-angle check needs ~1 % precision).
    pub normal_q: [i8; 3],
    /// Descriptor (of the observation that created it).
    pub desc: Desc,
    /// Largest distance at which it can be matched (ORB-SLAM2 `mfMaxDistance`), metres; the
    /// smallest (`mfMinDistance`) is this over `scale^(levels−1)`.
    pub max_dist_m: f32,
    /// Frames in which it was projected inside the image (ORB-SLAM2 `mnVisible`; saturates).
    pub visible: u16,
    /// Frames in which it was matched as an inlier (ORB-SLAM2 `mnFound`; saturates).
    pub found: u16,
    /// Window keyframes that observe it.
    pub n_obs: u8,
    /// Sequence number of the keyframe that created it.
    pub first_kf: u32,
    /// Sequence number of the newest keyframe that observes it.
    pub last_kf: u32,
    /// Frame index at which it was last matched or projected (avoids double matching).
    pub stamp: u32,
    /// Whether it was marked an outlier in the stamped frame.
    pub outlier: bool,
}

impl MapPoint {
    /// The viewing direction (unit up to quantisation).
    #[inline]
    pub fn normal(&self) -> Vector3<f32> {
        let k = 1.0 / 127.0;
        Vector3::new(
            f32::from(self.normal_q[0]) * k,
            f32::from(self.normal_q[1]) * k,
            f32::from(self.normal_q[2]) * k,
        )
    }

    /// Sets the viewing direction from a unit vector.
    #[inline]
    pub fn set_normal(&mut self, n: &Vector3<f32>) {
        let q = |v: f32| crate::math::round_to_i32(crate::math::clamp(v, -1.0, 1.0) * 127.0) as i8;
        self.normal_q = [q(n.x), q(n.y), q(n.z)];
    }

    /// `found / visible` (1 when never visible).
    pub fn found_ratio(&self) -> f32 {
        if self.visible == 0 {
            1.0
        } else {
            f32::from(self.found) / f32::from(self.visible)
        }
    }

    /// Pyramid level the point should appear at from distance `dist_m` (ORB-SLAM2
    /// `PredictScale`), clamped to `0..levels`.
    pub fn predict_level(&self, dist_m: f32, log_scale: f32, levels: usize) -> u8 {
        if !(dist_m > 0.0) || !(log_scale > 0.0) {
            return 0;
        }
        let r = self.max_dist_m / dist_m;
        let l = crate::math::ceil(crate::math::ln(r) / log_scale);
        if !(l > 0.0) {
            0
        } else {
            (l as usize).min(levels.saturating_sub(1)) as u8
        }
    }
}

const EMPTY: MapPoint = MapPoint {
    pos_w: Vector3::new(0.0, 0.0, 0.0),
    normal_q: [0, 0, 127],
    desc: [0; 32],
    max_dist_m: 0.0,
    visible: 0,
    found: 0,
    n_obs: 0,
    first_kf: 0,
    last_kf: 0,
    stamp: u32::MAX,
    outlier: false,
};

/// The map: `M` slots of points.
pub struct MapPoints<const M: usize> {
    points: [MapPoint; M],
    alive: [bool; M],
    live: usize,
    /// No slot below this index is free (speeds up `insert`).
    hint: usize,
    /// Points evicted because the map was full.
    pub evicted: u32,
}

impl<const M: usize> Default for MapPoints<M> {
    fn default() -> Self {
        Self::new()
    }
}

impl<const M: usize> MapPoints<M> {
    /// Capacity.
    pub const CAPACITY: usize = M;

    /// An empty map.
    pub const fn new() -> Self {
        // Ids are u16 with u16::MAX reserved for "no point".
        assert!(M < u16::MAX as usize);
        Self {
            points: [EMPTY; M],
            alive: [false; M],
            live: 0,
            hint: 0,
            evicted: 0,
        }
    }

    /// Removes every point.
    pub fn clear(&mut self) {
        self.alive = [false; M];
        self.live = 0;
        self.hint = 0;
    }

    /// Live points.
    #[inline]
    pub fn live(&self) -> usize {
        self.live
    }
    /// Free slots.
    #[inline]
    pub fn free(&self) -> usize {
        M - self.live
    }

    /// The point in slot `id`, if live.
    #[inline]
    pub fn get(&self, id: u16) -> Option<&MapPoint> {
        let i = id as usize;
        if *self.alive.get(i)? {
            self.points.get(i)
        } else {
            None
        }
    }

    /// The point in slot `id`, if live.
    #[inline]
    pub fn get_mut(&mut self, id: u16) -> Option<&mut MapPoint> {
        let i = id as usize;
        if *self.alive.get(i)? {
            self.points.get_mut(i)
        } else {
            None
        }
    }

    /// Inserts a point in the lowest free slot; hands it back when full.
    pub fn insert(&mut self, p: MapPoint) -> Result<u16, MapPoint> {
        let start = self.hint.min(M);
        match self.alive[start..].iter().position(|a| !a) {
            Some(off) => {
                let i = start + off;
                self.hint = i + 1;
                self.points[i] = p;
                self.alive[i] = true;
                self.live += 1;
                Ok(i as u16)
            }
            None => Err(p),
        }
    }

    /// Removes the point in slot `id` (no-op when free).
    pub fn remove(&mut self, id: u16) {
        if let Some(a) = self.alive.get_mut(id as usize) {
            if *a {
                *a = false;
                self.live -= 1;
                self.hint = self.hint.min(id as usize);
            }
        }
    }

    /// Calls `f(id, point)` for every live point in slot order.
    pub fn for_each(&self, mut f: impl FnMut(u16, &MapPoint)) {
        for (i, p) in self.points.iter().enumerate() {
            if self.alive[i] {
                f(i as u16, p);
            }
        }
    }

    /// Calls `f(id, point)` for every live point in slot order, mutably.
    pub fn for_each_mut(&mut self, mut f: impl FnMut(u16, &mut MapPoint)) {
        for (i, p) in self.points.iter_mut().enumerate() {
            if self.alive[i] {
                f(i as u16, p);
            }
        }
    }

    /// Removes every live point for which `drop(point)` is true; returns how many.
    pub fn retain(&mut self, mut keep: impl FnMut(u16, &MapPoint) -> bool) -> u32 {
        let mut n = 0;
        for i in 0..M {
            if self.alive[i] && !keep(i as u16, &self.points[i]) {
                self.alive[i] = false;
                self.live -= 1;
                self.hint = self.hint.min(i);
                n += 1;
            }
        }
        n
    }

    /// Frees at least `needed` slots (if that many points live) by the eviction rule: points
    /// whose newest observing keyframe (`last_kf`) is oldest go first, lower slots first within
    /// a keyframe. Returns the number evicted (also added to [`MapPoints::evicted`]).
    pub fn evict_for(&mut self, needed: usize) -> u32 {
        let mut n = 0u32;
        while self.free() < needed && self.live > 0 {
            // The oldest `last_kf` among live points; evict that generation, lowest slot first.
            let mut oldest = u32::MAX;
            for i in 0..M {
                if self.alive[i] && self.points[i].last_kf < oldest {
                    oldest = self.points[i].last_kf;
                }
            }
            for i in 0..M {
                if self.free() >= needed {
                    break;
                }
                if self.alive[i] && self.points[i].last_kf == oldest {
                    self.alive[i] = false;
                    self.live -= 1;
                    self.hint = self.hint.min(i);
                    n += 1;
                }
            }
        }
        self.evicted = self.evicted.saturating_add(n);
        n
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn pt(last_kf: u32) -> MapPoint {
        MapPoint { last_kf, ..EMPTY }
    }

    #[test]
    fn insert_remove_reuse_lowest() {
        let mut m = MapPoints::<4>::new();
        for k in 0..4 {
            assert_eq!(m.insert(pt(k)).unwrap(), k as u16);
        }
        assert!(m.insert(pt(9)).is_err());
        m.remove(2);
        m.remove(2);
        assert_eq!(m.live(), 3);
        assert_eq!(m.insert(pt(5)).unwrap(), 2);
        assert!(m.get(7).is_none());
    }

    #[test]
    fn eviction_takes_oldest_generation_first() {
        let mut m = MapPoints::<6>::new();
        for k in [3, 1, 2, 1, 3, 2] {
            m.insert(pt(k)).unwrap();
        }
        assert_eq!(m.evict_for(1), 1);
        assert!(m.get(1).is_none() && m.get(3).is_some());
        assert_eq!(m.evict_for(3), 2);
        // Both last_kf = 1 gone, then slot 2 (last_kf = 2, lower than slot 5).
        assert!(m.get(3).is_none() && m.get(2).is_none() && m.get(5).is_some());
        assert_eq!(m.evicted, 3);
    }

    #[test]
    fn predicted_level_follows_distance() {
        let p = MapPoint {
            max_dist_m: 10.0,
            ..EMPTY
        };
        let ls = crate::math::ln(1.2f32);
        assert_eq!(p.predict_level(10.0, ls, 8), 0);
        assert_eq!(p.predict_level(10.0 / 1.1, ls, 8), 1);
        assert_eq!(p.predict_level(10.0 / 1.3, ls, 8), 2);
        assert_eq!(p.predict_level(0.001, ls, 8), 7);
    }
}
