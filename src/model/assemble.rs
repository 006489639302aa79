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

use super::aero::{flap_coefficients, pade2, Lattice};
use super::description::{Aircraft, AircraftDescription, Configuration, LiftModel, Surface};
use super::fe::{self, hermite, BeamFe};
use super::ModelError;
use crate::lti::{Continuous, Mat, StateSpace};
use nalgebra::DVector;
use serde::Serialize;
use std::f64::consts::PI;

/// Options that override the description for one build (studies and consistency checks).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct BuildOptions {
    /// U: airspeed of the linearisation [m/s]; default `flight.airspeed_m_s`.
    pub airspeed_m_s: Option<f64>,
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
    /// U: airspeed [m/s].
    pub airspeed_m_s: f64,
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

/// Strip geometry and steady aerodynamics (independent of airspeed and tip mass).
pub(crate) struct AeroGeometry {
    /// Wing strips (one per element).
    pub n_wing: usize,
    /// Tail strips.
    pub n_tail: usize,
    /// Strip mid-span y [m] (tail: projected).
    pub y_mid: Vec<f64>,
    /// Strip chord [m].
    pub chord: Vec<f64>,
    /// Strip width [m].
    pub width: Vec<f64>,
    /// x of the axis the strip kinematics refer to (wing: elastic axis; tail: quarter chord) [m].
    pub x_ea: Vec<f64>,
    /// x of the quarter-chord point [m].
    pub x_qc: Vec<f64>,
    /// x of the three-quarter-chord point [m].
    pub x_34: Vec<f64>,
    /// x of the mid-chord point [m].
    pub x_mc: Vec<f64>,
    /// Lift effectiveness, block diagonal wing/tail (tail includes cos Gamma_V) [1/rad].
    pub e: Mat,
    /// d eps / d alpha at each tail strip [-].
    pub deda: Vec<f64>,
    /// cos of the tail dihedral.
    pub cos_dihedral: f64,
    /// Wing reference area of the whole aircraft (both sides) [m^2].
    pub wing_area: f64,
}

fn aero_geometry(d: &AircraftDescription) -> Result<AeroGeometry, ModelError> {
    let w = &d.wing;
    let ne = w.y_m.len() - 1;
    let mid = |v: &[f64], e: usize| 0.5 * (v[e] + v[e + 1]);
    let (mut y_mid, mut chord, mut width, mut x_ea, mut x_qc, mut x_34, mut x_mc) =
        (vec![], vec![], vec![], vec![], vec![], vec![], vec![]);
    for e in 0..ne {
        let c = mid(&w.chord_m, e);
        let xle = mid(&w.x_le_m, e);
        y_mid.push(mid(&w.y_m, e));
        chord.push(c);
        width.push(w.y_m[e + 1] - w.y_m[e]);
        x_ea.push(mid(&w.x_ea_m, e));
        x_qc.push(xle + 0.25 * c);
        x_34.push(xle + 0.75 * c);
        x_mc.push(xle + 0.5 * c);
    }
    let wing_lattice = Lattice {
        y_edges: w.y_m.clone(),
        x_qc_edges: (0..=ne)
            .map(|i| w.x_le_m[i] + 0.25 * w.chord_m[i])
            .collect(),
        control: (0..ne).map(|e| (x_34[e], y_mid[e])).collect(),
        chord: chord.clone(),
    };
    let strip_e = |n: usize| Mat::identity(n, n) * (2.0 * PI);
    let e_w = match d.aero.lift_model {
        LiftModel::VortexLattice => wing_lattice.lift_effectiveness().ok_or_else(|| {
            ModelError::Numerical("wing vortex-lattice influence matrix is singular".into())
        })?,
        LiftModel::Strip => strip_e(ne),
    };
    let wing_area = 2.0 * (0..ne).map(|e| chord[e] * width[e]).sum::<f64>();
    let (mut n_tail, mut deda, mut e_t, mut cos_dihedral) = (0, vec![], Mat::zeros(0, 0), 1.0);
    if let Some(t) = &d.tail {
        let nt = t.strips;
        n_tail = nt;
        let s = t.projected_semispan_m;
        let yb: Vec<f64> = (0..=nt).map(|i| s * i as f64 / nt as f64).collect();
        let cb: Vec<f64> = yb
            .iter()
            .map(|&y| t.root_chord_m + (t.tip_chord_m - t.root_chord_m) * y / s)
            .collect();
        let xb: Vec<f64> = yb
            .iter()
            .map(|&y| t.root_le_x_m + y * t.le_sweep_deg.to_radians().tan())
            .collect();
        let mut control = vec![];
        let mut tchord = vec![];
        for i in 0..nt {
            let (c, xle, ym) = (
                0.5 * (cb[i] + cb[i + 1]),
                0.5 * (xb[i] + xb[i + 1]),
                0.5 * (yb[i] + yb[i + 1]),
            );
            y_mid.push(ym);
            chord.push(c);
            tchord.push(c);
            width.push(yb[i + 1] - yb[i]);
            // The rigid tail's kinematics refer to its quarter-chord line.
            x_ea.push(xle + 0.25 * c);
            x_qc.push(xle + 0.25 * c);
            x_34.push(xle + 0.75 * c);
            x_mc.push(xle + 0.5 * c);
            control.push((xle + 0.75 * c, ym));
        }
        cos_dihedral = t.dihedral_deg.to_radians().cos();
        let tail_lattice = Lattice {
            y_edges: yb.clone(),
            x_qc_edges: (0..=nt).map(|i| xb[i] + 0.25 * cb[i]).collect(),
            control,
            chord: tchord,
        };
        e_t = match d.aero.lift_model {
            LiftModel::VortexLattice => tail_lattice.lift_effectiveness().ok_or_else(|| {
                ModelError::Numerical("tail vortex-lattice influence matrix is singular".into())
            })?,
            LiftModel::Strip => strip_e(nt),
        } * cos_dihedral;
        // Downwash at the tail per unit uniform wing angle of attack: the wing circulation is
        // Gamma_j = U c_j c_l,j / 2 with c_l = E_w 1, and eps = -w / U.
        let cl_unit = &e_w * DVector::from_element(ne, 1.0);
        for i in 0..nt {
            let p = [x_qc[ne + i], y_mid[ne + i], t.downwash_point_height_m];
            let wz: f64 = (0..ne)
                .map(|j| 0.5 * chord[j] * cl_unit[j] * wing_lattice.w_induced(p, j))
                .sum();
            deda.push(-wz);
        }
    }
    let ns = ne + n_tail;
    let mut e = Mat::zeros(ns, ns);
    e.view_mut((0, 0), (ne, ne)).copy_from(&e_w);
    if n_tail > 0 {
        e.view_mut((ne, ne), (n_tail, n_tail)).copy_from(&e_t);
    }
    Ok(AeroGeometry {
        n_wing: ne,
        n_tail,
        y_mid,
        chord,
        width,
        x_ea,
        x_qc,
        x_34,
        x_mc,
        e,
        deda,
        cos_dihedral,
        wing_area,
    })
}

/// Rigid quasi-steady neutral point and lift-curve slope: `(x_np, CL_alpha)`.
fn neutral_point(g: &AeroGeometry) -> (f64, f64) {
    let ns = g.n_wing + g.n_tail;
    let mut alpha = DVector::from_element(ns, 1.0);
    for i in 0..g.n_tail {
        alpha[g.n_wing + i] = 1.0 - g.deda[i];
    }
    let cl = &g.e * alpha;
    let (mut lift, mut moment) = (0.0, 0.0);
    for j in 0..ns {
        let l = 2.0 * cl[j] * g.chord[j] * g.width[j];
        lift += l;
        moment -= l * g.x_qc[j];
    }
    (-moment / lift, lift / g.wing_area)
}

/// Sum of the vertical-translation mass of the FE model (all lumped and tip masses included) [kg].
fn translational_mass(fe: &BeamFe) -> f64 {
    let mut s = 0.0;
    for i in 0..fe.nn {
        for j in 0..fe.nn {
            s += fe.m[(3 * i, 3 * j)];
        }
    }
    s
}

/// Structural part: FE, Ritz basis, rigid embedding, reduced mass/stiffness, fuselage group.
pub(crate) struct Structural {
    pub fe: BeamFe,
    /// d = T xi (nd x n_xi).
    pub t: Mat,
    pub mq: Mat,
    pub kq: Mat,
    pub n_rigid: usize,
    pub basis_omega: Vec<f64>,
    pub x_ref: f64,
    pub x_fus: f64,
    pub half_mass: f64,
    pub x_np: f64,
    pub cla: f64,
}

pub(crate) fn structural(
    ac: &Aircraft,
    geom: &AeroGeometry,
    tip_mass_kg: f64,
    opts: &BuildOptions,
) -> Result<Structural, ModelError> {
    let d = ac.description();
    ac.check_tip_mass(tip_mass_kg)?;
    let w = &d.wing;
    let off = d.tip_mass.chordwise_offset_m;
    let fe = fe::build(w, tip_mass_kg, off);
    let basis_mass = opts.ritz_basis_tip_mass_kg.unwrap_or(d.tip_mass.basis_kg);
    if !(basis_mass.is_finite() && basis_mass >= 0.0) {
        return Err(ModelError::BadArgument {
            name: "ritz_basis_tip_mass_kg",
            message: format!("must be a finite non-negative mass, got {basis_mass}"),
        });
    }
    let n_modes = opts.ritz_modes.unwrap_or(d.structure.ritz_modes);
    let nd = 3 * fe.nn;
    if n_modes == 0 || n_modes > nd - 3 {
        return Err(ModelError::BadArgument {
            name: "ritz_modes",
            message: format!("must lie in 1..={}, got {n_modes}", nd - 3),
        });
    }
    let fe_b = fe::build(w, basis_mass, off);
    let (basis_omega, phi) = fe::clamped_modes(&fe_b, n_modes)?;
    let free = fe::free_dofs(fe.nn);
    let (n_rigid, x_np, cla) = match d.configuration {
        Configuration::FreeFlying => {
            let (x_np, cla) = neutral_point(geom);
            (2, x_np, cla)
        }
        Configuration::ClampedWing => (0, f64::NAN, f64::NAN),
    };
    let nxi = n_rigid + n_modes;
    let mut t = Mat::zeros(nd, nxi);
    for (r, &dof) in free.iter().enumerate() {
        for k in 0..n_modes {
            t[(dof, n_rigid + k)] = phi[(r, k)];
        }
    }
    let (mut x_ref, mut x_fus, mut half_mass) = (f64::NAN, f64::NAN, translational_mass(&fe));
    let mut fus_block = None;
    if let (Configuration::FreeFlying, Some(f)) = (d.configuration, &d.fuselage) {
        x_ref = x_np - f.static_margin * f.reference_chord_m;
        for i in 0..fe.nn {
            t[(3 * i, 0)] = 1.0;
            t[(3 * i, 1)] = -(w.x_ea_m[i] - x_ref);
            t[(3 * i + 2, 1)] = 1.0;
        }
        let m_wing0 = translational_mass(&fe::build(w, 0.0, off));
        let m_fus = f.total_mass_kg - 2.0 * m_wing0;
        if m_fus <= 0.0 {
            return Err(ModelError::Invalid {
                field: "fuselage.total_mass_kg".into(),
                message: format!(
                    "must exceed the mass of both wings ({:.3} kg), got {} kg",
                    2.0 * m_wing0,
                    f.total_mass_kg
                ),
            });
        }
        let mh = 0.5 * m_fus;
        // Fuselage group placed so that it and the nominal wing's nodal translational masses have
        // their centroid at x_ref (NOTE.md §1.9; the prototype's definition).
        let fe_nom = fe::build(w, d.tip_mass.basis_kg, off);
        let mw_nom = translational_mass(&fe_nom);
        let mut xw = 0.0;
        for i in 0..fe.nn {
            let row: f64 = (0..fe.nn).map(|j| fe_nom.m[(3 * i, 3 * j)]).sum();
            xw += row * w.x_ea_m[i];
        }
        xw /= mw_nom;
        x_fus = ((mh + mw_nom) * x_ref - mw_nom * xw) / mh;
        let ih = mh * f.pitch_radius_of_gyration_m.powi(2);
        let dxf = x_fus - x_ref;
        fus_block = Some([[mh, -mh * dxf], [-mh * dxf, mh * dxf * dxf + ih]]);
        half_mass += mh;
    }
    let mut mq = t.transpose() * &fe.m * &t;
    let mut kq = t.transpose() * &fe.k * &t;
    if let Some(b) = fus_block {
        for i in 0..2 {
            for j in 0..2 {
                mq[(i, j)] += b[i][j];
            }
        }
    }
    // K_FE T_r = 0 exactly for the rigid embedding (tested in fe.rs): zero the round-off.
    for r in 0..n_rigid {
        for j in 0..nxi {
            kq[(r, j)] = 0.0;
            kq[(j, r)] = 0.0;
        }
    }
    let mq = (&mq + mq.transpose()) * 0.5;
    let kq = (&kq + kq.transpose()) * 0.5;
    Ok(Structural {
        fe,
        t,
        mq,
        kq,
        n_rigid,
        basis_omega,
        x_ref,
        x_fus,
        half_mass,
        x_np,
        cla,
    })
}

/// What a Wagner lag state filters.
#[derive(Clone, Copy)]
enum LagOf {
    /// The rate of coordinate i (used for h: the lag is written on w = h').
    Rate(usize),
    /// The displacement of coordinate i.
    Pos(usize),
    /// The deflection of control c.
    Control(usize),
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
    let u0 = opts.airspeed_m_s.unwrap_or(d.flight.airspeed_m_s);
    if !(u0.is_finite() && u0 > 0.0) {
        return Err(ModelError::BadArgument {
            name: "airspeed_m_s",
            message: format!("must be positive, got {u0}"),
        });
    }
    let rho = d.flight.air_density_kg_m3;
    let grav = d.flight.gravity_m_s2;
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
    let w = &d.wing;

    // ---- strip kinematics on xi: z_EA = Zr xi, alpha = Ar xi ----
    let mut zr = Mat::zeros(ns, nxi);
    let mut ar = Mat::zeros(ns, nxi);
    {
        let mut tz = Mat::zeros(ne, nd);
        let mut ta = Mat::zeros(ne, nd);
        for e in 0..ne {
            let (s, c) = (st.fe.sin_sweep[e], st.fe.cos_sweep[e]);
            let n = hermite(0.5, st.fe.len[e]);
            tz[(e, 3 * e)] += n[0];
            tz[(e, 3 * e + 3)] += n[2];
            tz[(e, 3 * e + 1)] += n[1] * c;
            tz[(e, 3 * e + 2)] -= n[1] * s;
            tz[(e, 3 * e + 4)] += n[3] * c;
            tz[(e, 3 * e + 5)] -= n[3] * s;
            // streamwise twist = r_y (mid-element average)
            ta[(e, 3 * e + 2)] += 0.5;
            ta[(e, 3 * e + 5)] += 0.5;
        }
        zr.view_mut((0, 0), (ne, nxi)).copy_from(&(&tz * &st.t));
        ar.view_mut((0, 0), (ne, nxi)).copy_from(&(&ta * &st.t));
        for i in 0..nt {
            zr[(ne + i, 0)] = 1.0;
            zr[(ne + i, 1)] = -(geom.x_ea[ne + i] - st.x_ref);
            ar[(ne + i, 1)] = 1.0;
        }
    }
    let offset_rows = |x: &[f64]| {
        let mut m = zr.clone();
        for j in 0..ns {
            let dx = geom.x_ea[j] - x[j];
            for k in 0..nxi {
                m[(j, k)] += dx * ar[(j, k)];
            }
        }
        m
    };
    let tqc = offset_rows(&geom.x_qc);
    let tmc = offset_rows(&geom.x_mc);
    let t34 = offset_rows(&geom.x_34);
    // Quasi-steady 3/4-chord angle of attack: alpha_qs = S0 xi + S1 xi' (+ flaps, - downwash).
    let mut s0 = ar.clone();
    let mut s1 = &t34 * (-1.0 / u0);
    for i in 0..nt {
        s0[(ne + i, 1)] -= geom.deda[i];
        s1[(ne + i, 0)] += geom.deda[i] / u0;
    }
    // ---- control surfaces ----
    let mut sd = Mat::zeros(ns, nc);
    let mut cmd = Mat::zeros(ns, nc);
    for (c, cs) in d.controls.iter().enumerate() {
        let (tau, cm_d) = flap_coefficients(cs.chord_fraction);
        let range = match cs.surface {
            Surface::Wing => 0..ne,
            Surface::Tail => ne..ns,
        };
        let mut any = false;
        for j in range {
            if geom.y_mid[j] > cs.y_inner_m && geom.y_mid[j] < cs.y_outer_m {
                any = true;
                // The tail E carries cos Gamma_V; the flap normal force does not.
                let cosg = if j >= ne { geom.cos_dihedral } else { 1.0 };
                sd[(j, c)] = tau * cs.effectiveness / cosg;
                cmd[(j, c)] = cm_d * cs.effectiveness;
            }
        }
        if !any {
            return Err(ModelError::Invalid {
                field: format!("controls[{c}].y_inner_m"),
                message: format!(
                    "the span {}..{} m contains no strip mid-point of the {:?} surface",
                    cs.y_inner_m, cs.y_outer_m, cs.surface
                ),
            });
        }
    }
    // ---- gust zones ----
    let bins = |xs: &[f64], nb: usize| -> Vec<usize> {
        let lo = xs.iter().cloned().fold(f64::INFINITY, f64::min) - 1e-9;
        let hi = xs.iter().cloned().fold(f64::NEG_INFINITY, f64::max) + 1e-9;
        xs.iter()
            .map(|&x| (((x - lo) / (hi - lo) * nb as f64).floor() as usize).min(nb - 1))
            .collect()
    };
    let mut zone_of_strip = vec![0usize; ns];
    let mut zone_x = vec![d.gust.zone1_x_m];
    {
        let mut assign = |idx: std::ops::Range<usize>, nb: usize| {
            if idx.is_empty() {
                return;
            }
            let xs: Vec<f64> = idx.clone().map(|j| geom.x_qc[j]).collect();
            let b = bins(&xs, nb);
            for bin in 0..nb {
                let members: Vec<usize> = (0..xs.len()).filter(|&k| b[k] == bin).collect();
                if members.is_empty() {
                    continue;
                }
                let z = zone_x.len();
                zone_x.push(members.iter().map(|&k| xs[k]).sum::<f64>() / members.len() as f64);
                for &k in &members {
                    zone_of_strip[idx.start + k] = z;
                }
            }
        };
        assign(0..ne, d.gust.wing_zones);
        assign(ne..ns, d.gust.tail_zones);
    }
    let nz = zone_x.len();
    for z in 1..nz {
        if zone_x[z] <= zone_x[z - 1] {
            let field = if z == 1 { "gust.zone1_x_m" } else { "gust" };
            return Err(ModelError::Invalid {
                field: field.into(),
                message: format!(
                    "gust zones must follow each other downstream, but zone {} (x = {:.4} m) is not aft of zone {} (x = {:.4} m){}",
                    z + 1,
                    zone_x[z],
                    z,
                    zone_x[z - 1],
                    if z == 1 { "; zone 1 must lie upstream of every lifting strip" } else { "" }
                ),
            });
        }
    }

    // ---- state layout ----
    let mut names: Vec<String> = Vec::new();
    let mut push = |s: String| {
        names.push(s);
        names.len() - 1
    };
    let (mut pos, mut vel): (Vec<Option<usize>>, Vec<usize>) = (vec![None; nxi], vec![0; nxi]);
    let mut iu = None;
    if free_flying {
        iu = Some(push("u".into()));
        vel[0] = push("w".into());
        pos[1] = Some(push("theta".into()));
        vel[1] = push("q".into());
    }
    for k in 0..n_modes {
        pos[n_rigid + k] = Some(push(format!("eta{}", k + 1)));
    }
    for k in 0..n_modes {
        vel[n_rigid + k] = push(format!("eta{}_dot", k + 1));
    }
    let coord_name = |i: usize| -> String {
        if free_flying && i == 0 {
            "w".into()
        } else if free_flying && i == 1 {
            "theta".into()
        } else {
            format!("eta{}", i - n_rigid + 1)
        }
    };
    let mut lag_of: Vec<LagOf> = Vec::new();
    for (i, p) in pos.iter().enumerate() {
        lag_of.push(if p.is_none() {
            LagOf::Rate(i)
        } else {
            LagOf::Pos(i)
        });
    }
    for c in 0..nc {
        lag_of.push(LagOf::Control(c));
    }
    let wag = &d.aero;
    let mut wagner: Vec<Vec<usize>> = Vec::new();
    for k in 0..wag.wagner_coefficients.len() {
        let mut v = Vec::new();
        for l in &lag_of {
            let nm = match *l {
                LagOf::Rate(i) | LagOf::Pos(i) => coord_name(i),
                LagOf::Control(c) => format!("delta_{}", d.controls[c].name),
            };
            v.push(push(format!("wagner{}_{nm}", k + 1)));
        }
        wagner.push(v);
    }
    let mut kussner: Vec<Vec<usize>> = Vec::new();
    for k in 0..wag.kussner_coefficients.len() {
        let mut v = vec![usize::MAX];
        for z in 1..nz {
            v.push(push(format!("kussner{}_zone{}", k + 1, z + 1)));
        }
        kussner.push(v);
    }
    let mut pade = vec![[usize::MAX; 2]];
    for z in 1..nz {
        pade.push([
            push(format!("pade_zone{}_x1", z + 1)),
            push(format!("pade_zone{}_x2", z + 1)),
        ]);
    }
    let mut act = Vec::new();
    for cs in &d.controls {
        act.push([
            push(format!("delta_{}", cs.name)),
            push(format!("delta_{}_dot", cs.name)),
        ]);
    }
    let n = names.len();
    let n_in = nc + 1;
    let ig = nc; // gust input column
    let mut a = Mat::zeros(n, n);
    let mut b = Mat::zeros(n, n_in);

    // ---- Padé cascade: zone signals w_z = Cz[z] x + Dz[z] w_gust ----
    let mut cz: Vec<DVector<f64>> = vec![DVector::<f64>::zeros(n)];
    let mut dz: Vec<f64> = vec![1.0];
    for z in 1..nz {
        let (a0, a1) = pade2((zone_x[z] - zone_x[z - 1]) / u0);
        let [s1i, s2i] = pade[z];
        a[(s1i, s2i)] = 1.0;
        a[(s2i, s1i)] = -a0;
        a[(s2i, s2i)] = -a1;
        for j in 0..n {
            a[(s2i, j)] += cz[z - 1][j];
        }
        b[(s2i, ig)] += dz[z - 1];
        let mut c = cz[z - 1].clone();
        c[s2i] += -2.0 * a1;
        cz.push(c);
        dz.push(dz[z - 1]);
    }

    // ---- effective angle of attack alpha_eff = Aal x + Bal w_gust ----
    let mut aal = Mat::zeros(ns, n);
    let mut bal = DVector::<f64>::zeros(ns);
    let c0 = 1.0 - wag.wagner_coefficients.iter().sum::<f64>();
    let add_col = |m: &mut Mat, col: usize, v: &Mat, vcol: usize, f: f64| {
        for j in 0..ns {
            m[(j, col)] += f * v[(j, vcol)];
        }
    };
    for i in 0..nxi {
        match pos[i] {
            Some(p) => add_col(&mut aal, p, &s0, i, c0),
            None => {
                debug_assert!(
                    (0..ns).all(|j| s0[(j, i)] == 0.0),
                    "a coordinate without a position state produced a force"
                );
            }
        }
        add_col(&mut aal, vel[i], &s1, i, c0);
    }
    for (c, ac) in act.iter().enumerate() {
        add_col(&mut aal, ac[0], &sd, c, c0);
    }
    let lambdas: Vec<f64> = wag
        .wagner_exponents
        .iter()
        .map(|bk| bk * u0 / wag.lag_semichord_m)
        .collect();
    for (k, (&ak, &lam)) in wag.wagner_coefficients.iter().zip(&lambdas).enumerate() {
        for (li, l) in lag_of.iter().enumerate() {
            let sidx = wagner[k][li];
            match *l {
                LagOf::Pos(i) => {
                    for j in 0..ns {
                        aal[(j, sidx)] += ak * lam * (s0[(j, i)] - lam * s1[(j, i)]);
                    }
                    add_col(&mut aal, pos[i].expect("position lag"), &s1, i, ak * lam);
                }
                LagOf::Rate(i) => add_col(&mut aal, sidx, &s1, i, ak * lam),
                LagOf::Control(c) => add_col(&mut aal, sidx, &sd, c, ak * lam),
            }
        }
    }
    let gust_downwash = d.tail.as_ref().map(|t| t.gust_downwash).unwrap_or(false);
    let cb = 1.0 - wag.kussner_coefficients.iter().sum::<f64>();
    let mus: Vec<f64> = wag
        .kussner_exponents
        .iter()
        .map(|m| m * u0 / wag.lag_semichord_m)
        .collect();
    for j in 0..ns {
        let z = zone_of_strip[j];
        let f = if j >= ne && gust_downwash {
            1.0 - geom.deda[j - ne]
        } else {
            1.0
        };
        for (k, (&bk, &mu)) in wag.kussner_coefficients.iter().zip(&mus).enumerate() {
            aal[(j, kussner[k][z])] += f * bk * mu;
        }
        if cb != 0.0 {
            for col in 0..n {
                aal[(j, col)] += f * cb * cz[z][col] / u0;
            }
            bal[j] += f * cb * dz[z] / u0;
        }
    }

    // ---- second-order equations ----
    let dc = Mat::from_fn(ns, ns, |i, j| {
        if i == j {
            geom.chord[i] * geom.width[i]
        } else {
            0.0
        }
    });
    let lop = (&dc * &geom.e) * qd; // L = Lop alpha_eff (strip lift at 1/4 chord) [N]
    let fal = tqc.transpose() * &lop;
    let fd = ar.transpose()
        * Mat::from_fn(ns, nc, |j, c| {
            qd * geom.chord[j].powi(2) * geom.width[j] * cmd[(j, c)]
        });
    let bpow = |p: i32| {
        Mat::from_fn(ns, ns, |i, j| {
            if i == j {
                PI * rho * (0.5 * geom.chord[i]).powi(p) * geom.width[i]
            } else {
                0.0
            }
        })
    };
    let (b2, b3, b4) = (bpow(2), bpow(3), bpow(4));
    let mnc = tmc.transpose() * &b2 * &tmc + ar.transpose() * &b4 * &ar * 0.125;
    let cnc = tmc.transpose() * &b2 * &ar * (-u0) + ar.transpose() * &b3 * &ar * (0.5 * u0);
    let mut cq = Mat::zeros(nxi, nxi);
    for k in n_rigid..nxi {
        let wq = (st.kq[(k, k)] / st.mq[(k, k)]).max(0.0).sqrt();
        cq[(k, k)] = 2.0 * d.structure.damping_ratio * wq * st.mq[(k, k)];
    }
    let mtot = &st.mq + &mnc;
    let minv = mtot
        .clone()
        .cholesky()
        .ok_or_else(|| {
            ModelError::Numerical(
                "structural + apparent mass matrix is not positive definite".into(),
            )
        })?
        .inverse();
    // Generalised force per state: G x + Gb w_gust.
    let mut gmat = &fal * &aal;
    let gb = &fal * &bal;
    let damp = &cq + &cnc;
    for i in 0..nxi {
        for k in 0..nxi {
            if let Some(p) = pos[k] {
                gmat[(i, p)] -= st.kq[(i, k)];
            }
            gmat[(i, vel[k])] -= damp[(i, k)];
        }
        for c in 0..nc {
            gmat[(i, act[c][0])] += fd[(i, c)];
        }
    }
    let mut cl0 = None;
    if let (Some(iu), Some(f)) = (iu, &d.fuselage) {
        // Trim: the wing carries the half weight with a uniform angle of attack; a speed change
        // scales that lift by (1 + 2u/U). The trim moment is balanced by the tail.
        let e_w = geom.e.view((0, 0), (ne, ne)).into_owned();
        let cl_unit = &e_w * DVector::from_element(ne, 1.0);
        let lift_unit: f64 = (0..ne)
            .map(|j| qd * cl_unit[j] * geom.chord[j] * geom.width[j])
            .sum();
        let a0t = st.half_mass * grav / lift_unit;
        let mut ltrim = DVector::<f64>::zeros(ns);
        for j in 0..ne {
            ltrim[j] = qd * geom.chord[j] * geom.width[j] * cl_unit[j] * a0t;
        }
        let mut fu = tqc.transpose() * ltrim * (2.0 / u0);
        fu[0] = 2.0 * st.half_mass * grav / u0;
        fu[1] = 0.0;
        for i in 0..nxi {
            gmat[(i, iu)] += fu[i];
        }
        cl0 = Some(st.half_mass * grav / (qd * 0.5 * geom.wing_area));
        // u' = -(2 D_h / U) u / m_h - g w / U + g abar_g  (path-axis small perturbations)
        let drag_half = 0.5 * qd * geom.wing_area * f.drag_coefficient;
        a[(iu, iu)] = -(2.0 * drag_half / u0) / st.half_mass;
        a[(iu, vel[0])] += -grav / u0;
        let area_w: f64 = (0..ne).map(|j| geom.chord[j] * geom.width[j]).sum();
        for (j, &z) in zone_of_strip.iter().enumerate().take(ne) {
            let wt = geom.chord[j] * geom.width[j] / area_w;
            for col in 0..n {
                a[(iu, col)] += grav * wt * cz[z][col] / u0;
            }
            b[(iu, ig)] += grav * wt * dz[z] / u0;
        }
    }
    let racc = &minv * &gmat; // xi'' = racc x + rb w_gust
    let rb = &minv * &gb;
    for i in 0..nxi {
        a.set_row(vel[i], &racc.row(i));
        b[(vel[i], ig)] = rb[i];
        if let Some(p) = pos[i] {
            a[(p, vel[i])] = 1.0;
        }
    }
    for (k, &lam) in lambdas.iter().enumerate() {
        for (li, l) in lag_of.iter().enumerate() {
            let sidx = wagner[k][li];
            a[(sidx, sidx)] = -lam;
            match *l {
                LagOf::Pos(i) => a[(sidx, pos[i].expect("position lag"))] += 1.0,
                LagOf::Rate(i) => a[(sidx, vel[i])] += 1.0,
                LagOf::Control(c) => a[(sidx, act[c][0])] += 1.0,
            }
        }
    }
    for (k, &mu) in mus.iter().enumerate() {
        for z in 1..nz {
            let sidx = kussner[k][z];
            a[(sidx, sidx)] = -mu;
            for col in 0..n {
                a[(sidx, col)] += cz[z][col] / u0;
            }
            b[(sidx, ig)] += dz[z] / u0;
        }
    }
    for (c, cs) in d.controls.iter().enumerate() {
        let [p, v] = act[c];
        let wa = cs.actuator_frequency_rad_s;
        a[(p, v)] = 1.0;
        a[(v, p)] = -wa * wa;
        a[(v, v)] = -2.0 * cs.actuator_damping_ratio * wa;
        b[(v, c)] = wa * wa;
    }

    // ---- outputs ----
    let tip_w = 3 * (nn - 1);
    let tip_row = st.t.row(tip_w).into_owned();
    let acc_c = &tip_row * &racc;
    let acc_d = (&tip_row * &rb)[0];
    // WRBM by force summation about the x axis at y_r (NOTE.md §2.3).
    let yr = w.wrbm_station_y_m;
    let arm: Vec<f64> = (0..ns)
        .map(|j| {
            if j < ne && geom.y_mid[j] > yr {
                geom.y_mid[j] - yr
            } else {
                0.0
            }
        })
        .collect();
    let armv = DVector::from_vec(arm.clone());
    let mut wrbm_c = (armv.transpose() * &lop * &aal).transpose();
    let mut wrbm_d = (armv.transpose() * &lop * &bal)[0];
    // non-circulatory lift at mid chord: pi rho b^2 dy (-z_mc'' + U alpha')
    let mut lnc_acc = DVector::<f64>::zeros(nxi);
    let mut lnc_vel = DVector::<f64>::zeros(nxi);
    for j in 0..ne {
        let f = arm[j] * b2[(j, j)];
        for k in 0..nxi {
            lnc_acc[k] -= f * tmc[(j, k)];
            lnc_vel[k] += f * u0 * ar[(j, k)];
        }
    }
    // inertial loads -M d'' of the nodes outboard of y_r (w: arm; r_x: the moment itself)
    let mut inert = DVector::<f64>::zeros(nd);
    for i in 0..nn {
        if w.y_m[i] > yr {
            inert[3 * i] = w.y_m[i] - yr;
            inert[3 * i + 1] = 1.0;
        }
    }
    let inert_q = (inert.transpose() * &st.fe.m * &st.t).transpose(); // nxi
    let acc_w = &lnc_acc - &inert_q;
    wrbm_c += racc.transpose() * &acc_w;
    wrbm_d += (rb.transpose() * &acc_w)[0];
    for k in 0..nxi {
        wrbm_c[vel[k]] += lnc_vel[k];
    }
    let mut c_rows: Vec<DVector<f64>> = Vec::new();
    let mut d_rows: Vec<DVector<f64>> = Vec::new();
    let unit = |i: usize| {
        let mut v = DVector::<f64>::zeros(n);
        v[i] = 1.0;
        v
    };
    let gust_d = |v: f64| {
        let mut r = DVector::<f64>::zeros(n_in);
        r[ig] = v;
        r
    };
    let out_names: Vec<&str> = if free_flying {
        let iu = iu.expect("free flight has u");
        let (ith, iq, iw) = (pos[1].expect("theta"), vel[1], vel[0]);
        let f = d
            .fuselage
            .as_ref()
            .expect("validated: free flight has a fuselage");
        c_rows.push(unit(ith));
        d_rows.push(gust_d(0.0));
        c_rows.push(unit(iq));
        d_rows.push(gust_d(0.0));
        c_rows.push(unit(iu));
        d_rows.push(gust_d(0.0));
        // alpha vane at gust zone 1: theta - w/U + (x_v - x_ref) q / U + w_gust / U
        let mut ca = unit(ith);
        ca[iw] -= 1.0 / u0;
        ca[iq] += (d.gust.zone1_x_m - st.x_ref) / u0;
        c_rows.push(ca);
        d_rows.push(gust_d(1.0 / u0));
        let off = f.accelerometer_offset_m;
        c_rows.push((racc.row(0) - racc.row(1) * off).transpose());
        d_rows.push(gust_d(rb[0] - off * rb[1]));
        for _ in 0..2 {
            c_rows.push(acc_c.transpose());
            d_rows.push(gust_d(acc_d));
        }
        FREE_FLYING_OUTPUTS.to_vec()
    } else {
        c_rows.push(acc_c.transpose());
        d_rows.push(gust_d(acc_d));
        CLAMPED_WING_OUTPUTS.to_vec()
    };
    c_rows.push(wrbm_c);
    d_rows.push(gust_d(wrbm_d));
    let p = c_rows.len();
    let cmat = Mat::from_fn(p, n, |i, j| c_rows[i][j]);
    let dmat = Mat::from_fn(p, n_in, |i, j| d_rows[i][j]);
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
        airspeed_m_s: u0,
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
