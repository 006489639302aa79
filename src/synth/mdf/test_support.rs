//! Test fixtures shared by the unit tests of the stages: a synthetic flexible family and its
//! signals and options.

use super::{MdfOptions, MdfSignals};
use crate::lti::{Continuous, Mat, StateSpace};

pub(super) fn signals() -> MdfSignals {
    MdfSignals {
        measured: ["pos", "vel", "acc_l", "acc_r", "vane"]
            .iter()
            .map(|s| s.to_string())
            .collect(),
        commands: vec!["u_a".into(), "u_b".into()],
        disturbance: "w".into(),
    }
}

/// A 2-mode flexible system with a gust lag state: modal frequencies `f * (6, 25)` rad/s,
/// damping 5 % and 3 %; the gust drives both modes through a first-order lag (10 1/s) and feeds
/// the `vane` output directly with gain `vane_ft` (per m/s); `acc_l` and `acc_r` are the same
/// acceleration (the symmetric-model rank deficiency). `zero` passes the gust through the
/// non-minimum-phase prefilter `(s - 1)/(s + 2)` (state `x5' = -2 x5 + w`, `w_eff = w - 3 x5`) before
/// it reaches anything, so every output's gust transfer has the factor (s - 1): an unstable
/// invariant zero of the gust channel at s = +1 exactly.
pub(super) fn flexible(f: f64, vane_ft: f64, zero: bool) -> StateSpace<Continuous> {
    let (w1, w2) = (6.0 * f, 25.0 * f);
    let (z1, z2) = (0.05, 0.03);
    let n = if zero { 6 } else { 5 };
    let mut a = Mat::zeros(n, n);
    a[(0, 1)] = 1.0;
    a[(1, 0)] = -w1 * w1;
    a[(1, 1)] = -2.0 * z1 * w1;
    a[(2, 3)] = 1.0;
    a[(3, 2)] = -w2 * w2;
    a[(3, 3)] = -2.0 * z2 * w2;
    a[(4, 4)] = -10.0;
    a[(1, 4)] = 3.0;
    a[(3, 4)] = -1.5;
    let mut b = Mat::zeros(n, 3);
    b[(1, 0)] = 1.0;
    b[(3, 0)] = 0.4;
    b[(1, 1)] = -0.3;
    b[(3, 1)] = 1.2;
    b[(4, 2)] = 10.0;
    let mut c = Mat::zeros(5, n);
    let mut d = Mat::zeros(5, 3);
    c[(0, 0)] = 1.0;
    c[(0, 2)] = 1.0;
    c[(1, 1)] = 1.0;
    c[(1, 3)] = -0.5;
    for r in [2, 3] {
        for k in 0..n {
            c[(r, k)] = a[(1, k)] + 0.2 * a[(3, k)];
        }
        for k in 0..3 {
            d[(r, k)] = b[(1, k)] + 0.2 * b[(3, k)];
        }
    }
    c[(4, 1)] = 0.3;
    c[(4, 2)] = 0.1;
    d[(4, 2)] = vane_ft;
    if zero {
        a[(5, 5)] = -2.0;
        b[(5, 2)] = 1.0;
        a[(4, 5)] = -3.0 * b[(4, 2)];
        c[(4, 5)] = -3.0 * vane_ft;
    }
    StateSpace::with_names(
        a,
        b,
        c,
        d,
        Continuous,
        &["u_a", "u_b", "w"],
        &["pos", "vel", "acc_l", "acc_r", "vane"],
    )
    .unwrap()
}

pub(super) fn opts() -> MdfOptions {
    MdfOptions {
        signals: signals(),
        grid_points: 200,
        ..MdfOptions::default()
    }
}
