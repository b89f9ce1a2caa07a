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

use super::{Attributes, MAX_ATTRIBUTES};

/// `d²` held at `f64::MAX` where it overflows (points beyond 1e154 units): every control
/// point that far is then equally far, and `ln d²` stays finite for the far path.
#[inline(always)]
fn finite(d2: f64) -> f64 {
    if d2 > f64::MAX { f64::MAX } else { d2 }
}

/// `d2[i] = |p − c_i|² · inv_radius2` (held finite) and `q[i] = d2[i]^k` for k ≤ 6 (the caller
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
                *d = finite(dz.mul_add(dz, dy.mul_add(dy, dx * dx)) * inv_radius2);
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

/// `d2[i] = |p − c_i|² · inv_radius2`, held finite.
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
        *d = finite(dz.mul_add(dz, dy.mul_add(dy, dx * dx)) * inv_radius2);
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

/// A polynomial by Horner's rule, coefficients from the highest power down, one fused
/// multiply-add a step (on a processor without FMA, the baseline version pays for a
/// software `fma` instead).
#[inline(always)]
fn horner(x: f64, coefficients: &[f64]) -> f64 {
    coefficients.iter().fold(0.0, |acc, c| acc.mul_add(x, *c))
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

/// Points evaluated side by side by the lane kernels (`lanes16`, `lanes24`): one vector
/// lane each, 8 f64 to a 512-bit register.
pub const LANES: usize = 8;

/// How the lane kernels raise `q = (d²)^k`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Power<'a> {
    /// An integer order, by binary exponentiation (the same multiplications in every lane).
    Integer(u32),
    /// Any order, raised beforehand by [`lane_real_powers`]: [`LANES`] values per control
    /// point.
    Given(&'a [f64]),
}

/// `(d²)^k` for every lane, k an integer, by binary exponentiation.
#[inline(always)]
fn integer_lane_power(d2: [f64; LANES], k: u32) -> [f64; LANES] {
    let (mut result, mut base, mut k) = ([1.0; LANES], d2, k);
    loop {
        if k & 1 == 1 {
            for l in 0..LANES {
                result[l] *= base[l];
            }
        }
        k >>= 1;
        if k == 0 {
            break result;
        }
        for b in &mut base {
            *b *= *b;
        }
    }
}

/// `q[i · LANES + l] = (|p_l − c_i|² · inv_radius2)^k = e^(k ln d²)` (0 at d² = 0) for
/// every control point i and lane l, into `q` of `LANES · xs.len()`: the distances first,
/// then the powers in one loop over all of them (a loop of unfixed length vectorises;
/// eight lanes written out stay scalar).
#[multiversion(targets("x86_64+avx512f+avx512vl+avx512dq+avx2+fma", "x86_64+avx2+fma"))]
pub fn lane_real_powers(
    p: &[[f64; LANES]; 3],
    xs: &[f64],
    ys: &[f64],
    zs: &[f64],
    inv_radius2: f64,
    k: f64,
    q: &mut [f64],
) {
    for ((lanes, x), (y, z)) in q.chunks_exact_mut(LANES).zip(xs).zip(ys.iter().zip(zs)) {
        for l in 0..LANES {
            let (dx, dy, dz) = (p[0][l] - x, p[1][l] - y, p[2][l] - z);
            lanes[l] = dz.mul_add(dz, dy.mul_add(dy, dx * dx)) * inv_radius2;
        }
    }
    for v in q.iter_mut() {
        *v = exp(k * ln(*v));
    }
}

/// `acc[l] += f[l] · a` for every lane.
#[inline(always)]
fn lanes_fma(acc: &mut [f64; LANES], f: &[f64; LANES], a: f64) {
    for l in 0..LANES {
        acc[l] = f[l].mul_add(a, acc[l]);
    }
}

/// Kernels over [`LANES`] points at once, vectorised across the points: every control point
/// i (positions `xs, ys, zs`, attribute row `rows[i]` of width `$w`) is taken once for all
/// lanes. The row's attributes are listed one statement each (`$k`): written as a loop
/// over them, LLVM vectorises along the row instead and keeps the sums in memory,
/// gathering and scattering them (measured: 5× slower).
macro_rules! lanes {
    ($name:ident, $sums:ident, $w:literal, $($k:literal)*) => {
        /// The sums of the kernel of the same width with `(d²)^k` from `power(d², i)` at
        /// control point i: per attribute and lane `Σ_i f_i · rows[i]`, and per lane
        /// `Σ_i f_i`. Always inlined, so that each power is compiled into a loop of its own
        /// (a test of the power inside the loop keeps the sums in memory).
        #[inline(always)]
        fn $sums(
            p: &[[f64; LANES]; 3],
            (xs, ys, zs): (&[f64], &[f64], &[f64]),
            inv_radius2: f64,
            rows: &[[f64; $w]],
            power: impl Fn([f64; LANES], usize) -> [f64; LANES],
        ) -> ([[f64; LANES]; $w], [f64; LANES]) {
            let mut acc = [[0.0; LANES]; $w];
            let mut total = [0.0; LANES];
            let controls = rows.iter().zip(xs).zip(ys.iter().zip(zs));
            for (i, ((row, x), (y, z))) in controls.enumerate() {
                let mut d2 = [0.0; LANES];
                for l in 0..LANES {
                    let (dx, dy, dz) = (p[0][l] - x, p[1][l] - y, p[2][l] - z);
                    d2[l] = dz.mul_add(dz, dy.mul_add(dy, dx * dx)) * inv_radius2;
                }
                let q = power(d2, i);
                let mut f = [0.0; LANES];
                for l in 0..LANES {
                    f[l] = 1.0 / (1.0 + q[l]);
                    total[l] += f[l];
                }
                $(lanes_fma(&mut acc[$k], &f, row[$k]);)*
            }
            (acc, total)
        }

        /// For the points `p[axis][lane]`: `f_i = 1 / (1 + (|p − c_i|² · inv_radius2)^k)`
        /// and per lane the attributes `base + Σ_i f_i · rows[i] / Σ_i f_i` into `out[lane]`
        /// (as many lanes as `out` holds, at most [`LANES`]; attributes past the row's
        /// width are `base`'s); returns `Σ_i f_i` per lane. A `q` that overflows gives
        /// `f = 0`; the caller checks the sums for lanes where that is not exact.
        #[multiversion(targets(
            "x86_64+avx512f+avx512vl+avx512dq+avx2+fma",
            "x86_64+avx2+fma"
        ))]
        #[allow(clippy::too_many_arguments)]
        pub fn $name(
            p: &[[f64; LANES]; 3],
            xs: &[f64],
            ys: &[f64],
            zs: &[f64],
            inv_radius2: f64,
            power: Power,
            rows: &[[f64; $w]],
            base: &[f64; MAX_ATTRIBUTES],
            out: &mut [Attributes],
        ) -> [f64; LANES] {
            let c = (xs, ys, zs);
            let (acc, total) = match power {
                Power::Integer(2) => $sums(p, c, inv_radius2, rows, |d2, _| d2.map(|d| d * d)),
                Power::Integer(k) => {
                    $sums(p, c, inv_radius2, rows, |d2, _| integer_lane_power(d2, k))
                }
                Power::Given(q) => $sums(p, c, inv_radius2, rows, |_, i| {
                    let mut lanes = [0.0; LANES];
                    lanes.copy_from_slice(&q[i * LANES..(i + 1) * LANES]);
                    lanes
                }),
            };
            let inverse = total.map(|t| 1.0 / t);
            let width = MAX_ATTRIBUTES.min($w);
            for (l, attributes) in out.iter_mut().enumerate().take(LANES) {
                let values = &mut attributes.values;
                for k in 0..width {
                    values[k] = acc[k][l].mul_add(inverse[l], base[k]);
                }
                values[width..].copy_from_slice(&base[width..]);
            }
            total
        }
    };
}

lanes!(lanes16, lanes16_sums, 16, 0 1 2 3 4 5 6 7 8 9 10 11 12 13 14 15);
lanes!(lanes24, lanes24_sums, 24, 0 1 2 3 4 5 6 7 8 9 10 11 12 13 14 15 16 17 18 19 20 21 22 23);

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
