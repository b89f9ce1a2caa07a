//! Observations in photographs tied to the surface: back-projection of a pixel onto the
//! mesh, and how the TCF phase seen there changes as the pixel moves. The simulator uses
//! it to put stroke vertices exactly on vein crests; the estimator uses the same maps for
//! its residuals.

use glam::{DVec2, DVec3};

use crate::geometry::bvh::{Bvh, Ray};
use crate::geometry::camera::PosedCamera;
use crate::geometry::mesh::Mesh;
use crate::render::{SurfacePoint, surface_point};
use crate::tcf::{Scratch, Tcf};

/// Below this `|det|` of the pixel-to-tangent-plane map (pixels² per mesh unit²,
/// relative to its scale) the view is too grazing for image-space derivatives.
const GRAZING_DETERMINANT: f64 = 1e-12;

/// The first surface point seen through `pixel`, if any.
pub fn back_project(
    camera: &PosedCamera,
    bvh: &Bvh,
    mesh: &Mesh,
    pixel: DVec2,
) -> Option<SurfacePoint> {
    let (origin, direction) = camera.ray(pixel)?;
    let ray = Ray::new(origin, direction);
    Some(surface_point(mesh, &ray, bvh.first_hit(&ray)?))
}

/// How pixels and quantities on the surface relate at surface point `p` with normal `n`:
/// the world gradients of pixel x and y (`∂pixel/∂world`, rows), and the rows G with which
/// the image-space gradient of a world-space gradient `g` is `(G₀·g, G₁·g)`, per pixel as
/// the pixel slides over the surface (`G = (J T)⁻ᵀ Tᵀ`, T a tangent basis, J the pixel
/// rows). `None` behind the camera or at grazing views.
pub fn image_rows(camera: &PosedCamera, p: DVec3, n: DVec3) -> Option<([DVec3; 2], [DVec3; 2])> {
    let (_, [jx, jy]) = camera
        .intrinsics
        .project_with_jacobian(camera.pose.camera_from_world(p))?;
    let r = camera.pose.camera_from_world_rotation();
    // ∂pixel/∂world = J_cam · R: rows are the world gradients of pixel x and pixel y.
    let (wx, wy) = (r.transpose() * jx, r.transpose() * jy);
    let t1 = n.any_orthonormal_vector();
    let t2 = n.cross(t1);
    // M = J T (2 × 2), the pixel motion per unit step along t1 and t2.
    let (a, b, c, d) = (wx.dot(t1), wx.dot(t2), wy.dot(t1), wy.dot(t2));
    let det = a * d - b * c;
    let scale = (a * a + b * b + c * c + d * d).max(f64::MIN_POSITIVE);
    if !det.is_finite() || det.abs() < GRAZING_DETERMINANT * scale {
        return None;
    }
    // gᵀ T M⁻¹, with M⁻¹ = [d −b; −c a] / det.
    Some(([wx, wy], [(t1 * d - t2 * c) / det, (t2 * a - t1 * b) / det]))
}

/// The image-space gradient of a world-space gradient `g` at surface point `p` with normal
/// `n` (see [`image_rows`]); `None` behind the camera or at grazing views.
pub fn image_gradient(camera: &PosedCamera, p: DVec3, n: DVec3, g: DVec3) -> Option<DVec2> {
    let (_, [g0, g1]) = image_rows(camera, p, n)?;
    Some(DVec2::new(g0.dot(g), g1.dot(g)))
}

/// Moves `pixel` onto the vein crest `φ ≡ crest (mod 1)` nearest in phase, by Newton steps
/// along the image gradient of φ; `None` if the pixel leaves the surface, the view is
/// grazing or the phase is undefined. Converges to 1e-6 px.
pub fn refine_onto_crest(
    camera: &PosedCamera,
    bvh: &Bvh,
    mesh: &Mesh,
    tcf: &Tcf,
    pixel: DVec2,
    crest: f64,
    scratch: &mut Scratch,
) -> Option<DVec2> {
    let mut pixel = pixel;
    for _ in 0..20 {
        let surface = back_project(camera, bvh, mesh, pixel)?;
        let e = tcf.evaluate_with_gradient(surface.position, scratch);
        let phase = e.phase?;
        let distance = (phase - crest) - (phase - crest).round();
        let gradient = image_gradient(
            camera,
            surface.position,
            surface.geometric_normal,
            e.phase_gradient,
        )?;
        let g2 = gradient.length_squared();
        if g2 == 0.0 || !g2.is_finite() {
            return None;
        }
        let step = gradient * (-distance / g2);
        pixel += step;
        if step.length() < 1e-6 {
            return Some(pixel);
        }
    }
    None
}
