//! The main job as the library sees it (DESIGN.md §3–§4): a validated sweep specification and a
//! bundle become a [`Plan`] — scenarios → runs, each run knowing its scenario and the open-loop run
//! of the same scenario that its reduction is measured against — the plan's batches run on a
//! backend (runs under the robust controller in a batch of their own), and the outputs become the
//! rows, histories and run information that `report` writes. The CLI only parses arguments and
//! prints.

use crate::bundle::Bundle;
use crate::engine::batch::NO_CASE;
use crate::engine::Precision;
use crate::engine::{
    build_batch, run_backend, Backend, Batch, CpuBackend, EngineError, RunEnv, RunHistory, RunMode,
    RunOutput, RunSpec, RunStatus, SimSettings, UsedBackend,
};
use crate::error::Error;
use crate::report::{History, RunInfo, ScenarioRow};
use crate::scenario::{self, ControllerMode, Scenario, Shard, SweepSpec};
use std::sync::atomic::AtomicUsize;

/// The engine's simulation settings of a sweep specification.
fn sim_settings(spec: &SweepSpec, bundle: &Bundle) -> SimSettings {
    SimSettings {
        dt_s: spec.dt_s,
        duration_s: spec.duration_for(bundle.airspeed_mps),
        t_gust_s: spec.t_gust_s,
        exc_u_ail_rad: spec.excitation.u_ail_step_rad,
        exc_t_s: spec.excitation.t_step_s,
        exc_period_s: spec.excitation.square_period_s,
        defl_limit_rad: spec.limits.deflection_rad,
        rate_limit_rad_s: spec.limits.rate_rad_s,
        noise: spec.env.noise.clone(),
    }
}

/// Cache key of the frequency-domain rms: (mass label, mode label, sigma bits, L bits).
type PsdKey = (String, String, u64, u64);

/// One run of a plan.
#[derive(Clone, Debug)]
pub struct PlannedRun {
    /// Index of its scenario in [`Plan::scenarios`].
    pub scenario: usize,
    /// Its controller mode.
    pub mode: ControllerMode,
    /// Index in [`Plan::runs`] of the open-loop run of the same scenario (the reference of the
    /// reduction; the run itself when it is open loop).
    pub open_loop: usize,
    /// What the engine steps.
    pub spec: RunSpec,
}

/// Everything a sweep needs, validated: every scenario runs open loop and under every mode.
pub struct Plan {
    /// The bundle.
    pub bundle: Bundle,
    /// SHA-256 of the bundle's JSON text as read.
    pub bundle_sha: String,
    /// The sweep specification.
    pub spec: SweepSpec,
    /// The scenarios of this run (this shard).
    pub scenarios: Vec<Scenario>,
    /// Controller modes, open loop first.
    pub modes: Vec<ControllerMode>,
    /// The runs, scenario-major in mode order.
    pub runs: Vec<PlannedRun>,
    /// Simulation settings.
    pub sim: SimSettings,
    /// The shard, when this is one.
    pub shard: Option<Shard>,
    /// Scenario ids whose time histories are recorded.
    pub histories: Vec<usize>,
    /// SHA-256 of the whole grid before sharding ([`grid_sha256`]).
    pub grid_sha256: String,
}

/// SHA-256 (hex) of a whole scenario grid: every scenario (id, H, amplitude, mass trajectory),
/// the controller modes and the simulation settings, one line each in a fixed text form, so
/// shards of one run agree on it and shards of different grids do not.
pub fn grid_sha256(
    scenarios: &[Scenario],
    modes: &[ControllerMode],
    sim: &SimSettings,
    labels: &[String],
    load: &str,
) -> String {
    use sha2::{Digest, Sha256};
    let mut h = Sha256::new();
    for s in scenarios {
        h.update(format!(
            "{},{:?},{},{:?},{}",
            s.id,
            s.hgust_m,
            s.amplitude.label(),
            s.amplitude_mps,
            s.mass.label(labels)
        ));
        // The environment only when there is one, so that quiet grids keep their hashes.
        if !s.env.is_quiet() {
            h.update(format!(",{},seed {}", s.env.label(), s.env.seed));
        }
        h.update("\n");
    }
    let modes: Vec<String> = modes.iter().map(|m| m.label(labels)).collect();
    // The square-wave period only when there is one, so that grids with a step keep their hashes.
    let mut sim_text = format!("{sim:?}");
    if sim.exc_period_s == 0.0 {
        sim_text = sim_text.replace(", exc_period_s: 0.0", "");
    }
    h.update(format!("modes {}\n{sim_text}\n", modes.join(",")));
    // The load only when it is not the default, so that WRBM grids keep their hashes.
    if load != crate::signals::WRBM {
        h.update(format!("load {load}\n"));
    }
    h.finalize().iter().map(|b| format!("{b:02x}")).collect()
}

/// The engine's mode of a controller mode.
fn run_mode(m: &ControllerMode) -> RunMode {
    match m {
        ControllerMode::OpenLoop => RunMode::OpenLoop,
        ControllerMode::Matched => RunMode::Matched,
        ControllerMode::Mmac => RunMode::Mmac,
        ControllerMode::Fixed(c) => RunMode::Fixed(*c),
        // Run as `matched` on a copy of the bundle whose every case holds the robust controller
        // (see `Plan::batches`): the engines need no mode of their own for it.
        ControllerMode::Robust => RunMode::Matched,
    }
}

/// The batches of a plan: the main one, and the robust-controller runs on a copy of the bundle
/// whose every case holds the robust controller; `main_idx` / `robust_idx` map their runs back to
/// [`Plan::runs`].
pub struct Batches {
    /// Every run except the robust-controller ones.
    pub main: Batch,
    /// Indices in [`Plan::runs`] of the runs of `main`.
    pub main_idx: Vec<usize>,
    /// The robust-controller runs, if any.
    pub robust: Option<Batch>,
    /// Indices in [`Plan::runs`] of the runs of `robust`.
    pub robust_idx: Vec<usize>,
}

/// The outputs of a plan's runs, in [`Plan::runs`] order.
pub struct Outputs {
    /// One output per run.
    pub runs: Vec<RunOutput>,
    /// Recorded histories, `run` an index in [`Plan::runs`], sorted by it.
    pub histories: Vec<RunHistory>,
    /// What actually ran.
    pub used: UsedBackend,
}

impl Plan {
    /// Expands the grid (this shard of it), pairs every run with its scenario's open-loop run, and
    /// checks the recorded histories and the memory the engine would need. Errors are bad input.
    pub fn new(
        bundle: Bundle,
        bundle_sha: String,
        spec: SweepSpec,
        shard: Option<Shard>,
        histories: Vec<usize>,
    ) -> Result<Plan, Error> {
        scenario::check_grid_size(&spec, shard.as_ref().map_or(1, |s| s.n)).map_err(Error::bad)?;
        let mut scenarios = scenario::expand(&spec, bundle.airspeed_mps);
        // Every scenario runs open loop (the reference for the reduction) and under every mode.
        let modes = spec.run_modes();
        let sim = sim_settings(&spec, &bundle);
        let grid_sha = grid_sha256(
            &scenarios,
            &modes,
            &sim,
            &bundle.case_labels(),
            &bundle.load_output,
        );
        if let Some(sh) = shard {
            scenarios = scenario::shard(&scenarios, sh.k, sh.n).map_err(Error::bad)?;
        }
        if scenarios.is_empty() {
            return Err(Error::bad(
                "the scenario grid (or this shard of it) is empty",
            ));
        }
        let ol = modes
            .iter()
            .position(|m| *m == ControllerMode::OpenLoop)
            .ok_or_else(|| Error::bad("the controller modes must include open-loop"))?;
        let case_kg = bundle.case_masses_kg();
        let nm = modes.len();
        let mut runs = Vec::with_capacity(scenarios.len() * nm);
        for (si, s) in scenarios.iter().enumerate() {
            for m in &modes {
                runs.push(PlannedRun {
                    scenario: si,
                    mode: *m,
                    open_loop: si * nm + ol,
                    spec: RunSpec {
                        hgust_m: s.hgust_m,
                        amplitude_mps: s.amplitude_mps,
                        mass: s.mass.mass_spec(&case_kg),
                        mode: run_mode(m),
                        env: RunEnv {
                            seed: s.env.seed,
                            noise_scale: s.env.noise_factor,
                            turb_sigma_mps: s.env.turb_sigma_mps,
                            turb_scale_m: s.env.turb_scale_m,
                        },
                    },
                });
            }
        }
        for id in &histories {
            if !scenarios.iter().any(|sc| sc.id == *id) {
                return Err(Error::bad(format!(
                    "--histories: scenario {id} is not in this grid (or shard)"
                )));
            }
        }
        let plan = Plan {
            bundle,
            bundle_sha,
            spec,
            scenarios,
            modes,
            runs,
            sim,
            shard,
            histories,
            grid_sha256: grid_sha,
        };
        plan.check_memory()?;
        Ok(plan)
    }

    /// Refuses a grid whose states, outputs and histories would not fit the engine's memory budget.
    fn check_memory(&self) -> Result<(), Error> {
        let b = &self.bundle;
        let n_x = b.mass_grid.first().map_or(0, |g| g.plant.n_states());
        let per_run: usize = n_x
            + b.cases
                .iter()
                .map(|c| c.mdf.as_ref().map_or(0, |q| q.n_states() + 3))
                .sum::<usize>()
            + b.cases
                .iter()
                .map(|c| c.controller.as_ref().map_or(0, |k| k.n_states()))
                .sum::<usize>();
        scenario::check_memory(
            &scenario::GridSize {
                n_runs: self.runs.len(),
                states_per_run: per_run,
                n_steps: self.spec.n_steps(b.airspeed_mps),
                per_run_step_values: 0,
                history_runs: self.histories.len() * self.modes.len(),
                history_columns: 5 + 3 * b.cases.len(),
            },
            scenario::DEFAULT_MEMORY_LIMIT_BYTES,
        )
        .map(|_| ())
        .map_err(Error::bad)
    }

    /// Builds the batches (errors are bad input: a bundle the engine cannot step as asked).
    pub fn batches(&self) -> Result<Batches, Error> {
        let is_robust = |i: &usize| self.runs[*i].mode == ControllerMode::Robust;
        let main_idx: Vec<usize> = (0..self.runs.len()).filter(|i| !is_robust(i)).collect();
        let robust_idx: Vec<usize> = (0..self.runs.len()).filter(is_robust).collect();
        let pick =
            |idx: &[usize]| -> Vec<RunSpec> { idx.iter().map(|&i| self.runs[i].spec).collect() };
        let main = build_batch(&self.bundle, &pick(&main_idx), &self.sim).map_err(Error::bad)?;
        let robust = if robust_idx.is_empty() {
            None
        } else {
            let mut rb = self.bundle.clone();
            let k = rb.robust_controller.clone();
            for c in &mut rb.cases {
                c.controller.clone_from(&k);
                c.mdf = None;
            }
            Some(build_batch(&rb, &pick(&robust_idx), &self.sim).map_err(Error::bad)?)
        };
        Ok(Batches {
            main,
            main_idx,
            robust,
            robust_idx,
        })
    }

    /// Runs the batches on `backend` (`cpu` configures the CPU backend), counting finished runs in
    /// `done`; the outputs come back in [`Plan::runs`] order.
    pub fn execute(
        &self,
        batches: &Batches,
        backend: &Backend,
        cpu: &CpuBackend,
        precision: Precision,
        done: &AtomicUsize,
    ) -> Result<Outputs, EngineError> {
        let wants_history = |ri: usize| {
            self.histories
                .contains(&self.scenarios[self.runs[ri].scenario].id)
        };
        let history_of = |idx: &[usize]| -> Vec<usize> {
            (0..idx.len()).filter(|j| wants_history(idx[*j])).collect()
        };
        let (o, mut h, used) = run_backend(
            backend,
            cpu,
            &batches.main,
            precision,
            &history_of(&batches.main_idx),
            done,
        )?;
        for hh in &mut h {
            hh.run = batches.main_idx[hh.run];
        }
        let Some(rb) = &batches.robust else {
            return Ok(Outputs {
                runs: o,
                histories: h,
                used,
            });
        };
        let (ro, rh, _) = run_backend(
            backend,
            cpu,
            rb,
            precision,
            &history_of(&batches.robust_idx),
            done,
        )?;
        let mut all = vec![None; self.runs.len()];
        for (j, v) in o.into_iter().enumerate() {
            all[batches.main_idx[j]] = Some(v);
        }
        for (j, v) in ro.into_iter().enumerate() {
            all[batches.robust_idx[j]] = Some(v);
        }
        for mut hh in rh {
            hh.run = batches.robust_idx[hh.run];
            h.push(hh);
        }
        h.sort_by_key(|hh| hh.run);
        Ok(Outputs {
            runs: all.into_iter().map(|v| v.expect("every run ran")).collect(),
            histories: h,
            used,
        })
    }

    /// The result rows: one per scenario and mode, with the open-loop peak of the same scenario.
    pub fn rows(&self, batches: &Batches, outputs: &[RunOutput]) -> Vec<ScenarioRow> {
        let labels = self.bundle.case_labels();
        let case_kg = self.bundle.case_masses_kg();
        let t_gust = batches
            .main
            .runs
            .first()
            .map_or(self.spec.t_gust_s, |r| r.t_gust_s);
        let mut rows = Vec::with_capacity(self.runs.len());
        let mut psd_cache = Vec::new();
        for (ri, run) in self.runs.iter().enumerate() {
            let s = &self.scenarios[run.scenario];
            let m = &run.mode;
            let o = &outputs[ri];
            let ol = &outputs[run.open_loop];
            // A diverged run was stopped: its peaks and rms are not figures of the scenario, so
            // they are written NaN (as the envelope counts them), not the 0 of a run stopped early.
            let figure = |r: &RunOutput, x: f64| {
                if r.run_status() == RunStatus::Diverged {
                    f64::NAN
                } else {
                    x
                }
            };
            let peak = figure(o, o.wrbm_peak_pos_nm.max(o.wrbm_peak_neg_nm));
            let peak_ol = figure(ol, ol.wrbm_peak_pos_nm.max(ol.wrbm_peak_neg_nm));
            let ok = o.run_status() == RunStatus::Ok && ol.run_status() == RunStatus::Ok;
            rows.push(ScenarioRow {
                scenario: s.id,
                hgust_m: s.hgust_m,
                amplitude_mps: s.amplitude_mps,
                amplitude_spec: s.amplitude.label(),
                mass_trajectory: s.mass.label(&labels),
                tip_mass_at_gust_kg: s.mass.tip_mass_at(t_gust, &case_kg),
                controller: m.label(&labels),
                wrbm_peak_nm: peak,
                wrbm_peak_pos_nm: figure(o, o.wrbm_peak_pos_nm),
                wrbm_peak_neg_nm: figure(o, -o.wrbm_peak_neg_nm),
                wrbm_peak_ol_nm: peak_ol,
                reduction_pct: if ok && peak_ol > 0.0 {
                    100.0 * (1.0 - peak / peak_ol)
                } else {
                    f64::NAN
                },
                case_selected_at_gust: if o.case_at_gust == NO_CASE || *m == ControllerMode::Robust
                {
                    String::new()
                } else {
                    labels
                        .get(o.case_at_gust as usize)
                        .cloned()
                        .unwrap_or_default()
                },
                status: o.run_status(),
                seed: s.env.seed,
                noise_factor: s.env.noise_factor,
                turb_sigma_mps: s.env.turb_sigma_mps,
                turb_scale_m: s.env.turb_scale_m,
                wrbm_rms_nm: figure(o, o.wrbm_rms_nm),
                wrbm_rms_ol_nm: figure(ol, ol.wrbm_rms_nm),
                wrbm_rms_psd_nm: self.psd_rms(s, m, &mut psd_cache),
            });
        }
        rows
    }

    /// The rms of the load for a scenario's turbulence alone, from the frequency response
    /// (`turbulence::rms_response`) of the open loop or of the continuous closed loop with the
    /// mode's controller (matched, fixed, robust; not mmac, whose blend is not linear), for a
    /// constant mass at a continuous grid plant; NaN otherwise. Cached per (mass, mode, sigma, L).
    fn psd_rms(&self, s: &Scenario, m: &ControllerMode, cache: &mut Vec<(PsdKey, f64)>) -> f64 {
        let e = &s.env;
        if e.turb_sigma_mps == 0.0 {
            return f64::NAN;
        }
        let case_kg = self.bundle.case_masses_kg();
        let spec = s.mass.mass_spec(&case_kg);
        if spec.duration_s > 0.0 && spec.from_kg != spec.to_kg {
            return f64::NAN;
        }
        let labels = self.bundle.case_labels();
        let key = (
            s.mass.label(&labels),
            m.label(&labels),
            e.turb_sigma_mps.to_bits(),
            e.turb_scale_m.to_bits(),
        );
        if let Some((_, v)) = cache.iter().find(|(k, _)| *k == key) {
            return *v;
        }
        let v = self
            .bundle
            .mass_grid
            .iter()
            .find(|g| (g.tip_mass_kg - spec.from_kg).abs() <= crate::bundle::MASS_TOLERANCE_KG)
            .and_then(|g| g.plant.continuous())
            .and_then(|p| {
                let vk =
                    crate::turbulence::VonKarman::new(e.turb_sigma_mps, e.turb_scale_m).ok()?;
                let controller = match m {
                    ControllerMode::OpenLoop => None,
                    ControllerMode::Matched => Some(
                        &self.bundle.cases[crate::trajectory::nearest_case(spec.from_kg, &case_kg)]
                            .controller,
                    ),
                    ControllerMode::Fixed(c) => Some(&self.bundle.cases[*c].controller),
                    ControllerMode::Robust => Some(&self.bundle.robust_controller),
                    ControllerMode::Mmac => return None,
                };
                let closed;
                let sys = match controller {
                    None => p,
                    Some(k) => {
                        let k = k.as_ref()?.continuous()?;
                        closed = crate::synth::gla::closed_loop_full(p, k).ok()?;
                        &closed
                    }
                };
                crate::turbulence::rms_response(
                    sys,
                    crate::signals::GUST_INPUT,
                    &self.bundle.load_output,
                    &vk,
                    self.bundle.airspeed_mps,
                )
                .ok()
            })
            .unwrap_or(f64::NAN);
        cache.push((key, v));
        v
    }

    /// The recorded histories as `histories.csv` columns. Every history has the same columns:
    /// runs without MDFs (the robust controller's batch) get the residual and switching columns of
    /// the others filled with NaN (they have none), so a robust run's history sits beside the rest.
    pub fn histories(&self, histories: Vec<RunHistory>) -> Vec<History> {
        let labels = self.bundle.case_labels();
        let n_r = histories.iter().map(|h| h.r.len()).max().unwrap_or(0);
        let n_re = histories.iter().map(|h| h.r_e.len()).max().unwrap_or(0);
        let n_s = histories.iter().map(|h| h.s.len()).max().unwrap_or(0);
        histories
            .into_iter()
            .map(|mut h| {
                let nan = vec![f64::NAN; h.t_s.len()];
                h.r.resize(n_r, nan.clone());
                h.r_e.resize(n_re, nan.clone());
                h.s.resize(n_s, nan.clone());
                for v in h.r.iter_mut().chain(&mut h.r_e).chain(&mut h.s) {
                    if v.is_empty() {
                        v.clone_from(&nan);
                    }
                }
                let run = &self.runs[h.run];
                let mut columns = vec![
                    ("tip_mass_kg".to_string(), h.tip_mass_kg),
                    ("w_gust_mps".to_string(), h.w_gust_mps),
                    ("wrbm_nm".to_string(), h.wrbm_nm),
                    ("u_ail_rad".to_string(), h.u_ail_rad),
                    ("u_rud_rad".to_string(), h.u_rud_rad),
                ];
                for (i, v) in h.r.into_iter().enumerate() {
                    columns.push((format!("r_{}", i + 1), v));
                }
                for (i, v) in h.r_e.into_iter().enumerate() {
                    columns.push((format!("re_{}", i + 1), v));
                }
                for (i, v) in h.s.into_iter().enumerate() {
                    columns.push((format!("s_{}", i + 1), v));
                }
                History {
                    scenario: self.scenarios[run.scenario].id,
                    controller: run.mode.label(&labels),
                    t_s: h.t_s,
                    columns,
                }
            })
            .collect()
    }

    /// The unit of the load: N m for the WRBM, else what the bundle's provenance records for that
    /// output (`signals.<name>.unit`, written by `sweep import`), else empty.
    fn load_unit(&self) -> String {
        let load = &self.bundle.load_output;
        if load == crate::signals::WRBM {
            return "N m".into();
        }
        self.bundle
            .provenance
            .extra
            .get("signals")
            .and_then(|s| s.get(load))
            .and_then(|s| s.get("unit"))
            .and_then(|u| u.as_str())
            .unwrap_or_default()
            .to_string()
    }

    /// `run.json` of this plan's run: what ran, on how many threads, in how long.
    pub fn run_info(
        &self,
        batches: &Batches,
        used: &UsedBackend,
        rows: &[ScenarioRow],
        threads: usize,
        wall_s: f64,
    ) -> RunInfo {
        let run_steps =
            batches.main.run_steps() + batches.robust.as_ref().map_or(0, |b| b.run_steps());
        RunInfo {
            version: env!("CARGO_PKG_VERSION").to_string(),
            bundle_name: self.bundle.name.clone(),
            bundle_sha256: self.bundle_sha.clone(),
            grid_sha256: self.grid_sha256.clone(),
            load: self.bundle.load_output.clone(),
            load_unit: self.load_unit(),
            backend: used.backend.clone(),
            adapter: used.adapter.clone(),
            driver: used.driver.clone(),
            precision: used.precision.label().to_string(),
            dt_s: self.sim.dt_s,
            // Rounded to 1e-9 deg: 3 deg, not the 3.0000000000000004 of deg -> rad -> deg.
            excitation_u_ail_deg: (self.sim.exc_u_ail_rad.to_degrees() * 1e9).round() / 1e9,
            excitation_t_s: self.sim.exc_t_s,
            excitation_period_s: self.sim.exc_period_s,
            steps: u64::from(batches.main.header.n_steps),
            n_scenarios: self.scenarios.len(),
            n_runs: self.runs.len(),
            threads,
            shard: self.shard.map(|s| s.to_string()),
            wall_time_s: wall_s,
            scenario_steps_per_s: run_steps as f64 / wall_s.max(1e-9),
            n_flagged: rows.iter().filter(|r| r.status != RunStatus::Ok).count(),
            files: Vec::new(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::engine::batch::status;
    use crate::scenario::MassTrajectory;

    /// A diverged run's row carries NaN peaks and rms (the envelope's reading of it), not the
    /// zeros of a run stopped before the gust; the other runs of its scenario keep their figures
    /// and name the diverged open loop's peak NaN.
    #[test]
    fn diverged_rows_carry_nan_peaks() {
        let bundle = crate::synth::reference_bundle().unwrap();
        let mut spec = SweepSpec::defaults(bundle.cases.len(), vec![ControllerMode::Matched]);
        spec.hgust_m = vec![8.0];
        spec.masses = vec![MassTrajectory::Case(0)];
        let plan = Plan::new(bundle, String::new(), spec, None, Vec::new()).unwrap();
        let batches = plan.batches().unwrap();
        assert_eq!(plan.runs.len(), 2);
        let ok = RunOutput {
            wrbm_peak_pos_nm: 200.0,
            wrbm_peak_neg_nm: 150.0,
            wrbm_rms_nm: 40.0,
            status: status::OK,
            ..RunOutput::default()
        };
        let diverged = RunOutput {
            status: status::DIVERGED,
            ..RunOutput::default()
        };
        let rows = plan.rows(&batches, &[ok, diverged]);
        assert_eq!(rows[0].wrbm_peak_nm, 200.0);
        assert_eq!(rows[1].status, RunStatus::Diverged);
        for x in [
            rows[1].wrbm_peak_nm,
            rows[1].wrbm_peak_pos_nm,
            rows[1].wrbm_peak_neg_nm,
            rows[1].wrbm_rms_nm,
            rows[1].reduction_pct,
        ] {
            assert!(x.is_nan(), "{:?}", rows[1]);
        }
        assert_eq!(rows[1].wrbm_peak_ol_nm, 200.0);
        let rows = plan.rows(&batches, &[diverged, ok]);
        assert!(rows[0].wrbm_peak_nm.is_nan() && rows[1].wrbm_peak_ol_nm.is_nan());
        assert!(rows[1].wrbm_rms_ol_nm.is_nan() && rows[1].reduction_pct.is_nan());
        assert_eq!(rows[1].wrbm_peak_nm, 200.0);
    }
}
