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

/// The relative load objective `||W_R G_CL||inf` on `d_gust -> WRBM`: at every frequency the
/// closed-loop response at most `ratio` times the open loop's, softened by a floor where the open
/// loop is small: `|W_R(jw)|^-2 = |G_OL(jw)|^2 + floor_low^2 + floor_high^2 |HP(jw)|^2`, `HP` a
/// second-order Butterworth high-pass with corner `floor_corner_rad_s`. `W_R` is the stable,
/// minimum-phase inverse spectral factor of that density (one Riccati equation), built per case
/// from its own full-order open loop.
#[derive(Clone, Debug, Deserialize, Serialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct RelativeSpec {
    /// Largest allowed `|G_CL| / |G_OL|` (1 = never more load than open loop).
    pub ratio: f64,
    /// Floor at low frequency, as a fraction of the scaling case's open-loop WRBM peak.
    pub floor_low: f64,
    /// Floor above the corner, as a fraction of the same peak.
    pub floor_high: f64,
    /// Corner of the high-pass that raises the floor [rad/s].
    pub floor_corner_rad_s: f64,
    /// Order of the balanced truncation of `G_OL` the weight is built from.
    pub model_order: usize,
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
    /// The relative load objective (absent: not designed for).
    #[serde(default)]
    pub relative: Option<RelativeSpec>,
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
        let spec: GlaSpec =
            toml::from_str(s).map_err(|e| GlaError::Spec(crate::format::toml_error(s, &e)))?;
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
        if let Some(r) = &self.relative {
            if !(pos(r.ratio) && r.ratio < 10.0) {
                return bad(format!(
                    "relative.ratio must be in (0, 10), got {}",
                    r.ratio
                ));
            }
            if !(pos(r.floor_low) && pos(r.floor_high) && pos(r.floor_corner_rad_s)) {
                return bad(format!(
                    "relative.floor_low, floor_high and floor_corner_rad_s must be positive, got {}, {}, {}",
                    r.floor_low, r.floor_high, r.floor_corner_rad_s
                ));
            }
            if r.model_order == 0 {
                return bad("relative.model_order must be at least 1".into());
            }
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
        // A week at most: beyond it the limit means nothing, and the conversion to a Duration
        // would overflow near 1.8e19 s.
        if !(pos(self.optimiser.time_limit_s) && self.optimiser.time_limit_s <= 604_800.0) {
            return bad(format!(
                "optimiser.time_limit_s must be positive and at most 604800 s (a week), got {}",
                self.optimiser.time_limit_s
            ));
        }
        Ok(())
    }
}
