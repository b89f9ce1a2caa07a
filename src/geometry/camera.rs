//! Calibrated cameras (SPEC §1, §5): COLMAP's camera models, world-to-camera poses, and
//! projection with distortion and its iterative inverse.
//!
//! Frames: the camera frame is COLMAP/OpenCV (+x right, +y down, +z forward);
//! `X_cam = R_cw · X_world + t_cw`. Pixels: (0, 0) is the top-left corner of the top-left
//! pixel, pixel centres are at half-integers. "Normalised" image coordinates are
//! `(x/z, y/z)` before distortion.

use glam::{DMat3, DQuat, DVec2, DVec3};

/// COLMAP's camera models that tcf reads (SPEC §5), with their parameter lists.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum CameraModel {
    /// `f, cx, cy`.
    SimplePinhole,
    /// `fx, fy, cx, cy`.
    Pinhole,
    /// `f, cx, cy, k`.
    SimpleRadial,
    /// `f, cx, cy, k1, k2`.
    Radial,
    /// `fx, fy, cx, cy, k1, k2, p1, p2`.
    OpenCv,
}

impl CameraModel {
    /// Every model, in COLMAP's order of model ids.
    pub const ALL: [CameraModel; 5] = [
        CameraModel::SimplePinhole,
        CameraModel::Pinhole,
        CameraModel::SimpleRadial,
        CameraModel::Radial,
        CameraModel::OpenCv,
    ];

    /// COLMAP's name of the model.
    pub fn name(self) -> &'static str {
        match self {
            CameraModel::SimplePinhole => "SIMPLE_PINHOLE",
            CameraModel::Pinhole => "PINHOLE",
            CameraModel::SimpleRadial => "SIMPLE_RADIAL",
            CameraModel::Radial => "RADIAL",
            CameraModel::OpenCv => "OPENCV",
        }
    }

    /// The model with COLMAP's name `name`.
    pub fn from_name(name: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|m| m.name() == name)
    }

    /// COLMAP's number of the model (`MODEL_ID` of its binary model).
    pub fn colmap_id(self) -> i32 {
        match self {
            CameraModel::SimplePinhole => 0,
            CameraModel::Pinhole => 1,
            CameraModel::SimpleRadial => 2,
            CameraModel::Radial => 3,
            CameraModel::OpenCv => 4,
        }
    }

    /// The model COLMAP numbers `id`.
    pub fn from_colmap_id(id: i32) -> Option<Self> {
        Self::ALL.into_iter().find(|m| m.colmap_id() == id)
    }

    /// Number of parameters.
    pub fn parameter_count(self) -> usize {
        match self {
            CameraModel::SimplePinhole => 3,
            CameraModel::Pinhole => 4,
            CameraModel::SimpleRadial => 4,
            CameraModel::Radial => 5,
            CameraModel::OpenCv => 8,
        }
    }
}

/// Lens distortion in normalised image coordinates.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Distortion {
    /// None.
    None,
    /// Radial: `u(1 + k1 r² + k2 r⁴)`.
    Radial {
        /// r² coefficient.
        k1: f64,
        /// r⁴ coefficient.
        k2: f64,
    },
    /// OpenCV's radial + tangential model.
    OpenCv {
        /// r² coefficient.
        k1: f64,
        /// r⁴ coefficient.
        k2: f64,
        /// First tangential coefficient.
        p1: f64,
        /// Second tangential coefficient.
        p2: f64,
    },
}

/// Undistortion stops when the distorted point matches to this, in normalised units
/// (1e-15 of a focal length: far below 1e-9 px for any real focal length).
const UNDISTORT_TOLERANCE: f64 = 1e-15;
/// Newton iterations allowed for undistortion.
const UNDISTORT_ITERATIONS: usize = 50;

impl Distortion {
    /// The distorted normalised point and the Jacobian ∂distorted/∂point (columns ∂/∂u, ∂/∂v).
    pub fn apply_with_jacobian(&self, p: DVec2) -> (DVec2, [DVec2; 2]) {
        let (u, v) = (p.x, p.y);
        match *self {
            Distortion::None => (p, [DVec2::X, DVec2::Y]),
            Distortion::Radial { k1, k2 } | Distortion::OpenCv { k1, k2, .. } => {
                let (p1, p2) = match *self {
                    Distortion::OpenCv { p1, p2, .. } => (p1, p2),
                    _ => (0.0, 0.0),
                };
                let r2 = u * u + v * v;
                let radial = k1 * r2 + k2 * r2 * r2;
                let d_radial = k1 + 2.0 * k2 * r2; // ∂radial/∂(r²)
                let du = u * radial + 2.0 * p1 * u * v + p2 * (r2 + 2.0 * u * u);
                let dv = v * radial + 2.0 * p2 * u * v + p1 * (r2 + 2.0 * v * v);
                let distorted = DVec2::new(u + du, v + dv);
                // ∂/∂u and ∂/∂v of (u + du, v + dv), with ∂r²/∂u = 2u, ∂r²/∂v = 2v.
                let col_u = DVec2::new(
                    1.0 + radial + u * d_radial * 2.0 * u + 2.0 * p1 * v + p2 * 6.0 * u,
                    v * d_radial * 2.0 * u + 2.0 * p2 * v + p1 * 2.0 * u,
                );
                let col_v = DVec2::new(
                    u * d_radial * 2.0 * v + 2.0 * p1 * u + p2 * 2.0 * v,
                    1.0 + radial + v * d_radial * 2.0 * v + 2.0 * p2 * u + p1 * 6.0 * v,
                );
                (distorted, [col_u, col_v])
            }
        }
    }

    /// The distorted normalised point.
    pub fn apply(&self, p: DVec2) -> DVec2 {
        self.apply_with_jacobian(p).0
    }

    /// The normalised point whose distortion is `target`, by Newton's method from
    /// `target`; `None` where it does not converge (beyond the lens's fold, where the
    /// distortion is not invertible).
    pub fn remove(&self, target: DVec2) -> Option<DVec2> {
        if *self == Distortion::None {
            return Some(target);
        }
        let mut p = target;
        for _ in 0..UNDISTORT_ITERATIONS {
            let (d, [ju, jv]) = self.apply_with_jacobian(p);
            let residual = d - target;
            if residual.length() <= UNDISTORT_TOLERANCE * (1.0 + target.length()) {
                return Some(p);
            }
            let det = ju.x * jv.y - jv.x * ju.y;
            if !det.is_finite() || det.abs() < 1e-12 {
                return None;
            }
            // Solve [ju jv] δ = residual.
            let step = DVec2::new(
                residual.x * jv.y - jv.x * residual.y,
                ju.x * residual.y - residual.x * ju.y,
            ) / det;
            p -= step;
            if !p.is_finite() {
                return None;
            }
        }
        let (d, _) = self.apply_with_jacobian(p);
        ((d - target).length() <= 1e3 * UNDISTORT_TOLERANCE * (1.0 + target.length())).then_some(p)
    }
}

/// A camera's intrinsics: focal lengths and principal point in pixels, and distortion.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Intrinsics {
    /// Image width in pixels.
    pub width: u32,
    /// Image height in pixels.
    pub height: u32,
    /// Focal length along x, pixels.
    pub fx: f64,
    /// Focal length along y, pixels.
    pub fy: f64,
    /// Principal point x, pixels (from the image's left edge).
    pub cx: f64,
    /// Principal point y, pixels (from the image's top edge).
    pub cy: f64,
    /// Lens distortion.
    pub distortion: Distortion,
}

impl Intrinsics {
    /// From a COLMAP model and its parameters (`params.len()` must match the model).
    pub fn from_colmap(model: CameraModel, width: u32, height: u32, params: &[f64]) -> Self {
        let p = params;
        let (fx, fy, cx, cy, distortion) = match model {
            CameraModel::SimplePinhole => (p[0], p[0], p[1], p[2], Distortion::None),
            CameraModel::Pinhole => (p[0], p[1], p[2], p[3], Distortion::None),
            CameraModel::SimpleRadial => (
                p[0],
                p[0],
                p[1],
                p[2],
                Distortion::Radial { k1: p[3], k2: 0.0 },
            ),
            CameraModel::Radial => (
                p[0],
                p[0],
                p[1],
                p[2],
                Distortion::Radial { k1: p[3], k2: p[4] },
            ),
            CameraModel::OpenCv => (
                p[0],
                p[1],
                p[2],
                p[3],
                Distortion::OpenCv {
                    k1: p[4],
                    k2: p[5],
                    p1: p[6],
                    p2: p[7],
                },
            ),
        };
        Self {
            width,
            height,
            fx,
            fy,
            cx,
            cy,
            distortion,
        }
    }

    /// Pixel of a normalised (undistorted) image point.
    pub fn pixel_from_normalised(&self, p: DVec2) -> DVec2 {
        let d = self.distortion.apply(p);
        DVec2::new(self.fx * d.x + self.cx, self.fy * d.y + self.cy)
    }

    /// Normalised (undistorted) image point of a pixel, `None` where the distortion
    /// cannot be inverted.
    pub fn normalised_from_pixel(&self, pixel: DVec2) -> Option<DVec2> {
        let d = DVec2::new((pixel.x - self.cx) / self.fx, (pixel.y - self.cy) / self.fy);
        self.distortion.remove(d)
    }

    /// Pixel of a camera-frame point, `None` behind the camera (z ≤ 0).
    pub fn project(&self, camera_point: DVec3) -> Option<DVec2> {
        (camera_point.z > 0.0)
            .then(|| self.pixel_from_normalised(camera_point.truncate() / camera_point.z))
    }

    /// The pixel of a camera-frame point and ∂pixel/∂point (two rows of three: the rows are
    /// the gradients of pixel x and pixel y), `None` behind the camera.
    pub fn project_with_jacobian(&self, camera_point: DVec3) -> Option<(DVec2, [DVec3; 2])> {
        if camera_point.z <= 0.0 {
            return None;
        }
        let z = camera_point.z;
        let n = camera_point.truncate() / z;
        let (d, [ju, jv]) = self.distortion.apply_with_jacobian(n);
        // ∂n/∂X: n = (x/z, y/z).
        let dn_du = DVec3::new(1.0 / z, 0.0, -n.x / z);
        let dn_dv = DVec3::new(0.0, 1.0 / z, -n.y / z);
        let row_x = (dn_du * ju.x + dn_dv * jv.x) * self.fx;
        let row_y = (dn_du * ju.y + dn_dv * jv.y) * self.fy;
        Some((
            DVec2::new(self.fx * d.x + self.cx, self.fy * d.y + self.cy),
            [row_x, row_y],
        ))
    }
}

/// A world-to-camera pose: `X_cam = R_cw · X_world + t_cw`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Pose {
    /// `R_cw` as a unit quaternion.
    pub rotation: DQuat,
    /// `t_cw`, mesh units.
    pub translation: DVec3,
}

impl Pose {
    /// `R_cw` as a matrix.
    pub fn camera_from_world_rotation(&self) -> DMat3 {
        DMat3::from_quat(self.rotation)
    }

    /// The camera-frame coordinates of a world point.
    pub fn camera_from_world(&self, world: DVec3) -> DVec3 {
        self.rotation * world + self.translation
    }

    /// The world coordinates of a camera-frame point.
    pub fn world_from_camera(&self, camera: DVec3) -> DVec3 {
        self.rotation.inverse() * (camera - self.translation)
    }

    /// The camera centre in the world, `−R_cwᵀ t_cw`.
    pub fn centre(&self) -> DVec3 {
        self.world_from_camera(DVec3::ZERO)
    }
}

/// A calibrated, posed camera: what a photograph was taken with.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PosedCamera {
    /// Intrinsics.
    pub intrinsics: Intrinsics,
    /// World-to-camera pose.
    pub pose: Pose,
}

impl PosedCamera {
    /// The pixel of a world point, `None` behind the camera.
    pub fn project(&self, world: DVec3) -> Option<DVec2> {
        self.intrinsics.project(self.pose.camera_from_world(world))
    }

    /// The world ray through a pixel: origin (the camera centre) and unit direction;
    /// `None` where the distortion cannot be inverted.
    pub fn ray(&self, pixel: DVec2) -> Option<(DVec3, DVec3)> {
        let n = self.intrinsics.normalised_from_pixel(pixel)?;
        let direction = self.pose.rotation.inverse() * n.extend(1.0);
        Some((self.pose.centre(), direction.normalize()))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn intrinsics(model: CameraModel) -> Intrinsics {
        let params: &[f64] = match model {
            CameraModel::SimplePinhole => &[800.0, 320.0, 240.0],
            CameraModel::Pinhole => &[810.0, 790.0, 321.5, 239.0],
            CameraModel::SimpleRadial => &[2395.65, 400.0, 600.0, -0.684122],
            CameraModel::Radial => &[700.0, 320.0, 240.0, -0.2, 0.05],
            CameraModel::OpenCv => &[700.0, 705.0, 318.0, 243.0, -0.28, 0.07, 0.001, -0.0005],
        };
        let (w, h) = if model == CameraModel::SimpleRadial {
            (800, 1200)
        } else {
            (640, 480)
        };
        Intrinsics::from_colmap(model, w, h, params)
    }

    #[test]
    fn pixels_round_trip_across_the_whole_image() {
        for model in CameraModel::ALL {
            let k = intrinsics(model);
            let mut worst: f64 = 0.0;
            for i in 0..=40 {
                for j in 0..=40 {
                    let pixel = DVec2::new(
                        f64::from(k.width) * f64::from(i) / 40.0,
                        f64::from(k.height) * f64::from(j) / 40.0,
                    );
                    let n = k
                        .normalised_from_pixel(pixel)
                        .unwrap_or_else(|| panic!("{model:?} at {pixel}"));
                    worst = worst.max((k.pixel_from_normalised(n) - pixel).length());
                }
            }
            assert!(worst < 1e-9, "{model:?}: {worst} px");
        }
    }

    #[test]
    fn projection_jacobian_matches_differences() {
        for model in CameraModel::ALL {
            let k = intrinsics(model);
            let x = DVec3::new(0.3, -0.2, 2.0);
            let (pixel, [gx, gy]) = k.project_with_jacobian(x).unwrap();
            assert_eq!(Some(pixel), k.project(x));
            let h = 1e-6;
            for axis in 0..3 {
                let e = DVec3::AXES[axis] * h;
                let fd = (k.project(x + e).unwrap() - k.project(x - e).unwrap()) / (2.0 * h);
                assert!(
                    (fd.x - gx[axis]).abs() < 1e-5 && (fd.y - gy[axis]).abs() < 1e-5,
                    "{model:?} axis {axis}"
                );
            }
        }
    }

    #[test]
    fn poses_map_the_centre_to_the_origin() {
        let pose = Pose {
            rotation: DQuat::from_xyzw(0.215061, 0.44459, -0.215599, 0.842381).normalize(),
            translation: DVec3::new(-2.67344, 3.07749, 0.697147),
        };
        assert!(pose.camera_from_world(pose.centre()).length() < 1e-12);
        let camera = PosedCamera {
            intrinsics: intrinsics(CameraModel::OpenCv),
            pose,
        };
        // A pixel's ray projects back to that pixel.
        let pixel = DVec2::new(100.5, 400.25);
        let (origin, direction) = camera.ray(pixel).unwrap();
        let back = camera.project(origin + direction * 3.0).unwrap();
        assert!((back - pixel).length() < 1e-9, "{back}");
        assert_eq!(camera.project(origin - direction), None);
    }
}
