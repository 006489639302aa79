//! The file-format half of issue 13: MAT v5 / v7.3 and SHARPy HDF5 fixtures written by
//! tests/fixtures/import/make_fixtures.py, read through `gustsweep::import`.

use std::path::{Path, PathBuf};

use gustsweep::import::{open, Format, Matrix, Source, Value};

fn fixture(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/fixtures/import")
        .join(name)
}

fn load(name: &str) -> Source {
    open(&fixture(name)).unwrap_or_else(|e| panic!("{e}"))
}

/// The plant of export300.json, parsed with Rust's correctly rounded `str::parse::<f64>`
/// (so the comparison is against the exact f64 the exporter wrote).
struct Plant {
    m: [Matrix; 4],
    inputs: Vec<String>,
    outputs: Vec<String>,
    states: Vec<String>,
}

fn json_array_after<'a>(text: &'a str, key: &str) -> &'a str {
    let plant = text.find("\"plant\"").expect("plant");
    let k = plant + text[plant..].find(&format!("\"{key}\":")).expect(key);
    let start = k + text[k..].find('[').unwrap();
    let mut depth = 0;
    for (i, ch) in text[start..].char_indices() {
        match ch {
            '[' => depth += 1,
            ']' => {
                depth -= 1;
                if depth == 0 {
                    return &text[start..=start + i];
                }
            }
            _ => {}
        }
    }
    panic!("unbalanced {key}");
}

fn json_matrix(text: &str, key: &str) -> Matrix {
    let a = json_array_after(text, key);
    let rows: Vec<Vec<f64>> = a[1..a.len() - 1]
        .split(']')
        .filter_map(|r| {
            let r = r.trim_start_matches([',', ' ', '\n', '[']).trim();
            let r = r.trim_start_matches('[');
            if r.trim().is_empty() {
                None
            } else {
                Some(
                    r.split(',')
                        .map(|x| x.trim().parse::<f64>().unwrap())
                        .collect(),
                )
            }
        })
        .collect();
    let cols = rows[0].len();
    assert!(rows.iter().all(|r| r.len() == cols));
    Matrix {
        rows: rows.len(),
        cols,
        data: rows.concat(),
    }
}

fn json_names(text: &str, key: &str) -> Vec<String> {
    let a = json_array_after(text, key);
    a[1..a.len() - 1]
        .split(',')
        .map(|s| s.trim().trim_matches('"').to_string())
        .collect()
}

fn plant() -> Plant {
    let text = std::fs::read_to_string(fixture("export300.json")).unwrap();
    Plant {
        m: [
            json_matrix(&text, "a"),
            json_matrix(&text, "b"),
            json_matrix(&text, "c"),
            json_matrix(&text, "d"),
        ],
        inputs: json_names(&text, "inputs"),
        outputs: json_names(&text, "outputs"),
        states: json_names(&text, "states"),
    }
}

fn assert_bits(got: &Matrix, want: &Matrix, what: &str) {
    assert_eq!((got.rows, got.cols), (want.rows, want.cols), "{what} shape");
    for (i, (g, w)) in got.data.iter().zip(&want.data).enumerate() {
        assert_eq!(g.to_bits(), w.to_bits(), "{what}: entry {i} {g} != {w}");
    }
}

fn cell_texts(src: &Source, var: &str) -> Vec<String> {
    match src.lookup(var).unwrap() {
        Value::Cell { items, .. } => items
            .iter()
            .map(|v| match v {
                Value::Text(s) => s.clone(),
                other => panic!("{var}: {other:?}"),
            })
            .collect(),
        other => panic!("{var}: {other:?}"),
    }
}

#[test]
fn export300_round_trips_bit_identical() {
    let p = plant();
    assert_eq!(p.m[0].rows, 76);
    assert_eq!(p.inputs, ["u_ail", "u_rud", "w_gust"]);

    for (file, format, names) in [
        (
            "export300_v5.mat",
            Format::MatV5,
            ["sys.A", "sys.B", "sys.C", "sys.D"],
        ),
        (
            "export300_v73.mat",
            Format::MatV73,
            ["sys.A", "sys.B", "sys.C", "sys.D"],
        ),
        (
            "export300.linss.h5",
            Format::Hdf5,
            ["ss/A", "ss/B", "ss/C", "ss/D"],
        ),
        (
            "export300_statespace.h5",
            Format::Hdf5,
            ["a", "b", "c", "d"],
        ),
    ] {
        let src = load(file);
        assert_eq!(src.format, format, "{file}");
        for (var, want) in names.iter().zip(&p.m) {
            assert_bits(src.matrix(var).unwrap(), want, &format!("{file}: {var}"));
        }
    }
    for file in ["export300_v5.mat", "export300_v73.mat"] {
        let src = load(file);
        assert_eq!(src.scalar("sys.Ts").unwrap(), 0.0);
        assert_eq!(cell_texts(&src, "sys.InputName"), p.inputs, "{file}");
        assert_eq!(cell_texts(&src, "sys.OutputName"), p.outputs, "{file}");
        assert_eq!(cell_texts(&src, "sys.StateName"), p.states, "{file}");
        assert_eq!(src.text("sys.InputName{3}").unwrap(), "w_gust");
        match src.lookup("sys").unwrap() {
            Value::Struct(f) => {
                let n: Vec<&str> = f.iter().map(|(n, _)| n.as_str()).collect();
                assert_eq!(
                    n,
                    [
                        "A",
                        "B",
                        "C",
                        "D",
                        "Ts",
                        "InputName",
                        "OutputName",
                        "StateName"
                    ],
                    "{file}"
                );
            }
            v => panic!("{v:?}"),
        }
    }
    // SHARPy SaveData: dt is the string 'NoneType' for a continuous system
    let linss = load("export300.linss.h5");
    assert_eq!(linss.text("ss/dt").unwrap(), "NoneType");
    assert_eq!(linss.scalar("/ss/_states").unwrap(), 76.0);
    assert_eq!(linss.text("ss/_read_as").unwrap(), "class");
    // SHARPy SaveParametricCase: signal names, sizes and indices
    let pmor = load("export300_statespace.h5");
    assert_eq!(cell_texts(&pmor, "InputVariable/names"), p.inputs);
    assert_eq!(cell_texts(&pmor, "OutputVariable/names"), p.outputs);
    assert_eq!(cell_texts(&pmor, "StateVariable/names"), p.states);
    let sizes = pmor.matrix("InputVariable/sizes").unwrap();
    assert_eq!(
        (sizes.rows, sizes.cols, sizes.data.clone()),
        (3, 1, vec![1.0, 1.0, 1.0])
    );
    assert_eq!(
        pmor.matrix("OutputVariable/indices").unwrap().get(7, 0),
        7.0
    );
    let e = pmor.scalar("dt").unwrap_err().to_string();
    assert!(e.contains("no variable 'dt' in the file"), "{e}");
}

#[test]
fn superflexop_layout_and_values() {
    let src = load("superflexop_v73.mat");
    assert_eq!(src.format, Format::MatV73);
    for (var, r, c) in [
        ("state_space_system.A", 104, 104),
        ("state_space_system.B_cs", 104, 8),
        ("state_space_system.B_gust", 104, 1),
        ("state_space_system.C", 3456, 104),
        ("state_space_system.D_cs", 3456, 8),
        ("state_space_system.D_gust", 3456, 1),
    ] {
        let m = src.matrix(var).unwrap();
        assert_eq!((m.rows, m.cols), (r, c), "{var}");
    }
    assert_eq!(src.scalar("input_settings.dt").unwrap(), 0.0013083);
    assert_eq!(src.scalar("input_settings/u_inf").unwrap(), 45.0);
    let a = src.matrix("state_space_system.A").unwrap();
    // values printed by make_fixtures.py
    assert_eq!(a.get(0, 0), 0.37075606919825077);
    assert_eq!(a.get(64, 64), 0.9999786065891385);
    assert_eq!(a.get(64, 80), 0.0013081198558211327);
    assert_eq!(a.get(80, 64), -0.032702988013625145);
    assert_eq!(a.get(100, 100), 1.0);
    for (k, ev) in [(10, -0.3), (30, -0.5), (50, -0.7)] {
        assert!((a.get(k, k) - ev).abs() < 1e-8, "aero eigenvalue {ev}"); // triangular aero block
    }
    assert_eq!(
        src.matrix("state_space_system.B_cs").unwrap().get(96, 0),
        0.0013083
    );
    assert_eq!(
        src.matrix("state_space_system.B_gust").unwrap().get(5, 0),
        0.0054832948371768
    );
    let c = src.matrix("state_space_system.C").unwrap();
    assert_eq!(c.get(1724, 64), 1.0); // tip z displacement, mode 1
    assert_eq!(c.get(3452, 64), -25.0); // tip z acceleration, mode 1 (-omega^2)
    assert_eq!(c.get(2, 0), -5.251953125);
    assert_eq!(
        src.matrix("state_space_system.D_cs").unwrap().get(2, 3),
        0.31640625
    );
    assert_eq!(
        src.matrix("state_space_system.D_gust").unwrap().get(4, 0),
        0.1103515625
    );

    let listing: Vec<String> = src
        .entries()
        .iter()
        .map(|e| format!("{} = {}", e.path, e.kind))
        .collect();
    assert_eq!(
        listing,
        [
            "input_settings = struct (2 fields)",
            "input_settings.dt = double 1x1",
            "input_settings.u_inf = double 1x1",
            "state_space_system = struct (6 fields)",
            "state_space_system.A = double 104x104",
            "state_space_system.B_cs = double 104x8",
            "state_space_system.B_gust = double 104x1",
            "state_space_system.C = double 3456x104",
            "state_space_system.D_cs = double 3456x8",
            "state_space_system.D_gust = double 3456x1",
        ]
    );
    let e = src.matrix("state_space_system.B").unwrap_err().to_string();
    assert!(e.ends_with("state_space_system.B: no variable 'B' in 'state_space_system' (fields: A, B_cs, B_gust, C, D_cs, D_gust)"), "{e}");
    assert!(e.contains("superflexop_v73.mat"), "{e}");
}

fn misc_checks(src: &Source, file: &str) {
    let d = src.matrix("d").unwrap();
    assert_eq!((d.rows, d.cols), (2, 3), "{file}");
    assert_eq!(d.data, [1.5, -2.0, 3.25, 4.0, 5.0, 6.0], "{file}");
    assert_eq!(src.text("name").unwrap(), "hello", "{file}");
    let flag = src.matrix("flag").unwrap();
    assert_eq!(
        (flag.rows, flag.cols, flag.data.clone()),
        (1, 3, vec![1.0, 0.0, 1.0]),
        "{file}"
    );
    let sp = src.matrix("sp").unwrap();
    assert_eq!(
        sp.data,
        [0.0, 2.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 3.5],
        "{file}"
    );
    let empty = src.matrix("empty").unwrap();
    assert_eq!((empty.rows, empty.cols), (0, 3), "{file}");
}

#[test]
fn misc_classes_v5_and_v73() {
    for file in ["misc_v5_zip.mat", "misc_v5_plain.mat"] {
        let src = load(file);
        misc_checks(&src, file);
        assert_eq!(src.matrix("f32").unwrap().data, [0.5, 1.5]);
        assert_eq!(src.matrix("i8").unwrap().data, [-3.0, 4.0]);
        assert_eq!(src.scalar("u16").unwrap(), 65535.0);
        assert_eq!(
            src.matrix("i64").unwrap().data,
            [-(2f64.powi(53)), 2f64.powi(53)]
        );
        let e = src.scalar("big").unwrap_err().to_string();
        assert!(e.contains("beyond 2^53"), "{e}");
        assert_eq!(src.scalar("inner.deep.y").unwrap(), 7.0);
        assert_eq!(src.scalar("inner.x").unwrap(), 1.0);
        assert_eq!(src.scalar("sarr(2).k").unwrap(), 2.0);
        assert_eq!(src.text("cell{2}").unwrap(), "two");
        assert_eq!(src.matrix("cell{3}").unwrap().data, [1.0, 0.0, 0.0, 1.0]);
        let row = src.matrix("row").unwrap();
        let want = if file.ends_with("zip.mat") {
            (1, 4)
        } else {
            (4, 1)
        }; // oned_as row / column
        assert_eq!((row.rows, row.cols), want, "{file}");
    }
    let src = load("misc_v73.mat");
    misc_checks(&src, "misc_v73.mat");
    assert_eq!(src.matrix("i32").unwrap().data, [-7.0, 8.0]);
    let e = src.matrix("fh").unwrap_err().to_string();
    assert!(e.contains("function handle"), "{e}");
}

fn err(file: &str, var: Option<&str>) -> String {
    let path = fixture(file);
    let e = match var {
        None => open(&path).err().expect("refused"),
        Some(v) => open(&path)
            .unwrap_or_else(|e| panic!("{e}"))
            .matrix(v)
            .unwrap_err(),
    };
    let s = e.to_string();
    assert!(!s.contains('\n'), "one line: {s}");
    assert!(
        s.starts_with(&path.display().to_string()),
        "names the file: {s}"
    );
    if let Some(v) = var {
        assert!(s.contains(&format!(": {v}: ")), "names the path: {s}");
    }
    s
}

#[test]
fn bad_inputs_are_refused_with_one_line() {
    let s = err("ss_object_v73.mat", Some("sys"));
    assert!(
        s.contains("MATLAB object of class 'ss'")
            && s.contains("ssdata(sys)")
            && s.contains("struct(sys)"),
        "{s}"
    );
    let ok = load("ss_object_v73.mat");
    assert_eq!(ok.matrix("A").unwrap().data, [1.0, 0.0, 0.0, 1.0]);
    assert_eq!(ok.root.len(), 2, "#subsystem# is left out");

    for file in ["complex_v73.mat", "complex_v5.mat"] {
        let s = err(file, Some("H"));
        assert!(
            s.contains("complex double 3x3") && s.contains("only real matrices are supported"),
            "{s}"
        );
        assert_eq!(load(file).matrix("A").unwrap().get(2, 2), 1.0);
        let kinds: Vec<String> = load(file).entries().into_iter().map(|e| e.kind).collect();
        assert!(
            kinds
                .iter()
                .any(|k| k.starts_with("complex double 3x3 (unsupported: ")),
            "{kinds:?}"
        );
    }

    let s = err("nonfinite_v5.mat", Some("A"));
    assert!(
        s.ends_with("A: entry (2, 3) is NaN: only finite matrices are accepted"),
        "{s}"
    );
    let s = err("nonfinite_v5.mat", Some("B"));
    assert!(s.contains("entry (1, 1) is +Inf"), "{s}");

    let s = err("not_mat.mat", None);
    assert!(s.ends_with("is an HDF5 file but not a MAT-file (no MATLAB 7.3 header); rename it .h5 to read it as plain HDF5"), "{s}");

    let dir = tempfile::tempdir().unwrap();
    let renamed = dir.path().join("not_mat.h5");
    std::fs::copy(fixture("not_mat.mat"), &renamed).unwrap();
    assert_eq!(
        open(&renamed).unwrap().matrix("A").unwrap().data,
        [1.0, 0.0, 0.0, 1.0]
    );

    let text = dir.path().join("notes.mat");
    std::fs::write(&text, b"just some text, long enough to fill a header? no.").unwrap();
    let e = open(&text).err().unwrap().to_string();
    assert!(
        e.ends_with("not a MAT-file (v5 or v7.3) or HDF5 file"),
        "{e}"
    );
    let e = open(&dir.path().join("missing.mat"))
        .err()
        .unwrap()
        .to_string();
    assert!(e.contains("missing.mat: cannot read"), "{e}");
}

/// A v5 file holding a MATLAB `ss` object: scipy cannot write one, so the bytes are
/// built here (mxOPAQUE_CLASS: array flags, name, type system "MCOS", class name, data).
#[test]
fn v5_opaque_ss_object_is_refused() {
    fn el(ty: u32, data: &[u8]) -> Vec<u8> {
        let mut v = ty.to_le_bytes().to_vec();
        v.extend_from_slice(&(data.len() as u32).to_le_bytes());
        v.extend_from_slice(data);
        while !v.len().is_multiple_of(8) {
            v.push(0);
        }
        v
    }
    let mut body = el(6, &[17, 0, 0, 0, 0, 0, 0, 0]); // miUINT32 flags, class 17
    body.extend(el(1, b"sys"));
    body.extend(el(1, b"MCOS"));
    body.extend(el(1, b"ss"));
    let mut inner = el(6, &[13, 0, 0, 0, 0, 0, 0, 0]); // uint32 matrix
    inner.extend(el(5, &[6, 0, 0, 0, 1, 0, 0, 0]));
    inner.extend(el(1, b""));
    inner.extend(el(6, &[0u8; 24]));
    body.extend(el(14, &inner));
    let mut f = vec![b' '; 116];
    f[..19].copy_from_slice(b"MATLAB 5.0 MAT-file");
    f.extend_from_slice(&[0u8; 8]);
    f.extend_from_slice(&[0x00, 0x01, b'I', b'M']);
    f.extend(el(14, &body));
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("ss_v5.mat");
    std::fs::write(&path, &f).unwrap();
    let src = open(&path).unwrap();
    assert_eq!(src.format, Format::MatV5);
    let e = src.matrix("sys").unwrap_err().to_string();
    assert!(
        e.contains(": sys: MATLAB object of class 'ss': MATLAB ss/tf objects cannot be read"),
        "{e}"
    );
    assert!(e.contains("[A,B,C,D] = ssdata(sys)"), "{e}");
}

#[test]
fn big_endian_v5_is_read() {
    // the same 2x1 double written big-endian ("MI")
    fn el(ty: u32, data: &[u8]) -> Vec<u8> {
        let mut v = ty.to_be_bytes().to_vec();
        v.extend_from_slice(&(data.len() as u32).to_be_bytes());
        v.extend_from_slice(data);
        while !v.len().is_multiple_of(8) {
            v.push(0);
        }
        v
    }
    let mut body = el(6, &[0, 0, 0, 6, 0, 0, 0, 0]);
    body.extend(el(5, &[0, 0, 0, 2, 0, 0, 0, 1]));
    body.extend(el(1, b"x"));
    body.extend(el(
        9,
        &[1.5f64.to_be_bytes(), (-2.0f64).to_be_bytes()].concat(),
    ));
    let mut f = vec![b' '; 116];
    f.extend_from_slice(&[0u8; 8]);
    f.extend_from_slice(&[0x01, 0x00, b'M', b'I']);
    f.extend(el(14, &body));
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("be.mat");
    std::fs::write(&path, &f).unwrap();
    let m = open(&path).unwrap().matrix("x").unwrap().clone();
    assert_eq!((m.rows, m.cols, m.data), (2, 1, vec![1.5, -2.0]));
}

#[test]
fn truncated_files_give_errors_not_panics() {
    let dir = tempfile::tempdir().unwrap();
    for file in [
        "export300_v5.mat",
        "misc_v5_plain.mat",
        "misc_v5_zip.mat",
        "export300_v73.mat",
        "misc_v73.mat",
        "export300.linss.h5",
    ] {
        let bytes = std::fs::read(fixture(file)).unwrap();
        let ext = Path::new(file).extension().unwrap().to_str().unwrap();
        let n = bytes.len();
        let cuts = [
            0,
            7,
            100,
            127,
            128,
            129,
            200,
            515,
            520,
            600,
            1000,
            n / 3,
            n / 2,
            n - 100,
            n - 9,
            n - 1,
        ];
        let mut refused = 0;
        for cut in cuts.into_iter().filter(|&c| c < n) {
            let path = dir.path().join(format!("cut{cut}.{ext}"));
            std::fs::write(&path, &bytes[..cut]).unwrap();
            match open(&path) {
                Err(e) => {
                    refused += 1;
                    let s = e.to_string();
                    assert!(!s.contains('\n') && s.contains(&format!("cut{cut}")), "{s}");
                }
                Ok(src) => {
                    // whatever was read must still be consistent
                    let _ = src.entries();
                }
            }
        }
        assert!(refused >= 8, "{file}: only {refused} truncations refused");
        // corrupt a byte in the middle as well
        let mut bad = bytes.clone();
        for k in (n / 2..n / 2 + 64).step_by(8) {
            bad[k] ^= 0x5a;
        }
        let path = dir.path().join(format!("flip.{ext}"));
        std::fs::write(&path, &bad).unwrap();
        let _ = open(&path).map(|s| s.entries());
    }
}

/// Every truncation of the small v5 fixtures and many of the v7.3 one, plus byte flips,
/// straight through the readers: errors, never panics.
#[test]
fn exhaustive_truncation_and_flips() {
    use gustsweep::import::{h5, mat5};
    let p = Path::new("fuzz.mat");
    for file in [
        "misc_v5_plain.mat",
        "misc_v5_zip.mat",
        "complex_v5.mat",
        "nonfinite_v5.mat",
    ] {
        let bytes = std::fs::read(fixture(file)).unwrap();
        let clean =
            |r: Result<Vec<(String, gustsweep::import::Value)>, gustsweep::import::ImportError>| {
                if let Err(e) = r {
                    let m = e.to_string();
                    assert!(m.starts_with("fuzz.mat") && !m.contains('\n'), "{m:?}");
                }
            };
        for cut in 0..bytes.len() {
            clean(mat5::read(p, &bytes[..cut]));
        }
        // A file cut inside its 128-byte header or its first element's tag is never read as a
        // file (cut at 128 it is a valid file without variables).
        for cut in (0..128).chain(129..136) {
            assert!(mat5::read(p, &bytes[..cut]).is_err(), "{file} cut at {cut}");
        }
        let mut state = 0x2545_f491_4f6c_dd1du64;
        for _ in 0..2000 {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            let mut b = bytes.clone();
            let k = 128 + (state as usize) % (b.len() - 128);
            b[k] ^= (state >> 40) as u8 | 1;
            clean(mat5::read(p, &b));
        }
    }
    let bytes = std::fs::read(fixture("misc_v73.mat")).unwrap();
    for cut in (0..bytes.len()).step_by(13) {
        // Every strict truncation of the HDF5 file is refused in one line (tests/fuzz.rs also
        // fails on a panic in gustsweep's code that the reader's guard would hide).
        let e = h5::read(p, bytes[..cut].to_vec(), true)
            .unwrap_err()
            .to_string();
        assert!(
            e.starts_with("fuzz.mat") && !e.contains('\n'),
            "cut {cut}: {e:?}"
        );
    }
}
