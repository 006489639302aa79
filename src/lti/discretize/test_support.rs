//! Helpers of the discretisation tests: seeded random matrices and stable systems, relative errors.

use crate::lti::{Continuous, Mat, StateSpace};

pub(super) use crate::rng::SplitMix as Rng;

/// A random matrix with spectrum roughly in the disc |s + 1.5| < 1 (circular law: uniform [-1,1]
/// entries have variance 1/3).
fn stable_a(rng: &mut Rng, n: usize) -> Mat {
    rng.matrix(n, n) * (3.0 / n as f64).sqrt() - Mat::identity(n, n) * 1.5
}

pub(super) fn rel(a: &Mat, b: &Mat) -> f64 {
    (a - b).norm() / b.norm().max(f64::MIN_POSITIVE)
}

/// Largest entrywise relative error.
pub(super) fn entry_rel(a: &Mat, b: &Mat) -> f64 {
    a.iter()
        .zip(b.iter())
        .map(|(x, y)| (x - y).abs() / y.abs())
        .fold(0.0, f64::max)
}

pub(super) fn random_system(rng: &mut Rng, n: usize, m: usize, p: usize) -> StateSpace<Continuous> {
    let a = stable_a(rng, n);
    StateSpace::new(
        a,
        rng.matrix(n, m),
        rng.matrix(p, n),
        rng.matrix(p, m),
        Continuous,
    )
    .unwrap()
}
