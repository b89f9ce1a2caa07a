//! Where each control point's fitted fields sit in the parameter vector, and the texture
//! ids the problem blends.

use glam::DVec3;
use nalgebra::DVector;

use crate::project::FitField;
use crate::tcf::ControlSet;
use crate::texture::TextureKind;

use super::{GEOMETRIC_FIELDS, POSITION, SCALE_RANGE};
use crate::fit::local::{LOCAL, TEXTURE_IDS, index};
use crate::fit::weights::Row;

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
    pub(super) fn blend(
        &self,
        row: Row,
        held: bool,
    ) -> ([(TextureKind, f64, DVec3); TEXTURE_IDS], usize) {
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
    /// Whether the scales along the veins (y′ and z′, left out of `locals`) follow the
    /// scale across them: its parameter `ln s_x` moves all three, their ratios held at
    /// the base set's.
    scales_follow: bool,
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
            scales_follow: false,
        }
    }

    /// The layout of `fields` for the texture ids `ids`: the scales along the veins are
    /// not parameters of their own, for the veins do not show them: y′ and z′ of the
    /// planar textures (sine, marble, stripes: the phase grows along x′ alone) and y′ of
    /// wood (the axis its rings turn about); with several ids, the scales none of them
    /// shows. Turbulence sees them faintly, through the noise alone, and a scale seen that
    /// faintly drifts without bound in a fit. Where every id is planar they follow the
    /// scale across the veins, in the ratio the start gave them (a marble's noise is as
    /// coarse along its veins as across them, unless the start says otherwise); wood's is
    /// held at its start.
    pub fn for_textures(fields: &[FitField], points: usize, ids: &[TextureKind]) -> Self {
        let mut layout = Self::new(fields, points);
        let planar = |kind: &TextureKind| {
            matches!(
                kind,
                TextureKind::Sine | TextureKind::Marble | TextureKind::Stripes
            )
        };
        let along_veins = |kind: &TextureKind, axis: usize| match kind {
            k if planar(k) => axis != 0,
            TextureKind::Wood => axis == 1,
            _ => false,
        };
        layout.locals.retain(|&l| {
            !(field_of(l) == FitField::Scale && ids.iter().all(|k| along_veins(k, l % 3)))
        });
        layout.scales_follow =
            !ids.is_empty() && ids.iter().all(planar) && layout.locals.contains(&index::SCALE);
        layout
    }

    /// The derivative of a quantity with respect to parameter `k` of a control point with
    /// attributes `attributes`, from its derivatives `d` with respect to every local
    /// attribute and the point's `∂A/∂θ` of that parameter, `factor`
    /// ([`point_attributes`]). A scale the others follow moves them too: `∂s_c/∂ln s_x =
    /// s_c` for all three.
    pub(super) fn chain<T>(
        &self,
        k: usize,
        attributes: &[f64; LOCAL],
        factor: f64,
        d: &[T; LOCAL],
    ) -> T
    where
        T: Copy + std::ops::Mul<f64, Output = T> + std::ops::Add<Output = T>,
    {
        let local = self.locals[k];
        if self.scales_follow && local == index::SCALE {
            (1..3).fold(d[local] * factor, |sum, c| {
                sum + d[local + c] * attributes[local + c]
            })
        } else {
            d[local] * factor
        }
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
                let within_range = |ln_scale: f64| {
                    ln_scale
                        .clamp(ln_radius - ln_range, ln_radius + ln_range)
                        .exp()
                };
                match field {
                    FitField::Scale => {
                        let scale = within_range(v);
                        if self.scales_follow && c == 0 {
                            let ln_step = scale.ln() - p.scale[0].ln();
                            for along in 1..3 {
                                p.scale[along] = within_range(p.scale[along].ln() + ln_step);
                            }
                        }
                        p.scale[c] = scale;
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
pub(super) fn point_attributes(set: &ControlSet, layout: &Layout) -> (Vec<[f64; LOCAL]>, Vec<f64>) {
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
