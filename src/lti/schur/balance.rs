//! Diagonal balancing (Parlett–Reinsch, LAPACK `dgebal`), the step before an eigenvalue-only QR
//! iteration ([`super::eigenvalues`]) and before scaling-and-squaring (`discretize`).

use crate::lti::Mat;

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
