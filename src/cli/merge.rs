//! `sweep merge`: joins shard result directories and recomputes the envelopes.

use super::common::{check_writable, CliError};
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
}

/// Runs `sweep merge`.
pub fn run(a: &MergeArgs) -> Result<(), CliError> {
    check_writable(&a.out)?;
    let (rows, info) = report::merge(&a.dirs).map_err(CliError::bad)?;
    let written = report::write_results(&a.out, &rows, &info, &[]).map_err(CliError::runtime)?;
    if !a.quiet {
        let env = report::envelopes(&rows);
        eprintln!("{}", report::summary_table(&rows, &env));
        eprintln!(
            "merged {} shard directories; wrote {}",
            a.dirs.len(),
            written.len()
        );
    }
    Ok(())
}
