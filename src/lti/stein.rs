//! The Stein (discrete Lyapunov) equation `P = A P A^T + Q` by Smith's squared iteration: R. A.
//! Smith, "Matrix equation XA + BX = C", SIAM J. Appl. Math. 16(1):198–201, 1968. With `A_0 = A`,
//! `P_0 = Q`, each doubling `P_k+1 = P_k + A_k P_k A_k^T`, `A_k+1 = A_k^2` makes `P_k` the first `2^k`
//! terms of `sum_j A^j Q (A^j)^T`; the rest is `A_k P A_k^T`, so once `||A_k||_F < 1e-9` the
//! relative error is below `||A_k||_2^2 < 1e-18`, under rounding (and `rho(A) < 1` is proven). The
//! iteration stops at `||A_k||_F < 1e-18`, one doubling later: the rule the MDF reduction's
//! Gramians were computed with (the embedded bundle's filters are reproduced to 1e-9 from them).
//!
//! No Schur form is needed, which suits stiff cascades and closed loops that are only known to be
//! stable once the iteration has converged. The one solver of the crate for it: the weighted
//! reduction's Gramians (`weighted`) and the Hewer refinement of the DARE (`riccati::dare`,
//! which solves `Ad^T E Ad - E + F = 0` as `stein_smith(Ad^T, F)`). [`super::lyap::dlyap`] is the
//! Schur-based (Bartels–Stewart / Kitagawa) alternative.

use super::Mat;

/// Most doublings: `A^(2^64)`; a Schur-stable `A` converges long before unless `rho(A)` is within
/// about `1e-17` of one.
pub const MAX_DOUBLINGS: usize = 64;

/// `||A_k||_F` below which the iteration stops (see the module documentation).
const CONVERGED: f64 = 1e-18;

/// Solves `P = A P A^T + Q` (`Q` symmetrised first; `P` returned symmetric) by Smith's doubling.
/// `None` unless `||A_k||_F` falls below 1e-18 within [`MAX_DOUBLINGS`] doublings without a
/// non-finite value or `||A_k||_F > 1e150` on the way: i.e. unless `A` is Schur stable with a
/// spectral radius not too close to one.
pub fn stein_smith(a: &Mat, q: &Mat) -> Option<Mat> {
    let mut p = (q + q.transpose()) * 0.5;
    let mut ak = a.clone();
    for _ in 0..MAX_DOUBLINGS {
        let apa = &ak * &p * ak.transpose();
        p += &apa;
        ak = &ak * &ak;
        let na = ak.norm();
        if !na.is_finite() || na > 1e150 || p.iter().any(|v| !v.is_finite()) {
            return None;
        }
        if na < CONVERGED {
            return Some((&p + p.transpose()) * 0.5);
        }
    }
    None
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::dmatrix;

    #[test]
    fn scalar_known_answer() {
        // p = a^2 p + q  =>  p = q / (1 - a^2).
        let p = stein_smith(&dmatrix![0.9], &dmatrix![2.0]).unwrap();
        assert!((p[(0, 0)] - 2.0 / (1.0 - 0.81)).abs() < 1e-12, "{p}");
    }

    #[test]
    fn matrix_solution_has_a_small_residual_and_agrees_with_dlyap() {
        let a = dmatrix![0.5, 0.4, 0.0; -0.3, 0.6, 0.2; 0.1, 0.0, -0.7];
        let q = dmatrix![1.0, 0.2, 0.0; 0.2, 2.0, -0.1; 0.0, -0.1, 0.5];
        let p = stein_smith(&a, &q).unwrap();
        let r = &a * &p * a.transpose() - &p + &q;
        assert!(r.norm() < 1e-13 * p.norm(), "residual {}", r.norm());
        assert_eq!(p, p.transpose());
        let x = crate::lti::lyap::dlyap(&a, &q).unwrap();
        assert!((&p - &x).norm() < 1e-12 * x.norm(), "{p} vs {x}");
    }

    #[test]
    fn unstable_and_marginal_matrices_are_refused() {
        let q = Mat::identity(2, 2);
        assert!(stein_smith(&dmatrix![1.1, 0.0; 0.0, 0.2], &q).is_none());
        assert!(stein_smith(&dmatrix![0.0, 1.0; -1.0, 0.0], &q).is_none());
    }

    #[test]
    fn a_nilpotent_matrix_converges_at_once() {
        let a = dmatrix![0.0, 3.0; 0.0, 0.0];
        let q = Mat::identity(2, 2);
        // P = Q + A Q A^T exactly (A^2 = 0).
        let p = stein_smith(&a, &q).unwrap();
        assert_eq!(p, dmatrix![10.0, 0.0; 0.0, 1.0]);
    }
}
