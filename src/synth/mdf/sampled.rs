//! Sampled models (module documentation, "Why discrete time"): the plant sampled at the filter
//! rate in the engine's hold structure, the frequency grid, and the input-output normalisation of
//! step 1.

use super::{lti, MdfError, MdfSignals, C64};
use crate::lti::discretize::{foh_matrices, zoh_matrices};
use crate::lti::reduce::sigma_max;
use crate::lti::{Continuous, Discrete, Mat, StateSpace};
use nalgebra::DMatrix;

/// A model sampled at the filter rate in the engine's hold structure, in standard form with the
/// disturbance entering as its sample `w[k]` (module documentation), measured outputs only.
#[derive(Clone, Debug)]
pub struct SampledModel {
    /// Phi (n x n).
    pub a: Mat,
    /// Gamma_u (n x m), ZOH of the commands.
    pub bu: Mat,
    /// B_d = Gamma1 - Gamma2 + Phi Gamma2 (n x m_d).
    pub bd: Mat,
    /// C (p x n), measured outputs.
    pub c: Mat,
    /// D_u (p x m).
    pub du: Mat,
    /// D_d' = D_d + C Gamma2 (p x m_d).
    pub dd: Mat,
    /// Continuous feedthrough D_d of the measured outputs (p x m_d), for the solvability test.
    pub dd_continuous: Mat,
    /// Continuous A (n x n), for the invariant-zero test.
    pub a_continuous: Mat,
    /// Continuous B_d (n x m_d), for the invariant-zero test.
    pub bd_continuous: Mat,
    /// Sample time [s].
    pub dt: f64,
}

impl SampledModel {
    /// Samples `plant` at `dt` [s] with ZOH on the commands and FOH on the disturbance, with exactly
    /// the calls the engine makes (`engine::build::discretise_plant`), so the matrices are the
    /// engine's to the last bit.
    pub fn new(
        plant: &StateSpace<Continuous>,
        signals: &MdfSignals,
        dt: f64,
        model: usize,
    ) -> Result<Self, MdfError> {
        let sig_err = |reason: String| MdfError::Signals { model, reason };
        let mut ins: Vec<&str> = signals.commands.iter().map(String::as_str).collect();
        ins.push(&signals.disturbance);
        let p = plant
            .select_inputs(&ins)
            .map_err(|e| sig_err(format!("inputs: {e}")))?;
        let p = p
            .select_outputs(&signals.measured)
            .map_err(|e| sig_err(format!("measured outputs: {e}")))?;
        let m = signals.commands.len();
        let bu = p.b().columns(0, m).into_owned();
        let bw = p.b().columns(m, 1).into_owned();
        let (phi, gu) = zoh_matrices(p.a(), &bu, dt);
        let (_, g1, g2) = foh_matrices(p.a(), &bw, dt);
        let bd = (&g1 - &g2) + &phi * &g2;
        let dd_c = p.d().columns(m, 1).into_owned();
        let dd = &dd_c + p.c() * &g2;
        Ok(SampledModel {
            du: p.d().columns(0, m).into_owned(),
            c: p.c().clone(),
            a: phi,
            bu: gu,
            bd,
            dd,
            dd_continuous: dd_c,
            a_continuous: p.a().clone(),
            bd_continuous: bw,
            dt,
        })
    }

    /// States.
    pub fn n(&self) -> usize {
        self.a.nrows()
    }

    /// The model `[u; d] -> y` as a discrete system with inputs scaled by `input_scale`.
    pub(super) fn scaled_inputs(&self, input_scale: &[f64]) -> (Mat, Mat) {
        let mut b = Mat::zeros(self.n(), self.bu.ncols() + 1);
        let mut d = Mat::zeros(self.c.nrows(), self.bu.ncols() + 1);
        b.columns_mut(0, self.bu.ncols()).copy_from(&self.bu);
        b.columns_mut(self.bu.ncols(), 1).copy_from(&self.bd);
        d.columns_mut(0, self.bu.ncols()).copy_from(&self.du);
        d.columns_mut(self.bu.ncols(), 1).copy_from(&self.dd);
        for (l, s) in input_scale.iter().enumerate() {
            b.column_mut(l).scale_mut(*s);
            d.column_mut(l).scale_mut(*s);
        }
        (b, d)
    }

    /// `V = [G G_d; I 0]` with normalised inputs: inputs `[u~; d~]`, outputs `[y; u]` (physical).
    pub fn weight(&self, input_scale: &[f64]) -> Result<StateSpace<Discrete>, MdfError> {
        let (b, d) = self.scaled_inputs(input_scale);
        let (p, m) = (self.c.nrows(), self.bu.ncols());
        let mut c = Mat::zeros(p + m, self.n());
        c.rows_mut(0, p).copy_from(&self.c);
        let mut dv = Mat::zeros(p + m, m + 1);
        dv.rows_mut(0, p).copy_from(&d);
        for l in 0..m {
            dv[(p + l, l)] = input_scale[l];
        }
        StateSpace::new(self.a.clone(), b, c, dv, Discrete { dt: self.dt })
            .map_err(lti("model weight [G Gd; I 0]"))
    }
}

/// Logarithmic grid from 1e-3 rad/s to the Nyquist frequency pi / dt, `n` points [rad/s].
pub fn frequency_grid(dt: f64, n: usize) -> Vec<f64> {
    let (lo, hi) = (1e-3f64.ln(), (std::f64::consts::PI / dt).ln());
    (0..n)
        .map(|k| (lo + (hi - lo) * k as f64 / (n - 1) as f64).exp())
        .collect()
}

/// Peak gain on the grid of a sequence of frequency responses, ignoring non-finite points.
pub(super) fn grid_peak(resp: &[DMatrix<C64>]) -> f64 {
    resp.iter()
        .map(sigma_max)
        .filter(|v| v.is_finite())
        .fold(0.0, f64::max)
}

/// Input-output normalisation of a family (module documentation, step 1): `(output_scale,
/// input_scale)` such that the peak-gain matrix of `diag(1/output_scale) G diag(input_scale)` has
/// every row and column maximum near one (Ruiz equilibration, 30 sweeps, of the elementwise peak
/// gains on the frequency grid over all models).
pub fn io_scaling(models: &[SampledModel], grid: &[f64]) -> Result<(Vec<f64>, Vec<f64>), MdfError> {
    let first = models.first().ok_or(MdfError::TooFewModels(0))?;
    let (p, mi) = (first.c.nrows(), first.bu.ncols() + 1);
    let mut peak = Mat::zeros(p, mi);
    for (j, md) in models.iter().enumerate() {
        let (b, d) = md.scaled_inputs(&vec![1.0; mi]);
        let sys = StateSpace::new(md.a.clone(), b, md.c.clone(), d, Discrete { dt: md.dt })
            .map_err(lti(format!("model {j}: sampled model")))?;
        for g in sys.freqresp(grid) {
            for k in 0..p {
                for l in 0..mi {
                    let v = g[(k, l)].norm();
                    if v.is_finite() && v > peak[(k, l)] {
                        peak[(k, l)] = v;
                    }
                }
            }
        }
    }
    let mut ys = vec![1.0; p];
    let mut us = vec![1.0; mi];
    for _ in 0..30 {
        for k in 0..p {
            let mx = (0..mi)
                .map(|l| peak[(k, l)] * us[l] / ys[k])
                .fold(0.0, f64::max);
            if mx > 0.0 {
                ys[k] *= mx.sqrt();
            }
        }
        for l in 0..mi {
            let mx = (0..p)
                .map(|k| peak[(k, l)] * us[l] / ys[k])
                .fold(0.0, f64::max);
            if mx > 0.0 {
                us[l] /= mx.sqrt();
            }
        }
    }
    Ok((ys, us))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::synth::mdf::test_support::{flexible, signals};

    #[test]
    fn sampled_model_is_the_causal_foh_form() {
        // The standard form (B_d, D_d') equals lti's causal c2d_mixed(ZOH, ZOH, FOH) (independent
        // construction of the same recursion, lti::discretize module documentation).
        let p = flexible(1.0, 0.05, false);
        let s = SampledModel::new(&p, &signals(), 0.002, 0).unwrap();
        use crate::lti::discretize::Hold;
        let c2d = p
            .c2d_mixed(0.002, &[Hold::Zoh, Hold::Zoh, Hold::Foh])
            .unwrap();
        assert!((c2d.b().columns(2, 1) - &s.bd).norm() < 1e-14 * s.bd.norm());
        assert!((c2d.d().columns(2, 1) - &s.dd).norm() < 1e-14 * s.dd.norm());
        assert!((c2d.a() - &s.a).norm() < 1e-14 * s.a.norm());
    }
}
