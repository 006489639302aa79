//! GPU backend: the closed loop of DESIGN.md §3 stepped in f32 by the WGSL compute shader
//! `shaders/step.wgsl`, the twin of [`super::cpu`] (its `step_block`, phase for phase).
//!
//! - The device and the pipelines are created once per run ([`GpuBackend::new`]).
//! - The [`Batch`] is uploaded unchanged in layout, f64 converted to f32: the matrices in one flat
//!   array located by the same [`SysDesc`] offsets, the routing indices, the run parameters. A few
//!   per-column values derived in f64 on the host (`ColAux`: the excitation step, the gust time
//!   offset; `StateLayout`: `exp(-lambda dt) - 1` and `Phi - I` of the switching low-pass for the
//!   delta form) keep the f32 device on the f64 host's step decisions and accuracy.
//! - Two kernels ([`GpuKernel`]) run the same step sequence. `tiled` (default on GPUs): a workgroup of
//!   256 invocations owns a tile of [`TILE`] runs that share one mass trajectory (as the CPU blocks do),
//!   stages every (interpolated) matrix once per step in workgroup memory and applies it to all its
//!   columns. `column` (default on software drivers, where barriers and idle SIMD lanes are costly):
//!   one invocation per run. `GUSTSWEEP_GPU_KERNEL=tiled|column` overrides the choice. State lives in
//!   storage buffers, structure of arrays (`row * n_cols + column`: coalesced).
//! - The time loop is cut into dispatches of a bounded number of steps (see [`steps_per_dispatch`]):
//!   Mesa's software drivers silently stop any invocation after 65,535 loop iterations in total
//!   (DESIGN.md §5.1), and real GPUs' watchdogs dislike long dispatches. A chunk's dispatches go to the
//!   queue in up to 50 command buffers, two in flight, so that the host can report progress without
//!   leaving the device idle; peaks, statuses and selected cases are accumulated on the device and read
//!   back once per chunk.
//! - Batches whose state does not fit one storage binding (`max_storage_buffer_binding_size`, 128 MiB
//!   on the software drivers) are chunked over runs.

use super::batch::{mode, Batch, BatchHeader, RunOutput, RunParams, SysDesc, NO_SLOT};
use super::EngineError;
use bytemuck::{Pod, Zeroable};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::{Arc, Mutex};
use wgpu::util::DeviceExt;

/// WGSL source of the stepping shader (`shaders/step.wgsl`).
pub const STEP_WGSL: &str = include_str!(concat!(env!("CARGO_MANIFEST_DIR"), "/shaders/step.wgsl"));

/// Columns (runs) per workgroup; mirrors `TILE` in step.wgsl.
pub const TILE: u32 = 32;
/// Invocations per column; mirrors `ROW_GROUPS` in step.wgsl.
const ROW_GROUPS: u32 = 8;
/// Workgroup size; mirrors `WG_SIZE` in step.wgsl.
const WG_SIZE: u32 = TILE * ROW_GROUPS;
/// Matrix rows per staged chunk; mirrors `CHUNK_ROWS` in step.wgsl.
const CHUNK_ROWS: u32 = 64;
/// Matrix columns per staged chunk; mirrors `CHUNK_K` in step.wgsl.
const CHUNK_K: u32 = 32;
/// Mirrors `CHUNK_K4` in step.wgsl.
const CHUNK_K4: u32 = CHUNK_K / 4;
/// Columns per workgroup of the column kernel; mirrors `COL_WG` in step.wgsl.
const COL_WG: u32 = 64;
/// Mirrors `NO_ROUTE` in step.wgsl (checked by the naga test).
#[cfg(test)]
const NO_ROUTE: u32 = u32::MAX;

/// Mesa (llvmpipe/lavapipe) ends every invocation after 65,535 loop iterations in total. Each
/// dispatch is sized so that a conservative bound of its loop iterations stays below this budget.
pub const LOOP_BUDGET: u64 = 49_152;
/// At most this many steps per dispatch, whatever the driver (short dispatches for GPU watchdogs).
pub const MAX_STEPS_PER_DISPATCH: u32 = 256;
/// A chunk's time loop is submitted in at most this many command buffers (progress granularity).
const PROGRESS_SEGMENTS: usize = 50;
/// Storage buffers the shader binds.
const N_STORAGE_BUFFERS: u32 = 12;
/// Workgroup memory the shader declares: m_s (512 vec4) + x_s (256 vec4) [bytes].
const WORKGROUP_BYTES: u32 = (512 + 256) * 16;

// ---------------------------------------------------------------------------------------------------
// Host mirrors of the WGSL structs (sizes asserted below; offsets checked against naga in the tests).

/// [`BatchHeader`] in f32 (same fields, same order).
#[repr(C)]
#[derive(Copy, Clone, Debug, Default, PartialEq, Pod, Zeroable)]
struct BatchHeaderGpu {
    dt_s: f32,
    airspeed_mps: f32,
    eval_alpha: f32,
    eval_beta: f32,
    eval_decay: f32,
    eval_gain: f32,
    sw_phi: [f32; 4],
    sw_gamma: [f32; 2],
    sw_c: [f32; 2],
    sw_x1: [f32; 2],
    diverge_bound: f32,
    n_runs: u32,
    n_steps: u32,
    n_x: u32,
    n_y: u32,
    n_cases: u32,
    n_grid: u32,
    n_slots: u32,
    wrbm_row: u32,
    has_mdf: u32,
    has_ctrl: u32,
    initial_case: u32,
    max_mdf_x: u32,
    max_ctrl_x: u32,
    _pad: u32,
}

/// [`RunParams`] in f32 (same fields, same order).
#[repr(C)]
#[derive(Copy, Clone, Debug, Default, PartialEq, Pod, Zeroable)]
struct RunParamsGpu {
    hgust_m: f32,
    amplitude_mps: f32,
    t_gust_s: f32,
    mass_from_kg: f32,
    mass_to_kg: f32,
    ramp_t0_s: f32,
    ramp_duration_s: f32,
    exc_u_ail_rad: f32,
    exc_t_s: f32,
    defl_limit_rad: f32,
    rate_limit_rad_s: f32,
    mode: u32,
    true_case: u32,
    fixed_case: u32,
    slot: u32,
    k_gust: u32,
    unstable: u32,
}

/// [`RunOutput`] in f32 (same fields, same order).
#[repr(C)]
#[derive(Copy, Clone, Debug, Default, PartialEq, Pod, Zeroable)]
struct RunOutputGpu {
    wrbm_peak_pos_nm: f32,
    wrbm_peak_neg_nm: f32,
    wrbm_at_gust_nm: f32,
    case_at_gust: u32,
    status: u32,
}

/// Per column values derived on the host in f64.
#[repr(C)]
#[derive(Copy, Clone, Debug, Default, PartialEq, Pod, Zeroable)]
struct ColAux {
    /// Index of the run in the batch, or `u32::MAX` for a padding column.
    run: u32,
    /// First step k with `k dt >= exc_t_s` in f64 (cpu.rs's test), or `u32::MAX`.
    k_exc: u32,
    /// 1 if a run of the tile uses a controller (the CPU block's `use_ctrl`).
    use_ctrl: u32,
    /// `k_gust dt - t_gust_s` [s] (0 for batches made by `build_batch`).
    tau_offset_s: f32,
}

/// Rows of the structure-of-arrays state buffers, and constants derived in f64.
#[repr(C)]
#[derive(Copy, Clone, Debug, Default, PartialEq, Pod, Zeroable)]
struct StateLayout {
    n_cols: u32,
    x: u32,
    z: u32,
    sum_z: u32,
    co: u32,
    q: u32,
    sum_q: u32,
    y: u32,
    u: u32,
    w: u32,
    xe: u32,
    swx: u32,
    s: u32,
    rn: u32,
    re: u32,
    pp: u32,
    pn: u32,
    wg: u32,
    n_f32_rows: u32,
    best: u32,
    status: u32,
    case_row: u32,
    n_u32_rows: u32,
    n_mdf: u32,
    /// exp(-lambda dt) - 1, computed in f64.
    eval_decay_m1: f32,
    /// Switching low-pass Phi - I, computed in f64.
    sw_dphi: [f32; 4],
    _pad: [u32; 3],
}

/// Step range of one dispatch (uniform buffer, dynamic offset).
#[repr(C)]
#[derive(Copy, Clone, Debug, Default, PartialEq, Pod, Zeroable)]
struct Dispatch {
    k0: u32,
    k1: u32,
    _pad0: u32,
    _pad1: u32,
}

const _: () = assert!(std::mem::size_of::<SysDesc>() == 32);
const _: () = assert!(std::mem::size_of::<super::batch::RoutedSys>() == 40);
const _: () = assert!(std::mem::size_of::<BatchHeaderGpu>() == 17 * 4 + 14 * 4);
const _: () = assert!(std::mem::size_of::<RunParamsGpu>() == 11 * 4 + 6 * 4);
const _: () = assert!(std::mem::size_of::<RunOutputGpu>() == 3 * 4 + 2 * 4);
const _: () = assert!(std::mem::size_of::<ColAux>() == 16);
const _: () = assert!(std::mem::size_of::<StateLayout>() == 32 * 4);
const _: () = assert!(std::mem::size_of::<Dispatch>() == 16);
const _: () = assert!(WG_SIZE == 256 && CHUNK_ROWS == ROW_GROUPS * 8 && CHUNK_K4 == ROW_GROUPS);
const _: () = assert!(CHUNK_ROWS * CHUNK_K4 == 2 * WG_SIZE);

#[allow(clippy::cast_possible_truncation)]
fn f32_of(v: f64) -> f32 {
    v as f32
}

impl BatchHeaderGpu {
    fn of(h: &BatchHeader) -> Self {
        let a2 = |a: [f64; 2]| [f32_of(a[0]), f32_of(a[1])];
        Self {
            dt_s: f32_of(h.dt_s),
            airspeed_mps: f32_of(h.airspeed_mps),
            eval_alpha: f32_of(h.eval_alpha),
            eval_beta: f32_of(h.eval_beta),
            eval_decay: f32_of(h.eval_decay),
            eval_gain: f32_of(h.eval_gain),
            sw_phi: h.sw_phi.map(f32_of),
            sw_gamma: a2(h.sw_gamma),
            sw_c: a2(h.sw_c),
            sw_x1: a2(h.sw_x1),
            diverge_bound: f32_of(h.diverge_bound),
            n_runs: h.n_runs,
            n_steps: h.n_steps,
            n_x: h.n_x,
            n_y: h.n_y,
            n_cases: h.n_cases,
            n_grid: h.n_grid,
            n_slots: h.n_slots,
            wrbm_row: h.wrbm_row,
            has_mdf: h.has_mdf,
            has_ctrl: h.has_ctrl,
            initial_case: h.initial_case,
            max_mdf_x: h.max_mdf_x,
            max_ctrl_x: h.max_ctrl_x,
            _pad: 0,
        }
    }
}

impl RunParamsGpu {
    fn of(r: &RunParams) -> Self {
        Self {
            hgust_m: f32_of(r.hgust_m),
            amplitude_mps: f32_of(r.amplitude_mps),
            t_gust_s: f32_of(r.t_gust_s),
            mass_from_kg: f32_of(r.mass_from_kg),
            mass_to_kg: f32_of(r.mass_to_kg),
            ramp_t0_s: f32_of(r.ramp_t0_s),
            ramp_duration_s: f32_of(r.ramp_duration_s),
            exc_u_ail_rad: f32_of(r.exc_u_ail_rad),
            exc_t_s: f32_of(r.exc_t_s),
            defl_limit_rad: f32_of(r.defl_limit_rad),
            rate_limit_rad_s: f32_of(r.rate_limit_rad_s),
            mode: r.mode,
            true_case: r.true_case,
            fixed_case: r.fixed_case,
            slot: r.slot,
            k_gust: r.k_gust,
            unstable: r.unstable,
        }
    }
}

impl RunOutputGpu {
    fn to_output(self) -> RunOutput {
        RunOutput {
            wrbm_peak_pos_nm: f64::from(self.wrbm_peak_pos_nm),
            wrbm_peak_neg_nm: f64::from(self.wrbm_peak_neg_nm),
            wrbm_at_gust_nm: f64::from(self.wrbm_at_gust_nm),
            case_at_gust: self.case_at_gust,
            status: self.status,
        }
    }
}

// ---------------------------------------------------------------------------------------------------
// Host-side planning (pure functions of the batch; unit-tested without a GPU).

/// Mass trajectory key: columns with equal keys share the plant at every step (as cpu.rs `mass_key`).
fn mass_key(r: &RunParams) -> [u64; 5] {
    [
        r.mass_from_kg.to_bits(),
        r.mass_to_kg.to_bits(),
        r.ramp_t0_s.to_bits(),
        r.ramp_duration_s.to_bits(),
        u64::from(r.slot),
    ]
}

/// Columns of the device batch: runs sorted by mass trajectory (stable). For the tiled kernel they are
/// cut into tiles of at most [`TILE`] runs with one trajectory, `None` padding a tile (it repeats the
/// tile's first run); the column kernel needs no padding (invocations past the last column return).
fn columns(runs: &[RunParams], kernel: GpuKernel) -> Vec<Option<usize>> {
    let mut order: Vec<usize> = (0..runs.len()).collect();
    order.sort_by_key(|&i| mass_key(&runs[i]));
    if kernel == GpuKernel::Column {
        return order.into_iter().map(Some).collect();
    }
    let mut cols: Vec<Option<usize>> = Vec::with_capacity(runs.len() + TILE as usize);
    let mut tile_start = 0usize;
    for &i in &order {
        let len = cols.len() - tile_start;
        let same = len > 0
            && mass_key(&runs[cols[tile_start].expect("tile starts with a run")])
                == mass_key(&runs[i]);
        if len == 0 || (same && len < TILE as usize) {
            cols.push(Some(i));
            continue;
        }
        while cols.len() % TILE as usize != 0 {
            cols.push(None);
        }
        tile_start = cols.len();
        cols.push(Some(i));
    }
    while cols.len() % TILE as usize != 0 {
        cols.push(None);
    }
    cols
}

/// First step k with `k dt >= t_s`, evaluated in f64 exactly as cpu.rs does (`u32::MAX` if none in
/// the run).
fn first_step_at_or_after(t_s: f64, dt_s: f64, n_steps: u32) -> u32 {
    if t_s.is_nan() {
        return u32::MAX;
    }
    if t_s <= 0.0 {
        return 0;
    }
    let at = |k: u32| f64::from(k) * dt_s >= t_s;
    // ceil(t / dt) is within one step of the answer; clamp first so the cast is in range.
    #[allow(clippy::cast_possible_truncation, clippy::cast_sign_loss)]
    let mut k = (t_s / dt_s).ceil().min(f64::from(n_steps)) as u32;
    while k > 0 && at(k - 1) {
        k -= 1;
    }
    while k < n_steps && !at(k) {
        k += 1;
    }
    if k >= n_steps {
        u32::MAX
    } else {
        k
    }
}

/// State layout rows and per-system offsets (controllers: z and output offsets; then MDF q offsets).
fn state_layout(batch: &Batch, n_cols: u32) -> (StateLayout, Vec<u32>) {
    let h = &batch.header;
    let nc = h.n_cases;
    let mut off = Vec::new();
    let (mut sum_z, mut sum_co, mut sum_q) = (0u32, 0u32, 0u32);
    for i in 0..nc as usize {
        match batch.ctrls.get(i) {
            Some(c) => {
                off.push(sum_z);
                off.push(sum_co);
                sum_z += c.sys.n_x;
                sum_co += c.sys.n_y;
            }
            None => off.extend([0, 0]),
        }
    }
    for q in &batch.mdfs {
        off.push(sum_q);
        sum_q += q.sys.n_x;
    }
    if off.is_empty() {
        off.push(0);
    }
    let x = 0;
    let z = x + 2 * h.n_x;
    let co = z + 2 * sum_z;
    let q = co + sum_co;
    let y = q + 2 * sum_q;
    let u = y + h.n_y;
    let w = u + 2;
    let xe = w + 2;
    let swx = xe + nc;
    let s = swx + 2 * nc;
    let rn = s + nc;
    let re = rn + nc;
    let pp = re + nc;
    let (pn, wg) = (pp + 1, pp + 2);
    let dphi = [
        h.sw_phi[0] - 1.0,
        h.sw_phi[1],
        h.sw_phi[2],
        h.sw_phi[3] - 1.0,
    ];
    let l = StateLayout {
        n_cols,
        x,
        z,
        sum_z,
        co,
        q,
        sum_q,
        y,
        u,
        w,
        xe,
        swx,
        s,
        rn,
        re,
        pp,
        pn,
        wg,
        n_f32_rows: wg + 1,
        best: 0,
        status: 1,
        case_row: 2,
        n_u32_rows: 3,
        n_mdf: u32::try_from(batch.mdfs.len()).unwrap_or(u32::MAX),
        eval_decay_m1: f32_of(h.eval_decay - 1.0),
        sw_dphi: dphi.map(f32_of),
        _pad: [0; 3],
    };
    (l, off)
}

/// What one loop of `n` iterations costs against Mesa's limit. Measured on lavapipe (Mesa 22.3.6):
/// every loop instance counts about two iterations more than its body runs (the exit test and the
/// construct itself), so a batch whose step has 127 loop instances and 710 body iterations was cut off
/// at 66-72 steps per dispatch (65,535 / 69 = 950 = 710 + 2 x 127 per step; this bound: 1,114 before
/// the margin). Counted as n + 3. The tiled test batch (bound 437 before the margin) was cut off between
/// 229 and 280 steps per dispatch.
fn loop_cost(n: u64) -> u64 {
    n + 3
}

/// Loop cost of one tiled product in step.wgsl (rows x k matrix), per invocation.
fn gemm_iters(rows: u32, ka: u32, kb: u32) -> u64 {
    let nrc = u64::from(rows.div_ceil(CHUNK_ROWS));
    let nkc = u64::from((ka + kb).div_ceil(CHUNK_K));
    loop_cost(nrc) + nrc * (loop_cost(nkc) + nkc * loop_cost(u64::from(CHUNK_K4)))
}

/// Loop cost of one column-kernel matrix-vector product (rows x (ka + kb) matrix: a state loop and an
/// input loop per row).
fn matvec_iters(rows: u32, ka: u32, kb: u32) -> u64 {
    let r = u64::from(rows);
    loop_cost(r) + r * (loop_cost(u64::from(ka)) + loop_cost(u64::from(kb)))
}

/// A conservative bound of the loop iterations one invocation of `kernel` runs per simulation step:
/// every loop of step.wgsl counted with [`loop_cost`], whether or not the driver unrolls it, plus a
/// quarter.
pub fn loop_iterations_per_step(batch: &Batch, kernel: GpuKernel) -> u64 {
    let mul = match kernel {
        GpuKernel::Tiled => gemm_iters,
        GpuKernel::Column => matvec_iters,
    };
    let h = &batch.header;
    let nc = u64::from(h.n_cases);
    // The step loop, the grid search, the plant outputs and the state update.
    let mut n = 1 + loop_cost(u64::from(h.n_grid));
    n += mul(h.n_y, h.n_x, 4) + mul(h.n_x, h.n_x, 4);
    // Controllers (outputs, then state updates) and MDFs (residual and state update).
    n += 3 * loop_cost(nc);
    let mut max_ctrl_y = 0u64;
    for c in &batch.ctrls {
        let s = &c.sys;
        n += mul(s.n_y, s.n_x, s.n_u) + mul(s.n_x, s.n_x, s.n_u);
        max_ctrl_y = max_ctrl_y.max(u64::from(s.n_y));
    }
    for q in &batch.mdfs {
        let s = &q.sys;
        n += mul(1, s.n_x, s.n_u) + mul(s.n_x, s.n_x, s.n_u);
    }
    // Per-column phases: mmac commands (every controller's outputs), feedthrough, dominant case,
    // evaluators (three loops over the cases).
    n += loop_cost(nc)
        + nc * loop_cost(max_ctrl_y)
        + loop_cost(u64::from(h.n_y))
        + loop_cost(nc)
        + 3 * loop_cost(nc);
    n + n / 4 + 64
}

/// Steps per dispatch for this batch: as many as the loop budget allows, within
/// [1, [`MAX_STEPS_PER_DISPATCH`]].
pub fn steps_per_dispatch(batch: &Batch, kernel: GpuKernel) -> u32 {
    let per = loop_iterations_per_step(batch, kernel).max(1);
    let s = (LOOP_BUDGET / per).clamp(1, u64::from(MAX_STEPS_PER_DISPATCH));
    u32::try_from(s).unwrap_or(MAX_STEPS_PER_DISPATCH)
}

/// Checks the batch invariants the shader relies on (the CPU backend would panic on a violation).
fn check_batch(batch: &Batch) -> Result<(), EngineError> {
    let h = &batch.header;
    let bad = |m: String| Err(EngineError::Internal(format!("batch: {m}")));
    let nc = h.n_cases as usize;
    if batch.runs.len() != h.n_runs as usize {
        return bad(format!(
            "{} runs, header says {}",
            batch.runs.len(),
            h.n_runs
        ));
    }
    if batch.plants.len() != h.n_slots as usize
        || batch.slot_mass_kg.len() != batch.plants.len()
        || h.n_grid == 0
    {
        return bad("plant slots differ from the header".into());
    }
    if h.has_mdf != u32::from(!batch.mdfs.is_empty()) || (h.has_mdf == 1 && batch.mdfs.len() != nc)
    {
        return bad(format!(
            "{} MDFs for {nc} cases (has_mdf = {})",
            batch.mdfs.len(),
            h.has_mdf
        ));
    }
    if h.has_ctrl != u32::from(!batch.ctrls.is_empty())
        || (h.has_ctrl == 1 && batch.ctrls.len() != nc)
    {
        return bad(format!(
            "{} controllers for {nc} cases (has_ctrl = {})",
            batch.ctrls.len(),
            h.has_ctrl
        ));
    }
    if h.wrbm_row >= h.n_y || (nc > 0 && h.initial_case as usize >= nc) {
        return bad("wrbm row or initial case out of range".into());
    }
    let in_data = |off: u32, len: u32| (off as usize) + (len as usize) <= batch.data.len();
    for (j, p) in batch.plants.iter().enumerate() {
        let ok = p.n_x == h.n_x
            && p.n_y == h.n_y
            && p.n_u == 4
            && in_data(p.a, p.n_x * p.n_x)
            && in_data(p.b, p.n_x * 4)
            && in_data(p.c, p.n_y * p.n_x)
            && in_data(p.d, p.n_y * 4);
        if !ok {
            return bad(format!(
                "plant slot {j} has inconsistent dimensions or offsets"
            ));
        }
    }
    let in_route = |off: u32, len: u32| (off as usize) + (len as usize) <= batch.route.len();
    for (what, list, sig) in [
        ("MDF", &batch.mdfs, h.n_y + 2),
        ("controller", &batch.ctrls, h.n_y),
    ] {
        for (i, r) in list.iter().enumerate() {
            let s = &r.sys;
            let ok = in_data(s.a, s.n_x * s.n_x)
                && in_data(s.b, s.n_x * s.n_u)
                && in_data(s.c, s.n_y * s.n_x)
                && in_data(s.d, s.n_y * s.n_u)
                && in_route(r.in_route, s.n_u)
                && batch.route[r.in_route as usize..(r.in_route + s.n_u) as usize]
                    .iter()
                    .all(|&k| k < sig);
            let outs_ok = if what == "MDF" {
                s.n_y == 1
            } else {
                in_route(r.out_route, s.n_y)
                    && batch.route[r.out_route as usize..(r.out_route + s.n_y) as usize]
                        .iter()
                        .all(|&k| k < 2)
            };
            if !ok || !outs_ok {
                return bad(format!(
                    "{what} {i} has inconsistent dimensions, offsets or routes"
                ));
            }
        }
    }
    for (i, r) in batch.runs.iter().enumerate() {
        let slot_ok = r.slot == NO_SLOT || (r.slot as usize) < batch.plants.len();
        let case_ok = match r.mode {
            mode::MATCHED => (r.true_case as usize) < nc && h.has_ctrl == 1,
            mode::FIXED => (r.fixed_case as usize) < nc && h.has_ctrl == 1,
            mode::MMAC => h.has_ctrl == 1,
            _ => true,
        };
        if !slot_ok || !case_ok {
            return bad(format!(
                "run {i} names a plant slot or case that does not exist"
            ));
        }
    }
    Ok(())
}

// ---------------------------------------------------------------------------------------------------
// The backend.

/// Which compute kernel of step.wgsl steps the batch. Both run the same sequence of DESIGN.md §3 and
/// give the same results to f32 rounding.
#[derive(Copy, Clone, Debug, PartialEq, Eq)]
pub enum GpuKernel {
    /// `step`: a workgroup of 256 invocations steps a tile of 32 columns with one mass trajectory,
    /// every matrix staged once per step in workgroup memory (for real GPUs and large systems).
    Tiled,
    /// `step_col`: one invocation per column, plain matrix-vector loops, no barriers (for software
    /// drivers, where barriers and idle SIMD lanes are expensive, and small systems).
    Column,
}

impl GpuKernel {
    /// Name used in logs and in `GUSTSWEEP_GPU_KERNEL` (`tiled` or `column`).
    pub fn label(self) -> &'static str {
        match self {
            GpuKernel::Tiled => "tiled",
            GpuKernel::Column => "column",
        }
    }

    /// Columns a chunk is a multiple of (one tile, or one column-kernel workgroup).
    fn granule(self) -> u32 {
        match self {
            GpuKernel::Tiled => TILE,
            GpuKernel::Column => COL_WG,
        }
    }
}

/// Statistics of one GPU simulation (for run.json and benchmarks).
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct GpuStats {
    /// Kernel used.
    pub kernel: Option<GpuKernel>,
    /// Columns stepped (runs plus tile padding).
    pub columns: usize,
    /// Chunks the batch was cut into (one per storage binding's worth of state).
    pub chunks: usize,
    /// Compute dispatches of the time loop, all chunks together.
    pub dispatches: usize,
    /// Simulation steps per dispatch.
    pub steps_per_dispatch: u32,
}

/// The GPU backend: one device, one queue and the compute pipelines of `shaders/step.wgsl`, created
/// once per run.
pub struct GpuBackend {
    device: wgpu::Device,
    queue: wgpu::Queue,
    info: wgpu::AdapterInfo,
    limits: wgpu::Limits,
    layout: wgpu::BindGroupLayout,
    init: wgpu::ComputePipeline,
    step: wgpu::ComputePipeline,
    step_col: wgpu::ComputePipeline,
    finish: wgpu::ComputePipeline,
    kernel: GpuKernel,
    errors: Arc<Mutex<Vec<String>>>,
}

impl std::fmt::Debug for GpuBackend {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("GpuBackend")
            .field("adapter", &self.info.name)
            .field("backend", &self.info.backend)
            .finish()
    }
}

/// Limits the shader needs, with the largest storage bindings and buffers the adapter allows.
fn required_limits(adapter: &wgpu::Limits) -> wgpu::Limits {
    let mut l = wgpu::Limits::downlevel_defaults();
    l.max_storage_buffers_per_shader_stage = N_STORAGE_BUFFERS;
    l.max_compute_workgroup_storage_size =
        l.max_compute_workgroup_storage_size.max(WORKGROUP_BYTES);
    l.max_compute_invocations_per_workgroup = l.max_compute_invocations_per_workgroup.max(WG_SIZE);
    l.max_compute_workgroup_size_x = l.max_compute_workgroup_size_x.max(WG_SIZE);
    l.max_storage_buffer_binding_size = adapter.max_storage_buffer_binding_size;
    l.max_buffer_size = adapter.max_buffer_size;
    l.max_compute_workgroups_per_dimension = adapter.max_compute_workgroups_per_dimension;
    l
}

/// Preference order of adapter kinds: real GPUs first, software rasterisers last.
fn rank(info: &wgpu::AdapterInfo) -> (u8, u8) {
    let kind = match info.device_type {
        wgpu::DeviceType::DiscreteGpu => 0,
        wgpu::DeviceType::IntegratedGpu => 1,
        wgpu::DeviceType::VirtualGpu => 2,
        wgpu::DeviceType::Other => 3,
        wgpu::DeviceType::Cpu => 4,
    };
    let api = match info.backend {
        wgpu::Backend::Vulkan | wgpu::Backend::Metal | wgpu::Backend::Dx12 => 0,
        _ => 1,
    };
    (kind, api)
}

fn bind(binding: u32, buf: &wgpu::Buffer) -> wgpu::BindGroupEntry<'_> {
    wgpu::BindGroupEntry {
        binding,
        resource: buf.as_entire_binding(),
    }
}

fn gpu_err(context: &str, e: impl std::fmt::Display) -> EngineError {
    EngineError::Gpu(format!("{context}: {e}"))
}

impl GpuBackend {
    /// Finds the best adapter that can run the shader (discrete, then integrated, ... then software;
    /// `WGPU_BACKEND` restricts the APIs searched), creates the device and compiles the pipelines.
    /// Without a usable adapter it returns `EngineError::Gpu("no GPU adapter found ...")` at once.
    pub fn new() -> Result<Self, EngineError> {
        let desc = wgpu::InstanceDescriptor::new_without_display_handle_from_env();
        let backends = desc.backends;
        let instance = wgpu::Instance::new(desc);
        let adapters = pollster::block_on(instance.enumerate_adapters(backends));
        let mut seen = Vec::new();
        let mut best: Option<(wgpu::Adapter, wgpu::AdapterInfo)> = None;
        for a in adapters {
            let info = a.get_info();
            seen.push(format!(
                "{} ({:?}, {:?})",
                info.name, info.backend, info.device_type
            ));
            let limits = a.limits();
            let compute = a
                .get_downlevel_capabilities()
                .flags
                .contains(wgpu::DownlevelFlags::COMPUTE_SHADERS);
            if !compute || !required_limits(&limits).check_limits(&limits) {
                continue;
            }
            if best.as_ref().is_none_or(|(_, b)| rank(&info) < rank(b)) {
                best = Some((a, info));
            }
        }
        let Some((adapter, info)) = best else {
            return Err(EngineError::Gpu(if seen.is_empty() {
                "no GPU adapter found (wgpu sees none; for the software Vulkan driver install \
                 mesa-vulkan-drivers and libvulkan1)"
                    .to_string()
            } else {
                format!(
                    "no GPU adapter found that runs compute shaders with {N_STORAGE_BUFFERS} storage buffers \
                     (adapters seen: {})",
                    seen.join(", ")
                )
            }));
        };
        let limits = required_limits(&adapter.limits());
        let (device, queue) = pollster::block_on(adapter.request_device(&wgpu::DeviceDescriptor {
            label: Some("gustsweep"),
            required_features: wgpu::Features::empty(),
            required_limits: limits.clone(),
            experimental_features: wgpu::ExperimentalFeatures::disabled(),
            memory_hints: wgpu::MemoryHints::Performance,
            trace: wgpu::Trace::Off,
        }))
        .map_err(|e| gpu_err(&format!("requesting a device on {}", info.name), e))?;
        let errors: Arc<Mutex<Vec<String>>> = Arc::new(Mutex::new(Vec::new()));
        let sink = Arc::clone(&errors);
        device.on_uncaptured_error(Arc::new(move |e: wgpu::Error| {
            if let Ok(mut v) = sink.lock() {
                v.push(e.to_string());
            }
        }));
        let scope = device.push_error_scope(wgpu::ErrorFilter::Validation);
        let module = device.create_shader_module(wgpu::ShaderModuleDescriptor {
            label: Some("step.wgsl"),
            source: wgpu::ShaderSource::Wgsl(STEP_WGSL.into()),
        });
        let storage = |binding: u32, read_only: bool| wgpu::BindGroupLayoutEntry {
            binding,
            visibility: wgpu::ShaderStages::COMPUTE,
            ty: wgpu::BindingType::Buffer {
                ty: wgpu::BufferBindingType::Storage { read_only },
                has_dynamic_offset: false,
                min_binding_size: None,
            },
            count: None,
        };
        let mut entries: Vec<wgpu::BindGroupLayoutEntry> =
            (0..9).map(|b| storage(b, true)).collect();
        entries.extend((9..12).map(|b| storage(b, false)));
        entries.push(wgpu::BindGroupLayoutEntry {
            binding: 12,
            visibility: wgpu::ShaderStages::COMPUTE,
            ty: wgpu::BindingType::Buffer {
                ty: wgpu::BufferBindingType::Uniform,
                has_dynamic_offset: true,
                min_binding_size: wgpu::BufferSize::new(std::mem::size_of::<Dispatch>() as u64),
            },
            count: None,
        });
        let layout = device.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
            label: Some("step"),
            entries: &entries,
        });
        let pl = device.create_pipeline_layout(&wgpu::PipelineLayoutDescriptor {
            label: Some("step"),
            bind_group_layouts: &[Some(&layout)],
            immediate_size: 0,
        });
        let pipeline = |entry: &str| {
            device.create_compute_pipeline(&wgpu::ComputePipelineDescriptor {
                label: Some(entry),
                layout: Some(&pl),
                module: &module,
                entry_point: Some(entry),
                compilation_options: wgpu::PipelineCompilationOptions::default(),
                cache: None,
            })
        };
        let (init, step, step_col, finish) = (
            pipeline("init"),
            pipeline("step"),
            pipeline("step_col"),
            pipeline("finish"),
        );
        if let Some(e) = pollster::block_on(scope.pop()) {
            return Err(gpu_err("compiling shaders/step.wgsl", e));
        }
        let kernel = match std::env::var("GUSTSWEEP_GPU_KERNEL").as_deref() {
            Ok("tiled") => GpuKernel::Tiled,
            Ok("column") => GpuKernel::Column,
            Ok(other) => {
                return Err(EngineError::Gpu(format!(
                    "GUSTSWEEP_GPU_KERNEL must be 'tiled' or 'column', got '{other}'"
                )))
            }
            Err(_) if info.device_type == wgpu::DeviceType::Cpu => GpuKernel::Column,
            Err(_) => GpuKernel::Tiled,
        };
        Ok(Self {
            device,
            queue,
            info,
            limits,
            layout,
            init,
            step,
            step_col,
            finish,
            kernel,
            errors,
        })
    }

    /// The kernel [`GpuBackend::simulate`] uses: `column` on software drivers, `tiled` on GPUs, unless
    /// `GUSTSWEEP_GPU_KERNEL` names one.
    pub fn kernel(&self) -> GpuKernel {
        self.kernel
    }

    /// Chooses the kernel for the following simulations.
    pub fn set_kernel(&mut self, kernel: GpuKernel) {
        self.kernel = kernel;
    }

    /// Name of the adapter (e.g. `NVIDIA H100 80GB HBM3`, `llvmpipe (LLVM 15.0.6, 256 bits)`).
    pub fn adapter_name(&self) -> String {
        self.info.name.clone()
    }

    /// Graphics API and driver, e.g. `Vulkan, llvmpipe, Mesa 22.3.6 (LLVM 15.0.6)`.
    pub fn driver(&self) -> String {
        format!(
            "{:?}, {}, {}",
            self.info.backend, self.info.driver, self.info.driver_info
        )
    }

    /// Kind of device: `discrete`, `integrated`, `virtual`, `cpu` (a software driver) or `other`.
    pub fn device_kind(&self) -> &'static str {
        match self.info.device_type {
            wgpu::DeviceType::DiscreteGpu => "discrete",
            wgpu::DeviceType::IntegratedGpu => "integrated",
            wgpu::DeviceType::VirtualGpu => "virtual",
            wgpu::DeviceType::Cpu => "cpu",
            wgpu::DeviceType::Other => "other",
        }
    }

    /// Largest storage binding the device was created with, in bytes (state chunks are cut to fit it).
    pub fn max_binding_bytes(&self) -> u64 {
        self.limits
            .max_storage_buffer_binding_size
            .min(self.limits.max_buffer_size)
    }

    /// Steps every run of the batch on the device (f32) and returns one output per run, in batch order.
    pub fn simulate(&self, batch: &Batch) -> Result<Vec<RunOutput>, EngineError> {
        self.simulate_with_stats(batch, None, None).map(|(o, _)| o)
    }

    /// As [`GpuBackend::simulate`], also returning how the batch was cut. `max_chunk_columns` caps the
    /// columns per chunk (tests use it to exercise chunking on small batches); `None`: as many as one
    /// storage binding holds. `progress`, when given, counts up to the number of runs as the device
    /// steps through the batch (in runs-equivalents: runs of a chunk times the fraction of its steps
    /// done), for a progress display on another thread.
    pub fn simulate_with_stats(
        &self,
        batch: &Batch,
        max_chunk_columns: Option<u32>,
        progress: Option<&AtomicUsize>,
    ) -> Result<(Vec<RunOutput>, GpuStats), EngineError> {
        check_batch(batch)?;
        let h = &batch.header;
        let kernel = self.kernel;
        let spd = steps_per_dispatch(batch, kernel);
        let per_step = loop_iterations_per_step(batch, kernel);
        if self.info.device_type == wgpu::DeviceType::Cpu && per_step > 65_535 {
            return Err(EngineError::Gpu(format!(
                "one step of these systems needs about {per_step} loop iterations per invocation, more than \
                 the 65,535 the software driver {} runs: use the CPU backend",
                self.info.name
            )));
        }
        if batch.runs.is_empty() {
            return Ok((
                Vec::new(),
                GpuStats {
                    kernel: Some(kernel),
                    steps_per_dispatch: spd,
                    ..GpuStats::default()
                },
            ));
        }
        let cols = columns(&batch.runs, kernel);
        let n_cols_total =
            u32::try_from(cols.len()).map_err(|_| EngineError::Gpu("too many runs".into()))?;
        // Chunk capacity: every per-column buffer within one storage binding, at most the dispatchable
        // workgroups, and a multiple of TILE.
        let (probe, _) = state_layout(batch, 0);
        let per_col = [
            u64::from(probe.n_f32_rows) * 4,
            u64::from(probe.n_u32_rows) * 4,
            std::mem::size_of::<RunParamsGpu>() as u64,
            std::mem::size_of::<RunOutputGpu>() as u64,
        ]
        .into_iter()
        .max()
        .unwrap_or(4);
        let by_binding = self.max_binding_bytes() / per_col;
        let granule = u64::from(kernel.granule());
        let by_dispatch = u64::from(self.limits.max_compute_workgroups_per_dimension) * granule;
        let mut limit = by_binding.min(by_dispatch);
        if let Some(m) = max_chunk_columns {
            limit = limit.min(u64::from(m));
        }
        let limit = limit / granule * granule;
        if limit == 0 {
            return Err(EngineError::Gpu(format!(
                "one workgroup of {granule} runs needs {} bytes of state per storage binding, the device allows {}",
                per_col * granule,
                self.max_binding_bytes()
            )));
        }
        // Tiled columns come in whole tiles, so a chunk boundary is always a tile boundary.
        let cap = u32::try_from(limit.min(u64::from(n_cols_total))).unwrap_or(u32::MAX);
        let data: Vec<f32> = batch.data.iter().map(|&v| f32_of(v)).collect();
        if (data.len() as u64) * 4 > self.max_binding_bytes() {
            return Err(EngineError::Gpu(format!(
                "the system matrices need {} bytes, more than one storage binding ({} bytes)",
                data.len() * 4,
                self.max_binding_bytes()
            )));
        }
        let errors_before = self.take_errors();
        debug_assert!(errors_before.is_empty());
        let oom = self.device.push_error_scope(wgpu::ErrorFilter::OutOfMemory);
        let val = self.device.push_error_scope(wgpu::ErrorFilter::Validation);
        let result = self.run_chunks(batch, &cols, cap, spd, &data, kernel, progress);
        let val_err = pollster::block_on(val.pop());
        let oom_err = pollster::block_on(oom.pop());
        if let Some(e) = oom_err {
            return Err(gpu_err("out of device memory", e));
        }
        if let Some(e) = val_err {
            return Err(gpu_err("device error", e));
        }
        let late = self.take_errors();
        if !late.is_empty() {
            return Err(EngineError::Gpu(late.join("; ")));
        }
        let (outputs, chunks, dispatches) = result?;
        let stats = GpuStats {
            kernel: Some(kernel),
            columns: cols.len(),
            chunks,
            dispatches,
            steps_per_dispatch: spd,
        };
        debug_assert_eq!(outputs.len(), h.n_runs as usize);
        Ok((outputs, stats))
    }

    fn take_errors(&self) -> Vec<String> {
        self.errors
            .lock()
            .map(|mut v| std::mem::take(&mut *v))
            .unwrap_or_default()
    }

    fn buffer_init(&self, label: &str, bytes: &[u8], usage: wgpu::BufferUsages) -> wgpu::Buffer {
        // Zero-sized bindings are invalid: pad empty arrays to one 16-byte element.
        let pad = [0u8; 16];
        let contents = if bytes.is_empty() { &pad[..] } else { bytes };
        self.device
            .create_buffer_init(&wgpu::util::BufferInitDescriptor {
                label: Some(label),
                contents,
                usage,
            })
    }

    fn buffer(&self, label: &str, size: u64, usage: wgpu::BufferUsages) -> wgpu::Buffer {
        self.device.create_buffer(&wgpu::BufferDescriptor {
            label: Some(label),
            size: size.max(16).next_multiple_of(4),
            usage,
            mapped_at_creation: false,
        })
    }

    /// Uploads the batch once and steps it chunk by chunk; returns outputs, chunk and dispatch counts.
    #[allow(clippy::too_many_lines, clippy::too_many_arguments)]
    fn run_chunks(
        &self,
        batch: &Batch,
        cols: &[Option<usize>],
        cap: u32,
        spd: u32,
        data: &[f32],
        kernel: GpuKernel,
        progress: Option<&AtomicUsize>,
    ) -> Result<(Vec<RunOutput>, usize, usize), EngineError> {
        use wgpu::BufferUsages as U;
        let h = &batch.header;
        let ro = U::STORAGE;
        let header = BatchHeaderGpu::of(h);
        let slot_mass: Vec<f32> = batch.slot_mass_kg.iter().map(|&v| f32_of(v)).collect();
        let mut subs = batch.mdfs.clone();
        subs.extend_from_slice(&batch.ctrls);
        // The plan's n_cols (the row stride of the state) is each chunk's column count; written per chunk.
        let (layout, off) = state_layout(batch, cap);
        let plan_bytes = |n_cols: u32| {
            let mut b = bytemuck::bytes_of(&StateLayout { n_cols, ..layout }).to_vec();
            b.extend_from_slice(bytemuck::cast_slice(&off));
            b
        };
        let b_header = self.buffer_init("header", bytemuck::bytes_of(&header), ro);
        let b_data = self.buffer_init("data", bytemuck::cast_slice(data), ro);
        let b_route = self.buffer_init("route", bytemuck::cast_slice(&batch.route), ro);
        let b_mass = self.buffer_init("slot_mass", bytemuck::cast_slice(&slot_mass), ro);
        let b_plants = self.buffer_init("plants", bytemuck::cast_slice(&batch.plants), ro);
        let b_subs = if subs.is_empty() {
            self.buffer_init("subs", &[0u8; 40], ro)
        } else {
            self.buffer_init("subs", bytemuck::cast_slice(&subs), ro)
        };
        let b_plan = self.buffer_init("plan", &plan_bytes(cap), ro | U::COPY_DST);
        // Step ranges, one uniform slot per dispatch (dynamic offsets).
        let align32 = self.limits.min_uniform_buffer_offset_alignment.max(16);
        let align = u64::from(align32);
        let align_us = align32 as usize;
        let n_disp = h.n_steps.div_ceil(spd) as usize;
        if (n_disp as u64) * align > u64::from(u32::MAX) {
            return Err(EngineError::Gpu(format!(
                "{} steps need {n_disp} dispatches, more than one uniform buffer of dynamic offsets addresses",
                h.n_steps
            )));
        }
        let mut uni = vec![0u8; n_disp * align_us];
        for d in 0..n_disp {
            #[allow(clippy::cast_possible_truncation)]
            let k0 = d as u32 * spd;
            let rec = Dispatch {
                k0,
                k1: (k0 + spd).min(h.n_steps),
                _pad0: 0,
                _pad1: 0,
            };
            let at = d * align_us;
            uni[at..at + 16].copy_from_slice(bytemuck::bytes_of(&rec));
        }
        let b_disp = self.buffer_init("dispatch", &uni, U::UNIFORM);
        // Per-chunk buffers, reused by every chunk.
        let capu = u64::from(cap);
        let b_runs = self.buffer(
            "runs",
            capu * std::mem::size_of::<RunParamsGpu>() as u64,
            U::STORAGE | U::COPY_DST,
        );
        let b_aux = self.buffer(
            "aux",
            capu * std::mem::size_of::<ColAux>() as u64,
            U::STORAGE | U::COPY_DST,
        );
        let b_stf = self.buffer(
            "state_f32",
            capu * u64::from(layout.n_f32_rows) * 4,
            U::STORAGE | U::COPY_DST,
        );
        let b_stu = self.buffer(
            "state_u32",
            capu * u64::from(layout.n_u32_rows) * 4,
            U::STORAGE | U::COPY_DST,
        );
        let out_bytes = capu * std::mem::size_of::<RunOutputGpu>() as u64;
        let b_out = self.buffer("outputs", out_bytes, U::STORAGE | U::COPY_SRC);
        let b_read = self.buffer("readback", out_bytes, U::MAP_READ | U::COPY_DST);
        let bg = self.device.create_bind_group(&wgpu::BindGroupDescriptor {
            label: Some("step"),
            layout: &self.layout,
            entries: &[
                bind(0, &b_header),
                bind(1, &b_data),
                bind(2, &b_route),
                bind(3, &b_mass),
                bind(4, &b_plants),
                bind(5, &b_subs),
                bind(6, &b_runs),
                bind(7, &b_aux),
                bind(8, &b_plan),
                bind(9, &b_stf),
                bind(10, &b_stu),
                bind(11, &b_out),
                wgpu::BindGroupEntry {
                    binding: 12,
                    resource: wgpu::BindingResource::Buffer(wgpu::BufferBinding {
                        buffer: &b_disp,
                        offset: 0,
                        size: wgpu::BufferSize::new(std::mem::size_of::<Dispatch>() as u64),
                    }),
                },
            ],
        });
        let mut outputs = vec![RunOutput::default(); batch.runs.len()];
        let (mut chunks, mut dispatches, mut runs_before) = (0usize, 0usize, 0usize);
        for chunk in cols.chunks(cap as usize) {
            // Columns: the run (padding repeats the tile's first run, or the last run) and its derived
            // values. The tiled kernel skips the controllers of tiles without a run that uses one.
            let mut runs = Vec::with_capacity(chunk.len());
            let mut aux = Vec::with_capacity(chunk.len());
            let mut last = chunk[0].expect("a chunk starts with a run");
            for tile in chunk.chunks(kernel.granule() as usize) {
                let lead = tile[0].unwrap_or(last);
                let tile_ctrl = tile
                    .iter()
                    .flatten()
                    .any(|&r| batch.runs[r].mode != mode::OPEN_LOOP);
                for c in tile {
                    let src = c.unwrap_or(if kernel == GpuKernel::Tiled {
                        lead
                    } else {
                        last
                    });
                    last = src;
                    let r = &batch.runs[src];
                    let use_ctrl = match kernel {
                        GpuKernel::Tiled => tile_ctrl,
                        GpuKernel::Column => r.mode != mode::OPEN_LOOP,
                    };
                    runs.push(RunParamsGpu::of(r));
                    aux.push(ColAux {
                        run: c.map_or(u32::MAX, |i| u32::try_from(i).unwrap_or(u32::MAX)),
                        k_exc: first_step_at_or_after(r.exc_t_s, h.dt_s, h.n_steps),
                        use_ctrl: u32::from(use_ctrl),
                        tau_offset_s: f32_of(f64::from(r.k_gust) * h.dt_s - r.t_gust_s),
                    });
                }
            }
            self.queue
                .write_buffer(&b_runs, 0, bytemuck::cast_slice(&runs));
            self.queue
                .write_buffer(&b_aux, 0, bytemuck::cast_slice(&aux));
            let n = u32::try_from(chunk.len())
                .map_err(|_| EngineError::Gpu("too many columns".into()))?;
            self.queue.write_buffer(&b_plan, 0, &plan_bytes(n));
            let groups = n.div_ceil(kernel.granule());
            let chunk_out_bytes = u64::from(n) * std::mem::size_of::<RunOutputGpu>() as u64;
            // The time loop goes to the queue in up to PROGRESS_SEGMENTS command buffers. Two are kept in
            // flight (no idle gaps on the device): after submitting one, the host waits for the one
            // before and reports progress. (Software drivers may execute a command buffer inside
            // `submit`; progress is then reported one segment late, still steadily.)
            let per_segment = n_disp.div_ceil(PROGRESS_SEGMENTS).max(1);
            let chunk_runs = chunk.iter().flatten().count();
            let wait = |idx: wgpu::SubmissionIndex, d1: usize| -> Result<(), EngineError> {
                self.device
                    .poll(wgpu::PollType::Wait {
                        submission_index: Some(idx),
                        timeout: None,
                    })
                    .map_err(|e| gpu_err("waiting for the device", e))?;
                if let Some(p) = progress {
                    let steps_done = (d1 as u64 * u64::from(spd)).min(u64::from(h.n_steps));
                    #[allow(clippy::cast_possible_truncation)]
                    let runs_done =
                        (chunk_runs as u64 * steps_done / u64::from(h.n_steps.max(1))) as usize;
                    p.store(runs_before + runs_done, Ordering::Relaxed);
                }
                Ok(())
            };
            let mut readback = None;
            let mut in_flight: Option<(wgpu::SubmissionIndex, usize)> = None;
            let mut d0 = 0;
            loop {
                let d1 = (d0 + per_segment).min(n_disp);
                let (first, last) = (d0 == 0, d1 == n_disp);
                let mut enc = self
                    .device
                    .create_command_encoder(&wgpu::CommandEncoderDescriptor {
                        label: Some("sweep"),
                    });
                if first {
                    enc.clear_buffer(&b_stf, 0, None);
                    enc.clear_buffer(&b_stu, 0, None);
                }
                {
                    let mut pass = enc.begin_compute_pass(&wgpu::ComputePassDescriptor {
                        label: Some("sweep"),
                        timestamp_writes: None,
                    });
                    if first {
                        pass.set_pipeline(&self.init);
                        pass.set_bind_group(0, &bg, &[0]);
                        pass.dispatch_workgroups(n.div_ceil(WG_SIZE), 1, 1);
                    }
                    pass.set_pipeline(match kernel {
                        GpuKernel::Tiled => &self.step,
                        GpuKernel::Column => &self.step_col,
                    });
                    for d in d0..d1 {
                        #[allow(clippy::cast_possible_truncation)]
                        let offset = (d as u64 * align) as u32;
                        pass.set_bind_group(0, &bg, &[offset]);
                        pass.dispatch_workgroups(groups, 1, 1);
                    }
                    if last {
                        pass.set_pipeline(&self.finish);
                        pass.set_bind_group(0, &bg, &[0]);
                        pass.dispatch_workgroups(n.div_ceil(WG_SIZE), 1, 1);
                    }
                }
                if last {
                    enc.copy_buffer_to_buffer(&b_out, 0, &b_read, 0, chunk_out_bytes);
                }
                let idx = self.queue.submit([enc.finish()]);
                if last {
                    let (tx, rx) = std::sync::mpsc::channel();
                    b_read.map_async(wgpu::MapMode::Read, ..chunk_out_bytes, move |r| {
                        let _ = tx.send(r);
                    });
                    readback = Some(rx);
                }
                if let Some((prev, prev_d1)) = in_flight.replace((idx, d1)) {
                    wait(prev, prev_d1)?;
                }
                if last {
                    break;
                }
                d0 = d1;
            }
            if let Some((idx, d1)) = in_flight {
                wait(idx, d1)?;
            }
            readback
                .ok_or_else(|| EngineError::Internal("no readback was queued".into()))?
                .recv()
                .map_err(|e| gpu_err("reading results back", e))?
                .map_err(|e| gpu_err("reading results back", e))?;
            {
                let view = b_read
                    .get_mapped_range(..chunk_out_bytes)
                    .map_err(|e| gpu_err("reading results back", e))?;
                let outs: Vec<RunOutputGpu> = bytemuck::pod_collect_to_vec(&view[..]);
                for (c, o) in chunk.iter().zip(outs) {
                    if let Some(r) = c {
                        outputs[*r] = o.to_output();
                    }
                }
            }
            b_read.unmap();
            runs_before += chunk_runs;
            chunks += 1;
            dispatches += n_disp;
        }
        Ok((outputs, chunks, dispatches))
    }
}

#[cfg(test)]
#[allow(clippy::cast_possible_truncation)]
mod tests {
    use super::*;
    use crate::engine::batch::{status, RoutedSys, NO_CASE};
    use naga::{Expression, Literal, Module, TypeInner};
    use std::mem::{offset_of, size_of};

    fn module() -> Module {
        naga::front::wgsl::parse_str(STEP_WGSL)
            .unwrap_or_else(|e| panic!("{}", e.emit_to_string(STEP_WGSL)))
    }

    /// Every shader parses and validates with naga (no GPU needed).
    #[test]
    fn shader_parses_and_validates() {
        let m = module();
        let mut v = naga::valid::Validator::new(
            naga::valid::ValidationFlags::all(),
            naga::valid::Capabilities::default(),
        );
        if let Err(e) = v.validate(&m) {
            panic!("{}", e.emit_to_string(STEP_WGSL));
        }
        let entries: Vec<&str> = m.entry_points.iter().map(|e| e.name.as_str()).collect();
        assert_eq!(entries, ["init", "step", "step_col", "finish"]);
        for e in &m.entry_points {
            let want = if e.name == "step_col" {
                COL_WG
            } else {
                WG_SIZE
            };
            assert_eq!(e.workgroup_size, [want, 1, 1], "{}", e.name);
        }
    }

    /// (name, offset) of every member of a WGSL struct, and its size.
    fn wgsl_struct(m: &Module, name: &str) -> (Vec<(String, u32)>, u32) {
        let ty = m
            .types
            .iter()
            .find(|(_, t)| t.name.as_deref() == Some(name))
            .unwrap_or_else(|| panic!("no struct {name} in step.wgsl"))
            .1;
        match &ty.inner {
            TypeInner::Struct { members, span } => (
                members
                    .iter()
                    .map(|mm| (mm.name.clone().unwrap_or_default(), mm.offset))
                    .collect(),
                *span,
            ),
            other => panic!("{name} is not a struct: {other:?}"),
        }
    }

    macro_rules! rust_layout {
        ($t:ty, [$($f:ident),* $(,)?]) => {
            (vec![$((stringify!($f).to_string(), offset_of!($t, $f) as u32)),*], size_of::<$t>() as u32)
        };
    }

    /// The host Pod structs and the WGSL structs have the same members, offsets and sizes.
    #[test]
    fn wgsl_structs_match_rust() {
        let m = module();
        let cases = [
            (
                "SysDesc",
                rust_layout!(SysDesc, [n_x, n_u, n_y, every, a, b, c, d]),
            ),
            (
                "RoutedSys",
                rust_layout!(RoutedSys, [sys, in_route, out_route]),
            ),
            (
                "BatchHeader",
                rust_layout!(
                    BatchHeaderGpu,
                    [
                        dt_s,
                        airspeed_mps,
                        eval_alpha,
                        eval_beta,
                        eval_decay,
                        eval_gain,
                        sw_phi,
                        sw_gamma,
                        sw_c,
                        sw_x1,
                        diverge_bound,
                        n_runs,
                        n_steps,
                        n_x,
                        n_y,
                        n_cases,
                        n_grid,
                        n_slots,
                        wrbm_row,
                        has_mdf,
                        has_ctrl,
                        initial_case,
                        max_mdf_x,
                        max_ctrl_x,
                        _pad
                    ]
                ),
            ),
            (
                "RunParams",
                rust_layout!(
                    RunParamsGpu,
                    [
                        hgust_m,
                        amplitude_mps,
                        t_gust_s,
                        mass_from_kg,
                        mass_to_kg,
                        ramp_t0_s,
                        ramp_duration_s,
                        exc_u_ail_rad,
                        exc_t_s,
                        defl_limit_rad,
                        rate_limit_rad_s,
                        mode,
                        true_case,
                        fixed_case,
                        slot,
                        k_gust,
                        unstable
                    ]
                ),
            ),
            (
                "RunOutput",
                rust_layout!(
                    RunOutputGpu,
                    [
                        wrbm_peak_pos_nm,
                        wrbm_peak_neg_nm,
                        wrbm_at_gust_nm,
                        case_at_gust,
                        status
                    ]
                ),
            ),
            (
                "ColAux",
                rust_layout!(ColAux, [run, k_exc, use_ctrl, tau_offset_s]),
            ),
            (
                "StateLayout",
                rust_layout!(
                    StateLayout,
                    [
                        n_cols,
                        x,
                        z,
                        sum_z,
                        co,
                        q,
                        sum_q,
                        y,
                        u,
                        w,
                        xe,
                        swx,
                        s,
                        rn,
                        re,
                        pp,
                        pn,
                        wg,
                        n_f32_rows,
                        best,
                        status,
                        case_row,
                        n_u32_rows,
                        n_mdf,
                        eval_decay_m1,
                        sw_dphi,
                        _pad
                    ]
                ),
            ),
            ("Dispatch", rust_layout!(Dispatch, [k0, k1, _pad0, _pad1])),
        ];
        for (name, rust) in cases {
            assert_eq!(
                wgsl_struct(&m, name),
                rust,
                "struct {name}: WGSL (members, size) vs Rust"
            );
        }
        // The f64 originals have the same members in the same order as their f32 twins.
        let h = rust_layout!(
            BatchHeader,
            [
                dt_s,
                airspeed_mps,
                eval_alpha,
                eval_beta,
                eval_decay,
                eval_gain,
                sw_phi,
                sw_gamma,
                sw_c,
                sw_x1,
                diverge_bound,
                n_runs,
                n_steps,
                n_x,
                n_y,
                n_cases,
                n_grid,
                n_slots,
                wrbm_row,
                has_mdf,
                has_ctrl,
                initial_case,
                max_mdf_x,
                max_ctrl_x,
                _pad
            ]
        );
        assert_eq!(h.1 as usize, size_of::<BatchHeader>());
        let (plan, _) = wgsl_struct(&m, "Plan");
        assert_eq!(
            plan,
            vec![
                ("l".to_string(), 0),
                ("off".to_string(), size_of::<StateLayout>() as u32)
            ]
        );
    }

    fn wgsl_u32_const(m: &Module, name: &str) -> u32 {
        let c = m
            .constants
            .iter()
            .find(|(_, c)| c.name.as_deref() == Some(name))
            .unwrap_or_else(|| panic!("no const {name} in step.wgsl"))
            .1;
        match m.global_expressions[c.init] {
            Expression::Literal(Literal::U32(v)) => v,
            ref e => panic!("const {name} is {e:?}"),
        }
    }

    /// The shader's tiling constants and sentinels are the host's.
    #[test]
    fn wgsl_constants_match_rust() {
        let m = module();
        for (name, v) in [
            ("TILE", TILE),
            ("ROW_GROUPS", ROW_GROUPS),
            ("WG_SIZE", WG_SIZE),
            ("COL_WG", COL_WG),
            ("CHUNK_ROWS", CHUNK_ROWS),
            ("CHUNK_K", CHUNK_K),
            ("CHUNK_K4", CHUNK_K4),
            ("NO_SLOT", NO_SLOT),
            ("NO_CASE", NO_CASE),
            ("NO_ROUTE", NO_ROUTE),
            ("MODE_MATCHED", mode::MATCHED),
            ("MODE_MMAC", mode::MMAC),
            ("MODE_FIXED", mode::FIXED),
            ("STATUS_OK", status::OK),
            ("STATUS_DIVERGED", status::DIVERGED),
            ("STATUS_UNSTABLE", status::UNSTABLE),
        ] {
            assert_eq!(wgsl_u32_const(&m, name), v, "const {name}");
        }
        // Workgroup memory: m_s is CHUNK_ROWS x CHUNK_K4 vec4, x_s is CHUNK_K4 x TILE vec4.
        let mut bytes = 0;
        for (_, g) in m.global_variables.iter() {
            if g.space == naga::AddressSpace::WorkGroup {
                if let TypeInner::Array {
                    size: naga::ArraySize::Constant(n),
                    stride,
                    ..
                } = m.types[g.ty].inner
                {
                    let want = if g.name.as_deref() == Some("m_s") {
                        CHUNK_ROWS * CHUNK_K4
                    } else {
                        CHUNK_K4 * TILE
                    };
                    assert_eq!(n.get(), want, "{:?}", g.name);
                    bytes += n.get() * stride;
                }
            }
        }
        assert_eq!(bytes, WORKGROUP_BYTES);
    }

    fn run(mass: (f64, f64, f64, f64), slot: u32) -> RunParams {
        RunParams {
            mass_from_kg: mass.0,
            mass_to_kg: mass.1,
            ramp_t0_s: mass.2,
            ramp_duration_s: mass.3,
            slot,
            ..RunParams::default()
        }
    }

    /// Tiles hold one mass trajectory each, every run appears once, padding only at tile ends.
    #[test]
    fn tiles_group_runs_by_trajectory() {
        let a = run((0.3, 0.3, 0.0, 0.0), 1);
        let b = run((0.45, 0.15, 2.0, 10.0), NO_SLOT);
        let c = run((0.2, 0.2, 0.0, 0.0), 5);
        // 40 of a, 1 of b, 5 of c, interleaved.
        let mut runs = Vec::new();
        for i in 0..46 {
            runs.push(match i % 9 {
                0 if runs.iter().filter(|r| **r == b).count() == 0 => b,
                1..=5 if runs.iter().filter(|r| **r == c).count() < 5 => c,
                _ => a,
            });
        }
        let n = |x: RunParams| runs.iter().filter(|r| **r == x).count();
        assert_eq!((n(a), n(b), n(c)), (40, 1, 5));
        let cols = columns(&runs, GpuKernel::Tiled);
        // ceil(40/32) + 1 + 1 tiles.
        assert_eq!(cols.len(), 4 * TILE as usize);
        let mut seen = vec![0; runs.len()];
        for tile in cols.chunks(TILE as usize) {
            let lead = tile[0].expect("tile starts with a run");
            let mut padding = false;
            for c in tile {
                match c {
                    Some(r) => {
                        assert!(!padding, "run after padding in a tile");
                        assert_eq!(mass_key(&runs[*r]), mass_key(&runs[lead]));
                        seen[*r] += 1;
                    }
                    None => padding = true,
                }
            }
        }
        assert!(seen.iter().all(|&s| s == 1));
        // Column kernel: sorted by trajectory, no padding.
        let cols = columns(&runs, GpuKernel::Column);
        assert_eq!(cols.len(), runs.len());
        let keys: Vec<_> = cols
            .iter()
            .map(|c| mass_key(&runs[c.expect("run")]))
            .collect();
        assert!(keys.windows(2).all(|w| w[0] <= w[1]));
    }

    /// The excitation step equals a brute-force search of cpu.rs's test `k dt >= t` in f64.
    #[test]
    fn excitation_step_matches_f64_test() {
        for &(t, dt) in &[
            (1.0, 0.002),
            (0.3, 0.1),
            (0.7, 0.1),
            (1.0, 0.001),
            (0.0, 0.002),
            (-1.0, 0.01),
            (2.5e-3, 1e-3),
        ] {
            let brute = (0u32..100_000)
                .find(|&k| f64::from(k) * dt >= t)
                .unwrap_or(u32::MAX);
            assert_eq!(
                first_step_at_or_after(t, dt, 100_000),
                brute,
                "t = {t}, dt = {dt}"
            );
        }
        assert_eq!(first_step_at_or_after(50.0, 0.002, 1000), u32::MAX);
        assert_eq!(first_step_at_or_after(f64::NAN, 0.002, 1000), u32::MAX);
    }

    /// Steps per dispatch keep the bound under the budget, also for reference-size systems
    /// (76 plant states, three 78-state MDFs, three 10-state controllers: NOTE.md §0, §4).
    #[test]
    fn dispatches_stay_within_the_loop_budget() {
        let sys = |n_x, n_u, n_y| RoutedSys {
            sys: SysDesc {
                n_x,
                n_u,
                n_y,
                every: 1,
                ..SysDesc::default()
            },
            ..RoutedSys::default()
        };
        let mut b = Batch::default();
        b.header.n_x = 76;
        b.header.n_y = 8;
        b.header.n_cases = 3;
        b.header.n_grid = 7;
        b.mdfs = vec![sys(78, 9, 1); 3];
        b.ctrls = vec![sys(10, 5, 2); 3];
        for kernel in [GpuKernel::Tiled, GpuKernel::Column] {
            let per = loop_iterations_per_step(&b, kernel);
            let s = steps_per_dispatch(&b, kernel);
            assert!(
                s >= 1 && u64::from(s) * per <= LOOP_BUDGET,
                "{kernel:?}: {s} steps x {per}"
            );
        }
        // Column kernel, plant product: a loop over 76 rows, each a state loop of 76 and an input loop of 4.
        assert_eq!(
            matvec_iters(76, 76, 4),
            (76 + 3) + 76 * ((76 + 3) + (4 + 3))
        );
        // Plant gemm alone: a loop over 2 row chunks, each a loop over 3 k chunks of 8 j4 iterations.
        assert_eq!(gemm_iters(76, 76, 4), (2 + 3) + 2 * ((3 + 3) + 3 * (8 + 3)));
        let small = Batch {
            header: BatchHeader {
                n_x: 2,
                n_y: 8,
                n_grid: 1,
                ..BatchHeader::default()
            },
            ..Batch::default()
        };
        assert_eq!(
            steps_per_dispatch(&small, GpuKernel::Tiled),
            MAX_STEPS_PER_DISPATCH
        );
    }
}
