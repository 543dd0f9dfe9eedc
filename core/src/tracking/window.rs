//! The keyframe window: the last `W` keyframes, each with its pose and the observations of map
//! points it made. The sliding-window BA optimises exactly these; local-map tracking searches the
//! points they observe.
//!
//! Invariants: keyframes are kept oldest → newest with strictly increasing `seq`; each keyframe
//! holds at most `F` observations and observes a map point at most once.
//! Capacity: `W` keyframes (`WINDOW_KEYFRAMES` of the preset). Inserting into a full window
//! drops the oldest keyframe (the caller first releases its observations, see
//! [`Window::oldest_if_full`]).

use crate::geometry::Se3;

/// One observation of a map point by a keyframe.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct KfObs {
    /// The map point (slot id).
    pub point: u16,
    /// Left-image x, px (level 0).
    pub u: f32,
    /// Left-image y, px.
    pub v: f32,
    /// Right-image x, px, or negative for a monocular observation.
    pub u_r: f32,
    /// Pyramid level of the keypoint.
    pub level: u8,
    /// Costmap value at the keypoint (0 = reliable).
    pub cost: u8,
}

const EMPTY_OBS: KfObs = KfObs {
    point: 0,
    u: 0.0,
    v: 0.0,
    u_r: -1.0,
    level: 0,
    cost: 0,
};

/// A keyframe of the window.
pub struct Keyframe<const F: usize> {
    /// Keyframe sequence number (0, 1, 2 … since the tracker started).
    pub seq: u32,
    /// Frame index it was made from.
    pub frame: u32,
    /// Its pose.
    pub cam_from_world: Se3<f32>,
    len: usize,
    obs: [KfObs; F],
}

impl<const F: usize> Keyframe<F> {
    const fn empty() -> Self {
        Self {
            seq: 0,
            frame: 0,
            cam_from_world: Se3::IDENTITY,
            len: 0,
            obs: [EMPTY_OBS; F],
        }
    }

    /// Its observations.
    #[inline]
    pub fn obs(&self) -> &[KfObs] {
        &self.obs[..self.len]
    }

    /// Adds an observation; hands it back when the keyframe is full.
    pub fn push(&mut self, o: KfObs) -> Result<(), KfObs> {
        if self.len >= F {
            return Err(o);
        }
        self.obs[self.len] = o;
        self.len += 1;
        Ok(())
    }

    /// Removes every observation for which `keep` is false (order kept).
    pub fn retain(&mut self, mut keep: impl FnMut(&KfObs) -> bool) {
        let mut w = 0;
        for r in 0..self.len {
            let o = self.obs[r];
            if keep(&o) {
                self.obs[w] = o;
                w += 1;
            }
        }
        self.len = w;
    }

    /// The camera centre in the world frame.
    pub fn centre_w(&self) -> nalgebra::Vector3<f32> {
        self.cam_from_world.inverse().trans
    }
}

/// The last `W` keyframes, a ring buffer.
pub struct Window<const F: usize, const W: usize> {
    kfs: [Keyframe<F>; W],
    head: usize,
    len: usize,
    next_seq: u32,
}

impl<const F: usize, const W: usize> Default for Window<F, W> {
    fn default() -> Self {
        Self::new()
    }
}

impl<const F: usize, const W: usize> Window<F, W> {
    /// An empty window.
    pub const fn new() -> Self {
        assert!(W > 0);
        Self {
            kfs: [const { Keyframe::empty() }; W],
            head: 0,
            len: 0,
            next_seq: 0,
        }
    }

    /// Removes every keyframe (sequence numbers keep increasing).
    pub fn clear(&mut self) {
        self.head = 0;
        self.len = 0;
    }

    /// Keyframes held.
    #[inline]
    pub fn len(&self) -> usize {
        self.len
    }
    /// Whether the window is empty.
    #[inline]
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }
    /// Whether the window is full.
    #[inline]
    pub fn is_full(&self) -> bool {
        self.len == W
    }

    /// The `i`-th keyframe, oldest first.
    #[inline]
    pub fn get(&self, i: usize) -> Option<&Keyframe<F>> {
        if i < self.len {
            self.kfs.get((self.head + i) % W)
        } else {
            None
        }
    }

    /// The `i`-th keyframe, oldest first, mutably.
    #[inline]
    pub fn get_mut(&mut self, i: usize) -> Option<&mut Keyframe<F>> {
        if i < self.len {
            self.kfs.get_mut((self.head + i) % W)
        } else {
            None
        }
    }

    /// The newest keyframe.
    pub fn newest(&self) -> Option<&Keyframe<F>> {
        self.len.checked_sub(1).and_then(|i| self.get(i))
    }

    /// The oldest keyframe when the window is full (it leaves on the next [`Window::push`]).
    pub fn oldest_if_full(&self) -> Option<&Keyframe<F>> {
        if self.is_full() {
            self.get(0)
        } else {
            None
        }
    }

    /// Appends a keyframe with no observations (dropping the oldest when full) and returns it.
    pub fn push(&mut self, frame: u32, cam_from_world: Se3<f32>) -> &mut Keyframe<F> {
        let slot = if self.len == W {
            let s = self.head;
            self.head = (self.head + 1) % W;
            s
        } else {
            self.len += 1;
            (self.head + self.len - 1) % W
        };
        let seq = self.next_seq;
        self.next_seq = self.next_seq.wrapping_add(1);
        let kf = &mut self.kfs[slot];
        kf.seq = seq;
        kf.frame = frame;
        kf.cam_from_world = cam_from_world;
        kf.len = 0;
        kf
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ring_keeps_last_w_in_order() {
        let mut w = Window::<4, 3>::new();
        for f in 0..5u32 {
            let kf = w.push(f * 10, Se3::identity());
            kf.push(KfObs {
                point: f as u16,
                ..EMPTY_OBS
            })
            .unwrap();
        }
        assert!(w.is_full());
        let frames: std::vec::Vec<u32> = (0..w.len()).map(|i| w.get(i).unwrap().frame).collect();
        assert_eq!(frames, [20, 30, 40]);
        assert_eq!(w.newest().unwrap().seq, 4);
        assert_eq!(w.oldest_if_full().unwrap().obs()[0].point, 2);
        let kf = w.get_mut(0).unwrap();
        for p in 0..4 {
            let _ = kf.push(KfObs {
                point: p,
                ..EMPTY_OBS
            });
        }
        assert!(kf.push(EMPTY_OBS).is_err());
        kf.retain(|o| o.point % 2 == 0);
        assert_eq!(kf.obs().len(), 3);
    }
}
