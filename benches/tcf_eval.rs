//! Throughput of the texture control function.
//!
//! * `pairs/kK/N`: weights plus all 16 attributes (SPEC §3.1–3.2) over 1e6 points with N
//!   control points, k = 2 (the integer fast path) and k = 2.5 (the log path), in parallel.
//!   Criterion's element count is points × control points, so its "elem/s" is
//!   pair-evaluations per second.
//! * `full/N`: the whole TCF (attributes, texture space, the sine pattern, colour), k = 2.
//! * `marble`: full marble colours (16 control points, turbulence, six octaves) per second.
//!
//! Run with `cargo bench --bench tcf_eval`.

use criterion::{BenchmarkId, Criterion, Throughput, criterion_group, criterion_main};
use glam::DVec3;
use tcf::tcf::{ControlPoint, ControlSet, Evaluation, Scratch, Tcf};
use tcf::texture::{PatternParams, TextureKind};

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

fn bench(c: &mut Criterion) {
    let pts = points(1_000_000);
    let mut out = vec![
        Evaluation {
            value: 0.0,
            colour: [0.0; 3]
        };
        pts.len()
    ];
    let mut attributes =
        vec![tcf_of(1).attributes(DVec3::ZERO, &mut Scratch::default()); pts.len()];
    let mut group = c.benchmark_group("pairs");
    group.sample_size(10);
    for order in [2.0, 2.5] {
        for n in [4usize, 16, 64, 256] {
            let tcf = Tcf::new(
                &control_set(n, order, TextureKind::Sine, 0.0),
                PatternParams::default(),
            );
            group.throughput(Throughput::Elements((pts.len() * n) as u64));
            group.bench_with_input(BenchmarkId::new(format!("k{order}"), n), &n, |b, _| {
                b.iter(|| tcf.attributes_batch(&pts, &mut attributes))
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
