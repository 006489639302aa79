//! The error type of the `scenario` module, [`ScenarioError`], and the two constructors the other
//! submodules build it with.

use std::path::PathBuf;

/// Errors of the `scenario` module; every message names the flag, field or file concerned.
#[derive(Debug, thiserror::Error)]
pub enum ScenarioError {
    /// A command-line or file value that does not parse.
    #[error("{what} '{text}': {reason}")]
    Parse {
        /// The flag or field, e.g. `--hgust` or `hgust_m`.
        what: String,
        /// The offending text.
        text: String,
        /// Why it was refused.
        reason: String,
    },
    /// A field of a [`SweepSpec`](super::SweepSpec) with an invalid value.
    #[error("{field}: {reason}")]
    Field {
        /// The field, e.g. `dt_s`.
        field: String,
        /// Why it was refused.
        reason: String,
    },
    /// A controller mode the bundle cannot run.
    #[error("controller mode '{mode}' is not available: {reason}")]
    Unavailable {
        /// The mode label.
        mode: String,
        /// What is missing.
        reason: String,
    },
    /// The memory estimate of a grid exceeds the limit.
    #[error(
        "grid too large for memory: estimated {estimated_bytes} bytes ({:.2} GiB) exceeds the limit of {limit_bytes} bytes ({:.2} GiB); make the grid smaller or split it with --shard K/N",
        *estimated_bytes as f64 / GIB,
        *limit_bytes as f64 / GIB
    )]
    TooLarge {
        /// Estimated memory [bytes].
        estimated_bytes: u64,
        /// Limit [bytes].
        limit_bytes: u64,
    },
    /// A scenario file that cannot be read.
    #[error("cannot read scenario file {}: {source}", path.display())]
    Read {
        /// The file.
        path: PathBuf,
        /// The I/O error.
        source: std::io::Error,
    },
    /// A scenario file that is malformed or holds an invalid value.
    #[error("scenario file {}: {message}", path.display())]
    File {
        /// The file.
        path: PathBuf,
        /// What is wrong, with the line or field.
        message: String,
    },
    /// A noise-level file (`--noise FILE`) that cannot be read.
    #[error("cannot read noise-level file {}: {source}", path.display())]
    NoiseRead {
        /// The file.
        path: PathBuf,
        /// The I/O error.
        source: std::io::Error,
    },
    /// A noise-level file that is malformed or holds an invalid value.
    #[error("noise-level file {}: {message}", path.display())]
    NoiseFile {
        /// The file.
        path: PathBuf,
        /// What is wrong, with the line or field.
        message: String,
    },
}

const GIB: f64 = (1u64 << 30) as f64;

pub(super) fn parse_err(what: &str, text: &str, reason: impl Into<String>) -> ScenarioError {
    ScenarioError::Parse {
        what: what.to_string(),
        text: crate::format::clip(text),
        reason: reason.into(),
    }
}

pub(super) fn field_err(field: &str, reason: impl Into<String>) -> ScenarioError {
    ScenarioError::Field {
        field: field.to_string(),
        reason: reason.into(),
    }
}
