//! The estimator's stages. Each takes the [`FitState`] the stages before it left, runs on
//! the [`FitContext`] every stage shares, and returns the state after it, its summaries
//! appended to the state's log. [`crate::fit::fit`] runs them in this order and decides
//! between them:
//!
//! 1. [`start`]: vein normals from the strokes alone, and the half-turns between them;
//! 2. [`directions`]: rotations (and turbulence) from the strokes' directions, from two
//!    starts;
//! 3. [`periods`]: the scale along each normal from the strokes' spacing, and the
//!    normals' common sign;
//! 4. [`rolls`]: for turbulent sets, the roll about each normal and its sign;
//! 5. [`crests`]: every geometric field from directions and crest levels, coarse to
//!    fine over the turbulence octaves (2–5 repeat at each level);
//! 6. [`pixels`]: the geometry again, from the strokes and the photographs' pixels;
//! 7. [`observability`]: which parameters the observations determine, and how well;
//! 8. [`colours`]: the palette in closed form from the photographs.
//!
//! Each coarse stage's end is the next one's start: the strokes' directions, which do not
//! depend on the scale along the veins, come before their levels, which see it but have
//! minima at every whole period.

pub mod colours;
pub mod crests;
pub mod directions;
pub mod observability;
pub mod periods;
pub mod pixels;
pub mod rolls;
pub mod start;

use crate::error::Result;
use crate::project::FitField;
use crate::tcf::ControlSet;
use crate::tcf::control_set::Uncertainty;

use super::context::FitContext;
use super::summary::{StageLog, Unobservable};
use super::verdict::ColourExplained;

pub use colours::Colours;
pub use crests::Crests;
pub use directions::Directions;
pub use observability::Observability;
pub use periods::Periods;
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
