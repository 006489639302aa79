//! Frequency response, poles, DC gain and stability.
//!
//! The frequency response `G(s) = C (s I - A)^-1 B + D` on many frequencies follows A. J. Laub,
//! "Efficient multivariable frequency response computations", IEEE Trans. Autom. Control
//! 26(2):407–408, 1981: `A` is balanced once (exact power-of-2 similarity, [`balance`]) and reduced
//! once to upper Hessenberg form `A = Q H Q^T` (Householder, nalgebra `Hessenberg`), `B` and `C` are
//! transformed once (`Q^T B`, `C Q`), and each frequency costs one complex Hessenberg solve
//! `(s I - H) X = Q^T B` by Gaussian elimination with partial pivoting between adjacent rows,
//! O(n^2 m), plus the product `C Q X`, O(p n m) — instead of a dense O(n^3) LU per point.
//! Continuous systems are evaluated at `s = j omega`, discrete ones at `z = e^{j omega dt}`.
//!
//! Poles are the eigenvalues of `A` by the real Schur form of the balanced matrix
//! ([`super::schur::eigenvalues`], the crate's `dlahqr` port), sorted by modulus.

// Defined in `schur` (the one real Schur path); this path is kept.
use super::schur::balance;
pub use super::schur::eigenvalues;
use super::{LtiError, Mat, StateSpace, TimeDomain};
use nalgebra::{Complex, DMatrix};
use rayon::prelude::*;

type C64 = Complex<f64>;

/// Work `n^2 * len` above which the frequencies are spread over the rayon pool.
const PAR_WORK: usize = 1 << 20;

/// Complex dot product `sum_j (ar_j + i ai_j)(br_j + i bi_j)` in split storage, with four
/// independent partial sums so that the loop vectorises.
fn cdot(ar: &[f64], ai: &[f64], br: &[f64], bi: &[f64]) -> (f64, f64) {
    let mut sr = [0.0; 4];
    let mut si = [0.0; 4];
    let (car, cai, cbr, cbi) = (
        ar.chunks_exact(4),
        ai.chunks_exact(4),
        br.chunks_exact(4),
        bi.chunks_exact(4),
    );
    let (tar, tai, tbr, tbi) = (
        car.remainder(),
        cai.remainder(),
        cbr.remainder(),
        cbi.remainder(),
    );
    for (((a, b), c), d) in car.zip(cai).zip(cbr).zip(cbi) {
        for l in 0..4 {
            sr[l] += a[l] * c[l] - b[l] * d[l];
            si[l] += a[l] * d[l] + b[l] * c[l];
        }
    }
    let mut r = (sr[0] + sr[1]) + (sr[2] + sr[3]);
    let mut i = (si[0] + si[1]) + (si[2] + si[3]);
    for k in 0..tar.len() {
        r += tar[k] * tbr[k] - tai[k] * tbi[k];
        i += tar[k] * tbi[k] + tai[k] * tbr[k];
    }
    (r, i)
}

/// `(H, Q^T B, C Q, D)` of the balanced system, ready for one Hessenberg solve per point (also
/// the evaluator of discrete H-infinity norms, `norms`).
pub(crate) struct HessForm {
    n: usize,
    m: usize,
    p: usize,
    /// H (n x n), row-major.
    h: Vec<f64>,
    /// Q^T D^-1 B (n x m), column-major (column c at `c n ..`).
    bt: Vec<f64>,
    /// C D Q (p x n), row-major.
    ct: Vec<f64>,
    /// D (p x m).
    d: Mat,
}

impl HessForm {
    pub(crate) fn new(a: &Mat, b: &Mat, c: &Mat, d: &Mat) -> Self {
        let (n, m, p) = (a.nrows(), b.ncols(), c.nrows());
        let (hq, bt, ct) = if n == 0 {
            (Mat::zeros(0, 0), b.clone(), c.clone())
        } else {
            let (ab, dg) = balance(a);
            let bb = Mat::from_fn(n, m, |i, j| b[(i, j)] / dg[i]);
            let cb = Mat::from_fn(p, n, |i, j| c[(i, j)] * dg[j]);
            let (q, h) = nalgebra::Hessenberg::new(ab).unpack();
            (h, q.transpose() * bb, cb * q)
        };
        let row_major = |mat: &Mat| -> Vec<f64> {
            let mut v = Vec::with_capacity(mat.len());
            for i in 0..mat.nrows() {
                v.extend(mat.row(i).iter().copied());
            }
            v
        };
        Self {
            n,
            m,
            p,
            h: row_major(&hq),
            bt: bt.as_slice().to_vec(),
            ct: row_major(&ct),
            d: d.clone(),
        }
    }

    /// `C (z I - A)^-1 B + D`. Entries are non-finite when `z` is (numerically exactly) a pole.
    ///
    /// Real and imaginary parts are stored apart (row-major `W = z I - H`, column-major right-hand
    /// sides) so that the row updates and the dot products of the back substitution vectorise.
    pub(crate) fn eval(&self, z: C64) -> DMatrix<C64> {
        let (n, m, p) = (self.n, self.m, self.p);
        // W = z I - H; only the upper Hessenberg part is ever read.
        let mut wr: Vec<f64> = self.h.iter().map(|&v| -v).collect();
        let mut wi = vec![0.0; n * n];
        for i in 0..n {
            wr[i * n + i] += z.re;
            wi[i * n + i] = z.im;
        }
        let mut xr = self.bt.clone();
        let mut xi = vec![0.0; n * m];
        // Forward elimination of the subdiagonal, pivoting between rows k and k+1.
        for k in 0..n.saturating_sub(1) {
            let (dk, sk) = (k * n + k, (k + 1) * n + k);
            if wr[sk].abs() + wi[sk].abs() > wr[dk].abs() + wi[dk].abs() {
                for j in k..n {
                    wr.swap(k * n + j, (k + 1) * n + j);
                    wi.swap(k * n + j, (k + 1) * n + j);
                }
                for c in 0..m {
                    xr.swap(c * n + k, c * n + k + 1);
                    xi.swap(c * n + k, c * n + k + 1);
                }
            }
            let piv = C64::new(wr[dk], wi[dk]);
            let sub = C64::new(wr[sk], wi[sk]);
            if sub == C64::new(0.0, 0.0) || piv == C64::new(0.0, 0.0) {
                // Nothing to eliminate (or a zero column: back substitution yields non-finite).
                continue;
            }
            let l = sub / piv;
            let (rt, rb) = wr.split_at_mut((k + 1) * n);
            let (it, ib) = wi.split_at_mut((k + 1) * n);
            let (r0, i0) = (&rt[k * n + k + 1..], &it[k * n + k + 1..]);
            let (r1, i1) = (&mut rb[k + 1..n], &mut ib[k + 1..n]);
            for (((a1, b1), &a0), &b0) in r1.iter_mut().zip(i1.iter_mut()).zip(r0).zip(i0) {
                *a1 -= l.re * a0 - l.im * b0;
                *b1 -= l.re * b0 + l.im * a0;
            }
            for c in 0..m {
                let (x0r, x0i) = (xr[c * n + k], xi[c * n + k]);
                xr[c * n + k + 1] -= l.re * x0r - l.im * x0i;
                xi[c * n + k + 1] -= l.re * x0i + l.im * x0r;
            }
        }
        // Back substitution with the upper triangular factor.
        for i in (0..n).rev() {
            let (row_r, row_i) = (
                &wr[i * n + i + 1..(i + 1) * n],
                &wi[i * n + i + 1..(i + 1) * n],
            );
            let inv = C64::new(1.0, 0.0) / C64::new(wr[i * n + i], wi[i * n + i]);
            for c in 0..m {
                let (col, tail) = (c * n + i, c * n + i + 1..(c + 1) * n);
                let (sr, si) = cdot(row_r, row_i, &xr[tail.clone()], &xi[tail]);
                let v = (C64::new(xr[col], xi[col]) - C64::new(sr, si)) * inv;
                xr[col] = v.re;
                xi[col] = v.im;
            }
        }
        DMatrix::from_fn(p, m, |r, c| {
            let crow = &self.ct[r * n..(r + 1) * n];
            let (xc_r, xc_i) = (&xr[c * n..(c + 1) * n], &xi[c * n..(c + 1) * n]);
            let re: f64 = crow.iter().zip(xc_r).map(|(a, b)| a * b).sum();
            let im: f64 = crow.iter().zip(xc_i).map(|(a, b)| a * b).sum();
            C64::new(self.d[(r, c)] + re, im)
        })
    }
}

impl<T: TimeDomain> StateSpace<T> {
    /// The complex point of angular frequency `omega` \[rad/s\]: `j omega` (continuous) or
    /// `e^{j omega dt}` (discrete).
    fn freq_point(&self, omega: f64) -> C64 {
        match self.time().sample_time() {
            None => C64::new(0.0, omega),
            Some(dt) => C64::new((omega * dt).cos(), (omega * dt).sin()),
        }
    }

    fn eval_all(&self, hf: &HessForm, omega: &[f64]) -> Vec<DMatrix<C64>> {
        if hf.n * hf.n * omega.len() >= PAR_WORK && omega.len() > 1 {
            omega
                .par_iter()
                .map(|&w| hf.eval(self.freq_point(w)))
                .collect()
        } else {
            omega.iter().map(|&w| hf.eval(self.freq_point(w))).collect()
        }
    }

    /// Frequency response `G = C (s I - A)^-1 B + D` (p x m) at each angular frequency
    /// `omega_rad_s` \[rad/s\], with `s = j omega` (continuous) or `z = e^{j omega dt}` (discrete).
    ///
    /// Laub's Hessenberg method (module documentation): O(n^3) once, then O(n^2 m + p n m) per
    /// frequency; the frequencies are spread over the rayon pool when `n^2 * len` is large. Entries
    /// are non-finite at a frequency that hits a pole exactly.
    pub fn freqresp(&self, omega_rad_s: &[f64]) -> Vec<DMatrix<C64>> {
        let hf = HessForm::new(self.a(), self.b(), self.c(), self.d());
        self.eval_all(&hf, omega_rad_s)
    }

    /// Frequency response of one channel, input `in_idx` to output `out_idx`, at each angular
    /// frequency \[rad/s\]; O(n^2) per frequency.
    ///
    /// # Panics
    /// If an index is out of range.
    #[track_caller]
    pub fn freqresp_single(&self, in_idx: usize, out_idx: usize, omega_rad_s: &[f64]) -> Vec<C64> {
        assert!(
            in_idx < self.n_inputs(),
            "input index {in_idx} out of range ({} inputs)",
            self.n_inputs()
        );
        assert!(
            out_idx < self.n_outputs(),
            "output index {out_idx} out of range ({} outputs)",
            self.n_outputs()
        );
        let b = self.b().columns(in_idx, 1).into_owned();
        let c = self.c().rows(out_idx, 1).into_owned();
        let d = self.d().view((out_idx, in_idx), (1, 1)).into_owned();
        let hf = HessForm::new(self.a(), &b, &c, &d);
        self.eval_all(&hf, omega_rad_s)
            .into_iter()
            .map(|g| g[(0, 0)])
            .collect()
    }

    /// Poles (eigenvalues of `A`), sorted by increasing modulus, then real part, then imaginary part.
    ///
    /// # Errors
    /// `NotConverged` if the QR iteration fails (not seen in practice after balancing).
    pub fn try_poles(&self) -> Result<Vec<C64>, LtiError> {
        let mut p = eigenvalues(self.a())?;
        p.sort_by(|x, y| {
            x.norm()
                .total_cmp(&y.norm())
                .then(x.re.total_cmp(&y.re))
                .then(x.im.total_cmp(&y.im))
        });
        Ok(p)
    }

    /// Poles (eigenvalues of `A`), sorted as [`StateSpace::try_poles`].
    ///
    /// # Panics
    /// If the QR iteration does not converge (use [`StateSpace::try_poles`] to get an error value).
    pub fn poles(&self) -> Vec<C64> {
        self.try_poles()
            .expect("poles: eigenvalue iteration failed")
    }

    /// Steady-state gain (p x m): `D - C A^-1 B` (continuous) or `D + C (I - A)^-1 B` (discrete).
    ///
    /// # Errors
    /// `Singular` if `A` (continuous) or `I - A` (discrete) is numerically singular, i.e. a pole at
    /// s = 0 or z = 1 (smallest full-pivoting LU pivot below `n eps` times the largest).
    pub fn dcgain(&self) -> Result<Mat, LtiError> {
        let n = self.n_states();
        if n == 0 {
            return Ok(self.d().clone());
        }
        let (mat, sign, what) = match self.time().sample_time() {
            None => (self.a().clone(), -1.0, "dcgain: A has a pole at s = 0"),
            Some(_) => (
                Mat::identity(n, n) - self.a(),
                1.0,
                "dcgain: I - A has a pole at z = 1",
            ),
        };
        let lu = mat.full_piv_lu();
        let piv = lu.u().diagonal().map(f64::abs);
        if piv.min() <= n as f64 * f64::EPSILON * piv.max() {
            return Err(LtiError::Singular(what));
        }
        let x = lu.solve(self.b()).ok_or(LtiError::Singular(what))?;
        Ok(self.d() + self.c() * x * sign)
    }

    /// Asymptotic stability: every pole has `Re < 0` (continuous) or `|z| < 1` (discrete).
    ///
    /// # Panics
    /// As [`StateSpace::poles`].
    pub fn is_stable(&self) -> bool {
        let p = self.poles();
        match self.time().sample_time() {
            None => p.iter().all(|l| l.re < 0.0),
            Some(_) => p.iter().all(|l| l.norm() < 1.0),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::lti::{Continuous, Discrete};
    use nalgebra::dmatrix;

    use crate::rng::SplitMix as Rng;

    fn rel(a: &DMatrix<C64>, b: &DMatrix<C64>) -> f64 {
        (a - b).norm() / b.norm()
    }

    fn logspace(lo: f64, hi: f64, k: usize) -> Vec<f64> {
        (0..k)
            .map(|i| 10f64.powf(lo + (hi - lo) * i as f64 / (k - 1) as f64))
            .collect()
    }

    /// Independent computation: the dense LU solve `eval_dense` of ss.rs, on seeded random systems
    /// with n = 30 (continuous, and discrete with poles inside the unit circle).
    #[test]
    fn freqresp_matches_dense_evaluation() {
        let mut rng = Rng(0xf4e0_0001);
        let (n, m, p) = (30, 3, 4);
        let a = rng.matrix(n, n) * (3.0 / n as f64).sqrt() - Mat::identity(n, n) * 1.5;
        let (b, c, d) = (rng.matrix(n, m), rng.matrix(p, n), rng.matrix(p, m));
        let sc = StateSpace::new(a.clone(), b.clone(), c.clone(), d.clone(), Continuous).unwrap();
        let w = logspace(-2.0, 2.0, 60);
        for (g, &wk) in sc.freqresp(&w).iter().zip(&w) {
            let r = sc.eval_dense(C64::new(0.0, wk));
            assert!(rel(g, &r) < 1e-10, "w = {wk}: {}", rel(g, &r));
        }
        let dt = 0.05;
        let ad = rng.matrix(n, n) * (0.8 * (3.0 / n as f64).sqrt());
        let sd = StateSpace::new(ad, b, c, d, Discrete { dt }).unwrap();
        let wd = logspace(-2.0, (std::f64::consts::PI / dt).log10(), 60);
        for (g, &wk) in sd.freqresp(&wd).iter().zip(&wd) {
            let r = sd.eval_dense(C64::new((wk * dt).cos(), (wk * dt).sin()));
            assert!(rel(g, &r) < 1e-10, "w = {wk}: {}", rel(g, &r));
        }
        // The single-channel form agrees with the full response.
        let single = sc.freqresp_single(2, 1, &w[..10]);
        for (k, g) in sc.freqresp(&w[..10]).iter().enumerate() {
            assert!((single[k] - g[(1, 2)]).norm() < 1e-12 * g[(1, 2)].norm());
        }
    }

    /// The parallel path (n^2 len above the threshold) gives the same values as the dense solve.
    #[test]
    fn freqresp_parallel_path_matches_dense_evaluation() {
        let mut rng = Rng(0xf4e0_0002);
        let n = 24;
        let a = rng.matrix(n, n) * (3.0 / n as f64).sqrt() - Mat::identity(n, n) * 1.5;
        let s = StateSpace::new(
            a,
            rng.matrix(n, 2),
            rng.matrix(2, n),
            Mat::zeros(2, 2),
            Continuous,
        )
        .unwrap();
        let w = logspace(-3.0, 3.0, 2000);
        assert!(n * n * w.len() >= PAR_WORK);
        let g = s.freqresp(&w);
        for k in (0..w.len()).step_by(97) {
            let r = s.eval_dense(C64::new(0.0, w[k]));
            assert!(rel(&g[k], &r) < 1e-10, "w = {}", w[k]);
        }
    }

    /// 1/(s^2 + 2 zeta s + 1) at s = j w is 1/(1 - w^2 + 2 j zeta w) (closed form); its peak is
    /// 1/(2 zeta sqrt(1 - zeta^2)) at w = sqrt(1 - 2 zeta^2) (standard second-order resonance).
    #[test]
    fn second_order_resonance_closed_form() {
        let zeta: f64 = 0.05;
        let s = StateSpace::new(
            dmatrix![0.0, 1.0; -1.0, -2.0 * zeta],
            dmatrix![0.0; 1.0],
            dmatrix![1.0, 0.0],
            dmatrix![0.0],
            Continuous,
        )
        .unwrap();
        let wpk = (1.0 - 2.0 * zeta * zeta).sqrt();
        let w = [0.0, 0.3, wpk, 1.0, 5.0, 100.0];
        let g = s.freqresp_single(0, 0, &w);
        for (gk, &wk) in g.iter().zip(&w) {
            let exact = C64::new(1.0, 0.0) / C64::new(1.0 - wk * wk, 2.0 * zeta * wk);
            assert!(
                (gk - exact).norm() < 1e-13 * exact.norm(),
                "w = {wk}: {gk} vs {exact}"
            );
        }
        let peak = 1.0 / (2.0 * zeta * (1.0 - zeta * zeta).sqrt());
        assert!((g[2].norm() - peak).abs() < 1e-12 * peak);
    }

    /// b/(z - a) at z = e^{j w dt} (closed form), for a discrete first-order system.
    #[test]
    fn discrete_first_order_closed_form() {
        let (a, b, dt) = (0.9, 0.25, 0.01);
        let s = StateSpace::new(
            dmatrix![a],
            dmatrix![b],
            dmatrix![1.0],
            dmatrix![0.0],
            Discrete { dt },
        )
        .unwrap();
        let w = [0.0, 1.0, 10.0, 100.0, std::f64::consts::PI / dt];
        for (g, &wk) in s.freqresp(&w).iter().zip(&w) {
            let z = C64::new((wk * dt).cos(), (wk * dt).sin());
            let exact = C64::new(b, 0.0) / (z - a);
            assert!(
                (g[(0, 0)] - exact).norm() < 1e-14 * exact.norm(),
                "w = {wk}"
            );
        }
    }

    #[test]
    fn static_gain_response_is_d() {
        let s = StateSpace::gain(dmatrix![1.0, -2.0], Continuous, &["a", "b"], &["y"]).unwrap();
        let g = s.freqresp(&[0.0, 3.0]);
        assert_eq!(g[1], dmatrix![C64::new(1.0, 0.0), C64::new(-2.0, 0.0)]);
        assert!(s.poles().is_empty());
        assert!(s.is_stable());
        assert_eq!(s.dcgain().unwrap(), dmatrix![1.0, -2.0]);
    }

    /// Companion matrix of prod (s - r_i) with known roots {-1, -2, -3, -0.5 +- 2j, 4} (coefficients
    /// expanded here from the roots; the eigenvalues of the companion matrix are its roots).
    #[test]
    fn poles_of_a_companion_matrix() {
        let roots = [
            C64::new(-1.0, 0.0),
            C64::new(-2.0, 0.0),
            C64::new(-3.0, 0.0),
            C64::new(-0.5, 2.0),
            C64::new(-0.5, -2.0),
            C64::new(4.0, 0.0),
        ];
        // Monic polynomial coefficients, highest degree first.
        let mut poly = vec![C64::new(1.0, 0.0)];
        for r in &roots {
            let mut next = vec![C64::new(0.0, 0.0); poly.len() + 1];
            for (i, c) in poly.iter().enumerate() {
                next[i] += c;
                next[i + 1] -= c * r;
            }
            poly = next;
        }
        let n = roots.len();
        let mut a = Mat::zeros(n, n);
        for j in 0..n {
            a[(0, j)] = -poly[j + 1].re;
        }
        for i in 1..n {
            a[(i, i - 1)] = 1.0;
        }
        let s = StateSpace::new(
            a,
            Mat::zeros(n, 1),
            Mat::zeros(1, n),
            Mat::zeros(1, 1),
            Continuous,
        )
        .unwrap();
        let p = s.poles();
        let mut expect = roots.to_vec();
        expect.sort_by(|x, y| {
            x.norm()
                .total_cmp(&y.norm())
                .then(x.re.total_cmp(&y.re))
                .then(x.im.total_cmp(&y.im))
        });
        for (got, want) in p.iter().zip(&expect) {
            assert!((got - want).norm() < 1e-10, "{got} vs {want}");
        }
        assert!(!s.is_stable());
    }

    /// DC gains: k/(tau s + 1) -> k; b/(z - a) -> b/(1 - a); diag(-1, -2) MIMO with
    /// C = [[1, 1], [0, 1]], D = [[0.5, 0], [0, 0]] -> C diag(1, 1/2) + D = [[1.5, 0.5], [0, 0.5]].
    #[test]
    fn dcgain_closed_forms_and_singular_cases() {
        let (k, tau) = (3.0, 0.2);
        let s = StateSpace::new(
            dmatrix![-1.0 / tau],
            dmatrix![1.0],
            dmatrix![k / tau],
            dmatrix![0.0],
            Continuous,
        )
        .unwrap();
        assert!((s.dcgain().unwrap()[(0, 0)] - k).abs() < 1e-14);
        assert!(s.is_stable());
        let sd = StateSpace::new(
            dmatrix![0.9],
            dmatrix![0.25],
            dmatrix![1.0],
            dmatrix![0.0],
            Discrete { dt: 0.1 },
        )
        .unwrap();
        assert!((sd.dcgain().unwrap()[(0, 0)] - 0.25 / (1.0 - 0.9)).abs() < 1e-13);
        assert!(sd.is_stable());
        let m = StateSpace::new(
            dmatrix![-1.0, 0.0; 0.0, -2.0],
            Mat::identity(2, 2),
            dmatrix![1.0, 1.0; 0.0, 1.0],
            dmatrix![0.5, 0.0; 0.0, 0.0],
            Continuous,
        )
        .unwrap();
        assert!(
            (m.dcgain().unwrap() - dmatrix![1.5, 0.5; 0.0, 0.5])
                .abs()
                .max()
                < 1e-15
        );
        let integ = StateSpace::new(
            dmatrix![0.0, 1.0; 0.0, -1.0],
            dmatrix![0.0; 1.0],
            dmatrix![1.0, 0.0],
            dmatrix![0.0],
            Continuous,
        )
        .unwrap();
        assert!(matches!(integ.dcgain(), Err(LtiError::Singular(_))));
        assert!(!integ.is_stable());
        let acc = StateSpace::new(
            dmatrix![1.0],
            dmatrix![1.0],
            dmatrix![1.0],
            dmatrix![0.0],
            Discrete { dt: 0.1 },
        )
        .unwrap();
        assert!(matches!(acc.dcgain(), Err(LtiError::Singular(_))));
        assert!(!acc.is_stable());
    }
}
