// GPU twin of `src/engine/cpu.rs` (`step_block`): the closed loop of DESIGN.md §3 stepped in f32.
//
// One workgroup owns a tile of TILE columns (runs) that share one mass trajectory, so at every step all
// columns of the tile use the same plant matrices (exactly as a CPU block). Per step k, in the order of
// cpu.rs:
//   1. gust samples w[k], w[k+1] (Eq. 7, f32 on the device) and plant outputs y = C x + D [0, 0, w, w+];
//   2. controllers (Eq. 24 structure): u_i = C_i z_i + D_i y_i, held between their updates;
//   3. command u = sum_i s_i u_i (mmac) | u_true (matched) | u_fixed (fixed) | 0 (open loop), detection
//      excitation, rate and deflection limits;
//   4. y += D_u u; WRBM increment since the gust start updates the peaks; divergence status;
//   5. MDFs (Eq. 16) r_i = C_q q_i + D_q [y; u], q_i advanced; evaluators (Eq. 19-20); switching
//      (Eq. 21-22): argmin with ties keeping the previous choice, second-order low-pass;
//   6. state updates of plant, controllers and MDFs (each at its own rate); diverged columns zeroed.
//
// Two kernels share this sequence. `step` (real GPUs): every matrix-times-states product is one tiled
// product `gemm` over a tile of TILE columns: the matrix is staged in workgroup memory in chunks of
// CHUNK_ROWS x CHUNK_K (read once per workgroup and step, then broadcast to all TILE columns), the
// inputs in chunks of CHUNK_K x TILE. `step_col` (software drivers, where barriers and idle lanes are
// expensive): one invocation per column, plain matrix-vector loops. State lives in storage buffers in a
// structure-of-arrays layout `stf[row * n_cols + column]` (consecutive columns are consecutive invocations:
// coalesced), double-buffered by update parity, so the time loop can be cut into dispatches of
// `disp.k0..disp.k1` steps anywhere: this keeps every invocation far below Mesa's limit of 65,535 loop
// iterations per invocation (DESIGN.md §5.1) and every dispatch short for GPU watchdogs.
//
// The structs below mirror src/engine/batch.rs with f64 fields turned into f32, and the private structs
// of src/engine/gpu/layout.rs; a test checks every size and offset against the Rust side with naga.

const TILE: u32 = 32u;             // columns (runs) per workgroup
const ROW_GROUPS: u32 = 8u;        // invocations per column
const WG_SIZE: u32 = 256u;         // TILE * ROW_GROUPS
const COL_WG: u32 = 64u;           // column kernel: columns (invocations) per workgroup
const CHUNK_ROWS: u32 = 64u;       // matrix rows per staged chunk = ROW_GROUPS * 8 rows per invocation
const CHUNK_K: u32 = 32u;          // matrix columns per staged chunk
const CHUNK_K4: u32 = 8u;          // CHUNK_K / 4 (= ROW_GROUPS: one vec4 of inputs per invocation)

const NO_SLOT: u32 = 0xffffffffu;
const NO_CASE: u32 = 0xffffffffu;
const NO_ROUTE: u32 = 0xffffffffu;
const MODE_OPEN_LOOP: u32 = 0u;
const MODE_MATCHED: u32 = 1u;
const MODE_MMAC: u32 = 2u;
const MODE_FIXED: u32 = 3u;
const STATUS_OK: u32 = 0u;
const STATUS_DIVERGED: u32 = 1u;
const STATUS_UNSTABLE: u32 = 2u;
const PI: f32 = 3.14159265358979323846;

struct SysDesc {
    n_x: u32,
    n_u: u32,
    n_y: u32,
    every: u32,
    a: u32,
    b: u32,
    c: u32,
    d: u32,
}

struct RoutedSys {
    sys: SysDesc,
    in_route: u32,
    out_route: u32,
}

struct BatchHeader {
    dt_s: f32,
    airspeed_mps: f32,
    eval_alpha: f32,
    eval_beta: f32,
    eval_decay: f32,
    eval_gain: f32,
    sw_phi: array<f32, 4>,
    sw_gamma: array<f32, 2>,
    sw_c: array<f32, 2>,
    sw_x1: array<f32, 2>,
    diverge_bound: f32,
    noise_a: f32,
    noise_b: f32,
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
    noise_std: u32,
    turb: u32,
    n_turb: u32,
    k_detect: u32,
    case_mass: u32,
}

struct RunParams {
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
    noise_scale: f32,
    turb_sigma_mps: f32,
    mode: u32,
    true_case: u32,
    fixed_case: u32,
    slot: u32,
    k_gust: u32,
    unstable: u32,
    seed: u32,
    turb_slot: u32,
    // 0: a step; n > 0: the square wave +-exc_u_ail_rad from k_exc on, changing sign every n steps.
    exc_half_period: u32,
    _pad: u32,
}

struct RunOutput {
    wrbm_peak_pos_nm: f32,
    wrbm_peak_neg_nm: f32,
    wrbm_at_gust_nm: f32,
    wrbm_rms_nm: f32,
    case_at_gust: u32,
    status: u32,
    n_switches: u32,
    n_correct: u32,
}

// Per column, derived on the host in f64 (gpu/layout.rs `ColAux`).
struct ColAux {
    // Index of the run in the batch, or NO_CASE for a padding column.
    run: u32,
    // First step with k dt >= exc_t_s (evaluated in f64 like cpu.rs), or 0xffffffff.
    k_exc: u32,
    // 1 if the tile has a run that uses a controller (same for every column of a tile).
    use_ctrl: u32,
    // k_gust dt - t_gust_s [s]: the gust time is (k - k_gust) dt + this, exact in f32 for built batches.
    tau_offset_s: f32,
}

// Rows of the state buffers and derived constants (gpu/layout.rs `StateLayout`).
struct StateLayout {
    n_cols: u32,       // columns of this chunk (row stride of stf / stu)
    x: u32,            // plant states, 2 buffers of n_x rows
    z: u32,            // controller states, 2 buffers of sum_z rows
    sum_z: u32,
    co: u32,           // controller outputs (held)
    q: u32,            // MDF states, 2 buffers of sum_q rows
    sum_q: u32,
    y: u32,            // plant outputs (n_y rows), then u (2 rows), then w (2 rows): sig = [y; u]
    u: u32,
    w: u32,
    xe: u32,           // evaluator states (n_cases)
    swx: u32,          // switching low-pass states (2 n_cases)
    s: u32,            // switching indices s_i (n_cases)
    rn: u32,           // residuals r_i (n_cases)
    re: u32,           // evaluated residuals r_e,i (n_cases)
    pp: u32,           // peak WRBM increment above the value at the gust
    pn: u32,           // peak WRBM increment below it
    wg: u32,           // WRBM at the gust start
    tx: u32,           // turbulence filter state (3 rows, unit intensity)
    nz: u32,           // band-limited sensor-noise state (n_y rows when the batch has noise)
    m1: u32,           // sum of d = load - load at the gust start, since the gust start
    ms: u32,           // sum of d^2
    n_f32_rows: u32,
    best: u32,         // (stu) current argmin
    status: u32,       // (stu) status
    case_row: u32,     // (stu) case at the gust
    nsw: u32,          // (stu) changes of the selection in the detection window
    ncor: u32,         // (stu) steps of the window whose selection is the true case
    n_u32_rows: u32,
    n_mdf: u32,        // MDFs in `subs` (before the controllers)
    eval_decay_m1: f32,  // exp(-lambda dt) - 1 (delta form: keeps f32 accuracy when decay ~ 1)
    sw_dphi: array<f32, 4>, // Phi - I of the switching low-pass (delta form)
}

struct Plan {
    l: StateLayout,
    // Per controller i: z row offset (2 i), output row offset (2 i + 1); then per MDF i: q row offset.
    off: array<u32>,
}

struct Dispatch {
    k0: u32,
    k1: u32,
    _pad0: u32,
    _pad1: u32,
}

@group(0) @binding(0) var<storage, read> hdr: BatchHeader;
@group(0) @binding(1) var<storage, read> data: array<f32>;
@group(0) @binding(2) var<storage, read> route: array<u32>;
@group(0) @binding(3) var<storage, read> slot_mass: array<f32>;
@group(0) @binding(4) var<storage, read> plants: array<SysDesc>;
@group(0) @binding(5) var<storage, read> subs: array<RoutedSys>;
@group(0) @binding(6) var<storage, read> runs: array<RunParams>;
@group(0) @binding(7) var<storage, read> aux: array<ColAux>;
@group(0) @binding(8) var<storage, read> plan: Plan;
@group(0) @binding(9) var<storage, read_write> stf: array<f32>;
@group(0) @binding(10) var<storage, read_write> stu: array<u32>;
@group(0) @binding(11) var<storage, read_write> outp: array<RunOutput>;
@group(0) @binding(12) var<uniform> disp: Dispatch;

var<workgroup> m_s: array<vec4<f32>, 512>;   // CHUNK_ROWS * CHUNK_K4
var<workgroup> x_s: array<vec4<f32>, 256>;   // CHUNK_K4 * TILE

// One tiled product dst[r] = M1 x[0..ka] + M2 in[0..kb] for every column of the tile.
struct Gemm {
    rows: u32,
    ka: u32,
    kb: u32,
    m1: u32,        // offset of M1 (rows x ka) for the first plant slot
    m1b: u32,       // ... and for the second (used when interp != 0)
    m2: u32,        // offset of M2 (rows x kb)
    m2b: u32,
    interp: u32,
    w0: f32,        // M = w0 M(slot i) + w1 M(slot j) (cpu.rs PlantNow::set)
    w1: f32,
    xrow: u32,      // first stf row of the ka state inputs
    in_row: u32,    // first stf row of the kb inputs (contiguous), or base of the routed indices
    in_route: u32,  // offset in `route` of kb indices, or NO_ROUTE for contiguous inputs
    zskip: u32,     // the first zskip of the kb inputs read as 0
    dst: u32,       // first stf row of the result
    zero_dead: u32, // write 0 for diverged columns (state updates)
}

fn m_entry(p: Gemm, r: u32, j: u32) -> f32 {
    if r >= p.rows || j >= p.ka + p.kb {
        return 0.0;
    }
    var e: u32;
    var o1: u32;
    var o2: u32;
    if j < p.ka {
        e = r * p.ka + j;
        o1 = p.m1;
        o2 = p.m1b;
    } else {
        e = r * p.kb + (j - p.ka);
        o1 = p.m2;
        o2 = p.m2b;
    }
    if p.interp != 0u {
        return data[o1 + e] * p.w0 + data[o2 + e] * p.w1;
    }
    return data[o1 + e];
}

fn in_entry(p: Gemm, j: u32, col: u32, ncol: u32) -> f32 {
    if j < p.ka {
        return stf[(p.xrow + j) * ncol + col];
    }
    let jj = j - p.ka;
    if jj >= p.kb || jj < p.zskip {
        return 0.0;
    }
    var row = p.in_row + jj;
    if p.in_route != NO_ROUTE {
        row = p.in_row + route[p.in_route + jj];
    }
    return stf[row * ncol + col];
}

fn stage_m(p: Gemm, r0: u32, k0: u32, e: u32, nr: u32) {
    let rr = e / CHUNK_K4;
    let j = k0 + 4u * (e % CHUNK_K4);
    if rr >= nr {
        m_s[e] = vec4<f32>(0.0);
        return;
    }
    let r = r0 + rr;
    m_s[e] = vec4<f32>(m_entry(p, r, j), m_entry(p, r, j + 1u), m_entry(p, r, j + 2u), m_entry(p, r, j + 3u));
}

fn put(p: Gemm, r: u32, v: f32, col: u32, ncol: u32, dead: bool) {
    if r < p.rows {
        stf[(p.dst + r) * ncol + col] = select(v, 0.0, dead);
    }
}

// Must be called in uniform control flow by every invocation of the workgroup (it has barriers).
fn gemm(p: Gemm, lid: u32, col0: u32) {
    let ncol = plan.l.n_cols;
    let c = lid % TILE;
    let g = lid / TILE;
    let col = col0 + c;
    let kt = p.ka + p.kb;
    let nrc = (p.rows + CHUNK_ROWS - 1u) / CHUNK_ROWS;
    let nkc = (kt + CHUNK_K - 1u) / CHUNK_K;
    for (var rc = 0u; rc < nrc; rc++) {
        let r0 = rc * CHUNK_ROWS;
        let nr = min(CHUNK_ROWS, p.rows - r0);
        var acc_a = vec4<f32>(0.0);
        var acc_b = vec4<f32>(0.0);
        for (var kc = 0u; kc < nkc; kc++) {
            let k0 = kc * CHUNK_K;
            stage_m(p, r0, k0, lid, nr);
            stage_m(p, r0, k0, lid + WG_SIZE, nr);
            let j = k0 + 4u * g;
            x_s[g * TILE + c] = vec4<f32>(
                in_entry(p, j, col, ncol),
                in_entry(p, j + 1u, col, ncol),
                in_entry(p, j + 2u, col, ncol),
                in_entry(p, j + 3u, col, ncol),
            );
            workgroupBarrier();
            let nj4 = min(CHUNK_K4, (kt - k0 + 3u) / 4u);
            if g < nr {
                let hi = g + 4u * ROW_GROUPS < nr;
                for (var j4 = 0u; j4 < nj4; j4++) {
                    let xv = x_s[j4 * TILE + c];
                    acc_a += vec4<f32>(
                        dot(m_s[g * CHUNK_K4 + j4], xv),
                        dot(m_s[(g + ROW_GROUPS) * CHUNK_K4 + j4], xv),
                        dot(m_s[(g + 2u * ROW_GROUPS) * CHUNK_K4 + j4], xv),
                        dot(m_s[(g + 3u * ROW_GROUPS) * CHUNK_K4 + j4], xv),
                    );
                    if hi {
                        acc_b += vec4<f32>(
                            dot(m_s[(g + 4u * ROW_GROUPS) * CHUNK_K4 + j4], xv),
                            dot(m_s[(g + 5u * ROW_GROUPS) * CHUNK_K4 + j4], xv),
                            dot(m_s[(g + 6u * ROW_GROUPS) * CHUNK_K4 + j4], xv),
                            dot(m_s[(g + 7u * ROW_GROUPS) * CHUNK_K4 + j4], xv),
                        );
                    }
                }
            }
            workgroupBarrier();
        }
        let dead = p.zero_dead != 0u && stu[plan.l.status * ncol + col] == STATUS_DIVERGED;
        let rb = r0 + g;
        put(p, rb, acc_a.x, col, ncol, dead);
        put(p, rb + ROW_GROUPS, acc_a.y, col, ncol, dead);
        put(p, rb + 2u * ROW_GROUPS, acc_a.z, col, ncol, dead);
        put(p, rb + 3u * ROW_GROUPS, acc_a.w, col, ncol, dead);
        put(p, rb + 4u * ROW_GROUPS, acc_b.x, col, ncol, dead);
        put(p, rb + 5u * ROW_GROUPS, acc_b.y, col, ncol, dead);
        put(p, rb + 6u * ROW_GROUPS, acc_b.z, col, ncol, dead);
        put(p, rb + 7u * ROW_GROUPS, acc_b.w, col, ncol, dead);
    }
}

// Tip mass of a run at time t [s] (cpu.rs tip_mass_at).
fn tip_mass_at(r: RunParams, t: f32) -> f32 {
    if r.ramp_duration_s <= 0.0 {
        return r.mass_from_kg;
    }
    let f = clamp((t - r.ramp_t0_s) / r.ramp_duration_s, 0.0, 1.0);
    // The CPU twin's formula (trajectory.rs): exact at both ends of the ramp.
    return (1.0 - f) * r.mass_from_kg + f * r.mass_to_kg;
}

// Design case nearest a tip mass [kg], the first on a tie (trajectory.rs nearest_case).
fn nearest_case(m: f32) -> u32 {
    var best = 0u;
    for (var i = 1u; i < hdr.n_cases; i++) {
        if abs(data[hdr.case_mass + i] - m) < abs(data[hdr.case_mass + best] - m) {
            best = i;
        }
    }
    return best;
}

struct GridW {
    i: u32,
    j: u32,
    theta: f32,
}

// Grid interval and weight (cpu.rs grid_weight): plant = (1 - theta) P[i] + theta P[j].
fn grid_weight(m: f32) -> GridW {
    let n = hdr.n_grid;
    if n == 1u || m <= slot_mass[0] {
        return GridW(0u, 0u, 0.0);
    }
    if m >= slot_mass[n - 1u] {
        return GridW(n - 1u, n - 1u, 0.0);
    }
    var i = 0u;
    while i + 2u < n && m >= slot_mass[i + 1u] {
        i += 1u;
    }
    let theta = (m - slot_mass[i]) / (slot_mass[i + 1u] - slot_mass[i]);
    if theta == 0.0 {
        return GridW(i, i, 0.0);
    }
    return GridW(i, i + 1u, theta);
}

// 1-cosine gust (Eq. 7; src/gust.rs one_minus_cos) at tau [s] after the gust start.
fn one_minus_cos(tau: f32, r: RunParams) -> f32 {
    let dur = 2.0 * r.hgust_m / hdr.airspeed_mps;
    if !(tau >= 0.0 && tau <= dur) {
        return 0.0;
    }
    return 0.5 * r.amplitude_mps * (1.0 - cos(PI * hdr.airspeed_mps * tau / r.hgust_m));
}

// Counter-based random numbers (src/engine/noise.rs, the CPU twin): lowbias32 chained over
// (seed, stream, step, draw); 24-bit uniforms (exact in f32), Box-Muller cosine branch.
const STREAM_SENSOR: u32 = 0u;
const STREAM_TURBULENCE: u32 = 1u;
const STREAM_TURBULENCE_INIT: u32 = 2u;

fn mix32(v: u32) -> u32 {
    var x = v;
    x ^= x >> 16u;
    x *= 0x7feb352du;
    x ^= x >> 15u;
    x *= 0x846ca68bu;
    x ^= x >> 16u;
    return x;
}

fn rng_hash(seed: u32, stream: u32, k: u32, j: u32) -> u32 {
    var h = mix32(seed ^ 0x9e3779b9u);
    h = mix32(h ^ (stream * 0x85ebca6bu));
    h = mix32(h ^ k);
    return mix32(h ^ (j * 0xc2b2ae35u));
}

fn rng_gauss(seed: u32, stream: u32, k: u32, ch: u32) -> f32 {
    let u1 = f32((rng_hash(seed, stream, k, 2u * ch) >> 8u) + 1u) * (1.0 / 16777216.0);
    let u2 = f32(rng_hash(seed, stream, k, 2u * ch + 1u) >> 8u) * (1.0 / 16777216.0);
    return sqrt(-2.0 * log(u1)) * cos(2.0 * PI * u2);
}

// Turbulence filter `slot`: phi (9), gamma (9), c (3), p0 (9), row-major, at hdr.turb + 30 slot.
fn turb_at(slot: u32, i: u32) -> f32 {
    return data[hdr.turb + 30u * slot + i];
}

// One step of the turbulence filter of a column (cpu/step.rs gust_and_outputs): x_k+1 = phi x_k +
// gamma g_k; returns (sigma c x_k, sigma c x_k+1) and stores x_k+1.
fn turbulence_step(k: u32, col: u32, r: RunParams) -> vec2<f32> {
    let l = plan.l;
    var x: array<f32, 3>;
    var g: array<f32, 3>;
    for (var i = 0u; i < 3u; i++) {
        x[i] = fget(l.tx + i, col);
        g[i] = rng_gauss(r.seed, STREAM_TURBULENCE, k, i);
    }
    var w0 = 0.0;
    var w1 = 0.0;
    for (var i = 0u; i < 3u; i++) {
        var xn = 0.0;
        for (var j = 0u; j < 3u; j++) {
            xn += turb_at(r.turb_slot, 3u * i + j) * x[j] + turb_at(r.turb_slot, 9u + 3u * i + j) * g[j];
        }
        w0 += turb_at(r.turb_slot, 18u + i) * x[i];
        w1 += turb_at(r.turb_slot, 18u + i) * xn;
        fset(l.tx + i, col, xn);
    }
    return r.turb_sigma_mps * vec2<f32>(w0, w1);
}

// Sensor noise on the measured outputs of a column (cpu/step.rs gust_and_outputs).
fn sensor_noise(k: u32, col: u32, r: RunParams) {
    let l = plan.l;
    for (var j = 0u; j < hdr.n_y; j++) {
        let sj = data[hdr.noise_std + j];
        if sj == 0.0 {
            continue;
        }
        let g = rng_gauss(r.seed, STREAM_SENSOR, k, j);
        var n = g;
        if k > 0u {
            n = hdr.noise_a * fget(l.nz + j, col) + hdr.noise_b * g;
        }
        fset(l.nz + j, col, n);
        fset(l.y + j, col, fget(l.y + j, col) + r.noise_scale * sj * n);
    }
}

fn fget(row: u32, col: u32) -> f32 {
    return stf[row * plan.l.n_cols + col];
}

fn fset(row: u32, col: u32, v: f32) {
    stf[row * plan.l.n_cols + col] = v;
}

fn uget(row: u32, col: u32) -> u32 {
    return stu[row * plan.l.n_cols + col];
}

fn uset(row: u32, col: u32, v: u32) {
    stu[row * plan.l.n_cols + col] = v;
}

// Weighted (held) output of controller `ci` added to the commands (cpu.rs `add`).
fn ctrl_command(u: vec2<f32>, ci: u32, w: f32, col: u32) -> vec2<f32> {
    let cs = subs[plan.l.n_mdf + ci];
    let base = plan.l.co + plan.off[2u * ci + 1u];
    var v = u;
    for (var o = 0u; o < cs.sys.n_y; o++) {
        let val = w * fget(base + o, col);
        if route[cs.out_route + o] == 0u {
            v.x += val;
        } else {
            v.y += val;
        }
    }
    return v;
}

// Case whose controller dominates (largest s_i, first on ties).
fn dominant_case(col: u32) -> u32 {
    var bi = 0u;
    for (var i = 1u; i < hdr.n_cases; i++) {
        if fget(plan.l.s + i, col) > fget(plan.l.s + bi, col) {
            bi = i;
        }
    }
    return bi;
}

// Steps 3 and 4 for one column: commands, limits, command feedthrough, divergence, WRBM peaks.
fn commands_and_peaks(k: u32, col: u32, pd: u32, pdb: u32, interp: bool, w0: f32, w1: f32) {
    let l = plan.l;
    let r = runs[col];
    let a = aux[col];
    let dt = hdr.dt_s;
    var u = vec2<f32>(0.0);
    if hdr.has_ctrl == 1u {
        if r.mode == MODE_MATCHED {
            u = ctrl_command(u, r.true_case, 1.0, col);
        } else if r.mode == MODE_FIXED {
            u = ctrl_command(u, r.fixed_case, 1.0, col);
        } else if r.mode == MODE_MMAC {
            for (var i = 0u; i < hdr.n_cases; i++) {
                u = ctrl_command(u, i, fget(l.s + i, col), col);
            }
        }
    }
    // The detection excitation (batch.rs RunParams::excitation_at).
    if k >= a.k_exc {
        if r.exc_half_period == 0u || ((k - a.k_exc) / r.exc_half_period) % 2u == 0u {
            u.x += r.exc_u_ail_rad;
        } else {
            u.x -= r.exc_u_ail_rad;
        }
    }
    let up = vec2<f32>(fget(l.u, col), fget(l.u + 1u, col));
    if r.rate_limit_rad_s >= 0.0 {
        let du = r.rate_limit_rad_s * dt;
        u = clamp(u, up - vec2<f32>(du), up + vec2<f32>(du));
    }
    if r.defl_limit_rad >= 0.0 {
        u = clamp(u, vec2<f32>(-r.defl_limit_rad), vec2<f32>(r.defl_limit_rad));
    }
    fset(l.u, col, u.x);
    fset(l.u + 1u, col, u.y);
    // Command feedthrough with the current plant's D (n_y x 4, columns u_ail, u_rud, w, 0).
    var bad = false;
    var wr = 0.0;
    for (var o = 0u; o < hdr.n_y; o++) {
        var d0 = data[pd + 4u * o];
        var d1 = data[pd + 4u * o + 1u];
        if interp {
            d0 = d0 * w0 + data[pdb + 4u * o] * w1;
            d1 = d1 * w0 + data[pdb + 4u * o + 1u] * w1;
        }
        let yv = fget(l.y + o, col) + (d0 * u.x + d1 * u.y);
        fset(l.y + o, col, yv);
        // |y| > bound, or not finite (NaN fails every comparison).
        if !(abs(yv) <= hdr.diverge_bound) {
            bad = true;
        }
        if o == hdr.wrbm_row {
            wr = yv;
        }
    }
    if uget(l.status, col) == STATUS_DIVERGED {
        return;
    }
    if bad {
        uset(l.status, col, STATUS_DIVERGED);
        return;
    }
    if k == r.k_gust {
        fset(l.wg, col, wr);
        var sel = NO_CASE;
        if r.mode == MODE_MATCHED {
            sel = r.true_case;
        } else if r.mode == MODE_FIXED {
            sel = r.fixed_case;
        } else if hdr.n_cases > 0u && hdr.has_mdf == 1u {
            sel = dominant_case(col);
        }
        uset(l.case_row, col, sel);
    }
    if k >= r.k_gust {
        let d = wr - fget(l.wg, col);
        fset(l.m1, col, fget(l.m1, col) + d);
        fset(l.ms, col, fget(l.ms, col) + d * d);
        fset(l.pp, col, max(fget(l.pp, col), d));
        fset(l.pn, col, max(fget(l.pn, col), -d));
    }
}

// Step 5 after the MDFs, for one column: evaluators (Eq. 19-20), argmin, low-pass switching (Eq. 21-22).
// Delta form x + ((Phi - 1) x + ...) of the same exact discretisation: with Phi ~ 1 it keeps the f32
// result close to the f64 reference.
// tc: the true case of this step (cpu step.rs: the case nearest the tip mass during a ramp).
fn evaluate_and_switch(k: u32, col: u32, tc: u32) {
    let l = plan.l;
    let nc = hdr.n_cases;
    for (var i = 0u; i < nc; i++) {
        let rn = fget(l.rn + i, col);
        let r2 = rn * rn;
        let xe = fget(l.xe + i, col);
        fset(l.re + i, col, hdr.eval_beta * xe + hdr.eval_alpha * r2);
        fset(l.xe + i, col, xe + (l.eval_decay_m1 * xe + hdr.eval_gain * r2));
    }
    let prev = uget(l.best, col);
    var b = prev;
    for (var i = 0u; i < nc; i++) {
        if fget(l.re + i, col) < fget(l.re + b, col) {
            b = i;
        }
    }
    uset(l.best, col, b);
    if k >= hdr.k_detect {
        uset(l.nsw, col, uget(l.nsw, col) + select(0u, 1u, b != prev));
        uset(l.ncor, col, uget(l.ncor, col) + select(0u, 1u, b == tc));
    }
    for (var i = 0u; i < nc; i++) {
        let star = select(0.0, 1.0, i == b);
        let x0 = fget(l.swx + 2u * i, col);
        let x1 = fget(l.swx + 2u * i + 1u, col);
        fset(l.s + i, col, hdr.sw_c[0] * x0 + hdr.sw_c[1] * x1);
        fset(l.swx + 2u * i, col, x0 + (l.sw_dphi[0] * x0 + hdr.sw_phi[1] * x1 + hdr.sw_gamma[0] * star));
        fset(l.swx + 2u * i + 1u, col, x1 + (hdr.sw_phi[2] * x0 + l.sw_dphi[3] * x1 + hdr.sw_gamma[1] * star));
    }
}

// Initial state of every column (after the host cleared both state buffers to zero).
@compute @workgroup_size(WG_SIZE)
fn init(@builtin(global_invocation_id) gid: vec3<u32>) {
    let col = gid.x;
    let l = plan.l;
    if col >= l.n_cols {
        return;
    }
    let ic = hdr.initial_case;
    if hdr.n_cases > 0u {
        fset(l.swx + 2u * ic, col, hdr.sw_x1[0]);
        fset(l.swx + 2u * ic + 1u, col, hdr.sw_x1[1]);
        fset(l.s + ic, col, 1.0);
    }
    uset(l.best, col, ic);
    uset(l.status, col, STATUS_OK);
    uset(l.case_row, col, NO_CASE);
    // Turbulence starts in its stationary distribution: x0 = p0 g.
    let r = runs[col];
    if r.turb_slot != NO_SLOT {
        var g: array<f32, 3>;
        for (var i = 0u; i < 3u; i++) {
            g[i] = rng_gauss(r.seed, STREAM_TURBULENCE_INIT, 0u, i);
        }
        for (var i = 0u; i < 3u; i++) {
            var x = 0.0;
            for (var j = 0u; j < 3u; j++) {
                x += turb_at(r.turb_slot, 21u + 3u * i + j) * g[j];
            }
            fset(l.tx + i, col, x);
        }
    }
}

// One tiled product (coop: the whole workgroup, staged) or one column's matrix-vector product.
fn mul(p: Gemm, lid: u32, col0: u32, col: u32, coop: bool) {
    if coop {
        gemm(p, lid, col0);
    } else {
        matvec(p, col);
    }
}

// Between phases, coop invocations exchange rows of other invocations' columns; a column kernel
// invocation only reads what it wrote itself.
fn sync(coop: bool) {
    if coop {
        storageBarrier();
    }
}

// The column kernel's product: one invocation, one column, every row (no workgroup memory, no barrier).
// Same sums as `gemm` (state part, then input part), without per-entry branches in the inner loops.
fn matvec(p: Gemm, col: u32) {
    let ncol = plan.l.n_cols;
    let dead = p.zero_dead != 0u && stu[plan.l.status * ncol + col] == STATUS_DIVERGED;
    for (var r = 0u; r < p.rows; r++) {
        var acc = 0.0;
        let a1 = p.m1 + r * p.ka;
        let b1 = p.m1b + r * p.ka;
        if p.interp != 0u {
            for (var j = 0u; j < p.ka; j++) {
                acc += (data[a1 + j] * p.w0 + data[b1 + j] * p.w1) * stf[(p.xrow + j) * ncol + col];
            }
        } else {
            for (var j = 0u; j < p.ka; j++) {
                acc += data[a1 + j] * stf[(p.xrow + j) * ncol + col];
            }
        }
        for (var jj = p.zskip; jj < p.kb; jj++) {
            var m = data[p.m2 + r * p.kb + jj];
            if p.interp != 0u {
                m = m * p.w0 + data[p.m2b + r * p.kb + jj] * p.w1;
            }
            var row = p.in_row + jj;
            if p.in_route != NO_ROUTE {
                row = p.in_row + route[p.in_route + jj];
            }
            acc += m * stf[row * ncol + col];
        }
        stf[(p.dst + r) * ncol + col] = select(acc, 0.0, dead);
    }
}

// Steps disp.k0 .. disp.k1. coop: the workgroup is one tile of TILE columns with ROW_GROUPS invocations
// each, sharing the `lead` run's mass trajectory; otherwise one invocation per column.
fn run_steps(lid: u32, col0: u32, g: u32, col: u32, lead: RunParams, use_ctrl: bool, coop: bool) {
    let l = plan.l;
    let nc = hdr.n_cases;
    let nx = hdr.n_x;
    for (var k = disp.k0; k < disp.k1; k++) {
        let t = f32(k) * hdr.dt_s;
        // Plant at the current tip mass (cpu.rs PlantNow::set with grid_weight).
        var pw = GridW(lead.slot, lead.slot, 0.0);
        if lead.slot == NO_SLOT {
            pw = grid_weight(tip_mass_at(lead, t));
        }
        let ps = plants[pw.i];
        let pq = plants[pw.j];
        let interp = pw.theta != 0.0;
        let ip = select(0u, 1u, interp);
        let w0 = 1.0 - pw.theta;
        let w1 = pw.theta;
        let xcur = l.x + (k % 2u) * nx;
        let xnext = l.x + ((k + 1u) % 2u) * nx;

        // 1. Gust samples (1-cosine plus turbulence), outputs without command feedthrough, sensor noise.
        if g == 0u {
            let r = runs[col];
            let kg = i32(r.k_gust);
            let off = aux[col].tau_offset_s;
            var wt = vec2<f32>(0.0);
            if r.turb_slot != NO_SLOT {
                wt = turbulence_step(k, col, r);
            }
            fset(l.w, col, one_minus_cos(f32(i32(k) - kg) * hdr.dt_s + off, r) + wt.x);
            fset(l.w + 1u, col, one_minus_cos(f32(i32(k + 1u) - kg) * hdr.dt_s + off, r) + wt.y);
        }
        sync(coop);
        mul(Gemm(hdr.n_y, nx, 4u, ps.c, pq.c, ps.d, pq.d, ip, w0, w1, xcur, l.u, NO_ROUTE, 2u, l.y, 0u), lid, col0, col, coop);
        sync(coop);
        if hdr.noise_std != NO_SLOT && g == 0u {
            let r = runs[col];
            if r.noise_scale > 0.0 {
                sensor_noise(k, col, r);
            }
        }
        sync(coop);

        // 2. Controllers (outputs held between their updates).
        if use_ctrl {
            for (var i = 0u; i < nc; i++) {
                let cs = subs[l.n_mdf + i];
                let e = max(cs.sys.every, 1u);
                if k % e == 0u {
                    let zcur = l.z + ((k / e) % 2u) * l.sum_z + plan.off[2u * i];
                    let s = cs.sys;
                    mul(Gemm(s.n_y, s.n_x, s.n_u, s.c, s.c, s.d, s.d, 0u, 1.0, 0.0, zcur, l.y, cs.in_route, 0u,
                             l.co + plan.off[2u * i + 1u], 0u), lid, col0, col, coop);
                }
            }
        }
        sync(coop);

        // 3.-4. Commands, limits, feedthrough, divergence, peaks.
        if g == 0u {
            commands_and_peaks(k, col, ps.d, pq.d, interp, w0, w1);
        }
        sync(coop);

        // 5. MDFs, evaluators, switching.
        if hdr.has_mdf == 1u {
            for (var i = 0u; i < nc; i++) {
                let qs = subs[i];
                let e = max(qs.sys.every, 1u);
                if k % e == 0u {
                    let par = (k / e) % 2u;
                    let qcur = l.q + par * l.sum_q + plan.off[2u * nc + i];
                    let qnext = l.q + (1u - par) * l.sum_q + plan.off[2u * nc + i];
                    let s = qs.sys;
                    mul(Gemm(1u, s.n_x, s.n_u, s.c, s.c, s.d, s.d, 0u, 1.0, 0.0, qcur, l.y, qs.in_route, 0u,
                             l.rn + i, 0u), lid, col0, col, coop);
                    mul(Gemm(s.n_x, s.n_x, s.n_u, s.a, s.a, s.b, s.b, 0u, 1.0, 0.0, qcur, l.y, qs.in_route, 0u,
                             qnext, 1u), lid, col0, col, coop);
                }
            }
            sync(coop);
            if g == 0u {
                // The true case counts only in the detection window.
                var tc = runs[col].true_case;
                if lead.slot == NO_SLOT && k >= hdr.k_detect {
                    tc = nearest_case(tip_mass_at(lead, t));
                }
                evaluate_and_switch(k, col, tc);
            }
        }

        // 6. State updates; a diverged column is zeroed so it stays finite.
        mul(Gemm(nx, nx, 4u, ps.a, pq.a, ps.b, pq.b, ip, w0, w1, xcur, l.u, NO_ROUTE, 0u, xnext, 1u), lid, col0, col, coop);
        if use_ctrl {
            for (var i = 0u; i < nc; i++) {
                let cs = subs[l.n_mdf + i];
                let e = max(cs.sys.every, 1u);
                if k % e == 0u {
                    let par = (k / e) % 2u;
                    let zcur = l.z + par * l.sum_z + plan.off[2u * i];
                    let znext = l.z + (1u - par) * l.sum_z + plan.off[2u * i];
                    let s = cs.sys;
                    mul(Gemm(s.n_x, s.n_x, s.n_u, s.a, s.a, s.b, s.b, 0u, 1.0, 0.0, zcur, l.y, cs.in_route, 0u,
                             znext, 1u), lid, col0, col, coop);
                }
            }
        }
        sync(coop);
    }
}

// Tiled kernel (real GPUs): a workgroup steps one tile of TILE columns with one mass trajectory,
// staging every matrix once per step in workgroup memory.
@compute @workgroup_size(WG_SIZE)
fn step(@builtin(local_invocation_index) lid: u32, @builtin(workgroup_id) wid: vec3<u32>) {
    let col0 = wid.x * TILE;
    run_steps(lid, col0, lid / TILE, col0 + lid % TILE, runs[col0], hdr.has_ctrl == 1u && aux[col0].use_ctrl == 1u, true);
}

// Column kernel (software drivers, small systems): one invocation steps one column on its own.
@compute @workgroup_size(COL_WG)
fn step_col(@builtin(global_invocation_id) gid: vec3<u32>) {
    let col = gid.x;
    if col >= plan.l.n_cols {
        return;
    }
    run_steps(0u, col, 0u, col, runs[col], hdr.has_ctrl == 1u && aux[col].use_ctrl == 1u, false);
}

// Results of every column, read back once; the unstable flag of the batch builder applies to runs
// that completed.
@compute @workgroup_size(WG_SIZE)
fn finish(@builtin(global_invocation_id) gid: vec3<u32>) {
    let col = gid.x;
    let l = plan.l;
    if col >= l.n_cols {
        return;
    }
    var st = uget(l.status, col);
    if st == STATUS_OK && runs[col].unstable == 1u {
        st = STATUS_UNSTABLE;
    }
    let n = f32(max(hdr.n_steps - min(runs[col].k_gust, hdr.n_steps), 1u));
    let mean = fget(l.m1, col) / n;
    let rms = sqrt(max(fget(l.ms, col) / n - mean * mean, 0.0));
    outp[col] = RunOutput(fget(l.pp, col), fget(l.pn, col), fget(l.wg, col), rms, uget(l.case_row, col), st,
                          uget(l.nsw, col), uget(l.ncor, col));
}
