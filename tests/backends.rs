//! Engine behaviours on every backend available, through the one entry point the CLI uses
//! (`engine::run_backend`): the CPU in f64 and f32, and the GPU when an adapter exists (CI runs it on
//! Mesa's software Vulkan driver with `GUSTSWEEP_REQUIRE_GPU=1`, which turns a missing adapter into
//! a failure). Each behaviour is stated once and checked on each backend, on the reference bundle:
//! - MMAC with output-error MDFs hands over to the true case before the gust;
//! - a destabilising controller is flagged and the rest of the batch is untouched;
//! - an off-grid mass lies between its grid neighbours;
//! - the static wing-tip feedback reduces the peak WRBM on every design case;
//! - the persistent square-wave excitation alternates its sign every half period.
//!
//! (tests/engine.rs holds the CPU-only known answers, tests/gpu.rs the GPU-vs-CPU agreement on
//! synthetic families and the GPU's chunking and kernels.)

mod common;

use common::backends::backends;
use common::reference::{no_excitation, output_error_mmac_batch, peak, reference, run};
use gustsweep::bundle::System;
use gustsweep::engine::batch::{status, Batch, RunMode, RunOutput};
use gustsweep::engine::{build_batch, run_backend, CpuBackend};
use std::sync::atomic::AtomicUsize;

/// Runs `batch` on every backend; `check` gets the backend's name and outputs.
fn on_every_backend(batch: &Batch, check: impl Fn(&str, &[RunOutput])) {
    let cpu = CpuBackend::default();
    for (name, backend, precision) in backends() {
        let done = AtomicUsize::new(0);
        let (out, _, _) = run_backend(&backend, &cpu, batch, precision, &[], &done)
            .unwrap_or_else(|e| panic!("{name}: {e}"));
        check(name, &out);
    }
}

/// Output-error MDFs (r = az_wtl measured − az_wtl of the case's model, zero for the true case):
/// after a 1° aileron step at 1 s the switching must have moved to the true case by the gust at
/// 6 s, on every backend (paper §III: the MDF of the true case has the smallest evaluated residual).
#[test]
fn mmac_hands_over_to_the_true_case_on_every_backend() {
    let batch = output_error_mmac_batch(7.0, 6.0);
    on_every_backend(&batch, |name, out| {
        for (i, o) in out.iter().enumerate() {
            assert_eq!(o.status, status::OK, "{name}");
            assert_eq!(
                o.case_at_gust as usize,
                i,
                "{name}: case {} detected as {}",
                i + 1,
                o.case_at_gust + 1
            );
        }
    });
}

/// Ten times the static gain destabilises the 450 g wing (NOTE.md §1.10): that run is flagged
/// (diverged or unstable), the open-loop runs beside it keep their status and a real peak.
#[test]
fn a_destabilising_controller_is_flagged_on_every_backend() {
    let mut b = reference().clone();
    let hot = gustsweep::synth::static_az_feedback(-0.05).unwrap();
    for c in &mut b.cases {
        c.controller = Some(System::Continuous(hot.clone()));
    }
    let runs = [
        run(8.0, 0.45, RunMode::Matched),
        run(8.0, 0.45, RunMode::OpenLoop),
        run(8.0, 0.15, RunMode::OpenLoop),
    ];
    let batch = build_batch(&b, &runs, &no_excitation(2e-3, 20.0, 0.5)).unwrap();
    on_every_backend(&batch, |name, out| {
        assert!(
            matches!(out[0].status, status::DIVERGED | status::UNSTABLE),
            "{name}: status {}",
            out[0].status
        );
        assert_eq!(out[1].status, status::OK, "{name}");
        assert_eq!(out[2].status, status::OK, "{name}");
        assert!(peak(&out[1]) > 100.0, "{name}: {}", peak(&out[1]));
    });
}

/// An off-grid constant mass (0.3375 kg, between the 0.30 and 0.375 kg grid plants) has its peak
/// between the neighbours' peaks, on every backend.
#[test]
fn off_grid_masses_lie_between_their_neighbours_on_every_backend() {
    let runs = [
        run(8.0, 0.30, RunMode::OpenLoop),
        run(8.0, 0.3375, RunMode::OpenLoop),
        run(8.0, 0.375, RunMode::OpenLoop),
    ];
    let batch = build_batch(reference(), &runs, &no_excitation(2e-3, 2.0, 0.0)).unwrap();
    on_every_backend(&batch, |name, out| {
        let (p0, pm, p1) = (peak(&out[0]), peak(&out[1]), peak(&out[2]));
        let tol = 1e-5 * p0.max(p1);
        assert!(
            pm >= p0.min(p1) - tol && pm <= p0.max(p1) + tol,
            "{name}: {p0} {pm} {p1}"
        );
    });
}

/// The static wing-tip acceleration feedback u_ail = -0.005 a_z,wtl (NOTE.md §1.10) cuts the
/// H = 8 m peak on every design case, by 10 % or more, on every backend.
#[test]
fn static_feedback_reduces_the_peak_on_every_backend() {
    let mut b = reference().clone();
    let k = gustsweep::synth::static_az_feedback(-0.005).unwrap();
    for c in &mut b.cases {
        c.controller = Some(System::Continuous(k.clone()));
        c.mdf = None;
    }
    let mut runs = Vec::new();
    for kg in [0.45, 0.30, 0.15] {
        runs.push(run(8.0, kg, RunMode::OpenLoop));
        runs.push(run(8.0, kg, RunMode::Matched));
    }
    let batch = build_batch(&b, &runs, &no_excitation(2e-3, 2.0, 0.0)).unwrap();
    on_every_backend(&batch, |name, out| {
        for pair in out.chunks(2) {
            let (ol, cl) = (peak(&pair[0]), peak(&pair[1]));
            assert!(cl < 0.9 * ol, "{name}: closed loop {cl} vs open loop {ol}");
        }
    });
}

/// The persistent excitation: a 1 deg square wave of period 0.4 s from 0.5 s (200 steps of 2 ms,
/// 100 per half) on the open-loop u_ail command. The CPU history shows +1 deg on steps
/// 250..349, -1 deg on 350..449, +1 deg again from 450, 0 before; every backend gives the peaks of
/// the CPU f64 run within the GPU agreement tolerance (1e-3 of the value), and a step of the same
/// height gives other peaks.
#[test]
fn the_square_wave_excitation_alternates_on_every_backend() {
    let settings = |period: f64| gustsweep::engine::SimSettings {
        exc_u_ail_rad: 1f64.to_radians(),
        exc_t_s: 0.5,
        exc_period_s: period,
        ..no_excitation(2e-3, 2.0, 1.5)
    };
    let runs = [run(8.0, 0.3, RunMode::OpenLoop)];
    let batch = build_batch(reference(), &runs, &settings(0.4)).unwrap();
    assert_eq!(batch.runs[0].exc_half_period, 100);
    let cpu = CpuBackend::default().simulate::<f64>(&batch, &[0]).unwrap();
    let u = &cpu.histories[0].u_ail_rad;
    let a = 1f64.to_radians();
    for (k, want) in [
        (0, 0.0),
        (249, 0.0),
        (250, a),
        (349, a),
        (350, -a),
        (449, -a),
        (450, a),
        (999, -a),
    ] {
        assert!((u[k] - want).abs() < 1e-15, "step {k}: {} vs {want}", u[k]);
    }
    let want = cpu.outputs[0];
    on_every_backend(&batch, |name, out| {
        for (g, w) in [
            (out[0].wrbm_peak_pos_nm, want.wrbm_peak_pos_nm),
            (out[0].wrbm_peak_neg_nm, want.wrbm_peak_neg_nm),
        ] {
            assert!(
                (g - w).abs() <= 1e-3 * w.abs().max(1.0),
                "{name}: {g} vs {w}"
            );
        }
    });
    let step = build_batch(reference(), &runs, &settings(0.0)).unwrap();
    assert_eq!(step.runs[0].exc_half_period, 0);
    let s = CpuBackend::default()
        .simulate::<f64>(&step, &[])
        .unwrap()
        .outputs[0];
    assert!((s.wrbm_at_gust_nm - want.wrbm_at_gust_nm).abs() > 1e-3 * s.wrbm_at_gust_nm.abs());
    // A period shorter than two steps is refused, naming it.
    let e = build_batch(reference(), &runs, &settings(1e-3))
        .unwrap_err()
        .to_string();
    assert!(e.contains("excitation period"), "{e}");
}
