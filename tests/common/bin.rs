//! The real `sweep` binary, run in a directory (the CLI tests).

use std::path::Path;
use std::process::{Command, Output};

/// Runs `sweep args` in `cwd` (with `XDG_RUNTIME_DIR` set, so no windowing noise on stderr).
pub fn sweep(args: &[&str], cwd: &Path) -> Output {
    Command::new(env!("CARGO_BIN_EXE_sweep"))
        .args(args)
        .current_dir(cwd)
        .env("XDG_RUNTIME_DIR", "/tmp")
        .output()
        .expect("run sweep")
}

/// The short window of the CLI tests: gust at 3 s, 4.5 s simulated, on the CPU, no summary.
pub const SHORT_RUN: &[&str] = &[
    "--t-gust",
    "3",
    "--duration",
    "4.5",
    "--backend",
    "cpu",
    "--quiet",
];
