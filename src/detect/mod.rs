//! The model-detection study: the gap matrix `||R_ij||_inf` (paper Fig. 9, Eq. 17 and 23), the
//! detection time histories of residuals, evaluated residuals and switching indices (paper Fig. 10,
//! Eq. 16 and 19-22), and conditions beyond the paper (intermediate masses, a fuel-burn ramp, a gust
//! during detection, seeded sensor noise). No I/O: [`crate::detect_report`] writes the files.
//!
//! Time histories come from the engine ([`crate::engine::build_batch`] and the CPU backend in f64),
//! run in the open-loop controller mode: the MDFs, evaluators and switching run in every mode, and
//! without GLA feedback the detection is studied on its own (the paper's Fig. 10 set-up: constant
//! plant, 1 deg `u_ail` step at 1 s, evaluators alpha = 2, beta = 3, lambda = 0.2 1/s, switching
//! low-pass omega_0 = 1 rad/s, zeta = 1, initialised to case 1).
//!
//! **Sensor noise** is not an engine feature yet. Because the runs are open loop, the residual is
//! linear in the measurements and the noise does not feed back into the plant, so a noisy run is
//! exactly the engine's noise-free residual plus each filter's response to the noise alone
//! (superposition); the evaluator and switching (Eq. 19-22) are then re-run here with the engine's own
//! exact discretisation ([`evaluate`], checked against the engine's histories in the tests). With GLA
//! feedback (mmac mode) this superposition would not hold: that needs noise inside the engine.

// Index loops over per-case series read like Eq. 19-22.
#![allow(clippy::needless_range_loop)]

mod gap;
mod history;
mod noise;
mod study;

pub use gap::{bundle_gap_matrix, design_range_grid, gap_matrix, grid_gap_matrix, GapMatrix};
pub use history::{
    evaluate, fig10_histories, metrics, selections, DetectionHistory, DetectionMetrics,
};
pub use noise::SensorNoise;
pub use study::{default_conditions, detection_study, StudyCondition, StudyOptions, StudyRow};

use crate::bundle::{EvaluatorParams, SwitchingParams};
use crate::engine::EngineError;
use crate::synth::mdf::MdfError;

/// Errors of the detection study; messages name the case, condition or option.
#[derive(Debug, thiserror::Error)]
pub enum DetectError {
    /// The bundle cannot be studied as asked.
    #[error("{0}")]
    Bundle(String),
    /// An option out of range.
    #[error("detection option {field}: {reason}")]
    BadOption {
        /// The field.
        field: &'static str,
        /// What is wrong.
        reason: String,
    },
    /// MDF synthesis or analysis failed.
    #[error(transparent)]
    Mdf(#[from] MdfError),
    /// The engine refused the runs.
    #[error("engine: {0}")]
    Engine(#[from] EngineError),
}

/// Options of the time-domain detection runs. Defaults: the paper's Fig. 10 set-up.
#[derive(Clone, Debug, PartialEq)]
pub struct DetectOptions {
    /// Simulation step [s] (default 0.002).
    pub dt_s: f64,
    /// Simulated time of constant-mass runs [s] (default 20).
    pub duration_s: f64,
    /// Detection excitation: `u_ail` step amplitude [rad] (paper: 1 deg).
    pub exc_u_ail_rad: f64,
    /// Step time [s] (paper: 1 s).
    pub exc_t_s: f64,
    /// Evaluator parameters (Eq. 19-20; paper alpha = 2, beta = 3, lambda = 0.2 1/s).
    pub evaluator: EvaluatorParams,
    /// Switching parameters (Eq. 21-22; paper omega_0 = 1 rad/s, zeta = 1, initial case 1).
    pub switching: SwitchingParams,
    /// CPU threads (default 1: results do not depend on it).
    pub threads: usize,
    /// Keep every k-th step in the returned histories (default 1: all).
    pub history_every: usize,
}

impl Default for DetectOptions {
    fn default() -> Self {
        DetectOptions {
            dt_s: 0.002,
            duration_s: 20.0,
            exc_u_ail_rad: 1f64.to_radians(),
            exc_t_s: 1.0,
            evaluator: EvaluatorParams::default(),
            switching: SwitchingParams::default(),
            threads: 1,
            history_every: 1,
        }
    }
}

impl DetectOptions {
    /// Checks the fields; errors name them.
    pub fn validate(&self) -> Result<(), DetectError> {
        let bad = |field, reason: String| Err(DetectError::BadOption { field, reason });
        if !(self.dt_s.is_finite() && self.dt_s > 0.0) {
            return bad("dt_s", format!("must be positive, got {}", self.dt_s));
        }
        if !(self.duration_s.is_finite() && self.duration_s > self.exc_t_s) {
            return bad(
                "duration_s",
                format!(
                    "must exceed the excitation time {} s, got {}",
                    self.exc_t_s, self.duration_s
                ),
            );
        }
        if !(self.exc_u_ail_rad.is_finite() && self.exc_t_s.is_finite() && self.exc_t_s >= 0.0) {
            return bad(
                "exc_t_s",
                "excitation must be finite with a non-negative time".into(),
            );
        }
        if self.history_every == 0 {
            return bad("history_every", "must be at least 1".into());
        }
        let e = &self.evaluator;
        if !(e.alpha >= 0.0
            && e.beta > 0.0
            && e.lambda_per_s > 0.0
            && e.alpha.is_finite()
            && e.beta.is_finite()
            && e.lambda_per_s.is_finite())
        {
            return bad(
                "evaluator",
                format!("need alpha >= 0, beta > 0, lambda > 0 (Eq. 19), got {e:?}"),
            );
        }
        let s = &self.switching;
        if !(s.omega0_rad_s > 0.0
            && s.zeta > 0.0
            && s.omega0_rad_s.is_finite()
            && s.zeta.is_finite())
        {
            return bad(
                "switching",
                format!("need omega0 > 0 and zeta > 0, got {s:?}"),
            );
        }
        Ok(())
    }
}
