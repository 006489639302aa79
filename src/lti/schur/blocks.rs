//! Diagonal blocks of a quasi upper triangular `T`: block sizes, eigenvalues, the LAPACK standard
//! form of a 2x2 block (`dlanv2`) and the plane rotations that apply it.

use crate::lti::Mat;
use nalgebra::Complex;

/// Eigenvalues of a quasi upper triangular `T`, in diagonal order; a 2x2 block gives its pair with
/// the positive imaginary part first.
pub fn eigenvalues_of_schur(t: &Mat) -> Vec<Complex<f64>> {
    let n = t.nrows();
    let mut out = Vec::with_capacity(n);
    let mut k = 0;
    while k < n {
        if k + 1 < n && t[(k + 1, k)] != 0.0 {
            let v = lanv2(t[(k, k)], t[(k, k + 1)], t[(k + 1, k)], t[(k + 1, k + 1)]);
            let (i1, i2) = if v.c != 0.0 {
                let im = v.b.abs().sqrt() * v.c.abs().sqrt();
                (im, -im)
            } else {
                (0.0, 0.0)
            };
            out.push(Complex::new(v.a, i1));
            out.push(Complex::new(v.d, i2));
            k += 2;
        } else {
            out.push(Complex::new(t[(k, k)], 0.0));
            k += 1;
        }
    }
    out
}

/// Size (1 or 2) of the diagonal block of quasi triangular `t` starting at row `k`.
pub(crate) fn block_size_at(t: &Mat, k: usize) -> usize {
    if k + 1 < t.nrows() && t[(k + 1, k)] != 0.0 {
        2
    } else {
        1
    }
}

/// Puts the 2x2 block at rows/columns `k, k+1` into standard form (`dlanv2`) and applies the
/// rotation to the rest of `T` and to `Q`. A block with real eigenvalues becomes upper triangular.
pub(super) fn standardize_block(t: &mut Mat, qs: &mut [&mut Mat], k: usize) {
    let n = t.nrows();
    let v = lanv2(t[(k, k)], t[(k, k + 1)], t[(k + 1, k)], t[(k + 1, k + 1)]);
    t[(k, k)] = v.a;
    t[(k, k + 1)] = v.b;
    t[(k + 1, k)] = v.c;
    t[(k + 1, k + 1)] = v.d;
    rot_rows(t, k, k + 1, k + 2, n, v.cs, v.sn);
    rot_cols(t, k, k + 1, 0, k, v.cs, v.sn);
    for q in qs.iter_mut() {
        let rows = q.nrows();
        rot_cols(q, k, k + 1, 0, rows, v.cs, v.sn);
    }
}

/// Rows `r1`, `r2`, columns `c0..c1`: `x <- cs x + sn y`, `y <- cs y - sn x` (BLAS `drot`).
pub(super) fn rot_rows(m: &mut Mat, r1: usize, r2: usize, c0: usize, c1: usize, cs: f64, sn: f64) {
    for c in c0..c1 {
        let (x, y) = (m[(r1, c)], m[(r2, c)]);
        m[(r1, c)] = cs * x + sn * y;
        m[(r2, c)] = cs * y - sn * x;
    }
}

/// Columns `k1`, `k2`, rows `r0..r1`, the same rotation as [`rot_rows`].
pub(super) fn rot_cols(m: &mut Mat, k1: usize, k2: usize, r0: usize, r1: usize, cs: f64, sn: f64) {
    for r in r0..r1 {
        let (x, y) = (m[(r, k1)], m[(r, k2)]);
        m[(r, k1)] = cs * x + sn * y;
        m[(r, k2)] = cs * y - sn * x;
    }
}

/// Givens rotation with `[cs sn; -sn cs] [f; g] = [r; 0]` (LAPACK `dlartg`, without the scaling).
pub(super) fn lartg(f: f64, g: f64) -> (f64, f64) {
    if g == 0.0 {
        (1.0, 0.0)
    } else if f == 0.0 {
        (0.0, 1.0)
    } else {
        let r = f.hypot(g);
        let r = if f < 0.0 { -r } else { r };
        (f / r, g / r)
    }
}

/// Output of [`lanv2`]: the standardised block and the rotation.
struct Lanv2 {
    a: f64,
    b: f64,
    c: f64,
    d: f64,
    cs: f64,
    sn: f64,
}

/// Schur factorisation of a real 2x2 block in standard form (LAPACK 3.12 `dlanv2`):
/// `[a b; c d] = [cs -sn; sn cs] [aa bb; cc dd] [cs sn; -sn cs]`, where either `cc = 0` (real
/// eigenvalues `aa`, `dd`) or `aa = dd` and `bb cc < 0` (eigenvalues `aa +- sqrt(bb cc)`).
fn lanv2(mut a: f64, mut b: f64, mut c: f64, mut d: f64) -> Lanv2 {
    const MULTPL: f64 = 4.0;
    let eps = f64::EPSILON; // dlamch('P') = eps * base = 2^-52
    let safmin = f64::MIN_POSITIVE;
    let safmn2 = 2f64.powi(((safmin / eps).ln() / 2f64.ln() / 2.0) as i32);
    let safmx2 = 1.0 / safmn2;
    let sign = |x: f64, y: f64| if y >= 0.0 { x.abs() } else { -x.abs() };
    let (mut cs, mut sn);
    if c == 0.0 {
        cs = 1.0;
        sn = 0.0;
    } else if b == 0.0 {
        // Swap rows and columns.
        cs = 0.0;
        sn = 1.0;
        std::mem::swap(&mut a, &mut d);
        b = -c;
        c = 0.0;
    } else if (a - d) == 0.0 && sign(1.0, b) != sign(1.0, c) {
        cs = 1.0;
        sn = 0.0;
    } else {
        let mut temp = a - d;
        let mut p = 0.5 * temp;
        let bcmax = b.abs().max(c.abs());
        let bcmis = b.abs().min(c.abs()) * sign(1.0, b) * sign(1.0, c);
        let mut scale = p.abs().max(bcmax);
        let mut z = (p / scale) * p + (bcmax / scale) * bcmis;
        if z >= MULTPL * eps {
            // Real eigenvalues.
            z = p + sign(scale.sqrt() * z.sqrt(), p);
            a = d + z;
            d -= (bcmax / z) * bcmis;
            let tau = c.hypot(z);
            cs = z / tau;
            sn = c / tau;
            b -= c;
            c = 0.0;
        } else {
            // Complex or nearly equal real eigenvalues: make the diagonal entries equal.
            let mut count = 0;
            let mut sigma = b + c;
            loop {
                count += 1;
                scale = temp.abs().max(sigma.abs());
                if scale >= safmx2 {
                    sigma *= safmn2;
                    temp *= safmn2;
                    if count <= 20 {
                        continue;
                    }
                }
                if scale <= safmn2 {
                    sigma *= safmx2;
                    temp *= safmx2;
                    if count <= 20 {
                        continue;
                    }
                }
                break;
            }
            p = 0.5 * temp;
            let mut tau = sigma.hypot(temp);
            cs = (0.5 * (1.0 + sigma.abs() / tau)).sqrt();
            sn = -(p / (tau * cs)) * sign(1.0, sigma);
            let aa = a * cs + b * sn;
            let bb = -a * sn + b * cs;
            let cc = c * cs + d * sn;
            let dd = -c * sn + d * cs;
            a = aa * cs + cc * sn;
            b = bb * cs + dd * sn;
            c = -aa * sn + cc * cs;
            d = -bb * sn + dd * cs;
            temp = 0.5 * (a + d);
            a = temp;
            d = temp;
            if c != 0.0 {
                if b != 0.0 {
                    if sign(1.0, b) == sign(1.0, c) {
                        // Real eigenvalues: reduce to upper triangular form.
                        let sab = b.abs().sqrt();
                        let sac = c.abs().sqrt();
                        p = sign(sab * sac, c);
                        tau = 1.0 / (b + c).abs().sqrt();
                        a = temp + p;
                        d = temp - p;
                        b -= c;
                        c = 0.0;
                        let cs1 = sab * tau;
                        let sn1 = sac * tau;
                        let t2 = cs * cs1 - sn * sn1;
                        sn = cs * sn1 + sn * cs1;
                        cs = t2;
                    }
                } else {
                    b = -c;
                    c = 0.0;
                    let t2 = cs;
                    cs = -sn;
                    sn = t2;
                }
            }
        }
    }
    Lanv2 { a, b, c, d, cs, sn }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// dlanv2 against closed forms: [4 1; 2 3] has eigenvalues 5 and 2 (trace 7, det 10);
    /// [1 -4; 1 1] has 1 +- 2i.
    #[test]
    fn lanv2_standard_forms() {
        let v = lanv2(4.0, 1.0, 2.0, 3.0);
        assert_eq!(v.c, 0.0);
        let mut ev = [v.a, v.d];
        ev.sort_by(|a, b| a.partial_cmp(b).unwrap());
        assert!((ev[0] - 2.0).abs() < 1e-14 && (ev[1] - 5.0).abs() < 1e-14);
        let v = lanv2(1.0, -4.0, 1.0, 1.0);
        assert_eq!(v.a, v.d);
        assert!((v.a - 1.0).abs() < 1e-15);
        assert!(((-v.b * v.c).sqrt() - 2.0).abs() < 1e-14);
        assert!((v.cs * v.cs + v.sn * v.sn - 1.0).abs() < 1e-15);
    }
}
