//! The geometric least-squares problem: the control points' rotations, scales, offsets and
//! turbulence fitted to the direction and level samples of the strokes.
//!
//! **Parameters**, per control point in this order, for each field being fitted: rotation
//! (3 angles, radians), scale as ln s (3, so it stays positive), offset (3, mesh units),
//! turbulence τ (1, clipped at 0), position (3, mesh units, world frame).
//!
//! **Positions** move the weights: with `u_i = ln f_i` (a function of `P − c_i`),
//! `b_i = A_i − A` per attribute and `e_i = ∇u_i − Σ_m w_m ∇u_m` (so `∇w_i = w_i e_i`),
//! `∂A/∂c_i = −w_i b_i ∇u_i` and `∂∇A/∂c_i = −w_i (e_i b_i − ∇A) ∇u_iᵀ − w_i b_i H_i`, H_i the
//! Hessian of u_i. While they are fitted, the weight tables are rebuilt from the set's
//! positions at every evaluation.
//!
//! **Direction residuals** (two per sample): the model's vein direction in the image is
//! `m = J (n × ∇φ)`, J the camera's ∂pixel/∂world; strokes are undirected, so the residual
//! is the difference of the doubled-angle unit vectors `(cos 2θ, sin 2θ)` of m and of the
//! stroke. **Level residuals** (one per stroke vertex): `(φ_k − c_s) / |∇φ_k|_image`, the
//! distance in pixels of vertex k from the stroke's level set, with `c_s` the stroke's
//! level profiled out ([`Levels::Free`]) or the crest nearest its mean ([`Levels::Crest`]).
//! The Jacobian is exact, the image gradient in the denominator and the profiled level
//! included (robust weights are held, as usual).
//!
//! Two priors, each with its weight: closeness of every parameter to its start, and
//! smoothness, each parameter of a control point against the same of its neighbours.
//!
//! Every residual block r is robustly weighted: its cost is `½ σ² ρ(|r|²/σ²)` and its rows
//! enter the normal equations scaled by `√ρ′`.

use std::borrow::Cow;

use glam::{DMat3, DVec2, DVec3};
use nalgebra::{DMatrix, DVector};
use rayon::prelude::*;

use crate::project::{FitField, Levels, Loss};
use crate::tcf::ControlSet;
use crate::texture::{PatternParams, TextureKind};

use super::colours::ColourSample;
use super::lm::{Curvature, Linearisation, NormalEquations};
use super::local::{LOCAL, LocalDerivatives, TEXTURE_IDS, index, local_derivatives};
use super::observations::Observations;
use super::sparse::{BlockSparse, RowGroup};
use super::weights::{LogRow, Row, WeightTable, Weighting};

/// Where the model has no vein direction or no phase gradient, the residual is this many
/// scales: as wrong as a stroke can be, so a degenerate set (veins lying in the surface)
/// never fits better than a real one. Its Jacobian is 0.
const UNDEFINED_RESIDUAL_SCALES: f64 = 10.0;

/// The geometric fields a [`Layout`] can hold, in parameter order.
pub const GEOMETRIC_FIELDS: [FitField; 5] = [
    FitField::Rotation,
    FitField::Scale,
    FitField::Offset,
    FitField::Turbulence,
    FitField::Position,
];

/// The parameter index of a position's x (y and z follow): past the local attributes, for
/// a position is no attribute of the TCF at a point but moves the weights.
pub const POSITION: usize = LOCAL;

/// Fitted scales stay within this factor of the control set's radius, either way.
pub const SCALE_RANGE: f64 = 1e9;

/// The texture ids of a set: the distinct ids, sorted, and each control point's.
#[derive(Debug, Clone, PartialEq)]
pub struct Textures {
    ids: Vec<TextureKind>,
    of_point: Vec<usize>,
}

impl Textures {
    /// The ids of `set`'s control points.
    pub fn of_set(set: &ControlSet) -> Self {
        let mut ids: Vec<TextureKind> = set.control_points.iter().map(|p| p.texture).collect();
        ids.sort_unstable();
        ids.dedup();
        let of_point = set
            .control_points
            .iter()
            .map(|p| ids.binary_search(&p.texture).unwrap_or(0))
            .collect();
        Self { ids, of_point }
    }

    /// Every one of `points` control points with id `kind`.
    pub fn single(kind: TextureKind, points: usize) -> Self {
        Self {
            ids: vec![kind],
            of_point: vec![0; points],
        }
    }

    /// The distinct ids, sorted.
    pub fn ids(&self) -> &[TextureKind] {
        &self.ids
    }

    /// At a sample with weight row `row`: each id with its summed weight W and W's
    /// gradient (zero if `held`), the first `len` entries of the array.
    fn blend(&self, row: Row, held: bool) -> ([(TextureKind, f64, DVec3); TEXTURE_IDS], usize) {
        let mut out = [(TextureKind::Sine, 0.0, DVec3::ZERO); TEXTURE_IDS];
        for (o, &kind) in out.iter_mut().zip(&self.ids) {
            o.0 = kind;
        }
        if let [_] = self.ids[..] {
            out[0].1 = 1.0;
            return (out, 1);
        }
        let (points, w, gw) = row;
        for ((&j, w), gw) in points.iter().zip(w).zip(gw) {
            let o = &mut out[self.of_point[j as usize]];
            o.1 += w;
            if !held {
                o.2 += *gw;
            }
        }
        (out, self.ids.len())
    }
}

/// Which fields of every control point are parameters, and where.
#[derive(Debug, Clone, PartialEq)]
pub struct Layout {
    /// The fitted geometric fields, in [`GEOMETRIC_FIELDS`] order.
    pub fields: Vec<FitField>,
    /// Control points.
    pub points: usize,
    /// Per parameter of one point: its local attribute index.
    locals: Vec<usize>,
}

impl Layout {
    /// The layout of `fields` (others ignored) over `points` control points.
    pub fn new(fields: &[FitField], points: usize) -> Self {
        let fields: Vec<FitField> = GEOMETRIC_FIELDS
            .iter()
            .copied()
            .filter(|f| fields.contains(f))
            .collect();
        let mut locals = Vec::new();
        for f in &fields {
            match f {
                FitField::Rotation => locals.extend(index::ROTATION..index::ROTATION + 3),
                FitField::Scale => locals.extend(index::SCALE..index::SCALE + 3),
                FitField::Offset => locals.extend(index::OFFSET..index::OFFSET + 3),
                FitField::Turbulence => locals.push(index::TURBULENCE),
                FitField::Position => locals.extend(POSITION..POSITION + 3),
                _ => {}
            }
        }
        Self {
            fields,
            points,
            locals,
        }
    }

    /// The layout of `fields` for the texture ids `ids`: the scales along the veins are
    /// left out (held at their start), for the veins do not show them: y′ and z′ of the
    /// planar textures (sine, marble, stripes: the phase grows along x′ alone) and y′ of
    /// wood (the axis its rings turn about); with several ids, the scales none of them
    /// shows. Turbulence sees them faintly, through the noise alone, and a scale seen that
    /// faintly drifts without bound in a fit.
    pub fn for_textures(fields: &[FitField], points: usize, ids: &[TextureKind]) -> Self {
        let mut layout = Self::new(fields, points);
        let along_veins = |kind: &TextureKind, axis: usize| match kind {
            TextureKind::Sine | TextureKind::Marble | TextureKind::Stripes => axis != 0,
            TextureKind::Wood => axis == 1,
            TextureKind::Checker => false,
        };
        layout.locals.retain(|&l| {
            !(field_of(l) == FitField::Scale && ids.iter().all(|k| along_veins(k, l % 3)))
        });
        layout
    }

    /// Parameters per control point.
    pub fn per_point(&self) -> usize {
        self.locals.len()
    }

    /// Parameters in all.
    pub fn len(&self) -> usize {
        self.per_point() * self.points
    }

    /// Whether there is nothing to fit.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// The local attribute of parameter `k` of a point ([`POSITION`] and on for positions).
    pub fn local(&self, k: usize) -> usize {
        self.locals[k]
    }

    /// Whether the control points' positions are parameters.
    pub fn moves_positions(&self) -> bool {
        self.fields.contains(&FitField::Position)
    }

    /// The parameter vector of a set.
    pub fn pack(&self, set: &ControlSet) -> DVector<f64> {
        let mut x = DVector::zeros(self.len());
        for (j, p) in set.control_points.iter().enumerate() {
            for (k, &local) in self.locals.iter().enumerate() {
                let (field, c) = field_and_component(local);
                x[j * self.per_point() + k] = match field {
                    FitField::Scale => p.scale[c].ln(),
                    FitField::Rotation => p.rotation[c].to_radians(),
                    FitField::Offset => p.offset[c],
                    FitField::Position => p.position[c],
                    _ => p.turbulence,
                };
            }
        }
        x
    }

    /// Writes the parameters into a set (degrees, scales, τ clipped at 0). Scales are kept
    /// within [`SCALE_RANGE`] of the set's radius: a point the data barely see can find
    /// its best in a texture stretched flat, at an infinite scale.
    pub fn unpack(&self, x: &DVector<f64>, set: &mut ControlSet) {
        let ln_radius = set.radius.ln();
        let ln_range = SCALE_RANGE.ln();
        for (j, p) in set.control_points.iter_mut().enumerate() {
            for (k, &local) in self.locals.iter().enumerate() {
                let v = x[j * self.per_point() + k];
                let (field, c) = field_and_component(local);
                match field {
                    FitField::Scale => {
                        p.scale[c] = v.clamp(ln_radius - ln_range, ln_radius + ln_range).exp()
                    }
                    FitField::Rotation => p.rotation[c] = v.to_degrees(),
                    FitField::Offset => p.offset[c] = v,
                    FitField::Position => p.position[c] = v,
                    _ => p.turbulence = v.max(0.0),
                }
            }
        }
    }
}

/// The field and component of a local attribute index (or [`POSITION`] and on).
pub fn field_and_component(local: usize) -> (FitField, usize) {
    match field_of(local) {
        FitField::Turbulence => (FitField::Turbulence, 0),
        FitField::Position => (FitField::Position, local - POSITION),
        field => (field, local % 3),
    }
}

/// The field a local attribute index (or [`POSITION`] and on) belongs to.
fn field_of(local: usize) -> FitField {
    match local {
        l if l < index::ROTATION => FitField::Offset,
        l if l < index::SCALE => FitField::Rotation,
        l if l < index::TURBULENCE => FitField::Scale,
        l if l < POSITION => FitField::Turbulence,
        _ => FitField::Position,
    }
}

/// The local attributes of every control point of a set (radians), and `∂A/∂θ` of each
/// parameter.
fn point_attributes(set: &ControlSet, layout: &Layout) -> (Vec<[f64; LOCAL]>, Vec<f64>) {
    let attributes: Vec<[f64; LOCAL]> = set
        .control_points
        .iter()
        .map(|p| {
            let mut a = [0.0; LOCAL];
            for i in 0..3 {
                a[index::OFFSET + i] = p.offset[i];
                a[index::ROTATION + i] = p.rotation[i].to_radians();
                a[index::SCALE + i] = p.scale[i];
            }
            a[index::TURBULENCE] = p.turbulence;
            a
        })
        .collect();
    let mut factors = Vec::with_capacity(layout.len());
    for a in &attributes {
        for k in 0..layout.per_point() {
            let local = layout.local(k);
            // d s / d ln s = s; every other parameter is its attribute.
            factors.push(if field_of(local) == FitField::Scale {
                a[local]
            } else {
                1.0
            });
        }
    }
    (attributes, factors)
}

/// Which residuals a stage uses.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ResidualSettings {
    /// Use direction samples.
    pub directions: bool,
    /// Use level samples, with this level model.
    pub levels: Option<Levels>,
    /// The crest level (φ ≡ crest mod 1) for [`Levels::Crest`].
    pub crest: f64,
    /// The robust loss.
    pub loss: Loss,
    /// Scale of direction residuals.
    pub direction_scale: f64,
    /// Scale of level residuals, pixels.
    pub level_scale_px: f64,
    /// Weight of the prior towards the start.
    pub prior_weight: f64,
    /// Weight of the prior pulling neighbouring control points' parameters together.
    pub smoothness_weight: f64,
    /// Whether `∇φ` includes the attributes' gradient (else they are held at the point).
    pub exact_phase_gradient: bool,
}

/// Photograph pixels as residuals of the geometry, the palette colours held: per pixel the
/// model's linear colour `f ((1 − v) C1 + v C2)` (C the weighted palette colours, f the
/// shading, v the texture value) against the observed one, three residuals in linear
/// units over `scale`, with the stage's robust loss.
pub struct Photometric<'a> {
    /// The pixels.
    pub samples: &'a [ColourSample],
    /// The control points' weights at each pixel's surface point.
    pub weights: &'a WeightTable,
    /// colour1 of every control point, linear.
    pub colour1: Vec<[f64; 3]>,
    /// colour2 of every control point, linear.
    pub colour2: Vec<[f64; 3]>,
    /// Scale of a pixel's colour residual, linear units.
    pub scale: f64,
    /// Weight of the pixels against the strokes.
    pub weight: f64,
}

/// The problem of one stage.
pub struct GeometricProblem<'a> {
    /// The samples.
    pub observations: &'a Observations,
    /// The parameters.
    pub layout: Layout,
    /// The set the parameters are written into (its other fields stay).
    pub base: ControlSet,
    /// The texture ids of the set (blended where several weigh, SPEC §3.4). With several,
    /// positions are not fitted: the ids' summed weights would move with them.
    pub textures: Textures,
    /// Pattern settings.
    pub params: PatternParams,
    /// Whether turbulence octaves are evaluated.
    pub turbulence_on: bool,
    /// What residuals to use.
    pub settings: ResidualSettings,
    /// The start, for the prior.
    pub start: DVector<f64>,
    /// Pairs of neighbouring control points, for the smoothness prior.
    pub neighbours: Vec<(usize, usize)>,
    /// Photograph pixels, when the stage fits the geometry to them too.
    pub photometric: Option<Photometric<'a>>,
    /// The K nearest control points kept in the weight tables rebuilt while positions are
    /// fitted (0: all), as in the observations' own.
    pub nearest: usize,
    /// Pairs of coincident control points: no observation can tell them apart, so every
    /// parameter of the one is tied to the same of the other (weight [`TIE_WEIGHT`]).
    pub ties: Vec<(usize, usize)>,
    /// What the K nearest control points leave out at each sample, held through the stage
    /// ([`GeometricProblem::with_far_field`]; `None`: the K nearest alone, renormalised).
    pub far_field: Option<FarField>,
}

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
type Correction<'c> = Option<(&'c [f64; LOCAL], Option<&'c [DVec3; LOCAL]>)>;

/// The local attributes (offset, rotation in radians, scale, turbulence) of the TCF's
/// interpolated ones.
fn local_values(attributes: &crate::tcf::Attributes) -> [f64; LOCAL] {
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
fn local_gradients(gradients: &crate::tcf::AttributeGradients) -> [DVec3; LOCAL] {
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

/// Weight of the ties between coincident control points, per squared radian, squared
/// log-scale or squared mesh unit: stiff enough to hold them together, soft enough to
/// keep the normal equations well conditioned.
pub const TIE_WEIGHT: f64 = 1e4;

/// Residual blocks of one sample or stroke: residuals, the parameter columns their
/// Jacobian touches, its rows over those columns (row-major) and the block's robust cost.
#[derive(Default)]
struct Rows {
    residuals: Vec<f64>,
    columns: Vec<usize>,
    jacobian: Vec<f64>,
    cost: f64,
}

/// The derivatives of a sample's phase, phase gradient (world frame, per mesh unit) and
/// texture value with respect to one parameter.
#[derive(Debug, Clone, Copy, Default)]
struct Column {
    phase: f64,
    gradient: DVec3,
    value: f64,
}

/// The weight tables a stage evaluates with: the observations' own, or rebuilt from the
/// set's positions while they are fitted.
struct Tables<'t> {
    directions: Cow<'t, WeightTable>,
    levels: Cow<'t, WeightTable>,
    pixels: Option<Cow<'t, WeightTable>>,
}

/// The parameter columns of the control points `points` (sorted, each point's block).
fn columns_of(points: &[u32], per_point: usize) -> Vec<usize> {
    points
        .iter()
        .flat_map(|&j| (0..per_point).map(move |k| j as usize * per_point + k))
        .collect()
}

impl GeometricProblem<'_> {
    /// The same problem on `observations` (the strokes around control point `j`, see
    /// [`Observations::strokes_around`]) with the smoothness and ties of `j` alone: a change of
    /// `j`'s parameters moves this cost as it moves the whole one, at the cost of the
    /// strokes near `j`. Geometric residuals only (no pixels).
    pub fn around<'b>(&self, observations: &'b Observations, j: usize) -> GeometricProblem<'b> {
        let of_j = |pairs: &[(usize, usize)]| -> Vec<(usize, usize)> {
            pairs
                .iter()
                .copied()
                .filter(|&(a, b)| a == j || b == j)
                .collect()
        };
        GeometricProblem {
            observations,
            layout: self.layout.clone(),
            base: self.base.clone(),
            textures: self.textures.clone(),
            params: self.params,
            turbulence_on: self.turbulence_on,
            settings: self.settings,
            start: self.start.clone(),
            neighbours: of_j(&self.neighbours),
            photometric: None,
            nearest: self.nearest,
            ties: of_j(&self.ties),
            far_field: None,
        }
    }

    /// This problem with the far field of its K nearest control points at its start
    /// ([`FarField`]), for the pixels too if they are attached (call it again after
    /// attaching them); unchanged when every point's weight is kept, when positions are
    /// fitted (the tables then move with them) or when several texture ids blend.
    pub fn with_far_field(mut self) -> Self {
        let points = self.base.control_points.len();
        if self.nearest == 0
            || self.nearest >= points
            || self.layout.moves_positions()
            || self.textures.ids.len() > 1
        {
            return self;
        }
        // The strokes' share is the same at the same start: kept from a first call made
        // before the pixels were attached.
        let kept = self.far_field.take();
        let tcf = crate::tcf::Tcf::new(&self.base, self.params);
        let (attributes, _) = point_attributes(&self.base, &self.layout);
        let held = !self.settings.exact_phase_gradient;
        let strokes = |samples: &[super::observations::Sample], table: &WeightTable| {
            samples
                .par_iter()
                .enumerate()
                .map_init(crate::tcf::Scratch::default, |scratch, (i, sample)| {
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
                .map_init(crate::tcf::Scratch::default, |scratch, (i, sample)| {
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
    fn direction_correction(&self, i: usize) -> Correction<'_> {
        let far = self.far_field.as_ref()?.directions.get(i)?;
        Some((&far.0, Some(&far.1)))
    }

    /// Level sample `i`'s share of the far field.
    fn level_correction(&self, i: usize) -> Correction<'_> {
        let far = self.far_field.as_ref()?.levels.get(i)?;
        Some((&far.0, Some(&far.1)))
    }

    /// Pixel `i`'s share of the far field.
    fn pixel_correction(&self, i: usize) -> Correction<'_> {
        Some((self.far_field.as_ref()?.pixels.get(i)?, None))
    }

    /// The set at parameters `x`.
    pub fn set_at(&self, x: &DVector<f64>) -> ControlSet {
        let mut set = self.base.clone();
        self.layout.unpack(x, &mut set);
        set
    }

    /// The weight tables at the set `set` (with `ln f`'s derivatives if `with_jacobian`).
    fn tables(&self, set: &ControlSet, with_jacobian: bool) -> Tables<'_> {
        let obs = self.observations;
        if !self.layout.moves_positions() {
            return Tables {
                directions: Cow::Borrowed(&obs.direction_weights),
                levels: Cow::Borrowed(&obs.level_weights),
                pixels: self.photometric.as_ref().map(|p| Cow::Borrowed(p.weights)),
            };
        }
        let weighting = Weighting::of_set(set, self.nearest);
        let table = |samples: Vec<DVec3>| {
            Cow::Owned(if with_jacobian {
                weighting.moving_table(&samples)
            } else {
                weighting.table(&samples)
            })
        };
        Tables {
            directions: table(obs.directions.iter().map(|s| s.position).collect()),
            levels: table(obs.levels.iter().map(|s| s.position).collect()),
            pixels: self
                .photometric
                .as_ref()
                .map(|p| table(p.samples.iter().map(|s| s.position).collect())),
        }
    }

    /// The derivatives of φ, ∇φ and v at a sample (local derivatives `l`, weight row
    /// `row`, and `log` from a moving table when positions are fitted) with respect to
    /// every parameter of every point of the row, point by point.
    fn columns(
        &self,
        attributes: &[[f64; LOCAL]],
        factors: &[f64],
        row: Row,
        log: Option<LogRow>,
        l: &LocalDerivatives,
    ) -> Vec<Column> {
        let (points, w, gw) = row;
        let per_point = self.layout.per_point();
        let held = !self.settings.exact_phase_gradient;
        // For positions: the interpolated attributes, Σ w ∇ln f and Σ ∂φ/∂A ∇A.
        let moving = log.map(|log| {
            let (a, ga) = self.interpolate(attributes, row, None);
            let mean = log
                .0
                .iter()
                .zip(w)
                .fold(DVec3::ZERO, |s, (g, w)| s + *g * *w);
            let gamma = (0..LOCAL).fold(DVec3::ZERO, |s, m| s + ga[m] * l.dphase[m]);
            (log, a, mean, gamma)
        });
        let mut out = vec![Column::default(); points.len() * per_point];
        for (e, (&j, (&w, &gw))) in points.iter().zip(w.iter().zip(gw)).enumerate() {
            let j = j as usize;
            // ∂φ, ∂∇φ, ∂v of this point's position: Σ over attributes of their derivatives
            // times b = A_j − A (module docs).
            let position = moving.as_ref().map(|(log, a, mean, gamma)| {
                let (mut phase, mut gradient, mut value) = (0.0, DVec3::ZERO, 0.0);
                for m in 0..LOCAL {
                    let b = attributes[j][m] - a[m];
                    phase += l.dphase[m] * b;
                    gradient += l.dphase_gradient[m] * b;
                    value += l.dvalue[m] * b;
                }
                let (grad_u, hessian_u) = (log.0[e], log.1[e]);
                if held {
                    // ∇φ moves with the attributes only: −w b·∂∇φ/∂A ∇ln fᵀ.
                    return (phase, value, grad_u, DMat3::ZERO, gradient);
                }
                let lead = gradient + (grad_u - *mean) * phase - *gamma;
                (phase, value, grad_u, hessian_u, lead)
            });
            for k in 0..per_point {
                let local = self.layout.local(k);
                out[e * per_point + k] = if local >= POSITION {
                    let c = local - POSITION;
                    position.map_or(
                        Column::default(),
                        |(phase, value, grad_u, hessian, lead)| Column {
                            phase: -w * phase * grad_u[c],
                            gradient: -(lead * grad_u[c] + hessian.col(c) * phase) * w,
                            value: -w * value * grad_u[c],
                        },
                    )
                } else {
                    let f = factors[j * per_point + k];
                    let through_weights = if held {
                        DVec3::ZERO
                    } else {
                        gw * l.dphase[local]
                    };
                    Column {
                        phase: w * l.dphase[local] * f,
                        gradient: (l.dphase_gradient[local] * w + through_weights) * f,
                        value: w * l.dvalue[local] * f,
                    }
                };
            }
        }
        out
    }

    /// The local attributes at a sample whose weight row is `row`, and their world
    /// gradients (zero when the attributes are held for `∇φ`).
    fn interpolate(
        &self,
        attributes: &[[f64; LOCAL]],
        row: Row,
        correction: Correction,
    ) -> ([f64; LOCAL], [DVec3; LOCAL]) {
        let (points, w, gw) = row;
        let held = !self.settings.exact_phase_gradient;
        let (mut a, mut ga) = match correction {
            None => ([0.0; LOCAL], [DVec3::ZERO; LOCAL]),
            Some((values, gradients)) => (*values, gradients.copied().unwrap_or_default()),
        };
        for ((&j, w), gw) in points.iter().zip(w).zip(gw) {
            let point = &attributes[j as usize];
            for l in 0..LOCAL {
                a[l] += w * point[l];
                if !held {
                    ga[l] += *gw * point[l];
                }
            }
        }
        (a, ga)
    }

    /// Local derivatives at a surface point whose weight row is `row` (only the phase, its
    /// gradient and the value, all derivatives zero, when `with_jacobian` is false: a cost
    /// needs no more).
    fn evaluate(
        &self,
        attributes: &[[f64; LOCAL]],
        position: DVec3,
        row: Row,
        correction: Correction,
        with_jacobian: bool,
    ) -> LocalDerivatives {
        if with_jacobian {
            return self.local(attributes, position, row, correction);
        }
        let (a, ga) = self.interpolate(attributes, row, correction);
        let (blend, ids) = self
            .textures
            .blend(row, !self.settings.exact_phase_gradient);
        let (phase, phase_gradient, value) = super::local::local_values(
            &blend[..ids],
            &self.params,
            position,
            &a,
            &ga,
            self.turbulence_on,
        );
        LocalDerivatives {
            phase,
            phase_gradient,
            dphase: [0.0; LOCAL],
            dphase_gradient: [DVec3::ZERO; LOCAL],
            value,
            dvalue: [0.0; LOCAL],
        }
    }

    /// Local derivatives at a surface point whose weight row is `row`.
    fn local(
        &self,
        attributes: &[[f64; LOCAL]],
        position: DVec3,
        row: Row,
        correction: Correction,
    ) -> LocalDerivatives {
        let (a, ga) = self.interpolate(attributes, row, correction);
        let (blend, ids) = self
            .textures
            .blend(row, !self.settings.exact_phase_gradient);
        local_derivatives(
            &blend[..ids],
            &self.params,
            position,
            &a,
            &ga,
            self.turbulence_on,
        )
    }

    /// Every residual block at `x`; Jacobian rows only when asked.
    fn rows(&self, x: &DVector<f64>, with_jacobian: bool) -> Vec<Rows> {
        let set = self.set_at(x);
        let (attributes, factors) = point_attributes(&set, &self.layout);
        let tables = self.tables(&set, with_jacobian);
        let obs = self.observations;
        let s = &self.settings;
        let per_point = self.layout.per_point();
        let mut blocks: Vec<Rows> = Vec::new();
        if s.directions {
            blocks.par_extend(obs.directions.par_iter().enumerate().map(|(i, sample)| {
                let row = tables.directions.row(i);
                let l = self.evaluate(
                    &attributes,
                    sample.position,
                    row,
                    self.direction_correction(i),
                    with_jacobian,
                );
                let mut rows = Rows::default();
                if l.phase.is_none() {
                    return rows;
                }
                let points = row.0;
                let width = points.len() * per_point;
                if with_jacobian {
                    rows.columns = columns_of(points, per_point);
                }
                let ax = sample.pixel_rows[0].cross(sample.normal);
                let ay = sample.pixel_rows[1].cross(sample.normal);
                let m = DVec2::new(ax.dot(l.phase_gradient), ay.dot(l.phase_gradient));
                let q = m.length_squared();
                let scale2 = s.direction_scale * s.direction_scale;
                if !(q > 1e-300 && q.is_finite()) {
                    // No vein direction here (the veins lie in the surface): as wrong as a
                    // stroke can be, not free.
                    let r = UNDEFINED_RESIDUAL_SCALES * s.direction_scale;
                    let (rho, drho) = s.loss.rho(r * r / scale2);
                    rows.cost = 0.5 * scale2 * rho;
                    rows.residuals = vec![drho.sqrt() * r, 0.0];
                    if with_jacobian {
                        rows.jacobian = vec![0.0; 2 * width];
                    }
                    return rows;
                }
                let u = DVec2::new(m.x * m.x - m.y * m.y, 2.0 * m.x * m.y) / q;
                let t = sample.tangent;
                let target = DVec2::new(t.x * t.x - t.y * t.y, 2.0 * t.x * t.y);
                let r = u - target;
                let (rho, drho) = s.loss.rho(r.length_squared() / scale2);
                let root = drho.sqrt();
                rows.cost = 0.5 * scale2 * rho;
                rows.residuals = vec![root * r.x, root * r.y];
                if with_jacobian {
                    let q2 = q * q;
                    // ∂u/∂m, then ∂u/∂∇φ = ∂u/∂m · [axᵀ; ayᵀ].
                    let (u0x, u0y) = (4.0 * m.x * m.y * m.y / q2, -4.0 * m.y * m.x * m.x / q2);
                    let (u1x, u1y) = (
                        2.0 * m.y * (m.y * m.y - m.x * m.x) / q2,
                        2.0 * m.x * (m.x * m.x - m.y * m.y) / q2,
                    );
                    let e0 = (ax * u0x + ay * u0y) * root;
                    let e1 = (ax * u1x + ay * u1y) * root;
                    let columns =
                        self.columns(&attributes, &factors, row, tables.directions.log_row(i), &l);
                    let mut jac = vec![0.0; 2 * width];
                    for (c, column) in columns.iter().enumerate() {
                        jac[c] = e0.dot(column.gradient);
                        jac[width + c] = e1.dot(column.gradient);
                    }
                    rows.jacobian = jac;
                }
                rows
            }));
        }
        if let Some(levels) = s.levels {
            blocks.par_extend(obs.strokes.par_iter().map(|stroke| {
                let mut rows = Rows::default();
                let range = stroke.levels.clone();
                if range.len() < 2 {
                    return rows;
                }
                // The columns of every point any vertex weighs on (a cost needs none).
                let mut points: Vec<u32> = Vec::new();
                if with_jacobian {
                    points.extend(
                        range
                            .clone()
                            .flat_map(|i| tables.levels.row(i).0.iter().copied()),
                    );
                    points.sort_unstable();
                    points.dedup();
                }
                let width = points.len() * per_point;
                let slot = |j: u32| points.binary_search(&j).unwrap_or(0);
                if with_jacobian {
                    rows.columns = columns_of(&points, per_point);
                }
                // φ, image-gradient magnitude and ∂φ/∂θ, ∂g/∂θ (over the block's columns)
                // at every vertex.
                let mut vertices = Vec::with_capacity(range.len());
                let mut undefined: Vec<(f64, f64)> = Vec::new();
                for i in range {
                    let sample = &obs.levels[i];
                    let row = tables.levels.row(i);
                    let l = self.evaluate(
                        &attributes,
                        sample.position,
                        row,
                        self.level_correction(i),
                        with_jacobian,
                    );
                    let Some(phi) = l.phase else { continue };
                    let [ga, gb] = sample.image_gradient_rows;
                    let image_gradient =
                        DVec2::new(ga.dot(l.phase_gradient), gb.dot(l.phase_gradient));
                    let g = image_gradient.length();
                    if !(g > 1e-12 && g.is_finite()) {
                        // The phase does not change across the surface here: the vertex is
                        // as far from its vein as a residual can say.
                        let scale2 = s.level_scale_px * s.level_scale_px;
                        let r = UNDEFINED_RESIDUAL_SCALES * s.level_scale_px;
                        let (rho, drho) = s.loss.rho(r * r / scale2);
                        undefined.push((0.5 * scale2 * rho, drho.sqrt() * r));
                        continue;
                    }
                    let (mut dphi, mut dg) = (Vec::new(), Vec::new());
                    if with_jacobian {
                        dphi = vec![0.0; width];
                        dg = vec![0.0; width];
                        let unit = image_gradient / g;
                        let columns =
                            self.columns(&attributes, &factors, row, tables.levels.log_row(i), &l);
                        for (e, &j) in row.0.iter().enumerate() {
                            let c = slot(j) * per_point;
                            for k in 0..per_point {
                                let column = &columns[e * per_point + k];
                                dphi[c + k] = column.phase;
                                let d = column.gradient;
                                dg[c + k] = unit.dot(DVec2::new(ga.dot(d), gb.dot(d)));
                            }
                        }
                    }
                    vertices.push((phi, g, dphi, dg));
                }
                for (cost, r) in &undefined {
                    rows.cost += cost;
                    rows.residuals.push(*r);
                    if with_jacobian {
                        rows.jacobian.extend(std::iter::repeat_n(0.0, width));
                    }
                }
                if vertices.len() < 2 {
                    return rows;
                }
                // The level: profiled (the mean weighted by u = 1/g², so it minimises the
                // squared pixel distances) or the crest nearest it.
                let weights: Vec<f64> = vertices.iter().map(|v| 1.0 / (v.1 * v.1)).collect();
                let total: f64 = weights.iter().sum();
                let mean = vertices
                    .iter()
                    .zip(&weights)
                    .map(|(v, u)| v.0 * u)
                    .sum::<f64>()
                    / total;
                let (level, level_derivative) = match levels {
                    Levels::Free => {
                        // dc = Σ [u dφ + du (φ − c)] / Σu, du = −2 dg / g³.
                        let mut dc = vec![0.0; if with_jacobian { width } else { 0 }];
                        for (v, u) in vertices.iter().zip(&weights) {
                            for (i, d) in dc.iter_mut().enumerate() {
                                let du = -2.0 * v.3[i] / (v.1 * v.1 * v.1);
                                *d += (u * v.2[i] + du * (v.0 - mean)) / total;
                            }
                        }
                        (mean, dc)
                    }
                    Levels::Crest => (
                        s.crest + (mean - s.crest).round(),
                        vec![0.0; if with_jacobian { width } else { 0 }],
                    ),
                };
                let scale2 = s.level_scale_px * s.level_scale_px;
                for (phi, g, dphi, dg) in &vertices {
                    let r = (phi - level) / g;
                    let (rho, drho) = s.loss.rho(r * r / scale2);
                    let root = drho.sqrt();
                    rows.cost += 0.5 * scale2 * rho;
                    rows.residuals.push(root * r);
                    if with_jacobian {
                        // dr = (dφ − dc) / g − (φ − c) dg / g².
                        rows.jacobian.extend((0..width).map(|i| {
                            root * ((dphi[i] - level_derivative[i]) / g
                                - (phi - level) * dg[i] / (g * g))
                        }));
                    }
                }
                rows
            }));
        }
        if let (Some(photometric), Some(table)) = (&self.photometric, &tables.pixels) {
            blocks.par_extend(
                photometric
                    .samples
                    .par_iter()
                    .enumerate()
                    .map(|(i, sample)| {
                        let row = table.row(i);
                        let l = self.evaluate(
                            &attributes,
                            sample.position,
                            row,
                            self.pixel_correction(i),
                            with_jacobian,
                        );
                        let log = table.log_row(i);
                        let columns = with_jacobian
                            .then(|| self.columns(&attributes, &factors, row, log, &l));
                        self.pixel_rows(photometric, sample, (row, log), &l, columns)
                    }),
            );
        }
        if s.prior_weight > 0.0 {
            let root = s.prior_weight.sqrt();
            for i in 0..self.layout.len() {
                let r = root * (x[i] - self.start[i]);
                blocks.push(Rows {
                    residuals: vec![r],
                    columns: if with_jacobian { vec![i] } else { Vec::new() },
                    jacobian: if with_jacobian {
                        vec![root]
                    } else {
                        Vec::new()
                    },
                    cost: 0.5 * r * r,
                });
            }
        }
        // Every parameter of a point against the same of the other; positions only where
        // tied, for neighbours are not meant to meet.
        let pairs = [
            (s.smoothness_weight, &self.neighbours, false),
            (TIE_WEIGHT, &self.ties, true),
        ];
        for (weight, pairs, positions) in pairs
            .into_iter()
            .filter(|(w, p, _)| *w > 0.0 && !p.is_empty())
        {
            let root = weight.sqrt();
            for &(a, b) in pairs {
                for k in (0..per_point).filter(|&k| positions || self.layout.local(k) < POSITION) {
                    let (ia, ib) = (a * per_point + k, b * per_point + k);
                    let r = root * (x[ia] - x[ib]);
                    blocks.push(Rows {
                        residuals: vec![r],
                        columns: if with_jacobian {
                            vec![ia, ib]
                        } else {
                            Vec::new()
                        },
                        jacobian: if with_jacobian {
                            vec![root, -root]
                        } else {
                            Vec::new()
                        },
                        cost: 0.5 * r * r,
                    });
                }
            }
        }
        blocks
    }

    /// The residual block of one pixel of `photometric`, from the local derivatives `l` at its
    /// surface point (weight row `row`, and `ln f`'s derivatives when positions move), with
    /// its Jacobian if given the `columns`. A position moves the palette's weights too:
    /// `∂C/∂c_j = −w_j (C_j − C) ∇ln f_j`.
    fn pixel_rows(
        &self,
        photometric: &Photometric,
        sample: &ColourSample,
        (row, log): (Row, Option<LogRow>),
        l: &LocalDerivatives,
        columns: Option<Vec<Column>>,
    ) -> Rows {
        let (points, w, _) = row;
        let (mut c1, mut c2) = ([0.0; 3], [0.0; 3]);
        for (&j, w) in points.iter().zip(w) {
            for c in 0..3 {
                c1[c] += w * photometric.colour1[j as usize][c];
                c2[c] += w * photometric.colour2[j as usize][c];
            }
        }
        let f = sample.shading;
        let r: [f64; 3] =
            std::array::from_fn(|c| f * (c1[c] + l.value * (c2[c] - c1[c])) - sample.observed[c]);
        let scale2 = photometric.scale * photometric.scale;
        let (rho, drho) = self
            .settings
            .loss
            .rho(r.iter().map(|v| v * v).sum::<f64>() / scale2);
        let root = (photometric.weight * drho).sqrt() / photometric.scale;
        let mut rows = Rows {
            residuals: r.iter().map(|v| root * v).collect(),
            cost: 0.5 * photometric.weight * rho,
            ..Rows::default()
        };
        if let Some(columns) = columns {
            let per_point = self.layout.per_point();
            let width = columns.len();
            rows.columns = columns_of(points, per_point);
            let mut jacobian = vec![0.0; 3 * width];
            for (i, column) in columns.iter().enumerate() {
                let (e, local) = (i / per_point, self.layout.local(i % per_point));
                // ∂(w_j)/∂c_j's share of the palette: −w_j ∇ln f_j times the colours'
                // departure from their interpolation.
                let palette_shift = match log {
                    Some((gradients, _)) if local >= POSITION => {
                        -w[e] * gradients[e][local - POSITION]
                    }
                    _ => 0.0,
                };
                let j = points[e] as usize;
                for c in 0..3 {
                    let dc1 = palette_shift * (photometric.colour1[j][c] - c1[c]);
                    let dc2 = palette_shift * (photometric.colour2[j][c] - c2[c]);
                    let d = (1.0 - l.value) * dc1 + l.value * dc2 + (c2[c] - c1[c]) * column.value;
                    jacobian[c * width + i] = root * f * d;
                }
            }
            rows.jacobian = jacobian;
        }
        rows
    }

    /// The weighted residuals and the dense Jacobian at `x` (for tests and small problems).
    pub fn jacobian(&self, x: &DVector<f64>) -> (DVector<f64>, DMatrix<f64>) {
        let blocks = self.rows(x, true);
        let m: usize = blocks.iter().map(|b| b.residuals.len()).sum();
        let mut r = DVector::zeros(m);
        let mut j = DMatrix::zeros(m, self.layout.len());
        let mut row = 0;
        for b in &blocks {
            let width = b.columns.len();
            for (k, value) in b.residuals.iter().enumerate() {
                r[row] = *value;
                for (c, &column) in b.columns.iter().enumerate() {
                    j[(row, column)] = b.jacobian[k * width + c];
                }
                row += 1;
            }
        }
        (r, j)
    }

    /// The residuals at `x` in plain units, per sample: the angle between the stroke and
    /// the model's vein direction (degrees, undirected; `None` where the model has none),
    /// and per level sample its distance from its stroke's level set (pixels; the level
    /// as the settings say).
    pub fn measures(&self, x: &DVector<f64>) -> (Vec<Option<f64>>, Vec<Option<f64>>) {
        (
            self.direction_angles(&self.model_directions(x)),
            self.level_distances(x),
        )
    }

    /// The angle between each direction sample's stroke and `model`, the model's vein
    /// direction there ([`Self::model_directions`]), degrees, undirected.
    pub fn direction_angles(&self, model: &[Option<DVec2>]) -> Vec<Option<f64>> {
        model
            .iter()
            .zip(&self.observations.directions)
            .map(|(m, sample)| {
                let cos = m.as_ref()?.dot(sample.tangent).abs().min(1.0);
                Some(cos.acos().to_degrees())
            })
            .collect()
    }

    /// Per level sample at `x`, its distance from its stroke's level set, pixels (the level
    /// as the settings say).
    pub fn level_distances(&self, x: &DVector<f64>) -> Vec<Option<f64>> {
        let set = self.set_at(x);
        let (attributes, _) = point_attributes(&set, &self.layout);
        let tables = self.tables(&set, false);
        let obs = self.observations;
        let mut levels = vec![None; obs.levels.len()];
        for stroke in &obs.strokes {
            let values: Vec<(usize, f64, f64)> = stroke
                .levels
                .clone()
                .filter_map(|i| {
                    let sample = &obs.levels[i];
                    let l = self.evaluate(
                        &attributes,
                        sample.position,
                        tables.levels.row(i),
                        self.level_correction(i),
                        false,
                    );
                    let g = DVec2::new(
                        sample.image_gradient_rows[0].dot(l.phase_gradient),
                        sample.image_gradient_rows[1].dot(l.phase_gradient),
                    )
                    .length();
                    (g > 1e-12 && g.is_finite()).then_some((i, l.phase?, g))
                })
                .collect();
            if values.len() < 2 {
                continue;
            }
            let total: f64 = values.iter().map(|v| 1.0 / (v.2 * v.2)).sum();
            let mean = values.iter().map(|v| v.1 / (v.2 * v.2)).sum::<f64>() / total;
            let level = match self.settings.levels {
                Some(Levels::Crest) => self.settings.crest + (mean - self.settings.crest).round(),
                _ => mean,
            };
            for (i, phi, g) in values {
                levels[i] = Some((phi - level).abs() / g);
            }
        }
        levels
    }

    /// The model's vein direction `n × ∇φ` at each direction sample at `x`, projected into
    /// the image and normalised (undirected; `None` where the model has no direction).
    pub fn model_directions(&self, x: &DVector<f64>) -> Vec<Option<DVec2>> {
        let set = self.set_at(x);
        let (attributes, _) = point_attributes(&set, &self.layout);
        let tables = self.tables(&set, false);
        let obs = self.observations;
        obs.directions
            .par_iter()
            .enumerate()
            .map(|(i, sample)| {
                let l = self.evaluate(
                    &attributes,
                    sample.position,
                    tables.directions.row(i),
                    self.direction_correction(i),
                    false,
                );
                l.phase?;
                let m = sample.image_vector(sample.normal.cross(l.phase_gradient));
                (m.length_squared().is_finite() && m.length_squared() > 1e-300)
                    .then(|| m.normalize())
            })
            .collect()
    }

    /// Residual count at `x`.
    pub fn residual_count(&self, x: &DVector<f64>) -> usize {
        self.rows(x, false).iter().map(|b| b.residuals.len()).sum()
    }
}

impl NormalEquations for GeometricProblem<'_> {
    fn cost(&self, x: &DVector<f64>) -> Result<f64, argmin::core::Error> {
        let cost: f64 = self.rows(x, false).iter().map(|b| b.cost).sum();
        Ok(if cost.is_finite() {
            cost
        } else {
            f64::INFINITY
        })
    }

    fn linearise(&self, x: &DVector<f64>) -> Result<Linearisation, argmin::core::Error> {
        let blocks = self.rows(x, true);
        let p = self.layout.len();
        let cost: f64 = blocks.iter().map(|b| b.cost).sum();
        let residuals = blocks.iter().map(|b| b.residuals.len()).sum();
        let gradient = ordered_sum(&blocks, p, |g, b| {
            let width = b.columns.len();
            for (k, r) in b.residuals.iter().enumerate() {
                let row = &b.jacobian[k * width..(k + 1) * width];
                for (&c, j) in b.columns.iter().zip(row) {
                    g[c] += j * r;
                }
            }
        });
        if p > DENSE_PARAMETERS {
            // JᵀJ block-sparse (a block per pair of control points some residual sees
            // together), for sparse Cholesky steps.
            let groups: Vec<RowGroup> = blocks
                .iter()
                .map(|b| (b.columns.as_slice(), b.jacobian.as_slice()))
                .collect();
            let size = self.layout.per_point();
            let matrix = BlockSparse::normal_matrix(&groups, p / size, size);
            return Ok(Linearisation {
                cost,
                residuals,
                gradient: DVector::from_vec(gradient),
                hessian: Curvature::Sparse(matrix),
            });
        }
        // JᵀJ block by block: each block's `J_Bᵀ J_B` is a small matrix product over the
        // columns it touches, added into place, in a fixed order (see `ordered_sum`).
        let hessian = ordered_sum(&blocks, p * p, |h, b| {
            let width = b.columns.len();
            for k in 0..b.residuals.len() {
                let row = &b.jacobian[k * width..(k + 1) * width];
                for (a, &ca) in b.columns.iter().enumerate() {
                    let ja = row[a];
                    if ja == 0.0 {
                        continue;
                    }
                    let target = &mut h[ca * p..(ca + 1) * p];
                    for (&cb, jb) in b.columns.iter().zip(row) {
                        target[cb] += ja * jb;
                    }
                }
            }
        });
        Ok(Linearisation {
            cost,
            residuals,
            gradient: DVector::from_vec(gradient),
            hessian: Curvature::Dense(DMatrix::from_vec(p, p, hessian)),
        })
    }
}

/// Parts the residual blocks are split into for a sum: a fixed number, not one per
/// thread, so that every sum adds the same numbers in the same order whatever the
/// number of threads, and a fit gives the same bits on one core or many.
const SUM_PARTS: usize = 4;

/// `Σ_b add_block(·, b)` over `blocks` into a vector of `len`: each of [`SUM_PARTS`]
/// runs of blocks summed on its own (in parallel), then the runs added in order.
fn ordered_sum(
    blocks: &[Rows],
    len: usize,
    add_block: impl Fn(&mut [f64], &Rows) + Sync,
) -> Vec<f64> {
    let run = blocks.len().div_ceil(SUM_PARTS).max(1);
    let parts: Vec<Vec<f64>> = blocks
        .par_chunks(run)
        .map(|chunk| {
            let mut sum = vec![0.0; len];
            chunk.iter().for_each(|b| add_block(&mut sum, b));
            sum
        })
        .collect();
    let mut total = vec![0.0; len];
    for part in parts {
        total.iter_mut().zip(part).for_each(|(t, v)| *t += v);
    }
    total
}

/// Above this many parameters the normal matrix is formed block-sparse
/// ([`BlockSparse`]) and steps come from its sparse Cholesky factorisation.
pub const DENSE_PARAMETERS: usize = 1500;

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn layouts_pack_and_unpack_in_file_units() {
        let mut set = ControlSet::from_json(
            r#"{"control_points": [{"position": [0, 0, 0], "rotation": [10, 20, 30], "scale": [2, 3, 4], "offset": [1, 2, 3], "turbulence": 0.5},
                                   {"position": [1, 0, 0]}]}"#,
            std::path::Path::new("c.json"),
        )
        .unwrap();
        let layout = Layout::new(&[FitField::Scale, FitField::Rotation, FitField::Colour1], 2);
        assert_eq!((layout.per_point(), layout.len()), (6, 12));
        let x = layout.pack(&set);
        assert!((x[0] - 10f64.to_radians()).abs() < 1e-15);
        assert!((x[3] - 2f64.ln()).abs() < 1e-15);
        let before = set.clone();
        layout.unpack(&x, &mut set);
        for (a, b) in set.control_points.iter().zip(&before.control_points) {
            for i in 0..3 {
                assert!((a.rotation[i] - b.rotation[i]).abs() < 1e-12);
                assert!((a.scale[i] - b.scale[i]).abs() < 1e-12);
            }
            assert_eq!(a.offset, b.offset);
        }
    }
}
