//! Flutter by pole tracking against airspeed (a V-g style sweep in the time-domain, "p-method"
//! sense: the plant is rebuilt at every speed and the eigenvalues of its aeroelastic block are
//! followed).
//!
//! The gust cascade, Kuessner and actuator states only feed forward into the aeroelastic loop
//! (block-triangular A), so their poles are fixed and stable; the tracked poles are those of the
//! rigid-body + structure + Wagner-lag block. Flutter is the lowest airspeed at which an oscillatory
//! pole (imaginary part above `min_frequency_rad_s`) reaches the imaginary axis; it is located by
//! bisection between the grid speeds that bracket the first crossing.

use super::assemble::{build_plant_with, BuildOptions};
use super::description::{Aircraft, Configuration};
use super::ModelError;
use nalgebra::Complex;
use serde::Serialize;
use std::f64::consts::PI;

/// Settings of a flutter sweep.
#[derive(Debug, Clone, PartialEq)]
pub struct FlutterOptions {
    /// Airspeeds of the sweep [m/s], ascending, all positive.
    pub speeds_mps: Vec<f64>,
    /// m_t: tip mass [kg].
    pub tip_mass_kg: f64,
    /// Poles with an imaginary part at or below this are not flutter candidates (rigid-body
    /// phugoid, aerodynamic lags) [rad/s].
    pub min_frequency_rad_s: f64,
    /// Bisection tolerance on the flutter speed [m/s].
    pub tolerance_mps: f64,
}

impl FlutterOptions {
    /// Most airspeeds of a sweep: each is an eigenvalue problem of the full plant, so a larger
    /// count only runs for hours.
    pub const MAX_SPEEDS: usize = 10_000;

    /// `n` equally spaced speeds from `v_min` to `v_max` [m/s] at tip mass `tip_mass_kg` [kg].
    pub fn range(v_min_mps: f64, v_max_mps: f64, n: usize, tip_mass_kg: f64) -> Self {
        let n = n.max(2);
        Self {
            speeds_mps: (0..n)
                .map(|i| v_min_mps + (v_max_mps - v_min_mps) * i as f64 / (n - 1) as f64)
                .collect(),
            tip_mass_kg,
            min_frequency_rad_s: 1.0,
            tolerance_mps: 1e-3,
        }
    }
}

/// The flutter point.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct FlutterPoint {
    /// V_F: flutter speed [m/s] (written as `speed_m_s`, its name in `sweep model --json`).
    #[serde(rename = "speed_m_s")]
    pub speed_mps: f64,
    /// omega_F: frequency of the critical pole at V_F [rad/s].
    pub frequency_rad_s: f64,
    /// omega_F / (2 pi) [Hz].
    pub frequency_hz: f64,
    /// True if the system was already unstable at the lowest speed of the sweep (then V_F is that
    /// speed, an upper bound).
    pub unstable_at_lowest_speed: bool,
}

/// One tracked oscillatory pole across the sweep (a V-g curve).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct FlutterBranch {
    /// Imaginary part of the pole at each sweep speed [rad/s].
    pub frequency_rad_s: Vec<f64>,
    /// Damping ratio -Re / |lambda| at each sweep speed [-] (negative: unstable).
    pub damping_ratio: Vec<f64>,
    /// Real part at each sweep speed [1/s].
    pub real_part: Vec<f64>,
}

/// Result of a flutter sweep.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct FlutterResult {
    /// Aircraft name.
    pub name: String,
    /// `free_flying` or `clamped_wing`.
    pub configuration: Configuration,
    /// m_t: tip mass [kg].
    pub tip_mass_kg: f64,
    /// Sweep speeds [m/s] (written as `speeds_m_s`, its name in `sweep model --json`).
    #[serde(rename = "speeds_m_s")]
    pub speeds_mps: Vec<f64>,
    /// Tracked oscillatory poles, by ascending frequency at the lowest speed.
    pub branches: Vec<FlutterBranch>,
    /// The lowest flutter point in the range, or `None` if every oscillatory pole stays stable.
    pub flutter: Option<FlutterPoint>,
}

/// Eigenvalues of the aeroelastic block (rigid body, structure, Wagner lags) at one airspeed.
pub fn aeroelastic_poles(
    ac: &Aircraft,
    tip_mass_kg: f64,
    speed_mps: f64,
) -> Result<Vec<Complex<f64>>, ModelError> {
    let opts = BuildOptions {
        airspeed_mps: Some(speed_mps),
        ..BuildOptions::default()
    };
    let p = build_plant_with(ac, tip_mass_kg, &opts)?;
    let idx = &p.aeroelastic_states;
    let a = p.system.a().select_rows(idx).select_columns(idx);
    Ok(crate::lti::freq::eigenvalues(&a)?)
}

fn critical(poles: &[Complex<f64>], min_freq: f64) -> Option<Complex<f64>> {
    poles
        .iter()
        .filter(|l| l.im > min_freq)
        .copied()
        .max_by(|a, b| a.re.total_cmp(&b.re))
}

/// Sweeps the airspeed, tracks the oscillatory poles and finds the lowest flutter speed.
pub fn flutter_sweep(ac: &Aircraft, opts: &FlutterOptions) -> Result<FlutterResult, ModelError> {
    let v = &opts.speeds_mps;
    if v.len() < 2
        || v.iter().any(|s| !(s.is_finite() && *s > 0.0))
        || v.windows(2).any(|w| w[1] <= w[0])
    {
        return Err(ModelError::BadArgument {
            name: "speeds_mps",
            message: "need at least two positive, strictly increasing airspeeds".into(),
        });
    }
    let tol_ok = opts.tolerance_mps.is_finite() && opts.tolerance_mps > 0.0;
    let fmin_ok = opts.min_frequency_rad_s.is_finite() && opts.min_frequency_rad_s >= 0.0;
    if !(tol_ok && fmin_ok) {
        return Err(ModelError::BadArgument {
            name: "tolerance_mps / min_frequency_rad_s",
            message: "tolerance must be positive and the minimum frequency non-negative".into(),
        });
    }
    ac.check_tip_mass(opts.tip_mass_kg)?;
    let all: Vec<Vec<Complex<f64>>> = v
        .iter()
        .map(|&s| aeroelastic_poles(ac, opts.tip_mass_kg, s))
        .collect::<Result<_, _>>()?;

    // Track the oscillatory poles of the lowest speed by nearest (linearly predicted) neighbour.
    let mut start: Vec<Complex<f64>> = all[0]
        .iter()
        .filter(|l| l.im > opts.min_frequency_rad_s)
        .copied()
        .collect();
    start.sort_by(|a, b| a.im.total_cmp(&b.im));
    let mut tracks: Vec<Vec<Complex<f64>>> = start.iter().map(|&l| vec![l]).collect();
    for poles in all.iter().skip(1) {
        let cand: Vec<Complex<f64>> = poles.iter().filter(|l| l.im >= 0.0).copied().collect();
        let pred: Vec<Complex<f64>> = tracks
            .iter()
            .map(|t| {
                let last = t[t.len() - 1];
                if t.len() >= 2 {
                    last + (last - t[t.len() - 2])
                } else {
                    last
                }
            })
            .collect();
        let mut pairs: Vec<(f64, usize, usize)> = Vec::new();
        for (ti, p) in pred.iter().enumerate() {
            for (ci, c) in cand.iter().enumerate() {
                pairs.push(((p - c).norm() / (1.0 + p.norm()), ti, ci));
            }
        }
        pairs.sort_by(|a, b| a.0.total_cmp(&b.0));
        let mut t_done = vec![false; tracks.len()];
        let mut c_used = vec![false; cand.len()];
        let mut chosen = vec![None; tracks.len()];
        for (_, ti, ci) in pairs {
            if !t_done[ti] && !c_used[ci] {
                t_done[ti] = true;
                c_used[ci] = true;
                chosen[ti] = Some(cand[ci]);
            }
        }
        for (ti, t) in tracks.iter_mut().enumerate() {
            let last = t[t.len() - 1];
            t.push(chosen[ti].unwrap_or(last));
        }
    }
    let branches = tracks
        .iter()
        .map(|t| FlutterBranch {
            frequency_rad_s: t.iter().map(|l| l.im).collect(),
            damping_ratio: t
                .iter()
                .map(|l| {
                    if l.norm() > 0.0 {
                        -l.re / l.norm()
                    } else {
                        0.0
                    }
                })
                .collect(),
            real_part: t.iter().map(|l| l.re).collect(),
        })
        .collect();

    // First crossing of the critical real part, refined by bisection.
    let g: Vec<Option<Complex<f64>>> = all
        .iter()
        .map(|p| critical(p, opts.min_frequency_rad_s))
        .collect();
    let unstable = |c: &Option<Complex<f64>>| c.map(|l| l.re >= 0.0).unwrap_or(false);
    let mut flutter = None;
    if unstable(&g[0]) {
        let l = g[0].expect("unstable implies a pole");
        flutter = Some(FlutterPoint {
            speed_mps: v[0],
            frequency_rad_s: l.im,
            frequency_hz: l.im / (2.0 * PI),
            unstable_at_lowest_speed: true,
        });
    } else if let Some(i) = (1..v.len()).find(|&i| unstable(&g[i])) {
        let (mut lo, mut hi) = (v[i - 1], v[i]);
        let mut crit = g[i].expect("unstable implies a pole");
        while hi - lo > opts.tolerance_mps {
            let mid = 0.5 * (lo + hi);
            let c = critical(
                &aeroelastic_poles(ac, opts.tip_mass_kg, mid)?,
                opts.min_frequency_rad_s,
            );
            if unstable(&c) {
                hi = mid;
                crit = c.expect("unstable implies a pole");
            } else {
                lo = mid;
            }
        }
        flutter = Some(FlutterPoint {
            speed_mps: 0.5 * (lo + hi),
            frequency_rad_s: crit.im,
            frequency_hz: crit.im / (2.0 * PI),
            unstable_at_lowest_speed: false,
        });
    }
    Ok(FlutterResult {
        name: ac.description().name.clone(),
        configuration: ac.description().configuration,
        tip_mass_kg: opts.tip_mass_kg,
        speeds_mps: v.clone(),
        branches,
        flutter,
    })
}
