//! Errors at the boundary of tcf.
//!
//! Every reader reports bad input as an [`InputError`] naming the file, the place in it
//! (line, field path or index) and what was expected; the command line maps it to exit
//! status 2. Failures of the work itself (a render that cannot be written, say) are
//! [`Error::Failed`], exit status 1.

use std::path::{Path, PathBuf};

/// Bad input: what a user must fix in one of their files or arguments.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{}: {place}: {expected}", file.display())]
pub struct InputError {
    /// The file (or `-` for standard input, or the argument name) that is wrong.
    pub file: PathBuf,
    /// Where in it: a line number, a JSON path such as `control_points[2].scale[1]`.
    pub place: String,
    /// What was expected there, and what was found.
    pub expected: String,
}

impl InputError {
    /// Builds an input error for `file` at `place`.
    pub fn new(
        file: impl AsRef<Path>,
        place: impl Into<String>,
        expected: impl Into<String>,
    ) -> Self {
        Self {
            file: file.as_ref().to_path_buf(),
            place: place.into(),
            expected: expected.into(),
        }
    }
}

/// Any error tcf reports.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// The input is wrong (exit status 2).
    #[error(transparent)]
    Input(#[from] InputError),
    /// An input file could not be read (exit status 2).
    #[error("{}: cannot read: {source}", path.display())]
    Read {
        /// The file that could not be read.
        path: PathBuf,
        /// Why.
        source: std::io::Error,
    },
    /// An output could not be written (exit status 1).
    #[error("{}: cannot write: {source}", path.display())]
    Write {
        /// The file that could not be written.
        path: PathBuf,
        /// Why.
        source: std::io::Error,
    },
    /// The work itself could not be done (exit status 1).
    #[error("{0}")]
    Failed(String),
}

impl Error {
    /// The process exit status SPEC §6 assigns to this error: 2 for bad input, 1 otherwise.
    pub fn exit_status(&self) -> i32 {
        match self {
            Error::Input(_) | Error::Read { .. } => 2,
            Error::Write { .. } | Error::Failed(_) => 1,
        }
    }
}

/// Result with tcf's [`Error`].
pub type Result<T, E = Error> = std::result::Result<T, E>;
