//! The approximate alternative [`synthesize_mdfs_approximate`] (Varga's AMD problem) for families
//! where exact gust decoupling is impossible: Kalman-type observer residuals, the best-ratio
//! residual direction, fixed-order reduction and the normalisation of the exact design.

use super::direction::{dominant_direction, energy, normalised_scales};
use super::internal::{gain, internal_form, products};
use super::prepare::{prepare_family, Family, Prepared};
use super::reduce::weighted_balancing;
use super::sampled::grid_peak;
use super::{
    lti, weighted_err, Decoupling, MdfDesign, MdfError, MdfOptions, MdfSynthesis, Reduction, C64,
    RESIDUAL_OUTPUT,
};
use crate::lti::linalg::spectral_radius;
use crate::lti::riccati::dlqr;
use crate::lti::weighted::truncate;
use crate::lti::{Continuous, Discrete, LtiError, Mat, StateSpace};
use nalgebra::DMatrix;

/// Options of [`synthesize_mdfs_approximate`].
#[derive(Clone, Debug, PartialEq)]
pub struct ApproxOptions {
    /// Order of every filter (fixed-order problem) [-] (default 20).
    pub order: usize,
    /// Gust intensities tried in the Kalman-type observer, per unit normalised gust, relative to the
    /// unit measurement weight [-] (default 1e-2, 1, 1e2, 1e4); the one with the best gap ratio is kept.
    pub gust_weights: Vec<f64>,
}

impl Default for ApproxOptions {
    fn default() -> Self {
        ApproxOptions {
            order: 20,
            gust_weights: vec![1e-2, 1.0, 1e2, 1e4],
        }
    }
}

/// Observer residual with a Kalman-type gain that treats the gust as correlated process and
/// measurement noise of intensity `wd` (per normalised gust): `e = y~ - C x^ - D_u u`,
/// `x^+ = A x^ + B_u u + L e`, `L = L' + S V^-1` from the DARE of `A' = A - S V^-1 C`,
/// `W' = q I + wd B_d B_d^T - S V^-1 S^T`, `V = I + wd D_d D_d^T`, `S = wd B_d D_d^T`
/// (poles inside radius rho as in the exact design). Commands are decoupled exactly, the gust is not.
fn kalman_residual_filter(
    pm: &Prepared,
    gust_scale: f64,
    u0t_w: &Mat,
    n_commands: usize,
    opts: &MdfOptions,
    wd: f64,
    j: usize,
) -> Result<StateSpace<Discrete>, MdfError> {
    let dt = opts.filter_dt_s;
    let n = pm.a.nrows();
    let r = pm.c.nrows();
    let bd = &pm.bd * gust_scale;
    let dd = &pm.dd * gust_scale;
    let v = Mat::identity(r, r) + &dd * dd.transpose() * wd;
    let vinv = v.clone().try_inverse().ok_or(MdfError::Lti {
        context: format!("model {j}: V"),
        source: LtiError::Singular("V"),
    })?;
    let sm = &bd * dd.transpose() * wd;
    let ap = &pm.a - &sm * &vinv * &pm.c;
    let mut wp = Mat::identity(n, n) * opts.observer_state_weight + &bd * bd.transpose() * wd
        - &sm * &vinv * sm.transpose();
    wp = (&wp + wp.transpose()) * 0.5;
    let rho = (-opts.decay_rate_per_s * dt).exp();
    let (k, _) = dlqr(&(ap.transpose() / rho), &pm.c.transpose(), &wp, &v).map_err(lti(
        format!("model {j}: Kalman-type observer Riccati equation"),
    ))?;
    let l = k.transpose() * rho + &sm * &vinv;
    let af = &pm.a - &l * &pm.c;
    let p = u0t_w.ncols();
    let mut b = Mat::zeros(n, p + n_commands);
    b.columns_mut(0, p).copy_from(&(&l * u0t_w));
    b.columns_mut(p, n_commands)
        .copy_from(&(&pm.bu - &l * &pm.du));
    let mut d = Mat::zeros(r, p + n_commands);
    d.columns_mut(0, p).copy_from(u0t_w);
    d.columns_mut(p, n_commands).copy_from(&(-&pm.du));
    StateSpace::new(af, b, -pm.c.clone(), d, Discrete { dt })
        .map_err(lti(format!("model {j}: approximate filter")))
}

/// Direction h maximising `h^T S_gap h / h^T S_own h` (generalised Rayleigh quotient, regularised).
pub(super) fn best_ratio_direction(s_gap: &Mat, s_own: &Mat) -> Vec<f64> {
    let r = s_gap.nrows();
    let reg =
        s_own + Mat::identity(r, r) * (1e-9 * s_own.trace().max(f64::MIN_POSITIVE) / r as f64);
    let Some(ch) = reg.clone().cholesky() else {
        return dominant_direction(s_gap);
    };
    let li = ch.l().try_inverse().unwrap_or_else(|| Mat::identity(r, r));
    let m = &li * s_gap * li.transpose();
    let y = dominant_direction(&((&m + m.transpose()) * 0.5));
    let h = li.transpose() * nalgebra::DVector::from_vec(y);
    let h = &h / h.norm();
    let mut hv: Vec<f64> = h.iter().copied().collect();
    let imax = (0..r)
        .max_by(|&a, &b| hv[a].abs().total_cmp(&hv[b].abs()))
        .unwrap_or(0);
    if hv[imax] < 0.0 {
        hv.iter_mut().for_each(|x| *x = -*x);
    }
    hv
}

/// The approximate model-detection alternative (Varga's AMD problem, *Solving Fault Diagnosis
/// Problems*, §5.2) for families where exact gust decoupling is impossible: per model a fixed-order
/// filter that decouples the commands exactly and keeps `min_j ||R_ij|| / ||R_ii||` large.
///
/// Heuristic maximisation over a family of candidates, not a global optimum: for each gust weight of
/// `approx.gust_weights` a Kalman-type observer residual (gust as correlated noise), the residual
/// direction h_i maximising the ratio of mismatch energy to own-gust energy (generalised Rayleigh
/// quotient on the frequency grid); the candidate with the best grid ratio is reduced to
/// `approx.order` states by input-weighted balanced truncation (the next stable order if that one
/// is unstable) and normalised as the exact filters. [`MdfDesign::decoupling`] reports the achieved
/// ratio (exact norms), [`MdfDesign::reduction`] the order.
pub fn synthesize_mdfs_approximate(
    models: &[StateSpace<Continuous>],
    opts: &MdfOptions,
    approx: &ApproxOptions,
) -> Result<MdfSynthesis, MdfError> {
    check_approx_options(approx)?;
    let fam = prepare_family(models, opts)?;
    let n_models = models.len();
    let mut inputs: Vec<String> = opts.signals.measured.clone();
    inputs.extend(opts.signals.commands.iter().cloned());
    let mut fixed = Vec::with_capacity(n_models);
    let mut fulls = Vec::with_capacity(n_models);
    let mut orders = Vec::with_capacity(n_models);
    for i in 0..n_models {
        let q = best_candidate(i, &fam, opts, approx, &inputs)?;
        let (reduced, order) = fixed_order(&q, &fam.weights[i], approx.order)?;
        fulls.push(q);
        fixed.push(reduced);
        orders.push(order);
    }
    let g = approximate_gaps(&fixed, &fam, opts)?;
    let c = normalised_scales(&g);
    let scale = |q: &StateSpace<Discrete>, k: f64| {
        q.with_matrices(q.a().clone(), q.b().clone(), q.c() * k, q.d() * k)
            .map_err(lti("scaled filter"))
    };
    let mut designs = Vec::with_capacity(n_models);
    for i in 0..n_models {
        let filter = scale(&fixed[i], c[i])?;
        let full = scale(&fulls[i], c[i])?;
        let r_row: Vec<f64> = g[i].iter().map(|v| v * c[i]).collect();
        let r_ij_min = (0..n_models)
            .filter(|&j| j != i)
            .map(|j| r_row[j])
            .fold(f64::INFINITY, f64::min);
        let r_ii_full = gain(
            &internal_form(&full, &fam.weights[i])?,
            &fam.grid,
            opts.hinf_rel_tol,
        )
        .0;
        designs.push(MdfDesign {
            max_pole_modulus: spectral_radius(filter.a()),
            reduced: (orders[i] < full.n_states()).then(|| filter.clone()),
            filter,
            full,
            model_order: fam.sampled[i].n(),
            design_model_order: fam.design_orders[i],
            prep_error_bound: fam.prepared[i].error_bound,
            reduction: Reduction::FixedOrder { order: orders[i] },
            decoupling: Decoupling::Approximate {
                ratio: r_ij_min / r_row[i].max(f64::MIN_POSITIVE),
            },
            r_ii_full,
            r_ii_reduced: Some(r_row[i]),
            r_row,
            r_ij_min,
            unobservable_removed: 0,
            gust_zeros_removed_rad_s: Vec::new(),
        });
    }
    Ok(fam.synthesis(designs, Vec::new(), c))
}

/// Checks the fields of [`ApproxOptions`]; errors name them. Extracted from
/// [`synthesize_mdfs_approximate`], same tests in the same order.
fn check_approx_options(approx: &ApproxOptions) -> Result<(), MdfError> {
    if approx.order == 0 {
        return Err(MdfError::BadOption {
            field: "order",
            reason: "must be at least 1".into(),
        });
    }
    if approx.gust_weights.is_empty()
        || approx
            .gust_weights
            .iter()
            .any(|w| !(w.is_finite() && *w >= 0.0))
    {
        return Err(MdfError::BadOption {
            field: "gust_weights",
            reason: format!("need finite weights >= 0, got {:?}", approx.gust_weights),
        });
    }
    Ok(())
}

/// The candidate filter of model i with the best grid gap ratio over the gust weights of
/// `approx`: Kalman-type observer residual, best-ratio direction h_i, scalar filter. Extracted
/// from [`synthesize_mdfs_approximate`], same operations in the same order.
fn best_candidate(
    i: usize,
    fam: &Family,
    opts: &MdfOptions,
    approx: &ApproxOptions,
    inputs: &[String],
) -> Result<StateSpace<Discrete>, MdfError> {
    let n_models = fam.prepared.len();
    let m = opts.signals.commands.len();
    let mut best: Option<(f64, StateSpace<Discrete>)> = None;
    for &wd in &approx.gust_weights {
        let f = kalman_residual_filter(&fam.prepared[i], fam.us[m], &fam.u0t_w, m, opts, wd, i)?;
        let fr = f.freqresp(&fam.grid);
        let own = products(&fr, &fam.weight_resp[i]);
        let own_d: Vec<DMatrix<C64>> = own.iter().map(|e| e.columns(m, 1).into_owned()).collect();
        let mut s_gap = Mat::zeros(f.n_outputs(), f.n_outputs());
        let others: Vec<Vec<DMatrix<C64>>> = (0..n_models)
            .filter(|&j| j != i)
            .map(|j| products(&fr, &fam.weight_resp[j]))
            .collect();
        for e in &others {
            s_gap += energy(e);
        }
        let h = best_ratio_direction(&s_gap, &energy(&own_d));
        let hrow = Mat::from_row_slice(1, h.len(), &h);
        let hc = DMatrix::<C64>::from_fn(1, h.len(), |_, k| C64::new(h[k], 0.0));
        let num = others
            .iter()
            .map(|e| grid_peak(&e.iter().map(|x| &hc * x).collect::<Vec<_>>()))
            .fold(f64::INFINITY, f64::min);
        let den = grid_peak(&own.iter().map(|x| &hc * x).collect::<Vec<_>>());
        let ratio = num / den.max(f64::MIN_POSITIVE);
        let q = StateSpace::with_names(
            f.a().clone(),
            f.b().clone(),
            &hrow * f.c(),
            &hrow * f.d(),
            f.time(),
            inputs,
            &[RESIDUAL_OUTPUT.to_string()],
        )
        .map_err(lti(format!("model {i}: approximate scalar filter")))?;
        if best.as_ref().is_none_or(|(r0, _)| ratio > *r0) {
            best = Some((ratio, q));
        }
    }
    let (_, q) = best.expect("at least one gust weight");
    Ok(q)
}

/// Reduction of the candidate `q` to `fixed` states (or the next stable order) by input-weighted
/// balanced truncation with `weight`: `(filter, order)`; `q` itself when `fixed` is not below its
/// order. Extracted from [`synthesize_mdfs_approximate`], same operations in the same order.
fn fixed_order(
    q: &StateSpace<Discrete>,
    weight: &StateSpace<Discrete>,
    fixed: usize,
) -> Result<(StateSpace<Discrete>, usize), MdfError> {
    let n = q.n_states();
    let mut reduced = q.clone();
    let mut order = n;
    if fixed < n {
        let (tl, tr, s) = weighted_balancing(q, weight)?;
        let nmax = s.iter().filter(|&&x| x > 0.0).count().min(n);
        for r in fixed..=nmax {
            let c = truncate(q, &tl, &tr, &s, r).map_err(weighted_err)?;
            if spectral_radius(c.a()) < 1.0 {
                reduced = c;
                order = r;
                break;
            }
        }
    }
    Ok((reduced, order))
}

/// `g[i][j] = ||R_ij||_inf` (exact norms) of the fixed-order filters, with the distinguishability
/// test. Extracted from [`synthesize_mdfs_approximate`], same operations in the same order.
fn approximate_gaps(
    fixed: &[StateSpace<Discrete>],
    fam: &Family,
    opts: &MdfOptions,
) -> Result<Vec<Vec<f64>>, MdfError> {
    let n_models = fixed.len();
    let mut g = vec![vec![0.0; n_models]; n_models];
    for i in 0..n_models {
        for j in 0..n_models {
            g[i][j] = gain(
                &internal_form(&fixed[i], &fam.weights[j])?,
                &fam.grid,
                opts.hinf_rel_tol,
            )
            .0;
        }
        let min_off = (0..n_models)
            .filter(|&j| j != i)
            .map(|j| g[i][j])
            .fold(f64::INFINITY, f64::min);
        let bound = grid_peak(&fixed[i].freqresp(&fam.grid)) * grid_peak(&fam.weight_resp[i]);
        if !(min_off > opts.distinguish_tol * bound) {
            let j = (0..n_models)
                .filter(|&j| j != i)
                .min_by(|&a, &b| g[i][a].total_cmp(&g[i][b]))
                .unwrap_or(0);
            return Err(MdfError::Indistinguishable {
                i,
                j,
                gap: min_off,
                relative: min_off / bound.max(f64::MIN_POSITIVE),
            });
        }
    }
    Ok(g)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::synth::mdf::test_support::{flexible, opts};
    use crate::synth::mdf::{frequency_grid, SampledModel};

    #[test]
    fn approximate_alternative_without_gust_feedthrough() {
        let models: Vec<_> = [1.0, 0.95, 0.9]
            .iter()
            .map(|&f| flexible(f, 0.0, false))
            .collect();
        let approx = ApproxOptions {
            order: 4,
            ..ApproxOptions::default()
        };
        let syn = synthesize_mdfs_approximate(&models, &opts(), &approx).unwrap();
        let o = opts();
        let sampled: Vec<SampledModel> = models
            .iter()
            .enumerate()
            .map(|(j, m)| SampledModel::new(m, &o.signals, o.filter_dt_s, j).unwrap())
            .collect();
        for (i, d) in syn.designs.iter().enumerate() {
            assert_eq!(d.filter.n_states(), 4, "fixed order");
            assert!(matches!(d.reduction, Reduction::FixedOrder { order: 4 }));
            let Decoupling::Approximate { ratio } = d.decoupling else {
                panic!("approximate expected")
            };
            // The gap ratio is what the design maximises; it must exceed 1 (each filter sees the other
            // models more than the gust on its own model).
            assert!(ratio > 1.0, "filter {i}: ratio {ratio}");
            // The commands stay exactly decoupled at full order (observer residual): R_ii,u = 0.
            let v = sampled[i].weight(&syn.input_scale).unwrap();
            // Commands only: the first two columns of the weight.
            let vu = StateSpace::new(
                v.a().clone(),
                v.b().columns(0, 2).into_owned(),
                v.c().clone(),
                v.d().columns(0, 2).into_owned(),
                v.time(),
            )
            .unwrap();
            let (ru, _) = gain(
                &internal_form(&d.full, &vu).unwrap(),
                &frequency_grid(o.filter_dt_s, 200),
                1e-6,
            );
            assert!(ru < 1e-8 * d.r_ij_min, "filter {i}: command channel {ru}");
        }
    }
}
