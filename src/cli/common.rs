//! What the subcommands share: the error they return, the bundle they load, worker threads, and
//! the checks that an output can be written before anything runs.

use crate::bundle::Bundle;
use std::path::PathBuf;

/// A failure of the command, with the exit code it maps to (`crate::error::Error`).
pub type CliError = crate::error::Error;

/// The reference bundle embedded in the binary (built from the embedded aircraft description).
pub fn default_bundle() -> Result<Bundle, CliError> {
    crate::synth::reference_bundle().map_err(CliError::runtime)
}

/// The bundle of a sweep and the SHA-256 of its JSON text as read (the file given, or the embedded
/// `bundles/reference.json`), so `run.json` names exactly the bytes that were used.
pub(crate) fn load_bundle(path: &Option<PathBuf>) -> Result<(Bundle, String), CliError> {
    match path {
        Some(p) => Bundle::load_with_sha256(p).map_err(CliError::bad),
        None => Ok((
            default_bundle()?,
            Bundle::sha256_hex(crate::synth::REFERENCE_BUNDLE_JSON),
        )),
    }
}

/// Checks that `dir` can be created or written without creating anything: an existing directory
/// must accept a file; otherwise its nearest existing ancestor must be a writable directory.
pub(crate) fn check_writable(dir: &std::path::Path) -> Result<(), CliError> {
    let mut p = dir.to_path_buf();
    loop {
        if p.exists() {
            if !p.is_dir() {
                return Err(CliError::bad(format!(
                    "output directory {}: {} is not a directory",
                    dir.display(),
                    p.display()
                )));
            }
            let probe = p.join(format!(".gustsweep-write-test-{}", std::process::id()));
            return match std::fs::File::create(&probe) {
                Ok(_) => {
                    let _ = std::fs::remove_file(&probe);
                    Ok(())
                }
                Err(e) => Err(CliError::bad(format!(
                    "output directory {} is not writable: {e}",
                    dir.display()
                ))),
            };
        }
        match p.parent() {
            Some(q) if !q.as_os_str().is_empty() => p = q.to_path_buf(),
            _ => p = PathBuf::from("."),
        }
    }
}

/// Checks that directory `dir` exists or can be created (its nearest existing ancestor is writable).
pub(crate) fn check_dir_creatable(dir: &std::path::Path) -> Result<(), CliError> {
    check_writable(dir)
}

/// Worker threads from `--threads`: the cores available when not given, an error for 0, and a
/// request above the cores capped to them with a note on stderr (unless `quiet`). Threads beyond
/// the cores cannot speed up compute-bound stepping (results do not depend on the count), and
/// `--threads 100000` made the pool spawn for over a minute with no output (issue 11).
pub fn worker_threads(requested: Option<usize>, quiet: bool) -> Result<usize, CliError> {
    let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
    match requested {
        None => Ok(cores),
        Some(0) => Err(CliError::bad("--threads must be at least 1")),
        Some(n) if n > cores => {
            if !quiet {
                eprintln!("note: --threads {n} capped to {cores}, the cores available");
            }
            Ok(cores)
        }
        Some(n) => Ok(n),
    }
}

/// Checks that a file can be written at `path`: nothing but a regular file (or a link to one)
/// stands there, or it is `/dev/stdout` (`crate::io::output_target`), and its directory exists
/// and accepts files.
pub(crate) fn check_file_writable(path: &std::path::Path) -> Result<(), CliError> {
    if path.is_dir() {
        return Err(CliError::bad(format!(
            "{} is a directory, not a file",
            path.display()
        )));
    }
    let path = match crate::io::output_target(path).map_err(CliError::bad)? {
        crate::io::Target::Stdout => return Ok(()),
        crate::io::Target::File(p) => p,
    };
    let path = path.as_path();
    let dir = match path.parent() {
        Some(d) if !d.as_os_str().is_empty() => d.to_path_buf(),
        _ => PathBuf::from("."),
    };
    if !dir.is_dir() {
        return Err(CliError::bad(format!(
            "cannot write {}: directory {} does not exist",
            path.display(),
            dir.display()
        )));
    }
    check_writable(&dir)
}

/// Writes `bytes` to a temporary name beside `path`, then renames it into place (`crate::io`).
pub(crate) fn write_file_atomic(path: &std::path::Path, bytes: &[u8]) -> Result<(), CliError> {
    crate::io::write_atomic(path, bytes).map_err(|e| CliError::runtime(e.to_string()))
}
