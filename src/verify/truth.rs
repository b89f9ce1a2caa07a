//! A control set against the truth it was made from, point by point, in the quantities the
//! photographs determine: the vein axis (undirected), the scale across the veins, and the
//! two palette colours.

use glam::DVec3;
use serde::{Deserialize, Serialize};

use crate::colour::{delta_e, rgb_srgb_to_linear};
use crate::fit::Spread;
use crate::tcf::ControlPoint;
use crate::tcf::texture_space::rotation;
use crate::texture::TextureKind;

/// One control point's errors.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PointError {
    /// Control-point index.
    pub control_point: usize,
    /// Angle between the fitted and the true vein axis, degrees in [0, 90] (`null` for
    /// checker, which has no axis).
    pub axis_deg: Option<f64>,
    /// Fitted over true scale across the veins, minus 1.
    pub scale_error: f64,
    /// CIE76 ΔE between the fitted and the true colour1.
    pub colour1_delta_e: f64,
    /// The same for colour2.
    pub colour2_delta_e: f64,
}

/// Every point's errors and their medians.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TruthComparison {
    /// Per control point.
    pub points: Vec<PointError>,
    /// Median axis error, degrees.
    pub median_axis_deg: Option<f64>,
    /// Largest axis error, degrees.
    pub max_axis_deg: Option<f64>,
    /// Median |scale error|.
    pub median_abs_scale_error: Option<f64>,
    /// Median ΔE of colour1.
    pub median_colour1_delta_e: Option<f64>,
    /// Median ΔE of colour2.
    pub median_colour2_delta_e: Option<f64>,
}

/// The texture axis the veins are normal to (sine, marble, stripes: x′, the direction the
/// phase grows in) or the rings turn about (wood: y′), in world coordinates.
fn vein_axis(point: &ControlPoint) -> Option<DVec3> {
    let r = rotation(DVec3::from_array(point.rotation.map(f64::to_radians)));
    match point.texture {
        TextureKind::Checker => None,
        TextureKind::Wood => Some(r.col(1)),
        _ => Some(r.col(0)),
    }
}

/// The scale the veins' spacing shows: along x′, across the rings (the geometric mean of
/// x′ and z′) for wood, and the geometric mean of all three for checker.
fn observable_scale(point: &ControlPoint) -> f64 {
    let [x, y, z] = point.scale;
    match point.texture {
        TextureKind::Checker => (x * y * z).cbrt(),
        TextureKind::Wood => (x * z).sqrt(),
        _ => x,
    }
}

/// The median of the finite values, as [`Spread`] takes it.
fn median(values: impl Iterator<Item = f64>) -> Option<f64> {
    Spread::of(&values.collect::<Vec<_>>()).median
}

/// Compares `fitted` with `truth` point by point; `None` when they differ in length.
pub fn compare(truth: &[ControlPoint], fitted: &[ControlPoint]) -> Option<TruthComparison> {
    if truth.len() != fitted.len() || truth.is_empty() {
        return None;
    }
    let points: Vec<PointError> = truth
        .iter()
        .zip(fitted)
        .enumerate()
        .map(|(i, (t, f))| PointError {
            control_point: i,
            axis_deg: vein_axis(t)
                .zip(vein_axis(f))
                .map(|(a, b)| a.dot(b).abs().min(1.0).acos().to_degrees()),
            scale_error: observable_scale(f) / observable_scale(t) - 1.0,
            colour1_delta_e: delta_e(rgb_srgb_to_linear(t.colour1), rgb_srgb_to_linear(f.colour1)),
            colour2_delta_e: delta_e(rgb_srgb_to_linear(t.colour2), rgb_srgb_to_linear(f.colour2)),
        })
        .collect();
    Some(TruthComparison {
        median_axis_deg: median(points.iter().filter_map(|p| p.axis_deg)),
        max_axis_deg: points.iter().filter_map(|p| p.axis_deg).reduce(f64::max),
        median_abs_scale_error: median(points.iter().map(|p| p.scale_error.abs())),
        median_colour1_delta_e: median(points.iter().map(|p| p.colour1_delta_e)),
        median_colour2_delta_e: median(points.iter().map(|p| p.colour2_delta_e)),
        points,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::tcf::ControlSet;

    fn point(json: &str) -> ControlPoint {
        ControlSet::from_json(
            &format!(r#"{{"control_points": [{json}]}}"#),
            std::path::Path::new("t"),
        )
        .unwrap()
        .control_points
        .remove(0)
    }

    #[test]
    fn errors_are_in_the_quantities_the_veins_show() {
        let t = point(
            r#"{"position": [0,0,0], "texture": "sine", "rotation": [0, 0, 30], "scale": [0.5, 1, 1]}"#,
        );
        // The roll about the axis and the scales along the veins are invisible; half a
        // turn about z flips the axis, which is undirected.
        let f = point(
            r#"{"position": [0,0,0], "texture": "sine", "rotation": [70, 0, 210], "scale": [0.55, 3, 9]}"#,
        );
        let c = compare(std::slice::from_ref(&t), &[f]).unwrap();
        let e = &c.points[0];
        assert!(e.axis_deg.unwrap() < 1e-6, "{e:?}");
        assert!((e.scale_error - 0.1).abs() < 1e-12);
        assert_eq!(e.colour1_delta_e, 0.0);
        let g = point(
            r##"{"position": [0,0,0], "texture": "sine", "rotation": [0, 0, 75], "colour2": "#808080"}"##,
        );
        let c = compare(&[t], &[g]).unwrap();
        assert!((c.points[0].axis_deg.unwrap() - 45.0).abs() < 1e-9);
        assert!(c.points[0].colour2_delta_e > 40.0);
        assert_eq!(c.median_axis_deg, c.max_axis_deg);
    }

    #[test]
    fn wood_rings_turn_about_y_and_checker_has_no_axis() {
        let t = point(r#"{"position": [0,0,0], "texture": "wood", "rotation": [0, 40, 0]}"#);
        let f = point(r#"{"position": [0,0,0], "texture": "wood", "rotation": [0, -20, 0]}"#);
        assert!(compare(&[t], &[f]).unwrap().points[0].axis_deg.unwrap() < 1e-9);
        let c = point(r#"{"position": [0,0,0], "texture": "checker"}"#);
        let r = compare(std::slice::from_ref(&c), std::slice::from_ref(&c)).unwrap();
        assert!(r.points[0].axis_deg.is_none() && r.median_axis_deg.is_none());
        assert!(
            compare(&[], &[]).is_none()
                && compare(std::slice::from_ref(&c), &[c.clone(), c.clone()]).is_none()
        );
    }
}
