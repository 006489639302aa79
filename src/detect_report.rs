//! Files of the detection study (the only writer of them): `detect_gap.csv` and
//! `detect_gap_grid.csv` with their heat map `detect_gap.svg` (paper Fig. 9), `detect_histories.csv`
//! with `detect_histories.svg` (paper Fig. 10, one panel per case) and `detect_study.csv` (one row per
//! study condition). Every file is written to a temporary name in the same directory and renamed
//! when complete (DESIGN.md §4.2), so an interrupted run leaves no half-written file that looks whole.
//! Hand-written CSV (shortest round-trip decimal for every number, empty cell for "none") and SVG 1.1.

// `!(hi > lo)` is deliberate: it also catches NaN ranges.
#![allow(clippy::neg_cmp_op_on_partial_ord)]

use crate::detect::{DetectionHistory, GapMatrix, StudyRow};
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

/// I/O errors of the detection report; the message names the file.
#[derive(Debug, thiserror::Error)]
pub enum DetectReportError {
    /// A file or directory could not be written.
    #[error("cannot write {}: {source}", path.display())]
    Io {
        /// The file (or its temporary name).
        path: PathBuf,
        /// The I/O error.
        source: std::io::Error,
    },
}

/// Writes `text` to `dir/name` (directory created if missing) through a temporary file and a
/// rename (`crate::io`).
fn write_atomic(dir: &Path, name: &str, text: &str) -> Result<PathBuf, DetectReportError> {
    let mut paths = crate::io::write_set_atomic(dir, &[(name, text.as_bytes())]).map_err(|e| {
        let (crate::io::WriteError::CreateDir { path, source }
        | crate::io::WriteError::Write { path, source }) = e;
        DetectReportError::Io { path, source }
    })?;
    Ok(paths.remove(0))
}

// Tip masses [kg] in cells are rounded to 1e-9 kg (`fmt_num`), so grid masses such as 3 x 0.075
// read `0.225`; other numbers are shortest round-trip (`num`).
use crate::format::{fmt_num as kg, num};

fn opt(v: Option<f64>) -> String {
    v.map_or_else(String::new, num)
}

// CSV text quoting (only when needed): the one escaper of the result files.
use crate::report::csv_field as cell;

// ---------------------------------------------------------------------------------------------
// Gap matrix
// ---------------------------------------------------------------------------------------------

/// `detect_gap.csv` body: one row per filter (`filter`, `filter_tip_mass_kg`, `filter_states`), one
/// column `hinf_<plant label>` per plant with `||R_ij||_inf` [residual per normalised input].
pub fn gap_csv(g: &GapMatrix) -> String {
    let mut s = String::from("filter,filter_tip_mass_kg,filter_states");
    for l in &g.plant_labels {
        let _ = write!(s, ",hinf_{}", cell(l));
    }
    s.push('\n');
    for (i, row) in g.hinf.iter().enumerate() {
        let _ = write!(
            s,
            "{},{},{}",
            cell(&g.filter_labels[i]),
            kg(g.filter_mass_kg[i]),
            g.filter_orders[i]
        );
        for v in row {
            let _ = write!(s, ",{}", num(*v));
        }
        s.push('\n');
    }
    s
}

use crate::report::plot::PALETTE;

/// Heat-map colour for t in [0, 1] (dark blue -> yellow).
fn heat(t: f64) -> String {
    let t = t.clamp(0.0, 1.0);
    let stops = [
        (0.0, (49.0, 54.0, 149.0)),
        (0.5, (116.0, 173.0, 209.0)),
        (0.75, (254.0, 224.0, 144.0)),
        (1.0, (215.0, 48.0, 39.0)),
    ];
    let mut k = 0;
    while k + 2 < stops.len() && t > stops[k + 1].0 {
        k += 1;
    }
    let (t0, c0) = stops[k];
    let (t1, c1) = stops[k + 1];
    let f = ((t - t0) / (t1 - t0)).clamp(0.0, 1.0);
    let mix = |a: f64, b: f64| (a + (b - a) * f).round() as u8;
    format!(
        "#{:02x}{:02x}{:02x}",
        mix(c0.0, c1.0),
        mix(c0.1, c1.1),
        mix(c0.2, c1.2)
    )
}

fn heat_panel(s: &mut String, g: &GapMatrix, x0: f64, y0: f64, size: f64, title: &str) {
    let (nr, nc) = (g.hinf.len(), g.plant_labels.len());
    let cw = size / nc.max(1) as f64;
    let ch = size / nr.max(1) as f64;
    // Colour scale: log10 of the off-diagonal values (numerical zeros shown in grey).
    let mut lo = f64::INFINITY;
    let mut hi = f64::NEG_INFINITY;
    let mut max_all = 0.0f64;
    for row in &g.hinf {
        for &v in row {
            max_all = max_all.max(v);
        }
    }
    let zero = |v: f64| v <= 1e-6 * max_all;
    for row in &g.hinf {
        for &v in row {
            if !zero(v) && v > 0.0 {
                lo = lo.min(v.log10());
                hi = hi.max(v.log10());
            }
        }
    }
    if !(hi > lo) {
        hi = lo + 1.0;
    }
    let _ = writeln!(
        s,
        r#"<text x="{:.1}" y="{:.1}" font-size="14" font-weight="bold">{title}</text>"#,
        x0,
        y0 - 36.0
    );
    let _ = writeln!(
        s,
        r#"<text x="{:.1}" y="{:.1}" font-size="11" text-anchor="middle">active plant j</text>"#,
        x0 + size / 2.0,
        y0 - 18.0
    );
    let _ = writeln!(
        s,
        r#"<text x="{:.1}" y="{:.1}" font-size="11" text-anchor="middle" transform="rotate(-90 {:.1} {:.1})">filter i</text>"#,
        x0 - 48.0,
        y0 + size / 2.0,
        x0 - 48.0,
        y0 + size / 2.0
    );
    for j in 0..nc {
        let _ = writeln!(
            s,
            r#"<text x="{:.1}" y="{:.1}" font-size="10" text-anchor="middle">{}</text>"#,
            x0 + (j as f64 + 0.5) * cw,
            y0 - 4.0,
            g.plant_labels[j]
        );
    }
    for (i, row) in g.hinf.iter().enumerate() {
        let _ = writeln!(
            s,
            r#"<text x="{:.1}" y="{:.1}" font-size="10" text-anchor="end">{}</text>"#,
            x0 - 4.0,
            y0 + (i as f64 + 0.5) * ch + 3.0,
            g.filter_labels[i]
        );
        for (j, &v) in row.iter().enumerate() {
            let (fill, txt) = if zero(v) {
                ("#dddddd".to_string(), format!("{v:.0e}"))
            } else {
                (heat((v.log10() - lo) / (hi - lo)), format!("{v:.3}"))
            };
            let _ = writeln!(
                s,
                r#"<rect x="{:.1}" y="{:.1}" width="{:.1}" height="{:.1}" fill="{fill}" stroke="white"/>"#,
                x0 + j as f64 * cw,
                y0 + i as f64 * ch,
                cw,
                ch
            );
            if nc <= 13 {
                let _ = writeln!(
                    s,
                    r#"<text x="{:.1}" y="{:.1}" font-size="{}" text-anchor="middle">{txt}</text>"#,
                    x0 + (j as f64 + 0.5) * cw,
                    y0 + (i as f64 + 0.5) * ch + 3.0,
                    if nc <= 5 { 11 } else { 8 }
                );
            }
        }
    }
}

/// Heat map of the design-case gap matrix and, if given, the grid one (side by side).
pub fn gap_svg(design: &GapMatrix, grid: Option<&GapMatrix>) -> String {
    let size = 300.0;
    let width = if grid.is_some() {
        2.0 * size + 220.0
    } else {
        size + 120.0
    };
    let height = size + 110.0;
    let mut s = format!(
        r#"<svg xmlns="http://www.w3.org/2000/svg" width="{width:.0}" height="{height:.0}" viewBox="0 0 {width:.0} {height:.0}" font-family="sans-serif">"#
    );
    s.push('\n');
    let _ = writeln!(s, r#"<rect width="100%" height="100%" fill="white"/>"#);
    heat_panel(
        &mut s,
        design,
        80.0,
        70.0,
        size,
        "||R_ij||_inf, design cases (Fig. 9)",
    );
    if let Some(g) = grid {
        heat_panel(
            &mut s,
            g,
            size + 180.0,
            70.0,
            size,
            "||R_ij||_inf, mass grid",
        );
    }
    let _ = writeln!(
        s,
        r#"<text x="10" y="{:.0}" font-size="10">colour: log10 of the gain (residual per normalised input); grey: numerical zero</text>"#,
        height - 10.0
    );
    s.push_str("</svg>\n");
    s
}

/// Writes `detect_gap.csv` (design cases), `detect_gap_grid.csv` (if `grid`) and `detect_gap.svg`.
pub fn write_gap(
    dir: &Path,
    design: &GapMatrix,
    grid: Option<&GapMatrix>,
) -> Result<Vec<PathBuf>, DetectReportError> {
    let mut out = vec![write_atomic(dir, "detect_gap.csv", &gap_csv(design))?];
    if let Some(g) = grid {
        out.push(write_atomic(dir, "detect_gap_grid.csv", &gap_csv(g))?);
    }
    out.push(write_atomic(dir, "detect_gap.svg", &gap_svg(design, grid))?);
    Ok(out)
}

// ---------------------------------------------------------------------------------------------
// Histories
// ---------------------------------------------------------------------------------------------

/// `detect_histories.csv` body: columns `case` (1-based), `t_s`, `r_1..r_N`, `re_1..re_N`, `s_1..s_N`.
pub fn histories_csv(hs: &[DetectionHistory]) -> String {
    let n = hs.first().map_or(0, |h| h.r.len());
    let mut s = String::from("case,t_s");
    for tag in ["r", "re", "s"] {
        for i in 1..=n {
            let _ = write!(s, ",{tag}_{i}");
        }
    }
    s.push('\n');
    for (c, h) in hs.iter().enumerate() {
        for k in 0..h.t_s.len() {
            let _ = write!(s, "{},{}", c + 1, num(h.t_s[k]));
            for series in [&h.r, &h.r_e, &h.s] {
                for v in series.iter() {
                    let _ = write!(s, ",{}", num(v[k]));
                }
            }
            s.push('\n');
        }
    }
    s
}

#[allow(clippy::too_many_arguments)]
fn plot_axes(
    s: &mut String,
    x0: f64,
    y0: f64,
    w: f64,
    h: f64,
    t: &[f64],
    series: &[Vec<f64>],
    ylabel: &str,
    fixed: Option<(f64, f64)>,
) {
    let (tmin, tmax) = (
        t.first().copied().unwrap_or(0.0),
        t.last().copied().unwrap_or(1.0),
    );
    let (mut lo, mut hi) = fixed.unwrap_or((f64::INFINITY, f64::NEG_INFINITY));
    if fixed.is_none() {
        for v in series.iter().flatten() {
            if v.is_finite() {
                lo = lo.min(*v);
                hi = hi.max(*v);
            }
        }
        if !(hi > lo) {
            lo -= 1.0;
            hi += 1.0;
        }
        let pad = 0.05 * (hi - lo);
        lo -= pad;
        hi += pad;
    }
    let px = |tt: f64| x0 + (tt - tmin) / (tmax - tmin).max(f64::MIN_POSITIVE) * w;
    let py = |v: f64| y0 + h - (v - lo) / (hi - lo) * h;
    let _ = writeln!(
        s,
        r##"<rect x="{x0:.1}" y="{y0:.1}" width="{w:.1}" height="{h:.1}" fill="none" stroke="#888"/>"##
    );
    let _ = writeln!(
        s,
        r#"<text x="{:.1}" y="{:.1}" font-size="10" text-anchor="end">{hi:.3e}</text>"#,
        x0 - 3.0,
        y0 + 8.0
    );
    let _ = writeln!(
        s,
        r#"<text x="{:.1}" y="{:.1}" font-size="10" text-anchor="end">{lo:.3e}</text>"#,
        x0 - 3.0,
        y0 + h
    );
    let _ = writeln!(
        s,
        r#"<text x="{x0:.1}" y="{:.1}" font-size="10" text-anchor="middle">{tmin}</text><text x="{:.1}" y="{:.1}" font-size="10" text-anchor="middle">{tmax}</text>"#,
        y0 + h + 11.0,
        x0 + w,
        y0 + h + 11.0
    );
    let _ = writeln!(
        s,
        r#"<text x="{:.1}" y="{:.1}" font-size="11">{ylabel}</text>"#,
        x0 + 4.0,
        y0 + 12.0
    );
    let stride = (t.len() / 1500).max(1);
    for (i, v) in series.iter().enumerate() {
        let mut pts = String::new();
        for k in (0..t.len())
            .step_by(stride)
            .chain(std::iter::once(t.len().saturating_sub(1)))
        {
            if k < v.len() && v[k].is_finite() {
                let _ = write!(pts, "{:.1},{:.1} ", px(t[k]), py(v[k].clamp(lo, hi)));
            }
        }
        let _ = writeln!(
            s,
            r#"<polyline fill="none" stroke="{}" stroke-width="1.2" points="{pts}"/>"#,
            PALETTE[i % PALETTE.len()]
        );
    }
}

/// `detect_histories.svg`: one panel per case (column), each with r_i, r_e,i and s_i over time.
pub fn histories_svg(hs: &[DetectionHistory], case_labels: &[String]) -> String {
    let (pw, ph) = (300.0, 130.0);
    let width = 90.0 + hs.len() as f64 * (pw + 90.0);
    let height = 80.0 + 3.0 * (ph + 30.0) + 40.0;
    let mut s = format!(
        r#"<svg xmlns="http://www.w3.org/2000/svg" width="{width:.0}" height="{height:.0}" viewBox="0 0 {width:.0} {height:.0}" font-family="sans-serif">"#
    );
    s.push('\n');
    let _ = writeln!(s, r#"<rect width="100%" height="100%" fill="white"/>"#);
    for (c, h) in hs.iter().enumerate() {
        let x0 = 90.0 + c as f64 * (pw + 90.0);
        let _ = writeln!(
            s,
            r#"<text x="{x0:.1}" y="30" font-size="14" font-weight="bold">{}</text>"#,
            h.name
        );
        plot_axes(
            &mut s,
            x0,
            50.0,
            pw,
            ph,
            &h.t_s,
            &h.r,
            "residuals r_i",
            None,
        );
        plot_axes(
            &mut s,
            x0,
            50.0 + ph + 30.0,
            pw,
            ph,
            &h.t_s,
            &h.r_e,
            "evaluated r_e,i (Eq. 19)",
            None,
        );
        plot_axes(
            &mut s,
            x0,
            50.0 + 2.0 * (ph + 30.0),
            pw,
            ph,
            &h.t_s,
            &h.s,
            "switching s_i (Eq. 21)",
            Some((-0.05, 1.05)),
        );
        let _ = writeln!(
            s,
            r#"<text x="{:.1}" y="{:.1}" font-size="11" text-anchor="middle">t [s]</text>"#,
            x0 + pw / 2.0,
            50.0 + 3.0 * (ph + 30.0) - 8.0
        );
    }
    let mut lx = 90.0;
    for (i, l) in case_labels.iter().enumerate() {
        let y = height - 14.0;
        let _ = writeln!(
            s,
            r#"<line x1="{lx:.1}" y1="{:.1}" x2="{:.1}" y2="{:.1}" stroke="{}" stroke-width="2"/>"#,
            y - 4.0,
            lx + 20.0,
            y - 4.0,
            PALETTE[i % PALETTE.len()]
        );
        let _ = writeln!(
            s,
            r#"<text x="{:.1}" y="{y:.1}" font-size="11">filter/case {} ({l})</text>"#,
            lx + 24.0,
            i + 1
        );
        lx += 160.0;
    }
    s.push_str("</svg>\n");
    s
}

/// Writes `detect_histories.csv` and `detect_histories.svg`.
pub fn write_histories(
    dir: &Path,
    hs: &[DetectionHistory],
    case_labels: &[String],
) -> Result<Vec<PathBuf>, DetectReportError> {
    Ok(vec![
        write_atomic(dir, "detect_histories.csv", &histories_csv(hs))?,
        write_atomic(dir, "detect_histories.svg", &histories_svg(hs, case_labels))?,
    ])
}

// ---------------------------------------------------------------------------------------------
// Study table
// ---------------------------------------------------------------------------------------------

/// `detect_study.csv` body, one row per condition: `condition`, `mass_trajectory`, `gust_h_m`,
/// `gust_amplitude_mps` (empty: no gust), `noise` (empty: none), `expected_case_end` (design case
/// nearest the final mass), `selected_case_end` (largest s_i at the end), `correct_end`, `t90_s`
/// (s of the expected case reaches 0.9), `last_switch_s`, `n_switches` (changes of s*, chattering),
/// `frac_correct` (share of the time after the excitation with s* = nearest case), `mean_lag_s`
/// (ramps: delay of s* behind the nearest case), `s_end_<case>` and `r_rms_<case>` per case.
pub fn study_csv(rows: &[StudyRow], case_labels: &[String]) -> String {
    let mut s = String::from(
        "condition,mass_trajectory,gust_h_m,gust_amplitude_mps,noise,expected_case_end,selected_case_end,correct_end,\
         t90_s,last_switch_s,n_switches,frac_correct,mean_lag_s",
    );
    for l in case_labels {
        let _ = write!(s, ",s_end_{}", cell(l));
    }
    for l in case_labels {
        let _ = write!(s, ",r_rms_{}", cell(l));
    }
    s.push('\n');
    let label = |i: usize| {
        case_labels
            .get(i)
            .cloned()
            .unwrap_or_else(|| format!("case{}", i + 1))
    };
    for r in rows {
        let m = &r.metrics;
        let (gh, ga) = r
            .condition
            .gust
            .map_or((String::new(), String::new()), |(h, a)| (num(h), num(a)));
        let noise = r
            .condition
            .noise
            .as_ref()
            .map_or_else(String::new, |n| n.label());
        let _ = write!(
            s,
            "{},{},{gh},{ga},{},{},{},{},{},{},{},{},{}",
            cell(&r.condition.name),
            cell(&r.mass_label),
            cell(&noise),
            cell(&label(m.expected_end)),
            cell(&label(m.winner_end)),
            m.winner_end == m.expected_end,
            opt(m.t90_s),
            opt(m.last_switch_s),
            m.n_switches,
            num(m.frac_correct),
            opt(m.mean_lag_s),
        );
        for v in &r.s_end {
            let _ = write!(s, ",{}", num(*v));
        }
        for v in &r.r_rms {
            let _ = write!(s, ",{}", num(*v));
        }
        s.push('\n');
    }
    s
}

/// Writes `detect_study.csv`.
pub fn write_study(
    dir: &Path,
    rows: &[StudyRow],
    case_labels: &[String],
) -> Result<Vec<PathBuf>, DetectReportError> {
    Ok(vec![write_atomic(
        dir,
        "detect_study.csv",
        &study_csv(rows, case_labels),
    )?])
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::detect::{DetectionMetrics, StudyCondition};
    use crate::engine::MassSpec;

    fn gm() -> GapMatrix {
        GapMatrix {
            filter_labels: vec!["450g".into(), "300g".into()],
            filter_mass_kg: vec![0.45, 0.3],
            plant_labels: vec!["450g".into(), "300g".into()],
            plant_mass_kg: vec![0.45, 0.3],
            hinf: vec![vec![1e-11, 1.0], vec![1.01, 2e-11]],
            exact: vec![vec![true; 2]; 2],
            filter_orders: vec![59, 58],
        }
    }

    #[test]
    fn gap_files_are_written_whole() {
        let dir = tempfile::tempdir().unwrap();
        let paths = write_gap(dir.path(), &gm(), Some(&gm())).unwrap();
        assert_eq!(paths.len(), 3);
        let csv = std::fs::read_to_string(dir.path().join("detect_gap.csv")).unwrap();
        assert_eq!(
            csv.lines().next().unwrap(),
            "filter,filter_tip_mass_kg,filter_states,hinf_450g,hinf_300g"
        );
        assert_eq!(csv.lines().nth(2).unwrap(), "300g,0.3,58,1.01,2e-11");
        let svg = std::fs::read_to_string(dir.path().join("detect_gap.svg")).unwrap();
        assert!(svg.starts_with("<svg") && svg.trim_end().ends_with("</svg>"));
        // No temporary file left behind.
        assert!(std::fs::read_dir(dir.path()).unwrap().all(|e| !e
            .unwrap()
            .file_name()
            .to_string_lossy()
            .starts_with('.')));
        // Round trip of the numbers.
        let v: f64 = csv
            .lines()
            .nth(1)
            .unwrap()
            .split(',')
            .nth(4)
            .unwrap()
            .parse()
            .unwrap();
        assert_eq!(v, 1.0);
    }

    #[test]
    fn histories_and_study_tables() {
        let h = DetectionHistory {
            name: "case 1 (450g)".into(),
            t_s: vec![0.0, 0.002],
            tip_mass_kg: vec![0.45, 0.45],
            r: vec![vec![0.0, 0.5], vec![0.0, 0.25]],
            r_e: vec![vec![0.0, 1.0], vec![0.0, 2.0]],
            s: vec![vec![1.0, 1.0], vec![0.0, 0.0]],
        };
        let csv = histories_csv(std::slice::from_ref(&h));
        let mut lines = csv.lines();
        assert_eq!(lines.next().unwrap(), "case,t_s,r_1,r_2,re_1,re_2,s_1,s_2");
        assert_eq!(lines.next().unwrap(), "1,0,0,0,0,0,1,0");
        assert_eq!(lines.next().unwrap(), "1,0.002,0.5,0.25,1,2,1,0");
        let svg = histories_svg(&[h], &["450g".into(), "300g".into()]);
        assert!(svg.contains("polyline") && svg.trim_end().ends_with("</svg>"));
        let row = StudyRow {
            condition: StudyCondition {
                name: "gust 450g".into(),
                mass: MassSpec::constant(0.45),
                gust: Some((8.0, 1.0)),
                noise: None,
                duration_s: 20.0,
            },
            mass_label: "450g".into(),
            metrics: DetectionMetrics {
                winner_end: 0,
                expected_end: 0,
                t90_s: Some(0.0),
                last_switch_s: None,
                n_switches: 0,
                frac_correct: 1.0,
                mean_lag_s: None,
            },
            s_end: vec![1.0, 0.0],
            r_rms: vec![0.0, 0.1],
        };
        let csv = study_csv(&[row], &["450g".into(), "300g".into()]);
        let mut lines = csv.lines();
        assert!(lines
            .next()
            .unwrap()
            .ends_with("mean_lag_s,s_end_450g,s_end_300g,r_rms_450g,r_rms_300g"));
        assert_eq!(
            lines.next().unwrap(),
            "gust 450g,450g,8,1,,450g,450g,true,0,,0,1,,1,0,0,0.1"
        );
    }
}
