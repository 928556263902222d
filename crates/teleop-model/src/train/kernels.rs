//! The small-matrix kernels of the training pass, over feature-major chunk buffers
//! (`buf[c * STRIDE + r]` for feature `c` of row `r`): register-blocked layer products
//! ([`dense`], with the activation fused in an [`Epilogue`]), the weight gradient
//! ([`weight_grad`]) and a fixed-order sum ([`sum_f32`]). Every reduction adds in a fixed
//! order, so a chunk's results do not depend on where or when it runs.

use crate::activations::{gelu_and_grad_fast, gelu_fast, madd, tanh_fast};

/// Rows per work chunk of a batch.
pub const CHUNK_ROWS: usize = 256;

/// Rows per register block of the small-matrix kernels: two AVX2 vectors of `f32`.
pub(super) const RB: usize = 16;
/// Row stride of the feature-major chunk buffers: [`CHUNK_ROWS`] plus one block, so that
/// the same rows of consecutive features do not all fall into the same L1 cache sets.
pub(super) const STRIDE: usize = CHUNK_ROWS + RB;
/// Row blocks per feature row.
const SB: usize = STRIDE / RB;

/// One layer's weights laid out for [`dense`]: outputs in blocks of `J`, and per block `kd`
/// entries `[w(j0, k), ..., w(j0 + J - 1, k)]` (zero-padded past `od` outputs).
#[derive(Debug, Clone, Default)]
pub(super) struct Packed {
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
    pub(super) fn pack(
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
pub(super) enum Epilogue<'a> {
    /// Store as is.
    Identity,
    /// Store GELU, and its derivative into the slice.
    Gelu(&'a mut [f32]),
    /// Store tanh, and its derivative into the slice.
    Tanh(&'a mut [f32]),
    /// Store `max(0, x)`, and its derivative (0 or 1) into the slice.
    Relu(&'a mut [f32]),
    /// Store the logistic sigmoid, and its derivative into the slice.
    Sigmoid(&'a mut [f32]),
    /// Store times the slice (the activation derivative in the backward pass).
    Mul(&'a [f32]),
    /// Store GELU only (an inference pass needs no derivative).
    GeluOnly,
    /// Store tanh only.
    TanhOnly,
}

/// `out[o][r] = epilogue(b[o] + sum_k w(o, k) x[k][r])` for the first `blocks` row blocks,
/// all buffers feature-major with row stride [`STRIDE`].
pub(super) fn dense(p: &Packed, x: &[f32], blocks: usize, out: &mut [f32], ep: Epilogue<'_>) {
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
            // Stored with constant indices (the loop unrolls) and finished in place from
            // memory: an epilogue that indexed `acc` itself would keep the accumulators in
            // memory through the sweep above, one store per multiply-add (measured: the
            // whole forward pass about 1.4x slower).
            let live = J.min(p.od - jb * J);
            for (jj, a) in acc.iter().enumerate() {
                if jj < live {
                    ob[(jb * J + jj) * SB + rb] = *a;
                }
            }
            for jj in 0..live {
                ep.finish((jb * J + jj) * SB + rb, ob);
            }
        }
    }
}

impl Epilogue<'_> {
    /// Applies the epilogue to the stored block `ob[idx]` (and its derivative slice's).
    #[inline(always)]
    fn finish(&mut self, idx: usize, ob: &mut [[f32; RB]]) {
        let dst = &mut ob[idx];
        let a = *dst;
        match self {
            Self::Identity => {}
            Self::Gelu(d) => {
                let (db, _) = d.as_chunks_mut::<RB>();
                let dd = &mut db[idx];
                for l in 0..RB {
                    let (g, gd) = gelu_and_grad_fast(a[l]);
                    dst[l] = g;
                    dd[l] = gd;
                }
            }
            Self::Tanh(d) => {
                let (db, _) = d.as_chunks_mut::<RB>();
                let dd = &mut db[idx];
                for l in 0..RB {
                    let t = tanh_fast(a[l]);
                    dst[l] = t;
                    dd[l] = madd(-t, t, 1.0);
                }
            }
            Self::Relu(d) => {
                let (db, _) = d.as_chunks_mut::<RB>();
                let dd = &mut db[idx];
                for l in 0..RB {
                    let pos = a[l] > 0.0;
                    dst[l] = if pos { a[l] } else { 0.0 };
                    dd[l] = f32::from(u8::from(pos));
                }
            }
            Self::Sigmoid(d) => {
                let (db, _) = d.as_chunks_mut::<RB>();
                let dd = &mut db[idx];
                for l in 0..RB {
                    let sg = 1.0 / (1.0 + (-a[l]).exp());
                    dst[l] = sg;
                    dd[l] = sg * (1.0 - sg);
                }
            }
            Self::Mul(d) => {
                let (db, _) = d.as_chunks::<RB>();
                let dd = &db[idx];
                for l in 0..RB {
                    dst[l] = a[l] * dd[l];
                }
            }
            Self::GeluOnly => {
                for l in 0..RB {
                    dst[l] = gelu_fast(a[l]);
                }
            }
            Self::TanhOnly => {
                for l in 0..RB {
                    dst[l] = tanh_fast(a[l]);
                }
            }
        }
    }
}

/// Sum in eight lanes (vectorised), lanes then added in a fixed order.
pub(super) fn sum_f32(v: &[f32]) -> f32 {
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
pub(super) const ROW_PAD: usize = 12;

/// `out (o x i) = dz^T x` over the first `n` rows, i.e. `out[j][k] = sum_r dz[j][r] x[k][r]`
/// (feature-major inputs): the weight gradient. Blocks of `J x K` outputs are accumulated
/// in 8-lane registers along the rows, then each is summed over its lanes in a fixed order.
pub(super) fn weight_grad(dz: &[f32], o: usize, x: &[f32], i: usize, n: usize, out: &mut [f32]) {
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

#[cfg(test)]
mod tests {
    use super::*;

    /// A fixed pseudo-random value in `[-0.5, 0.5)`.
    fn val(a: usize, b: usize) -> f32 {
        ((a * 31 + b * 17) % 23) as f32 / 23.0 - 0.5
    }

    fn buffer(features: usize) -> Vec<f32> {
        vec![0.0; STRIDE * features.next_multiple_of(ROW_PAD)]
    }

    #[test]
    fn dense_and_weight_grad_match_naive_products() {
        // Shapes that pick every output block width of `dense` and every block shape of
        // `weight_grad`; 37 rows leave a partial register block and a partial 8-row tail.
        let n = 37;
        for (od, kd) in [(7, 9), (6, 9), (2, 8), (5, 3), (3, 21)] {
            let mut x = buffer(kd);
            for k in 0..kd {
                for r in 0..n {
                    x[k * STRIDE + r] = val(k, r);
                }
            }
            let w = |o: usize, k: usize| val(o + 40, k);
            let bias: Vec<f32> = (0..od).map(|o| val(o, 99)).collect();
            let mut packed = Packed::default();
            packed.pack(od, kd, w, Some(&bias));
            let mut out = buffer(od);
            dense(&packed, &x, n.div_ceil(RB), &mut out, Epilogue::Identity);
            for o in 0..od {
                for r in 0..n {
                    let want = f64::from(bias[o])
                        + (0..kd)
                            .map(|k| f64::from(w(o, k)) * f64::from(x[k * STRIDE + r]))
                            .sum::<f64>();
                    let got = f64::from(out[o * STRIDE + r]);
                    assert!((got - want).abs() < 1e-5, "dense {od}x{kd} [{o}][{r}]");
                }
            }
            let mut grad = vec![0.0; od * kd];
            weight_grad(&out, od, &x, kd, n, &mut grad);
            for j in 0..od {
                for k in 0..kd {
                    let want: f64 = (0..n)
                        .map(|r| f64::from(out[j * STRIDE + r]) * f64::from(x[k * STRIDE + r]))
                        .sum();
                    let got = f64::from(grad[j * kd + k]);
                    assert!(
                        (got - want).abs() < 1e-5 * (1.0 + want.abs()),
                        "weight_grad {od}x{kd} [{j}][{k}]: {got} vs {want}"
                    );
                }
            }
        }
    }

    #[test]
    fn sum_adds_eight_lanes_then_the_rest_in_a_fixed_order() {
        let v: Vec<f32> = (0..37).map(|i| val(i, 3) * 1e3).collect();
        let mut lanes = [0.0f32; 8];
        for (i, x) in v[..32].iter().enumerate() {
            lanes[i % 8] += x;
        }
        let mut want = ((lanes[0] + lanes[4]) + (lanes[1] + lanes[5]))
            + ((lanes[2] + lanes[6]) + (lanes[3] + lanes[7]));
        for x in &v[32..] {
            want += x;
        }
        assert_eq!(sum_f32(&v).to_bits(), want.to_bits());
    }
}
