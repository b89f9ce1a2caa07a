//! Texture generation functions (SPEC §4): the pattern g(P′, τ) in texture space.
//!
//! The texture control function ([`crate::tcf`]) maps a world point to texture space and
//! interpolates τ; this module only says what the pattern is there: its value v in [0, 1],
//! and for the vein textures the **phase** φ whose level sets are the veins, each with its
//! derivatives with respect to P′ and τ.

pub mod generic;
pub mod noise;

use glam::DVec3;
use serde::{Deserialize, Serialize};

use noise::{turbulence, turbulence_with_gradient};

/// 2π.
const TAU: f64 = std::f64::consts::TAU;

/// The texture ids of SPEC §4.
#[derive(
    Debug, Clone, Copy, Default, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize,
)]
#[serde(rename_all = "lowercase")]
pub enum TextureKind {
    /// `(1 + sin 2πx′)/2`: the paper's plain marble; veins are the planes x′ = const.
    Sine,
    /// `(⌊2x′⌋ + ⌊2y′⌋ + ⌊2z′⌋) mod 2`: cubes of side ½; no phase.
    Checker,
    /// `(1 + sin 2π(x′ + τ·turb(P′)))/2`: Perlin's perturbed sine.
    #[default]
    Marble,
    /// `frac(√(x′² + z′²) + τ·turb(P′))`: sawtooth rings around the y′ axis.
    Wood,
    /// Smoothstep-edged bands of period 1 along x′.
    Stripes,
}

impl TextureKind {
    /// Every texture id, in a fixed order.
    pub const ALL: [TextureKind; 5] = [
        TextureKind::Sine,
        TextureKind::Checker,
        TextureKind::Marble,
        TextureKind::Wood,
        TextureKind::Stripes,
    ];

    /// Whether the texture has a phase (every id but `checker`).
    pub fn has_phase(self) -> bool {
        self != TextureKind::Checker
    }

    /// Whether the pattern depends on the turbulence τ.
    pub fn uses_turbulence(self) -> bool {
        matches!(self, TextureKind::Marble | TextureKind::Wood)
    }

    /// The crest level of the texture's veins, `φ ≡ level (mod 1)` (SPEC §4): ¼ for sine
    /// and marble (where v = 1), the centre of a band for stripes, the ring boundary 0 for
    /// wood (where v jumps from 1 to 0); `None` for checker.
    pub fn crest_level(self, params: &PatternParams) -> Option<f64> {
        match self {
            TextureKind::Sine | TextureKind::Marble => Some(0.25),
            TextureKind::Stripes => Some(params.stripe_crest()),
            TextureKind::Wood => Some(0.0),
            TextureKind::Checker => None,
        }
    }
}

/// Settings of the patterns that a scene may change (SPEC §4 leaves them to the scene).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PatternParams {
    /// Octaves of turbulence (SPEC §4: six).
    pub octaves: u32,
    /// Share of each `stripes` period covered by the band, in (0, 1).
    pub stripe_duty: f64,
    /// Width of each smoothstep edge of `stripes`, as a share of the period, in [0, 1).
    /// It is limited so the two edges of a band never overlap.
    pub stripe_softness: f64,
}

impl Default for PatternParams {
    fn default() -> Self {
        Self {
            octaves: noise::DEFAULT_OCTAVES,
            stripe_duty: 0.5,
            stripe_softness: 0.1,
        }
    }
}

impl PatternParams {
    /// Half-width of a stripe edge, limited to keep both edges inside the period.
    pub(crate) fn stripe_half_edge(&self) -> f64 {
        let duty = self.stripe_duty;
        (0.5 * self.stripe_softness)
            .min(0.5 * duty)
            .min(0.5 * (1.0 - duty))
            .max(0.0)
    }

    /// The phase of a `stripes` vein crest: the centre of its band.
    pub fn stripe_crest(&self) -> f64 {
        0.5 * self.stripe_duty
    }
}

/// The pattern at one texture-space point, with derivatives.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PatternSample {
    /// Value v in [0, 1].
    pub value: f64,
    /// ∂v/∂P′.
    pub value_gradient: DVec3,
    /// ∂v/∂τ.
    pub value_dtau: f64,
    /// Phase φ (`None` for `checker`).
    pub phase: Option<f64>,
    /// ∂φ/∂P′ (zero without a phase).
    pub phase_gradient: DVec3,
    /// ∂φ/∂τ (zero without a phase).
    pub phase_dtau: f64,
}

/// Hermite smoothstep from 0 at `edge0` to 1 at `edge1`, and its derivative. A zero-width
/// edge is a hard step (derivative 0).
fn smoothstep(edge0: f64, edge1: f64, x: f64) -> (f64, f64) {
    let width = edge1 - edge0;
    if width <= 0.0 {
        return (if x >= edge0 { 1.0 } else { 0.0 }, 0.0);
    }
    let t = ((x - edge0) / width).clamp(0.0, 1.0);
    (t * t * (3.0 - 2.0 * t), 6.0 * t * (1.0 - t) / width)
}

/// The stripe band value at phase `x`, and its derivative d v / d x.
fn stripes(x: f64, params: &PatternParams) -> (f64, f64) {
    let centre = params.stripe_crest();
    let shifted = x - centre;
    // Signed distance to the nearest band centre, in [−½, ½).
    let offset = shifted - (shifted + 0.5).floor();
    let distance = offset.abs();
    let half = 0.5 * params.stripe_duty;
    let e = params.stripe_half_edge();
    let (s, ds) = smoothstep(half - e, half + e, distance);
    (1.0 - s, -ds * offset.signum())
}

/// Distance from the y′ axis, √(x′² + z′²), and its gradient (0 on the axis).
fn wood_radius(p: DVec3) -> (f64, DVec3) {
    let r = p.x.hypot(p.z);
    if r > 0.0 {
        (r, DVec3::new(p.x / r, 0.0, p.z / r))
    } else {
        (0.0, DVec3::ZERO)
    }
}

/// The pattern's value v(P′, τ) in [0, 1]. Turbulence octaves are evaluated only when
/// `tau` is not zero.
pub fn value(kind: TextureKind, p: DVec3, tau: f64, params: &PatternParams) -> f64 {
    let turb = |p: DVec3| {
        if tau == 0.0 {
            0.0
        } else {
            tau * turbulence(p, params.octaves)
        }
    };
    match kind {
        TextureKind::Sine => 0.5 * (1.0 + (TAU * p.x).sin()),
        TextureKind::Checker => {
            let sum = (2.0 * p.x).floor() + (2.0 * p.y).floor() + (2.0 * p.z).floor();
            sum.rem_euclid(2.0)
        }
        TextureKind::Marble => 0.5 * (1.0 + (TAU * (p.x + turb(p))).sin()),
        TextureKind::Wood => {
            let phase = p.x.hypot(p.z) + turb(p);
            phase - phase.floor()
        }
        TextureKind::Stripes => stripes(p.x, params).0,
    }
}

/// The phase φ(P′, τ) of a vein texture, `None` for `checker`.
pub fn phase(kind: TextureKind, p: DVec3, tau: f64, params: &PatternParams) -> Option<f64> {
    let turb = |p: DVec3| {
        if tau == 0.0 {
            0.0
        } else {
            tau * turbulence(p, params.octaves)
        }
    };
    match kind {
        TextureKind::Sine | TextureKind::Stripes => Some(p.x),
        TextureKind::Checker => None,
        TextureKind::Marble => Some(p.x + turb(p)),
        TextureKind::Wood => Some(p.x.hypot(p.z) + turb(p)),
    }
}

/// Value and phase with their derivatives with respect to P′ and τ. The turbulence
/// gradient is computed only when `tau` is not zero (its τ-derivative always is).
pub fn sample(kind: TextureKind, p: DVec3, tau: f64, params: &PatternParams) -> PatternSample {
    let turbulent = || {
        let (t, g) = turbulence_with_gradient(p, params.octaves);
        (t, if tau == 0.0 { DVec3::ZERO } else { g * tau })
    };
    let sine_of_phase = |phi: f64, dphi: DVec3, dphi_dtau: f64| {
        let (s, c) = (TAU * phi).sin_cos();
        let dv_dphi = 0.5 * TAU * c;
        PatternSample {
            value: 0.5 * (1.0 + s),
            value_gradient: dphi * dv_dphi,
            value_dtau: dphi_dtau * dv_dphi,
            phase: Some(phi),
            phase_gradient: dphi,
            phase_dtau: dphi_dtau,
        }
    };
    match kind {
        TextureKind::Sine => sine_of_phase(p.x, DVec3::X, 0.0),
        TextureKind::Checker => PatternSample {
            value: value(kind, p, tau, params),
            value_gradient: DVec3::ZERO,
            value_dtau: 0.0,
            phase: None,
            phase_gradient: DVec3::ZERO,
            phase_dtau: 0.0,
        },
        TextureKind::Marble => {
            let (t, g) = turbulent();
            sine_of_phase(p.x + tau * t, DVec3::X + g, t)
        }
        TextureKind::Wood => {
            let (t, g) = turbulent();
            let (r, dr) = wood_radius(p);
            let phi = r + tau * t;
            PatternSample {
                value: phi - phi.floor(),
                value_gradient: dr + g,
                value_dtau: t,
                phase: Some(phi),
                phase_gradient: dr + g,
                phase_dtau: t,
            }
        }
        TextureKind::Stripes => {
            let (v, dv) = stripes(p.x, params);
            PatternSample {
                value: v,
                value_gradient: DVec3::X * dv,
                value_dtau: 0.0,
                phase: Some(p.x),
                phase_gradient: DVec3::X,
                phase_dtau: 0.0,
            }
        }
    }
}

#[cfg(test)]
#[allow(clippy::approx_constant)] // 3.14 is the published reference input, not π
mod tests {
    use super::*;

    const PARAMS: PatternParams = PatternParams {
        octaves: 6,
        stripe_duty: 0.4,
        stripe_softness: 0.2,
    };

    #[test]
    fn hand_values() {
        let p = DVec3::new(0.25, 0.0, 0.0);
        assert!((value(TextureKind::Sine, p, 0.0, &PARAMS) - 1.0).abs() < 1e-15);
        assert!((value(TextureKind::Sine, DVec3::new(0.75, 0.0, 0.0), 0.0, &PARAMS)).abs() < 1e-15);
        assert_eq!(
            value(
                TextureKind::Checker,
                DVec3::new(0.1, 0.1, 0.1),
                0.0,
                &PARAMS
            ),
            0.0
        );
        assert_eq!(
            value(
                TextureKind::Checker,
                DVec3::new(0.6, 0.1, 0.1),
                0.0,
                &PARAMS
            ),
            1.0
        );
        assert_eq!(
            value(
                TextureKind::Checker,
                DVec3::new(-0.1, 0.1, 0.1),
                0.0,
                &PARAMS
            ),
            1.0
        );
        assert_eq!(
            value(
                TextureKind::Checker,
                DVec3::new(-0.1, -0.1, 0.1),
                0.0,
                &PARAMS
            ),
            0.0
        );
        // Wood: radius 1.3 in the x′z′ plane → frac = 0.3; y′ does not matter.
        let v = value(TextureKind::Wood, DVec3::new(1.2, 7.0, 0.5), 0.0, &PARAMS);
        assert!((v - 0.3).abs() < 1e-12, "{v}");
        // Marble without turbulence is the sine.
        let q = DVec3::new(0.3, 1.0, 2.0);
        assert_eq!(
            value(TextureKind::Marble, q, 0.0, &PARAMS),
            value(TextureKind::Sine, q, 0.0, &PARAMS)
        );
        // Stripes: crest at duty/2 is inside the band, half a period away is outside.
        assert_eq!(
            value(
                TextureKind::Stripes,
                DVec3::new(0.2, 0.0, 0.0),
                0.0,
                &PARAMS
            ),
            1.0
        );
        assert_eq!(
            value(
                TextureKind::Stripes,
                DVec3::new(0.7, 0.0, 0.0),
                0.0,
                &PARAMS
            ),
            0.0
        );
        // The band edge (distance duty/2 from the centre) is half way.
        let edge = value(
            TextureKind::Stripes,
            DVec3::new(0.4, 0.0, 0.0),
            0.0,
            &PARAMS,
        );
        assert!((edge - 0.5).abs() < 1e-12, "{edge}");
        assert!(
            value(
                TextureKind::Stripes,
                DVec3::new(1.2, 0.0, 0.0),
                0.0,
                &PARAMS
            ) == 1.0
        );
    }

    #[test]
    fn marble_with_turbulence_uses_reference_noise() {
        let p = DVec3::new(3.14, 42.0, 7.0);
        let tau = 0.5;
        let t = turbulence(p, 6);
        let expected = 0.5 * (1.0 + (TAU * (p.x + tau * t)).sin());
        assert_eq!(value(TextureKind::Marble, p, tau, &PARAMS), expected);
        assert_eq!(
            phase(TextureKind::Marble, p, tau, &PARAMS),
            Some(p.x + tau * t)
        );
    }

    #[test]
    fn sample_agrees_with_value_phase_and_differences() {
        let h = 1e-6;
        for kind in TextureKind::ALL {
            for i in 0..50 {
                let t = f64::from(i);
                let p = DVec3::new(0.173 * t - 3.0, (0.7 * t).sin() * 2.0, 0.05 * t + 0.3);
                let tau = 0.3 + 0.01 * t;
                let s = sample(kind, p, tau, &PARAMS);
                assert_eq!(s.value, value(kind, p, tau, &PARAMS), "{kind:?}");
                assert_eq!(s.phase, phase(kind, p, tau, &PARAMS), "{kind:?}");
                let Some(phi) = s.phase else { continue };
                assert!(phi.is_finite());
                for axis in 0..3 {
                    let e = DVec3::AXES[axis] * h;
                    let fd = (phase(kind, p + e, tau, &PARAMS).unwrap()
                        - phase(kind, p - e, tau, &PARAMS).unwrap())
                        / (2.0 * h);
                    assert!(
                        (fd - s.phase_gradient[axis]).abs() < 1e-5,
                        "{kind:?} {p} {axis}"
                    );
                }
                let fd = (phase(kind, p, tau + h, &PARAMS).unwrap()
                    - phase(kind, p, tau - h, &PARAMS).unwrap())
                    / (2.0 * h);
                assert!((fd - s.phase_dtau).abs() < 1e-6, "{kind:?} dτ");
                // The value's derivatives, away from wood's sawtooth jump.
                if kind != TextureKind::Wood || (phi - phi.floor() - 0.5).abs() < 0.45 {
                    for axis in 0..3 {
                        let e = DVec3::AXES[axis] * h;
                        let fd = (value(kind, p + e, tau, &PARAMS)
                            - value(kind, p - e, tau, &PARAMS))
                            / (2.0 * h);
                        assert!(
                            (fd - s.value_gradient[axis]).abs() < 1e-4,
                            "{kind:?} value {p} {axis}"
                        );
                    }
                }
            }
        }
    }

    #[test]
    fn stripes_are_periodic_and_bounded() {
        for i in -400..400 {
            let x = f64::from(i) * 0.0173;
            let a = value(TextureKind::Stripes, DVec3::new(x, 0.0, 0.0), 0.0, &PARAMS);
            let b = value(
                TextureKind::Stripes,
                DVec3::new(x + 3.0, 0.0, 0.0),
                0.0,
                &PARAMS,
            );
            assert!((a - b).abs() < 1e-9 && (0.0..=1.0).contains(&a));
        }
    }

    #[test]
    fn wood_axis_has_zero_gradient_not_nan() {
        let s = sample(TextureKind::Wood, DVec3::new(0.0, 3.0, 0.0), 0.0, &PARAMS);
        assert_eq!(s.phase_gradient, DVec3::ZERO);
        assert_eq!(s.value, 0.0);
    }
}
