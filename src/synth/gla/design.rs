//! The designs: the physical controller from a normalised one, the structured start from the static
//! law, one structured synthesis over a channel set, and the driver over the cases (per case, then
//! robust, then a second pass per case) with the lower bounds.

use super::design_model::{design_model, DesignModel};
use super::objectives::{damping_constraint, lower_bound, rolloff_channel, LowerBound};
use super::scales::{rows_of, scales, Scales};
use super::spec::GlaSpec;
use super::GlaError;
use crate::lti::{Continuous, LtiError, StateSpace};
use crate::synth::hinfstruct::{self, Channel, Controller};
use std::time::Duration;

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
    /// Starts ended by the wall-clock limit. The iteration limit ends a start at the same point on
    /// every machine; the wall-clock limit does not, so a design it cut short is not reproducible.
    pub timed_out: usize,
}

impl GlaDesign {
    /// The warning for a design the wall-clock limit cut short, if it was.
    pub fn time_warning(&self, spec: &GlaSpec) -> Option<String> {
        (self.timed_out > 0).then(|| {
            format!(
                "warning: GLA {}: {} of {} starts stopped at optimiser.time_limit_s = {} s; the design \
                 depends on this machine's speed (raise the limit)",
                self.label, self.timed_out, self.starts, spec.optimiser.time_limit_s
            )
        })
    }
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
    let s =
        hinfstruct::synthesize(channels, starts, &opts).map_err(|e| GlaError::case(label, e))?;
    let timed_out = s
        .starts
        .iter()
        .filter(|r| r.stop == hinfstruct::Stop::Time)
        .count();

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
        timed_out,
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
            crate::synth::STATIC_AZ_GAIN,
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
        if let Some(w) = d.time_warning(spec) {
            progress(&w);
        }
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
    if let Some(w) = robust.time_warning(spec) {
        progress(&w);
    }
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
        if let Some(w) = d.time_warning(spec) {
            progress(&w);
        }
        refined.push(GlaDesign {
            starts: d.starts + d0.starts,
            iterations: d.iterations + d0.iterations,
            elapsed: d.elapsed + d0.elapsed,
            timed_out: d.timed_out + d0.timed_out,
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
