//! Small linear-algebra helpers shared across the crate: the spectral radius of a matrix and the
//! factor `L` of a symmetric positive semidefinite `W = L L^T` (one copy each for `lti`, the engine
//! and the syntheses).

use super::freq::eigenvalues;
use super::Mat;

/// Largest eigenvalue modulus (infinite if the eigenvalue iteration fails, so callers treat the
/// matrix as unstable rather than trusting a number).
pub fn spectral_radius(a: &Mat) -> f64 {
    eigenvalues(a)
        .map(|e| e.iter().map(|l| l.norm()).fold(0.0, f64::max))
        .unwrap_or(f64::INFINITY)
}

/// `L` with `W = L L^T` for a symmetric positive semidefinite `W`: `V diag(sqrt(max(lambda, 0)))`.
pub(crate) fn psd_factor(w: &Mat) -> Mat {
    let ws = (w + w.transpose()) * 0.5;
    let eig = ws.symmetric_eigen();
    let mut l = eig.eigenvectors;
    for (j, &lam) in eig.eigenvalues.iter().enumerate() {
        l.column_mut(j).scale_mut(lam.max(0.0).sqrt());
    }
    l
}
