//! The matrix exponential: scaling and squaring with Padé approximants (Higham 2005, Algorithm 2.3)
//! after diagonal balancing, and the 1-norm and un-balancing helpers it shares with `logm`.

use crate::lti::linalg::balance;
use crate::lti::Mat;

/// Padé coefficients `b_j`, j = 0..=m, of the [m/m] approximant to `e^x`
/// (Higham 2005, Eq. 2.2 / Table values used by MATLAB `expm`).
const PADE3: [f64; 4] = [120.0, 60.0, 12.0, 1.0];
const PADE5: [f64; 6] = [30240.0, 15120.0, 3360.0, 420.0, 30.0, 1.0];
const PADE7: [f64; 8] = [
    17297280.0, 8648640.0, 1995840.0, 277200.0, 25200.0, 1512.0, 56.0, 1.0,
];
const PADE9: [f64; 10] = [
    17643225600.0,
    8821612800.0,
    2075673600.0,
    302702400.0,
    30270240.0,
    2162160.0,
    110880.0,
    3960.0,
    90.0,
    1.0,
];
const PADE13: [f64; 14] = [
    64764752532480000.0,
    32382376266240000.0,
    7771770303897600.0,
    1187353796428800.0,
    129060195264000.0,
    10559470521600.0,
    670442572800.0,
    33522128640.0,
    1323241920.0,
    40840800.0,
    960960.0,
    16380.0,
    182.0,
    1.0,
];

/// `theta_m` of Higham 2005, Table 2.3: the largest `||A||_1` for which the [m/m] Padé approximant
/// has backward error below the unit roundoff 2^-53.
#[allow(clippy::excessive_precision)] // digits as published
const THETA: [(usize, f64); 4] = [
    (3, 1.495585217958292e-2),
    (5, 2.539398330063230e-1),
    (7, 9.504178996162932e-1),
    (9, 2.097847961257068e0),
];
const THETA13: f64 = 5.371920351148152e0;

pub(super) fn norm1(a: &Mat) -> f64 {
    a.column_iter()
        .map(|c| c.iter().map(|v| v.abs()).sum::<f64>())
        .fold(0.0, f64::max)
}

/// `D M D^-1` for `D = diag(d)`: undoes [`balance`] on a function of the balanced matrix.
pub(super) fn unbalance(mut m: Mat, d: &[f64]) -> Mat {
    let n = m.nrows();
    for j in 0..n {
        for i in 0..n {
            m[(i, j)] *= d[i] / d[j];
        }
    }
    m
}

/// [m/m] Padé approximant `r_m(A) = (V - U)^-1 (V + U)` (Higham 2005, Eq. 2.3–2.4 for m = 13).
fn pade_exp(a: &Mat, m: usize) -> Mat {
    let n = a.nrows();
    let id = Mat::identity(n, n);
    let a2 = a * a;
    let (u, v) = if m == 13 {
        let b = &PADE13;
        let a4 = &a2 * &a2;
        let a6 = &a4 * &a2;
        let u_in = &a6 * (&a6 * b[13] + &a4 * b[11] + &a2 * b[9])
            + &a6 * b[7]
            + &a4 * b[5]
            + &a2 * b[3]
            + &id * b[1];
        let u = a * u_in;
        let v = &a6 * (&a6 * b[12] + &a4 * b[10] + &a2 * b[8])
            + &a6 * b[6]
            + &a4 * b[4]
            + &a2 * b[2]
            + &id * b[0];
        (u, v)
    } else {
        let b: &[f64] = match m {
            3 => &PADE3,
            5 => &PADE5,
            7 => &PADE7,
            9 => &PADE9,
            _ => unreachable!("Padé degree {m}"),
        };
        // Even powers I, A^2, A^4, ..., A^(m-1).
        let mut pow = id.clone();
        let mut u_in = &id * b[1];
        let mut v = &id * b[0];
        for j in 1..=(m - 1) / 2 {
            pow = &pow * &a2;
            u_in += &pow * b[2 * j + 1];
            v += &pow * b[2 * j];
        }
        (a * u_in, v)
    };
    let q = &v - &u;
    let p = v + u;
    // q is well conditioned for ||A||_1 <= theta_m (Higham 2005, §2), so a failed solve means a
    // non-finite input.
    q.lu()
        .solve(&p)
        .expect("expm: Padé denominator V - U is singular (non-finite input?)")
}

/// Matrix exponential `e^A`.
///
/// Balancing (when it lowers `||A||_1`), then Higham (2005) Algorithm 2.3: the lowest Padé degree
/// m in {3, 5, 7, 9} with `||A||_1 <= theta_m`, otherwise scaling by `2^-s` so that
/// `||A / 2^s||_1 <= theta_13`, degree 13, and `s` squarings.
///
/// # Panics
/// If `a` is not square or has a non-finite entry.
#[track_caller]
pub fn expm(a: &Mat) -> Mat {
    assert!(
        a.is_square(),
        "expm: matrix must be square, is {}x{}",
        a.nrows(),
        a.ncols()
    );
    assert!(
        a.iter().all(|v| v.is_finite()),
        "expm: matrix has a non-finite entry"
    );
    let n = a.nrows();
    if n == 0 {
        return Mat::zeros(0, 0);
    }
    if n == 1 {
        return Mat::from_element(1, 1, a[(0, 0)].exp());
    }
    let norm_a = norm1(a);
    let (ab, d) = balance(a);
    let (work, d) = if norm1(&ab) < norm_a {
        (ab, Some(d))
    } else {
        (a.clone(), None)
    };
    let nrm = norm1(&work);
    let x = match THETA.iter().find(|(_, t)| nrm <= *t) {
        Some(&(m, _)) => pade_exp(&work, m),
        None => {
            let s = (nrm / THETA13).log2().ceil().max(0.0) as i32;
            let scaled = &work * 2f64.powi(-s);
            let mut x = pade_exp(&scaled, 13);
            for _ in 0..s {
                x = &x * &x;
            }
            x
        }
    };
    match d {
        Some(d) => unbalance(x, &d),
        None => x,
    }
}

#[cfg(test)]
mod tests {
    use super::super::test_support::{entry_rel, rel, Rng};
    use super::*;
    use nalgebra::dmatrix;

    #[test]
    fn balance_is_an_exact_power_of_two_similarity_that_lowers_the_norm() {
        // Companion form of the [2/2] Padé delay denominator s^2 + 6/tau s + 12/tau^2 with
        // tau = 2 ms (Padé approximation of e^{-s tau}; a0 = 12/tau^2 = 3e6), times dt = 1 ms.
        let a = dmatrix![0.0, 1e-3; -3e3, -3.0];
        let (b, d) = balance(&a);
        for &di in &d {
            assert_eq!(di.log2().fract(), 0.0, "d = {di} not a power of 2");
        }
        for i in 0..2 {
            for j in 0..2 {
                assert_eq!(b[(i, j)], a[(i, j)] * d[j] / d[i]);
            }
        }
        assert!(
            norm1(&b) < 0.01 * norm1(&a),
            "balanced norm {} vs {}",
            norm1(&b),
            norm1(&a)
        );
        // Already balanced matrices (symmetric) are left alone.
        let s = dmatrix![1.0, 2.0; 2.0, 3.0];
        assert_eq!(balance(&s), (s.clone(), vec![1.0, 1.0]));
    }

    /// exp([[0, -t], [t, 0]]) = [[cos t, -sin t], [sin t, cos t]] (rotation generator, closed form).
    #[test]
    fn expm_rotation_generator() {
        for t in [1e-9f64, 0.01, 0.3, 2.0, 10.0, 100.0] {
            let e = expm(&dmatrix![0.0, -t; t, 0.0]);
            let r = dmatrix![t.cos(), -t.sin(); t.sin(), t.cos()];
            // Absolute error of an orthogonal result; the squaring phase for t = 100 loses ~ t eps.
            assert!(
                (&e - &r).abs().max() < 1e-14 * t.max(1.0) * 4.0,
                "t = {t}: {e} vs {r}"
            );
        }
    }

    /// exp([[a, 1], [0, a]]) = e^a [[1, 1], [0, 1]] (Jordan block, closed form).
    #[test]
    fn expm_jordan_block() {
        for a in [-3.5, -0.01, 0.2, 2.0, 7.0] {
            let e = expm(&dmatrix![a, 1.0; 0.0, a]);
            let r = dmatrix![1.0, 1.0; 0.0, 1.0] * a.exp();
            assert!(rel(&e, &r) < 1e-14, "a = {a}: {e}");
            assert_eq!(e[(1, 0)], 0.0);
        }
    }

    /// Moler & Van Loan, "Nineteen dubious ways to compute the exponential of a matrix" (SIAM Rev.
    /// 1978; twenty-five years later, SIAM Rev. 45(1), 2003), the example A = [[-49, 24], [-64, 31]]:
    /// published e^A = [[-0.735759, 0.551819], [-1.471518, 1.103638]] (6 digits). Eigenvalues -1 and
    /// -17 with eigenvectors [1, 2] and [3, 4] give the closed form used to 1e-13.
    #[test]
    fn expm_moler_van_loan_example() {
        let a = dmatrix![-49.0, 24.0; -64.0, 31.0];
        let e = expm(&a);
        let published = dmatrix![-0.735759, 0.551819; -1.471518, 1.103638];
        assert!((&e - &published).abs().max() < 1e-6, "{e}");
        let (e1, e17) = ((-1.0f64).exp(), (-17.0f64).exp());
        let closed = dmatrix![
            -2.0 * e1 + 3.0 * e17, 1.5 * e1 - 1.5 * e17;
            -4.0 * e1 + 4.0 * e17, 3.0 * e1 - 2.0 * e17
        ];
        assert!(rel(&e, &closed) < 1e-13, "{}", rel(&e, &closed));
    }

    /// Badly scaled companion matrix of the [2/2] Padé delay denominator s^2 + a1 s + a0 with
    /// tau = 2 ms: a1 = 6/tau = 3e3, a0 = 12/tau^2 = 3e6, eigenvalues sigma +- j w with sigma = -1500,
    /// w = sqrt(a0 - a1^2/4) = sqrt(0.75e6). Closed form from the eigen-decomposition of a 2x2 with a
    /// complex pair: e^{A t} = e^{sigma t} (cos(w t) I + sin(w t)/w (A - sigma I)).
    #[test]
    fn expm_badly_scaled_delay_section() {
        let (a1, a0) = (3e3, 3e6);
        let a = dmatrix![0.0, 1.0; -a0, -a1];
        let (sigma, w) = (-a1 / 2.0, (a0 - a1 * a1 / 4.0f64).sqrt());
        for t in [1e-4, 1e-3, 5e-3] {
            let e = expm(&(&a * t));
            let closed = ((Mat::identity(2, 2) * (w * t).cos())
                + (&a - Mat::identity(2, 2) * sigma) * ((w * t).sin() / w))
                * (sigma * t).exp();
            // Balancing makes every entry accurate, not only the large ones.
            assert!(
                entry_rel(&e, &closed) < 1e-12,
                "t = {t}: {}",
                entry_rel(&e, &closed)
            );
        }
        // The same operator in a worse basis z = S^-1 x, S = diag(1, 1e-3): at t = 1 ms the entries
        // are 1e-6 and -3e6. Closed form: e^{S^-1 M S} = S^-1 e^M S.
        let (s, si) = (dmatrix![1.0, 0.0; 0.0, 1e-3], dmatrix![1.0, 0.0; 0.0, 1e3]);
        let t = 1e-3;
        let m = &si * (&a * t) * &s;
        assert!((m[(0, 1)] - 1e-6).abs() < 1e-20 && (m[(1, 0)] + 3e6).abs() < 1e-6);
        let e = expm(&m);
        let closed = &si
            * (((Mat::identity(2, 2) * (w * t).cos())
                + (&a - Mat::identity(2, 2) * sigma) * ((w * t).sin() / w))
                * (sigma * t).exp())
            * &s;
        assert!(entry_rel(&e, &closed) < 1e-12, "{}", entry_rel(&e, &closed));
    }

    /// Independent computation: nalgebra's `Matrix::exp` (Al-Mohy & Higham 2009 Padé scaling and
    /// squaring) on seeded random matrices of 1-norm from 1e-3 to 30.
    #[test]
    fn expm_matches_nalgebra_exp() {
        let mut rng = Rng(0x5eed_0001);
        for n in [2, 5, 12, 30] {
            for scale in [1e-3, 0.1, 1.0, 4.0, 30.0] {
                let r = rng.matrix(n, n);
                let a = &r * (scale / norm1(&r));
                let ours = expm(&a);
                let theirs = a.exp();
                assert!(
                    rel(&ours, &theirs) < 1e-12 * scale.max(1.0),
                    "n = {n}, ||A|| = {scale}: {}",
                    rel(&ours, &theirs)
                );
            }
        }
        assert_eq!(expm(&Mat::zeros(0, 0)).shape(), (0, 0));
        assert_eq!(expm(&Mat::zeros(3, 3)), Mat::identity(3, 3));
    }

    /// Independent computation: scipy.linalg.expm (Al-Mohy & Higham 2009) of the 3x3
    /// [[1, 2, 0], [-1, 0, 3], [0.5, -2, -4]]; values printed by scipy 1.17.1 with repr().
    #[test]
    fn expm_matches_scipy_reference() {
        let a = dmatrix![1.0, 2.0, 0.0; -1.0, 0.0, 3.0; 0.5, -2.0, -4.0];
        let scipy = dmatrix![
            SCIPY_EXPM[0], SCIPY_EXPM[1], SCIPY_EXPM[2];
            SCIPY_EXPM[3], SCIPY_EXPM[4], SCIPY_EXPM[5];
            SCIPY_EXPM[6], SCIPY_EXPM[7], SCIPY_EXPM[8]
        ];
        assert!(rel(&expm(&a), &scipy) < 1e-14, "{}", rel(&expm(&a), &scipy));
    }
    const SCIPY_EXPM: [f64; 9] = [
        1.609609414123153,
        1.7741517781645477,
        1.0677662527794372,
        -0.6201343258874146,
        -0.3452327277385585,
        -0.008187964701772854,
        0.443537944541137,
        0.18341968526442132,
        0.021606642790284236,
    ];
}
