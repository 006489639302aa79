//! The detection study beyond the paper: its conditions (intermediate masses, a fuel-burn ramp, a
//! gust during detection, seeded sensor noise), its options, and one result row per condition.

use super::history::{history_of, metrics, run_histories, with_params};
use super::noise::superpose_noise;
use super::{DetectError, DetectOptions, DetectionHistory, DetectionMetrics, SensorNoise};
use crate::bundle::Bundle;
use crate::engine::RunMode;
use crate::engine::{MassSpec, RunHistory, RunSpec, SimSettings};
use crate::synth::mdf::MdfOptions;

/// One condition of the detection study.
#[derive(Clone, Debug, PartialEq)]
pub struct StudyCondition {
    /// Short name (first column of `detect_study.csv`).
    pub name: String,
    /// Tip-mass trajectory.
    pub mass: MassSpec,
    /// Gust `(H [m], amplitude [m/s])`, starting at [`StudyOptions::t_gust_s`], if any.
    pub gust: Option<(f64, f64)>,
    /// Sensor noise, if any.
    pub noise: Option<SensorNoise>,
    /// Simulated time [s].
    pub duration_s: f64,
}

/// Options of the study beyond the paper.
#[derive(Clone, Debug, PartialEq)]
pub struct StudyOptions {
    /// The run settings shared with Fig. 10.
    pub detect: DetectOptions,
    /// Gust start for conditions with a gust [s] (default 5 s: inside the switching transient).
    pub t_gust_s: f64,
    /// Conditions; empty means [`default_conditions`].
    pub conditions: Vec<StudyCondition>,
}

impl Default for StudyOptions {
    fn default() -> Self {
        StudyOptions {
            detect: DetectOptions::default(),
            t_gust_s: 5.0,
            conditions: Vec::new(),
        }
    }
}

/// The default study: every design case (reference), the constant intermediate masses 375 g and
/// 225 g (half-way between design cases), a fuel-burn ramp 450 g -> 150 g over 60 s from t = 5 s
/// (80 s run), a 1 m/s, H = 8 m gust at [`StudyOptions::t_gust_s`] on every design case and on 375 g,
/// [`SensorNoise::typical`] noise (seeds 1, 2, 3, ...) on every design case and on 375 g, and the same
/// noise at 1/10 and 1/100 of that level on every design case.
pub fn default_conditions(bundle: &Bundle, opts: &DetectOptions) -> Vec<StudyCondition> {
    let d = opts.duration_s;
    let cond = |name: String, mass: MassSpec, gust, noise, duration_s| StudyCondition {
        name,
        mass,
        gust,
        noise,
        duration_s,
    };
    let mut v = Vec::new();
    for c in &bundle.cases {
        v.push(cond(
            format!("constant {}", c.label),
            MassSpec::constant(c.tip_mass_kg),
            None,
            None,
            d,
        ));
    }
    let (lo, hi) = bundle.grid_range_kg();
    for kg in [0.375, 0.225] {
        if kg >= lo && kg <= hi {
            v.push(cond(
                format!("intermediate {}", crate::scenario::mass_label(kg)),
                MassSpec::constant(kg),
                None,
                None,
                d,
            ));
        }
    }
    let heavy = bundle
        .cases
        .iter()
        .map(|c| c.tip_mass_kg)
        .fold(f64::NEG_INFINITY, f64::max);
    let light = bundle
        .cases
        .iter()
        .map(|c| c.tip_mass_kg)
        .fold(f64::INFINITY, f64::min);
    v.push(cond(
        format!(
            "ramp {}..{} over 60 s",
            crate::scenario::mass_label(heavy),
            crate::scenario::mass_label(light)
        ),
        MassSpec {
            from_kg: heavy,
            to_kg: light,
            t_start_s: 5.0,
            duration_s: 60.0,
        },
        None,
        None,
        80.0,
    ));
    for c in &bundle.cases {
        v.push(cond(
            format!("gust {}", c.label),
            MassSpec::constant(c.tip_mass_kg),
            Some((8.0, 1.0)),
            None,
            d,
        ));
    }
    if 0.375 >= lo && 0.375 <= hi {
        v.push(cond(
            "gust 375g".into(),
            MassSpec::constant(0.375),
            Some((8.0, 1.0)),
            None,
            d,
        ));
    }
    let mut seed = 1;
    for c in &bundle.cases {
        v.push(cond(
            format!("noise {}", c.label),
            MassSpec::constant(c.tip_mass_kg),
            None,
            Some(SensorNoise::typical(seed)),
            d,
        ));
        seed += 1;
    }
    if 0.375 >= lo && 0.375 <= hi {
        v.push(cond(
            "noise 375g".into(),
            MassSpec::constant(0.375),
            None,
            Some(SensorNoise::typical(seed)),
            d,
        ));
        seed += 1;
    }
    // Where does detection stop working? The same noise at 1/10 and 1/100 of the level.
    for factor in [0.1f64, 0.01] {
        for c in &bundle.cases {
            v.push(cond(
                format!("noise/{} {}", (1.0 / factor).round(), c.label),
                MassSpec::constant(c.tip_mass_kg),
                None,
                Some(SensorNoise::typical(seed).scaled(factor)),
                d,
            ));
            seed += 1;
        }
    }
    v
}

/// One row of `detect_study.csv`.
#[derive(Clone, Debug, PartialEq)]
pub struct StudyRow {
    /// The condition.
    pub condition: StudyCondition,
    /// Mass trajectory label (e.g. `375g`, `ramp:450g..150g@60s+5s`).
    pub mass_label: String,
    /// Detection figures of merit.
    pub metrics: DetectionMetrics,
    /// Switching indices at the end [-].
    pub s_end: Vec<f64>,
    /// Root-mean-square residual of each filter after the excitation [-].
    pub r_rms: Vec<f64>,
}

/// Runs the study: every condition through the engine (open loop, f64), noise by superposition
/// (module documentation), one row per condition in order. Also returns the histories.
pub fn detection_study(
    bundle: &Bundle,
    opts: &StudyOptions,
) -> Result<(Vec<StudyRow>, Vec<DetectionHistory>), DetectError> {
    let b = with_params(bundle, &opts.detect)?;
    let conditions = if opts.conditions.is_empty() {
        default_conditions(&b, &opts.detect)
    } else {
        opts.conditions.clone()
    };
    let d = &opts.detect;
    let case_kg = b.case_masses_kg();
    let mut hist = simulate_conditions(&b, &conditions, opts)?;
    let n_meas = MdfOptions::default().signals.measured.len();
    let mut rows = Vec::with_capacity(conditions.len());
    let mut histories = Vec::with_capacity(conditions.len());
    for (k, c) in conditions.iter().enumerate() {
        let mut h = hist[k].take().ok_or_else(|| {
            DetectError::Bundle(format!("condition '{}' was not simulated", c.name))
        })?;
        if let Some(noise) = &c.noise {
            superpose_noise(&b, &mut h, c, noise, n_meas, d)?;
        }
        rows.push(study_row(c, &h, &case_kg, &b, d));
        histories.push(history_of(&h, c.name.clone(), d.history_every));
    }
    Ok((rows, histories))
}

/// Every condition through the engine (open loop, f64): one batch per duration. The histories in
/// condition order.
fn simulate_conditions(
    b: &Bundle,
    conditions: &[StudyCondition],
    opts: &StudyOptions,
) -> Result<Vec<Option<RunHistory>>, DetectError> {
    let d = &opts.detect;
    // Group by duration: one batch each (the gust start is common).
    let mut durations: Vec<f64> = Vec::new();
    for c in conditions {
        if !(c.duration_s.is_finite() && c.duration_s > d.exc_t_s.max(opts.t_gust_s)) {
            return Err(DetectError::BadOption {
                field: "conditions.duration_s",
                reason: format!(
                    "condition '{}': {} s must exceed the excitation and gust start times",
                    c.name, c.duration_s
                ),
            });
        }
        if !durations.iter().any(|x| (x - c.duration_s).abs() < 1e-12) {
            durations.push(c.duration_s);
        }
    }
    let mut hist: Vec<Option<RunHistory>> = vec![None; conditions.len()];
    for &dur in &durations {
        let idx: Vec<usize> = (0..conditions.len())
            .filter(|&k| (conditions[k].duration_s - dur).abs() < 1e-12)
            .collect();
        let runs: Vec<RunSpec> = idx
            .iter()
            .map(|&k| {
                let c = &conditions[k];
                let (h, a) = c.gust.unwrap_or((10.0, 0.0));
                RunSpec {
                    hgust_m: h,
                    amplitude_mps: a,
                    mass: c.mass,
                    mode: RunMode::OpenLoop,
                    env: Default::default(),
                }
            })
            .collect();
        let sim = SimSettings {
            dt_s: d.dt_s,
            duration_s: dur,
            t_gust_s: opts.t_gust_s,
            exc_u_ail_rad: d.exc_u_ail_rad,
            exc_t_s: d.exc_t_s,
            exc_period_s: 0.0,
            defl_limit_rad: None,
            rate_limit_rad_s: None,
            noise: Default::default(),
        };
        for (h, &k) in run_histories(b, &runs, &sim, d.threads)?
            .into_iter()
            .zip(&idx)
        {
            hist[k] = Some(h);
        }
    }
    Ok(hist)
}

/// The row of condition `c` from its (noisy where asked) history `h`: metrics, final switching
/// indices, residual RMS after the excitation.
fn study_row(
    c: &StudyCondition,
    h: &RunHistory,
    case_kg: &[f64],
    b: &Bundle,
    d: &DetectOptions,
) -> StudyRow {
    let dh = history_of(h, c.name.clone(), 1);
    let m = metrics(&dh, case_kg, b.switching.initial_case, d.exc_t_s);
    let last = dh.t_s.len().saturating_sub(1);
    let after: Vec<usize> = (0..dh.t_s.len())
        .filter(|&q| dh.t_s[q] >= d.exc_t_s)
        .collect();
    let r_rms =
        dh.r.iter()
            .map(|r| {
                (after.iter().map(|&q| r[q] * r[q]).sum::<f64>() / after.len().max(1) as f64).sqrt()
            })
            .collect();
    StudyRow {
        condition: c.clone(),
        mass_label: c.mass.label(),
        metrics: m,
        s_end: dh.s.iter().map(|s| s[last]).collect(),
        r_rms,
    }
}
