//! How the work grows with the size of the problem, for `scripts/scaling.py`:
//!
//! * `weights/exact/N`, `weights/nearest16/N`: the fit's weight table at 20 000 samples for
//!   N = 4 … 10 000 control points spread over a unit sphere (radius twice their spacing,
//!   order 2): all weights (exact, SPEC §3.1) against the K = 16 nearest (k-d tree,
//!   renormalised, with the bound on the weight left out and its exact value at a thousand
//!   samples);
//! * `observations/M`: one linearisation of the fit (every residual, its Jacobian and the
//!   normal equations) for M = 1e3 … 1e6 direction samples on the unit sphere, 16 sine
//!   control points, their rotations (48 parameters), all weights;
//! * `mesh/build/T`, `mesh/render/T`: the BVH and a 256 × 256 marble render of a bumpy
//!   sphere of T ≈ 1e3 … 1e7 triangles;
//! * `image/W`: a W × W marble render (W = 128 … 2048) of the 1e5-triangle sphere.
//!
//! Run with `cargo bench --bench scaling`; `scripts/scaling.py` fits the log–log exponents
//! and draws the plots from criterion's estimates.

mod common;

use common::{bumpy_sphere, camera, marble, sphere_points};
use criterion::{BenchmarkId, Criterion, criterion_group, criterion_main};
use glam::{DVec2, DVec3};
use nalgebra::DVector;
use tcf::fit::lm::NormalEquations;
use tcf::fit::observations::{Dropped, Observations, Sample};
use tcf::fit::problem::{GeometricProblem, Layout, ResidualSettings, Textures};
use tcf::fit::weights::{WeightTable, Weighting};
use tcf::geometry::bvh::Bvh;
use tcf::project::{FitField, Loss, Photos};
use tcf::render::{Effects, Renderer};
use tcf::tcf::{ControlPoint, ControlSet};
use tcf::texture::{PatternParams, TextureKind};

const SAMPLES: usize = 20_000;
const COUNTS: [usize; 7] = [4, 16, 64, 256, 1024, 4096, 10_000];
const OBSERVATIONS: [usize; 4] = [1_000, 10_000, 100_000, 1_000_000];
/// Rings and segments of the bumpy spheres: 2 · rings · segments ≈ 1e3 … 1e7 triangles.
const MESHES: [(u32, u32); 5] = [(22, 23), (70, 72), (223, 224), (707, 707), (2236, 2236)];
const IMAGES: [u32; 5] = [128, 256, 512, 1024, 2048];

fn weights(c: &mut Criterion) {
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

/// `m` direction samples on the unit sphere, seen at 300 pixels per unit, with strokes in
/// every direction, weighed by the control points at `positions`.
fn observations(m: usize, positions: &[DVec3], radius: f64) -> Observations {
    let directions: Vec<Sample> = sphere_points(m, 0.3)
        .into_iter()
        .enumerate()
        .map(|(i, p)| {
            let (u, v) = p.any_orthonormal_pair();
            Sample {
                photo: 0,
                stroke: i / 20,
                pixel: DVec2::ZERO,
                position: p,
                normal: p,
                pixel_rows: [u * 300.0, v * 300.0],
                image_gradient_rows: [u * 300.0, v * 300.0],
                tangent: DVec2::from_angle(i as f64 * 0.7),
                view_cosine: 0.9,
            }
        })
        .collect();
    let samples: Vec<DVec3> = directions.iter().map(|s| s.position).collect();
    Observations {
        direction_weights: Weighting::new(positions, 2.0, radius, 0).table(&samples),
        directions,
        levels: Vec::new(),
        strokes: Vec::new(),
        control_points: positions.len(),
        level_weights: WeightTable::default(),
        dropped: Dropped::default(),
        spacing_px: 4.0,
        level_stride: 1,
        outside_mask_strokes: Vec::new(),
    }
}

fn linearisation(c: &mut Criterion) {
    let positions = sphere_points(16, 0.0);
    let radius = 2.0 * (4.0 * std::f64::consts::PI / 16.0).sqrt();
    let base = ControlSet {
        version: 1,
        order: 2.0,
        radius,
        control_points: positions
            .iter()
            .enumerate()
            .map(|(i, p)| ControlPoint {
                position: p.to_array(),
                texture: TextureKind::Sine,
                rotation: [10.0 * i as f64, 20.0, 37.0 * i as f64],
                scale: [0.3, 1.0, 1.0],
                colour1: [0.9, 0.88, 0.85],
                colour2: [0.2, 0.22, 0.3],
                turbulence: 0.0,
                offset: [0.0; 3],
                uncertainty: None,
            })
            .collect(),
        fit: None,
    };
    let mut group = c.benchmark_group("observations");
    group.sample_size(10);
    for m in OBSERVATIONS {
        let obs = observations(m, &positions, radius);
        let layout = Layout::new(&[FitField::Rotation], positions.len());
        let start = layout.pack(&base);
        let problem = GeometricProblem {
            observations: &obs,
            layout,
            base: base.clone(),
            textures: Textures::single(TextureKind::Sine, positions.len()),
            params: PatternParams::default(),
            turbulence_on: false,
            settings: ResidualSettings {
                directions: true,
                levels: None,
                crest: 0.25,
                loss: Loss::Cauchy,
                direction_scale: 0.2,
                level_scale_px: 1.5,
                prior_weight: 0.0,
                smoothness_weight: 0.0,
                exact_phase_gradient: true,
            },
            start: start.clone(),
            rotation_prior: Vec::new(),
            neighbours: Vec::new(),
            photometric: None,
            nearest: 0,
            ties: Vec::new(),
            far_field: None,
            normal_plan: Default::default(),
            block_pool: Default::default(),
        };
        let x: DVector<f64> = start;
        group.bench_with_input(BenchmarkId::from_parameter(m), &m, |b, _| {
            b.iter(|| problem.linearise(&x).expect("finite"))
        });
    }
    group.finish();
}

fn meshes_and_images(c: &mut Criterion) {
    let tcf = marble();
    let effects = Effects::from_photos(&Photos::default());
    let mut group = c.benchmark_group("mesh");
    group.sample_size(10);
    for (rings, segments) in MESHES {
        let mesh = bumpy_sphere(rings, segments);
        let triangles = 2 * rings as usize * segments as usize;
        group.bench_with_input(BenchmarkId::new("build", triangles), &triangles, |b, _| {
            b.iter(|| Bvh::new(&mesh))
        });
        let bvh = Bvh::new(&mesh);
        let renderer = Renderer::new(&mesh, &bvh, &tcf, &effects);
        let view = camera(256);
        group.bench_with_input(BenchmarkId::new("render", triangles), &triangles, |b, _| {
            b.iter(|| renderer.render(&view, || {}))
        });
    }
    group.finish();
    let (rings, segments) = MESHES[2];
    let mesh = bumpy_sphere(rings, segments);
    let bvh = Bvh::new(&mesh);
    let renderer = Renderer::new(&mesh, &bvh, &tcf, &effects);
    let mut group = c.benchmark_group("image");
    group.sample_size(10);
    for size in IMAGES {
        let view = camera(size);
        group.bench_with_input(BenchmarkId::from_parameter(size), &size, |b, _| {
            b.iter(|| renderer.render(&view, || {}))
        });
    }
    group.finish();
}

criterion_group!(benches, weights, linearisation, meshes_and_images);
criterion_main!(benches);
