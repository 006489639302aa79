//! Known-answer tests of the full-order H-infinity gamma-iteration (`synth::hinffull`): a scalar
//! plant whose DGKF conditions solve by hand, the same plant through the fixed-order optimiser at
//! full order (an independent method), and COMPleib AC15 / HE4, whose full-order level must lie
//! below the published static-output-feedback values (HIFOO 15.2919 / 22.8382,
//! `shared/benchmarks/compleib-known-answers.md`).

mod common;

use common::compleib::{ac15, he4};
use gustsweep::lti::Mat;
use gustsweep::synth::hinffull::{hinf_full_order, regularise, FullOptions};
use gustsweep::synth::hinfstruct::{synthesize, Channel, GenPlant, HinfError, Options};

/// `x' = a x + w1 + u`, `z = [x; u]`, `y = x + w2`: regular (`D12 = [0; 1]`, `D21 = [0 1]`) and
/// orthogonal (`D12^T C1 = 0`, `B1 D21^T = 0`).
fn scalar(a: f64) -> GenPlant {
    GenPlant::new(
        Mat::from_element(1, 1, a),
        Mat::from_row_slice(1, 2, &[1.0, 0.0]),
        Mat::from_element(1, 1, 1.0),
        Mat::from_row_slice(2, 1, &[1.0, 0.0]),
        Mat::from_element(1, 1, 1.0),
        Mat::zeros(2, 2),
        Mat::from_row_slice(2, 1, &[0.0, 1.0]),
        Mat::from_row_slice(1, 2, &[0.0, 1.0]),
        None,
    )
    .unwrap()
}

/// gamma_opt of [`scalar`] by hand. Both Riccati equations read `2 a X - s X^2 + 1 = 0`,
/// `s = 1 - g^-2`, whose stabilising root (`a - s X < 0`) is `X(g) = (a + sqrt(a^2 + s)) / s`
/// (`1 / (2 |a|)` at `s = 0`), real for `s >= -a^2`; `g` is feasible when `X >= 0` and the coupling
/// condition `rho(X Y) = X^2 < g^2` holds, i.e. `X(g) < g`. For `a = 0`: `1 / sqrt(1 - g^-2) = g`,
/// so `gamma_opt = sqrt(2)`; for `a = -1` it is `sqrt(3) - 1` (then `s = -sqrt(3)/2` and
/// `X = (sqrt(3) - 1)` solve `X = g`). Solved here by scalar bisection, independently of the matrix
/// code.
fn scalar_gamma_by_hand(a: f64) -> f64 {
    let feasible = |g: f64| {
        let s = 1.0 - g.powi(-2);
        if a * a + s < 0.0 {
            return false;
        }
        let x = if s == 0.0 {
            -1.0 / (2.0 * a)
        } else {
            (a + (a * a + s).sqrt()) / s
        };
        x >= 0.0 && x < g
    };
    let (mut lo, mut hi) = (1e-6, 1e3);
    for _ in 0..200 {
        let mid = 0.5 * (lo + hi);
        if feasible(mid) {
            hi = mid;
        } else {
            lo = mid;
        }
    }
    hi
}

#[test]
fn scalar_plant_matches_the_hand_solution() {
    assert!((scalar_gamma_by_hand(0.0) - 2f64.sqrt()).abs() < 1e-12);
    assert!((scalar_gamma_by_hand(-1.0) - (3f64.sqrt() - 1.0)).abs() < 1e-12);
    for a in [-1.0, 0.0, 1.0] {
        let r = hinf_full_order(&scalar(a), &FullOptions::default()).unwrap();
        let want = scalar_gamma_by_hand(a);
        assert!(
            (r.gamma / want - 1.0).abs() < 2e-5,
            "a = {a}: gamma {} (bracket from {}), by hand {want}",
            r.gamma,
            r.gamma_infeasible
        );
        assert!(r.gamma_infeasible <= want && want <= r.gamma * (1.0 + 1e-9));
    }
}

#[test]
fn fixed_order_optimiser_at_full_order_meets_the_bound_from_above() {
    // An independent method: the nonsmooth BFGS over first-order controllers (the plant's order)
    // can approach gamma_opt but never pass it.
    for a in [0.0, 1.0] {
        let p = scalar(a);
        let full = hinf_full_order(&p, &FullOptions::default()).unwrap();
        let opts = Options {
            order: 1,
            feedthrough: true,
            random_starts: 4,
            seed: 3,
            max_iterations: 2000,
            ..Options::default()
        };
        let chs = [Channel {
            name: "scalar".into(),
            plant: p,
            scale: 1.0,
        }];
        let s = synthesize(&chs, &[], &opts).unwrap();
        assert!(
            s.f >= full.gamma_infeasible,
            "a = {a}: fixed order {} below the full-order bound {}",
            s.f,
            full.gamma_infeasible
        );
        assert!(
            s.f <= full.gamma * 1.01,
            "a = {a}: fixed order {} far above the full-order optimum {}",
            s.f,
            full.gamma
        );
    }
}

#[test]
fn compleib_bounds_lie_below_the_published_static_values_and_converge() {
    // HIFOO's order-0 levels (COMPleib known answers): a full-order controller can only do better.
    for (name, p, published) in [("AC15", ac15(), 15.2919), ("HE4", he4(), 22.8382)] {
        let at = |eps: f64| {
            hinf_full_order(
                &p,
                &FullOptions {
                    epsilon: eps,
                    ..FullOptions::default()
                },
            )
            .unwrap()
            .gamma
        };
        let (g2, g3, g4) = (at(1e-2), at(1e-3), at(1e-4));
        eprintln!("{name}: gamma_full(eps) = {g2} (1e-2), {g3} (1e-3), {g4} (1e-4)");
        // Regularisation only adds to the closed loop: gamma falls as eps falls.
        assert!(
            g2 >= g3 * (1.0 - 1e-4) && g3 >= g4 * (1.0 - 1e-4),
            "{name}: {g2} {g3} {g4}"
        );
        // AC15: 14.863 against 15.292 static. HE4: 22.8383 at eps = 1e-4, the static value to its
        // published digits: no controller of any order does better there (the level is set by
        // a part of T_zw that the loop cannot reach), which also confirms the order-0 test's 22.8382.
        assert!(
            g4 < published * (1.0 + 1e-5),
            "{name}: full order {g4} above the static {published}"
        );
        // ... and converges: the last decade moves it by under 1 %.
        assert!(g3 / g4 - 1.0 < 1e-2, "{name}: {g3} vs {g4}");
    }
}

#[test]
fn singular_and_unsupported_plants_are_named() {
    // AC15 has D21 = 0: singular without regularisation.
    let e = hinf_full_order(&ac15(), &FullOptions::default()).unwrap_err();
    assert!(
        matches!(&e, HinfError::BadProblem(m) if m.contains("D21 D21^T")),
        "{e}"
    );
    let mut p = scalar(0.0);
    p.d11[(0, 0)] = 0.5;
    let e = hinf_full_order(&p, &FullOptions::default()).unwrap_err();
    assert!(
        matches!(&e, HinfError::BadProblem(m) if m.contains("D11")),
        "{e}"
    );
    let e = hinf_full_order(
        &scalar(0.0),
        &FullOptions {
            epsilon: -1.0,
            ..FullOptions::default()
        },
    )
    .unwrap_err();
    assert!(e.to_string().contains("epsilon"), "{e}");
    // Regularisation keeps the original channel as the leading block.
    let r = regularise(&scalar(0.0), 0.1);
    assert_eq!((r.b1.ncols(), r.c1.nrows()), (2 + 1 + 1, 2 + 1 + 1));
    assert_eq!(r.d12[(3, 0)], 0.1);
}
