//! Model detection filters (MDFs): synthesis and analysis, paper §III.A (Eq. 15-18) with the
//! observer-based nullspace construction of `reference-model/NOTE.md` §4.2, designed in discrete time.
//!
//! # Problem (paper Eq. 15-18)
//!
//! N models `y = G_j u + G_d,j d` (j = 1..N), with y the measured outputs, u the commands and d the
//! disturbance (the gust). Filter i is `r_i = Q_i [y; u]` (Eq. 16); driven by model j it is the
//! internal form `r_ij = R_ij [u; d]`, `R_ij = Q_i [G_j G_d,j; I 0]` (Eq. 17). Required (Eq. 18):
//! `R_ii = 0` (commands and gust), `R_ij != 0` for j != i, every `Q_i` stable.
//!
//! # Why discrete time, and the gust hold
//!
//! The engine steps the plant as `x[k+1] = Phi x + Gamma_u u[k] + (Gamma1 - Gamma2) w[k] + Gamma2 w[k+1]`,
//! `y[k] = C x + D_u u[k] + D_d w[k]` (ZOH commands, FOH gust; `engine::batch`). With the state
//! `xi[k] = x[k] - Gamma2 w[k]` this is exactly the standard system
//!
//! ```text
//! xi[k+1] = Phi xi + Gamma_u u + B_d w,   B_d = Gamma1 - Gamma2 + Phi Gamma2
//! y[k]    = C xi + D_u u + D_d' w,        D_d' = D_d + C Gamma2
//! ```
//!
//! (the causal FOH form of `lti::discretize`), driven by the gust samples alone. A filter designed on
//! it decouples the engine's sampled-data loop exactly for ANY gust and command sequence, not just
//! approximately: there is no intersample error to worry about because the engine itself is this
//! recursion. Designing a continuous filter and discretising it would not be exact. (For a filter
//! rate that is a multiple of the simulation step the design is on the plant sampled at the filter
//! rate, exact only when the commands are constant over a filter step.)
//!
//! # Construction (NOTE.md §4.2; A. Varga, *Solving Fault Diagnosis Problems*, Springer 2017, §5.2)
//!
//! 1. **Preparation** (paper §III.B): input-output normalisation of the sampled models, by
//!    equilibrating the matrix of peak gains `M_kl = max_j max_w |G_j,kl(e^{jwT})|` (Ruiz scaling:
//!    rows and columns alternately divided by the square roots of their maxima), then balanced
//!    truncation of each scaled model, keeping the Hankel singular values above
//!    `prep_hsv_rel_tol * sigma_1` (a tolerance at rounding level keeps decoupling exact).
//! 2. **Output compression**: output combinations that are identically zero in every model (the two
//!    identical wing-tip accelerations of the symmetric model make `az_wtl - az_wtr = 0`) are found by
//!    an SVD of the stacked output maps `[C_j, D_j]` and removed: `y~ = U0^T W y`.
//! 3. Per model, `D_d'` (scaled, compressed) must have full column rank. With `Psi` an orthonormal
//!    basis of its left nullspace and `D_d^+` its pseudo-inverse (SVD), the gust is eliminated:
//!    `A~ = A - B_d D_d^+ C`, `B~_u = B_u - B_d D_d^+ D_u`, `B~_y = B_d D_d^+`, `C~ = Psi C`,
//!    `D~_u = Psi D_u`, and the observer
//!    `x^+ = (A~ - L C~) x^ + (B~_y + L Psi) y~ + (B~_u - L D~_u) u`, `e = Psi y~ - C~ x^ - D~_u u`
//!    gives, on its own model, `e(k) = C~ (A~ - L C~)^k e0`: independent of d and u. L is a dual LQR
//!    (discrete Riccati) gain computed for `A~ / rho` with `rho = exp(-decay_rate * T)`, so every filter
//!    pole lies inside the circle of radius rho. This is a left coprime factorisation, so it works for
//!    unstable models too. The unobservable modes of `(A~, C~)` are the invariant zeros of the gust
//!    channel; the full-order observer needs them inside radius rho (NOTE.md §4.2 states this as the
//!    solvability condition). But the residual `e = C~ (x - x^)` never depends on the unobservable part,
//!    so exactly unobservable modes are *deflated* instead (`Q_u` spanning their eigenvectors is
//!    `A~`-invariant and in `ker C~`; the observer runs on `z_o = Q_o^T x`). The reference family needs
//!    this: the free aircraft rides a constant gust, so no measured output sees it at DC — an invariant
//!    zero at s = 0 (z = 1), which sampling preserves exactly. A zero that sampling does not preserve
//!    exactly (an unstable continuous zero of the gust channel) shows up as a *nearly* unobservable mode
//!    (eigenvector test `||C~ v|| / (||C~|| ||v||)` small) that the observer cannot move without a
//!    gain of order 1 / test: below [`DEFLATE_NEAR_TOL`] it is deflated too and the exactness of the
//!    result is verified on `||R_ii||` (`exactness_tol`); between that and [`NEAR_UNOBSERVABLE_TOL`]
//!    exact decoupling is refused. Either way an unstable invariant zero that matters ends in
//!    [`MdfError::UndetectableGustZero`].
//! 4. **Scalar residual**: `r_i = c_i h^T Psi^T e` with one direction h for all filters: the dominant
//!    eigenvector of `sum_{i != j} S_ij / tr S_ij`, `S_ij = sum_w Re(E_ij E_ij^H)` the mismatch energy
//!    of the vector residual E_ij on a frequency grid.
//! 5. **Normalisation** (Eq. 23): scale factors `c_i` minimising `sum_{i<j} (log c_i R_ij - log c_j R_ji)^2`
//!    (the least-squares form of FaultDetectionTools' `normalize` option, which equalises
//!    `||R_1j|| = ||R_j1||`), then a common factor that makes the smallest off-diagonal gain one.
//! 6. **Reduction**: each scalar filter is reduced by frequency-weighted balanced truncation with the
//!    input weight `V_i = [G_i G_d,i; I 0]` (its own model: D. Enns, "Model reduction with balanced
//!    realizations: an error bound and a frequency weighted generalization", IEEE CDC 1984), since the
//!    requirement is on `R_ii = Q_i V_i`. The smallest stable order (at most `max_reduced_order`) with
//!    `||R_ii||_inf <= reduce_bound * min_j ||R_ij||_inf` is kept (screened on the frequency grid,
//!    confirmed with exact norms). For the reference family this needs about 30 states, so with the
//!    default cap of 20 the outcome is [`Reduction::NotMet`] (with the order that would be needed) and
//!    the full-order filter is used; raise `max_reduced_order` to get the reduced one.
//!
//! Norms: `||R_ij||_inf` are exact (`lti::norms::hinf_norm`) for stable internal forms, and
//! frequency-grid peaks (L-infinity on the unit circle) otherwise; inputs of `R_ij` are the normalised
//! commands and gust (`u = D_u u~`), so the gains compare channels on an equal footing (paper §III.B).
//!
//! When exact decoupling is impossible (no measured output with gust feedthrough, or an invariant zero
//! of the gust channel outside the circle of radius rho that cannot be deflated) [`synthesize_mdfs`]
//! returns an error saying why; [`synthesize_mdfs_approximate`] then offers the approximate
//! alternative (Varga's AMD problem: maximise `min_j ||R_ij|| / ||R_ii||` over a fixed-order filter).
//!
//! Gramians of the reduction are computed by Smith doubling (`lti::stein`, no Schur form of the
//! stiff plant-filter cascades is needed), and `A~`'s unobservable modes by
//! eigenvalues plus inverse iteration (an orthogonal observability staircase is unreliable in discrete
//! time at small T, where the observability matrix of `A~ ~ I + T A` rank-decays like T^k).
//!
//! # Layout, by stage
//!
//! This file holds the types and options; the stages live in `sampled` (sampled models, frequency
//! grid, IO scaling), `prepare` (steps 1-2: scaled, truncated design models, output compression,
//! the shared family preparation), `vector_filter` (step 3), `internal` (internal form and norms),
//! `direction` (steps 4-5: residual direction, normalisation), `reduce` (step 6), `exact`
//! ([`synthesize_mdfs`]), `approximate` ([`synthesize_mdfs_approximate`]), `noise_aware`
//! ([`synthesize_mdfs_noise_aware`]: exact decoupling, gap over noise gain maximised per filter) and `attach`
//! ([`attach_mdfs`]). The frequency-weighted balanced truncation and Smith doubling are in
//! [`crate::lti::weighted`].

// Index loops over small matrices read like the formulas; `!(a > b)` is deliberate: it is true for NaN.
#![allow(clippy::needless_range_loop, clippy::neg_cmp_op_on_partial_ord)]

mod approximate;
mod attach;
mod direction;
mod exact;
mod internal;
mod noise_aware;
mod prepare;
mod reduce;
mod sampled;
#[cfg(test)]
mod test_support;
mod vector_filter;

pub use approximate::{synthesize_mdfs_approximate, ApproxOptions};
pub use attach::{attach_mdfs, attach_mdfs_with, case_models};
pub use direction::symmetrising_scales;
pub use exact::{synthesize_mdfs, FEEDTHROUGH_TOL};
pub use internal::{gain, internal_form};
pub use noise_aware::{
    noise_gain, synthesize_mdfs_noise_aware, NoiseAwareChoice, NoiseAwareOptions,
};
pub use sampled::{frequency_grid, io_scaling, SampledModel};
pub use vector_filter::{DEFLATE_NEAR_TOL, EXACT_UNOBSERVABLE_TOL, NEAR_UNOBSERVABLE_TOL};

use crate::lti::weighted::WeightedError;
use crate::lti::{Discrete, LtiError, StateSpace};
use nalgebra::Complex;

type C64 = Complex<f64>;

/// Name of the residual output of every MDF.
pub const RESIDUAL_OUTPUT: &str = "r";

/// Errors of the MDF synthesis and analysis. Messages name the model (0-based index and, where
/// known, its tip mass), the signal or the option.
#[derive(Debug, thiserror::Error)]
pub enum MdfError {
    /// An option out of range.
    #[error("MDF option {field}: {reason}")]
    BadOption {
        /// The field of [`MdfOptions`].
        field: &'static str,
        /// What is wrong.
        reason: String,
    },
    /// Fewer than two models: nothing to distinguish.
    #[error("model detection needs at least two models, got {0}")]
    TooFewModels(usize),
    /// A model lacks a signal, or the models disagree in their signals.
    #[error("model {model}: {reason}")]
    Signals {
        /// 0-based model index.
        model: usize,
        /// What is wrong.
        reason: String,
    },
    /// No measured output has gust feedthrough: the observer-based exact construction needs
    /// `rank D_d = m_d`.
    #[error(
        "model {model}: exact gust decoupling is impossible with this construction: {reason}. \
         Use synthesize_mdfs_approximate (maximises min_j ||R_ij|| / ||R_ii|| over a fixed-order filter) instead"
    )]
    NoGustFeedthrough {
        /// 0-based model index.
        model: usize,
        /// Rank and singular values found.
        reason: String,
    },
    /// The gust channel has an invariant zero outside the allowed pole region: `(A~, C~)` is not
    /// detectable, no stable filter decouples the gust exactly.
    #[error(
        "model {model}: exact gust decoupling is impossible: {reason}. \
         Use synthesize_mdfs_approximate (maximises min_j ||R_ij|| / ||R_ii|| over a fixed-order filter) instead"
    )]
    UndetectableGustZero {
        /// 0-based model index.
        model: usize,
        /// The zero(s) and the test.
        reason: String,
    },
    /// Two models cannot be told apart: the filter of one gives (numerically) no residual on the
    /// other.
    #[error(
        "models {i} and {j} cannot be distinguished: ||R_ij|| = {gap:.3e} is at rounding level \
         ({relative:.1e} of the gain bound ||Q_i|| ||V_j||); are the two models identical?"
    )]
    Indistinguishable {
        /// Filter index.
        i: usize,
        /// Model index.
        j: usize,
        /// Frequency-grid estimate of ||R_ij||.
        gap: f64,
        /// Gap relative to the product of the filter and model gains.
        relative: f64,
    },
    /// A numerical routine failed.
    #[error("{context}: {source}")]
    Lti {
        /// What was being done.
        context: String,
        /// The underlying error.
        source: LtiError,
    },
}

fn lti(context: impl Into<String>) -> impl FnOnce(LtiError) -> MdfError {
    let context = context.into();
    move |source| MdfError::Lti { context, source }
}

/// [`MdfError::Lti`] from a failed step of [`crate::lti::weighted`] (its context, its source).
fn weighted_err(e: WeightedError) -> MdfError {
    MdfError::Lti {
        context: e.context.into(),
        source: e.source,
    }
}

/// Names of the signals the filters use.
#[derive(Clone, Debug, PartialEq)]
pub struct MdfSignals {
    /// Measured outputs fed to the filters, in filter-input order (paper: theta, q, v_ias, alpha,
    /// az_fu, az_wtl, az_wtr).
    pub measured: Vec<String>,
    /// Commands fed to the filters, after the measured outputs (paper: u_ail, u_rud).
    pub commands: Vec<String>,
    /// The disturbance input to decouple (the gust, `w_gust`) [m/s].
    pub disturbance: String,
}

impl Default for MdfSignals {
    /// The paper's signals (§III.B) with the bundle's names.
    fn default() -> Self {
        MdfSignals {
            measured: crate::bundle::MEASURED_OUTPUTS
                .iter()
                .map(|s| s.to_string())
                .collect(),
            commands: crate::bundle::COMMANDS
                .iter()
                .map(|s| s.to_string())
                .collect(),
            disturbance: crate::bundle::GUST_INPUT.to_string(),
        }
    }
}

/// Options of the MDF synthesis. Defaults give the design of the module documentation.
#[derive(Clone, Debug, PartialEq)]
pub struct MdfOptions {
    /// Signal names.
    pub signals: MdfSignals,
    /// Filter sample time T [s] (default 0.002 s, the engine's step, so decoupling is exact in the
    /// engine's loop).
    pub filter_dt_s: f64,
    /// Balanced truncation of the scaled models before design keeps Hankel singular values above
    /// this fraction of the largest [-] (default 1e-14: only numerically uncontrollable or
    /// unobservable states go, which keeps `R_ii` at rounding level; larger values trade exactness
    /// for order).
    pub prep_hsv_rel_tol: f64,
    /// Decay rate sigma of the filter poles [1/s]: every pole satisfies `|z| <= exp(-sigma T)`
    /// (default 1 1/s: a 1 s residual memory, matched to the evaluator's 5 s forgetting time).
    pub decay_rate_per_s: f64,
    /// State weight of the dual LQR (observer) Riccati equation, relative to the unit weight of the
    /// scaled outputs [-] (default 1).
    pub observer_state_weight: f64,
    /// Relative rank tolerance for the output compression and for `rank D_d` [-] (default 1e-9).
    pub rank_tol: f64,
    /// Points of the logarithmic frequency grid from 1e-3 rad/s to the Nyquist frequency (default 400).
    pub grid_points: usize,
    /// Relative tolerance of the exact H-infinity norms [-] (default 1e-6).
    pub hinf_rel_tol: f64,
    /// Reduction requirement: `||R_ii|| <= reduce_bound * min_j ||R_ij||` [-] (default 1e-3).
    pub reduce_bound: f64,
    /// Largest order the reduction may keep (default 20).
    pub max_reduced_order: usize,
    /// Put the reduced filter (when it meets the bound within `max_reduced_order`) in
    /// [`MdfDesign::filter`]; otherwise, or when false, the full-order filter goes there.
    pub prefer_reduced: bool,
    /// `Indistinguishable` when `||R_ij|| < distinguish_tol ||Q_i|| ||V_j||` (default 1e-9).
    pub distinguish_tol: f64,
    /// An exact design must reach `||R_ii|| <= exactness_tol min_j ||R_ij||` (exact norms), checked
    /// after the design (default 1e-8, the issue's full-order requirement).
    pub exactness_tol: f64,
}

impl Default for MdfOptions {
    fn default() -> Self {
        MdfOptions {
            signals: MdfSignals::default(),
            filter_dt_s: 0.002,
            prep_hsv_rel_tol: 1e-14,
            decay_rate_per_s: 1.0,
            observer_state_weight: 1.0,
            rank_tol: 1e-9,
            grid_points: 400,
            hinf_rel_tol: 1e-6,
            reduce_bound: 1e-3,
            max_reduced_order: 20,
            prefer_reduced: true,
            distinguish_tol: 1e-9,
            exactness_tol: 1e-8,
        }
    }
}

impl MdfOptions {
    /// Checks every field; errors name it.
    pub fn validate(&self) -> Result<(), MdfError> {
        let bad = |field, reason: String| Err(MdfError::BadOption { field, reason });
        if !(self.filter_dt_s.is_finite() && self.filter_dt_s > 0.0) {
            return bad(
                "filter_dt_s",
                format!("must be positive, got {} s", self.filter_dt_s),
            );
        }
        if !(self.prep_hsv_rel_tol.is_finite() && (0.0..1.0).contains(&self.prep_hsv_rel_tol)) {
            return bad(
                "prep_hsv_rel_tol",
                format!("must be in [0, 1), got {}", self.prep_hsv_rel_tol),
            );
        }
        if !(self.decay_rate_per_s.is_finite() && self.decay_rate_per_s >= 0.0) {
            return bad(
                "decay_rate_per_s",
                format!("must be >= 0, got {} 1/s", self.decay_rate_per_s),
            );
        }
        if !(self.observer_state_weight.is_finite() && self.observer_state_weight > 0.0) {
            return bad(
                "observer_state_weight",
                format!("must be positive, got {}", self.observer_state_weight),
            );
        }
        if !(self.rank_tol.is_finite() && self.rank_tol > 0.0 && self.rank_tol < 1.0) {
            return bad(
                "rank_tol",
                format!("must be in (0, 1), got {}", self.rank_tol),
            );
        }
        if self.grid_points < 16 {
            return bad(
                "grid_points",
                format!("must be at least 16, got {}", self.grid_points),
            );
        }
        if !(self.hinf_rel_tol.is_finite() && self.hinf_rel_tol > 0.0 && self.hinf_rel_tol < 1.0) {
            return bad(
                "hinf_rel_tol",
                format!("must be in (0, 1), got {}", self.hinf_rel_tol),
            );
        }
        if !(self.reduce_bound.is_finite() && self.reduce_bound > 0.0) {
            return bad(
                "reduce_bound",
                format!("must be positive, got {}", self.reduce_bound),
            );
        }
        if !(self.distinguish_tol.is_finite()
            && self.distinguish_tol > 0.0
            && self.distinguish_tol < 1.0)
        {
            return bad(
                "distinguish_tol",
                format!("must be in (0, 1), got {}", self.distinguish_tol),
            );
        }
        if !(self.exactness_tol.is_finite() && self.exactness_tol > 0.0 && self.exactness_tol < 1.0)
        {
            return bad(
                "exactness_tol",
                format!("must be in (0, 1), got {}", self.exactness_tol),
            );
        }
        if self.signals.measured.is_empty() {
            return bad("signals.measured", "must name at least one output".into());
        }
        Ok(())
    }
}

/// Which MDF design to make (`sweep synth --mdf-design`).
#[derive(Clone, Debug, PartialEq)]
pub enum MdfMethod {
    /// The exact design of the module documentation ([`synthesize_mdfs`]): one residual direction
    /// for all filters, observer weight and no post-filter as in [`MdfOptions`].
    Exact,
    /// Exact decoupling with, per filter, the observer weight, low-pass post-filter and direction
    /// that maximise the smallest gap over the sensor-noise gain ([`synthesize_mdfs_noise_aware`]).
    NoiseAware(NoiseAwareOptions),
}

impl MdfMethod {
    /// The label `sweep synth --mdf-design` takes (`exact`, `noise-aware`).
    pub fn label(&self) -> &'static str {
        match self {
            MdfMethod::Exact => "exact",
            MdfMethod::NoiseAware(_) => "noise-aware",
        }
    }
}

/// How well a filter decouples its own model.
#[derive(Clone, Debug, PartialEq)]
pub enum Decoupling {
    /// Exact decoupling (observer-based nullspace construction).
    Exact,
    /// Approximate decoupling; `ratio = min_j ||R_ij|| / ||R_ii||` achieved.
    Approximate {
        /// The achieved gap ratio [-].
        ratio: f64,
    },
}

/// Outcome of the order reduction of one filter (a status value, not an error).
#[derive(Clone, Debug, PartialEq)]
pub enum Reduction {
    /// The bound holds at `order` <= `max_reduced_order`.
    Met {
        /// Reduced order.
        order: usize,
    },
    /// No stable order up to `max_reduced_order` meets the bound.
    NotMet {
        /// The order (<= max) with the best ratio `||R_ii|| / min_j ||R_ij||` (grid estimate).
        best_order: usize,
        /// That ratio [-].
        best_ratio: f64,
        /// The smallest order above the cap that meets the bound on the frequency grid, if any.
        order_needed: Option<usize>,
    },
    /// Fixed-order design (approximate alternative): the filter has `order` states.
    FixedOrder {
        /// Order [-].
        order: usize,
    },
}

/// The filter of one model and its analysis numbers.
#[derive(Clone, Debug)]
pub struct MdfDesign {
    /// The filter used downstream (reduced or full, see [`MdfOptions::prefer_reduced`]): discrete at
    /// the filter rate, inputs the measured outputs then the commands (physical units), one output
    /// [`RESIDUAL_OUTPUT`] (dimensionless, normalised as in the module documentation).
    pub filter: StateSpace<Discrete>,
    /// The full-order filter (exact decoupling).
    pub full: StateSpace<Discrete>,
    /// The reduced filter, when a stable reduced order meets the bound within the cap.
    pub reduced: Option<StateSpace<Discrete>>,
    /// Order of the sampled model (states of the plant as given).
    pub model_order: usize,
    /// Order of the prepared (normalised, balanced-truncated) design model.
    pub design_model_order: usize,
    /// Error bound of the preparation truncation, `2 sum` of the discarded Hankel singular values of
    /// the normalised model [normalised output per normalised input].
    pub prep_error_bound: f64,
    /// Reduction outcome.
    pub reduction: Reduction,
    /// Exact or approximate decoupling.
    pub decoupling: Decoupling,
    /// `||R_ii||_inf` of the full-order filter (exact norm) [residual per normalised input].
    pub r_ii_full: f64,
    /// `||R_ii||_inf` of the reduced filter, when there is one.
    pub r_ii_reduced: Option<f64>,
    /// `||R_ij||_inf` of [`MdfDesign::filter`] on every model j (entry i is `R_ii`).
    pub r_row: Vec<f64>,
    /// `min_{j != i} ||R_ij||_inf` of [`MdfDesign::filter`].
    pub r_ij_min: f64,
    /// Largest pole modulus of [`MdfDesign::filter`] [-] (< 1).
    pub max_pole_modulus: f64,
    /// States of the gust-eliminated pair (A~, C~) removed as exactly unobservable (they do not enter
    /// the residual).
    pub unobservable_removed: usize,
    /// Continuous equivalents `ln(z) / T` of the removed unobservable modes with `|z| >= rho`: invariant
    /// zeros of the gust channel that survive sampling (e.g. s = 0: the free aircraft rides a constant
    /// gust, so no measured output sees it at DC) [rad/s].
    pub gust_zeros_removed_rad_s: Vec<C64>,
}

impl MdfDesign {
    /// Order of [`MdfDesign::full`].
    pub fn full_order(&self) -> usize {
        self.full.n_states()
    }
    /// Order of [`MdfDesign::reduced`], if any.
    pub fn reduced_order(&self) -> Option<usize> {
        self.reduced.as_ref().map(StateSpace::n_states)
    }
}

/// Everything the synthesis produced: one design per model and the shared preparation data.
#[derive(Clone, Debug)]
pub struct MdfSynthesis {
    /// One filter per model, in model order.
    pub designs: Vec<MdfDesign>,
    /// `gap[i][j] = ||R_ij||_inf` of the used filters (paper Fig. 9) [residual per normalised input].
    pub gap: Vec<Vec<f64>>,
    /// Output normalisation: scaled output k is `y_k / output_scale[k]` [output units].
    pub output_scale: Vec<f64>,
    /// Input normalisation: physical input l is `input_scale[l]` times the normalised one (commands,
    /// then the disturbance) [input units].
    pub input_scale: Vec<f64>,
    /// Output combinations (rows, over the measured outputs, in scaled units) that are identically
    /// zero in every model and were removed (e.g. `az_wtl - az_wtr` / sqrt 2).
    pub dropped_output_combinations: Vec<Vec<f64>>,
    /// The common residual direction h (in the compressed scaled output space); empty for the
    /// approximate alternative, whose directions differ per filter.
    pub residual_direction: Vec<f64>,
    /// Normalisation factors c_i (Eq. 23 symmetry), one per filter [-].
    pub normalisation: Vec<f64>,
}
