//! The scenario grid (DESIGN.md §3, §4.1, §6): gust half-length H [m] x gust amplitude x tip-mass
//! trajectory, each run under every controller mode; the command-line grammar of the axes, the
//! scenario file format (`scenarios/*.toml`), expansion in a deterministic order, sharding
//! (`--shard K/N`) and a memory estimate taken before anything is allocated.
//!
//! Layering of settings: built-in defaults < scenario file < command line. Both the file
//! ([`SweepFile::resolve`]) and the command line produce a [`SweepOverrides`] (every field optional);
//! `cli.over(file).build(..)` gives the [`SweepSpec`], which [`SweepSpec::validate`],
//! [`SweepSpec::check_timing`] and [`SweepSpec::check_against_bundle`] check before [`expand`].
//!
//! Submodules, each using only those listed before it: `error` (the error type), `tokens` (numbers,
//! times, angles, label format), `axes` (the axis types), `grammar` (the command-line grammar of the
//! axes), `spec` ([`SweepSpec`], [`SweepOverrides`]), `bundle_check` (checks against a bundle),
//! `grid` ([`expand`]), `sharding` (`--shard K/N`), `budget` (the memory estimate) and `file`
//! (scenario files).

mod axes;
mod budget;
mod bundle_check;
mod environment;
mod error;
mod file;
mod grammar;
mod grid;
mod sharding;
mod spec;
mod tokens;

pub use axes::{
    mass_label, nearest_case, ActuatorLimits, AmplitudeSpec, ControllerMode, Excitation,
    MassTrajectory, MAX_TIP_MASS_KG,
};
pub use budget::{
    check_grid_size, check_memory, estimate_memory_bytes, GridSize, DEFAULT_MEMORY_LIMIT_BYTES,
};
pub use bundle_check::{check_modes_available, default_controllers};
pub use environment::{
    load_noise_file, parse_noise, parse_noise_in, parse_seeds, parse_turbulence, typical_noise,
    Environment, ScenarioEnv, DEFAULT_SCALE_LENGTH_M,
};
pub use error::ScenarioError;
pub use file::{load_scenario_file, ExcitationFile, LimitsFile, ListText, SweepFile};
pub use grammar::{
    parse_amplitudes, parse_angle, parse_cases, parse_controllers, parse_mass, parse_range,
    parse_rate, DEFAULT_RANGE_COUNT, MAX_AXIS_VALUES,
};
pub use grid::{expand, Scenario};
pub use sharding::{parse_shard, shard, Shard};
pub use spec::{
    SweepOverrides, SweepSpec, DEFAULT_DT_S, DEFAULT_SETTLE_S, DEFAULT_T_GUST_S, MIN_STEPS_PER_GUST,
};
