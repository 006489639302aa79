//! Reordering of a real Schur form: the swap of two adjacent diagonal blocks (LAPACK `dlaexc`,
//! Bai & Demmel 1993), the move of selected eigenvalues to the leading block (`dtrsen`/`dtrexc`)
//! and the small Sylvester solver (`dlasy2`) the swap needs.

use super::blocks::{block_size_at, lartg, rot_cols, rot_rows, standardize_block};
use super::householder::householder_full_q;
use crate::lti::{LtiError, Mat};

/// Swaps the adjacent diagonal blocks `T[j..j+n1, j..j+n1]` and `T[j+n1..j+n1+n2, ..]` (each of
/// size 1 or 2) by an orthogonal similarity, updating `T <- Z^T T Z` and `Q <- Q Z` so that
/// `Q T Q^T` is unchanged (LAPACK `dlaexc`).
///
/// Errors: bad block description (`Precondition`), mismatched shapes (`Dimension`), or a swap that
/// fails the stability tests (`Precondition`; `Q` and `T` are left unchanged): the swapped block
/// would carry a backward error above about 10 eps ||block||, which happens when the two blocks
/// have close eigenvalues relative to their non-normality (the Sylvester equation is ill-conditioned).
pub fn swap_blocks(
    q: &mut Mat,
    t: &mut Mat,
    j: usize,
    n1: usize,
    n2: usize,
) -> Result<(), LtiError> {
    check_pair(q, t)?;
    swap_blocks_with(t, &mut [q], j, n1, n2)
}

/// [`swap_blocks`] applying the orthogonal `Z` to the columns of every matrix in `qs` (each with
/// `T`'s column count), e.g. a transformation and the transpose of its inverse.
pub(crate) fn swap_blocks_with(
    t: &mut Mat,
    qs: &mut [&mut Mat],
    j: usize,
    n1: usize,
    n2: usize,
) -> Result<(), LtiError> {
    let n = t.nrows();
    if !(1..=2).contains(&n1) || !(1..=2).contains(&n2) || j + n1 + n2 > n {
        return Err(LtiError::Precondition(format!(
            "swap_blocks: blocks of sizes {n1} and {n2} at row {j} do not fit in a {n}x{n} Schur form"
        )));
    }
    if block_size_at(t, j) != n1
        || block_size_at(t, j + n1) != n2
        || (j > 0 && t[(j, j - 1)] != 0.0)
    {
        return Err(LtiError::Precondition(format!(
            "swap_blocks: T does not have diagonal blocks of sizes {n1} and {n2} at row {j}"
        )));
    }
    if n1 == 1 && n2 == 1 {
        // dlaexc, two 1x1 blocks: the Givens rotation taking [t12; t22 - t11] to [r; 0] maps the
        // eigenvector of t22 onto e1. Never rejected.
        let (t11, t22) = (t[(j, j)], t[(j + 1, j + 1)]);
        let (cs, sn) = lartg(t[(j, j + 1)], t22 - t11);
        rot_rows(t, j, j + 1, j + 2, n, cs, sn);
        rot_cols(t, j, j + 1, 0, j, cs, sn);
        for q in qs.iter_mut() {
            let rows = q.nrows();
            rot_cols(q, j, j + 1, 0, rows, cs, sn);
        }
        t[(j, j)] = t22;
        t[(j + 1, j + 1)] = t11;
        return Ok(());
    }
    let nd = n1 + n2;
    let d = t.view((j, j), (nd, nd)).into_owned();
    let eps = f64::EPSILON;
    let smlnum = f64::MIN_POSITIVE / eps;
    let dnorm = d.amax();
    let thresh = (10.0 * eps * dnorm).max(smlnum);
    // Solve T11 X - X T22 = scale T12; the columns of [-X; scale I] span the invariant subspace of
    // the trailing block (Bai & Demmel 1993, Eq. 2.3).
    let t11 = d.view((0, 0), (n1, n1)).into_owned();
    let t22 = d.view((n1, n1), (n2, n2)).into_owned();
    let t12 = d.view((0, n1), (n1, n2)).into_owned();
    let (x, scale) = small_sylvester(&t11, &t22, &t12);
    let mut basis = Mat::zeros(nd, n2);
    basis.view_mut((0, 0), (n1, n2)).copy_from(&(-&x));
    for i in 0..n2 {
        basis[(n1 + i, i)] = scale;
    }
    let z = householder_full_q(&basis);
    let mut dp = z.transpose() * &d * &z;
    // Weak test (dlaexc): the new lower-left block must vanish.
    let mut weak = dp.view((n2, 0), (n1, n2)).amax();
    // The 1x1 eigenvalue must not move (dlaexc tests |D33 - T11| resp. |D11 - T33|).
    if n1 == 1 {
        weak = weak.max((dp[(nd - 1, nd - 1)] - t11[(0, 0)]).abs());
    }
    if n2 == 1 {
        weak = weak.max((dp[(0, 0)] - t22[(0, 0)]).abs());
    }
    dp.view_mut((n2, 0), (n1, n2)).fill(0.0);
    // Strong test (Bai & Demmel 1993 §4): the swapped block, with its lower-left block zeroed,
    // must transform back to the original block up to a small backward error.
    let strong = (&z * &dp * z.transpose() - &d).norm();
    let strong_thresh = (20.0 * eps * d.norm()).max(smlnum);
    if weak > thresh || strong > strong_thresh || !weak.is_finite() || !strong.is_finite() {
        return Err(LtiError::Precondition(format!(
            "swap_blocks: swapping the {n1}x{n1} and {n2}x{n2} blocks at row {j} was rejected as \
             ill-conditioned (close eigenvalues or strongly non-normal blocks); weak residual {weak:.3e}, strong \
             residual {strong:.3e}"
        )));
    }
    // Accept: apply Z to the whole of T and Q.
    let rows = t.view((j, j), (nd, n - j)).into_owned();
    t.view_mut((j, j), (nd, n - j))
        .copy_from(&(z.transpose() * rows));
    let cols = t.view((0, j), (j + nd, nd)).into_owned();
    t.view_mut((0, j), (j + nd, nd)).copy_from(&(cols * &z));
    t.view_mut((j + n2, j), (n1, n2)).fill(0.0);
    for q in qs.iter_mut() {
        let rows = q.nrows();
        let qc = q.view((0, j), (rows, nd)).into_owned();
        q.view_mut((0, j), (rows, nd)).copy_from(&(qc * &z));
    }
    if n2 == 1 {
        t[(j, j)] = t22[(0, 0)];
    }
    if n1 == 1 {
        t[(j + nd - 1, j + nd - 1)] = t11[(0, 0)];
    }
    if n2 == 2 {
        standardize_block(t, qs, j);
    }
    if n1 == 2 {
        standardize_block(t, qs, j + n2);
    }
    Ok(())
}

/// Reorders a real Schur decomposition so that the selected eigenvalues form the leading diagonal
/// block of `T` (LAPACK `dtrsen`), keeping `Q T Q^T` unchanged.
///
/// `select[k]` refers to the eigenvalue at diagonal position `k` of the input `T`; a 2x2 block is
/// selected when either of its two positions is. The relative order of the selected blocks and of
/// the unselected blocks is kept. Returns an error if a swap is refused as ill-conditioned (see
/// [`swap_blocks`]); `Q`, `T` then hold a valid, partially reordered decomposition.
pub fn reorder_schur(q: &mut Mat, t: &mut Mat, select: &[bool]) -> Result<(), LtiError> {
    check_pair(q, t)?;
    let n = t.nrows();
    if select.len() != n {
        return Err(LtiError::Dimension {
            matrix: "select (reorder_schur)",
            expected: (n, 1),
            got: (select.len(), 1),
        });
    }
    let mut ks = 0;
    let mut k = 0;
    while k < n {
        // Blocks at positions >= k are untouched so far: their sizes are the original ones.
        let nb = block_size_at(t, k);
        let chosen = select[k] || (nb == 2 && select[k + 1]);
        if chosen {
            if k != ks {
                move_block_up(t, &mut [q], k, ks)?;
            }
            ks += nb;
        }
        k += nb;
    }
    Ok(())
}

/// Moves the block starting at `from` up to start at `to` by adjacent swaps (LAPACK `dtrexc`),
/// applying every swap to the matrices in `qs` as [`swap_blocks_with`] does. On error the swaps done
/// so far stay applied (a valid reordering of the blocks in `to..` up to the moved block's end).
pub(crate) fn move_block_up(
    t: &mut Mat,
    qs: &mut [&mut Mat],
    from: usize,
    to: usize,
) -> Result<(), LtiError> {
    let mut here = from;
    let nb = block_size_at(t, here);
    while here > to {
        let nbnext = if here >= 2 && t[(here - 1, here - 2)] != 0.0 {
            2
        } else {
            1
        };
        swap_blocks_with(t, qs, here - nbnext, nbnext, nb)?;
        here -= nbnext;
        if nb == 2 && t[(here + 1, here)] == 0.0 {
            // The moving 2x2 block split into two real eigenvalues: move them one by one (dtrexc).
            if here > to {
                move_block_up(t, qs, here, to)?;
            }
            if here + 1 > to + 1 {
                move_block_up(t, qs, here + 1, to + 1)?;
            }
            return Ok(());
        }
    }
    Ok(())
}

fn check_pair(q: &Mat, t: &Mat) -> Result<(), LtiError> {
    let n = t.nrows();
    if t.ncols() != n {
        return Err(LtiError::Dimension {
            matrix: "T (Schur form)",
            expected: (n, n),
            got: t.shape(),
        });
    }
    if q.shape() != (n, n) {
        return Err(LtiError::Dimension {
            matrix: "Q (Schur vectors)",
            expected: (n, n),
            got: q.shape(),
        });
    }
    Ok(())
}

/// Solves `T11 X - X T22 = scale * B` for small `T11` (n1 x n1) and `T22` (n2 x n2), n1, n2 <= 2
/// (the problem of LAPACK `dlasy2` with ISGN = -1), by Gaussian elimination with complete pivoting
/// on the Kronecker form `(I (x) T11 - T22^T (x) I) vec X = vec B`. Tiny pivots are replaced by
/// `smin = max(eps * max|T|, smlnum)` as in `dlasy2`, so the result is always finite; `scale` is 1.
pub(crate) fn small_sylvester(t11: &Mat, t22: &Mat, b: &Mat) -> (Mat, f64) {
    let (n1, n2) = (t11.nrows(), t22.nrows());
    let nk = n1 * n2;
    let mut k = [[0.0f64; 5]; 4];
    for j in 0..n2 {
        for i in 0..n1 {
            let row = i + j * n1;
            for jj in 0..n2 {
                for ii in 0..n1 {
                    let col = ii + jj * n1;
                    let mut v = 0.0;
                    if jj == j {
                        v += t11[(i, ii)];
                    }
                    if ii == i {
                        v -= t22[(jj, j)];
                    }
                    k[row][col] = v;
                }
            }
            k[row][4] = b[(i, j)];
        }
    }
    let eps = f64::EPSILON;
    let smin = (eps * t11.amax().max(t22.amax())).max(f64::MIN_POSITIVE / eps);
    let mut colperm = [0usize, 1, 2, 3];
    for p in 0..nk {
        let (mut pr, mut pc, mut best) = (p, p, -1.0);
        for (r, krow) in k.iter().enumerate().take(nk).skip(p) {
            for (c, &v) in krow.iter().enumerate().take(nk).skip(p) {
                if v.abs() > best {
                    best = v.abs();
                    pr = r;
                    pc = c;
                }
            }
        }
        k.swap(p, pr);
        for krow in k.iter_mut() {
            krow.swap(p, pc);
        }
        colperm.swap(p, pc);
        if k[p][p].abs() < smin {
            k[p][p] = if k[p][p] < 0.0 { -smin } else { smin };
        }
        for r in p + 1..nk {
            let f = k[r][p] / k[p][p];
            let (top, bottom) = k.split_at_mut(r);
            for (dst, src) in bottom[0][p..].iter_mut().zip(&top[p][p..]) {
                *dst -= f * src;
            }
        }
    }
    let mut y = [0.0f64; 4];
    for p in (0..nk).rev() {
        let mut s = k[p][4];
        for c in p + 1..nk {
            s -= k[p][c] * y[c];
        }
        y[p] = s / k[p][p];
    }
    let mut x = Mat::zeros(n1, n2);
    for p in 0..nk {
        let idx = colperm[p];
        x[(idx % n1, idx / n1)] = y[p];
    }
    (x, 1.0)
}

#[cfg(test)]
mod tests {
    use super::super::blocks::eigenvalues_of_schur;
    use super::super::qr::real_schur;
    use super::super::test_support::{assert_same_spectrum, check_schur, Rng};
    use super::*;
    use nalgebra::{dmatrix, Complex};

    /// Builds a quasi triangular T with prescribed blocks: each entry (re, im) is a 1x1 block (im =
    /// 0) or a standard 2x2 block [re w; -im^2/w re] with eigenvalues re +- i im.
    fn quasi_triangular(blocks: &[(f64, f64)], rng: &mut Rng) -> Mat {
        let n: usize = blocks.iter().map(|b| if b.1 == 0.0 { 1 } else { 2 }).sum();
        let mut t = Mat::zeros(n, n);
        let mut k = 0;
        for &(re, im) in blocks {
            if im == 0.0 {
                t[(k, k)] = re;
                for j in k + 1..n {
                    t[(k, j)] = rng.uniform();
                }
                k += 1;
            } else {
                let w = 1.5 * im;
                t[(k, k)] = re;
                t[(k + 1, k + 1)] = re;
                t[(k, k + 1)] = w;
                t[(k + 1, k)] = -im * im / w;
                for j in k + 2..n {
                    t[(k, j)] = rng.uniform();
                    t[(k + 1, j)] = rng.uniform();
                }
                k += 2;
            }
        }
        t
    }

    /// Every combination of block sizes: the two blocks' eigenvalues exchange places exactly as
    /// prescribed when T was built.
    #[test]
    fn swap_blocks_exchanges_all_size_combinations() {
        let mut rng = Rng(11);
        for (n1, n2) in [(1, 1), (1, 2), (2, 1), (2, 2)] {
            let b1 = if n1 == 1 { (-1.0, 0.0) } else { (-1.0, 2.0) };
            let b2 = if n2 == 1 { (3.0, 0.0) } else { (0.5, 1.0) };
            let blocks = [(0.7, 0.0), b1, b2, (-4.0, 0.0)];
            let t0 = quasi_triangular(&blocks, &mut rng);
            let n = t0.nrows();
            let (mut q, mut t) = (Mat::identity(n, n), t0.clone());
            swap_blocks(&mut q, &mut t, 1, n1, n2).unwrap();
            check_schur(&t0, &q, &t, 1e-13);
            let ev = eigenvalues_of_schur(&t);
            let ev0 = eigenvalues_of_schur(&t0);
            // New order: [0.7], block 2, block 1, [-4].
            assert_same_spectrum(&ev[1..1 + n2], &ev0[1 + n1..1 + n1 + n2], 1e-13);
            assert_same_spectrum(&ev[1 + n2..1 + n1 + n2], &ev0[1..1 + n1], 1e-13);
            assert_eq!(ev[0], ev0[0]);
            assert_eq!(ev[n - 1], ev0[n - 1]);
        }
    }

    #[test]
    fn swap_blocks_rejects_a_bad_block_description() {
        let mut rng = Rng(3);
        let t0 = quasi_triangular(&[(1.0, 0.0), (2.0, 1.0), (3.0, 0.0)], &mut rng);
        let (mut q, mut t) = (Mat::identity(4, 4), t0.clone());
        assert!(swap_blocks(&mut q, &mut t, 0, 1, 1).is_err()); // position 1 starts a 2x2 block
        assert!(swap_blocks(&mut q, &mut t, 2, 1, 1).is_err()); // splits the 2x2 block
        assert!(swap_blocks(&mut q, &mut t, 3, 1, 1).is_err()); // out of range
        assert_eq!(t, t0);
    }

    /// Strongly non-normal blocks [1 1e6; -1e-6 1] (eigenvalues 1 +- i) and [2 1e6; -1e-6 2]
    /// (2 +- i) coupled by T12 = [sin 1, sin 1.37; sin 2.11, sin 2.48]: LAPACK `dtrexc` refuses this
    /// swap too (info = 1; independent scipy 1.17 `lapack.dtrexc` computation). During development
    /// our accept/reject decisions matched `dtrexc` on all 18432 cases of a grid over block sizes,
    /// eigenvalue gaps, non-normality and coupling. A refused swap leaves Q and T untouched.
    #[test]
    fn ill_conditioned_swap_is_refused_like_lapack() {
        let mut t0 = Mat::zeros(4, 4);
        t0.view_mut((0, 0), (2, 2))
            .copy_from(&dmatrix![1.0, 1e6; -1e-6, 1.0]);
        t0.view_mut((2, 2), (2, 2))
            .copy_from(&dmatrix![2.0, 1e6; -1e-6, 2.0]);
        for i in 0..2 {
            for j in 0..2 {
                t0[(i, 2 + j)] = (1.0 + (i * 3 + j) as f64 * 0.37).sin();
            }
        }
        let (mut q, mut t) = (Mat::identity(4, 4), t0.clone());
        let e = swap_blocks(&mut q, &mut t, 0, 2, 2).unwrap_err();
        assert!(e.to_string().contains("rejected"), "{e}");
        assert_eq!(t, t0);
        assert_eq!(q, Mat::identity(4, 4));
        // The same blocks with moderate non-normality (1e3 instead of 1e6) swap fine (dtrexc: info 0).
        t0[(0, 1)] = 1e3;
        t0[(1, 0)] = -1e-3;
        t0[(2, 3)] = 1e3;
        t0[(3, 2)] = -1e-3;
        let (mut q, mut t) = (Mat::identity(4, 4), t0.clone());
        swap_blocks(&mut q, &mut t, 0, 2, 2).unwrap();
        check_schur(&t0, &q, &t, 1e-13);
        assert_same_spectrum(
            &eigenvalues_of_schur(&t)[..2],
            &[Complex::new(2.0, 1.0), Complex::new(2.0, -1.0)],
            1e-9,
        );
    }

    #[test]
    fn reorder_moves_the_selected_eigenvalues_to_the_top() {
        let mut rng = Rng(2024);
        for trial in 0..20 {
            let n = 6 + trial % 9;
            let a = rng.matrix(n, n);
            let (mut q, mut t) = real_schur(&a);
            let ev0 = eigenvalues_of_schur(&t);
            // Random selection, the same for both members of a pair.
            let mut select = vec![false; n];
            let mut k = 0;
            while k < n {
                let s = rng.uniform() > 0.0;
                let nb = block_size_at(&t, k);
                for sel in select.iter_mut().skip(k).take(nb) {
                    *sel = s;
                }
                k += nb;
            }
            let chosen: Vec<_> = (0..n).filter(|&i| select[i]).map(|i| ev0[i]).collect();
            let rest: Vec<_> = (0..n).filter(|&i| !select[i]).map(|i| ev0[i]).collect();
            reorder_schur(&mut q, &mut t, &select).unwrap();
            check_schur(&a, &q, &t, 1e-12);
            let ev = eigenvalues_of_schur(&t);
            let m = chosen.len();
            assert_same_spectrum(&ev[..m], &chosen, 1e-10);
            assert_same_spectrum(&ev[m..], &rest, 1e-10);
            // The leading m columns of Q span an invariant subspace: A Q1 = Q1 T11.
            let q1 = q.columns(0, m).into_owned();
            let r = (&a * &q1 - &q1 * t.view((0, 0), (m, m))).norm();
            assert!(
                r < 1e-12 * a.norm() * n as f64,
                "invariant subspace residual {r:e}"
            );
        }
    }

    /// A = V D V^-1 with D quasi triangular of known spectrum {1, -2, 1 +- 2i, -3} (by
    /// construction): selecting the stable ones puts exactly {-2, -3} in front.
    #[test]
    fn reorder_selects_known_stable_eigenvalues() {
        let mut rng = Rng(99);
        let d = quasi_triangular(
            &[(1.0, 0.0), (-2.0, 0.0), (1.0, 2.0), (-3.0, 0.0)],
            &mut rng,
        );
        let v = Mat::identity(5, 5) + rng.matrix(5, 5) * 0.3;
        let a = &v * &d * v.clone().try_inverse().unwrap();
        let (mut q, mut t) = real_schur(&a);
        let select: Vec<bool> = eigenvalues_of_schur(&t)
            .iter()
            .map(|l| l.re < 0.0)
            .collect();
        reorder_schur(&mut q, &mut t, &select).unwrap();
        check_schur(&a, &q, &t, 1e-12);
        let ev = eigenvalues_of_schur(&t);
        assert_same_spectrum(
            &ev[..2],
            &[Complex::new(-2.0, 0.0), Complex::new(-3.0, 0.0)],
            1e-10,
        );
        assert_same_spectrum(
            &ev[2..],
            &[
                Complex::new(1.0, 0.0),
                Complex::new(1.0, 2.0),
                Complex::new(1.0, -2.0),
            ],
            1e-10,
        );
    }

    /// small_sylvester against a direct check of the residual for all shapes.
    #[test]
    fn small_sylvester_residuals() {
        let mut rng = Rng(5);
        for (n1, n2) in [(1, 1), (1, 2), (2, 1), (2, 2)] {
            let t11 = rng.matrix(n1, n1) + Mat::identity(n1, n1) * 3.0;
            let t22 = rng.matrix(n2, n2) - Mat::identity(n2, n2) * 3.0;
            let b = rng.matrix(n1, n2);
            let (x, s) = small_sylvester(&t11, &t22, &b);
            let r = (&t11 * &x - &x * &t22 - b * s).norm();
            assert!(r < 1e-14, "{n1}x{n2}: residual {r:e}");
        }
    }
}
