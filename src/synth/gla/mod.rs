//! GLA controller synthesis (paper §IV.A, Fig. 11): one fixed-order H-infinity controller per mass
//! case, and one robust controller over all cases, by the structured synthesis of
//! [`super::hinfstruct`].
//!
//! **Design model.** The plant of each case is IO-normalised (each output by its open-loop gust
//! frequency-response peak, each command so that a unit command produces the WRBM peak of a unit
//! gust; scales of the middle design case, shared by all cases so that designs warm-start one
//! another) and reduced by balanced truncation. The analysis ([`analyse`]) is on the full-order,
//! denormalised plant.
//!
//! **Objectives** (weights in `models/gla.toml`, each normalised so that 1 means "target met"):
//! 1. `||W1 G_CL||inf`, `d_gust -> WRBM`, `W1 = 1 / target` (constant);
//! 2. `||W2 (G_CL - G_OL)||inf` on WRBM *and* the rigid-body outputs theta, q, alpha, `W2` a
//!    second-order Butterworth low-pass divided by the allowed fraction of each open-loop peak. `G_CL - G_OL`
//!    is the LFT `P12 K (I - P22 K)^-1 P21`: its generalised plant carries the loop plant and an
//!    open-loop copy driven by the gust alone, `z = C (x_loop - x_copy)`;
//! 3. `||W3 K||inf`, `W3` a first-order lead rising 20 dB/decade from its corner (roll-off);
//! 4. closed-loop damping: `max ((1 - zeta) / (1 - zeta_min))^p` over the oscillatory poles of the
//!    design loop between the phugoid band and 20 rad/s. This is not in the paper: on WRBM alone
//!    objective 2 leaves the short period free (it sits above W2's band), and independent designs
//!    moved it to damping ratios of 0.01–0.2 (issue 10).
//!
//! 5. the relative load objective `||W_R G_CL||inf <= ratio` on `d_gust -> WRBM`, `W_R` per case
//!    the inverse spectral factor of `|G_OL|^2 + floor^2` ([`relative_weight`]): the closed loop
//!    never above `ratio` times the open loop at any frequency, softened only where the open loop
//!    is small (below the phugoid, above the flexible modes). Objective 2 bounds the change
//!    against the WRBM *peak*, which where the open loop is 5 % of its peak (1 rad/s) allowed a
//!    doubling: the first designs raised 1-cosine loads of long gusts (H = 20 m by 9 %, 50 m by
//!    60 %) while cutting the envelope by a third. With this objective no gust of 4..50 m gets a
//!    higher peak (tests/gla.rs), for a few points of envelope reduction.
//!
//! The objectives are combined as `max_l f_l` (HIFOO / hinfstruct "hard" goals with the targets
//! folded into the weights): a design meets every target exactly when the optimum is at most 1,
//! and the optimiser spends effort on whichever objective is worst, which is what an engineer
//! trading the three would do by hand. Soft goals (a weighted sum) would let one objective be
//! traded below its target for another, which the acceptance criteria do not allow.
//!
//! **Files**, each importing only this one and those above it: `spec` (the TOML specification and
//! its checks), `relative` (the weight of objective 5), `scales` (the normalisation scales and the
//! selection of output rows), `design_model` (the reduced, normalised design model with the
//! channels of objectives 1, 2 and 5), `objectives` (objectives 3 and 4, the full-order lower
//! bounds), `design` (one design, the per-case and robust driver [`synthesize_gla`]), `analysis`
//! (full-order analysis of a physical controller and the per-H 1-cosine check). This file holds
//! the error.

mod analysis;
mod design;
mod design_model;
mod objectives;
mod relative;
mod scales;
mod spec;

pub use analysis::{
    analyse, check_hgust_m, check_peaks, closed_loop_full, gust_check, gust_check_against,
    GlaAnalysis, GustCheck, CHECK_DT_S, RATIO_BAND_RAD_S,
};
pub use design::{denormalise, design, static_law_start, synthesize_gla, GlaDesign, GlaSynthesis};
pub use design_model::{design_model, DesignModel};
pub use objectives::{
    damping_constraint, lower_bound, lower_bounds, rolloff_channel, LowerBound, BOUND_EPSILON,
};
pub use relative::relative_weight;
pub use scales::{scales, Scales};
pub use spec::{
    DampingSpec, GlaSpec, Objective1Spec, Objective2Spec, Objective3Spec, OptimiserSpec,
    RelativeSpec, StructureSpec, REFERENCE_GLA_TOML,
};

use crate::lti::LtiError;

/// Errors of the GLA synthesis; messages name the case and what failed.
#[derive(Debug, thiserror::Error)]
pub enum GlaError {
    /// The specification is malformed.
    #[error("GLA specification: {0}")]
    Spec(String),
    /// A case could not be designed.
    #[error("GLA case {case}: {reason}")]
    Case {
        /// Case label.
        case: String,
        /// What failed.
        reason: String,
    },
    /// A numerical routine failed.
    #[error(transparent)]
    Lti(#[from] LtiError),
}

impl GlaError {
    /// Case `label` could not be designed, because of `reason`.
    pub fn case(label: &str, reason: impl std::fmt::Display) -> Self {
        GlaError::Case {
            case: label.to_string(),
            reason: reason.to_string(),
        }
    }
}
