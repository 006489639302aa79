//! The format-independent view of an imported file: a tree of named [`Value`]s, path
//! lookup and the one-line [`ImportError`].

use std::fmt;
use std::path::{Path, PathBuf};

/// Which kind of file [`open`] found.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Format {
    /// MATLAB Level 5 MAT-file (`save -v7` / `-v6`, scipy.io.savemat).
    MatV5,
    /// MATLAB v7.3 MAT-file: HDF5 behind a 512-byte MATLAB userblock.
    MatV73,
    /// Plain HDF5 (numpy/h5py conventions; SHARPy linear-system files).
    Hdf5,
}

impl fmt::Display for Format {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            Format::MatV5 => "MAT v5",
            Format::MatV73 => "MAT v7.3",
            Format::Hdf5 => "HDF5",
        })
    }
}

/// A real dense matrix, converted to `f64` exactly.
#[derive(Clone, Debug, PartialEq)]
pub struct Matrix {
    /// Number of rows (as MATLAB shows the matrix; numpy's first dimension for plain HDF5).
    pub rows: usize,
    /// Number of columns.
    pub cols: usize,
    /// The entries, ROW-major: entry (r, c) is `data[r * cols + c]`.
    pub data: Vec<f64>,
}

impl Matrix {
    /// Entry (r, c), 0-based. Panics when out of range, like slice indexing.
    pub fn get(&self, r: usize, c: usize) -> f64 {
        assert!(
            r < self.rows && c < self.cols,
            "Matrix::get({r}, {c}) on a {}x{} matrix",
            self.rows,
            self.cols
        );
        self.data[r * self.cols + c]
    }

    /// Builds a row-major matrix from MATLAB's column-major storage.
    pub(crate) fn from_col_major(rows: usize, cols: usize, cm: &[f64]) -> Matrix {
        debug_assert_eq!(cm.len(), rows * cols);
        let mut data = vec![0.0; rows * cols];
        for c in 0..cols {
            for r in 0..rows {
                data[r * cols + c] = cm[c * rows + r];
            }
        }
        Matrix { rows, cols, data }
    }
}

/// One node of the variable tree.
#[derive(Clone, Debug)]
pub enum Value {
    /// Any real numeric class or logical, converted to `f64` exactly.
    Matrix(Matrix),
    /// MATLAB char arrays (rows joined with `\n`), HDF5 string datasets.
    Text(String),
    /// A 1x1 struct or an HDF5 group; fields in file order.
    Struct(Vec<(String, Value)>),
    /// A cell array (items in MATLAB column-major order); a struct ARRAY is given as a
    /// Cell of Structs; an HDF5 array of strings as an n x 1 Cell of Texts.
    Cell {
        /// Rows of the cell array.
        rows: usize,
        /// Columns of the cell array.
        cols: usize,
        /// The items, column-major (MATLAB's linear index order).
        items: Vec<Value>,
    },
    /// Something this reader cannot convert: complex matrices, MATLAB objects, function
    /// handles, N-d arrays.
    Unsupported {
        /// What it is, e.g. "MATLAB object of class 'ss'", "complex double 3x3".
        what: String,
        /// Why it cannot be read and what to do instead.
        reason: String,
    },
}

impl Value {
    /// A short description for listings and error messages, e.g. "double 104x8",
    /// "struct (6 fields)", "char 'abc'", "cell 1x3".
    pub fn kind(&self) -> String {
        match self {
            Value::Matrix(m) => format!("double {}x{}", m.rows, m.cols),
            Value::Text(s) => {
                let mut short: String = s.chars().take(40).collect();
                if short.chars().count() < s.chars().count() {
                    short.push_str("...");
                }
                format!("char '{}'", short.replace(['\n', '\r'], " "))
            }
            Value::Struct(f) => format!(
                "struct ({} field{})",
                f.len(),
                if f.len() == 1 { "" } else { "s" }
            ),
            Value::Cell { rows, cols, .. } => format!("cell {rows}x{cols}"),
            Value::Unsupported { what, reason } => format!("{what} (unsupported: {reason})"),
        }
    }
}

/// An opened file: its format and its top-level variables in file order.
pub struct Source {
    /// The file as given to [`open`].
    pub file: PathBuf,
    /// What [`open`] found it to be.
    pub format: Format,
    /// The top-level variables (MAT) or root members (HDF5); MATLAB's internal
    /// `#refs#`, `#subsystem#` and `__function_workspace__` are left out.
    pub root: Vec<(String, Value)>,
}

/// One line of [`Source::entries`]: a node's path and kind.
#[derive(Clone, Debug, PartialEq)]
pub struct Entry {
    /// The path, accepted by [`Source::lookup`] (e.g. `sys.InputName{2}`, `ss/A`).
    pub path: String,
    /// What it is, e.g. "double 104x104", "struct (6 fields)", "cell 1x3".
    pub kind: String,
}

/// Why a file or a variable could not be read. Displays as ONE line:
/// `{file}: {path}: {problem}` or `{file}: {problem}`.
#[derive(Debug, Clone)]
pub struct ImportError {
    /// The file concerned.
    pub file: PathBuf,
    /// The variable path inside it, when the problem is about one variable.
    pub path: Option<String>,
    /// What is wrong (one line).
    pub problem: String,
}

impl ImportError {
    pub(crate) fn new(file: &Path, path: Option<&str>, problem: impl Into<String>) -> ImportError {
        let problem: String = problem.into();
        ImportError {
            file: file.to_path_buf(),
            // A crafted file's variable names can hold any bytes: escape the control characters
            // and cut the name, so that the message stays one readable line.
            path: path.map(|p| {
                crate::format::clip(&p.chars().flat_map(char::escape_default).collect::<String>())
            }),
            problem: problem.replace(['\n', '\r'], " "),
        }
    }
}

impl fmt::Display for ImportError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match &self.path {
            Some(p) => write!(f, "{}: {}: {}", self.file.display(), p, self.problem),
            None => write!(f, "{}: {}", self.file.display(), self.problem),
        }
    }
}

impl std::error::Error for ImportError {}

/// The HDF5 format signature.
pub(crate) const HDF5_SIGNATURE: &[u8; 8] = b"\x89HDF\r\n\x1a\n";

/// Offset of the HDF5 signature: 0, 512, 1024, 2048, ... (the userblock sizes HDF5 allows).
fn hdf5_signature_at(bytes: &[u8]) -> Option<usize> {
    let mut off = 0usize;
    loop {
        if bytes.len() < off.checked_add(8)? {
            return None;
        }
        if &bytes[off..off + 8] == HDF5_SIGNATURE {
            return Some(off);
        }
        off = if off == 0 { 512 } else { off.checked_mul(2)? };
    }
}

/// Opens a MAT v5, MAT v7.3 or plain HDF5 file and reads its whole variable tree.
pub fn open(file: &Path) -> Result<Source, ImportError> {
    let bytes = std::fs::read(file)
        .map_err(|e| ImportError::new(file, None, format!("cannot read: {e}")))?;
    let is_mat_ext = file
        .extension()
        .and_then(|e| e.to_str())
        .is_some_and(|e| e.eq_ignore_ascii_case("mat"));
    let mat73_text = bytes.starts_with(b"MATLAB 7.3 MAT-file");
    if let Some(off) = hdf5_signature_at(&bytes) {
        if mat73_text && off >= 512 {
            let root = super::h5::read(file, bytes, true)?;
            return Ok(Source {
                file: file.to_path_buf(),
                format: Format::MatV73,
                root,
            });
        }
        if is_mat_ext {
            return Err(ImportError::new(
                file,
                None,
                "is an HDF5 file but not a MAT-file (no MATLAB 7.3 header); rename it .h5 to read it as plain HDF5",
            ));
        }
        let root = super::h5::read(file, bytes, false)?;
        return Ok(Source {
            file: file.to_path_buf(),
            format: Format::Hdf5,
            root,
        });
    }
    if mat73_text {
        return Err(ImportError::new(
            file,
            None,
            "has a MATLAB 7.3 header but no HDF5 data after it (truncated or corrupt file)",
        ));
    }
    if super::mat5::is_mat5(&bytes) {
        let root = super::mat5::read(file, &bytes)?;
        return Ok(Source {
            file: file.to_path_buf(),
            format: Format::MatV5,
            root,
        });
    }
    Err(ImportError::new(
        file,
        None,
        "not a MAT-file (v5 or v7.3) or HDF5 file",
    ))
}

/// One parsed path segment: a name and its trailing 1-based indices.
#[derive(Debug, PartialEq)]
enum Index {
    /// `{k}`: a cell element.
    Brace(usize),
    /// `(k)`: a struct-array element.
    Paren(usize),
}

fn parse_segment(seg: &str) -> Result<(&str, Vec<Index>), String> {
    let start = seg.find(['{', '(']).unwrap_or(seg.len());
    let name = &seg[..start];
    let mut rest = &seg[start..];
    let mut idx = Vec::new();
    while !rest.is_empty() {
        let (open, close) = if rest.starts_with('{') {
            ('{', '}')
        } else {
            ('(', ')')
        };
        if !rest.starts_with(open) {
            return Err(format!("bad path segment '{seg}'"));
        }
        let end = rest
            .find(close)
            .ok_or_else(|| format!("bad path segment '{seg}': missing '{close}'"))?;
        let k: usize = rest[1..end].trim().parse().map_err(|_| {
            format!(
                "bad index '{}' in '{seg}' (1-based integer expected)",
                &rest[1..end]
            )
        })?;
        if k == 0 {
            return Err(format!("index 0 in '{seg}': MATLAB indices start at 1"));
        }
        idx.push(if open == '{' {
            Index::Brace(k)
        } else {
            Index::Paren(k)
        });
        rest = &rest[end + 1..];
    }
    Ok((name, idx))
}

fn list_names(fields: &[(String, Value)]) -> String {
    const MAX: usize = 12;
    let mut s: Vec<&str> = fields.iter().take(MAX).map(|(n, _)| n.as_str()).collect();
    if fields.len() > MAX {
        s.push("...");
    }
    if s.is_empty() {
        "none".to_string()
    } else {
        s.join(", ")
    }
}

impl Source {
    fn err(&self, path: &str, problem: impl Into<String>) -> ImportError {
        ImportError::new(&self.file, Some(path), problem)
    }

    /// Resolves a path such as `state_space_system.A`, `/ss/A`, `sys.InputName{2}` or
    /// `modes(3).freq` (segments separated by `.` or `/`; `{k}` cell element, `(k)`
    /// struct-array element, both 1-based).
    pub fn lookup(&self, var: &str) -> Result<&Value, ImportError> {
        let trimmed = var.trim();
        let body = trimmed.strip_prefix('/').unwrap_or(trimmed);
        if body.is_empty() {
            return Err(self.err(var, "empty variable path"));
        }
        let mut cur: Option<&Value> = None;
        let mut here = String::new();
        for seg in body.split(['.', '/']) {
            let (name, idx) = parse_segment(seg).map_err(|p| self.err(var, p))?;
            if !name.is_empty() {
                let fields: &[(String, Value)] = match cur {
                    None => &self.root,
                    Some(Value::Struct(f)) => f,
                    Some(other) => {
                        return Err(self.err(
                            var,
                            format!(
                                "'{here}' is a {}, not a struct: it has no field '{name}'",
                                other.kind()
                            ),
                        ))
                    }
                };
                cur = match fields.iter().find(|(n, _)| n == name) {
                    Some((_, v)) => Some(v),
                    None => {
                        let within = if here.is_empty() {
                            "the file (variables: ".to_string()
                        } else {
                            format!("'{here}' (fields: ")
                        };
                        return Err(self.err(
                            var,
                            format!("no variable '{name}' in {within}{})", list_names(fields)),
                        ));
                    }
                };
                if !here.is_empty() {
                    here.push('.');
                }
                here.push_str(name);
            } else if cur.is_none() || idx.is_empty() {
                return Err(self.err(var, format!("empty name in path segment '{seg}'")));
            }
            for ix in idx {
                let v = cur.expect("set above");
                cur = Some(match (ix, v) {
                    (Index::Brace(k), Value::Cell { rows, cols, items })
                    | (Index::Paren(k), Value::Cell { rows, cols, items }) => {
                        let item = items.get(k - 1).ok_or_else(|| {
                            self.err(
                                var,
                                format!(
                                    "index {k} is out of range: '{here}' is a cell {rows}x{cols}"
                                ),
                            )
                        })?;
                        here.push_str(&format!("{{{k}}}"));
                        item
                    }
                    (Index::Paren(1), s @ Value::Struct(_)) => s,
                    (_, other) => {
                        return Err(self.err(
                            var,
                            format!("'{here}' is a {}, it cannot be indexed", other.kind()),
                        ))
                    }
                });
            }
        }
        Ok(cur.expect("non-empty path"))
    }

    /// The real finite matrix at `var`. Refuses unsupported values (with their reason),
    /// non-matrix kinds and any non-finite entry ("entry (i, j) is NaN", 1-based).
    pub fn matrix(&self, var: &str) -> Result<&Matrix, ImportError> {
        match self.lookup(var)? {
            Value::Matrix(m) => {
                for c in 0..m.cols {
                    for r in 0..m.rows {
                        let x = m.data[r * m.cols + c];
                        if !x.is_finite() {
                            let what = if x.is_nan() {
                                "NaN"
                            } else if x > 0.0 {
                                "+Inf"
                            } else {
                                "-Inf"
                            };
                            return Err(self.err(
                                var,
                                format!(
                                    "entry ({}, {}) is {what}: only finite matrices are accepted",
                                    r + 1,
                                    c + 1
                                ),
                            ));
                        }
                    }
                }
                Ok(m)
            }
            Value::Unsupported { what, reason } => Err(self.err(var, format!("{what}: {reason}"))),
            other => Err(self.err(var, format!("is a {}, not a numeric matrix", other.kind()))),
        }
    }

    /// The finite 1x1 matrix at `var`.
    pub fn scalar(&self, var: &str) -> Result<f64, ImportError> {
        let m = self.matrix(var)?;
        if m.rows == 1 && m.cols == 1 {
            Ok(m.data[0])
        } else {
            Err(self.err(
                var,
                format!("is a double {}x{}, expected a scalar (1x1)", m.rows, m.cols),
            ))
        }
    }

    /// The text (MATLAB char array, HDF5 string) at `var`.
    pub fn text(&self, var: &str) -> Result<&str, ImportError> {
        match self.lookup(var)? {
            Value::Text(s) => Ok(s),
            Value::Unsupported { what, reason } => Err(self.err(var, format!("{what}: {reason}"))),
            other => Err(self.err(var, format!("is a {}, not text", other.kind()))),
        }
    }

    /// Every node and leaf, depth-first in file order, with its kind (for
    /// `sweep import --inspect`). MAT paths join with `.`, HDF5 paths with `/`.
    pub fn entries(&self) -> Vec<Entry> {
        let sep = if self.format == Format::Hdf5 {
            "/"
        } else {
            "."
        };
        let mut out = Vec::new();
        for (name, v) in &self.root {
            walk(name.clone(), v, sep, &mut out);
        }
        out
    }
}

fn walk(path: String, v: &Value, sep: &str, out: &mut Vec<Entry>) {
    out.push(Entry {
        path: path.clone(),
        kind: v.kind(),
    });
    match v {
        Value::Struct(fields) => {
            for (n, f) in fields {
                walk(format!("{path}{sep}{n}"), f, sep, out);
            }
        }
        Value::Cell { items, .. } => {
            for (i, it) in items.iter().enumerate() {
                walk(format!("{path}{{{}}}", i + 1), it, sep, out);
            }
        }
        _ => {}
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn m(rows: usize, cols: usize, data: Vec<f64>) -> Value {
        Value::Matrix(Matrix { rows, cols, data })
    }

    fn sample() -> Source {
        Source {
            file: PathBuf::from("f.mat"),
            format: Format::MatV5,
            root: vec![
                (
                    "sys".into(),
                    Value::Struct(vec![
                        ("A".into(), m(2, 2, vec![1.0, 2.0, 3.0, f64::NAN])),
                        ("Ts".into(), m(1, 1, vec![0.5])),
                        (
                            "names".into(),
                            Value::Cell {
                                rows: 2,
                                cols: 1,
                                items: vec![Value::Text("u".into()), Value::Text("w".into())],
                            },
                        ),
                    ]),
                ),
                (
                    "arr".into(),
                    Value::Cell {
                        rows: 1,
                        cols: 1,
                        items: vec![Value::Struct(vec![("k".into(), m(1, 1, vec![7.0]))])],
                    },
                ),
            ],
        }
    }

    #[test]
    fn import_paths_and_errors() {
        let s = sample();
        assert_eq!(s.scalar("sys.Ts").unwrap(), 0.5);
        assert_eq!(s.scalar("/sys/Ts").unwrap(), 0.5);
        assert_eq!(s.text("sys.names{2}").unwrap(), "w");
        assert_eq!(s.scalar("arr(1).k").unwrap(), 7.0);
        let e = s.matrix("sys.A").unwrap_err().to_string();
        assert_eq!(
            e,
            "f.mat: sys.A: entry (2, 2) is NaN: only finite matrices are accepted"
        );
        let e = s.matrix("sys.B").unwrap_err().to_string();
        assert!(
            e.contains("no variable 'B' in 'sys' (fields: A, Ts, names)"),
            "{e}"
        );
        let e = s.matrix("nope").unwrap_err().to_string();
        assert!(
            e.contains("no variable 'nope' in the file (variables: sys, arr)"),
            "{e}"
        );
        assert!(s
            .text("sys.names{3}")
            .unwrap_err()
            .to_string()
            .contains("out of range"));
        assert!(s
            .scalar("sys.Ts{0}")
            .unwrap_err()
            .to_string()
            .contains("start at 1"));
        assert!(s
            .matrix("sys")
            .unwrap_err()
            .to_string()
            .contains("struct (3 fields), not a numeric matrix"));
        let kinds: Vec<String> = s
            .entries()
            .into_iter()
            .map(|e| format!("{} {}", e.path, e.kind))
            .collect();
        assert_eq!(kinds[0], "sys struct (3 fields)");
        assert_eq!(kinds[4], "sys.names{1} char 'u'");
    }

    #[test]
    fn import_error_is_one_line() {
        let e = ImportError::new(Path::new("x.h5"), None, "two\nlines");
        assert_eq!(e.to_string(), "x.h5: two lines");
    }
}
