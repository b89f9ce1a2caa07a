//! What every stage of one fit shares and none changes: the dataset and its settings, the
//! strokes' observations, the texture ids and their crest level, the coincident and the
//! neighbouring control points, the turbulence schedule, and how the caller follows and
//! stops the fit. The stages build their least-squares problems from it
//! ([`FitContext::problem`]) and run them through it ([`FitContext::solve`]), so that a
//! setting of `project.json` reaches every stage in one place.

use std::sync::OnceLock;
use std::time::Instant;

use nalgebra::DVector;

use crate::dataset::Dataset;
use crate::error::{Error, InputError, Result};
use crate::project::{FitField, Levels, Project, Solver};
use crate::tcf::ControlSet;
use crate::texture::{PatternParams, TextureKind};

use super::FitControl;
use super::colours::{ColourSample, colour_samples, colour_stride};
use super::lm::{self, LevenbergMarquardt, minimise};
use super::observations::{Observations, SamplingSettings};
use super::placement::place_control_points;
use super::problem::{self, GeometricProblem, Layout, ResidualSettings, Textures};
use super::residuals::photo_residuals;
use super::summary::{PhotoResiduals, StageSummary};
use super::weights::Weighting;

/// Neighbours per control point for the smoothness prior.
const SMOOTHNESS_NEIGHBOURS: usize = 4;

/// The fixed facts of one fit.
pub struct FitContext<'d> {
    /// The dataset.
    pub dataset: &'d Dataset,
    /// How the caller follows and stops the fit.
    pub control: &'d FitControl,
    /// The strokes' samples, with the weights of the starting positions (a stage that fits
    /// positions rebuilds its weight tables from them).
    pub observations: Observations,
    /// Seconds spent taking the strokes' samples and their weights (placing the control
    /// points included, where the dataset has none).
    pub observations_seconds: f64,
    /// The set's texture ids, blended where several weigh (SPEC §3.4).
    pub textures: Textures,
    /// The crest level of the strokes, `φ ≡ crest (mod 1)` (one for every vein id).
    pub crest: f64,
    /// Whether every id's veins are planes (the level sets of x′ up to turbulence), as
    /// the global start of [`super::init`] assumes.
    pub planar: bool,
    /// For every control point, the first point at exactly its position (itself if none).
    pub leader: Vec<usize>,
    /// Pairs `(leader, point)` of coincident control points, whose parameters are tied.
    pub ties: Vec<(usize, usize)>,
    /// Pairs of neighbouring control points, for the smoothness prior.
    pub neighbours: Vec<(usize, usize)>,
    /// Whether turbulence is evaluated: fitted, or non-zero at some point of the start.
    pub turbulence_on: bool,
    /// Turbulence octaves per level of the coarse-to-fine schedule, ending at the
    /// project's own.
    pub schedule: Vec<u32>,
    /// Pixel stride of the colour samples.
    pub colour_stride: u32,
    /// The photographs' colour samples at that stride, read when a stage first asks
    /// ([`FitContext::colour_samples`]).
    colour_samples: OnceLock<Vec<ColourSample>>,
}

/// One level of the turbulence schedule.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Octave {
    /// Its index in [`FitContext::schedule`].
    pub level: usize,
    /// Turbulence octaves evaluated at this level.
    pub octaves: u32,
    /// Levels in the schedule.
    pub levels: usize,
}

impl Octave {
    /// Whether this is the finest level.
    pub fn is_last(&self) -> bool {
        self.level + 1 == self.levels
    }

    /// What the stage names carry of the level: `" (N octaves)"` where there are several.
    pub fn suffix(&self) -> String {
        if self.levels > 1 {
            format!(" ({} octaves)", self.octaves)
        } else {
            String::new()
        }
    }

    /// The fields of `fields` a stage at this level fits: turbulence once there are
    /// octaves; positions at the finest level alone, from the best geometry there is
    /// (they move only the weights' transitions).
    pub fn usable(&self, fields: &[FitField]) -> Vec<FitField> {
        fields
            .iter()
            .copied()
            .filter(|f| *f != FitField::Turbulence || self.octaves > 0)
            .filter(|f| *f != FitField::Position || self.is_last())
            .collect()
    }
}

impl<'d> FitContext<'d> {
    /// Checks what the dataset asks of the estimator and gathers the facts every stage
    /// shares; returns them with the starting set (`controls.json`, or points placed over
    /// the annotated surface).
    pub fn prepare(dataset: &'d Dataset, control: &'d FitControl) -> Result<(Self, ControlSet)> {
        let project = &dataset.project;
        let solver = &project.solver;
        let clock = std::time::Instant::now();
        let sampling = SamplingSettings::of_dataset(dataset);
        let set = match &dataset.start {
            Some(s) => s.clone(),
            None => {
                // Points over the annotated surface, from samples with a throw-away kernel;
                // with no stroke at all, over the mesh (the photographs alone then speak).
                let probe = Weighting::new(&[glam::DVec3::ZERO], 2.0, 1.0, 0);
                let o = Observations::new(dataset, &probe, &sampling);
                let mut positions: Vec<glam::DVec3> = o.levels.iter().map(|s| s.position).collect();
                if dataset.strokes() == 0 {
                    positions.clone_from(&dataset.mesh.positions);
                }
                if positions.is_empty() {
                    return Err(InputError::new(
                        dataset.dir.join("annotations"),
                        "strokes",
                        format!(
                            "expected vein strokes on the object to place control points over \
                             (or controls.json with their positions), found {} strokes none \
                             of whose vertices is kept: of their samples {} miss the mesh \
                             (pose or mesh wrong?), {} lie outside the mask, {} see the \
                             surface more obliquely than solver.max_view_angle_deg",
                            dataset.strokes(),
                            o.dropped.missed_mesh,
                            o.dropped.outside_mask,
                            o.dropped.grazing
                        ),
                    )
                    .into());
                }
                place_control_points(&positions, solver.control_points as usize)
            }
        };
        let textures = Textures::of_set(&set);
        let crest = check_textures(dataset, textures.ids())?;
        let observations = Observations::new(
            dataset,
            &Weighting::of_set(&set, solver.nearest as usize),
            &sampling,
        );
        let observations_seconds = clock.elapsed().as_secs_f64();
        let planar = textures.ids().iter().all(|k| {
            matches!(
                k,
                TextureKind::Sine
                    | TextureKind::Marble
                    | TextureKind::Stripes
                    | TextureKind::Checker
            )
        });
        let leader = coincident_leaders(&set);
        let ties = leader
            .iter()
            .enumerate()
            .filter(|(j, l)| *j != **l)
            .map(|(j, l)| (*l, j))
            .collect();
        let turbulence_on = project.fit.contains(&FitField::Turbulence)
            || set.control_points.iter().any(|p| p.turbulence > 0.0);
        let positions: Vec<[f64; 3]> = set.control_points.iter().map(|p| p.position).collect();
        // Coarse to fine in turbulence: the finest octaves change with the slightest turn
        // of a control point, so a far start sees only noise in them. Fit the plain veins
        // first (no octaves), then add octaves.
        let full = project.pattern.octaves;
        let schedule = if turbulence_on && full > 0 {
            let mut s = vec![0, 1.min(full), 2.min(full), full];
            s.dedup();
            s
        } else {
            vec![full]
        };
        let context = Self {
            dataset,
            control,
            observations,
            observations_seconds,
            textures,
            crest,
            planar,
            leader,
            ties,
            neighbours: neighbour_pairs(&positions),
            turbulence_on,
            schedule,
            colour_stride: colour_stride(dataset),
            colour_samples: OnceLock::new(),
        };
        Ok((context, set))
    }

    /// The same facts with other observations (the photographs' field in place of the
    /// strokes, say).
    pub fn with_observations(&self, observations: Observations) -> Self {
        Self {
            dataset: self.dataset,
            control: self.control,
            observations,
            observations_seconds: self.observations_seconds,
            textures: self.textures.clone(),
            crest: self.crest,
            planar: self.planar,
            leader: self.leader.clone(),
            ties: self.ties.clone(),
            neighbours: self.neighbours.clone(),
            turbulence_on: self.turbulence_on,
            schedule: self.schedule.clone(),
            colour_stride: self.colour_stride,
            colour_samples: OnceLock::new(),
        }
    }

    /// The photographs' colour samples every [`FitContext::colour_stride`] pixels on the
    /// object: every photograph is decoded and every sample's ray cast once per fit, by
    /// the first stage that asks, the roll search, the phases, the pixels and the colours
    /// sharing them.
    pub fn colour_samples(&self) -> Result<&[ColourSample]> {
        if let Some(samples) = self.colour_samples.get() {
            return Ok(samples);
        }
        let samples = colour_samples(self.dataset, self.colour_stride)?;
        Ok(self.colour_samples.get_or_init(|| samples))
    }

    /// The project's settings.
    pub fn project(&self) -> &'d Project {
        &self.dataset.project
    }

    /// The solver's settings.
    pub fn solver(&self) -> &'d Solver {
        &self.dataset.project.solver
    }

    /// Whether `project.json` → `fit` lists `field`.
    pub fn has(&self, field: FitField) -> bool {
        self.project().fit.contains(&field)
    }

    /// Control points in the set.
    pub fn points(&self) -> usize {
        self.leader.len()
    }

    /// Level `level` of the turbulence schedule.
    pub fn octave(&self, level: usize) -> Octave {
        Octave {
            level,
            octaves: self.schedule[level],
            levels: self.schedule.len(),
        }
    }

    /// The project's own octaves: the finest level.
    pub fn full_octaves(&self) -> u32 {
        self.project().pattern.octaves
    }

    /// The geometric fields `fit` lists, in the layout's order.
    pub fn geometric_fields(&self) -> Vec<FitField> {
        problem::GEOMETRIC_FIELDS
            .into_iter()
            .filter(|f| self.has(*f))
            .collect()
    }

    /// What the veins' directions see of the fields `fit` lists: rotation and turbulence.
    pub fn direction_fields(&self) -> Vec<FitField> {
        [FitField::Rotation, FitField::Turbulence]
            .into_iter()
            .filter(|f| self.has(*f))
            .collect()
    }

    /// The project's pattern settings with `octaves` turbulence octaves.
    pub fn pattern(&self, octaves: u32) -> PatternParams {
        PatternParams {
            octaves,
            ..self.project().pattern
        }
    }

    /// The weights of a set's control points as they are now (they move if positions are
    /// fitted).
    pub fn weighting(&self, set: &ControlSet) -> Weighting {
        Weighting::of_set(set, self.solver().nearest as usize)
    }

    /// The problem of `fields` at `base` with level model `levels` and `octaves`, without
    /// the far field of the K nearest: the half-turn searches price each point on its own
    /// strokes ([`GeometricProblem::around`]), which drop it.
    pub fn search_problem(
        &self,
        fields: &[FitField],
        base: &ControlSet,
        levels: Option<Levels>,
        octaves: u32,
    ) -> GeometricProblem<'_> {
        let layout = Layout::for_textures(fields, self.points(), self.textures.ids());
        let start = layout.pack(base);
        GeometricProblem {
            observations: &self.observations,
            layout,
            base: base.clone(),
            textures: self.textures.clone(),
            params: self.pattern(octaves),
            turbulence_on: self.turbulence_on && octaves > 0,
            settings: ResidualSettings::of_project(self.project(), levels, self.crest),
            start,
            rotation_prior: Vec::new(),
            neighbours: self.neighbours.clone(),
            photometric: None,
            nearest: self.solver().nearest as usize,
            ties: self.ties.clone(),
            far_field: None,
            normal_plan: Default::default(),
            block_pool: Default::default(),
        }
    }

    /// The problem of a stage: [`Self::search_problem`] with the far field of the K
    /// nearest, so that its residuals are the exact model's at `base`.
    pub fn problem(
        &self,
        fields: &[FitField],
        base: &ControlSet,
        levels: Option<Levels>,
        octaves: u32,
    ) -> GeometricProblem<'_> {
        self.search_problem(fields, base, levels, octaves)
            .with_far_field()
    }

    /// Runs Levenberg–Marquardt on `problem` from its start under the solver's tolerances
    /// and iteration cap, telling the caller's observer of every iteration; returns the
    /// solution and the stage's summary named `name`. A problem with no parameters or no
    /// residuals returns its start.
    pub fn solve(
        &self,
        name: &str,
        problem: &GeometricProblem,
    ) -> Result<(DVector<f64>, StageSummary)> {
        self.solve_within(name, problem, self.solver().tolerance)
    }

    /// [`FitContext::solve`], ending where an iteration lowers the cost by less than the
    /// share `cost_tolerance` (the solver's `tolerance` if that is larger).
    pub fn solve_within(
        &self,
        name: &str,
        problem: &GeometricProblem,
        cost_tolerance: f64,
    ) -> Result<(DVector<f64>, StageSummary)> {
        let clock = Instant::now();
        let settings = self.solver();
        let start = problem.start.clone();
        let residuals = problem.residual_count(&start);
        if problem.layout.is_empty() || residuals == 0 {
            let seconds = clock.elapsed().as_secs_f64();
            let summary =
                StageSummary::without_iterations(name, problem.layout.len(), residuals, seconds);
            return Ok((start, summary));
        }
        let observer: Option<lm::IterationObserver> = self.control.observer.clone().map(|o| {
            let name = name.to_string();
            std::sync::Arc::new(move |iteration: u64, cost: f64| o(&name, iteration, cost))
                as lm::IterationObserver
        });
        let mut solver = LevenbergMarquardt::controlled(self.control.interrupt.clone(), observer);
        solver.cost_tolerance = cost_tolerance.max(settings.tolerance);
        solver.gradient_tolerance = settings.tolerance;
        solver.step_tolerance = settings.tolerance;
        // A pixel's colour follows the texture's sine, and past the loss's bend the
        // Gauss–Newton curvature overstates the cost's: at 300 control points the pixel
        // stage's steps gained 1.9 times their prediction for tens of iterations on end.
        // The strokes' stages are not extended: on a winding drum it sent one seed in
        // five into another basin.
        solver.extend_steps = problem.photometric.is_some();
        let m = minimise(problem, start, solver, settings.max_iterations)
            .map_err(|e| Error::Failed(format!("the {name} stage failed: {e}")))?;
        let summary = StageSummary {
            name: name.into(),
            parameters: problem.layout.len(),
            residuals,
            iterations: m.iterations,
            start_cost: m.history.first().copied().unwrap_or(m.cost),
            end_cost: m.cost,
            termination: Some(m.termination),
            cost_history: m.history.clone(),
            seconds: clock.elapsed().as_secs_f64(),
            profile: Some(m.profile),
        };
        Ok((m.x, summary))
    }

    /// The strokes' residuals per photograph at `set`, measured on the geometry of `free`
    /// at the finest level, and every level sample's distance from its vein (pixels).
    pub fn stroke_residuals(
        &self,
        free: &[FitField],
        set: &ControlSet,
    ) -> (Vec<PhotoResiduals>, Vec<Option<f64>>) {
        let solver = self.solver();
        let problem = self.problem(free, set, Some(solver.levels), self.full_octaves());
        let (directions, levels) = problem.measures(&problem.start);
        let photos = photo_residuals(
            self.dataset,
            &self.observations,
            &directions,
            &levels,
            solver,
        );
        (photos, levels)
    }
}

/// Checks that the set's texture ids can be fitted as `project.json` asks and returns
/// their crest level: a vein id is needed; for crest levels every vein id's crest must be
/// the same level of the phase; positions need a single id.
fn check_textures(dataset: &Dataset, ids: &[TextureKind]) -> Result<f64> {
    let project = &dataset.project;
    let controls_file = dataset.dir.join("controls.json");
    let crests: Vec<f64> = ids
        .iter()
        .filter_map(|k| k.crest_level(&project.pattern))
        .collect();
    let Some(&crest) = crests.first() else {
        return Err(InputError::new(
            &controls_file,
            "control_points[].texture",
            "expected a vein texture (sine, marble, wood, stripes): checker has no veins to fit",
        )
        .into());
    };
    if project.solver.levels == Levels::Crest && crests.iter().any(|c| (c - crest).abs() > 1e-12) {
        return Err(InputError::new(
            &controls_file,
            "control_points[].texture",
            format!(
                "expected texture ids whose vein crests are one level of the phase for \
                 solver.levels \"crest\" ({} differ); set solver.levels to \"free\"",
                ids.iter()
                    .map(|k| format!("{k:?}").to_lowercase())
                    .collect::<Vec<_>>()
                    .join(", ")
            ),
        )
        .into());
    }
    if ids.len() > 1 && project.fit.contains(&FitField::Position) {
        return Err(InputError::new(
            dataset.dir.join("project.json"),
            "fit",
            "expected no \"position\" for a set of several texture ids (the ids' summed \
             weights would move with the positions); fit the rest, or give every point one id",
        )
        .into());
    }
    Ok(crest)
}

/// For every control point, the first point at exactly its position (itself if none).
fn coincident_leaders(set: &ControlSet) -> Vec<usize> {
    let position = |j: usize| set.control_points[j].position;
    let mut order: Vec<usize> = (0..set.control_points.len()).collect();
    order.sort_by(|&a, &b| {
        let (pa, pb) = (position(a), position(b));
        (0..3)
            .map(|c| pa[c].total_cmp(&pb[c]))
            .find(|o| o.is_ne())
            .unwrap_or(a.cmp(&b))
    });
    let mut leader: Vec<usize> = (0..order.len()).collect();
    for pair in order.windows(2) {
        if position(pair[0]) == position(pair[1]) {
            leader[pair[1]] = leader[pair[0]];
        }
    }
    leader
}

/// Each control point with its [`SMOOTHNESS_NEIGHBOURS`] nearest others (k-d tree), as
/// pairs `(a, b)`, `a < b`, each once.
fn neighbour_pairs(positions: &[[f64; 3]]) -> Vec<(usize, usize)> {
    let Ok(tree) = kiddo::ImmutableKdTree::<f64, 3>::new_from_slice(positions) else {
        return Vec::new();
    };
    let wanted = (SMOOTHNESS_NEIGHBOURS + 1).min(positions.len());
    let Some(wanted) = std::num::NonZero::new(wanted) else {
        return Vec::new();
    };
    let mut pairs: Vec<(usize, usize)> = positions
        .iter()
        .enumerate()
        .flat_map(|(a, p)| {
            tree.query(p)
                .nearest_n::<kiddo::SquaredEuclidean<f64>>(wanted)
                .execute()
                .into_iter()
                .map(move |r| r.item as usize)
                .filter(move |&b| b != a)
                .map(move |b| (a.min(b), a.max(b)))
                .collect::<Vec<_>>()
        })
        .collect();
    pairs.sort_unstable();
    pairs.dedup();
    pairs
}
