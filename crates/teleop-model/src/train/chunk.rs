//! One chunk of a batch: gather its rows into feature-major buffers, run the forward pass,
//! the loss and (for a step) the backward pass, leaving the chunk's gradient and loss sum
//! in a [`ChunkResult`] to be reduced in chunk order.

use crate::network::{Activation, Mlp};

/// The deepest chain the trainer takes (the paper's has 6 layers).
pub const MAX_DEPTH: usize = 64;

use super::data::TrainingData;
use super::kernels::{Epilogue, Packed, RB, ROW_PAD, STRIDE, dense, sum_f32, weight_grad};
use super::loss::loss_and_output_grad;
use super::options::Objective;

/// Per-chunk buffers for forward and backward, feature-major (`buf[c * STRIDE + r]` for
/// feature `c` of row `r`), so that the kernels vectorise over rows whatever the (small)
/// layer widths. Rows past the chunk's end up to a whole [`RB`] block are computed and
/// ignored.
#[derive(Debug, Clone, Default)]
pub(super) struct Chunk {
    /// `acts[l]` is the input to layer `l` (the last one the output).
    acts: Vec<Vec<f32>>,
    /// `derivs[l]`: activation derivative after layer `l`.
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
pub(super) struct ChunkResult {
    /// Gradient summed over the chunk's rows (flat, layer order `w0, b0, ..., w5, b5`).
    pub(super) grads: Vec<f32>,
    /// Sum of the chunk's per-element losses.
    pub(super) loss_sum: f64,
}

impl Chunk {
    /// Buffers sized for `mlp`.
    pub(super) fn new(mlp: &Mlp) -> Self {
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
    pub(super) fn run(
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
        let (iw, ow) = (data.in_dim(), data.out_dim());
        self.y.resize(STRIDE * ow, 0.0);
        let x0 = &mut self.acts[0];
        for (r, &row) in rows.iter().enumerate() {
            for (k, &v) in data.x()[row * iw..(row + 1) * iw].iter().enumerate() {
                x0[k * STRIDE + r] = v;
            }
            for (k, &v) in data.y()[row * ow..(row + 1) * ow].iter().enumerate() {
                self.y[k * STRIDE + r] = v;
            }
        }
        let layers = mlp.layers();
        let depth = layers.len();
        for (l, ((fwd, _), act)) in packed.iter().zip(mlp.activations()).enumerate() {
            let (lo, hi) = self.acts.split_at_mut(l + 1);
            let d = &mut self.derivs[l][..];
            let ep = match act {
                Activation::Gelu => Epilogue::Gelu(d),
                Activation::Tanh => Epilogue::Tanh(d),
                Activation::Relu => Epilogue::Relu(d),
                Activation::Sigmoid => Epilogue::Sigmoid(d),
                Activation::Identity => Epilogue::Identity,
            };
            dense(fwd, &lo[l], blocks, &mut hi[0], ep);
        }
        res.loss_sum = loss_and_output_grad(
            objective,
            &self.acts[depth],
            &self.y,
            ow,
            n,
            scale,
            &mut self.dz[depth - 1],
            &mut self.row_loss,
        );
        if !backward {
            return;
        }
        let mut offset = 0;
        let mut offsets = [0usize; MAX_DEPTH];
        for (l, layer) in layers.iter().enumerate() {
            offsets[l] = offset;
            offset += layer.weight().len() + layer.bias().len();
        }
        for l in (0..depth).rev() {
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

#[cfg(test)]
mod tests {
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    use super::*;
    use crate::activations::gelu_f64;
    use crate::adam::AdamConfig;
    use crate::config::{ControllerConfig, NetworkKind, softplus_f64};
    use crate::network::ACTIVATIONS;
    use crate::train::Trainer;
    use crate::train::data::synthetic;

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
                    Activation::Relu => next.iter_mut().for_each(|v| *v = v.max(0.0)),
                    Activation::Sigmoid => {
                        next.iter_mut().for_each(|v| *v = 1.0 / (1.0 + (-*v).exp()))
                    }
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
}
