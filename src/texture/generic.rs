//! The patterns of SPEC §4 over any dual-number type, for derivatives the estimator needs
//! with respect to the texture-space point, the turbulence and, through them, the control
//! points (forward-mode automatic differentiation with `num_dual`). Values agree with the
//! f64 functions of [`super`] to rounding; lattice cells and floors are taken on the real
//! part, where the derivative of `floor` is 0.

use num_dual::DualNum;

use super::noise::{GRADIENTS, corner_hashes};
use super::{PatternParams, TextureKind};

/// 2π.
const TAU: f64 = std::f64::consts::TAU;

/// Perlin's fade curve.
fn fade<D: DualNum<f64> + Copy>(t: D) -> D {
    t * t * t * (t * (t * 6.0 - 15.0) + 10.0)
}

fn lerp<D: DualNum<f64> + Copy>(t: D, a: D, b: D) -> D {
    a + t * (b - a)
}

fn grad<D: DualNum<f64> + Copy>(hash: usize, x: D, y: D, z: D) -> D {
    let g = GRADIENTS[hash & 15];
    x * g[0] + y * g[1] + z * g[2]
}

/// Improved noise at `p`.
pub fn noise<D: DualNum<f64> + Copy>(p: [D; 3]) -> D {
    let cell = |x: D| {
        let floor = x.re().floor();
        ((floor as i64 & 255) as usize, x - floor)
    };
    let (xi, x) = cell(p[0]);
    let (yi, y) = cell(p[1]);
    let (zi, z) = cell(p[2]);
    let (u, v, w) = (fade(x), fade(y), fade(z));
    let h = corner_hashes(xi, yi, zi);
    let one = 1.0;
    lerp(
        w,
        lerp(
            v,
            lerp(u, grad(h[0], x, y, z), grad(h[1], x - one, y, z)),
            lerp(
                u,
                grad(h[2], x, y - one, z),
                grad(h[3], x - one, y - one, z),
            ),
        ),
        lerp(
            v,
            lerp(
                u,
                grad(h[4], x, y, z - one),
                grad(h[5], x - one, y, z - one),
            ),
            lerp(
                u,
                grad(h[6], x, y - one, z - one),
                grad(h[7], x - one, y - one, z - one),
            ),
        ),
    )
}

/// Turbulence `Σ_{o<octaves} 2^(−o) |noise(2^o q)|`; `|·|` at exactly 0 takes the
/// subgradient 0.
pub fn turbulence<D: DualNum<f64> + Copy>(q: [D; 3], octaves: u32) -> D {
    let mut sum = D::zero();
    let mut frequency = 1.0;
    for _ in 0..octaves {
        let n = noise(q.map(|c| c * frequency));
        let magnitude = if n.re() > 0.0 {
            n
        } else if n.re() < 0.0 {
            -n
        } else {
            D::zero()
        };
        sum += magnitude / frequency;
        frequency *= 2.0;
    }
    sum
}

/// Hermite smoothstep from 0 at `edge0` to 1 at `edge1` (a hard step at zero width).
fn smoothstep<D: DualNum<f64> + Copy>(edge0: f64, edge1: f64, x: D) -> D {
    let width = edge1 - edge0;
    if width <= 0.0 {
        return D::from(if x.re() >= edge0 { 1.0 } else { 0.0 });
    }
    let t = (x - edge0) / width;
    if t.re() <= 0.0 {
        D::zero()
    } else if t.re() >= 1.0 {
        D::one()
    } else {
        t * t * (-t * 2.0 + 3.0)
    }
}

/// The phase φ and value v of a pattern at texture-space point `p` with turbulence `tau`
/// (`turbulence`: whether to evaluate the octaves at all); no phase for checker.
pub fn phase_and_value<D: DualNum<f64> + Copy>(
    kind: TextureKind,
    p: [D; 3],
    tau: D,
    turbulence_on: bool,
    params: &PatternParams,
) -> (Option<D>, D) {
    let turb = || {
        if turbulence_on {
            tau * turbulence(p, params.octaves)
        } else {
            D::zero()
        }
    };
    let sine_value = |phi: D| ((phi * TAU).sin() + 1.0) * 0.5;
    match kind {
        TextureKind::Sine => (Some(p[0]), sine_value(p[0])),
        TextureKind::Marble => {
            let phi = p[0] + turb();
            (Some(phi), sine_value(phi))
        }
        TextureKind::Wood => {
            let r2 = p[0] * p[0] + p[2] * p[2];
            // On the axis the radius has no derivative; 0 is used, as in the f64 code.
            let r = if r2.re() > 0.0 { r2.sqrt() } else { D::zero() };
            let phi = r + turb();
            let floor = phi.re().floor();
            (Some(phi), phi - floor)
        }
        TextureKind::Stripes => {
            let x = p[0];
            let shifted = x - params.stripe_crest();
            let offset = shifted - (shifted.re() + 0.5).floor();
            let distance = if offset.re() < 0.0 { -offset } else { offset };
            let half = 0.5 * params.stripe_duty;
            let e = params.stripe_half_edge();
            (Some(x), D::one() - smoothstep(half - e, half + e, distance))
        }
        TextureKind::Checker => {
            let re = p.map(|c| c.re());
            let sum = (2.0 * re[0]).floor() + (2.0 * re[1]).floor() + (2.0 * re[2]).floor();
            (None, D::from(sum.rem_euclid(2.0)))
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use glam::DVec3;
    use num_dual::DualSVec64;

    #[test]
    fn values_match_the_f64_patterns_and_derivatives_match_them_too() {
        let params = PatternParams::default();
        let points = [
            DVec3::new(0.3, -1.7, 2.2),
            DVec3::new(3.5, 42.0, 7.0),
            DVec3::new(-0.45, 0.8, -2.6),
        ];
        for kind in [
            TextureKind::Sine,
            TextureKind::Marble,
            TextureKind::Wood,
            TextureKind::Stripes,
            TextureKind::Checker,
        ] {
            for p in points {
                let tau = 0.4;
                let s = super::super::sample(kind, p, tau, &params);
                let dual: [DualSVec64<4>; 3] =
                    [0, 1, 2].map(|i| DualSVec64::from_re(p[i]).derivative(i));
                let t = DualSVec64::<4>::from_re(tau).derivative(3);
                let (phase, value) = phase_and_value(kind, dual, t, true, &params);
                assert!((value.re - s.value).abs() < 1e-12, "{kind:?} {p}");
                assert_eq!(phase.map(|x| x.re).is_some(), s.phase.is_some());
                let grad = |d: &DualSVec64<4>| {
                    let e = d.eps.unwrap_generic(nalgebra::Const::<4>, nalgebra::U1);
                    (DVec3::new(e[0], e[1], e[2]), e[3])
                };
                let (gv, dv) = grad(&value);
                assert!((gv - s.value_gradient).length() < 1e-9, "{kind:?} {p}");
                assert!((dv - s.value_dtau).abs() < 1e-9, "{kind:?} {p}");
                if let (Some(phi), Some(reference)) = (phase, s.phase) {
                    assert!((phi.re - reference).abs() < 1e-12);
                    let (gp, dp) = grad(&phi);
                    assert!((gp - s.phase_gradient).length() < 1e-9, "{kind:?} {p}");
                    assert!((dp - s.phase_dtau).abs() < 1e-9);
                }
            }
        }
    }

    #[test]
    #[allow(clippy::approx_constant)]
    fn noise_matches_the_reference_value() {
        let n = noise([3.14, 42.0, 7.0]);
        assert!((n - 0.136_919_958_784_000_12).abs() < 1e-15);
    }
}
