//! The outputs: pitch, pitch rate, airspeed and vane angle of attack, the fuselage and wing-tip
//! accelerometers, and the wing-root bending moment by force summation (`reference-model/NOTE.md`
//! §2.3): circulatory and non-circulatory lift of the strips and the inertial loads of the nodes
//! outboard of the station.

use super::equations::{Accelerations, Loads};
use super::lags::AlphaEff;
use super::layout::StateLayout;
use super::strips::Kinematics;
use super::{Ctx, CLAMPED_WING_OUTPUTS, FREE_FLYING_OUTPUTS};
use crate::lti::Mat;
use nalgebra::DVector;

/// `C` and `D` of the plant, and the output names.
pub(super) struct Outputs {
    pub(super) cmat: Mat,
    pub(super) dmat: Mat,
    pub(super) out_names: Vec<&'static str>,
}

/// The output rows.
pub(super) fn outputs(
    cx: &Ctx,
    kin: Kinematics,
    loads: Loads,
    al: AlphaEff,
    lay: &StateLayout,
    acc: Accelerations,
) -> Outputs {
    let Ctx {
        d,
        geom,
        st,
        u0,
        free_flying,
        ne,
        ns,
        nn,
        nd,
        nxi,
        ..
    } = *cx;
    let w = &d.wing;
    let Kinematics { ar, tmc, .. } = kin;
    let Loads { lop, b2 } = loads;
    let AlphaEff { aal, bal, .. } = al;
    let (pos, vel, iu, n, n_in, ig) = (&lay.pos, &lay.vel, lay.iu, lay.n, lay.n_in, lay.ig);
    let Accelerations { racc, rb } = acc;
    // ---- outputs ----
    let tip_w = 3 * (nn - 1);
    let tip_row = st.t.row(tip_w).into_owned();
    let acc_c = &tip_row * &racc;
    let acc_d = (&tip_row * &rb)[0];
    // WRBM by force summation about the x axis at y_r (NOTE.md §2.3).
    let yr = w.wrbm_station_y_m;
    let arm: Vec<f64> = (0..ns)
        .map(|j| {
            if j < ne && geom.y_mid[j] > yr {
                geom.y_mid[j] - yr
            } else {
                0.0
            }
        })
        .collect();
    let armv = DVector::from_vec(arm.clone());
    let mut wrbm_c = (armv.transpose() * &lop * &aal).transpose();
    let mut wrbm_d = (armv.transpose() * &lop * &bal)[0];
    // non-circulatory lift at mid chord: pi rho b^2 dy (-z_mc'' + U alpha')
    let mut lnc_acc = DVector::<f64>::zeros(nxi);
    let mut lnc_vel = DVector::<f64>::zeros(nxi);
    for j in 0..ne {
        let f = arm[j] * b2[(j, j)];
        for k in 0..nxi {
            lnc_acc[k] -= f * tmc[(j, k)];
            lnc_vel[k] += f * u0 * ar[(j, k)];
        }
    }
    // inertial loads -M d'' of the nodes outboard of y_r (w: arm; r_x: the moment itself)
    let mut inert = DVector::<f64>::zeros(nd);
    for i in 0..nn {
        if w.y_m[i] > yr {
            inert[3 * i] = w.y_m[i] - yr;
            inert[3 * i + 1] = 1.0;
        }
    }
    let inert_q = (inert.transpose() * &st.fe.m * &st.t).transpose(); // nxi
    let acc_w = &lnc_acc - &inert_q;
    wrbm_c += racc.transpose() * &acc_w;
    wrbm_d += (rb.transpose() * &acc_w)[0];
    for k in 0..nxi {
        wrbm_c[vel[k]] += lnc_vel[k];
    }
    let mut c_rows: Vec<DVector<f64>> = Vec::new();
    let mut d_rows: Vec<DVector<f64>> = Vec::new();
    let unit = |i: usize| {
        let mut v = DVector::<f64>::zeros(n);
        v[i] = 1.0;
        v
    };
    let gust_d = |v: f64| {
        let mut r = DVector::<f64>::zeros(n_in);
        r[ig] = v;
        r
    };
    let out_names: Vec<&str> = if free_flying {
        let iu = iu.expect("free flight has u");
        let (ith, iq, iw) = (pos[1].expect("theta"), vel[1], vel[0]);
        let f = d
            .fuselage
            .as_ref()
            .expect("validated: free flight has a fuselage");
        c_rows.push(unit(ith));
        d_rows.push(gust_d(0.0));
        c_rows.push(unit(iq));
        d_rows.push(gust_d(0.0));
        c_rows.push(unit(iu));
        d_rows.push(gust_d(0.0));
        // alpha vane at gust zone 1: theta - w/U + (x_v - x_ref) q / U + w_gust / U
        let mut ca = unit(ith);
        ca[iw] -= 1.0 / u0;
        ca[iq] += (d.gust.zone1_x_m - st.x_ref) / u0;
        c_rows.push(ca);
        d_rows.push(gust_d(1.0 / u0));
        let off = f.accelerometer_offset_m;
        c_rows.push((racc.row(0) - racc.row(1) * off).transpose());
        d_rows.push(gust_d(rb[0] - off * rb[1]));
        for _ in 0..2 {
            c_rows.push(acc_c.transpose());
            d_rows.push(gust_d(acc_d));
        }
        FREE_FLYING_OUTPUTS.to_vec()
    } else {
        c_rows.push(acc_c.transpose());
        d_rows.push(gust_d(acc_d));
        CLAMPED_WING_OUTPUTS.to_vec()
    };
    c_rows.push(wrbm_c);
    d_rows.push(gust_d(wrbm_d));
    let p = c_rows.len();
    let cmat = Mat::from_fn(p, n, |i, j| c_rows[i][j]);
    let dmat = Mat::from_fn(p, n_in, |i, j| d_rows[i][j]);
    Outputs {
        cmat,
        dmat,
        out_names,
    }
}
