//! The exact synthesis [`synthesize_mdfs`] (module documentation, steps 3-6): solvability checks,
//! vector filters, the common residual direction, scalar filters, the exactness check, the
//! normalisation of paper Eq. 23 and the reductions.

use super::direction::{dominant_direction, energy, normalised_scales};
use super::internal::{gain, internal_form, products};
use super::prepare::{prepare_family, Family};
use super::reduce::reduce_filter;
use super::sampled::{grid_peak, SampledModel};
use super::vector_filter::{describe_near_zeros, vector_filter, VectorFilter};
use super::{lti, Decoupling, MdfDesign, MdfError, MdfOptions, MdfSynthesis, C64, RESIDUAL_OUTPUT};
use crate::lti::linalg::spectral_radius;
use crate::lti::reduce::jacobi_svd;
use crate::lti::{Continuous, Discrete, Mat, StateSpace};
use nalgebra::DMatrix;

/// Normalised continuous feedthrough below which an output counts as having no gust feedthrough [-].
pub const FEEDTHROUGH_TOL: f64 = 1e-6;

/// Solvability of exact decoupling with the observer-based construction, tested on the continuous
/// model (the physics, free of sampling artefacts): the continuous gust feedthrough of the measured
/// outputs (scaled, compressed, per normalised gust) must have full column rank.
pub(super) fn check_feedthrough(
    md: &SampledModel,
    u0t_w: &Mat,
    gust_scale: f64,
    model: usize,
) -> Result<(), MdfError> {
    let dd = u0t_w * &md.dd_continuous * gust_scale;
    let (_, s, _) = jacobi_svd(&dd);
    let rank = s.iter().filter(|&&x| x > FEEDTHROUGH_TOL).count();
    let smax = s.first().copied().unwrap_or(0.0);
    if rank < md.dd.ncols() {
        return Err(MdfError::NoGustFeedthrough {
            model,
            reason: format!(
                "no measured output has direct feedthrough from the disturbance (continuous D_d of the measured \
                 outputs, normalised, has rank {rank} < {} at tolerance {FEEDTHROUGH_TOL:.0e}; largest singular value \
                 {smax:.3e}); the sampled feedthrough C Gamma2 alone is O(dt^2) and would make the filter ill-conditioned",
                md.dd.ncols()
            ),
        });
    }
    Ok(())
}

/// Why an exact design failed its exactness check.
fn inexact_reason(vf: &VectorFilter, ratio: f64, tol: f64) -> String {
    if vf.near_deflated.is_empty() {
        return format!(
            "decoupling is not exact: ||R_ii|| / min_j ||R_ij|| = {ratio:.2e} > exactness_tol = {tol:.1e} \
             (lower prep_hsv_rel_tol)"
        );
    }
    let (zeros, kind) = describe_near_zeros(&vf.near_deflated);
    format!(
        "{kind}: {} are nearly unobservable modes of (A~, C~); deflating them leaves \
         ||R_ii|| / min_j ||R_ij|| = {ratio:.2e} > exactness_tol = {tol:.1e}, and moving them would need an \
         observer gain of order 1 / (eigenvector test)",
        zeros.join(", ")
    )
}

/// Designs one exact MDF per model (module documentation): filters, reductions, gap matrix.
///
/// `models` are continuous plants with at least the signals of `opts.signals` (extra inputs and
/// outputs are ignored), all with the same signal names. Errors: options, signals, fewer than two
/// models, identical or indistinguishable models, impossible exact decoupling (with the reason and
/// the approximate alternative named), numerical failures.
pub fn synthesize_mdfs(
    models: &[StateSpace<Continuous>],
    opts: &MdfOptions,
) -> Result<MdfSynthesis, MdfError> {
    let fam = prepare_family(models, opts)?;
    let n_models = models.len();
    let m = opts.signals.commands.len();
    // 1. Vector filters.
    let mut vf = Vec::with_capacity(n_models);
    for (j, pm) in fam.prepared.iter().enumerate() {
        check_feedthrough(&fam.sampled[j], &fam.u0t_w, fam.us[m], j)?;
        vf.push(vector_filter(pm, &fam.u0t_w, m, opts, j)?);
    }
    // 2. Vector mismatch on the grid, distinguishability, residual direction.
    let h = residual_direction(&vf, &fam, opts)?;
    let hrow = Mat::from_row_slice(1, h.len(), &h);
    // 3. Scalar filters and their grid gaps.
    let (scalar, g) = scalar_filters(&vf, &hrow, &fam, opts)?;
    // 4. Normalisation (Eq. 23) and unit smallest gain.
    // Exactness verified, not assumed (deflated nearly unobservable modes are only harmless when
    // their contribution to the residual is at rounding level).
    for i in 0..n_models {
        let min_off = (0..n_models)
            .filter(|&j| j != i)
            .map(|j| g[i][j])
            .fold(f64::INFINITY, f64::min);
        let ratio = g[i][i] / min_off;
        if !(ratio <= opts.exactness_tol) {
            return Err(MdfError::UndetectableGustZero {
                model: i,
                reason: inexact_reason(&vf[i], ratio, opts.exactness_tol),
            });
        }
    }
    let c = normalised_scales(&g);
    // 5. Scaled full filters, exact norms, reductions.
    let mut designs = Vec::with_capacity(n_models);
    for i in 0..n_models {
        designs.push(exact_design(
            i, &scalar[i], c[i], &g[i], &vf[i], &fam, opts,
        )?);
    }
    Ok(fam.synthesis(designs, h, c))
}

/// Step 2: the vector mismatch of every filter on every other model on the grid, the
/// distinguishability test, and the common residual direction h (dominant direction of the summed
/// mismatch energy). Extracted from [`synthesize_mdfs`], same operations in the same order.
pub(super) fn residual_direction(
    vf: &[VectorFilter],
    fam: &Family,
    opts: &MdfOptions,
) -> Result<Vec<f64>, MdfError> {
    let n_models = vf.len();
    let qresp: Vec<Vec<DMatrix<C64>>> = vf.iter().map(|f| f.sys.freqresp(&fam.grid)).collect();
    let mut s_total = Mat::zeros(vf[0].sys.n_outputs(), vf[0].sys.n_outputs());
    for i in 0..n_models {
        let q_gain = grid_peak(&qresp[i]);
        for j in 0..n_models {
            if i == j {
                continue;
            }
            let e = products(&qresp[i], &fam.weight_resp[j]);
            let g = grid_peak(&e);
            let bound = q_gain * grid_peak(&fam.weight_resp[j]);
            if !(g > opts.distinguish_tol * bound) {
                return Err(MdfError::Indistinguishable {
                    i,
                    j,
                    gap: g,
                    relative: g / bound.max(f64::MIN_POSITIVE),
                });
            }
            s_total += energy(&e);
        }
    }
    let h = dominant_direction(&s_total);
    Ok(h)
}

/// Step 3: the scalar filters `h^T Psi^T e` and their gains `g[i][j] = ||R_ij||_inf` (exact norms),
/// with the grid distinguishability test. Extracted from [`synthesize_mdfs`], same operations in
/// the same order.
#[allow(clippy::type_complexity)]
fn scalar_filters(
    vf: &[VectorFilter],
    hrow: &Mat,
    fam: &Family,
    opts: &MdfOptions,
) -> Result<(Vec<StateSpace<Discrete>>, Vec<Vec<f64>>), MdfError> {
    let n_models = vf.len();
    let scalar: Vec<StateSpace<Discrete>> = vf
        .iter()
        .enumerate()
        .map(|(j, f)| scalar_filter(&f.sys, hrow, opts, j))
        .collect::<Result<_, _>>()?;
    let sresp: Vec<Vec<DMatrix<C64>>> = scalar.iter().map(|q| q.freqresp(&fam.grid)).collect();
    let mut g = vec![vec![0.0; n_models]; n_models];
    for i in 0..n_models {
        for j in 0..n_models {
            if i != j {
                let grid_gap = grid_peak(&products(&sresp[i], &fam.weight_resp[j]));
                let bound = grid_peak(&sresp[i]) * grid_peak(&fam.weight_resp[j]);
                if !(grid_gap > opts.distinguish_tol * bound) {
                    return Err(MdfError::Indistinguishable {
                        i,
                        j,
                        gap: grid_gap,
                        relative: grid_gap / bound.max(f64::MIN_POSITIVE),
                    });
                }
            }
            // Exact norms once; the normalisation below only rescales rows.
            g[i][j] = gain(
                &internal_form(&scalar[i], &fam.weights[j])?,
                &fam.grid,
                opts.hinf_rel_tol,
            )
            .0;
        }
    }
    Ok((scalar, g))
}

/// The scalar filter `h^T f` of a vector residual `f` (`hrow` = h as one row), inputs named the
/// measured outputs then the commands, output [`RESIDUAL_OUTPUT`].
pub(super) fn scalar_filter(
    f: &StateSpace<Discrete>,
    hrow: &Mat,
    opts: &MdfOptions,
    j: usize,
) -> Result<StateSpace<Discrete>, MdfError> {
    let mut inputs: Vec<String> = opts.signals.measured.clone();
    inputs.extend(opts.signals.commands.iter().cloned());
    StateSpace::with_names(
        f.a().clone(),
        f.b().clone(),
        hrow * f.c(),
        hrow * f.d(),
        f.time(),
        &inputs,
        &[RESIDUAL_OUTPUT.to_string()],
    )
    .map_err(lti(format!("model {j}: scalar filter")))
}

/// Step 5 for filter i: the full filter scaled by its normalisation factor `c`, its reduction and
/// its [`MdfDesign`] (`g` is row i of the unscaled gains). Extracted from [`synthesize_mdfs`], same
/// operations in the same order.
pub(super) fn exact_design(
    i: usize,
    scalar: &StateSpace<Discrete>,
    c: f64,
    g: &[f64],
    vf: &VectorFilter,
    fam: &Family,
    opts: &MdfOptions,
) -> Result<MdfDesign, MdfError> {
    let full = scalar
        .with_matrices(
            scalar.a().clone(),
            scalar.b().clone(),
            scalar.c() * c,
            scalar.d() * c,
        )
        .map_err(lti(format!("model {i}: scaled filter")))?;
    let row_full: Vec<f64> = g.iter().map(|v| v * c).collect();
    let (reduced, reduction, row_red) = reduce_filter(&full, i, fam, opts)?;
    let use_reduced = opts.prefer_reduced && reduced.is_some();
    let filter = if use_reduced {
        reduced.clone().expect("checked")
    } else {
        full.clone()
    };
    let r_row = if use_reduced {
        row_red.clone().expect("reduced row")
    } else {
        row_full.clone()
    };
    let r_ij_min = r_row
        .iter()
        .enumerate()
        .filter(|(j, _)| *j != i)
        .map(|(_, v)| *v)
        .fold(f64::INFINITY, f64::min);
    Ok(MdfDesign {
        max_pole_modulus: spectral_radius(filter.a()),
        filter,
        full,
        reduced,
        model_order: fam.sampled[i].n(),
        design_model_order: fam.design_orders[i],
        prep_error_bound: fam.prepared[i].error_bound,
        reduction,
        decoupling: Decoupling::Exact,
        r_ii_full: row_full[i],
        r_ii_reduced: row_red.as_ref().map(|r| r[i]),
        r_row,
        r_ij_min,
        unobservable_removed: vf.removed,
        gust_zeros_removed_rad_s: vf.exact_zeros.clone(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::lti::discretize::{foh_matrices, zoh_matrices};
    use crate::rng::SplitMix;
    use crate::synth::mdf::test_support::{flexible, opts};

    /// Steps the engine's raw recursion (ZOH commands, FOH gust on the physical state) of a model and
    /// a filter with the engine's ordering (filter output from [y_k; u_k], then update), returning
    /// the residual history.
    fn simulate(
        plant: &StateSpace<Continuous>,
        q: &StateSpace<Discrete>,
        dt: f64,
        steps: usize,
        seed: u64,
    ) -> Vec<f64> {
        let bu = plant.b().columns(0, 2).into_owned();
        let bw = plant.b().columns(2, 1).into_owned();
        let (phi, gu) = zoh_matrices(plant.a(), &bu, dt);
        let (_, g1, g2) = foh_matrices(plant.a(), &bw, dt);
        let mut rng = SplitMix(seed);
        // w[0] = 0: the filter starts at zero, so its state matches xi[0] = x[0] - Gamma2 w[0] = 0.
        let w: Vec<f64> = (0..=steps)
            .map(|k| {
                if k == 0 {
                    0.0
                } else {
                    (k as f64 * dt * 3.0).sin() + 0.3 * rng.uniform()
                }
            })
            .collect();
        let mut x = nalgebra::DVector::<f64>::zeros(plant.n_states());
        let mut z = nalgebra::DVector::<f64>::zeros(q.n_states());
        let mut out = Vec::with_capacity(steps);
        for k in 0..steps {
            let u = nalgebra::DVector::from_vec(vec![rng.uniform(), 0.5 * rng.uniform()]);
            let mut full_u = nalgebra::DVector::<f64>::zeros(3);
            full_u[0] = u[0];
            full_u[1] = u[1];
            full_u[2] = w[k];
            let y = plant.c() * &x + plant.d() * &full_u;
            let mut inp = nalgebra::DVector::<f64>::zeros(7);
            inp.rows_mut(0, 5).copy_from(&y);
            inp.rows_mut(5, 2).copy_from(&u);
            out.push((q.c() * &z + q.d() * &inp)[0]);
            z = q.a() * &z + q.b() * &inp;
            x = &phi * &x + &gu * &u + (&g1 - &g2) * w[k] + &g2 * w[k + 1];
        }
        out
    }

    #[test]
    fn exact_decoupling_on_a_synthetic_family() {
        let models: Vec<_> = [1.0, 0.95, 0.9]
            .iter()
            .map(|&f| flexible(f, 0.05, false))
            .collect();
        let o = opts();
        let syn = synthesize_mdfs(&models, &o).unwrap();
        // The duplicated acceleration is found and dropped: (acc_l - acc_r)/sqrt 2 in scaled units.
        assert_eq!(syn.dropped_output_combinations.len(), 1);
        let dc = &syn.dropped_output_combinations[0];
        assert!(
            (dc[2].abs() - std::f64::consts::FRAC_1_SQRT_2).abs() < 1e-9
                && (dc[2] + dc[3]).abs() < 1e-9,
            "{dc:?}"
        );
        assert!(dc[0].abs() + dc[1].abs() + dc[4].abs() < 1e-9, "{dc:?}");
        for (i, d) in syn.designs.iter().enumerate() {
            // Eq. 18 (i): R_ii = 0 for commands and gust; known answer 0, tolerance relative to the gap.
            assert!(
                d.r_ii_full < 1e-8 * d.r_ij_min,
                "filter {i}: R_ii = {} vs min R_ij = {}",
                d.r_ii_full,
                d.r_ij_min
            );
            // Eq. 18 (ii) and the unit-minimum normalisation: every off-diagonal gain >= 1.
            assert!(d.r_ij_min >= 1.0 - 1e-6, "filter {i}: {}", d.r_ij_min);
            assert!(d.max_pole_modulus <= (-o.decay_rate_per_s * o.filter_dt_s).exp() + 1e-9);
            assert_eq!(
                d.full.inputs(),
                &["pos", "vel", "acc_l", "acc_r", "vane", "u_a", "u_b"]
            );
            assert_eq!(d.full.outputs(), &[RESIDUAL_OUTPUT]);
        }
        // Distance grows with the model difference (f = 1 vs 0.9 is farther than 1 vs 0.95).
        assert!(syn.gap[0][2] > syn.gap[0][1] && syn.gap[2][0] > syn.gap[2][1]);
        // Eq. 23 after normalisation: symmetric within a few percent.
        for i in 0..3 {
            for j in 0..i {
                let asym = (syn.gap[i][j] - syn.gap[j][i]).abs() / syn.gap[i][j].max(syn.gap[j][i]);
                assert!(
                    asym < 0.05,
                    "gap[{i}][{j}] = {} vs gap[{j}][{i}] = {}",
                    syn.gap[i][j],
                    syn.gap[j][i]
                );
            }
        }
        // Time domain, engine recursion: own model gives rounding-level residual, others do not.
        let own = simulate(&models[1], &syn.designs[1].full, o.filter_dt_s, 3000, 7);
        let other = simulate(&models[0], &syn.designs[1].full, o.filter_dt_s, 3000, 7);
        let rms = |v: &[f64]| (v.iter().map(|x| x * x).sum::<f64>() / v.len() as f64).sqrt();
        assert!(
            rms(&own) < 1e-10 * rms(&other),
            "own {} other {}",
            rms(&own),
            rms(&other)
        );
    }

    #[test]
    fn identical_models_are_refused() {
        let m = flexible(1.0, 0.05, false);
        let e = synthesize_mdfs(&[m.clone(), flexible(0.9, 0.05, false), m], &opts()).unwrap_err();
        assert!(
            matches!(e, MdfError::Indistinguishable { i: 0, j: 2, .. }),
            "{e}"
        );
        assert!(e.to_string().contains("cannot be distinguished"));
        // Numerically identical (differing by rounding only) is caught by the gap test.
        let m2 = flexible(1.0 + 1e-15, 0.05, false);
        let e = synthesize_mdfs(&[flexible(1.0, 0.05, false), m2], &opts()).unwrap_err();
        assert!(matches!(e, MdfError::Indistinguishable { .. }), "{e}");
        assert!(matches!(
            synthesize_mdfs(&[flexible(1.0, 0.05, false)], &opts()),
            Err(MdfError::TooFewModels(1))
        ));
    }

    #[test]
    fn impossible_exact_decoupling_says_why() {
        let no_ft: Vec<_> = [1.0, 0.9]
            .iter()
            .map(|&f| flexible(f, 0.0, false))
            .collect();
        let e = synthesize_mdfs(&no_ft, &opts()).unwrap_err();
        assert!(
            matches!(e, MdfError::NoGustFeedthrough { model: 0, .. }),
            "{e}"
        );
        assert!(e.to_string().contains("synthesize_mdfs_approximate"));
        // Unstable invariant zero of the gust channel at s = +1 -> z = e^{dt} outside the circle.
        let zero: Vec<_> = [1.0, 0.9]
            .iter()
            .map(|&f| flexible(f, 0.05, true))
            .collect();
        let e = synthesize_mdfs(&zero, &opts()).unwrap_err();
        match &e {
            MdfError::UndetectableGustZero { reason, .. } => {
                assert!(reason.contains("unstable invariant zero"), "{reason}");
                // The zero of the prefilter (s - 1)/(s + 2): s = +1 (by construction); sampled, it is
                // z = e^{0.002} = 1.002002, no longer exactly unobservable (sampling does not
                // preserve the common factor), so the observer cannot remove it.
                assert!(
                    reason.contains("z = 1.002002") && reason.contains("s = 1.0000+0.0000i"),
                    "{reason}"
                );
            }
            other => panic!("expected UndetectableGustZero, got {other}"),
        }
    }
}
