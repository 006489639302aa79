//! Results (DESIGN.md §4.2): `scenarios.csv`, `envelope.csv`, `run.json`, `envelope.svg` and, on
//! request, `histories.csv`; the WRBM envelopes over the swept gust half-lengths; reading results back
//! and merging shard directories (`sweep merge`, DESIGN.md §6); a one-screen summary table.
//!
//! Every file is first written under a temporary name (`.<name>.tmp-<pid>`) in the output directory
//! and renamed when all are complete, so an interrupted run leaves no half-written file that looks
//! whole. Row order is canonical (scenario id, then controller mode in run order with `open-loop`
//! first), so a merged set of shards writes the same bytes as the unsharded run.
//!
//! `histories.csv` is in long format: columns `scenario`, `controller`, `t_s`, then the named
//! columns of the histories (the same names, in the same order, for every history), one line per
//! history and time step.

use serde::{Deserialize, Serialize};
use std::collections::BTreeSet;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

/// Status of a run that finished normally; any other status excludes the row from the envelopes.
pub const STATUS_OK: &str = "ok";

/// Label of the open-loop reference mode.
pub const OPEN_LOOP: &str = "open-loop";

/// Columns of `scenarios.csv`, in order.
pub const SCENARIO_COLUMNS: [&str; 14] = [
    "scenario",
    "hgust_m",
    "amplitude_mps",
    "amplitude_spec",
    "mass_trajectory",
    "tip_mass_at_gust_kg",
    "controller",
    "wrbm_peak_nm",
    "wrbm_peak_pos_nm",
    "wrbm_peak_neg_nm",
    "wrbm_peak_ol_nm",
    "reduction_pct",
    "case_selected_at_gust",
    "status",
];

/// Columns of `envelope.csv`, in order.
pub const ENVELOPE_COLUMNS: [&str; 11] = [
    "mass_trajectory",
    "amplitude_spec",
    "amplitude_mps",
    "controller",
    "wrbm_env_ol_nm",
    "wrbm_env_cl_nm",
    "reduction_pct",
    "hgust_crit_ol_m",
    "hgust_crit_cl_m",
    "n_hgust",
    "n_flagged",
];

/// Errors of the `report` module; messages name the file or directory.
#[derive(Debug, thiserror::Error)]
pub enum ReportError {
    /// The output directory cannot be created.
    #[error("cannot create output directory {}: {source}", path.display())]
    CreateDir {
        /// The directory.
        path: PathBuf,
        /// The I/O error.
        source: std::io::Error,
    },
    /// A result file cannot be written.
    #[error("cannot write {}: {source}", path.display())]
    Write {
        /// The file.
        path: PathBuf,
        /// The I/O error.
        source: std::io::Error,
    },
    /// A result file cannot be read.
    #[error("cannot read {}: {source}", path.display())]
    Read {
        /// The file.
        path: PathBuf,
        /// The I/O error.
        source: std::io::Error,
    },
    /// A result file that does not parse.
    #[error("{}: {message}", path.display())]
    Parse {
        /// The file.
        path: PathBuf,
        /// What is wrong, with the line where known.
        message: String,
    },
    /// Rows or histories that contradict each other.
    #[error("{what}: {reason}")]
    Invalid {
        /// What was checked.
        what: String,
        /// Why it was refused.
        reason: String,
    },
    /// Shard directories that cannot be merged.
    #[error("merge: {0}")]
    Merge(String),
}

/// One row of `scenarios.csv`: one scenario under one controller mode.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ScenarioRow {
    /// Scenario id in the full grid.
    pub scenario: usize,
    /// Gust half-length H [m].
    pub hgust_m: f64,
    /// Peak gust velocity U_gust,max [m/s].
    pub amplitude_mps: f64,
    /// The amplitude as specified (`1`, `2%U`, `cs25:17.07:1`); envelopes group by it.
    pub amplitude_spec: String,
    /// Mass trajectory label (`450g`, `375g`, `ramp:450g..150g@60s`).
    pub mass_trajectory: String,
    /// Tip mass at the gust start [kg].
    pub tip_mass_at_gust_kg: f64,
    /// Controller mode label (`open-loop`, `matched`, `mmac`, `fixed:450g`).
    pub controller: String,
    /// Peak incremental WRBM `max_t>=t_gust |wrbm(t) - wrbm(t_gust)|` [N m].
    pub wrbm_peak_nm: f64,
    /// Largest positive increment `max (wrbm(t) - wrbm(t_gust))` [N m].
    pub wrbm_peak_pos_nm: f64,
    /// Largest negative increment `min (wrbm(t) - wrbm(t_gust))` [N m] (<= 0).
    pub wrbm_peak_neg_nm: f64,
    /// Peak of the open-loop run of the same scenario [N m].
    pub wrbm_peak_ol_nm: f64,
    /// `100 (1 - wrbm_peak / wrbm_peak_ol)` [%].
    pub reduction_pct: f64,
    /// Label of the case whose controller dominates at the gust start (empty for open loop).
    pub case_selected_at_gust: String,
    /// `ok`, `diverged`, `unstable`, ...
    pub status: String,
}

/// One row of `envelope.csv`: a mass trajectory, amplitude and controller mode over all swept H.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct EnvelopeRow {
    /// Mass trajectory label.
    pub mass_trajectory: String,
    /// Amplitude as specified.
    pub amplitude_spec: String,
    /// Peak gust velocity [m/s] (for an H-dependent amplitude such as cs25: the one at `hgust_crit_ol_m`).
    pub amplitude_mps: f64,
    /// Controller mode label.
    pub controller: String,
    /// Open-loop envelope: max over H of the open-loop peaks [N m].
    pub wrbm_env_ol_nm: f64,
    /// Closed-loop envelope: max over H of the peaks of this mode [N m].
    pub wrbm_env_cl_nm: f64,
    /// `100 (1 - env_cl / env_ol)` [%].
    pub reduction_pct: f64,
    /// H where the open-loop envelope is reached [m].
    pub hgust_crit_ol_m: f64,
    /// H where the closed-loop envelope is reached [m].
    pub hgust_crit_cl_m: f64,
    /// Number of H values in the envelope (rows with status ok).
    pub n_hgust: usize,
    /// Number of rows left out because their status was not ok (or a peak was not finite).
    pub n_flagged: usize,
}

/// Facts about a run, written as `run.json`.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct RunInfo {
    /// gustsweep version.
    pub version: String,
    /// Bundle name.
    pub bundle_name: String,
    /// SHA-256 of the bundle JSON (hex).
    pub bundle_sha256: String,
    /// Backend actually used (`cpu`, `gpu`; `cpu+gpu` after merging mixed shards).
    pub backend: String,
    /// Adapter actually used (GPU name or CPU description).
    pub adapter: String,
    /// Driver (GPU driver info; empty on the CPU).
    pub driver: String,
    /// `f64` or `f32`.
    pub precision: String,
    /// Integration step [s].
    pub dt_s: f64,
    /// Time steps per run.
    pub steps: u64,
    /// Scenarios in this run (this shard).
    pub n_scenarios: usize,
    /// Runs = scenarios x modes in this run.
    pub n_runs: usize,
    /// Worker threads.
    pub threads: usize,
    /// `K/N` when this is a shard, `None` for a whole grid.
    pub shard: Option<String>,
    /// Wall time of the simulation [s] (sum over shards after merging).
    pub wall_time_s: f64,
    /// Scenario-steps per second (wall-time weighted mean over shards after merging).
    pub scenario_steps_per_s: f64,
    /// Rows whose status is not ok.
    pub n_flagged: usize,
}

/// A time history of one run.
#[derive(Clone, Debug, PartialEq)]
pub struct History {
    /// Scenario id.
    pub scenario: usize,
    /// Controller mode label.
    pub controller: String,
    /// Time [s].
    pub t_s: Vec<f64>,
    /// Named columns (name with unit, e.g. `wrbm_nm`), each as long as `t_s`.
    pub columns: Vec<(String, Vec<f64>)>,
}

// ------------------------------------------------------------------------------------------------
// Canonical order and envelopes

/// Controller labels in run order: `open-loop` first, then the order of first appearance when the
/// rows are taken by scenario id.
fn controller_order(rows: &[ScenarioRow]) -> Vec<String> {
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
fn canonical(rows: &[ScenarioRow]) -> Vec<ScenarioRow> {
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

fn check_unique(rows: &[ScenarioRow]) -> Result<(), ReportError> {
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

fn usable(r: &ScenarioRow) -> bool {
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

// ------------------------------------------------------------------------------------------------
// Writing

fn csv_bytes<T: Serialize>(
    items: &[T],
    header: &[&str],
    what: &str,
) -> Result<Vec<u8>, ReportError> {
    let invalid = |e: csv::Error| ReportError::Invalid {
        what: what.to_string(),
        reason: e.to_string(),
    };
    let mut w = csv::WriterBuilder::new()
        .has_headers(false)
        .from_writer(Vec::new());
    w.write_record(header).map_err(invalid)?;
    for it in items {
        w.serialize(it).map_err(invalid)?;
    }
    w.into_inner().map_err(|e| ReportError::Invalid {
        what: what.to_string(),
        reason: e.to_string(),
    })
}

fn histories_csv(histories: &[History]) -> Result<Vec<u8>, ReportError> {
    let first = &histories[0];
    let names: Vec<&str> = first.columns.iter().map(|(n, _)| n.as_str()).collect();
    for h in histories {
        let what = format!("history of scenario {} ({})", h.scenario, h.controller);
        let these: Vec<&str> = h.columns.iter().map(|(n, _)| n.as_str()).collect();
        if these != names {
            return Err(ReportError::Invalid {
                what,
                reason: format!(
                    "columns [{}] differ from [{}] of the first history",
                    these.join(", "),
                    names.join(", ")
                ),
            });
        }
        for (n, c) in &h.columns {
            if c.len() != h.t_s.len() {
                return Err(ReportError::Invalid {
                    what,
                    reason: format!(
                        "column '{n}' has {} values but t_s has {}",
                        c.len(),
                        h.t_s.len()
                    ),
                });
            }
        }
    }
    let mut out = String::new();
    out.push_str("scenario,controller,t_s");
    for n in &names {
        out.push(',');
        out.push_str(&csv_field(n));
    }
    out.push('\n');
    for h in histories {
        let ctl = csv_field(&h.controller);
        for (k, t) in h.t_s.iter().enumerate() {
            let _ = write!(out, "{},{ctl},{t}", h.scenario);
            for (_, c) in &h.columns {
                let _ = write!(out, ",{}", c[k]);
            }
            out.push('\n');
        }
    }
    Ok(out.into_bytes())
}

fn csv_field(s: &str) -> String {
    if s.contains([',', '"', '\n', '\r']) {
        format!("\"{}\"", s.replace('"', "\"\""))
    } else {
        s.to_string()
    }
}

/// Writes the result files into `dir` (created if missing) and returns their paths:
/// `scenarios.csv` (rows in canonical order), `envelope.csv` ([`envelopes`] of the rows), `run.json`,
/// `envelope.svg` and, when `histories` is not empty, `histories.csv`. Everything is checked and
/// rendered before the directory is touched (duplicate rows or inconsistent histories write
/// nothing); each file goes to a temporary name first and all are renamed at the end.
pub fn write_results(
    dir: &Path,
    rows: &[ScenarioRow],
    info: &RunInfo,
    histories: &[History],
) -> Result<Vec<PathBuf>, ReportError> {
    let rows = canonical(rows);
    check_unique(&rows)?;
    let env = envelopes(&rows);
    let mut files: Vec<(&str, Vec<u8>)> = vec![
        (
            "scenarios.csv",
            csv_bytes(&rows, &SCENARIO_COLUMNS, "scenarios.csv")?,
        ),
        (
            "envelope.csv",
            csv_bytes(&env, &ENVELOPE_COLUMNS, "envelope.csv")?,
        ),
        ("run.json", {
            let mut j = serde_json::to_string_pretty(info).map_err(|e| ReportError::Invalid {
                what: "run.json".into(),
                reason: e.to_string(),
            })?;
            j.push('\n');
            j.into_bytes()
        }),
        (
            "envelope.svg",
            envelope_svg(&rows, &info.bundle_name).into_bytes(),
        ),
    ];
    if !histories.is_empty() {
        files.push(("histories.csv", histories_csv(histories)?));
    }
    let files: Vec<(&str, &[u8])> = files.iter().map(|(n, b)| (*n, b.as_slice())).collect();
    crate::io::write_set_atomic(dir, &files).map_err(|e| match e {
        crate::io::WriteError::CreateDir { path, source } => {
            ReportError::CreateDir { path, source }
        }
        crate::io::WriteError::Write { path, source } => ReportError::Write { path, source },
    })
}

// ------------------------------------------------------------------------------------------------
// Reading and merging

/// Reads `scenarios.csv`; errors name the file, the line and the missing column.
pub fn read_scenarios_csv(path: &Path) -> Result<Vec<ScenarioRow>, ReportError> {
    let bytes = std::fs::read(path).map_err(|source| ReportError::Read {
        path: path.to_path_buf(),
        source,
    })?;
    let parse = |message: String| ReportError::Parse {
        path: path.to_path_buf(),
        message,
    };
    let mut r = csv::Reader::from_reader(bytes.as_slice());
    let headers = r.headers().map_err(|e| parse(e.to_string()))?.clone();
    for c in SCENARIO_COLUMNS {
        if !headers.iter().any(|h| h == c) {
            return Err(parse(format!("missing column '{c}'")));
        }
    }
    let mut rows = Vec::new();
    for (i, rec) in r.deserialize::<ScenarioRow>().enumerate() {
        rows.push(rec.map_err(|e| parse(format!("line {}: {e}", i + 2)))?);
    }
    Ok(rows)
}

/// Reads `run.json`.
pub fn read_run_json(path: &Path) -> Result<RunInfo, ReportError> {
    let text = std::fs::read_to_string(path).map_err(|source| ReportError::Read {
        path: path.to_path_buf(),
        source,
    })?;
    serde_json::from_str(&text).map_err(|e| ReportError::Parse {
        path: path.to_path_buf(),
        message: e.to_string(),
    })
}

fn join_distinct<'a>(vals: impl Iterator<Item = &'a str>) -> String {
    let mut v: Vec<&str> = Vec::new();
    for s in vals {
        if !v.contains(&s) {
            v.push(s);
        }
    }
    v.join("+")
}

/// Joins shard directories (each holding `scenarios.csv` and `run.json`) for `sweep merge`: the
/// union of the rows in canonical order. Refused: shards of different runs (bundle, version,
/// precision, dt, steps, grid size or controller modes differ), a repeated or missing shard of a
/// `K/N` set, and a (scenario, controller) pair present twice. The merged [`RunInfo`] sums the
/// counts and wall times and has no shard; write it with [`write_results`], which recomputes the
/// envelopes exactly as for a single run.
pub fn merge(dirs: &[PathBuf]) -> Result<(Vec<ScenarioRow>, RunInfo), ReportError> {
    if dirs.is_empty() {
        return Err(ReportError::Merge("no directories given".into()));
    }
    let mut infos = Vec::with_capacity(dirs.len());
    let mut all: Vec<(ScenarioRow, usize)> = Vec::new();
    for (d, dir) in dirs.iter().enumerate() {
        infos.push(read_run_json(&dir.join("run.json"))?);
        all.extend(
            read_scenarios_csv(&dir.join("scenarios.csv"))?
                .into_iter()
                .map(|r| (r, d)),
        );
    }
    let i0 = &infos[0];
    for (d, i) in infos.iter().enumerate().skip(1) {
        let diff = |field: &str, a: String, b: String| {
            ReportError::Merge(format!(
                "{} and {} come from different runs: {field} is {a} vs {b}",
                dirs[0].display(),
                dirs[d].display()
            ))
        };
        if i.bundle_sha256 != i0.bundle_sha256 {
            return Err(diff(
                "bundle_sha256",
                i0.bundle_sha256.clone(),
                i.bundle_sha256.clone(),
            ));
        }
        if i.version != i0.version {
            return Err(diff("version", i0.version.clone(), i.version.clone()));
        }
        if i.precision != i0.precision {
            return Err(diff("precision", i0.precision.clone(), i.precision.clone()));
        }
        if i.dt_s != i0.dt_s {
            return Err(diff("dt_s", i0.dt_s.to_string(), i.dt_s.to_string()));
        }
        if i.steps != i0.steps {
            return Err(diff("steps", i0.steps.to_string(), i.steps.to_string()));
        }
    }
    // The same controller modes in every directory that has rows.
    let modes_of = |d: usize| -> BTreeSet<&str> {
        all.iter()
            .filter(|(_, k)| *k == d)
            .map(|(r, _)| r.controller.as_str())
            .collect()
    };
    let with_rows: Vec<usize> = (0..dirs.len())
        .filter(|&d| !modes_of(d).is_empty())
        .collect();
    if let Some((&first, rest)) = with_rows.split_first() {
        for &d in rest {
            let (a, b) = (modes_of(first), modes_of(d));
            if a != b {
                return Err(ReportError::Merge(format!(
                    "{} and {} come from different runs: controller modes are {} vs {}",
                    dirs[first].display(),
                    dirs[d].display(),
                    a.into_iter().collect::<Vec<_>>().join(","),
                    b.into_iter().collect::<Vec<_>>().join(",")
                )));
            }
        }
    }
    // Shard bookkeeping.
    let shards: Vec<Option<&String>> = infos.iter().map(|i| i.shard.as_ref()).collect();
    if shards.iter().any(Option::is_some) {
        let mut n_all = None;
        let mut seen: BTreeSet<usize> = BTreeSet::new();
        for (d, s) in shards.iter().enumerate() {
            let s = s.ok_or_else(|| {
                ReportError::Merge(format!(
                    "{} is not a shard but other directories are",
                    dirs[d].display()
                ))
            })?;
            let sh = crate::scenario::parse_shard(s).map_err(|e| ReportError::Parse {
                path: dirs[d].join("run.json"),
                message: e.to_string(),
            })?;
            if *n_all.get_or_insert(sh.n) != sh.n {
                return Err(ReportError::Merge(format!(
                    "{} is shard {s} but others are out of {}",
                    dirs[d].display(),
                    n_all.unwrap_or(0)
                )));
            }
            if !seen.insert(sh.k) {
                return Err(ReportError::Merge(format!(
                    "shard {s} is given twice ({})",
                    dirs[d].display()
                )));
            }
        }
        let n = n_all.unwrap_or(0);
        let missing: Vec<String> = (1..=n)
            .filter(|k| !seen.contains(k))
            .map(|k| format!("{k}/{n}"))
            .collect();
        if !missing.is_empty() {
            return Err(ReportError::Merge(format!(
                "shard(s) {} missing",
                missing.join(", ")
            )));
        }
    }
    // Union with duplicate detection (naming both directories).
    all.sort_by_key(|(r, _)| r.scenario);
    for a in 0..all.len() {
        let mut b = a + 1;
        while b < all.len() && all[b].0.scenario == all[a].0.scenario {
            if all[b].0.controller == all[a].0.controller {
                return Err(ReportError::Merge(format!(
                    "scenario {} under controller '{}' is in both {} and {}",
                    all[a].0.scenario,
                    all[a].0.controller,
                    dirs[all[a].1].display(),
                    dirs[all[b].1].display()
                )));
            }
            b += 1;
        }
    }
    let rows = canonical(&all.into_iter().map(|(r, _)| r).collect::<Vec<_>>());
    let wall: f64 = infos.iter().map(|i| i.wall_time_s).sum();
    let weighted: f64 = infos
        .iter()
        .map(|i| i.scenario_steps_per_s * i.wall_time_s)
        .sum();
    let info = RunInfo {
        version: i0.version.clone(),
        bundle_name: i0.bundle_name.clone(),
        bundle_sha256: i0.bundle_sha256.clone(),
        backend: join_distinct(infos.iter().map(|i| i.backend.as_str())),
        adapter: join_distinct(infos.iter().map(|i| i.adapter.as_str())),
        driver: join_distinct(infos.iter().map(|i| i.driver.as_str())),
        precision: i0.precision.clone(),
        dt_s: i0.dt_s,
        steps: i0.steps,
        n_scenarios: infos.iter().map(|i| i.n_scenarios).sum(),
        n_runs: infos.iter().map(|i| i.n_runs).sum(),
        threads: infos.iter().map(|i| i.threads).max().unwrap_or(0),
        shard: None,
        wall_time_s: wall,
        scenario_steps_per_s: if wall > 0.0 { weighted / wall } else { 0.0 },
        n_flagged: infos.iter().map(|i| i.n_flagged).sum(),
    };
    Ok((rows, info))
}

// ------------------------------------------------------------------------------------------------
// Terminal summary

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

/// A one-screen plain-text summary: counts, then the envelope table (mass trajectory, amplitude,
/// mode, open- and closed-loop envelopes, reduction, critical H), or, for more than
/// [`SUMMARY_MAX_ROWS`] envelope rows, one line per mode with the minimum / median / maximum reduction
/// and the worst closed-loop envelope.
pub fn summary_table(rows: &[ScenarioRow], envelopes: &[EnvelopeRow]) -> String {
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
    let flagged = rows.iter().filter(|r| r.status != STATUS_OK).count();
    let mut out = format!(
        "{n_scen} scenarios x {} modes = {} runs, {flagged} flagged (status not ok)\n",
        modes.len(),
        rows.len()
    );
    if envelopes.len() <= SUMMARY_MAX_ROWS {
        let body: Vec<Vec<String>> = envelopes
            .iter()
            .map(|e| {
                vec![
                    e.mass_trajectory.clone(),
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
                "env OL [N m]",
                "env CL [N m]",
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
                "worst env CL [N m]",
                "at",
            ],
            &body,
            &mut out,
        );
        let _ = writeln!(out, "({} envelope rows: see envelope.csv)", envelopes.len());
    }
    out
}

// ------------------------------------------------------------------------------------------------
// SVG plot

/// Most panels drawn in `envelope.svg`.
pub const SVG_MAX_PANELS: usize = 24;

const PALETTE: [&str; 10] = [
    "#000000", "#1f77b4", "#d62728", "#2ca02c", "#ff7f0e", "#9467bd", "#8c564b", "#e377c2",
    "#17becf", "#bcbd22",
];

fn esc(s: &str) -> String {
    s.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
        .replace('"', "&quot;")
        .replace('\'', "&apos;")
}

/// A 1-2-5 tick step giving about five intervals over `span`.
fn nice_step(span: f64) -> f64 {
    let raw = if span > 0.0 { span / 5.0 } else { 1.0 };
    let mag = 10f64.powf(raw.log10().floor());
    [1.0, 2.0, 5.0, 10.0]
        .iter()
        .map(|m| m * mag)
        .find(|s| *s >= raw)
        .unwrap_or(10.0 * mag)
}

/// Ticks from the multiple of the step at or below `lo` to the first at or above `hi` (the axis
/// then spans the ticks); returns (ticks, step).
fn nice_ticks(lo: f64, hi: f64) -> (Vec<f64>, f64) {
    let step = nice_step(hi - lo);
    let (a, b) = ((lo / step).floor() as i64, (hi / step - 1e-9).ceil() as i64);
    ((a..=b.max(a + 1)).map(|k| k as f64 * step).collect(), step)
}

/// Ticks at multiples of the step inside [lo, hi] (the axis spans the data); returns (ticks, step).
fn ticks_inside(lo: f64, hi: f64) -> (Vec<f64>, f64) {
    let step = nice_step(hi - lo);
    let (a, b) = (
        (lo / step - 1e-9).ceil() as i64,
        (hi / step + 1e-9).floor() as i64,
    );
    ((a..=b).map(|k| k as f64 * step).collect(), step)
}

fn tick_label(v: f64, step: f64) -> String {
    let decimals = if step >= 1.0 {
        0
    } else {
        (-step.log10().floor()) as usize
    };
    let s = format!("{v:.decimals$}");
    if s == "-0" {
        "0".into()
    } else {
        s
    }
}

fn amp_title(spec: &str) -> String {
    if spec.parse::<f64>().is_ok() {
        format!("{spec} m/s")
    } else {
        spec.to_string()
    }
}

/// The envelope plot: WRBM peak [N m] against H [m] for open loop and every controller mode, one
/// panel per (mass trajectory, amplitude) when there are at most 12 such pairs, else one panel per
/// mass trajectory at the first amplitude (at most [`SVG_MAX_PANELS`] panels). Rows with status not
/// ok are not drawn. Hand-written SVG 1.1.
pub fn envelope_svg(rows: &[ScenarioRow], title: &str) -> String {
    let rows = canonical(rows);
    let mut masses: Vec<&str> = Vec::new();
    let mut amps: Vec<&str> = Vec::new();
    for r in &rows {
        if !masses.contains(&r.mass_trajectory.as_str()) {
            masses.push(&r.mass_trajectory);
        }
        if !amps.contains(&r.amplitude_spec.as_str()) {
            amps.push(&r.amplitude_spec);
        }
    }
    let mut panels: Vec<(&str, &str)> = if masses.len() * amps.len() <= 12 {
        masses
            .iter()
            .flat_map(|m| amps.iter().map(move |a| (*m, *a)))
            .collect()
    } else {
        masses.iter().map(|m| (*m, amps[0])).collect()
    };
    let n_all = panels.len();
    panels.truncate(SVG_MAX_PANELS);
    let modes: Vec<String> = controller_order(&rows)
        .into_iter()
        .filter(|c| rows.iter().any(|r| &r.controller == c))
        .collect();
    let (pw, ph) = (380.0, 280.0);
    let (ml, mr, mt, mb) = (70.0, 15.0, 30.0, 45.0);
    let cols = panels.len().clamp(1, 3);
    let nrows = panels.len().div_ceil(cols).max(1);
    let top = 50.0;
    let width = cols as f64 * pw + 20.0;
    let height = top + nrows as f64 * ph + 10.0;
    let mut s = String::new();
    let _ = writeln!(
        s,
        r#"<svg xmlns="http://www.w3.org/2000/svg" width="{width}" height="{height}" viewBox="0 0 {width} {height}" font-family="sans-serif" font-size="12">"#
    );
    let _ = writeln!(
        s,
        r#"<rect x="0" y="0" width="{width}" height="{height}" fill="white"/>"#
    );
    let mut heading = "WRBM peak vs gust half-length".to_string();
    if !title.is_empty() {
        heading.push_str(&format!(" — {title}"));
    }
    if n_all > panels.len() {
        heading.push_str(&format!(" (first {} of {n_all} panels)", panels.len()));
    } else if masses.len() * amps.len() > 12 && amps.len() > 1 {
        heading.push_str(&format!(" (amplitude {})", amp_title(amps[0])));
    }
    let _ = writeln!(
        s,
        r#"<text x="{}" y="22" text-anchor="middle" font-size="15">{}</text>"#,
        width / 2.0,
        esc(&heading)
    );
    // Legend.
    let mut lx = 20.0;
    let ly = 38.0;
    for (i, m) in modes.iter().enumerate() {
        let col = PALETTE[i % PALETTE.len()];
        let _ = writeln!(
            s,
            r#"<line x1="{lx}" y1="{ly}" x2="{}" y2="{ly}" stroke="{col}" stroke-width="2"/>"#,
            lx + 24.0
        );
        let _ = writeln!(
            s,
            r#"<text x="{}" y="{}">{}</text>"#,
            lx + 30.0,
            ly + 4.0,
            esc(m)
        );
        lx += 45.0 + 7.0 * m.chars().count() as f64;
    }
    for (p, (mass, amp)) in panels.iter().enumerate() {
        let x0 = 10.0 + (p % cols) as f64 * pw;
        let y0 = top + (p / cols) as f64 * ph;
        let (px, py, w, h) = (x0 + ml, y0 + mt, pw - ml - mr, ph - mt - mb);
        let sel: Vec<&ScenarioRow> = rows
            .iter()
            .filter(|r| r.mass_trajectory == *mass && r.amplitude_spec == *amp && usable(r))
            .collect();
        let series: Vec<(usize, Vec<(f64, f64)>)> = modes
            .iter()
            .enumerate()
            .map(|(i, m)| {
                let mut pts: Vec<(f64, f64)> = sel
                    .iter()
                    .filter(|r| &r.controller == m)
                    .map(|r| (r.hgust_m, r.wrbm_peak_nm))
                    .collect();
                pts.sort_by(|a, b| a.0.total_cmp(&b.0));
                (i, pts)
            })
            .collect();
        let hs: Vec<f64> = sel.iter().map(|r| r.hgust_m).collect();
        let (hmin, hmax) = hs
            .iter()
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &h| {
                (a.min(h), b.max(h))
            });
        let ymax = sel.iter().map(|r| r.wrbm_peak_nm).fold(0.0, f64::max);
        let _ = writeln!(s, r#"<g>"#);
        let _ = writeln!(
            s,
            r#"<text x="{}" y="{}" text-anchor="middle" font-size="13">{}</text>"#,
            px + w / 2.0,
            y0 + 18.0,
            esc(&format!("{mass}, {}", amp_title(amp)))
        );
        let _ = writeln!(
            s,
            r##"<rect x="{px}" y="{py}" width="{w}" height="{h}" fill="none" stroke="#444"/>"##
        );
        if !hmin.is_finite() {
            let _ = writeln!(
                s,
                r#"<text x="{}" y="{}" text-anchor="middle">no ok runs</text>"#,
                px + w / 2.0,
                py + h / 2.0
            );
            let _ = writeln!(s, "</g>");
            continue;
        }
        // x spans the swept H (one metre either side of a single H), y runs from 0 to a round tick.
        let (xa, xb) = if hmax > hmin {
            (hmin, hmax)
        } else {
            (hmin - 1.0, hmin + 1.0)
        };
        let (xt, xs) = ticks_inside(xa, xb);
        let (yt, ys) = nice_ticks(0.0, if ymax > 0.0 { ymax } else { 1.0 });
        let (ya, yb) = (0.0, *yt.last().expect("at least two ticks"));
        let xmap = |x: f64| px + (x - xa) / (xb - xa).max(1e-12) * w;
        let ymap = |y: f64| py + h - (y - ya) / (yb - ya).max(1e-12) * h;
        for &t in &xt {
            let x = xmap(t);
            let _ = writeln!(
                s,
                r##"<line x1="{x:.1}" y1="{py}" x2="{x:.1}" y2="{}" stroke="#ddd"/>"##,
                py + h
            );
            let _ = writeln!(
                s,
                r#"<text x="{x:.1}" y="{}" text-anchor="middle">{}</text>"#,
                py + h + 15.0,
                tick_label(t, xs)
            );
        }
        for &t in &yt {
            let y = ymap(t);
            let _ = writeln!(
                s,
                r##"<line x1="{px}" y1="{y:.1}" x2="{}" y2="{y:.1}" stroke="#ddd"/>"##,
                px + w
            );
            let _ = writeln!(
                s,
                r#"<text x="{}" y="{:.1}" text-anchor="end">{}</text>"#,
                px - 5.0,
                y + 4.0,
                tick_label(t, ys)
            );
        }
        let _ = writeln!(
            s,
            r#"<text x="{}" y="{}" text-anchor="middle">H [m]</text>"#,
            px + w / 2.0,
            py + h + 33.0
        );
        let _ = writeln!(
            s,
            r#"<text x="{}" y="{}" text-anchor="middle" transform="rotate(-90 {} {})">WRBM peak [N m]</text>"#,
            x0 + 18.0,
            py + h / 2.0,
            x0 + 18.0,
            py + h / 2.0
        );
        for (i, pts) in &series {
            if pts.is_empty() {
                continue;
            }
            let col = PALETTE[i % PALETTE.len()];
            let p: Vec<String> = pts
                .iter()
                .map(|(x, y)| format!("{:.1},{:.1}", xmap(*x), ymap(*y)))
                .collect();
            let _ = writeln!(
                s,
                r#"<polyline points="{}" fill="none" stroke="{col}" stroke-width="1.8"><title>{}</title></polyline>"#,
                p.join(" "),
                esc(&modes[*i])
            );
            if pts.len() <= 40 {
                for (x, y) in pts {
                    let _ = writeln!(
                        s,
                        r#"<circle cx="{:.1}" cy="{:.1}" r="2.5" fill="{col}"/>"#,
                        xmap(*x),
                        ymap(*y)
                    );
                }
            }
        }
        let _ = writeln!(s, "</g>");
    }
    s.push_str("</svg>\n");
    s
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

    #[test]
    fn ticks_are_round() {
        let (t, s) = nice_ticks(4.0, 20.0);
        assert_eq!(s, 5.0);
        assert_eq!(t, vec![0.0, 5.0, 10.0, 15.0, 20.0]);
        let (t, s) = ticks_inside(4.0, 20.0);
        assert_eq!((t, s), (vec![5.0, 10.0, 15.0, 20.0], 5.0));
        // Span 0.3: raw step 0.06, next 1-2-5 value 0.1; ticks 0.2, 0.3, 0.4 inside [0.15, 0.45].
        let (t, s) = ticks_inside(0.15, 0.45);
        let labels: Vec<String> = t.iter().map(|v| tick_label(*v, s)).collect();
        assert_eq!(labels, ["0.2", "0.3", "0.4"]);
        let (t, s) = nice_ticks(0.0, 271.0);
        assert_eq!(s, 100.0);
        assert_eq!(*t.last().unwrap(), 300.0);
        assert_eq!(tick_label(0.30000000000000004, 0.1), "0.3");
    }
}
