//! Benchmarks of exact discretisation (ZOH / FOH `c2d`) and Hessenberg frequency response
//! (1000 frequencies) at n = 80 and 160, on seeded random stable systems (setup outside the timing).
//!
//! Light mode for CI: set `GUSTSWEEP_BENCH_LIGHT` (any value) for 10 samples and short measurement.

use criterion::{black_box, criterion_group, criterion_main, BenchmarkId, Criterion};
use gustsweep::lti::discretize::Hold;

mod common;
use common::{config, system};

fn bench_c2d(c: &mut Criterion) {
    let mut g = c.benchmark_group("c2d");
    for n in [80, 160] {
        let s = system(n, 0xbe_0000 + n as u64);
        g.bench_with_input(BenchmarkId::new("zoh", n), &s, |b, s| {
            b.iter(|| black_box(s.c2d(0.01, Hold::Zoh).unwrap()))
        });
        g.bench_with_input(BenchmarkId::new("foh", n), &s, |b, s| {
            b.iter(|| black_box(s.c2d(0.01, Hold::Foh).unwrap()))
        });
    }
    g.finish();
}

fn bench_freqresp(c: &mut Criterion) {
    let mut g = c.benchmark_group("freqresp_1000");
    let w: Vec<f64> = (0..1000)
        .map(|i| 10f64.powf(-2.0 + 5.0 * i as f64 / 999.0))
        .collect();
    for n in [80, 160] {
        let s = system(n, 0xbf_0000 + n as u64);
        g.bench_with_input(BenchmarkId::from_parameter(n), &s, |b, s| {
            b.iter(|| black_box(s.freqresp(black_box(&w))))
        });
    }
    g.finish();
}

criterion_group! {
    name = benches;
    config = config();
    targets = bench_c2d, bench_freqresp
}
criterion_main!(benches);
