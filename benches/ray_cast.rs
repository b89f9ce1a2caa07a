//! Ray casting and rendering speed.
//!
//! * `build/1M`: building the BVH over a bumpy sphere of 1,000,000 triangles.
//! * `primary/single`: 1024 × 1024 primary rays (one per pixel, first hit) into it, in
//!   parallel, one ray at a time (as the fit casts them); criterion's "elem/s" is rays per
//!   second.
//! * `primary/packets`: the same rays row by row through `Bvh::first_hits`, which walks the
//!   tree with 8 neighbouring rays at once (as the renderer casts them).
//! * `render/1M`: a full 1024 × 1024 marble render of it (four control points with
//!   turbulence, no shading), the same rays plus the TCF at every hit.
//!
//! Run with `cargo bench --bench ray_cast`.

mod common;

use common::{bumpy_sphere, camera, marble};
use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use glam::DVec2;
use rayon::prelude::*;
use tcf::geometry::bvh::{Bvh, Ray};
use tcf::project::Photos;
use tcf::render::{Effects, Renderer};

const SIZE: u32 = 1024;

fn bench(c: &mut Criterion) {
    let mesh = bumpy_sphere(500, 1000);
    let mut group = c.benchmark_group("build");
    group.sample_size(10);
    group.bench_function("1M", |b| b.iter(|| Bvh::new(&mesh)));
    group.finish();

    let bvh = Bvh::new(&mesh);
    let camera = camera(SIZE);
    let rays: Vec<Ray> = (0..SIZE * SIZE)
        .map(|k| {
            let (origin, direction) = camera
                .ray(DVec2::new(
                    f64::from(k % SIZE) + 0.5,
                    f64::from(k / SIZE) + 0.5,
                ))
                .expect("a pinhole ray");
            Ray::new(origin, direction)
        })
        .collect();
    let hits = rays.iter().filter(|r| bvh.first_hit(r).is_some()).count();
    assert!(
        hits > rays.len() / 3,
        "the sphere fills the view: {hits} hits"
    );
    let mut group = c.benchmark_group("primary");
    group.sample_size(10);
    group.throughput(Throughput::Elements(rays.len() as u64));
    group.bench_function("single", |b| {
        b.iter(|| {
            rays.par_chunks(SIZE as usize)
                .map(|row| row.iter().filter(|r| bvh.first_hit(r).is_some()).count())
                .sum::<usize>()
        })
    });
    group.bench_function("packets", |b| {
        b.iter(|| {
            rays.par_chunks(SIZE as usize)
                .map_init(
                    || vec![None; SIZE as usize],
                    |hits, row| {
                        bvh.first_hits(row, hits);
                        hits.iter().filter(|h| h.is_some()).count()
                    },
                )
                .sum::<usize>()
        })
    });
    group.finish();

    let tcf = marble();
    let effects = Effects::from_photos(&Photos::default());
    let renderer = Renderer::new(&mesh, &bvh, &tcf, &effects);
    let mut group = c.benchmark_group("render");
    group.sample_size(10);
    group.throughput(Throughput::Elements(rays.len() as u64));
    group.bench_function("1M", |b| b.iter(|| renderer.render(&camera, || {})));
    group.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
