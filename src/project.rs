//! `project.json` (SPEC §5, version 1): the settings of a dataset or scene. Every field is
//! optional. SPEC fixes `version`, `vein_label`, `fit`, `photos.shading`,
//! `photos.noise_sigma` and `annotations`; tcf adds the render effects under `photos`
//! (`shadows`, `bump`, `antialiasing`, `background`) and the pattern settings under
//! `pattern`. Unknown fields are an error, so typos are caught.

use std::path::Path;

use serde::{Deserialize, Deserializer, Serialize};

use crate::colour::Rgb;
use crate::error::{InputError, Result};
use crate::texture::PatternParams;

/// The project format version this build reads.
pub const PROJECT_VERSION: u32 = 1;

/// A control-point field a fit may estimate.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
#[allow(missing_docs)]
pub enum FitField {
    Rotation,
    Scale,
    Offset,
    Colour1,
    Colour2,
    Turbulence,
    Position,
}

/// Lambertian shading by a distant white light (SPEC §5): the linear colour is multiplied
/// by `ambient + diffuse · max(0, n · direction)`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Lambert {
    /// Must be `"lambert"`.
    #[serde(default = "lambert_model")]
    pub model: String,
    /// Ambient term, ≥ 0.
    #[serde(default = "default_ambient")]
    pub ambient: f64,
    /// Diffuse term, ≥ 0.
    #[serde(default = "default_diffuse")]
    pub diffuse: f64,
    /// World direction from the surface towards the light, as written (any non-zero
    /// length; [`Lambert::light_direction`] normalises it).
    #[serde(default = "default_direction")]
    pub direction: [f64; 3],
}

impl Lambert {
    /// The unit world vector from the surface towards the light.
    pub fn light_direction(&self) -> glam::DVec3 {
        glam::DVec3::from_array(self.direction).normalize()
    }

    /// The shading factor `ambient + diffuse · max(0, n · l)` for a unit normal `n`.
    pub fn factor(&self, normal: glam::DVec3) -> f64 {
        self.ambient + self.diffuse * normal.dot(self.light_direction()).max(0.0)
    }
}

fn lambert_model() -> String {
    "lambert".into()
}
fn default_ambient() -> f64 {
    0.35
}
fn default_diffuse() -> f64 {
    0.65
}
fn default_direction() -> [f64; 3] {
    [0.45, -0.35, 0.82]
}

impl Default for Lambert {
    fn default() -> Self {
        Self {
            model: lambert_model(),
            ambient: default_ambient(),
            diffuse: default_diffuse(),
            direction: default_direction(),
        }
    }
}

/// How the photographs were taken: the effects a render or simulation includes.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Photos {
    /// `false` (the default: the photographed colour is the TCF colour), `true` (Lambert
    /// with the defaults) or a [`Lambert`] object.
    #[serde(
        deserialize_with = "deserialize_shading",
        serialize_with = "serialize_shading"
    )]
    pub shading: Option<Lambert>,
    /// Standard deviation of Gaussian sensor (read) noise per channel, linear RGB,
    /// added before clipping (simulation).
    pub noise_sigma: f64,
    /// Shot noise: photo-electrons at full scale (linear 1.0); the variance of a value v
    /// is v / `shot_noise_photons`. 0 is off (simulation).
    pub shot_noise_photons: f64,
    /// Optical blur: standard deviation of a Gaussian point spread, pixels; 0 is off
    /// (simulation).
    pub blur_px: f64,
    /// Vignetting: the share of light lost at the image corner farthest from the principal
    /// point, falling off as the squared distance, in [0, 1); 0 is off (simulation).
    pub vignetting: f64,
    /// Exposure in stops: linear values are multiplied by 2^exposure_ev (simulation).
    pub exposure_ev: f64,
    /// Ray-traced shadows of the light (only with shading).
    pub shadows: bool,
    /// Bump-mapping strength h in mesh units (SPEC §3.5); 0 is off.
    pub bump: f64,
    /// Samples per pixel (rounded down to a square number n², stratified on an n × n grid).
    pub antialiasing: u32,
    /// Colour where no surface is hit, sRGB-encoded in [0, 1] (or `"#rrggbb"`).
    #[serde(deserialize_with = "crate::colour::deserialize_colour")]
    pub background: Rgb,
}

impl Default for Photos {
    fn default() -> Self {
        Self {
            shading: None,
            noise_sigma: 0.0,
            shot_noise_photons: 0.0,
            blur_px: 0.0,
            vignetting: 0.0,
            exposure_ev: 0.0,
            shadows: false,
            bump: 0.0,
            antialiasing: 1,
            background: [0.0; 3],
        }
    }
}

fn deserialize_shading<'de, D: Deserializer<'de>>(d: D) -> Result<Option<Lambert>, D::Error> {
    #[derive(Deserialize)]
    #[serde(untagged)]
    enum Spec {
        Flag(bool),
        Model(Lambert),
    }
    match Spec::deserialize(d).map_err(|_| {
        serde::de::Error::custom("expected false, true or {\"model\": \"lambert\", \"ambient\", \"diffuse\", \"direction\"}")
    })? {
        Spec::Flag(false) => Ok(None),
        Spec::Flag(true) => Ok(Some(Lambert::default())),
        Spec::Model(m) => Ok(Some(m)),
    }
}

fn serialize_shading<S: serde::Serializer>(
    shading: &Option<Lambert>,
    s: S,
) -> Result<S::Ok, S::Error> {
    match shading {
        None => s.serialize_bool(false),
        Some(m) => m.serialize(s),
    }
}

/// How `tcf simulate` draws strokes (SPEC §5). SPEC fixes `jitter_px`, `outlier_fraction`
/// and `max_strokes`; the rest are tcf's. Defaults: jitter 0.5 px, no outliers, at most 30
/// strokes per photograph, vertices 6 px apart, 3 px clear of silhouettes and occlusions,
/// strokes 20 to 160 px long, none dropped or cut short.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Annotations {
    /// Standard deviation of each vertex's error, pixels (x and y).
    pub jitter_px: f64,
    /// Share of all strokes that are wrong strokes, in [0, 1]: straight strokes at least
    /// 30° off the vein they replace.
    pub outlier_fraction: f64,
    /// Most strokes per photograph.
    pub max_strokes: u32,
    /// Distance between neighbouring vertices along a stroke, pixels.
    pub vertex_spacing_px: f64,
    /// How far strokes stay from silhouettes, occlusion edges and grazing parts, pixels.
    pub margin_px: f64,
    /// Shortest stroke drawn, pixels along it.
    pub min_length_px: f64,
    /// Longest stroke drawn, pixels; longer veins are drawn as several strokes.
    pub max_length_px: f64,
    /// Share of the chosen strokes the annotator leaves out, in [0, 1].
    pub drop_fraction: f64,
    /// Share of strokes cut short (to 40–80 % of their vertices), in [0, 1].
    pub cut_fraction: f64,
}

impl Default for Annotations {
    fn default() -> Self {
        Self {
            jitter_px: 0.5,
            outlier_fraction: 0.0,
            max_strokes: 30,
            vertex_spacing_px: 6.0,
            margin_px: 3.0,
            min_length_px: 20.0,
            max_length_px: 160.0,
            drop_fraction: 0.0,
            cut_fraction: 0.0,
        }
    }
}

/// The robust loss of the residuals: ρ(s) of the squared scaled residual s = (r / scale)².
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Loss {
    /// Plain least squares, ρ(s) = s.
    Linear,
    /// Huber: s below 1, 2√s − 1 above.
    Huber,
    /// Cauchy: ln(1 + s).
    Cauchy,
    /// Soft L1: 2(√(1 + s) − 1).
    SoftL1,
}

impl Loss {
    /// ρ(s) and ρ′(s).
    pub fn rho(self, s: f64) -> (f64, f64) {
        match self {
            Self::Linear => (s, 1.0),
            Self::Huber if s <= 1.0 => (s, 1.0),
            Self::Huber => {
                let r = s.sqrt();
                (2.0 * r - 1.0, 1.0 / r)
            }
            Self::Cauchy => (s.ln_1p(), 1.0 / (1.0 + s)),
            Self::SoftL1 => {
                let r = (1.0 + s).sqrt();
                (2.0 * (r - 1.0), 1.0 / r)
            }
        }
    }
}

/// How the vein-level residuals treat the level of each stroke.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Levels {
    /// Every stroke its own level, profiled out: only "one vein per stroke" is used.
    Free,
    /// Strokes are crests (SPEC §4: φ ≡ ¼ mod 1 for sine and marble): the level of each is
    /// the crest nearest its mean phase, which makes scale and offset observable.
    Crest,
}

/// How the fit differentiates the phase along the surface for the vein directions and the
/// level residuals' pixel scale.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum PhaseGradient {
    /// `∇φ` in full: the texture's own gradient and the attributes' change along the
    /// surface through the weights' gradient (SPEC §4's `n × ∇φ`).
    Exact,
    /// The attributes held at their values at the point (the weights' gradient ignored):
    /// the vein direction a texture with constant attributes would have there.
    AttributesHeld,
}

/// Estimator settings (`project.json` → `solver`), tcf's own.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Solver {
    /// Robust loss of every residual.
    pub loss: Loss,
    /// Scale of the direction residuals: the distance of the doubled-angle unit vectors,
    /// 2 sin Δθ (0.2 ≈ 5.7°).
    pub direction_scale: f64,
    /// Scale of the level residuals, pixels.
    pub level_scale_px: f64,
    /// Spacing of direction samples along strokes, pixels.
    pub sample_spacing_px: f64,
    /// Strokes of one photograph that trace the same vein (every vertex of each within
    /// this many pixels of the other) are merged into one, their mean (0: none merged).
    pub same_vein_px: f64,
    /// Samples seen more obliquely than this are dropped, degrees from the normal.
    pub max_view_angle_deg: f64,
    /// Level model of the last stage.
    pub levels: Levels,
    /// Iteration cap per stage.
    pub max_iterations: u64,
    /// Each stage stops when an accepted step lowers the cost by less than this share, the
    /// scaled gradient falls below it, or the step falls below it relative to the
    /// parameters.
    pub tolerance: f64,
    /// Weight of the prior pulling every fitted parameter to its start (0: none), per
    /// squared radian, squared log-scale or squared mesh unit.
    pub prior_weight: f64,
    /// Weight of the prior pulling each control point's parameters towards those of its
    /// nearest neighbours (0: none), per squared radian, squared log-scale or squared mesh
    /// unit. It holds points few strokes see; it also resists windings between them.
    pub smoothness_weight: f64,
    /// Weight of the photographs' pixels against the strokes in the last geometric stage
    /// (0: the geometry from the strokes alone).
    pub photometric_weight: f64,
    /// Pixel stride of the colour samples.
    pub colour_stride_px: u32,
    /// Most colour samples: where `colour_stride_px` would lay more grid points than this
    /// over all photographs together, the stride is widened for every photograph alike
    /// (0: no limit). Keeps the pixel stage's time and memory bounded on photographs of
    /// tens of megapixels.
    pub max_colour_samples: u32,
    /// Most direction samples: where `sample_spacing_px` would place more than this along
    /// all strokes together, the spacing is widened for every stroke alike (0: no limit).
    pub max_direction_samples: u32,
    /// Most level samples: where the strokes' vertices together are more than this, only
    /// every k-th vertex of each stroke (and its last) is a level sample, k the smallest
    /// that keeps them within it, at least two per stroke (0: every vertex).
    pub max_level_samples: u32,
    /// Control points to place when the dataset has no controls.json.
    pub control_points: u32,
    /// Find a global start from the strokes (false: start from controls.json's values).
    pub global_start: bool,
    /// Measure the photographs' own field of vein directions and spacings and fit the
    /// whole model's phase gradient to it, as a further start (with `global_start`).
    pub photograph_field: bool,
    /// Keep only this many nearest control points' weights at each sample (0: all of
    /// them, exactly); the weight left out is bounded and reported in the summary.
    pub nearest: u32,
    /// How `∇φ` is computed.
    pub phase_gradient: PhaseGradient,
}

impl Default for Solver {
    fn default() -> Self {
        Self {
            loss: Loss::Cauchy,
            direction_scale: 0.2,
            level_scale_px: 1.5,
            sample_spacing_px: 4.0,
            same_vein_px: 3.0,
            max_view_angle_deg: 75.0,
            levels: Levels::Crest,
            max_iterations: 100,
            tolerance: 1e-6,
            prior_weight: 0.0,
            smoothness_weight: 0.0,
            photometric_weight: 1.0,
            colour_stride_px: 4,
            max_colour_samples: 500_000,
            max_direction_samples: 50_000,
            max_level_samples: 50_000,
            control_points: 8,
            global_start: true,
            photograph_field: true,
            nearest: 0,
            phase_gradient: PhaseGradient::Exact,
        }
    }
}

/// A project.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Project {
    /// Format version; only [`PROJECT_VERSION`].
    pub version: u32,
    /// Label of vein polylines in the labelme files.
    pub vein_label: String,
    /// Control-point fields to fit.
    pub fit: Vec<FitField>,
    /// How the photographs were taken.
    pub photos: Photos,
    /// How simulated strokes are drawn.
    pub annotations: Annotations,
    /// Pattern settings (turbulence octaves, stripe duty and softness).
    pub pattern: PatternParams,
    /// Estimator settings.
    pub solver: Solver,
}

impl Default for Project {
    fn default() -> Self {
        Self {
            version: PROJECT_VERSION,
            vein_label: "vein".into(),
            fit: vec![
                FitField::Rotation,
                FitField::Scale,
                FitField::Colour1,
                FitField::Colour2,
            ],
            photos: Photos::default(),
            annotations: Annotations::default(),
            pattern: PatternParams::default(),
            solver: Solver::default(),
        }
    }
}

impl Project {
    /// Reads `DIR/project.json`, or the defaults where the file is absent.
    pub fn read_in(dir: &Path) -> Result<Self> {
        let path = dir.join("project.json");
        if !path.exists() {
            return Ok(Self::default());
        }
        Ok(Self::from_json(&crate::io::read_text(&path)?, &path)?)
    }

    /// Parses and validates; `file` names the source in errors.
    pub fn from_json(text: &str, file: &Path) -> Result<Self, InputError> {
        let project: Project = crate::io::parse_json(text, file)?;
        project.validate(file)?;
        Ok(project)
    }

    fn validate(&self, file: &Path) -> Result<(), InputError> {
        let bad = |place: &str, expected: &str, found: String| {
            InputError::new(file, place, format!("expected {expected}, found {found}"))
        };
        if self.version != PROJECT_VERSION {
            return Err(bad("version", "1", self.version.to_string()));
        }
        let p = &self.photos;
        if let Some(l) = &p.shading {
            if l.model != "lambert" {
                return Err(bad(
                    "photos.shading.model",
                    "\"lambert\"",
                    format!("{:?}", l.model),
                ));
            }
            if !(l.ambient.is_finite() && l.ambient >= 0.0) {
                return Err(bad(
                    "photos.shading.ambient",
                    "a finite number >= 0",
                    l.ambient.to_string(),
                ));
            }
            if !(l.diffuse.is_finite() && l.diffuse >= 0.0) {
                return Err(bad(
                    "photos.shading.diffuse",
                    "a finite number >= 0",
                    l.diffuse.to_string(),
                ));
            }
            let d = glam::DVec3::from_array(l.direction);
            let n = d.length();
            if !(n.is_finite() && n > 0.0) {
                return Err(bad(
                    "photos.shading.direction",
                    "a non-zero finite vector",
                    format!("{:?}", l.direction),
                ));
            }
        }
        if !(p.noise_sigma.is_finite() && p.noise_sigma >= 0.0) {
            return Err(bad(
                "photos.noise_sigma",
                "a finite number >= 0",
                p.noise_sigma.to_string(),
            ));
        }
        if !(p.shot_noise_photons.is_finite() && p.shot_noise_photons >= 0.0) {
            return Err(bad(
                "photos.shot_noise_photons",
                "a finite number >= 0",
                p.shot_noise_photons.to_string(),
            ));
        }
        if !(p.blur_px.is_finite() && (0.0..=100.0).contains(&p.blur_px)) {
            return Err(bad(
                "photos.blur_px",
                "a blur of 0 to 100 pixels",
                p.blur_px.to_string(),
            ));
        }
        if !(0.0..1.0).contains(&p.vignetting) {
            return Err(bad(
                "photos.vignetting",
                "a share in [0, 1)",
                p.vignetting.to_string(),
            ));
        }
        if !(p.exposure_ev.is_finite() && p.exposure_ev.abs() <= 20.0) {
            return Err(bad(
                "photos.exposure_ev",
                "an exposure of -20 to 20 stops",
                p.exposure_ev.to_string(),
            ));
        }
        if !(p.bump.is_finite() && p.bump >= 0.0) {
            return Err(bad(
                "photos.bump",
                "a finite length >= 0",
                p.bump.to_string(),
            ));
        }
        if !(1..=1024).contains(&p.antialiasing) {
            return Err(bad(
                "photos.antialiasing",
                "1 to 1024 samples per pixel",
                p.antialiasing.to_string(),
            ));
        }
        if let Some(c) = p.background.iter().find(|c| !(0.0..=1.0).contains(*c)) {
            return Err(bad(
                "photos.background",
                "channels in [0, 1]",
                c.to_string(),
            ));
        }
        let a = &self.annotations;
        if !(a.jitter_px.is_finite() && a.jitter_px >= 0.0) {
            return Err(bad(
                "annotations.jitter_px",
                "a finite number >= 0",
                a.jitter_px.to_string(),
            ));
        }
        if !(0.0..=1.0).contains(&a.outlier_fraction) {
            return Err(bad(
                "annotations.outlier_fraction",
                "a share in [0, 1]",
                a.outlier_fraction.to_string(),
            ));
        }
        for (place, value) in [
            ("annotations.drop_fraction", a.drop_fraction),
            ("annotations.cut_fraction", a.cut_fraction),
        ] {
            if !(0.0..=1.0).contains(&value) {
                return Err(bad(place, "a share in [0, 1]", value.to_string()));
            }
        }
        if !(a.vertex_spacing_px.is_finite() && a.vertex_spacing_px >= 0.5) {
            return Err(bad(
                "annotations.vertex_spacing_px",
                "a spacing of at least 0.5 pixels",
                a.vertex_spacing_px.to_string(),
            ));
        }
        if !(a.margin_px.is_finite() && (0.0..=1000.0).contains(&a.margin_px)) {
            return Err(bad(
                "annotations.margin_px",
                "a margin of 0 to 1000 pixels",
                a.margin_px.to_string(),
            ));
        }
        if !(a.min_length_px.is_finite() && a.min_length_px >= 0.0) {
            return Err(bad(
                "annotations.min_length_px",
                "a finite length >= 0",
                a.min_length_px.to_string(),
            ));
        }
        if !(a.max_length_px.is_finite()
            && a.max_length_px >= a.min_length_px.max(a.vertex_spacing_px))
        {
            return Err(bad(
                "annotations.max_length_px",
                "a length at least min_length_px and vertex_spacing_px",
                a.max_length_px.to_string(),
            ));
        }
        let v = &self.solver;
        for (place, value) in [
            ("solver.direction_scale", v.direction_scale),
            ("solver.level_scale_px", v.level_scale_px),
            ("solver.sample_spacing_px", v.sample_spacing_px),
        ] {
            if !(value.is_finite() && value > 0.0) {
                return Err(bad(place, "a finite number > 0", value.to_string()));
            }
        }
        if !(v.max_view_angle_deg > 0.0 && v.max_view_angle_deg < 90.0) {
            return Err(bad(
                "solver.max_view_angle_deg",
                "an angle in (0, 90) degrees",
                v.max_view_angle_deg.to_string(),
            ));
        }
        if !(v.same_vein_px.is_finite() && v.same_vein_px >= 0.0) {
            return Err(bad(
                "solver.same_vein_px",
                "a finite number of pixels >= 0",
                v.same_vein_px.to_string(),
            ));
        }
        if !(v.photometric_weight.is_finite() && v.photometric_weight >= 0.0) {
            return Err(bad(
                "solver.photometric_weight",
                "a finite number >= 0",
                v.photometric_weight.to_string(),
            ));
        }
        if !(v.tolerance.is_finite() && v.tolerance > 0.0 && v.tolerance < 1.0) {
            return Err(bad(
                "solver.tolerance",
                "a number in (0, 1)",
                v.tolerance.to_string(),
            ));
        }
        if !(v.smoothness_weight.is_finite() && v.smoothness_weight >= 0.0) {
            return Err(bad(
                "solver.smoothness_weight",
                "a finite number >= 0",
                v.smoothness_weight.to_string(),
            ));
        }
        if !(v.prior_weight.is_finite() && v.prior_weight >= 0.0) {
            return Err(bad(
                "solver.prior_weight",
                "a finite number >= 0",
                v.prior_weight.to_string(),
            ));
        }
        if v.colour_stride_px == 0 || v.control_points == 0 {
            return Err(bad(
                "solver.colour_stride_px, solver.control_points",
                "numbers >= 1",
                format!("{}, {}", v.colour_stride_px, v.control_points),
            ));
        }
        let t = &self.pattern;
        if t.octaves > 32 {
            return Err(bad("pattern.octaves", "at most 32", t.octaves.to_string()));
        }
        if !(t.stripe_duty > 0.0 && t.stripe_duty < 1.0) {
            return Err(bad(
                "pattern.stripe_duty",
                "a number in (0, 1)",
                t.stripe_duty.to_string(),
            ));
        }
        if !(0.0..1.0).contains(&t.stripe_softness) {
            return Err(bad(
                "pattern.stripe_softness",
                "a number in [0, 1)",
                t.stripe_softness.to_string(),
            ));
        }
        if self.vein_label.is_empty() {
            return Err(bad("vein_label", "a non-empty label", "\"\"".into()));
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn parse(text: &str) -> Result<Project, InputError> {
        Project::from_json(text, Path::new("project.json"))
    }

    #[test]
    fn the_spec_example_parses() {
        let p = parse(
            r#"{
              "version": 1,
              "vein_label": "vein",
              "fit": ["rotation", "scale", "colour1", "colour2"],
              "photos": {
                "shading": { "model": "lambert", "ambient": 0.35, "diffuse": 0.65, "direction": [0.45, -0.35, 0.82] },
                "noise_sigma": 0.01
              },
              "annotations": { "jitter_px": 0.5, "outlier_fraction": 0.1, "max_strokes": 30 }
            }"#,
        )
        .unwrap();
        let l = p.photos.shading.unwrap();
        assert!((l.light_direction().length() - 1.0).abs() < 1e-15);
        assert!((l.factor(l.light_direction()) - 1.0).abs() < 1e-15);
        assert_eq!(l.factor(-l.light_direction()), 0.35);
        assert_eq!(p.photos.noise_sigma, 0.01);
        assert_eq!(p.annotations.outlier_fraction, 0.1);
    }

    #[test]
    fn defaults_and_flags() {
        let p = parse("{}").unwrap();
        assert_eq!(p, Project::default());
        assert_eq!(p.photos.shading, None);
        let p = parse(r##"{"photos": {"shading": true, "background": "#ffffff"}}"##).unwrap();
        assert_eq!(p.photos.shading, Some(Lambert::default()));
        assert_eq!(p.photos.background, [1.0; 3]);
        // Written and read back, unchanged.
        let text = serde_json::to_string(&p).unwrap();
        assert_eq!(parse(&text).unwrap(), p);
    }

    #[test]
    fn bad_projects_name_the_field() {
        let cases = [
            (r#"{"fit": ["rotaton"]}"#, "fit[0]"),
            (r#"{"photos": {"shadow": true}}"#, "unknown field `shadow`"),
            (
                r#"{"photos": {"shading": {"model": "phong"}}}"#,
                "photos.shading.model: expected \"lambert\"",
            ),
            (
                r#"{"photos": {"shading": {"direction": [0, 0, 0]}}}"#,
                "photos.shading.direction: expected a non-zero",
            ),
            (r#"{"photos": {"shading": 3}}"#, "photos.shading"),
            (
                r#"{"photos": {"antialiasing": 0}}"#,
                "photos.antialiasing: expected 1 to 1024",
            ),
            (
                r#"{"photos": {"noise_sigma": -1}}"#,
                "photos.noise_sigma: expected a finite number >= 0",
            ),
            (
                r#"{"annotations": {"outlier_fraction": 2}}"#,
                "annotations.outlier_fraction",
            ),
            (r#"{"version": 3}"#, "version: expected 1, found 3"),
            (
                r#"{"pattern": {"stripe_duty": 1.5}}"#,
                "pattern.stripe_duty",
            ),
            (r#"{"vein_label": ""}"#, "vein_label"),
        ];
        for (text, expected) in cases {
            let e = parse(text).unwrap_err().to_string();
            assert!(
                e.starts_with("project.json: ") && e.contains(expected),
                "{text}: {e}"
            );
        }
    }
}
