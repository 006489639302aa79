//! Exact discretisation: matrix exponential and logarithm, ZOH / FOH `c2d`, and `d2c`.
//!
//! * [`expm`]: scaling and squaring with diagonal Padé approximants of degree 3, 5, 7, 9 or 13,
//!   N. J. Higham, "The scaling and squaring method for the matrix exponential revisited",
//!   SIAM J. Matrix Anal. Appl. 26(4):1179–1193, 2005, Algorithm 2.3 (the `theta_m` of its Table 2.3,
//!   the Padé coefficients `b_j` of its Eq. 2.2, the evaluation scheme of its Eq. 2.3–2.4 for m = 13).
//!   It is preceded by diagonal balancing [`balance`] (B. N. Parlett & C. Reinsch, "Balancing a matrix
//!   for calculation of eigenvalues and eigenvectors", Numer. Math. 13:293–304, 1969; the scaling part
//!   of LAPACK `dgebal`, job 'S'), used only when it lowers the 1-norm (the rule of MATLAB `expm`).
//! * [`logm`]: inverse scaling and squaring (A. H. Al-Mohy & N. J. Higham, "Improved inverse scaling
//!   and squaring algorithms for the matrix logarithm", SIAM J. Sci. Comput. 34(4):C153–C169, 2012,
//!   in its transformation-free form): square roots by the determinantally scaled product form of the
//!   Denman–Beavers iteration (N. J. Higham, *Functions of Matrices*, SIAM 2008, Eq. 6.29 with the
//!   scaling of §6.5; Cheng, Higham, Kenney & Laub, SIAM J. Matrix Anal. Appl. 22(4), 2001) until
//!   `||X - I||_1 <= 0.25`, then the [8/8] Padé approximant of `log(I + X)` evaluated as 8-point
//!   Gauss–Legendre quadrature of `log(I + X) = int_0^1 X (I + t X)^-1 dt` (Dieci, Morini & Papini,
//!   SIAM J. Matrix Anal. Appl. 17(3), 1996). At `||X||_1 = 0.25` the scalar bound of Kenney & Laub
//!   (1989), `|r_8(-||X||) - log(1 - ||X||)|`, is 2.2e-19 (independent mpmath computation).
//! * Holds: the block-triangular exponentials of C. F. Van Loan, "Computing integrals involving the
//!   matrix exponential", IEEE Trans. Autom. Control 23(3):395–404, 1978. The first-order hold is the
//!   non-causal "triangle hold" of G. F. Franklin, J. D. Powell & M. L. Workman, *Digital Control of
//!   Dynamic Systems*, 3rd ed., §6.3.2, which is also what MATLAB `c2d(..., 'foh')` returns.
//!
//! # Conventions (sample time `dt` \[s\], `x(t)` the physical state)
//!
//! * ZOH, `u(t) = u[k]` on `[k dt, (k+1) dt)`: `x[k+1] = Phi x[k] + Gamma u[k]` with
//!   `[[Phi, Gamma], [0, I]] = exp([[A dt, B dt], [0, 0]])`, i.e. `Phi = e^{A dt}`,
//!   `Gamma = int_0^dt e^{A s} ds B`.
//! * FOH, `u(t)` linear between `u[k]` at `k dt` and `u[k+1]` at `(k+1) dt`: the *raw* recursion on
//!   the physical state is
//!   `x[k+1] = Phi x[k] + Gamma1 u[k] + Gamma2 (u[k+1] - u[k])`, with
//!   `Gamma1 = int_0^dt e^{A s} ds B` (the ZOH `Gamma`) and
//!   `Gamma2 = (1/dt) int_0^dt e^{A (dt - tau)} tau dtau B`, read off
//!   `exp([[A dt, B dt, 0], [0, 0, I], [0, 0, 0]]) = [[Phi, Gamma1, Gamma2], [0, I, I], [0, 0, I]]`.
//!   [`foh_matrices`] returns exactly these three; the simulation engine uses this form because it
//!   keeps `x` physical.
//! * The causal state-space form returned by `c2d(dt, Hold::Foh)` uses `xi[k] = x[k] - Gamma2 u[k]`:
//!   `xi[k+1] = Phi xi[k] + (Gamma1 + Phi Gamma2 - Gamma2) u[k]`, `y[k] = C xi[k] + (D + C Gamma2) u[k]`.
//!   Its state is therefore *not* the physical state (it differs by `Gamma2 u[k]`); its outputs are
//!   the same as those of the raw recursion.
//! * Mixed holds (`c2d_mixed`): a ZOH input has a zero column in `Gamma2`; everything else is as above.

mod d2c;
mod expm;
mod hold;
mod logm;
#[cfg(test)]
mod test_support;

// Moved to `linalg` (shared with `freq`); this path is kept.
pub use super::linalg::balance;
pub use expm::expm;
pub use hold::{foh_matrices, zoh_matrices, Hold};
pub use logm::logm;
