//! Back-projection and image-space phase gradients on a plane seen from above, and crest
//! tracing refined onto the exact crest.

use glam::{DQuat, DVec2, DVec3};
use tcf::geometry::bvh::Bvh;
use tcf::geometry::camera::{CameraModel, Intrinsics, Pose, PosedCamera};
use tcf::geometry::mesh::Mesh;
use tcf::observe::{back_project, image_gradient, refine_onto_crest};
use tcf::project::Photos;
use tcf::render::{Effects, Renderer};
use tcf::tcf::{ControlSet, Scratch, Tcf};
use tcf::texture::PatternParams;

fn setup() -> (Mesh, Bvh, Tcf, PosedCamera) {
    let h = 50.0;
    let positions = vec![
        DVec3::new(-h, -h, 0.0),
        DVec3::new(h, -h, 0.0),
        DVec3::new(h, h, 0.0),
        DVec3::new(-h, h, 0.0),
    ];
    let mesh = Mesh::with_computed_normals(positions, vec![[0, 1, 2], [0, 2, 3]]);
    let bvh = Bvh::new(&mesh);
    let set = ControlSet::from_json(
        r#"{"control_points": [
            {"position": [-1, 0, 0], "texture": "sine", "rotation": [0, 0, 30], "scale": [0.7, 1, 1]},
            {"position": [1, 1, 0], "texture": "sine", "rotation": [0, 0, -20], "scale": [0.5, 1, 1]}]}"#,
        std::path::Path::new("c"),
    )
    .unwrap();
    let tcf = Tcf::new(&set, PatternParams::default());
    // An OPENCV camera 5 above the plane, tilted a little, looking down.
    let camera = PosedCamera {
        intrinsics: Intrinsics::from_colmap(
            CameraModel::OpenCv,
            96,
            72,
            &[60.0, 62.0, 48.0, 36.0, -0.1, 0.02, 0.001, -0.001],
        ),
        pose: Pose {
            rotation: DQuat::from_xyzw(1.0, 0.0, 0.0, 0.0) * DQuat::from_rotation_y(0.1),
            translation: DVec3::new(0.0, 0.0, 5.0),
        },
    };
    (mesh, bvh, tcf, camera)
}

fn phase_at(camera: &PosedCamera, bvh: &Bvh, mesh: &Mesh, tcf: &Tcf, pixel: DVec2) -> f64 {
    let s = back_project(camera, bvh, mesh, pixel).unwrap();
    tcf.evaluate_with_gradient(s.position, &mut Scratch::default())
        .phase
        .unwrap()
}

#[test]
fn image_gradients_match_differences_in_pixels() {
    let (mesh, bvh, tcf, camera) = setup();
    for pixel in [
        DVec2::new(20.3, 17.8),
        DVec2::new(70.0, 50.5),
        DVec2::new(48.0, 36.0),
    ] {
        let s = back_project(&camera, &bvh, &mesh, pixel).unwrap();
        let e = tcf.evaluate_with_gradient(s.position, &mut Scratch::default());
        let g = image_gradient(&camera, s.position, s.geometric_normal, e.phase_gradient).unwrap();
        let h = 1e-4;
        let fd = DVec2::new(
            phase_at(&camera, &bvh, &mesh, &tcf, pixel + DVec2::X * h)
                - phase_at(&camera, &bvh, &mesh, &tcf, pixel - DVec2::X * h),
            phase_at(&camera, &bvh, &mesh, &tcf, pixel + DVec2::Y * h)
                - phase_at(&camera, &bvh, &mesh, &tcf, pixel - DVec2::Y * h),
        ) / (2.0 * h);
        assert!(
            (g - fd).length() < 1e-6 * (1.0 + fd.length()),
            "{g} vs {fd}"
        );
    }
}

#[test]
fn traced_crests_refine_onto_the_exact_crest() {
    let (mesh, bvh, tcf, camera) = setup();
    let effects = Effects::from_photos(&Photos::default());
    let renderer = Renderer::new(&mesh, &bvh, &tcf, &effects);
    let aux = renderer.auxiliary(&camera, true);
    let lines = tcf::simulate::crests::trace(&aux.phase, 96, 72, 0.25);
    assert!(!lines.is_empty());
    let mut s = Scratch::default();
    let mut worst: f64 = 0.0;
    let mut count = 0;
    for p in lines.iter().flatten() {
        let refined =
            refine_onto_crest(&camera, &bvh, &mesh, &tcf, *p, 0.25, &mut s).expect("on the plane");
        let phi = phase_at(&camera, &bvh, &mesh, &tcf, refined);
        assert!(((phi - 0.25) - (phi - 0.25).round()).abs() < 1e-9, "{phi}");
        worst = worst.max(refined.distance(*p));
        count += 1;
    }
    // Marching squares alone already lies within a small fraction of a pixel.
    assert!(worst < 0.05, "{worst} px over {count} vertices");
}
