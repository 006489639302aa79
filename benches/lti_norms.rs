//! Benchmarks of the Riccati solvers (CARE by the Hamiltonian sign function + Newton–Kleinman,
//! DARE by structured doubling + Hewer) and the H-infinity norm (Bruinsma–Steinbuch) at n = 80 and
//! 160, on seeded random stable systems (setup outside the timing).
//!
//! Light mode for CI: set `GUSTSWEEP_BENCH_LIGHT` (any value) for 10 samples and short measurement.

use criterion::{black_box, criterion_group, criterion_main, BenchmarkId, Criterion};
use gustsweep::lti::norms::hinf_norm;
use gustsweep::lti::riccati::{care, dare};
use gustsweep::lti::{Continuous, Mat, StateSpace};

mod common;
use common::{config, system};

/// LQR weights: `Q = C^T C + 0.1 I`, `R = I`.
fn weights(s: &StateSpace<Continuous>) -> (Mat, Mat) {
    let n = s.n_states();
    let q = s.c().transpose() * s.c() + Mat::identity(n, n) * 0.1;
    (q, Mat::identity(s.n_inputs(), s.n_inputs()))
}

fn bench_riccati(c: &mut Criterion) {
    let mut g = c.benchmark_group("riccati");
    for n in [80, 160] {
        let s = system(n, 0xca_0000 + n as u64);
        let (q, r) = weights(&s);
        g.bench_with_input(BenchmarkId::new("care", n), &s, |b, s| {
            b.iter(|| black_box(care(s.a(), s.b(), &q, &r).unwrap()))
        });
        // A discrete plant with the same structure: A_d = I + 0.1 A (spectral radius < 1).
        let ad = Mat::identity(n, n) + s.a() * 0.1;
        g.bench_with_input(BenchmarkId::new("dare", n), &ad, |b, ad| {
            b.iter(|| black_box(dare(ad, s.b(), &q, &r).unwrap()))
        });
    }
    g.finish();
}

fn bench_hinf(c: &mut Criterion) {
    let mut g = c.benchmark_group("hinf_norm");
    for n in [80, 160] {
        let s = system(n, 0xcb_0000 + n as u64);
        g.bench_with_input(BenchmarkId::from_parameter(n), &s, |b, s| {
            b.iter(|| black_box(hinf_norm(s, 1e-9).unwrap()))
        });
    }
    g.finish();
}

criterion_group! {
    name = benches;
    config = config();
    targets = bench_riccati, bench_hinf
}
criterion_main!(benches);
