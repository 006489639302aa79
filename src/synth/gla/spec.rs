//! The GLA specification (`models/gla.toml`): controller structure, the four objectives' weights
//! and targets, optimiser settings, parsed with unknown fields refused and checked.

use super::GlaError;
use serde::{Deserialize, Serialize};

/// The embedded GLA specification (`models/gla.toml`).
pub const REFERENCE_GLA_TOML: &str = include_str!("../../../models/gla.toml");

/// Controller structure.
#[derive(Clone, Debug, Deserialize, Serialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct StructureSpec {
    /// Controller order.
    pub order: usize,
    /// Measured outputs fed to the controller.
    pub measurements: Vec<String>,
    /// Commands it produces.
    pub commands: Vec<String>,
    /// Order of the reduced design model.
    pub reduced_order: usize,
}

/// Objective 1.
#[derive(Clone, Debug, Deserialize, Serialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct Objective1Spec {
    /// Target closed-loop `d_gust -> WRBM` peak as a fraction of the open-loop peak.
    pub wrbm_peak_target: f64,
}

/// Objective 2.
#[derive(Clone, Debug, Deserialize, Serialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct Objective2Spec {
    /// Outputs compared with the open loop.
    pub outputs: Vec<String>,
    /// Allowed low-frequency change of each, as a fraction of its open-loop peak.
    pub fractions: Vec<f64>,
    /// Corner of the second-order Butterworth low-pass [rad/s].
    pub corner_rad_s: f64,
    /// Order of the reduced reference `W2 G_OL` (from the full-order plant), the channel's fixed
    /// part.
    pub reference_order: usize,
}

/// Objective 3.
#[derive(Clone, Debug, Deserialize, Serialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct Objective3Spec {
    /// Largest normalised controller gain below the corner.
    pub gain_max: f64,
    /// Corner above which the gain must fall [rad/s].
    pub corner_rad_s: f64,
}

/// Objective 4 (closed-loop damping).
#[derive(Clone, Debug, Deserialize, Serialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct DampingSpec {
    /// Smallest damping ratio.
    pub min_ratio: f64,
    /// Poles with natural frequency below this are constrained [rad/s].
    pub below_rad_s: f64,
    /// Poles below this are the phugoid, not constrained here [rad/s].
    pub phugoid_below_rad_s: f64,
    /// Exponent of the normalised objective (stiffness beyond the target).
    pub power: f64,
}

/// Optimiser settings.
#[derive(Clone, Debug, Deserialize, Serialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct OptimiserSpec {
    /// Random starts per design (besides the structured starts).
    pub random_starts: usize,
    /// Seed.
    pub seed: u64,
    /// BFGS iterations per start.
    pub max_iterations: usize,
    /// Wall-clock limit per design [s].
    pub time_limit_s: f64,
}

/// The whole GLA specification (`models/gla.toml`).
#[derive(Clone, Debug, Deserialize, Serialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct GlaSpec {
    /// Structure.
    pub structure: StructureSpec,
    /// Objective 1.
    pub objective1: Objective1Spec,
    /// Objective 2.
    pub objective2: Objective2Spec,
    /// Objective 3.
    pub objective3: Objective3Spec,
    /// Objective 4.
    pub damping: DampingSpec,
    /// Optimiser.
    pub optimiser: OptimiserSpec,
}

impl GlaSpec {
    /// Parses and validates TOML text.
    pub fn from_toml_str(s: &str) -> Result<Self, GlaError> {
        let spec: GlaSpec = toml::from_str(s).map_err(|e| GlaError::Spec(e.to_string()))?;
        spec.validate()?;
        Ok(spec)
    }

    /// The embedded reference specification.
    pub fn reference() -> Self {
        Self::from_toml_str(REFERENCE_GLA_TOML).expect("models/gla.toml is valid (tested)")
    }

    fn validate(&self) -> Result<(), GlaError> {
        let bad = |m: String| Err(GlaError::Spec(m));
        let pos = |x: f64| x.is_finite() && x > 0.0;
        let s = &self.structure;
        if s.measurements.is_empty() || s.commands.is_empty() {
            return bad("structure: measurements and commands must not be empty".into());
        }
        if s.reduced_order == 0 {
            return bad("structure.reduced_order must be at least 1".into());
        }
        if !(pos(self.objective1.wrbm_peak_target) && self.objective1.wrbm_peak_target < 10.0) {
            return bad(format!(
                "objective1.wrbm_peak_target must be in (0, 10), got {}",
                self.objective1.wrbm_peak_target
            ));
        }
        let o2 = &self.objective2;
        if o2.outputs.is_empty() || o2.outputs.len() != o2.fractions.len() {
            return bad(format!(
                "objective2: {} outputs but {} fractions",
                o2.outputs.len(),
                o2.fractions.len()
            ));
        }
        if let Some(f) = o2.fractions.iter().find(|f| !pos(**f)) {
            return bad(format!("objective2.fractions must be positive, got {f}"));
        }
        if o2.reference_order == 0 {
            return bad("objective2.reference_order must be at least 1".into());
        }
        if !pos(o2.corner_rad_s) {
            return bad(format!(
                "objective2.corner_rad_s must be positive, got {}",
                o2.corner_rad_s
            ));
        }
        let o3 = &self.objective3;
        if !(pos(o3.gain_max) && pos(o3.corner_rad_s)) {
            return bad("objective3.gain_max and corner_rad_s must be positive".into());
        }
        let d = &self.damping;
        let ok = (0.0..1.0).contains(&d.min_ratio)
            && pos(d.below_rad_s)
            && d.phugoid_below_rad_s.is_finite()
            && d.phugoid_below_rad_s >= 0.0
            && (1.0..=16.0).contains(&d.power);
        if !ok {
            return bad("damping: min_ratio in [0, 1), below_rad_s > 0, phugoid_below_rad_s >= 0, power in [1, 16]".into());
        }
        if !pos(self.optimiser.time_limit_s) {
            return bad("optimiser.time_limit_s must be positive".into());
        }
        Ok(())
    }
}
