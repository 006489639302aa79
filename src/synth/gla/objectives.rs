//! Objectives 3 (roll-off, `W3 K`) and 4 (closed-loop damping) of the module header, and the
//! full-order lower bounds on the design objective (`hinffull`).

use super::design_model::{design_model, DesignModel};
use super::scales::Scales;
use super::spec::GlaSpec;
use super::GlaError;
use crate::lti::{Continuous, Mat, StateSpace};
use crate::synth::hinfstruct::{self, Channel, GenPlant, HinfError};
use serde::Serialize;

/// Regularisation weight of the full-order bound (normalised design units; see `hinffull`).
pub const BOUND_EPSILON: f64 = 1e-4;

/// Full-order lower bound on a case's design objective (DGKF gamma-iteration, `hinffull`), in the
/// normalised units of `f` (1 = target met).
#[derive(Clone, Debug, Serialize)]
pub struct LowerBound {
    /// Case label.
    pub label: String,
    /// `s_1 gamma_opt` of objective 1 alone.
    pub objective1: f64,
    /// `gamma_opt` of objectives 1 and 2 stacked (`[s_1 z_1; z_2]`), divided by `sqrt 2`.
    pub stacked: f64,
    /// The larger of the two. For every controller, of any order, with `a = s_1 ||T_1||`,
    /// `b = ||T_2||`: `max(a, b) >= a >= objective1` and
    /// `max(a, b) >= sqrt((a^2 + b^2) / 2) >= ||[s_1 T_1; T_2]|| / sqrt 2 >= stacked`, so no
    /// design's `f` lies below it (objective 3 and the damping term only raise `f`). Weighting
    /// the stack as `[alpha s_1 z_1; sqrt(1 - alpha^2) z_2]` and maximising over alpha raised it by
    /// 3 % (0.3505 -> 0.3615 at 450 g, alpha 0.6) for seven times the work and a regularisation
    /// error of 3 %; not kept.
    pub bound: f64,
    /// Relative change of `bound` from `eps = 10 BOUND_EPSILON` to `BOUND_EPSILON`: how far the
    /// regularisation is from converged.
    pub eps_change: f64,
}

/// The full-order lower bound of one design model.
pub fn lower_bound(dm: &DesignModel) -> Result<LowerBound, GlaError> {
    let err = |e: HinfError| GlaError::case(&dm.label, format!("full-order lower bound: {e}"));
    let at = |eps: f64| -> Result<(f64, f64), GlaError> {
        let opts = crate::synth::hinffull::FullOptions {
            epsilon: eps,
            rel_tol: 1e-4,
            ..Default::default()
        };
        let ch1 = &dm.channels[0];
        let g1 = crate::synth::hinffull::hinf_full_order(&ch1.plant, &opts).map_err(err)?;
        let gs = crate::synth::hinffull::hinf_full_order(&dm.stacked, &opts).map_err(err)?;
        Ok((ch1.scale * g1.gamma, gs.gamma / std::f64::consts::SQRT_2))
    };
    let (o1, st) = at(BOUND_EPSILON)?;
    let (o1c, stc) = at(10.0 * BOUND_EPSILON)?;
    let bound = o1.max(st);
    Ok(LowerBound {
        label: dm.label.clone(),
        objective1: o1,
        stacked: st,
        bound,
        eps_change: o1c.max(stc) / bound - 1.0,
    })
}

/// Full-order lower bounds of every case (design models rebuilt from the plants, the scales and the
/// spec, as in [`synthesize_gla`](super::synthesize_gla)).
pub fn lower_bounds(
    cases: &[(String, StateSpace<Continuous>)],
    sc: &Scales,
    spec: &GlaSpec,
) -> Result<Vec<LowerBound>, GlaError> {
    cases
        .iter()
        .map(|(l, p)| lower_bound(&design_model(l, p, sc, spec)?))
        .collect()
}

/// Objective 3's channel: `z = W3 u`, `u = K y`, `y = w` (K alone).
pub fn rolloff_channel(spec: &GlaSpec) -> Result<Channel, HinfError> {
    let ny = spec.structure.measurements.len();
    let nu = spec.structure.commands.len();
    let o3 = &spec.objective3;
    // (1 + s/w1) / (1 + s/w2) = w2/w1 + (1 - w2/w1) w2 / (s + w2), w2 = 100 w1; divided by gain_max.
    let (w1, w2) = (o3.corner_rad_s, 100.0 * o3.corner_rad_s);
    let g = 1.0 / o3.gain_max;
    let a = Mat::identity(nu, nu) * -w2;
    let b2 = Mat::identity(nu, nu) * w2;
    let c1 = Mat::identity(nu, nu) * ((1.0 - w2 / w1) * g);
    let d12 = Mat::identity(nu, nu) * (w2 / w1 * g);
    let plant = GenPlant::new(
        a,
        Mat::zeros(nu, ny),
        b2,
        c1,
        Mat::zeros(ny, nu),
        Mat::zeros(nu, ny),
        d12,
        Mat::identity(ny, ny),
        None,
    )?;
    Ok(Channel {
        name: "W3 K".into(),
        plant,
        scale: 1.0,
    })
}

/// The damping constraint (objective 4) on the given channels (the objective-1 loops).
pub fn damping_constraint(spec: &GlaSpec, channels: Vec<usize>) -> hinfstruct::DampingConstraint {
    hinfstruct::DampingConstraint {
        min_ratio: spec.damping.min_ratio,
        omega_min_rad_s: spec.damping.phugoid_below_rad_s,
        omega_max_rad_s: spec.damping.below_rad_s,
        channels,
        power: spec.damping.power,
    }
}
