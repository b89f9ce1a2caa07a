//! `tcf eval`: the TCF at CSV points, streamed.

use std::fs::File;
use std::io::{BufRead, BufReader, BufWriter, Write};
use std::path::PathBuf;

use clap::Args;
use glam::DVec3;

use super::{PatternArgs, load_tcf};
use crate::colour::rgb_linear_to_srgb;
use crate::error::{Error, Result};
use crate::io::points::PointReader;
use crate::tcf::{Evaluation, Scratch};

/// Rows evaluated per block: bounds memory whatever the input length.
const BLOCK_ROWS: usize = 1 << 16;

/// Arguments of `tcf eval`.
#[derive(Debug, Args)]
pub struct EvalArgs {
    /// The control set (JSON, SPEC §5).
    #[arg(long, value_name = "C.json")]
    pub controls: PathBuf,
    /// Points as CSV rows x,y,z in mesh units (`-` reads standard input).
    #[arg(long, value_name = "P.csv")]
    pub points: PathBuf,
    /// Also print the normalised weight of every control point (columns w0, w1, …).
    #[arg(long)]
    pub weights: bool,
    #[command(flatten)]
    pub pattern: PatternArgs,
}

/// Runs `tcf eval`.
pub fn run(args: &EvalArgs) -> Result<()> {
    let (_, tcf) = load_tcf(&args.controls, &args.pattern)?;
    let input: Box<dyn BufRead> = if args.points.as_os_str() == "-" {
        Box::new(std::io::stdin().lock())
    } else {
        let file = File::open(&args.points).map_err(|source| Error::Read {
            path: args.points.clone(),
            source,
        })?;
        Box::new(BufReader::with_capacity(1 << 20, file))
    };
    let mut reader = PointReader::new(input, &args.points);
    let stdout = std::io::stdout();
    let mut out = BufWriter::with_capacity(1 << 20, stdout.lock());
    let write_error = |source| Error::Write {
        path: PathBuf::from("-"),
        source,
    };
    let mut header = String::from("x,y,z,v,r,g,b");
    if args.weights {
        for i in 0..tcf.len() {
            header.push_str(&format!(",w{i}"));
        }
    }
    writeln!(out, "{header}").map_err(write_error)?;
    let mut points: Vec<DVec3> = Vec::with_capacity(BLOCK_ROWS);
    let mut results: Vec<Evaluation> = Vec::with_capacity(BLOCK_ROWS);
    let mut scratch = Scratch::default();
    loop {
        points.clear();
        if reader.read_block(BLOCK_ROWS, &mut points)? == 0 {
            break;
        }
        results.resize(
            points.len(),
            Evaluation {
                value: 0.0,
                colour: [0.0; 3],
            },
        );
        tcf.evaluate_batch(&points, &mut results);
        for (p, e) in points.iter().zip(&results) {
            let [r, g, b] = rgb_linear_to_srgb(e.colour);
            write!(out, "{},{},{},{},{},{},{}", p.x, p.y, p.z, e.value, r, g, b)
                .map_err(write_error)?;
            if args.weights {
                for w in tcf.weights(*p, &mut scratch) {
                    write!(out, ",{w}").map_err(write_error)?;
                }
            }
            writeln!(out).map_err(write_error)?;
        }
    }
    out.flush().map_err(write_error)?;
    Ok(())
}
