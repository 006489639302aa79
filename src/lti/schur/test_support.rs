//! Helpers of the Schur tests, shared with the tests of `bdschur` and `reduce` (through
//! `schur::tests`): the seeded generator and the checks of a Schur form and of a spectrum.

use super::blocks::block_size_at;
use crate::lti::Mat;
use nalgebra::Complex;

pub(crate) use crate::rng::SplitMix as Rng;

/// Checks orthogonality of q, the reconstruction and the quasi triangular standard form.
pub(crate) fn check_schur(a: &Mat, q: &Mat, t: &Mat, tol: f64) {
    let n = a.nrows();
    let orth = (q.transpose() * q - Mat::identity(n, n)).norm();
    assert!(orth < tol, "Q not orthogonal: {orth:e}");
    let rec = (q * t * q.transpose() - a).norm() / a.norm().max(1e-300);
    assert!(rec < tol, "Q T Q^T != A: relative {rec:e}");
    for j in 0..n {
        for i in j + 2..n {
            assert_eq!(t[(i, j)], 0.0, "T({i},{j}) below the subdiagonal");
        }
    }
    let mut k = 0;
    while k < n {
        if block_size_at(t, k) == 2 {
            assert!(
                k + 2 >= n || t[(k + 2, k + 1)] == 0.0,
                "overlapping 2x2 blocks at {k}"
            );
            assert_eq!(
                t[(k, k)],
                t[(k + 1, k + 1)],
                "2x2 block at {k} not standardised"
            );
            assert!(
                t[(k, k + 1)] * t[(k + 1, k)] < 0.0,
                "2x2 block at {k} has real eigenvalues"
            );
            k += 2;
        } else {
            k += 1;
        }
    }
}

/// Multiset comparison by greedy nearest matching (sorting is fragile when real parts tie).
pub(crate) fn assert_same_spectrum(a: &[Complex<f64>], b: &[Complex<f64>], tol: f64) {
    assert_eq!(
        a.len(),
        b.len(),
        "spectra of different sizes: {a:?} vs {b:?}"
    );
    let mut used = vec![false; a.len()];
    for y in b {
        let (k, d) = a
            .iter()
            .enumerate()
            .filter(|(k, _)| !used[*k])
            .map(|(k, x)| (k, (x - y).norm()))
            .min_by(|p, q| p.1.partial_cmp(&q.1).unwrap())
            .unwrap();
        assert!(d <= tol * (1.0 + y.norm()), "{y} not found in {a:?}");
        used[k] = true;
    }
}
