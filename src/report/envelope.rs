//! Canonical row order and the WRBM envelopes over the swept gust half-lengths.

use super::{EnvelopeRow, ReportError, ScenarioRow, OPEN_LOOP, STATUS_OK};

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
    r.status == STATUS_OK && r.wrbm_peak_nm.is_finite() && r.wrbm_peak_ol_nm.is_finite()
}

/// WRBM envelopes (DESIGN.md §4.2): for each (mass trajectory, amplitude, controller mode), the maxima
/// over the swept H of the closed-loop and open-loop peaks of the same rows, where they occur, and
/// `reduction = 100 (1 - env_cl / env_ol)`. Rows whose status is not ok are left out and counted in
/// `n_flagged`; a group with no usable row has NaN values. Groups in canonical row order (mass
/// trajectory, amplitude, controller as they first appear by scenario id). Independent of the order
/// of `rows`.
pub fn envelopes(rows: &[ScenarioRow]) -> Vec<EnvelopeRow> {
    let rows = canonical(rows);
    let mut keys: Vec<(&str, &str, &str)> = Vec::new();
    for r in &rows {
        let k = (
            r.mass_trajectory.as_str(),
            r.amplitude_spec.as_str(),
            r.controller.as_str(),
        );
        if !keys.contains(&k) {
            keys.push(k);
        }
    }
    // Group order: mass trajectory, then amplitude, then controller, each by first appearance.
    let first = |f: &dyn Fn(&ScenarioRow) -> &str, v: &str| {
        rows.iter().position(|r| f(r) == v).unwrap_or(usize::MAX)
    };
    let order = controller_order(&rows);
    keys.sort_by_key(|(m, a, c)| {
        (
            first(&|r| r.mass_trajectory.as_str(), m),
            first(&|r| r.amplitude_spec.as_str(), a),
            order.iter().position(|o| o == c).unwrap_or(usize::MAX),
        )
    });
    keys.into_iter()
        .map(|(m, a, c)| {
            let group: Vec<&ScenarioRow> = rows
                .iter()
                .filter(|r| r.mass_trajectory == m && r.amplitude_spec == a && r.controller == c)
                .collect();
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
            }
        })
        .collect()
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
            status: STATUS_OK.into(),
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
        rows[2].status = "diverged".into(); // scenario 1 matched
        rows[2].wrbm_peak_nm = f64::NAN;
        let e = envelopes(&rows);
        assert_eq!((e[1].n_hgust, e[1].n_flagged), (2, 1));
        assert_eq!((e[1].wrbm_env_cl_nm, e[1].hgust_crit_cl_m), (235.0, 12.0));
        assert_eq!((e[1].wrbm_env_ol_nm, e[1].hgust_crit_ol_m), (233.0, 12.0));
        // Input order does not matter.
        let mut rev = rows.clone();
        rev.reverse();
        assert_eq!(envelopes(&rev), e);
    }
}
