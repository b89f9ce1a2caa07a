//! The far field of the K nearest control points ([`FarField`]): what truncating the
//! weights to the K nearest leaves out at each sample, held through a stage so that its
//! residuals follow the exact model.

use glam::DVec3;
use rayon::prelude::*;

use super::GeometricProblem;
use super::layout::point_attributes;
use crate::fit::local::{LOCAL, index};
use crate::fit::observations::Sample;
use crate::fit::weights::WeightTable;
use crate::tcf::{AttributeGradients, Attributes, Scratch, Tcf};

/// What keeping only the K nearest control points leaves out at each sample: the
/// attributes interpolated with every point's weight (SPEC §3.2) less those of the K
/// nearest renormalised, and for stroke samples the same of their gradients, at one set
/// of parameters. Added to the truncated interpolation, it makes the residuals the exact
/// model's there; as the parameters move, only the K nearest move them, so a stage that
/// starts near its end (each stage starts where the last ended) ends near the exact
/// model's minimum instead of the truncated model's.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct FarField {
    /// Per direction sample: values and gradients (per mesh unit).
    pub directions: Vec<([f64; LOCAL], [DVec3; LOCAL])>,
    /// Per level sample.
    pub levels: Vec<([f64; LOCAL], [DVec3; LOCAL])>,
    /// Per pixel of the photometric residuals: values (a pixel's residual has no gradient).
    pub pixels: Vec<[f64; LOCAL]>,
}

/// A sample's share of the far field: attribute values and, for stroke samples, gradients.
pub(super) type Correction<'c> = Option<(&'c [f64; LOCAL], Option<&'c [DVec3; LOCAL]>)>;

/// The local attributes (offset, rotation in radians, scale, turbulence) of the TCF's
/// interpolated ones.
fn local_values(attributes: &Attributes) -> [f64; LOCAL] {
    let frame = attributes.frame();
    let mut out = [0.0; LOCAL];
    for i in 0..3 {
        out[index::OFFSET + i] = frame.offset[i];
        out[index::ROTATION + i] = frame.rotation[i];
        out[index::SCALE + i] = frame.scale[i];
    }
    out[index::TURBULENCE] = attributes.turbulence();
    out
}

/// The world gradients of the local attributes, from the TCF's.
fn local_gradients(gradients: &AttributeGradients) -> [DVec3; LOCAL] {
    let frame = gradients.frame();
    let mut out = [DVec3::ZERO; LOCAL];
    for i in 0..3 {
        out[index::OFFSET + i] = frame.offset.row(i);
        out[index::ROTATION + i] = frame.rotation.row(i);
        out[index::SCALE + i] = frame.scale.row(i);
    }
    out[index::TURBULENCE] = gradients.turbulence();
    out
}

impl GeometricProblem<'_> {
    /// This problem with the far field of its K nearest control points at its start
    /// ([`FarField`]), for the pixels too if they are attached (call it again after
    /// attaching them); unchanged when every point's weight is kept, when positions are
    /// fitted (the tables then move with them) or when several texture ids blend.
    pub fn with_far_field(mut self) -> Self {
        let points = self.base.control_points.len();
        if self.nearest == 0
            || self.nearest >= points
            || self.layout.moves_positions()
            || self.textures.ids().len() > 1
        {
            return self;
        }
        // The strokes' share is the same at the same start: kept from a first call made
        // before the pixels were attached.
        let kept = self.far_field.take();
        let tcf = Tcf::new(&self.base, self.params);
        let (attributes, _) = point_attributes(&self.base, &self.layout);
        let held = !self.settings.exact_phase_gradient;
        let strokes = |samples: &[Sample], table: &WeightTable| {
            samples
                .par_iter()
                .enumerate()
                .map_init(Scratch::default, |scratch, (i, sample)| {
                    let (exact, gradients) = tcf.attributes_with_gradient(sample.position, scratch);
                    let (exact, gradients) = (local_values(&exact), local_gradients(&gradients));
                    let (a, ga) = self.interpolate(&attributes, table.row(i), None);
                    let values = std::array::from_fn(|l| exact[l] - a[l]);
                    let slopes = std::array::from_fn(|l| {
                        if held {
                            DVec3::ZERO
                        } else {
                            gradients[l] - ga[l]
                        }
                    });
                    (values, slopes)
                })
                .collect()
        };
        let obs = self.observations;
        let pixels = self.photometric.as_ref().map_or(Vec::new(), |photometric| {
            photometric
                .samples
                .par_iter()
                .enumerate()
                .map_init(Scratch::default, |scratch, (i, sample)| {
                    let exact = local_values(&tcf.attributes(sample.position, scratch));
                    let (a, _) = self.interpolate(&attributes, photometric.weights.row(i), None);
                    std::array::from_fn(|l| exact[l] - a[l])
                })
                .collect()
        });
        let (directions, levels) = match kept {
            Some(far) => (far.directions, far.levels),
            None => (
                strokes(&obs.directions, &obs.direction_weights),
                strokes(&obs.levels, &obs.level_weights),
            ),
        };
        self.far_field = Some(FarField {
            directions,
            levels,
            pixels,
        });
        self
    }

    /// Direction sample `i`'s share of the far field.
    pub(super) fn direction_correction(&self, i: usize) -> Correction<'_> {
        let far = self.far_field.as_ref()?.directions.get(i)?;
        Some((&far.0, Some(&far.1)))
    }

    /// Level sample `i`'s share of the far field.
    pub(super) fn level_correction(&self, i: usize) -> Correction<'_> {
        let far = self.far_field.as_ref()?.levels.get(i)?;
        Some((&far.0, Some(&far.1)))
    }

    /// Pixel `i`'s share of the far field.
    pub(super) fn pixel_correction(&self, i: usize) -> Correction<'_> {
        Some((self.far_field.as_ref()?.pixels.get(i)?, None))
    }
}
