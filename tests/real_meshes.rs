//! The mesh readers on real files nobody here wrote (`../shared/data/real/meshes_common3d`),
//! read in place; skipped with a message where that folder is absent.

use tcf::io::read_mesh;

use crate::common::shared_data;

#[test]
fn real_meshes_load_with_the_published_counts() {
    let Some(dir) = shared_data() else {
        eprintln!("skipped: ../shared/data/real is not present");
        return;
    };
    let dir = dir.join("meshes_common3d");
    // (file, vertices, triangles), as listed in the folder's SOURCE.md.
    for (name, vertices, triangles) in [
        ("stanford-bunny.obj", 35_947, 69_451),
        ("nefertiti.obj", 49_971, 99_938),
        ("teapot.obj", 3_644, 6_320),
        ("igea.ply", 134_345, 268_686),
    ] {
        let mesh = read_mesh(&dir.join(name)).unwrap_or_else(|e| panic!("{e}"));
        assert_eq!(mesh.positions.len(), vertices, "{name}");
        assert_eq!(mesh.triangles.len(), triangles, "{name}");
        assert!(mesh.positions.iter().all(|p| p.is_finite()), "{name}");
        // Every vertex a triangle uses gets a unit normal (scans also carry unused ones).
        let mut used = vec![false; mesh.positions.len()];
        mesh.triangles
            .iter()
            .flatten()
            .for_each(|&i| used[i as usize] = true);
        let bad = (0..used.len())
            .filter(|&i| used[i] && (mesh.normals[i].length() - 1.0).abs() > 1e-9)
            .count();
        assert_eq!(bad, 0, "{name}");
    }
    // Igea's bounding box is about ±0.035 × ±0.050 × ±0.050 (SOURCE.md).
    let igea = read_mesh(&dir.join("igea.ply")).unwrap();
    let (lo, hi) = igea.bounds();
    assert!(
        hi.x < 0.04 && lo.x > -0.04 && hi.y < 0.055 && lo.z > -0.055,
        "{lo} {hi}"
    );
}

#[test]
fn strips_of_a_closed_scan_are_consistently_wound() {
    // On a consistently wound strip decoding, almost every interior edge is used once in
    // each direction.
    let Some(dir) = shared_data() else {
        eprintln!("skipped: ../shared/data/real is not present");
        return;
    };
    let mesh = read_mesh(&dir.join("meshes_common3d/igea.ply")).unwrap();
    let mut directed = std::collections::HashSet::new();
    let mut repeated = 0usize;
    for t in &mesh.triangles {
        for k in 0..3 {
            if !directed.insert((t[k], t[(k + 1) % 3])) {
                repeated += 1;
            }
        }
    }
    assert!(
        (repeated as f64) < 0.001 * (3 * mesh.triangles.len()) as f64,
        "{repeated} edges repeat a direction"
    );
}
