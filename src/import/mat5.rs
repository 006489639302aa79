//! Reader for MATLAB Level 5 MAT-files (MathWorks "MAT-File Format", matfile_format.pdf):
//! a 128-byte header, then tagged data elements; `miCOMPRESSED` elements are zlib streams
//! holding further elements; each variable is an `miMATRIX` element.
//!
//! Every length is checked against the buffer: a truncated or corrupt file gives an
//! [`ImportError`], never a panic.

use std::io::Read;
use std::path::Path;

use super::source::{ImportError, Matrix, Value};

// Data types (Table 1-1 of the format document).
const MI_INT8: u32 = 1;
const MI_UINT8: u32 = 2;
const MI_INT16: u32 = 3;
const MI_UINT16: u32 = 4;
const MI_INT32: u32 = 5;
const MI_UINT32: u32 = 6;
const MI_SINGLE: u32 = 7;
const MI_DOUBLE: u32 = 9;
const MI_INT64: u32 = 12;
const MI_UINT64: u32 = 13;
const MI_MATRIX: u32 = 14;
const MI_COMPRESSED: u32 = 15;
const MI_UTF8: u32 = 16;
const MI_UTF16: u32 = 17;
const MI_UTF32: u32 = 18;

// Array classes (Table 1-3).
const MX_CELL: u8 = 1;
const MX_STRUCT: u8 = 2;
const MX_OBJECT: u8 = 3;
const MX_CHAR: u8 = 4;
const MX_SPARSE: u8 = 5;
const MX_DOUBLE: u8 = 6;
const MX_UINT64: u8 = 15;
const MX_FUNCTION: u8 = 16;
const MX_OPAQUE: u8 = 17;

const FLAG_COMPLEX: u32 = 0x0800;
const FLAG_LOGICAL: u32 = 0x0200;

/// Deepest nesting of cells/structs accepted (guards the stack against corrupt files).
const MAX_DEPTH: usize = 64;
/// Largest decompressed variable accepted (guards memory against zip bombs).
const MAX_INFLATED: u64 = 1 << 32;
/// Most elements of a struct array without fields, which take no bytes in the file and so are
/// not bounded by its length.
const MAX_EMPTY_STRUCTS: usize = 1 << 20;

/// The advice given for MATLAB objects (ss, tf, ...), shared with the v7.3 reader.
pub(crate) const OBJECT_ADVICE: &str = "MATLAB ss/tf objects cannot be read; in MATLAB save the matrices instead: [A,B,C,D] = ssdata(sys); save(f, 'A','B','C','D') or s = struct(sys)";

/// Whether `bytes` start with a Level 5 MAT-file header (version 0x0100, endian
/// indicator "IM" or "MI" at bytes 124..128).
pub fn is_mat5(bytes: &[u8]) -> bool {
    if bytes.len() < 128 {
        return false;
    }
    match &bytes[126..128] {
        b"IM" => bytes[124..126] == [0x00, 0x01],
        b"MI" => bytes[124..126] == [0x01, 0x00],
        _ => false,
    }
}

/// Reads every variable of a Level 5 MAT-file (in file order).
pub fn read(file: &Path, bytes: &[u8]) -> Result<Vec<(String, Value)>, ImportError> {
    if !is_mat5(bytes) {
        return Err(ImportError::new(
            file,
            None,
            "not a MAT-file (v5 or v7.3) or HDF5 file",
        ));
    }
    let r = Reader {
        big: &bytes[126..128] == b"MI",
    };
    let mut out = Vec::new();
    let mut pos = 128usize;
    let mut index = 0usize;
    while pos < bytes.len() {
        if bytes.len() - pos < 8 && bytes[pos..].iter().all(|&b| b == 0) {
            break; // trailing alignment padding
        }
        index += 1;
        let start = pos;
        let at = |p: String| {
            ImportError::new(
                file,
                None,
                format!("variable #{index} at byte {start}: {p}"),
            )
        };
        let (ty, data, next) = r.element(bytes, pos, true).map_err(at)?;
        pos = next;
        let inflated;
        let body: &[u8] = match ty {
            MI_COMPRESSED => {
                inflated = inflate(data).map_err(at)?;
                let (ty2, d2, _) = r.element(&inflated, 0, false).map_err(at)?;
                if ty2 != MI_MATRIX {
                    return Err(at(format!(
                        "compressed element holds data type {ty2}, not miMATRIX"
                    )));
                }
                d2
            }
            MI_MATRIX => data,
            other => {
                return Err(at(format!(
                    "unexpected top-level data type {other} (miMATRIX expected)"
                )))
            }
        };
        let name = r.matrix_name(body).unwrap_or_default();
        let label = if name.is_empty() {
            format!("variable #{index}")
        } else {
            name.clone()
        };
        let value = r.matrix(body, 0).map_err(|p| {
            ImportError::new(
                file,
                Some(&label),
                format!("corrupt or truncated MAT-file: {p}"),
            )
        })?;
        // MATLAB's subsystem data (`__function_workspace__`, an unnamed uint8 matrix)
        if name.is_empty() || name == "__function_workspace__" {
            continue;
        }
        out.push((name, value));
    }
    Ok(out)
}

fn inflate(data: &[u8]) -> Result<Vec<u8>, String> {
    let mut out = Vec::new();
    let mut dec = flate2::read::ZlibDecoder::new(data).take(MAX_INFLATED);
    match dec.read_to_end(&mut out) {
        Ok(_) => Ok(out),
        // A stream cut short still yields what it held; the element parser then
        // checks its lengths against it.
        Err(e) if !out.is_empty() => {
            let _ = e;
            Ok(out)
        }
        Err(e) => Err(format!("corrupt compressed data: {e}")),
    }
}

struct Reader {
    big: bool,
}

fn need(buf: &[u8], start: usize, len: usize) -> Result<&[u8], String> {
    let end = start.checked_add(len).ok_or("length overflow")?;
    buf.get(start..end)
        .ok_or_else(|| format!("truncated: needs bytes {start}..{end} of {}", buf.len()))
}

fn dims_text(d: &[usize]) -> String {
    d.iter()
        .map(|x| x.to_string())
        .collect::<Vec<_>>()
        .join("x")
}

impl Reader {
    fn u32_at(&self, buf: &[u8], at: usize) -> Result<u32, String> {
        let b: [u8; 4] = need(buf, at, 4)?.try_into().expect("4 bytes");
        Ok(if self.big {
            u32::from_be_bytes(b)
        } else {
            u32::from_le_bytes(b)
        })
    }

    /// One data element at `pos`: (type, data, position of the next element).
    fn element<'a>(
        &self,
        buf: &'a [u8],
        pos: usize,
        top: bool,
    ) -> Result<(u32, &'a [u8], usize), String> {
        let w0 = self.u32_at(buf, pos)?;
        if w0 >> 16 != 0 {
            // small data element: type in the low 16 bits, byte count in the high
            let (ty, n) = (w0 & 0xffff, (w0 >> 16) as usize);
            if n > 4 {
                return Err(format!("small data element claims {n} bytes"));
            }
            let data = need(buf, pos + 4, n)?;
            return Ok((ty, data, pos + 8));
        }
        let n = self.u32_at(buf, pos + 4)? as usize;
        let data = need(buf, pos + 8, n)?;
        let end = pos + 8 + n;
        // compressed top-level elements are not padded; everything else is padded to 8
        let next = if top && w0 == MI_COMPRESSED {
            end
        } else {
            end.div_ceil(8) * 8
        };
        Ok((w0, data, next))
    }

    /// The array name of an miMATRIX body (for labelling errors).
    fn matrix_name(&self, body: &[u8]) -> Option<String> {
        if body.is_empty() {
            return None;
        }
        let (_, flags, p) = self.element(body, 0, false).ok()?;
        let class = self.class_of(flags).ok()?;
        let p = if class == MX_OPAQUE {
            p
        } else {
            self.element(body, p, false).ok()?.2
        };
        let (_, name, _) = self.element(body, p, false).ok()?;
        Some(String::from_utf8_lossy(name).into_owned())
    }

    fn class_of(&self, flags: &[u8]) -> Result<u8, String> {
        if flags.len() < 8 {
            return Err("array flags shorter than 8 bytes".into());
        }
        Ok((self.u32_at(flags, 0)? & 0xff) as u8)
    }

    fn ints(&self, ty: u32, data: &[u8]) -> Result<Vec<i64>, String> {
        let v = self.numbers(ty, data)?;
        v.into_iter()
            .map(|x| match x {
                Num::F(f) if f.fract() == 0.0 && f.abs() < 9.0e15 => Ok(f as i64),
                Num::I(i) => Ok(i),
                Num::U(u) => i64::try_from(u).map_err(|_| "integer out of range".to_string()),
                _ => Err("non-integer where an integer was expected".to_string()),
            })
            .collect()
    }

    fn numbers(&self, ty: u32, d: &[u8]) -> Result<Vec<Num>, String> {
        let size = match ty {
            MI_INT8 | MI_UINT8 | MI_UTF8 => 1,
            MI_INT16 | MI_UINT16 | MI_UTF16 => 2,
            MI_INT32 | MI_UINT32 | MI_SINGLE | MI_UTF32 => 4,
            MI_DOUBLE | MI_INT64 | MI_UINT64 => 8,
            other => return Err(format!("data type {other} is not numeric")),
        };
        if !d.len().is_multiple_of(size) {
            return Err(format!(
                "{} bytes is not a whole number of {size}-byte values",
                d.len()
            ));
        }
        let big = self.big;
        let mut out = Vec::with_capacity(d.len() / size);
        for c in d.chunks_exact(size) {
            macro_rules! rd {
                ($t:ty) => {{
                    let a = c.try_into().expect("chunk size");
                    if big {
                        <$t>::from_be_bytes(a)
                    } else {
                        <$t>::from_le_bytes(a)
                    }
                }};
            }
            out.push(match ty {
                MI_INT8 => Num::I(i64::from(c[0] as i8)),
                MI_UINT8 | MI_UTF8 => Num::U(u64::from(c[0])),
                MI_INT16 => Num::I(i64::from(rd!(i16))),
                MI_UINT16 | MI_UTF16 => Num::U(u64::from(rd!(u16))),
                MI_INT32 => Num::I(i64::from(rd!(i32))),
                MI_UINT32 | MI_UTF32 => Num::U(u64::from(rd!(u32))),
                MI_SINGLE => Num::F(f64::from(rd!(f32))),
                MI_DOUBLE => Num::F(rd!(f64)),
                MI_INT64 => Num::I(rd!(i64)),
                _ => Num::U(rd!(u64)),
            });
        }
        Ok(out)
    }

    /// Numeric data converted to f64 exactly; `Ok(None)` when an int64/uint64 value
    /// lies beyond 2^53.
    fn reals(&self, ty: u32, d: &[u8], expected: usize) -> Result<Option<Vec<f64>>, String> {
        let v = self.numbers(ty, d)?;
        if v.len() != expected {
            return Err(format!(
                "{} values where the dimensions need {expected}",
                v.len()
            ));
        }
        const LIM: u64 = 1 << 53;
        let mut out = Vec::with_capacity(v.len());
        for x in v {
            out.push(match x {
                Num::F(f) => f,
                Num::I(i) if i.unsigned_abs() <= LIM => i as f64,
                Num::U(u) if u <= LIM => u as f64,
                _ => return Ok(None),
            });
        }
        Ok(Some(out))
    }

    /// Parses an miMATRIX body (the element's data, without its tag).
    fn matrix(&self, body: &[u8], depth: usize) -> Result<Value, String> {
        if depth > MAX_DEPTH {
            return Err(format!("nested deeper than {MAX_DEPTH} levels"));
        }
        if body.is_empty() {
            // MATLAB writes an empty array inside cells/structs as a zero-length miMATRIX
            return Ok(Value::Matrix(Matrix {
                rows: 0,
                cols: 0,
                data: vec![],
            }));
        }
        let (_, flags, mut p) = self.element(body, 0, false)?;
        let class = self.class_of(flags)?;
        let fl = self.u32_at(flags, 0)?;
        let complex = fl & FLAG_COMPLEX != 0;
        let logical = fl & FLAG_LOGICAL != 0;

        if class == MX_OPAQUE {
            // Array flags, name, type system ("MCOS"), class name, data
            let (_, _name, p2) = self.element(body, p, false)?;
            let class_name = self
                .element(body, p2, false)
                .and_then(|(_, _sys, p3)| self.element(body, p3, false))
                .map(|(_, cls, _)| {
                    String::from_utf8_lossy(cls)
                        .trim_end_matches('\0')
                        .to_string()
                })
                .unwrap_or_default();
            let what = if class_name.is_empty() {
                "MATLAB object".to_string()
            } else {
                format!("MATLAB object of class '{class_name}'")
            };
            return Ok(Value::Unsupported {
                what,
                reason: OBJECT_ADVICE.into(),
            });
        }

        let (dty, dims_d, p2) = self.element(body, p, false)?;
        let dims: Vec<usize> = self
            .ints(dty, dims_d)?
            .into_iter()
            .map(|d| usize::try_from(d).map_err(|_| format!("negative dimension {d}")))
            .collect::<Result<_, _>>()?;
        if dims.len() < 2 {
            return Err(format!("{} dimensions (at least 2 expected)", dims.len()));
        }
        let count = dims
            .iter()
            .try_fold(1usize, |a, &d| a.checked_mul(d))
            .ok_or("dimensions overflow")?;
        let (_, _name, p3) = self.element(body, p2, false)?;
        p = p3;
        let shape = dims_text(&dims);
        if dims.len() > 2 {
            return Ok(Value::Unsupported {
                what: format!("{shape} array"),
                reason: "N-d arrays are not supported: only 2-D matrices".into(),
            });
        }
        let (rows, cols) = (dims[0], dims[1]);
        match class {
            MX_CELL | MX_STRUCT | MX_OBJECT => {
                let mut names = Vec::new();
                let mut class_name = String::new();
                if class == MX_OBJECT {
                    let (_, cn, q) = self.element(body, p, false)?;
                    class_name = String::from_utf8_lossy(cn)
                        .trim_end_matches('\0')
                        .to_string();
                    p = q;
                }
                if class != MX_CELL {
                    let (lt, ld, q) = self.element(body, p, false)?;
                    let len = *self
                        .ints(lt, ld)?
                        .first()
                        .ok_or("missing field name length")?;
                    let len = usize::try_from(len).map_err(|_| "negative field name length")?;
                    let (_, nd, q2) = self.element(body, q, false)?;
                    p = q2;
                    if len > 0 {
                        if !nd.len().is_multiple_of(len) {
                            return Err("field names do not fill their element".into());
                        }
                        for c in nd.chunks_exact(len) {
                            let end = c.iter().position(|&b| b == 0).unwrap_or(c.len());
                            names.push(String::from_utf8_lossy(&c[..end]).into_owned());
                        }
                    }
                }
                if class == MX_OBJECT {
                    return Ok(Value::Unsupported {
                        what: format!("MATLAB object of class '{class_name}'"),
                        reason: OBJECT_ADVICE.into(),
                    });
                }
                let per = if class == MX_CELL { 1 } else { names.len() };
                if per == 0 && count > MAX_EMPTY_STRUCTS {
                    return Err(format!(
                        "{shape} struct without fields claims more than {MAX_EMPTY_STRUCTS} elements"
                    ));
                }
                let total = count.checked_mul(per).ok_or("too many elements")?;
                // each element takes at least an 8-byte tag
                if total > body.len().saturating_sub(p) / 8 {
                    return Err(format!(
                        "{shape} {} claims more elements than the data holds",
                        if class == MX_CELL { "cell" } else { "struct" }
                    ));
                }
                let mut items = Vec::with_capacity(total);
                for _ in 0..total {
                    let (ty, d, q) = self.element(body, p, false)?;
                    if ty != MI_MATRIX {
                        return Err(format!(
                            "element of data type {ty} inside a cell/struct (miMATRIX expected)"
                        ));
                    }
                    items.push(self.matrix(d, depth + 1)?);
                    p = q;
                }
                if class == MX_CELL {
                    return Ok(Value::Cell { rows, cols, items });
                }
                let mut structs = Vec::with_capacity(count);
                let mut it = items.into_iter();
                for _ in 0..count {
                    let fields = names
                        .iter()
                        .map(|n| (n.clone(), it.next().expect("counted")))
                        .collect();
                    structs.push(Value::Struct(fields));
                }
                if count == 1 {
                    Ok(structs.pop().expect("one"))
                } else {
                    Ok(Value::Cell {
                        rows,
                        cols,
                        items: structs,
                    })
                }
            }
            MX_CHAR => {
                let (ty, d, _) = self.element(body, p, false)?;
                let units: Vec<u32> = self
                    .numbers(ty, d)?
                    .into_iter()
                    .map(|x| match x {
                        Num::U(u) => u as u32,
                        Num::I(i) => i as u32,
                        Num::F(f) => f as u32,
                    })
                    .collect();
                let chars: Vec<char> = if ty == MI_UTF8 {
                    String::from_utf8_lossy(d).chars().collect()
                } else if ty == MI_UTF16 || ty == MI_UINT16 {
                    let u16s: Vec<u16> = units.iter().map(|&u| u as u16).collect();
                    char::decode_utf16(u16s)
                        .map(|c| c.unwrap_or('\u{fffd}'))
                        .collect()
                } else {
                    units
                        .iter()
                        .map(|&u| char::from_u32(u).unwrap_or('\u{fffd}'))
                        .collect()
                };
                if chars.len() != count {
                    if rows <= 1 {
                        return Ok(Value::Text(chars.into_iter().collect()));
                    }
                    return Err(format!("char {shape} holds {} characters", chars.len()));
                }
                let lines: Vec<String> = (0..rows)
                    .map(|r| (0..cols).map(|c| chars[c * rows + r]).collect())
                    .collect();
                Ok(Value::Text(lines.join("\n")))
            }
            MX_SPARSE => {
                if complex {
                    return Ok(complex_value("sparse", &shape));
                }
                let nzmax = self.u32_at(flags, 4)? as usize;
                let (it, ir_d, q) = self.element(body, p, false)?;
                let ir = self.ints(it, ir_d)?;
                let (jt, jc_d, q2) = self.element(body, q, false)?;
                let jc = self.ints(jt, jc_d)?;
                let nnz = usize::try_from(jc.last().copied().unwrap_or(0).max(0))
                    .map_err(|_| "sparse non-zero count overflows")?;
                // The row indices bound the non-zeros, so they are checked before any value of a
                // logical matrix without `pr` is made.
                if jc.len() != cols + 1 || nnz > ir.len() {
                    return Err(format!(
                        "inconsistent sparse {shape} (ir {}, jc {}, {nnz} non-zeros)",
                        ir.len(),
                        jc.len(),
                    ));
                }
                let pr: Vec<f64> = match self.element(body, q2, false) {
                    Ok((pt, pd, _)) => match self.reals(pt, pd, self.numbers(pt, pd)?.len())? {
                        Some(v) => v,
                        None => return Ok(big_int(&shape)),
                    },
                    Err(_) if logical => vec![1.0; nnz],
                    Err(e) => return Err(e),
                };
                let _ = nzmax;
                if nnz > pr.len() {
                    return Err(format!(
                        "inconsistent sparse {shape} (ir {}, jc {}, pr {})",
                        ir.len(),
                        jc.len(),
                        pr.len()
                    ));
                }
                let n = rows.checked_mul(cols).ok_or("dimensions overflow")?;
                if n > (1 << 26) {
                    return Err(format!("sparse {shape} too large to make dense"));
                }
                let mut data = vec![0.0; n];
                for c in 0..cols {
                    let (a, b) = (jc[c], jc[c + 1]);
                    if a < 0 || b < a || b as usize > nnz {
                        return Err("corrupt sparse column pointers".into());
                    }
                    for k in a as usize..b as usize {
                        let r = usize::try_from(ir[k]).map_err(|_| "negative sparse row index")?;
                        if r >= rows {
                            return Err(format!("sparse row index {r} beyond {rows} rows"));
                        }
                        data[r * cols + c] += pr[k];
                    }
                }
                Ok(Value::Matrix(Matrix { rows, cols, data }))
            }
            MX_FUNCTION => Ok(Value::Unsupported {
                what: "MATLAB function handle".into(),
                reason: "function handles cannot be read; save numeric matrices instead".into(),
            }),
            MX_DOUBLE..=MX_UINT64 => {
                if complex {
                    return Ok(complex_value(class_name(class, logical), &shape));
                }
                let (ty, d, _) = self.element(body, p, false)?;
                match self.reals(ty, d, count)? {
                    Some(cm) => Ok(Value::Matrix(Matrix::from_col_major(rows, cols, &cm))),
                    None => Ok(big_int(&shape)),
                }
            }
            other => Err(format!("unknown array class {other}")),
        }
    }
}

fn class_name(class: u8, logical: bool) -> &'static str {
    if logical {
        return "logical";
    }
    match class {
        6 => "double",
        7 => "single",
        8 => "int8",
        9 => "uint8",
        10 => "int16",
        11 => "uint16",
        12 => "int32",
        13 => "uint32",
        14 => "int64",
        _ => "uint64",
    }
}

pub(crate) fn complex_value(class: &str, shape: &str) -> Value {
    Value::Unsupported {
        what: format!("complex {class} {shape}"),
        reason: "complex matrix: only real matrices are supported".into(),
    }
}

pub(crate) fn big_int(shape: &str) -> Value {
    Value::Unsupported {
        what: format!("64-bit integer {shape}"),
        reason: "holds values beyond 2^53, which f64 cannot represent exactly".into(),
    }
}

#[derive(Clone, Copy)]
enum Num {
    F(f64),
    I(i64),
    U(u64),
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A minimal v5 file: header + one uncompressed miMATRIX body (little-endian).
    pub(crate) fn file_with(body: &[u8]) -> Vec<u8> {
        let mut f = vec![b' '; 128];
        f[..20].copy_from_slice(b"MATLAB 5.0 MAT-file,");
        f[116..124].fill(0);
        f[124..126].copy_from_slice(&[0x00, 0x01]);
        f[126..128].copy_from_slice(b"IM");
        f.extend_from_slice(&MI_MATRIX.to_le_bytes());
        f.extend_from_slice(&(body.len() as u32).to_le_bytes());
        f.extend_from_slice(body);
        f
    }

    fn el(ty: u32, data: &[u8]) -> Vec<u8> {
        let mut v = ty.to_le_bytes().to_vec();
        v.extend_from_slice(&(data.len() as u32).to_le_bytes());
        v.extend_from_slice(data);
        while !v.len().is_multiple_of(8) {
            v.push(0);
        }
        v
    }

    #[test]
    fn import_mat5_double_and_truncation() {
        let mut body = el(MI_UINT32, &[6, 0, 0, 0, 0, 0, 0, 0]);
        body.extend(el(MI_INT32, &[2, 0, 0, 0, 2, 0, 0, 0]));
        body.extend(el(MI_INT8, b"A"));
        let vals: Vec<u8> = [1.0f64, 3.0, 2.0, 4.0]
            .iter()
            .flat_map(|x| x.to_le_bytes())
            .collect();
        body.extend(el(MI_DOUBLE, &vals));
        let f = file_with(&body);
        let vars = read(Path::new("t.mat"), &f).unwrap();
        match &vars[0].1 {
            Value::Matrix(m) => assert_eq!(m.data, vec![1.0, 2.0, 3.0, 4.0]),
            v => panic!("{v:?}"),
        }
        for cut in 0..f.len() {
            let _ = read(Path::new("t.mat"), &f[..cut]);
        }
    }

    fn int32s(v: &[i32]) -> Vec<u8> {
        v.iter().flat_map(|x| x.to_le_bytes()).collect()
    }

    /// The error of reading a one-variable file of `body`, which must not be a value.
    fn refused(body: &[u8]) -> String {
        match read(Path::new("t.mat"), &file_with(body)) {
            Err(e) => e.to_string(),
            Ok(v) => panic!("read {v:?}"),
        }
    }

    #[test]
    fn a_huge_struct_array_without_fields_is_refused_not_allocated() {
        let mut body = el(MI_UINT32, &int32s(&[i32::from(MX_STRUCT), 0]));
        body.extend(el(MI_INT32, &int32s(&[1_000_000_000, 1_000_000_000])));
        body.extend(el(MI_INT8, b"s"));
        body.extend(el(MI_INT32, &int32s(&[32])));
        body.extend(el(MI_INT8, b""));
        let e = refused(&body);
        assert!(
            e.contains("1000000000x1000000000 struct without fields"),
            "{e}"
        );
        // A 2x3 struct array without fields still reads, as six empty structs.
        let mut body = el(MI_UINT32, &int32s(&[i32::from(MX_STRUCT), 0]));
        body.extend(el(MI_INT32, &int32s(&[2, 3])));
        body.extend(el(MI_INT8, b"s"));
        body.extend(el(MI_INT32, &int32s(&[32])));
        body.extend(el(MI_INT8, b""));
        match &read(Path::new("t.mat"), &file_with(&body)).unwrap()[0].1 {
            Value::Cell { rows, cols, items } => {
                assert_eq!((*rows, *cols, items.len()), (2, 3, 6));
            }
            v => panic!("{v:?}"),
        }
    }

    /// A logical sparse 2x2 without `pr` whose last column pointer is `last` (jc as int64).
    fn logical_sparse(last: i64) -> Vec<u8> {
        let flags = (FLAG_LOGICAL | u32::from(MX_SPARSE)) as i32;
        let mut body = el(MI_UINT32, &int32s(&[flags, 1]));
        body.extend(el(MI_INT32, &int32s(&[2, 2])));
        body.extend(el(MI_INT8, b"L"));
        body.extend(el(MI_INT32, &int32s(&[1])));
        let jc: Vec<u8> = [0i64, 0, last]
            .iter()
            .flat_map(|x| x.to_le_bytes())
            .collect();
        body.extend(el(MI_INT64, &jc));
        body
    }

    /// A 2x3 double sparse matrix (column pointers over 3 columns, 2 rows): non-square, so rows
    /// and columns cannot be confused.
    #[test]
    fn a_non_square_sparse_matrix_reads_into_place() {
        let mut body = el(MI_UINT32, &int32s(&[i32::from(MX_SPARSE), 3]));
        body.extend(el(MI_INT32, &int32s(&[2, 3])));
        body.extend(el(MI_INT8, b"S"));
        body.extend(el(MI_INT32, &int32s(&[0, 0, 1])));
        body.extend(el(MI_INT32, &int32s(&[0, 1, 2, 3])));
        let pr: Vec<u8> = [1.0f64, -2.0, 5.0]
            .iter()
            .flat_map(|x| x.to_le_bytes())
            .collect();
        body.extend(el(MI_DOUBLE, &pr));
        match &read(Path::new("t.mat"), &file_with(&body)).unwrap()[0].1 {
            Value::Matrix(m) => {
                assert_eq!((m.rows, m.cols), (2, 3));
                assert_eq!(m.data, vec![1.0, -2.0, 0.0, 0.0, 0.0, 5.0]);
            }
            v => panic!("{v:?}"),
        }
        // A row index beyond the 2 rows is refused.
        let mut bad = el(MI_UINT32, &int32s(&[i32::from(MX_SPARSE), 3]));
        bad.extend(el(MI_INT32, &int32s(&[2, 3])));
        bad.extend(el(MI_INT8, b"S"));
        bad.extend(el(MI_INT32, &int32s(&[0, 0, 2])));
        bad.extend(el(MI_INT32, &int32s(&[0, 1, 2, 3])));
        bad.extend(el(MI_DOUBLE, &pr));
        assert!(refused(&bad).contains("sparse row index 2 beyond 2 rows"));
    }

    #[test]
    fn a_logical_sparse_matrix_claiming_huge_non_zeros_is_refused_not_allocated() {
        for last in [1i64 << 40, 1 << 61, i64::MAX] {
            let e = refused(&logical_sparse(last));
            assert!(e.contains("inconsistent sparse 2x2"), "{last}: {e}");
        }
        // One non-zero, as the single row index says: a 1 at (2, 2).
        match &read(Path::new("t.mat"), &file_with(&logical_sparse(1))).unwrap()[0].1 {
            Value::Matrix(m) => assert_eq!(m.data, vec![0.0, 0.0, 0.0, 1.0]),
            v => panic!("{v:?}"),
        }
    }
}
