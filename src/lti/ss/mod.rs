//! State-space systems with the time domain in the type and named signals.
//!
//! `StateSpace<Continuous>` is `x' = A x + B u, y = C x + D u`;
//! `StateSpace<Discrete>` is `x[k+1] = A x[k] + B u[k], y[k] = C x[k] + D u[k]` with sample time `dt` [s].
//! Construction validates every dimension and refuses non-finite entries; errors name the matrix.

pub(super) mod interconnect;

use super::{LtiError, Mat};
use std::fmt::Debug;

/// The time domain of a system: continuous, or discrete with a sample time.
pub trait TimeDomain: Copy + Clone + Debug + PartialEq + Send + Sync + 'static {
    /// Sample time [s]; `None` for continuous time.
    fn sample_time(&self) -> Option<f64>;
    /// Checks that two systems can be interconnected (same domain, same sample time).
    fn check_compatible(&self, other: &Self) -> Result<(), LtiError>;
}

/// Continuous time.
#[derive(Copy, Clone, Debug, PartialEq)]
pub struct Continuous;

/// Discrete time with sample time `dt` [s].
#[derive(Copy, Clone, Debug, PartialEq)]
pub struct Discrete {
    /// Sample time [s].
    pub dt: f64,
}

impl TimeDomain for Continuous {
    fn sample_time(&self) -> Option<f64> {
        None
    }
    fn check_compatible(&self, _other: &Self) -> Result<(), LtiError> {
        Ok(())
    }
}

impl TimeDomain for Discrete {
    fn sample_time(&self) -> Option<f64> {
        Some(self.dt)
    }
    fn check_compatible(&self, other: &Self) -> Result<(), LtiError> {
        // Sample times are compared with a relative tolerance: 0.002 and 2e-3 computed two ways agree.
        if (self.dt - other.dt).abs() > 1e-12 * self.dt.abs().max(other.dt.abs()) {
            return Err(LtiError::SampleTimeMismatch {
                left: self.dt,
                right: other.dt,
            });
        }
        Ok(())
    }
}

/// A linear time-invariant system in state-space form with named inputs, outputs and states.
#[derive(Clone, Debug, PartialEq)]
pub struct StateSpace<T: TimeDomain> {
    a: Mat,
    b: Mat,
    c: Mat,
    d: Mat,
    inputs: Vec<String>,
    outputs: Vec<String>,
    states: Vec<String>,
    time: T,
}

fn default_names(prefix: &str, n: usize) -> Vec<String> {
    (1..=n).map(|i| format!("{prefix}{i}")).collect()
}

fn check_names(kind: &'static str, names: &[String], n: usize) -> Result<(), LtiError> {
    if names.len() != n {
        return Err(LtiError::NameCount {
            kind,
            expected: n,
            got: names.len(),
        });
    }
    for (i, a) in names.iter().enumerate() {
        if a.is_empty() {
            return Err(LtiError::EmptyName { kind });
        }
        if names[..i].contains(a) {
            return Err(LtiError::DuplicateName {
                kind,
                name: a.clone(),
            });
        }
    }
    Ok(())
}

fn check_finite(matrix: &'static str, m: &Mat) -> Result<(), LtiError> {
    if let Some(pos) = m.iter().position(|v| !v.is_finite()) {
        let (r, c) = (pos % m.nrows(), pos / m.nrows());
        return Err(LtiError::NonFinite {
            matrix,
            row: r,
            col: c,
        });
    }
    Ok(())
}

fn check_dims(matrix: &'static str, m: &Mat, rows: usize, cols: usize) -> Result<(), LtiError> {
    if m.nrows() != rows || m.ncols() != cols {
        return Err(LtiError::Dimension {
            matrix,
            expected: (rows, cols),
            got: (m.nrows(), m.ncols()),
        });
    }
    Ok(())
}

impl<T: TimeDomain> StateSpace<T> {
    /// Builds a system with default signal names `u1.., y1.., x1..`.
    ///
    /// `A` (n x n) fixes the state count, `B` (n x m) the inputs, `C` (p x n) the outputs, and `D` must
    /// be p x m. Every entry must be finite.
    pub fn new(a: Mat, b: Mat, c: Mat, d: Mat, time: T) -> Result<Self, LtiError> {
        let n = a.nrows();
        check_dims("A", &a, n, n)?;
        let m = b.ncols();
        check_dims("B", &b, n, m)?;
        let p = c.nrows();
        check_dims("C", &c, p, n)?;
        check_dims("D", &d, p, m)?;
        for (name, mat) in [("A", &a), ("B", &b), ("C", &c), ("D", &d)] {
            check_finite(name, mat)?;
        }
        if let Some(dt) = time.sample_time() {
            if !(dt.is_finite() && dt > 0.0) {
                return Err(LtiError::BadSampleTime(dt));
            }
        }
        Ok(Self {
            a,
            b,
            c,
            d,
            inputs: default_names("u", m),
            outputs: default_names("y", p),
            states: default_names("x", n),
            time,
        })
    }

    /// Builds a system with named inputs and outputs (states get default names).
    pub fn with_names<S: AsRef<str>>(
        a: Mat,
        b: Mat,
        c: Mat,
        d: Mat,
        time: T,
        inputs: &[S],
        outputs: &[S],
    ) -> Result<Self, LtiError> {
        Self::new(a, b, c, d, time)?.named(inputs, outputs)
    }

    /// A static gain `y = D u` (no states).
    pub fn gain<S: AsRef<str>>(
        d: Mat,
        time: T,
        inputs: &[S],
        outputs: &[S],
    ) -> Result<Self, LtiError> {
        let (p, m) = d.shape();
        Self::with_names(
            Mat::zeros(0, 0),
            Mat::zeros(0, m),
            Mat::zeros(p, 0),
            d,
            time,
            inputs,
            outputs,
        )
    }

    /// Renames inputs and outputs.
    pub fn named<S: AsRef<str>>(mut self, inputs: &[S], outputs: &[S]) -> Result<Self, LtiError> {
        let inputs: Vec<String> = inputs.iter().map(|s| s.as_ref().to_string()).collect();
        let outputs: Vec<String> = outputs.iter().map(|s| s.as_ref().to_string()).collect();
        check_names("input", &inputs, self.n_inputs())?;
        check_names("output", &outputs, self.n_outputs())?;
        self.inputs = inputs;
        self.outputs = outputs;
        Ok(self)
    }

    /// Renames the states.
    pub fn with_state_names<S: AsRef<str>>(mut self, states: &[S]) -> Result<Self, LtiError> {
        let states: Vec<String> = states.iter().map(|s| s.as_ref().to_string()).collect();
        check_names("state", &states, self.n_states())?;
        self.states = states;
        Ok(self)
    }

    /// State matrix A (n x n).
    pub fn a(&self) -> &Mat {
        &self.a
    }
    /// Input matrix B (n x m).
    pub fn b(&self) -> &Mat {
        &self.b
    }
    /// Output matrix C (p x n).
    pub fn c(&self) -> &Mat {
        &self.c
    }
    /// Feedthrough matrix D (p x m).
    pub fn d(&self) -> &Mat {
        &self.d
    }
    /// Input names (m).
    pub fn inputs(&self) -> &[String] {
        &self.inputs
    }
    /// Output names (p).
    pub fn outputs(&self) -> &[String] {
        &self.outputs
    }
    /// State names (n).
    pub fn states(&self) -> &[String] {
        &self.states
    }
    /// The time domain.
    pub fn time(&self) -> T {
        self.time
    }
    /// Number of states n.
    pub fn n_states(&self) -> usize {
        self.a.nrows()
    }
    /// Number of inputs m.
    pub fn n_inputs(&self) -> usize {
        self.b.ncols()
    }
    /// Number of outputs p.
    pub fn n_outputs(&self) -> usize {
        self.c.nrows()
    }
    /// The four matrices, consuming the system.
    pub fn into_matrices(self) -> (Mat, Mat, Mat, Mat) {
        (self.a, self.b, self.c, self.d)
    }

    /// Index of the input called `name`.
    pub fn input_index(&self, name: &str) -> Result<usize, LtiError> {
        self.inputs
            .iter()
            .position(|s| s == name)
            .ok_or_else(|| LtiError::UnknownSignal {
                kind: "input",
                name: name.to_string(),
            })
    }

    /// Index of the output called `name`.
    pub fn output_index(&self, name: &str) -> Result<usize, LtiError> {
        self.outputs
            .iter()
            .position(|s| s == name)
            .ok_or_else(|| LtiError::UnknownSignal {
                kind: "output",
                name: name.to_string(),
            })
    }

    /// The same system with matrices replaced (names and time domain kept); dimensions must match.
    pub fn with_matrices(&self, a: Mat, b: Mat, c: Mat, d: Mat) -> Result<Self, LtiError> {
        let mut s = Self::new(a, b, c, d, self.time)?;
        check_names("input", &self.inputs, s.n_inputs())?;
        check_names("output", &self.outputs, s.n_outputs())?;
        s.inputs = self.inputs.clone();
        s.outputs = self.outputs.clone();
        if s.n_states() == self.n_states() {
            s.states = self.states.clone();
        }
        Ok(s)
    }

    /// The same matrices in another time domain (used by c2d / d2c).
    pub fn retimed<U: TimeDomain>(
        &self,
        a: Mat,
        b: Mat,
        c: Mat,
        d: Mat,
        time: U,
    ) -> Result<StateSpace<U>, LtiError> {
        let mut s = StateSpace::new(a, b, c, d, time)?;
        if s.n_inputs() == self.n_inputs() {
            s.inputs = self.inputs.clone();
        }
        if s.n_outputs() == self.n_outputs() {
            s.outputs = self.outputs.clone();
        }
        if s.n_states() == self.n_states() {
            s.states = self.states.clone();
        }
        Ok(s)
    }

    /// Keeps (and reorders) inputs by name.
    pub fn select_inputs<S: AsRef<str>>(&self, names: &[S]) -> Result<Self, LtiError> {
        let idx = names
            .iter()
            .map(|n| self.input_index(n.as_ref()))
            .collect::<Result<Vec<_>, _>>()?;
        let b = self.b.select_columns(&idx);
        let d = self.d.select_columns(&idx);
        let mut s = self.clone();
        s.b = b;
        s.d = d;
        s.inputs = idx.iter().map(|&i| self.inputs[i].clone()).collect();
        check_names("input", &s.inputs, s.n_inputs())?;
        Ok(s)
    }

    /// Keeps (and reorders) outputs by name.
    pub fn select_outputs<S: AsRef<str>>(&self, names: &[S]) -> Result<Self, LtiError> {
        let idx = names
            .iter()
            .map(|n| self.output_index(n.as_ref()))
            .collect::<Result<Vec<_>, _>>()?;
        let c = self.c.select_rows(&idx);
        let d = self.d.select_rows(&idx);
        let mut s = self.clone();
        s.c = c;
        s.d = d;
        s.outputs = idx.iter().map(|&i| self.outputs[i].clone()).collect();
        check_names("output", &s.outputs, s.n_outputs())?;
        Ok(s)
    }

    /// Similarity transform `x = T z`: `(T^-1 A T, T^-1 B, C T, D)`. States get default names.
    pub fn similarity(&self, t: &Mat) -> Result<Self, LtiError> {
        let n = self.n_states();
        check_dims("T", t, n, n)?;
        let ti = t
            .clone()
            .try_inverse()
            .ok_or(LtiError::Singular("similarity transform T"))?;
        let mut s = self.with_matrices(
            &ti * &self.a * t,
            &ti * &self.b,
            &self.c * t,
            self.d.clone(),
        )?;
        s.states = default_names("z", n);
        Ok(s)
    }

    /// Evaluates `C (z I - A)^-1 B + D` at one complex point by a dense solve (reference for tests;
    /// use `lti::freq` for many frequencies).
    pub fn eval_dense(
        &self,
        z: nalgebra::Complex<f64>,
    ) -> nalgebra::DMatrix<nalgebra::Complex<f64>> {
        use nalgebra::Complex;
        let n = self.n_states();
        let to_c = |m: &Mat| m.map(|v| Complex::new(v, 0.0));
        let zi_a = nalgebra::DMatrix::<Complex<f64>>::identity(n, n) * z - to_c(&self.a);
        let x = zi_a.lu().solve(&to_c(&self.b)).unwrap_or_else(|| {
            nalgebra::DMatrix::from_element(n, self.n_inputs(), Complex::new(f64::NAN, f64::NAN))
        });
        to_c(&self.c) * x + to_c(&self.d)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::dmatrix;

    #[test]
    fn construction_names_the_bad_matrix() {
        let e = StateSpace::new(
            Mat::zeros(2, 2),
            Mat::zeros(3, 1),
            Mat::zeros(1, 2),
            Mat::zeros(1, 1),
            Continuous,
        )
        .unwrap_err();
        assert!(e.to_string().contains("B"), "{e}");
        let e = StateSpace::new(
            dmatrix![f64::NAN],
            dmatrix![1.0],
            dmatrix![1.0],
            dmatrix![0.0],
            Continuous,
        )
        .unwrap_err();
        assert!(e.to_string().contains("A"), "{e}");
        let e = StateSpace::new(
            dmatrix![1.0],
            dmatrix![1.0],
            dmatrix![1.0],
            dmatrix![0.0],
            Discrete { dt: -1.0 },
        );
        assert!(e.is_err());
    }

    #[test]
    fn select_reorders_by_name() {
        let g = StateSpace::with_names(
            dmatrix![-1.0],
            dmatrix![1.0, 2.0],
            dmatrix![1.0; 3.0],
            dmatrix![0.0, 5.0; 7.0, 0.0],
            Continuous,
            &["a", "b"],
            &["p", "q"],
        )
        .unwrap();
        let s = g
            .select_inputs(&["b", "a"])
            .unwrap()
            .select_outputs(&["q"])
            .unwrap();
        assert_eq!(s.b(), &dmatrix![2.0, 1.0]);
        assert_eq!(s.d(), &dmatrix![0.0, 7.0]);
        assert_eq!(s.outputs(), &["q".to_string()]);
        assert!(g
            .select_inputs(&["zz"])
            .unwrap_err()
            .to_string()
            .contains("zz"));
    }
}
