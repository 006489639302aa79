//! The noise-aware synthesis [`synthesize_mdfs_noise_aware`] (issue 14): exact gust decoupling as in
//! [`super::synthesize_mdfs`], with the freedom that exact decoupling leaves spent on sensor noise.
//!
//! # What is free once the gust is decoupled exactly
//!
//! Every filter `r_i = h_i^T F_w [y; u]` with `F_w` the vector residual of step 3 (any observer gain
//! `L` that places the poles inside radius rho) and any stable post-filter `P` of the residual
//! decouples the commands and the gust of model i exactly: `R_ii = P h_i^T (F_w V_i) = 0` because
//! `F_w V_i = 0` for every L. The exact design fixes one direction h for all filters, the observer
//! state weight 1 and no post-filter. The noise-aware design chooses, per filter i, among candidates
//! (observer state weight `w` of [`NoiseAwareOptions::observer_weights`], first-order low-pass
//! post-filter of corner `f_c` of [`NoiseAwareOptions::lowpass_hz`], 0 = none) and over the
//! direction h_i, to maximise
//!
//! ```text
//! J_i(h) = min_{j != i} ||h^T E_ij||_grid / sqrt(h^T N h),   E_ij = P F_w V_j,
//! N = C X C^T + D S D^T,   X = A X A^T + B S B^T,   S = diag(std^2 on the measured inputs, 0 on commands)
//! ```
//!
//! the smallest off-diagonal gap (frequency-grid peak of the internal form, paper Eq. 17 and Fig. 9)
//! over the rms of the residual under white sensor noise of standard deviation `std` per sample
//! (the discrete H2 gain of the filter from the noise-weighted measured inputs, as
//! `crate::tune::noise_gains` computes it for a bundle). Both are scale-free in h, so the design is
//! independent of the normalisation that follows. `N` is the output covariance of the vector
//! residual (discrete Lyapunov equation, Smith doubling), so the noise gain of any h is exact.
//!
//! The maximisation of the non-smooth max-min ratio over h is heuristic (a local optimum), in the
//! spirit of approximate fault-detection synthesis (A. Varga, *Solving Fault Diagnosis Problems*,
//! Springer 2017, §5.3, where the AFDP maximises a gap over a noise attenuation): starts are the
//! generalised eigenvectors maximising `h^T S_ij h / h^T N h` (mismatch energy on the grid over the
//! noise variance) for each other model j and for their sum, and the common direction of the exact
//! design (so with its candidate `(w, f_c) = (observer_state_weight, 0)` in the lists, the result is
//! never worse than the exact design in `J`); each start is improved by a deterministic pattern search
//! (coordinate steps of 30 % down to 0.1 % of |h| in an orthonormal basis of the residual's range).
//!
//! Exactness is a constraint, not assumed: a direction whose own-model response on the grid
//! (rounding-level leakage of deflated modes) exceeds `exactness_tol` times its gap counts as
//! infeasible (`J = 0`), and the searched directions are tried best first until one passes the
//! exact-norm check `||R_ii|| <= exactness_tol min_j ||R_ij||` of the exact design (the exact
//! design's own direction is among them). The chosen filter is then normalised (paper Eq. 23) and
//! reduced exactly as the exact design (module documentation, steps 5-6).

use super::approximate::best_ratio_direction;
use super::direction::{energy, normalised_scales};
use super::exact::{check_feedthrough, exact_design, residual_direction, scalar_filter};
use super::internal::{gain, internal_form, products};
use super::prepare::prepare_family;
use super::sampled::grid_peak;
use super::vector_filter::{vector_filter, VectorFilter};
use super::{lti, MdfError, MdfOptions, MdfSynthesis, C64};
use crate::lti::reduce::jacobi_svd;
use crate::lti::stein::stein_smith;
use crate::lti::{Continuous, Discrete, Mat, StateSpace};
use nalgebra::DMatrix;

/// Options of [`synthesize_mdfs_noise_aware`].
#[derive(Clone, Debug, PartialEq)]
pub struct NoiseAwareOptions {
    /// Standard deviation of the white sensor noise per measured output and sample, in the order of
    /// [`super::MdfSignals::measured`] [output units] (default: the typical levels of
    /// [`crate::signals::TYPICAL_SENSOR_NOISE_STD`], `sweep --noise typical`). Only the ratios
    /// between the channels matter: `J` is invariant to a common factor.
    pub noise_std: Vec<f64>,
    /// Observer state weights tried (the `observer_state_weight` of the dual LQR, step 3) [-]
    /// (default 1, 1e-2, 1e2).
    pub observer_weights: Vec<f64>,
    /// Corner frequencies of the first-order low-pass post-filter tried, 0 = none [Hz] (default 0,
    /// 10, 2). Each must be 0 or place its pole inside the radius rho of the filter poles
    /// (`2 pi f_c >= decay_rate_per_s`) and below the Nyquist frequency.
    pub lowpass_hz: Vec<f64>,
}

impl Default for NoiseAwareOptions {
    fn default() -> Self {
        NoiseAwareOptions {
            noise_std: crate::signals::TYPICAL_SENSOR_NOISE_STD
                .iter()
                .map(|(_, s)| *s)
                .collect(),
            observer_weights: vec![1.0, 1e-2, 1e2],
            lowpass_hz: vec![0.0, 10.0, 2.0],
        }
    }
}

impl NoiseAwareOptions {
    /// Checks the fields against the MDF options; errors name the field.
    pub fn validate(&self, opts: &MdfOptions) -> Result<(), MdfError> {
        let bad = |field, reason: String| Err(MdfError::BadOption { field, reason });
        let p = opts.signals.measured.len();
        if self.noise_std.len() != p
            || self.noise_std.iter().any(|s| !(s.is_finite() && *s >= 0.0))
            || self.noise_std.iter().all(|s| *s == 0.0)
        {
            return bad(
                "noise_std",
                format!(
                    "need {p} finite standard deviations >= 0 (one per measured output, not all 0), got {:?}",
                    self.noise_std
                ),
            );
        }
        if self.observer_weights.is_empty()
            || self
                .observer_weights
                .iter()
                .any(|w| !(w.is_finite() && *w > 0.0))
        {
            return bad(
                "observer_weights",
                format!("need finite weights > 0, got {:?}", self.observer_weights),
            );
        }
        let nyquist_hz = 0.5 / opts.filter_dt_s;
        let slowest_hz = opts.decay_rate_per_s / (2.0 * std::f64::consts::PI);
        if self.lowpass_hz.is_empty()
            || self
                .lowpass_hz
                .iter()
                .any(|f| !(f.is_finite() && (*f == 0.0 || (*f >= slowest_hz && *f < nyquist_hz))))
        {
            return bad(
                "lowpass_hz",
                format!(
                    "need 0 (none) or corners in [{slowest_hz:.4}, {nyquist_hz}) Hz (pole inside the decay radius, below Nyquist), got {:?}",
                    self.lowpass_hz
                ),
            );
        }
        Ok(())
    }
}

/// What the noise-aware design chose for one filter, and its figures of merit.
#[derive(Clone, Debug, PartialEq)]
pub struct NoiseAwareChoice {
    /// Observer state weight of the chosen vector residual [-].
    pub observer_weight: f64,
    /// Corner of the low-pass post-filter [Hz], 0 = none.
    pub lowpass_hz: f64,
    /// Residual direction h_i (compressed scaled output space, unit norm).
    pub direction: Vec<f64>,
    /// `J_i` of the chosen full-order filter on the grid [1 / noise rms].
    pub ratio_grid: f64,
    /// `J_i` of the candidate of the exact design (its observer weight, no post-filter, the common
    /// direction) when it was among the candidates, for comparison.
    pub exact_ratio_grid: Option<f64>,
}

/// The rms of the residual of `q` (one output, inputs `[measured; commands]`) under white noise
/// of standard deviation `std[k]` per sample on measured input k (none on the commands): the
/// discrete H2 norm of `q` with its measured input columns scaled by `std`.
pub fn noise_gain(q: &StateSpace<Discrete>, std: &[f64]) -> Result<f64, MdfError> {
    let (mut b, mut d) = (q.b().clone(), q.d().clone());
    for k in 0..q.n_inputs() {
        let s = std.get(k).copied().unwrap_or(0.0);
        b.column_mut(k).scale_mut(s);
        d.column_mut(k).scale_mut(s);
    }
    let w = StateSpace::new(q.a().clone(), b, q.c().clone(), d, q.time())
        .map_err(lti("noise gain: weighted filter"))?;
    crate::lti::norms::h2_norm(&w).map_err(lti("noise gain: H2 norm"))
}

/// The first-order low-pass `y[k] = a y[k-1] + (1 - a) r[k]`, `a = exp(-2 pi f_c T)` (unit DC gain,
/// no delay), applied to every output of `f`: states `[x; s]` with `s = y[k-1]`. `f` itself when
/// `fc_hz` is 0.
pub(super) fn with_lowpass(
    f: &StateSpace<Discrete>,
    fc_hz: f64,
) -> Result<StateSpace<Discrete>, MdfError> {
    if fc_hz == 0.0 {
        return Ok(f.clone());
    }
    let dt = f.time().dt;
    let a = (-2.0 * std::f64::consts::PI * fc_hz * dt).exp();
    let (n, r, p) = (f.n_states(), f.n_outputs(), f.n_inputs());
    let mut ac = Mat::zeros(n + r, n + r);
    ac.view_mut((0, 0), (n, n)).copy_from(f.a());
    ac.view_mut((n, 0), (r, n)).copy_from(&(f.c() * (1.0 - a)));
    ac.view_mut((n, n), (r, r))
        .copy_from(&(Mat::identity(r, r) * a));
    let mut bc = Mat::zeros(n + r, p);
    bc.rows_mut(0, n).copy_from(f.b());
    bc.rows_mut(n, r).copy_from(&(f.d() * (1.0 - a)));
    let mut cc = Mat::zeros(r, n + r);
    cc.columns_mut(0, n).copy_from(&(f.c() * (1.0 - a)));
    cc.columns_mut(n, r).copy_from(&(Mat::identity(r, r) * a));
    let dc = f.d() * (1.0 - a);
    StateSpace::new(ac, bc, cc, dc, f.time())
        .and_then(|s| s.named(f.inputs(), f.outputs()))
        .map_err(lti("low-pass post-filter"))
}

/// Output covariance `N = C X C^T + D S D^T` of `f` under white noise with covariance
/// `S = diag(std^2)` on its first inputs, `X = A X A^T + B S B^T` (Smith doubling, Schur-based
/// `dlyap` as the fallback).
fn output_covariance(f: &StateSpace<Discrete>, std: &[f64]) -> Result<Mat, MdfError> {
    let p = f.n_inputs();
    let s = Mat::from_fn(p, p, |a, b| {
        if a == b {
            std.get(a).map_or(0.0, |v| v * v)
        } else {
            0.0
        }
    });
    let q = f.b() * &s * f.b().transpose();
    let x = match stein_smith(f.a(), &q) {
        Some(x) => x,
        None => crate::lti::lyap::dlyap(f.a(), &q).map_err(lti("noise covariance (Stein)"))?,
    };
    let n = f.c() * x * f.c().transpose() + f.d() * s * f.d().transpose();
    Ok((&n + n.transpose()) * 0.5)
}

/// The data of one candidate `(w, f_c)` of filter i in an orthonormal basis `U` of the range of
/// its output map: the mismatch responses `U^T E_ij` on the grid (j != i) and the noise
/// covariance `U^T N U`.
struct Candidate {
    weight: f64,
    lowpass_hz: f64,
    /// Vector index into the vector filters of this weight.
    wi: usize,
    basis: Mat,
    /// Per other model j, the responses `U^T E_ij` on the grid (finite points only).
    mismatch: Vec<Vec<DMatrix<C64>>>,
    /// The response `U^T E_ii` on the own model (rounding level for an exact design).
    own: Vec<DMatrix<C64>>,
    /// Largest admissible `peak |h^T E_ii| / min_j peak |h^T E_ij|` on the grid.
    leak_tol: f64,
    noise: Mat,
}

/// The grid peak of `|g^T x|_2` over the responses `xs`.
fn row_peak(xs: &[DMatrix<C64>], g: &[f64]) -> f64 {
    let mut peak: f64 = 0.0;
    for x in xs {
        let mut s2 = 0.0;
        for l in 0..x.ncols() {
            let mut z = C64::new(0.0, 0.0);
            for k in 0..g.len() {
                z += x[(k, l)] * g[k];
            }
            s2 += z.norm_sqr();
        }
        peak = peak.max(s2);
    }
    peak.sqrt()
}

impl Candidate {
    /// `J(g)` for the direction `h = U g`: the grid peak of `|g^T U^T E_ij|_2` (the largest
    /// singular value of a row), smallest over j, over `sqrt(g^T U^T N U g)`; 0 (infeasible) when
    /// the own-model leakage exceeds `leak_tol` times that gap (a direction in which rounding-level
    /// leakage of deflated modes is no longer negligible).
    fn objective(&self, g: &[f64]) -> f64 {
        let gv = nalgebra::DVector::from_column_slice(g);
        let var = (gv.transpose() * &self.noise * &gv)[(0, 0)];
        let gap = self
            .mismatch
            .iter()
            .map(|e| row_peak(e, g))
            .fold(f64::INFINITY, f64::min);
        if !(row_peak(&self.own, g) <= self.leak_tol * gap) {
            return 0.0;
        }
        gap / var.max(f64::MIN_POSITIVE).sqrt()
    }
}

/// Deterministic pattern search on `J` from `g0`: coordinate steps of `s |g|` for s = 0.3 down to
/// 0.001 (each step size until no coordinate move improves, at most 40 sweeps). Returns `(g, J)`.
fn pattern_search(c: &Candidate, g0: Vec<f64>) -> (Vec<f64>, f64) {
    let mut g = g0;
    let mut best = c.objective(&g);
    for s in [0.3, 0.1, 0.03, 0.01, 0.003, 0.001] {
        for _ in 0..40 {
            let norm = g.iter().map(|x| x * x).sum::<f64>().sqrt();
            let mut improved = false;
            for k in 0..g.len() {
                for sign in [1.0, -1.0] {
                    let mut t = g.clone();
                    t[k] += sign * s * norm;
                    let v = c.objective(&t);
                    if v > best {
                        best = v;
                        g = t;
                        improved = true;
                    }
                }
            }
            if !improved {
                break;
            }
        }
    }
    let norm = g.iter().map(|x| x * x).sum::<f64>().sqrt();
    (g.iter().map(|x| x / norm).collect(), best)
}

/// Candidate data of filter i for vector filter `f` (observer weight `weight`, index `wi`) and
/// post-filter corner `fc`.
#[allow(clippy::too_many_arguments)]
fn candidate(
    i: usize,
    f: &StateSpace<Discrete>,
    weight: f64,
    wi: usize,
    fc: f64,
    weight_resp: &[Vec<DMatrix<C64>>],
    grid: &[f64],
    std: &[f64],
    leak_tol: f64,
) -> Result<Candidate, MdfError> {
    let fl = with_lowpass(f, fc)?;
    // Orthonormal basis of the range of [C D] (the residual lives in range(Psi^T)).
    let mut cd = Mat::zeros(fl.n_outputs(), fl.n_states() + fl.n_inputs());
    cd.columns_mut(0, fl.n_states()).copy_from(fl.c());
    cd.columns_mut(fl.n_states(), fl.n_inputs())
        .copy_from(fl.d());
    let (u, s, _) = jacobi_svd(&cd);
    let smax = s.first().copied().unwrap_or(0.0);
    let rank = s.iter().filter(|&&x| x > 1e-10 * smax).count();
    let basis = u.columns(0, rank).into_owned();
    let bt = basis.transpose();
    let btc = bt.map(|x| C64::new(x, 0.0));
    let fr = fl.freqresp(grid);
    let mismatch = (0..weight_resp.len())
        .filter(|&j| j != i)
        .map(|j| {
            products(&fr, &weight_resp[j])
                .iter()
                .map(|e| &btc * e)
                .filter(|e| e.iter().all(|z| z.re.is_finite() && z.im.is_finite()))
                .collect()
        })
        .collect();
    let own = products(&fr, &weight_resp[i])
        .iter()
        .map(|e| &btc * e)
        .filter(|e| e.iter().all(|z| z.re.is_finite() && z.im.is_finite()))
        .collect();
    let noise = &bt * output_covariance(&fl, std)? * &basis;
    Ok(Candidate {
        weight,
        lowpass_hz: fc,
        wi,
        basis,
        mismatch,
        own,
        leak_tol,
        noise,
    })
}

/// `||R_ij||_inf` (exact norms) of the scalar filter `q` of model i on every model j, with the
/// grid distinguishability test of the exact design.
fn exact_row(
    q: &StateSpace<Discrete>,
    i: usize,
    fam: &super::prepare::Family,
    opts: &MdfOptions,
) -> Result<Vec<f64>, MdfError> {
    let sresp = q.freqresp(&fam.grid);
    let n_models = fam.weights.len();
    let mut row = vec![0.0; n_models];
    for j in 0..n_models {
        if i != j {
            let grid_gap = grid_peak(&products(&sresp, &fam.weight_resp[j]));
            let bound = grid_peak(&sresp) * grid_peak(&fam.weight_resp[j]);
            if !(grid_gap > opts.distinguish_tol * bound) {
                return Err(MdfError::Indistinguishable {
                    i,
                    j,
                    gap: grid_gap,
                    relative: grid_gap / bound.max(f64::MIN_POSITIVE),
                });
            }
        }
        row[j] = gain(
            &internal_form(q, &fam.weights[j])?,
            &fam.grid,
            opts.hinf_rel_tol,
        )
        .0;
    }
    Ok(row)
}

/// Designs one exactly decoupling, noise-aware MDF per model (module documentation): per filter the
/// observer weight, post-filter and direction that maximise the smallest gap over the noise gain,
/// then normalisation (Eq. 23) and reduction as [`super::synthesize_mdfs`]. Errors as
/// [`super::synthesize_mdfs`], and [`MdfError::BadOption`] for `na`.
pub fn synthesize_mdfs_noise_aware(
    models: &[StateSpace<Continuous>],
    opts: &MdfOptions,
    na: &NoiseAwareOptions,
) -> Result<(MdfSynthesis, Vec<NoiseAwareChoice>), MdfError> {
    let fam = prepare_family(models, opts)?;
    na.validate(opts)?;
    let n_models = models.len();
    let m = opts.signals.commands.len();
    // Vector filters per observer weight (the same solvability checks as the exact design).
    let mut vfs: Vec<Vec<VectorFilter>> = Vec::with_capacity(na.observer_weights.len());
    for &w in &na.observer_weights {
        let o = MdfOptions {
            observer_state_weight: w,
            ..opts.clone()
        };
        let mut row = Vec::with_capacity(n_models);
        for (j, pm) in fam.prepared.iter().enumerate() {
            check_feedthrough(&fam.sampled[j], &fam.u0t_w, fam.us[m], j)?;
            row.push(vector_filter(pm, &fam.u0t_w, m, &o, j)?);
        }
        vfs.push(row);
    }
    // The exact design's common direction, when its observer weight is among the candidates.
    let exact_wi = na
        .observer_weights
        .iter()
        .position(|&w| w == opts.observer_state_weight);
    let h_exact = match exact_wi {
        Some(wi) => Some(residual_direction(&vfs[wi], &fam, opts)?),
        None => None,
    };
    let mut choices = Vec::with_capacity(n_models);
    let mut scalar = Vec::with_capacity(n_models);
    let mut chosen_wi = Vec::with_capacity(n_models);
    let mut g = vec![Vec::new(); n_models];
    for i in 0..n_models {
        // Every searched direction (and the exact design's own, unsearched), best first; the first
        // that passes the exactness check with exact norms is kept.
        let mut results: Vec<(f64, Vec<f64>, Candidate)> = Vec::new();
        let mut exact_ratio = None;
        for (wi, &w) in na.observer_weights.iter().enumerate() {
            for &fc in &na.lowpass_hz {
                let c = candidate(
                    i,
                    &vfs[wi][i].sys,
                    w,
                    wi,
                    fc,
                    &fam.weight_resp,
                    &fam.grid,
                    &na.noise_std,
                    opts.exactness_tol,
                )?;
                let mut starts: Vec<Vec<f64>> = Vec::new();
                let mut s_sum = Mat::zeros(c.noise.nrows(), c.noise.nrows());
                for e in &c.mismatch {
                    let s = energy(e);
                    starts.push(best_ratio_direction(&s, &c.noise));
                    s_sum += s;
                }
                starts.push(best_ratio_direction(&s_sum, &c.noise));
                if let (Some(h), true) = (&h_exact, Some(wi) == exact_wi && fc == 0.0) {
                    let g: Vec<f64> = (c.basis.transpose()
                        * nalgebra::DVector::from_column_slice(h))
                    .iter()
                    .copied()
                    .collect();
                    let v = c.objective(&g);
                    exact_ratio = Some(v);
                    results.push((v, g.clone(), c.clone_light()));
                    starts.push(g);
                }
                for g0 in starts {
                    let (g, v) = pattern_search(&c, g0);
                    if v > 0.0 {
                        results.push((v, g, c.clone_light()));
                    }
                }
            }
        }
        results.sort_by(|a, b| b.0.total_cmp(&a.0));
        let mut accepted = None;
        let mut last_ratio = f64::NAN;
        for (ratio, gdir, c) in results {
            let h: Vec<f64> = (&c.basis * nalgebra::DVector::from_vec(gdir))
                .iter()
                .copied()
                .collect();
            let f = with_lowpass(&vfs[c.wi][i].sys, c.lowpass_hz)?;
            let q = scalar_filter(&f, &Mat::from_row_slice(1, h.len(), &h), opts, i)?;
            let row = exact_row(&q, i, &fam, opts)?;
            let min_off = (0..n_models)
                .filter(|&j| j != i)
                .map(|j| row[j])
                .fold(f64::INFINITY, f64::min);
            last_ratio = row[i] / min_off;
            if last_ratio <= opts.exactness_tol {
                accepted = Some((
                    q,
                    row,
                    c.wi,
                    NoiseAwareChoice {
                        observer_weight: c.weight,
                        lowpass_hz: c.lowpass_hz,
                        direction: h,
                        ratio_grid: ratio,
                        exact_ratio_grid: exact_ratio,
                    },
                ));
                break;
            }
        }
        let Some((q, row, wi, choice)) = accepted else {
            return Err(MdfError::UndetectableGustZero {
                model: i,
                reason: format!(
                    "noise-aware design: no candidate decouples exactly (last ||R_ii|| / min_j ||R_ij|| = {last_ratio:.2e} > exactness_tol = {:.1e})",
                    opts.exactness_tol
                ),
            });
        };
        scalar.push(q);
        g[i] = row;
        chosen_wi.push(wi);
        choices.push(choice);
    }
    let c = normalised_scales(&g);
    let mut designs = Vec::with_capacity(n_models);
    for i in 0..n_models {
        designs.push(exact_design(
            i,
            &scalar[i],
            c[i],
            &g[i],
            &vfs[chosen_wi[i]][i],
            &fam,
            opts,
        )?);
    }
    let gap = designs.iter().map(|d| d.r_row.clone()).collect();
    Ok((
        MdfSynthesis {
            designs,
            gap,
            output_scale: fam.ys.clone(),
            input_scale: fam.us.clone(),
            dropped_output_combinations: fam.dropped.clone(),
            residual_direction: Vec::new(),
            normalisation: c,
        },
        choices,
    ))
}

impl Candidate {
    /// The fields needed after the search (no grid data).
    fn clone_light(&self) -> Candidate {
        Candidate {
            weight: self.weight,
            lowpass_hz: self.lowpass_hz,
            wi: self.wi,
            basis: self.basis.clone(),
            mismatch: Vec::new(),
            own: Vec::new(),
            leak_tol: self.leak_tol,
            noise: Mat::zeros(0, 0),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::synth::mdf::test_support::{flexible, opts};
    use crate::synth::mdf::{synthesize_mdfs, Decoupling};

    fn na5() -> NoiseAwareOptions {
        NoiseAwareOptions {
            noise_std: vec![1e-3, 3e-3, 0.02, 0.02, 2e-3],
            ..NoiseAwareOptions::default()
        }
    }

    #[test]
    fn noise_gain_of_a_first_order_filter() {
        // x+ = a x + b n, r = c x + d n (second input a command, no noise): the output variance under
        // white noise of std s is s^2 (d^2 + c^2 b^2 / (1 - a^2)) (impulse response d, c b a^k:
        // geometric series).
        let (a, b, c, d, s) = (0.8, 0.5, 2.0, 0.3, 0.1);
        let q = StateSpace::new(
            Mat::from_element(1, 1, a),
            Mat::from_row_slice(1, 2, &[b, 7.0]),
            Mat::from_element(1, 1, c),
            Mat::from_row_slice(1, 2, &[d, 5.0]),
            Discrete { dt: 0.002 },
        )
        .unwrap();
        let want = s * (d * d + c * c * b * b / (1.0 - a * a)).sqrt();
        let got = noise_gain(&q, &[s]).unwrap();
        assert!((got - want).abs() < 1e-12 * want, "{got} vs {want}");
    }

    #[test]
    fn lowpass_and_noise_covariance_by_independent_computation() {
        let f = vector_test_filter();
        let fc = 5.0;
        let lp = with_lowpass(&f, fc).unwrap();
        let a = (-2.0 * std::f64::consts::PI * fc * 0.002).exp();
        // Frequency response: LP(z) F(z) with LP(z) = (1 - a) / (1 - a z^-1), evaluated directly.
        let w = [0.0, 3.0, 100.0];
        let fr = f.freqresp(&w);
        let lr = lp.freqresp(&w);
        for k in 0..w.len() {
            let z = C64::from_polar(1.0, w[k] * 0.002);
            let l = C64::new(1.0 - a, 0.0) / (C64::new(1.0, 0.0) - C64::new(a, 0.0) / z);
            let want = &fr[k] * l;
            assert!(
                (&lr[k] - &want).norm() < 1e-10 * want.norm(),
                "w = {}",
                w[k]
            );
        }
        // Output covariance = sum over the impulse response D, C A^k B of h S h^T (truncated sum).
        let std = [0.3, 0.7];
        let s = Mat::from_diagonal(&nalgebra::DVector::from_vec(vec![0.09, 0.49, 0.0]));
        let mut want = lp.d() * &s * lp.d().transpose();
        let mut ak = Mat::identity(lp.n_states(), lp.n_states());
        for _ in 0..4000 {
            let h = lp.c() * &ak * lp.b();
            want += &h * &s * h.transpose();
            ak = &ak * lp.a();
        }
        let got = output_covariance(&lp, &std).unwrap();
        assert!(
            (&got - &want).norm() < 1e-9 * want.norm(),
            "{got} vs {want}"
        );
    }

    /// A stable 2-state, 2-output, 3-input discrete system.
    fn vector_test_filter() -> StateSpace<Discrete> {
        StateSpace::new(
            Mat::from_row_slice(2, 2, &[0.9, 0.1, -0.2, 0.7]),
            Mat::from_row_slice(2, 3, &[1.0, 0.0, 0.5, 0.3, 1.0, -0.4]),
            Mat::from_row_slice(2, 2, &[1.0, 0.5, 0.0, 2.0]),
            Mat::from_row_slice(2, 3, &[0.1, 0.0, 0.2, 0.0, 0.3, 0.0]),
            Discrete { dt: 0.002 },
        )
        .unwrap()
    }

    #[test]
    fn noise_aware_design_is_exact_and_no_worse_than_the_exact_one() {
        let models: Vec<_> = [1.0, 0.95, 0.9]
            .iter()
            .map(|&f| flexible(f, 0.05, false))
            .collect();
        let o = opts();
        let na = na5();
        let (syn, choices) = synthesize_mdfs_noise_aware(&models, &o, &na).unwrap();
        let exact = synthesize_mdfs(&models, &o).unwrap();
        for (i, (d, ch)) in syn.designs.iter().zip(&choices).enumerate() {
            assert_eq!(d.decoupling, Decoupling::Exact);
            // Eq. 18 (i) on the full filter (exact norm) and on the filter used.
            assert!(
                d.r_ii_full < 1e-8 * d.r_ij_min,
                "filter {i}: {}",
                d.r_ii_full
            );
            assert!(d.r_row[i] < 1e-3 * d.r_ij_min, "filter {i}: {:?}", d.r_row);
            // The exact design's candidate was among those searched, so the optimum is no worse.
            let ex = ch.exact_ratio_grid.expect("weight 1 is a candidate");
            assert!(ch.ratio_grid >= ex, "filter {i}: {} < {ex}", ch.ratio_grid);
            // Independent check of the reported figures, through the internal form R_ij = Q_i V_j
            // of the full filter: its grid peaks over the H2 noise gain reproduce J on the grid, and
            // the exact H-inf gaps (>= the grid peaks) give at least as much.
            let fam = prepare_family(&models, &o).unwrap();
            let figures = |q: &StateSpace<Discrete>| {
                let ng = noise_gain(q, &na.noise_std).unwrap();
                let (mut grid_gap, mut hinf_gap) = (f64::INFINITY, f64::INFINITY);
                for j in (0..3).filter(|&j| j != i) {
                    let r = internal_form(q, &fam.weights[j]).unwrap();
                    grid_gap = grid_gap.min(grid_peak(&r.freqresp(&fam.grid)));
                    hinf_gap = hinf_gap.min(gain(&r, &fam.grid, 1e-8).0);
                }
                (grid_gap / ng, hinf_gap / ng, hinf_gap)
            };
            let (j_grid, j_hinf, gap) = figures(&d.full);
            // Unit-minimum normalisation of the full filters (exact norms, as normalised).
            assert!(
                gap >= 1.0 - 1e-5,
                "filter {i}: smallest full-order gap {gap}"
            );
            assert!(
                (j_grid - ch.ratio_grid).abs() < 1e-6 * ch.ratio_grid,
                "filter {i}: {j_grid} vs reported {}",
                ch.ratio_grid
            );
            assert!(
                j_hinf >= j_grid * (1.0 - 1e-6),
                "filter {i}: {j_hinf} < {j_grid}"
            );
            // The exact design's own filter gives its candidate's J.
            let (e_grid, e_hinf, _) = figures(&exact.designs[i].full);
            assert!(
                (e_grid - ex).abs() < 1e-6 * ex,
                "exact filter {i}: {e_grid} vs candidate {ex}"
            );
            assert!(e_hinf >= e_grid * (1.0 - 1e-6));
        }
    }

    #[test]
    fn bad_noise_aware_options_are_named() {
        let models: Vec<_> = [1.0, 0.9]
            .iter()
            .map(|&f| flexible(f, 0.05, false))
            .collect();
        for (na, field) in [
            (
                NoiseAwareOptions {
                    noise_std: vec![1.0; 4],
                    ..na5()
                },
                "noise_std",
            ),
            (
                NoiseAwareOptions {
                    observer_weights: vec![],
                    ..na5()
                },
                "observer_weights",
            ),
            (
                NoiseAwareOptions {
                    lowpass_hz: vec![0.01],
                    ..na5()
                },
                "lowpass_hz",
            ),
        ] {
            match synthesize_mdfs_noise_aware(&models, &opts(), &na) {
                Err(MdfError::BadOption { field: f, .. }) => assert_eq!(f, field),
                other => panic!("{field}: {:?}", other.map(|_| ())),
            }
        }
    }
}
