//! The weights of the control points at every sample: all of them, or only the K nearest,
//! renormalised over those. Fixed while attributes are fitted; rebuilt at every evaluation,
//! with each point's `∇ln f` and its Hessian, while positions are
//! ([`Weighting::moving_table`]).
//!
//! Weights are computed in the log domain, `ln f_i = −softplus(k ln d_i²)` with
//! `d_i² = |P − c_i|² / ρ²`, normalised by a max-shifted softmax, so no distance or order
//! overflows (SPEC §3.1's weights, exactly, when all points are kept). Their gradients are
//! `∇w_i = w_i (∇ln f_i − Σ_j w_j ∇ln f_j)` with `∇ln f_i = −σ(k ln d_i²) · 2k (P − c_i) /
//! (ρ² d_i²)`, and since `ln f_i` depends on `P − c_i` alone, `∂ln f_i/∂c_i = −∇ln f_i`: with
//! `∇ln f_i = a δ` (δ = P − c_i) its Hessian is
//! `a I − 4kσ (k (1 − σ) − 1) δδᵀ / |δ|⁴`, σ the logistic of `k ln d_i²`.
//!
//! With K nearest, the weight left out at a sample is at most `E / (S + E)`, S the kept
//! `Σ f`, `E = (N − K) f_{K+1}` (no left-out point is nearer than the (K+1)-th): the table
//! keeps the largest and the mean of that bound over its samples, and the weight left out
//! as computed exactly at a thousand of them. The fit adds what they leave out back, held
//! through each stage ([`super::problem::FarField`]).

use glam::{DMat3, DVec3};
use kiddo::{ImmutableKdTree, SquaredEuclidean};
use rayon::prelude::*;

/// A sparse table of weights: per sample the control points kept (in index order), their
/// weights and weight gradients (per mesh unit).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct WeightTable {
    offsets: Vec<usize>,
    points: Vec<u32>,
    weights: Vec<f64>,
    gradients: Vec<DVec3>,
    /// Per entry of a [`Weighting::moving_table`] (else empty): `∇ln f` of the point at the
    /// sample, per mesh unit, and its Hessian, per squared mesh unit.
    log_gradients: Vec<DVec3>,
    log_hessians: Vec<DMat3>,
    /// Largest bound on the weight left out at a sample (0 when all are kept).
    pub neglected_max: f64,
    /// Mean of that bound.
    pub neglected_mean: f64,
    /// The weight actually left out, computed exactly at up to [`MEASURED_SAMPLES`]
    /// samples spread over the table: the largest.
    pub neglected_measured_max: f64,
    /// And the mean.
    pub neglected_measured_mean: f64,
}

/// Samples at which the weight left out is computed exactly.
pub const MEASURED_SAMPLES: usize = 1000;

/// One sample's row: control points, weights, gradients.
pub type Row<'a> = (&'a [u32], &'a [f64], &'a [DVec3]);

/// One sample's row of a [`Weighting::moving_table`]: per kept point `∇ln f` and its Hessian.
pub type LogRow<'a> = (&'a [DVec3], &'a [DMat3]);

/// A sample's row as computed: kept points, weights, weight gradients, `∇ln f` and Hessians
/// of `ln f` (empty unless asked), the bound on the weight left out.
struct RowData {
    kept: Vec<u32>,
    weights: Vec<f64>,
    gradients: Vec<DVec3>,
    log_gradients: Vec<DVec3>,
    log_hessians: Vec<DMat3>,
    neglected: f64,
}

/// How the weights of a set are computed.
pub struct Weighting {
    positions: Vec<DVec3>,
    order: f64,
    radius: f64,
    nearest: usize,
    tree: Option<ImmutableKdTree<f64, 3>>,
}

/// `ln(1 + e^u)` without overflow.
fn softplus(u: f64) -> f64 {
    if u > 0.0 {
        u + (-u).exp().ln_1p()
    } else {
        u.exp().ln_1p()
    }
}

/// `e^u / (1 + e^u)` without overflow.
fn logistic(u: f64) -> f64 {
    if u >= 0.0 {
        1.0 / (1.0 + (-u).exp())
    } else {
        let e = u.exp();
        e / (1.0 + e)
    }
}

impl Weighting {
    /// The weights of control points at `positions` with order `order` and radius
    /// `radius`; `nearest` = 0 keeps all of them, else the `nearest` closest.
    pub fn new(positions: &[DVec3], order: f64, radius: f64, nearest: usize) -> Self {
        let truncated = nearest > 0 && nearest < positions.len();
        let tree = truncated
            .then(|| {
                let points: Vec<[f64; 3]> = positions.iter().map(|p| p.to_array()).collect();
                ImmutableKdTree::new_from_slice(&points).ok()
            })
            .flatten();
        Self {
            positions: positions.to_vec(),
            order,
            radius,
            nearest: if tree.is_some() { nearest } else { 0 },
            tree,
        }
    }

    /// The weights of the control points of `set` at their positions now, with its order
    /// and radius; `nearest` as in [`Self::new`].
    pub fn of_set(set: &crate::tcf::ControlSet, nearest: usize) -> Self {
        let positions: Vec<DVec3> = set
            .control_points
            .iter()
            .map(|p| DVec3::from_array(p.position))
            .collect();
        Self::new(&positions, set.order, set.radius, nearest)
    }

    /// Control points in all.
    pub fn len(&self) -> usize {
        self.positions.len()
    }

    /// Whether there are none.
    pub fn is_empty(&self) -> bool {
        self.positions.is_empty()
    }

    /// The control points' positions.
    pub fn positions(&self) -> &[DVec3] {
        &self.positions
    }

    /// The Hessian of `ln f` of point `i` at `p` (0 at the point itself, where it is 0 for
    /// k > 1 and undefined below).
    fn log_hessian(&self, i: usize, p: DVec3) -> DMat3 {
        let delta = p - self.positions[i];
        let rho2 = self.radius * self.radius;
        let d2 = delta.length_squared() / rho2;
        if d2 == 0.0 {
            return DMat3::ZERO;
        }
        let k = self.order;
        let u = k * d2.ln();
        let (sigma, rest) = (logistic(u), logistic(-u));
        let length2 = rho2 * d2;
        let a = -2.0 * k * sigma / length2;
        let q = -4.0 * k * sigma * (k * rest - 1.0) / (length2 * length2);
        let outer = DMat3::from_cols(delta * delta.x, delta * delta.y, delta * delta.z);
        DMat3::from_diagonal(DVec3::splat(a)) + outer * q
    }

    /// `ln f` and `∇ln f` of point `i` at `p` (`d²` held at `f64::MAX` where it overflows,
    /// beyond 1e154 units, so every point that far is equally far).
    fn log_basis(&self, i: usize, p: DVec3) -> (f64, DVec3) {
        let delta = p - self.positions[i];
        let rho2 = self.radius * self.radius;
        let d2 = (delta.length_squared() / rho2).min(f64::MAX);
        if d2 == 0.0 {
            return (0.0, DVec3::ZERO);
        }
        let u = self.order * d2.ln();
        let gradient = delta * (-logistic(u) * 2.0 * self.order / (rho2 * d2));
        (-softplus(u), gradient)
    }

    /// The kept points at `p`, their weights and gradients (and `ln f`'s derivatives if
    /// `moving`), and the bound on the rest.
    fn row(&self, p: DVec3, moving: bool) -> RowData {
        let (kept, next): (Vec<u32>, Option<u32>) = match &self.tree {
            None => ((0..self.positions.len() as u32).collect(), None),
            Some(tree) => {
                let wanted = std::num::NonZero::new(self.nearest + 1)
                    .unwrap_or(std::num::NonZero::<usize>::MIN);
                let found = tree
                    .query(&p.to_array())
                    .nearest_n::<SquaredEuclidean<f64>>(wanted)
                    .execute();
                let mut items: Vec<u32> = found.iter().map(|r| r.item).collect();
                let next = (items.len() > self.nearest).then(|| items[self.nearest]);
                items.truncate(self.nearest);
                // In index order, as every row of all weights is: neighbouring samples
                // then hold the same points in the same order.
                items.sort_unstable();
                (items, next)
            }
        };
        let logs: Vec<(f64, DVec3)> = kept
            .iter()
            .map(|&i| self.log_basis(i as usize, p))
            .collect();
        let top = logs.iter().map(|l| l.0).fold(f64::NEG_INFINITY, f64::max);
        let shifted: Vec<f64> = logs.iter().map(|l| (l.0 - top).exp()).collect();
        let sum: f64 = shifted.iter().sum();
        let weights: Vec<f64> = shifted.iter().map(|f| f / sum).collect();
        let mean_gradient = logs
            .iter()
            .zip(&weights)
            .fold(DVec3::ZERO, |a, (l, w)| a + l.1 * *w);
        let gradients = logs
            .iter()
            .zip(&weights)
            .map(|(l, w)| (l.1 - mean_gradient) * *w)
            .collect();
        let neglected = next.map_or(0.0, |j| {
            let e = (self.positions.len() - kept.len()) as f64
                * (self.log_basis(j as usize, p).0 - top).exp();
            e / (sum + e)
        });
        let (log_gradients, log_hessians) = if moving {
            (
                logs.iter().map(|l| l.1).collect(),
                kept.iter()
                    .map(|&i| self.log_hessian(i as usize, p))
                    .collect(),
            )
        } else {
            (Vec::new(), Vec::new())
        };
        RowData {
            kept,
            weights,
            gradients,
            log_gradients,
            log_hessians,
            neglected,
        }
    }

    /// The table at `samples`.
    pub fn table(&self, samples: &[DVec3]) -> WeightTable {
        self.build(samples, false)
    }

    /// The table at `samples` with every entry's `∇ln f` and Hessian of `ln f`, for
    /// derivatives with respect to the control points' positions
    /// ([`WeightTable::log_row`]).
    pub fn moving_table(&self, samples: &[DVec3]) -> WeightTable {
        self.build(samples, true)
    }

    fn build(&self, samples: &[DVec3], moving: bool) -> WeightTable {
        let rows: Vec<RowData> = samples.par_iter().map(|p| self.row(*p, moving)).collect();
        let mut table = WeightTable {
            offsets: Vec::with_capacity(samples.len() + 1),
            ..WeightTable::default()
        };
        table.offsets.push(0);
        let mut neglected_sum = 0.0;
        for row in rows {
            table.points.extend(row.kept);
            table.weights.extend(row.weights);
            table.gradients.extend(row.gradients);
            table.log_gradients.extend(row.log_gradients);
            table.log_hessians.extend(row.log_hessians);
            table.offsets.push(table.points.len());
            table.neglected_max = table.neglected_max.max(row.neglected);
            neglected_sum += row.neglected;
        }
        if !samples.is_empty() {
            table.neglected_mean = neglected_sum / samples.len() as f64;
        }
        if self.tree.is_some() && !samples.is_empty() {
            let step = samples.len().div_ceil(MEASURED_SAMPLES);
            let measured: Vec<f64> = (0..samples.len())
                .step_by(step)
                .map(|i| {
                    let p = samples[i];
                    let logs: Vec<f64> = (0..self.positions.len())
                        .map(|j| self.log_basis(j, p).0)
                        .collect();
                    let top = logs.iter().copied().fold(f64::NEG_INFINITY, f64::max);
                    let total: f64 = logs.iter().map(|l| (l - top).exp()).sum();
                    let (kept, _, _) = table.row(i);
                    let kept_sum: f64 = kept.iter().map(|&j| (logs[j as usize] - top).exp()).sum();
                    1.0 - kept_sum / total
                })
                .collect();
            table.neglected_measured_max = measured.iter().copied().fold(0.0, f64::max);
            table.neglected_measured_mean = measured.iter().sum::<f64>() / measured.len() as f64;
        }
        table
    }
}

impl WeightTable {
    /// Sample `i`'s row.
    pub fn row(&self, i: usize) -> Row<'_> {
        let range = self.offsets[i]..self.offsets[i + 1];
        (
            &self.points[range.clone()],
            &self.weights[range.clone()],
            &self.gradients[range],
        )
    }

    /// Sample `i`'s `∇ln f` and Hessians of `ln f`, per kept point, if the table was built
    /// by [`Weighting::moving_table`].
    pub fn log_row(&self, i: usize) -> Option<LogRow<'_>> {
        if self.log_gradients.is_empty() {
            return None;
        }
        let range = self.offsets[i]..self.offsets[i + 1];
        Some((
            &self.log_gradients[range.clone()],
            &self.log_hessians[range],
        ))
    }

    /// The table of the samples `rows`, in that order (the bounds on the weight left out
    /// stay the whole table's).
    pub fn select(&self, rows: &[usize]) -> WeightTable {
        let mut table = WeightTable {
            offsets: Vec::with_capacity(rows.len() + 1),
            neglected_max: self.neglected_max,
            neglected_mean: self.neglected_mean,
            neglected_measured_max: self.neglected_measured_max,
            neglected_measured_mean: self.neglected_measured_mean,
            ..WeightTable::default()
        };
        table.offsets.push(0);
        for &i in rows {
            let range = self.offsets[i]..self.offsets[i + 1];
            table.points.extend_from_slice(&self.points[range.clone()]);
            table
                .weights
                .extend_from_slice(&self.weights[range.clone()]);
            table
                .gradients
                .extend_from_slice(&self.gradients[range.clone()]);
            if !self.log_gradients.is_empty() {
                table
                    .log_gradients
                    .extend_from_slice(&self.log_gradients[range.clone()]);
                table
                    .log_hessians
                    .extend_from_slice(&self.log_hessians[range]);
            }
            table.offsets.push(table.points.len());
        }
        table
    }

    /// The weight of control point `j` at sample `i` (0 if not kept).
    pub fn weight(&self, i: usize, j: usize) -> f64 {
        let (points, weights, _) = self.row(i);
        points
            .iter()
            .position(|&p| p as usize == j)
            .map_or(0.0, |k| weights[k])
    }

    /// Samples.
    pub fn len(&self) -> usize {
        self.offsets.len().saturating_sub(1)
    }

    /// Whether there are none.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::tcf::{Scratch, WeightKernel};

    fn points(n: usize) -> Vec<DVec3> {
        (0..n)
            .map(|i| {
                let t = i as f64;
                DVec3::new((t * 1.7).sin() * 3.0, (t * 0.9).cos() * 2.0, t * 0.1)
            })
            .collect()
    }

    #[test]
    fn all_points_give_the_tcf_weights_and_gradients() {
        let positions = points(12);
        for (order, radius) in [(2.0, 1.0), (2.5, 0.7), (40.0, 3.0)] {
            let kernel = WeightKernel::new(&positions, order, radius);
            let table = Weighting::new(&positions, order, radius, 0);
            let samples = [
                DVec3::new(0.3, -0.2, 0.5),
                DVec3::new(5.0, 4.0, -3.0),
                positions[3],
            ];
            let t = table.table(&samples);
            let mut scratch = Scratch::default();
            for (i, p) in samples.iter().enumerate() {
                kernel.evaluate_with_gradient(*p, &mut scratch);
                let (kept, w, g) = t.row(i);
                assert_eq!(kept.len(), 12);
                for (k, &j) in kept.iter().enumerate() {
                    let j = j as usize;
                    assert!((w[k] - scratch.weights()[j]).abs() < 1e-12, "{order} {p}");
                    let reference = scratch.weight_gradient(j);
                    assert!((g[k] - reference).length() < 1e-9 * (1.0 + reference.length()));
                }
            }
            assert_eq!(t.neglected_max, 0.0);
        }
    }

    #[test]
    fn a_moving_table_carries_the_derivatives_of_ln_f() {
        let positions = points(6);
        let samples = [DVec3::new(0.3, -0.2, 0.5), DVec3::new(2.0, 1.5, -1.0)];
        for (order, radius) in [(2.0, 1.0), (2.5, 0.7), (0.7, 2.0), (40.0, 3.0)] {
            let weighting = Weighting::new(&positions, order, radius, 0);
            let table = weighting.moving_table(&samples);
            assert_eq!(table.row(0), weighting.table(&samples).row(0));
            let h = 1e-6;
            for (i, p) in samples.iter().enumerate() {
                let (gradients, hessians) = table.log_row(i).unwrap();
                for j in 0..positions.len() {
                    for c in 0..3 {
                        let mut e = DVec3::ZERO;
                        e[c] = h;
                        let (up, gp) = weighting.log_basis(j, *p + e);
                        let (um, gm) = weighting.log_basis(j, *p - e);
                        let g = gradients[j][c];
                        assert!(((up - um) / (2.0 * h) - g).abs() < 1e-6 * (1.0 + g.abs()));
                        let column = (gp - gm) / (2.0 * h);
                        let reference = hessians[j].col(c);
                        assert!(
                            (column - reference).length() < 1e-6 * (1.0 + reference.length()),
                            "k {order}: {column} against {reference}"
                        );
                    }
                }
            }
            // At a control point itself: finite.
            let at = weighting.moving_table(&positions[..1]);
            let (g, hs) = at.log_row(0).unwrap();
            assert!(g.iter().all(|v| v.is_finite()) && hs.iter().all(|m| m.is_finite()));
        }
        assert!(
            Weighting::new(&positions, 2.0, 1.0, 0)
                .table(&samples)
                .log_row(0)
                .is_none()
        );
    }

    #[test]
    fn the_nearest_are_kept_and_the_rest_is_bounded() {
        let positions = points(200);
        let exact = Weighting::new(&positions, 2.0, 0.5, 0);
        let nearest = Weighting::new(&positions, 2.0, 0.5, 16);
        let samples: Vec<DVec3> = (0..50)
            .map(|i| DVec3::new(i as f64 * 0.1 - 2.5, 0.3, 1.0))
            .collect();
        let (e, t) = (exact.table(&samples), nearest.table(&samples));
        for i in 0..samples.len() {
            let (kept, w, _) = t.row(i);
            assert_eq!(kept.len(), 16);
            assert!(kept.windows(2).all(|pair| pair[0] < pair[1]), "{kept:?}");
            // The true weight left out is within the bound.
            let left: f64 = (0..200)
                .filter(|j| !kept.contains(&(*j as u32)))
                .map(|j| e.weight(i, j))
                .sum();
            assert!(
                left <= t.neglected_max + 1e-15,
                "{left} > {}",
                t.neglected_max
            );
            // Kept weights are the exact ones renormalised.
            let kept_sum: f64 = kept.iter().map(|&j| e.weight(i, j as usize)).sum();
            for (k, &j) in kept.iter().enumerate() {
                assert!((w[k] - e.weight(i, j as usize) / kept_sum).abs() < 1e-12);
            }
        }
        assert!(t.neglected_mean <= t.neglected_max);
        // Measured exactly: below the bound; a larger K leaves out less.
        assert!(t.neglected_measured_max <= t.neglected_max);
        assert!(t.neglected_measured_max > 0.0);
        let more = Weighting::new(&positions, 2.0, 0.5, 64).table(&samples);
        assert!(more.neglected_measured_max < t.neglected_measured_max);
    }
}
