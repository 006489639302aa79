//! Interconnection of systems: series, parallel and feedback connections, block-diagonal stacking
//! and the interconnection by signal name ([`connect`]).

use super::{check_names, StateSpace, TimeDomain};
use crate::lti::{LtiError, Mat};

impl<T: TimeDomain> StateSpace<T> {
    /// Series connection `other ∘ self`: the outputs of `self` drive the inputs of `other` in order.
    /// Result: inputs of `self`, outputs of `other`.
    pub fn series(&self, other: &Self) -> Result<Self, LtiError> {
        self.time.check_compatible(&other.time)?;
        if self.n_outputs() != other.n_inputs() {
            return Err(LtiError::Dimension {
                matrix: "series: outputs of first vs inputs of second",
                expected: (self.n_outputs(), 1),
                got: (other.n_inputs(), 1),
            });
        }
        let (n1, n2) = (self.n_states(), other.n_states());
        let mut a = Mat::zeros(n1 + n2, n1 + n2);
        a.view_mut((0, 0), (n1, n1)).copy_from(&self.a);
        a.view_mut((n1, 0), (n2, n1))
            .copy_from(&(&other.b * &self.c));
        a.view_mut((n1, n1), (n2, n2)).copy_from(&other.a);
        let mut b = Mat::zeros(n1 + n2, self.n_inputs());
        b.view_mut((0, 0), (n1, self.n_inputs())).copy_from(&self.b);
        b.view_mut((n1, 0), (n2, self.n_inputs()))
            .copy_from(&(&other.b * &self.d));
        let mut c = Mat::zeros(other.n_outputs(), n1 + n2);
        c.view_mut((0, 0), (other.n_outputs(), n1))
            .copy_from(&(&other.d * &self.c));
        c.view_mut((0, n1), (other.n_outputs(), n2))
            .copy_from(&other.c);
        let d = &other.d * &self.d;
        self.joined(other, (a, b, c, d), &other.outputs)
    }

    /// Parallel connection: the same inputs drive both, outputs are summed. Names of `self`.
    pub fn parallel(&self, other: &Self) -> Result<Self, LtiError> {
        self.time.check_compatible(&other.time)?;
        if self.n_inputs() != other.n_inputs() || self.n_outputs() != other.n_outputs() {
            return Err(LtiError::Dimension {
                matrix: "parallel: D of second",
                expected: self.d.shape(),
                got: other.d.shape(),
            });
        }
        let (n1, n2) = (self.n_states(), other.n_states());
        let a = block_diag(&self.a, &other.a);
        let mut b = Mat::zeros(n1 + n2, self.n_inputs());
        b.view_mut((0, 0), (n1, self.n_inputs())).copy_from(&self.b);
        b.view_mut((n1, 0), (n2, self.n_inputs()))
            .copy_from(&other.b);
        let mut c = Mat::zeros(self.n_outputs(), n1 + n2);
        c.view_mut((0, 0), (self.n_outputs(), n1))
            .copy_from(&self.c);
        c.view_mut((0, n1), (self.n_outputs(), n2))
            .copy_from(&other.c);
        let d = &self.d + &other.d;
        self.joined(other, (a, b, c, d), &self.outputs)
    }

    /// Feedback `u = r + sign * K y` around `self` (negative feedback: `sign = -1.0`).
    /// `controller` maps the outputs of `self` to its inputs. Result: inputs `r` (names of `self`),
    /// outputs `y`. Errors if the algebraic loop `I - sign D K_D` is singular.
    pub fn feedback(&self, controller: &Self, sign: f64) -> Result<Self, LtiError> {
        self.time.check_compatible(&controller.time)?;
        if controller.n_inputs() != self.n_outputs() || controller.n_outputs() != self.n_inputs() {
            return Err(LtiError::Dimension {
                matrix: "feedback: controller D",
                expected: (self.n_inputs(), self.n_outputs()),
                got: controller.d.shape(),
            });
        }
        // Plant: x' = A x + B u, y = C x + D u. Controller: z' = Ak z + Bk y, v = Ck z + Dk y; u = r + s v.
        let (n1, n2) = (self.n_states(), controller.n_states());
        let m = self.n_inputs();
        let s = sign;
        // u = r + s (Ck z + Dk (C x + D u))  =>  (I - s Dk D) u = r + s Ck z + s Dk C x
        let e = Mat::identity(m, m) - &controller.d * &self.d * s;
        let ei = e
            .try_inverse()
            .ok_or(LtiError::Singular("feedback algebraic loop I - sign*Dk*D"))?;
        // u = Ux x + Uz z + Ur r
        let ux = &ei * &controller.d * &self.c * s;
        let uz = &ei * &controller.c * s;
        let ur = ei;
        let mut a = Mat::zeros(n1 + n2, n1 + n2);
        a.view_mut((0, 0), (n1, n1))
            .copy_from(&(&self.a + &self.b * &ux));
        a.view_mut((0, n1), (n1, n2)).copy_from(&(&self.b * &uz));
        // y = C x + D u
        let yx = &self.c + &self.d * &ux;
        let yz = &self.d * &uz;
        let yr = &self.d * &ur;
        a.view_mut((n1, 0), (n2, n1))
            .copy_from(&(&controller.b * &yx));
        a.view_mut((n1, n1), (n2, n2))
            .copy_from(&(&controller.a + &controller.b * &yz));
        let mut b = Mat::zeros(n1 + n2, m);
        b.view_mut((0, 0), (n1, m)).copy_from(&(&self.b * &ur));
        b.view_mut((n1, 0), (n2, m))
            .copy_from(&(&controller.b * &yr));
        let mut c = Mat::zeros(self.n_outputs(), n1 + n2);
        c.view_mut((0, 0), (self.n_outputs(), n1)).copy_from(&yx);
        c.view_mut((0, n1), (self.n_outputs(), n2)).copy_from(&yz);
        self.joined(controller, (a, b, c, yr), &self.outputs)
    }

    /// The interconnection of `self` and `other` with matrices `abcd`: the inputs of `self`,
    /// `outputs`, and the states of `self` then `other` (a repeated name gets a `#k` suffix).
    fn joined(
        &self,
        other: &Self,
        abcd: (Mat, Mat, Mat, Mat),
        outputs: &[String],
    ) -> Result<Self, LtiError> {
        let (a, b, c, d) = abcd;
        let mut s = Self::new(a, b, c, d, self.time)?;
        s.inputs = self.inputs.clone();
        s.outputs = outputs.to_vec();
        s.states = self
            .states
            .iter()
            .chain(other.states.iter())
            .cloned()
            .collect();
        dedup_states(&mut s.states);
        Ok(s)
    }
}

fn dedup_states(states: &mut [String]) {
    for i in 0..states.len() {
        if states[..i].contains(&states[i]) {
            let mut k = 2;
            while states.contains(&format!("{}#{k}", states[i])) {
                k += 1;
            }
            states[i] = format!("{}#{k}", states[i]);
        }
    }
}

/// Block-diagonal matrix `diag(a, b)`.
pub fn block_diag(a: &Mat, b: &Mat) -> Mat {
    let mut m = Mat::zeros(a.nrows() + b.nrows(), a.ncols() + b.ncols());
    m.view_mut((0, 0), a.shape()).copy_from(a);
    m.view_mut(a.shape(), b.shape()).copy_from(b);
    m
}

/// Interconnects systems by signal name (like MATLAB `connect` / python-control `interconnect`).
///
/// Every input of every block must be driven by exactly one source: an external input listed in
/// `inputs`, or an output of some block with the same name. An output name produced by two blocks,
/// or equal to an external input name, is an error (doubly driven); a block input with no source is an
/// error (unknown signal). `outputs` may name block outputs or external inputs. Summing junctions are
/// static gain blocks ([`StateSpace::gain`]).
pub fn connect<T: TimeDomain, S: AsRef<str>>(
    blocks: &[&StateSpace<T>],
    inputs: &[S],
    outputs: &[S],
) -> Result<StateSpace<T>, LtiError> {
    let Some(first) = blocks.first() else {
        return Err(LtiError::EmptyInterconnection);
    };
    let time = first.time;
    for b in blocks {
        time.check_compatible(&b.time)?;
    }
    let ext: Vec<String> = inputs.iter().map(|s| s.as_ref().to_string()).collect();
    check_names("input", &ext, ext.len())?;
    // Stack the blocks.
    let n: usize = blocks.iter().map(|b| b.n_states()).sum();
    let mi: usize = blocks.iter().map(|b| b.n_inputs()).sum();
    let pi: usize = blocks.iter().map(|b| b.n_outputs()).sum();
    let mut a = Mat::zeros(n, n);
    let mut b = Mat::zeros(n, mi);
    let mut c = Mat::zeros(pi, n);
    let mut d = Mat::zeros(pi, mi);
    let (mut xo, mut uo, mut yo) = (0, 0, 0);
    let mut in_names = Vec::with_capacity(mi);
    let mut out_names: Vec<String> = Vec::with_capacity(pi);
    let mut states = Vec::with_capacity(n);
    for blk in blocks {
        let (nk, mk, pk) = (blk.n_states(), blk.n_inputs(), blk.n_outputs());
        a.view_mut((xo, xo), (nk, nk)).copy_from(&blk.a);
        b.view_mut((xo, uo), (nk, mk)).copy_from(&blk.b);
        c.view_mut((yo, xo), (pk, nk)).copy_from(&blk.c);
        d.view_mut((yo, uo), (pk, mk)).copy_from(&blk.d);
        in_names.extend(blk.inputs.iter().cloned());
        for o in &blk.outputs {
            if out_names.contains(o) || ext.contains(o) {
                return Err(LtiError::DoublyDriven(o.clone()));
            }
            out_names.push(o.clone());
        }
        states.extend(blk.states.iter().cloned());
        xo += nk;
        uo += mk;
        yo += pk;
    }
    // Block inputs: u_blk = F y_blk + G w.
    let mut f = Mat::zeros(mi, pi);
    let mut g = Mat::zeros(mi, ext.len());
    for (k, name) in in_names.iter().enumerate() {
        if let Some(j) = ext.iter().position(|e| e == name) {
            g[(k, j)] = 1.0;
        } else if let Some(j) = out_names.iter().position(|o| o == name) {
            f[(k, j)] = 1.0;
        } else {
            return Err(LtiError::UnknownSignal {
                kind: "block input (no source)",
                name: name.clone(),
            });
        }
    }
    // y_blk = C x + D (F y_blk + G w)  =>  (I - D F) y_blk = C x + D G w
    let e = Mat::identity(pi, pi) - &d * &f;
    let ei = e
        .try_inverse()
        .ok_or(LtiError::Singular("connect: algebraic loop I - D F"))?;
    let yx = &ei * &c;
    let yw = &ei * &d * &g;
    let ux = &f * &yx;
    let uw = &f * &yw + &g;
    let acl = &a + &b * &ux;
    let bcl = &b * &uw;
    // Selected outputs.
    let mut crow = Vec::new();
    let mut drow = Vec::new();
    for o in outputs {
        let o = o.as_ref();
        if let Some(j) = out_names.iter().position(|x| x == o) {
            crow.push(yx.row(j).into_owned());
            drow.push(yw.row(j).into_owned());
        } else if let Some(j) = ext.iter().position(|x| x == o) {
            crow.push(nalgebra::RowDVector::zeros(n));
            let mut r = nalgebra::RowDVector::zeros(ext.len());
            r[j] = 1.0;
            drow.push(r);
        } else {
            return Err(LtiError::UnknownSignal {
                kind: "output",
                name: o.to_string(),
            });
        }
    }
    let ccl = if crow.is_empty() {
        Mat::zeros(0, n)
    } else {
        Mat::from_rows(&crow)
    };
    let dcl = if drow.is_empty() {
        Mat::zeros(0, ext.len())
    } else {
        Mat::from_rows(&drow)
    };
    let out_list: Vec<&str> = outputs.iter().map(|s| s.as_ref()).collect();
    let mut s = StateSpace::with_names(
        acl,
        bcl,
        ccl,
        dcl,
        time,
        &ext,
        &out_list.iter().map(|s| s.to_string()).collect::<Vec<_>>(),
    )?;
    dedup_states(&mut states);
    s.states = states;
    Ok(s)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::lti::{Continuous, Discrete};
    use nalgebra::{dmatrix, Complex};

    fn first_order(k: f64, tau: f64, u: &str, y: &str) -> StateSpace<Continuous> {
        // k / (tau s + 1)
        StateSpace::with_names(
            dmatrix![-1.0 / tau],
            dmatrix![1.0],
            dmatrix![k / tau],
            dmatrix![0.0],
            Continuous,
            &[u],
            &[y],
        )
        .unwrap()
    }

    #[test]
    fn mixing_sample_times_is_an_error() {
        let g1 = StateSpace::new(
            dmatrix![0.5],
            dmatrix![1.0],
            dmatrix![1.0],
            dmatrix![0.0],
            Discrete { dt: 0.1 },
        )
        .unwrap();
        let g2 = StateSpace::new(
            dmatrix![0.5],
            dmatrix![1.0],
            dmatrix![1.0],
            dmatrix![0.0],
            Discrete { dt: 0.2 },
        )
        .unwrap();
        assert!(matches!(
            g1.series(&g2),
            Err(LtiError::SampleTimeMismatch { .. })
        ));
        assert!(connect(&[&g1, &g2], &["u1"], &["y1"]).is_err());
    }

    /// Closed-form loop: plant k/(tau s + 1) with unity negative feedback has DC gain k/(1+k) and
    /// pole -(1+k)/tau (elementary algebra).
    #[test]
    fn connect_feedback_loop_matches_closed_form() {
        let (k, tau) = (4.0, 0.5);
        let plant = first_order(k, tau, "e", "y");
        let sum = StateSpace::gain(dmatrix![1.0, -1.0], Continuous, &["r", "y"], &["e"]).unwrap();
        let cl = connect(&[&plant, &sum], &["r"], &["y", "e"]).unwrap();
        assert_eq!(cl.n_states(), 1);
        assert!((cl.a()[(0, 0)] + (1.0 + k) / tau).abs() < 1e-12);
        let h0 = cl.eval_dense(Complex::new(0.0, 0.0));
        assert!((h0[(0, 0)].re - k / (1.0 + k)).abs() < 1e-12);
        assert!((h0[(1, 0)].re - 1.0 / (1.0 + k)).abs() < 1e-12);
        // The same loop by `feedback`.
        let unity = StateSpace::gain(dmatrix![1.0], Continuous, &["y"], &["e"]).unwrap();
        let fb = plant.feedback(&unity, -1.0).unwrap();
        let w = Complex::new(0.0, 3.0);
        assert!((fb.eval_dense(w)[(0, 0)] - cl.eval_dense(w)[(0, 0)]).norm() < 1e-12);
    }

    #[test]
    fn connect_rejects_unknown_and_doubly_driven() {
        let p1 = first_order(1.0, 1.0, "u", "y");
        let p2 = first_order(1.0, 1.0, "v", "y");
        assert!(matches!(
            connect(&[&p1, &p2], &["u", "v"], &["y"]),
            Err(LtiError::DoublyDriven(_))
        ));
        let p3 = first_order(1.0, 1.0, "nowhere", "z");
        assert!(matches!(
            connect(&[&p1, &p3], &["u"], &["y"]),
            Err(LtiError::UnknownSignal { .. })
        ));
        assert!(connect(&[&p1], &["u"], &["missing"]).is_err());
    }

    /// Series of k1/(s+1) and k2/(s+2) evaluated at s = j: product of the two (closed form).
    #[test]
    fn series_and_parallel_match_products_and_sums() {
        let g1 = StateSpace::new(
            dmatrix![-1.0],
            dmatrix![1.0],
            dmatrix![2.0],
            dmatrix![0.0],
            Continuous,
        )
        .unwrap();
        let g2 = StateSpace::new(
            dmatrix![-2.0],
            dmatrix![1.0],
            dmatrix![3.0],
            dmatrix![0.5],
            Continuous,
        )
        .unwrap();
        let s = Complex::new(0.0, 1.0);
        let h1 = Complex::new(2.0, 0.0) / (s + 1.0);
        let h2 = Complex::new(3.0, 0.0) / (s + 2.0) + 0.5;
        assert!((g1.series(&g2).unwrap().eval_dense(s)[(0, 0)] - h1 * h2).norm() < 1e-12);
        assert!((g1.parallel(&g2).unwrap().eval_dense(s)[(0, 0)] - (h1 + h2)).norm() < 1e-12);
    }
}
