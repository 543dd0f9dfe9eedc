//! The float graph the exporter works on, the reference networks, and ONNX in both directions.
//!
//! A [`Graph`] is the subset of ONNX the core runs: 3×3 convolutions (full or depthwise, stride 1
//! or 2, pads 1), 1×1 convolutions, each optionally followed by ReLU or ReLU6 (ONNX `Relu`,
//! `Clip(0, 6)`), residual `Add`, and a final `Sigmoid`. Tensor 0 is the image (`[1, 1, H, W]`,
//! pixel / 255); node `i` produces tensor `i + 1` (after its fused activation).
//!
//! [`reference()`] builds the MobileNetV2-style reference network of a preset with seeded weights;
//! [`Graph::to_onnx_with`] writes it as an ONNX `ModelProto` ([`Graph::to_onnx_bytes`] as bytes); [`Graph::from_onnx`] reads an ONNX model
//! back, rejecting any node the core cannot run with an error naming the node and its op.

use anyhow::{anyhow, bail, ensure, Context, Result};
use ivslam_core::rng::Rng;
use prost::Message;
use std::collections::BTreeMap;
use tract_onnx::pb;

/// ONNX opset the generator declares.
pub const OPSET: i64 = 13;
/// Name of the graph input.
pub const INPUT_NAME: &str = "image";
/// Name of the graph output.
pub const OUTPUT_NAME: &str = "cost";

/// A fused activation.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Act {
    /// Linear.
    None,
    /// max(0, x).
    Relu,
    /// min(max(0, x), 6).
    Relu6,
}

/// Kind of a convolution.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ConvKind {
    /// 3×3, all input channels.
    Full3x3,
    /// 3×3, one filter per channel (ONNX `group = C`).
    Depthwise3x3,
    /// 1×1.
    Pointwise,
}

/// A convolution with its fused activation.
#[derive(Clone, Debug)]
pub struct Conv {
    /// Kind.
    pub kind: ConvKind,
    /// Input tensor.
    pub input: usize,
    /// Stride (1 or 2; 1 for pointwise).
    pub stride: usize,
    /// Input channels.
    pub cin: usize,
    /// Output channels.
    pub cout: usize,
    /// Weights in ONNX layout `[cout][cin / group][kh][kw]`.
    pub weights: Vec<f32>,
    /// Bias, `cout`.
    pub bias: Vec<f32>,
    /// Fused activation.
    pub act: Act,
}

/// A node of the graph.
#[derive(Clone, Debug)]
pub enum Node {
    /// Convolution.
    Conv(Conv),
    /// `a + b`.
    Add {
        /// Skip input.
        a: usize,
        /// Other input.
        b: usize,
    },
    /// The head: sigmoid of a one-channel tensor.
    Sigmoid {
        /// Input tensor.
        input: usize,
    },
}

/// A float graph.
#[derive(Clone, Debug)]
pub struct Graph {
    /// Input height, px.
    pub height: usize,
    /// Input width, px.
    pub width: usize,
    /// Nodes in execution order.
    pub nodes: Vec<Node>,
    /// ONNX name of each tensor (index 0 = the input), after fused activations.
    pub names: Vec<String>,
}

/// Channels of tensor `t`.
pub fn channels(g: &Graph, t: usize) -> usize {
    if t == 0 {
        return 1;
    }
    match &g.nodes[t - 1] {
        Node::Conv(c) => c.cout,
        Node::Add { a, .. } => channels(g, *a),
        Node::Sigmoid { input } => channels(g, *input),
    }
}

/// The reference network's shape parameters.
#[derive(Clone, Copy, Debug)]
pub struct Arch {
    /// Stem output channels.
    pub stem: usize,
    /// Channels after the second downsampling.
    pub stage2: usize,
    /// Channels of the stride-8 trunk.
    pub trunk: usize,
    /// Expansion factor of the inverted residual blocks.
    pub expand: usize,
    /// Inverted residual blocks at stride 8.
    pub blocks: usize,
    /// Decoder channels.
    pub decoder: usize,
}

/// The reference architecture (all presets): see `models/README.md`.
pub const REFERENCE_ARCH: Arch = Arch {
    stem: 4,
    stage2: 16,
    trunk: 16,
    expand: 3,
    blocks: 3,
    decoder: 8,
};

struct Builder<'r> {
    g: Graph,
    rng: &'r mut Rng,
}

impl Builder<'_> {
    fn conv(
        &mut self,
        kind: ConvKind,
        input: usize,
        stride: usize,
        cout: usize,
        act: Act,
        gain: f32,
    ) -> usize {
        let cin = channels(&self.g, input);
        let (per_out, cout) = match kind {
            ConvKind::Full3x3 => (9 * cin, cout),
            ConvKind::Depthwise3x3 => (9, cin),
            ConvKind::Pointwise => (cin, cout),
        };
        // He-style initialisation: std = gain · sqrt(2 / fan_in).
        let std = gain * (2.0 / per_out as f32).sqrt();
        let weights = (0..per_out * cout)
            .map(|_| self.rng.normal() as f32 * std)
            .collect();
        let bias = (0..cout)
            .map(|_| self.rng.uniform(-0.05, 0.05) as f32)
            .collect();
        let t = self.g.nodes.len() + 1;
        self.g.nodes.push(Node::Conv(Conv {
            kind,
            input,
            stride,
            cin,
            cout,
            weights,
            bias,
            act,
        }));
        self.g.names.push(format!("t{t}"));
        t
    }
    fn add(&mut self, a: usize, b: usize) -> usize {
        let t = self.g.nodes.len() + 1;
        self.g.nodes.push(Node::Add { a, b });
        self.g.names.push(format!("t{t}"));
        t
    }
}

/// The reference network for a `height × width` input with weights from `seed`.
///
/// Stem conv 3×3 s2 (ReLU6) → depthwise s2 → pointwise (ReLU6) → depthwise s2 → pointwise
/// (linear, the stride-8 trunk) → `blocks` inverted residuals (expand 1×1 ReLU6, depthwise 3×3
/// ReLU6, project 1×1 linear, add) → decoder 1×1 (ReLU6) → conv 3×3 to one channel → sigmoid.
pub fn reference(height: usize, width: usize, seed: u64) -> Graph {
    let a = REFERENCE_ARCH;
    let mut rng = Rng::new(seed);
    let mut b = Builder {
        g: Graph {
            height,
            width,
            nodes: Vec::new(),
            names: vec![INPUT_NAME.to_string()],
        },
        rng: &mut rng,
    };
    use ConvKind::*;
    let t = b.conv(Full3x3, 0, 2, a.stem, Act::Relu6, 1.0);
    let t = b.conv(Depthwise3x3, t, 2, 0, Act::Relu6, 1.0);
    let t = b.conv(Pointwise, t, 1, a.stage2, Act::Relu6, 1.0);
    let t = b.conv(Depthwise3x3, t, 2, 0, Act::Relu6, 1.0);
    let mut x = b.conv(Pointwise, t, 1, a.trunk, Act::None, 0.7);
    for _ in 0..a.blocks {
        let e = b.conv(Pointwise, x, 1, a.trunk * a.expand, Act::Relu6, 1.0);
        let d = b.conv(Depthwise3x3, e, 1, 0, Act::Relu6, 1.0);
        let p = b.conv(Pointwise, d, 1, a.trunk, Act::None, 0.5);
        x = b.add(x, p);
    }
    let t = b.conv(Pointwise, x, 1, a.decoder, Act::Relu6, 1.0);
    let t = b.conv(Full3x3, t, 1, 1, Act::None, 3.0);
    b.g.nodes.push(Node::Sigmoid { input: t });
    b.g.names.push(OUTPUT_NAME.to_string());
    b.g
}

fn attr_ints(name: &str, v: &[i64]) -> pb::AttributeProto {
    pb::AttributeProto {
        name: name.into(),
        r#type: pb::attribute_proto::AttributeType::Ints as i32,
        ints: v.to_vec(),
        ..Default::default()
    }
}

fn attr_int(name: &str, v: i64) -> pb::AttributeProto {
    pb::AttributeProto {
        name: name.into(),
        r#type: pb::attribute_proto::AttributeType::Int as i32,
        i: v,
        ..Default::default()
    }
}

fn tensor(name: &str, dims: &[i64], data: &[f32]) -> pb::TensorProto {
    pb::TensorProto {
        name: name.into(),
        dims: dims.to_vec(),
        data_type: pb::tensor_proto::DataType::Float as i32,
        raw_data: data.iter().flat_map(|v| v.to_le_bytes()).collect(),
        ..Default::default()
    }
}

fn value_info(name: &str, dims: &[i64]) -> pb::ValueInfoProto {
    use pb::tensor_shape_proto::{dimension::Value, Dimension};
    pb::ValueInfoProto {
        name: name.into(),
        r#type: Some(pb::TypeProto {
            value: Some(pb::type_proto::Value::TensorType(pb::type_proto::Tensor {
                elem_type: pb::tensor_proto::DataType::Float as i32,
                shape: Some(pb::TensorShapeProto {
                    dim: dims
                        .iter()
                        .map(|&d| Dimension {
                            value: Some(Value::DimValue(d)),
                            ..Default::default()
                        })
                        .collect(),
                }),
            })),
            ..Default::default()
        }),
        ..Default::default()
    }
}

/// An extra node to append (for tests of the importer's error paths): `(op_type, name)`
/// applied to the graph output as a unary op.
pub type ExtraNode<'a> = (&'a str, &'a str);

impl Graph {
    /// Output grid size `(h, w)`: `⌈H/8⌉ × ⌈W/8⌉` for the reference networks.
    pub fn output_hw(&self) -> (usize, usize) {
        let mut hw = vec![(self.height, self.width)];
        for n in &self.nodes {
            let next = match n {
                Node::Conv(c) => {
                    let (h, w) = hw[c.input];
                    (h.div_ceil(c.stride), w.div_ceil(c.stride))
                }
                Node::Add { a, .. } => hw[*a],
                Node::Sigmoid { input } => hw[*input],
            };
            hw.push(next);
        }
        hw[hw.len() - 1]
    }

    /// Multiply-accumulates of one float inference.
    pub fn macs(&self) -> u64 {
        let mut hw = vec![(self.height, self.width)];
        let mut macs = 0u64;
        for n in &self.nodes {
            let next = match n {
                Node::Conv(c) => {
                    let (h, w) = hw[c.input];
                    let o = (h.div_ceil(c.stride), w.div_ceil(c.stride));
                    let per = match c.kind {
                        ConvKind::Full3x3 => 9 * c.cin * c.cout,
                        ConvKind::Depthwise3x3 => 9 * c.cin,
                        ConvKind::Pointwise => c.cin * c.cout,
                    };
                    macs += (o.0 * o.1 * per) as u64;
                    o
                }
                Node::Add { a, .. } => hw[*a],
                Node::Sigmoid { input } => hw[*input],
            };
            hw.push(next);
        }
        macs
    }

    /// The graph as an ONNX model (opset [`OPSET`]), with `extra` unary nodes appended after
    /// the sigmoid (used to build models the core must refuse).
    pub fn to_onnx_with(&self, extra: &[ExtraNode<'_>]) -> pb::ModelProto {
        let mut nodes = Vec::new();
        let mut inits = Vec::new();
        for (i, n) in self.nodes.iter().enumerate() {
            let out = self.names[i + 1].clone();
            match n {
                Node::Conv(c) => {
                    let (k, group) = match c.kind {
                        ConvKind::Full3x3 => (3, 1),
                        ConvKind::Depthwise3x3 => (3, c.cin),
                        ConvKind::Pointwise => (1, 1),
                    };
                    let wname = format!("w{}", i + 1);
                    let bname = format!("b{}", i + 1);
                    inits.push(tensor(
                        &wname,
                        &[c.cout as i64, (c.cin / group) as i64, k, k],
                        &c.weights,
                    ));
                    inits.push(tensor(&bname, &[c.cout as i64], &c.bias));
                    let pad = if k == 3 { 1 } else { 0 };
                    let conv_out = if c.act == Act::None {
                        out.clone()
                    } else {
                        format!("{out}_pre")
                    };
                    nodes.push(pb::NodeProto {
                        name: format!("conv{}", i + 1),
                        op_type: "Conv".into(),
                        input: vec![self.names[c.input].clone(), wname, bname],
                        output: vec![conv_out.clone()],
                        attribute: vec![
                            attr_ints("kernel_shape", &[k, k]),
                            attr_ints("strides", &[c.stride as i64; 2]),
                            attr_ints("pads", &[pad; 4]),
                            attr_ints("dilations", &[1, 1]),
                            attr_int("group", group as i64),
                        ],
                        ..Default::default()
                    });
                    match c.act {
                        Act::None => {}
                        Act::Relu => nodes.push(pb::NodeProto {
                            name: format!("relu{}", i + 1),
                            op_type: "Relu".into(),
                            input: vec![conv_out],
                            output: vec![out],
                            ..Default::default()
                        }),
                        Act::Relu6 => {
                            let (lo, hi) = (format!("zero{}", i + 1), format!("six{}", i + 1));
                            inits.push(tensor(&lo, &[], &[0.0]));
                            inits.push(tensor(&hi, &[], &[6.0]));
                            nodes.push(pb::NodeProto {
                                name: format!("relu6_{}", i + 1),
                                op_type: "Clip".into(),
                                input: vec![conv_out, lo, hi],
                                output: vec![out],
                                ..Default::default()
                            });
                        }
                    }
                }
                Node::Add { a, b } => nodes.push(pb::NodeProto {
                    name: format!("add{}", i + 1),
                    op_type: "Add".into(),
                    input: vec![self.names[*a].clone(), self.names[*b].clone()],
                    output: vec![out],
                    ..Default::default()
                }),
                Node::Sigmoid { input } => nodes.push(pb::NodeProto {
                    name: "head".into(),
                    op_type: "Sigmoid".into(),
                    input: vec![self.names[*input].clone()],
                    output: vec![out],
                    ..Default::default()
                }),
            }
        }
        let mut output = self.names[self.names.len() - 1].clone();
        for (op, name) in extra {
            let o = format!("{output}_{name}");
            nodes.push(pb::NodeProto {
                name: (*name).into(),
                op_type: (*op).into(),
                input: vec![output],
                output: vec![o.clone()],
                ..Default::default()
            });
            output = o;
        }
        let (gh, gw) = self.output_hw();
        pb::ModelProto {
            ir_version: 7,
            producer_name: "ivslam".into(),
            opset_import: vec![pb::OperatorSetIdProto {
                domain: String::new(),
                version: OPSET,
            }],
            graph: Some(pb::GraphProto {
                name: "ivslam_costmap".into(),
                node: nodes,
                initializer: inits,
                input: vec![value_info(
                    INPUT_NAME,
                    &[1, 1, self.height as i64, self.width as i64],
                )],
                output: vec![value_info(&output, &[1, 1, gh as i64, gw as i64])],
                ..Default::default()
            }),
            ..Default::default()
        }
    }

    /// The graph as ONNX bytes.
    pub fn to_onnx_bytes(&self) -> Vec<u8> {
        self.to_onnx_with(&[]).encode_to_vec()
    }

    /// Reads an ONNX model into a graph. Every node is checked; the first one the core cannot
    /// run is an error naming the node and its op (and why).
    pub fn from_onnx(model: &pb::ModelProto) -> Result<Graph> {
        let g = model.graph.as_ref().context("ONNX model has no graph")?;
        let inits: BTreeMap<&str, &pb::TensorProto> =
            g.initializer.iter().map(|t| (t.name.as_str(), t)).collect();
        let real_inputs: Vec<_> = g
            .input
            .iter()
            .filter(|i| !inits.contains_key(i.name.as_str()))
            .collect();
        ensure!(
            real_inputs.len() == 1,
            "the model must have one input [1, 1, H, W], it has {}",
            real_inputs.len()
        );
        let input = real_inputs[0];
        let dims = input_dims(input)?;
        ensure!(
            dims.len() == 4 && dims[0] == 1 && dims[1] == 1 && dims[2] > 0 && dims[3] > 0,
            "input '{}' must be [1, 1, H, W] with fixed H and W, it is {dims:?}",
            input.name
        );
        let mut out = Graph {
            height: dims[2] as usize,
            width: dims[3] as usize,
            nodes: Vec::new(),
            names: vec![input.name.clone()],
        };
        let mut tensor_of: BTreeMap<String, usize> = BTreeMap::new();
        tensor_of.insert(input.name.clone(), 0);
        // Consumers per tensor name, to check that a fused activation is the conv's only reader.
        let mut readers: BTreeMap<&str, usize> = BTreeMap::new();
        for n in &g.node {
            for i in &n.input {
                *readers.entry(i.as_str()).or_default() += 1;
            }
        }
        let lookup = |tensor_of: &BTreeMap<String, usize>, n: &pb::NodeProto, name: &str| {
            tensor_of.get(name).copied().ok_or_else(|| {
                anyhow!(
                    "node '{}' (op '{}'): input '{name}' is not produced by a supported node",
                    n.name,
                    n.op_type
                )
            })
        };
        let mut pending_act: Option<usize> = None; // index into out.nodes of a conv awaiting act
        for n in &g.node {
            let what = |msg: String| anyhow!("node '{}' (op '{}'): {msg}", n.name, n.op_type);
            ensure!(
                n.domain.is_empty() || n.domain == "ai.onnx",
                what(format!("domain '{}' is not supported", n.domain))
            );
            match n.op_type.as_str() {
                "Conv" => {
                    let x = lookup(
                        &tensor_of,
                        n,
                        n.input.first().map(String::as_str).unwrap_or(""),
                    )?;
                    let w = n
                        .input
                        .get(1)
                        .and_then(|w| inits.get(w.as_str()))
                        .ok_or_else(|| what("weights must be an initializer".into()))?;
                    let wd = floats(w).map_err(|e| what(format!("{e:#}")))?;
                    ensure!(w.dims.len() == 4, what("weights must be 4-D".into()));
                    let (cout, cpg, kh, kw) =
                        (w.dims[0] as usize, w.dims[1] as usize, w.dims[2], w.dims[3]);
                    let bias = match n.input.get(2).filter(|s| !s.is_empty()) {
                        Some(b) => floats(
                            inits
                                .get(b.as_str())
                                .ok_or_else(|| what("bias must be an initializer".into()))?,
                        )
                        .map_err(|e| what(format!("{e:#}")))?,
                        None => vec![0.0; cout],
                    };
                    ensure!(
                        bias.len() == cout,
                        what("bias length differs from output channels".into())
                    );
                    let attr_ints = |name: &str| -> Option<Vec<i64>> {
                        n.attribute
                            .iter()
                            .find(|a| a.name == name)
                            .map(|a| a.ints.clone())
                    };
                    let group = n
                        .attribute
                        .iter()
                        .find(|a| a.name == "group")
                        .map(|a| a.i)
                        .unwrap_or(1) as usize;
                    let strides = attr_ints("strides").unwrap_or(vec![1, 1]);
                    let pads = attr_ints("pads").unwrap_or(vec![0, 0, 0, 0]);
                    let dil = attr_ints("dilations").unwrap_or(vec![1, 1]);
                    if let Some(a) = n.attribute.iter().find(|a| a.name == "auto_pad") {
                        let s = String::from_utf8_lossy(&a.s);
                        ensure!(
                            s == "NOTSET" || s.is_empty(),
                            what(format!("auto_pad {s} is not supported; use explicit pads"))
                        );
                    }
                    ensure!(
                        dil.iter().all(|&d| d == 1),
                        what("dilation is not supported".into())
                    );
                    ensure!(
                        strides.len() == 2
                            && strides[0] == strides[1]
                            && (strides[0] == 1 || strides[0] == 2),
                        what(format!("strides {strides:?} not supported (1 or 2, equal)"))
                    );
                    let cin = channels(&out, x);
                    let kind = match (kh, kw, group) {
                        (3, 3, 1) => ConvKind::Full3x3,
                        (3, 3, g) if g == cin && cpg == 1 && cout == cin => ConvKind::Depthwise3x3,
                        (1, 1, 1) => ConvKind::Pointwise,
                        _ => bail!(what(format!(
                            "kernel {kh}x{kw} with group {group} is not supported (3x3 full, 3x3 depthwise, 1x1)"
                        ))),
                    };
                    let want_pad = if kh == 3 { 1 } else { 0 };
                    ensure!(
                        pads.iter().all(|&p| p == want_pad),
                        what(format!(
                            "pads {pads:?} not supported (need {want_pad} on every side)"
                        ))
                    );
                    ensure!(
                        kind == ConvKind::Depthwise3x3 || cpg == cin,
                        what(format!(
                            "weights expect {cpg} input channels, input has {cin}"
                        ))
                    );
                    let stride = strides[0] as usize;
                    ensure!(
                        kind != ConvKind::Pointwise || stride == 1,
                        what("strided 1x1 conv is not supported".into())
                    );
                    ensure!(
                        x != 0 || kind == ConvKind::Full3x3,
                        what("the first layer must be a full 3x3 conv on the image".into())
                    );
                    ensure!(
                        wd.len() == cout * cpg * kh as usize * kw as usize,
                        what("weight size mismatch".into())
                    );
                    out.nodes.push(Node::Conv(Conv {
                        kind,
                        input: x,
                        stride,
                        cin,
                        cout,
                        weights: wd,
                        bias,
                        act: Act::None,
                    }));
                    pending_act = Some(out.nodes.len() - 1);
                }
                "Relu" | "Clip" => {
                    let src = n.input.first().map(String::as_str).unwrap_or("");
                    let t = lookup(&tensor_of, n, src)?;
                    let Some(ci) = pending_act.filter(|&ci| ci + 1 == t) else {
                        bail!(what(
                            "an activation must directly follow the Conv it fuses into".into()
                        ));
                    };
                    ensure!(
                        readers.get(src).copied().unwrap_or(0) == 1,
                        what("the conv output feeds other nodes too; cannot fuse".into())
                    );
                    let act = if n.op_type == "Relu" {
                        Act::Relu
                    } else {
                        let bound = |i: usize, attr: &str| -> Result<Option<f32>> {
                            if let Some(name) = n.input.get(i).filter(|s| !s.is_empty()) {
                                let t = inits.get(name.as_str()).ok_or_else(|| {
                                    what(format!("clip bound '{name}' must be an initializer"))
                                })?;
                                return Ok(floats(t)?.first().copied());
                            }
                            Ok(n.attribute.iter().find(|a| a.name == attr).map(|a| a.f))
                        };
                        match (bound(1, "min")?, bound(2, "max")?) {
                            (Some(lo), Some(hi)) if lo == 0.0 && hi == 6.0 => Act::Relu6,
                            (Some(0.0), None) => Act::Relu,
                            (lo, hi) => bail!(what(format!(
                                "Clip({lo:?}, {hi:?}) is not supported; only Clip(0, 6) (ReLU6)"
                            ))),
                        }
                    };
                    if let Node::Conv(c) = &mut out.nodes[ci] {
                        c.act = act;
                    }
                    pending_act = None;
                    // The activation's output replaces the conv's name.
                    let o = n.output.first().cloned().unwrap_or_default();
                    tensor_of.insert(o.clone(), t);
                    out.names[t] = o;
                    continue;
                }
                "Add" => {
                    ensure!(n.input.len() == 2, what("Add needs two inputs".into()));
                    let a = lookup(&tensor_of, n, &n.input[0])?;
                    let b = lookup(&tensor_of, n, &n.input[1])?;
                    ensure!(
                        a != 0 && b != 0,
                        what("adding the raw image is not supported".into())
                    );
                    ensure!(
                        channels(&out, a) == channels(&out, b),
                        what("inputs differ in channels".into())
                    );
                    out.nodes.push(Node::Add { a, b });
                    pending_act = None;
                }
                "Sigmoid" => {
                    let t = lookup(
                        &tensor_of,
                        n,
                        n.input.first().map(String::as_str).unwrap_or(""),
                    )?;
                    ensure!(
                        channels(&out, t) == 1,
                        what("the sigmoid head must read one channel".into())
                    );
                    out.nodes.push(Node::Sigmoid { input: t });
                    pending_act = None;
                }
                other => bail!(
                    "node '{}' (op '{other}') is not supported by the ivslam int8 runtime \
                     (supported: Conv 3x3/depthwise 3x3/1x1, Relu, Clip(0,6), Add, Sigmoid)",
                    n.name
                ),
            }
            let o = n
                .output
                .first()
                .cloned()
                .ok_or_else(|| what("node has no output".into()))?;
            out.names.push(o.clone());
            tensor_of.insert(o, out.nodes.len());
        }
        // The graph output must be the sigmoid head, which must be the last node.
        ensure!(
            g.output.len() == 1,
            "the model must have one output, it has {}",
            g.output.len()
        );
        let last = out.nodes.len();
        ensure!(
            matches!(out.nodes.last(), Some(Node::Sigmoid { .. })),
            "the model must end in a Sigmoid head (costs in [0, 1])"
        );
        ensure!(
            tensor_of.get(&g.output[0].name) == Some(&last),
            "the graph output '{}' is not the sigmoid head's output",
            g.output[0].name
        );
        for (i, n) in out.nodes.iter().enumerate() {
            if matches!(n, Node::Sigmoid { .. }) && i + 1 != last {
                bail!("the sigmoid head must be the last node");
            }
        }
        Ok(out)
    }
}

fn input_dims(v: &pb::ValueInfoProto) -> Result<Vec<i64>> {
    use pb::tensor_shape_proto::dimension::Value;
    let Some(pb::TypeProto {
        value: Some(pb::type_proto::Value::TensorType(t)),
        ..
    }) = &v.r#type
    else {
        bail!("input '{}' has no tensor type", v.name);
    };
    let shape = t
        .shape
        .as_ref()
        .with_context(|| format!("input '{}' has no shape", v.name))?;
    shape
        .dim
        .iter()
        .map(|d| match &d.value {
            Some(Value::DimValue(x)) => Ok(*x),
            _ => bail!(
                "input '{}' has a symbolic dimension; export with fixed H and W",
                v.name
            ),
        })
        .collect()
}

/// The float values of an initializer (`float_data` or little-endian `raw_data`).
pub fn floats(t: &pb::TensorProto) -> Result<Vec<f32>> {
    ensure!(
        t.data_type == pb::tensor_proto::DataType::Float as i32,
        "initializer '{}' is not float32",
        t.name
    );
    let n: i64 = t.dims.iter().product();
    let v: Vec<f32> = if !t.raw_data.is_empty() {
        ensure!(
            t.raw_data.len().is_multiple_of(4),
            "initializer '{}' raw data is not f32",
            t.name
        );
        t.raw_data
            .chunks_exact(4)
            .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
            .collect()
    } else {
        t.float_data.clone()
    };
    ensure!(
        v.len() as i64 == n,
        "initializer '{}' has {} values, dims say {n}",
        t.name,
        v.len()
    );
    ensure!(
        v.iter().all(|x| x.is_finite()),
        "initializer '{}' holds non-finite values",
        t.name
    );
    Ok(v)
}

/// Reads ONNX bytes.
pub fn decode_onnx(bytes: &[u8]) -> Result<pb::ModelProto> {
    pb::ModelProto::decode(bytes).context("not an ONNX protobuf")
}
