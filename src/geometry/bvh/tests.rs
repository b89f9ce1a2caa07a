//! Tests of [`super`].

use super::*;

/// A unit square in the plane z = 0 as two triangles sharing the diagonal.
fn square() -> Mesh {
    let positions = vec![DVec3::ZERO, DVec3::X, DVec3::new(1.0, 1.0, 0.0), DVec3::Y];
    Mesh::with_computed_normals(positions, vec![[0, 1, 2], [0, 2, 3]])
}

fn down(x: f64, y: f64) -> Ray {
    Ray::new(DVec3::new(x, y, 1.0), -DVec3::Z)
}

#[test]
fn hits_by_hand() {
    let bvh = Bvh::new(&square());
    let hit = bvh.first_hit(&down(0.75, 0.25)).unwrap();
    assert_eq!((hit.t, hit.triangle), (1.0, 0));
    // Barycentrics reproduce the point: b0·A + b1·B + b2·C.
    let [b1, b2] = hit.barycentric;
    let p = DVec3::X * b1 + DVec3::new(1.0, 1.0, 0.0) * b2;
    assert!(
        (p - DVec3::new(0.75, 0.25, 0.0)).length() < 1e-15,
        "{b1} {b2}"
    );
    assert!(bvh.first_hit(&down(1.5, 0.5)).is_none());
    assert!(bvh.any_hit(&down(0.2, 0.7)));
    // Limits: the plane is at t = 1.
    assert!(!bvh.any_hit(&Ray {
        t_max: 0.99,
        ..down(0.5, 0.5)
    }));
    // Parallel to the plane, in it: no hit, no NaN trouble.
    assert!(
        bvh.first_hit(&Ray {
            origin: DVec3::new(-1.0, 0.5, 0.0),
            direction: DVec3::X,
            t_min: 0.0,
            t_max: 10.0
        })
        .is_none()
    );
}

/// A bumpy sphere of `2 · rings · segments` triangles around `centre`, radius `r`.
fn bumpy_sphere(rings: u32, segments: u32, centre: DVec3, r: f64) -> Mesh {
    let mut positions = Vec::new();
    for i in 0..=rings {
        let theta = std::f64::consts::PI * f64::from(i) / f64::from(rings);
        for j in 0..segments {
            let phi = std::f64::consts::TAU * f64::from(j) / f64::from(segments);
            let bump = 1.0 + 0.05 * (5.0 * theta).sin() * (7.0 * phi).cos();
            let unit = DVec3::new(
                theta.sin() * phi.cos(),
                theta.sin() * phi.sin(),
                theta.cos(),
            );
            positions.push(centre + unit * r * bump);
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

/// Rays of every kind at a sphere of radius `r` around `centre`: a pinhole fan from
/// `distance` radii away (axis-aligned directions among them), rays from inside, rays
/// cut short by `t_max` or starting past the front by `t_min`, and packets that are
/// not full.
fn assorted_rays(centre: DVec3, r: f64, distance: f64) -> Vec<Ray> {
    let mut rays = Vec::new();
    let eye = centre - DVec3::Y * r * distance;
    for k in 0..48 * 48 {
        let (u, v) = (
            f64::from(k % 48) / 47.0 - 0.5,
            f64::from(k / 48) / 47.0 - 0.5,
        );
        let spread = 2.5 / distance;
        rays.push(Ray::new(eye, DVec3::new(u * spread, 1.0, v * spread)));
    }
    for k in 0..200 {
        let a = f64::from(k) * 0.7;
        let direction = DVec3::new(a.cos(), a.sin(), (a * 0.3).cos());
        rays.push(Ray::new(
            centre + direction.cross(DVec3::Z) * 0.2 * r,
            direction,
        ));
        // From outside, limited so that some stop before the surface, some after.
        let origin = centre - direction * 3.0 * r;
        rays.push(Ray {
            origin,
            direction,
            t_min: 0.0,
            t_max: 1.9 + f64::from(k % 5) * 0.05,
        });
        rays.push(Ray {
            origin,
            direction,
            t_min: 2.5,
            t_max: f64::INFINITY,
        });
    }
    rays.truncate(rays.len() - 3); // the last packet not full
    rays
}

#[test]
fn packets_find_the_hits_single_rays_find() {
    for (centre, r, distance) in [
        (DVec3::ZERO, 1.0, 3.0),
        (DVec3::new(4.0e6, -2.5e6, 1.2e3), 10.0, 3.0),
        (DVec3::new(1.0, 2.0, 3.0), 1e-6, 3.0),
        (DVec3::ZERO, 1.0, 1e6),
    ] {
        let bvh = Bvh::new(&bumpy_sphere(30, 60, centre, r));
        let rays = assorted_rays(centre, r, distance);
        let mut hits = vec![None; rays.len()];
        bvh.first_hits(&rays, &mut hits);
        let single: Vec<_> = rays.iter().map(|ray| bvh.first_hit(ray)).collect();
        let found = single.iter().flatten().count();
        assert!(
            found > rays.len() / 3 && found < rays.len(),
            "{found} of {}",
            rays.len()
        );
        for (k, (packet, single)) in hits.iter().zip(&single).enumerate() {
            assert_eq!(packet, single, "ray {k} at radius {r}, distance {distance}");
        }
    }
}

#[test]
fn packets_on_the_square_by_hand() {
    let bvh = Bvh::new(&square());
    let rays = [
        down(0.75, 0.25),
        down(1.5, 0.5),
        down(0.5, 0.5),
        down(1.0, 1.0),
    ];
    let mut hits = [None; 4];
    bvh.first_hits(&rays, &mut hits);
    assert_eq!(
        hits.map(|h| h.map(|h| h.triangle)),
        [Some(0), None, Some(0), Some(0)]
    );
    // No triangles: nothing is hit, nothing breaks.
    let empty = Bvh::new(&Mesh::with_computed_normals(Vec::new(), Vec::new()));
    empty.first_hits(&rays, &mut hits);
    assert_eq!(hits, [None; 4]);
}

#[test]
fn the_shared_diagonal_and_the_border_are_watertight() {
    let bvh = Bvh::new(&square());
    for i in 0..=1000 {
        let s = f64::from(i) / 1000.0;
        assert!(bvh.any_hit(&down(s, s)), "diagonal at {s}");
        // Slanted rays through the diagonal too.
        let r = Ray {
            origin: DVec3::new(s - 0.3, s + 0.2, 1.0),
            direction: DVec3::new(0.3, -0.2, -1.0),
            t_min: 0.0,
            t_max: 2.0,
        };
        assert!(bvh.any_hit(&r), "slanted at {s}");
    }
}
