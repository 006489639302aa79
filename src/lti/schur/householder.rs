//! Householder reflectors (LAPACK `dlarfg`) and the QR factorisation built from them.

use crate::lti::Mat;

/// Householder reflector (LAPACK `dlarfg`): on input `v = [alpha, x]`, on output `v = [beta, w]`
/// with `(I - tau [1; w][1; w]^T) [alpha; x] = [beta; 0]`. Returns `tau`.
pub(super) fn larfg(v: &mut [f64]) -> f64 {
    if v.len() <= 1 {
        return 0.0;
    }
    let xnorm = v[1..].iter().map(|x| x * x).sum::<f64>().sqrt();
    if xnorm == 0.0 {
        return 0.0;
    }
    let alpha = v[0];
    let h = alpha.hypot(xnorm);
    let beta = if alpha >= 0.0 { -h } else { h };
    let tau = (beta - alpha) / beta;
    let s = 1.0 / (alpha - beta);
    for x in v[1..].iter_mut() {
        *x *= s;
    }
    v[0] = beta;
    tau
}

/// An elementary reflector `H = I - tau u u^T` acting on rows (or columns) `start..` with
/// `u = v` (`v[0] = 1`).
pub(crate) struct Reflector {
    /// First index it acts on.
    pub(crate) start: usize,
    /// Householder vector, `v[0] = 1`.
    pub(crate) v: Vec<f64>,
    /// Its scalar factor.
    pub(crate) tau: f64,
}

impl Reflector {
    /// `M[off + start.., :] <- H M[off + start.., :]`.
    pub(crate) fn apply_left(&self, m: &mut Mat, off: usize) {
        let r0 = off + self.start;
        let ld = m.nrows();
        let len = self.v.len();
        for col in m.as_mut_slice().chunks_exact_mut(ld) {
            let seg = &mut col[r0..r0 + len];
            let s = self.tau * seg.iter().zip(&self.v).map(|(x, v)| x * v).sum::<f64>();
            for (x, v) in seg.iter_mut().zip(&self.v) {
                *x -= s * v;
            }
        }
    }

    /// `M[:, off + start..] <- M[:, off + start..] H`.
    pub(crate) fn apply_right(&self, m: &mut Mat, off: usize) {
        let c0 = off + self.start;
        let ld = m.nrows();
        let mut w = vec![0.0; ld];
        let d = m.as_mut_slice();
        for (k, &vk) in self.v.iter().enumerate() {
            for (wi, x) in w.iter_mut().zip(&d[(c0 + k) * ld..(c0 + k + 1) * ld]) {
                *wi += x * vk;
            }
        }
        for (k, &vk) in self.v.iter().enumerate() {
            let f = self.tau * vk;
            for (x, wi) in d[(c0 + k) * ld..(c0 + k + 1) * ld].iter_mut().zip(&w) {
                *x -= f * wi;
            }
        }
    }
}

/// Householder QR of `m` (rows x k) as reflectors `H_0, H_1, ..`: `H_{k-1} .. H_0 m` is upper
/// trapezoidal, i.e. `Z = H_0 H_1 ..` has `Z^T m = R`.
pub(crate) fn householder_reflectors(m: &Mat) -> Vec<Reflector> {
    let (rows, k) = m.shape();
    let mut r = m.clone();
    let mut out = Vec::new();
    for j in 0..k.min(rows.saturating_sub(1)) {
        let mut v: Vec<f64> = (j..rows).map(|i| r[(i, j)]).collect();
        let tau = larfg(&mut v);
        if tau == 0.0 {
            continue;
        }
        v[0] = 1.0;
        let h = Reflector { start: j, v, tau };
        h.apply_left(&mut r, 0);
        out.push(h);
    }
    out
}

/// Full orthogonal `Z` (rows x rows) of a Householder QR of `m` (rows x k, k <= rows): `Z^T m` is
/// upper trapezoidal, so the first `rank(m)` columns of `Z` span the range of `m` when its leading
/// columns are independent, and the remaining columns its orthogonal complement.
pub(crate) fn householder_full_q(m: &Mat) -> Mat {
    let mut z = Mat::identity(m.nrows(), m.nrows());
    for h in householder_reflectors(m) {
        h.apply_right(&mut z, 0);
    }
    z
}
