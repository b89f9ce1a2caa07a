//! Tests of [`super`].

use super::*;

#[test]
fn reductions_by_hand() {
    let v: Vec<f64> = (1..=11).map(f64::from).collect();
    assert_eq!(sum(&v), 66.0);
    let mut w = v.clone();
    scale(&mut w, 0.5);
    assert_eq!(w[10], 5.5);
}

#[test]
fn the_avx512_store_of_the_lanes_is_the_portable_one_bit_for_bit() {
    #[cfg(target_arch = "x86_64")]
    if std::arch::is_x86_feature_detected!("avx512f") {
        fn check<const W: usize>() {
            let acc: [[f64; LANES]; W] = std::array::from_fn(|k| {
                std::array::from_fn(|l| ((k * 8 + l) as f64 * 0.37).sin() * 1e3)
            });
            let inverse = std::array::from_fn(|l| 1.0 / (l as f64 + 0.3));
            let base = std::array::from_fn(|k| k as f64 * 0.1 - 1.0);
            for lanes in 1..=LANES {
                let blank = Attributes {
                    values: [f64::NAN; MAX_ATTRIBUTES],
                };
                let (mut portable, mut avx512) = ([blank; LANES], [blank; LANES]);
                store_lanes(&acc, &inverse, &base, &mut portable[..lanes]);
                // SAFETY: AVX-512F was detected above.
                unsafe { x86_avx512::store_lanes(&acc, &inverse, &base, &mut avx512[..lanes]) };
                for l in 0..LANES {
                    let (a, b) = (portable[l].values, avx512[l].values);
                    let same = a.iter().zip(&b).all(|(x, y)| x.to_bits() == y.to_bits());
                    assert!(
                        same,
                        "width {W}, {lanes} lanes, lane {l}: {a:?} against {b:?}"
                    );
                    assert_eq!(l < lanes, a.iter().all(|v| !v.is_nan()));
                }
            }
        }
        check::<16>();
        check::<24>();
    } else {
        eprintln!("no AVX-512 here: its store of the lanes is not tested");
    }
}

#[test]
fn the_kernels_narrow_lanes_give_each_lane_what_the_wide_ones_do_bit_for_bit() {
    let n = 13;
    let controls: Vec<[f64; 3]> = (0..n)
        .map(|i| {
            let t = i as f64;
            [(t * 1.7).sin() * 3.0, (t * 0.9).cos() * 2.0, t * 0.3 - 1.0]
        })
        .collect();
    let [xs, ys, zs] = [0, 1, 2].map(|a| controls.iter().map(|c| c[a]).collect::<Vec<_>>());
    let rows16: Vec<[f64; 16]> = (0..n)
        .map(|i| std::array::from_fn(|k| ((i * 16 + k) as f64 * 0.61).sin()))
        .collect();
    let rows24: Vec<[f64; 24]> = (0..n)
        .map(|i| std::array::from_fn(|k| ((i * 24 + k) as f64 * 0.43).cos()))
        .collect();
    let base = std::array::from_fn(|k| k as f64 * 0.05);
    let points: Vec<DVec3> = (0..LANES)
        .map(|l| DVec3::new(l as f64 * 0.7 - 2.0, (l as f64).sin(), 0.2 * l as f64))
        .collect();
    let blank = Attributes {
        values: [f64::NAN; MAX_ATTRIBUTES],
    };
    let same = |a: &[Attributes], b: &[Attributes]| {
        a.iter().zip(b).all(|(x, y)| {
            x.values
                .iter()
                .zip(&y.values)
                .all(|(u, v)| u.to_bits() == v.to_bits())
        })
    };
    for count in [1, 3, LANES] {
        let points = &points[..count];
        let mut q = vec![0.0; n * LANES];
        lane_real_powers(points, &xs, &ys, &zs, 0.8, 2.3, &mut q);
        let powers = [
            Power::Fast(FastOrder {
                whole: 2,
                quarters: 0,
            }),
            Power::Fast(FastOrder {
                whole: 3,
                quarters: 0,
            }),
            Power::Fast(FastOrder {
                whole: 2,
                quarters: 2,
            }),
            Power::Fast(FastOrder {
                whole: 0,
                quarters: 1,
            }),
            Power::Fast(FastOrder {
                whole: 1,
                quarters: 3,
            }),
            Power::Given(&q),
        ];
        for power in powers {
            let (mut wide, mut narrow) = ([blank; LANES], [blank; LANES]);
            let a = lanes16(
                points,
                &xs,
                &ys,
                &zs,
                0.8,
                power,
                &rows16,
                &base,
                &mut wide[..count],
            );
            let b = lanes16_narrow(
                points,
                &xs,
                &ys,
                &zs,
                0.8,
                power,
                &rows16,
                &base,
                &mut narrow[..count],
            );
            assert_eq!(a.map(f64::to_bits), b.map(f64::to_bits), "{power:?}");
            assert!(same(&wide, &narrow), "{count} points, {power:?}");
            let (mut wide, mut narrow) = ([blank; LANES], [blank; LANES]);
            lanes24(
                points,
                &xs,
                &ys,
                &zs,
                0.8,
                power,
                &rows24,
                &base,
                &mut wide[..count],
            );
            lanes24_narrow(
                points,
                &xs,
                &ys,
                &zs,
                0.8,
                power,
                &rows24,
                &base,
                &mut narrow[..count],
            );
            assert!(same(&wide, &narrow), "{count} points, {power:?}");
            assert!(
                wide[..count]
                    .iter()
                    .all(|a| a.values.iter().all(|v| v.is_finite()))
            );
        }
    }
}

#[test]
fn accumulation_by_hand() {
    let rows: Vec<[f64; 16]> = (0..5)
        .map(|i| std::array::from_fn(|k| (i * 16 + k) as f64))
        .collect();
    let c = [1.0, -1.0, 0.5, 2.0, 0.25];
    let one = accumulate16(&c, &rows);
    let four = accumulate16x4([&c, &c, &[0.0; 5], &[1.0; 5]], &rows);
    for k in 0..16 {
        let expected: f64 = (0..5).map(|i| c[i] * rows[i][k]).sum();
        assert!((one[k] - expected).abs() < 1e-12);
        assert!((four[1][k] - expected).abs() < 1e-12);
        assert_eq!(four[2][k], 0.0);
        assert_eq!(four[3][k], (0..5).map(|i| rows[i][k]).sum::<f64>());
    }
}

use std::f64::consts::SQRT_2;

fn ulps(a: f64, b: f64) -> u64 {
    (a.to_bits() as i64).abs_diff(b.to_bits() as i64)
}

#[test]
fn ln_matches_the_standard_library() {
    let mut x = 4.9e-324f64;
    while x < 1e308 {
        for y in [
            x,
            x * 1.000_001,
            x * 1.37,
            x * (SQRT_2 - 1e-6),
            x * (SQRT_2 + 1e-6),
        ] {
            assert!(
                ulps(ln(y), y.ln()) <= 2,
                "ln({y}) = {} vs {}",
                ln(y),
                y.ln()
            );
        }
        x *= 1.91;
    }
    // Densely over one binade each side of 1, where ln is smallest and the series does
    // all the work.
    for i in 0..200_000 {
        let y = 0.5 + 1.5 * f64::from(i) / 200_000.0;
        assert!(
            ulps(ln(y), y.ln()) <= 2,
            "ln({y}) = {} vs {}",
            ln(y),
            y.ln()
        );
    }
    assert_eq!(ln(1.0), 0.0);
    assert_eq!(ln(0.0), f64::NEG_INFINITY);
    assert_eq!(ln(f64::INFINITY), f64::INFINITY);
}

#[test]
fn exp_matches_the_standard_library() {
    let mut x = -745.0;
    while x < 709.78 {
        assert!(
            ulps(exp(x), x.exp()) <= 2,
            "exp({x}) = {} vs {}",
            exp(x),
            x.exp()
        );
        x += 0.0137;
    }
    for x in [
        0.0, 1e-300, -1e-300, 1.0, -1.0, 709.5, 709.78, -708.39, -745.1,
    ] {
        assert!(ulps(exp(x), x.exp()) <= 2, "exp({x})");
    }
    assert_eq!(exp(710.0), f64::INFINITY);
    assert_eq!(exp(f64::INFINITY), f64::INFINITY);
    assert_eq!(exp(-746.0), 0.0);
    assert_eq!(exp(f64::NEG_INFINITY), 0.0);
}

#[test]
fn fused_basis_matches_the_formula() {
    let xs = [0.0, 1.0, -2.0, 3.0, 0.5];
    let ys = [0.0, 0.0, 1.0, 2.0, -0.5];
    let zs = [0.0, 0.0, 0.0, 1.0, 0.25];
    for k in 1..=6 {
        let (mut d2, mut f) = ([0.0; 5], [0.0; 5]);
        basis_small_order(&xs, &ys, &zs, [0.1, 0.2, 0.3], 0.25, k, &mut d2, &mut f);
        for i in 0..5 {
            let d = ((0.1 - xs[i]).powi(2) + (0.2 - ys[i]).powi(2) + (0.3 - zs[i]).powi(2)) * 0.25;
            assert!((d2[i] - d).abs() < 1e-15);
            assert!((f[i] - 1.0 / (1.0 + d.powi(k as i32))).abs() < 1e-15);
        }
    }
}
