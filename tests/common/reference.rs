//! The reference bundle and the run fixtures the engine tests share (tests/engine.rs,
//! tests/backends.rs).

use gustsweep::bundle::{Bundle, System};
use gustsweep::engine::{build_batch, Batch, MassSpec, RunMode, RunOutput, RunSpec, SimSettings};
use gustsweep::lti::{Continuous, Mat, StateSpace};
use std::sync::OnceLock;

/// The embedded reference bundle, parsed once per test binary.
pub fn reference() -> &'static Bundle {
    static B: OnceLock<Bundle> = OnceLock::new();
    B.get_or_init(|| gustsweep::synth::reference_bundle().expect("reference bundle"))
}

/// Simulation settings without the detection excitation.
pub fn no_excitation(dt: f64, duration: f64, t_gust: f64) -> SimSettings {
    SimSettings {
        dt_s: dt,
        duration_s: duration,
        t_gust_s: t_gust,
        exc_u_ail_rad: 0.0,
        exc_t_s: 0.0,
        exc_period_s: 0.0,
        defl_limit_rad: None,
        rate_limit_rad_s: None,
        noise: Default::default(),
    }
}

/// A 1 m/s gust of half-length `h` [m] at a constant tip mass `kg` in mode `m`.
pub fn run(h: f64, kg: f64, m: RunMode) -> RunSpec {
    RunSpec {
        hgust_m: h,
        amplitude_mps: 1.0,
        mass: MassSpec::constant(kg),
        mode: m,
        env: Default::default(),
    }
}

/// The larger of the two signed WRBM peaks [N m].
pub fn peak(o: &RunOutput) -> f64 {
    o.wrbm_peak_pos_nm.max(o.wrbm_peak_neg_nm)
}

/// The reference bundle with [`output_error_mdfs`], one mmac run per case at its own mass (a 1 m/s
/// gust of H = 8 m at `t_gust`), and the 1 deg aileron step at 1 s: the batch whose detection must
/// settle on the true case (tests/engine.rs, tests/backends.rs).
pub fn output_error_mmac_batch(duration: f64, t_gust: f64) -> Batch {
    let mut b = reference().clone();
    output_error_mdfs(&mut b);
    let settings = SimSettings {
        exc_u_ail_rad: 1f64.to_radians(),
        exc_t_s: 1.0,
        exc_period_s: 0.0,
        ..no_excitation(2e-3, duration, t_gust)
    };
    let runs: Vec<RunSpec> = b
        .cases
        .iter()
        .map(|c| run(8.0, c.tip_mass_kg, RunMode::Mmac))
        .collect();
    build_batch(&b, &runs, &settings).unwrap()
}

/// Replaces every case's MDF by an output-error filter on az_wtl: r = az_wtl (measured) −
/// az_wtl of the case's own model driven by the commands, zero for the true case.
pub fn output_error_mdfs(b: &mut Bundle) {
    for c in &mut b.cases {
        let g = c
            .plant
            .continuous()
            .unwrap()
            .select_inputs(&["u_ail", "u_rud"])
            .unwrap()
            .select_outputs(&["az_wtl"])
            .unwrap();
        let (a, bb, cc, dd) = g.into_matrices();
        // r = az_wtl(measured) - az_wtl(model): inputs [az_wtl, u_ail, u_rud].
        let n = a.nrows();
        let mut bq = Mat::zeros(n, 3);
        bq.columns_mut(1, 2).copy_from(&bb);
        let mut dq = Mat::zeros(1, 3);
        dq[(0, 0)] = 1.0;
        dq[(0, 1)] = -dd[(0, 0)];
        dq[(0, 2)] = -dd[(0, 1)];
        let q = StateSpace::with_names(
            a,
            bq,
            -cc,
            dq,
            Continuous,
            &["az_wtl", "u_ail", "u_rud"],
            &["r"],
        )
        .unwrap();
        c.mdf = Some(System::Continuous(q));
    }
}
