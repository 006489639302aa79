//! The sweep specification: [`SweepSpec`] (every axis and the simulation timing) with its checks on
//! its own and against the airspeed, and [`SweepOverrides`], one layer of the built-in defaults <
//! scenario file < command line stack.

use super::axes::{
    ActuatorLimits, AmplitudeSpec, ControllerMode, Excitation, MassTrajectory, MAX_TIP_MASS_KG,
};
use super::environment::Environment;
use super::error::{field_err, ScenarioError};
use super::grammar::DEFAULT_RANGE_COUNT;
use super::tokens::{first_close_pair, linspace};
use crate::format::num;
use crate::gust;

/// Default gust start t_gust [s]: after the detection and switching transient (DESIGN.md §3).
pub const DEFAULT_T_GUST_S: f64 = 15.0;

/// Default integration step dt [s] (DESIGN.md §5).
pub const DEFAULT_DT_S: f64 = 0.002;

/// Settling time appended after the longest gust for the default duration [s].
pub const DEFAULT_SETTLE_S: f64 = 3.0;

/// Minimum number of integration steps across the shortest gust (2 H_min / U_inf / dt).
pub const MIN_STEPS_PER_GUST: f64 = 20.0;

/// Most integration steps of a run (`duration / dt`): the engine counts steps, the initial state
/// included, in 32 bits.
pub const MAX_STEPS: u64 = u32::MAX as u64 - 2;

// ------------------------------------------------------------------------------------------------
// The sweep specification

/// Everything that defines a sweep grid and its simulation timing.
#[derive(Clone, Debug, PartialEq)]
pub struct SweepSpec {
    /// Gust half-lengths H [m].
    pub hgust_m: Vec<f64>,
    /// Gust amplitudes.
    pub amplitudes: Vec<AmplitudeSpec>,
    /// Tip-mass trajectories.
    pub masses: Vec<MassTrajectory>,
    /// Controller modes (open loop is always run too, as the reference; see [`SweepSpec::run_modes`]).
    pub controllers: Vec<ControllerMode>,
    /// Detection excitation.
    pub excitation: Excitation,
    /// Gust start t_gust [s].
    pub t_gust_s: f64,
    /// Simulated time [s]; `None`: `t_gust + 2 H_max / U_inf + 3 s`.
    pub duration_s: Option<f64>,
    /// Integration step dt [s].
    pub dt_s: f64,
    /// Actuator limits.
    pub limits: ActuatorLimits,
    /// Sensor noise, turbulence and realisations.
    pub env: Environment,
}

impl SweepSpec {
    /// The default sweep: the paper's ten gusts H = 4..20 m, 1 m/s, every design case (`n_cases`),
    /// the given controller modes, the paper's excitation, t_gust = 15 s, dt = 2 ms, no limits.
    pub fn defaults(n_cases: usize, controllers: Vec<ControllerMode>) -> SweepSpec {
        SweepSpec {
            hgust_m: linspace(4.0, 20.0, DEFAULT_RANGE_COUNT),
            amplitudes: vec![AmplitudeSpec::Mps(1.0)],
            masses: (0..n_cases).map(MassTrajectory::Case).collect(),
            controllers,
            excitation: Excitation::default(),
            t_gust_s: DEFAULT_T_GUST_S,
            duration_s: None,
            dt_s: DEFAULT_DT_S,
            limits: ActuatorLimits::default(),
            env: Environment::default(),
        }
    }

    /// The modes every scenario is run under: `open-loop` first (the reference), then the others in
    /// the order given. Rows per scenario = `run_modes().len()`.
    pub fn run_modes(&self) -> Vec<ControllerMode> {
        let mut v = vec![ControllerMode::OpenLoop];
        v.extend(
            self.controllers
                .iter()
                .copied()
                .filter(|m| *m != ControllerMode::OpenLoop),
        );
        v
    }

    /// Number of scenarios of the whole grid ([`expand`](super::expand)), counted without
    /// expanding it (saturating).
    pub fn n_scenarios(&self) -> u128 {
        [self.masses.len(), self.amplitudes.len(), self.hgust_m.len()]
            .iter()
            .fold(self.env.n_combinations(), |n, &k| {
                n.saturating_mul(k as u128)
            })
    }

    /// Checks every field on its own (no bundle, no airspeed); the error names the field.
    pub fn validate(&self) -> Result<(), ScenarioError> {
        self.validate_hgust()?;
        self.validate_amplitudes()?;
        self.validate_masses()?;
        self.validate_controllers()?;
        self.validate_timing_fields()?;
        self.validate_limits()?;
        self.env.validate()?;
        if !self.env.is_turbulent() && self.amplitudes.contains(&AmplitudeSpec::Mps(0.0)) {
            return Err(field_err(
                "amplitudes",
                "amplitude 0 (no 1-cosine gust) is for turbulence alone: give --turbulence sigma=..",
            ));
        }
        Ok(())
    }

    /// [`SweepSpec::validate`], gust half-lengths: present, positive, finite, distinct.
    fn validate_hgust(&self) -> Result<(), ScenarioError> {
        if self.hgust_m.is_empty() {
            return Err(field_err("hgust_m", "no gust half-lengths"));
        }
        for &h in &self.hgust_m {
            if !(h.is_finite() && h > 0.0) {
                return Err(field_err(
                    "hgust_m",
                    format!("must be positive and finite, got {h} m"),
                ));
            }
        }
        if let Some(i) = first_close_pair(&self.hgust_m) {
            return Err(field_err(
                "hgust_m",
                format!("{} m appears twice", self.hgust_m[i]),
            ));
        }
        Ok(())
    }

    /// [`SweepSpec::validate`], amplitudes: present, each valid, distinct labels.
    fn validate_amplitudes(&self) -> Result<(), ScenarioError> {
        if self.amplitudes.is_empty() {
            return Err(field_err("amplitudes", "no gust amplitudes"));
        }
        let mut labels = std::collections::HashSet::new();
        for a in &self.amplitudes {
            a.check().map_err(|r| field_err("amplitudes", r))?;
            if !labels.insert(a.label()) {
                return Err(field_err(
                    "amplitudes",
                    format!("{} appears twice", a.label()),
                ));
            }
        }
        Ok(())
    }

    /// [`SweepSpec::validate`], mass trajectories: present, masses within 0..=0.9 kg, ramps with a
    /// positive duration and a start >= 0 s, distinct.
    fn validate_masses(&self) -> Result<(), ScenarioError> {
        if self.masses.is_empty() {
            return Err(field_err(
                "masses",
                "no mass trajectories (give --cases and/or --mass)",
            ));
        }
        for m in &self.masses {
            let bad_mass = |kg: f64| !(kg.is_finite() && (0.0..=MAX_TIP_MASS_KG).contains(&kg));
            match *m {
                MassTrajectory::Case(_) => {}
                MassTrajectory::Constant { tip_mass_kg } => {
                    if bad_mass(tip_mass_kg) {
                        return Err(field_err(
                            "masses",
                            format!("tip mass {tip_mass_kg} kg outside 0..=0.9 kg"),
                        ));
                    }
                }
                MassTrajectory::Ramp {
                    from_kg,
                    to_kg,
                    t_start_s,
                    duration_s,
                } => {
                    if bad_mass(from_kg) || bad_mass(to_kg) {
                        return Err(field_err(
                            "masses",
                            format!("ramp masses {from_kg}..{to_kg} kg outside 0..=0.9 kg"),
                        ));
                    }
                    if !(duration_s.is_finite() && duration_s > 0.0) {
                        return Err(field_err(
                            "masses",
                            format!("ramp duration must be positive, got {duration_s} s"),
                        ));
                    }
                    if !(t_start_s.is_finite() && t_start_s >= 0.0) {
                        return Err(field_err(
                            "masses",
                            format!("ramp start must be >= 0 s, got {t_start_s} s"),
                        ));
                    }
                }
            }
        }
        for (i, m) in self.masses.iter().enumerate() {
            if self.masses[..i].contains(m) {
                return Err(field_err(
                    "masses",
                    "the same mass trajectory appears twice",
                ));
            }
        }
        Ok(())
    }

    /// [`SweepSpec::validate`], controller modes: distinct.
    fn validate_controllers(&self) -> Result<(), ScenarioError> {
        for (i, c) in self.controllers.iter().enumerate() {
            if self.controllers[..i].contains(c) {
                return Err(field_err(
                    "controllers",
                    "the same controller mode appears twice",
                ));
            }
        }
        Ok(())
    }

    /// [`SweepSpec::validate`], timing: excitation, t_gust (after the detection step), dt and
    /// duration.
    fn validate_timing_fields(&self) -> Result<(), ScenarioError> {
        self.excitation.check("excitation")?;
        if !(self.t_gust_s.is_finite() && self.t_gust_s >= 0.0) {
            return Err(field_err(
                "t_gust_s",
                format!("must be >= 0 s, got {}", num(self.t_gust_s)),
            ));
        }
        if !self.excitation.is_none() && self.excitation.t_step_s >= self.t_gust_s {
            return Err(field_err(
                "excitation.t_step_s",
                format!(
                    "the detection step at {} s must come before the gust at t_gust_s = {} s",
                    num(self.excitation.t_step_s),
                    num(self.t_gust_s)
                ),
            ));
        }
        if !(self.dt_s.is_finite() && self.dt_s > 0.0) {
            return Err(field_err(
                "dt_s",
                format!("must be positive, got {} s", num(self.dt_s)),
            ));
        }
        if let Some(d) = self.duration_s {
            if !(d.is_finite() && d > self.t_gust_s) {
                return Err(field_err(
                    "duration_s",
                    format!(
                        "must be later than t_gust_s = {} s, got {} s",
                        num(self.t_gust_s),
                        num(d)
                    ),
                ));
            }
        }
        Ok(())
    }

    /// [`SweepSpec::validate`], actuator limits: positive and finite where set.
    fn validate_limits(&self) -> Result<(), ScenarioError> {
        if let Some(l) = self.limits.deflection_rad {
            if !(l.is_finite() && l > 0.0) {
                return Err(field_err(
                    "limits.deflection",
                    format!("must be positive, got {l} rad"),
                ));
            }
        }
        if let Some(l) = self.limits.rate_rad_s {
            if !(l.is_finite() && l > 0.0) {
                return Err(field_err(
                    "limits.rate",
                    format!("must be positive, got {l} rad/s"),
                ));
            }
        }
        Ok(())
    }

    /// Largest gust half-length [m] (0 for an empty axis).
    pub fn hgust_max_m(&self) -> f64 {
        self.hgust_m.iter().copied().fold(0.0, f64::max)
    }

    /// Simulated time [s] at `airspeed_mps` [m/s]: `duration_s`, or `t_gust + 2 H_max / U_inf + 3 s`.
    pub fn duration_for(&self, airspeed_mps: f64) -> f64 {
        self.duration_s.unwrap_or(
            self.t_gust_s
                + gust::gust_duration_s(self.hgust_max_m(), airspeed_mps)
                + DEFAULT_SETTLE_S,
        )
    }

    /// Number of integration steps: `ceil(duration / dt)` (an exact multiple is not rounded up).
    pub fn n_steps(&self, airspeed_mps: f64) -> usize {
        let r = self.duration_for(airspeed_mps) / self.dt_s;
        let n = if (r - r.round()).abs() < 1e-9 * r.max(1.0) {
            r.round()
        } else {
            r.ceil()
        };
        n as usize
    }

    /// Checks the timing against the airspeed: the longest gust must end before the simulation does,
    /// and dt must resolve the shortest gust with at least 20 steps.
    pub fn check_timing(&self, airspeed_mps: f64) -> Result<(), ScenarioError> {
        if !(airspeed_mps.is_finite() && airspeed_mps > 0.0) {
            return Err(field_err(
                "airspeed",
                format!("must be positive, got {airspeed_mps} m/s"),
            ));
        }
        let hmax = self.hgust_max_m();
        let t_end = self.t_gust_s + gust::gust_duration_s(hmax, airspeed_mps);
        let d = self.duration_for(airspeed_mps);
        if d < t_end {
            return Err(field_err(
                "duration_s",
                format!(
                    "{} s ends before the longest gust (H = {} m) has passed at {} s",
                    num(d),
                    num(hmax),
                    num(t_end)
                ),
            ));
        }
        let hmin = self.hgust_m.iter().copied().fold(f64::INFINITY, f64::min);
        let tg = gust::gust_duration_s(hmin, airspeed_mps);
        if tg / self.dt_s < MIN_STEPS_PER_GUST {
            return Err(field_err(
                "dt_s",
                format!(
                    "{} s is too coarse for the shortest gust (H = {} m lasts {} s at {} m/s): use dt <= {} s",
                    num(self.dt_s),
                    num(hmin),
                    num(tg),
                    num(airspeed_mps),
                    num(tg / MIN_STEPS_PER_GUST)
                ),
            ));
        }
        let steps = d / self.dt_s;
        if steps > MAX_STEPS as f64 {
            let needs = if steps.is_finite() {
                format!("{} steps", num(steps.ceil()))
            } else {
                "more than 1e308 steps".to_string()
            };
            return Err(field_err(
                "duration_s",
                format!(
                    "--duration / duration_s = {} s at --dt / dt_s = {} s needs {needs}; a run takes at most {MAX_STEPS}",
                    num(d),
                    num(self.dt_s),
                ),
            ));
        }
        Ok(())
    }
}

// ------------------------------------------------------------------------------------------------
// Layered settings

/// Sweep settings where every field is optional: one layer of the defaults < file < command line
/// stack. The CLI fills one from its flags with the `parse_*` functions; [`SweepFile::resolve`](super::SweepFile::resolve) fills
/// one from a file.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct SweepOverrides {
    /// Gust half-lengths H [m].
    pub hgust_m: Option<Vec<f64>>,
    /// Gust amplitudes.
    pub amplitudes: Option<Vec<AmplitudeSpec>>,
    /// Design cases (`--cases`); `None` = all.
    pub cases: Option<Vec<MassTrajectory>>,
    /// Extra mass trajectories (`--mass`), run in addition to the cases.
    pub extra_masses: Option<Vec<MassTrajectory>>,
    /// Controller modes; `None` = the bundle's defaults.
    pub controllers: Option<Vec<ControllerMode>>,
    /// Detection excitation.
    pub excitation: Option<Excitation>,
    /// Gust start [s].
    pub t_gust_s: Option<f64>,
    /// Simulated time [s].
    pub duration_s: Option<f64>,
    /// Integration step [s].
    pub dt_s: Option<f64>,
    /// Actuator deflection limit [rad].
    pub deflection_limit_rad: Option<f64>,
    /// Actuator rate limit [rad/s].
    pub rate_limit_rad_s: Option<f64>,
    /// Sensor-noise factors (`--noise`).
    pub noise_factors: Option<Vec<f64>>,
    /// Sensor-noise levels from a file (`--noise FILE`).
    pub noise_levels: Option<crate::engine::SensorNoise>,
    /// Turbulence (sigma, L) combinations.
    pub turbulence: Option<Vec<(f64, f64)>>,
    /// Realisations per noisy or turbulent scenario.
    pub seeds: Option<u32>,
}

impl SweepOverrides {
    /// Field by field: the value of `self` where set, else that of `base` (`cli.over(file)`).
    pub fn over(self, base: SweepOverrides) -> SweepOverrides {
        SweepOverrides {
            hgust_m: self.hgust_m.or(base.hgust_m),
            amplitudes: self.amplitudes.or(base.amplitudes),
            cases: self.cases.or(base.cases),
            extra_masses: self.extra_masses.or(base.extra_masses),
            controllers: self.controllers.or(base.controllers),
            excitation: self.excitation.or(base.excitation),
            t_gust_s: self.t_gust_s.or(base.t_gust_s),
            duration_s: self.duration_s.or(base.duration_s),
            dt_s: self.dt_s.or(base.dt_s),
            deflection_limit_rad: self.deflection_limit_rad.or(base.deflection_limit_rad),
            rate_limit_rad_s: self.rate_limit_rad_s.or(base.rate_limit_rad_s),
            noise_factors: self.noise_factors.or(base.noise_factors),
            noise_levels: self.noise_levels.or(base.noise_levels),
            turbulence: self.turbulence.or(base.turbulence),
            seeds: self.seeds.or(base.seeds),
        }
    }

    /// The spec: unset fields take [`SweepSpec::defaults`] for `n_cases` design cases and
    /// `default_controllers`; masses = cases (all if unset) followed by the extra masses.
    /// Call [`SweepSpec::validate`] on the result.
    pub fn build(self, n_cases: usize, default_controllers: Vec<ControllerMode>) -> SweepSpec {
        let d = SweepSpec::defaults(n_cases, default_controllers);
        let mut masses = self.cases.unwrap_or(d.masses);
        masses.extend(self.extra_masses.unwrap_or_default());
        SweepSpec {
            hgust_m: self.hgust_m.unwrap_or(d.hgust_m),
            amplitudes: self.amplitudes.unwrap_or(d.amplitudes),
            masses,
            controllers: self.controllers.unwrap_or(d.controllers),
            excitation: self.excitation.unwrap_or(d.excitation),
            t_gust_s: self.t_gust_s.unwrap_or(d.t_gust_s),
            duration_s: self.duration_s.or(d.duration_s),
            dt_s: self.dt_s.unwrap_or(d.dt_s),
            limits: ActuatorLimits {
                deflection_rad: self.deflection_limit_rad.or(d.limits.deflection_rad),
                rate_rad_s: self.rate_limit_rad_s.or(d.limits.rate_rad_s),
            },
            env: Environment {
                noise_factors: self.noise_factors.unwrap_or(d.env.noise_factors),
                noise: self.noise_levels.unwrap_or(d.env.noise),
                turbulence: self.turbulence.unwrap_or(d.env.turbulence),
                seeds: self.seeds.unwrap_or(d.env.seeds),
            },
        }
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;

    pub(crate) fn spec() -> SweepSpec {
        SweepSpec::defaults(
            3,
            vec![
                ControllerMode::OpenLoop,
                ControllerMode::Matched,
                ControllerMode::Mmac,
            ],
        )
    }

    #[test]
    fn defaults_validate_and_time() {
        let s = spec();
        s.validate().unwrap();
        assert_eq!(s.hgust_m.len(), 10);
        // t_gust + 2 H_max / U + 3 s = 15 + 40/50 + 3 = 18.8 s; 18.8 / 0.002 = 9400 steps.
        assert!((s.duration_for(50.0) - 18.8).abs() < 1e-12);
        assert_eq!(s.n_steps(50.0), 9400);
        s.check_timing(50.0).unwrap();
        assert_eq!(s.run_modes().len(), 3);
        let mut t = s.clone();
        t.controllers = vec![ControllerMode::Mmac];
        assert_eq!(
            t.run_modes(),
            vec![ControllerMode::OpenLoop, ControllerMode::Mmac]
        );
    }

    type Mutation = fn(&mut SweepSpec);

    #[test]
    fn validation_names_the_field() {
        let cases: Vec<(Mutation, &str)> = vec![
            (|s| s.hgust_m.clear(), "hgust_m"),
            (|s| s.hgust_m[0] = -1.0, "hgust_m"),
            (
                |s| s.amplitudes = vec![AmplitudeSpec::Mps(0.0)],
                "amplitudes",
            ),
            (|s| s.masses.clear(), "masses"),
            (
                |s| s.masses.push(MassTrajectory::Constant { tip_mass_kg: 2.0 }),
                "masses",
            ),
            (|s| s.masses.push(MassTrajectory::Case(0)), "masses"),
            (|s| s.controllers.push(ControllerMode::Mmac), "controllers"),
            (|s| s.dt_s = 0.0, "dt_s"),
            (|s| s.t_gust_s = f64::NAN, "t_gust_s"),
            (|s| s.duration_s = Some(10.0), "duration_s"),
            (|s| s.excitation.t_step_s = 20.0, "excitation.t_step_s"),
            (|s| s.limits.rate_rad_s = Some(-1.0), "limits.rate"),
        ];
        for (f, field) in cases {
            let mut s = spec();
            f(&mut s);
            let e = s.validate().unwrap_err().to_string();
            assert!(e.starts_with(field), "{field}: {e}");
        }
        let mut s = spec();
        s.duration_s = Some(15.5); // the 20 m gust lasts 0.8 s: ends at 15.8 s
        s.validate().unwrap();
        assert!(s
            .check_timing(50.0)
            .unwrap_err()
            .to_string()
            .starts_with("duration_s"));
        let mut s = spec();
        s.dt_s = 0.01; // the 4 m gust lasts 0.16 s: 16 steps < 20
        assert!(s
            .check_timing(50.0)
            .unwrap_err()
            .to_string()
            .starts_with("dt_s"));
    }
}
