//! The normalised basis weights of SPEC §3.1 and their gradient.
//!
//! `f_i = 1 / (1 + d_i^(2k))` with `d_i = |P − c_i| / ρ`, `w_i = f_i / Σ_j f_j`.
//!
//! SPEC §3.1 asks for the log-space form `ln f_i = −softplus(k·ln d_i²)` followed by a
//! softmax. It is evaluated here in two regimes that are each exact to f64 rounding:
//!
//! * **near** (the largest `f_i` is at least [`FAST_PATH_MIN_F`]): `q_i = d_i^(2k)` and
//!   `f_i = 1/(1 + q_i)` directly — the softmax of `−softplus(u_i)` without its shift.
//!   A `q_i` that overflows gives `f_i = 0`, whose true relative weight is below 1e-150,
//!   far under f64 resolution. For orders in quarters up to [`MAX_FAST_ORDER`]
//!   ([`FastOrder`]: 2, but also 0.5, 1.5, 2.25, …), `q` is `d²` raised by multiplication
//!   and square roots (no logarithm or exponential); for other orders it is `e^(k·ln d²)`,
//!   with a branch-free `ln` and `exp` that vectorise;
//! * **far** (every `q_i` above ~1e146, so `softplus(u) = u` exactly): the shifted softmax
//!   `f_i ∝ e^(u_min − u_i)` with `u_i = k·ln d_i²`, whose largest term is exactly 1.
//!
//! Neither can overflow or form 0/0, and the nearest point always keeps the largest weight.
//! (The regime is chosen from the sum: `Σ f ≥ n · FAST_PATH_MIN_F` implies the largest
//! `f` is that big.)
//!
//! Control points are held as a structure of arrays so the loops over them vectorise.

use glam::DVec3;

use super::simd;

/// Largest order evaluated by repeated squaring ([`FastOrder`]).
pub const MAX_FAST_ORDER: u32 = 128;

/// An order `k = whole + quarters / 4` (quarters 0 to 3, k ≤ [`MAX_FAST_ORDER`]), whose
/// `q = (d²)^k` the fast path forms as `(d²)^whole` by binary exponentiation times `√d²`
/// (quarters 2 or 3) and `⁴√d² = √√d²` (quarters 1 or 3): a few correctly rounded
/// operations, with neither the cost nor the rounding of `e^(k ln d²)`. Like the integer
/// powers, a `q` that overflows gives `f = 0`, which the regimes' test catches.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct FastOrder {
    /// The integer part of k.
    pub whole: u32,
    /// The fraction of k in quarters, 0 to 3.
    pub quarters: u32,
}

impl FastOrder {
    /// The fast form of `order`, if it is a positive multiple of ¼ up to [`MAX_FAST_ORDER`].
    pub fn of(order: f64) -> Option<Self> {
        // Scaling by 4 is exact, so the test sees the order itself.
        let in_quarters = order * 4.0;
        let fast = in_quarters.fract() == 0.0 && order > 0.0 && order <= f64::from(MAX_FAST_ORDER);
        fast.then(|| {
            let in_quarters = in_quarters as u32;
            Self {
                whole: in_quarters / 4,
                quarters: in_quarters % 4,
            }
        })
    }

    /// `(d²)^k` for one `d2` given `(d²)^whole` in `integer_power`: only the roots the
    /// quarters need are taken.
    #[inline(always)]
    pub fn with_roots(self, integer_power: f64, d2: f64) -> f64 {
        match self.quarters {
            0 => integer_power,
            1 => integer_power * d2.sqrt().sqrt(),
            2 => integer_power * d2.sqrt(),
            _ => {
                let half = d2.sqrt();
                integer_power * half * half.sqrt()
            }
        }
    }
}

/// The fast path is trusted while the nearest point's `f` is at least this: any `f_i`
/// that then underflows (< 1e-308) has a relative weight below 1e-158.
pub const FAST_PATH_MIN_F: f64 = 1e-150;

/// Above this `q = d^(2k)`, `σ = q / (1 + q)` is 1 to f64 precision, so `σ / d²` is
/// computed as `1 / d²` without forming `q / d²` (which could overflow).
const SIGMOID_SATURATED_Q: f64 = 1e150;

/// Per-thread working memory for weight evaluation: reused from point to point, so a batch
/// allocates nothing per point.
#[derive(Debug, Default, Clone)]
pub struct WeightScratch {
    /// Squared scaled distances `d_i²`.
    pub(crate) d2: Vec<f64>,
    /// Unnormalised (possibly rescaled) basis values; after normalisation the weights `w_i`.
    pub(crate) f: Vec<f64>,
    /// Work array for the integer power.
    pub(crate) power_base: Vec<f64>,
    /// `(d²)^k` of [`simd::LANES`] points at every control point, for the lane kernels.
    pub(crate) lane_powers: Vec<f64>,
    /// Components of `w_i (∇ln f_i − Σ_j w_j ∇ln f_j)`, i.e. `∇w_i`, per axis.
    pub(crate) grad: [Vec<f64>; 3],
}

impl WeightScratch {
    fn resize(&mut self, n: usize) {
        self.d2.resize(n, 0.0);
        self.f.resize(n, 0.0);
        for g in &mut self.grad {
            g.resize(n, 0.0);
        }
    }

    /// The normalised weights of the last evaluation.
    pub fn weights(&self) -> &[f64] {
        &self.f
    }

    /// The gradient of weight `i` of the last evaluation with gradient, per unit length.
    pub fn weight_gradient(&self, i: usize) -> DVec3 {
        DVec3::new(self.grad[0][i], self.grad[1][i], self.grad[2][i])
    }
}

/// The positions, order and radius of a control set, laid out for the weight loops.
#[derive(Debug, Clone)]
pub struct WeightKernel {
    order: f64,
    fast_order: Option<FastOrder>,
    inv_radius2: f64,
    xs: Vec<f64>,
    ys: Vec<f64>,
    zs: Vec<f64>,
}

/// `base[i]^k` into `result`, by binary exponentiation over whole slices (vectorises).
fn integer_power(base: &mut [f64], result: &mut [f64], k: u32) {
    result.fill(1.0);
    let mut k = k;
    loop {
        if k & 1 == 1 {
            result
                .iter_mut()
                .zip(base.iter())
                .for_each(|(r, b)| *r *= b);
        }
        k >>= 1;
        if k == 0 {
            break;
        }
        base.iter_mut().for_each(|b| *b *= *b);
    }
}

impl WeightKernel {
    /// Builds the kernel. `order` and `radius` must be finite and > 0 (the control-set
    /// reader guarantees it).
    pub fn new(positions: &[DVec3], order: f64, radius: f64) -> Self {
        Self {
            order,
            fast_order: FastOrder::of(order),
            inv_radius2: 1.0 / (radius * radius),
            xs: positions.iter().map(|p| p.x).collect(),
            ys: positions.iter().map(|p| p.y).collect(),
            zs: positions.iter().map(|p| p.z).collect(),
        }
    }

    /// Number of control points.
    pub fn len(&self) -> usize {
        self.xs.len()
    }

    /// Whether there are no control points (never true for a validated set).
    pub fn is_empty(&self) -> bool {
        self.xs.is_empty()
    }

    /// The order k.
    pub fn order(&self) -> f64 {
        self.order
    }

    /// The positions as a structure of arrays (x, y, z), mesh units.
    pub(crate) fn coordinates(&self) -> (&[f64], &[f64], &[f64]) {
        (&self.xs, &self.ys, &self.zs)
    }

    /// `1 / ρ²`.
    pub(crate) fn inv_radius2(&self) -> f64 {
        self.inv_radius2
    }

    /// The order in the fast path's form, if it has one.
    pub(crate) fn fast_order(&self) -> Option<FastOrder> {
        self.fast_order
    }

    /// Whether this order uses the fast path (when it is stable at a point).
    pub fn has_fast_path(&self) -> bool {
        self.fast_order.is_some()
    }

    /// Normalised weights at `p`, left in `scratch.weights()`.
    pub fn evaluate(&self, p: DVec3, scratch: &mut WeightScratch) {
        self.evaluate_impl(p, scratch, false, true);
    }

    /// Normalised weights at `p` and their gradients (per unit length, world frame).
    pub fn evaluate_with_gradient(&self, p: DVec3, scratch: &mut WeightScratch) {
        self.evaluate_impl(p, scratch, true, true);
    }

    /// As [`Self::evaluate_with_gradient`], choosing the path: `allow_fast = false` takes
    /// `d^(2k) = e^(k ln d²)` even for the fast path's orders (for tests comparing the two).
    pub fn evaluate_impl(
        &self,
        p: DVec3,
        scratch: &mut WeightScratch,
        with_gradient: bool,
        allow_fast: bool,
    ) {
        let sum = self.basis(p, scratch, with_gradient, allow_fast);
        simd::scale(&mut scratch.f, 1.0 / sum);
        if with_gradient {
            self.finish_gradient(p, scratch);
        }
    }

    /// The basis values at `p`, all multiplied by one positive factor, into the scratch;
    /// returns their sum, which is at least [`FAST_PATH_MIN_F`] (so `f_i / sum` are the
    /// weights, and dividing by the sum is safe). With `with_gradient`, `grad[0]` also
    /// receives `σ_i / d_i²` for [`Self::finish_gradient`].
    pub(crate) fn basis(
        &self,
        p: DVec3,
        scratch: &mut WeightScratch,
        with_gradient: bool,
        allow_fast: bool,
    ) -> f64 {
        let n = self.len();
        scratch.resize(n);
        match self.fast_order.filter(|_| allow_fast) {
            Some(order) => self.fast_path(p, scratch, order, with_gradient),
            None => {
                let WeightScratch { d2, f, .. } = scratch;
                simd::squared_distances(
                    &self.xs,
                    &self.ys,
                    &self.zs,
                    p.to_array(),
                    self.inv_radius2,
                    d2,
                );
                simd::real_power(d2, self.order, f);
                Self::basis_from_powers(scratch, with_gradient);
            }
        }
        let sum = simd::sum(&scratch.f);
        // sum ≥ n·min ⇒ the largest f ≥ FAST_PATH_MIN_F: every lost f is negligible.
        if sum >= n as f64 * FAST_PATH_MIN_F {
            return sum;
        }
        // The far path: every q is above ~1e146, so 1 + q = q and σ = 1 to f64 precision.
        let WeightScratch { d2, f, grad, .. } = scratch;
        simd::far_basis(d2, self.order, f);
        if with_gradient {
            for (g, d2) in grad[0].iter_mut().zip(d2.iter()) {
                *g = 1.0 / d2;
            }
        }
        // The largest rescaled f is exactly 1, so the sum is ≥ 1.
        simd::sum(f)
    }

    /// The fast path: the squared distances and `f_i = 1 / (1 + d_i^(2k))`, with `d^(2k)`
    /// by multiplication and square roots ([`FastOrder`]).
    fn fast_path(
        &self,
        p: DVec3,
        scratch: &mut WeightScratch,
        order: FastOrder,
        with_gradient: bool,
    ) {
        let WeightScratch {
            d2, f, power_base, ..
        } = scratch;
        let (xs, ys, zs, s) = (&self.xs, &self.ys, &self.zs, self.inv_radius2);
        if !with_gradient && order.quarters == 0 && (1..=6).contains(&order.whole) {
            // The common case in one fused pass: d², q and f together.
            simd::basis_small_order(xs, ys, zs, p.to_array(), s, order.whole, d2, f);
            return;
        }
        simd::squared_distances(xs, ys, zs, p.to_array(), s, d2);
        power_base.clear();
        power_base.extend_from_slice(d2);
        integer_power(power_base, f, order.whole);
        if order.quarters != 0 {
            for (q, &d2) in f.iter_mut().zip(d2.iter()) {
                *q = order.with_roots(*q, d2);
            }
        }
        Self::basis_from_powers(scratch, with_gradient);
    }

    /// From `q_i = d_i^(2k)` in `f`: `σ_i/d_i² = (q_i/d_i²)/(1 + q_i)` into `grad[0]` (when
    /// asked; saturating to `1/d_i²` for huge q, 0 at d = 0 where it multiplies
    /// `P − c_i = 0`), then `f_i = 1/(1 + q_i)` (0 where q overflowed to ∞).
    fn basis_from_powers(scratch: &mut WeightScratch, with_gradient: bool) {
        let WeightScratch { d2, f, grad, .. } = scratch;
        if with_gradient {
            for ((g, &q), &d2) in grad[0].iter_mut().zip(f.iter()).zip(d2.iter()) {
                *g = if d2 == 0.0 {
                    0.0
                } else if q < SIGMOID_SATURATED_Q {
                    (q / d2) / (1.0 + q)
                } else {
                    1.0 / d2
                };
            }
        }
        for q in f.iter_mut() {
            *q = 1.0 / (1.0 + *q);
        }
    }

    /// From `w_i` (in `f`) and `σ_i/d_i²` (in `grad[0]`), the weight gradients
    /// `∇w_i = w_i (a_i − ā)`, with `a_i = ∇ln f_i = −2k (σ_i/d_i²) (P − c_i)/ρ²`.
    fn finish_gradient(&self, p: DVec3, scratch: &mut WeightScratch) {
        let c = -2.0 * self.order * self.inv_radius2;
        let WeightScratch { f, grad, .. } = scratch;
        let [gx, gy, gz] = grad;
        let mut mean = DVec3::ZERO;
        for i in 0..f.len() {
            let s = c * gx[i];
            let a = DVec3::new(
                s * (p.x - self.xs[i]),
                s * (p.y - self.ys[i]),
                s * (p.z - self.zs[i]),
            );
            gx[i] = a.x;
            gy[i] = a.y;
            gz[i] = a.z;
            mean += a * f[i];
        }
        for i in 0..f.len() {
            gx[i] = f[i] * (gx[i] - mean.x);
            gy[i] = f[i] * (gy[i] - mean.y);
            gz[i] = f[i] * (gz[i] - mean.z);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn weights(kernel: &WeightKernel, p: DVec3, fast: bool) -> Vec<f64> {
        let mut s = WeightScratch::default();
        kernel.evaluate_impl(p, &mut s, false, fast);
        s.weights().to_vec()
    }

    #[test]
    fn hand_values() {
        // 1D points 0 and 2, k = 1: at P = 0, f = (1, 1/5), w = (5/6, 1/6); at P = 1, ½ each.
        let kernel = WeightKernel::new(&[DVec3::ZERO, DVec3::new(2.0, 0.0, 0.0)], 1.0, 1.0);
        for fast in [true, false] {
            let w = weights(&kernel, DVec3::ZERO, fast);
            assert!(
                (w[0] - 5.0 / 6.0).abs() < 1e-15 && (w[1] - 1.0 / 6.0).abs() < 1e-15,
                "{w:?}"
            );
            let w = weights(&kernel, DVec3::X, fast);
            assert!((w[0] - 0.5).abs() < 1e-15 && (w[1] - 0.5).abs() < 1e-15);
        }
        // Radius 2 halves every distance: at P = 0, d₁ = 1, f = (1, ½), w = (⅔, ⅓).
        let kernel = WeightKernel::new(&[DVec3::ZERO, DVec3::new(2.0, 0.0, 0.0)], 1.0, 2.0);
        let w = weights(&kernel, DVec3::ZERO, true);
        assert!((w[0] - 2.0 / 3.0).abs() < 1e-15, "{w:?}");
        // Order 1.5 (square roots or logarithms): d = 2 → f = 1/(1 + 2³) = 1/9.
        let kernel = WeightKernel::new(&[DVec3::ZERO, DVec3::new(2.0, 0.0, 0.0)], 1.5, 1.0);
        assert!(kernel.has_fast_path());
        for fast in [true, false] {
            let w = weights(&kernel, DVec3::ZERO, fast);
            assert!((w[0] - 0.9).abs() < 1e-15, "{w:?}");
        }
        // Order 0.25: d = 16 → f = 1/(1 + 16^0.5) = 1/5, w = (5/6, 1/6).
        let kernel = WeightKernel::new(&[DVec3::ZERO, DVec3::new(16.0, 0.0, 0.0)], 0.25, 1.0);
        let w = weights(&kernel, DVec3::ZERO, true);
        assert!((w[0] - 5.0 / 6.0).abs() < 1e-15, "{w:?}");
        // Order 1.3: logarithms only.
        let kernel = WeightKernel::new(&[DVec3::ZERO, DVec3::new(2.0, 0.0, 0.0)], 1.3, 1.0);
        assert!(!kernel.has_fast_path());
    }

    #[test]
    fn fast_powers_agree_with_real_powers() {
        let positions: Vec<DVec3> = (0..37)
            .map(|i| {
                let t = f64::from(i);
                DVec3::new((t * 1.3).sin() * 5.0, (t * 0.7).cos() * 3.0, t * 0.1)
            })
            .collect();
        for k in [
            1.0, 2.0, 3.0, 4.0, 5.0, 7.0, 16.0, 100.0, 0.25, 0.5, 0.75, 1.5, 2.25, 2.5, 3.75, 99.5,
        ] {
            let kernel = WeightKernel::new(&positions, k, 1.5);
            assert!(kernel.has_fast_path(), "k = {k}");
            for j in 0..50 {
                let t = f64::from(j);
                let p = DVec3::new(t * 0.31 - 8.0, (t * 0.9).sin() * 4.0, 1.0 + t * 0.05);
                let (a, b) = (weights(&kernel, p, true), weights(&kernel, p, false));
                for (x, y) in a.iter().zip(&b) {
                    assert!((x - y).abs() < 1e-13, "k = {k} at {p}: {x} vs {y}");
                }
                let mut sa = WeightScratch::default();
                let mut sb = WeightScratch::default();
                kernel.evaluate_impl(p, &mut sa, true, true);
                kernel.evaluate_impl(p, &mut sb, true, false);
                for i in 0..positions.len() {
                    let (ga, gb) = (sa.weight_gradient(i), sb.weight_gradient(i));
                    assert!(
                        (ga - gb).length() <= 1e-11 * (1.0 + gb.length()),
                        "k = {k}: {ga} vs {gb}"
                    );
                }
            }
        }
    }

    #[test]
    fn fast_orders_are_the_multiples_of_a_quarter_up_to_the_limit() {
        let fast = |k: f64| FastOrder::of(k).map(|o| (o.whole, o.quarters));
        assert_eq!(fast(2.0), Some((2, 0)));
        assert_eq!(fast(2.5), Some((2, 2)));
        assert_eq!(fast(0.25), Some((0, 1)));
        assert_eq!(fast(3.75), Some((3, 3)));
        assert_eq!(fast(128.0), Some((128, 0)));
        for k in [
            0.0,
            -1.0,
            0.1,
            2.3,
            2.125,
            128.25,
            1e300,
            f64::NAN,
            f64::INFINITY,
        ] {
            assert_eq!(fast(k), None, "k = {k}");
        }
    }

    #[test]
    fn gradient_matches_central_differences() {
        let positions = [
            DVec3::new(-3.0, 0.0, 0.0),
            DVec3::new(-1.0, 0.5, 0.0),
            DVec3::new(1.5, 0.0, 1.0),
            DVec3::new(2.0, -1.0, 0.0),
        ];
        for k in [0.6, 1.0, 2.0, 3.5] {
            let kernel = WeightKernel::new(&positions, k, 1.3);
            let mut s = WeightScratch::default();
            let p = DVec3::new(0.3, 0.2, -0.4);
            kernel.evaluate_with_gradient(p, &mut s);
            let h = 1e-6;
            for i in 0..positions.len() {
                let g = s.weight_gradient(i);
                for axis in 0..3 {
                    let e = DVec3::AXES[axis] * h;
                    let fd = (weights(&kernel, p + e, true)[i] - weights(&kernel, p - e, true)[i])
                        / (2.0 * h);
                    assert!(
                        (fd - g[axis]).abs() < 1e-8,
                        "k {k} i {i} axis {axis}: {fd} vs {}",
                        g[axis]
                    );
                }
            }
        }
    }

    #[test]
    fn huge_orders_and_distances() {
        // Two points 1e12 away (k = 100): d^(2k) = 1e2400 overflows any direct formula.
        let positions = [DVec3::ZERO, DVec3::new(1.0, 0.0, 0.0)];
        for k in [0.1, 1.0, 2.0, 50.0, 100.0] {
            let kernel = WeightKernel::new(&positions, k, 1.0);
            // Beyond SPEC's range too: |p − c|² overflows to ∞ past 1.3e154.
            for p in [
                DVec3::new(1e12, 0.0, 0.0),
                DVec3::new(-1e12, 3.0, 0.0),
                DVec3::new(0.0, 0.0, 1e12),
                DVec3::new(1e155, 0.0, 0.0),
                DVec3::new(-1e300, 1e300, 0.0),
            ] {
                let mut s = WeightScratch::default();
                kernel.evaluate_with_gradient(p, &mut s);
                let w = s.weights();
                assert!(
                    w.iter().all(|w| w.is_finite() && (0.0..=1.0).contains(w)),
                    "k {k} {p}: {w:?}"
                );
                assert!((w.iter().sum::<f64>() - 1.0).abs() < 1e-14);
                assert!((0..2).all(|i| s.weight_gradient(i).is_finite()));
            }
            // The nearer point wins at large k, and is never lost.
            let w = weights(&kernel, DVec3::new(-1e12, 0.0, 0.0), true);
            assert!(w[0] >= 0.5, "k {k}: {w:?}");
        }
        // k = 100: at distance 1e6, 1e6 + 1 the ratio is (1 + 1e-6)^(−200) ≈ 1 − 2e-4.
        let kernel = WeightKernel::new(&positions, 100.0, 1.0);
        let w = weights(&kernel, DVec3::new(-1e6, 0.0, 0.0), true);
        let expected = 1.0 / (1.0 + (1.0 + 1e-6f64).powi(-200));
        assert!((w[0] - expected).abs() < 1e-12, "{w:?} vs {expected}");
    }

    #[test]
    fn coincident_points_and_points_on_control_points() {
        let positions = [DVec3::ONE, DVec3::ONE, DVec3::new(3.0, 1.0, 1.0)];
        for k in [0.1, 0.5, 1.0, 2.0, 100.0] {
            let kernel = WeightKernel::new(&positions, k, 1.0);
            let mut s = WeightScratch::default();
            kernel.evaluate_with_gradient(DVec3::ONE, &mut s);
            let w = s.weights().to_vec();
            assert!((w[0] - w[1]).abs() < 1e-15 && w[0] > w[2], "k {k}: {w:?}");
            assert!((0..3).all(|i| s.weight_gradient(i).is_finite()), "k {k}");
            // A hair away from the point: still finite (k < ½ has a cusp there).
            kernel.evaluate_with_gradient(DVec3::ONE + DVec3::splat(1e-300), &mut s);
            assert!(s.weights().iter().all(|w| w.is_finite()));
            assert!((0..3).all(|i| s.weight_gradient(i).is_finite()), "k {k}");
        }
    }
}
