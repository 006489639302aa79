//! This machine's FMA peak: one register-resident FMA loop per core (12 independent vector
//! accumulators, enough to cover the FMA latency on two ports), f64 and f32, on 1 thread and on every
//! core. Throughput is counted in flop (2 per lane and FMA), so criterion's "elem/s" reads as flop/s.
//! The engine's dense rates (BENCHMARKS.md) are stated as a fraction of this.

use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion, Throughput};
use std::hint::black_box;
use std::time::Duration;

/// Iterations of the inner loop per call (about 5 ms on one core).
const ITERS: usize = 200_000;
/// Independent accumulators.
const ACC: usize = 12;

/// Vector FMA loops with explicit intrinsics (so the loop is what is measured, not what the
/// auto-vectoriser made of it): AVX-512 where the CPU has it, else AVX2 + FMA; returns the lanes per
/// vector and a value that depends on every accumulator.
#[cfg(target_arch = "x86_64")]
mod x86 {
    use super::{ACC, ITERS};
    use std::arch::x86_64::*;

    macro_rules! fma_loop {
        ($name:ident, $feat:literal, $vec:ty, $set1:ident, $fmadd:ident, $store:ident, $t:ty, $lanes:expr) => {
            #[target_feature(enable = $feat)]
            pub unsafe fn $name(a: $t, b: $t) -> $t {
                let (va, vb) = ($set1(a), $set1(b));
                let mut acc: [$vec; ACC] = [$set1(1.0); ACC];
                for _ in 0..ITERS {
                    for v in acc.iter_mut() {
                        *v = $fmadd(*v, va, vb);
                    }
                }
                let mut out = [0.0 as $t; $lanes];
                let mut sum = 0.0;
                for v in acc {
                    $store(out.as_mut_ptr(), v);
                    sum += out.iter().sum::<$t>();
                }
                sum
            }
        };
    }

    fma_loop!(
        f64_512,
        "avx512f",
        __m512d,
        _mm512_set1_pd,
        _mm512_fmadd_pd,
        _mm512_storeu_pd,
        f64,
        8
    );
    fma_loop!(
        f32_512,
        "avx512f",
        __m512,
        _mm512_set1_ps,
        _mm512_fmadd_ps,
        _mm512_storeu_ps,
        f32,
        16
    );
    fma_loop!(
        f64_256,
        "avx2,fma",
        __m256d,
        _mm256_set1_pd,
        _mm256_fmadd_pd,
        _mm256_storeu_pd,
        f64,
        4
    );
    fma_loop!(
        f32_256,
        "avx2,fma",
        __m256,
        _mm256_set1_ps,
        _mm256_fmadd_ps,
        _mm256_storeu_ps,
        f32,
        8
    );

    /// `(f64 lanes, f64 loop, f32 loop)` of one core.
    pub type Loops = (usize, fn(f64, f64) -> f64, fn(f32, f32) -> f32);

    /// The FMA loops for this CPU, or `None` without AVX2 + FMA.
    pub fn pick() -> Option<Loops> {
        if is_x86_feature_detected!("avx512f") {
            Some((
                8,
                |a, b| unsafe { f64_512(a, b) },
                |a, b| unsafe { f32_512(a, b) },
            ))
        } else if is_x86_feature_detected!("avx2") && is_x86_feature_detected!("fma") {
            Some((
                4,
                |a, b| unsafe { f64_256(a, b) },
                |a, b| unsafe { f32_256(a, b) },
            ))
        } else {
            None
        }
    }
}

fn flops(lanes: usize, threads: usize) -> u64 {
    (ITERS * ACC * lanes * 2 * threads) as u64
}

fn bench(c: &mut Criterion) {
    #[cfg(target_arch = "x86_64")]
    let Some((l64, f64_loop, f32_loop)) = x86::pick() else {
        eprintln!("fma_peak skipped: no AVX2 + FMA");
        return;
    };
    #[cfg(not(target_arch = "x86_64"))]
    {
        eprintln!("fma_peak skipped: x86-64 only");
        return;
    }
    eprintln!("fma_peak: {}-bit vectors", l64 * 64);
    let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
    let mut g = c.benchmark_group("fma_peak");
    g.sample_size(20);
    g.measurement_time(Duration::from_secs(5));
    for threads in [1, cores] {
        g.throughput(Throughput::Elements(flops(l64, threads)));
        g.bench_function(BenchmarkId::new("f64", threads), |bch| {
            bch.iter(|| {
                std::thread::scope(|s| {
                    let hs: Vec<_> = (0..threads)
                        .map(|_| s.spawn(|| f64_loop(black_box(0.999_999_9), black_box(1e-9))))
                        .collect();
                    hs.into_iter().map(|h| h.join().unwrap()).sum::<f64>()
                })
            });
        });
        g.throughput(Throughput::Elements(flops(2 * l64, threads)));
        g.bench_function(BenchmarkId::new("f32", threads), |bch| {
            bch.iter(|| {
                std::thread::scope(|s| {
                    let hs: Vec<_> = (0..threads)
                        .map(|_| s.spawn(|| f32_loop(black_box(0.999_9), black_box(1e-6))))
                        .collect();
                    hs.into_iter().map(|h| h.join().unwrap()).sum::<f32>()
                })
            });
        });
    }
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
