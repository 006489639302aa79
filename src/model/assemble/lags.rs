//! The effective angle of attack of the strips, `alpha_eff = Aal x + Bal w_gust`: the quasi-steady
//! part scaled by the Wagner function's constant, the Wagner lags in Roger form on the
//! coordinates and control deflections (on w = h' for the altitude, `reference-model/NOTE.md`
//! §1.5), and the Kuessner lags of each strip's gust zone; and the state equations of those lags.

use super::gust::{GustZones, ZoneSignals};
use super::layout::{LagOf, StateLayout};
use super::strips::QuasiSteady;
use super::{Ctx, StateMatrices};
use crate::lti::Mat;
use nalgebra::DVector;

/// `alpha_eff = Aal x + Bal w_gust` and the lag rates.
pub(super) struct AlphaEff {
    /// `Aal` (strips x states).
    pub(super) aal: Mat,
    /// `Bal` (strips).
    pub(super) bal: DVector<f64>,
    /// Wagner lag rates `lambda_k` [1/s].
    pub(super) lambdas: Vec<f64>,
    /// Kuessner lag rates `mu_k` [1/s].
    pub(super) mus: Vec<f64>,
}

/// The effective angle of attack of every strip.
pub(super) fn effective_angle_of_attack(
    cx: &Ctx,
    qs: QuasiSteady,
    sd: Mat,
    zones: &GustZones,
    lay: &StateLayout,
    zs: &ZoneSignals,
) -> AlphaEff {
    let Ctx {
        d,
        geom,
        u0,
        ne,
        ns,
        nxi,
        ..
    } = *cx;
    let wag = &d.aero;
    let QuasiSteady { s0, s1 } = qs;
    let zone_of_strip = &zones.zone_of_strip;
    let ZoneSignals { cz, dz } = zs;
    let (pos, vel, lag_of, act) = (&lay.pos, &lay.vel, &lay.lag_of, &lay.act);
    let (wagner, kussner, n) = (&lay.wagner, &lay.kussner, lay.n);
    // ---- effective angle of attack alpha_eff = Aal x + Bal w_gust ----
    let mut aal = Mat::zeros(ns, n);
    let mut bal = DVector::<f64>::zeros(ns);
    let c0 = 1.0 - wag.wagner_coefficients.iter().sum::<f64>();
    let add_col = |m: &mut Mat, col: usize, v: &Mat, vcol: usize, f: f64| {
        for j in 0..ns {
            m[(j, col)] += f * v[(j, vcol)];
        }
    };
    for i in 0..nxi {
        match pos[i] {
            Some(p) => add_col(&mut aal, p, &s0, i, c0),
            None => {
                debug_assert!(
                    (0..ns).all(|j| s0[(j, i)] == 0.0),
                    "a coordinate without a position state produced a force"
                );
            }
        }
        add_col(&mut aal, vel[i], &s1, i, c0);
    }
    for (c, ac) in act.iter().enumerate() {
        add_col(&mut aal, ac[0], &sd, c, c0);
    }
    let lambdas: Vec<f64> = wag
        .wagner_exponents
        .iter()
        .map(|bk| bk * u0 / wag.lag_semichord_m)
        .collect();
    for (k, (&ak, &lam)) in wag.wagner_coefficients.iter().zip(&lambdas).enumerate() {
        for (li, l) in lag_of.iter().enumerate() {
            let sidx = wagner[k][li];
            match *l {
                LagOf::Pos(i) => {
                    for j in 0..ns {
                        aal[(j, sidx)] += ak * lam * (s0[(j, i)] - lam * s1[(j, i)]);
                    }
                    add_col(&mut aal, pos[i].expect("position lag"), &s1, i, ak * lam);
                }
                LagOf::Rate(i) => add_col(&mut aal, sidx, &s1, i, ak * lam),
                LagOf::Control(c) => add_col(&mut aal, sidx, &sd, c, ak * lam),
            }
        }
    }
    let gust_downwash = d.tail.as_ref().map(|t| t.gust_downwash).unwrap_or(false);
    let cb = 1.0 - wag.kussner_coefficients.iter().sum::<f64>();
    let mus: Vec<f64> = wag
        .kussner_exponents
        .iter()
        .map(|m| m * u0 / wag.lag_semichord_m)
        .collect();
    for j in 0..ns {
        let z = zone_of_strip[j];
        let f = if j >= ne && gust_downwash {
            1.0 - geom.deda[j - ne]
        } else {
            1.0
        };
        for (k, (&bk, &mu)) in wag.kussner_coefficients.iter().zip(&mus).enumerate() {
            aal[(j, kussner[k][z])] += f * bk * mu;
        }
        if cb != 0.0 {
            for col in 0..n {
                aal[(j, col)] += f * cb * cz[z][col] / u0;
            }
            bal[j] += f * cb * dz[z] / u0;
        }
    }
    AlphaEff {
        aal,
        bal,
        lambdas,
        mus,
    }
}

/// The Wagner and Kuessner lag rows of `A` and `B`.
pub(super) fn lag_rows(
    cx: &Ctx,
    al: &AlphaEff,
    zones: &GustZones,
    zs: &ZoneSignals,
    lay: &StateLayout,
    sm: &mut StateMatrices,
) {
    let u0 = cx.u0;
    let nz = zones.zone_x.len();
    let AlphaEff { lambdas, mus, .. } = al;
    let ZoneSignals { cz, dz } = zs;
    let (pos, vel, lag_of, act) = (&lay.pos, &lay.vel, &lay.lag_of, &lay.act);
    let (wagner, kussner, n, ig) = (&lay.wagner, &lay.kussner, lay.n, lay.ig);
    let StateMatrices { a, b } = sm;
    for (k, &lam) in lambdas.iter().enumerate() {
        for (li, l) in lag_of.iter().enumerate() {
            let sidx = wagner[k][li];
            a[(sidx, sidx)] = -lam;
            match *l {
                LagOf::Pos(i) => a[(sidx, pos[i].expect("position lag"))] += 1.0,
                LagOf::Rate(i) => a[(sidx, vel[i])] += 1.0,
                LagOf::Control(c) => a[(sidx, act[c][0])] += 1.0,
            }
        }
    }
    for (k, &mu) in mus.iter().enumerate() {
        for z in 1..nz {
            let sidx = kussner[k][z];
            a[(sidx, sidx)] = -mu;
            for col in 0..n {
                a[(sidx, col)] += cz[z][col] / u0;
            }
            b[(sidx, ig)] += dz[z] / u0;
        }
    }
}
