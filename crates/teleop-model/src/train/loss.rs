//! The per-element losses of the two objectives and their gradients w.r.t. the network
//! output, over a feature-major chunk (see the module docs of `train` for the formulas).

use crate::config::softplus_f64;

use super::kernels::{RB, STRIDE};
use super::options::Objective;

/// Sum of the per-element loss terms of the first `n` rows of `out` against `y` (not yet
/// divided by the element count; feature-major) and the gradient `scale * d(sum)/d(out)`
/// written to `grad` (zero on the padding rows of the last block).
#[allow(clippy::too_many_arguments)]
pub(super) fn loss_and_output_grad(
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
pub(super) fn pinball(tau: f32, u: f32) -> (f32, f32) {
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pinball_matches_definition() {
        assert_eq!(pinball(0.05, 2.0), (0.1, -0.05));
        assert_eq!(pinball(0.05, -2.0), (1.9, 0.95));
        assert_eq!(pinball(0.95, 0.0).0, 0.0);
    }
}
