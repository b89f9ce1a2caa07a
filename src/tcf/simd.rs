//! The TCF's innermost loops over control points, and the fit's over Jacobian rows,
//! compiled for several instruction sets (AVX-512, AVX2 + FMA, the x86-64 baseline) with
//! the best one chosen at run time.
//!
//! This is the one place tcf allows `unsafe`: the `multiversion` macro calls a function
//! compiled with extra target features only after detecting them, and the AVX-512 steps
//! around the lane kernels load and store whole vectors through pointers. Every loop here is
//! element-wise or reduces with a fixed set of accumulators, and Rust never contracts
//! `a * b + c` into a fused multiply-add on its own: where a kernel wants one it says
//! `mul_add`, which is exactly rounded on every target (one instruction with FMA, the C
//! library's exact `fma` without), so every version returns bit-identical results.
#![allow(unsafe_code)]

use glam::DVec3;
use multiversion::multiversion;
use multiversion::target::match_target;

use super::weights::FastOrder;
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

/// `Lg1 + Lg2·z + … + Lg7·z⁶`, lowest power first: fdlibm's minimax coefficients
/// (`e_log.c`), with which `R = z · (Lg1 + …)` approximates
/// `ln((1+s)/(1−s)) − 2s` over s (z = s²) to 2^-58.45 for |s| ≤ 0.1716.
const LOG_SERIES: [f64; 7] = [
    6.666_666_666_666_735e-1,
    3.999_999_999_940_942e-1,
    2.857_142_874_366_239e-1,
    2.222_219_843_214_978_4e-1,
    1.818_357_216_161_805e-1,
    1.531_383_769_920_937_3e-1,
    1.479_819_860_511_658_6e-1,
];

/// `Σ_{j≤13} r^j / j!`, lowest power first.
const EXP_SERIES: [f64; 14] = [
    1.0,
    1.0,
    1.0 / 2.0,
    1.0 / 6.0,
    1.0 / 24.0,
    1.0 / 120.0,
    1.0 / 720.0,
    1.0 / 5_040.0,
    1.0 / 40_320.0,
    1.0 / 362_880.0,
    1.0 / 3_628_800.0,
    1.0 / 39_916_800.0,
    1.0 / 479_001_600.0,
    1.0 / 6_227_020_800.0,
];

/// A polynomial by Estrin's scheme, coefficients `c` from the lowest power up: neighbouring
/// terms paired by one fused multiply-add each, the pairs paired with x², then with x⁴.
/// The same operations as Horner's rule give or take three products, in a chain of four
/// steps instead of N, so that the vectorised loops calling it are not held up by the
/// latency of each step (on a processor without FMA, the baseline version pays for a
/// software `fma` instead). Written out for 2 ≤ N ≤ 16; the tests of N are constants, so
/// no step is compiled for coefficients that do not exist.
#[inline(always)]
fn estrin<const N: usize>(x: f64, c: &[f64; N]) -> f64 {
    const { assert!(N >= 2 && N <= 16) };
    let pair = |j: usize| {
        if j + 1 < N {
            c[j + 1].mul_add(x, c[j])
        } else {
            c[j]
        }
    };
    let x2 = x * x;
    let quad = |j: usize| {
        if j + 2 < N {
            pair(j + 2).mul_add(x2, pair(j))
        } else {
            pair(j)
        }
    };
    let x4 = x2 * x2;
    let low = if N > 4 {
        quad(4).mul_add(x4, quad(0))
    } else {
        quad(0)
    };
    if N <= 8 {
        return low;
    }
    let high = if N > 12 {
        quad(12).mul_add(x4, quad(8))
    } else {
        quad(8)
    };
    high.mul_add(x4 * x4, low)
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
    // As fdlibm: with f = m − 1 (exact) and s = f / (2 + f), ln m = 2 atanh s = 2s + R(s²)
    // (|s| ≤ 0.1716), written f − (f²/2 − s (f²/2 + R)) so that f, exact, carries the most.
    let f = m - 1.0;
    let s = f / (2.0 + f);
    let z = s * s;
    let r = z * estrin(z, &LOG_SERIES);
    let half_f2 = 0.5 * f * f;
    let ln_m = f - (half_f2 - s * (half_f2 + r));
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
    let p = estrin(r, &EXP_SERIES);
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

/// `h += g gᵀ` over the upper triangle of `h` (`g.len()` square, row-major), skipping
/// the rows where `g_a` is zero: one Jacobian row's share of a local `JᵀJ`. Every entry
/// adds one product, so every version gives the same bits.
#[multiversion(targets("x86_64+avx512f+avx512vl+avx2+fma", "x86_64+avx2+fma"))]
pub fn add_upper_outer_product(h: &mut [f64], g: &[f64]) {
    let width = g.len();
    for (a, &ga) in g.iter().enumerate() {
        if ga == 0.0 {
            continue;
        }
        let target = &mut h[a * width + a..(a + 1) * width];
        for (t, &gb) in target.iter_mut().zip(&g[a..]) {
            *t += ga * gb;
        }
    }
}

/// For each pair `(a, b)`, `a ≤ b`, of a run's `points` (in the order `(0, 0), (0, 1), …,
/// (0, points − 1), (1, 1), …`), the sums `Σ_r x_r[a][ka] · x_r[b]` for `ka < S`, lane by
/// lane, over the rows `rows` (each `points` vectors of `W` lanes in turn: one point's `S`
/// parameters of a Jacobian row, the lanes past `S` zero), the rows in order and those
/// where `x_r[a][ka]` is zero skipped: pair `k`'s sums are `sums[k·S + ka]`. The sums of
/// a run's `JᵀJ` block by block; every lane adds one product at a time, so every version
/// gives the same bits.
///
/// # Panics
/// If `sums` is shorter than `S` per pair, or `rows` is not whole rows of `points`.
#[multiversion(targets("x86_64+avx512f+avx512vl+avx2+fma", "x86_64+avx2+fma"))]
pub fn point_pair_sums<const S: usize, const W: usize>(
    rows: &[[f64; W]],
    points: usize,
    sums: &mut [[f64; W]],
) {
    assert!(
        points > 0 && rows.len().is_multiple_of(points),
        "whole rows"
    );
    let mut pair = 0;
    for a in 0..points {
        for b in a..points {
            let mut acc = [[0.0; W]; S];
            for row in rows.chunks_exact(points) {
                let (x, y) = (&row[a], &row[b]);
                for (acc, &x) in acc.iter_mut().zip(x) {
                    if x == 0.0 {
                        continue;
                    }
                    for (s, &y) in acc.iter_mut().zip(y) {
                        *s += x * y;
                    }
                }
            }
            sums[pair * S..(pair + 1) * S].copy_from_slice(&acc);
            pair += 1;
        }
    }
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
    /// An order in quarters, by binary exponentiation and square roots (the same operations
    /// in every lane).
    Fast(FastOrder),
    /// Any order, raised beforehand by [`lane_real_powers`]: [`LANES`] values per control
    /// point.
    Given(&'a [f64]),
}

/// `(d²)^k` for every lane, `k = whole + QUARTERS / 4`, as [`FastOrder::with_roots`] forms
/// it (`QUARTERS` a constant, so that each kernel's loop holds no test of it).
#[inline(always)]
fn fast_lane_power<const QUARTERS: u32, const L: usize>(d2: [f64; L], whole: u32) -> [f64; L] {
    let order = FastOrder {
        whole,
        quarters: QUARTERS,
    };
    let power = integer_lane_power(d2, whole);
    std::array::from_fn(|l| order.with_roots(power[l], d2[l]))
}

/// `(d²)^k` for every lane, k an integer, by binary exponentiation.
#[inline(always)]
fn integer_lane_power<const L: usize>(d2: [f64; L], k: u32) -> [f64; L] {
    let (mut result, mut base, mut k) = ([1.0; L], d2, k);
    loop {
        if k & 1 == 1 {
            for l in 0..L {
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

/// The points of a group of lanes (1 to [`LANES`], the last repeated in the spare lanes)
/// as a structure of arrays: `p[axis][lane]`.
#[inline(always)]
fn lane_coordinates(points: &[DVec3]) -> [[f64; LANES]; 3] {
    let mut p = [[0.0; LANES]; 3];
    for l in 0..LANES {
        let q = points[l.min(points.len() - 1)];
        (p[0][l], p[1][l], p[2][l]) = (q.x, q.y, q.z);
    }
    p
}

/// `q[i · LANES + l] = (|p_l − c_i|² · inv_radius2)^k = e^(k ln d²)` (0 at d² = 0) for
/// every control point i and lane l of the `points` (1 to [`LANES`]), into `q` of
/// `LANES · xs.len()`: the distances first, then the powers in loops over all of them (a
/// loop of unfixed length vectorises; eight lanes written out stay scalar).
#[multiversion(targets("x86_64+avx512f+avx512vl+avx512dq+avx2+fma", "x86_64+avx2+fma"))]
pub fn lane_real_powers(
    points: &[DVec3],
    xs: &[f64],
    ys: &[f64],
    zs: &[f64],
    inv_radius2: f64,
    k: f64,
    q: &mut [f64],
) {
    let p = match_target! {
        // SAFETY: this version runs only where AVX-512F was detected.
        "x86_64+avx512f" => unsafe { x86_avx512::lane_coordinates(points) },
        _ => lane_coordinates(points),
    };
    for ((lanes, x), (y, z)) in q.chunks_exact_mut(LANES).zip(xs).zip(ys.iter().zip(zs)) {
        for l in 0..LANES {
            let (dx, dy, dz) = (p[0][l] - x, p[1][l] - y, p[2][l] - z);
            lanes[l] = dz.mul_add(dz, dy.mul_add(dy, dx * dx)) * inv_radius2;
        }
    }
    for v in q.iter_mut() {
        *v = k * ln(*v);
    }
    for v in q.iter_mut() {
        *v = exp(*v);
    }
}

/// Per lane l of the sums `acc[k][l]` (attribute k), `out[l]` gets the attributes
/// `acc[k][l] · inverse[l] + base[k]` (one fused multiply-add), those past `W` (or past
/// [`MAX_ATTRIBUTES`]) `base`'s; as many lanes as `out` holds, at most [`LANES`].
#[inline(always)]
fn store_lanes<const W: usize>(
    acc: &[[f64; LANES]; W],
    inverse: &[f64; LANES],
    base: &[f64; MAX_ATTRIBUTES],
    out: &mut [Attributes],
) {
    let width = MAX_ATTRIBUTES.min(W);
    for (l, attributes) in out.iter_mut().enumerate().take(LANES) {
        let values = &mut attributes.values;
        for k in 0..width {
            values[k] = acc[k][l].mul_add(inverse[l], base[k]);
        }
        values[width..].copy_from_slice(&base[width..]);
    }
}

/// The AVX-512 forms of the two steps around the lane kernels' sums, which move values and
/// round nothing (the one product is the same fused multiply-add), so that they give the
/// portable steps' results bit for bit:
///
/// * [`store_lanes`](x86_avx512::store_lanes): the sums of 8 attributes for the 8 lanes are
///   one 8 × 8 block of registers, transposed by 24 shuffles, so that each lane's
///   attributes leave in one vector store. The compiler's version of the loop gathers each
///   lane's attributes from memory instead, which at few control points took two thirds of
///   the kernel;
/// * [`lane_coordinates`](x86_avx512::lane_coordinates): the points' coordinates in, by
///   permutations of whole vectors.
#[cfg(target_arch = "x86_64")]
mod x86_avx512 {
    use std::arch::x86_64::{
        __m512d, __m512i, _mm512_fmadd_pd, _mm512_loadu_pd, _mm512_mask_storeu_pd,
        _mm512_permutex2var_pd, _mm512_set_epi64, _mm512_set1_pd, _mm512_shuffle_f64x2,
        _mm512_storeu_pd, _mm512_unpackhi_pd, _mm512_unpacklo_pd,
    };

    use glam::DVec3;

    use super::{Attributes, LANES, MAX_ATTRIBUTES};

    /// Rows `rows[k]` (8 lanes each) as columns: `result[l][k] = rows[k][l]`.
    #[inline]
    #[target_feature(enable = "avx512f")]
    fn transpose(rows: [__m512d; 8]) -> [__m512d; 8] {
        // Pairs of rows interleaved: (r0[0], r1[0], r0[2], r1[2], …) and the odd lanes.
        let a: [__m512d; 8] = std::array::from_fn(|i| {
            let (x, y) = (rows[i & !1], rows[i | 1]);
            if i % 2 == 0 {
                _mm512_unpacklo_pd(x, y)
            } else {
                _mm512_unpackhi_pd(x, y)
            }
        });
        // Quadruples: lanes {0, 4} of rows 0–3 from a[0] and a[2], {2, 6} likewise, and so on.
        let low: __m512i = _mm512_set_epi64(13, 12, 5, 4, 9, 8, 1, 0);
        let high: __m512i = _mm512_set_epi64(15, 14, 7, 6, 11, 10, 3, 2);
        let pick = |x: __m512d, y: __m512d, even: bool| {
            _mm512_permutex2var_pd(x, if even { low } else { high }, y)
        };
        // b[0]: lanes 0 and 4 of rows 0–3; b[1]: lanes 2, 6; b[2]: 1, 5; b[3]: 3, 7; then
        // the same for rows 4–7.
        let b = [
            pick(a[0], a[2], true),
            pick(a[0], a[2], false),
            pick(a[1], a[3], true),
            pick(a[1], a[3], false),
            pick(a[4], a[6], true),
            pick(a[4], a[6], false),
            pick(a[5], a[7], true),
            pick(a[5], a[7], false),
        ];
        // Lane l: the half of b for rows 0–3 beside the half for rows 4–7.
        let lower = |i: usize| _mm512_shuffle_f64x2::<0b01_00_01_00>(b[i], b[i + 4]);
        let upper = |i: usize| _mm512_shuffle_f64x2::<0b11_10_11_10>(b[i], b[i + 4]);
        [
            lower(0),
            lower(2),
            lower(1),
            lower(3),
            upper(0),
            upper(2),
            upper(1),
            upper(3),
        ]
    }

    /// [`super::lane_coordinates`]: a full group's 24 coordinates loaded as three vectors
    /// and sorted into x, y and z by two permutations each, so that the kernel finds them
    /// in registers (built from single values in memory, each vector's load waited for the
    /// stores before it). Always inlined (which a function with target features cannot
    /// ask for), so that the coordinates never leave the registers.
    ///
    /// # Safety
    /// Only for a processor with AVX-512F.
    #[inline(always)]
    pub unsafe fn lane_coordinates(points: &[DVec3]) -> [[f64; LANES]; 3] {
        if points.len() != LANES {
            return super::lane_coordinates(points);
        }
        // SAFETY: `DVec3` is `repr(C)` of three f64, so 8 points are 24 f64 in a row; the
        // caller has AVX-512F.
        let [v0, v1, v2] = std::array::from_fn(|i| unsafe {
            _mm512_loadu_pd(points.as_ptr().cast::<f64>().add(8 * i))
        });
        // Axis a of point l is value 3l + a of the 24: lanes 0–5 (or 0–4) from v0 and v1
        // (indices 8–15 pick v1), then the rest from v2.
        // SAFETY (of the intrinsics): the caller has AVX-512F.
        let axis = |first: [i64; 8], second: [i64; 8]| unsafe {
            let index =
                |i: [i64; 8]| _mm512_set_epi64(i[7], i[6], i[5], i[4], i[3], i[2], i[1], i[0]);
            let partial = _mm512_permutex2var_pd(v0, index(first), v1);
            let whole = _mm512_permutex2var_pd(partial, index(second), v2);
            // A vector of 8 f64 and an array of 8 f64 have the same bits.
            std::mem::transmute::<__m512d, [f64; LANES]>(whole)
        };
        [
            axis([0, 3, 6, 9, 12, 15, 0, 0], [0, 1, 2, 3, 4, 5, 10, 13]),
            axis([1, 4, 7, 10, 13, 0, 0, 0], [0, 1, 2, 3, 4, 8, 11, 14]),
            axis([2, 5, 8, 11, 14, 0, 0, 0], [0, 1, 2, 3, 4, 9, 12, 15]),
        ]
    }

    /// [`super::store_lanes`], bit for bit.
    #[inline]
    #[target_feature(enable = "avx512f")]
    pub fn store_lanes<const W: usize>(
        acc: &[[f64; LANES]; W],
        inverse: &[f64; LANES],
        base: &[f64; MAX_ATTRIBUTES],
        out: &mut [Attributes],
    ) {
        let width = MAX_ATTRIBUTES.min(W);
        let lanes = out.len().min(LANES);
        // SAFETY: `inverse` holds 8 values.
        let inverse = unsafe { _mm512_loadu_pd(inverse.as_ptr()) };
        for block in 0..width.div_ceil(8) {
            let rows: [__m512d; 8] = std::array::from_fn(|i| {
                let k = (8 * block + i).min(W - 1);
                // SAFETY: `acc[k]` holds 8 values.
                let sums = unsafe { _mm512_loadu_pd(acc[k].as_ptr()) };
                _mm512_fmadd_pd(sums, inverse, _mm512_set1_pd(base[k.min(width - 1)]))
            });
            let columns = transpose(rows);
            let count = (width - 8 * block).min(8);
            for (l, column) in columns.into_iter().enumerate().take(lanes) {
                let target = out[l].values[8 * block..].as_mut_ptr();
                if count == 8 {
                    // SAFETY: `values` holds 8 more from `8 · block` (`8 · block + 8 ≤ width`).
                    unsafe { _mm512_storeu_pd(target, column) };
                } else {
                    // SAFETY: the mask writes the `count` values `values` still holds.
                    unsafe { _mm512_mask_storeu_pd(target, (1u8 << count) - 1, column) };
                }
            }
        }
        for attributes in out.iter_mut().take(lanes) {
            attributes.values[width..].copy_from_slice(&base[width..]);
        }
    }
}

/// `acc[l] += f[l] · a` for every lane.
#[inline(always)]
fn lanes_fma<const L: usize>(acc: &mut [f64; L], f: &[f64; L], a: f64) {
    for l in 0..L {
        acc[l] = f[l].mul_add(a, acc[l]);
    }
}

/// Lanes the kernels' sums take at once without AVX-512: four, one 256-bit register each,
/// so that the sixteen sums fit AVX2's sixteen registers (eight lanes, two registers a sum,
/// spill).
const NARROW_LANES: usize = 4;
const _: () = assert!(LANES.is_multiple_of(NARROW_LANES));

/// Where the lane kernels' sums over `L` lanes and `W` attributes go once they are made.
/// A trait, not a closure, so that its one method can be always inlined: a closure holding
/// the AVX-512 store was compiled apart, and the sums went to it through memory.
trait SumsSink<const L: usize, const W: usize> {
    type Output;
    /// `(sums per attribute and lane, basis sum per lane)`.
    fn take(self, sums: ([[f64; L]; W], [f64; L])) -> Self::Output;
}

/// The attributes of a whole group of lanes stored by [`x86_avx512::store_lanes`];
/// returns the basis sums.
#[cfg(target_arch = "x86_64")]
struct StoreAvx512<'a> {
    base: &'a [f64; MAX_ATTRIBUTES],
    out: &'a mut [Attributes],
}

#[cfg(target_arch = "x86_64")]
impl<'a> StoreAvx512<'a> {
    /// # Safety
    /// Only for a processor with AVX-512F.
    #[inline(always)]
    unsafe fn new(base: &'a [f64; MAX_ATTRIBUTES], out: &'a mut [Attributes]) -> Self {
        Self { base, out }
    }
}

#[cfg(target_arch = "x86_64")]
impl<const W: usize> SumsSink<LANES, W> for StoreAvx512<'_> {
    type Output = [f64; LANES];
    #[inline(always)]
    fn take(self, (acc, total): ([[f64; LANES]; W], [f64; LANES])) -> [f64; LANES] {
        let inverse = total.map(|t| 1.0 / t);
        // SAFETY: `StoreAvx512::new` was called, on its contract, on a processor with
        // AVX-512F.
        unsafe { x86_avx512::store_lanes(&acc, &inverse, self.base, self.out) };
        total
    }
}

/// The sums of [`NARROW_LANES`] lanes from `first` on, copied into those of a whole group.
struct MergeInto<'a, const W: usize> {
    acc: &'a mut [[f64; LANES]; W],
    total: &'a mut [f64; LANES],
    first: usize,
}

impl<const W: usize> SumsSink<NARROW_LANES, W> for MergeInto<'_, W> {
    type Output = ();
    #[inline(always)]
    fn take(self, (acc, total): ([[f64; NARROW_LANES]; W], [f64; NARROW_LANES])) {
        let lanes = self.first..self.first + NARROW_LANES;
        for (row, part) in self.acc.iter_mut().zip(&acc) {
            row[lanes.clone()].copy_from_slice(part);
        }
        self.total[lanes].copy_from_slice(&total);
    }
}

/// Kernels over [`LANES`] points at once, vectorised across the points: every control point
/// i (positions `xs, ys, zs`, attribute row `rows[i]` of width `$w`) is taken once for all
/// lanes. The row's attributes are listed one statement each (`$k`): written as a loop
/// over them, LLVM vectorises along the row instead and keeps the sums in memory,
/// gathering and scattering them (measured: 5× slower).
macro_rules! lanes {
    ($name:ident, $narrow:ident, $sums:ident, $dispatch:ident, $w:literal, $($k:literal)*) => {
        /// The sums of the kernel of the same width over `L` lanes, with `(d²)^k` from
        /// `power(d², i)` at control point i: per attribute and lane `Σ_i f_i · rows[i]`,
        /// and per lane `Σ_i f_i`. Always inlined, so that each power is compiled into a
        /// loop of its own (a test of the power inside the loop keeps the sums in memory).
        #[inline(always)]
        fn $sums<const L: usize>(
            p: &[[f64; L]; 3],
            (xs, ys, zs): (&[f64], &[f64], &[f64]),
            inv_radius2: f64,
            rows: &[[f64; $w]],
            power: impl Fn([f64; L], usize) -> [f64; L],
        ) -> ([[f64; L]; $w], [f64; L]) {
            let mut acc = [[0.0; L]; $w];
            let mut total = [0.0; L];
            let controls = rows.iter().zip(xs).zip(ys.iter().zip(zs));
            for (i, ((row, x), (y, z))) in controls.enumerate() {
                let mut d2 = [0.0; L];
                for l in 0..L {
                    let (dx, dy, dz) = (p[0][l] - x, p[1][l] - y, p[2][l] - z);
                    d2[l] = dz.mul_add(dz, dy.mul_add(dy, dx * dx)) * inv_radius2;
                }
                let q = power(d2, i);
                let mut f = [0.0; L];
                for l in 0..L {
                    f[l] = 1.0 / (1.0 + q[l]);
                    total[l] += f[l];
                }
                $(lanes_fma(&mut acc[$k], &f, row[$k]);)*
            }
            (acc, total)
        }

        /// The sums above for the lanes `first..first + L` of a group, with the power chosen,
        /// handed to `sink` where they are made: merged first into one set of sums, each power's
        /// were copied there through memory.
        #[inline(always)]
        fn $dispatch<const L: usize, S: SumsSink<L, $w>>(
            p: &[[f64; L]; 3],
            c: (&[f64], &[f64], &[f64]),
            inv_radius2: f64,
            rows: &[[f64; $w]],
            (power, first): (Power, usize),
            sink: S,
        ) -> S::Output {
            match power {
                Power::Fast(FastOrder { whole: 2, quarters: 0 }) => {
                    sink.take($sums(p, c, inv_radius2, rows, |d2, _| d2.map(|d| d * d)))
                }
                Power::Fast(FastOrder { whole, quarters }) => match quarters {
                    0 => sink.take($sums(p, c, inv_radius2, rows, |d2, _| {
                        fast_lane_power::<0, L>(d2, whole)
                    })),
                    1 => sink.take($sums(p, c, inv_radius2, rows, |d2, _| {
                        fast_lane_power::<1, L>(d2, whole)
                    })),
                    2 => sink.take($sums(p, c, inv_radius2, rows, |d2, _| {
                        fast_lane_power::<2, L>(d2, whole)
                    })),
                    _ => sink.take($sums(p, c, inv_radius2, rows, |d2, _| {
                        fast_lane_power::<3, L>(d2, whole)
                    })),
                },
                Power::Given(q) => sink.take($sums(p, c, inv_radius2, rows, |_, i| {
                    let mut lanes = [0.0; L];
                    let start = i * LANES + first;
                    lanes.copy_from_slice(&q[start..start + L]);
                    lanes
                })),
            }
        }

        /// For the `points` (1 to [`LANES`], one lane each; spare lanes repeat the last):
        /// `f_i = 1 / (1 + (|p − c_i|² · inv_radius2)^k)` and per lane the attributes
        /// `base + Σ_i f_i · rows[i] / Σ_i f_i` into `out[lane]` (as many lanes as `out`
        /// holds, at most [`LANES`]; attributes past the row's width are `base`'s); returns
        /// `Σ_i f_i` per lane. A `q` that overflows gives `f = 0`; the caller checks the
        /// sums for lanes where that is not exact. Without AVX-512 the sums are taken
        /// [`NARROW_LANES`] lanes at a time; every lane's result is the same either way.
        #[multiversion(targets(
            "x86_64+avx512f+avx512vl+avx512dq+avx2+fma",
            "x86_64+avx2+fma"
        ))]
        #[allow(clippy::too_many_arguments)]
        pub fn $name(
            points: &[DVec3],
            xs: &[f64],
            ys: &[f64],
            zs: &[f64],
            inv_radius2: f64,
            power: Power,
            rows: &[[f64; $w]],
            base: &[f64; MAX_ATTRIBUTES],
            out: &mut [Attributes],
        ) -> [f64; LANES] {
            match_target! {
                "x86_64+avx512f" => {
                    // SAFETY: this version runs only where AVX-512F was detected.
                    let (p, store) = unsafe {
                        (x86_avx512::lane_coordinates(points), StoreAvx512::new(base, out))
                    };
                    $dispatch(&p, (xs, ys, zs), inv_radius2, rows, (power, 0), store)
                }
                _ => $narrow(points, xs, ys, zs, inv_radius2, power, rows, base, out),
            }
        }

        /// The kernel above without AVX-512: the sums [`NARROW_LANES`] lanes at a time, each
        /// lane's result the same as with AVX-512 (a function of its own so that the tests
        /// run it on any processor).
        #[inline(always)]
        #[allow(clippy::too_many_arguments)]
        fn $narrow(
            points: &[DVec3],
            xs: &[f64],
            ys: &[f64],
            zs: &[f64],
            inv_radius2: f64,
            power: Power,
            rows: &[[f64; $w]],
            base: &[f64; MAX_ATTRIBUTES],
            out: &mut [Attributes],
        ) -> [f64; LANES] {
            let p = lane_coordinates(points);
            let mut acc = [[0.0; LANES]; $w];
            let mut total = [0.0; LANES];
            for first in (0..LANES).step_by(NARROW_LANES) {
                let part: [[f64; NARROW_LANES]; 3] =
                    std::array::from_fn(|axis| std::array::from_fn(|l| p[axis][first + l]));
                let sink = MergeInto {
                    acc: &mut acc,
                    total: &mut total,
                    first,
                };
                $dispatch(&part, (xs, ys, zs), inv_radius2, rows, (power, first), sink);
            }
            let inverse = total.map(|t| 1.0 / t);
            store_lanes(&acc, &inverse, base, out);
            total
        }
    };
}

lanes!(lanes16, lanes16_narrow, lanes16_sums, lanes16_dispatch, 16, 0 1 2 3 4 5 6 7 8 9 10 11 12 13 14 15);
lanes!(lanes24, lanes24_narrow, lanes24_sums, lanes24_dispatch, 24, 0 1 2 3 4 5 6 7 8 9 10 11 12 13 14 15 16 17 18 19 20 21 22 23);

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
mod tests;
