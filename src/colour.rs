//! Colour encodings at the edges of the data flow.
//!
//! Files carry sRGB-encoded colours with channels in [0, 1] (or `"#rrggbb"`); everything
//! inside tcf (interpolation, blending, shading) works in **linear** RGB. These are the IEC
//! 61966-2-1 transfer functions, exact inverses of each other to rounding.

/// A colour triple. Whether it is sRGB-encoded or linear is said by the name of whatever
/// holds it; the functions below convert between the two.
pub type Rgb = [f64; 3];

/// Linear-segment threshold of the sRGB decoding curve (encoded value).
const SRGB_DECODE_KNEE: f64 = 0.04045;
/// Linear-segment threshold of the sRGB encoding curve (linear value).
const SRGB_ENCODE_KNEE: f64 = 0.003_130_8;

/// sRGB-encoded channel in [0, 1] → linear channel in [0, 1]. Values outside [0, 1] are
/// clamped first, so the result is always finite and in range.
pub fn srgb_to_linear(encoded: f64) -> f64 {
    let c = encoded.clamp(0.0, 1.0);
    if c <= SRGB_DECODE_KNEE {
        c / 12.92
    } else {
        ((c + 0.055) / 1.055).powf(2.4)
    }
}

/// Linear channel → sRGB-encoded channel in [0, 1], clamping the input to [0, 1] first.
/// A NaN input (which tcf never produces) maps to 0.
pub fn linear_to_srgb(linear: f64) -> f64 {
    let c = if linear.is_nan() {
        0.0
    } else {
        linear.clamp(0.0, 1.0)
    };
    if c <= SRGB_ENCODE_KNEE {
        c * 12.92
    } else {
        1.055 * c.powf(1.0 / 2.4) - 0.055
    }
}

/// Converts an sRGB-encoded triple to linear RGB.
pub fn rgb_srgb_to_linear(c: Rgb) -> Rgb {
    c.map(srgb_to_linear)
}

/// Converts a linear RGB triple to sRGB encoding.
pub fn rgb_linear_to_srgb(c: Rgb) -> Rgb {
    c.map(linear_to_srgb)
}

/// Linear channel → 8-bit sRGB code value, rounded to nearest.
pub fn linear_to_srgb8(linear: f64) -> u8 {
    // The value is in [0, 255.5) after clamping, so the cast cannot wrap.
    (linear_to_srgb(linear) * 255.0 + 0.5).floor().min(255.0) as u8
}

/// The linear value of an 8-bit sRGB sample (from a table of the 256, computed once).
pub fn srgb8_to_linear(encoded: u8) -> f64 {
    static TABLE: std::sync::LazyLock<[f64; 256]> = std::sync::LazyLock::new(|| {
        std::array::from_fn(|code| srgb_to_linear(code as f64 / 255.0))
    });
    TABLE[usize::from(encoded)]
}

/// Relative luminance Y of a linear sRGB colour (Rec. 709 primaries, D65 white: 1 for
/// white).
pub fn luminance(linear: Rgb) -> f64 {
    0.2126 * linear[0] + 0.7152 * linear[1] + 0.0722 * linear[2]
}

/// CIELAB (D65 white, CIE 1976) of a linear sRGB colour: L* in [0, 100].
pub fn linear_to_lab(linear: Rgb) -> [f64; 3] {
    let [r, g, b] = linear.map(|c| c.clamp(0.0, 1.0));
    // IEC 61966-2-1 primaries, relative to the D65 white (Xn, Yn, Zn).
    let x = (0.4124 * r + 0.3576 * g + 0.1805 * b) / 0.95047;
    let y = luminance([r, g, b]);
    let z = (0.0193 * r + 0.1192 * g + 0.9505 * b) / 1.08883;
    // The cube root with CIE's linear segment below (6/29)³, so dark colours stay finite
    // in slope.
    let f = |t: f64| {
        if t > 216.0 / 24389.0 {
            t.cbrt()
        } else {
            t * (841.0 / 108.0) + 4.0 / 29.0
        }
    };
    let (fx, fy, fz) = (f(x), f(y), f(z));
    [116.0 * fy - 16.0, 500.0 * (fx - fy), 200.0 * (fy - fz)]
}

/// The CIE76 colour difference ΔE*ab between two linear colours: 1 is about the smallest
/// difference a person sees side by side.
pub fn delta_e(a_linear: Rgb, b_linear: Rgb) -> f64 {
    let (a, b) = (linear_to_lab(a_linear), linear_to_lab(b_linear));
    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt()
}

/// Parses `"#rrggbb"` (case-insensitive) into an sRGB-encoded triple in [0, 1].
pub fn parse_hex(text: &str) -> Option<Rgb> {
    let hex = text.strip_prefix('#')?;
    if hex.len() != 6 || !hex.bytes().all(|b| b.is_ascii_hexdigit()) {
        return None;
    }
    let channel = |i: usize| {
        u8::from_str_radix(&hex[i..i + 2], 16)
            .ok()
            .map(|v| f64::from(v) / 255.0)
    };
    Some([channel(0)?, channel(2)?, channel(4)?])
}

/// Serde helper for a colour in a file: `[r, g, b]` (sRGB-encoded) or `"#rrggbb"`.
/// Channel ranges are checked by the caller, which knows the field's name.
pub fn deserialize_colour<'de, D: serde::Deserializer<'de>>(
    deserializer: D,
) -> Result<Rgb, D::Error> {
    use serde::Deserialize;
    #[derive(Deserialize)]
    #[serde(untagged)]
    enum Spec {
        Triple([f64; 3]),
        Hex(String),
    }
    let expected = "an sRGB colour [r, g, b] with channels in [0, 1], or \"#rrggbb\"";
    match Spec::deserialize(deserializer).map_err(|_| serde::de::Error::custom(expected))? {
        Spec::Triple(c) => Ok(c),
        Spec::Hex(text) => parse_hex(&text).ok_or_else(|| {
            serde::de::Error::custom(format!("expected {expected}, found {text:?}"))
        }),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn lab_of_white_black_and_a_primary() {
        let white = linear_to_lab([1.0; 3]);
        assert!((white[0] - 100.0).abs() < 1e-3 && white[1].abs() < 0.02 && white[2].abs() < 0.02);
        assert_eq!(linear_to_lab([0.0; 3]), [0.0, 0.0, 0.0]);
        // sRGB red: L* 53.24, a* 80.09, b* 67.20 (published values to 0.1).
        let red = linear_to_lab([1.0, 0.0, 0.0]);
        assert!((red[0] - 53.24).abs() < 0.1 && (red[1] - 80.09).abs() < 0.1);
        assert!((red[2] - 67.20).abs() < 0.1);
        assert!((delta_e([1.0; 3], [0.0; 3]) - 100.0).abs() < 1e-3);
        assert_eq!(delta_e([0.3, 0.2, 0.1], [0.3, 0.2, 0.1]), 0.0);
    }

    #[test]
    fn transfer_functions_invert_each_other() {
        for i in 0..=1000 {
            let x = f64::from(i) / 1000.0;
            assert!(
                (linear_to_srgb(srgb_to_linear(x)) - x).abs() < 1e-12,
                "at {x}"
            );
        }
    }

    #[test]
    fn known_values() {
        // Mid-grey 0.5 encoded is 0.21404 linear (the standard's table value).
        assert!((srgb_to_linear(0.5) - 0.214_041_140_482_232_5).abs() < 1e-12);
        assert_eq!(srgb_to_linear(1.0), 1.0);
        assert_eq!(srgb_to_linear(0.0), 0.0);
        assert_eq!(linear_to_srgb8(1.0), 255);
        assert_eq!(linear_to_srgb8(0.0), 0);
        assert_eq!(linear_to_srgb8(f64::NAN), 0);
    }

    #[test]
    fn hex_colours() {
        assert_eq!(parse_hex("#ff0080"), Some([1.0, 0.0, 128.0 / 255.0]));
        assert_eq!(parse_hex("#FFFFFF"), Some([1.0, 1.0, 1.0]));
        assert_eq!(parse_hex("ff0080"), None);
        assert_eq!(parse_hex("#ff008"), None);
        assert_eq!(parse_hex("#gg0080"), None);
        assert_eq!(parse_hex("#ff00800"), None);
    }
}
