//! HDF5-based files over the pure-Rust `hdf5-pure` crate: MATLAB v7.3 MAT-files (HDF5
//! behind a 512-byte userblock, MATLAB_class attributes, column-major storage) and plain
//! HDF5 (numpy/h5py conventions, SHARPy linear systems).
//!
//! The whole file is walked into the [`Value`] tree when it is opened.

use std::collections::HashMap;
use std::panic::{catch_unwind, AssertUnwindSafe};
use std::path::Path;

use hdf5_pure::{AttrValue, Dataset, Datatype, File, Group, Object, ReferenceType};

use super::mat5::{big_int, complex_value, OBJECT_ADVICE};
use super::source::{ImportError, Matrix, Value};

/// Deepest nesting of groups/cells accepted.
const MAX_DEPTH: usize = 64;

/// MATLAB's builtin (non-object) classes in `MATLAB_class`.
const NUMERIC: [&str; 11] = [
    "double", "single", "int8", "uint8", "int16", "uint16", "int32", "uint32", "int64", "uint64",
    "logical",
];

/// Reads the whole tree; `mat` selects the MATLAB v7.3 conventions.
pub fn read(file: &Path, bytes: Vec<u8>, mat: bool) -> Result<Vec<(String, Value)>, ImportError> {
    // hdf5-pure checks its inputs; the catch is a last line of defence so that a
    // corrupt file can never take the program down.
    match catch_unwind(AssertUnwindSafe(|| read_inner(file, bytes, mat))) {
        Ok(r) => r,
        Err(_) => Err(ImportError::new(
            file,
            None,
            "corrupt HDF5 file (the HDF5 reader failed on it)",
        )),
    }
}

fn read_inner(file: &Path, bytes: Vec<u8>, mat: bool) -> Result<Vec<(String, Value)>, ImportError> {
    let h5 = File::from_bytes(bytes).map_err(|e| {
        ImportError::new(file, None, format!("corrupt or truncated HDF5 file: {e}"))
    })?;
    let w = Walker {
        file,
        mat,
        sep: if mat { "." } else { "/" },
    };
    let root = h5.root();
    let mut out = Vec::new();
    for (name, member) in w
        .members(&root, "")
        .map_err(|p| ImportError::new(file, None, p))?
    {
        if mat && (name == "#refs#" || name == "#subsystem#") {
            continue;
        }
        let v = w.member(member, &name, 0)?;
        out.push((name, v));
    }
    Ok(out)
}

enum Member {
    Group(Group),
    Dataset(Dataset),
}

struct Walker<'a> {
    file: &'a Path,
    mat: bool,
    sep: &'static str,
}

type R<T> = Result<T, ImportError>;

fn attr_str(attrs: &HashMap<String, AttrValue>, key: &str) -> Option<String> {
    attrs
        .get(key)
        .and_then(|a| a.as_str())
        .map(|s| s.trim_end_matches('\0').to_string())
}

fn attr_present(attrs: &HashMap<String, AttrValue>, key: &str) -> bool {
    attrs.contains_key(key)
}

fn attr_u64(attrs: &HashMap<String, AttrValue>, key: &str) -> Option<u64> {
    let a = attrs.get(key)?;
    a.as_u64().or_else(|| {
        a.as_f64()
            .filter(|f| *f >= 0.0 && f.fract() == 0.0)
            .map(|f| f as u64)
    })
}

fn shape_text(d: &[usize]) -> String {
    d.iter()
        .map(|x| x.to_string())
        .collect::<Vec<_>>()
        .join("x")
}

fn complex_fields(dt: &Datatype) -> bool {
    if let Datatype::Compound { members, .. } = dt {
        let names: Vec<&str> = members.iter().map(|m| m.name.as_str()).collect();
        names.len() == 2 && (names == ["real", "imag"] || names == ["r", "i"])
    } else {
        false
    }
}

fn is_reference(dt: &Datatype) -> bool {
    matches!(
        dt,
        Datatype::Reference {
            ref_type: ReferenceType::Object,
            ..
        }
    )
}

fn is_string(dt: &Datatype) -> bool {
    matches!(
        dt,
        Datatype::String { .. }
            | Datatype::VariableLength {
                is_string: true,
                ..
            }
    )
}

impl Walker<'_> {
    /// `rows * cols`, or an error naming the shape when the product overflows (a crafted shape).
    fn count(&self, path: &str, rows: usize, cols: usize) -> Result<usize, ImportError> {
        rows.checked_mul(cols)
            .ok_or_else(|| self.err(path, format!("shape {rows}x{cols} overflows")))
    }

    fn err(&self, path: &str, problem: impl Into<String>) -> ImportError {
        ImportError::new(
            self.file,
            if path.is_empty() { None } else { Some(path) },
            problem,
        )
    }

    fn h5err(&self, path: &str) -> impl Fn(hdf5_pure::Error) -> ImportError + '_ {
        let path = path.to_string();
        move |e| self.err(&path, format!("corrupt or unreadable HDF5 object: {e}"))
    }

    fn join(&self, parent: &str, name: &str) -> String {
        if parent.is_empty() {
            name.to_string()
        } else {
            format!("{parent}{}{name}", self.sep)
        }
    }

    /// The members of a group, sorted by name (HDF5's name index order, which h5py and
    /// MATLAB list too).
    fn members(&self, g: &Group, path: &str) -> Result<Vec<(String, Member)>, String> {
        let bad = |e: hdf5_pure::Error| {
            format!(
                "{}corrupt or unreadable HDF5 group: {e}",
                if path.is_empty() {
                    String::new()
                } else {
                    format!("{path}: ")
                }
            )
        };
        let mut out: Vec<(String, Member)> = Vec::new();
        for (n, sub) in g.iter_groups().map_err(bad)? {
            out.push((n, Member::Group(sub)));
        }
        for (n, ds) in g.iter_datasets().map_err(bad)? {
            out.push((n, Member::Dataset(ds)));
        }
        out.sort_by(|a, b| a.0.cmp(&b.0));
        Ok(out)
    }

    fn member(&self, m: Member, path: &str, depth: usize) -> R<Value> {
        if depth > MAX_DEPTH {
            return Err(self.err(path, format!("nested deeper than {MAX_DEPTH} levels")));
        }
        match (m, self.mat) {
            (Member::Group(g), true) => self.mat_group(&g, path, depth),
            (Member::Dataset(d), true) => self.mat_dataset(&d, path, depth),
            (Member::Group(g), false) => {
                let mut fields = Vec::new();
                for (n, sub) in self.members(&g, path).map_err(|p| self.err(path, p))? {
                    let p = self.join(path, &n);
                    fields.push((n, self.member(sub, &p, depth + 1)?));
                }
                Ok(Value::Struct(fields))
            }
            (Member::Dataset(d), false) => self.plain_dataset(&d, path),
        }
    }

    fn object(&self, o: Object, path: &str, depth: usize) -> R<Value> {
        match o {
            Object::Group(g) => self.member(Member::Group(g), path, depth),
            Object::Dataset(d) => self.member(Member::Dataset(*d), path, depth),
            _ => Err(self.err(
                path,
                "reference to an object that is neither a group nor a dataset",
            )),
        }
    }

    // ------------------------------------------------------------------ plain HDF5

    fn plain_dataset(&self, d: &Dataset, path: &str) -> R<Value> {
        let e = self.h5err(path);
        let shape: Vec<usize> = d
            .shape()
            .map_err(&e)?
            .into_iter()
            .map(|x| x as usize)
            .collect();
        let dt = d.datatype().map_err(&e)?;
        if is_string(&dt) {
            let s = d.read_string().map_err(&e)?;
            let s: Vec<String> = s
                .into_iter()
                .map(|x| x.trim_end_matches('\0').to_string())
                .collect();
            return Ok(match shape.len() {
                0 => Value::Text(s.into_iter().next().unwrap_or_default()),
                1 if shape[0] == 1 => Value::Text(s.into_iter().next().unwrap_or_default()),
                1 => Value::Cell {
                    rows: s.len(),
                    cols: 1,
                    items: s.into_iter().map(Value::Text).collect(),
                },
                2 => {
                    let (r, c) = (shape[0], shape[1]);
                    if s.len() != r * c {
                        return Err(self.err(path, "string dataset size does not match its shape"));
                    }
                    let items = (0..c)
                        .flat_map(|j| (0..r).map(move |i| (i, j)))
                        .map(|(i, j)| Value::Text(s[i * c + j].clone()))
                        .collect();
                    Value::Cell {
                        rows: r,
                        cols: c,
                        items,
                    }
                }
                _ => Value::Unsupported {
                    what: format!("string array {}", shape_text(&shape)),
                    reason: "N-d arrays are not supported".into(),
                },
            });
        }
        let (rows, cols) = match shape.len() {
            0 => (1, 1),
            1 => (shape[0], 1),
            2 => (shape[0], shape[1]),
            _ => {
                return Ok(Value::Unsupported {
                    what: format!("{} array", shape_text(&shape)),
                    reason: "N-d arrays are not supported: only 2-D matrices".into(),
                })
            }
        };
        let st = format!("{rows}x{cols}");
        if complex_fields(&dt) {
            return Ok(complex_value("double", &st));
        }
        let n = self.count(path, rows, cols)?;
        match self.numbers(d, &dt, n, path)? {
            Some(data) => Ok(Value::Matrix(Matrix { rows, cols, data })),
            None => Ok(big_int(&st)),
        }
    }

    /// All elements as f64 exactly, in storage order; `None` for 64-bit integers beyond 2^53.
    fn numbers(
        &self,
        d: &Dataset,
        dt: &Datatype,
        expected: usize,
        path: &str,
    ) -> R<Option<Vec<f64>>> {
        let e = self.h5err(path);
        let base = match dt {
            Datatype::Enumeration { base_type, .. } => base_type.as_ref(),
            other => other,
        };
        const LIM: u64 = 1 << 53;
        let data: Vec<f64> = match base {
            Datatype::FloatingPoint { .. } => d.read_f64().map_err(&e)?,
            Datatype::FixedPoint { size, layout, .. } => {
                if *size >= 8 && layout.signed {
                    let v = d.read_i64().map_err(&e)?;
                    if v.iter().any(|x| x.unsigned_abs() > LIM) {
                        return Ok(None);
                    }
                    v.into_iter().map(|x| x as f64).collect()
                } else if *size >= 8 {
                    let v = d.read_u64().map_err(&e)?;
                    if v.iter().any(|&x| x > LIM) {
                        return Ok(None);
                    }
                    v.into_iter().map(|x| x as f64).collect()
                } else {
                    d.read_i64()
                        .map_err(&e)?
                        .into_iter()
                        .map(|x| x as f64)
                        .collect()
                }
            }
            Datatype::BitField { .. } => d
                .read_u64()
                .map_err(&e)?
                .into_iter()
                .map(|x| x as f64)
                .collect(),
            other => {
                return Err(self.err(
                    path,
                    format!("unsupported HDF5 datatype {other:?}")
                        .chars()
                        .take(200)
                        .collect::<String>(),
                ));
            }
        };
        if data.len() != expected {
            return Err(self.err(
                path,
                format!("{} values where the shape needs {expected}", data.len()),
            ));
        }
        Ok(Some(data))
    }

    // ------------------------------------------------------------------- MAT v7.3

    fn mat_group(&self, g: &Group, path: &str, depth: usize) -> R<Value> {
        let attrs = g.attrs().map_err(self.h5err(path))?;
        let class = attr_str(&attrs, "MATLAB_class").unwrap_or_else(|| "struct".into());
        if attr_present(&attrs, "MATLAB_sparse") {
            return self.mat_sparse(g, &attrs, &class, path);
        }
        if class != "struct" || attr_present(&attrs, "MATLAB_object_decode") {
            return Ok(object_value(&class));
        }
        let mut members = self.members(g, path).map_err(|p| self.err(path, p))?;
        // MATLAB_fields gives the field order
        if let Some(order) = attrs.get("MATLAB_fields").and_then(|a| a.as_strings()) {
            let pos = |n: &str| order.iter().position(|o| o == n).unwrap_or(usize::MAX);
            members.sort_by_key(|(n, _)| pos(n));
        }
        // A struct ARRAY: every field is a dataset of references without MATLAB_class.
        let mut array_dims: Option<Vec<usize>> = None;
        let mut all_refs = !members.is_empty();
        for (_, m) in &members {
            match m {
                Member::Dataset(d) => {
                    let dt = d.datatype().map_err(self.h5err(path))?;
                    let a = d.attrs().map_err(self.h5err(path))?;
                    if !is_reference(&dt) || attr_present(&a, "MATLAB_class") {
                        all_refs = false;
                    } else if array_dims.is_none() {
                        array_dims = Some(
                            d.shape()
                                .map_err(self.h5err(path))?
                                .into_iter()
                                .map(|x| x as usize)
                                .collect(),
                        );
                    }
                }
                Member::Group(_) => all_refs = false,
            }
        }
        if all_refs {
            let dims = array_dims.unwrap_or_default();
            let (rows, cols) = match dims.len() {
                2 => (dims[1], dims[0]),
                1 => (dims[0], 1),
                _ => (1, 1),
            };
            // One list per element, before any is filled: bounded, so a crafted shape cannot
            // allocate beyond what a real struct array holds.
            let n = self.count(path, rows, cols)?;
            if n > 1 << 20 {
                return Err(self.err(path, format!("struct array {rows}x{cols} too large")));
            }
            let mut items: Vec<Vec<(String, Value)>> = (0..n).map(|_| Vec::new()).collect();
            for (name, m) in members {
                let Member::Dataset(d) = m else {
                    unreachable!()
                };
                let objs = d.dereference().map_err(self.h5err(path))?;
                if objs.len() != n {
                    return Err(self.err(path, "struct array fields of different sizes"));
                }
                for (k, o) in objs.into_iter().enumerate() {
                    let p = format!("{path}({}).{name}", k + 1);
                    items[k].push((name.clone(), self.object(o, &p, depth + 1)?));
                }
            }
            return Ok(Value::Cell {
                rows,
                cols,
                items: items.into_iter().map(Value::Struct).collect(),
            });
        }
        let mut fields = Vec::new();
        for (n, m) in members {
            let p = self.join(path, &n);
            fields.push((n, self.member(m, &p, depth + 1)?));
        }
        Ok(Value::Struct(fields))
    }

    fn mat_sparse(
        &self,
        g: &Group,
        attrs: &HashMap<String, AttrValue>,
        class: &str,
        path: &str,
    ) -> R<Value> {
        let e = self.h5err(path);
        let rows = attr_u64(attrs, "MATLAB_sparse")
            .ok_or_else(|| self.err(path, "MATLAB_sparse attribute is not a row count"))?
            as usize;
        let read_u = |name: &str| -> R<Option<Vec<u64>>> {
            match g.dataset(name) {
                Ok(d) => Ok(Some(d.read_u64().map_err(&e)?)),
                Err(_) => Ok(None),
            }
        };
        let jc = read_u("jc")?.ok_or_else(|| self.err(path, "sparse matrix without 'jc'"))?;
        let cols = jc.len().saturating_sub(1);
        let ir = read_u("ir")?.unwrap_or_default();
        let st = format!("{rows}x{cols}");
        let data: Vec<f64> = match g.dataset("data") {
            Ok(d) => {
                let dt = d.datatype().map_err(&e)?;
                if complex_fields(&dt) {
                    return Ok(complex_value(&format!("sparse {class}"), &st));
                }
                let n = d
                    .shape()
                    .map_err(&e)?
                    .iter()
                    .try_fold(1usize, |n, &k| n.checked_mul(usize::try_from(k).ok()?))
                    .ok_or_else(|| self.err(path, "sparse data shape overflows"))?;
                match self.numbers(&d, &dt, n, path)? {
                    Some(v) => v,
                    None => return Ok(big_int(&st)),
                }
            }
            Err(_) => Vec::new(),
        };
        let n = rows
            .checked_mul(cols)
            .filter(|&n| n <= 1 << 26)
            .ok_or_else(|| self.err(path, format!("sparse {st} too large to make dense")))?;
        let mut dense = vec![0.0; n];
        for c in 0..cols {
            let (a, b) = (jc[c] as usize, jc[c + 1] as usize);
            if b < a || b > ir.len() || b > data.len() {
                return Err(self.err(
                    path,
                    "corrupt sparse matrix (column pointers beyond the data)",
                ));
            }
            for k in a..b {
                let r = ir[k] as usize;
                if r >= rows {
                    return Err(self.err(path, format!("sparse row index {r} beyond {rows} rows")));
                }
                dense[r * cols + c] += data[k];
            }
        }
        Ok(Value::Matrix(Matrix {
            rows,
            cols,
            data: dense,
        }))
    }

    fn mat_dataset(&self, d: &Dataset, path: &str, depth: usize) -> R<Value> {
        let e = self.h5err(path);
        let attrs = d.attrs().map_err(&e)?;
        let class = attr_str(&attrs, "MATLAB_class").unwrap_or_else(|| "double".into());
        if attr_present(&attrs, "MATLAB_object_decode") {
            return Ok(object_value(&class));
        }
        let shape: Vec<usize> = d
            .shape()
            .map_err(&e)?
            .into_iter()
            .map(|x| x as usize)
            .collect();
        if attr_u64(&attrs, "MATLAB_empty").unwrap_or(0) != 0 {
            let dims: Vec<u64> = d.read_u64().unwrap_or_default();
            let (rows, cols) = match dims.as_slice() {
                [r, c] => (*r as usize, *c as usize),
                _ => (0, 0),
            };
            return Ok(match class.as_str() {
                "char" => Value::Text(String::new()),
                "cell" => Value::Cell {
                    rows,
                    cols,
                    items: vec![],
                },
                "struct" => Value::Struct(vec![]),
                _ => Value::Matrix(Matrix {
                    rows,
                    cols,
                    data: vec![],
                }),
            });
        }
        // MATLAB writes column-major: HDF5 shape (c, r) is MATLAB r x c.
        let (rows, cols) = match shape.len() {
            0 => (1, 1),
            1 => (1, shape[0]),
            2 => (shape[1], shape[0]),
            _ => {
                let mut m = shape.clone();
                m.reverse();
                return Ok(Value::Unsupported {
                    what: format!("{class} {} array", shape_text(&m)),
                    reason: "N-d arrays are not supported: only 2-D matrices".into(),
                });
            }
        };
        let st = format!("{rows}x{cols}");
        let n = self.count(path, rows, cols)?;
        match class.as_str() {
            "char" => {
                let u = d.read_u16().map_err(&e)?;
                if u.len() != n {
                    return Err(self.err(path, "char data does not match its shape"));
                }
                let lines: Vec<String> = (0..rows)
                    .map(|r| {
                        char::decode_utf16((0..cols).map(|c| u[c * rows + r]))
                            .map(|c| c.unwrap_or('\u{fffd}'))
                            .collect()
                    })
                    .collect();
                Ok(Value::Text(lines.join("\n")))
            }
            "cell" => {
                let objs = d.dereference().map_err(&e)?;
                if objs.len() != n {
                    return Err(self.err(path, "cell references do not match its shape"));
                }
                let mut items = Vec::with_capacity(objs.len());
                for (k, o) in objs.into_iter().enumerate() {
                    let p = format!("{path}{{{}}}", k + 1);
                    items.push(self.object(o, &p, depth + 1)?);
                }
                Ok(Value::Cell { rows, cols, items })
            }
            "function_handle" => Ok(Value::Unsupported {
                what: "MATLAB function handle".into(),
                reason: "function handles cannot be read; save numeric matrices instead".into(),
            }),
            c if NUMERIC.contains(&c) => {
                let dt = d.datatype().map_err(&e)?;
                if complex_fields(&dt) {
                    return Ok(complex_value(c, &st));
                }
                match self.numbers(d, &dt, n, path)? {
                    Some(cm) => Ok(Value::Matrix(Matrix::from_col_major(rows, cols, &cm))),
                    None => Ok(big_int(&st)),
                }
            }
            other => Ok(object_value(other)),
        }
    }
}

fn object_value(class: &str) -> Value {
    Value::Unsupported {
        what: format!("MATLAB object of class '{class}'"),
        reason: OBJECT_ADVICE.into(),
    }
}
