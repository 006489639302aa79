//! The main job: `sweep [--hgust ..] [--cases ..] ...` — arguments into a validated plan
//! (`crate::sweep`), a progress bar while it runs, the result files and the summary.

use super::common::{check_result_dir, load_bundle, worker_threads, CliError, RESULT_FILES};
use crate::engine::{BackendChoice, CpuBackend, Precision};
use crate::report;
use crate::scenario::{self, ControllerMode, SweepOverrides};
use crate::sweep::Plan;
use clap::{Args, ValueEnum};
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

/// `--backend`: the command-line spelling of [`BackendChoice`] (the engine knows nothing of clap).
#[derive(Copy, Clone, Debug, PartialEq, Eq, ValueEnum)]
pub enum BackendArg {
    /// GPU if an adapter exists, else the CPU (with one line on stderr).
    Auto,
    /// The CPU backend (rayon).
    Cpu,
    /// The GPU backend (wgpu); an error if no adapter exists.
    Gpu,
}

impl From<BackendArg> for BackendChoice {
    fn from(a: BackendArg) -> Self {
        match a {
            BackendArg::Auto => BackendChoice::Auto,
            BackendArg::Cpu => BackendChoice::Cpu,
            BackendArg::Gpu => BackendChoice::Gpu,
        }
    }
}

/// `--precision`: the command-line spelling of [`Precision`].
#[derive(Copy, Clone, Debug, PartialEq, Eq, ValueEnum)]
pub enum PrecisionArg {
    /// Double precision (the reference).
    F64,
    /// Single precision (the fast path, and what the GPU computes).
    F32,
}

impl From<PrecisionArg> for Precision {
    fn from(a: PrecisionArg) -> Self {
        match a {
            PrecisionArg::F64 => Precision::F64,
            PrecisionArg::F32 => Precision::F32,
        }
    }
}

/// Arguments of the main sweep (DESIGN.md §4.1).
#[derive(Args, Debug, Clone)]
pub struct SweepArgs {
    /// Gust half-lengths H [m]: `4..20` (ten values), `4..20:17`, `4,8,12` or one value.
    #[arg(long, allow_hyphen_values = true)]
    pub hgust: Option<String>,
    /// Gust amplitudes U_gust,max [m/s], same grammar as --hgust; `2%U` (a fraction of the airspeed);
    /// `cs25[:U_ref[:F_g]]` (CS-25.341 design gust U_ds = U_ref F_g (H/107 m)^(1/6), default 17.07 m/s, 1).
    #[arg(long, allow_hyphen_values = true)]
    pub amplitude: Option<String>,
    /// Design cases: `all`, case numbers `1,2,3` or labels `450g,300g,150g`.
    #[arg(long)]
    pub cases: Option<String>,
    /// Extra mass trajectories: `375g` (constant) or `ramp:450g..150g@60s` (linear, over 60 s).
    #[arg(long)]
    pub mass: Option<String>,
    /// Controller modes: `open-loop,matched,mmac,fixed:<case>` (default: all the bundle supports).
    #[arg(long)]
    pub controller: Option<String>,
    /// Scenario file (TOML, see scenarios/); command-line flags override its values.
    #[arg(long)]
    pub scenario: Option<PathBuf>,
    /// Bundle JSON (default: the embedded reference bundle).
    #[arg(long)]
    pub model: Option<PathBuf>,
    /// Backend.
    #[arg(long, value_enum, default_value_t = BackendArg::Auto)]
    pub backend: BackendArg,
    /// Stepping precision (the GPU always steps in f32).
    #[arg(long, value_enum)]
    pub precision: Option<PrecisionArg>,
    /// Simulation step [s] (default 0.002; for a bundle of discrete plants, their sample time,
    /// which is the only step they run at).
    #[arg(long, allow_negative_numbers = true)]
    pub dt: Option<f64>,
    /// The plant output whose peaks and envelopes are reported (default: the bundle's load,
    /// `wrbm` for the reference family). The `wrbm_*` result columns then hold this output, in its
    /// unit; run.json records which.
    #[arg(long)]
    pub load: Option<String>,
    /// Simulated time [s] (default: gust start + gust length + settling).
    #[arg(long, allow_negative_numbers = true)]
    pub duration: Option<f64>,
    /// Gust start time [s] (default 15, after the switching transient).
    #[arg(long, allow_negative_numbers = true)]
    pub t_gust: Option<f64>,
    /// Output directory.
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Run only shard K of N (`K/N`, 1-based).
    #[arg(long)]
    pub shard: Option<String>,
    /// Worker threads for the CPU backend (default: all cores).
    #[arg(long)]
    pub threads: Option<usize>,
    /// Write time histories of these scenario ids (comma list) to histories.csv.
    #[arg(long)]
    pub histories: Option<String>,
    /// Command deflection limit [deg].
    #[arg(long, allow_negative_numbers = true)]
    pub deflection_limit: Option<f64>,
    /// Command rate limit [deg/s].
    #[arg(long, allow_negative_numbers = true)]
    pub rate_limit: Option<f64>,
    /// Sensor noise on the measured outputs, in closed loop: `typical`, `none`, `<factor>x` or a
    /// level file (TOML `[std] name = std`, `bandwidth_hz`), comma-separated factors as an axis.
    #[arg(long, allow_hyphen_values = true)]
    pub noise: Option<String>,
    /// Von Kármán vertical turbulence on the gust input: `sigma=S[;S..][,L=L[;L..]]` [m/s, m]
    /// (L default 762 m, CS-25), or `none`; on top of the 1-cosine gust (use --amplitude 0 for
    /// turbulence alone).
    #[arg(long, allow_hyphen_values = true)]
    pub turbulence: Option<String>,
    /// Realisations (seeds 1..=N) of every scenario with noise or turbulence.
    #[arg(long, allow_hyphen_values = true)]
    pub seeds: Option<String>,
    /// CPU backend: step every plant densely in its physical coordinates. By default constant-mass
    /// plants are stepped in their block-diagonal realisation (the same input-output behaviour with
    /// about a quarter of the flops; BENCHMARKS.md).
    #[arg(long, conflicts_with = "structured")]
    pub dense: bool,
    /// The default (block-diagonal constant-mass plants); kept so that older command lines run.
    #[arg(long, hide = true)]
    pub structured: bool,
    /// No progress bar and no summary table.
    #[arg(long)]
    pub quiet: bool,
}

fn opt<T>(r: Option<Result<T, scenario::ScenarioError>>) -> Result<Option<T>, CliError> {
    r.transpose().map_err(CliError::bad)
}

/// Loads the bundle, resolves the scenario file and the flags into a validated specification and
/// makes the plan; every error is bad input.
fn plan(a: &SweepArgs) -> Result<Plan, CliError> {
    let (mut bundle, bundle_sha) = load_bundle(&a.model)?;
    if let Some(load) = &a.load {
        let outputs = bundle.cases[0].plant.outputs();
        if !outputs.iter().any(|o| o == load) {
            return Err(CliError::bad(format!(
                "--load {load}: the bundle's plants have no output '{load}' (outputs: {})",
                outputs.join(", ")
            )));
        }
        bundle.load_output.clone_from(load);
    }
    let labels = bundle.case_labels();
    let has_k: Vec<bool> = bundle
        .cases
        .iter()
        .map(|c| c.controller.is_some())
        .collect();
    let has_q: Vec<bool> = bundle.cases.iter().map(|c| c.mdf.is_some()).collect();
    let file = match &a.scenario {
        Some(f) => scenario::load_scenario_file(f)
            .map_err(CliError::bad)?
            .resolve(&labels)
            .map_err(CliError::bad)?,
        None => SweepOverrides::default(),
    };
    let positive = |name: &str, v: Option<f64>| -> Result<Option<f64>, CliError> {
        match v {
            Some(x) if !(x.is_finite() && x > 0.0) => {
                Err(CliError::bad(format!("{name} must be positive, got {x}")))
            }
            other => Ok(other),
        }
    };
    let cli = SweepOverrides {
        hgust_m: opt(a
            .hgust
            .as_deref()
            .map(|s| scenario::parse_range(s, "--hgust")))?,
        amplitudes: opt(a.amplitude.as_deref().map(scenario::parse_amplitudes))?,
        cases: opt(a
            .cases
            .as_deref()
            .map(|s| scenario::parse_cases(s, &labels)))?,
        extra_masses: opt(a.mass.as_deref().map(scenario::parse_mass))?,
        controllers: opt(a
            .controller
            .as_deref()
            .map(|s| scenario::parse_controllers(s, &labels)))?,
        excitation: None,
        t_gust_s: a.t_gust,
        duration_s: positive("--duration", a.duration)?,
        dt_s: positive("--dt", a.dt)?,
        deflection_limit_rad: positive("--deflection-limit", a.deflection_limit)?
            .map(f64::to_radians),
        rate_limit_rad_s: positive("--rate-limit", a.rate_limit)?.map(f64::to_radians),
        noise_factors: None,
        noise_levels: None,
        turbulence: opt(a
            .turbulence
            .as_deref()
            .map(|s| scenario::parse_turbulence(s, "--turbulence")))?,
        seeds: opt(a
            .seeds
            .as_deref()
            .map(|s| scenario::parse_seeds(s, "--seeds")))?,
    };
    let mut cli = cli;
    if let Some(n) = &a.noise {
        let (f, levels) = scenario::parse_noise(n, "--noise").map_err(CliError::bad)?;
        cli.noise_factors = Some(f);
        cli.noise_levels = levels;
    }
    worker_threads(a.threads, true)?;
    let mut defaults = scenario::default_controllers(&has_k, &has_q);
    if bundle.robust_controller.is_some() && defaults.len() > 1 {
        defaults.push(ControllerMode::Robust);
    }
    let mut over = cli.over(file);
    // A bundle tuned by `sweep tune --write-bundle` carries its detection step; a scenario file's
    // [excitation] still wins.
    if over.excitation.is_none() {
        if let Some(e) = crate::tune::bundle_excitation(&bundle).map_err(CliError::bad)? {
            if !a.quiet {
                eprintln!(
                    "note: detection excitation {} (u_ail, deg@s[/square-wave period]), as the bundle was tuned (a scenario file's [excitation] overrides it)",
                    e.label()
                );
            }
            over.excitation = Some(e);
        }
    }
    // Discrete plants run at their own sample time: it is the default step, and another is refused.
    if let Some(pdt) = bundle.plant_dt() {
        match over.dt_s {
            None => over.dt_s = Some(pdt),
            Some(dt) if (dt - pdt).abs() > 1e-9 * pdt => {
                return Err(CliError::bad(format!(
                    "--dt / dt_s = {dt} s: the bundle's plants are discrete at dt = {pdt} s and run only at that step (omit --dt)"
                )))
            }
            Some(_) => over.dt_s = Some(pdt),
        }
    }
    let shard = a
        .shard
        .as_deref()
        .map(scenario::parse_shard)
        .transpose()
        .map_err(CliError::bad)?;
    let spec = over.build(labels.len(), defaults);
    // The size first: the checks of the axes' entries take time on a grid far too large to run.
    scenario::check_grid_size(&spec, shard.as_ref().map_or(1, |s| s.n)).map_err(CliError::bad)?;
    spec.validate().map_err(CliError::bad)?;
    spec.check_timing(bundle.airspeed_mps)
        .map_err(CliError::bad)?;
    spec.check_against_bundle(&bundle).map_err(CliError::bad)?;
    if spec.env.seeds > 1 && spec.env.is_quiet() && !a.quiet {
        eprintln!(
            "note: --seeds {} without --noise or --turbulence: every scenario is deterministic and runs once",
            spec.env.seeds
        );
    }
    let histories = match &a.histories {
        None => Vec::new(),
        Some(s) => s
            .split(',')
            .map(str::trim)
            .filter(|p| !p.is_empty())
            .map(|part| {
                part.parse::<usize>().map_err(|_| {
                    CliError::bad(format!("--histories: '{part}' is not a scenario id"))
                })
            })
            .collect::<Result<Vec<_>, _>>()?,
    };
    Plan::new(bundle, bundle_sha, spec, shard, histories)
}

/// Prints a progress bar on stderr while `done` counts up to `total`, until `stop` is set.
fn progress_thread(
    total: usize,
    done: Arc<AtomicUsize>,
    stop: Arc<AtomicBool>,
) -> std::thread::JoinHandle<()> {
    std::thread::spawn(move || {
        let start = Instant::now();
        let mut shown = false;
        while !stop.load(Ordering::Relaxed) {
            std::thread::sleep(Duration::from_millis(100));
            if start.elapsed() < Duration::from_secs(1) {
                continue;
            }
            let d = done.load(Ordering::Relaxed).min(total);
            let frac = d as f64 / total.max(1) as f64;
            let width = 40;
            #[allow(clippy::cast_possible_truncation, clippy::cast_sign_loss)]
            let filled = (frac * width as f64) as usize;
            let el = start.elapsed().as_secs_f64();
            let eta = if d > 0 {
                format!("~{:.0} s left", el * (total - d) as f64 / d as f64)
            } else {
                "time left unknown".to_string()
            };
            eprint!(
                "\r[{}{}] {d}/{total} runs  {el:.1} s elapsed, {eta} ",
                "#".repeat(filled),
                "-".repeat(width - filled)
            );
            shown = true;
        }
        if shown {
            eprintln!();
        }
    })
}

/// Runs the main job.
pub fn run(a: &SweepArgs) -> Result<(), CliError> {
    let p = plan(a)?;
    let out = a.out.clone().unwrap_or_else(|| PathBuf::from("results"));
    check_result_dir(&out, RESULT_FILES)?;
    let batches = p.batches()?;
    let threads = worker_threads(a.threads, a.quiet)?;
    let precision = a.precision.map_or(Precision::F64, Precision::from);
    let backend =
        crate::engine::select_backend(a.backend.into(), a.quiet).map_err(CliError::bad)?;
    let done = Arc::new(AtomicUsize::new(0));
    let stop = Arc::new(AtomicBool::new(false));
    let bar = (!a.quiet).then(|| progress_thread(p.runs.len(), done.clone(), stop.clone()));
    let t0 = Instant::now();
    let cpu = CpuBackend {
        threads,
        structured: !a.dense,
        ..CpuBackend::default()
    };
    let result = p.execute(&batches, &backend, &cpu, precision, &done);
    stop.store(true, Ordering::Relaxed);
    if let Some(b) = bar {
        let _ = b.join();
    }
    let outputs = result.map_err(CliError::runtime)?;
    let wall = t0.elapsed().as_secs_f64();
    let rows = p.rows(&batches, &outputs.runs);
    let info = p.run_info(&batches, &outputs.used, &rows, threads, wall);
    let hist = p.histories(outputs.histories);
    let written = report::write_results(&out, &rows, &info, &hist).map_err(CliError::runtime)?;
    if !a.quiet {
        eprintln!("{}", report::summary_of_run(&rows, &info));
        eprintln!(
            "{} runs x {} steps on {} ({}) in {:.2} s ({:.3e} scenario-steps/s); wrote {}",
            p.runs.len(),
            info.steps,
            outputs.used.backend,
            outputs.used.precision.label(),
            wall,
            info.scenario_steps_per_s,
            written
                .iter()
                .map(|w| w.display().to_string())
                .collect::<Vec<_>>()
                .join(", ")
        );
    }
    Ok(())
}
