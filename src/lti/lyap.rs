//! Sylvester and Lyapunov matrix equations by the Bartels–Stewart method, and system Gramians.
//!
//! * [`sylvester`]: `A X + X B = C`. R. H. Bartels and G. W. Stewart, "Solution of the matrix
//!   equation AX + XB = C", Comm. ACM 15(9):820–826, 1972 (Algorithm 432): both coefficients are
//!   reduced to real Schur form, `A = U T U^T`, `B = V S V^T`, the transformed equation
//!   `T Y + Y S = U^T C V` is solved by back substitution over the 1x1 and 2x2 diagonal blocks of the
//!   quasi-triangular factors (each block pair is a Kronecker system of order at most 4), and
//!   `X = U Y V^T`.
//! * [`lyap`]: `A X + X A^T + Q = 0`, the same method with one Schur form (Bartels & Stewart 1972).
//!   `T^T` is lower quasi-triangular; reversing the order of rows and columns (`P T^T P`, `P` the
//!   exchange matrix) makes it upper quasi-triangular again, so the same kernel serves.
//! * [`dlyap`]: `A X A^T - X + Q = 0` (Stein equation). G. Kitagawa, "An algorithm for solving the
//!   matrix equation X = F X F' + S", Int. J. Control 25(5):745–753, 1977, and A. Y. Barraud,
//!   "A numerical algorithm to solve A^T X A - X = Q", IEEE Trans. Autom. Control 22(5):883–885,
//!   1977: with `A = U T U^T`, `T Y T^T - Y = -U^T Q U` is solved block column by block column from
//!   the bottom-right corner.
//! * [`gramians`]: controllability and observability Gramians of a stable system, continuous
//!   (`A Wc + Wc A^T + B B^T = 0`, `A^T Wo + Wo A + C^T C = 0`) or discrete
//!   (`A Wc A^T - Wc + B B^T = 0`, `A^T Wo A - Wo + C^T C = 0`), sharing one Schur form of `A`.
//!
//! The real Schur form is the crate's one ([`super::schur::RealSchur`], LAPACK `dlahqr`); its 2x2
//! blocks carry complex-conjugate eigenvalue pairs. Residual helpers report the relative residual
//! `||R||_F / (||A||_F ||X||_F + ||Q||_F)` (see each function for its exact denominator).

use super::schur::RealSchur;
use super::{LtiError, Mat, StateSpace, TimeDomain};

/// Diagonal blocks `(start, size)` of an upper quasi-triangular matrix.
pub(crate) fn blocks(t: &Mat) -> Vec<(usize, usize)> {
    let n = t.nrows();
    let mut out = Vec::with_capacity(n);
    let mut k = 0;
    while k < n {
        if k + 1 < n && t[(k + 1, k)] != 0.0 {
            out.push((k, 2));
            k += 2;
        } else {
            out.push((k, 1));
            k += 1;
        }
    }
    out
}

/// Entries `from..` of column `j` as a contiguous slice (column-major storage).
fn col_tail(m: &Mat, j: usize, from: usize) -> &[f64] {
    let r = m.nrows();
    &m.as_slice()[j * r + from..(j + 1) * r]
}

/// Solves the dense system `K x = r` of order `m <= 4` by Gaussian elimination with complete
/// pivoting. `None` if a pivot vanishes relative to the largest entry of `K`.
fn small_solve(k: &mut [[f64; 4]; 4], r: &mut [f64; 4], m: usize) -> Option<[f64; 4]> {
    let scale = (0..m)
        .flat_map(|i| (0..m).map(move |j| (i, j)))
        .fold(0.0f64, |s, (i, j)| s.max(k[i][j].abs()));
    let mut perm = [0usize, 1, 2, 3];
    for p in 0..m {
        // Complete pivoting: the largest remaining entry.
        let (mut pi, mut pj, mut best) = (p, p, -1.0);
        for (i, row) in k.iter().enumerate().take(m).skip(p) {
            for (j, v) in row.iter().enumerate().take(m).skip(p) {
                if v.abs() > best {
                    best = v.abs();
                    pi = i;
                    pj = j;
                }
            }
        }
        let usable = best > 4.0 * f64::EPSILON * scale && best > 0.0;
        if !usable {
            return None;
        }
        k.swap(p, pi);
        r.swap(p, pi);
        if pj != p {
            for row in k.iter_mut() {
                row.swap(p, pj);
            }
            perm.swap(p, pj);
        }
        let kp = k[p];
        for i in p + 1..m {
            let f = k[i][p] / kp[p];
            if f != 0.0 {
                for (x, y) in k[i][p..m].iter_mut().zip(&kp[p..m]) {
                    *x -= f * y;
                }
                r[i] -= f * r[p];
            }
        }
    }
    let mut y = [0.0; 4];
    for i in (0..m).rev() {
        let mut v = r[i];
        for j in i + 1..m {
            v -= k[i][j] * y[j];
        }
        y[i] = v / k[i][i];
    }
    let mut x = [0.0; 4];
    for i in 0..m {
        x[perm[i]] = y[i];
    }
    Some(x)
}

/// Solves `T Y + Y S = F` for upper quasi-triangular `T` (m x m) and `S` (n x n): Bartels & Stewart
/// (1972) back substitution, block column by block column of `S` from the left, block row by block
/// row of `T` from the bottom.
fn quasi_sylvester(t: &Mat, s: &Mat, mut f: Mat, what: &'static str) -> Result<Mat, LtiError> {
    let (m, n) = f.shape();
    let bt = blocks(t);
    let bs = blocks(s);
    // Row i of T as a contiguous column of its transpose.
    let tt = t.transpose();
    let mut y = Mat::zeros(m, n);
    for &(j0, q) in &bs {
        for &(i0, p) in bt.iter().rev() {
            let mut rhs = [0.0; 4];
            for jj in 0..q {
                let ycol = col_tail(&y, j0 + jj, i0 + p);
                for ii in 0..p {
                    let trow = col_tail(&tt, i0 + ii, i0 + p);
                    let dot: f64 = trow.iter().zip(ycol).map(|(a, b)| a * b).sum();
                    rhs[ii + p * jj] = f[(i0 + ii, j0 + jj)] - dot;
                }
            }
            // K = I_q (x) T_ii + S_jj^T (x) I_p acting on vec(Y_ij) (column-major).
            let mut k = [[0.0; 4]; 4];
            for jj in 0..q {
                for ii in 0..p {
                    let row = ii + p * jj;
                    for kk in 0..p {
                        k[row][kk + p * jj] += t[(i0 + ii, i0 + kk)];
                    }
                    for l in 0..q {
                        k[row][ii + p * l] += s[(j0 + l, j0 + jj)];
                    }
                }
            }
            let sol = small_solve(&mut k, &mut rhs, p * q).ok_or(LtiError::Singular(what))?;
            for jj in 0..q {
                for ii in 0..p {
                    y[(i0 + ii, j0 + jj)] = sol[ii + p * jj];
                }
            }
        }
        // F[:, c] -= Y[:, J] S[J, c] for the columns right of the block.
        for c in j0 + q..n {
            for jj in 0..q {
                let sv = s[(j0 + jj, c)];
                if sv != 0.0 {
                    let (yc, mut fc) = (y.column(j0 + jj), f.column_mut(c));
                    fc.axpy(-sv, &yc, 1.0);
                }
            }
        }
    }
    Ok(y)
}

/// Solves `T Y T^T - Y = F` for upper quasi-triangular `T` (n x n): Kitagawa (1977) / Barraud
/// (1977) back substitution from the bottom-right block.
fn quasi_stein(t: &Mat, f: &Mat, what: &'static str) -> Result<Mat, LtiError> {
    let n = t.nrows();
    let bt = blocks(t);
    let tt = t.transpose();
    let mut y = Mat::zeros(n, n);
    for &(j0, q) in bt.iter().rev() {
        // Z = Y[:, >J] T[J, >J]^T, later plus Y[:, J] T_JJ^T for the rows already solved.
        let mut z = Mat::zeros(n, q);
        for jj in 0..q {
            for l in j0 + q..n {
                let tv = t[(j0 + jj, l)];
                if tv != 0.0 {
                    let (yl, mut zc) = (y.column(l), z.column_mut(jj));
                    zc.axpy(tv, &yl, 1.0);
                }
            }
        }
        for &(i0, p) in bt.iter().rev() {
            // rhs = F_IJ - sum_{k >= i0} T[I, k] Z[k, :]
            let mut rhs = [0.0; 4];
            for jj in 0..q {
                let zcol = col_tail(&z, jj, i0);
                for ii in 0..p {
                    let trow = col_tail(&tt, i0 + ii, i0);
                    let dot: f64 = trow.iter().zip(zcol).map(|(a, b)| a * b).sum();
                    rhs[ii + p * jj] = f[(i0 + ii, j0 + jj)] - dot;
                }
            }
            // K = T_JJ (x) T_II - I acting on vec(Y_IJ).
            let mut k = [[0.0; 4]; 4];
            for jj in 0..q {
                for ii in 0..p {
                    let row = ii + p * jj;
                    for l in 0..q {
                        for kk in 0..p {
                            k[row][kk + p * l] = t[(j0 + jj, j0 + l)] * t[(i0 + ii, i0 + kk)];
                        }
                    }
                    k[row][row] -= 1.0;
                }
            }
            let sol = small_solve(&mut k, &mut rhs, p * q).ok_or(LtiError::Singular(what))?;
            for jj in 0..q {
                for ii in 0..p {
                    y[(i0 + ii, j0 + jj)] = sol[ii + p * jj];
                }
            }
            // Z[I, :] += Y_IJ T_JJ^T
            for ii in 0..p {
                for jj in 0..q {
                    let mut v = 0.0;
                    for l in 0..q {
                        v += sol[ii + p * l] * t[(j0 + jj, j0 + l)];
                    }
                    z[(i0 + ii, jj)] += v;
                }
            }
        }
    }
    Ok(y)
}

/// `P M P`, `M P` or `P M` with `P` the exchange (reversal) matrix.
fn flip_rows(m: &Mat) -> Mat {
    let r = m.nrows();
    Mat::from_fn(r, m.ncols(), |i, j| m[(r - 1 - i, j)])
}
fn flip_cols(m: &Mat) -> Mat {
    let c = m.ncols();
    Mat::from_fn(m.nrows(), c, |i, j| m[(i, c - 1 - j)])
}
/// `P T^T P`: upper quasi-triangular when T is.
fn flip_transpose(t: &Mat) -> Mat {
    let n = t.nrows();
    Mat::from_fn(n, n, |i, j| t[(n - 1 - j, n - 1 - i)])
}

/// Whether `q` is symmetric to a few ulps of its norm.
fn is_symmetric(q: &Mat) -> bool {
    let tol = 64.0 * f64::EPSILON * q.norm();
    (0..q.nrows()).all(|i| (0..i).all(|j| (q[(i, j)] - q[(j, i)]).abs() <= tol))
}

/// Makes `x` exactly symmetric: `(x + x^T) / 2`.
pub(super) fn symmetrise(x: &mut Mat) {
    let n = x.nrows();
    for i in 0..n {
        for j in 0..i {
            let v = 0.5 * (x[(i, j)] + x[(j, i)]);
            x[(i, j)] = v;
            x[(j, i)] = v;
        }
    }
}

/// Checks the shape and finiteness of an input matrix; the error names it.
pub(super) fn check_shape(
    matrix: &'static str,
    m: &Mat,
    rows: usize,
    cols: usize,
) -> Result<(), LtiError> {
    if m.shape() != (rows, cols) {
        return Err(LtiError::Dimension {
            matrix,
            expected: (rows, cols),
            got: m.shape(),
        });
    }
    if let Some(pos) = m.iter().position(|v| !v.is_finite()) {
        return Err(LtiError::NonFinite {
            matrix,
            row: pos % rows.max(1),
            col: pos / rows.max(1),
        });
    }
    Ok(())
}

/// Solves `A X + X A^T + Q = 0` (or `A^T X + X A + Q = 0` when `transpose`) given `A = U T U^T`.
pub(crate) fn lyap_schur(sch: &RealSchur, q: &Mat, transpose: bool) -> Result<Mat, LtiError> {
    const WHAT: &str = "Lyapunov equation: A has eigenvalues with lambda_i + lambda_j = 0";
    let f = -(sch.u.transpose() * q * &sch.u);
    let s = flip_transpose(&sch.t);
    let y = if transpose {
        // T^T Y + Y T = F  <=>  S (P Y) + (P Y) T = P F,  S = P T^T P.
        flip_rows(&quasi_sylvester(&s, &sch.t, flip_rows(&f), WHAT)?)
    } else {
        // T Y + Y T^T = F  <=>  T (Y P) + (Y P) S = F P.
        flip_cols(&quasi_sylvester(&sch.t, &s, flip_cols(&f), WHAT)?)
    };
    let mut x = &sch.u * y * sch.u.transpose();
    if is_symmetric(q) {
        symmetrise(&mut x);
    }
    Ok(x)
}

/// Solves `A X A^T - X + Q = 0` (or `A^T X A - X + Q = 0` when `transpose`) given `A = U T U^T`.
pub(crate) fn dlyap_schur(sch: &RealSchur, q: &Mat, transpose: bool) -> Result<Mat, LtiError> {
    const WHAT: &str = "discrete Lyapunov equation: A has eigenvalues with lambda_i lambda_j = 1";
    let f = -(sch.u.transpose() * q * &sch.u);
    let y = if transpose {
        // T^T Y T - Y = F  <=>  S (P Y P) S^T - P Y P = P F P,  S = P T^T P.
        let s = flip_transpose(&sch.t);
        flip_rows(&flip_cols(&quasi_stein(
            &s,
            &flip_rows(&flip_cols(&f)),
            WHAT,
        )?))
    } else {
        quasi_stein(&sch.t, &f, WHAT)?
    };
    let mut x = &sch.u * y * sch.u.transpose();
    if is_symmetric(q) {
        symmetrise(&mut x);
    }
    Ok(x)
}

/// Solves the continuous Lyapunov equation `A X + X A^T + Q = 0` (Bartels–Stewart).
///
/// `A` and `Q` are n x n. The solution exists and is unique when no two eigenvalues of `A` sum to
/// zero (always for stable `A`); otherwise `Err(Singular)`. When `Q` is symmetric, `X` is returned
/// exactly symmetric.
pub fn lyap(a: &Mat, q: &Mat) -> Result<Mat, LtiError> {
    let n = a.nrows();
    check_shape("A", a, n, n)?;
    check_shape("Q", q, n, n)?;
    let sch = RealSchur::new(a, "real Schur form of A")?;
    lyap_schur(&sch, q, false)
}

/// Solves the discrete Lyapunov (Stein) equation `A X A^T - X + Q = 0` (Kitagawa / Barraud).
///
/// `A` and `Q` are n x n. The solution exists and is unique when no product of two eigenvalues of
/// `A` equals one (always for Schur-stable `A`); otherwise `Err(Singular)`. When `Q` is symmetric,
/// `X` is returned exactly symmetric.
pub fn dlyap(a: &Mat, q: &Mat) -> Result<Mat, LtiError> {
    let n = a.nrows();
    check_shape("A", a, n, n)?;
    check_shape("Q", q, n, n)?;
    let sch = RealSchur::new(a, "real Schur form of A")?;
    dlyap_schur(&sch, q, false)
}

/// Solves the Sylvester equation `A X + X B = C` (Bartels–Stewart).
///
/// `A` is m x m, `B` is n x n, `C` and `X` are m x n. Unique solution when `A` and `-B` share no
/// eigenvalue; otherwise `Err(Singular)`.
pub fn sylvester(a: &Mat, b: &Mat, c: &Mat) -> Result<Mat, LtiError> {
    let (m, n) = (a.nrows(), b.nrows());
    check_shape("A", a, m, m)?;
    check_shape("B", b, n, n)?;
    check_shape("C", c, m, n)?;
    let sa = RealSchur::new(a, "real Schur form of A")?;
    let sb = RealSchur::new(b, "real Schur form of B")?;
    let f = sa.u.transpose() * c * &sb.u;
    let y = quasi_sylvester(
        &sa.t,
        &sb.t,
        f,
        "Sylvester equation: A and -B have a common eigenvalue",
    )?;
    Ok(&sa.u * y * sb.u.transpose())
}

/// Relative residual of `A X + X A^T + Q = 0`: `||A X + X A^T + Q||_F / (||A||_F ||X||_F + ||Q||_F)`.
pub fn lyap_residual(a: &Mat, q: &Mat, x: &Mat) -> f64 {
    let r = a * x + x * a.transpose() + q;
    r.norm() / (a.norm() * x.norm() + q.norm())
}

/// Relative residual of `A X A^T - X + Q = 0`:
/// `||A X A^T - X + Q||_F / (||A||_F^2 ||X||_F + ||X||_F + ||Q||_F)`.
pub fn dlyap_residual(a: &Mat, q: &Mat, x: &Mat) -> f64 {
    let r = a * x * a.transpose() - x + q;
    let na = a.norm();
    r.norm() / ((na * na + 1.0) * x.norm() + q.norm())
}

/// Relative residual of `A X + X B = C`: `||A X + X B - C||_F / ((||A||_F + ||B||_F) ||X||_F + ||C||_F)`.
pub fn sylvester_residual(a: &Mat, b: &Mat, c: &Mat, x: &Mat) -> f64 {
    let r = a * x + x * b - c;
    r.norm() / ((a.norm() + b.norm()) * x.norm() + c.norm())
}

/// Controllability and observability Gramians `(Wc, Wo)` of a stable system.
///
/// Continuous time: `A Wc + Wc A^T + B B^T = 0` and `A^T Wo + Wo A + C^T C = 0`; discrete time:
/// `A Wc A^T - Wc + B B^T = 0` and `A^T Wo A - Wo + C^T C = 0`. Units: `Wc` in (state unit)^2
/// (input unit)^-2 s in continuous time ((state unit)^2 (input unit)^-2 per sample in discrete
/// time), `Wo` likewise with outputs. `Err(Precondition)` unless every eigenvalue of `A` has a
/// negative real part (continuous) or lies strictly inside the unit circle (discrete).
pub fn gramians<T: TimeDomain>(sys: &StateSpace<T>) -> Result<(Mat, Mat), LtiError> {
    let a = sys.a();
    let sch = RealSchur::new(a, "real Schur form of A (Gramians)")?;
    let eig = sch.eigenvalues();
    let discrete = sys.time().sample_time().is_some();
    if discrete {
        if let Some(l) = eig.iter().find(|l| l.norm() >= 1.0) {
            return Err(LtiError::Precondition(format!(
                "Gramians need a stable discrete system, but A has the eigenvalue {} {:+}i with |lambda| = {} >= 1",
                l.re,
                l.im,
                l.norm()
            )));
        }
    } else if let Some(l) = eig.iter().find(|l| l.re >= 0.0) {
        return Err(LtiError::Precondition(format!(
            "Gramians need a stable continuous system, but A has the eigenvalue {} {:+}i with a non-negative real part",
            l.re, l.im
        )));
    }
    let bb = sys.b() * sys.b().transpose();
    let cc = sys.c().transpose() * sys.c();
    if discrete {
        Ok((
            dlyap_schur(&sch, &bb, false)?,
            dlyap_schur(&sch, &cc, true)?,
        ))
    } else {
        Ok((lyap_schur(&sch, &bb, false)?, lyap_schur(&sch, &cc, true)?))
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use crate::lti::{Continuous, Discrete};
    use nalgebra::dmatrix;

    pub(crate) use crate::rng::SplitMix;

    /// A random matrix with every eigenvalue real part below -`margin`: a dense random matrix with
    /// entries of size 1/sqrt(n) (spectral radius about 0.6 by the circular law) shifted left by its
    /// spectral abscissa plus `margin`.
    pub(crate) fn random_stable(rng: &mut SplitMix, n: usize, margin: f64) -> Mat {
        let m = rng.matrix(n, n) / (n as f64).sqrt();
        let abscissa = RealSchur::new(&m, "test")
            .unwrap()
            .eigenvalues()
            .iter()
            .map(|l| l.re)
            .fold(f64::MIN, f64::max);
        m - Mat::identity(n, n) * (abscissa + margin)
    }

    /// A random matrix with spectral radius `rho`.
    pub(crate) fn random_schur_stable(rng: &mut SplitMix, n: usize, rho: f64) -> Mat {
        let m = rng.matrix(n, n);
        let r = RealSchur::new(&m, "test")
            .unwrap()
            .eigenvalues()
            .iter()
            .map(|l| l.norm())
            .fold(0.0, f64::max);
        m * (rho / r)
    }

    fn spd(rng: &mut SplitMix, n: usize) -> Mat {
        let m = rng.matrix(n, n);
        &m * m.transpose() + Mat::identity(n, n)
    }

    /// Scalar closed form: 2 a x + q = 0 gives x = -q / (2 a) (elementary algebra).
    #[test]
    fn scalar_lyap_closed_form() {
        let x = lyap(&dmatrix![-3.0], &dmatrix![2.0]).unwrap();
        assert!((x[(0, 0)] - 2.0 / 6.0).abs() < 1e-15);
        // Discrete: a^2 x - x + q = 0 gives x = q / (1 - a^2).
        let x = dlyap(&dmatrix![0.5], &dmatrix![3.0]).unwrap();
        assert!((x[(0, 0)] - 3.0 / 0.75).abs() < 1e-14);
        // Sylvester: a x + x b = c gives x = c / (a + b).
        let x = sylvester(&dmatrix![2.0], &dmatrix![5.0], &dmatrix![14.0]).unwrap();
        assert!((x[(0, 0)] - 2.0).abs() < 1e-15);
    }

    /// Companion form A = [[0, 1], [-a0, -a1]], Q = B B^T with B = [0; 1]: the controllability
    /// Gramian is diag(1 / (2 a0 a1), 1 / (2 a1)) (hand derivation: the (1,1) entry of
    /// A X + X A^T gives x12 = 0, the (1,2) entry x22 = a0 x11, the (2,2) entry x22 = 1 / (2 a1)).
    /// a1 = 0.5 gives complex eigenvalues, so the Schur form has a 2x2 block.
    #[test]
    fn companion_lyap_closed_form() {
        for (a0, a1) in [(2.0, 3.0), (2.0, 0.5)] {
            let a = dmatrix![0.0, 1.0; -a0, -a1];
            let q = dmatrix![0.0, 0.0; 0.0, 1.0];
            let x = lyap(&a, &q).unwrap();
            let want = dmatrix![1.0 / (2.0 * a0 * a1), 0.0; 0.0, 1.0 / (2.0 * a1)];
            assert!((&x - &want).norm() < 1e-14, "{x} vs {want}");
        }
        // A = [[-s, w], [-w, -s]] has A + A^T = -2 s I, so Q = I gives X = I / (2 s).
        let (s, w) = (0.3, 2.0);
        let x = lyap(&dmatrix![-s, w; -w, -s], &Mat::identity(2, 2)).unwrap();
        assert!((&x - Mat::identity(2, 2) / (2.0 * s)).norm() < 1e-14);
        // Discrete: A = r R(theta) has A A^T = r^2 I, so Q = I gives X = I / (1 - r^2).
        let (r, th) = (0.8f64, 0.7f64);
        let a = dmatrix![r * th.cos(), -r * th.sin(); r * th.sin(), r * th.cos()];
        let x = dlyap(&a, &Mat::identity(2, 2)).unwrap();
        assert!(
            (&x - Mat::identity(2, 2) / (1.0 - r * r)).norm() < 1e-13,
            "{x}"
        );
    }

    /// Diagonal A = diag(a_i), B = diag(b_j): x_ij = c_ij / (a_i + b_j) (elementwise closed form).
    #[test]
    fn diagonal_sylvester_closed_form() {
        let a = Mat::from_diagonal(&nalgebra::dvector![1.0, 2.0, -4.0]);
        let b = Mat::from_diagonal(&nalgebra::dvector![0.5, 3.0]);
        let c = dmatrix![1.0, 2.0; 3.0, 4.0; 5.0, 6.0];
        let x = sylvester(&a, &b, &c).unwrap();
        for i in 0..3 {
            for j in 0..2 {
                assert!((x[(i, j)] - c[(i, j)] / (a[(i, i)] + b[(j, j)])).abs() < 1e-15);
            }
        }
        // A and -B share the eigenvalue 2: no unique solution.
        let e = sylvester(&dmatrix![2.0], &dmatrix![-2.0], &dmatrix![1.0]).unwrap_err();
        assert!(matches!(e, LtiError::Singular(_)), "{e}");
    }

    /// Random stable problems of size 10, 80, 200: residuals at 1e-10 relative (issue 2).
    #[test]
    fn random_lyap_and_dlyap_residuals() {
        let mut rng = SplitMix(0x1a2b_3c4d);
        for n in [10, 80, 200] {
            let a = random_stable(&mut rng, n, 0.1);
            let q = spd(&mut rng, n);
            let x = lyap(&a, &q).unwrap();
            let r = lyap_residual(&a, &q, &x);
            assert!(r < 1e-10, "lyap n = {n}: residual {r}");
            assert_eq!(x, x.transpose());
            let ad = random_schur_stable(&mut rng, n, 0.95);
            let xd = dlyap(&ad, &q).unwrap();
            let r = dlyap_residual(&ad, &q, &xd);
            assert!(r < 1e-10, "dlyap n = {n}: residual {r}");
            // Transposed equations through the shared Schur form.
            let sch = RealSchur::new(&a, "test").unwrap();
            let xt = lyap_schur(&sch, &q, true).unwrap();
            assert!(lyap_residual(&a.transpose(), &q, &xt) < 1e-10);
            let sch = RealSchur::new(&ad, "test").unwrap();
            let xt = dlyap_schur(&sch, &q, true).unwrap();
            assert!(dlyap_residual(&ad.transpose(), &q, &xt) < 1e-10);
        }
    }

    #[test]
    fn random_sylvester_residuals() {
        let mut rng = SplitMix(77);
        for n in [10, 80, 200] {
            let a = random_stable(&mut rng, n, 0.1);
            let b = random_stable(&mut rng, n / 2 + 1, 0.1);
            let c = rng.matrix(n, n / 2 + 1);
            let x = sylvester(&a, &b, &c).unwrap();
            let r = sylvester_residual(&a, &b, &c, &x);
            assert!(r < 1e-10, "sylvester n = {n}: residual {r}");
        }
    }

    /// A = -diag(l_i), B = C^T = ones: Wc = Wo = Cauchy matrix 1 / (l_i + l_j) (closed form of
    /// the integral of exp(-l_i t) exp(-l_j t)). Discrete b/(z - a): Wc = b^2 / (1 - a^2) (geometric
    /// series sum of a^(2k) b^2).
    #[test]
    fn gramians_of_known_systems() {
        let l = [0.5, 1.0, 2.0, 7.0];
        let a = -Mat::from_diagonal(&nalgebra::DVector::from_row_slice(&l));
        let sys = StateSpace::new(
            a,
            Mat::from_element(4, 1, 1.0),
            Mat::from_element(1, 4, 1.0),
            Mat::zeros(1, 1),
            Continuous,
        )
        .unwrap();
        let (wc, wo) = gramians(&sys).unwrap();
        for i in 0..4 {
            for j in 0..4 {
                let want = 1.0 / (l[i] + l[j]);
                assert!((wc[(i, j)] - want).abs() < 1e-14 && (wo[(i, j)] - want).abs() < 1e-14);
            }
        }
        let (a, b, c) = (-0.6, 2.0, 3.0);
        let sys = StateSpace::new(
            dmatrix![a],
            dmatrix![b],
            dmatrix![c],
            dmatrix![0.0],
            Discrete { dt: 0.1 },
        )
        .unwrap();
        let (wc, wo) = gramians(&sys).unwrap();
        assert!((wc[(0, 0)] - b * b / (1.0 - a * a)).abs() < 1e-13);
        assert!((wo[(0, 0)] - c * c / (1.0 - a * a)).abs() < 1e-13);
        // Random stable continuous and discrete systems: each Gramian satisfies its own equation.
        let mut rng = SplitMix(5);
        let a = random_stable(&mut rng, 30, 0.05);
        let (b, c) = (rng.matrix(30, 3), rng.matrix(2, 30));
        let sys = StateSpace::new(
            a.clone(),
            b.clone(),
            c.clone(),
            Mat::zeros(2, 3),
            Continuous,
        )
        .unwrap();
        let (wc, wo) = gramians(&sys).unwrap();
        assert!(lyap_residual(&a, &(&b * b.transpose()), &wc) < 1e-12);
        assert!(lyap_residual(&a.transpose(), &(c.transpose() * &c), &wo) < 1e-12);
        let ad = random_schur_stable(&mut rng, 30, 0.9);
        let sys = StateSpace::new(
            ad.clone(),
            b.clone(),
            c.clone(),
            Mat::zeros(2, 3),
            Discrete { dt: 0.01 },
        )
        .unwrap();
        let (wc, wo) = gramians(&sys).unwrap();
        assert!(dlyap_residual(&ad, &(&b * b.transpose()), &wc) < 1e-12);
        assert!(dlyap_residual(&ad.transpose(), &(c.transpose() * &c), &wo) < 1e-12);
    }

    #[test]
    fn gramians_refuse_unstable_systems_and_bad_shapes() {
        let sys = StateSpace::new(
            dmatrix![0.1],
            dmatrix![1.0],
            dmatrix![1.0],
            dmatrix![0.0],
            Continuous,
        )
        .unwrap();
        assert!(matches!(gramians(&sys), Err(LtiError::Precondition(_))));
        let sys = StateSpace::new(
            dmatrix![-1.2],
            dmatrix![1.0],
            dmatrix![1.0],
            dmatrix![0.0],
            Discrete { dt: 1.0 },
        )
        .unwrap();
        assert!(matches!(gramians(&sys), Err(LtiError::Precondition(_))));
        let e = lyap(&Mat::zeros(2, 2), &Mat::zeros(3, 3)).unwrap_err();
        assert!(e.to_string().contains('Q'), "{e}");
        let e = lyap(&Mat::zeros(2, 3), &Mat::zeros(2, 2)).unwrap_err();
        assert!(e.to_string().contains('A'), "{e}");
    }
}
