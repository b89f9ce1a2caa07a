//! Property tests of the TCF over random control sets and points (issue: weights lie in
//! [0, 1] and sum to 1, outputs are finite, colours stay in the control colours' range,
//! far points see the plain average, analytic gradients agree with central differences).

use glam::DVec3;
use proptest::prelude::*;
use tcf::colour::srgb_to_linear;
use tcf::tcf::{ControlPoint, Scratch};
use tcf::texture::TextureKind;

use crate::common::{central_gradient, compile, point, set};

fn coordinate() -> impl Strategy<Value = f64> {
    -5.0f64..5.0
}

fn control_point(texture: TextureKind) -> impl Strategy<Value = ControlPoint> {
    (
        [coordinate(), coordinate(), coordinate()],
        [0.0f64..1.0, 0.0f64..1.0, 0.0f64..1.0],
        [0.0f64..1.0, 0.0f64..1.0, 0.0f64..1.0],
        0.0f64..0.6,
        [0.3f64..3.0, 0.3f64..3.0, 0.3f64..3.0],
        [-400.0f64..400.0, -400.0f64..400.0, -400.0f64..400.0],
        [-2.0f64..2.0, -2.0f64..2.0, -2.0f64..2.0],
    )
        .prop_map(
            move |(position, colour1, colour2, turbulence, scale, rotation, offset)| ControlPoint {
                colour1,
                colour2,
                turbulence,
                scale,
                rotation,
                offset,
                ..point(position, texture)
            },
        )
}

fn texture() -> impl Strategy<Value = TextureKind> {
    prop::sample::select(TextureKind::ALL.to_vec())
}

fn control_points() -> impl Strategy<Value = Vec<ControlPoint>> {
    (texture(), 1usize..8).prop_flat_map(|(t, n)| prop::collection::vec(control_point(t), n))
}

fn order() -> impl Strategy<Value = f64> {
    prop_oneof![Just(1.0), Just(2.0), Just(3.0), 0.3f64..6.0]
}

fn point3() -> impl Strategy<Value = DVec3> {
    [-8.0f64..8.0, -8.0f64..8.0, -8.0f64..8.0].prop_map(DVec3::from_array)
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(200))]

    #[test]
    fn weights_are_a_partition_of_unity(points in control_points(), k in order(), p in point3()) {
        let tcf = compile(&set(points, k, 1.0));
        let mut s = Scratch::default();
        let w = tcf.weights(p, &mut s);
        prop_assert!(w.iter().all(|w| (0.0..=1.0).contains(w)));
        prop_assert!((w.iter().sum::<f64>() - 1.0).abs() < 1e-12);
    }

    #[test]
    fn colours_stay_within_the_control_colours(points in control_points(), k in order(), p in point3()) {
        let tcf = compile(&set(points.clone(), k, 1.0));
        let e = tcf.evaluate(p, &mut Scratch::default());
        prop_assert!((0.0..=1.0).contains(&e.value));
        for c in 0..3 {
            let channel = |cp: &ControlPoint| [srgb_to_linear(cp.colour1[c]), srgb_to_linear(cp.colour2[c])];
            let lo = points.iter().flat_map(channel).fold(f64::INFINITY, f64::min);
            let hi = points.iter().flat_map(channel).fold(f64::NEG_INFINITY, f64::max);
            prop_assert!(e.colour[c].is_finite());
            prop_assert!(e.colour[c] >= lo - 1e-12 && e.colour[c] <= hi + 1e-12, "{} not in [{lo}, {hi}]", e.colour[c]);
        }
    }

    #[test]
    fn far_points_see_the_plain_average(points in control_points(), k in order(), direction in point3()) {
        prop_assume!(direction.length() > 0.1);
        let tcf = compile(&set(points.clone(), k, 1.0));
        let p = direction.normalize() * 1e7;
        let a = tcf.attributes(p, &mut Scratch::default());
        let n = points.len() as f64;
        let mean = |f: &dyn Fn(&ControlPoint) -> f64| points.iter().map(f).sum::<f64>() / n;
        // Relative differences of the distances are ~1e-6 there, so weights are equal to ~k·1e-6.
        let tol = 2e-5 * k;
        prop_assert!((a.turbulence() - mean(&|c| c.turbulence)).abs() <= tol * 1.0);
        let frame = a.frame();
        for c in 0..3 {
            prop_assert!((frame.scale[c] - mean(&|cp| cp.scale[c])).abs() <= tol * 3.0);
            prop_assert!((frame.rotation[c] - mean(&|cp| cp.rotation[c].to_radians())).abs() <= tol * 7.0);
            prop_assert!((frame.offset[c] - mean(&|cp| cp.offset[c])).abs() <= tol * 2.0);
        }
    }

    #[test]
    fn gradients_agree_with_central_differences(points in control_points(), k in order(), p in point3()) {
        let tcf = compile(&set(points, k, 1.5));
        let mut s = Scratch::default();
        let e = tcf.evaluate_with_gradient(p, &mut s);
        prop_assert!(e.value_gradient.is_finite() && e.phase_gradient.is_finite());
        let h = 1e-6;
        if let Some(phi) = e.phase {
            prop_assert!(phi.is_finite());
            let phase = |q: DVec3| tcf.evaluate_with_gradient(q, &mut Scratch::default()).phase.unwrap();
            let fd = central_gradient(phase, p, h);
            // Near a wood ring's axis the phase bends within microns (the step's truncation
            // error shows), turbulence has kinks (|noise| = 0) and wood a cone apex: check
            // with a finer step, whose rounding error is ~1e-8·|φ|, before calling a mismatch.
            let err = (fd - e.phase_gradient).length();
            let scale = 1.0 + e.phase_gradient.length();
            if err > 1e-5 * scale {
                let fine = central_gradient(phase, p, 1e-8);
                let converges = (fine - e.phase_gradient).length() < 1e-5 * scale * (1.0 + phi.abs());
                let kink = (fine - fd).length() > 1e-3 * scale;
                prop_assert!(converges || kink, "∇φ {} vs differences {fd}, {fine}", e.phase_gradient);
            }
        }
        let textures = tcf.textures();
        if textures == [TextureKind::Sine] || textures == [TextureKind::Marble] {
            let value = |q: DVec3| tcf.evaluate(q, &mut Scratch::default()).value;
            let fd = central_gradient(value, p, h);
            let err = (fd - e.value_gradient).length();
            let fine = central_gradient(value, p, 1e-8);
            prop_assert!(err < 1e-5 * (1.0 + fd.length()) || (fine - fd).length() > 1e-3, "∇v {} vs {fd}", e.value_gradient);
        }
    }

    #[test]
    fn batch_equals_one_by_one(points in control_points(), k in order(), ps in prop::collection::vec(point3(), 1..600)) {
        // The batch path interpolates by a matrix product, whose summation order differs.
        let tcf = compile(&set(points, k, 1.0));
        let mut s = Scratch::default();
        let mut out = vec![tcf.evaluate(DVec3::ZERO, &mut s); ps.len()];
        tcf.evaluate_batch(&ps, &mut out);
        let mut out_g = vec![tcf.evaluate_with_gradient(DVec3::ZERO, &mut s); ps.len()];
        tcf.evaluate_batch_with_gradient(&ps, &mut out_g);
        for ((p, o), g) in ps.iter().zip(&out).zip(&out_g) {
            let single = tcf.evaluate_with_gradient(*p, &mut s);
            let close = |a: f64, b: f64| (a - b).abs() <= 1e-9 * (1.0 + b.abs());
            // A checker value sits on a cell boundary only if P′ does, to rounding.
            prop_assert!(close(o.value, single.value) || tcf.textures().contains(&TextureKind::Checker), "{} vs {}", o.value, single.value);
            prop_assert!(close(g.value, single.value) || tcf.textures().contains(&TextureKind::Checker));
            for c in 0..3 {
                prop_assert!(close(g.colour[c], o.colour[c]));
                prop_assert!(close(g.phase_gradient[c], single.phase_gradient[c]), "{} vs {}", g.phase_gradient, single.phase_gradient);
            }
            prop_assert_eq!(g.phase.is_some(), single.phase.is_some());
            if let (Some(a), Some(b)) = (g.phase, single.phase) {
                prop_assert!(close(a, b));
            }
        }
    }
}

#[test]
fn mixed_textures_blend_by_summed_weights() {
    // A sine point and a checker point; at the midpoint each id carries weight ½.
    let tcf = compile(&set(
        vec![
            point([-1.0, 0.0, 0.0], TextureKind::Sine),
            point([1.0, 0.0, 0.0], TextureKind::Checker),
        ],
        2.0,
        1.0,
    ));
    let p = DVec3::new(0.0, 0.1, 0.1);
    let v = tcf.evaluate(p, &mut Scratch::default()).value;
    let sine = 0.5 * (1.0 + (std::f64::consts::TAU * p.x).sin());
    let checker = 0.0; // ⌊0⌋ + ⌊0.2⌋ + ⌊0.2⌋ = 0
    assert!((v - 0.5 * (sine + checker)).abs() < 1e-15, "{v}");
    // The phase is the sine's alone (checker has none), with a finite gradient.
    let e = tcf.evaluate_with_gradient(p, &mut Scratch::default());
    assert_eq!(e.phase, Some(p.x));
    let fd = central_gradient(
        |q| {
            tcf.evaluate_with_gradient(q, &mut Scratch::default())
                .phase
                .unwrap()
        },
        p,
        1e-6,
    );
    assert!(
        (fd - e.phase_gradient).length() < 1e-7,
        "{} vs {fd}",
        e.phase_gradient
    );
}

#[test]
fn a_single_sine_point_is_the_plain_pattern() {
    // One control point: weights are 1 everywhere, so P′ = S⁻¹Rᵀ(P − T) exactly.
    let mut cp = point([0.0, 0.0, 0.0], TextureKind::Sine);
    cp.rotation = [0.0, 0.0, 90.0];
    cp.scale = [0.5, 1.0, 1.0];
    let tcf = compile(&set(vec![cp], 2.0, 1.0));
    // Rᵀ takes (0, y, 0) to (y, 0, 0); scale 0.5 doubles it: v = (1 + sin(2π·2y))/2.
    for y in [0.0, 0.1, 0.125, 0.3] {
        let e = tcf.evaluate_with_gradient(DVec3::new(0.0, y, 0.0), &mut Scratch::default());
        let expected = 0.5 * (1.0 + (std::f64::consts::TAU * 2.0 * y).sin());
        assert!(
            (e.value - expected).abs() < 1e-14,
            "y = {y}: {} vs {expected}",
            e.value
        );
        assert!((e.phase.unwrap() - 2.0 * y).abs() < 1e-14);
        assert!(
            (e.phase_gradient - DVec3::new(0.0, 2.0, 0.0)).length() < 1e-14,
            "{}",
            e.phase_gradient
        );
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(100))]

    #[test]
    fn shared_attributes_are_reproduced_exactly(positions in prop::collection::vec([coordinate(), coordinate(), coordinate()], 1..12), k in order(), p in point3(), far in 0.0f64..1e12) {
        // Every point has scale 0.7 and rz = 3600°: the interpolated values are exactly those,
        // near and far, whatever the weights' rounding.
        let points = positions.into_iter().map(|position| ControlPoint {
            scale: [0.7; 3],
            rotation: [0.0, 0.0, 3600.0],
            ..point(position, TextureKind::Sine)
        }).collect();
        let tcf = compile(&set(points, k, 1.0));
        let mut s = Scratch::default();
        for q in [p, p * far] {
            let frame = tcf.attributes(q, &mut s).frame();
            prop_assert_eq!(frame.scale, DVec3::splat(0.7));
            prop_assert_eq!(frame.rotation.z, 3600f64.to_radians());
            let e = tcf.evaluate(q, &mut s);
            let (a, _) = tcf.attributes_with_gradient(q, &mut s);
            prop_assert_eq!(a.frame().scale, DVec3::splat(0.7));
            prop_assert!(e.value.is_finite());
        }
    }
}

#[test]
fn bump_mapping_bends_normals_along_the_surface_gradient() {
    // A sine along x seen on the plane z = 0 (normal +z): ∇v is along x, so the bent
    // normal tilts against +x in proportion to the strength, stays unit, and is unchanged
    // where ∇v = 0 (crests) or the strength is 0.
    let tcf = compile(&set(
        vec![point([0.0, 0.0, 0.0], TextureKind::Sine)],
        2.0,
        1.0,
    ));
    let n = DVec3::Z;
    let p = DVec3::new(0.0, 0.3, 0.0); // v = ½, ∇v = (π, 0, 0)
    let e = tcf.evaluate_with_gradient(p, &mut Scratch::default());
    assert!((e.value_gradient - DVec3::new(std::f64::consts::PI, 0.0, 0.0)).length() < 1e-12);
    let bent = tcf::tcf::bump_normal(n, e.value_gradient, 0.1);
    let expected = DVec3::new(-0.1 * std::f64::consts::PI, 0.0, 1.0).normalize();
    assert!((bent - expected).length() < 1e-12, "{bent}");
    assert_eq!(tcf::tcf::bump_normal(n, e.value_gradient, 0.0), n);
    let crest = tcf.evaluate_with_gradient(DVec3::new(0.25, 0.0, 0.0), &mut Scratch::default());
    assert!((tcf::tcf::bump_normal(n, crest.value_gradient, 0.1) - n).length() < 1e-12);
    // The normal component of ∇v never bends the normal.
    assert_eq!(tcf::tcf::bump_normal(n, DVec3::new(0.0, 0.0, 5.0), 1.0), n);
    // Huge strengths stay unit and finite.
    let b = tcf::tcf::bump_normal(n, e.value_gradient, 1e300);
    assert!(b.is_finite() && (b.length() - 1.0).abs() < 1e-12, "{b}");
}
