//! Activation functions: exact reference versions and fast `f32` versions for training.
//!
//! The exact versions compute in `f64` (`libm::erf`, `f64::tanh`) and round once to `f32`,
//! which makes them correctly rounded in practice. The inference path uses the same formula
//! with [`Erf`], a faster table-driven `f64` erf of the same accuracy, so that our outputs
//! match PyTorch float32 inference to about one ulp. The fast versions are branch-free `f32`
//! code that the compiler vectorises (with fused multiply-adds where the target has FMA);
//! they are used on the training path only, where a few ulp do not matter but throughput does.

use std::f64::consts::FRAC_1_SQRT_2;

/// `1 / sqrt(2 pi)`.
const INV_SQRT_2PI: f64 = 0.398_942_280_401_432_7;

/// Exact GELU in `f64`: `0.5 x (1 + erf(x / sqrt 2))`.
#[inline]
pub fn gelu_f64(x: f64) -> f64 {
    0.5 * x * (1.0 + libm::erf(x * FRAC_1_SQRT_2))
}

/// Derivative of the exact GELU: `0.5 (1 + erf(x / sqrt 2)) + x exp(-x^2 / 2) / sqrt(2 pi)`.
#[inline]
pub fn gelu_grad_f64(x: f64) -> f64 {
    0.5 * (1.0 + libm::erf(x * FRAC_1_SQRT_2)) + x * (-0.5 * x * x).exp() * INV_SQRT_2PI
}

/// GELU of an `f32`, computed in `f64` and rounded once to `f32`.
#[inline]
pub fn gelu_exact(x: f32) -> f32 {
    gelu_f64(f64::from(x)) as f32
}

/// `tanh` of an `f32`, computed in `f64` and rounded once to `f32`.
#[inline]
pub fn tanh_exact(x: f32) -> f32 {
    f64::from(x).tanh() as f32
}

/// Intervals per unit of `|z|` in the piecewise erf table.
const ERF_SCALE: f64 = 16.0;
/// From here on `erf(z)` rounds to `+-1` in `f64` (`erfc(6) ~ 2e-17`).
const ERF_LIMIT: f64 = 6.0;
/// Table rows: centres `k / 16` for `k = 0..=96`, padded to a power of two so that the
/// masked index needs no bounds check.
const ERF_ROWS: usize = 128;
const ERF_CENTRES: usize = 97; // ERF_LIMIT * ERF_SCALE + 1
/// Taylor terms per row (degree 9): truncation error below `1e-17` for `|t| <= 1/32`.
const ERF_TERMS: usize = 10;
/// `1.5 * 2^52`: adding it to a small non-negative `f64` rounds it to an integer, which then
/// sits in the low mantissa bits.
const ROUND_MAGIC: f64 = 6_755_399_441_055_744.0;

type ErfTable = [[f64; ERF_TERMS]; ERF_ROWS];

/// Taylor coefficients of `erf` at the centres `c_k = k / 16`, `k = 0..=96` (row `k` serves
/// `|z|` within `1/32` of `c_k`): `a_0 = erf(c)` (libm, correctly rounded in practice) and,
/// for `n >= 1`, `a_n = (2/sqrt(pi)) e^{-c^2} (-1)^{n-1} H_{n-1}(c) / n!` with the
/// physicists' Hermite polynomials `H_0 = 1, H_1 = 2c, H_{j+1} = 2c H_j - 2j H_{j-1}`.
fn build_erf_table() -> ErfTable {
    let mut table = [[0.0; ERF_TERMS]; ERF_ROWS];
    for (k, coef) in table.iter_mut().enumerate().take(ERF_CENTRES) {
        let c = k as f64 / ERF_SCALE;
        let scale = std::f64::consts::FRAC_2_SQRT_PI * (-c * c).exp();
        coef[0] = libm::erf(c);
        let (mut h_prev, mut h) = (0.0, 1.0); // H_{j-1}, H_j with j = 0
        let mut fact = 1.0;
        for n in 1..ERF_TERMS {
            let j = n - 1;
            fact *= n as f64;
            let sign = if j % 2 == 0 { 1.0 } else { -1.0 };
            coef[n] = scale * sign * h / fact;
            let next = 2.0 * c * h - 2.0 * j as f64 * h_prev;
            (h_prev, h) = (h, next);
        }
    }
    table
}

static ERF_TABLE: std::sync::LazyLock<ErfTable> = std::sync::LazyLock::new(build_erf_table);

/// An `f64` error function that agrees with `libm::erf` to about `1e-16` absolute (one
/// `f64` ulp of 1), several times faster: a degree-9 Taylor polynomial about the nearest
/// of the centres `0, 1/16, ..., 6` (table built once from `libm::erf`, see
/// [`Erf::new`]), odd symmetry, `+-1` from `|z| = 6` on.
///
/// Absolute (not relative) accuracy is what `1 + erf(z)` in the GELU needs; near `z = 0`
/// the relative error of `erf` itself is larger. Fetch it once per batch of evaluations
/// (`Erf::new` reads a lazily initialised static), then call [`Erf::erf`] or
/// [`Erf::gelu`].
#[derive(Debug, Clone, Copy)]
pub struct Erf {
    table: &'static ErfTable,
}

impl Default for Erf {
    fn default() -> Self {
        Self::new()
    }
}

impl Erf {
    /// The shared table (built on first use, about 100 `libm::erf` calls).
    #[inline]
    pub fn new() -> Self {
        Self { table: &ERF_TABLE }
    }

    /// `erf(z)`; NaN gives NaN.
    #[inline(always)]
    pub fn erf(self, z: f64) -> f64 {
        let r = self.erf_or_one(z);
        if z.is_nan() { z } else { r }
    }

    /// `erf(z)`, except `+-1` for NaN (branch-free apart from the table lookup).
    #[inline(always)]
    fn erf_or_one(self, z: f64) -> f64 {
        // |z| capped at 6, where the polynomial about 6 gives exactly 1 (its a_0).
        let a = z.abs().min(ERF_LIMIT);
        let m = a * ERF_SCALE + ROUND_MAGIC;
        let k = (m.to_bits() as usize) & (ERF_ROWS - 1); // round(16 a), at most 96
        let c = &self.table[k];
        // Exact: t is a multiple of ulp(a) with |t| <= 1/32.
        let t = a - (m - ROUND_MAGIC) * (1.0 / ERF_SCALE);
        // erf = a_0 + t q(t): q by Estrin's scheme (short dependency chains, so many
        // evaluations overlap), and the one rounding at full magnitude is the final add.
        let (t2, t4) = (t * t, (t * t) * (t * t));
        let q = (c[1] + c[2] * t)
            + t2 * (c[3] + c[4] * t)
            + t4 * ((c[5] + c[6] * t) + t2 * (c[7] + c[8] * t))
            + (t4 * t4) * c[9];
        (c[0] + t * q).copysign(z)
    }

    /// Exact-formula GELU `0.5 x (1 + erf(x / sqrt 2))` in `f64` with this erf (same
    /// operations as [`gelu_f64`]).
    #[inline(always)]
    pub fn gelu(self, x: f64) -> f64 {
        // A NaN x gives NaN through the product, so the NaN check of `erf` is not needed.
        0.5 * x * (1.0 + self.erf_or_one(x * FRAC_1_SQRT_2))
    }

    /// GELU of an `f32` computed in `f64` and rounded once. Equals [`gelu_exact`] except,
    /// very rarely, by one ulp; below `x = -5`, where both compute `1 + erf(z)` by
    /// cancellation, they may differ by one `f64` step of `1 + erf` (at most `1.2e-16 |x|`,
    /// on values below `3e-6` in magnitude). See the tests.
    #[inline(always)]
    pub fn gelu_f32(self, x: f32) -> f32 {
        self.gelu(f64::from(x)) as f32
    }
}

/// `a * b + c`, fused (one rounding) where the target has FMA, which makes the training
/// kernels and polynomials faster. Training only: the inference path must stay unfused.
#[cfg(target_feature = "fma")]
#[inline(always)]
pub(crate) fn madd(a: f32, b: f32, c: f32) -> f32 {
    a.mul_add(b, c)
}

/// `a * b + c` with two roundings (no FMA on this target: `mul_add` would be a slow
/// library call).
#[cfg(not(target_feature = "fma"))]
#[inline(always)]
pub(crate) fn madd(a: f32, b: f32, c: f32) -> f32 {
    a * b + c
}

/// Fast `f32` error function (the rational approximation used by Eigen and XLA).
///
/// `erf(x) ~ x P(x^2) / Q(x^2)` on `[-4, 4]`, clamped outside (where `|erf| = 1` in `f32`).
/// Its maximum error against `libm::erf` is checked in the tests (a few `1e-7`).
#[inline(always)]
#[allow(clippy::excessive_precision)] // coefficients quoted as published
pub fn erf_fast(x: f32) -> f32 {
    let x = x.clamp(-4.0, 4.0);
    let x2 = x * x;
    let mut p = -2.726_142_2e-10_f32;
    p = madd(p, x2, 2.770_681_4e-8);
    p = madd(p, x2, -2.101_024e-6);
    p = madd(p, x2, -5.692_506_4e-5);
    p = madd(p, x2, -7.349_906_3e-4);
    p = madd(p, x2, -2.954_600_1e-3);
    p = madd(p, x2, -1.609_603_3e-2);
    let mut q = -1.456_607_2e-5_f32;
    q = madd(q, x2, -2.133_740_6e-4);
    q = madd(q, x2, -1.682_827e-3);
    q = madd(q, x2, -7.373_329e-3);
    q = madd(q, x2, -1.426_473_9e-2);
    x * p / q
}

/// Fast `f32` exponential (Cephes `expf` polynomial with branch-free range reduction).
///
/// Accurate to about 2 ulp for inputs in `[-87, 88]`; inputs outside are clamped.
#[inline(always)]
#[allow(clippy::excessive_precision)] // coefficients quoted as published
pub fn exp_fast(x: f32) -> f32 {
    const LOG2E: f32 = std::f32::consts::LOG2_E;
    const MAGIC: f32 = 12_582_912.0; // 1.5 * 2^23: adding it rounds to an integer.
    let x = x.clamp(-87.0, 88.0);
    let t = madd(x, LOG2E, MAGIC);
    let n = t - MAGIC;
    let ni = (t.to_bits() as i32).wrapping_sub(MAGIC.to_bits() as i32);
    let r = madd(n, 2.121_944_4e-4, madd(n, -0.693_359_4, x));
    let mut p = 1.987_569_1e-4_f32;
    p = madd(p, r, 1.398_199_9e-3);
    p = madd(p, r, 8.333_452e-3);
    p = madd(p, r, 4.166_579_6e-2);
    p = madd(p, r, 1.666_666_5e-1);
    p = madd(p, r, 5.000_000_1e-1);
    let e = madd(p * r, r, r) + 1.0;
    let scale = f32::from_bits(((ni + 127) << 23) as u32);
    e * scale
}

/// Fast GELU and its derivative in one pass (training path).
#[inline(always)]
pub fn gelu_and_grad_fast(x: f32) -> (f32, f32) {
    const S: f32 = std::f32::consts::FRAC_1_SQRT_2;
    const C: f32 = INV_SQRT_2PI as f32;
    let cdf = madd(0.5, erf_fast(x * S), 0.5);
    let pdf = exp_fast(-0.5 * x * x) * C;
    (x * cdf, madd(x, pdf, cdf))
}

/// Fast GELU (training path, forward only).
#[inline(always)]
pub fn gelu_fast(x: f32) -> f32 {
    const S: f32 = std::f32::consts::FRAC_1_SQRT_2;
    x * madd(0.5, erf_fast(x * S), 0.5)
}

/// Fast `tanh` via `1 - 2 / (e^{2x} + 1)` (training path; absolute error about `1e-7`).
#[inline(always)]
pub fn tanh_fast(x: f32) -> f32 {
    1.0 - 2.0 / (exp_fast(2.0 * x) + 1.0)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn grid() -> impl Iterator<Item = f32> {
        (-200_000..=200_000).map(|i| i as f32 * 5e-5)
    }

    #[test]
    fn fast_erf_is_within_a_few_ulp_of_libm() {
        let mut max_abs = 0.0f64;
        let mut max_ulp = 0.0f64;
        for x in grid() {
            let exact = libm::erf(f64::from(x));
            let got = f64::from(erf_fast(x));
            let err = (got - exact).abs();
            max_abs = max_abs.max(err);
            let ulp = f64::from(f32::EPSILON) * exact.abs().max(f64::from(f32::MIN_POSITIVE));
            max_ulp = max_ulp.max(err / ulp);
        }
        eprintln!("erf_fast: max abs error {max_abs:.3e}, max {max_ulp:.2} ulp");
        assert!(max_abs < 5e-7, "max abs error {max_abs}");
        assert!(max_ulp < 8.0, "max ulp error {max_ulp}");
    }

    #[test]
    fn fast_exp_is_within_a_few_ulp_of_std() {
        let mut max_rel = (0.0f64, 0.0f32);
        for i in -86_990..=87_990 {
            let x = i as f32 * 1e-3;
            let exact = f64::from(x).exp();
            let rel = ((f64::from(exp_fast(x)) - exact) / exact).abs();
            if rel > max_rel.0 {
                max_rel = (rel, x);
            }
        }
        assert!(
            max_rel.0 < 3.0 * f64::from(f32::EPSILON),
            "max rel error {max_rel:?}"
        );
    }

    #[test]
    fn fast_gelu_and_grad_match_exact() {
        for x in grid() {
            let (g, d) = gelu_and_grad_fast(x);
            let x64 = f64::from(x);
            assert!(
                (f64::from(g) - gelu_f64(x64)).abs() < 2e-6 * (1.0 + x64.abs()),
                "gelu({x})"
            );
            assert!(
                (f64::from(d) - gelu_grad_f64(x64)).abs() < 2e-6,
                "gelu'({x})"
            );
            assert_eq!(gelu_fast(x), g);
        }
    }

    #[test]
    fn fast_tanh_matches_exact() {
        for x in grid() {
            assert!(
                (f64::from(tanh_fast(x)) - f64::from(x).tanh()).abs() < 3e-7,
                "tanh({x})"
            );
        }
    }

    #[test]
    fn gelu_grad_matches_finite_difference() {
        for i in -80..=80 {
            let x = f64::from(i) * 0.1;
            let h = 1e-6;
            let fd = (gelu_f64(x + h) - gelu_f64(x - h)) / (2.0 * h);
            assert!((fd - gelu_grad_f64(x)).abs() < 1e-8, "x = {x}");
        }
    }

    #[test]
    fn table_erf_matches_libm_to_a_few_1e_17() {
        let e = Erf::new();
        let mut worst = (0.0f64, 0.0f64);
        // Dense grid over [-7, 7] plus interval edges.
        let edges = (0..2 * ERF_CENTRES).map(|k| (k as f64 - 0.5) / (2.0 * ERF_SCALE));
        let grid = (-700_000..=700_000).map(|i| f64::from(i) * 1e-5);
        for z in grid.chain(edges.clone()).chain(edges.map(|v| -v)) {
            let err = (e.erf(z) - libm::erf(z)).abs();
            if err > worst.0 {
                worst = (err, z);
            }
        }
        eprintln!("table erf: max abs error {:.3e} at {}", worst.0, worst.1);
        assert!(worst.0 <= 2.3e-16, "max abs error {worst:?}");
        assert_eq!(e.erf(0.0), 0.0);
        assert_eq!(e.erf(6.0), 1.0);
        assert_eq!(e.erf(-1e300), -1.0);
        assert_eq!(e.erf(f64::INFINITY), 1.0);
        assert!(e.erf(f64::NAN).is_nan());
        assert!(e.gelu(f64::NAN).is_nan());
        assert_eq!(e.gelu(f64::INFINITY), f64::INFINITY);
        assert!(e.gelu(f64::NEG_INFINITY).is_nan() && gelu_f64(f64::NEG_INFINITY).is_nan());
    }

    #[test]
    fn table_gelu_rounds_like_the_libm_gelu() {
        // Every 61st f32 in [-10, 10] (about 36 million values).
        let e = Erf::new();
        let (mut n, mut diff, mut tail) = (0usize, 0usize, 0usize);
        let lo = (-10.0f32).to_bits();
        let hi = 10.0f32.to_bits();
        let mut check = |x: f32| {
            n += 1;
            let (a, b) = (e.gelu_f32(x), gelu_exact(x));
            if a.to_bits() != b.to_bits() {
                if x >= -5.0 {
                    diff += 1;
                    let ulps = (i64::from(a.to_bits()) - i64::from(b.to_bits())).abs();
                    assert!(ulps <= 1, "gelu({x}): {a} vs {b}");
                } else {
                    tail += 1;
                    // Both compute 1 + erf(z) near 0 by cancellation, with steps of 2^-53:
                    // they may differ by one step (times x/2) plus the f32 rounding.
                    let tol = 0.5 * f64::from(x.abs()) * 2.3e-16 + f64::from(b.abs()) * 1.2e-7;
                    assert!(f64::from(a - b).abs() <= tol, "gelu({x}): {a} vs {b}");
                }
            }
        };
        for b in (0..hi).step_by(61) {
            check(f32::from_bits(b));
        }
        for b in ((1u32 << 31)..lo).step_by(61) {
            check(f32::from_bits(b));
        }
        eprintln!(
            "table gelu: of {n} values, {diff} at x >= -5 differ from the libm gelu (by one \
             ulp), {tail} below -5 (by one f64 step of 1 + erf)"
        );
        assert!(diff * 1_000_000 <= n, "{diff} of {n} differ");
    }

    #[test]
    fn exact_gelu_known_values() {
        // GELU(1) = 0.5 (1 + erf(1/sqrt 2)) = 0.8413447460685429
        assert_eq!(gelu_exact(1.0), 0.841_344_746_068_542_9_f64 as f32);
        assert_eq!(gelu_exact(0.0), 0.0);
        assert_eq!(gelu_exact(-10.0), -0.0);
    }
}
