//! `sweep merge`: joins shard result directories and recomputes the envelopes.

use super::common::{check_result_dir, CliError, RESULT_FILES};
use crate::report;
use clap::Args;
use std::path::PathBuf;

#[derive(Args, Debug)]
pub struct MergeArgs {
    /// Shard result directories (each with scenarios.csv and run.json).
    #[arg(required = true)]
    dirs: Vec<PathBuf>,
    /// Output directory.
    #[arg(long, default_value = "results")]
    out: PathBuf,
    /// No summary table.
    #[arg(long)]
    quiet: bool,
    /// Only check the set: print the missing shard numbers K (one per line, for resubmitting just
    /// those) and exit 1 when any is missing, 0 when the set is complete; write nothing.
    #[arg(long)]
    check: bool,
}

/// Runs `sweep merge`.
pub fn run(a: &MergeArgs) -> Result<(), CliError> {
    if a.check {
        return check(a);
    }
    check_result_dir(&a.out, RESULT_FILES)?;
    let (rows, info) = report::merge(&a.dirs).map_err(CliError::bad)?;
    let written = report::write_results(&a.out, &rows, &info, &[]).map_err(CliError::runtime)?;
    if !a.quiet {
        eprintln!("{}", report::summary_of_run(&rows, &info));
        eprintln!(
            "merged {} shard directories; wrote {}",
            a.dirs.len(),
            written.len()
        );
    }
    Ok(())
}

/// `sweep merge --check`: the missing shards on stdout, exit 1 when any is missing.
fn check(a: &MergeArgs) -> Result<(), CliError> {
    let c = report::check_shard_set(&a.dirs).map_err(CliError::bad)?;
    for d in &c.incomplete {
        eprintln!(
            "note: {} has no complete result (counted as missing)",
            d.display()
        );
    }
    if c.n == 0 {
        return if c.incomplete.is_empty() {
            Ok(())
        } else {
            Err(CliError::runtime(
                "no directory holds a complete shard, so the shard count N is unknown",
            ))
        };
    }
    for k in &c.missing {
        println!("{k}");
    }
    if c.missing.is_empty() {
        if !a.quiet {
            eprintln!("all {} shards present", c.n);
        }
        Ok(())
    } else {
        Err(CliError::runtime(format!(
            "{} of {} shards missing: {}",
            c.missing.len(),
            c.n,
            c.missing
                .iter()
                .map(|k| format!("{k}/{}", c.n))
                .collect::<Vec<_>>()
                .join(", ")
        )))
    }
}
