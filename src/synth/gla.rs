//! GLA controller synthesis (paper §IV.A, Fig. 11): one fixed-order H-infinity controller per mass
//! case, and one robust controller over all cases, by the structured synthesis of
//! [`super::hinfstruct`].
//!
//! **Design model.** The plant of each case is IO-normalised (each output by its open-loop gust
//! frequency-response peak, each command so that a unit command produces the WRBM peak of a unit
//! gust; scales of the middle design case, shared by all cases so that designs warm-start one
//! another) and reduced by balanced truncation. The analysis ([`analyse`]) is on the full-order,
//! denormalised plant.
//!
//! **Objectives** (weights in `models/gla.toml`, each normalised so that 1 means "target met"):
//! 1. `||W1 G_CL||inf`, `d_gust -> WRBM`, `W1 = 1 / target` (constant);
//! 2. `||W2 (G_CL - G_OL)||inf` on WRBM *and* the rigid-body outputs theta, q, alpha, `W2` a
//!    second-order Butterworth low-pass divided by the allowed fraction of each open-loop peak. `G_CL - G_OL`
//!    is the LFT `P12 K (I - P22 K)^-1 P21`: its generalised plant carries the loop plant and an
//!    open-loop copy driven by the gust alone, `z = C (x_loop - x_copy)`;
//! 3. `||W3 K||inf`, `W3` a first-order lead rising 20 dB/decade from its corner (roll-off);
//! 4. closed-loop damping: `max ((1 - zeta) / (1 - zeta_min))^p` over the oscillatory poles of the
//!    design loop between the phugoid band and 20 rad/s. This is not in the paper: on WRBM alone
//!    objective 2 leaves the short period free (it sits above W2's band), and independent designs
//!    moved it to damping ratios of 0.01–0.2 (issue 10).
//!
//! The objectives are combined as `max_l f_l` (HIFOO / hinfstruct "hard" goals with the targets
//! folded into the weights): a design meets every target exactly when the optimum is at most 1,
//! and the optimiser spends effort on whichever objective is worst, which is what an engineer
//! trading the three would do by hand. Soft goals (a weighted sum) would let one objective be
//! traded below its target for another, which the acceptance criteria do not allow.

use super::hinfstruct::{self, Channel, Controller, GenPlant, HinfError};
use crate::lti::reduce::{balred, sigma_max};
use crate::lti::{Continuous, LtiError, Mat, StateSpace};
use crate::model::Pole;
use serde::{Deserialize, Serialize};
use std::time::Duration;

/// The embedded GLA specification (`models/gla.toml`).
pub const REFERENCE_GLA_TOML: &str = include_str!("../../models/gla.toml");

/// Errors of the GLA synthesis; messages name the case and what failed.
#[derive(Debug, thiserror::Error)]
pub enum GlaError {
    /// The specification is malformed.
    #[error("GLA specification: {0}")]
    Spec(String),
    /// A case could not be designed.
    #[error("GLA case {case}: {reason}")]
    Case {
        /// Case label.
        case: String,
        /// What failed.
        reason: String,
    },
    /// A numerical routine failed.
    #[error(transparent)]
    Lti(#[from] LtiError),
}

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
        let spec: GlaSpec = toml::from_str(s).map_err(|e| GlaError::Spec(e.to_string()))?;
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
        if !pos(self.optimiser.time_limit_s) {
            return bad("optimiser.time_limit_s must be positive".into());
        }
        Ok(())
    }
}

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

/// One design case's reduced, normalised design model and its channels.
#[derive(Clone, Debug)]
pub struct DesignModel {
    /// Case label.
    pub label: String,
    /// Channels of objectives 1 and 2.
    pub channels: Vec<Channel>,
    /// Reduced model order and the a-priori error bound (normalised units).
    pub reduced_order: usize,
    /// Balanced-truncation error bound.
    pub error_bound: f64,
    /// Order of the objective-2 reference `W2 G_OL` and its balanced-truncation error bound
    /// (normalised objective units: 1 = the allowed change).
    pub reference_order: usize,
    /// Its bound.
    pub reference_error_bound: f64,
    /// Objectives 1 and 2 stacked into one plant, `z = [s_1 z_1; z_2]` on the shared gust and
    /// measurements (channel 2's realisation, whose first states are channel 1's): the full-order
    /// problem of [`lower_bound`].
    pub stacked: GenPlant,
}

const GUST: &str = crate::model::GUST_INPUT;
const WRBM: &str = "wrbm";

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

fn rows_of(names: &[String], want: &[String]) -> Vec<usize> {
    want.iter()
        .map(|w| names.iter().position(|n| n == w).expect("checked"))
        .collect()
}

fn select_rows(m: &Mat, rows: &[usize]) -> Mat {
    Mat::from_fn(rows.len(), m.ncols(), |i, j| m[(rows[i], j)])
}

/// The normalised, reduced design model of one case and its objective-1/2 channels.
pub fn design_model(
    label: &str,
    plant: &StateSpace<Continuous>,
    sc: &Scales,
    spec: &GlaSpec,
) -> Result<DesignModel, GlaError> {
    let case_err = |reason: String| GlaError::Case {
        case: label.to_string(),
        reason,
    };
    let mut inputs = vec![GUST.to_string()];
    inputs.extend(spec.structure.commands.iter().cloned());
    let p = plant.select_inputs(&inputs)?.select_outputs(&sc.outputs)?;
    // Normalise: y_n = y / s_y, u = s_u u_n (gust in m/s).
    let (a, b, c, d) = p.clone().into_matrices();
    let mut b = b;
    let mut d = d;
    for (j, s) in sc.command_scales.iter().enumerate() {
        b.column_mut(1 + j).scale_mut(*s);
        d.column_mut(1 + j).scale_mut(*s);
    }
    let mut c = c;
    for (i, s) in sc.output_scales.iter().enumerate() {
        c.row_mut(i).scale_mut(1.0 / s);
        d.row_mut(i).scale_mut(1.0 / s);
    }
    let pn = p.with_matrices(a, b, c, d)?;
    let red = balred(&pn, spec.structure.reduced_order)
        .map_err(|e| case_err(format!("model reduction failed: {e}")))?;
    let (a, b, c, d) = red.system.clone().into_matrices();
    let nu = spec.structure.commands.len();
    let nr = a.nrows();
    let bw = b.columns(0, 1).into_owned();
    let bu = b.columns(1, nu).into_owned();
    let dw = d.columns(0, 1).into_owned();
    let du = d.columns(1, nu).into_owned();
    if du.iter().any(|v| *v != 0.0) {
        return Err(case_err(
            "commands have feedthrough to the outputs (D22 != 0); the synthesis needs D22 = 0"
                .into(),
        ));
    }
    let im = rows_of(&sc.outputs, &spec.structure.measurements);
    let iz2 = rows_of(&sc.outputs, &spec.objective2.outputs);
    let iw = rows_of(&sc.outputs, &[WRBM.to_string()]);
    let cm = select_rows(&c, &im);
    let dmw = select_rows(&dw, &im);
    // Objective 1: z = W1 wrbm_n (W1 = 1 / target in normalised units: OL peak = 1 at the scaling case).
    let ch1 = GenPlant::new(
        a.clone(),
        bw.clone(),
        bu.clone(),
        select_rows(&c, &iw),
        cm.clone(),
        select_rows(&dw, &iw),
        Mat::zeros(1, nu),
        dmw.clone(),
        None,
    )
    .map_err(|e| case_err(e.to_string()))?;
    // Objective 2: W2 (G_CL - G_OL) = W2 G_CL - W2 G_OL. States [x_loop, x_w, x_ref]: per output
    // a second-order Butterworth low-pass W(s) = wc^2 / (s^2 + sqrt2 wc s + wc^2) on the loop's
    // e = C_z x_loop + D_zw w: p' = v, v' = -wc^2 p - sqrt2 wc v + wc^2 e; and x_ref a balanced
    // truncation of W2 G_OL computed from the *full-order* plant, so z = p / fraction - y_ref.
    // (A first-order W2 forbade the change of the 16 rad/s WRBM peak that objective 1 asks for: at
    // 16 rad/s it still weighs 0.18 of its DC value; this one 0.016 at corner 2 rad/s, and 0.97 at
    // 1 rad/s.) Until this revision the reference was an exact copy of the reduced loop model:
    // then the design could not see the reduction error, and at order 30 it hid the phugoid's
    // share of gust -> theta (measured: 8 % change on the design model, 20 % on the full plant
    // below 1 rad/s at 300 g). The reference now carries the full plant's low-frequency response,
    // and at a third of the copy's states (W2 G_OL is low-pass).
    let nz = iz2.len();
    let cz = select_rows(&c, &iz2);
    let dzw = select_rows(&dw, &iz2);
    let wc = spec.objective2.corner_rad_s;
    let reference = {
        let (af, bf, cf, df) = pn.clone().into_matrices();
        let nf = af.nrows();
        let czf = select_rows(&cf, &iz2);
        let dzf = select_rows(&df.columns(0, 1).into_owned(), &iz2);
        let nrf = nf + 2 * nz;
        let mut ar = Mat::zeros(nrf, nrf);
        ar.view_mut((0, 0), (nf, nf)).copy_from(&af);
        let mut br = Mat::zeros(nrf, 1);
        br.view_mut((0, 0), (nf, 1)).copy_from(&bf.columns(0, 1));
        let mut cr = Mat::zeros(nz, nrf);
        for i in 0..nz {
            let (p, v) = (nf + 2 * i, nf + 2 * i + 1);
            ar[(p, v)] = 1.0;
            ar[(v, p)] = -wc * wc;
            ar[(v, v)] = -std::f64::consts::SQRT_2 * wc;
            for j in 0..nf {
                ar[(v, j)] = wc * wc * czf[(i, j)];
            }
            br[(v, 0)] = wc * wc * dzf[(i, 0)];
            cr[(i, p)] = 1.0 / spec.objective2.fractions[i];
        }
        let sys = StateSpace::new(ar, br, cr, Mat::zeros(nz, 1), Continuous)?;
        balred(&sys, spec.objective2.reference_order).map_err(|e| {
            case_err(format!(
                "reduction of the objective-2 reference failed: {e}"
            ))
        })?
    };
    let (ar, br, cr, dr) = reference.system.clone().into_matrices();
    let nref = ar.nrows();
    let n2 = nr + 2 * nz + nref;
    let (ow, oref) = (nr, nr + 2 * nz);
    let mut a2 = Mat::zeros(n2, n2);
    a2.view_mut((0, 0), (nr, nr)).copy_from(&a);
    a2.view_mut((oref, oref), (nref, nref)).copy_from(&ar);
    let mut b1 = Mat::zeros(n2, 1);
    b1.view_mut((0, 0), (nr, 1)).copy_from(&bw);
    b1.view_mut((oref, 0), (nref, 1)).copy_from(&br);
    for i in 0..nz {
        let (p, v) = (ow + 2 * i, ow + 2 * i + 1);
        a2[(p, v)] = 1.0;
        a2[(v, p)] = -wc * wc;
        a2[(v, v)] = -std::f64::consts::SQRT_2 * wc;
        for j in 0..nr {
            a2[(v, j)] = wc * wc * cz[(i, j)];
        }
        b1[(v, 0)] = wc * wc * dzw[(i, 0)];
    }
    let mut b2 = Mat::zeros(n2, nu);
    b2.view_mut((0, 0), (nr, nu)).copy_from(&bu);
    let mut c1 = Mat::zeros(nz, n2);
    for (i, f) in spec.objective2.fractions.iter().enumerate() {
        c1[(i, ow + 2 * i)] = 1.0 / f;
    }
    c1.view_mut((0, oref), (nz, nref)).copy_from(&(-cr));
    let d11_2 = -dr;
    let mut c2 = Mat::zeros(cm.nrows(), n2);
    c2.view_mut((0, 0), (cm.nrows(), nr)).copy_from(&cm);
    let ch2 = GenPlant::new(a2, b1, b2, c1, c2, d11_2, Mat::zeros(nz, nu), dmw, None)
        .map_err(|e| case_err(e.to_string()))?;
    let s1 = 1.0 / spec.objective1.wrbm_peak_target;
    let stack_rows = |top: &Mat, bottom: &Mat| {
        let mut m = Mat::zeros(top.nrows() + bottom.nrows(), bottom.ncols());
        m.view_mut((0, 0), (top.nrows(), top.ncols()))
            .copy_from(&(top * s1));
        m.view_mut((top.nrows(), 0), (bottom.nrows(), bottom.ncols()))
            .copy_from(bottom);
        m
    };
    let stacked = GenPlant {
        c1: stack_rows(&ch1.c1, &ch2.c1),
        d11: stack_rows(&ch1.d11, &ch2.d11),
        d12: stack_rows(&ch1.d12, &ch2.d12),
        ..ch2.clone()
    };
    Ok(DesignModel {
        stacked,
        label: label.to_string(),
        channels: vec![
            Channel {
                name: format!("{label}: W1 G_CL"),
                plant: ch1,
                scale: 1.0 / spec.objective1.wrbm_peak_target,
            },
            Channel {
                name: format!("{label}: W2 (G_CL - G_OL)"),
                plant: ch2,
                scale: 1.0,
            },
        ],
        reduced_order: nr,
        error_bound: red.error_bound,
        reference_order: nref,
        reference_error_bound: reference.error_bound,
    })
}

/// Regularisation weight of the full-order bound (normalised design units; see `hinffull`).
pub const BOUND_EPSILON: f64 = 1e-4;

/// Full-order lower bound on a case's design objective (DGKF gamma-iteration, `hinffull`), in the
/// normalised units of `f` (1 = target met).
#[derive(Clone, Debug, Serialize)]
pub struct LowerBound {
    /// Case label.
    pub label: String,
    /// `s_1 gamma_opt` of objective 1 alone.
    pub objective1: f64,
    /// `gamma_opt` of objectives 1 and 2 stacked (`[s_1 z_1; z_2]`), divided by `sqrt 2`.
    pub stacked: f64,
    /// The larger of the two. For every controller, of any order, with `a = s_1 ||T_1||`,
    /// `b = ||T_2||`: `max(a, b) >= a >= objective1` and
    /// `max(a, b) >= sqrt((a^2 + b^2) / 2) >= ||[s_1 T_1; T_2]|| / sqrt 2 >= stacked`, so no
    /// design's `f` lies below it (objective 3 and the damping term only raise `f`). Weighting
    /// the stack as `[alpha s_1 z_1; sqrt(1 - alpha^2) z_2]` and maximising over alpha raised it by
    /// 3 % (0.3505 -> 0.3615 at 450 g, alpha 0.6) for seven times the work and a regularisation
    /// error of 3 %; not kept.
    pub bound: f64,
    /// Relative change of `bound` from `eps = 10 BOUND_EPSILON` to `BOUND_EPSILON`: how far the
    /// regularisation is from converged.
    pub eps_change: f64,
}

/// The full-order lower bound of one design model.
pub fn lower_bound(dm: &DesignModel) -> Result<LowerBound, GlaError> {
    let err = |e: HinfError| GlaError::Case {
        case: dm.label.clone(),
        reason: format!("full-order lower bound: {e}"),
    };
    let at = |eps: f64| -> Result<(f64, f64), GlaError> {
        let opts = super::hinffull::FullOptions {
            epsilon: eps,
            rel_tol: 1e-4,
            ..Default::default()
        };
        let ch1 = &dm.channels[0];
        let g1 = super::hinffull::hinf_full_order(&ch1.plant, &opts).map_err(err)?;
        let gs = super::hinffull::hinf_full_order(&dm.stacked, &opts).map_err(err)?;
        Ok((ch1.scale * g1.gamma, gs.gamma / std::f64::consts::SQRT_2))
    };
    let (o1, st) = at(BOUND_EPSILON)?;
    let (o1c, stc) = at(10.0 * BOUND_EPSILON)?;
    let bound = o1.max(st);
    Ok(LowerBound {
        label: dm.label.clone(),
        objective1: o1,
        stacked: st,
        bound,
        eps_change: o1c.max(stc) / bound - 1.0,
    })
}

/// Full-order lower bounds of every case (design models rebuilt from the plants, the scales and the
/// spec, as in [`synthesize_gla`]).
pub fn lower_bounds(
    cases: &[(String, StateSpace<Continuous>)],
    sc: &Scales,
    spec: &GlaSpec,
) -> Result<Vec<LowerBound>, GlaError> {
    cases
        .iter()
        .map(|(l, p)| lower_bound(&design_model(l, p, sc, spec)?))
        .collect()
}

/// Objective 3's channel: `z = W3 u`, `u = K y`, `y = w` (K alone).
pub fn rolloff_channel(spec: &GlaSpec) -> Result<Channel, HinfError> {
    let ny = spec.structure.measurements.len();
    let nu = spec.structure.commands.len();
    let o3 = &spec.objective3;
    // (1 + s/w1) / (1 + s/w2) = w2/w1 + (1 - w2/w1) w2 / (s + w2), w2 = 100 w1; divided by gain_max.
    let (w1, w2) = (o3.corner_rad_s, 100.0 * o3.corner_rad_s);
    let g = 1.0 / o3.gain_max;
    let a = Mat::identity(nu, nu) * -w2;
    let b2 = Mat::identity(nu, nu) * w2;
    let c1 = Mat::identity(nu, nu) * ((1.0 - w2 / w1) * g);
    let d12 = Mat::identity(nu, nu) * (w2 / w1 * g);
    let plant = GenPlant::new(
        a,
        Mat::zeros(nu, ny),
        b2,
        c1,
        Mat::zeros(ny, nu),
        Mat::zeros(nu, ny),
        d12,
        Mat::identity(ny, ny),
        None,
    )?;
    Ok(Channel {
        name: "W3 K".into(),
        plant,
        scale: 1.0,
    })
}

/// The damping constraint (objective 4) on the given channels (the objective-1 loops).
pub fn damping_constraint(spec: &GlaSpec, channels: Vec<usize>) -> hinfstruct::DampingConstraint {
    hinfstruct::DampingConstraint {
        min_ratio: spec.damping.min_ratio,
        omega_min_rad_s: spec.damping.phugoid_below_rad_s,
        omega_max_rad_s: spec.damping.below_rad_s,
        channels,
        power: spec.damping.power,
    }
}

/// A designed controller with its objective values.
#[derive(Clone, Debug)]
pub struct GlaDesign {
    /// Case label (or `robust`).
    pub label: String,
    /// Normalised controller (design units).
    pub normalised: Controller,
    /// Physical controller: inputs the measurements, outputs the commands [rad].
    pub controller: StateSpace<Continuous>,
    /// Objective value `max_l f_l` (1 = every target met).
    pub f: f64,
    /// Per channel: name and normalised value `scale * ||T||`.
    pub objectives: Vec<(String, f64)>,
    /// Starts run and iterations over all of them.
    pub starts: usize,
    /// BFGS iterations over all starts.
    pub iterations: usize,
    /// Wall time.
    pub elapsed: Duration,
}

/// Physical controller from a normalised one: `B = B_n diag(1/s_y)`, `C = diag(s_u) C_n`.
pub fn denormalise(
    k: &Controller,
    sc: &Scales,
    spec: &GlaSpec,
) -> Result<StateSpace<Continuous>, LtiError> {
    let im = rows_of(&sc.outputs, &spec.structure.measurements);
    let mut b = k.b.clone();
    let mut d = k.d.clone();
    for (j, &i) in im.iter().enumerate() {
        b.column_mut(j).scale_mut(1.0 / sc.output_scales[i]);
        d.column_mut(j).scale_mut(1.0 / sc.output_scales[i]);
    }
    let mut c = k.c.clone();
    for (i, s) in sc.command_scales.iter().enumerate() {
        c.row_mut(i).scale_mut(*s);
        d.row_mut(i).scale_mut(*s);
    }
    let names: Vec<String> = (1..=k.order()).map(|i| format!("xk{i}")).collect();
    StateSpace::with_names(
        k.a.clone(),
        b,
        c,
        d,
        Continuous,
        &spec.structure.measurements,
        &spec.structure.commands,
    )?
    .with_state_names(&names)
}

/// A structured start: the static wing-tip acceleration law `u_ail = g az_wtl` lifted to `order`
/// states as `g w_f / (s + w_f)` on the first state (w_f = 100 rad/s), the other states small and
/// seeded (B_K = C_K = 0 is a stationary point).
pub fn static_law_start(
    gain_rad_per_mps2: f64,
    sc: &Scales,
    spec: &GlaSpec,
    seed: u64,
) -> Controller {
    let k = spec.structure.order;
    let ny = spec.structure.measurements.len();
    let nu = spec.structure.commands.len();
    let mut rng = crate::rng::SplitMix(seed);
    let mut ctl = hinfstruct::random_controller(k, ny, nu, false, &mut rng, 0.01);
    let wf = 100.0;
    let jy = spec
        .structure
        .measurements
        .iter()
        .position(|m| m == "az_wtl");
    let iu = spec.structure.commands.iter().position(|c| c == "u_ail");
    if let (Some(jy), Some(iu), true) = (jy, iu, k > 0) {
        let io = sc
            .outputs
            .iter()
            .position(|o| o == "az_wtl")
            .expect("measurement");
        // Normalised gain: u_n = g s_y / s_u y_n.
        let gn = gain_rad_per_mps2 * sc.output_scales[io] / sc.command_scales[iu];
        ctl.a[(0, 0)] = -wf;
        for j in 1..k {
            ctl.a[(0, j)] = 0.0;
            ctl.a[(j, 0)] = 0.0;
        }
        ctl.b.row_mut(0).fill(0.0);
        ctl.b[(0, jy)] = wf;
        ctl.c.column_mut(0).fill(0.0);
        ctl.c[(iu, 0)] = gn;
    }
    ctl
}

/// Runs one design over the given channels.
#[allow(clippy::too_many_arguments)]
pub fn design(
    label: &str,
    channels: &[Channel],
    starts: &[Controller],
    sc: &Scales,
    spec: &GlaSpec,
    random_starts: usize,
    threads: usize,
) -> Result<GlaDesign, GlaError> {
    let opts = hinfstruct::Options {
        order: spec.structure.order,
        feedthrough: false,
        stable_controller: true,
        random_starts,
        seed: spec.optimiser.seed,
        max_iterations: spec.optimiser.max_iterations,
        max_stab_iterations: 200,
        grad_tol: 1e-6,
        time_limit: Duration::from_secs_f64(spec.optimiser.time_limit_s),
        norm_rel_tol: 1e-7,
        threads,
        damping: Some(damping_constraint(
            spec,
            channels
                .iter()
                .enumerate()
                .filter(|(_, c)| c.name.ends_with("W1 G_CL"))
                .map(|(i, _)| i)
                .collect(),
        )),
    };
    let s = hinfstruct::synthesize(channels, starts, &opts).map_err(|e| GlaError::Case {
        case: label.to_string(),
        reason: e.to_string(),
    })?;
    let controller = denormalise(&s.controller, sc, spec)?;
    let mut objectives: Vec<(String, f64)> = channels
        .iter()
        .zip(&s.norms)
        .map(|(c, n)| (c.name.clone(), n * c.scale))
        .collect();
    if let Some(dv) = s.damping_value {
        objectives.push(("damping".into(), dv));
    }
    Ok(GlaDesign {
        label: label.to_string(),
        normalised: s.controller.clone(),
        controller,
        f: s.f,
        objectives,
        starts: s.starts.len(),
        iterations: s.starts.iter().map(|r| r.iterations).sum(),
        elapsed: s.elapsed,
    })
}

/// Result of the whole GLA synthesis.
#[derive(Clone, Debug)]
pub struct GlaSynthesis {
    /// Scales shared by every design.
    pub scales: Scales,
    /// Per case designs, in case order.
    pub cases: Vec<GlaDesign>,
    /// The robust controller over all cases.
    pub robust: GlaDesign,
    /// Full-order lower bounds per case (the robust design's is their maximum).
    pub bounds: Vec<LowerBound>,
}

/// Designs one controller per case (middle case first, its neighbours warm-started from it) and the
/// robust controller over all cases (warm-started from the case designs).
pub fn synthesize_gla(
    cases: &[(String, StateSpace<Continuous>)],
    spec: &GlaSpec,
    threads: usize,
    progress: &dyn Fn(&str),
) -> Result<GlaSynthesis, GlaError> {
    if cases.is_empty() {
        return Err(GlaError::Spec("no design cases".into()));
    }
    let mid = cases.len() / 2;
    let sc = scales(&cases[mid].1, spec)?;
    let models: Vec<DesignModel> = cases
        .iter()
        .map(|(l, p)| design_model(l, p, &sc, spec))
        .collect::<Result<_, _>>()?;
    let roll = rolloff_channel(spec).map_err(|e| GlaError::Spec(e.to_string()))?;
    let mut order: Vec<usize> = vec![mid];
    for d in 1..cases.len() {
        if mid + d < cases.len() {
            order.push(mid + d);
        }
        if d <= mid {
            order.push(mid - d);
        }
    }
    let mut designs: Vec<Option<GlaDesign>> = vec![None; cases.len()];
    for (n, &i) in order.iter().enumerate() {
        let mut chs = models[i].channels.clone();
        chs.push(roll.clone());
        let mut starts = vec![static_law_start(
            super::STATIC_AZ_GAIN,
            &sc,
            spec,
            spec.optimiser.seed + i as u64,
        )];
        // Warm start from the nearest designed neighbour.
        if n > 0 {
            let nb = (0..cases.len())
                .filter(|j| designs[*j].is_some())
                .min_by_key(|j| j.abs_diff(i))
                .expect("one designed");
            starts.push(designs[nb].as_ref().expect("designed").normalised.clone());
        }
        progress(&format!(
            "GLA {}: {} starts",
            cases[i].0,
            starts.len() + spec.optimiser.random_starts
        ));
        let d = design(
            &cases[i].0,
            &chs,
            &starts,
            &sc,
            spec,
            spec.optimiser.random_starts,
            threads,
        )?;
        progress(&format!(
            "GLA {}: f = {:.3} ({}) in {:.1} s",
            cases[i].0,
            d.f,
            d.objectives
                .iter()
                .map(|(n, v)| format!("{n} {v:.3}"))
                .collect::<Vec<_>>()
                .join(", "),
            d.elapsed.as_secs_f64()
        ));
        designs[i] = Some(d);
    }
    let cases_out: Vec<GlaDesign> = designs
        .into_iter()
        .map(|d| d.expect("all designed"))
        .collect();
    let mut chs: Vec<Channel> = models.iter().flat_map(|m| m.channels.clone()).collect();
    chs.push(roll);
    let starts: Vec<Controller> = cases_out.iter().map(|d| d.normalised.clone()).collect();
    progress(&format!(
        "GLA robust: {} starts over {} models",
        starts.len(),
        cases.len()
    ));
    let robust = design("robust", &chs, &starts, &sc, spec, 0, threads)?;
    progress(&format!(
        "GLA robust: f = {:.3} in {:.1} s",
        robust.f,
        robust.elapsed.as_secs_f64()
    ));
    // Second pass: each case again from its own design and from the robust one (which is feasible
    // for every case and, designed over all three, often the better start; measured: it raised the
    // 150 g envelope reduction of `matched` above the robust controller's).
    let mut refined = Vec::with_capacity(cases_out.len());
    for (i, d0) in cases_out.into_iter().enumerate() {
        let mut chs = models[i].channels.clone();
        chs.push(rolloff_channel(spec).map_err(|e| GlaError::Spec(e.to_string()))?);
        let starts = [d0.normalised.clone(), robust.normalised.clone()];
        let d = design(&cases[i].0, &chs, &starts, &sc, spec, 0, threads)?;
        progress(&format!(
            "GLA {} (second pass): f = {:.3} (first pass {:.3}) in {:.1} s",
            cases[i].0,
            d.f,
            d0.f,
            d.elapsed.as_secs_f64()
        ));
        refined.push(GlaDesign {
            starts: d.starts + d0.starts,
            iterations: d.iterations + d0.iterations,
            elapsed: d.elapsed + d0.elapsed,
            ..d
        });
    }
    let bounds: Vec<LowerBound> = models.iter().map(lower_bound).collect::<Result<_, _>>()?;
    for (lb, d) in bounds.iter().zip(&refined) {
        progress(&format!(
            "GLA {}: full-order bound {:.3} (objective 1 alone {:.3}), f / bound = {:.2}",
            lb.label,
            lb.bound,
            lb.objective1,
            d.f / lb.bound
        ));
    }
    Ok(GlaSynthesis {
        scales: sc,
        cases: refined,
        robust,
        bounds,
    })
}

/// Full-order analysis of a controller on a plant (physical units).
#[derive(Clone, Debug, Serialize)]
pub struct GlaAnalysis {
    /// Closed loop stable.
    pub stable: bool,
    /// Closed-loop spectral abscissa [1/s].
    pub spectral_abscissa: f64,
    /// Open-loop and closed-loop `d_gust -> WRBM` FRF peaks [N m per m/s].
    pub frf_peak_ol: f64,
    /// Closed-loop peak.
    pub frf_peak_cl: f64,
    /// Frequency of the closed-loop peak [rad/s].
    pub frf_peak_cl_rad_s: f64,
    /// `max_{w <= 1} |G_CL - G_OL| / max_w |G_OL|` for wrbm, theta, q.
    pub lowfreq_change: Vec<(String, f64)>,
    /// `sigma_max(K(j 300)) / max_w sigma_max(K(j w))`.
    pub rolloff_ratio_300: f64,
    /// Smallest damping ratio of the oscillatory closed-loop poles in (1, 20) rad/s.
    pub min_damping_below_20: f64,
    /// Its pole.
    pub min_damping_pole: Option<Pole>,
    /// Closed-loop phugoid (oscillatory pole below 1 rad/s nearest the open loop's).
    pub phugoid_cl: Option<Pole>,
    /// Open-loop phugoid.
    pub phugoid_ol: Option<Pole>,
    /// Controller poles.
    pub controller_poles: Vec<Pole>,
}

/// Closed loop of the full plant with a physical controller: inputs `w_gust`, outputs every plant
/// output (in plant order).
pub fn closed_loop_full(
    plant: &StateSpace<Continuous>,
    k: &StateSpace<Continuous>,
) -> Result<StateSpace<Continuous>, LtiError> {
    let g = plant.input_index(GUST)?;
    let ui: Vec<usize> = k
        .outputs()
        .iter()
        .map(|o| plant.input_index(o))
        .collect::<Result<_, _>>()?;
    let yi: Vec<usize> = k
        .inputs()
        .iter()
        .map(|y| plant.output_index(y))
        .collect::<Result<_, _>>()?;
    let (a, b, c, d) = (plant.a(), plant.b(), plant.c(), plant.d());
    for &y in &yi {
        for &u in &ui {
            if d[(y, u)] != 0.0 {
                return Err(LtiError::Precondition(format!(
                    "plant output '{}' has feedthrough from '{}'",
                    plant.outputs()[y],
                    plant.inputs()[u]
                )));
            }
        }
    }
    let ny_all = c.nrows();
    let b1 = b.columns(g, 1).into_owned();
    let b2 = Mat::from_fn(a.nrows(), ui.len(), |i, j| b[(i, ui[j])]);
    let c2 = Mat::from_fn(yi.len(), a.ncols(), |i, j| c[(yi[i], j)]);
    let d21 = Mat::from_fn(yi.len(), 1, |i, _| d[(yi[i], g)]);
    let d11 = d.columns(g, 1).into_owned();
    let d12 = Mat::from_fn(ny_all, ui.len(), |i, j| d[(i, ui[j])]);
    let gp = GenPlant::new(a.clone(), b1, b2, c.clone(), c2, d11, d12, d21, None)
        .map_err(|e| LtiError::Precondition(e.to_string()))?;
    let ctl = Controller {
        a: k.a().clone(),
        b: k.b().clone(),
        c: k.c().clone(),
        d: k.d().clone(),
    };
    let cl = hinfstruct::closed_loop(&gp, &ctl)?;
    let names: Vec<String> = plant.outputs().to_vec();
    cl.named(&[GUST.to_string()], &names)
}

/// Full-order analysis (acceptance of issue 10).
pub fn analyse(
    plant: &StateSpace<Continuous>,
    k: &StateSpace<Continuous>,
) -> Result<GlaAnalysis, LtiError> {
    let cl = closed_loop_full(plant, k)?;
    let poles_cl = cl.try_poles()?;
    let sa = poles_cl
        .iter()
        .map(|l| l.re)
        .fold(f64::NEG_INFINITY, f64::max);
    let stable = sa < 0.0;
    let grid = crate::model::log_grid(1e-3, 1e3, 1200);
    let gi = plant.input_index(GUST)?;
    let ol = plant.freqresp(&grid);
    let clr = cl.freqresp(&grid);
    let out = |n: &str| plant.output_index(n);
    let iw = out(WRBM)?;
    let mut frf_ol: f64 = 0.0;
    let (mut frf_cl, mut frf_cl_w) = (0.0f64, 0.0);
    for (i, w) in grid.iter().enumerate() {
        frf_ol = frf_ol.max(ol[i][(iw, gi)].norm());
        let v = clr[i][(iw, 0)].norm();
        if v > frf_cl {
            frf_cl = v;
            frf_cl_w = *w;
        }
    }
    let mut lowfreq_change = Vec::new();
    for n in [WRBM, "theta", "q"] {
        let Ok(j) = out(n) else { continue };
        let peak = (0..grid.len())
            .map(|i| ol[i][(j, gi)].norm())
            .fold(0.0, f64::max);
        let ch = (0..grid.len())
            .filter(|&i| grid[i] <= 1.0)
            .map(|i| (clr[i][(j, 0)] - ol[i][(j, gi)]).norm())
            .fold(0.0, f64::max);
        lowfreq_change.push((n.to_string(), ch / peak));
    }
    let kf = k.freqresp(&grid);
    let kpeak = kf.iter().map(sigma_max).fold(0.0, f64::max);
    let k300 = sigma_max(&k.freqresp(&[300.0])[0]);
    let poles: Vec<Pole> = poles_cl.iter().map(|l| Pole::from_complex(*l)).collect();
    let osc = |p: &&Pole| p.im > 1e-9 && p.zeta < 1.0;
    let min_pole = poles
        .iter()
        .filter(osc)
        .filter(|p| p.wn_rad_s > 1.0 && p.wn_rad_s < 20.0)
        .min_by(|a, b| a.zeta.total_cmp(&b.zeta))
        .copied();
    let ol_poles: Vec<Pole> = plant
        .try_poles()?
        .iter()
        .map(|l| Pole::from_complex(*l))
        .collect();
    let phug_ol = ol_poles
        .iter()
        .filter(osc)
        .filter(|p| p.wn_rad_s < 1.0)
        .min_by(|a, b| a.wn_rad_s.total_cmp(&b.wn_rad_s))
        .copied();
    let phug_cl = phug_ol.and_then(|po| {
        poles
            .iter()
            .filter(osc)
            .filter(|p| p.wn_rad_s < 1.0)
            .min_by(|a, b| {
                (a.wn_rad_s - po.wn_rad_s)
                    .abs()
                    .total_cmp(&(b.wn_rad_s - po.wn_rad_s).abs())
            })
            .copied()
    });
    let mut kp: Vec<Pole> = k
        .try_poles()?
        .iter()
        .map(|l| Pole::from_complex(*l))
        .collect();
    kp.sort_by(|a, b| {
        a.wn_rad_s
            .total_cmp(&b.wn_rad_s)
            .then(a.im.total_cmp(&b.im))
    });
    Ok(GlaAnalysis {
        stable,
        spectral_abscissa: sa,
        frf_peak_ol: frf_ol,
        frf_peak_cl: frf_cl,
        frf_peak_cl_rad_s: frf_cl_w,
        lowfreq_change,
        rolloff_ratio_300: if kpeak > 0.0 { k300 / kpeak } else { 0.0 },
        min_damping_below_20: min_pole.map_or(1.0, |p| p.zeta),
        min_damping_pole: min_pole,
        phugoid_cl: phug_cl,
        phugoid_ol: phug_ol,
        controller_poles: kp,
    })
}
