//! **Start**: vein normals that need no guess, for the textures whose veins are planes
//! (sine, marble, stripes; [`crate::fit::init`]), and the half-turns between them.
//!
//! Fits nothing by least squares: it sets each control point's rotation from candidate
//! vein normals, the least eigenvectors of the scatter of the strokes' tangents nearest
//! the point (and, on a flat face, one tilted off the surface), then searches each point
//! in turn over its candidates, its normal's sign and whole half-turns, pricing each
//! choice on the direction and free-level residuals of the strokes around the point
//! (two sweeps). Angles are interpolated as numbers (the paper's Fig. 7), so a neighbour
//! off by half a turn twists the veins between them, which no local step undoes.
//!
//! A second start takes each point's robust axis instead (the axis whose vein directions
//! best explain, under the fit's own loss, the strokes the point dominates), searched over
//! the scatter's candidates and a lattice of axes too; the directions stage fits from both.
//!
//! It comes first because every later stage is local: the directions stage needs normals
//! within its basin, and the levels need the directions.

use std::time::Instant;

use glam::DVec3;
use nalgebra::DVector;

use crate::error::Result;
use crate::project::{FitField, Levels};
use crate::tcf::ControlSet;

use super::{FitState, Stage};
use crate::fit::context::FitContext;
use crate::fit::init;
use crate::fit::lm::NormalEquations;
use crate::fit::problem::GeometricProblem;
use crate::fit::summary::StageSummary;

/// Half-turns each control point may be off by after the global start: `rz + kπ` with
/// `ry → (−1)^k ry` keeps the vein normal's axis and flips its sign for odd k.
const TURNS: [i32; 9] = [0, 1, -1, 2, -2, 3, -3, 4, -4];

/// Axes of the second start's lattice: 32 over the hemisphere, every axis within 23° of
/// one (64, within 16°, took the drum's start from 0.2 s to 0.33 s for the same minima).
const LATTICE_AXES: usize = 32;

/// Weight a stroke needs on a control point (at one of its samples) for the point's
/// searches to count its residuals.
const AROUND_WEIGHT: f64 = 0.01;

/// Direction samples a control point's strokes need for its searches.
const MIN_SEARCH_SAMPLES: usize = 3;

/// The global start and its half-turn search.
pub struct Start;

/// The second start: every point at its robust axis where it has one, with the candidate
/// axes its search tried.
pub struct SecondStart {
    /// The set.
    pub set: ControlSet,
    /// Per control point, the axes its search tries: its robust axis, the scatter's
    /// candidates and the lattice.
    pub candidates: Vec<Vec<DVec3>>,
}

impl Stage for Start {
    fn run(&self, fit: &FitContext<'_>, mut state: FitState) -> Result<FitState> {
        let clock = Instant::now();
        let solver = fit.solver();
        let searched = fit.has(FitField::Rotation) && solver.global_start;
        let mut candidates = vec![Vec::new(); fit.points()];
        if fit.planar && searched {
            let robust = init::robust_normals(
                &state.set,
                &fit.observations,
                &fit.leader,
                solver.loss,
                solver.direction_scale,
            );
            candidates = init::initialise_normals(&mut state.set, &fit.observations, &fit.leader);
            state.seen = candidates.iter().map(|c| !c.is_empty()).collect();
            state.second_start = Some(second_start(
                fit,
                &state.set,
                &robust,
                &candidates,
                &mut state.seen,
            ));
        }
        if searched {
            let problem = fit.search_problem(
                &[FitField::Rotation],
                &state.set,
                Some(Levels::Free),
                fit.schedule[0],
            );
            let around = fit.observations.strokes_around(AROUND_WEIGHT);
            state.set = problem.set_at(&resolve_turns(
                &problem,
                &around,
                &mut state.seen,
                &candidates,
            ));
            if let Some(second) = &mut state.second_start {
                let problem = fit.search_problem(
                    &[FitField::Rotation],
                    &second.set,
                    Some(Levels::Free),
                    fit.schedule[0],
                );
                second.set = problem.set_at(&resolve_turns(
                    &problem,
                    &around,
                    &mut state.seen,
                    &second.candidates,
                ));
            }
        }
        state.log.push(StageSummary::without_iterations(
            "start",
            0,
            fit.observations.directions.len(),
            clock.elapsed().as_secs_f64(),
        ));
        Ok(state)
    }
}

/// The second start from `set` (the scatter's start): each point's robust axis where it
/// has one (marking the point seen), searched over that axis, the scatter's `candidates`
/// and a lattice of [`LATTICE_AXES`] axes.
fn second_start(
    fit: &FitContext<'_>,
    set: &ControlSet,
    robust: &[Option<DVec3>],
    candidates: &[Vec<DVec3>],
    seen: &mut [bool],
) -> SecondStart {
    let lattice = init::hemisphere_axes(LATTICE_AXES);
    let mut second = set.clone();
    let mut tried = Vec::with_capacity(second.control_points.len());
    for (j, point) in second.control_points.iter_mut().enumerate() {
        let robust_axis = robust[fit.leader[j]];
        if let Some(axis) = robust_axis {
            let (ry, rz) = init::normal_angles(axis);
            point.rotation[1] = ry.to_degrees();
            point.rotation[2] = rz.to_degrees();
            seen[j] = true;
        }
        let mut c: Vec<DVec3> = robust_axis
            .into_iter()
            .chain(candidates[j].iter().copied())
            .collect();
        if seen[j] {
            c.extend(&lattice);
        }
        tried.push(c);
    }
    SecondStart {
        set: second,
        candidates: tried,
    }
}

/// The global start knows each vein normal only roughly, and up to its sign and whole
/// turns, and angles are interpolated as numbers (the paper's Fig. 7), so a neighbour off
/// by half a turn twists the veins between them. For each control point in turn (two
/// sweeps), on the cost of the direction and level residuals of the strokes around it
/// (the same change of cost as the whole problem's, at the price of those strokes): first
/// the best of the start's `candidates` (each at the winding nearest the point's), then
/// the best of its [`TURNS`]. `around` holds each point's strokes
/// ([`crate::fit::observations::Observations::strokes_around`] at [`AROUND_WEIGHT`]). A point whose strokes have
/// samples is marked in `seen`.
fn resolve_turns(
    problem: &GeometricProblem,
    around: &[Vec<usize>],
    seen: &mut [bool],
    candidates: &[Vec<DVec3>],
) -> DVector<f64> {
    let mut x = problem.start.clone();
    let per_point = problem.layout.per_point();
    for _sweep in 0..2 {
        for (j, strokes) in around.iter().enumerate() {
            let observations = problem.observations.subset(strokes);
            if observations.directions.len() < MIN_SEARCH_SAMPLES {
                continue;
            }
            seen[j] = true;
            let local = problem.around(&observations, j);
            let cost = |x: &DVector<f64>| NormalEquations::cost(&local, x).unwrap_or(f64::INFINITY);
            let (ry, rz) = (j * per_point + 1, j * per_point + 2);
            let mut best = cost(&x);
            // Only a clear improvement moves a point (the current choice first).
            let mut try_angles = |x: &mut DVector<f64>, angles: (f64, f64)| {
                let mut candidate = x.clone();
                (candidate[ry], candidate[rz]) = angles;
                let c = cost(&candidate);
                if c < best - TURN_GAIN * best.abs() {
                    best = c;
                    *x = candidate;
                }
            };
            for &axis in candidates.get(j).into_iter().flatten().skip(1) {
                let (a, b) = init::normal_angles(axis);
                let turns = ((x[rz] - b) / std::f64::consts::TAU).round();
                try_angles(&mut x, (a, b + turns * std::f64::consts::TAU));
            }
            let (a, b) = (x[ry], x[rz]);
            for k in TURNS.into_iter().filter(|&k| k != 0) {
                let flipped = if k % 2 == 0 { a } else { -a };
                try_angles(&mut x, (flipped, b + f64::from(k) * std::f64::consts::PI));
            }
        }
    }
    x
}

/// Share of the cost a further half-turn, roll or flip must save to be taken.
pub(super) const TURN_GAIN: f64 = 1e-6;
