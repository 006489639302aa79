//! `sweep synth` (the reference bundle: plants, controllers, MDFs) and `sweep detect` (the model
//! detection analysis: Fig. 9 gap matrix, Fig. 10 histories, the study beyond the paper).

use super::common::CliError;
use crate::bundle::Bundle;
use crate::detect::{self, DetectOptions, StudyOptions};
use crate::detect_report;
use crate::synth::mdf::{MdfMethod, MdfSynthesis, NoiseAwareChoice, NoiseAwareOptions};
use clap::Args;
use std::path::PathBuf;

/// Arguments of `sweep synth`.
#[derive(Args, Debug)]
pub struct SynthArgs {
    /// Where to write the bundle JSON.
    #[arg(long, default_value = "bundle.json")]
    pub out: PathBuf,
    /// No summary.
    #[arg(long)]
    pub quiet: bool,
    /// MDF design: `exact` (default, the bundle of today) or `noise-aware` (exact decoupling, per
    /// filter the observer weight, low-pass post-filter and direction that maximise the smallest
    /// gap over the rms residual under the typical sensor noise).
    #[arg(long, value_enum, default_value_t = MdfDesignArg::Exact)]
    pub mdf_design: MdfDesignArg,
    /// Synthesise only the MDFs, for the cases of this bundle, keeping its controllers, evaluator
    /// and switching (seconds instead of the minutes of the GLA synthesis).
    #[arg(long)]
    pub mdfs_for: Option<PathBuf>,
    /// Write the per-filter noise gain and gap of both MDF designs (exact and noise-aware) to this
    /// CSV and print them.
    #[arg(long)]
    pub mdf_table: Option<PathBuf>,
    /// GLA specification TOML (default: the embedded `models/gla.toml`).
    #[arg(long)]
    pub gla: Option<PathBuf>,
}

/// `sweep synth --mdf-design`.
#[derive(clap::ValueEnum, Clone, Copy, Debug, PartialEq, Eq)]
pub enum MdfDesignArg {
    /// Exact decoupling, one residual direction (the paper's construction).
    Exact,
    /// Exact decoupling, gap over noise gain maximised per filter.
    NoiseAware,
}

impl MdfDesignArg {
    fn method(self) -> MdfMethod {
        match self {
            MdfDesignArg::Exact => MdfMethod::Exact,
            MdfDesignArg::NoiseAware => MdfMethod::NoiseAware(NoiseAwareOptions::default()),
        }
    }
}

/// Arguments of `sweep detect`.
#[derive(Args, Debug)]
pub struct DetectArgs {
    /// Write the residual gap matrix ||R_ij||inf (paper Fig. 9) for the design cases and a denser mass
    /// grid, instead of the time histories and the study.
    #[arg(long)]
    pub gap: bool,
    /// Only the paper's Fig. 10 histories (no study beyond the paper).
    #[arg(long)]
    pub no_study: bool,
    /// Bundle JSON with MDFs (default: the embedded reference bundle).
    #[arg(long)]
    pub model: Option<PathBuf>,
    /// Output directory.
    #[arg(long, default_value = "results")]
    pub out: PathBuf,
    /// Evaluator weight alpha (Eq. 19; paper 2).
    #[arg(long)]
    pub alpha: Option<f64>,
    /// Evaluator weight beta (Eq. 19; paper 3).
    #[arg(long)]
    pub beta: Option<f64>,
    /// Evaluator forgetting factor lambda [1/s] (Eq. 19; paper 0.2).
    #[arg(long)]
    pub lambda: Option<f64>,
    /// Switching low-pass natural frequency omega_0 [rad/s] (Eq. 21; paper 1).
    #[arg(long)]
    pub omega0: Option<f64>,
    /// Switching low-pass damping zeta (Eq. 21; paper 1).
    #[arg(long)]
    pub zeta: Option<f64>,
    /// No summary.
    #[arg(long)]
    pub quiet: bool,
}

/// Runs `sweep synth`.
pub fn run_synth(a: &SynthArgs) -> Result<(), CliError> {
    super::common::check_file_writable(&a.out)?;
    if let Some(t) = &a.mdf_table {
        super::common::check_file_writable(t)?;
    }
    let threads = std::thread::available_parallelism().map_or(1, |n| n.get());
    let t0 = std::time::Instant::now();
    let quiet = a.quiet;
    let method = a.mdf_design.method();
    let (spec, spec_toml) = match &a.gla {
        Some(p) => {
            let text = std::fs::read_to_string(p)
                .map_err(|e| CliError::BadInput(format!("cannot read {}: {e}", p.display())))?;
            let spec = crate::synth::gla::GlaSpec::from_toml_str(&text)
                .map_err(|e| CliError::BadInput(format!("{}: {e}", p.display())))?;
            (spec, text)
        }
        None => (
            crate::synth::gla::GlaSpec::reference(),
            crate::synth::gla::REFERENCE_GLA_TOML.to_string(),
        ),
    };
    if let Some(src) = &a.mdfs_for {
        return run_mdfs_only(a, src, &method, t0);
    }
    // The table needs the other design too; the MDF part takes seconds, so it comes first.
    let table = match &a.mdf_table {
        Some(_) => Some(mdf_table(None).map_err(|e| CliError::Runtime(e.to_string()))?),
        None => None,
    };
    let (b, syn, gla, choices) = crate::synth::synthesize_reference_bundle_with_spec(
        &method,
        &spec,
        &spec_toml,
        threads,
        &|m| {
            if !quiet {
                eprintln!("{m} [{:.0} s]", t0.elapsed().as_secs_f64());
            }
        },
    )
    .map_err(|e| CliError::Runtime(e.to_string()))?;
    let sha = b
        .save(&a.out)
        .map_err(|e| CliError::Runtime(e.to_string()))?;
    write_table(a, table)?;
    if !a.quiet {
        print_mdfs(&b, &syn, &choices);
        for d in gla.cases.iter().chain(std::iter::once(&gla.robust)) {
            eprintln!(
                "GLA {}: f = {:.3} ({} starts, {} iterations, {:.1} s)",
                d.label,
                d.f,
                d.starts,
                d.iterations,
                d.elapsed.as_secs_f64()
            );
        }
        eprintln!(
            "synthesis {:.1} s on {threads} threads; wrote {} (sha256 {sha})",
            t0.elapsed().as_secs_f64(),
            a.out.display()
        );
    }
    Ok(())
}

/// `sweep synth --mdfs-for BUNDLE`: only the MDFs, on that bundle's cases.
fn run_mdfs_only(
    a: &SynthArgs,
    src: &std::path::Path,
    method: &MdfMethod,
    t0: std::time::Instant,
) -> Result<(), CliError> {
    let mut b = Bundle::load(src).map_err(|e| CliError::BadInput(e.to_string()))?;
    let table = match &a.mdf_table {
        Some(_) => Some(mdf_table(Some(&b)).map_err(|e| CliError::Runtime(e.to_string()))?),
        None => None,
    };
    let (syn, choices) =
        crate::synth::replace_mdfs(&mut b, method).map_err(|e| CliError::Runtime(e.to_string()))?;
    let sha = b
        .save(&a.out)
        .map_err(|e| CliError::Runtime(e.to_string()))?;
    write_table(a, table)?;
    if !a.quiet {
        print_mdfs(&b, &syn, &choices);
        eprintln!(
            "MDF synthesis ({}) {:.1} s; wrote {} (sha256 {sha})",
            method.label(),
            t0.elapsed().as_secs_f64(),
            a.out.display()
        );
    }
    Ok(())
}

/// The per-filter noise gain and gap of both designs on the cases of `bundle` (the reference
/// family when `None`).
fn mdf_table(
    bundle: Option<&Bundle>,
) -> Result<Vec<crate::synth::MdfNoiseRow>, crate::synth::SynthError> {
    let na = NoiseAwareOptions::default();
    let mut rows = Vec::new();
    for m in [MdfMethod::Exact, MdfMethod::NoiseAware(na.clone())] {
        let (b, syn, choices) = match bundle {
            Some(b0) => {
                let mut b = b0.clone();
                let (syn, ch) = crate::synth::mdf::attach_mdfs_with(
                    &mut b,
                    &crate::synth::reference_mdf_options(),
                    &m,
                )?;
                (b, syn, ch)
            }
            None => crate::synth::reference_bundle_with_mdf_method(&m)?,
        };
        rows.extend(crate::synth::mdf_noise_rows(
            &b,
            &m,
            &syn,
            &choices,
            &na.noise_std,
        )?);
    }
    Ok(rows)
}

fn write_table(
    a: &SynthArgs,
    table: Option<Vec<crate::synth::MdfNoiseRow>>,
) -> Result<(), CliError> {
    if let (Some(path), Some(rows)) = (&a.mdf_table, table) {
        std::fs::write(path, crate::synth::mdf_noise_csv(&rows))
            .map_err(|e| CliError::Runtime(format!("cannot write {}: {e}", path.display())))?;
        if !a.quiet {
            eprint!("{}", crate::synth::mdf_noise_table(&rows));
            eprintln!("wrote {}", path.display());
        }
    }
    Ok(())
}

/// The noise-aware choices (when any) and the order and decoupling ratio of every filter of `b`.
fn print_mdfs(b: &Bundle, syn: &MdfSynthesis, choices: &[NoiseAwareChoice]) {
    print_noise_aware(b, choices);
    for (d, c) in syn.designs.iter().zip(&b.cases) {
        eprintln!(
            "MDF {}: {} states (full {}), ||R_ii||/min||R_ij|| = {:.2e}",
            c.label,
            d.filter.n_states(),
            d.full_order(),
            d.r_ii_reduced.unwrap_or(d.r_ii_full) / d.r_ij_min
        );
    }
}

fn print_noise_aware(b: &Bundle, choices: &[NoiseAwareChoice]) {
    for (c, ch) in b.cases.iter().zip(choices) {
        eprintln!(
            "noise-aware MDF {}: observer weight {}, low-pass {} Hz, gap/noise (grid) {:.3} (exact design's {})",
            c.label,
            ch.observer_weight,
            ch.lowpass_hz,
            ch.ratio_grid,
            ch.exact_ratio_grid
                .map_or("-".to_string(), |v| format!("{v:.3}"))
        );
    }
}

fn positive(name: &str, v: Option<f64>, nonneg: bool) -> Result<Option<f64>, CliError> {
    match v {
        Some(x) if !(x.is_finite() && (x > 0.0 || (nonneg && x == 0.0))) => {
            Err(CliError::BadInput(format!(
                "{name} must be {}, got {x}",
                if nonneg { ">= 0" } else { "positive" }
            )))
        }
        other => Ok(other),
    }
}

/// Runs `sweep detect`.
pub fn run_detect(a: &DetectArgs) -> Result<(), CliError> {
    let bundle = match &a.model {
        Some(p) => Bundle::load(p).map_err(|e| CliError::BadInput(e.to_string()))?,
        None => crate::synth::reference_bundle().map_err(|e| CliError::Runtime(e.to_string()))?,
    };
    if !bundle.has_mdfs() && !a.gap {
        return Err(CliError::BadInput(
            "the bundle has no model detection filters: run `sweep synth` or give a bundle with MDFs".into(),
        ));
    }
    let mut opts = DetectOptions::default();
    if let Some(v) = positive("--alpha", a.alpha, true)? {
        opts.evaluator.alpha = v;
    }
    if let Some(v) = positive("--beta", a.beta, false)? {
        opts.evaluator.beta = v;
    }
    if let Some(v) = positive("--lambda", a.lambda, false)? {
        opts.evaluator.lambda_per_s = v;
    }
    if let Some(v) = positive("--omega0", a.omega0, false)? {
        opts.switching.omega0_rad_s = v;
    }
    if let Some(v) = positive("--zeta", a.zeta, false)? {
        opts.switching.zeta = v;
    }
    opts.threads = std::thread::available_parallelism().map_or(1, |n| n.get());
    opts.history_every = 5;
    let out = &a.out;
    super::common::check_file_writable(&out.join("detect_probe"))
        .or_else(|_| super::common::check_dir_creatable(out))?;
    std::fs::create_dir_all(out)
        .map_err(|e| CliError::BadInput(format!("cannot create {}: {e}", out.display())))?;
    let labels = bundle.case_labels();
    let mut written = Vec::new();
    if a.gap {
        let mopts = crate::synth::reference_mdf_options();
        let design = detect::bundle_gap_matrix(&bundle, &mopts)
            .map_err(|e| CliError::BadInput(e.to_string()))?;
        let (grid, _) =
            detect::grid_gap_matrix(&bundle, &detect::design_range_grid(&bundle), &mopts)
                .map_err(|e| CliError::Runtime(e.to_string()))?;
        written.extend(
            detect_report::write_gap(out, &design, Some(&grid))
                .map_err(|e| CliError::Runtime(e.to_string()))?,
        );
    } else {
        let hs = detect::fig10_histories(&bundle, &opts)
            .map_err(|e| CliError::BadInput(e.to_string()))?;
        written.extend(
            detect_report::write_histories(out, &hs, &labels)
                .map_err(|e| CliError::Runtime(e.to_string()))?,
        );
        if !a.no_study {
            let sopts = StudyOptions {
                detect: opts.clone(),
                ..StudyOptions::default()
            };
            let (rows, _) = detect::detection_study(&bundle, &sopts)
                .map_err(|e| CliError::Runtime(e.to_string()))?;
            written.extend(
                detect_report::write_study(out, &rows, &labels)
                    .map_err(|e| CliError::Runtime(e.to_string()))?,
            );
        }
    }
    if !a.quiet {
        eprintln!(
            "wrote {}",
            written
                .iter()
                .map(|p| p.display().to_string())
                .collect::<Vec<_>>()
                .join(", ")
        );
    }
    Ok(())
}
