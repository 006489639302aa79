//! CPU backend: the reference implementation of the closed loop of DESIGN.md §3.
//!
//! Runs are grouped into blocks that share a mass trajectory, so at every step all runs of a block
//! use the same plant matrices and each step is a small matrix-matrix product. A block's signals are
//! stored runs-contiguous: the states are a B x n matrix `X` (one row per run, each state's B values
//! contiguous), and a step is `X' = X Phi^T + V G^T`, so every product, however few rows its system
//! has (an MDF's one residual, a controller's two commands), is vectorised along the B runs, and so
//! are the per-run stages between the products. Blocks are independent and stepped in parallel with rayon; the result of a
//! block does not depend on which thread ran it, so results are bit-identical for any thread count.
//! Precision is a parameter: f64 is the reference, f32 the fast path (and what the GPU computes).
//!
//! Per step k (t = k dt), for each run (row of the block):
//! 1. plant outputs without command feedthrough: `y = C x + D_w w[k]`;
//! 2. every controller i (Eq. 24 structure, zero feedthrough in the paper): `u_i = C_i z_i + D_i y_i`;
//! 3. command `u = sum_i s_i u_i` (mmac), `u_true` (matched), `u_fixed` (fixed) or 0 (open loop), plus
//!    the detection excitation, then actuator rate and deflection limits;
//! 4. `y += D_u u`; WRBM increment since the gust start updates the peaks;
//! 5. MDFs (Eq. 16): `r_i = C_q q_i + D_q [y; u]`; evaluators (Eq. 19-20, exact discretisation):
//!    `r_e,i = beta x_e,i + alpha r_i^2`, `x_e,i += ...`; switching (Eq. 21-22): `s*` = argmin r_e (ties
//!    keep the previous choice), `s_i` = second-order low-pass of `s*_i` (all in
//!    [`super::evaluator`]);
//! 6. state updates of plant, controllers and MDFs (each at its own rate).

use super::batch::{mass_key, Batch, RoutedSys, RunOutput, RunParams, SysDesc, NO_SLOT};
use super::dense::{Dims, Tridiagonal};
use super::EngineError;
use nalgebra::DMatrix;
use rayon::prelude::*;
use std::sync::atomic::{AtomicUsize, Ordering};

mod step;

use step::{step_block, BlockResult};

/// Floating-point type the CPU backend steps in.
pub trait Real: nalgebra::RealField + Copy + Send + Sync + 'static {
    /// From f64 (rounding for f32).
    fn of(v: f64) -> Self;
    /// To f64.
    fn f64(self) -> f64;
    /// `out = a x`, or `out += a x` when `acc` (column-major, contiguous slices of sizes m x n,
    /// m x k, k x n): the engine's own kernel (`engine/dense.rs`), bit-identical per row (per run:
    /// the engine calls it with `a` the runs-contiguous signals and `x` a transposed matrix).
    fn gemm(out: &mut [Self], a: &[Self], x: &[Self], mkn: (usize, usize, usize), acc: bool);
    /// [`Real::gemm`] with leading dimensions (`engine::dense::Dims`).
    fn gemm_ld(out: &mut [Self], a: &[Self], x: &[Self], d: Dims, acc: bool);
    /// [`Real::gemm_ld`] with every element one fma chain, also for fewer than 4 columns (a column
    /// alone gives the bits it has in a wider product; `engine::dense::gemm_f64_chain_ld`).
    fn gemm_chain_ld(out: &mut [Self], a: &[Self], x: &[Self], d: Dims, acc: bool);
    /// The 1 x 1 and 2 x 2 diagonal blocks of a block-diagonal system, runs-contiguous with `nb`
    /// runs (`engine::dense::tridiagonal_f64`).
    fn tridiagonal(out: &mut [Self], x: &[Self], nb: usize, segs: &[Tridiagonal<Self>]);
    /// `dst = src` with entries below `below` in magnitude set to zero (`engine::dense::flush_f64`).
    fn flush_into(dst: &mut [Self], src: &[Self], below: Self);
    /// [`Real::flush_into`] on `nb` runs-contiguous runs, adding each run's sum of `|dst|` to `sums`
    /// (`engine::dense::flush_sum_f64`).
    fn flush_sum_into(dst: &mut [Self], src: &[Self], below: Self, nb: usize, sums: &mut [Self]);
    /// State entries smaller in magnitude than this are set to zero after every update (and matrix
    /// entries when converted).
    ///
    /// Stable modes decay geometrically towards zero and reach the subnormal range (below 1.2e-38
    /// in f32, 2.2e-308 in f64) seconds after a gust: the Padé, Küssner and Wagner states decay at
    /// hundreds of 1/s. x86 cores take a microcode assist on every multiply with a subnormal
    /// operand: f32 was slower than f64 until it was flushed at 1e-30, and f64 ran 2.5–11 times
    /// slower once the gust had passed (issue 11; BENCHMARKS.md) until it was flushed at 1e-200.
    /// Both levels lie far below the precision's resolution of any state that matters (1e-30 is 23
    /// orders of magnitude below f32's resolution of a state of order one, 1e-200 some 180 below
    /// f64's), so the flush changes no reported figure (tested: f64 with and without it agree).
    const FLUSH_BELOW: Self;
}

impl Real for f64 {
    const FLUSH_BELOW: Self = 1e-200;
    fn gemm(out: &mut [Self], a: &[Self], x: &[Self], mkn: (usize, usize, usize), acc: bool) {
        super::dense::gemm_f64(out, a, x, mkn, acc);
    }
    fn gemm_ld(out: &mut [Self], a: &[Self], x: &[Self], d: Dims, acc: bool) {
        super::dense::gemm_f64_ld(out, a, x, d, acc);
    }
    fn gemm_chain_ld(out: &mut [Self], a: &[Self], x: &[Self], d: Dims, acc: bool) {
        super::dense::gemm_f64_chain_ld(out, a, x, d, acc);
    }
    fn tridiagonal(out: &mut [Self], x: &[Self], nb: usize, segs: &[Tridiagonal<Self>]) {
        super::dense::tridiagonal_f64(out, x, nb, segs);
    }
    fn flush_into(dst: &mut [Self], src: &[Self], below: Self) {
        super::dense::flush_f64(dst, src, below);
    }
    fn flush_sum_into(dst: &mut [Self], src: &[Self], below: Self, nb: usize, sums: &mut [Self]) {
        super::dense::flush_sum_f64(dst, src, below, nb, sums);
    }
    fn of(v: f64) -> Self {
        if v.abs() < Self::FLUSH_BELOW {
            0.0
        } else {
            v
        }
    }
    fn f64(self) -> f64 {
        self
    }
}

impl Real for f32 {
    const FLUSH_BELOW: Self = 1e-30;
    fn gemm(out: &mut [Self], a: &[Self], x: &[Self], mkn: (usize, usize, usize), acc: bool) {
        super::dense::gemm_f32(out, a, x, mkn, acc);
    }
    fn gemm_ld(out: &mut [Self], a: &[Self], x: &[Self], d: Dims, acc: bool) {
        super::dense::gemm_f32_ld(out, a, x, d, acc);
    }
    fn gemm_chain_ld(out: &mut [Self], a: &[Self], x: &[Self], d: Dims, acc: bool) {
        super::dense::gemm_f32_chain_ld(out, a, x, d, acc);
    }
    fn tridiagonal(out: &mut [Self], x: &[Self], nb: usize, segs: &[Tridiagonal<Self>]) {
        super::dense::tridiagonal_f32(out, x, nb, segs);
    }
    fn flush_into(dst: &mut [Self], src: &[Self], below: Self) {
        super::dense::flush_f32(dst, src, below);
    }
    fn flush_sum_into(dst: &mut [Self], src: &[Self], below: Self, nb: usize, sums: &mut [Self]) {
        super::dense::flush_sum_f32(dst, src, below, nb, sums);
    }
    #[allow(clippy::cast_possible_truncation)]
    fn of(v: f64) -> Self {
        let x = v as f32;
        // Matrix entries and inputs below the flush level are noise at f32 resolution; keeping them
        // subnormal would slow every product they enter (see FLUSH_BELOW).
        if x.abs() < Self::FLUSH_BELOW {
            0.0
        } else {
            x
        }
    }
    fn f64(self) -> f64 {
        f64::from(self)
    }
}

/// Time histories of one run (every step), for plotting and for tests.
#[derive(Clone, Debug, Default)]
pub struct RunHistory {
    /// Index of the run in the batch.
    pub run: usize,
    /// Time [s].
    pub t_s: Vec<f64>,
    /// Wing-root bending moment [N m].
    pub wrbm_nm: Vec<f64>,
    /// Aileron command [rad].
    pub u_ail_rad: Vec<f64>,
    /// Ruddervator command [rad].
    pub u_rud_rad: Vec<f64>,
    /// Gust velocity at zone 1 [m/s].
    pub w_gust_mps: Vec<f64>,
    /// Tip mass [kg].
    pub tip_mass_kg: Vec<f64>,
    /// Residual r_i of each MDF, per case (empty without MDFs).
    pub r: Vec<Vec<f64>>,
    /// Evaluated residual energy r_e,i per case.
    pub r_e: Vec<Vec<f64>>,
    /// Switching index s_i per case.
    pub s: Vec<Vec<f64>>,
}

/// Result of a CPU simulation.
#[derive(Clone, Debug, Default)]
pub struct CpuResult {
    /// One output per run, in batch order.
    pub outputs: Vec<RunOutput>,
    /// Histories of the requested runs, in request order.
    pub histories: Vec<RunHistory>,
}

/// Matrices of one discrete system converted to the stepping precision, stored transposed (`a_t` is
/// `A^T`) for the runs-contiguous products `X A^T` of a block (module header).
struct Sys<T: Real> {
    a_t: DMatrix<T>,
    b_t: DMatrix<T>,
    c_t: DMatrix<T>,
    d_t: DMatrix<T>,
    every: usize,
}

fn to_mat<T: Real>(data: &[f64], rows: u32, cols: u32) -> DMatrix<T> {
    DMatrix::from_row_iterator(rows as usize, cols as usize, data.iter().map(|&v| T::of(v)))
}

/// The transpose of the row-major `rows x cols` matrix `data`, converted (its column-major storage
/// is `data` itself).
fn to_mat_t<T: Real>(data: &[f64], rows: u32, cols: u32) -> DMatrix<T> {
    DMatrix::from_iterator(cols as usize, rows as usize, data.iter().map(|&v| T::of(v)))
}

impl<T: Real> Sys<T> {
    fn new(batch: &Batch, s: &SysDesc) -> Self {
        Self {
            a_t: to_mat_t(batch.mat(s.a, s.n_x, s.n_x), s.n_x, s.n_x),
            b_t: to_mat_t(batch.mat(s.b, s.n_x, s.n_u), s.n_x, s.n_u),
            c_t: to_mat_t(batch.mat(s.c, s.n_y, s.n_x), s.n_y, s.n_x),
            d_t: to_mat_t(batch.mat(s.d, s.n_y, s.n_u), s.n_y, s.n_u),
            every: s.every.max(1) as usize,
        }
    }
}

/// An MDF or controller with its signal routing, and its block-diagonal realisation when that is
/// worth it ([`Structured::of`]; its state is internal, so any realisation serves).
struct Routed<T: Real> {
    sys: Sys<T>,
    fast: Option<Structured<T>>,
    inputs: Vec<usize>,
    outputs: Vec<usize>,
}

impl<T: Real> Routed<T> {
    fn new(batch: &Batch, r: &RoutedSys, structured: bool) -> Self {
        let ins = &batch.route[r.in_route as usize..(r.in_route + r.sys.n_u) as usize];
        let outs = if r.out_route == u32::MAX {
            &[][..]
        } else {
            &batch.route[r.out_route as usize..(r.out_route + r.sys.n_y) as usize]
        };
        Self {
            sys: Sys::new(batch, &r.sys),
            fast: structured.then(|| Structured::of(batch, &r.sys)).flatten(),
            inputs: ins.iter().map(|&i| i as usize).collect(),
            outputs: outs.iter().map(|&i| i as usize).collect(),
        }
    }
}

/// All systems of a batch in precision T (shared read-only by all blocks).
struct Prepared<T: Real> {
    plants: Vec<Sys<T>>,
    /// Block-diagonal realisation of each plant slot used at a constant mass (when structured).
    structured: Vec<Option<Structured<T>>>,
    mdfs: Vec<Routed<T>>,
    ctrls: Vec<Routed<T>>,
    /// [`CpuBackend::flush`].
    flush: bool,
}

/// A discrete system (a plant slot, an MDF, a controller) in block-diagonal coordinates `x = T z`:
/// `Phi_z = T^-1 Phi T` block diagonal, `G_z = T^-1 G`, `C_z = C T`, `D` unchanged. Diagonal blocks
/// of 3 states and more are stored as their own small (transposed) matrices and stepped with the
/// dense kernel on the block's states; the runs of 1 x 1 and 2 x 2 blocks (real and complex-pair
/// modes: most of them) as three diagonals, vectorised along the runs. `g_t`, `c_t`, `d_t` are
/// transposed, as in [`Sys`].
struct Structured<T: Real> {
    blocks_t: Vec<(usize, DMatrix<T>)>,
    /// The runs of consecutive blocks of 1 or 2 states, as three diagonals.
    small: Vec<Tridiagonal<T>>,
    g_t: DMatrix<T>,
    c_t: DMatrix<T>,
    d_t: DMatrix<T>,
}

/// Blocks of at most this many states are stepped as plain coefficients ([`Structured`]).
const SMALL_BLOCK: usize = 2;

impl<T: Real> Structured<T> {
    /// The realisation of the batch's system `s`, when its block-diagonalisation succeeds and
    /// saves at least half of the state-update flops (`None` otherwise: step it densely).
    fn of(batch: &Batch, s: &SysDesc) -> Option<Self> {
        let m = |off, r, c| to_mat::<f64>(batch.mat(off, r, c), r, c);
        Self::from_matrices(
            &m(s.a, s.n_x, s.n_x),
            &m(s.b, s.n_x, s.n_u),
            &m(s.c, s.n_y, s.n_x),
            &m(s.d, s.n_y, s.n_u),
        )
    }

    fn from_matrices(
        phi: &DMatrix<f64>,
        g: &DMatrix<f64>,
        c: &DMatrix<f64>,
        d: &DMatrix<f64>,
    ) -> Option<Self> {
        let n = phi.nrows();
        if n < 2 {
            // Static gains and first-order systems: nothing to decouple.
            return None;
        }
        let bd = crate::lti::bdschur::block_diagonal_matrix(phi, BDSCHUR_COND_MAX).ok()?;
        if 2 * bd.blocks.iter().map(|&(_, k)| k * k).sum::<usize>() > n * n {
            return None;
        }
        let cast = |m: &DMatrix<f64>| m.map(T::of);
        let large = bd.blocks.iter().filter(|&&(_, k)| k > SMALL_BLOCK);
        let mut small: Vec<Tridiagonal<T>> = Vec::new();
        for &(r, k) in bd.blocks.iter().filter(|&&(_, k)| k <= SMALL_BLOCK) {
            let seg = match small.last_mut() {
                Some(sg) if sg.start + sg.dg.len() == r => sg,
                _ => {
                    small.push(Tridiagonal {
                        start: r,
                        dg: Vec::new(),
                        lo: Vec::new(),
                        up: Vec::new(),
                    });
                    small.last_mut().expect("just pushed")
                }
            };
            let at = |i: usize, j: usize| T::of(bd.a[(r + i, r + j)]);
            for i in 0..k {
                seg.dg.push(at(i, i));
                seg.lo.push(if i > 0 { at(i, i - 1) } else { T::zero() });
                seg.up
                    .push(if i + 1 < k { at(i, i + 1) } else { T::zero() });
            }
        }
        Some(Self {
            blocks_t: large
                .map(|&(r, k)| (r, cast(&bd.a.view((r, r), (k, k)).transpose())))
                .collect(),
            small,
            g_t: cast(&(&bd.inverse * g).transpose()),
            c_t: cast(&(c * &bd.transform).transpose()),
            d_t: cast(&d.transpose()),
        })
    }

    /// `xn = x Phi_z^T + v G_z^T` (runs-contiguous, B x n) block by block (each state: `G_z v` plus
    /// the block row's products). The inputs before `first_input` are zero in every run and left
    /// out of `G_z v`: each element's fma chain then starts at `first_input` from the +0 that the
    /// zero terms would have left, so the bits are the same.
    fn advance(&self, xn: &mut DMatrix<T>, x: &DMatrix<T>, v: &DMatrix<T>, first_input: usize) {
        let nb = x.nrows();
        let (nu, nx) = self.g_t.shape();
        let d = Dims {
            m: nb,
            k: nu - first_input,
            n: nx,
            lda: nb,
            ldx: nu,
            ldo: nb,
        };
        let (v, g_t) = (
            &v.as_slice()[first_input * nb..],
            &self.g_t.as_slice()[first_input..],
        );
        T::gemm_ld(xn.as_mut_slice(), v, g_t, d, false);
        for (r, a_t) in &self.blocks_t {
            let k = a_t.nrows();
            let d = Dims {
                m: nb,
                k,
                n: k,
                lda: nb,
                ldx: k,
                ldo: nb,
            };
            T::gemm_ld(
                &mut xn.as_mut_slice()[r * nb..],
                &x.as_slice()[r * nb..],
                a_t.as_slice(),
                d,
                true,
            );
        }
        T::tridiagonal(xn.as_mut_slice(), x.as_slice(), nb, &self.small);
    }
}

/// The CPU backend. `threads` is the size of the rayon pool it builds (explicit parameter, no global).
#[derive(Clone, Debug)]
pub struct CpuBackend {
    /// Worker threads (>= 1).
    pub threads: usize,
    /// Runs per block (rows of the per-step matrix products). 48 (the default) is a whole number of
    /// the kernel's register tiles in both precisions and register files (24 or 48 f32 rows, 12 or
    /// 24 f64 rows), so no product falls back to narrower tiles; with 32 a quarter of every
    /// product ran through 8-row tiles at half the FMA rate.
    pub block: usize,
    /// Step constant-mass plants in a block-diagonal realisation (real Schur + Sylvester decoupling,
    /// `lti::bdschur`; the default): same input-output behaviour, about a quarter of the flops of
    /// the dense plant (reference 300 g plant: blocks 24 + 11 x 2 + 30 x 1), and twice the
    /// scenario-steps/s (BENCHMARKS.md, issue 11). Ramps always use the dense physical-coordinate
    /// plants (their states must mean the same on every grid point), and so does a slot whose
    /// block-diagonalisation fails. Off: the dense plant everywhere (`sweep --dense`).
    pub structured: bool,
    /// Set states below [`Real::FLUSH_BELOW`] to zero after every update (the default). Off only to
    /// show that the flush changes nothing but the speed.
    pub flush: bool,
}

/// Bound on the decoupling Sylvester solutions of the block-diagonal realisation (MATLAB bdschur's
/// idea): 1e2 keeps the scaled condition number of the transformation near 2e3 on the reference
/// plant (NOTE.md §6) while the largest block is 14 (the aerodynamic lag cluster).
pub const BDSCHUR_COND_MAX: f64 = 100.0;

impl Default for CpuBackend {
    fn default() -> Self {
        Self {
            threads: std::thread::available_parallelism().map_or(1, |n| n.get()),
            block: 48,
            structured: true,
            flush: true,
        }
    }
}

/// Tip mass of a run at time t [kg] (the run's [`super::MassSpec`]).
pub fn tip_mass_at(r: &RunParams, t_s: f64) -> f64 {
    super::MassSpec {
        from_kg: r.mass_from_kg,
        to_kg: r.mass_to_kg,
        t_start_s: r.ramp_t0_s,
        duration_s: r.ramp_duration_s,
    }
    .at(t_s)
}

/// Grid interval and weight of a tip mass (`crate::trajectory`).
pub use crate::trajectory::grid_weight;

impl CpuBackend {
    /// Simulates every run of the batch in precision `T`; records histories of the runs listed in
    /// `history_runs`.
    pub fn simulate<T: Real>(
        &self,
        batch: &Batch,
        history_runs: &[usize],
    ) -> Result<CpuResult, EngineError> {
        self.simulate_with_progress::<T>(batch, history_runs, None)
    }

    /// As [`CpuBackend::simulate`], adding the number of finished runs to `progress` as blocks finish.
    pub fn simulate_with_progress<T: Real>(
        &self,
        batch: &Batch,
        history_runs: &[usize],
        progress: Option<&AtomicUsize>,
    ) -> Result<CpuResult, EngineError> {
        let h = &batch.header;
        if batch.runs.len() != h.n_runs as usize {
            return Err(EngineError::Internal(
                "run count differs from header".into(),
            ));
        }
        if let Some(&r) = history_runs.iter().find(|&&r| r >= batch.runs.len()) {
            return Err(EngineError::Internal(format!(
                "history of run {r} requested, batch has {}",
                batch.runs.len()
            )));
        }
        // The block-diagonal realisation of every slot a constant-mass run uses; a slot whose
        // decomposition fails keeps the dense plant (the same input-output behaviour).
        let mut used = vec![false; batch.plants.len()];
        for r in batch.runs.iter().filter(|r| r.slot != NO_SLOT) {
            used[r.slot as usize] = self.structured;
        }
        let structured: Vec<Option<Structured<T>>> = batch
            .plants
            .iter()
            .zip(&used)
            .map(|(p, &u)| u.then(|| Structured::of(batch, p)).flatten())
            .collect();
        let prep = Prepared::<T> {
            plants: batch.plants.iter().map(|s| Sys::new(batch, s)).collect(),
            structured,
            mdfs: batch
                .mdfs
                .iter()
                .map(|s| Routed::new(batch, s, self.structured))
                .collect(),
            ctrls: batch
                .ctrls
                .iter()
                .map(|s| Routed::new(batch, s, self.structured))
                .collect(),
            flush: self.flush,
        };
        // Blocks: runs sorted by mass trajectory (stable, so deterministic), chunked.
        let mut order: Vec<usize> = (0..batch.runs.len()).collect();
        order.sort_by_key(|&i| mass_key(&batch.runs[i]));
        let mut blocks: Vec<Vec<usize>> = Vec::new();
        for &i in &order {
            match blocks.last_mut() {
                Some(b)
                    if b.len() < self.block.max(1)
                        && mass_key(&batch.runs[b[0]]) == mass_key(&batch.runs[i]) =>
                {
                    b.push(i)
                }
                _ => blocks.push(vec![i]),
            }
        }
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(self.threads.max(1))
            .build()
            .map_err(|e| EngineError::Internal(format!("thread pool: {e}")))?;
        let results: Vec<BlockResult> = pool.install(|| {
            blocks
                .par_iter()
                .map(|b| {
                    let r = step_block(batch, &prep, b, history_runs);
                    if let Some(p) = progress {
                        p.fetch_add(b.len(), Ordering::Relaxed);
                    }
                    r
                })
                .collect()
        });
        let mut outputs = vec![RunOutput::default(); batch.runs.len()];
        let mut hist = Vec::new();
        for (outs, hs) in results {
            for (i, o) in outs {
                outputs[i] = o;
            }
            hist.extend(hs);
        }
        let histories = history_runs
            .iter()
            .filter_map(|&r| hist.iter().find(|h| h.run == r).cloned())
            .collect();
        Ok(CpuResult { outputs, histories })
    }
}
