//! The TCF at one surface point as a function of its interpolated attributes, with the
//! derivatives the estimator needs: in closed form where the phase is a function of the
//! texture point alone ([`closed_form_phase`]; and the value always, [`local_value`]),
//! otherwise by nested forward-mode dual numbers: the inner dual carries ∂/∂P (so the
//! phase gradient ∇φ includes the attributes' own gradients ∇A, the weights' gradient),
//! the outer one ∂/∂A.
//!
//! A control point j enters only through `A = Σ_i w_i A_i` and `∇A = Σ_i ∇w_i A_i`, so
//! with these local derivatives
//! `∂φ/∂A_j = w_j ∂φ/∂A` and `∂∇φ/∂A_j = w_j ∂∇φ/∂A + ∇w_j ∂φ/∂A`
//! (∇φ is linear in ∇A with coefficients ∂φ/∂A).

use glam::{DMat3, DVec3};
use nalgebra::{Const, U1};
use num_dual::{Derivative, DualNum, DualSVec, DualSVec64};

use crate::tcf::{AttributeGradients, Attributes};
use crate::texture::generic::phase_and_value;
use crate::texture::{PatternParams, TextureKind};

/// Local attributes differentiated: offset T (3, mesh units), rotation r (3, radians),
/// scale s (3), turbulence τ (1).
pub const LOCAL: usize = 10;
/// First index of each local attribute.
pub mod index {
    /// Offset T.
    pub const OFFSET: usize = 0;
    /// Rotation angles.
    pub const ROTATION: usize = 3;
    /// Scales.
    pub const SCALE: usize = 6;
    /// Turbulence.
    pub const TURBULENCE: usize = 9;
}

type Inner = DualSVec64<3>;
type Outer = DualSVec<Inner, f64, LOCAL>;

/// The phase and value at a point with their derivatives.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LocalDerivatives {
    /// Phase φ (`None` without a vein texture).
    pub phase: Option<f64>,
    /// ∇φ, world frame, per mesh unit.
    pub phase_gradient: DVec3,
    /// ∂φ/∂A_a.
    pub dphase: [f64; LOCAL],
    /// ∂∇φ/∂A_a with ∇A held fixed.
    pub dphase_gradient: [DVec3; LOCAL],
    /// Value v.
    pub value: f64,
    /// ∂v/∂A_a.
    pub dvalue: [f64; LOCAL],
}

fn inner(value: f64, gradient: DVec3) -> Inner {
    Inner::new(
        value,
        Derivative::some(nalgebra::Vector3::new(gradient.x, gradient.y, gradient.z)),
    )
}

fn inner_parts(x: &Inner) -> (f64, DVec3) {
    let e = x.eps.unwrap_generic(Const::<3>, U1);
    (x.re, DVec3::new(e[0], e[1], e[2]))
}

/// The local attributes of the TCF's interpolated attributes and their gradients.
pub fn local_attributes(
    attributes: &Attributes,
    gradients: &AttributeGradients,
) -> ([f64; LOCAL], [DVec3; LOCAL]) {
    let frame = attributes.frame();
    let frame_gradient = gradients.frame();
    let values: [f64; LOCAL] = [
        frame.offset.x,
        frame.offset.y,
        frame.offset.z,
        frame.rotation.x,
        frame.rotation.y,
        frame.rotation.z,
        frame.scale.x,
        frame.scale.y,
        frame.scale.z,
        attributes.turbulence(),
    ];
    let row = |m: glam::DMat3, r: usize| m.row(r);
    let value_gradients: [DVec3; LOCAL] = [
        row(frame_gradient.offset, 0),
        row(frame_gradient.offset, 1),
        row(frame_gradient.offset, 2),
        row(frame_gradient.rotation, 0),
        row(frame_gradient.rotation, 1),
        row(frame_gradient.rotation, 2),
        row(frame_gradient.scale, 0),
        row(frame_gradient.scale, 1),
        row(frame_gradient.scale, 2),
        gradients.turbulence(),
    ];
    (values, value_gradients)
}

/// The texture ids at a point, each with its summed weight W (the weights of the control
/// points carrying it, SPEC §3.4) and W's world gradient, per mesh unit. A set of one id
/// has `[(id, 1, 0)]`.
pub type Blend<'a> = &'a [(TextureKind, f64, DVec3)];

/// Phase and value of the pattern at world point `point` with local attributes `a`, over
/// any dual-number type: `P′ = S⁻¹ Rᵀ (P − T)`, `R = Rz Ry Rx`. Several ids blend as the
/// TCF blends them: `v = Σ W_k v_k`, and `φ = Σ W_k φ_k / Σ W_k` over the ids with a
/// phase (`None` where none of them has weight).
fn texture_phase_value<D: DualNum<f64> + Copy>(
    textures: &[(TextureKind, D)],
    params: &PatternParams,
    point: [D; 3],
    a: &[D; LOCAL],
    turbulence_on: bool,
) -> (Option<D>, D) {
    let d = [0, 1, 2].map(|i| point[i] - a[index::OFFSET + i]);
    let (sx, cx) = a[index::ROTATION].sin_cos();
    let (sy, cy) = a[index::ROTATION + 1].sin_cos();
    let (sz, cz) = a[index::ROTATION + 2].sin_cos();
    // Columns of R (images of the world axes), as in `texture_space::rotation`.
    let c0 = [cz * cy, sz * cy, -sy];
    let c1 = [cz * sy * sx - sz * cx, sz * sy * sx + cz * cx, cy * sx];
    let c2 = [cz * sy * cx + sz * sx, sz * sy * cx - cz * sx, cy * cx];
    let dot = |c: &[D; 3]| c[0] * d[0] + c[1] * d[1] + c[2] * d[2];
    let texture_point = [
        dot(&c0) / a[index::SCALE],
        dot(&c1) / a[index::SCALE + 1],
        dot(&c2) / a[index::SCALE + 2],
    ];
    let tau = a[index::TURBULENCE];
    if let [(kind, _)] = textures {
        return phase_and_value(*kind, texture_point, tau, turbulence_on, params);
    }
    let mut value = D::from(0.0);
    let (mut phase_sum, mut phase_weight) = (D::from(0.0), D::from(0.0));
    for &(kind, w) in textures.iter().filter(|(_, w)| w.re() != 0.0) {
        let (phase, v) = phase_and_value(kind, texture_point, tau, turbulence_on, params);
        value += w * v;
        if let Some(phi) = phase {
            phase_sum += w * phi;
            phase_weight += w;
        }
    }
    let phase = (phase_weight.re() > 0.0).then(|| phase_sum / phase_weight);
    (phase, value)
}

/// The phase (`None` without a vein texture), its world gradient and the value at `p`,
/// without derivatives by the attributes: what a cost needs, at a tenth of the work. In
/// closed form where [`local_derivatives`] is.
pub fn local_values(
    blend: Blend,
    params: &PatternParams,
    p: DVec3,
    values: &[f64; LOCAL],
    value_gradients: &[DVec3; LOCAL],
    turbulence_on: bool,
) -> (Option<f64>, DVec3, f64) {
    if !turbulence_on && let [(kind, _, _)] = blend {
        let phase = closed_form_phase(*kind, p, values, value_gradients, false);
        let (value, _) = local_value(blend, params, p, values, false, false);
        return (phase.phase, phase.gradient, value);
    }
    dual_local_values(blend, params, p, values, value_gradients, turbulence_on)
}

/// [`local_values`] by the dual numbers, whatever the blend and turbulence.
fn dual_local_values(
    blend: Blend,
    params: &PatternParams,
    p: DVec3,
    values: &[f64; LOCAL],
    value_gradients: &[DVec3; LOCAL],
    turbulence_on: bool,
) -> (Option<f64>, DVec3, f64) {
    let a: [Inner; LOCAL] = std::array::from_fn(|i| inner(values[i], value_gradients[i]));
    let point: [Inner; 3] = [0, 1, 2].map(|i| Inner::from_re(p[i]).derivative(i));
    let textures = blend_weights(blend, inner);
    let (phase, value) =
        texture_phase_value(&textures[..blend.len()], params, point, &a, turbulence_on);
    match phase {
        Some(phase) => {
            let (phi, gradient) = inner_parts(&phase);
            (Some(phi), gradient, value.re)
        }
        None => (None, DVec3::ZERO, value.re),
    }
}

/// The blend's weights as dual numbers (constant in the attributes), into a fixed array
/// (no allocation per sample): the first `blend.len()` entries.
fn blend_weights<D: Copy + From<f64>>(
    blend: Blend,
    dual: impl Fn(f64, DVec3) -> D,
) -> [(TextureKind, D); TEXTURE_IDS] {
    let mut out = [(TextureKind::Sine, D::from(0.0)); TEXTURE_IDS];
    for (o, &(kind, w, g)) in out.iter_mut().zip(blend) {
        *o = (kind, dual(w, g));
    }
    out
}

/// Texture ids there are (the most a blend holds).
pub const TEXTURE_IDS: usize = TextureKind::ALL.len();

/// The local derivatives at world point `p`, from the local attributes there (`values`,
/// indexed by [`index`]) and their world gradients, with the texture ids blended there.
/// `turbulence_on`: evaluate the turbulence octaves (needed where τ ≠ 0 or τ is fitted).
/// In closed form where the phase is a function of the texture point alone (one texture
/// id, no turbulence: [`closed_form_phase`]), by the nested dual numbers otherwise.
pub fn local_derivatives(
    blend: Blend,
    params: &PatternParams,
    p: DVec3,
    values: &[f64; LOCAL],
    value_gradients: &[DVec3; LOCAL],
    turbulence_on: bool,
) -> LocalDerivatives {
    if !turbulence_on && let [(kind, _, _)] = blend {
        let phase = closed_form_phase(*kind, p, values, value_gradients, true);
        let (value, dvalue) = local_value(blend, params, p, values, false, true);
        return LocalDerivatives {
            phase: phase.phase,
            phase_gradient: phase.gradient,
            dphase: phase.dphase,
            dphase_gradient: phase.dgradient,
            value,
            dvalue,
        };
    }
    dual_local_derivatives(blend, params, p, values, value_gradients, turbulence_on)
}

/// [`local_derivatives`] by the nested dual numbers, whatever the blend and turbulence.
fn dual_local_derivatives(
    blend: Blend,
    params: &PatternParams,
    p: DVec3,
    values: &[f64; LOCAL],
    value_gradients: &[DVec3; LOCAL],
    turbulence_on: bool,
) -> LocalDerivatives {
    // A_a(P + δ) = A_a + ∇A_a · δ, seeded as outer variable a.
    let a: [Outer; LOCAL] =
        std::array::from_fn(|i| Outer::from_re(inner(values[i], value_gradients[i])).derivative(i));
    let point: [Outer; 3] = [0, 1, 2].map(|i| {
        let mut g = DVec3::ZERO;
        g[i] = 1.0;
        Outer::from_re(inner(p[i], g))
    });
    let textures = blend_weights(blend, |w, g| Outer::from_re(inner(w, g)));
    let (phase, value) =
        texture_phase_value(&textures[..blend.len()], params, point, &a, turbulence_on);
    let outer_parts = |x: &Outer| -> ((f64, DVec3), [(f64, DVec3); LOCAL]) {
        let e = x.eps.unwrap_generic(Const::<LOCAL>, U1);
        (
            inner_parts(&x.re),
            std::array::from_fn(|i| inner_parts(&e[i])),
        )
    };
    let ((v, _), dv) = outer_parts(&value);
    let mut out = LocalDerivatives {
        phase: None,
        phase_gradient: DVec3::ZERO,
        dphase: [0.0; LOCAL],
        dphase_gradient: [DVec3::ZERO; LOCAL],
        value: v,
        dvalue: dv.map(|(d, _)| d),
    };
    if let Some(phase) = phase {
        let ((phi, gradient), d) = outer_parts(&phase);
        out.phase = Some(phi);
        out.phase_gradient = gradient;
        out.dphase = d.map(|(x, _)| x);
        out.dphase_gradient = d.map(|(_, g)| g);
    }
    out
}

/// The phase at a point and its derivatives, from [`closed_form_phase`].
#[derive(Debug, Clone, Copy)]
pub struct PhaseDerivatives {
    /// Phase φ (`None` for a texture without veins).
    pub phase: Option<f64>,
    /// ∇φ, world frame, per mesh unit (the attributes' gradients included).
    pub gradient: DVec3,
    /// ∂φ/∂A_a.
    pub dphase: [f64; LOCAL],
    /// ∂∇φ/∂A_a with ∇A held fixed.
    pub dgradient: [DVec3; LOCAL],
}

/// An axis rotation's matrix (`order` 0) or its first or second derivative by its angle,
/// from the angle's sine and cosine: d sin = cos, d cos = −sin, the axis's own entry 1 → 0.
fn axis_matrix(axis: usize, sin: f64, cos: f64, order: usize) -> DMat3 {
    let (s, c, one) = match order {
        0 => (sin, cos, 1.0),
        1 => (cos, -sin, 0.0),
        _ => (-sin, -cos, 0.0),
    };
    match axis {
        0 => DMat3::from_cols(
            DVec3::new(one, 0.0, 0.0),
            DVec3::new(0.0, c, s),
            DVec3::new(0.0, -s, c),
        ),
        1 => DMat3::from_cols(
            DVec3::new(c, 0.0, -s),
            DVec3::new(0.0, one, 0.0),
            DVec3::new(s, 0.0, c),
        ),
        _ => DMat3::from_cols(
            DVec3::new(c, s, 0.0),
            DVec3::new(-s, c, 0.0),
            DVec3::new(0.0, 0.0, one),
        ),
    }
}

/// The phase at world point `p` of a texture of kind `kind` without turbulence, and its
/// derivatives, in closed form: what [`local_derivatives`]' dual numbers give there, to
/// rounding (all derivatives zero unless `with_derivatives`; ∇φ always).
///
/// With `q_i = c_i · (P − T) / s_i` (`c_i` the columns of `R = Rz Ry Rx`), the phase is
/// `Φ(q)`: `q_0` for the sine, stripes and marble, `√(q_0² + q_2²)` for wood (0 with no
/// derivative on its axis). With `Q_ia = ∂q_i/∂A_a` and `G_i = c_i / s_i + Σ_a Q_ia ∇A_a`
/// (q_i's total gradient): `∇φ = Σ_i Φ_i G_i`, `∂φ/∂A_a = Σ_i Φ_i Q_ia` and
/// `∂∇φ/∂A_a = Σ_ij Φ_ij Q_ja G_i + Σ_i Φ_i (∂(c_i/s_i)/∂A_a + Σ_b ∂²q_i/∂A_a∂A_b ∇A_b)`.
/// τ does not enter without turbulence, so its derivatives are zero.
pub fn closed_form_phase(
    kind: TextureKind,
    p: DVec3,
    values: &[f64; LOCAL],
    value_gradients: &[DVec3; LOCAL],
    with_derivatives: bool,
) -> PhaseDerivatives {
    use index::{OFFSET, ROTATION, SCALE};
    let mut out = PhaseDerivatives {
        phase: None,
        gradient: DVec3::ZERO,
        dphase: [0.0; LOCAL],
        dgradient: [DVec3::ZERO; LOCAL],
    };
    if kind == TextureKind::Checker {
        return out;
    }
    let a = values;
    let d = p - DVec3::new(a[OFFSET], a[OFFSET + 1], a[OFFSET + 2]);
    let trig = [0, 1, 2].map(|k| a[ROTATION + k].sin_cos());
    let (sx, cx) = trig[0];
    let (sy, cy) = trig[1];
    let (sz, cz) = trig[2];
    // Columns of R, in `texture_phase_value`'s order of operations.
    let c = [
        DVec3::new(cz * cy, sz * cy, -sy),
        DVec3::new(cz * sy * sx - sz * cx, sz * sy * sx + cz * cx, cy * sx),
        DVec3::new(cz * sy * cx + sz * sx, sz * sy * cx - cz * sx, cy * cx),
    ];
    let s = [a[SCALE], a[SCALE + 1], a[SCALE + 2]];
    let dot = |c: DVec3| c.x * d.x + c.y * d.y + c.z * d.z;
    let q = [dot(c[0]) / s[0], dot(c[1]) / s[1], dot(c[2]) / s[2]];
    // Φ, its gradient by q and its Hessian.
    let (phi, phi_q, phi_qq) = match kind {
        TextureKind::Wood => {
            let r2 = q[0] * q[0] + q[2] * q[2];
            if r2 > 0.0 {
                let r = r2.sqrt();
                let n = [q[0] / r, q[2] / r];
                let hessian = [
                    [(1.0 - n[0] * n[0]) / r, 0.0, -n[0] * n[1] / r],
                    [0.0; 3],
                    [-n[0] * n[1] / r, 0.0, (1.0 - n[1] * n[1]) / r],
                ];
                (r, [n[0], 0.0, n[1]], hessian)
            } else {
                (0.0, [0.0; 3], [[0.0; 3]; 3])
            }
        }
        _ => (q[0], [1.0, 0.0, 0.0], [[0.0; 3]; 3]),
    };
    out.phase = Some(phi);
    // ∂R/∂r_k and ∂²R/∂r_k∂r_l, R = Z Y X.
    let factors = |orders: [usize; 3]| {
        let m = |axis: usize| axis_matrix(axis, trig[axis].0, trig[axis].1, orders[axis]);
        m(2) * m(1) * m(0)
    };
    let unit = |k: usize| std::array::from_fn::<usize, 3, _>(|axis| usize::from(axis == k));
    let dr: [DMat3; 3] = std::array::from_fn(|k| factors(unit(k)));
    // (∂c_i/∂r_k) · (P − T), by angle k and column i.
    let turned: [[f64; 3]; 3] =
        std::array::from_fn(|k| std::array::from_fn(|i| dr[k].col(i).dot(d)));
    // ∂q_i/∂A_a (τ: 0).
    let dq = |i: usize, a: usize| -> f64 {
        match a {
            0..=2 => -c[i][a] / s[i],
            3..=5 => turned[a - ROTATION][i] / s[i],
            6..=8 if a - SCALE == i => -q[i] / s[i],
            _ => 0.0,
        }
    };
    let big_q: [[f64; LOCAL]; 3] = std::array::from_fn(|i| std::array::from_fn(|a| dq(i, a)));
    let g: [DVec3; 3] = std::array::from_fn(|i| {
        (0..LOCAL).fold(c[i] / s[i], |sum, a| sum + value_gradients[a] * big_q[i][a])
    });
    out.gradient = (0..3).fold(DVec3::ZERO, |sum, i| sum + g[i] * phi_q[i]);
    if !with_derivatives {
        return out;
    }
    // (∂²c_i/∂r_k∂r_l) · (P − T) for k ≤ l, by angles and column (the rest unused).
    let mut turned_twice = [[[0.0; 3]; 3]; 3];
    for (k, by_k) in turned_twice.iter_mut().enumerate() {
        for (l, by_kl) in by_k.iter_mut().enumerate().skip(k) {
            let mut orders = unit(k);
            orders[l] += 1;
            let m = factors(orders);
            *by_kl = std::array::from_fn(|i| m.col(i).dot(d));
        }
    }
    // ∂²q_i/∂A_a∂A_b, symmetric (τ: 0).
    let ddq = |i: usize, a: usize, b: usize| -> f64 {
        let (a, b) = (a.min(b), a.max(b));
        let si2 = s[i] * s[i];
        match (a, b) {
            (0..=2, 3..=5) => -dr[b - ROTATION].col(i)[a] / s[i],
            (0..=2, 6..=8) if b - SCALE == i => c[i][a] / si2,
            (3..=5, 3..=5) => turned_twice[a - ROTATION][b - ROTATION][i] / s[i],
            (3..=5, 6..=8) if b - SCALE == i => -turned[a - ROTATION][i] / si2,
            (6..=8, 6..=8) if a - SCALE == i && b - SCALE == i => 2.0 * q[i] / si2,
            _ => 0.0,
        }
    };
    for a in 0..LOCAL {
        out.dphase[a] = (0..3).map(|i| phi_q[i] * big_q[i][a]).sum();
        let mut dgradient = DVec3::ZERO;
        for i in 0..3 {
            let curvature: f64 = (0..3).map(|j| phi_qq[i][j] * big_q[j][a]).sum();
            dgradient += g[i] * curvature;
            if phi_q[i] == 0.0 {
                continue;
            }
            // ∂(c_i / s_i)/∂A_a.
            let direct = match a {
                3..=5 => dr[a - ROTATION].col(i) / s[i],
                6..=8 if a - SCALE == i => -c[i] / (s[i] * s[i]),
                _ => DVec3::ZERO,
            };
            let through = (0..LOCAL).fold(direct, |sum, b| sum + value_gradients[b] * ddq(i, a, b));
            dgradient += through * phi_q[i];
        }
        out.dgradient[a] = dgradient;
    }
    out
}

/// The value at world point `p` and its derivatives by the local attributes (`values`,
/// indexed by [`index`]), in closed form: all a pixel's colour needs, without the phase
/// or any gradient across the surface, so without dual numbers. `P′ = S⁻¹ Rᵀ (P − T)`
/// with `q_i = c_i · (P − T) / s_i` (`c_i` the columns of R), so by the pattern's
/// `∂v/∂P′` ([`crate::texture::sample`]): `∂v/∂T = −Σ_i ∂v/∂q_i c_i / s_i`,
/// `∂v/∂s_i = −∂v/∂q_i q_i / s_i` and `∂v/∂r_k = Σ_i ∂v/∂q_i (∂c_i/∂r_k · (P − T)) / s_i`.
/// The derivatives are zero unless `with_derivatives` (a cost needs the value alone).
/// Agrees with [`local_derivatives`]' value and `dvalue` to rounding.
pub fn local_value(
    blend: Blend,
    params: &PatternParams,
    p: DVec3,
    values: &[f64; LOCAL],
    turbulence_on: bool,
    with_derivatives: bool,
) -> (f64, [f64; LOCAL]) {
    let a = values;
    let d = p - DVec3::new(a[index::OFFSET], a[index::OFFSET + 1], a[index::OFFSET + 2]);
    let (sx, cx) = a[index::ROTATION].sin_cos();
    let (sy, cy) = a[index::ROTATION + 1].sin_cos();
    let (sz, cz) = a[index::ROTATION + 2].sin_cos();
    // Columns of R, in `texture_phase_value`'s order of operations.
    let c = [
        DVec3::new(cz * cy, sz * cy, -sy),
        DVec3::new(cz * sy * sx - sz * cx, sz * sy * sx + cz * cx, cy * sx),
        DVec3::new(cz * sy * cx + sz * sx, sz * sy * cx - cz * sx, cy * cx),
    ];
    let s = [a[index::SCALE], a[index::SCALE + 1], a[index::SCALE + 2]];
    let dot = |c: DVec3| c.x * d.x + c.y * d.y + c.z * d.z;
    let q = DVec3::new(dot(c[0]) / s[0], dot(c[1]) / s[1], dot(c[2]) / s[2]);
    // Without the octaves τ neither moves nor is seen (as `phase_and_value` has it).
    let tau = if turbulence_on {
        a[index::TURBULENCE]
    } else {
        0.0
    };
    let octaves = if turbulence_on { params.octaves } else { 0 };
    let pattern = PatternParams { octaves, ..*params };
    let one = |kind: TextureKind| {
        if with_derivatives {
            let s = crate::texture::sample(kind, q, tau, &pattern);
            (s.value, s.value_gradient, s.value_dtau)
        } else {
            (
                crate::texture::value(kind, q, tau, &pattern),
                DVec3::ZERO,
                0.0,
            )
        }
    };
    let (value, dq, dtau) = if let [(kind, _, _)] = blend {
        one(*kind)
    } else {
        let mut sum = (0.0, DVec3::ZERO, 0.0);
        for &(kind, w, _) in blend.iter().filter(|(_, w, _)| *w != 0.0) {
            let (v, g, t) = one(kind);
            sum = (sum.0 + w * v, sum.1 + g * w, sum.2 + w * t);
        }
        sum
    };
    let mut derivatives = [0.0; LOCAL];
    if !with_derivatives {
        return (value, derivatives);
    }
    // ∂v/∂q_i / s_i, the weight of column i.
    let k = [dq.x / s[0], dq.y / s[1], dq.z / s[2]];
    let offset = -(c[0] * k[0] + c[1] * k[1] + c[2] * k[2]);
    // ∂c_i/∂r_x, ∂c_i/∂r_y, ∂c_i/∂r_z (c_0 does not turn about x).
    let by_x = [DVec3::ZERO, c[2], -c[1]];
    let by_y = [
        DVec3::new(-cz * sy, -sz * sy, -cy),
        DVec3::new(cz * cy * sx, sz * cy * sx, -sy * sx),
        DVec3::new(cz * cy * cx, sz * cy * cx, -sy * cx),
    ];
    let by_z = c.map(|c| DVec3::new(-c.y, c.x, 0.0));
    let turn = |by: &[DVec3; 3]| (0..3).map(|i| k[i] * by[i].dot(d)).sum::<f64>();
    derivatives[index::OFFSET..index::OFFSET + 3].copy_from_slice(&offset.to_array());
    derivatives[index::ROTATION] = turn(&by_x);
    derivatives[index::ROTATION + 1] = turn(&by_y);
    derivatives[index::ROTATION + 2] = turn(&by_z);
    for i in 0..3 {
        derivatives[index::SCALE + i] = -k[i] * [q.x, q.y, q.z][i];
    }
    derivatives[index::TURBULENCE] = dtau;
    (value, derivatives)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::tcf::{ControlSet, Scratch, Tcf};

    const MARBLE: Blend = &[(TextureKind::Marble, 1.0, DVec3::ZERO)];

    fn set(json: &str) -> (ControlSet, Tcf) {
        let set = ControlSet::from_json(json, std::path::Path::new("c.json")).unwrap();
        let tcf = Tcf::new(&set, PatternParams::default());
        (set, tcf)
    }

    const SET: &str = r#"{"order": 2, "control_points": [
      {"position": [0, 0, 0], "texture": "marble", "rotation": [10, 20, 30], "scale": [0.7, 1.2, 0.9], "turbulence": 0.3, "offset": [0.1, 0, 0]},
      {"position": [2, 1, 0], "texture": "marble", "rotation": [-20, 50, 100], "scale": [0.5, 0.8, 1.1], "turbulence": 0.1},
      {"position": [0, 2, 1], "texture": "marble", "rotation": [0, -30, 400], "scale": [1.1, 0.6, 0.7], "turbulence": 0.5}]}"#;

    #[test]
    fn phase_value_and_gradient_match_the_tcf() {
        let (_, tcf) = set(SET);
        let mut scratch = Scratch::default();
        for p in [DVec3::new(0.5, 0.7, 0.2), DVec3::new(1.5, -0.3, 0.9)] {
            let e = tcf.evaluate_with_gradient(p, &mut scratch);
            let (a, g) = tcf.attributes_with_gradient(p, &mut scratch);
            let (a, g) = local_attributes(&a, &g);
            let l = local_derivatives(MARBLE, tcf.params(), p, &a, &g, true);
            assert!((l.phase.unwrap() - e.phase.unwrap()).abs() < 1e-12);
            assert!((l.value - e.value).abs() < 1e-12);
            assert!((l.phase_gradient - e.phase_gradient).length() < 1e-9);
            let (phase, gradient, value) = local_values(MARBLE, tcf.params(), p, &a, &g, true);
            assert_eq!(phase, l.phase);
            assert!(
                (gradient - l.phase_gradient).length() < 1e-12 && (value - l.value).abs() < 1e-15
            );
        }
    }

    #[test]
    fn derivatives_by_control_point_match_central_differences() {
        // Perturb control point 1's attributes in the file and compare the chain
        // w_j ∂φ/∂A (+ ∇w_j ∂φ/∂A for ∇φ) with central differences of the whole TCF.
        let (base, tcf) = set(SET);
        let p = DVec3::new(0.8, 0.9, 0.3);
        let mut scratch = Scratch::default();
        let (a, g) = tcf.attributes_with_gradient(p, &mut scratch);
        let (a, g) = local_attributes(&a, &g);
        let l = local_derivatives(MARBLE, tcf.params(), p, &a, &g, true);
        // The scratch holds the weights and their gradients of that evaluation.
        let (w, grad_w) = (scratch.weights()[1], scratch.weight_gradient(1));
        let h = 1e-6;
        let perturbed = |field: usize, component: usize, delta: f64| {
            let mut s = base.clone();
            let cp = &mut s.control_points[1];
            match field {
                0 => cp.offset[component] += delta,
                1 => cp.rotation[component] += delta.to_degrees(),
                2 => cp.scale[component] += delta,
                _ => cp.turbulence += delta,
            }
            let t = Tcf::new(&s, PatternParams::default());
            let e = t.evaluate_with_gradient(p, &mut Scratch::default());
            (e.phase.unwrap(), e.phase_gradient)
        };
        for a_index in 0..LOCAL {
            let (field, component) = (a_index / 3, a_index % 3);
            let (plus, minus) = (
                perturbed(field, component, h),
                perturbed(field, component, -h),
            );
            let fd_phase = (plus.0 - minus.0) / (2.0 * h);
            let fd_gradient = (plus.1 - minus.1) / (2.0 * h);
            let chain_phase = w * l.dphase[a_index];
            let chain_gradient = l.dphase_gradient[a_index] * w + grad_w * l.dphase[a_index];
            assert!(
                (chain_phase - fd_phase).abs() < 1e-6 * (1.0 + fd_phase.abs()),
                "A{a_index}: {chain_phase} vs {fd_phase}"
            );
            assert!(
                (chain_gradient - fd_gradient).length() < 1e-5 * (1.0 + fd_gradient.length()),
                "A{a_index}: {chain_gradient} vs {fd_gradient}"
            );
        }
    }

    #[test]
    fn the_closed_form_value_agrees_with_the_dual_numbers() {
        // Every texture alone and blended, turbulence on and off, attributes from far off
        // the origin to small scales and whole turns: the value and its derivatives by
        // every local attribute agree with the nested dual numbers' to 1e-12 of the largest
        // or of 1 (1e-11 with turbulence).
        use crate::random::uniform;
        let params = PatternParams::default();
        let kinds = TextureKind::ALL;
        let mut blends: Vec<Vec<(TextureKind, f64, DVec3)>> =
            kinds.iter().map(|&k| vec![(k, 1.0, DVec3::ZERO)]).collect();
        blends.push(vec![
            (TextureKind::Marble, 0.7, DVec3::new(0.2, -0.1, 0.3)),
            (TextureKind::Wood, 0.3, DVec3::new(-0.2, 0.1, -0.3)),
        ]);
        blends.push(vec![
            (TextureKind::Sine, 0.0, DVec3::ZERO),
            (TextureKind::Stripes, 1.0, DVec3::ZERO),
        ]);
        let mut checked = 0;
        for (b, blend) in blends.iter().enumerate() {
            for trial in 0..200u64 {
                let u = |k: u64| uniform(7, b as u64 * 1000 + trial, k);
                let magnitude = [1e-3, 1.0, 1e3][(trial % 3) as usize];
                let p = DVec3::new(u(0) - 0.5, u(1) - 0.5, u(2) - 0.5) * magnitude * 4.0;
                let mut a = [0.0; LOCAL];
                for i in 0..3 {
                    a[index::OFFSET + i] = (u(3 + i as u64) - 0.5) * magnitude;
                    a[index::ROTATION + i] = (u(6 + i as u64) - 0.5) * 4.0 * std::f64::consts::PI;
                    a[index::SCALE + i] = magnitude * (0.05 + u(9 + i as u64));
                }
                a[index::TURBULENCE] = if trial % 5 == 0 { 0.0 } else { u(12) };
                let gradients = [DVec3::new(0.1, 0.2, -0.3); LOCAL];
                for turbulence_on in [false, true] {
                    let dual = local_derivatives(blend, &params, p, &a, &gradients, turbulence_on);
                    let (value, dvalue) = local_value(blend, &params, p, &a, turbulence_on, true);
                    let (alone, none) = local_value(blend, &params, p, &a, turbulence_on, false);
                    assert_eq!(alone, value);
                    assert_eq!(none, [0.0; LOCAL]);
                    assert!((value - dual.value).abs() <= 1e-12, "{blend:?} {p} {a:?}");
                    let size = dual.dvalue.iter().fold(1.0f64, |m, d| m.max(d.abs()));
                    // The noise's gradient sums terms of both signs at up to 2⁵ times the
                    // texture's frequency, and the dual numbers sum them with the chain's
                    // factors inside: their rounding differs by more there.
                    let tolerance = if turbulence_on { 1e-11 } else { 1e-12 };
                    for (m, (closed, dual)) in dvalue.iter().zip(&dual.dvalue).enumerate() {
                        assert!(
                            (closed - dual).abs() <= tolerance * size,
                            "{blend:?} A{m}: {closed} vs {dual} at {p} {a:?}"
                        );
                    }
                    checked += 1;
                }
            }
        }
        assert_eq!(checked, blends.len() * 400);
    }

    #[test]
    fn the_closed_form_phase_agrees_with_the_dual_numbers() {
        // Every texture alone without turbulence, attributes from far off the origin to
        // small scales and whole turns, the attributes' gradients from none to steep: the
        // phase, its gradient and their derivatives by every local attribute agree with
        // the nested dual numbers' to 1e-12 of the largest of each (or of 1), on and off
        // wood's axis.
        use crate::random::uniform;
        let params = PatternParams::default();
        let mut checked = 0;
        for (b, &kind) in TextureKind::ALL.iter().enumerate() {
            let blend = [(kind, 1.0, DVec3::ZERO)];
            for trial in 0..300u64 {
                let u = |k: u64| uniform(11, b as u64 * 1000 + trial, k);
                let magnitude = [1e-3, 1.0, 1e3][(trial % 3) as usize];
                let mut p = DVec3::new(u(0) - 0.5, u(1) - 0.5, u(2) - 0.5) * magnitude * 4.0;
                let mut a = [0.0; LOCAL];
                for i in 0..3 {
                    a[index::OFFSET + i] = (u(3 + i as u64) - 0.5) * magnitude;
                    a[index::ROTATION + i] = (u(6 + i as u64) - 0.5) * 4.0 * std::f64::consts::PI;
                    a[index::SCALE + i] = magnitude * (0.05 + u(9 + i as u64));
                }
                a[index::TURBULENCE] = u(12);
                if trial % 7 == 0 {
                    // On the attributes' own origin: wood's axis.
                    p = DVec3::new(a[0], a[1], a[2]);
                }
                let steepness = [0.0, 0.3, 30.0][(trial % 3) as usize];
                let gradients: [DVec3; LOCAL] = std::array::from_fn(|m| {
                    let v = |k: u64| uniform(13, trial * 100 + m as u64, k) - 0.5;
                    DVec3::new(v(0), v(1), v(2)) * steepness
                });
                let dual = dual_local_derivatives(&blend, &params, p, &a, &gradients, false);
                let closed = local_derivatives(&blend, &params, p, &a, &gradients, false);
                let (phase, gradient, value) =
                    local_values(&blend, &params, p, &a, &gradients, false);
                assert_eq!(
                    (phase, gradient, value),
                    (closed.phase, closed.phase_gradient, closed.value)
                );
                let (dual_phase, dual_gradient, _) =
                    dual_local_values(&blend, &params, p, &a, &gradients, false);
                assert_eq!(dual_phase, dual.phase);
                assert!(
                    (dual_gradient - dual.phase_gradient).length()
                        <= 1e-12 * dual_gradient.length().max(1.0)
                );
                let Some(phi) = dual.phase else {
                    assert_eq!(closed.phase, None, "{kind:?}");
                    continue;
                };
                let near = |x: f64, y: f64, size: f64| (x - y).abs() <= 1e-12 * size.max(1.0);
                assert!(
                    near(closed.phase.unwrap(), phi, phi.abs()),
                    "{kind:?} {p} {a:?}"
                );
                let size = dual.phase_gradient.length();
                assert!(
                    (closed.phase_gradient - dual.phase_gradient).length() <= 1e-12 * size.max(1.0),
                    "{kind:?}: {} vs {} at {p} {a:?}",
                    closed.phase_gradient,
                    dual.phase_gradient
                );
                let size = dual.dphase.iter().fold(0.0f64, |m, d| m.max(d.abs()));
                for (m, (x, y)) in closed.dphase.iter().zip(&dual.dphase).enumerate() {
                    assert!(
                        near(*x, *y, size),
                        "{kind:?} ∂φ/∂A{m}: {x} vs {y} at {p} {a:?}"
                    );
                }
                let size = dual
                    .dphase_gradient
                    .iter()
                    .fold(0.0f64, |m, d| m.max(d.length()));
                for (m, (x, y)) in closed
                    .dphase_gradient
                    .iter()
                    .zip(&dual.dphase_gradient)
                    .enumerate()
                {
                    assert!(
                        (*x - *y).length() <= 1e-12 * size.max(1.0),
                        "{kind:?} ∂∇φ/∂A{m}: {x} vs {y} at {p} {a:?}"
                    );
                }
                assert!(near(closed.value, dual.value, 1.0));
                checked += 1;
            }
        }
        // Every vein texture's trials (the checker has no phase).
        assert_eq!(checked, (TextureKind::ALL.len() - 1) * 300);
    }
}
