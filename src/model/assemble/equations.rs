//! The second-order equations on the generalised coordinates (the equation in the header of
//! `assemble`): strip lift at the quarter chord, flap moments, non-circulatory (apparent-mass)
//! terms, modal structural damping, the generalised force per state, trim and the speed equation in
//! free flight, and the rows `xi'' = racc x + rb w_gust` of `A` and `B`.

use super::gust::{GustZones, ZoneSignals};
use super::lags::AlphaEff;
use super::layout::StateLayout;
use super::strips::Kinematics;
use super::{Ctx, StateMatrices};
use crate::lti::Mat;
use crate::model::ModelError;
use nalgebra::DVector;
use std::f64::consts::PI;

/// What the outputs need of the aerodynamic loads.
pub(super) struct Loads {
    /// `L = Lop alpha_eff`: strip lift at the quarter chord [N/rad].
    pub(super) lop: Mat,
    /// `pi rho b^2 dy` per strip (diagonal), b the half chord [kg].
    pub(super) b2: Mat,
}

/// Inverse mass and generalised forces: `(M_s + M_nc) xi'' = G x + Gb w_gust`.
pub(super) struct Dynamics {
    /// `(M_s + M_nc)^-1`.
    pub(super) minv: Mat,
    /// `G`.
    pub(super) gmat: Mat,
    /// `Gb`.
    pub(super) gb: DVector<f64>,
}

/// Lift, flap moments, apparent mass and damping, and the generalised forces per state.
pub(super) fn generalised_forces(
    cx: &Ctx,
    kin: &Kinematics,
    cmd: &Mat,
    lay: &StateLayout,
    al: &AlphaEff,
) -> Result<(Loads, Dynamics), ModelError> {
    let Ctx {
        d,
        geom,
        st,
        u0,
        rho,
        qd,
        ns,
        n_rigid,
        nxi,
        nc,
        ..
    } = *cx;
    let Kinematics { ar, tqc, tmc, .. } = kin;
    let (pos, vel, act) = (&lay.pos, &lay.vel, &lay.act);
    let AlphaEff { aal, bal, .. } = al;
    // ---- second-order equations ----
    let dc = Mat::from_fn(ns, ns, |i, j| {
        if i == j {
            geom.chord[i] * geom.width[i]
        } else {
            0.0
        }
    });
    let lop = (&dc * &geom.e) * qd; // L = Lop alpha_eff (strip lift at 1/4 chord) [N]
    let fal = tqc.transpose() * &lop;
    let fd = ar.transpose()
        * Mat::from_fn(ns, nc, |j, c| {
            qd * geom.chord[j].powi(2) * geom.width[j] * cmd[(j, c)]
        });
    let bpow = |p: i32| {
        Mat::from_fn(ns, ns, |i, j| {
            if i == j {
                PI * rho * (0.5 * geom.chord[i]).powi(p) * geom.width[i]
            } else {
                0.0
            }
        })
    };
    let (b2, b3, b4) = (bpow(2), bpow(3), bpow(4));
    let mnc = tmc.transpose() * &b2 * tmc + ar.transpose() * &b4 * ar * 0.125;
    let cnc = tmc.transpose() * &b2 * ar * (-u0) + ar.transpose() * &b3 * ar * (0.5 * u0);
    let mut cq = Mat::zeros(nxi, nxi);
    for k in n_rigid..nxi {
        let wq = (st.kq[(k, k)] / st.mq[(k, k)]).max(0.0).sqrt();
        cq[(k, k)] = 2.0 * d.structure.damping_ratio * wq * st.mq[(k, k)];
    }
    let mtot = &st.mq + &mnc;
    let minv = mtot
        .clone()
        .cholesky()
        .ok_or_else(|| {
            ModelError::Numerical(
                "structural + apparent mass matrix is not positive definite".into(),
            )
        })?
        .inverse();
    // Generalised force per state: G x + Gb w_gust.
    let mut gmat = &fal * aal;
    let gb = &fal * bal;
    let damp = &cq + &cnc;
    for i in 0..nxi {
        for k in 0..nxi {
            if let Some(p) = pos[k] {
                gmat[(i, p)] -= st.kq[(i, k)];
            }
            gmat[(i, vel[k])] -= damp[(i, k)];
        }
        for c in 0..nc {
            gmat[(i, act[c][0])] += fd[(i, c)];
        }
    }
    Ok((Loads { lop, b2 }, Dynamics { minv, gmat, gb }))
}

/// Trim and the speed equation (free flight with a fuselage; otherwise nothing): returns `C_L0`.
pub(super) fn trim(
    cx: &Ctx,
    kin: &Kinematics,
    zones: &GustZones,
    zs: &ZoneSignals,
    lay: &StateLayout,
    dy: &mut Dynamics,
    sm: &mut StateMatrices,
) -> Option<f64> {
    let Ctx {
        d,
        geom,
        st,
        u0,
        grav,
        qd,
        ne,
        ns,
        nxi,
        ..
    } = *cx;
    let tqc = &kin.tqc;
    let zone_of_strip = &zones.zone_of_strip;
    let ZoneSignals { cz, dz } = zs;
    let (iu, vel, n, ig) = (lay.iu, &lay.vel, lay.n, lay.ig);
    let gmat = &mut dy.gmat;
    let StateMatrices { a, b } = sm;
    let mut cl0 = None;
    if let (Some(iu), Some(f)) = (iu, &d.fuselage) {
        // Trim: the wing carries the half weight with a uniform angle of attack; a speed change
        // scales that lift by (1 + 2u/U). The trim moment is balanced by the tail.
        let e_w = geom.e.view((0, 0), (ne, ne)).into_owned();
        let cl_unit = &e_w * DVector::from_element(ne, 1.0);
        let lift_unit: f64 = (0..ne)
            .map(|j| qd * cl_unit[j] * geom.chord[j] * geom.width[j])
            .sum();
        let a0t = st.half_mass * grav / lift_unit;
        let mut ltrim = DVector::<f64>::zeros(ns);
        for j in 0..ne {
            ltrim[j] = qd * geom.chord[j] * geom.width[j] * cl_unit[j] * a0t;
        }
        let mut fu = tqc.transpose() * ltrim * (2.0 / u0);
        fu[0] = 2.0 * st.half_mass * grav / u0;
        fu[1] = 0.0;
        for i in 0..nxi {
            gmat[(i, iu)] += fu[i];
        }
        cl0 = Some(st.half_mass * grav / (qd * 0.5 * geom.wing_area));
        // u' = -(2 D_h / U) u / m_h - g w / U + g abar_g  (path-axis small perturbations)
        let drag_half = 0.5 * qd * geom.wing_area * f.drag_coefficient;
        a[(iu, iu)] = -(2.0 * drag_half / u0) / st.half_mass;
        a[(iu, vel[0])] += -grav / u0;
        let area_w: f64 = (0..ne).map(|j| geom.chord[j] * geom.width[j]).sum();
        for (j, &z) in zone_of_strip.iter().enumerate().take(ne) {
            let wt = geom.chord[j] * geom.width[j] / area_w;
            for col in 0..n {
                a[(iu, col)] += grav * wt * cz[z][col] / u0;
            }
            b[(iu, ig)] += grav * wt * dz[z] / u0;
        }
    }
    cl0
}

/// `xi'' = racc x + rb w_gust`.
pub(super) struct Accelerations {
    /// `racc` (coordinates x states).
    pub(super) racc: Mat,
    /// `rb` (coordinates).
    pub(super) rb: DVector<f64>,
}

/// The coordinate rows of `A` and `B`: `xi''` from the second-order equations, `xi' = v`.
pub(super) fn structural_rows(
    cx: &Ctx,
    dy: Dynamics,
    lay: &StateLayout,
    sm: &mut StateMatrices,
) -> Accelerations {
    let nxi = cx.nxi;
    let Dynamics { minv, gmat, gb } = dy;
    let (pos, vel, ig) = (&lay.pos, &lay.vel, lay.ig);
    let StateMatrices { a, b } = sm;
    let racc = &minv * &gmat; // xi'' = racc x + rb w_gust
    let rb = &minv * &gb;
    for i in 0..nxi {
        a.set_row(vel[i], &racc.row(i));
        b[(vel[i], ig)] = rb[i];
        if let Some(p) = pos[i] {
            a[(p, vel[i])] = 1.0;
        }
    }
    Accelerations { racc, rb }
}
