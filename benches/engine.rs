//! Engine throughput: scenario-steps per second of the CPU backend (f64 and f32, 1 and 2 threads)
//! on a slice of the large scenario set, of the GPU backend (both kernels; only the column kernel on a
//! software driver) on the same runs and on a batch of 65,536 runs, and the GEMM rate of the step's
//! matrix shape for comparison. Set GUSTSWEEP_BENCH_LIGHT=1 for a quick run (fewer samples, shorter
//! window, smaller batches). Without a GPU adapter the GPU group prints why and is skipped.
//!
//! Effective GFLOP/s counts the step as dense work: per run and step, 2 n (n + 4) for the plant
//! (`Phi x + G v`), 2 p (n + 4) for the outputs, plus the controllers' and MDFs' dense products.

use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion, Throughput};
use gustsweep::engine::batch::RunMode;
use gustsweep::engine::dense;
use gustsweep::engine::{build_batch, Batch, CpuBackend, MassSpec, RunSpec, SimSettings};
use nalgebra::DMatrix;
use std::time::Duration;

fn light() -> bool {
    std::env::var_os("GUSTSWEEP_BENCH_LIGHT").is_some()
}

/// `scenarios/large.toml`-like runs: 64 H values x constant masses (cycled), open loop and matched.
fn batch(n_runs: usize, n_steps: usize) -> Batch {
    let b = gustsweep::synth::reference_bundle().expect("reference bundle");
    let masses = [0.15, 0.2, 0.3, 0.375, 0.45, 0.6];
    let runs: Vec<RunSpec> = (0..n_runs)
        .map(|r| {
            let (i, mi) = ((r / 2) % 64, (r / 128) % masses.len());
            RunSpec {
                hgust_m: 4.0 + 16.0 * i as f64 / 63.0,
                amplitude_mps: 1.0 + mi as f64 * 0.5,
                mass: MassSpec::constant(masses[mi]),
                mode: if r % 2 == 0 {
                    RunMode::OpenLoop
                } else {
                    RunMode::Matched
                },
                env: Default::default(),
            }
        })
        .collect();
    let dt = 2e-3;
    let sim = SimSettings {
        dt_s: dt,
        duration_s: dt * (n_steps - 1) as f64,
        t_gust_s: 0.1,
        exc_u_ail_rad: 0.0,
        exc_t_s: 0.0,
        exc_period_s: 0.0,
        defl_limit_rad: None,
        rate_limit_rad_s: None,
        noise: Default::default(),
    };
    build_batch(&b, &runs, &sim).expect("batch")
}

/// Dense flops per run and step.
pub fn flops_per_run_step(b: &Batch) -> f64 {
    let n = f64::from(b.header.n_x);
    let p = f64::from(b.header.n_y);
    let mut f = 2.0 * n * (n + 4.0) + 2.0 * p * (n + 4.0);
    for s in b.ctrls.iter().chain(b.mdfs.iter()) {
        let (x, u, y) = (
            f64::from(s.sys.n_x),
            f64::from(s.sys.n_u),
            f64::from(s.sys.n_y),
        );
        f += 2.0 * (x * (x + u) + y * (x + u));
    }
    f
}

fn engine(c: &mut Criterion) {
    let (n_runs, n_steps) = if light() { (128, 200) } else { (768, 1000) };
    let b = batch(n_runs, n_steps);
    let steps = b.run_steps();
    eprintln!(
        "engine bench: {} runs x {} steps, n_x = {}, {:.0} flop per run-step",
        b.runs.len(),
        b.header.n_steps,
        b.header.n_x,
        flops_per_run_step(&b)
    );
    let mut g = c.benchmark_group("engine_cpu");
    g.throughput(Throughput::Elements(steps));
    g.sample_size(10);
    g.measurement_time(Duration::from_secs(if light() { 3 } else { 20 }));
    for structured in [false, true] {
        let path = if structured { "structured" } else { "dense" };
        for threads in [1usize, 2] {
            let cpu = CpuBackend {
                threads,
                structured,
                ..CpuBackend::default()
            };
            g.bench_with_input(
                BenchmarkId::new(format!("{path}_f64"), threads),
                &b,
                |bch, b| bch.iter(|| cpu.simulate::<f64>(b, &[]).unwrap()),
            );
            g.bench_with_input(
                BenchmarkId::new(format!("{path}_f32"), threads),
                &b,
                |bch, b| bch.iter(|| cpu.simulate::<f32>(b, &[]).unwrap()),
            );
        }
    }
    g.finish();
}

/// Subnormals (issue 11): the 300 g plant, open loop, 256 runs x 5,001 steps (10 s), gust at 0 s
/// (fast states decay into the subnormal range for most of the run) and at 8 s, 80 % of the run
/// (they have not yet), f64 with and without the flush of tiny states, and f32. Scenario-steps per
/// second should not depend on where the gust sits.
fn subnormal(c: &mut Criterion) {
    let b = gustsweep::synth::reference_bundle().expect("reference bundle");
    let (n_runs, n_steps) = if light() { (64, 2001) } else { (256, 5001) };
    let dt = 2e-3;
    let mut g = c.benchmark_group("subnormal");
    g.sample_size(10);
    g.measurement_time(Duration::from_secs(if light() { 3 } else { 15 }));
    let duration_s = dt * (n_steps - 1) as f64;
    // The late gust at 80 % of the run: 8 s of 10 s (in the light run, 1.6 s of 4 s).
    for t_gust in [0.0, 0.8 * duration_s] {
        let runs: Vec<RunSpec> = (0..n_runs)
            .map(|i| RunSpec {
                hgust_m: 4.0 + 16.0 * i as f64 / (n_runs - 1) as f64,
                amplitude_mps: 1.0,
                mass: MassSpec::constant(0.3),
                mode: RunMode::OpenLoop,
                env: Default::default(),
            })
            .collect();
        let sim = SimSettings {
            dt_s: dt,
            duration_s,
            t_gust_s: t_gust,
            exc_u_ail_rad: 0.0,
            exc_t_s: 0.0,
            exc_period_s: 0.0,
            defl_limit_rad: None,
            rate_limit_rad_s: None,
            noise: Default::default(),
        };
        let batch = build_batch(&b, &runs, &sim).expect("batch");
        g.throughput(Throughput::Elements(batch.run_steps()));
        for flush in [true, false] {
            let cpu = CpuBackend {
                threads: 2,
                flush,
                ..CpuBackend::default()
            };
            let label = if flush { "f64" } else { "f64_unflushed" };
            g.bench_with_input(
                BenchmarkId::new(label, format!("gust_at_{t_gust}s")),
                &batch,
                |bch, b| bch.iter(|| cpu.simulate::<f64>(b, &[]).unwrap()),
            );
        }
        let cpu = CpuBackend {
            threads: 2,
            ..CpuBackend::default()
        };
        g.bench_with_input(
            BenchmarkId::new("f32", format!("gust_at_{t_gust}s")),
            &batch,
            |bch, b| bch.iter(|| cpu.simulate::<f32>(b, &[]).unwrap()),
        );
    }
    g.finish();
}

/// The GPU backend on the CPU bench's batch and on 65,536 runs (GPUs only: a software driver steps
/// about 1e5 scenario-steps/s, so it gets the small batch and the column kernel only).
#[cfg(feature = "gpu")]
fn engine_gpu(c: &mut Criterion) {
    use gustsweep::engine::gpu::{GpuBackend, GpuKernel};
    let mut gpu = match GpuBackend::new() {
        Ok(g) => g,
        Err(e) => {
            eprintln!("engine_gpu skipped: {e}");
            return;
        }
    };
    let software = gpu.device_kind() == "cpu";
    eprintln!(
        "engine_gpu on {} [{}] ({})",
        gpu.adapter_name(),
        gpu.device_kind(),
        gpu.driver()
    );
    let sizes: &[(usize, usize)] = match (software, light()) {
        (true, true) => &[(64, 200)],
        (true, false) => &[(256, 1000)],
        (false, true) => &[(768, 1000), (65_536, 200)],
        (false, false) => &[(768, 1000), (65_536, 1000)],
    };
    let kernels: &[GpuKernel] = if software {
        &[GpuKernel::Column]
    } else {
        &[GpuKernel::Tiled, GpuKernel::Column]
    };
    let mut g = c.benchmark_group("engine_gpu");
    g.sample_size(10);
    g.measurement_time(Duration::from_secs(if light() { 3 } else { 20 }));
    for &(n_runs, n_steps) in sizes {
        let b = batch(n_runs, n_steps);
        eprintln!(
            "engine_gpu batch: {} runs x {} steps, {:.0} flop per run-step",
            b.runs.len(),
            b.header.n_steps,
            flops_per_run_step(&b)
        );
        g.throughput(Throughput::Elements(b.run_steps()));
        for &k in kernels {
            gpu.set_kernel(k);
            g.bench_with_input(
                BenchmarkId::new(k.label(), format!("{n_runs}x{n_steps}")),
                &b,
                |bch, b| bch.iter(|| gpu.simulate(b).unwrap()),
            );
        }
    }
    g.finish();
}

#[cfg(not(feature = "gpu"))]
fn engine_gpu(_: &mut Criterion) {
    eprintln!("engine_gpu skipped: built without feature `gpu`");
}

/// The GEMM of the dense step's shape, runs-contiguous: the block's states (48 x n) times `Phi^T`
/// (n x n), n = the plant's state count, f64 and f32, nalgebra's (matrixmultiply) and the engine's
/// own kernel (`engine::dense`).
fn gemm(c: &mut Criterion) {
    let n = 76;
    let runs = CpuBackend::default().block;
    let mut g = c.benchmark_group("gemm_step_shape");
    g.throughput(Throughput::Elements((2 * n * n * runs) as u64));
    g.sample_size(if light() { 10 } else { 50 });
    let a = DMatrix::<f64>::from_fn(runs, n, |i, j| ((i + j) % 5) as f64 * 0.1);
    let x = DMatrix::<f64>::from_fn(n, n, |i, j| ((i * 7 + j * 3) % 11) as f64 * 0.01);
    let mut y = DMatrix::<f64>::zeros(runs, n);
    g.bench_function("nalgebra_f64", |bch| bch.iter(|| y.gemm(1.0, &a, &x, 0.0)));
    let mkn = (runs, n, n);
    g.bench_function("engine_f64", |bch| {
        bch.iter(|| dense::gemm_f64(y.as_mut_slice(), a.as_slice(), x.as_slice(), mkn, false))
    });
    let a32 = a.map(|v| v as f32);
    let x32 = x.map(|v| v as f32);
    let mut y32 = DMatrix::<f32>::zeros(runs, n);
    g.bench_function("nalgebra_f32", |bch| {
        bch.iter(|| y32.gemm(1.0, &a32, &x32, 0.0))
    });
    g.bench_function("engine_f32", |bch| {
        bch.iter(|| {
            dense::gemm_f32(
                y32.as_mut_slice(),
                a32.as_slice(),
                x32.as_slice(),
                mkn,
                false,
            )
        })
    });
    g.finish();
}

criterion_group!(benches, engine, subnormal, engine_gpu, gemm);
criterion_main!(benches);
