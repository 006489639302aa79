//! The real Schur decomposition: Householder Hessenberg reduction (nalgebra) followed by the
//! Francis double-shift QR iteration of LAPACK `dlahqr` with its deflation test and exceptional
//! shifts.

use super::blocks::standardize_block;
use super::householder::larfg;
use crate::lti::{LtiError, Mat};

/// Real Schur decomposition (the algorithm behind [`super::RealSchur`]): returns `(Q, T)` with `Q`
/// orthogonal, `T` quasi upper triangular in standard form (entries below the first subdiagonal
/// exactly zero) and `A = Q T Q^T`. With `want_q = false` the orthogonal factor is not accumulated
/// (the returned `Q` is empty, 0 x 0) and only `T` is of use (its eigenvalues): the same
/// transformations of `T`, about a third fewer flops.
///
/// Errors: `A` not square, a non-finite entry, or a QR iteration that does not converge (never
/// observed for finite input).
pub(super) fn try_real_schur(a: &Mat, want_q: bool) -> Result<(Mat, Mat), LtiError> {
    let n = a.nrows();
    if a.ncols() != n {
        return Err(LtiError::Dimension {
            matrix: "A (real Schur)",
            expected: (n, n),
            got: a.shape(),
        });
    }
    if let Some(pos) = a.iter().position(|v| !v.is_finite()) {
        return Err(LtiError::NonFinite {
            matrix: "A (real Schur)",
            row: pos % n,
            col: pos / n,
        });
    }
    if n <= 1 {
        return Ok((Mat::identity(n, n), a.clone()));
    }
    let hess = nalgebra::linalg::Hessenberg::new(a.clone());
    if want_q {
        let (mut q, mut t) = hess.unpack();
        hqr(&mut t, Some(&mut q))?;
        Ok((q, t))
    } else {
        let mut t = hess.unpack_h();
        hqr(&mut t, None)?;
        Ok((Mat::zeros(0, 0), t))
    }
}

/// [`try_real_schur`] with `Q`, panicking on failure (the tests of this module and `reorder`).
#[cfg(test)]
pub(super) fn real_schur(a: &Mat) -> (Mat, Mat) {
    try_real_schur(a, true).expect("real Schur form")
}

/// Applies `I - t1 u u^T`, `u = [1, v2, v3][..nr]` (nr = 2 or 3), from the left to rows
/// `k..k+nr` of columns `c0..c1` (the loops of `dlahqr` on raw column-major storage).
#[allow(clippy::too_many_arguments)]
fn reflect_rows(m: &mut Mat, k: usize, nr: usize, c0: usize, c1: usize, v2: f64, v3: f64, t1: f64) {
    let ld = m.nrows();
    let (t2, t3) = (t1 * v2, t1 * v3);
    let d = m.as_mut_slice();
    for j in c0..c1 {
        let col = &mut d[j * ld + k..j * ld + k + nr];
        if nr == 3 {
            let sum = col[0] + v2 * col[1] + v3 * col[2];
            col[0] -= sum * t1;
            col[1] -= sum * t2;
            col[2] -= sum * t3;
        } else {
            let sum = col[0] + v2 * col[1];
            col[0] -= sum * t1;
            col[1] -= sum * t2;
        }
    }
}

/// The same reflector from the right to columns `k..k+nr` of rows `r0..r1`.
#[allow(clippy::too_many_arguments)]
fn reflect_cols(m: &mut Mat, k: usize, nr: usize, r0: usize, r1: usize, v2: f64, v3: f64, t1: f64) {
    let ld = m.nrows();
    let (t2, t3) = (t1 * v2, t1 * v3);
    let d = &mut m.as_mut_slice()[k * ld..(k + nr) * ld];
    let (a, rest) = d.split_at_mut(ld);
    let (b, c) = rest.split_at_mut(ld);
    if nr == 3 {
        for ((x, y), w) in a[r0..r1].iter_mut().zip(&mut b[r0..r1]).zip(&mut c[r0..r1]) {
            let sum = *x + v2 * *y + v3 * *w;
            *x -= sum * t1;
            *y -= sum * t2;
            *w -= sum * t3;
        }
    } else {
        for (x, y) in a[r0..r1].iter_mut().zip(&mut b[r0..r1]) {
            let sum = *x + v2 * *y;
            *x -= sum * t1;
            *y -= sum * t2;
        }
    }
}

/// Francis double-shift QR iteration on an upper Hessenberg `h`, accumulating into `z` when given
/// (LAPACK 3.12 `dlahqr` with WANTT = true, WANTZ = `z.is_some()`, ILO = 1, IHI = N).
fn hqr(h: &mut Mat, mut z: Option<&mut Mat>) -> Result<(), LtiError> {
    let n = h.nrows();
    for j in 0..n {
        for i in j + 2..n {
            h[(i, j)] = 0.0;
        }
    }
    let ulp = f64::EPSILON;
    let smlnum = f64::MIN_POSITIVE * (n as f64 / ulp);
    let itmax = 30 * n.max(10);
    let mut kdefl = 0usize;
    let mut i = n - 1; // last row of the active block (0-based)
    loop {
        let mut l = 0;
        let mut converged = false;
        for _its in 0..=itmax {
            // Look for a single small subdiagonal element.
            let k = small_subdiagonal(h, l, i, ulp, smlnum);
            l = k;
            if l > 0 {
                h[(l, l - 1)] = 0.0;
            }
            if l + 1 >= i {
                converged = true;
                break;
            }
            kdefl += 1;
            let rts = shifts(h, kdefl, l, i);
            // Look for two consecutive small subdiagonal elements.
            let (m, v) = bulge_start(h, l, i, rts, ulp);
            // Double-shift QR step: chase the bulge from row m to row i.
            chase_bulge(h, z.as_deref_mut(), l, m, i, v);
        }
        if !converged {
            return Err(LtiError::NotConverged {
                what: "real Schur (double-shift QR)",
                iterations: itmax,
            });
        }
        if l + 1 == i {
            // A 2x2 block has split off: standardise it.
            match z.as_deref_mut() {
                Some(z) => standardize_block(h, &mut [z], l),
                None => standardize_block(h, &mut [], l),
            }
        }
        kdefl = 0;
        if l == 0 {
            break;
        }
        i = l - 1;
        if i == 0 {
            break;
        }
    }
    Ok(())
}

/// Scans the active block `l..=i` of `h` upwards from row `i` for a negligible subdiagonal entry
/// `h[(k, k - 1)]` and returns its row `k`, or `l` when there is none (`dlahqr`; extracted from
/// [`hqr`]).
fn small_subdiagonal(h: &Mat, l: usize, i: usize, ulp: f64, smlnum: f64) -> usize {
    let n = h.nrows();
    let mut k = i;
    while k > l {
        if h[(k, k - 1)].abs() <= smlnum {
            break;
        }
        let mut tst = h[(k - 1, k - 1)].abs() + h[(k, k)].abs();
        if tst == 0.0 {
            if k >= 2 {
                tst += h[(k - 1, k - 2)].abs();
            }
            if k + 1 < n {
                tst += h[(k + 1, k)].abs();
            }
        }
        if h[(k, k - 1)].abs() <= ulp * tst {
            // Ahues & Kressner (2004) conservative deflation criterion.
            let ab = h[(k, k - 1)].abs().max(h[(k - 1, k)].abs());
            let ba = h[(k, k - 1)].abs().min(h[(k - 1, k)].abs());
            let aa = h[(k, k)].abs().max((h[(k - 1, k - 1)] - h[(k, k)]).abs());
            let bb = h[(k, k)].abs().min((h[(k - 1, k - 1)] - h[(k, k)]).abs());
            let s = aa + ab;
            if ba * (ab / s) <= smlnum.max(ulp * (bb * (aa / s))) {
                break;
            }
        }
        k -= 1;
    }
    k
}

/// The shifts `(rt1r, rt1i, rt2r, rt2i)` of the next double-shift step on the active block
/// `l..=i`: the eigenvalues of its trailing 2x2 block, or the exceptional shifts of `dlahqr` when
/// `kdefl` (iterations since the last deflation) is a multiple of 10 (extracted from [`hqr`]).
fn shifts(h: &Mat, kdefl: usize, l: usize, i: usize) -> (f64, f64, f64, f64) {
    const DAT1: f64 = 0.75;
    const DAT2: f64 = -0.4375;
    const KEXSH: usize = 10;
    let (mut h11, mut h12, mut h21, mut h22);
    if kdefl.is_multiple_of(2 * KEXSH) {
        let s = h[(i, i - 1)].abs() + h[(i - 1, i - 2)].abs();
        h11 = DAT1 * s + h[(i, i)];
        h12 = DAT2 * s;
        h21 = s;
        h22 = h11;
    } else if kdefl.is_multiple_of(KEXSH) {
        let s = h[(l + 1, l)].abs() + h[(l + 2, l + 1)].abs();
        h11 = DAT1 * s + h[(l, l)];
        h12 = DAT2 * s;
        h21 = s;
        h22 = h11;
    } else {
        h11 = h[(i - 1, i - 1)];
        h21 = h[(i, i - 1)];
        h12 = h[(i - 1, i)];
        h22 = h[(i, i)];
    }
    let s = h11.abs() + h12.abs() + h21.abs() + h22.abs();
    let (rt1r, rt1i, rt2r, rt2i);
    if s == 0.0 {
        (rt1r, rt1i, rt2r, rt2i) = (0.0, 0.0, 0.0, 0.0);
    } else {
        h11 /= s;
        h21 /= s;
        h12 /= s;
        h22 /= s;
        let tr = (h11 + h22) / 2.0;
        let det = (h11 - tr) * (h22 - tr) - h12 * h21;
        let rtdisc = det.abs().sqrt();
        if det >= 0.0 {
            rt1r = tr * s;
            rt2r = rt1r;
            rt1i = rtdisc * s;
            rt2i = -rt1i;
        } else {
            let (r1, r2) = (tr + rtdisc, tr - rtdisc);
            let r = if (r1 - h22).abs() <= (r2 - h22).abs() {
                r1 * s
            } else {
                r2 * s
            };
            (rt1r, rt2r, rt1i, rt2i) = (r, r, 0.0, 0.0);
        }
    }
    (rt1r, rt1i, rt2r, rt2i)
}

/// The row `m` where the double-shift step starts (two consecutive small subdiagonal elements) and
/// the first column `v` of the shift polynomial there, scaled (`dlahqr`; extracted from [`hqr`]).
fn bulge_start(
    h: &Mat,
    l: usize,
    i: usize,
    rts: (f64, f64, f64, f64),
    ulp: f64,
) -> (usize, [f64; 3]) {
    let (rt1r, rt1i, rt2r, rt2i) = rts;
    let mut v = [0.0f64; 3];
    let mut m = i - 2;
    loop {
        let mut h21s = h[(m + 1, m)];
        let mut s = (h[(m, m)] - rt2r).abs() + rt2i.abs() + h21s.abs();
        h21s = h[(m + 1, m)] / s;
        v[0] = h21s * h[(m, m + 1)] + (h[(m, m)] - rt1r) * ((h[(m, m)] - rt2r) / s)
            - rt1i * (rt2i / s);
        v[1] = h21s * (h[(m, m)] + h[(m + 1, m + 1)] - rt1r - rt2r);
        v[2] = h21s * h[(m + 2, m + 1)];
        s = v[0].abs() + v[1].abs() + v[2].abs();
        v[0] /= s;
        v[1] /= s;
        v[2] /= s;
        if m == l {
            break;
        }
        let h00 = h[(m - 1, m - 1)].abs();
        let h10 = h[(m, m - 1)].abs();
        let h11a = h[(m + 1, m + 1)].abs();
        if h10 * (v[1].abs() + v[2].abs()) <= ulp * v[0].abs() * (h00 + h[(m, m)].abs() + h11a) {
            break;
        }
        m -= 1;
    }
    (m, v)
}

/// The double-shift QR step: chases the bulge started by `v` at row `m` down to row `i`,
/// accumulating the reflectors into `z` (`dlahqr`; extracted from [`hqr`]).
fn chase_bulge(
    h: &mut Mat,
    mut z: Option<&mut Mat>,
    l: usize,
    m: usize,
    i: usize,
    mut v: [f64; 3],
) {
    let n = h.nrows();
    for k in m..i {
        let nr = 3.min(i - k + 1);
        if k > m {
            for (r, vr) in v.iter_mut().enumerate().take(nr) {
                *vr = h[(k + r, k - 1)];
            }
        }
        let t1 = larfg(&mut v[..nr]);
        if k > m {
            h[(k, k - 1)] = v[0];
            h[(k + 1, k - 1)] = 0.0;
            if k + 1 < i {
                h[(k + 2, k - 1)] = 0.0;
            }
        } else if m > l {
            h[(k, k - 1)] *= 1.0 - t1;
        }
        let v3 = if nr == 3 { v[2] } else { 0.0 };
        reflect_rows(h, k, nr, k, n, v[1], v3, t1);
        let last = if nr == 3 { (k + 3).min(i) } else { i };
        reflect_cols(h, k, nr, 0, last + 1, v[1], v3, t1);
        if let Some(z) = z.as_deref_mut() {
            reflect_cols(z, k, nr, 0, n, v[1], v3, t1);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::super::blocks::eigenvalues_of_schur;
    use super::super::test_support::{assert_same_spectrum, check_schur, Rng};
    use super::*;
    use nalgebra::{dmatrix, Complex};

    /// Companion matrix of (s+1)(s+2)(s^2+2s+5) = s^4 + 5 s^3 + 13 s^2 + 19 s + 10: eigenvalues
    /// -1, -2, -1 +- 2i (expansion by hand).
    #[test]
    fn known_eigenvalues_of_companion_matrix() {
        let a = dmatrix![
            -5.0, -13.0, -19.0, -10.0;
            1.0, 0.0, 0.0, 0.0;
            0.0, 1.0, 0.0, 0.0;
            0.0, 0.0, 1.0, 0.0
        ];
        let (q, t) = real_schur(&a);
        check_schur(&a, &q, &t, 1e-13);
        let ev = eigenvalues_of_schur(&t);
        let known = [
            Complex::new(-1.0, 0.0),
            Complex::new(-2.0, 0.0),
            Complex::new(-1.0, 2.0),
            Complex::new(-1.0, -2.0),
        ];
        assert_same_spectrum(&ev, &known, 1e-12);
    }

    /// The 6x6 cyclic shift has the 6th roots of unity as eigenvalues (its characteristic polynomial
    /// is s^6 - 1). Without exceptional shifts the double-shift QR stalls on it.
    #[test]
    fn cyclic_permutation_needs_exceptional_shifts() {
        let n = 6;
        let mut a = Mat::zeros(n, n);
        for i in 0..n - 1 {
            a[(i + 1, i)] = 1.0;
        }
        a[(0, n - 1)] = 1.0;
        let (q, t) = real_schur(&a);
        check_schur(&a, &q, &t, 1e-13);
        let known: Vec<_> = (0..n)
            .map(|k| Complex::from_polar(1.0, 2.0 * std::f64::consts::PI * k as f64 / n as f64))
            .collect();
        assert_same_spectrum(&eigenvalues_of_schur(&t), &known, 1e-12);
    }

    /// A Jordan-like block: eigenvalue -12.2 repeated 10 times (upper bidiagonal, closed form).
    #[test]
    fn repeated_eigenvalue_is_upper_triangular_input() {
        let n = 10;
        let a = Mat::from_fn(n, n, |i, j| {
            if i == j {
                -12.2
            } else if j == i + 1 {
                1.0
            } else {
                0.0
            }
        });
        let (q, t) = real_schur(&a);
        check_schur(&a, &q, &t, 1e-13);
    }

    #[test]
    fn random_matrices_reconstruct_and_keep_the_spectrum() {
        let mut rng = Rng(7);
        for &n in &[2usize, 3, 5, 12, 40] {
            let a = rng.matrix(n, n);
            let (q, t) = real_schur(&a);
            check_schur(&a, &q, &t, 1e-12);
            // Independent check (Newton's identities): the power sums of the eigenvalues equal
            // trace(A^k), k = 1, 2, 3.
            let ev = eigenvalues_of_schur(&t);
            let mut ak = Mat::identity(n, n);
            for k in 1..=3 {
                ak = &ak * &a;
                let pk: Complex<f64> = ev.iter().map(|l| l.powi(k)).sum();
                let scale = a.norm().powi(k) * n as f64;
                assert!(
                    (pk.re - ak.trace()).abs() < 1e-13 * scale && pk.im.abs() < 1e-13 * scale,
                    "n={n} k={k}: {pk} vs {}",
                    ak.trace()
                );
            }
        }
    }

    #[test]
    fn bad_input_and_edge_cases() {
        for a in [Mat::zeros(3, 3), Mat::identity(4, 4), dmatrix![2.0]] {
            let (q, t) = real_schur(&a);
            assert_eq!(q, Mat::identity(a.nrows(), a.nrows()));
            assert_eq!(t, a);
        }
        assert!(matches!(
            try_real_schur(&Mat::zeros(2, 3), true),
            Err(LtiError::Dimension { .. })
        ));
        let a = dmatrix![1.0, f64::NAN; 0.0, 1.0];
        assert!(matches!(
            try_real_schur(&a, true),
            Err(LtiError::NonFinite { row: 0, col: 1, .. })
        ));
        let (q, t) = real_schur(&Mat::zeros(0, 0));
        assert_eq!((q.nrows(), t.nrows()), (0, 0));
    }
}
