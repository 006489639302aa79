//! Model reduction: minimal realisation, stable/unstable splitting, Hankel singular values and
//! balanced truncation.
//!
//! * [`minreal`]: orthogonal controllability staircase (A. Varga, "Numerically stable algorithm for
//!   standard controllability form determination", Electronics Letters 17(2):74-75, 1981; also
//!   P. Van Dooren, IEEE TAC 26(1):111-129, 1981): at each step an SVD of the current coupling
//!   block (`B`, then the sub-diagonal block `A_{k+1,k}`) decides its rank; the orthogonal
//!   complement of its range is rotated to the bottom, and the rank-deficient rows are zeroed. The
//!   states left when the rank drops to zero are uncontrollable and removed. The same on the dual
//!   `(A^T, C^T, B^T)` removes the unobservable states (Kalman decomposition).
//! * [`stable_unstable_split`]: ordered real Schur form (stable eigenvalues first,
//!   [`super::schur::reorder_schur`]) and decoupling of the two diagonal blocks by the Sylvester
//!   equation `T11 X - X T22 = -T12`, giving `G = G_s + G_u` (`D` goes to `G_s`).
//! * [`balred`]: balanced truncation by the square-root method (A. J. Laub, M. T. Heath,
//!   C. C. Paige and R. C. Ward, IEEE TAC 32(2):115-122, 1987; M. S. Tombs and I. Postlethwaite,
//!   Int. J. Control 46(4):1319-1330, 1987): Gramian factors `Wc = Lc Lc^T`, `Wo = Lo Lo^T` (from
//!   symmetric eigendecompositions, so semidefinite Gramians are fine), SVD `Lo^T Lc = U S V^T`,
//!   projections `Tl = S1^-1/2 U1^T Lo^T`, `Tr = Lc V1 S1^-1/2`, reduced `(Tl A Tr, Tl B, C Tr, D)`.
//!   The a-priori bound `||G - Gr||_inf <= 2 sum_{i>r} sigma_i` is Enns (1984) / Glover (1984),
//!   and holds in discrete time too (Al-Saggaf & Franklin, IEEE TAC 32(9):815-819, 1987).
//!   Unstable systems are split first and their unstable part is kept whole.
//!
//! Singular value decompositions use the one-sided Jacobi method ([`jacobi_svd`]; M. R. Hestenes,
//! J. SIAM 6(1):51-90, 1958; J. Demmel and K. Veselic, SIAM J. Matrix Anal. Appl. 13(4):1204-1245,
//! 1992), not nalgebra's `SVD`: when singular vectors are requested, nalgebra 0.35 can return
//! inaccurate singular values and vectors (dimforge/nalgebra issue #1172, open; a nearly rank-one
//! 3x2 block whose U came back 2e-3 off is in the tests), which broke the staircase.

use super::bdschur::solve_quasi_triangular_sylvester;
// Moved to `linalg` (shared with `bdschur`); this path is kept.
pub(crate) use super::linalg::jacobi_svd;
use super::linalg::psd_factor;
use super::lyap::gramians;
use super::schur::{eigenvalues_of_schur, householder_reflectors, reorder_schur, RealSchur};
use super::{LtiError, Mat, StateSpace, TimeDomain};
use nalgebra::Complex;

/// Stability margin used to classify eigenvalues: stable means `Re(lambda) < -1e-8 max(1, |lambda|)`
/// in continuous time and `|lambda| < 1 - 1e-8` in discrete time; everything else (including
/// integrators and eigenvalues on the unit circle) belongs to the unstable part.
pub const STABILITY_OFFSET: f64 = 1e-8;

/// A reduced-order system with its Hankel singular values and the a-priori error bound.
#[derive(Clone, Debug)]
pub struct Reduced<T: TimeDomain> {
    /// The reduced system (inputs and outputs as the original; states named `x1..`).
    pub system: StateSpace<T>,
    /// Hankel singular values of the original system, descending: `f64::INFINITY` once for each
    /// unstable state, then those of the stable part.
    pub hsv: Vec<f64>,
    /// `2 sum` of the discarded Hankel singular values: an upper bound on `||G - Gr||_inf` (same
    /// units as the system's gain).
    pub error_bound: f64,
}

/// Whether an eigenvalue belongs to the stable part (see [`STABILITY_OFFSET`]).
fn is_stable<T: TimeDomain>(time: T, l: Complex<f64>) -> bool {
    match time.sample_time() {
        None => l.re < -STABILITY_OFFSET * l.norm().max(1.0),
        Some(_) => l.norm() < 1.0 - STABILITY_OFFSET,
    }
}

/// Minimal realisation: removes the uncontrollable, then the unobservable states.
///
/// Rank decisions use singular values above `tol * max(||A||_F, ||B||_F)` (controllability) and
/// `tol * max(||A||_F, ||C||_F)` (observability); `tol` is relative, e.g. `1e-9` (MATLAB's
/// `minreal` uses `sqrt(eps)` ~ 1.5e-8). A system that is already minimal is returned unchanged;
/// otherwise the states are new orthogonal coordinates named `x1..`. `Err(Precondition)` if `tol`
/// is not finite and in (0, 1).
pub fn minreal<T: TimeDomain>(sys: &StateSpace<T>, tol: f64) -> Result<StateSpace<T>, LtiError> {
    if !(tol.is_finite() && tol > 0.0 && tol < 1.0) {
        return Err(LtiError::Precondition(format!(
            "minreal: tol must be in (0, 1), got {tol}"
        )));
    }
    let (a, b, c) = (sys.a().clone(), sys.b().clone(), sys.c().clone());
    let mut changed = false;
    let (a, b, c) = match controllable_part(&a, &b, &c, tol) {
        Some(r) => {
            changed = true;
            r
        }
        None => (a, b, c),
    };
    let (a, b, c) = match controllable_part(&a.transpose(), &c.transpose(), &b.transpose(), tol) {
        Some((at, ct, bt)) => {
            changed = true;
            (at.transpose(), bt.transpose(), ct.transpose())
        }
        None => (a, b, c),
    };
    if !changed {
        return Ok(sys.clone());
    }
    let names: Vec<String> = (1..=a.nrows()).map(|i| format!("x{i}")).collect();
    sys.with_matrices(a, b, c, sys.d().clone())?
        .with_state_names(&names)
}

/// Controllable part of `(A, B, C)` by the orthogonal staircase; `None` if fully controllable.
fn controllable_part(a: &Mat, b: &Mat, c: &Mat, tol: f64) -> Option<(Mat, Mat, Mat)> {
    let n = a.nrows();
    if n == 0 {
        return None;
    }
    let thresh = tol * a.norm().max(b.norm());
    let (mut a, mut b, mut c) = (a.clone(), b.clone(), c.clone());
    let mut offset = 0; // states found controllable so far
    let mut prev = (0, 0); // (first column, width) of the previous staircase block
    while offset < n {
        let rows = n - offset;
        let block = if offset == 0 {
            b.clone()
        } else {
            a.view((offset, prev.0), (rows, prev.1)).into_owned()
        };
        let rank = if block.ncols() == 0 {
            0
        } else {
            let (u, sv, _) = jacobi_svd(&block);
            let rank = sv.iter().filter(|&&s| s > thresh).count();
            if rank > 0 {
                let u1 = u.columns(0, rank).into_owned();
                // Z = H_0 H_1 .. with Z^T u1 = [R; 0]: A <- Z^T A Z, B <- Z^T B, C <- C Z on
                // the trailing `rows` coordinates.
                for h in householder_reflectors(&u1) {
                    h.apply_left(&mut a, offset);
                    h.apply_right(&mut a, offset);
                    h.apply_left(&mut b, offset);
                    h.apply_right(&mut c, offset);
                }
            }
            rank
        };
        // The coupling block below its rank is negligible: make it exactly zero.
        if offset == 0 {
            let w = b.ncols();
            b.view_mut((rank, 0), (n - rank, w)).fill(0.0);
        } else {
            a.view_mut((offset + rank, prev.0), (rows - rank, prev.1))
                .fill(0.0);
        }
        if rank == 0 {
            break;
        }
        prev = (offset, rank);
        offset += rank;
    }
    if offset == n {
        return None;
    }
    Some((
        a.view((0, 0), (offset, offset)).into_owned(),
        b.rows(0, offset).into_owned(),
        c.columns(0, offset).into_owned(),
    ))
}

/// Splits `G = G_s + G_u` into a stable part (carrying `D`) and an unstable part (zero `D`), by an
/// ordered real Schur form and Sylvester decoupling (see the module documentation and
/// [`STABILITY_OFFSET`]). States are named `xs1..` and `xu1..`; a system with no unstable (or no
/// stable) eigenvalue gives itself and an empty system. Errors: a refused Schur reordering (stable
/// and unstable eigenvalues too close to separate reliably) or a non-converging Schur form.
pub fn stable_unstable_split<T: TimeDomain>(
    sys: &StateSpace<T>,
) -> Result<(StateSpace<T>, StateSpace<T>), LtiError> {
    let (n, m, p) = (sys.n_states(), sys.n_inputs(), sys.n_outputs());
    let empty = |d: Mat| sys.with_matrices(Mat::zeros(0, 0), Mat::zeros(0, m), Mat::zeros(p, 0), d);
    let RealSchur { u: mut q, mut t } = RealSchur::new(sys.a(), "real Schur form of A")?;
    let select: Vec<bool> = eigenvalues_of_schur(&t)
        .iter()
        .map(|&l| is_stable(sys.time(), l))
        .collect();
    let ns = select.iter().filter(|&&s| s).count();
    if ns == n {
        return Ok((sys.clone(), empty(Mat::zeros(p, m))?));
    }
    if ns == 0 {
        let u = sys.with_matrices(
            sys.a().clone(),
            sys.b().clone(),
            sys.c().clone(),
            Mat::zeros(p, m),
        )?;
        return Ok((empty(sys.d().clone())?, u));
    }
    reorder_schur(&mut q, &mut t, &select)?;
    let nu = n - ns;
    let t11 = t.view((0, 0), (ns, ns)).into_owned();
    let t22 = t.view((ns, ns), (nu, nu)).into_owned();
    let rhs = -t.view((0, ns), (ns, nu)).into_owned();
    let x = solve_quasi_triangular_sylvester(&t11, &t22, &rhs, f64::INFINITY)
        .filter(|x| x.iter().all(|v| v.is_finite()))
        .ok_or(LtiError::Singular(
            "stable/unstable decoupling: Sylvester equation T11 X - X T22 = -T12",
        ))?;
    // x = Q [I X; 0 I] z: B~ = [I -X; 0 I] Q^T B, C~ = C Q [I X; 0 I].
    let bq = q.transpose() * sys.b();
    let cq = sys.c() * &q;
    let b1 = bq.rows(0, ns) - &x * bq.rows(ns, nu);
    let b2 = bq.rows(ns, nu).into_owned();
    let c1 = cq.columns(0, ns).into_owned();
    let c2 = cq.columns(0, ns) * &x + cq.columns(ns, nu);
    let names_s: Vec<String> = (1..=ns).map(|i| format!("xs{i}")).collect();
    let names_u: Vec<String> = (1..=nu).map(|i| format!("xu{i}")).collect();
    let gs = sys
        .with_matrices(t11, b1, c1, sys.d().clone())?
        .with_state_names(&names_s)?;
    let gu = sys
        .with_matrices(t22, b2, c2, Mat::zeros(p, m))?
        .with_state_names(&names_u)?;
    Ok((gs, gu))
}

/// Hankel singular values, descending: `f64::INFINITY` for each unstable state (as MATLAB `hsvd`),
/// then `sqrt(eig(Wc Wo))` of the stable part, computed as the singular values of `Lo^T Lc`.
pub fn hankel_singular_values<T: TimeDomain>(sys: &StateSpace<T>) -> Result<Vec<f64>, LtiError> {
    let (gs, gu) = stable_unstable_split(sys)?;
    let mut hsv = vec![f64::INFINITY; gu.n_states()];
    hsv.extend(stable_hsv_and_factors(&gs)?.0);
    Ok(hsv)
}

/// HSVs (descending) and the SVD pieces `(U, V)` of `Lo^T Lc`, with `(Lc, Lo)`, of a stable system.
#[allow(clippy::type_complexity)]
fn stable_hsv_and_factors<T: TimeDomain>(
    sys: &StateSpace<T>,
) -> Result<(Vec<f64>, Option<(Mat, Mat, Mat, Mat)>), LtiError> {
    if sys.n_states() == 0 {
        return Ok((Vec::new(), None));
    }
    let (wc, wo) = gramians(sys)?;
    let lc = psd_factor(&wc);
    let lo = psd_factor(&wo);
    let (u, hsv, v) = jacobi_svd(&(lo.transpose() * &lc));
    Ok((hsv, Some((u, v, lc, lo))))
}

/// Largest singular value of a complex matrix E = Er + i Ei: the real matrix [Er -Ei; Ei Er] has
/// the singular values of E, each twice. A row or column is its own Euclidean norm.
pub(crate) fn sigma_max(e: &nalgebra::DMatrix<Complex<f64>>) -> f64 {
    let (p, m) = e.shape();
    if p == 1 || m == 1 {
        return e.iter().map(|z| z.norm_sqr()).sum::<f64>().sqrt();
    }
    let big = Mat::from_fn(2 * p, 2 * m, |i, j| {
        let z = e[(i % p, j % m)];
        match (i < p, j < m) {
            (true, true) | (false, false) => z.re,
            (true, false) => -z.im,
            (false, true) => z.im,
        }
    });
    jacobi_svd(&big).1.first().copied().unwrap_or(0.0)
}

/// Balanced truncation to `order` states by the square-root method (module documentation).
///
/// `order` counts every kept state; the unstable part (see [`stable_unstable_split`]) is kept whole,
/// so `order` must be at least its size (`Err(Precondition)` otherwise). If the stable part has
/// fewer Hankel singular values above `n eps sigma_1` than the states asked for, only those are
/// kept (the others are numerically uncontrollable or unobservable). An `order` of at least
/// `n_states` returns the system unchanged with a zero bound.
pub fn balred<T: TimeDomain>(sys: &StateSpace<T>, order: usize) -> Result<Reduced<T>, LtiError> {
    let (gs, gu) = stable_unstable_split(sys)?;
    let nu = gu.n_states();
    if order < nu {
        return Err(LtiError::Precondition(format!(
            "balred: order {order} is below the {nu} unstable states, which are kept whole"
        )));
    }
    let (hsv_s, pieces) = stable_hsv_and_factors(&gs)?;
    let mut hsv = vec![f64::INFINITY; nu];
    hsv.extend(hsv_s.iter().copied());
    let ns = gs.n_states();
    let r_wanted = order - nu;
    if r_wanted >= ns {
        return Ok(Reduced {
            system: sys.clone(),
            hsv,
            error_bound: 0.0,
        });
    }
    let (u, v, lc, lo) = pieces.expect("a stable part with states has Gramian factors");
    let floor = ns as f64 * f64::EPSILON * hsv_s.first().copied().unwrap_or(0.0);
    let r = hsv_s.iter().take(r_wanted).filter(|&&s| s > floor).count();
    let s_inv_sqrt = Mat::from_diagonal(&nalgebra::DVector::from_iterator(
        r,
        hsv_s.iter().take(r).map(|s| 1.0 / s.sqrt()),
    ));
    let tl = &s_inv_sqrt * u.columns(0, r).transpose() * lo.transpose();
    let tr = &lc * v.columns(0, r) * &s_inv_sqrt;
    let ar = &tl * gs.a() * &tr;
    let br = &tl * gs.b();
    let cr = gs.c() * &tr;
    let error_bound = 2.0 * hsv_s[r..].iter().sum::<f64>();
    // Recombine with the unstable part: diag(Ar, Au), [Br; Bu], [Cr Cu], D.
    let k = r + nu;
    let (m, p) = (sys.n_inputs(), sys.n_outputs());
    let mut a = Mat::zeros(k, k);
    a.view_mut((0, 0), (r, r)).copy_from(&ar);
    a.view_mut((r, r), (nu, nu)).copy_from(gu.a());
    let mut b = Mat::zeros(k, m);
    b.view_mut((0, 0), (r, m)).copy_from(&br);
    b.view_mut((r, 0), (nu, m)).copy_from(gu.b());
    let mut c = Mat::zeros(p, k);
    c.view_mut((0, 0), (p, r)).copy_from(&cr);
    c.view_mut((0, r), (p, nu)).copy_from(gu.c());
    let names: Vec<String> = (1..=k).map(|i| format!("x{i}")).collect();
    let system = sys
        .with_matrices(a, b, c, sys.d().clone())?
        .with_state_names(&names)?;
    Ok(Reduced {
        system,
        hsv,
        error_bound,
    })
}

#[cfg(test)]
mod tests {
    use super::super::schur::tests::{assert_same_spectrum, Rng};
    use super::super::{block_diag, Continuous, Discrete};
    use super::*;
    use nalgebra::{dmatrix, DMatrix};

    fn response<T: TimeDomain>(g: &StateSpace<T>, w: f64) -> DMatrix<Complex<f64>> {
        match g.time().sample_time() {
            None => g.eval_dense(Complex::new(0.0, w)),
            Some(dt) => g.eval_dense(Complex::from_polar(1.0, w * dt)),
        }
    }

    /// Largest singular value of G1 - G2 on a dense grid: 0 and 600 log-spaced frequencies in
    /// [1e-3, 1e3] rad/s (continuous), or 600 points of the unit circle up to Nyquist (discrete).
    fn grid_hinf_of_difference<T: TimeDomain>(g1: &StateSpace<T>, g2: &StateSpace<T>) -> f64 {
        let ws: Vec<f64> = match g1.time().sample_time() {
            None => std::iter::once(0.0)
                .chain((0..600).map(|k| 10f64.powf(-3.0 + 6.0 * k as f64 / 599.0)))
                .collect(),
            Some(dt) => (0..600)
                .map(|k| std::f64::consts::PI / dt * k as f64 / 599.0)
                .collect(),
        };
        ws.iter()
            .map(|&w| sigma_max(&(response(g1, w) - response(g2, w))))
            .fold(0.0, f64::max)
    }

    /// One-sided Jacobi SVD: [3 0; 4 5] has A^T A = [25 20; 20 25] with eigenvalues 45 and 5, so
    /// singular values 3 sqrt(5) and sqrt(5) (by hand); the all-ones 3x5 matrix has the single
    /// nonzero singular value sqrt(15) (rank-one 1 1^T; the failing case of nalgebra issue #1172);
    /// and the nearly rank-one 3x2 block on which nalgebra 0.35's U was off by 2e-3 (and its
    /// sigma_1 by 7e-6) is reconstructed to working precision. Random shapes: U, V orthonormal, U S V^T = M.
    #[test]
    fn jacobi_svd_known_values_and_reconstruction() {
        let (_, s, _) = jacobi_svd(&dmatrix![3.0, 0.0; 4.0, 5.0]);
        assert!(
            (s[0] - 45f64.sqrt()).abs() < 1e-14 && (s[1] - 5f64.sqrt()).abs() < 1e-14,
            "{s:?}"
        );
        let (_, s, _) = jacobi_svd(&Mat::from_element(3, 5, 1.0));
        assert!(
            (s[0] - 15f64.sqrt()).abs() < 1e-14 && s[1..].iter().all(|&x| x < 1e-14),
            "{s:?}"
        );
        let blk = Mat::from_column_slice(
            3,
            2,
            &[
                -0.19037195035934926,
                -0.1979705285320595,
                -0.0985721578338308,
                0.059267837107136095,
                0.06163347601841568,
                0.030688127020640332,
            ],
        );
        let (u, s, _) = jacobi_svd(&blk);
        let resid = (&blk - u.column(0) * (u.column(0).transpose() * &blk)).norm();
        assert!(
            resid < 1e-14 && s[1] < 1e-14,
            "rank-one residual {resid:e}, s {s:?}"
        );
        // Its Frobenius norm is sigma_1 up to sigma_2^2 (nalgebra 0.35 gave 0.3056270, off by 7e-6).
        assert!(
            (s[0] - blk.norm()).abs() < 1e-15,
            "{} vs {}",
            s[0],
            blk.norm()
        );
        let mut rng = Rng(404);
        for (r, c) in [(1, 1), (5, 3), (3, 5), (12, 12), (7, 1), (1, 6)] {
            let mut m = rng.matrix(r, c);
            if r > 2 && c > 2 {
                let col = m.column(0) * 2.0 - m.column(1);
                m.column_mut(2).copy_from(&col); // rank deficient
            }
            let (u, s, v) = jacobi_svd(&m);
            let k = r.min(c);
            assert_eq!((u.shape(), s.len(), v.shape()), ((r, k), k, (c, k)));
            assert!(s.windows(2).all(|w| w[0] >= w[1]));
            let rec =
                &u * Mat::from_diagonal(&nalgebra::DVector::from_vec(s.clone())) * v.transpose();
            assert!((&rec - &m).norm() < 1e-14 * m.norm().max(1.0), "{r}x{c}");
            assert!((v.transpose() * &v - Mat::identity(k, k)).norm() < 1e-14);
            let nz = s.iter().filter(|&&x| x > 1e-13).count();
            let un = u.columns(0, nz).into_owned();
            assert!((un.transpose() * &un - Mat::identity(nz, nz)).norm() < 1e-13);
        }
    }

    fn max_rel_error<T: TimeDomain>(g1: &StateSpace<T>, g2: &StateSpace<T>) -> f64 {
        [0.0, 0.1, 0.9, 3.0, 17.0]
            .iter()
            .map(|&w| {
                let (a, b) = (response(g1, w), response(g2, w));
                (&a - &b).norm() / a.norm().max(1e-300)
            })
            .fold(0.0, f64::max)
    }

    /// Random stable continuous system: A = V (quasi triangular, eigenvalues in the left half plane) V^-1.
    fn random_stable(rng: &mut Rng, n: usize, m: usize, p: usize) -> StateSpace<Continuous> {
        let mut t = rng.matrix(n, n);
        for j in 0..n {
            for i in j + 1..n {
                t[(i, j)] = 0.0;
            }
            t[(j, j)] = -0.1 - 3.0 * rng.uniform().abs();
        }
        let v = Mat::identity(n, n) + rng.matrix(n, n) * (0.4 / (n as f64).sqrt());
        let a = &v * t * v.clone().try_inverse().unwrap();
        StateSpace::new(
            a,
            rng.matrix(n, m),
            rng.matrix(p, n),
            rng.matrix(p, m),
            Continuous,
        )
        .unwrap()
    }

    /// (s+1)/(s^2+3s+2) = 1/(s+2) (pole-zero cancellation at -1). Its controllable canonical
    /// form A = [0 1; -2 -3], B = [0; 1], C = [1 1] is unobservable; its transpose (observable
    /// canonical form) is uncontrollable. minreal leaves one state with A = -2 (closed form).
    #[test]
    fn minreal_removes_a_pole_zero_cancellation() {
        let a = dmatrix![0.0, 1.0; -2.0, -3.0];
        let (b, c, d) = (dmatrix![0.0; 1.0], dmatrix![1.0, 1.0], dmatrix![0.0]);
        let g = StateSpace::new(a.clone(), b.clone(), c.clone(), d.clone(), Continuous).unwrap();
        let gd =
            StateSpace::new(a.transpose(), c.transpose(), b.transpose(), d, Continuous).unwrap();
        for sys in [g, gd] {
            let r = minreal(&sys, 1e-9).unwrap();
            assert_eq!(r.n_states(), 1);
            assert!((r.a()[(0, 0)] + 2.0).abs() < 1e-12, "{}", r.a());
            for w in [0.0, 0.5, 4.0] {
                let s = Complex::new(0.0, w);
                let exact = Complex::new(1.0, 0.0) / (s + 2.0);
                assert!((r.eval_dense(s)[(0, 0)] - exact).norm() < 1e-12);
            }
        }
    }

    /// A minimal MIMO system of order 4 padded with 2 uncontrollable and 3 unobservable states,
    /// hidden by a random similarity: minreal recovers order 4 and the response.
    #[test]
    fn minreal_recovers_the_minimal_order() {
        let mut rng = Rng(12);
        let g = random_stable(&mut rng, 4, 2, 3);
        let (am, bm, cm) = (g.a().clone(), g.b().clone(), g.c().clone());
        let au = dmatrix![-0.5, 1.0; -1.0, -0.5];
        let ao = dmatrix![-4.0, 0.0, 0.0; 1.0, -2.0, 0.0; 0.0, 3.0, -7.0];
        let a = block_diag(&block_diag(&am, &au), &ao);
        let mut b = Mat::zeros(9, 2);
        b.view_mut((0, 0), (4, 2)).copy_from(&bm);
        b.view_mut((6, 0), (3, 2)).copy_from(&rng.matrix(3, 2));
        let mut c = Mat::zeros(3, 9);
        c.view_mut((0, 0), (3, 4)).copy_from(&cm);
        c.view_mut((0, 4), (3, 2)).copy_from(&rng.matrix(3, 2));
        let big = StateSpace::new(a, b, c, g.d().clone(), Continuous).unwrap();
        let tmix = Mat::identity(9, 9) + rng.matrix(9, 9) * 0.3;
        let big = big.similarity(&tmix).unwrap();
        let r = minreal(&big, 1e-9).unwrap();
        assert_eq!(r.n_states(), 4);
        let e = max_rel_error(&g, &r);
        assert!(e < 1e-9, "response error {e:e}");
        // A minimal system comes back unchanged, names included.
        let same = minreal(&g, 1e-9).unwrap();
        assert_eq!(same, g);
        assert!(minreal(&g, 0.0).is_err());
    }

    /// 1/(s+1): Wc = Wo = 1/2 (integral of e^{-2t}), so the HSV is sqrt(Wc Wo) = 1/2 exactly.
    /// 1/((s+1)(s+2)) = 1/(s+1) - 1/(s+2), realised as A = diag(-1, -2), B = [1; 1], C = [1 -1]:
    /// Wc = [1/2 1/3; 1/3 1/4], Wo = [1/2 -1/3; -1/3 1/4], and the eigenvalues of Wc Wo solve
    /// l^2 - (13/144) l + 1/5184 = 0, so HSV = sqrt((13 +- sqrt(153)) / 288) (by hand).
    /// Discrete x+ = a x + u, y = x: Wc = Wo = 1/(1 - a^2), HSV = 1/(1 - a^2) (geometric series).
    #[test]
    fn hankel_singular_values_known_answers() {
        let g = StateSpace::new(
            dmatrix![-1.0],
            dmatrix![1.0],
            dmatrix![1.0],
            dmatrix![0.0],
            Continuous,
        )
        .unwrap();
        let h = hankel_singular_values(&g).unwrap();
        assert_eq!(h.len(), 1);
        assert!((h[0] - 0.5).abs() < 1e-15);
        let g2 = StateSpace::new(
            dmatrix![-1.0, 0.0; 0.0, -2.0],
            dmatrix![1.0; 1.0],
            dmatrix![1.0, -1.0],
            dmatrix![0.0],
            Continuous,
        )
        .unwrap();
        let h = hankel_singular_values(&g2).unwrap();
        let s1 = ((13.0 + 153f64.sqrt()) / 288.0).sqrt();
        let s2 = ((13.0 - 153f64.sqrt()) / 288.0).sqrt();
        assert!(
            (h[0] - s1).abs() < 1e-14 && (h[1] - s2).abs() < 1e-14,
            "{h:?} vs {s1} {s2}"
        );
        let a = 0.5;
        let gd = StateSpace::new(
            dmatrix![a],
            dmatrix![1.0],
            dmatrix![1.0],
            dmatrix![0.0],
            Discrete { dt: 0.1 },
        )
        .unwrap();
        let h = hankel_singular_values(&gd).unwrap();
        assert!((h[0] - 1.0 / (1.0 - a * a)).abs() < 1e-14);
        // An unstable state counts as an infinite HSV.
        let gu = StateSpace::new(
            dmatrix![-1.0, 0.0; 0.0, 0.5],
            dmatrix![1.0; 1.0],
            dmatrix![1.0, 1.0],
            dmatrix![0.0],
            Continuous,
        )
        .unwrap();
        let h = hankel_singular_values(&gu).unwrap();
        assert_eq!(h[0], f64::INFINITY);
        assert!((h[1] - 0.5).abs() < 1e-14);
    }

    /// 1/((s+1)(s+2)) truncated to one state: the bound is 2 sigma_2 (closed form above) and the
    /// grid error respects it, and is at least sigma_2 (the Hankel-norm lower bound, Glover 1984).
    #[test]
    fn balred_second_order_known_bound() {
        let g = StateSpace::new(
            dmatrix![-1.0, 0.0; 0.0, -2.0],
            dmatrix![1.0; 1.0],
            dmatrix![1.0, -1.0],
            dmatrix![0.0],
            Continuous,
        )
        .unwrap();
        let red = balred(&g, 1).unwrap();
        let s2 = ((13.0 - 153f64.sqrt()) / 288.0).sqrt();
        assert!((red.error_bound - 2.0 * s2).abs() < 1e-14);
        assert_eq!(red.system.n_states(), 1);
        let err = grid_hinf_of_difference(&g, &red.system);
        assert!(
            err <= red.error_bound * (1.0 + 1e-9),
            "{err} > {}",
            red.error_bound
        );
        assert!(err >= s2 * (1.0 - 1e-6), "{err} < sigma_2 = {s2}");
    }

    /// Seeded random stable systems: the dense-grid error is within 2 * tail, and the reduced
    /// system is balanced: its Gramians are both diag(sigma_1..sigma_r) (independent check by the
    /// Lyapunov solver).
    #[test]
    fn balred_error_within_twice_the_tail() {
        let mut rng = Rng(1987);
        for (n, m, p, r) in [(12, 2, 3, 4), (20, 1, 1, 6), (9, 3, 2, 2)] {
            let g = random_stable(&mut rng, n, m, p);
            let red = balred(&g, r).unwrap();
            assert_eq!(red.system.n_states(), r);
            assert!(red.hsv.windows(2).all(|w| w[0] >= w[1]));
            let tail: f64 = red.hsv[r..].iter().sum();
            assert!((red.error_bound - 2.0 * tail).abs() <= 1e-14 * tail.max(1e-300) + 1e-300);
            let err = grid_hinf_of_difference(&g, &red.system);
            assert!(
                err <= red.error_bound * (1.0 + 1e-9),
                "n={n} r={r}: {err} > {}",
                red.error_bound
            );
            assert!(
                err >= red.hsv[r] * 0.5,
                "n={n} r={r}: error {err} implausibly below sigma_r+1 {}",
                red.hsv[r]
            );
            let (wc, wo) = gramians(&red.system).unwrap();
            let sig = Mat::from_diagonal(&nalgebra::DVector::from_row_slice(&red.hsv[..r]));
            assert!(
                (&wc - &sig).norm() < 1e-8 * red.hsv[0],
                "Wc not balanced: {:e}",
                (&wc - &sig).norm()
            );
            assert!(
                (&wo - &sig).norm() < 1e-8 * red.hsv[0],
                "Wo not balanced: {:e}",
                (&wo - &sig).norm()
            );
            // Full order: unchanged, zero bound.
            let full = balred(&g, n).unwrap();
            assert_eq!(full.system, g);
            assert_eq!(full.error_bound, 0.0);
        }
    }

    /// Discrete time: x+ = A x + B u with A Schur stable; the error bound also holds
    /// (Al-Saggaf & Franklin 1987), checked on the unit circle.
    #[test]
    fn balred_discrete_within_bound() {
        let mut rng = Rng(55);
        let gc = random_stable(&mut rng, 10, 2, 2);
        // A_d = 0.9 A / rho(A) + 0.05 I has its eigenvalues in the disc |z| <= 0.95.
        let t = RealSchur::new(gc.a(), "test").unwrap().t;
        let rho = eigenvalues_of_schur(&t)
            .iter()
            .map(|l| l.norm())
            .fold(0.0, f64::max);
        let ad = gc.a() * (0.9 / rho) + Mat::identity(10, 10) * 0.05;
        let g = StateSpace::new(
            ad,
            gc.b().clone(),
            gc.c().clone(),
            gc.d().clone(),
            Discrete { dt: 0.01 },
        )
        .unwrap();
        let red = balred(&g, 4).unwrap();
        let err = grid_hinf_of_difference(&g, &red.system);
        assert!(
            err <= red.error_bound * (1.0 + 1e-9),
            "{err} > {}",
            red.error_bound
        );
    }

    /// Unstable eigenvalues 0.5 and 0.2 +- 3i (by construction) are kept whole; the stable part is
    /// reduced; the split reproduces the response and puts exactly the unstable eigenvalues in G_u.
    #[test]
    fn split_and_unstable_balred() {
        let mut rng = Rng(321);
        let gs0 = random_stable(&mut rng, 8, 2, 2);
        let au = dmatrix![0.5, 1.0, -2.0; 0.0, 0.2, 3.0; 0.0, -3.0, 0.2];
        let a = block_diag(gs0.a(), &au);
        let b = Mat::from_fn(11, 2, |i, j| {
            if i < 8 {
                gs0.b()[(i, j)]
            } else {
                rng.uniform()
            }
        });
        let c = Mat::from_fn(2, 11, |i, j| {
            if j < 8 {
                gs0.c()[(i, j)]
            } else {
                rng.uniform()
            }
        });
        let tmix = Mat::identity(11, 11) + rng.matrix(11, 11) * 0.2;
        let g = StateSpace::new(a, b, c, gs0.d().clone(), Continuous)
            .unwrap()
            .similarity(&tmix)
            .unwrap();
        let (gs, gu) = stable_unstable_split(&g).unwrap();
        assert_eq!((gs.n_states(), gu.n_states()), (8, 3));
        let tu = RealSchur::new(gu.a(), "test").unwrap().t;
        let known = [
            Complex::new(0.5, 0.0),
            Complex::new(0.2, 3.0),
            Complex::new(0.2, -3.0),
        ];
        assert_same_spectrum(&eigenvalues_of_schur(&tu), &known, 1e-10);
        assert_eq!(gu.d(), &Mat::zeros(2, 2));
        for w in [0.0, 0.3, 2.9, 10.0] {
            let s = Complex::new(0.0, w);
            let sum = gs.eval_dense(s) + gu.eval_dense(s);
            let full = g.eval_dense(s);
            assert!((&sum - &full).norm() < 1e-10 * full.norm(), "w = {w}");
        }
        let red = balred(&g, 3 + 4).unwrap();
        assert_eq!(red.system.n_states(), 7);
        assert!(red.hsv[..3].iter().all(|h| h.is_infinite()) && red.hsv[3].is_finite());
        assert!((red.error_bound - 2.0 * red.hsv[7..].iter().sum::<f64>()).abs() < 1e-14);
        let err = grid_hinf_of_difference(&g, &red.system);
        assert!(
            err <= red.error_bound * (1.0 + 1e-9) + 1e-12,
            "{err} > {}",
            red.error_bound
        );
        assert!(matches!(balred(&g, 2), Err(LtiError::Precondition(_))));
        // Stable-only and unstable-only systems split trivially.
        let (s, u) = stable_unstable_split(&gs0).unwrap();
        assert_eq!((&s, u.n_states()), (&gs0, 0));
        assert_eq!(hankel_singular_values(&u).unwrap().len(), 0);
    }
}
