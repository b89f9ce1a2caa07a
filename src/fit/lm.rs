//! Levenberg–Marquardt with a trust region, as an argmin [`Solver`], so argmin's executor,
//! iteration cap, observers and termination serve it.
//!
//! Each iteration linearises the problem once (cost, gradient `g = Jᵀr` and Gauss–Newton
//! matrix `H = JᵀJ`, robustly weighted, from [`NormalEquations`]) and solves
//! `(H + λ D) δ = −g` by Cholesky (dense, or sparse for problems whose H is formed
//! block-sparse, [`Curvature::Sparse`]), with Marquardt's
//! scaling `D = diag(H)` (floored, so a parameter no residual sees gets no step, rather
//! than a singular system). A step is
//! taken when the actual cost reduction is a positive share ρ of the predicted one; λ then
//! shrinks by `max(⅓, 1 − (2ρ − 1)³)` (Nielsen 1999), otherwise it grows by ν, ν doubling
//! on each refusal. Where asked ([`LevenbergMarquardt::extend_steps`]), a step that gained
//! more than [`EXTEND_ABOVE`] of its prediction is doubled while the cost keeps falling. Directions the residuals cannot see have zero gradient, so they never
//! move, and parameters they barely see (a diagonal of H below [`HOLD_BELOW`] of the
//! largest) are held: the gauge holds without priors.
//!
//! It stops when the relative cost reduction, the gradient or the step falls below its
//! tolerance, when no damping gives a reduction, or at argmin's iteration cap; the
//! [`Termination`] says which.

use argmin::core::{
    Error, IterState, KV, Problem, Solver, State, TerminationReason, TerminationStatus,
};
use nalgebra::{DMatrix, DVector};
use serde::Serialize;

use super::sparse::BlockSparse;

/// What a least-squares problem gives the solver.
pub trait NormalEquations {
    /// The cost `½ Σ ρ(r²)` at `x`; `+∞` outside the domain.
    fn cost(&self, x: &DVector<f64>) -> Result<f64, Error>;
    /// The cost with the gradient and the Gauss–Newton matrix at `x`.
    fn linearise(&self, x: &DVector<f64>) -> Result<Linearisation, Error>;
}

impl<T: NormalEquations + ?Sized> NormalEquations for &T {
    fn cost(&self, x: &DVector<f64>) -> Result<f64, Error> {
        (**self).cost(x)
    }
    fn linearise(&self, x: &DVector<f64>) -> Result<Linearisation, Error> {
        (**self).linearise(x)
    }
}

/// A problem linearised at a point.
pub struct Linearisation {
    /// Cost.
    pub cost: f64,
    /// Residuals in all.
    pub residuals: usize,
    /// `Jᵀ r`.
    pub gradient: DVector<f64>,
    /// `Jᵀ J`.
    pub hessian: Curvature,
    /// Of the time it took, seconds spent on the residuals and their Jacobian rows (the
    /// rest formed `Jᵀ r` and `Jᵀ J`); `None` where the problem does not tell them apart.
    pub evaluation_seconds: Option<f64>,
}

/// Where a stage's solver spent its time, seconds (wall clock, both cores).
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, serde::Deserialize)]
pub struct SolverProfile {
    /// Evaluating the residuals alone (the cost of every step tried).
    pub residuals_seconds: f64,
    /// Evaluating the residuals with their Jacobian rows.
    pub jacobian_seconds: f64,
    /// Forming the normal equations, `Jᵀ r` and `Jᵀ J`, from those rows.
    pub normal_equations_seconds: f64,
    /// Factoring and solving the damped normal equations, every damping tried.
    pub factoring_seconds: f64,
    /// Linearisations (one an iteration).
    pub linearisations: u64,
    /// Cost evaluations (the start and every step tried).
    pub cost_evaluations: u64,
}

/// `JᵀJ`, dense or block-sparse.
pub enum Curvature {
    /// The matrix: steps by dense Cholesky.
    Dense(DMatrix<f64>),
    /// The blocks some residual sees, for problems too large for a dense matrix: steps by
    /// sparse Cholesky.
    Sparse(BlockSparse),
}

impl Curvature {
    /// Diagonal entry `i`.
    pub fn diagonal(&self, i: usize) -> f64 {
        match self {
            Self::Dense(h) => h[(i, i)],
            Self::Sparse(h) => h.diagonal_entry(i),
        }
    }

    /// `JᵀJ v`.
    pub fn apply(&self, v: &DVector<f64>) -> DVector<f64> {
        match self {
            Self::Dense(h) => h * v,
            Self::Sparse(h) => DVector::from_vec(h.apply(v.as_slice())),
        }
    }

    /// The step `(H + diag(shift)) δ = b` with the `held` parameters' rows and columns
    /// left out (their step is 0); `None` when the damped matrix is not positive definite.
    fn solve(&self, shift: &[f64], held: &[bool], b: &DVector<f64>) -> Option<DVector<f64>> {
        match self {
            Self::Dense(h) => {
                let mut a = h.clone();
                for (i, d) in shift.iter().enumerate() {
                    a[(i, i)] += d;
                }
                a.cholesky().map(|c| c.solve(b))
            }
            Self::Sparse(h) => h
                .solve_shifted(shift, held, b.as_slice())
                .map(DVector::from_vec),
        }
    }
}

/// Why the solver stopped.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Termination {
    /// The relative cost reduction fell below `cost_tolerance`.
    CostTolerance,
    /// The largest scaled gradient component fell below `gradient_tolerance`.
    GradientTolerance,
    /// The step fell below `step_tolerance` relative to the parameters.
    StepTolerance,
    /// No damping gave a lower cost: a minimum to rounding.
    NoReduction,
    /// The iteration cap.
    IterationCap,
    /// Interrupted (Ctrl-C or a termination signal): the best parameters so far.
    Interrupted,
}

impl Termination {
    /// Whether it counts as converged.
    pub fn converged(self) -> bool {
        !matches!(self, Self::IterationCap | Self::Interrupted)
    }
}

/// The argmin state of this solver: parameters, gradient and Hessian are nalgebra types.
pub type LmState = IterState<DVector<f64>, DVector<f64>, (), DMatrix<f64>, (), f64>;

/// Called after every iteration with its number and cost.
pub type IterationObserver = std::sync::Arc<dyn Fn(u64, f64) + Send + Sync>;

/// The solver's settings and its working state.
#[derive(Clone)]
pub struct LevenbergMarquardt {
    /// Stop when `(f − f_new) / f` of an accepted step is below this.
    pub cost_tolerance: f64,
    /// Stop when `max_i |g_i| / √(D_i · 2f)` is below this (a cosine between the residual
    /// and the Jacobian's columns).
    pub gradient_tolerance: f64,
    /// Stop when `‖δ‖ ≤ step_tolerance · (‖x‖ + step_tolerance)`.
    pub step_tolerance: f64,
    /// Starting damping λ, relative to Marquardt's scaling.
    pub initial_damping: f64,
    /// Whether an accepted step that gained more than [`EXTEND_ABOVE`] of its prediction
    /// is doubled while the cost keeps falling (at most [`EXTENSIONS`] times).
    pub extend_steps: bool,
    lambda: f64,
    nu: f64,
    cost: f64,
    termination: Option<Termination>,
    /// Cost after every iteration (the first entry is the start).
    pub history: Vec<f64>,
    /// Set from outside to stop at the end of the iteration, keeping the best so far.
    pub interrupt: Option<std::sync::Arc<std::sync::atomic::AtomicBool>>,
    /// Told of every iteration.
    pub observer: Option<IterationObserver>,
    /// Where the time went.
    pub profile: SolverProfile,
}

impl Default for LevenbergMarquardt {
    fn default() -> Self {
        Self {
            cost_tolerance: 1e-10,
            gradient_tolerance: 1e-10,
            step_tolerance: 1e-10,
            initial_damping: 1e-3,
            extend_steps: false,
            lambda: 1e-3,
            nu: 2.0,
            cost: f64::INFINITY,
            termination: None,
            history: Vec::new(),
            interrupt: None,
            observer: None,
            profile: SolverProfile::default(),
        }
    }
}

impl LevenbergMarquardt {
    /// The default settings, stopped by `interrupt` and told of every iteration.
    pub fn controlled(
        interrupt: Option<std::sync::Arc<std::sync::atomic::AtomicBool>>,
        observer: Option<IterationObserver>,
    ) -> Self {
        Self {
            interrupt,
            observer,
            ..Self::default()
        }
    }

    /// Why it stopped, once it has (the iteration cap when argmin stopped it).
    pub fn termination(&self) -> Termination {
        self.termination.unwrap_or(Termination::IterationCap)
    }

    fn stop(&mut self, why: Termination) {
        self.termination = Some(why);
    }
}

/// Smallest scaling entry, relative to the largest diagonal of H: keeps `H + λD` positive
/// definite where a parameter has no observation.
const SCALING_FLOOR: f64 = 1e-12;
/// A parameter whose diagonal of H is below this share of the largest is held: the data
/// say nothing about it that rounding would not swamp.
pub const HOLD_BELOW: f64 = 1e-10;
/// An accepted step whose actual reduction is more than this share of the predicted one
/// is extended: doubled while the cost keeps falling, at most [`EXTENSIONS`] times.
const EXTEND_ABOVE: f64 = 1.5;
/// Doublings of a step at most.
const EXTENSIONS: usize = 3;
/// Refused steps in one iteration before giving up.
const MAX_REFUSALS: usize = 40;

impl<O: NormalEquations> Solver<O, LmState> for LevenbergMarquardt {
    fn name(&self) -> &str {
        "Levenberg-Marquardt"
    }

    fn init(
        &mut self,
        problem: &mut Problem<O>,
        state: LmState,
    ) -> Result<(LmState, Option<KV>), Error> {
        let x = state
            .get_param()
            .cloned()
            .ok_or_else(|| Error::msg("Levenberg-Marquardt needs a starting point"))?;
        let clock = std::time::Instant::now();
        let cost = problem.problem("cost", |p| p.cost(&x))?;
        self.profile.residuals_seconds += clock.elapsed().as_secs_f64();
        self.profile.cost_evaluations += 1;
        if !cost.is_finite() {
            return Err(Error::msg("the cost is not finite at the start"));
        }
        self.cost = cost;
        self.lambda = self.initial_damping;
        self.nu = 2.0;
        self.termination = None;
        self.history = vec![cost];
        Ok((state.cost(cost), None))
    }

    fn next_iter(
        &mut self,
        problem: &mut Problem<O>,
        mut state: LmState,
    ) -> Result<(LmState, Option<KV>), Error> {
        let x = state
            .take_param()
            .ok_or_else(|| Error::msg("no parameters in the state"))?;
        let clock = std::time::Instant::now();
        let mut lin = problem.problem("linearise", |p| p.linearise(&x))?;
        let seconds = clock.elapsed().as_secs_f64();
        let evaluation = lin.evaluation_seconds.unwrap_or(seconds).min(seconds);
        self.profile.jacobian_seconds += evaluation;
        self.profile.normal_equations_seconds += seconds - evaluation;
        self.profile.linearisations += 1;
        let n = x.len();
        let max_diagonal = (0..n).map(|i| lin.hessian.diagonal(i)).fold(0.0, f64::max);
        // Parameters the residuals barely see would take steps of their rounding noise
        // divided by nearly nothing: hold them.
        let held: Vec<bool> = (0..n)
            .map(|i| lin.hessian.diagonal(i) <= HOLD_BELOW * max_diagonal)
            .collect();
        for i in (0..n).filter(|&i| held[i]) {
            if let Curvature::Dense(h) = &mut lin.hessian {
                for k in 0..n {
                    h[(i, k)] = 0.0;
                    h[(k, i)] = 0.0;
                }
            }
            lin.gradient[i] = 0.0;
        }
        let floor = SCALING_FLOOR * max_diagonal.max(f64::MIN_POSITIVE);
        let scaling: Vec<f64> = (0..n).map(|i| lin.hessian.diagonal(i).max(floor)).collect();
        let scaled_gradient = (0..n)
            .map(|i| {
                lin.gradient[i].abs() / (scaling[i] * 2.0 * lin.cost).sqrt().max(f64::MIN_POSITIVE)
            })
            .fold(0.0, f64::max);
        if lin.cost == 0.0 || scaled_gradient <= self.gradient_tolerance {
            self.stop(Termination::GradientTolerance);
            return Ok((state.param(x).cost(lin.cost).gradient(lin.gradient), None));
        }
        for _ in 0..MAX_REFUSALS {
            let shift: Vec<f64> = scaling.iter().map(|d| self.lambda * d).collect();
            let clock = std::time::Instant::now();
            let solved = lin.hessian.solve(&shift, &held, &(-&lin.gradient));
            self.profile.factoring_seconds += clock.elapsed().as_secs_f64();
            let Some(step) = solved else {
                self.lambda *= self.nu;
                self.nu *= 2.0;
                continue;
            };
            let mut curvature = lin.hessian.apply(&step);
            for i in (0..n).filter(|&i| held[i]) {
                curvature[i] = 0.0;
            }
            let predicted = -(lin.gradient.dot(&step) + 0.5 * step.dot(&curvature));
            let candidate = &x + &step;
            let clock = std::time::Instant::now();
            let cost = problem.problem("cost", |p| p.cost(&candidate))?;
            self.profile.residuals_seconds += clock.elapsed().as_secs_f64();
            self.profile.cost_evaluations += 1;
            let rho = (lin.cost - cost) / predicted;
            if cost.is_finite() && predicted > 0.0 && rho > 0.0 {
                self.lambda *= (1.0 - (2.0 * rho - 1.0).powi(3)).max(1.0 / 3.0);
                self.nu = 2.0;
                let (mut candidate, mut cost, mut step) = (candidate, cost, step);
                if self.extend_steps && rho > EXTEND_ABOVE {
                    // The cost fell faster than the model said: the model's curvature is
                    // too high along the step (a robust loss past its bend, a texture's
                    // nonlinear pixels), so go on along it while the cost keeps falling.
                    for _ in 0..EXTENSIONS {
                        let longer = &step * 2.0;
                        let further = &x + &longer;
                        let clock = std::time::Instant::now();
                        let further_cost = problem.problem("cost", |p| p.cost(&further))?;
                        self.profile.residuals_seconds += clock.elapsed().as_secs_f64();
                        self.profile.cost_evaluations += 1;
                        // Not lower, or not a number: stop there.
                        if further_cost.partial_cmp(&cost) != Some(std::cmp::Ordering::Less) {
                            break;
                        }
                        (candidate, cost, step) = (further, further_cost, longer);
                    }
                }
                let reduction = (lin.cost - cost) / lin.cost;
                let small_step =
                    step.norm() <= self.step_tolerance * (x.norm() + self.step_tolerance);
                self.cost = cost;
                self.history.push(cost);
                if reduction < self.cost_tolerance {
                    self.stop(Termination::CostTolerance);
                } else if small_step {
                    self.stop(Termination::StepTolerance);
                }
                state = state.param(candidate).cost(cost).gradient(lin.gradient);
                return Ok((state, None));
            }
            self.lambda *= self.nu;
            self.nu *= 2.0;
            if !self.lambda.is_finite() {
                break;
            }
        }
        self.stop(Termination::NoReduction);
        Ok((state.param(x).cost(lin.cost).gradient(lin.gradient), None))
    }

    fn terminate(&mut self, state: &LmState) -> TerminationStatus {
        if let Some(observer) = &self.observer {
            observer(state.get_iter(), self.cost);
        }
        let interrupted = self
            .interrupt
            .as_ref()
            .is_some_and(|flag| flag.load(std::sync::atomic::Ordering::SeqCst));
        if interrupted && self.termination.is_none() {
            self.stop(Termination::Interrupted);
        }
        match self.termination {
            Some(why) => {
                TerminationStatus::Terminated(TerminationReason::SolverExit(format!("{why:?}")))
            }
            None => TerminationStatus::NotTerminated,
        }
    }
}

/// Runs the solver from `start` for at most `max_iterations`: the best parameters, their
/// cost, the iterations, why it stopped and the cost history.
pub fn minimise<O: NormalEquations>(
    problem: O,
    start: DVector<f64>,
    solver: LevenbergMarquardt,
    max_iterations: u64,
) -> Result<Minimum, Error> {
    let result = argmin::core::Executor::new(problem, solver)
        .configure(|s| s.param(start).max_iters(max_iterations))
        .run()?;
    let iterations = result.state.get_iter();
    let solver = result.solver;
    let mut state = result.state;
    let cost = state.get_best_cost();
    let x = state
        .take_best_param()
        .or_else(|| state.take_param())
        .ok_or_else(|| Error::msg("no parameters after the solve"))?;
    Ok(Minimum {
        x,
        cost,
        iterations,
        termination: solver.termination(),
        profile: solver.profile,
        history: solver.history,
    })
}

/// The result of [`minimise`].
#[derive(Debug, Clone, PartialEq)]
pub struct Minimum {
    /// Parameters.
    pub x: DVector<f64>,
    /// Their cost.
    pub cost: f64,
    /// Iterations taken.
    pub iterations: u64,
    /// Why it stopped.
    pub termination: Termination,
    /// Cost per iteration, the start first.
    pub history: Vec<f64>,
    /// Where the time went.
    pub profile: SolverProfile,
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Residuals with a dense Jacobian, for tests.
    struct Residuals<F: Fn(&DVector<f64>) -> (DVector<f64>, DMatrix<f64>)>(F);

    impl<F: Fn(&DVector<f64>) -> (DVector<f64>, DMatrix<f64>)> NormalEquations for Residuals<F> {
        fn cost(&self, x: &DVector<f64>) -> Result<f64, Error> {
            Ok(0.5 * (self.0)(x).0.norm_squared())
        }
        fn linearise(&self, x: &DVector<f64>) -> Result<Linearisation, Error> {
            let (r, j) = (self.0)(x);
            let jt = j.transpose();
            Ok(Linearisation {
                cost: 0.5 * r.norm_squared(),
                residuals: r.len(),
                gradient: &jt * &r,
                hessian: Curvature::Dense(&jt * &j),
                evaluation_seconds: None,
            })
        }
    }

    /// The same residuals, with `JᵀJ` block-sparse (sparse Cholesky steps), blocks of the
    /// given size.
    struct SparseResiduals<F: Fn(&DVector<f64>) -> (DVector<f64>, DMatrix<f64>)>(F, usize);

    impl<F: Fn(&DVector<f64>) -> (DVector<f64>, DMatrix<f64>)> NormalEquations for SparseResiduals<F> {
        fn cost(&self, x: &DVector<f64>) -> Result<f64, Error> {
            Ok(0.5 * (self.0)(x).0.norm_squared())
        }
        fn linearise(&self, x: &DVector<f64>) -> Result<Linearisation, Error> {
            let (r, j) = (self.0)(x);
            let (n, size) = (j.ncols(), self.1);
            // Every residual its own group over all columns, row-major.
            let columns: Vec<usize> = (0..n).collect();
            let rows: Vec<Vec<f64>> = j
                .row_iter()
                .map(|row| row.iter().copied().collect())
                .collect();
            let groups: Vec<(&[usize], &[f64])> = rows
                .iter()
                .map(|row| (columns.as_slice(), row.as_slice()))
                .collect();
            Ok(Linearisation {
                cost: 0.5 * r.norm_squared(),
                residuals: r.len(),
                gradient: j.transpose() * &r,
                hessian: Curvature::Sparse(BlockSparse::normal_matrix(&groups, n / size, size)),
                evaluation_seconds: None,
            })
        }
    }

    #[test]
    fn sparse_steps_reach_the_same_minimum() {
        let residuals = |x: &DVector<f64>| {
            (
                DVector::from_vec(vec![
                    10.0 * (x[1] - x[0] * x[0]),
                    1.0 - x[0],
                    0.5 * (x[2] - 2.0),
                ]),
                DMatrix::from_row_slice(
                    3,
                    3,
                    &[-20.0 * x[0], 10.0, 0.0, -1.0, 0.0, 0.0, 0.0, 0.0, 0.5],
                ),
            )
        };
        let start = DVector::from_vec(vec![-1.2, 1.0, 0.0]);
        let dense = minimise(
            Residuals(residuals),
            start.clone(),
            LevenbergMarquardt::default(),
            200,
        )
        .unwrap();
        // Blocks of one parameter and one block of all three.
        for size in [1, 3] {
            let product = minimise(
                SparseResiduals(residuals, size),
                start.clone(),
                LevenbergMarquardt::default(),
                200,
            )
            .unwrap();
            assert!(product.termination.converged());
            assert!(
                (&product.x - &dense.x).amax() < 1e-7,
                "{size}: {}",
                product.x
            );
            assert!((product.x[2] - 2.0).abs() < 1e-9);
        }
    }

    /// `½ |x − target|²` whose normal equations say the curvature is ten times what it is,
    /// as a robust loss past its bend has it: every Gauss–Newton step goes a tenth of the
    /// way.
    struct TooCurved(DVector<f64>);

    impl NormalEquations for TooCurved {
        fn cost(&self, x: &DVector<f64>) -> Result<f64, Error> {
            Ok(0.5 * (x - &self.0).norm_squared())
        }
        fn linearise(&self, x: &DVector<f64>) -> Result<Linearisation, Error> {
            let n = x.len();
            Ok(Linearisation {
                cost: self.cost(x)?,
                residuals: n,
                gradient: x - &self.0,
                hessian: Curvature::Dense(DMatrix::identity(n, n) * 10.0),
                evaluation_seconds: None,
            })
        }
    }

    #[test]
    fn steps_that_gain_more_than_predicted_are_extended() {
        // A tenth of the way per iteration would leave 0.9³⁰ ≈ 4 % of the distance at the
        // cap of 30; doubled three times, each step goes 80 % of the way.
        let target = DVector::from_vec(vec![1.0, -2.0, 3.0]);
        let m = minimise(
            TooCurved(target.clone()),
            DVector::zeros(3),
            LevenbergMarquardt {
                extend_steps: true,
                ..LevenbergMarquardt::default()
            },
            30,
        )
        .unwrap();
        assert!(m.termination.converged() && m.iterations <= 20, "{m:?}");
        assert!((&m.x - &target).amax() < 1e-9, "{}", m.x);
        assert!(m.history.windows(2).all(|w| w[1] <= w[0]), "monotone");
        assert!(m.profile.cost_evaluations > 3 * m.profile.linearisations);
        // Not extended, it stops at the cap.
        let plain = minimise(
            TooCurved(target.clone()),
            DVector::zeros(3),
            LevenbergMarquardt::default(),
            30,
        )
        .unwrap();
        assert_eq!(plain.termination, Termination::IterationCap);
        assert!((&plain.x - &target).amax() > 1e-3, "{}", plain.x);
    }

    #[test]
    fn rosenbrock_converges_to_its_minimum() {
        let problem = Residuals(|x: &DVector<f64>| {
            (
                DVector::from_vec(vec![10.0 * (x[1] - x[0] * x[0]), 1.0 - x[0]]),
                DMatrix::from_row_slice(2, 2, &[-20.0 * x[0], 10.0, -1.0, 0.0]),
            )
        });
        let m = minimise(
            problem,
            DVector::from_vec(vec![-1.2, 1.0]),
            LevenbergMarquardt::default(),
            200,
        )
        .unwrap();
        assert!(
            (m.x[0] - 1.0).abs() < 1e-8 && (m.x[1] - 1.0).abs() < 1e-8,
            "{}",
            m.x
        );
        assert!(m.termination.converged(), "{:?}", m.termination);
        assert!(m.history.windows(2).all(|w| w[1] <= w[0]), "monotone");
    }

    #[test]
    fn unseen_directions_and_parameters_do_not_move() {
        // r = x0 + x1 − 2 sees only x0 + x1; x2 is in no residual at all.
        let problem = Residuals(|x: &DVector<f64>| {
            (
                DVector::from_vec(vec![x[0] + x[1] - 2.0]),
                DMatrix::from_row_slice(1, 3, &[1.0, 1.0, 0.0]),
            )
        });
        let m = minimise(
            problem,
            DVector::from_vec(vec![0.5, -0.5, 7.0]),
            LevenbergMarquardt::default(),
            100,
        )
        .unwrap();
        assert!((m.x[0] + m.x[1] - 2.0).abs() < 1e-9, "{}", m.x);
        assert!(
            (m.x[0] - m.x[1] - 1.0).abs() < 1e-12,
            "the gauge held: {}",
            m.x
        );
        assert_eq!(m.x[2], 7.0);
        assert!(m.x.iter().all(|v| v.is_finite()));
    }

    #[test]
    fn the_iteration_cap_is_reported() {
        let problem = Residuals(|x: &DVector<f64>| {
            (
                DVector::from_vec(vec![10.0 * (x[1] - x[0] * x[0]), 1.0 - x[0]]),
                DMatrix::from_row_slice(2, 2, &[-20.0 * x[0], 10.0, -1.0, 0.0]),
            )
        });
        let m = minimise(
            problem,
            DVector::from_vec(vec![-1.2, 1.0]),
            LevenbergMarquardt::default(),
            2,
        )
        .unwrap();
        assert_eq!(
            (m.iterations, m.termination),
            (2, Termination::IterationCap)
        );
        assert!(m.cost < 0.5 * (4.4f64 * 4.4 + 2.2 * 2.2));
    }

    #[test]
    fn an_interrupt_stops_with_the_best_so_far() {
        let problem = Residuals(|x: &DVector<f64>| {
            (
                DVector::from_vec(vec![10.0 * (x[1] - x[0] * x[0]), 1.0 - x[0]]),
                DMatrix::from_row_slice(2, 2, &[-20.0 * x[0], 10.0, -1.0, 0.0]),
            )
        });
        let flag = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
        let seen = std::sync::Arc::new(std::sync::Mutex::new(Vec::new()));
        let (f, s) = (flag.clone(), seen.clone());
        let solver = LevenbergMarquardt {
            interrupt: Some(flag),
            // Raise the flag after the third iteration.
            observer: Some(std::sync::Arc::new(move |iteration, cost| {
                s.lock().unwrap().push(cost);
                if iteration >= 3 {
                    f.store(true, std::sync::atomic::Ordering::SeqCst);
                }
            })),
            ..LevenbergMarquardt::default()
        };
        let m = minimise(problem, DVector::from_vec(vec![-1.2, 1.0]), solver, 200).unwrap();
        assert_eq!(m.termination, Termination::Interrupted);
        assert!(!m.termination.converged());
        assert!(m.iterations <= 4, "{}", m.iterations);
        assert!(m.cost < 12.1 && m.x.iter().all(|v| v.is_finite()));
        assert!(!seen.lock().unwrap().is_empty());
    }

    #[test]
    fn a_zero_residual_start_stops_at_once() {
        let problem = Residuals(|x: &DVector<f64>| {
            (
                DVector::from_vec(vec![x[0] - 3.0]),
                DMatrix::from_row_slice(1, 1, &[1.0]),
            )
        });
        let m = minimise(
            problem,
            DVector::from_vec(vec![3.0]),
            LevenbergMarquardt::default(),
            10,
        )
        .unwrap();
        assert_eq!(m.x[0], 3.0);
        assert_eq!(m.termination, Termination::GradientTolerance);
    }
}
