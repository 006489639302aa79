//! The main job: `sweep [--hgust ..] [--cases ..] ...` — arguments, plan, runs, result files.

use super::common::{check_writable, load_bundle, worker_threads, CliError};
use crate::bundle::Bundle;
use crate::engine::batch::{mode, status, NO_CASE};
use crate::engine::{build_batch, BackendChoice, CpuBackend, Precision, RunSpec, SimSettings};
use crate::report::{self, RunInfo, ScenarioRow};
use crate::scenario::{self, ControllerMode, SweepOverrides, SweepSpec};
use clap::Args;
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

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
    #[arg(long, value_enum, default_value_t = BackendChoice::Auto)]
    pub backend: BackendChoice,
    /// Stepping precision (the GPU always steps in f32).
    #[arg(long, value_enum)]
    pub precision: Option<Precision>,
    /// Simulation step [s] (default 0.002).
    #[arg(long, allow_negative_numbers = true)]
    pub dt: Option<f64>,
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
    /// CPU backend: step constant-mass plants in the block-diagonal realisation (fewer flops, but
    /// slower than the dense matrix products on the reference plant here: see BENCHMARKS.md).
    #[arg(long)]
    pub structured: bool,
    /// No progress bar and no summary table.
    #[arg(long)]
    pub quiet: bool,
}

/// Everything a sweep needs, validated.
struct Plan {
    bundle: Bundle,
    bundle_sha: String,
    spec: SweepSpec,
    scenarios: Vec<scenario::Scenario>,
    modes: Vec<ControllerMode>,
    runs: Vec<RunSpec>,
    /// (scenario index in `scenarios`, mode) per run.
    run_of: Vec<(usize, ControllerMode)>,
    sim: SimSettings,
    out: PathBuf,
    shard: Option<(usize, usize)>,
    histories: Vec<usize>,
}

fn mode_code(m: &ControllerMode) -> (u32, usize) {
    match m {
        ControllerMode::OpenLoop => (mode::OPEN_LOOP, 0),
        ControllerMode::Matched => (mode::MATCHED, 0),
        ControllerMode::Mmac => (mode::MMAC, 0),
        ControllerMode::Fixed(c) => (mode::FIXED, *c),
        // Run as `matched` on a copy of the bundle whose every case holds the robust controller
        // (see `run_sweep`): the engines need no mode of their own for it.
        ControllerMode::Robust => (mode::MATCHED, 0),
    }
}

fn opt<T>(r: Option<Result<T, scenario::ScenarioError>>) -> Result<Option<T>, CliError> {
    r.transpose().map_err(CliError::bad)
}

fn plan(a: &SweepArgs) -> Result<Plan, CliError> {
    let (bundle, bundle_sha) = load_bundle(&a.model)?;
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
    };
    worker_threads(a.threads, true)?;
    let mut defaults = scenario::default_controllers(&has_k, &has_q);
    if bundle.robust_controller.is_some() && defaults.len() > 1 {
        defaults.push(ControllerMode::Robust);
    }
    let spec = cli.over(file).build(labels.len(), defaults);
    spec.validate().map_err(CliError::bad)?;
    spec.check_timing(bundle.airspeed_mps)
        .map_err(CliError::bad)?;
    spec.check_against_bundle(&bundle).map_err(CliError::bad)?;
    let mut scenarios = scenario::expand(&spec, bundle.airspeed_mps);
    let shard = match &a.shard {
        Some(s) => {
            let sh = scenario::parse_shard(s).map_err(CliError::bad)?;
            scenarios = scenario::shard(&scenarios, sh.k, sh.n).map_err(CliError::bad)?;
            Some((sh.k, sh.n))
        }
        None => None,
    };
    if scenarios.is_empty() {
        return Err(CliError::bad(
            "the scenario grid (or this shard of it) is empty",
        ));
    }
    // Every scenario runs open loop (the reference for the reduction) and under every mode.
    let modes = spec.run_modes();
    let case_kg = bundle.case_masses_kg();
    let mut runs = Vec::new();
    let mut run_of = Vec::new();
    for (si, s) in scenarios.iter().enumerate() {
        for m in &modes {
            let (code, fixed) = mode_code(m);
            runs.push(RunSpec {
                hgust_m: s.hgust_m,
                amplitude_mps: s.amplitude_mps,
                mass: s.mass.mass_spec(&case_kg),
                mode: code,
                fixed_case: fixed,
            });
            run_of.push((si, *m));
        }
    }
    let sim = SimSettings {
        dt_s: spec.dt_s,
        duration_s: spec.duration_for(bundle.airspeed_mps),
        t_gust_s: spec.t_gust_s,
        exc_u_ail_rad: spec.excitation.u_ail_step_rad,
        exc_t_s: spec.excitation.t_step_s,
        defl_limit_rad: spec.limits.deflection_rad,
        rate_limit_rad_s: spec.limits.rate_rad_s,
    };
    let histories = match &a.histories {
        None => Vec::new(),
        Some(s) => {
            let mut v = Vec::new();
            for part in s.split(',').map(str::trim).filter(|p| !p.is_empty()) {
                let id: usize = part.parse().map_err(|_| {
                    CliError::bad(format!("--histories: '{part}' is not a scenario id"))
                })?;
                if !scenarios.iter().any(|sc| sc.id == id) {
                    return Err(CliError::bad(format!(
                        "--histories: scenario {id} is not in this grid (or shard)"
                    )));
                }
                v.push(id);
            }
            v
        }
    };
    let n_x = bundle.mass_grid.first().map_or(0, |g| g.plant.n_states());
    let per_run: usize = n_x
        + bundle
            .cases
            .iter()
            .map(|c| c.mdf.as_ref().map_or(0, |q| q.n_states() + 3))
            .sum::<usize>()
        + bundle
            .cases
            .iter()
            .map(|c| c.controller.as_ref().map_or(0, |k| k.n_states()))
            .sum::<usize>();
    scenario::check_memory(
        &scenario::GridSize {
            n_runs: runs.len(),
            states_per_run: per_run,
            n_steps: spec.n_steps(bundle.airspeed_mps),
            per_run_step_values: 0,
            history_runs: histories.len() * modes.len(),
            history_columns: 5 + 3 * labels.len(),
        },
        scenario::DEFAULT_MEMORY_LIMIT_BYTES,
    )
    .map_err(CliError::bad)?;
    let out = a.out.clone().unwrap_or_else(|| PathBuf::from("results"));
    check_writable(&out)?;
    Ok(Plan {
        bundle,
        bundle_sha,
        spec,
        scenarios,
        modes,
        runs,
        run_of,
        sim,
        out,
        shard,
        histories,
    })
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
    // Robust-controller runs go into a second batch on a copy of the bundle whose every case holds
    // the robust controller; the rest into the main batch. Outputs are put back in run order.
    let is_robust: Vec<bool> = p
        .run_of
        .iter()
        .map(|(_, m)| *m == ControllerMode::Robust)
        .collect();
    let main_idx: Vec<usize> = (0..p.runs.len()).filter(|&i| !is_robust[i]).collect();
    let rob_idx: Vec<usize> = (0..p.runs.len()).filter(|&i| is_robust[i]).collect();
    let pick = |idx: &[usize]| -> Vec<RunSpec> { idx.iter().map(|&i| p.runs[i]).collect() };
    let batch = build_batch(&p.bundle, &pick(&main_idx), &p.sim).map_err(CliError::bad)?;
    let robust_batch = if rob_idx.is_empty() {
        None
    } else {
        let mut rb = p.bundle.clone();
        let k = rb.robust_controller.clone();
        for c in &mut rb.cases {
            c.controller.clone_from(&k);
            c.mdf = None;
        }
        Some(build_batch(&rb, &pick(&rob_idx), &p.sim).map_err(CliError::bad)?)
    };
    let threads = worker_threads(a.threads, a.quiet)?;
    let wants_history = |ri: &usize| p.histories.contains(&p.scenarios[p.run_of[*ri].0].id);
    let history_main: Vec<usize> = (0..main_idx.len())
        .filter(|j| wants_history(&main_idx[*j]))
        .collect();
    let history_rob: Vec<usize> = (0..rob_idx.len())
        .filter(|j| wants_history(&rob_idx[*j]))
        .collect();
    let precision_req = a.precision.unwrap_or(Precision::F64);
    let backend = crate::engine::select_backend(a.backend, a.quiet).map_err(CliError::bad)?;
    let done = Arc::new(AtomicUsize::new(0));
    let stop = Arc::new(AtomicBool::new(false));
    let bar = (!a.quiet).then(|| progress_thread(p.runs.len(), done.clone(), stop.clone()));
    let t0 = Instant::now();
    let cpu = CpuBackend {
        threads,
        structured: a.structured,
        ..CpuBackend::default()
    };
    let result =
        crate::engine::run_backend(&backend, &cpu, &batch, precision_req, &history_main, &done)
            .and_then(|(o, mut h, used)| {
                for hh in &mut h {
                    hh.run = main_idx[hh.run];
                }
                let Some(rb) = &robust_batch else {
                    return Ok((o, h, used));
                };
                let (ro, rh, _) = crate::engine::run_backend(
                    &backend,
                    &cpu,
                    rb,
                    precision_req,
                    &history_rob,
                    &done,
                )?;
                let mut all = vec![None; p.runs.len()];
                for (j, v) in o.into_iter().enumerate() {
                    all[main_idx[j]] = Some(v);
                }
                for (j, v) in ro.into_iter().enumerate() {
                    all[rob_idx[j]] = Some(v);
                }
                for mut hh in rh {
                    hh.run = rob_idx[hh.run];
                    h.push(hh);
                }
                h.sort_by_key(|hh| hh.run);
                Ok((
                    all.into_iter().map(|v| v.expect("every run ran")).collect(),
                    h,
                    used,
                ))
            });
    stop.store(true, Ordering::Relaxed);
    if let Some(b) = bar {
        let _ = b.join();
    }
    let (outputs, histories, used) = result.map_err(CliError::runtime)?;
    let wall = t0.elapsed().as_secs_f64();
    // Rows: one per scenario and mode, with the open-loop peak of the same scenario.
    let labels: Vec<String> = p.bundle.cases.iter().map(|c| c.label.clone()).collect();
    let case_kg: Vec<f64> = p.bundle.cases.iter().map(|c| c.tip_mass_kg).collect();
    let t_gust = batch.runs.first().map_or(p.spec.t_gust_s, |r| r.t_gust_s);
    let nm = p.modes.len();
    let mut rows = Vec::with_capacity(p.runs.len());
    for (ri, (si, m)) in p.run_of.iter().enumerate() {
        let s = &p.scenarios[*si];
        let o = &outputs[ri];
        let ol = &outputs[si * nm];
        let peak = o.wrbm_peak_pos_nm.max(o.wrbm_peak_neg_nm);
        let peak_ol = ol.wrbm_peak_pos_nm.max(ol.wrbm_peak_neg_nm);
        let ok = o.status == status::OK && ol.status == status::OK;
        rows.push(ScenarioRow {
            scenario: s.id,
            hgust_m: s.hgust_m,
            amplitude_mps: s.amplitude_mps,
            amplitude_spec: s.amplitude.label(),
            mass_trajectory: s.mass.label(&labels),
            tip_mass_at_gust_kg: s.mass.tip_mass_at(t_gust, &case_kg),
            controller: m.label(&labels),
            wrbm_peak_nm: peak,
            wrbm_peak_pos_nm: o.wrbm_peak_pos_nm,
            wrbm_peak_neg_nm: -o.wrbm_peak_neg_nm,
            wrbm_peak_ol_nm: peak_ol,
            reduction_pct: if ok && peak_ol > 0.0 {
                100.0 * (1.0 - peak / peak_ol)
            } else {
                f64::NAN
            },
            case_selected_at_gust: if o.case_at_gust == NO_CASE || *m == ControllerMode::Robust {
                String::new()
            } else {
                labels
                    .get(o.case_at_gust as usize)
                    .cloned()
                    .unwrap_or_default()
            },
            status: status::label(o.status).to_string(),
        });
    }
    let hist: Vec<report::History> = histories
        .into_iter()
        .map(|h| {
            let (si, m) = &p.run_of[h.run];
            let mut columns = vec![
                ("tip_mass_kg".to_string(), h.tip_mass_kg),
                ("w_gust_mps".to_string(), h.w_gust_mps),
                ("wrbm_nm".to_string(), h.wrbm_nm),
                ("u_ail_rad".to_string(), h.u_ail_rad),
                ("u_rud_rad".to_string(), h.u_rud_rad),
            ];
            for (i, v) in h.r.into_iter().enumerate() {
                columns.push((format!("r_{}", i + 1), v));
            }
            for (i, v) in h.r_e.into_iter().enumerate() {
                columns.push((format!("re_{}", i + 1), v));
            }
            for (i, v) in h.s.into_iter().enumerate() {
                columns.push((format!("s_{}", i + 1), v));
            }
            report::History {
                scenario: p.scenarios[*si].id,
                controller: m.label(&labels),
                t_s: h.t_s,
                columns,
            }
        })
        .collect();
    let steps = u64::from(batch.header.n_steps);
    let run_steps = batch.run_steps() + robust_batch.as_ref().map_or(0, |b| b.run_steps());
    let info = RunInfo {
        version: env!("CARGO_PKG_VERSION").to_string(),
        bundle_name: p.bundle.name.clone(),
        bundle_sha256: p.bundle_sha.clone(),
        backend: used.backend.clone(),
        adapter: used.adapter.clone(),
        driver: used.driver.clone(),
        precision: used.precision.label().to_string(),
        dt_s: p.sim.dt_s,
        steps,
        n_scenarios: p.scenarios.len(),
        n_runs: p.runs.len(),
        threads,
        shard: p.shard.map(|(k, n)| format!("{k}/{n}")),
        wall_time_s: wall,
        scenario_steps_per_s: run_steps as f64 / wall.max(1e-9),
        n_flagged: rows.iter().filter(|r| r.status != "ok").count(),
    };
    let written = report::write_results(&p.out, &rows, &info, &hist).map_err(CliError::runtime)?;
    if !a.quiet {
        let env = report::envelopes(&rows);
        eprintln!("{}", report::summary_table(&rows, &env));
        eprintln!(
            "{} runs x {} steps on {} ({}) in {:.2} s ({:.3e} scenario-steps/s); wrote {}",
            p.runs.len(),
            steps,
            used.backend,
            used.precision.label(),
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
