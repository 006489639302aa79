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
//!
//! Files: `envelope` (canonical order, envelopes), `csv` (CSV text), `write` (the result set),
//! `merge` (reading back, joining shards), `summary` (the terminal table), `plot` (SVG, the one
//! palette and tick set of every plot gustsweep draws).

use serde::{Deserialize, Serialize};
use std::path::PathBuf;

/// Outcome of a run (the `status` column); any status but `ok` excludes the row from the envelopes.
pub use crate::engine::RunStatus;

/// Label of the open-loop reference mode.
pub const OPEN_LOOP: &str = "open-loop";

/// Columns of `scenarios.csv`, in order.
pub const SCENARIO_COLUMNS: [&str; 21] = [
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
    "seed",
    "noise_factor",
    "turb_sigma_mps",
    "turb_scale_m",
    "wrbm_rms_nm",
    "wrbm_rms_ol_nm",
    "wrbm_rms_psd_nm",
];

/// Columns of `envelope.csv`, in order.
pub const ENVELOPE_COLUMNS: [&str; 21] = [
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
    "noise_factor",
    "turb_sigma_mps",
    "turb_scale_m",
    "n_seeds",
    "wrbm_env_ol_mean_nm",
    "wrbm_env_cl_mean_nm",
    "wrbm_rms_ol_mean_nm",
    "wrbm_rms_cl_mean_nm",
    "wrbm_env_cl_sd_nm",
    "wrbm_rms_psd_nm",
];

/// Columns `envelope.csv` has after [`ENVELOPE_COLUMNS`] when some group has more than one
/// realisation (`n_seeds > 1`): percentiles of the peak distribution over the realisations (each
/// realisation's envelope over H), open and closed loop ([`percentile`], type 7).
pub const EXCEEDANCE_COLUMNS: [&str; 4] = [
    "wrbm_env_ol_p50_nm",
    "wrbm_env_ol_p95_nm",
    "wrbm_env_cl_p50_nm",
    "wrbm_env_cl_p95_nm",
];

/// Errors of the `report` module; messages name the file or directory.
#[derive(Debug, thiserror::Error)]
pub enum ReportError {
    /// The output directory cannot be created, or a result file cannot be written (`crate::io`).
    #[error(transparent)]
    Write(#[from] crate::io::WriteError),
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
    pub status: RunStatus,
    /// Seed of the noise and turbulence realisation (0 without either).
    #[serde(default)]
    pub seed: u32,
    /// Factor on the sensor-noise levels (0: none).
    #[serde(default)]
    pub noise_factor: f64,
    /// Von Kármán turbulence intensity sigma [m/s] (0: none).
    #[serde(default)]
    pub turb_sigma_mps: f64,
    /// Turbulence scale length L [m].
    #[serde(default)]
    pub turb_scale_m: f64,
    /// RMS of the load about its mean from the gust start to the end (`RunOutput::wrbm_rms_nm`).
    #[serde(default)]
    pub wrbm_rms_nm: f64,
    /// The same for the open-loop run of the scenario.
    #[serde(default)]
    pub wrbm_rms_ol_nm: f64,
    /// RMS of the load for the turbulence alone from the frequency response of the open loop or
    /// of the continuous closed loop with this mode's controller, and the shaping filter's
    /// spectrum (`turbulence::rms_response`); NaN where it does not apply (mmac, ramps, off-grid
    /// masses, no turbulence, discrete plants or controllers).
    #[serde(default)]
    pub wrbm_rms_psd_nm: f64,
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
    /// Number of rows in the envelope (H values x realisations, status ok).
    pub n_hgust: usize,
    /// Number of rows left out because their status was not ok (or a peak was not finite).
    pub n_flagged: usize,
    /// Factor on the sensor-noise levels of the group.
    #[serde(default)]
    pub noise_factor: f64,
    /// Turbulence intensity sigma [m/s] of the group.
    #[serde(default)]
    pub turb_sigma_mps: f64,
    /// Turbulence scale length L [m] of the group.
    #[serde(default)]
    pub turb_scale_m: f64,
    /// Realisations in the group (distinct seeds).
    #[serde(default)]
    pub n_seeds: usize,
    /// Mean over the realisations of the open-loop envelope of each (the max columns are the
    /// envelope over all of them).
    #[serde(default)]
    pub wrbm_env_ol_mean_nm: f64,
    /// Mean over the realisations of the closed-loop envelope of each.
    #[serde(default)]
    pub wrbm_env_cl_mean_nm: f64,
    /// Mean rms of the load, open loop.
    #[serde(default)]
    pub wrbm_rms_ol_mean_nm: f64,
    /// Mean rms of the load under this mode.
    #[serde(default)]
    pub wrbm_rms_cl_mean_nm: f64,
    /// Standard deviation over the realisations of each realisation's closed-loop envelope (the
    /// spread of the peak distribution; 0 for one realisation).
    #[serde(default)]
    pub wrbm_env_cl_sd_nm: f64,
    /// The frequency-domain rms of the group (`ScenarioRow::wrbm_rms_psd_nm`), NaN where none.
    #[serde(default)]
    pub wrbm_rms_psd_nm: f64,
    /// Median over the realisations of each realisation's open-loop envelope ([`percentile`] 0.5)
    /// [N m]. Columns of [`EXCEEDANCE_COLUMNS`]: `None` in every row (no column) when no group has
    /// more than one realisation; otherwise NaN in the groups with one.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub wrbm_env_ol_p50_nm: Option<f64>,
    /// 95th percentile of the same distribution (exceeded by 5 % of the realisations) [N m].
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub wrbm_env_ol_p95_nm: Option<f64>,
    /// Median over the realisations of each realisation's closed-loop envelope [N m].
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub wrbm_env_cl_p50_nm: Option<f64>,
    /// 95th percentile of the closed-loop envelopes over the realisations [N m].
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub wrbm_env_cl_p95_nm: Option<f64>,
}

/// The `p`-quantile (0 <= p <= 1) of a sample by linear interpolation between order statistics,
/// Hyndman & Fan's type 7 (R's default, numpy's `linear`): with the sorted values `x_1 <= ... <=
/// x_n` and `h = (n - 1) p + 1`, `Q = x_floor(h) + (h - floor(h)) (x_floor(h)+1 - x_floor(h))`
/// (R. J. Hyndman, Y. Fan, "Sample quantiles in statistical packages", The American Statistician
/// 50(4), 1996). NaN for an empty sample or a NaN value or p outside [0, 1].
pub fn percentile(values: &[f64], p: f64) -> f64 {
    if values.is_empty() || values.iter().any(|v| v.is_nan()) || !(0.0..=1.0).contains(&p) {
        return f64::NAN;
    }
    let mut x = values.to_vec();
    x.sort_by(f64::total_cmp);
    let h = (x.len() - 1) as f64 * p;
    let lo = h.floor() as usize;
    let hi = (lo + 1).min(x.len() - 1);
    x[lo] + (h - lo as f64) * (x[hi] - x[lo])
}

/// The load the `wrbm_*` columns hold, as plots and tables label it.
#[derive(Clone, Debug, PartialEq)]
pub struct LoadLabel {
    name: String,
    unit: String,
}

impl LoadLabel {
    /// The wing-root bending moment [N m].
    pub fn wrbm() -> Self {
        LoadLabel {
            name: "WRBM".into(),
            unit: "N m".into(),
        }
    }
    /// The load of a run (WRBM when run.json names none, as older files).
    pub fn of(info: &RunInfo) -> Self {
        if info.load.is_empty() || info.load == crate::signals::WRBM {
            Self::wrbm()
        } else {
            LoadLabel {
                name: info.load.clone(),
                unit: info.load_unit.clone(),
            }
        }
    }
    /// The name (`WRBM`, or the output's name).
    pub fn name(&self) -> &str {
        &self.name
    }
    /// The bracket of a table column: `[N m]` for the WRBM, `[name, unit]` (or `[name]`) otherwise.
    pub fn column_unit(&self) -> String {
        match (self.name.as_str(), self.unit.as_str()) {
            ("WRBM", u) => format!("[{u}]"),
            (n, "") => format!("[{n}]"),
            (n, u) => format!("[{n}, {u}]"),
        }
    }
    /// `[unit]`, or an empty string when the unit is unknown.
    pub fn unit_brackets(&self) -> String {
        if self.unit.is_empty() {
            String::new()
        } else {
            format!("[{}]", self.unit)
        }
    }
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
    /// SHA-256 (hex) of the whole scenario grid before sharding (scenarios, controller modes,
    /// timing, excitation, limits): shards of one run share it, so `sweep merge` refuses shards
    /// of different grids. Empty in run.json files written before it existed.
    pub grid_sha256: String,
    /// The plant output whose peaks the `wrbm_*` columns hold (`wrbm` [N m] unless `--load` or
    /// the bundle named another, in that output's unit). Empty in older run.json files (= wrbm).
    pub load: String,
    /// Unit of the load (`N m` for wrbm; from the bundle's provenance for imported outputs; may
    /// be empty).
    pub load_unit: String,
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
    /// The detection excitation that ran: the u_ail step height [deg] (0: none) and its time
    /// [s] (from the scenario file's `[excitation]`, a tuned bundle's `detection_excitation` or the
    /// paper's 1 deg at 1 s). 0 in run.json files written before it was recorded.
    pub excitation_u_ail_deg: f64,
    /// See [`RunInfo::excitation_u_ail_deg`].
    pub excitation_t_s: f64,
    /// 0: the excitation was a step; T > 0: the square wave +-`excitation_u_ail_deg` of period T [s].
    pub excitation_period_s: f64,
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
    /// What `scenarios.csv` and `envelope.csv` held when they were written (data rows and
    /// SHA-256), so that `sweep merge` refuses a shard whose files were cut, edited or mixed with
    /// another run's. Absent in run.json files written before it existed (they merge unchecked).
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub files: Vec<FileRecord>,
}

/// One result file as written: name, data rows (lines after the header) and SHA-256 (hex).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct FileRecord {
    /// File name in the result directory.
    pub name: String,
    /// Lines after the header.
    pub rows: usize,
    /// SHA-256 of the file's bytes (hex).
    pub sha256: String,
}

impl FileRecord {
    /// The record of `bytes` written as `name`.
    pub fn of(name: &str, bytes: &[u8]) -> FileRecord {
        use sha2::{Digest, Sha256};
        let digest = Sha256::digest(bytes);
        FileRecord {
            name: name.to_string(),
            rows: bytes
                .split(|b| *b == b'\n')
                .filter(|l| !l.is_empty())
                .count()
                .saturating_sub(1),
            sha256: digest.iter().map(|b| format!("{b:02x}")).collect(),
        }
    }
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

mod csv;
mod envelope;
pub mod gla;
mod merge;
pub mod plot;
mod summary;
mod write;

pub(crate) use csv::csv_field;
pub use envelope::envelopes;
pub use merge::{check_shard_set, merge, read_run_json, read_scenarios_csv, ShardCheck};
pub use plot::{envelope_svg, SVG_MAX_PANELS};
pub use summary::{summary_of_run, summary_table, SUMMARY_MAX_ROWS};
pub use write::write_results;
