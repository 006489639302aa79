//! Reduction (module documentation, step 6): each scalar filter reduced by input-weighted balanced
//! truncation ([`crate::lti::weighted`]) with its own model as the weight.

use super::internal::{gain, internal_form, products};
use super::prepare::Family;
use super::sampled::grid_peak;
use super::{weighted_err, MdfError, MdfOptions, Reduction};
use crate::lti::linalg::spectral_radius;
use crate::lti::weighted::{self, truncate};
use crate::lti::{Discrete, Mat, StateSpace};

/// Projections of an input-weighted balanced truncation (Enns 1984) of `q` with input weight `v`:
/// [`weighted::weighted_balancing`] on the internal form `R = Q V` (errors as [`MdfError`]).
pub(super) fn weighted_balancing(
    q: &StateSpace<Discrete>,
    v: &StateSpace<Discrete>,
) -> Result<(Mat, Mat, Vec<f64>), MdfError> {
    let cascade = internal_form(q, v)?;
    weighted::weighted_balancing(q, &cascade).map_err(weighted_err)
}

/// Reduction of filter i (module documentation, step 6): `(reduced, status, exact row of the reduced)`.
#[allow(clippy::type_complexity)]
pub(super) fn reduce_filter(
    full: &StateSpace<Discrete>,
    i: usize,
    fam: &Family,
    opts: &MdfOptions,
) -> Result<(Option<StateSpace<Discrete>>, Reduction, Option<Vec<f64>>), MdfError> {
    let n = full.n_states();
    let (tl, tr, s) = weighted_balancing(full, &fam.weights[i])?;
    let nmax = s
        .iter()
        .filter(|&&x| x > 0.0)
        .count()
        .min(n.saturating_sub(1));
    let mut best = (0usize, f64::INFINITY);
    let mut order_needed = None;
    for r in 1..=nmax {
        let q = truncate(full, &tl, &tr, &s, r).map_err(weighted_err)?;
        if spectral_radius(q.a()) >= 1.0 {
            continue;
        }
        let qr = q.freqresp(&fam.grid);
        let row: Vec<f64> = fam
            .weight_resp
            .iter()
            .map(|v| grid_peak(&products(&qr, v)))
            .collect();
        let min_off = row
            .iter()
            .enumerate()
            .filter(|(j, _)| *j != i)
            .map(|(_, v)| *v)
            .fold(f64::INFINITY, f64::min);
        let ratio = row[i] / min_off;
        if r > opts.max_reduced_order {
            if ratio <= opts.reduce_bound {
                order_needed = Some(r);
                break;
            }
            continue;
        }
        if ratio < best.1 {
            best = (r, ratio);
        }
        if ratio <= opts.reduce_bound {
            // Confirm with exact norms.
            let mut exact = vec![0.0; fam.weights.len()];
            for (j, v) in fam.weights.iter().enumerate() {
                exact[j] = gain(&internal_form(&q, v)?, &fam.grid, opts.hinf_rel_tol).0;
            }
            let min_ex = exact
                .iter()
                .enumerate()
                .filter(|(j, _)| *j != i)
                .map(|(_, v)| *v)
                .fold(f64::INFINITY, f64::min);
            if exact[i] <= opts.reduce_bound * min_ex {
                return Ok((Some(q), Reduction::Met { order: r }, Some(exact)));
            }
        }
    }
    Ok((
        None,
        Reduction::NotMet {
            best_order: best.0,
            best_ratio: best.1,
            order_needed,
        },
        None,
    ))
}
