//! Structured (fixed-order) H-infinity synthesis by nonsmooth BFGS, in the manner of HIFOO
//! (J. V. Burke, D. Henrion, A. S. Lewis and M. L. Overton, "HIFOO — a MATLAB package for fixed-order
//! controller design and H-infinity optimization", IFAC ROCOND 2006) and of P. Apkarian and
//! D. Noll, "Nonsmooth H-infinity synthesis", IEEE TAC 51(1):71–86, 2006. Written from the
//! formulas; no code of either implementation is used.
//!
//! **Problem.** Channels `l = 1..L`, each a generalised plant (continuous time, `D22 = 0`)
//!
//! ```text
//! x' = A x + B1 w + B2 u,   z = C1 x + D11 w + D12 u,   y = C2 x + D21 w,
//! ```
//!
//! sharing one controller `K = (A_K, B_K, C_K, D_K)` of order `k` (`u = K y`). The objective is
//! `f(K) = max_l s_l ||T_l(K)||inf` with positive scales `s_l` (so that `f <= 1` means every target
//! is met), `+inf` when any closed loop (or, if asked, `A_K`) is not stable.
//!
//! **Static-gain form.** A controller of order `k` is a static gain on the plant augmented by `k`
//! states: `A~ = diag(A, 0)`, `B2~ = diag(B2, I)`, `C2~ = diag(C2, I)`, `D12~ = [D12 0]`,
//! `D21~ = [D21; 0]`, and `K~ = [[D_K, C_K], [B_K, A_K]]`. The closed loop is
//! `A_cl = A~ + B2~ K~ C2~`, `B_cl = B1~ + B2~ K~ D21~`, `C_cl = C1~ + D12~ K~ C2~`,
//! `D_cl = D11 + D12~ K~ D21~`.
//!
//! **Gradient.** With `Z = j w I - A_cl`, `T_zu = C_cl Z^-1 B2~ + D12~`, `T_yw = C2~ Z^-1 B_cl + D21~`,
//! a perturbation `dK~` changes the closed loop by `dT = T_zu dK~ T_yw`; at the peak frequency `w`
//! with top singular vectors `u, v` of `T(j w)`, `d sigma_max = Re(u^H T_zu dK~ T_yw v)`, so
//! `grad_K~ = Re(conj(a) b^T)`, `a = T_zu^H u`, `b = T_yw v` (the chain rule written through the
//! closed-loop realisation gives the same `G_A`, `G_B`, `G_C` as in the issue). For the spectral
//! abscissa (stabilisation phase), `d lambda = p^H dK~ q / (y^H x)` with right and left eigenvectors
//! `x`, `y`, `p = B2~^H y`, `q = C2~ x`.
//!
//! **Optimiser.** BFGS on the inverse Hessian with a weak-Wolfe line search (`c1 = 0`, `c2 = 0.5`,
//! doubling then bisection; Lewis and Overton, "Nonsmooth optimization via quasi-Newton methods",
//! Math. Programming 141:135–163, 2013), the Hessian updated only when `s^T y > 0`; a trial point
//! with an unstable closed loop has `f = +inf`, so the line search cuts the step back. A start that is
//! not stabilising first minimises the spectral abscissa (HIFOO's stabilisation phase). Stops: line
//! search failure, the smallest vector in the convex hull of recent nearby gradients below a
//! tolerance, no progress, or the iteration limit.
//!
//! **Parametrisation.** Full `A_K`, `B_K`, `C_K` (and `D_K` unless fixed to zero): HIFOO's choice. A
//! modal or tridiagonal `A_K` has fewer parameters but constrains the pole pattern (real versus
//! complex pairs) at the start, and full matrices let BFGS move poles freely; the similarity freedom
//! of full matrices costs nothing in BFGS (the Hessian approximation is merely singular along it).
//!
//! **Files**, each importing only this one and those above it: `plant` (generalised plant, channel,
//! controller, parameter layout, augmented plant and closed loop), `gradient` (spectral abscissa,
//! eigenvalue sensitivities, damping and norm gradients, the compiled `Problem`),
//! `bfgs` (the nonsmooth BFGS with its line search and convex-hull stopping test), `driver`
//! (random starts, one start's two phases, [`synthesize`], the diagnostic entry points). This file
//! holds the error and the option types every file shares.

mod bfgs;
mod driver;
mod gradient;
mod plant;

pub use driver::{
    abscissa_and_gradient, objective_and_gradient, random_controller, synthesize, StartResult,
    Synthesis,
};
pub use gradient::spectral_abscissa;
pub use plant::{closed_loop, pack_controller, unpack_controller, Channel, Controller, GenPlant};

use crate::lti::LtiError;
use std::time::Duration;

/// Errors of the structured synthesis.
#[derive(Debug, thiserror::Error)]
pub enum HinfError {
    /// A plant or option is malformed (dimensions, non-finite entries, D22 != 0, ...).
    #[error("{0}")]
    BadProblem(String),
    /// No start reached a stabilising controller.
    #[error("no stabilising controller found: {0}")]
    NotStabilisable(String),
    /// A numerical routine failed.
    #[error(transparent)]
    Lti(#[from] LtiError),
}

/// Options of [`synthesize`].
#[derive(Clone, Debug)]
pub struct Options {
    /// Controller order k.
    pub order: usize,
    /// Whether D_K is free (false: D_K = 0).
    pub feedthrough: bool,
    /// A_K must be stable (needed when an objective is a norm of K itself).
    pub stable_controller: bool,
    /// Random starts (in addition to the given initial controllers).
    pub random_starts: usize,
    /// Seed of the random starts.
    pub seed: u64,
    /// BFGS iteration limit per start (optimisation phase).
    pub max_iterations: usize,
    /// Iteration limit of the stabilisation phase.
    pub max_stab_iterations: usize,
    /// Tolerance of the convex-hull gradient (relative to max(1, f)).
    pub grad_tol: f64,
    /// Wall-clock limit for one call (all starts).
    pub time_limit: Duration,
    /// Relative tolerance of the H-infinity norms.
    pub norm_rel_tol: f64,
    /// Threads for the starts (1 = sequential; results do not depend on it).
    pub threads: usize,
    /// Optional closed-loop damping objective.
    pub damping: Option<DampingConstraint>,
}

/// A closed-loop damping objective: `max (1 - zeta) / (1 - min_ratio)` over the oscillatory poles
/// (positive imaginary part) with natural frequency in `(omega_min, omega_max)` of the closed loops
/// of the listed channels (all channels when empty), so that 1 means "every such pole has damping
/// `min_ratio`". Gradient through `d lambda = p^H dK q / (y^H x)` and
/// `d zeta = -(w^2 d sigma - sigma w d w) / |lambda|^3` (lambda = sigma + j w).
#[derive(Clone, Debug, PartialEq)]
pub struct DampingConstraint {
    /// Smallest damping ratio in the band.
    pub min_ratio: f64,
    /// Lower band edge [rad/s].
    pub omega_min_rad_s: f64,
    /// Upper band edge [rad/s].
    pub omega_max_rad_s: f64,
    /// Channels whose closed loops are constrained (empty: all).
    pub channels: Vec<usize>,
    /// Exponent p of the objective `((1 - zeta) / (1 - min_ratio))^p` (1: linear). A larger p makes
    /// the constraint stiff beyond 1, so that in a max with other objectives that cannot all be met
    /// the damping yields least.
    pub power: f64,
}

impl Default for Options {
    fn default() -> Self {
        Self {
            order: 0,
            feedthrough: true,
            stable_controller: false,
            random_starts: 4,
            seed: 1,
            max_iterations: 400,
            max_stab_iterations: 300,
            grad_tol: 1e-6,
            time_limit: Duration::from_secs(600),
            norm_rel_tol: 1e-9,
            threads: 1,
            damping: None,
        }
    }
}

/// Why a start stopped.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Stop {
    /// Line search found no acceptable step.
    LineSearch,
    /// Convex-hull gradient below tolerance.
    Gradient,
    /// No decrease over many iterations.
    Stagnation,
    /// Iteration limit.
    Iterations,
    /// Wall-clock limit.
    Time,
    /// The start could not be stabilised.
    Unstabilised,
}
