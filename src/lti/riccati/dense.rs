//! Dense LU kernels (LAPACK `dgetrf` / `dgetrs` structure, right-looking, panel width `NB`).

use crate::lti::Mat;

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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::lti::lyap::tests::SplitMix;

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
}
