//! Linear-systems numerics in f64: state-space types with named signals, interconnection,
//! exact discretisation, frequency response, norms, matrix equations, reductions and realisations.
//!
//! No I/O and no aircraft knowledge live here (DESIGN.md §2).

pub mod bdschur;
pub mod discretize;
pub mod freq;
pub mod linalg;
pub mod lyap;
pub mod magnitude;
pub mod norms;
pub mod reduce;
pub mod riccati;
pub mod schur;
mod ss;
pub mod stein;
pub mod weighted;

pub use magnitude::{check_entries, MAX_ENTRY_MAGNITUDE};
pub use ss::interconnect::{block_diag, connect};
pub use ss::{Continuous, Discrete, StateSpace, TimeDomain};

/// Dense real matrix used throughout.
pub type Mat = nalgebra::DMatrix<f64>;

/// Errors of the `lti` module: bad input to a constructor or a numerical method that cannot proceed.
#[derive(Debug, thiserror::Error, Clone, PartialEq)]
pub enum LtiError {
    /// A matrix has the wrong shape.
    #[error("matrix {matrix} must be {}x{} but is {}x{}", expected.0, expected.1, got.0, got.1)]
    Dimension {
        /// Which matrix.
        matrix: &'static str,
        /// Expected (rows, cols).
        expected: (usize, usize),
        /// Actual (rows, cols).
        got: (usize, usize),
    },
    /// A matrix has a NaN or infinite entry.
    #[error("matrix {matrix} has a non-finite entry at ({row}, {col})")]
    NonFinite {
        /// Which matrix.
        matrix: &'static str,
        /// Row index.
        row: usize,
        /// Column index.
        col: usize,
    },
    /// Wrong number of signal names.
    #[error("{expected} {kind} names expected, {got} given")]
    NameCount {
        /// input, output or state.
        kind: &'static str,
        /// Expected count.
        expected: usize,
        /// Given count.
        got: usize,
    },
    /// A signal name appears twice.
    #[error("duplicate {kind} name '{name}'")]
    DuplicateName {
        /// input, output or state.
        kind: &'static str,
        /// The name.
        name: String,
    },
    /// An empty signal name.
    #[error("empty {kind} name")]
    EmptyName {
        /// input, output or state.
        kind: &'static str,
    },
    /// A signal name that does not exist.
    #[error("unknown {kind} signal '{name}'")]
    UnknownSignal {
        /// What was looked for.
        kind: &'static str,
        /// The name.
        name: String,
    },
    /// A signal driven by two sources in an interconnection.
    #[error("signal '{0}' is driven by more than one source")]
    DoublyDriven(String),
    /// `connect` was given no blocks.
    #[error("interconnection of no systems")]
    EmptyInterconnection,
    /// Two discrete systems with different sample times.
    #[error("sample times differ: {left} s vs {right} s")]
    SampleTimeMismatch {
        /// First sample time [s].
        left: f64,
        /// Second sample time [s].
        right: f64,
    },
    /// Sample time not finite and positive.
    #[error("sample time must be finite and positive, got {0} s")]
    BadSampleTime(f64),
    /// A matrix that must be inverted is singular.
    #[error("singular matrix: {0}")]
    Singular(&'static str),
    /// An iteration did not converge.
    #[error("{what} did not converge in {iterations} iterations")]
    NotConverged {
        /// Which algorithm.
        what: &'static str,
        /// Iterations spent.
        iterations: usize,
    },
    /// A method that needs a stable (or otherwise conditioned) system was given one that is not.
    #[error("{0}")]
    Precondition(String),
}
