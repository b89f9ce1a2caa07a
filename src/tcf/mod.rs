//! The texture control function (SPEC §3): control set → weights → attributes → texture
//! space → texture → colour.
//!
//! [`Tcf`] is the compiled form of a [`ControlSet`]: angles in radians, colours in linear
//! RGB, attributes in a structure of arrays (one row of `n` values per attribute) so that
//! interpolation is a handful of dot products. One code path computes P′, the value, the
//! phase and their gradients; the renderer and the fitter both call it.

pub mod batch;
pub mod control_set;
pub(crate) mod simd;
pub mod texture_space;
pub mod weights;

use glam::{DMat3, DVec3};

pub use control_set::{ControlPoint, ControlSet};
pub use simd::LANES;
pub use texture_space::{LocalFrame, LocalFrameGradient};
pub use weights::{WeightKernel, WeightScratch};

use crate::colour::{Rgb, rgb_srgb_to_linear};
use crate::texture::{self, PatternParams, TextureKind};

/// Rows of the attribute table (SPEC §3.2), in this order.
mod row {
    pub const COLOUR1: usize = 0; // 3 rows, linear RGB
    pub const COLOUR2: usize = 3; // 3 rows, linear RGB
    pub const TURBULENCE: usize = 6;
    pub const SCALE: usize = 7; // 3 rows
    pub const ROTATION: usize = 10; // 3 rows, radians
    pub const OFFSET: usize = 13; // 3 rows
    /// First texture-membership row (one per texture id, only when a set mixes ids).
    pub const TEXTURES: usize = 16;
}

/// Most attribute rows a set can have: 16 plus one membership row per texture id.
pub const MAX_ATTRIBUTES: usize = row::TEXTURES + TextureKind::ALL.len();
/// Width of a table row for a set with one texture id.
const NARROW: usize = row::TEXTURES;
/// Width of a table row for a set mixing ids (≥ MAX_ATTRIBUTES, padded for vectors).
const WIDE: usize = 24;

/// The attributes of every control point, point-major: row i holds all of point i's
/// attributes, so interpolation is one vectorised pass `Σ_i w_i · row_i`.
#[derive(Debug, Clone)]
enum AttributeTable {
    /// One texture id: the 16 attributes of SPEC §3.2.
    Narrow(Vec<[f64; NARROW]>),
    /// Several ids: the 16 attributes, one membership (0 or 1) per id, zero padding.
    Wide(Vec<[f64; WIDE]>),
}

/// The interpolated attributes at a point (SPEC §3.2).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Attributes {
    /// Every row, interpolated; rows past [`Tcf::attribute_count`] are 0.
    values: [f64; MAX_ATTRIBUTES],
}

impl Attributes {
    fn vec3(&self, first: usize) -> DVec3 {
        DVec3::new(
            self.values[first],
            self.values[first + 1],
            self.values[first + 2],
        )
    }
    /// First palette colour, linear RGB.
    pub fn colour1(&self) -> Rgb {
        self.vec3(row::COLOUR1).to_array()
    }
    /// Second palette colour, linear RGB.
    pub fn colour2(&self) -> Rgb {
        self.vec3(row::COLOUR2).to_array()
    }
    /// Turbulence τ ≥ 0.
    pub fn turbulence(&self) -> f64 {
        self.values[row::TURBULENCE]
    }
    /// The translate-rotate-scale frame (rotation in radians).
    pub fn frame(&self) -> LocalFrame {
        LocalFrame {
            offset: self.vec3(row::OFFSET),
            rotation: self.vec3(row::ROTATION),
            scale: self.vec3(row::SCALE),
        }
    }
}

/// Gradients of the interpolated attributes with respect to the world point, one
/// [`DVec3`] per attribute row, per mesh unit.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AttributeGradients {
    rows: [DVec3; MAX_ATTRIBUTES],
}

impl AttributeGradients {
    fn mat3(&self, first: usize) -> DMat3 {
        DMat3::from_cols(self.rows[first], self.rows[first + 1], self.rows[first + 2]).transpose()
    }
    /// ∇ of the frame's attributes (row a of each matrix = ∇ of component a).
    pub fn frame(&self) -> LocalFrameGradient {
        LocalFrameGradient {
            offset: self.mat3(row::OFFSET),
            rotation: self.mat3(row::ROTATION),
            scale: self.mat3(row::SCALE),
        }
    }
    /// ∇τ.
    pub fn turbulence(&self) -> DVec3 {
        self.rows[row::TURBULENCE]
    }
    /// ∇ of a linear colour channel of palette colour 1 or 2 (`palette` ∈ {1, 2}).
    pub fn colour(&self, palette: usize, channel: usize) -> DVec3 {
        let first = if palette == 1 {
            row::COLOUR1
        } else {
            row::COLOUR2
        };
        self.rows[first + channel]
    }
}

/// The TCF value and colour at a point.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Evaluation {
    /// Texture value v in [0, 1] (blended over texture ids, SPEC §3.4).
    pub value: f64,
    /// Colour, linear RGB.
    pub colour: Rgb,
}

/// The TCF at a point with the derivatives the renderer and fitter use, every one taken
/// through the whole TCF (weights included).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GradientEvaluation {
    /// Texture value v in [0, 1].
    pub value: f64,
    /// Colour, linear RGB.
    pub colour: Rgb,
    /// ∇v in the world frame, per mesh unit.
    pub value_gradient: DVec3,
    /// Phase φ (SPEC §4), `None` where no texture id with a phase has weight.
    pub phase: Option<f64>,
    /// ∇φ in the world frame, per mesh unit (zero without a phase).
    pub phase_gradient: DVec3,
}

/// The compiled texture control function of one control set.
#[derive(Debug, Clone)]
pub struct Tcf {
    kernel: WeightKernel,
    /// The attributes of control point 0; `table` holds every point's difference from
    /// it, so an attribute all points share is reproduced exactly and sums stay small.
    base: [f64; MAX_ATTRIBUTES],
    /// The attributes of every control point less `base`, one row per point.
    table: AttributeTable,
    attribute_count: usize,
    /// Distinct texture ids in the set; with more than one, row `TEXTURES + j` is the
    /// membership (0 or 1) of each control point in `textures[j]`.
    textures: Vec<TextureKind>,
    params: PatternParams,
}

/// Per-thread working memory of a [`Tcf`] evaluation; reuse it from point to point.
pub type Scratch = WeightScratch;

impl Tcf {
    /// Compiles a validated control set with the given pattern settings.
    ///
    /// # Panics
    /// If the set has no control points ([`ControlSet::validate`] rejects such sets, and
    /// every reader validates).
    pub fn new(set: &ControlSet, params: PatternParams) -> Self {
        let points = &set.control_points;
        let n = points.len();
        let positions: Vec<DVec3> = points
            .iter()
            .map(|c| DVec3::from_array(c.position))
            .collect();
        let mut textures: Vec<TextureKind> = points.iter().map(|c| c.texture).collect();
        textures.sort();
        textures.dedup();
        let attribute_count = if textures.len() > 1 {
            row::TEXTURES + textures.len()
        } else {
            row::TEXTURES
        };
        let mut rows = vec![[0.0; WIDE]; n];
        for (row, cp) in rows.iter_mut().zip(points) {
            let c1 = rgb_srgb_to_linear(cp.colour1);
            let c2 = rgb_srgb_to_linear(cp.colour2);
            for c in 0..3 {
                row[row::COLOUR1 + c] = c1[c];
                row[row::COLOUR2 + c] = c2[c];
                row[row::SCALE + c] = cp.scale[c];
                row[row::ROTATION + c] = cp.rotation[c].to_radians();
                row[row::OFFSET + c] = cp.offset[c];
            }
            row[row::TURBULENCE] = cp.turbulence;
            if textures.len() > 1 {
                let j = textures.iter().position(|t| *t == cp.texture).unwrap_or(0);
                row[row::TEXTURES + j] = 1.0;
            }
        }
        let base: [f64; MAX_ATTRIBUTES] = std::array::from_fn(|k| rows[0][k]);
        for row in &mut rows {
            for (v, b) in row.iter_mut().zip(&base) {
                *v -= b;
            }
        }
        let table = if textures.len() > 1 {
            AttributeTable::Wide(rows)
        } else {
            AttributeTable::Narrow(rows.iter().map(|r| std::array::from_fn(|k| r[k])).collect())
        };
        Self {
            kernel: WeightKernel::new(&positions, set.order, set.radius),
            base,
            table,
            attribute_count,
            textures,
            params,
        }
    }

    /// Number of control points.
    pub fn len(&self) -> usize {
        self.kernel.len()
    }

    /// Whether the set is empty (never, for a validated set).
    pub fn is_empty(&self) -> bool {
        self.kernel.is_empty()
    }

    /// Number of attribute rows interpolated per point.
    pub fn attribute_count(&self) -> usize {
        self.attribute_count
    }

    /// The weight kernel (positions, order, radius).
    pub fn kernel(&self) -> &WeightKernel {
        &self.kernel
    }

    /// The pattern settings.
    pub fn params(&self) -> &PatternParams {
        &self.params
    }

    /// The normalised weights at `p`, one per control point, left in the scratch.
    pub fn weights<'s>(&self, p: DVec3, scratch: &'s mut Scratch) -> &'s [f64] {
        self.kernel.evaluate(p, scratch);
        scratch.weights()
    }

    /// `Σ_i c_i (A_i − A_0)` for coefficients `c` (weights or basis values).
    fn weighted_differences(&self, c: &[f64]) -> [f64; MAX_ATTRIBUTES] {
        let mut values = [0.0; MAX_ATTRIBUTES];
        match &self.table {
            AttributeTable::Narrow(rows) => {
                values[..NARROW].copy_from_slice(&simd::accumulate16(c, rows))
            }
            AttributeTable::Wide(rows) => {
                values.copy_from_slice(&simd::accumulate24(c, rows)[..MAX_ATTRIBUTES])
            }
        }
        values
    }

    /// The interpolated attributes at `p` and their gradients.
    pub fn attributes_with_gradient(
        &self,
        p: DVec3,
        scratch: &mut Scratch,
    ) -> (Attributes, AttributeGradients) {
        self.kernel.evaluate_with_gradient(p, scratch);
        let [gx, gy, gz] = &scratch.grad;
        // A = Σ_i w_i A_i and ∇A = Σ_i ∇w_i A_i, in one pass over the table.
        let coefficients = [
            scratch.weights(),
            gx.as_slice(),
            gy.as_slice(),
            gz.as_slice(),
        ];
        let mut sums = [[0.0; MAX_ATTRIBUTES]; 4];
        match &self.table {
            AttributeTable::Narrow(rows) => {
                for (s, a) in sums
                    .iter_mut()
                    .zip(simd::accumulate16x4(coefficients, rows))
                {
                    s[..NARROW].copy_from_slice(&a);
                }
            }
            AttributeTable::Wide(rows) => {
                for (s, a) in sums
                    .iter_mut()
                    .zip(simd::accumulate24x4(coefficients, rows))
                {
                    s.copy_from_slice(&a[..MAX_ATTRIBUTES]);
                }
            }
        }
        // Σ_i ∇w_i = 0, so ∇A = Σ_i ∇w_i (A_i − A_0) needs no base term.
        let mut rows = [DVec3::ZERO; MAX_ATTRIBUTES];
        for (r, g) in rows.iter_mut().enumerate() {
            *g = DVec3::new(sums[1][r], sums[2][r], sums[3][r]);
        }
        let mut values = sums[0];
        values.iter_mut().zip(&self.base).for_each(|(v, b)| *v += b);
        (Attributes { values }, AttributeGradients { rows })
    }

    /// The interpolated attributes at `p`, `A = A_0 + Σ_i f_i (A_i − A_0) / Σ_i f_i`: the
    /// table sums are divided by Σf once instead of normalising every weight.
    pub fn attributes(&self, p: DVec3, scratch: &mut Scratch) -> Attributes {
        let sum = self.kernel.basis(p, scratch, false, true);
        self.attributes_from_sums(self.weighted_differences(scratch.weights()), sum)
    }

    /// Attributes from `Σ_i f_i (A_i − A_0)` and `Σ_i f_i`.
    fn attributes_from_sums(
        &self,
        mut values: [f64; MAX_ATTRIBUTES],
        basis_sum: f64,
    ) -> Attributes {
        let inv_sum = 1.0 / basis_sum;
        values
            .iter_mut()
            .zip(&self.base)
            .for_each(|(v, b)| *v = *v * inv_sum + b);
        Attributes { values }
    }

    /// The attributes at each of `points` (1 to [`LANES`] of them) into `out` (as many),
    /// vectorised across the points (spare lanes repeat the last point and are dropped):
    /// every lane in the near regime of SPEC §3.1's weights (`f = 1/(1 + d^(2k))`, see
    /// [`weights`]), and a lane whose basis sum shows it far from every control point
    /// (where that is not exact) by [`Self::attributes`] instead.
    ///
    /// # Panics
    /// If `points` is empty or longer than [`LANES`], or `out` is not as long.
    pub fn attributes_lanes(
        &self,
        points: &[DVec3],
        scratch: &mut Scratch,
        out: &mut [Attributes],
    ) {
        assert!(
            (1..=LANES).contains(&points.len()) && out.len() == points.len(),
            "1 to {LANES} points, one output each"
        );
        let (xs, ys, zs) = self.kernel.coordinates();
        let s = self.kernel.inv_radius2();
        let power = match self.kernel.fast_order() {
            Some(order) => simd::Power::Fast(order),
            None => {
                let q = &mut scratch.lane_powers;
                q.resize(xs.len() * LANES, 0.0);
                simd::lane_real_powers(points, xs, ys, zs, s, self.kernel.order(), q);
                simd::Power::Given(q)
            }
        };
        let totals = match &self.table {
            AttributeTable::Narrow(rows) => {
                simd::lanes16(points, xs, ys, zs, s, power, rows, &self.base, out)
            }
            AttributeTable::Wide(rows) => {
                simd::lanes24(points, xs, ys, zs, s, power, rows, &self.base, out)
            }
        };
        let near = self.len() as f64 * weights::FAST_PATH_MIN_F;
        for ((attributes, total), point) in out.iter_mut().zip(totals).zip(points) {
            if total.is_nan() || total < near {
                *attributes = self.attributes(*point, scratch);
            }
        }
    }

    /// Weight of texture id `j` of [`Self::textures`] at the point (1 for a single id).
    fn texture_weight(&self, attributes: &Attributes, j: usize) -> f64 {
        if self.textures.len() > 1 {
            attributes.values[row::TEXTURES + j]
        } else {
            1.0
        }
    }

    /// The texture ids this set uses, sorted.
    pub fn textures(&self) -> &[TextureKind] {
        &self.textures
    }

    /// Texture value v at `p` given its attributes.
    pub fn value_at(&self, p: DVec3, attributes: &Attributes) -> f64 {
        let p_tex = texture_space::texture_from_world(p, &attributes.frame());
        let tau = attributes.turbulence();
        let mut v = 0.0;
        for (j, &kind) in self.textures.iter().enumerate() {
            let w = self.texture_weight(attributes, j);
            if w != 0.0 {
                v += w * texture::value(kind, p_tex, tau, &self.params);
            }
        }
        v.clamp(0.0, 1.0)
    }

    /// Value and colour at a world point (no derivatives).
    pub fn evaluate(&self, p: DVec3, scratch: &mut Scratch) -> Evaluation {
        let attributes = self.attributes(p, scratch);
        self.finish(p, &attributes)
    }

    /// Value and colour at `p` from its interpolated attributes.
    fn finish(&self, p: DVec3, attributes: &Attributes) -> Evaluation {
        let value = self.value_at(p, attributes);
        Evaluation {
            value,
            colour: blend(attributes.colour1(), attributes.colour2(), value),
        }
    }

    /// Value, colour, phase and their world-frame gradients at `p`, through the whole TCF.
    pub fn evaluate_with_gradient(&self, p: DVec3, scratch: &mut Scratch) -> GradientEvaluation {
        let (attributes, gradients) = self.attributes_with_gradient(p, scratch);
        self.finish_with_gradient(p, &attributes, &gradients)
    }

    /// Value, colour, phase and gradients at `p` from its attributes and their gradients.
    fn finish_with_gradient(
        &self,
        p: DVec3,
        attributes: &Attributes,
        gradients: &AttributeGradients,
    ) -> GradientEvaluation {
        let attributes = *attributes;
        let frame = attributes.frame();
        let (p_tex, jacobian) =
            texture_space::texture_from_world_with_jacobian(p, &frame, &gradients.frame());
        let jt = jacobian.transpose();
        let tau = attributes.turbulence();
        let grad_tau = gradients.turbulence();
        let (mut value, mut value_gradient) = (0.0, DVec3::ZERO);
        let (mut phase_sum, mut phase_sum_gradient) = (0.0, DVec3::ZERO);
        let (mut phase_weight, mut phase_weight_gradient) = (0.0, DVec3::ZERO);
        for (j, &kind) in self.textures.iter().enumerate() {
            let w = self.texture_weight(&attributes, j);
            let grad_w = if self.textures.len() > 1 {
                gradients.rows[row::TEXTURES + j]
            } else {
                DVec3::ZERO
            };
            if w == 0.0 {
                continue;
            }
            let s = texture::sample(kind, p_tex, tau, &self.params);
            let g_value = jt * s.value_gradient + grad_tau * s.value_dtau;
            value += w * s.value;
            value_gradient += g_value * w + grad_w * s.value;
            if let Some(phi) = s.phase {
                let g_phase = jt * s.phase_gradient + grad_tau * s.phase_dtau;
                phase_sum += w * phi;
                phase_sum_gradient += g_phase * w + grad_w * phi;
                phase_weight += w;
                phase_weight_gradient += grad_w;
            }
        }
        let (phase, phase_gradient) = if phase_weight > 0.0 {
            let phi = phase_sum / phase_weight;
            (
                Some(phi),
                (phase_sum_gradient - phase_weight_gradient * phi) / phase_weight,
            )
        } else {
            (None, DVec3::ZERO)
        };
        let value = value.clamp(0.0, 1.0);
        // d colour / dP is available from `attributes_with_gradient` when needed.
        GradientEvaluation {
            value,
            colour: blend(attributes.colour1(), attributes.colour2(), value),
            value_gradient,
            phase,
            phase_gradient,
        }
    }
}

/// `(1 − v)·a + v·b` per channel.
pub fn blend(a: Rgb, b: Rgb, v: f64) -> Rgb {
    [0, 1, 2].map(|c| (1.0 - v) * a[c] + v * b[c])
}

/// Bump mapping (SPEC §3.5): the unit normal `n` bent along the surface gradient of v,
/// `n′ = normalise(n − strength · (∇v − (∇v·n) n))`. `strength` is a length in mesh units
/// (the height of the bumps per unit of v). `n` must be unit; the result is unit and
/// never degenerate, since the subtracted term is perpendicular to n.
pub fn bump_normal(n: DVec3, value_gradient: DVec3, strength: f64) -> DVec3 {
    let surface_gradient = value_gradient - n * value_gradient.dot(n);
    let bent = n - surface_gradient * strength;
    if bent.is_finite() {
        bent.normalize_or(n)
    } else {
        n
    }
}
