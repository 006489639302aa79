//! Pieces shared by the CARE and DARE solvers: input validation (`G = B R^-1 B^T`), the 1-norm and
//! the iteration limit.

use crate::lti::lyap::{check_shape as check, symmetrise};
use crate::lti::{LtiError, Mat};

/// Largest number of sign-function or doubling steps before giving up.
pub(super) const MAX_ITER: usize = 100;

/// 1-norm (largest absolute column sum).
pub(super) fn norm1(m: &Mat) -> f64 {
    m.column_iter()
        .map(|c| c.iter().map(|v| v.abs()).sum::<f64>())
        .fold(0.0, f64::max)
}

pub(super) fn check_symmetric(matrix: &'static str, m: &Mat) -> Result<(), LtiError> {
    let tol = 1e-12 * m.norm();
    let n = m.nrows();
    for i in 0..n {
        for j in 0..i {
            if (m[(i, j)] - m[(j, i)]).abs() > tol {
                return Err(LtiError::Precondition(format!(
                    "Riccati equation: {matrix} must be symmetric, but {matrix}[{i},{j}] = {} and {matrix}[{j},{i}] = {}",
                    m[(i, j)],
                    m[(j, i)]
                )));
            }
        }
    }
    Ok(())
}

/// Validated inputs: n, m, and `G = B R^-1 B^T`.
pub(super) fn prepare(a: &Mat, b: &Mat, q: &Mat, r: &Mat) -> Result<Mat, LtiError> {
    let n = a.nrows();
    let m = b.ncols();
    check("A", a, n, n)?;
    check("B", b, n, m)?;
    check("Q", q, n, n)?;
    check("R", r, m, m)?;
    check_symmetric("Q", q)?;
    check_symmetric("R", r)?;
    let chol = r.clone().cholesky().ok_or_else(|| {
        LtiError::Precondition(
            "Riccati equation: R must be symmetric positive definite".to_string(),
        )
    })?;
    let mut g = b * chol.solve(&b.transpose());
    symmetrise(&mut g);
    Ok(g)
}
