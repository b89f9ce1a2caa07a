//! How the fit's weight table grows with the number of control points: all weights
//! (exact, SPEC §3.1) against the K = 16 nearest (k-d tree, renormalised, with the bound on
//! the weight left out and its exact value at a thousand samples), at 20 000 samples.
//!
//! * `weights/exact/N`, `weights/nearest16/N` for N = 4 … 10 000 control points spread
//!   over a unit sphere, radius twice their spacing, order 2; samples on the same sphere.
//!
//! Run with `cargo bench --bench scaling`; `scripts/scaling.py` fits the log–log exponents
//! and draws the plot from criterion's estimates.

use criterion::{BenchmarkId, Criterion, criterion_group, criterion_main};
use glam::DVec3;
use tcf::fit::weights::Weighting;

const SAMPLES: usize = 20_000;
const COUNTS: [usize; 7] = [4, 16, 64, 256, 1024, 4096, 10_000];

/// `n` points spread evenly over the unit sphere (a Fibonacci lattice).
fn sphere_points(n: usize, twist: f64) -> Vec<DVec3> {
    let golden = std::f64::consts::PI * (3.0 - 5f64.sqrt());
    (0..n)
        .map(|i| {
            let z = 1.0 - 2.0 * (i as f64 + 0.5) / n as f64;
            let r = (1.0 - z * z).sqrt();
            let a = golden * i as f64 + twist;
            DVec3::new(r * a.cos(), r * a.sin(), z)
        })
        .collect()
}

fn bench(c: &mut Criterion) {
    let samples = sphere_points(SAMPLES, 0.5);
    let mut group = c.benchmark_group("weights");
    group.sample_size(10);
    for n in COUNTS {
        let positions = sphere_points(n, 0.0);
        let radius = 2.0 * (4.0 * std::f64::consts::PI / n as f64).sqrt();
        for (name, nearest) in [("exact", 0), ("nearest16", 16)] {
            let weighting = Weighting::new(&positions, 2.0, radius, nearest);
            group.bench_with_input(BenchmarkId::new(name, n), &n, |b, _| {
                b.iter(|| weighting.table(&samples))
            });
        }
    }
    group.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
