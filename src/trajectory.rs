//! The tip-mass trajectory of a run, in one place: the trajectory type the engine steps
//! (`MassSpec`, constant or linear ramp), its one interpolation formula (used by the engine and by
//! the `tip_mass_at_gust_kg` column alike), its label, the mass-grid interval and weight of the
//! interpolated plant (NOTE.md §3: P(m) = (1 - θ) P_i + θ P_i+1), and the design case nearest a
//! mass (the `matched` controller, the detection metrics).

use crate::format::{fmt_num, mass_label};

/// Tip-mass trajectory of a run.
#[derive(Copy, Clone, Debug, PartialEq)]
pub struct MassSpec {
    /// Tip mass at the start (or constant) [kg].
    pub from_kg: f64,
    /// Tip mass at the end of the ramp [kg] (= from_kg for a constant mass).
    pub to_kg: f64,
    /// Ramp start [s].
    pub t_start_s: f64,
    /// Ramp duration [s] (0 for constant).
    pub duration_s: f64,
}

impl MassSpec {
    /// A constant tip mass [kg].
    pub fn constant(kg: f64) -> Self {
        Self {
            from_kg: kg,
            to_kg: kg,
            t_start_s: 0.0,
            duration_s: 0.0,
        }
    }
    /// Tip mass at time t [s].
    pub fn at(&self, t_s: f64) -> f64 {
        if self.duration_s <= 0.0 {
            return self.from_kg;
        }
        let s = ((t_s - self.t_start_s) / self.duration_s).clamp(0.0, 1.0);
        // (1 - s) m0 + s m1 is exactly m0 at s = 0 and m1 at s = 1 (m0 + (m1 - m0) s, used by the
        // engine before issue 12, ended a 450 -> 150 g ramp at 0.14999999999999997 kg).
        (1.0 - s) * self.from_kg + s * self.to_kg
    }

    /// Label in the scenario grammar's format: `375g` for a constant mass, `ramp:450g..150g@60s`
    /// (with `+5s` when the ramp starts at 5 s) for a ramp; parses back with
    /// `scenario::parse_mass`.
    pub fn label(&self) -> String {
        if self.duration_s > 0.0 && self.from_kg != self.to_kg {
            ramp_label(self.from_kg, self.to_kg, self.duration_s, self.t_start_s)
        } else {
            mass_label(self.from_kg)
        }
    }
}

/// The label of a linear tip-mass ramp: `ramp:450g..150g@60s`, with `+5s` appended when it starts
/// at 5 s (the scenario grammar's form; one writer for `MassSpec` and the scenario axis).
pub fn ramp_label(from_kg: f64, to_kg: f64, duration_s: f64, t_start_s: f64) -> String {
    let mut s = format!(
        "ramp:{}..{}@{}s",
        mass_label(from_kg),
        mass_label(to_kg),
        fmt_num(duration_s)
    );
    if t_start_s != 0.0 {
        s.push_str(&format!("+{}s", fmt_num(t_start_s)));
    }
    s
}

/// Grid interval and weight for a tip mass: plant = (1 - theta) P[i] + theta P[i + 1].
pub fn grid_weight(grid_kg: &[f64], m: f64) -> (usize, usize, f64) {
    let n = grid_kg.len();
    if n == 1 || m <= grid_kg[0] {
        return (0, 0, 0.0);
    }
    if m >= grid_kg[n - 1] {
        return (n - 1, n - 1, 0.0);
    }
    let mut i = 0;
    while i + 2 < n && m >= grid_kg[i + 1] {
        i += 1;
    }
    let theta = (m - grid_kg[i]) / (grid_kg[i + 1] - grid_kg[i]);
    if theta == 0.0 {
        (i, i, 0.0)
    } else {
        (i, i + 1, theta)
    }
}

/// Index of the design case whose tip mass is nearest to `mass_kg` (the first on a tie); used for the
/// `matched` controller of intermediate masses. Panics on an empty list.
pub fn nearest_case(mass_kg: f64, case_masses_kg: &[f64]) -> usize {
    assert!(!case_masses_kg.is_empty(), "nearest_case: no design cases");
    let mut best = 0;
    for (i, m) in case_masses_kg.iter().enumerate() {
        if (m - mass_kg).abs() < (case_masses_kg[best] - mass_kg).abs() {
            best = i;
        }
    }
    best
}
