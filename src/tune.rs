//! Automated tuning of the model detection (issue 14; the paper's open question "it may be useful
//! to tune the parameters in an automated procedure", §V): the residual evaluator (alpha, beta,
//! lambda of Eq. 19-20), the switching low-pass (omega_0, zeta of Eq. 21-22) and a noise-aware
//! normalisation of the residuals are swept on the engine, in closed loop (mmac) with engine-native
//! sensor noise over realisations and the design cases, and scored by the fraction of time the
//! correct case is selected and the number of switches, under the constraint that the noise-free
//! WRBM envelope does not get worse.
//!
//! The normalisation divides each MDF's residual by its rms under the typical sensor noise alone
//! (`noise_gains`, exact: the discrete H2 norm of the filter from the noise-weighted measured
//! inputs), so that the evaluator compares model mismatch in units of each filter's own noise: the
//! exact decoupling filters of the paper differ by orders of magnitude in noise gain, and the one
//! with the smallest gain wins the argmin of Eq. 19-20 whatever the true case.

use crate::bundle::{Bundle, EvaluatorParams, SwitchingParams, System};
use crate::engine::RunMode;
use crate::engine::{
    build_batch, CpuBackend, EngineError, MassSpec, RunEnv, RunOutput, RunSpec, SensorNoise,
    SimSettings,
};
use crate::lti::StateSpace;
use std::fmt::Write as _;

/// The rms of every MDF's residual under `noise` alone (per sample of the filter), in case
/// order: `sqrt(sum_j s_j^2 ||Q_i(:, j)||_2^2)` over the measured inputs j, with the filter
/// discretised as the engine does (`engine::build::discrete_sub`: ZOH at `dt_s` when continuous;
/// a discrete filter at a multiple of `dt_s` sees the noise white at its own rate).
pub fn noise_gains(bundle: &Bundle, noise: &SensorNoise, dt_s: f64) -> Result<Vec<f64>, String> {
    let mut out = Vec::with_capacity(bundle.cases.len());
    for (i, c) in bundle.cases.iter().enumerate() {
        let q = c
            .mdf
            .as_ref()
            .ok_or_else(|| format!("case '{}' has no MDF", c.label))?;
        let name = format!("cases[{i}].mdf");
        let (qd, _every) =
            crate::engine::build::discrete_sub(q, dt_s, &name).map_err(|e| e.to_string())?;
        let (mut b, mut d) = (qd.b().clone(), qd.d().clone());
        for (j, name) in qd.inputs().iter().enumerate() {
            let s = noise
                .std
                .iter()
                .find(|(n, _)| n == name)
                .map_or(0.0, |(_, s)| *s);
            b.column_mut(j).scale_mut(s);
            d.column_mut(j).scale_mut(s);
        }
        let w = StateSpace::new(qd.a().clone(), b, qd.c().clone(), d, qd.time())
            .map_err(|e| format!("cases[{i}].mdf: {e}"))?;
        let g = crate::lti::norms::h2_norm(&w).map_err(|e| format!("cases[{i}].mdf: {e}"))?;
        out.push(g);
    }
    Ok(out)
}

/// The bundle with every MDF's residual divided by its noise gain (`noise_gains`).
pub fn normalised(bundle: &Bundle, gains: &[f64]) -> Result<Bundle, String> {
    let mut b = bundle.clone();
    for (c, &g) in b.cases.iter_mut().zip(gains) {
        if !(g.is_finite() && g > 0.0) {
            return Err(format!(
                "case '{}': the MDF has no noise gain ({g}) to normalise by",
                c.label
            ));
        }
        c.mdf = match c.mdf.take() {
            Some(System::Continuous(s)) => Some(System::Continuous(scaled_output(&s, 1.0 / g)?)),
            Some(System::Discrete(s)) => Some(System::Discrete(scaled_output(&s, 1.0 / g)?)),
            None => None,
        };
    }
    Ok(b)
}

/// `s` with its output scaled by `k` (C and D times k), names kept.
fn scaled_output<T: crate::lti::TimeDomain>(
    s: &StateSpace<T>,
    k: f64,
) -> Result<StateSpace<T>, String> {
    StateSpace::new(s.a().clone(), s.b().clone(), s.c() * k, s.d() * k, s.time())
        .and_then(|x| x.named(s.inputs(), s.outputs()))
        .and_then(|x| x.with_state_names(s.states()))
        .map_err(|e| e.to_string())
}

/// One setting of the detection.
#[derive(Clone, Debug, PartialEq)]
pub struct Candidate {
    /// Evaluator (Eq. 19-20).
    pub evaluator: EvaluatorParams,
    /// Switching (Eq. 21-22).
    pub switching: SwitchingParams,
    /// Residuals normalised by their noise gains.
    pub normalised: bool,
    /// Detection step on u_ail [rad] (a sweep setting, not part of the bundle).
    pub exc_u_ail_rad: f64,
}

impl Candidate {
    /// A one-line label: `alpha=2 beta=3 lambda=0.2 omega0=1 zeta=1 norm=no step=1deg`.
    pub fn label(&self) -> String {
        let (e, s) = (&self.evaluator, &self.switching);
        format!(
            "alpha={} beta={} lambda={} omega0={} zeta={} norm={} step={}deg",
            e.alpha,
            e.beta,
            e.lambda_per_s,
            s.omega0_rad_s,
            s.zeta,
            if self.normalised { "yes" } else { "no" },
            crate::format::fmt_num(self.exc_u_ail_rad.to_degrees())
        )
    }
}

/// What is swept and how.
#[derive(Clone, Debug, PartialEq)]
pub struct TuneOptions {
    /// Noise factors on the typical levels (e.g. 0.01, 0.1, 1).
    pub noise_factors: Vec<f64>,
    /// The levels at factor 1.
    pub noise: SensorNoise,
    /// Realisations per (case, noise factor).
    pub seeds: u32,
    /// Evaluator alpha values.
    pub alphas: Vec<f64>,
    /// Evaluator beta values (only beta = 1 with alpha = 0: the argmin does not depend on it).
    pub betas: Vec<f64>,
    /// Evaluator lambda values [1/s].
    pub lambdas: Vec<f64>,
    /// Switching omega_0 values [rad/s].
    pub omega0s: Vec<f64>,
    /// Switching zeta values.
    pub zetas: Vec<f64>,
    /// Residual normalisation off / on.
    pub normalise: Vec<bool>,
    /// Simulation step [s].
    pub dt_s: f64,
    /// Gust start [s] (a 1 m/s, H = 8 m gust; the envelope constraint uses it).
    pub t_gust_s: f64,
    /// Simulated time [s].
    pub duration_s: f64,
    /// Detection step heights on u_ail [rad], tried as candidates (the first goes with the
    /// bundle's own setting).
    pub exc_u_ail_rad: Vec<f64>,
    /// The step's time [s].
    pub exc_t_s: f64,
    /// Worker threads.
    pub threads: usize,
}

impl TuneOptions {
    /// The default grid: 109 candidates (alpha 0 or 2, beta 1 or 3, lambda 0.05 / 0.2 / 1 1/s,
    /// omega_0 0.5 / 1 / 2 rad/s, zeta 1, with and without normalisation, a 1 deg or 3 deg
    /// detection step), noise at 1/100, 1/10 and 1 times the typical level, 4 realisations, the
    /// paper's timing (step at 1 s, gust at 15 s).
    pub fn defaults(threads: usize) -> Self {
        TuneOptions {
            noise_factors: vec![0.01, 0.1, 1.0],
            noise: crate::scenario::typical_noise(),
            seeds: 4,
            alphas: vec![0.0, 2.0],
            betas: vec![1.0, 3.0],
            lambdas: vec![0.05, 0.2, 1.0],
            omega0s: vec![0.5, 1.0, 2.0],
            zetas: vec![1.0],
            normalise: vec![false, true],
            dt_s: 0.002,
            t_gust_s: 15.0,
            duration_s: 18.5,
            exc_u_ail_rad: vec![1f64.to_radians(), 3f64.to_radians()],
            exc_t_s: 1.0,
            threads,
        }
    }

    /// Every candidate of the grid, the bundle's own setting (unnormalised) first.
    pub fn candidates(&self, bundle: &Bundle) -> Vec<Candidate> {
        let base = Candidate {
            evaluator: bundle.evaluator,
            switching: bundle.switching,
            normalised: false,
            exc_u_ail_rad: self.exc_u_ail_rad.first().copied().unwrap_or(0.0),
        };
        // The evaluator and switching settings, in grid order (alpha, beta, lambda; omega_0, zeta).
        let mut evaluators = Vec::new();
        for &alpha in &self.alphas {
            for &beta in &self.betas {
                if alpha == 0.0 && beta != self.betas[0] {
                    continue;
                }
                evaluators.extend(self.lambdas.iter().map(|&lambda_per_s| EvaluatorParams {
                    alpha,
                    beta,
                    lambda_per_s,
                }));
            }
        }
        let switchings: Vec<SwitchingParams> = self
            .omega0s
            .iter()
            .flat_map(|&omega0_rad_s| {
                self.zetas.iter().map(move |&zeta| SwitchingParams {
                    omega0_rad_s,
                    zeta,
                    ..bundle.switching
                })
            })
            .collect();
        let mut v = vec![base];
        for &exc_u_ail_rad in &self.exc_u_ail_rad {
            for &normalised in &self.normalise {
                for &evaluator in &evaluators {
                    for &switching in &switchings {
                        let c = Candidate {
                            evaluator,
                            switching,
                            normalised,
                            exc_u_ail_rad,
                        };
                        if !v.contains(&c) {
                            v.push(c);
                        }
                    }
                }
            }
        }
        v
    }
}

/// The score of one candidate at one noise factor.
#[derive(Clone, Debug, PartialEq)]
pub struct Score {
    /// Noise factor.
    pub noise_factor: f64,
    /// Per design case (label): mean over realisations of the fraction of the detection window
    /// in which the correct case is selected, its minimum, and the mean number of switches.
    pub per_case: Vec<(String, f64, f64, f64)>,
}

impl Score {
    /// The smallest per-case mean fraction correct.
    pub fn min_correct(&self) -> f64 {
        self.per_case
            .iter()
            .map(|c| c.1)
            .fold(f64::INFINITY, f64::min)
    }
    /// The largest per-case mean number of switches.
    pub fn max_switches(&self) -> f64 {
        self.per_case.iter().map(|c| c.3).fold(0.0, f64::max)
    }
}

/// A candidate's scores at every noise factor and its noise-free mmac envelope.
#[derive(Clone, Debug, PartialEq)]
pub struct Evaluated {
    /// The setting.
    pub candidate: Candidate,
    /// Scores, in the order of [`TuneOptions::noise_factors`].
    pub scores: Vec<Score>,
    /// Largest noise-free mmac WRBM peak over the design cases [N m].
    pub envelope_nm: f64,
}

/// Detected: at least 95 % of the window correct on every case, at most 5 switches on average.
pub const DETECTED_FRACTION: f64 = 0.95;
/// See [`DETECTED_FRACTION`].
pub const FEW_SWITCHES: f64 = 5.0;

impl Evaluated {
    /// The largest noise factor at which every case is detected (0 if none; NaN never).
    pub fn detects_up_to(&self, factors: &[f64]) -> f64 {
        factors
            .iter()
            .zip(&self.scores)
            .filter(|(_, s)| {
                s.min_correct() >= DETECTED_FRACTION && s.max_switches() <= FEW_SWITCHES
            })
            .map(|(f, _)| *f)
            .fold(0.0, f64::max)
    }
}

/// The result of a tuning sweep.
pub struct TuneResult {
    /// Per design case, its MDF's residual rms under the typical noise alone.
    pub noise_gains: Vec<f64>,
    /// Per design case, its MDF's smallest gap `min_j!=i ||R_ij||_inf` to the other design cases
    /// (paper Fig. 9, `detect::bundle_gap_matrix`); NaN where it could not be computed.
    pub gaps: Vec<f64>,
    /// Every candidate, the bundle's own first.
    pub evaluated: Vec<Evaluated>,
    /// Index of the chosen candidate.
    pub best: usize,
    /// Time of the detection step [s] ([`TuneOptions::exc_t_s`]).
    pub exc_t_s: f64,
}

/// Runs one candidate: noise-free runs for the envelope, then every (noise factor, case, seed).
fn evaluate(
    bundle: &Bundle,
    cand: &Candidate,
    norm: &Bundle,
    opts: &TuneOptions,
) -> Result<Evaluated, EngineError> {
    let mut b = if cand.normalised {
        norm.clone()
    } else {
        bundle.clone()
    };
    b.evaluator = cand.evaluator;
    b.switching = cand.switching;
    let case_kg = b.case_masses_kg();
    let mut runs = Vec::new();
    let spec = |kg: f64, env: RunEnv| RunSpec {
        hgust_m: 8.0,
        amplitude_mps: 1.0,
        mass: MassSpec::constant(kg),
        mode: RunMode::Mmac,
        env,
    };
    for &kg in &case_kg {
        runs.push(spec(kg, RunEnv::default()));
    }
    for &f in &opts.noise_factors {
        for &kg in &case_kg {
            for s in 1..=opts.seeds {
                runs.push(spec(
                    kg,
                    RunEnv {
                        seed: s,
                        noise_scale: f,
                        ..RunEnv::default()
                    },
                ));
            }
        }
    }
    let sim = SimSettings {
        dt_s: opts.dt_s,
        duration_s: opts.duration_s,
        t_gust_s: opts.t_gust_s,
        exc_u_ail_rad: cand.exc_u_ail_rad,
        exc_t_s: opts.exc_t_s,
        defl_limit_rad: None,
        rate_limit_rad_s: None,
        noise: opts.noise.clone(),
    };
    let batch = build_batch(&b, &runs, &sim)?;
    let cpu = CpuBackend {
        threads: opts.threads.max(1),
        ..CpuBackend::default()
    };
    let out: Vec<RunOutput> = cpu.simulate::<f64>(&batch, &[])?.outputs;
    let window = f64::from(batch.header.n_steps - batch.header.k_detect).max(1.0);
    let nc = case_kg.len();
    let envelope = out[..nc]
        .iter()
        .map(|o| o.wrbm_peak_pos_nm.max(o.wrbm_peak_neg_nm))
        .fold(0.0, f64::max);
    let mut scores = Vec::new();
    let mut k = nc;
    for &f in &opts.noise_factors {
        let mut per_case = Vec::new();
        for c in &b.cases {
            let o = &out[k..k + opts.seeds as usize];
            k += opts.seeds as usize;
            let fr: Vec<f64> = o.iter().map(|o| f64::from(o.n_correct) / window).collect();
            let mean = fr.iter().sum::<f64>() / fr.len() as f64;
            let min = fr.iter().copied().fold(f64::INFINITY, f64::min);
            let sw = o.iter().map(|o| f64::from(o.n_switches)).sum::<f64>() / o.len() as f64;
            per_case.push((c.label.clone(), mean, min, sw));
        }
        scores.push(Score {
            noise_factor: f,
            per_case,
        });
    }
    Ok(Evaluated {
        candidate: cand.clone(),
        scores,
        envelope_nm: envelope,
    })
}

/// Sweeps every candidate. The chosen one detects every design case up to the largest noise factor
/// (95 % correct, at most 5 switches), then has the best worst-case fraction correct at the largest
/// noise factor, then the fewest switches; among those whose noise-free mmac envelope is at most
/// 0.5 % above the bundle's own. `progress` gets (done, total).
pub fn tune(
    bundle: &Bundle,
    opts: &TuneOptions,
    progress: &dyn Fn(usize, usize),
) -> Result<TuneResult, String> {
    if !bundle.has_mdfs() {
        return Err("the bundle has no model detection filters: nothing to tune".into());
    }
    if !bundle.has_controllers() {
        return Err("the bundle has no GLA controllers: mmac cannot run".into());
    }
    if opts.seeds == 0 || opts.noise_factors.is_empty() {
        return Err("tuning needs at least one seed and one noise factor".into());
    }
    let gains = noise_gains(bundle, &opts.noise, opts.dt_s)?;
    let norm = normalised(bundle, &gains)?;
    let nc = bundle.cases.len();
    let gaps = crate::detect::bundle_gap_matrix(bundle, &crate::synth::mdf::MdfOptions::default())
        .map(|g| {
            (0..nc)
                .map(|i| {
                    (0..nc)
                        .filter(|&j| j != i)
                        .map(|j| g.hinf[i][j])
                        .fold(f64::INFINITY, f64::min)
                })
                .collect()
        })
        .unwrap_or_else(|_| vec![f64::NAN; nc]);
    let cands = opts.candidates(bundle);
    let mut evaluated = Vec::with_capacity(cands.len());
    for (i, c) in cands.iter().enumerate() {
        evaluated
            .push(evaluate(bundle, c, &norm, opts).map_err(|e| format!("{}: {e}", c.label()))?);
        progress(i + 1, cands.len());
    }
    let limit = evaluated[0].envelope_nm * 1.005;
    let top = opts.noise_factors.len() - 1;
    let key = |e: &Evaluated| {
        (
            e.detects_up_to(&opts.noise_factors),
            e.scores[top].min_correct(),
            -e.scores[top].max_switches(),
        )
    };
    let mut best = 0;
    for (i, e) in evaluated.iter().enumerate() {
        if e.envelope_nm <= limit
            && key(e).partial_cmp(&key(&evaluated[best])) == Some(std::cmp::Ordering::Greater)
        {
            best = i;
        }
    }
    Ok(TuneResult {
        noise_gains: gains,
        gaps,
        evaluated,
        best,
        exc_t_s: opts.exc_t_s,
    })
}

impl TuneResult {
    /// `tuning.csv`: one row per candidate, noise factor and case.
    pub fn csv(&self) -> String {
        let mut s = String::from(
            "candidate,alpha,beta,lambda_per_s,omega0_rad_s,zeta,normalised,exc_u_ail_deg,noise_factor,case,frac_correct_mean,frac_correct_min,switches_mean,envelope_noise_free_nm,chosen\n",
        );
        for (i, e) in self.evaluated.iter().enumerate() {
            let (ev, sw) = (&e.candidate.evaluator, &e.candidate.switching);
            for sc in &e.scores {
                for (case, mean, min, swn) in &sc.per_case {
                    let _ = writeln!(
                        s,
                        "{i},{},{},{},{},{},{},{},{},{case},{mean},{min},{swn},{},{}",
                        ev.alpha,
                        ev.beta,
                        ev.lambda_per_s,
                        sw.omega0_rad_s,
                        sw.zeta,
                        e.candidate.normalised,
                        e.candidate.exc_u_ail_rad.to_degrees(),
                        sc.noise_factor,
                        e.envelope_nm,
                        i == self.best
                    );
                }
            }
        }
        s
    }

    /// A readable summary: noise gains, then the bundle's own setting and the chosen one per noise
    /// factor (worst-case fraction correct, switches), and whether the typical level is reached.
    pub fn summary(&self, opts: &TuneOptions, labels: &[String]) -> String {
        let mut s = String::new();
        let _ = writeln!(
            s,
            "MDF residual rms under the typical sensor noise alone, and the smallest gap to the other cases (||R_ij||_inf, Fig. 9):"
        );
        for ((l, g), gap) in labels.iter().zip(&self.noise_gains).zip(&self.gaps) {
            let _ = writeln!(s, "  {l}: noise {g:.4e}, gap {gap:.4e}");
        }
        for (name, i) in [("bundle's own", 0), ("chosen", self.best)] {
            let e = &self.evaluated[i];
            let _ = writeln!(
                s,
                "{name}: {} (noise-free mmac envelope {:.1} N m); detects every case up to {}x",
                e.candidate.label(),
                e.envelope_nm,
                e.detects_up_to(&opts.noise_factors)
            );
            for sc in &e.scores {
                let cases: Vec<String> = sc
                    .per_case
                    .iter()
                    .map(|(c, m, _, sw)| format!("{c} {:.1} % / {sw:.1} sw", 100.0 * m))
                    .collect();
                let _ = writeln!(s, "  noise {}x: {}", sc.noise_factor, cases.join(", "));
            }
        }
        let top = *opts.noise_factors.last().unwrap_or(&0.0);
        let best = &self.evaluated[self.best];
        if best.detects_up_to(&opts.noise_factors) < top {
            let _ = writeln!(
                s,
                "no candidate detects every case at {top}x ({} % correct, {} switches on average required); best worst-case fraction there: {:.1} %",
                100.0 * DETECTED_FRACTION,
                FEW_SWITCHES,
                100.0 * best.scores.last().map_or(f64::NAN, Score::min_correct)
            );
        }
        s
    }

    /// The bundle with the chosen setting (and normalised MDFs if chosen); the chosen detection
    /// step goes into the provenance as [`EXCITATION_KEY`], which the main sweep takes as its
    /// default excitation ([`bundle_excitation`]).
    pub fn tuned_bundle(&self, bundle: &Bundle) -> Result<Bundle, String> {
        let c = &self.evaluated[self.best].candidate;
        let mut b = if c.normalised {
            normalised(bundle, &self.noise_gains)?
        } else {
            bundle.clone()
        };
        b.evaluator = c.evaluator;
        b.switching = c.switching;
        b.provenance.extra.insert(
            "detection_tuning".into(),
            serde_json::Value::String(format!(
                "sweep tune: {} (the step: {EXCITATION_KEY}, the main sweep's default excitation; a scenario file's [excitation] overrides it)",
                c.label()
            )),
        );
        b.provenance.extra.insert(
            EXCITATION_KEY.into(),
            serde_json::json!({
                // Rounded to 1e-9 deg: 3 deg, not the 3.0000000000000004 of deg -> rad -> deg.
                "u_ail_step_deg": (c.exc_u_ail_rad.to_degrees() * 1e9).round() / 1e9,
                "t_step_s": self.exc_t_s,
            }),
        );
        Ok(b)
    }
}

/// The provenance key of the detection excitation a bundle was tuned with (`sweep tune
/// --write-bundle`): `{"u_ail_step_deg": 3.0, "t_step_s": 1.0}`.
pub const EXCITATION_KEY: &str = "detection_excitation";

/// The detection excitation recorded in a bundle's provenance ([`EXCITATION_KEY`]), if any; an
/// entry that is not two finite numbers (step >= 0, time >= 0) is an error naming the key.
pub fn bundle_excitation(bundle: &Bundle) -> Result<Option<crate::scenario::Excitation>, String> {
    let Some(v) = bundle.provenance.extra.get(EXCITATION_KEY) else {
        return Ok(None);
    };
    let num = |k: &str| {
        v.get(k)
            .and_then(serde_json::Value::as_f64)
            .filter(|x| x.is_finite() && *x >= 0.0)
            .ok_or_else(|| {
                format!("bundle provenance {EXCITATION_KEY}.{k}: expected a finite number >= 0, got {v}")
            })
    };
    Ok(Some(crate::scenario::Excitation {
        u_ail_step_rad: num("u_ail_step_deg")?.to_radians(),
        t_step_s: num("t_step_s")?,
    }))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_recorded_excitation_is_read_back_and_a_bad_one_refused() {
        let mut b = crate::synth::reference_bundle().unwrap();
        assert_eq!(bundle_excitation(&b).unwrap(), None);
        b.provenance.extra.insert(
            EXCITATION_KEY.into(),
            serde_json::json!({"u_ail_step_deg": 3.0, "t_step_s": 1.0}),
        );
        let e = bundle_excitation(&b).unwrap().unwrap();
        assert!((e.u_ail_step_rad - 3f64.to_radians()).abs() < 1e-15 && e.t_step_s == 1.0);
        b.provenance.extra.insert(
            EXCITATION_KEY.into(),
            serde_json::json!({"u_ail_step_deg": -1.0, "t_step_s": 1.0}),
        );
        let err = bundle_excitation(&b).unwrap_err();
        assert!(err.contains("detection_excitation.u_ail_step_deg"), "{err}");
    }
}
