//! `tcf slice`: a PNG of the TCF colour on an axis-aligned plane.

use std::path::PathBuf;

use clap::{Args, ValueEnum};
use glam::DVec3;
use image::{ImageEncoder, codecs::png::PngEncoder};

use super::{PatternArgs, load_tcf};
use crate::colour::linear_to_srgb8;
use crate::error::{InputError, Result};
use crate::io::write_atomically;
use crate::tcf::Evaluation;

/// The axis the plane is perpendicular to.
#[derive(Debug, Clone, Copy, ValueEnum)]
pub enum Axis {
    /// The plane x = c (image: y right, z up).
    X,
    /// The plane y = c (image: x right, z up).
    Y,
    /// The plane z = c (image: x right, y up).
    Z,
}

/// Arguments of `tcf slice`.
#[derive(Debug, Args)]
pub struct SliceArgs {
    /// The control set (JSON, SPEC §5).
    #[arg(long, value_name = "C.json")]
    pub controls: PathBuf,
    /// The axis perpendicular to the plane.
    #[arg(long, value_enum, default_value = "z")]
    pub axis: Axis,
    /// Where the plane cuts the axis, mesh units.
    #[arg(long, default_value_t = 0.0, allow_negative_numbers = true)]
    pub at: f64,
    /// The square region shown: MIN,MAX on both in-plane axes, mesh units.
    #[arg(
        long,
        value_name = "MIN,MAX",
        default_value = "-5,5",
        allow_negative_numbers = true
    )]
    pub extent: String,
    /// Image width and height in pixels.
    #[arg(long, default_value_t = 512)]
    pub size: u32,
    /// Output PNG (sRGB, 8-bit).
    #[arg(short, long, value_name = "OUT.png")]
    pub output: PathBuf,
    #[command(flatten)]
    pub pattern: PatternArgs,
}

fn parse_extent(text: &str) -> Result<(f64, f64)> {
    let bad = || {
        InputError::new(
            "command line",
            "--extent",
            format!("expected MIN,MAX with MIN < MAX, found {text:?}"),
        )
    };
    let (a, b) = text.split_once(',').ok_or_else(bad)?;
    let (lo, hi) = (
        a.trim().parse::<f64>().map_err(|_| bad())?,
        b.trim().parse::<f64>().map_err(|_| bad())?,
    );
    if !(lo.is_finite() && hi.is_finite() && lo < hi) {
        return Err(bad().into());
    }
    Ok((lo, hi))
}

/// Runs `tcf slice`.
pub fn run(args: &SliceArgs) -> Result<()> {
    let (lo, hi) = parse_extent(&args.extent)?;
    if !(1..=16384).contains(&args.size) {
        return Err(InputError::new(
            "command line",
            "--size",
            format!("expected 1 to 16384 pixels, found {}", args.size),
        )
        .into());
    }
    if !args.at.is_finite() {
        return Err(InputError::new("command line", "--at", "expected a finite number").into());
    }
    let (_, tcf) = load_tcf(&args.controls, &args.pattern)?;
    let n = args.size as usize;
    let step = (hi - lo) / n as f64;
    let points: Vec<DVec3> = (0..n * n)
        .map(|k| {
            let (col, row) = (k % n, k / n);
            // Pixel centres; rows run downwards while the second axis runs upwards.
            let u = lo + (col as f64 + 0.5) * step;
            let v = hi - (row as f64 + 0.5) * step;
            match args.axis {
                Axis::X => DVec3::new(args.at, u, v),
                Axis::Y => DVec3::new(u, args.at, v),
                Axis::Z => DVec3::new(u, v, args.at),
            }
        })
        .collect();
    let mut results = vec![
        Evaluation {
            value: 0.0,
            colour: [0.0; 3]
        };
        points.len()
    ];
    tcf.evaluate_batch(&points, &mut results);
    let pixels: Vec<u8> = results
        .iter()
        .flat_map(|e| e.colour.map(linear_to_srgb8))
        .collect();
    write_atomically(&args.output, |w| {
        PngEncoder::new(w)
            .write_image(
                &pixels,
                args.size,
                args.size,
                image::ExtendedColorType::Rgb8,
            )
            .map_err(std::io::Error::other)
    })
}
