//! The continuous algebraic Riccati equation: `care` (`G = B R^-1 B^T`), `care_indefinite` (an
//! indefinite `G`, as in H-infinity synthesis), the residual and the continuous-time LQR gain.

use super::common::{check_symmetric, norm1, prepare};
use super::sign::{lyap_sign, stable_graph};
use crate::lti::lyap::{check_shape as check, symmetrise};
use crate::lti::{LtiError, Mat};

/// Residual matrix `A^T X + X A - X G X + Q`.
fn care_res_matrix(a: &Mat, g: &Mat, q: &Mat, x: &Mat) -> Mat {
    let xa = x * a;
    let mut r = xa.transpose() + xa - x * g * x + q;
    symmetrise(&mut r);
    r
}

/// Solves the continuous algebraic Riccati equation `A^T X + X A - X B R^-1 B^T X + Q = 0` for its
/// stabilising solution (every eigenvalue of `A - B R^-1 B^T X` in the open left half plane).
///
/// `A` n x n, `B` n x m, `Q` n x n symmetric, `R` m x m symmetric positive definite. Method: matrix
/// sign function of the Hamiltonian with determinant scaling, then Newton–Kleinman refinement (see
/// the module documentation). Errors: `Precondition` when `Q` or `R` is not symmetric, `R` not
/// positive definite, `(A, B)` not stabilisable, or the Hamiltonian has eigenvalues on the
/// imaginary axis (then no stabilising solution exists); `NotConverged` when the sign iteration
/// stalls (eigenvalues very close to the imaginary axis).
pub fn care(a: &Mat, b: &Mat, q: &Mat, r: &Mat) -> Result<Mat, LtiError> {
    let g = prepare(a, b, q, r)?;
    care_g(a, &g, q)
}

/// Solves `A^T X + X A - X G X + Q = 0` for its stabilising solution (`A - G X` stable) with the
/// quadratic term `G` symmetric but **indefinite**, as in the H-infinity Riccati equations
/// `G = B2 R^-1 B2^T - gamma^-2 B1 B1^T` (J. C. Doyle, K. Glover, P. P. Khargonekar and B. A.
/// Francis, "State-space solutions to standard H2 and H-infinity control problems", IEEE Trans.
/// Autom. Control 34(8):831–847, 1989). Same method as [`care`]: the sign function needs only a
/// Hamiltonian without imaginary-axis eigenvalues, and the Newton–Kleinman step's Lyapunov solve
/// certifies that `A - G X` is stable. The solution need not be positive semidefinite (the
/// H-infinity conditions test that separately). Errors as [`care`]: no stabilising solution
/// (imaginary-axis eigenvalues, or a stable subspace that is no graph), or `A - G X` not stable.
pub fn care_indefinite(a: &Mat, g: &Mat, q: &Mat) -> Result<Mat, LtiError> {
    let n = a.nrows();
    check("A", a, n, n)?;
    check("G", g, n, n)?;
    check("Q", q, n, n)?;
    check_symmetric("G", g)?;
    check_symmetric("Q", q)?;
    care_g(a, g, q)
}

fn care_g(a: &Mat, g: &Mat, q: &Mat) -> Result<Mat, LtiError> {
    let n = a.nrows();
    if n == 0 {
        return Ok(Mat::zeros(0, 0));
    }
    // W = J H = [[-Q, -A^T], [-A, G]] (symmetric).
    let n2 = 2 * n;
    let mut w = Mat::zeros(n2, n2);
    w.view_mut((0, 0), (n, n)).copy_from(&(-q));
    w.view_mut((0, n), (n, n)).copy_from(&(-a.transpose()));
    w.view_mut((n, 0), (n, n)).copy_from(&(-a));
    w.view_mut((n, n), (n, n)).copy_from(g);
    let mut x = stable_graph(w, n, "continuous Riccati equation")?;
    // Newton-Kleinman refinement. The first Lyapunov solve certifies that A - G X is stable (it
    // fails otherwise); a step is kept only when it lowers the residual.
    let mut res = care_res_matrix(a, g, q, &x);
    for _ in 0..3 {
        let ac = a - g * &x;
        let e = lyap_sign(&ac, &res)?;
        let mut xn = &x + e;
        symmetrise(&mut xn);
        let rn = care_res_matrix(a, g, q, &xn);
        if norm1(&rn) < norm1(&res) {
            x = xn;
            let done = norm1(&rn)
                <= 1e-15 * (norm1(q) + norm1(a) * norm1(&x) + norm1(g) * norm1(&x).powi(2));
            res = rn;
            if done {
                break;
            }
        } else {
            break;
        }
    }
    Ok(x)
}

/// Relative residual of the CARE:
/// `||A^T X + X A - X G X + Q||_F / (||Q||_F + 2 ||A||_F ||X||_F + ||G||_F ||X||_F^2)`, `G = B R^-1 B^T`.
/// Returns NaN when `R` is singular.
pub fn care_residual(a: &Mat, b: &Mat, q: &Mat, r: &Mat, x: &Mat) -> f64 {
    let Some(ri) = r.clone().try_inverse() else {
        return f64::NAN;
    };
    let g = b * ri * b.transpose();
    let res = care_res_matrix(a, &g, q, x);
    let nx = x.norm();
    res.norm() / (q.norm() + 2.0 * a.norm() * nx + g.norm() * nx * nx)
}

/// Continuous-time LQR: the gain `K = R^-1 B^T X` (m x n) of `u = -K x` minimising
/// `integral (x^T Q x + u^T R u) dt`, and the CARE solution X.
pub fn lqr(a: &Mat, b: &Mat, q: &Mat, r: &Mat) -> Result<(Mat, Mat), LtiError> {
    let x = care(a, b, q, r)?;
    let k = r
        .clone()
        .cholesky()
        .ok_or_else(|| {
            LtiError::Precondition("lqr: R must be symmetric positive definite".to_string())
        })?
        .solve(&(b.transpose() * &x));
    Ok((k, x))
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::dmatrix;

    /// Scalar CARE 2 a x - x^2 b^2 / r + q = 0: the positive root
    /// x = (a + sqrt(a^2 + b^2 q / r)) r / b^2 (quadratic formula).
    #[test]
    fn scalar_care_closed_form() {
        for (a, b, q, r) in [
            (1.0, 1.0, 1.0, 1.0),
            (-2.0, 0.5, 3.0, 2.0),
            (3.0, 2.0, 0.0, 0.5),
        ] {
            let x = care(&dmatrix![a], &dmatrix![b], &dmatrix![q], &dmatrix![r]).unwrap();
            let want = (a + (a * a + b * b * q / r).sqrt()) * r / (b * b);
            assert!(
                (x[(0, 0)] - want).abs() < 1e-12 * want.abs().max(1.0),
                "{} vs {want}",
                x[(0, 0)]
            );
        }
    }

    /// Double integrator A = [[0, 1], [0, 0]], B = [0; 1], Q = I, R = 1: X = [[sqrt 3, 1], [1, sqrt 3]]
    /// (hand solution of the three scalar equations: x12^2 = 1, x11 = x12 x22, 2 x12 - x22^2 + 1 = 0;
    /// also the textbook LQR example, e.g. Anderson & Moore, Optimal Control, 1990, §3.3).
    #[test]
    fn double_integrator_care() {
        let a = dmatrix![0.0, 1.0; 0.0, 0.0];
        let b = dmatrix![0.0; 1.0];
        let (k, x) = lqr(&a, &b, &Mat::identity(2, 2), &dmatrix![1.0]).unwrap();
        let s3 = 3f64.sqrt();
        assert!((&x - dmatrix![s3, 1.0; 1.0, s3]).norm() < 1e-12, "{x}");
        assert!((&k - dmatrix![1.0, s3]).norm() < 1e-12);
    }
}
