//! A fast forward pass of many rows through the training kernels: the same
//! register-blocked `f32` products with fused activations (fast GELU and
//! tanh, FMA where the target has it) as a training step's forward, for any
//! chain [`Mlp`]. It trades the exact pass's `f64` accumulation for
//! throughput on large batches: its outputs differ from
//! [`Mlp::forward_into`]'s by rounding (a test bounds the difference); the
//! control loop keeps the exact pass.

use crate::error::Result;
use crate::network::{Activation, Mlp, input_rows};

use super::kernels::{CHUNK_ROWS, Epilogue, Packed, RB, ROW_PAD, STRIDE, dense};

/// Forward pass of `rows` rows of `x` (row-major, `mlp.in_dim()` wide) into
/// `out` (row-major, `mlp.out_dim()` wide), one chunk of rows at a time.
pub fn forward_rows_fast(mlp: &Mlp, x: &[f32], out: &mut Vec<f32>) -> Result<()> {
    let (iw, ow) = (mlp.in_dim(), mlp.out_dim());
    let rows = input_rows(x, iw)?;
    let layers = mlp.layers();
    let packed: Vec<Packed> = layers
        .iter()
        .map(|l| {
            let (i, w) = (l.in_dim(), l.weight());
            let mut p = Packed::default();
            p.pack(l.out_dim(), i, |r, k| w[r * i + k], Some(l.bias()));
            p
        })
        .collect();
    let buf = |w: usize| vec![0.0f32; STRIDE * w.next_multiple_of(ROW_PAD)];
    let mut acts = vec![buf(iw)];
    acts.extend(layers.iter().map(|l| buf(l.out_dim())));
    let mut derivs: Vec<Vec<f32>> = layers.iter().map(|l| buf(l.out_dim())).collect();
    let depth = layers.len();
    out.clear();
    out.resize(rows * ow, 0.0);
    for first in (0..rows).step_by(CHUNK_ROWS) {
        let n = CHUNK_ROWS.min(rows - first);
        let x0 = &mut acts[0];
        for r in 0..n {
            for (k, &v) in x[(first + r) * iw..(first + r + 1) * iw].iter().enumerate() {
                x0[k * STRIDE + r] = v;
            }
        }
        let blocks = n.div_ceil(RB);
        for (l, act) in mlp.activations().iter().enumerate() {
            let (lo, hi) = acts.split_at_mut(l + 1);
            let d = &mut derivs[l][..];
            // The derivative slices only where no value-only epilogue exists.
            let ep = match act {
                Activation::Gelu => Epilogue::GeluOnly,
                Activation::Tanh => Epilogue::TanhOnly,
                Activation::Relu => Epilogue::Relu(d),
                Activation::Sigmoid => Epilogue::Sigmoid(d),
                Activation::Identity => Epilogue::Identity,
            };
            dense(&packed[l], &lo[l], blocks, &mut hi[0], ep);
        }
        let y = &acts[depth];
        for r in 0..n {
            for c in 0..ow {
                out[(first + r) * ow + c] = y[c * STRIDE + r];
            }
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    use super::*;
    use crate::config::{ControllerConfig, NetworkKind};
    use crate::network::ForwardScratch;

    #[test]
    fn the_fast_batch_is_the_exact_pass_to_rounding_for_any_chain() {
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        let paper = Mlp::init(
            &ControllerConfig::PAPER_7DOF,
            NetworkKind::Quantile,
            &mut rng,
        );
        let relu = Mlp::init_chain(
            &[9, 40, 17, 21],
            vec![Activation::Relu, Activation::Sigmoid, Activation::Identity],
            &mut rng,
        )
        .unwrap();
        for net in [paper, relu] {
            let rows = 600; // more than two chunks, the last one partial
            let x: Vec<f32> = (0..rows * 9)
                .map(|k| ((k * 7919 % 1000) as f32 / 500.0) - 1.0)
                .collect();
            let mut fast = Vec::new();
            forward_rows_fast(&net, &x, &mut fast).unwrap();
            let mut exact = vec![0.0; 21];
            let mut scratch = ForwardScratch::default();
            let mut worst = 0.0f32;
            for r in 0..rows {
                net.forward_into(&x[r * 9..(r + 1) * 9], &mut scratch, &mut exact)
                    .unwrap();
                for (a, b) in fast[r * 21..(r + 1) * 21].iter().zip(&exact) {
                    worst = worst.max((a - b).abs() / (1.0 + b.abs()));
                }
            }
            assert!(worst < 2e-6, "largest difference {worst}");
        }
        let mut out = Vec::new();
        let net = Mlp::init(
            &ControllerConfig::GRIDWORLD,
            NetworkKind::Quantile,
            &mut rng,
        );
        assert!(
            forward_rows_fast(&net, &[1.0; 5], &mut out).is_err(),
            "ragged rows"
        );
    }
}
