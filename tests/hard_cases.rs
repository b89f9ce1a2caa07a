//! The hard numerical cases of SPEC §3.1 and the issue: huge orders and distances,
//! coincident control points, a point on a control point, 10 000 control points,
//! windings of 3600°, extreme scales.

use glam::DVec3;
use tcf::tcf::Scratch;
use tcf::texture::TextureKind;

use crate::common::{compile, point, set};

fn all_finite(e: &tcf::tcf::GradientEvaluation) -> bool {
    e.value.is_finite()
        && e.colour.iter().all(|c| c.is_finite())
        && e.value_gradient.is_finite()
        && e.phase.is_none_or(f64::is_finite)
        && e.phase_gradient.is_finite()
}

#[test]
fn order_100_at_1e12() {
    for texture in TextureKind::ALL {
        let mut a = point([0.0, 0.0, 0.0], texture);
        a.turbulence = 0.3;
        let mut b = point([1.0, 2.0, 0.0], texture);
        b.rotation = [10.0, 20.0, 30.0];
        for k in [0.1, 1.0, 2.0, 100.0] {
            let tcf = compile(&set(vec![a.clone(), b.clone()], k, 1.0));
            for p in [
                DVec3::new(1e12, 0.0, 0.0),
                DVec3::new(-3e11, 7e11, 1e12),
                DVec3::splat(-1e12),
            ] {
                let e = tcf.evaluate_with_gradient(p, &mut Scratch::default());
                assert!(all_finite(&e), "{texture:?} k {k} at {p}: {e:?}");
            }
        }
    }
}

#[test]
fn coincident_control_points_and_points_on_them() {
    let mut a = point([1.0, 1.0, 1.0], TextureKind::Marble);
    a.rotation = [0.0, 0.0, 40.0];
    a.turbulence = 0.2;
    let mut b = a.clone();
    b.rotation = [0.0, 0.0, 80.0];
    let c = point([4.0, 1.0, 1.0], TextureKind::Marble);
    for k in [0.1, 0.5, 1.0, 2.0, 100.0] {
        let tcf = compile(&set(vec![a.clone(), b.clone(), c.clone()], k, 1.0));
        let mut s = Scratch::default();
        // Exactly on the coincident pair: their mean rotation dominates.
        let e = tcf.evaluate_with_gradient(DVec3::ONE, &mut s);
        assert!(all_finite(&e), "k {k}: {e:?}");
        let w = tcf.weights(DVec3::ONE, &mut s).to_vec();
        assert_eq!(w[0], w[1]);
        assert!(w[0] > w[2]);
        // Exactly on the lone point.
        let e = tcf.evaluate_with_gradient(DVec3::new(4.0, 1.0, 1.0), &mut s);
        assert!(all_finite(&e), "k {k}: {e:?}");
    }
}

#[test]
fn ten_thousand_control_points() {
    let points: Vec<_> = (0..10_000)
        .map(|i| {
            let t = f64::from(i);
            let mut cp = point(
                [
                    (t * 0.618).fract() * 100.0,
                    (t * 0.414).fract() * 100.0,
                    (t * 0.732).fract() * 10.0,
                ],
                TextureKind::Marble,
            );
            cp.rotation = [0.0, t % 90.0, (t * 7.0) % 360.0];
            cp.turbulence = (t * 0.1) % 0.5;
            cp
        })
        .collect();
    for k in [1.0, 2.5] {
        let tcf = compile(&set(points.clone(), k, 5.0));
        let mut s = Scratch::default();
        for p in [DVec3::new(50.0, 50.0, 5.0), DVec3::ZERO, DVec3::splat(1e9)] {
            let e = tcf.evaluate_with_gradient(p, &mut s);
            assert!(all_finite(&e), "k {k} at {p}");
            let w = tcf.weights(p, &mut s);
            assert!((w.iter().sum::<f64>() - 1.0).abs() < 1e-12);
        }
    }
}

#[test]
fn windings_of_3600_degrees() {
    // rz goes from 0° to 3600° between two points 2 apart: halfway (equal weights) the
    // angle is 1800°, i.e. 5 full turns — the pattern is unrotated there, exactly as at 0°.
    let a = point([-1.0, 0.0, 0.0], TextureKind::Sine);
    let mut b = point([1.0, 0.0, 0.0], TextureKind::Sine);
    b.rotation = [0.0, 0.0, 3600.0];
    let tcf = compile(&set(vec![a, b], 2.0, 1.0));
    let mut s = Scratch::default();
    let attributes = tcf.attributes(DVec3::ZERO, &mut s);
    assert!((attributes.frame().rotation.z - 1800f64.to_radians()).abs() < 1e-12);
    // Along the segment the rotation angle passes every multiple of 360° in order:
    // it is monotonic in x, so the pattern turns ten times.
    let mut previous = f64::NEG_INFINITY;
    for i in -100..=100 {
        let x = f64::from(i) / 100.0;
        let rz = tcf
            .attributes(DVec3::new(x, 0.0, 0.0), &mut s)
            .frame()
            .rotation
            .z;
        assert!(rz > previous, "not monotonic at x = {x}");
        previous = rz;
        let e = tcf.evaluate_with_gradient(DVec3::new(x, 0.3, 0.0), &mut s);
        assert!(all_finite(&e));
    }
    assert!(previous > 9.0 * std::f64::consts::TAU && previous < 10.0 * std::f64::consts::TAU);
}

#[test]
fn extreme_scales() {
    for s in [1e-6, 1e6] {
        let mut a = point([0.0, 0.0, 0.0], TextureKind::Wood);
        a.scale = [s, s, s];
        a.turbulence = 0.5;
        let b = point([1.0, 0.0, 0.0], TextureKind::Wood);
        let tcf = compile(&set(vec![a, b], 2.0, 1.0));
        for p in [
            DVec3::new(0.0, 0.0, 0.0),
            DVec3::new(0.01, 0.3, 0.2),
            DVec3::splat(1e6),
        ] {
            let e = tcf.evaluate_with_gradient(p, &mut Scratch::default());
            assert!(all_finite(&e), "scale {s} at {p}: {e:?}");
        }
    }
}

#[test]
fn gimbal_lock_stays_finite() {
    let mut a = point([0.0, 0.0, 0.0], TextureKind::Marble);
    a.rotation = [30.0, 90.0, 45.0];
    let mut b = point([2.0, 0.0, 0.0], TextureKind::Marble);
    b.rotation = [0.0, -90.0, 0.0];
    let tcf = compile(&set(vec![a, b], 2.0, 1.0));
    let e = tcf.evaluate_with_gradient(DVec3::new(0.0, 0.5, 0.5), &mut Scratch::default());
    assert!(all_finite(&e));
}
