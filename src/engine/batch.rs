//! The batch: every discretised system and every run of a sweep, in plain `#[repr(C)]` Pod arrays.
//!
//! The CPU backend steps it directly and the GPU backend uploads the same arrays (converted to f32)
//! unchanged in layout: matrices live in one flat `data` array (row-major), described by [`SysDesc`]
//! offsets; signal routing lives in one flat `route` array of u32 indices.
//!
//! Signal vector of one run at step k (`sig`, length `n_y + 2`): the plant outputs `y[0..n_y]` followed
//! by the two commands `u_ail, u_rud` [rad]. MDF inputs index into `sig`; controller inputs index into
//! the plant outputs; controller outputs index the commands (0 = u_ail, 1 = u_rud).
//!
//! Plant slot j (one per mass-grid point, plus one per constant off-grid mass): exact discretisation at
//! `dt` of the continuous plant with zero-order hold on the commands and first-order hold on the gust,
//! kept in physical coordinates (NOTE.md §6):
//! `x[k+1] = Phi x[k] + G [u_ail; u_rud; w[k]; w[k+1]]`, `G = [Gamma_u, Gamma1_w - Gamma2_w, Gamma2_w]`,
//! `y[k] = C x[k] + D [u_ail; u_rud; w[k]; 0]`.

use bytemuck::{Pod, Zeroable};
use serde::{Deserialize, Serialize};

/// Where one discrete system's matrices are in [`Batch::data`] (row-major), and its rate.
#[repr(C)]
#[derive(Copy, Clone, Debug, Default, PartialEq, Pod, Zeroable)]
pub struct SysDesc {
    /// States.
    pub n_x: u32,
    /// Inputs.
    pub n_u: u32,
    /// Outputs.
    pub n_y: u32,
    /// The system is updated every `every` simulation steps (its sample time is `every * dt`); its
    /// outputs are held in between.
    pub every: u32,
    /// Offset of A (n_x x n_x).
    pub a: u32,
    /// Offset of B (n_x x n_u).
    pub b: u32,
    /// Offset of C (n_y x n_x).
    pub c: u32,
    /// Offset of D (n_y x n_u).
    pub d: u32,
}

/// A model detection filter (or a controller) and where its inputs (and outputs) come from.
#[repr(C)]
#[derive(Copy, Clone, Debug, Default, PartialEq, Pod, Zeroable)]
pub struct RoutedSys {
    /// The matrices.
    pub sys: SysDesc,
    /// Offset in [`Batch::route`] of `n_u` input indices (into `sig` for MDFs, into the plant outputs
    /// for controllers).
    pub in_route: u32,
    /// Offset in [`Batch::route`] of `n_y` output indices (controllers: 0 = u_ail, 1 = u_rud; unused for
    /// MDFs, which have one residual output).
    pub out_route: u32,
}

/// Controller mode of a run (DESIGN.md §3), as its callers name it: [`RunMode::code`] is its
/// [`mode`] code in [`RunParams::mode`] and [`RunMode::fixed_case`] the case of
/// [`RunParams::fixed_case`], the one place where the enum meets the Pod layout.
#[derive(Copy, Clone, Debug, PartialEq, Eq, Hash)]
pub enum RunMode {
    /// No GLA controller.
    OpenLoop,
    /// The controller of the design case nearest the tip mass at the gust, no switching.
    Matched,
    /// Model detection and switching: `u = sum_i s_i u_i`.
    Mmac,
    /// The controller of this design case (0-based) whatever the mass.
    Fixed(usize),
}

impl RunMode {
    /// Its code in [`RunParams::mode`].
    pub fn code(self) -> u32 {
        match self {
            RunMode::OpenLoop => mode::OPEN_LOOP,
            RunMode::Matched => mode::MATCHED,
            RunMode::Mmac => mode::MMAC,
            RunMode::Fixed(_) => mode::FIXED,
        }
    }

    /// The case of [`RunParams::fixed_case`]: the fixed one, 0 for the other modes (unused there).
    pub fn fixed_case(self) -> usize {
        match self {
            RunMode::Fixed(c) => c,
            _ => 0,
        }
    }
}

/// Codes of [`RunMode`] in the Pod layout (`RunParams::mode`, the CPU twin and step.wgsl).
pub mod mode {
    /// No GLA controller.
    pub const OPEN_LOOP: u32 = 0;
    /// The controller of `RunParams::true_case`, no switching.
    pub const MATCHED: u32 = 1;
    /// Model detection and switching: `u = sum_i s_i u_i`.
    pub const MMAC: u32 = 2;
    /// The controller of `RunParams::fixed_case` whatever the mass.
    pub const FIXED: u32 = 3;
}

/// Outcome of a run, as result files name it (`ok`, `diverged`, `unstable`):
/// [`RunStatus::from_code`] reads the [`status`] code of [`RunOutput::status`].
#[derive(Copy, Clone, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum RunStatus {
    /// Completed, finite, bounded.
    Ok,
    /// Non-finite or exploding values: the run was stopped and flagged.
    Diverged,
    /// Completed, but the (constant-mass, non-switching) closed loop has an unstable eigenvalue.
    Unstable,
    /// A code no backend writes (kept so that a corrupted output is flagged, not trusted).
    Unknown,
}

impl RunStatus {
    /// The status of a [`status`] code.
    pub fn from_code(code: u32) -> Self {
        match code {
            status::OK => RunStatus::Ok,
            status::DIVERGED => RunStatus::Diverged,
            status::UNSTABLE => RunStatus::Unstable,
            _ => RunStatus::Unknown,
        }
    }

    /// Name written in result files.
    pub fn label(self) -> &'static str {
        match self {
            RunStatus::Ok => "ok",
            RunStatus::Diverged => "diverged",
            RunStatus::Unstable => "unstable",
            RunStatus::Unknown => "unknown",
        }
    }
}

impl std::fmt::Display for RunStatus {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.label())
    }
}

/// Codes of [`RunStatus`] in the Pod layout (`RunOutput::status`, the CPU twin and step.wgsl).
pub mod status {
    /// Completed, finite, bounded.
    pub const OK: u32 = 0;
    /// Non-finite or exploding values: the run was stopped and flagged.
    pub const DIVERGED: u32 = 1;
    /// Completed, but the (constant-mass, non-switching) closed loop has an unstable eigenvalue.
    pub const UNSTABLE: u32 = 2;
}

/// Sentinel for "no plant slot" (a mass ramp interpolates on the grid instead).
pub const NO_SLOT: u32 = u32::MAX;
/// Sentinel for "no case".
pub const NO_CASE: u32 = u32::MAX;

/// Everything that is the same for all runs of a batch.
#[repr(C)]
#[derive(Copy, Clone, Debug, Default, PartialEq, Pod, Zeroable)]
pub struct BatchHeader {
    /// Simulation step dt [s].
    pub dt_s: f64,
    /// Airspeed U_inf [m/s] (the gust travels over the aircraft at this speed).
    pub airspeed_mps: f64,
    /// Evaluator weight alpha on r^2 (Eq. 19-20).
    pub eval_alpha: f64,
    /// Evaluator weight beta on the filtered energy (Eq. 19-20).
    pub eval_beta: f64,
    /// Exact one-step decay of the evaluator state, exp(-lambda dt).
    pub eval_decay: f64,
    /// Exact one-step input gain of the evaluator state, (1 - exp(-lambda dt)) / lambda [s].
    pub eval_gain: f64,
    /// Switching low-pass (Eq. 21), exact ZOH at dt: x[k+1] = Phi x + Gamma s*, s = C x.
    /// Phi row-major (2x2).
    pub sw_phi: [f64; 4],
    /// Gamma (2).
    pub sw_gamma: [f64; 2],
    /// C (2).
    pub sw_c: [f64; 2],
    /// Steady state of the low-pass for a unit input, used to initialise the initial case.
    pub sw_x1: [f64; 2],
    /// Divergence bound: any |y| above this stops the run as diverged.
    pub diverge_bound: f64,
    /// Sensor-noise band limit: `n_k = noise_a n_k-1 + noise_b g_k` (white: 0 and 1).
    pub noise_a: f64,
    /// See `noise_a`.
    pub noise_b: f64,
    /// Number of runs.
    pub n_runs: u32,
    /// Number of simulation steps.
    pub n_steps: u32,
    /// Plant states.
    pub n_x: u32,
    /// Plant outputs.
    pub n_y: u32,
    /// Design cases (MDFs and controllers, when present, are one per case).
    pub n_cases: u32,
    /// Mass-grid points (the first `n_grid` plant slots).
    pub n_grid: u32,
    /// Plant slots (grid points + constant off-grid masses).
    pub n_slots: u32,
    /// Index of `wrbm` among the plant outputs.
    pub wrbm_row: u32,
    /// 1 if every case has an MDF.
    pub has_mdf: u32,
    /// 1 if every case has a controller.
    pub has_ctrl: u32,
    /// Case the switching starts at (paper: case 1).
    pub initial_case: u32,
    /// Largest MDF state count.
    pub max_mdf_x: u32,
    /// Largest controller state count.
    pub max_ctrl_x: u32,
    /// Offset in `data` of the sensor-noise standard deviation of every plant output (`n_y`
    /// values, 0 for the load and unmeasured outputs), or [`NO_SLOT`] without sensor noise.
    pub noise_std: u32,
    /// Offset in `data` of the turbulence filters, 30 values each (`phi` 3x3, `gamma` 3x3 row-major,
    /// `c` 3, `p0` 3x3: see `crate::turbulence::DiscreteTurbulence`).
    pub turb: u32,
    /// Number of turbulence filters.
    pub n_turb: u32,
    /// First step of the detection window (3 s after the detection step, or 3 s): the steps from
    /// it on count in [`RunOutput::n_correct`] and [`RunOutput::n_switches`].
    pub k_detect: u32,
    /// Offset in `data` of the design cases' tip masses (`n_cases` values, kg): during a ramp the
    /// detection counts a step as correct when `s*` is the case nearest the tip mass at that step.
    pub case_mass: u32,
}

/// One run: a scenario (gust, mass trajectory) under one controller mode.
#[repr(C)]
#[derive(Copy, Clone, Debug, Default, PartialEq, Pod, Zeroable)]
pub struct RunParams {
    /// Gust half-length H [m].
    pub hgust_m: f64,
    /// Gust amplitude U_gust,max [m/s].
    pub amplitude_mps: f64,
    /// Gust start time [s] (a multiple of dt).
    pub t_gust_s: f64,
    /// Tip mass at the start of the ramp (or the constant mass) [kg].
    pub mass_from_kg: f64,
    /// Tip mass at the end of the ramp [kg].
    pub mass_to_kg: f64,
    /// Ramp start time [s].
    pub ramp_t0_s: f64,
    /// Ramp duration [s] (0 for a constant mass).
    pub ramp_duration_s: f64,
    /// Detection excitation: u_ail step amplitude [rad].
    pub exc_u_ail_rad: f64,
    /// Detection excitation: step time [s].
    pub exc_t_s: f64,
    /// Command deflection limit [rad]; negative: none.
    pub defl_limit_rad: f64,
    /// Command rate limit [rad/s]; negative: none.
    pub rate_limit_rad_s: f64,
    /// Factor on the sensor-noise standard deviations (0: no noise).
    pub noise_scale: f64,
    /// Turbulence intensity sigma [m/s] (0: none).
    pub turb_sigma_mps: f64,
    /// Controller mode (see [`mode`]; [`RunMode::code`]).
    pub mode: u32,
    /// Controller used by `matched` (the design case nearest the tip mass at the gust).
    pub true_case: u32,
    /// Controller used by `fixed:<case>`.
    pub fixed_case: u32,
    /// Plant slot for a constant mass, or [`NO_SLOT`] for a ramp.
    pub slot: u32,
    /// Step index at which the gust starts.
    pub k_gust: u32,
    /// Set by the batch builder when the constant-mass closed loop of this run is unstable.
    pub unstable: u32,
    /// Seed of the run's noise and turbulence realisation (`crate::engine::noise`).
    pub seed: u32,
    /// Turbulence filter (index below `n_turb`), or [`NO_SLOT`] without turbulence.
    pub turb_slot: u32,
    /// 0: the detection excitation is a step of `exc_u_ail_rad` from `exc_t_s` on. n > 0: a
    /// persistent excitation, the symmetric square wave +-`exc_u_ail_rad` that starts at the first
    /// step at or after `exc_t_s` ([`first_step_at_or_after`]) and changes sign every n steps.
    pub exc_half_period: u32,
    /// Explicit padding to a multiple of 8 bytes.
    pub _pad: u32,
}

impl RunParams {
    /// The detection excitation on u_ail at step k [rad], given `k_exc`, the run's first excited
    /// step ([`first_step_at_or_after`] of `exc_t_s`): a step, or the square wave (+ first).
    pub fn excitation_at(&self, k: u32, k_exc: u32) -> f64 {
        if k < k_exc {
            0.0
        } else if self.exc_half_period == 0
            || ((k - k_exc) / self.exc_half_period).is_multiple_of(2)
        {
            self.exc_u_ail_rad
        } else {
            -self.exc_u_ail_rad
        }
    }
}

/// First step k with `k dt >= t_s`, evaluated in f64 (`u32::MAX` if none in the run): where the
/// detection excitation starts, on both backends.
pub fn first_step_at_or_after(t_s: f64, dt_s: f64, n_steps: u32) -> u32 {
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

/// Per-run result.
#[repr(C)]
#[derive(Copy, Clone, Debug, Default, PartialEq, Pod, Zeroable)]
pub struct RunOutput {
    /// Largest incremental WRBM above the value at the gust start, max(wrbm - wrbm(t_gust)) [N m].
    pub wrbm_peak_pos_nm: f64,
    /// Largest incremental WRBM below it, max(wrbm(t_gust) - wrbm) [N m].
    pub wrbm_peak_neg_nm: f64,
    /// WRBM at the gust start [N m].
    pub wrbm_at_gust_nm: f64,
    /// RMS of the WRBM about its mean from the gust start to the end (its standard deviation over
    /// that window) [N m]: the figure a continuous-turbulence analysis compares with its PSD-based
    /// rms; offsets (the trim, the detection step) do not enter.
    pub wrbm_rms_nm: f64,
    /// Case whose controller dominates at the gust start (largest s_i for mmac), or [`NO_CASE`].
    pub case_at_gust: u32,
    /// See [`status`] ([`RunOutput::run_status`] reads it).
    pub status: u32,
    /// Changes of the selection `s*` (argmin of the evaluated residuals) in the detection window.
    pub n_switches: u32,
    /// Steps of the detection window in which `s*` is the true case: the design case nearest the
    /// tip mass at that step (for a constant mass the one `matched` uses, `RunParams::true_case`;
    /// during a ramp it follows the mass, `trajectory::nearest_case`).
    pub n_correct: u32,
}

impl RunOutput {
    /// The outcome of the run.
    pub fn run_status(&self) -> RunStatus {
        RunStatus::from_code(self.status)
    }
}

/// All systems and runs of a sweep. Built once (f64, on the host) by [`super::build::build_batch`].
#[derive(Clone, Debug, Default)]
pub struct Batch {
    /// Shared constants.
    pub header: BatchHeader,
    /// Every matrix, row-major, located by the [`SysDesc`]s.
    pub data: Vec<f64>,
    /// Signal routing indices.
    pub route: Vec<u32>,
    /// Tip mass of each plant slot [kg]; the first `n_grid` are the mass grid, increasing.
    pub slot_mass_kg: Vec<f64>,
    /// Plant slots.
    pub plants: Vec<SysDesc>,
    /// One MDF per case (empty when the bundle has none).
    pub mdfs: Vec<RoutedSys>,
    /// One controller per case (empty when the bundle has none).
    pub ctrls: Vec<RoutedSys>,
    /// The runs.
    pub runs: Vec<RunParams>,
}

impl Batch {
    /// Row-major matrix view helper: the slice of `rows * cols` values at `offset`.
    pub fn mat(&self, offset: u32, rows: u32, cols: u32) -> &[f64] {
        &self.data[offset as usize..offset as usize + (rows * cols) as usize]
    }

    /// Scenario-steps in this batch (runs x steps).
    pub fn run_steps(&self) -> u64 {
        u64::from(self.header.n_runs) * u64::from(self.header.n_steps)
    }
}

const _: () = assert!(std::mem::size_of::<SysDesc>() == 32);
const _: () = assert!(std::mem::size_of::<RoutedSys>() == 40);
const _: () = assert!(std::mem::size_of::<RunParams>() == 13 * 8 + 10 * 4);
const _: () = assert!(std::mem::size_of::<RunOutput>() == 4 * 8 + 4 * 4);
const _: () = assert!(std::mem::size_of::<BatchHeader>() == 19 * 8 + 18 * 4);

/// Mass trajectory key: runs (columns) with equal keys share the plant at every step; both
/// backends group runs by it.
pub fn mass_key(r: &RunParams) -> [u64; 5] {
    [
        r.mass_from_kg.to_bits(),
        r.mass_to_kg.to_bits(),
        r.ramp_t0_s.to_bits(),
        r.ramp_duration_s.to_bits(),
        u64::from(r.slot),
    ]
}
