//! The bundle (DESIGN.md §4.3): every system of a sweep as named-signal state-space matrices in
//! one JSON file — the plant family (design cases plus a mass grid), per case an optional model
//! detection filter (MDF) and an optional GLA controller, the evaluator (Eq. 19-20) and switching
//! (Eq. 21-22) parameters, and provenance. Load, validate, save.
//!
//! JSON layout (every field of every object checked; unknown fields are errors):
//!
//! ```text
//! { "version": 1, "name": "...", "airspeed_mps": 50.0,
//!   "cases": [ { "label": "450g", "tip_mass_kg": 0.45,
//!                "plant": SYSTEM, "mdf": SYSTEM | null, "controller": SYSTEM | null }, ... ],
//!   "mass_grid": [ { "tip_mass_kg": 0.0, "plant": SYSTEM }, ... ],     (optional: default = the cases)
//!   "evaluator": { "alpha": 2, "beta": 3, "lambda_per_s": 0.2 },      (optional: paper values)
//!   "switching": { "omega0_rad_s": 1, "zeta": 1, "initial_case": 0 }, (optional: paper values)
//!   "robust_controller": SYSTEM | null,  (optional: one controller for every case, mode `robust`)
//!   "provenance": { "generator": "...", "description": "...", ...any other keys } }
//! SYSTEM = { "a": [[..], ..], "b": .., "c": .., "d": .., "inputs": [..], "outputs": [..],
//!            "states": [..] (optional), "dt": null | seconds }
//! ```
//!
//! Matrices are arrays of rows. The shapes follow from the names (m inputs, p outputs) and from `a`
//! (n rows; or `states`): a n x n, b n x m, c p x n, d p x m. A matrix with no entries may be written
//! `[]` whatever its shape (`c` of a 0-state system with p outputs may be `[]` or p empty rows); for
//! MATLAB `jsonencode` output a 1 x 1 matrix may be a bare number and a one-row or one-column matrix a
//! flat list. Saving always writes the canonical form (n rows of entries, p rows of `[]` for an empty
//! `c`).

use crate::lti::{Continuous, Discrete, LtiError, Mat, StateSpace};
use serde::{Deserialize, Serialize};
use serde_json::Value;
use sha2::{Digest, Sha256};
use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

/// Format version written to and accepted from bundle files.
pub const BUNDLE_FORMAT_VERSION: u32 = 1;

/// The signal names bundles are checked against (defined once, in `crate::signals`).
pub use crate::signals::{
    COMMANDS, GUST_INPUT, MEASURED_OUTPUTS, PLANT_INPUTS, PLANT_OUTPUTS, WRBM as LOAD_OUTPUT,
};

/// Two tip masses closer than this are the same [kg].
pub const MASS_TOLERANCE_KG: f64 = 1e-9;

/// Errors of the `bundle` module; messages name the file, system (e.g. `cases[1].controller`),
/// matrix and dimensions.
#[derive(Debug, thiserror::Error)]
pub enum BundleError {
    /// The file cannot be read.
    #[error("cannot read bundle {}: {source}", path.display())]
    Read {
        /// The file.
        path: PathBuf,
        /// The I/O error.
        source: std::io::Error,
    },
    /// The file cannot be written.
    #[error("cannot write bundle {}: {source}", path.display())]
    Write {
        /// The file (or its temporary name).
        path: PathBuf,
        /// The I/O error.
        source: std::io::Error,
    },
    /// An error inside a bundle file.
    #[error("bundle {}: {source}", path.display())]
    InFile {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        source: Box<BundleError>,
    },
    /// Malformed JSON, a missing or unknown field, or a number out of range (e.g. `1e999`).
    #[error("invalid bundle JSON: {0}")]
    Json(String),
    /// A matrix with the wrong shape or a bad entry.
    #[error("{system}: matrix {matrix} {reason}")]
    Matrix {
        /// The system, e.g. `cases[1].controller`.
        system: String,
        /// `a`, `b`, `c` or `d`.
        matrix: &'static str,
        /// Shape expected and found, or the bad entry.
        reason: String,
    },
    /// A signal name a system may not have.
    #[error("{system}: unknown {kind} signal '{name}'; {allowed}")]
    UnknownSignal {
        /// The system.
        system: String,
        /// input or output.
        kind: &'static str,
        /// The name.
        name: String,
        /// What is allowed.
        allowed: String,
    },
    /// Any other problem of one system.
    #[error("{system}: {reason}")]
    System {
        /// The system.
        system: String,
        /// What is wrong.
        reason: String,
    },
    /// A bad top-level or parameter field.
    #[error("{field}: {reason}")]
    Field {
        /// The field, e.g. `evaluator.lambda_per_s`.
        field: String,
        /// What is wrong.
        reason: String,
    },
}

fn sys_err(system: &str, reason: impl Into<String>) -> BundleError {
    BundleError::System {
        system: system.to_string(),
        reason: reason.into(),
    }
}

fn field_err(field: &str, reason: impl Into<String>) -> BundleError {
    BundleError::Field {
        field: field.to_string(),
        reason: reason.into(),
    }
}

fn lti_err(system: &str, e: LtiError) -> BundleError {
    sys_err(system, e.to_string())
}

/// A system of a bundle: continuous or discrete (the time domain is in the JSON `dt`).
#[derive(Clone, Debug, PartialEq)]
pub enum System {
    /// `dt: null`.
    Continuous(StateSpace<Continuous>),
    /// `dt: <seconds>`.
    Discrete(StateSpace<Discrete>),
}

macro_rules! both {
    ($s:expr, $x:ident => $e:expr) => {
        match $s {
            System::Continuous($x) => $e,
            System::Discrete($x) => $e,
        }
    };
}

impl System {
    /// Input names.
    pub fn inputs(&self) -> &[String] {
        both!(self, s => s.inputs())
    }
    /// Output names.
    pub fn outputs(&self) -> &[String] {
        both!(self, s => s.outputs())
    }
    /// State names.
    pub fn states(&self) -> &[String] {
        both!(self, s => s.states())
    }
    /// Number of states n.
    pub fn n_states(&self) -> usize {
        both!(self, s => s.n_states())
    }
    /// Number of inputs m.
    pub fn n_inputs(&self) -> usize {
        both!(self, s => s.n_inputs())
    }
    /// Number of outputs p.
    pub fn n_outputs(&self) -> usize {
        both!(self, s => s.n_outputs())
    }
    /// A (n x n).
    pub fn a(&self) -> &Mat {
        both!(self, s => s.a())
    }
    /// B (n x m).
    pub fn b(&self) -> &Mat {
        both!(self, s => s.b())
    }
    /// C (p x n).
    pub fn c(&self) -> &Mat {
        both!(self, s => s.c())
    }
    /// D (p x m).
    pub fn d(&self) -> &Mat {
        both!(self, s => s.d())
    }
    /// Sample time [s]; `None` for continuous time.
    pub fn dt(&self) -> Option<f64> {
        match self {
            System::Continuous(_) => None,
            System::Discrete(s) => Some(s.time().dt),
        }
    }
}

/// One design case: a tip mass with its plant, MDF and GLA controller.
#[derive(Clone, Debug, PartialEq)]
pub struct DesignCase {
    /// Label used on the command line and in results, e.g. `450g`.
    pub label: String,
    /// Tip mass m_tip [kg].
    pub tip_mass_kg: f64,
    /// Plant P(m_tip), continuous.
    pub plant: StateSpace<Continuous>,
    /// Model detection filter Q_i (Eq. 16): inputs measured outputs and/or commands, one output r_i.
    pub mdf: Option<System>,
    /// GLA controller K_i: inputs measured outputs, outputs `u_ail`, `u_rud`.
    pub controller: Option<System>,
}

/// A plant of the mass grid used for varying and intermediate tip masses.
#[derive(Clone, Debug, PartialEq)]
pub struct GridPlant {
    /// Tip mass m_tip [kg].
    pub tip_mass_kg: f64,
    /// Plant P(m_tip), continuous, in the family's shared state basis.
    pub plant: StateSpace<Continuous>,
}

/// Residual evaluator of Eq. 19-20: `x_e' = -lambda x_e + r^2`, `r_e = beta x_e + alpha r^2`.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EvaluatorParams {
    /// alpha, weight of the instantaneous squared residual [-] (paper: 2), >= 0.
    pub alpha: f64,
    /// beta, weight of the filtered residual energy [-] (paper: 3), > 0.
    pub beta: f64,
    /// lambda, forgetting factor [1/s] (paper: 0.2), > 0.
    pub lambda_per_s: f64,
}

impl Default for EvaluatorParams {
    /// The paper's values alpha = 2, beta = 3, lambda = 0.2 1/s (paper §III.C, below Eq. 22).
    fn default() -> Self {
        EvaluatorParams {
            alpha: 2.0,
            beta: 3.0,
            lambda_per_s: 0.2,
        }
    }
}

/// Switching of Eq. 21-22: `s_i = H_lp s*_i` with `H_lp = omega0^2 / (s^2 + 2 zeta omega0 s + omega0^2)`.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SwitchingParams {
    /// omega_0, low-pass natural frequency [rad/s] (paper: 1).
    pub omega0_rad_s: f64,
    /// zeta, low-pass damping ratio [-] (paper: 1).
    pub zeta: f64,
    /// Case selected at t = 0, 0-based (paper: case 1, i.e. 0).
    pub initial_case: usize,
}

impl Default for SwitchingParams {
    /// The paper's omega_0 = 1 rad/s, zeta = 1, initialised to case 1.
    fn default() -> Self {
        SwitchingParams {
            omega0_rad_s: 1.0,
            zeta: 1.0,
            initial_case: 0,
        }
    }
}

/// How a bundle was made.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Provenance {
    /// The program and version that wrote it, e.g. `gustsweep 0.1.0 sweep synth`.
    #[serde(default)]
    pub generator: String,
    /// Free text: model, options, sources.
    #[serde(default)]
    pub description: String,
    /// Any further keys (kept on load and written back on save).
    #[serde(flatten)]
    pub extra: BTreeMap<String, Value>,
}

/// The serialised set of systems of one sweep.
#[derive(Clone, Debug, PartialEq)]
pub struct Bundle {
    /// Name recorded in `run.json`.
    pub name: String,
    /// True airspeed U_inf of the linearisation [m/s].
    pub airspeed_mps: f64,
    /// Design cases (the paper's three mass cases).
    pub cases: Vec<DesignCase>,
    /// Plant family on a tip-mass grid, sorted by mass, containing every design-case mass.
    pub mass_grid: Vec<GridPlant>,
    /// Residual evaluator parameters.
    pub evaluator: EvaluatorParams,
    /// Switching parameters.
    pub switching: SwitchingParams,
    /// One controller for every case (the robust baseline beside MMAC; `--controller robust`).
    pub robust_controller: Option<System>,
    /// Provenance.
    pub provenance: Provenance,
}

// ------------------------------------------------------------------------------------------------
// JSON input

fn default_version() -> u32 {
    BUNDLE_FORMAT_VERSION
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct BundleIn {
    #[serde(default = "default_version")]
    version: u32,
    name: String,
    airspeed_mps: f64,
    cases: Vec<CaseIn>,
    #[serde(default)]
    mass_grid: Option<Vec<GridIn>>,
    #[serde(default)]
    evaluator: EvaluatorParams,
    #[serde(default)]
    switching: SwitchingParams,
    #[serde(default)]
    robust_controller: Option<SystemIn>,
    #[serde(default)]
    provenance: Provenance,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct CaseIn {
    label: String,
    tip_mass_kg: f64,
    plant: SystemIn,
    #[serde(default)]
    mdf: Option<SystemIn>,
    #[serde(default)]
    controller: Option<SystemIn>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct GridIn {
    tip_mass_kg: f64,
    plant: SystemIn,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct SystemIn {
    a: Value,
    b: Value,
    c: Value,
    d: Value,
    inputs: Vec<String>,
    outputs: Vec<String>,
    #[serde(default)]
    states: Option<Vec<String>>,
    #[serde(default)]
    dt: Option<f64>,
}

fn json_kind(v: &Value) -> String {
    match v {
        Value::Null => "null".to_string(),
        Value::Bool(b) => format!("the boolean {b}"),
        Value::Number(n) => format!("the number {n}"),
        Value::String(s) => format!("the string {:?}", s),
        Value::Array(_) => "an array".to_string(),
        Value::Object(_) => "an object".to_string(),
    }
}

fn entry(
    v: &Value,
    system: &str,
    matrix: &'static str,
    i: usize,
    j: usize,
) -> Result<f64, BundleError> {
    match v.as_f64() {
        Some(x) if x.is_finite() => Ok(x),
        _ => Err(BundleError::Matrix {
            system: system.to_string(),
            matrix,
            reason: format!(
                "entry ({i}, {j}) (0-based row, column) is {}, expected a finite number",
                json_kind(v)
            ),
        }),
    }
}

/// Reads matrix `matrix` of `system` with the shape `rows` x `cols` implied by the signal names.
fn matrix_from_json(
    v: &Value,
    rows: usize,
    cols: usize,
    meaning: &str,
    system: &str,
    matrix: &'static str,
) -> Result<Mat, BundleError> {
    let bad = |what: String| BundleError::Matrix {
        system: system.to_string(),
        matrix,
        reason: format!("must be {rows}x{cols} ({meaning}) but {what}"),
    };
    let mut m = Mat::zeros(rows, cols);
    match v {
        Value::Number(_) => {
            if rows == 1 && cols == 1 {
                m[(0, 0)] = entry(v, system, matrix, 0, 0)?;
            } else {
                return Err(bad("is a single number".into()));
            }
        }
        Value::Array(items) if items.is_empty() => {
            if rows * cols != 0 {
                return Err(bad("is empty".into()));
            }
        }
        Value::Array(items) if items.iter().all(Value::is_array) => {
            if items.len() != rows {
                return Err(bad(format!("has {} rows", items.len())));
            }
            for (i, row) in items.iter().enumerate() {
                let row = row.as_array().expect("checked: every item is an array");
                if row.len() != cols {
                    return Err(bad(format!("row {i} has {} entries", row.len())));
                }
                for (j, x) in row.iter().enumerate() {
                    m[(i, j)] = entry(x, system, matrix, i, j)?;
                }
            }
        }
        Value::Array(items) if !items.iter().any(Value::is_array) => {
            // A flat list (MATLAB jsonencode of a row or column vector): unambiguous only when the
            // implied shape has one row or one column.
            if rows == 1 && items.len() == cols {
                for (j, x) in items.iter().enumerate() {
                    m[(0, j)] = entry(x, system, matrix, 0, j)?;
                }
            } else if cols == 1 && items.len() == rows {
                for (i, x) in items.iter().enumerate() {
                    m[(i, 0)] = entry(x, system, matrix, i, 0)?;
                }
            } else {
                return Err(bad(format!(
                    "is a flat list of {} entries (write an array of rows)",
                    items.len()
                )));
            }
        }
        Value::Array(_) => return Err(bad("mixes rows and single entries".into())),
        other => return Err(bad(format!("is {}", json_kind(other)))),
    }
    Ok(m)
}

fn system_from_json(s: SystemIn, at: &str) -> Result<System, BundleError> {
    let n_from_a = match &s.a {
        Value::Array(rows) if rows.is_empty() => 0,
        Value::Array(rows) if rows.iter().all(Value::is_array) => rows.len(),
        Value::Array(rows) if rows.len() == 1 && !rows[0].is_array() => 1,
        Value::Number(_) => 1,
        other => {
            return Err(BundleError::Matrix {
                system: at.to_string(),
                matrix: "a",
                reason: format!(
                    "must be an array of n rows of n entries, but is {}",
                    match other {
                        Value::Array(v) => format!("a flat list of {} entries", v.len()),
                        o => json_kind(o),
                    }
                ),
            })
        }
    };
    let n = match &s.states {
        Some(st) if st.len() != n_from_a => {
            return Err(sys_err(
                at,
                format!(
                    "'states' lists {} names but matrix a has {n_from_a} rows",
                    st.len()
                ),
            ))
        }
        _ => n_from_a,
    };
    let (m, p) = (s.inputs.len(), s.outputs.len());
    let a = matrix_from_json(&s.a, n, n, "states x states", at, "a")?;
    let b = matrix_from_json(&s.b, n, m, "states x inputs", at, "b")?;
    let c = matrix_from_json(&s.c, p, n, "outputs x states", at, "c")?;
    let d = matrix_from_json(&s.d, p, m, "outputs x inputs", at, "d")?;
    fn finish<T: crate::lti::TimeDomain>(
        ss: Result<StateSpace<T>, LtiError>,
        s: &SystemIn,
        at: &str,
    ) -> Result<StateSpace<T>, BundleError> {
        let mut ss = ss
            .and_then(|x| x.named(&s.inputs, &s.outputs))
            .map_err(|e| lti_err(at, e))?;
        if let Some(st) = &s.states {
            ss = ss.with_state_names(st).map_err(|e| lti_err(at, e))?;
        }
        Ok(ss)
    }
    Ok(match s.dt {
        None => System::Continuous(finish(StateSpace::new(a, b, c, d, Continuous), &s, at)?),
        Some(dt) => System::Discrete(finish(
            StateSpace::new(a, b, c, d, Discrete { dt }),
            &s,
            at,
        )?),
    })
}

fn plant_from_json(s: SystemIn, at: &str) -> Result<StateSpace<Continuous>, BundleError> {
    match system_from_json(s, at)? {
        System::Continuous(p) => Ok(p),
        System::Discrete(_) => Err(sys_err(at, "a plant must be continuous (dt: null)")),
    }
}

// ------------------------------------------------------------------------------------------------
// JSON output: a small writer so that each matrix row sits on one line.

enum J {
    Null,
    Bool(bool),
    Int(u64),
    Num(f64),
    Str(String),
    Arr(Vec<J>),
    Obj(Vec<(String, J)>),
}

impl J {
    fn from_value(v: &Value) -> J {
        match v {
            Value::Null => J::Null,
            Value::Bool(b) => J::Bool(*b),
            Value::Number(n) => match n.as_u64() {
                Some(u) => J::Int(u),
                None => J::Num(n.as_f64().unwrap_or(0.0)),
            },
            Value::String(s) => J::Str(s.clone()),
            Value::Array(a) => J::Arr(a.iter().map(J::from_value).collect()),
            Value::Object(o) => J::Obj(
                o.iter()
                    .map(|(k, v)| (k.clone(), J::from_value(v)))
                    .collect(),
            ),
        }
    }

    fn is_scalar(&self) -> bool {
        !matches!(self, J::Arr(_) | J::Obj(_))
    }

    fn write(&self, indent: usize, out: &mut String) {
        let pad = |k: usize| " ".repeat(k);
        match self {
            J::Null => out.push_str("null"),
            J::Int(u) => {
                let _ = write!(out, "{u}");
            }
            J::Num(x) => out.push_str(&serde_json::to_string(x).expect("finite f64 serialises")),
            J::Bool(b) => out.push_str(if *b { "true" } else { "false" }),
            J::Str(s) => out.push_str(&serde_json::to_string(s).expect("string serialises")),
            J::Arr(items) if items.is_empty() => out.push_str("[]"),
            J::Arr(items) if items.iter().all(J::is_scalar) => {
                out.push('[');
                for (i, x) in items.iter().enumerate() {
                    if i > 0 {
                        out.push_str(", ");
                    }
                    x.write(indent, out);
                }
                out.push(']');
            }
            J::Arr(items) => {
                out.push_str("[\n");
                for (i, x) in items.iter().enumerate() {
                    out.push_str(&pad(indent + 2));
                    x.write(indent + 2, out);
                    out.push_str(if i + 1 < items.len() { ",\n" } else { "\n" });
                }
                out.push_str(&pad(indent));
                out.push(']');
            }
            J::Obj(kv) if kv.is_empty() => out.push_str("{}"),
            J::Obj(kv) => {
                out.push_str("{\n");
                for (i, (k, v)) in kv.iter().enumerate() {
                    out.push_str(&pad(indent + 2));
                    out.push_str(&serde_json::to_string(k).expect("key serialises"));
                    out.push_str(": ");
                    v.write(indent + 2, out);
                    out.push_str(if i + 1 < kv.len() { ",\n" } else { "\n" });
                }
                out.push_str(&pad(indent));
                out.push('}');
            }
        }
    }
}

fn obj(kv: Vec<(&str, J)>) -> J {
    J::Obj(kv.into_iter().map(|(k, v)| (k.to_string(), v)).collect())
}

fn strs(v: &[String]) -> J {
    J::Arr(v.iter().map(|s| J::Str(s.clone())).collect())
}

fn mat_json(m: &Mat) -> J {
    J::Arr(
        (0..m.nrows())
            .map(|i| J::Arr((0..m.ncols()).map(|j| J::Num(m[(i, j)])).collect()))
            .collect(),
    )
}

fn ss_json<T: crate::lti::TimeDomain>(s: &StateSpace<T>) -> J {
    obj(vec![
        ("a", mat_json(s.a())),
        ("b", mat_json(s.b())),
        ("c", mat_json(s.c())),
        ("d", mat_json(s.d())),
        ("inputs", strs(s.inputs())),
        ("outputs", strs(s.outputs())),
        ("states", strs(s.states())),
        ("dt", s.time().sample_time().map_or(J::Null, J::Num)),
    ])
}

/// Controller inputs are measured outputs, its outputs exactly the commands.
fn check_controller(k: &System, at: &str) -> Result<(), BundleError> {
    let at = at.to_string();
    for n in k.inputs() {
        if !MEASURED_OUTPUTS.contains(&n.as_str()) {
            return Err(BundleError::UnknownSignal {
                system: at,
                kind: "input",
                name: n.clone(),
                allowed: format!(
                    "controller inputs are measured outputs: {}",
                    MEASURED_OUTPUTS.join(", ")
                ),
            });
        }
    }
    for n in k.outputs() {
        if !COMMANDS.contains(&n.as_str()) {
            return Err(BundleError::UnknownSignal {
                system: at,
                kind: "output",
                name: n.clone(),
                allowed: format!(
                    "controller outputs are exactly the commands {}",
                    COMMANDS.join(", ")
                ),
            });
        }
    }
    if k.n_outputs() != COMMANDS.len() {
        return Err(sys_err(
            &at,
            format!(
                "a controller has exactly the outputs {} (any order), got [{}]",
                COMMANDS.join(", "),
                k.outputs().join(", ")
            ),
        ));
    }
    Ok(())
}

fn system_json(s: &System) -> J {
    both!(s, x => ss_json(x))
}

// ------------------------------------------------------------------------------------------------

fn check_plant_signals(p: &StateSpace<Continuous>, at: &str) -> Result<(), BundleError> {
    for (kind, names, required) in [
        ("input", p.inputs(), &PLANT_INPUTS[..]),
        ("output", p.outputs(), &PLANT_OUTPUTS[..]),
    ] {
        for n in names {
            if !required.contains(&n.as_str()) {
                return Err(BundleError::UnknownSignal {
                    system: at.to_string(),
                    kind,
                    name: n.clone(),
                    allowed: format!("plant {kind}s are {}", required.join(", ")),
                });
            }
        }
        for r in required {
            if !names.iter().any(|n| n == r) {
                return Err(sys_err(
                    at,
                    format!(
                        "missing plant {kind} '{r}' (a plant has {kind}s {})",
                        required.join(", ")
                    ),
                ));
            }
        }
    }
    Ok(())
}

fn check_same_family(
    p: &StateSpace<Continuous>,
    at: &str,
    r: &StateSpace<Continuous>,
    rat: &str,
) -> Result<(), BundleError> {
    if p.n_states() != r.n_states() {
        return Err(sys_err(
            at,
            format!(
                "{} states but {rat} has {} (all plants must share one state basis)",
                p.n_states(),
                r.n_states()
            ),
        ));
    }
    for (kind, a, b) in [
        ("inputs", p.inputs(), r.inputs()),
        ("outputs", p.outputs(), r.outputs()),
        ("states", p.states(), r.states()),
    ] {
        if a != b {
            return Err(sys_err(
                at,
                format!("{kind} [{}] differ from those of {rat} [{}] (same names in the same order required)", a.join(", "), b.join(", ")),
            ));
        }
    }
    Ok(())
}

/// First entry where two equally shaped plants differ by more than 1e-9 relative to the matrix scale.
fn plant_difference(p: &StateSpace<Continuous>, q: &StateSpace<Continuous>) -> Option<String> {
    for (name, x, y) in [
        ("a", p.a(), q.a()),
        ("b", p.b(), q.b()),
        ("c", p.c(), q.c()),
        ("d", p.d(), q.d()),
    ] {
        let scale = 1.0 + x.amax().max(y.amax());
        for i in 0..x.nrows() {
            for j in 0..x.ncols() {
                if (x[(i, j)] - y[(i, j)]).abs() > 1e-9 * scale {
                    return Some(format!(
                        "matrix {name} entry ({i}, {j}): {} vs {}",
                        x[(i, j)],
                        y[(i, j)]
                    ));
                }
            }
        }
    }
    None
}

fn check_label(label: &str, at: &str) -> Result<(), BundleError> {
    let t = label.trim();
    if t.is_empty() || t != label {
        return Err(field_err(
            at,
            format!("label '{label}' must be non-empty without surrounding spaces"),
        ));
    }
    if label.contains([',', ':', '"'])
        || label.parse::<usize>().is_ok()
        || ["all", "none"].contains(&label.to_ascii_lowercase().as_str())
    {
        return Err(field_err(
            at,
            format!("label '{label}' must not contain ',', ':' or '\"', be a number, 'all' or 'none' (it is used in --cases lists)"),
        ));
    }
    Ok(())
}

impl Bundle {
    /// Parses and validates bundle JSON text.
    pub fn from_json_str(json: &str) -> Result<Bundle, BundleError> {
        let raw: BundleIn =
            serde_json::from_str(json).map_err(|e| BundleError::Json(e.to_string()))?;
        if raw.version != BUNDLE_FORMAT_VERSION {
            return Err(field_err(
                "version",
                format!(
                    "format version {} is not supported (expected {BUNDLE_FORMAT_VERSION})",
                    raw.version
                ),
            ));
        }
        let mut cases = Vec::with_capacity(raw.cases.len());
        for (i, c) in raw.cases.into_iter().enumerate() {
            let at = format!("cases[{i}]");
            let plant = plant_from_json(c.plant, &format!("{at}.plant"))?;
            let mdf = c
                .mdf
                .map(|s| system_from_json(s, &format!("{at}.mdf")))
                .transpose()?;
            let controller = c
                .controller
                .map(|s| system_from_json(s, &format!("{at}.controller")))
                .transpose()?;
            cases.push(DesignCase {
                label: c.label,
                tip_mass_kg: c.tip_mass_kg,
                plant,
                mdf,
                controller,
            });
        }
        let mass_grid = match raw.mass_grid {
            Some(g) => g
                .into_iter()
                .enumerate()
                .map(|(j, gp)| {
                    Ok(GridPlant {
                        tip_mass_kg: gp.tip_mass_kg,
                        plant: plant_from_json(gp.plant, &format!("mass_grid[{j}].plant"))?,
                    })
                })
                .collect::<Result<Vec<_>, BundleError>>()?,
            None => {
                // Default grid: the design cases sorted by tip mass.
                let mut g: Vec<GridPlant> = cases
                    .iter()
                    .map(|c| GridPlant {
                        tip_mass_kg: c.tip_mass_kg,
                        plant: c.plant.clone(),
                    })
                    .collect();
                g.sort_by(|a, b| a.tip_mass_kg.total_cmp(&b.tip_mass_kg));
                g
            }
        };
        let b = Bundle {
            name: raw.name,
            airspeed_mps: raw.airspeed_mps,
            cases,
            mass_grid,
            evaluator: raw.evaluator,
            switching: raw.switching,
            robust_controller: raw
                .robust_controller
                .map(|s| system_from_json(s, "robust_controller"))
                .transpose()?,
            provenance: raw.provenance,
        };
        b.validate()?;
        Ok(b)
    }

    /// Reads, parses and validates a bundle file; errors name the file.
    pub fn load(path: &Path) -> Result<Bundle, BundleError> {
        Ok(Self::load_with_sha256(path)?.0)
    }

    /// [`Bundle::load`], also returning the SHA-256 (hex) of the file's bytes for `run.json`.
    pub fn load_with_sha256(path: &Path) -> Result<(Bundle, String), BundleError> {
        let text = std::fs::read_to_string(path).map_err(|source| BundleError::Read {
            path: path.to_path_buf(),
            source,
        })?;
        let b = Self::from_json_str(&text).map_err(|e| BundleError::InFile {
            path: path.to_path_buf(),
            source: Box::new(e),
        })?;
        Ok((b, Self::sha256_hex(&text)))
    }

    /// SHA-256 of JSON text, lower-case hex (64 characters).
    pub fn sha256_hex(json: &str) -> String {
        let digest = Sha256::digest(json.as_bytes());
        let mut s = String::with_capacity(64);
        for byte in digest {
            let _ = write!(s, "{byte:02x}");
        }
        s
    }

    /// The canonical JSON text (matrices as arrays of rows, one row per line). Does not validate.
    pub fn to_json_string(&self) -> String {
        let cases = J::Arr(
            self.cases
                .iter()
                .map(|c| {
                    obj(vec![
                        ("label", J::Str(c.label.clone())),
                        ("tip_mass_kg", J::Num(c.tip_mass_kg)),
                        ("plant", ss_json(&c.plant)),
                        ("mdf", c.mdf.as_ref().map_or(J::Null, system_json)),
                        (
                            "controller",
                            c.controller.as_ref().map_or(J::Null, system_json),
                        ),
                    ])
                })
                .collect(),
        );
        let grid = J::Arr(
            self.mass_grid
                .iter()
                .map(|g| {
                    obj(vec![
                        ("tip_mass_kg", J::Num(g.tip_mass_kg)),
                        ("plant", ss_json(&g.plant)),
                    ])
                })
                .collect(),
        );
        let e = &self.evaluator;
        let s = &self.switching;
        let mut prov = vec![
            (
                "generator".to_string(),
                J::Str(self.provenance.generator.clone()),
            ),
            (
                "description".to_string(),
                J::Str(self.provenance.description.clone()),
            ),
        ];
        for (k, v) in &self.provenance.extra {
            prov.push((k.clone(), J::from_value(v)));
        }
        let top = obj(vec![
            ("version", J::Int(BUNDLE_FORMAT_VERSION as u64)),
            ("name", J::Str(self.name.clone())),
            ("airspeed_mps", J::Num(self.airspeed_mps)),
            (
                "evaluator",
                obj(vec![
                    ("alpha", J::Num(e.alpha)),
                    ("beta", J::Num(e.beta)),
                    ("lambda_per_s", J::Num(e.lambda_per_s)),
                ]),
            ),
            (
                "switching",
                obj(vec![
                    ("omega0_rad_s", J::Num(s.omega0_rad_s)),
                    ("zeta", J::Num(s.zeta)),
                    ("initial_case", J::Int(s.initial_case as u64)),
                ]),
            ),
            (
                "robust_controller",
                self.robust_controller.as_ref().map_or(J::Null, system_json),
            ),
            ("provenance", J::Obj(prov)),
            ("cases", cases),
            ("mass_grid", grid),
        ]);
        let mut out = String::new();
        top.write(0, &mut out);
        out.push('\n');
        out
    }

    /// Validates, then writes the canonical JSON to a temporary name in the same directory and
    /// renames it onto `path`. Returns the SHA-256 of the written text.
    pub fn save(&self, path: &Path) -> Result<String, BundleError> {
        self.validate()?;
        let json = self.to_json_string();
        crate::io::write_atomic(path, json.as_bytes()).map_err(|e| {
            let (crate::io::WriteError::CreateDir { path, source }
            | crate::io::WriteError::Write { path, source }) = e;
            BundleError::Write { path, source }
        })?;
        Ok(Self::sha256_hex(&json))
    }

    /// Design-case labels in order.
    pub fn case_labels(&self) -> Vec<String> {
        self.cases.iter().map(|c| c.label.clone()).collect()
    }

    /// Design-case tip masses [kg] in order.
    pub fn case_masses_kg(&self) -> Vec<f64> {
        self.cases.iter().map(|c| c.tip_mass_kg).collect()
    }

    /// Tip masses of the mass grid [kg], increasing.
    pub fn grid_masses_kg(&self) -> Vec<f64> {
        self.mass_grid.iter().map(|g| g.tip_mass_kg).collect()
    }

    /// Smallest and largest tip mass of the grid [kg] (NaN, NaN for an empty grid).
    pub fn grid_range_kg(&self) -> (f64, f64) {
        match (self.mass_grid.first(), self.mass_grid.last()) {
            (Some(a), Some(b)) => (a.tip_mass_kg, b.tip_mass_kg),
            _ => (f64::NAN, f64::NAN),
        }
    }

    /// True when every design case has a GLA controller.
    pub fn has_controllers(&self) -> bool {
        !self.cases.is_empty() && self.cases.iter().all(|c| c.controller.is_some())
    }

    /// True when every design case has an MDF.
    pub fn has_mdfs(&self) -> bool {
        !self.cases.is_empty() && self.cases.iter().all(|c| c.mdf.is_some())
    }

    /// Checks everything that the types do not: positive airspeed; case labels and masses; every
    /// plant has exactly the plant signals and all plants (cases and grid) share the state count and
    /// the signal names; the mass grid increases strictly and contains every design-case mass with the
    /// same plant; MDF inputs are measured outputs or commands and an MDF has one output; controller
    /// inputs are measured outputs and its outputs are exactly `u_ail`, `u_rud`; evaluator and
    /// switching parameters in range. Errors name the system or field.
    pub fn validate(&self) -> Result<(), BundleError> {
        if self.name.trim().is_empty() {
            return Err(field_err("name", "must not be empty"));
        }
        if !(self.airspeed_mps.is_finite() && self.airspeed_mps > 0.0) {
            return Err(field_err(
                "airspeed_mps",
                format!("must be positive, got {} m/s", self.airspeed_mps),
            ));
        }
        if self.cases.is_empty() {
            return Err(field_err(
                "cases",
                "a bundle needs at least one design case",
            ));
        }
        for (i, c) in self.cases.iter().enumerate() {
            let at = format!("cases[{i}]");
            check_label(&c.label, &format!("{at}.label"))?;
            if self.cases[..i].iter().any(|o| o.label == c.label) {
                return Err(field_err(
                    &format!("{at}.label"),
                    format!("label '{}' is used twice", c.label),
                ));
            }
            if !(c.tip_mass_kg.is_finite() && c.tip_mass_kg >= 0.0) {
                return Err(field_err(
                    &format!("{at}.tip_mass_kg"),
                    format!("must be >= 0 kg, got {}", c.tip_mass_kg),
                ));
            }
            if let Some(o) = self.cases[..i]
                .iter()
                .position(|o| (o.tip_mass_kg - c.tip_mass_kg).abs() <= MASS_TOLERANCE_KG)
            {
                return Err(field_err(
                    &format!("{at}.tip_mass_kg"),
                    format!("{} kg is also the mass of cases[{o}]", c.tip_mass_kg),
                ));
            }
        }
        // Plant family.
        let reference = &self.cases[0].plant;
        for (i, c) in self.cases.iter().enumerate() {
            let at = format!("cases[{i}].plant");
            check_plant_signals(&c.plant, &at)?;
            check_same_family(&c.plant, &at, reference, "cases[0].plant")?;
        }
        if self.mass_grid.is_empty() {
            return Err(field_err(
                "mass_grid",
                "must not be empty (omit it to use the design cases)",
            ));
        }
        for (j, g) in self.mass_grid.iter().enumerate() {
            let at = format!("mass_grid[{j}].plant");
            if !(g.tip_mass_kg.is_finite() && g.tip_mass_kg >= 0.0) {
                return Err(field_err(
                    &format!("mass_grid[{j}].tip_mass_kg"),
                    format!("must be >= 0 kg, got {}", g.tip_mass_kg),
                ));
            }
            if j > 0 && g.tip_mass_kg <= self.mass_grid[j - 1].tip_mass_kg {
                return Err(field_err(
                    "mass_grid",
                    format!(
                        "tip masses must increase strictly: mass_grid[{}] = {} kg, mass_grid[{j}] = {} kg",
                        j - 1,
                        self.mass_grid[j - 1].tip_mass_kg,
                        g.tip_mass_kg
                    ),
                ));
            }
            check_plant_signals(&g.plant, &at)?;
            check_same_family(&g.plant, &at, reference, "cases[0].plant")?;
        }
        for (i, c) in self.cases.iter().enumerate() {
            let Some(j) = self
                .mass_grid
                .iter()
                .position(|g| (g.tip_mass_kg - c.tip_mass_kg).abs() <= MASS_TOLERANCE_KG)
            else {
                return Err(field_err(
                    "mass_grid",
                    format!(
                        "does not contain the tip mass {} kg of cases[{i}] ('{}')",
                        c.tip_mass_kg, c.label
                    ),
                ));
            };
            if let Some(diff) = plant_difference(&self.mass_grid[j].plant, &c.plant) {
                return Err(sys_err(
                    &format!("mass_grid[{j}].plant"),
                    format!(
                        "differs from cases[{i}].plant at the same tip mass {} kg: {diff}",
                        c.tip_mass_kg
                    ),
                ));
            }
        }
        // MDFs and controllers.
        let mut mdf_inputs: Vec<&str> = MEASURED_OUTPUTS.to_vec();
        mdf_inputs.extend(COMMANDS);
        for (i, c) in self.cases.iter().enumerate() {
            if let Some(q) = &c.mdf {
                let at = format!("cases[{i}].mdf");
                for n in q.inputs() {
                    if !mdf_inputs.contains(&n.as_str()) {
                        return Err(BundleError::UnknownSignal {
                            system: at,
                            kind: "input",
                            name: n.clone(),
                            allowed: format!(
                                "MDF inputs are measured outputs or commands: {}",
                                mdf_inputs.join(", ")
                            ),
                        });
                    }
                }
                if q.n_inputs() == 0 {
                    return Err(sys_err(&at, "an MDF needs at least one input"));
                }
                if q.n_outputs() != 1 {
                    return Err(sys_err(
                        &at,
                        format!(
                            "an MDF has exactly one output (the residual r_i), got {}",
                            q.n_outputs()
                        ),
                    ));
                }
            }
            if let Some(k) = &c.controller {
                check_controller(k, &format!("cases[{i}].controller"))?;
            }
        }
        if let Some(k) = &self.robust_controller {
            check_controller(k, "robust_controller")?;
        }
        // Parameters (paper Eq. 19: alpha >= 0, beta > 0, lambda > 0).
        let e = &self.evaluator;
        let pos = |x: f64| x.is_finite() && x > 0.0;
        if !(e.alpha.is_finite() && e.alpha >= 0.0) {
            return Err(field_err(
                "evaluator.alpha",
                format!("must be >= 0, got {}", e.alpha),
            ));
        }
        if !pos(e.beta) {
            return Err(field_err(
                "evaluator.beta",
                format!("must be > 0, got {}", e.beta),
            ));
        }
        if !pos(e.lambda_per_s) {
            return Err(field_err(
                "evaluator.lambda_per_s",
                format!("must be > 0 1/s, got {}", e.lambda_per_s),
            ));
        }
        let s = &self.switching;
        if !pos(s.omega0_rad_s) {
            return Err(field_err(
                "switching.omega0_rad_s",
                format!("must be > 0 rad/s, got {}", s.omega0_rad_s),
            ));
        }
        if !pos(s.zeta) {
            return Err(field_err(
                "switching.zeta",
                format!("must be > 0, got {}", s.zeta),
            ));
        }
        if s.initial_case >= self.cases.len() {
            return Err(field_err(
                "switching.initial_case",
                format!(
                    "{} is not a case index (0-based; the bundle has {} cases)",
                    s.initial_case,
                    self.cases.len()
                ),
            ));
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde_json::json;

    fn sys(v: Value) -> SystemIn {
        serde_json::from_value(v).unwrap()
    }

    #[test]
    fn zero_state_static_gain_in_every_spelling() {
        // y = D u with n = 0: a = [], b = [], c = [] or p empty rows, d full.
        for c in [json!([]), json!([[], []])] {
            let s = system_from_json(
                sys(json!({"a": [], "b": [], "c": c, "d": [[1.0, 2.0], [3.0, 4.0]], "inputs": ["x", "y"], "outputs": ["p", "q"], "dt": null})),
                "t",
            )
            .unwrap();
            assert_eq!(s.n_states(), 0);
            assert_eq!(s.c().shape(), (2, 0));
            assert_eq!(s.d()[(1, 0)], 3.0);
        }
        // Canonical output: b = [] (0 rows), c = two empty rows.
        let s = StateSpace::gain(
            Mat::from_row_slice(2, 1, &[1.0, 2.0]),
            Continuous,
            &["u"],
            &["p", "q"],
        )
        .unwrap();
        let mut out = String::new();
        ss_json(&s).write(0, &mut out);
        let v: Value = serde_json::from_str(&out).unwrap();
        assert_eq!(v["b"], json!([]));
        assert_eq!(v["c"], json!([[], []]));
        assert_eq!(v["d"], json!([[1.0], [2.0]]));
    }

    #[test]
    fn matlab_style_scalars_and_vectors() {
        // 1 state, 1 input, 2 outputs: a scalar, b scalar, c column as a flat list, d column flat.
        let s = system_from_json(
            sys(json!({"a": -2.0, "b": [1.5], "c": [1.0, 2.0], "d": [0.0, 0.5], "inputs": ["u"], "outputs": ["y", "z"]})),
            "t",
        )
        .unwrap();
        assert_eq!(s.a()[(0, 0)], -2.0);
        assert_eq!(s.c()[(1, 0)], 2.0);
        assert_eq!(s.d()[(1, 0)], 0.5);
        assert_eq!(s.dt(), None);
        // A 2-state a as a flat list is ambiguous: refused.
        let e = system_from_json(sys(json!({"a": [1.0, 2.0, 3.0, 4.0], "b": [], "c": [], "d": [], "inputs": [], "outputs": []})), "t")
            .unwrap_err()
            .to_string();
        assert!(e.contains("matrix a"), "{e}");
    }

    #[test]
    fn shape_errors_name_system_matrix_and_dims() {
        let base = json!({"a": [[0.0, 1.0], [-1.0, -0.5]], "b": [[0.0], [1.0]], "c": [[1.0, 0.0]], "d": [[0.0]],
                          "inputs": ["u"], "outputs": ["y"], "dt": 0.01});
        assert_eq!(
            system_from_json(sys(base.clone()), "k").unwrap().dt(),
            Some(0.01)
        );
        let cases = [
            (
                "b",
                json!([[0.0, 1.0], [1.0, 1.0]]),
                "matrix b must be 2x1 (states x inputs) but row 0 has 2 entries",
            ),
            (
                "c",
                json!([[1.0, 0.0], [0.0, 1.0]]),
                "matrix c must be 1x2 (outputs x states) but has 2 rows",
            ),
            (
                "a",
                json!([[0.0, 1.0], [-1.0]]),
                "matrix a must be 2x2 (states x states) but row 1 has 1 entries",
            ),
            (
                "d",
                json!([]),
                "matrix d must be 1x1 (outputs x inputs) but is empty",
            ),
            (
                "d",
                json!([["NaN"]]),
                "matrix d entry (0, 0) (0-based row, column) is the string \"NaN\"",
            ),
            (
                "b",
                json!([[null], [1.0]]),
                "matrix b entry (0, 0) (0-based row, column) is null",
            ),
            (
                "c",
                json!("eye"),
                "matrix c must be 1x2 (outputs x states) but is the string \"eye\"",
            ),
            ("dt", json!(-1.0), "sample time"),
            (
                "states",
                json!(["x1"]),
                "'states' lists 1 names but matrix a has 2 rows",
            ),
        ];
        for (key, val, msg) in cases {
            let mut v = base.clone();
            v[key] = val;
            // Keep names consistent for the duplicate-name case.
            let e = match serde_json::from_value::<SystemIn>(v) {
                Ok(s) => system_from_json(s, "cases[1].controller")
                    .unwrap_err()
                    .to_string(),
                Err(e) => e.to_string(),
            };
            assert!(
                e.starts_with("cases[1].controller") && e.contains(msg),
                "{key}: {e}"
            );
        }
        let mut v = base.clone();
        v["outputs"] = json!(["y", "y"]);
        v["c"] = json!([[1.0, 0.0], [0.0, 1.0]]);
        v["d"] = json!([[0.0], [0.0]]);
        let e = system_from_json(sys(v), "cases[1].controller")
            .unwrap_err()
            .to_string();
        assert!(
            e.starts_with("cases[1].controller") && e.contains("duplicate output name 'y'"),
            "{e}"
        );
    }

    #[test]
    fn sha256_known_answer() {
        // FIPS 180-2 / NIST test vector: SHA-256("abc").
        assert_eq!(
            Bundle::sha256_hex("abc"),
            "ba7816bf8f01cfea414140de5dae2223b00361a396177a9cb410ff61f20015ad"
        );
    }
}
