//! Throughput of the texture control function.
//!
//! * `pairs/kK/N`: weights plus all 16 attributes (SPEC §3.1–3.2) over 1e6 points with N
//!   control points, k = 2 (the fast path's integer powers), k = 2.5 (the fast path's
//!   square roots) and k = 2.3 (the real-order path, `e^(k ln d²)`), in parallel,
//!   in blocks of 16 384 points into one reused buffer (as the numpy peer runs).
//!   Criterion's element count is points × control points, so its "elem/s" is
//!   pair-evaluations per second.
//! * `full/N`: the whole TCF (attributes, texture space, the sine pattern, colour), k = 2.
//! * `marble`: full marble colours (16 control points, turbulence, six octaves) per second.
//! * `peak/fma`: the compiled-loop limit of this machine, f64 FLOPs per second: independent
//!   fused multiply-adds on every core, in the widest vectors the processor has, as a loop
//!   compiled like tcf's kernels reaches it (the share of it the pairs reach is printed by
//!   `scripts/bench-peers.sh`).
//!
//! Run with `cargo bench --bench tcf_eval`.

#![allow(unsafe_code)] // The peak loop calls intrinsics of the detected instruction set.

use criterion::{BenchmarkId, Criterion, Throughput, criterion_group, criterion_main};
use glam::DVec3;
use rayon::prelude::*;
use tcf::tcf::{ControlPoint, ControlSet, Evaluation, Scratch, Tcf};
use tcf::texture::{PatternParams, TextureKind};

/// Points per block of the `pairs` benchmark, as `scripts/peers/tcf_numpy.py` has them.
const PAIR_BLOCK: usize = 16_384;

fn control_set(n: usize, order: f64, texture: TextureKind, turbulence: f64) -> ControlSet {
    let control_points = (0..n)
        .map(|i| {
            let t = i as f64;
            ControlPoint {
                position: [
                    (t * 0.618).fract() * 10.0 - 5.0,
                    (t * 0.414).fract() * 10.0 - 5.0,
                    (t * 0.732).fract() * 2.0,
                ],
                texture,
                colour1: [0.9, 0.88, 0.85],
                colour2: [0.2, 0.22, 0.3],
                turbulence,
                scale: [1.0 + (t * 0.3).fract(), 1.0, 1.0],
                rotation: [0.0, 10.0 * t, 37.0 * t],
                offset: [0.0; 3],
                uncertainty: None,
            }
        })
        .collect();
    ControlSet {
        version: 1,
        order,
        radius: 2.0,
        control_points,
        fit: None,
    }
}

fn tcf_of(n: usize) -> Tcf {
    Tcf::new(
        &control_set(n, 2.0, TextureKind::Sine, 0.0),
        PatternParams::default(),
    )
}

fn points(count: usize) -> Vec<DVec3> {
    (0..count)
        .map(|i| {
            let t = i as f64;
            DVec3::new(
                (t * 0.000_123).fract() * 12.0 - 6.0,
                (t * 0.377).fract() * 12.0 - 6.0,
                (t * 0.051).fract() * 3.0,
            )
        })
        .collect()
}

/// Independent chains of fused multiply-adds, so none waits on another.
const CHAINS: usize = 16;
/// Multiply-adds per chain and lane in one call.
const ROUNDS: usize = 1 << 20;

/// `ROUNDS` rounds of `CHAINS` vector multiply-adds in the widest vectors the processor
/// has; returns the FLOPs done and a sum of the chains (so none of the work can be
/// dropped). Written with intrinsics: LLVM turns the same loop over arrays into scalar
/// multiply-adds.
fn fma_rounds(seed: f64) -> (u64, f64) {
    use std::arch::x86_64::*;
    /// One round per chain, 8 lanes.
    #[target_feature(enable = "avx512f")]
    fn wide(seed: f64) -> f64 {
        let (a, b) = (_mm512_set1_pd(0.999_999), _mm512_set1_pd(1e-7));
        let mut acc = [_mm512_set1_pd(seed); CHAINS];
        for _ in 0..ROUNDS {
            for v in &mut acc {
                *v = _mm512_fmadd_pd(*v, a, b);
            }
        }
        _mm512_reduce_add_pd(
            acc.into_iter()
                .fold(_mm512_setzero_pd(), |s, v| _mm512_add_pd(s, v)),
        )
    }
    /// One round per chain, 4 lanes.
    #[target_feature(enable = "avx2,fma")]
    fn narrow(seed: f64) -> f64 {
        let (a, b) = (_mm256_set1_pd(0.999_999), _mm256_set1_pd(1e-7));
        let mut acc = [_mm256_set1_pd(seed); CHAINS];
        for _ in 0..ROUNDS {
            for v in &mut acc {
                *v = _mm256_fmadd_pd(*v, a, b);
            }
        }
        let mut lanes = [0.0; 4];
        for v in acc {
            let mut out = [0.0; 4];
            // SAFETY: `out` holds the 4 doubles the store writes.
            unsafe { _mm256_storeu_pd(out.as_mut_ptr(), v) };
            (0..4).for_each(|l| lanes[l] += out[l]);
        }
        lanes.iter().sum()
    }
    let flops = |lanes: usize| (ROUNDS * CHAINS * lanes * 2) as u64;
    if is_x86_feature_detected!("avx512f") {
        // SAFETY: the processor has AVX-512F (checked above).
        (flops(8), unsafe { wide(seed) })
    } else if is_x86_feature_detected!("avx2") && is_x86_feature_detected!("fma") {
        // SAFETY: the processor has AVX2 and FMA (checked above).
        (flops(4), unsafe { narrow(seed) })
    } else {
        let mut acc = [seed; CHAINS];
        for _ in 0..ROUNDS {
            for v in &mut acc {
                *v = v.mul_add(0.999_999, 1e-7);
            }
        }
        (flops(1), acc.iter().sum())
    }
}

fn bench(c: &mut Criterion) {
    let mut group = c.benchmark_group("peak");
    group.sample_size(10);
    let threads = rayon::current_num_threads();
    group.throughput(Throughput::Elements(threads as u64 * fma_rounds(0.0).0));
    group.bench_function("fma", |b| {
        b.iter(|| {
            (0..threads)
                .into_par_iter()
                .map(|t| fma_rounds(t as f64).1)
                .sum::<f64>()
        })
    });
    group.finish();

    let pts = points(1_000_000);
    let mut out = vec![
        Evaluation {
            value: 0.0,
            colour: [0.0; 3]
        };
        pts.len()
    ];
    // The points in blocks of PAIR_BLOCK, each block's attributes into one reused buffer,
    // as the numpy peer runs (its blocks of 16 384 points): what is measured is the
    // evaluation, not the writing of 168 MB of attributes to memory.
    let mut attributes =
        vec![tcf_of(1).attributes(DVec3::ZERO, &mut Scratch::default()); PAIR_BLOCK];
    let mut group = c.benchmark_group("pairs");
    group.sample_size(10);
    for order in [2.0, 2.5, 2.3] {
        for n in [4usize, 16, 64, 256] {
            let tcf = Tcf::new(
                &control_set(n, order, TextureKind::Sine, 0.0),
                PatternParams::default(),
            );
            group.throughput(Throughput::Elements((pts.len() * n) as u64));
            group.bench_with_input(BenchmarkId::new(format!("k{order}"), n), &n, |b, _| {
                b.iter(|| {
                    // The loop runs on a worker of the pool (as a renderer's rows do), so
                    // that each block's tasks are not sent in from outside and waited for.
                    rayon::scope(|_| {
                        for block in pts.chunks(PAIR_BLOCK) {
                            tcf.attributes_batch(block, &mut attributes[..block.len()]);
                        }
                    })
                })
            });
        }
    }
    group.finish();
    let mut group = c.benchmark_group("full");
    group.sample_size(10);
    for n in [4usize, 16, 64, 256] {
        let tcf = Tcf::new(
            &control_set(n, 2.0, TextureKind::Sine, 0.0),
            PatternParams::default(),
        );
        group.throughput(Throughput::Elements((pts.len() * n) as u64));
        group.bench_with_input(BenchmarkId::from_parameter(n), &n, |b, _| {
            b.iter(|| tcf.evaluate_batch(&pts, &mut out))
        });
    }
    group.finish();
    let mut group = c.benchmark_group("marble");
    group.sample_size(10);
    let tcf = Tcf::new(
        &control_set(16, 2.0, TextureKind::Marble, 0.4),
        PatternParams::default(),
    );
    group.throughput(Throughput::Elements(pts.len() as u64));
    group.bench_function("colours/16", |b| {
        b.iter(|| tcf.evaluate_batch(&pts, &mut out))
    });
    group.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
