//! Training: losses, a fast batched forward/backward in `f32`, Adam, and the epoch loop.
//!
//! Quantile loss (the paper's): `MSE(mean, y) + pinball(alpha/2; q_lo, y) + pinball(1 - alpha/2;
//! q_hi, y)`, each a mean over all `batch * A` elements, with
//! `pinball(tau; q, y) = max(tau (y - q), (tau - 1)(y - q))`.
//! Gaussian loss (ensemble members): `mean(0.5 (ln var + (y - mu)^2 / var))`, with
//! `var = softplus(raw) + 1e-6`.
//!
//! The batch is cut into fixed chunks of [`CHUNK_ROWS`] rows, processed on up to `threads`
//! threads; chunk gradients are summed in chunk order, so results do not depend on the
//! number of threads and the same seed and data give bit-identical weights.
//! Within a chunk the buffers are feature-major and the products use small register-blocked
//! kernels that vectorise over rows (the layer widths are too small for packed GEMM to pay).
//! Where the target has FMA (the default x86-64-v3 build, see `.cargo/config.toml`), the
//! kernels and the fast activations use fused multiply-adds; a baseline build uses separate
//! multiplies and adds, so it trains more slowly and its weights differ in the last bits
//! (each build on its own is still deterministic and independent of the thread count).
//!
//! [`train_controller`] and [`train_ensemble`](crate::train_ensemble) standardise the inputs
//! by default and fold the scaling back into the first layer ([`InputStandardizer`]), so the
//! saved network takes raw inputs; [`Trainer`] itself trains on the data it is given.

use rand::SeedableRng;
use rand::seq::SliceRandom;
use rand_chacha::ChaCha8Rng;

use crate::activations::{gelu_and_grad_fast, madd, tanh_fast};
use crate::adam::{Adam, AdamConfig};
use crate::config::{ControllerConfig, NetworkKind, softplus_f64};
use crate::controller::QuantileController;
use crate::error::{Error, Result};
use crate::network::{ACTIVATIONS, Activation, Mlp};
use crate::standardize::InputStandardizer;

/// Rows per work chunk of a batch.
pub const CHUNK_ROWS: usize = 256;

/// What the network is trained to minimise.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Objective {
    /// Quantile controller: output `[q_lo | mean | q_hi]`, miscoverage `alpha` in `(0, 1)`.
    Quantile {
        /// Target miscoverage; the quantiles are `alpha/2` and `1 - alpha/2`.
        alpha: f64,
    },
    /// Gaussian member: output `[mean | raw]`, `var = softplus(raw) + 1e-6`.
    GaussianNll,
}

impl Objective {
    fn output_factor(self) -> usize {
        match self {
            Self::Quantile { .. } => 3,
            Self::GaussianNll => 2,
        }
    }
}

/// Unchecked training settings; turn them into [`ValidTrainOptions`] with [`Self::check`].
#[derive(Debug, Clone, PartialEq)]
pub struct TrainOptions {
    epochs: usize,
    batch_size: usize,
    lr: f64,
    alpha: f64,
    seed: u64,
    validation_fraction: f64,
    lr_step_size: usize,
    lr_gamma: f64,
    threads: usize,
    adam: AdamConfig,
    standardize_inputs: bool,
}

impl Default for TrainOptions {
    fn default() -> Self {
        Self {
            epochs: 20,
            batch_size: 4064,
            lr: 0.01,
            alpha: 0.1,
            seed: 0,
            validation_fraction: 0.0,
            lr_step_size: 0,
            lr_gamma: 0.1,
            threads: 2,
            adam: AdamConfig::default(),
            standardize_inputs: true,
        }
    }
}

impl TrainOptions {
    /// Number of passes over the training rows. Default 20 (the authors' 7-DoF configs); `>= 1`.
    pub fn epochs(mut self, v: usize) -> Self {
        self.epochs = v;
        self
    }
    /// Rows per Adam step; the last batch of an epoch may be smaller. Default 4064; `>= 1`.
    pub fn batch_size(mut self, v: usize) -> Self {
        self.batch_size = v;
        self
    }
    /// Adam learning rate. Default 0.01; finite, `> 0`.
    pub fn lr(mut self, v: f64) -> Self {
        self.lr = v;
        self
    }
    /// Miscoverage of the quantile head (quantiles `alpha/2`, `1 - alpha/2`). Default 0.1; in `(0, 1)`.
    pub fn alpha(mut self, v: f64) -> Self {
        self.alpha = v;
        self
    }
    /// Seed for initialisation, validation split and shuffling. Default 0; any `u64`.
    pub fn seed(mut self, v: u64) -> Self {
        self.seed = v;
        self
    }
    /// Fraction of rows held out for validation. Default 0 (none); in `[0, 1)`.
    pub fn validation_fraction(mut self, v: f64) -> Self {
        self.validation_fraction = v;
        self
    }
    /// Multiply the learning rate by [`Self::lr_gamma`] every this many epochs (PyTorch
    /// `StepLR`, stepped per epoch). Default 0 (constant rate); any value.
    pub fn lr_step_size(mut self, v: usize) -> Self {
        self.lr_step_size = v;
        self
    }
    /// Decay factor of the step schedule. Default 0.1; in `(0, 1]`.
    pub fn lr_gamma(mut self, v: f64) -> Self {
        self.lr_gamma = v;
        self
    }
    /// Worker threads per step (results do not depend on it). Default 2; `>= 1`.
    pub fn threads(mut self, v: usize) -> Self {
        self.threads = v;
        self
    }
    /// Adam hyper-parameters. Default PyTorch's (0.9, 0.999, 1e-8).
    pub fn adam(mut self, v: AdamConfig) -> Self {
        self.adam = v;
        self
    }
    /// Train on inputs standardised to mean 0 and unit spread, then fold the scaling into the
    /// first layer so the saved network still takes raw inputs ([`InputStandardizer`]).
    /// Default `true`; `false` trains on the raw inputs, as the authors did.
    pub fn standardize_inputs(mut self, v: bool) -> Self {
        self.standardize_inputs = v;
        self
    }

    /// Checks every setting once.
    pub fn check(self) -> Result<ValidTrainOptions> {
        let pos = |name: &'static str, v: usize| {
            if v == 0 {
                Err(Error::InvalidParameter {
                    name,
                    value: 0.0,
                    range: ">= 1",
                })
            } else {
                Ok(())
            }
        };
        pos("epochs", self.epochs)?;
        pos("batch_size", self.batch_size)?;
        pos("threads", self.threads)?;
        if !(self.lr.is_finite() && self.lr > 0.0) {
            return Err(Error::InvalidParameter {
                name: "lr",
                value: self.lr,
                range: "(0, inf)",
            });
        }
        if !(self.alpha > 0.0 && self.alpha < 1.0) {
            return Err(Error::InvalidParameter {
                name: "alpha",
                value: self.alpha,
                range: "(0, 1)",
            });
        }
        if !(0.0..1.0).contains(&self.validation_fraction) {
            return Err(Error::InvalidParameter {
                name: "validation_fraction",
                value: self.validation_fraction,
                range: "[0, 1)",
            });
        }
        if !(self.lr_gamma > 0.0 && self.lr_gamma <= 1.0) {
            return Err(Error::InvalidParameter {
                name: "lr_gamma",
                value: self.lr_gamma,
                range: "(0, 1]",
            });
        }
        Adam::try_new(0, self.adam)?;
        Ok(ValidTrainOptions(self))
    }
}

/// Training settings that passed [`TrainOptions::check`].
#[derive(Debug, Clone, PartialEq)]
pub struct ValidTrainOptions(TrainOptions);

impl ValidTrainOptions {
    /// Epochs.
    pub fn epochs(&self) -> usize {
        self.0.epochs
    }
    /// Batch size.
    pub fn batch_size(&self) -> usize {
        self.0.batch_size
    }
    /// Base learning rate.
    pub fn lr(&self) -> f64 {
        self.0.lr
    }
    /// Quantile miscoverage.
    pub fn alpha(&self) -> f64 {
        self.0.alpha
    }
    /// Seed.
    pub fn seed(&self) -> u64 {
        self.0.seed
    }
    /// Validation fraction.
    pub fn validation_fraction(&self) -> f64 {
        self.0.validation_fraction
    }
    /// Worker threads.
    pub fn threads(&self) -> usize {
        self.0.threads
    }
    /// Whether inputs are standardised during training.
    pub fn standardize_inputs(&self) -> bool {
        self.0.standardize_inputs
    }
    /// Learning rate used in `epoch` (0-based) under the step schedule.
    pub fn lr_at_epoch(&self, epoch: usize) -> f64 {
        match epoch.checked_div(self.0.lr_step_size) {
            None => self.0.lr,
            Some(k) => self.0.lr * self.0.lr_gamma.powi(i32::try_from(k).unwrap_or(i32::MAX)),
        }
    }
    /// The same options with another seed (ensemble members).
    pub fn with_seed(&self, seed: u64) -> Self {
        let mut o = self.0.clone();
        o.seed = seed;
        Self(o)
    }
}

/// Training rows: `x` is `rows * in_dim` (`state ++ input`), `y` is `rows * out_dim` (action).
#[derive(Debug, Clone, PartialEq)]
pub struct TrainingData {
    x: Vec<f32>,
    y: Vec<f32>,
    in_dim: usize,
    out_dim: usize,
}

impl TrainingData {
    /// Checks shapes and rejects NaN/inf (naming row and column), then copies the data.
    pub fn from_f32(x: &[f32], y: &[f32], in_dim: usize, out_dim: usize) -> Result<Self> {
        Self::build(x.to_vec(), y.to_vec(), in_dim, out_dim)
    }

    /// As [`Self::from_f32`], converting `f64` to `f32` first.
    pub fn from_f64(x: &[f64], y: &[f64], in_dim: usize, out_dim: usize) -> Result<Self> {
        check_finite("x", x.iter().copied(), in_dim)?;
        check_finite("y", y.iter().copied(), out_dim)?;
        Self::build(
            x.iter().map(|&v| v as f32).collect(),
            y.iter().map(|&v| v as f32).collect(),
            in_dim,
            out_dim,
        )
    }

    fn build(x: Vec<f32>, y: Vec<f32>, in_dim: usize, out_dim: usize) -> Result<Self> {
        if in_dim == 0 {
            return Err(Error::InvalidDimension {
                field: "in_dim",
                value: 0,
            });
        }
        if out_dim == 0 {
            return Err(Error::InvalidDimension {
                field: "out_dim",
                value: 0,
            });
        }
        if !x.len().is_multiple_of(in_dim) {
            return Err(Error::RaggedRows {
                what: "x",
                len: x.len(),
                width: in_dim,
            });
        }
        if !y.len().is_multiple_of(out_dim) {
            return Err(Error::RaggedRows {
                what: "y",
                len: y.len(),
                width: out_dim,
            });
        }
        let rows = x.len() / in_dim;
        if y.len() / out_dim != rows {
            return Err(Error::DimensionMismatch {
                what: "y rows",
                expected: rows,
                got: y.len() / out_dim,
            });
        }
        if rows == 0 {
            return Err(Error::NotEnoughData {
                what: "training",
                needed: 1,
                got: 0,
            });
        }
        check_finite("x", x.iter().map(|&v| f64::from(v)), in_dim)?;
        check_finite("y", y.iter().map(|&v| f64::from(v)), out_dim)?;
        Ok(Self {
            x,
            y,
            in_dim,
            out_dim,
        })
    }

    /// Number of rows.
    pub fn rows(&self) -> usize {
        self.x.len() / self.in_dim
    }
    /// Input width (`S + L`).
    pub fn in_dim(&self) -> usize {
        self.in_dim
    }
    /// Target width (`A`).
    pub fn out_dim(&self) -> usize {
        self.out_dim
    }
    /// Inputs, row-major.
    pub fn x(&self) -> &[f32] {
        &self.x
    }
    /// Targets, row-major.
    pub fn y(&self) -> &[f32] {
        &self.y
    }
}

fn check_finite(what: &'static str, values: impl Iterator<Item = f64>, width: usize) -> Result<()> {
    for (i, v) in values.enumerate() {
        if !v.is_finite() || (v as f32).is_infinite() {
            return Err(Error::NonFinite {
                what,
                row: i / width.max(1),
                column: i % width.max(1),
                value: v,
            });
        }
    }
    Ok(())
}

/// Losses of one epoch, passed to the progress callback and returned in the history.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EpochReport {
    /// Epoch number, 1-based.
    pub epoch: usize,
    /// Total epochs.
    pub epochs: usize,
    /// Mean training loss over the epoch's batches, weighted by batch size.
    pub train_loss: f64,
    /// Loss on the held-out rows after the epoch, if any are held out.
    pub validation_loss: Option<f64>,
    /// Learning rate used in this epoch.
    pub lr: f64,
}

/// A trained model with its per-epoch history.
#[derive(Debug, Clone)]
pub struct Trained<M> {
    /// The model.
    pub model: M,
    /// One report per epoch.
    pub history: Vec<EpochReport>,
}

/// Rows per register block of the small-matrix kernels: two AVX2 vectors of `f32`.
const RB: usize = 16;
/// Row stride of the feature-major chunk buffers: [`CHUNK_ROWS`] plus one block, so that
/// the same rows of consecutive features do not all fall into the same L1 cache sets.
const STRIDE: usize = CHUNK_ROWS + RB;
/// Row blocks per feature row.
const SB: usize = STRIDE / RB;

/// One layer's weights laid out for [`dense`]: outputs in blocks of `J`, and per block `kd`
/// entries `[w(j0, k), ..., w(j0 + J - 1, k)]` (zero-padded past `od` outputs).
#[derive(Debug, Clone, Default)]
struct Packed {
    /// Outputs per block (see [`block_width`]).
    j: usize,
    /// Outputs.
    od: usize,
    /// Inner dimension.
    kd: usize,
    /// `od.div_ceil(j) * kd * j` weights.
    w: Vec<f32>,
    /// Bias padded to whole blocks (zeros for the backward product).
    b: Vec<f32>,
}

impl Packed {
    /// Packs the `od x kd` matrix `m(o, k)` with bias `bias` (or zeros).
    fn pack(
        &mut self,
        od: usize,
        kd: usize,
        m: impl Fn(usize, usize) -> f32,
        bias: Option<&[f32]>,
    ) {
        let j = block_width(od);
        let nb = od.div_ceil(j);
        self.j = j;
        self.od = od;
        self.kd = kd;
        self.w.clear();
        self.b.clear();
        for blk in 0..nb {
            for k in 0..kd {
                for jj in 0..j {
                    let o = blk * j + jj;
                    self.w.push(if o < od { m(o, k) } else { 0.0 });
                }
            }
            for jj in 0..j {
                let o = blk * j + jj;
                self.b
                    .push(bias.and_then(|b| b.get(o)).copied().unwrap_or(0.0));
            }
        }
    }
}

/// Outputs per register block: a width that divides `od` if there is one (no wasted lanes),
/// else 4 with padding. Up to 6 blocks of [`RB`] rows stay in the 16 AVX2 registers.
fn block_width(od: usize) -> usize {
    [6, 5, 4, 3]
        .into_iter()
        .find(|j| od.is_multiple_of(*j))
        .unwrap_or(4)
}

/// What [`dense`] does with each finished output block before storing it.
enum Epilogue<'a> {
    /// Store as is.
    Identity,
    /// Store GELU, and its derivative into the slice.
    Gelu(&'a mut [f32]),
    /// Store tanh, and its derivative into the slice.
    Tanh(&'a mut [f32]),
    /// Store times the slice (the activation derivative in the backward pass).
    Mul(&'a [f32]),
}

/// `out[o][r] = epilogue(b[o] + sum_k w(o, k) x[k][r])` for the first `blocks` row blocks,
/// all buffers feature-major with row stride [`STRIDE`].
fn dense(p: &Packed, x: &[f32], blocks: usize, out: &mut [f32], ep: Epilogue<'_>) {
    match p.j {
        6 => dense_j::<6>(p, x, blocks, out, ep),
        5 => dense_j::<5>(p, x, blocks, out, ep),
        3 => dense_j::<3>(p, x, blocks, out, ep),
        _ => dense_j::<4>(p, x, blocks, out, ep),
    }
}

/// [`dense`] for `J` outputs per block: `J x RB` accumulators live in registers while the
/// inner dimension is swept (fused multiply-add where the target has it, see [`madd`]).
fn dense_j<const J: usize>(
    p: &Packed,
    x: &[f32],
    blocks: usize,
    out: &mut [f32],
    mut ep: Epilogue<'_>,
) {
    let (xb, _) = x.as_chunks::<RB>();
    let (w, _) = p.w.as_chunks::<J>();
    let (bias, _) = p.b.as_chunks::<J>();
    let (ob, _) = out.as_chunks_mut::<RB>();
    for rb in 0..blocks {
        for (jb, (wj, bj)) in w.chunks_exact(p.kd).zip(bias).enumerate() {
            let mut acc = [[0.0f32; RB]; J];
            for (a, &b) in acc.iter_mut().zip(bj) {
                *a = [b; RB];
            }
            for (k, wk) in wj.iter().enumerate() {
                let xv = &xb[k * SB + rb];
                for (a, &wv) in acc.iter_mut().zip(wk) {
                    for (a, &xl) in a.iter_mut().zip(xv) {
                        *a = madd(wv, xl, *a);
                    }
                }
            }
            for (jj, a) in acc.iter().enumerate() {
                let o = jb * J + jj;
                if o >= p.od {
                    break;
                }
                let idx = o * SB + rb;
                let dst = &mut ob[idx];
                match &mut ep {
                    Epilogue::Identity => *dst = *a,
                    Epilogue::Gelu(d) => {
                        let (db, _) = d.as_chunks_mut::<RB>();
                        let dd = &mut db[idx];
                        for l in 0..RB {
                            let (g, gd) = gelu_and_grad_fast(a[l]);
                            dst[l] = g;
                            dd[l] = gd;
                        }
                    }
                    Epilogue::Tanh(d) => {
                        let (db, _) = d.as_chunks_mut::<RB>();
                        let dd = &mut db[idx];
                        for l in 0..RB {
                            let t = tanh_fast(a[l]);
                            dst[l] = t;
                            dd[l] = madd(-t, t, 1.0);
                        }
                    }
                    Epilogue::Mul(d) => {
                        let (db, _) = d.as_chunks::<RB>();
                        let dd = &db[idx];
                        for l in 0..RB {
                            dst[l] = a[l] * dd[l];
                        }
                    }
                }
            }
        }
    }
}

/// Per-chunk buffers for forward and backward, feature-major (`buf[c * STRIDE + r]` for
/// feature `c` of row `r`), so that the kernels vectorise over rows whatever the (small)
/// layer widths. Rows past the chunk's end up to a whole [`RB`] block are computed and
/// ignored.
#[derive(Debug, Clone, Default)]
struct Chunk {
    /// `acts[l]` is the input to layer `l` (`acts[6]` the output).
    acts: Vec<Vec<f32>>,
    /// `derivs[l]`: activation derivative after layer `l` (`l < 5`).
    derivs: Vec<Vec<f32>>,
    /// `dz[l]`: gradient w.r.t. the pre-activation output of layer `l`.
    dz: Vec<Vec<f32>>,
    y: Vec<f32>,
    /// Per-row loss sums (quantile objective).
    row_loss: Vec<f32>,
}

/// What one chunk contributes: its gradient and loss sum, kept apart so that they are
/// reduced in chunk order.
#[derive(Debug, Clone, Default)]
struct ChunkResult {
    grads: Vec<f32>,
    loss_sum: f64,
}

impl Chunk {
    fn new(mlp: &Mlp) -> Self {
        let layers = mlp.layers();
        let buf = |w: usize| vec![0.0; STRIDE * w.next_multiple_of(ROW_PAD)];
        let mut acts = vec![buf(mlp.in_dim())];
        acts.extend(layers.iter().map(|l| buf(l.out_dim())));
        Self {
            acts,
            derivs: layers.iter().map(|l| buf(l.out_dim())).collect(),
            dz: layers.iter().map(|l| buf(l.out_dim())).collect(),
            y: Vec::new(),
            row_loss: vec![0.0; STRIDE],
        }
    }

    /// Gathers `rows` of `data`, runs forward, loss, and (if `backward`) backward.
    #[allow(clippy::too_many_arguments)]
    fn run(
        &mut self,
        res: &mut ChunkResult,
        mlp: &Mlp,
        packed: &[(Packed, Packed)],
        objective: Objective,
        data: &TrainingData,
        rows: &[usize],
        scale: f32,
        backward: bool,
    ) {
        let n = rows.len();
        let blocks = n.div_ceil(RB);
        let (iw, ow) = (data.in_dim, data.out_dim);
        self.y.resize(STRIDE * ow, 0.0);
        let x0 = &mut self.acts[0];
        for (r, &row) in rows.iter().enumerate() {
            for (k, &v) in data.x[row * iw..(row + 1) * iw].iter().enumerate() {
                x0[k * STRIDE + r] = v;
            }
            for (k, &v) in data.y[row * ow..(row + 1) * ow].iter().enumerate() {
                self.y[k * STRIDE + r] = v;
            }
        }
        let layers = mlp.layers();
        for (l, ((fwd, _), act)) in packed.iter().zip(ACTIVATIONS).enumerate() {
            let (lo, hi) = self.acts.split_at_mut(l + 1);
            let d = &mut self.derivs[l][..];
            let ep = match act {
                Activation::Gelu => Epilogue::Gelu(d),
                Activation::Tanh => Epilogue::Tanh(d),
                Activation::Identity => Epilogue::Identity,
            };
            dense(fwd, &lo[l], blocks, &mut hi[0], ep);
        }
        res.loss_sum = loss_and_output_grad(
            objective,
            &self.acts[6],
            &self.y,
            ow,
            n,
            scale,
            &mut self.dz[5],
            &mut self.row_loss,
        );
        if !backward {
            return;
        }
        let mut offset = 0;
        let mut offsets = [0usize; 6];
        for (l, layer) in layers.iter().enumerate() {
            offsets[l] = offset;
            offset += layer.weight().len() + layer.bias().len();
        }
        for l in (0..6).rev() {
            let layer = &layers[l];
            let (i, o) = (layer.in_dim(), layer.out_dim());
            let (gw, gb) = res.grads[offsets[l]..offsets[l] + o * i + o].split_at_mut(o * i);
            let (dz_lo, dz_hi) = self.dz.split_at_mut(l);
            let dz = &dz_hi[0];
            // dW = dz^T x (o x i).
            weight_grad(dz, o, &self.acts[l], i, n, gw);
            for (b, row) in gb.iter_mut().zip(dz.chunks_exact(STRIDE)) {
                *b = sum_f32(&row[..n]);
            }
            if l > 0 {
                // dx = dz W (n x i), then times the activation derivative of layer l - 1.
                let ep = Epilogue::Mul(&self.derivs[l - 1]);
                dense(&packed[l].1, dz, blocks, &mut dz_lo[l - 1], ep);
            }
        }
    }
}

/// Sum in eight lanes (vectorised), lanes then added in a fixed order.
fn sum_f32(v: &[f32]) -> f32 {
    let (blocks, rest) = v.as_chunks::<8>();
    let mut acc = [0.0f32; 8];
    for b in blocks {
        for (a, x) in acc.iter_mut().zip(b) {
            *a += x;
        }
    }
    let mut s = ((acc[0] + acc[4]) + (acc[1] + acc[5])) + ((acc[2] + acc[6]) + (acc[3] + acc[7]));
    for x in rest {
        s += x;
    }
    s
}

/// Rows per feature of the chunk buffers, in blocks of 8 lanes.
const SV: usize = STRIDE / 8;
/// Feature rows of every chunk buffer are allocated in multiples of this, so that
/// [`weight_grad`] may read whole blocks of rows (the extra rows stay zero).
const ROW_PAD: usize = 12;

/// `out (o x i) = dz^T x` over the first `n` rows, i.e. `out[j][k] = sum_r dz[j][r] x[k][r]`
/// (feature-major inputs): the weight gradient. Blocks of `J x K` outputs are accumulated
/// in 8-lane registers along the rows, then each is summed over its lanes in a fixed order.
fn weight_grad(dz: &[f32], o: usize, x: &[f32], i: usize, n: usize, out: &mut [f32]) {
    // The block shape with the fewest padded products for this layer.
    let cost = |(j, k): (usize, usize)| o.next_multiple_of(j) * i.next_multiple_of(k);
    let best = [(3, 3), (4, 2), (2, 4)]
        .into_iter()
        .min_by_key(|&s| cost(s))
        .unwrap_or((3, 3));
    match best {
        (4, 2) => weight_grad_jk::<4, 2>(dz, o, x, i, n, out),
        (2, 4) => weight_grad_jk::<2, 4>(dz, o, x, i, n, out),
        _ => weight_grad_jk::<3, 3>(dz, o, x, i, n, out),
    }
}

/// `a += x * y` lane-wise (one vector fma, or a multiply and an add, see [`madd`]).
#[inline(always)]
fn madd8(a: &mut [f32; 8], x: &[f32; 8], y: &[f32; 8]) {
    for l in 0..8 {
        a[l] = madd(x[l], y[l], a[l]);
    }
}

/// Lane-wise products of `J` rows of `dz` with `K` rows of `x` summed over the first `nv`
/// 8-row blocks, in `J x K` 8-lane accumulators. Not inlined: inside the caller, LLVM
/// vectorised the fused multiply-adds badly (scalar, or with the accumulators in memory).
#[inline(never)]
fn block_products<const J: usize, const K: usize>(
    d: &[[[f32; 8]; SV]; J],
    xr: &[[[f32; 8]; SV]; K],
    nv: usize,
) -> [[[f32; 8]; K]; J] {
    let mut acc = [[[0.0f32; 8]; K]; J];
    for v in 0..nv.min(SV) {
        for jj in 0..J {
            for kk in 0..K {
                madd8(&mut acc[jj][kk], &d[jj][v], &xr[kk][v]);
            }
        }
    }
    acc
}

/// [`weight_grad`] with `J x K` output blocks (`J, K <= ROW_PAD`).
fn weight_grad_jk<const J: usize, const K: usize>(
    dz: &[f32],
    o: usize,
    x: &[f32],
    i: usize,
    n: usize,
    out: &mut [f32],
) {
    let (dz_rows, _) = dz.as_chunks::<8>().0.as_chunks::<SV>();
    let (x_rows, _) = x.as_chunks::<8>().0.as_chunks::<SV>();
    let nv = (n / 8).min(SV);
    let tail = nv * 8..n.min(STRIDE);
    for j0 in (0..o).step_by(J) {
        let Some(d) = dz_rows
            .get(j0..j0 + J)
            .and_then(|d| <&[_; J]>::try_from(d).ok())
        else {
            debug_assert!(false, "weight_grad: dz rows not padded");
            return;
        };
        for k0 in (0..i).step_by(K) {
            let Some(xr) = x_rows
                .get(k0..k0 + K)
                .and_then(|x| <&[_; K]>::try_from(x).ok())
            else {
                debug_assert!(false, "weight_grad: x rows not padded");
                return;
            };
            let acc = block_products::<J, K>(d, xr, nv);
            for (jj, (aj, dj)) in acc.iter().zip(d).enumerate() {
                if j0 + jj >= o {
                    break;
                }
                for (kk, (a, xk)) in aj.iter().zip(xr).enumerate() {
                    if k0 + kk >= i {
                        break;
                    }
                    let mut s = ((a[0] + a[4]) + (a[1] + a[5])) + ((a[2] + a[6]) + (a[3] + a[7]));
                    for r in tail.clone() {
                        s = madd(dj[r / 8][r % 8], xk[r / 8][r % 8], s);
                    }
                    out[(j0 + jj) * i + k0 + kk] = s;
                }
            }
        }
    }
}

/// Sum of the per-element loss terms of the first `n` rows of `out` against `y` (not yet
/// divided by the element count; feature-major) and the gradient `scale * d(sum)/d(out)`
/// written to `grad` (zero on the padding rows of the last block).
#[allow(clippy::too_many_arguments)]
fn loss_and_output_grad(
    objective: Objective,
    out: &[f32],
    y: &[f32],
    a: usize,
    n: usize,
    scale: f32,
    grad: &mut [f32],
    row_loss: &mut [f32],
) -> f64 {
    let np = n.div_ceil(RB) * RB;
    let f = objective.output_factor();
    for g in grad.chunks_exact_mut(STRIDE).take(f * a) {
        g[n..np].fill(0.0);
    }
    match objective {
        Objective::Quantile { alpha } => {
            let tau_lo = (alpha / 2.0) as f32;
            let tau_hi = (1.0 - alpha / 2.0) as f32;
            let rl = &mut row_loss[..n];
            rl.fill(0.0);
            // Per row, terms are added in the same order as a row-major loop over j would.
            for j in 0..a {
                let t = &y[j * STRIDE..][..n];
                let ql = &out[j * STRIDE..][..n];
                let m = &out[(a + j) * STRIDE..][..n];
                let qh = &out[(2 * a + j) * STRIDE..][..n];
                let (g_lo, rest) = grad.split_at_mut((a + j) * STRIDE);
                let (g_m, g_hi) = rest.split_at_mut((a) * STRIDE);
                let g_lo = &mut g_lo[j * STRIDE..][..n];
                let g_m = &mut g_m[..n];
                let g_hi = &mut g_hi[..n];
                for r in 0..n {
                    let e = m[r] - t[r];
                    rl[r] += e * e;
                    g_m[r] = scale * 2.0 * e;
                    let (pl, gl) = pinball(tau_lo, t[r] - ql[r]);
                    let (ph, gh) = pinball(tau_hi, t[r] - qh[r]);
                    rl[r] += pl + ph;
                    g_lo[r] = scale * gl;
                    g_hi[r] = scale * gh;
                }
            }
            rl.iter().map(|&v| f64::from(v)).sum()
        }
        Objective::GaussianNll => {
            let mut total = 0.0f64;
            for r in 0..n {
                let mut row = 0.0f64;
                for j in 0..a {
                    let (mu, raw) = (
                        f64::from(out[j * STRIDE + r]),
                        f64::from(out[(a + j) * STRIDE + r]),
                    );
                    let var = softplus_f64(raw) + 1e-6;
                    let e = f64::from(y[j * STRIDE + r]) - mu;
                    row += 0.5 * (var.ln() + e * e / var);
                    let s = f64::from(scale);
                    grad[j * STRIDE + r] = (s * (-e / var)) as f32;
                    let dvar = 0.5 * (1.0 / var - e * e / (var * var));
                    let sig = 1.0 / (1.0 + (-raw).exp());
                    grad[(a + j) * STRIDE + r] = (s * dvar * sig) as f32;
                }
                total += row;
            }
            total
        }
    }
}

/// Pinball loss `max(tau u, (tau - 1) u)` at `u = y - q` and its derivative w.r.t. `q`
/// (half of each side at the kink, as `torch.max` splits ties).
#[inline]
fn pinball(tau: f32, u: f32) -> (f32, f32) {
    let loss = (tau * u).max((tau - 1.0) * u);
    let grad = if u > 0.0 {
        -tau
    } else if u < 0.0 {
        1.0 - tau
    } else {
        0.5 - tau
    };
    (loss, grad)
}

/// A network with its optimiser state: one Adam step at a time on chosen rows.
#[derive(Debug, Clone)]
pub struct Trainer {
    mlp: Mlp,
    objective: Objective,
    adam: Adam,
    threads: usize,
    /// Per chunk of the batch, its result.
    chunks: Vec<ChunkResult>,
    /// Per worker thread, buffers reused from chunk to chunk (they stay in cache).
    scratch: Vec<Chunk>,
    /// Per layer, the weights packed for the forward and the backward (`W^T`) kernel.
    packed: Vec<(Packed, Packed)>,
    grads: Vec<f32>,
}

impl Trainer {
    /// Wraps `mlp` for training towards `objective`, with `threads` workers (`>= 1`) and Adam
    /// settings `adam`.
    pub fn try_new(
        mlp: Mlp,
        objective: Objective,
        threads: usize,
        adam: AdamConfig,
    ) -> Result<Self> {
        if let Objective::Quantile { alpha } = objective
            && !(alpha > 0.0 && alpha < 1.0)
        {
            return Err(Error::InvalidParameter {
                name: "alpha",
                value: alpha,
                range: "(0, 1)",
            });
        }
        if !mlp.out_dim().is_multiple_of(objective.output_factor()) {
            return Err(Error::DimensionMismatch {
                what: "network output (multiple of the head factor)",
                expected: mlp.out_dim() / objective.output_factor() * objective.output_factor(),
                got: mlp.out_dim(),
            });
        }
        let n = mlp.num_parameters();
        Ok(Self {
            adam: Adam::try_new(n, adam)?,
            objective,
            threads: threads.max(1),
            chunks: Vec::new(),
            scratch: Vec::new(),
            packed: Vec::new(),
            grads: vec![0.0; n],
            mlp,
        })
    }

    /// The network being trained.
    pub fn mlp(&self) -> &Mlp {
        &self.mlp
    }
    /// The network, consuming the trainer.
    pub fn into_mlp(self) -> Mlp {
        self.mlp
    }

    fn check(&self, data: &TrainingData, rows: &[usize]) -> Result<()> {
        if data.in_dim != self.mlp.in_dim() {
            return Err(Error::DimensionMismatch {
                what: "training x width",
                expected: self.mlp.in_dim(),
                got: data.in_dim,
            });
        }
        let a = self.mlp.out_dim() / self.objective.output_factor();
        if data.out_dim != a {
            return Err(Error::DimensionMismatch {
                what: "training y width",
                expected: a,
                got: data.out_dim,
            });
        }
        if rows.is_empty() {
            return Err(Error::NotEnoughData {
                what: "batch",
                needed: 1,
                got: 0,
            });
        }
        if let Some(&bad) = rows.iter().find(|&&r| r >= data.rows()) {
            return Err(Error::DimensionMismatch {
                what: "row index (must be < rows)",
                expected: data.rows(),
                got: bad,
            });
        }
        Ok(())
    }

    /// Runs all chunks of `rows` (forward, loss and optionally backward); returns the loss
    /// (mean over `rows * A` elements) and leaves the summed gradient in `self.grads`.
    fn evaluate(&mut self, data: &TrainingData, rows: &[usize], backward: bool) -> Result<f64> {
        self.check(data, rows)?;
        let n_chunks = rows.len().div_ceil(CHUNK_ROWS);
        while self.chunks.len() < n_chunks {
            self.chunks.push(ChunkResult {
                grads: vec![0.0; self.mlp.num_parameters()],
                loss_sum: 0.0,
            });
        }
        let elements = (rows.len() * data.out_dim) as f64;
        let scale = (1.0 / elements) as f32;
        let layers = self.mlp.layers();
        self.packed.resize_with(layers.len(), Default::default);
        for (layer, (fwd, bwd)) in layers.iter().zip(&mut self.packed) {
            let (i, o, w) = (layer.in_dim(), layer.out_dim(), layer.weight());
            fwd.pack(o, i, |r, k| w[r * i + k], Some(layer.bias()));
            bwd.pack(i, o, |r, k| w[k * i + r], None);
        }
        let (mlp, objective, packed) = (&self.mlp, self.objective, &self.packed[..]);
        let chunks = &mut self.chunks[..n_chunks];
        let threads = self.threads.min(n_chunks);
        let per_thread = n_chunks.div_ceil(threads);
        while self.scratch.len() < n_chunks.div_ceil(per_thread) {
            self.scratch.push(Chunk::new(mlp));
        }
        let scratch = &mut self.scratch[..];
        let work = |first: usize, group: &mut [ChunkResult], c: &mut Chunk| {
            for (k, res) in group.iter_mut().enumerate() {
                let start = (first + k) * CHUNK_ROWS;
                let end = (start + CHUNK_ROWS).min(rows.len());
                c.run(
                    res,
                    mlp,
                    packed,
                    objective,
                    data,
                    &rows[start..end],
                    scale,
                    backward,
                );
            }
        };
        let mut groups = chunks.chunks_mut(per_thread).zip(scratch).enumerate();
        if threads <= 1 {
            if let Some((_, (group, c))) = groups.next() {
                work(0, group, c);
            }
        } else {
            let panicked = std::thread::scope(|s| {
                let first = groups.next();
                let handles: Vec<_> = groups
                    .map(|(g, (group, c))| s.spawn(move || work(g * per_thread, group, c)))
                    .collect();
                if let Some((_, (group, c))) = first {
                    work(0, group, c);
                }
                let failed: Vec<bool> = handles.into_iter().map(|h| h.join().is_err()).collect();
                failed.contains(&true)
            });
            if panicked {
                return Err(Error::WorkerPanicked);
            }
        }
        let chunks = &self.chunks[..n_chunks];
        let loss = chunks.iter().map(|c| c.loss_sum).sum::<f64>() / elements;
        if backward {
            self.grads.fill(0.0);
            for c in chunks {
                for (g, v) in self.grads.iter_mut().zip(&c.grads) {
                    *g += v;
                }
            }
        }
        Ok(loss)
    }

    /// Loss on `rows` without changing anything.
    pub fn loss(&mut self, data: &TrainingData, rows: &[usize]) -> Result<f64> {
        self.evaluate(data, rows, false)
    }

    /// Loss and gradient (flat, layer order `w0, b0, ..., w5, b5`) on `rows`.
    pub fn loss_and_gradient(
        &mut self,
        data: &TrainingData,
        rows: &[usize],
    ) -> Result<(f64, Vec<f32>)> {
        let loss = self.evaluate(data, rows, true)?;
        Ok((loss, self.grads.clone()))
    }

    /// One Adam step on `rows` with learning rate `lr`; returns the loss before the step.
    pub fn step(&mut self, data: &TrainingData, rows: &[usize], lr: f64) -> Result<f64> {
        let loss = self.evaluate(data, rows, true)?;
        let (adam, grads) = (&mut self.adam, &self.grads);
        self.mlp
            .update_parameters(|params| adam.step(params, grads, lr))?;
        Ok(loss)
    }

    /// The epoch loop: shuffle with a seeded RNG each epoch, step through batches, report.
    pub fn fit(
        &mut self,
        data: &TrainingData,
        options: &ValidTrainOptions,
        rng: &mut ChaCha8Rng,
        progress: &mut dyn FnMut(&EpochReport),
    ) -> Result<Vec<EpochReport>> {
        let mut all: Vec<usize> = (0..data.rows()).collect();
        let n_val = (options.validation_fraction() * data.rows() as f64).round() as usize;
        if n_val > 0 {
            all.shuffle(rng);
        }
        if n_val >= data.rows() {
            return Err(Error::NotEnoughData {
                what: "training after validation split",
                needed: n_val + 1,
                got: data.rows(),
            });
        }
        let (val, train) = all.split_at(n_val);
        let mut train = train.to_vec();
        let mut history = Vec::with_capacity(options.epochs());
        for epoch in 0..options.epochs() {
            let lr = options.lr_at_epoch(epoch);
            train.shuffle(rng);
            let mut sum = 0.0;
            for batch in train.chunks(options.batch_size()) {
                sum += self.step(data, batch, lr)? * batch.len() as f64;
            }
            let validation_loss = if val.is_empty() {
                None
            } else {
                Some(self.loss(data, val)?)
            };
            let report = EpochReport {
                epoch: epoch + 1,
                epochs: options.epochs(),
                train_loss: sum / train.len() as f64,
                validation_loss,
                lr,
            };
            progress(&report);
            history.push(report);
        }
        Ok(history)
    }
}

/// Trains a quantile controller from scratch: PyTorch-default init from `options.seed()`,
/// then [`Trainer::fit`] with the paper's loss at `options.alpha()`.
pub fn train_controller(
    config: ControllerConfig,
    data: &TrainingData,
    options: &ValidTrainOptions,
    progress: &mut dyn FnMut(&EpochReport),
) -> Result<Trained<QuantileController>> {
    config.validate()?;
    let mut rng = ChaCha8Rng::seed_from_u64(options.seed());
    let mlp = Mlp::init(&config, NetworkKind::Quantile, &mut rng);
    let mut trainer = Trainer::try_new(
        mlp,
        Objective::Quantile {
            alpha: options.alpha(),
        },
        options.threads(),
        options.0.adam,
    )?;
    let prepared = PreparedData::new(data, options)?;
    let history = trainer.fit(prepared.data(), options, &mut rng, progress)?;
    let mlp = prepared.raw_input_network(trainer.mlp())?;
    let mut meta = crate::config::ModelMetadata::new(NetworkKind::Quantile, config);
    meta.alpha = Some(options.alpha());
    meta.seed = Some(options.seed());
    meta.epochs = Some(options.epochs());
    let model = QuantileController::try_new(mlp, meta)?;
    Ok(Trained { model, history })
}

/// The rows a trainer sees: standardised once when the options ask for it (an ensemble's
/// members share them), and how to turn the trained network back into one on raw inputs.
pub(crate) struct PreparedData<'a> {
    data: std::borrow::Cow<'a, TrainingData>,
    standardizer: Option<InputStandardizer>,
}

impl<'a> PreparedData<'a> {
    pub(crate) fn new(data: &'a TrainingData, options: &ValidTrainOptions) -> Result<Self> {
        if !options.standardize_inputs() {
            return Ok(Self {
                data: std::borrow::Cow::Borrowed(data),
                standardizer: None,
            });
        }
        let standardizer = InputStandardizer::fit(data);
        Ok(Self {
            data: std::borrow::Cow::Owned(standardizer.apply(data)?),
            standardizer: Some(standardizer),
        })
    }

    /// What to train on.
    pub(crate) fn data(&self) -> &TrainingData {
        &self.data
    }

    /// `mlp`, trained on [`Self::data`], as a network on raw inputs.
    pub(crate) fn raw_input_network(&self, mlp: &Mlp) -> Result<Mlp> {
        match &self.standardizer {
            Some(st) => st.fold_into(mlp),
            None => Ok(mlp.clone()),
        }
    }
}

/// Adam settings of validated options (crate-internal).
pub(crate) fn adam_config(options: &ValidTrainOptions) -> AdamConfig {
    options.0.adam
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::activations::{gelu_f64, gelu_grad_f64};

    /// Reference loss in `f64` from flat `f64` parameters (layer order `w0, b0, ...`).
    fn loss_f64(
        shapes: &[(usize, usize)],
        p: &[f64],
        objective: Objective,
        data: &TrainingData,
    ) -> f64 {
        let a = data.out_dim();
        let mut total = 0.0;
        for (x, y) in data
            .x()
            .chunks_exact(data.in_dim())
            .zip(data.y().chunks_exact(a))
        {
            let mut cur: Vec<f64> = x.iter().map(|&v| f64::from(v)).collect();
            let mut off = 0;
            for (l, &(o, i)) in shapes.iter().enumerate() {
                let w = &p[off..off + o * i];
                let b = &p[off + o * i..off + o * i + o];
                off += o * i + o;
                let mut next: Vec<f64> = (0..o)
                    .map(|r| b[r] + (0..i).map(|c| w[r * i + c] * cur[c]).sum::<f64>())
                    .collect();
                match ACTIVATIONS[l] {
                    Activation::Gelu => next.iter_mut().for_each(|v| *v = gelu_f64(*v)),
                    Activation::Tanh => next.iter_mut().for_each(|v| *v = v.tanh()),
                    Activation::Identity => {}
                }
                cur = next;
            }
            for j in 0..a {
                let t = f64::from(y[j]);
                match objective {
                    Objective::Quantile { alpha } => {
                        let pin = |tau: f64, q: f64| (tau * (t - q)).max((tau - 1.0) * (t - q));
                        total += (cur[a + j] - t).powi(2)
                            + pin(alpha / 2.0, cur[j])
                            + pin(1.0 - alpha / 2.0, cur[2 * a + j]);
                    }
                    Objective::GaussianNll => {
                        let var = softplus_f64(cur[a + j]) + 1e-6;
                        total += 0.5 * (var.ln() + (t - cur[j]).powi(2) / var);
                    }
                }
            }
        }
        total / (data.y().len() as f64)
    }

    fn synthetic(rows: usize, config: ControllerConfig, seed: u64, noise: f32) -> TrainingData {
        use rand::Rng;
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let (i, a) = (config.in_dim(), config.action_dim);
        let mut x = Vec::with_capacity(rows * i);
        let mut y = Vec::with_capacity(rows * a);
        for _ in 0..rows {
            let xr: Vec<f32> = (0..i).map(|_| rng.random::<f32>() * 2.0 - 1.0).collect();
            for j in 0..a {
                let base = (xr[j % i] * 2.0).sin() * 0.5 + 0.3 * xr[(j + 1) % i];
                y.push(base + noise * (rng.random::<f32>() * 2.0 - 1.0));
            }
            x.extend(xr);
        }
        TrainingData::from_f32(&x, &y, i, a).unwrap()
    }

    fn check_gradient(objective: Objective, kind: NetworkKind) {
        let config = ControllerConfig::try_new(3, 2, 8, 3).unwrap();
        let data = synthetic(40, config, 11, 0.3);
        let mlp = Mlp::init(&config, kind, &mut ChaCha8Rng::seed_from_u64(4));
        let shapes = config.layer_shapes(kind);
        let mut trainer =
            Trainer::try_new(mlp.clone(), objective, 1, AdamConfig::default()).unwrap();
        let rows: Vec<usize> = (0..data.rows()).collect();
        let (loss, grad) = trainer.loss_and_gradient(&data, &rows).unwrap();
        let params: Vec<f64> = mlp
            .layers()
            .iter()
            .flat_map(|l| l.weight().iter().chain(l.bias()))
            .map(|&v| f64::from(v))
            .collect();
        let l64 = loss_f64(&shapes, &params, objective, &data);
        assert!(
            (loss - l64).abs() < 1e-5 * (1.0 + l64.abs()),
            "loss {loss} vs {l64}"
        );
        let h = 1e-6;
        let mut worst = 0.0f64;
        for k in 0..params.len() {
            let mut p = params.clone();
            p[k] += h;
            let up = loss_f64(&shapes, &p, objective, &data);
            p[k] -= 2.0 * h;
            let down = loss_f64(&shapes, &p, objective, &data);
            let fd = (up - down) / (2.0 * h);
            let err = (fd - f64::from(grad[k])).abs() / (1e-4 + fd.abs());
            worst = worst.max(err);
            assert!(err < 2e-3, "param {k}: fd {fd} vs analytic {}", grad[k]);
        }
        eprintln!("{objective:?}: worst relative gradient error {worst:.2e}");
    }

    #[test]
    fn quantile_gradient_matches_finite_differences() {
        check_gradient(Objective::Quantile { alpha: 0.1 }, NetworkKind::Quantile);
    }

    #[test]
    fn gaussian_gradient_matches_finite_differences() {
        check_gradient(Objective::GaussianNll, NetworkKind::Gaussian);
    }

    #[test]
    fn pinball_matches_definition() {
        assert_eq!(pinball(0.05, 2.0), (0.1, -0.05));
        assert_eq!(pinball(0.05, -2.0), (1.9, 0.95));
        assert_eq!(pinball(0.95, 0.0).0, 0.0);
        let _ = gelu_grad_f64(0.0);
    }

    #[test]
    fn gradient_does_not_depend_on_thread_count() {
        let config = ControllerConfig::PAPER_7DOF;
        let data = synthetic(1000, config, 2, 0.1);
        let mlp = Mlp::init(
            &config,
            NetworkKind::Quantile,
            &mut ChaCha8Rng::seed_from_u64(1),
        );
        let rows: Vec<usize> = (0..1000).rev().collect();
        let obj = Objective::Quantile { alpha: 0.1 };
        let g1 = Trainer::try_new(mlp.clone(), obj, 1, AdamConfig::default())
            .unwrap()
            .loss_and_gradient(&data, &rows)
            .unwrap();
        let g3 = Trainer::try_new(mlp, obj, 3, AdamConfig::default())
            .unwrap()
            .loss_and_gradient(&data, &rows)
            .unwrap();
        assert_eq!(g1.0.to_bits(), g3.0.to_bits());
        assert!(
            g1.1.iter()
                .zip(&g3.1)
                .all(|(a, b)| a.to_bits() == b.to_bits())
        );
    }

    #[test]
    fn same_seed_and_data_give_bit_identical_weights() {
        let config = ControllerConfig::PAPER_7DOF;
        let data = synthetic(700, config, 3, 0.1);
        let opts = TrainOptions::default()
            .epochs(3)
            .batch_size(256)
            .seed(17)
            .validation_fraction(0.2)
            .check()
            .unwrap();
        let a = train_controller(config, &data, &opts, &mut |_| {}).unwrap();
        let b = train_controller(config, &data, &opts, &mut |_| {}).unwrap();
        assert_eq!(a.model, b.model);
        let bits = |m: &QuantileController| {
            m.mlp()
                .layers()
                .iter()
                .flat_map(|l| {
                    l.weight()
                        .iter()
                        .chain(l.bias())
                        .map(|v| v.to_bits())
                        .collect::<Vec<_>>()
                })
                .collect::<Vec<_>>()
        };
        assert_eq!(bits(&a.model), bits(&b.model));
        assert_eq!(a.history, b.history);
        let c = train_controller(config, &data, &opts.with_seed(18), &mut |_| {}).unwrap();
        assert_ne!(bits(&a.model), bits(&c.model));
    }

    #[test]
    fn same_seed_gives_byte_identical_files() {
        let config = ControllerConfig::PAPER_7DOF;
        let data = synthetic(600, config, 4, 0.1);
        let opts = TrainOptions::default()
            .epochs(2)
            .batch_size(256)
            .seed(5)
            .check()
            .unwrap();
        let dir = tempfile::tempdir().unwrap();
        let mut files = Vec::new();
        for (k, threads) in [1usize, 2].into_iter().enumerate() {
            let o = TrainOptions::default()
                .epochs(opts.epochs())
                .batch_size(opts.batch_size())
                .seed(opts.seed())
                .threads(threads)
                .check()
                .unwrap();
            let t = train_controller(config, &data, &o, &mut |_| {}).unwrap();
            let p = dir.path().join(format!("run{k}.safetensors"));
            t.model.save(&p).unwrap();
            files.push(std::fs::read(&p).unwrap());
        }
        assert_eq!(files[0], files[1]);
    }

    #[test]
    fn training_lowers_loss_and_quantiles_cover_about_90_percent() {
        let config = ControllerConfig::try_new(2, 1, 16, 2).unwrap();
        let data = synthetic(3000, config, 5, 0.2);
        let opts = TrainOptions::default()
            .epochs(150)
            .batch_size(256)
            .seed(1)
            .validation_fraction(0.1)
            .check()
            .unwrap();
        let mut seen = 0;
        let trained = train_controller(config, &data, &opts, &mut |r| {
            seen += 1;
            assert!(r.validation_loss.is_some());
        })
        .unwrap();
        assert_eq!(seen, 150);
        let h = &trained.history;
        eprintln!(
            "loss: first {:.4}, last {:.4}",
            h[0].train_loss,
            h[h.len() - 1].train_loss
        );
        assert!(h[h.len() - 1].train_loss < 0.5 * h[0].train_loss);
        let mut covered = 0usize;
        let (mut total, mut misorder) = (0usize, 0usize);
        let mut scratch = crate::controller::ControllerScratch::default();
        let mut p = crate::controller::Prediction::new(2);
        for (x, y) in data.x().chunks_exact(3).zip(data.y().chunks_exact(2)) {
            trained
                .model
                .forward_into_f32(&x[..2], &x[2..], &mut scratch, &mut p)
                .unwrap();
            for (j, &t) in y.iter().enumerate() {
                total += 1;
                if p.lower()[j] <= t && t <= p.upper()[j] {
                    covered += 1;
                }
                if p.lower()[j] > p.upper()[j] {
                    misorder += 1;
                }
            }
        }
        let cov = covered as f64 / total as f64;
        eprintln!("per-dimension coverage of [q_lo, q_hi]: {cov:.3}");
        assert!((0.85..=0.95).contains(&cov), "coverage {cov}");
        assert_eq!(misorder, 0);
        assert_eq!(trained.model.metadata().alpha, Some(0.1));
    }

    #[test]
    fn options_are_checked() {
        assert!(TrainOptions::default().epochs(0).check().is_err());
        assert!(TrainOptions::default().alpha(1.0).check().is_err());
        assert!(TrainOptions::default().lr(-1.0).check().is_err());
        assert!(
            TrainOptions::default()
                .validation_fraction(1.0)
                .check()
                .is_err()
        );
        let o = TrainOptions::default().lr_step_size(200).check().unwrap();
        assert_eq!(o.lr_at_epoch(199), 0.01);
        assert!((o.lr_at_epoch(200) - 0.001).abs() < 1e-15);
        assert_eq!(o.batch_size(), 4064);
    }

    #[test]
    fn data_errors_name_row_and_column() {
        let mut x = vec![0.0f32; 12];
        x[7] = f32::NAN;
        match TrainingData::from_f32(&x, &[0.0; 4], 3, 1) {
            Err(Error::NonFinite {
                what: "x",
                row: 2,
                column: 1,
                ..
            }) => {}
            other => panic!("{other:?}"),
        }
        assert!(matches!(
            TrainingData::from_f64(&[0.0; 3], &[1e300], 3, 1),
            Err(Error::NonFinite {
                what: "y",
                row: 0,
                column: 0,
                ..
            })
        ));
        assert!(matches!(
            TrainingData::from_f32(&[0.0; 7], &[0.0; 2], 3, 1),
            Err(Error::RaggedRows { .. })
        ));
        assert!(matches!(
            TrainingData::from_f32(&[0.0; 6], &[0.0; 3], 3, 1),
            Err(Error::DimensionMismatch { .. })
        ));
        let data = TrainingData::from_f32(&[0.0; 6], &[0.0; 2], 3, 1).unwrap();
        let mlp = Mlp::init(
            &ControllerConfig::GRIDWORLD,
            NetworkKind::Quantile,
            &mut ChaCha8Rng::seed_from_u64(0),
        );
        let mut t = Trainer::try_new(
            mlp,
            Objective::Quantile { alpha: 0.1 },
            1,
            AdamConfig::default(),
        )
        .unwrap();
        assert!(t.loss(&data, &[0, 1]).is_err()); // y width 1 but A = 2
    }

    #[test]
    fn train_step_timing() {
        let config = ControllerConfig::PAPER_7DOF;
        let data = synthetic(8128, config, 9, 0.1);
        for threads in [1usize, 2] {
            let mlp = Mlp::init(
                &config,
                NetworkKind::Quantile,
                &mut ChaCha8Rng::seed_from_u64(0),
            );
            let mut t = Trainer::try_new(
                mlp,
                Objective::Quantile { alpha: 0.1 },
                threads,
                AdamConfig::default(),
            )
            .unwrap();
            for batch in [4064usize, 256] {
                let rows: Vec<usize> = (0..batch).collect();
                for _ in 0..5 {
                    t.step(&data, &rows, 0.01).unwrap();
                }
                let n = if batch > 1000 { 50 } else { 400 };
                let start = std::time::Instant::now();
                for _ in 0..n {
                    t.step(&data, &rows, 0.01).unwrap();
                }
                let per = start.elapsed().as_secs_f64() * 1e3 / n as f64;
                eprintln!("train step (7-DoF, batch {batch}, {threads} thread(s)): {per:.3} ms");
            }
        }
    }
}
