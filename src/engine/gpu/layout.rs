//! The host side of the layout contract with `shaders/step.wgsl`: the shader source, its tiling
//! constants and sentinels, and the Pod mirrors of its structs (f64 batch fields as f32, same order).
//! Sizes are asserted at compile time; the tests check every member offset, size and constant against
//! the shader with naga (no GPU needed).

use crate::engine::batch::{BatchHeader, RunOutput, RunParams, SysDesc};
use bytemuck::{Pod, Zeroable};

/// WGSL source of the stepping shader (`shaders/step.wgsl`).
pub const STEP_WGSL: &str = include_str!(concat!(env!("CARGO_MANIFEST_DIR"), "/shaders/step.wgsl"));

/// Columns (runs) per workgroup; mirrors `TILE` in step.wgsl.
pub const TILE: u32 = 32;
/// Invocations per column; mirrors `ROW_GROUPS` in step.wgsl.
pub(super) const ROW_GROUPS: u32 = 8;
/// Workgroup size; mirrors `WG_SIZE` in step.wgsl.
pub(super) const WG_SIZE: u32 = TILE * ROW_GROUPS;
/// Matrix rows per staged chunk; mirrors `CHUNK_ROWS` in step.wgsl.
pub(super) const CHUNK_ROWS: u32 = 64;
/// Matrix columns per staged chunk; mirrors `CHUNK_K` in step.wgsl.
pub(super) const CHUNK_K: u32 = 32;
/// Mirrors `CHUNK_K4` in step.wgsl.
pub(super) const CHUNK_K4: u32 = CHUNK_K / 4;
/// Columns per workgroup of the column kernel; mirrors `COL_WG` in step.wgsl.
pub(super) const COL_WG: u32 = 64;
/// Mirrors `NO_ROUTE` in step.wgsl (checked by the naga test).
#[cfg(test)]
const NO_ROUTE: u32 = u32::MAX;

/// Storage buffers the shader binds.
pub(super) const N_STORAGE_BUFFERS: u32 = 12;
/// Workgroup memory the shader declares: m_s (512 vec4) + x_s (256 vec4) [bytes].
pub(super) const WORKGROUP_BYTES: u32 = (512 + 256) * 16;

// ---------------------------------------------------------------------------------------------------
// Host mirrors of the WGSL structs (sizes asserted below; offsets checked against naga in the tests).

/// [`BatchHeader`] in f32 (same fields, same order).
#[repr(C)]
#[derive(Copy, Clone, Debug, Default, PartialEq, Pod, Zeroable)]
pub(super) struct BatchHeaderGpu {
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

/// [`RunParams`] in f32 (same fields, same order).
#[repr(C)]
#[derive(Copy, Clone, Debug, Default, PartialEq, Pod, Zeroable)]
pub(super) struct RunParamsGpu {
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
    exc_half_period: u32,
    _pad: u32,
}

/// [`RunOutput`] in f32 (same fields, same order).
#[repr(C)]
#[derive(Copy, Clone, Debug, Default, PartialEq, Pod, Zeroable)]
pub(super) struct RunOutputGpu {
    wrbm_peak_pos_nm: f32,
    wrbm_peak_neg_nm: f32,
    wrbm_at_gust_nm: f32,
    wrbm_rms_nm: f32,
    case_at_gust: u32,
    status: u32,
    n_switches: u32,
    n_correct: u32,
}

/// Per column values derived on the host in f64.
#[repr(C)]
#[derive(Copy, Clone, Debug, Default, PartialEq, Pod, Zeroable)]
pub(super) struct ColAux {
    /// Index of the run in the batch, or `u32::MAX` for a padding column.
    pub(super) run: u32,
    /// First step k with `k dt >= exc_t_s` in f64 (cpu.rs's test), or `u32::MAX`.
    pub(super) k_exc: u32,
    /// 1 if a run of the tile uses a controller (the CPU block's `use_ctrl`).
    pub(super) use_ctrl: u32,
    /// `k_gust dt - t_gust_s` [s] (0 for batches made by `build_batch`).
    pub(super) tau_offset_s: f32,
}

/// Rows of the structure-of-arrays state buffers, and constants derived in f64.
#[repr(C)]
#[derive(Copy, Clone, Debug, Default, PartialEq, Pod, Zeroable)]
pub(super) struct StateLayout {
    pub(super) n_cols: u32,
    pub(super) x: u32,
    pub(super) z: u32,
    pub(super) sum_z: u32,
    pub(super) co: u32,
    pub(super) q: u32,
    pub(super) sum_q: u32,
    pub(super) y: u32,
    pub(super) u: u32,
    pub(super) w: u32,
    pub(super) xe: u32,
    pub(super) swx: u32,
    pub(super) s: u32,
    pub(super) rn: u32,
    pub(super) re: u32,
    pub(super) pp: u32,
    pub(super) pn: u32,
    pub(super) wg: u32,
    pub(super) tx: u32,
    pub(super) nz: u32,
    pub(super) m1: u32,
    pub(super) ms: u32,
    pub(super) n_f32_rows: u32,
    pub(super) best: u32,
    pub(super) status: u32,
    pub(super) case_row: u32,
    pub(super) nsw: u32,
    pub(super) ncor: u32,
    pub(super) n_u32_rows: u32,
    pub(super) n_mdf: u32,
    /// exp(-lambda dt) - 1, computed in f64.
    pub(super) eval_decay_m1: f32,
    /// Switching low-pass Phi - I, computed in f64.
    pub(super) sw_dphi: [f32; 4],
}

/// Step range of one dispatch (uniform buffer, dynamic offset).
#[repr(C)]
#[derive(Copy, Clone, Debug, Default, PartialEq, Pod, Zeroable)]
pub(super) struct Dispatch {
    pub(super) k0: u32,
    pub(super) k1: u32,
    pub(super) _pad0: u32,
    pub(super) _pad1: u32,
}

const _: () = assert!(std::mem::size_of::<SysDesc>() == 32);
const _: () = assert!(std::mem::size_of::<crate::engine::batch::RoutedSys>() == 40);
const _: () = assert!(std::mem::size_of::<BatchHeaderGpu>() == 19 * 4 + 18 * 4);
const _: () = assert!(std::mem::size_of::<RunParamsGpu>() == 13 * 4 + 10 * 4);
const _: () = assert!(std::mem::size_of::<RunOutputGpu>() == 4 * 4 + 4 * 4);
const _: () = assert!(std::mem::size_of::<ColAux>() == 16);
const _: () = assert!(std::mem::size_of::<StateLayout>() == 35 * 4);
const _: () = assert!(std::mem::size_of::<Dispatch>() == 16);
const _: () = assert!(WG_SIZE == 256 && CHUNK_ROWS == ROW_GROUPS * 8 && CHUNK_K4 == ROW_GROUPS);
const _: () = assert!(CHUNK_ROWS * CHUNK_K4 == 2 * WG_SIZE);

#[allow(clippy::cast_possible_truncation)]
pub(super) fn f32_of(v: f64) -> f32 {
    v as f32
}

impl BatchHeaderGpu {
    pub(super) fn of(h: &BatchHeader) -> Self {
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
            noise_a: f32_of(h.noise_a),
            noise_b: f32_of(h.noise_b),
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
            noise_std: h.noise_std,
            turb: h.turb,
            n_turb: h.n_turb,
            k_detect: h.k_detect,
            case_mass: h.case_mass,
        }
    }
}

impl RunParamsGpu {
    pub(super) fn of(r: &RunParams) -> Self {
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
            noise_scale: f32_of(r.noise_scale),
            turb_sigma_mps: f32_of(r.turb_sigma_mps),
            mode: r.mode,
            true_case: r.true_case,
            fixed_case: r.fixed_case,
            slot: r.slot,
            k_gust: r.k_gust,
            unstable: r.unstable,
            seed: r.seed,
            turb_slot: r.turb_slot,
            exc_half_period: r.exc_half_period,
            _pad: 0,
        }
    }
}

impl RunOutputGpu {
    pub(super) fn to_output(self) -> RunOutput {
        RunOutput {
            wrbm_peak_pos_nm: f64::from(self.wrbm_peak_pos_nm),
            wrbm_peak_neg_nm: f64::from(self.wrbm_peak_neg_nm),
            wrbm_at_gust_nm: f64::from(self.wrbm_at_gust_nm),
            wrbm_rms_nm: f64::from(self.wrbm_rms_nm),
            case_at_gust: self.case_at_gust,
            status: self.status,
            n_switches: self.n_switches,
            n_correct: self.n_correct,
        }
    }
}

#[cfg(test)]
#[allow(clippy::cast_possible_truncation)]
mod tests {
    use super::*;
    use crate::engine::batch::{mode, status, RoutedSys, NO_CASE, NO_SLOT};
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

    /// The members of `BatchHeader` and its f32 mirror, listed once.
    macro_rules! header_layout {
        ($t:ty) => {
            rust_layout!(
                $t,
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
                    noise_a,
                    noise_b,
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
                    noise_std,
                    turb,
                    n_turb,
                    k_detect,
                    case_mass
                ]
            )
        };
    }

    /// The host Pod structs and the WGSL structs have the same members, offsets and sizes.
    #[test]
    fn wgsl_structs_match_rust() {
        // Long by design: one table row per member of every struct the shader shares with the host
        // (rustfmt puts each member on its own line); split, the table would no longer read as the one
        // contract it is.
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
            ("BatchHeader", header_layout!(BatchHeaderGpu)),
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
                        noise_scale,
                        turb_sigma_mps,
                        mode,
                        true_case,
                        fixed_case,
                        slot,
                        k_gust,
                        unstable,
                        seed,
                        turb_slot,
                        exc_half_period,
                        _pad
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
                        wrbm_rms_nm,
                        case_at_gust,
                        status,
                        n_switches,
                        n_correct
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
                        tx,
                        nz,
                        m1,
                        ms,
                        n_f32_rows,
                        best,
                        status,
                        case_row,
                        nsw,
                        ncor,
                        n_u32_rows,
                        n_mdf,
                        eval_decay_m1,
                        sw_dphi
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
        let h = header_layout!(BatchHeader);
        assert!(
            h.0.windows(2).all(|w| w[0].1 < w[1].1),
            "BatchHeader members out of order: {:?}",
            h.0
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
}
