//! Preparation (module documentation, steps 1-2): each sampled model scaled and balanced-truncated,
//! and the shared preparation of a family (sampled models, scalings, prepared models, output
//! compression, model weights) that both the exact and the approximate synthesis start from.

use super::sampled::{frequency_grid, io_scaling, SampledModel};
use super::{lti, MdfDesign, MdfError, MdfOptions, MdfSynthesis, C64};
use crate::lti::reduce::{balred, hankel_singular_values, jacobi_svd};
use crate::lti::{Continuous, Discrete, Mat, StateSpace};
use nalgebra::DMatrix;

/// A prepared design model: scaled, compressed outputs; balanced-truncated.
pub(super) struct Prepared {
    pub(super) a: Mat,
    pub(super) bu: Mat,
    pub(super) bd: Mat,
    /// Compressed scaled outputs `U0^T W C` (r x n).
    pub(super) c: Mat,
    pub(super) du: Mat,
    pub(super) dd: Mat,
    pub(super) error_bound: f64,
}

/// Scaled model (outputs / ys, inputs as given — commands and disturbance keep physical units so
/// the filter is exact in them) balanced-truncated at `tol`.
fn prepare(
    md: &SampledModel,
    ys: &[f64],
    us: &[f64],
    tol: f64,
    j: usize,
) -> Result<(StateSpace<Discrete>, f64), MdfError> {
    let p = md.c.nrows();
    let w = Mat::from_fn(p, p, |a, b| if a == b { 1.0 / ys[a] } else { 0.0 });
    let (b, d) = md.scaled_inputs(us);
    let sys = StateSpace::new(md.a.clone(), b, &w * &md.c, &w * d, Discrete { dt: md.dt })
        .map_err(lti(format!("model {j}: scaled model")))?;
    let hsv =
        hankel_singular_values(&sys).map_err(lti(format!("model {j}: Hankel singular values")))?;
    let s1 = hsv
        .iter()
        .copied()
        .filter(|s| s.is_finite())
        .fold(0.0, f64::max);
    let keep = hsv
        .iter()
        .filter(|&&s| !s.is_finite() || s > tol * s1)
        .count();
    if keep >= sys.n_states() {
        return Ok((sys, 0.0));
    }
    let red = balred(&sys, keep).map_err(lti(format!("model {j}: balanced truncation")))?;
    Ok((red.system, red.error_bound))
}

fn check_models(models: &[StateSpace<Continuous>]) -> Result<(), MdfError> {
    if models.len() < 2 {
        return Err(MdfError::TooFewModels(models.len()));
    }
    for j in 1..models.len() {
        for i in 0..j {
            if models[i] == models[j] {
                return Err(MdfError::Indistinguishable {
                    i,
                    j,
                    gap: 0.0,
                    relative: 0.0,
                });
            }
        }
    }
    Ok(())
}

/// Shared preparation of a family: sampled models, scalings, prepared models, output compression.
pub(super) struct Family {
    pub(super) sampled: Vec<SampledModel>,
    pub(super) ys: Vec<f64>,
    pub(super) us: Vec<f64>,
    pub(super) prepared: Vec<Prepared>,
    pub(super) design_orders: Vec<usize>,
    pub(super) u0t_w: Mat,
    pub(super) dropped: Vec<Vec<f64>>,
    pub(super) grid: Vec<f64>,
    pub(super) weights: Vec<StateSpace<Discrete>>,
    pub(super) weight_resp: Vec<Vec<DMatrix<C64>>>,
}

impl Family {
    /// The synthesis of this family from its filters, their gap rows giving the gap matrix.
    pub(super) fn synthesis(
        &self,
        designs: Vec<MdfDesign>,
        residual_direction: Vec<f64>,
        normalisation: Vec<f64>,
    ) -> MdfSynthesis {
        let gap = designs.iter().map(|d| d.r_row.clone()).collect();
        MdfSynthesis {
            designs,
            gap,
            output_scale: self.ys.clone(),
            input_scale: self.us.clone(),
            dropped_output_combinations: self.dropped.clone(),
            residual_direction,
            normalisation,
        }
    }
}

pub(super) fn prepare_family(
    models: &[StateSpace<Continuous>],
    opts: &MdfOptions,
) -> Result<Family, MdfError> {
    opts.validate()?;
    check_models(models)?;
    let dt = opts.filter_dt_s;
    let sampled = models
        .iter()
        .enumerate()
        .map(|(j, m)| SampledModel::new(m, &opts.signals, dt, j))
        .collect::<Result<Vec<_>, _>>()?;
    let grid = frequency_grid(dt, opts.grid_points);
    let (ys, us) = io_scaling(&sampled, &grid)?;
    let p = opts.signals.measured.len();
    let m = opts.signals.commands.len();
    let mut scaled = Vec::new();
    let mut bounds = Vec::new();
    for (j, md) in sampled.iter().enumerate() {
        let (s, b) = prepare(md, &ys, &us, opts.prep_hsv_rel_tol, j)?;
        scaled.push(s);
        bounds.push(b);
    }
    // Output compression: left singular vectors of the stacked [C_j D_j] (scaled).
    let total: usize = scaled.iter().map(|s| s.n_states() + s.n_inputs()).sum();
    let mut stack = Mat::zeros(p, total);
    let mut off = 0;
    for s in &scaled {
        stack.columns_mut(off, s.n_states()).copy_from(s.c());
        off += s.n_states();
        stack.columns_mut(off, s.n_inputs()).copy_from(s.d());
        off += s.n_inputs();
    }
    let (u, sv, _) = jacobi_svd(&stack);
    let smax = sv.first().copied().unwrap_or(0.0);
    let keep: Vec<usize> = (0..sv.len())
        .filter(|&k| sv[k] > opts.rank_tol * smax)
        .collect();
    // Full orthonormal basis of R^p: complete U's kept columns for the dropped combinations.
    let u_keep = Mat::from_fn(p, keep.len(), |a, b| u[(a, keep[b])]);
    let mut dropped = Vec::new();
    {
        let mut basis: Vec<nalgebra::DVector<f64>> = (0..keep.len())
            .map(|k| u_keep.column(k).into_owned())
            .collect();
        for e in 0..p {
            let mut x = nalgebra::DVector::<f64>::zeros(p);
            x[e] = 1.0;
            for _ in 0..2 {
                for q in &basis {
                    let c = q.dot(&x);
                    x -= q * c;
                }
            }
            if x.norm() > 1e-8 {
                x /= x.norm();
                basis.push(x.clone());
                let imax = (0..p)
                    .max_by(|&a, &b| x[a].abs().total_cmp(&x[b].abs()))
                    .unwrap_or(0);
                if x[imax] < 0.0 {
                    x = -x;
                }
                dropped.push(x.iter().copied().collect());
            }
            if basis.len() == p {
                break;
            }
        }
    }
    let w = Mat::from_fn(p, p, |a, b| if a == b { 1.0 / ys[a] } else { 0.0 });
    let u0t = u_keep.transpose();
    let u0t_w = &u0t * &w;
    let mut prepared = Vec::new();
    let mut design_orders = Vec::new();
    for (s, b) in scaled.iter().zip(&bounds) {
        let n = s.n_states();
        design_orders.push(n);
        // Scaled inputs: the prepared model has normalised inputs; undo the input scaling so the filter
        // acts on physical commands and the gust elimination is in physical gust units (exactness is
        // scale-free).
        let mut bu = s.b().columns(0, m).into_owned();
        let mut bd = s.b().columns(m, 1).into_owned();
        let mut du = s.d().columns(0, m).into_owned();
        let mut dd = s.d().columns(m, 1).into_owned();
        for l in 0..m {
            bu.column_mut(l).scale_mut(1.0 / us[l]);
            du.column_mut(l).scale_mut(1.0 / us[l]);
        }
        bd.scale_mut(1.0 / us[m]);
        dd.scale_mut(1.0 / us[m]);
        prepared.push(Prepared {
            a: s.a().clone(),
            bu,
            bd,
            c: &u0t * s.c(),
            du: &u0t * du,
            dd: &u0t * dd,
            error_bound: *b,
        });
    }
    let weights = sampled
        .iter()
        .map(|md| md.weight(&us))
        .collect::<Result<Vec<_>, _>>()?;
    let weight_resp = weights.iter().map(|v| v.freqresp(&grid)).collect();
    Ok(Family {
        sampled,
        ys,
        us,
        prepared,
        design_orders,
        u0t_w,
        dropped,
        grid,
        weights,
        weight_resp,
    })
}
