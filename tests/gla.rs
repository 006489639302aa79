//! GLA synthesis (issue 10): the embedded reference bundle's controllers against the acceptance
//! criteria, on the full-order, denormalised plants; the specification file; a short synthesis run.

use gustsweep::bundle::System;
use gustsweep::lti::{Continuous, StateSpace};
use gustsweep::synth::gla::{
    analyse, check_hgust_m, design, design_model, gust_check, lower_bounds, rolloff_channel,
    scales, static_law_start, GlaSpec,
};

fn ctrl(s: &System) -> StateSpace<Continuous> {
    match s {
        System::Continuous(k) => k.clone(),
        System::Discrete(_) => panic!("continuous controller expected"),
    }
}

#[test]
fn embedded_gla_spec_parses_and_bad_specs_are_named() {
    let s = GlaSpec::reference();
    assert_eq!(s.structure.order, 10);
    assert_eq!(
        s.structure.measurements,
        ["theta", "q", "az_fu", "az_wtl", "az_wtr"]
    );
    let bad = gustsweep::synth::gla::REFERENCE_GLA_TOML
        .replace("fractions = [0.02, 0.09, 0.10, 0.10]", "fractions = [0.05]");
    let e = GlaSpec::from_toml_str(&bad).unwrap_err().to_string();
    assert!(e.contains("4 outputs but 1 fractions"), "{e}");
    let bad = gustsweep::synth::gla::REFERENCE_GLA_TOML
        .replace("wrbm_peak_target = 0.62", "wrbm_peak_target = -1");
    let e = GlaSpec::from_toml_str(&bad).unwrap_err().to_string();
    assert!(e.contains("wrbm_peak_target"), "{e}");
    let bad =
        gustsweep::synth::gla::REFERENCE_GLA_TOML.replace("[damping]", "[damping]\nbogus = 1");
    let e = GlaSpec::from_toml_str(&bad).unwrap_err().to_string();
    // One line, naming the key and where it is.
    assert!(
        e.contains("bogus") && e.contains("line ") && e.contains("column ") && !e.contains('\n'),
        "{e}"
    );
    let bad = gustsweep::synth::gla::REFERENCE_GLA_TOML.replace("ratio = 0.95", "ratio = -0.95");
    let e = GlaSpec::from_toml_str(&bad).unwrap_err().to_string();
    assert!(e.contains("relative.ratio"), "{e}");
    let bad =
        gustsweep::synth::gla::REFERENCE_GLA_TOML.replace("floor_low = 0.004", "floor_low = 0");
    let e = GlaSpec::from_toml_str(&bad).unwrap_err().to_string();
    assert!(e.contains("relative.floor_low"), "{e}");
    // Without [relative] the spec is the one before the relative objective (a user's older file).
    let start = gustsweep::synth::gla::REFERENCE_GLA_TOML
        .find("[relative]")
        .unwrap();
    let end = gustsweep::synth::gla::REFERENCE_GLA_TOML
        .find("[objective3]")
        .unwrap();
    let mut old = gustsweep::synth::gla::REFERENCE_GLA_TOML.to_string();
    old.replace_range(start..end, "");
    assert!(GlaSpec::from_toml_str(&old).unwrap().relative.is_none());
}

/// Each K_i (on its case) and K_robust (on every case): 10 states, D_K = 0, stable; the full-order
/// closed loop stable, the FRF peak cut by at least 40 % (measured 49–51 %), |K(j300)| at most a
/// tenth of its peak, the flight dynamics kept.
#[test]
fn embedded_case_controllers_meet_the_acceptance_criteria() {
    let b = gustsweep::synth::reference_bundle().unwrap();
    // Each K_i on its own case, and K_robust on every case.
    let pairs = b
        .cases
        .iter()
        .map(|c| (c.controller.as_ref().unwrap(), c))
        .chain(
            b.cases
                .iter()
                .map(|c| (b.robust_controller.as_ref().unwrap(), c)),
        );
    for (k, c) in pairs {
        let k = ctrl(k);
        assert_eq!(k.n_states(), 10, "{}", c.label);
        assert!(k.d().iter().all(|v| *v == 0.0), "{}: D_K = 0", c.label);
        assert!(k.is_stable(), "{}: K stable", c.label);
        let a = analyse(c.plant.continuous().unwrap(), &k).unwrap();
        assert!(
            a.stable,
            "{}: closed loop stable ({})",
            c.label, a.spectral_abscissa
        );
        assert!(
            a.frf_peak_cl < 0.6 * a.frf_peak_ol,
            "{}: FRF peak {} -> {}",
            c.label,
            a.frf_peak_ol,
            a.frf_peak_cl
        );
        assert!(
            a.rolloff_ratio_300 <= 0.1,
            "{}: |K(300)|/peak {}",
            c.label,
            a.rolloff_ratio_300
        );
        assert!(
            a.min_damping_below_20 >= 0.30,
            "{}: damping {:?}",
            c.label,
            a.min_damping_pole
        );
        let (po, pc) = (a.phugoid_ol.unwrap(), a.phugoid_cl.unwrap());
        assert!(pc.zeta >= 0.04, "{}: phugoid damping {}", c.label, pc.zeta);
        assert!(
            (pc.wn_rad_s / po.wn_rad_s - 1.0).abs() <= 0.25,
            "{}: phugoid {} vs {}",
            c.label,
            pc.wn_rad_s,
            po.wn_rad_s
        );
        for (n, v) in &a.lowfreq_change {
            let limit = match n.as_str() {
                "wrbm" => LOWFREQ_WRBM,
                "theta" => LOWFREQ_THETA,
                _ => LOWFREQ_Q,
            };
            assert!(*v <= limit, "{}: low-frequency change of {n} {v}", c.label);
        }
        // The load is the aircraft's at low frequency: relative in the band, absolute below it.
        assert!(
            a.wrbm_ratio_band <= 1.05,
            "{}: |G_CL|/|G_OL| {} at {} rad/s",
            c.label,
            a.wrbm_ratio_band,
            a.wrbm_ratio_band_rad_s
        );
        assert!(
            a.wrbm_change_below_band <= 0.02,
            "{}: |G_CL - G_OL| below 0.3 rad/s {} of the peak",
            c.label,
            a.wrbm_change_below_band
        );
    }
}

/// No gust of any length gets a higher load: for each K_i on its case and K_robust on every case,
/// the full-order closed-loop 1-cosine WRBM peak is at most the open loop's for 24 half-lengths
/// from 4 to 50 m at 1 m/s, followed 12 s past the gust (the rebound included); and the main job's
/// envelope (max over the ten H of 4..20 m) is cut by at least 25 % on every case.
#[test]
fn embedded_controllers_raise_no_gust_load() {
    let b = gustsweep::synth::reference_bundle().unwrap();
    let robust = ctrl(b.robust_controller.as_ref().unwrap());
    let main_job: Vec<f64> = (0..10).map(|i| 4.0 + 16.0 * i as f64 / 9.0).collect();
    for c in &b.cases {
        let p = c.plant.continuous().unwrap();
        for (kl, k) in [
            (c.label.as_str(), ctrl(c.controller.as_ref().unwrap())),
            ("robust", robust.clone()),
        ] {
            let rows = gust_check(p, &k, b.airspeed_mps, &check_hgust_m()).unwrap();
            assert_eq!(rows.len(), 24);
            for r in &rows {
                assert!(
                    r.ratio() <= 1.0,
                    "{kl} on {}: H = {:.1} m peak {:.2} > open loop {:.2}",
                    c.label,
                    r.hgust_m,
                    r.cl_nm_per_mps,
                    r.ol_nm_per_mps
                );
            }
            let env = gust_check(p, &k, b.airspeed_mps, &main_job).unwrap();
            let ol = env.iter().map(|r| r.ol_nm_per_mps).fold(0.0, f64::max);
            let cl = env.iter().map(|r| r.cl_nm_per_mps).fold(0.0, f64::max);
            assert!(
                cl <= 0.75 * ol,
                "{kl} on {}: envelope {cl:.1} vs open loop {ol:.1} N m",
                c.label
            );
        }
    }
}

/// `max_{w <= 1 rad/s} |G_CL - G_OL| / max_w |G_OL|` on d_gust -> WRBM, theta, q: issue 10's 0.05
/// (WRBM) and 0.10 (theta, q). Measured on the embedded designs (full-order plants): WRBM
/// 0.028 / 0.029 / 0.028, theta 0.057 / 0.058 / 0.063, q 0.002 / 0.002 / 0.003 (450 / 300 / 150 g);
/// robust on the three cases: theta 0.052 / 0.050 / 0.047. (With the 30-state design model of the
/// first revision theta reached 0.20 / 0.22 at 300 / 150 g: models/gla.toml says why.)
const LOWFREQ_WRBM: f64 = 0.05;
const LOWFREQ_THETA: f64 = 0.10;
const LOWFREQ_Q: f64 = 0.10;

/// K_robust: 10 states, D_K = 0, stable, and the full-order closed loop stable on every grid plant
/// from 0.15 to 0.45 kg.
#[test]
fn embedded_robust_controller_is_stable_over_the_mass_range() {
    let b = gustsweep::synth::reference_bundle().unwrap();
    let k = ctrl(b.robust_controller.as_ref().unwrap());
    assert_eq!(k.n_states(), 10);
    assert!(k.d().iter().all(|v| *v == 0.0));
    assert!(k.is_stable());
    let mut n = 0;
    for g in b
        .mass_grid
        .iter()
        .filter(|g| (0.15 - 1e-9..=0.45 + 1e-9).contains(&g.tip_mass_kg))
    {
        let a = analyse(g.plant.continuous().unwrap(), &k).unwrap();
        assert!(
            a.stable,
            "{} kg: abscissa {}",
            g.tip_mass_kg, a.spectral_abscissa
        );
        assert!(a.frf_peak_cl < a.frf_peak_ol, "{} kg", g.tip_mass_kg);
        n += 1;
    }
    assert_eq!(n, 5);
}

/// A short synthesis (structured start only, few iterations) on one case: the pipeline from the
/// plant to a physical controller, and the objective improves on its start.
#[test]
fn short_synthesis_improves_on_the_static_law_start() {
    let b = gustsweep::synth::reference_bundle().unwrap();
    let mut spec = GlaSpec::reference();
    spec.optimiser.max_iterations = 8;
    spec.structure.reduced_order = 16;
    let c = &b.cases[1];
    let sc = scales(c.plant.continuous().unwrap(), &spec).unwrap();
    // The normalisation's WRBM peak is the measured 300 g FRF peak (410.9 N m per m/s, issue 10).
    assert!(
        (sc.wrbm_peak_nm_per_mps - 410.9).abs() < 0.5,
        "{}",
        sc.wrbm_peak_nm_per_mps
    );
    let m = design_model(&c.label, c.plant.continuous().unwrap(), &sc, &spec).unwrap();
    let mut chs = m.channels.clone();
    chs.push(rolloff_channel(&spec).unwrap());
    let start = static_law_start(-0.005, &sc, &spec, 1);
    let opts = gustsweep::synth::hinfstruct::Options {
        order: 10,
        feedthrough: false,
        stable_controller: true,
        ..Default::default()
    };
    let (f0, _) =
        gustsweep::synth::hinfstruct::objective_and_gradient(&chs, &start, &opts).unwrap();
    let d = design(&c.label, &chs, &[start], &sc, &spec, 0, 1).unwrap();
    assert!(d.f < f0, "{} vs start {f0}", d.f);
    assert_eq!(d.controller.n_states(), 10);
    assert_eq!(
        d.controller.inputs(),
        spec.structure.measurements.as_slice()
    );
    assert_eq!(d.controller.outputs(), ["u_ail", "u_rud"]);
    assert!(
        analyse(c.plant.continuous().unwrap(), &d.controller)
            .unwrap()
            .stable
    );
}

#[test]
fn a_measurement_that_is_not_a_plant_output_is_named() {
    let b = gustsweep::synth::reference_bundle().unwrap();
    let mut spec = GlaSpec::reference();
    spec.structure.measurements.push("az_nose".into());
    let e = scales(b.cases[0].plant.continuous().unwrap(), &spec)
        .unwrap_err()
        .to_string();
    assert!(e.contains("'az_nose' is not a plant output"), "{e}");
}

/// The DGKF full-order bound (`hinffull`) on each case's design model lies below the fixed-order
/// design's objective recorded in the bundle (a bound above a design would be a wrong bound), and
/// the regularisation is converged to within 1 %.
#[test]
fn full_order_bound_lies_below_every_fixed_order_design() {
    let b = gustsweep::synth::reference_bundle().unwrap();
    let spec = GlaSpec::reference();
    let cases: Vec<(String, StateSpace<Continuous>)> = b
        .cases
        .iter()
        .map(|c| (c.label.clone(), c.plant.continuous().unwrap().clone()))
        .collect();
    let sc = scales(&cases[cases.len() / 2].1, &spec).unwrap();
    let bounds = lower_bounds(&cases, &sc, &spec).unwrap();
    let f_of = |label: &str| {
        b.provenance.extra["gla_objectives"][label]["f"]
            .as_f64()
            .unwrap()
    };
    for lb in &bounds {
        let f = f_of(&lb.label);
        eprintln!(
            "{}: f {f:.4}, bound {:.4} (objective 1 {:.4}, stacked {:.4}), eps change {:.2e}",
            lb.label, lb.bound, lb.objective1, lb.stacked, lb.eps_change
        );
        assert!(
            lb.bound > 0.0 && lb.bound <= f,
            "{}: bound {} vs f {f}",
            lb.label,
            lb.bound
        );
        assert!(
            lb.eps_change.abs() < 1e-2,
            "{}: {}",
            lb.label,
            lb.eps_change
        );
    }
    let robust = bounds.iter().map(|l| l.bound).fold(0.0, f64::max);
    assert!(robust <= f_of("robust"), "robust bound {robust}");
}

/// The quick profile of the synthesis: the reference specification on smaller design models,
/// structured and warm starts only, few iterations. Small enough for CI, large enough to run every
/// stage (per case, robust, second pass, bounds).
fn quick_spec() -> GlaSpec {
    let mut s = GlaSpec::reference();
    s.structure.reduced_order = 24;
    s.objective2.reference_order = 8;
    if let Some(r) = s.relative.as_mut() {
        r.model_order = 10;
    }
    s.optimiser.random_starts = 0;
    s.optimiser.max_iterations = 6;
    s
}

/// The quick profile's result: per design the objective and every controller entry.
fn quick_result() -> &'static serde_json::Value {
    static R: std::sync::OnceLock<serde_json::Value> = std::sync::OnceLock::new();
    R.get_or_init(|| {
        let b = gustsweep::synth::reference_bundle().unwrap();
        let cases: Vec<(String, StateSpace<Continuous>)> = b
            .cases
            .iter()
            .map(|c| (c.label.clone(), c.plant.continuous().unwrap().clone()))
            .collect();
        let syn = gustsweep::synth::gla::synthesize_gla(&cases, &quick_spec(), 2, &|_| {}).unwrap();
        let designs: serde_json::Map<String, serde_json::Value> = syn
            .cases
            .iter()
            .chain(std::iter::once(&syn.robust))
            .map(|d| {
                let k = &d.controller;
                let entries: Vec<f64> = [k.a(), k.b(), k.c()]
                    .iter()
                    .flat_map(|m| m.iter().copied())
                    .collect();
                (
                    d.label.clone(),
                    serde_json::json!({"f": d.f, "controller": entries}),
                )
            })
            .collect();
        serde_json::Value::Object(designs)
    })
}

const QUICK_FIXTURE: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/fixtures/gla_quick.json");

/// A quick-profile synthesis gives the committed fixture's objectives within 0.5 % (the
/// reproducibility asked of the full synthesis on any x86-64 CPU); on the machine that wrote the
/// fixture it gives the same controllers. `GUSTSWEEP_WRITE_GLA_FIXTURE=1` rewrites the fixture.
#[test]
fn quick_profile_synthesis_reproduces_the_committed_fixture() {
    let got = quick_result();
    if std::env::var_os("GUSTSWEEP_WRITE_GLA_FIXTURE").is_some() {
        std::fs::write(QUICK_FIXTURE, serde_json::to_string_pretty(got).unwrap()).unwrap();
    }
    let want: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(QUICK_FIXTURE).unwrap()).unwrap();
    for label in ["450g", "300g", "150g", "robust"] {
        let (f, f0) = (
            got[label]["f"].as_f64().unwrap(),
            want[label]["f"].as_f64().unwrap(),
        );
        assert!(
            (f / f0 - 1.0).abs() <= 5e-3,
            "{label}: f {f} vs committed {f0}"
        );
        let (k, k0) = (&got[label]["controller"], &want[label]["controller"]);
        let diff = k
            .as_array()
            .unwrap()
            .iter()
            .zip(k0.as_array().unwrap())
            .map(|(a, b)| (a.as_f64().unwrap() - b.as_f64().unwrap()).abs())
            .fold(0.0, f64::max);
        eprintln!(
            "{label}: f {f:.6} (committed {f0:.6}), largest controller entry change {diff:.2e}"
        );
    }
}

/// The synthesis does not depend on the CPU kernels chosen at run time: this build pins
/// matrixmultiply's portable kernel, and a run with glibc's FMA and AVX2 variants of the math
/// library switched off (`GLIBC_TUNABLES`, as on a CPU without them) gives bit-identical
/// controllers.
#[test]
fn synthesis_does_not_depend_on_run_time_cpu_kernels() {
    const OUT: &str = "GUSTSWEEP_GLA_QUICK_OUT";
    if let Some(out) = std::env::var_os(OUT) {
        std::fs::write(out, quick_result().to_string()).unwrap();
        return;
    }
    assert_eq!(gustsweep::synth::matrix_kernel(), "portable");
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("quick.json");
    let status = std::process::Command::new(std::env::current_exe().unwrap())
        .args([
            "--exact",
            "synthesis_does_not_depend_on_run_time_cpu_kernels",
            "--test-threads=1",
        ])
        .env(OUT, &path)
        .env(
            "GLIBC_TUNABLES",
            "glibc.cpu.hwcaps=-AVX2,-FMA,-AVX512F,-AVX",
        )
        .status()
        .unwrap();
    assert!(status.success());
    let child: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&path).unwrap()).unwrap();
    assert_eq!(
        &child,
        quick_result(),
        "controllers differ without glibc's FMA/AVX2 kernels"
    );
}

/// `sweep gla`'s per-H table marks the gusts a controller raises: the 300 g controller fed back with
/// the opposite sign at a third of its gain makes the loads larger, and its rows say `raised` and
/// its summary line names the lengths; the other cases' own controllers raise none.
#[test]
fn gla_report_marks_the_gusts_a_controller_raises() {
    let b = gustsweep::synth::reference_bundle().unwrap();
    let mut ctrls: Vec<(String, StateSpace<Continuous>)> = b
        .cases
        .iter()
        .map(|c| (c.label.clone(), ctrl(c.controller.as_ref().unwrap())))
        .collect();
    let k = &ctrls[1].1;
    let (a, bk, c, d) = k.clone().into_matrices();
    ctrls[1].1 = k.with_matrices(a, bk, c * -0.3, d).unwrap();
    let r = gustsweep::report::gla::gla_report(&b, &ctrls).unwrap();
    let rows: Vec<Vec<&str>> = r
        .gusts_csv
        .lines()
        .skip(1)
        .map(|l| l.split(',').collect())
        .collect();
    assert_eq!(rows.len(), 3 * 24);
    assert!(
        rows.iter().any(|f| f[0] == "300g" && f[6] == "true"),
        "{}",
        r.gusts_csv
    );
    assert!(rows
        .iter()
        .filter(|f| f[0] != "300g")
        .all(|f| f[6] == "false"));
    let line = r
        .summary
        .lines()
        .find(|l| l.starts_with("300g on 300g: 1-cosine"))
        .unwrap();
    assert!(line.contains("RAISES the load at H = "), "{line}");
    let line = r
        .summary
        .lines()
        .find(|l| l.starts_with("450g on 450g: 1-cosine"))
        .unwrap();
    assert!(line.ends_with("no gust raised"), "{line}");
}
