//! Builds a [`Batch`] from a bundle and a list of runs: every system is discretised once, in f64,
//! exactly (ZOH on commands, FOH on the gust: NOTE.md §6), and every run is turned into Pod parameters.

use super::batch::{Batch, BatchHeader, RoutedSys, RunMode, RunParams, SysDesc, NO_CASE, NO_SLOT};
use super::evaluator::{Evaluator, Switching};
use super::EngineError;
use crate::bundle::{Bundle, System};
use crate::lti::discretize::{foh_matrices, zoh_matrices, Hold};
// The crate's one spectral radius, kept reachable as `engine::build::spectral_radius`.
pub use crate::lti::linalg::spectral_radius;
use crate::lti::{Discrete, Mat, StateSpace};

/// The signals the engine wires its loops by (`crate::signals`).
pub use crate::signals::{COMMANDS, PLANT_INPUTS, WRBM};

/// The tip-mass trajectory of a run (`crate::trajectory`).
pub use crate::trajectory::MassSpec;

/// Start-up time of the evaluators and the switching low-pass before the detection metrics count
/// ([`super::batch::RunOutput::n_correct`]) [s].
pub const DETECT_SETTLE_S: f64 = 3.0;

/// One run to simulate: a scenario under one controller mode.
#[derive(Copy, Clone, Debug, PartialEq)]
pub struct RunSpec {
    /// Gust half-length H [m].
    pub hgust_m: f64,
    /// Gust amplitude [m/s].
    pub amplitude_mps: f64,
    /// Tip-mass trajectory.
    pub mass: MassSpec,
    /// Controller mode (with the case of `fixed`).
    pub mode: RunMode,
    /// Sensor noise and turbulence.
    pub env: RunEnv,
}

/// Sensor noise and continuous turbulence of one run (all zero: none).
#[derive(Copy, Clone, Debug, Default, PartialEq)]
pub struct RunEnv {
    /// Seed of the noise and turbulence realisation (`engine::noise`): runs with the same seed
    /// draw the same records (common random numbers across gusts, masses and modes).
    pub seed: u32,
    /// Factor on the sensor-noise levels of [`SimSettings::noise`] (0: no noise).
    pub noise_scale: f64,
    /// Von Kármán vertical turbulence intensity sigma [m/s] (0: none).
    pub turb_sigma_mps: f64,
    /// Its scale length L [m].
    pub turb_scale_m: f64,
}

/// Sensor noise of a batch: the 1x standard deviation of measured outputs, by name, in their
/// units, and an optional first-order band limit.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct SensorNoise {
    /// (output name, standard deviation at the noise factor 1).
    pub std: Vec<(String, f64)>,
    /// Corner frequency of the first-order band limit [Hz]; 0: white at the simulation step.
    pub bandwidth_hz: f64,
}

/// Settings shared by all runs.
#[derive(Clone, Debug, PartialEq)]
pub struct SimSettings {
    /// Step [s].
    pub dt_s: f64,
    /// Simulated time [s].
    pub duration_s: f64,
    /// Gust start [s].
    pub t_gust_s: f64,
    /// Detection excitation amplitude on u_ail [rad] (paper: 1 deg).
    pub exc_u_ail_rad: f64,
    /// Detection excitation time [s] (paper: 1 s).
    pub exc_t_s: f64,
    /// 0: the excitation is a step (the paper's). T > 0 [s]: a persistent excitation, the
    /// symmetric square wave +-`exc_u_ail_rad` of period T from `exc_t_s` on (the command stays
    /// within +-`exc_u_ail_rad` of the controller's), rounded to a whole number of steps per half.
    pub exc_period_s: f64,
    /// Command deflection limit [rad], if any.
    pub defl_limit_rad: Option<f64>,
    /// Command rate limit [rad/s], if any.
    pub rate_limit_rad_s: Option<f64>,
    /// Sensor-noise levels (used by runs with a noise factor).
    pub noise: SensorNoise,
}

struct Builder {
    data: Vec<f64>,
    route: Vec<u32>,
}

fn u32_of(v: usize, what: &str) -> Result<u32, EngineError> {
    u32::try_from(v)
        .map_err(|_| EngineError::Run(format!("{what} = {v} is too large for the batch layout")))
}

impl Builder {
    fn push(&mut self, m: &Mat) -> Result<u32, EngineError> {
        let off = u32_of(self.data.len(), "batch data size")?;
        for r in 0..m.nrows() {
            for c in 0..m.ncols() {
                self.data.push(m[(r, c)]);
            }
        }
        Ok(off)
    }
    fn sys(
        &mut self,
        a: &Mat,
        b: &Mat,
        c: &Mat,
        d: &Mat,
        every: usize,
    ) -> Result<SysDesc, EngineError> {
        Ok(SysDesc {
            n_x: u32_of(a.nrows(), "states")?,
            n_u: u32_of(b.ncols(), "inputs")?,
            n_y: u32_of(c.nrows(), "outputs")?,
            every: u32_of(every, "rate ratio")?,
            a: self.push(a)?,
            b: self.push(b)?,
            c: self.push(c)?,
            d: self.push(d)?,
        })
    }
    fn routes(&mut self, idx: &[usize]) -> Result<u32, EngineError> {
        let off = u32_of(self.route.len(), "route size")?;
        for &i in idx {
            self.route.push(u32_of(i, "signal index")?);
        }
        Ok(off)
    }
}

/// Discretised plant in the engine's form: `x+ = Phi x + G [u; w_k; w_k+1]`, `y = C x + D [u; w_k; 0]`.
pub struct DiscretePlant {
    /// Phi (n x n).
    pub phi: Mat,
    /// G (n x 4).
    pub g: Mat,
    /// C (p x n).
    pub c: Mat,
    /// D (p x 4), last column zero.
    pub d: Mat,
}

/// Exact discretisation of a plant with ZOH on `u_ail, u_rud` and FOH on `w_gust`; a discrete
/// plant is taken as it is (`x+ = A x + B [u; w_k]`, so the `w_k+1` column is zero) and must have
/// the sample time `dt_s` (relative difference at most 1e-9).
pub fn discretise_plant(
    plant: &System,
    dt_s: f64,
    name: &str,
) -> Result<DiscretePlant, EngineError> {
    let sys_err = |reason: String| EngineError::System {
        system: name.into(),
        reason,
    };
    let lti = |e: crate::lti::LtiError| sys_err(e.to_string());
    let (phi, g, c, d3) = match plant {
        System::Continuous(p) => {
            let (a, b, c, d) = p.select_inputs(&PLANT_INPUTS).map_err(lti)?.into_matrices();
            let n = a.nrows();
            let bu = b.columns(0, 2).into_owned();
            let bw = b.columns(2, 1).into_owned();
            let (phi, gu) = zoh_matrices(&a, &bu, dt_s);
            let (_, g1, g2) = foh_matrices(&a, &bw, dt_s);
            let mut g = Mat::zeros(n, 4);
            g.columns_mut(0, 2).copy_from(&gu);
            g.column_mut(2).copy_from(&(&g1 - &g2));
            g.column_mut(3).copy_from(&g2);
            (phi, g, c, d)
        }
        System::Discrete(p) => {
            let pdt = p.time().dt;
            if (pdt - dt_s).abs() > 1e-9 * pdt {
                return Err(sys_err(format!(
                    "is discrete at dt = {pdt} s but the simulation step is {dt_s} s (discrete plants run at their own sample time: omit --dt or give --dt {pdt})"
                )));
            }
            let (a, b, c, d) = p.select_inputs(&PLANT_INPUTS).map_err(lti)?.into_matrices();
            let mut g = Mat::zeros(a.nrows(), 4);
            g.columns_mut(0, 3).copy_from(&b);
            (a, g, c, d)
        }
    };
    let mut d = Mat::zeros(c.nrows(), 4);
    d.columns_mut(0, 3).copy_from(&d3);
    let rho = spectral_radius(&phi);
    // Written so that a NaN radius (failed eigenvalue iteration) also counts as unstable.
    #[allow(clippy::neg_cmp_op_on_partial_ord)]
    if !(rho <= 1.0 + 1e-9) {
        return Err(sys_err(format!(
            "discretised plant is unstable (spectral radius {rho:.9} > 1 at dt = {dt_s} s)"
        )));
    }
    Ok(DiscretePlant { phi, g, c, d })
}

/// A filter or controller of the bundle as a discrete system at an integer multiple of dt.
pub(crate) fn discrete_sub(
    sys: &System,
    dt_s: f64,
    name: &str,
) -> Result<(StateSpace<Discrete>, usize), EngineError> {
    match sys {
        System::Continuous(s) => {
            let d = s.c2d(dt_s, Hold::Zoh).map_err(|e| EngineError::Lti {
                context: format!("discretising {name}"),
                source: e,
            })?;
            Ok((d, 1))
        }
        System::Discrete(s) => {
            let ratio = s.time().dt / dt_s;
            let every = ratio.round();
            if every < 1.0 || (ratio - every).abs() > 1e-6 * ratio {
                return Err(EngineError::System {
                    system: name.into(),
                    reason: format!(
                        "sample time {} s is not an integer multiple of the simulation step {dt_s} s",
                        s.time().dt
                    ),
                });
            }
            #[allow(clippy::cast_possible_truncation, clippy::cast_sign_loss)]
            Ok((s.clone(), every as usize))
        }
    }
}

fn index_of(names: &[String], n: &str) -> Option<usize> {
    names.iter().position(|x| x == n)
}

/// Plant slots of a batch: the grid points, then each constant off-grid mass of `runs`
/// (interpolated once here); ramps get `NO_SLOT`.
struct Slots {
    /// Tip mass of every slot [kg] (the grid first).
    mass: Vec<f64>,
    /// Interpolated plants of the off-grid slots.
    mats: Vec<DiscretePlant>,
    /// Slot of every run.
    of_run: Vec<u32>,
}

fn plant_slots(
    runs: &[RunSpec],
    grid_kg: &[f64],
    disc: &[DiscretePlant],
    shared_basis: bool,
) -> Result<Slots, EngineError> {
    const NO_BASIS: &str = "the bundle's plants do not share one state basis \
        (shared_state_basis = false), so plants between its tip masses cannot be interpolated";
    let (lo, hi) = (grid_kg[0], grid_kg[grid_kg.len() - 1]);
    let mut slot_mass = grid_kg.to_vec();
    let mut slot_mats: Vec<DiscretePlant> = Vec::new();
    let mut run_slot = Vec::with_capacity(runs.len());
    for r in runs {
        let m = &r.mass;
        for kg in [m.from_kg, m.to_kg] {
            if !(kg >= lo - 1e-12 && kg <= hi + 1e-12) {
                return Err(EngineError::Run(format!(
                    "tip mass {kg} kg is outside the bundle's mass grid {lo}..{hi} kg"
                )));
            }
        }
        if m.duration_s > 0.0 && m.from_kg != m.to_kg {
            if !shared_basis {
                return Err(EngineError::Run(format!(
                    "a tip-mass ramp {} -> {} kg needs interpolation: {NO_BASIS}",
                    m.from_kg, m.to_kg
                )));
            }
            run_slot.push(NO_SLOT);
            continue;
        }
        let kg = m.from_kg;
        if let Some(j) = slot_mass.iter().position(|&s| (s - kg).abs() <= 1e-9) {
            run_slot.push(u32_of(j, "slot")?);
            continue;
        }
        if !shared_basis {
            return Err(EngineError::Run(format!(
                "tip mass {kg} kg is not a mass of the bundle ({}): {NO_BASIS}",
                grid_kg
                    .iter()
                    .map(|g| format!("{g} kg"))
                    .collect::<Vec<_>>()
                    .join(", ")
            )));
        }
        let (i, j, theta) = crate::trajectory::grid_weight(grid_kg, kg);
        let lerp = |a: &Mat, b2: &Mat| a * (1.0 - theta) + b2 * theta;
        slot_mats.push(DiscretePlant {
            phi: lerp(&disc[i].phi, &disc[j].phi),
            g: lerp(&disc[i].g, &disc[j].g),
            c: lerp(&disc[i].c, &disc[j].c),
            d: lerp(&disc[i].d, &disc[j].d),
        });
        slot_mass.push(kg);
        run_slot.push(u32_of(slot_mass.len() - 1, "slot")?);
    }
    Ok(Slots {
        mass: slot_mass,
        mats: slot_mats,
        of_run: run_slot,
    })
}

/// The MDFs and controllers of the design cases (one per case, all or none), discretised at `dt`
/// and routed to the plant's signals by name (that they read no unmeasured output, such as the
/// bundle's load, is checked when the bundle is validated).
struct CaseSystems {
    has_mdf: bool,
    has_ctrl: bool,
    mdfs: Vec<RoutedSys>,
    ctrls: Vec<RoutedSys>,
    /// The discretised controllers and their update periods [steps].
    ctrl_disc: Vec<(StateSpace<Discrete>, usize)>,
    max_q: usize,
    max_k: usize,
}

fn case_systems(
    bundle: &Bundle,
    b: &mut Builder,
    dt: f64,
    outputs: &[String],
    disc: &[DiscretePlant],
) -> Result<CaseSystems, EngineError> {
    let ny = outputs.len();
    let nc = bundle.cases.len();
    let has_mdf = nc > 0 && bundle.cases.iter().all(|c| c.mdf.is_some());
    let has_ctrl = nc > 0 && bundle.cases.iter().all(|c| c.controller.is_some());
    let mut mdfs = Vec::new();
    let mut ctrls = Vec::new();
    let mut ctrl_disc: Vec<(StateSpace<Discrete>, usize)> = Vec::new();
    let (mut max_q, mut max_k) = (0usize, 0usize);
    for (i, case) in bundle.cases.iter().enumerate() {
        if has_mdf {
            let name = format!("cases[{i}].mdf");
            let (q, every) = discrete_sub(case.mdf.as_ref().expect("checked"), dt, &name)?;
            if q.n_outputs() != 1 {
                return Err(EngineError::System {
                    system: name,
                    reason: format!("must have 1 residual output, has {}", q.n_outputs()),
                });
            }
            let mut idx = Vec::new();
            for s in q.inputs() {
                let k = index_of(outputs, s)
                    .or_else(|| index_of(&COMMANDS.map(String::from), s).map(|c| ny + c))
                    .ok_or_else(|| EngineError::System {
                        system: name.clone(),
                        reason: format!("input '{s}' is neither a plant output nor a command"),
                    })?;
                idx.push(k);
            }
            let sys = b.sys(q.a(), q.b(), q.c(), q.d(), every)?;
            let in_route = b.routes(&idx)?;
            max_q = max_q.max(q.n_states());
            mdfs.push(RoutedSys {
                sys,
                in_route,
                out_route: u32::MAX,
            });
        }
        if has_ctrl {
            let name = format!("cases[{i}].controller");
            let (k, every) = discrete_sub(case.controller.as_ref().expect("checked"), dt, &name)?;
            let mut idx = Vec::new();
            for s in k.inputs() {
                let j = index_of(outputs, s).ok_or_else(|| EngineError::System {
                    system: name.clone(),
                    reason: format!("input '{s}' is not a plant output"),
                })?;
                idx.push(j);
            }
            let mut odx = Vec::new();
            for s in k.outputs() {
                let j = index_of(&COMMANDS.map(String::from), s).ok_or_else(|| {
                    EngineError::System {
                        system: name.clone(),
                        reason: format!("output '{s}' is not a command (u_ail, u_rud)"),
                    }
                })?;
                odx.push(j);
            }
            // Algebraic loop: controller feedthrough on an output that has command feedthrough.
            if k.d().iter().any(|&v| v != 0.0) {
                for &j in &idx {
                    if disc
                        .iter()
                        .any(|p| p.d[(j, 0)] != 0.0 || p.d[(j, 1)] != 0.0)
                    {
                        return Err(EngineError::System {
                            system: name.clone(),
                            reason: format!(
                                "has feedthrough and plant output '{}' has command feedthrough: algebraic loop",
                                outputs[j]
                            ),
                        });
                    }
                }
            }
            let sys = b.sys(k.a(), k.b(), k.c(), k.d(), every)?;
            let in_route = b.routes(&idx)?;
            let out_route = b.routes(&odx)?;
            max_k = max_k.max(k.n_states());
            ctrls.push(RoutedSys {
                sys,
                in_route,
                out_route,
            });
            ctrl_disc.push((k, every));
        }
    }
    Ok(CaseSystems {
        has_mdf,
        has_ctrl,
        mdfs,
        ctrls,
        ctrl_disc,
        max_q,
        max_k,
    })
}

/// The engine's parameters of every run: mode checks against the bundle, the true case at the
/// gust, and the instability flag of constant-mass closed loops of single-rate modes.
#[allow(clippy::too_many_arguments)]
fn run_params(
    bundle: &Bundle,
    runs: &[RunSpec],
    sim: &SimSettings,
    slots: &Slots,
    disc: &[DiscretePlant],
    cs: &CaseSystems,
    route: &[u32],
    (k_gust, t_gust): (u32, f64),
) -> Result<Vec<RunParams>, EngineError> {
    let nc = bundle.cases.len();
    let (has_ctrl, has_mdf) = (cs.has_ctrl, cs.has_mdf);
    let (run_slot, slot_mats) = (&slots.of_run, &slots.mats);
    let (ctrl_disc, ctrls) = (&cs.ctrl_disc, &cs.ctrls);
    let case_kg: Vec<f64> = bundle.cases.iter().map(|c| c.tip_mass_kg).collect();
    let mut cl_cache: Vec<((u32, usize), bool)> = Vec::new();
    let exc_half_period = excitation_half_period(sim)?;
    let mut params = Vec::with_capacity(runs.len());
    for (ri, r) in runs.iter().enumerate() {
        let needs_ctrl = r.mode != RunMode::OpenLoop;
        if needs_ctrl && !has_ctrl {
            return Err(EngineError::Run(
                "this bundle has no GLA controllers: only the open-loop mode can run".into(),
            ));
        }
        if r.mode == RunMode::Mmac && !has_mdf {
            return Err(EngineError::Run(
                "this bundle has no model detection filters: mode mmac cannot run".into(),
            ));
        }
        if let RunMode::Fixed(c) = r.mode {
            if c >= nc {
                return Err(EngineError::Run(format!(
                    "fixed:{} names no design case",
                    c + 1
                )));
            }
        }
        let m_gust = r.mass.at(t_gust);
        // The design case nearest the tip mass at the gust (`matched`; the first on a tie).
        let true_case = if case_kg.is_empty() {
            NO_CASE
        } else {
            u32_of(
                crate::trajectory::nearest_case(m_gust, &case_kg),
                "true case",
            )?
        };
        // Flag unstable constant-mass closed loops of single-rate, non-switching modes.
        let slot = run_slot[ri];
        let mut unstable = 0;
        let case = match r.mode {
            RunMode::Matched => Some(true_case as usize),
            RunMode::Fixed(c) => Some(c),
            RunMode::OpenLoop | RunMode::Mmac => None,
        };
        if let (Some(ci), true) = (case, slot != NO_SLOT) {
            let key = (slot, ci);
            let flag = if let Some((_, f)) = cl_cache.iter().find(|(k, _)| *k == key) {
                *f
            } else {
                let p = if (slot as usize) < disc.len() {
                    &disc[slot as usize]
                } else {
                    &slot_mats[slot as usize - disc.len()]
                };
                let (k, every) = &ctrl_disc[ci];
                let f = *every == 1 && closed_loop_radius(p, k, &ctrls[ci], route) > 1.0 + 1e-9;
                cl_cache.push((key, f));
                f
            };
            unstable = u32::from(flag);
        }
        params.push(RunParams {
            hgust_m: r.hgust_m,
            amplitude_mps: r.amplitude_mps,
            t_gust_s: t_gust,
            mass_from_kg: r.mass.from_kg,
            mass_to_kg: r.mass.to_kg,
            ramp_t0_s: r.mass.t_start_s,
            ramp_duration_s: if slot == NO_SLOT {
                r.mass.duration_s
            } else {
                0.0
            },
            exc_u_ail_rad: sim.exc_u_ail_rad,
            exc_t_s: sim.exc_t_s,
            defl_limit_rad: sim.defl_limit_rad.unwrap_or(-1.0),
            rate_limit_rad_s: sim.rate_limit_rad_s.unwrap_or(-1.0),
            noise_scale: r.env.noise_scale,
            turb_sigma_mps: r.env.turb_sigma_mps,
            mode: r.mode.code(),
            true_case,
            fixed_case: u32_of(r.mode.fixed_case(), "fixed case")?,
            slot,
            k_gust,
            unstable,
            seed: r.env.seed,
            turb_slot: NO_SLOT,
            exc_half_period,
            _pad: 0,
        });
    }
    Ok(params)
}

/// Builds the batch for `runs` on `bundle`. Validates what the engine needs (signals, rates, stability
/// of the discretised plants, algebraic loops) and flags unstable constant-mass closed loops.
pub fn build_batch(
    bundle: &Bundle,
    runs: &[RunSpec],
    sim: &SimSettings,
) -> Result<Batch, EngineError> {
    let dt = sim.dt_s;
    if !(dt.is_finite() && dt > 0.0) {
        return Err(EngineError::Run(format!("dt must be positive, got {dt} s")));
    }
    if !(sim.duration_s.is_finite() && sim.duration_s > sim.t_gust_s) {
        return Err(EngineError::Run(format!(
            "duration {} s must exceed the gust start {} s",
            sim.duration_s, sim.t_gust_s
        )));
    }
    if bundle.mass_grid.is_empty() {
        return Err(EngineError::Run("bundle has an empty mass grid".into()));
    }
    let mut b = Builder {
        data: Vec::new(),
        route: Vec::new(),
    };
    let grid_kg: Vec<f64> = bundle.mass_grid.iter().map(|g| g.tip_mass_kg).collect();
    let mut disc = Vec::with_capacity(grid_kg.len());
    for (i, g) in bundle.mass_grid.iter().enumerate() {
        disc.push(discretise_plant(
            &g.plant,
            dt,
            &format!("mass_grid[{i}] ({} kg)", g.tip_mass_kg),
        )?);
    }
    let ref_plant = &bundle.mass_grid[0].plant;
    let outputs: Vec<String> = ref_plant.outputs().to_vec();
    let ny = outputs.len();
    let nx = ref_plant.n_states();
    // The load whose peaks are reported (`wrbm` unless the bundle or `--load` names another).
    let load = bundle.load_output.as_str();
    let wrbm_row = index_of(&outputs, load).ok_or_else(|| EngineError::System {
        system: "mass_grid[0]".into(),
        reason: format!(
            "no output named '{load}' (the load; outputs: {})",
            outputs.join(", ")
        ),
    })?;
    // Plant slots: grid points, then constant off-grid masses (interpolated once here).
    let slots = plant_slots(runs, &grid_kg, &disc, bundle.shared_state_basis)?;
    let mut plants = Vec::new();
    for p in disc.iter().chain(slots.mats.iter()) {
        plants.push(b.sys(&p.phi, &p.g, &p.c, &p.d, 1)?);
    }
    // MDFs and controllers: one per case, all or none.
    let nc = bundle.cases.len();
    let cs = case_systems(bundle, &mut b, dt, &outputs, &disc)?;
    let (has_mdf, has_ctrl, max_q, max_k) = (cs.has_mdf, cs.has_ctrl, cs.max_q, cs.max_k);
    // Evaluator (Eq. 19-20) and switching low-pass (Eq. 21), exact at dt.
    let ev = Evaluator::exact(&bundle.evaluator, dt);
    let sw = &bundle.switching;
    let lp = Switching::exact(sw, dt);
    let x1 = lp
        .x1
        .ok_or_else(|| EngineError::Run("switching low-pass has a pole at z = 1".into()))?;
    if nc > 0 && sw.initial_case >= nc {
        return Err(EngineError::Run(format!(
            "switching initial case {} does not exist",
            sw.initial_case + 1
        )));
    }
    // Runs.
    let k_gust = (sim.t_gust_s / dt).round();
    let n_steps = (sim.duration_s / dt).round() + 1.0;
    if n_steps > f64::from(u32::MAX) {
        return Err(EngineError::Run("too many steps".into()));
    }
    #[allow(clippy::cast_possible_truncation, clippy::cast_sign_loss)]
    let (k_gust, n_steps) = (k_gust as u32, n_steps as u32);
    let t_gust = f64::from(k_gust) * dt;
    let params = run_params(
        bundle,
        runs,
        sim,
        &slots,
        &disc,
        &cs,
        &b.route,
        (k_gust, t_gust),
    )?;
    let mut params = params;
    let noise_std = noise_levels(&mut b, runs, sim, &outputs, wrbm_row)?;
    let (noise_a, noise_b) = super::noise::ar1_coefficients(sim.noise.bandwidth_hz, dt);
    let (turb, n_turb) = turbulence_filters(&mut b, runs, &mut params, bundle.airspeed_mps, dt)?;
    // The detection window: from 3 s after the detection step (or after the start) to the end.
    let t_detect = if sim.exc_u_ail_rad != 0.0 {
        sim.exc_t_s + DETECT_SETTLE_S
    } else {
        DETECT_SETTLE_S
    };
    #[allow(clippy::cast_possible_truncation, clippy::cast_sign_loss)]
    let k_detect = ((t_detect / dt).round().max(0.0) as u32).min(n_steps);
    // The design cases' tip masses, for the detection's true case during a ramp.
    let case_mass = u32_of(b.data.len(), "batch data size")?;
    b.data.extend(bundle.cases.iter().map(|c| c.tip_mass_kg));
    let slot_mass = slots.mass;
    let header = BatchHeader {
        dt_s: dt,
        airspeed_mps: bundle.airspeed_mps,
        eval_alpha: ev.alpha,
        eval_beta: ev.beta,
        eval_decay: ev.decay,
        eval_gain: ev.gain,
        sw_phi: lp.phi,
        sw_gamma: lp.gamma,
        sw_c: lp.c,
        sw_x1: x1,
        diverge_bound: 1e8,
        noise_a,
        noise_b,
        n_runs: u32_of(runs.len(), "runs")?,
        n_steps,
        n_x: u32_of(nx, "plant states")?,
        n_y: u32_of(ny, "plant outputs")?,
        n_cases: u32_of(nc, "cases")?,
        n_grid: u32_of(grid_kg.len(), "grid")?,
        n_slots: u32_of(slot_mass.len(), "slots")?,
        wrbm_row: u32_of(wrbm_row, "wrbm row")?,
        has_mdf: u32::from(has_mdf),
        has_ctrl: u32::from(has_ctrl),
        initial_case: u32_of(sw.initial_case, "initial case")?,
        max_mdf_x: u32_of(max_q, "MDF states")?,
        max_ctrl_x: u32_of(max_k, "controller states")?,
        noise_std,
        turb,
        n_turb,
        k_detect,
        case_mass,
    };
    Ok(Batch {
        header,
        data: b.data,
        route: b.route,
        slot_mass_kg: slot_mass,
        plants,
        mdfs: cs.mdfs,
        ctrls: cs.ctrls,
        runs: params,
    })
}

/// The sensor-noise standard deviation of every plant output in `data` (when a run has noise):
/// the named levels, 0 for the others; the load is not measured and has none.
fn noise_levels(
    b: &mut Builder,
    runs: &[RunSpec],
    sim: &SimSettings,
    outputs: &[String],
    load_row: usize,
) -> Result<u32, EngineError> {
    for r in runs {
        let e = &r.env;
        if !(e.noise_scale.is_finite() && e.noise_scale >= 0.0) {
            return Err(EngineError::Run(format!(
                "noise factor must be >= 0, got {}",
                e.noise_scale
            )));
        }
    }
    if !runs.iter().any(|r| r.env.noise_scale > 0.0) {
        return Ok(NO_SLOT);
    }
    let bw = sim.noise.bandwidth_hz;
    if !(bw.is_finite() && bw >= 0.0) {
        return Err(EngineError::Run(format!(
            "noise bandwidth must be >= 0 Hz, got {bw}"
        )));
    }
    let mut std = vec![0.0; outputs.len()];
    for (name, s) in &sim.noise.std {
        let j = index_of(outputs, name).ok_or_else(|| {
            EngineError::Run(format!(
                "sensor noise for '{name}', which is not a plant output (outputs: {}); give this model's levels in a --noise FILE",
                outputs.join(", ")
            ))
        })?;
        if !(s.is_finite() && *s >= 0.0) {
            return Err(EngineError::Run(format!(
                "sensor noise of '{name}' must be a standard deviation >= 0, got {s}"
            )));
        }
        if j == load_row && *s > 0.0 {
            return Err(EngineError::Run(format!(
                "sensor noise on '{name}', the load: the load is reported noise-free"
            )));
        }
        std[j] = *s;
    }
    if std.iter().all(|&s| s == 0.0) {
        return Err(EngineError::Run(
            "sensor noise is asked for, but no measured output has a noise level".into(),
        ));
    }
    let off = u32_of(b.data.len(), "batch data size")?;
    b.data.extend_from_slice(&std);
    Ok(off)
}

/// The square wave's half period in steps (0 for a step excitation); a period that is negative,
/// not finite, or shorter than two steps is an error naming it.
fn excitation_half_period(sim: &SimSettings) -> Result<u32, EngineError> {
    let p = sim.exc_period_s;
    if p == 0.0 {
        return Ok(0);
    }
    let half = (p / (2.0 * sim.dt_s)).round();
    if !(p.is_finite() && p > 0.0 && half >= 1.0 && half <= f64::from(u32::MAX)) {
        return Err(EngineError::Run(format!(
            "excitation period must be 0 (a step) or at least two steps ({} s), got {p} s",
            2.0 * sim.dt_s
        )));
    }
    #[allow(clippy::cast_possible_truncation, clippy::cast_sign_loss)]
    Ok(half as u32)
}

/// One discrete von Kármán filter per distinct scale length of the runs' turbulence, in `data`;
/// sets each run's `turb_slot`. Returns (offset, count).
fn turbulence_filters(
    b: &mut Builder,
    runs: &[RunSpec],
    params: &mut [RunParams],
    airspeed_mps: f64,
    dt: f64,
) -> Result<(u32, u32), EngineError> {
    let off = u32_of(b.data.len(), "batch data size")?;
    let mut scales: Vec<f64> = Vec::new();
    for (r, p) in runs.iter().zip(params.iter_mut()) {
        let e = &r.env;
        if !(e.turb_sigma_mps.is_finite() && e.turb_sigma_mps >= 0.0) {
            return Err(EngineError::Run(format!(
                "turbulence intensity must be >= 0 m/s, got {}",
                e.turb_sigma_mps
            )));
        }
        if e.turb_sigma_mps == 0.0 {
            continue;
        }
        let slot = match scales.iter().position(|&l| l == e.turb_scale_m) {
            Some(i) => i,
            None => {
                let vk = crate::turbulence::VonKarman::new(1.0, e.turb_scale_m)
                    .map_err(|err| EngineError::Run(format!("turbulence: {err}")))?;
                let f = vk
                    .discretise(airspeed_mps, dt)
                    .map_err(|err| EngineError::Run(format!("turbulence: {err}")))?;
                b.data.extend_from_slice(&f.to_values());
                scales.push(e.turb_scale_m);
                scales.len() - 1
            }
        };
        p.turb_slot = u32_of(slot, "turbulence filter")?;
    }
    Ok((off, u32_of(scales.len(), "turbulence filters")?))
}

/// Spectral radius of the discrete closed loop of a plant slot with one controller (commands only).
fn closed_loop_radius(
    p: &DiscretePlant,
    k: &StateSpace<Discrete>,
    routed: &RoutedSys,
    route: &[u32],
) -> f64 {
    let (n, nk) = (p.phi.nrows(), k.n_states());
    let ins: Vec<usize> = route
        [routed.in_route as usize..(routed.in_route + routed.sys.n_u) as usize]
        .iter()
        .map(|&i| i as usize)
        .collect();
    let outs: Vec<usize> = route
        [routed.out_route as usize..(routed.out_route + routed.sys.n_y) as usize]
        .iter()
        .map(|&i| i as usize)
        .collect();
    // u = E (Ck z + Dk Cy x) with Cy = rows `ins` of C (no algebraic loop by construction).
    let cy = p.c.select_rows(&ins);
    let mut e = Mat::zeros(2, k.n_outputs());
    for (o, &j) in outs.iter().enumerate() {
        e[(j, o)] = 1.0;
    }
    let gu = p.g.columns(0, 2).into_owned();
    let ux = &e * k.d() * &cy;
    let uz = &e * k.c();
    let mut a = Mat::zeros(n + nk, n + nk);
    a.view_mut((0, 0), (n, n)).copy_from(&(&p.phi + &gu * &ux));
    a.view_mut((0, n), (n, nk)).copy_from(&(&gu * &uz));
    a.view_mut((n, 0), (nk, n)).copy_from(&(k.b() * &cy));
    a.view_mut((n, n), (nk, nk)).copy_from(k.a());
    spectral_radius(&a)
}
