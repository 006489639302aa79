//! The scenario grid (DESIGN.md §3, §4.1, §6): gust half-length H [m] x gust amplitude x tip-mass
//! trajectory, each run under every controller mode; the command-line grammar of the axes, the
//! scenario file format (`scenarios/*.toml`), expansion in a deterministic order, sharding
//! (`--shard K/N`) and a memory estimate taken before anything is allocated.
//!
//! Layering of settings: built-in defaults < scenario file < command line. Both the file
//! ([`SweepFile::resolve`]) and the command line produce a [`SweepOverrides`] (every field optional);
//! `cli.over(file).build(..)` gives the [`SweepSpec`], which [`SweepSpec::validate`],
//! [`SweepSpec::check_timing`] and [`SweepSpec::check_against_bundle`] check before [`expand`].

use crate::bundle::Bundle;
use crate::gust;
use serde::de::{self, Deserializer, SeqAccess, Visitor};
use serde::Deserialize;
use std::fmt;
use std::path::{Path, PathBuf};

/// Largest tip mass accepted anywhere in a sweep [kg]: the reference family's fixed Ritz basis is
/// verified up to 900 g (reference-model NOTE §3: 1.1 % WRBM FRF error at 900 g).
pub const MAX_TIP_MASS_KG: f64 = 0.9;

/// Number of values of `a..b` without an explicit count: the paper's ten gusts (Fig. 14).
pub const DEFAULT_RANGE_COUNT: usize = 10;

/// Largest number of values one axis may have (guards against `4..20:1e9`-style typos).
pub const MAX_AXIS_VALUES: usize = 100_000;

/// Default gust start t_gust [s]: after the detection and switching transient (DESIGN.md §3).
pub const DEFAULT_T_GUST_S: f64 = 15.0;

/// Default integration step dt [s] (DESIGN.md §5).
pub const DEFAULT_DT_S: f64 = 0.002;

/// Settling time appended after the longest gust for the default duration [s].
pub const DEFAULT_SETTLE_S: f64 = 3.0;

/// Minimum number of integration steps across the shortest gust (2 H_min / U_inf / dt).
pub const MIN_STEPS_PER_GUST: f64 = 20.0;

/// Default memory limit for one run [bytes] (8 GiB); see [`check_memory`].
pub const DEFAULT_MEMORY_LIMIT_BYTES: u64 = 8 << 30;

/// Errors of the `scenario` module; every message names the flag, field or file concerned.
#[derive(Debug, thiserror::Error)]
pub enum ScenarioError {
    /// A command-line or file value that does not parse.
    #[error("{what} '{text}': {reason}")]
    Parse {
        /// The flag or field, e.g. `--hgust` or `hgust_m`.
        what: String,
        /// The offending text.
        text: String,
        /// Why it was refused.
        reason: String,
    },
    /// A field of a [`SweepSpec`] with an invalid value.
    #[error("{field}: {reason}")]
    Field {
        /// The field, e.g. `dt_s`.
        field: String,
        /// Why it was refused.
        reason: String,
    },
    /// A controller mode the bundle cannot run.
    #[error("controller mode '{mode}' is not available: {reason}")]
    Unavailable {
        /// The mode label.
        mode: String,
        /// What is missing.
        reason: String,
    },
    /// The memory estimate of a grid exceeds the limit.
    #[error(
        "grid too large for memory: estimated {estimated_bytes} bytes ({:.2} GiB) exceeds the limit of {limit_bytes} bytes ({:.2} GiB); make the grid smaller or split it with --shard K/N",
        *estimated_bytes as f64 / GIB,
        *limit_bytes as f64 / GIB
    )]
    TooLarge {
        /// Estimated memory [bytes].
        estimated_bytes: u64,
        /// Limit [bytes].
        limit_bytes: u64,
    },
    /// A scenario file that cannot be read.
    #[error("cannot read scenario file {}: {source}", path.display())]
    Read {
        /// The file.
        path: PathBuf,
        /// The I/O error.
        source: std::io::Error,
    },
    /// A scenario file that is malformed or holds an invalid value.
    #[error("scenario file {}: {message}", path.display())]
    File {
        /// The file.
        path: PathBuf,
        /// What is wrong, with the line or field.
        message: String,
    },
}

const GIB: f64 = (1u64 << 30) as f64;

fn parse_err(what: &str, text: &str, reason: impl Into<String>) -> ScenarioError {
    ScenarioError::Parse {
        what: what.to_string(),
        text: text.to_string(),
        reason: reason.into(),
    }
}

fn field_err(field: &str, reason: impl Into<String>) -> ScenarioError {
    ScenarioError::Field {
        field: field.to_string(),
        reason: reason.into(),
    }
}

/// Formats a number for labels: rounded to 1e-9 and printed in Rust's shortest round-trip form,
/// so `0.05 * 100` prints `5` and labels parse back to the same value.
fn fmt_num(x: f64) -> String {
    let r = (x * 1e9).round() / 1e9;
    if r == 0.0 {
        "0".to_string()
    } else {
        format!("{r}")
    }
}

/// Parses a finite number; the error reason says what was wrong.
fn number(tok: &str) -> Result<f64, String> {
    let t = tok.trim();
    if t.is_empty() {
        return Err("missing number".to_string());
    }
    let v: f64 = t.parse().map_err(|_| format!("'{t}' is not a number"))?;
    if !v.is_finite() {
        return Err(format!("'{t}' is not finite"));
    }
    Ok(v)
}

/// Evenly spaced values from `a` to `b` inclusive (`n >= 2`); the last value is exactly `b`.
fn linspace(a: f64, b: f64, n: usize) -> Vec<f64> {
    (0..n)
        .map(|i| {
            if i + 1 == n {
                b
            } else {
                a + (b - a) * i as f64 / (n - 1) as f64
            }
        })
        .collect()
}

fn close(a: f64, b: f64) -> bool {
    (a - b).abs() <= 1e-12 * a.abs().max(b.abs())
}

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
    for (i, &v) in out.iter().enumerate() {
        if v <= 0.0 {
            return Err(err(format!("values must be positive, got {v}")));
        }
        if out[..i].iter().any(|&u| close(u, v)) {
            return Err(err(format!("value {v} appears twice")));
        }
    }
    Ok(out)
}

// ------------------------------------------------------------------------------------------------
// Mass trajectories

/// Tip-mass trajectory of one scenario: a design case of the bundle, a constant mass, or a linear
/// ramp (fuel burn).
#[derive(Clone, Debug, PartialEq)]
pub enum MassTrajectory {
    /// The bundle's design case with this 0-based index (its plant, its tip mass).
    Case(usize),
    /// A constant tip mass m_tip [kg] (e.g. between design cases), interpolated on the mass grid.
    Constant {
        /// m_tip [kg].
        tip_mass_kg: f64,
    },
    /// Linear ramp of the tip mass from `from_kg` to `to_kg` [kg], starting at `t_start_s` [s] and
    /// lasting `duration_s` [s]; constant before and after.
    Ramp {
        /// Tip mass before the ramp [kg].
        from_kg: f64,
        /// Tip mass after the ramp [kg].
        to_kg: f64,
        /// Ramp start time [s].
        t_start_s: f64,
        /// Ramp duration [s] (> 0).
        duration_s: f64,
    },
}

/// Formats a mass [kg] as grams for labels: `0.45` → `450g`, `0.4375` → `437.5g`.
pub fn mass_label(kg: f64) -> String {
    format!("{}g", fmt_num(kg * 1000.0))
}

impl MassTrajectory {
    /// Label used in result files: the case label (`450g`), a constant mass (`375g`) or a ramp
    /// (`ramp:450g..150g@60s`, with `+5s` appended when it starts at 5 s). The label parses back to
    /// the same trajectory with [`parse_mass`] (constants and ramps).
    pub fn label(&self, case_labels: &[String]) -> String {
        match self {
            MassTrajectory::Case(i) => case_labels
                .get(*i)
                .cloned()
                .unwrap_or_else(|| format!("case{}", i + 1)),
            MassTrajectory::Constant { tip_mass_kg } => mass_label(*tip_mass_kg),
            MassTrajectory::Ramp {
                from_kg,
                to_kg,
                t_start_s,
                duration_s,
            } => {
                let mut s = format!(
                    "ramp:{}..{}@{}s",
                    mass_label(*from_kg),
                    mass_label(*to_kg),
                    fmt_num(*duration_s)
                );
                if *t_start_s != 0.0 {
                    s.push_str(&format!("+{}s", fmt_num(*t_start_s)));
                }
                s
            }
        }
    }

    /// Tip mass m_tip(t) [kg] at time `t_s` [s]; `case_masses_kg` are the design-case tip masses.
    ///
    /// Panics if a `Case` index is out of range (a broken contract: [`SweepSpec::check_against_bundle`]
    /// refuses such a spec).
    pub fn tip_mass_at(&self, t_s: f64, case_masses_kg: &[f64]) -> f64 {
        match self {
            MassTrajectory::Case(i) => {
                assert!(
                    *i < case_masses_kg.len(),
                    "design case {i} out of range ({} cases)",
                    case_masses_kg.len()
                );
                case_masses_kg[*i]
            }
            MassTrajectory::Constant { tip_mass_kg } => *tip_mass_kg,
            MassTrajectory::Ramp {
                from_kg,
                to_kg,
                t_start_s,
                duration_s,
            } => {
                let s = ((t_s - t_start_s) / duration_s).clamp(0.0, 1.0);
                // (1 - s) m0 + s m1 is exactly m0 at s = 0 and m1 at s = 1.
                (1.0 - s) * from_kg + s * to_kg
            }
        }
    }

    /// True if the tip mass changes with time.
    pub fn is_varying(&self) -> bool {
        matches!(self, MassTrajectory::Ramp { from_kg, to_kg, .. } if from_kg != to_kg)
    }

    /// Smallest and largest tip mass reached [kg].
    pub fn mass_bounds(&self, case_masses_kg: &[f64]) -> (f64, f64) {
        match self {
            MassTrajectory::Ramp { from_kg, to_kg, .. } => {
                (from_kg.min(*to_kg), from_kg.max(*to_kg))
            }
            other => {
                let m = other.tip_mass_at(0.0, case_masses_kg);
                (m, m)
            }
        }
    }
}

/// Index of the design case whose tip mass is nearest to `mass_kg` (the first on a tie); used for the
/// `matched` controller of intermediate masses. Panics on an empty list.
pub fn nearest_case(mass_kg: f64, case_masses_kg: &[f64]) -> usize {
    assert!(!case_masses_kg.is_empty(), "nearest_case: no design cases");
    let mut best = 0;
    for (i, m) in case_masses_kg.iter().enumerate() {
        if (m - mass_kg).abs() < (case_masses_kg[best] - mass_kg).abs() {
            best = i;
        }
    }
    best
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

/// Parses a time with an optional `s` suffix [s].
fn parse_seconds(tok: &str) -> Result<f64, String> {
    let t = tok.trim();
    number(t.strip_suffix('s').unwrap_or(t))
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

fn parse_mass_as(s: &str, what: &str) -> Result<Vec<MassTrajectory>, ScenarioError> {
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

fn case_list(case_labels: &[String]) -> String {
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

fn parse_cases_as(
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

// ------------------------------------------------------------------------------------------------
// Controller modes

/// How the gust load alleviation command is formed in one run (DESIGN.md §3).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum ControllerMode {
    /// No GLA: the open-loop reference.
    OpenLoop,
    /// The true case's controller, no switching (nearest design case for intermediate masses).
    Matched,
    /// Model detection + switching between all controllers (Eq. 16-22).
    Mmac,
    /// One controller (0-based design case index) whatever the mass.
    Fixed(usize),
    /// The bundle's robust controller (designed over all cases at once) whatever the mass.
    Robust,
}

impl ControllerMode {
    /// Label in result files: `open-loop`, `matched`, `mmac`, `fixed:<case label>`.
    pub fn label(&self, case_labels: &[String]) -> String {
        match self {
            ControllerMode::OpenLoop => "open-loop".to_string(),
            ControllerMode::Matched => "matched".to_string(),
            ControllerMode::Mmac => "mmac".to_string(),
            ControllerMode::Robust => "robust".to_string(),
            ControllerMode::Fixed(i) => {
                format!(
                    "fixed:{}",
                    case_labels
                        .get(*i)
                        .cloned()
                        .unwrap_or_else(|| format!("{}", i + 1))
                )
            }
        }
    }

    /// True for modes that need GLA controllers.
    pub fn needs_controllers(&self) -> bool {
        !matches!(self, ControllerMode::OpenLoop)
    }

    /// True for modes that need model detection filters.
    pub fn needs_mdfs(&self) -> bool {
        matches!(self, ControllerMode::Mmac)
    }
}

/// Parses `--controller`: a comma-separated list of `open-loop`, `matched`, `mmac`, `fixed:<case>`
/// (case number `fixed:1` or label `fixed:450g`). Unknown modes and duplicates are errors.
pub fn parse_controllers(
    s: &str,
    case_labels: &[String],
) -> Result<Vec<ControllerMode>, ScenarioError> {
    parse_controllers_as(s, case_labels, "--controller")
}

fn parse_controllers_as(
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

/// The controller modes a bundle supports by default: `open-loop`, plus `matched` when every case has
/// a controller, plus `mmac` when every case also has an MDF. `has_controller[i]` / `has_mdf[i]`: whether
/// design case i has a GLA controller / a model detection filter.
pub fn default_controllers(has_controller: &[bool], has_mdf: &[bool]) -> Vec<ControllerMode> {
    let mut v = vec![ControllerMode::OpenLoop];
    let all_k = !has_controller.is_empty() && has_controller.iter().all(|&b| b);
    let all_q = !has_mdf.is_empty() && has_mdf.iter().all(|&b| b);
    if all_k {
        v.push(ControllerMode::Matched);
        if all_q {
            v.push(ControllerMode::Mmac);
        }
    }
    v
}

/// Refuses modes that need controllers or MDFs the bundle lacks, with a message saying which cases
/// miss what. `case_labels`, `has_controller` and `has_mdf` are per design case; `has_controller`
/// may have one more entry: whether the bundle has a robust controller (`robust` needs it).
pub fn check_modes_available(
    modes: &[ControllerMode],
    case_labels: &[String],
    has_controller: &[bool],
    has_mdf: &[bool],
) -> Result<(), ScenarioError> {
    let missing = |has: &[bool]| -> Vec<String> {
        (0..case_labels.len())
            .filter(|&i| !has.get(i).copied().unwrap_or(false))
            .map(|i| case_labels[i].clone())
            .collect()
    };
    let hint = "use a bundle made by `sweep synth` or your own bundle with controllers; open-loop always works";
    for m in modes {
        let label = m.label(case_labels);
        let unavailable = |reason: String| ScenarioError::Unavailable {
            mode: label.clone(),
            reason,
        };
        match m {
            ControllerMode::OpenLoop => {}
            ControllerMode::Matched | ControllerMode::Mmac => {
                if case_labels.is_empty() {
                    return Err(unavailable("the bundle has no design cases".into()));
                }
                let mk = missing(has_controller);
                if !mk.is_empty() {
                    return Err(unavailable(format!(
                        "the bundle has no GLA controller for case(s) {}; {hint}",
                        mk.join(", ")
                    )));
                }
                if m.needs_mdfs() {
                    let mq = missing(has_mdf);
                    if !mq.is_empty() {
                        return Err(unavailable(format!(
                            "the bundle has no model detection filter for case(s) {}; {hint}",
                            mq.join(", ")
                        )));
                    }
                }
            }
            ControllerMode::Robust => {
                if !has_controller
                    .get(case_labels.len())
                    .copied()
                    .unwrap_or(false)
                {
                    return Err(unavailable(format!(
                        "the bundle has no robust controller; {hint}"
                    )));
                }
            }
            ControllerMode::Fixed(i) => {
                if *i >= case_labels.len() {
                    return Err(unavailable(format!(
                        "case {} does not exist; {}",
                        i + 1,
                        case_list(case_labels)
                    )));
                }
                if !has_controller.get(*i).copied().unwrap_or(false) {
                    return Err(unavailable(format!(
                        "the bundle has no GLA controller for case {}; {hint}",
                        case_labels[*i]
                    )));
                }
            }
        }
    }
    Ok(())
}

// ------------------------------------------------------------------------------------------------
// Amplitudes, excitation, limits

/// Peak gust velocity U_gust,max of a scenario, possibly depending on H and the airspeed.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum AmplitudeSpec {
    /// A fixed amplitude [m/s].
    Mps(f64),
    /// A fraction of the true airspeed U_inf [-] (e.g. 0.02 = 2 % of U_inf).
    FractionOfAirspeed(f64),
    /// The CS-25.341 design gust velocity `U_ds = U_ref F_g (H/107)^(1/6)` (see [`gust::cs25_design_gust_mps`]).
    Cs25 {
        /// U_ref, reference gust velocity [m/s].
        u_ref_mps: f64,
        /// F_g, flight profile alleviation factor [-].
        f_g: f64,
    },
}

impl AmplitudeSpec {
    /// The amplitude [m/s] for gust half-length `hgust_m` [m] at `airspeed_mps` [m/s].
    pub fn resolve_mps(&self, hgust_m: f64, airspeed_mps: f64) -> f64 {
        match *self {
            AmplitudeSpec::Mps(u) => u,
            AmplitudeSpec::FractionOfAirspeed(f) => f * airspeed_mps,
            AmplitudeSpec::Cs25 { u_ref_mps, f_g } => {
                gust::cs25_design_gust_mps(hgust_m, u_ref_mps, f_g)
            }
        }
    }

    /// Label in the `--amplitude` grammar: `1.5` (m/s), `2%U`, `cs25:17.07:1`; parses back unchanged.
    pub fn label(&self) -> String {
        match *self {
            AmplitudeSpec::Mps(u) => fmt_num(u),
            AmplitudeSpec::FractionOfAirspeed(f) => format!("{}%U", fmt_num(f * 100.0)),
            AmplitudeSpec::Cs25 { u_ref_mps, f_g } => {
                format!("cs25:{}:{}", fmt_num(u_ref_mps), fmt_num(f_g))
            }
        }
    }

    fn check(&self) -> Result<(), String> {
        match *self {
            AmplitudeSpec::Mps(u) if !(u.is_finite() && u > 0.0) => {
                Err(format!("amplitude must be positive, got {u} m/s"))
            }
            AmplitudeSpec::FractionOfAirspeed(f) if !(f.is_finite() && f > 0.0 && f <= 1.0) => {
                Err(format!(
                    "fraction of airspeed must be in (0, 100]%, got {}%",
                    f * 100.0
                ))
            }
            AmplitudeSpec::Cs25 { u_ref_mps, .. }
                if !(u_ref_mps.is_finite() && u_ref_mps > 0.0) =>
            {
                Err(format!("cs25 U_ref must be positive, got {u_ref_mps} m/s"))
            }
            AmplitudeSpec::Cs25 { f_g, .. } if !(f_g.is_finite() && f_g > 0.0 && f_g <= 1.0) => {
                Err(format!("cs25 F_g must be in (0, 1], got {f_g}"))
            }
            _ => Ok(()),
        }
    }
}

/// Parses `--amplitude`: comma-separated items, each a number or RANGE in m/s (`1`, `0.5..2:4`),
/// a percentage of the airspeed (`2%U`), or the CS-25 design gust `cs25` (U_ref = 17.07 m/s, F_g = 1),
/// `cs25:<U_ref m/s>` or `cs25:<U_ref m/s>:<F_g>`.
pub fn parse_amplitudes(s: &str) -> Result<Vec<AmplitudeSpec>, ScenarioError> {
    parse_amplitudes_as(s, "--amplitude")
}

fn parse_amplitudes_as(s: &str, what: &str) -> Result<Vec<AmplitudeSpec>, ScenarioError> {
    if s.trim().is_empty() {
        return Err(parse_err(
            what,
            s,
            "empty: give amplitudes in m/s (1, 0.5..2:4), 2%U or cs25[:U_ref[:F_g]]",
        ));
    }
    let mut out: Vec<AmplitudeSpec> = Vec::new();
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
            if out.iter().any(|b| b.label() == a.label()) {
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

/// Detection excitation: a step of `u_ail_step_rad` [rad] on the aileron command at `t_step_s` [s]
/// (the paper: 1 deg at 1 s, so the MDFs see the plant before the gust).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Excitation {
    /// Step height on `u_ail` [rad]; 0 for no excitation.
    pub u_ail_step_rad: f64,
    /// Step time [s].
    pub t_step_s: f64,
}

impl Default for Excitation {
    /// The paper's 1 deg (0.017453 rad) `u_ail` step at 1 s (paper §III, simulation set-up).
    fn default() -> Self {
        Excitation {
            u_ail_step_rad: 1f64.to_radians(),
            t_step_s: 1.0,
        }
    }
}

impl Excitation {
    /// No excitation.
    pub fn none() -> Self {
        Excitation {
            u_ail_step_rad: 0.0,
            t_step_s: 0.0,
        }
    }

    /// True when there is no step.
    pub fn is_none(&self) -> bool {
        self.u_ail_step_rad == 0.0
    }

    /// Excitation added to `u_ail` at time `t_s` [s] [rad].
    pub fn u_ail_at(&self, t_s: f64) -> f64 {
        if !self.is_none() && t_s >= self.t_step_s {
            self.u_ail_step_rad
        } else {
            0.0
        }
    }

    /// Parses `none`, `<x>deg@<t>s` or `<x>rad@<t>s` (e.g. `1deg@1s`, the default).
    pub fn parse(s: &str) -> Result<Excitation, ScenarioError> {
        let what = "--excitation";
        let t = s.trim();
        if t.eq_ignore_ascii_case("none") {
            return Ok(Excitation::none());
        }
        let (a, at) = t.split_once('@').ok_or_else(|| {
            parse_err(what, s, "write none, or <step>deg@<time>s such as 1deg@1s")
        })?;
        let u = parse_angle_value(a).map_err(|r| parse_err(what, s, r))?;
        let ts = parse_seconds(at).map_err(|r| parse_err(what, s, r))?;
        let e = Excitation {
            u_ail_step_rad: u,
            t_step_s: ts,
        };
        e.check("excitation")
            .map_err(|e| parse_err(what, s, e.to_string()))?;
        Ok(e)
    }

    /// Label such as `1deg@1s` or `none`.
    pub fn label(&self) -> String {
        if self.is_none() {
            "none".to_string()
        } else {
            format!(
                "{}deg@{}s",
                fmt_num(self.u_ail_step_rad.to_degrees()),
                fmt_num(self.t_step_s)
            )
        }
    }

    fn check(&self, field: &str) -> Result<(), ScenarioError> {
        if !self.u_ail_step_rad.is_finite() || self.u_ail_step_rad.abs() > 30f64.to_radians() {
            return Err(field_err(
                &format!("{field}.u_ail_step"),
                format!(
                    "step must be finite and at most 30 deg, got {} rad",
                    self.u_ail_step_rad
                ),
            ));
        }
        if !(self.t_step_s.is_finite() && self.t_step_s >= 0.0) {
            return Err(field_err(
                &format!("{field}.t_step_s"),
                format!("must be >= 0 s, got {}", self.t_step_s),
            ));
        }
        Ok(())
    }
}

fn parse_angle_value(tok: &str) -> Result<f64, String> {
    let t = tok.trim();
    if let Some(n) = t.strip_suffix("deg") {
        Ok(number(n)?.to_radians())
    } else if let Some(n) = t.strip_suffix("rad") {
        number(n)
    } else {
        Err(format!("angle '{t}' needs a unit: deg or rad"))
    }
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

/// Actuator deflection and rate limits on both commands (off by default).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct ActuatorLimits {
    /// |u| limit [rad], `None` = unlimited.
    pub deflection_rad: Option<f64>,
    /// |du/dt| limit [rad/s], `None` = unlimited.
    pub rate_rad_s: Option<f64>,
}

// ------------------------------------------------------------------------------------------------
// The sweep specification

/// Everything that defines a sweep grid and its simulation timing.
#[derive(Clone, Debug, PartialEq)]
pub struct SweepSpec {
    /// Gust half-lengths H [m].
    pub hgust_m: Vec<f64>,
    /// Gust amplitudes.
    pub amplitudes: Vec<AmplitudeSpec>,
    /// Tip-mass trajectories.
    pub masses: Vec<MassTrajectory>,
    /// Controller modes (open loop is always run too, as the reference; see [`SweepSpec::run_modes`]).
    pub controllers: Vec<ControllerMode>,
    /// Detection excitation.
    pub excitation: Excitation,
    /// Gust start t_gust [s].
    pub t_gust_s: f64,
    /// Simulated time [s]; `None`: `t_gust + 2 H_max / U_inf + 3 s`.
    pub duration_s: Option<f64>,
    /// Integration step dt [s].
    pub dt_s: f64,
    /// Actuator limits.
    pub limits: ActuatorLimits,
}

impl SweepSpec {
    /// The default sweep: the paper's ten gusts H = 4..20 m, 1 m/s, every design case (`n_cases`),
    /// the given controller modes, the paper's excitation, t_gust = 15 s, dt = 2 ms, no limits.
    pub fn defaults(n_cases: usize, controllers: Vec<ControllerMode>) -> SweepSpec {
        SweepSpec {
            hgust_m: linspace(4.0, 20.0, DEFAULT_RANGE_COUNT),
            amplitudes: vec![AmplitudeSpec::Mps(1.0)],
            masses: (0..n_cases).map(MassTrajectory::Case).collect(),
            controllers,
            excitation: Excitation::default(),
            t_gust_s: DEFAULT_T_GUST_S,
            duration_s: None,
            dt_s: DEFAULT_DT_S,
            limits: ActuatorLimits::default(),
        }
    }

    /// The modes every scenario is run under: `open-loop` first (the reference), then the others in
    /// the order given. Rows per scenario = `run_modes().len()`.
    pub fn run_modes(&self) -> Vec<ControllerMode> {
        let mut v = vec![ControllerMode::OpenLoop];
        v.extend(
            self.controllers
                .iter()
                .copied()
                .filter(|m| *m != ControllerMode::OpenLoop),
        );
        v
    }

    /// Checks every field on its own (no bundle, no airspeed); the error names the field.
    pub fn validate(&self) -> Result<(), ScenarioError> {
        if self.hgust_m.is_empty() {
            return Err(field_err("hgust_m", "no gust half-lengths"));
        }
        for (i, &h) in self.hgust_m.iter().enumerate() {
            if !(h.is_finite() && h > 0.0) {
                return Err(field_err(
                    "hgust_m",
                    format!("must be positive and finite, got {h} m"),
                ));
            }
            if self.hgust_m[..i].iter().any(|&g| close(g, h)) {
                return Err(field_err("hgust_m", format!("{h} m appears twice")));
            }
        }
        if self.amplitudes.is_empty() {
            return Err(field_err("amplitudes", "no gust amplitudes"));
        }
        for (i, a) in self.amplitudes.iter().enumerate() {
            a.check().map_err(|r| field_err("amplitudes", r))?;
            if self.amplitudes[..i].iter().any(|b| b.label() == a.label()) {
                return Err(field_err(
                    "amplitudes",
                    format!("{} appears twice", a.label()),
                ));
            }
        }
        if self.masses.is_empty() {
            return Err(field_err(
                "masses",
                "no mass trajectories (give --cases and/or --mass)",
            ));
        }
        for m in &self.masses {
            let bad_mass = |kg: f64| !(kg.is_finite() && (0.0..=MAX_TIP_MASS_KG).contains(&kg));
            match *m {
                MassTrajectory::Case(_) => {}
                MassTrajectory::Constant { tip_mass_kg } => {
                    if bad_mass(tip_mass_kg) {
                        return Err(field_err(
                            "masses",
                            format!("tip mass {tip_mass_kg} kg outside 0..=0.9 kg"),
                        ));
                    }
                }
                MassTrajectory::Ramp {
                    from_kg,
                    to_kg,
                    t_start_s,
                    duration_s,
                } => {
                    if bad_mass(from_kg) || bad_mass(to_kg) {
                        return Err(field_err(
                            "masses",
                            format!("ramp masses {from_kg}..{to_kg} kg outside 0..=0.9 kg"),
                        ));
                    }
                    if !(duration_s.is_finite() && duration_s > 0.0) {
                        return Err(field_err(
                            "masses",
                            format!("ramp duration must be positive, got {duration_s} s"),
                        ));
                    }
                    if !(t_start_s.is_finite() && t_start_s >= 0.0) {
                        return Err(field_err(
                            "masses",
                            format!("ramp start must be >= 0 s, got {t_start_s} s"),
                        ));
                    }
                }
            }
        }
        for (i, m) in self.masses.iter().enumerate() {
            if self.masses[..i].contains(m) {
                return Err(field_err(
                    "masses",
                    "the same mass trajectory appears twice",
                ));
            }
        }
        for (i, c) in self.controllers.iter().enumerate() {
            if self.controllers[..i].contains(c) {
                return Err(field_err(
                    "controllers",
                    "the same controller mode appears twice",
                ));
            }
        }
        self.excitation.check("excitation")?;
        if !(self.t_gust_s.is_finite() && self.t_gust_s >= 0.0) {
            return Err(field_err(
                "t_gust_s",
                format!("must be >= 0 s, got {}", self.t_gust_s),
            ));
        }
        if !self.excitation.is_none() && self.excitation.t_step_s >= self.t_gust_s {
            return Err(field_err(
                "excitation.t_step_s",
                format!(
                    "the detection step at {} s must come before the gust at t_gust_s = {} s",
                    self.excitation.t_step_s, self.t_gust_s
                ),
            ));
        }
        if !(self.dt_s.is_finite() && self.dt_s > 0.0) {
            return Err(field_err(
                "dt_s",
                format!("must be positive, got {} s", self.dt_s),
            ));
        }
        if let Some(d) = self.duration_s {
            if !(d.is_finite() && d > self.t_gust_s) {
                return Err(field_err(
                    "duration_s",
                    format!(
                        "must be later than t_gust_s = {} s, got {d} s",
                        self.t_gust_s
                    ),
                ));
            }
        }
        if let Some(l) = self.limits.deflection_rad {
            if !(l.is_finite() && l > 0.0) {
                return Err(field_err(
                    "limits.deflection",
                    format!("must be positive, got {l} rad"),
                ));
            }
        }
        if let Some(l) = self.limits.rate_rad_s {
            if !(l.is_finite() && l > 0.0) {
                return Err(field_err(
                    "limits.rate",
                    format!("must be positive, got {l} rad/s"),
                ));
            }
        }
        Ok(())
    }

    /// Largest gust half-length [m] (0 for an empty axis).
    pub fn hgust_max_m(&self) -> f64 {
        self.hgust_m.iter().copied().fold(0.0, f64::max)
    }

    /// Simulated time [s] at `airspeed_mps` [m/s]: `duration_s`, or `t_gust + 2 H_max / U_inf + 3 s`.
    pub fn duration_for(&self, airspeed_mps: f64) -> f64 {
        self.duration_s.unwrap_or(
            self.t_gust_s
                + gust::gust_duration_s(self.hgust_max_m(), airspeed_mps)
                + DEFAULT_SETTLE_S,
        )
    }

    /// Number of integration steps: `ceil(duration / dt)` (an exact multiple is not rounded up).
    pub fn n_steps(&self, airspeed_mps: f64) -> usize {
        let r = self.duration_for(airspeed_mps) / self.dt_s;
        let n = if (r - r.round()).abs() < 1e-9 * r.max(1.0) {
            r.round()
        } else {
            r.ceil()
        };
        n as usize
    }

    /// Checks the timing against the airspeed: the longest gust must end before the simulation does,
    /// and dt must resolve the shortest gust with at least 20 steps.
    pub fn check_timing(&self, airspeed_mps: f64) -> Result<(), ScenarioError> {
        if !(airspeed_mps.is_finite() && airspeed_mps > 0.0) {
            return Err(field_err(
                "airspeed",
                format!("must be positive, got {airspeed_mps} m/s"),
            ));
        }
        let hmax = self.hgust_max_m();
        let t_end = self.t_gust_s + gust::gust_duration_s(hmax, airspeed_mps);
        let d = self.duration_for(airspeed_mps);
        if d < t_end {
            return Err(field_err(
                "duration_s",
                format!(
                    "{d} s ends before the longest gust (H = {hmax} m) has passed at {t_end} s"
                ),
            ));
        }
        let hmin = self.hgust_m.iter().copied().fold(f64::INFINITY, f64::min);
        let tg = gust::gust_duration_s(hmin, airspeed_mps);
        if tg / self.dt_s < MIN_STEPS_PER_GUST {
            return Err(field_err(
                "dt_s",
                format!(
                    "{} s is too coarse for the shortest gust (H = {hmin} m lasts {tg} s at {airspeed_mps} m/s): use dt <= {} s",
                    self.dt_s,
                    tg / MIN_STEPS_PER_GUST
                ),
            ));
        }
        Ok(())
    }

    /// Checks the spec against a bundle: case indices exist, constant and ramp masses lie within the
    /// bundle's mass grid (no extrapolation), mass-trajectory labels are distinct, and every
    /// controller mode can run.
    pub fn check_against_bundle(&self, bundle: &Bundle) -> Result<(), ScenarioError> {
        let labels = bundle.case_labels();
        let masses = bundle.case_masses_kg();
        let (lo, hi) = bundle.grid_range_kg();
        for m in &self.masses {
            if let MassTrajectory::Case(i) = m {
                if *i >= labels.len() {
                    return Err(field_err(
                        "masses",
                        format!(
                            "design case {} does not exist; {}",
                            i + 1,
                            case_list(&labels)
                        ),
                    ));
                }
            }
            let (a, b) = m.mass_bounds(&masses);
            if a < lo - 1e-12 || b > hi + 1e-12 {
                return Err(field_err(
                    "masses",
                    format!(
                        "{} leaves the bundle's mass grid {}..{} (no extrapolation)",
                        m.label(&labels),
                        mass_label(lo),
                        mass_label(hi)
                    ),
                ));
            }
        }
        for (i, m) in self.masses.iter().enumerate() {
            let l = m.label(&labels);
            if self.masses[..i].iter().any(|o| o.label(&labels) == l) {
                return Err(field_err(
                    "masses",
                    format!("mass trajectory '{l}' appears twice"),
                ));
            }
        }
        let mut has_k: Vec<bool> = bundle
            .cases
            .iter()
            .map(|c| c.controller.is_some())
            .collect();
        has_k.push(bundle.robust_controller.is_some());
        let has_q: Vec<bool> = bundle.cases.iter().map(|c| c.mdf.is_some()).collect();
        check_modes_available(&self.run_modes(), &labels, &has_k, &has_q)
    }
}

// ------------------------------------------------------------------------------------------------
// Expansion and sharding

/// One point of the grid; it is run under every mode of [`SweepSpec::run_modes`].
#[derive(Clone, Debug, PartialEq)]
pub struct Scenario {
    /// Position in the full grid (0-based); kept by [`shard`].
    pub id: usize,
    /// Gust half-length H [m].
    pub hgust_m: f64,
    /// The amplitude as specified.
    pub amplitude: AmplitudeSpec,
    /// Resolved peak gust velocity U_gust,max [m/s].
    pub amplitude_mps: f64,
    /// Tip-mass trajectory.
    pub mass: MassTrajectory,
}

/// Expands the grid at `airspeed_mps` [m/s] in a fixed order: mass trajectory outermost, then
/// amplitude, then H innermost; ids 0, 1, 2, ... in that order.
pub fn expand(spec: &SweepSpec, airspeed_mps: f64) -> Vec<Scenario> {
    let mut out =
        Vec::with_capacity(spec.masses.len() * spec.amplitudes.len() * spec.hgust_m.len());
    for m in &spec.masses {
        for a in &spec.amplitudes {
            for &h in &spec.hgust_m {
                out.push(Scenario {
                    id: out.len(),
                    hgust_m: h,
                    amplitude: *a,
                    amplitude_mps: a.resolve_mps(h, airspeed_mps),
                    mass: m.clone(),
                });
            }
        }
    }
    out
}

/// A slice `K/N` of the grid (`--shard K/N`, K in 1..=N).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Shard {
    /// This shard, 1-based.
    pub k: usize,
    /// Number of shards.
    pub n: usize,
}

impl fmt::Display for Shard {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}/{}", self.k, self.n)
    }
}

/// Parses `--shard K/N` (e.g. `2/8`); K must be in 1..=N.
pub fn parse_shard(s: &str) -> Result<Shard, ScenarioError> {
    let err = |r: &str| parse_err("--shard", s, r);
    let (k, n) = s
        .trim()
        .split_once('/')
        .ok_or_else(|| err("write K/N, e.g. 2/8"))?;
    let k: usize = k
        .trim()
        .parse()
        .map_err(|_| err("K must be a whole number"))?;
    let n: usize = n
        .trim()
        .parse()
        .map_err(|_| err("N must be a whole number"))?;
    check_shard(k, n).map_err(|e| match e {
        ScenarioError::Parse { reason, .. } => parse_err("--shard", s, reason),
        other => other,
    })?;
    Ok(Shard { k, n })
}

fn check_shard(k: usize, n: usize) -> Result<(), ScenarioError> {
    if n == 0 {
        return Err(parse_err(
            "--shard",
            &format!("{k}/{n}"),
            "N must be at least 1",
        ));
    }
    if !(1..=n).contains(&k) {
        return Err(parse_err(
            "--shard",
            &format!("{k}/{n}"),
            format!("K must be in 1..={n}"),
        ));
    }
    Ok(())
}

/// The scenarios of shard `k` of `n` (1-based): round-robin, scenario with position p in the grid
/// goes to shard `p % n + 1`; ids are kept. The union of all shards is the grid, each scenario exactly
/// once. A shard may be empty when n exceeds the number of scenarios.
pub fn shard(scenarios: &[Scenario], k: usize, n: usize) -> Result<Vec<Scenario>, ScenarioError> {
    check_shard(k, n)?;
    Ok(scenarios
        .iter()
        .enumerate()
        .filter(|(p, _)| p % n == k - 1)
        .map(|(_, s)| s.clone())
        .collect())
}

// ------------------------------------------------------------------------------------------------
// Memory estimate

/// The sizes that drive a run's memory use.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct GridSize {
    /// Runs = scenarios x controller modes.
    pub n_runs: usize,
    /// States per run (plant + MDFs + evaluators + switching filters + controllers).
    pub states_per_run: usize,
    /// Time steps per run.
    pub n_steps: usize,
    /// Values stored per run and per step (e.g. 1 for precomputed gust samples, 0 if computed on the fly).
    pub per_run_step_values: usize,
    /// Runs whose time histories are kept.
    pub history_runs: usize,
    /// Columns per kept history.
    pub history_columns: usize,
}

/// Estimated peak memory of a run [bytes], in f64: three copies of every state vector (current,
/// next, scratch), 1 KiB per run for parameters, outputs and its result row, the per-step values and
/// the kept histories (time plus columns). Saturates instead of overflowing.
pub fn estimate_memory_bytes(g: &GridSize) -> u64 {
    let prod = |f: &[usize]| {
        f.iter()
            .fold(1u128, |acc, &x| acc.saturating_mul(x as u128))
    };
    let states = prod(&[g.n_runs, g.states_per_run, 3, 8]);
    let fixed = prod(&[g.n_runs, 1024]);
    let per_step = prod(&[g.n_runs, g.per_run_step_values, g.n_steps, 8]);
    let hist = prod(&[
        g.history_runs,
        g.n_steps,
        g.history_columns.saturating_add(1),
        8,
    ]);
    let total = states
        .saturating_add(fixed)
        .saturating_add(per_step)
        .saturating_add(hist);
    u64::try_from(total).unwrap_or(u64::MAX)
}

/// Refuses a grid whose [`estimate_memory_bytes`] exceeds `limit_bytes`; returns the estimate.
pub fn check_memory(g: &GridSize, limit_bytes: u64) -> Result<u64, ScenarioError> {
    let e = estimate_memory_bytes(g);
    if e > limit_bytes {
        return Err(ScenarioError::TooLarge {
            estimated_bytes: e,
            limit_bytes,
        });
    }
    Ok(e)
}

// ------------------------------------------------------------------------------------------------
// Layered settings and scenario files

/// Sweep settings where every field is optional: one layer of the defaults < file < command line
/// stack. The CLI fills one from its flags with the `parse_*` functions; [`SweepFile::resolve`] fills
/// one from a file.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct SweepOverrides {
    /// Gust half-lengths H [m].
    pub hgust_m: Option<Vec<f64>>,
    /// Gust amplitudes.
    pub amplitudes: Option<Vec<AmplitudeSpec>>,
    /// Design cases (`--cases`); `None` = all.
    pub cases: Option<Vec<MassTrajectory>>,
    /// Extra mass trajectories (`--mass`), run in addition to the cases.
    pub extra_masses: Option<Vec<MassTrajectory>>,
    /// Controller modes; `None` = the bundle's defaults.
    pub controllers: Option<Vec<ControllerMode>>,
    /// Detection excitation.
    pub excitation: Option<Excitation>,
    /// Gust start [s].
    pub t_gust_s: Option<f64>,
    /// Simulated time [s].
    pub duration_s: Option<f64>,
    /// Integration step [s].
    pub dt_s: Option<f64>,
    /// Actuator deflection limit [rad].
    pub deflection_limit_rad: Option<f64>,
    /// Actuator rate limit [rad/s].
    pub rate_limit_rad_s: Option<f64>,
}

impl SweepOverrides {
    /// Field by field: the value of `self` where set, else that of `base` (`cli.over(file)`).
    pub fn over(self, base: SweepOverrides) -> SweepOverrides {
        SweepOverrides {
            hgust_m: self.hgust_m.or(base.hgust_m),
            amplitudes: self.amplitudes.or(base.amplitudes),
            cases: self.cases.or(base.cases),
            extra_masses: self.extra_masses.or(base.extra_masses),
            controllers: self.controllers.or(base.controllers),
            excitation: self.excitation.or(base.excitation),
            t_gust_s: self.t_gust_s.or(base.t_gust_s),
            duration_s: self.duration_s.or(base.duration_s),
            dt_s: self.dt_s.or(base.dt_s),
            deflection_limit_rad: self.deflection_limit_rad.or(base.deflection_limit_rad),
            rate_limit_rad_s: self.rate_limit_rad_s.or(base.rate_limit_rad_s),
        }
    }

    /// The spec: unset fields take [`SweepSpec::defaults`] for `n_cases` design cases and
    /// `default_controllers`; masses = cases (all if unset) followed by the extra masses.
    /// Call [`SweepSpec::validate`] on the result.
    pub fn build(self, n_cases: usize, default_controllers: Vec<ControllerMode>) -> SweepSpec {
        let d = SweepSpec::defaults(n_cases, default_controllers);
        let mut masses = self.cases.unwrap_or(d.masses);
        masses.extend(self.extra_masses.unwrap_or_default());
        SweepSpec {
            hgust_m: self.hgust_m.unwrap_or(d.hgust_m),
            amplitudes: self.amplitudes.unwrap_or(d.amplitudes),
            masses,
            controllers: self.controllers.unwrap_or(d.controllers),
            excitation: self.excitation.unwrap_or(d.excitation),
            t_gust_s: self.t_gust_s.unwrap_or(d.t_gust_s),
            duration_s: self.duration_s.or(d.duration_s),
            dt_s: self.dt_s.unwrap_or(d.dt_s),
            limits: ActuatorLimits {
                deflection_rad: self.deflection_limit_rad.or(d.limits.deflection_rad),
                rate_rad_s: self.rate_limit_rad_s.or(d.limits.rate_rad_s),
            },
        }
    }
}

/// A list value of a scenario file in the command-line grammar: a string (`"4..20"`, `"all"`), a
/// number, or an array of strings and numbers (joined with commas).
#[derive(Clone, Debug, PartialEq)]
pub struct ListText(pub String);

struct ListItem(String);

impl<'de> Deserialize<'de> for ListItem {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        struct V;
        impl Visitor<'_> for V {
            type Value = ListItem;
            fn expecting(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
                f.write_str("a string or a number")
            }
            fn visit_str<E: de::Error>(self, v: &str) -> Result<ListItem, E> {
                Ok(ListItem(v.to_string()))
            }
            fn visit_i64<E: de::Error>(self, v: i64) -> Result<ListItem, E> {
                Ok(ListItem(v.to_string()))
            }
            fn visit_u64<E: de::Error>(self, v: u64) -> Result<ListItem, E> {
                Ok(ListItem(v.to_string()))
            }
            fn visit_f64<E: de::Error>(self, v: f64) -> Result<ListItem, E> {
                Ok(ListItem(v.to_string()))
            }
        }
        d.deserialize_any(V)
    }
}

impl<'de> Deserialize<'de> for ListText {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        struct V;
        impl<'de> Visitor<'de> for V {
            type Value = ListText;
            fn expecting(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
                f.write_str(
                    "a string such as \"4..20\", a number, or an array of strings and numbers",
                )
            }
            fn visit_str<E: de::Error>(self, v: &str) -> Result<ListText, E> {
                Ok(ListText(v.to_string()))
            }
            fn visit_i64<E: de::Error>(self, v: i64) -> Result<ListText, E> {
                Ok(ListText(v.to_string()))
            }
            fn visit_u64<E: de::Error>(self, v: u64) -> Result<ListText, E> {
                Ok(ListText(v.to_string()))
            }
            fn visit_f64<E: de::Error>(self, v: f64) -> Result<ListText, E> {
                Ok(ListText(v.to_string()))
            }
            fn visit_seq<A: SeqAccess<'de>>(self, mut seq: A) -> Result<ListText, A::Error> {
                let mut items = Vec::new();
                while let Some(ListItem(s)) = seq.next_element()? {
                    items.push(s);
                }
                Ok(ListText(items.join(",")))
            }
        }
        d.deserialize_any(V)
    }
}

/// The `[excitation]` table of a scenario file.
#[derive(Clone, Debug, Default, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct ExcitationFile {
    /// Step on `u_ail` [deg]; 0 = no excitation.
    pub u_ail_step_deg: Option<f64>,
    /// Step time [s].
    pub t_step_s: Option<f64>,
}

/// The `[limits]` table of a scenario file.
#[derive(Clone, Debug, Default, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct LimitsFile {
    /// Actuator deflection limit [deg].
    pub deflection_deg: Option<f64>,
    /// Actuator rate limit [deg/s].
    pub rate_deg_s: Option<f64>,
}

/// A scenario file (`scenarios/*.toml`) as written: every field optional, list fields in the
/// command-line grammar. Unknown fields are errors.
#[derive(Clone, Debug, Default, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct SweepFile {
    /// Free text describing the sweep.
    pub description: Option<String>,
    /// Gust half-lengths H [m] (RANGE).
    pub hgust_m: Option<ListText>,
    /// Gust amplitudes (numbers in m/s, `"2%U"`, `"cs25:17.07:1"`).
    pub amplitude: Option<ListText>,
    /// Design cases (`"all"`, `"none"`, `[1, 2]`, `["450g"]`).
    pub cases: Option<ListText>,
    /// Extra mass trajectories (`["375g", "ramp:450g..150g@60s"]`).
    pub mass: Option<ListText>,
    /// Controller modes (`["open-loop", "matched", "mmac", "fixed:1"]`).
    pub controller: Option<ListText>,
    /// Gust start [s].
    pub t_gust_s: Option<f64>,
    /// Simulated time [s].
    pub duration_s: Option<f64>,
    /// Integration step [s].
    pub dt_s: Option<f64>,
    /// Detection excitation.
    pub excitation: Option<ExcitationFile>,
    /// Actuator limits.
    pub limits: Option<LimitsFile>,
    /// Where the file was read from (not a field of the file).
    #[serde(skip)]
    pub path: PathBuf,
}

fn line_col(text: &str, offset: usize) -> (usize, usize) {
    let before = text.get(..offset.min(text.len())).unwrap_or(text);
    let line = before.matches('\n').count() + 1;
    let col = before
        .rfind('\n')
        .map_or(before.len(), |p| before.len() - p - 1)
        + 1;
    (line, col)
}

impl SweepFile {
    /// Parses the TOML text of a scenario file; `path` is used in error messages.
    pub fn from_toml_str(text: &str, path: &Path) -> Result<SweepFile, ScenarioError> {
        let mut f: SweepFile = toml::from_str(text).map_err(|e| {
            let msg = e.message().trim().to_string();
            let message = match e.span() {
                Some(sp) => {
                    let (l, c) = line_col(text, sp.start);
                    let src = text.lines().nth(l - 1).unwrap_or("").trim();
                    format!("line {l}, column {c} (`{src}`): {msg}")
                }
                None => msg,
            };
            ScenarioError::File {
                path: path.to_path_buf(),
                message,
            }
        })?;
        f.path = path.to_path_buf();
        Ok(f)
    }

    /// Turns the file's text fields into typed settings; `case_labels` are the bundle's design cases
    /// (for `cases` and `fixed:<case>`). Errors name the file and the field.
    pub fn resolve(&self, case_labels: &[String]) -> Result<SweepOverrides, ScenarioError> {
        let in_file = |e: ScenarioError| ScenarioError::File {
            path: self.path.clone(),
            message: e.to_string(),
        };
        let f = |what: &str, v: Option<f64>| -> Result<Option<f64>, ScenarioError> {
            match v {
                Some(x) if !x.is_finite() => {
                    Err(field_err(what, format!("must be finite, got {x}")))
                }
                other => Ok(other),
            }
        };
        let mut o = SweepOverrides {
            hgust_m: self
                .hgust_m
                .as_ref()
                .map(|t| parse_range(&t.0, "hgust_m"))
                .transpose()
                .map_err(in_file)?,
            amplitudes: self
                .amplitude
                .as_ref()
                .map(|t| parse_amplitudes_as(&t.0, "amplitude"))
                .transpose()
                .map_err(in_file)?,
            cases: self
                .cases
                .as_ref()
                .map(|t| parse_cases_as(&t.0, case_labels, "cases"))
                .transpose()
                .map_err(in_file)?,
            extra_masses: self
                .mass
                .as_ref()
                .map(|t| parse_mass_as(&t.0, "mass"))
                .transpose()
                .map_err(in_file)?,
            controllers: self
                .controller
                .as_ref()
                .map(|t| parse_controllers_as(&t.0, case_labels, "controller"))
                .transpose()
                .map_err(in_file)?,
            t_gust_s: f("t_gust_s", self.t_gust_s).map_err(in_file)?,
            duration_s: f("duration_s", self.duration_s).map_err(in_file)?,
            dt_s: f("dt_s", self.dt_s).map_err(in_file)?,
            ..Default::default()
        };
        if let Some(e) = &self.excitation {
            let d = Excitation::default();
            let ex = Excitation {
                u_ail_step_rad: e.u_ail_step_deg.map_or(d.u_ail_step_rad, f64::to_radians),
                t_step_s: e.t_step_s.unwrap_or(d.t_step_s),
            };
            ex.check("excitation").map_err(in_file)?;
            o.excitation = Some(ex);
        }
        if let Some(l) = &self.limits {
            o.deflection_limit_rad = l.deflection_deg.map(f64::to_radians);
            o.rate_limit_rad_s = l.rate_deg_s.map(f64::to_radians);
        }
        Ok(o)
    }
}

/// Reads and parses a scenario file (`--scenario FILE`); errors name the file and line.
pub fn load_scenario_file(path: &Path) -> Result<SweepFile, ScenarioError> {
    let text = std::fs::read_to_string(path).map_err(|source| ScenarioError::Read {
        path: path.to_path_buf(),
        source,
    })?;
    SweepFile::from_toml_str(&text, path)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn labels() -> Vec<String> {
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

    /// Linear ramp: 450 g -> 150 g over 60 s from 5 s is 300 g at 35 s (midpoint), constant outside.
    #[test]
    fn ramp_tip_mass() {
        let r = MassTrajectory::Ramp {
            from_kg: 0.45,
            to_kg: 0.15,
            t_start_s: 5.0,
            duration_s: 60.0,
        };
        assert_eq!(r.tip_mass_at(0.0, &[]), 0.45);
        assert!((r.tip_mass_at(35.0, &[]) - 0.30).abs() < 1e-15);
        assert!((r.tip_mass_at(20.0, &[]) - 0.375).abs() < 1e-15);
        assert_eq!(r.tip_mass_at(100.0, &[]), 0.15);
        assert!(r.is_varying());
        assert_eq!(
            MassTrajectory::Case(2).tip_mass_at(3.0, &[0.45, 0.3, 0.15]),
            0.15
        );
        assert_eq!(r.mass_bounds(&[]), (0.15, 0.45));
        assert_eq!(nearest_case(0.375, &[0.45, 0.3, 0.15]), 0); // tie 0.075/0.075: first
        assert_eq!(nearest_case(0.2, &[0.45, 0.3, 0.15]), 2);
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

    #[test]
    fn modes_need_what_the_bundle_has() {
        let l = labels();
        assert_eq!(
            default_controllers(&[false; 3], &[false; 3]),
            vec![ControllerMode::OpenLoop]
        );
        assert_eq!(
            default_controllers(&[true; 3], &[false; 3]),
            vec![ControllerMode::OpenLoop, ControllerMode::Matched]
        );
        assert_eq!(default_controllers(&[true; 3], &[true; 3]).len(), 3);
        assert!(
            check_modes_available(&[ControllerMode::OpenLoop], &l, &[false; 3], &[false; 3])
                .is_ok()
        );
        let e = check_modes_available(
            &[ControllerMode::Matched],
            &l,
            &[true, false, true],
            &[false; 3],
        )
        .unwrap_err();
        assert!(
            e.to_string().contains("matched") && e.to_string().contains("300g"),
            "{e}"
        );
        let e = check_modes_available(
            &[ControllerMode::Mmac],
            &l,
            &[true; 3],
            &[true, true, false],
        )
        .unwrap_err();
        assert!(
            e.to_string().contains("detection filter") && e.to_string().contains("150g"),
            "{e}"
        );
        assert!(check_modes_available(
            &[ControllerMode::Fixed(1)],
            &l,
            &[false, true, false],
            &[false; 3]
        )
        .is_ok());
        assert!(check_modes_available(
            &[ControllerMode::Fixed(0)],
            &l,
            &[false, true, false],
            &[false; 3]
        )
        .is_err());
        assert!(
            check_modes_available(&[ControllerMode::Fixed(5)], &l, &[true; 3], &[true; 3]).is_err()
        );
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
        for (s, frag) in [
            ("0", "positive"),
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
                t_step_s: 2.0
            }
        );
        assert_eq!(Excitation::default().label(), "1deg@1s");
        assert!(Excitation::parse("1@1s").is_err());
        assert!(Excitation::parse("1deg@-1s").is_err());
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

    fn spec() -> SweepSpec {
        SweepSpec::defaults(
            3,
            vec![
                ControllerMode::OpenLoop,
                ControllerMode::Matched,
                ControllerMode::Mmac,
            ],
        )
    }

    #[test]
    fn defaults_validate_and_time() {
        let s = spec();
        s.validate().unwrap();
        assert_eq!(s.hgust_m.len(), 10);
        // t_gust + 2 H_max / U + 3 s = 15 + 40/50 + 3 = 18.8 s; 18.8 / 0.002 = 9400 steps.
        assert!((s.duration_for(50.0) - 18.8).abs() < 1e-12);
        assert_eq!(s.n_steps(50.0), 9400);
        s.check_timing(50.0).unwrap();
        assert_eq!(s.run_modes().len(), 3);
        let mut t = s.clone();
        t.controllers = vec![ControllerMode::Mmac];
        assert_eq!(
            t.run_modes(),
            vec![ControllerMode::OpenLoop, ControllerMode::Mmac]
        );
    }

    type Mutation = fn(&mut SweepSpec);

    #[test]
    fn validation_names_the_field() {
        let cases: Vec<(Mutation, &str)> = vec![
            (|s| s.hgust_m.clear(), "hgust_m"),
            (|s| s.hgust_m[0] = -1.0, "hgust_m"),
            (
                |s| s.amplitudes = vec![AmplitudeSpec::Mps(0.0)],
                "amplitudes",
            ),
            (|s| s.masses.clear(), "masses"),
            (
                |s| s.masses.push(MassTrajectory::Constant { tip_mass_kg: 2.0 }),
                "masses",
            ),
            (|s| s.masses.push(MassTrajectory::Case(0)), "masses"),
            (|s| s.controllers.push(ControllerMode::Mmac), "controllers"),
            (|s| s.dt_s = 0.0, "dt_s"),
            (|s| s.t_gust_s = f64::NAN, "t_gust_s"),
            (|s| s.duration_s = Some(10.0), "duration_s"),
            (|s| s.excitation.t_step_s = 20.0, "excitation.t_step_s"),
            (|s| s.limits.rate_rad_s = Some(-1.0), "limits.rate"),
        ];
        for (f, field) in cases {
            let mut s = spec();
            f(&mut s);
            let e = s.validate().unwrap_err().to_string();
            assert!(e.starts_with(field), "{field}: {e}");
        }
        let mut s = spec();
        s.duration_s = Some(15.5); // the 20 m gust lasts 0.8 s: ends at 15.8 s
        s.validate().unwrap();
        assert!(s
            .check_timing(50.0)
            .unwrap_err()
            .to_string()
            .starts_with("duration_s"));
        let mut s = spec();
        s.dt_s = 0.01; // the 4 m gust lasts 0.16 s: 16 steps < 20
        assert!(s
            .check_timing(50.0)
            .unwrap_err()
            .to_string()
            .starts_with("dt_s"));
    }

    #[test]
    fn expansion_order_is_mass_amplitude_h() {
        let mut s = spec();
        s.hgust_m = vec![4.0, 8.0];
        s.amplitudes = vec![
            AmplitudeSpec::Mps(1.0),
            AmplitudeSpec::Cs25 {
                u_ref_mps: 17.07,
                f_g: 1.0,
            },
        ];
        s.masses = vec![
            MassTrajectory::Case(0),
            MassTrajectory::Constant { tip_mass_kg: 0.375 },
        ];
        let g = expand(&s, 50.0);
        assert_eq!(g.len(), 8);
        for (i, sc) in g.iter().enumerate() {
            assert_eq!(sc.id, i);
            assert_eq!(sc.hgust_m, [4.0, 8.0][i % 2]);
            assert_eq!(sc.amplitude, s.amplitudes[(i / 2) % 2]);
            assert_eq!(sc.mass, s.masses[i / 4]);
        }
        assert!((g[3].amplitude_mps - gust::cs25_design_gust_mps(8.0, 17.07, 1.0)).abs() < 1e-15);
    }

    #[test]
    fn shards_partition_the_grid() {
        let g = expand(&spec(), 50.0);
        for n in [1, 2, 3, 7, 31, 40] {
            let mut ids: Vec<usize> = Vec::new();
            for k in 1..=n {
                let sh = shard(&g, k, n).unwrap();
                assert!(sh.len() <= g.len().div_ceil(n));
                ids.extend(sh.iter().map(|s| s.id));
            }
            ids.sort();
            assert_eq!(ids, (0..g.len()).collect::<Vec<_>>(), "n = {n}");
        }
        assert_eq!(shard(&g, 2, 4).unwrap(), shard(&g, 2, 4).unwrap());
        assert!(shard(&g, 0, 4).is_err());
        assert!(shard(&g, 5, 4).is_err());
        assert_eq!(parse_shard("2/8").unwrap(), Shard { k: 2, n: 8 });
        assert_eq!(parse_shard("2/8").unwrap().to_string(), "2/8");
        for s in ["0/8", "9/8", "1/0", "2", "a/b", "-1/3"] {
            assert!(
                parse_shard(s).unwrap_err().to_string().contains("--shard"),
                "{s}"
            );
        }
    }

    /// 4096 runs x 100 states x 3 copies x 8 B + 4096 KiB = 9830400 + 4194304 bytes (hand count).
    #[test]
    fn memory_estimate() {
        let g = GridSize {
            n_runs: 4096,
            states_per_run: 100,
            n_steps: 1000,
            ..Default::default()
        };
        assert_eq!(estimate_memory_bytes(&g), 4096 * 100 * 24 + 4096 * 1024);
        let h = GridSize {
            history_runs: 2,
            history_columns: 9,
            ..g
        };
        assert_eq!(
            estimate_memory_bytes(&h) - estimate_memory_bytes(&g),
            2 * 1000 * 10 * 8
        );
        let huge = GridSize {
            n_runs: usize::MAX,
            states_per_run: usize::MAX,
            ..g
        };
        assert_eq!(estimate_memory_bytes(&huge), u64::MAX);
        assert!(check_memory(&g, DEFAULT_MEMORY_LIMIT_BYTES).is_ok());
        let e = check_memory(
            &GridSize {
                n_runs: 1 << 30,
                states_per_run: 200,
                ..g
            },
            DEFAULT_MEMORY_LIMIT_BYTES,
        );
        assert!(e.unwrap_err().to_string().contains("too large for memory"));
    }

    #[test]
    fn file_fields_layer_under_the_cli() {
        let text = r#"
            hgust_m = "4..20:5"
            amplitude = [1, "2%U"]
            cases = [1, "150g"]
            mass = ["375g"]
            controller = "open-loop,fixed:2"
            t_gust_s = 10
            dt_s = 0.001
            [excitation]
            u_ail_step_deg = 2.0
            [limits]
            deflection_deg = 20
        "#;
        let f = SweepFile::from_toml_str(text, Path::new("t.toml")).unwrap();
        let file = f.resolve(&labels()).unwrap();
        let cli = SweepOverrides {
            hgust_m: Some(vec![8.0]),
            dt_s: Some(0.002),
            ..Default::default()
        };
        let s = cli.over(file).build(3, vec![ControllerMode::OpenLoop]);
        s.validate().unwrap();
        assert_eq!(s.hgust_m, vec![8.0]);
        assert_eq!(s.dt_s, 0.002);
        assert_eq!(s.t_gust_s, 10.0);
        assert_eq!(
            s.amplitudes,
            vec![
                AmplitudeSpec::Mps(1.0),
                AmplitudeSpec::FractionOfAirspeed(0.02)
            ]
        );
        assert_eq!(
            s.masses,
            vec![
                MassTrajectory::Case(0),
                MassTrajectory::Case(2),
                MassTrajectory::Constant { tip_mass_kg: 0.375 }
            ]
        );
        assert_eq!(
            s.controllers,
            vec![ControllerMode::OpenLoop, ControllerMode::Fixed(1)]
        );
        assert_eq!(
            s.excitation,
            Excitation {
                u_ail_step_rad: 2f64.to_radians(),
                t_step_s: 1.0
            }
        );
        assert_eq!(s.limits.deflection_rad, Some(20f64.to_radians()));
        assert_eq!(s.limits.rate_rad_s, None);
    }

    #[test]
    fn bad_files_name_the_file_line_and_field() {
        let p = Path::new("bad.toml");
        let e = SweepFile::from_toml_str("hgst_m = \"4..20\"\n", p)
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("bad.toml") && e.contains("line 1") && e.contains("hgst_m"),
            "{e}"
        );
        let e = SweepFile::from_toml_str("dt_s = \"fast\"\n", p)
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("bad.toml") && e.contains("dt_s") || e.contains("line 1"),
            "{e}"
        );
        let e = SweepFile::from_toml_str("[excitation]\nstep = 1\n", p)
            .unwrap_err()
            .to_string();
        assert!(e.contains("line 2") && e.contains("step"), "{e}");
        let e = SweepFile::from_toml_str("hgust_m = \"20..4\"\n", p)
            .unwrap()
            .resolve(&labels())
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("bad.toml") && e.contains("hgust_m") && e.contains("reversed"),
            "{e}"
        );
        let e = SweepFile::from_toml_str("cases = [7]\n", p)
            .unwrap()
            .resolve(&labels())
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("bad.toml") && e.contains("cases") && e.contains("unknown case '7'"),
            "{e}"
        );
        let e = SweepFile::from_toml_str("hgust_m = 4..20\n", p)
            .unwrap_err()
            .to_string();
        assert!(e.contains("bad.toml") && e.contains("line 1"), "{e}");
        let e = load_scenario_file(Path::new("/nonexistent/x.toml"))
            .unwrap_err()
            .to_string();
        assert!(e.contains("/nonexistent/x.toml"), "{e}");
    }
}
