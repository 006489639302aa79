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
//! Gramians of the reduction are computed by Smith doubling (no Schur form: nalgebra's QR iteration
//! does not always converge on the stiff plant-filter cascades), and `A~`'s unobservable modes by
//! eigenvalues plus inverse iteration (an orthogonal observability staircase is unreliable in discrete
//! time at small T, where the observability matrix of `A~ ~ I + T A` rank-decays like T^k).

// Index loops over small matrices read like the formulas; `!(a > b)` is deliberate: it is true for NaN.
#![allow(clippy::needless_range_loop, clippy::neg_cmp_op_on_partial_ord)]

use crate::lti::discretize::{foh_matrices, zoh_matrices};
use crate::lti::norms::hinf_norm;
use crate::lti::reduce::{balred, hankel_singular_values, jacobi_svd, sigma_max};
use crate::lti::riccati::dlqr;
use crate::lti::{Continuous, Discrete, LtiError, Mat, StateSpace};
use nalgebra::{Complex, DMatrix};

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

// ---------------------------------------------------------------------------------------------
// Sampled models
// ---------------------------------------------------------------------------------------------

/// A model sampled at the filter rate in the engine's hold structure, in standard form with the
/// disturbance entering as its sample `w[k]` (module documentation), measured outputs only.
#[derive(Clone, Debug)]
pub struct SampledModel {
    /// Phi (n x n).
    pub a: Mat,
    /// Gamma_u (n x m), ZOH of the commands.
    pub bu: Mat,
    /// B_d = Gamma1 - Gamma2 + Phi Gamma2 (n x m_d).
    pub bd: Mat,
    /// C (p x n), measured outputs.
    pub c: Mat,
    /// D_u (p x m).
    pub du: Mat,
    /// D_d' = D_d + C Gamma2 (p x m_d).
    pub dd: Mat,
    /// Continuous feedthrough D_d of the measured outputs (p x m_d), for the solvability test.
    pub dd_continuous: Mat,
    /// Continuous A (n x n), for the invariant-zero test.
    pub a_continuous: Mat,
    /// Continuous B_d (n x m_d), for the invariant-zero test.
    pub bd_continuous: Mat,
    /// Sample time [s].
    pub dt: f64,
}

impl SampledModel {
    /// Samples `plant` at `dt` [s] with ZOH on the commands and FOH on the disturbance, with exactly
    /// the calls the engine makes (`engine::build::discretise_plant`), so the matrices are the
    /// engine's to the last bit.
    pub fn new(
        plant: &StateSpace<Continuous>,
        signals: &MdfSignals,
        dt: f64,
        model: usize,
    ) -> Result<Self, MdfError> {
        let sig_err = |reason: String| MdfError::Signals { model, reason };
        let mut ins: Vec<&str> = signals.commands.iter().map(String::as_str).collect();
        ins.push(&signals.disturbance);
        let p = plant
            .select_inputs(&ins)
            .map_err(|e| sig_err(format!("inputs: {e}")))?;
        let p = p
            .select_outputs(&signals.measured)
            .map_err(|e| sig_err(format!("measured outputs: {e}")))?;
        let m = signals.commands.len();
        let bu = p.b().columns(0, m).into_owned();
        let bw = p.b().columns(m, 1).into_owned();
        let (phi, gu) = zoh_matrices(p.a(), &bu, dt);
        let (_, g1, g2) = foh_matrices(p.a(), &bw, dt);
        let bd = (&g1 - &g2) + &phi * &g2;
        let dd_c = p.d().columns(m, 1).into_owned();
        let dd = &dd_c + p.c() * &g2;
        Ok(SampledModel {
            du: p.d().columns(0, m).into_owned(),
            c: p.c().clone(),
            a: phi,
            bu: gu,
            bd,
            dd,
            dd_continuous: dd_c,
            a_continuous: p.a().clone(),
            bd_continuous: bw,
            dt,
        })
    }

    /// States.
    pub fn n(&self) -> usize {
        self.a.nrows()
    }

    /// The model `[u; d] -> y` as a discrete system with inputs scaled by `input_scale`.
    fn scaled_inputs(&self, input_scale: &[f64]) -> (Mat, Mat) {
        let mut b = Mat::zeros(self.n(), self.bu.ncols() + 1);
        let mut d = Mat::zeros(self.c.nrows(), self.bu.ncols() + 1);
        b.columns_mut(0, self.bu.ncols()).copy_from(&self.bu);
        b.columns_mut(self.bu.ncols(), 1).copy_from(&self.bd);
        d.columns_mut(0, self.bu.ncols()).copy_from(&self.du);
        d.columns_mut(self.bu.ncols(), 1).copy_from(&self.dd);
        for (l, s) in input_scale.iter().enumerate() {
            b.column_mut(l).scale_mut(*s);
            d.column_mut(l).scale_mut(*s);
        }
        (b, d)
    }

    /// `V = [G G_d; I 0]` with normalised inputs: inputs `[u~; d~]`, outputs `[y; u]` (physical).
    pub fn weight(&self, input_scale: &[f64]) -> Result<StateSpace<Discrete>, MdfError> {
        let (b, d) = self.scaled_inputs(input_scale);
        let (p, m) = (self.c.nrows(), self.bu.ncols());
        let mut c = Mat::zeros(p + m, self.n());
        c.rows_mut(0, p).copy_from(&self.c);
        let mut dv = Mat::zeros(p + m, m + 1);
        dv.rows_mut(0, p).copy_from(&d);
        for l in 0..m {
            dv[(p + l, l)] = input_scale[l];
        }
        StateSpace::new(self.a.clone(), b, c, dv, Discrete { dt: self.dt })
            .map_err(lti("model weight [G Gd; I 0]"))
    }
}

/// Logarithmic grid from 1e-3 rad/s to the Nyquist frequency pi / dt, `n` points [rad/s].
pub fn frequency_grid(dt: f64, n: usize) -> Vec<f64> {
    let (lo, hi) = (1e-3f64.ln(), (std::f64::consts::PI / dt).ln());
    (0..n)
        .map(|k| (lo + (hi - lo) * k as f64 / (n - 1) as f64).exp())
        .collect()
}

/// Peak gain on the grid of a sequence of frequency responses, ignoring non-finite points.
fn grid_peak(resp: &[DMatrix<C64>]) -> f64 {
    resp.iter()
        .map(sigma_max)
        .filter(|v| v.is_finite())
        .fold(0.0, f64::max)
}

// ---------------------------------------------------------------------------------------------
// Preparation
// ---------------------------------------------------------------------------------------------

/// Input-output normalisation of a family (module documentation, step 1): `(output_scale,
/// input_scale)` such that the peak-gain matrix of `diag(1/output_scale) G diag(input_scale)` has
/// every row and column maximum near one (Ruiz equilibration, 30 sweeps, of the elementwise peak
/// gains on the frequency grid over all models).
pub fn io_scaling(models: &[SampledModel], grid: &[f64]) -> Result<(Vec<f64>, Vec<f64>), MdfError> {
    let first = models.first().ok_or(MdfError::TooFewModels(0))?;
    let (p, mi) = (first.c.nrows(), first.bu.ncols() + 1);
    let mut peak = Mat::zeros(p, mi);
    for (j, md) in models.iter().enumerate() {
        let (b, d) = md.scaled_inputs(&vec![1.0; mi]);
        let sys = StateSpace::new(md.a.clone(), b, md.c.clone(), d, Discrete { dt: md.dt })
            .map_err(lti(format!("model {j}: sampled model")))?;
        for g in sys.freqresp(grid) {
            for k in 0..p {
                for l in 0..mi {
                    let v = g[(k, l)].norm();
                    if v.is_finite() && v > peak[(k, l)] {
                        peak[(k, l)] = v;
                    }
                }
            }
        }
    }
    let mut ys = vec![1.0; p];
    let mut us = vec![1.0; mi];
    for _ in 0..30 {
        for k in 0..p {
            let mx = (0..mi)
                .map(|l| peak[(k, l)] * us[l] / ys[k])
                .fold(0.0, f64::max);
            if mx > 0.0 {
                ys[k] *= mx.sqrt();
            }
        }
        for l in 0..mi {
            let mx = (0..p)
                .map(|k| peak[(k, l)] * us[l] / ys[k])
                .fold(0.0, f64::max);
            if mx > 0.0 {
                us[l] /= mx.sqrt();
            }
        }
    }
    Ok((ys, us))
}

/// A prepared design model: scaled, compressed outputs; balanced-truncated.
struct Prepared {
    a: Mat,
    bu: Mat,
    bd: Mat,
    /// Compressed scaled outputs `U0^T W C` (r x n).
    c: Mat,
    du: Mat,
    dd: Mat,
    error_bound: f64,
}

/// Scaled model (outputs / ys, inputs as given — commands and disturbance keep physical units so
/// the filter is exact in them) balanced-truncated at `tol`.
fn prepare(
    md: &SampledModel,
    ys: &[f64],
    us: &[f64],
    tol: f64,
    j: usize,
) -> Result<(StateSpace<Discrete>, f64), MdfError> {
    let p = md.c.nrows();
    let w = Mat::from_fn(p, p, |a, b| if a == b { 1.0 / ys[a] } else { 0.0 });
    let (b, d) = md.scaled_inputs(us);
    let sys = StateSpace::new(md.a.clone(), b, &w * &md.c, &w * d, Discrete { dt: md.dt })
        .map_err(lti(format!("model {j}: scaled model")))?;
    let hsv =
        hankel_singular_values(&sys).map_err(lti(format!("model {j}: Hankel singular values")))?;
    let s1 = hsv
        .iter()
        .copied()
        .filter(|s| s.is_finite())
        .fold(0.0, f64::max);
    let keep = hsv
        .iter()
        .filter(|&&s| !s.is_finite() || s > tol * s1)
        .count();
    if keep >= sys.n_states() {
        return Ok((sys, 0.0));
    }
    let red = balred(&sys, keep).map_err(lti(format!("model {j}: balanced truncation")))?;
    Ok((red.system, red.error_bound))
}

// ---------------------------------------------------------------------------------------------
// Observer-based nullspace filter (vector residual)
// ---------------------------------------------------------------------------------------------

/// Vector-residual filter of one model: inputs `[y (physical, measured); u (physical)]`, outputs the
/// residual `Psi^T e` in the compressed scaled output space (r_c outputs).
struct VectorFilter {
    sys: StateSpace<Discrete>,
    /// States of (A~, C~) removed as unobservable.
    removed: usize,
    /// Continuous equivalents `ln(z) / T` of the exactly unobservable modes with `|z| >= rho` [rad/s].
    exact_zeros: Vec<C64>,
    /// Nearly unobservable modes deflated too: `(z, s = ln(z) / T, eigenvector test)`.
    near_deflated: Vec<(C64, C64, f64)>,
}

/// Eigenvector test below which a mode of (A~, C~) is exactly unobservable (removed) [-].
pub const EXACT_UNOBSERVABLE_TOL: f64 = 1e-9;
/// Eigenvector test below which a mode that must be moved is deflated like an unobservable one, and
/// the exactness of the result is then verified on `||R_ii||` [-]: such modes come from states of the
/// model that are themselves nearly uncontrollable or unobservable (Hankel singular values at
/// rounding level), whose contribution to the residual is negligible — or from genuine invariant zeros
/// that sampling has blurred, which the check then exposes.
pub const DEFLATE_NEAR_TOL: f64 = 1e-6;
/// Eigenvector test below which a mode that must be moved counts as nearly unobservable: the
/// observer would need a gain of order 1 / test, so exact decoupling is refused [-].
pub const NEAR_UNOBSERVABLE_TOL: f64 = 1e-4;

/// Observability of the mode `l` of `a` through `c`: `||C v|| / (||C||_F ||v||)` with `v` the
/// eigenvector from three steps of inverse iteration (shift `l (1 + 1e-10)`). Zero for an exactly
/// unobservable mode. (The eigenvector form, not the PBH singular value, because `A~` is far from
/// normal: the PBH value is tiny for well-observable modes of stiff models.)
fn eigenvector_observability(a: &Mat, c: &Mat, l: C64) -> (f64, DMatrix<C64>) {
    let n = a.nrows();
    let shift = l * C64::new(1.0 + 1e-10, 1e-12);
    let m = DMatrix::<C64>::from_fn(n, n, |i, k| {
        let d = if i == k { shift } else { C64::new(0.0, 0.0) };
        C64::new(a[(i, k)], 0.0) - d
    });
    let lu = m.lu();
    let mut v = DMatrix::<C64>::from_fn(n, 1, |i, _| C64::new(1.0 + (i % 7) as f64 * 0.1, 0.0));
    for _ in 0..3 {
        let Some(x) = lu.solve(&v) else {
            return (0.0, v);
        };
        let nx = x.norm();
        if !(nx.is_finite() && nx > 0.0) {
            return (0.0, v);
        }
        v = x / C64::new(nx, 0.0);
    }
    let cc = c.map(|x| C64::new(x, 0.0));
    ((cc * &v).norm() / c.norm().max(f64::MIN_POSITIVE), v)
}

/// Orthonormal `(Q_u, Q_o)`: `Q_u` spans the given real vectors (Gram-Schmidt, twice), `Q_o` its
/// orthogonal complement (completed from the unit vectors).
fn split_basis(vectors: &[nalgebra::DVector<f64>], n: usize) -> (Mat, Mat) {
    let mut basis: Vec<nalgebra::DVector<f64>> = Vec::new();
    let orth = |x: &mut nalgebra::DVector<f64>, basis: &[nalgebra::DVector<f64>]| {
        for _ in 0..2 {
            for q in basis {
                let c = q.dot(x);
                *x -= q * c;
            }
        }
    };
    for v in vectors {
        let mut x = v.clone();
        orth(&mut x, &basis);
        if x.norm() > 1e-8 * v.norm() {
            let nx = x.norm();
            basis.push(x / nx);
        }
    }
    let k = basis.len();
    for e in 0..n {
        if basis.len() == n {
            break;
        }
        let mut x = nalgebra::DVector::<f64>::zeros(n);
        x[e] = 1.0;
        orth(&mut x, &basis);
        if x.norm() > 1e-8 {
            let nx = x.norm();
            basis.push(x / nx);
        }
    }
    let qu = Mat::from_fn(n, k, |i, j| basis[j][i]);
    let qo = Mat::from_fn(n, n - k, |i, j| basis[k + j][i]);
    (qu, qo)
}

fn pinv_and_left_null(dd: &Mat, rank_tol: f64) -> (Mat, Mat, Vec<f64>) {
    // dd: r x md. SVD via Jacobi: dd = U S V^T with U r x k.
    let (r, md) = dd.shape();
    let (u, s, v) = jacobi_svd(dd);
    let smax = s.first().copied().unwrap_or(0.0);
    let rank = s
        .iter()
        .filter(|&&x| x > rank_tol * smax.max(f64::MIN_POSITIVE))
        .count();
    let mut pinv = Mat::zeros(md, r);
    for k in 0..rank {
        pinv += v.column(k) * u.column(k).transpose() / s[k];
    }
    // Left nullspace: orthonormal complement of the first `rank` columns of U (Gram-Schmidt on the
    // identity, deterministic).
    let mut basis: Vec<nalgebra::DVector<f64>> =
        (0..rank).map(|k| u.column(k).into_owned()).collect();
    let mut null = Vec::new();
    for e in 0..r {
        let mut x = nalgebra::DVector::<f64>::zeros(r);
        x[e] = 1.0;
        for _ in 0..2 {
            for q in basis.iter() {
                let c = q.dot(&x);
                x -= q * c;
            }
        }
        let nx = x.norm();
        if nx > 1e-8 {
            x /= nx;
            basis.push(x.clone());
            null.push(x);
        }
        if null.len() == r - rank {
            break;
        }
    }
    let psi = Mat::from_fn(null.len(), r, |a, b| null[a][b]);
    (pinv, psi, s)
}

fn vector_filter(
    pm: &Prepared,
    u0t_w: &Mat,
    n_commands: usize,
    opts: &MdfOptions,
    j: usize,
) -> Result<VectorFilter, MdfError> {
    let dt = opts.filter_dt_s;
    let (pinv, psi, s) = pinv_and_left_null(&pm.dd, opts.rank_tol);
    let md = pm.dd.ncols();
    let rank = s
        .iter()
        .filter(|&&x| x > opts.rank_tol * s[0].max(f64::MIN_POSITIVE))
        .count();
    if rank < md {
        return Err(MdfError::NoGustFeedthrough {
            model: j,
            reason: format!(
                "the sampled gust feedthrough D_d' has rank {rank} < {md} (singular values {s:?})"
            ),
        });
    }
    if psi.nrows() == 0 {
        return Err(MdfError::NoGustFeedthrough {
            model: j,
            reason: "no output combination is left after eliminating the gust (need more independent outputs than disturbances)"
                .into(),
        });
    }
    let at_full = &pm.a - &pm.bd * &pinv * &pm.c;
    let btu_full = &pm.bu - &pm.bd * &pinv * &pm.du;
    let bty_full = &pm.bd * &pinv;
    let ct_full = &psi * &pm.c;
    let dtu = &psi * &pm.du;
    let rho = (-opts.decay_rate_per_s * dt).exp();
    // Modes the observer must move (|z| >= rho): exactly unobservable ones (invariant zeros of the
    // gust channel that survive sampling, e.g. z = 1 when the aircraft rides a constant gust) do not
    // enter the residual and are removed below; nearly unobservable ones would need a gain of order
    // 1 / (eigenvector test) and make exact decoupling numerically impossible.
    let mut exact_zeros = Vec::new();
    let mut exact_vectors = Vec::new();
    let mut near = Vec::new();
    let mut near_deflated = Vec::new();
    let eig = crate::lti::freq::eigenvalues(&at_full)
        .map_err(lti(format!("model {j}: eigenvalues of A~")))?;
    for l in eig {
        if l.norm() < rho || l.im < 0.0 {
            continue;
        }
        let (e, v) = eigenvector_observability(&at_full, &ct_full, l);
        let s_equiv = C64::new(l.norm().ln() / dt, l.im.atan2(l.re) / dt);
        if e < DEFLATE_NEAR_TOL {
            if e < EXACT_UNOBSERVABLE_TOL {
                exact_zeros.push(s_equiv);
            } else {
                near_deflated.push((l, s_equiv, e));
            }
            exact_vectors.push(v.map(|z| z.re).column(0).into_owned());
            if l.im != 0.0 {
                exact_vectors.push(v.map(|z| z.im).column(0).into_owned());
            }
        } else if e < NEAR_UNOBSERVABLE_TOL {
            near.push((l, s_equiv, e));
        }
    }
    if !near.is_empty() {
        let list: Vec<String> = near
            .iter()
            .map(|(z, s, e)| {
                format!(
                    "z = {:.6}{:+.6}i (s = {:.4}{:+.4}i rad/s, eigenvector test {e:.1e})",
                    z.re, z.im, s.re, s.im
                )
            })
            .collect();
        let kind = if near.iter().any(|(z, _, _)| z.norm() >= 1.0) {
            "unstable invariant zero(s) of the gust channel"
        } else {
            "invariant zero(s) of the gust channel slower than the requested decay rate (lower decay_rate_per_s)"
        };
        return Err(MdfError::UndetectableGustZero {
            model: j,
            reason: format!(
                "{kind}: {} are nearly unobservable modes of (A~, C~) that the observer would have to move \
                 inside |z| < {rho:.6} with a gain of order 1 / (eigenvector test)",
                list.join(", ")
            ),
        });
    }
    // Remove the exactly unobservable modes: with Q_u spanning their (real) eigenvectors and Q_o its
    // orthogonal complement, span(Q_u) is A~-invariant and in ker C~, so z_o = Q_o^T x evolves on its
    // own, `z_o+ = Q_o^T A~ Q_o z_o + Q_o^T (B~ inputs)`, and carries everything the residual sees.
    // (An orthogonal observability staircase cannot do this reliably in discrete time at small T: the
    // observability matrix of A~ ~ I + T A rank-decays like T^k.)
    let n_full = at_full.nrows();
    let (qu, qo) = split_basis(&exact_vectors, n_full);
    if qu.ncols() > 0 {
        let leak = (qo.transpose() * &at_full * &qu).norm();
        let seen = (&ct_full * &qu).norm();
        if leak > 1e-8 * at_full.norm()
            || seen > 2.0 * DEFLATE_NEAR_TOL * ct_full.norm().max(f64::MIN_POSITIVE)
        {
            return Err(MdfError::UndetectableGustZero {
                model: j,
                reason: format!(
                    "the unobservable mode(s) {exact_zeros:?} (rad/s) could not be deflated cleanly \
                     (invariance defect {leak:.1e}, output defect {seen:.1e})"
                ),
            });
        }
    }
    let t_o = qo.transpose();
    let at = &t_o * &at_full * &qo;
    let ct = &ct_full * &qo;
    let btu = &t_o * &btu_full;
    let bty = &t_o * &bty_full;
    let removed = n_full - at.nrows();
    let n = at.nrows();
    let q = Mat::identity(n, n) * opts.observer_state_weight;
    let r = Mat::identity(ct.nrows(), ct.nrows());
    let (k, _) = match dlqr(&(at.transpose() / rho), &ct.transpose(), &q, &r) {
        Ok(v) => v,
        Err(e) => {
            return Err(MdfError::Lti {
                context: format!(
                    "model {j}: observer Riccati equation (the sampled pair (A~, C~) is not detectable within radius {rho:.6})"
                ),
                source: e,
            })
        }
    };
    let l = k.transpose() * rho;
    let af = &at - &l * &ct;
    // Inputs: y physical -> y~ = U0^T W y; u physical.
    let p = u0t_w.ncols();
    let by = (&bty + &l * &psi) * u0t_w;
    let bu = &btu - &l * &dtu;
    let mut b = Mat::zeros(n, p + n_commands);
    b.columns_mut(0, p).copy_from(&by);
    b.columns_mut(p, n_commands).copy_from(&bu);
    let ce = -(psi.transpose() * &ct);
    let dey = psi.transpose() * &psi * u0t_w;
    let deu = -(psi.transpose() * &dtu);
    let mut d = Mat::zeros(ce.nrows(), p + n_commands);
    d.columns_mut(0, p).copy_from(&dey);
    d.columns_mut(p, n_commands).copy_from(&deu);
    let sys = StateSpace::new(af, b, ce, d, Discrete { dt })
        .map_err(lti(format!("model {j}: filter matrices")))?;
    Ok(VectorFilter {
        sys,
        removed,
        exact_zeros,
        near_deflated,
    })
}

// ---------------------------------------------------------------------------------------------
// Internal form and norms
// ---------------------------------------------------------------------------------------------

/// Internal form `R = Q V` (Eq. 17) of a filter `q` (inputs `[y; u]`) on a model weight `v`
/// (inputs normalised `[u; d]`, outputs `[y; u]`).
pub fn internal_form(
    q: &StateSpace<Discrete>,
    v: &StateSpace<Discrete>,
) -> Result<StateSpace<Discrete>, MdfError> {
    let vv = v.clone().named(
        &(0..v.n_inputs())
            .map(|i| format!("w{i}"))
            .collect::<Vec<_>>(),
        q.inputs(),
    );
    let vv = vv.map_err(lti("internal form: model names"))?;
    vv.series(q).map_err(lti("internal form R = Q [G Gd; I 0]"))
}

/// `||R||_inf`: exact (Bruinsma-Steinbuch via the bilinear map) when R is stable, otherwise the
/// grid peak (L-infinity on the unit circle). Returns (value, exact?).
pub fn gain(r: &StateSpace<Discrete>, grid: &[f64], rel_tol: f64) -> (f64, bool) {
    let stable = crate::lti::freq::eigenvalues(r.a())
        .map(|e| e.iter().all(|l| l.norm() < 1.0))
        .unwrap_or(false);
    if stable {
        if let Ok(h) = hinf_norm(r, rel_tol) {
            return (h.value, true);
        }
    }
    (grid_peak(&r.freqresp(grid)), false)
}

/// Frequency responses of `[y; u]`-input filters times model weights on the grid: `resp_q[k] V[k]`.
fn products(q: &[DMatrix<C64>], v: &[DMatrix<C64>]) -> Vec<DMatrix<C64>> {
    q.iter().zip(v).map(|(a, b)| a * b).collect()
}

/// Spectral radius of a matrix.
fn spectral_radius(a: &Mat) -> f64 {
    crate::lti::freq::eigenvalues(a)
        .map(|e| e.iter().map(|l| l.norm()).fold(0.0, f64::max))
        .unwrap_or(f64::INFINITY)
}

// ---------------------------------------------------------------------------------------------
// Residual direction and normalisation
// ---------------------------------------------------------------------------------------------

/// Dominant eigenvector of a symmetric matrix, sign fixed so its largest entry is positive.
fn dominant_direction(s: &Mat) -> Vec<f64> {
    let eig = s.clone().symmetric_eigen();
    let mut k = 0;
    for i in 1..eig.eigenvalues.len() {
        if eig.eigenvalues[i] > eig.eigenvalues[k] {
            k = i;
        }
    }
    let mut h: Vec<f64> = eig.eigenvectors.column(k).iter().copied().collect();
    let imax = (0..h.len())
        .max_by(|&a, &b| h[a].abs().total_cmp(&h[b].abs()))
        .unwrap_or(0);
    if h[imax] < 0.0 {
        h.iter_mut().for_each(|x| *x = -*x);
    }
    h
}

/// Mismatch energy `sum_k Re(E_k E_k^H)` normalised to unit trace.
fn energy(e: &[DMatrix<C64>]) -> Mat {
    let r = e[0].nrows();
    let mut s = Mat::zeros(r, r);
    for ek in e {
        if ek.iter().any(|z| !z.re.is_finite() || !z.im.is_finite()) {
            continue;
        }
        let g = ek * ek.adjoint();
        s += g.map(|z| z.re);
    }
    let tr = s.trace();
    if tr > 0.0 {
        s / tr
    } else {
        s
    }
}

/// Scale factors c (product normalised to 1) minimising `sum_{i<j} (log c_i g_ij - log c_j g_ji)^2`:
/// the Laplacian system `sum_j (a_i - a_j) = sum_j log(g_ji / g_ij)` with `sum a = 0`.
pub fn symmetrising_scales(g: &[Vec<f64>]) -> Vec<f64> {
    let n = g.len();
    let mut lap = Mat::zeros(n + 1, n);
    let mut rhs = nalgebra::DVector::<f64>::zeros(n + 1);
    for i in 0..n {
        for j in 0..n {
            if i == j || !(g[i][j] > 0.0 && g[j][i] > 0.0) {
                continue;
            }
            lap[(i, i)] += 1.0;
            lap[(i, j)] -= 1.0;
            rhs[i] += (g[j][i] / g[i][j]).ln();
        }
    }
    for i in 0..n {
        lap[(n, i)] = 1.0;
    }
    // Least squares via normal equations (tiny system).
    let ata = lap.transpose() * &lap;
    let atb = lap.transpose() * rhs;
    let a = ata
        .lu()
        .solve(&atb)
        .unwrap_or_else(|| nalgebra::DVector::zeros(n));
    a.iter().map(|x| x.exp()).collect()
}

// ---------------------------------------------------------------------------------------------
// Frequency-weighted balanced truncation
// ---------------------------------------------------------------------------------------------

fn psd_factor(w: &Mat) -> Mat {
    let ws = (w + w.transpose()) * 0.5;
    let eig = ws.symmetric_eigen();
    let mut l = eig.eigenvectors;
    for (j, &lam) in eig.eigenvalues.iter().enumerate() {
        l.column_mut(j).scale_mut(lam.max(0.0).sqrt());
    }
    l
}

/// Projections of an input-weighted balanced truncation (Enns 1984) of `q` with input weight `v`:
/// `(Tl, Tr, sigma)` with the weighted Hankel singular values `sigma`, descending. Falls back to
/// the unweighted Gramian when the weight is unstable.
fn weighted_balancing(
    q: &StateSpace<Discrete>,
    v: &StateSpace<Discrete>,
) -> Result<(Mat, Mat, Vec<f64>), MdfError> {
    let (nv, nq) = (v.n_states(), q.n_states());
    let cascade = internal_form(q, v)?;
    let pc = match stein_doubling(cascade.a(), &(cascade.b() * cascade.b().transpose())) {
        Some(p) => p.view((nv, nv), (nq, nq)).into_owned(),
        None => {
            stein_doubling(q.a(), &(q.b() * q.b().transpose())).ok_or_else(|| MdfError::Lti {
                context: "controllability Gramian of the filter".into(),
                source: LtiError::NotConverged {
                    what: "Smith doubling",
                    iterations: 64,
                },
            })?
        }
    };
    let wo = stein_doubling(&q.a().transpose(), &(q.c().transpose() * q.c())).ok_or_else(|| {
        MdfError::Lti {
            context: "observability Gramian of the filter".into(),
            source: LtiError::NotConverged {
                what: "Smith doubling",
                iterations: 64,
            },
        }
    })?;
    let lc = psd_factor(&pc);
    let lo = psd_factor(&wo);
    let (u, s, vv) = jacobi_svd(&(lo.transpose() * &lc));
    let tl = u.transpose() * lo.transpose();
    let tr = &lc * vv;
    Ok((tl, tr, s))
}

/// Solution of the Stein equation `P = A P A^T + Q` by Smith's doubling
/// (`P <- P + A_k P A_k^T`, `A_k <- A_k^2`; R. A. Smith, SIAM J. Appl. Math. 16(1):198-201, 1968),
/// which needs no Schur form (nalgebra's QR iteration does not always converge on the stiff
/// plant-filter cascades here). `None` unless `||A_k||_F` falls below 1e-18 within 64 doublings
/// (i.e. unless A is Schur stable with a radius not too close to one).
fn stein_doubling(a: &Mat, q: &Mat) -> Option<Mat> {
    let mut p = (q + q.transpose()) * 0.5;
    let mut ak = a.clone();
    for _ in 0..64 {
        let apa = &ak * &p * ak.transpose();
        p += &apa;
        ak = &ak * &ak;
        let na = ak.norm();
        if !na.is_finite() || na > 1e150 {
            return None;
        }
        if na < 1e-18 {
            return Some((&p + p.transpose()) * 0.5);
        }
    }
    None
}

/// The truncation of `q` to `r` states from the projections of [`weighted_balancing`].
fn truncate(
    q: &StateSpace<Discrete>,
    tl: &Mat,
    tr: &Mat,
    s: &[f64],
    r: usize,
) -> Result<StateSpace<Discrete>, MdfError> {
    let sc: Vec<f64> = s[..r]
        .iter()
        .map(|x| 1.0 / x.max(f64::MIN_POSITIVE).sqrt())
        .collect();
    let dl = Mat::from_fn(r, r, |a, b| if a == b { sc[a] } else { 0.0 });
    let tl = &dl * tl.rows(0, r);
    let tr = tr.columns(0, r) * &dl;
    q.with_matrices(&tl * q.a() * &tr, &tl * q.b(), q.c() * &tr, q.d().clone())
        .map_err(lti("reduced filter"))?
        .with_state_names(&(1..=r).map(|i| format!("q{i}")).collect::<Vec<_>>())
        .map_err(lti("reduced filter states"))
}

// ---------------------------------------------------------------------------------------------
// Synthesis
// ---------------------------------------------------------------------------------------------

fn check_models(models: &[StateSpace<Continuous>]) -> Result<(), MdfError> {
    if models.len() < 2 {
        return Err(MdfError::TooFewModels(models.len()));
    }
    for j in 1..models.len() {
        for i in 0..j {
            if models[i] == models[j] {
                return Err(MdfError::Indistinguishable {
                    i,
                    j,
                    gap: 0.0,
                    relative: 0.0,
                });
            }
        }
    }
    Ok(())
}

/// Shared preparation of a family: sampled models, scalings, prepared models, output compression.
struct Family {
    sampled: Vec<SampledModel>,
    ys: Vec<f64>,
    us: Vec<f64>,
    prepared: Vec<Prepared>,
    design_orders: Vec<usize>,
    u0t_w: Mat,
    dropped: Vec<Vec<f64>>,
    grid: Vec<f64>,
    weights: Vec<StateSpace<Discrete>>,
    weight_resp: Vec<Vec<DMatrix<C64>>>,
}

fn prepare_family(
    models: &[StateSpace<Continuous>],
    opts: &MdfOptions,
) -> Result<Family, MdfError> {
    opts.validate()?;
    check_models(models)?;
    let dt = opts.filter_dt_s;
    let sampled = models
        .iter()
        .enumerate()
        .map(|(j, m)| SampledModel::new(m, &opts.signals, dt, j))
        .collect::<Result<Vec<_>, _>>()?;
    let grid = frequency_grid(dt, opts.grid_points);
    let (ys, us) = io_scaling(&sampled, &grid)?;
    let p = opts.signals.measured.len();
    let m = opts.signals.commands.len();
    let mut scaled = Vec::new();
    let mut bounds = Vec::new();
    for (j, md) in sampled.iter().enumerate() {
        let (s, b) = prepare(md, &ys, &us, opts.prep_hsv_rel_tol, j)?;
        scaled.push(s);
        bounds.push(b);
    }
    // Output compression: left singular vectors of the stacked [C_j D_j] (scaled).
    let total: usize = scaled.iter().map(|s| s.n_states() + s.n_inputs()).sum();
    let mut stack = Mat::zeros(p, total);
    let mut off = 0;
    for s in &scaled {
        stack.columns_mut(off, s.n_states()).copy_from(s.c());
        off += s.n_states();
        stack.columns_mut(off, s.n_inputs()).copy_from(s.d());
        off += s.n_inputs();
    }
    let (u, sv, _) = jacobi_svd(&stack);
    let smax = sv.first().copied().unwrap_or(0.0);
    let keep: Vec<usize> = (0..sv.len())
        .filter(|&k| sv[k] > opts.rank_tol * smax)
        .collect();
    // Full orthonormal basis of R^p: complete U's kept columns for the dropped combinations.
    let u_keep = Mat::from_fn(p, keep.len(), |a, b| u[(a, keep[b])]);
    let mut dropped = Vec::new();
    {
        let mut basis: Vec<nalgebra::DVector<f64>> = (0..keep.len())
            .map(|k| u_keep.column(k).into_owned())
            .collect();
        for e in 0..p {
            let mut x = nalgebra::DVector::<f64>::zeros(p);
            x[e] = 1.0;
            for _ in 0..2 {
                for q in &basis {
                    let c = q.dot(&x);
                    x -= q * c;
                }
            }
            if x.norm() > 1e-8 {
                x /= x.norm();
                basis.push(x.clone());
                let imax = (0..p)
                    .max_by(|&a, &b| x[a].abs().total_cmp(&x[b].abs()))
                    .unwrap_or(0);
                if x[imax] < 0.0 {
                    x = -x;
                }
                dropped.push(x.iter().copied().collect());
            }
            if basis.len() == p {
                break;
            }
        }
    }
    let w = Mat::from_fn(p, p, |a, b| if a == b { 1.0 / ys[a] } else { 0.0 });
    let u0t = u_keep.transpose();
    let u0t_w = &u0t * &w;
    let mut prepared = Vec::new();
    let mut design_orders = Vec::new();
    for (s, b) in scaled.iter().zip(&bounds) {
        let n = s.n_states();
        design_orders.push(n);
        // Scaled inputs: the prepared model has normalised inputs; undo the input scaling so the filter
        // acts on physical commands and the gust elimination is in physical gust units (exactness is
        // scale-free).
        let mut bu = s.b().columns(0, m).into_owned();
        let mut bd = s.b().columns(m, 1).into_owned();
        let mut du = s.d().columns(0, m).into_owned();
        let mut dd = s.d().columns(m, 1).into_owned();
        for l in 0..m {
            bu.column_mut(l).scale_mut(1.0 / us[l]);
            du.column_mut(l).scale_mut(1.0 / us[l]);
        }
        bd.scale_mut(1.0 / us[m]);
        dd.scale_mut(1.0 / us[m]);
        prepared.push(Prepared {
            a: s.a().clone(),
            bu,
            bd,
            c: &u0t * s.c(),
            du: &u0t * du,
            dd: &u0t * dd,
            error_bound: *b,
        });
    }
    let weights = sampled
        .iter()
        .map(|md| md.weight(&us))
        .collect::<Result<Vec<_>, _>>()?;
    let weight_resp = weights.iter().map(|v| v.freqresp(&grid)).collect();
    Ok(Family {
        sampled,
        ys,
        us,
        prepared,
        design_orders,
        u0t_w,
        dropped,
        grid,
        weights,
        weight_resp,
    })
}

/// Normalised continuous feedthrough below which an output counts as having no gust feedthrough [-].
pub const FEEDTHROUGH_TOL: f64 = 1e-6;

/// Solvability of exact decoupling with the observer-based construction, tested on the continuous
/// model (the physics, free of sampling artefacts): the continuous gust feedthrough of the measured
/// outputs (scaled, compressed, per normalised gust) must have full column rank.
fn check_feedthrough(
    md: &SampledModel,
    u0t_w: &Mat,
    gust_scale: f64,
    model: usize,
) -> Result<(), MdfError> {
    let dd = u0t_w * &md.dd_continuous * gust_scale;
    let (_, s, _) = jacobi_svd(&dd);
    let rank = s.iter().filter(|&&x| x > FEEDTHROUGH_TOL).count();
    let smax = s.first().copied().unwrap_or(0.0);
    if rank < md.dd.ncols() {
        return Err(MdfError::NoGustFeedthrough {
            model,
            reason: format!(
                "no measured output has direct feedthrough from the disturbance (continuous D_d of the measured \
                 outputs, normalised, has rank {rank} < {} at tolerance {FEEDTHROUGH_TOL:.0e}; largest singular value \
                 {smax:.3e}); the sampled feedthrough C Gamma2 alone is O(dt^2) and would make the filter ill-conditioned",
                md.dd.ncols()
            ),
        });
    }
    Ok(())
}

/// Why an exact design failed its exactness check.
fn inexact_reason(vf: &VectorFilter, ratio: f64, tol: f64) -> String {
    if vf.near_deflated.is_empty() {
        return format!(
            "decoupling is not exact: ||R_ii|| / min_j ||R_ij|| = {ratio:.2e} > exactness_tol = {tol:.1e} \
             (lower prep_hsv_rel_tol)"
        );
    }
    let zeros: Vec<String> = vf
        .near_deflated
        .iter()
        .map(|(z, s, e)| {
            format!(
                "z = {:.6}{:+.6}i (s = {:.4}{:+.4}i rad/s, eigenvector test {e:.1e})",
                z.re, z.im, s.re, s.im
            )
        })
        .collect();
    let kind = if vf.near_deflated.iter().any(|(z, _, _)| z.norm() >= 1.0) {
        "unstable invariant zero(s) of the gust channel"
    } else {
        "invariant zero(s) of the gust channel slower than the requested decay rate (lower decay_rate_per_s)"
    };
    format!(
        "{kind}: {} are nearly unobservable modes of (A~, C~); deflating them leaves \
         ||R_ii|| / min_j ||R_ij|| = {ratio:.2e} > exactness_tol = {tol:.1e}, and moving them would need an \
         observer gain of order 1 / (eigenvector test)",
        zeros.join(", ")
    )
}

/// Designs one exact MDF per model (module documentation): filters, reductions, gap matrix.
///
/// `models` are continuous plants with at least the signals of `opts.signals` (extra inputs and
/// outputs are ignored), all with the same signal names. Errors: options, signals, fewer than two
/// models, identical or indistinguishable models, impossible exact decoupling (with the reason and
/// the approximate alternative named), numerical failures.
pub fn synthesize_mdfs(
    models: &[StateSpace<Continuous>],
    opts: &MdfOptions,
) -> Result<MdfSynthesis, MdfError> {
    let fam = prepare_family(models, opts)?;
    let n_models = models.len();
    let m = opts.signals.commands.len();
    // 1. Vector filters.
    let mut vf = Vec::with_capacity(n_models);
    for (j, pm) in fam.prepared.iter().enumerate() {
        check_feedthrough(&fam.sampled[j], &fam.u0t_w, fam.us[m], j)?;
        vf.push(vector_filter(pm, &fam.u0t_w, m, opts, j)?);
    }
    // 2. Vector mismatch on the grid, distinguishability, residual direction.
    let qresp: Vec<Vec<DMatrix<C64>>> = vf.iter().map(|f| f.sys.freqresp(&fam.grid)).collect();
    let mut s_total = Mat::zeros(vf[0].sys.n_outputs(), vf[0].sys.n_outputs());
    for i in 0..n_models {
        let q_gain = grid_peak(&qresp[i]);
        for j in 0..n_models {
            if i == j {
                continue;
            }
            let e = products(&qresp[i], &fam.weight_resp[j]);
            let g = grid_peak(&e);
            let bound = q_gain * grid_peak(&fam.weight_resp[j]);
            if !(g > opts.distinguish_tol * bound) {
                return Err(MdfError::Indistinguishable {
                    i,
                    j,
                    gap: g,
                    relative: g / bound.max(f64::MIN_POSITIVE),
                });
            }
            s_total += energy(&e);
        }
    }
    let h = dominant_direction(&s_total);
    let hrow = Mat::from_row_slice(1, h.len(), &h);
    // 3. Scalar filters and their grid gaps.
    let mut inputs: Vec<String> = opts.signals.measured.clone();
    inputs.extend(opts.signals.commands.iter().cloned());
    let scalar: Vec<StateSpace<Discrete>> = vf
        .iter()
        .enumerate()
        .map(|(j, f)| {
            StateSpace::with_names(
                f.sys.a().clone(),
                f.sys.b().clone(),
                &hrow * f.sys.c(),
                &hrow * f.sys.d(),
                f.sys.time(),
                &inputs,
                &[RESIDUAL_OUTPUT.to_string()],
            )
            .map_err(lti(format!("model {j}: scalar filter")))
        })
        .collect::<Result<_, _>>()?;
    let sresp: Vec<Vec<DMatrix<C64>>> = scalar.iter().map(|q| q.freqresp(&fam.grid)).collect();
    let mut g = vec![vec![0.0; n_models]; n_models];
    for i in 0..n_models {
        for j in 0..n_models {
            if i != j {
                let grid_gap = grid_peak(&products(&sresp[i], &fam.weight_resp[j]));
                let bound = grid_peak(&sresp[i]) * grid_peak(&fam.weight_resp[j]);
                if !(grid_gap > opts.distinguish_tol * bound) {
                    return Err(MdfError::Indistinguishable {
                        i,
                        j,
                        gap: grid_gap,
                        relative: grid_gap / bound.max(f64::MIN_POSITIVE),
                    });
                }
            }
            // Exact norms once; the normalisation below only rescales rows.
            g[i][j] = gain(
                &internal_form(&scalar[i], &fam.weights[j])?,
                &fam.grid,
                opts.hinf_rel_tol,
            )
            .0;
        }
    }
    // 4. Normalisation (Eq. 23) and unit smallest gain.
    // Exactness verified, not assumed (deflated nearly unobservable modes are only harmless when
    // their contribution to the residual is at rounding level).
    for i in 0..n_models {
        let min_off = (0..n_models)
            .filter(|&j| j != i)
            .map(|j| g[i][j])
            .fold(f64::INFINITY, f64::min);
        let ratio = g[i][i] / min_off;
        if !(ratio <= opts.exactness_tol) {
            return Err(MdfError::UndetectableGustZero {
                model: i,
                reason: inexact_reason(&vf[i], ratio, opts.exactness_tol),
            });
        }
    }
    let off: Vec<Vec<f64>> = (0..n_models)
        .map(|i| {
            (0..n_models)
                .map(|j| if i == j { 0.0 } else { g[i][j] })
                .collect()
        })
        .collect();
    let mut c = symmetrising_scales(&off);
    let mut gmin = f64::INFINITY;
    for i in 0..n_models {
        for j in 0..n_models {
            if i != j {
                gmin = gmin.min(c[i] * g[i][j]);
            }
        }
    }
    c.iter_mut().for_each(|x| *x /= gmin);
    // 5. Scaled full filters, exact norms, reductions.
    let mut designs = Vec::with_capacity(n_models);
    for i in 0..n_models {
        let full = scalar[i]
            .with_matrices(
                scalar[i].a().clone(),
                scalar[i].b().clone(),
                scalar[i].c() * c[i],
                scalar[i].d() * c[i],
            )
            .map_err(lti(format!("model {i}: scaled filter")))?;
        let row_full: Vec<f64> = g[i].iter().map(|v| v * c[i]).collect();
        let (reduced, reduction, row_red) = reduce_filter(&full, i, &fam, opts)?;
        let use_reduced = opts.prefer_reduced && reduced.is_some();
        let filter = if use_reduced {
            reduced.clone().expect("checked")
        } else {
            full.clone()
        };
        let r_row = if use_reduced {
            row_red.clone().expect("reduced row")
        } else {
            row_full.clone()
        };
        let r_ij_min = r_row
            .iter()
            .enumerate()
            .filter(|(j, _)| *j != i)
            .map(|(_, v)| *v)
            .fold(f64::INFINITY, f64::min);
        designs.push(MdfDesign {
            max_pole_modulus: spectral_radius(filter.a()),
            filter,
            full,
            reduced,
            model_order: fam.sampled[i].n(),
            design_model_order: fam.design_orders[i],
            prep_error_bound: fam.prepared[i].error_bound,
            reduction,
            decoupling: Decoupling::Exact,
            r_ii_full: row_full[i],
            r_ii_reduced: row_red.as_ref().map(|r| r[i]),
            r_row,
            r_ij_min,
            unobservable_removed: vf[i].removed,
            gust_zeros_removed_rad_s: vf[i].exact_zeros.clone(),
        });
    }
    let gap = designs.iter().map(|d| d.r_row.clone()).collect();
    Ok(MdfSynthesis {
        designs,
        gap,
        output_scale: fam.ys.clone(),
        input_scale: fam.us.clone(),
        dropped_output_combinations: fam.dropped.clone(),
        residual_direction: h,
        normalisation: c,
    })
}

/// Reduction of filter i (module documentation, step 6): `(reduced, status, exact row of the reduced)`.
#[allow(clippy::type_complexity)]
fn reduce_filter(
    full: &StateSpace<Discrete>,
    i: usize,
    fam: &Family,
    opts: &MdfOptions,
) -> Result<(Option<StateSpace<Discrete>>, Reduction, Option<Vec<f64>>), MdfError> {
    let n = full.n_states();
    let (tl, tr, s) = weighted_balancing(full, &fam.weights[i])?;
    let nmax = s
        .iter()
        .filter(|&&x| x > 0.0)
        .count()
        .min(n.saturating_sub(1));
    let mut best = (0usize, f64::INFINITY);
    let mut order_needed = None;
    for r in 1..=nmax {
        let q = truncate(full, &tl, &tr, &s, r)?;
        if spectral_radius(q.a()) >= 1.0 {
            continue;
        }
        let qr = q.freqresp(&fam.grid);
        let row: Vec<f64> = fam
            .weight_resp
            .iter()
            .map(|v| grid_peak(&products(&qr, v)))
            .collect();
        let min_off = row
            .iter()
            .enumerate()
            .filter(|(j, _)| *j != i)
            .map(|(_, v)| *v)
            .fold(f64::INFINITY, f64::min);
        let ratio = row[i] / min_off;
        if r > opts.max_reduced_order {
            if ratio <= opts.reduce_bound {
                order_needed = Some(r);
                break;
            }
            continue;
        }
        if ratio < best.1 {
            best = (r, ratio);
        }
        if ratio <= opts.reduce_bound {
            // Confirm with exact norms.
            let mut exact = vec![0.0; fam.weights.len()];
            for (j, v) in fam.weights.iter().enumerate() {
                exact[j] = gain(&internal_form(&q, v)?, &fam.grid, opts.hinf_rel_tol).0;
            }
            let min_ex = exact
                .iter()
                .enumerate()
                .filter(|(j, _)| *j != i)
                .map(|(_, v)| *v)
                .fold(f64::INFINITY, f64::min);
            if exact[i] <= opts.reduce_bound * min_ex {
                return Ok((Some(q), Reduction::Met { order: r }, Some(exact)));
            }
        }
    }
    Ok((
        None,
        Reduction::NotMet {
            best_order: best.0,
            best_ratio: best.1,
            order_needed,
        },
        None,
    ))
}

/// Synthesises one MDF per design case of `bundle` (from the case plants, in case order) and puts
/// [`MdfDesign::filter`] of each into `cases[i].mdf` as a discrete system. Returns the synthesis
/// for reporting (orders, gap matrix). The bundle is not validated here.
pub fn attach_mdfs(
    bundle: &mut crate::bundle::Bundle,
    opts: &MdfOptions,
) -> Result<MdfSynthesis, MdfError> {
    let models: Vec<StateSpace<Continuous>> =
        bundle.cases.iter().map(|c| c.plant.clone()).collect();
    let syn = synthesize_mdfs(&models, opts)?;
    for (case, d) in bundle.cases.iter_mut().zip(&syn.designs) {
        case.mdf = Some(crate::bundle::System::Discrete(d.filter.clone()));
    }
    Ok(syn)
}

// ---------------------------------------------------------------------------------------------
// Approximate alternative (no exact gust decoupling)
// ---------------------------------------------------------------------------------------------

/// Options of [`synthesize_mdfs_approximate`].
#[derive(Clone, Debug, PartialEq)]
pub struct ApproxOptions {
    /// Order of every filter (fixed-order problem) [-] (default 20).
    pub order: usize,
    /// Gust intensities tried in the Kalman-type observer, per unit normalised gust, relative to the
    /// unit measurement weight [-] (default 1e-2, 1, 1e2, 1e4); the one with the best gap ratio is kept.
    pub gust_weights: Vec<f64>,
}

impl Default for ApproxOptions {
    fn default() -> Self {
        ApproxOptions {
            order: 20,
            gust_weights: vec![1e-2, 1.0, 1e2, 1e4],
        }
    }
}

/// Observer residual with a Kalman-type gain that treats the gust as correlated process and
/// measurement noise of intensity `wd` (per normalised gust): `e = y~ - C x^ - D_u u`,
/// `x^+ = A x^ + B_u u + L e`, `L = L' + S V^-1` from the DARE of `A' = A - S V^-1 C`,
/// `W' = q I + wd B_d B_d^T - S V^-1 S^T`, `V = I + wd D_d D_d^T`, `S = wd B_d D_d^T`
/// (poles inside radius rho as in the exact design). Commands are decoupled exactly, the gust is not.
fn kalman_residual_filter(
    pm: &Prepared,
    gust_scale: f64,
    u0t_w: &Mat,
    n_commands: usize,
    opts: &MdfOptions,
    wd: f64,
    j: usize,
) -> Result<StateSpace<Discrete>, MdfError> {
    let dt = opts.filter_dt_s;
    let n = pm.a.nrows();
    let r = pm.c.nrows();
    let bd = &pm.bd * gust_scale;
    let dd = &pm.dd * gust_scale;
    let v = Mat::identity(r, r) + &dd * dd.transpose() * wd;
    let vinv = v.clone().try_inverse().ok_or(MdfError::Lti {
        context: format!("model {j}: V"),
        source: LtiError::Singular("V"),
    })?;
    let sm = &bd * dd.transpose() * wd;
    let ap = &pm.a - &sm * &vinv * &pm.c;
    let mut wp = Mat::identity(n, n) * opts.observer_state_weight + &bd * bd.transpose() * wd
        - &sm * &vinv * sm.transpose();
    wp = (&wp + wp.transpose()) * 0.5;
    let rho = (-opts.decay_rate_per_s * dt).exp();
    let (k, _) = dlqr(&(ap.transpose() / rho), &pm.c.transpose(), &wp, &v).map_err(lti(
        format!("model {j}: Kalman-type observer Riccati equation"),
    ))?;
    let l = k.transpose() * rho + &sm * &vinv;
    let af = &pm.a - &l * &pm.c;
    let p = u0t_w.ncols();
    let mut b = Mat::zeros(n, p + n_commands);
    b.columns_mut(0, p).copy_from(&(&l * u0t_w));
    b.columns_mut(p, n_commands)
        .copy_from(&(&pm.bu - &l * &pm.du));
    let mut d = Mat::zeros(r, p + n_commands);
    d.columns_mut(0, p).copy_from(u0t_w);
    d.columns_mut(p, n_commands).copy_from(&(-&pm.du));
    StateSpace::new(af, b, -pm.c.clone(), d, Discrete { dt })
        .map_err(lti(format!("model {j}: approximate filter")))
}

/// Direction h maximising `h^T S_gap h / h^T S_own h` (generalised Rayleigh quotient, regularised).
fn best_ratio_direction(s_gap: &Mat, s_own: &Mat) -> Vec<f64> {
    let r = s_gap.nrows();
    let reg =
        s_own + Mat::identity(r, r) * (1e-9 * s_own.trace().max(f64::MIN_POSITIVE) / r as f64);
    let Some(ch) = reg.clone().cholesky() else {
        return dominant_direction(s_gap);
    };
    let li = ch.l().try_inverse().unwrap_or_else(|| Mat::identity(r, r));
    let m = &li * s_gap * li.transpose();
    let y = dominant_direction(&((&m + m.transpose()) * 0.5));
    let h = li.transpose() * nalgebra::DVector::from_vec(y);
    let h = &h / h.norm();
    let mut hv: Vec<f64> = h.iter().copied().collect();
    let imax = (0..r)
        .max_by(|&a, &b| hv[a].abs().total_cmp(&hv[b].abs()))
        .unwrap_or(0);
    if hv[imax] < 0.0 {
        hv.iter_mut().for_each(|x| *x = -*x);
    }
    hv
}

/// The approximate model-detection alternative (Varga's AMD problem, *Solving Fault Diagnosis
/// Problems*, §5.2) for families where exact gust decoupling is impossible: per model a fixed-order
/// filter that decouples the commands exactly and keeps `min_j ||R_ij|| / ||R_ii||` large.
///
/// Heuristic maximisation over a family of candidates, not a global optimum: for each gust weight of
/// `approx.gust_weights` a Kalman-type observer residual (gust as correlated noise), the residual
/// direction h_i maximising the ratio of mismatch energy to own-gust energy (generalised Rayleigh
/// quotient on the frequency grid); the candidate with the best grid ratio is reduced to
/// `approx.order` states by input-weighted balanced truncation (the next stable order if that one
/// is unstable) and normalised as the exact filters. [`MdfDesign::decoupling`] reports the achieved
/// ratio (exact norms), [`MdfDesign::reduction`] the order.
pub fn synthesize_mdfs_approximate(
    models: &[StateSpace<Continuous>],
    opts: &MdfOptions,
    approx: &ApproxOptions,
) -> Result<MdfSynthesis, MdfError> {
    if approx.order == 0 {
        return Err(MdfError::BadOption {
            field: "order",
            reason: "must be at least 1".into(),
        });
    }
    if approx.gust_weights.is_empty()
        || approx
            .gust_weights
            .iter()
            .any(|w| !(w.is_finite() && *w >= 0.0))
    {
        return Err(MdfError::BadOption {
            field: "gust_weights",
            reason: format!("need finite weights >= 0, got {:?}", approx.gust_weights),
        });
    }
    let fam = prepare_family(models, opts)?;
    let n_models = models.len();
    let m = opts.signals.commands.len();
    let mut inputs: Vec<String> = opts.signals.measured.clone();
    inputs.extend(opts.signals.commands.iter().cloned());
    let mut fixed = Vec::with_capacity(n_models);
    let mut fulls = Vec::with_capacity(n_models);
    let mut orders = Vec::with_capacity(n_models);
    for i in 0..n_models {
        let mut best: Option<(f64, StateSpace<Discrete>)> = None;
        for &wd in &approx.gust_weights {
            let f =
                kalman_residual_filter(&fam.prepared[i], fam.us[m], &fam.u0t_w, m, opts, wd, i)?;
            let fr = f.freqresp(&fam.grid);
            let own = products(&fr, &fam.weight_resp[i]);
            let own_d: Vec<DMatrix<C64>> =
                own.iter().map(|e| e.columns(m, 1).into_owned()).collect();
            let mut s_gap = Mat::zeros(f.n_outputs(), f.n_outputs());
            let others: Vec<Vec<DMatrix<C64>>> = (0..n_models)
                .filter(|&j| j != i)
                .map(|j| products(&fr, &fam.weight_resp[j]))
                .collect();
            for e in &others {
                s_gap += energy(e);
            }
            let h = best_ratio_direction(&s_gap, &energy(&own_d));
            let hrow = Mat::from_row_slice(1, h.len(), &h);
            let hc = DMatrix::<C64>::from_fn(1, h.len(), |_, k| C64::new(h[k], 0.0));
            let num = others
                .iter()
                .map(|e| grid_peak(&e.iter().map(|x| &hc * x).collect::<Vec<_>>()))
                .fold(f64::INFINITY, f64::min);
            let den = grid_peak(&own.iter().map(|x| &hc * x).collect::<Vec<_>>());
            let ratio = num / den.max(f64::MIN_POSITIVE);
            let q = StateSpace::with_names(
                f.a().clone(),
                f.b().clone(),
                &hrow * f.c(),
                &hrow * f.d(),
                f.time(),
                &inputs,
                &[RESIDUAL_OUTPUT.to_string()],
            )
            .map_err(lti(format!("model {i}: approximate scalar filter")))?;
            if best.as_ref().is_none_or(|(r0, _)| ratio > *r0) {
                best = Some((ratio, q));
            }
        }
        let (_, q) = best.expect("at least one gust weight");
        let n = q.n_states();
        let mut reduced = q.clone();
        let mut order = n;
        if approx.order < n {
            let (tl, tr, s) = weighted_balancing(&q, &fam.weights[i])?;
            let nmax = s.iter().filter(|&&x| x > 0.0).count().min(n);
            for r in approx.order..=nmax {
                let c = truncate(&q, &tl, &tr, &s, r)?;
                if spectral_radius(c.a()) < 1.0 {
                    reduced = c;
                    order = r;
                    break;
                }
            }
        }
        fulls.push(q);
        fixed.push(reduced);
        orders.push(order);
    }
    let mut g = vec![vec![0.0; n_models]; n_models];
    for i in 0..n_models {
        for j in 0..n_models {
            g[i][j] = gain(
                &internal_form(&fixed[i], &fam.weights[j])?,
                &fam.grid,
                opts.hinf_rel_tol,
            )
            .0;
        }
        let min_off = (0..n_models)
            .filter(|&j| j != i)
            .map(|j| g[i][j])
            .fold(f64::INFINITY, f64::min);
        let bound = grid_peak(&fixed[i].freqresp(&fam.grid)) * grid_peak(&fam.weight_resp[i]);
        if !(min_off > opts.distinguish_tol * bound) {
            let j = (0..n_models)
                .filter(|&j| j != i)
                .min_by(|&a, &b| g[i][a].total_cmp(&g[i][b]))
                .unwrap_or(0);
            return Err(MdfError::Indistinguishable {
                i,
                j,
                gap: min_off,
                relative: min_off / bound.max(f64::MIN_POSITIVE),
            });
        }
    }
    let off: Vec<Vec<f64>> = (0..n_models)
        .map(|i| {
            (0..n_models)
                .map(|j| if i == j { 0.0 } else { g[i][j] })
                .collect()
        })
        .collect();
    let mut c = symmetrising_scales(&off);
    let gmin = (0..n_models)
        .flat_map(|i| (0..n_models).filter(move |&j| j != i).map(move |j| (i, j)))
        .map(|(i, j)| c[i] * g[i][j])
        .fold(f64::INFINITY, f64::min);
    c.iter_mut().for_each(|x| *x /= gmin);
    let scale = |q: &StateSpace<Discrete>, k: f64| {
        q.with_matrices(q.a().clone(), q.b().clone(), q.c() * k, q.d() * k)
            .map_err(lti("scaled filter"))
    };
    let mut designs = Vec::with_capacity(n_models);
    for i in 0..n_models {
        let filter = scale(&fixed[i], c[i])?;
        let full = scale(&fulls[i], c[i])?;
        let r_row: Vec<f64> = g[i].iter().map(|v| v * c[i]).collect();
        let r_ij_min = (0..n_models)
            .filter(|&j| j != i)
            .map(|j| r_row[j])
            .fold(f64::INFINITY, f64::min);
        let r_ii_full = gain(
            &internal_form(&full, &fam.weights[i])?,
            &fam.grid,
            opts.hinf_rel_tol,
        )
        .0;
        designs.push(MdfDesign {
            max_pole_modulus: spectral_radius(filter.a()),
            reduced: (orders[i] < full.n_states()).then(|| filter.clone()),
            filter,
            full,
            model_order: fam.sampled[i].n(),
            design_model_order: fam.design_orders[i],
            prep_error_bound: fam.prepared[i].error_bound,
            reduction: Reduction::FixedOrder { order: orders[i] },
            decoupling: Decoupling::Approximate {
                ratio: r_ij_min / r_row[i].max(f64::MIN_POSITIVE),
            },
            r_ii_full,
            r_ii_reduced: Some(r_row[i]),
            r_row,
            r_ij_min,
            unobservable_removed: 0,
            gust_zeros_removed_rad_s: Vec::new(),
        });
    }
    let gap = designs.iter().map(|d| d.r_row.clone()).collect();
    Ok(MdfSynthesis {
        designs,
        gap,
        output_scale: fam.ys.clone(),
        input_scale: fam.us.clone(),
        dropped_output_combinations: fam.dropped.clone(),
        residual_direction: Vec::new(),
        normalisation: c,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::dmatrix;

    use crate::rng::SplitMix;

    fn signals() -> MdfSignals {
        MdfSignals {
            measured: ["pos", "vel", "acc_l", "acc_r", "vane"]
                .iter()
                .map(|s| s.to_string())
                .collect(),
            commands: vec!["u_a".into(), "u_b".into()],
            disturbance: "w".into(),
        }
    }

    /// A 2-mode flexible system with a gust lag state: modal frequencies `f * (6, 25)` rad/s,
    /// damping 5 % and 3 %; the gust drives both modes through a first-order lag (10 1/s) and feeds
    /// the `vane` output directly with gain `vane_ft` (per m/s); `acc_l` and `acc_r` are the same
    /// acceleration (the symmetric-model rank deficiency). `zero` passes the gust through the
    /// non-minimum-phase prefilter `(s - 1)/(s + 2)` (state `x5' = -2 x5 + w`, `w_eff = w - 3 x5`) before
    /// it reaches anything, so every output's gust transfer has the factor (s - 1): an unstable
    /// invariant zero of the gust channel at s = +1 exactly.
    fn flexible(f: f64, vane_ft: f64, zero: bool) -> StateSpace<Continuous> {
        let (w1, w2) = (6.0 * f, 25.0 * f);
        let (z1, z2) = (0.05, 0.03);
        let n = if zero { 6 } else { 5 };
        let mut a = Mat::zeros(n, n);
        a[(0, 1)] = 1.0;
        a[(1, 0)] = -w1 * w1;
        a[(1, 1)] = -2.0 * z1 * w1;
        a[(2, 3)] = 1.0;
        a[(3, 2)] = -w2 * w2;
        a[(3, 3)] = -2.0 * z2 * w2;
        a[(4, 4)] = -10.0;
        a[(1, 4)] = 3.0;
        a[(3, 4)] = -1.5;
        let mut b = Mat::zeros(n, 3);
        b[(1, 0)] = 1.0;
        b[(3, 0)] = 0.4;
        b[(1, 1)] = -0.3;
        b[(3, 1)] = 1.2;
        b[(4, 2)] = 10.0;
        let mut c = Mat::zeros(5, n);
        let mut d = Mat::zeros(5, 3);
        c[(0, 0)] = 1.0;
        c[(0, 2)] = 1.0;
        c[(1, 1)] = 1.0;
        c[(1, 3)] = -0.5;
        for r in [2, 3] {
            for k in 0..n {
                c[(r, k)] = a[(1, k)] + 0.2 * a[(3, k)];
            }
            for k in 0..3 {
                d[(r, k)] = b[(1, k)] + 0.2 * b[(3, k)];
            }
        }
        c[(4, 1)] = 0.3;
        c[(4, 2)] = 0.1;
        d[(4, 2)] = vane_ft;
        if zero {
            a[(5, 5)] = -2.0;
            b[(5, 2)] = 1.0;
            a[(4, 5)] = -3.0 * b[(4, 2)];
            c[(4, 5)] = -3.0 * vane_ft;
        }
        StateSpace::with_names(
            a,
            b,
            c,
            d,
            Continuous,
            &["u_a", "u_b", "w"],
            &["pos", "vel", "acc_l", "acc_r", "vane"],
        )
        .unwrap()
    }

    fn opts() -> MdfOptions {
        MdfOptions {
            signals: signals(),
            grid_points: 200,
            ..MdfOptions::default()
        }
    }

    /// Steps the engine's raw recursion (ZOH commands, FOH gust on the physical state) of a model and
    /// a filter with the engine's ordering (filter output from [y_k; u_k], then update), returning
    /// the residual history.
    fn simulate(
        plant: &StateSpace<Continuous>,
        q: &StateSpace<Discrete>,
        dt: f64,
        steps: usize,
        seed: u64,
    ) -> Vec<f64> {
        let bu = plant.b().columns(0, 2).into_owned();
        let bw = plant.b().columns(2, 1).into_owned();
        let (phi, gu) = zoh_matrices(plant.a(), &bu, dt);
        let (_, g1, g2) = foh_matrices(plant.a(), &bw, dt);
        let mut rng = SplitMix(seed);
        // w[0] = 0: the filter starts at zero, so its state matches xi[0] = x[0] - Gamma2 w[0] = 0.
        let w: Vec<f64> = (0..=steps)
            .map(|k| {
                if k == 0 {
                    0.0
                } else {
                    (k as f64 * dt * 3.0).sin() + 0.3 * rng.uniform()
                }
            })
            .collect();
        let mut x = nalgebra::DVector::<f64>::zeros(plant.n_states());
        let mut z = nalgebra::DVector::<f64>::zeros(q.n_states());
        let mut out = Vec::with_capacity(steps);
        for k in 0..steps {
            let u = nalgebra::DVector::from_vec(vec![rng.uniform(), 0.5 * rng.uniform()]);
            let mut full_u = nalgebra::DVector::<f64>::zeros(3);
            full_u[0] = u[0];
            full_u[1] = u[1];
            full_u[2] = w[k];
            let y = plant.c() * &x + plant.d() * &full_u;
            let mut inp = nalgebra::DVector::<f64>::zeros(7);
            inp.rows_mut(0, 5).copy_from(&y);
            inp.rows_mut(5, 2).copy_from(&u);
            out.push((q.c() * &z + q.d() * &inp)[0]);
            z = q.a() * &z + q.b() * &inp;
            x = &phi * &x + &gu * &u + (&g1 - &g2) * w[k] + &g2 * w[k + 1];
        }
        out
    }

    #[test]
    fn exact_decoupling_on_a_synthetic_family() {
        let models: Vec<_> = [1.0, 0.95, 0.9]
            .iter()
            .map(|&f| flexible(f, 0.05, false))
            .collect();
        let o = opts();
        let syn = synthesize_mdfs(&models, &o).unwrap();
        // The duplicated acceleration is found and dropped: (acc_l - acc_r)/sqrt 2 in scaled units.
        assert_eq!(syn.dropped_output_combinations.len(), 1);
        let dc = &syn.dropped_output_combinations[0];
        assert!(
            (dc[2].abs() - std::f64::consts::FRAC_1_SQRT_2).abs() < 1e-9
                && (dc[2] + dc[3]).abs() < 1e-9,
            "{dc:?}"
        );
        assert!(dc[0].abs() + dc[1].abs() + dc[4].abs() < 1e-9, "{dc:?}");
        for (i, d) in syn.designs.iter().enumerate() {
            // Eq. 18 (i): R_ii = 0 for commands and gust; known answer 0, tolerance relative to the gap.
            assert!(
                d.r_ii_full < 1e-8 * d.r_ij_min,
                "filter {i}: R_ii = {} vs min R_ij = {}",
                d.r_ii_full,
                d.r_ij_min
            );
            // Eq. 18 (ii) and the unit-minimum normalisation: every off-diagonal gain >= 1.
            assert!(d.r_ij_min >= 1.0 - 1e-6, "filter {i}: {}", d.r_ij_min);
            assert!(d.max_pole_modulus <= (-o.decay_rate_per_s * o.filter_dt_s).exp() + 1e-9);
            assert_eq!(
                d.full.inputs(),
                &["pos", "vel", "acc_l", "acc_r", "vane", "u_a", "u_b"]
            );
            assert_eq!(d.full.outputs(), &[RESIDUAL_OUTPUT]);
        }
        // Distance grows with the model difference (f = 1 vs 0.9 is farther than 1 vs 0.95).
        assert!(syn.gap[0][2] > syn.gap[0][1] && syn.gap[2][0] > syn.gap[2][1]);
        // Eq. 23 after normalisation: symmetric within a few percent.
        for i in 0..3 {
            for j in 0..i {
                let asym = (syn.gap[i][j] - syn.gap[j][i]).abs() / syn.gap[i][j].max(syn.gap[j][i]);
                assert!(
                    asym < 0.05,
                    "gap[{i}][{j}] = {} vs gap[{j}][{i}] = {}",
                    syn.gap[i][j],
                    syn.gap[j][i]
                );
            }
        }
        // Time domain, engine recursion: own model gives rounding-level residual, others do not.
        let own = simulate(&models[1], &syn.designs[1].full, o.filter_dt_s, 3000, 7);
        let other = simulate(&models[0], &syn.designs[1].full, o.filter_dt_s, 3000, 7);
        let rms = |v: &[f64]| (v.iter().map(|x| x * x).sum::<f64>() / v.len() as f64).sqrt();
        assert!(
            rms(&own) < 1e-10 * rms(&other),
            "own {} other {}",
            rms(&own),
            rms(&other)
        );
    }

    #[test]
    fn identical_models_are_refused() {
        let m = flexible(1.0, 0.05, false);
        let e = synthesize_mdfs(&[m.clone(), flexible(0.9, 0.05, false), m], &opts()).unwrap_err();
        assert!(
            matches!(e, MdfError::Indistinguishable { i: 0, j: 2, .. }),
            "{e}"
        );
        assert!(e.to_string().contains("cannot be distinguished"));
        // Numerically identical (differing by rounding only) is caught by the gap test.
        let m2 = flexible(1.0 + 1e-15, 0.05, false);
        let e = synthesize_mdfs(&[flexible(1.0, 0.05, false), m2], &opts()).unwrap_err();
        assert!(matches!(e, MdfError::Indistinguishable { .. }), "{e}");
        assert!(matches!(
            synthesize_mdfs(&[flexible(1.0, 0.05, false)], &opts()),
            Err(MdfError::TooFewModels(1))
        ));
    }

    #[test]
    fn impossible_exact_decoupling_says_why() {
        let no_ft: Vec<_> = [1.0, 0.9]
            .iter()
            .map(|&f| flexible(f, 0.0, false))
            .collect();
        let e = synthesize_mdfs(&no_ft, &opts()).unwrap_err();
        assert!(
            matches!(e, MdfError::NoGustFeedthrough { model: 0, .. }),
            "{e}"
        );
        assert!(e.to_string().contains("synthesize_mdfs_approximate"));
        // Unstable invariant zero of the gust channel at s = +1 -> z = e^{dt} outside the circle.
        let zero: Vec<_> = [1.0, 0.9]
            .iter()
            .map(|&f| flexible(f, 0.05, true))
            .collect();
        let e = synthesize_mdfs(&zero, &opts()).unwrap_err();
        match &e {
            MdfError::UndetectableGustZero { reason, .. } => {
                assert!(reason.contains("unstable invariant zero"), "{reason}");
                // The zero of the prefilter (s - 1)/(s + 2): s = +1 (by construction); sampled, it is
                // z = e^{0.002} = 1.002002, no longer exactly unobservable (sampling does not
                // preserve the common factor), so the observer cannot remove it.
                assert!(
                    reason.contains("z = 1.002002") && reason.contains("s = 1.0000+0.0000i"),
                    "{reason}"
                );
            }
            other => panic!("expected UndetectableGustZero, got {other}"),
        }
    }

    #[test]
    fn symmetrising_scales_known_answers() {
        // N = 2: c1 / c2 = sqrt(g21 / g12) makes c1 g12 = c2 g21 (closed form), product 1.
        let c = symmetrising_scales(&[vec![0.0, 4.0], vec![1.0, 0.0]]);
        assert!(
            (c[0] * 4.0 - c[1] * 1.0).abs() < 1e-12 && (c[0] * c[1] - 1.0).abs() < 1e-12,
            "{c:?}"
        );
        // Consistent g_ij = a_i b_j d_ij with symmetric d: exact symmetrisation with c_i ~ b_i / a_i.
        let (a, b) = ([1.0, 2.0, 0.5], [3.0, 1.0, 2.0]);
        let dm = dmatrix![0.0, 1.0, 2.0; 1.0, 0.0, 1.5; 2.0, 1.5, 0.0];
        let g: Vec<Vec<f64>> = (0..3)
            .map(|i| (0..3).map(|j| a[i] * b[j] * dm[(i, j)]).collect())
            .collect();
        let c = symmetrising_scales(&g);
        for i in 0..3 {
            for j in 0..3 {
                if i != j {
                    assert!(
                        (c[i] * g[i][j] - c[j] * g[j][i]).abs() < 1e-12 * g[i][j],
                        "{i}{j}"
                    );
                }
            }
        }
    }

    #[test]
    fn sampled_model_is_the_causal_foh_form() {
        // The standard form (B_d, D_d') equals lti's causal c2d_mixed(ZOH, ZOH, FOH) (independent
        // construction of the same recursion, lti::discretize module documentation).
        let p = flexible(1.0, 0.05, false);
        let s = SampledModel::new(&p, &signals(), 0.002, 0).unwrap();
        use crate::lti::discretize::Hold;
        let c2d = p
            .c2d_mixed(0.002, &[Hold::Zoh, Hold::Zoh, Hold::Foh])
            .unwrap();
        assert!((c2d.b().columns(2, 1) - &s.bd).norm() < 1e-14 * s.bd.norm());
        assert!((c2d.d().columns(2, 1) - &s.dd).norm() < 1e-14 * s.dd.norm());
        assert!((c2d.a() - &s.a).norm() < 1e-14 * s.a.norm());
    }
    #[test]
    fn approximate_alternative_without_gust_feedthrough() {
        let models: Vec<_> = [1.0, 0.95, 0.9]
            .iter()
            .map(|&f| flexible(f, 0.0, false))
            .collect();
        let approx = ApproxOptions {
            order: 4,
            ..ApproxOptions::default()
        };
        let syn = synthesize_mdfs_approximate(&models, &opts(), &approx).unwrap();
        let o = opts();
        let sampled: Vec<SampledModel> = models
            .iter()
            .enumerate()
            .map(|(j, m)| SampledModel::new(m, &o.signals, o.filter_dt_s, j).unwrap())
            .collect();
        for (i, d) in syn.designs.iter().enumerate() {
            assert_eq!(d.filter.n_states(), 4, "fixed order");
            assert!(matches!(d.reduction, Reduction::FixedOrder { order: 4 }));
            let Decoupling::Approximate { ratio } = d.decoupling else {
                panic!("approximate expected")
            };
            // The gap ratio is what the design maximises; it must exceed 1 (each filter sees the other
            // models more than the gust on its own model).
            assert!(ratio > 1.0, "filter {i}: ratio {ratio}");
            // The commands stay exactly decoupled at full order (observer residual): R_ii,u = 0.
            let v = sampled[i].weight(&syn.input_scale).unwrap();
            // Commands only: the first two columns of the weight.
            let vu = StateSpace::new(
                v.a().clone(),
                v.b().columns(0, 2).into_owned(),
                v.c().clone(),
                v.d().columns(0, 2).into_owned(),
                v.time(),
            )
            .unwrap();
            let (ru, _) = gain(
                &internal_form(&d.full, &vu).unwrap(),
                &frequency_grid(o.filter_dt_s, 200),
                1e-6,
            );
            assert!(ru < 1e-8 * d.r_ij_min, "filter {i}: command channel {ru}");
        }
    }
}
