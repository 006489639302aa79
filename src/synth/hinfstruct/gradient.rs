//! Values and gradients (module header, "Gradient"): spectral abscissa and eigenvalue
//! sensitivities, the closed-loop damping objective, `||T||inf` with its gradient at the peak
//! frequency, and the compiled `Problem` that maximises them over the channels.

use super::plant::{Aug, Channel, Controller, Layout};
use super::{DampingConstraint, HinfError, Options};
use crate::lti::freq::eigenvalues;
use crate::lti::norms::hinf_norm_fallback;
use crate::lti::{Continuous, Mat, StateSpace};
use nalgebra::{Complex, DMatrix};

type C64 = Complex<f64>;
type CMat = DMatrix<C64>;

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
pub(super) fn damping_grad(
    acl: &Mat,
    b2: &Mat,
    c2: &Mat,
    dc: &DampingConstraint,
) -> Option<(f64, Mat)> {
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
pub(super) struct Problem {
    pub(super) layout: Layout,
    pub(super) augs: Vec<Aug>,
    stable_controller: bool,
    rel_tol: f64,
    pub(super) damping: Option<DampingConstraint>,
}

/// One evaluation of the objective.
pub(super) struct Eval {
    pub(super) f: f64,
    pub(super) g: Vec<f64>,
}

/// Stability margin: a closed loop counts as stable when its spectral abscissa is below this.
pub(super) const STABILITY_MARGIN: f64 = -1e-9;

impl Problem {
    pub(super) fn new(channels: &[Channel], opts: &Options) -> Result<Self, HinfError> {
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
            layout: Layout::for_plant(&first.plant, opts.order, opts.feedthrough),
            augs: channels.iter().map(|c| Aug::new(c, opts.order)).collect(),
            stable_controller: opts.stable_controller,
            rel_tol: opts.norm_rel_tol,
            damping: opts.damping.clone(),
        })
    }

    /// Max over the channels (and A_K) of the spectral abscissa, with its gradient.
    pub(super) fn abscissa(&self, p: &[f64]) -> Eval {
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
    pub(super) fn objective(&self, p: &[f64]) -> Eval {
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
    pub(super) fn norms(&self, ctl: &Controller) -> Option<(Vec<f64>, Vec<f64>)> {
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
