//! `d2c`: the continuous-time system whose exact discretisation (ZOH or FOH) is a given discrete
//! system, through the matrix logarithm.

use super::hold::{foh_matrices, Hold};
use super::logm::logm;
use crate::lti::{Continuous, Discrete, LtiError, Mat, StateSpace};

impl StateSpace<Discrete> {
    /// Inverse of [`StateSpace::c2d`] for the given hold (same hold on every input); names kept.
    ///
    /// ZOH: `[[A dt, B dt], [0, 0]] = logm([[Phi, Gamma], [0, I]])`. FOH: `A = logm(Phi) / dt`, then
    /// `B` from the linear relation `B_d = (E1 + (Phi - I) E2) B` with `E1 = int_0^dt e^{A s} ds`,
    /// `E2 = (1/dt) int_0^dt e^{A (dt - tau)} tau dtau` (the FOH matrices of `(A, I)`), and
    /// `D = D_d - C E2 B`.
    ///
    /// # Errors
    /// `Precondition` if `A_d` has an eigenvalue on the closed negative real axis (no real continuous
    /// equivalent); `Singular` if `A_d` or the FOH relation is singular; `NotConverged` from [`logm`].
    pub fn d2c(&self, hold: Hold) -> Result<StateSpace<Continuous>, LtiError> {
        let dt = self.time().dt;
        let (n, m) = (self.n_states(), self.n_inputs());
        let (a, b, d) = match hold {
            Hold::Zoh => {
                let mut big = Mat::zeros(n + m, n + m);
                big.view_mut((0, 0), (n, n)).copy_from(self.a());
                big.view_mut((0, n), (n, m)).copy_from(self.b());
                big.view_mut((n, n), (m, m)).fill_with_identity();
                let l = logm(&big)?;
                let a = l.view((0, 0), (n, n)) / dt;
                let b = l.view((0, n), (n, m)) / dt;
                (a, b, self.d().clone())
            }
            Hold::Foh => {
                let a = logm(self.a())? / dt;
                let (phi, e1, e2) = foh_matrices(&a, &Mat::identity(n, n), dt);
                let rel = e1 + (&phi - Mat::identity(n, n)) * &e2;
                let b = rel
                    .lu()
                    .solve(self.b())
                    .ok_or(LtiError::Singular("d2c FOH: E1 + (Phi - I) E2"))?;
                let d = self.d() - self.c() * &e2 * &b;
                (a, b, d)
            }
        };
        self.retimed(a, b, self.c().clone(), d, Continuous)
    }
}

#[cfg(test)]
mod tests {
    use super::super::test_support::{random_system, rel, Rng};
    use super::*;
    use nalgebra::dmatrix;

    /// Property: c2d then d2c round-trips to 1e-9 relative (seeded random stable systems, both holds).
    #[test]
    fn c2d_d2c_round_trip() {
        let mut rng = Rng(0x5eed_0005);
        for (n, m, p, dt) in [
            (1, 1, 1, 0.1),
            (4, 2, 3, 0.05),
            (10, 3, 2, 0.2),
            (25, 3, 4, 0.01),
        ] {
            let g = random_system(&mut rng, n, m, p);
            for hold in [Hold::Zoh, Hold::Foh] {
                let back = g.c2d(dt, hold).unwrap().d2c(hold).unwrap();
                for (what, x, y) in [
                    ("A", back.a(), g.a()),
                    ("B", back.b(), g.b()),
                    ("C", back.c(), g.c()),
                    ("D", back.d(), g.d()),
                ] {
                    assert!(rel(x, y) < 1e-9, "n = {n}, {hold:?}, {what}: {}", rel(x, y));
                }
                assert_eq!(back.states(), g.states());
            }
        }
    }

    /// A discrete pole at z = -0.5 has no real continuous-time equivalent.
    #[test]
    fn d2c_rejects_negative_real_poles() {
        let s = StateSpace::new(
            dmatrix![-0.5],
            dmatrix![1.0],
            dmatrix![1.0],
            dmatrix![0.0],
            Discrete { dt: 0.1 },
        )
        .unwrap();
        assert!(matches!(s.d2c(Hold::Zoh), Err(LtiError::Precondition(_))));
        assert!(matches!(s.d2c(Hold::Foh), Err(LtiError::Precondition(_))));
    }
}
