//! Stabilising solutions of the continuous and discrete algebraic Riccati equations.
//!
//! **CARE** `A^T X + X A - X G X + Q = 0`, `G = B R^-1 B^T`:
//! 1. The matrix sign function of the Hamiltonian `H = [[A, -G], [-Q, -A^T]]` by the scaled Newton
//!    iteration `Z <- (Z / c + c Z^-1) / 2`, `c = |det Z|^(1/2n)` (J. D. Roberts, "Linear model
//!    reduction and solution of the algebraic Riccati equation by use of the sign function",
//!    Int. J. Control 32(4):677–687, 1980, first issued as Cambridge report CUED/B-Control/TR13,
//!    1971; determinant scaling and the symmetric form from R. Byers, "Solving the algebraic
//!    Riccati equation with the matrix sign function", Linear Algebra Appl. 85:267–279, 1987).
//!    The iteration is carried on the symmetric matrix `W = J Z`, `J = [[0, I], [-I, 0]]`, as
//!    `W <- (W / c + c J W^-1 J) / 2` and re-symmetrised each step, which keeps the iterate
//!    Hamiltonian (Byers 1987, §3).
//! 2. With `S = sign(H)`, the stable invariant subspace `[I; X]` is the null space of `S + I`, so X
//!    is the least-squares solution of `[S12; S22 + I] X = -[S11 + I; S21]` (Byers 1987, eq. 9),
//!    computed by Householder QR. A rank-deficient left side means the stable subspace is no graph:
//!    `(A, B)` is not stabilisable.
//! 3. Newton–Kleinman refinement in correction form (D. L. Kleinman, "On an iterative technique for
//!    Riccati equation computations", IEEE Trans. Autom. Control 13(1):114–115, 1968):
//!    `(A - G X)^T E + E (A - G X) + Res(X) = 0`, `X <- X + E`. The Lyapunov equation is solved by
//!    the sign function of `[[Ac, 0], [Res, -Ac^T]]` (Roberts 1971; P. Benner and E. S.
//!    Quintana-Ortí, "Solving stable generalized Lyapunov equations with the matrix sign function",
//!    Numer. Algorithms 20:75–100, 1999, §3), whose convergence to `-I` also certifies that
//!    `A - G X` is stable.
//!
//! **DARE** `A^T X A - X - A^T X B (R + B^T X B)^-1 B^T X A + Q = 0`:
//! 1. The structure-preserving doubling algorithm (SDA; E. K.-W. Chu, H.-Y. Fan, W.-W. Lin and
//!    C.-S. Wang, "Structure-preserving algorithms for periodic discrete-time algebraic Riccati
//!    equations", Int. J. Control 77(8):767–788, 2004): `A0 = A, G0 = G, H0 = Q`,
//!    `A' = A (I + G H)^-1 A`, `G' = G + A (I + G H)^-1 G A^T`, `H' = H + A^T H (I + G H)^-1 A`;
//!    `H_k -> X` quadratically when the symplectic pencil has no eigenvalue on the unit circle.
//! 2. Hewer refinement (G. A. Hewer, "An iterative technique for the computation of the steady
//!    state gains for the discrete optimal regulator", IEEE Trans. Autom. Control 16(4):382–384,
//!    1971) in correction form: `Ad^T E Ad - E + Res(X) = 0` with `Ad = A - B K`,
//!    `K = (R + B^T X B)^-1 B^T X A`, solved by the squared Smith iteration (R. A. Smith, "Matrix
//!    equation XA + BX = C", SIAM J. Appl. Math. 16(1):198–201, 1968), whose convergence certifies
//!    that `Ad` is Schur stable.
//!
//! Neither method needs an ordered Schur form. The dense kernels are a blocked LU factorisation
//! with partial pivoting whose trailing updates and triangular solves run through matrix products
//! (matrixmultiply via nalgebra's `gemm`), which keeps n = 200 well under a second even in the
//! debug test profile.

use super::lyap::{check_shape as check, symmetrise};
use super::{LtiError, Mat};

/// Dense LU kernels (LAPACK `dgetrf` / `dgetrs` structure, right-looking, panel width `NB`).
mod dense {
    use super::Mat;

    const NB: usize = 48;

    /// `P A = L U`; `piv[j]` is the row exchanged with row j at step j (LAPACK convention).
    pub(super) struct Lu {
        lu: Mat,
        piv: Vec<usize>,
    }

    /// Contiguous column tail `m[from.., j]` (column-major storage).
    fn col_tail_mut(s: &mut [f64], rows: usize, j: usize, from: usize) -> &mut [f64] {
        &mut s[j * rows + from..(j + 1) * rows]
    }

    impl Lu {
        /// Factorises a square matrix. `None` when a pivot is exactly zero or not finite.
        pub(super) fn new(mut a: Mat) -> Option<Self> {
            let n = a.nrows();
            assert_eq!(n, a.ncols(), "LU of a non-square matrix");
            let mut piv = vec![0; n];
            for k0 in (0..n).step_by(NB) {
                let e = (k0 + NB).min(n);
                // Unblocked factorisation of the panel A[k0.., k0..e].
                for j in k0..e {
                    let (mut p, mut best) = (j, -1.0f64);
                    for (i, v) in a.as_slice()[j * n + j..(j + 1) * n].iter().enumerate() {
                        if v.abs() > best {
                            best = v.abs();
                            p = j + i;
                        }
                    }
                    if !(best > 0.0 && best.is_finite()) {
                        return None;
                    }
                    piv[j] = p;
                    if p != j {
                        a.swap_rows(j, p);
                    }
                    let d = a[(j, j)];
                    let s = a.as_mut_slice();
                    for v in col_tail_mut(s, n, j, j + 1) {
                        *v /= d;
                    }
                    for c in j + 1..e {
                        let f = s[c * n + j];
                        if f != 0.0 {
                            let (left, right) = s.split_at_mut(c * n);
                            let lj = &left[j * n + j + 1..(j + 1) * n];
                            for (x, l) in right[j + 1..n].iter_mut().zip(lj) {
                                *x -= l * f;
                            }
                        }
                    }
                }
                if e < n {
                    // U12 = L11^-1 A12.
                    {
                        let s = a.as_mut_slice();
                        let (left, right) = s.split_at_mut(e * n);
                        for col in right.chunks_exact_mut(n) {
                            for j in k0..e {
                                let x = col[j];
                                if x != 0.0 {
                                    let l = &left[j * n + j + 1..j * n + e];
                                    for (v, lv) in col[j + 1..e].iter_mut().zip(l) {
                                        *v -= lv * x;
                                    }
                                }
                            }
                        }
                    }
                    // A22 -= L21 U12.
                    let l21 = a.view((e, k0), (n - e, e - k0)).clone_owned();
                    let u12 = a.view((k0, e), (e - k0, n - e)).clone_owned();
                    a.view_mut((e, e), (n - e, n - e))
                        .gemm(-1.0, &l21, &u12, 1.0);
                }
            }
            Some(Self { lu: a, piv })
        }

        /// `ln |det A|`.
        pub(super) fn ln_abs_det(&self) -> f64 {
            self.lu.diagonal().iter().map(|v| v.abs().ln()).sum()
        }

        /// Solves `A X = B` in place.
        pub(super) fn solve_mut(&self, b: &mut Mat) {
            let n = self.lu.nrows();
            assert_eq!(
                b.nrows(),
                n,
                "LU solve: right-hand side has the wrong row count"
            );
            for (j, &p) in self.piv.iter().enumerate() {
                if p != j {
                    b.swap_rows(j, p);
                }
            }
            let lu = &self.lu;
            // Forward substitution with unit lower L, block row by block row.
            for i0 in (0..n).step_by(NB) {
                let e = (i0 + NB).min(n);
                if i0 > 0 {
                    let (top, mut bot) = b.rows_range_pair_mut(0..i0, i0..e);
                    bot.gemm(-1.0, &lu.view((i0, 0), (e - i0, i0)), &top, 1.0);
                }
                let ls = lu.as_slice();
                for col in b.as_mut_slice().chunks_exact_mut(n) {
                    for j in i0..e {
                        let x = col[j];
                        if x != 0.0 {
                            let l = &ls[j * n + j + 1..j * n + e];
                            for (v, lv) in col[j + 1..e].iter_mut().zip(l) {
                                *v -= lv * x;
                            }
                        }
                    }
                }
            }
            // Back substitution with U, from the bottom block row.
            let starts: Vec<usize> = (0..n).step_by(NB).collect();
            for &i0 in starts.iter().rev() {
                let e = (i0 + NB).min(n);
                if e < n {
                    let (mut top, bot) = b.rows_range_pair_mut(i0..e, e..n);
                    top.gemm(-1.0, &lu.view((i0, e), (e - i0, n - e)), &bot, 1.0);
                }
                let us = lu.as_slice();
                for col in b.as_mut_slice().chunks_exact_mut(n) {
                    for j in (i0..e).rev() {
                        let x = col[j] / us[j * n + j];
                        col[j] = x;
                        if x != 0.0 {
                            let u = &us[j * n + i0..j * n + j];
                            for (v, uv) in col[i0..j].iter_mut().zip(u) {
                                *v -= uv * x;
                            }
                        }
                    }
                }
            }
        }

        /// `A^-1`.
        pub(super) fn inverse(&self) -> Mat {
            let n = self.lu.nrows();
            let mut x = Mat::identity(n, n);
            self.solve_mut(&mut x);
            x
        }
    }
}

use dense::Lu;

/// Largest number of sign-function or doubling steps before giving up.
const MAX_ITER: usize = 100;

/// 1-norm (largest absolute column sum).
fn norm1(m: &Mat) -> f64 {
    m.column_iter()
        .map(|c| c.iter().map(|v| v.abs()).sum::<f64>())
        .fold(0.0, f64::max)
}

fn check_symmetric(matrix: &'static str, m: &Mat) -> Result<(), LtiError> {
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
fn prepare(a: &Mat, b: &Mat, q: &Mat, r: &Mat) -> Result<Mat, LtiError> {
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

/// Solves `Ac^T E + E Ac + F = 0` for stable `Ac` by the scaled sign iteration on
/// `[[Ac, 0], [F, -Ac^T]]` (Benner & Quintana-Ortí 1999, §3). `Err` if `Ac` is not stable.
fn lyap_sign(ac: &Mat, f: &Mat) -> Result<Mat, LtiError> {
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

/// Solves `Ad^T E Ad - E + F = 0` for Schur-stable `Ad` by the squared Smith iteration
/// `S <- S + M^T S M`, `M <- M^2` (Smith 1968). `Err` if `Ad` is not Schur stable.
fn stein_smith(ad: &Mat, f: &Mat) -> Result<Mat, LtiError> {
    // After k steps S holds the first 2^k terms of sum (Ad^T)^j F Ad^j and M = Ad^(2^k); the rest
    // is M^T X M, negligible once ||M|| < 1e-9, which also proves rho(Ad) < 1.
    let (mut m, mut s) = (ad.clone(), f.clone());
    for _ in 0..64 {
        s += m.transpose() * &s * &m;
        m = &m * &m;
        let nm = norm1(&m).max(norm1(&m.transpose()));
        if !nm.is_finite() || s.iter().any(|v| !v.is_finite()) {
            break;
        }
        if nm < 1e-9 {
            symmetrise(&mut s);
            return Ok(s);
        }
    }
    Err(LtiError::Precondition(
        "discrete Riccati equation: the closed loop A - B K is not Schur stable; (A, B) is not \
         stabilisable or the symplectic pencil has eigenvalues on or near the unit circle"
            .to_string(),
    ))
}

/// The stable invariant subspace `[I; X]` of a 2n x 2n Hamiltonian `H`, given `W = J H`
/// (symmetric), by the scaled sign iteration (Byers 1987) and the least-squares formula for X.
/// `context` names the equation in error messages.
fn stable_graph(mut w: Mat, n: usize, context: &str) -> Result<Mat, LtiError> {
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
    use crate::lti::lyap::tests::SplitMix;
    use crate::lti::lyap::RealSchur;
    use nalgebra::dmatrix;

    fn spectral_abscissa(a: &Mat) -> f64 {
        RealSchur::new(a, "test")
            .unwrap()
            .eigenvalues()
            .iter()
            .map(|l| l.re)
            .fold(f64::MIN, f64::max)
    }

    #[test]
    fn blocked_lu_matches_nalgebra() {
        let mut rng = SplitMix(3);
        for n in [1, 7, 48, 49, 130] {
            let a = rng.matrix(n, n);
            let lu = Lu::new(a.clone()).unwrap();
            let inv = lu.inverse();
            let err = (&a * &inv - Mat::identity(n, n)).norm();
            assert!(err < 1e-10, "n = {n}: ||A inv(A) - I|| = {err}");
            // ln|det| against nalgebra's determinant (independent LU).
            let det = a.clone().determinant();
            assert!((lu.ln_abs_det() - det.abs().ln()).abs() < 1e-9, "n = {n}");
        }
        assert!(Lu::new(Mat::zeros(3, 3)).is_none());
    }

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

    /// Random problems n = 10, 80, 200 with unstable A (half its eigenvalues in the right half
    /// plane): residual below 1e-10 relative and a stable closed loop (issue 2).
    #[test]
    fn random_care_and_dare() {
        let mut rng = SplitMix(0xC0FFEE);
        for n in [10, 80, 200] {
            let m = n / 5 + 1;
            let a = rng.matrix(n, n) / (n as f64).sqrt();
            let b = rng.matrix(n, m);
            let c = rng.matrix(n / 2, n);
            let q = c.transpose() * &c + Mat::identity(n, n) * 0.1;
            let r = Mat::identity(m, m) + Mat::from_diagonal_element(m, m, 0.5);
            let t0 = std::time::Instant::now();
            let (k, x) = lqr(&a, &b, &q, &r).unwrap();
            let dt = t0.elapsed();
            let res = care_residual(&a, &b, &q, &r, &x);
            eprintln!(
                "care n = {n}: {dt:?}, relative residual {res:.2e}, ||X||_F = {:.3e}",
                x.norm()
            );
            assert!(res < 1e-10, "care n = {n}: residual {res}");
            assert!(spectral_abscissa(&(&a - &b * &k)) < 0.0);
            // Discrete: scale A to spectral radius 1.3 (unstable).
            let ad = &a * (1.3 / spectral_radius(&a));
            let t0 = std::time::Instant::now();
            let (kd, xd) = dlqr(&ad, &b, &q, &r).unwrap();
            let dt = t0.elapsed();
            let res = dare_residual(&ad, &b, &q, &r, &xd);
            eprintln!("dare n = {n}: {dt:?}, relative residual {res:.2e}");
            assert!(res < 1e-10, "dare n = {n}: residual {res}");
            assert!(spectral_radius(&(&ad - &b * &kd)) < 1.0);
        }
    }

    /// No stabilising solution: an unstable mode that B cannot reach, and a Hamiltonian with
    /// eigenvalues on the imaginary axis (undamped oscillator with Q = 0).
    #[test]
    fn unsolvable_problems_are_errors() {
        let a = dmatrix![1.0, 0.0; 0.0, -1.0];
        let b = dmatrix![0.0; 1.0];
        let e = care(&a, &b, &Mat::identity(2, 2), &dmatrix![1.0]).unwrap_err();
        assert!(
            matches!(e, LtiError::Precondition(_) | LtiError::NotConverged { .. }),
            "{e}"
        );
        let ad = dmatrix![1.5, 0.0; 0.0, 0.5];
        assert!(dare(&ad, &b, &Mat::identity(2, 2), &dmatrix![1.0]).is_err());
        let osc = dmatrix![0.0, 1.0; -1.0, 0.0];
        let e = care(&osc, &b, &Mat::zeros(2, 2), &dmatrix![1.0]).unwrap_err();
        assert!(
            matches!(e, LtiError::Precondition(_) | LtiError::NotConverged { .. }),
            "{e}"
        );
        let e = care(&a, &b, &Mat::identity(2, 2), &dmatrix![-1.0]).unwrap_err();
        assert!(e.to_string().contains("positive definite"), "{e}");
        let e = care(&a, &b, &dmatrix![1.0, 2.0; 0.0, 1.0], &dmatrix![1.0]).unwrap_err();
        assert!(e.to_string().contains("Q must be symmetric"), "{e}");
    }
}
