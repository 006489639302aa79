//! The result set of a run, written as one atomic step.

use super::csv::{csv_bytes, histories_csv};
use super::envelope::{canonical, check_unique, envelope_header, envelopes};
use super::plot::envelope_svg;
use super::{FileRecord, History, ReportError, RunInfo, ScenarioRow, SCENARIO_COLUMNS};
use std::path::{Path, PathBuf};

/// Writes the result files into `dir` (created if missing) and returns their paths:
/// `scenarios.csv` (rows in canonical order), `envelope.csv` ([`envelopes`] of the rows), `run.json`,
/// `envelope.svg` and, when `histories` is not empty, `histories.csv`; run.json records the rows and
/// SHA-256 of the two CSV tables ([`RunInfo::files`]). Everything is checked and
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
    let scenarios = csv_bytes(&rows, &SCENARIO_COLUMNS, "scenarios.csv")?;
    let envelope = csv_bytes(&env, &envelope_header(&env), "envelope.csv")?;
    // run.json records what the two tables hold, so that a merge can check them.
    let info = &RunInfo {
        files: vec![
            FileRecord::of("scenarios.csv", &scenarios),
            FileRecord::of("envelope.csv", &envelope),
        ],
        ..info.clone()
    };
    let mut files: Vec<(&str, Vec<u8>)> = vec![
        ("scenarios.csv", scenarios),
        ("envelope.csv", envelope),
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
            envelope_svg(&rows, &info.bundle_name, &super::LoadLabel::of(info)).into_bytes(),
        ),
    ];
    if !histories.is_empty() {
        files.push(("histories.csv", histories_csv(histories)?));
    }
    let files: Vec<(&str, &[u8])> = files.iter().map(|(n, b)| (*n, b.as_slice())).collect();
    Ok(crate::io::write_set_atomic(dir, &files)?)
}
