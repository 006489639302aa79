//! The residual evaluator (Eq. 19-20) and the switching recursion (Eq. 21-22) of the paper, exactly
//! discretised at the simulation step: the one implementation in the crate.
//!
//! Per step and per run, from the MDF residuals `r_i` (Eq. 16):
//! - evaluator: `r_e,i = beta x_e,i + alpha r_i^2`, then `x_e,i[k+1] = e^{-lambda dt} x_e,i + (1 -
//!   e^{-lambda dt}) / lambda r_i^2` (the exact ZOH of `x_e' = -lambda x_e + r^2`);
//! - selection: `s*` = argmin `r_e` (Eq. 22), scanning from the previous choice so that ties keep it;
//! - switching: `s_i = C x_i`, `x_i[k+1] = Phi x_i + Gamma s*_i`, the ZOH-exact second-order low-pass
//!   `omega0^2 / (s^2 + 2 zeta omega0 s + omega0^2)` of `s*_i` (Eq. 21), the initial case started at
//!   its unit steady state `(I - Phi)^-1 Gamma`.
//!
//! Users: the batch builder ([`super::build`]: the coefficients of [`super::batch::BatchHeader`]), the
//! CPU engine's step ([`super::cpu`]: one [`Detector`] per run) and the detection analysis
//! ([`crate::detect::evaluate`], [`crate::detect::selections`]: offline re-runs on residual histories).
//! Everything here is f64 whatever precision the plant is stepped in.
//!
//! The GPU shader keeps its own WGSL twin in f32: `evaluate_and_switch` (the step) and `init` (the
//! initial switching state) in `shaders/step.wgsl`, written in the delta form `x + ((Phi - I) x + ...)`
//! of the same discretisation.

use super::batch::BatchHeader;
use crate::bundle::{EvaluatorParams, SwitchingParams};
use crate::lti::discretize::zoh_matrices;
use crate::lti::Mat;

/// The evaluator of Eq. 19-20 discretised at dt: `r_e = beta x_e + alpha r^2`, `x_e[k+1] = decay x_e +
/// gain r^2`.
#[derive(Copy, Clone, Debug, PartialEq)]
pub struct Evaluator {
    /// Weight alpha on r^2.
    pub alpha: f64,
    /// Weight beta on the filtered energy.
    pub beta: f64,
    /// Exact one-step decay of the state, exp(-lambda dt).
    pub decay: f64,
    /// Exact one-step input gain of the state, (1 - exp(-lambda dt)) / lambda [s] (dt if lambda = 0).
    pub gain: f64,
}

impl Evaluator {
    /// Exact discretisation of `ev` at step `dt` [s].
    pub fn exact(ev: &EvaluatorParams, dt: f64) -> Self {
        let lam = ev.lambda_per_s;
        let decay = (-lam * dt).exp();
        let gain = if lam > 0.0 { (1.0 - decay) / lam } else { dt };
        Evaluator {
            alpha: ev.alpha,
            beta: ev.beta,
            decay,
            gain,
        }
    }

    /// The coefficients a batch carries.
    pub fn of_header(h: &BatchHeader) -> Self {
        Evaluator {
            alpha: h.eval_alpha,
            beta: h.eval_beta,
            decay: h.eval_decay,
            gain: h.eval_gain,
        }
    }

    /// One step: returns `r_e` from the residual `r` and the state `x_e`, then advances `x_e`.
    #[inline]
    pub fn step(&self, x_e: &mut f64, r: f64) -> f64 {
        let r2 = r * r;
        let r_e = self.beta * *x_e + self.alpha * r2;
        *x_e = self.decay * *x_e + self.gain * r2;
        r_e
    }
}

/// The switching low-pass of Eq. 21 discretised at dt (ZOH, exact): `x[k+1] = Phi x + Gamma s*`,
/// `s = C x`.
#[derive(Copy, Clone, Debug, PartialEq)]
pub struct Switching {
    /// Phi, row-major (2x2).
    pub phi: [f64; 4],
    /// Gamma (2).
    pub gamma: [f64; 2],
    /// C (2).
    pub c: [f64; 2],
    /// Steady state for a unit input, `(I - Phi)^-1 Gamma` (initial state of the initial case);
    /// `None` when Phi has an eigenvalue 1 (a pole at z = 1).
    pub x1: Option<[f64; 2]>,
}

impl Switching {
    /// Exact (ZOH) discretisation of `sw` at step `dt` [s].
    pub fn exact(sw: &SwitchingParams, dt: f64) -> Self {
        let (w0, z) = (sw.omega0_rad_s, sw.zeta);
        let a_lp = nalgebra::dmatrix![0.0, 1.0; -w0 * w0, -2.0 * z * w0];
        let b_lp = nalgebra::dmatrix![0.0; w0 * w0];
        let (phi_lp, g_lp) = zoh_matrices(&a_lp, &b_lp, dt);
        let x1 = (Mat::identity(2, 2) - &phi_lp)
            .try_inverse()
            .map(|m| m * &g_lp);
        Switching {
            phi: [
                phi_lp[(0, 0)],
                phi_lp[(0, 1)],
                phi_lp[(1, 0)],
                phi_lp[(1, 1)],
            ],
            gamma: [g_lp[(0, 0)], g_lp[(1, 0)]],
            c: [1.0, 0.0],
            x1: x1.map(|x| [x[(0, 0)], x[(1, 0)]]),
        }
    }

    /// The coefficients a batch carries.
    pub fn of_header(h: &BatchHeader) -> Self {
        Switching {
            phi: h.sw_phi,
            gamma: h.sw_gamma,
            c: h.sw_c,
            x1: Some(h.sw_x1),
        }
    }

    /// One step: returns `s = C x`, then advances `x` with the input `star` (`s*_i`, 0 or 1).
    #[inline]
    pub fn step(&self, x: &mut [f64; 2], star: f64) -> f64 {
        let [x0, x1] = *x;
        let s = self.c[0] * x0 + self.c[1] * x1;
        *x = [
            self.phi[0] * x0 + self.phi[1] * x1 + self.gamma[0] * star,
            self.phi[2] * x0 + self.phi[3] * x1 + self.gamma[1] * star,
        ];
        s
    }
}

/// The selection `s*` of Eq. 22 among `n` evaluated residuals `r_e(i)`: the smallest, scanning from
/// the previous choice `prev` so that ties keep it (the first strictly smaller one wins).
#[inline]
pub fn select_by(n: usize, prev: usize, r_e: impl Fn(usize) -> f64) -> usize {
    let mut b = prev;
    for i in 0..n {
        if r_e(i) < r_e(b) {
            b = i;
        }
    }
    b
}

/// [`select_by`] over a slice.
#[inline]
pub fn select(r_e: &[f64], prev: usize) -> usize {
    select_by(r_e.len(), prev, |i| r_e[i])
}

/// Evaluator, selection and switching state of one run over `nc` design cases.
#[derive(Clone, Debug, PartialEq)]
pub struct Detector {
    /// Evaluator states `x_e,i`.
    pub x_e: Vec<f64>,
    /// Evaluated residuals `r_e,i` of the last step.
    pub r_e: Vec<f64>,
    /// Switching low-pass states.
    pub sw_x: Vec<[f64; 2]>,
    /// Switching indices `s_i` (of the last step; initially 1 for the initial case, 0 otherwise).
    pub s: Vec<f64>,
    /// The selection `s*` (0-based case).
    pub best: usize,
}

impl Detector {
    /// Initial state: every evaluator at zero, the switching at the initial case `ic`, whose
    /// low-pass starts at its unit steady state `x1`.
    pub fn new(nc: usize, ic: usize, x1: [f64; 2]) -> Self {
        let mut d = Detector {
            x_e: vec![0.0; nc],
            r_e: vec![0.0; nc],
            sw_x: vec![[0.0; 2]; nc],
            s: vec![0.0; nc],
            best: ic,
        };
        if nc > 0 {
            d.sw_x[ic] = x1;
            d.s[ic] = 1.0;
        }
        d
    }

    /// One step from the residuals `r` (one per case): evaluators, selection, switching.
    // Index loops over the per-case arrays read like Eq. 19-22.
    #[allow(clippy::needless_range_loop)]
    #[inline]
    pub fn step(&mut self, ev: &Evaluator, sw: &Switching, r: &[f64]) {
        let nc = self.x_e.len();
        for i in 0..nc {
            self.r_e[i] = ev.step(&mut self.x_e[i], r[i]);
        }
        let b = select(&self.r_e, self.best);
        self.best = b;
        for i in 0..nc {
            let star = if i == b { 1.0 } else { 0.0 };
            self.s[i] = sw.step(&mut self.sw_x[i], star);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn selection_scans_from_the_previous_choice() {
        assert_eq!(select(&[1.0, 0.4, 0.5], 2), 1);
        assert_eq!(
            select(&[0.5, 1.0, 0.5], 2),
            2,
            "a tie keeps the previous choice"
        );
        assert_eq!(select(&[0.5, 1.0, 0.5], 1), 0);
        assert_eq!(select(&[], 0), 0);
    }
}
