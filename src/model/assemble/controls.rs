//! Control surfaces: the flap's angle-of-attack and pitching-moment effectiveness on each strip it
//! covers, and the second-order actuator states `delta'' = wa^2 (u - delta) - 2 zeta_a wa delta'`.

use super::layout::StateLayout;
use super::{Ctx, StateMatrices};
use crate::lti::Mat;
use crate::model::aero::flap_coefficients;
use crate::model::description::Surface;
use crate::model::ModelError;

/// Flap effectiveness (strips x controls).
pub(super) struct Flaps {
    /// Angle of attack per unit deflection [-].
    pub(super) sd: Mat,
    /// Pitching-moment coefficient per unit deflection [-].
    pub(super) cmd: Mat,
}

/// Flap effectiveness of every control on the strips whose mid-point it spans.
pub(super) fn control_surfaces(cx: &Ctx) -> Result<Flaps, ModelError> {
    let Ctx {
        d,
        geom,
        ne,
        ns,
        nc,
        ..
    } = *cx;
    // ---- control surfaces ----
    let mut sd = Mat::zeros(ns, nc);
    let mut cmd = Mat::zeros(ns, nc);
    for (c, cs) in d.controls.iter().enumerate() {
        let (tau, cm_d) = flap_coefficients(cs.chord_fraction);
        let range = match cs.surface {
            Surface::Wing => 0..ne,
            Surface::Tail => ne..ns,
        };
        let mut any = false;
        for j in range {
            if geom.y_mid[j] > cs.y_inner_m && geom.y_mid[j] < cs.y_outer_m {
                any = true;
                // The tail E carries cos Gamma_V; the flap normal force does not.
                let cosg = if j >= ne { geom.cos_dihedral } else { 1.0 };
                sd[(j, c)] = tau * cs.effectiveness / cosg;
                cmd[(j, c)] = cm_d * cs.effectiveness;
            }
        }
        if !any {
            return Err(ModelError::Invalid {
                field: format!("controls[{c}].y_inner_m"),
                message: format!(
                    "the span {}..{} m contains no strip mid-point of the {:?} surface",
                    cs.y_inner_m, cs.y_outer_m, cs.surface
                ),
            });
        }
    }
    Ok(Flaps { sd, cmd })
}

/// The actuator rows of `A` and `B`.
pub(super) fn actuator_rows(cx: &Ctx, lay: &StateLayout, sm: &mut StateMatrices) {
    let d = cx.d;
    let act = &lay.act;
    let StateMatrices { a, b } = sm;
    for (c, cs) in d.controls.iter().enumerate() {
        let [p, v] = act[c];
        let wa = cs.actuator_frequency_rad_s;
        a[(p, v)] = 1.0;
        a[(v, p)] = -wa * wa;
        a[(v, v)] = -2.0 * cs.actuator_damping_ratio * wa;
        b[(v, c)] = wa * wa;
    }
}
