//! What the lti benchmarks share: the seeded random test system and the criterion configuration.

use criterion::Criterion;
use gustsweep::lti::{Continuous, Mat, StateSpace};
use gustsweep::rng::SplitMix;
use std::time::Duration;

/// Random stable system: spectrum roughly in |s + 1.5| < 1 (circular law); 3 inputs (two commands
/// and the gust, as the plant) and 8 outputs.
pub fn system(n: usize, seed: u64) -> StateSpace<Continuous> {
    let mut rng = SplitMix(seed);
    #[allow(clippy::cast_precision_loss)]
    let a = rng.matrix(n, n) * (3.0 / n as f64).sqrt() - Mat::identity(n, n) * 1.5;
    StateSpace::new(
        a,
        rng.matrix(n, 3),
        rng.matrix(8, n),
        rng.matrix(8, 3),
        Continuous,
    )
    .expect("valid system")
}

/// Criterion's defaults, or 10 short samples when `GUSTSWEEP_BENCH_LIGHT` is set (CI-sized runs).
pub fn config() -> Criterion {
    let c = Criterion::default();
    if std::env::var_os("GUSTSWEEP_BENCH_LIGHT").is_some() {
        c.sample_size(10)
            .warm_up_time(Duration::from_millis(200))
            .measurement_time(Duration::from_millis(500))
    } else {
        c
    }
}
