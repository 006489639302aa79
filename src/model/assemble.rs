//! The aeroservoelastic builder (`reference-model/NOTE.md` §1.2-§1.8, §2, §3).
//!
//! Second-order equations on the generalised coordinates `xi = [h, theta, eta_1..eta_N]` (free
//! flight) or `xi = [eta_1..eta_N]` (clamped wing):
//!
//! ```text
//! (M_s + M_nc) xi'' + (C_s + C_nc) xi' + K_s xi = T_qc^T q D_c E alpha_eff + F_delta delta + F_u u
//! ```
//!
//! with a fixed Ritz basis of clamped wing modes (the basis-mass case), strip lift at the quarter
//! chord corrected by the vortex-lattice lift effectiveness E, Wagner lags in Roger form on the
//! generalised coordinates, Kuessner lags per gust zone, non-circulatory (apparent-mass) terms,
//! flap effectiveness, a Padé(2) cascade for the gust-zone delays and second-order actuators. The
//! altitude h never produces a force, so it is not a state: its Wagner lag is written on
//! `w = h'` instead (`zeta' = -lambda zeta + w`, NOTE.md §1.5), and the disconnected Kuessner states
//! of the reference zone (the vane, no strip) are not built.
//!
//! The build runs in stages, one function each, called in this order by [`build_plant_with`]
//! (which then assembles the state-space system):
//!
//! ```text
//!  geometry::aero_geometry              strip geometry, lift effectiveness E, tail downwash
//!  structure::structural                FE, fixed Ritz basis, rigid embedding, fuselage group
//!  strips::strip_kinematics             strip kinematics on xi, quasi-steady angle of attack
//!  controls::control_surfaces           flap effectiveness per strip
//!  gust::gust_zones                     gust zones of the strips
//!  layout::state_layout                 state names and indices
//!  gust::pade_cascade                   Padé(2) delays between the zones: zone gust signals
//!  lags::effective_angle_of_attack      alpha_eff with the Wagner and Kuessner lags
//!  equations::generalised_forces        lift, apparent mass, damping: generalised forces
//!  equations::trim                      trim lift and the speed equation (free flight)
//!  equations::structural_rows           the xi'' rows of A and B
//!  lags::lag_rows                       Wagner and Kuessner lag state equations
//!  controls::actuator_rows              second-order actuators
//!  outputs::outputs                     sensors and WRBM
//! ```

mod controls;
mod equations;
mod geometry;
mod gust;
mod lags;
mod layout;
mod outputs;
mod strips;
mod structure;

use super::description::{Aircraft, AircraftDescription, Configuration};
use super::fe;
use super::ModelError;
use crate::lti::{Continuous, Mat, StateSpace};
use geometry::{aero_geometry, AeroGeometry};
use serde::Serialize;
use std::f64::consts::PI;
use structure::{structural, Structural};

/// Options that override the description for one build (studies and consistency checks).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct BuildOptions {
    /// U: airspeed of the linearisation [m/s]; default `flight.airspeed_mps`.
    pub airspeed_mps: Option<f64>,
    /// Tip mass whose clamped modes form the Ritz basis [kg]; default `tip_mass.basis_kg`.
    /// Setting it to the plant's own tip mass gives the "own-mode" model of NOTE.md §3.
    pub ritz_basis_tip_mass_kg: Option<f64>,
    /// N: number of Ritz modes; default `structure.ritz_modes`.
    pub ritz_modes: Option<usize>,
}

/// Derived quantities of one plant, for reports and checks.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct PlantInfo {
    /// Aircraft name from the description.
    pub name: String,
    /// m_t: tip mass [kg].
    pub tip_mass_kg: f64,
    /// U: airspeed [m/s] (serialised as `airspeed_m_s`, its name in written output).
    #[serde(rename = "airspeed_m_s")]
    pub airspeed_mps: f64,
    /// Mass of the modelled half (half fuselage group + one wing incl. tip mass; clamped: the wing) [kg].
    pub half_mass_kg: f64,
    /// Clamped-wing circular frequencies of the Ritz basis modes [rad/s].
    pub basis_frequencies_rad_s: Vec<f64>,
    /// x of the gust zones, zone 1 (the reference) first [m].
    pub gust_zone_x_m: Vec<f64>,
    /// Rigid, quasi-steady lift-curve slope of wing + tail per wing area [1/rad] (free flight only).
    pub lift_curve_slope_per_rad: Option<f64>,
    /// x_np: rigid neutral point [m] (free flight only).
    pub neutral_point_x_m: Option<f64>,
    /// x_ref: reference point of h and theta, the nominal CG [m] (free flight only).
    pub reference_point_x_m: Option<f64>,
    /// x of the fuselage-group CG [m] (free flight only).
    pub fuselage_cg_x_m: Option<f64>,
    /// C_L0: trim lift coefficient [-] (free flight only).
    pub trim_lift_coefficient: Option<f64>,
    /// Mean d eps / d alpha at the tail strips [-] (free flight with a tail only).
    pub downwash_gradient: Option<f64>,
}

/// One member of the plant family: the continuous-time system with named signals, plus data.
#[derive(Debug, Clone)]
pub struct Plant {
    /// The state-space model. Inputs `u_<control>` [rad] then `w_gust` [m/s]; outputs (free flight)
    /// `theta` [rad], `q` [rad/s], `v_ias` [m/s] (perturbation of U), `alpha` [rad], `az_fu`,
    /// `az_wtl`, `az_wtr` [m/s^2], `wrbm` [N m]; (clamped wing) `az_wt` [m/s^2], `wrbm` [N m].
    pub system: StateSpace<Continuous>,
    /// Derived quantities.
    pub info: PlantInfo,
    /// Indices of the states that belong to the aeroelastic loop (rigid body, structure, Wagner
    /// lags): the gust cascade, Kuessner and actuator states only feed forward into it, so the
    /// eigenvalues of this block are the aeroelastic poles.
    pub(crate) aeroelastic_states: Vec<usize>,
}

/// Output names of free-flying and clamped-wing plants, and the gust input (`crate::signals`).
pub use crate::signals::{CLAMPED_WING_OUTPUTS, GUST_INPUT, PLANT_OUTPUTS as FREE_FLYING_OUTPUTS};

/// What every stage of one build reads: the description, the strip geometry, the structural
/// model, the flight condition and the sizes.
struct Ctx<'a> {
    d: &'a AircraftDescription,
    geom: &'a AeroGeometry,
    st: &'a Structural,
    /// U: airspeed [m/s].
    u0: f64,
    /// rho: air density [kg/m^3].
    rho: f64,
    /// g: gravity [m/s^2].
    grav: f64,
    /// Dynamic pressure `0.5 rho U^2` [Pa].
    qd: f64,
    free_flying: bool,
    /// Wing strips.
    ne: usize,
    /// Tail strips.
    nt: usize,
    /// All strips.
    ns: usize,
    /// FE nodes.
    nn: usize,
    /// FE degrees of freedom.
    nd: usize,
    /// Rigid-body coordinates (h, theta) in xi.
    n_rigid: usize,
    /// Ritz modes in xi.
    n_modes: usize,
    /// Generalised coordinates xi.
    nxi: usize,
    /// Controls.
    nc: usize,
}

/// The plant's `A` (n x n) and `B` (n x (controls + 1)), filled stage by stage.
struct StateMatrices {
    a: Mat,
    b: Mat,
}

/// Builds the plant at tip mass `tip_mass_kg` with the description's defaults.
pub fn build_plant(ac: &Aircraft, tip_mass_kg: f64) -> Result<Plant, ModelError> {
    build_plant_with(ac, tip_mass_kg, &BuildOptions::default())
}

/// Builds the plant at tip mass `tip_mass_kg` [kg] with overrides.
pub fn build_plant_with(
    ac: &Aircraft,
    tip_mass_kg: f64,
    opts: &BuildOptions,
) -> Result<Plant, ModelError> {
    let d = ac.description();
    let u0 = opts.airspeed_mps.unwrap_or(d.flight.airspeed_mps);
    if !(u0.is_finite() && u0 > 0.0) {
        return Err(ModelError::BadArgument {
            name: "airspeed_mps",
            message: format!("must be positive, got {u0}"),
        });
    }
    let rho = d.flight.air_density_kg_m3;
    let grav = d.flight.gravity_mps2;
    let qd = 0.5 * rho * u0 * u0;
    let geom = aero_geometry(d)?;
    let st = structural(ac, &geom, tip_mass_kg, opts)?;
    let free_flying = d.configuration == Configuration::FreeFlying;
    let (ne, nt) = (geom.n_wing, geom.n_tail);
    let ns = ne + nt;
    let nn = st.fe.nn;
    let nd = 3 * nn;
    let n_rigid = st.n_rigid;
    let n_modes = st.basis_omega.len();
    let nxi = n_rigid + n_modes;
    let nc = d.controls.len();
    let cx = Ctx {
        d,
        geom: &geom,
        st: &st,
        u0,
        rho,
        grav,
        qd,
        free_flying,
        ne,
        nt,
        ns,
        nn,
        nd,
        n_rigid,
        n_modes,
        nxi,
        nc,
    };

    let (kin, qs) = strips::strip_kinematics(&cx);
    let controls::Flaps { sd, cmd } = controls::control_surfaces(&cx)?;
    let zones = gust::gust_zones(&cx)?;
    let lay = layout::state_layout(&cx, zones.zone_x.len());
    let mut sm = StateMatrices {
        a: Mat::zeros(lay.n, lay.n),
        b: Mat::zeros(lay.n, lay.n_in),
    };
    let zs = gust::pade_cascade(&cx, &zones, &lay, &mut sm);
    let al = lags::effective_angle_of_attack(&cx, qs, sd, &zones, &lay, &zs);
    let (loads, mut dynamics) = equations::generalised_forces(&cx, &kin, &cmd, &lay, &al)?;
    let cl0 = equations::trim(&cx, &kin, &zones, &zs, &lay, &mut dynamics, &mut sm);
    let acc = equations::structural_rows(&cx, dynamics, &lay, &mut sm);
    lags::lag_rows(&cx, &al, &zones, &zs, &lay, &mut sm);
    controls::actuator_rows(&cx, &lay, &mut sm);
    let outputs::Outputs {
        cmat,
        dmat,
        out_names,
    } = outputs::outputs(&cx, kin, loads, al, &lay, acc);

    // ---- state-space assembly ----
    let StateMatrices { a, b } = sm;
    let (names, n) = (lay.names, lay.n);
    let zone_x = zones.zone_x;
    let mut in_names: Vec<String> = d.controls.iter().map(|c| format!("u_{}", c.name)).collect();
    in_names.push(GUST_INPUT.into());
    let out_names: Vec<String> = out_names.iter().map(|s| s.to_string()).collect();
    let system = StateSpace::with_names(a, b, cmat, dmat, Continuous, &in_names, &out_names)?
        .with_state_names(&names)?;
    let aeroelastic_states = (0..n)
        .filter(|&i| {
            !(names[i].starts_with("kussner")
                || names[i].starts_with("pade")
                || names[i].starts_with("delta_"))
        })
        .collect();
    let info = PlantInfo {
        name: d.name.clone(),
        tip_mass_kg,
        airspeed_mps: u0,
        half_mass_kg: st.half_mass,
        basis_frequencies_rad_s: st.basis_omega.clone(),
        gust_zone_x_m: zone_x,
        lift_curve_slope_per_rad: free_flying.then_some(st.cla),
        neutral_point_x_m: free_flying.then_some(st.x_np),
        reference_point_x_m: free_flying.then_some(st.x_ref),
        fuselage_cg_x_m: free_flying.then_some(st.x_fus),
        trim_lift_coefficient: cl0,
        downwash_gradient: (nt > 0).then(|| geom.deda.iter().sum::<f64>() / nt as f64),
    };
    Ok(Plant {
        system,
        info,
        aeroelastic_states,
    })
}

/// The plant family on a tip-mass grid, all in one state basis (the fixed Ritz basis of the
/// description's basis mass, NOTE.md §3): the same state means the same thing in every member.
pub fn plant_family(
    ac: &Aircraft,
    tip_masses_kg: &[f64],
) -> Result<Vec<(f64, StateSpace<Continuous>)>, ModelError> {
    tip_masses_kg
        .iter()
        .map(|&m| build_plant(ac, m).map(|p| (m, p.system)))
        .collect()
}

/// First `count` clamped half-wing natural frequencies in vacuo at tip mass `tip_mass_kg` [Hz]
/// (full FE, no reduction).
pub fn clamped_wing_frequencies_hz(
    ac: &Aircraft,
    tip_mass_kg: f64,
    count: usize,
) -> Result<Vec<f64>, ModelError> {
    ac.check_tip_mass(tip_mass_kg)?;
    let d = ac.description();
    let fe = fe::build(&d.wing, tip_mass_kg, d.tip_mass.chordwise_offset_m);
    let count = count.min(3 * fe.nn - 3);
    let (om, _) = fe::clamped_modes(&fe, count)?;
    Ok(om.iter().map(|w| w / (2.0 * PI)).collect())
}

/// Static vertical tip deflection per unit vertical tip force of the clamped wing without tip
/// mass [m/N].
pub fn tip_compliance_m_per_n(ac: &Aircraft) -> Result<f64, ModelError> {
    let d = ac.description();
    fe::tip_compliance(&fe::build(&d.wing, 0.0, 0.0))
}

/// In-vacuo natural frequencies of the reduced structural model (fixed Ritz basis; free flight:
/// with the rigid-body heave and pitch and the fuselage group) [Hz], ascending. A free aircraft has
/// exactly two (numerically) zero frequencies.
pub fn in_vacuo_frequencies_hz(
    ac: &Aircraft,
    tip_mass_kg: f64,
    opts: &BuildOptions,
) -> Result<Vec<f64>, ModelError> {
    let geom = aero_geometry(ac.description())?;
    let st = structural(ac, &geom, tip_mass_kg, opts)?;
    let (vals, _) = fe::sym_gen_eig(&st.kq, &st.mq, "in-vacuo reduced model")?;
    Ok(vals
        .iter()
        .map(|v| v.max(0.0).sqrt() / (2.0 * PI))
        .collect())
}
