//! Reading result files back and joining shard directories (`sweep merge`, DESIGN.md §6).

use super::envelope::canonical;
use super::{ReportError, RunInfo, ScenarioRow, SCENARIO_COLUMNS};
use std::collections::BTreeSet;
use std::path::{Path, PathBuf};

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
        let info = read_run_json(&dir.join("run.json"))?;
        verify_files(dir, &info)?;
        infos.push(info);
        all.extend(
            read_scenarios_csv(&dir.join("scenarios.csv"))?
                .into_iter()
                .map(|r| (r, d)),
        );
    }
    check_same_run(dirs, &infos)?;
    check_same_modes(dirs, &all)?;
    check_shards(dirs, &infos)?;
    for (d, (dir, info)) in dirs.iter().zip(&infos).enumerate() {
        check_rows(
            dir,
            info,
            all.iter().filter(|(_, k)| *k == d).map(|(r, _)| r),
        )?;
    }
    all.sort_by_key(|(r, _)| r.scenario);
    check_no_duplicates(dirs, &all)?;
    let rows = canonical(&all.into_iter().map(|(r, _)| r).collect::<Vec<_>>());
    Ok((rows, merged_info(&infos)))
}

/// The files of a shard are those its run.json recorded (rows and SHA-256, [`RunInfo::files`]): a
/// cut, edited or replaced table is refused. A run.json written before the records existed has
/// none, and its files are taken as they are.
fn verify_files(dir: &Path, info: &RunInfo) -> Result<(), ReportError> {
    for rec in &info.files {
        // Only the two tables are recorded; any other name (a path, a crafted run.json) is refused
        // rather than opened.
        if !["scenarios.csv", "envelope.csv"].contains(&rec.name.as_str()) {
            return Err(ReportError::Merge(format!(
                "{}: records an unknown file '{}'",
                dir.join("run.json").display(),
                crate::format::clip(&rec.name.escape_default().to_string())
            )));
        }
        let path = dir.join(&rec.name);
        let bytes = std::fs::read(&path).map_err(|source| ReportError::Read {
            path: path.clone(),
            source,
        })?;
        let got = super::FileRecord::of(&rec.name, &bytes);
        if got.sha256 != rec.sha256 {
            return Err(ReportError::Merge(format!(
                "{} is not the file its run.json recorded ({} rows and SHA-256 {}..., now {} rows and {}...): cut, edited or from another run",
                path.display(),
                rec.rows,
                rec.sha256.chars().take(12).collect::<String>().escape_default(),
                got.rows,
                &got.sha256[..12]
            )));
        }
    }
    Ok(())
}

/// The rows of a shard agree with its run.json (`n_runs`), and no `ok` row has a peak that is not
/// finite (a diverged run is flagged, not `ok`).
fn check_rows<'a>(
    dir: &Path,
    info: &RunInfo,
    rows: impl Iterator<Item = &'a ScenarioRow>,
) -> Result<(), ReportError> {
    let path = dir.join("scenarios.csv");
    let (mut n, mut not_finite) = (0usize, None);
    for r in rows {
        n += 1;
        let ok = r.status == super::RunStatus::Ok;
        if ok
            && not_finite.is_none()
            && !(r.wrbm_peak_nm.is_finite() && r.wrbm_peak_ol_nm.is_finite())
        {
            not_finite = Some(r);
        }
    }
    if n != info.n_runs {
        return Err(ReportError::Merge(format!(
            "{} has {n} rows but its run.json says n_runs = {}",
            path.display(),
            info.n_runs
        )));
    }
    if let Some(r) = not_finite {
        return Err(ReportError::Merge(format!(
            "{}: scenario {} under '{}' is ok but its peak is not finite",
            path.display(),
            r.scenario,
            r.controller
        )));
    }
    Ok(())
}

/// Every directory comes from the same run as the first: bundle, version, precision, dt, steps.
fn check_same_run(dirs: &[PathBuf], infos: &[RunInfo]) -> Result<(), ReportError> {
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
        if !i.grid_sha256.is_empty()
            && !i0.grid_sha256.is_empty()
            && i.grid_sha256 != i0.grid_sha256
        {
            return Err(diff(
                "grid_sha256 (the scenario grid)",
                i0.grid_sha256.clone(),
                i.grid_sha256.clone(),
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
    Ok(())
}

/// The same controller modes in every directory that has rows (rows tagged with their directory).
fn check_same_modes(dirs: &[PathBuf], all: &[(ScenarioRow, usize)]) -> Result<(), ReportError> {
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
    Ok(())
}

/// The shards a set of directories holds: `N` and the `K` seen, each once; `None` when none of
/// them is a shard. Refused: a mix of shards and whole runs, shards of different `N`, a `K` twice.
fn shard_census(
    dirs: &[PathBuf],
    infos: &[RunInfo],
) -> Result<Option<(usize, BTreeSet<usize>)>, ReportError> {
    let shards: Vec<Option<&String>> = infos.iter().map(|i| i.shard.as_ref()).collect();
    if !shards.iter().any(Option::is_some) {
        return Ok(None);
    }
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
    Ok(Some((n_all.unwrap_or(0), seen)))
}

/// Shard bookkeeping: all directories are shards of one `N`, none twice, none missing.
fn check_shards(dirs: &[PathBuf], infos: &[RunInfo]) -> Result<(), ReportError> {
    if let Some((n, seen)) = shard_census(dirs, infos)? {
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
    Ok(())
}

/// The state of a set of shard directories before a merge (`sweep merge --check`): `N` and the
/// shards `K` (1-based) still missing. Directories without a complete result (no `run.json` or no
/// `scenarios.csv`: a task that failed or is still running) count as missing and are listed in
/// `incomplete`; the complete ones must belong together as for [`merge`].
pub struct ShardCheck {
    /// Number of shards of the run (0 when no complete directory is a shard).
    pub n: usize,
    /// Shards not (completely) present, increasing.
    pub missing: Vec<usize>,
    /// Directories without complete results.
    pub incomplete: Vec<PathBuf>,
}

/// Checks a set of shard directories without merging them; see [`ShardCheck`].
pub fn check_shard_set(dirs: &[PathBuf]) -> Result<ShardCheck, ReportError> {
    let (present, mut incomplete): (Vec<PathBuf>, Vec<PathBuf>) = dirs
        .iter()
        .cloned()
        .partition(|d| d.join("run.json").is_file() && d.join("scenarios.csv").is_file());
    // A directory whose tables are not what its run.json recorded (a task killed while writing,
    // a file cut or edited) is incomplete: its shard is to be run again.
    let mut complete = Vec::new();
    let mut infos = Vec::new();
    for d in present {
        let info = read_run_json(&d.join("run.json"))?;
        let sound = verify_files(&d, &info).is_ok()
            && read_scenarios_csv(&d.join("scenarios.csv"))
                .is_ok_and(|rows| check_rows(&d, &info, rows.iter()).is_ok());
        if sound {
            complete.push(d);
            infos.push(info);
        } else {
            incomplete.push(d);
        }
    }
    if !infos.is_empty() {
        check_same_run(&complete, &infos)?;
    }
    let (n, missing) = match shard_census(&complete, &infos)? {
        Some((n, seen)) => (n, (1..=n).filter(|k| !seen.contains(k)).collect()),
        None => (0, Vec::new()),
    };
    Ok(ShardCheck {
        n,
        missing,
        incomplete,
    })
}

/// No (scenario, controller) row in two directories; `all` is sorted by scenario id.
fn check_no_duplicates(dirs: &[PathBuf], all: &[(ScenarioRow, usize)]) -> Result<(), ReportError> {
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
    Ok(())
}

/// The run information of the merged set: counts and wall times summed, no shard.
fn merged_info(infos: &[RunInfo]) -> RunInfo {
    let i0 = &infos[0];
    let wall: f64 = infos.iter().map(|i| i.wall_time_s).sum();
    let weighted: f64 = infos
        .iter()
        .map(|i| i.scenario_steps_per_s * i.wall_time_s)
        .sum();
    RunInfo {
        version: i0.version.clone(),
        bundle_name: i0.bundle_name.clone(),
        bundle_sha256: i0.bundle_sha256.clone(),
        grid_sha256: i0.grid_sha256.clone(),
        load: i0.load.clone(),
        load_unit: i0.load_unit.clone(),
        backend: join_distinct(infos.iter().map(|i| i.backend.as_str())),
        adapter: join_distinct(infos.iter().map(|i| i.adapter.as_str())),
        driver: join_distinct(infos.iter().map(|i| i.driver.as_str())),
        precision: i0.precision.clone(),
        dt_s: i0.dt_s,
        excitation_u_ail_deg: i0.excitation_u_ail_deg,
        excitation_t_s: i0.excitation_t_s,
        excitation_period_s: i0.excitation_period_s,
        steps: i0.steps,
        n_scenarios: infos.iter().map(|i| i.n_scenarios).sum(),
        n_runs: infos.iter().map(|i| i.n_runs).sum(),
        threads: infos.iter().map(|i| i.threads).max().unwrap_or(0),
        shard: None,
        wall_time_s: wall,
        scenario_steps_per_s: if wall > 0.0 { weighted / wall } else { 0.0 },
        n_flagged: infos.iter().map(|i| i.n_flagged).sum(),
        files: Vec::new(),
    }
}
