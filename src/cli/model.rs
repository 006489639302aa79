//! `sweep model`: builds the reference plant (or an aircraft description's) at one tip mass and reports
//! its size, signals, poles and gust-load figures; exports plants as bundle JSON; writes Bode tables;
//! tracks poles against airspeed for flutter.

use super::common::CliError;
use crate::bundle::{Bundle, DesignCase, EvaluatorParams, GridPlant, Provenance, SwitchingParams};
use crate::model::{self, Aircraft, FlutterOptions, ModelSummary};
use crate::scenario::mass_label;
use clap::Args;
use std::path::PathBuf;

/// Arguments of `sweep model`.
#[derive(Args, Debug)]
pub struct ModelArgs {
    /// Wing-tip mass m_t [kg] (0 to the description's limit, 0.9 kg for the reference); default: the
    /// description's basis tip mass (`tip_mass.basis_kg`: 0.3 kg for the reference, 0 for Goland).
    #[arg(long)]
    pub tip_mass: Option<f64>,
    /// Aircraft description file (TOML, see models/); default: the embedded reference demonstrator.
    #[arg(long)]
    pub aircraft: Option<PathBuf>,
    /// Print one JSON object instead of the readable table.
    #[arg(long)]
    pub json: bool,
    /// Write the plant as bundle JSON (continuous time, named signals).
    #[arg(long)]
    pub export: Option<PathBuf>,
    /// With --export: the design cases 450/300/150 g plus the 0..0.9 kg mass grid, in one state basis.
    #[arg(long, requires = "export")]
    pub family: bool,
    /// Write the frequency response of every input-output pair (log grid 0.1..1000 rad/s) as CSV.
    #[arg(long)]
    pub bode: Option<PathBuf>,
    /// Track the poles against airspeed and report the lowest flutter speed.
    #[arg(long)]
    pub flutter: bool,
    /// Flutter sweep: lowest airspeed [m/s].
    #[arg(long, default_value_t = 10.0)]
    pub v_min: f64,
    /// Flutter sweep: highest airspeed [m/s].
    #[arg(long, default_value_t = 300.0)]
    pub v_max: f64,
    /// Flutter sweep: number of airspeeds.
    #[arg(long, default_value_t = 60)]
    pub v_steps: usize,
}

fn load_aircraft(path: &Option<PathBuf>) -> Result<Aircraft, CliError> {
    match path {
        None => Ok(Aircraft::reference()),
        Some(p) => {
            let text = std::fs::read_to_string(p).map_err(|e| {
                CliError::BadInput(format!(
                    "cannot read aircraft description {}: {e}",
                    p.display()
                ))
            })?;
            // Parse errors name the file already; validation errors name the field only.
            Aircraft::from_toml_str(&text, &p.display().to_string()).map_err(|e| match e {
                crate::model::ModelError::Parse { .. } => CliError::BadInput(e.to_string()),
                other => CliError::BadInput(format!("{}: {other}", p.display())),
            })
        }
    }
}

/// Runs `sweep model`.
pub fn run(a: &ModelArgs) -> Result<(), CliError> {
    let ac = load_aircraft(&a.aircraft)?;
    let tip_mass = a.tip_mass.unwrap_or(ac.description().tip_mass.basis_kg);
    ac.check_tip_mass(tip_mass)
        .map_err(|e| CliError::BadInput(e.to_string()))?;
    if a.flutter && !(a.v_min > 0.0 && a.v_max > a.v_min && a.v_max.is_finite() && a.v_steps >= 2) {
        return Err(CliError::BadInput(format!(
            "flutter sweep needs 0 < --v-min < --v-max (finite) and --v-steps >= 2 (got {} m/s, {} m/s, {})",
            crate::format::num(a.v_min),
            crate::format::num(a.v_max),
            a.v_steps
        )));
    }
    if a.flutter && a.v_steps > FlutterOptions::MAX_SPEEDS {
        return Err(CliError::BadInput(format!(
            "--v-steps {} is more than the {} airspeeds a flutter sweep accepts",
            a.v_steps,
            FlutterOptions::MAX_SPEEDS
        )));
    }
    for p in [&a.export, &a.bode].into_iter().flatten() {
        super::common::check_file_writable(p)?;
    }
    let plant = model::build_plant(&ac, tip_mass).map_err(|e| CliError::BadInput(e.to_string()))?;
    let summary = model::plant_summary(&plant).map_err(|e| CliError::Runtime(e.to_string()))?;
    let flutter = if a.flutter {
        let opts = FlutterOptions::range(a.v_min, a.v_max, a.v_steps, tip_mass);
        Some(model::flutter_sweep(&ac, &opts).map_err(|e| CliError::Runtime(e.to_string()))?)
    } else {
        None
    };
    if let Some(path) = &a.bode {
        let w = model::log_grid(0.1, 1000.0, 400);
        let t =
            model::bode_table(&plant.system, &w).map_err(|e| CliError::Runtime(e.to_string()))?;
        super::common::write_file_atomic(path, t.to_csv().as_bytes())?;
    }
    if let Some(path) = &a.export {
        let bundle = if a.family {
            crate::synth::bundle_from_aircraft(
                &ac,
                &format!("{}-family", ac.description().name),
                false,
            )
            .map_err(|e| CliError::Runtime(e.to_string()))?
        } else {
            single_plant_bundle(&ac, tip_mass, plant.system.clone())
        };
        bundle
            .save(path)
            .map_err(|e| CliError::Runtime(e.to_string()))?;
    }
    if a.json {
        let mut v = serde_json::to_value(&summary).map_err(|e| CliError::Runtime(e.to_string()))?;
        if let Some(f) = &flutter {
            v["flutter"] = serde_json::to_value(f).map_err(|e| CliError::Runtime(e.to_string()))?;
        }
        println!(
            "{}",
            serde_json::to_string_pretty(&v).map_err(|e| CliError::Runtime(e.to_string()))?
        );
    } else {
        print!("{}", summary_text(&summary));
        if let Some(f) = &flutter {
            match &f.flutter {
                Some(p) if p.unstable_at_lowest_speed => println!(
                    "flutter: already unstable at the lowest speed {:.1} m/s ({:.2} Hz)",
                    p.speed_mps, p.frequency_hz
                ),
                Some(p) => println!(
                    "flutter: V_F = {:.2} m/s, {:.2} rad/s ({:.2} Hz)",
                    p.speed_mps, p.frequency_rad_s, p.frequency_hz
                ),
                None => println!(
                    "flutter: none found between {} and {} m/s",
                    a.v_min, a.v_max
                ),
            }
        }
    }
    Ok(())
}

fn single_plant_bundle(
    ac: &Aircraft,
    kg: f64,
    plant: crate::lti::StateSpace<crate::lti::Continuous>,
) -> Bundle {
    Bundle {
        name: format!("{}-{}", ac.description().name, mass_label(kg)),
        airspeed_mps: ac.description().flight.airspeed_mps,
        cases: vec![DesignCase {
            label: mass_label(kg),
            tip_mass_kg: kg,
            plant: plant.clone().into(),
            mdf: None,
            controller: None,
        }],
        mass_grid: vec![GridPlant {
            tip_mass_kg: kg,
            plant: plant.into(),
        }],
        evaluator: EvaluatorParams::default(),
        switching: SwitchingParams::default(),
        robust_controller: None,
        load_output: crate::signals::WRBM.to_string(),
        shared_state_basis: true,
        provenance: Provenance {
            generator: format!(
                "gustsweep {} sweep model --export",
                env!("CARGO_PKG_VERSION")
            ),
            description: format!("plant of {} at tip mass {kg} kg", ac.description().name),
            ..Provenance::default()
        },
    }
}

/// The readable form of a model summary.
pub fn summary_text(s: &ModelSummary) -> String {
    use std::fmt::Write;
    let mut o = String::new();
    let _ = writeln!(
        o,
        "{}: tip mass {} kg, airspeed {} m/s, {} states",
        s.name, s.tip_mass_kg, s.airspeed_mps, s.n_states
    );
    let _ = writeln!(o, "inputs:  {}", s.inputs.join(", "));
    let _ = writeln!(o, "outputs: {}", s.outputs.join(", "));
    let _ = writeln!(o, "oscillatory poles (upper half plane, wn < 1000 rad/s):");
    let _ = writeln!(
        o,
        "  {:>12} {:>12} {:>12} {:>8}",
        "re [1/s]", "im [rad/s]", "wn [rad/s]", "zeta"
    );
    for p in s
        .poles
        .iter()
        .filter(|p| p.im > 1e-6 && p.wn_rad_s < 1000.0)
    {
        let _ = writeln!(
            o,
            "  {:>12.4} {:>12.4} {:>12.4} {:>8.4}",
            p.re, p.im, p.wn_rad_s, p.zeta
        );
    }
    let _ = writeln!(
        o,
        "WRBM / w_gust frequency-response peak: {:.1} N m per m/s at {:.2} rad/s",
        s.wrbm_gust_frf_peak.nm_per_mps, s.wrbm_gust_frf_peak.omega_rad_s
    );
    let _ = writeln!(o, "peak WRBM, 1 m/s 1-cosine gust, open loop:");
    for g in &s.wrbm_1cos_peaks {
        let _ = writeln!(
            o,
            "  H = {:>5.1} m: {:>8.1} N m",
            g.hgust_m, g.peak_nm_per_mps
        );
    }
    o
}
