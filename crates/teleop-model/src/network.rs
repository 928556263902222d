//! The shared six-layer trunk ([`Mlp`]), its linear layers and the [`Model`] trait.

use rand::Rng;

use crate::activations::{Erf, gelu_f64};
use crate::config::{ControllerConfig, NetworkKind};
use crate::error::{Error, Result};

/// Activation applied after a layer.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Activation {
    /// Exact (erf) GELU.
    Gelu,
    /// Hyperbolic tangent.
    Tanh,
    /// `max(0, x)`.
    Relu,
    /// `1 / (1 + e^-x)`.
    Sigmoid,
    /// No activation (the output layer).
    Identity,
}

impl Activation {
    /// Every activation, by the name in sidecars and on the command line.
    pub const ALL: [Activation; 5] = [
        Activation::Gelu,
        Activation::Tanh,
        Activation::Relu,
        Activation::Sigmoid,
        Activation::Identity,
    ];

    /// The name in sidecars and on the command line.
    pub fn name(self) -> &'static str {
        match self {
            Activation::Gelu => "gelu",
            Activation::Tanh => "tanh",
            Activation::Relu => "relu",
            Activation::Sigmoid => "sigmoid",
            Activation::Identity => "identity",
        }
    }
}

impl std::str::FromStr for Activation {
    type Err = String;

    fn from_str(s: &str) -> std::result::Result<Self, String> {
        Activation::ALL
            .into_iter()
            .find(|a| a.name() == s)
            .ok_or_else(|| {
                format!("unknown activation `{s}`: gelu, tanh, relu, sigmoid or identity")
            })
    }
}

impl Activation {
    /// Applies the activation in place to values held as `f64`, each result
    /// rounded to `f32` as PyTorch stores it.
    fn apply_f32_rounded(self, erf: &Erf, y: &mut [f64]) {
        match self {
            Activation::Gelu => y
                .iter_mut()
                .for_each(|v| *v = f64::from(erf.gelu(*v) as f32)),
            Activation::Tanh => y.iter_mut().for_each(|v| *v = f64::from(v.tanh() as f32)),
            Activation::Relu => y.iter_mut().for_each(|v| *v = v.max(0.0)),
            Activation::Sigmoid => y
                .iter_mut()
                .for_each(|v| *v = f64::from((1.0 / (1.0 + (-*v).exp())) as f32)),
            Activation::Identity => {}
        }
    }

    /// Applies the activation in place, in `f64` (the reference pass).
    fn apply_f64(self, y: &mut [f64]) {
        match self {
            Activation::Gelu => y.iter_mut().for_each(|v| *v = gelu_f64(*v)),
            Activation::Tanh => y.iter_mut().for_each(|v| *v = v.tanh()),
            Activation::Relu => y.iter_mut().for_each(|v| *v = v.max(0.0)),
            Activation::Sigmoid => y.iter_mut().for_each(|v| *v = 1.0 / (1.0 + (-*v).exp())),
            Activation::Identity => {}
        }
    }
}

/// The PyTorch-faithful `f32` forward pass of one row through any chain of
/// `layers`, each followed by its activation: every layer and activation
/// output rounded to `f32` (computed in `f64` first). `fill` writes the
/// input into the scratch; `out` must hold the last layer's width.
pub(crate) fn forward_chain(
    layers: &[Linear],
    activations: &[Activation],
    fill: impl FnOnce(&mut [f32]),
    scratch: &mut ForwardScratch,
    out: &mut [f32],
) -> Result<()> {
    let in_dim = layers.first().map_or(0, Linear::in_dim);
    let out_dim = layers.last().map_or(0, Linear::out_dim);
    if out.len() != out_dim {
        return Err(Error::DimensionMismatch {
            what: "network output",
            expected: out_dim,
            got: out.len(),
        });
    }
    let max_width = layers
        .iter()
        .map(|l| l.out_dim.max(l.in_dim))
        .max()
        .unwrap_or(0);
    scratch.reserve(max_width, in_dim);
    fill(&mut scratch.input[..in_dim]);
    let (a, b) = (&mut scratch.a, &mut scratch.b);
    for (v, &x) in a.iter_mut().zip(&scratch.input[..in_dim]) {
        *v = f64::from(x);
    }
    let erf = Erf::new();
    let mut width = in_dim;
    for (layer, act) in layers.iter().zip(activations) {
        let y = &mut b[..layer.out_dim];
        layer.apply_exact(&a[..width], y);
        act.apply_f32_rounded(&erf, y);
        width = layer.out_dim;
        std::mem::swap(a, b);
    }
    for (o, &v) in out.iter_mut().zip(&a[..width]) {
        *o = v as f32;
    }
    Ok(())
}

/// The reference pass of [`forward_chain`], entirely in `f64`.
pub(crate) fn forward_chain_f64(
    layers: &[Linear],
    activations: &[Activation],
    x: &[f64],
) -> Vec<f64> {
    let mut cur = x.to_vec();
    for (layer, act) in layers.iter().zip(activations) {
        let mut y = vec![0.0; layer.out_dim];
        layer.apply_f64(&cur, &mut y);
        act.apply_f64(&mut y);
        cur = y;
    }
    cur
}

/// The activation after each of the six layers (`enc.0`, `enc.2`, ..., `enc.10`).
pub const ACTIVATIONS: [Activation; 6] = [
    Activation::Gelu,
    Activation::Gelu,
    Activation::Tanh,
    Activation::Gelu,
    Activation::Gelu,
    Activation::Identity,
];

/// Index of each linear layer inside PyTorch's `nn.Sequential` named `enc`.
pub const SEQUENTIAL_INDICES: [usize; 6] = [0, 2, 4, 6, 8, 10];

/// A fully connected layer `y = W x + b`, `W` of shape `(out, in)` stored row-major as PyTorch.
///
/// Besides the `f32` weights it keeps them widened to `f64`, transposed in blocks of eight
/// outputs (the layout of the inference path); the copy is rebuilt whenever the weights
/// change.
#[derive(Clone)]
pub struct Linear {
    out_dim: usize,
    in_dim: usize,
    weight: Vec<f32>,
    bias: Vec<f32>,
    /// `weight` widened to `f64`, in blocks of [`BLOCK`] outputs: block `j`, input `i`,
    /// lane `k` holds `W[j * BLOCK + k][i]` (zero past `out`).
    packed: Vec<f64>,
}

/// Outputs computed together by the inference path (`f64` accumulators held in registers).
const BLOCK: usize = 8;

impl PartialEq for Linear {
    fn eq(&self, other: &Self) -> bool {
        // `packed` is a function of `weight`.
        (self.out_dim, self.in_dim) == (other.out_dim, other.in_dim)
            && self.weight == other.weight
            && self.bias == other.bias
    }
}

impl std::fmt::Debug for Linear {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Linear")
            .field("out_dim", &self.out_dim)
            .field("in_dim", &self.in_dim)
            .field("weight", &self.weight)
            .field("bias", &self.bias)
            .finish_non_exhaustive()
    }
}

impl Linear {
    /// Builds a layer from row-major weights (`out * in` values) and `out` biases.
    pub fn try_new(
        out_dim: usize,
        in_dim: usize,
        weight: Vec<f32>,
        bias: Vec<f32>,
    ) -> Result<Self> {
        if weight.len() != out_dim * in_dim {
            return Err(Error::DimensionMismatch {
                what: "linear weight",
                expected: out_dim * in_dim,
                got: weight.len(),
            });
        }
        if bias.len() != out_dim {
            return Err(Error::DimensionMismatch {
                what: "linear bias",
                expected: out_dim,
                got: bias.len(),
            });
        }
        Ok(Self::from_parts(out_dim, in_dim, weight, bias))
    }

    fn from_parts(out_dim: usize, in_dim: usize, weight: Vec<f32>, bias: Vec<f32>) -> Self {
        let mut layer = Self {
            out_dim,
            in_dim,
            weight,
            bias,
            packed: vec![0.0; out_dim.div_ceil(BLOCK) * BLOCK * in_dim],
        };
        layer.repack();
        layer
    }

    /// Position of `W[o][i]` in the packed `f64` copy.
    #[inline]
    fn packed_index(&self, o: usize, i: usize) -> usize {
        (o / BLOCK) * BLOCK * self.in_dim + i * BLOCK + o % BLOCK
    }

    /// Rebuilds the packed `f64` weights from `weight`.
    fn repack(&mut self) {
        for o in 0..self.out_dim {
            for i in 0..self.in_dim {
                let k = self.packed_index(o, i);
                self.packed[k] = f64::from(self.weight[o * self.in_dim + i]);
            }
        }
    }

    /// PyTorch's default `nn.Linear` initialisation: weight and bias both
    /// `U(-1/sqrt(in), 1/sqrt(in))` (kaiming-uniform with `a = sqrt 5`).
    pub fn init_uniform<R: Rng + ?Sized>(out_dim: usize, in_dim: usize, rng: &mut R) -> Self {
        let bound = 1.0 / (in_dim as f64).sqrt();
        let mut draw = || (bound * (2.0 * rng.random::<f64>() - 1.0)) as f32;
        let weight = (0..out_dim * in_dim).map(|_| draw()).collect();
        let bias = (0..out_dim).map(|_| draw()).collect();
        Self::from_parts(out_dim, in_dim, weight, bias)
    }

    /// Output width.
    pub fn out_dim(&self) -> usize {
        self.out_dim
    }
    /// Input width.
    pub fn in_dim(&self) -> usize {
        self.in_dim
    }
    /// Row-major weights, shape `(out, in)`.
    pub fn weight(&self) -> &[f32] {
        &self.weight
    }
    /// Biases, length `out`.
    pub fn bias(&self) -> &[f32] {
        &self.bias
    }
    /// `y = W x + b` with each dot product accumulated in `f64` (in input order, then the
    /// bias) and rounded once to `f32`; `x` holds `f32` values widened to `f64`, and so does
    /// `y` on return. The products of two `f32` are exact in `f64`, so the result is that of
    /// a plain sequential `f64` dot product of the `f32` row with `x`.
    #[inline]
    fn apply_exact(&self, x: &[f64], y: &mut [f64]) {
        debug_assert_eq!(x.len(), self.in_dim);
        debug_assert_eq!(y.len(), self.out_dim);
        for ((w, yb), bb) in self
            .packed
            .chunks_exact(BLOCK * self.in_dim)
            .zip(y.chunks_mut(BLOCK))
            .zip(self.bias.chunks(BLOCK))
        {
            let mut acc = [0.0f64; BLOCK];
            for (wi, &xi) in w.chunks_exact(BLOCK).zip(x) {
                for k in 0..BLOCK {
                    acc[k] += wi[k] * xi;
                }
            }
            for ((yo, a), &b) in yb.iter_mut().zip(acc).zip(bb) {
                *yo = f64::from((a + f64::from(b)) as f32);
            }
        }
    }

    fn apply_f64(&self, x: &[f64], y: &mut [f64]) {
        for ((yo, row), b) in y
            .iter_mut()
            .zip(self.weight.chunks_exact(self.in_dim))
            .zip(&self.bias)
        {
            let dot: f64 = row.iter().zip(x).map(|(&w, &v)| f64::from(w) * v).sum();
            *yo = dot + f64::from(*b);
        }
    }
}

/// A chain of linear layers, each followed by its activation: the paper's
/// six-layer trunk shared by the quantile controller and the ensemble members
/// (layers `enc.{0,2,4,6,8,10}` with activations [`ACTIVATIONS`],
/// [`Mlp::try_new`]), or any other chain ([`Mlp::chain`]), which the trainer
/// trains alike.
#[derive(Debug, Clone, PartialEq)]
pub struct Mlp {
    layers: Vec<Linear>,
    activations: Vec<Activation>,
}

impl Mlp {
    /// Builds a trunk from six layers whose shapes chain (`in` of each = `out` of the previous).
    pub fn try_new(layers: Vec<Linear>) -> Result<Self> {
        if layers.len() != 6 {
            return Err(Error::DimensionMismatch {
                what: "number of layers",
                expected: 6,
                got: layers.len(),
            });
        }
        Self::chain(layers, ACTIVATIONS.to_vec())
    }

    /// Any chain: at least one layer, one activation per layer, shapes that
    /// chain (`in` of each = `out` of the previous).
    pub fn chain(layers: Vec<Linear>, activations: Vec<Activation>) -> Result<Self> {
        if layers.is_empty() || layers.len() != activations.len() {
            return Err(Error::DimensionMismatch {
                what: "activations (one per layer, at least one layer)",
                expected: layers.len().max(1),
                got: activations.len(),
            });
        }
        for w in layers.windows(2) {
            if w[1].in_dim != w[0].out_dim {
                return Err(Error::DimensionMismatch {
                    what: "layer input width",
                    expected: w[0].out_dim,
                    got: w[1].in_dim,
                });
            }
        }
        Ok(Self {
            layers,
            activations,
        })
    }

    /// A randomly initialised chain through `widths` (input first, output
    /// last; PyTorch default init, layers drawn in order) with `activations`,
    /// one per layer.
    pub fn init_chain<R: Rng + ?Sized>(
        widths: &[usize],
        activations: Vec<Activation>,
        rng: &mut R,
    ) -> Result<Self> {
        if widths.len() < 2 || widths.contains(&0) {
            return Err(Error::DimensionMismatch {
                what: "chain widths (input, hidden..., output; none zero)",
                expected: 2,
                got: widths.len(),
            });
        }
        let layers = widths
            .windows(2)
            .map(|w| Linear::init_uniform(w[1], w[0], rng))
            .collect();
        Self::chain(layers, activations)
    }

    /// The activation after each layer.
    pub fn activations(&self) -> &[Activation] {
        &self.activations
    }

    /// A randomly initialised trunk of the given kind (PyTorch default init, see
    /// [`Linear::init_uniform`]), layers drawn in order `enc.0` ... `enc.10`.
    pub fn init<R: Rng + ?Sized>(
        config: &ControllerConfig,
        kind: NetworkKind,
        rng: &mut R,
    ) -> Self {
        let layers = config
            .layer_shapes(kind)
            .iter()
            .map(|&(o, i)| Linear::init_uniform(o, i, rng))
            .collect();
        Self {
            layers,
            activations: ACTIVATIONS.to_vec(),
        }
    }

    /// The layers, input first.
    pub fn layers(&self) -> &[Linear] {
        &self.layers
    }
    /// Lets `update` change every parameter (slices in the order `w0, b0, ..., w5, b5`),
    /// then refreshes the inference copies of the weights.
    pub(crate) fn update_parameters<R>(
        &mut self,
        update: impl FnOnce(&mut dyn Iterator<Item = &mut [f32]>) -> R,
    ) -> R {
        let r = update(
            &mut self
                .layers
                .iter_mut()
                .flat_map(|l| [&mut l.weight[..], &mut l.bias[..]]),
        );
        self.layers.iter_mut().for_each(Linear::repack);
        r
    }
    /// Input width.
    pub fn in_dim(&self) -> usize {
        self.layers.first().map_or(0, Linear::in_dim)
    }
    /// Output width.
    pub fn out_dim(&self) -> usize {
        self.layers.last().map_or(0, Linear::out_dim)
    }
    /// Largest layer width (input included): the scratch size a forward pass needs.
    pub fn max_width(&self) -> usize {
        self.layers
            .iter()
            .map(|l| l.out_dim.max(l.in_dim))
            .max()
            .unwrap_or(0)
    }
    /// Total number of parameters.
    pub fn num_parameters(&self) -> usize {
        self.layers
            .iter()
            .map(|l| l.weight.len() + l.bias.len())
            .sum()
    }

    /// PyTorch-faithful `f32` forward pass of one row: every layer and activation output is
    /// rounded to `f32` (computed in `f64` first). `out` must hold [`Self::out_dim`] values.
    pub fn forward_into(
        &self,
        x: &[f32],
        scratch: &mut ForwardScratch,
        out: &mut [f32],
    ) -> Result<()> {
        if x.len() != self.in_dim() {
            return Err(Error::DimensionMismatch {
                what: "network input",
                expected: self.in_dim(),
                got: x.len(),
            });
        }
        self.forward_filled(|buf| buf.copy_from_slice(x), scratch, out)
    }

    /// Forward pass where `fill` writes the `in_dim` input values into the scratch buffer
    /// (lets callers concatenate or convert without a temporary). Input length is the
    /// caller's responsibility; `out` is checked.
    pub(crate) fn forward_filled(
        &self,
        fill: impl FnOnce(&mut [f32]),
        scratch: &mut ForwardScratch,
        out: &mut [f32],
    ) -> Result<()> {
        forward_chain(&self.layers, &self.activations, fill, scratch, out)
    }

    /// Reference forward pass entirely in `f64` (weights widened, nothing rounded).
    pub fn forward_f64(&self, x: &[f64]) -> Result<Vec<f64>> {
        if x.len() != self.in_dim() {
            return Err(Error::DimensionMismatch {
                what: "network input",
                expected: self.in_dim(),
                got: x.len(),
            });
        }
        Ok(forward_chain_f64(&self.layers, &self.activations, x))
    }
}

/// Reusable buffers for single-row forward passes; grows on first use, then never allocates.
#[derive(Debug, Clone, Default)]
pub struct ForwardScratch {
    input: Vec<f32>,
    a: Vec<f64>,
    b: Vec<f64>,
}

impl ForwardScratch {
    /// Scratch pre-sized for networks up to `width` wide.
    pub fn with_width(width: usize) -> Self {
        let mut s = Self::default();
        s.reserve(width, width);
        s
    }
    fn reserve(&mut self, width: usize, in_dim: usize) {
        if self.a.len() < width {
            self.a.resize(width, 0.0);
            self.b.resize(width, 0.0);
        }
        if self.input.len() < in_dim {
            self.input.resize(in_dim, 0.0);
        }
    }
}

/// How many rows of `width` network inputs `x` holds (row-major), or
/// [`Error::RaggedRows`].
pub(crate) fn input_rows(x: &[f32], width: usize) -> Result<usize> {
    if width == 0 || !x.len().is_multiple_of(width) {
        return Err(Error::RaggedRows {
            what: "network input rows",
            len: x.len(),
            width,
        });
    }
    Ok(x.len() / width)
}

/// A network: a plain struct with a forward pass over one flat `f32` row.
pub trait Model {
    /// Input width.
    fn in_dim(&self) -> usize;
    /// Output width.
    fn out_dim(&self) -> usize;
    /// Forward pass of one row into `out` (length [`Model::out_dim`]).
    fn forward(&self, x: &[f32], scratch: &mut ForwardScratch, out: &mut [f32]) -> Result<()>;

    /// Forward pass of many rows (row-major, `rows * in_dim` values), returning
    /// `rows * out_dim` values. Gives exactly the same numbers as [`Model::forward`] per row.
    fn forward_rows(&self, x: &[f32]) -> Result<Vec<f32>> {
        let (i, o) = (self.in_dim(), self.out_dim());
        let rows = input_rows(x, i)?;
        let mut out = vec![0.0; rows * o];
        let mut scratch = ForwardScratch::default();
        for (xr, yr) in x.chunks_exact(i).zip(out.chunks_exact_mut(o)) {
            self.forward(xr, &mut scratch, yr)?;
        }
        Ok(out)
    }
}

impl Model for Mlp {
    fn in_dim(&self) -> usize {
        Mlp::in_dim(self)
    }
    fn out_dim(&self) -> usize {
        Mlp::out_dim(self)
    }
    fn forward(&self, x: &[f32], scratch: &mut ForwardScratch, out: &mut [f32]) -> Result<()> {
        self.forward_into(x, scratch, out)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    #[test]
    fn init_bounds_follow_pytorch_default() {
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let l = Linear::init_uniform(30, 9, &mut rng);
        let bound = 1.0 / 3.0;
        assert!(l.weight().iter().chain(l.bias()).all(|v| v.abs() <= bound));
        assert!(l.weight().iter().any(|v| v.abs() > 0.9 * bound));
    }

    #[test]
    fn wrong_input_length_is_an_error() {
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let net = Mlp::init(
            &ControllerConfig::GRIDWORLD,
            NetworkKind::Quantile,
            &mut rng,
        );
        let mut s = ForwardScratch::default();
        let mut out = vec![0.0; 6];
        assert!(matches!(
            net.forward_into(&[1.0, 2.0], &mut s, &mut out),
            Err(Error::DimensionMismatch {
                expected: 3,
                got: 2,
                ..
            })
        ));
        assert!(matches!(
            net.forward_into(&[1.0, 2.0, 3.0], &mut s, &mut out[..5]),
            Err(Error::DimensionMismatch {
                expected: 6,
                got: 5,
                ..
            })
        ));
    }

    #[test]
    fn linear_rejects_bad_shapes() {
        assert!(Linear::try_new(2, 3, vec![0.0; 5], vec![0.0; 2]).is_err());
        assert!(Linear::try_new(2, 3, vec![0.0; 6], vec![0.0; 3]).is_err());
        let l = || Linear::try_new(2, 2, vec![0.0; 4], vec![0.0; 2]).unwrap();
        let bad = Linear::try_new(2, 3, vec![0.0; 6], vec![0.0; 2]).unwrap();
        assert!(Mlp::try_new(vec![l(), l(), bad, l(), l(), l()]).is_err());
        assert!(Mlp::try_new(vec![l(); 5]).is_err());
    }

    /// The forward pass as first written: row-wise `f64` dot products of the `f32` weights,
    /// `libm::erf` GELU, every output rounded to `f32`.
    fn forward_libm(net: &Mlp, x: &[f32]) -> Vec<f32> {
        use crate::activations::{gelu_exact, tanh_exact};
        let mut cur = x.to_vec();
        for (layer, act) in net.layers().iter().zip(ACTIVATIONS) {
            let mut next: Vec<f32> = layer
                .weight()
                .chunks_exact(layer.in_dim())
                .zip(layer.bias())
                .map(|(row, &b)| {
                    let dot: f64 = row
                        .iter()
                        .zip(&cur)
                        .map(|(&w, &v)| f64::from(w) * f64::from(v))
                        .sum();
                    (dot + f64::from(b)) as f32
                })
                .collect();
            match act {
                Activation::Gelu => next.iter_mut().for_each(|v| *v = gelu_exact(*v)),
                Activation::Tanh => next.iter_mut().for_each(|v| *v = tanh_exact(*v)),
                // The paper's trunk has neither.
                Activation::Relu | Activation::Sigmoid | Activation::Identity => {}
            }
            cur = next;
        }
        cur
    }

    #[test]
    fn forward_matches_the_libm_forward_bit_for_bit_almost_always() {
        let mut rng = ChaCha8Rng::seed_from_u64(11);
        let (mut outputs, mut differ) = (0usize, 0usize);
        let mut nets: Vec<Mlp> = [
            (ControllerConfig::PAPER_7DOF, NetworkKind::Quantile, 1),
            (ControllerConfig::PAPER_7DOF, NetworkKind::Gaussian, 2),
            (ControllerConfig::GRIDWORLD, NetworkKind::Quantile, 3),
        ]
        .into_iter()
        .map(|(cfg, kind, seed)| Mlp::init(&cfg, kind, &mut ChaCha8Rng::seed_from_u64(seed)))
        .collect();
        if let Some(dir) = crate::controller::paper_data_dir() {
            for f in [
                "7dof_goal_latent_prefs_acqr/epoch_final.safetensors",
                "7dof_cup_controlprec_qr/epoch_final.safetensors",
                "7dof_goal_latent_prefs_ensemble/remapping_0_epoch_final.safetensors",
            ] {
                nets.push(
                    crate::io::load_mlp(&dir.join("models").join(f))
                        .unwrap()
                        .mlp,
                );
            }
        }
        for net in &nets {
            let mut s = ForwardScratch::default();
            let mut out = vec![0.0; net.out_dim()];
            for _ in 0..20_000 {
                let x: Vec<f32> = (0..net.in_dim())
                    .map(|_| (rng.random::<f32>() * 2.0 - 1.0) * 4.0)
                    .collect();
                net.forward_into(&x, &mut s, &mut out).unwrap();
                for (a, b) in out.iter().zip(forward_libm(net, &x)) {
                    outputs += 1;
                    if a.to_bits() != b.to_bits() {
                        differ += 1;
                        let ulps = (i64::from(a.to_bits()) - i64::from(b.to_bits())).abs();
                        assert!(ulps <= 2, "{a} vs {b}");
                    }
                }
            }
        }
        eprintln!("{differ} of {outputs} outputs differ from the libm forward pass");
        assert!(differ * 100_000 <= outputs, "{differ} of {outputs}");
    }

    #[test]
    fn f32_forward_agrees_with_f64_reference() {
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        let net = Mlp::init(
            &ControllerConfig::PAPER_7DOF,
            NetworkKind::Quantile,
            &mut rng,
        );
        let mut s = ForwardScratch::default();
        let mut out = vec![0.0; 21];
        for k in 0..50 {
            let x: Vec<f32> = (0..9).map(|i| ((k * 9 + i) as f32 * 0.37).sin()).collect();
            net.forward_into(&x, &mut s, &mut out).unwrap();
            let x64: Vec<f64> = x.iter().map(|&v| f64::from(v)).collect();
            let r = net.forward_f64(&x64).unwrap();
            for (a, b) in out.iter().zip(&r) {
                assert!((f64::from(*a) - b).abs() < 1e-5);
            }
        }
    }
}
