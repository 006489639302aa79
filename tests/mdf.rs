//! Integration tests of the model detection filters (issue 5) on the reference plant family
//! (76 states, design cases 450/300/150 g): exact decoupling in the frequency domain and through the
//! engine, distinguishability, reduction, the gap matrix (paper Fig. 9, Eq. 23), the detection
//! histories (paper Fig. 10) and the offline evaluator used for sensor noise.

#![allow(clippy::needless_range_loop)]

use gustsweep::bundle::{Bundle, System};
use gustsweep::detect::{self, DetectOptions};
use gustsweep::engine::batch::RunMode;
use gustsweep::engine::build::discretise_plant;
use gustsweep::engine::{build_batch, CpuBackend, MassSpec, RunSpec, SimSettings};
use gustsweep::lti::norms::hinf_norm;
use gustsweep::model::Aircraft;
use gustsweep::synth::mdf::{
    attach_mdfs, MdfError, MdfOptions, MdfSynthesis, Reduction, SampledModel,
};
use std::sync::OnceLock;

/// Reduction cap used here: high enough for the bound to be met (the default cap of 20 is not
/// enough for this family, see `reduction_orders`), so the reduced filters can be checked too.
const CAP: usize = 32;

/// The reference bundle with full-order MDFs attached, and the synthesis (built once per test binary).
fn reference() -> &'static (Bundle, MdfSynthesis) {
    static CELL: OnceLock<(Bundle, MdfSynthesis)> = OnceLock::new();
    CELL.get_or_init(|| {
        let mut b =
            gustsweep::synth::bundle_from_aircraft(&Aircraft::reference(), "mdf-test", true)
                .expect("reference bundle");
        let opts = MdfOptions {
            max_reduced_order: CAP,
            prefer_reduced: false,
            ..MdfOptions::default()
        };
        let t = std::time::Instant::now();
        let syn = attach_mdfs(&mut b, &opts).expect("MDF synthesis of the reference family");
        eprintln!("MDF synthesis of the reference family: {:?}", t.elapsed());
        (b, syn)
    })
}

#[test]
fn full_order_filters_decouple_exactly_and_distinguish() {
    let (b, syn) = reference();
    for (i, d) in syn.designs.iter().enumerate() {
        // Eq. 18 (i): R_ii = 0 (commands and gust). Known answer 0; 1e-8 relative to the smallest gap.
        assert!(
            d.r_ii_full <= 1e-8 * d.r_ij_min,
            "{}: ||R_ii|| = {:.3e}, min ||R_ij|| = {:.3e}",
            b.cases[i].label,
            d.r_ii_full,
            d.r_ij_min
        );
        // Eq. 18 (ii): R_ij != 0 with a floor that is not a normalisation artefact: the smallest gap
        // relative to the product of the filter gain and the largest model gain (a bound on any
        // R_ij) is far above rounding. Measured 2-6e-3 (see the report); floor 1e-4.
        let q_gain = hinf_norm(&d.full, 1e-6).expect("stable filter").value;
        let floor_rel = d.r_ij_min / q_gain;
        assert!(
            floor_rel > 1e-4,
            "{}: min ||R_ij|| / ||Q_i|| = {floor_rel:.3e}",
            b.cases[i].label
        );
        assert!(
            d.max_pole_modulus < (-0.002f64).exp() + 1e-12,
            "filter poles inside radius e^(-sigma T)"
        );
        // The free aircraft rides a constant gust: the gust channel has an invariant zero at s = 0
        // (no measured output sees a constant updraft), removed as an unobservable mode.
        assert!(
            d.gust_zeros_removed_rad_s.iter().any(|s| s.norm() < 1e-6),
            "{:?}",
            d.gust_zeros_removed_rad_s
        );
        assert_eq!(
            d.full.inputs(),
            &["theta", "q", "v_ias", "alpha", "az_fu", "az_wtl", "az_wtr", "u_ail", "u_rud"]
        );
        eprintln!(
            "{}: model {} -> design {} -> filter {} states, ||R_ii|| = {:.2e}, row {:?}, min/||Q|| = {floor_rel:.2e}",
            b.cases[i].label,
            d.model_order,
            d.design_model_order,
            d.full_order(),
            d.r_ii_full,
            d.r_row
        );
    }
    // The two identical wing-tip accelerations are one dropped output combination.
    assert_eq!(syn.dropped_output_combinations.len(), 1);
    let dc = &syn.dropped_output_combinations[0];
    assert!(
        (dc[5].abs() - std::f64::consts::FRAC_1_SQRT_2).abs() < 1e-9
            && (dc[5] + dc[6]).abs() < 1e-9,
        "{dc:?}"
    );
}

#[test]
fn gap_matrix_is_symmetric_and_grows_with_mass_difference() {
    let (b, syn) = reference();
    // Cases: 0 = 450 g, 1 = 300 g, 2 = 150 g.
    let g = &syn.gap;
    for i in 0..3 {
        for j in 0..3 {
            if i != j {
                let asym = (g[i][j] - g[j][i]).abs() / g[i][j].max(g[j][i]);
                assert!(
                    asym < 0.05,
                    "Eq. 23: g[{i}][{j}] = {} vs g[{j}][{i}] = {}",
                    g[i][j],
                    g[j][i]
                );
            }
        }
    }
    assert!(
        g[0][2] > g[0][1] && g[2][0] > g[2][1],
        "farther masses are easier to tell apart: {g:?}"
    );
    // The gap matrix recomputed from the bundle alone (what `sweep detect --gap` does) is the same.
    let opts = MdfOptions::default();
    let gm = detect::bundle_gap_matrix(b, &opts).unwrap();
    for i in 0..3 {
        for j in 0..3 {
            let (x, y) = (gm.hinf[i][j], g[i][j]);
            assert!(
                (x - y).abs() <= 1e-6 * y.max(1.0) + 1e-12,
                "{i}{j}: {x} vs {y}"
            );
        }
    }
    assert!(gm.max_diagonal_ratio().unwrap() < 1e-8);
    assert!(gm.max_asymmetry().unwrap() < 0.05);
}

#[test]
fn reduction_orders() {
    let (b, syn) = reference();
    for (i, d) in syn.designs.iter().enumerate() {
        match &d.reduction {
            Reduction::Met { order } => {
                let rii = d.r_ii_reduced.expect("reduced norm");
                let red = d.reduced.as_ref().expect("reduced filter");
                assert_eq!(red.n_states(), *order);
                assert!(*order <= CAP);
                // The bound with exact norms of the reduced filter's own R_ij.
                let min_ij = (0..3)
                    .filter(|&j| j != i)
                    .map(|j| {
                        let v = SampledModel::new(
                            b.cases[j].plant.continuous().unwrap(),
                            &MdfOptions::default().signals,
                            0.002,
                            j,
                        )
                        .unwrap()
                        .weight(&syn.input_scale)
                        .unwrap();
                        gustsweep::synth::mdf::gain(
                            &gustsweep::synth::mdf::internal_form(red, &v).unwrap(),
                            &gustsweep::synth::mdf::frequency_grid(0.002, 400),
                            1e-6,
                        )
                        .0
                    })
                    .fold(f64::INFINITY, f64::min);
                assert!(
                    rii <= 1e-3 * min_ij,
                    "{}: reduced ||R_ii|| = {rii:.3e} vs min ||R_ij|| = {min_ij:.3e}",
                    b.cases[i].label
                );
                eprintln!(
                    "{}: reduced to {order} states, ||R_ii|| / min ||R_ij|| = {:.2e}",
                    b.cases[i].label,
                    rii / min_ij
                );
            }
            other => panic!(
                "{}: the bound should be met within {CAP} states, got {other:?}",
                b.cases[i].label
            ),
        }
    }
}

#[test]
fn sampled_model_is_the_engines_discretisation() {
    let (b, _) = reference();
    let p = &b.cases[1].plant;
    let s = SampledModel::new(
        p.continuous().unwrap(),
        &MdfOptions::default().signals,
        0.002,
        1,
    )
    .unwrap();
    let e = discretise_plant(p, 0.002, "test").unwrap();
    // Bit-identical Phi and Gamma_u (same calls); B_d and D_d' from the engine's G columns.
    assert_eq!(s.a, e.phi);
    assert_eq!(s.bu, e.g.columns(0, 2).into_owned());
    let bd = e.g.column(2) + &e.phi * e.g.column(3);
    assert!((&s.bd - bd).norm() <= 1e-15 * s.bd.norm());
    let rows: Vec<usize> = (0..7).collect();
    let dd = e.d.select_rows(&rows).column(2) + e.c.select_rows(&rows) * e.g.column(3);
    assert!((&s.dd - dd).norm() <= 1e-15 * s.dd.norm());
}

/// Residual histories through the engine for plants = cases, with GLA commands from the static
/// controllers (fixed to another case's controller), the 1 deg step and a gust.
fn engine_residuals(bundle: &Bundle, structured: bool, f32_steps: bool) -> Vec<Vec<Vec<f64>>> {
    let runs: Vec<RunSpec> = (0..3)
        .map(|i| RunSpec {
            hgust_m: 8.0,
            amplitude_mps: 2.0,
            mass: MassSpec::constant(bundle.cases[i].tip_mass_kg),
            mode: RunMode::Fixed((i + 1) % 3),
            env: Default::default(),
        })
        .collect();
    let sim = SimSettings {
        dt_s: 0.002,
        duration_s: 4.0,
        t_gust_s: 1.5,
        exc_u_ail_rad: 1f64.to_radians(),
        exc_t_s: 0.5,
        exc_period_s: 0.0,
        defl_limit_rad: None,
        rate_limit_rad_s: None,
        noise: Default::default(),
    };
    let batch = build_batch(bundle, &runs, &sim).unwrap();
    let cpu = CpuBackend {
        threads: 1,
        structured,
        ..CpuBackend::default()
    };
    let out = if f32_steps {
        cpu.simulate::<f32>(&batch, &[0, 1, 2]).unwrap()
    } else {
        cpu.simulate::<f64>(&batch, &[0, 1, 2]).unwrap()
    };
    out.histories.iter().map(|h| h.r.clone()).collect()
}

#[test]
fn own_plant_residual_is_numerically_zero_through_the_engine() {
    let (b, _) = reference();
    for structured in [false, true] {
        let r = engine_residuals(b, structured, false);
        for i in 0..3 {
            let peak = |v: &[f64]| v.iter().fold(0.0f64, |a, x| a.max(x.abs()));
            let own = peak(&r[i][i]);
            let other = (0..3)
                .filter(|&j| j != i)
                .map(|j| peak(&r[i][j]))
                .fold(f64::INFINITY, f64::min);
            eprintln!("structured {structured}: plant {}: |r_own| = {own:.3e}, min |r_other| = {other:.3e}", b.cases[i].label);
            // Known answer 0 (Eq. 18). Tolerance 1e-8, the synthesis's own exactness criterion
            // (`MdfOptions::exactness_tol`, on ||R_ii|| / min ||R_ij||): the floor is the decoupling
            // accuracy of the synthesised filter, not the rounding of the 76 + 3 x 60 state loop over
            // 2000 steps. Measured with the filters of the one Schur path (lti::schur, issue 12):
            // 450 / 300 / 150 g 3.5e-11 / 2.3e-10 / 1.25e-9 in the dense engine and 6.2e-11 / 2.8e-10 /
            // 1.32e-9 in the block-diagonal one (the two loops agree, so it is the filter); the same
            // with prep_hsv_rel_tol 0 (nothing is truncated at the default 1e-14), and with 1e-13
            // 3.7e-11 / 6.8e-10 / 3.0e-10 (dense). On main (nalgebra's Schur vectors) it passed at 1e-9.
            assert!(
                own <= 1e-8 * other,
                "plant {}: own residual {own:.3e} vs {other:.3e}",
                b.cases[i].label
            );
        }
    }
}

#[test]
fn fig10_behaviour() {
    let (b, _) = reference();
    let hs = detect::fig10_histories(b, &DetectOptions::default()).unwrap();
    assert_eq!(hs.len(), 3);
    // Case 1 (450 g, the initial case): s_1 stays 1 (paper Fig. 10).
    assert!(
        hs[0].s[0].iter().all(|&s| (s - 1.0).abs() < 1e-9),
        "s_1 must stay 1 for case 1"
    );
    // Cases 2 and 3: the true case's index takes over within about 10 s and stays.
    for i in [1usize, 2] {
        let h = &hs[i];
        let k90 = h.s[i].iter().position(|&s| s >= 0.9).expect("takes over");
        let t90 = h.t_s[k90];
        assert!(
            t90 <= 11.0,
            "case {}: s_{} reaches 0.9 at {t90} s",
            i + 1,
            i + 1
        );
        assert!(
            h.s[i][k90..].iter().all(|&s| s >= 0.9),
            "case {}: stays selected",
            i + 1
        );
        let m = detect::metrics(h, &b.case_masses_kg(), 0, 1.0);
        assert_eq!(m.winner_end, i);
        assert_eq!(
            m.n_switches, 1,
            "one switch from case 1 to the true case, no chattering"
        );
        eprintln!(
            "case {}: t90 = {t90:.2} s, switch at {:?} s",
            i + 1,
            m.last_switch_s
        );
    }
}

#[test]
fn offline_evaluator_reproduces_the_engine() {
    let (b, _) = reference();
    let opts = DetectOptions {
        duration_s: 6.0,
        ..DetectOptions::default()
    };
    let hs = detect::fig10_histories(b, &opts).unwrap();
    for h in &hs {
        let (re, s) = detect::evaluate(&h.r, opts.dt_s, &b.evaluator, &b.switching);
        for i in 0..3 {
            for k in 0..h.t_s.len() {
                assert!(
                    (re[i][k] - h.r_e[i][k]).abs() <= 1e-12 * h.r_e[i][k].abs().max(1e-300),
                    "{}: r_e[{i}][{k}]",
                    h.name
                );
                assert!(
                    (s[i][k] - h.s[i][k]).abs() <= 1e-12,
                    "{}: s[{i}][{k}]",
                    h.name
                );
            }
        }
    }
}

#[test]
fn identical_cases_cannot_be_distinguished() {
    let (b, _) = reference();
    let mut bad = b.clone();
    bad.cases[2].plant = bad.cases[1].plant.clone();
    for c in &mut bad.cases {
        c.mdf = None;
    }
    let e = attach_mdfs(&mut bad, &MdfOptions::default()).unwrap_err();
    assert!(
        matches!(e, MdfError::Indistinguishable { i: 1, j: 2, .. }),
        "{e}"
    );
    assert!(e.to_string().contains("cannot be distinguished"), "{e}");
    assert!(
        bad.cases.iter().all(|c| c.mdf.is_none()),
        "nothing attached on error"
    );
    // A bundle without MDFs cannot be studied.
    let err = detect::fig10_histories(&bad, &DetectOptions::default()).unwrap_err();
    assert!(
        err.to_string().contains("no model detection filters"),
        "{err}"
    );
    assert!(
        matches!(b.cases[0].mdf, Some(System::Discrete(_))),
        "MDFs are attached as discrete systems"
    );
}

/// The whole study as `sweep detect --gap` and `sweep detect` would run it, writing the files to
/// `$DETECT_OUT` (or a temporary directory) and printing the numbers. Slow in debug builds: run with
/// `cargo test --test mdf -- --ignored --nocapture`.
#[test]
#[ignore]
fn full_detection_study() {
    let (b, syn) = reference();
    let dir = std::env::var("DETECT_OUT")
        .map(std::path::PathBuf::from)
        .unwrap_or_else(|_| std::env::temp_dir().join("gustsweep-detect"));
    let t = std::time::Instant::now();
    let opts = MdfOptions::default();
    let design = detect::bundle_gap_matrix(b, &opts).unwrap();
    let masses = detect::design_range_grid(b);
    let (grid, gsyn) = detect::grid_gap_matrix(b, &masses, &opts).unwrap();
    eprintln!("gap matrices: {:?} (grid {masses:?})", t.elapsed());
    eprintln!(
        "design gap {:?}\ngrid gap {:?}\ngrid asym {:?} diag {:?} orders {:?}",
        design.hinf,
        grid.hinf,
        grid.max_asymmetry(),
        grid.max_diagonal_ratio(),
        gsyn.designs
            .iter()
            .map(|d| (d.full_order(), d.reduction.clone()))
            .collect::<Vec<_>>()
    );
    let labels = b.case_labels();
    gustsweep::detect_report::write_gap(&dir, &design, Some(&grid)).unwrap();
    let t = std::time::Instant::now();
    let hs = detect::fig10_histories(
        b,
        &DetectOptions {
            history_every: 5,
            ..DetectOptions::default()
        },
    )
    .unwrap();
    eprintln!("fig10: {:?}", t.elapsed());
    gustsweep::detect_report::write_histories(&dir, &hs, &labels).unwrap();
    let t = std::time::Instant::now();
    let (rows, _) = detect::detection_study(b, &detect::StudyOptions::default()).unwrap();
    eprintln!("study: {:?}", t.elapsed());
    gustsweep::detect_report::write_study(&dir, &rows, &labels).unwrap();
    eprint!("{}", gustsweep::detect_report::study_csv(&rows, &labels));
    eprintln!(
        "files in {}; synthesis orders {:?}",
        dir.display(),
        syn.designs
            .iter()
            .map(|d| d.full_order())
            .collect::<Vec<_>>()
    );
}

#[test]
fn own_plant_residual_in_f32_stays_far_below_the_others() {
    // The fast path steps in f32: rounding (~1e-7 of the signals) leaks into the residual, which is
    // no longer at numerical zero but must stay well below the mismatch residuals for detection.
    let (b, _) = reference();
    let r = engine_residuals(b, false, true);
    for i in 0..3 {
        let peak = |v: &[f64]| v.iter().fold(0.0f64, |a, x| a.max(x.abs()));
        let own = peak(&r[i][i]);
        let other = (0..3)
            .filter(|&j| j != i)
            .map(|j| peak(&r[i][j]))
            .fold(f64::INFINITY, f64::min);
        eprintln!(
            "f32: plant {}: |r_own| = {own:.3e}, min |r_other| = {other:.3e}",
            b.cases[i].label
        );
        assert!(
            own <= 1e-2 * other,
            "plant {}: own residual {own:.3e} vs {other:.3e}",
            b.cases[i].label
        );
    }
}
