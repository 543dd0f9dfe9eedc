//! Costmap inference: the introspection function as an int8 CNN, no heap, fixed arena.
//!
//! A [`Model`] is opened from a `.ivq` blob ([`format`]) by a checked constructor that never
//! panics: it verifies magic, version and checksum, decodes the op list borrowing the weights from
//! the blob, infers every tensor's shape, and plans the activation arena (first fit over tensor
//! lifetimes, see [`Model::arena_bytes`]). [`Model::run_into`] then maps a grey image to a `u8`
//! costmap grid (0 = reliable, 255 = unreliable) that [`crate::costmap::CostmapView`] reads and
//! samples bilinearly at keypoints.
//!
//! Arithmetic (see [`ops`] and [`quant`]): per-output-channel symmetric int8 weights, int8
//! activations with zero points, `i32` accumulation, requantisation by a Q31 multiplier and shift
//! with **one rounding, half up** (ties toward +∞); fused ReLU/ReLU6 as clamps; the residual addition
//! scales both inputs by integer factors and rounds their exact sum once, by a shift, by the
//! same rule; the head is a 256-entry sigmoid table. No
//! float is touched at inference, so the costmap is bit-identical on every target.
//!
//! Invariants: tensor 0 is the `u8` image (zero point 0, scale 1/255, the interchange convention
//! `pixel / 255`), op `i` produces tensor `i + 1`, an op reads only earlier tensors, the last op
//! (and only it) is the sigmoid head, writing a one-channel grid straight to the caller's buffer.
//!
//! Capacity limits: at most [`MAX_OPS`] ops, images up to `u16::MAX` per side, the arena the
//! caller lends (a preset's `MODEL_ARENA_BYTES`; [`Model::parse_for`] checks the plan fits).
//! Kernels: [`ops`] holds the portable reference of each operator, [`fast`] the faster kernels
//! tested bit-identical against them; [`Config::kernels`] chooses. [`fast`]'s entry points run
//! the explicit AVX2 kernels of `avx2` on x86-64 builds with AVX2 (where they cover the layer),
//! the autovectorised wide-SIMD kernels of [`wide`] on other hosts with wide vectors (AArch64)
//! and for the rest, and its own register-lean kernels on the Cortex-M7 ([`wide::ENABLED`]);
//! all are tested against [`ops`].
//! [`Model::run_observed`] calls back after each op (the host benchmark's per-op profile).

#[cfg(all(target_arch = "x86_64", target_feature = "avx2"))]
pub mod avx2;
pub mod fast;
pub mod format;
pub mod ops;
pub mod quant;
pub mod wide;

use crate::image::ImageView;
use crate::preset::PresetInfo;
use format::Op;
use ops::Shape;

/// Most ops a model may have (the reference networks use 20–30).
pub const MAX_OPS: usize = 48;
/// Tensors of a model: the image plus one per op.
pub const MAX_TENSORS: usize = MAX_OPS + 1;

/// Why a model could not be opened or run.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Error {
    /// The blob does not start with `IVQM`.
    BadMagic,
    /// The blob's format version is not [`format::VERSION`].
    UnsupportedVersion(u16),
    /// The checksum does not match the bytes.
    BadChecksum,
    /// The blob ends inside a field.
    Truncated,
    /// A field holds an impossible value.
    Malformed(&'static str),
    /// An op tag this runtime does not know.
    UnknownOp(u32),
    /// More than [`MAX_OPS`] ops.
    TooManyOps(u32),
    /// Op `op` does not fit its input's shape (or reads a tensor it may not).
    ShapeMismatch {
        /// Index of the op.
        op: u16,
        /// What is wrong.
        what: &'static str,
    },
    /// The model lacks the sigmoid head as its last op.
    NoOutput,
    /// The planned arena needs `need` bytes, more than the `have` available.
    ArenaTooSmall {
        /// Bytes the plan needs.
        need: usize,
        /// Bytes available.
        have: usize,
    },
    /// The image is not the model's input size.
    InputSize {
        /// Model input width × height.
        expected: (u16, u16),
        /// Image width × height.
        got: (usize, usize),
    },
    /// The output buffer is smaller than the costmap grid.
    OutputTooSmall {
        /// Cells needed.
        need: usize,
    },
    /// The model's input is not the preset's image size, or its grid is not the preset's.
    PresetMismatch,
}

impl core::fmt::Display for Error {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            Self::BadMagic => write!(f, "not an ivslam model (magic is not IVQM)"),
            Self::UnsupportedVersion(v) => write!(
                f,
                "model format version {v} is not supported (this runtime reads {}; re-export \
                 the model from its ONNX file)",
                format::VERSION
            ),
            Self::BadChecksum => write!(f, "model checksum mismatch (corrupted blob)"),
            Self::Truncated => write!(f, "model blob is truncated"),
            Self::Malformed(w) => write!(f, "malformed model: {w}"),
            Self::UnknownOp(t) => write!(f, "unknown op tag {t}"),
            Self::TooManyOps(n) => write!(f, "model has {n} ops, at most {MAX_OPS} supported"),
            Self::ShapeMismatch { op, what } => write!(f, "shape mismatch at op {op}: {what}"),
            Self::NoOutput => write!(f, "model does not end in the sigmoid costmap head"),
            Self::ArenaTooSmall { need, have } => write!(
                f,
                "activation arena too small: the model needs {need} bytes, {have} available"
            ),
            Self::InputSize { expected, got } => write!(
                f,
                "image is {}x{}, the model takes {}x{}",
                got.0, got.1, expected.0, expected.1
            ),
            Self::OutputTooSmall { need } => {
                write!(f, "costmap buffer smaller than the {need}-cell grid")
            }
            Self::PresetMismatch => {
                write!(f, "model input size or costmap grid is not the preset's")
            }
        }
    }
}

impl core::error::Error for Error {}

/// Which kernels run.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum Kernels {
    /// The portable reference kernels of [`ops`].
    Reference,
    /// The faster kernels of [`fast`] (bit-identical to the reference).
    #[default]
    Fast,
}

/// Configuration of the inference.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub struct Config {
    /// Kernel set (default [`Kernels::Fast`]).
    pub kernels: Kernels,
}

/// Counters of one inference.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub struct Stats {
    /// Multiply-accumulates performed.
    pub macs: u64,
    /// Ops run.
    pub ops: u32,
    /// Arena bytes used.
    pub arena_bytes: usize,
}

/// A checked model borrowing its weights from the blob.
#[derive(Clone, Debug)]
pub struct Model<'a> {
    height: u16,
    width: u16,
    ops: heapless::Vec<Op<'a>, MAX_OPS>,
    shapes: [Shape; MAX_TENSORS],
    offsets: [usize; MAX_TENSORS],
    arena_bytes: usize,
    macs: u64,
}

fn shape_err(op: usize, what: &'static str) -> Error {
    Error::ShapeMismatch {
        op: op as u16,
        what,
    }
}

impl<'a> Model<'a> {
    /// Opens a blob: format, shapes and arena plan checked. Never panics.
    pub fn parse(bytes: &'a [u8]) -> Result<Self, Error> {
        let (h, mut r) = format::open(bytes)?;
        if h.height == 0 || h.width == 0 {
            return Err(Error::Malformed("zero input size"));
        }
        if h.op_count as usize > MAX_OPS {
            return Err(Error::TooManyOps(h.op_count));
        }
        let mut ops = heapless::Vec::new();
        for _ in 0..h.op_count {
            let op = format::next_op(&mut r)?;
            ops.push(op).map_err(|_| Error::TooManyOps(h.op_count))?;
        }
        if r.position() + format::CHECKSUM_BYTES != bytes.len() {
            return Err(Error::Malformed("bytes after the last op"));
        }
        let mut m = Self {
            height: h.height,
            width: h.width,
            ops,
            shapes: [Shape::default(); MAX_TENSORS],
            offsets: [0; MAX_TENSORS],
            arena_bytes: 0,
            macs: 0,
        };
        m.infer_shapes()?;
        m.plan();
        Ok(m)
    }

    /// Opens a blob for a preset: the input must be the preset's image size, the grid the
    /// preset's costmap grid, and the planned arena must fit `MODEL_ARENA_BYTES`.
    pub fn parse_for(bytes: &'a [u8], preset: &PresetInfo) -> Result<Self, Error> {
        let m = Self::parse(bytes)?;
        let (w, h) = (usize::from(m.width), usize::from(m.height));
        let g = m.output_shape();
        if w != preset.width
            || h != preset.height
            || g.w != preset.costmap_width
            || g.h != preset.costmap_height
        {
            return Err(Error::PresetMismatch);
        }
        if m.arena_bytes > preset.model_arena_bytes {
            return Err(Error::ArenaTooSmall {
                need: m.arena_bytes,
                have: preset.model_arena_bytes,
            });
        }
        Ok(m)
    }

    fn infer_shapes(&mut self) -> Result<(), Error> {
        let n = self.ops.len();
        self.shapes[0] = Shape::new(usize::from(self.height), usize::from(self.width), 1);
        let mut macs = 0u64;
        for (i, op) in self.ops.iter().enumerate() {
            let input = |t: u8, allow_image: bool| -> Result<Shape, Error> {
                let t = usize::from(t);
                if t > i {
                    return Err(shape_err(i, "reads a tensor not yet produced"));
                }
                if t == 0 && !allow_image {
                    return Err(shape_err(i, "only conv3x3 may read the u8 image"));
                }
                Ok(self.shapes[t])
            };
            let last = i + 1 == n;
            let (s, op_macs) = match op {
                Op::Conv3x3 {
                    input: t,
                    cout,
                    layer,
                } => {
                    let s = input(*t, true)?;
                    if *t == 0 && layer.in_zp != 0 {
                        return Err(shape_err(i, "the image's zero point is 0"));
                    }
                    let cout = usize::from(*cout);
                    let per_px = 9 * s.c as u64 * cout as u64;
                    check_layer(i, layer, per_px, cout)?;
                    let o = s.strided(layer.stride, cout);
                    (o, pixels(o).saturating_mul(per_px))
                }
                Op::Depthwise3x3 { input: t, layer } => {
                    let s = input(*t, false)?;
                    check_layer(i, layer, 9 * s.c as u64, s.c)?;
                    let o = s.strided(layer.stride, s.c);
                    (o, pixels(o).saturating_mul(9 * s.c as u64))
                }
                Op::Pointwise {
                    input: t,
                    cout,
                    layer,
                } => {
                    let s = input(*t, false)?;
                    let cout = usize::from(*cout);
                    if layer.stride != 1 {
                        return Err(shape_err(i, "pointwise stride must be 1"));
                    }
                    let per_px = s.c as u64 * cout as u64;
                    check_layer(i, layer, per_px, cout)?;
                    let o = Shape::new(s.h, s.w, cout);
                    (o, pixels(o).saturating_mul(per_px))
                }
                Op::Add { a, b, .. } => {
                    let (sa, sb) = (input(*a, false)?, input(*b, false)?);
                    if sa != sb {
                        return Err(shape_err(i, "add inputs differ in shape"));
                    }
                    (sa, 0)
                }
                Op::Sigmoid { input: t, .. } => {
                    let s = input(*t, false)?;
                    if !last {
                        return Err(shape_err(i, "sigmoid head before the last op"));
                    }
                    if s.c != 1 {
                        return Err(shape_err(i, "sigmoid head input must have one channel"));
                    }
                    (s, 0)
                }
            };
            if last && !matches!(op, Op::Sigmoid { .. }) {
                return Err(Error::NoOutput);
            }
            if s.len().is_none() {
                return Err(shape_err(i, "tensor too large"));
            }
            self.shapes[i + 1] = s;
            macs = macs.saturating_add(op_macs);
        }
        if n == 0 {
            return Err(Error::NoOutput);
        }
        self.macs = macs;
        Ok(())
    }

    /// Arena plan, greedy by size over lifetimes (the strategy of TFLite Micro's greedy
    /// planner): tensor `t` (produced by op `t − 1`) lives until its last reader. An `Add`
    /// whose skip input `a` dies at that add writes in place over `a` (elementwise, so safe);
    /// such chains share one buffer whose lifetime is the union, which keeps the skip tensor of
    /// consecutive inverted residual blocks at one offset. Buffers are placed largest first
    /// (ties: lower tensor id first, a total order) at the lowest offset that overlaps no
    /// already placed buffer alive at the same time. The image and the head's output are not in
    /// the arena. Deterministic; `O(n³)` for `n ≤ MAX_TENSORS`.
    #[allow(clippy::needless_range_loop)] // t, u index several per-tensor tables together
    fn plan(&mut self) {
        let n = self.ops.len();
        let mut last_use = [0usize; MAX_TENSORS];
        for (i, op) in self.ops.iter().enumerate() {
            for t in op_inputs(op).into_iter().flatten() {
                last_use[usize::from(t)] = i;
            }
        }
        // Buffer of each tensor (its own id, or the in-place chain's root) and each root's
        // lifetime [born, dies] and size.
        let mut root = [0usize; MAX_TENSORS];
        let mut born = [0usize; MAX_TENSORS];
        let mut dies = [0usize; MAX_TENSORS];
        let mut size = [0usize; MAX_TENSORS];
        for t in 1..n {
            root[t] = match self.in_place_input(t, &last_use) {
                Some(a) => root[a],
                None => t,
            };
            let r = root[t];
            if r == t {
                born[t] = t - 1;
                size[t] = self.shapes[t].len().unwrap_or(usize::MAX);
            }
            dies[r] = dies[r].max(last_use[t].max(t - 1));
        }
        // Roots in placement order: size descending, then id ascending (insertion sort).
        let mut order = [0usize; MAX_TENSORS];
        let mut m = 0;
        for t in 1..n {
            if root[t] != t {
                continue;
            }
            let mut j = m;
            while j > 0 && (size[order[j - 1]] < size[t]) {
                order[j] = order[j - 1];
                j -= 1;
            }
            order[j] = t;
            m += 1;
        }
        let mut placed = [false; MAX_TENSORS];
        let mut end = 0usize;
        for k in 0..m {
            let t = order[k];
            let conflicts = |u: usize| placed[u] && born[u] <= dies[t] && born[t] <= dies[u];
            // Candidates: 0 and the end of every conflicting buffer; take the lowest that fits.
            let mut best = usize::MAX;
            for c in 0..=n {
                let off = if c == 0 {
                    0
                } else if c < n && conflicts(c) {
                    self.offsets[c].saturating_add(size[c])
                } else {
                    continue;
                };
                if off >= best {
                    continue;
                }
                let fits = (1..n).all(|u| {
                    !conflicts(u)
                        || off.saturating_add(size[t]) <= self.offsets[u]
                        || self.offsets[u].saturating_add(size[u]) <= off
                });
                if fits {
                    best = off;
                }
            }
            self.offsets[t] = best;
            placed[t] = true;
            end = end.max(best.saturating_add(size[t]));
        }
        for t in 1..n {
            self.offsets[t] = self.offsets[root[t]];
        }
        self.arena_bytes = end;
    }

    /// The tensor whose storage tensor `t` reuses: the skip input of an `Add` that is its last
    /// reader (and not also its other input).
    fn in_place_input(&self, t: usize, last_use: &[usize; MAX_TENSORS]) -> Option<usize> {
        match self.ops.get(t - 1)? {
            Op::Add { a, b, .. } if a != b && *a != 0 && last_use[usize::from(*a)] == t - 1 => {
                Some(usize::from(*a))
            }
            _ => None,
        }
    }

    /// Model input width, px.
    pub fn width(&self) -> u16 {
        self.width
    }
    /// Model input height, px.
    pub fn height(&self) -> u16 {
        self.height
    }
    /// The ops, in execution order.
    pub fn ops(&self) -> &[Op<'a>] {
        &self.ops
    }
    /// Shape of tensor `t` (0 = image), if it exists.
    pub fn tensor_shape(&self, t: usize) -> Option<Shape> {
        (t <= self.ops.len()).then(|| self.shapes[t])
    }
    /// The costmap grid: `⌈h/8⌉ × ⌈w/8⌉ × 1` for the reference networks.
    pub fn output_shape(&self) -> Shape {
        self.shapes[self.ops.len()]
    }
    /// Bytes of activation arena the plan needs.
    pub fn arena_bytes(&self) -> usize {
        self.arena_bytes
    }
    /// Multiply-accumulates of one inference.
    pub fn macs(&self) -> u64 {
        self.macs
    }

    /// Runs the network on `image` (exactly the model's input size) into `out` (at least the
    /// grid's cells, row-major), using `arena` (at least [`Self::arena_bytes`]).
    pub fn run_into(
        &self,
        image: &ImageView<'_>,
        arena: &mut [i8],
        out: &mut [u8],
        config: &Config,
    ) -> Result<Stats, Error> {
        self.run_observed(image, arena, out, config, &mut |_| {})
    }

    /// [`Self::run_into`], calling `after_op(i)` once op `i` has run (a profiler's hook: the
    /// host benchmark timestamps each op with it; the core itself never reads a clock). A
    /// residual add fused into the projection before it (fast kernels on x86-64 with AVX2) is
    /// reported right after that projection, which then carries both ops' time.
    pub fn run_observed(
        &self,
        image: &ImageView<'_>,
        arena: &mut [i8],
        out: &mut [u8],
        config: &Config,
        after_op: &mut dyn FnMut(usize),
    ) -> Result<Stats, Error> {
        if image.width() != usize::from(self.width) || image.height() != usize::from(self.height) {
            return Err(Error::InputSize {
                expected: (self.width, self.height),
                got: (image.width(), image.height()),
            });
        }
        if arena.len() < self.arena_bytes {
            return Err(Error::ArenaTooSmall {
                need: self.arena_bytes,
                have: arena.len(),
            });
        }
        let grid = self.output_shape().len().unwrap_or(usize::MAX);
        if out.len() < grid {
            return Err(Error::OutputTooSmall { need: grid });
        }
        let fast = config.kernels == Kernels::Fast;
        let kerr = |i: usize| shape_err(i, "kernel rejected its buffers");
        // Set when op `i` also computed op `i + 1` (a residual add fused into its projection).
        let mut fused = false;
        for (i, op) in self.ops.iter().enumerate() {
            if core::mem::take(&mut fused) {
                after_op(i);
                continue;
            }
            let t_out = i + 1;
            let (o_off, o_end) = self.range(t_out);
            match op {
                Op::Conv3x3 { input, cout, layer } => {
                    let cout = usize::from(*cout);
                    if *input == 0 {
                        let dst = arena.get_mut(o_off..o_end).ok_or_else(|| kerr(i))?;
                        let px = image.data();
                        let s = self.shapes[0];
                        if fast {
                            fast::conv3x3_image(px, image.stride(), s, dst, cout, layer)
                        } else {
                            ops::conv3x3(px, image.stride(), s, dst, cout, layer)
                        }
                        .map_err(|_| kerr(i))?;
                    } else {
                        let t = usize::from(*input);
                        let s = self.shapes[t];
                        let (src, dst) = self.split(arena, t, t_out).ok_or_else(|| kerr(i))?;
                        if fast {
                            fast::conv3x3(src, s.w * s.c, s, dst, cout, layer)
                        } else {
                            ops::conv3x3(src, s.w * s.c, s, dst, cout, layer)
                        }
                        .map_err(|_| kerr(i))?;
                    }
                }
                Op::Depthwise3x3 { input, layer } => {
                    let t = usize::from(*input);
                    let s = self.shapes[t];
                    let (src, dst) = self.split(arena, t, t_out).ok_or_else(|| kerr(i))?;
                    if fast {
                        fast::depthwise3x3(src, s, dst, layer)
                    } else {
                        ops::depthwise3x3(src, s, dst, layer)
                    }
                    .map_err(|_| kerr(i))?;
                }
                Op::Pointwise { input, cout, layer } => {
                    let t = usize::from(*input);
                    let s = self.shapes[t];
                    // The next op adds this output to a skip input in place: one pass if a
                    // fused kernel covers it (same bytes as the two ops in turn).
                    if let Some((ta, quant)) = self.fusable_add(i).filter(|_| fast) {
                        if let Some((src, acc)) = self.split(arena, t, ta) {
                            let cout = usize::from(*cout);
                            if let Some(r) = fast::pointwise_add(src, s, acc, cout, layer, quant) {
                                r.map_err(|_| kerr(i))?;
                                fused = true;
                                after_op(i);
                                continue;
                            }
                        }
                    }
                    let (src, dst) = self.split(arena, t, t_out).ok_or_else(|| kerr(i))?;
                    if fast {
                        fast::pointwise(src, s, dst, usize::from(*cout), layer)
                    } else {
                        ops::pointwise(src, s, dst, usize::from(*cout), layer)
                    }
                    .map_err(|_| kerr(i))?;
                }
                Op::Add { a, b, quant } => {
                    let (ta, tb) = (usize::from(*a), usize::from(*b));
                    if self.range(ta) == self.range(t_out) {
                        let (sb, acc) = self.split(arena, tb, t_out).ok_or_else(|| kerr(i))?;
                        if fast {
                            fast::add_in_place(acc, sb, quant)
                        } else {
                            ops::add_in_place(acc, sb, quant)
                        }
                        .map_err(|_| kerr(i))?;
                    } else {
                        let (sa, sb, dst) =
                            self.split3(arena, ta, tb, t_out).ok_or_else(|| kerr(i))?;
                        if fast {
                            fast::add(sa, sb, dst, quant)
                        } else {
                            ops::add(sa, sb, dst, quant)
                        }
                        .map_err(|_| kerr(i))?;
                    }
                }
                Op::Sigmoid { input, table } => {
                    let t = usize::from(*input);
                    let (off, end) = self.range(t);
                    let src = arena.get(off..end).ok_or_else(|| kerr(i))?;
                    let dst = out.get_mut(..end - off).ok_or_else(|| kerr(i))?;
                    ops::lut(src, table, dst).map_err(|_| kerr(i))?;
                }
            }
            after_op(i);
        }
        Ok(Stats {
            macs: self.macs,
            ops: self.ops.len() as u32,
            arena_bytes: self.arena_bytes,
        })
    }

    /// The skip tensor and quantisation of op `i + 1` when it is a residual add that can be
    /// fused into projection `i` (where [`fast::FUSED_PROJECTION_ADD`]): it adds op `i`'s
    /// output to a skip input in place over that input, and no later op reads op `i`'s output,
    /// which the fused kernel never writes.
    fn fusable_add(&self, i: usize) -> Option<(usize, &ops::AddQuant)> {
        if !fast::FUSED_PROJECTION_ADD {
            return None;
        }
        let Some(Op::Add { a, b, quant }) = self.ops.get(i + 1) else {
            return None;
        };
        let (t_out, ta) = (i + 1, usize::from(*a));
        let read_later = (self.ops.get(i + 2..).unwrap_or(&[]).iter())
            .any(|o| op_inputs(o).contains(&Some(t_out as u8)));
        (usize::from(*b) == t_out
            && ta != t_out
            && !read_later
            && self.range(ta) == self.range(t_out + 1))
        .then_some((ta, quant))
    }

    fn range(&self, t: usize) -> (usize, usize) {
        let o = self.offsets[t];
        (
            o,
            o.saturating_add(self.shapes[t].len().unwrap_or(usize::MAX)),
        )
    }

    /// Tensor `src` read-only and tensor `dst` writable (disjoint by the plan).
    fn split<'b>(
        &self,
        arena: &'b mut [i8],
        src: usize,
        dst: usize,
    ) -> Option<(&'b [i8], &'b mut [i8])> {
        let (s0, s1) = self.range(src);
        let (d0, d1) = self.range(dst);
        if arena.len() < s1.max(d1) {
            return None;
        }
        if s1 <= d0 {
            let (lo, hi) = arena.split_at_mut(d0);
            Some((&lo[s0..s1], &mut hi[..d1 - d0]))
        } else if d1 <= s0 {
            let (lo, hi) = arena.split_at_mut(s0);
            Some((&hi[..s1 - s0], &mut lo[d0..d1]))
        } else {
            None
        }
    }

    /// Two read-only tensors and a writable one.
    fn split3<'b>(
        &self,
        arena: &'b mut [i8],
        a: usize,
        b: usize,
        dst: usize,
    ) -> Option<(&'b [i8], &'b [i8], &'b mut [i8])> {
        let (d0, d1) = self.range(dst);
        let (a0, a1) = self.range(a);
        let (b0, b1) = self.range(b);
        let overlaps = |x0: usize, x1: usize| x0 < d1 && d0 < x1;
        if overlaps(a0, a1) || overlaps(b0, b1) || arena.len() < d1.max(a1).max(b1) {
            return None;
        }
        let (lo, rest) = arena.split_at_mut(d0);
        let (dst_s, hi) = rest.split_at_mut(d1 - d0);
        let pick = |x0: usize, x1: usize| -> &'b [i8] {
            if x1 <= d0 {
                &lo[x0..x1]
            } else {
                &hi[x0 - d1..x1 - d1]
            }
        };
        // `pick` borrows `lo`/`hi` immutably; both reads may alias each other, never `dst`.
        let (sa, sb) = (pick(a0, a1), pick(b0, b1));
        Some((sa, sb, dst_s))
    }
}

fn pixels(s: Shape) -> u64 {
    s.h as u64 * s.w as u64
}

fn check_layer(i: usize, l: &ops::Layer<'_>, weights: u64, cout: usize) -> Result<(), Error> {
    if cout == 0 {
        return Err(shape_err(i, "zero output channels"));
    }
    if l.stride != 1 && l.stride != 2 {
        return Err(shape_err(i, "stride must be 1 or 2"));
    }
    if l.weights.len() as u64 != weights {
        return Err(shape_err(i, "weight count does not match the shapes"));
    }
    if l.channels.len() != cout {
        return Err(shape_err(i, "channel table does not match the shapes"));
    }
    Ok(())
}

fn op_inputs(op: &Op<'_>) -> [Option<u8>; 2] {
    match op {
        Op::Conv3x3 { input, .. }
        | Op::Depthwise3x3 { input, .. }
        | Op::Pointwise { input, .. }
        | Op::Sigmoid { input, .. } => [Some(*input), None],
        Op::Add { a, b, .. } => [Some(*a), Some(*b)],
    }
}

#[cfg(test)]
mod tests;
