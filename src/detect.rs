//! The model-detection study: the gap matrix `||R_ij||_inf` (paper Fig. 9, Eq. 17 and 23), the
//! detection time histories of residuals, evaluated residuals and switching indices (paper Fig. 10,
//! Eq. 16 and 19-22), and conditions beyond the paper (intermediate masses, a fuel-burn ramp, a gust
//! during detection, seeded sensor noise). No I/O: [`crate::detect_report`] writes the files.
//!
//! Time histories come from the engine ([`crate::engine::build_batch`] and the CPU backend in f64),
//! run in the open-loop controller mode: the MDFs, evaluators and switching run in every mode, and
//! without GLA feedback the detection is studied on its own (the paper's Fig. 10 set-up: constant
//! plant, 1 deg `u_ail` step at 1 s, evaluators alpha = 2, beta = 3, lambda = 0.2 1/s, switching
//! low-pass omega_0 = 1 rad/s, zeta = 1, initialised to case 1).
//!
//! **Sensor noise** is not an engine feature yet. Because the runs are open loop, the residual is
//! linear in the measurements and the noise does not feed back into the plant, so a noisy run is
//! exactly the engine's noise-free residual plus each filter's response to the noise alone
//! (superposition); the evaluator and switching (Eq. 19-22) are then re-run here with the engine's own
//! exact discretisation ([`evaluate`], checked against the engine's histories in the tests). With GLA
//! feedback (mmac mode) this superposition would not hold: that needs noise inside the engine.

// Index loops over per-case series read like Eq. 19-22.
#![allow(clippy::needless_range_loop)]

use crate::bundle::{Bundle, EvaluatorParams, SwitchingParams, System};
use crate::engine::batch::mode;
use crate::engine::{
    build_batch, CpuBackend, EngineError, MassSpec, RunHistory, RunSpec, SimSettings,
};
use crate::lti::discretize::{zoh_matrices, Hold};
use crate::lti::{Continuous, Discrete, Mat, StateSpace};
use crate::synth::mdf::{
    frequency_grid, gain, internal_form, io_scaling, synthesize_mdfs, MdfError, MdfOptions,
    MdfSynthesis, SampledModel,
};
use crate::trajectory::nearest_case;

/// Errors of the detection study; messages name the case, condition or option.
#[derive(Debug, thiserror::Error)]
pub enum DetectError {
    /// The bundle cannot be studied as asked.
    #[error("{0}")]
    Bundle(String),
    /// An option out of range.
    #[error("detection option {field}: {reason}")]
    BadOption {
        /// The field.
        field: &'static str,
        /// What is wrong.
        reason: String,
    },
    /// MDF synthesis or analysis failed.
    #[error(transparent)]
    Mdf(#[from] MdfError),
    /// The engine refused the runs.
    #[error("engine: {0}")]
    Engine(#[from] EngineError),
}

// ---------------------------------------------------------------------------------------------
// Gap matrix (paper Fig. 9)
// ---------------------------------------------------------------------------------------------

/// `||R_ij||_inf` for filters i (rows) and plants j (columns): paper Fig. 9.
#[derive(Clone, Debug, PartialEq)]
pub struct GapMatrix {
    /// Filter labels (e.g. `450g`).
    pub filter_labels: Vec<String>,
    /// Tip mass the filter was designed for [kg].
    pub filter_mass_kg: Vec<f64>,
    /// Plant labels.
    pub plant_labels: Vec<String>,
    /// Tip mass of each plant [kg].
    pub plant_mass_kg: Vec<f64>,
    /// `hinf[i][j] = ||R_ij||_inf` [residual per normalised input] (normalisation of
    /// [`crate::synth::mdf`]).
    pub hinf: Vec<Vec<f64>>,
    /// Whether each entry is an exact H-infinity norm (stable internal form) or a frequency-grid peak.
    pub exact: Vec<Vec<bool>>,
    /// States of each filter.
    pub filter_orders: Vec<usize>,
}

impl GapMatrix {
    /// Largest relative asymmetry `|g_ij - g_ji| / max(g_ij, g_ji)` over the off-diagonal pairs whose
    /// filter and plant masses match (Eq. 23); `None` if no such pair.
    pub fn max_asymmetry(&self) -> Option<f64> {
        let mut worst: Option<f64> = None;
        for (i, mi) in self.filter_mass_kg.iter().enumerate() {
            for (j, mj) in self.filter_mass_kg.iter().enumerate() {
                if i == j {
                    continue;
                }
                let (Some(ci), Some(cj)) = (self.plant_col(*mj), self.plant_col(*mi)) else {
                    continue;
                };
                let (a, b) = (self.hinf[i][ci], self.hinf[j][cj]);
                let v = (a - b).abs() / a.max(b);
                worst = Some(worst.map_or(v, |w: f64| w.max(v)));
            }
        }
        worst
    }

    /// Largest `g_ii / min_{j != i} g_ij` over the filters whose mass is also a plant column: the
    /// diagonal relative to the smallest gap (numerical zero expected).
    pub fn max_diagonal_ratio(&self) -> Option<f64> {
        let mut worst: Option<f64> = None;
        for (i, mi) in self.filter_mass_kg.iter().enumerate() {
            let Some(c) = self.plant_col(*mi) else {
                continue;
            };
            let min_off = (0..self.plant_mass_kg.len())
                .filter(|&j| j != c)
                .map(|j| self.hinf[i][j])
                .fold(f64::INFINITY, f64::min);
            let v = self.hinf[i][c] / min_off;
            worst = Some(worst.map_or(v, |w: f64| w.max(v)));
        }
        worst
    }

    fn plant_col(&self, kg: f64) -> Option<usize> {
        self.plant_mass_kg
            .iter()
            .position(|m| (m - kg).abs() <= crate::bundle::MASS_TOLERANCE_KG)
    }
}

/// The MDF of a bundle case as a discrete system at sample time `dt` [s] (a continuous MDF is
/// discretised by ZOH, as the engine does).
fn case_filter(bundle: &Bundle, i: usize, dt: f64) -> Result<StateSpace<Discrete>, DetectError> {
    let case = &bundle.cases[i];
    match &case.mdf {
        Some(System::Discrete(q)) => Ok(q.clone()),
        Some(System::Continuous(q)) => q
            .c2d(dt, Hold::Zoh)
            .map_err(|e| DetectError::Bundle(format!("cases[{i}].mdf: discretising: {e}"))),
        None => Err(DetectError::Bundle(format!(
            "case {} ('{}') has no model detection filter: run `sweep synth` first",
            i + 1,
            case.label
        ))),
    }
}

/// Gap matrix of given filters on given plants (Eq. 17), with the input normalisation of the
/// synthesis computed from `scaling_plants` (the models the filters were designed on).
pub fn gap_matrix(
    filters: &[(String, f64, StateSpace<Discrete>)],
    plants: &[(String, f64, StateSpace<Continuous>)],
    scaling_plants: &[StateSpace<Continuous>],
    opts: &MdfOptions,
) -> Result<GapMatrix, DetectError> {
    let dt = filters
        .first()
        .map(|f| f.2.time().dt)
        .ok_or_else(|| DetectError::Bundle("gap matrix of no filters".into()))?;
    let grid = frequency_grid(dt, opts.grid_points);
    let scaling: Vec<SampledModel> = scaling_plants
        .iter()
        .enumerate()
        .map(|(j, p)| SampledModel::new(p, &opts.signals, dt, j))
        .collect::<Result<_, _>>()?;
    let (_, us) = io_scaling(&scaling, &grid)?;
    let weights: Vec<StateSpace<Discrete>> = plants
        .iter()
        .enumerate()
        .map(|(j, (_, _, p))| {
            SampledModel::new(p, &opts.signals, dt, j).and_then(|m| m.weight(&us))
        })
        .collect::<Result<_, _>>()?;
    let mut hinf = Vec::with_capacity(filters.len());
    let mut exact = Vec::with_capacity(filters.len());
    for (_, _, q) in filters {
        if (q.time().dt - dt).abs() > 1e-12 * dt {
            return Err(DetectError::Bundle(format!(
                "filters have different sample times ({} s and {dt} s)",
                q.time().dt
            )));
        }
        let mut row = Vec::with_capacity(plants.len());
        let mut ex = Vec::with_capacity(plants.len());
        for v in &weights {
            let (g, e) = gain(&internal_form(q, v)?, &grid, opts.hinf_rel_tol);
            row.push(g);
            ex.push(e);
        }
        hinf.push(row);
        exact.push(ex);
    }
    Ok(GapMatrix {
        filter_labels: filters.iter().map(|f| f.0.clone()).collect(),
        filter_mass_kg: filters.iter().map(|f| f.1).collect(),
        plant_labels: plants.iter().map(|p| p.0.clone()).collect(),
        plant_mass_kg: plants.iter().map(|p| p.1).collect(),
        hinf,
        exact,
        filter_orders: filters.iter().map(|f| f.2.n_states()).collect(),
    })
}

/// Fig. 9 for a bundle's design cases: its MDFs on its case plants.
pub fn bundle_gap_matrix(bundle: &Bundle, opts: &MdfOptions) -> Result<GapMatrix, DetectError> {
    let filters = (0..bundle.cases.len())
        .map(|i| {
            Ok((
                bundle.cases[i].label.clone(),
                bundle.cases[i].tip_mass_kg,
                case_filter(bundle, i, opts.filter_dt_s)?,
            ))
        })
        .collect::<Result<Vec<_>, DetectError>>()?;
    let plants: Vec<_> = bundle
        .cases
        .iter()
        .map(|c| (c.label.clone(), c.tip_mass_kg, c.plant.clone()))
        .collect();
    let scaling: Vec<_> = bundle.cases.iter().map(|c| c.plant.clone()).collect();
    gap_matrix(&filters, &plants, &scaling, opts)
}

/// The grid masses of a bundle between its lightest and heaviest design case (inclusive) [kg]:
/// the default denser grid of the gap study.
pub fn design_range_grid(bundle: &Bundle) -> Vec<f64> {
    let lo = bundle
        .cases
        .iter()
        .map(|c| c.tip_mass_kg)
        .fold(f64::INFINITY, f64::min);
    let hi = bundle
        .cases
        .iter()
        .map(|c| c.tip_mass_kg)
        .fold(f64::NEG_INFINITY, f64::max);
    bundle
        .mass_grid
        .iter()
        .map(|g| g.tip_mass_kg)
        .filter(|m| {
            *m >= lo - crate::bundle::MASS_TOLERANCE_KG
                && *m <= hi + crate::bundle::MASS_TOLERANCE_KG
        })
        .collect()
}

/// Fig. 9 on a denser mass grid: one filter synthesised (same options) for each grid plant of the
/// bundle at `masses_kg`, evaluated on every one of those plants. Returns the matrix and the synthesis.
pub fn grid_gap_matrix(
    bundle: &Bundle,
    masses_kg: &[f64],
    opts: &MdfOptions,
) -> Result<(GapMatrix, MdfSynthesis), DetectError> {
    let mut plants = Vec::with_capacity(masses_kg.len());
    for &m in masses_kg {
        let g = bundle
            .mass_grid
            .iter()
            .find(|g| (g.tip_mass_kg - m).abs() <= crate::bundle::MASS_TOLERANCE_KG)
            .ok_or_else(|| {
                DetectError::Bundle(format!("the bundle's mass grid has no plant at {m} kg"))
            })?;
        plants.push((crate::scenario::mass_label(m), m, g.plant.clone()));
    }
    let models: Vec<_> = plants.iter().map(|p| p.2.clone()).collect();
    let syn = synthesize_mdfs(&models, opts)?;
    let gap = GapMatrix {
        filter_labels: plants.iter().map(|p| p.0.clone()).collect(),
        filter_mass_kg: masses_kg.to_vec(),
        plant_labels: plants.iter().map(|p| p.0.clone()).collect(),
        plant_mass_kg: masses_kg.to_vec(),
        hinf: syn.gap.clone(),
        exact: vec![vec![true; masses_kg.len()]; masses_kg.len()],
        filter_orders: syn.designs.iter().map(|d| d.filter.n_states()).collect(),
    };
    Ok((gap, syn))
}

// ---------------------------------------------------------------------------------------------
// Time histories (paper Fig. 10) and the study
// ---------------------------------------------------------------------------------------------

/// Options of the time-domain detection runs. Defaults: the paper's Fig. 10 set-up.
#[derive(Clone, Debug, PartialEq)]
pub struct DetectOptions {
    /// Simulation step [s] (default 0.002).
    pub dt_s: f64,
    /// Simulated time of constant-mass runs [s] (default 20).
    pub duration_s: f64,
    /// Detection excitation: `u_ail` step amplitude [rad] (paper: 1 deg).
    pub exc_u_ail_rad: f64,
    /// Step time [s] (paper: 1 s).
    pub exc_t_s: f64,
    /// Evaluator parameters (Eq. 19-20; paper alpha = 2, beta = 3, lambda = 0.2 1/s).
    pub evaluator: EvaluatorParams,
    /// Switching parameters (Eq. 21-22; paper omega_0 = 1 rad/s, zeta = 1, initial case 1).
    pub switching: SwitchingParams,
    /// CPU threads (default 1: results do not depend on it).
    pub threads: usize,
    /// Keep every k-th step in the returned histories (default 1: all).
    pub history_every: usize,
}

impl Default for DetectOptions {
    fn default() -> Self {
        DetectOptions {
            dt_s: 0.002,
            duration_s: 20.0,
            exc_u_ail_rad: 1f64.to_radians(),
            exc_t_s: 1.0,
            evaluator: EvaluatorParams::default(),
            switching: SwitchingParams::default(),
            threads: 1,
            history_every: 1,
        }
    }
}

impl DetectOptions {
    /// Checks the fields; errors name them.
    pub fn validate(&self) -> Result<(), DetectError> {
        let bad = |field, reason: String| Err(DetectError::BadOption { field, reason });
        if !(self.dt_s.is_finite() && self.dt_s > 0.0) {
            return bad("dt_s", format!("must be positive, got {}", self.dt_s));
        }
        if !(self.duration_s.is_finite() && self.duration_s > self.exc_t_s) {
            return bad(
                "duration_s",
                format!(
                    "must exceed the excitation time {} s, got {}",
                    self.exc_t_s, self.duration_s
                ),
            );
        }
        if !(self.exc_u_ail_rad.is_finite() && self.exc_t_s.is_finite() && self.exc_t_s >= 0.0) {
            return bad(
                "exc_t_s",
                "excitation must be finite with a non-negative time".into(),
            );
        }
        if self.history_every == 0 {
            return bad("history_every", "must be at least 1".into());
        }
        let e = &self.evaluator;
        if !(e.alpha >= 0.0
            && e.beta > 0.0
            && e.lambda_per_s > 0.0
            && e.alpha.is_finite()
            && e.beta.is_finite()
            && e.lambda_per_s.is_finite())
        {
            return bad(
                "evaluator",
                format!("need alpha >= 0, beta > 0, lambda > 0 (Eq. 19), got {e:?}"),
            );
        }
        let s = &self.switching;
        if !(s.omega0_rad_s > 0.0
            && s.zeta > 0.0
            && s.omega0_rad_s.is_finite()
            && s.zeta.is_finite())
        {
            return bad(
                "switching",
                format!("need omega0 > 0 and zeta > 0, got {s:?}"),
            );
        }
        Ok(())
    }
}

/// Residuals, evaluated residuals and switching indices of one run (Fig. 10 panel).
#[derive(Clone, Debug, PartialEq)]
pub struct DetectionHistory {
    /// What was simulated (e.g. `case 2 (300g)`).
    pub name: String,
    /// Time [s].
    pub t_s: Vec<f64>,
    /// Tip mass of the plant [kg].
    pub tip_mass_kg: Vec<f64>,
    /// `r[i][k]`: residual of filter i [-].
    pub r: Vec<Vec<f64>>,
    /// `r_e[i][k]`: evaluated residual (Eq. 19-20) [-].
    pub r_e: Vec<Vec<f64>>,
    /// `s[i][k]`: switching index (Eq. 21) [-].
    pub s: Vec<Vec<f64>>,
}

/// Detection figures of merit of one history.
#[derive(Clone, Debug, PartialEq)]
pub struct DetectionMetrics {
    /// Case with the largest switching index at the end (0-based).
    pub winner_end: usize,
    /// Design case nearest to the tip mass at the end (0-based).
    pub expected_end: usize,
    /// First time the switching index of `expected_end` reaches 0.9 [s], if it does.
    pub t90_s: Option<f64>,
    /// Time of the last change of the selection `s*` (Eq. 22) [s], if it ever changes.
    pub last_switch_s: Option<f64>,
    /// Number of changes of `s*` (chattering measure).
    pub n_switches: usize,
    /// Fraction of the time after the excitation in which `s*` is the design case nearest to the
    /// current tip mass [-].
    pub frac_correct: f64,
    /// Mean delay of `s*` behind the changes of the nearest design case (mass ramps) [s]; `None` if
    /// the nearest case never changes after the excitation, NaN if `s*` never catches up.
    pub mean_lag_s: Option<f64>,
}

/// The selection `s*` of Eq. 22 at every step from evaluated residuals, as the engine forms it
/// (smallest `r_e`; ties keep the previous choice; starts at `initial`).
pub fn selections(r_e: &[Vec<f64>], initial: usize) -> Vec<usize> {
    let n = r_e.first().map_or(0, Vec::len);
    let mut best = initial;
    let mut out = Vec::with_capacity(n);
    for k in 0..n {
        let mut b = best;
        for (i, re) in r_e.iter().enumerate() {
            if re[k] < r_e[b][k] {
                b = i;
            }
        }
        best = b;
        out.push(b);
    }
    out
}

/// Figures of merit of a history (see [`DetectionMetrics`]); `case_kg` are the design-case masses,
/// `exc_t_s` the excitation time [s].
pub fn metrics(
    h: &DetectionHistory,
    case_kg: &[f64],
    initial: usize,
    exc_t_s: f64,
) -> DetectionMetrics {
    let n = h.t_s.len();
    let sel = selections(&h.r_e, initial);
    let nc = h.s.len();
    let last = n.saturating_sub(1);
    let winner_end = (0..nc)
        .max_by(|&a, &b| h.s[a][last].total_cmp(&h.s[b][last]))
        .unwrap_or(0);
    let expected: Vec<usize> = h
        .tip_mass_kg
        .iter()
        .map(|&m| nearest_case(m, case_kg))
        .collect();
    let expected_end = expected.get(last).copied().unwrap_or(0);
    let t90_s = (0..n)
        .find(|&k| h.s[expected_end][k] >= 0.9)
        .map(|k| h.t_s[k]);
    let mut n_switches = 0;
    let mut last_switch_s = None;
    for k in 1..n {
        if sel[k] != sel[k - 1] {
            n_switches += 1;
            last_switch_s = Some(h.t_s[k]);
        }
    }
    let after: Vec<usize> = (0..n).filter(|&k| h.t_s[k] >= exc_t_s).collect();
    let frac_correct = if after.is_empty() {
        0.0
    } else {
        after.iter().filter(|&&k| sel[k] == expected[k]).count() as f64 / after.len() as f64
    };
    let mut lags = Vec::new();
    for k in 1..n {
        if expected[k] != expected[k - 1] && h.t_s[k] >= exc_t_s {
            let lag = (k..n)
                .find(|&q| sel[q] == expected[k])
                .map_or(f64::NAN, |q| h.t_s[q] - h.t_s[k]);
            lags.push(lag);
        }
    }
    let mean_lag_s = (!lags.is_empty()).then(|| lags.iter().sum::<f64>() / lags.len() as f64);
    DetectionMetrics {
        winner_end,
        expected_end,
        t90_s,
        last_switch_s,
        n_switches,
        frac_correct,
        mean_lag_s,
    }
}

/// A bundle with the detection options' evaluator and switching.
fn with_params(bundle: &Bundle, opts: &DetectOptions) -> Result<Bundle, DetectError> {
    opts.validate()?;
    if !bundle.has_mdfs() {
        return Err(DetectError::Bundle(
            "the bundle has no model detection filters: run `sweep synth` first".into(),
        ));
    }
    if opts.switching.initial_case >= bundle.cases.len() {
        return Err(DetectError::BadOption {
            field: "switching.initial_case",
            reason: format!(
                "case {} does not exist (the bundle has {})",
                opts.switching.initial_case + 1,
                bundle.cases.len()
            ),
        });
    }
    let mut b = bundle.clone();
    b.evaluator = opts.evaluator;
    b.switching = opts.switching;
    Ok(b)
}

fn history_of(h: &RunHistory, name: String, every: usize) -> DetectionHistory {
    let pick = |v: &[f64]| v.iter().step_by(every).copied().collect::<Vec<_>>();
    DetectionHistory {
        name,
        t_s: pick(&h.t_s),
        tip_mass_kg: pick(&h.tip_mass_kg),
        r: h.r.iter().map(|v| pick(v)).collect(),
        r_e: h.r_e.iter().map(|v| pick(v)).collect(),
        s: h.s.iter().map(|v| pick(v)).collect(),
    }
}

/// One engine batch of open-loop runs with histories of all of them.
fn run_histories(
    bundle: &Bundle,
    runs: &[RunSpec],
    sim: &SimSettings,
    threads: usize,
) -> Result<Vec<RunHistory>, DetectError> {
    let batch = build_batch(bundle, runs, sim)?;
    let cpu = CpuBackend {
        threads: threads.max(1),
        ..CpuBackend::default()
    };
    let all: Vec<usize> = (0..runs.len()).collect();
    Ok(cpu.simulate::<f64>(&batch, &all)?.histories)
}

/// Paper Fig. 10: for each design case, the constant plant of that case under the `u_ail` step,
/// with the evaluator and switching of `opts`. One history per case, in case order.
pub fn fig10_histories(
    bundle: &Bundle,
    opts: &DetectOptions,
) -> Result<Vec<DetectionHistory>, DetectError> {
    let b = with_params(bundle, opts)?;
    let runs: Vec<RunSpec> = b
        .cases
        .iter()
        .map(|c| RunSpec {
            hgust_m: 10.0,
            amplitude_mps: 0.0,
            mass: MassSpec::constant(c.tip_mass_kg),
            mode: mode::OPEN_LOOP,
            fixed_case: 0,
        })
        .collect();
    let sim = SimSettings {
        dt_s: opts.dt_s,
        duration_s: opts.duration_s,
        t_gust_s: 0.0,
        exc_u_ail_rad: opts.exc_u_ail_rad,
        exc_t_s: opts.exc_t_s,
        defl_limit_rad: None,
        rate_limit_rad_s: None,
    };
    let hs = run_histories(&b, &runs, &sim, opts.threads)?;
    Ok(hs
        .iter()
        .enumerate()
        .map(|(i, h)| {
            history_of(
                h,
                format!("case {} ({})", i + 1, b.cases[i].label),
                opts.history_every,
            )
        })
        .collect())
}

/// Seeded white Gaussian sensor noise on the measured outputs.
#[derive(Clone, Debug, PartialEq)]
pub struct SensorNoise {
    /// Standard deviation per measured output, in the MDF input order (theta [rad], q [rad/s],
    /// v_ias [m/s], alpha [rad], az_fu, az_wtl, az_wtr [m/s^2]), per simulation sample.
    pub std: Vec<f64>,
    /// PRNG seed.
    pub seed: u64,
}

impl SensorNoise {
    /// Assumed small-UAV sensor quality, per 500 Hz sample: AHRS pitch 1e-3 rad, gyro 3e-3 rad/s, air
    /// speed 0.1 m/s, vane 2e-3 rad, accelerometers 0.02 m/s^2 (order of magnitude of MEMS IMU and
    /// air-data noise; an assumption, not a datasheet value).
    pub fn typical(seed: u64) -> Self {
        SensorNoise {
            std: vec![1e-3, 3e-3, 0.1, 2e-3, 0.02, 0.02, 0.02],
            seed,
        }
    }
    /// The same noise with every standard deviation multiplied by `factor`.
    pub fn scaled(mut self, factor: f64) -> Self {
        self.std.iter_mut().for_each(|s| *s *= factor);
        self
    }
    /// Label for result files.
    pub fn label(&self) -> String {
        format!("white std={:?} seed={}", self.std, self.seed)
    }
}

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

use crate::rng::SplitMix;

/// The residual of one MDF driven by measurement noise alone (commands zero), at the engine's rate
/// handling: the filter updates every `every` steps and its output is held in between.
fn noise_residual(
    q: &StateSpace<Discrete>,
    n_measured: usize,
    noise: &[Vec<f64>],
    every: usize,
) -> Vec<f64> {
    let steps = noise.first().map_or(0, Vec::len);
    let mut x = nalgebra::DVector::<f64>::zeros(q.n_states());
    let mut inp = nalgebra::DVector::<f64>::zeros(q.n_inputs());
    let mut out = Vec::with_capacity(steps);
    let mut r = 0.0;
    for k in 0..steps {
        if k % every == 0 {
            for (o, series) in noise.iter().enumerate().take(n_measured) {
                inp[o] = series[k];
            }
            r = (q.c() * &x + q.d() * &inp)[0];
            x = q.a() * &x + q.b() * &inp;
        }
        out.push(r);
    }
    out
}

/// Re-runs the evaluator (Eq. 19-20) and switching (Eq. 21-22) on residual histories `r[i][k]`,
/// with the engine's exact discretisation at `dt` [s]: `x_e[k+1] = e^{-lambda dt} x_e + (1 -
/// e^{-lambda dt}) / lambda r^2`, `r_e = beta x_e + alpha r^2`; `s*` = argmin `r_e` (ties keep the
/// previous choice); `s_i` the ZOH-exact second-order low-pass of `s*_i`, initialised at the steady
/// state of the initial case. Returns `(r_e, s)`.
pub fn evaluate(
    r: &[Vec<f64>],
    dt: f64,
    ev: &EvaluatorParams,
    sw: &SwitchingParams,
) -> (Vec<Vec<f64>>, Vec<Vec<f64>>) {
    let nc = r.len();
    let steps = r.first().map_or(0, Vec::len);
    let decay = (-ev.lambda_per_s * dt).exp();
    let gain = if ev.lambda_per_s > 0.0 {
        (1.0 - decay) / ev.lambda_per_s
    } else {
        dt
    };
    let (w0, z) = (sw.omega0_rad_s, sw.zeta);
    let a = nalgebra::dmatrix![0.0, 1.0; -w0 * w0, -2.0 * z * w0];
    let b = nalgebra::dmatrix![0.0; w0 * w0];
    let (phi, g) = zoh_matrices(&a, &b, dt);
    let x1 = (Mat::identity(2, 2) - &phi)
        .try_inverse()
        .map(|m| m * &g)
        .unwrap_or_else(|| Mat::zeros(2, 1));
    let ic = sw.initial_case.min(nc.saturating_sub(1));
    let mut x_e = vec![0.0; nc];
    let mut sw_x = vec![[0.0f64; 2]; nc];
    let mut s_now = vec![0.0; nc];
    if nc > 0 {
        sw_x[ic] = [x1[(0, 0)], x1[(1, 0)]];
        s_now[ic] = 1.0;
    }
    let mut best = ic;
    let mut re_out = vec![Vec::with_capacity(steps); nc];
    let mut s_out = vec![Vec::with_capacity(steps); nc];
    let mut re_now = vec![0.0; nc];
    for k in 0..steps {
        for i in 0..nc {
            let r2 = r[i][k] * r[i][k];
            re_now[i] = ev.beta * x_e[i] + ev.alpha * r2;
            x_e[i] = decay * x_e[i] + gain * r2;
        }
        let mut bsel = best;
        for i in 0..nc {
            if re_now[i] < re_now[bsel] {
                bsel = i;
            }
        }
        best = bsel;
        for i in 0..nc {
            let star = if i == bsel { 1.0 } else { 0.0 };
            let [a0, a1] = sw_x[i];
            s_now[i] = a0;
            sw_x[i] = [
                phi[(0, 0)] * a0 + phi[(0, 1)] * a1 + g[(0, 0)] * star,
                phi[(1, 0)] * a0 + phi[(1, 1)] * a1 + g[(1, 0)] * star,
            ];
            re_out[i].push(re_now[i]);
            s_out[i].push(s_now[i]);
        }
    }
    (re_out, s_out)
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
    // Group by duration: one batch each (the gust start is common).
    let mut durations: Vec<f64> = Vec::new();
    for c in &conditions {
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
                    mode: mode::OPEN_LOOP,
                    fixed_case: 0,
                }
            })
            .collect();
        let sim = SimSettings {
            dt_s: d.dt_s,
            duration_s: dur,
            t_gust_s: opts.t_gust_s,
            exc_u_ail_rad: d.exc_u_ail_rad,
            exc_t_s: d.exc_t_s,
            defl_limit_rad: None,
            rate_limit_rad_s: None,
        };
        for (h, &k) in run_histories(&b, &runs, &sim, d.threads)?
            .into_iter()
            .zip(&idx)
        {
            hist[k] = Some(h);
        }
    }
    let n_meas = MdfOptions::default().signals.measured.len();
    let mut rows = Vec::with_capacity(conditions.len());
    let mut histories = Vec::with_capacity(conditions.len());
    for (k, c) in conditions.iter().enumerate() {
        let mut h = hist[k].take().ok_or_else(|| {
            DetectError::Bundle(format!("condition '{}' was not simulated", c.name))
        })?;
        if let Some(noise) = &c.noise {
            if noise.std.len() != n_meas || noise.std.iter().any(|s| !(s.is_finite() && *s >= 0.0))
            {
                return Err(DetectError::BadOption {
                    field: "noise.std",
                    reason: format!(
                        "condition '{}': need {n_meas} finite standard deviations >= 0",
                        c.name
                    ),
                });
            }
            let steps = h.t_s.len();
            let mut rng = SplitMix(noise.seed);
            let mut series = vec![Vec::with_capacity(steps); n_meas];
            for _ in 0..steps {
                for (o, s) in noise.std.iter().enumerate() {
                    series[o].push(s * rng.normal());
                }
            }
            for i in 0..b.cases.len() {
                let q = case_filter(&b, i, d.dt_s)?;
                if q.inputs()
                    .iter()
                    .take(n_meas)
                    .map(String::as_str)
                    .ne(MdfOptions::default()
                        .signals
                        .measured
                        .iter()
                        .map(String::as_str))
                {
                    return Err(DetectError::Bundle(format!(
                        "cases[{i}].mdf: sensor noise needs the filter inputs to start with the measured outputs in order"
                    )));
                }
                let every = (q.time().dt / d.dt_s).round().max(1.0) as usize;
                let rn = noise_residual(&q, n_meas, &series, every);
                for (v, n) in h.r[i].iter_mut().zip(rn) {
                    *v += n;
                }
            }
            let (re, s) = evaluate(&h.r, d.dt_s, &b.evaluator, &b.switching);
            h.r_e = re;
            h.s = s;
        }
        let dh = history_of(&h, c.name.clone(), 1);
        let m = metrics(&dh, &case_kg, b.switching.initial_case, d.exc_t_s);
        let last = dh.t_s.len().saturating_sub(1);
        let after: Vec<usize> = (0..dh.t_s.len())
            .filter(|&q| dh.t_s[q] >= d.exc_t_s)
            .collect();
        let r_rms = dh
            .r
            .iter()
            .map(|r| {
                (after.iter().map(|&q| r[q] * r[q]).sum::<f64>() / after.len().max(1) as f64).sqrt()
            })
            .collect();
        rows.push(StudyRow {
            condition: c.clone(),
            mass_label: c.mass.label(),
            metrics: m,
            s_end: dh.s.iter().map(|s| s[last]).collect(),
            r_rms,
        });
        histories.push(history_of(&h, c.name.clone(), d.history_every));
    }
    Ok((rows, histories))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn evaluator_and_switching_closed_forms() {
        // Filter 0 sees r = 1 from the first step, filter 1 sees r = 0: s* = 1 at once.
        let (dt, n) = (0.002, 5001);
        let r = vec![vec![1.0; n], vec![0.0; n]];
        let ev = EvaluatorParams::default();
        let sw = SwitchingParams::default();
        let (re, s) = evaluate(&r, dt, &ev, &sw);
        for k in [0usize, 1, 500, 5000] {
            let t = k as f64 * dt;
            // Eq. 19 with r = 1: x_e(t) = (1 - e^{-lambda t}) / lambda exactly at the samples (the
            // evaluator state update is the exact ZOH of x_e' = -lambda x_e + r^2), so
            // r_e = beta (1 - e^{-lambda t}) / lambda + alpha.
            let want = ev.beta * (1.0 - (-ev.lambda_per_s * t).exp()) / ev.lambda_per_s + ev.alpha;
            assert!((re[0][k] - want).abs() < 1e-12 * want, "r_e at {t} s");
            assert_eq!(re[1][k], 0.0);
            // Eq. 21 with zeta = 1: the unit-step response of w0^2 / (s + w0)^2 is
            // 1 - (1 + w0 t) e^{-w0 t} (exact at the samples for a ZOH step).
            let w0t = sw.omega0_rad_s * t;
            let step = 1.0 - (1.0 + w0t) * (-w0t).exp();
            assert!(
                (s[1][k] - step).abs() < 1e-12,
                "s_2 at {t} s: {} vs {step}",
                s[1][k]
            );
            assert!((s[0][k] - (1.0 - step)).abs() < 1e-12, "s_1 at {t} s");
        }
    }

    #[test]
    fn selection_ties_keep_the_previous_choice() {
        // All zero (no excitation): stays at the initial case; then case 2 becomes smallest; at the
        // last step cases 1 and 3 tie below the previous choice: the scan from the previous choice
        // takes the first strictly smaller one (the engine's rule), case 1.
        let r_e = vec![
            vec![0.0, 0.0, 1.0, 1.0],
            vec![0.0, 0.0, 0.5, 2.0],
            vec![0.0, 0.0, 0.7, 1.0],
        ];
        assert_eq!(selections(&r_e, 2), vec![2, 2, 1, 0]);
        assert_eq!(selections(&r_e, 0), vec![0, 0, 1, 0]);
    }

    #[test]
    fn metrics_of_a_ramp_history() {
        // Cases 450 / 300 / 150 g; mass steps from 450 to 300 g at t = 2 s, s* follows at t = 3 s.
        let t: Vec<f64> = (0..6).map(f64::from).collect();
        let m = vec![0.45, 0.45, 0.30, 0.30, 0.30, 0.30];
        let r_e = vec![
            vec![0.0, 0.0, 0.0, 1.0, 1.0, 1.0],
            vec![1.0, 1.0, 1.0, 0.0, 0.0, 0.0],
            vec![2.0; 6],
        ];
        let s = vec![
            vec![1.0, 1.0, 1.0, 0.5, 0.1, 0.0],
            vec![0.0, 0.0, 0.0, 0.5, 0.95, 1.0],
            vec![0.0; 6],
        ];
        let h = DetectionHistory {
            name: "x".into(),
            t_s: t,
            tip_mass_kg: m,
            r: vec![vec![0.0; 6]; 3],
            r_e,
            s,
        };
        let mm = metrics(&h, &[0.45, 0.30, 0.15], 0, 1.0);
        assert_eq!(mm.winner_end, 1);
        assert_eq!(mm.expected_end, 1);
        assert_eq!(mm.t90_s, Some(4.0));
        assert_eq!(mm.n_switches, 1);
        assert_eq!(mm.last_switch_s, Some(3.0));
        assert_eq!(mm.mean_lag_s, Some(1.0));
        // After t = 1 s: steps 1..5; correct at 1, 3, 4, 5 (step 2 still selects 450 g).
        assert!((mm.frac_correct - 0.8).abs() < 1e-12);
        assert_eq!(
            nearest_case(0.375, &[0.45, 0.30, 0.15]),
            0,
            "ties go to the first case"
        );
        assert_eq!(nearest_case(0.2, &[0.45, 0.30, 0.15]), 2);
    }

    #[test]
    fn noise_residual_is_the_filter_response() {
        // A first-order filter r = x + 2 n, x+ = 0.5 x + n, held over `every` = 2 steps.
        let q = StateSpace::new(
            Mat::from_element(1, 1, 0.5),
            Mat::from_row_slice(1, 2, &[1.0, 0.0]),
            Mat::from_element(1, 1, 1.0),
            Mat::from_row_slice(1, 2, &[2.0, 0.0]),
            Discrete { dt: 0.004 },
        )
        .unwrap();
        let noise = vec![vec![1.0, 5.0, 1.0, 5.0, 0.0, 0.0]];
        let r = noise_residual(&q, 1, &noise, 2);
        // k=0: r = 0 + 2 = 2, x = 1; k=1 held; k=2: r = 1 + 2 = 3, x = 1.5; k=4: r = 1.5, x = 0.75.
        assert_eq!(r, vec![2.0, 2.0, 3.0, 3.0, 1.5, 1.5]);
        // Box-Muller normals from SplitMix64 have unit variance (sample of 20000, 3 sigma ~ 0.03).
        let mut g = SplitMix(42);
        let xs: Vec<f64> = (0..20000).map(|_| g.normal()).collect();
        let mean = xs.iter().sum::<f64>() / xs.len() as f64;
        let var = xs.iter().map(|x| (x - mean) * (x - mean)).sum::<f64>() / xs.len() as f64;
        assert!(
            mean.abs() < 0.03 && (var - 1.0).abs() < 0.03,
            "mean {mean} var {var}"
        );
    }
}
