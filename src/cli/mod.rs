//! Command-line interface: clap arguments → a validated plan → run → exit code. One file per
//! subcommand (`sweep` is the main job), `common` for what they share; the domain work lives in the
//! library modules they call.
//!
//! Everything that can be checked is checked before any simulation runs or any file is written, so a
//! bad argument, file or bundle exits with code 2, one line on stderr, and no result files.

mod common;
mod gla;
mod import;
mod merge;
mod model;
mod sweep;
mod synth;
mod tune;

pub use common::{default_bundle, worker_threads, CliError};
pub use model::summary_text;
pub use sweep::SweepArgs;

use clap::{Parser, Subcommand};
use std::ffi::OsString;

#[derive(Parser, Debug)]
#[command(
    name = "sweep",
    version,
    about = "Sweeps MMAC gust load alleviation scenarios of a flexible aircraft and writes WRBM reduction envelopes",
    long_about = "Sweeps multiple-model adaptive gust load alleviation (MMAC GLA) scenarios of a highly flexible \
aircraft: 1-cosine gusts of every half-length and amplitude, constant and varying wing-tip masses, \
open-loop and each controller mode; writes scenarios.csv, envelope.csv, run.json and envelope.svg.\n\n\
Example: sweep --hgust 4..20 --cases all",
    args_conflicts_with_subcommands = true
)]
struct Cli {
    #[command(subcommand)]
    command: Option<Command>,
    #[command(flatten)]
    sweep: sweep::SweepArgs,
}

#[derive(Subcommand, Debug)]
enum Command {
    /// Builds the reference plant (or a description file's) and reports poles, WRBM responses, flutter.
    Model(model::ModelArgs),
    /// Joins shard result directories and recomputes the envelopes.
    Merge(merge::MergeArgs),
    /// Synthesises the reference bundle (plant family, GLA controllers, model detection filters).
    Synth(synth::SynthArgs),
    /// Model detection analysis: Fig. 9 gap matrix (--gap), Fig. 10 histories and the detection study.
    Detect(synth::DetectArgs),
    /// Structured (fixed-order) H-infinity synthesis of a generalised plant given as JSON.
    Hinf(gla::HinfArgs),
    /// The bundle's GLA controllers on the full-order plants: Fig. 12 data, objectives, robustness.
    Gla(gla::GlaArgs),
    /// Imports a user's model (MAT v5, MAT v7.3, SHARPy .h5) through a mapping file into a bundle.
    Import(import::ImportArgs),
    /// Tunes the model detection (evaluator, switching, residual normalisation) with sensor noise.
    Tune(tune::TuneArgs),
}

/// Runs the command line; returns the process exit code.
pub fn main_with_args<I: IntoIterator<Item = OsString>>(args: I) -> i32 {
    let cli = match Cli::try_parse_from(args) {
        Ok(c) => c,
        Err(e) if e.use_stderr() && is_bad_value(e.kind()) => {
            eprintln!("{}", one_line(&e.render().to_string()));
            return 2;
        }
        Err(e) => {
            let code = if e.use_stderr() { 2 } else { 0 };
            let _ = e.print();
            return code;
        }
    };
    let result = match cli.command {
        Some(Command::Model(a)) => model::run(&a),
        Some(Command::Merge(a)) => merge::run(&a),
        Some(Command::Synth(a)) => synth::run_synth(&a),
        Some(Command::Detect(a)) => synth::run_detect(&a),
        Some(Command::Hinf(a)) => gla::run_hinf(&a),
        Some(Command::Gla(a)) => gla::run_gla(&a),
        Some(Command::Import(a)) => import::run(&a),
        Some(Command::Tune(a)) => tune::run(&a),
        None => sweep::run(&cli.sweep),
    };
    match result {
        Ok(()) => 0,
        Err(e) => {
            eprintln!("error: {e}");
            e.exit_code()
        }
    }
}

/// A value clap refused (an unknown `--mdf-design`, `--backend`, ...): reported on one line.
fn is_bad_value(kind: clap::error::ErrorKind) -> bool {
    use clap::error::ErrorKind;
    matches!(kind, ErrorKind::InvalidValue | ErrorKind::ValueValidation)
}

/// clap's rendering of such an error (`error: invalid value 'x' for '--a <A>'`, the possible values
/// on the next line, then a pointer to `--help`) joined into one line, the pointer left out.
fn one_line(rendered: &str) -> String {
    rendered
        .lines()
        .map(str::trim)
        .filter(|l| !l.is_empty() && !l.starts_with("For more information"))
        .collect::<Vec<_>>()
        .join(" ")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_unknown_value_enum_value_is_one_line_and_exit_2() {
        let e = Cli::try_parse_from(["sweep", "synth", "--mdf-design", "approximate"]).unwrap_err();
        assert!(is_bad_value(e.kind()));
        let l = one_line(&e.render().to_string());
        assert!(!l.contains('\n'), "{l}");
        assert!(
            l.contains("approximate") && l.contains("noise-aware"),
            "{l}"
        );
    }
}
