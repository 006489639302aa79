//! Aircraft description files (TOML).
//!
//! One file describes either a free-flying symmetric half aircraft (wing beam, fuselage group,
//! V-tail, control surfaces, gust zones) or a clamped half wing alone (wind-tunnel configuration,
//! for flutter work). Every field is required unless marked optional, unknown fields are refused
//! (`deny_unknown_fields`), and [`Aircraft::from_toml_str`] validates the whole description, so
//! a broken file gives one error that names the offending field.
//!
//! Frame: x aft from the wing-root leading edge on the centreline, y to the right (half span),
//! z up. Units are SI (m, kg, s, N, rad/s); the only angles given in degrees are fields whose name
//! ends in `_deg`. The reference demonstrator of `reference-model/NOTE.md` §1.9 is
//! `models/flexop.toml`, embedded in the binary ([`Aircraft::reference`]); the Goland wing flutter
//! benchmark is `models/goland.toml` ([`Aircraft::goland`]).

mod validate;

use super::ModelError;
use serde::{Deserialize, Serialize};
use validate::validate;

/// Text of `models/flexop.toml`, the reference FLEXOP-class demonstrator (embedded).
pub const FLEXOP_TOML: &str = include_str!("../../models/flexop.toml");
/// Text of `models/goland.toml`, the Goland wing flutter benchmark (embedded).
pub const GOLAND_TOML: &str = include_str!("../../models/goland.toml");

/// A whole description file.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AircraftDescription {
    /// Short name of the aircraft, recorded in provenance.
    pub name: String,
    /// What is modelled: a free-flying half aircraft or a clamped half wing.
    pub configuration: Configuration,
    /// Flight (or wind-tunnel) condition.
    pub flight: Flight,
    /// The wing beam: node stations, element properties, lumped masses.
    pub wing: Wing,
    /// The wing-tip mass (the parameter of the plant family).
    pub tip_mass: TipMass,
    /// Structural reduction and damping.
    pub structure: Structure,
    /// Aerodynamic model options and indicial-function approximations.
    pub aero: Aero,
    /// Gust zones.
    pub gust: Gust,
    /// Trailing-edge control surfaces, each with its actuator (optional; default none). Each one
    /// becomes a plant input `u_<name>` [rad].
    #[serde(default)]
    pub controls: Vec<ControlSurface>,
    /// Fuselage group and flight mechanics: required for `free_flying`, absent for `clamped_wing`.
    pub fuselage: Option<Fuselage>,
    /// Rigid horizontal (or V-) tail: optional for `free_flying`, absent for `clamped_wing`.
    pub tail: Option<Tail>,
}

/// What the description models.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Configuration {
    /// Symmetric half aircraft in free flight: rigid-body `u, w, theta, q` plus wing modes.
    FreeFlying,
    /// Half wing clamped at its root station (wind tunnel): wing modes only.
    ClampedWing,
}

/// Flight (or tunnel) condition.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Flight {
    /// U: true airspeed of the linearisation [m/s] (> 0). Key `airspeed_mps`; the older
    /// `airspeed_m_s` is read as well.
    #[serde(alias = "airspeed_m_s")]
    pub airspeed_mps: f64,
    /// rho: air density [kg/m^3] (> 0).
    pub air_density_kg_m3: f64,
    /// g: gravitational acceleration [m/s^2] (>= 0).
    #[serde(alias = "gravity_m_s2")]
    pub gravity_mps2: f64,
}

/// The wing: a beam of straight 2-node elements along the (possibly kinked) elastic axis.
///
/// Node arrays have one entry per node (n + 1 entries, root first), element arrays one per element
/// (n entries). Node 0 is the root: it is clamped for the wing modes and carries the rigid-body
/// motion in free flight.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Wing {
    /// y_i: spanwise node stations [m], strictly increasing, y_0 >= 0 (the symmetry plane is y = 0).
    pub y_m: Vec<f64>,
    /// c_i: streamwise chord at the nodes [m] (> 0).
    pub chord_m: Vec<f64>,
    /// x_LE,i: leading-edge x at the nodes [m].
    pub x_le_m: Vec<f64>,
    /// x_EA,i: elastic (shear-centre) axis x at the nodes [m], between leading and trailing edge.
    pub x_ea_m: Vec<f64>,
    /// m_e: distributed mass per unit length of each element [kg/m] (> 0).
    pub mass_per_length_kg_m: Vec<f64>,
    /// EI_e: bending stiffness of each element [N m^2] (> 0).
    pub ei_n_m2: Vec<f64>,
    /// GJ_e: torsional stiffness of each element [N m^2] (> 0).
    pub gj_n_m2: Vec<f64>,
    /// I_cg,e: section pitch inertia per unit length about the section centre of gravity [kg m] (> 0).
    pub i_cg_kg_m: Vec<f64>,
    /// x_cg,e / c: section centre of gravity aft of the leading edge, as a fraction of the chord [-].
    pub x_cg_over_chord: Vec<f64>,
    /// m_i: lumped mass at each node [kg] (>= 0).
    pub lumped_mass_kg: Vec<f64>,
    /// S_i = sum m x: first moment of the lumped masses at each node, x aft of the elastic axis [kg m].
    pub lumped_first_moment_kg_m: Vec<f64>,
    /// I_i = sum m x^2: pitch inertia of the lumped masses about the elastic axis [kg m^2] (>= 0,
    /// and S_i^2 <= m_i I_i).
    pub lumped_inertia_kg_m2: Vec<f64>,
    /// y_r: station of the wing-root bending-moment output `wrbm` [m], y_0 <= y_r < y_tip.
    pub wrbm_station_y_m: f64,
}

/// The wing-tip mass: the parameter that distinguishes the members of the plant family.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TipMass {
    /// m_t,basis: tip mass whose clamped modes form the fixed Ritz basis of every family member [kg].
    pub basis_kg: f64,
    /// x_t: chordwise position of the tip mass aft of the tip-node elastic axis [m].
    pub chordwise_offset_m: f64,
    /// Largest tip mass a plant may be built for [kg] (>= 0); tip masses outside 0..max are errors.
    pub max_kg: f64,
}

/// Structural reduction and damping.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Structure {
    /// N: number of clamped (root-fixed) wing modes in the Ritz basis (>= 1).
    pub ritz_modes: usize,
    /// zeta_s: modal damping ratio of every retained wing mode [-] (0 <= zeta_s < 1).
    pub damping_ratio: f64,
}

/// Steady lift model of the lifting strips.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum LiftModel {
    /// Weissinger (one-panel) vortex lattice: `c_l = E alpha` with the 3-D lift-effectiveness matrix.
    VortexLattice,
    /// Two-dimensional strip theory: `c_l = 2 pi alpha` on every strip.
    Strip,
}

/// Aerodynamic options.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Aero {
    /// Steady spanwise lift model.
    pub lift_model: LiftModel,
    /// b_ref: reference semichord of the reduced time s = U t / b_ref of all lags [m] (> 0).
    pub lag_semichord_m: f64,
    /// A_k of the Wagner approximation phi(s) = 1 - sum_k A_k exp(-b_k s) [-] (sum in [0, 1]).
    pub wagner_coefficients: Vec<f64>,
    /// b_k of the Wagner approximation [-] (> 0).
    pub wagner_exponents: Vec<f64>,
    /// B_k of the Kuessner approximation psi(s) = 1 - sum_k B_k exp(-m_k s) [-] (sum in [0, 1]).
    pub kussner_coefficients: Vec<f64>,
    /// m_k of the Kuessner approximation [-] (> 0).
    pub kussner_exponents: Vec<f64>,
}

/// Gust zones: a vertical gust frozen in the air, seen by each zone with its convection delay.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Gust {
    /// x_1: position of gust zone 1, where the input `w_gust` is defined [m]; in free flight this is
    /// also the alpha vane. Must lie upstream of every lifting strip.
    pub zone1_x_m: f64,
    /// Number of equal x-bins over the wing quarter-chord points (>= 1); empty bins are dropped.
    pub wing_zones: usize,
    /// Number of equal x-bins over the tail strips (>= 1 with a tail, 0 without).
    pub tail_zones: usize,
}

/// Which lifting surface a control surface sits on.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Surface {
    /// The (flexible) wing.
    Wing,
    /// The (rigid) tail.
    Tail,
}

/// A trailing-edge flap and its second-order actuator.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ControlSurface {
    /// Name: the plant input is `u_<name>` [rad], the actuator states `delta_<name>`,
    /// `delta_<name>_dot`. Lower-case letters, digits and `_`.
    pub name: String,
    /// The surface it sits on.
    pub surface: Surface,
    /// Inner span edge [m] (tail: on the projected semispan). Strips whose mid-span lies inside
    /// (y_inner, y_outer) carry the flap.
    pub y_inner_m: f64,
    /// Outer span edge [m] (> y_inner).
    pub y_outer_m: f64,
    /// E: flap chord as a fraction of the local chord [-] (0 < E < 1); thin-airfoil theory gives
    /// the lift effectiveness tau and the camber moment c_m,delta.
    pub chord_fraction: f64,
    /// eta_f: viscous effectiveness factor on both [-] (0 < eta_f <= 1).
    pub effectiveness: f64,
    /// omega_a: actuator natural frequency [rad/s] (> 0).
    pub actuator_frequency_rad_s: f64,
    /// zeta_a: actuator damping ratio [-] (> 0).
    pub actuator_damping_ratio: f64,
}

/// The fuselage group (fuselage, tail, engine, fuel, avionics) and flight-mechanics data.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Fuselage {
    /// Total aircraft mass without the tip masses [kg]; the fuselage group is what the two wings
    /// (without tip masses) leave over.
    pub total_mass_kg: f64,
    /// k_y: pitch radius of gyration of the fuselage group about its own centre of gravity [m] (> 0).
    pub pitch_radius_of_gyration_m: f64,
    /// Static margin as a fraction of `reference_chord_m` [-]: the reference point (nominal CG) is
    /// x_ref = x_np - SM c_ref. The fuselage group is placed so that the fuselage mass and the wing
    /// nodal translational masses (basis tip mass) have their centroid at x_ref; as in the
    /// reference prototype, chordwise offsets of the wing sections are not part of that placement.
    pub static_margin: f64,
    /// c_ref: reference chord for the static margin [m] (> 0).
    pub reference_chord_m: f64,
    /// C_D: aircraft drag coefficient on the wing reference area [-] (>= 0); thrust is taken as
    /// speed-independent.
    pub drag_coefficient: f64,
    /// x_s - x_ref: fuselage accelerometer (`az_fu`) position aft of the reference point [m].
    pub accelerometer_offset_m: f64,
}

/// A rigid tail (a V-tail is modelled by its horizontal projection).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Tail {
    /// Root chord [m] (> 0).
    pub root_chord_m: f64,
    /// Tip chord [m] (> 0).
    pub tip_chord_m: f64,
    /// Semispan of the horizontal projection [m] (> 0).
    pub projected_semispan_m: f64,
    /// x of the root leading edge [m].
    pub root_le_x_m: f64,
    /// Leading-edge sweep [deg] (|.| < 80).
    pub le_sweep_deg: f64,
    /// Gamma_V: dihedral [deg] (0 <= . < 90); the tail lift effectiveness is multiplied by cos Gamma_V.
    pub dihedral_deg: f64,
    /// Number of equal-width strips (>= 1).
    pub strips: usize,
    /// Height above the wing plane of the points where the wing downwash is evaluated [m].
    pub downwash_point_height_m: f64,
    /// If true, the wing downwash at the tail also follows the gust: the tail's gust angle of
    /// attack is multiplied by (1 - d eps/d alpha) (the wake of the gust-loaded wing reaches the
    /// tail with the gust itself). Needed for the free aircraft to ride a steady updraft (DC
    /// gust-to-load gain 0). `false` reproduces the numpy prototype, which omits the term.
    pub gust_downwash: bool,
}

/// A validated aircraft description, ready for the builder.
#[derive(Debug, Clone, PartialEq)]
pub struct Aircraft {
    desc: AircraftDescription,
}

impl Aircraft {
    /// Parses and validates a description. `source` names the text in error messages (a file
    /// name, or `"<embedded flexop>"`).
    pub fn from_toml_str(text: &str, source: &str) -> Result<Self, ModelError> {
        let desc: AircraftDescription = toml::from_str(text).map_err(|e| ModelError::Parse {
            origin: source.to_string(),
            message: crate::format::toml_error(text, &e),
        })?;
        Self::from_description(desc)
    }

    /// Validates an already deserialised description.
    pub fn from_description(desc: AircraftDescription) -> Result<Self, ModelError> {
        validate(&desc)?;
        Ok(Self { desc })
    }

    /// The reference FLEXOP-class demonstrator (`models/flexop.toml`, embedded in the binary).
    pub fn reference() -> Self {
        Self::from_toml_str(FLEXOP_TOML, "<embedded models/flexop.toml>")
            .expect("the embedded models/flexop.toml is valid (checked by tests)")
    }

    /// The Goland wing flutter benchmark (`models/goland.toml`, embedded in the binary).
    pub fn goland() -> Self {
        Self::from_toml_str(GOLAND_TOML, "<embedded models/goland.toml>")
            .expect("the embedded models/goland.toml is valid (checked by tests)")
    }

    /// The description.
    pub fn description(&self) -> &AircraftDescription {
        &self.desc
    }

    /// A modified copy, validated again (e.g. another airspeed or a softer wing for a study).
    pub fn modified(&self, f: impl FnOnce(&mut AircraftDescription)) -> Result<Self, ModelError> {
        let mut d = self.desc.clone();
        f(&mut d);
        Self::from_description(d)
    }

    /// Checks a tip mass against `tip_mass.max_kg`.
    pub fn check_tip_mass(&self, tip_mass_kg: f64) -> Result<(), ModelError> {
        let max = self.desc.tip_mass.max_kg;
        if !(tip_mass_kg.is_finite() && (0.0..=max).contains(&tip_mass_kg)) {
            return Err(ModelError::TipMass {
                value_kg: tip_mass_kg,
                max_kg: max,
            });
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn embedded_descriptions_are_valid() {
        let r = Aircraft::reference();
        assert_eq!(r.description().wing.y_m.len(), 18);
        assert_eq!(r.description().controls.len(), 2);
        let g = Aircraft::goland();
        assert_eq!(g.description().configuration, Configuration::ClampedWing);
    }

    fn edit(from: &str, to: &str) -> Result<Aircraft, ModelError> {
        assert!(
            FLEXOP_TOML.contains(from),
            "test edit pattern not found: {from}"
        );
        Aircraft::from_toml_str(&FLEXOP_TOML.replacen(from, to, 1), "test.toml")
    }

    #[test]
    fn older_m_s_keys_still_parse() {
        // Descriptions written before the keys were named `_mps` / `_mps2` read the same.
        let text = FLEXOP_TOML
            .replacen("airspeed_mps = 50.0", "airspeed_m_s = 50.0", 1)
            .replacen("gravity_mps2 = 9.81", "gravity_m_s2 = 9.81", 1);
        assert!(text.contains("airspeed_m_s = 50.0") && text.contains("gravity_m_s2 = 9.81"));
        let old = Aircraft::from_toml_str(&text, "old.toml").expect("the older keys parse");
        assert_eq!(old.description(), Aircraft::reference().description());
        // Both spellings at once name one field twice.
        let e = err_text(edit(
            "airspeed_mps = 50.0",
            "airspeed_mps = 50.0\nairspeed_m_s = 50.0",
        ));
        assert!(e.contains("duplicate field `airspeed_mps`"), "{e}");
    }

    fn err_text(r: Result<Aircraft, ModelError>) -> String {
        r.expect_err("expected an error").to_string()
    }

    #[test]
    fn missing_field_is_named() {
        let e = err_text(edit("drag_coefficient = 0.03\n", ""));
        assert!(
            e.contains("drag_coefficient") && e.contains("test.toml"),
            "{e}"
        );
    }

    #[test]
    fn unknown_field_is_named() {
        let e = err_text(edit(
            "ritz_modes = 6\n",
            "ritz_modes = 6\nritz_mode_count = 6\n",
        ));
        assert!(e.contains("ritz_mode_count"), "{e}");
    }

    #[test]
    fn negative_stiffness_and_mass_are_named() {
        let e = err_text(edit("ei_n_m2 = [35596.0,", "ei_n_m2 = [-35596.0,"));
        assert!(
            e.contains("wing.ei_n_m2[0]") && e.contains("positive"),
            "{e}"
        );
        let e = err_text(edit(
            "mass_per_length_kg_m = [2.7134, 2.7671,",
            "mass_per_length_kg_m = [2.7134, -2.7671,",
        ));
        assert!(e.contains("wing.mass_per_length_kg_m[1]"), "{e}");
        let e = err_text(edit(
            "lumped_mass_kg = [1.917, 0.056,",
            "lumped_mass_kg = [1.917, -0.056,",
        ));
        assert!(e.contains("wing.lumped_mass_kg[1]"), "{e}");
        let e = err_text(edit("total_mass_kg = 65.0", "total_mass_kg = -65.0"));
        assert!(e.contains("fuselage.total_mass_kg"), "{e}");
    }

    #[test]
    fn non_monotonic_stations_are_named() {
        let e = err_text(edit(
            "y_m = [0.0, 0.15, 0.4228, 0.5962,",
            "y_m = [0.0, 0.15, 0.5962, 0.4228,",
        ));
        assert!(e.contains("wing.y_m[3]") && e.contains("increasing"), "{e}");
    }

    #[test]
    fn wrong_array_length_is_named() {
        let e = err_text(edit("gj_n_m2 = [40355.0, ", "gj_n_m2 = ["));
        assert!(e.contains("wing.gj_n_m2") && e.contains("17"), "{e}");
    }

    #[test]
    fn tip_mass_range_is_checked() {
        let r = Aircraft::reference();
        assert!(r.check_tip_mass(0.0).is_ok() && r.check_tip_mass(0.9).is_ok());
        for bad in [-0.1, 0.91, f64::NAN] {
            let e = r.check_tip_mass(bad).unwrap_err().to_string();
            assert!(e.contains("tip_mass"), "{e}");
        }
        let e = err_text(edit("basis_kg = 0.30", "basis_kg = 1.5"));
        assert!(e.contains("tip_mass.basis_kg"), "{e}");
    }

    #[test]
    fn clamped_wing_refuses_fuselage_and_free_flying_needs_it() {
        let e = err_text(edit(
            "configuration = \"free_flying\"",
            "configuration = \"clamped_wing\"",
        ));
        assert!(e.contains("fuselage"), "{e}");
        let no_fus = GOLAND_TOML.replace(
            "configuration = \"clamped_wing\"",
            "configuration = \"free_flying\"",
        );
        let e = Aircraft::from_toml_str(&no_fus, "g.toml")
            .unwrap_err()
            .to_string();
        assert!(e.contains("fuselage"), "{e}");
    }

    #[test]
    fn control_surface_checks() {
        let e = err_text(edit("y_outer_m = 3.464", "y_outer_m = 2.0"));
        assert!(e.contains("controls[0].y_outer_m"), "{e}");
        let e = err_text(edit("name = \"rud\"", "name = \"ail\""));
        assert!(e.contains("controls[1].name"), "{e}");
        let e = err_text(edit("chord_fraction = 0.25", "chord_fraction = 1.25"));
        assert!(e.contains("controls[0].chord_fraction"), "{e}");
    }

    #[test]
    fn indicial_sums_are_checked() {
        let e = err_text(edit(
            "wagner_coefficients = [0.165, 0.335]",
            "wagner_coefficients = [0.765, 0.335]",
        ));
        assert!(e.contains("aero.wagner_coefficients"), "{e}");
        let e = err_text(edit(
            "kussner_exponents = [0.13, 1.0]",
            "kussner_exponents = [0.13]",
        ));
        assert!(e.contains("aero.kussner_exponents"), "{e}");
    }
}
