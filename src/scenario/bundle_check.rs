//! Checks against a bundle: the controller modes a bundle supports by default, the refusal of modes
//! it cannot run, and [`SweepSpec::check_against_bundle`].

use super::axes::{mass_label, ControllerMode, MassTrajectory};
use super::error::{field_err, ScenarioError};
use super::grammar::case_list;
use super::spec::SweepSpec;
use crate::bundle::Bundle;

/// The controller modes a bundle supports by default: `open-loop`, plus `matched` when every case has
/// a controller, plus `mmac` when every case also has an MDF. `has_controller[i]` / `has_mdf[i]`: whether
/// design case i has a GLA controller / a model detection filter.
pub fn default_controllers(has_controller: &[bool], has_mdf: &[bool]) -> Vec<ControllerMode> {
    let mut v = vec![ControllerMode::OpenLoop];
    let all_k = !has_controller.is_empty() && has_controller.iter().all(|&b| b);
    let all_q = !has_mdf.is_empty() && has_mdf.iter().all(|&b| b);
    if all_k {
        v.push(ControllerMode::Matched);
        if all_q {
            v.push(ControllerMode::Mmac);
        }
    }
    v
}

/// Refuses modes that need controllers or MDFs the bundle lacks, with a message saying which cases
/// miss what. `case_labels`, `has_controller` and `has_mdf` are per design case; `has_controller`
/// may have one more entry: whether the bundle has a robust controller (`robust` needs it).
pub fn check_modes_available(
    modes: &[ControllerMode],
    case_labels: &[String],
    has_controller: &[bool],
    has_mdf: &[bool],
) -> Result<(), ScenarioError> {
    let missing = |has: &[bool]| -> Vec<String> {
        (0..case_labels.len())
            .filter(|&i| !has.get(i).copied().unwrap_or(false))
            .map(|i| case_labels[i].clone())
            .collect()
    };
    let hint = "use a bundle made by `sweep synth` or your own bundle with controllers; open-loop always works";
    for m in modes {
        let label = m.label(case_labels);
        let unavailable = |reason: String| ScenarioError::Unavailable {
            mode: label.clone(),
            reason,
        };
        match m {
            ControllerMode::OpenLoop => {}
            ControllerMode::Matched | ControllerMode::Mmac => {
                if case_labels.is_empty() {
                    return Err(unavailable("the bundle has no design cases".into()));
                }
                let mk = missing(has_controller);
                if !mk.is_empty() {
                    return Err(unavailable(format!(
                        "the bundle has no GLA controller for case(s) {}; {hint}",
                        mk.join(", ")
                    )));
                }
                if m.needs_mdfs() {
                    let mq = missing(has_mdf);
                    if !mq.is_empty() {
                        return Err(unavailable(format!(
                            "the bundle has no model detection filter for case(s) {}; {hint}",
                            mq.join(", ")
                        )));
                    }
                }
            }
            ControllerMode::Robust => {
                if !has_controller
                    .get(case_labels.len())
                    .copied()
                    .unwrap_or(false)
                {
                    return Err(unavailable(format!(
                        "the bundle has no robust controller; {hint}"
                    )));
                }
            }
            ControllerMode::Fixed(i) => {
                if *i >= case_labels.len() {
                    return Err(unavailable(format!(
                        "case {} does not exist; {}",
                        i + 1,
                        case_list(case_labels)
                    )));
                }
                if !has_controller.get(*i).copied().unwrap_or(false) {
                    return Err(unavailable(format!(
                        "the bundle has no GLA controller for case {}; {hint}",
                        case_labels[*i]
                    )));
                }
            }
        }
    }
    Ok(())
}

impl SweepSpec {
    /// Checks the spec against a bundle: case indices exist, constant and ramp masses lie within the
    /// bundle's mass grid (no extrapolation), mass-trajectory labels are distinct, and every
    /// controller mode can run.
    pub fn check_against_bundle(&self, bundle: &Bundle) -> Result<(), ScenarioError> {
        let labels = bundle.case_labels();
        let masses = bundle.case_masses_kg();
        let (lo, hi) = bundle.grid_range_kg();
        for m in &self.masses {
            if let MassTrajectory::Case(i) = m {
                if *i >= labels.len() {
                    return Err(field_err(
                        "masses",
                        format!(
                            "design case {} does not exist; {}",
                            i + 1,
                            case_list(&labels)
                        ),
                    ));
                }
            }
            let (a, b) = m.mass_bounds(&masses);
            if a < lo - 1e-12 || b > hi + 1e-12 {
                return Err(field_err(
                    "masses",
                    format!(
                        "{} leaves the bundle's mass grid {}..{} (no extrapolation)",
                        m.label(&labels),
                        mass_label(lo),
                        mass_label(hi)
                    ),
                ));
            }
        }
        for (i, m) in self.masses.iter().enumerate() {
            let l = m.label(&labels);
            if self.masses[..i].iter().any(|o| o.label(&labels) == l) {
                return Err(field_err(
                    "masses",
                    format!("mass trajectory '{l}' appears twice"),
                ));
            }
        }
        let mut has_k: Vec<bool> = bundle
            .cases
            .iter()
            .map(|c| c.controller.is_some())
            .collect();
        has_k.push(bundle.robust_controller.is_some());
        let has_q: Vec<bool> = bundle.cases.iter().map(|c| c.mdf.is_some()).collect();
        check_modes_available(&self.run_modes(), &labels, &has_k, &has_q)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scenario::grammar::tests::labels;

    #[test]
    fn modes_need_what_the_bundle_has() {
        let l = labels();
        assert_eq!(
            default_controllers(&[false; 3], &[false; 3]),
            vec![ControllerMode::OpenLoop]
        );
        assert_eq!(
            default_controllers(&[true; 3], &[false; 3]),
            vec![ControllerMode::OpenLoop, ControllerMode::Matched]
        );
        assert_eq!(default_controllers(&[true; 3], &[true; 3]).len(), 3);
        assert!(
            check_modes_available(&[ControllerMode::OpenLoop], &l, &[false; 3], &[false; 3])
                .is_ok()
        );
        let e = check_modes_available(
            &[ControllerMode::Matched],
            &l,
            &[true, false, true],
            &[false; 3],
        )
        .unwrap_err();
        assert!(
            e.to_string().contains("matched") && e.to_string().contains("300g"),
            "{e}"
        );
        let e = check_modes_available(
            &[ControllerMode::Mmac],
            &l,
            &[true; 3],
            &[true, true, false],
        )
        .unwrap_err();
        assert!(
            e.to_string().contains("detection filter") && e.to_string().contains("150g"),
            "{e}"
        );
        assert!(check_modes_available(
            &[ControllerMode::Fixed(1)],
            &l,
            &[false, true, false],
            &[false; 3]
        )
        .is_ok());
        assert!(check_modes_available(
            &[ControllerMode::Fixed(0)],
            &l,
            &[false, true, false],
            &[false; 3]
        )
        .is_err());
        assert!(
            check_modes_available(&[ControllerMode::Fixed(5)], &l, &[true; 3], &[true; 3]).is_err()
        );
    }
}
