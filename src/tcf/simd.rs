//! The TCF's innermost loops over control points, compiled for several instruction sets
//! (AVX-512, AVX2 + FMA, the x86-64 baseline) with the best one chosen at run time.
//!
//! This is the one place tcf allows `unsafe`: the `multiversion` macro calls a function
//! compiled with extra target features only after detecting them. Every loop here is
//! element-wise or reduces with a fixed set of accumulators, and Rust never contracts
//! `a * b + c` into a fused multiply-add on its own: where a kernel wants one it says
//! `mul_add`, which is exactly rounded on every target (one instruction with FMA, the C
//! library's exact `fma` without), so every version returns bit-identical results.
#![allow(unsafe_code)]

use multiversion::multiversion;

/// `d2[i] = |p − c_i|² · inv_radius2` and `q[i] = d2[i]^k` for k ≤ 6 (the caller
/// handles larger orders), then `q[i] ← 1 / (1 + q[i])`.
#[multiversion(targets("x86_64+avx512f+avx512vl+avx2+fma", "x86_64+avx2+fma"))]
#[allow(clippy::too_many_arguments)]
pub fn basis_small_order(
    xs: &[f64],
    ys: &[f64],
    zs: &[f64],
    p: [f64; 3],
    inv_radius2: f64,
    k: u32,
    d2: &mut [f64],
    f: &mut [f64],
) {
    macro_rules! fused {
        ($k:literal) => {
            for ((((d, f), x), y), z) in d2.iter_mut().zip(f.iter_mut()).zip(xs).zip(ys).zip(zs) {
                let (dx, dy, dz) = (p[0] - x, p[1] - y, p[2] - z);
                *d = dz.mul_add(dz, dy.mul_add(dy, dx * dx)) * inv_radius2;
                *f = 1.0 / (1.0 + d.powi($k));
            }
        };
    }
    match k {
        1 => fused!(1),
        2 => fused!(2),
        3 => fused!(3),
        4 => fused!(4),
        5 => fused!(5),
        _ => fused!(6),
    }
}

/// `d2[i] = |p − c_i|² · inv_radius2`.
#[multiversion(targets("x86_64+avx512f+avx512vl+avx2+fma", "x86_64+avx2+fma"))]
pub fn squared_distances(
    xs: &[f64],
    ys: &[f64],
    zs: &[f64],
    p: [f64; 3],
    inv_radius2: f64,
    d2: &mut [f64],
) {
    for (((d, x), y), z) in d2.iter_mut().zip(xs).zip(ys).zip(zs) {
        let (dx, dy, dz) = (p[0] - x, p[1] - y, p[2] - z);
        *d = dz.mul_add(dz, dy.mul_add(dy, dx * dx)) * inv_radius2;
    }
}

/// ln 2 split as in fdlibm: the high part has 32 trailing zero bits, so `n · LN2_HI` is
/// exact for every exponent n, and `LN2_HI + LN2_LO` is ln 2 to 1e-27.
const LN2_HI: f64 = f64::from_bits(0x3fe6_2e42_fee0_0000);
/// The rest of ln 2 after [`LN2_HI`].
const LN2_LO: f64 = f64::from_bits(0x3dea_39ef_3579_3c76);

/// `1 + z/3 + z²/5 + … + z¹⁰/21`, highest power first: `2s · Σ` is `ln((1+s)/(1−s))`.
const ATANH_SERIES: [f64; 11] = [
    1.0 / 21.0,
    1.0 / 19.0,
    1.0 / 17.0,
    1.0 / 15.0,
    1.0 / 13.0,
    1.0 / 11.0,
    1.0 / 9.0,
    1.0 / 7.0,
    1.0 / 5.0,
    1.0 / 3.0,
    1.0,
];

/// `Σ_{j≤13} r^j / j!`, highest power first.
const EXP_SERIES: [f64; 14] = [
    1.0 / 6_227_020_800.0,
    1.0 / 479_001_600.0,
    1.0 / 39_916_800.0,
    1.0 / 3_628_800.0,
    1.0 / 362_880.0,
    1.0 / 40_320.0,
    1.0 / 5_040.0,
    1.0 / 720.0,
    1.0 / 120.0,
    1.0 / 24.0,
    1.0 / 6.0,
    1.0 / 2.0,
    1.0,
    1.0,
];

/// A polynomial by Horner's rule, coefficients from the highest power down.
#[inline(always)]
fn horner(x: f64, coefficients: &[f64]) -> f64 {
    coefficients.iter().fold(0.0, |acc, c| acc * x + c)
}

/// Natural logarithm without branches, so loops calling it vectorise: ln 0 = −∞,
/// ln ∞ = ∞, subnormals handled; for x > 0 within 2 ulp of `f64::ln` (tested).
/// Negative and NaN inputs give NaN-free garbage and must not be passed.
#[inline(always)]
pub fn ln(x: f64) -> f64 {
    const TWO_54: f64 = 18_014_398_509_481_984.0;
    let subnormal = x < f64::MIN_POSITIVE;
    let scaled = if subnormal { x * TWO_54 } else { x };
    let bits = scaled.to_bits();
    // The biased exponent as a float, by placing it in the mantissa of 2^52.
    let exponent =
        f64::from_bits(0x4330_0000_0000_0000 | ((bits >> 52) & 0x7ff)) - 4_503_599_627_371_519.0; // 2^52 + 1023
    let mut m = f64::from_bits((bits & 0x000f_ffff_ffff_ffff) | 0x3ff0_0000_0000_0000); // [1, 2)
    let big = m > std::f64::consts::SQRT_2;
    m = if big { 0.5 * m } else { m };
    let e = exponent + if big { 1.0 } else { 0.0 } - if subnormal { 54.0 } else { 0.0 };
    // ln m = 2 atanh s = 2s (1 + s²/3 + s⁴/5 + …), |s| ≤ 0.1716: terms to s²⁰ leave < 1e-19.
    let s = (m - 1.0) / (m + 1.0);
    let z = s * s;
    let series = horner(z, &ATANH_SERIES);
    let ln_m = 2.0 * s * series;
    let result = e * LN2_HI + (ln_m + e * LN2_LO);
    if x == 0.0 {
        f64::NEG_INFINITY
    } else if x == f64::INFINITY {
        f64::INFINITY
    } else {
        result
    }
}

/// e^x without branches, so loops calling it vectorise: within 2 ulp of `f64::exp`
/// over the whole range (subnormal results included); x > 709.78 gives ∞, x < −745.13
/// gives 0.
#[inline(always)]
pub fn exp(x: f64) -> f64 {
    const LOG2_E: f64 = std::f64::consts::LOG2_E;
    const ROUND: f64 = 6_755_399_441_055_744.0; // 1.5 · 2^52: adding it rounds to an integer
    let clamped = x.clamp(-745.2, 709.8);
    let shifted = clamped * LOG2_E + ROUND;
    let n = shifted - ROUND; // round(x / ln 2), as a float
    let r = (clamped - n * LN2_HI) - n * LN2_LO; // |r| ≤ ½ ln 2
    // e^r by its Taylor series to r¹³: the remainder is below 1.2e-17 for |r| ≤ 0.347.
    let p = horner(r, &EXP_SERIES);
    // 2^n as 2^n1 · 2^n2 (each in [−538, 512], so always a normal number), from the integer
    // in the low bits of `shifted`: p·2^n1 is exact and the last product rounds once.
    let n_int = (shifted.to_bits() as i64).wrapping_sub(ROUND.to_bits() as i64);
    let n1 = n_int >> 1;
    let n2 = n_int - n1;
    let power = |e: i64| f64::from_bits(((e + 1023) as u64) << 52);
    let result = p * power(n1) * power(n2);
    if x > 709.782_712_893_384 {
        f64::INFINITY
    } else if x < -745.133_219_101_941_1 {
        0.0
    } else {
        result
    }
}

/// `q[i] = d2[i]^k = e^(k ln d2[i])` for any order k > 0 (0 at d2 = 0); same length.
#[multiversion(targets("x86_64+avx512f+avx512vl+avx512dq+avx2+fma", "x86_64+avx2+fma"))]
pub fn real_power(d2: &[f64], k: f64, q: &mut [f64]) {
    for (q, d) in q.iter_mut().zip(d2) {
        *q = exp(k * ln(*d));
    }
}

/// `f[i] = e^(u_min − u_i)` with `u_i = k ln d2[i]`: the basis values rescaled by
/// `e^(u_min)`, for points so far from every control point that `1 + d^(2k) = d^(2k)`.
#[multiversion(targets("x86_64+avx512f+avx512vl+avx512dq+avx2+fma", "x86_64+avx2+fma"))]
pub fn far_basis(d2: &[f64], k: f64, f: &mut [f64]) {
    for (f, d) in f.iter_mut().zip(d2) {
        *f = k * ln(*d);
    }
    let u_min = f
        .iter()
        .fold(f64::INFINITY, |m, &u| if u < m { u } else { m });
    for u in f.iter_mut() {
        *u = exp(u_min - *u);
    }
}

/// Σ values, with four accumulators.
#[multiversion(targets("x86_64+avx512f+avx512vl+avx2+fma", "x86_64+avx2+fma"))]
pub fn sum(values: &[f64]) -> f64 {
    let mut acc = [0.0; 4];
    let chunks = values.chunks_exact(4);
    let tail: f64 = chunks.remainder().iter().sum();
    for c in chunks {
        for k in 0..4 {
            acc[k] += c[k];
        }
    }
    (acc[0] + acc[1]) + (acc[2] + acc[3]) + tail
}

/// `values[i] *= factor`.
#[multiversion(targets("x86_64+avx512f+avx512vl+avx2+fma", "x86_64+avx2+fma"))]
pub fn scale(values: &mut [f64], factor: f64) {
    values.iter_mut().for_each(|v| *v *= factor);
}

/// Kernels `Σ_i c_i · row_i` over point-major attribute rows of width `$w`.
macro_rules! accumulate {
    ($one:ident, $four:ident, $w:literal) => {
        /// `Σ_i c[i] · rows[i]`, over `min(c.len(), rows.len())` rows, with two
        /// interleaved accumulators.
        #[multiversion(targets("x86_64+avx512f+avx512vl+avx2+fma", "x86_64+avx2+fma"))]
        pub fn $one(c: &[f64], rows: &[[f64; $w]]) -> [f64; $w] {
            let (mut even, mut odd) = ([0.0; $w], [0.0; $w]);
            let c_pairs = c.chunks_exact(2);
            let row_pairs = rows.chunks_exact(2);
            let (c_tail, row_tail) = (c_pairs.remainder(), row_pairs.remainder());
            for (c, r) in c_pairs.zip(row_pairs) {
                for k in 0..$w {
                    even[k] = c[0].mul_add(r[0][k], even[k]);
                    odd[k] = c[1].mul_add(r[1][k], odd[k]);
                }
            }
            for (c, r) in c_tail.iter().zip(row_tail) {
                for k in 0..$w {
                    even[k] = c.mul_add(r[k], even[k]);
                }
            }
            for k in 0..$w {
                even[k] += odd[k];
            }
            even
        }

        /// `Σ_i c[m][i] · rows[i]` for four coefficient arrays at once (one pass over the
        /// rows), each as long as `rows`.
        #[multiversion(targets("x86_64+avx512f+avx512vl+avx2+fma", "x86_64+avx2+fma"))]
        pub fn $four(c: [&[f64]; 4], rows: &[[f64; $w]]) -> [[f64; $w]; 4] {
            let mut acc = [[0.0; $w]; 4];
            let [c0, c1, c2, c3] = c;
            for ((((r, a), b), d), e) in rows.iter().zip(c0).zip(c1).zip(c2).zip(c3) {
                for k in 0..$w {
                    acc[0][k] = a.mul_add(r[k], acc[0][k]);
                    acc[1][k] = b.mul_add(r[k], acc[1][k]);
                    acc[2][k] = d.mul_add(r[k], acc[2][k]);
                    acc[3][k] = e.mul_add(r[k], acc[3][k]);
                }
            }
            acc
        }
    };
}

accumulate!(accumulate16, accumulate16x4, 16);
accumulate!(accumulate24, accumulate24x4, 24);

#[cfg(test)]
mod tests {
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
                let d =
                    ((0.1 - xs[i]).powi(2) + (0.2 - ys[i]).powi(2) + (0.3 - zs[i]).powi(2)) * 0.25;
                assert!((d2[i] - d).abs() < 1e-15);
                assert!((f[i] - 1.0 / (1.0 + d.powi(k as i32))).abs() < 1e-15);
            }
        }
    }
}
