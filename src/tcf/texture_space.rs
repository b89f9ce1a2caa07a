//! Texture space (SPEC §3.3): `P′ = S⁻¹ · Rᵀ · (P − T)` with `R = Rz(rz) · Ry(ry) · Rx(rx)`,
//! and the Jacobian `∂P′/∂P` when S, R and T themselves vary with P.

use glam::{DMat3, DVec3};

/// `(sin a, cos a)`, skipping the trigonometry for the common angle 0.
#[inline]
fn sin_cos(a: f64) -> (f64, f64) {
    if a == 0.0 { (0.0, 1.0) } else { a.sin_cos() }
}

/// The rotation `R = Rz(rz) · Ry(ry) · Rx(rx)`, angles in radians about the world axes,
/// written out (columns are the images of the world axes).
pub fn rotation(angles_radians: DVec3) -> DMat3 {
    let (sx, cx) = sin_cos(angles_radians.x);
    let (sy, cy) = sin_cos(angles_radians.y);
    let (sz, cz) = sin_cos(angles_radians.z);
    DMat3::from_cols(
        DVec3::new(cz * cy, sz * cy, -sy),
        DVec3::new(cz * sy * sx - sz * cx, sz * sy * sx + cz * cx, cy * sx),
        DVec3::new(cz * sy * cx + sz * sx, sz * sy * cx - cz * sx, cy * cx),
    )
}

/// Derivative of an axis rotation with respect to its angle: `R(θ + π/2)` with the axis's
/// own diagonal entry removed (d cos θ = cos(θ + π/2), d sin θ = sin(θ + π/2)).
fn axis_rotation_derivative(axis: usize, angle: f64) -> DMat3 {
    let quarter = std::f64::consts::FRAC_PI_2;
    let mut m = match axis {
        0 => DMat3::from_rotation_x(angle + quarter),
        1 => DMat3::from_rotation_y(angle + quarter),
        _ => DMat3::from_rotation_z(angle + quarter),
    };
    m.col_mut(axis)[axis] = 0.0;
    m
}

/// `∂Rᵀ/∂r_m` for m = x, y, z.
pub fn rotation_transpose_derivatives(angles_radians: DVec3) -> [DMat3; 3] {
    let rx = DMat3::from_rotation_x(angles_radians.x);
    let ry = DMat3::from_rotation_y(angles_radians.y);
    let rz = DMat3::from_rotation_z(angles_radians.z);
    let dx = axis_rotation_derivative(0, angles_radians.x);
    let dy = axis_rotation_derivative(1, angles_radians.y);
    let dz = axis_rotation_derivative(2, angles_radians.z);
    [
        (rz * ry * dx).transpose(),
        (rz * dy * rx).transpose(),
        (dz * ry * rx).transpose(),
    ]
}

/// The local transform at a point: the interpolated offset T, rotation angles r (radians)
/// and scale s.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LocalFrame {
    /// Offset T, mesh units.
    pub offset: DVec3,
    /// Rotation angles, radians.
    pub rotation: DVec3,
    /// Scale, mesh units per texture unit, each > 0.
    pub scale: DVec3,
}

/// Gradients of the local transform's attributes with respect to the world point: row a of
/// each matrix is ∇ of component a (so `m.row(a)` is a gradient), units per mesh unit.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LocalFrameGradient {
    /// `∂T_a/∂P_j` at row a, column j.
    pub offset: DMat3,
    /// `∂r_a/∂P_j`, radians per mesh unit.
    pub rotation: DMat3,
    /// `∂s_a/∂P_j`.
    pub scale: DMat3,
}

/// `P′` for a world point `p` in the frame.
pub fn texture_from_world(p: DVec3, frame: &LocalFrame) -> DVec3 {
    rotation(frame.rotation).transpose() * (p - frame.offset) / frame.scale
}

/// `P′` and the Jacobian `∂P′/∂P` (column j is `∂P′/∂P_j`), including how the frame
/// itself changes with P.
pub fn texture_from_world_with_jacobian(
    p: DVec3,
    frame: &LocalFrame,
    gradient: &LocalFrameGradient,
) -> (DVec3, DMat3) {
    let rt = rotation(frame.rotation).transpose();
    let relative = p - frame.offset;
    let q = rt * relative;
    let inv_scale = frame.scale.recip();
    let p_tex = q * inv_scale;
    // ∂Q/∂P = Rᵀ (I − ∂T/∂P) + Σ_m (∂Rᵀ/∂r_m (P − T)) ⊗ ∇r_m
    let mut dq = rt * (DMat3::IDENTITY - gradient.offset);
    let d_rt = rotation_transpose_derivatives(frame.rotation);
    for (m, d) in d_rt.iter().enumerate() {
        dq += outer(*d * relative, gradient.rotation.row(m));
    }
    // ∂P′_a/∂P = ∂Q_a/∂P / s_a − P′_a ∇s_a / s_a
    let jacobian = DMat3::from_diagonal(inv_scale) * dq
        - DMat3::from_diagonal(p_tex * inv_scale) * gradient.scale;
    (p_tex, jacobian)
}

/// The outer product `a bᵀ`.
pub fn outer(a: DVec3, b: DVec3) -> DMat3 {
    DMat3::from_cols(a * b.x, a * b.y, a * b.z)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rotation_is_the_product_of_axis_rotations() {
        for angles in [
            DVec3::new(0.3, -1.2, 2.5),
            DVec3::new(0.0, 1.5, 0.0),
            DVec3::new(40.0, 0.0, -7.0),
        ] {
            let product = DMat3::from_rotation_z(angles.z)
                * DMat3::from_rotation_y(angles.y)
                * DMat3::from_rotation_x(angles.x);
            assert!(rotation(angles).abs_diff_eq(product, 1e-15), "{angles}");
        }
    }

    #[test]
    fn rotation_is_z_y_x() {
        // Rz(90°) takes x to y.
        let r = rotation(DVec3::new(0.0, 0.0, 90f64.to_radians()));
        assert!((r * DVec3::X - DVec3::Y).length() < 1e-15);
        // Rx(90°) takes y to z; with ry = 90° after it, z goes to x.
        let r = rotation(DVec3::new(90f64.to_radians(), 90f64.to_radians(), 0.0));
        assert!(
            (r * DVec3::Y - DVec3::X).length() < 1e-15,
            "{}",
            r * DVec3::Y
        );
    }

    #[test]
    fn texture_space_by_hand() {
        // Translate by (1, 0, 0), rotate 90° about z, scale x by 2: P = (1, 2, 0) → (1, 0, 0).
        let frame = LocalFrame {
            offset: DVec3::new(1.0, 0.0, 0.0),
            rotation: DVec3::new(0.0, 0.0, 90f64.to_radians()),
            scale: DVec3::new(2.0, 1.0, 1.0),
        };
        let p = texture_from_world(DVec3::new(1.0, 2.0, 0.0), &frame);
        assert!((p - DVec3::new(1.0, 0.0, 0.0)).length() < 1e-15, "{p}");
    }

    #[test]
    fn rotation_derivatives_match_differences() {
        let angles = DVec3::new(0.3, -1.2, 2.5);
        let d = rotation_transpose_derivatives(angles);
        let h = 1e-6;
        for (m, dm) in d.iter().enumerate() {
            let e = DVec3::AXES[m] * h;
            let fd =
                (rotation(angles + e).transpose() - rotation(angles - e).transpose()) * (0.5 / h);
            assert!((fd - *dm).abs_diff_eq(DMat3::ZERO, 1e-9), "axis {m}");
        }
    }
}
