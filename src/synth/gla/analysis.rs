//! Full-order analysis of a physical controller on the full, denormalised plant: the closed loop,
//! FRF peaks, low-frequency change, roll-off, damping and phugoid.

use super::scales::{GUST, WRBM};
use crate::lti::reduce::sigma_max;
use crate::lti::{Continuous, LtiError, Mat, StateSpace};
use crate::model::Pole;
use crate::synth::hinfstruct::{self, Controller, GenPlant};
use serde::Serialize;

/// Full-order analysis of a controller on a plant (physical units).
#[derive(Clone, Debug, Serialize)]
pub struct GlaAnalysis {
    /// Closed loop stable.
    pub stable: bool,
    /// Closed-loop spectral abscissa [1/s].
    pub spectral_abscissa: f64,
    /// Open-loop and closed-loop `d_gust -> WRBM` FRF peaks [N m per m/s].
    pub frf_peak_ol: f64,
    /// Closed-loop peak.
    pub frf_peak_cl: f64,
    /// Frequency of the closed-loop peak [rad/s].
    pub frf_peak_cl_rad_s: f64,
    /// `max_{w <= 1} |G_CL - G_OL| / max_w |G_OL|` for wrbm, theta, q.
    pub lowfreq_change: Vec<(String, f64)>,
    /// `max |G_CL| / |G_OL|` on `d_gust -> WRBM` over `RATIO_BAND_RAD_S` (0.3..5 rad/s).
    pub wrbm_ratio_band: f64,
    /// Its frequency [rad/s].
    pub wrbm_ratio_band_rad_s: f64,
    /// `max_{w < 0.3} |G_CL - G_OL| / max_w |G_OL|` on `d_gust -> WRBM`.
    pub wrbm_change_below_band: f64,
    /// `sigma_max(K(j 300)) / max_w sigma_max(K(j w))`.
    pub rolloff_ratio_300: f64,
    /// Smallest damping ratio of the oscillatory closed-loop poles in (1, 20) rad/s.
    pub min_damping_below_20: f64,
    /// Its pole.
    pub min_damping_pole: Option<Pole>,
    /// Closed-loop phugoid (oscillatory pole below 1 rad/s nearest the open loop's).
    pub phugoid_cl: Option<Pole>,
    /// Open-loop phugoid.
    pub phugoid_ol: Option<Pole>,
    /// Controller poles.
    pub controller_poles: Vec<Pole>,
}

/// The band of the relative low-frequency criterion [rad/s]: there `|G_CL| <= 1.05 |G_OL|` is
/// asked; below it, where the free aircraft's open loop tends to zero, an absolute change.
pub const RATIO_BAND_RAD_S: (f64, f64) = (0.3, 5.0);

/// Gust half-lengths of the per-H load check [m]: 24 lengths from 4 to 50 m (geometric, so the short
/// gusts near the envelope's critical length are dense).
pub fn check_hgust_m() -> Vec<f64> {
    crate::model::log_grid(4.0, 50.0, 24)
}

/// Time step of the per-H 1-cosine check [s] (exact FOH discretisation, as the engine).
pub const CHECK_DT_S: f64 = 2e-3;

/// How long the per-H check follows the response past the end of the gust [s]: longer than the
/// sweep's 3 s, since a controller that moves the low-frequency response can raise the load in the
/// rebound seconds after the gust.
pub const CHECK_AFTER_S: f64 = 12.0;

/// One gust length of the per-H check: open- and closed-loop 1-cosine WRBM peaks at 1 m/s.
#[derive(Clone, Copy, Debug, Serialize)]
pub struct GustCheck {
    /// Gust half-length [m].
    pub hgust_m: f64,
    /// Open-loop peak [N m per m/s].
    pub ol_nm_per_mps: f64,
    /// Closed-loop peak [N m per m/s].
    pub cl_nm_per_mps: f64,
}

impl GustCheck {
    /// Closed over open loop.
    pub fn ratio(&self) -> f64 {
        self.cl_nm_per_mps / self.ol_nm_per_mps
    }

    /// The controller raises this gust's peak (or the closed loop's peak is not finite).
    pub fn raises(&self) -> bool {
        !(self.ratio() <= 1.0)
    }
}

/// Open- and closed-loop 1-cosine WRBM peaks of the full-order plant with `k`, per gust half-length.
pub fn gust_check(
    plant: &StateSpace<Continuous>,
    k: &StateSpace<Continuous>,
    airspeed_mps: f64,
    hgust_m: &[f64],
) -> Result<Vec<GustCheck>, LtiError> {
    let ol = check_peaks(plant, airspeed_mps, hgust_m)?;
    gust_check_against(&ol, plant, k, airspeed_mps, hgust_m)
}

/// [`gust_check`] with the open loop's peaks already computed ([`check_peaks`] of `plant` on the
/// same lengths), for several controllers on one plant.
pub fn gust_check_against(
    ol_nm_per_mps: &[f64],
    plant: &StateSpace<Continuous>,
    k: &StateSpace<Continuous>,
    airspeed_mps: f64,
    hgust_m: &[f64],
) -> Result<Vec<GustCheck>, LtiError> {
    let cl = check_peaks(&closed_loop_full(plant, k)?, airspeed_mps, hgust_m)?;
    Ok(hgust_m
        .iter()
        .zip(ol_nm_per_mps.iter().zip(cl))
        .map(|(&h, (&o, c))| GustCheck {
            hgust_m: h,
            ol_nm_per_mps: o,
            cl_nm_per_mps: c,
        })
        .collect())
}

/// The 1-cosine WRBM peaks of the per-H check of `sys` (input `w_gust`, output `wrbm`): 1 m/s,
/// exact FOH at [`CHECK_DT_S`], [`CHECK_AFTER_S`] past the end of the longest gust.
pub fn check_peaks(
    sys: &StateSpace<Continuous>,
    airspeed_mps: f64,
    hgust_m: &[f64],
) -> Result<Vec<f64>, LtiError> {
    crate::model::gust_peaks_window(
        sys,
        WRBM,
        hgust_m,
        airspeed_mps,
        CHECK_DT_S,
        CHECK_AFTER_S,
        0.0,
    )
    .map(|p| p.iter().map(|g| g.peak_nm_per_mps).collect())
    .map_err(|e| LtiError::Precondition(e.to_string()))
}

/// Closed loop of the full plant with a physical controller: inputs `w_gust`, outputs every plant
/// output (in plant order).
pub fn closed_loop_full(
    plant: &StateSpace<Continuous>,
    k: &StateSpace<Continuous>,
) -> Result<StateSpace<Continuous>, LtiError> {
    let g = plant.input_index(GUST)?;
    let ui: Vec<usize> = k
        .outputs()
        .iter()
        .map(|o| plant.input_index(o))
        .collect::<Result<_, _>>()?;
    let yi: Vec<usize> = k
        .inputs()
        .iter()
        .map(|y| plant.output_index(y))
        .collect::<Result<_, _>>()?;
    let (a, b, c, d) = (plant.a(), plant.b(), plant.c(), plant.d());
    for &y in &yi {
        for &u in &ui {
            if d[(y, u)] != 0.0 {
                return Err(LtiError::Precondition(format!(
                    "plant output '{}' has feedthrough from '{}'",
                    plant.outputs()[y],
                    plant.inputs()[u]
                )));
            }
        }
    }
    let ny_all = c.nrows();
    let b1 = b.columns(g, 1).into_owned();
    let b2 = Mat::from_fn(a.nrows(), ui.len(), |i, j| b[(i, ui[j])]);
    let c2 = Mat::from_fn(yi.len(), a.ncols(), |i, j| c[(yi[i], j)]);
    let d21 = Mat::from_fn(yi.len(), 1, |i, _| d[(yi[i], g)]);
    let d11 = d.columns(g, 1).into_owned();
    let d12 = Mat::from_fn(ny_all, ui.len(), |i, j| d[(i, ui[j])]);
    let gp = GenPlant::new(a.clone(), b1, b2, c.clone(), c2, d11, d12, d21, None)
        .map_err(|e| LtiError::Precondition(e.to_string()))?;
    let ctl = Controller {
        a: k.a().clone(),
        b: k.b().clone(),
        c: k.c().clone(),
        d: k.d().clone(),
    };
    let cl = hinfstruct::closed_loop(&gp, &ctl)?;
    let names: Vec<String> = plant.outputs().to_vec();
    cl.named(&[GUST.to_string()], &names)
}

/// Full-order analysis (acceptance of issue 10).
pub fn analyse(
    plant: &StateSpace<Continuous>,
    k: &StateSpace<Continuous>,
) -> Result<GlaAnalysis, LtiError> {
    let cl = closed_loop_full(plant, k)?;
    let poles_cl = cl.try_poles()?;
    let sa = poles_cl
        .iter()
        .map(|l| l.re)
        .fold(f64::NEG_INFINITY, f64::max);
    let stable = sa < 0.0;
    let grid = crate::model::log_grid(1e-3, 1e3, 1200);
    let gi = plant.input_index(GUST)?;
    let ol = plant.freqresp(&grid);
    let clr = cl.freqresp(&grid);
    let out = |n: &str| plant.output_index(n);
    let iw = out(WRBM)?;
    let mut frf_ol: f64 = 0.0;
    let (mut frf_cl, mut frf_cl_w) = (0.0f64, 0.0);
    for (i, w) in grid.iter().enumerate() {
        frf_ol = frf_ol.max(ol[i][(iw, gi)].norm());
        let v = clr[i][(iw, 0)].norm();
        if v > frf_cl {
            frf_cl = v;
            frf_cl_w = *w;
        }
    }
    let mut lowfreq_change = Vec::new();
    for n in [WRBM, "theta", "q"] {
        let Ok(j) = out(n) else { continue };
        let peak = (0..grid.len())
            .map(|i| ol[i][(j, gi)].norm())
            .fold(0.0, f64::max);
        let ch = (0..grid.len())
            .filter(|&i| grid[i] <= 1.0)
            .map(|i| (clr[i][(j, 0)] - ol[i][(j, gi)]).norm())
            .fold(0.0, f64::max);
        lowfreq_change.push((n.to_string(), ch / peak));
    }
    let (mut ratio, mut ratio_w, mut below) = (0.0f64, 0.0, 0.0f64);
    for (i, w) in grid.iter().enumerate() {
        let (o, c) = (ol[i][(iw, gi)], clr[i][(iw, 0)]);
        if (RATIO_BAND_RAD_S.0..=RATIO_BAND_RAD_S.1).contains(w) && c.norm() / o.norm() > ratio {
            ratio = c.norm() / o.norm();
            ratio_w = *w;
        }
        if *w < RATIO_BAND_RAD_S.0 {
            below = below.max((c - o).norm() / frf_ol);
        }
    }
    let kf = k.freqresp(&grid);
    let kpeak = kf.iter().map(sigma_max).fold(0.0, f64::max);
    let k300 = sigma_max(&k.freqresp(&[300.0])[0]);
    let poles: Vec<Pole> = poles_cl.iter().map(|l| Pole::from_complex(*l)).collect();
    let osc = |p: &&Pole| p.im > 1e-9 && p.zeta < 1.0;
    let min_pole = poles
        .iter()
        .filter(osc)
        .filter(|p| p.wn_rad_s > 1.0 && p.wn_rad_s < 20.0)
        .min_by(|a, b| a.zeta.total_cmp(&b.zeta))
        .copied();
    let ol_poles: Vec<Pole> = plant
        .try_poles()?
        .iter()
        .map(|l| Pole::from_complex(*l))
        .collect();
    let phug_ol = ol_poles
        .iter()
        .filter(osc)
        .filter(|p| p.wn_rad_s < 1.0)
        .min_by(|a, b| a.wn_rad_s.total_cmp(&b.wn_rad_s))
        .copied();
    let phug_cl = phug_ol.and_then(|po| {
        poles
            .iter()
            .filter(osc)
            .filter(|p| p.wn_rad_s < 1.0)
            .min_by(|a, b| {
                (a.wn_rad_s - po.wn_rad_s)
                    .abs()
                    .total_cmp(&(b.wn_rad_s - po.wn_rad_s).abs())
            })
            .copied()
    });
    let mut kp: Vec<Pole> = k
        .try_poles()?
        .iter()
        .map(|l| Pole::from_complex(*l))
        .collect();
    kp.sort_by(|a, b| {
        a.wn_rad_s
            .total_cmp(&b.wn_rad_s)
            .then(a.im.total_cmp(&b.im))
    });
    Ok(GlaAnalysis {
        stable,
        spectral_abscissa: sa,
        frf_peak_ol: frf_ol,
        frf_peak_cl: frf_cl,
        frf_peak_cl_rad_s: frf_cl_w,
        lowfreq_change,
        wrbm_ratio_band: ratio,
        wrbm_ratio_band_rad_s: ratio_w,
        wrbm_change_below_band: below,
        rolloff_ratio_300: if kpeak > 0.0 { k300 / kpeak } else { 0.0 },
        min_damping_below_20: min_pole.map_or(1.0, |p| p.zeta),
        min_damping_pole: min_pole,
        phugoid_cl: phug_cl,
        phugoid_ol: phug_ol,
        controller_poles: kp,
    })
}
