//! The principal matrix logarithm by inverse scaling and squaring (Al-Mohy & Higham 2012):
//! Denman–Beavers square roots, then the [8/8] Padé approximant as Gauss–Legendre quadrature.

use super::expm::{norm1, unbalance};
use crate::lti::linalg::{balance, eigenvalues};
use crate::lti::{LtiError, Mat};

/// Gauss–Legendre nodes and weights on [-1, 1], 8 points (positive half; the rule is symmetric).
/// Source: Abramowitz & Stegun, *Handbook of Mathematical Functions*, Table 25.4.
#[allow(clippy::excessive_precision)] // digits as published
const GL8_X: [f64; 4] = [
    0.183434642495649804939476,
    0.525532409916328985817739,
    0.796666477413626739591554,
    0.960289856497536231683561,
];
#[allow(clippy::excessive_precision)] // digits as published
const GL8_W: [f64; 4] = [
    0.362683783378361982965150,
    0.313706645877887287337962,
    0.222381034453374470544356,
    0.101228536290376259152531,
];

/// Square root by the scaled product-form Denman–Beavers iteration (Higham 2008, Eq. 6.29):
/// `M_0 = Y_0 = A`, `Y_{k+1} = mu_k Y_k (I + mu_k^-2 M_k^-1) / 2`,
/// `M_{k+1} = (I + (mu_k^2 M_k + mu_k^-2 M_k^-1) / 2) / 2`, `mu_k = |det M_k|^(-1/(2n))`;
/// `Y_k -> A^(1/2)`, `M_k -> I`. Scaling is switched off once `||M_k - I||_1 < 1e-2`.
fn sqrtm_db(a: &Mat) -> Result<Mat, LtiError> {
    const MAX_IT: usize = 100;
    let n = a.nrows();
    let id = Mat::identity(n, n);
    let floor = n as f64 * f64::EPSILON;
    let mut m = a.clone();
    let mut y = a.clone();
    let mut scaling = true;
    let mut prev = f64::INFINITY;
    for _ in 0..MAX_IT {
        let lu = m.clone().lu();
        let minv = lu.try_inverse().ok_or(LtiError::Singular(
            "logm: square-root iterate (the matrix has an eigenvalue at 0)",
        ))?;
        let mu = if scaling {
            let logdet: f64 = lu.u().diagonal().iter().map(|v| v.abs().ln()).sum();
            (-logdet / (2.0 * n as f64)).exp()
        } else {
            1.0
        };
        let mu2 = mu * mu;
        let minv_s = minv / mu2;
        y = (&y * (&id + &minv_s)) * (0.5 * mu);
        m = (&id + (&m * mu2 + &minv_s) * 0.5) * 0.5;
        let res = norm1(&(&m - &id));
        if !res.is_finite() || y.iter().any(|v| !v.is_finite()) {
            return Err(LtiError::Singular(
                "logm: square-root iterate (the matrix is numerically singular)",
            ));
        }
        if res < 1e-2 {
            scaling = false;
        }
        // Quadratic convergence: stop at the rounding floor, or when the residual stagnates there.
        if res <= floor || (prev < 1e-7 && res >= 0.5 * prev) {
            return Ok(y);
        }
        prev = res;
    }
    Err(LtiError::NotConverged {
        what: "logm: Denman-Beavers square root",
        iterations: MAX_IT,
    })
}

/// Principal matrix logarithm `log(A)` of a real matrix with no eigenvalue on the closed negative
/// real axis (the result is then real and its eigenvalues have imaginary parts in `(-pi, pi)`).
///
/// Inverse scaling and squaring (see the module documentation): balancing, `k` Denman–Beavers square
/// roots until `||A^(1/2^k) - I||_1 <= 0.25`, the [8/8] Padé approximant, times `2^k`.
///
/// # Errors
/// `NonFinite` for a non-finite entry; `Precondition` when an eigenvalue lies on the closed negative
/// real axis (no real principal logarithm); `Singular` for a (numerically) singular matrix;
/// `NotConverged` if the square-root iteration fails.
///
/// # Panics
/// If `a` is not square.
#[track_caller]
pub fn logm(a: &Mat) -> Result<Mat, LtiError> {
    assert!(
        a.is_square(),
        "logm: matrix must be square, is {}x{}",
        a.nrows(),
        a.ncols()
    );
    let n = a.nrows();
    if n == 0 {
        return Ok(Mat::zeros(0, 0));
    }
    if let Some(pos) = a.iter().position(|v| !v.is_finite()) {
        return Err(LtiError::NonFinite {
            matrix: "logm argument",
            row: pos % n,
            col: pos / n,
        });
    }
    // Eigenvalues on the negative real axis: a real principal logarithm does not exist. (A zero
    // eigenvalue is caught by the square-root iteration.) If the QR iteration fails, go on: the
    // square-root iteration reports non-convergence itself.
    if let Ok(eigs) = eigenvalues(a) {
        if let Some(l) = eigs
            .iter()
            .find(|l| l.re < 0.0 && l.im.abs() <= 1e-12 * l.norm())
        {
            return Err(LtiError::Precondition(format!(
                "logm: eigenvalue {:.6e} lies on the negative real axis, so the matrix has no real principal logarithm",
                l.re
            )));
        }
    }
    let norm_a = norm1(a);
    let (ab, d) = balance(a);
    let (mut x, d) = if norm1(&ab) < norm_a {
        (ab, Some(d))
    } else {
        (a.clone(), None)
    };
    let id = Mat::identity(n, n);
    let mut k = 0i32;
    const MAX_ROOTS: i32 = 64;
    while norm1(&(&x - &id)) > 0.25 {
        if k >= MAX_ROOTS {
            return Err(LtiError::NotConverged {
                what: "logm: repeated square roots",
                iterations: MAX_ROOTS as usize,
            });
        }
        x = sqrtm_db(&x)?;
        k += 1;
    }
    let xm = x - &id;
    let mut l = Mat::zeros(n, n);
    for (&xi, &wi) in GL8_X.iter().zip(GL8_W.iter()) {
        for sgn in [-1.0, 1.0] {
            let t = 0.5 * (1.0 + sgn * xi);
            let lhs = &id + &xm * t;
            let y = lhs
                .lu()
                .solve(&xm)
                .ok_or(LtiError::Singular("logm: Padé denominator I + t X"))?;
            l += y * (0.5 * wi);
        }
    }
    l *= 2f64.powi(k);
    Ok(match d {
        Some(d) => unbalance(l, &d),
        None => l,
    })
}

#[cfg(test)]
mod tests {
    use super::super::expm::expm;
    use super::super::test_support::{rel, Rng};
    use super::*;
    use nalgebra::dmatrix;

    /// Gauss–Legendre rule on [0, 1] (as used in logm): weights sum to 1 and t^15 integrates exactly
    /// to 1/16 (an 8-point rule is exact to degree 15).
    #[test]
    fn gauss_legendre_rule_is_exact_to_degree_15() {
        let mut sw = 0.0;
        let mut s15 = 0.0;
        for (&x, &w) in GL8_X.iter().zip(GL8_W.iter()) {
            for sgn in [-1.0, 1.0] {
                let t: f64 = 0.5 * (1.0 + sgn * x);
                sw += 0.5 * w;
                s15 += 0.5 * w * t.powi(15);
            }
        }
        assert!((sw - 1.0).abs() < 1e-15);
        assert!((s15 - 1.0 / 16.0).abs() < 1e-15);
    }

    /// logm known answers: log([[1, 1], [0, 1]]) = [[0, 1], [0, 0]] (N^2 = 0 ends the series
    /// log(I + N) = N - N^2/2 + ...); log of a rotation by t in (-pi, pi) is [[0, -t], [t, 0]];
    /// log(diag(e^2, e^-3)) = diag(2, -3); log I = 0.
    #[test]
    fn logm_known_answers() {
        let l = logm(&dmatrix![1.0, 1.0; 0.0, 1.0]).unwrap();
        assert!(
            (&l - dmatrix![0.0, 1.0; 0.0, 0.0]).abs().max() < 1e-14,
            "{l}"
        );
        for t in [0.1f64, 1.0, 3.0] {
            let l = logm(&dmatrix![t.cos(), -t.sin(); t.sin(), t.cos()]).unwrap();
            assert!(
                (&l - dmatrix![0.0, -t; t, 0.0]).abs().max() < 1e-13 * t.max(1.0),
                "t = {t}: {l}"
            );
        }
        let l = logm(&dmatrix![2f64.exp(), 0.0; 0.0, (-3f64).exp()]).unwrap();
        assert!(
            (&l - dmatrix![2.0, 0.0; 0.0, -3.0]).abs().max() < 1e-13,
            "{l}"
        );
        assert!(logm(&Mat::identity(4, 4)).unwrap().abs().max() < 1e-15);
    }

    #[test]
    fn logm_rejects_negative_real_and_zero_eigenvalues() {
        assert!(matches!(
            logm(&dmatrix![-1.0]),
            Err(LtiError::Precondition(_))
        ));
        assert!(matches!(
            logm(&dmatrix![-2.0, 0.0; 0.0, 3.0]),
            Err(LtiError::Precondition(_))
        ));
        assert!(logm(&dmatrix![0.0, 1.0; 0.0, 0.0]).is_err());
        assert!(matches!(
            logm(&dmatrix![f64::NAN]),
            Err(LtiError::NonFinite { .. })
        ));
    }

    /// logm(expm(X)) = X for seeded random X with ||X||_1 <= 2 < pi (so every eigenvalue has
    /// |Im| < pi and the principal logarithm is X itself).
    #[test]
    fn logm_inverts_expm_on_random_matrices() {
        let mut rng = Rng(0x5eed_0002);
        for n in [3, 8, 20] {
            for scale in [0.05, 0.7, 2.0] {
                let r = rng.matrix(n, n);
                let x = &r * (scale / norm1(&r));
                let l = logm(&expm(&x)).unwrap();
                assert!(
                    rel(&l, &x) < 1e-12,
                    "n = {n}, ||X|| = {scale}: {}",
                    rel(&l, &x)
                );
            }
        }
    }
}
