//! Bundle JSON: a small hand-made bundle through load / validate / save / reload, and a corpus of
//! broken bundles, each refused with an error that names the system, matrix or field.

use gustsweep::bundle::{
    Bundle, BundleError, System, COMMANDS, MEASURED_OUTPUTS, PLANT_INPUTS, PLANT_OUTPUTS,
};
use serde_json::{json, Value};

mod common;
use common::xorshift::XorShift;

/// A 2-state plant with the required signals whose entries depend on the tip mass m [kg].
fn plant(m: f64) -> Value {
    json!({
        "a": [[0.0, 1.0], [-100.0 / (1.0 + m), -0.5]],
        "b": [[0.0, 0.0, 0.1], [1.0, 0.5, 0.2]],
        "c": [[1.0, 0.0], [0.0, 1.0], [0.1, 0.0], [0.2, 0.1], [m, 1.0], [0.3, 0.3], [0.3, 0.3], [100.0, 10.0 * m]],
        "d": [[0.0, 0.0, 0.0], [0.0, 0.0, 0.0], [0.0, 0.0, 0.0], [0.0, 0.0, 0.02],
              [0.0, 0.0, 0.0], [0.0, 0.0, 0.0], [0.0, 0.0, 0.0], [0.0, 0.0, 0.0]],
        "inputs": PLANT_INPUTS,
        "outputs": PLANT_OUTPUTS,
        "states": ["heave", "pitch"],
        "dt": null
    })
}

fn mdf(k: f64) -> Value {
    json!({"a": [[0.9]], "b": [[0.1, k]], "c": [[1.0]], "d": [[0.0, 0.0]],
           "inputs": ["az_wtl", "u_ail"], "outputs": ["r"], "dt": 0.002})
}

fn base() -> Value {
    json!({
        "version": 1,
        "name": "hand-made test bundle",
        "airspeed_mps": 50.0,
        "cases": [
            // Case 1: a static gain (0 states), the prototype's u_ail = K az_tip with K = -0.005 rad/(m/s^2)
            // (reference-model NOTE §1.10), written with c as two empty rows.
            {"label": "450g", "tip_mass_kg": 0.45, "plant": plant(0.45), "mdf": mdf(1.0),
             "controller": {"a": [], "b": [], "c": [[], []], "d": [[-0.005], [0.0]],
                            "inputs": ["az_wtl"], "outputs": ["u_ail", "u_rud"], "dt": null}},
            // Case 2: one state, outputs in the other order, continuous.
            {"label": "300g", "tip_mass_kg": 0.3, "plant": plant(0.3), "mdf": mdf(2.0),
             "controller": {"a": [[-10.0]], "b": [[1.0, 0.5, 0.25]], "c": [[0.0], [-0.01]], "d": [[0.0, 0.0, 0.0], [0.0, 0.0, 0.0]],
                            "inputs": ["theta", "q", "az_fu"], "outputs": ["u_rud", "u_ail"], "dt": null}},
            // Case 3: discrete controller, 0 states, c written as [].
            {"label": "150g", "tip_mass_kg": 0.15, "plant": plant(0.15), "mdf": mdf(3.0),
             "controller": {"a": [], "b": [], "c": [], "d": [[-0.004, 0.0], [0.0, 0.001]],
                            "inputs": ["az_wtl", "az_wtr"], "outputs": ["u_ail", "u_rud"], "dt": 0.002}}
        ],
        "mass_grid": [
            {"tip_mass_kg": 0.0, "plant": plant(0.0)},
            {"tip_mass_kg": 0.15, "plant": plant(0.15)},
            {"tip_mass_kg": 0.3, "plant": plant(0.3)},
            {"tip_mass_kg": 0.45, "plant": plant(0.45)},
            {"tip_mass_kg": 0.6, "plant": plant(0.6)}
        ],
        "evaluator": {"alpha": 2.0, "beta": 3.0, "lambda_per_s": 0.2},
        "switching": {"omega0_rad_s": 1.0, "zeta": 1.0, "initial_case": 0},
        "provenance": {"generator": "tests/bundle.rs", "description": "hand-made", "seed": 7, "tags": ["a", true]}
    })
}

fn load(v: &Value) -> Result<Bundle, BundleError> {
    Bundle::from_json_str(&v.to_string())
}

#[test]
fn hand_made_bundle_loads_with_its_values() {
    let b = load(&base()).unwrap();
    assert_eq!(b.name, "hand-made test bundle");
    assert_eq!(b.case_labels(), ["450g", "300g", "150g"]);
    assert_eq!(b.case_masses_kg(), [0.45, 0.3, 0.15]);
    assert_eq!(b.grid_range_kg(), (0.0, 0.6));
    assert!(b.has_controllers() && b.has_mdfs());
    let p = &b.cases[1].plant;
    assert_eq!(p.n_states(), 2);
    assert_eq!(p.a()[(1, 0)], -100.0 / 1.3);
    assert_eq!(
        p.d()[(
            p.output_index("alpha").unwrap(),
            p.inputs().iter().position(|i| i == "w_gust").unwrap()
        )],
        0.02
    );
    assert_eq!(p.states(), ["heave", "pitch"]);
    // The 0-state controller: c is 2 x 0, d the gain.
    let k = b.cases[0].controller.as_ref().unwrap();
    assert_eq!(
        (k.n_states(), k.c().shape(), k.d()[(0, 0)]),
        (0, (2, 0), -0.005)
    );
    assert!(matches!(k, System::Continuous(_)));
    let k3 = b.cases[2].controller.as_ref().unwrap();
    assert_eq!(k3.dt(), Some(0.002));
    assert_eq!(k3.c().shape(), (2, 0));
    assert_eq!(b.cases[0].mdf.as_ref().unwrap().dt(), Some(0.002));
    assert_eq!(b.evaluator.beta, 3.0);
    assert_eq!(b.provenance.extra["seed"], json!(7));
    // The required-signal constants are what DESIGN.md §3 lists.
    assert_eq!(MEASURED_OUTPUTS.len(), 7);
    assert_eq!(COMMANDS, ["u_ail", "u_rud"]);
}

#[test]
fn defaults_for_optional_fields() {
    let mut v = base();
    let o = v.as_object_mut().unwrap();
    for k in [
        "mass_grid",
        "evaluator",
        "switching",
        "provenance",
        "version",
    ] {
        o.remove(k);
    }
    for c in v["cases"].as_array_mut().unwrap() {
        c.as_object_mut().unwrap().remove("mdf");
        c["controller"] = Value::Null;
    }
    let b = load(&v).unwrap();
    // Default grid = the design cases sorted by mass; paper evaluator and switching values.
    assert_eq!(b.grid_masses_kg(), [0.15, 0.3, 0.45]);
    assert_eq!(b.mass_grid[0].plant, b.cases[2].plant);
    assert_eq!(
        (
            b.evaluator.alpha,
            b.evaluator.beta,
            b.evaluator.lambda_per_s
        ),
        (2.0, 3.0, 0.2)
    );
    assert_eq!(
        (
            b.switching.omega0_rad_s,
            b.switching.zeta,
            b.switching.initial_case
        ),
        (1.0, 1.0, 0)
    );
    assert!(!b.has_controllers() && !b.has_mdfs());
}

#[test]
fn save_and_reload_round_trip_exactly() {
    let mut v = base();
    // Entries with many digits (seeded) to check that the numbers survive the text form exactly.
    let mut rng = XorShift(0x9E3779B97F4A7C15);
    let mut p = plant(0.6);
    for row in p["c"].as_array_mut().unwrap() {
        for x in row.as_array_mut().unwrap() {
            *x = json!(rng.next_signed() * 10f64.powi((rng.next_signed() * 12.0) as i32));
        }
    }
    v["mass_grid"][4]["plant"] = p;
    let b = load(&v).unwrap();
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("bundle.json");
    let sha = b.save(&path).unwrap();
    let (back, sha2) = Bundle::load_with_sha256(&path).unwrap();
    assert_eq!(back, b);
    assert_eq!(sha, sha2);
    let text = std::fs::read_to_string(&path).unwrap();
    assert_eq!(Bundle::sha256_hex(&text), sha);
    assert_eq!(
        back.to_json_string(),
        text,
        "canonical text is a fixed point"
    );
    // Matrix rows on one line each, the empty c of a 0-state controller as empty rows.
    assert!(text.contains("[0.0, 1.0],"), "{}", &text[..400]);
    assert!(text.contains("\"c\": [\n") && text.contains("[],\n"));
    // Only the final file is left behind (temporary name renamed).
    let names: Vec<String> = std::fs::read_dir(dir.path())
        .unwrap()
        .map(|e| e.unwrap().file_name().into_string().unwrap())
        .collect();
    assert_eq!(names, ["bundle.json"]);
    // Saving over an existing file replaces it.
    let mut b2 = b.clone();
    b2.name = "renamed".into();
    b2.save(&path).unwrap();
    assert_eq!(Bundle::load(&path).unwrap().name, "renamed");
}

#[test]
fn save_refuses_invalid_bundles_and_bad_paths() {
    let b = load(&base()).unwrap();
    let dir = tempfile::tempdir().unwrap();
    let e = b
        .save(&dir.path().join("missing-dir").join("b.json"))
        .unwrap_err()
        .to_string();
    assert!(e.contains("missing-dir"), "{e}");
    let mut bad = b.clone();
    bad.airspeed_mps = 0.0;
    let path = dir.path().join("b.json");
    assert!(bad
        .save(&path)
        .unwrap_err()
        .to_string()
        .contains("airspeed_mps"));
    assert!(!path.exists());
    let e = Bundle::load(&dir.path().join("nope.json"))
        .unwrap_err()
        .to_string();
    assert!(e.contains("nope.json"), "{e}");
}

#[test]
fn file_errors_name_the_file() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("broken.json");
    let mut v = base();
    v["cases"][1]["plant"]["a"] = json!([[0.0, 1.0, 2.0], [1.0, 2.0, 3.0]]);
    std::fs::write(&path, v.to_string()).unwrap();
    let e = Bundle::load(&path).unwrap_err().to_string();
    assert!(
        e.contains("broken.json") && e.contains("cases[1].plant: matrix a must be 2x2"),
        "{e}"
    );
}

type Mutation = fn(&mut Value);

/// Each broken bundle must fail with a message containing every fragment.
#[test]
fn broken_bundle_corpus() {
    let corpus: Vec<(&str, Mutation, &[&str])> = vec![
        (
            "row too long",
            |v| v["cases"][1]["plant"]["a"][1] = json!([1.0, 2.0, 3.0]),
            &[
                "cases[1].plant",
                "matrix a must be 2x2",
                "row 1 has 3 entries",
            ],
        ),
        (
            "b rows",
            |v| v["cases"][0]["plant"]["b"] = json!([[0.0, 0.0, 0.1]]),
            &[
                "cases[0].plant",
                "matrix b must be 2x3 (states x inputs)",
                "has 1 rows",
            ],
        ),
        (
            "c short in grid",
            |v| {
                v["mass_grid"][2]["plant"]["c"]
                    .as_array_mut()
                    .unwrap()
                    .pop()
                    .map(|_| ())
                    .unwrap()
            },
            &[
                "mass_grid[2].plant",
                "matrix c must be 8x2 (outputs x states)",
                "has 7 rows",
            ],
        ),
        (
            "NaN as a string",
            |v| v["cases"][2]["plant"]["d"][3][2] = json!("NaN"),
            &[
                "cases[2].plant",
                "matrix d",
                "entry (3, 2)",
                "string \"NaN\"",
                "finite number",
            ],
        ),
        (
            "null entry",
            |v| v["cases"][0]["controller"]["d"][1][0] = Value::Null,
            &["cases[0].controller", "matrix d", "entry (1, 0)", "null"],
        ),
        (
            "unknown plant output",
            |v| v["cases"][0]["plant"]["outputs"][7] = json!("wrbm2"),
            &[
                "cases[0].plant",
                "has no output 'wrbm', the bundle's load",
                "wrbm2",
            ],
        ),
        (
            "unknown plant input",
            |v| v["mass_grid"][0]["plant"]["inputs"][2] = json!("w_g"),
            &["mass_grid[0].plant", "unknown input signal 'w_g'", "w_gust"],
        ),
        (
            "missing plant output",
            |v| {
                for key in ["c", "d"] {
                    v["cases"][0]["plant"][key].as_array_mut().unwrap().pop();
                }
                v["cases"][0]["plant"]["outputs"]
                    .as_array_mut()
                    .unwrap()
                    .pop();
            },
            &["cases[0].plant", "has no output 'wrbm'"],
        ),
        (
            "state count differs",
            |v| {
                let p = &mut v["mass_grid"][4]["plant"];
                p["a"] = json!([[-1.0, 0.0, 0.0], [0.0, -2.0, 0.0], [0.0, 0.0, -3.0]]);
                p["b"] = json!([[0.0, 0.0, 1.0], [0.0, 0.0, 1.0], [0.0, 0.0, 1.0]]);
                p["c"] = json!(vec![vec![1.0; 3]; 8]);
                p.as_object_mut().unwrap().remove("states");
            },
            &[
                "mass_grid[4].plant",
                "3 states but cases[0].plant has 2",
                "state basis",
            ],
        ),
        (
            "output order differs",
            |v| {
                let p = &mut v["cases"][2]["plant"];
                p["outputs"][0] = json!("q");
                p["outputs"][1] = json!("theta");
            },
            &["cases[2].plant", "outputs", "differ", "same order"],
        ),
        (
            "state names differ",
            |v| v["mass_grid"][1]["plant"]["states"] = json!(["x1", "x2"]),
            &["mass_grid[1].plant", "states [x1, x2] differ"],
        ),
        (
            "unsorted grid",
            |v| v["mass_grid"].as_array_mut().unwrap().swap(0, 1),
            &["mass_grid", "increase strictly", "0.15 kg", "0 kg"],
        ),
        (
            "grid lacks a case mass",
            |v| {
                v["mass_grid"].as_array_mut().unwrap().remove(2);
            },
            &[
                "mass_grid",
                "does not contain the tip mass 0.3 kg",
                "cases[1]",
            ],
        ),
        (
            "grid plant differs from the case",
            |v| v["mass_grid"][3]["plant"]["a"][1][1] = json!(-0.6),
            &[
                "mass_grid[3].plant",
                "differs from cases[0].plant",
                "matrix a entry (1, 1)",
            ],
        ),
        (
            "MDF reads wrbm",
            |v| v["cases"][1]["mdf"]["inputs"][0] = json!("wrbm"),
            &["cases[1].mdf", "unknown input signal 'wrbm'", "MDF inputs"],
        ),
        (
            "MDF has two outputs",
            |v| {
                let q = &mut v["cases"][1]["mdf"];
                q["c"] = json!([[1.0], [2.0]]);
                q["d"] = json!([[0.0, 0.0], [0.0, 0.0]]);
                q["outputs"] = json!(["r1", "r2"]);
            },
            &["cases[1].mdf", "exactly one output", "got 2"],
        ),
        (
            "controller reads a command",
            |v| v["cases"][0]["controller"]["inputs"][0] = json!("u_ail"),
            &[
                "cases[0].controller",
                "unknown input signal 'u_ail'",
                "measured outputs",
            ],
        ),
        (
            "controller drives a flap",
            |v| v["cases"][1]["controller"]["outputs"][0] = json!("flap"),
            &[
                "cases[1].controller",
                "unknown output signal 'flap'",
                "u_ail, u_rud",
            ],
        ),
        (
            "controller has one command",
            |v| {
                let k = &mut v["cases"][2]["controller"];
                k["d"] = json!([[-0.004, 0.0]]);
                k["outputs"] = json!(["u_ail"]);
            },
            &["cases[2].controller", "exactly the outputs u_ail, u_rud"],
        ),
        (
            "negative sample time",
            |v| v["cases"][2]["controller"]["dt"] = json!(-0.1),
            &["cases[2].controller", "sample time"],
        ),
        (
            "one discrete plant among continuous ones",
            |v| v["cases"][0]["plant"]["dt"] = json!(0.01),
            &[
                "cases[1].plant",
                "is continuous but cases[0].plant is discrete at dt = 0.01 s",
                "one time domain",
            ],
        ),
        (
            "states count vs a",
            |v| v["cases"][0]["plant"]["states"] = json!(["x"]),
            &[
                "cases[0].plant",
                "'states' lists 1 names but matrix a has 2 rows",
            ],
        ),
        (
            "duplicate input name",
            |v| v["cases"][1]["controller"]["inputs"][1] = json!("theta"),
            &["cases[1].controller", "duplicate input name 'theta'"],
        ),
        (
            "unknown top-level field",
            |v| v["mass_grd"] = json!([]),
            &["unknown field `mass_grd`", "line 1"],
        ),
        (
            "unknown system field",
            |v| v["cases"][0]["plant"]["e"] = json!([]),
            &["unknown field `e`"],
        ),
        (
            "missing airspeed",
            |v| {
                v.as_object_mut().unwrap().remove("airspeed_mps");
            },
            &["missing field `airspeed_mps`"],
        ),
        (
            "negative airspeed",
            |v| v["airspeed_mps"] = json!(-5.0),
            &["airspeed_mps", "positive"],
        ),
        (
            "evaluator lambda",
            |v| v["evaluator"]["lambda_per_s"] = json!(0.0),
            &["evaluator.lambda_per_s", "> 0"],
        ),
        (
            "evaluator alpha",
            |v| v["evaluator"]["alpha"] = json!(-1.0),
            &["evaluator.alpha"],
        ),
        (
            "switching zeta",
            |v| v["switching"]["zeta"] = json!(0.0),
            &["switching.zeta"],
        ),
        (
            "initial case",
            |v| v["switching"]["initial_case"] = json!(3),
            &["switching.initial_case", "3 cases"],
        ),
        (
            "duplicate label",
            |v| v["cases"][2]["label"] = json!("450g"),
            &["cases[2].label", "used twice"],
        ),
        (
            "numeric label",
            |v| v["cases"][2]["label"] = json!("1"),
            &["cases[2].label", "number"],
        ),
        (
            "label with comma",
            |v| v["cases"][2]["label"] = json!("150,g"),
            &["cases[2].label", "','"],
        ),
        (
            "duplicate case mass",
            |v| v["cases"][2]["tip_mass_kg"] = json!(0.3),
            &["cases[2].tip_mass_kg", "cases[1]"],
        ),
        (
            "negative case mass",
            |v| v["cases"][2]["tip_mass_kg"] = json!(-0.1),
            &["cases[2].tip_mass_kg"],
        ),
        (
            "no cases",
            |v| v["cases"] = json!([]),
            &["cases", "at least one"],
        ),
        (
            "future version",
            |v| v["version"] = json!(2),
            &["version", "format version 2"],
        ),
        (
            "matrix is a string",
            |v| v["cases"][0]["plant"]["b"] = json!("zeros"),
            &["cases[0].plant", "matrix b must be 2x3", "string \"zeros\""],
        ),
        (
            "a is a flat list",
            |v| v["cases"][0]["plant"]["a"] = json!([0.0, 1.0, -1.0, 0.0]),
            &["cases[0].plant", "matrix a", "flat list of 4 entries"],
        ),
        (
            // In the case and its mass-grid twin, so that the family check passes.
            "huge plant entry",
            |v| {
                v["cases"][0]["plant"]["b"][1][2] = json!(1e300);
                v["mass_grid"][3]["plant"]["b"][1][2] = json!(1e300);
            },
            &[
                "cases[0].plant",
                "matrix b entry (1, 2)",
                "is 1e300, beyond the largest accepted magnitude 1e30",
            ],
        ),
        (
            "huge controller entry",
            |v| v["cases"][1]["controller"]["c"][1][0] = json!(-1e300),
            &["cases[1].controller", "matrix c entry (1, 0)", "-1e300"],
        ),
        (
            "huge mdf entry",
            |v| v["cases"][2]["mdf"]["a"][0][0] = json!(2e30),
            &["cases[2].mdf", "matrix a entry (0, 0)", "2e30"],
        ),
    ];
    for (name, mutate, frags) in corpus {
        let mut v = base();
        mutate(&mut v);
        let e = match load(&v) {
            Ok(_) => panic!("{name}: accepted"),
            Err(e) => e.to_string(),
        };
        for f in frags {
            assert!(e.contains(f), "{name}: '{e}' lacks '{f}'");
        }
    }
}

/// JSON has no NaN or infinity: an overflowing literal is a parse error with its position, a
/// non-number entry an error naming system, matrix and entry.
#[test]
fn overflowing_number_is_refused_with_its_position() {
    let mut v = base();
    v["cases"][1]["plant"]["c"][7][0] = json!("__OVERFLOW__");
    let text = v.to_string().replace("\"__OVERFLOW__\"", "1e999");
    let e = Bundle::from_json_str(&text).unwrap_err().to_string();
    assert!(
        e.contains("number out of range") && e.contains("line 1 column"),
        "{e}"
    );
    let e = Bundle::from_json_str("{ not json").unwrap_err().to_string();
    assert!(e.starts_with("invalid bundle JSON"), "{e}");
}

#[test]
fn validate_catches_bundles_built_in_code() {
    let mut b = load(&base()).unwrap();
    b.validate().unwrap();
    b.mass_grid.swap(1, 2);
    assert!(b
        .validate()
        .unwrap_err()
        .to_string()
        .contains("increase strictly"));
    let mut b = load(&base()).unwrap();
    b.cases[0].controller = None;
    b.validate().unwrap();
    assert!(!b.has_controllers());
    b.cases.truncate(1);
    b.switching.initial_case = 1;
    assert!(b
        .validate()
        .unwrap_err()
        .to_string()
        .contains("switching.initial_case"));
}

/// Every number of the committed bundles is read as written: parse, write and parse again give the
/// same bundle, bit for bit. serde_json's default float parser is not correctly rounded (it can be
/// one ulp off), so before `float_roundtrip` a bundle written by `sweep tune --write-bundle` from
/// the reference bundle differed from it in the last bit of some controller entries.
#[test]
fn committed_bundles_read_back_bit_for_bit() {
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR"));
    for name in ["bundles/reference.json", "bundles/noise-aware.json"] {
        let text = std::fs::read_to_string(root.join(name)).unwrap();
        let once = Bundle::from_json_str(&text).unwrap();
        let twice = Bundle::from_json_str(&once.to_json_string()).unwrap();
        assert!(
            once == twice,
            "{name}: a number changed on write and re-read"
        );
    }
}
