//! The scaled Newton iteration for the matrix sign function (Roberts 1971, Byers 1987): its stopping
//! rule, the stable invariant subspace `[I; X]` of a Hamiltonian, and the sign-function Lyapunov
//! solve of the Newton–Kleinman step (Benner & Quintana-Ortí 1999).

use super::common::{norm1, MAX_ITER};
use super::dense::Lu;
use crate::lti::lyap::symmetrise;
use crate::lti::{LtiError, Mat};

/// Solves `Ac^T E + E Ac + F = 0` for stable `Ac` by the scaled sign iteration on
/// `[[Ac, 0], [F, -Ac^T]]` (Benner & Quintana-Ortí 1999, §3). `Err` if `Ac` is not stable.
pub(super) fn lyap_sign(ac: &Mat, f: &Mat) -> Result<Mat, LtiError> {
    let n = ac.nrows();
    let not_stable = || {
        LtiError::Precondition(
            "Riccati equation: the closed loop A - B K is not stable; (A, B) is not stabilisable or \
             the Hamiltonian has eigenvalues on or near the imaginary axis"
                .to_string(),
        )
    };
    let (mut ak, mut qk) = (ac.clone(), f.clone());
    let mut conv = Convergence::default();
    for _ in 0..MAX_ITER {
        let lu = Lu::new(ak.clone()).ok_or_else(not_stable)?;
        let inv = lu.inverse();
        let c = if conv.scale {
            (lu.ln_abs_det() / n as f64).exp()
        } else {
            1.0
        };
        let mut qn = (&qk / c + inv.transpose() * &qk * &inv * c) * 0.5;
        symmetrise(&mut qn);
        let an = (&ak / c + inv * c) * 0.5;
        let delta = norm1(&(&an - &ak)) / norm1(&an);
        ak = an;
        qk = qn;
        if !delta.is_finite() {
            return Err(not_stable());
        }
        if conv.update(delta) {
            // sign(Ac) = -I exactly when Ac is stable; an eigenvalue of Ac in the right half plane
            // would leave an eigenvalue 2 in sign(Ac) + I.
            if norm1(&(&ak + Mat::identity(n, n))) > 1e-3 {
                return Err(not_stable());
            }
            return Ok(qk * 0.5);
        }
    }
    Err(LtiError::NotConverged {
        what: "sign-function Lyapunov solve in the Newton-Kleinman step",
        iterations: MAX_ITER,
    })
}

/// Stopping rule of the scaled Newton sign iteration: determinant scaling until the relative step
/// falls below 1e-2 (then plain Newton converges quadratically, Byers 1987 §4), stop when the step
/// is below 1e-10 (the next error would be ~1e-20), or when the step has stalled at the rounding
/// level (more than four steps after falling below 1e-6).
#[derive(Debug)]
struct Convergence {
    scale: bool,
    small_steps: usize,
}

impl Default for Convergence {
    fn default() -> Self {
        Self {
            scale: true,
            small_steps: 0,
        }
    }
}

impl Convergence {
    /// Records one relative step; true when the iteration is done.
    fn update(&mut self, delta: f64) -> bool {
        if delta < 1e-2 {
            self.scale = false;
        }
        if delta < 1e-6 {
            self.small_steps += 1;
        }
        delta < 1e-10 || self.small_steps > 4
    }
}

/// The stable invariant subspace `[I; X]` of a 2n x 2n Hamiltonian `H`, given `W = J H`
/// (symmetric), by the scaled sign iteration (Byers 1987) and the least-squares formula for X.
/// `context` names the equation in error messages.
pub(super) fn stable_graph(mut w: Mat, n: usize, context: &str) -> Result<Mat, LtiError> {
    let imaginary = || {
        LtiError::Precondition(format!(
            "{context}: the Hamiltonian is singular or has eigenvalues on the imaginary axis, so no \
             stabilising solution exists"
        ))
    };
    let n2 = 2 * n;
    symmetrise(&mut w);
    let mut conv = Convergence::default();
    let mut converged = false;
    for _ in 0..MAX_ITER {
        let lu = Lu::new(w.clone()).ok_or_else(imaginary)?;
        let winv = lu.inverse();
        let c = if conv.scale {
            (lu.ln_abs_det() / n2 as f64).exp()
        } else {
            1.0
        };
        // J M J = [[-M22, M21], [M12, -M11]].
        let mut jmj = Mat::zeros(n2, n2);
        jmj.view_mut((0, 0), (n, n))
            .copy_from(&(-winv.view((n, n), (n, n))));
        jmj.view_mut((0, n), (n, n))
            .copy_from(&winv.view((n, 0), (n, n)));
        jmj.view_mut((n, 0), (n, n))
            .copy_from(&winv.view((0, n), (n, n)));
        jmj.view_mut((n, n), (n, n))
            .copy_from(&(-winv.view((0, 0), (n, n))));
        let mut wn = (&w / c + jmj * c) * 0.5;
        symmetrise(&mut wn);
        let delta = norm1(&(&wn - &w)) / norm1(&wn);
        w = wn;
        if !delta.is_finite() {
            return Err(imaginary());
        }
        if conv.update(delta) {
            converged = true;
            break;
        }
    }
    if !converged {
        return Err(LtiError::NotConverged {
            what: "matrix sign function of the Riccati Hamiltonian (eigenvalues near the imaginary axis?)",
            iterations: MAX_ITER,
        });
    }
    // S = sign(H) = -J W = [[-W21, -W22], [W11, W12]]; solve [S12; S22 + I] X = -[S11 + I; S21].
    let mut lhs = Mat::zeros(n2, n);
    lhs.view_mut((0, 0), (n, n))
        .copy_from(&(-w.view((n, n), (n, n))));
    lhs.view_mut((n, 0), (n, n))
        .copy_from(&(w.view((0, n), (n, n)) + Mat::identity(n, n)));
    let mut rhs = Mat::zeros(n2, n);
    rhs.view_mut((0, 0), (n, n))
        .copy_from(&(w.view((n, 0), (n, n)) - Mat::identity(n, n)));
    rhs.view_mut((n, 0), (n, n))
        .copy_from(&(-w.view((0, 0), (n, n))));
    let qr = lhs.qr();
    qr.q_tr_mul(&mut rhs);
    let rr = qr.r();
    let dmax = rr.diagonal().iter().fold(0.0f64, |s, v| s.max(v.abs()));
    let dmin = rr
        .diagonal()
        .iter()
        .fold(f64::INFINITY, |s, v| s.min(v.abs()));
    let not_graph = || {
        LtiError::Precondition(
            format!(
            "{context}: the stable invariant subspace of the Hamiltonian is not of the form [I; X], \
             so (A, B) is not stabilisable"
        ),
        )
    };
    let full_rank = dmin > 1e3 * f64::EPSILON * dmax;
    if !full_rank {
        return Err(not_graph());
    }
    let mut x = rr
        .solve_upper_triangular(&rhs.rows(0, n))
        .ok_or_else(not_graph)?;
    symmetrise(&mut x);
    Ok(x)
}
