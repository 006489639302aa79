//! Zero- and first-order-hold discretisation: the block-triangular exponentials of Van Loan (1978)
//! giving `(Phi, Gamma1, Gamma2)`, and `c2d` / `c2d_mixed` (conventions in the `discretize` module
//! documentation).

use super::expm::expm;
use crate::lti::{Continuous, Discrete, LtiError, Mat, StateSpace};

/// The hold applied to an input between samples.
#[derive(Copy, Clone, Debug, PartialEq, Eq)]
pub enum Hold {
    /// Zero-order hold: the input is constant over a sample interval.
    Zoh,
    /// First-order (triangle) hold: the input is linear between consecutive samples.
    Foh,
}

#[track_caller]
fn check_hold_args(a: &Mat, b: &Mat, dt: f64) {
    assert!(
        a.is_square(),
        "A must be square, is {}x{}",
        a.nrows(),
        a.ncols()
    );
    assert_eq!(
        b.nrows(),
        a.nrows(),
        "B must have as many rows as A ({}), has {}",
        a.nrows(),
        b.nrows()
    );
    assert!(
        dt.is_finite() && dt > 0.0,
        "sample time dt must be finite and positive, got {dt} s"
    );
}

/// `(Phi, Gamma1, Gamma2)` from one exponential of
/// `[[A dt, B dt, 0], [0, 0, E], [0, 0, 0]]`, where `E` (m x f) selects the FOH inputs `foh`;
/// `Gamma2` is n x m with zero columns for the other inputs.
fn hold_exponential(a: &Mat, b: &Mat, dt: f64, foh: &[usize]) -> (Mat, Mat, Mat) {
    let (n, m, f) = (a.nrows(), b.ncols(), foh.len());
    let size = n + m + f;
    let mut big = Mat::zeros(size, size);
    big.view_mut((0, 0), (n, n)).copy_from(&(a * dt));
    big.view_mut((0, n), (n, m)).copy_from(&(b * dt));
    for (k, &j) in foh.iter().enumerate() {
        big[(n + j, n + m + k)] = 1.0;
    }
    let e = expm(&big);
    let phi = e.view((0, 0), (n, n)).into_owned();
    let g1 = e.view((0, n), (n, m)).into_owned();
    let mut g2 = Mat::zeros(n, m);
    for (k, &j) in foh.iter().enumerate() {
        g2.column_mut(j).copy_from(&e.view((0, n + m + k), (n, 1)));
    }
    (phi, g1, g2)
}

/// Zero-order-hold matrices `(Phi, Gamma)` of `x' = A x + B u` for sample time `dt` \[s\]:
/// `x[k+1] = Phi x[k] + Gamma u[k]`, from `exp([[A dt, B dt], [0, 0]]) = [[Phi, Gamma], [0, I]]`.
///
/// # Panics
/// If `A` is not square, `B` has the wrong row count, `dt` is not finite and positive, or an entry
/// is not finite.
#[track_caller]
pub fn zoh_matrices(a: &Mat, b: &Mat, dt: f64) -> (Mat, Mat) {
    check_hold_args(a, b, dt);
    let (phi, g, _) = hold_exponential(a, b, dt, &[]);
    (phi, g)
}

/// First-order-hold matrices `(Phi, Gamma1, Gamma2)` of `x' = A x + B u` for sample time `dt` \[s\],
/// for the raw physical-state recursion `x[k+1] = Phi x[k] + Gamma1 u[k] + Gamma2 (u[k+1] - u[k])`
/// (exact when `u` is linear between samples), from
/// `exp([[A dt, B dt, 0], [0, 0, I], [0, 0, 0]]) = [[Phi, Gamma1, Gamma2], [0, I, I], [0, 0, I]]`.
/// `Gamma1` is the ZOH `Gamma`; `Gamma2 = (1/dt) int_0^dt e^{A (dt - tau)} tau dtau B`.
///
/// # Panics
/// As [`zoh_matrices`].
#[track_caller]
pub fn foh_matrices(a: &Mat, b: &Mat, dt: f64) -> (Mat, Mat, Mat) {
    check_hold_args(a, b, dt);
    let all: Vec<usize> = (0..b.ncols()).collect();
    hold_exponential(a, b, dt, &all)
}

fn check_dt(dt: f64) -> Result<(), LtiError> {
    if dt.is_finite() && dt > 0.0 {
        Ok(())
    } else {
        Err(LtiError::BadSampleTime(dt))
    }
}

impl StateSpace<Continuous> {
    /// Exact discretisation with the same hold on every input, sample time `dt` \[s\].
    ///
    /// ZOH: `(Phi, Gamma, C, D)`. FOH: the causal form `(Phi, Gamma1 + Phi Gamma2 - Gamma2, C,
    /// D + C Gamma2)`, whose state is `x[k] - Gamma2 u[k]` (module documentation). Signal names kept.
    ///
    /// # Errors
    /// `BadSampleTime` if `dt` is not finite and positive.
    pub fn c2d(&self, dt: f64, hold: Hold) -> Result<StateSpace<Discrete>, LtiError> {
        self.c2d_mixed(dt, &vec![hold; self.n_inputs()])
    }

    /// Exact discretisation with a hold per input (e.g. ZOH for commands, FOH for the gust),
    /// sample time `dt` \[s\]. The causal form of [`StateSpace::c2d`] with zero `Gamma2` columns for the
    /// ZOH inputs. Signal names kept.
    ///
    /// # Errors
    /// `BadSampleTime` if `dt` is not finite and positive; `Dimension` if `holds` does not have one
    /// entry per input.
    pub fn c2d_mixed(&self, dt: f64, holds: &[Hold]) -> Result<StateSpace<Discrete>, LtiError> {
        check_dt(dt)?;
        let m = self.n_inputs();
        if holds.len() != m {
            return Err(LtiError::Dimension {
                matrix: "holds (one per input)",
                expected: (m, 1),
                got: (holds.len(), 1),
            });
        }
        let foh: Vec<usize> = holds
            .iter()
            .enumerate()
            .filter(|(_, h)| **h == Hold::Foh)
            .map(|(j, _)| j)
            .collect();
        let (phi, g1, g2) = hold_exponential(self.a(), self.b(), dt, &foh);
        let (bd, dd) = if foh.is_empty() {
            (g1, self.d().clone())
        } else {
            (g1 + &phi * &g2 - &g2, self.d() + self.c() * &g2)
        };
        self.retimed(phi, bd, self.c().clone(), dd, Discrete { dt })
    }
}

#[cfg(test)]
mod tests {
    use super::super::test_support::{entry_rel, random_system, Rng};
    use super::*;
    use nalgebra::dmatrix;

    /// Scalar ZOH and FOH closed forms (Franklin, Powell & Workman, Digital Control, §6.3):
    /// Phi = e^{a dt}, Gamma = (e^{a dt} - 1)/a b, Gamma2 = b (e^{a dt} - 1 - a dt)/(a^2 dt).
    #[test]
    fn scalar_holds_match_closed_form() {
        for (a, b, dt) in [
            (-2.0, 3.0, 0.1),
            (0.5, -1.0, 0.02),
            (-40.0, 2.0, 0.05),
            (1e-3, 1.0, 0.01),
        ] {
            let (phi, g1, g2) = foh_matrices(&dmatrix![a], &dmatrix![b], dt);
            let e: f64 = (a * dt).exp();
            let em1 = (a * dt).exp_m1();
            assert!((phi[(0, 0)] - e).abs() < 1e-15 * e);
            assert!((g1[(0, 0)] - em1 / a * b).abs() < 1e-14 * (em1 / a * b).abs());
            let g2_ref = b * (em1 - a * dt) / (a * a * dt);
            assert!(
                (g2[(0, 0)] - g2_ref).abs() < 1e-9 * g2_ref.abs(),
                "a = {a}: {} vs {g2_ref}",
                g2[(0, 0)]
            );
            let (phi_z, g_z) = zoh_matrices(&dmatrix![a], &dmatrix![b], dt);
            // Different augmented matrices (n + m vs n + 2m): equal to rounding.
            assert!(
                (phi_z[(0, 0)] - phi[(0, 0)]).abs() < 1e-15 * e
                    && (g_z[(0, 0)] - g1[(0, 0)]).abs() < 1e-15 * g1[(0, 0)].abs()
            );
        }
    }

    /// Double integrator x1' = x2, x2' = u (closed form): Phi = [[1, dt], [0, 1]],
    /// Gamma = [dt^2/2, dt]; FOH Gamma2 = (1/dt) int_0^dt [dt - tau, 1] tau dtau = [dt^2/6, dt/2].
    #[test]
    fn double_integrator_matches_closed_form() {
        let (a, b) = (dmatrix![0.0, 1.0; 0.0, 0.0], dmatrix![0.0; 1.0]);
        for dt in [1e-3, 0.1, 2.0] {
            let (phi, g1, g2) = foh_matrices(&a, &b, dt);
            assert!((&phi - dmatrix![1.0, dt; 0.0, 1.0]).abs().max() < 1e-15 * dt.max(1.0));
            assert!(entry_rel(&g1, &dmatrix![dt * dt / 2.0; dt]) < 1e-14);
            assert!(entry_rel(&g2, &dmatrix![dt * dt / 6.0; dt / 2.0]) < 1e-14);
        }
    }

    /// Property: ZOH of a diagonal system is the scalar exponentials, Phi_ii = e^{a_i dt},
    /// Gamma_ij = (e^{a_i dt} - 1)/a_i B_ij, with zero off-diagonal Phi (seeded random cases).
    #[test]
    fn zoh_of_a_diagonal_system_is_the_scalar_exponentials() {
        let mut rng = Rng(0x5eed_0003);
        for _ in 0..20 {
            let n = 1 + (rng.next_u64() % 8) as usize;
            let m = 1 + (rng.next_u64() % 3) as usize;
            let dt = 0.001 + 0.2 * (rng.uniform() + 1.0);
            let diag: Vec<f64> = (0..n).map(|_| 10.0 * rng.uniform()).collect();
            let a = Mat::from_diagonal(&nalgebra::DVector::from_vec(diag.clone()));
            let b = rng.matrix(n, m);
            let (phi, g) = zoh_matrices(&a, &b, dt);
            for i in 0..n {
                let e = (diag[i] * dt).exp();
                assert!((phi[(i, i)] - e).abs() < 1e-14 * e, "phi {i}");
                for j in 0..n {
                    if j != i {
                        assert_eq!(phi[(i, j)], 0.0);
                    }
                }
                let f = (diag[i] * dt).exp_m1() / diag[i];
                for j in 0..m {
                    assert!(
                        (g[(i, j)] - f * b[(i, j)]).abs() < 1e-13 * (f * b[(i, j)]).abs() + 1e-300,
                        "gamma {i},{j}"
                    );
                }
            }
        }
    }

    /// The FOH raw recursion is exact for a ramp: x' = a x + b u with u(t) = u0 + r t has
    /// x(t) = e^{a t} x0 + b u0 (e^{a t} - 1)/a + b r (e^{a t} - 1 - a t)/a^2 (variation of constants).
    #[test]
    fn foh_raw_recursion_reproduces_the_ramp_response() {
        let (a, b, dt, x0, u0, r) = (-1.7, 2.5, 0.05, 0.3, -0.4, 1.3);
        let (phi, g1, g2) = foh_matrices(&dmatrix![a], &dmatrix![b], dt);
        let (phi, g1, g2) = (phi[(0, 0)], g1[(0, 0)], g2[(0, 0)]);
        let u = |k: usize| u0 + r * k as f64 * dt;
        let mut x = x0;
        for k in 0..200 {
            x = phi * x + g1 * u(k) + g2 * (u(k + 1) - u(k));
            let t = (k + 1) as f64 * dt;
            let exact = (a * t).exp() * x0
                + b * u0 * (a * t).exp_m1() / a
                + b * r * ((a * t).exp_m1() - a * t) / (a * a);
            assert!((x - exact).abs() < 1e-12, "k = {k}: {x} vs {exact}");
        }
    }

    /// The causal FOH state-space form (module docs) gives the same outputs as the raw physical-state
    /// recursion y[k] = C x[k] + D u[k] for an arbitrary input sequence, and its state is x - Gamma2 u.
    /// Also checks c2d_mixed: Gamma2 columns zeroed for the ZOH inputs.
    #[test]
    fn causal_foh_form_matches_raw_recursion_and_mixed_holds() {
        let mut rng = Rng(0x5eed_0004);
        let g = random_system(&mut rng, 6, 3, 2)
            .named(&["ail", "rud", "gust"], &["wrbm", "az"])
            .unwrap();
        let dt = 0.02;
        for holds in [vec![Hold::Foh; 3], vec![Hold::Zoh, Hold::Zoh, Hold::Foh]] {
            let sd = g.c2d_mixed(dt, &holds).unwrap();
            assert_eq!(sd.inputs(), g.inputs());
            assert_eq!(sd.outputs(), g.outputs());
            assert_eq!(sd.time().dt, dt);
            let (phi, g1, mut g2) = foh_matrices(g.a(), g.b(), dt);
            for (j, h) in holds.iter().enumerate() {
                if *h == Hold::Zoh {
                    g2.column_mut(j).fill(0.0);
                }
            }
            let us: Vec<nalgebra::DVector<f64>> = (0..41)
                .map(|_| nalgebra::DVector::from_fn(3, |_, _| rng.uniform()))
                .collect();
            let mut x = nalgebra::DVector::from_fn(6, |_, _| rng.uniform());
            let mut xi = &x - &g2 * &us[0];
            for k in 0..40 {
                let y_raw = g.c() * &x + g.d() * &us[k];
                let y_ss = sd.c() * &xi + sd.d() * &us[k];
                assert!(
                    (&y_raw - &y_ss).norm() < 1e-13 * y_raw.norm().max(1.0),
                    "k = {k}"
                );
                x = &phi * &x + &g1 * &us[k] + &g2 * (&us[k + 1] - &us[k]);
                xi = sd.a() * &xi + sd.b() * &us[k];
                assert!((&xi - (&x - &g2 * &us[k + 1])).norm() < 1e-13 * x.norm().max(1.0));
            }
        }
        // All-ZOH mixed equals ZOH c2d; a hold count mismatch is an error; a bad dt is an error.
        let z1 = g.c2d(dt, Hold::Zoh).unwrap();
        let z2 = g.c2d_mixed(dt, &[Hold::Zoh; 3]).unwrap();
        assert_eq!(z1, z2);
        assert_eq!(z1.d(), g.d());
        assert!(matches!(
            g.c2d_mixed(dt, &[Hold::Zoh]),
            Err(LtiError::Dimension { .. })
        ));
        assert!(matches!(
            g.c2d(0.0, Hold::Zoh),
            Err(LtiError::BadSampleTime(_))
        ));
        assert!(matches!(
            g.c2d(f64::NAN, Hold::Foh),
            Err(LtiError::BadSampleTime(_))
        ));
    }
}
