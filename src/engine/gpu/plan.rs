//! Host-side planning, pure functions of the batch (unit-tested without a GPU): the kernel choice's
//! granule, the columns (runs sorted by mass trajectory, cut into tiles), the state layout, the loop
//! budget per dispatch (Mesa's 65,535-iteration limit), the chunk capacity, the batch checks, and the
//! bytes of the per-chunk and per-dispatch uploads.

use super::layout::{f32_of, ColAux, Dispatch, RunOutputGpu, RunParamsGpu, StateLayout};
use super::layout::{CHUNK_K, CHUNK_K4, CHUNK_ROWS, COL_WG, TILE};
use crate::engine::batch::{first_step_at_or_after, mass_key, mode, Batch, RunParams, NO_SLOT};
use crate::engine::EngineError;

/// Mesa (llvmpipe/lavapipe) ends every invocation after 65,535 loop iterations in total. Each
/// dispatch is sized so that a conservative bound of its loop iterations stays below this budget.
pub const LOOP_BUDGET: u64 = 49_152;
/// At most this many steps per dispatch, whatever the driver (short dispatches for GPU watchdogs).
pub const MAX_STEPS_PER_DISPATCH: u32 = 256;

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
    pub(super) fn granule(self) -> u32 {
        match self {
            GpuKernel::Tiled => TILE,
            GpuKernel::Column => COL_WG,
        }
    }
}

/// Columns of the device batch: runs sorted by mass trajectory (stable). For the tiled kernel they are
/// cut into tiles of at most [`TILE`] runs with one trajectory, `None` padding a tile (it repeats the
/// tile's first run); the column kernel needs no padding (invocations past the last column return).
pub(super) fn columns(runs: &[RunParams], kernel: GpuKernel) -> Vec<Option<usize>> {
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
        while !cols.len().is_multiple_of(TILE as usize) {
            cols.push(None);
        }
        tile_start = cols.len();
        cols.push(Some(i));
    }
    while !cols.len().is_multiple_of(TILE as usize) {
        cols.push(None);
    }
    cols
}

/// State layout rows and per-system offsets (controllers: z and output offsets; then MDF q offsets).
pub(super) fn state_layout(batch: &Batch, n_cols: u32) -> (StateLayout, Vec<u32>) {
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
    // Turbulence filter state (3 rows), band-limited sensor-noise state (n_y rows when the batch
    // has noise), the sums of d and d^2 (d = load - load at the gust start) since the gust start.
    let tx = wg + 1;
    let nz = tx + 3;
    let m1 = nz + if h.noise_std == NO_SLOT { 0 } else { h.n_y };
    let ms = m1 + 1;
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
        tx,
        nz,
        m1,
        ms,
        n_f32_rows: ms + 1,
        best: 0,
        status: 1,
        case_row: 2,
        nsw: 3,
        ncor: 4,
        n_u32_rows: 5,
        n_mdf: u32::try_from(batch.mdfs.len()).unwrap_or(u32::MAX),
        eval_decay_m1: f32_of(h.eval_decay - 1.0),
        sw_dphi: dphi.map(f32_of),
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
    // Sensor noise (one loop over the outputs) and the turbulence filter (3 + 3 x 3 per step).
    if h.noise_std != NO_SLOT {
        n += loop_cost(u64::from(h.n_y));
    }
    if h.n_turb > 0 {
        n += 2 * loop_cost(3) + 3 * loop_cost(3);
    }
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
pub(super) fn check_batch(batch: &Batch) -> Result<(), EngineError> {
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
    if h.noise_std != NO_SLOT && !in_data(h.noise_std, h.n_y) {
        return bad("sensor-noise levels outside the data".into());
    }
    if !in_data(h.case_mass, h.n_cases) {
        return bad("design-case tip masses outside the data".into());
    }
    #[allow(clippy::cast_possible_truncation)]
    let turb_len = crate::turbulence::DiscreteTurbulence::LEN as u32;
    if h.n_turb > 0 && !in_data(h.turb, turb_len * h.n_turb) {
        return bad("turbulence filters outside the data".into());
    }
    if batch
        .runs
        .iter()
        .any(|r| r.turb_slot != NO_SLOT && r.turb_slot >= h.n_turb)
    {
        return bad("a run names a turbulence filter that does not exist".into());
    }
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

/// Chunk capacity: every per-column buffer within one storage binding (`max_binding_bytes`), at most
/// the dispatchable workgroups, `max_chunk_columns` if given, and a multiple of the kernel's granule.
pub(super) fn chunk_capacity(
    batch: &Batch,
    kernel: GpuKernel,
    n_cols_total: u32,
    max_binding_bytes: u64,
    max_workgroups_per_dimension: u32,
    max_chunk_columns: Option<u32>,
) -> Result<u32, EngineError> {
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
    let by_binding = max_binding_bytes / per_col;
    let granule = u64::from(kernel.granule());
    let by_dispatch = u64::from(max_workgroups_per_dimension) * granule;
    let mut limit = by_binding.min(by_dispatch);
    if let Some(m) = max_chunk_columns {
        limit = limit.min(u64::from(m));
    }
    let limit = limit / granule * granule;
    if limit == 0 {
        return Err(EngineError::Gpu(format!(
            "one workgroup of {granule} runs needs {} bytes of state per storage binding, the device allows {}",
            per_col * granule,
            max_binding_bytes
        )));
    }
    // Tiled columns come in whole tiles, so a chunk boundary is always a tile boundary.
    Ok(u32::try_from(limit.min(u64::from(n_cols_total))).unwrap_or(u32::MAX))
}

/// The device columns of one chunk of [`columns`]: per column the run's parameters in f32 and the
/// values derived in f64 (`ColAux`).
pub(super) fn chunk_columns(
    batch: &Batch,
    chunk: &[Option<usize>],
    kernel: GpuKernel,
) -> (Vec<RunParamsGpu>, Vec<ColAux>) {
    let h = &batch.header;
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
    (runs, aux)
}

/// Bytes of the plan buffer: the state layout with `n_cols` (the row stride of the state: each chunk's
/// column count), then the per-system offsets.
pub(super) fn plan_bytes(layout: &StateLayout, off: &[u32], n_cols: u32) -> Vec<u8> {
    let mut b = bytemuck::bytes_of(&StateLayout { n_cols, ..*layout }).to_vec();
    b.extend_from_slice(bytemuck::cast_slice(off));
    b
}

/// Step ranges of the `n_disp` dispatches of `spd` steps, one [`Dispatch`] per uniform slot of
/// `align_us` bytes (dynamic offsets).
pub(super) fn dispatch_uniforms(n_steps: u32, spd: u32, n_disp: usize, align_us: usize) -> Vec<u8> {
    let mut uni = vec![0u8; n_disp * align_us];
    for d in 0..n_disp {
        #[allow(clippy::cast_possible_truncation)]
        let k0 = d as u32 * spd;
        let rec = Dispatch {
            k0,
            k1: (k0 + spd).min(n_steps),
            _pad0: 0,
            _pad1: 0,
        };
        let at = d * align_us;
        uni[at..at + 16].copy_from_slice(bytemuck::bytes_of(&rec));
    }
    uni
}

#[cfg(test)]
#[allow(clippy::cast_possible_truncation)]
mod tests {
    use super::*;
    use crate::engine::batch::{BatchHeader, RoutedSys, SysDesc};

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
