//! The normalisation of the design model (module header, "Design model"): per output its open-loop
//! gust frequency-response peak, per command the scale that makes a unit command produce the WRBM
//! peak of a unit gust; and the helpers that pick rows of the design outputs.

use super::spec::GlaSpec;
use super::GlaError;
use crate::lti::{Continuous, Mat, StateSpace};
use serde::{Deserialize, Serialize};

pub(super) const GUST: &str = crate::model::GUST_INPUT;
pub(super) const WRBM: &str = "wrbm";

/// Scales of the normalisation (physical = scale * normalised).
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct Scales {
    /// Output names (measurements and objective-2 outputs, in plant order).
    pub outputs: Vec<String>,
    /// Their open-loop gust FRF peaks [unit per m/s].
    pub output_scales: Vec<f64>,
    /// Command scales [rad per normalised unit].
    pub command_scales: Vec<f64>,
    /// Open-loop WRBM FRF peak of the scaling case [N m per m/s].
    pub wrbm_peak_nm_per_mps: f64,
}

fn siso_peak(sys: &StateSpace<Continuous>, input: &str, output: &str) -> Result<f64, GlaError> {
    // A dense grid with refinement (model::frf_peak): the Hamiltonian of a 76-state SISO channel
    // with nearly unobservable modes can defeat the Schur iteration, a grid cannot fail.
    crate::model::frf_peak(sys, input, output, 1e-3, 1e3)
        .map(|p| p.nm_per_mps)
        .map_err(|e| GlaError::Spec(format!("frequency-response peak {input} -> {output}: {e}")))
}

/// The outputs the design needs, in the plant's order: the measurements and objective 2's outputs.
fn design_outputs(plant: &StateSpace<Continuous>, spec: &GlaSpec) -> Result<Vec<String>, GlaError> {
    let mut need: Vec<&String> = spec.structure.measurements.iter().collect();
    need.extend(spec.objective2.outputs.iter());
    for n in &need {
        plant.output_index(n).map_err(|_| {
            GlaError::Spec(format!(
                "'{n}' is not a plant output ({})",
                plant.outputs().join(", ")
            ))
        })?;
    }
    if !spec.objective2.outputs.iter().any(|o| o == WRBM) {
        return Err(GlaError::Spec(
            "objective2.outputs must contain wrbm".into(),
        ));
    }
    Ok(plant
        .outputs()
        .iter()
        .filter(|o| need.iter().any(|n| n == o))
        .cloned()
        .collect())
}

/// Normalisation scales from a plant (the middle design case).
pub fn scales(plant: &StateSpace<Continuous>, spec: &GlaSpec) -> Result<Scales, GlaError> {
    for c in &spec.structure.commands {
        plant
            .input_index(c)
            .map_err(|_| GlaError::Spec(format!("command '{c}' is not a plant input")))?;
    }
    let outputs = design_outputs(plant, spec)?;
    let mut output_scales = Vec::new();
    for o in &outputs {
        let p = siso_peak(plant, GUST, o)?;
        if !(p.is_finite() && p > 0.0) {
            return Err(GlaError::Spec(format!(
                "output '{o}' does not respond to the gust"
            )));
        }
        output_scales.push(p);
    }
    let wrbm_peak = siso_peak(plant, GUST, WRBM)?;
    let mut command_scales = Vec::new();
    for c in &spec.structure.commands {
        let p = siso_peak(plant, c, WRBM)?;
        command_scales.push(if p > 1e-12 * wrbm_peak {
            wrbm_peak / p
        } else {
            1.0
        });
    }
    Ok(Scales {
        outputs,
        output_scales,
        command_scales,
        wrbm_peak_nm_per_mps: wrbm_peak,
    })
}

pub(super) fn rows_of(names: &[String], want: &[String]) -> Vec<usize> {
    want.iter()
        .map(|w| names.iter().position(|n| n == w).expect("checked"))
        .collect()
}

pub(super) fn select_rows(m: &Mat, rows: &[usize]) -> Mat {
    Mat::from_fn(rows.len(), m.ncols(), |i, j| m[(rows[i], j)])
}
