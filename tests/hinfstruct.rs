//! Known-answer tests of the structured H-infinity synthesis (`synth::hinfstruct`): COMPleib AC15
//! and HE4 at order 0 (F. Leibfritz, COMPleib 1.1, 2005; values from
//! `shared/benchmarks/compleib-known-answers.md`: HIFOO 15.2919 / 22.8382, hinfstruct 15.2 / 22.8),
//! gradients against central finite differences, final norms against a dense frequency grid.

mod common;

use common::compleib::{ac15, he4};
use gustsweep::lti::Mat;
use gustsweep::rng::SplitMix;
use gustsweep::synth::hinfstruct::{
    abscissa_and_gradient, closed_loop, objective_and_gradient, random_controller, synthesize,
    Channel, Controller, GenPlant, Options,
};

fn channel(p: GenPlant) -> Vec<Channel> {
    vec![Channel {
        name: "w->z".into(),
        plant: p,
        scale: 1.0,
    }]
}

/// Largest singular value of the closed loop on a dense log grid (and at 0).
fn grid_peak(p: &GenPlant, k: &Controller) -> f64 {
    let cl = closed_loop(p, k).unwrap();
    let mut w: Vec<f64> = (0..4000)
        .map(|i| 10f64.powf(-4.0 + 8.0 * i as f64 / 3999.0))
        .collect();
    w.push(0.0);
    cl.freqresp(&w)
        .iter()
        .map(|g| g.clone().svd(false, false).singular_values.max())
        .fold(0.0, f64::max)
}

fn check_against_grid(p: &GenPlant, k: &Controller, gamma: f64) {
    let g = grid_peak(p, k);
    assert!(
        g <= gamma * (1.0 + 1e-7),
        "grid {g} above the reported norm {gamma}"
    );
    assert!(
        g >= gamma * (1.0 - 2e-3),
        "grid {g} far below the reported norm {gamma}"
    );
}

#[test]
fn ac15_order_0_reaches_the_published_value() {
    let opts = Options {
        order: 0,
        feedthrough: true,
        random_starts: 6,
        seed: 7,
        ..Options::default()
    };
    let s = synthesize(&channel(ac15()), &[], &opts).unwrap();
    // HIFOO 15.2919 (COMPleib known answers); a good optimiser reaches 15.30 or lower.
    assert!(s.f <= 15.30, "AC15 gamma {}", s.f);
    assert!(
        s.f >= 15.0,
        "AC15 gamma {} below every published local minimum",
        s.f
    );
    check_against_grid(&ac15(), &s.controller, s.f);
}

#[test]
fn he4_order_0_reaches_the_published_value() {
    let opts = Options {
        order: 0,
        feedthrough: true,
        random_starts: 3,
        seed: 1,
        max_iterations: 3000,
        ..Options::default()
    };
    let s = synthesize(&channel(he4()), &[], &opts).unwrap();
    // HIFOO 22.8382 (COMPleib known answers), to within 1e-3.
    assert!((s.f - 22.8382).abs() <= 1e-3 * 22.8382, "HE4 gamma {}", s.f);
    check_against_grid(&he4(), &s.controller, s.f);
}

/// Central differences of the objective along each parameter.
fn fd_check(chs: &[Channel], k: &Controller, opts: &Options) -> (f64, f64) {
    let (f0, g) = objective_and_gradient(chs, k, opts).unwrap();
    let p = gustsweep::synth::hinfstruct::pack_controller(k, opts.feedthrough);
    let mut worst: f64 = 0.0;
    let gn = g.iter().map(|v| v * v).sum::<f64>().sqrt();
    for i in 0..p.len() {
        let h = 1e-6 * (1.0 + p[i].abs());
        let mut pp = p.clone();
        pp[i] += h;
        let kp = gustsweep::synth::hinfstruct::unpack_controller(
            &pp,
            k.order(),
            k.b.ncols(),
            k.c.nrows(),
            opts.feedthrough,
        );
        pp[i] -= 2.0 * h;
        let km = gustsweep::synth::hinfstruct::unpack_controller(
            &pp,
            k.order(),
            k.b.ncols(),
            k.c.nrows(),
            opts.feedthrough,
        );
        let fp = objective_and_gradient(chs, &kp, opts).unwrap().0;
        let fm = objective_and_gradient(chs, &km, opts).unwrap().0;
        let fd = (fp - fm) / (2.0 * h);
        worst = worst.max((fd - g[i]).abs() / gn);
    }
    (f0, worst)
}

/// SISO plant `1 / (s + 1)` with static gain: `T = 1/(s + 1 - k)` peaks at w = 0.
#[test]
fn gradient_matches_finite_differences_at_a_dc_peak() {
    let p = GenPlant::new(
        Mat::from_element(1, 1, -1.0),
        Mat::from_element(1, 1, 1.0),
        Mat::from_element(1, 1, 1.0),
        Mat::from_element(1, 1, 1.0),
        Mat::from_element(1, 1, 1.0),
        Mat::zeros(1, 1),
        Mat::zeros(1, 1),
        Mat::zeros(1, 1),
        None,
    )
    .unwrap();
    let opts = Options::default();
    let k = Controller {
        a: Mat::zeros(0, 0),
        b: Mat::zeros(0, 1),
        c: Mat::zeros(1, 0),
        d: Mat::from_element(1, 1, -0.5),
    };
    let chs = channel(p);
    let (f, g) = objective_and_gradient(&chs, &k, &opts).unwrap();
    // ||1/(s + 1.5)|| = 1/1.5 at w = 0; d/dk (1/(1 - k)) = 1/(1 - k)^2.
    assert!((f - 1.0 / 1.5).abs() < 1e-9, "{f}");
    assert!((g[0] - 1.0 / 2.25).abs() < 1e-7, "{g:?}");
    let (_, worst) = fd_check(&chs, &k, &opts);
    assert!(worst < 1e-6, "relative gradient error {worst}");
}

#[test]
fn gradient_matches_finite_differences_at_a_resonant_peak() {
    // AC15 with a dynamic order-2 controller: the peak is at w > 0 for this seeded controller.
    let mut rng = SplitMix(11);
    let opts = Options {
        order: 2,
        feedthrough: true,
        ..Options::default()
    };
    let chs = channel(ac15());
    // Find a seeded stabilising controller with its peak at w > 0.
    let mut tried = 0;
    loop {
        tried += 1;
        assert!(tried < 200, "no stabilising seeded controller found");
        let k = random_controller(2, 3, 2, true, &mut rng, 1.0);
        let (f, _) = objective_and_gradient(&chs, &k, &opts).unwrap();
        if !f.is_finite() {
            continue;
        }
        let cl = closed_loop(&ac15(), &k).unwrap();
        let h = gustsweep::lti::norms::hinf_norm(&cl, 1e-10).unwrap();
        if h.omega_rad_s < 1e-3 || !h.omega_rad_s.is_finite() {
            continue;
        }
        let (_, worst) = fd_check(&chs, &k, &opts);
        assert!(
            worst < 1e-6,
            "relative gradient error {worst} at w = {}",
            h.omega_rad_s
        );
        break;
    }
}

#[test]
fn abscissa_gradient_matches_finite_differences() {
    let chs = channel(he4());
    let opts = Options::default();
    let mut rng = SplitMix(5);
    let k = random_controller(0, 6, 4, true, &mut rng, 0.3);
    let (a0, g) = abscissa_and_gradient(&chs, &k, &opts).unwrap();
    let p = gustsweep::synth::hinfstruct::pack_controller(&k, true);
    let gn = g.iter().map(|v| v * v).sum::<f64>().sqrt();
    for i in 0..p.len() {
        let h = 1e-7;
        let mut pp = p.clone();
        pp[i] += h;
        let kp = gustsweep::synth::hinfstruct::unpack_controller(&pp, 0, 6, 4, true);
        pp[i] -= 2.0 * h;
        let km = gustsweep::synth::hinfstruct::unpack_controller(&pp, 0, 6, 4, true);
        let fd = (abscissa_and_gradient(&chs, &kp, &opts).unwrap().0
            - abscissa_and_gradient(&chs, &km, &opts).unwrap().0)
            / (2.0 * h);
        assert!(
            (fd - g[i]).abs() <= 1e-5 * gn.max(1.0),
            "param {i}: fd {fd} vs {} (abscissa {a0})",
            g[i]
        );
    }
}

#[test]
fn bad_plants_are_named() {
    let e = GenPlant::new(
        Mat::zeros(2, 2),
        Mat::zeros(3, 1),
        Mat::zeros(2, 1),
        Mat::zeros(1, 2),
        Mat::zeros(1, 2),
        Mat::zeros(1, 1),
        Mat::zeros(1, 1),
        Mat::zeros(1, 1),
        None,
    )
    .unwrap_err();
    assert!(e.to_string().contains("b1 must be 2x1"), "{e}");
    let e = GenPlant::new(
        Mat::from_element(1, 1, f64::NAN),
        Mat::zeros(1, 1),
        Mat::zeros(1, 1),
        Mat::zeros(1, 1),
        Mat::zeros(1, 1),
        Mat::zeros(1, 1),
        Mat::zeros(1, 1),
        Mat::zeros(1, 1),
        None,
    )
    .unwrap_err();
    assert!(e.to_string().contains("non-finite"), "{e}");
    // An unstabilisable plant: x' = x + w, u does not reach x.
    let p = GenPlant::new(
        Mat::from_element(1, 1, 1.0),
        Mat::from_element(1, 1, 1.0),
        Mat::zeros(1, 1),
        Mat::from_element(1, 1, 1.0),
        Mat::from_element(1, 1, 1.0),
        Mat::zeros(1, 1),
        Mat::zeros(1, 1),
        Mat::zeros(1, 1),
        None,
    )
    .unwrap();
    let opts = Options {
        random_starts: 2,
        max_stab_iterations: 30,
        ..Options::default()
    };
    let e = synthesize(&channel(p), &[], &opts).unwrap_err();
    assert!(e.to_string().contains("no stabilising controller"), "{e}");
}

#[test]
fn fallback_norm_equals_the_plain_norm_where_both_work() {
    let mut rng = SplitMix(21);
    let k = random_controller(2, 3, 2, true, &mut rng, 0.05);
    let cl = closed_loop(&ac15(), &k).unwrap();
    if let Ok(h) = gustsweep::lti::norms::hinf_norm(&cl, 1e-10) {
        let g = gustsweep::lti::norms::hinf_norm_fallback(&cl, 1e-10).unwrap();
        assert_eq!(h.value, g.value);
        assert_eq!(h.omega_rad_s, g.omega_rad_s);
    }
}

#[test]
fn damping_gradient_matches_finite_differences() {
    use gustsweep::synth::hinfstruct::DampingConstraint;
    // The norm channel scaled down so that the damping objective is the active one.
    let mut chs = channel(ac15());
    chs[0].scale = 1e-9;
    let opts = Options {
        order: 2,
        feedthrough: true,
        damping: Some(DampingConstraint {
            min_ratio: 0.9,
            omega_min_rad_s: 0.0,
            omega_max_rad_s: 1e3,
            channels: vec![],
            power: 4.0,
        }),
        ..Options::default()
    };
    let mut rng = SplitMix(17);
    for _ in 0..200 {
        let k = random_controller(2, 3, 2, true, &mut rng, 1.0);
        let (f, _) = objective_and_gradient(&chs, &k, &opts).unwrap();
        if !(f.is_finite() && f > 1e-3) {
            continue;
        }
        let (_, worst) = fd_check(&chs, &k, &opts);
        assert!(worst < 1e-5, "relative gradient error {worst} (f {f})");
        return;
    }
    panic!("no seeded controller with an oscillatory closed-loop pole");
}
