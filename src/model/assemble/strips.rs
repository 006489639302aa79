//! Strip kinematics on the generalised coordinates: heave of the strip reference axis and
//! streamwise twist (`z_EA = Zr xi`, `alpha = Ar xi`, Hermite shape functions at mid-element), the
//! heave rows at the quarter, mid and three-quarter chord, and the quasi-steady three-quarter-chord
//! angle of attack `alpha_qs = S0 xi + S1 xi'` (with the tail downwash).

use super::Ctx;
use crate::lti::Mat;
use crate::model::fe::hermite;

/// Strip kinematics on xi (strips x coordinates).
pub(super) struct Kinematics {
    /// `alpha = Ar xi` [rad].
    pub(super) ar: Mat,
    /// Heave at the quarter chord.
    pub(super) tqc: Mat,
    /// Heave at mid chord.
    pub(super) tmc: Mat,
}

/// Quasi-steady three-quarter-chord angle of attack `alpha_qs = S0 xi + S1 xi'` (strips x
/// coordinates; flaps and gust not included).
pub(super) struct QuasiSteady {
    /// `S0`.
    pub(super) s0: Mat,
    /// `S1`.
    pub(super) s1: Mat,
}

/// Strip kinematics and the quasi-steady angle of attack.
pub(super) fn strip_kinematics(cx: &Ctx) -> (Kinematics, QuasiSteady) {
    let Ctx {
        geom,
        st,
        u0,
        ne,
        nt,
        ns,
        nd,
        nxi,
        ..
    } = *cx;
    // ---- strip kinematics on xi: z_EA = Zr xi, alpha = Ar xi ----
    let mut zr = Mat::zeros(ns, nxi);
    let mut ar = Mat::zeros(ns, nxi);
    {
        let mut tz = Mat::zeros(ne, nd);
        let mut ta = Mat::zeros(ne, nd);
        for e in 0..ne {
            let (s, c) = (st.fe.sin_sweep[e], st.fe.cos_sweep[e]);
            let n = hermite(0.5, st.fe.len[e]);
            tz[(e, 3 * e)] += n[0];
            tz[(e, 3 * e + 3)] += n[2];
            tz[(e, 3 * e + 1)] += n[1] * c;
            tz[(e, 3 * e + 2)] -= n[1] * s;
            tz[(e, 3 * e + 4)] += n[3] * c;
            tz[(e, 3 * e + 5)] -= n[3] * s;
            // streamwise twist = r_y (mid-element average)
            ta[(e, 3 * e + 2)] += 0.5;
            ta[(e, 3 * e + 5)] += 0.5;
        }
        zr.view_mut((0, 0), (ne, nxi)).copy_from(&(&tz * &st.t));
        ar.view_mut((0, 0), (ne, nxi)).copy_from(&(&ta * &st.t));
        for i in 0..nt {
            zr[(ne + i, 0)] = 1.0;
            zr[(ne + i, 1)] = -(geom.x_ea[ne + i] - st.x_ref);
            ar[(ne + i, 1)] = 1.0;
        }
    }
    let offset_rows = |x: &[f64]| {
        let mut m = zr.clone();
        for j in 0..ns {
            let dx = geom.x_ea[j] - x[j];
            for k in 0..nxi {
                m[(j, k)] += dx * ar[(j, k)];
            }
        }
        m
    };
    let tqc = offset_rows(&geom.x_qc);
    let tmc = offset_rows(&geom.x_mc);
    let t34 = offset_rows(&geom.x_34);
    // Quasi-steady 3/4-chord angle of attack: alpha_qs = S0 xi + S1 xi' (+ flaps, - downwash).
    let mut s0 = ar.clone();
    let mut s1 = &t34 * (-1.0 / u0);
    for i in 0..nt {
        s0[(ne + i, 1)] -= geom.deda[i];
        s1[(ne + i, 0)] += geom.deda[i] / u0;
    }
    (Kinematics { ar, tqc, tmc }, QuasiSteady { s0, s1 })
}
