//! tract's float inference of an ONNX costmap model: the reference the int8 runtime is measured
//! against, and the source of calibration ranges.

use anyhow::{Context, Result};
use tract_onnx::prelude::*;

/// An optimised tract plan of an ONNX model with a fixed `[1, 1, H, W]` input.
pub struct FloatModel {
    plan: Arc<TypedRunnableModel>,
    height: usize,
    width: usize,
}

impl FloatModel {
    /// Loads `onnx` (bytes) with tract; `outputs` names the tensors to return (`None`: the
    /// model's own output).
    pub fn load(
        onnx: &[u8],
        height: usize,
        width: usize,
        outputs: Option<&[String]>,
    ) -> Result<Self> {
        let mut model = tract_onnx::onnx()
            .model_for_read(&mut &onnx[..])
            .context("tract could not load the ONNX model")?
            .with_input_fact(0, f32::fact([1, 1, height, width]).into())
            .context("tract: setting the input shape")?;
        if let Some(names) = outputs {
            model
                .select_outputs_by_name(names)
                .context("tract: selecting intermediate outputs")?;
        }
        let plan = model
            .into_optimized()
            .context("tract could not type or optimise the model")?
            .into_runnable()
            .context("tract could not plan the model")?;
        Ok(Self {
            plan,
            height,
            width,
        })
    }

    /// Runs on a grey image (row-major, `H × W` bytes) as pixel / 255; returns each output as
    /// (shape, values in NCHW order).
    pub fn run(&self, pixels: &[u8]) -> Result<Vec<(Vec<usize>, Vec<f32>)>> {
        let input = self.input(pixels)?;
        let out = self
            .plan
            .run(tvec!(input.into()))
            .context("tract inference failed")?;
        out.iter()
            .map(|t| {
                let v = t
                    .to_plain_array_view::<f32>()
                    .context("tract output is not f32")?;
                Ok((v.shape().to_vec(), v.iter().copied().collect()))
            })
            .collect()
    }

    /// The input tensor of `pixels`.
    pub fn input(&self, pixels: &[u8]) -> Result<Tensor> {
        anyhow::ensure!(
            pixels.len() == self.height * self.width,
            "image has {} pixels, the model takes {}x{}",
            pixels.len(),
            self.width,
            self.height
        );
        let data: Vec<f32> = pixels.iter().map(|&p| f32::from(p) / 255.0).collect();
        Ok(tract_ndarray::Array4::from_shape_vec((1, 1, self.height, self.width), data)?.into())
    }

    /// Runs on a prepared input (benchmarks: no conversion in the timed loop).
    pub fn run_tensor(&self, input: &Tensor) -> Result<()> {
        self.plan.run(tvec!(input.clone().into()))?;
        Ok(())
    }

    /// Runs on a prepared input like [`run_tensor`](Self::run_tensor), calling `each` after every
    /// node of the optimised plan with the node's name and the seconds it took (benchmarks: where
    /// tract's time goes, beside the int8 core's per-op breakdown).
    pub fn run_profiled(&self, input: &Tensor, each: &mut dyn FnMut(&str, f64)) -> Result<()> {
        let mut state = tract_onnx::tract_core::plan::SimpleState::new(&self.plan)?;
        state.run_plan_with_eval(tvec!(input.clone().into()), |ctx, st, node, inputs| {
            let t = std::time::Instant::now();
            let out = tract_onnx::tract_core::plan::eval(ctx, st, node, inputs);
            each(&node.name, t.elapsed().as_secs_f64());
            out
        })?;
        Ok(())
    }
}

/// The layer number a tract plan node carries in its name: the digits at the end of the name's
/// first part. `graph::reference` names its ONNX nodes `conv7`, `relu6_7`, `add9`, …, and
/// tract keeps them with suffixes for the nodes it derives (`conv8.einsum.pack_a`,
/// `relu6_7.max`), so `relu6_7.max` is layer 7 (the core's op 6). `None` for an unnumbered name
/// such as the final `head`.
pub fn layer_of_node(name: &str) -> Option<usize> {
    let first = name.split('.').next().unwrap_or(name);
    let stem = first.trim_end_matches(|c: char| c.is_ascii_digit());
    first[stem.len()..].parse().ok()
}
