//! Canonical row order and the WRBM envelopes over the swept gust half-lengths.

use super::{percentile, EnvelopeRow, ReportError, RunStatus, ScenarioRow, OPEN_LOOP};

/// Controller labels in run order: `open-loop` first, then the order of first appearance when the
/// rows are taken by scenario id.
pub(super) fn controller_order(rows: &[ScenarioRow]) -> Vec<String> {
    let mut by_id: Vec<&ScenarioRow> = rows.iter().collect();
    by_id.sort_by_key(|r| r.scenario);
    let mut order = vec![OPEN_LOOP.to_string()];
    for r in by_id {
        if !order.contains(&r.controller) {
            order.push(r.controller.clone());
        }
    }
    order
}

/// Rows in canonical order: scenario id, then controller mode in run order.
pub(super) fn canonical(rows: &[ScenarioRow]) -> Vec<ScenarioRow> {
    let order = controller_order(rows);
    let rank = |c: &str| order.iter().position(|o| o == c).unwrap_or(usize::MAX);
    let mut v = rows.to_vec();
    v.sort_by(|a, b| {
        a.scenario
            .cmp(&b.scenario)
            .then(rank(&a.controller).cmp(&rank(&b.controller)))
    });
    v
}

pub(super) fn check_unique(rows: &[ScenarioRow]) -> Result<(), ReportError> {
    for w in rows.windows(2) {
        if w[0].scenario == w[1].scenario && w[0].controller == w[1].controller {
            return Err(ReportError::Invalid {
                what: "scenario rows".into(),
                reason: format!(
                    "scenario {} under controller '{}' appears twice",
                    w[0].scenario, w[0].controller
                ),
            });
        }
    }
    Ok(())
}

pub(super) fn usable(r: &ScenarioRow) -> bool {
    r.status == RunStatus::Ok && r.wrbm_peak_nm.is_finite() && r.wrbm_peak_ol_nm.is_finite()
}

/// Group key of the envelopes: mass trajectory, amplitude, controller, and the environment (noise
/// factor and turbulence, as bit patterns); the realisations (seeds) of one environment share a
/// group.
type Key<'a> = (&'a str, &'a str, &'a str, [u64; 3]);

fn group_key(r: &ScenarioRow) -> Key<'_> {
    (
        r.mass_trajectory.as_str(),
        r.amplitude_spec.as_str(),
        r.controller.as_str(),
        [
            r.noise_factor.to_bits(),
            r.turb_sigma_mps.to_bits(),
            r.turb_scale_m.to_bits(),
        ],
    )
}

/// WRBM envelopes (DESIGN.md §4.2): for each (mass trajectory, amplitude, controller mode), the maxima
/// over the swept H (and realisations) of the closed-loop and open-loop peaks of the same rows, where
/// they occur, the means over realisations of each realisation's envelope, and
/// `reduction = 100 (1 - env_cl / env_ol)`. Rows whose status is not ok are left out and counted in
/// `n_flagged`; a group with no usable row has NaN values. Groups in canonical row order (mass
/// trajectory, amplitude, controller as they first appear by scenario id). Independent of the order
/// of `rows`.
pub fn envelopes(rows: &[ScenarioRow]) -> Vec<EnvelopeRow> {
    let rows = canonical(rows);
    let key = group_key;
    let mut keys: Vec<Key> = Vec::new();
    for r in &rows {
        let k = key(r);
        if !keys.contains(&k) {
            keys.push(k);
        }
    }
    // Group order: environment, mass trajectory, amplitude, controller, each by first appearance.
    let first = |f: &dyn Fn(&ScenarioRow) -> bool| rows.iter().position(f).unwrap_or(usize::MAX);
    let order = controller_order(&rows);
    keys.sort_by_key(|(m, a, c, e)| {
        (
            first(&|r| key(r).3 == *e),
            first(&|r| r.mass_trajectory == *m),
            first(&|r| r.amplitude_spec == *a),
            order.iter().position(|o| o == c).unwrap_or(usize::MAX),
        )
    });
    let out: Vec<(EnvelopeRow, [f64; 4])> = keys
        .into_iter()
        .map(|k| {
            let (m, a, c, _) = k;
            let group: Vec<&ScenarioRow> = rows.iter().filter(|r| key(r) == k).collect();
            let ok: Vec<&&ScenarioRow> = group.iter().filter(|r| usable(r)).collect();
            let argmax = |f: &dyn Fn(&ScenarioRow) -> f64| -> Option<&ScenarioRow> {
                let mut best: Option<&ScenarioRow> = None;
                for r in &ok {
                    if best.is_none_or(|b| f(r) > f(b)) {
                        best = Some(r);
                    }
                }
                best
            };
            let cl = argmax(&|r| r.wrbm_peak_nm);
            let ol = argmax(&|r| r.wrbm_peak_ol_nm);
            let (env_cl, h_cl) = cl.map_or((f64::NAN, f64::NAN), |r| (r.wrbm_peak_nm, r.hgust_m));
            let (env_ol, h_ol, amp) = ol.map_or((f64::NAN, f64::NAN, f64::NAN), |r| {
                (r.wrbm_peak_ol_nm, r.hgust_m, r.amplitude_mps)
            });
            // Per realisation: its envelope over H; then the mean over realisations.
            let mut seeds: Vec<u32> = ok.iter().map(|r| r.seed).collect();
            seeds.sort_unstable();
            seeds.dedup();
            // Each realisation's envelope over H.
            let envs = |f: &dyn Fn(&ScenarioRow) -> f64| -> Vec<f64> {
                seeds
                    .iter()
                    .map(|&s| {
                        ok.iter()
                            .filter(|r| r.seed == s)
                            .map(|r| f(r))
                            .fold(f64::NEG_INFINITY, f64::max)
                    })
                    .collect()
            };
            let mean_of = |v: &[f64]| v.iter().sum::<f64>() / v.len() as f64;
            let per_seed = |f: &dyn Fn(&ScenarioRow) -> f64| mean_of(&envs(f));
            let cl_envs = envs(&|r| r.wrbm_peak_nm);
            let ol_envs = envs(&|r| r.wrbm_peak_ol_nm);
            // Percentiles of the peak distribution over realisations (filled in below only when
            // some group has several).
            let pct = |v: &[f64], p: f64| {
                if v.len() > 1 {
                    percentile(v, p)
                } else {
                    f64::NAN
                }
            };
            let exceedance = [
                pct(&ol_envs, 0.5),
                pct(&ol_envs, 0.95),
                pct(&cl_envs, 0.5),
                pct(&cl_envs, 0.95),
            ];
            let cl_sd = if cl_envs.len() > 1 {
                let m = mean_of(&cl_envs);
                (cl_envs.iter().map(|x| (x - m) * (x - m)).sum::<f64>()
                    / (cl_envs.len() - 1) as f64)
                    .sqrt()
            } else {
                0.0
            };
            let mean = |f: &dyn Fn(&ScenarioRow) -> f64| -> f64 {
                ok.iter().map(|r| f(r)).sum::<f64>() / ok.len() as f64
            };
            let e = group.first().map_or((0.0, 0.0, 0.0), |r| {
                (r.noise_factor, r.turb_sigma_mps, r.turb_scale_m)
            });
            (
                EnvelopeRow {
                    mass_trajectory: m.to_string(),
                    amplitude_spec: a.to_string(),
                    amplitude_mps: amp,
                    controller: c.to_string(),
                    wrbm_env_ol_nm: env_ol,
                    wrbm_env_cl_nm: env_cl,
                    reduction_pct: 100.0 * (1.0 - env_cl / env_ol),
                    hgust_crit_ol_m: h_ol,
                    hgust_crit_cl_m: h_cl,
                    n_hgust: ok.len(),
                    n_flagged: group.len() - ok.len(),
                    noise_factor: e.0,
                    turb_sigma_mps: e.1,
                    turb_scale_m: e.2,
                    n_seeds: seeds.len(),
                    wrbm_env_ol_mean_nm: per_seed(&|r| r.wrbm_peak_ol_nm),
                    wrbm_env_cl_mean_nm: per_seed(&|r| r.wrbm_peak_nm),
                    wrbm_rms_ol_mean_nm: mean(&|r| r.wrbm_rms_ol_nm),
                    wrbm_rms_cl_mean_nm: mean(&|r| r.wrbm_rms_nm),
                    wrbm_env_cl_sd_nm: cl_sd,
                    wrbm_rms_psd_nm: group.first().map_or(f64::NAN, |r| r.wrbm_rms_psd_nm),
                    wrbm_env_ol_p50_nm: None,
                    wrbm_env_ol_p95_nm: None,
                    wrbm_env_cl_p50_nm: None,
                    wrbm_env_cl_p95_nm: None,
                },
                exceedance,
            )
        })
        .collect();
    // The exceedance columns exist only when some group has more than one realisation, so a file
    // without realisations keeps exactly the columns of ENVELOPE_COLUMNS.
    let multi = out.iter().any(|(e, _)| e.n_seeds > 1);
    out.into_iter()
        .map(|(mut e, x)| {
            if multi {
                e.wrbm_env_ol_p50_nm = Some(x[0]);
                e.wrbm_env_ol_p95_nm = Some(x[1]);
                e.wrbm_env_cl_p50_nm = Some(x[2]);
                e.wrbm_env_cl_p95_nm = Some(x[3]);
            }
            e
        })
        .collect()
}

/// The header of `envelope.csv` for these rows: [`super::ENVELOPE_COLUMNS`], then
/// [`super::EXCEEDANCE_COLUMNS`] when the rows carry them (some group with `n_seeds > 1`).
pub(super) fn envelope_header(rows: &[EnvelopeRow]) -> Vec<&'static str> {
    let mut h = super::ENVELOPE_COLUMNS.to_vec();
    if rows.iter().any(|e| e.wrbm_env_cl_p50_nm.is_some()) {
        h.extend(super::EXCEEDANCE_COLUMNS);
    }
    h
}

#[cfg(test)]
mod tests {
    use super::*;

    fn row(id: usize, h: f64, mass: &str, ctl: &str, peak: f64, ol: f64) -> ScenarioRow {
        ScenarioRow {
            scenario: id,
            hgust_m: h,
            amplitude_mps: 1.0,
            amplitude_spec: "1".into(),
            mass_trajectory: mass.into(),
            tip_mass_at_gust_kg: 0.45,
            controller: ctl.into(),
            wrbm_peak_nm: peak,
            wrbm_peak_pos_nm: peak,
            wrbm_peak_neg_nm: -0.5 * peak,
            wrbm_peak_ol_nm: ol,
            reduction_pct: 100.0 * (1.0 - peak / ol),
            case_selected_at_gust: String::new(),
            status: RunStatus::Ok,
            seed: 0,
            noise_factor: 0.0,
            turb_sigma_mps: 0.0,
            turb_scale_m: 0.0,
            wrbm_rms_nm: 0.0,
            wrbm_rms_ol_nm: 0.0,
            wrbm_rms_psd_nm: 0.0,
        }
    }

    /// Hand computation: OL peaks 210/271/233 at H = 4/8/12 (reference NOTE §1.10, 450 g), CL peaks
    /// 200/240/235: env_ol = 271 at 8 m, env_cl = 240 at 8 m, reduction = 100 (1 - 240/271).
    #[test]
    fn envelope_by_hand() {
        let ol = [210.0, 271.0, 233.0];
        let cl = [200.0, 240.0, 235.0];
        let mut rows = Vec::new();
        for (i, h) in [4.0, 8.0, 12.0].iter().enumerate() {
            rows.push(row(i, *h, "450g", "matched", cl[i], ol[i]));
            rows.push(row(i, *h, "450g", OPEN_LOOP, ol[i], ol[i]));
        }
        let e = envelopes(&rows);
        assert_eq!(e.len(), 2);
        assert_eq!(e[0].controller, OPEN_LOOP); // open loop first whatever the input order
        assert_eq!(e[0].reduction_pct, 0.0);
        let m = &e[1];
        assert_eq!((m.wrbm_env_ol_nm, m.hgust_crit_ol_m), (271.0, 8.0));
        assert_eq!((m.wrbm_env_cl_nm, m.hgust_crit_cl_m), (240.0, 8.0));
        assert!((m.reduction_pct - 100.0 * (1.0 - 240.0 / 271.0)).abs() < 1e-12);
        // A flagged row is left out and counted.
        rows[2].status = RunStatus::Diverged; // scenario 1 matched
        rows[2].wrbm_peak_nm = f64::NAN;
        let e = envelopes(&rows);
        assert_eq!((e[1].n_hgust, e[1].n_flagged), (2, 1));
        assert_eq!((e[1].wrbm_env_cl_nm, e[1].hgust_crit_cl_m), (235.0, 12.0));
        assert_eq!((e[1].wrbm_env_ol_nm, e[1].hgust_crit_ol_m), (233.0, 12.0));
        // Input order does not matter.
        let mut rev = rows.clone();
        rev.reverse();
        assert_eq!(envelopes(&rev), e);
        // One realisation: no exceedance columns.
        assert!(e.iter().all(|r| r.wrbm_env_cl_p50_nm.is_none()));
        assert_eq!(envelope_header(&e), super::super::ENVELOPE_COLUMNS.to_vec());
    }

    #[test]
    fn percentile_type_7_known_answers() {
        // Hyndman & Fan type 7 (R quantile(type = 7), numpy.percentile default), by hand:
        // [1, 2, 3, 4]: p = 0.5 -> h = 1.5 (0-based) -> 2.5; p = 0.95 -> h = 2.85 -> 3.85.
        let x = [4.0, 1.0, 3.0, 2.0];
        assert_eq!(percentile(&x, 0.5), 2.5);
        assert!((percentile(&x, 0.95) - 3.85).abs() < 1e-12);
        assert_eq!(percentile(&x, 0.0), 1.0);
        assert_eq!(percentile(&x, 1.0), 4.0);
        // Odd n: the median is the middle value; one value is every quantile.
        assert_eq!(percentile(&[5.0, 1.0, 3.0], 0.5), 3.0);
        assert_eq!(percentile(&[7.0], 0.95), 7.0);
        assert!(percentile(&[], 0.5).is_nan());
        assert!(percentile(&[1.0, f64::NAN], 0.5).is_nan());
        assert!(percentile(&x, 1.5).is_nan());
    }

    /// Four realisations at two H each: each realisation's envelope is its max over H; by hand, CL
    /// envelopes 100, 130, 110, 120 (sorted 100, 110, 120, 130): p50 = 115, p95 = 120 + 0.85 * 10 =
    /// 128.5; OL envelopes 200, 260, 220, 240: p50 = 230, p95 = 240 + 0.85 * 20 = 257. A one-seed
    /// group in the same file gets NaN.
    #[test]
    fn exceedance_percentiles_by_hand() {
        let cl = [100.0, 130.0, 110.0, 120.0];
        let ol = [200.0, 260.0, 220.0, 240.0];
        let mut rows = Vec::new();
        let mut id = 0;
        for (s, (c, o)) in cl.iter().zip(&ol).enumerate() {
            for (h, f) in [(4.0, 0.9), (8.0, 1.0)] {
                let mut r = row(id, h, "450g", "matched", c * f, o * f);
                r.seed = s as u32 + 1;
                r.noise_factor = 1.0;
                rows.push(r);
                id += 1;
            }
        }
        rows.push(row(id, 4.0, "450g", "matched", 90.0, 190.0)); // quiet, seed 0
        let e = envelopes(&rows);
        assert_eq!(e.len(), 2);
        let noisy = e.iter().find(|r| r.n_seeds == 4).unwrap();
        assert_eq!(noisy.wrbm_env_cl_p50_nm, Some(115.0));
        assert!((noisy.wrbm_env_cl_p95_nm.unwrap() - 128.5).abs() < 1e-9);
        assert_eq!(noisy.wrbm_env_ol_p50_nm, Some(230.0));
        assert!((noisy.wrbm_env_ol_p95_nm.unwrap() - 257.0).abs() < 1e-9);
        assert_eq!(noisy.wrbm_env_cl_nm, 130.0);
        let quiet = e.iter().find(|r| r.n_seeds == 1).unwrap();
        assert!(quiet.wrbm_env_cl_p50_nm.unwrap().is_nan());
        let h = envelope_header(&e);
        assert_eq!(h.len(), 25);
        assert_eq!(&h[21..], &super::super::EXCEEDANCE_COLUMNS);
        // The CSV has the columns in that order, and the values at the end.
        let bytes = super::super::csv::csv_bytes(&e, &h, "envelope.csv").unwrap();
        let text = String::from_utf8(bytes).unwrap();
        let line = text.lines().find(|l| l.contains(",4,")).unwrap();
        let last: Vec<f64> = line
            .rsplit(',')
            .take(4)
            .map(|v| v.parse().unwrap())
            .collect();
        let want = [128.5, 115.0, 257.0, 230.0];
        assert!(
            last.iter().zip(want).all(|(a, b)| (a - b).abs() < 1e-9),
            "{line}"
        );
        assert!(text.lines().next().unwrap().ends_with("wrbm_rms_psd_nm,wrbm_env_ol_p50_nm,wrbm_env_ol_p95_nm,wrbm_env_cl_p50_nm,wrbm_env_cl_p95_nm"));
    }
}
