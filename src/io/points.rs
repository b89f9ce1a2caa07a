//! The points CSV of `tcf eval` (SPEC §6): rows `x,y,z`, an optional header line.
//!
//! Rows are read in blocks, so a file of any length is streamed in bounded memory. Blank
//! lines are skipped; the first line may be a header (any line whose fields are not all
//! numbers); every other line must hold exactly three finite numbers separated by commas.

use std::io::BufRead;
use std::path::{Path, PathBuf};

use glam::DVec3;

use crate::error::{Error, InputError, Result};

/// A streaming reader of `x,y,z` rows.
pub struct PointReader<R> {
    reader: R,
    file: PathBuf,
    line_number: usize,
    line: String,
}

impl<R: BufRead> PointReader<R> {
    /// Wraps `reader`; `file` names it in errors (`-` for standard input).
    pub fn new(reader: R, file: &Path) -> Self {
        Self {
            reader,
            file: file.to_path_buf(),
            line_number: 0,
            line: String::new(),
        }
    }

    /// Appends up to `max` points to `out`; returns how many were read (0 at the end).
    pub fn read_block(&mut self, max: usize, out: &mut Vec<DVec3>) -> Result<usize> {
        let mut count = 0;
        while count < max {
            self.line.clear();
            let bytes = self
                .reader
                .read_line(&mut self.line)
                .map_err(|source| Error::Read {
                    path: self.file.clone(),
                    source,
                })?;
            if bytes == 0 {
                break;
            }
            self.line_number += 1;
            let text = self.line.trim();
            if text.is_empty() {
                continue;
            }
            match parse_row(text) {
                Ok(p) => {
                    out.push(p);
                    count += 1;
                }
                Err(_) if self.line_number == 1 && is_header(text) => {}
                Err(expected) => {
                    return Err(InputError::new(
                        &self.file,
                        format!("line {}", self.line_number),
                        expected,
                    )
                    .into());
                }
            }
        }
        Ok(count)
    }
}

/// A header has at least one field that does not start like a number.
fn is_header(text: &str) -> bool {
    text.split(',')
        .any(|f| f.trim().parse::<f64>().is_err() && !f.trim().is_empty())
}

/// Parses `x,y,z` into a point, or says what was expected.
pub fn parse_row(text: &str) -> std::result::Result<DVec3, String> {
    let fields: Vec<&str> = text.split(',').map(str::trim).collect();
    if fields.len() != 3 {
        return Err(format!(
            "expected 3 comma-separated numbers x,y,z, found {} field(s): {text:?}",
            fields.len()
        ));
    }
    let mut xyz = [0.0; 3];
    for (c, (value, field)) in xyz.iter_mut().zip(&fields).enumerate() {
        let name = ["x", "y", "z"][c];
        *value = field
            .parse::<f64>()
            .map_err(|_| format!("expected a number for {name}, found {field:?}"))?;
        if !value.is_finite() {
            return Err(format!(
                "expected a finite number for {name}, found {field:?}"
            ));
        }
    }
    Ok(DVec3::from_array(xyz))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn read_all(text: &str) -> Result<Vec<DVec3>> {
        let mut r = PointReader::new(text.as_bytes(), Path::new("p.csv"));
        let mut out = Vec::new();
        while r.read_block(2, &mut out)? > 0 {}
        Ok(out)
    }

    #[test]
    fn header_blank_lines_and_blocks() {
        let pts = read_all("x,y,z\n1,2,3\n\n 4 , 5 ,6\r\n-1e3,0,7.5\n").unwrap();
        assert_eq!(
            pts,
            vec![
                DVec3::new(1.0, 2.0, 3.0),
                DVec3::new(4.0, 5.0, 6.0),
                DVec3::new(-1e3, 0.0, 7.5)
            ]
        );
    }

    #[test]
    fn bad_rows_name_their_line() {
        let e = read_all("1,2,3\n4,5\n").unwrap_err().to_string();
        assert!(
            e.starts_with("p.csv: line 2: expected 3 comma-separated numbers"),
            "{e}"
        );
        let e = read_all("1,2,3\n4,five,6\n").unwrap_err().to_string();
        assert!(e.contains("line 2: expected a number for y"), "{e}");
        let e = read_all("x,y,z\n1,2,NaN\n").unwrap_err().to_string();
        assert!(e.contains("line 2: expected a finite number for z"), "{e}");
        let e = read_all("1,2,3\nx,y,z\n").unwrap_err().to_string();
        assert!(e.contains("line 2"), "{e}");
        let e = read_all("1,2,inf\n").unwrap_err().to_string();
        assert!(e.contains("line 1: expected a finite number for z"), "{e}");
    }
}
