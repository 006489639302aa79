//! Atomic result files: every file gustsweep writes goes to a temporary name in its directory first
//! and is renamed into place, so a failed or interrupted run never leaves a half-written file and
//! never damages one that was already there. The one implementation of that rule.

use std::path::{Path, PathBuf};

/// A failed write; `path` is the file (or its temporary name) that could not be written.
#[derive(Debug, thiserror::Error)]
pub enum WriteError {
    /// The output directory cannot be created.
    #[error("cannot create output directory {}: {source}", path.display())]
    CreateDir {
        /// The directory.
        path: PathBuf,
        /// The I/O error.
        source: std::io::Error,
    },
    /// A file (or its temporary name) cannot be written or renamed into place.
    #[error("cannot write {}: {source}", path.display())]
    Write {
        /// The file.
        path: PathBuf,
        /// The I/O error.
        source: std::io::Error,
    },
}

/// The refusal of an output path at which something other than a regular file stands (a
/// directory, a FIFO, a device, a link): it is never replaced.
fn not_a_file(path: &Path, kind: &str) -> WriteError {
    WriteError::Write {
        path: path.to_path_buf(),
        source: std::io::Error::new(
            std::io::ErrorKind::InvalidInput,
            format!("it exists and is {kind}, not a regular file"),
        ),
    }
}

/// Where the bytes of an output path go.
#[derive(Debug, PartialEq)]
pub enum Target {
    /// A regular file, new or replaced through a temporary name and a rename; links to a regular
    /// file are resolved, so the link stays and its target is replaced.
    File(PathBuf),
    /// `/dev/stdout`: written through, never renamed over.
    Stdout,
}

/// What kind of non-regular file `t` is, for messages.
fn kind_of(t: std::fs::FileType) -> &'static str {
    #[cfg(unix)]
    {
        use std::os::unix::fs::FileTypeExt;
        if t.is_fifo() {
            return "a FIFO";
        }
        if t.is_char_device() {
            return "a character device";
        }
        if t.is_block_device() {
            return "a block device";
        }
        if t.is_socket() {
            return "a socket";
        }
    }
    if t.is_symlink() {
        "a symbolic link"
    } else if t.is_dir() {
        "a directory"
    } else {
        "a special file"
    }
}

/// Resolves an output path before anything is written: a missing path or a regular file (or a
/// link to one) is a [`Target::File`], `/dev/stdout` is [`Target::Stdout`], anything else that
/// exists (a directory, a FIFO, a device, a dangling link) is refused.
pub fn output_target(path: &Path) -> Result<Target, WriteError> {
    if path == Path::new("/dev/stdout") {
        return Ok(Target::Stdout);
    }
    let Ok(link) = std::fs::symlink_metadata(path) else {
        return Ok(Target::File(path.to_path_buf()));
    };
    if link.is_file() {
        return Ok(Target::File(path.to_path_buf()));
    }
    let not_a_file = |kind| not_a_file(path, kind);
    if !link.file_type().is_symlink() {
        return Err(not_a_file(kind_of(link.file_type())));
    }
    match (std::fs::metadata(path), std::fs::canonicalize(path)) {
        (Ok(m), Ok(real)) if m.is_file() => Ok(Target::File(real)),
        (Ok(m), _) => Err(not_a_file(kind_of(m.file_type()))),
        _ => Err(not_a_file("a link to nothing")),
    }
}

/// The temporary name of `dir/name` while it is written (hidden, with the process id).
fn tmp_name(dir: &Path, name: &str) -> PathBuf {
    dir.join(format!(".{name}.tmp-{}", std::process::id()))
}

/// Writes `bytes` to `path` through a temporary name beside it and a rename ([`output_target`]:
/// never over a directory, FIFO or device; `/dev/stdout` written through). The directory must
/// exist. On any failure the temporary file is removed (a full disk keeps no partial file).
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<(), WriteError> {
    let path = match output_target(path)? {
        Target::Stdout => {
            use std::io::Write;
            let mut out = std::io::stdout().lock();
            return out
                .write_all(bytes)
                .and_then(|()| out.flush())
                .map_err(|source| WriteError::Write {
                    path: path.to_path_buf(),
                    source,
                });
        }
        Target::File(p) => p,
    };
    let path = path.as_path();
    let dir = match path.parent() {
        Some(d) if !d.as_os_str().is_empty() => d.to_path_buf(),
        _ => PathBuf::from("."),
    };
    let name = path
        .file_name()
        .map_or_else(|| "out".into(), |f| f.to_string_lossy().into_owned());
    let tmp = tmp_name(&dir, &name);
    if let Err(source) = std::fs::write(&tmp, bytes) {
        let _ = std::fs::remove_file(&tmp);
        return Err(WriteError::Write {
            path: path.to_path_buf(),
            source,
        });
    }
    std::fs::rename(&tmp, path).map_err(|source| {
        let _ = std::fs::remove_file(&tmp);
        WriteError::Write {
            path: path.to_path_buf(),
            source,
        }
    })
}

/// Refuses the names of a set in `dir` ([`write_set_atomic`]) that anything but a regular file
/// takes (a directory, a FIFO, a device, a link), so a command can check them before its work.
pub fn check_set_names(dir: &Path, names: &[&str]) -> Result<(), WriteError> {
    for name in names {
        if let Ok(m) = std::fs::symlink_metadata(dir.join(name)) {
            if !m.is_file() {
                return Err(not_a_file(&dir.join(name), kind_of(m.file_type())));
            }
        }
    }
    Ok(())
}

/// Writes a set of files into `dir` (created if missing) as one step: a name taken by anything but
/// a regular file (a directory, a FIFO, a link) is refused before anything is written; every file
/// goes to its temporary name first, and only when all are written are they renamed into place; on any failure
/// the temporary files are removed and no file of the set replaces an existing one (up to a rename
/// failing halfway, which leaves the earlier ones renamed). Returns the final paths in order.
pub fn write_set_atomic(dir: &Path, files: &[(&str, &[u8])]) -> Result<Vec<PathBuf>, WriteError> {
    std::fs::create_dir_all(dir).map_err(|source| WriteError::CreateDir {
        path: dir.to_path_buf(),
        source,
    })?;
    let names: Vec<&str> = files.iter().map(|(n, _)| *n).collect();
    check_set_names(dir, &names)?;
    let mut written: Vec<(PathBuf, PathBuf)> = Vec::new();
    let cleanup = |w: &[(PathBuf, PathBuf)]| {
        for (tmp, _) in w {
            let _ = std::fs::remove_file(tmp);
        }
    };
    for (name, bytes) in files {
        let tmp = tmp_name(dir, name);
        if let Err(source) = std::fs::write(&tmp, bytes) {
            cleanup(&written);
            let _ = std::fs::remove_file(&tmp);
            return Err(WriteError::Write {
                path: dir.join(name),
                source,
            });
        }
        written.push((tmp, dir.join(name)));
    }
    for (i, (tmp, fin)) in written.iter().enumerate() {
        if let Err(source) = std::fs::rename(tmp, fin) {
            cleanup(&written[i..]);
            return Err(WriteError::Write {
                path: fin.clone(),
                source,
            });
        }
    }
    Ok(written.into_iter().map(|(_, f)| f).collect())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_set_is_written_whole_and_leaves_no_temporary_files() {
        let dir = tempfile::tempdir().unwrap();
        let out = dir.path().join("new");
        let paths = write_set_atomic(&out, &[("a.csv", b"1\n"), ("b.csv", b"2\n")]).unwrap();
        assert_eq!(paths, vec![out.join("a.csv"), out.join("b.csv")]);
        assert_eq!(std::fs::read(out.join("b.csv")).unwrap(), b"2\n");
        assert_eq!(std::fs::read_dir(&out).unwrap().count(), 2);
        write_atomic(&out.join("a.csv"), b"3\n").unwrap();
        assert_eq!(std::fs::read(out.join("a.csv")).unwrap(), b"3\n");
        assert_eq!(std::fs::read_dir(&out).unwrap().count(), 2);
    }

    #[test]
    fn output_targets_resolve_links_and_refuse_what_is_not_a_file() {
        let dir = tempfile::tempdir().unwrap();
        let new = dir.path().join("new.csv");
        assert_eq!(output_target(&new).unwrap(), Target::File(new.clone()));
        assert_eq!(
            output_target(Path::new("/dev/stdout")).unwrap(),
            Target::Stdout
        );
        std::fs::write(&new, b"x").unwrap();
        let link = dir.path().join("link.csv");
        std::os::unix::fs::symlink(&new, &link).unwrap();
        let real = std::fs::canonicalize(&new).unwrap();
        assert_eq!(output_target(&link).unwrap(), Target::File(real));
        let e = output_target(dir.path()).unwrap_err().to_string();
        assert!(
            e.ends_with("it exists and is a directory, not a regular file"),
            "{e}"
        );
        let e = write_set_atomic(dir.path(), &[("a.csv", b"1"), ("link.csv", b"2")])
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("link.csv: it exists and is a symbolic link"),
            "{e}"
        );
        assert!(!dir.path().join("a.csv").exists());
    }

    #[test]
    fn a_failed_set_keeps_what_was_there() {
        let dir = tempfile::tempdir().unwrap();
        std::fs::write(dir.path().join("a.csv"), b"old").unwrap();
        // A directory where the second file should go makes its rename fail... and its write, since
        // the temporary name is free but the final name is a non-empty directory.
        std::fs::create_dir(dir.path().join("b.csv")).unwrap();
        std::fs::write(dir.path().join("b.csv").join("x"), b"").unwrap();
        let e = write_set_atomic(dir.path(), &[("b.csv", b"new"), ("a.csv", b"new")]).unwrap_err();
        assert!(e.to_string().starts_with("cannot write "), "{e}");
        assert_eq!(std::fs::read(dir.path().join("a.csv")).unwrap(), b"old");
        let names: Vec<_> = std::fs::read_dir(dir.path())
            .unwrap()
            .map(|e| e.unwrap().file_name().into_string().unwrap())
            .collect();
        assert!(names.iter().all(|n| !n.contains(".tmp-")), "{names:?}");
    }
}
