//! Detection time histories (paper Fig. 10, Eq. 16 and 19-22): residuals, evaluated residuals and
//! switching indices of open-loop engine runs, their figures of merit, and the offline re-run of the
//! evaluator and switching on residual histories (the engine's own [`crate::engine::evaluator`]).

use super::{DetectError, DetectOptions};
use crate::bundle::{Bundle, EvaluatorParams, SwitchingParams};
use crate::engine::evaluator::{select_by, Detector, Evaluator, Switching};
use crate::engine::RunMode;
use crate::engine::{build_batch, CpuBackend, MassSpec, RunHistory, RunSpec, SimSettings};
use crate::trajectory::nearest_case;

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
        best = select_by(r_e.len(), best, |i| r_e[i][k]);
        out.push(best);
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
pub(super) fn with_params(bundle: &Bundle, opts: &DetectOptions) -> Result<Bundle, DetectError> {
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

pub(super) fn history_of(h: &RunHistory, name: String, every: usize) -> DetectionHistory {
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
pub(super) fn run_histories(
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
            mode: RunMode::OpenLoop,
            env: Default::default(),
        })
        .collect();
    let sim = SimSettings {
        dt_s: opts.dt_s,
        duration_s: opts.duration_s,
        t_gust_s: 0.0,
        exc_u_ail_rad: opts.exc_u_ail_rad,
        exc_t_s: opts.exc_t_s,
        exc_period_s: 0.0,
        defl_limit_rad: None,
        rate_limit_rad_s: None,
        noise: Default::default(),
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

/// Re-runs the evaluator (Eq. 19-20) and switching (Eq. 21-22) on residual histories `r[i][k]`,
/// with the engine's exact discretisation at `dt` [s] (the engine's own code,
/// [`crate::engine::evaluator`]): `x_e[k+1] = e^{-lambda dt} x_e + (1 -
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
    let evaluator = Evaluator::exact(ev, dt);
    let switching = Switching::exact(sw, dt);
    let ic = sw.initial_case.min(nc.saturating_sub(1));
    let mut det = Detector::new(nc, ic, switching.x1.unwrap_or([0.0; 2]));
    let mut re_out = vec![Vec::with_capacity(steps); nc];
    let mut s_out = vec![Vec::with_capacity(steps); nc];
    let mut r_now = vec![0.0; nc];
    for k in 0..steps {
        for i in 0..nc {
            r_now[i] = r[i][k];
        }
        det.step(&evaluator, &switching, &r_now);
        for i in 0..nc {
            re_out[i].push(det.r_e[i]);
            s_out[i].push(det.s[i]);
        }
    }
    (re_out, s_out)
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
}
