//! Sensor noise and continuous turbulence inside the engine (issue 14), on the reference bundle:
//! - every backend (CPU f64 / f32, the GPU when an adapter exists) gives the same noisy, turbulent
//!   closed-loop results within the engine's tolerances: they draw the same random numbers;
//! - a run's realisation depends only on its seed, not on its block, thread count or batch;
//! - noise enters the loop (it changes the closed-loop peak) but not the reported load (open loop:
//!   the peak is the noise-free one);
//! - over many realisations the simulated rms WRBM of turbulence alone agrees with the
//!   frequency-domain value within the sampling error;
//! - the command line: shards of a noisy grid merge bit-identically to the whole run, and bad
//!   noise, turbulence and seed inputs give one line and exit code 2.

mod common;

use common::bin::sweep;

use common::backends::backends;
use common::reference::{no_excitation, reference, run};
use gustsweep::engine::batch::{Batch, RunMode, RunOutput};
use gustsweep::engine::{
    build_batch, run_backend, CpuBackend, MassSpec, RunEnv, RunSpec, SimSettings,
};
use std::sync::atomic::AtomicUsize;

fn noisy(h: f64, kg: f64, m: RunMode, seed: u32, noise: f64, sigma: f64) -> RunSpec {
    RunSpec {
        env: RunEnv {
            seed,
            noise_scale: noise,
            turb_sigma_mps: sigma,
            turb_scale_m: 100.0,
        },
        ..run(h, kg, m)
    }
}

fn sim(duration: f64, t_gust: f64) -> SimSettings {
    SimSettings {
        noise: gustsweep::scenario::typical_noise(),
        ..no_excitation(2e-3, duration, t_gust)
    }
}

fn cpu64(batch: &Batch) -> Vec<RunOutput> {
    CpuBackend::default()
        .simulate::<f64>(batch, &[])
        .unwrap()
        .outputs
}

#[test]
fn noisy_turbulent_closed_loops_agree_on_every_backend() {
    let b = reference();
    let mut runs = Vec::new();
    for seed in [1, 2] {
        for m in [RunMode::OpenLoop, RunMode::Matched, RunMode::Mmac] {
            runs.push(noisy(8.0, 0.3, m, seed, 1.0, 1.0));
        }
    }
    // A ramp through all three cases during the detection window (the true case follows the mass).
    runs.push(ramp_run(3.2, 1.0, 3, 0.01));
    let batch = build_batch(b, &runs, &sim(5.0, 3.0)).unwrap();
    let want = cpu64(&batch);
    let scale = want
        .iter()
        .map(|o| o.wrbm_peak_pos_nm.max(o.wrbm_peak_neg_nm))
        .fold(0.0, f64::max);
    for (name, backend, precision) in backends() {
        let done = AtomicUsize::new(0);
        let (got, _, _) = run_backend(
            &backend,
            &CpuBackend::default(),
            &batch,
            precision,
            &[],
            &done,
        )
        .unwrap_or_else(|e| panic!("{name}: {e}"));
        let window = i64::from(batch.header.n_steps - batch.header.k_detect);
        for (i, (g, w)) in got.iter().zip(&want).enumerate() {
            // The detection counters: near-ties of noisy residuals may resolve differently in
            // f32, by at most 1 % of the window.
            let d = (i64::from(g.n_correct) - i64::from(w.n_correct)).abs()
                + (i64::from(g.n_switches) - i64::from(w.n_switches)).abs();
            assert!(d <= window / 100, "{name} run {i}: counters {g:?} vs {w:?}");
            assert_eq!(g.status, w.status, "{name} run {i}");
            assert_eq!(g.case_at_gust, w.case_at_gust, "{name} run {i}");
            // The tolerance of the noise-free agreement tests (tests/gpu.rs: 1e-3 of the value,
            // floor 1e-3 of the batch's largest peak).
            for (what, a, c) in [
                ("peak+", g.wrbm_peak_pos_nm, w.wrbm_peak_pos_nm),
                ("peak-", g.wrbm_peak_neg_nm, w.wrbm_peak_neg_nm),
                ("rms", g.wrbm_rms_nm, w.wrbm_rms_nm),
            ] {
                let lim = 1e-3 * c.abs().max(1e-3 * scale);
                assert!((a - c).abs() <= lim, "{name} run {i} {what}: {a} vs {c}");
            }
        }
    }
    // Different seeds are different realisations; the same seed in another mode the same one.
    assert_ne!(want[0].wrbm_rms_nm, want[3].wrbm_rms_nm);
}

#[test]
fn a_realisation_depends_only_on_its_seed() {
    let b = reference();
    let runs: Vec<RunSpec> = (1..=6)
        .map(|s| noisy(8.0, 0.3, RunMode::Matched, s, 1.0, 0.5))
        .collect();
    let s = sim(4.0, 2.0);
    let all = cpu64(&build_batch(b, &runs, &s).unwrap());
    let one_thread = CpuBackend {
        threads: 1,
        block: 1,
        ..CpuBackend::default()
    }
    .simulate::<f64>(&build_batch(b, &runs, &s).unwrap(), &[])
    .unwrap()
    .outputs;
    assert_eq!(all, one_thread);
    // Run 4 alone, in a batch of its own, is bit-identical to its place in the big batch.
    let alone = cpu64(&build_batch(b, &runs[3..4], &s).unwrap());
    assert_eq!(alone[0], all[3]);
}

#[test]
fn noise_enters_the_loop_but_not_the_reported_load() {
    let b = reference();
    let s = sim(4.0, 2.0);
    let quiet = cpu64(
        &build_batch(
            b,
            &[
                run(8.0, 0.3, RunMode::OpenLoop),
                run(8.0, 0.3, RunMode::Matched),
            ],
            &s,
        )
        .unwrap(),
    );
    let loud = cpu64(
        &build_batch(
            b,
            &[
                noisy(8.0, 0.3, RunMode::OpenLoop, 3, 10.0, 0.0),
                noisy(8.0, 0.3, RunMode::Matched, 3, 10.0, 0.0),
            ],
            &s,
        )
        .unwrap(),
    );
    // Open loop: the noise is on the sensors only, the load is the noise-free one.
    assert_eq!(loud[0].wrbm_peak_pos_nm, quiet[0].wrbm_peak_pos_nm);
    // Closed loop: the controller feeds the sensor noise back into the aircraft.
    assert_ne!(loud[1].wrbm_peak_pos_nm, quiet[1].wrbm_peak_pos_nm);
    // Bad levels are refused.
    let mut bad = s.clone();
    bad.noise.std.push(("wrbm".into(), 1.0));
    let e = build_batch(b, &[noisy(8.0, 0.3, RunMode::Matched, 1, 1.0, 0.0)], &bad)
        .unwrap_err()
        .to_string();
    assert!(e.contains("the load"), "{e}");
    let mut bad = s.clone();
    bad.noise.std = vec![("az_tip".into(), 1.0)];
    let e = build_batch(b, &[noisy(8.0, 0.3, RunMode::Matched, 1, 1.0, 0.0)], &bad)
        .unwrap_err()
        .to_string();
    assert!(e.contains("'az_tip', which is not a plant output"), "{e}");
}

/// Turbulence alone (no 1-cosine gust), 300 g, open loop and under the matched controller: the mean
/// over 64 realisations of the simulated mean square WRBM over 40 s after a 10 s settling time
/// agrees with the frequency-domain value (H2 norm of the open or continuous closed loop x shaping
/// filter) within 4 standard errors of that mean (estimated from the spread of the realisations).
#[test]
fn simulated_turbulence_rms_matches_the_frequency_domain_value() {
    let b = reference();
    let (sigma, l) = (1.0, 100.0);
    let plant = b
        .mass_grid
        .iter()
        .find(|g| (g.tip_mass_kg - 0.3).abs() < 1e-9)
        .unwrap()
        .plant
        .continuous()
        .unwrap()
        .clone();
    let k = b.cases[1]
        .controller
        .as_ref()
        .unwrap()
        .continuous()
        .unwrap();
    let closed = gustsweep::synth::gla::closed_loop_full(&plant, k).unwrap();
    let vk = gustsweep::turbulence::VonKarman::new(sigma, l).unwrap();
    for (m, sys) in [(RunMode::OpenLoop, &plant), (RunMode::Matched, &closed)] {
        let runs: Vec<RunSpec> = (1..=64)
            .map(|s| RunSpec {
                amplitude_mps: 0.0,
                ..noisy(8.0, 0.3, m, s, 0.0, sigma)
            })
            .collect();
        let batch = build_batch(b, &runs, &no_excitation(2e-3, 50.0, 10.0)).unwrap();
        let out = cpu64(&batch);
        let ms: Vec<f64> = out.iter().map(|o| o.wrbm_rms_nm * o.wrbm_rms_nm).collect();
        let n = ms.len() as f64;
        let mean = ms.iter().sum::<f64>() / n;
        let sd = (ms.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (n - 1.0)).sqrt();
        let se = sd / n.sqrt();
        let rms = gustsweep::turbulence::rms_response(sys, "w_gust", "wrbm", &vk, b.airspeed_mps)
            .unwrap();
        let want = rms * rms;
        eprintln!(
            "turbulence sigma {sigma} m/s L {l} m, 300 g, mode {m:?}: simulated mean square {mean:.1} +- {se:.1} (N m)^2 (rms {:.2} N m) over {n} realisations, frequency domain {want:.1} (rms {rms:.2} N m)",
            mean.sqrt()
        );
        assert!(
            (mean - want).abs() <= 4.0 * se,
            "mode {m:?}: simulated {mean:.2} +- {se:.2} vs {want:.2}"
        );
        assert!(se < 0.1 * want, "too few realisations: se {se} vs {want}");
    }
}

const NOISY: &[&str] = &[
    "--hgust",
    "4,12",
    "--cases",
    "300g,150g",
    "--t-gust",
    "3",
    "--duration",
    "4.5",
    "--noise",
    "typical,0.1x",
    "--turbulence",
    "sigma=0.5",
    "--seeds",
    "2",
    "--backend",
    "cpu",
    "--quiet",
];

#[test]
fn noisy_shards_merge_to_the_whole_run_and_bad_inputs_exit_2() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path();
    let ok = |o: std::process::Output| {
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    };
    ok(sweep(&[NOISY, &["--out", "whole"]].concat(), dir));
    for k in ["1/3", "2/3", "3/3"] {
        let out = format!("s{}", &k[..1]);
        ok(sweep(
            &[NOISY, &["--shard", k, "--out", &out]].concat(),
            dir,
        ));
    }
    ok(sweep(
        &["merge", "s1", "s2", "s3", "--out", "merged", "--quiet"],
        dir,
    ));
    for f in ["scenarios.csv", "envelope.csv"] {
        let a = std::fs::read_to_string(dir.join("whole").join(f)).unwrap();
        let m = std::fs::read_to_string(dir.join("merged").join(f)).unwrap();
        assert_eq!(a, m, "{f}");
    }
    // 2 noise factors x 2 seeds x 2 cases x 2 gusts = 16 scenarios; the envelope has per group
    // 2 realisations.
    let env = std::fs::read_to_string(dir.join("whole/envelope.csv")).unwrap();
    let mut r = csv::Reader::from_reader(env.as_bytes());
    let head = r.headers().unwrap().clone();
    let ns = head.iter().position(|h| h == "n_seeds").unwrap();
    let rows: Vec<csv::StringRecord> = r.records().map(|x| x.unwrap()).collect();
    assert!(rows.iter().all(|x| &x[ns] == "2"), "{env}");
    // A bad input: exit 2, one line naming `frag`, nothing written.
    let refused = |args: &[&str], frag: &str| {
        let o = sweep(args, dir);
        let e = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "{args:?}: {e}");
        assert!(
            e.contains(frag) && e.trim().lines().count() == 1,
            "{args:?}: {e}"
        );
        assert!(!dir.join("bad").exists());
    };
    for (args, frag) in [
        (&["--noise", "-1x"][..], "--noise"),
        (&["--turbulence", "sigma=1,L=-5"][..], "--turbulence"),
        (&["--turbulence", "sigma=nan"][..], "--turbulence"),
        (&["--seeds", "0"][..], "--seeds"),
        (&["--noise", "missing.toml"][..], "missing.toml"),
        (&["--amplitude", "0"][..], "turbulence alone"),
    ] {
        refused(
            &[
                &["--hgust", "8", "--cases", "300g", "--quiet", "--out", "bad"],
                args,
            ]
            .concat(),
            frag,
        );
    }
    let o = sweep(&["tune", "--seeds", "0", "--out", "bad"], dir);
    assert_eq!(o.status.code(), Some(2));
    assert!(!dir.join("bad").exists());
    for (args, frag) in [
        (&["--mass", "2kg"][..], "--mass"),
        (&["--mass", "ramp:450g..150g@0s"][..], "--mass"),
        (&["--mass", "1"][..], "--mass"),
        (&["--square-period", "0,fast"][..], "--square-period"),
    ] {
        refused(&[&["tune", "--out", "bad"][..], args].concat(), frag);
    }
    // A level file naming an output the plant lacks.
    std::fs::write(dir.join("n.toml"), "[std]\naz_tip = 0.1\n").unwrap();
    let o = sweep(
        &[
            "--hgust", "8", "--cases", "300g", "--noise", "n.toml", "--quiet", "--out", "bad",
        ],
        dir,
    );
    let e = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{e}");
    assert!(e.contains("az_tip"), "{e}");
}

/// A tip-mass ramp 450 g -> 150 g from `t0` over `dur` seconds, noisy mmac.
fn ramp_run(t0: f64, dur: f64, seed: u32, noise: f64) -> RunSpec {
    RunSpec {
        mass: MassSpec {
            from_kg: 0.45,
            to_kg: 0.15,
            t_start_s: t0,
            duration_s: dur,
        },
        ..noisy(8.0, 0.45, RunMode::Mmac, seed, noise, 0.0)
    }
}

/// The engine's detection counters (switches of the selection s*, steps on the true case) agree
/// with a recount from the recorded evaluated residuals r_e (s* = argmin, scanning from the
/// previous choice, strictly smaller wins), in the window from 3 s after the detection step. The
/// true case of a step is the design case nearest the recorded tip mass, so during a ramp it
/// follows the mass (here 450 -> 150 g over 4..7 s: three cases in the window).
#[test]
fn detection_counters_match_a_recount_from_the_histories() {
    let b = reference();
    let mut s = sim(8.0, 6.0);
    s.exc_u_ail_rad = 1f64.to_radians();
    s.exc_t_s = 1.0;
    let runs = [
        noisy(8.0, 0.3, RunMode::Mmac, 5, 0.01, 0.0),
        noisy(8.0, 0.15, RunMode::Mmac, 6, 0.01, 0.0),
        ramp_run(4.0, 3.0, 7, 0.01),
    ];
    let case_kg = b.case_masses_kg();
    let batch = build_batch(b, &runs, &s).unwrap();
    let res = CpuBackend::default()
        .simulate::<f64>(&batch, &[0, 1, 2])
        .unwrap();
    let k0 = batch.header.k_detect as usize;
    assert_eq!(k0, 2000); // (1 s + 3 s) / 2 ms
    for (i, h) in res.histories.iter().enumerate() {
        let nc = h.r_e.len();
        let mut best = batch.header.initial_case as usize;
        let (mut sw, mut cor) = (0u32, 0u32);
        for k in 0..h.t_s.len() {
            let prev = best;
            for c in 0..nc {
                if h.r_e[c][k] < h.r_e[best][k] {
                    best = c;
                }
            }
            if k >= k0 {
                sw += u32::from(best != prev);
                let truth = gustsweep::trajectory::nearest_case(h.tip_mass_kg[k], &case_kg);
                cor += u32::from(best == truth);
            }
        }
        let o = &res.outputs[h.run];
        assert_eq!((o.n_switches, o.n_correct), (sw, cor), "run {i}");
    }
    // The ramp's true case is not the one at the gust (150 g) all through the window.
    let h = &res.histories[2];
    let on_150 = (k0..h.t_s.len())
        .filter(|&k| gustsweep::trajectory::nearest_case(h.tip_mass_kg[k], &case_kg) == 2)
        .count();
    assert!(on_150 < h.t_s.len() - k0 && on_150 > 0, "{on_150}");
}

/// Normalised MDFs have unit residual rms under the typical noise; the tuning finds a setting that
/// detects every design case at 1/10 of the typical noise, where the paper's setting (alpha 2,
/// beta 3, lambda 0.2 1/s, omega_0 1 rad/s, 1 deg step) fails (results/tune: 0 % on 300 g and
/// 150 g).
#[test]
fn tuning_finds_a_detection_that_survives_a_tenth_of_the_typical_noise() {
    use gustsweep::tune::{noise_gains, normalised, tune, TuneOptions};
    let b = reference();
    let noise = gustsweep::scenario::typical_noise();
    let g = noise_gains(b, &noise, 2e-3).unwrap();
    assert!(g.iter().all(|&x| x > 0.0 && x.is_finite()));
    let n = normalised(b, &g).unwrap();
    for x in noise_gains(&n, &noise, 2e-3).unwrap() {
        assert!((x - 1.0).abs() < 1e-10, "{x}");
    }
    let mut opts = TuneOptions::defaults(2);
    opts.noise_factors = vec![0.1];
    opts.seeds = 1;
    opts.alphas = vec![0.0];
    opts.lambdas = vec![0.2];
    opts.omega0s = vec![2.0];
    opts.normalise = vec![true];
    opts.exc_u_ail_rad = vec![1f64.to_radians(), 3f64.to_radians()];
    // The controllers keep the aircraft's phugoid (their low-frequency response is the open
    // loop's), so the 3 deg step's phugoid transient still rings at the gust and adds 0.3-0.6 % to
    // the noise-free envelope: above the default 0.5 % margin at 300 g, within 1 %.
    opts.envelope_margin = 0.01;
    opts.t_gust_s = 12.0;
    opts.duration_s = 12.5;
    let res = tune(b, &opts, &|_, _| {}).unwrap();
    // Fig. 9's smallest gaps (paper: about 1 between neighbouring cases) beside the noise gains.
    assert!(
        res.gaps.iter().all(|&g| g.is_finite() && g > 0.5),
        "{:?}",
        res.gaps
    );
    let own = &res.evaluated[0];
    let best = &res.evaluated[res.best];
    assert_eq!(own.candidate.evaluator, b.evaluator);
    assert!(own.scores[0].min_correct() < 0.5, "{:?}", own.scores);
    assert!(best.scores[0].min_correct() >= 0.95, "{:?}", best.scores);
    assert!(best.candidate.normalised);
    // The envelope constraint holds on every condition (design, intermediate, ramps), and the
    // intermediate masses and ramps are scored beside the design cases.
    assert_eq!(best.envelope_within(own, 0.01), Some(true));
    let kinds: Vec<_> = res.conditions.iter().map(|c| c.kind.word()).collect();
    assert_eq!(
        kinds,
        [
            "design",
            "design",
            "design",
            "intermediate",
            "intermediate",
            "intermediate",
            "intermediate",
            "ramp",
            "ramp"
        ]
    );
    let env = own.envelopes_nm.as_ref().unwrap();
    assert_eq!(env.len(), 9);
    assert!(env.iter().all(|&e| e > 0.0 && e.is_finite()));
    assert_eq!(best.scores[0].per_condition.len(), 9);
    let tuned = res.tuned_bundle(b).unwrap();
    tuned.validate().unwrap();
    assert_eq!(tuned.evaluator, best.candidate.evaluator);
    // The chosen step travels with the bundle (the main sweep's default excitation).
    let e = gustsweep::tune::bundle_excitation(&tuned).unwrap().unwrap();
    assert!((e.u_ail_step_rad - best.candidate.exc_u_ail_rad).abs() < 1e-15);
    assert_eq!(gustsweep::tune::bundle_excitation(b).unwrap(), None);
}

/// Known answers of the counter-based noise, bit for bit, computed by an independent
/// implementation of the documented algorithm (lowbias32 with multipliers 0x7feb352d,
/// 0x846ca68b; the four counters chained with 0x9e3779b9, 0x85ebca6b, 0xc2b2ae35; Box-Muller on
/// 24-bit uniforms): a change to any of them changes every realisation of every result.
#[test]
fn the_counter_based_noise_has_its_known_answers() {
    use gustsweep::engine::noise::{gauss, hash, mix32};
    for (x, want) in [
        (0u32, 0u32),
        (1, 0x6889_90c0),
        (2, 0xd113_2181),
        (0xdead_beef, 0xe628_c683),
        (0xffff_ffff, 0x6768_824a),
    ] {
        assert_eq!(mix32(x), want, "mix32({x:#x})");
    }
    for ((seed, stream, k, j), want) in [
        ((0u32, 0u32, 0u32, 0u32), 0x41f3_9e5eu32),
        ((1, 0, 0, 0), 0x0b6c_72df),
        ((7, 1, 10, 3), 0x28dc_42f3),
        ((42, 2, 123_456, 7), 0x7ecc_448c),
        ((0xffff_ffff, 0, 0xffff_ffff, 1), 0xa669_46bb),
    ] {
        assert_eq!(
            hash(seed, stream, k, j),
            want,
            "hash({seed}, {stream}, {k}, {j})"
        );
    }
    // The first normals of seed 1 on the sensor stream, channel 0, steps 0..4.
    let first: Vec<u64> = (0..4).map(|k| gauss(1, 0, k, 0).to_bits()).collect();
    assert_eq!(
        first,
        [
            0x4003_ed26_e232_de14,
            0x3fe3_7da0_c38d_bd09,
            0xbff2_380f_6af4_3aeb,
            0x3fe3_3ac7_272e_afee
        ]
    );
    assert_eq!(gauss(7, 1, 100, 0), 0.340_790_913_345_865_5);
    assert_eq!(gauss(7, 1, 100, 2), -0.951_561_095_484_297_9);
}

/// The discrete von Karman filter driven by the engine's turbulence stream, from its stationary
/// initial state, has the documented absolute output variance 0.962336 sigma^2 (the rational
/// approximation's, 3.8 % below sigma^2): over 2,000,000 steps of 20 ms with L = 10 m at 50 m/s
/// (0.2 s correlation time) the sample variance has a relative standard error near 0.3 %, so 1 %
/// separates it from sigma^2 and from a filter gain off by 1 %.
#[test]
fn the_turbulence_filter_has_the_documented_variance() {
    use gustsweep::engine::noise::{gauss, STREAM_TURBULENCE, STREAM_TURBULENCE_INIT};
    use gustsweep::turbulence::VonKarman;
    let sigma = 1.5;
    let f = VonKarman::new(sigma, 10.0)
        .unwrap()
        .discretise(50.0, 0.02)
        .unwrap();
    let n = 2_000_000u32;
    let seed = 3;
    let mut x = f.initial_state([0, 1, 2].map(|c| gauss(seed, STREAM_TURBULENCE_INIT, 0, c)));
    let (mut s1, mut s2) = (0.0, 0.0);
    for k in 0..n {
        let w = f.output(&x);
        s1 += w;
        s2 += w * w;
        x = f.step(&x, [0, 1, 2].map(|c| gauss(seed, STREAM_TURBULENCE, k, c)));
    }
    let mean = s1 / f64::from(n);
    let var = s2 / f64::from(n) - mean * mean;
    let ratio = var / (sigma * sigma);
    println!("sample variance / sigma^2 = {ratio:.5} (documented 0.962336)");
    assert!(
        (ratio - 0.962336).abs() < 0.01,
        "variance / sigma^2 = {ratio}"
    );
}
