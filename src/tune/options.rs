//! What a tuning sweep tries: one setting of the detection (`Candidate`), the sweep's options
//! and their defaults (`TuneOptions`), and the mass conditions it scores (`Condition`).

use crate::bundle::{Bundle, EvaluatorParams, SwitchingParams};
use crate::engine::{MassSpec, SensorNoise};

/// One setting of the detection.
#[derive(Clone, Debug, PartialEq)]
pub struct Candidate {
    /// Evaluator (Eq. 19-20).
    pub evaluator: EvaluatorParams,
    /// Switching (Eq. 21-22).
    pub switching: SwitchingParams,
    /// Residuals normalised by their noise gains.
    pub normalised: bool,
    /// Detection step (square-wave amplitude) on u_ail [rad] (a sweep setting, recorded in the
    /// tuned bundle's provenance).
    pub exc_u_ail_rad: f64,
    /// 0: the excitation is a step; T > 0: the persistent square wave of period T [s].
    pub exc_period_s: f64,
}

impl Candidate {
    /// A one-line label: `alpha=2 beta=3 lambda=0.2 omega0=1 zeta=1 norm=no step=1deg` (or
    /// `square=1deg/4s` for the square wave).
    pub fn label(&self) -> String {
        let (e, s) = (&self.evaluator, &self.switching);
        let exc = crate::format::fmt_num(self.exc_u_ail_rad.to_degrees());
        let exc = if self.exc_period_s > 0.0 {
            format!(
                "square={exc}deg/{}s",
                crate::format::fmt_num(self.exc_period_s)
            )
        } else {
            format!("step={exc}deg")
        };
        format!(
            "alpha={} beta={} lambda={} omega0={} zeta={} norm={} {exc}",
            e.alpha,
            e.beta,
            e.lambda_per_s,
            s.omega0_rad_s,
            s.zeta,
            if self.normalised { "yes" } else { "no" },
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
    /// Excitation forms tried with every step height: 0 for the step, T > 0 for the persistent
    /// square wave +-height of period T [s] (the first goes with the bundle's own setting).
    pub exc_periods_s: Vec<f64>,
    /// Intermediate constant tip masses [kg] scored beside the design cases; `None`: the points a
    /// third and two thirds of the way between neighbouring design masses (400, 350, 250 and
    /// 200 g for the reference family), where the nearest case is unambiguous.
    pub intermediate_kg: Option<Vec<f64>>,
    /// Tip-mass ramps scored beside the design cases; `None`: heaviest to lightest design mass
    /// and back, each over [`DEFAULT_RAMP_S`] (inside the detection window, before the gust).
    pub ramps: Option<Vec<MassSpec>>,
    /// Gust half-lengths [m] of the noise-free envelope constraint (the main job's `4..20`).
    pub hgusts_m: Vec<f64>,
    /// A candidate is admissible only if, for every condition, its noise-free mmac envelope is at
    /// most this fraction above the bundle's own setting's.
    pub envelope_margin: f64,
    /// Worker threads.
    pub threads: usize,
}

/// The default ramps' start and duration [s]: 5 s to 13 s, after the detection window opens (4 s)
/// and before the gust (15 s).
pub const DEFAULT_RAMP_S: (f64, f64) = (5.0, 8.0);

/// What a mass condition of the tuning is.
#[derive(Copy, Clone, Debug, PartialEq, Eq)]
pub enum ConditionKind {
    /// A design case at its own tip mass.
    Design,
    /// A constant tip mass between design cases.
    Intermediate,
    /// A tip-mass ramp.
    Ramp,
}

impl ConditionKind {
    /// The word in `tuning.csv`.
    pub fn word(self) -> &'static str {
        match self {
            ConditionKind::Design => "design",
            ConditionKind::Intermediate => "intermediate",
            ConditionKind::Ramp => "ramp",
        }
    }
}

/// One mass condition of the tuning.
#[derive(Clone, Debug, PartialEq)]
pub struct Condition {
    /// The case label (design) or the mass label (`400g`, `ramp:450g..150g@8s+5s`).
    pub label: String,
    /// Design case, intermediate mass or ramp.
    pub kind: ConditionKind,
    /// The tip-mass trajectory.
    pub mass: MassSpec,
}

impl TuneOptions {
    /// The default grid: 108 settings (alpha 0 or 2, beta 1 or 3, lambda 0.05 / 0.2 / 1 1/s,
    /// omega_0 0.5 / 1 / 2 rad/s, zeta 1, with and without normalisation, a 1 deg or 3 deg
    /// detection step) plus the bundle's own when it is not one of them, noise at 1/100, 1/10 and 1
    /// times the typical level, 4 realisations, the paper's timing (step at 1 s, gust at 15 s), the
    /// default mass conditions ([`TuneOptions::conditions`]) and the main job's 10 gust lengths for
    /// the envelope constraint.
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
            exc_periods_s: vec![0.0],
            intermediate_kg: None,
            ramps: None,
            hgusts_m: crate::scenario::parse_range("4..20", "hgust")
                .expect("the main job's gust range parses"),
            envelope_margin: 0.005,
            threads,
        }
    }

    /// The mass conditions scored: the design cases (in case order), then the intermediate
    /// masses, then the ramps.
    pub fn conditions(&self, bundle: &Bundle) -> Vec<Condition> {
        let case_kg = bundle.case_masses_kg();
        let mut v: Vec<Condition> = bundle
            .cases
            .iter()
            .map(|c| Condition {
                label: c.label.clone(),
                kind: ConditionKind::Design,
                mass: MassSpec::constant(c.tip_mass_kg),
            })
            .collect();
        let mut sorted = case_kg.clone();
        sorted.sort_by(f64::total_cmp);
        let thirds: Vec<f64> = sorted
            .windows(2)
            .rev()
            .flat_map(|w| {
                let d = w[1] - w[0];
                // Rounded to the micro-gram so that 0.45 - 0.05 reads as 400g, not 399.99...g.
                [w[1] - d / 3.0, w[0] + d / 3.0].map(|m| (m * 1e9).round() / 1e9)
            })
            .collect();
        for &kg in self.intermediate_kg.as_ref().unwrap_or(&thirds) {
            v.push(Condition {
                label: crate::format::mass_label(kg),
                kind: ConditionKind::Intermediate,
                mass: MassSpec::constant(kg),
            });
        }
        let (t0, dur) = DEFAULT_RAMP_S;
        let ramps = match (&self.ramps, sorted.first(), sorted.last()) {
            (Some(r), _, _) => r.clone(),
            (None, Some(&lo), Some(&hi)) if hi > lo => [(hi, lo), (lo, hi)]
                .iter()
                .map(|&(from_kg, to_kg)| MassSpec {
                    from_kg,
                    to_kg,
                    t_start_s: t0,
                    duration_s: dur,
                })
                .collect(),
            _ => Vec::new(),
        };
        for m in ramps {
            v.push(Condition {
                label: m.label(),
                kind: ConditionKind::Ramp,
                mass: m,
            });
        }
        v
    }

    /// Every candidate of the grid, the bundle's own setting (unnormalised) first.
    pub fn candidates(&self, bundle: &Bundle) -> Vec<Candidate> {
        let base = Candidate {
            evaluator: bundle.evaluator,
            switching: bundle.switching,
            normalised: false,
            exc_u_ail_rad: self.exc_u_ail_rad.first().copied().unwrap_or(0.0),
            exc_period_s: self.exc_periods_s.first().copied().unwrap_or(0.0),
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
        let periods = if self.exc_periods_s.is_empty() {
            vec![0.0]
        } else {
            self.exc_periods_s.clone()
        };
        for &exc_period_s in &periods {
            for &exc_u_ail_rad in &self.exc_u_ail_rad {
                for &normalised in &self.normalise {
                    for &evaluator in &evaluators {
                        for &switching in &switchings {
                            let c = Candidate {
                                evaluator,
                                switching,
                                normalised,
                                exc_u_ail_rad,
                                exc_period_s,
                            };
                            if !v.contains(&c) {
                                v.push(c);
                            }
                        }
                    }
                }
            }
        }
        v
    }
}
