//! The command-line grammar of the axes (DESIGN.md §4.1): RANGE lists (`--hgust 4..20`), masses and
//! ramps (`--mass`), design cases (`--cases`), controller modes (`--controller`), amplitudes
//! (`--amplitude`), angles and rates. The `*_as` variants name a scenario-file field instead of
//! the flag.

use super::axes::{mass_label, AmplitudeSpec, ControllerMode, MassTrajectory, MAX_TIP_MASS_KG};
use super::error::{parse_err, ScenarioError};
use super::tokens::{
    first_close_pair, fmt_num, linspace, number, parse_angle_value, parse_seconds,
};
use crate::gust;

/// Number of values of `a..b` without an explicit count: the paper's ten gusts (Fig. 14).
pub const DEFAULT_RANGE_COUNT: usize = 10;

/// Largest number of values one axis may have (guards against `4..20:1e9`-style typos).
pub const MAX_AXIS_VALUES: usize = 100_000;

/// Parses a RANGE of the command-line grammar (DESIGN.md §4.1) into positive values.
///
/// Items separated by commas; each item is a number (`8`), or a range `a..b` (ten values evenly
/// spaced from a to b inclusive, the paper's ten gusts) or `a..b:N` (N values, N >= 2). So `4..20`,
/// `4..20:17`, `4,8,12` and `4..8:3,20` are all valid. Reversed (`20..4`) or empty (`4..4`, ``)
/// ranges, non-finite, zero or negative values and duplicates are errors naming `what` (e.g.
/// `--hgust`) and the text. The order of the values is the order given.
pub fn parse_range(s: &str, what: &str) -> Result<Vec<f64>, ScenarioError> {
    let err = |reason: String| parse_err(what, s, reason);
    let t = s.trim();
    if t.is_empty() {
        return Err(err(
            "empty: give a number, a list such as 4,8,12 or a range such as 4..20 or 4..20:17"
                .into(),
        ));
    }
    let mut out: Vec<f64> = Vec::new();
    for item in t.split(',') {
        let item = item.trim();
        if item.is_empty() {
            return Err(err("empty item in the list".into()));
        }
        if let Some((a, rest)) = item.split_once("..") {
            let (b, count) = match rest.split_once(':') {
                Some((b, c)) => (b, Some(c)),
                None => (rest, None),
            };
            let a = number(a).map_err(&err)?;
            let b = number(b).map_err(&err)?;
            let n = match count {
                None => DEFAULT_RANGE_COUNT,
                Some(c) => c.trim().parse::<usize>().map_err(|_| {
                    err(format!(
                        "count '{}' after ':' must be a whole number",
                        c.trim()
                    ))
                })?,
            };
            if a > b {
                return Err(err(format!(
                    "range is reversed (start {a} > end {b}); write {b}..{a}"
                )));
            }
            if a == b {
                return Err(err(format!(
                    "range {a}..{b} is empty; give a single number instead"
                )));
            }
            if n < 2 {
                return Err(err(format!("a range needs a count of at least 2, got {n}")));
            }
            if out.len() + n > MAX_AXIS_VALUES {
                return Err(err(format!("more than {MAX_AXIS_VALUES} values")));
            }
            out.extend(linspace(a, b, n));
        } else {
            out.push(number(item).map_err(&err)?);
            if out.len() > MAX_AXIS_VALUES {
                return Err(err(format!("more than {MAX_AXIS_VALUES} values")));
            }
        }
    }
    if let Some(&v) = out.iter().find(|&&v| v <= 0.0) {
        return Err(err(format!("values must be positive, got {v}")));
    }
    if let Some(i) = first_close_pair(&out) {
        return Err(err(format!("value {} appears twice", out[i])));
    }
    Ok(out)
}

/// Parses a mass with its unit, `375g` or `0.375kg`, into kg; must lie in 0..=0.9 kg.
fn parse_mass_value(tok: &str) -> Result<f64, String> {
    let t = tok.trim();
    let (num, scale) = if let Some(n) = t.strip_suffix("kg") {
        (n, 1.0)
    } else if let Some(n) = t.strip_suffix('g') {
        (n, 1e-3)
    } else {
        return Err(format!(
            "mass '{t}' needs a unit: write e.g. 375g or 0.375kg"
        ));
    };
    let kg = number(num)? * scale;
    if !(0.0..=MAX_TIP_MASS_KG).contains(&kg) {
        return Err(format!(
            "tip mass {} is outside 0..={}g",
            mass_label(kg),
            fmt_num(MAX_TIP_MASS_KG * 1000.0)
        ));
    }
    Ok(kg)
}

fn parse_one_mass(item: &str) -> Result<MassTrajectory, String> {
    let item = item.trim();
    let Some(body) = item.strip_prefix("ramp:") else {
        return Ok(MassTrajectory::Constant {
            tip_mass_kg: parse_mass_value(item)?,
        });
    };
    let grammar = "a ramp is ramp:<from>..<to>@<duration>s[+<start>s], e.g. ramp:450g..150g@60s+5s";
    let (masses, times) = body
        .split_once('@')
        .ok_or_else(|| format!("missing '@<duration>s': {grammar}"))?;
    let (from, to) = masses
        .split_once("..")
        .ok_or_else(|| format!("missing '..' between the masses: {grammar}"))?;
    let (dur, start) = match times.split_once('+') {
        Some((d, s)) => (d, Some(s)),
        None => (times, None),
    };
    let from_kg = parse_mass_value(from)?;
    let to_kg = parse_mass_value(to)?;
    let duration_s = parse_seconds(dur)?;
    if duration_s <= 0.0 {
        return Err(format!(
            "ramp duration must be positive, got {duration_s} s"
        ));
    }
    let t_start_s = match start {
        Some(s) => parse_seconds(s)?,
        None => 0.0,
    };
    if t_start_s < 0.0 {
        return Err(format!(
            "ramp start must not be negative, got {t_start_s} s"
        ));
    }
    Ok(MassTrajectory::Ramp {
        from_kg,
        to_kg,
        t_start_s,
        duration_s,
    })
}

/// Parses `--mass`: a comma-separated list of constant masses (`375g`, `0.375kg`) and linear ramps
/// (`ramp:450g..150g@60s`: 450 g to 150 g over 60 s from t = 0; `ramp:450g..150g@60s+5s`: starting at
/// 5 s). Every mass must lie in 0..=0.9 kg.
pub fn parse_mass(s: &str) -> Result<Vec<MassTrajectory>, ScenarioError> {
    parse_mass_as(s, "--mass")
}

pub(super) fn parse_mass_as(s: &str, what: &str) -> Result<Vec<MassTrajectory>, ScenarioError> {
    if s.trim().is_empty() {
        return Err(parse_err(
            what,
            s,
            "empty: give masses such as 375g or ramps such as ramp:450g..150g@60s",
        ));
    }
    s.split(',')
        .map(|item| parse_one_mass(item).map_err(|r| parse_err(what, s, r)))
        .collect()
}

/// Parses `--cases`: `all`, `none`, 1-based case numbers `1,2,3`, or case labels `450g,300g,150g`
/// (labels compared without regard to case). Unknown cases and duplicates are errors listing the
/// bundle's cases.
pub fn parse_cases(s: &str, case_labels: &[String]) -> Result<Vec<MassTrajectory>, ScenarioError> {
    parse_cases_as(s, case_labels, "--cases")
}

pub(super) fn case_list(case_labels: &[String]) -> String {
    if case_labels.is_empty() {
        return "the bundle has no design cases".to_string();
    }
    let l: Vec<String> = case_labels
        .iter()
        .enumerate()
        .map(|(i, c)| format!("{} = {c}", i + 1))
        .collect();
    format!("the bundle's cases are {}", l.join(", "))
}

fn find_case(tok: &str, case_labels: &[String]) -> Option<usize> {
    let t = tok.trim();
    if let Ok(k) = t.parse::<usize>() {
        return (1..=case_labels.len()).contains(&k).then(|| k - 1);
    }
    case_labels.iter().position(|c| c.eq_ignore_ascii_case(t))
}

pub(super) fn parse_cases_as(
    s: &str,
    case_labels: &[String],
    what: &str,
) -> Result<Vec<MassTrajectory>, ScenarioError> {
    let t = s.trim();
    if t.eq_ignore_ascii_case("all") {
        return Ok((0..case_labels.len()).map(MassTrajectory::Case).collect());
    }
    if t.eq_ignore_ascii_case("none") {
        return Ok(Vec::new());
    }
    if t.is_empty() {
        return Err(parse_err(
            what,
            s,
            format!(
                "empty: give all, none, case numbers or labels; {}",
                case_list(case_labels)
            ),
        ));
    }
    let mut out: Vec<usize> = Vec::new();
    for item in t.split(',') {
        let i = find_case(item, case_labels).ok_or_else(|| {
            parse_err(
                what,
                s,
                format!("unknown case '{}'; {}", item.trim(), case_list(case_labels)),
            )
        })?;
        if out.contains(&i) {
            return Err(parse_err(
                what,
                s,
                format!("case '{}' appears twice", item.trim()),
            ));
        }
        out.push(i);
    }
    Ok(out.into_iter().map(MassTrajectory::Case).collect())
}

/// Parses `--controller`: a comma-separated list of `open-loop`, `matched`, `mmac`, `fixed:<case>`
/// (case number `fixed:1` or label `fixed:450g`). Unknown modes and duplicates are errors.
pub fn parse_controllers(
    s: &str,
    case_labels: &[String],
) -> Result<Vec<ControllerMode>, ScenarioError> {
    parse_controllers_as(s, case_labels, "--controller")
}

pub(super) fn parse_controllers_as(
    s: &str,
    case_labels: &[String],
    what: &str,
) -> Result<Vec<ControllerMode>, ScenarioError> {
    if s.trim().is_empty() {
        return Err(parse_err(
            what,
            s,
            "empty: give open-loop, matched, mmac or fixed:<case>",
        ));
    }
    let mut out = Vec::new();
    for item in s.split(',') {
        let it = item.trim();
        let mode = match it.to_ascii_lowercase().as_str() {
            "open-loop" => ControllerMode::OpenLoop,
            "matched" => ControllerMode::Matched,
            "mmac" => ControllerMode::Mmac,
            "robust" => ControllerMode::Robust,
            _ => {
                if let Some(c) = it.strip_prefix("fixed:") {
                    let i = find_case(c, case_labels).ok_or_else(|| {
                        parse_err(
                            what,
                            s,
                            format!(
                                "unknown case '{}' in '{it}'; {}",
                                c.trim(),
                                case_list(case_labels)
                            ),
                        )
                    })?;
                    ControllerMode::Fixed(i)
                } else {
                    return Err(parse_err(
                        what,
                        s,
                        format!("unknown controller mode '{it}'; modes are open-loop, matched, mmac, robust, fixed:<case>"),
                    ));
                }
            }
        };
        if out.contains(&mode) {
            return Err(parse_err(what, s, format!("mode '{it}' appears twice")));
        }
        out.push(mode);
    }
    Ok(out)
}

/// Parses `--amplitude`: comma-separated items, each a number or RANGE in m/s (`1`, `0.5..2:4`),
/// a percentage of the airspeed (`2%U`), or the CS-25 design gust `cs25` (U_ref = 17.07 m/s, F_g = 1),
/// `cs25:<U_ref m/s>` or `cs25:<U_ref m/s>:<F_g>`.
pub fn parse_amplitudes(s: &str) -> Result<Vec<AmplitudeSpec>, ScenarioError> {
    parse_amplitudes_as(s, "--amplitude")
}

pub(super) fn parse_amplitudes_as(
    s: &str,
    what: &str,
) -> Result<Vec<AmplitudeSpec>, ScenarioError> {
    if s.trim().is_empty() {
        return Err(parse_err(
            what,
            s,
            "empty: give amplitudes in m/s (1, 0.5..2:4), 2%U or cs25[:U_ref[:F_g]]",
        ));
    }
    let mut out: Vec<AmplitudeSpec> = Vec::new();
    let mut labels = std::collections::HashSet::new();
    for item in s.split(',') {
        let it = item.trim();
        let lower = it.to_ascii_lowercase();
        let new: Vec<AmplitudeSpec> = if let Some(rest) = lower.strip_prefix("cs25") {
            let parts: Vec<&str> = if rest.is_empty() {
                vec![]
            } else {
                rest.strip_prefix(':')
                    .ok_or_else(|| {
                        parse_err(
                            what,
                            s,
                            format!("'{it}': write cs25, cs25:<U_ref> or cs25:<U_ref>:<F_g>"),
                        )
                    })?
                    .split(':')
                    .collect()
            };
            if parts.len() > 2 {
                return Err(parse_err(
                    what,
                    s,
                    format!("'{it}': write cs25, cs25:<U_ref> or cs25:<U_ref>:<F_g>"),
                ));
            }
            let u_ref_mps = match parts.first() {
                Some(p) => number(p).map_err(|r| parse_err(what, s, r))?,
                None => gust::CS25_U_REF_SEA_LEVEL_MPS,
            };
            let f_g = match parts.get(1) {
                Some(p) => number(p).map_err(|r| parse_err(what, s, r))?,
                None => 1.0,
            };
            vec![AmplitudeSpec::Cs25 { u_ref_mps, f_g }]
        } else if it == "0" {
            // No 1-cosine gust: turbulence alone (checked against --turbulence by the spec).
            vec![AmplitudeSpec::Mps(0.0)]
        } else if let Some(p) = lower.strip_suffix("%u") {
            vec![AmplitudeSpec::FractionOfAirspeed(
                number(p).map_err(|r| parse_err(what, s, r))? / 100.0,
            )]
        } else {
            parse_range(it, what)
                .map_err(|e| match e {
                    ScenarioError::Parse { reason, .. } => parse_err(what, s, reason),
                    other => other,
                })?
                .into_iter()
                .map(AmplitudeSpec::Mps)
                .collect()
        };
        for a in new {
            a.check().map_err(|r| parse_err(what, s, r))?;
            if !labels.insert(a.label()) {
                return Err(parse_err(
                    what,
                    s,
                    format!("amplitude {} appears twice", a.label()),
                ));
            }
            out.push(a);
        }
    }
    Ok(out)
}

/// Parses an angle with its unit (`20deg`, `0.35rad`) into rad; `what` names the flag in errors.
pub fn parse_angle(s: &str, what: &str) -> Result<f64, ScenarioError> {
    parse_angle_value(s).map_err(|r| parse_err(what, s, r))
}

/// Parses an angular rate with its unit (`200deg/s`, `3.5rad/s`) into rad/s.
pub fn parse_rate(s: &str, what: &str) -> Result<f64, ScenarioError> {
    let t = s.trim();
    let inner = t
        .strip_suffix("/s")
        .ok_or_else(|| parse_err(what, s, "a rate needs a unit: deg/s or rad/s"))?;
    parse_angle_value(inner).map_err(|r| parse_err(what, s, r))
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use crate::scenario::axes::Excitation;

    pub(crate) fn labels() -> Vec<String> {
        ["450g", "300g", "150g"]
            .iter()
            .map(|s| s.to_string())
            .collect()
    }

    /// `4..20` = ten values 4, 4 + 16/9, ..., 20 (DESIGN.md §4.1: the paper's ten gusts).
    #[test]
    fn range_default_count_is_ten_inclusive() {
        let v = parse_range("4..20", "--hgust").unwrap();
        assert_eq!(v.len(), 10);
        assert_eq!(v[0], 4.0);
        assert_eq!(v[9], 20.0);
        for (i, x) in v.iter().enumerate() {
            assert!((x - (4.0 + 16.0 * i as f64 / 9.0)).abs() < 1e-12);
        }
        let v = parse_range("4..20:17", "--hgust").unwrap();
        assert_eq!(v, (0..17).map(|i| 4.0 + i as f64).collect::<Vec<_>>());
        assert_eq!(
            parse_range(" 4, 8 ,12", "--hgust").unwrap(),
            vec![4.0, 8.0, 12.0]
        );
        assert_eq!(parse_range("7.5", "--hgust").unwrap(), vec![7.5]);
        assert_eq!(
            parse_range("4..8:3,20", "--hgust").unwrap(),
            vec![4.0, 6.0, 8.0, 20.0]
        );
    }

    #[test]
    fn bad_ranges_name_the_flag_and_text() {
        for (s, frag) in [
            ("20..4", "reversed"),
            ("4..4", "empty"),
            ("", "empty"),
            ("4,,8", "empty item"),
            ("-1..3", "positive"),
            ("0", "positive"),
            ("4..20:1", "at least 2"),
            ("4..20:x", "whole number"),
            ("nan", "not finite"),
            ("inf..3", "not finite"),
            ("abc", "not a number"),
            ("4,8,4", "twice"),
            ("1..2:200000", "more than"),
        ] {
            let e = parse_range(s, "--hgust").unwrap_err().to_string();
            assert!(
                e.contains("--hgust") && e.contains(s) && e.contains(frag),
                "{s}: {e}"
            );
        }
    }

    #[test]
    fn masses_and_ramps_parse_and_label_round_trip() {
        let v = parse_mass("375g, 0.225kg,ramp:450g..150g@60s,ramp:450g..150g@60s+5s").unwrap();
        assert_eq!(v[0], MassTrajectory::Constant { tip_mass_kg: 0.375 });
        assert_eq!(v[1], MassTrajectory::Constant { tip_mass_kg: 0.225 });
        assert_eq!(
            v[2],
            MassTrajectory::Ramp {
                from_kg: 0.45,
                to_kg: 0.15,
                t_start_s: 0.0,
                duration_s: 60.0
            }
        );
        assert_eq!(
            v[3],
            MassTrajectory::Ramp {
                from_kg: 0.45,
                to_kg: 0.15,
                t_start_s: 5.0,
                duration_s: 60.0
            }
        );
        let l = labels();
        let got: Vec<String> = v.iter().map(|m| m.label(&l)).collect();
        assert_eq!(
            got,
            [
                "375g",
                "225g",
                "ramp:450g..150g@60s",
                "ramp:450g..150g@60s+5s"
            ]
        );
        for m in &v {
            assert_eq!(&parse_mass(&m.label(&l)).unwrap()[0], m);
        }
        assert_eq!(mass_label(0.4375), "437.5g");
        assert_eq!(MassTrajectory::Case(1).label(&l), "300g");
    }

    #[test]
    fn bad_masses_are_refused() {
        for (s, frag) in [
            ("375", "unit"),
            ("1kg", "outside"),
            ("-5g", "outside"),
            ("ramp:450g..150g", "@"),
            ("ramp:450g-150g@60s", ".."),
            ("ramp:450g..150g@0s", "positive"),
            ("ramp:450g..950g@10s", "outside"),
            ("ramp:450g..150g@10s+-1s", "negative"),
            ("", "empty"),
        ] {
            let e = parse_mass(s).unwrap_err().to_string();
            assert!(e.contains("--mass") && e.contains(frag), "{s}: {e}");
        }
    }

    #[test]
    fn cases_parse_by_number_and_label() {
        let l = labels();
        let all = parse_cases("all", &l).unwrap();
        assert_eq!(
            all,
            vec![
                MassTrajectory::Case(0),
                MassTrajectory::Case(1),
                MassTrajectory::Case(2)
            ]
        );
        assert_eq!(
            parse_cases("3,1", &l).unwrap(),
            vec![MassTrajectory::Case(2), MassTrajectory::Case(0)]
        );
        assert_eq!(
            parse_cases("150G,300g", &l).unwrap(),
            vec![MassTrajectory::Case(2), MassTrajectory::Case(1)]
        );
        assert!(parse_cases("none", &l).unwrap().is_empty());
        let e = parse_cases("4", &l).unwrap_err().to_string();
        assert!(
            e.contains("unknown case '4'") && e.contains("1 = 450g"),
            "{e}"
        );
        assert!(parse_cases("0", &l).is_err());
        assert!(parse_cases("1,1", &l)
            .unwrap_err()
            .to_string()
            .contains("twice"));
        assert!(parse_cases("", &l).is_err());
    }

    #[test]
    fn controllers_parse_and_label() {
        let l = labels();
        let v = parse_controllers("open-loop,matched,mmac,fixed:450g,fixed:3", &l).unwrap();
        assert_eq!(
            v,
            vec![
                ControllerMode::OpenLoop,
                ControllerMode::Matched,
                ControllerMode::Mmac,
                ControllerMode::Fixed(0),
                ControllerMode::Fixed(2)
            ]
        );
        let got: Vec<String> = v.iter().map(|m| m.label(&l)).collect();
        assert_eq!(
            got,
            ["open-loop", "matched", "mmac", "fixed:450g", "fixed:150g"]
        );
        assert!(parse_controllers("lqr", &l)
            .unwrap_err()
            .to_string()
            .contains("unknown controller mode 'lqr'"));
        assert!(parse_controllers("fixed:9", &l)
            .unwrap_err()
            .to_string()
            .contains("unknown case '9'"));
        assert!(parse_controllers("mmac,mmac", &l)
            .unwrap_err()
            .to_string()
            .contains("twice"));
    }

    /// CS-25: U_ds = U_ref F_g (H/107)^(1/6) = 17.07 at H = 107 m with F_g = 1 (CS-25.341(a)(5)).
    #[test]
    fn amplitudes_parse_and_resolve() {
        let v = parse_amplitudes("1,1.5..3:4,2%U,cs25,cs25:10:0.5").unwrap();
        assert_eq!(v.len(), 8);
        assert_eq!(v[0], AmplitudeSpec::Mps(1.0));
        assert_eq!(v[2], AmplitudeSpec::Mps(2.0)); // 1.5, 2, 2.5, 3
        assert_eq!(v[5].resolve_mps(8.0, 50.0), 1.0); // 2 % of 50 m/s
        assert!((v[6].resolve_mps(107.0, 50.0) - 17.07).abs() < 1e-12);
        assert!((v[7].resolve_mps(107.0 * 64.0, 50.0) - 10.0).abs() < 1e-12); // 10 * 0.5 * 2
        for a in &v {
            assert_eq!(
                parse_amplitudes(&a.label()).unwrap(),
                vec![*a],
                "{}",
                a.label()
            );
        }
        assert_eq!(v[5].label(), "2%U");
        assert_eq!(v[6].label(), "cs25:17.07:1");
        // 0 alone is "no 1-cosine gust" (turbulence alone, checked by the spec); in a range or
        // below 0 it is refused.
        assert_eq!(
            parse_amplitudes("0").unwrap(),
            vec![AmplitudeSpec::Mps(0.0)]
        );
        for (s, frag) in [
            ("-1", "positive"),
            ("0..2", "positive"),
            ("150%U", "100"),
            ("cs25:10:2", "F_g"),
            ("cs25x", "cs25"),
            ("1,1", "twice"),
        ] {
            let e = parse_amplitudes(s).unwrap_err().to_string();
            assert!(e.contains("--amplitude") && e.contains(frag), "{s}: {e}");
        }
    }

    #[test]
    fn excitation_and_limits_parse() {
        assert_eq!(
            Excitation::default().u_ail_step_rad,
            std::f64::consts::PI / 180.0
        );
        assert!((Excitation::default().u_ail_step_rad - 0.017453).abs() < 1e-6);
        assert_eq!(Excitation::parse("1deg@1s").unwrap(), Excitation::default());
        assert!(Excitation::parse("none").unwrap().is_none());
        assert_eq!(
            Excitation::parse("0.01rad@2s").unwrap(),
            Excitation {
                u_ail_step_rad: 0.01,
                t_step_s: 2.0,
                square_period_s: 0.0
            }
        );
        assert_eq!(Excitation::default().label(), "1deg@1s");
        assert!(Excitation::parse("1@1s").is_err());
        assert!(Excitation::parse("1deg@-1s").is_err());
        // The persistent square wave: amplitude, start, period; it labels back the same way.
        let sq = Excitation::parse("2deg@1s/4s").unwrap();
        assert_eq!(sq.square_period_s, 4.0);
        assert_eq!(sq.label(), "2deg@1s/4s");
        assert!(Excitation::parse("2deg@1s/-4s").is_err());
        assert!(Excitation::parse("2deg@1s/fast").is_err());
        let e = Excitation::default();
        assert_eq!(e.u_ail_at(0.999), 0.0);
        assert_eq!(e.u_ail_at(1.0), e.u_ail_step_rad);
        assert!(
            (parse_angle("20deg", "--deflection-limit").unwrap() - 20f64.to_radians()).abs()
                < 1e-15
        );
        assert_eq!(parse_rate("3.5rad/s", "--rate-limit").unwrap(), 3.5);
        assert!(parse_rate("3.5rad", "--rate-limit")
            .unwrap_err()
            .to_string()
            .contains("--rate-limit"));
    }
}
