//! The optimiser (module header, "Optimiser"): nonsmooth BFGS on the inverse Hessian with a
//! weak-Wolfe line search (Lewis and Overton 2013), and its stopping test, the smallest vector in the
//! convex hull of recent nearby gradients (projection onto the simplex: Held, Wolfe and Crowder 1974).

use super::gradient::Eval;
use super::Stop;
use crate::lti::Mat;
use std::time::Instant;

fn dot(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| x * y).sum()
}

fn norm2(a: &[f64]) -> f64 {
    dot(a, a).sqrt()
}

/// Smallest-norm vector in the convex hull of the columns `gs` (projected gradient on the simplex).
fn min_norm_in_hull(gs: &[Vec<f64>]) -> f64 {
    let m = gs.len();
    if m == 0 {
        return f64::INFINITY;
    }
    let q = Mat::from_fn(m, m, |i, j| dot(&gs[i], &gs[j]));
    let lmax = (0..m)
        .map(|i| q.row(i).iter().map(|v| v.abs()).sum::<f64>())
        .fold(0.0, f64::max);
    if lmax == 0.0 {
        return 0.0;
    }
    let mut lam = vec![1.0 / m as f64; m];
    for _ in 0..500 {
        let grad: Vec<f64> = (0..m)
            .map(|i| (0..m).map(|j| q[(i, j)] * lam[j]).sum())
            .collect();
        let y: Vec<f64> = lam.iter().zip(&grad).map(|(l, g)| l - g / lmax).collect();
        lam = project_simplex(&y);
    }
    let v: f64 = (0..m)
        .map(|i| (0..m).map(|j| lam[i] * q[(i, j)] * lam[j]).sum::<f64>())
        .sum();
    v.max(0.0).sqrt()
}

/// Euclidean projection onto the probability simplex (Held, Wolfe and Crowder 1974).
fn project_simplex(y: &[f64]) -> Vec<f64> {
    let mut u = y.to_vec();
    u.sort_by(|a, b| b.partial_cmp(a).unwrap_or(std::cmp::Ordering::Equal));
    let mut css = 0.0;
    let mut theta = 0.0;
    for (i, ui) in u.iter().enumerate() {
        css += ui;
        let t = (css - 1.0) / (i + 1) as f64;
        if ui - t > 0.0 {
            theta = t;
        }
    }
    y.iter().map(|v| (v - theta).max(0.0)).collect()
}

/// Nonsmooth BFGS with weak-Wolfe line search on `fun`, from `x0`; stops when `target(f)` is met.
pub(super) struct Bfgs<'a> {
    pub(super) fun: &'a dyn Fn(&[f64]) -> Eval,
    pub(super) max_iter: usize,
    pub(super) grad_tol: f64,
    pub(super) deadline: Instant,
}

pub(super) struct BfgsOut {
    pub(super) x: Vec<f64>,
    pub(super) f: f64,
    pub(super) iterations: usize,
    pub(super) stop: Stop,
}

impl Bfgs<'_> {
    pub(super) fn run(&self, x0: Vec<f64>, stop_below: f64) -> BfgsOut {
        let n = x0.len();
        let mut x = x0;
        let e = (self.fun)(&x);
        let (mut f, mut g) = (e.f, e.g);
        let mut h = Mat::identity(n, n);
        let mut first = true;
        let mut hist: Vec<(Vec<f64>, Vec<f64>)> = Vec::new();
        let mut best_f = f;
        let mut since_best = 0;
        for it in 0..self.max_iter {
            if f < stop_below {
                return BfgsOut {
                    x,
                    f,
                    iterations: it,
                    stop: Stop::Gradient,
                };
            }
            if Instant::now() > self.deadline {
                return BfgsOut {
                    x,
                    f,
                    iterations: it,
                    stop: Stop::Time,
                };
            }
            let gn = norm2(&g);
            if !gn.is_finite() || gn == 0.0 {
                return BfgsOut {
                    x,
                    f,
                    iterations: it,
                    stop: Stop::Gradient,
                };
            }
            let hg = &h * nalgebra::DVector::from_column_slice(&g);
            let d: Vec<f64> = hg.iter().map(|v| -v).collect();
            let mut gtd = dot(&g, &d);
            let d = if gtd >= 0.0 {
                // Not a descent direction (H lost positive definiteness numerically): restart.
                h = Mat::identity(n, n);
                first = true;
                gtd = -dot(&g, &g);
                g.iter().map(|v| -v).collect()
            } else {
                d
            };
            let (found, lo) = self.line_search(&x, &d, f, gtd);
            let Some((xn, en)) = found else {
                // Accept a decrease without curvature, as HANSO does, or stop.
                if lo > 0.0 {
                    let xt: Vec<f64> = x.iter().zip(&d).map(|(a, b)| a + lo * b).collect();
                    let et = (self.fun)(&xt);
                    if et.f < f {
                        x = xt;
                        f = et.f;
                        g = et.g;
                        continue;
                    }
                }
                if !first {
                    // Restart from a steepest-descent step before giving up (the Hessian
                    // approximation may have become useless across a kink).
                    h = Mat::identity(n, n);
                    first = true;
                    continue;
                }
                return BfgsOut {
                    x,
                    f,
                    iterations: it,
                    stop: Stop::LineSearch,
                };
            };
            update_inverse_hessian(&mut h, &mut first, &xn, &x, &en.g, &g);
            x = xn;
            f = en.f;
            g = en.g;
            if self.hull_gradient_small(&mut hist, &x, &g, f) {
                return BfgsOut {
                    x,
                    f,
                    iterations: it + 1,
                    stop: Stop::Gradient,
                };
            }
            if f < best_f * (1.0 - 1e-9) - 1e-300 {
                best_f = f;
                since_best = 0;
            } else {
                since_best += 1;
                if since_best > 40 {
                    return BfgsOut {
                        x,
                        f,
                        iterations: it + 1,
                        stop: Stop::Stagnation,
                    };
                }
            }
        }
        BfgsOut {
            x,
            f,
            iterations: self.max_iter,
            stop: Stop::Iterations,
        }
    }

    /// Weak-Wolfe line search along `d` from `x` (value `f`, slope `gtd`), `c1 = 0`, `c2 = 0.5`:
    /// the accepted point with its evaluation, if any, and the last lower bracket `lo`.
    fn line_search(
        &self,
        x: &[f64],
        d: &[f64],
        f: f64,
        gtd: f64,
    ) -> (Option<(Vec<f64>, Eval)>, f64) {
        // Weak-Wolfe line search, c1 = 0, c2 = 0.5.
        let (mut lo, mut hi, mut t) = (0.0f64, f64::INFINITY, 1.0f64);
        let mut found = None;
        for _ in 0..60 {
            let xt: Vec<f64> = x.iter().zip(d).map(|(a, b)| a + t * b).collect();
            let et = (self.fun)(&xt);
            // A NaN or +inf trial value (unstable closed loop) counts as no decrease.
            let decreased = et.f < f;
            if !decreased {
                hi = t;
            } else if dot(&et.g, d) < 0.5 * gtd {
                lo = t;
            } else {
                found = Some((xt, et));
                break;
            }
            t = if hi.is_finite() {
                0.5 * (lo + hi)
            } else {
                2.0 * lo
            };
            if hi.is_finite() && hi - lo < 1e-14 * (1.0 + lo) {
                break;
            }
            if t > 1e12 {
                break;
            }
        }
        (found, lo)
    }

    /// Records the iterate `(x, g)` in the history (the last 20) and tests the convex-hull
    /// gradient of the nearby recent iterates against the tolerance (relative to `max(1, |f|)`).
    fn hull_gradient_small(
        &self,
        hist: &mut Vec<(Vec<f64>, Vec<f64>)>,
        x: &[f64],
        g: &[f64],
        f: f64,
    ) -> bool {
        // Convex-hull gradient of the nearby recent iterates.
        hist.push((x.to_vec(), g.to_vec()));
        if hist.len() > 20 {
            hist.remove(0);
        }
        let xn2 = norm2(x).max(1.0);
        let near: Vec<Vec<f64>> = hist
            .iter()
            .filter(|(xi, _)| {
                norm2(&xi.iter().zip(x).map(|(a, b)| a - b).collect::<Vec<_>>()) <= 1e-4 * xn2
            })
            .map(|(_, gi)| gi.clone())
            .collect();
        near.len() >= 2 && min_norm_in_hull(&near) <= self.grad_tol * f.abs().max(1.0)
    }
}

/// BFGS update of the inverse Hessian `h` with the step from `x` to `xn` and the gradient change
/// from `g` to `gn`, only when `s^T y > 0`; the first update scales `h` to `s^T y / y^T y` first.
fn update_inverse_hessian(
    h: &mut Mat,
    first: &mut bool,
    xn: &[f64],
    x: &[f64],
    gn: &[f64],
    g: &[f64],
) {
    let n = h.nrows();
    let s: Vec<f64> = xn.iter().zip(x).map(|(a, b)| a - b).collect();
    let y: Vec<f64> = gn.iter().zip(g).map(|(a, b)| a - b).collect();
    let sty = dot(&s, &y);
    if sty > 0.0 {
        if *first {
            let scale = sty / dot(&y, &y);
            *h = Mat::identity(n, n) * scale;
            *first = false;
        }
        let rho = 1.0 / sty;
        let sv = nalgebra::DVector::from_column_slice(&s);
        let yv = nalgebra::DVector::from_column_slice(&y);
        let hy = &*h * &yv;
        let yhy = yv.dot(&hy);
        // H+ = H - rho (s (Hy)^T + (Hy) s^T) + (rho^2 y^T H y + rho) s s^T
        *h -= (&sv * hy.transpose() + &hy * sv.transpose()) * rho;
        *h += (&sv * sv.transpose()) * (rho * rho * yhy + rho);
    }
}
