//! The noise-aware normalisation of the MDF residuals: each filter's residual rms under the
//! typical sensor noise alone (`noise_gains`) and the bundle with every residual divided by it.

use crate::bundle::{Bundle, System};
use crate::engine::SensorNoise;
use crate::lti::StateSpace;

/// The rms of every MDF's residual under `noise` alone (per sample of the filter), in case
/// order: `sqrt(sum_j s_j^2 ||Q_i(:, j)||_2^2)` over the measured inputs j, with the filter
/// discretised as the engine does (`engine::build::discrete_sub`: ZOH at `dt_s` when continuous;
/// a discrete filter at a multiple of `dt_s` sees the noise white at its own rate).
pub fn noise_gains(bundle: &Bundle, noise: &SensorNoise, dt_s: f64) -> Result<Vec<f64>, String> {
    let mut out = Vec::with_capacity(bundle.cases.len());
    for (i, c) in bundle.cases.iter().enumerate() {
        let q = c
            .mdf
            .as_ref()
            .ok_or_else(|| format!("case '{}' has no MDF", c.label))?;
        let name = format!("cases[{i}].mdf");
        let (qd, _every) =
            crate::engine::build::discrete_sub(q, dt_s, &name).map_err(|e| e.to_string())?;
        let (mut b, mut d) = (qd.b().clone(), qd.d().clone());
        for (j, name) in qd.inputs().iter().enumerate() {
            let s = noise
                .std
                .iter()
                .find(|(n, _)| n == name)
                .map_or(0.0, |(_, s)| *s);
            b.column_mut(j).scale_mut(s);
            d.column_mut(j).scale_mut(s);
        }
        let w = StateSpace::new(qd.a().clone(), b, qd.c().clone(), d, qd.time())
            .map_err(|e| format!("cases[{i}].mdf: {e}"))?;
        let g = crate::lti::norms::h2_norm(&w).map_err(|e| format!("cases[{i}].mdf: {e}"))?;
        out.push(g);
    }
    Ok(out)
}

/// The bundle with every MDF's residual divided by its noise gain (`noise_gains`).
pub fn normalised(bundle: &Bundle, gains: &[f64]) -> Result<Bundle, String> {
    let mut b = bundle.clone();
    for (c, &g) in b.cases.iter_mut().zip(gains) {
        if !(g.is_finite() && g > 0.0) {
            return Err(format!(
                "case '{}': the MDF has no noise gain ({g}) to normalise by",
                c.label
            ));
        }
        c.mdf = match c.mdf.take() {
            Some(System::Continuous(s)) => Some(System::Continuous(scaled_output(&s, 1.0 / g)?)),
            Some(System::Discrete(s)) => Some(System::Discrete(scaled_output(&s, 1.0 / g)?)),
            None => None,
        };
    }
    Ok(b)
}

/// `s` with its output scaled by `k` (C and D times k), names kept.
fn scaled_output<T: crate::lti::TimeDomain>(
    s: &StateSpace<T>,
    k: f64,
) -> Result<StateSpace<T>, String> {
    StateSpace::new(s.a().clone(), s.b().clone(), s.c() * k, s.d() * k, s.time())
        .and_then(|x| x.named(s.inputs(), s.outputs()))
        .and_then(|x| x.with_state_names(s.states()))
        .map_err(|e| e.to_string())
}
