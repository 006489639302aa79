//! Stabilising solutions of the continuous and discrete algebraic Riccati equations.
//!
//! **CARE** `A^T X + X A - X G X + Q = 0`, `G = B R^-1 B^T`:
//! 1. The matrix sign function of the Hamiltonian `H = [[A, -G], [-Q, -A^T]]` by the scaled Newton
//!    iteration `Z <- (Z / c + c Z^-1) / 2`, `c = |det Z|^(1/2n)` (J. D. Roberts, "Linear model
//!    reduction and solution of the algebraic Riccati equation by use of the sign function",
//!    Int. J. Control 32(4):677–687, 1980, first issued as Cambridge report CUED/B-Control/TR13,
//!    1971; determinant scaling and the symmetric form from R. Byers, "Solving the algebraic
//!    Riccati equation with the matrix sign function", Linear Algebra Appl. 85:267–279, 1987).
//!    The iteration is carried on the symmetric matrix `W = J Z`, `J = [[0, I], [-I, 0]]`, as
//!    `W <- (W / c + c J W^-1 J) / 2` and re-symmetrised each step, which keeps the iterate
//!    Hamiltonian (Byers 1987, §3).
//! 2. With `S = sign(H)`, the stable invariant subspace `[I; X]` is the null space of `S + I`, so X
//!    is the least-squares solution of `[S12; S22 + I] X = -[S11 + I; S21]` (Byers 1987, eq. 9),
//!    computed by Householder QR. A rank-deficient left side means the stable subspace is no graph:
//!    `(A, B)` is not stabilisable.
//! 3. Newton–Kleinman refinement in correction form (D. L. Kleinman, "On an iterative technique for
//!    Riccati equation computations", IEEE Trans. Autom. Control 13(1):114–115, 1968):
//!    `(A - G X)^T E + E (A - G X) + Res(X) = 0`, `X <- X + E`. The Lyapunov equation is solved by
//!    the sign function of `[[Ac, 0], [Res, -Ac^T]]` (Roberts 1971; P. Benner and E. S.
//!    Quintana-Ortí, "Solving stable generalized Lyapunov equations with the matrix sign function",
//!    Numer. Algorithms 20:75–100, 1999, §3), whose convergence to `-I` also certifies that
//!    `A - G X` is stable.
//!
//! **DARE** `A^T X A - X - A^T X B (R + B^T X B)^-1 B^T X A + Q = 0`:
//! 1. The structure-preserving doubling algorithm (SDA; E. K.-W. Chu, H.-Y. Fan, W.-W. Lin and
//!    C.-S. Wang, "Structure-preserving algorithms for periodic discrete-time algebraic Riccati
//!    equations", Int. J. Control 77(8):767–788, 2004): `A0 = A, G0 = G, H0 = Q`,
//!    `A' = A (I + G H)^-1 A`, `G' = G + A (I + G H)^-1 G A^T`, `H' = H + A^T H (I + G H)^-1 A`;
//!    `H_k -> X` quadratically when the symplectic pencil has no eigenvalue on the unit circle.
//! 2. Hewer refinement (G. A. Hewer, "An iterative technique for the computation of the steady
//!    state gains for the discrete optimal regulator", IEEE Trans. Autom. Control 16(4):382–384,
//!    1971) in correction form: `Ad^T E Ad - E + Res(X) = 0` with `Ad = A - B K`,
//!    `K = (R + B^T X B)^-1 B^T X A`, solved by the squared Smith iteration (R. A. Smith, "Matrix
//!    equation XA + BX = C", SIAM J. Appl. Math. 16(1):198–201, 1968), whose convergence certifies
//!    that `Ad` is Schur stable.
//!
//! Neither method needs an ordered Schur form. The dense kernels are a blocked LU factorisation
//! with partial pivoting whose trailing updates and triangular solves run through matrix products
//! (matrixmultiply via nalgebra's `gemm`), which keeps n = 200 well under a second even in the
//! debug test profile.

mod care;
mod common;
mod dare;
mod dense;
mod sign;

pub use care::{care, care_indefinite, care_residual, lqr};
pub use dare::{dare, dare_residual, dlqr};

#[cfg(test)]
mod tests {
    use super::*;
    use crate::lti::linalg::spectral_radius;
    use crate::lti::lyap::tests::SplitMix;
    use crate::lti::schur::RealSchur;
    use crate::lti::{LtiError, Mat};
    use nalgebra::dmatrix;

    fn spectral_abscissa(a: &Mat) -> f64 {
        RealSchur::new(a, "test")
            .unwrap()
            .eigenvalues()
            .iter()
            .map(|l| l.re)
            .fold(f64::MIN, f64::max)
    }
    /// Random problems n = 10, 80, 200 with unstable A (half its eigenvalues in the right half
    /// plane): residual below 1e-10 relative and a stable closed loop (issue 2).
    #[test]
    fn random_care_and_dare() {
        let mut rng = SplitMix(0xC0FFEE);
        for n in [10, 80, 200] {
            let m = n / 5 + 1;
            let a = rng.matrix(n, n) / (n as f64).sqrt();
            let b = rng.matrix(n, m);
            let c = rng.matrix(n / 2, n);
            let q = c.transpose() * &c + Mat::identity(n, n) * 0.1;
            let r = Mat::identity(m, m) + Mat::from_diagonal_element(m, m, 0.5);
            let t0 = std::time::Instant::now();
            let (k, x) = lqr(&a, &b, &q, &r).unwrap();
            let dt = t0.elapsed();
            let res = care_residual(&a, &b, &q, &r, &x);
            eprintln!(
                "care n = {n}: {dt:?}, relative residual {res:.2e}, ||X||_F = {:.3e}",
                x.norm()
            );
            assert!(res < 1e-10, "care n = {n}: residual {res}");
            assert!(spectral_abscissa(&(&a - &b * &k)) < 0.0);
            // Discrete: scale A to spectral radius 1.3 (unstable).
            let ad = &a * (1.3 / spectral_radius(&a));
            let t0 = std::time::Instant::now();
            let (kd, xd) = dlqr(&ad, &b, &q, &r).unwrap();
            let dt = t0.elapsed();
            let res = dare_residual(&ad, &b, &q, &r, &xd);
            eprintln!("dare n = {n}: {dt:?}, relative residual {res:.2e}");
            assert!(res < 1e-10, "dare n = {n}: residual {res}");
            assert!(spectral_radius(&(&ad - &b * &kd)) < 1.0);
        }
    }

    /// No stabilising solution: an unstable mode that B cannot reach, and a Hamiltonian with
    /// eigenvalues on the imaginary axis (undamped oscillator with Q = 0).
    #[test]
    fn unsolvable_problems_are_errors() {
        let a = dmatrix![1.0, 0.0; 0.0, -1.0];
        let b = dmatrix![0.0; 1.0];
        let e = care(&a, &b, &Mat::identity(2, 2), &dmatrix![1.0]).unwrap_err();
        assert!(
            matches!(e, LtiError::Precondition(_) | LtiError::NotConverged { .. }),
            "{e}"
        );
        let ad = dmatrix![1.5, 0.0; 0.0, 0.5];
        assert!(dare(&ad, &b, &Mat::identity(2, 2), &dmatrix![1.0]).is_err());
        let osc = dmatrix![0.0, 1.0; -1.0, 0.0];
        let e = care(&osc, &b, &Mat::zeros(2, 2), &dmatrix![1.0]).unwrap_err();
        assert!(
            matches!(e, LtiError::Precondition(_) | LtiError::NotConverged { .. }),
            "{e}"
        );
        let e = care(&a, &b, &Mat::identity(2, 2), &dmatrix![-1.0]).unwrap_err();
        assert!(e.to_string().contains("positive definite"), "{e}");
        let e = care(&a, &b, &dmatrix![1.0, 2.0; 0.0, 1.0], &dmatrix![1.0]).unwrap_err();
        assert!(e.to_string().contains("Q must be symmetric"), "{e}");
    }
}
