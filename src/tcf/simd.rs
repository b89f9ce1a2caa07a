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
