//! GPU backend agreement (DESIGN.md §7): the same batches on CPU f64, CPU f32 and the GPU.
//!
//! Peaks agree within 1e-4 relative between CPU f32 and GPU and within 1e-3 relative between CPU f64
//! and GPU; statuses and selected cases are identical. The batches cover more than 10,000 steps (a
//! shader loop truncated by Mesa's 65,535-iteration limit would show), mass ramps, MMAC switching,
//! multi-rate controllers, actuator saturation and a diverging closed loop.
//!
//! Without a GPU adapter these tests print why and pass; with `GUSTSWEEP_REQUIRE_GPU=1` (CI, on the
//! software Vulkan driver), or wherever that driver is installed, they fail instead.

#![cfg(feature = "gpu")]

mod common;

use gustsweep::bundle::{
    Bundle, DesignCase, EvaluatorParams, GridPlant, Provenance, SwitchingParams, System,
};
use gustsweep::engine::batch::{status, RunMode};
use gustsweep::engine::gpu::{GpuBackend, GpuKernel};
use gustsweep::engine::{
    build_batch, Batch, CpuBackend, MassSpec, RunOutput, RunSpec, SimSettings,
};
use gustsweep::lti::discretize::Hold;
use gustsweep::lti::{Continuous, Mat, StateSpace};
use gustsweep::rng::SplitMix;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::{Mutex, OnceLock};
use std::time::Instant;

/// One device for the whole test binary; tests take turns on it (clean timings on a shared machine).
fn gpu() -> Option<std::sync::MutexGuard<'static, GpuBackend>> {
    static GPU: OnceLock<Result<Mutex<GpuBackend>, String>> = OnceLock::new();
    let g = GPU.get_or_init(|| {
        let t = Instant::now();
        let r = GpuBackend::new().map(Mutex::new).map_err(|e| e.to_string());
        if let Ok(g) = &r {
            let g = g.lock().expect("fresh mutex");
            eprintln!(
                "GPU: {} [{}] ({}), device and pipelines in {:.2} s",
                g.adapter_name(),
                g.device_kind(),
                g.driver(),
                t.elapsed().as_secs_f64()
            );
        }
        r
    });
    match g {
        Ok(m) => Some(m.lock().unwrap_or_else(std::sync::PoisonError::into_inner)),
        Err(e) => {
            if let Some(why) = common::backends::gpu_required() {
                panic!("{why}, but the GPU backend is unavailable: {e}");
            }
            eprintln!("skipping GPU test: {e} (set GUSTSWEEP_REQUIRE_GPU=1 to fail instead)");
            None
        }
    }
}

// --- A small synthetic plant family -----------------------------------------------------------------
//
// Three lightly damped modes (pitch-like, first and second wing bending) whose frequencies and control
// effectiveness fall with the tip mass, and a first-order gust lag (Kuessner-like). States
// [e1, e1', e2, e2', e3, e3', g]; inputs u_ail, u_rud [rad], w_gust [m/s]; the outputs of DESIGN.md §3.
// Accelerations have command feedthrough, alpha has gust feedthrough, as in the reference model.

const AIRSPEED: f64 = 50.0;
const OMEGA0: [f64; 3] = [5.0, 16.0, 40.0];
const ZETA: [f64; 3] = [0.4, 0.03, 0.04];
const B_AIL: [f64; 3] = [-20.0, 60.0, 80.0];
const B_RUD: [f64; 3] = [-40.0, 10.0, 5.0];
const B_GUST: [f64; 3] = [-2.0, 8.0, 10.0];
const MU: f64 = 30.0;
const OUTPUTS: [&str; 8] = [
    "theta", "q", "v_ias", "alpha", "az_fu", "az_wtl", "az_wtr", "wrbm",
];
const INPUTS: [&str; 3] = ["u_ail", "u_rud", "w_gust"];
const MEASURED: [&str; 7] = ["theta", "q", "v_ias", "alpha", "az_fu", "az_wtl", "az_wtr"];
const CASES: [(&str, f64); 3] = [("450g", 0.45), ("300g", 0.30), ("150g", 0.15)];
const GRID: [f64; 5] = [0.15, 0.225, 0.30, 0.375, 0.45];

/// Plant matrices with the three main modes and `extra` further lightly damped modes (50..., rad/s,
/// weakly coupled to the WRBM): 2 (3 + extra) + 1 states, the gust lag last.
fn plant_matrices(m_tip: f64, extra: usize) -> (Mat, Mat, Mat, Mat) {
    let mass = 1.0 + m_tip;
    let modes = 3 + extra;
    let n = 2 * modes + 1;
    let lag = n - 1;
    let mut rng = SplitMix(0x5eed);
    let mut a = Mat::zeros(n, n);
    let mut b = Mat::zeros(n, 3);
    for j in 0..modes {
        let (w0, z, ba, br, bg) = if j < 3 {
            (OMEGA0[j], ZETA[j], B_AIL[j], B_RUD[j], B_GUST[j])
        } else {
            (
                50.0 + 10.0 * (j - 3) as f64,
                0.05,
                5.0 * rng.uniform(),
                5.0 * rng.uniform(),
                rng.uniform(),
            )
        };
        let w = w0 / (mass / 1.3).sqrt();
        a[(2 * j, 2 * j + 1)] = 1.0;
        a[(2 * j + 1, 2 * j)] = -w * w;
        a[(2 * j + 1, 2 * j + 1)] = -2.0 * z * w;
        a[(2 * j + 1, lag)] = bg;
        b[(2 * j + 1, 0)] = ba / mass;
        b[(2 * j + 1, 1)] = br / mass;
    }
    a[(lag, lag)] = -MU;
    b[(lag, 2)] = MU;
    let mut c = Mat::zeros(8, n);
    let mut d = Mat::zeros(8, 3);
    c[(0, 0)] = 1.0;
    c[(1, 1)] = 1.0;
    c[(2, 3)] = 0.5;
    c[(3, 0)] = 1.0;
    c[(3, 1)] = 0.1;
    d[(3, 2)] = 1.0 / AIRSPEED;
    for k in 0..n {
        c[(4, k)] = a[(1, k)];
        c[(5, k)] = a[(3, k)] + 0.5 * a[(5, k)];
        c[(6, k)] = c[(5, k)];
    }
    for k in 0..3 {
        d[(4, k)] = b[(1, k)];
        d[(5, k)] = b[(3, k)] + 0.5 * b[(5, k)];
        d[(6, k)] = d[(5, k)];
    }
    c[(7, 0)] = 50.0;
    c[(7, 2)] = 400.0;
    c[(7, 4)] = 100.0;
    for j in 3..modes {
        c[(7, 2 * j)] = 5.0;
    }
    (a, b, c, d)
}

fn plant(m_tip: f64, extra: usize) -> StateSpace<Continuous> {
    let (a, b, c, d) = plant_matrices(m_tip, extra);
    StateSpace::with_names(a, b, c, d, Continuous, &INPUTS, &OUTPUTS).expect("plant")
}

/// Controller: two first-order filters on az_wtl and q, fed back to the ailerons and ruddervators
/// (zero feedthrough), plus `extra` weakly coupled filter states on theta. `gain` scales both loops.
fn controller(gain: f64, extra: usize) -> StateSpace<Continuous> {
    let ins = ["theta", "q", "az_fu", "az_wtl", "az_wtr"];
    let n = 2 + extra;
    let mut a = Mat::zeros(n, n);
    let mut b = Mat::zeros(n, 5);
    let mut c = Mat::zeros(2, n);
    a[(0, 0)] = -10.0;
    a[(1, 1)] = -10.0;
    b[(0, 3)] = 10.0;
    b[(1, 1)] = 10.0;
    c[(0, 0)] = -0.004 * gain;
    c[(1, 1)] = 0.05 * gain;
    for j in 0..extra {
        a[(2 + j, 2 + j)] = -(5.0 + j as f64);
        b[(2 + j, 0)] = 1.0;
        c[(j % 2, 2 + j)] = 1e-4;
    }
    StateSpace::with_names(
        a,
        b,
        c,
        Mat::zeros(2, 5),
        Continuous,
        &ins,
        &["u_ail", "u_rud"],
    )
    .expect("controller")
}

/// MDF of case m: simulation model of plant(m) driven by the commands; residual r = q - q_hat.
/// `extra` more states (a chain of stable first-order filters on az_wtl, weakly added to r) make it
/// large enough for the tiled kernel to stage it in several row and column chunks.
fn mdf(m_tip: f64, modes: usize, extra: usize) -> StateSpace<Continuous> {
    let (a, b, c, _) = plant_matrices(m_tip, modes);
    let np = a.nrows();
    let n = np + extra;
    let mut ins: Vec<&str> = MEASURED.to_vec();
    ins.extend(["u_ail", "u_rud"]);
    let mut aq = Mat::zeros(n, n);
    aq.view_mut((0, 0), (np, np)).copy_from(&a);
    let mut bq = Mat::zeros(n, 9);
    let mut cq = Mat::zeros(1, n);
    for k in 0..np {
        bq[(k, 7)] = b[(k, 0)];
        bq[(k, 8)] = b[(k, 1)];
        cq[(0, k)] = -c[(1, k)];
    }
    for j in 0..extra {
        let i = np + j;
        aq[(i, i)] = -(2.0 + j as f64);
        if j == 0 {
            bq[(i, 5)] = 1.0;
        } else {
            aq[(i, i - 1)] = 1.0;
        }
        cq[(0, i)] = 1e-4;
    }
    let mut dq = Mat::zeros(1, 9);
    dq[(0, 1)] = 1.0;
    StateSpace::with_names(aq, bq, cq, dq, Continuous, &ins, &["r"]).expect("mdf")
}

/// Variants of the test bundle.
#[derive(Default, Clone, Copy)]
struct Variant {
    /// Controllers as discrete systems at this sample time (multi-rate), else continuous.
    ctrl_dt: Option<f64>,
    /// This case's controller is replaced by a destabilising one.
    bad_case: Option<usize>,
    /// Extra states of case 0's MDF (of every MDF with `all_mdfs`).
    mdf_extra: usize,
    /// `mdf_extra` applies to every MDF.
    all_mdfs: bool,
    /// Extra plant modes (the MDFs model them too).
    plant_modes: usize,
    /// Extra controller states.
    ctrl_extra: usize,
}

fn bundle(v: Variant) -> Bundle {
    let cases = CASES
        .iter()
        .enumerate()
        .map(|(i, &(label, m))| {
            let gain = if v.bad_case == Some(i) {
                -400.0
            } else {
                1.0 + 0.5 * i as f64
            };
            let k = controller(gain, v.ctrl_extra);
            let k = match v.ctrl_dt {
                Some(dt) => System::Discrete(k.c2d(dt, Hold::Zoh).expect("c2d")),
                None => System::Continuous(k),
            };
            let extra = if i == 0 || v.all_mdfs { v.mdf_extra } else { 0 };
            DesignCase {
                label: label.into(),
                tip_mass_kg: m,
                plant: plant(m, v.plant_modes).into(),
                mdf: Some(System::Continuous(mdf(m, v.plant_modes, extra))),
                controller: Some(k),
            }
        })
        .collect();
    let b = Bundle {
        name: "gpu-test".into(),
        airspeed_mps: AIRSPEED,
        cases,
        mass_grid: GRID
            .iter()
            .map(|&m| GridPlant {
                tip_mass_kg: m,
                plant: plant(m, v.plant_modes).into(),
            })
            .collect(),
        evaluator: EvaluatorParams::default(),
        switching: SwitchingParams::default(),
        robust_controller: None,
        load_output: "wrbm".into(),
        shared_state_basis: true,
        provenance: Provenance::default(),
    };
    b.validate().expect("valid bundle");
    b
}

fn settings(duration_s: f64) -> SimSettings {
    SimSettings {
        dt_s: 0.002,
        duration_s,
        t_gust_s: 15.0f64.min(duration_s - 4.0),
        exc_u_ail_rad: 1f64.to_radians(),
        exc_t_s: 1.0,
        exc_period_s: 0.0,
        defl_limit_rad: None,
        rate_limit_rad_s: None,
        noise: Default::default(),
    }
}

fn runs(masses: &[MassSpec], modes: &[RunMode], gusts: &[(f64, f64)]) -> Vec<RunSpec> {
    let mut v = Vec::new();
    for &mass in masses {
        for &mode in modes {
            for &(hgust_m, amplitude_mps) in gusts {
                v.push(RunSpec {
                    hgust_m,
                    amplitude_mps,
                    mass,
                    mode,
                    env: Default::default(),
                });
            }
        }
    }
    v
}

const ALL_MODES: [RunMode; 4] = [
    RunMode::OpenLoop,
    RunMode::Matched,
    RunMode::Mmac,
    RunMode::Fixed(2),
];

fn ramp(from: f64, to: f64, t0: f64, dur: f64) -> MassSpec {
    MassSpec {
        from_kg: from,
        to_kg: to,
        t_start_s: t0,
        duration_s: dur,
    }
}

// --- Comparison ---------------------------------------------------------------------------------------

/// `|g - c| <= tol max(|c|, floor)`, floor a small fraction of the batch's largest peak (values near zero,
/// e.g. a WRBM at the gust start, are compared on the batch's scale).
fn compare(what: &str, batch: &Batch, gpu: &[RunOutput], cpu: &[RunOutput], tol: f64) {
    assert_eq!(gpu.len(), cpu.len());
    let scale = cpu
        .iter()
        .filter(|o| o.status != status::DIVERGED)
        .map(|o| o.wrbm_peak_pos_nm.abs().max(o.wrbm_peak_neg_nm.abs()))
        .fold(0.0, f64::max);
    let floor = 1e-3 * scale;
    for (i, (g, c)) in gpu.iter().zip(cpu).enumerate() {
        let r = &batch.runs[i];
        let ctx = format!(
            "{what}: run {i} (mode {}, H {} m, mass {}..{} kg)",
            r.mode, r.hgust_m, r.mass_from_kg, r.mass_to_kg
        );
        assert_eq!(g.status, c.status, "{ctx}: status");
        assert_eq!(g.case_at_gust, c.case_at_gust, "{ctx}: case at gust");
        for (name, a, b) in [
            ("peak+", g.wrbm_peak_pos_nm, c.wrbm_peak_pos_nm),
            ("peak-", g.wrbm_peak_neg_nm, c.wrbm_peak_neg_nm),
            ("wrbm at gust", g.wrbm_at_gust_nm, c.wrbm_at_gust_nm),
        ] {
            let lim = tol * b.abs().max(floor);
            assert!(
                (a - b).abs() <= lim,
                "{ctx}: {name} GPU {a} vs CPU {b} (|diff| {:.3e} > {lim:.3e})",
                (a - b).abs()
            );
        }
    }
}

fn max_rel(gpu: &[RunOutput], cpu: &[RunOutput]) -> f64 {
    gpu.iter()
        .zip(cpu)
        .filter(|(_, c)| c.status != status::DIVERGED)
        .flat_map(|(g, c)| {
            [
                (g.wrbm_peak_pos_nm, c.wrbm_peak_pos_nm),
                (g.wrbm_peak_neg_nm, c.wrbm_peak_neg_nm),
            ]
        })
        .filter(|(_, c)| c.abs() > 0.0)
        .map(|(g, c)| ((g - c) / c).abs())
        .fold(0.0, f64::max)
}

/// Runs the batch on the three backends (the GPU with `kernel`), checks agreement, prints timings;
/// returns the CPU f64 outputs.
fn agree(what: &str, gpu: &mut GpuBackend, kernel: GpuKernel, batch: &Batch) -> Vec<RunOutput> {
    let cpu = CpuBackend::default();
    let ref64 = cpu.simulate::<f64>(batch, &[]).expect("cpu f64").outputs;
    let ref32 = cpu.simulate::<f32>(batch, &[]).expect("cpu f32").outputs;
    gpu.set_kernel(kernel);
    let what = format!("{what} [{} kernel]", kernel.label());
    let t = Instant::now();
    let (out, stats) = gpu.simulate_with_stats(batch, None, None).expect("gpu");
    let secs = t.elapsed().as_secs_f64();
    #[allow(clippy::cast_precision_loss)]
    let rate = batch.run_steps() as f64 / secs;
    eprintln!(
        "{what}: {} runs x {} steps on {}: {secs:.3} s, {rate:.3e} scenario-steps/s ({} columns, {} dispatches of {} steps); \
         max rel. peak diff vs f32 {:.2e}, vs f64 {:.2e}",
        batch.runs.len(),
        batch.header.n_steps,
        gpu.adapter_name(),
        stats.columns,
        stats.dispatches,
        stats.steps_per_dispatch,
        max_rel(&out, &ref32),
        max_rel(&out, &ref64)
    );
    compare(
        &format!("{what} (GPU vs CPU f32)"),
        batch,
        &out,
        &ref32,
        1e-4,
    );
    compare(
        &format!("{what} (GPU vs CPU f64)"),
        batch,
        &out,
        &ref64,
        1e-3,
    );
    ref64
}

// --- Tests --------------------------------------------------------------------------------------------

/// 10,001 steps; constant masses on and off the grid, a ramp through the gust; all four controller
/// modes; two gusts. Also checks that the scenario really switches (MMAC selects the case nearest a
/// constant mass) and that every run completes.
#[test]
fn long_batch_with_ramps_and_switching_agrees() {
    let Some(mut gpu) = gpu() else { return };
    let b = bundle(Variant::default());
    let sim = settings(20.0);
    let masses = [
        MassSpec::constant(0.30),
        MassSpec::constant(0.18),
        ramp(0.45, 0.15, 5.0, 20.0),
    ];
    let r = runs(&masses, &ALL_MODES, &[(5.0, 1.0), (15.0, 2.0)]);
    let batch = build_batch(&b, &r, &sim).expect("batch");
    assert!(batch.header.n_steps >= 10_000);
    let ref64 = agree("long batch", &mut gpu, GpuKernel::Column, &batch);
    for (i, (o, rs)) in ref64.iter().zip(&r).enumerate() {
        assert_eq!(o.status, status::OK, "run {i}");
        assert!(
            o.wrbm_peak_pos_nm > 0.0 && o.wrbm_peak_neg_nm > 0.0,
            "run {i}"
        );
        if rs.mode == RunMode::Mmac && rs.mass.duration_s == 0.0 {
            let want = if rs.mass.from_kg == 0.18 { 2 } else { 1 };
            assert_eq!(o.case_at_gust, want, "run {i}: MMAC selection");
        }
    }
}

/// Deflection and rate limits that the excitation and the controllers hit, with discrete controllers
/// updated every second step (multi-rate holds) and a 40-state MDF.
#[test]
fn saturation_and_multirate_agree() {
    let Some(mut gpu) = gpu() else { return };
    let b = bundle(Variant {
        ctrl_dt: Some(0.004),
        mdf_extra: 33,
        ..Variant::default()
    });
    let mut sim = settings(16.0);
    sim.defl_limit_rad = Some(0.01);
    sim.rate_limit_rad_s = Some(0.25);
    let masses = [MassSpec::constant(0.30), ramp(0.40, 0.20, 3.0, 10.0)];
    let r = runs(
        &masses,
        &[RunMode::OpenLoop, RunMode::Matched, RunMode::Mmac],
        &[(10.0, 4.0)],
    );
    let batch = build_batch(&b, &r, &sim).expect("batch");
    assert!(batch.ctrls.iter().all(|c| c.sys.every == 2));
    let ref64 = agree("saturation", &mut gpu, GpuKernel::Column, &batch);
    assert!(ref64.iter().all(|o| o.status == status::OK));
    assert_limits_active(&batch, 1, &sim);
}

/// The aileron command of run `run` sits at the deflection limit and moves at the rate limit.
fn assert_limits_active(batch: &Batch, run: usize, sim: &SimSettings) {
    let h = &CpuBackend::default()
        .simulate::<f64>(batch, &[run])
        .expect("history")
        .histories[0];
    let umax = h.u_ail_rad.iter().fold(0.0f64, |m, u| m.max(u.abs()));
    let rmax = h
        .u_ail_rad
        .windows(2)
        .map(|w| (w[1] - w[0]).abs() / sim.dt_s)
        .fold(0.0, f64::max);
    let (d, r) = (
        sim.defl_limit_rad.expect("limit"),
        sim.rate_limit_rad_s.expect("limit"),
    );
    assert!(
        (umax - d).abs() < 1e-12,
        "deflection limit not reached: {umax}"
    );
    assert!((rmax - r).abs() < 1e-9, "rate limit not reached: {rmax}");
}

/// A destabilising controller (case 150g) makes `fixed:150g` diverge; the other runs complete.
#[test]
fn diverging_run_agrees() {
    let Some(mut gpu) = gpu() else { return };
    let b = bundle(Variant {
        bad_case: Some(2),
        ..Variant::default()
    });
    let sim = settings(12.0);
    let r = runs(
        &[MassSpec::constant(0.30)],
        &[RunMode::OpenLoop, RunMode::Matched, RunMode::Fixed(2)],
        &[(8.0, 1.0)],
    );
    let batch = build_batch(&b, &r, &sim).expect("batch");
    let ref64 = agree("diverging", &mut gpu, GpuKernel::Column, &batch);
    assert_eq!(
        ref64.iter().map(|o| o.status).collect::<Vec<_>>(),
        [status::OK, status::OK, status::DIVERGED]
    );
}

/// More runs than one chunk holds: the batch is cut into chunks of 64 columns, with identical results.
#[test]
fn chunked_batch_is_identical() {
    let Some(mut gpu) = gpu() else { return };
    let b = bundle(Variant::default());
    let sim = SimSettings {
        t_gust_s: 1.0,
        ..settings(2.0)
    };
    let gusts: Vec<(f64, f64)> = (0..22).map(|i| (4.0 + i as f64, 1.0)).collect();
    let r = runs(
        &[MassSpec::constant(0.30), ramp(0.45, 0.15, 0.0, 2.0)],
        &ALL_MODES[..3],
        &gusts,
    );
    let batch = build_batch(&b, &r, &sim).expect("batch");
    gpu.set_kernel(GpuKernel::Column);
    let (whole, s1) = gpu.simulate_with_stats(&batch, None, None).expect("gpu");
    // Progress counts runs-equivalents up to the number of runs, over chunks and command buffers.
    let progress = AtomicUsize::new(0);
    let (chunked, s2) = gpu
        .simulate_with_stats(&batch, Some(64), Some(&progress))
        .expect("gpu chunked");
    assert_eq!((s1.chunks, s2.chunks), (1, 3));
    assert_eq!(progress.load(Ordering::Relaxed), r.len());
    assert_eq!(s1.columns, r.len());
    assert_eq!(whole, chunked);
    compare(
        "chunked",
        &batch,
        &chunked,
        &CpuBackend::default()
            .simulate::<f32>(&batch, &[])
            .expect("cpu")
            .outputs,
        1e-4,
    );
}

/// The tiled kernel (the one real GPUs run): one tile with a mass ramp, all controller modes, MMAC,
/// saturation, multi-rate controllers and a 67-state MDF staged in two row chunks and three column chunks.
/// Shorter than the other batches (the tiled kernel is slow on software drivers), still over a dozen
/// dispatches long.
#[test]
fn tiled_kernel_agrees() {
    let Some(mut gpu) = gpu() else { return };
    let b = bundle(Variant {
        ctrl_dt: Some(0.004),
        mdf_extra: 60,
        ..Variant::default()
    });
    let mut sim = SimSettings {
        t_gust_s: 2.0,
        exc_t_s: 0.5,
        exc_period_s: 0.0,
        ..settings(4.0)
    };
    sim.defl_limit_rad = Some(0.01);
    sim.rate_limit_rad_s = Some(0.25);
    let r = runs(
        &[ramp(0.42, 0.18, 0.0, 4.0)],
        &ALL_MODES,
        &[(6.0, 4.0), (12.0, 2.0)],
    );
    let batch = build_batch(&b, &r, &sim).expect("batch");
    assert!(batch.mdfs[0].sys.n_x > 64 && batch.mdfs[0].sys.n_x + batch.mdfs[0].sys.n_u > 64);
    let ref64 = agree("tiled", &mut gpu, GpuKernel::Tiled, &batch);
    assert!(ref64.iter().all(|o| o.status == status::OK));
    assert_limits_active(&batch, 1, &sim);
}

/// Timing of reference-size systems (NOTE.md §0: 76 plant states, 10-state controllers, MDFs of ~78
/// states): 75 plant states, 78-state MDFs, 10-state controllers, both kernels against the CPU backend on
/// all cores. Not part of the suite (slow on software drivers); run on a GPU machine with
/// `cargo test --release --test gpu -- --ignored --nocapture`. `GUSTSWEEP_TIMING_RUNS` sets the runs
/// (default 256), `GUSTSWEEP_TIMING_SECONDS` the simulated time (default 4 s, gust at half of it).
#[test]
#[ignore = "timing; run explicitly"]
fn reference_size_timing() {
    let Some(mut gpu) = gpu() else { return };
    let env = |k: &str, d: f64| {
        std::env::var(k)
            .ok()
            .and_then(|v| v.parse().ok())
            .unwrap_or(d)
    };
    let b = bundle(Variant {
        plant_modes: 34,
        mdf_extra: 3,
        all_mdfs: true,
        ctrl_extra: 8,
        ..Variant::default()
    });
    let n_runs: usize = std::env::var("GUSTSWEEP_TIMING_RUNS")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(256);
    let seconds = env("GUSTSWEEP_TIMING_SECONDS", 4.0);
    let sim = SimSettings {
        t_gust_s: seconds / 2.0,
        exc_t_s: seconds / 8.0,
        exc_period_s: 0.0,
        ..settings(seconds)
    };
    let modes = [
        RunMode::OpenLoop,
        RunMode::Matched,
        RunMode::Mmac,
        RunMode::Fixed(2),
    ];
    let r: Vec<RunSpec> = (0..n_runs)
        .map(|i| RunSpec {
            hgust_m: 4.0 + (i % 17) as f64,
            amplitude_mps: 1.0,
            mass: if i % 2 == 0 {
                MassSpec::constant(0.30)
            } else {
                ramp(0.45, 0.15, 0.0, 4.0)
            },
            mode: modes[i % 4],
            env: Default::default(),
        })
        .collect();
    let batch = build_batch(&b, &r, &sim).expect("batch");
    eprintln!(
        "reference size: plant {} states, MDF {} states, controller {} states; {} runs x {} steps",
        batch.header.n_x,
        batch.mdfs[0].sys.n_x,
        batch.ctrls[0].sys.n_x,
        batch.runs.len(),
        batch.header.n_steps
    );
    let cpu = CpuBackend::default();
    let t = Instant::now();
    let ref32 = cpu.simulate::<f32>(&batch, &[]).expect("cpu").outputs;
    let cpu_s = t.elapsed().as_secs_f64();
    #[allow(clippy::cast_precision_loss)]
    let steps = batch.run_steps() as f64;
    eprintln!(
        "CPU f32, {} threads: {cpu_s:.3} s, {:.3e} scenario-steps/s",
        cpu.threads,
        steps / cpu_s
    );
    for kernel in [GpuKernel::Tiled, GpuKernel::Column] {
        gpu.set_kernel(kernel);
        let _ = gpu.simulate(&batch).expect("warm-up");
        let t = Instant::now();
        let out = gpu.simulate(&batch).expect("gpu");
        let s = t.elapsed().as_secs_f64();
        eprintln!(
            "GPU {} kernel on {}: {s:.3} s, {:.3e} scenario-steps/s ({:.1}x CPU); max rel. peak diff vs CPU f32 {:.2e}",
            kernel.label(),
            gpu.adapter_name(),
            steps / s,
            cpu_s / s,
            max_rel(&out, &ref32)
        );
        compare(
            &format!("reference size [{}]", kernel.label()),
            &batch,
            &out,
            &ref32,
            1e-4,
        );
    }
}
