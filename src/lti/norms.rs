//! H-infinity and H2 norms of stable systems.
//!
//! **H-infinity** (continuous time): the two-step algorithm of N. A. Bruinsma and M. Steinbuch, "A
//! fast algorithm to compute the H-infinity-norm of a transfer function matrix", Systems & Control
//! Letters 14(4):287–293, 1990, and S. Boyd and V. Balakrishnan, "A regularity result for the
//! singular values of a transfer matrix and a quadratically convergent algorithm for computing its
//! L-infinity-norm", Systems & Control Letters 15(1):1–7, 1990. For `gamma > sigma_max(D)`,
//! `gamma` is a singular value of `G(j w)` exactly when `j w` is an eigenvalue of the Hamiltonian
//! (S. Boyd, V. Balakrishnan and P. Kabamba, "A bisection method for computing the H-infinity norm
//! of a transfer matrix and related problems", Math. Control Signals Systems 2:207–219, 1989,
//! Theorem 1)
//!
//! ```text
//! H(gamma) = [[ A + B R^-1 D^T C,          B R^-1 B^T                ],
//!             [ -C^T (I + D R^-1 D^T) C,   -(A + B R^-1 D^T C)^T     ]],   R = gamma^2 I - D^T D.
//! ```
//!
//! Starting from a lower bound (`sigma_max(D)`, `sigma_max(G(0))`, and `sigma_max(G(j w))` at the
//! pole frequencies `|lambda|` and `|Im lambda|`, Bruinsma & Steinbuch §3), each step takes
//! `gamma = (1 + 2 rel_tol) gamma_lb`, finds the imaginary-axis eigenvalues `j w_1 < ... < j w_k`
//! of `H(gamma)`, and raises `gamma_lb` to the largest `sigma_max(G(j w))` at the midpoints of
//! consecutive `w_i` (and at `w = 0`, the midpoint of the mirrored pair). No imaginary eigenvalue
//! means `||G||_inf < gamma`; the iteration converges quadratically (Boyd & Balakrishnan 1990).
//! Frequency responses are evaluated through the real Schur form `A = U T U^T`,
//! `G(s) = (C U) (s I - T)^-1 (U^T B) + D`, by quasi-triangular back substitution (O(n^2 m) each).
//!
//! **Discrete time** is mapped to continuous time by the bilinear transform `z = (1 + s) / (1 - s)`,
//! which maps the unit circle onto the imaginary axis with `e^(j theta) <-> j tan(theta / 2)`, so
//! the norm is unchanged and the peak `w_c` maps back to `omega = 2 atan(w_c) / dt` [rad/s]. With
//! `M = (I + A)^-1` (it exists for a stable system), the continuous realisation is
//! `Ac = M (A - I)`, `Bc = sqrt2 M B`, `Cc = sqrt2 C M`, `Dc = D - C M B` (derivation: write
//! `(z I - A)^-1 = (1 - s) (s I - Ac)^-1 M` and `(1 - s)(s I - Ac)^-1 = -I + 2 M (s I - Ac)^-1`).
//!
//! **H2**: `||G||_2^2 = trace(C Wc C^T)` with the controllability Gramian (continuous time; finite
//! only for `D = 0`), and `trace(C Wc C^T + D D^T)` in discrete time (the sum of the squared
//! Frobenius norms of the Markov parameters); K. Zhou, J. C. Doyle and K. Glover, Robust and
//! Optimal Control, Prentice Hall, 1996, Lemma 4.4 and §4.4.

use super::freq::HessForm;
use super::lyap::{blocks, dlyap_schur, lyap_schur};
use super::schur::{eigenvalues, RealSchur};
use super::{LtiError, Mat, StateSpace, TimeDomain};
use nalgebra::{Complex, DMatrix};

/// The H-infinity norm and the frequency at which it is attained.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct HinfNorm {
    /// `||G||_inf = sup_w sigma_max(G(j w))` (continuous) or `sup_theta sigma_max(G(e^(j theta)))`
    /// (discrete), in output units per input unit. A lower bound within `rel_tol` of the true
    /// norm: the norm lies in `[value, (1 + 2 rel_tol) value]`.
    pub value: f64,
    /// Angular frequency of the peak [rad/s]: in `[0, inf]` for a continuous system (`inf` when the
    /// supremum is the feedthrough `sigma_max(D)` approached at infinite frequency), in
    /// `[0, pi / dt]` for a discrete one (`pi / dt` is the Nyquist frequency).
    pub omega_rad_s: f64,
}

/// Evaluates `G(s) = Ct (s I - T)^-1 Bt + D` with `T` upper quasi-triangular.
struct SchurEval {
    /// T transposed, so that row i of T is a contiguous column.
    tt: Mat,
    t: Mat,
    blocks: Vec<(usize, usize)>,
    bt: Mat,
    ct: Mat,
    d: Mat,
}

impl SchurEval {
    fn new(sch: &RealSchur, b: &Mat, c: &Mat, d: &Mat) -> Self {
        Self {
            tt: sch.t.transpose(),
            t: sch.t.clone(),
            blocks: blocks(&sch.t),
            bt: sch.u.transpose() * b,
            ct: c * &sch.u,
            d: d.clone(),
        }
    }

    /// `G(s)` (p x m); non-finite entries when `s` is an eigenvalue of `T`.
    fn eval(&self, s: Complex<f64>) -> DMatrix<Complex<f64>> {
        let n = self.t.nrows();
        let (p, m) = self.d.shape();
        let mut y = vec![Complex::new(0.0, 0.0); n * m];
        let tts = self.tt.as_slice();
        for col in 0..m {
            let yc = &mut y[col * n..(col + 1) * n];
            for &(i0, sz) in self.blocks.iter().rev() {
                // rhs_I = Bt_I + sum_{k > I} T[I, k] y_k
                let mut rhs = [Complex::new(0.0, 0.0); 2];
                for (ii, r) in rhs.iter_mut().enumerate().take(sz) {
                    let row = i0 + ii;
                    let trow = &tts[row * n + i0 + sz..(row + 1) * n];
                    let mut acc = Complex::new(self.bt[(row, col)], 0.0);
                    for (tv, yv) in trow.iter().zip(&yc[i0 + sz..]) {
                        acc += yv * *tv;
                    }
                    *r = acc;
                }
                if sz == 1 {
                    yc[i0] = rhs[0] / (s - self.t[(i0, i0)]);
                } else {
                    // (s I - T_II) y_I = rhs by Cramer's rule.
                    let m11 = s - self.t[(i0, i0)];
                    let m12 = Complex::new(-self.t[(i0, i0 + 1)], 0.0);
                    let m21 = Complex::new(-self.t[(i0 + 1, i0)], 0.0);
                    let m22 = s - self.t[(i0 + 1, i0 + 1)];
                    let det = m11 * m22 - m12 * m21;
                    yc[i0] = (rhs[0] * m22 - m12 * rhs[1]) / det;
                    yc[i0 + 1] = (m11 * rhs[1] - m21 * rhs[0]) / det;
                }
            }
        }
        DMatrix::from_fn(p, m, |i, j| {
            let mut acc = Complex::new(self.d[(i, j)], 0.0);
            for k in 0..n {
                acc += y[j * n + k] * self.ct[(i, k)];
            }
            acc
        })
    }

    /// `sigma_max(G(j w))`.
    fn sigma_max(&self, w: f64) -> f64 {
        sigma_max_complex(self.eval(Complex::new(0.0, w)))
    }
}

fn sigma_max_complex(g: DMatrix<Complex<f64>>) -> f64 {
    if g.is_empty() {
        return 0.0;
    }
    if g.len() == 1 {
        return g[(0, 0)].norm();
    }
    g.singular_values().iter().fold(0.0, |s: f64, v| s.max(*v))
}

fn sigma_max_real(d: &Mat) -> f64 {
    if d.is_empty() {
        return 0.0;
    }
    if d.len() == 1 {
        return d[(0, 0)].abs();
    }
    d.singular_values().iter().fold(0.0, |s: f64, v| s.max(*v))
}

/// The Hamiltonian `H(gamma)` of Boyd, Balakrishnan & Kabamba (1989), for `gamma > sigma_max(D)`.
fn hamiltonian(a: &Mat, b: &Mat, c: &Mat, d: &Mat, gamma: f64) -> Option<Mat> {
    let n = a.nrows();
    let m = b.ncols();
    let r = Mat::identity(m, m) * (gamma * gamma) - d.transpose() * d;
    let ri = r.cholesky()?.inverse();
    let h11 = a + b * &ri * d.transpose() * c;
    let h12 = b * &ri * b.transpose();
    let p = d.nrows();
    let h21 = -(c.transpose() * (Mat::identity(p, p) + d * &ri * d.transpose()) * c);
    let mut h = Mat::zeros(2 * n, 2 * n);
    h.view_mut((0, 0), (n, n)).copy_from(&h11);
    h.view_mut((0, n), (n, n)).copy_from(&h12);
    h.view_mut((n, 0), (n, n)).copy_from(&h21);
    h.view_mut((n, n), (n, n)).copy_from(&(-h11.transpose()));
    Some(h)
}

/// Largest number of Bruinsma–Steinbuch steps; the iteration converges quadratically and stops
/// on its own long before.
const MAX_ITER: usize = 60;

/// H-infinity norm of a continuous realisation with stable `A` (Schur form given), with
/// `sigma(w)` = `sigma_max(G(j w))` of the system whose norm is sought (`w = inf` included).
///
/// `sigma` is the realisation itself ([`SchurEval`]) for a continuous system; for a discrete one
/// it evaluates the discrete realisation at `z = (1 + j w) / (1 - j w)` (Laub's Hessenberg method,
/// [`super::freq`]), and `(a, b, c, d)` (the bilinear transform) serve only to locate the
/// frequencies through the Hamiltonian. The bilinear transform is an unstructured rounding
/// perturbation of size `eps ||M||` (`M = (I + A)^-1`) and the Schur form of `Ac` another one of
/// size `eps ||Ac||`: for a system whose transfer function is zero by an exact cancellation (an
/// MDF's own residual `R_ii = Q_i V_i`, whose lightly damped model modes `Q_i` makes unobservable)
/// such a perturbation breaks the cancellation, and its response at those modes is rounding times
/// the large internal gains. Measured on the reference family's `R_ii` (136 states, 400-point grid
/// peak 4e-12, 6e-13, 3e-12) at their peak near 0.21 rad/s: 2.0e-8, 1.4e-7, 3.7e-7 through the
/// Schur form of `Ac` (backward error `||U T U^T - Ac|| = 2e-10 = 4e-15 ||Ac||`, `||Ac||` up to
/// 1.2e5), 9e-12, 5e-12, 2e-11 by a dense solve of `(Ac, Bc, Cc, Dc)`, 2e-12, 2e-12, 4e-12 by a
/// dense solve of the discrete realisation, 4e-12, 4e-13, 3e-12 by the Hessenberg form of the
/// balanced discrete `A` (used here). The norms of the other, well-conditioned systems agree.
fn hinf_continuous(
    a: &Mat,
    b: &Mat,
    c: &Mat,
    d: &Mat,
    sch: &RealSchur,
    rel_tol: f64,
    sigma: &dyn Fn(f64) -> f64,
) -> Result<HinfNorm, LtiError> {
    if a.nrows() == 0 {
        return Ok(HinfNorm {
            value: sigma(f64::INFINITY),
            omega_rad_s: 0.0,
        });
    }
    // Initial lower bound: infinite frequency, DC, and the pole frequencies.
    let mut best = HinfNorm {
        value: sigma(f64::INFINITY),
        omega_rad_s: f64::INFINITY,
    };
    // The Hamiltonian needs gamma > sigma_max(D) of the realisation it is built from.
    let sigma_d = sigma_max_real(d);
    let try_w = |w: f64, best: &mut HinfNorm| {
        let s = sigma(w);
        if s > best.value {
            *best = HinfNorm {
                value: s,
                omega_rad_s: w,
            };
        }
    };
    try_w(0.0, &mut best);
    for l in sch.eigenvalues() {
        if l.im >= 0.0 {
            try_w(l.norm(), &mut best);
            if l.im > 0.0 {
                try_w(l.im, &mut best);
            }
        }
    }
    if best.value == 0.0 {
        return Ok(HinfNorm {
            value: 0.0,
            omega_rad_s: 0.0,
        });
    }
    for _ in 0..MAX_ITER {
        let gamma = (1.0 + 2.0 * rel_tol) * best.value.max(sigma_d);
        let h = hamiltonian(a, b, c, d, gamma)
            .ok_or(LtiError::Singular("H-infinity: gamma^2 I - D^T D"))?;
        let hn = h.norm();
        // Eigenvalues only, so balanced first: the Hamiltonian's blocks are scaled very differently.
        let eig = eigenvalues(&h)?;
        // Eigenvalues within rounding of the imaginary axis. A spurious one (a lightly damped
        // eigenvalue) only costs an evaluation: the midpoint test below rejects it.
        let mut ws: Vec<f64> = eig
            .iter()
            .filter(|l| l.im >= 0.0 && l.re.abs() <= 1e-6 * l.norm() + 1e-10 * hn)
            .map(|l| l.im)
            .collect();
        if ws.is_empty() {
            break;
        }
        ws.sort_by(f64::total_cmp);
        let mut mids = vec![0.0];
        mids.extend(ws.windows(2).map(|p| 0.5 * (p[0] + p[1])));
        let before = best.value;
        for w in mids {
            try_w(w, &mut best);
        }
        if best.value <= before {
            break;
        }
    }
    Ok(best)
}

fn check_tol(rel_tol: f64) -> Result<(), LtiError> {
    if !(rel_tol > 0.0 && rel_tol < 1.0) {
        return Err(LtiError::Precondition(format!(
            "H-infinity norm: rel_tol must lie in (0, 1), got {rel_tol}"
        )));
    }
    Ok(())
}

/// Stability check shared by both norms; returns the Schur form of A.
fn stable_schur<T: TimeDomain>(sys: &StateSpace<T>, norm: &str) -> Result<RealSchur, LtiError> {
    let sch = RealSchur::new(sys.a(), "real Schur form of A")?;
    let discrete = sys.time().sample_time().is_some();
    for l in sch.eigenvalues() {
        let unstable = if discrete {
            l.norm() >= 1.0
        } else {
            l.re >= 0.0
        };
        if unstable {
            return Err(LtiError::Precondition(format!(
                "{norm} norm needs a stable system (the L-infinity/L2 norm of an unstable one is a \
                 different quantity), but A has the eigenvalue {} {:+}i",
                l.re, l.im
            )));
        }
    }
    Ok(sch)
}

/// H-infinity norm of a stable system and the frequency of its peak (Bruinsma–Steinbuch; discrete
/// systems through the bilinear transform, see the module documentation).
///
/// `rel_tol` in (0, 1), e.g. 1e-9: the returned `value` is attained at `omega_rad_s` and the norm
/// lies within `[value, (1 + 2 rel_tol) value]`. Errors: `Precondition` for an unstable system
/// (any eigenvalue with `Re >= 0`, or `|lambda| >= 1` in discrete time) or a bad `rel_tol`;
/// `NotConverged` if an eigenvalue computation fails.
pub fn hinf_norm<T: TimeDomain>(sys: &StateSpace<T>, rel_tol: f64) -> Result<HinfNorm, LtiError> {
    check_tol(rel_tol)?;
    let sch = stable_schur(sys, "H-infinity")?;
    match sys.time().sample_time() {
        None => {
            let ev = SchurEval::new(&sch, sys.b(), sys.c(), sys.d());
            let d_gain = sigma_max_real(sys.d());
            let sigma = |w: f64| {
                if w.is_finite() {
                    ev.sigma_max(w)
                } else {
                    d_gain
                }
            };
            hinf_continuous(sys.a(), sys.b(), sys.c(), sys.d(), &sch, rel_tol, &sigma)
        }
        Some(dt) => {
            let n = sys.n_states();
            let id = Mat::identity(n, n);
            let m = (sys.a() + &id)
                .try_inverse()
                .ok_or(LtiError::Singular("bilinear transform: I + A"))?;
            let s2 = std::f64::consts::SQRT_2;
            let ac = &m * (sys.a() - &id);
            let bc = &m * sys.b() * s2;
            let cc = sys.c() * &m * s2;
            let dc = sys.d() - sys.c() * &m * sys.b();
            let sch_c = RealSchur::new(&ac, "real Schur form of the bilinear-transformed A")?;
            // The discrete response at z = (1 + j w) / (1 - j w) = e^(j 2 atan w) (z = -1 at w = inf).
            let hf = HessForm::new(sys.a(), sys.b(), sys.c(), sys.d());
            let sigma = |w: f64| {
                let z = if w.is_finite() {
                    Complex::new(1.0, w) / Complex::new(1.0, -w)
                } else {
                    Complex::new(-1.0, 0.0)
                };
                sigma_max_complex(hf.eval(z))
            };
            let h = hinf_continuous(&ac, &bc, &cc, &dc, &sch_c, rel_tol, &sigma)?;
            // e^(j theta) <-> j tan(theta / 2); atan(inf) = pi / 2 gives the Nyquist frequency.
            Ok(HinfNorm {
                value: h.value,
                omega_rad_s: 2.0 * h.omega_rad_s.atan() / dt,
            })
        }
    }
}

/// [`hinf_norm`] of a stable continuous system, under the name the structured synthesis and its
/// tests know. Once a fallback (nalgebra's Schur iteration, then the crate's own where nalgebra's
/// stalled); since there is one real Schur path ([`RealSchur`], [`eigenvalues`]) it is the same
/// computation as [`hinf_norm`].
pub fn hinf_norm_fallback(
    sys: &StateSpace<crate::lti::Continuous>,
    rel_tol: f64,
) -> Result<HinfNorm, LtiError> {
    hinf_norm(sys, rel_tol)
}

/// H2 norm of a stable system: `sqrt(trace(C Wc C^T))` in continuous time (requires `D = 0`,
/// otherwise the norm is infinite and this is `Err(Precondition)`), `sqrt(trace(C Wc C^T + D D^T))`
/// in discrete time (no sample-time scaling: the root sum of squares of the impulse response).
/// Units: output unit per input unit times s^-1/2 (continuous); output per input (discrete).
pub fn h2_norm<T: TimeDomain>(sys: &StateSpace<T>) -> Result<f64, LtiError> {
    let sch = stable_schur(sys, "H2")?;
    let bb = sys.b() * sys.b().transpose();
    let (c, d) = (sys.c(), sys.d());
    let v = match sys.time().sample_time() {
        None => {
            if d.iter().any(|v| *v != 0.0) {
                return Err(LtiError::Precondition(
                    "H2 norm of a continuous system with nonzero feedthrough D is infinite"
                        .to_string(),
                ));
            }
            let wc = lyap_schur(&sch, &bb, false)?;
            (c * wc * c.transpose()).trace()
        }
        Some(_) => {
            let wc = dlyap_schur(&sch, &bb, false)?;
            (c * wc * c.transpose()).trace() + d.norm_squared()
        }
    };
    Ok(v.max(0.0).sqrt())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::lti::lyap::tests::{random_schur_stable, random_stable, SplitMix};
    use crate::lti::{Continuous, Discrete};
    use nalgebra::dmatrix;

    fn resonance(zeta: f64) -> StateSpace<Continuous> {
        // 1 / (s^2 + 2 zeta s + 1) in controllable canonical form.
        StateSpace::new(
            dmatrix![0.0, 1.0; -1.0, -2.0 * zeta],
            dmatrix![0.0; 1.0],
            dmatrix![1.0, 0.0],
            dmatrix![0.0],
            Continuous,
        )
        .unwrap()
    }

    fn sigma_dense<T: TimeDomain>(sys: &StateSpace<T>, z: Complex<f64>) -> f64 {
        sigma_max_complex(sys.eval_dense(z))
    }

    /// |G(j w)|^2 = 1 / ((1 - w^2)^2 + 4 zeta^2 w^2) peaks at w = sqrt(1 - 2 zeta^2) with value
    /// 1 / (2 zeta sqrt(1 - zeta^2)) when zeta < 1/sqrt 2, and at w = 0 with value 1 otherwise
    /// (differentiate the denominator; e.g. Ogata, Modern Control Engineering, 5th ed., §7-2).
    #[test]
    fn second_order_resonance_peak() {
        for zeta in [0.05, 0.2, 0.5] {
            let h = hinf_norm(&resonance(zeta), 1e-10).unwrap();
            let want = 1.0 / (2.0 * zeta * (1.0 - zeta * zeta).sqrt());
            let w = (1.0 - 2.0 * zeta * zeta).sqrt();
            assert!(
                (h.value - want).abs() < 1e-9 * want,
                "zeta {zeta}: {} vs {want}",
                h.value
            );
            // The peak is flat: the frequency is known to about sqrt(rel_tol).
            assert!(
                (h.omega_rad_s - w).abs() < 1e-4,
                "zeta {zeta}: {} vs {w}",
                h.omega_rad_s
            );
        }
        for zeta in [0.75, 1.0, 2.0] {
            let h = hinf_norm(&resonance(zeta), 1e-10).unwrap();
            assert!((h.value - 1.0).abs() < 1e-9, "zeta {zeta}: {}", h.value);
            assert!(h.omega_rad_s.abs() < 1e-4, "zeta {zeta}: {}", h.omega_rad_s);
        }
    }

    /// H2 of 1/(s + a): integral of exp(-2 a t) is 1 / (2 a), so ||G||_2 = 1 / sqrt(2 a).
    /// The resonance: ||G||_2^2 = 1 / (4 zeta) (Wc = diag(1/(4 zeta), 1/(4 zeta)), companion form
    /// Gramian diag(1/(2 a0 a1), 1/(2 a1)) with a0 = 1, a1 = 2 zeta).
    #[test]
    fn h2_closed_forms() {
        for a in [0.5, 3.0] {
            let g = StateSpace::new(
                dmatrix![-a],
                dmatrix![1.0],
                dmatrix![1.0],
                dmatrix![0.0],
                Continuous,
            )
            .unwrap();
            assert!((h2_norm(&g).unwrap() - 1.0 / (2.0 * a).sqrt()).abs() < 1e-14);
        }
        let zeta = 0.3;
        assert!((h2_norm(&resonance(zeta)).unwrap() - (1.0 / (4.0 * zeta)).sqrt()).abs() < 1e-13);
        let g = StateSpace::new(
            dmatrix![-1.0],
            dmatrix![1.0],
            dmatrix![1.0],
            dmatrix![0.5],
            Continuous,
        )
        .unwrap();
        assert!(matches!(h2_norm(&g), Err(LtiError::Precondition(_))));
    }

    /// b / (z - a): |G(e^(j theta))| = |b| / |e^(j theta) - a| is largest at theta = 0 for a > 0
    /// (|b| / (1 - a)) and at theta = pi for a < 0 (|b| / (1 + a)); the impulse response b a^(k-1)
    /// has the energy b^2 / (1 - a^2) (geometric series).
    #[test]
    fn discrete_first_order_norms() {
        let dt = 0.01;
        for (a, b) in [(0.7, 2.0), (-0.6, -1.5), (0.95, 0.1)] {
            let g = StateSpace::new(
                dmatrix![a],
                dmatrix![b],
                dmatrix![1.0],
                dmatrix![0.0],
                Discrete { dt },
            )
            .unwrap();
            let h = hinf_norm(&g, 1e-10).unwrap();
            let want = b.abs() / (1.0 - f64::abs(a));
            assert!(
                (h.value - want).abs() < 1e-9 * want,
                "a {a}: {} vs {want}",
                h.value
            );
            let w_want = if a > 0.0 {
                0.0
            } else {
                std::f64::consts::PI / dt
            };
            assert!(
                (h.omega_rad_s - w_want).abs() < 1e-6 / dt,
                "a {a}: {} vs {w_want}",
                h.omega_rad_s
            );
            let h2 = h2_norm(&g).unwrap();
            assert!((h2 - b.abs() / (1.0 - a * a).sqrt()).abs() < 1e-13);
        }
    }

    /// gamma = sigma_i(G(j w0)) makes j w0 an eigenvalue of H(gamma) (Boyd, Balakrishnan & Kabamba
    /// 1989, Theorem 1), here with a nonzero D.
    #[test]
    fn hamiltonian_eigenvalue_at_singular_value() {
        let mut rng = SplitMix(11);
        let a = random_stable(&mut rng, 5, 0.3);
        let (b, c, d) = (rng.matrix(5, 2), rng.matrix(3, 5), rng.matrix(3, 2) * 0.3);
        let sys = StateSpace::new(a.clone(), b.clone(), c.clone(), d.clone(), Continuous).unwrap();
        let w0 = 1.3;
        let sv = sys.eval_dense(Complex::new(0.0, w0)).singular_values();
        let gamma = sv.max();
        assert!(gamma > sigma_max_real(&d));
        let h = hamiltonian(&a, &b, &c, &d, gamma).unwrap();
        let eig = RealSchur::new(&h, "test").unwrap().eigenvalues();
        let dist = eig
            .iter()
            .map(|l| (l - Complex::new(0.0, w0)).norm())
            .fold(f64::INFINITY, f64::min);
        assert!(dist < 1e-6, "closest eigenvalue to j w0 at distance {dist}");
    }

    /// The Schur-form evaluator agrees with the dense complex solve of ss.rs.
    #[test]
    fn schur_evaluator_matches_dense_solve() {
        let mut rng = SplitMix(21);
        let a = random_stable(&mut rng, 12, 0.1);
        let sys = StateSpace::new(
            a.clone(),
            rng.matrix(12, 3),
            rng.matrix(2, 12),
            rng.matrix(2, 3),
            Continuous,
        )
        .unwrap();
        let ev = SchurEval::new(
            &RealSchur::new(&a, "test").unwrap(),
            sys.b(),
            sys.c(),
            sys.d(),
        );
        for w in [0.0, 0.3, 1.0, 7.0] {
            let s = Complex::new(0.1, w);
            let diff = (ev.eval(s) - sys.eval_dense(s)).norm();
            assert!(diff < 1e-12 * sys.eval_dense(s).norm(), "w {w}: {diff}");
        }
    }

    fn random_system(rng: &mut SplitMix, n: usize, m: usize, p: usize) -> StateSpace<Continuous> {
        // Lightly damped modes make a sharp, nontrivial peak.
        let a = random_stable(rng, n, 0.02);
        StateSpace::new(
            a,
            rng.matrix(n, m),
            rng.matrix(p, n),
            rng.matrix(p, m) * 0.1,
            Continuous,
        )
        .unwrap()
    }

    /// Invariant: a similarity transform does not change the norm (seeded property test).
    #[test]
    fn hinf_invariant_under_similarity() {
        let mut rng = SplitMix(31);
        for trial in 0..5 {
            let sys = random_system(&mut rng, 6 + 2 * trial, 2, 3);
            let t = Mat::identity(sys.n_states(), sys.n_states())
                + rng.matrix(sys.n_states(), sys.n_states()) * 0.3;
            let h1 = hinf_norm(&sys, 1e-10).unwrap();
            let h2 = hinf_norm(&sys.similarity(&t).unwrap(), 1e-10).unwrap();
            assert!(
                (h1.value - h2.value).abs() < 1e-8 * h1.value,
                "trial {trial}: {} vs {}",
                h1.value,
                h2.value
            );
            let hd = hinf_norm(&discrete(&sys, 0.05), 1e-10).unwrap();
            let hd2 = hinf_norm(&discrete(&sys, 0.05).similarity(&t).unwrap(), 1e-10).unwrap();
            assert!(
                (hd.value - hd2.value).abs() < 1e-8 * hd.value,
                "trial {trial}: {} vs {}",
                hd.value,
                hd2.value
            );
        }
    }

    /// A stable discrete system from a continuous one by the forward map A_d = I + dt A scaled into
    /// the unit disc (any Schur-stable matrix will do for these invariants).
    fn discrete(sys: &StateSpace<Continuous>, dt: f64) -> StateSpace<Discrete> {
        let n = sys.n_states();
        let ad = Mat::identity(n, n) + sys.a() * 0.5;
        let rho = RealSchur::new(&ad, "test")
            .unwrap()
            .eigenvalues()
            .iter()
            .map(|l| l.norm())
            .fold(0.0, f64::max);
        let ad = ad * (0.97 / rho.max(0.97));
        StateSpace::new(
            ad,
            sys.b().clone(),
            sys.c().clone(),
            sys.d().clone(),
            Discrete { dt },
        )
        .unwrap()
    }

    /// The norm bounds a dense frequency grid from above and matches a fine grid around the peak
    /// to 1e-6 relative (independent evaluation by the dense complex solve of ss.rs).
    #[test]
    fn hinf_bounds_dense_grid() {
        let mut rng = SplitMix(41);
        for trial in 0..4 {
            let sys = random_system(&mut rng, 8, 2, 2);
            let h = hinf_norm(&sys, 1e-10).unwrap();
            let grid_max = (0..2000)
                .map(|k| 10f64.powf(-2.0 + 4.0 * k as f64 / 1999.0))
                .map(|w| sigma_dense(&sys, Complex::new(0.0, w)))
                .fold(0.0, f64::max);
            assert!(
                h.value >= grid_max * (1.0 - 1e-12),
                "trial {trial}: {} < grid {grid_max}",
                h.value
            );
            let w0 = h.omega_rad_s;
            assert!(w0.is_finite());
            let fine = (0..2001)
                .map(|k| w0 * (1.0 + 1e-3 * (k as f64 - 1000.0) / 1000.0))
                .map(|w| sigma_dense(&sys, Complex::new(0.0, w)))
                .fold(0.0, f64::max);
            assert!(
                h.value >= fine * (1.0 - 1e-12) && h.value - fine < 1e-6 * h.value,
                "trial {trial}"
            );
            // Discrete: grid over the unit circle up to Nyquist.
            let dsys = discrete(&sys, 0.1);
            let hd = hinf_norm(&dsys, 1e-10).unwrap();
            let grid = (0..4000)
                .map(|k| std::f64::consts::PI * k as f64 / 3999.0)
                .map(|th| sigma_dense(&dsys, Complex::from_polar(1.0, th)))
                .fold(0.0, f64::max);
            assert!(hd.value >= grid * (1.0 - 1e-12), "discrete trial {trial}");
            let at_peak = sigma_dense(&dsys, Complex::from_polar(1.0, hd.omega_rad_s * 0.1));
            assert!(
                (at_peak - hd.value).abs() < 1e-9 * hd.value,
                "discrete trial {trial}: peak frequency maps back"
            );
        }
    }

    /// Independent H2 checks: the discrete norm against the direct sum of the squared Markov
    /// parameters, the continuous one against (1/pi) * integral_0^inf ||G(j w)||_F^2 dw by the
    /// composite Simpson rule after w = tan(theta).
    #[test]
    fn h2_matches_independent_computations() {
        let mut rng = SplitMix(51);
        let ad = random_schur_stable(&mut rng, 6, 0.8);
        let (b, c, d) = (rng.matrix(6, 2), rng.matrix(3, 6), rng.matrix(3, 2));
        let g = StateSpace::new(
            ad.clone(),
            b.clone(),
            c.clone(),
            d.clone(),
            Discrete { dt: 0.2 },
        )
        .unwrap();
        let mut sum = d.norm_squared();
        let mut ak_b = b.clone();
        for _ in 0..400 {
            sum += (&c * &ak_b).norm_squared();
            ak_b = &ad * ak_b;
        }
        assert!((h2_norm(&g).unwrap() - sum.sqrt()).abs() < 1e-12 * sum.sqrt());
        let a = random_stable(&mut rng, 6, 0.5);
        let g = StateSpace::new(a, b, c, Mat::zeros(3, 2), Continuous).unwrap();
        let k = 20000;
        let h = std::f64::consts::FRAC_PI_2 / k as f64;
        let cb = (g.c() * g.b()).norm_squared();
        let f = |th: f64| {
            if th >= std::f64::consts::FRAC_PI_2 {
                // G(j w) ~ C B / (j w): ||G||^2 sec^2(theta) -> ||C B||_F^2 / sin^2(theta) = ||C B||_F^2.
                return cb;
            }
            let w = th.tan();
            g.eval_dense(Complex::new(0.0, w)).norm_squared() / th.cos().powi(2)
        };
        let mut integral = f(0.0) + f(std::f64::consts::FRAC_PI_2);
        for i in 1..k {
            integral += f(i as f64 * h) * if i % 2 == 1 { 4.0 } else { 2.0 };
        }
        integral *= h / 3.0;
        let want = (integral / std::f64::consts::PI).sqrt();
        let got = h2_norm(&g).unwrap();
        assert!((got - want).abs() < 1e-6 * want, "{got} vs {want}");
    }

    #[test]
    fn unstable_systems_and_bad_tolerances_are_errors() {
        let g = StateSpace::new(
            dmatrix![0.2],
            dmatrix![1.0],
            dmatrix![1.0],
            dmatrix![0.0],
            Continuous,
        )
        .unwrap();
        assert!(matches!(
            hinf_norm(&g, 1e-9),
            Err(LtiError::Precondition(_))
        ));
        assert!(matches!(h2_norm(&g), Err(LtiError::Precondition(_))));
        let g = StateSpace::new(
            dmatrix![-1.0],
            dmatrix![1.0],
            dmatrix![1.0],
            dmatrix![0.0],
            Discrete { dt: 1.0 },
        )
        .unwrap();
        assert!(matches!(
            hinf_norm(&g, 1e-9),
            Err(LtiError::Precondition(_))
        ));
        let g = resonance(0.1);
        assert!(hinf_norm(&g, 0.0).is_err() && hinf_norm(&g, f64::NAN).is_err());
        // A static gain: the norm is sigma_max(D).
        let s = StateSpace::gain(dmatrix![3.0, 4.0], Continuous, &["a", "b"], &["y"]).unwrap();
        assert!((hinf_norm(&s, 1e-9).unwrap().value - 5.0).abs() < 1e-14);
    }

    /// An observer's output error `r = y - C xh` on its own model is zero for every input (known
    /// answer 0: the error `x - xh` starts at 0 and obeys `e+ = F e`). The cascade realisation has
    /// a lightly damped mode (|z| = 0.999998, 0.2 rad/s at dt = 0.002 s), a mode near z = -1 (so
    /// `||(I + A)^-1||` is large) and entries up to 1e4, as the MDFs' `R_ii` (see
    /// [`hinf_continuous`]). Measured ratio to the model's norm: 3.1e-15 with the discrete
    /// evaluation, 9.8e-12 when the frequencies are evaluated through the Schur form of the
    /// bilinear-transformed `A` (the evaluator before issue 12); tolerance 1e-13.
    #[test]
    fn discrete_norm_of_an_exact_cancellation_is_at_rounding_level() {
        let dt = 0.002;
        let (w, zeta) = (0.2f64, 0.005);
        let (r, th) = ((-zeta * w * dt).exp(), w * (1.0 - zeta * zeta).sqrt() * dt);
        let a = dmatrix![
            r * th.cos(), -r * th.sin() * 1e4, 0.0, 0.0;
            r * th.sin() * 1e-4, r * th.cos(), 0.0, 0.0;
            0.0, 0.0, 0.5, 1e4;
            0.0, 0.0, 0.0, -0.9999
        ];
        let n = 4;
        let f = Mat::identity(n, n) * 0.5;
        let l = &a - &f; // C = I, so A - L C = F.
        let mut big = Mat::zeros(2 * n, 2 * n);
        big.view_mut((0, 0), (n, n)).copy_from(&a);
        big.view_mut((n, 0), (n, n)).copy_from(&l);
        big.view_mut((n, n), (n, n)).copy_from(&f);
        let b = dmatrix![1.0, 0.3; 0.0, 1e-4; 0.5, 0.0; 0.0, 1.0];
        let mut bb = Mat::zeros(2 * n, 2);
        bb.view_mut((0, 0), (n, 2)).copy_from(&b);
        bb.view_mut((n, 0), (n, 2)).copy_from(&b);
        let mut cc = Mat::zeros(n, 2 * n);
        cc.view_mut((0, 0), (n, n)).copy_from(&Mat::identity(n, n));
        cc.view_mut((0, n), (n, n))
            .copy_from(&(-Mat::identity(n, n)));
        let model =
            StateSpace::new(a, b, Mat::identity(n, n), Mat::zeros(n, 2), Discrete { dt }).unwrap();
        let cascade = StateSpace::new(big, bb, cc, Mat::zeros(n, 2), Discrete { dt }).unwrap();
        let g = hinf_norm(&model, 1e-6).unwrap().value;
        let r = hinf_norm(&cascade, 1e-6).unwrap().value;
        assert!(r <= 1e-13 * g, "cascade {r:e} vs model {g:e}");
    }
}
