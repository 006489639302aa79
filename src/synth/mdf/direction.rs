//! Residual direction and normalisation (module documentation, steps 4-5): the dominant direction
//! of the mismatch energy and the scale factors that symmetrise the gap matrix (paper Eq. 23).

use super::C64;
use crate::lti::Mat;
use nalgebra::DMatrix;

/// Dominant eigenvector of a symmetric matrix, sign fixed so its largest entry is positive.
pub(super) fn dominant_direction(s: &Mat) -> Vec<f64> {
    let eig = s.clone().symmetric_eigen();
    let mut k = 0;
    for i in 1..eig.eigenvalues.len() {
        if eig.eigenvalues[i] > eig.eigenvalues[k] {
            k = i;
        }
    }
    let mut h: Vec<f64> = eig.eigenvectors.column(k).iter().copied().collect();
    let imax = (0..h.len())
        .max_by(|&a, &b| h[a].abs().total_cmp(&h[b].abs()))
        .unwrap_or(0);
    if h[imax] < 0.0 {
        h.iter_mut().for_each(|x| *x = -*x);
    }
    h
}

/// Mismatch energy `sum_k Re(E_k E_k^H)` normalised to unit trace.
pub(super) fn energy(e: &[DMatrix<C64>]) -> Mat {
    let r = e[0].nrows();
    let mut s = Mat::zeros(r, r);
    for ek in e {
        if ek.iter().any(|z| !z.re.is_finite() || !z.im.is_finite()) {
            continue;
        }
        let g = ek * ek.adjoint();
        s += g.map(|z| z.re);
    }
    let tr = s.trace();
    if tr > 0.0 {
        s / tr
    } else {
        s
    }
}

/// Scale factors c (product normalised to 1) minimising `sum_{i<j} (log c_i g_ij - log c_j g_ji)^2`:
/// the Laplacian system `sum_j (a_i - a_j) = sum_j log(g_ji / g_ij)` with `sum a = 0`.
pub fn symmetrising_scales(g: &[Vec<f64>]) -> Vec<f64> {
    let n = g.len();
    let mut lap = Mat::zeros(n + 1, n);
    let mut rhs = nalgebra::DVector::<f64>::zeros(n + 1);
    for i in 0..n {
        for j in 0..n {
            if i == j || !(g[i][j] > 0.0 && g[j][i] > 0.0) {
                continue;
            }
            lap[(i, i)] += 1.0;
            lap[(i, j)] -= 1.0;
            rhs[i] += (g[j][i] / g[i][j]).ln();
        }
    }
    for i in 0..n {
        lap[(n, i)] = 1.0;
    }
    // Least squares via normal equations (tiny system).
    let ata = lap.transpose() * &lap;
    let atb = lap.transpose() * rhs;
    let a = ata
        .lu()
        .solve(&atb)
        .unwrap_or_else(|| nalgebra::DVector::zeros(n));
    a.iter().map(|x| x.exp()).collect()
}

/// Filter scales c_i for a gap matrix g (n x n): [`symmetrising_scales`] of its off-diagonal part,
/// normalised so that the smallest off-diagonal c_i g_ij is 1 (the one normalisation of the exact
/// and the approximate synthesis).
pub(super) fn normalised_scales(g: &[Vec<f64>]) -> Vec<f64> {
    let n_models = g.len();
    let off: Vec<Vec<f64>> = (0..n_models)
        .map(|i| {
            (0..n_models)
                .map(|j| if i == j { 0.0 } else { g[i][j] })
                .collect()
        })
        .collect();
    let mut c = symmetrising_scales(&off);
    let gmin = (0..n_models)
        .flat_map(|i| (0..n_models).filter(move |&j| j != i).map(move |j| (i, j)))
        .map(|(i, j)| c[i] * g[i][j])
        .fold(f64::INFINITY, f64::min);
    c.iter_mut().for_each(|x| *x /= gmin);
    c
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::dmatrix;

    #[test]
    fn symmetrising_scales_known_answers() {
        // N = 2: c1 / c2 = sqrt(g21 / g12) makes c1 g12 = c2 g21 (closed form), product 1.
        let c = symmetrising_scales(&[vec![0.0, 4.0], vec![1.0, 0.0]]);
        assert!(
            (c[0] * 4.0 - c[1] * 1.0).abs() < 1e-12 && (c[0] * c[1] - 1.0).abs() < 1e-12,
            "{c:?}"
        );
        // Consistent g_ij = a_i b_j d_ij with symmetric d: exact symmetrisation with c_i ~ b_i / a_i.
        let (a, b) = ([1.0, 2.0, 0.5], [3.0, 1.0, 2.0]);
        let dm = dmatrix![0.0, 1.0, 2.0; 1.0, 0.0, 1.5; 2.0, 1.5, 0.0];
        let g: Vec<Vec<f64>> = (0..3)
            .map(|i| (0..3).map(|j| a[i] * b[j] * dm[(i, j)]).collect())
            .collect();
        let c = symmetrising_scales(&g);
        for i in 0..3 {
            for j in 0..3 {
                if i != j {
                    assert!(
                        (c[i] * g[i][j] - c[j] * g[j][i]).abs() < 1e-12 * g[i][j],
                        "{i}{j}"
                    );
                }
            }
        }
    }
}
