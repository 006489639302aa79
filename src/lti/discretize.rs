//! Exact discretisation: matrix exponential and logarithm, ZOH / FOH `c2d`, and `d2c`.
//!
//! * [`expm`]: scaling and squaring with diagonal Padé approximants of degree 3, 5, 7, 9 or 13,
//!   N. J. Higham, "The scaling and squaring method for the matrix exponential revisited",
//!   SIAM J. Matrix Anal. Appl. 26(4):1179–1193, 2005, Algorithm 2.3 (the `theta_m` of its Table 2.3,
//!   the Padé coefficients `b_j` of its Eq. 2.2, the evaluation scheme of its Eq. 2.3–2.4 for m = 13).
//!   It is preceded by diagonal balancing [`balance`] (B. N. Parlett & C. Reinsch, "Balancing a matrix
//!   for calculation of eigenvalues and eigenvectors", Numer. Math. 13:293–304, 1969; the scaling part
//!   of LAPACK `dgebal`, job 'S'), used only when it lowers the 1-norm (the rule of MATLAB `expm`).
//! * [`logm`]: inverse scaling and squaring (A. H. Al-Mohy & N. J. Higham, "Improved inverse scaling
//!   and squaring algorithms for the matrix logarithm", SIAM J. Sci. Comput. 34(4):C153–C169, 2012,
//!   in its transformation-free form): square roots by the determinantally scaled product form of the
//!   Denman–Beavers iteration (N. J. Higham, *Functions of Matrices*, SIAM 2008, Eq. 6.29 with the
//!   scaling of §6.5; Cheng, Higham, Kenney & Laub, SIAM J. Matrix Anal. Appl. 22(4), 2001) until
//!   `||X - I||_1 <= 0.25`, then the [8/8] Padé approximant of `log(I + X)` evaluated as 8-point
//!   Gauss–Legendre quadrature of `log(I + X) = int_0^1 X (I + t X)^-1 dt` (Dieci, Morini & Papini,
//!   SIAM J. Matrix Anal. Appl. 17(3), 1996). At `||X||_1 = 0.25` the scalar bound of Kenney & Laub
//!   (1989), `|r_8(-||X||) - log(1 - ||X||)|`, is 2.2e-19 (independent mpmath computation).
//! * Holds: the block-triangular exponentials of C. F. Van Loan, "Computing integrals involving the
//!   matrix exponential", IEEE Trans. Autom. Control 23(3):395–404, 1978. The first-order hold is the
//!   non-causal "triangle hold" of G. F. Franklin, J. D. Powell & M. L. Workman, *Digital Control of
//!   Dynamic Systems*, 3rd ed., §6.3.2, which is also what MATLAB `c2d(..., 'foh')` returns.
//!
//! # Conventions (sample time `dt` \[s\], `x(t)` the physical state)
//!
//! * ZOH, `u(t) = u[k]` on `[k dt, (k+1) dt)`: `x[k+1] = Phi x[k] + Gamma u[k]` with
//!   `[[Phi, Gamma], [0, I]] = exp([[A dt, B dt], [0, 0]])`, i.e. `Phi = e^{A dt}`,
//!   `Gamma = int_0^dt e^{A s} ds B`.
//! * FOH, `u(t)` linear between `u[k]` at `k dt` and `u[k+1]` at `(k+1) dt`: the *raw* recursion on
//!   the physical state is
//!   `x[k+1] = Phi x[k] + Gamma1 u[k] + Gamma2 (u[k+1] - u[k])`, with
//!   `Gamma1 = int_0^dt e^{A s} ds B` (the ZOH `Gamma`) and
//!   `Gamma2 = (1/dt) int_0^dt e^{A (dt - tau)} tau dtau B`, read off
//!   `exp([[A dt, B dt, 0], [0, 0, I], [0, 0, 0]]) = [[Phi, Gamma1, Gamma2], [0, I, I], [0, 0, I]]`.
//!   [`foh_matrices`] returns exactly these three; the simulation engine uses this form because it
//!   keeps `x` physical.
//! * The causal state-space form returned by `c2d(dt, Hold::Foh)` uses `xi[k] = x[k] - Gamma2 u[k]`:
//!   `xi[k+1] = Phi xi[k] + (Gamma1 + Phi Gamma2 - Gamma2) u[k]`, `y[k] = C xi[k] + (D + C Gamma2) u[k]`.
//!   Its state is therefore *not* the physical state (it differs by `Gamma2 u[k]`); its outputs are
//!   the same as those of the raw recursion.
//! * Mixed holds (`c2d_mixed`): a ZOH input has a zero column in `Gamma2`; everything else is as above.

// Moved to `linalg` (shared with `freq`); this path is kept.
pub use super::linalg::balance;
use super::linalg::eigenvalues;
use super::{Continuous, Discrete, LtiError, Mat, StateSpace};

/// The hold applied to an input between samples.
#[derive(Copy, Clone, Debug, PartialEq, Eq)]
pub enum Hold {
    /// Zero-order hold: the input is constant over a sample interval.
    Zoh,
    /// First-order (triangle) hold: the input is linear between consecutive samples.
    Foh,
}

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

/// Gauss–Legendre nodes and weights on [-1, 1], 8 points (positive half; the rule is symmetric).
/// Source: Abramowitz & Stegun, *Handbook of Mathematical Functions*, Table 25.4.
#[allow(clippy::excessive_precision)] // digits as published
const GL8_X: [f64; 4] = [
    0.183434642495649804939476,
    0.525532409916328985817739,
    0.796666477413626739591554,
    0.960289856497536231683561,
];
#[allow(clippy::excessive_precision)] // digits as published
const GL8_W: [f64; 4] = [
    0.362683783378361982965150,
    0.313706645877887287337962,
    0.222381034453374470544356,
    0.101228536290376259152531,
];

fn norm1(a: &Mat) -> f64 {
    a.column_iter()
        .map(|c| c.iter().map(|v| v.abs()).sum::<f64>())
        .fold(0.0, f64::max)
}

/// `D M D^-1` for `D = diag(d)`: undoes [`balance`] on a function of the balanced matrix.
fn unbalance(mut m: Mat, d: &[f64]) -> Mat {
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

/// Square root by the scaled product-form Denman–Beavers iteration (Higham 2008, Eq. 6.29):
/// `M_0 = Y_0 = A`, `Y_{k+1} = mu_k Y_k (I + mu_k^-2 M_k^-1) / 2`,
/// `M_{k+1} = (I + (mu_k^2 M_k + mu_k^-2 M_k^-1) / 2) / 2`, `mu_k = |det M_k|^(-1/(2n))`;
/// `Y_k -> A^(1/2)`, `M_k -> I`. Scaling is switched off once `||M_k - I||_1 < 1e-2`.
fn sqrtm_db(a: &Mat) -> Result<Mat, LtiError> {
    const MAX_IT: usize = 100;
    let n = a.nrows();
    let id = Mat::identity(n, n);
    let floor = n as f64 * f64::EPSILON;
    let mut m = a.clone();
    let mut y = a.clone();
    let mut scaling = true;
    let mut prev = f64::INFINITY;
    for _ in 0..MAX_IT {
        let lu = m.clone().lu();
        let minv = lu.try_inverse().ok_or(LtiError::Singular(
            "logm: square-root iterate (the matrix has an eigenvalue at 0)",
        ))?;
        let mu = if scaling {
            let logdet: f64 = lu.u().diagonal().iter().map(|v| v.abs().ln()).sum();
            (-logdet / (2.0 * n as f64)).exp()
        } else {
            1.0
        };
        let mu2 = mu * mu;
        let minv_s = minv / mu2;
        y = (&y * (&id + &minv_s)) * (0.5 * mu);
        m = (&id + (&m * mu2 + &minv_s) * 0.5) * 0.5;
        let res = norm1(&(&m - &id));
        if !res.is_finite() || y.iter().any(|v| !v.is_finite()) {
            return Err(LtiError::Singular(
                "logm: square-root iterate (the matrix is numerically singular)",
            ));
        }
        if res < 1e-2 {
            scaling = false;
        }
        // Quadratic convergence: stop at the rounding floor, or when the residual stagnates there.
        if res <= floor || (prev < 1e-7 && res >= 0.5 * prev) {
            return Ok(y);
        }
        prev = res;
    }
    Err(LtiError::NotConverged {
        what: "logm: Denman-Beavers square root",
        iterations: MAX_IT,
    })
}

/// Principal matrix logarithm `log(A)` of a real matrix with no eigenvalue on the closed negative
/// real axis (the result is then real and its eigenvalues have imaginary parts in `(-pi, pi)`).
///
/// Inverse scaling and squaring (see the module documentation): balancing, `k` Denman–Beavers square
/// roots until `||A^(1/2^k) - I||_1 <= 0.25`, the [8/8] Padé approximant, times `2^k`.
///
/// # Errors
/// `NonFinite` for a non-finite entry; `Precondition` when an eigenvalue lies on the closed negative
/// real axis (no real principal logarithm); `Singular` for a (numerically) singular matrix;
/// `NotConverged` if the square-root iteration fails.
///
/// # Panics
/// If `a` is not square.
#[track_caller]
pub fn logm(a: &Mat) -> Result<Mat, LtiError> {
    assert!(
        a.is_square(),
        "logm: matrix must be square, is {}x{}",
        a.nrows(),
        a.ncols()
    );
    let n = a.nrows();
    if n == 0 {
        return Ok(Mat::zeros(0, 0));
    }
    if let Some(pos) = a.iter().position(|v| !v.is_finite()) {
        return Err(LtiError::NonFinite {
            matrix: "logm argument",
            row: pos % n,
            col: pos / n,
        });
    }
    // Eigenvalues on the negative real axis: a real principal logarithm does not exist. (A zero
    // eigenvalue is caught by the square-root iteration.) If the QR iteration fails, go on: the
    // square-root iteration reports non-convergence itself.
    if let Ok(eigs) = eigenvalues(a) {
        if let Some(l) = eigs
            .iter()
            .find(|l| l.re < 0.0 && l.im.abs() <= 1e-12 * l.norm())
        {
            return Err(LtiError::Precondition(format!(
                "logm: eigenvalue {:.6e} lies on the negative real axis, so the matrix has no real principal logarithm",
                l.re
            )));
        }
    }
    let norm_a = norm1(a);
    let (ab, d) = balance(a);
    let (mut x, d) = if norm1(&ab) < norm_a {
        (ab, Some(d))
    } else {
        (a.clone(), None)
    };
    let id = Mat::identity(n, n);
    let mut k = 0i32;
    const MAX_ROOTS: i32 = 64;
    while norm1(&(&x - &id)) > 0.25 {
        if k >= MAX_ROOTS {
            return Err(LtiError::NotConverged {
                what: "logm: repeated square roots",
                iterations: MAX_ROOTS as usize,
            });
        }
        x = sqrtm_db(&x)?;
        k += 1;
    }
    let xm = x - &id;
    let mut l = Mat::zeros(n, n);
    for (&xi, &wi) in GL8_X.iter().zip(GL8_W.iter()) {
        for sgn in [-1.0, 1.0] {
            let t = 0.5 * (1.0 + sgn * xi);
            let lhs = &id + &xm * t;
            let y = lhs
                .lu()
                .solve(&xm)
                .ok_or(LtiError::Singular("logm: Padé denominator I + t X"))?;
            l += y * (0.5 * wi);
        }
    }
    l *= 2f64.powi(k);
    Ok(match d {
        Some(d) => unbalance(l, &d),
        None => l,
    })
}

#[track_caller]
fn check_hold_args(a: &Mat, b: &Mat, dt: f64) {
    assert!(
        a.is_square(),
        "A must be square, is {}x{}",
        a.nrows(),
        a.ncols()
    );
    assert_eq!(
        b.nrows(),
        a.nrows(),
        "B must have as many rows as A ({}), has {}",
        a.nrows(),
        b.nrows()
    );
    assert!(
        dt.is_finite() && dt > 0.0,
        "sample time dt must be finite and positive, got {dt} s"
    );
}

/// `(Phi, Gamma1, Gamma2)` from one exponential of
/// `[[A dt, B dt, 0], [0, 0, E], [0, 0, 0]]`, where `E` (m x f) selects the FOH inputs `foh`;
/// `Gamma2` is n x m with zero columns for the other inputs.
fn hold_exponential(a: &Mat, b: &Mat, dt: f64, foh: &[usize]) -> (Mat, Mat, Mat) {
    let (n, m, f) = (a.nrows(), b.ncols(), foh.len());
    let size = n + m + f;
    let mut big = Mat::zeros(size, size);
    big.view_mut((0, 0), (n, n)).copy_from(&(a * dt));
    big.view_mut((0, n), (n, m)).copy_from(&(b * dt));
    for (k, &j) in foh.iter().enumerate() {
        big[(n + j, n + m + k)] = 1.0;
    }
    let e = expm(&big);
    let phi = e.view((0, 0), (n, n)).into_owned();
    let g1 = e.view((0, n), (n, m)).into_owned();
    let mut g2 = Mat::zeros(n, m);
    for (k, &j) in foh.iter().enumerate() {
        g2.column_mut(j).copy_from(&e.view((0, n + m + k), (n, 1)));
    }
    (phi, g1, g2)
}

/// Zero-order-hold matrices `(Phi, Gamma)` of `x' = A x + B u` for sample time `dt` \[s\]:
/// `x[k+1] = Phi x[k] + Gamma u[k]`, from `exp([[A dt, B dt], [0, 0]]) = [[Phi, Gamma], [0, I]]`.
///
/// # Panics
/// If `A` is not square, `B` has the wrong row count, `dt` is not finite and positive, or an entry
/// is not finite.
#[track_caller]
pub fn zoh_matrices(a: &Mat, b: &Mat, dt: f64) -> (Mat, Mat) {
    check_hold_args(a, b, dt);
    let (phi, g, _) = hold_exponential(a, b, dt, &[]);
    (phi, g)
}

/// First-order-hold matrices `(Phi, Gamma1, Gamma2)` of `x' = A x + B u` for sample time `dt` \[s\],
/// for the raw physical-state recursion `x[k+1] = Phi x[k] + Gamma1 u[k] + Gamma2 (u[k+1] - u[k])`
/// (exact when `u` is linear between samples), from
/// `exp([[A dt, B dt, 0], [0, 0, I], [0, 0, 0]]) = [[Phi, Gamma1, Gamma2], [0, I, I], [0, 0, I]]`.
/// `Gamma1` is the ZOH `Gamma`; `Gamma2 = (1/dt) int_0^dt e^{A (dt - tau)} tau dtau B`.
///
/// # Panics
/// As [`zoh_matrices`].
#[track_caller]
pub fn foh_matrices(a: &Mat, b: &Mat, dt: f64) -> (Mat, Mat, Mat) {
    check_hold_args(a, b, dt);
    let all: Vec<usize> = (0..b.ncols()).collect();
    hold_exponential(a, b, dt, &all)
}

fn check_dt(dt: f64) -> Result<(), LtiError> {
    if dt.is_finite() && dt > 0.0 {
        Ok(())
    } else {
        Err(LtiError::BadSampleTime(dt))
    }
}

impl StateSpace<Continuous> {
    /// Exact discretisation with the same hold on every input, sample time `dt` \[s\].
    ///
    /// ZOH: `(Phi, Gamma, C, D)`. FOH: the causal form `(Phi, Gamma1 + Phi Gamma2 - Gamma2, C,
    /// D + C Gamma2)`, whose state is `x[k] - Gamma2 u[k]` (module documentation). Signal names kept.
    ///
    /// # Errors
    /// `BadSampleTime` if `dt` is not finite and positive.
    pub fn c2d(&self, dt: f64, hold: Hold) -> Result<StateSpace<Discrete>, LtiError> {
        self.c2d_mixed(dt, &vec![hold; self.n_inputs()])
    }

    /// Exact discretisation with a hold per input (e.g. ZOH for commands, FOH for the gust),
    /// sample time `dt` \[s\]. The causal form of [`StateSpace::c2d`] with zero `Gamma2` columns for the
    /// ZOH inputs. Signal names kept.
    ///
    /// # Errors
    /// `BadSampleTime` if `dt` is not finite and positive; `Dimension` if `holds` does not have one
    /// entry per input.
    pub fn c2d_mixed(&self, dt: f64, holds: &[Hold]) -> Result<StateSpace<Discrete>, LtiError> {
        check_dt(dt)?;
        let m = self.n_inputs();
        if holds.len() != m {
            return Err(LtiError::Dimension {
                matrix: "holds (one per input)",
                expected: (m, 1),
                got: (holds.len(), 1),
            });
        }
        let foh: Vec<usize> = holds
            .iter()
            .enumerate()
            .filter(|(_, h)| **h == Hold::Foh)
            .map(|(j, _)| j)
            .collect();
        let (phi, g1, g2) = hold_exponential(self.a(), self.b(), dt, &foh);
        let (bd, dd) = if foh.is_empty() {
            (g1, self.d().clone())
        } else {
            (g1 + &phi * &g2 - &g2, self.d() + self.c() * &g2)
        };
        self.retimed(phi, bd, self.c().clone(), dd, Discrete { dt })
    }
}

impl StateSpace<Discrete> {
    /// Inverse of [`StateSpace::c2d`] for the given hold (same hold on every input); names kept.
    ///
    /// ZOH: `[[A dt, B dt], [0, 0]] = logm([[Phi, Gamma], [0, I]])`. FOH: `A = logm(Phi) / dt`, then
    /// `B` from the linear relation `B_d = (E1 + (Phi - I) E2) B` with `E1 = int_0^dt e^{A s} ds`,
    /// `E2 = (1/dt) int_0^dt e^{A (dt - tau)} tau dtau` (the FOH matrices of `(A, I)`), and
    /// `D = D_d - C E2 B`.
    ///
    /// # Errors
    /// `Precondition` if `A_d` has an eigenvalue on the closed negative real axis (no real continuous
    /// equivalent); `Singular` if `A_d` or the FOH relation is singular; `NotConverged` from [`logm`].
    pub fn d2c(&self, hold: Hold) -> Result<StateSpace<Continuous>, LtiError> {
        let dt = self.time().dt;
        let (n, m) = (self.n_states(), self.n_inputs());
        let (a, b, d) = match hold {
            Hold::Zoh => {
                let mut big = Mat::zeros(n + m, n + m);
                big.view_mut((0, 0), (n, n)).copy_from(self.a());
                big.view_mut((0, n), (n, m)).copy_from(self.b());
                big.view_mut((n, n), (m, m)).fill_with_identity();
                let l = logm(&big)?;
                let a = l.view((0, 0), (n, n)) / dt;
                let b = l.view((0, n), (n, m)) / dt;
                (a, b, self.d().clone())
            }
            Hold::Foh => {
                let a = logm(self.a())? / dt;
                let (phi, e1, e2) = foh_matrices(&a, &Mat::identity(n, n), dt);
                let rel = e1 + (&phi - Mat::identity(n, n)) * &e2;
                let b = rel
                    .lu()
                    .solve(self.b())
                    .ok_or(LtiError::Singular("d2c FOH: E1 + (Phi - I) E2"))?;
                let d = self.d() - self.c() * &e2 * &b;
                (a, b, d)
            }
        };
        self.retimed(a, b, self.c().clone(), d, Continuous)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::dmatrix;

    use crate::rng::SplitMix as Rng;

    /// A random matrix with spectrum roughly in the disc |s + 1.5| < 1 (circular law: uniform [-1,1]
    /// entries have variance 1/3).
    fn stable_a(rng: &mut Rng, n: usize) -> Mat {
        rng.matrix(n, n) * (3.0 / n as f64).sqrt() - Mat::identity(n, n) * 1.5
    }

    fn rel(a: &Mat, b: &Mat) -> f64 {
        (a - b).norm() / b.norm().max(f64::MIN_POSITIVE)
    }

    /// Largest entrywise relative error.
    fn entry_rel(a: &Mat, b: &Mat) -> f64 {
        a.iter()
            .zip(b.iter())
            .map(|(x, y)| (x - y).abs() / y.abs())
            .fold(0.0, f64::max)
    }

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

    /// Gauss–Legendre rule on [0, 1] (as used in logm): weights sum to 1 and t^15 integrates exactly
    /// to 1/16 (an 8-point rule is exact to degree 15).
    #[test]
    fn gauss_legendre_rule_is_exact_to_degree_15() {
        let mut sw = 0.0;
        let mut s15 = 0.0;
        for (&x, &w) in GL8_X.iter().zip(GL8_W.iter()) {
            for sgn in [-1.0, 1.0] {
                let t: f64 = 0.5 * (1.0 + sgn * x);
                sw += 0.5 * w;
                s15 += 0.5 * w * t.powi(15);
            }
        }
        assert!((sw - 1.0).abs() < 1e-15);
        assert!((s15 - 1.0 / 16.0).abs() < 1e-15);
    }

    /// logm known answers: log([[1, 1], [0, 1]]) = [[0, 1], [0, 0]] (N^2 = 0 ends the series
    /// log(I + N) = N - N^2/2 + ...); log of a rotation by t in (-pi, pi) is [[0, -t], [t, 0]];
    /// log(diag(e^2, e^-3)) = diag(2, -3); log I = 0.
    #[test]
    fn logm_known_answers() {
        let l = logm(&dmatrix![1.0, 1.0; 0.0, 1.0]).unwrap();
        assert!(
            (&l - dmatrix![0.0, 1.0; 0.0, 0.0]).abs().max() < 1e-14,
            "{l}"
        );
        for t in [0.1f64, 1.0, 3.0] {
            let l = logm(&dmatrix![t.cos(), -t.sin(); t.sin(), t.cos()]).unwrap();
            assert!(
                (&l - dmatrix![0.0, -t; t, 0.0]).abs().max() < 1e-13 * t.max(1.0),
                "t = {t}: {l}"
            );
        }
        let l = logm(&dmatrix![2f64.exp(), 0.0; 0.0, (-3f64).exp()]).unwrap();
        assert!(
            (&l - dmatrix![2.0, 0.0; 0.0, -3.0]).abs().max() < 1e-13,
            "{l}"
        );
        assert!(logm(&Mat::identity(4, 4)).unwrap().abs().max() < 1e-15);
    }

    #[test]
    fn logm_rejects_negative_real_and_zero_eigenvalues() {
        assert!(matches!(
            logm(&dmatrix![-1.0]),
            Err(LtiError::Precondition(_))
        ));
        assert!(matches!(
            logm(&dmatrix![-2.0, 0.0; 0.0, 3.0]),
            Err(LtiError::Precondition(_))
        ));
        assert!(logm(&dmatrix![0.0, 1.0; 0.0, 0.0]).is_err());
        assert!(matches!(
            logm(&dmatrix![f64::NAN]),
            Err(LtiError::NonFinite { .. })
        ));
    }

    /// logm(expm(X)) = X for seeded random X with ||X||_1 <= 2 < pi (so every eigenvalue has
    /// |Im| < pi and the principal logarithm is X itself).
    #[test]
    fn logm_inverts_expm_on_random_matrices() {
        let mut rng = Rng(0x5eed_0002);
        for n in [3, 8, 20] {
            for scale in [0.05, 0.7, 2.0] {
                let r = rng.matrix(n, n);
                let x = &r * (scale / norm1(&r));
                let l = logm(&expm(&x)).unwrap();
                assert!(
                    rel(&l, &x) < 1e-12,
                    "n = {n}, ||X|| = {scale}: {}",
                    rel(&l, &x)
                );
            }
        }
    }

    /// Scalar ZOH and FOH closed forms (Franklin, Powell & Workman, Digital Control, §6.3):
    /// Phi = e^{a dt}, Gamma = (e^{a dt} - 1)/a b, Gamma2 = b (e^{a dt} - 1 - a dt)/(a^2 dt).
    #[test]
    fn scalar_holds_match_closed_form() {
        for (a, b, dt) in [
            (-2.0, 3.0, 0.1),
            (0.5, -1.0, 0.02),
            (-40.0, 2.0, 0.05),
            (1e-3, 1.0, 0.01),
        ] {
            let (phi, g1, g2) = foh_matrices(&dmatrix![a], &dmatrix![b], dt);
            let e: f64 = (a * dt).exp();
            let em1 = (a * dt).exp_m1();
            assert!((phi[(0, 0)] - e).abs() < 1e-15 * e);
            assert!((g1[(0, 0)] - em1 / a * b).abs() < 1e-14 * (em1 / a * b).abs());
            let g2_ref = b * (em1 - a * dt) / (a * a * dt);
            assert!(
                (g2[(0, 0)] - g2_ref).abs() < 1e-9 * g2_ref.abs(),
                "a = {a}: {} vs {g2_ref}",
                g2[(0, 0)]
            );
            let (phi_z, g_z) = zoh_matrices(&dmatrix![a], &dmatrix![b], dt);
            // Different augmented matrices (n + m vs n + 2m): equal to rounding.
            assert!(
                (phi_z[(0, 0)] - phi[(0, 0)]).abs() < 1e-15 * e
                    && (g_z[(0, 0)] - g1[(0, 0)]).abs() < 1e-15 * g1[(0, 0)].abs()
            );
        }
    }

    /// Double integrator x1' = x2, x2' = u (closed form): Phi = [[1, dt], [0, 1]],
    /// Gamma = [dt^2/2, dt]; FOH Gamma2 = (1/dt) int_0^dt [dt - tau, 1] tau dtau = [dt^2/6, dt/2].
    #[test]
    fn double_integrator_matches_closed_form() {
        let (a, b) = (dmatrix![0.0, 1.0; 0.0, 0.0], dmatrix![0.0; 1.0]);
        for dt in [1e-3, 0.1, 2.0] {
            let (phi, g1, g2) = foh_matrices(&a, &b, dt);
            assert!((&phi - dmatrix![1.0, dt; 0.0, 1.0]).abs().max() < 1e-15 * dt.max(1.0));
            assert!(entry_rel(&g1, &dmatrix![dt * dt / 2.0; dt]) < 1e-14);
            assert!(entry_rel(&g2, &dmatrix![dt * dt / 6.0; dt / 2.0]) < 1e-14);
        }
    }

    /// Property: ZOH of a diagonal system is the scalar exponentials, Phi_ii = e^{a_i dt},
    /// Gamma_ij = (e^{a_i dt} - 1)/a_i B_ij, with zero off-diagonal Phi (seeded random cases).
    #[test]
    fn zoh_of_a_diagonal_system_is_the_scalar_exponentials() {
        let mut rng = Rng(0x5eed_0003);
        for _ in 0..20 {
            let n = 1 + (rng.next_u64() % 8) as usize;
            let m = 1 + (rng.next_u64() % 3) as usize;
            let dt = 0.001 + 0.2 * (rng.uniform() + 1.0);
            let diag: Vec<f64> = (0..n).map(|_| 10.0 * rng.uniform()).collect();
            let a = Mat::from_diagonal(&nalgebra::DVector::from_vec(diag.clone()));
            let b = rng.matrix(n, m);
            let (phi, g) = zoh_matrices(&a, &b, dt);
            for i in 0..n {
                let e = (diag[i] * dt).exp();
                assert!((phi[(i, i)] - e).abs() < 1e-14 * e, "phi {i}");
                for j in 0..n {
                    if j != i {
                        assert_eq!(phi[(i, j)], 0.0);
                    }
                }
                let f = (diag[i] * dt).exp_m1() / diag[i];
                for j in 0..m {
                    assert!(
                        (g[(i, j)] - f * b[(i, j)]).abs() < 1e-13 * (f * b[(i, j)]).abs() + 1e-300,
                        "gamma {i},{j}"
                    );
                }
            }
        }
    }

    /// The FOH raw recursion is exact for a ramp: x' = a x + b u with u(t) = u0 + r t has
    /// x(t) = e^{a t} x0 + b u0 (e^{a t} - 1)/a + b r (e^{a t} - 1 - a t)/a^2 (variation of constants).
    #[test]
    fn foh_raw_recursion_reproduces_the_ramp_response() {
        let (a, b, dt, x0, u0, r) = (-1.7, 2.5, 0.05, 0.3, -0.4, 1.3);
        let (phi, g1, g2) = foh_matrices(&dmatrix![a], &dmatrix![b], dt);
        let (phi, g1, g2) = (phi[(0, 0)], g1[(0, 0)], g2[(0, 0)]);
        let u = |k: usize| u0 + r * k as f64 * dt;
        let mut x = x0;
        for k in 0..200 {
            x = phi * x + g1 * u(k) + g2 * (u(k + 1) - u(k));
            let t = (k + 1) as f64 * dt;
            let exact = (a * t).exp() * x0
                + b * u0 * (a * t).exp_m1() / a
                + b * r * ((a * t).exp_m1() - a * t) / (a * a);
            assert!((x - exact).abs() < 1e-12, "k = {k}: {x} vs {exact}");
        }
    }

    fn random_system(rng: &mut Rng, n: usize, m: usize, p: usize) -> StateSpace<Continuous> {
        let a = stable_a(rng, n);
        StateSpace::new(
            a,
            rng.matrix(n, m),
            rng.matrix(p, n),
            rng.matrix(p, m),
            Continuous,
        )
        .unwrap()
    }

    /// The causal FOH state-space form (module docs) gives the same outputs as the raw physical-state
    /// recursion y[k] = C x[k] + D u[k] for an arbitrary input sequence, and its state is x - Gamma2 u.
    /// Also checks c2d_mixed: Gamma2 columns zeroed for the ZOH inputs.
    #[test]
    fn causal_foh_form_matches_raw_recursion_and_mixed_holds() {
        let mut rng = Rng(0x5eed_0004);
        let g = random_system(&mut rng, 6, 3, 2)
            .named(&["ail", "rud", "gust"], &["wrbm", "az"])
            .unwrap();
        let dt = 0.02;
        for holds in [vec![Hold::Foh; 3], vec![Hold::Zoh, Hold::Zoh, Hold::Foh]] {
            let sd = g.c2d_mixed(dt, &holds).unwrap();
            assert_eq!(sd.inputs(), g.inputs());
            assert_eq!(sd.outputs(), g.outputs());
            assert_eq!(sd.time().dt, dt);
            let (phi, g1, mut g2) = foh_matrices(g.a(), g.b(), dt);
            for (j, h) in holds.iter().enumerate() {
                if *h == Hold::Zoh {
                    g2.column_mut(j).fill(0.0);
                }
            }
            let us: Vec<nalgebra::DVector<f64>> = (0..41)
                .map(|_| nalgebra::DVector::from_fn(3, |_, _| rng.uniform()))
                .collect();
            let mut x = nalgebra::DVector::from_fn(6, |_, _| rng.uniform());
            let mut xi = &x - &g2 * &us[0];
            for k in 0..40 {
                let y_raw = g.c() * &x + g.d() * &us[k];
                let y_ss = sd.c() * &xi + sd.d() * &us[k];
                assert!(
                    (&y_raw - &y_ss).norm() < 1e-13 * y_raw.norm().max(1.0),
                    "k = {k}"
                );
                x = &phi * &x + &g1 * &us[k] + &g2 * (&us[k + 1] - &us[k]);
                xi = sd.a() * &xi + sd.b() * &us[k];
                assert!((&xi - (&x - &g2 * &us[k + 1])).norm() < 1e-13 * x.norm().max(1.0));
            }
        }
        // All-ZOH mixed equals ZOH c2d; a hold count mismatch is an error; a bad dt is an error.
        let z1 = g.c2d(dt, Hold::Zoh).unwrap();
        let z2 = g.c2d_mixed(dt, &[Hold::Zoh; 3]).unwrap();
        assert_eq!(z1, z2);
        assert_eq!(z1.d(), g.d());
        assert!(matches!(
            g.c2d_mixed(dt, &[Hold::Zoh]),
            Err(LtiError::Dimension { .. })
        ));
        assert!(matches!(
            g.c2d(0.0, Hold::Zoh),
            Err(LtiError::BadSampleTime(_))
        ));
        assert!(matches!(
            g.c2d(f64::NAN, Hold::Foh),
            Err(LtiError::BadSampleTime(_))
        ));
    }

    /// Property: c2d then d2c round-trips to 1e-9 relative (seeded random stable systems, both holds).
    #[test]
    fn c2d_d2c_round_trip() {
        let mut rng = Rng(0x5eed_0005);
        for (n, m, p, dt) in [
            (1, 1, 1, 0.1),
            (4, 2, 3, 0.05),
            (10, 3, 2, 0.2),
            (25, 3, 4, 0.01),
        ] {
            let g = random_system(&mut rng, n, m, p);
            for hold in [Hold::Zoh, Hold::Foh] {
                let back = g.c2d(dt, hold).unwrap().d2c(hold).unwrap();
                for (what, x, y) in [
                    ("A", back.a(), g.a()),
                    ("B", back.b(), g.b()),
                    ("C", back.c(), g.c()),
                    ("D", back.d(), g.d()),
                ] {
                    assert!(rel(x, y) < 1e-9, "n = {n}, {hold:?}, {what}: {}", rel(x, y));
                }
                assert_eq!(back.states(), g.states());
            }
        }
    }

    /// A discrete pole at z = -0.5 has no real continuous-time equivalent.
    #[test]
    fn d2c_rejects_negative_real_poles() {
        let s = StateSpace::new(
            dmatrix![-0.5],
            dmatrix![1.0],
            dmatrix![1.0],
            dmatrix![0.0],
            Discrete { dt: 0.1 },
        )
        .unwrap();
        assert!(matches!(s.d2c(Hold::Zoh), Err(LtiError::Precondition(_))));
        assert!(matches!(s.d2c(Hold::Foh), Err(LtiError::Precondition(_))));
    }
}
