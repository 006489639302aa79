//! The multi-start driver: seeded random starts, one start's stabilisation and optimisation phases
//! (module header, "Optimiser"), [`synthesize`] over all starts, and the objective and abscissa
//! with their gradients at a given controller (tests and diagnostics).

use super::bfgs::Bfgs;
use super::gradient::{damping_grad, Eval, Problem, STABILITY_MARGIN};
use super::plant::{Channel, Controller};
use super::{HinfError, Options, Stop};
use crate::lti::Mat;
use crate::rng::SplitMix;
use std::time::{Duration, Instant};

/// Result of one start.
#[derive(Clone, Debug)]
pub struct StartResult {
    /// Final objective (inf when not stabilised).
    pub f: f64,
    /// Iterations of both phases.
    pub iterations: usize,
    /// Why it stopped.
    pub stop: Stop,
    /// Final controller.
    pub controller: Controller,
}

/// Result of [`synthesize`].
#[derive(Clone, Debug)]
pub struct Synthesis {
    /// Best objective `max_l scale_l ||T_l||inf`.
    pub f: f64,
    /// Per channel `||T_l||inf` (unscaled) at the best controller.
    pub norms: Vec<f64>,
    /// Per channel peak frequency [rad/s].
    pub peak_omega_rad_s: Vec<f64>,
    /// The damping objective at the best controller, if one was given.
    pub damping_value: Option<f64>,
    /// Best controller.
    pub controller: Controller,
    /// Every start, in order (initial controllers, then random).
    pub starts: Vec<StartResult>,
    /// Wall time.
    pub elapsed: Duration,
}

/// A seeded random start: `A_K` stable (−(1 + |N(0,1)|) on the diagonal plus a small random part),
/// `B_K`, `C_K`, `D_K` ~ N(0, 1) times `scale`.
pub fn random_controller(
    order: usize,
    ny: usize,
    nu: usize,
    feedthrough: bool,
    rng: &mut SplitMix,
    scale: f64,
) -> Controller {
    let mut a = rng.matrix(order, order) * 0.3;
    for i in 0..order {
        a[(i, i)] -= 1.0 + rng.normal().abs();
    }
    let b = rng.matrix(order, ny) * scale;
    let c = rng.matrix(nu, order) * scale;
    let d = if feedthrough {
        rng.matrix(nu, ny) * scale
    } else {
        Mat::zeros(nu, ny)
    };
    Controller { a, b, c, d }
}

/// Runs one start: stabilisation if needed, then BFGS on the objective.
fn run_start(pb: &Problem, opts: &Options, start: &Controller, deadline: Instant) -> StartResult {
    let mut x = pb.layout.pack(start);
    let mut iterations = 0;
    let ab = pb.abscissa(&x);
    if ab.f >= STABILITY_MARGIN {
        // Stabilisation phase: minimise the spectral abscissa until below -1e-3 * (1 + |.|).
        let fun = |p: &[f64]| pb.abscissa(p);
        let bf = Bfgs {
            fun: &fun,
            max_iter: opts.max_stab_iterations,
            grad_tol: 1e-12,
            deadline,
        };
        let target = -1e-4;
        let out = bf.run(x, target);
        iterations += out.iterations;
        x = out.x;
        if out.f >= STABILITY_MARGIN {
            return StartResult {
                f: f64::INFINITY,
                iterations,
                stop: Stop::Unstabilised,
                controller: pb.layout.unpack(&x),
            };
        }
    }
    let fun = |p: &[f64]| pb.objective(p);
    let bf = Bfgs {
        fun: &fun,
        max_iter: opts.max_iterations,
        grad_tol: opts.grad_tol,
        deadline,
    };
    let out = bf.run(x, f64::NEG_INFINITY);
    iterations += out.iterations;
    StartResult {
        f: out.f,
        iterations,
        stop: out.stop,
        controller: pb.layout.unpack(&out.x),
    }
}

/// Structured H-infinity synthesis: minimises `max_l scale_l ||T_l(K)||inf` over controllers of
/// `opts.order` states, from the `initial` controllers and `opts.random_starts` seeded random
/// starts; returns the best. Deterministic for given inputs (starts run in parallel over
/// `opts.threads` threads but each is independent and the best is chosen in start order).
pub fn synthesize(
    channels: &[Channel],
    initial: &[Controller],
    opts: &Options,
) -> Result<Synthesis, HinfError> {
    let t0 = Instant::now();
    let pb = Problem::new(channels, opts)?;
    let l = pb.layout;
    for (i, c) in initial.iter().enumerate() {
        if c.a.shape() != (l.k, l.k)
            || c.b.shape() != (l.k, l.ny)
            || c.c.shape() != (l.nu, l.k)
            || c.d.shape() != (l.nu, l.ny)
        {
            return Err(HinfError::BadProblem(format!(
                "initial controller {i} does not have order {} with {} inputs and {} outputs",
                l.k, l.ny, l.nu
            )));
        }
    }
    let mut starts: Vec<Controller> = initial.to_vec();
    let mut rng = SplitMix(opts.seed);
    for _ in 0..opts.random_starts {
        starts.push(random_controller(l.k, l.ny, l.nu, l.feed, &mut rng, 0.1));
    }
    if starts.is_empty() {
        return Err(HinfError::BadProblem(
            "no starts: give --starts of at least 1".into(),
        ));
    }
    let deadline = t0 + opts.time_limit;
    let results: Vec<StartResult> = if opts.threads > 1 {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(opts.threads)
            .build()
            .map_err(|e| HinfError::BadProblem(format!("thread pool: {e}")))?;
        use rayon::prelude::*;
        pool.install(|| {
            starts
                .par_iter()
                .map(|s| run_start(&pb, opts, s, deadline))
                .collect()
        })
    } else {
        starts
            .iter()
            .map(|s| run_start(&pb, opts, s, deadline))
            .collect()
    };
    let best = results
        .iter()
        .enumerate()
        .filter(|(_, r)| r.f.is_finite())
        .fold(None::<(usize, f64)>, |acc, (i, r)| match acc {
            Some((_, fb)) if fb <= r.f => acc,
            _ => Some((i, r.f)),
        });
    let Some((ib, fb)) = best else {
        return Err(HinfError::NotStabilisable(format!(
            "none of {} starts reached a stable closed loop{}",
            results.len(),
            if opts.stable_controller {
                " with a stable controller"
            } else {
                ""
            }
        )));
    };
    let controller = results[ib].controller.clone();
    let (norms, peak_omega_rad_s) = pb
        .norms(&controller)
        .ok_or_else(|| HinfError::NotStabilisable("the best controller's norms failed".into()))?;
    let damping_value = pb.damping.as_ref().map(|dc| {
        let kt = pb.layout.static_gain(&controller);
        pb.augs
            .iter()
            .enumerate()
            .filter(|(l, _)| dc.channels.is_empty() || dc.channels.contains(l))
            .filter_map(|(_, aug)| {
                damping_grad(&aug.closed_loop(&kt).0, &aug.b2, &aug.c2, dc).map(|v| v.0)
            })
            .fold(0.0, f64::max)
    });
    Ok(Synthesis {
        f: fb,
        norms,
        peak_omega_rad_s,
        damping_value,
        controller,
        starts: results,
        elapsed: t0.elapsed(),
    })
}

/// Objective value and gradient of one channel set at a controller (for tests and diagnostics):
/// `(f, grad)` in the parameter order `A_K, B_K, C_K, D_K` (row-major each; `D_K` only with
/// feedthrough).
pub fn objective_and_gradient(
    channels: &[Channel],
    ctl: &Controller,
    opts: &Options,
) -> Result<(f64, Vec<f64>), HinfError> {
    evaluate_at(channels, ctl, opts, Problem::objective)
}

/// Spectral abscissa of the closed loops (and of A_K if required) with its gradient, in the
/// parameter order of [`objective_and_gradient`].
pub fn abscissa_and_gradient(
    channels: &[Channel],
    ctl: &Controller,
    opts: &Options,
) -> Result<(f64, Vec<f64>), HinfError> {
    evaluate_at(channels, ctl, opts, Problem::abscissa)
}

/// `(f, grad)` of one of the problem's functions at a controller.
fn evaluate_at(
    channels: &[Channel],
    ctl: &Controller,
    opts: &Options,
    function: fn(&Problem, &[f64]) -> Eval,
) -> Result<(f64, Vec<f64>), HinfError> {
    let pb = Problem::new(channels, opts)?;
    let e = function(&pb, &pb.layout.pack(ctl));
    Ok((e.f, e.g))
}
