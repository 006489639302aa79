//! Small linear-algebra helpers shared across the crate: Parlett–Reinsch balancing, the
//! eigenvalues of a real matrix, a one-sided Jacobi SVD, the spectral radius of a matrix and the
//! factor `L` of a symmetric positive semidefinite `W = L L^T` (one copy each for `lti`, the engine
//! and the syntheses). They sit below every other `lti` module so that those never need each other
//! for them (`discretize` and `freq` share the first two, `bdschur`, `reduce` and `weighted` the SVD).

use super::{LtiError, Mat};
use nalgebra::{Complex, DMatrix};

type C64 = Complex<f64>;

/// Diagonal balancing by powers of 2: returns `(D^-1 A D, d)` with `D = diag(d)`.
///
/// Parlett–Reinsch iteration as in LAPACK `dgebal` (job 'S', scaling only, no permutation) and
/// EISPACK `balanc`: for each index the row and column 1-norms (off the diagonal) are brought within
/// a factor 2 of each other, and a scaling is kept only if it lowers their sum by at least 5 %.
/// Rows or columns that are zero off the diagonal are left alone. Every `d_i` is an integer power of
/// 2, so the similarity is exact in floating point (barring underflow).
///
/// # Panics
/// If `a` is not square.
#[track_caller]
pub fn balance(a: &Mat) -> (Mat, Vec<f64>) {
    assert!(
        a.is_square(),
        "balance: matrix must be square, is {}x{}",
        a.nrows(),
        a.ncols()
    );
    const RADIX: f64 = 2.0;
    const SQRDX: f64 = RADIX * RADIX;
    const MAX_SWEEPS: usize = 200;
    let n = a.nrows();
    let mut b = a.clone();
    let mut d = vec![1.0; n];
    for _ in 0..MAX_SWEEPS {
        let mut done = true;
        for i in 0..n {
            let mut c = 0.0;
            let mut r = 0.0;
            for j in 0..n {
                if j != i {
                    c += b[(j, i)].abs();
                    r += b[(i, j)].abs();
                }
            }
            if c == 0.0 || r == 0.0 || !c.is_finite() || !r.is_finite() {
                continue;
            }
            let s = c + r;
            let mut f = 1.0;
            let g = r / RADIX;
            while c < g {
                f *= RADIX;
                c *= SQRDX;
            }
            let g = r * RADIX;
            while c > g {
                f /= RADIX;
                c /= SQRDX;
            }
            if (c + r) / f < 0.95 * s {
                done = false;
                d[i] *= f;
                let g = 1.0 / f;
                for j in 0..n {
                    b[(i, j)] *= g;
                }
                for j in 0..n {
                    b[(j, i)] *= f;
                }
            }
        }
        if done {
            break;
        }
    }
    (b, d)
}

/// Eigenvalues of a real square matrix (unsorted), via balancing and the real Schur form; falls back
/// to looser deflation tolerances and then to the complex Schur form if the QR iteration stalls.
pub fn eigenvalues(a: &Mat) -> Result<Vec<C64>, LtiError> {
    let n = a.nrows();
    assert!(
        a.is_square(),
        "eigenvalues: matrix must be square, is {}x{}",
        n,
        a.ncols()
    );
    if n == 0 {
        return Ok(Vec::new());
    }
    let (ab, _) = balance(a);
    let max_it = 100 * n.max(2);
    for eps in [f64::EPSILON, 8.0 * f64::EPSILON, 64.0 * f64::EPSILON] {
        if let Some(s) = nalgebra::Schur::try_new(ab.clone(), eps, max_it) {
            return Ok(s.complex_eigenvalues().iter().copied().collect());
        }
    }
    let abc: DMatrix<C64> = ab.map(|v| C64::new(v, 0.0));
    if let Some(s) = nalgebra::Schur::try_new(abc, 8.0 * f64::EPSILON, max_it) {
        let (_, t) = s.unpack();
        return Ok((0..n).map(|i| t[(i, i)]).collect());
    }
    Err(LtiError::NotConverged {
        what: "Schur QR iteration for the eigenvalues of A",
        iterations: max_it,
    })
}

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
    order.sort_by(|x, y| y.0.partial_cmp(&x.0).expect("finite singular values"));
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
