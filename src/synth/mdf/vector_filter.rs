//! Observer-based nullspace filter (module documentation, step 3): per model the gust is eliminated
//! through `D_d'`, exactly unobservable modes of `(A~, C~)` are deflated, and a dual-LQR observer
//! gives the vector residual `Psi^T e`.

use super::prepare::Prepared;
use super::{lti, MdfError, MdfOptions, C64};
use crate::lti::reduce::jacobi_svd;
use crate::lti::riccati::dlqr;
use crate::lti::{Discrete, Mat, StateSpace};
use nalgebra::DMatrix;

/// Vector-residual filter of one model: inputs `[y (physical, measured); u (physical)]`, outputs the
/// residual `Psi^T e` in the compressed scaled output space (r_c outputs).
pub(super) struct VectorFilter {
    pub(super) sys: StateSpace<Discrete>,
    /// States of (A~, C~) removed as unobservable.
    pub(super) removed: usize,
    /// Continuous equivalents `ln(z) / T` of the exactly unobservable modes with `|z| >= rho` [rad/s].
    pub(super) exact_zeros: Vec<C64>,
    /// Nearly unobservable modes deflated too: `(z, s = ln(z) / T, eigenvector test)`.
    pub(super) near_deflated: Vec<(C64, C64, f64)>,
}

/// Eigenvector test below which a mode of (A~, C~) is exactly unobservable (removed) [-].
pub const EXACT_UNOBSERVABLE_TOL: f64 = 1e-9;
/// Eigenvector test below which a mode that must be moved is deflated like an unobservable one, and
/// the exactness of the result is then verified on `||R_ii||` [-]: such modes come from states of the
/// model that are themselves nearly uncontrollable or unobservable (Hankel singular values at
/// rounding level), whose contribution to the residual is negligible — or from genuine invariant zeros
/// that sampling has blurred, which the check then exposes.
pub const DEFLATE_NEAR_TOL: f64 = 1e-6;
/// Eigenvector test below which a mode that must be moved counts as nearly unobservable: the
/// observer would need a gain of order 1 / test, so exact decoupling is refused [-].
pub const NEAR_UNOBSERVABLE_TOL: f64 = 1e-4;

/// Observability of the mode `l` of `a` through `c`: `||C v|| / (||C||_F ||v||)` with `v` the
/// eigenvector from three steps of inverse iteration (shift `l (1 + 1e-10)`). Zero for an exactly
/// unobservable mode. (The eigenvector form, not the PBH singular value, because `A~` is far from
/// normal: the PBH value is tiny for well-observable modes of stiff models.)
fn eigenvector_observability(a: &Mat, c: &Mat, l: C64) -> (f64, DMatrix<C64>) {
    let n = a.nrows();
    let shift = l * C64::new(1.0 + 1e-10, 1e-12);
    let m = DMatrix::<C64>::from_fn(n, n, |i, k| {
        let d = if i == k { shift } else { C64::new(0.0, 0.0) };
        C64::new(a[(i, k)], 0.0) - d
    });
    let lu = m.lu();
    let mut v = DMatrix::<C64>::from_fn(n, 1, |i, _| C64::new(1.0 + (i % 7) as f64 * 0.1, 0.0));
    for _ in 0..3 {
        let Some(x) = lu.solve(&v) else {
            return (0.0, v);
        };
        let nx = x.norm();
        if !(nx.is_finite() && nx > 0.0) {
            return (0.0, v);
        }
        v = x / C64::new(nx, 0.0);
    }
    let cc = c.map(|x| C64::new(x, 0.0));
    ((cc * &v).norm() / c.norm().max(f64::MIN_POSITIVE), v)
}

/// Orthonormal `(Q_u, Q_o)`: `Q_u` spans the given real vectors (Gram-Schmidt, twice), `Q_o` its
/// orthogonal complement (completed from the unit vectors).
fn split_basis(vectors: &[nalgebra::DVector<f64>], n: usize) -> (Mat, Mat) {
    let mut basis: Vec<nalgebra::DVector<f64>> = Vec::new();
    let orth = |x: &mut nalgebra::DVector<f64>, basis: &[nalgebra::DVector<f64>]| {
        for _ in 0..2 {
            for q in basis {
                let c = q.dot(x);
                *x -= q * c;
            }
        }
    };
    for v in vectors {
        let mut x = v.clone();
        orth(&mut x, &basis);
        if x.norm() > 1e-8 * v.norm() {
            let nx = x.norm();
            basis.push(x / nx);
        }
    }
    let k = basis.len();
    for e in 0..n {
        if basis.len() == n {
            break;
        }
        let mut x = nalgebra::DVector::<f64>::zeros(n);
        x[e] = 1.0;
        orth(&mut x, &basis);
        if x.norm() > 1e-8 {
            let nx = x.norm();
            basis.push(x / nx);
        }
    }
    let qu = Mat::from_fn(n, k, |i, j| basis[j][i]);
    let qo = Mat::from_fn(n, n - k, |i, j| basis[k + j][i]);
    (qu, qo)
}

fn pinv_and_left_null(dd: &Mat, rank_tol: f64) -> (Mat, Mat, Vec<f64>) {
    // dd: r x md. SVD via Jacobi: dd = U S V^T with U r x k.
    let (r, md) = dd.shape();
    let (u, s, v) = jacobi_svd(dd);
    let smax = s.first().copied().unwrap_or(0.0);
    let rank = s
        .iter()
        .filter(|&&x| x > rank_tol * smax.max(f64::MIN_POSITIVE))
        .count();
    let mut pinv = Mat::zeros(md, r);
    for k in 0..rank {
        pinv += v.column(k) * u.column(k).transpose() / s[k];
    }
    // Left nullspace: orthonormal complement of the first `rank` columns of U (Gram-Schmidt on the
    // identity, deterministic).
    let mut basis: Vec<nalgebra::DVector<f64>> =
        (0..rank).map(|k| u.column(k).into_owned()).collect();
    let mut null = Vec::new();
    for e in 0..r {
        let mut x = nalgebra::DVector::<f64>::zeros(r);
        x[e] = 1.0;
        for _ in 0..2 {
            for q in basis.iter() {
                let c = q.dot(&x);
                x -= q * c;
            }
        }
        let nx = x.norm();
        if nx > 1e-8 {
            x /= nx;
            basis.push(x.clone());
            null.push(x);
        }
        if null.len() == r - rank {
            break;
        }
    }
    let psi = Mat::from_fn(null.len(), r, |a, b| null[a][b]);
    (pinv, psi, s)
}

pub(super) fn vector_filter(
    pm: &Prepared,
    u0t_w: &Mat,
    n_commands: usize,
    opts: &MdfOptions,
    j: usize,
) -> Result<VectorFilter, MdfError> {
    let dt = opts.filter_dt_s;
    let (pinv, psi, s) = pinv_and_left_null(&pm.dd, opts.rank_tol);
    let md = pm.dd.ncols();
    let rank = s
        .iter()
        .filter(|&&x| x > opts.rank_tol * s[0].max(f64::MIN_POSITIVE))
        .count();
    if rank < md {
        return Err(MdfError::NoGustFeedthrough {
            model: j,
            reason: format!(
                "the sampled gust feedthrough D_d' has rank {rank} < {md} (singular values {s:?})"
            ),
        });
    }
    if psi.nrows() == 0 {
        return Err(MdfError::NoGustFeedthrough {
            model: j,
            reason: "no output combination is left after eliminating the gust (need more independent outputs than disturbances)"
                .into(),
        });
    }
    let at_full = &pm.a - &pm.bd * &pinv * &pm.c;
    let btu_full = &pm.bu - &pm.bd * &pinv * &pm.du;
    let bty_full = &pm.bd * &pinv;
    let ct_full = &psi * &pm.c;
    let dtu = &psi * &pm.du;
    let rho = (-opts.decay_rate_per_s * dt).exp();
    let (exact_zeros, exact_vectors, near_deflated) =
        deflated_modes(&at_full, &ct_full, rho, dt, j)?;
    // Remove the exactly unobservable modes: with Q_u spanning their (real) eigenvectors and Q_o its
    // orthogonal complement, span(Q_u) is A~-invariant and in ker C~, so z_o = Q_o^T x evolves on its
    // own, `z_o+ = Q_o^T A~ Q_o z_o + Q_o^T (B~ inputs)`, and carries everything the residual sees.
    // (An orthogonal observability staircase cannot do this reliably in discrete time at small T: the
    // observability matrix of A~ ~ I + T A rank-decays like T^k.)
    let n_full = at_full.nrows();
    let (qu, qo) = split_basis(&exact_vectors, n_full);
    if qu.ncols() > 0 {
        let leak = (qo.transpose() * &at_full * &qu).norm();
        let seen = (&ct_full * &qu).norm();
        if leak > 1e-8 * at_full.norm()
            || seen > 2.0 * DEFLATE_NEAR_TOL * ct_full.norm().max(f64::MIN_POSITIVE)
        {
            return Err(MdfError::UndetectableGustZero {
                model: j,
                reason: format!(
                    "the unobservable mode(s) {exact_zeros:?} (rad/s) could not be deflated cleanly \
                     (invariance defect {leak:.1e}, output defect {seen:.1e})"
                ),
            });
        }
    }
    let t_o = qo.transpose();
    let at = &t_o * &at_full * &qo;
    let ct = &ct_full * &qo;
    let btu = &t_o * &btu_full;
    let bty = &t_o * &bty_full;
    let removed = n_full - at.nrows();
    let n = at.nrows();
    let q = Mat::identity(n, n) * opts.observer_state_weight;
    let r = Mat::identity(ct.nrows(), ct.nrows());
    let (k, _) = match dlqr(&(at.transpose() / rho), &ct.transpose(), &q, &r) {
        Ok(v) => v,
        Err(e) => {
            return Err(MdfError::Lti {
                context: format!(
                    "model {j}: observer Riccati equation (the sampled pair (A~, C~) is not detectable within radius {rho:.6})"
                ),
                source: e,
            })
        }
    };
    let l = k.transpose() * rho;
    let af = &at - &l * &ct;
    // Inputs: y physical -> y~ = U0^T W y; u physical.
    let p = u0t_w.ncols();
    let by = (&bty + &l * &psi) * u0t_w;
    let bu = &btu - &l * &dtu;
    let mut b = Mat::zeros(n, p + n_commands);
    b.columns_mut(0, p).copy_from(&by);
    b.columns_mut(p, n_commands).copy_from(&bu);
    let ce = -(psi.transpose() * &ct);
    let dey = psi.transpose() * &psi * u0t_w;
    let deu = -(psi.transpose() * &dtu);
    let mut d = Mat::zeros(ce.nrows(), p + n_commands);
    d.columns_mut(0, p).copy_from(&dey);
    d.columns_mut(p, n_commands).copy_from(&deu);
    let sys = StateSpace::new(af, b, ce, d, Discrete { dt })
        .map_err(lti(format!("model {j}: filter matrices")))?;
    Ok(VectorFilter {
        sys,
        removed,
        exact_zeros,
        near_deflated,
    })
}

/// The modes of `A~` with `|z| >= rho` that are deflated (step 3): `(exact_zeros, exact_vectors,
/// near_deflated)`, the continuous equivalents of the exactly unobservable ones, the real and
/// imaginary parts of the eigenvectors of all deflated ones, and the nearly unobservable ones
/// deflated too; `UndetectableGustZero` when a mode is nearly unobservable but above
/// [`DEFLATE_NEAR_TOL`]. (Extracted from [`vector_filter`], same operations in the same order.)
#[allow(clippy::type_complexity)]
fn deflated_modes(
    at_full: &Mat,
    ct_full: &Mat,
    rho: f64,
    dt: f64,
    j: usize,
) -> Result<(Vec<C64>, Vec<nalgebra::DVector<f64>>, Vec<(C64, C64, f64)>), MdfError> {
    // Modes the observer must move (|z| >= rho): exactly unobservable ones (invariant zeros of the
    // gust channel that survive sampling, e.g. z = 1 when the aircraft rides a constant gust) do not
    // enter the residual and are removed below; nearly unobservable ones would need a gain of order
    // 1 / (eigenvector test) and make exact decoupling numerically impossible.
    let mut exact_zeros = Vec::new();
    let mut exact_vectors = Vec::new();
    let mut near = Vec::new();
    let mut near_deflated = Vec::new();
    let eig = crate::lti::freq::eigenvalues(at_full)
        .map_err(lti(format!("model {j}: eigenvalues of A~")))?;
    for l in eig {
        if l.norm() < rho || l.im < 0.0 {
            continue;
        }
        let (e, v) = eigenvector_observability(at_full, ct_full, l);
        let s_equiv = C64::new(l.norm().ln() / dt, l.im.atan2(l.re) / dt);
        if e < DEFLATE_NEAR_TOL {
            if e < EXACT_UNOBSERVABLE_TOL {
                exact_zeros.push(s_equiv);
            } else {
                near_deflated.push((l, s_equiv, e));
            }
            exact_vectors.push(v.map(|z| z.re).column(0).into_owned());
            if l.im != 0.0 {
                exact_vectors.push(v.map(|z| z.im).column(0).into_owned());
            }
        } else if e < NEAR_UNOBSERVABLE_TOL {
            near.push((l, s_equiv, e));
        }
    }
    if !near.is_empty() {
        let (list, kind) = describe_near_zeros(&near);
        return Err(MdfError::UndetectableGustZero {
            model: j,
            reason: format!(
                "{kind}: {} are nearly unobservable modes of (A~, C~) that the observer would have to move \
                 inside |z| < {rho:.6} with a gain of order 1 / (eigenvector test)",
                list.join(", ")
            ),
        });
    }
    Ok((exact_zeros, exact_vectors, near_deflated))
}
/// The nearly unobservable gust-channel zeros `(z, s, eigenvector test)` as text for an error
/// message, and what kind they are (unstable, or slower than the requested decay rate).
pub(super) fn describe_near_zeros(near: &[(C64, C64, f64)]) -> (Vec<String>, &'static str) {
    let list: Vec<String> = near
        .iter()
        .map(|(z, s, e)| {
            format!(
                "z = {:.6}{:+.6}i (s = {:.4}{:+.4}i rad/s, eigenvector test {e:.1e})",
                z.re, z.im, s.re, s.im
            )
        })
        .collect();
    let kind = if near.iter().any(|(z, _, _)| z.norm() >= 1.0) {
        "unstable invariant zero(s) of the gust channel"
    } else {
        "invariant zero(s) of the gust channel slower than the requested decay rate (lower decay_rate_per_s)"
    };
    (list, kind)
}
