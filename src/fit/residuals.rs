//! The strokes' residuals at a control set, as the estimator measures them: per
//! photograph the spread of the angles between strokes and the model's veins (degrees) and
//! of the vertices' distances from their vein (pixels), and the strokes the set does not
//! explain. `summary.json` reports them at the fitted set; `tcf verify` at any set.

use crate::dataset::Dataset;
use crate::project::{FitField, Solver};
use crate::tcf::ControlSet;

use super::observations::{Observations, SamplingSettings, StrokeSamples};
use super::problem::{GeometricProblem, Layout, ResidualSettings, Textures};
use super::summary::{PhotoResiduals, Spread};
use super::weights::Weighting;

/// The residuals per photograph: for each, the spread of its samples' direction angles
/// (degrees) and level distances (pixels), and the strokes the set does not explain:
/// those whose median direction error and median level distance are both beyond where
/// the robust loss gives a residual a fifth of a good one's weight (two scales). Both,
/// because either alone misjudges good strokes: on turbulent marble a stroke drawn
/// through its vertices cannot follow the finest wiggles of the vein's direction, and a
/// stroke along the right vein direction may sit between veins when the scale is off.
pub fn photo_residuals(
    dataset: &Dataset,
    observations: &Observations,
    directions: &[Option<f64>],
    levels: &[Option<f64>],
    solver: &Solver,
) -> Vec<PhotoResiduals> {
    let limit = unexplained_limit_deg(solver.direction_scale);
    let level_limit = 2.0 * solver.level_scale_px;
    dataset
        .photos
        .iter()
        .enumerate()
        .map(|(index, photo)| {
            let strokes: Vec<&StrokeSamples> = observations
                .strokes
                .iter()
                .filter(|s| s.photo == index)
                .collect();
            let angles: Vec<f64> = strokes
                .iter()
                .flat_map(|s| s.directions.clone().filter_map(|i| directions[i]))
                .collect();
            let distances: Vec<f64> = strokes
                .iter()
                .flat_map(|s| s.levels.clone().filter_map(|i| levels[i]))
                .collect();
            let unexplained = strokes
                .iter()
                .filter(|s| {
                    let a: Vec<f64> = s.directions.clone().filter_map(|i| directions[i]).collect();
                    let d: Vec<f64> = s.levels.clone().filter_map(|i| levels[i]).collect();
                    Spread::of(&a).median.is_some_and(|m| m > limit)
                        && Spread::of(&d).median.is_none_or(|m| m > level_limit)
                })
                .flat_map(|s| s.annotated())
                .collect::<Vec<_>>();
            PhotoResiduals {
                name: photo.name.clone(),
                strokes: photo.strokes.len(),
                direction_deg: Spread::of(&angles),
                level_px: Spread::of(&distances),
                unexplained_strokes: unexplained,
            }
        })
        .collect()
}

/// The direction error (degrees) beyond which a stroke counts as unexplained: where the
/// Cauchy weight 1/(1 + s) of its doubled-angle residual |Δu| = 2 sin Δθ falls below a
/// fifth, two scales out.
pub fn unexplained_limit_deg(direction_scale: f64) -> f64 {
    direction_scale.clamp(0.0, 1.0).asin().to_degrees() * 2.0
}

/// A control set's stroke residuals on a dataset, measured as the fit measures them.
pub struct StrokeMeasures {
    /// The samples.
    pub observations: Observations,
    /// Per direction sample, the angle between stroke and model direction, degrees.
    pub directions: Vec<Option<f64>>,
    /// Per direction sample, the model's unit vein direction in the image.
    pub model_directions: Vec<Option<glam::DVec2>>,
    /// Per level sample, its distance from its stroke's vein, pixels.
    pub levels: Vec<Option<f64>>,
    /// Per photograph.
    pub photos: Vec<PhotoResiduals>,
}

/// Measures `set` against the dataset's strokes with the project's sampling and level
/// settings; `None` when the set has no vein texture (nothing to compare with).
pub fn measure_strokes(dataset: &Dataset, set: &ControlSet) -> Option<StrokeMeasures> {
    let project = &dataset.project;
    let solver = &project.solver;
    let textures = Textures::of_set(set);
    let crest = set.crest_level(&project.pattern)?;
    let weighting = Weighting::of_set(set, solver.nearest as usize);
    let observations =
        Observations::new(dataset, &weighting, &SamplingSettings::of_dataset(dataset));
    let points = set.control_points.len();
    let turbulent = set.control_points.iter().any(|p| p.turbulence > 0.0);
    let problem = GeometricProblem {
        observations: &observations,
        layout: Layout::for_textures(&[FitField::Rotation], points, textures.ids()),
        base: set.clone(),
        textures: textures.clone(),
        params: project.pattern,
        turbulence_on: turbulent && project.pattern.octaves > 0,
        settings: ResidualSettings::of_project(project, Some(solver.levels), crest),
        start: Layout::for_textures(&[FitField::Rotation], points, textures.ids()).pack(set),
        rotation_prior: Vec::new(),
        neighbours: Vec::new(),
        photometric: None,
        nearest: solver.nearest as usize,
        ties: Vec::new(),
        far_field: None,
        normal_plan: Default::default(),
        block_pool: Default::default(),
    }
    .with_far_field();
    let x = problem.start.clone();
    let model_directions = problem.model_directions(&x);
    let directions = problem.direction_angles(&model_directions);
    let levels = problem.level_distances(&x);
    let photos = photo_residuals(dataset, &observations, &directions, &levels, solver);
    Some(StrokeMeasures {
        directions,
        model_directions,
        levels,
        photos,
        observations,
    })
}
