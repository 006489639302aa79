//! The CPU engine on the reference plant family, against known answers:
//! - the prototype's static wing-tip acceleration feedback reductions (NOTE.md §1.10, gla.py);
//! - an independent, straightforward f64 simulation at a ten times smaller step;
//! - MMAC with output-error MDFs picks the true case;
//! - a destabilising controller is flagged, the batch goes on;
//! - bit-identical results for any thread count; f32 close to f64.

mod common;

use common::reference::{no_excitation, output_error_mmac_batch, peak, reference, run};
use gustsweep::bundle::System;
use gustsweep::engine::batch::{status, RunMode};
use gustsweep::engine::{build_batch, CpuBackend, MassSpec, RunSpec, SimSettings};
use gustsweep::lti::discretize::{foh_matrices, zoh_matrices};
use gustsweep::lti::Mat;

/// NOTE.md §1.10 [proto] (gla.py): u_ail = -0.005 a_z,tip reduces the H = 8 m peak WRBM by
/// 17.5 / 20.2 / 22.8 % for 150 / 300 / 450 g. Same set-up: gust at t = 0, 2 s, no excitation, and
/// the prototype's aerodynamics (tail downwash from the motion only: `tail.gust_downwash = false`;
/// the reference description adds the gust's own wing downwash at the tail, see models/flexop.toml).
#[test]
fn static_tip_acceleration_feedback_reproduces_the_prototype_reductions() {
    let proto = gustsweep::model::Aircraft::reference()
        .modified(|d| d.tail.as_mut().expect("reference has a tail").gust_downwash = false)
        .unwrap();
    let b = &gustsweep::synth::bundle_from_aircraft(&proto, "prototype-variant", true).unwrap();
    let expected = [(0.15, 17.5), (0.30, 20.2), (0.45, 22.8)];
    let runs: Vec<RunSpec> = expected
        .iter()
        .flat_map(|&(kg, _)| {
            [
                run(8.0, kg, RunMode::OpenLoop),
                run(8.0, kg, RunMode::Matched),
            ]
        })
        .collect();
    let batch = build_batch(b, &runs, &no_excitation(1e-3, 2.0, 0.0)).unwrap();
    let out = CpuBackend::default()
        .simulate::<f64>(&batch, &[])
        .unwrap()
        .outputs;
    for (i, &(kg, pct)) in expected.iter().enumerate() {
        let (ol, cl) = (peak(&out[2 * i]), peak(&out[2 * i + 1]));
        let red = 100.0 * (1.0 - cl / ol);
        assert!(
            (red - pct).abs() < 1.0,
            "{kg} kg: reduction {red:.2} % vs prototype {pct} %"
        );
        assert_eq!(out[2 * i + 1].status, status::OK);
    }
}

/// The same sampled-data loop simulated independently and straightforwardly: the plant discretised at
/// dt/10 (ZOH on the commands, FOH on the gust, `lti::discretize`), the static controller sampled every
/// 10 fine steps and its command held in between, a plain loop. The engine's WRBM history at dt must
/// match it within 0.5 % of the peak.
#[test]
fn wrbm_history_matches_an_independent_fine_step_simulation() {
    // The reference bundle's controllers are dynamic H-infinity designs; this check of the sampled-data
    // stepping uses the static law of NOTE.md §1.10 on the 300 g case, which the loop below can hold
    // exactly between samples.
    let mut bundle = reference().clone();
    bundle.cases[1].controller = Some(System::Continuous(
        gustsweep::synth::static_az_feedback(gustsweep::synth::STATIC_AZ_GAIN).unwrap(),
    ));
    let b = &bundle;
    let case = &b.cases[1];
    let (dt, dur, t_gust) = (2e-3, 3.0, 0.5);
    let runs = [run(8.0, case.tip_mass_kg, RunMode::Matched)];
    let batch = build_batch(b, &runs, &no_excitation(dt, dur, t_gust)).unwrap();
    let res = CpuBackend::default().simulate::<f64>(&batch, &[0]).unwrap();
    let h = &res.histories[0];
    // Independent loop.
    let System::Continuous(k) = case.controller.clone().unwrap() else {
        panic!("continuous controller expected")
    };
    assert_eq!(k.n_states(), 0);
    let p = case
        .plant
        .continuous()
        .unwrap()
        .select_inputs(&["u_ail", "u_rud", "w_gust"])
        .unwrap();
    let fine = dt / 10.0;
    let (phi, gu) = zoh_matrices(p.a(), &p.b().columns(0, 2).into_owned(), fine);
    let (_, g1, g2) = foh_matrices(p.a(), &p.b().columns(2, 1).into_owned(), fine);
    let wrbm = p.output_index("wrbm").unwrap();
    let meas: Vec<usize> = k
        .inputs()
        .iter()
        .map(|n| p.output_index(n).unwrap())
        .collect();
    let mut x = Mat::zeros(p.n_states(), 1);
    let mut u = Mat::zeros(2, 1);
    let mut ref_hist = Vec::new();
    let steps = (dur / fine).round() as usize;
    let gust = |t: f64| gustsweep::gust::one_minus_cos(t - t_gust, 8.0, 1.0, b.airspeed_mps);
    for n in 0..=steps {
        let t = n as f64 * fine;
        let w = gust(t);
        let y = p.c() * &x + p.d().column(2) * w;
        if n % 10 == 0 {
            let ym = Mat::from_fn(meas.len(), 1, |i, _| y[(meas[i], 0)]);
            let cmd = k.d() * ym;
            for (o, name) in k.outputs().iter().enumerate() {
                u[(p.input_index(name).unwrap(), 0)] = cmd[(o, 0)];
            }
            ref_hist.push(y[(wrbm, 0)] + (p.d().row(wrbm).columns(0, 2) * &u)[(0, 0)]);
        }
        let wn = gust(t + fine);
        x = &phi * &x + &gu * &u + &g1 * w + &g2 * (wn - w);
    }
    let pk = ref_hist.iter().fold(0.0f64, |m, v| m.max(v.abs()));
    assert!(pk > 100.0, "reference peak {pk}");
    let n = h.wrbm_nm.len().min(ref_hist.len());
    assert!(n > 1400);
    let err = (0..n)
        .map(|i| (h.wrbm_nm[i] - ref_hist[i]).abs())
        .fold(0.0, f64::max);
    assert!(
        err < 5e-3 * pk,
        "max |engine - reference| = {err:.4} N m, peak {pk:.2} N m"
    );
}

/// MDF i = plain output error of `az_wtl` against model i driven by the commands (no gust decoupling):
/// without a gust, the matched residual is exactly zero, so the detection must settle on the true
/// case and the mmac blend must give the matched controller's peak.
#[test]
fn mmac_with_output_error_filters_selects_the_true_case() {
    let batch = output_error_mmac_batch(16.0, 15.0);
    let res = CpuBackend::default().simulate::<f64>(&batch, &[1]).unwrap();
    for (i, o) in res.outputs.iter().enumerate() {
        assert_eq!(o.status, status::OK);
        assert_eq!(
            o.case_at_gust as usize,
            i,
            "case {} detected as {}",
            i + 1,
            o.case_at_gust + 1
        );
    }
    // Case 2 starts at case 1 and must hand over: s_2 ~ 1 at the gust, s_1 ~ 0.
    let h = &res.histories[0];
    let kg = (15.0 / 2e-3) as usize;
    assert!(
        h.s[1][kg] > 0.95 && h.s[0][kg] < 0.05,
        "s at gust: {} {}",
        h.s[0][kg],
        h.s[1][kg]
    );
    assert!(
        h.r[1][..kg].iter().all(|r| r.abs() < 1e-9),
        "matched residual must vanish before the gust"
    );
    assert!(h.r[0].iter().any(|r| r.abs() > 1e-4));
}

/// A controller with ten times the gain destabilises the heavier wings (NOTE.md §1.10: at K = -0.01 the
/// 450 g loop is already unstable): those runs are flagged, the others are untouched.
#[test]
fn a_destabilising_controller_is_flagged_and_the_batch_goes_on() {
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
    let out = CpuBackend::default()
        .simulate::<f64>(&batch, &[])
        .unwrap()
        .outputs;
    assert!(
        matches!(out[0].status, status::DIVERGED | status::UNSTABLE),
        "status {}",
        out[0].status
    );
    assert_eq!(out[1].status, status::OK);
    assert_eq!(out[2].status, status::OK);
    assert!(peak(&out[1]) > 100.0);
}

/// A block with nothing but open-loop runs and no MDFs steps only its WRBM output, with a bound
/// standing in for the other outputs in the divergence check (`engine::cpu`, `Pruned`). The same run
/// in a block beside a matched run (all outputs computed) must give the same bits: for a 1 m/s gust;
/// for 1e5 m/s, where the bound fails and the block's outputs are computed in full; and with one
/// output other than the WRBM scaled by 1e12, which passes 1e8 and flags the run diverged (a check
/// on the WRBM alone would miss it). With and without the detection excitation, in both precisions.
#[test]
fn pruned_outputs_give_the_bits_of_the_full_outputs() {
    let mut b = reference().clone();
    for c in &mut b.cases {
        c.mdf = None;
    }
    for exc_deg in [0.0, 1.0] {
        let settings = SimSettings {
            exc_u_ail_rad: f64::to_radians(exc_deg),
            exc_t_s: 0.2,
            ..no_excitation(2e-3, 1.5, 0.5)
        };
        for (amplitude_mps, scale, want) in [
            (1.0, 1.0, status::OK),
            (1e5, 1.0, status::OK),
            (1.0, 1e12, status::DIVERGED),
        ] {
            let ol = RunSpec {
                amplitude_mps,
                ..run(8.0, 0.3, RunMode::OpenLoop)
            };
            let batch = |runs: &[RunSpec]| {
                let mut batch = build_batch(&b, runs, &settings).unwrap();
                let row = (batch.header.wrbm_row as usize + 1) % batch.header.n_y as usize;
                for p in batch.plants.clone() {
                    let at = (p.c + row as u32 * p.n_x) as usize;
                    for v in &mut batch.data[at..at + p.n_x as usize] {
                        *v *= scale;
                    }
                }
                batch
            };
            let alone = batch(&[ol]);
            let beside = batch(&[ol, run(8.0, 0.3, RunMode::Matched)]);
            let cpu = CpuBackend::default();
            let what = format!("{amplitude_mps} m/s, C row x {scale}, {exc_deg} deg");
            let a = cpu.simulate::<f64>(&alone, &[]).unwrap().outputs;
            let c = cpu.simulate::<f64>(&beside, &[]).unwrap().outputs;
            assert_eq!(a[0], c[0], "f64, {what}");
            assert_eq!(a[0].status, want, "f64, {what}");
            let a = cpu.simulate::<f32>(&alone, &[]).unwrap().outputs;
            let c = cpu.simulate::<f32>(&beside, &[]).unwrap().outputs;
            assert_eq!(a[0], c[0], "f32, {what}");
            assert_eq!(a[0].status, want, "f32, {what}");
        }
    }
}

/// Same bits for 1 and 2 threads (f64; blocks are fixed by the batch, not by the threads); f32 within
/// 1e-4 relative of f64 on peaks.
#[test]
fn results_do_not_depend_on_threads_and_f32_is_close() {
    let b = reference();
    let mut runs = Vec::new();
    for h in [4.0, 10.0, 20.0] {
        for kg in [0.15, 0.3, 0.45, 0.2] {
            runs.push(run(h, kg, RunMode::OpenLoop));
            runs.push(run(h, kg, RunMode::Matched));
        }
    }
    runs.push(RunSpec {
        mass: MassSpec {
            from_kg: 0.45,
            to_kg: 0.15,
            t_start_s: 0.0,
            duration_s: 2.0,
        },
        ..run(8.0, 0.45, RunMode::Matched)
    });
    let batch = build_batch(b, &runs, &no_excitation(2e-3, 2.5, 0.5)).unwrap();
    let one = CpuBackend {
        threads: 1,
        block: 8,
        structured: false,
        flush: true,
    }
    .simulate::<f64>(&batch, &[])
    .unwrap()
    .outputs;
    let two = CpuBackend {
        threads: 2,
        block: 8,
        structured: false,
        flush: true,
    }
    .simulate::<f64>(&batch, &[])
    .unwrap()
    .outputs;
    assert_eq!(one, two);
    let f32s = CpuBackend {
        threads: 2,
        block: 32,
        structured: false,
        flush: true,
    }
    .simulate::<f32>(&batch, &[])
    .unwrap()
    .outputs;
    for (a, c) in one.iter().zip(&f32s) {
        let (pa, pc) = (peak(a), peak(c));
        assert!((pa - pc).abs() <= 1e-4 * pa, "f64 {pa} vs f32 {pc}");
        assert_eq!(a.status, c.status);
    }
    // The ramp's peak lies between the constant 150 g and 450 g peaks at H = 8 m? Not necessarily;
    // but it must be finite and positive.
    assert!(peak(one.last().unwrap()) > 0.0);
}

/// A tip mass between grid points is interpolated: its peak lies between its neighbours' peaks and
/// close to the exact plant built at that mass.
#[test]
fn off_grid_masses_interpolate_between_neighbours() {
    let b = reference();
    let runs = [
        run(8.0, 0.30, RunMode::OpenLoop),
        run(8.0, 0.3375, RunMode::OpenLoop),
        run(8.0, 0.375, RunMode::OpenLoop),
    ];
    let batch = build_batch(b, &runs, &no_excitation(2e-3, 2.0, 0.0)).unwrap();
    let out = CpuBackend::default()
        .simulate::<f64>(&batch, &[])
        .unwrap()
        .outputs;
    let (p0, pm, p1) = (peak(&out[0]), peak(&out[1]), peak(&out[2]));
    assert!(
        pm >= p0.min(p1) - 1e-9 && pm <= p0.max(p1) + 1e-9,
        "{p0} {pm} {p1}"
    );
    // Exact plant at 0.3375 kg in the same basis.
    let exact = gustsweep::model::plant_family(&gustsweep::model::Aircraft::reference(), &[0.3375])
        .unwrap();
    let mut be = b.clone();
    be.mass_grid = vec![gustsweep::bundle::GridPlant {
        tip_mass_kg: 0.3375,
        plant: exact[0].1.clone().into(),
    }];
    let batch = build_batch(&be, &[runs[1]], &no_excitation(2e-3, 2.0, 0.0)).unwrap();
    let pe = peak(
        &CpuBackend::default()
            .simulate::<f64>(&batch, &[])
            .unwrap()
            .outputs[0],
    );
    assert!(
        (pm - pe).abs() < 2e-3 * pe,
        "interpolated {pm} vs exact {pe}"
    );
}

/// The block-diagonal realisation gives the same peaks as the dense plant (f64, 1e-9 relative), and in
/// f32 stays within the f32 tolerance of the dense f64 reference.
#[test]
fn structured_plant_agrees_with_the_dense_plant() {
    let b = reference();
    let runs: Vec<RunSpec> = [0.15, 0.3, 0.3375, 0.45]
        .iter()
        .flat_map(|&kg| {
            [
                run(6.0, kg, RunMode::OpenLoop),
                run(12.0, kg, RunMode::Matched),
            ]
        })
        .collect();
    let batch = build_batch(b, &runs, &no_excitation(2e-3, 2.0, 0.2)).unwrap();
    let dense = CpuBackend {
        structured: false,
        ..CpuBackend::default()
    }
    .simulate::<f64>(&batch, &[])
    .unwrap()
    .outputs;
    let fast = CpuBackend {
        structured: true,
        ..CpuBackend::default()
    }
    .simulate::<f64>(&batch, &[])
    .unwrap()
    .outputs;
    let fast32 = CpuBackend {
        structured: true,
        ..CpuBackend::default()
    }
    .simulate::<f32>(&batch, &[])
    .unwrap()
    .outputs;
    for ((d, f), f32o) in dense.iter().zip(&fast).zip(&fast32) {
        let (pd, pf, p32) = (peak(d), peak(f), peak(f32o));
        assert!(
            (pd - pf).abs() <= 1e-9 * pd,
            "dense {pd} vs structured {pf}"
        );
        assert!(
            (pd - p32).abs() <= 1e-3 * pd,
            "dense f64 {pd} vs structured f32 {p32}"
        );
        assert_eq!(d.status, f.status);
    }
}

/// The f64 flush of tiny states (`Real::FLUSH_BELOW` = 1e-200, issue 11) changes no reported figure:
/// 10 s after a gust at 0 s (the fast aerodynamic states are then deep in the subnormal range
/// without it), open loop, matched and mmac, on-grid, off-grid and ramped masses agree with the
/// unflushed run to 1e-12 of the peak, over the whole WRBM history.
#[test]
fn flushing_tiny_f64_states_changes_no_figure() {
    let b = reference();
    let mut runs: Vec<RunSpec> = [0.15, 0.3, 0.3375]
        .iter()
        .flat_map(|&kg| {
            [
                run(6.0, kg, RunMode::OpenLoop),
                run(12.0, kg, RunMode::Matched),
                run(9.0, kg, RunMode::Mmac),
            ]
        })
        .collect();
    runs.push(RunSpec {
        mass: MassSpec {
            from_kg: 0.45,
            to_kg: 0.15,
            t_start_s: 2.0,
            duration_s: 4.0,
        },
        ..run(8.0, 0.45, RunMode::Mmac)
    });
    let batch = build_batch(b, &runs, &no_excitation(2e-3, 10.0, 0.0)).unwrap();
    let all: Vec<usize> = (0..runs.len()).collect();
    let sim = |flush: bool| {
        CpuBackend {
            threads: 2,
            flush,
            ..CpuBackend::default()
        }
        .simulate::<f64>(&batch, &all)
        .unwrap()
    };
    let (on, off) = (sim(true), sim(false));
    for (i, (a, c)) in on.outputs.iter().zip(&off.outputs).enumerate() {
        let p = peak(c);
        assert!(p > 0.0);
        assert!(
            (peak(a) - p).abs() <= 1e-12 * p,
            "run {i}: {} vs {p}",
            peak(a)
        );
        assert_eq!(a.status, c.status);
        assert_eq!(a.case_at_gust, c.case_at_gust);
    }
    for (ha, hc) in on.histories.iter().zip(&off.histories) {
        let scale = hc.wrbm_nm.iter().fold(0.0f64, |s, v| s.max(v.abs()));
        for (x, y) in ha.wrbm_nm.iter().zip(&hc.wrbm_nm) {
            assert!((x - y).abs() <= 1e-12 * scale, "run {}: {x} vs {y}", ha.run);
        }
    }
}

/// A discrete plant runs at its own sample time, exactly: the 300 g plant sampled (ZOH on every
/// input) at 4 ms, with only two outputs and `az_wtl` as the load, against a plain loop
/// `x+ = A x + B [0; 0; w_k]`, `y = C x + D [0; 0; w_k]` (1e-9 of the peak). Another step is refused,
/// and a bundle without a shared state basis refuses interpolation.
#[test]
fn discrete_plants_run_at_their_own_sample_time() {
    use gustsweep::lti::discretize::Hold;
    let b = reference();
    let dt = 4e-3;
    let p = b.cases[1]
        .plant
        .continuous()
        .unwrap()
        .select_outputs(&["az_wtl", "wrbm"])
        .unwrap()
        .c2d(dt, Hold::Zoh)
        .unwrap();
    let mut bd = b.clone();
    bd.cases = vec![gustsweep::bundle::DesignCase {
        label: "300g".into(),
        tip_mass_kg: 0.3,
        plant: System::Discrete(p.clone()),
        mdf: None,
        controller: None,
    }];
    bd.mass_grid = vec![gustsweep::bundle::GridPlant {
        tip_mass_kg: 0.3,
        plant: System::Discrete(p.clone()),
    }];
    bd.robust_controller = None;
    bd.load_output = "az_wtl".into();
    bd.validate().unwrap();
    let (dur, t_gust, h) = (2.0, 0.2, 8.0);
    let runs = [run(h, 0.3, RunMode::OpenLoop)];
    let batch = build_batch(&bd, &runs, &no_excitation(dt, dur, t_gust)).unwrap();
    let res = CpuBackend::default().simulate::<f64>(&batch, &[0]).unwrap();
    let hist = &res.histories[0].wrbm_nm;
    // Plain loop.
    let p = p.select_inputs(&["u_ail", "u_rud", "w_gust"]).unwrap();
    let iy = p.output_index("az_wtl").unwrap();
    let mut x = gustsweep::lti::Mat::zeros(p.n_states(), 1);
    let mut want = Vec::new();
    for k in 0..=(dur / dt).round() as usize {
        let w = gustsweep::gust::one_minus_cos(k as f64 * dt - t_gust, h, 1.0, bd.airspeed_mps);
        want.push((p.c().row(iy) * &x)[(0, 0)] + p.d()[(iy, 2)] * w);
        x = p.a() * &x + p.b().columns(2, 1) * w;
    }
    let k0 = (t_gust / dt).round() as usize;
    let pk = want[k0..]
        .iter()
        .map(|v| v - want[k0])
        .fold(0.0f64, f64::max);
    assert!(pk > 1.0, "az peak {pk} m/s^2");
    assert_eq!(hist.len(), want.len());
    let err = hist
        .iter()
        .zip(&want)
        .map(|(a, w)| (a - w).abs())
        .fold(0.0, f64::max);
    assert!(err <= 1e-9 * pk, "max difference {err} for peak {pk}");
    assert!((res.outputs[0].wrbm_peak_pos_nm - pk).abs() <= 1e-9 * pk);
    // Another step is refused, naming the plant's own.
    let e = build_batch(&bd, &runs, &no_excitation(2e-3, dur, t_gust))
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("discrete at dt = 0.004 s") && e.contains("own sample time"),
        "{e}"
    );
    // Without a shared state basis: no off-grid mass, no ramp.
    let mut b2 = bd.clone();
    let mut q = bd.cases[0].clone();
    q.label = "450g".into();
    q.tip_mass_kg = 0.45;
    b2.cases.push(q.clone());
    b2.mass_grid.push(gustsweep::bundle::GridPlant {
        tip_mass_kg: 0.45,
        plant: q.plant.clone(),
    });
    b2.shared_state_basis = false;
    b2.validate().unwrap();
    let sim = no_excitation(dt, dur, t_gust);
    assert!(build_batch(&b2, &[run(h, 0.45, RunMode::OpenLoop)], &sim).is_ok());
    let e = build_batch(&b2, &[run(h, 0.4, RunMode::OpenLoop)], &sim)
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("0.4 kg is not a mass of the bundle") && e.contains("shared_state_basis"),
        "{e}"
    );
    let ramp = RunSpec {
        mass: MassSpec {
            from_kg: 0.45,
            to_kg: 0.3,
            t_start_s: 0.0,
            duration_s: 1.0,
        },
        ..run(h, 0.45, RunMode::OpenLoop)
    };
    let e = build_batch(&b2, &[ramp], &sim).unwrap_err().to_string();
    assert!(
        e.contains("ramp") && e.contains("cannot be interpolated"),
        "{e}"
    );
}

/// Peaks and rms count from the gust step: with a 10 deg detection step at 0.2 s, alone and with
/// a tip-mass ramp from 450 g to 150 g over 0.2..0.8 s, before a gust at 1 s, the reported
/// peaks and rms are those of `wrbm - wrbm(t_gust)` from the gust step on, taken from the run's
/// own history, while the load moved before the gust by more than the gust's peak (so counting
/// from the start would change them).
#[test]
fn peaks_and_rms_count_from_the_gust_step() {
    let b = reference();
    let settings = SimSettings {
        exc_u_ail_rad: 10f64.to_radians(),
        exc_t_s: 0.2,
        ..no_excitation(2e-3, 3.0, 1.0)
    };
    let ramp = RunSpec {
        mass: MassSpec {
            from_kg: 0.45,
            to_kg: 0.15,
            t_start_s: 0.2,
            duration_s: 0.6,
        },
        ..run(8.0, 0.45, RunMode::OpenLoop)
    };
    for (what, spec, sim) in [
        (
            "excitation",
            run(8.0, 0.3, RunMode::OpenLoop),
            settings.clone(),
        ),
        ("ramp", ramp, settings),
    ] {
        let batch = build_batch(b, &[spec], &sim).unwrap();
        let res = CpuBackend::default().simulate::<f64>(&batch, &[0]).unwrap();
        let (o, w) = (&res.outputs[0], &res.histories[0].wrbm_nm);
        assert_eq!(o.status, status::OK, "{what}");
        let kg = batch.runs[0].k_gust as usize;
        assert!((res.histories[0].t_s[kg] - 1.0).abs() < 1e-9, "{what}");
        let d: Vec<f64> = w[kg..].iter().map(|x| x - w[kg]).collect();
        let pos = d.iter().copied().fold(0.0, f64::max);
        let neg = d.iter().map(|x| -x).fold(0.0, f64::max);
        let n = d.len() as f64;
        let mean = d.iter().sum::<f64>() / n;
        let rms = (d.iter().map(|x| x * x).sum::<f64>() / n - mean * mean).sqrt();
        let close = |x: f64, y: f64| (x - y).abs() <= 1e-9 * y.abs().max(1.0);
        assert!(
            close(o.wrbm_peak_pos_nm, pos) && close(o.wrbm_peak_neg_nm, neg),
            "{what}: peaks {} {} vs {pos} {neg}",
            o.wrbm_peak_pos_nm,
            o.wrbm_peak_neg_nm
        );
        assert!(
            close(o.wrbm_rms_nm, rms),
            "{what}: rms {} vs {rms}",
            o.wrbm_rms_nm
        );
        assert!(close(o.wrbm_at_gust_nm, w[kg]), "{what}");
        let before = w[..kg].iter().map(|x| (x - w[0]).abs()).fold(0.0, f64::max);
        assert!(
            before > pos.max(neg),
            "{what}: {before} before the gust vs peak {pos}"
        );
    }
}
