//! The axis types of a sweep (DESIGN.md §3): tip-mass trajectories, controller modes, gust
//! amplitudes, the detection excitation and actuator limits, with their labels and what they give
//! at a time or airspeed. Their list parsers are in `grammar`.

use super::error::{field_err, parse_err, ScenarioError};
use super::tokens::{fmt_num, parse_angle_value, parse_seconds};
use crate::format::num;
use crate::gust;
use crate::trajectory::{ramp_label, MassSpec};

/// Largest tip mass accepted anywhere in a sweep [kg]: the reference family's fixed Ritz basis is
/// verified up to 900 g (reference-model NOTE §3: 1.1 % WRBM FRF error at 900 g).
pub const MAX_TIP_MASS_KG: f64 = 0.9;

// ------------------------------------------------------------------------------------------------
// Mass trajectories

/// Tip-mass trajectory of one scenario: a design case of the bundle, a constant mass, or a linear
/// ramp (fuel burn).
#[derive(Clone, Debug, PartialEq)]
pub enum MassTrajectory {
    /// The bundle's design case with this 0-based index (its plant, its tip mass).
    Case(usize),
    /// A constant tip mass m_tip [kg] (e.g. between design cases), interpolated on the mass grid.
    Constant {
        /// m_tip [kg].
        tip_mass_kg: f64,
    },
    /// Linear ramp of the tip mass from `from_kg` to `to_kg` [kg], starting at `t_start_s` [s] and
    /// lasting `duration_s` [s]; constant before and after.
    Ramp {
        /// Tip mass before the ramp [kg].
        from_kg: f64,
        /// Tip mass after the ramp [kg].
        to_kg: f64,
        /// Ramp start time [s].
        t_start_s: f64,
        /// Ramp duration [s] (> 0).
        duration_s: f64,
    },
}

pub use crate::format::mass_label;

impl MassTrajectory {
    /// Label used in result files: the case label (`450g`), a constant mass (`375g`) or a ramp
    /// (`ramp:450g..150g@60s`, with `+5s` appended when it starts at 5 s). The label parses back to
    /// the same trajectory with [`parse_mass`](super::parse_mass) (constants and ramps).
    pub fn label(&self, case_labels: &[String]) -> String {
        match self {
            MassTrajectory::Case(i) => case_labels
                .get(*i)
                .cloned()
                .unwrap_or_else(|| format!("case{}", i + 1)),
            MassTrajectory::Constant { tip_mass_kg } => mass_label(*tip_mass_kg),
            MassTrajectory::Ramp {
                from_kg,
                to_kg,
                t_start_s,
                duration_s,
            } => ramp_label(*from_kg, *to_kg, *duration_s, *t_start_s),
        }
    }

    /// Tip mass m_tip(t) [kg] at time `t_s` [s]; `case_masses_kg` are the design-case tip masses.
    ///
    /// Panics if a `Case` index is out of range (a broken contract: [`SweepSpec::check_against_bundle`](super::SweepSpec::check_against_bundle)
    /// refuses such a spec).
    pub fn tip_mass_at(&self, t_s: f64, case_masses_kg: &[f64]) -> f64 {
        match self {
            MassTrajectory::Case(i) => {
                assert!(
                    *i < case_masses_kg.len(),
                    "design case {i} out of range ({} cases)",
                    case_masses_kg.len()
                );
                case_masses_kg[*i]
            }
            MassTrajectory::Constant { tip_mass_kg } => *tip_mass_kg,
            MassTrajectory::Ramp { .. } => self.mass_spec(case_masses_kg).at(t_s),
        }
    }

    /// The trajectory as the engine steps it (one formula for the engine and the result columns).
    ///
    /// Panics if a `Case` index is out of range (as [`MassTrajectory::tip_mass_at`]).
    pub fn mass_spec(&self, case_masses_kg: &[f64]) -> MassSpec {
        match self {
            MassTrajectory::Case(i) => MassSpec::constant(case_masses_kg[*i]),
            MassTrajectory::Constant { tip_mass_kg } => MassSpec::constant(*tip_mass_kg),
            MassTrajectory::Ramp {
                from_kg,
                to_kg,
                t_start_s,
                duration_s,
            } => MassSpec {
                from_kg: *from_kg,
                to_kg: *to_kg,
                t_start_s: *t_start_s,
                duration_s: *duration_s,
            },
        }
    }

    /// True if the tip mass changes with time.
    pub fn is_varying(&self) -> bool {
        matches!(self, MassTrajectory::Ramp { from_kg, to_kg, .. } if from_kg != to_kg)
    }

    /// Smallest and largest tip mass reached [kg].
    pub fn mass_bounds(&self, case_masses_kg: &[f64]) -> (f64, f64) {
        match self {
            MassTrajectory::Ramp { from_kg, to_kg, .. } => {
                (from_kg.min(*to_kg), from_kg.max(*to_kg))
            }
            other => {
                let m = other.tip_mass_at(0.0, case_masses_kg);
                (m, m)
            }
        }
    }
}

pub use crate::trajectory::nearest_case;

// ------------------------------------------------------------------------------------------------
// Controller modes

/// How the gust load alleviation command is formed in one run (DESIGN.md §3).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum ControllerMode {
    /// No GLA: the open-loop reference.
    OpenLoop,
    /// The true case's controller, no switching (nearest design case for intermediate masses).
    Matched,
    /// Model detection + switching between all controllers (Eq. 16-22).
    Mmac,
    /// One controller (0-based design case index) whatever the mass.
    Fixed(usize),
    /// The bundle's robust controller (designed over all cases at once) whatever the mass.
    Robust,
}

impl ControllerMode {
    /// Label in result files: `open-loop`, `matched`, `mmac`, `fixed:<case label>`.
    pub fn label(&self, case_labels: &[String]) -> String {
        match self {
            ControllerMode::OpenLoop => "open-loop".to_string(),
            ControllerMode::Matched => "matched".to_string(),
            ControllerMode::Mmac => "mmac".to_string(),
            ControllerMode::Robust => "robust".to_string(),
            ControllerMode::Fixed(i) => {
                format!(
                    "fixed:{}",
                    case_labels
                        .get(*i)
                        .cloned()
                        .unwrap_or_else(|| format!("{}", i + 1))
                )
            }
        }
    }

    /// True for modes that need GLA controllers.
    pub fn needs_controllers(&self) -> bool {
        !matches!(self, ControllerMode::OpenLoop)
    }

    /// True for modes that need model detection filters.
    pub fn needs_mdfs(&self) -> bool {
        matches!(self, ControllerMode::Mmac)
    }
}

// ------------------------------------------------------------------------------------------------
// Amplitudes, excitation, limits

/// Largest gust velocity accepted (an amplitude, a CS-25 reference velocity, a turbulence
/// intensity) [m/s]: three times the speed of sound, far beyond any gust, and small enough that
/// the peaks and rms of a linear model stay finite.
pub const MAX_GUST_MPS: f64 = 1000.0;

/// Peak gust velocity U_gust,max of a scenario, possibly depending on H and the airspeed.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum AmplitudeSpec {
    /// A fixed amplitude [m/s].
    Mps(f64),
    /// A fraction of the true airspeed U_inf [-] (e.g. 0.02 = 2 % of U_inf).
    FractionOfAirspeed(f64),
    /// The CS-25.341 design gust velocity `U_ds = U_ref F_g (H/107)^(1/6)` (see [`gust::cs25_design_gust_mps`]).
    Cs25 {
        /// U_ref, reference gust velocity [m/s].
        u_ref_mps: f64,
        /// F_g, flight profile alleviation factor [-].
        f_g: f64,
    },
}

impl AmplitudeSpec {
    /// The amplitude [m/s] for gust half-length `hgust_m` [m] at `airspeed_mps` [m/s].
    pub fn resolve_mps(&self, hgust_m: f64, airspeed_mps: f64) -> f64 {
        match *self {
            AmplitudeSpec::Mps(u) => u,
            AmplitudeSpec::FractionOfAirspeed(f) => f * airspeed_mps,
            AmplitudeSpec::Cs25 { u_ref_mps, f_g } => {
                gust::cs25_design_gust_mps(hgust_m, u_ref_mps, f_g)
            }
        }
    }

    /// Label in the `--amplitude` grammar: `1.5` (m/s), `2%U`, `cs25:17.07:1`; parses back unchanged.
    pub fn label(&self) -> String {
        match *self {
            AmplitudeSpec::Mps(u) => fmt_num(u),
            AmplitudeSpec::FractionOfAirspeed(f) => format!("{}%U", fmt_num(f * 100.0)),
            AmplitudeSpec::Cs25 { u_ref_mps, f_g } => {
                format!("cs25:{}:{}", fmt_num(u_ref_mps), fmt_num(f_g))
            }
        }
    }

    pub(super) fn check(&self) -> Result<(), String> {
        match *self {
            AmplitudeSpec::Mps(u) if !(u.is_finite() && u >= 0.0) => Err(format!(
                "amplitude must be positive (or 0 for turbulence alone), got {} m/s",
                num(u)
            )),
            AmplitudeSpec::Mps(u) if u > MAX_GUST_MPS => Err(format!(
                "amplitude must be at most {MAX_GUST_MPS} m/s, got {} m/s",
                num(u)
            )),
            AmplitudeSpec::FractionOfAirspeed(f) if !(f.is_finite() && f > 0.0 && f <= 1.0) => {
                Err(format!(
                    "fraction of airspeed must be in (0, 100]%, got {}%",
                    f * 100.0
                ))
            }
            AmplitudeSpec::Cs25 { u_ref_mps, .. }
                if !(u_ref_mps.is_finite() && u_ref_mps > 0.0) =>
            {
                Err(format!(
                    "cs25 U_ref must be positive, got {} m/s",
                    num(u_ref_mps)
                ))
            }
            AmplitudeSpec::Cs25 { u_ref_mps, .. } if u_ref_mps > MAX_GUST_MPS => Err(format!(
                "cs25 U_ref must be at most {MAX_GUST_MPS} m/s, got {} m/s",
                num(u_ref_mps)
            )),
            AmplitudeSpec::Cs25 { f_g, .. } if !(f_g.is_finite() && f_g > 0.0 && f_g <= 1.0) => {
                Err(format!("cs25 F_g must be in (0, 1], got {f_g}"))
            }
            _ => Ok(()),
        }
    }
}

/// Detection excitation: a step of `u_ail_step_rad` [rad] on the aileron command at `t_step_s` [s]
/// (the paper: 1 deg at 1 s, so the MDFs see the plant before the gust), or, with a square-wave
/// period, the persistent excitation +-`u_ail_step_rad` (+ first, sign change every half period)
/// from `t_step_s` on, which keeps the plant excited for detecting later mass changes.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Excitation {
    /// Step height (or square-wave amplitude) on `u_ail` [rad]; 0 for no excitation.
    pub u_ail_step_rad: f64,
    /// Step time (square-wave start) [s].
    pub t_step_s: f64,
    /// 0: a step. T > 0: the square wave of period T [s].
    pub square_period_s: f64,
}

impl Default for Excitation {
    /// The paper's 1 deg (0.017453 rad) `u_ail` step at 1 s (paper §III, simulation set-up).
    fn default() -> Self {
        Excitation {
            u_ail_step_rad: 1f64.to_radians(),
            t_step_s: 1.0,
            square_period_s: 0.0,
        }
    }
}

impl Excitation {
    /// No excitation.
    pub fn none() -> Self {
        Excitation {
            u_ail_step_rad: 0.0,
            t_step_s: 0.0,
            square_period_s: 0.0,
        }
    }

    /// True when there is no step.
    pub fn is_none(&self) -> bool {
        self.u_ail_step_rad == 0.0
    }

    /// Excitation added to `u_ail` at time `t_s` [s] [rad] (of a step; the engine steps the square
    /// wave on whole steps, `engine::batch::RunParams::excitation_at`).
    pub fn u_ail_at(&self, t_s: f64) -> f64 {
        if !self.is_none() && t_s >= self.t_step_s {
            self.u_ail_step_rad
        } else {
            0.0
        }
    }

    /// Parses `none`, `<x>deg@<t>s` or `<x>rad@<t>s` (a step, e.g. `1deg@1s`, the default), or
    /// `<x>deg@<t>s/<T>s` (the square wave +-x of period T from t on, e.g. `1deg@1s/4s`).
    pub fn parse(s: &str) -> Result<Excitation, ScenarioError> {
        let what = "--excitation";
        let t = s.trim();
        if t.eq_ignore_ascii_case("none") {
            return Ok(Excitation::none());
        }
        let (a, at) = t.split_once('@').ok_or_else(|| {
            parse_err(
                what,
                s,
                "write none, <step>deg@<time>s such as 1deg@1s, or <amplitude>deg@<time>s/<period>s",
            )
        })?;
        let (at, period) = match at.split_once('/') {
            Some((at, p)) => (at, parse_seconds(p).map_err(|r| parse_err(what, s, r))?),
            None => (at, 0.0),
        };
        let u = parse_angle_value(a).map_err(|r| parse_err(what, s, r))?;
        let ts = parse_seconds(at).map_err(|r| parse_err(what, s, r))?;
        let e = Excitation {
            u_ail_step_rad: u,
            t_step_s: ts,
            square_period_s: period,
        };
        e.check("excitation")
            .map_err(|e| parse_err(what, s, e.to_string()))?;
        Ok(e)
    }

    /// Label such as `1deg@1s` or `none`.
    pub fn label(&self) -> String {
        if self.is_none() {
            "none".to_string()
        } else {
            let mut l = format!(
                "{}deg@{}s",
                fmt_num(self.u_ail_step_rad.to_degrees()),
                fmt_num(self.t_step_s)
            );
            if self.square_period_s > 0.0 {
                l.push_str(&format!("/{}s", fmt_num(self.square_period_s)));
            }
            l
        }
    }

    pub(super) fn check(&self, field: &str) -> Result<(), ScenarioError> {
        if !self.u_ail_step_rad.is_finite() || self.u_ail_step_rad.abs() > 30f64.to_radians() {
            return Err(field_err(
                &format!("{field}.u_ail_step"),
                format!(
                    "step must be finite and at most 30 deg, got {} rad",
                    self.u_ail_step_rad
                ),
            ));
        }
        if !(self.t_step_s.is_finite() && self.t_step_s >= 0.0) {
            return Err(field_err(
                &format!("{field}.t_step_s"),
                format!("must be >= 0 s, got {}", self.t_step_s),
            ));
        }
        if !(self.square_period_s.is_finite() && self.square_period_s >= 0.0) {
            return Err(field_err(
                &format!("{field}.square_period_s"),
                format!(
                    "must be 0 (a step) or a period > 0 s, got {}",
                    self.square_period_s
                ),
            ));
        }
        Ok(())
    }
}

/// Actuator deflection and rate limits on both commands (off by default).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct ActuatorLimits {
    /// |u| limit [rad], `None` = unlimited.
    pub deflection_rad: Option<f64>,
    /// |du/dt| limit [rad/s], `None` = unlimited.
    pub rate_rad_s: Option<f64>,
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Linear ramp: 450 g -> 150 g over 60 s from 5 s is 300 g at 35 s (midpoint), constant outside.
    #[test]
    fn ramp_tip_mass() {
        let r = MassTrajectory::Ramp {
            from_kg: 0.45,
            to_kg: 0.15,
            t_start_s: 5.0,
            duration_s: 60.0,
        };
        assert_eq!(r.tip_mass_at(0.0, &[]), 0.45);
        assert!((r.tip_mass_at(35.0, &[]) - 0.30).abs() < 1e-15);
        assert!((r.tip_mass_at(20.0, &[]) - 0.375).abs() < 1e-15);
        assert_eq!(r.tip_mass_at(100.0, &[]), 0.15);
        assert!(r.is_varying());
        assert_eq!(
            MassTrajectory::Case(2).tip_mass_at(3.0, &[0.45, 0.3, 0.15]),
            0.15
        );
        assert_eq!(r.mass_bounds(&[]), (0.15, 0.45));
        assert_eq!(nearest_case(0.375, &[0.45, 0.3, 0.15]), 0); // tie 0.075/0.075: first
        assert_eq!(nearest_case(0.2, &[0.45, 0.3, 0.15]), 2);
    }
}
