//! Full-order H-infinity synthesis by gamma-iteration on the two Riccati equations (DGKF): the lower
//! bound that tells how far a fixed-order design is from the best any controller can do.
//!
//! **Conditions.** For a generalised plant with `D11 = 0`, `D22 = 0`, `R12 = D12^T D12 > 0`,
//! `R21 = D21 D21^T > 0` and no invariant zeros of `(A, B2, C1, D12)` or `(A, B1, C2, D21)` on the
//! imaginary axis, a controller (of the plant's order) with `||T_zw||inf < gamma` exists if and only
//! if (J. C. Doyle, K. Glover, P. P. Khargonekar and B. A. Francis, "State-space solutions to standard
//! H2 and H-infinity control problems", IEEE TAC 34(8):831–847, 1989, Theorem 3; written for
//! `D12^T C1 != 0`, `B1 D21^T != 0` as in K. Zhou, J. C. Doyle and K. Glover, *Robust and Optimal
//! Control*, Prentice Hall 1996, §17.1 and §17.2 with `D11 = 0`):
//!
//! ```text
//! X:  Ax^T X + X Ax - X (B2 R12^-1 B2^T - g^-2 B1 B1^T) X + C1^T (I - D12 R12^-1 D12^T) C1 = 0,
//!     Ax = A - B2 R12^-1 D12^T C1, with a stabilising solution X >= 0;
//! Y:  Ay Y + Y Ay^T - Y (C2^T R21^-1 C2 - g^-2 C1^T C1) Y + B1 (I - D21^T R21^-1 D21) B1^T = 0,
//!     Ay = A - B1 D21^T R21^-1 C2, with a stabilising solution Y >= 0;
//! and rho(X Y) < g^2.
//! ```
//!
//! The set of such `g` is an interval `(gamma_opt, inf)`, so `gamma_opt` is found by bisection (on
//! a log scale, after bracketing by doubling and halving). Each test solves the two indefinite
//! CAREs with [`crate::lti::riccati::care_indefinite`]; a failed solve (imaginary-axis eigenvalues,
//! a stable subspace that is no graph) counts as infeasible.
//!
//! **Regularisation.** The gust-load problems are singular (`D12 = 0`: WRBM does not feed through
//! from the commands; `D21` has rank one: only the gust feeds the accelerations). [`regularise`]
//! appends `eps x` and `eps u` to `z` and `eps`-weighted disturbances on every state and
//! measurement to `w`. For any controller the regularised closed loop contains the original one as
//! a sub-block, so `gamma_opt(eps) >= gamma_opt(0)` and `gamma_opt(eps) -> gamma_opt(0)` as
//! `eps -> 0`: reported with its `eps`, it is a lower bound on every fixed-order design up to the
//! (measured, small) regularisation error. Pass `eps = 0` for a plant that is regular already.

use super::hinfstruct::{GenPlant, HinfError};
use crate::lti::riccati::care_indefinite;
use crate::lti::Mat;

/// Options of the gamma-iteration.
#[derive(Clone, Copy, Debug)]
pub struct FullOptions {
    /// Regularisation weight (0 = none; the plant must then satisfy the rank conditions).
    pub epsilon: f64,
    /// Relative width of the final bracket `[lo, hi]`.
    pub rel_tol: f64,
    /// Largest gamma tried before giving up.
    pub gamma_max: f64,
}

impl Default for FullOptions {
    fn default() -> Self {
        Self {
            epsilon: 0.0,
            rel_tol: 1e-5,
            gamma_max: 1e12,
        }
    }
}

/// Result of the gamma-iteration.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FullOrder {
    /// Smallest feasible gamma found (upper end of the final bracket).
    pub gamma: f64,
    /// Largest infeasible gamma found (lower end; 0 when none was found above `gamma * 1e-12`).
    pub gamma_infeasible: f64,
    /// Regularisation weight used.
    pub epsilon: f64,
    /// Feasibility tests run.
    pub tests: usize,
}

/// The plant with `z` extended by `eps x` and `eps u`, `w` by `eps`-weighted state and measurement
/// disturbances (see the module documentation).
pub fn regularise(p: &GenPlant, eps: f64) -> GenPlant {
    let (nx, nw, nu, nz, ny) = (
        p.a.nrows(),
        p.b1.ncols(),
        p.b2.ncols(),
        p.c1.nrows(),
        p.c2.nrows(),
    );
    let (nw2, nz2) = (nw + nx + ny, nz + nx + nu);
    let mut b1 = Mat::zeros(nx, nw2);
    b1.view_mut((0, 0), (nx, nw)).copy_from(&p.b1);
    b1.view_mut((0, nw), (nx, nx)).fill_diagonal(eps);
    let mut d21 = Mat::zeros(ny, nw2);
    d21.view_mut((0, 0), (ny, nw)).copy_from(&p.d21);
    d21.view_mut((0, nw + nx), (ny, ny)).fill_diagonal(eps);
    let mut c1 = Mat::zeros(nz2, nx);
    c1.view_mut((0, 0), (nz, nx)).copy_from(&p.c1);
    c1.view_mut((nz, 0), (nx, nx)).fill_diagonal(eps);
    let mut d12 = Mat::zeros(nz2, nu);
    d12.view_mut((0, 0), (nz, nu)).copy_from(&p.d12);
    d12.view_mut((nz + nx, 0), (nu, nu)).fill_diagonal(eps);
    let mut d11 = Mat::zeros(nz2, nw2);
    d11.view_mut((0, 0), (nz, nw)).copy_from(&p.d11);
    GenPlant {
        a: p.a.clone(),
        b1,
        b2: p.b2.clone(),
        c1,
        c2: p.c2.clone(),
        d11,
        d12,
        d21,
    }
}

/// The gamma-independent parts of the two Riccati equations.
struct Riccati {
    ax: Mat,
    g2x: Mat,
    b1b1: Mat,
    qx: Mat,
    ay_t: Mat,
    g2y: Mat,
    c1c1: Mat,
    qy: Mat,
}

fn inverse_spd(m: &Mat, what: &str) -> Result<Mat, HinfError> {
    let n = m.nrows();
    m.clone()
        .cholesky()
        .map(|c| c.solve(&Mat::identity(n, n)))
        .ok_or_else(|| {
            HinfError::BadProblem(format!(
                "full-order H-infinity: {what} is singular; regularise the plant (epsilon > 0)"
            ))
        })
}

fn symmetric(mut m: Mat) -> Mat {
    let t = m.transpose();
    m += t;
    m * 0.5
}

impl Riccati {
    fn new(p: &GenPlant) -> Result<Self, HinfError> {
        if p.d11.iter().any(|v| *v != 0.0) {
            return Err(HinfError::BadProblem(
                "full-order H-infinity: D11 != 0 is not supported (the GLA channels have D11 = 0)"
                    .into(),
            ));
        }
        let r12i = inverse_spd(&(p.d12.transpose() * &p.d12), "D12^T D12")?;
        let r21i = inverse_spd(&(&p.d21 * p.d21.transpose()), "D21 D21^T")?;
        let ax = &p.a - &p.b2 * &r12i * p.d12.transpose() * &p.c1;
        let g2x = symmetric(&p.b2 * &r12i * p.b2.transpose());
        let b1b1 = symmetric(&p.b1 * p.b1.transpose());
        let proj12 =
            Mat::identity(p.d12.nrows(), p.d12.nrows()) - &p.d12 * &r12i * p.d12.transpose();
        let qx = symmetric(p.c1.transpose() * proj12 * &p.c1);
        let ay = &p.a - &p.b1 * p.d21.transpose() * &r21i * &p.c2;
        let g2y = symmetric(p.c2.transpose() * &r21i * &p.c2);
        let c1c1 = symmetric(p.c1.transpose() * &p.c1);
        let proj21 =
            Mat::identity(p.d21.ncols(), p.d21.ncols()) - p.d21.transpose() * &r21i * &p.d21;
        let qy = symmetric(&p.b1 * proj21 * p.b1.transpose());
        Ok(Self {
            ax,
            g2x,
            b1b1,
            qx,
            ay_t: ay.transpose(),
            g2y,
            c1c1,
            qy,
        })
    }

    /// Whether a controller with `||T_zw||inf < gamma` exists.
    fn feasible(&self, gamma: f64) -> bool {
        let gi2 = gamma.powi(-2);
        let Ok(x) = care_indefinite(&self.ax, &(&self.g2x - &self.b1b1 * gi2), &self.qx) else {
            return false;
        };
        let Ok(y) = care_indefinite(&self.ay_t, &(&self.g2y - &self.c1c1 * gi2), &self.qy) else {
            return false;
        };
        let (Some(xh), Some(_)) = (psd_sqrt(&x), psd_sqrt(&y)) else {
            return false;
        };
        // rho(X Y) = lambda_max(X^1/2 Y X^1/2).
        let m = symmetric(&xh * &y * &xh);
        let rho = m
            .symmetric_eigenvalues()
            .iter()
            .fold(0.0f64, |s, v| s.max(*v));
        rho.is_finite() && rho < gamma * gamma
    }
}

/// `X^1/2` when `X` is positive semidefinite (eigenvalues above `-1e-9 max(1, |X|)`), else `None`.
fn psd_sqrt(x: &Mat) -> Option<Mat> {
    if x.iter().any(|v| !v.is_finite()) {
        return None;
    }
    let e = x.clone().symmetric_eigen();
    let scale = e.eigenvalues.iter().fold(1.0f64, |s, v| s.max(v.abs()));
    if e.eigenvalues.iter().any(|v| *v < -1e-9 * scale) {
        return None;
    }
    let sq = Mat::from_diagonal(&e.eigenvalues.map(|v| v.max(0.0).sqrt()));
    Some(&e.eigenvectors * sq * e.eigenvectors.transpose())
}

/// The optimal full-order H-infinity level of `p` (regularised with `opts.epsilon`).
pub fn hinf_full_order(p: &GenPlant, opts: &FullOptions) -> Result<FullOrder, HinfError> {
    if !(opts.epsilon >= 0.0 && opts.epsilon.is_finite()) {
        return Err(HinfError::BadProblem(format!(
            "full-order H-infinity: epsilon must be finite and >= 0, got {}",
            opts.epsilon
        )));
    }
    if !(opts.rel_tol > 0.0 && opts.rel_tol < 1.0) {
        return Err(HinfError::BadProblem(format!(
            "full-order H-infinity: rel_tol must lie in (0, 1), got {}",
            opts.rel_tol
        )));
    }
    let reg;
    let plant = if opts.epsilon > 0.0 {
        reg = regularise(p, opts.epsilon);
        &reg
    } else {
        p
    };
    let ric = Riccati::new(plant)?;
    let mut tests = 0;
    let mut test = |g: f64| {
        tests += 1;
        ric.feasible(g)
    };
    // Bracket: hi feasible, lo infeasible.
    let mut hi = 1.0;
    while !test(hi) {
        hi *= 2.0;
        if hi > opts.gamma_max {
            return Err(HinfError::NotStabilisable(format!(
                "full-order H-infinity: no gamma up to {:e} is feasible ((A, B2) not stabilisable or \
                 (C2, A) not detectable?)",
                opts.gamma_max
            )));
        }
    }
    let mut lo = hi / 2.0;
    while test(lo) {
        hi = lo;
        lo /= 2.0;
        if lo < 1e-12 * hi.max(1.0) {
            return Ok(FullOrder {
                gamma: hi,
                gamma_infeasible: 0.0,
                epsilon: opts.epsilon,
                tests,
            });
        }
    }
    while hi / lo - 1.0 > opts.rel_tol {
        let mid = (lo * hi).sqrt();
        if test(mid) {
            hi = mid;
        } else {
            lo = mid;
        }
    }
    Ok(FullOrder {
        gamma: hi,
        gamma_infeasible: lo,
        epsilon: opts.epsilon,
        tests,
    })
}
