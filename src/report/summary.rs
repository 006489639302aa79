//! The one-screen summary table of a run.

use super::envelope::controller_order;
use super::plot::amp_title;
use super::{EnvelopeRow, RunStatus, ScenarioRow};
use std::collections::BTreeSet;
use std::fmt::Write as _;

fn table(header: &[&str], body: &[Vec<String>], out: &mut String) {
    let mut w: Vec<usize> = header.iter().map(|h| h.len()).collect();
    for r in body {
        for (i, c) in r.iter().enumerate() {
            w[i] = w[i].max(c.chars().count());
        }
    }
    let line = |cells: Vec<&str>, out: &mut String| {
        let mut s = String::new();
        for (i, c) in cells.iter().enumerate() {
            // Text left, numbers right.
            let numeric = c
                .chars()
                .next()
                .is_some_and(|ch| ch.is_ascii_digit() || ch == '-');
            if i > 0 {
                s.push_str("  ");
            }
            if numeric && i > 0 {
                let _ = write!(s, "{c:>width$}", width = w[i]);
            } else {
                let _ = write!(s, "{c:<width$}", width = w[i]);
            }
        }
        out.push_str(s.trim_end());
        out.push('\n');
    };
    line(header.to_vec(), out);
    line(
        w.iter()
            .map(|&n| "-".repeat(n))
            .collect::<Vec<_>>()
            .iter()
            .map(String::as_str)
            .collect(),
        out,
    );
    for r in body {
        line(r.iter().map(String::as_str).collect(), out);
    }
}

fn f1(x: f64) -> String {
    if x.is_finite() {
        format!("{x:.1}")
    } else {
        "-".to_string()
    }
}

/// Rows in the full envelope table of [`summary_table`]; above it, one line per controller mode.
pub const SUMMARY_MAX_ROWS: usize = 24;

/// [`summary_table`] of a result set: its envelopes, of the load its run.json names.
pub fn summary_of_run(rows: &[ScenarioRow], info: &super::RunInfo) -> String {
    summary_table(rows, &super::envelopes(rows), &super::LoadLabel::of(info))
}

/// A one-screen plain-text summary: counts, then the envelope table (mass trajectory, amplitude,
/// mode, open- and closed-loop envelopes, reduction, critical H), or, for more than
/// [`SUMMARY_MAX_ROWS`] envelope rows, one line per mode with the minimum / median / maximum reduction
/// and the worst closed-loop envelope; the envelopes are of `load` (WRBM unless `--load`).
pub fn summary_table(
    rows: &[ScenarioRow],
    envelopes: &[EnvelopeRow],
    load: &super::LoadLabel,
) -> String {
    let unit = load.column_unit();
    let n_scen = rows
        .iter()
        .map(|r| r.scenario)
        .collect::<BTreeSet<_>>()
        .len();
    let modes = controller_order(rows);
    let modes: Vec<&String> = modes
        .iter()
        .filter(|m| rows.iter().any(|r| &r.controller == *m))
        .collect();
    let flagged = rows.iter().filter(|r| r.status != RunStatus::Ok).count();
    let mut out = format!(
        "{n_scen} scenarios x {} modes = {} runs, {flagged} flagged (status not ok)\n",
        modes.len(),
        rows.len()
    );
    if envelopes.len() <= SUMMARY_MAX_ROWS {
        // With noise or turbulence, the mass column names the environment too.
        let env = |e: &EnvelopeRow| {
            let mut label = crate::scenario::ScenarioEnv {
                noise_factor: e.noise_factor,
                turb_sigma_mps: e.turb_sigma_mps,
                turb_scale_m: e.turb_scale_m,
                seed: 0,
            }
            .label();
            if e.n_seeds > 1 {
                label = format!("{label}, {} seeds", e.n_seeds);
            }
            if label.is_empty() {
                e.mass_trajectory.clone()
            } else {
                format!("{} ({label})", e.mass_trajectory)
            }
        };
        let body: Vec<Vec<String>> = envelopes
            .iter()
            .map(|e| {
                vec![
                    env(e),
                    amp_title(&e.amplitude_spec),
                    e.controller.clone(),
                    f1(e.wrbm_env_ol_nm),
                    f1(e.wrbm_env_cl_nm),
                    f1(e.reduction_pct),
                    format!("{} / {}", f1(e.hgust_crit_ol_m), f1(e.hgust_crit_cl_m)),
                    if e.n_flagged > 0 {
                        format!("{} flagged", e.n_flagged)
                    } else {
                        String::new()
                    },
                ]
            })
            .collect();
        table(
            &[
                "mass",
                "amplitude",
                "controller",
                &format!("env OL {unit}"),
                &format!("env CL {unit}"),
                "reduction [%]",
                "H crit OL / CL [m]",
                "",
            ],
            &body,
            &mut out,
        );
    } else {
        let mut body = Vec::new();
        for m in &modes {
            let es: Vec<&EnvelopeRow> = envelopes
                .iter()
                .filter(|e| &e.controller == *m && e.reduction_pct.is_finite())
                .collect();
            if es.is_empty() {
                continue;
            }
            let mut red: Vec<f64> = es.iter().map(|e| e.reduction_pct).collect();
            red.sort_by(f64::total_cmp);
            let med = if red.len() % 2 == 1 {
                red[red.len() / 2]
            } else {
                0.5 * (red[red.len() / 2 - 1] + red[red.len() / 2])
            };
            let worst = es
                .iter()
                .copied()
                .max_by(|a, b| a.wrbm_env_cl_nm.total_cmp(&b.wrbm_env_cl_nm))
                .expect("non-empty");
            body.push(vec![
                m.to_string(),
                es.len().to_string(),
                format!("{} / {} / {}", f1(red[0]), f1(med), f1(red[red.len() - 1])),
                f1(worst.wrbm_env_cl_nm),
                format!(
                    "{}, {}, H = {} m",
                    worst.mass_trajectory,
                    amp_title(&worst.amplitude_spec),
                    f1(worst.hgust_crit_cl_m)
                ),
            ]);
        }
        table(
            &[
                "controller",
                "groups",
                "reduction min / median / max [%]",
                &format!("worst env CL {unit}"),
                "at",
            ],
            &body,
            &mut out,
        );
        let _ = writeln!(out, "({} envelope rows: see envelope.csv)", envelopes.len());
    }
    raised_lines(rows, &modes, &mut out);
    out
}

/// Per closed-loop mode, the swept gusts whose closed-loop peak exceeds the open-loop peak of the
/// same scenario: count and worst ratio (a GLA controller should never raise a load), or one line
/// saying none does.
fn raised_lines(rows: &[ScenarioRow], modes: &[&String], out: &mut String) {
    let mut any = false;
    let mut compared = 0usize;
    for m in modes.iter().filter(|m| m.as_str() != "open-loop") {
        let cmp: Vec<&ScenarioRow> = rows
            .iter()
            .filter(|r| &r.controller == *m && r.status == RunStatus::Ok)
            .filter(|r| r.wrbm_peak_ol_nm.is_finite() && r.wrbm_peak_ol_nm > 0.0)
            .collect();
        compared += cmp.len();
        let raised: Vec<&&ScenarioRow> = cmp
            .iter()
            .filter(|r| r.wrbm_peak_nm > r.wrbm_peak_ol_nm)
            .collect();
        let Some(worst) = raised.iter().max_by(|a, b| {
            (a.wrbm_peak_nm / a.wrbm_peak_ol_nm).total_cmp(&(b.wrbm_peak_nm / b.wrbm_peak_ol_nm))
        }) else {
            continue;
        };
        any = true;
        let _ = writeln!(
            out,
            "WARNING {m}: closed-loop peak above open loop on {} of {} runs (worst {:.3}x at H = {} m, {}, {})",
            raised.len(),
            cmp.len(),
            worst.wrbm_peak_nm / worst.wrbm_peak_ol_nm,
            f1(worst.hgust_m),
            worst.mass_trajectory,
            amp_title(&worst.amplitude_spec)
        );
    }
    if !any && compared > 0 {
        let _ = writeln!(
            out,
            "no closed-loop peak above its open loop's ({compared} runs compared)"
        );
    }
}
