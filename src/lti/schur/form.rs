//! The crate's one real Schur path: [`RealSchur`] (`A = U T U^T` with both factors) and
//! [`eigenvalues`] (balanced, eigenvalues only), both through the `dlahqr` port of [`super::qr`].

use super::balance::balance;
use super::blocks::eigenvalues_of_schur;
use super::qr::try_real_schur;
use crate::lti::{LtiError, Mat};
use nalgebra::Complex;

/// A real Schur form `A = U T U^T`: `U` orthogonal, `T` upper quasi-triangular in the LAPACK
/// standard form (entries below the first subdiagonal exactly zero; a nonzero subdiagonal entry
/// marks a 2x2 block, which carries one complex-conjugate pair with equal diagonal entries).
///
/// Computed by the Householder Hessenberg reduction and the Francis double-shift QR iteration of
/// LAPACK `dlahqr` (module documentation of [`super`]), on `A` itself: no balancing, since the
/// callers (Bartels–Stewart, Kitagawa, the Schur-form frequency response, reordering,
/// block-diagonalisation) need an orthogonal `U` of `A`. Where only eigenvalues are needed, use
/// [`eigenvalues`], which balances first.
#[derive(Clone, Debug)]
pub struct RealSchur {
    /// Orthogonal factor U.
    pub u: Mat,
    /// Quasi-triangular factor T.
    pub t: Mat,
}

impl RealSchur {
    /// Real Schur form of `a`; `what` names the matrix in the error if the QR iteration does not
    /// converge (never observed for finite input). Errors also for a non-square or non-finite `a`.
    pub fn new(a: &Mat, what: &'static str) -> Result<Self, LtiError> {
        let (u, t) = try_real_schur(a, true).map_err(|e| name_failure(e, what))?;
        Ok(Self { u, t })
    }

    /// Eigenvalues read off the diagonal blocks of T, in diagonal order (a 2x2 block gives its
    /// pair with the positive imaginary part first).
    pub fn eigenvalues(&self) -> Vec<Complex<f64>> {
        eigenvalues_of_schur(&self.t)
    }
}

/// Puts the caller's name of the matrix into a non-convergence error.
fn name_failure(e: LtiError, what: &'static str) -> LtiError {
    match e {
        LtiError::NotConverged { iterations, .. } => LtiError::NotConverged { what, iterations },
        other => other,
    }
}

/// Eigenvalues of a real square matrix (unsorted; complex pairs adjacent, positive imaginary part
/// first): Parlett–Reinsch balancing by exact powers of 2 ([`balance`], LAPACK `dgeev`'s default)
/// and the QR iteration of [`RealSchur`] without accumulating `U`.
///
/// Balancing matters for badly scaled matrices such as H-infinity Hamiltonians, whose blocks differ
/// by many orders of magnitude: the QR iteration is backward stable in the norm of the matrix it
/// is given, so the eigenvalues of the balanced matrix carry errors relative to a much smaller norm.
///
/// # Panics
/// If `a` is not square.
pub fn eigenvalues(a: &Mat) -> Result<Vec<Complex<f64>>, LtiError> {
    let n = a.nrows();
    assert!(
        a.is_square(),
        "eigenvalues: matrix must be square, is {}x{}",
        n,
        a.ncols()
    );
    let (ab, _) = balance(a);
    let (_, t) = try_real_schur(&ab, false)
        .map_err(|e| name_failure(e, "Schur QR iteration for the eigenvalues of A"))?;
    Ok(eigenvalues_of_schur(&t))
}
