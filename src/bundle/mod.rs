//! The bundle (DESIGN.md §4.3): every system of a sweep as named-signal state-space matrices in
//! one JSON file — the plant family (design cases plus a mass grid), per case an optional model
//! detection filter (MDF) and an optional GLA controller, the evaluator (Eq. 19-20) and switching
//! (Eq. 21-22) parameters, and provenance. Load, validate, save: `model` holds the types, `read` the
//! JSON reader and the file hash, `write` the canonical JSON writer and the atomic save, `validate`
//! the checks every bundle passes before it is used or written.
//!
//! JSON layout (every field of every object checked; unknown fields are errors):
//!
//! ```text
//! { "version": 1, "name": "...", "airspeed_mps": 50.0,
//!   "cases": [ { "label": "450g", "tip_mass_kg": 0.45,
//!                "plant": SYSTEM, "mdf": SYSTEM | null, "controller": SYSTEM | null }, ... ],
//!   "mass_grid": [ { "tip_mass_kg": 0.0, "plant": SYSTEM }, ... ],     (optional: default = the cases)
//!   "evaluator": { "alpha": 2, "beta": 3, "lambda_per_s": 0.2 },      (optional: paper values)
//!   "switching": { "omega0_rad_s": 1, "zeta": 1, "initial_case": 0 }, (optional: paper values)
//!   "robust_controller": SYSTEM | null,  (optional: one controller for every case, mode `robust`)
//!   "provenance": { "generator": "...", "description": "...", ...any other keys } }
//! SYSTEM = { "a": [[..], ..], "b": .., "c": .., "d": .., "inputs": [..], "outputs": [..],
//!            "states": [..] (optional), "dt": null | seconds }
//! ```
//!
//! Matrices are arrays of rows. The shapes follow from the names (m inputs, p outputs) and from `a`
//! (n rows; or `states`): a n x n, b n x m, c p x n, d p x m. A matrix with no entries may be written
//! `[]` whatever its shape (`c` of a 0-state system with p outputs may be `[]` or p empty rows); for
//! MATLAB `jsonencode` output a 1 x 1 matrix may be a bare number and a one-row or one-column matrix a
//! flat list. Saving always writes the canonical form (n rows of entries, p rows of `[]` for an empty
//! `c`).

use crate::lti::LtiError;
use std::path::PathBuf;

/// Format version written to and accepted from bundle files.
pub const BUNDLE_FORMAT_VERSION: u32 = 1;

/// The signal names bundles are checked against (defined once, in `crate::signals`).
pub use crate::signals::{
    COMMANDS, GUST_INPUT, MEASURED_OUTPUTS, PLANT_INPUTS, PLANT_OUTPUTS, WRBM as LOAD_OUTPUT,
};

/// Two tip masses closer than this are the same [kg].
pub const MASS_TOLERANCE_KG: f64 = 1e-9;

/// Errors of the `bundle` module; messages name the file, system (e.g. `cases[1].controller`),
/// matrix and dimensions.
#[derive(Debug, thiserror::Error)]
pub enum BundleError {
    /// The file cannot be read.
    #[error("cannot read bundle {}: {source}", path.display())]
    Read {
        /// The file.
        path: PathBuf,
        /// The I/O error.
        source: std::io::Error,
    },
    /// The file cannot be written.
    #[error("cannot write bundle {}: {source}", path.display())]
    Write {
        /// The file (or its temporary name).
        path: PathBuf,
        /// The I/O error.
        source: std::io::Error,
    },
    /// An error inside a bundle file.
    #[error("bundle {}: {source}", path.display())]
    InFile {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        source: Box<BundleError>,
    },
    /// Malformed JSON, a missing or unknown field, or a number out of range (e.g. `1e999`).
    #[error("invalid bundle JSON: {0}")]
    Json(String),
    /// A matrix with the wrong shape or a bad entry.
    #[error("{system}: matrix {matrix} {reason}")]
    Matrix {
        /// The system, e.g. `cases[1].controller`.
        system: String,
        /// `a`, `b`, `c` or `d`.
        matrix: &'static str,
        /// Shape expected and found, or the bad entry.
        reason: String,
    },
    /// A signal name a system may not have.
    #[error("{system}: unknown {kind} signal '{name}'; {allowed}")]
    UnknownSignal {
        /// The system.
        system: String,
        /// input or output.
        kind: &'static str,
        /// The name.
        name: String,
        /// What is allowed.
        allowed: String,
    },
    /// Any other problem of one system.
    #[error("{system}: {reason}")]
    System {
        /// The system.
        system: String,
        /// What is wrong.
        reason: String,
    },
    /// A bad top-level or parameter field.
    #[error("{field}: {reason}")]
    Field {
        /// The field, e.g. `evaluator.lambda_per_s`.
        field: String,
        /// What is wrong.
        reason: String,
    },
}

fn sys_err(system: &str, reason: impl Into<String>) -> BundleError {
    BundleError::System {
        system: system.to_string(),
        reason: reason.into(),
    }
}

fn field_err(field: &str, reason: impl Into<String>) -> BundleError {
    BundleError::Field {
        field: field.to_string(),
        reason: reason.into(),
    }
}

fn lti_err(system: &str, e: LtiError) -> BundleError {
    sys_err(system, e.to_string())
}

macro_rules! both {
    ($s:expr, $x:ident => $e:expr) => {
        match $s {
            System::Continuous($x) => $e,
            System::Discrete($x) => $e,
        }
    };
}

mod model;
mod read;
mod validate;
mod write;

pub use model::{
    Bundle, DesignCase, EvaluatorParams, GridPlant, Provenance, SwitchingParams, System,
};
