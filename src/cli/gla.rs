//! `sweep hinf` (structured H-infinity synthesis of a user's generalised plant) and `sweep gla` (the
//! GLA controllers of a bundle on the full-order plants: Fig. 12 Bode data, objectives, robustness
//! over the mass grid).

use super::common::CliError;
use crate::bundle::{Bundle, System};
use crate::lti::{Continuous, Mat, StateSpace};
use crate::report::gla::gla_report;
use crate::synth::hinfstruct::{self, Channel, GenPlant};
use clap::Args;
use serde::Deserialize;
use std::path::{Path, PathBuf};

/// Arguments of `sweep hinf`.
#[derive(Args, Debug)]
pub struct HinfArgs {
    /// Generalised plant JSON: `a, b1, b2, c1, c2, d11, d12, d21` (and optionally `d22`, which must
    /// be zero), continuous time, row-major nested arrays.
    #[arg(long)]
    pub plant: PathBuf,
    /// Controller order (states).
    #[arg(long, default_value_t = 0)]
    pub order: usize,
    /// Seeded random starts.
    #[arg(long, default_value_t = 4)]
    pub starts: usize,
    /// Seed of the random starts.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// BFGS iterations per start.
    #[arg(long, default_value_t = 1000)]
    pub max_iterations: usize,
    /// Wall-clock limit [s].
    #[arg(long, default_value_t = 600.0)]
    pub time_limit: f64,
    /// Fix D_K = 0 (strictly proper controller).
    #[arg(long)]
    pub no_feedthrough: bool,
    /// Threads for the starts (default: all cores).
    #[arg(long)]
    pub threads: Option<usize>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct PlantIn {
    a: Vec<Vec<f64>>,
    b1: Vec<Vec<f64>>,
    b2: Vec<Vec<f64>>,
    c1: Vec<Vec<f64>>,
    c2: Vec<Vec<f64>>,
    d11: Vec<Vec<f64>>,
    d12: Vec<Vec<f64>>,
    d21: Vec<Vec<f64>>,
    #[serde(default)]
    d22: Option<Vec<Vec<f64>>>,
}

fn matrix(name: &str, rows: &[Vec<f64>], cols_if_empty: usize) -> Result<Mat, CliError> {
    if rows.is_empty() {
        return Ok(Mat::zeros(0, cols_if_empty));
    }
    let nc = rows[0].len();
    if let Some(i) = rows.iter().position(|r| r.len() != nc) {
        return Err(CliError::BadInput(format!(
            "plant matrix {name}: row {i} has {} entries, row 0 has {nc}",
            rows[i].len()
        )));
    }
    Ok(Mat::from_fn(rows.len(), nc, |i, j| rows[i][j]))
}

/// Reads a generalised plant JSON file; errors name the file and the matrix.
pub fn read_plant(path: &Path) -> Result<GenPlant, CliError> {
    let text = std::fs::read_to_string(path)
        .map_err(|e| CliError::BadInput(format!("cannot read {}: {e}", path.display())))?;
    let p: PlantIn = serde_json::from_str(&text)
        .map_err(|e| CliError::BadInput(format!("{}: {e}", path.display())))?;
    let nx = p.a.len();
    let m = |n: &str, r: &[Vec<f64>], c: usize| matrix(n, r, c);
    let a = m("a", &p.a, nx)?;
    let b1 = m("b1", &p.b1, 0)?;
    let b2 = m("b2", &p.b2, 0)?;
    let c1 = m("c1", &p.c1, nx)?;
    let c2 = m("c2", &p.c2, nx)?;
    let d11 = m("d11", &p.d11, b1.ncols())?;
    let d12 = m("d12", &p.d12, b2.ncols())?;
    let d21 = m("d21", &p.d21, b1.ncols())?;
    let d22 = p
        .d22
        .as_deref()
        .map(|r| m("d22", r, b2.ncols()))
        .transpose()?;
    super::common::check_plant_entries(
        path,
        &[
            ("a", &a),
            ("b1", &b1),
            ("b2", &b2),
            ("c1", &c1),
            ("c2", &c2),
            ("d11", &d11),
            ("d12", &d12),
            ("d21", &d21),
        ],
    )?;
    GenPlant::new(a, b1, b2, c1, c2, d11, d12, d21, d22.as_ref())
        .map_err(|e| CliError::BadInput(format!("{}: {e}", path.display())))
}

fn rows_json(m: &Mat) -> serde_json::Value {
    serde_json::Value::Array(
        (0..m.nrows())
            .map(|i| {
                serde_json::Value::Array(
                    (0..m.ncols())
                        .map(|j| serde_json::json!(m[(i, j)]))
                        .collect(),
                )
            })
            .collect(),
    )
}

/// Runs `sweep hinf`: prints one JSON object.
pub fn run_hinf(a: &HinfArgs) -> Result<(), CliError> {
    let plant = read_plant(&a.plant)?;
    let time_limit = super::common::time_limit("--time-limit", a.time_limit)?;
    super::common::check_controller_order(a.order, plant.a.nrows())?;
    let threads = super::common::worker_threads(a.threads, false)?;
    let opts = hinfstruct::Options {
        order: a.order,
        feedthrough: !a.no_feedthrough,
        stable_controller: false,
        random_starts: a.starts,
        seed: a.seed,
        max_iterations: a.max_iterations,
        time_limit,
        threads,
        ..hinfstruct::Options::default()
    };
    let ch = [Channel {
        name: "w -> z".into(),
        plant,
        scale: 1.0,
    }];
    let s =
        hinfstruct::synthesize(&ch, &[], &opts).map_err(|e| CliError::BadInput(e.to_string()))?;
    let out = serde_json::json!({
        "gamma": s.f,
        "peak_omega_rad_s": s.peak_omega_rad_s[0],
        "order": a.order,
        "controller": {
            "a": rows_json(&s.controller.a),
            "b": rows_json(&s.controller.b),
            "c": rows_json(&s.controller.c),
            "d": rows_json(&s.controller.d),
        },
        "starts": s.starts.len(),
        "start_gammas": s.starts.iter().map(|r| if r.f.is_finite() { serde_json::json!(r.f) } else { serde_json::Value::Null }).collect::<Vec<_>>(),
        "iterations": s.starts.iter().map(|r| r.iterations).sum::<usize>(),
        "time_s": s.elapsed.as_secs_f64(),
    });
    println!("{}", serde_json::to_string_pretty(&out).unwrap_or_default());
    Ok(())
}

/// Arguments of `sweep gla`.
#[derive(Args, Debug)]
pub struct GlaArgs {
    /// Bundle JSON with controllers (default: the embedded reference bundle).
    #[arg(long)]
    pub model: Option<PathBuf>,
    /// Output directory.
    #[arg(long, default_value = "results")]
    pub out: PathBuf,
    /// No summary.
    #[arg(long)]
    pub quiet: bool,
}

fn continuous(s: &System, what: &str) -> Result<StateSpace<Continuous>, CliError> {
    match s {
        System::Continuous(k) => Ok(k.clone()),
        System::Discrete(_) => Err(CliError::BadInput(format!(
            "{what} is discrete; `sweep gla` analyses continuous controllers"
        ))),
    }
}

/// Runs `sweep gla`: writes gla_bode.csv + .svg, gla_objectives.csv, gla_robustness.csv,
/// gla_gusts.csv.
pub fn run_gla(a: &GlaArgs) -> Result<(), CliError> {
    let bundle = match &a.model {
        Some(p) => Bundle::load(p).map_err(|e| CliError::BadInput(e.to_string()))?,
        None => crate::synth::reference_bundle().map_err(|e| CliError::Runtime(e.to_string()))?,
    };
    if !bundle.has_controllers() {
        return Err(CliError::BadInput("the bundle has no GLA controllers: run `sweep synth` or give a bundle with controllers".into()));
    }
    let mut ctrls: Vec<(String, StateSpace<Continuous>)> = Vec::new();
    for c in &bundle.cases {
        let k = c.controller.as_ref().expect("checked");
        ctrls.push((
            c.label.clone(),
            continuous(k, &format!("controller of case {}", c.label))?,
        ));
    }
    if let Some(k) = &bundle.robust_controller {
        ctrls.push(("robust".into(), continuous(k, "robust_controller")?));
    }
    super::common::check_file_writable(&a.out.join("gla_probe"))
        .or_else(|_| super::common::check_dir_creatable(&a.out))?;
    std::fs::create_dir_all(&a.out)
        .map_err(|e| CliError::BadInput(format!("cannot create {}: {e}", a.out.display())))?;
    let report = gla_report(&bundle, &ctrls).map_err(|e| CliError::Runtime(e.to_string()))?;
    // Every file to a temporary name first, all renamed at the end (no partial result set).
    let files = [
        ("gla_bode.csv", report.bode_csv.as_bytes()),
        ("gla_bode.svg", report.bode_svg.as_bytes()),
        ("gla_objectives.csv", report.objectives_csv.as_bytes()),
        ("gla_robustness.csv", report.robustness_csv.as_bytes()),
        ("gla_gusts.csv", report.gusts_csv.as_bytes()),
    ];
    let written: Vec<String> = crate::io::write_set_atomic(&a.out, &files)
        .map_err(|e| CliError::Runtime(e.to_string()))?
        .iter()
        .map(|p| p.display().to_string())
        .collect();
    if !a.quiet {
        eprint!("{}", report.summary);
        eprintln!("wrote {}", written.join(", "));
    }
    Ok(())
}
