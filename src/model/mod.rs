//! The reference plant family: a FLEXOP-class flexible demonstrator (or any wing described the
//! same way) as continuous-time state-space models with named signals, for any wing-tip mass.
//!
//! Design: `reference-model/NOTE.md` §1-§3 (symmetric half aircraft, beam FE with global rotations,
//! fixed Ritz basis of clamped modes, strip aerodynamics with a Weissinger vortex-lattice
//! correction, Wagner lags in Roger form, Kuessner lags per gust zone, Padé(2) gust-zone cascade,
//! second-order actuators, WRBM by force summation).
//!
//! ```text
//!  models/*.toml ──► Aircraft (validated description)
//!                      │
//!                      ├─► build_plant(ac, m_tip)  ──► Plant { system: StateSpace<Continuous>, info }
//!                      ├─► plant_family(ac, &[m])  ──► one state basis for every tip mass
//!                      ├─► model_summary(ac, m)    ──► ModelSummary (poles, WRBM FRF peak, 1-cos peaks)
//!                      ├─► bode_table(&sys, &w)    ──► BodeTable (every input-output pair)
//!                      └─► flutter_sweep(ac, opts) ──► FlutterResult (V-g branches, flutter point)
//! ```
//!
//! Numerical modules take and return values: reading files is the caller's business
//! ([`Aircraft::from_toml_str`] takes the text).

mod aero;
mod analysis;
mod assemble;
pub mod description;
mod fe;
mod flutter;

pub use aero::{flap_coefficients, indicial, lag_approximation, theodorsen};
pub use analysis::{
    bode_table, frequency_response, frf_peak, gust_peaks, gust_peaks_window, log_grid,
    model_summary, plant_summary, poles, BodeColumn, BodeTable, FrfPeak, GustPeak, ModelSummary,
    Pole, SUMMARY_DT_S, SUMMARY_GUST_HALF_LENGTHS_M,
};
pub use assemble::{
    build_plant, build_plant_with, clamped_wing_frequencies_hz, in_vacuo_frequencies_hz,
    plant_family, tip_compliance_m_per_n, BuildOptions, Plant, PlantInfo, CLAMPED_WING_OUTPUTS,
    FREE_FLYING_OUTPUTS, GUST_INPUT,
};
pub use description::{Aircraft, AircraftDescription, Configuration, FLEXOP_TOML, GOLAND_TOML};
pub use flutter::{
    aeroelastic_poles, flutter_sweep, FlutterBranch, FlutterOptions, FlutterPoint, FlutterResult,
};

/// Errors of the `model` module.
#[derive(Debug, thiserror::Error, Clone, PartialEq)]
pub enum ModelError {
    /// The description text is not valid TOML for the format (syntax, missing or unknown field).
    #[error("aircraft description {origin}: {message}")]
    Parse {
        /// Where the text came from (file name or `<embedded ...>`).
        origin: String,
        /// The parser's message (it names the field and the line).
        message: String,
    },
    /// A field has a value the model cannot use.
    #[error("aircraft description field `{field}`: {message}")]
    Invalid {
        /// Dotted path of the field, e.g. `wing.ei_n_m2[3]`.
        field: String,
        /// What is wrong.
        message: String,
    },
    /// A tip mass outside `0..=tip_mass.max_kg`.
    #[error("tip mass {value_kg} kg is outside the allowed range 0..={max_kg} kg (tip_mass_kg; limit tip_mass.max_kg)")]
    TipMass {
        /// The requested tip mass [kg].
        value_kg: f64,
        /// The description's limit [kg].
        max_kg: f64,
    },
    /// A bad argument to a model function.
    #[error("argument `{name}`: {message}")]
    BadArgument {
        /// Argument name.
        name: &'static str,
        /// What is wrong.
        message: String,
    },
    /// A numerical step failed (singular or indefinite matrix, no convergence).
    #[error("model numerics: {0}")]
    Numerical(String),
    /// Building the state-space system failed.
    #[error(transparent)]
    Lti(#[from] crate::lti::LtiError),
}
