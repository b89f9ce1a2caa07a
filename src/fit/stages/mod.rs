//! The estimator's stages. Each takes the [`FitState`] the stages before it left, runs on
//! the [`FitContext`] every stage shares, and returns the state after it, its summaries
//! appended to the state's log. [`crate::fit::fit`] runs them in this order and decides
//! between them:
//!
//! 0. [`field`]: rotations and scales from the photographs' own field of vein directions
//!    and spacings, a further start;
//! 1. [`start`]: vein normals from the strokes alone, and the half-turns between them;
//! 2. [`directions`]: rotations (and turbulence) from the strokes' directions, from up to
//!    three starts;
//! 3. [`periods`]: the scale along each normal from the strokes' spacing (a longer
//!    period the strokes allow tried on the pixels), and the normals' common sign;
//! 4. [`rolls`]: for turbulent sets, the roll about each normal and its sign;
//! 5. [`crests`]: every geometric field from directions and crest levels, coarse to
//!    fine over the turbulence octaves (2–5 repeat at each level);
//! 6. [`phases`]: where no stroke sees a point, its phase from the pixels;
//!    [`pixels`]: the geometry again, from the strokes and the photographs' pixels;
//! 7. [`observability`]: which parameters the observations determine, and how well;
//! 8. [`colours`]: the palette in closed form from the photographs.
//!
//! Each coarse stage's end is the next one's start: the strokes' directions, which do not
//! depend on the scale along the veins, come before their levels, which see it but have
//! minima at every whole period.

pub mod colours;
pub mod crests;
pub mod directions;
pub mod field;
pub mod observability;
pub mod periods;
pub mod phases;
pub mod pixels;
pub mod rolls;
pub mod start;

use crate::error::Result;
use crate::project::FitField;
use crate::tcf::ControlSet;
use crate::tcf::control_set::Uncertainty;

use super::context::FitContext;
use super::summary::{StageLog, StageSummary, Unobservable};
use super::verdict::ColourExplained;

pub use colours::Colours;
pub use crests::Crests;
pub use directions::Directions;
pub use field::PhotographField;
pub use observability::Observability;
pub use periods::Periods;
pub use phases::UnseenPhases;
pub use pixels::{PixelRounds, PixelSamples};
pub use rolls::RollsAndSigns;
pub use start::{SecondStart, Start};

/// One step of the estimator.
pub trait Stage {
    /// Runs on `state`, returning the state after it with the stage's summaries (none,
    /// one, or one per run or round) appended to its log.
    fn run(&self, fit: &FitContext<'_>, state: FitState) -> Result<FitState>;
}

/// What a fit carries from stage to stage.
pub struct FitState {
    /// The control set as fitted so far.
    pub set: ControlSet,
    /// The geometric fields the last geometric stage held free: the layout of the
    /// problem that settles the geometry (empty before the first).
    pub free: Vec<FitField>,
    /// Which control points the strokes see; the others keep their start through every
    /// search.
    pub seen: Vec<bool>,
    /// The start's second guess, until the directions stage has tried it.
    pub second_start: Option<SecondStart>,
    /// The set fitted to the photographs' field, where it was measured: a further start.
    pub field_start: Option<ControlSet>,
    /// Samples of the photographs' field (0: not measured).
    pub field_samples: usize,
    /// Whether the photographs' field gave the scales across the veins.
    pub field_scaled: bool,
    /// The directions stage's ends, from every start (the kept one marked).
    pub direction_ends: Vec<DirectionEnd>,
    /// The crests of the first level from the kept start, where the periods stage ran
    /// them to price the starts: the set at their end and their summary.
    pub crests: Option<(ControlSet, StageSummary)>,
    /// The pixels the pixel stage compared, with its last palette, once it ran.
    pub pixels: Option<PixelSamples>,
    /// What the observations determine, once the observability and colour stages ran.
    pub uncertainty: Uncertainties,
    /// RMS of the colour residuals, linear units, once the colour stage ran.
    pub colour_rms: Option<f64>,
    /// The photographs' pixels against the fitted texture, once the colour stage ran.
    pub colour_explained: Option<ColourExplained>,
    /// Colour samples used by the colours' fit, or by the pixel stage when the colours
    /// are not fitted (0: neither ran).
    pub colour_samples: usize,
    /// The stages run so far.
    pub log: StageLog,
}

impl FitState {
    /// The state before any stage: `set` as given, every point seen.
    pub fn new(set: ControlSet) -> Self {
        let points = set.control_points.len();
        Self {
            set,
            free: Vec::new(),
            seen: vec![true; points],
            second_start: None,
            field_start: None,
            field_samples: 0,
            field_scaled: false,
            direction_ends: Vec::new(),
            crests: None,
            pixels: None,
            uncertainty: Uncertainties {
                per_point: vec![Uncertainty::default(); points],
                unobservable: Vec::new(),
                method: "covariance",
            },
            colour_rms: None,
            colour_explained: None,
            colour_samples: 0,
            log: StageLog::default(),
        }
    }
}

/// Where the directions stage ended from one of its starts.
#[derive(Debug, Clone)]
pub struct DirectionEnd {
    /// Its summary's index in the stage log.
    pub log_index: usize,
    /// The set at its end.
    pub set: ControlSet,
    /// Whether its scales are the photographs' field's.
    pub field_scales: bool,
    /// Whether the directions' cost kept it.
    pub kept: bool,
}

/// The fitted parameters' standard deviations and the parameters nothing determines.
#[derive(Debug, Clone)]
pub struct Uncertainties {
    /// Per control point, in file units (`null` where unobservable or not fitted).
    pub per_point: Vec<Uncertainty>,
    /// The parameters the observations do not determine.
    pub unobservable: Vec<Unobservable>,
    /// How the geometric ones were found: `"covariance"` or `"diagonal"`.
    pub method: &'static str,
}
