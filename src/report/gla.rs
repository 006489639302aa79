//! The GLA report of `sweep gla` (paper Fig. 12 and §IV): the bundle's controllers on the
//! full-order plants — Bode data open and closed loop, design objectives against the full-order
//! bounds, acceptance figures and controller poles, robustness over the mass grid — as CSV and SVG
//! text.

use super::plot::PALETTE;
use crate::bundle::Bundle;
use crate::lti::{Continuous, StateSpace};
use crate::synth::gla;
use std::fmt::Write as _;

/// The text of the GLA report files.
pub struct GlaReport {
    /// Fig. 12 data: |d_gust -> WRBM| open loop and per controller on its own case.
    pub bode_csv: String,
    /// Fig. 12 plot.
    pub bode_svg: String,
    /// Per controller on its case: objectives and acceptance figures.
    pub objectives_csv: String,
    /// Every controller on every grid plant.
    pub robustness_csv: String,
    /// Per controller, case and gust half-length 4..50 m: open- and closed-loop 1-cosine WRBM
    /// peaks, their ratio and whether the controller raises the load.
    pub gusts_csv: String,
    /// Summary lines.
    pub summary: String,
}

fn objectives_of(bundle: &Bundle, label: &str) -> String {
    bundle
        .provenance
        .extra
        .get("gla_objectives")
        .and_then(|o| o.get(label))
        .and_then(|d| d.get("objectives"))
        .and_then(|v| v.as_array())
        .map(|a| {
            a.iter()
                .filter_map(|o| {
                    Some(format!(
                        "{}={:.4}",
                        o.get("name")?.as_str()?,
                        o.get("value")?.as_f64()?
                    ))
                })
                .collect::<Vec<_>>()
                .join("; ")
        })
        .unwrap_or_default()
}

/// A number or an empty CSV field.
fn opt(v: Option<f64>) -> String {
    v.map_or(String::new(), |v| v.to_string())
}

/// The full-order lower bounds of the bundle's cases, rebuilt from the GLA spec and scales in its
/// provenance; `Err` with the reason when the bundle does not record them (a user's own bundle) or
/// the gamma-iteration fails (the report then leaves the columns empty and says why).
fn design_bounds(bundle: &Bundle) -> Result<Vec<gla::LowerBound>, String> {
    let extra = &bundle.provenance.extra;
    let spec_toml = extra
        .get("gla_spec_toml")
        .and_then(|v| v.as_str())
        .ok_or("the bundle's provenance has no gla_spec_toml")?;
    let spec = gla::GlaSpec::from_toml_str(spec_toml).map_err(|e| e.to_string())?;
    let sc: gla::Scales = extra
        .get("gla_scales")
        .ok_or("the bundle's provenance has no gla_scales".to_string())
        .and_then(|v| serde_json::from_value(v.clone()).map_err(|e| format!("gla_scales: {e}")))?;
    let plants = bundle.continuous_case_plants()?;
    let cases: Vec<(String, StateSpace<Continuous>)> = bundle
        .cases
        .iter()
        .zip(plants)
        .map(|(c, p)| (c.label.clone(), p.clone()))
        .collect();
    gla::lower_bounds(&cases, &sc, &spec).map_err(|e| e.to_string())
}

/// The continuous plant of a case or grid point (the GLA analyses are in continuous time).
fn continuous<'a>(
    p: &'a crate::bundle::System,
    what: &str,
) -> Result<&'a StateSpace<Continuous>, crate::lti::LtiError> {
    p.require_continuous(&format!("the plant of {what}"))
        .map_err(crate::lti::LtiError::Precondition)
}

/// Builds the GLA report from a bundle and its controllers (case controllers in case order, then
/// `robust` if any).
pub fn gla_report(
    bundle: &Bundle,
    ctrls: &[(String, StateSpace<Continuous>)],
) -> Result<GlaReport, crate::lti::LtiError> {
    let grid = crate::model::log_grid(0.1, 300.0, 400);
    // Bode: per case, open loop and its own controller (the robust one on the middle case too).
    let series = bode_series(bundle, ctrls, &grid)?;
    let bode = bode_csv(&grid, &series);
    let svg = loglog_svg(
        "|d_gust -> WRBM| [N m per m/s], open and closed loop (paper Fig. 12)",
        &grid,
        &series,
    );
    // Full-order lower bounds (DGKF) on the design models, when the bundle records how they were
    // built (spec and scales in its provenance).
    let bounds = design_bounds(bundle);
    let mut summary = String::new();
    match &bounds {
        Ok(b) => {
            for l in b {
                let _ = writeln!(
                    summary,
                    "full-order bound on {}: {:.4} (objective 1 alone {:.4}, stacked {:.4}; regularisation change {:.1e})",
                    l.label, l.bound, l.objective1, l.stacked, l.eps_change
                );
            }
        }
        Err(e) => {
            let _ = writeln!(summary, "full-order bound not computed: {e}");
        }
    }
    let bound_of = |kl: &str| -> Option<f64> {
        let b = bounds.as_ref().ok()?;
        if kl == "robust" {
            Some(b.iter().map(|l| l.bound).fold(0.0, f64::max))
        } else {
            b.iter().find(|l| l.label == kl).map(|l| l.bound)
        }
    };
    let f_of = |kl: &str| -> Option<f64> {
        bundle
            .provenance
            .extra
            .get("gla_objectives")?
            .get(kl)?
            .get("f")?
            .as_f64()
    };
    // Objectives and acceptance per controller on its own case (robust on every case).
    let obj = objectives_csv(bundle, ctrls, &bound_of, &f_of, &mut summary)?;
    // Robustness: every controller on every grid plant within the design range.
    let rob = robustness_csv(bundle, ctrls)?;
    let gusts = gusts_csv(bundle, ctrls, &mut summary)?;
    Ok(GlaReport {
        bode_csv: bode,
        bode_svg: svg,
        objectives_csv: obj,
        robustness_csv: rob,
        gusts_csv: gusts,
        summary,
    })
}

/// |d_gust -> WRBM| on `grid` per case: open loop, closed loop with its own controller, and with
/// the robust controller when there is one (`ctrls[nc]`).
fn bode_series(
    bundle: &Bundle,
    ctrls: &[(String, StateSpace<Continuous>)],
    grid: &[f64],
) -> Result<Vec<(String, Vec<f64>)>, crate::lti::LtiError> {
    let gust = crate::model::GUST_INPUT;
    let nc = bundle.cases.len();
    let mut series: Vec<(String, Vec<f64>)> = Vec::new();
    for (i, c) in bundle.cases.iter().enumerate() {
        let plant = continuous(&c.plant, &c.label)?;
        let iw = plant.output_index("wrbm")?;
        let ig = plant.input_index(gust)?;
        let ol: Vec<f64> = plant
            .freqresp_single(ig, iw, grid)
            .iter()
            .map(|h| h.norm())
            .collect();
        series.push((format!("ol_{}", c.label), ol));
        let cl = gla::closed_loop_full(plant, &ctrls[i].1)?;
        let jw = cl.output_index("wrbm")?;
        series.push((
            format!("cl_{}", c.label),
            cl.freqresp_single(0, jw, grid)
                .iter()
                .map(|h| h.norm())
                .collect(),
        ));
        if let Some((_, kr)) = ctrls.get(nc) {
            let clr = gla::closed_loop_full(plant, kr)?;
            series.push((
                format!("robust_{}", c.label),
                clr.freqresp_single(0, jw, grid)
                    .iter()
                    .map(|h| h.norm())
                    .collect(),
            ));
        }
    }
    Ok(series)
}

/// `gla_bode.csv`: one row per frequency, one column per series.
fn bode_csv(grid: &[f64], series: &[(String, Vec<f64>)]) -> String {
    let mut bode = String::from("omega_rad_s");
    for (n, _) in series {
        let _ = write!(bode, ",{n}_nm_per_mps");
    }
    bode.push('\n');
    for (k, w) in grid.iter().enumerate() {
        let _ = write!(bode, "{w}");
        for (_, v) in series {
            let _ = write!(bode, ",{}", v[k]);
        }
        bode.push('\n');
    }
    bode
}

/// `gla_objectives.csv`: objectives and acceptance figures per controller on its own case (the
/// robust controller on every case); one summary line per row is appended to `summary`.
fn objectives_csv(
    bundle: &Bundle,
    ctrls: &[(String, StateSpace<Continuous>)],
    bound_of: &dyn Fn(&str) -> Option<f64>,
    f_of: &dyn Fn(&str) -> Option<f64>,
    summary: &mut String,
) -> Result<String, crate::lti::LtiError> {
    let nc = bundle.cases.len();
    let mut obj = String::from(
        "controller,case,design_objectives,design_f,gamma_full,gamma_fixed_over_full,stable,spectral_abscissa_per_s,frf_peak_ol_nm_per_mps,frf_peak_cl_nm_per_mps,frf_peak_cl_rad_s,\
lowfreq_change_wrbm,lowfreq_change_theta,lowfreq_change_q,wrbm_cl_over_ol_max_0p3_5_rad_s,wrbm_cl_over_ol_max_rad_s,wrbm_change_below_0p3_rad_s,k_rolloff_300_over_peak,min_damping_1_20_rad_s,min_damping_wn_rad_s,\
phugoid_ol_wn_rad_s,phugoid_ol_zeta,phugoid_cl_wn_rad_s,phugoid_cl_zeta,controller_poles\n",
    );
    for (ki, ci) in pairs(nc, ctrls.len()) {
        let (kl, k) = &ctrls[ki];
        let c = &bundle.cases[ci];
        let an = gla::analyse(continuous(&c.plant, &c.label)?, k)?;
        let lf = |n: &str| {
            an.lowfreq_change
                .iter()
                .find(|(m, _)| m == n)
                .map_or(f64::NAN, |v| v.1)
        };
        let poles: Vec<String> = an
            .controller_poles
            .iter()
            .filter(|p| p.im >= 0.0)
            .map(|p| {
                if p.im > 0.0 {
                    format!("{:.4}{:+.4}j", p.re, p.im)
                } else {
                    format!("{:.4}", p.re)
                }
            })
            .collect();
        let _ = writeln!(
            obj,
            "{kl},{},\"{}\",{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},\"{}\"",
            c.label,
            objectives_of(bundle, kl),
            opt(f_of(kl)),
            opt(bound_of(kl)),
            opt(f_of(kl).zip(bound_of(kl)).map(|(f, b)| f / b)),
            an.stable,
            an.spectral_abscissa,
            an.frf_peak_ol,
            an.frf_peak_cl,
            an.frf_peak_cl_rad_s,
            lf("wrbm"),
            lf("theta"),
            lf("q"),
            an.wrbm_ratio_band,
            an.wrbm_ratio_band_rad_s,
            an.wrbm_change_below_band,
            an.rolloff_ratio_300,
            an.min_damping_below_20,
            an.min_damping_pole.map_or(f64::NAN, |p| p.wn_rad_s),
            an.phugoid_ol.map_or(f64::NAN, |p| p.wn_rad_s),
            an.phugoid_ol.map_or(f64::NAN, |p| p.zeta),
            an.phugoid_cl.map_or(f64::NAN, |p| p.wn_rad_s),
            an.phugoid_cl.map_or(f64::NAN, |p| p.zeta),
            poles.join(" ")
        );
        let _ = writeln!(
            summary,
            "{kl} on {}: stable {}, FRF peak {:.1} -> {:.1} N m/(m/s), |G_CL|/|G_OL| at most {:.3} over 0.3-5 rad/s (at {:.2}), |G_CL - G_OL| below 0.3 rad/s {:.3} of the peak, low-freq change wrbm {:.3} theta {:.3} q {:.3}, |K(300)|/peak {:.3}, min zeta(1-20 rad/s) {:.3}",
            c.label, an.stable, an.frf_peak_ol, an.frf_peak_cl, an.wrbm_ratio_band, an.wrbm_ratio_band_rad_s, an.wrbm_change_below_band, lf("wrbm"), lf("theta"), lf("q"), an.rolloff_ratio_300, an.min_damping_below_20
        );
    }
    Ok(obj)
}

/// The controller/case pairs of the report: each case controller on its case, the robust one (if
/// any, `ctrls[nc]`) on every case.
fn pairs(nc: usize, n_ctrls: usize) -> Vec<(usize, usize)> {
    let mut p: Vec<(usize, usize)> = (0..nc).map(|i| (i, i)).collect();
    if n_ctrls > nc {
        p.extend((0..nc).map(|i| (nc, i)));
    }
    p
}

/// `gla_gusts.csv`: per controller on its case(s), the 1-cosine WRBM peaks open and closed loop
/// for 24 half-lengths 4..50 m at 1 m/s (full-order plant, exact FOH at 1 ms); a row is `raised`
/// when the closed loop's peak exceeds the open loop's. One summary line per pair: the worst ratio,
/// where, and every raised length.
fn gusts_csv(
    bundle: &Bundle,
    ctrls: &[(String, StateSpace<Continuous>)],
    summary: &mut String,
) -> Result<String, crate::lti::LtiError> {
    let hs = gla::check_hgust_m();
    let mut csv = String::from(
        "controller,case,hgust_m,ol_peak_nm_per_mps,cl_peak_nm_per_mps,cl_over_ol,raised\n",
    );
    // The open loop of each case once, for its own controller and the robust one.
    let mut ol: Vec<Option<Vec<f64>>> = vec![None; bundle.cases.len()];
    for (ki, ci) in pairs(bundle.cases.len(), ctrls.len()) {
        let (kl, k) = &ctrls[ki];
        let c = &bundle.cases[ci];
        let plant = continuous(&c.plant, &c.label)?;
        let ol_case = match &ol[ci] {
            Some(p) => p,
            None => ol[ci].insert(gla::check_peaks(plant, bundle.airspeed_mps, &hs)?),
        };
        let rows = gla::gust_check_against(ol_case, plant, k, bundle.airspeed_mps, &hs)?;
        for r in &rows {
            let _ = writeln!(
                csv,
                "{kl},{},{},{},{},{},{}",
                c.label,
                r.hgust_m,
                r.ol_nm_per_mps,
                r.cl_nm_per_mps,
                r.ratio(),
                r.raises()
            );
        }
        // total_cmp orders NaN (a closed loop that blew up) above every ratio.
        let worst = rows
            .iter()
            .max_by(|a, b| a.ratio().total_cmp(&b.ratio()))
            .expect("24 lengths");
        let raised: Vec<String> = rows
            .iter()
            .filter(|r| r.raises())
            .map(|r| format!("{:.1}", r.hgust_m))
            .collect();
        let _ = writeln!(
            summary,
            "{kl} on {}: 1-cosine peak closed/open loop over H 4..50 m at most {:.3} (H = {:.1} m){}",
            c.label,
            worst.ratio(),
            worst.hgust_m,
            if raised.is_empty() {
                "; no gust raised".to_string()
            } else {
                format!("; RAISES the load at H = {} m", raised.join(", "))
            }
        );
    }
    Ok(csv)
}

/// `gla_robustness.csv`: every controller on every grid plant within the design mass range.
fn robustness_csv(
    bundle: &Bundle,
    ctrls: &[(String, StateSpace<Continuous>)],
) -> Result<String, crate::lti::LtiError> {
    let (lo, hi) = bundle
        .cases
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(l, h), c| {
            (l.min(c.tip_mass_kg), h.max(c.tip_mass_kg))
        });
    let mut rob = String::from("controller,tip_mass_kg,stable,spectral_abscissa_per_s,frf_peak_ol_nm_per_mps,frf_peak_cl_nm_per_mps,frf_peak_reduction_pct\n");
    for (kl, k) in ctrls {
        for g in bundle
            .mass_grid
            .iter()
            .filter(|g| g.tip_mass_kg >= lo - 1e-9 && g.tip_mass_kg <= hi + 1e-9)
        {
            let an = gla::analyse(continuous(&g.plant, &format!("{} kg", g.tip_mass_kg))?, k)?;
            let _ = writeln!(
                rob,
                "{kl},{},{},{},{},{},{}",
                g.tip_mass_kg,
                an.stable,
                an.spectral_abscissa,
                an.frf_peak_ol,
                an.frf_peak_cl,
                100.0 * (1.0 - an.frf_peak_cl / an.frf_peak_ol)
            );
        }
    }
    Ok(rob)
}

/// A log-log line plot of several series over `x`.
fn loglog_svg(title: &str, x: &[f64], series: &[(String, Vec<f64>)]) -> String {
    let (w, h, ml, mr, mt, mb) = (900.0, 520.0, 70.0, 190.0, 40.0, 50.0);
    let lx = |v: f64| v.max(1e-300).log10();
    let (x0, x1) = (lx(x[0]), lx(x[x.len() - 1]));
    let ys: Vec<f64> = series
        .iter()
        .flat_map(|(_, v)| v.iter().copied())
        .filter(|v| *v > 0.0)
        .collect();
    let y1 = ys
        .iter()
        .copied()
        .fold(f64::NEG_INFINITY, f64::max)
        .log10()
        .ceil();
    let y0 = (y1 - 4.0).max(
        ys.iter()
            .copied()
            .fold(f64::INFINITY, f64::min)
            .log10()
            .floor(),
    );
    let px = |v: f64| ml + (lx(v) - x0) / (x1 - x0) * (w - ml - mr);
    let py = |v: f64| mt + (y1 - lx(v).clamp(y0, y1)) / (y1 - y0) * (h - mt - mb);
    let colours = PALETTE;
    let mut s = format!(
        r#"<svg xmlns="http://www.w3.org/2000/svg" width="{w}" height="{h}" font-family="sans-serif" font-size="12"><rect width="100%" height="100%" fill="white"/><text x="{ml}" y="22" font-size="14">{title}</text>"#
    );
    for d in (x0.floor() as i32)..=(x1.ceil() as i32) {
        let v = 10f64.powi(d);
        if lx(v) < x0 || lx(v) > x1 {
            continue;
        }
        let _ = write!(
            s,
            r##"<line x1="{0}" x2="{0}" y1="{mt}" y2="{1}" stroke="#ddd"/><text x="{0}" y="{2}" text-anchor="middle">{v}</text>"##,
            px(v),
            h - mb,
            h - mb + 16.0
        );
    }
    for d in (y0 as i32)..=(y1 as i32) {
        let v = 10f64.powi(d);
        let _ = write!(
            s,
            r##"<line x1="{ml}" x2="{0}" y1="{1}" y2="{1}" stroke="#ddd"/><text x="{2}" y="{1}" text-anchor="end">{v}</text>"##,
            w - mr,
            py(v),
            ml - 4.0
        );
    }
    let _ = write!(
        s,
        r#"<text x="{}" y="{}" text-anchor="middle">omega [rad/s]</text>"#,
        (ml + w - mr) / 2.0,
        h - 12.0
    );
    for (k, (name, v)) in series.iter().enumerate() {
        let col = colours[k % colours.len()];
        let dash = if name.starts_with("ol_") {
            r#" stroke-dasharray="5,3""#
        } else {
            ""
        };
        let pts: Vec<String> = x
            .iter()
            .zip(v)
            .map(|(a, b)| format!("{:.1},{:.1}", px(*a), py(*b)))
            .collect();
        let _ = write!(
            s,
            r#"<polyline fill="none" stroke="{col}" stroke-width="1.5"{dash} points="{}"/>"#,
            pts.join(" ")
        );
        let yl = mt + 16.0 * k as f64;
        let _ = write!(
            s,
            r#"<line x1="{0}" x2="{1}" y1="{yl}" y2="{yl}" stroke="{col}" stroke-width="2"{dash}/><text x="{2}" y="{3}">{name}</text>"#,
            w - mr + 10.0,
            w - mr + 35.0,
            w - mr + 40.0,
            yl + 4.0
        );
    }
    s.push_str("</svg>\n");
    s
}
