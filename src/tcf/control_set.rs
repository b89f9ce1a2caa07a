//! The control set file (SPEC §2, §5): control points and the two global numbers.
//!
//! This is the validated *file model*: angles in degrees and colours sRGB-encoded, exactly
//! as written, so a set read and written again is unchanged. [`crate::tcf::Tcf`] compiles
//! it into the evaluation form (radians, linear RGB, structure of arrays).

use std::path::Path;

use serde::{Deserialize, Serialize};

use crate::colour::Rgb;
use crate::error::{InputError, Result};
use crate::texture::{PatternParams, TextureKind};

/// The control-set format version this build reads and writes.
pub const CONTROL_SET_VERSION: u32 = 1;

/// One control point: where the texture attributes are known (the paper's Fig. 2).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ControlPoint {
    /// Position in mesh units, world frame.
    pub position: [f64; 3],
    /// Texture id (SPEC §4).
    #[serde(default)]
    pub texture: TextureKind,
    /// First palette colour, sRGB-encoded in [0, 1]; `v = 0` gives this colour.
    #[serde(
        default = "black",
        deserialize_with = "crate::colour::deserialize_colour"
    )]
    pub colour1: Rgb,
    /// Second palette colour, sRGB-encoded in [0, 1]; `v = 1` gives this colour.
    #[serde(
        default = "white",
        deserialize_with = "crate::colour::deserialize_colour"
    )]
    pub colour2: Rgb,
    /// Amount of Perlin turbulence, ≥ 0 (dimensionless, in texture-space units).
    #[serde(default)]
    pub turbulence: f64,
    /// Size of the texture at this point, each component > 0, mesh units per texture period.
    #[serde(default = "unit_scale")]
    pub scale: [f64; 3],
    /// Rotation angles about the world x, y, z axes, degrees; any magnitude.
    #[serde(default)]
    pub rotation: [f64; 3],
    /// Translation of the texture (the paper's position vector), mesh units.
    #[serde(default)]
    pub offset: [f64; 3],
    /// One standard deviation per fitted field, written by `tcf fit`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub uncertainty: Option<Uncertainty>,
}

/// Standard deviations of a fitted control point: one per fitted field, the field's shape,
/// `null` where a parameter was not observable. Units are the field's own (degrees for
/// rotation, sRGB units for colours).
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
#[allow(missing_docs)]
pub struct Uncertainty {
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub position: Option<[Option<f64>; 3]>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub colour1: Option<[Option<f64>; 3]>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub colour2: Option<[Option<f64>; 3]>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub turbulence: Option<Option<f64>>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub scale: Option<[Option<f64>; 3]>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub rotation: Option<[Option<f64>; 3]>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub offset: Option<[Option<f64>; 3]>,
}

/// A control set: the control points and the order and radius of the weights (SPEC §3.1).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ControlSet {
    /// Format version; only [`CONTROL_SET_VERSION`] is accepted.
    #[serde(default = "current_version")]
    pub version: u32,
    /// Order k of the basis functions, > 0: larger is more local.
    #[serde(default = "default_order")]
    pub order: f64,
    /// Radius ρ in mesh units, > 0: distances are measured in units of ρ.
    #[serde(default = "default_radius")]
    pub radius: f64,
    /// The control points; at least one.
    pub control_points: Vec<ControlPoint>,
    /// The summary of the solve that produced this set, if it was fitted.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub fit: Option<serde_json::Value>,
}

fn black() -> Rgb {
    [0.0; 3]
}
fn white() -> Rgb {
    [1.0; 3]
}
fn unit_scale() -> [f64; 3] {
    [1.0; 3]
}
fn current_version() -> u32 {
    CONTROL_SET_VERSION
}
fn default_order() -> f64 {
    2.0
}
fn default_radius() -> f64 {
    1.0
}

impl ControlPoint {
    /// Sets the scale across the veins (x′) to `across`, the scales along them in the
    /// same proportion: the noise of a turbulent texture keeps its shape.
    pub fn set_scale_across(&mut self, across: f64) {
        let ratio = across / self.scale[0];
        self.scale = self.scale.map(|s| s * ratio);
    }
}

impl ControlSet {
    /// The crest level the set's strokes follow (SPEC §4): that of its first control
    /// point with a vein texture ([`TextureKind::crest_level`]); `None` without one.
    pub fn crest_level(&self, params: &PatternParams) -> Option<f64> {
        self.control_points
            .iter()
            .find_map(|p| p.texture.crest_level(params))
    }

    /// Reads and validates a control set from a JSON file.
    pub fn read(path: &Path) -> Result<Self> {
        Ok(Self::from_json(&crate::io::read_text(path)?, path)?)
    }

    /// Parses and validates a control set; `file` only names the source in errors.
    pub fn from_json(text: &str, file: &Path) -> Result<Self, InputError> {
        let set: ControlSet = crate::io::parse_json(text, file)?;
        set.validate(file)?;
        Ok(set)
    }

    /// Checks every number against SPEC §2: finite, scale > 0, turbulence ≥ 0, order and
    /// radius > 0, at least one control point, the supported version.
    pub fn validate(&self, file: &Path) -> Result<(), InputError> {
        let err = |place: String, expected: &str, found: f64| {
            InputError::new(file, place, format!("expected {expected}, found {found}"))
        };
        if self.version != CONTROL_SET_VERSION {
            return Err(InputError::new(
                file,
                "version",
                format!("expected {CONTROL_SET_VERSION}, found {}", self.version),
            ));
        }
        if !(self.order.is_finite() && self.order > 0.0) {
            return Err(err("order".into(), "a finite number > 0", self.order));
        }
        if !(self.radius.is_finite() && self.radius > 0.0) {
            return Err(err("radius".into(), "a finite number > 0", self.radius));
        }
        if self.control_points.is_empty() {
            return Err(InputError::new(
                file,
                "control_points",
                "expected at least one control point, found an empty list",
            ));
        }
        for (i, cp) in self.control_points.iter().enumerate() {
            let place = |field: &str| format!("control_points[{i}].{field}");
            let finite3 = |field: &str, v: &[f64; 3]| -> Result<(), InputError> {
                for (c, x) in v.iter().enumerate() {
                    if !x.is_finite() {
                        return Err(err(format!("{}[{c}]", place(field)), "a finite number", *x));
                    }
                }
                Ok(())
            };
            finite3("position", &cp.position)?;
            finite3("rotation", &cp.rotation)?;
            finite3("offset", &cp.offset)?;
            for (field, colour) in [("colour1", &cp.colour1), ("colour2", &cp.colour2)] {
                for (c, x) in colour.iter().enumerate() {
                    if !(0.0..=1.0).contains(x) {
                        return Err(err(
                            format!("{}[{c}]", place(field)),
                            "a channel in [0, 1]",
                            *x,
                        ));
                    }
                }
            }
            for (c, s) in cp.scale.iter().enumerate() {
                if !(s.is_finite() && *s > 0.0) {
                    return Err(err(
                        format!("{}[{c}]", place("scale")),
                        "a finite number > 0",
                        *s,
                    ));
                }
            }
            if !(cp.turbulence.is_finite() && cp.turbulence >= 0.0) {
                return Err(err(
                    place("turbulence"),
                    "a finite number >= 0",
                    cp.turbulence,
                ));
            }
        }
        Ok(())
    }

    /// The set as pretty-printed JSON, ending in a newline.
    pub fn to_json(&self) -> String {
        // Serialising plain numbers, strings and maps cannot fail.
        let mut text = serde_json::to_string_pretty(self).unwrap_or_default();
        text.push('\n');
        text
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn parse(text: &str) -> Result<ControlSet, InputError> {
        ControlSet::from_json(text, Path::new("c.json"))
    }

    #[test]
    fn defaults_follow_spec() {
        let set = parse(r#"{"control_points": [{"position": [1, 2, 3]}]}"#).unwrap();
        assert_eq!(set.order, 2.0);
        assert_eq!(set.radius, 1.0);
        let cp = &set.control_points[0];
        assert_eq!(cp.texture, TextureKind::Marble);
        assert_eq!(cp.colour1, [0.0; 3]);
        assert_eq!(cp.colour2, [1.0; 3]);
        assert_eq!(cp.scale, [1.0; 3]);
        assert_eq!(cp.rotation, [0.0; 3]);
        assert_eq!(cp.offset, [0.0; 3]);
        assert_eq!(cp.turbulence, 0.0);
    }

    #[test]
    fn spec_example_round_trips() {
        let text = r##"{
          "version": 1, "order": 2, "radius": 1.0,
          "control_points": [
            { "position": [-3, 0, 2], "texture": "sine", "scale": [0.5, 0.5, 0.5], "rotation": [0, 0, -30] },
            { "position": [3, 0, 2], "texture": "sine", "rotation": [0, 0, 30], "colour1": "#ff8000" },
            { "position": [0, -3, 2], "texture": "sine", "rotation": [0, 0, -90] }
          ]}"##;
        let set = parse(text).unwrap();
        assert_eq!(set.control_points[1].colour1, [1.0, 128.0 / 255.0, 0.0]);
        assert_eq!(parse(&set.to_json()).unwrap(), set);
    }

    fn error_of(text: &str) -> String {
        parse(text).unwrap_err().to_string()
    }

    #[test]
    fn errors_name_file_index_and_field() {
        let e = error_of(
            r#"{"control_points": [{"position": [0,0,0]}, {"position": [0,0,0], "scale": [1, 0, 1]}]}"#,
        );
        assert!(
            e.starts_with("c.json: control_points[1].scale[1]: expected a finite number > 0"),
            "{e}"
        );
        let e = error_of(r#"{"control_points": [{"position": [0,0,0], "scal": [1,1,1]}]}"#);
        assert!(
            e.contains("control_points[0]") && e.contains("unknown field `scal`"),
            "{e}"
        );
        let e = error_of(r#"{"control_points": [{"position": [0,0,0], "texture": "granite"}]}"#);
        assert!(
            e.contains("control_points[0].texture") && e.contains("granite"),
            "{e}"
        );
        let e = error_of(r#"{"control_points": []}"#);
        assert!(e.contains("control_points: expected at least one"), "{e}");
        let e = error_of(r#"{"order": 0, "control_points": [{"position": [0,0,0]}]}"#);
        assert!(e.contains("order: expected a finite number > 0"), "{e}");
        let e = error_of(r#"{"radius": -1, "control_points": [{"position": [0,0,0]}]}"#);
        assert!(e.contains("radius: expected"), "{e}");
        let e = error_of(r#"{"control_points": [{"position": [0,0,1e999]}]}"#);
        assert!(e.contains("c.json"), "{e}");
        let e = error_of(r#"{"control_points": [{"position": [0,0,NaN]}]}"#);
        assert!(e.contains("line 1"), "{e}");
        let e = error_of(r#"{"control_points": [{"position": [0,0,0], "turbulence": -0.5}]}"#);
        assert!(
            e.contains("control_points[0].turbulence: expected a finite number >= 0"),
            "{e}"
        );
        let e = error_of(r#"{"control_points": [{"position": [0,0,0], "colour2": [1, 2, 0]}]}"#);
        assert!(
            e.contains("control_points[0].colour2[1]: expected a channel in [0, 1]"),
            "{e}"
        );
        let e = error_of(r##"{"control_points": [{"position": [0,0,0], "colour2": "#12345"}]}"##);
        assert!(e.contains("control_points[0].colour2"), "{e}");
        let e = error_of(r#"{"version": 2, "control_points": [{"position": [0,0,0]}]}"#);
        assert!(e.contains("version: expected 1, found 2"), "{e}");
        let e = error_of(r#"{"control_points": [{"position": [0,0]}]}"#);
        assert!(e.contains("control_points[0].position"), "{e}");
        let e = error_of(r#"{"control_points": [{"position": [0,0,0]}]} trailing"#);
        assert!(e.contains("line 1"), "{e}");
    }

    #[test]
    fn fitted_sets_carry_uncertainty_and_summary() {
        let text = r#"{"control_points": [{"position": [0,0,0],
            "uncertainty": {"rotation": [0.5, null, 2.0], "turbulence": null}}],
            "fit": {"converged": true}}"#;
        let set = parse(text).unwrap();
        let u = set.control_points[0].uncertainty.as_ref().unwrap();
        assert_eq!(u.rotation, Some([Some(0.5), None, Some(2.0)]));
        assert_eq!(parse(&set.to_json()).unwrap(), set);
    }
}
