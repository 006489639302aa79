//! `sweep tune`: automated tuning of the model detection (evaluator, switching, residual
//! normalisation) on the engine with sensor noise, in closed loop (`crate::tune`).

use super::common::{check_file_writable, check_result_dir, load_bundle, worker_threads, CliError};
use crate::scenario;
use crate::tune::{tune, TuneOptions};
use clap::Args;
use std::path::PathBuf;

/// Arguments of `sweep tune`.
#[derive(Args, Debug)]
pub struct TuneArgs {
    /// Bundle JSON (default: the embedded reference bundle).
    #[arg(long)]
    model: Option<PathBuf>,
    /// Output directory for tuning.csv and tuning_summary.txt.
    #[arg(long, default_value = "results/tune")]
    out: PathBuf,
    /// Write the bundle with the chosen setting here.
    #[arg(long)]
    write_bundle: Option<PathBuf>,
    /// Noise factors (and optionally a level file), as `sweep --noise` (default 0.01x,0.1x,typical).
    #[arg(long, allow_hyphen_values = true)]
    noise: Option<String>,
    /// Realisations per (case, noise factor).
    #[arg(long, default_value_t = 4)]
    seeds: u32,
    /// A 5-candidate grid (lambda 0.05 or 0.2 1/s, with and without normalisation, the 1 deg step)
    /// for a first look.
    #[arg(long)]
    quick: bool,
    /// Detection step heights to try [deg], comma-separated (default 1,3, or the step a tuned bundle
    /// records first; the first goes with the bundle's own setting).
    #[arg(long)]
    step_deg: Option<String>,
    /// Excitation forms to try with every step height, comma-separated periods [s]: 0 for the
    /// step, T > 0 for the persistent square wave +-height of period T (default 0, or the form a
    /// tuned bundle records first), e.g. `0,2,4`.
    #[arg(long)]
    square_period: Option<String>,
    /// Evaluator forgetting factors lambda to try [1/s], comma-separated (default 0.05,0.2,1).
    #[arg(long)]
    lambda: Option<String>,
    /// Mass conditions scored beside the design cases, in the grammar of `sweep --mass`: constant
    /// masses and ramps, e.g. `400g,200g,ramp:450g..150g@8s+5s` (default: the masses a third and
    /// two thirds of the way between neighbouring design cases, and heaviest to lightest and back
    /// over 5..13 s); `none` for the design cases alone. The true case of a step is the design case
    /// nearest the tip mass then.
    #[arg(long)]
    mass: Option<String>,
    /// Worker threads (default: all cores).
    #[arg(long)]
    threads: Option<usize>,
}

/// Runs `sweep tune`.
pub fn run(a: &TuneArgs) -> Result<(), CliError> {
    let (bundle, _) = load_bundle(&a.model)?;
    crate::tune::check_tunable(&bundle).map_err(CliError::bad)?;
    let threads = worker_threads(a.threads, true)?;
    let mut opts = TuneOptions::defaults(threads);
    if a.seeds == 0 {
        return Err(CliError::bad("--seeds must be at least 1"));
    }
    opts.seeds = a.seeds;
    if let Some(n) = &a.noise {
        let (f, levels) = scenario::parse_noise(n, "--noise").map_err(CliError::bad)?;
        if f.contains(&0.0) {
            return Err(CliError::bad("--noise: tuning needs noise factors > 0"));
        }
        opts.noise_factors = f;
        if let Some(l) = levels {
            opts.noise = l;
        }
    }
    // A comma-separated list of finite numbers, each > 0 (or >= 0 with `zero_ok`); `want` says
    // what an item must be in the error.
    let numbers = |s: &str, what: &str, zero_ok: bool, want: &str| -> Result<Vec<f64>, CliError> {
        s.split(',')
            .map(|x| match x.trim().parse::<f64>() {
                Ok(v) if v.is_finite() && (v > 0.0 || (zero_ok && v == 0.0)) => Ok(v),
                _ => Err(CliError::bad(format!(
                    "{what} '{s}': '{}' is not {want}",
                    x.trim()
                ))),
            })
            .collect()
    };
    let list = |s: &str, what: &str| numbers(s, what, false, "a positive number");
    if let Some(s) = &a.step_deg {
        opts.exc_u_ail_rad = list(s, "--step-deg")?
            .into_iter()
            .map(f64::to_radians)
            .collect();
    } else if let Some(e) = crate::tune::bundle_excitation(&bundle).map_err(CliError::bad)? {
        // A tuned bundle's own setting is scored with its own step (first), then the defaults.
        let mut steps = vec![e.u_ail_step_rad];
        steps.extend(
            opts.exc_u_ail_rad
                .iter()
                .filter(|&&x| (x - e.u_ail_step_rad).abs() > 1e-12),
        );
        opts.exc_u_ail_rad = steps;
        opts.exc_t_s = e.t_step_s;
        opts.exc_periods_s = vec![e.square_period_s];
    }
    if let Some(p) = &a.square_period {
        opts.exc_periods_s = numbers(p, "--square-period", true, "a period >= 0 s")?;
    }
    if let Some(s) = &a.lambda {
        opts.lambdas = list(s, "--lambda")?;
    }
    if let Some(m) = &a.mass {
        let (kg, ramps) = mass_conditions(m)?;
        opts.intermediate_kg = Some(kg);
        opts.ramps = Some(ramps);
    }
    if a.quick {
        opts.alphas = vec![2.0];
        opts.betas = vec![3.0];
        opts.lambdas = vec![0.05, 0.2];
        opts.omega0s = vec![1.0];
        opts.exc_u_ail_rad.truncate(1);
    }
    check_result_dir(&a.out, &["tuning.csv", "tuning_summary.txt"])?;
    if let Some(p) = &a.write_bundle {
        check_file_writable(p)?;
    }
    let n = opts.candidates(&bundle).len();
    eprintln!(
        "tuning the detection: {n} candidates x {} noise factors x {} mass conditions x {} seeds (mmac, closed loop)",
        opts.noise_factors.len(),
        opts.conditions(&bundle).len(),
        opts.seeds
    );
    let progress = |done: usize, total: usize| eprint!("\r{done}/{total} candidates ");
    let res = tune(&bundle, &opts, &progress).map_err(CliError::bad)?;
    eprintln!();
    let summary = res.summary(&opts, &bundle.case_labels());
    let csv = res.csv();
    crate::io::write_set_atomic(
        &a.out,
        &[
            ("tuning.csv", csv.as_bytes()),
            ("tuning_summary.txt", summary.as_bytes()),
        ],
    )
    .map_err(CliError::runtime)?;
    if let Some(p) = &a.write_bundle {
        let tuned = res.tuned_bundle(&bundle).map_err(CliError::runtime)?;
        tuned.save(p).map_err(CliError::runtime)?;
    }
    print!("{summary}");
    Ok(())
}

/// `--mass`: the constant masses [kg] and the ramps of the list (`none`: neither).
fn mass_conditions(s: &str) -> Result<(Vec<f64>, Vec<crate::engine::MassSpec>), CliError> {
    use crate::scenario::MassTrajectory;
    if s.trim() == "none" {
        return Ok((Vec::new(), Vec::new()));
    }
    let (mut kg, mut ramps) = (Vec::new(), Vec::new());
    for m in scenario::parse_mass(s).map_err(|e| CliError::bad(e.to_string()))? {
        match m {
            MassTrajectory::Constant { tip_mass_kg } => kg.push(tip_mass_kg),
            MassTrajectory::Ramp {
                from_kg,
                to_kg,
                t_start_s,
                duration_s,
            } => ramps.push(crate::engine::MassSpec {
                from_kg,
                to_kg,
                t_start_s,
                duration_s,
            }),
            MassTrajectory::Case(i) => {
                return Err(CliError::bad(format!(
                    "--mass: design case {} is scored anyway; list masses and ramps",
                    i + 1
                )))
            }
        }
    }
    Ok((kg, ramps))
}
