//! Structured (fixed-order) H-infinity synthesis by nonsmooth BFGS, in the manner of HIFOO
//! (J. V. Burke, D. Henrion, A. S. Lewis and M. L. Overton, "HIFOO — a MATLAB package for fixed-order
//! controller design and H-infinity optimization", IFAC ROCOND 2006) and of P. Apkarian and
//! D. Noll, "Nonsmooth H-infinity synthesis", IEEE TAC 51(1):71–86, 2006. Written from the
//! formulas; no code of either implementation is used.
//!
//! **Problem.** Channels `l = 1..L`, each a generalised plant (continuous time, `D22 = 0`)
//!
//! ```text
//! x' = A x + B1 w + B2 u,   z = C1 x + D11 w + D12 u,   y = C2 x + D21 w,
//! ```
//!
//! sharing one controller `K = (A_K, B_K, C_K, D_K)` of order `k` (`u = K y`). The objective is
//! `f(K) = max_l s_l ||T_l(K)||inf` with positive scales `s_l` (so that `f <= 1` means every target
//! is met), `+inf` when any closed loop (or, if asked, `A_K`) is not stable.
//!
//! **Static-gain form.** A controller of order `k` is a static gain on the plant augmented by `k`
//! states: `A~ = diag(A, 0)`, `B2~ = diag(B2, I)`, `C2~ = diag(C2, I)`, `D12~ = [D12 0]`,
//! `D21~ = [D21; 0]`, and `K~ = [[D_K, C_K], [B_K, A_K]]`. The closed loop is
//! `A_cl = A~ + B2~ K~ C2~`, `B_cl = B1~ + B2~ K~ D21~`, `C_cl = C1~ + D12~ K~ C2~`,
//! `D_cl = D11 + D12~ K~ D21~`.
//!
//! **Gradient.** With `Z = j w I - A_cl`, `T_zu = C_cl Z^-1 B2~ + D12~`, `T_yw = C2~ Z^-1 B_cl + D21~`,
//! a perturbation `dK~` changes the closed loop by `dT = T_zu dK~ T_yw`; at the peak frequency `w`
//! with top singular vectors `u, v` of `T(j w)`, `d sigma_max = Re(u^H T_zu dK~ T_yw v)`, so
//! `grad_K~ = Re(conj(a) b^T)`, `a = T_zu^H u`, `b = T_yw v` (the chain rule written through the
//! closed-loop realisation gives the same `G_A`, `G_B`, `G_C` as in the issue). For the spectral
//! abscissa (stabilisation phase), `d lambda = p^H dK~ q / (y^H x)` with right and left eigenvectors
//! `x`, `y`, `p = B2~^H y`, `q = C2~ x`.
//!
//! **Optimiser.** BFGS on the inverse Hessian with a weak-Wolfe line search (`c1 = 0`, `c2 = 0.5`,
//! doubling then bisection; Lewis and Overton, "Nonsmooth optimization via quasi-Newton methods",
//! Math. Programming 141:135–163, 2013), the Hessian updated only when `s^T y > 0`; a trial point
//! with an unstable closed loop has `f = +inf`, so the line search cuts the step back. A start that is
//! not stabilising first minimises the spectral abscissa (HIFOO's stabilisation phase). Stops: line
//! search failure, the smallest vector in the convex hull of recent nearby gradients below a
//! tolerance, no progress, or the iteration limit.
//!
//! **Parametrisation.** Full `A_K`, `B_K`, `C_K` (and `D_K` unless fixed to zero): HIFOO's choice. A
//! modal or tridiagonal `A_K` has fewer parameters but constrains the pole pattern (real versus
//! complex pairs) at the start, and full matrices let BFGS move poles freely; the similarity freedom
//! of full matrices costs nothing in BFGS (the Hessian approximation is merely singular along it).

use crate::lti::freq::eigenvalues;
use crate::lti::norms::hinf_norm_fallback;
use crate::lti::{Continuous, LtiError, Mat, StateSpace};
use crate::rng::SplitMix;
use nalgebra::{Complex, DMatrix};
use std::time::{Duration, Instant};

type C64 = Complex<f64>;
type CMat = DMatrix<C64>;

/// Errors of the structured synthesis.
#[derive(Debug, thiserror::Error)]
pub enum HinfError {
    /// A plant or option is malformed (dimensions, non-finite entries, D22 != 0, ...).
    #[error("{0}")]
    BadProblem(String),
    /// No start reached a stabilising controller.
    #[error("no stabilising controller found: {0}")]
    NotStabilisable(String),
    /// A numerical routine failed.
    #[error(transparent)]
    Lti(#[from] LtiError),
}

/// A generalised plant with `D22 = 0` (continuous time).
#[derive(Clone, Debug, PartialEq)]
pub struct GenPlant {
    /// State matrix (nx x nx).
    pub a: Mat,
    /// Exogenous input matrix (nx x nw).
    pub b1: Mat,
    /// Control input matrix (nx x nu).
    pub b2: Mat,
    /// Performance output matrix (nz x nx).
    pub c1: Mat,
    /// Measurement matrix (ny x nx).
    pub c2: Mat,
    /// w -> z feedthrough (nz x nw).
    pub d11: Mat,
    /// u -> z feedthrough (nz x nu).
    pub d12: Mat,
    /// w -> y feedthrough (ny x nw).
    pub d21: Mat,
}

impl GenPlant {
    /// Checks shapes and finiteness; `d22`, if given, must be zero.
    #[allow(clippy::too_many_arguments)]
    pub fn new(
        a: Mat,
        b1: Mat,
        b2: Mat,
        c1: Mat,
        c2: Mat,
        d11: Mat,
        d12: Mat,
        d21: Mat,
        d22: Option<&Mat>,
    ) -> Result<Self, HinfError> {
        let nx = a.nrows();
        let (nw, nu, nz, ny) = (b1.ncols(), b2.ncols(), c1.nrows(), c2.nrows());
        let shapes: [(&str, &Mat, (usize, usize)); 8] = [
            ("a", &a, (nx, nx)),
            ("b1", &b1, (nx, nw)),
            ("b2", &b2, (nx, nu)),
            ("c1", &c1, (nz, nx)),
            ("c2", &c2, (ny, nx)),
            ("d11", &d11, (nz, nw)),
            ("d12", &d12, (nz, nu)),
            ("d21", &d21, (ny, nw)),
        ];
        for (name, m, want) in shapes {
            if m.shape() != want {
                return Err(HinfError::BadProblem(format!(
                    "plant matrix {name} must be {}x{} but is {}x{}",
                    want.0,
                    want.1,
                    m.nrows(),
                    m.ncols()
                )));
            }
            if let Some(i) = m.iter().position(|v| !v.is_finite()) {
                return Err(HinfError::BadProblem(format!(
                    "plant matrix {name} has a non-finite entry at ({}, {})",
                    i % m.nrows().max(1),
                    i / m.nrows().max(1)
                )));
            }
        }
        if nu == 0 || ny == 0 || nw == 0 || nz == 0 {
            return Err(HinfError::BadProblem(format!(
                "plant needs at least one of each signal: nw {nw}, nu {nu}, nz {nz}, ny {ny}"
            )));
        }
        if let Some(d22) = d22 {
            if d22.shape() != (ny, nu) {
                return Err(HinfError::BadProblem(format!(
                    "plant matrix d22 must be {ny}x{nu} but is {}x{}",
                    d22.nrows(),
                    d22.ncols()
                )));
            }
            if d22.iter().any(|v| *v != 0.0) {
                return Err(HinfError::BadProblem(
                    "plant matrix d22 must be zero (u -> y feedthrough is not supported)".into(),
                ));
            }
        }
        Ok(Self {
            a,
            b1,
            b2,
            c1,
            c2,
            d11,
            d12,
            d21,
        })
    }

    /// Number of states.
    pub fn nx(&self) -> usize {
        self.a.nrows()
    }
    /// Number of control inputs.
    pub fn nu(&self) -> usize {
        self.b2.ncols()
    }
    /// Number of measurements.
    pub fn ny(&self) -> usize {
        self.c2.nrows()
    }
}

/// One objective channel: `scale * ||T(K)||inf`.
#[derive(Clone, Debug)]
pub struct Channel {
    /// Name used in reports.
    pub name: String,
    /// The generalised plant of this channel.
    pub plant: GenPlant,
    /// Positive scale (1 / target).
    pub scale: f64,
}

/// A dynamic controller `x' = A x + B y`, `u = C x + D y`.
#[derive(Clone, Debug, PartialEq)]
pub struct Controller {
    /// k x k.
    pub a: Mat,
    /// k x ny.
    pub b: Mat,
    /// nu x k.
    pub c: Mat,
    /// nu x ny.
    pub d: Mat,
}

impl Controller {
    /// Order k.
    pub fn order(&self) -> usize {
        self.a.nrows()
    }

    /// The controller as a state space with the given signal names.
    pub fn to_state_space<S: AsRef<str>>(
        &self,
        inputs: &[S],
        outputs: &[S],
    ) -> Result<StateSpace<Continuous>, LtiError> {
        StateSpace::with_names(
            self.a.clone(),
            self.b.clone(),
            self.c.clone(),
            self.d.clone(),
            Continuous,
            inputs,
            outputs,
        )
    }
}

/// Options of [`synthesize`].
#[derive(Clone, Debug)]
pub struct Options {
    /// Controller order k.
    pub order: usize,
    /// Whether D_K is free (false: D_K = 0).
    pub feedthrough: bool,
    /// A_K must be stable (needed when an objective is a norm of K itself).
    pub stable_controller: bool,
    /// Random starts (in addition to the given initial controllers).
    pub random_starts: usize,
    /// Seed of the random starts.
    pub seed: u64,
    /// BFGS iteration limit per start (optimisation phase).
    pub max_iterations: usize,
    /// Iteration limit of the stabilisation phase.
    pub max_stab_iterations: usize,
    /// Tolerance of the convex-hull gradient (relative to max(1, f)).
    pub grad_tol: f64,
    /// Wall-clock limit for one call (all starts).
    pub time_limit: Duration,
    /// Relative tolerance of the H-infinity norms.
    pub norm_rel_tol: f64,
    /// Threads for the starts (1 = sequential; results do not depend on it).
    pub threads: usize,
    /// Optional closed-loop damping objective.
    pub damping: Option<DampingConstraint>,
}

/// A closed-loop damping objective: `max (1 - zeta) / (1 - min_ratio)` over the oscillatory poles
/// (positive imaginary part) with natural frequency in `(omega_min, omega_max)` of the closed loops
/// of the listed channels (all channels when empty), so that 1 means "every such pole has damping
/// `min_ratio`". Gradient through `d lambda = p^H dK q / (y^H x)` and
/// `d zeta = -(w^2 d sigma - sigma w d w) / |lambda|^3` (lambda = sigma + j w).
#[derive(Clone, Debug, PartialEq)]
pub struct DampingConstraint {
    /// Smallest damping ratio in the band.
    pub min_ratio: f64,
    /// Lower band edge [rad/s].
    pub omega_min_rad_s: f64,
    /// Upper band edge [rad/s].
    pub omega_max_rad_s: f64,
    /// Channels whose closed loops are constrained (empty: all).
    pub channels: Vec<usize>,
    /// Exponent p of the objective `((1 - zeta) / (1 - min_ratio))^p` (1: linear). A larger p makes
    /// the constraint stiff beyond 1, so that in a max with other objectives that cannot all be met
    /// the damping yields least.
    pub power: f64,
}

impl Default for Options {
    fn default() -> Self {
        Self {
            order: 0,
            feedthrough: true,
            stable_controller: false,
            random_starts: 4,
            seed: 1,
            max_iterations: 400,
            max_stab_iterations: 300,
            grad_tol: 1e-6,
            time_limit: Duration::from_secs(600),
            norm_rel_tol: 1e-9,
            threads: 1,
            damping: None,
        }
    }
}

/// Why a start stopped.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Stop {
    /// Line search found no acceptable step.
    LineSearch,
    /// Convex-hull gradient below tolerance.
    Gradient,
    /// No decrease over many iterations.
    Stagnation,
    /// Iteration limit.
    Iterations,
    /// Wall-clock limit.
    Time,
    /// The start could not be stabilised.
    Unstabilised,
}

/// Result of one start.
#[derive(Clone, Debug)]
pub struct StartResult {
    /// Final objective (inf when not stabilised).
    pub f: f64,
    /// Iterations of both phases.
    pub iterations: usize,
    /// Why it stopped.
    pub stop: Stop,
    /// Final controller.
    pub controller: Controller,
}

/// Result of [`synthesize`].
#[derive(Clone, Debug)]
pub struct Synthesis {
    /// Best objective `max_l scale_l ||T_l||inf`.
    pub f: f64,
    /// Per channel `||T_l||inf` (unscaled) at the best controller.
    pub norms: Vec<f64>,
    /// Per channel peak frequency [rad/s].
    pub peak_omega_rad_s: Vec<f64>,
    /// The damping objective at the best controller, if one was given.
    pub damping_value: Option<f64>,
    /// Best controller.
    pub controller: Controller,
    /// Every start, in order (initial controllers, then random).
    pub starts: Vec<StartResult>,
    /// Wall time.
    pub elapsed: Duration,
}

/// Parameter layout of a controller of order k with ny inputs and nu outputs.
#[derive(Clone, Copy, Debug)]
struct Layout {
    k: usize,
    ny: usize,
    nu: usize,
    feed: bool,
}

impl Layout {
    fn n(&self) -> usize {
        self.k * self.k
            + self.k * self.ny
            + self.nu * self.k
            + if self.feed { self.nu * self.ny } else { 0 }
    }

    fn unpack(&self, p: &[f64]) -> Controller {
        let (k, ny, nu) = (self.k, self.ny, self.nu);
        // Row-major blocks A_K, B_K, C_K, then D_K when free (the order of `pack`).
        let mut it = p.iter().copied();
        let mut block = |r: usize, c: usize| {
            let mut m = Mat::zeros(r, c);
            for i in 0..r {
                for j in 0..c {
                    m[(i, j)] = it.next().unwrap_or(0.0);
                }
            }
            m
        };
        let a = block(k, k);
        let b = block(k, ny);
        let c = block(nu, k);
        let d = if self.feed {
            block(nu, ny)
        } else {
            Mat::zeros(nu, ny)
        };
        Controller { a, b, c, d }
    }

    fn pack(&self, c: &Controller) -> Vec<f64> {
        let mut p = Vec::with_capacity(self.n());
        let push = |p: &mut Vec<f64>, m: &Mat| {
            for i in 0..m.nrows() {
                for j in 0..m.ncols() {
                    p.push(m[(i, j)]);
                }
            }
        };
        push(&mut p, &c.a);
        push(&mut p, &c.b);
        push(&mut p, &c.c);
        if self.feed {
            push(&mut p, &c.d);
        }
        p
    }

    /// `K~ = [[D, C], [B, A]]`, (nu + k) x (ny + k).
    fn static_gain(&self, c: &Controller) -> Mat {
        let (k, ny, nu) = (self.k, self.ny, self.nu);
        let mut g = Mat::zeros(nu + k, ny + k);
        g.view_mut((0, 0), (nu, ny)).copy_from(&c.d);
        g.view_mut((0, ny), (nu, k)).copy_from(&c.c);
        g.view_mut((nu, 0), (k, ny)).copy_from(&c.b);
        g.view_mut((nu, ny), (k, k)).copy_from(&c.a);
        g
    }

    /// Gradient with respect to `K~` mapped to the parameter vector.
    fn grad_of_static(&self, g: &Mat) -> Vec<f64> {
        let (k, ny, nu) = (self.k, self.ny, self.nu);
        let ctl = Controller {
            a: g.view((nu, ny), (k, k)).into_owned(),
            b: g.view((nu, 0), (k, ny)).into_owned(),
            c: g.view((0, ny), (nu, k)).into_owned(),
            d: g.view((0, 0), (nu, ny)).into_owned(),
        };
        self.pack(&ctl)
    }
}

/// A channel's plant augmented for order k.
#[derive(Clone, Debug)]
struct Aug {
    a: Mat,
    b1: Mat,
    b2: Mat,
    c1: Mat,
    c2: Mat,
    d11: Mat,
    d12: Mat,
    d21: Mat,
    scale: f64,
}

impl Aug {
    fn new(ch: &Channel, k: usize) -> Self {
        let p = &ch.plant;
        let (nx, nu, ny) = (p.nx(), p.nu(), p.ny());
        let nw = p.b1.ncols();
        let nz = p.c1.nrows();
        let mut a = Mat::zeros(nx + k, nx + k);
        a.view_mut((0, 0), (nx, nx)).copy_from(&p.a);
        let mut b1 = Mat::zeros(nx + k, nw);
        b1.view_mut((0, 0), (nx, nw)).copy_from(&p.b1);
        let mut b2 = Mat::zeros(nx + k, nu + k);
        b2.view_mut((0, 0), (nx, nu)).copy_from(&p.b2);
        let mut c1 = Mat::zeros(nz, nx + k);
        c1.view_mut((0, 0), (nz, nx)).copy_from(&p.c1);
        let mut c2 = Mat::zeros(ny + k, nx + k);
        c2.view_mut((0, 0), (ny, nx)).copy_from(&p.c2);
        for i in 0..k {
            b2[(nx + i, nu + i)] = 1.0;
            c2[(ny + i, nx + i)] = 1.0;
        }
        let mut d12 = Mat::zeros(nz, nu + k);
        d12.view_mut((0, 0), (nz, nu)).copy_from(&p.d12);
        let mut d21 = Mat::zeros(ny + k, nw);
        d21.view_mut((0, 0), (ny, nw)).copy_from(&p.d21);
        Self {
            a,
            b1,
            b2,
            c1,
            c2,
            d11: p.d11.clone(),
            d12,
            d21,
            scale: ch.scale,
        }
    }

    fn closed_loop(&self, kt: &Mat) -> (Mat, Mat, Mat, Mat) {
        let b2k = &self.b2 * kt;
        let d12k = &self.d12 * kt;
        (
            &self.a + &b2k * &self.c2,
            &self.b1 + &b2k * &self.d21,
            &self.c1 + &d12k * &self.c2,
            &self.d11 + &d12k * &self.d21,
        )
    }
}

fn to_c(m: &Mat) -> CMat {
    m.map(|v| C64::new(v, 0.0))
}

/// Spectral abscissa of `a` (largest real part of an eigenvalue); `inf` if the eigenvalue
/// iteration fails.
pub fn spectral_abscissa(a: &Mat) -> f64 {
    if a.nrows() == 0 {
        return f64::NEG_INFINITY;
    }
    match eigenvalues(a) {
        Ok(ev) => ev.iter().map(|l| l.re).fold(f64::NEG_INFINITY, f64::max),
        Err(_) => f64::INFINITY,
    }
}

/// Right and left eigenvectors of `a` for the eigenvalue nearest `lambda` by inverse iteration.
fn eigvecs(a: &Mat, lambda: C64) -> Option<(Vec<C64>, Vec<C64>)> {
    let n = a.nrows();
    let shift = lambda + C64::new(1e-10 * (1.0 + lambda.norm()), 1e-10 * (1.0 + lambda.norm()));
    let mut m = to_c(a);
    for i in 0..n {
        m[(i, i)] -= shift;
    }
    let mh = m.adjoint();
    let lu = m.lu();
    let luh = mh.lu();
    let mut x = nalgebra::DVector::from_fn(n, |i, _| C64::new(1.0 + 0.1 * i as f64, 0.3));
    let mut y = x.clone();
    for _ in 0..3 {
        x = lu.solve(&x)?;
        let nx = x.norm();
        if !(nx.is_finite() && nx > 0.0) {
            return None;
        }
        x /= C64::new(nx, 0.0);
        y = luh.solve(&y)?;
        let ny = y.norm();
        if !(ny.is_finite() && ny > 0.0) {
            return None;
        }
        y /= C64::new(ny, 0.0);
    }
    Some((x.iter().copied().collect(), y.iter().copied().collect()))
}

/// Sensitivity of a simple eigenvalue `lambda` of `a + b2 K~ c2` to `K~`:
/// `d lambda / d K~_ij = conj(p_i) q_j / (y^H x)` with right and left eigenvectors `x`, `y`,
/// `p = B2^H y`, `q = C2 x`; `None` if the eigenvectors cannot be found.
fn eigen_sensitivity(acl: &Mat, b2: &Mat, c2: &Mat, lam: C64) -> Option<CMat> {
    let (x, y) = eigvecs(acl, lam)?;
    let n = acl.nrows();
    let yhx: C64 = (0..n).map(|i| y[i].conj() * x[i]).sum();
    if yhx.norm() < 1e-300 {
        return None;
    }
    let p: Vec<C64> = (0..b2.ncols())
        .map(|i| (0..n).map(|r| y[r] * b2[(r, i)]).sum())
        .collect();
    let q: Vec<C64> = (0..c2.nrows())
        .map(|j| (0..n).map(|r| x[r] * c2[(j, r)]).sum())
        .collect();
    Some(CMat::from_fn(p.len(), q.len(), |i, j| {
        p[i].conj() * q[j] / yhx
    }))
}

/// Value and (optionally) gradient with respect to `K~` of the spectral abscissa of
/// `a + b2 K~ c2`.
fn abscissa_grad(acl: &Mat, b2: &Mat, c2: &Mat) -> (f64, Option<Mat>) {
    let ev = match eigenvalues(acl) {
        Ok(e) => e,
        Err(_) => return (f64::INFINITY, None),
    };
    let Some(&lam) = ev
        .iter()
        .max_by(|a, b| a.re.partial_cmp(&b.re).unwrap_or(std::cmp::Ordering::Equal))
    else {
        return (f64::NEG_INFINITY, None);
    };
    let g = eigen_sensitivity(acl, b2, c2, lam).map(|dl| dl.map(|v| v.re));
    (lam.re, g)
}

/// The damping objective of one closed loop and its gradient with respect to `K~`; `None` if the
/// eigenvalues fail.
fn damping_grad(acl: &Mat, b2: &Mat, c2: &Mat, dc: &DampingConstraint) -> Option<(f64, Mat)> {
    let ev = eigenvalues(acl).ok()?;
    let mut worst: Option<(f64, C64)> = None;
    for l in ev {
        let r = l.norm();
        if l.im <= 1e-9 * r.max(1.0) || r <= dc.omega_min_rad_s || r >= dc.omega_max_rad_s {
            continue;
        }
        let v = ((1.0 + l.re / r) / (1.0 - dc.min_ratio)).powf(dc.power);
        if worst.is_none_or(|(w, _)| v > w) {
            worst = Some((v, l));
        }
    }
    let zero = Mat::zeros(b2.ncols(), c2.nrows());
    let Some((v, lam)) = worst else {
        return Some((0.0, zero));
    };
    let Some(dl) = eigen_sensitivity(acl, b2, c2, lam) else {
        return Some((v, zero));
    };
    let (sg, om) = (lam.re, lam.im);
    let r3 = lam.norm().powi(3);
    // f = ((1 - zeta) / (1 - zmin))^p; d zeta = (-w^2 d sigma + sigma w d w) / r^3.
    let base = v.powf(1.0 / dc.power);
    let k = -dc.power * base.powf(dc.power - 1.0) / (1.0 - dc.min_ratio);
    Some((v, dl.map(|d| k * (-om * om * d.re + sg * om * d.im) / r3)))
}

/// `||T||inf` of a stable closed loop with the peak frequency and, if asked, the gradient with
/// respect to `K~`; `None` if the closed loop is not stable.
fn norm_grad(
    aug: &Aug,
    kt: &Mat,
    want_grad: bool,
    rel_tol: f64,
) -> Option<(f64, f64, Option<Mat>)> {
    let (acl, bcl, ccl, dcl) = aug.closed_loop(kt);
    let n = acl.nrows();
    let sys = StateSpace::new(
        acl.clone(),
        bcl.clone(),
        ccl.clone(),
        dcl.clone(),
        Continuous,
    )
    .ok()?;
    let h = hinf_norm_fallback(&sys, rel_tol).ok()?;
    if !h.value.is_finite() {
        return None;
    }
    if !want_grad {
        return Some((h.value, h.omega_rad_s, None));
    }
    // T(jw), T_zu(jw), T_yw(jw).
    let (t, tzu, tyw) = if h.omega_rad_s.is_finite() {
        let mut z = to_c(&acl).map(|v| -v);
        for i in 0..n {
            z[(i, i)] += C64::new(0.0, h.omega_rad_s);
        }
        let lu = z.lu();
        let nw = bcl.ncols();
        let nu = aug.b2.ncols();
        let mut rhs = CMat::zeros(n, nw + nu);
        rhs.view_mut((0, 0), (n, nw)).copy_from(&to_c(&bcl));
        rhs.view_mut((0, nw), (n, nu)).copy_from(&to_c(&aug.b2));
        let x = lu.solve(&rhs)?;
        let x1 = x.columns(0, nw).into_owned();
        let x2 = x.columns(nw, nu).into_owned();
        let cc = to_c(&ccl);
        (
            &cc * &x1 + to_c(&dcl),
            &cc * &x2 + to_c(&aug.d12),
            to_c(&aug.c2) * &x1 + to_c(&aug.d21),
        )
    } else {
        (to_c(&dcl), to_c(&aug.d12), to_c(&aug.d21))
    };
    let svd = t.clone().svd(true, true);
    let (i_max, _) =
        svd.singular_values
            .iter()
            .enumerate()
            .fold(
                (0, f64::NEG_INFINITY),
                |acc, (i, &s)| if s > acc.1 { (i, s) } else { acc },
            );
    let u = svd.u.as_ref()?.column(i_max).into_owned();
    let v = svd.v_t.as_ref()?.row(i_max).adjoint();
    let a = tzu.adjoint() * u;
    let b = tyw * v;
    let g = Mat::from_fn(a.len(), b.len(), |i, j| (a[i].conj() * b[j]).re);
    Some((h.value, h.omega_rad_s, Some(g)))
}

/// The compiled problem: channels augmented for the controller order.
struct Problem {
    layout: Layout,
    augs: Vec<Aug>,
    stable_controller: bool,
    rel_tol: f64,
    damping: Option<DampingConstraint>,
}

/// One evaluation of the objective.
struct Eval {
    f: f64,
    g: Vec<f64>,
}

/// Stability margin: a closed loop counts as stable when its spectral abscissa is below this.
const STABILITY_MARGIN: f64 = -1e-9;

impl Problem {
    fn new(channels: &[Channel], opts: &Options) -> Result<Self, HinfError> {
        let first = channels
            .first()
            .ok_or_else(|| HinfError::BadProblem("no objective channels".into()))?;
        let (nu, ny) = (first.plant.nu(), first.plant.ny());
        for ch in channels {
            if ch.plant.nu() != nu || ch.plant.ny() != ny {
                return Err(HinfError::BadProblem(format!(
                    "channel '{}' has {} controls and {} measurements, the first has {nu} and {ny}",
                    ch.name,
                    ch.plant.nu(),
                    ch.plant.ny()
                )));
            }
            if !(ch.scale.is_finite() && ch.scale > 0.0) {
                return Err(HinfError::BadProblem(format!(
                    "channel '{}': scale must be finite and positive, got {}",
                    ch.name, ch.scale
                )));
            }
        }
        Ok(Self {
            layout: Layout {
                k: opts.order,
                ny,
                nu,
                feed: opts.feedthrough,
            },
            augs: channels.iter().map(|c| Aug::new(c, opts.order)).collect(),
            stable_controller: opts.stable_controller,
            rel_tol: opts.norm_rel_tol,
            damping: opts.damping.clone(),
        })
    }

    /// Max over the channels (and A_K) of the spectral abscissa, with its gradient.
    fn abscissa(&self, p: &[f64]) -> Eval {
        let ctl = self.layout.unpack(p);
        let kt = self.layout.static_gain(&ctl);
        let mut best = Eval {
            f: f64::NEG_INFINITY,
            g: vec![0.0; p.len()],
        };
        for aug in &self.augs {
            let (acl, _, _, _) = aug.closed_loop(&kt);
            let (v, g) = abscissa_grad(&acl, &aug.b2, &aug.c2);
            if v > best.f {
                best.f = v;
                best.g = g.map_or_else(|| vec![0.0; p.len()], |g| self.layout.grad_of_static(&g));
            }
        }
        if self.stable_controller && self.layout.k > 0 {
            let k = self.layout.k;
            let (v, g) = abscissa_grad(&ctl.a, &Mat::identity(k, k), &Mat::identity(k, k));
            if v > best.f {
                best.f = v;
                let mut gs = Mat::zeros(self.layout.nu + k, self.layout.ny + k);
                if let Some(g) = g {
                    gs.view_mut((self.layout.nu, self.layout.ny), (k, k))
                        .copy_from(&g);
                }
                best.g = self.layout.grad_of_static(&gs);
            }
        }
        best
    }

    fn controller_stable(&self, ctl: &Controller) -> bool {
        !self.stable_controller || ctl.order() == 0 || spectral_abscissa(&ctl.a) < STABILITY_MARGIN
    }

    /// `max_l scale_l ||T_l||` with its gradient; `inf` when not stable.
    fn objective(&self, p: &[f64]) -> Eval {
        let inf = Eval {
            f: f64::INFINITY,
            g: vec![0.0; p.len()],
        };
        let ctl = self.layout.unpack(p);
        if !self.controller_stable(&ctl) {
            return inf;
        }
        let kt = self.layout.static_gain(&ctl);
        let mut best: Option<(f64, Mat)> = None;
        // hinf_norm refuses an unstable closed loop (its Schur form is the stability test), so no
        // separate eigenvalue computation is needed here.
        for aug in &self.augs {
            let Some((v, _, g)) = norm_grad(aug, &kt, true, self.rel_tol) else {
                return inf;
            };
            let v = v * aug.scale;
            if best.as_ref().is_none_or(|(b, _)| v > *b) {
                best = Some((
                    v,
                    g.map(|g| g * aug.scale)
                        .unwrap_or_else(|| Mat::zeros(kt.nrows(), kt.ncols())),
                ));
            }
        }
        if let Some(dc) = &self.damping {
            for (l, aug) in self.augs.iter().enumerate() {
                if !dc.channels.is_empty() && !dc.channels.contains(&l) {
                    continue;
                }
                let (acl, _, _, _) = aug.closed_loop(&kt);
                let Some((v, g)) = damping_grad(&acl, &aug.b2, &aug.c2, dc) else {
                    return inf;
                };
                if best.as_ref().is_none_or(|(b, _)| v > *b) {
                    best = Some((v, g));
                }
            }
        }
        match best {
            Some((f, g)) => Eval {
                f,
                g: self.layout.grad_of_static(&g),
            },
            None => inf,
        }
    }

    /// Per channel unscaled norms and peak frequencies.
    fn norms(&self, ctl: &Controller) -> Option<(Vec<f64>, Vec<f64>)> {
        let kt = self.layout.static_gain(ctl);
        let mut n = Vec::new();
        let mut w = Vec::new();
        for aug in &self.augs {
            let (v, om, _) = norm_grad(aug, &kt, false, self.rel_tol)?;
            n.push(v);
            w.push(om);
        }
        Some((n, w))
    }
}

fn dot(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| x * y).sum()
}

fn norm2(a: &[f64]) -> f64 {
    dot(a, a).sqrt()
}

/// Smallest-norm vector in the convex hull of the columns `gs` (projected gradient on the simplex).
fn min_norm_in_hull(gs: &[Vec<f64>]) -> f64 {
    let m = gs.len();
    if m == 0 {
        return f64::INFINITY;
    }
    let q = Mat::from_fn(m, m, |i, j| dot(&gs[i], &gs[j]));
    let lmax = (0..m)
        .map(|i| q.row(i).iter().map(|v| v.abs()).sum::<f64>())
        .fold(0.0, f64::max);
    if lmax == 0.0 {
        return 0.0;
    }
    let mut lam = vec![1.0 / m as f64; m];
    for _ in 0..500 {
        let grad: Vec<f64> = (0..m)
            .map(|i| (0..m).map(|j| q[(i, j)] * lam[j]).sum())
            .collect();
        let y: Vec<f64> = lam.iter().zip(&grad).map(|(l, g)| l - g / lmax).collect();
        lam = project_simplex(&y);
    }
    let v: f64 = (0..m)
        .map(|i| (0..m).map(|j| lam[i] * q[(i, j)] * lam[j]).sum::<f64>())
        .sum();
    v.max(0.0).sqrt()
}

/// Euclidean projection onto the probability simplex (Held, Wolfe and Crowder 1974).
fn project_simplex(y: &[f64]) -> Vec<f64> {
    let mut u = y.to_vec();
    u.sort_by(|a, b| b.partial_cmp(a).unwrap_or(std::cmp::Ordering::Equal));
    let mut css = 0.0;
    let mut theta = 0.0;
    for (i, ui) in u.iter().enumerate() {
        css += ui;
        let t = (css - 1.0) / (i + 1) as f64;
        if ui - t > 0.0 {
            theta = t;
        }
    }
    y.iter().map(|v| (v - theta).max(0.0)).collect()
}

/// Nonsmooth BFGS with weak-Wolfe line search on `fun`, from `x0`; stops when `target(f)` is met.
struct Bfgs<'a> {
    fun: &'a dyn Fn(&[f64]) -> Eval,
    max_iter: usize,
    grad_tol: f64,
    deadline: Instant,
}

struct BfgsOut {
    x: Vec<f64>,
    f: f64,
    iterations: usize,
    stop: Stop,
}

impl Bfgs<'_> {
    fn run(&self, x0: Vec<f64>, stop_below: f64) -> BfgsOut {
        let n = x0.len();
        let mut x = x0;
        let e = (self.fun)(&x);
        let (mut f, mut g) = (e.f, e.g);
        let mut h = Mat::identity(n, n);
        let mut first = true;
        let mut hist: Vec<(Vec<f64>, Vec<f64>)> = Vec::new();
        let mut best_f = f;
        let mut since_best = 0;
        for it in 0..self.max_iter {
            if f < stop_below {
                return BfgsOut {
                    x,
                    f,
                    iterations: it,
                    stop: Stop::Gradient,
                };
            }
            if Instant::now() > self.deadline {
                return BfgsOut {
                    x,
                    f,
                    iterations: it,
                    stop: Stop::Time,
                };
            }
            let gn = norm2(&g);
            if !gn.is_finite() || gn == 0.0 {
                return BfgsOut {
                    x,
                    f,
                    iterations: it,
                    stop: Stop::Gradient,
                };
            }
            let hg = &h * nalgebra::DVector::from_column_slice(&g);
            let d: Vec<f64> = hg.iter().map(|v| -v).collect();
            let mut gtd = dot(&g, &d);
            let d = if gtd >= 0.0 {
                // Not a descent direction (H lost positive definiteness numerically): restart.
                h = Mat::identity(n, n);
                first = true;
                gtd = -dot(&g, &g);
                g.iter().map(|v| -v).collect()
            } else {
                d
            };
            // Weak-Wolfe line search, c1 = 0, c2 = 0.5.
            let (mut lo, mut hi, mut t) = (0.0f64, f64::INFINITY, 1.0f64);
            let mut found = None;
            for _ in 0..60 {
                let xt: Vec<f64> = x.iter().zip(&d).map(|(a, b)| a + t * b).collect();
                let et = (self.fun)(&xt);
                // A NaN or +inf trial value (unstable closed loop) counts as no decrease.
                let decreased = et.f < f;
                if !decreased {
                    hi = t;
                } else if dot(&et.g, &d) < 0.5 * gtd {
                    lo = t;
                } else {
                    found = Some((xt, et));
                    break;
                }
                t = if hi.is_finite() {
                    0.5 * (lo + hi)
                } else {
                    2.0 * lo
                };
                if hi.is_finite() && hi - lo < 1e-14 * (1.0 + lo) {
                    break;
                }
                if t > 1e12 {
                    break;
                }
            }
            let Some((xn, en)) = found else {
                // Accept a decrease without curvature, as HANSO does, or stop.
                if lo > 0.0 {
                    let xt: Vec<f64> = x.iter().zip(&d).map(|(a, b)| a + lo * b).collect();
                    let et = (self.fun)(&xt);
                    if et.f < f {
                        x = xt;
                        f = et.f;
                        g = et.g;
                        continue;
                    }
                }
                if !first {
                    // Restart from a steepest-descent step before giving up (the Hessian
                    // approximation may have become useless across a kink).
                    h = Mat::identity(n, n);
                    first = true;
                    continue;
                }
                return BfgsOut {
                    x,
                    f,
                    iterations: it,
                    stop: Stop::LineSearch,
                };
            };
            let s: Vec<f64> = xn.iter().zip(&x).map(|(a, b)| a - b).collect();
            let y: Vec<f64> = en.g.iter().zip(&g).map(|(a, b)| a - b).collect();
            let sty = dot(&s, &y);
            if sty > 0.0 {
                if first {
                    let scale = sty / dot(&y, &y);
                    h = Mat::identity(n, n) * scale;
                    first = false;
                }
                let rho = 1.0 / sty;
                let sv = nalgebra::DVector::from_column_slice(&s);
                let yv = nalgebra::DVector::from_column_slice(&y);
                let hy = &h * &yv;
                let yhy = yv.dot(&hy);
                // H+ = H - rho (s (Hy)^T + (Hy) s^T) + (rho^2 y^T H y + rho) s s^T
                h -= (&sv * hy.transpose() + &hy * sv.transpose()) * rho;
                h += (&sv * sv.transpose()) * (rho * rho * yhy + rho);
            }
            x = xn;
            f = en.f;
            g = en.g;
            // Convex-hull gradient of the nearby recent iterates.
            hist.push((x.clone(), g.clone()));
            if hist.len() > 20 {
                hist.remove(0);
            }
            let xn2 = norm2(&x).max(1.0);
            let near: Vec<Vec<f64>> = hist
                .iter()
                .filter(|(xi, _)| {
                    norm2(&xi.iter().zip(&x).map(|(a, b)| a - b).collect::<Vec<_>>()) <= 1e-4 * xn2
                })
                .map(|(_, gi)| gi.clone())
                .collect();
            if near.len() >= 2 && min_norm_in_hull(&near) <= self.grad_tol * f.abs().max(1.0) {
                return BfgsOut {
                    x,
                    f,
                    iterations: it + 1,
                    stop: Stop::Gradient,
                };
            }
            if f < best_f * (1.0 - 1e-9) - 1e-300 {
                best_f = f;
                since_best = 0;
            } else {
                since_best += 1;
                if since_best > 40 {
                    return BfgsOut {
                        x,
                        f,
                        iterations: it + 1,
                        stop: Stop::Stagnation,
                    };
                }
            }
        }
        BfgsOut {
            x,
            f,
            iterations: self.max_iter,
            stop: Stop::Iterations,
        }
    }
}

/// A seeded random start: `A_K` stable (−(1 + |N(0,1)|) on the diagonal plus a small random part),
/// `B_K`, `C_K`, `D_K` ~ N(0, 1) times `scale`.
pub fn random_controller(
    order: usize,
    ny: usize,
    nu: usize,
    feedthrough: bool,
    rng: &mut SplitMix,
    scale: f64,
) -> Controller {
    let mut a = rng.matrix(order, order) * 0.3;
    for i in 0..order {
        a[(i, i)] -= 1.0 + rng.normal().abs();
    }
    let b = rng.matrix(order, ny) * scale;
    let c = rng.matrix(nu, order) * scale;
    let d = if feedthrough {
        rng.matrix(nu, ny) * scale
    } else {
        Mat::zeros(nu, ny)
    };
    Controller { a, b, c, d }
}

/// Runs one start: stabilisation if needed, then BFGS on the objective.
fn run_start(pb: &Problem, opts: &Options, start: &Controller, deadline: Instant) -> StartResult {
    let mut x = pb.layout.pack(start);
    let mut iterations = 0;
    let ab = pb.abscissa(&x);
    if ab.f >= STABILITY_MARGIN {
        // Stabilisation phase: minimise the spectral abscissa until below -1e-3 * (1 + |.|).
        let fun = |p: &[f64]| pb.abscissa(p);
        let bf = Bfgs {
            fun: &fun,
            max_iter: opts.max_stab_iterations,
            grad_tol: 1e-12,
            deadline,
        };
        let target = -1e-4;
        let out = bf.run(x, target);
        iterations += out.iterations;
        x = out.x;
        if out.f >= STABILITY_MARGIN {
            return StartResult {
                f: f64::INFINITY,
                iterations,
                stop: Stop::Unstabilised,
                controller: pb.layout.unpack(&x),
            };
        }
    }
    let fun = |p: &[f64]| pb.objective(p);
    let bf = Bfgs {
        fun: &fun,
        max_iter: opts.max_iterations,
        grad_tol: opts.grad_tol,
        deadline,
    };
    let out = bf.run(x, f64::NEG_INFINITY);
    iterations += out.iterations;
    StartResult {
        f: out.f,
        iterations,
        stop: out.stop,
        controller: pb.layout.unpack(&out.x),
    }
}

/// Structured H-infinity synthesis: minimises `max_l scale_l ||T_l(K)||inf` over controllers of
/// `opts.order` states, from the `initial` controllers and `opts.random_starts` seeded random
/// starts; returns the best. Deterministic for given inputs (starts run in parallel over
/// `opts.threads` threads but each is independent and the best is chosen in start order).
pub fn synthesize(
    channels: &[Channel],
    initial: &[Controller],
    opts: &Options,
) -> Result<Synthesis, HinfError> {
    let t0 = Instant::now();
    let pb = Problem::new(channels, opts)?;
    let l = pb.layout;
    for (i, c) in initial.iter().enumerate() {
        if c.a.shape() != (l.k, l.k)
            || c.b.shape() != (l.k, l.ny)
            || c.c.shape() != (l.nu, l.k)
            || c.d.shape() != (l.nu, l.ny)
        {
            return Err(HinfError::BadProblem(format!(
                "initial controller {i} does not have order {} with {} inputs and {} outputs",
                l.k, l.ny, l.nu
            )));
        }
    }
    let mut starts: Vec<Controller> = initial.to_vec();
    let mut rng = SplitMix(opts.seed);
    for _ in 0..opts.random_starts {
        starts.push(random_controller(l.k, l.ny, l.nu, l.feed, &mut rng, 0.1));
    }
    if starts.is_empty() {
        return Err(HinfError::BadProblem(
            "no starts: give --starts of at least 1".into(),
        ));
    }
    let deadline = t0 + opts.time_limit;
    let results: Vec<StartResult> = if opts.threads > 1 {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(opts.threads)
            .build()
            .map_err(|e| HinfError::BadProblem(format!("thread pool: {e}")))?;
        use rayon::prelude::*;
        pool.install(|| {
            starts
                .par_iter()
                .map(|s| run_start(&pb, opts, s, deadline))
                .collect()
        })
    } else {
        starts
            .iter()
            .map(|s| run_start(&pb, opts, s, deadline))
            .collect()
    };
    let best = results
        .iter()
        .enumerate()
        .filter(|(_, r)| r.f.is_finite())
        .fold(None::<(usize, f64)>, |acc, (i, r)| match acc {
            Some((_, fb)) if fb <= r.f => acc,
            _ => Some((i, r.f)),
        });
    let Some((ib, fb)) = best else {
        return Err(HinfError::NotStabilisable(format!(
            "none of {} starts reached a stable closed loop{}",
            results.len(),
            if opts.stable_controller {
                " with a stable controller"
            } else {
                ""
            }
        )));
    };
    let controller = results[ib].controller.clone();
    let (norms, peak_omega_rad_s) = pb
        .norms(&controller)
        .ok_or_else(|| HinfError::NotStabilisable("the best controller's norms failed".into()))?;
    let damping_value = pb.damping.as_ref().map(|dc| {
        let kt = pb.layout.static_gain(&controller);
        pb.augs
            .iter()
            .enumerate()
            .filter(|(l, _)| dc.channels.is_empty() || dc.channels.contains(l))
            .filter_map(|(_, aug)| {
                damping_grad(&aug.closed_loop(&kt).0, &aug.b2, &aug.c2, dc).map(|v| v.0)
            })
            .fold(0.0, f64::max)
    });
    Ok(Synthesis {
        f: fb,
        norms,
        peak_omega_rad_s,
        damping_value,
        controller,
        starts: results,
        elapsed: t0.elapsed(),
    })
}

/// Objective value and gradient of one channel set at a controller (for tests and diagnostics):
/// `(f, grad)` in the parameter order `A_K, B_K, C_K, D_K` (row-major each; `D_K` only with
/// feedthrough).
pub fn objective_and_gradient(
    channels: &[Channel],
    ctl: &Controller,
    opts: &Options,
) -> Result<(f64, Vec<f64>), HinfError> {
    let pb = Problem::new(channels, opts)?;
    let p = pb.layout.pack(ctl);
    let e = pb.objective(&p);
    Ok((e.f, e.g))
}

/// Spectral abscissa of the closed loops (and of A_K if required) with its gradient, in the
/// parameter order of [`objective_and_gradient`].
pub fn abscissa_and_gradient(
    channels: &[Channel],
    ctl: &Controller,
    opts: &Options,
) -> Result<(f64, Vec<f64>), HinfError> {
    let pb = Problem::new(channels, opts)?;
    let p = pb.layout.pack(ctl);
    let e = pb.abscissa(&p);
    Ok((e.f, e.g))
}

/// Parameter vector of a controller in the order of [`objective_and_gradient`].
pub fn pack_controller(ctl: &Controller, feedthrough: bool) -> Vec<f64> {
    Layout {
        k: ctl.order(),
        ny: ctl.b.ncols().max(ctl.d.ncols()),
        nu: ctl.c.nrows().max(ctl.d.nrows()),
        feed: feedthrough,
    }
    .pack(ctl)
}

/// Controller from a parameter vector (inverse of [`pack_controller`]).
pub fn unpack_controller(
    p: &[f64],
    order: usize,
    ny: usize,
    nu: usize,
    feedthrough: bool,
) -> Controller {
    Layout {
        k: order,
        ny,
        nu,
        feed: feedthrough,
    }
    .unpack(p)
}

/// Closed loop of a channel with a controller, as a state space (w -> z).
pub fn closed_loop(plant: &GenPlant, ctl: &Controller) -> Result<StateSpace<Continuous>, LtiError> {
    let ch = Channel {
        name: String::new(),
        plant: plant.clone(),
        scale: 1.0,
    };
    let l = Layout {
        k: ctl.order(),
        ny: plant.ny(),
        nu: plant.nu(),
        feed: true,
    };
    let aug = Aug::new(&ch, l.k);
    let (a, b, c, d) = aug.closed_loop(&l.static_gain(ctl));
    StateSpace::new(a, b, c, d, Continuous)
}
