//! The discrete algebraic Riccati equation: structure-preserving doubling (Chu et al. 2004) with
//! the Cayley-transformed sign function as fallback, Hewer refinement with the squared Smith Stein
//! solve, the residual and the discrete-time LQR gain.

use super::common::{norm1, prepare, MAX_ITER};
use super::dense::Lu;
use super::sign::stable_graph;
use crate::lti::lyap::symmetrise;
use crate::lti::{LtiError, Mat};

/// Solves `Ad^T E Ad - E + F = 0` for Schur-stable `Ad` by Smith's doubling
/// ([`crate::lti::stein::stein_smith`] on `Ad^T`). `Err` if `Ad` is not Schur stable.
fn stein_smith(ad: &Mat, f: &Mat) -> Result<Mat, LtiError> {
    crate::lti::stein::stein_smith(&ad.transpose(), f).ok_or_else(|| {
        LtiError::Precondition(
            "discrete Riccati equation: the closed loop A - B K is not Schur stable; (A, B) is not \
             stabilisable or the symplectic pencil has eigenvalues on or near the unit circle"
                .to_string(),
        )
    })
}

/// The DARE residual matrix and its pieces: (Res, `A^T X B (R + B^T X B)^-1 B^T X A`, K).
fn dare_parts(a: &Mat, b: &Mat, q: &Mat, r: &Mat, x: &Mat) -> Option<(Mat, Mat, Mat)> {
    let xa = x * a;
    let bxa = b.transpose() * &xa;
    let s = r + b.transpose() * x * b;
    let k = s.lu().solve(&bxa)?;
    let mut corr = bxa.transpose() * &k;
    symmetrise(&mut corr);
    let mut res = a.transpose() * &xa - x - &corr + q;
    symmetrise(&mut res);
    Some((res, corr, k))
}

/// Solves the discrete algebraic Riccati equation
/// `A^T X A - X - A^T X B (R + B^T X B)^-1 B^T X A + Q = 0` for its stabilising solution (every
/// eigenvalue of `A - B K`, `K = (R + B^T X B)^-1 B^T X A`, strictly inside the unit circle).
///
/// Shapes as for [`care`]. Method: structure-preserving doubling, then Hewer refinement (see the
/// module documentation). Errors: `Precondition` for non-symmetric `Q`/`R`, `R` not positive
/// definite, `(A, B)` not stabilisable or a symplectic pencil with unit-circle eigenvalues;
/// `NotConverged` when the doubling stalls.
pub fn dare(a: &Mat, b: &Mat, q: &Mat, r: &Mat) -> Result<Mat, LtiError> {
    let g = prepare(a, b, q, r)?;
    let n = a.nrows();
    if n == 0 {
        return Ok(Mat::zeros(0, 0));
    }
    // SDA needs (Q, A) detectable as well (its dual equation must have a stabilising solution,
    // Chu et al. 2004); when it returns a non-stabilising X (e.g. Q = 0 with A unstable), the
    // Cayley-transformed sign function finds the stabilising one.
    match sda(a, &g, q).and_then(|x0| hewer(a, b, q, r, x0)) {
        Ok(x) => Ok(x),
        Err(sda_err) => match cayley_sign(a, &g, q).and_then(|x0| hewer(a, b, q, r, x0)) {
            Ok(x) => Ok(x),
            Err(LtiError::Precondition(msg)) => Err(LtiError::Precondition(format!(
                "{msg} (structured doubling also failed: {sda_err})"
            ))),
            Err(e) => Err(e),
        },
    }
}

fn dare_breakdown() -> LtiError {
    LtiError::Precondition(
        "discrete Riccati equation: the doubling iteration broke down (I + G H singular or \
         overflow); (A, B) is not stabilisable or the symplectic pencil has eigenvalues on the unit \
         circle"
            .to_string(),
    )
}

/// Structure-preserving doubling (Chu et al. 2004): `H_k -> X`.
fn sda(a: &Mat, g: &Mat, q: &Mat) -> Result<Mat, LtiError> {
    let n = a.nrows();
    let (mut ak, mut gk, mut hk) = (a.clone(), g.clone(), q.clone());
    for _ in 0..MAX_ITER {
        let w = Mat::identity(n, n) + &gk * &hk;
        let lu = Lu::new(w).ok_or_else(dare_breakdown)?;
        let mut v = Mat::zeros(n, 2 * n);
        v.view_mut((0, 0), (n, n)).copy_from(&ak);
        v.view_mut((0, n), (n, n)).copy_from(&gk);
        lu.solve_mut(&mut v);
        let (v1, v2) = (v.columns(0, n), v.columns(n, n));
        let mut gn = &gk + &ak * v2 * ak.transpose();
        let mut hn = &hk + ak.transpose() * &hk * v1;
        symmetrise(&mut gn);
        symmetrise(&mut hn);
        let an = &ak * v1;
        let delta = norm1(&(&hn - &hk)) / norm1(&hn).max(f64::MIN_POSITIVE);
        ak = an;
        gk = gn;
        hk = hn;
        if !delta.is_finite() || hk.iter().any(|v| !v.is_finite()) {
            return Err(dare_breakdown());
        }
        // The error of H_k shrinks like rho^(2^k): a step below 1e-10 leaves ~1e-20.
        if delta < 1e-10 || norm1(&ak) < 1e-300 {
            return Ok(hk);
        }
    }
    Err(LtiError::NotConverged {
        what:
            "structured doubling for the DARE (symplectic pencil eigenvalues near the unit circle?)",
        iterations: MAX_ITER,
    })
}

/// The stable deflating subspace of the symplectic pencil `M - lambda L`,
/// `M = [[A, 0], [-Q, I]]`, `L = [[I, G], [0, A^T]]`, through the Cayley transform
/// `s = (lambda - 1) / (lambda + 1)`: `Hc = (M + L)^-1 (M - L)` is Hamiltonian with the same
/// invariant subspace `[I; X]` for `Re s < 0` (`|lambda| < 1`), found by [`stable_graph`].
fn cayley_sign(a: &Mat, g: &Mat, q: &Mat) -> Result<Mat, LtiError> {
    let n = a.nrows();
    let n2 = 2 * n;
    let id = Mat::identity(n, n);
    let mut e = Mat::zeros(n2, n2);
    e.view_mut((0, 0), (n, n)).copy_from(&(a + &id));
    e.view_mut((0, n), (n, n)).copy_from(g);
    e.view_mut((n, 0), (n, n)).copy_from(&(-q));
    e.view_mut((n, n), (n, n)).copy_from(&(a.transpose() + &id));
    let mut f = Mat::zeros(n2, n2);
    f.view_mut((0, 0), (n, n)).copy_from(&(a - &id));
    f.view_mut((0, n), (n, n)).copy_from(&(-g));
    f.view_mut((n, 0), (n, n)).copy_from(&(-q));
    f.view_mut((n, n), (n, n)).copy_from(&(&id - a.transpose()));
    let lu = Lu::new(e).ok_or_else(|| {
        LtiError::Precondition(
            "discrete Riccati equation: the symplectic pencil has the eigenvalue -1, so its Cayley \
             transform does not exist"
                .to_string(),
        )
    })?;
    lu.solve_mut(&mut f);
    // W = J Hc = [[Hc21, Hc22], [-Hc11, -Hc12]].
    let mut w = Mat::zeros(n2, n2);
    w.view_mut((0, 0), (n, n))
        .copy_from(&f.view((n, 0), (n, n)));
    w.view_mut((0, n), (n, n))
        .copy_from(&f.view((n, n), (n, n)));
    w.view_mut((n, 0), (n, n))
        .copy_from(&(-f.view((0, 0), (n, n))));
    w.view_mut((n, n), (n, n))
        .copy_from(&(-f.view((0, n), (n, n))));
    stable_graph(w, n, "discrete Riccati equation (Cayley transform)")
}

/// Hewer refinement of an approximate DARE solution. The first Stein solve certifies that the
/// closed loop is Schur stable (it fails otherwise); a step is kept only when it lowers the
/// residual.
fn hewer(a: &Mat, b: &Mat, q: &Mat, r: &Mat, mut x: Mat) -> Result<Mat, LtiError> {
    let (mut res, _, mut k) = dare_parts(a, b, q, r, &x).ok_or_else(dare_breakdown)?;
    for _ in 0..3 {
        let ad = a - b * &k;
        let e = stein_smith(&ad, &res)?;
        let mut xn = &x + e;
        symmetrise(&mut xn);
        let (rn, corr, kn) = dare_parts(a, b, q, r, &xn).ok_or_else(dare_breakdown)?;
        if norm1(&rn) < norm1(&res) {
            let scale = norm1(q) + norm1(&xn) * (1.0 + norm1(a).powi(2)) + norm1(&corr);
            let done = norm1(&rn) <= 1e-15 * scale;
            x = xn;
            res = rn;
            k = kn;
            if done {
                break;
            }
        } else {
            break;
        }
    }
    Ok(x)
}

/// Relative residual of the DARE: `||Res||_F / (||Q||_F + (1 + ||A||_F^2) ||X||_F + ||A^T X B
/// (R + B^T X B)^-1 B^T X A||_F)`. Returns NaN when `R + B^T X B` is singular.
pub fn dare_residual(a: &Mat, b: &Mat, q: &Mat, r: &Mat, x: &Mat) -> f64 {
    match dare_parts(a, b, q, r, x) {
        Some((res, corr, _)) => {
            let na = a.norm();
            res.norm() / (q.norm() + (1.0 + na * na) * x.norm() + corr.norm())
        }
        None => f64::NAN,
    }
}

/// Discrete-time LQR: the gain `K = (R + B^T X B)^-1 B^T X A` of `u[k] = -K x[k]` minimising
/// `sum (x^T Q x + u^T R u)`, and the DARE solution X.
pub fn dlqr(a: &Mat, b: &Mat, q: &Mat, r: &Mat) -> Result<(Mat, Mat), LtiError> {
    let x = dare(a, b, q, r)?;
    let (_, _, k) = dare_parts(a, b, q, r, &x).ok_or(LtiError::Singular("dlqr: R + B^T X B"))?;
    Ok((k, x))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::lti::linalg::spectral_radius;
    use nalgebra::dmatrix;

    /// Scalar DARE a^2 x - x - a^2 b^2 x^2 / (r + b^2 x) + q = 0, i.e.
    /// b^2 x^2 + (r (1 - a^2) - q b^2) x - q r = 0: the positive root (quadratic formula).
    #[test]
    fn scalar_dare_closed_form() {
        for (a, b, q, r) in [
            (0.5, 1.0, 1.0, 1.0),
            (1.5, 0.7, 2.0, 0.3),
            (-2.0, 1.0, 0.0, 1.0),
        ] {
            let x = dare(&dmatrix![a], &dmatrix![b], &dmatrix![q], &dmatrix![r]).unwrap();
            let (qa, qb, qc) = (b * b, r * (1.0 - a * a) - q * b * b, -q * r);
            let want = (-qb + (qb * qb - 4.0 * qa * qc).sqrt()) / (2.0 * qa);
            assert!(
                (x[(0, 0)] - want).abs() < 1e-12 * want.abs().max(1.0),
                "{} vs {want}",
                x[(0, 0)]
            );
        }
    }

    /// Discrete double integrator A = [[1, 1], [0, 1]], B = [0; 1], Q = I, R = 1. Reference value:
    /// independent scipy computation (scipy 1.17.1, `scipy.linalg.solve_discrete_are(A, B, I, 1)`).
    #[test]
    fn discrete_double_integrator_dare() {
        let a = dmatrix![1.0, 1.0; 0.0, 1.0];
        let b = dmatrix![0.0; 1.0];
        let (q, r) = (Mat::identity(2, 2), dmatrix![1.0]);
        let (k, x) = dlqr(&a, &b, &q, &r).unwrap();
        let want =
            dmatrix![2.947122966707005, 2.369205407092458; 2.369205407092458, 4.613134260996167];
        assert!((&x - want).amax() < 1e-12, "{x}");
        assert!(dare_residual(&a, &b, &q, &r, &x) < 1e-14);
        assert!(spectral_radius(&(&a - &b * &k)) < 1.0);
    }
}
