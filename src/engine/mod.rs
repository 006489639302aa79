//! The simulation engine: one narrow backend interface, a CPU backend (the reference) and a GPU backend,
//! both stepping the same [`Batch`] (DESIGN.md §5).
//!
//! The engine chooses no physics: it steps the discrete systems it is given (plant per mass-grid point,
//! MDFs, evaluators, switching, controllers) and measures WRBM peaks.

pub mod batch;
pub mod build;
pub mod cpu;
pub mod dense;
pub mod evaluator;
#[cfg(feature = "gpu")]
pub mod gpu;
pub mod noise;

pub use batch::{Batch, RunMode, RunOutput, RunParams, RunStatus};
pub use build::{build_batch, MassSpec, RunEnv, RunSpec, SensorNoise, SimSettings};
pub use cpu::{CpuBackend, CpuResult, Real, RunHistory};

/// Floating-point precision of the time stepping.
#[derive(Copy, Clone, Debug, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Precision {
    /// Double precision (the reference).
    F64,
    /// Single precision (the fast path, and what the GPU computes).
    F32,
}

impl Precision {
    /// Name written in run.json.
    pub fn label(self) -> &'static str {
        match self {
            Precision::F64 => "f64",
            Precision::F32 => "f32",
        }
    }
}

/// Errors of the engine: a bundle or grid that cannot be simulated as asked.
#[derive(Debug, thiserror::Error)]
pub enum EngineError {
    /// A system of the bundle cannot be used (names the system and the reason).
    #[error("{system}: {reason}")]
    System {
        /// Which system, e.g. `cases[1].mdf` or `mass_grid[3]`.
        system: String,
        /// What is wrong.
        reason: String,
    },
    /// A run asks for something the bundle cannot provide.
    #[error("{0}")]
    Run(String),
    /// A numerical routine failed while preparing the batch.
    #[error("{context}: {source}")]
    Lti {
        /// What was being done.
        context: String,
        /// The underlying error.
        source: crate::lti::LtiError,
    },
    /// The GPU backend could not run.
    #[error("GPU backend: {0}")]
    Gpu(String),
    /// A broken internal contract (a bug).
    #[error("internal error: {0}")]
    Internal(String),
}

/// The backend a sweep runs on, chosen once per run.
pub enum Backend {
    /// The CPU backend.
    Cpu,
    /// The GPU backend.
    #[cfg(feature = "gpu")]
    Gpu(Box<gpu::GpuBackend>),
}

/// What actually ran, for run.json.
#[derive(Clone, Debug)]
pub struct UsedBackend {
    /// `cpu` or `gpu`.
    pub backend: String,
    /// Adapter name (GPU) or CPU description.
    pub adapter: String,
    /// Driver (GPU) or thread count (CPU).
    pub driver: String,
    /// Precision the runs were stepped in.
    pub precision: Precision,
}

/// Backend selection (`--backend`).
#[derive(Copy, Clone, Debug, PartialEq, Eq)]
pub enum BackendChoice {
    /// GPU if an adapter exists, else the CPU (with one line on stderr).
    Auto,
    /// The CPU backend (rayon).
    Cpu,
    /// The GPU backend (wgpu); an error if no adapter exists.
    Gpu,
}

/// Picks the backend: `auto` uses a hardware GPU adapter when there is one and otherwise the CPU, with
/// one line on stderr (unless `quiet`); `gpu` uses any adapter, software drivers included, and is an
/// error without one.
pub fn select_backend(choice: BackendChoice, quiet: bool) -> Result<Backend, EngineError> {
    match choice {
        BackendChoice::Cpu => Ok(Backend::Cpu),
        #[cfg(feature = "gpu")]
        BackendChoice::Gpu => gpu::GpuBackend::new().map(|g| Backend::Gpu(Box::new(g))),
        #[cfg(not(feature = "gpu"))]
        BackendChoice::Gpu => Err(EngineError::Gpu(
            "this build has no GPU backend (built without feature `gpu`)".into(),
        )),
        #[cfg(feature = "gpu")]
        BackendChoice::Auto => {
            match gpu::GpuBackend::new() {
                // A software rasteriser (lavapipe, llvmpipe) runs the shaders correctly but about as fast
                // as one CPU core: `auto` prefers the CPU backend then; `--backend gpu` still uses it.
                Ok(g) if g.device_kind() == "cpu" => {
                    if !quiet {
                        eprintln!("note: the only GPU adapter is a software driver ({}); running on the CPU", g.adapter_name());
                    }
                    Ok(Backend::Cpu)
                }
                Ok(g) => Ok(Backend::Gpu(Box::new(g))),
                Err(e) => {
                    if !quiet {
                        eprintln!("note: {e}; running on the CPU");
                    }
                    Ok(Backend::Cpu)
                }
            }
        }
        #[cfg(not(feature = "gpu"))]
        BackendChoice::Auto => {
            let _ = quiet;
            Ok(Backend::Cpu)
        }
    }
}

/// Runs a batch on the chosen backend. Histories are always computed by the CPU backend (on a batch of
/// just the requested runs), so the GPU never has to stream per-step data back.
pub fn run_backend(
    backend: &Backend,
    cpu: &CpuBackend,
    batch: &Batch,
    precision: Precision,
    history_runs: &[usize],
    progress: &std::sync::atomic::AtomicUsize,
) -> Result<(Vec<RunOutput>, Vec<RunHistory>, UsedBackend), EngineError> {
    match backend {
        Backend::Cpu => {
            let r = match precision {
                Precision::F64 => {
                    cpu.simulate_with_progress::<f64>(batch, history_runs, Some(progress))?
                }
                Precision::F32 => {
                    cpu.simulate_with_progress::<f32>(batch, history_runs, Some(progress))?
                }
            };
            let used = UsedBackend {
                backend: "cpu".into(),
                adapter: format!(
                    "{} {} ({} threads, {} plants)",
                    std::env::consts::ARCH,
                    dense::kernel_target(),
                    cpu.threads,
                    if cpu.structured {
                        "block-diagonal"
                    } else {
                        "dense"
                    }
                ),
                driver: "rayon".into(),
                precision,
            };
            Ok((r.outputs, r.histories, used))
        }
        #[cfg(feature = "gpu")]
        Backend::Gpu(g) => {
            let (outputs, _) = g.simulate_with_stats(batch, None, Some(progress))?;
            let histories = if history_runs.is_empty() {
                Vec::new()
            } else {
                let mut sub = batch.clone();
                sub.runs = history_runs.iter().map(|&r| batch.runs[r]).collect();
                sub.header.n_runs = u32::try_from(sub.runs.len())
                    .map_err(|_| EngineError::Internal("runs".into()))?;
                let idx: Vec<usize> = (0..sub.runs.len()).collect();
                let mut h = cpu.simulate::<f32>(&sub, &idx)?.histories;
                for (hh, &r) in h.iter_mut().zip(history_runs) {
                    hh.run = r;
                }
                h
            };
            let used = UsedBackend {
                backend: "gpu".into(),
                adapter: g.adapter_name(),
                driver: g.driver(),
                precision: Precision::F32,
            };
            Ok((outputs, histories, used))
        }
    }
}
