//! Automated tuning of the model detection (the paper's open question "it may be useful
//! to tune the parameters in an automated procedure", §V): the residual evaluator (alpha, beta,
//! lambda of Eq. 19-20), the switching low-pass (omega_0, zeta of Eq. 21-22) and a noise-aware
//! normalisation of the residuals are swept on the engine, in closed loop (mmac) with engine-native
//! sensor noise over realisations and mass conditions (the design cases, intermediate constant
//! masses and tip-mass ramps), and scored by the fraction of time the correct case (the design case
//! nearest the tip mass at each step) is selected and the number of switches, under the constraint
//! that the noise-free WRBM envelope (every condition, every gust length of the main job) does not
//! get worse.
//!
//! The normalisation divides each MDF's residual by its rms under the typical sensor noise alone
//! (`noise_gains`, exact: the discrete H2 norm of the filter from the noise-weighted measured
//! inputs), so that the evaluator compares model mismatch in units of each filter's own noise: the
//! exact decoupling filters of the paper differ by orders of magnitude in noise gain, and the one
//! with the smallest gain wins the argmin of Eq. 19-20 whatever the true case.

mod normalise;
mod options;
mod score;

pub use normalise::{noise_gains, normalised};
pub use options::{Candidate, Condition, ConditionKind, TuneOptions, DEFAULT_RAMP_S};
pub use score::{ConditionScore, Evaluated, Score, DETECTED_FRACTION, FEW_SWITCHES};

use crate::bundle::Bundle;
use crate::engine::RunMode;
use crate::engine::{
    build_batch, CpuBackend, EngineError, MassSpec, RunEnv, RunOutput, RunSpec, SimSettings,
};
use std::fmt::Write as _;

/// The result of a tuning sweep.
pub struct TuneResult {
    /// The mass conditions, in the order of every [`Score::per_condition`].
    pub conditions: Vec<Condition>,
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
    /// [`TuneOptions::envelope_margin`].
    pub envelope_margin: f64,
}

/// The bundle a candidate runs: normalised MDFs if it asks for them, its evaluator and switching.
fn candidate_bundle(bundle: &Bundle, cand: &Candidate, norm: &Bundle) -> Bundle {
    let mut b = if cand.normalised {
        norm.clone()
    } else {
        bundle.clone()
    };
    b.evaluator = cand.evaluator;
    b.switching = cand.switching;
    b
}

/// Runs `runs` (mmac, 1 m/s gusts) with the candidate's bundle and detection step on the CPU (f64);
/// returns the outputs and the detection window's length in steps.
fn simulate(
    b: &Bundle,
    cand: &Candidate,
    opts: &TuneOptions,
    runs: &[RunSpec],
) -> Result<(Vec<RunOutput>, f64), EngineError> {
    let sim = SimSettings {
        dt_s: opts.dt_s,
        duration_s: opts.duration_s,
        t_gust_s: opts.t_gust_s,
        exc_u_ail_rad: cand.exc_u_ail_rad,
        exc_t_s: opts.exc_t_s,
        exc_period_s: cand.exc_period_s,
        defl_limit_rad: None,
        rate_limit_rad_s: None,
        noise: opts.noise.clone(),
    };
    let batch = build_batch(b, runs, &sim)?;
    let cpu = CpuBackend {
        threads: opts.threads.max(1),
        ..CpuBackend::default()
    };
    let window = f64::from(batch.header.n_steps - batch.header.k_detect).max(1.0);
    Ok((cpu.simulate::<f64>(&batch, &[])?.outputs, window))
}

fn mmac_run(mass: MassSpec, hgust_m: f64, env: RunEnv) -> RunSpec {
    RunSpec {
        hgust_m,
        amplitude_mps: 1.0,
        mass,
        mode: RunMode::Mmac,
        env,
    }
}

/// Scores one candidate: every (noise factor, condition, seed) with the 1 m/s, H = 8 m gust.
fn evaluate(
    bundle: &Bundle,
    cand: &Candidate,
    norm: &Bundle,
    conds: &[Condition],
    opts: &TuneOptions,
) -> Result<Evaluated, EngineError> {
    let mut runs = Vec::new();
    for &f in &opts.noise_factors {
        for c in conds {
            for s in 1..=opts.seeds {
                let env = RunEnv {
                    seed: s,
                    noise_scale: f,
                    ..RunEnv::default()
                };
                runs.push(mmac_run(c.mass, 8.0, env));
            }
        }
    }
    let b = candidate_bundle(bundle, cand, norm);
    let (out, window) = simulate(&b, cand, opts, &runs)?;
    let mut chunks = out.chunks(opts.seeds as usize);
    let mut scores = Vec::new();
    for &f in &opts.noise_factors {
        let mut per_condition = Vec::new();
        for c in conds {
            let o = chunks
                .next()
                .expect("one chunk per (noise factor, condition)");
            let fr: Vec<f64> = o.iter().map(|o| f64::from(o.n_correct) / window).collect();
            per_condition.push(ConditionScore {
                label: c.label.clone(),
                kind: c.kind,
                mean: fr.iter().sum::<f64>() / fr.len() as f64,
                min: fr.iter().copied().fold(f64::INFINITY, f64::min),
                switches: o.iter().map(|o| f64::from(o.n_switches)).sum::<f64>() / o.len() as f64,
            });
        }
        scores.push(Score {
            noise_factor: f,
            per_condition,
        });
    }
    Ok(Evaluated {
        candidate: cand.clone(),
        scores,
        envelopes_nm: None,
    })
}

/// Per condition, the largest noise-free mmac WRBM peak over the gust lengths [N m].
fn envelopes(
    bundle: &Bundle,
    cand: &Candidate,
    norm: &Bundle,
    conds: &[Condition],
    opts: &TuneOptions,
) -> Result<Vec<f64>, EngineError> {
    let mut runs = Vec::new();
    for c in conds {
        for &h in &opts.hgusts_m {
            runs.push(mmac_run(c.mass, h, RunEnv::default()));
        }
    }
    let b = candidate_bundle(bundle, cand, norm);
    let (out, _) = simulate(&b, cand, opts, &runs)?;
    Ok(out
        .chunks(opts.hgusts_m.len())
        .map(|o| {
            o.iter()
                .map(|o| o.wrbm_peak_pos_nm.max(o.wrbm_peak_neg_nm))
                .fold(0.0, f64::max)
        })
        .collect())
}

/// Refuses a bundle the tuning cannot run on: one without model detection filters (nothing to
/// tune) or without GLA controllers (mmac cannot run).
pub fn check_tunable(bundle: &Bundle) -> Result<(), String> {
    if !bundle.has_mdfs() {
        return Err("the bundle has no model detection filters: nothing to tune".into());
    }
    if !bundle.has_controllers() {
        return Err("the bundle has no GLA controllers: mmac cannot run".into());
    }
    Ok(())
}

/// Sweeps every candidate. Among those whose noise-free mmac envelope is, for every condition, at
/// most [`TuneOptions::envelope_margin`] above the bundle's own setting's, the chosen one detects
/// every design case up to the largest noise factor (95 % correct, at most 5 switches), then every
/// condition (intermediate masses and ramps too) up to the largest, then has the best worst-case
/// fraction correct over every condition at the largest noise factor, then over the design cases,
/// then the fewest switches. `progress` gets (done, total).
pub fn tune(
    bundle: &Bundle,
    opts: &TuneOptions,
    progress: &dyn Fn(usize, usize),
) -> Result<TuneResult, String> {
    check_tunable(bundle)?;
    if opts.seeds == 0 || opts.noise_factors.is_empty() || opts.hgusts_m.is_empty() {
        return Err("tuning needs at least one seed, one noise factor and one gust length".into());
    }
    let conds = opts.conditions(bundle);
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
        evaluated.push(
            evaluate(bundle, c, &norm, &conds, opts).map_err(|e| format!("{}: {e}", c.label()))?,
        );
        progress(i + 1, cands.len());
    }
    let top = opts.noise_factors.len() - 1;
    let key = |e: &Evaluated| {
        let s = &e.scores[top];
        (
            e.detects_up_to(&opts.noise_factors),
            e.detects_all_up_to(&opts.noise_factors),
            s.min_correct_all(),
            s.min_correct(),
            -s.max_switches_all(),
        )
    };
    // Best first (ties in grid order); the envelope constraint is checked down that order until a
    // candidate passes (the bundle's own always does), so only the leaders pay for the noise-free
    // runs over every gust length.
    let mut order: Vec<usize> = (0..evaluated.len()).collect();
    order.sort_by(|&i, &j| {
        key(&evaluated[j])
            .partial_cmp(&key(&evaluated[i]))
            .unwrap_or(std::cmp::Ordering::Equal)
    });
    let env_of = |i: usize| {
        envelopes(bundle, &cands[i], &norm, &conds, opts)
            .map_err(|e| format!("{}: {e}", cands[i].label()))
    };
    evaluated[0].envelopes_nm = Some(env_of(0)?);
    let mut best = 0;
    for &i in &order {
        if evaluated[i].envelopes_nm.is_none() {
            evaluated[i].envelopes_nm = Some(env_of(i)?);
        }
        if evaluated[i].envelope_within(&evaluated[0], opts.envelope_margin) == Some(true) {
            best = i;
            break;
        }
    }
    Ok(TuneResult {
        conditions: conds,
        noise_gains: gains,
        gaps,
        evaluated,
        best,
        exc_t_s: opts.exc_t_s,
        envelope_margin: opts.envelope_margin,
    })
}

impl TuneResult {
    /// `tuning.csv`: one row per candidate, noise factor and condition; `envelope_noise_free_nm`
    /// is that condition's noise-free mmac envelope over the gust lengths (empty where it was not
    /// computed, `admissible` = `unchecked`: ranked below the chosen candidate).
    pub fn csv(&self) -> String {
        let mut s = String::from(
            "candidate,alpha,beta,lambda_per_s,omega0_rad_s,zeta,normalised,exc_u_ail_deg,exc_period_s,noise_factor,condition,kind,frac_correct_mean,frac_correct_min,switches_mean,envelope_noise_free_nm,admissible,chosen\n",
        );
        let own = &self.evaluated[0];
        for (i, e) in self.evaluated.iter().enumerate() {
            let (ev, sw) = (&e.candidate.evaluator, &e.candidate.switching);
            let admissible = match e.envelope_within(own, self.envelope_margin) {
                Some(true) => "yes",
                Some(false) => "no",
                None => "unchecked",
            };
            for sc in &e.scores {
                for (k, c) in sc.per_condition.iter().enumerate() {
                    let env = e
                        .envelopes_nm
                        .as_ref()
                        .map_or(String::new(), |v| v[k].to_string());
                    let _ = writeln!(
                        s,
                        "{i},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{env},{admissible},{}",
                        ev.alpha,
                        ev.beta,
                        ev.lambda_per_s,
                        sw.omega0_rad_s,
                        sw.zeta,
                        e.candidate.normalised,
                        e.candidate.exc_u_ail_rad.to_degrees(),
                        e.candidate.exc_period_s,
                        sc.noise_factor,
                        crate::report::csv_field(&c.label),
                        c.kind.word(),
                        c.mean,
                        c.min,
                        c.switches,
                        i == self.best
                    );
                }
            }
        }
        s
    }

    /// A readable summary: noise gains, then the bundle's own setting and the chosen one per noise
    /// factor (fraction correct and switches per condition), their envelopes, and whether the
    /// typical level is reached.
    pub fn summary(&self, opts: &TuneOptions, labels: &[String]) -> String {
        let mut s = String::new();
        let _ = writeln!(
            s,
            "MDF residual rms under the typical sensor noise alone, and the smallest gap to the other cases (||R_ij||_inf, Fig. 9):"
        );
        for ((l, g), gap) in labels.iter().zip(&self.noise_gains).zip(&self.gaps) {
            let _ = writeln!(s, "  {l}: noise {g:.4e}, gap {gap:.4e}");
        }
        let hs = &opts.hgusts_m;
        let _ = writeln!(
            s,
            "conditions: {} (true case: the design case nearest the tip mass at each step); envelopes: noise-free mmac, 1 m/s, H = {}..{} m ({} lengths), each within {} % of the bundle's own",
            self.conditions
                .iter()
                .map(|c| c.label.as_str())
                .collect::<Vec<_>>()
                .join(", "),
            crate::format::fmt_num(hs.iter().copied().fold(f64::INFINITY, f64::min)),
            crate::format::fmt_num(hs.iter().copied().fold(0.0, f64::max)),
            hs.len(),
            crate::format::fmt_num(100.0 * opts.envelope_margin)
        );
        for (name, i) in [("bundle's own", 0), ("chosen", self.best)] {
            let e = &self.evaluated[i];
            let _ = writeln!(
                s,
                "{name}: {}; detects every design case up to {}x, every condition up to {}x",
                e.candidate.label(),
                e.detects_up_to(&opts.noise_factors),
                e.detects_all_up_to(&opts.noise_factors)
            );
            let envs: Vec<String> = self
                .conditions
                .iter()
                .zip(e.envelopes_nm.iter().flatten())
                .map(|(c, v)| format!("{} {v:.1}", c.label))
                .collect();
            let _ = writeln!(s, "  envelope [N m]: {}", envs.join(", "));
            for sc in &e.scores {
                let cases: Vec<String> = sc
                    .per_condition
                    .iter()
                    .map(|c| format!("{} {:.1} % / {:.1} sw", c.label, 100.0 * c.mean, c.switches))
                    .collect();
                let _ = writeln!(s, "  noise {}x: {}", sc.noise_factor, cases.join(", "));
            }
        }
        let top = *opts.noise_factors.last().unwrap_or(&0.0);
        let best = &self.evaluated[self.best];
        let need = format!(
            "{} % correct, {} switches on average required",
            100.0 * DETECTED_FRACTION,
            FEW_SWITCHES
        );
        if best.detects_up_to(&opts.noise_factors) < top {
            let _ = writeln!(
                s,
                "no candidate detects every design case at {top}x ({need}); best worst-case fraction there: {:.1} %",
                100.0 * best.scores.last().map_or(f64::NAN, Score::min_correct)
            );
        }
        if best.detects_all_up_to(&opts.noise_factors) < top {
            let worst = best.scores.last().and_then(|sc| {
                sc.per_condition
                    .iter()
                    .min_by(|a, b| a.mean.total_cmp(&b.mean))
            });
            if let Some(w) = worst {
                let _ = writeln!(
                    s,
                    "the chosen setting does not detect every condition at {top}x ({need}); worst there: {} at {:.1} % / {:.1} switches",
                    w.label,
                    100.0 * w.mean,
                    w.switches
                );
            }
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
        let mut exc = serde_json::json!({
            // Rounded to 1e-9 deg: 3 deg, not the 3.0000000000000004 of deg -> rad -> deg.
            "u_ail_step_deg": (c.exc_u_ail_rad.to_degrees() * 1e9).round() / 1e9,
            "t_step_s": self.exc_t_s,
        });
        if c.exc_period_s > 0.0 {
            exc["square_period_s"] = serde_json::json!(c.exc_period_s);
        }
        b.provenance.extra.insert(EXCITATION_KEY.into(), exc);
        Ok(b)
    }
}

/// The provenance key of the detection excitation a bundle was tuned with (`sweep tune
/// --write-bundle`): `{"u_ail_step_deg": 3.0, "t_step_s": 1.0}`, with `"square_period_s": T` for
/// the persistent square wave.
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
    let square_period_s = if v.get("square_period_s").is_some() {
        num("square_period_s")?
    } else {
        0.0
    };
    Ok(Some(crate::scenario::Excitation {
        u_ail_step_rad: num("u_ail_step_deg")?.to_radians(),
        t_step_s: num("t_step_s")?,
        square_period_s,
    }))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The default conditions of the reference family: its three cases, the thirds between
    /// neighbouring design masses, and the ramps 450 -> 150 g and back over 5..13 s.
    #[test]
    fn default_conditions_are_the_cases_the_thirds_and_two_ramps() {
        let b = crate::synth::reference_bundle().unwrap();
        let c = TuneOptions::defaults(1).conditions(&b);
        let labels: Vec<&str> = c.iter().map(|c| c.label.as_str()).collect();
        assert_eq!(
            labels,
            [
                "450g",
                "300g",
                "150g",
                "400g",
                "350g",
                "250g",
                "200g",
                "ramp:450g..150g@8s+5s",
                "ramp:150g..450g@8s+5s"
            ]
        );
        assert_eq!(c[3].kind, ConditionKind::Intermediate);
        assert_eq!(c[7].mass.at(9.0), 0.3);
        // The intermediate masses have one nearest case each (no tie).
        let kg = b.case_masses_kg();
        for m in [0.4, 0.35, 0.25, 0.2] {
            let n = crate::trajectory::nearest_case(m, &kg);
            let d: Vec<f64> = kg.iter().map(|k| (k - m).abs()).collect();
            assert!(d
                .iter()
                .enumerate()
                .all(|(i, x)| i == n || *x > d[n] + 1e-3));
        }
    }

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
