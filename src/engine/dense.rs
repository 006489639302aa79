//! The CPU backend's one dense kernel: `out = A X` or `out += A X`, used runs-contiguous: `A` is a
//! block's signals (48 runs x n states, one row per run), `X` a transposed system matrix (plant
//! `Phi^T` 76 x 76, `C^T` 76 x 8, an MDF's `C^T` 30 x 1, ...). So the vector lanes run along the
//! runs, and every product, however few outputs its system has, runs at full SIMD width.
//!
//! Why not nalgebra's `gemm` (matrixmultiply): at these sizes it spent more time packing operands and
//! allocating packing buffers than multiplying, and its tiny products (1 x 30 times 30 x 32:
//! 0.7 GFLOP/s) dominated a step with MDFs (BENCHMARKS.md). This kernel reads the column-major operands
//! in place and keeps a tile of the result in registers sized to the register file: 24 x 4 f64 or
//! 48 x 4 f32 with AVX-512 (32 registers), 12 x 4 or 24 x 4 with AVX2 + FMA (16 registers), chosen at
//! run time; elsewhere it is plain code (on x86 CPUs without FMA, older than 2013, `mul_add` is a
//! slow library call there). Each tile's rows of `A` are multiplied with all the columns of `X`
//! before the next, so they are read from L1 rather than L2.
//!
//! Every result element is `fma(a[i][k-1], x[k-1], ... fma(a[i][0], x[0], 0))` in the order of k (for
//! products of fewer than 4 columns: 8 interleaved partial sums of that form, added pairwise, unless
//! a single chain is asked for, `gemm_*_chain_ld`), then added to `out` when accumulating, whatever
//! the tile it falls in: a row's result does not depend on which other rows share the block, so a
//! run gives the same bits in any block (and so in any shard). FMA is exactly rounded and lanes are
//! independent, so the vector width chosen at run time does not change the bits either.
//!
//! Beside the products, two element-wise kernels compiled for the same targets: [`Tridiagonal`]
//! segments (the 1 x 1 and 2 x 2 blocks of a block-diagonal system) and the flush of tiny states.

use multiversion::multiversion;

/// One tile: `$r` rows from `i0` times the `$nc` columns of `xg` (column `c` at `c * ldx`, `k` long)
/// into `og` (column `c` at `c * ldo`).
macro_rules! tile {
    ($t:ty, $r:expr, $nc:expr, $d:expr, $a:expr, $xg:expr, $og:expr, $i0:expr, $acc:expr) => {{
        let Dims {
            k, lda, ldx, ldo, ..
        } = $d;
        let xs: [&[$t]; $nc] = std::array::from_fn(|c| &$xg[c * ldx..][..k]);
        let mut s = [[0.0 as $t; $r]; $nc];
        for kk in 0..k {
            let ac: &[$t; $r] = (&$a[kk * lda + $i0..][..$r]).try_into().expect("tile rows");
            for c in 0..$nc {
                let b = xs[c][kk];
                for r in 0..$r {
                    s[c][r] = ac[r].mul_add(b, s[c][r]);
                }
            }
        }
        for (c, sc) in s.iter().enumerate() {
            let o = &mut $og[c * ldo + $i0..][..$r];
            for (ov, &sv) in o.iter_mut().zip(sc) {
                *ov = if $acc { *ov + sv } else { sv };
            }
        }
    }};
}

/// One pass over the rows `i0..` in tiles of `$r` rows (as many as fit), each tile multiplied with
/// every group of 4 columns (and the last group of 1 to 3) before the next tile starts: the tile's
/// `$r x k` panel of `a` stays in L1 while the block's columns stream past it (the plant's `a` of
/// 76 x 76 f64, 46 KB, does not fit a 32 KB L1 whole).
macro_rules! row_pass {
    ($t:ty, $r:expr, $d:expr, $a:expr, $x:expr, $out:expr, $i0:expr, $acc:expr) => {{
        let Dims { m, n, ldx, ldo, .. } = $d;
        let full = n / 4;
        while $i0 + $r <= m {
            for g in 0..full {
                let (xg, og) = (&$x[g * 4 * ldx..], &mut $out[g * 4 * ldo..]);
                tile!($t, $r, 4, $d, $a, xg, og, $i0, $acc);
            }
            if n % 4 > 0 {
                let (xg, og) = (&$x[full * 4 * ldx..], &mut $out[full * 4 * ldo..]);
                match n % 4 {
                    3 => tile!($t, $r, 3, $d, $a, xg, og, $i0, $acc),
                    2 => tile!($t, $r, 2, $d, $a, xg, og, $i0, $acc),
                    _ => tile!($t, $r, 1, $d, $a, xg, og, $i0, $acc),
                }
            }
            $i0 += $r;
        }
    }};
}

/// One pairwise tile: `$r` rows from `i0` of the single column `xj` (`k` long) into `oj`, as 8
/// interleaved partial sums over `k ≡ l (mod 8)`, added pairwise.
macro_rules! pair_tile {
    ($t:ty, $r:expr, $d:expr, $a:expr, $xj:expr, $oj:expr, $i0:expr, $acc:expr) => {{
        let Dims { k, lda, .. } = $d;
        let mut p = [[0.0 as $t; $r]; 8];
        // Term `kl` of the dot products into partial sum `kl mod 8`.
        let add = |p: &mut [[$t; $r]; 8], kl: usize| {
            let b = $xj[kl];
            let ac: &[$t; $r] = (&$a[kl * lda + $i0..][..$r]).try_into().expect("tile rows");
            for r in 0..$r {
                p[kl % 8][r] = ac[r].mul_add(b, p[kl % 8][r]);
            }
        };
        let mut kk = 0;
        while kk + 8 <= k {
            for l in 0..8 {
                add(&mut p, kk + l);
            }
            kk += 8;
        }
        for kl in kk..k {
            add(&mut p, kl);
        }
        let o = &mut $oj[$i0..][..$r];
        for (r, ov) in o.iter_mut().enumerate() {
            let sum = ((p[0][r] + p[4][r]) + (p[1][r] + p[5][r]))
                + ((p[2][r] + p[6][r]) + (p[3][r] + p[7][r]));
            *ov = if $acc { *ov + sum } else { sum };
        }
    }};
}

/// The kernel for one element type and one register file; see the module documentation. `$rmain`
/// rows per tile of the main path, `$rpair` per tile of the pairwise path (one vector register of
/// rows: 8 accumulators).
macro_rules! kernel {
    ($name:ident, $t:ty, $rmain:expr, $rpair:expr, $target:literal) => {
        /// `out (m x n) = a (m x k) * x (k x n)`, or `+=` when `acc`; column-major with the leading
        /// dimensions of `d`, sizes checked by the caller. `chain`: every element a single fma
        /// chain, also for fewer than 4 columns (no pairwise path).
        #[multiversion(targets($target))]
        // `row_pass!` with 1-row tiles writes `i0 + 1 <= m`, the form of the other passes.
        #[allow(clippy::int_plus_one)]
        fn $name(out: &mut [$t], a: &[$t], x: &[$t], d: Dims, acc: bool, chain: bool) {
            let Dims { m, n, ldx, ldo, .. } = d;
            if chain && n <= 2 {
                // One or two columns as chains: tiles twice as tall keep 6 to 12 accumulators
                // busy (a column of 4-wide tiles alone would be latency-bound).
                let mut i0 = 0;
                row_pass!($t, 2 * $rmain, d, a, x, out, i0, acc);
                row_pass!($t, 8, d, a, x, out, i0, acc);
                row_pass!($t, 4, d, a, x, out, i0, acc);
                row_pass!($t, 1, d, a, x, out, i0, acc);
                return;
            }
            if n < 4 && !chain {
                // One, two or three result columns (an MDF's residual, a controller's commands):
                // four-column tiles would waste most of their accumulators, so each column gets 8
                // partial sums along k instead, vectorised along the rows.
                for j in 0..n {
                    let xj = &x[j * ldx..][..d.k];
                    let oj = &mut out[j * ldo..][..m];
                    let mut i0 = 0;
                    while i0 + $rpair <= m {
                        pair_tile!($t, $rpair, d, a, xj, oj, i0, acc);
                        i0 += $rpair;
                    }
                    while i0 < m {
                        pair_tile!($t, 1, d, a, xj, oj, i0, acc);
                        i0 += 1;
                    }
                }
                return;
            }
            let mut i0 = 0;
            row_pass!($t, $rmain, d, a, x, out, i0, acc);
            row_pass!($t, 8, d, a, x, out, i0, acc);
            row_pass!($t, 4, d, a, x, out, i0, acc);
            row_pass!($t, 1, d, a, x, out, i0, acc);
        }
    };
}

/// Sizes and leading dimensions (column strides) of one product `out (m x n) = a (m x k) x (k x n)`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Dims {
    /// Rows of `a` and `out`.
    pub m: usize,
    /// Columns of `a`, rows of `x`.
    pub k: usize,
    /// Columns of `x` and `out`.
    pub n: usize,
    /// Column stride of `a` (>= m).
    pub lda: usize,
    /// Column stride of `x` (>= k).
    pub ldx: usize,
    /// Column stride of `out` (>= m).
    pub ldo: usize,
}

impl Dims {
    /// Contiguous operands.
    pub fn packed((m, k, n): (usize, usize, usize)) -> Self {
        Self {
            m,
            k,
            n,
            lda: m,
            ldx: k,
            ldo: m,
        }
    }

    /// Elements a column-major slice of `rows x cols` with column stride `ld` spans.
    fn span(rows: usize, cols: usize, ld: usize) -> usize {
        if rows == 0 || cols == 0 {
            0
        } else {
            (cols - 1) * ld + rows
        }
    }
}

// Rows of the main register tile, per register file, with 4 columns: three vector registers of
// the type (12 accumulators; AVX2 has 16 registers, AVX-512 32). A tile wider than the register
// file spills its accumulators on every k: the first kernel used the AVX-512 tile (24 x 4 f64 = 24
// registers) on AVX2 too, where it ran at about a third of the FMA peak (issue 11, BENCHMARKS.md).
kernel!(gemm_f64_avx512, f64, 24, 8, "x86_64+avx512f+avx512vl+fma");
kernel!(gemm_f64_avx2, f64, 12, 4, "x86_64+avx2+fma");
kernel!(gemm_f32_avx512, f32, 48, 16, "x86_64+avx512f+avx512vl+fma");
kernel!(gemm_f32_avx2, f32, 24, 8, "x86_64+avx2+fma");

/// Consecutive diagonal blocks of 1 and 2 states of a block-diagonal matrix, starting at state
/// `start`, as three diagonals: `out[start + i] += dg[i] x[i] + lo[i] x[i - 1] + up[i] x[i + 1]`
/// (`lo[0]` and `up[len - 1]` are zero: a block never straddles the segment's ends).
#[derive(Clone, Debug, PartialEq)]
pub struct Tridiagonal<T> {
    /// First state of the segment.
    pub start: usize,
    /// Diagonal.
    pub dg: Vec<T>,
    /// Sub-diagonal (`lo[i]` multiplies state `i - 1`).
    pub lo: Vec<T>,
    /// Super-diagonal (`up[i]` multiplies state `i + 1`).
    pub up: Vec<T>,
}

/// The kernels of a step besides the products, for one element type: compiled for the same targets
/// (the engine's stepping loop itself is built for the baseline x86-64, where `mul_add` is a library
/// call and vectors are two lanes wide).
macro_rules! elementwise {
    ($tri:ident, $flush:ident, $flush_sum:ident, $t:ty) => {
        /// `out[seg] += T x[seg]` for every run and every segment of `segs`, in the runs-contiguous
        /// layout (state `i` of the `nb` runs at `i * nb..(i + 1) * nb` in `x` and `out`); each
        /// element `fma(up, x[i + 1], fma(lo, x[i - 1], dg x[i]))`, vectorised along the runs.
        #[multiversion(targets("x86_64+avx512f+avx512vl+fma", "x86_64+avx2+fma"))]
        pub fn $tri(out: &mut [$t], x: &[$t], nb: usize, segs: &[Tridiagonal<$t>]) {
            if nb == 0 {
                return;
            }
            // The body for `$n` runs: the literal 48 (the default block: fixed-length loops,
            // unrolled, no bounds checks) or any `nb`.
            macro_rules! body {
                ($n:expr) => {
                    let col = |i: usize| &x[i * nb..][..$n];
                    for sg in segs {
                        let len = sg.dg.len();
                        for j in 0..len {
                            let i = sg.start + j;
                            let (x0, d) = (col(i), sg.dg[j]);
                            let o = &mut out[i * nb..][..$n];
                            if len == 1 {
                                for r in 0..$n {
                                    o[r] += d * x0[r];
                                }
                            } else if j == 0 {
                                let (up, xn) = (sg.up[0], col(i + 1));
                                for r in 0..$n {
                                    o[r] += up.mul_add(xn[r], d * x0[r]);
                                }
                            } else if j == len - 1 {
                                let (lo, xp) = (sg.lo[j], col(i - 1));
                                for r in 0..$n {
                                    o[r] += lo.mul_add(xp[r], d * x0[r]);
                                }
                            } else {
                                let (lo, up) = (sg.lo[j], sg.up[j]);
                                let (xp, xn) = (col(i - 1), col(i + 1));
                                for r in 0..$n {
                                    o[r] += up.mul_add(xn[r], lo.mul_add(xp[r], d * x0[r]));
                                }
                            }
                        }
                    }
                };
            }
            if nb == 48 {
                body!(48);
            } else {
                body!(nb);
            }
        }

        /// `dst = src` with the entries smaller in magnitude than `below` set to zero (NaN kept:
        /// a diverging state must stay visible). Into another buffer, not in place: in place, the
        /// select compiled to masked stores (`vmaskmovpd`), which are slow on AMD cores (15 % of a
        /// step, issue 11).
        #[multiversion(targets("x86_64+avx512f+avx512vl+fma", "x86_64+avx2+fma"))]
        pub fn $flush(dst: &mut [$t], src: &[$t], below: $t) {
            for (d, &v) in dst.iter_mut().zip(src) {
                *d = if v.abs() < below { 0.0 } else { v };
            }
        }

        /// [`$flush`] on runs-contiguous states (`nb` runs, state `i` at `i * nb..`), adding each
        /// run's `sum_i |dst_i|` to `sums` (NaN and infinity carry through: a bound on the run's
        /// outputs, `engine::cpu`'s pruned outputs).
        #[multiversion(targets("x86_64+avx512f+avx512vl+fma", "x86_64+avx2+fma"))]
        pub fn $flush_sum(dst: &mut [$t], src: &[$t], below: $t, nb: usize, sums: &mut [$t]) {
            if nb == 0 {
                return;
            }
            // 48 (then 8) runs at a time across all states, their sums held in registers: six
            // vector accumulators hide the add latency, and the sums are not loaded and stored at
            // every state.
            let nx = src.len() / nb;
            let mut r0 = 0;
            macro_rules! runs_of {
                ($l:expr) => {
                    while r0 + $l <= nb {
                        let mut acc = [0.0 as $t; $l];
                        for j in 0..nx {
                            let sv: &[$t; $l] = src[j * nb + r0..][..$l].try_into().expect("runs");
                            let dv: &mut [$t; $l] =
                                (&mut dst[j * nb + r0..][..$l]).try_into().expect("runs");
                            for i in 0..$l {
                                let v = sv[i];
                                let f = if v.abs() < below { 0.0 } else { v };
                                dv[i] = f;
                                acc[i] += f.abs();
                            }
                        }
                        for (s, a) in sums[r0..r0 + $l].iter_mut().zip(acc) {
                            *s += a;
                        }
                        r0 += $l;
                    }
                };
            }
            runs_of!(48);
            runs_of!(8);
            for r in r0..nb {
                for j in 0..nx {
                    let v = src[j * nb + r];
                    let f = if v.abs() < below { 0.0 } else { v };
                    dst[j * nb + r] = f;
                    sums[r] += f.abs();
                }
            }
        }
    };
}

elementwise!(tridiagonal_f64, flush_f64, flush_sum_f64, f64);
elementwise!(tridiagonal_f32, flush_f32, flush_sum_f32, f32);

/// Whether the AVX-512 tiles apply (checked once per process by the standard library's cache).
fn wide() -> bool {
    #[cfg(target_arch = "x86_64")]
    {
        std::arch::is_x86_feature_detected!("avx512f")
            && std::arch::is_x86_feature_detected!("avx512vl")
            && std::arch::is_x86_feature_detected!("fma")
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        false
    }
}

/// The instruction set the kernels run with on this machine (`avx512`, `avx2+fma` or `baseline`), as
/// `run.json`'s adapter records it.
pub fn kernel_target() -> &'static str {
    #[cfg(target_arch = "x86_64")]
    {
        if wide() {
            "avx512"
        } else if std::arch::is_x86_feature_detected!("avx2")
            && std::arch::is_x86_feature_detected!("fma")
        {
            "avx2+fma"
        } else {
            "baseline"
        }
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        "baseline"
    }
}

/// Checks the operand sizes and handles the empty shapes shared by both element types.
fn trivial<T: Copy + Default>(out: &mut [T], a: &[T], x: &[T], d: Dims, acc: bool) -> bool {
    let Dims {
        m,
        k,
        n,
        lda,
        ldx,
        ldo,
    } = d;
    assert!(
        lda >= m
            && ldx >= k
            && ldo >= m
            && out.len() >= Dims::span(m, n, ldo)
            && a.len() >= Dims::span(m, k, lda)
            && x.len() >= Dims::span(k, n, ldx),
        "gemm operand sizes"
    );
    if m == 0 || n == 0 {
        return true;
    }
    if k == 0 {
        if !acc {
            for c in 0..n {
                out[c * ldo..][..m].fill(T::default());
            }
        }
        return true;
    }
    false
}

/// `out (m x n) = a (m x k) * x (k x n)`, or `+=` when `acc`; all column-major, contiguous.
pub fn gemm_f64(out: &mut [f64], a: &[f64], x: &[f64], mkn: (usize, usize, usize), acc: bool) {
    gemm_f64_ld(out, a, x, Dims::packed(mkn), acc);
}

/// [`gemm_f64`] on column-major operands with the leading dimensions of `d` (sub-blocks of larger
/// matrices, e.g. a diagonal block's rows of a block of states).
pub fn gemm_f64_ld(out: &mut [f64], a: &[f64], x: &[f64], d: Dims, acc: bool) {
    gemm_f64_any(out, a, x, d, acc, false);
}

/// [`gemm_f64_ld`] with every element a single fma chain in the order of k, whatever the number
/// of columns (for one column: the same bits as that column of a wider product).
pub fn gemm_f64_chain_ld(out: &mut [f64], a: &[f64], x: &[f64], d: Dims, acc: bool) {
    gemm_f64_any(out, a, x, d, acc, true);
}

fn gemm_f64_any(out: &mut [f64], a: &[f64], x: &[f64], d: Dims, acc: bool, chain: bool) {
    if trivial(out, a, x, d, acc) {
        return;
    }
    if wide() {
        gemm_f64_avx512(out, a, x, d, acc, chain);
    } else {
        gemm_f64_avx2(out, a, x, d, acc, chain);
    }
}

/// The f32 twin of [`gemm_f64`].
pub fn gemm_f32(out: &mut [f32], a: &[f32], x: &[f32], mkn: (usize, usize, usize), acc: bool) {
    gemm_f32_ld(out, a, x, Dims::packed(mkn), acc);
}

/// The f32 twin of [`gemm_f64_ld`].
pub fn gemm_f32_ld(out: &mut [f32], a: &[f32], x: &[f32], d: Dims, acc: bool) {
    gemm_f32_any(out, a, x, d, acc, false);
}

/// [`gemm_f32_ld`] with every element a single fma chain in the order of k, whatever the number
/// of columns (for one column: the same bits as that column of a wider product).
pub fn gemm_f32_chain_ld(out: &mut [f32], a: &[f32], x: &[f32], d: Dims, acc: bool) {
    gemm_f32_any(out, a, x, d, acc, true);
}

fn gemm_f32_any(out: &mut [f32], a: &[f32], x: &[f32], d: Dims, acc: bool, chain: bool) {
    if trivial(out, a, x, d, acc) {
        return;
    }
    if wide() {
        gemm_f32_avx512(out, a, x, d, acc, chain);
    } else {
        gemm_f32_avx2(out, a, x, d, acc, chain);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rng::SplitMix;
    use nalgebra::DMatrix;

    /// Against nalgebra's product (an independent implementation) for every shape class the engine
    /// uses, in both precisions, assigning and accumulating.
    #[test]
    fn products_match_nalgebra_for_the_engine_shapes() {
        let mut rng = SplitMix(7);
        let shapes = [
            (76, 76, 32),
            (76, 76, 30),
            (8, 76, 32),
            (76, 4, 5),
            (30, 30, 3),
            (1, 30, 32),
            (1, 10, 1),
            (2, 8, 7),
            (29, 13, 9),
            (48, 30, 1),
            (48, 76, 2),
            (7, 8, 3),
            (3, 0, 4),
            (0, 5, 4),
        ];
        for &(m, k, n) in &shapes {
            let a = DMatrix::<f64>::from_fn(m, k, |_, _| rng.uniform());
            let x = DMatrix::<f64>::from_fn(k, n, |_, _| rng.uniform());
            let o0 = DMatrix::<f64>::from_fn(m, n, |_, _| rng.uniform());
            let want = &a * &x;
            let mut out = o0.clone();
            gemm_f64(
                out.as_mut_slice(),
                a.as_slice(),
                x.as_slice(),
                (m, k, n),
                false,
            );
            assert!((&out - &want).amax() <= 1e-13, "{m}x{k}x{n} assign");
            let mut out = o0.clone();
            gemm_f64(
                out.as_mut_slice(),
                a.as_slice(),
                x.as_slice(),
                (m, k, n),
                true,
            );
            assert!(
                (&out - (&o0 + &want)).amax() <= 1e-13,
                "{m}x{k}x{n} accumulate"
            );
            let (a32, x32) = (a.map(|v| v as f32), x.map(|v| v as f32));
            let mut out32 = DMatrix::<f32>::zeros(m, n);
            gemm_f32(
                out32.as_mut_slice(),
                a32.as_slice(),
                x32.as_slice(),
                (m, k, n),
                false,
            );
            assert!(
                (&out32.map(f64::from) - &want).amax() <= 1e-4,
                "{m}x{k}x{n} f32"
            );
            // The single-chain variant, accumulating, in both precisions.
            let d = Dims::packed((m, k, n));
            let mut out = o0.clone();
            gemm_f64_chain_ld(out.as_mut_slice(), a.as_slice(), x.as_slice(), d, true);
            assert!((&out - (&o0 + &want)).amax() <= 1e-13, "{m}x{k}x{n} chain");
            let mut out32 = o0.map(|v| v as f32);
            gemm_f32_chain_ld(
                out32.as_mut_slice(),
                a32.as_slice(),
                x32.as_slice(),
                d,
                true,
            );
            assert!(
                (&out32.map(f64::from) - (&o0 + &want)).amax() <= 1e-4,
                "{m}x{k}x{n} chain f32"
            );
        }
    }

    /// Products on sub-blocks of larger matrices (leading dimensions above the row counts) equal
    /// nalgebra's product of the same views, and leave the rest of `out` untouched.
    #[test]
    fn strided_blocks_match_nalgebra() {
        let mut rng = SplitMix(5);
        for &(r0, m, k, n) in &[(3, 24, 24, 32), (0, 2, 2, 5), (50, 14, 14, 9), (7, 1, 1, 4)] {
            let big = r0 + m + 3;
            let a = DMatrix::<f64>::from_fn(m, k, |_, _| rng.uniform());
            // x and out are the rows r0.. of `big`-row matrices (the state block layout).
            let x = DMatrix::<f64>::from_fn(big, n, |_, _| rng.uniform());
            let o0 = DMatrix::<f64>::from_fn(big, n, |_, _| rng.uniform());
            let want = &a * x.rows(r0, k);
            let mut out = o0.clone();
            let d = Dims {
                m,
                k,
                n,
                lda: m,
                ldx: big,
                ldo: big,
            };
            gemm_f64_ld(
                &mut out.as_mut_slice()[r0..],
                a.as_slice(),
                &x.as_slice()[r0..],
                d,
                true,
            );
            let got = out.rows(r0, m) - o0.rows(r0, m);
            assert!((got - &want).amax() <= 1e-13, "{r0} {m}x{k}x{n}");
            for i in (0..big).filter(|i| !(r0..r0 + m).contains(i)) {
                assert_eq!(out.row(i), o0.row(i), "row {i} outside the block changed");
            }
        }
    }

    /// The three-diagonal kernel of the 1 x 1 and 2 x 2 blocks equals the dense product of the
    /// same block-diagonal matrix (nalgebra), on segments of both kinds and of length 1.
    #[test]
    fn tridiagonal_segments_match_the_dense_product() {
        let mut rng = SplitMix(9);
        let nx = 9;
        // States 0..5: blocks 2, 1, 2; state 5: a lone 1 x 1; states 6..9 untouched.
        let mut full = DMatrix::<f64>::zeros(nx, nx);
        for (r, k) in [(0, 2), (2, 1), (3, 2), (5, 1)] {
            for i in 0..k {
                for j in 0..k {
                    full[(r + i, r + j)] = rng.uniform() - 0.5;
                }
            }
        }
        let seg = |start: usize, len: usize| Tridiagonal {
            start,
            dg: (start..start + len).map(|i| full[(i, i)]).collect(),
            lo: (start..start + len)
                .map(|i| if i > start { full[(i, i - 1)] } else { 0.0 })
                .collect(),
            up: (start..start + len)
                .map(|i| {
                    if i + 1 < start + len {
                        full[(i, i + 1)]
                    } else {
                        0.0
                    }
                })
                .collect(),
        };
        let segs = [seg(0, 5), seg(5, 1)];
        // Runs-contiguous: one row per run (6 runs, then the 48 of the fixed-length body).
        for nb in [48, 6] {
            let x = DMatrix::<f64>::from_fn(nb, nx, |_, _| rng.uniform());
            let o0 = DMatrix::<f64>::from_fn(nb, nx, |_, _| rng.uniform());
            let mut out = o0.clone();
            tridiagonal_f64(out.as_mut_slice(), x.as_slice(), nb, &segs);
            assert!(
                (&out - (&o0 + &x * full.transpose())).amax() <= 1e-15,
                "{nb} runs"
            );
        }
        let x = DMatrix::<f64>::from_fn(6, nx, |_, _| rng.uniform());
        let o0 = DMatrix::<f64>::from_fn(6, nx, |_, _| rng.uniform());
        let (x32, o32) = (x.map(|v| v as f32), o0.map(|v| v as f32));
        let segs32: Vec<Tridiagonal<f32>> = segs
            .iter()
            .map(|s| Tridiagonal {
                start: s.start,
                dg: s.dg.iter().map(|&v| v as f32).collect(),
                lo: s.lo.iter().map(|&v| v as f32).collect(),
                up: s.up.iter().map(|&v| v as f32).collect(),
            })
            .collect();
        let mut out32 = o32.clone();
        tridiagonal_f32(out32.as_mut_slice(), x32.as_slice(), 6, &segs32);
        assert!((out32.map(f64::from) - (&o0 + &x * full.transpose())).amax() <= 1e-5);
        // No states: nothing to do, no panic.
        tridiagonal_f64(&mut [], &[], 0, &[]);
    }

    /// A row's (a run's) result is the same to the bit whichever rows share its block (the property
    /// that makes shards of a sweep bit-identical to the whole sweep), on the main path (76 columns)
    /// and the pairwise one (1 and 2 columns); and a column computed alone as a chain
    /// (`gemm_f64_chain_ld`) has the bits it has in a product of 8 columns.
    #[test]
    fn a_row_does_not_depend_on_its_neighbours() {
        let mut rng = SplitMix(11);
        let (m, k) = (7, 80);
        let a = DMatrix::<f64>::from_fn(m, k, |_, _| rng.uniform());
        for n in [76, 2, 1] {
            let x = DMatrix::<f64>::from_fn(k, n, |_, _| rng.uniform());
            let mut whole = DMatrix::<f64>::zeros(m, n);
            gemm_f64(
                whole.as_mut_slice(),
                a.as_slice(),
                x.as_slice(),
                (m, k, n),
                false,
            );
            for r in 0..m {
                let ar = a.row(r).into_owned();
                let mut one = DMatrix::<f64>::zeros(1, n);
                gemm_f64(
                    one.as_mut_slice(),
                    ar.as_slice(),
                    x.as_slice(),
                    (1, k, n),
                    false,
                );
                assert_eq!(one.row(0), whole.row(r), "row {r}, {n} columns");
            }
        }
        let a = DMatrix::<f64>::from_fn(48, k, |_, _| rng.uniform());
        let x = DMatrix::<f64>::from_fn(k, 8, |_, _| rng.uniform());
        let mut wide = DMatrix::<f64>::zeros(48, 8);
        gemm_f64(
            wide.as_mut_slice(),
            a.as_slice(),
            x.as_slice(),
            (48, k, 8),
            false,
        );
        for j in [0, 5] {
            let mut col = DMatrix::<f64>::zeros(48, 1);
            let d = Dims::packed((48, k, 1));
            gemm_f64_chain_ld(
                col.as_mut_slice(),
                a.as_slice(),
                &x.as_slice()[j * k..],
                d,
                false,
            );
            assert_eq!(col.column(0), wide.column(j), "chain column {j}");
        }
    }

    /// The flush-with-sums pass against a plain loop, for run counts that take each path of the
    /// kernel (the remainder alone, 8-run blocks and remainder, one 48-run block, 48 + 8 + 1): the
    /// same flushed states, bit for bit, and each run's sum of |state| (bit for bit from zero, and
    /// added to what the sums held); NaN carries through its run only.
    #[test]
    fn flush_with_sums_matches_a_plain_loop_for_every_run_count() {
        let mut rng = SplitMix(11);
        for nb in [1usize, 7, 9, 48, 57] {
            let nx = 5;
            let mut src: Vec<f64> = (0..nx * nb)
                .map(|k| {
                    let v = 0.5 * rng.uniform();
                    if k % 3 == 0 {
                        v * 1e-210
                    } else {
                        v
                    }
                })
                .collect();
            src[2 * nb + nb - 1] = f64::NAN;
            let below = 1e-200;
            let (mut dst, mut sums) = (vec![7.0; nx * nb], vec![0.0; nb]);
            flush_sum_f64(&mut dst, &src, below, nb, &mut sums);
            for r in 0..nb {
                let mut want = 0.0;
                for j in 0..nx {
                    let v = src[j * nb + r];
                    let f = if v.abs() < below { 0.0 } else { v };
                    assert_eq!(
                        dst[j * nb + r].to_bits(),
                        f.to_bits(),
                        "nb {nb} run {r} state {j}"
                    );
                    want += f.abs();
                }
                if r == nb - 1 {
                    assert!(sums[r].is_nan(), "nb {nb}: NaN run's sum {}", sums[r]);
                } else {
                    assert_eq!(sums[r].to_bits(), want.to_bits(), "nb {nb} run {r}");
                }
            }
            // Accumulating: the sums grow by each run's sum.
            let before: Vec<f64> = (0..nb).map(|r| r as f64).collect();
            let mut sums = before.clone();
            src[2 * nb + nb - 1] = 0.25;
            flush_sum_f64(&mut dst, &src, below, nb, &mut sums);
            for r in 0..nb {
                let add: f64 = (0..nx)
                    .map(|j| src[j * nb + r])
                    .map(|v| if v.abs() < below { 0.0 } else { v.abs() })
                    .sum();
                assert!(
                    (sums[r] - before[r] - add).abs() <= 1e-15 * (1.0 + sums[r]),
                    "nb {nb} run {r}"
                );
            }
            // f32 at its own flush level.
            let s32: Vec<f32> = src.iter().map(|&v| v as f32).collect();
            let (mut d32, mut m32) = (vec![0.0f32; nx * nb], vec![0.0f32; nb]);
            flush_sum_f32(&mut d32, &s32, 1e-30, nb, &mut m32);
            for r in 0..nb {
                let want: f32 = (0..nx)
                    .map(|j| s32[j * nb + r])
                    .map(|v| if v.abs() < 1e-30 { 0.0 } else { v.abs() })
                    .fold(0.0, |a, b| a + b);
                assert_eq!(m32[r].to_bits(), want.to_bits(), "f32 nb {nb} run {r}");
            }
        }
    }
}
