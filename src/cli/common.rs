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

/// The files `report::write_results` writes (histories.csv only when asked for).
pub(crate) const RESULT_FILES: &[&str] = &[
    "scenarios.csv",
    "envelope.csv",
    "run.json",
    "envelope.svg",
    "histories.csv",
];

/// [`check_writable`] for a directory of result files named `names`: none of them may be taken
/// by anything but a regular file (`crate::io::check_set_names`).
pub(crate) fn check_result_dir(dir: &std::path::Path, names: &[&str]) -> Result<(), CliError> {
    check_writable(dir)?;
    crate::io::check_set_names(dir, names).map_err(CliError::bad)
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

/// Longest accepted wall-clock limit [s] (`--time-limit`): one week.
pub const MAX_TIME_LIMIT_S: f64 = 7.0 * 24.0 * 3600.0;

/// A wall-clock limit in seconds as a duration: positive and at most [`MAX_TIME_LIMIT_S`]
/// (1e300 s does not fit a `Duration`); `flag` names the option in the error.
pub fn time_limit(flag: &str, seconds: f64) -> Result<std::time::Duration, CliError> {
    if !(seconds.is_finite() && seconds > 0.0 && seconds <= MAX_TIME_LIMIT_S) {
        return Err(CliError::bad(format!(
            "{flag} must be positive and at most {MAX_TIME_LIMIT_S} s (a week), got {}",
            crate::format::num(seconds)
        )));
    }
    Ok(std::time::Duration::from_secs_f64(seconds))
}

/// Refuses a generalised plant read from `path` (`sweep hinf --plant`) with a non-finite entry
/// or one beyond [`MAX_ENTRY_MAGNITUDE`](crate::lti::MAX_ENTRY_MAGNITUDE), which overflows the
/// norms of the synthesis; the error names the file, the matrix and the entry.
pub fn check_plant_entries(
    path: &std::path::Path,
    matrices: &[(&str, &crate::lti::Mat)],
) -> Result<(), CliError> {
    crate::lti::check_entries(matrices)
        .map_err(|e| CliError::bad(format!("{}: {e}", path.display())))
}

/// Refuses a controller order above the generalised plant's state count `plant_states`
/// (`sweep hinf --order`): a controller of the plant's order is already full order, and each
/// extra state only adds parameters (`--order 100000` asked for about 1e10).
pub fn check_controller_order(order: usize, plant_states: usize) -> Result<(), CliError> {
    if order > plant_states {
        return Err(CliError::bad(format!(
            "--order {order} exceeds the plant's {plant_states} states (a controller of the plant's order is already full order)"
        )));
    }
    Ok(())
}

/// Writes `bytes` to a temporary name beside `path`, then renames it into place (`crate::io`).
pub(crate) fn write_file_atomic(path: &std::path::Path, bytes: &[u8]) -> Result<(), CliError> {
    crate::io::write_atomic(path, bytes).map_err(|e| CliError::runtime(e.to_string()))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn time_limits_beyond_a_week_or_not_positive_are_refused() {
        assert_eq!(
            time_limit("--time-limit", 5.0).unwrap(),
            std::time::Duration::from_secs(5)
        );
        assert!(time_limit("--time-limit", MAX_TIME_LIMIT_S).is_ok());
        for bad in [
            1e300,
            f64::INFINITY,
            f64::NAN,
            0.0,
            -1.0,
            MAX_TIME_LIMIT_S * 1.01,
        ] {
            let e = time_limit("--time-limit", bad).unwrap_err();
            assert_eq!(e.exit_code(), 2);
            assert!(e
                .message()
                .starts_with("--time-limit must be positive and at most"));
        }
        assert!(time_limit("--time-limit", 1e300)
            .unwrap_err()
            .message()
            .ends_with("got 1e300"));
    }

    #[test]
    fn controller_orders_above_the_plant_order_are_refused() {
        assert!(check_controller_order(0, 4).is_ok());
        assert!(check_controller_order(4, 4).is_ok());
        let e = check_controller_order(100_000, 4).unwrap_err();
        assert_eq!(e.exit_code(), 2);
        assert!(
            e.message()
                .starts_with("--order 100000 exceeds the plant's 4 states"),
            "{e}"
        );
    }

    #[test]
    fn plant_entries_beyond_the_limit_name_the_file_and_matrix() {
        let a = crate::lti::Mat::from_element(2, 2, -1.0);
        let mut c1 = crate::lti::Mat::zeros(1, 2);
        assert!(
            check_plant_entries(std::path::Path::new("p.json"), &[("a", &a), ("c1", &c1)]).is_ok()
        );
        c1[(0, 1)] = 1e308;
        let e = check_plant_entries(std::path::Path::new("p.json"), &[("a", &a), ("c1", &c1)])
            .unwrap_err();
        assert_eq!(e.exit_code(), 2);
        assert!(
            e.message()
                .starts_with("p.json: matrix c1 entry (0, 1) (0-based row, column) is 1e308"),
            "{e}"
        );
    }
}
