//! CPU backend: the reference implementation of the closed loop of DESIGN.md §3.
//!
//! Runs are grouped into blocks that share a mass trajectory, so at every step all columns of a block
//! use the same plant matrices and each step is a small matrix-matrix product (`Phi X` with X the
//! n x B block of states). Blocks are independent and stepped in parallel with rayon; the result of a
//! block does not depend on which thread ran it, so results are bit-identical for any thread count.
//! Precision is a parameter: f64 is the reference, f32 the fast path (and what the GPU computes).
//!
//! Per step k (t = k dt), for each run (column):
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

use super::batch::{
    mass_key, mode, status, Batch, RoutedSys, RunOutput, RunParams, SysDesc, NO_CASE, NO_SLOT,
};
use super::evaluator::{Detector, Evaluator, Switching};
use super::EngineError;
use crate::gust::one_minus_cos;
use nalgebra::DMatrix;
use rayon::prelude::*;
use std::sync::atomic::{AtomicUsize, Ordering};

/// Floating-point type the CPU backend steps in.
pub trait Real: nalgebra::RealField + Copy + Send + Sync + 'static {
    /// From f64 (rounding for f32).
    fn of(v: f64) -> Self;
    /// To f64.
    fn f64(self) -> f64;
    /// `out = a x`, or `out += a x` when `acc` (column-major, contiguous slices of sizes m x n,
    /// m x k, k x n): the engine's own kernel (`engine/dense.rs`), bit-identical per column.
    fn gemm(out: &mut [Self], a: &[Self], x: &[Self], mkn: (usize, usize, usize), acc: bool);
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

/// Matrices of one discrete system converted to the stepping precision.
struct Sys<T: Real> {
    a: DMatrix<T>,
    b: DMatrix<T>,
    c: DMatrix<T>,
    d: DMatrix<T>,
    every: usize,
}

fn to_mat<T: Real>(data: &[f64], rows: u32, cols: u32) -> DMatrix<T> {
    DMatrix::from_row_iterator(rows as usize, cols as usize, data.iter().map(|&v| T::of(v)))
}

impl<T: Real> Sys<T> {
    fn new(batch: &Batch, s: &SysDesc) -> Self {
        Self {
            a: to_mat(batch.mat(s.a, s.n_x, s.n_x), s.n_x, s.n_x),
            b: to_mat(batch.mat(s.b, s.n_x, s.n_u), s.n_x, s.n_u),
            c: to_mat(batch.mat(s.c, s.n_y, s.n_x), s.n_y, s.n_x),
            d: to_mat(batch.mat(s.d, s.n_y, s.n_u), s.n_y, s.n_u),
            every: s.every.max(1) as usize,
        }
    }
}

struct Routed<T: Real> {
    sys: Sys<T>,
    inputs: Vec<usize>,
    outputs: Vec<usize>,
}

impl<T: Real> Routed<T> {
    fn new(batch: &Batch, r: &RoutedSys) -> Self {
        let ins = &batch.route[r.in_route as usize..(r.in_route + r.sys.n_u) as usize];
        let outs = if r.out_route == u32::MAX {
            &[][..]
        } else {
            &batch.route[r.out_route as usize..(r.out_route + r.sys.n_y) as usize]
        };
        Self {
            sys: Sys::new(batch, &r.sys),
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

/// A plant slot in block-diagonal coordinates `x = T z`: `Phi_z = T^-1 Phi T` block diagonal,
/// `G_z = T^-1 G`, `C_z = C T`, `D` unchanged. Each diagonal block is stored as its own small matrix.
struct Structured<T: Real> {
    blocks: Vec<(usize, DMatrix<T>)>,
    g: DMatrix<T>,
    c: DMatrix<T>,
    d: DMatrix<T>,
}

impl<T: Real> Structured<T> {
    fn new(batch: &Batch, s: &SysDesc) -> Result<Self, EngineError> {
        let phi = to_mat::<f64>(batch.mat(s.a, s.n_x, s.n_x), s.n_x, s.n_x);
        let bd =
            crate::lti::bdschur::block_diagonal_matrix(&phi, BDSCHUR_COND_MAX).map_err(|e| {
                EngineError::Lti {
                    context: "block-diagonal plant realisation".into(),
                    source: e,
                }
            })?;
        let g = to_mat::<f64>(batch.mat(s.b, s.n_x, s.n_u), s.n_x, s.n_u);
        let c = to_mat::<f64>(batch.mat(s.c, s.n_y, s.n_x), s.n_y, s.n_x);
        let d = to_mat::<f64>(batch.mat(s.d, s.n_y, s.n_u), s.n_y, s.n_u);
        let cast = |m: &DMatrix<f64>| m.map(T::of);
        Ok(Self {
            blocks: bd
                .blocks
                .iter()
                .map(|&(r, k)| (r, cast(&bd.a.view((r, r), (k, k)).into_owned())))
                .collect(),
            g: cast(&(&bd.inverse * &g)),
            c: cast(&(&c * &bd.transform)),
            d: cast(&d),
        })
    }

    /// `xn = Phi_z x + G_z v` block by block.
    fn advance(&self, xn: &mut DMatrix<T>, x: &DMatrix<T>, v: &DMatrix<T>) {
        mul(xn, &self.g, v);
        for (r, a) in &self.blocks {
            let k = a.nrows();
            let mut out = xn.rows_mut(*r, k);
            out.gemm(T::one(), a, &x.rows(*r, k), T::one());
        }
    }
}

/// The CPU backend. `threads` is the size of the rayon pool it builds (explicit parameter, no global).
#[derive(Clone, Debug)]
pub struct CpuBackend {
    /// Worker threads (>= 1).
    pub threads: usize,
    /// Runs per block (columns of the per-step matrix products).
    pub block: usize,
    /// Step constant-mass plants in a block-diagonal realisation (real Schur + Sylvester decoupling,
    /// `lti::bdschur`): same input-output behaviour, several times fewer flops. Ramps always use
    /// the dense physical-coordinate plants (their states must mean the same on every grid point).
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
            block: 32,
            structured: false,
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
        let mut structured: Vec<Option<Structured<T>>> =
            batch.plants.iter().map(|_| None).collect();
        if self.structured {
            for r in &batch.runs {
                let j = r.slot as usize;
                if r.slot != NO_SLOT && structured[j].is_none() {
                    structured[j] = Some(Structured::new(batch, &batch.plants[j])?);
                }
            }
        }
        let prep = Prepared::<T> {
            plants: batch.plants.iter().map(|s| Sys::new(batch, s)).collect(),
            structured,
            mdfs: batch.mdfs.iter().map(|s| Routed::new(batch, s)).collect(),
            ctrls: batch.ctrls.iter().map(|s| Routed::new(batch, s)).collect(),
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

/// Outputs (with their run indices) and histories of one block.
type BlockResult = (Vec<(usize, RunOutput)>, Vec<RunHistory>);

/// Sets the entries of `m` smaller in magnitude than [`Real::FLUSH_BELOW`] to zero (when `on`).
fn flush_tiny<T: Real>(m: &mut DMatrix<T>, on: bool) {
    let t = T::FLUSH_BELOW;
    if on {
        // A branch-free select over the contiguous storage (vectorises).
        for v in m.as_mut_slice() {
            *v = if v.abs() < t { T::zero() } else { *v };
        }
    }
}

/// `out = a * x` (no allocation).
fn mul<T: Real>(out: &mut DMatrix<T>, a: &DMatrix<T>, x: &DMatrix<T>) {
    let mkn = (a.nrows(), a.ncols(), x.ncols());
    T::gemm(out.as_mut_slice(), a.as_slice(), x.as_slice(), mkn, false);
}

/// `out += a * x`.
fn mul_add<T: Real>(out: &mut DMatrix<T>, a: &DMatrix<T>, x: &DMatrix<T>) {
    let mkn = (a.nrows(), a.ncols(), x.ncols());
    T::gemm(out.as_mut_slice(), a.as_slice(), x.as_slice(), mkn, true);
}

/// Gathers rows `idx` of `src` into `dst` (dst has idx.len() rows).
fn gather<T: Real>(dst: &mut DMatrix<T>, src: &DMatrix<T>, idx: &[usize]) {
    for (r, &i) in idx.iter().enumerate() {
        for c in 0..src.ncols() {
            dst[(r, c)] = src[(i, c)];
        }
    }
}

/// Per-block state of one MDF or controller.
struct SubState<T: Real> {
    x: DMatrix<T>,
    xn: DMatrix<T>,
    inp: DMatrix<T>,
    out: DMatrix<T>,
}

impl<T: Real> SubState<T> {
    fn new(s: &Sys<T>, cols: usize) -> Self {
        Self {
            x: DMatrix::zeros(s.a.nrows(), cols),
            xn: DMatrix::zeros(s.a.nrows(), cols),
            inp: DMatrix::zeros(s.b.ncols(), cols),
            out: DMatrix::zeros(s.c.nrows(), cols),
        }
    }
    /// Output from the current state and input: out = C x + D inp.
    fn output(&mut self, s: &Sys<T>) {
        mul(&mut self.out, &s.c, &self.x);
        mul_add(&mut self.out, &s.d, &self.inp);
    }
    /// State update x = A x + B inp.
    fn advance(&mut self, s: &Sys<T>, flush: bool) {
        mul(&mut self.xn, &s.a, &self.x);
        mul_add(&mut self.xn, &s.b, &self.inp);
        std::mem::swap(&mut self.x, &mut self.xn);
        flush_tiny(&mut self.x, flush);
    }
}

/// Current plant matrices of a block (interpolated on the mass grid while a ramp is active).
struct PlantNow<T: Real> {
    phi: DMatrix<T>,
    g: DMatrix<T>,
    c: DMatrix<T>,
    d: DMatrix<T>,
    key: (usize, usize, u64),
}

impl<T: Real> PlantNow<T> {
    fn set(&mut self, plants: &[Sys<T>], (i, j, theta): (usize, usize, f64)) {
        let key = (i, j, theta.to_bits());
        if key == self.key {
            return;
        }
        self.key = key;
        let (p, q) = (&plants[i], &plants[j]);
        if theta == 0.0 {
            self.phi.copy_from(&p.a);
            self.g.copy_from(&p.b);
            self.c.copy_from(&p.c);
            self.d.copy_from(&p.d);
        } else {
            let (w0, w1) = (T::of(1.0 - theta), T::of(theta));
            self.phi
                .zip_zip_apply(&p.a, &q.a, |o, a, b| *o = a * w0 + b * w1);
            self.g
                .zip_zip_apply(&p.b, &q.b, |o, a, b| *o = a * w0 + b * w1);
            self.c
                .zip_zip_apply(&p.c, &q.c, |o, a, b| *o = a * w0 + b * w1);
            self.d
                .zip_zip_apply(&p.d, &q.d, |o, a, b| *o = a * w0 + b * w1);
        }
    }
}

/// Steps one block of runs (all with the same mass trajectory) through the whole time window.
// The per-column loops index several parallel per-run arrays at once; ranges read clearer there.
// Long (about 290 lines) on purpose: one time loop through the six stages of the module header, in
// one body so that the per-step order of operations (on which the bit-identical results rest)
// reads in one place; the evaluator and switching of stage 5 are in `super::evaluator`.
#[allow(clippy::too_many_lines, clippy::needless_range_loop)]
fn step_block<T: Real>(
    batch: &Batch,
    prep: &Prepared<T>,
    runs: &[usize],
    history_runs: &[usize],
) -> BlockResult {
    let h = &batch.header;
    let nb = runs.len();
    let (nx, ny) = (h.n_x as usize, h.n_y as usize);
    let nc = h.n_cases as usize;
    let dt = h.dt_s;
    let first = &batch.runs[runs[0]];
    let grid = &batch.slot_mass_kg[..h.n_grid as usize];
    let p0 = &prep.plants[if first.slot == NO_SLOT {
        0
    } else {
        first.slot as usize
    }];
    let mut plant = PlantNow {
        phi: p0.a.clone(),
        g: p0.b.clone(),
        c: p0.c.clone(),
        d: p0.d.clone(),
        key: (usize::MAX, 0, 0),
    };
    let fast = if first.slot == NO_SLOT {
        None
    } else {
        prep.structured[first.slot as usize].as_ref()
    };
    let mut x = DMatrix::<T>::zeros(nx, nb);
    let mut xn = DMatrix::<T>::zeros(nx, nb);
    let mut y = DMatrix::<T>::zeros(ny, nb);
    let mut v = DMatrix::<T>::zeros(4, nb);
    let use_ctrl = h.has_ctrl == 1 && runs.iter().any(|&r| batch.runs[r].mode != mode::OPEN_LOOP);
    let use_mdf = h.has_mdf == 1;
    let mut ctrl: Vec<SubState<T>> = if use_ctrl {
        prep.ctrls
            .iter()
            .map(|c| SubState::new(&c.sys, nb))
            .collect()
    } else {
        Vec::new()
    };
    let mut mdf: Vec<SubState<T>> = if use_mdf {
        prep.mdfs
            .iter()
            .map(|q| SubState::new(&q.sys, nb))
            .collect()
    } else {
        Vec::new()
    };
    let mut sig = DMatrix::<T>::zeros(ny + 2, nb);
    // Per-column scalar state (f64 for the evaluator and switching: a few flops per column).
    let ic = h.initial_case as usize;
    let (evaluator, switching) = (Evaluator::of_header(h), Switching::of_header(h));
    let mut r_now = vec![vec![0.0f64; nc]; nb];
    let mut det = vec![Detector::new(nc, ic, h.sw_x1); nb];
    let mut u_prev = vec![[0.0f64; 2]; nb];
    let mut out: Vec<RunOutput> = runs
        .iter()
        .map(|_| RunOutput {
            case_at_gust: NO_CASE,
            status: status::OK,
            ..RunOutput::default()
        })
        .collect();
    let mut alive = vec![true; nb];
    let mut hist: Vec<(usize, RunHistory)> = runs
        .iter()
        .enumerate()
        .filter(|(_, r)| history_runs.contains(r))
        .map(|(c, &r)| {
            (
                c,
                RunHistory {
                    run: r,
                    r: vec![Vec::new(); nc],
                    r_e: vec![Vec::new(); nc],
                    s: vec![Vec::new(); nc],
                    ..Default::default()
                },
            )
        })
        .collect();
    let wrbm = h.wrbm_row as usize;
    let gust = |r: &RunParams, t: f64| {
        one_minus_cos(t - r.t_gust_s, r.hgust_m, r.amplitude_mps, h.airspeed_mps)
    };

    for k in 0..h.n_steps as usize {
        #[allow(clippy::cast_precision_loss)]
        let t = k as f64 * dt;
        let m_now = tip_mass_at(first, t);
        if first.slot == NO_SLOT {
            plant.set(&prep.plants, grid_weight(grid, m_now));
        } else {
            plant.set(
                &prep.plants,
                (first.slot as usize, first.slot as usize, 0.0),
            );
        }
        // 1. Gust samples and outputs without command feedthrough.
        for (c, &ri) in runs.iter().enumerate() {
            let r = &batch.runs[ri];
            v[(2, c)] = T::of(gust(r, t));
            v[(3, c)] = T::of(gust(r, t + dt));
            v[(0, c)] = T::zero();
            v[(1, c)] = T::zero();
        }
        match fast {
            Some(f) => {
                mul(&mut y, &f.c, &x);
                mul_add(&mut y, &f.d, &v);
            }
            None => {
                mul(&mut y, &plant.c, &x);
                mul_add(&mut y, &plant.d, &v);
            }
        }
        // 2. Controllers (outputs held between their updates).
        for (i, cs) in ctrl.iter_mut().enumerate() {
            let cr = &prep.ctrls[i];
            if k % cr.sys.every == 0 {
                gather(&mut cs.inp, &y, &cr.inputs);
                cs.output(&cr.sys);
            }
        }
        // 3. Commands per column.
        for (c, &ri) in runs.iter().enumerate() {
            let r = &batch.runs[ri];
            let mut u = [0.0f64; 2];
            let mut add = |case: usize, w: f64| {
                let cr = &prep.ctrls[case];
                for (o, &dst) in cr.outputs.iter().enumerate() {
                    u[dst] += w * ctrl[case].out[(o, c)].f64();
                }
            };
            if use_ctrl {
                match r.mode {
                    mode::MATCHED => add(r.true_case as usize, 1.0),
                    mode::FIXED => add(r.fixed_case as usize, 1.0),
                    mode::MMAC => {
                        for i in 0..nc {
                            add(i, det[c].s[i]);
                        }
                    }
                    _ => {}
                }
            }
            if t >= r.exc_t_s {
                u[0] += r.exc_u_ail_rad;
            }
            for j in 0..2 {
                if r.rate_limit_rad_s >= 0.0 {
                    let du = r.rate_limit_rad_s * dt;
                    u[j] = u[j].clamp(u_prev[c][j] - du, u_prev[c][j] + du);
                }
                if r.defl_limit_rad >= 0.0 {
                    u[j] = u[j].clamp(-r.defl_limit_rad, r.defl_limit_rad);
                }
            }
            u_prev[c] = u;
            v[(0, c)] = T::of(u[0]);
            v[(1, c)] = T::of(u[1]);
        }
        // 4. Command feedthrough, WRBM peaks, divergence.
        for c in 0..nb {
            for o in 0..ny {
                let du = plant.d[(o, 0)] * v[(0, c)] + plant.d[(o, 1)] * v[(1, c)];
                y[(o, c)] += du;
            }
        }
        for (c, &ri) in runs.iter().enumerate() {
            if !alive[c] {
                continue;
            }
            let r = &batch.runs[ri];
            let bad = (0..ny).any(|o| {
                let val = y[(o, c)].f64();
                !val.is_finite() || val.abs() > h.diverge_bound
            });
            if bad {
                alive[c] = false;
                out[c].status = status::DIVERGED;
                continue;
            }
            let wr = y[(wrbm, c)].f64();
            let kg = r.k_gust as usize;
            if k == kg {
                out[c].wrbm_at_gust_nm = wr;
                out[c].case_at_gust = match r.mode {
                    mode::MATCHED => r.true_case,
                    mode::FIXED => r.fixed_case,
                    _ if nc > 0 && use_mdf => {
                        let mut bi = 0;
                        for i in 1..nc {
                            if det[c].s[i] > det[c].s[bi] {
                                bi = i;
                            }
                        }
                        u32::try_from(bi).unwrap_or(NO_CASE)
                    }
                    _ => NO_CASE,
                };
            }
            if k >= kg {
                let d = wr - out[c].wrbm_at_gust_nm;
                out[c].wrbm_peak_pos_nm = out[c].wrbm_peak_pos_nm.max(d);
                out[c].wrbm_peak_neg_nm = out[c].wrbm_peak_neg_nm.max(-d);
            }
        }
        // 5. MDFs, evaluators, switching.
        if use_mdf {
            for c in 0..nb {
                for o in 0..ny {
                    sig[(o, c)] = y[(o, c)];
                }
                sig[(ny, c)] = v[(0, c)];
                sig[(ny + 1, c)] = v[(1, c)];
            }
            for (i, qs) in mdf.iter_mut().enumerate() {
                let q = &prep.mdfs[i];
                if k % q.sys.every == 0 {
                    gather(&mut qs.inp, &sig, &q.inputs);
                    qs.output(&q.sys);
                    for c in 0..nb {
                        r_now[c][i] = qs.out[(0, c)].f64();
                    }
                    qs.advance(&q.sys, prep.flush);
                }
            }
            for c in 0..nb {
                det[c].step(&evaluator, &switching, &r_now[c]);
            }
        }
        // Histories.
        for (c, hh) in &mut hist {
            let c = *c;
            hh.t_s.push(t);
            hh.wrbm_nm.push(y[(wrbm, c)].f64());
            hh.u_ail_rad.push(v[(0, c)].f64());
            hh.u_rud_rad.push(v[(1, c)].f64());
            hh.w_gust_mps.push(v[(2, c)].f64());
            hh.tip_mass_kg.push(m_now);
            if use_mdf {
                for i in 0..nc {
                    hh.r[i].push(r_now[c][i]);
                    hh.r_e[i].push(det[c].r_e[i]);
                    hh.s[i].push(det[c].s[i]);
                }
            }
        }
        // 6. State updates; a diverged column is zeroed so it stays finite.
        match fast {
            Some(f) => f.advance(&mut xn, &x, &v),
            None => {
                mul(&mut xn, &plant.phi, &x);
                mul_add(&mut xn, &plant.g, &v);
            }
        }
        std::mem::swap(&mut x, &mut xn);
        flush_tiny(&mut x, prep.flush);
        for (i, cs) in ctrl.iter_mut().enumerate() {
            let cr = &prep.ctrls[i];
            if k % cr.sys.every == 0 {
                gather(&mut cs.inp, &y, &cr.inputs);
                cs.advance(&cr.sys, prep.flush);
            }
        }
        for c in 0..nb {
            if !alive[c] {
                x.column_mut(c).fill(T::zero());
                for s in ctrl.iter_mut().chain(mdf.iter_mut()) {
                    s.x.column_mut(c).fill(T::zero());
                }
            }
        }
    }
    for (c, &ri) in runs.iter().enumerate() {
        if out[c].status == status::OK && batch.runs[ri].unstable == 1 {
            out[c].status = status::UNSTABLE;
        }
    }
    (
        runs.iter().copied().zip(out).collect(),
        hist.into_iter().map(|(_, h)| h).collect(),
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Conversion and state updates keep states out of the subnormal range (below
    /// `f32::MIN_POSITIVE` = 1.18e-38, `f64::MIN_POSITIVE` = 2.2e-308), where x86 arithmetic takes
    /// microcode assists.
    #[test]
    fn states_and_entries_below_the_flush_level_become_zero() {
        assert_eq!(<f32 as Real>::of(1e-39), 0.0);
        assert_eq!(<f32 as Real>::of(-3e-31), 0.0);
        assert_eq!(<f32 as Real>::of(2e-30), 2e-30_f32);
        assert_eq!(<f64 as Real>::of(1e-320), 0.0);
        assert_eq!(<f64 as Real>::of(-1e-201), 0.0);
        assert_eq!(<f64 as Real>::of(1e-199), 1e-199);
        let sub = f32::MIN_POSITIVE / 4.0;
        assert!(sub.is_subnormal());
        let mut m = DMatrix::<f32>::from_column_slice(2, 3, &[sub, -5e-31, 2e-30, 1.0, -0.0, -7.5]);
        flush_tiny(&mut m, true);
        assert_eq!(m.as_slice(), &[0.0, 0.0, 2e-30, 1.0, 0.0, -7.5]);
        assert!(m.iter().all(|v| !v.is_subnormal()));
        let mut d = DMatrix::<f64>::from_column_slice(1, 3, &[1e-310, -1e-250, 1e-40]);
        flush_tiny(&mut d, false);
        assert_eq!(d.as_slice(), &[1e-310, -1e-250, 1e-40]);
        flush_tiny(&mut d, true);
        assert_eq!(d.as_slice(), &[0.0, 0.0, 1e-40]);
    }

    /// A decaying state stepped in f32 reaches exactly zero instead of lingering subnormal.
    #[test]
    fn a_decaying_f32_state_reaches_zero_not_subnormal() {
        let mut x = DMatrix::<f32>::from_element(3, 2, 1.0);
        let a = DMatrix::<f32>::from_diagonal_element(3, 3, 0.5);
        let mut xn = x.clone();
        for _ in 0..200 {
            mul(&mut xn, &a, &x);
            std::mem::swap(&mut x, &mut xn);
            flush_tiny(&mut x, true);
            assert!(x.iter().all(|v| !v.is_subnormal()));
        }
        // 0.5^200 = 6e-61: far below the flush level, so exactly zero.
        assert!(x.iter().all(|&v| v == 0.0));
    }
}
