//! ONNX controllers (cargo feature `onnx`, with `tract-onnx`: pure Rust,
//! nothing downloaded at build or run time).
//!
//! A graph takes one input of width `S + L` (state then input; batch fixed at
//! 1 or dynamic) and gives, by these conventions, checked at load:
//!
//! - three outputs named `lower`, `mean`, `upper` (`A` values each);
//! - one output of width `3A`: `[lower | mean | upper]` (the paper's layout);
//! - one output of width `A` named `mean` or `action`, or any single output
//!   when the model's metadata says `output = point`: a point predictor,
//!   calibrated with the additive score around its zero-width interval.
//!
//! `S` and `L` come from the model's metadata (`state_dim`, `input_dim`,
//! written by `torch.onnx.export`'s caller with `onnx.helper.set_model_props`)
//! or from the caller ([`OnnxController::load_with`]).
//!
//! **Fast path**: a graph that is a plain chain of `Gemm` (or `MatMul` +
//! `Add`) with `Relu`, `Tanh`, `Sigmoid`, `Gelu` (or the erf pattern
//! `x * 0.5 * (1 + erf(x / sqrt 2))` that `torch.onnx.export` writes for
//! GELU) or nothing between them is loaded into our own network
//! ([`ChainController`]: the exact, allocation-free forward pass of the paper's
//! network). Any other graph runs with tract.

use std::collections::HashMap;
use std::path::Path;

use tract_onnx::pb;
use tract_onnx::prelude::*;

use crate::chain::{ChainController, ChainScratch, OutputLayout};
use crate::error::{Error, Result};
use crate::load_options::LoadOptions;
use crate::network::{Activation, Linear};
use crate::output::QuantileOutput;
use crate::predictor::{Predictor, PredictorDims, PredictorKind, check_f32_range};

/// How a graph's outputs give `(lower, mean, upper)`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Outputs {
    /// Three outputs, in this order of the graph's outputs: lower, mean, upper.
    Three([usize; 3]),
    /// One output: `[lower | mean | upper]`.
    Stacked,
    /// One output: the action alone.
    Point,
}

type Plan = TypedRunnableModel<TypedModel>;

/// A graph run by tract.
#[derive(Debug, Clone)]
pub struct TractGraph {
    plan: std::sync::Arc<Plan>,
    width: usize,
    outputs: Outputs,
    /// The file, to name it in errors of a run.
    path: std::path::PathBuf,
}

/// Which engine runs an ONNX controller.
#[derive(Debug, Clone)]
pub enum OnnxEngine {
    /// Loaded into our own chain network (the fast path).
    Native(ChainController),
    /// Run by tract.
    Tract(TractGraph),
}

/// A controller read from an ONNX file: a [`Predictor`].
#[derive(Debug, Clone)]
pub struct OnnxController {
    engine: OnnxEngine,
    dims: PredictorDims,
    kind: PredictorKind,
    /// One output read as `[lower | mean | upper]` because its width is 3A
    /// and nothing said otherwise ([`Self::output_guessed`]).
    output_guessed: bool,
}

/// Reusable buffers of an [`OnnxController`].
#[derive(Debug, Default)]
pub struct OnnxScratch {
    chain: ChainScratch,
    input: Vec<f32>,
}

fn bad(path: &Path, reason: impl Into<String>) -> Error {
    Error::Onnx {
        path: path.to_path_buf(),
        reason: reason.into(),
    }
}

/// A graph value's shape (`None` for a symbolic dimension).
fn shape_of(v: &pb::ValueInfoProto) -> Vec<Option<i64>> {
    use pb::tensor_shape_proto::dimension::Value;
    let Some(pb::type_proto::Value::TensorType(t)) =
        v.r#type.as_ref().and_then(|t| t.value.as_ref())
    else {
        return Vec::new();
    };
    t.shape
        .as_ref()
        .map(|s| {
            s.dim
                .iter()
                .map(|d| match d.value {
                    Some(Value::DimValue(n)) => Some(n),
                    _ => None,
                })
                .collect()
        })
        .unwrap_or_default()
}

fn describe(values: &[pb::ValueInfoProto]) -> String {
    values
        .iter()
        .map(|v| {
            let dims: Vec<String> = shape_of(v)
                .iter()
                .map(|d| d.map_or("?".into(), |n| n.to_string()))
                .collect();
            format!("`{}` [{}]", v.name, dims.join(", "))
        })
        .collect::<Vec<_>>()
        .join(", ")
}

/// The last dimension of a value, if it is fixed.
fn width_of(v: &pb::ValueInfoProto) -> Option<usize> {
    shape_of(v)
        .last()
        .copied()
        .flatten()
        .and_then(|n| usize::try_from(n).ok())
}

impl OnnxController {
    /// Loads the ONNX file at `path`; `S` and `L` from its metadata.
    pub fn load(path: &Path) -> Result<Self> {
        Self::load_with(path, &LoadOptions::default())
    }

    /// Loads the ONNX file at `path`, with what its metadata does not say
    /// from `options`.
    pub fn load_with(path: &Path, options: &LoadOptions) -> Result<Self> {
        let bytes = std::fs::read(path).map_err(|source| Error::Io {
            path: path.to_path_buf(),
            source,
        })?;
        Self::from_bytes(&bytes, path, options)
    }

    /// [`Self::load_with`] of a file's bytes, already read; `path` names it in errors.
    pub fn from_bytes(bytes: &[u8], path: &Path, options: &LoadOptions) -> Result<Self> {
        let proto = tract_onnx::onnx()
            .proto_model_for_read(&mut &bytes[..])
            .map_err(|e| Error::OnnxGraph {
                path: path.to_path_buf(),
                stage: "not a readable ONNX model",
                source: e.into(),
            })?;
        let Some(graph) = proto.graph.as_ref() else {
            return Err(bad(path, "the model has no graph"));
        };
        let props: HashMap<&str, &str> = proto
            .metadata_props
            .iter()
            .map(|p| (p.key.as_str(), p.value.as_str()))
            .collect();
        let initializers: HashMap<&str, &pb::TensorProto> = graph
            .initializer
            .iter()
            .map(|t| (t.name.as_str(), t))
            .collect();
        let inputs: Vec<&pb::ValueInfoProto> = graph
            .input
            .iter()
            .filter(|v| !initializers.contains_key(v.name.as_str()))
            .collect();
        let [input] = inputs[..] else {
            return Err(bad(
                path,
                format!(
                    "a controller takes one input (state ++ input); the graph has {}",
                    describe(&inputs.iter().map(|v| (*v).clone()).collect::<Vec<_>>())
                ),
            ));
        };
        let Some(width) = width_of(input) else {
            return Err(bad(
                path,
                format!(
                    "the input {} has no fixed last dimension (S + L)",
                    describe(std::slice::from_ref(input))
                ),
            ));
        };
        let dim_prop = |k: &str| -> Result<Option<usize>> {
            props
                .get(k)
                .map(|v| {
                    v.parse::<usize>()
                        .map_err(|_| bad(path, format!("metadata `{k}` = `{v}` is not a width")))
                })
                .transpose()
        };
        // One of S and L gives the other; a width beyond the input is kept
        // as given, for the sum check below to name.
        let complete = |s: Option<usize>, l: Option<usize>| match (s, l) {
            (Some(s), Some(l)) => Some((s, l)),
            (Some(s), None) => Some((s, width.saturating_sub(s))),
            (None, Some(l)) => Some((width.saturating_sub(l), l)),
            (None, None) => None,
        };
        let metadata = complete(dim_prop("state_dim")?, dim_prop("input_dim")?);
        let given = complete(options.state_dim, options.input_dim);
        let (state, inp) = match (metadata, given) {
            (Some(m), Some(g)) if m != g => {
                return Err(bad(
                    path,
                    format!(
                        "{} give state {} + input {}, but the model's metadata says {} + {}",
                        options.source, g.0, g.1, m.0, m.1
                    ),
                ));
            }
            (Some(split), _) | (None, Some(split)) => split,
            (None, None) => {
                return Err(Error::OnnxSplitUnknown {
                    path: path.to_path_buf(),
                    width,
                });
            }
        };
        if state + inp != width {
            return Err(bad(
                path,
                format!("state_dim {state} + input_dim {inp} is not the input's width {width}"),
            ));
        }
        let (mut outputs, guessed) =
            Self::output_layout(path, graph, props.get("output").copied(), options.output)?;
        let out_widths: Vec<Option<usize>> = graph.output.iter().map(width_of).collect();
        if let Outputs::Stacked | Outputs::Point = outputs
            && let Some((layers, acts)) = chain_of(graph, &initializers, input.name.as_str())
        {
            // A width that is not 3A can only be a point.
            if guessed
                && layers
                    .last()
                    .is_some_and(|l| !l.out_dim().is_multiple_of(3))
            {
                outputs = Outputs::Point;
            }
            let layout = match outputs {
                Outputs::Point => OutputLayout::Point,
                _ => OutputLayout::Quantile,
            };
            let chain = ChainController::try_new(path, layers, acts, state, inp, layout)?;
            let dims = chain.dims();
            return Ok(Self {
                kind: chain.kind(),
                engine: OnnxEngine::Native(chain),
                dims,
                output_guessed: guessed && outputs == Outputs::Stacked,
            });
        }
        let plan = tract_onnx::onnx()
            .model_for_proto_model(&proto)
            .and_then(|m| m.with_input_fact(0, f32::fact([1, width]).into()))
            .and_then(|m| m.into_optimized())
            .and_then(|m| m.into_runnable())
            .map_err(|e| Error::OnnxGraph {
                path: path.to_path_buf(),
                stage: "tract cannot run this graph",
                source: e.into(),
            })?;
        // The action width, from the graph or from one run on zeros.
        let probe = TractGraph {
            plan: std::sync::Arc::new(plan),
            width,
            outputs,
            path: path.to_path_buf(),
        };
        let raw = probe.run(&vec![0.0; width]).map_err(|e| Error::OnnxGraph {
            path: path.to_path_buf(),
            stage: "running the graph on zeros",
            source: e.into(),
        })?;
        if guessed && !raw[0].len().is_multiple_of(3) {
            outputs = Outputs::Point;
        }
        let action = match outputs {
            Outputs::Three(_) => raw[0].len(),
            Outputs::Stacked if raw[0].len().is_multiple_of(3) => raw[0].len() / 3,
            Outputs::Point => raw[0].len(),
            Outputs::Stacked => {
                return Err(bad(
                    path,
                    format!(
                        "one output {} wide: a quantile output is 3A ([lower | mean | upper]); pass --onnx-output point, name it `mean` or set metadata output = point for a point predictor",
                        raw[0].len()
                    ),
                ));
            }
        };
        if let Outputs::Three(_) = outputs
            && raw.iter().any(|r| r.len() != action)
        {
            return Err(bad(
                path,
                format!("lower, mean and upper differ in width: {out_widths:?}"),
            ));
        }
        Ok(Self {
            kind: if outputs == Outputs::Point {
                PredictorKind::Point
            } else {
                PredictorKind::Quantile
            },
            engine: OnnxEngine::Tract(probe),
            output_guessed: guessed && outputs == Outputs::Stacked,
            dims: PredictorDims {
                state,
                input: inp,
                action,
            },
        })
    }

    /// How the graph's outputs are laid out: from their number, the
    /// metadata's `output`, `given` (where the metadata is silent) and a
    /// single output's name or width. The flag says whether that was a
    /// guess: one output whose width may be 3A, nothing saying which, is
    /// read as `[lower | mean | upper]` (as a point once its width is seen
    /// not to be 3A), and `--onnx-output` decides.
    fn output_layout(
        path: &Path,
        graph: &pb::GraphProto,
        declared: Option<&str>,
        given: Option<OutputLayout>,
    ) -> Result<(Outputs, bool)> {
        let names: Vec<&str> = graph.output.iter().map(|o| o.name.as_str()).collect();
        let find = |n: &str| names.iter().position(|x| *x == n);
        let single = |o: OutputLayout| match o {
            OutputLayout::Point => Outputs::Point,
            OutputLayout::Quantile => Outputs::Stacked,
        };
        match (names.len(), declared) {
            (3, _) => match (find("lower"), find("mean"), find("upper")) {
                (Some(l), Some(m), Some(u)) => Ok((Outputs::Three([l, m, u]), false)),
                _ => Err(bad(
                    path,
                    format!(
                        "three outputs must be named lower, mean and upper; the graph's are {}",
                        describe(&graph.output)
                    ),
                )),
            },
            (1, Some(d)) => {
                let declared = match d {
                    "point" => OutputLayout::Point,
                    "quantile" => OutputLayout::Quantile,
                    other => {
                        return Err(bad(
                            path,
                            format!("metadata output = `{other}`: expected point or quantile"),
                        ));
                    }
                };
                match given {
                    Some(g) if g != declared => Err(bad(
                        path,
                        format!(
                            "--onnx-output {} contradicts the model's metadata output = {d}",
                            g.name()
                        ),
                    )),
                    _ => Ok((single(declared), false)),
                }
            }
            (1, None) => Ok(match given {
                Some(g) => (single(g), false),
                None if matches!(names[0], "mean" | "action") => (Outputs::Point, false),
                None if graph
                    .output
                    .first()
                    .and_then(width_of)
                    .is_some_and(|w| !w.is_multiple_of(3)) =>
                {
                    (Outputs::Point, false)
                }
                None => (Outputs::Stacked, true),
            }),
            _ => Err(bad(
                path,
                format!(
                    "a controller has one output ([lower | mean | upper], or a point) or three (lower, mean, upper); the graph has {}",
                    describe(&graph.output)
                ),
            )),
        }
    }

    /// The engine: our own network (the fast path) or tract.
    pub fn engine(&self) -> &OnnxEngine {
        &self.engine
    }

    /// Whether the graph runs in our own network.
    pub fn is_native(&self) -> bool {
        matches!(self.engine, OnnxEngine::Native(_))
    }

    /// Whether its single output was read as `[lower | mean | upper]` only
    /// because its width is a multiple of 3: a 3A-wide point predictor needs
    /// `--onnx-output point` ([`LoadOptions::output`]).
    pub fn output_guessed(&self) -> bool {
        self.output_guessed
    }
}

impl TractGraph {
    /// Runs the graph on one row; the outputs in the order lower, mean,
    /// upper (one output: the whole of it).
    fn run(&self, x: &[f32]) -> TractResult<Vec<Vec<f32>>> {
        let input = tract_ndarray::Array2::from_shape_vec((1, self.width), x.to_vec())?;
        let result = self.plan.run(tvec!(input.into_tensor().into()))?;
        let flat = |k: usize| -> TractResult<Vec<f32>> {
            let t = result.get(k).ok_or_else(|| {
                tract_onnx::tract_core::internal::format_err!(
                    "the graph gave {} outputs",
                    result.len()
                )
            })?;
            Ok(t.as_slice::<f32>()?.to_vec())
        };
        match self.outputs {
            Outputs::Three(idx) => idx.iter().map(|&k| flat(k)).collect(),
            _ => Ok(vec![flat(0)?]),
        }
    }
}

impl Predictor for OnnxController {
    type Scratch = OnnxScratch;

    fn dims(&self) -> PredictorDims {
        self.dims
    }

    fn kind(&self) -> PredictorKind {
        self.kind
    }

    fn predict_into(
        &self,
        state: &[f64],
        input: &[f64],
        scratch: &mut OnnxScratch,
        out: &mut QuantileOutput,
    ) -> Result<()> {
        match &self.engine {
            OnnxEngine::Native(chain) => chain.predict_into(state, input, &mut scratch.chain, out),
            OnnxEngine::Tract(graph) => {
                check_f32_range("state", state)?;
                check_f32_range("input", input)?;
                if state.len() != self.dims.state || input.len() != self.dims.input {
                    return Err(Error::DimensionMismatch {
                        what: "state + input",
                        expected: self.dims.state + self.dims.input,
                        got: state.len() + input.len(),
                    });
                }
                scratch.input.clear();
                scratch
                    .input
                    .extend(state.iter().chain(input).map(|v| *v as f32));
                let raw = graph.run(&scratch.input).map_err(|e| Error::OnnxGraph {
                    path: graph.path.clone(),
                    stage: "running the graph",
                    source: e.into(),
                })?;
                let a = self.dims.action;
                out.resize(a);
                let widen = |dst: &mut Vec<f64>, src: &[f32]| {
                    for (d, v) in dst.iter_mut().zip(src) {
                        *d = f64::from(*v);
                    }
                };
                match graph.outputs {
                    Outputs::Three(_) => {
                        widen(&mut out.lower, &raw[0]);
                        widen(&mut out.mean, &raw[1]);
                        widen(&mut out.upper, &raw[2]);
                    }
                    Outputs::Stacked => {
                        widen(&mut out.lower, &raw[0][..a]);
                        widen(&mut out.mean, &raw[0][a..2 * a]);
                        widen(&mut out.upper, &raw[0][2 * a..]);
                    }
                    Outputs::Point => {
                        widen(&mut out.lower, &raw[0]);
                        widen(&mut out.mean, &raw[0]);
                        widen(&mut out.upper, &raw[0]);
                    }
                }
                Ok(())
            }
        }
    }
}

/// An initializer's `f32` values and dims (raw little-endian data or
/// `float_data`; `None` for another type or external data).
fn floats(t: &pb::TensorProto) -> Option<(Vec<usize>, Vec<f32>)> {
    const FLOAT: i32 = 1;
    if t.data_type != FLOAT || !t.external_data.is_empty() {
        return None;
    }
    let dims: Vec<usize> = t
        .dims
        .iter()
        .map(|d| usize::try_from(*d).ok())
        .collect::<Option<_>>()?;
    let values: Vec<f32> = if t.raw_data.is_empty() {
        t.float_data.clone()
    } else {
        t.raw_data
            .chunks_exact(4)
            .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
            .collect()
    };
    (values.len() == dims.iter().product::<usize>()).then_some((dims, values))
}

fn attr_i(node: &pb::NodeProto, name: &str, default: i64) -> i64 {
    node.attribute
        .iter()
        .find(|a| a.name == name)
        .map_or(default, |a| a.i)
}

fn attr_f(node: &pb::NodeProto, name: &str, default: f32) -> f32 {
    node.attribute
        .iter()
        .find(|a| a.name == name)
        .map_or(default, |a| a.f)
}

/// The scalar value of a constant operand: an initializer or a `Constant` node.
fn scalar(
    name: &str,
    inits: &HashMap<&str, &pb::TensorProto>,
    constants: &HashMap<&str, &pb::TensorProto>,
) -> Option<f32> {
    let t = inits.get(name).or_else(|| constants.get(name))?;
    let (_, v) = floats(t)?;
    (v.len() == 1).then(|| v[0])
}

/// The layers and activations of a graph that is a plain chain from `input`
/// to its single output, or `None` when it is anything else.
fn chain_of(
    graph: &pb::GraphProto,
    inits: &HashMap<&str, &pb::TensorProto>,
    input: &str,
) -> Option<(Vec<Linear>, Vec<Activation>)> {
    let [output] = &graph.output[..] else {
        return None;
    };
    let mut constants: HashMap<&str, &pb::TensorProto> = HashMap::new();
    for n in &graph.node {
        if n.op_type == "Constant" {
            let t = n.attribute.iter().find(|a| a.name == "value")?.t.as_ref()?;
            constants.insert(n.output.first()?.as_str(), t);
        }
    }
    let nodes: Vec<&pb::NodeProto> = graph
        .node
        .iter()
        .filter(|n| n.op_type != "Constant")
        .collect();
    let mut layers: Vec<Linear> = Vec::new();
    let mut acts: Vec<Activation> = Vec::new();
    let mut cur = input.to_string();
    let mut i = 0;
    let weight = |name: &str| inits.get(name).and_then(|t| floats(t));
    while i < nodes.len() {
        let n = nodes[i];
        let arg = |k: usize| n.input.get(k).map(String::as_str).unwrap_or("");
        let set_act = |acts: &mut Vec<Activation>, a: Activation| -> Option<()> {
            match acts.last_mut() {
                Some(last) if *last == Activation::Identity => {
                    *last = a;
                    Some(())
                }
                _ => None,
            }
        };
        match n.op_type.as_str() {
            "Identity" if arg(0) == cur => {}
            "Gemm" if arg(0) == cur => {
                if attr_i(n, "transA", 0) != 0
                    || attr_f(n, "alpha", 1.0) != 1.0
                    || attr_f(n, "beta", 1.0) != 1.0
                {
                    return None;
                }
                let (wd, w) = weight(arg(1))?;
                let [a, b] = wd[..] else { return None };
                let (out, inp, w) = if attr_i(n, "transB", 0) == 1 {
                    (a, b, w)
                } else {
                    (b, a, transpose(&w, a, b))
                };
                let bias = match n.input.get(2) {
                    Some(name) if !name.is_empty() => weight(name)?.1,
                    _ => vec![0.0; out],
                };
                if bias.len() != out {
                    return None;
                }
                layers.push(Linear::try_new(out, inp, w, bias).ok()?);
                acts.push(Activation::Identity);
            }
            "MatMul" if arg(0) == cur => {
                let (wd, w) = weight(arg(1))?;
                let [inp, out] = wd[..] else { return None };
                // The bias comes in the next node: Add(matmul, b) or Add(b, matmul).
                let add = nodes.get(i + 1).filter(|a| a.op_type == "Add")?;
                let mm = n.output.first()?;
                let other = match (add.input.first(), add.input.get(1)) {
                    (Some(x), Some(b)) if x == mm => b,
                    (Some(b), Some(x)) if x == mm => b,
                    _ => return None,
                };
                let (_, bias) = weight(other)?;
                if bias.len() != out {
                    return None;
                }
                layers.push(Linear::try_new(out, inp, transpose(&w, inp, out), bias).ok()?);
                acts.push(Activation::Identity);
                i += 1;
                cur = add.output.first()?.clone();
                i += 1;
                continue;
            }
            "Relu" if arg(0) == cur => set_act(&mut acts, Activation::Relu)?,
            "Tanh" if arg(0) == cur => set_act(&mut acts, Activation::Tanh)?,
            "Sigmoid" if arg(0) == cur => set_act(&mut acts, Activation::Sigmoid)?,
            "Gelu" if arg(0) == cur && attr_s(n, "approximate").is_none_or(|s| s == "none") => {
                set_act(&mut acts, Activation::Gelu)?;
            }
            "Div" if arg(0) == cur => {
                // x * 0.5 * (1 + erf(x / sqrt 2)), as torch.onnx.export writes GELU.
                let end = erf_gelu(&nodes[i..], &cur, inits, &constants)?;
                set_act(&mut acts, Activation::Gelu)?;
                cur = nodes[i + end].output.first()?.clone();
                i += end + 1;
                continue;
            }
            _ => return None,
        }
        cur = n.output.first()?.clone();
        i += 1;
    }
    (cur == output.name && !layers.is_empty()).then_some((layers, acts))
}

fn attr_s(node: &pb::NodeProto, name: &str) -> Option<String> {
    node.attribute
        .iter()
        .find(|a| a.name == name)
        .map(|a| String::from_utf8_lossy(&a.s).into_owned())
}

/// The index (within `nodes`) of the last node of an erf-GELU of `x`
/// starting at `nodes[0]`: `Div(x, sqrt 2) -> Erf -> Add(1) -> Mul(x, .) ->
/// Mul(., 0.5)` (either operand order of the commutative ones).
fn erf_gelu(
    nodes: &[&pb::NodeProto],
    x: &str,
    inits: &HashMap<&str, &pb::TensorProto>,
    constants: &HashMap<&str, &pb::TensorProto>,
) -> Option<usize> {
    let [div, erf, add, mul1, mul2, ..] = nodes else {
        return None;
    };
    let c = |name: &str| scalar(name, inits, constants);
    let out = |n: &pb::NodeProto| n.output.first().cloned().unwrap_or_default();
    let other = |n: &pb::NodeProto, v: &str| -> Option<String> {
        match (n.input.first(), n.input.get(1)) {
            (Some(a), Some(b)) if a == v => Some(b.clone()),
            (Some(a), Some(b)) if b == v => Some(a.clone()),
            _ => None,
        }
    };
    let close = |a: f32, b: f32| (a - b).abs() <= 1e-6 * b.abs().max(1.0);
    (div.op_type == "Div"
        && div.input.first().map(String::as_str) == Some(x)
        && close(c(div.input.get(1)?)?, std::f32::consts::SQRT_2))
    .then_some(())?;
    (erf.op_type == "Erf" && erf.input.first() == Some(&out(div))).then_some(())?;
    (add.op_type == "Add" && close(c(&other(add, &out(erf))?)?, 1.0)).then_some(())?;
    (mul1.op_type == "Mul" && other(mul1, &out(add))? == x).then_some(())?;
    (mul2.op_type == "Mul" && close(c(&other(mul2, &out(mul1))?)?, 0.5)).then_some(())?;
    Some(4)
}

/// `w` (rows x cols, row-major) transposed.
fn transpose(w: &[f32], rows: usize, cols: usize) -> Vec<f32> {
    let mut t = vec![0.0; w.len()];
    for r in 0..rows {
        for c in 0..cols {
            t[c * rows + r] = w[r * cols + c];
        }
    }
    t
}
