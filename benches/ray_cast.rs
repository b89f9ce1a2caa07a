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

use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use glam::{DQuat, DVec2, DVec3};
use rayon::prelude::*;
use tcf::geometry::bvh::{Bvh, Ray};
use tcf::geometry::camera::{CameraModel, Intrinsics, Pose, PosedCamera};
use tcf::geometry::mesh::Mesh;
use tcf::project::Photos;
use tcf::render::{Effects, Renderer};
use tcf::tcf::{ControlSet, Tcf};
use tcf::texture::PatternParams;

const SIZE: u32 = 1024;

/// A sphere of radius ~1 with small bumps, `2 · rings · segments` triangles.
fn bumpy_sphere(rings: u32, segments: u32) -> Mesh {
    let mut positions = Vec::new();
    for i in 0..=rings {
        let theta = std::f64::consts::PI * f64::from(i) / f64::from(rings);
        for j in 0..segments {
            let phi = std::f64::consts::TAU * f64::from(j) / f64::from(segments);
            let r = 1.0 + 0.02 * (7.0 * theta).sin() * (11.0 * phi).cos();
            positions.push(
                DVec3::new(
                    theta.sin() * phi.cos(),
                    theta.sin() * phi.sin(),
                    theta.cos(),
                ) * r,
            );
        }
    }
    let index = |i: u32, j: u32| i * segments + j % segments;
    let mut triangles = Vec::new();
    for i in 0..rings {
        for j in 0..segments {
            triangles.push([index(i, j), index(i + 1, j), index(i + 1, j + 1)]);
            triangles.push([index(i, j), index(i + 1, j + 1), index(i, j + 1)]);
        }
    }
    Mesh::with_computed_normals(positions, triangles)
}

fn camera() -> PosedCamera {
    // 3 units from the centre along −y, looking at it (R maps world −y... to camera +z).
    let rotation = DQuat::from_rotation_x(std::f64::consts::FRAC_PI_2);
    let pose = Pose {
        rotation,
        translation: -(rotation * DVec3::new(0.0, -3.0, 0.0)),
    };
    PosedCamera {
        intrinsics: Intrinsics::from_colmap(
            CameraModel::Pinhole,
            SIZE,
            SIZE,
            &[1100.0, 1100.0, 512.0, 512.0],
        ),
        pose,
    }
}

fn bench(c: &mut Criterion) {
    let mesh = bumpy_sphere(500, 1000);
    let mut group = c.benchmark_group("build");
    group.sample_size(10);
    group.bench_function("1M", |b| b.iter(|| Bvh::new(&mesh)));
    group.finish();

    let bvh = Bvh::new(&mesh);
    let camera = camera();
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

    let controls = ControlSet::from_json(
        r#"{"radius": 0.5, "control_points": [
          {"position": [0, -1, 0], "rotation": [0, 30, 10], "scale": [0.3, 0.3, 0.3], "turbulence": 0.4},
          {"position": [1, 0, 0], "rotation": [10, 0, 60], "scale": [0.2, 0.3, 0.3], "turbulence": 0.6},
          {"position": [0, 0, 1], "rotation": [0, 0, -30], "scale": [0.4, 0.3, 0.3], "turbulence": 0.3},
          {"position": [-1, 0, 0], "rotation": [0, 45, 0], "scale": [0.3, 0.3, 0.3], "turbulence": 0.5}]}"#,
        std::path::Path::new("bench"),
    )
    .expect("valid");
    let tcf = Tcf::new(&controls, PatternParams::default());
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
