//! Presets: every capacity of the core, named in one place.
//!
//! A preset fixes the largest image it accepts and every table size derived from it. Each preset
//! is a module ([`qvga`], [`vga`], [`kitti`]) holding the constants and the concrete types they
//! size, so an integrator writes `preset::qvga::Pyramid` and gets a type whose `size_of` is known
//! at compile time. [`PresetInfo`] carries the same numbers at run time (for the host's
//! `ivslam audit` and for validation of input sizes).
//!
//! | preset | image | target | features | window | map points |
//! |---|---|---|---|---|---|
//! | `Qvga` | 320×240 | Cortex-M7, 1 MiB SRAM | 450 | 4 | 800 |
//! | `Vga` | 640×480 | Cortex-A | 1200 | 7 | 5000 |
//! | `Kitti` | 1241×376 | Cortex-A | 2000 | 10 | 10000 |
//!
//! `STATE_BYTES` of a preset is the sum of its [`Component`]s; for `Qvga` a compile-time
//! assertion checks that the state plus the reserved stack fits the 1 MiB budget.
//!
//! `Qvga` was 500 features / 5 keyframes / 1500 points; with the tracker and the window BA in
//! the state that came to 1.18 MiB, so it became 400 / 4 / 720, and 350 / 4 / 650 once the ORB
//! scratch and the CNN arena joined the state. Since the arena shares one region with ORB's
//! blurred level ([`qvga::SHARED_REGION_BYTES`]: the two are never live at the same time), the
//! 75 KiB that freed hold 450 / 4 / 800 (99 % of the budget with the stack reserve). The two
//! 8-level pyramids (465 KiB) dominate.

use crate::pyramid::{self, MAX_LEVELS};

/// One part of a preset's state and its size in bytes.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Component {
    /// What it is.
    pub name: &'static str,
    /// `size_of` of its type, bytes.
    pub bytes: usize,
}

/// Sum of component sizes (a `const fn`, for compile-time budget checks).
pub const fn total_bytes(components: &[Component]) -> usize {
    let mut t = 0;
    let mut i = 0;
    while i < components.len() {
        t += components[i].bytes;
        i += 1;
    }
    t
}

/// Ceiling division for grid sizes.
pub const fn div_ceil(a: usize, b: usize) -> usize {
    a.div_ceil(b)
}

/// The larger of `a` and `b` (a `const fn`, for sizes).
pub const fn max(a: usize, b: usize) -> usize {
    if a > b {
        a
    } else {
        b
    }
}

/// A preset's numbers at run time.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PresetInfo {
    /// Short name (`qvga`, `vga`, `kitti`).
    pub name: &'static str,
    /// Largest image width, px.
    pub width: usize,
    /// Largest image height, px.
    pub height: usize,
    /// Feature budget per image per frame.
    pub max_features: usize,
    /// Pyramid levels.
    pub levels: usize,
    /// Pyramid scale factor.
    pub scale_factor: f32,
    /// Keyframes optimised by the sliding-window BA.
    pub window_keyframes: usize,
    /// Map points kept.
    pub max_map_points: usize,
    /// Observations the BA window holds.
    pub max_observations: usize,
    /// Costmap grid width (cells).
    pub costmap_width: usize,
    /// Costmap grid height (cells).
    pub costmap_height: usize,
    /// Bytes of the CNN activation arena.
    pub model_arena_bytes: usize,
    /// RAM the target board offers for the whole firmware, bytes (0 = no fixed budget).
    pub ram_budget_bytes: usize,
    /// Stack reserved out of that budget, bytes.
    pub stack_reserve_bytes: usize,
    /// The state's parts and their sizes.
    pub components: &'static [Component],
}

impl PresetInfo {
    /// Sum of all components, bytes.
    pub const fn state_bytes(&self) -> usize {
        total_bytes(self.components)
    }

    /// The preset called `name` (case-insensitive ASCII), if any.
    pub fn by_name(name: &str) -> Option<&'static PresetInfo> {
        ALL.iter()
            .copied()
            .find(|p| p.name.eq_ignore_ascii_case(name))
    }

    /// Whether an image of `width × height` fits this preset.
    pub fn accepts(&self, width: usize, height: usize) -> bool {
        width > 0 && height > 0 && width <= self.width && height <= self.height
    }
}

/// Costmap cells are this many pixels square (output stride of the network).
pub const COSTMAP_STRIDE: usize = 8;
/// Pyramid scale factor of every preset (ORB-SLAM2).
pub const SCALE_FACTOR: f32 = 1.2;
/// Pyramid levels of every preset (ORB-SLAM2).
pub const LEVELS: usize = MAX_LEVELS;

/// CNN activation arena of `Qvga`: the reference costmap network's plan at 320×240 is
/// 134 400 bytes (the stride-8 inverted residual block: skip 16 ch + expanded 48 ch + depthwise
/// 48 ch at 40×30 cells, see `models/README.md`), rounded up to KiB.
pub const QVGA_ARENA_BYTES: usize = 132 * 1024;
/// CNN activation arena of `Vga`: the reference plan at 640×480 is 537 600 bytes.
pub const VGA_ARENA_BYTES: usize = 528 * 1024;
/// CNN activation arena of `Kitti`: the reference plan at 1241×376 (156×47 cells) is 821 184
/// bytes.
pub const KITTI_ARENA_BYTES: usize = 808 * 1024;

macro_rules! define_preset {
    (
        $(#[$doc:meta])*
        $module:ident, $name:literal,
        width: $w:expr, height: $h:expr, features: $nf:expr, window: $win:expr,
        map_points: $mp:expr, arena: $arena:expr, ram_budget: $ram:expr, stack_reserve: $stack:expr
    ) => {
        $(#[$doc])*
        pub mod $module {
            use super::*;

            /// Largest image width, px.
            pub const WIDTH: usize = $w;
            /// Largest image height, px.
            pub const HEIGHT: usize = $h;
            /// Pixels of the largest image.
            pub const PIXELS: usize = WIDTH * HEIGHT;
            /// Feature budget per image per frame.
            pub const MAX_FEATURES: usize = $nf;
            /// Pyramid levels.
            pub const LEVELS: usize = super::LEVELS;
            /// Pyramid scale factor.
            pub const SCALE_FACTOR: f32 = super::SCALE_FACTOR;
            /// Bytes of one image pyramid.
            pub const PYRAMID_BYTES: usize = pyramid::pyramid_bytes(WIDTH, HEIGHT, LEVELS, SCALE_FACTOR);
            /// Keyframes in the sliding BA window.
            pub const WINDOW_KEYFRAMES: usize = $win;
            /// Map points kept.
            pub const MAX_MAP_POINTS: usize = $mp;
            /// Observations in the BA window (every window keyframe at its feature budget).
            pub const MAX_OBSERVATIONS: usize = WINDOW_KEYFRAMES * MAX_FEATURES;
            /// Keyframe slots of the window BA: the window plus as many fixed older keyframes
            /// that see window points (the most recent ones; more are left out).
            pub const BA_KEYFRAMES: usize = 2 * WINDOW_KEYFRAMES;
            /// Points the window BA holds (every map point may be a window point).
            pub const BA_POINTS: usize = MAX_MAP_POINTS;
            /// The sliding-window BA sized for this preset, in `f32` (the boards' precision;
            /// see `crate::ba` for the f32-vs-f64 measurement).
            pub type WindowBa =
                crate::ba::WindowBa<f32, BA_KEYFRAMES, BA_POINTS, MAX_OBSERVATIONS>;
            /// Costmap grid width, cells.
            pub const COSTMAP_WIDTH: usize = div_ceil(WIDTH, COSTMAP_STRIDE);
            /// Costmap grid height, cells.
            pub const COSTMAP_HEIGHT: usize = div_ceil(HEIGHT, COSTMAP_STRIDE);
            /// Bytes of the CNN activation arena.
            pub const MODEL_ARENA_BYTES: usize = $arena;
            /// RAM budget of the target board, bytes (0 = none fixed).
            pub const RAM_BUDGET_BYTES: usize = $ram;
            /// Stack reserved out of the RAM budget, bytes.
            pub const STACK_RESERVE_BYTES: usize = $stack;

            /// An image plane of the preset's largest size.
            pub type Plane = crate::image::Plane<PIXELS>;
            /// An image pyramid of the preset's largest size.
            pub type Pyramid = crate::pyramid::Pyramid<PYRAMID_BYTES>;
            /// Candidate corners the ORB extractor holds per level: 4 per selected corner
            /// (1 + `RESERVE_PER_SELECTED`) of a budget that is at most the feature budget plus
            /// 2 per default cell (the minimum of one and the ceiling) at level 0, so the default
            /// configuration never drops one.
            pub const ORB_CANDIDATES: usize = (1 + crate::orb::RESERVE_PER_SELECTED)
                * (MAX_FEATURES + 2 * div_ceil(WIDTH, crate::orb::CELL_PX) * div_ceil(HEIGHT, crate::orb::CELL_PX));
            /// One image's ORB features at the preset's budget.
            pub type Features = crate::orb::Features<MAX_FEATURES>;
            /// Bytes of the region the ORB extractor's blurred level and the CNN activation
            /// arena share: the larger of the two. They are never live at the same time (the
            /// costmap is inferred before the features are extracted, and only its grid is
            /// kept), so the state holds the region once.
            pub const SHARED_REGION_BYTES: usize = max(PIXELS, MODEL_ARENA_BYTES);
            /// The ORB extractor's working memory for the preset's largest image, its
            /// blurred-level buffer widened to [`SHARED_REGION_BYTES`] so that it also holds the
            /// CNN activation arena (`OrbScratch::arena_mut`).
            pub type OrbScratch = crate::orb::OrbScratch<SHARED_REGION_BYTES, WIDTH, ORB_CANDIDATES>;
            /// Stereo results for one left feature set.
            pub type StereoMatches = crate::stereo::StereoMatches<MAX_FEATURES>;
            /// The stereo matcher's working memory.
            pub type StereoScratch = crate::stereo::StereoScratch<MAX_FEATURES>;

            /// The stereo tracker sized by this preset.
            pub type Tracker =
                crate::tracking::Tracker<MAX_FEATURES, MAX_MAP_POINTS, WINDOW_KEYFRAMES>;
            /// The tracker's buffers outside [`Tracker`]: pyramids, features, ORB and stereo
            /// scratch (with the CNN arena in ORB's region) and the window BA (the components listed
            /// under those names).
            pub type TrackerWorkspace = crate::tracking::Workspace<
                PYRAMID_BYTES,
                PIXELS,
                SHARED_REGION_BYTES,
                WIDTH,
                ORB_CANDIDATES,
                MAX_FEATURES,
                BA_KEYFRAMES,
                BA_POINTS,
                MAX_OBSERVATIONS,
            >;

            /// The state's parts and their sizes.
            pub const COMPONENTS: &[Component] = &[
                Component { name: "pyramid (left)", bytes: core::mem::size_of::<Pyramid>() },
                Component { name: "pyramid (right)", bytes: core::mem::size_of::<Pyramid>() },
                Component { name: "ORB features (left)", bytes: core::mem::size_of::<Features>() },
                Component { name: "ORB features (right)", bytes: core::mem::size_of::<Features>() },
                Component {
                    name: "ORB scratch + CNN arena (shared)",
                    bytes: core::mem::size_of::<OrbScratch>(),
                },
                Component { name: "stereo matches", bytes: core::mem::size_of::<StereoMatches>() },
                Component { name: "stereo scratch", bytes: core::mem::size_of::<StereoScratch>() },
                Component { name: "costmap grid", bytes: COSTMAP_WIDTH * COSTMAP_HEIGHT },
                Component { name: Tracker::MEMORY[0].0, bytes: Tracker::MEMORY[0].1 },
                Component { name: Tracker::MEMORY[1].0, bytes: Tracker::MEMORY[1].1 },
                Component { name: Tracker::MEMORY[2].0, bytes: Tracker::MEMORY[2].1 },
                Component { name: Tracker::MEMORY[3].0, bytes: Tracker::MEMORY[3].1 },
                Component { name: Tracker::MEMORY[4].0, bytes: Tracker::MEMORY[4].1 },
                Component { name: "window BA (f32)", bytes: core::mem::size_of::<WindowBa>() },
            ];
            /// Sum of [`COMPONENTS`], bytes.
            pub const STATE_BYTES: usize = total_bytes(COMPONENTS);

            /// The same numbers at run time.
            pub const INFO: PresetInfo = PresetInfo {
                name: $name,
                width: WIDTH,
                height: HEIGHT,
                max_features: MAX_FEATURES,
                levels: LEVELS,
                scale_factor: SCALE_FACTOR,
                window_keyframes: WINDOW_KEYFRAMES,
                max_map_points: MAX_MAP_POINTS,
                max_observations: MAX_OBSERVATIONS,
                costmap_width: COSTMAP_WIDTH,
                costmap_height: COSTMAP_HEIGHT,
                model_arena_bytes: MODEL_ARENA_BYTES,
                ram_budget_bytes: RAM_BUDGET_BYTES,
                stack_reserve_bytes: STACK_RESERVE_BYTES,
                components: COMPONENTS,
            };
        }
    };
}

define_preset!(
    /// 320×240 on a Cortex-M7 with 1 MiB of SRAM.
    ///
    /// Capacities were cut (450 features, 800 map points, from the DESIGN's ~500) so the full
    /// tracker state — both pyramids, ORB with the CNN arena in its region, stereo, map, window
    /// and window BA — fits beside the 64 KiB stack.
    qvga, "qvga",
    width: 320, height: 240, features: 450, window: 4,
    map_points: 800, arena: QVGA_ARENA_BYTES, ram_budget: 1024 * 1024, stack_reserve: 64 * 1024
);
define_preset!(
    /// 640×480 (EuRoC-class cameras) on a Cortex-A board.
    vga, "vga",
    width: 640, height: 480, features: 1200, window: 7,
    map_points: 5000, arena: VGA_ARENA_BYTES, ram_budget: 0, stack_reserve: 256 * 1024
);
define_preset!(
    /// 1241×376 (KITTI) on a Cortex-A board.
    kitti, "kitti",
    width: 1241, height: 376, features: 2000, window: 10,
    map_points: 10000, arena: KITTI_ARENA_BYTES, ram_budget: 0, stack_reserve: 256 * 1024
);

/// Every preset, smallest first.
pub const ALL: &[&PresetInfo] = &[&qvga::INFO, &vga::INFO, &kitti::INFO];

// The Cortex-M7 preset must fit its SRAM with the stack reserve to spare.
const _: () = assert!(qvga::STATE_BYTES + qvga::STACK_RESERVE_BYTES <= qvga::RAM_BUDGET_BYTES);

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn lookup_and_limits() {
        assert_eq!(PresetInfo::by_name("QVGA").map(|p| p.width), Some(320));
        assert!(PresetInfo::by_name("nope").is_none());
        assert!(kitti::INFO.accepts(1226, 370));
        assert!(!qvga::INFO.accepts(321, 240));
        assert_eq!(kitti::COSTMAP_WIDTH, 156);
        assert_eq!(qvga::INFO.state_bytes(), qvga::STATE_BYTES);
    }

    #[test]
    fn orb_region_holds_the_arena() {
        use std::boxed::Box;
        assert!(qvga::SHARED_REGION_BYTES >= qvga::MODEL_ARENA_BYTES.max(qvga::PIXELS));
        assert!(vga::SHARED_REGION_BYTES >= vga::MODEL_ARENA_BYTES.max(vga::PIXELS));
        assert!(kitti::SHARED_REGION_BYTES >= kitti::MODEL_ARENA_BYTES.max(kitti::PIXELS));
        let mut s = Box::new(qvga::OrbScratch::new());
        assert_eq!(s.arena_mut().len(), qvga::SHARED_REGION_BYTES);
        // Listed once, under the shared name.
        assert!(!qvga::COMPONENTS.iter().any(|c| c.name == "model arena"));
        assert_eq!(
            qvga::COMPONENTS
                .iter()
                .filter(|c| c.name.contains("CNN arena"))
                .count(),
            1
        );
    }

    #[test]
    fn tracker_workspace_is_the_listed_components() {
        // The workspace holds exactly the parts listed under their own names (plus a small
        // extraction config), so the audit counts it once.
        use core::mem::size_of;
        let listed = 2 * size_of::<qvga::Pyramid>()
            + 2 * size_of::<qvga::Features>()
            + size_of::<qvga::OrbScratch>()
            + size_of::<qvga::StereoMatches>()
            + size_of::<qvga::StereoScratch>()
            + size_of::<qvga::WindowBa>();
        let ws = size_of::<qvga::TrackerWorkspace>();
        assert!(ws >= listed && ws - listed <= 64, "{ws} vs {listed}");
        let t: usize = qvga::Tracker::MEMORY.iter().map(|c| c.1).sum();
        assert_eq!(t, size_of::<qvga::Tracker>());
    }
}
