//! The CPU backend's one dense kernel: `out = A X` or `out += A X` for the small, fixed matrices of a
//! step (plant 76 x 76, outputs 8 x 76, MDF rows 1 x 30, ...) times a block of up to 32 state columns.
//!
//! Why not nalgebra's `gemm` (matrixmultiply): at these sizes it spent more time packing operands and
//! allocating packing buffers than multiplying, and its tiny products (1 x 30 times 30 x 32:
//! 0.7 GFLOP/s) dominated a step with MDFs (BENCHMARKS.md). This kernel reads the column-major operands
//! in place, keeps a 24 x 4 (f64) or 32 x 4 (f32) tile of the result in registers, and is compiled for
//! AVX-512 and for AVX2 + FMA with run-time selection (`multiversion`); elsewhere it is plain code
//! (on x86 CPUs without FMA, older than 2013, `mul_add` is a slow library call there).
//!
//! Every result element is `fma(a[i][k-1], x[k-1], ... fma(a[i][0], x[0], 0))` in the order of k (for
//! matrices of fewer than 4 rows: 8 interleaved partial sums of that form, added pairwise), then added
//! to `out` when accumulating, whatever the tile it falls in: a column's result does not depend on which
//! other columns share the block, so a run gives the same bits in any block (and so in any shard). FMA
//! is exactly rounded and lanes are independent, so the vector width chosen at run time does not change
//! the bits either.

use multiversion::multiversion;

/// One tile: `R` rows from `i0` times the 4 columns `x4` (each of length `k`) into `o4` (4 columns of
/// length `m`).
macro_rules! tile {
    ($t:ty, $r:expr, $m:expr, $k:expr, $a:expr, $x4:expr, $o4:expr, $i0:expr, $acc:expr) => {{
        let (x0, rest) = $x4.split_at($k);
        let (x1, rest) = rest.split_at($k);
        let (x2, x3) = rest.split_at($k);
        let mut s = [[0.0 as $t; $r]; 4];
        for kk in 0..$k {
            let ac: &[$t; $r] = (&$a[kk * $m + $i0..][..$r]).try_into().expect("tile rows");
            let b = [x0[kk], x1[kk], x2[kk], x3[kk]];
            for c in 0..4 {
                for r in 0..$r {
                    s[c][r] = ac[r].mul_add(b[c], s[c][r]);
                }
            }
        }
        for (c, sc) in s.iter().enumerate() {
            let o = &mut $o4[c * $m + $i0..][..$r];
            for (ov, &sv) in o.iter_mut().zip(sc) {
                *ov = if $acc { *ov + sv } else { sv };
            }
        }
    }};
}

/// All row tiles of one group of 4 columns: `$rmain`-row tiles, then 8, 4 and single rows.
macro_rules! group {
    ($t:ty, $rmain:expr, $m:expr, $k:expr, $a:expr, $x4:expr, $o4:expr, $acc:expr) => {{
        let mut i0 = 0;
        while i0 + $rmain <= $m {
            tile!($t, $rmain, $m, $k, $a, $x4, $o4, i0, $acc);
            i0 += $rmain;
        }
        while i0 + 8 <= $m {
            tile!($t, 8, $m, $k, $a, $x4, $o4, i0, $acc);
            i0 += 8;
        }
        while i0 + 4 <= $m {
            tile!($t, 4, $m, $k, $a, $x4, $o4, i0, $acc);
            i0 += 4;
        }
        while i0 < $m {
            tile!($t, 1, $m, $k, $a, $x4, $o4, i0, $acc);
            i0 += 1;
        }
    }};
}

/// The kernel for one element type; see the module documentation.
macro_rules! kernel {
    ($name:ident, $t:ty, $rmain:expr) => {
        /// `out (m x n) = a (m x k) * x (k x n)`, or `+=` when `acc`; all column-major, contiguous.
        #[multiversion(targets("x86_64+avx512f+avx512vl+fma", "x86_64+avx2+fma"))]
        pub(crate) fn $name(
            out: &mut [$t],
            a: &[$t],
            x: &[$t],
            (m, k, n): (usize, usize, usize),
            acc: bool,
        ) {
            assert!(
                out.len() == m * n && a.len() == m * k && x.len() == k * n,
                "gemm operand sizes"
            );
            if m == 0 || n == 0 {
                return;
            }
            if k == 0 {
                if !acc {
                    out.fill(0.0);
                }
                return;
            }
            if m < 4 {
                // Rows of MDF outputs and the like: each element a dot product of length k, summed in
                // 8 interleaved partial sums (vectorised along k), the same for every column.
                for (oc, xc) in out.chunks_exact_mut(m).zip(x.chunks_exact(k)) {
                    for (i, ov) in oc.iter_mut().enumerate() {
                        let mut p = [0.0 as $t; 8];
                        let mut kk = 0;
                        while kk + 8 <= k {
                            for l in 0..8 {
                                p[l] = a[(kk + l) * m + i].mul_add(xc[kk + l], p[l]);
                            }
                            kk += 8;
                        }
                        for l in 0..k - kk {
                            p[l] = a[(kk + l) * m + i].mul_add(xc[kk + l], p[l]);
                        }
                        let sum = ((p[0] + p[4]) + (p[1] + p[5])) + ((p[2] + p[6]) + (p[3] + p[7]));
                        *ov = if acc { *ov + sum } else { sum };
                    }
                }
                return;
            }
            let mut j0 = 0;
            while j0 < n {
                let nc = 4.min(n - j0);
                if nc == 4 {
                    let x4 = &x[j0 * k..(j0 + 4) * k];
                    let o4 = &mut out[j0 * m..(j0 + 4) * m];
                    group!($t, $rmain, m, k, a, x4, o4, acc);
                } else {
                    // The last group of fewer than 4 columns is padded with copies of its first
                    // column (computed, not stored), so that every column goes through the same tiles.
                    let mut x4 = vec![0.0 as $t; 4 * k];
                    let mut o4 = vec![0.0 as $t; 4 * m];
                    for c in 0..4 {
                        let src = j0 + c.min(nc - 1);
                        x4[c * k..(c + 1) * k].copy_from_slice(&x[src * k..(src + 1) * k]);
                        o4[c * m..(c + 1) * m].copy_from_slice(&out[src * m..(src + 1) * m]);
                    }
                    group!($t, $rmain, m, k, a, x4, o4, acc);
                    out[j0 * m..(j0 + nc) * m].copy_from_slice(&o4[..nc * m]);
                }
                j0 += 4;
            }
        }
    };
}

// Rows of the main register tile: three AVX-512 registers of f64, two of f32 (4 columns: 12 or 8
// accumulator registers of the 32).
kernel!(gemm_f64, f64, 24);
kernel!(gemm_f32, f32, 32);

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
        }
    }

    /// A column's result is the same to the bit whichever columns share its block (the property that
    /// makes shards of a sweep bit-identical to the whole sweep).
    #[test]
    fn a_column_does_not_depend_on_its_neighbours() {
        let mut rng = SplitMix(11);
        let (m, k) = (76, 80);
        let a = DMatrix::<f64>::from_fn(m, k, |_, _| rng.uniform());
        let x = DMatrix::<f64>::from_fn(k, 7, |_, _| rng.uniform());
        let mut whole = DMatrix::<f64>::zeros(m, 7);
        gemm_f64(
            whole.as_mut_slice(),
            a.as_slice(),
            x.as_slice(),
            (m, k, 7),
            false,
        );
        for c in 0..7 {
            let xc = x.column(c).into_owned();
            let mut one = DMatrix::<f64>::zeros(m, 1);
            gemm_f64(
                one.as_mut_slice(),
                a.as_slice(),
                xc.as_slice(),
                (m, k, 1),
                false,
            );
            assert_eq!(one.as_slice(), whole.column(c).as_slice(), "column {c}");
        }
    }
}
