//! The CPU twin of `shaders/step.wgsl`: one block of runs (all with the same mass trajectory)
//! stepped through the whole time window, stage by stage as in the module header of `cpu`. The
//! stages carry the shader's names where the shader has them (`commands_and_peaks`,
//! `ctrl_command`, `dominant_case`, `evaluate_and_switch`, `finish`; `tip_mass_at` and
//! `grid_weight` live in `crate::trajectory`), so the two read side by side.

use super::{tip_mass_at, Prepared, Real, Routed, RunHistory, Structured, Sys};
use crate::engine::batch::{
    first_step_at_or_after, mode, status, Batch, RunOutput, RunParams, NO_CASE, NO_SLOT,
};
use crate::engine::dense::Dims;
use crate::engine::evaluator::{Detector, Evaluator, Switching};
use crate::engine::noise::{gauss, STREAM_SENSOR, STREAM_TURBULENCE, STREAM_TURBULENCE_INIT};
use crate::gust::OneMinusCos;
use crate::trajectory::grid_weight;
use crate::turbulence::DiscreteTurbulence;
use nalgebra::DMatrix;

/// Outputs (with their run indices) and histories of one block.
pub(super) type BlockResult = (Vec<(usize, RunOutput)>, Vec<RunHistory>);

/// Makes the new state `xn` the current state `x`: copied with the entries smaller in magnitude
/// than [`Real::FLUSH_BELOW`] set to zero when `flush`, swapped otherwise.
#[inline(always)]
pub(super) fn commit<T: Real>(x: &mut DMatrix<T>, xn: &mut DMatrix<T>, flush: bool) {
    if flush {
        T::flush_into(x.as_mut_slice(), xn.as_slice(), T::FLUSH_BELOW);
    } else {
        std::mem::swap(x, xn);
    }
}

/// `out = x * a_t` (no allocation): runs-contiguous signals `x` (B x k) times a transposed matrix
/// (k x m).
#[inline(always)]
pub(super) fn mul<T: Real>(out: &mut DMatrix<T>, x: &DMatrix<T>, a_t: &DMatrix<T>) {
    let mkn = (x.nrows(), x.ncols(), a_t.ncols());
    T::gemm(out.as_mut_slice(), x.as_slice(), a_t.as_slice(), mkn, false);
}

/// `out += x * a_t`.
#[inline(always)]
fn mul_add<T: Real>(out: &mut DMatrix<T>, x: &DMatrix<T>, a_t: &DMatrix<T>) {
    let mkn = (x.nrows(), x.ncols(), a_t.ncols());
    T::gemm(out.as_mut_slice(), x.as_slice(), a_t.as_slice(), mkn, true);
}

/// Gathers signals `idx` (columns) of `src` into `dst` (dst has idx.len() columns).
#[inline(always)]
fn gather<T: Real>(dst: &mut DMatrix<T>, src: &DMatrix<T>, idx: &[usize]) {
    for (r, &i) in idx.iter().enumerate() {
        dst.column_mut(r).copy_from(&src.column(i));
    }
}

/// Per-block state of one MDF or controller (runs-contiguous: one row per run).
struct SubState<T: Real> {
    x: DMatrix<T>,
    xn: DMatrix<T>,
    inp: DMatrix<T>,
    out: DMatrix<T>,
}

impl<T: Real> SubState<T> {
    fn new(s: &Sys<T>, cols: usize) -> Self {
        Self {
            x: DMatrix::zeros(cols, s.a_t.nrows()),
            xn: DMatrix::zeros(cols, s.a_t.nrows()),
            inp: DMatrix::zeros(cols, s.b_t.nrows()),
            out: DMatrix::zeros(cols, s.c_t.ncols()),
        }
    }
    /// Output from the current state and input: out = C x + D inp.
    #[inline(always)]
    fn output(&mut self, s: &Routed<T>) {
        let (c_t, d_t) = match &s.fast {
            Some(f) => (&f.c_t, &f.d_t),
            None => (&s.sys.c_t, &s.sys.d_t),
        };
        mul(&mut self.out, &self.x, c_t);
        mul_add(&mut self.out, &self.inp, d_t);
    }
    /// State update x = A x + B inp.
    #[inline(always)]
    fn advance(&mut self, s: &Routed<T>, flush: bool) {
        match &s.fast {
            Some(f) => f.advance(&mut self.xn, &self.x, &self.inp, 0),
            None => {
                mul(&mut self.xn, &self.x, &s.sys.a_t);
                mul_add(&mut self.xn, &self.inp, &s.sys.b_t);
            }
        }
        commit(&mut self.x, &mut self.xn, flush);
    }
}

/// The WRBM output alone, for a block whose other outputs feed nothing (no controller in use, no
/// MDFs, no sensor noise): they are then needed only for the divergence check, and a bound stands in
/// for them there (`Block::peaks`). On the reference plant that is 76 of the 608 output products a
/// run-step would do. Only the block-diagonal plant is pruned; its WRBM is computed as one fma chain
/// per run, the bits it has as a column of the full output product.
struct Pruned<T: Real> {
    /// Column `wrbm` of `C_z^T` (n x 1) and of `D^T` (4 x 1).
    c_t: DMatrix<T>,
    d_t: DMatrix<T>,
    /// The WRBM of every run (B x 1).
    y_w: DMatrix<T>,
    /// Largest |entry| of `C_z` and of `D` [output units per state, per input unit].
    c_max: f64,
    d_max: f64,
    /// Per run: `sum_j |x_j|` of the current state (from the last state update).
    x_abs: Vec<T>,
}

impl<T: Real> Pruned<T> {
    fn new(f: &Structured<T>, wrbm: usize, nb: usize) -> Self {
        let amax = |m: &DMatrix<T>| m.iter().fold(0.0f64, |a, v| a.max(v.f64().abs()));
        Self {
            c_t: f.c_t.columns(wrbm, 1).into_owned(),
            d_t: f.d_t.columns(wrbm, 1).into_owned(),
            y_w: DMatrix::zeros(nb, 1),
            c_max: amax(&f.c_t),
            d_max: amax(&f.d_t),
            x_abs: vec![T::zero(); nb],
        }
    }

    /// Whether every run's outputs provably lie within `bound`: `|y_o| <= c_max sum|x| + d_max
    /// sum|v|`, taken at the block's largest `sum|x|` and `sum|v|` (with a margin of 1e-3 for the
    /// rounding of the products and sums, whose relative error is below 1e-5 in f32). NaN or
    /// infinity in a state or an input fails it (through the totals; a diverged run's state is
    /// zero).
    #[inline(always)]
    fn all_within(&self, v: &DMatrix<T>, bound: f64) -> bool {
        let (x_max, x_finite) = max_abs(&self.x_abs);
        let (v_max, v_finite) = max_abs(v.as_slice());
        #[allow(clippy::cast_precision_loss)]
        let n_v = v.ncols() as f64;
        let est = (self.c_max * x_max.f64() + self.d_max * n_v * v_max.f64()) * (1.0 + 1e-3);
        x_finite && v_finite && est <= bound
    }
}

/// The largest |entry| of `xs`, and whether all are finite; eight independent lanes, so that it
/// vectorises (a single running maximum or sum is one long dependency chain).
#[inline(always)]
fn max_abs<T: Real>(xs: &[T]) -> (T, bool) {
    let (mut m, mut ok) = ([T::zero(); 8], [true; 8]);
    let big = T::max_value().unwrap_or_else(T::zero);
    let mut chunks = xs.chunks_exact(8);
    for ch in &mut chunks {
        for l in 0..8 {
            let a = ch[l].abs();
            m[l] = if a > m[l] { a } else { m[l] };
            ok[l] &= a <= big;
        }
    }
    for (l, &e) in chunks.remainder().iter().enumerate() {
        let a = e.abs();
        m[l] = if a > m[l] { a } else { m[l] };
        ok[l] &= a <= big;
    }
    let mx = m.iter().fold(T::zero(), |a, &b| if b > a { b } else { a });
    (mx, ok.iter().all(|&o| o))
}

/// Current plant matrices of a block (interpolated on the mass grid while a ramp is active),
/// transposed as in `Sys`.
struct PlantNow<T: Real> {
    phi_t: DMatrix<T>,
    g_t: DMatrix<T>,
    c_t: DMatrix<T>,
    d_t: DMatrix<T>,
    key: (usize, usize, u64),
}

impl<T: Real> PlantNow<T> {
    #[inline(always)]
    fn set(&mut self, plants: &[Sys<T>], (i, j, theta): (usize, usize, f64)) {
        let key = (i, j, theta.to_bits());
        if key == self.key {
            return;
        }
        self.key = key;
        let (p, q) = (&plants[i], &plants[j]);
        if theta == 0.0 {
            self.phi_t.copy_from(&p.a_t);
            self.g_t.copy_from(&p.b_t);
            self.c_t.copy_from(&p.c_t);
            self.d_t.copy_from(&p.d_t);
        } else {
            let (w0, w1) = (T::of(1.0 - theta), T::of(theta));
            self.phi_t
                .zip_zip_apply(&p.a_t, &q.a_t, |o, a, b| *o = a * w0 + b * w1);
            self.g_t
                .zip_zip_apply(&p.b_t, &q.b_t, |o, a, b| *o = a * w0 + b * w1);
            self.c_t
                .zip_zip_apply(&p.c_t, &q.c_t, |o, a, b| *o = a * w0 + b * w1);
            self.d_t
                .zip_zip_apply(&p.d_t, &q.d_t, |o, a, b| *o = a * w0 + b * w1);
        }
    }
}

/// The state of one block while it steps: plant matrices of the current mass, states, outputs and
/// commands (one row per run, runs-contiguous), controllers and MDFs, per-run detection state and
/// results.
struct Block<'a, T: Real> {
    batch: &'a Batch,
    prep: &'a Prepared<T>,
    runs: &'a [usize],
    /// The block's first run: every run of a block shares its mass trajectory.
    first: &'a RunParams,
    plant: PlantNow<T>,
    /// Block-diagonal plant of a constant-mass slot, when structured.
    fast: Option<&'a Structured<T>>,
    /// The WRBM output alone, when the block needs no other ([`Pruned`]).
    pruned: Option<Pruned<T>>,
    x: DMatrix<T>,
    xn: DMatrix<T>,
    y: DMatrix<T>,
    /// Inputs per run (columns): u_ail, u_rud, w[k], w[k + 1].
    v: DMatrix<T>,
    /// MDF input signals per run (columns): [y; u].
    sig: DMatrix<T>,
    use_ctrl: bool,
    use_mdf: bool,
    ctrl: Vec<SubState<T>>,
    mdf: Vec<SubState<T>>,
    // Per-run scalar state (f64 for the evaluator and switching: a few flops per run).
    evaluator: Evaluator,
    switching: Switching,
    r_now: Vec<Vec<f64>>,
    det: Vec<Detector>,
    u_prev: Vec<[f64; 2]>,
    out: Vec<RunOutput>,
    alive: Vec<bool>,
    /// Scratch per run: an output diverged at this step.
    bad: Vec<bool>,
    /// Some run of the block has diverged (`alive` false somewhere).
    any_dead: bool,
    /// Per run: its gust's start [s] and the gust.
    gusts: Vec<(f64, OneMinusCos)>,
    /// Earliest gust start and latest gust end of the block [s]; outside (by a step's margin) every
    /// run's 1-cosine sample is zero.
    gust_span_s: (f64, f64),
    /// Some run of the block has turbulence.
    any_turb: bool,
    /// Per run: the first step of its detection excitation ([`first_step_at_or_after`]).
    k_exc: Vec<u32>,
    /// No run of the block ever commands anything: no controller in use and no excitation, so
    /// `u = 0` at every step (rate and deflection limits keep it there).
    u_idle: bool,
    hist: Vec<(usize, RunHistory)>,
    /// Sensor-noise standard deviation of every plant output, when the batch has noise.
    noise_std: Option<Vec<f64>>,
    /// Band-limited noise state per run and output (unit variance).
    nz: Vec<Vec<f64>>,
    /// The batch's turbulence filters (`BatchHeader::turb`), read once.
    turb: Vec<DiscreteTurbulence>,
    /// Turbulence filter state per run (unit intensity).
    tx: Vec<[f64; 3]>,
    /// Sums of d and d^2, d = load - load at the gust start, from the gust start on, per run.
    sum1: Vec<f64>,
    sumsq: Vec<f64>,
}

/// Three standard normals of (seed, stream, step k).
fn gauss3(seed: u32, stream: u32, k: u32) -> [f64; 3] {
    [0, 1, 2].map(|j| gauss(seed, stream, k, j))
}

/// Steps one block of runs (all with the same mass trajectory) through the whole time window.
///
/// The per-run stages between the products are plain loops over a block's runs; on x86-64 with
/// AVX2 and FMA (detected at run time) the whole step is compiled for them, so those loops run
/// 4 or 8 lanes wide instead of the baseline's 2. The arithmetic is the same either way (no
/// contraction into FMA: Rust never fuses `a * b + c`), so are the bits.
pub(super) fn step_block<T: Real>(
    batch: &Batch,
    prep: &Prepared<T>,
    runs: &[usize],
    history_runs: &[usize],
) -> BlockResult {
    #[cfg(target_arch = "x86_64")]
    if std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma") {
        // SAFETY: the target features of `step_block_avx2` were detected on this CPU just now.
        return unsafe { step_block_avx2(batch, prep, runs, history_runs) };
    }
    step_block_any(batch, prep, runs, history_runs)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn step_block_avx2<T: Real>(
    batch: &Batch,
    prep: &Prepared<T>,
    runs: &[usize],
    history_runs: &[usize],
) -> BlockResult {
    step_block_any(batch, prep, runs, history_runs)
}

/// The body of [`step_block`]; it and the stages it calls are inlined into each target's copy.
#[inline(always)]
fn step_block_any<T: Real>(
    batch: &Batch,
    prep: &Prepared<T>,
    runs: &[usize],
    history_runs: &[usize],
) -> BlockResult {
    let mut b = Block::init(batch, prep, runs, history_runs);
    for k in 0..batch.header.n_steps as usize {
        b.step(k);
    }
    b.finish()
}

// The per-run loops index several parallel per-run arrays at once; ranges read clearer there.
#[allow(clippy::needless_range_loop)]
impl<'a, T: Real> Block<'a, T> {
    /// Zero states, the plant of the block's first slot, the detection state at the initial case.
    fn init(
        batch: &'a Batch,
        prep: &'a Prepared<T>,
        runs: &'a [usize],
        history_runs: &[usize],
    ) -> Self {
        let h = &batch.header;
        let nb = runs.len();
        let (nx, ny) = (h.n_x as usize, h.n_y as usize);
        let nc = h.n_cases as usize;
        let first = &batch.runs[runs[0]];
        let p0 = &prep.plants[if first.slot == NO_SLOT {
            0
        } else {
            first.slot as usize
        }];
        let plant = PlantNow {
            phi_t: p0.a_t.clone(),
            g_t: p0.b_t.clone(),
            c_t: p0.c_t.clone(),
            d_t: p0.d_t.clone(),
            key: (usize::MAX, 0, 0),
        };
        let fast = if first.slot == NO_SLOT {
            None
        } else {
            prep.structured[first.slot as usize].as_ref()
        };
        let use_ctrl =
            h.has_ctrl == 1 && runs.iter().any(|&r| batch.runs[r].mode != mode::OPEN_LOOP);
        let use_mdf = h.has_mdf == 1;
        let ctrl: Vec<SubState<T>> = if use_ctrl {
            prep.ctrls
                .iter()
                .map(|c| SubState::new(&c.sys, nb))
                .collect()
        } else {
            Vec::new()
        };
        let mdf: Vec<SubState<T>> = if use_mdf {
            prep.mdfs
                .iter()
                .map(|q| SubState::new(&q.sys, nb))
                .collect()
        } else {
            Vec::new()
        };
        let ic = h.initial_case as usize;
        let out: Vec<RunOutput> = runs
            .iter()
            .map(|_| RunOutput {
                case_at_gust: NO_CASE,
                status: status::OK,
                ..RunOutput::default()
            })
            .collect();
        let hist: Vec<(usize, RunHistory)> = runs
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
        let noise_std = (h.noise_std != NO_SLOT)
            .then(|| batch.data[h.noise_std as usize..h.noise_std as usize + ny].to_vec());
        let turb: Vec<DiscreteTurbulence> = (0..h.n_turb as usize)
            .map(|i| {
                let off = h.turb as usize + DiscreteTurbulence::LEN * i;
                DiscreteTurbulence::from_values(&batch.data[off..off + DiscreteTurbulence::LEN])
            })
            .collect();
        let gusts: Vec<(f64, OneMinusCos)> = runs
            .iter()
            .map(|&ri| {
                let r = &batch.runs[ri];
                let g = OneMinusCos::new(r.hgust_m, r.amplitude_mps, h.airspeed_mps);
                (r.t_gust_s, g)
            })
            .collect();
        let gust_span_s = gusts
            .iter()
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), (t0, g)| {
                (a.min(*t0), b.max(t0 + g.duration_s))
            });
        // Turbulence starts in its stationary distribution: x0 = p0 g.
        let tx = runs
            .iter()
            .map(|&ri| {
                let r = &batch.runs[ri];
                if r.turb_slot == NO_SLOT {
                    [0.0; 3]
                } else {
                    turb[r.turb_slot as usize].initial_state(gauss3(
                        r.seed,
                        STREAM_TURBULENCE_INIT,
                        0,
                    ))
                }
            })
            .collect();
        let pruned = match fast {
            Some(f) if !use_ctrl && !use_mdf && noise_std.is_none() => {
                Some(Pruned::new(f, h.wrbm_row as usize, nb))
            }
            _ => None,
        };
        Block {
            pruned,
            noise_std,
            nz: vec![vec![0.0; ny]; nb],
            turb,
            tx,
            sum1: vec![0.0; nb],
            sumsq: vec![0.0; nb],
            batch,
            prep,
            runs,
            first,
            plant,
            fast,
            x: DMatrix::<T>::zeros(nb, nx),
            xn: DMatrix::<T>::zeros(nb, nx),
            y: DMatrix::<T>::zeros(nb, ny),
            v: DMatrix::<T>::zeros(nb, 4),
            sig: DMatrix::<T>::zeros(nb, ny + 2),
            use_ctrl,
            use_mdf,
            ctrl,
            mdf,
            evaluator: Evaluator::of_header(h),
            switching: Switching::of_header(h),
            r_now: vec![vec![0.0f64; nc]; nb],
            det: vec![Detector::new(nc, ic, h.sw_x1); nb],
            u_prev: vec![[0.0f64; 2]; nb],
            out,
            alive: vec![true; nb],
            bad: vec![false; nb],
            any_dead: false,
            gusts,
            gust_span_s,
            any_turb: runs.iter().any(|&r| batch.runs[r].turb_slot != NO_SLOT),
            k_exc: runs
                .iter()
                .map(|&r| first_step_at_or_after(batch.runs[r].exc_t_s, h.dt_s, h.n_steps))
                .collect(),
            u_idle: !use_ctrl && runs.iter().all(|&r| batch.runs[r].exc_u_ail_rad == 0.0),
            hist,
        }
    }

    /// Step k (t = k dt): the six stages of the `cpu` module header, in order.
    #[inline(always)]
    fn step(&mut self, k: usize) {
        #[allow(clippy::cast_precision_loss)]
        let t = k as f64 * self.batch.header.dt_s;
        let m_now = self.set_plant(t);
        self.gust_and_outputs(k, t);
        self.controller_outputs(k);
        if !self.u_idle {
            // (With `u_idle`, u = 0 stays in v from stage 1, and its feedthrough adds zeros.)
            self.commands(k, t);
        }
        self.peaks(k);
        if self.use_mdf {
            self.evaluate_and_switch(k, m_now);
        }
        self.record_histories(t, m_now);
        self.advance(k);
    }

    /// The plant of the tip mass at t (interpolated on the grid for a trajectory off the slots).
    #[inline(always)]
    fn set_plant(&mut self, t: f64) -> f64 {
        let h = &self.batch.header;
        let grid = &self.batch.slot_mass_kg[..h.n_grid as usize];
        let first = self.first;
        let m_now = tip_mass_at(first, t);
        if first.slot == NO_SLOT {
            self.plant.set(&self.prep.plants, grid_weight(grid, m_now));
        } else {
            self.plant.set(
                &self.prep.plants,
                (first.slot as usize, first.slot as usize, 0.0),
            );
        }
        m_now
    }

    /// 1. Gust samples (1-cosine plus turbulence), outputs without command feedthrough, and the
    ///    sensor noise on the measured outputs.
    #[inline(always)]
    fn gust_and_outputs(&mut self, k: usize, t: f64) {
        let dt = self.batch.header.dt_s;
        #[allow(clippy::cast_possible_truncation)]
        let k32 = k as u32;
        let nb = self.runs.len();
        self.v.as_mut_slice()[..2 * nb].fill(T::zero());
        let (t0, t1) = self.gust_span_s;
        if !self.any_turb && (t + dt < t0 - dt || t > t1 + dt) {
            // Before or after every gust of the block (a step's margin covers the rounding of
            // `t - t_gust`): w[k] = w[k + 1] = 0 in every run.
            self.v.as_mut_slice()[2 * nb..].fill(T::zero());
        } else {
            self.gust_samples(k32, t);
        }
        self.outputs_and_noise(k, k32);
    }

    /// The 1-cosine and turbulence samples w[k], w[k + 1] of every run.
    #[inline(always)]
    fn gust_samples(&mut self, k32: u32, t: f64) {
        let batch = self.batch;
        let dt = batch.header.dt_s;
        for (c, &ri) in self.runs.iter().enumerate() {
            let r = &batch.runs[ri];
            let (tg, g) = &self.gusts[c];
            let (mut w0, mut w1) = (g.at(t - tg), g.at(t + dt - tg));
            if r.turb_slot != NO_SLOT {
                // x_k+1 = phi x_k + gamma g_k; w = sigma c x (the w_k+1 sample the FOH needs).
                let f = &self.turb[r.turb_slot as usize];
                let x = self.tx[c];
                let xn = f.step(&x, gauss3(r.seed, STREAM_TURBULENCE, k32));
                w0 += r.turb_sigma_mps * f.output(&x);
                w1 += r.turb_sigma_mps * f.output(&xn);
                self.tx[c] = xn;
            }
            self.v[(c, 2)] = T::of(w0);
            self.v[(c, 3)] = T::of(w1);
        }
    }

    /// Outputs without command feedthrough, and the sensor noise on the measured outputs.
    #[inline(always)]
    fn outputs_and_noise(&mut self, k: usize, k32: u32) {
        let batch = self.batch;
        let h = &batch.header;
        if let Some(p) = &mut self.pruned {
            let (nb, nx) = self.x.shape();
            let (x, v, y_w) = (self.x.as_slice(), self.v.as_slice(), p.y_w.as_mut_slice());
            T::gemm_chain_ld(y_w, x, p.c_t.as_slice(), Dims::packed((nb, nx, 1)), false);
            T::gemm_chain_ld(y_w, v, p.d_t.as_slice(), Dims::packed((nb, 4, 1)), true);
            self.y
                .column_mut(h.wrbm_row as usize)
                .copy_from(&p.y_w.column(0));
        } else {
            self.full_outputs();
        }
        if let Some(std) = &self.noise_std {
            let (a, b) = (h.noise_a, h.noise_b);
            for (c, &ri) in self.runs.iter().enumerate() {
                let r = &batch.runs[ri];
                if r.noise_scale <= 0.0 {
                    continue;
                }
                for (j, &sj) in std.iter().enumerate() {
                    if sj == 0.0 {
                        continue;
                    }
                    #[allow(clippy::cast_possible_truncation)]
                    let g = gauss(r.seed, STREAM_SENSOR, k32, j as u32);
                    let n = if k == 0 { g } else { a * self.nz[c][j] + b * g };
                    self.nz[c][j] = n;
                    self.y[(c, j)] += T::of(r.noise_scale * sj * n);
                }
            }
        }
    }

    /// `y = C x + D v` in full (with u = 0 in v at this point of the step).
    #[inline(always)]
    fn full_outputs(&mut self) {
        match self.fast {
            Some(f) => {
                mul(&mut self.y, &self.x, &f.c_t);
                mul_add(&mut self.y, &self.v, &f.d_t);
            }
            None => {
                mul(&mut self.y, &self.x, &self.plant.c_t);
                mul_add(&mut self.y, &self.v, &self.plant.d_t);
            }
        }
    }

    /// The full outputs of this step after its commands, as an unpruned block computes them:
    /// `C x + D v` with u = 0, then the command feedthrough (where the pruned bound fails: a
    /// diverging or very large state).
    #[cold]
    fn recompute_full_outputs(&mut self) {
        let nb = self.runs.len();
        let u = self.v.as_slice()[..2 * nb].to_vec();
        self.v.as_mut_slice()[..2 * nb].fill(T::zero());
        self.full_outputs();
        self.v.as_mut_slice()[..2 * nb].copy_from_slice(&u);
        if !self.u_idle {
            self.feedthrough();
        }
    }

    /// 2. Controllers (outputs held between their updates).
    #[inline(always)]
    fn controller_outputs(&mut self, k: usize) {
        for (i, cs) in self.ctrl.iter_mut().enumerate() {
            let cr = &self.prep.ctrls[i];
            if k.is_multiple_of(cr.sys.every) {
                gather(&mut cs.inp, &self.y, &cr.inputs);
                cs.output(cr);
            }
        }
    }

    /// Adds `w` times the command of controller `case` in run `c` to `u`.
    #[inline(always)]
    fn ctrl_command(&self, u: &mut [f64; 2], case: usize, w: f64, c: usize) {
        let cr = &self.prep.ctrls[case];
        for (o, &dst) in cr.outputs.iter().enumerate() {
            u[dst] += w * self.ctrl[case].out[(c, o)].f64();
        }
    }

    /// The case with the largest switching index `s_i` in run `c` (the first on ties).
    #[inline(always)]
    fn dominant_case(&self, c: usize) -> u32 {
        let nc = self.batch.header.n_cases as usize;
        let mut bi = 0;
        for i in 1..nc {
            if self.det[c].s[i] > self.det[c].s[bi] {
                bi = i;
            }
        }
        u32::try_from(bi).unwrap_or(NO_CASE)
    }

    /// Stage 3, commands per run (mode mixing, detection excitation, rate and deflection limits),
    /// and their feedthrough into the outputs (the first half of stage 4).
    #[inline(always)]
    fn commands(&mut self, k: usize, t: f64) {
        let h = &self.batch.header;
        let (nc, dt) = (h.n_cases as usize, h.dt_s);
        for (c, &ri) in self.runs.iter().enumerate() {
            let r = &self.batch.runs[ri];
            let mut u = [0.0f64; 2];
            if self.use_ctrl {
                match r.mode {
                    mode::MATCHED => self.ctrl_command(&mut u, r.true_case as usize, 1.0, c),
                    mode::FIXED => self.ctrl_command(&mut u, r.fixed_case as usize, 1.0, c),
                    mode::MMAC => {
                        for i in 0..nc {
                            self.ctrl_command(&mut u, i, self.det[c].s[i], c);
                        }
                    }
                    _ => {}
                }
            }
            if r.exc_half_period == 0 {
                if t >= r.exc_t_s {
                    u[0] += r.exc_u_ail_rad;
                }
            } else {
                // The square wave's phase counts steps from its first (the shader's k_exc).
                #[allow(clippy::cast_possible_truncation)]
                let e = r.excitation_at(k as u32, self.k_exc[c]);
                u[0] += e;
            }
            for j in 0..2 {
                if r.rate_limit_rad_s >= 0.0 {
                    let du = r.rate_limit_rad_s * dt;
                    u[j] = u[j].clamp(self.u_prev[c][j] - du, self.u_prev[c][j] + du);
                }
                if r.defl_limit_rad >= 0.0 {
                    u[j] = u[j].clamp(-r.defl_limit_rad, r.defl_limit_rad);
                }
            }
            self.u_prev[c] = u;
            self.v[(c, 0)] = T::of(u[0]);
            self.v[(c, 1)] = T::of(u[1]);
        }
        self.feedthrough();
    }

    /// `y += D_u u`, signal by signal over the block's runs (contiguous slices: vectorised).
    #[inline(always)]
    fn feedthrough(&mut self) {
        let nb = self.runs.len();
        let (u0, u1) = self.v.as_slice()[..2 * nb].split_at(nb);
        for (o, yo) in self.y.as_mut_slice().chunks_exact_mut(nb).enumerate() {
            let (d0, d1) = (self.plant.d_t[(0, o)], self.plant.d_t[(1, o)]);
            for ((yv, &a), &b) in yo.iter_mut().zip(u0).zip(u1) {
                *yv += d0 * a + d1 * b;
            }
        }
    }

    /// 4. (after the feedthrough) divergence, WRBM peaks.
    #[inline(always)]
    fn peaks(&mut self, k: usize) {
        let h = &self.batch.header;
        let nc = h.n_cases as usize;
        let nb = self.runs.len();
        let wrbm = h.wrbm_row as usize;
        // Divergence: an output not finite or beyond the bound.
        // With pruned outputs, the WRBM is checked and the bound stands in for the others; if the
        // bound does not hold, the block's outputs are computed in full and checked.
        let rows = match &self.pruned {
            Some(p) if p.all_within(&self.v, h.diverge_bound) => wrbm..wrbm + 1,
            Some(_) => {
                self.recompute_full_outputs();
                0..h.n_y as usize
            }
            None => 0..h.n_y as usize,
        };
        self.bad.fill(false);
        for yo in self
            .y
            .as_slice()
            .chunks_exact(nb)
            .take(rows.end)
            .skip(rows.start)
        {
            for (bad, &yv) in self.bad.iter_mut().zip(yo) {
                let a = yv.f64().abs();
                *bad |= !a.is_finite() || a > h.diverge_bound;
            }
        }
        for (c, &ri) in self.runs.iter().enumerate() {
            if !self.alive[c] {
                continue;
            }
            let r = &self.batch.runs[ri];
            if self.bad[c] {
                self.alive[c] = false;
                self.any_dead = true;
                self.out[c].status = status::DIVERGED;
                continue;
            }
            let wr = self.y[(c, wrbm)].f64();
            let kg = r.k_gust as usize;
            if k == kg {
                self.out[c].wrbm_at_gust_nm = wr;
                self.out[c].case_at_gust = match r.mode {
                    mode::MATCHED => r.true_case,
                    mode::FIXED => r.fixed_case,
                    _ if nc > 0 && self.use_mdf => self.dominant_case(c),
                    _ => NO_CASE,
                };
            }
            if k >= kg {
                let d = wr - self.out[c].wrbm_at_gust_nm;
                self.sum1[c] += d;
                self.sumsq[c] += d * d;
                self.out[c].wrbm_peak_pos_nm = self.out[c].wrbm_peak_pos_nm.max(d);
                self.out[c].wrbm_peak_neg_nm = self.out[c].wrbm_peak_neg_nm.max(-d);
            }
        }
    }

    /// 5. MDFs, evaluators, switching; `m_now` [kg] is the block's tip mass at this step.
    #[inline(always)]
    fn evaluate_and_switch(&mut self, k: usize, m_now: f64) {
        let ny = self.batch.header.n_y as usize;
        let nb = self.runs.len();
        self.sig.columns_mut(0, ny).copy_from(&self.y);
        self.sig.column_mut(ny).copy_from(&self.v.column(0));
        self.sig.column_mut(ny + 1).copy_from(&self.v.column(1));
        for (i, qs) in self.mdf.iter_mut().enumerate() {
            let q = &self.prep.mdfs[i];
            if k.is_multiple_of(q.sys.every) {
                gather(&mut qs.inp, &self.sig, &q.inputs);
                qs.output(q);
                for c in 0..nb {
                    self.r_now[c][i] = qs.out[(c, 0)].f64();
                }
                qs.advance(q, self.prep.flush);
            }
        }
        let h = &self.batch.header;
        let k_detect = h.k_detect as usize;
        // The true case of this step: during a ramp the design case nearest the current tip mass
        // (one for the block, whose runs share the trajectory); for a constant mass the run's own.
        let ramp_case = (k >= k_detect && self.first.slot == NO_SLOT).then(|| {
            let case_kg = self.batch.mat(h.case_mass, 1, h.n_cases);
            crate::trajectory::nearest_case(m_now, case_kg)
        });
        for c in 0..nb {
            let prev = self.det[c].best;
            self.det[c].step(&self.evaluator, &self.switching, &self.r_now[c]);
            if k >= k_detect {
                let best = self.det[c].best;
                self.out[c].n_switches += u32::from(best != prev);
                let true_case =
                    ramp_case.unwrap_or(self.batch.runs[self.runs[c]].true_case as usize);
                self.out[c].n_correct += u32::from(best == true_case);
            }
        }
    }

    /// Histories of the recorded runs.
    #[inline(always)]
    fn record_histories(&mut self, t: f64, m_now: f64) {
        let nc = self.batch.header.n_cases as usize;
        let wrbm = self.batch.header.wrbm_row as usize;
        for (c, hh) in &mut self.hist {
            let c = *c;
            hh.t_s.push(t);
            hh.wrbm_nm.push(self.y[(c, wrbm)].f64());
            hh.u_ail_rad.push(self.v[(c, 0)].f64());
            hh.u_rud_rad.push(self.v[(c, 1)].f64());
            hh.w_gust_mps.push(self.v[(c, 2)].f64());
            hh.tip_mass_kg.push(m_now);
            if self.use_mdf {
                for i in 0..nc {
                    hh.r[i].push(self.r_now[c][i]);
                    hh.r_e[i].push(self.det[c].r_e[i]);
                    hh.s[i].push(self.det[c].s[i]);
                }
            }
        }
    }

    /// 6. State updates; a diverged run is zeroed so it stays finite.
    #[inline(always)]
    fn advance(&mut self, k: usize) {
        match self.fast {
            // Without commands, u_ail and u_rud are zero in every run: G_z v from w alone.
            Some(f) => f.advance(
                &mut self.xn,
                &self.x,
                &self.v,
                if self.u_idle { 2 } else { 0 },
            ),
            None => {
                mul(&mut self.xn, &self.x, &self.plant.phi_t);
                mul_add(&mut self.xn, &self.v, &self.plant.g_t);
            }
        }
        match &mut self.pruned {
            Some(p) => {
                // The state update's flush also sums each run's |x| for the output bound.
                let below = if self.prep.flush {
                    T::FLUSH_BELOW
                } else {
                    T::zero()
                };
                p.x_abs.fill(T::zero());
                let nb = self.x.nrows();
                let (x, xn) = (self.x.as_mut_slice(), self.xn.as_slice());
                T::flush_sum_into(x, xn, below, nb, &mut p.x_abs);
            }
            None => commit(&mut self.x, &mut self.xn, self.prep.flush),
        }
        for (i, cs) in self.ctrl.iter_mut().enumerate() {
            let cr = &self.prep.ctrls[i];
            if k.is_multiple_of(cr.sys.every) {
                gather(&mut cs.inp, &self.y, &cr.inputs);
                cs.advance(cr, self.prep.flush);
            }
        }
        if !self.any_dead {
            return;
        }
        for c in 0..self.runs.len() {
            if !self.alive[c] {
                self.x.row_mut(c).fill(T::zero());
                if let Some(p) = &mut self.pruned {
                    p.x_abs[c] = T::zero();
                }
                for s in self.ctrl.iter_mut().chain(self.mdf.iter_mut()) {
                    s.x.row_mut(c).fill(T::zero());
                }
            }
        }
    }

    /// Final statuses (an unstable closed loop that did not diverge is flagged), outputs with their
    /// run indices, histories.
    fn finish(mut self) -> BlockResult {
        let n_steps = self.batch.header.n_steps;
        for (c, &ri) in self.runs.iter().enumerate() {
            let r = &self.batch.runs[ri];
            if self.out[c].status == status::OK && r.unstable == 1 {
                self.out[c].status = status::UNSTABLE;
            }
            let n = f64::from(n_steps.saturating_sub(r.k_gust).max(1));
            let mean = self.sum1[c] / n;
            self.out[c].wrbm_rms_nm = (self.sumsq[c] / n - mean * mean).max(0.0).sqrt();
        }
        (
            self.runs.iter().copied().zip(self.out).collect(),
            self.hist.into_iter().map(|(_, h)| h).collect(),
        )
    }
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
        let mut xn =
            DMatrix::<f32>::from_column_slice(2, 3, &[sub, -5e-31, 2e-30, 1.0, -0.0, -7.5]);
        let mut x = DMatrix::<f32>::zeros(2, 3);
        commit(&mut x, &mut xn, true);
        assert_eq!(x.as_slice(), &[0.0, 0.0, 2e-30, 1.0, 0.0, -7.5]);
        assert!(x.iter().all(|v| !v.is_subnormal()));
        // NaN (a diverging state) is kept, not flushed.
        let mut xn = DMatrix::<f64>::from_column_slice(1, 4, &[1e-310, -1e-250, 1e-40, f64::NAN]);
        let mut x = DMatrix::<f64>::zeros(1, 4);
        commit(&mut x, &mut xn, false);
        assert_eq!(&x.as_slice()[..3], &[1e-310, -1e-250, 1e-40]);
        let mut x = DMatrix::<f64>::zeros(1, 4);
        let mut xn = DMatrix::<f64>::from_column_slice(1, 4, &[1e-310, -1e-250, 1e-40, f64::NAN]);
        commit(&mut x, &mut xn, true);
        assert_eq!(&x.as_slice()[..3], &[0.0, 0.0, 1e-40]);
        assert!(x[(0, 3)].is_nan());
    }

    /// A decaying state stepped in f32 reaches exactly zero instead of lingering subnormal.
    #[test]
    fn a_decaying_f32_state_reaches_zero_not_subnormal() {
        let mut x = DMatrix::<f32>::from_element(2, 3, 1.0);
        let a_t = DMatrix::<f32>::from_diagonal_element(3, 3, 0.5);
        let mut xn = x.clone();
        for _ in 0..200 {
            mul(&mut xn, &x, &a_t);
            commit(&mut x, &mut xn, true);
            assert!(x.iter().all(|v| !v.is_subnormal()));
        }
        // 0.5^200 = 6e-61: far below the flush level, so exactly zero.
        assert!(x.iter().all(|&v| v == 0.0));
    }
}
