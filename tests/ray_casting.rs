//! The BVH against brute force (Möller–Trumbore over every triangle, written here
//! independently), on a real scan and on hard cases: rays from inside a closed mesh,
//! rays that miss, degenerate triangles.

use glam::DVec3;
use tcf::geometry::bvh::{Bvh, Ray};
use tcf::geometry::mesh::Mesh;

use crate::common::shared_data;

/// Nearest hit by Möller–Trumbore over all triangles: (t, triangle).
fn brute_force(mesh: &Mesh, ray: &Ray) -> Option<(f64, u32)> {
    let mut best: Option<(f64, u32)> = None;
    for (i, _) in mesh.triangles.iter().enumerate() {
        let [a, b, c] = mesh.corners(i);
        let (e1, e2) = (b - a, c - a);
        let p = ray.direction.cross(e2);
        let det = e1.dot(p);
        if det.abs() < 1e-300 {
            continue;
        }
        let s = ray.origin - a;
        let u = s.dot(p) / det;
        let q = s.cross(e1);
        let v = ray.direction.dot(q) / det;
        if u < 0.0 || v < 0.0 || u + v > 1.0 {
            continue;
        }
        let t = e2.dot(q) / det;
        if t > ray.t_min && t < ray.t_max && best.is_none_or(|(bt, _)| t < bt) {
            best = Some((t, i as u32));
        }
    }
    best
}

/// A deterministic generator in [0, 1).
fn rng(state: &mut u64) -> f64 {
    *state ^= *state << 13;
    *state ^= *state >> 7;
    *state ^= *state << 17;
    (*state >> 11) as f64 / (1u64 << 53) as f64
}

/// A closed UV sphere of radius `r` around `centre`.
fn sphere(centre: DVec3, r: f64, rings: u32, segments: u32) -> Mesh {
    let mut positions = vec![centre + DVec3::Z * r, centre - DVec3::Z * r];
    for i in 1..rings {
        let theta = std::f64::consts::PI * f64::from(i) / f64::from(rings);
        for j in 0..segments {
            let phi = std::f64::consts::TAU * f64::from(j) / f64::from(segments);
            positions.push(
                centre
                    + DVec3::new(
                        theta.sin() * phi.cos(),
                        theta.sin() * phi.sin(),
                        theta.cos(),
                    ) * r,
            );
        }
    }
    let ring = |i: u32, j: u32| 2 + (i - 1) * segments + j % segments;
    let mut triangles = Vec::new();
    for j in 0..segments {
        triangles.push([0, ring(1, j), ring(1, j + 1)]);
        triangles.push([1, ring(rings - 1, j + 1), ring(rings - 1, j)]);
        for i in 1..rings - 1 {
            triangles.push([ring(i, j), ring(i + 1, j), ring(i + 1, j + 1)]);
            triangles.push([ring(i, j), ring(i + 1, j + 1), ring(i, j + 1)]);
        }
    }
    Mesh::with_computed_normals(positions, triangles)
}

fn check_against_brute_force(mesh: &Mesh, rays: &[Ray]) {
    let bvh = Bvh::new(mesh);
    let mut hits = 0;
    for ray in rays {
        let ours = bvh.first_hit(ray);
        let theirs = brute_force(mesh, ray);
        match (ours, theirs) {
            (Some(h), Some((t, _))) => {
                hits += 1;
                assert!((h.t - t).abs() <= 1e-9 * t.max(1.0), "t {} vs {t}", h.t);
                assert!(bvh.any_hit(ray));
            }
            (None, None) => assert!(!bvh.any_hit(ray)),
            // Either may see an edge-on grazing hit the other misses: only at an edge.
            (a, b) => {
                let t = a.map(|h| h.t).or(b.map(|b| b.0)).unwrap();
                let p = ray.origin + ray.direction * t;
                let near_edge = mesh.triangles.iter().enumerate().any(|(i, _)| {
                    let [a, b, c] = mesh.corners(i);
                    [(a, b), (b, c), (c, a)].iter().any(|(p0, p1)| {
                        let d = *p1 - *p0;
                        let s = ((p - *p0).dot(d) / d.length_squared()).clamp(0.0, 1.0);
                        (*p0 + d * s - p).length() < 1e-9 * (1.0 + p.length())
                    })
                });
                assert!(near_edge, "BVH {a:?} vs brute force {b:?}");
            }
        }
    }
    assert!(hits > rays.len() / 10, "only {hits} hits of {}", rays.len());
}

#[test]
fn sphere_from_outside_and_inside() {
    let mesh = sphere(DVec3::new(10.0, -5.0, 1e3), 2.0, 24, 48);
    let mut s = 0x1234_5678_9abc_def0u64;
    let mut rays = Vec::new();
    for _ in 0..400 {
        let target = DVec3::new(10.0, -5.0, 1e3)
            + DVec3::new(rng(&mut s) - 0.5, rng(&mut s) - 0.5, rng(&mut s) - 0.5) * 6.0;
        let origin = DVec3::new(10.0, -5.0, 1e3)
            + DVec3::new(rng(&mut s) - 0.5, rng(&mut s) - 0.5, rng(&mut s) - 0.5) * 20.0;
        rays.push(Ray {
            origin,
            direction: target - origin,
            t_min: 0.0,
            t_max: f64::INFINITY,
        });
    }
    check_against_brute_force(&mesh, &rays);
    // From the centre, every direction hits the sphere from inside at about the radius.
    let bvh = Bvh::new(&mesh);
    for _ in 0..200 {
        let d = DVec3::new(rng(&mut s) - 0.5, rng(&mut s) - 0.5, rng(&mut s) - 0.5).normalize();
        let hit = bvh
            .first_hit(&Ray {
                origin: DVec3::new(10.0, -5.0, 1e3),
                direction: d,
                t_min: 0.0,
                t_max: f64::INFINITY,
            })
            .unwrap();
        assert!(hit.t > 1.98 && hit.t <= 2.0 + 1e-12, "{}", hit.t);
    }
    // Pointing away from it, outside: a miss.
    assert!(
        bvh.first_hit(&Ray {
            origin: DVec3::new(10.0, -5.0, 1010.0),
            direction: DVec3::Z,
            t_min: 0.0,
            t_max: f64::INFINITY
        })
        .is_none()
    );
}

#[test]
fn degenerate_triangles_are_tolerated() {
    // A square plus zero-area slivers on its diagonal and a collapsed triangle.
    let positions = vec![
        DVec3::ZERO,
        DVec3::X,
        DVec3::new(1.0, 1.0, 0.0),
        DVec3::Y,
        DVec3::splat(0.5) * DVec3::new(1.0, 1.0, 0.0),
    ];
    let triangles = vec![[0, 1, 2], [0, 2, 3], [0, 4, 2], [4, 4, 4]];
    let mesh = Mesh::with_computed_normals(positions, triangles);
    let bvh = Bvh::new(&mesh);
    for i in 0..=100 {
        let x = f64::from(i) / 100.0;
        let hit = bvh.first_hit(&Ray {
            origin: DVec3::new(x, 0.3, 1.0),
            direction: -DVec3::Z,
            t_min: 0.0,
            t_max: 5.0,
        });
        let hit = hit.expect("the square is hit everywhere across it");
        assert!(hit.t == 1.0 && hit.triangle < 2, "{hit:?}");
    }
}

#[test]
fn a_real_scan_against_brute_force() {
    let Some(real) = shared_data() else {
        eprintln!("skipped: ../shared/data/real is not present");
        return;
    };
    let mesh = tcf::io::read_mesh(&real.join("meshes_common3d/teapot.obj")).unwrap();
    let (lo, hi) = mesh.bounds();
    let centre = (lo + hi) * 0.5;
    let size = (hi - lo).length();
    let mut s = 42u64;
    let rays: Vec<Ray> = (0..300)
        .map(|_| {
            let origin = centre
                + DVec3::new(rng(&mut s) - 0.5, rng(&mut s) - 0.5, rng(&mut s) - 0.5).normalize()
                    * size
                    * 2.0;
            let target = lo + (hi - lo) * DVec3::new(rng(&mut s), rng(&mut s), rng(&mut s));
            Ray {
                origin,
                direction: target - origin,
                t_min: 0.0,
                t_max: f64::INFINITY,
            }
        })
        .collect();
    check_against_brute_force(&mesh, &rays);
}
