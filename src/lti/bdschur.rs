//! Block-diagonal realisation for fast stepping: `x = T z` with `T^-1 A T` block diagonal, each
//! block quasi upper triangular, and `cond(T)` kept bounded (the idea of MATLAB `bdschur`).
//!
//! Algorithm (C. Bavely and G. W. Stewart, "An algorithm for computing reducing subspaces by block
//! diagonalization", SIAM J. Numer. Anal. 16(2):359-367, 1979; the same scheme as SLICOT `MB03RD`):
//!
//! 1. Diagonal balancing `A_b = D^-1 A D` with powers of 2 (Parlett & Reinsch 1969, LAPACK
//!    `dgebal` scaling step without permutations).
//! 2. Real Schur form `A_b = Q S Q^T` ([`super::schur::RealSchur`]).
//! 3. Growing the leading block: with the current leading block `S11` (rows `k..k+p`) and the rest
//!    `S22`, solve `S11 X - X S22 = -S12`. If `||X||_F <= cond_max`, the similarity
//!    `[I X; 0 I]` zeroes `S12` and `S11` is accepted as a block; otherwise the eigenvalue of
//!    `S22` nearest to the spectrum of `S11` is moved next to it by orthogonal swaps
//!    ([`super::schur`], LAPACK `dlaexc`) and the block grows (Bavely & Stewart §3). If a swap is
//!    refused, every block up to the chosen one is merged instead.
//! 4. Column equilibration of `T` (a diagonal similarity, which keeps every block quasi
//!    triangular); by van der Sluis (1969) it brings `cond(T)` within a factor `sqrt(n)` of the best
//!    column scaling.
//!
//! A plain eigenvector diagonalisation is never used: the aircraft plants have repeated
//! aerodynamic lag poles whose eigenvector matrix has a condition number near 1e13, whereas here a
//! cluster of close or repeated eigenvalues simply stays in one block.

use super::schur::{
    block_size_at, eigenvalues_of_schur, move_block_up, small_sylvester, RealSchur,
};
use super::{LtiError, Mat, StateSpace, TimeDomain};

/// A system in block-diagonal coordinates `x = T z`.
#[derive(Clone, Debug)]
pub struct BlockDiagonal<T: TimeDomain> {
    /// `(T^-1 A T, T^-1 B, C T, D)`; states named `z1..zn`, inputs and outputs as the original.
    pub system: StateSpace<T>,
    /// Diagonal blocks of the new `A` as `(first row, size)`, in order, covering `0..n`.
    pub blocks: Vec<(usize, usize)>,
    /// The transformation `T` (n x n) with `x = T z`.
    pub transform: Mat,
    /// Spectral condition number `||T||_2 ||T^-1||_2` (1 for n = 0). It includes the diagonal
    /// balancing `D`, i.e. the spread of the state units of the model (about 2e8 for a 78-state
    /// FLEXOP-class aeroelastic plant, whose structural, lag and delay states differ in scale).
    pub cond: f64,
    /// Condition number of `R^-1 T` with `R` the diagonal of the row 2-norms of `T`: `cond` up to
    /// a rescaling of the original states (within `sqrt(n)` of the best such scaling, van der
    /// Sluis 1969), the figure that measures how much rounding in `z` is amplified relative to
    /// each state's own scale (about 2e3 for that plant with `cond_max` = 1e3).
    pub cond_scaled: f64,
}

/// A matrix in block-diagonal form `T^-1 A T`.
#[derive(Clone, Debug)]
pub struct BlockDiagonalMatrix {
    /// `T^-1 A T`: block diagonal (entries outside the blocks exactly zero), each block quasi
    /// upper triangular.
    pub a: Mat,
    /// Diagonal blocks as `(first row, size)`, in order, covering `0..n`.
    pub blocks: Vec<(usize, usize)>,
    /// The transformation `T`.
    pub transform: Mat,
    /// Its inverse `T^-1`, accumulated from the factors (not by inverting `T`).
    pub inverse: Mat,
    /// Spectral condition number of `T` (ratio of its extreme singular values).
    pub cond: f64,
    /// Condition number of the row-equilibrated `T` (see [`BlockDiagonal::cond_scaled`]).
    pub cond_scaled: f64,
}

/// Block-diagonalises `A`: see the module documentation.
///
/// `cond_max` (>= 1) bounds `||X||_F` of each decoupling Sylvester solution, and so the growth of
/// `cond(T)` per accepted split; typical values are 1e2 to 1e4. Larger values give smaller blocks
/// and a worse-conditioned `T`. Errors: `A` not square or not finite, `cond_max` not finite or
/// below 1, or a non-converging Schur form.
pub fn block_diagonal_matrix(a: &Mat, cond_max: f64) -> Result<BlockDiagonalMatrix, LtiError> {
    let n = a.nrows();
    if a.ncols() != n {
        return Err(LtiError::Dimension {
            matrix: "A (block diagonalisation)",
            expected: (n, n),
            got: a.shape(),
        });
    }
    if !(cond_max.is_finite() && cond_max >= 1.0) {
        return Err(LtiError::Precondition(format!(
            "block diagonalisation: cond_max must be finite and >= 1, got {cond_max}"
        )));
    }
    // 1. Balancing.
    let d = balance_scaling(a);
    let ab = Mat::from_fn(n, n, |i, j| a[(i, j)] * d[j] / d[i]);
    // 2. Schur form. `x` accumulates T, `y` accumulates (T^-1)^T: both transform as x <- x Z.
    let RealSchur { u: q, t: mut s } = RealSchur::new(&ab, "real Schur form of the balanced A")?;
    let mut x = Mat::from_fn(n, n, |i, j| d[i] * q[(i, j)]);
    let mut y = Mat::from_fn(n, n, |i, j| q[(i, j)] / d[i]);
    // 3. Growing and decoupling the leading block.
    let mut blocks = Vec::new();
    let mut k = 0;
    while k < n {
        let mut p = block_size_at(&s, k);
        loop {
            let rest = n - k - p;
            if rest == 0 {
                break;
            }
            let s11 = s.view((k, k), (p, p)).into_owned();
            let s22 = s.view((k + p, k + p), (rest, rest)).into_owned();
            let rhs = -s.view((k, k + p), (p, rest)).into_owned();
            if let Some(xs) = solve_quasi_triangular_sylvester(&s11, &s22, &rhs, cond_max) {
                // Accept: S <- [I -X; 0 I] S [I X; 0 I] zeroes S12; T <- T [I X; 0 I] and
                // T^-1 <- [I -X; 0 I] T^-1, i.e. y[:, k..k+p] -= y[:, k+p..] X^T (y holds T^-T).
                s.view_mut((k, k + p), (p, rest)).fill(0.0);
                let xl = x.columns(k, p) * &xs;
                let mut xr = x.columns_mut(k + p, rest);
                xr += xl;
                let yr = y.columns(k + p, rest) * xs.transpose();
                let mut yl = y.columns_mut(k, p);
                yl -= yr;
                break;
            }
            // Refused: bring the nearest eigenvalue of S22 next to S11.
            let cluster = eigenvalues_of_schur(&s11);
            let (mut best, mut best_dist, mut j) = (k + p, f64::INFINITY, k + p);
            while j < n {
                let nb = block_size_at(&s, j);
                let ev = eigenvalues_of_schur(&s.view((j, j), (nb, nb)).into_owned());
                let dist = ev
                    .iter()
                    .flat_map(|m| cluster.iter().map(move |l| (l - m).norm()))
                    .fold(f64::INFINITY, f64::min);
                if dist < best_dist {
                    best_dist = dist;
                    best = j;
                }
                j += nb;
            }
            let best_end = best + block_size_at(&s, best);
            let target = k + p;
            if best == target {
                p = best_end - k;
            } else {
                match move_block_up(&mut s, &mut [&mut x, &mut y], best, target) {
                    // The moved block now ends at target + its size; both are the same eigenvalues.
                    Ok(()) => p += best_end - best,
                    // A refused swap leaves a valid Schur form with the same eigenvalues in
                    // k..best_end: merge them all.
                    Err(_) => p = best_end - k,
                }
            }
        }
        blocks.push((k, p));
        k += p;
    }
    // Exact zeros outside the blocks (decoupling zeroed S12 as it went; below the diagonal blocks
    // S is quasi triangular, so this only clears what is already zero).
    let mut a_bd = Mat::zeros(n, n);
    for &(k, p) in &blocks {
        a_bd.view_mut((k, k), (p, p))
            .copy_from(&s.view((k, k), (p, p)));
    }
    // 4. Column equilibration: T <- T E, T^-1 <- E^-1 T^-1, A_bd <- E^-1 A_bd E.
    for j in 0..n {
        let nrm = x.column(j).norm();
        if nrm > 0.0 && nrm.is_finite() {
            x.column_mut(j).unscale_mut(nrm);
            y.column_mut(j).scale_mut(nrm);
            a_bd.row_mut(j).scale_mut(nrm);
            a_bd.column_mut(j).unscale_mut(nrm);
        }
    }
    let cond = condition_number(&x);
    let mut xr = x.clone();
    for mut row in xr.row_iter_mut() {
        let nrm = row.norm();
        if nrm > 0.0 {
            row.unscale_mut(nrm);
        }
    }
    let cond_scaled = condition_number(&xr);
    Ok(BlockDiagonalMatrix {
        a: a_bd,
        blocks,
        transform: x,
        inverse: y.transpose(),
        cond,
        cond_scaled,
    })
}

/// Block-diagonal realisation of `sys` (see [`block_diagonal_matrix`]); the frequency response is
/// unchanged.
pub fn block_diagonalize<T: TimeDomain>(
    sys: &StateSpace<T>,
    cond_max: f64,
) -> Result<BlockDiagonal<T>, LtiError> {
    let bd = block_diagonal_matrix(sys.a(), cond_max)?;
    let b = &bd.inverse * sys.b();
    let c = sys.c() * &bd.transform;
    let names: Vec<String> = (1..=sys.n_states()).map(|i| format!("z{i}")).collect();
    let system = sys
        .with_matrices(bd.a, b, c, sys.d().clone())?
        .with_state_names(&names)?;
    Ok(BlockDiagonal {
        system,
        blocks: bd.blocks,
        transform: bd.transform,
        cond: bd.cond,
        cond_scaled: bd.cond_scaled,
    })
}

/// Ratio of the extreme singular values (infinite for a singular matrix, 1 for an empty one).
fn condition_number(t: &Mat) -> f64 {
    if t.nrows() == 0 {
        return 1.0;
    }
    let (_, sv, _) = super::linalg::jacobi_svd(t);
    let (hi, lo) = (sv[0], sv[sv.len() - 1]);
    if lo > 0.0 {
        hi / lo
    } else {
        f64::INFINITY
    }
}

/// Diagonal scaling `d` (powers of 2) balancing the off-diagonal row and column 2-norms of
/// `D^-1 A D` (LAPACK 3.12 `dgebal`, job 'S').
fn balance_scaling(a: &Mat) -> Vec<f64> {
    let n = a.nrows();
    let mut d = vec![1.0f64; n];
    let mut m = a.clone();
    const FACTOR: f64 = 0.95;
    const RADIX: f64 = 2.0;
    // dgebal's overflow guards: keep the scaled quantities well inside the exponent range.
    let sfmin = f64::MIN_POSITIVE / (2.0 * f64::EPSILON);
    let sfmax = 1.0 / sfmin;
    for _sweep in 0..100 {
        let mut noconv = false;
        for i in 0..n {
            let mut c = (0..n)
                .filter(|&j| j != i)
                .map(|j| m[(j, i)] * m[(j, i)])
                .sum::<f64>()
                .sqrt();
            let mut r = (0..n)
                .filter(|&j| j != i)
                .map(|j| m[(i, j)] * m[(i, j)])
                .sum::<f64>()
                .sqrt();
            if c == 0.0 || r == 0.0 {
                continue;
            }
            let mut g = r / RADIX;
            let mut f = 1.0f64;
            let s = c + r;
            while c < g && f.max(c) < sfmax && r.min(g) > sfmin {
                f *= RADIX;
                c *= RADIX;
                r /= RADIX;
                g /= RADIX;
            }
            g = c / RADIX;
            while g >= r && r < sfmax && f.min(c).min(g) > sfmin {
                f /= RADIX;
                c /= RADIX;
                g /= RADIX;
                r *= RADIX;
            }
            if c + r >= FACTOR * s {
                continue;
            }
            if f < 1.0 && d[i] < 1.0 && f * d[i] <= sfmin {
                continue;
            }
            if f > 1.0 && d[i] > 1.0 && d[i] >= sfmax / f {
                continue;
            }
            d[i] *= f;
            noconv = true;
            m.row_mut(i).unscale_mut(f);
            m.column_mut(i).scale_mut(f);
        }
        if !noconv {
            break;
        }
    }
    d
}

/// Solves `T11 X - X T22 = C` for quasi upper triangular `T11` (p x p) and `T22` (q x q) by
/// Bartels–Stewart back substitution over their 1x1/2x2 diagonal blocks (Bartels & Stewart 1972,
/// Comm. ACM 15(9):820-826): block row `i` of `T11` from the bottom, block column `j` of `T22` from
/// the left,
/// `T11_ii X_ij - X_ij T22_jj = C_ij - sum_{k>i} T11_ik X_kj + sum_{l<j} X_il T22_lj`.
///
/// Returns `None` as soon as `||X||_F` exceeds `bound` or an entry is not finite (nearly common
/// eigenvalues); pass `f64::INFINITY` to always get the solution of the (pivot-perturbed,
/// see [`small_sylvester`]) system.
pub(crate) fn solve_quasi_triangular_sylvester(
    t11: &Mat,
    t22: &Mat,
    c: &Mat,
    bound: f64,
) -> Option<Mat> {
    let (p, q) = (t11.nrows(), t22.nrows());
    assert_eq!(
        c.shape(),
        (p, q),
        "Sylvester right-hand side must be {p}x{q}"
    );
    let rb = quasi_blocks(t11);
    let cb = quasi_blocks(t22);
    let mut x = Mat::zeros(p, q);
    let mut norm2 = 0.0;
    let bound2 = bound * bound;
    for &(cj, nj) in &cb {
        for &(ri, ni) in rb.iter().rev() {
            let mut rhs = c.view((ri, cj), (ni, nj)).into_owned();
            let below = ri + ni;
            if below < p {
                rhs -=
                    t11.view((ri, below), (ni, p - below)) * x.view((below, cj), (p - below, nj));
            }
            if cj > 0 {
                rhs += x.view((ri, 0), (ni, cj)) * t22.view((0, cj), (cj, nj));
            }
            let a = t11.view((ri, ri), (ni, ni)).into_owned();
            let b = t22.view((cj, cj), (nj, nj)).into_owned();
            let (blk, _scale) = small_sylvester(&a, &b, &rhs);
            norm2 += blk.norm_squared();
            if norm2.is_nan() || norm2 > bound2 {
                return None;
            }
            x.view_mut((ri, cj), (ni, nj)).copy_from(&blk);
        }
    }
    Some(x)
}

/// Diagonal blocks of a quasi triangular matrix as `(first row, size)`.
fn quasi_blocks(t: &Mat) -> Vec<(usize, usize)> {
    let mut out = Vec::new();
    let mut k = 0;
    while k < t.nrows() {
        let nb = block_size_at(t, k);
        out.push((k, nb));
        k += nb;
    }
    out
}

#[cfg(test)]
mod tests {
    use super::super::schur::tests::Rng;
    use super::super::{Continuous, Discrete};
    use super::*;
    use nalgebra::{dmatrix, Complex};

    /// Quasi upper triangular matrix with the given spectrum ((re, 0): 1x1 block, (re, im): a
    /// 2x2 block with eigenvalues re +- i im) and random coupling above the blocks scaled by `c`.
    fn quasi_triangular(blocks: &[(f64, f64)], c: f64, rng: &mut Rng) -> Mat {
        let n: usize = blocks.iter().map(|b| if b.1 == 0.0 { 1 } else { 2 }).sum();
        let mut t = Mat::zeros(n, n);
        let mut k = 0;
        for &(re, im) in blocks {
            if im == 0.0 {
                t[(k, k)] = re;
                k += 1;
            } else {
                t[(k, k)] = re;
                t[(k + 1, k + 1)] = re;
                t[(k, k + 1)] = 2.0 * im;
                t[(k + 1, k)] = -im / 2.0;
                k += 2;
            }
        }
        for i in 0..n {
            for j in i + 1..n {
                if t[(i, j)] == 0.0 && !(j == i + 1 && t[(j, i)] != 0.0) {
                    t[(i, j)] = c * rng.uniform();
                }
            }
        }
        t
    }

    /// Random similarity with moderate condition number.
    fn mixing(n: usize, rng: &mut Rng) -> Mat {
        Mat::identity(n, n) + rng.matrix(n, n) * (0.5 / (n as f64).sqrt())
    }

    fn check_block_structure(a: &Mat, blocks: &[(usize, usize)]) {
        let n = a.nrows();
        let mut owner = vec![usize::MAX; n];
        let mut next = 0;
        for (b, &(k, p)) in blocks.iter().enumerate() {
            assert_eq!(k, next, "blocks must tile 0..n");
            for o in owner.iter_mut().skip(k).take(p) {
                *o = b;
            }
            next = k + p;
        }
        assert_eq!(next, n);
        for i in 0..n {
            for j in 0..n {
                if owner[i] != owner[j] || i > j + 1 {
                    assert_eq!(a[(i, j)], 0.0, "A_bd({i},{j}) must be exactly zero");
                }
            }
        }
    }

    /// Relative frequency-response difference at a few points (s = j w or z = e^{j w dt}).
    fn max_rel_response_error<T: TimeDomain>(g: &StateSpace<T>, h: &StateSpace<T>) -> f64 {
        let mut worst: f64 = 0.0;
        for &w in &[0.0, 0.03, 0.7, 2.0, 11.0, 13.0, 90.0] {
            let z = match g.time().sample_time() {
                None => Complex::new(0.0, w),
                Some(dt) => Complex::from_polar(1.0, w * dt),
            };
            let (a, b) = (g.eval_dense(z), h.eval_dense(z));
            worst = worst.max((&a - &b).norm() / a.norm().max(1e-300));
        }
        worst
    }

    /// 2x2 upper triangular [a b; 0 d]: the decoupling solution is X = b / (d - a) (from
    /// (a - d) X = -b), so the split is accepted iff |X| <= cond_max, and after column
    /// equilibration T has unit columns e1 and (X, 1)/sqrt(1 + X^2), whose condition number is
    /// |X| + sqrt(1 + X^2) (singular values sqrt(1 +- cos angle), elementary algebra).
    #[test]
    fn two_by_two_known_decoupling() {
        let a = dmatrix![-1.0, 3.0; 0.0, -1.5];
        let x: f64 = 3.0 / (-1.5 - -1.0);
        let bd = block_diagonal_matrix(&a, 10.0).unwrap();
        assert_eq!(bd.blocks, vec![(0, 1), (1, 1)]);
        assert!(
            (bd.cond - (x.abs() + (1.0 + x * x).sqrt())).abs() < 1e-12,
            "{}",
            bd.cond
        );
        let mut diag = [bd.a[(0, 0)], bd.a[(1, 1)]];
        diag.sort_by(|p, q| p.partial_cmp(q).unwrap());
        assert_eq!(diag, [-1.5, -1.0]);
        assert_eq!(bd.a[(0, 1)], 0.0);
        assert!((&bd.transform * &bd.inverse - Mat::identity(2, 2)).norm() < 1e-14);
        assert!((&bd.inverse * &a * &bd.transform - &bd.a).norm() < 1e-13);
        // |X| = 6 > 5: refused, one block, T orthogonal.
        let bd = block_diagonal_matrix(&a, 5.0).unwrap();
        assert_eq!(bd.blocks, vec![(0, 2)]);
        assert!((bd.cond - 1.0).abs() < 1e-12);
    }

    /// Well-separated real and complex eigenvalues: every block is 1x1 or a 2x2 complex pair,
    /// the response is unchanged, and cond(T) is moderate.
    #[test]
    fn well_separated_spectrum_gives_small_blocks() {
        let mut rng = Rng(31);
        let spec = [
            (-1.0, 0.0),
            (-2.0, 3.0),
            (-5.0, 0.0),
            (-0.3, 8.0),
            (-9.0, 0.0),
            (-20.0, 1.0),
            (-40.0, 0.0),
        ];
        let t = quasi_triangular(&spec, 1.0, &mut rng);
        let n = t.nrows();
        let v = mixing(n, &mut rng);
        let a = &v * t * v.clone().try_inverse().unwrap();
        let sys = StateSpace::new(
            a,
            rng.matrix(n, 2),
            rng.matrix(3, n),
            rng.matrix(3, 2),
            Continuous,
        )
        .unwrap();
        let bd = block_diagonalize(&sys, 1e3).unwrap();
        check_block_structure(bd.system.a(), &bd.blocks);
        assert_eq!(bd.blocks.len(), spec.len(), "{:?}", bd.blocks);
        for &(k, p) in &bd.blocks {
            let ev = eigenvalues_of_schur(&bd.system.a().view((k, k), (p, p)).into_owned());
            assert!(
                p == 1 || ev[0].im != 0.0,
                "a 2x2 block must be a complex pair"
            );
        }
        let e = max_rel_response_error(&sys, &bd.system);
        assert!(e < 1e-9, "response error {e:e}");
        assert!(bd.cond < 1e4, "cond {}", bd.cond);
        assert_eq!(bd.system.states()[0], "z1");
        assert_eq!(bd.system.inputs(), sys.inputs());
    }

    /// An aircraft-like plant: the Wagner/Roger aerodynamic lag eigenvalue -12.2 repeated 8 times,
    /// coupled by random upper triangular entries (a defective cluster, eigenvector condition
    /// number ~ 1e13 in the real plant), plus structural modes. The cluster must stay in one block
    /// of size 8 and the response must be reproduced to 1e-9.
    #[test]
    fn repeated_lag_cluster_stays_together() {
        let mut rng = Rng(8);
        let mut spec = vec![(-0.8, 6.0), (-1.5, 18.0), (-0.05, 0.0), (-3.0, 40.0)];
        spec.extend(std::iter::repeat_n((-12.2, 0.0), 8));
        spec.push((-60.0, 0.0));
        let t = quasi_triangular(&spec, 2.0, &mut rng);
        let n = t.nrows();
        let v = mixing(n, &mut rng);
        let a = &v * t * v.clone().try_inverse().unwrap();
        let sys = StateSpace::new(
            a,
            rng.matrix(n, 3),
            rng.matrix(4, n),
            Mat::zeros(4, 3),
            Continuous,
        )
        .unwrap();
        let bd = block_diagonalize(&sys, 1e3).unwrap();
        check_block_structure(bd.system.a(), &bd.blocks);
        let mut sizes: Vec<usize> = bd.blocks.iter().map(|b| b.1).collect();
        sizes.sort_unstable();
        assert_eq!(*sizes.last().unwrap(), 8, "blocks {:?}", bd.blocks);
        let big = bd.blocks.iter().find(|b| b.1 == 8).unwrap();
        let ev = eigenvalues_of_schur(&bd.system.a().view((big.0, big.0), (8, 8)).into_owned());
        let mean: Complex<f64> = ev.iter().sum::<Complex<f64>>() / 8.0;
        assert!(
            (mean.re + 12.2).abs() < 1e-9 && mean.im.abs() < 1e-9,
            "cluster mean {mean}"
        );
        assert_eq!(bd.blocks.len(), 4 + 1 + 1, "{:?}", bd.blocks);
        let e = max_rel_response_error(&sys, &bd.system);
        assert!(e < 1e-9, "response error {e:e}");
        assert!(bd.cond < 1e5, "cond {}", bd.cond);
        // Row equilibration can only help, up to the sqrt(n) factor of van der Sluis' theorem.
        assert!(bd.cond_scaled >= 1.0 && bd.cond_scaled <= bd.cond * (n as f64).sqrt());
        // The reported condition number is that of the returned transformation.
        let sv = bd.transform.clone().svd(false, false).singular_values;
        assert!(
            (bd.cond - sv.max() / sv.min()).abs() < 1e-9 * bd.cond,
            "Jacobi vs nalgebra singular values"
        );
    }

    /// Seeded property test over random continuous and discrete systems, some with a repeated
    /// eigenvalue cluster: structure, response to 1e-9 relative, T T^-1 = I, and cond(T) bounded.
    #[test]
    fn random_systems_keep_their_frequency_response() {
        let mut rng = Rng(4242);
        for trial in 0..12 {
            let n = 3 + (rng.next_u64() % 20) as usize;
            let a = if trial % 3 == 2 {
                // Repeated eigenvalue cluster of size 4 inside a random spectrum.
                let mut spec: Vec<(f64, f64)> = (0..n.saturating_sub(4) / 2)
                    .map(|_| (-1.0 - 5.0 * rng.uniform().abs(), 0.0))
                    .collect();
                spec.extend(std::iter::repeat_n((-2.5, 0.0), 4));
                spec.push((-0.7, 2.0));
                let t = quasi_triangular(&spec, 1.0, &mut rng);
                let v = mixing(t.nrows(), &mut rng);
                &v * t * v.clone().try_inverse().unwrap()
            } else {
                rng.matrix(n, n) * 2.0 - Mat::identity(n, n) * 1.5
            };
            let n = a.nrows();
            let (m, p) = (1 + trial % 3, 1 + trial % 2);
            let (b, c, d) = (rng.matrix(n, m), rng.matrix(p, n), rng.matrix(p, m));
            let cond_max = [1e2, 1e3, 1e4][trial % 3];
            if trial % 2 == 0 {
                let sys = StateSpace::new(a.clone(), b, c, d, Continuous).unwrap();
                let bd = block_diagonalize(&sys, cond_max).unwrap();
                check_block_structure(bd.system.a(), &bd.blocks);
                let e = max_rel_response_error(&sys, &bd.system);
                assert!(e < 1e-9, "trial {trial}: response error {e:e}");
                assert!(
                    bd.cond.is_finite() && bd.cond < 1e8,
                    "trial {trial}: cond {}",
                    bd.cond
                );
            } else {
                // Scale into the unit disc for a discrete system (stability is not needed).
                let sys = StateSpace::new(a.clone() * 0.2, b, c, d, Discrete { dt: 0.01 }).unwrap();
                let bd = block_diagonalize(&sys, cond_max).unwrap();
                check_block_structure(bd.system.a(), &bd.blocks);
                let e = max_rel_response_error(&sys, &bd.system);
                assert!(e < 1e-9, "trial {trial}: response error {e:e}");
            }
            let bdm = block_diagonal_matrix(&a, cond_max).unwrap();
            let id = (&bdm.transform * &bdm.inverse - Mat::identity(n, n)).norm();
            assert!(id < 1e-10 * bdm.cond, "trial {trial}: T T^-1 - I = {id:e}");
            let r = (&bdm.inverse * &a * &bdm.transform - &bdm.a).norm() / a.norm();
            assert!(
                r < 1e-11 * bdm.cond,
                "trial {trial}: similarity residual {r:e}"
            );
        }
    }

    /// Quasi-triangular Sylvester solver: residual check on random quasi triangular coefficients
    /// with separated spectra, and refusal when the solution would exceed the bound.
    #[test]
    fn quasi_triangular_sylvester_residual_and_bound() {
        let mut rng = Rng(77);
        let t11 = quasi_triangular(
            &[(1.0, 0.0), (2.0, 1.0), (3.0, 0.0), (1.5, 2.0)],
            1.0,
            &mut rng,
        );
        let t22 = quasi_triangular(&[(-1.0, 3.0), (-2.0, 0.0), (-4.0, 0.0)], 1.0, &mut rng);
        let c = rng.matrix(6, 4);
        let x = solve_quasi_triangular_sylvester(&t11, &t22, &c, f64::INFINITY).unwrap();
        let r = (&t11 * &x - &x * &t22 - &c).norm() / c.norm();
        assert!(r < 1e-14, "residual {r:e}");
        assert!(solve_quasi_triangular_sylvester(&t11, &t22, &c, 0.5 * x.norm()).is_none());
        assert!(solve_quasi_triangular_sylvester(&t11, &t22, &c, 2.0 * x.norm()).is_some());
    }

    /// Balancing: [1 100; 0.01 1] is balanced by D = diag(1, 2^-7) or similar powers of two into
    /// a matrix whose off-diagonal entries agree within a factor 4 (dgebal's radix-2 criterion).
    #[test]
    fn balancing_equalises_row_and_column_norms() {
        let a = dmatrix![1.0, 100.0; 0.01, 1.0];
        let d = balance_scaling(&a);
        assert!(
            d.iter().all(|v| v.log2().fract() == 0.0),
            "powers of two: {d:?}"
        );
        let b01 = a[(0, 1)] * d[1] / d[0];
        let b10 = a[(1, 0)] * d[0] / d[1];
        assert!(b01 / b10 < 4.0 && b10 / b01 < 4.0, "{b01} {b10}");
    }

    #[test]
    fn bad_arguments_are_errors() {
        let a = dmatrix![-1.0, 0.0; 0.0, -2.0];
        assert!(block_diagonal_matrix(&a, 0.5).is_err());
        assert!(block_diagonal_matrix(&a, f64::NAN).is_err());
        assert!(matches!(
            block_diagonal_matrix(&Mat::zeros(2, 3), 10.0),
            Err(LtiError::Dimension { .. })
        ));
        let e = block_diagonal_matrix(&Mat::zeros(0, 0), 10.0).unwrap();
        assert!(e.blocks.is_empty() && e.cond == 1.0);
    }
}
