//! `sweep synth` (the reference bundle: plants, controllers, MDFs) and `sweep detect` (the model
//! detection analysis: Fig. 9 gap matrix, Fig. 10 histories, the study beyond the paper).

use super::common::CliError;
use crate::bundle::Bundle;
use crate::detect::{self, DetectOptions, StudyOptions};
use crate::detect_report;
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
    let threads = std::thread::available_parallelism().map_or(1, |n| n.get());
    let t0 = std::time::Instant::now();
    let quiet = a.quiet;
    let (b, syn, gla) = crate::synth::synthesize_reference_bundle(threads, &|m| {
        if !quiet {
            eprintln!("{m}");
        }
    })
    .map_err(|e| CliError::Runtime(e.to_string()))?;
    let sha = b
        .save(&a.out)
        .map_err(|e| CliError::Runtime(e.to_string()))?;
    if !a.quiet {
        for (d, c) in syn.designs.iter().zip(&b.cases) {
            eprintln!(
                "MDF {}: {} states (full {}), ||R_ii||/min||R_ij|| = {:.2e}",
                c.label,
                d.filter.n_states(),
                d.full_order(),
                d.r_ii_reduced.unwrap_or(d.r_ii_full) / d.r_ij_min
            );
        }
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
