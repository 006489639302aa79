//! Scenario files (`scenarios/*.toml`): the file layout, hand-written serde for list fields written
//! in the command-line grammar, TOML parsing with line and column in errors, and resolution into a
//! [`SweepOverrides`] layer.

use super::axes::Excitation;
use super::error::{field_err, ScenarioError};
use super::grammar::{
    parse_amplitudes_as, parse_cases_as, parse_controllers_as, parse_mass_as, parse_range,
};
use super::spec::SweepOverrides;
use serde::de::{self, Deserializer, SeqAccess, Visitor};
use serde::Deserialize;
use std::fmt;
use std::path::{Path, PathBuf};

/// A list value of a scenario file in the command-line grammar: a string (`"4..20"`, `"all"`), a
/// number, or an array of strings and numbers (joined with commas).
#[derive(Clone, Debug, PartialEq)]
pub struct ListText(pub String);

struct ListItem(String);

impl<'de> Deserialize<'de> for ListItem {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        struct V;
        impl Visitor<'_> for V {
            type Value = ListItem;
            fn expecting(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
                f.write_str("a string or a number")
            }
            fn visit_str<E: de::Error>(self, v: &str) -> Result<ListItem, E> {
                Ok(ListItem(v.to_string()))
            }
            fn visit_i64<E: de::Error>(self, v: i64) -> Result<ListItem, E> {
                Ok(ListItem(v.to_string()))
            }
            fn visit_u64<E: de::Error>(self, v: u64) -> Result<ListItem, E> {
                Ok(ListItem(v.to_string()))
            }
            fn visit_f64<E: de::Error>(self, v: f64) -> Result<ListItem, E> {
                Ok(ListItem(v.to_string()))
            }
        }
        d.deserialize_any(V)
    }
}

impl<'de> Deserialize<'de> for ListText {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        struct V;
        impl<'de> Visitor<'de> for V {
            type Value = ListText;
            fn expecting(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
                f.write_str(
                    "a string such as \"4..20\", a number, or an array of strings and numbers",
                )
            }
            fn visit_str<E: de::Error>(self, v: &str) -> Result<ListText, E> {
                Ok(ListText(v.to_string()))
            }
            fn visit_i64<E: de::Error>(self, v: i64) -> Result<ListText, E> {
                Ok(ListText(v.to_string()))
            }
            fn visit_u64<E: de::Error>(self, v: u64) -> Result<ListText, E> {
                Ok(ListText(v.to_string()))
            }
            fn visit_f64<E: de::Error>(self, v: f64) -> Result<ListText, E> {
                Ok(ListText(v.to_string()))
            }
            fn visit_seq<A: SeqAccess<'de>>(self, mut seq: A) -> Result<ListText, A::Error> {
                let mut items = Vec::new();
                while let Some(ListItem(s)) = seq.next_element()? {
                    items.push(s);
                }
                Ok(ListText(items.join(",")))
            }
        }
        d.deserialize_any(V)
    }
}

/// The `[excitation]` table of a scenario file.
#[derive(Clone, Debug, Default, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct ExcitationFile {
    /// Step on `u_ail` [deg]; 0 = no excitation.
    pub u_ail_step_deg: Option<f64>,
    /// Step time [s].
    pub t_step_s: Option<f64>,
    /// Square-wave period [s]: the excitation becomes the persistent square wave
    /// +-`u_ail_step_deg` (absent or 0: a step).
    pub square_period_s: Option<f64>,
}

/// The `[limits]` table of a scenario file.
#[derive(Clone, Debug, Default, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct LimitsFile {
    /// Actuator deflection limit [deg].
    pub deflection_deg: Option<f64>,
    /// Actuator rate limit [deg/s].
    pub rate_deg_s: Option<f64>,
}

/// A scenario file (`scenarios/*.toml`) as written: every field optional, list fields in the
/// command-line grammar. Unknown fields are errors.
#[derive(Clone, Debug, Default, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct SweepFile {
    /// Free text describing the sweep.
    pub description: Option<String>,
    /// Gust half-lengths H [m] (RANGE).
    pub hgust_m: Option<ListText>,
    /// Gust amplitudes (numbers in m/s, `"2%U"`, `"cs25:17.07:1"`).
    pub amplitude: Option<ListText>,
    /// Design cases (`"all"`, `"none"`, `[1, 2]`, `["450g"]`).
    pub cases: Option<ListText>,
    /// Extra mass trajectories (`["375g", "ramp:450g..150g@60s"]`).
    pub mass: Option<ListText>,
    /// Controller modes (`["open-loop", "matched", "mmac", "fixed:1"]`).
    pub controller: Option<ListText>,
    /// Gust start [s].
    pub t_gust_s: Option<f64>,
    /// Simulated time [s].
    pub duration_s: Option<f64>,
    /// Integration step [s].
    pub dt_s: Option<f64>,
    /// Detection excitation.
    pub excitation: Option<ExcitationFile>,
    /// Actuator limits.
    pub limits: Option<LimitsFile>,
    /// Sensor noise (`"typical"`, `"0.1x"`, a level file relative to this file; a list as an axis).
    pub noise: Option<ListText>,
    /// Turbulence (`"sigma=1.5,L=762"`).
    pub turbulence: Option<String>,
    /// Realisations per noisy or turbulent scenario.
    pub seeds: Option<u32>,
    /// Where the file was read from (not a field of the file).
    #[serde(skip)]
    pub path: PathBuf,
}

impl SweepFile {
    /// Parses the TOML text of a scenario file; `path` is used in error messages.
    pub fn from_toml_str(text: &str, path: &Path) -> Result<SweepFile, ScenarioError> {
        let mut f: SweepFile = toml::from_str(text).map_err(|e| ScenarioError::File {
            path: path.to_path_buf(),
            message: crate::format::toml_error(text, &e),
        })?;
        f.path = path.to_path_buf();
        Ok(f)
    }

    /// Turns the file's text fields into typed settings; `case_labels` are the bundle's design cases
    /// (for `cases` and `fixed:<case>`). Errors name the file and the field.
    pub fn resolve(&self, case_labels: &[String]) -> Result<SweepOverrides, ScenarioError> {
        let in_file = |e: ScenarioError| ScenarioError::File {
            path: self.path.clone(),
            message: e.to_string(),
        };
        let f = |what: &str, v: Option<f64>| -> Result<Option<f64>, ScenarioError> {
            match v {
                Some(x) if !x.is_finite() => {
                    Err(field_err(what, format!("must be finite, got {x}")))
                }
                other => Ok(other),
            }
        };
        let mut o = SweepOverrides {
            hgust_m: self
                .hgust_m
                .as_ref()
                .map(|t| parse_range(&t.0, "hgust_m"))
                .transpose()
                .map_err(in_file)?,
            amplitudes: self
                .amplitude
                .as_ref()
                .map(|t| parse_amplitudes_as(&t.0, "amplitude"))
                .transpose()
                .map_err(in_file)?,
            cases: self
                .cases
                .as_ref()
                .map(|t| parse_cases_as(&t.0, case_labels, "cases"))
                .transpose()
                .map_err(in_file)?,
            extra_masses: self
                .mass
                .as_ref()
                .map(|t| parse_mass_as(&t.0, "mass"))
                .transpose()
                .map_err(in_file)?,
            controllers: self
                .controller
                .as_ref()
                .map(|t| parse_controllers_as(&t.0, case_labels, "controller"))
                .transpose()
                .map_err(in_file)?,
            t_gust_s: f("t_gust_s", self.t_gust_s).map_err(in_file)?,
            duration_s: f("duration_s", self.duration_s).map_err(in_file)?,
            dt_s: f("dt_s", self.dt_s).map_err(in_file)?,
            ..Default::default()
        };
        if let Some(e) = &self.excitation {
            let d = Excitation::default();
            let ex = Excitation {
                u_ail_step_rad: e.u_ail_step_deg.map_or(d.u_ail_step_rad, f64::to_radians),
                t_step_s: e.t_step_s.unwrap_or(d.t_step_s),
                square_period_s: e.square_period_s.unwrap_or(0.0),
            };
            ex.check("excitation").map_err(in_file)?;
            o.excitation = Some(ex);
        }
        if let Some(n) = &self.noise {
            // A level file is relative to the scenario file.
            let dir = self.path.parent().unwrap_or(Path::new(""));
            let (f, levels) = super::parse_noise_in(&n.0, "noise", dir).map_err(in_file)?;
            o.noise_factors = Some(f);
            o.noise_levels = levels;
        }
        if let Some(t) = &self.turbulence {
            o.turbulence = Some(super::parse_turbulence(t, "turbulence").map_err(in_file)?);
        }
        if let Some(n) = self.seeds {
            if n == 0 {
                return Err(in_file(field_err("seeds", "must be at least 1")));
            }
            o.seeds = Some(n);
        }
        if let Some(l) = &self.limits {
            o.deflection_limit_rad = l.deflection_deg.map(f64::to_radians);
            o.rate_limit_rad_s = l.rate_deg_s.map(f64::to_radians);
        }
        Ok(o)
    }
}

/// Reads and parses a scenario file (`--scenario FILE`); errors name the file and line.
pub fn load_scenario_file(path: &Path) -> Result<SweepFile, ScenarioError> {
    let text = std::fs::read_to_string(path).map_err(|source| ScenarioError::Read {
        path: path.to_path_buf(),
        source,
    })?;
    SweepFile::from_toml_str(&text, path)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scenario::axes::{AmplitudeSpec, ControllerMode, MassTrajectory};
    use crate::scenario::grammar::tests::labels;

    #[test]
    fn file_fields_layer_under_the_cli() {
        let text = r#"
            hgust_m = "4..20:5"
            amplitude = [1, "2%U"]
            cases = [1, "150g"]
            mass = ["375g"]
            controller = "open-loop,fixed:2"
            t_gust_s = 10
            dt_s = 0.001
            [excitation]
            u_ail_step_deg = 2.0
            [limits]
            deflection_deg = 20
        "#;
        let f = SweepFile::from_toml_str(text, Path::new("t.toml")).unwrap();
        let file = f.resolve(&labels()).unwrap();
        let cli = SweepOverrides {
            hgust_m: Some(vec![8.0]),
            dt_s: Some(0.002),
            ..Default::default()
        };
        let s = cli.over(file).build(3, vec![ControllerMode::OpenLoop]);
        s.validate().unwrap();
        assert_eq!(s.hgust_m, vec![8.0]);
        assert_eq!(s.dt_s, 0.002);
        assert_eq!(s.t_gust_s, 10.0);
        assert_eq!(
            s.amplitudes,
            vec![
                AmplitudeSpec::Mps(1.0),
                AmplitudeSpec::FractionOfAirspeed(0.02)
            ]
        );
        assert_eq!(
            s.masses,
            vec![
                MassTrajectory::Case(0),
                MassTrajectory::Case(2),
                MassTrajectory::Constant { tip_mass_kg: 0.375 }
            ]
        );
        assert_eq!(
            s.controllers,
            vec![ControllerMode::OpenLoop, ControllerMode::Fixed(1)]
        );
        assert_eq!(
            s.excitation,
            Excitation {
                u_ail_step_rad: 2f64.to_radians(),
                t_step_s: 1.0,
                square_period_s: 0.0
            }
        );
        assert_eq!(s.limits.deflection_rad, Some(20f64.to_radians()));
        assert_eq!(s.limits.rate_rad_s, None);
    }

    #[test]
    fn bad_files_name_the_file_line_and_field() {
        let p = Path::new("bad.toml");
        let e = SweepFile::from_toml_str("hgst_m = \"4..20\"\n", p)
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("bad.toml") && e.contains("line 1") && e.contains("hgst_m"),
            "{e}"
        );
        let e = SweepFile::from_toml_str("dt_s = \"fast\"\n", p)
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("bad.toml") && e.contains("dt_s") || e.contains("line 1"),
            "{e}"
        );
        let e = SweepFile::from_toml_str("[excitation]\nstep = 1\n", p)
            .unwrap_err()
            .to_string();
        assert!(e.contains("line 2") && e.contains("step"), "{e}");
        // A negative square-wave period names its field.
        let e = SweepFile::from_toml_str("[excitation]\nsquare_period_s = -4\n", p)
            .unwrap()
            .resolve(&labels())
            .unwrap_err()
            .to_string();
        assert!(e.contains("square_period_s"), "{e}");
        let ok = SweepFile::from_toml_str("[excitation]\nsquare_period_s = 4\n", p)
            .unwrap()
            .resolve(&labels())
            .unwrap();
        assert_eq!(ok.excitation.map(|x| x.square_period_s), Some(4.0));
        let e = SweepFile::from_toml_str("hgust_m = \"20..4\"\n", p)
            .unwrap()
            .resolve(&labels())
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("bad.toml") && e.contains("hgust_m") && e.contains("reversed"),
            "{e}"
        );
        let e = SweepFile::from_toml_str("cases = [7]\n", p)
            .unwrap()
            .resolve(&labels())
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("bad.toml") && e.contains("cases") && e.contains("unknown case '7'"),
            "{e}"
        );
        let e = SweepFile::from_toml_str("hgust_m = 4..20\n", p)
            .unwrap_err()
            .to_string();
        assert!(e.contains("bad.toml") && e.contains("line 1"), "{e}");
        let e = load_scenario_file(Path::new("/nonexistent/x.toml"))
            .unwrap_err()
            .to_string();
        assert!(e.contains("/nonexistent/x.toml"), "{e}");
    }
}
