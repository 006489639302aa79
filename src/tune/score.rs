//! How a setting is scored: per condition and noise factor the fraction of the window on the
//! true case and the switches (`Score`), the ranking and the envelope constraint (`Evaluated`).

use super::options::{Candidate, ConditionKind};

/// One condition's figures at one noise factor.
#[derive(Clone, Debug, PartialEq)]
pub struct ConditionScore {
    /// [`Condition::label`].
    pub label: String,
    /// [`Condition::kind`].
    pub kind: ConditionKind,
    /// Mean over realisations of the fraction of the detection window on the true case.
    pub mean: f64,
    /// Its minimum over realisations.
    pub min: f64,
    /// Mean number of switches of `s*` in the window.
    pub switches: f64,
}

/// The score of one candidate at one noise factor.
#[derive(Clone, Debug, PartialEq)]
pub struct Score {
    /// Noise factor.
    pub noise_factor: f64,
    /// Per condition, in the order of [`TuneOptions::conditions`].
    pub per_condition: Vec<ConditionScore>,
}

impl Score {
    fn over(&self, all: bool) -> impl Iterator<Item = &ConditionScore> {
        self.per_condition
            .iter()
            .filter(move |c| all || c.kind == ConditionKind::Design)
    }
    /// The smallest mean fraction correct over the design cases.
    pub fn min_correct(&self) -> f64 {
        self.over(false)
            .map(|c| c.mean)
            .fold(f64::INFINITY, f64::min)
    }
    /// The largest mean number of switches over the design cases.
    pub fn max_switches(&self) -> f64 {
        self.over(false).map(|c| c.switches).fold(0.0, f64::max)
    }
    /// The smallest mean fraction correct over every condition.
    pub fn min_correct_all(&self) -> f64 {
        self.over(true)
            .map(|c| c.mean)
            .fold(f64::INFINITY, f64::min)
    }
    /// The largest mean number of switches over every condition.
    pub fn max_switches_all(&self) -> f64 {
        self.over(true).map(|c| c.switches).fold(0.0, f64::max)
    }
    fn detected(&self, all: bool) -> bool {
        let (c, s) = if all {
            (self.min_correct_all(), self.max_switches_all())
        } else {
            (self.min_correct(), self.max_switches())
        };
        c >= DETECTED_FRACTION && s <= FEW_SWITCHES
    }
}

/// A candidate's scores at every noise factor and its noise-free mmac envelopes.
#[derive(Clone, Debug, PartialEq)]
pub struct Evaluated {
    /// The setting.
    pub candidate: Candidate,
    /// Scores, in the order of [`TuneOptions::noise_factors`].
    pub scores: Vec<Score>,
    /// Per condition, the largest noise-free mmac WRBM peak over [`TuneOptions::hgusts_m`] [N m];
    /// `None` where it was not needed (`tune` checks the constraint only down the ranking, until a
    /// candidate passes).
    pub envelopes_nm: Option<Vec<f64>>,
}

/// Detected: at least 95 % of the window correct on every case, at most 5 switches on average.
pub const DETECTED_FRACTION: f64 = 0.95;
/// See [`DETECTED_FRACTION`].
pub const FEW_SWITCHES: f64 = 5.0;

impl Evaluated {
    /// The largest noise factor at which every design case is detected (0 if none).
    pub fn detects_up_to(&self, factors: &[f64]) -> f64 {
        self.up_to(factors, false)
    }
    /// The largest noise factor at which every condition (design cases, intermediate masses,
    /// ramps) is detected (0 if none).
    pub fn detects_all_up_to(&self, factors: &[f64]) -> f64 {
        self.up_to(factors, true)
    }
    fn up_to(&self, factors: &[f64], all: bool) -> f64 {
        factors
            .iter()
            .zip(&self.scores)
            .filter(|(_, s)| s.detected(all))
            .map(|(f, _)| *f)
            .fold(0.0, f64::max)
    }
    /// The largest noise-free mmac envelope over every condition [N m] (NaN if not computed).
    pub fn envelope_nm(&self) -> f64 {
        self.envelopes_nm
            .as_ref()
            .map_or(f64::NAN, |v| v.iter().copied().fold(0.0, f64::max))
    }
    /// Whether every condition's envelope is at most `margin` above `own`'s (`None` if either was
    /// not computed).
    pub fn envelope_within(&self, own: &Evaluated, margin: f64) -> Option<bool> {
        let (e, o) = (self.envelopes_nm.as_ref()?, own.envelopes_nm.as_ref()?);
        Some(e.iter().zip(o).all(|(e, o)| *e <= o * (1.0 + margin)))
    }
}
