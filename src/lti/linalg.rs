//! Small linear-algebra helpers shared across the crate: a one-sided Jacobi SVD, the spectral
//! radius of a matrix and the factor `L` of a symmetric positive semidefinite `W = L L^T` (one copy
//! each for `lti`, the engine and the syntheses). They sit below every other `lti` module except
//! `schur`, so that those never need each other for them (`bdschur`, `reduce` and `weighted` share
//! the SVD). Balancing and the eigenvalues of a real matrix are `schur`'s (the one real Schur path),
//! re-exported here for the callers that know them by this path.

use super::Mat;

pub use super::schur::{balance, eigenvalues};

/// Thin SVD `M = U diag(s) V^T` by one-sided Jacobi (Hestenes 1958; Demmel & Veselic 1992):
/// columns of `M V` are orthogonalised by plane rotations until every pair is orthogonal to
/// working precision; then `s` are their norms (descending) and `U` the normalised columns.
/// For `M` (r x c) with `k = min(r, c)`: `U` is r x k, `s` has k entries, `V` is c x k. Columns of
/// `U` for zero singular values are zero.
pub(crate) fn jacobi_svd(m: &Mat) -> (Mat, Vec<f64>, Mat) {
    let (r, c) = m.shape();
    if r < c {
        let (u, s, v) = jacobi_svd(&m.transpose());
        return (v, s, u);
    }
    let mut a = m.clone();
    let mut v = Mat::identity(c, c);
    let eps = f64::EPSILON;
    for _sweep in 0..80 {
        let mut rotated = false;
        for p in 0..c {
            for q in p + 1..c {
                let (alpha, beta, gamma) = {
                    let (x, y) = two_columns(&mut a, p, q);
                    let g: f64 = x.iter().zip(y.iter()).map(|(s, t)| s * t).sum();
                    (
                        x.iter().map(|s| s * s).sum::<f64>(),
                        y.iter().map(|t| t * t).sum::<f64>(),
                        g,
                    )
                };
                if gamma == 0.0 || gamma.abs() <= eps * (alpha * beta).sqrt() {
                    continue;
                }
                rotated = true;
                let zeta = (beta - alpha) / (2.0 * gamma);
                let t = zeta.signum() / (zeta.abs() + (1.0 + zeta * zeta).sqrt());
                let cs = 1.0 / (1.0 + t * t).sqrt();
                let sn = cs * t;
                for mat in [&mut a, &mut v] {
                    let (x, y) = two_columns(mat, p, q);
                    for (s, t) in x.iter_mut().zip(y.iter_mut()) {
                        let (xs, ys) = (*s, *t);
                        *s = cs * xs - sn * ys;
                        *t = sn * xs + cs * ys;
                    }
                }
            }
        }
        if !rotated {
            break;
        }
    }
    let mut order: Vec<(f64, usize)> = (0..c).map(|j| (a.column(j).norm(), j)).collect();
    // Descending; a NaN norm (from non-finite entries) sorts first instead of stopping the sort.
    order.sort_by(|x, y| y.0.total_cmp(&x.0));
    let mut u = Mat::zeros(r, c);
    let mut vs = Mat::zeros(c, c);
    let mut s = Vec::with_capacity(c);
    for (k, &(sv, j)) in order.iter().enumerate() {
        if sv > 0.0 {
            u.column_mut(k).copy_from(&(a.column(j) / sv));
        }
        vs.column_mut(k).copy_from(&v.column(j));
        s.push(sv);
    }
    (u, s, vs)
}

/// Mutable slices of columns `p < q` of a column-major matrix.
fn two_columns(m: &mut Mat, p: usize, q: usize) -> (&mut [f64], &mut [f64]) {
    let ld = m.nrows();
    let (left, right) = m.as_mut_slice().split_at_mut(q * ld);
    (&mut left[p * ld..(p + 1) * ld], &mut right[..ld])
}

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
