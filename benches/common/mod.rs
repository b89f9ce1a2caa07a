//! Scenes the benchmarks share: a bumpy sphere of any size, a camera looking at it, and a
//! turbulent marble control set.

#![allow(dead_code)] // Each benchmark uses its own part.

use glam::{DQuat, DVec3};
use tcf::geometry::camera::{CameraModel, Intrinsics, Pose, PosedCamera};
use tcf::geometry::mesh::Mesh;
use tcf::tcf::{ControlSet, Tcf};
use tcf::texture::PatternParams;

/// A sphere of radius ~1 with small bumps, `2 · rings · segments` triangles.
pub fn bumpy_sphere(rings: u32, segments: u32) -> Mesh {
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

/// A pinhole camera of `size` × `size` pixels 3 units from the sphere's centre along −y,
/// looking at it; the sphere fills about 46 % of the view.
pub fn camera(size: u32) -> PosedCamera {
    let rotation = DQuat::from_rotation_x(std::f64::consts::FRAC_PI_2);
    let (f, c) = (1100.0 * f64::from(size) / 1024.0, 0.5 * f64::from(size));
    let pose = Pose {
        rotation,
        translation: -(rotation * DVec3::new(0.0, -3.0, 0.0)),
    };
    PosedCamera {
        intrinsics: Intrinsics::from_colmap(CameraModel::Pinhole, size, size, &[f, f, c, c]),
        pose,
    }
}

/// Four turbulent marble control points on the unit sphere.
pub fn marble() -> Tcf {
    let controls = ControlSet::from_json(
        r#"{"radius": 0.5, "control_points": [
          {"position": [0, -1, 0], "rotation": [0, 30, 10], "scale": [0.3, 0.3, 0.3], "turbulence": 0.4},
          {"position": [1, 0, 0], "rotation": [10, 0, 60], "scale": [0.2, 0.3, 0.3], "turbulence": 0.6},
          {"position": [0, 0, 1], "rotation": [0, 0, -30], "scale": [0.4, 0.3, 0.3], "turbulence": 0.3},
          {"position": [-1, 0, 0], "rotation": [0, 45, 0], "scale": [0.3, 0.3, 0.3], "turbulence": 0.5}]}"#,
        std::path::Path::new("bench"),
    )
    .expect("valid");
    Tcf::new(&controls, PatternParams::default())
}

/// `n` points spread evenly over the unit sphere (a Fibonacci lattice turned by `twist`
/// radians).
pub fn sphere_points(n: usize, twist: f64) -> Vec<DVec3> {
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
