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

pub use common::{
    check_controller_order, check_plant_entries, default_bundle, time_limit, worker_threads,
    CliError, MAX_TIME_LIMIT_S,
};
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
    let args: Vec<OsString> = args.into_iter().collect();
    let cli = match Cli::try_parse_from(&args) {
        Ok(c) => c,
        Err(e) if e.use_stderr() => {
            let line =
                negative_value(&e, &args).unwrap_or_else(|| one_line(&e.render().to_string()));
            eprintln!("{line}");
            return 2;
        }
        Err(e) => {
            let _ = e.print();
            return 0;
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

/// A negative number given to a flag that takes none (`--tip-mass -1`), which clap reports as an
/// unexpected argument `-1`: the message names the flag and what it needs instead.
fn negative_value(e: &clap::Error, args: &[OsString]) -> Option<String> {
    use clap::error::{ContextKind, ContextValue, ErrorKind};
    if e.kind() != ErrorKind::UnknownArgument {
        return None;
    }
    let Some(ContextValue::String(arg)) = e.get(ContextKind::InvalidArg) else {
        return None;
    };
    // clap names what it could not place, `-1` of `-1e300` too: the argument is the first that
    // starts with it and is a negative number.
    let negative = |a: &OsString| {
        a.to_str()
            .filter(|t| t.starts_with(arg.as_str()))
            .and_then(|t| t.parse::<f64>().ok())
            .filter(|x| *x < 0.0)
    };
    let i = args.iter().position(|a| negative(a).is_some())?;
    let number = negative(&args[i])?;
    let flag = args[..i].last()?.to_str()?;
    if !flag.starts_with("--") || flag.contains('=') || !takes_a_number(&flag[2..]) {
        return None;
    }
    Some(format!(
        "error: {flag} must be >= 0, got {}",
        crate::format::clip(&crate::format::num(number))
    ))
}

/// Whether the option `--long` (of the main job or a subcommand) takes a number.
fn takes_a_number(long: &str) -> bool {
    use clap::CommandFactory;
    use std::any::TypeId;
    let numeric = [
        TypeId::of::<f64>(),
        TypeId::of::<usize>(),
        TypeId::of::<u32>(),
        TypeId::of::<u64>(),
    ];
    let cmd = Cli::command();
    let found = std::iter::once(&cmd)
        .chain(cmd.get_subcommands())
        .flat_map(clap::Command::get_arguments)
        .filter(|a| a.get_long() == Some(long))
        .any(|a| {
            let t = a.get_value_parser().type_id();
            numeric.iter().any(|n| t == *n)
        });
    found
}

/// clap's rendering of an error (`error: invalid value 'x' for '--a <A>'`, the possible values
/// or a tip on the next lines, the usage lines, then a pointer to `--help`) joined into one line,
/// the usage and the pointer left out.
fn one_line(rendered: &str) -> String {
    rendered
        .lines()
        .map(str::trim)
        .take_while(|l| !l.starts_with("Usage:") && !l.starts_with("For more information"))
        .filter(|l| !l.is_empty())
        .collect::<Vec<_>>()
        .join(" ")
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A negative number to a numeric flag names the flag; to a path, clap's own line stays.
    #[test]
    fn negative_numbers_name_numeric_flags_only() {
        let line = |a: &[&str]| {
            let args: Vec<OsString> = a.iter().map(OsString::from).collect();
            let e = Cli::try_parse_from(&args).unwrap_err();
            negative_value(&e, &args)
        };
        assert_eq!(
            line(&["sweep", "model", "--tip-mass", "-1"]).as_deref(),
            Some("error: --tip-mass must be >= 0, got -1")
        );
        assert_eq!(
            line(&["sweep", "--threads", "-2"]).as_deref(),
            Some("error: --threads must be >= 0, got -2")
        );
        assert_eq!(line(&["sweep", "--out", "-1"]), None);
        assert_eq!(line(&["sweep", "--bogus"]), None);
    }

    #[test]
    fn an_unknown_value_enum_value_is_one_line_and_exit_2() {
        let e = Cli::try_parse_from(["sweep", "synth", "--mdf-design", "approximate"]).unwrap_err();
        let l = one_line(&e.render().to_string());
        assert!(!l.contains('\n'), "{l}");
        assert!(
            l.contains("approximate") && l.contains("noise-aware"),
            "{l}"
        );
    }
}
