//! Internal form `R_ij = Q_i V_j` (paper Eq. 17) and its norms: exact `||R||_inf` for stable
//! internal forms, frequency-grid peaks otherwise (module documentation, "Norms").

use super::sampled::grid_peak;
use super::{lti, MdfError, C64};
use crate::lti::norms::hinf_norm;
use crate::lti::{Discrete, StateSpace};
use nalgebra::DMatrix;

/// Internal form `R = Q V` (Eq. 17) of a filter `q` (inputs `[y; u]`) on a model weight `v`
/// (inputs normalised `[u; d]`, outputs `[y; u]`).
pub fn internal_form(
    q: &StateSpace<Discrete>,
    v: &StateSpace<Discrete>,
) -> Result<StateSpace<Discrete>, MdfError> {
    let vv = v.clone().named(
        &(0..v.n_inputs())
            .map(|i| format!("w{i}"))
            .collect::<Vec<_>>(),
        q.inputs(),
    );
    let vv = vv.map_err(lti("internal form: model names"))?;
    vv.series(q).map_err(lti("internal form R = Q [G Gd; I 0]"))
}

/// `||R||_inf`: exact (Bruinsma-Steinbuch via the bilinear map) when R is stable, otherwise the
/// grid peak (L-infinity on the unit circle). Returns (value, exact?).
pub fn gain(r: &StateSpace<Discrete>, grid: &[f64], rel_tol: f64) -> (f64, bool) {
    let stable = crate::lti::freq::eigenvalues(r.a())
        .map(|e| e.iter().all(|l| l.norm() < 1.0))
        .unwrap_or(false);
    if stable {
        if let Ok(h) = hinf_norm(r, rel_tol) {
            return (h.value, true);
        }
    }
    (grid_peak(&r.freqresp(grid)), false)
}

/// Frequency responses of `[y; u]`-input filters times model weights on the grid: `resp_q[k] V[k]`.
pub(super) fn products(q: &[DMatrix<C64>], v: &[DMatrix<C64>]) -> Vec<DMatrix<C64>> {
    q.iter().zip(v).map(|(a, b)| a * b).collect()
}
