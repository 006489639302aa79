//! Input-weighted balanced truncation of discrete systems (D. Enns, "Model reduction with balanced
//! realizations: an error bound and a frequency weighted generalization", IEEE CDC 1984), with the
//! Gramians by Smith doubling (`stein`, no Schur form). Written for the MDF reduction (`synth::mdf`, step 6
//! of its module documentation), whose error contexts the failures carry.

use super::linalg::{jacobi_svd, psd_factor};
use super::stein::{stein_smith, MAX_DOUBLINGS};
use super::{Discrete, LtiError, Mat, StateSpace};

/// A failed step of [`weighted_balancing`] or [`truncate`]: what was being done and the error.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{context}: {source}")]
pub struct WeightedError {
    /// The step: `controllability Gramian of the filter`, `observability Gramian of the filter`,
    /// `reduced filter` or `reduced filter states`.
    pub context: &'static str,
    /// The underlying error.
    pub source: LtiError,
}

/// The Smith doubling of `context` did not converge ([`MAX_DOUBLINGS`] doublings).
fn not_converged(context: &'static str) -> WeightedError {
    WeightedError {
        context,
        source: LtiError::NotConverged {
            what: "Smith doubling",
            iterations: MAX_DOUBLINGS,
        },
    }
}

/// Projections of an input-weighted balanced truncation (Enns 1984) of `q` with input weight `v`:
/// `(Tl, Tr, sigma)` with the weighted Hankel singular values `sigma`, descending. Falls back to
/// the unweighted Gramian when the weight is unstable.
///
/// `cascade` is the series connection `Q V` (weight first, so its first
/// `cascade.n_states() - q.n_states()` states are those of `v`, the rest those of `q`).
pub fn weighted_balancing(
    q: &StateSpace<Discrete>,
    cascade: &StateSpace<Discrete>,
) -> Result<(Mat, Mat, Vec<f64>), WeightedError> {
    let nq = q.n_states();
    let nv = cascade.n_states() - nq;
    let pc = match stein_smith(cascade.a(), &(cascade.b() * cascade.b().transpose())) {
        Some(p) => p.view((nv, nv), (nq, nq)).into_owned(),
        None => stein_smith(q.a(), &(q.b() * q.b().transpose()))
            .ok_or(not_converged("controllability Gramian of the filter"))?,
    };
    let wo = stein_smith(&q.a().transpose(), &(q.c().transpose() * q.c()))
        .ok_or(not_converged("observability Gramian of the filter"))?;
    let lc = psd_factor(&pc);
    let lo = psd_factor(&wo);
    let (u, s, vv) = jacobi_svd(&(lo.transpose() * &lc));
    let tl = u.transpose() * lo.transpose();
    let tr = &lc * vv;
    Ok((tl, tr, s))
}

/// The truncation of `q` to `r` states from the projections of [`weighted_balancing`].
pub fn truncate(
    q: &StateSpace<Discrete>,
    tl: &Mat,
    tr: &Mat,
    s: &[f64],
    r: usize,
) -> Result<StateSpace<Discrete>, WeightedError> {
    let sc: Vec<f64> = s[..r]
        .iter()
        .map(|x| 1.0 / x.max(f64::MIN_POSITIVE).sqrt())
        .collect();
    let dl = Mat::from_fn(r, r, |a, b| if a == b { sc[a] } else { 0.0 });
    let tl = &dl * tl.rows(0, r);
    let tr = tr.columns(0, r) * &dl;
    q.with_matrices(&tl * q.a() * &tr, &tl * q.b(), q.c() * &tr, q.d().clone())
        .map_err(|source| WeightedError {
            context: "reduced filter",
            source,
        })?
        .with_state_names(&(1..=r).map(|i| format!("q{i}")).collect::<Vec<_>>())
        .map_err(|source| WeightedError {
            context: "reduced filter states",
            source,
        })
}
