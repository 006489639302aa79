//! GPU backend: the closed loop of DESIGN.md §3 stepped in f32 by the WGSL compute shader
//! `shaders/step.wgsl`, the twin of [`super::cpu`] (its `step_block`, phase for phase).
//!
//! - The device and the pipelines are created once per run ([`GpuBackend::new`]).
//! - The [`Batch`] is uploaded unchanged in layout, f64 converted to f32: the matrices in one flat
//!   array located by the same [`SysDesc`] offsets, the routing indices, the run parameters. A few
//!   per-column values derived in f64 on the host (`ColAux`: the excitation step, the gust time
//!   offset; `StateLayout`: `exp(-lambda dt) - 1` and `Phi - I` of the switching low-pass for the
//!   delta form) keep the f32 device on the f64 host's step decisions and accuracy.
//! - Two kernels ([`GpuKernel`]) run the same step sequence. `tiled` (default on GPUs): a workgroup of
//!   256 invocations owns a tile of [`TILE`] runs that share one mass trajectory (as the CPU blocks do),
//!   stages every (interpolated) matrix once per step in workgroup memory and applies it to all its
//!   columns. `column` (default on software drivers, where barriers and idle SIMD lanes are costly):
//!   one invocation per run. `GUSTSWEEP_GPU_KERNEL=tiled|column` overrides the choice. State lives in
//!   storage buffers, structure of arrays (`row * n_cols + column`: coalesced).
//! - The time loop is cut into dispatches of a bounded number of steps (see [`steps_per_dispatch`]):
//!   Mesa's software drivers silently stop any invocation after 65,535 loop iterations in total
//!   (DESIGN.md §5.1), and real GPUs' watchdogs dislike long dispatches. A chunk's dispatches go to the
//!   queue in up to 50 command buffers, two in flight, so that the host can report progress without
//!   leaving the device idle; peaks, statuses and selected cases are accumulated on the device and read
//!   back once per chunk.
//! - Batches whose state does not fit one storage binding (`max_storage_buffer_binding_size`, 128 MiB
//!   on the software drivers) are chunked over runs.
//!
//! Files, each importing only those above it: `layout` (the WGSL layout contract: shader source,
//! constants, Pod mirrors, naga guards), `plan` (kernels, columns, state layout, loop budget, chunk
//! capacity, batch checks), this file (the [`GpuBackend`] type), `device` ([`GpuBackend::new`]:
//! adapter, limits, device, pipelines), `submit` (upload, encoding and dispatch, readback, error
//! collection).
//!
//! [`Batch`]: super::Batch
//! [`SysDesc`]: super::batch::SysDesc

mod device;
mod layout;
mod plan;
mod submit;

pub use layout::{STEP_WGSL, TILE};
pub use plan::{
    loop_iterations_per_step, steps_per_dispatch, GpuKernel, LOOP_BUDGET, MAX_STEPS_PER_DISPATCH,
};

use std::sync::{Arc, Mutex};

/// Statistics of one GPU simulation (for run.json and benchmarks).
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct GpuStats {
    /// Kernel used.
    pub kernel: Option<GpuKernel>,
    /// Columns stepped (runs plus tile padding).
    pub columns: usize,
    /// Chunks the batch was cut into (one per storage binding's worth of state).
    pub chunks: usize,
    /// Compute dispatches of the time loop, all chunks together.
    pub dispatches: usize,
    /// Simulation steps per dispatch.
    pub steps_per_dispatch: u32,
}

/// The GPU backend: one device, one queue and the compute pipelines of `shaders/step.wgsl`, created
/// once per run.
pub struct GpuBackend {
    device: wgpu::Device,
    queue: wgpu::Queue,
    info: wgpu::AdapterInfo,
    limits: wgpu::Limits,
    layout: wgpu::BindGroupLayout,
    init: wgpu::ComputePipeline,
    step: wgpu::ComputePipeline,
    step_col: wgpu::ComputePipeline,
    finish: wgpu::ComputePipeline,
    kernel: GpuKernel,
    errors: Arc<Mutex<Vec<String>>>,
}

impl std::fmt::Debug for GpuBackend {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("GpuBackend")
            .field("adapter", &self.info.name)
            .field("backend", &self.info.backend)
            .finish()
    }
}

impl GpuBackend {
    /// The kernel [`GpuBackend::simulate`] uses: `column` on software drivers, `tiled` on GPUs, unless
    /// `GUSTSWEEP_GPU_KERNEL` names one.
    pub fn kernel(&self) -> GpuKernel {
        self.kernel
    }

    /// Chooses the kernel for the following simulations.
    pub fn set_kernel(&mut self, kernel: GpuKernel) {
        self.kernel = kernel;
    }

    /// Name of the adapter (e.g. `NVIDIA H100 80GB HBM3`, `llvmpipe (LLVM 15.0.6, 256 bits)`).
    pub fn adapter_name(&self) -> String {
        self.info.name.clone()
    }

    /// Graphics API and driver, e.g. `Vulkan, llvmpipe, Mesa 22.3.6 (LLVM 15.0.6)`.
    pub fn driver(&self) -> String {
        format!(
            "{:?}, {}, {}",
            self.info.backend, self.info.driver, self.info.driver_info
        )
    }

    /// Kind of device: `discrete`, `integrated`, `virtual`, `cpu` (a software driver) or `other`.
    pub fn device_kind(&self) -> &'static str {
        match self.info.device_type {
            wgpu::DeviceType::DiscreteGpu => "discrete",
            wgpu::DeviceType::IntegratedGpu => "integrated",
            wgpu::DeviceType::VirtualGpu => "virtual",
            wgpu::DeviceType::Cpu => "cpu",
            wgpu::DeviceType::Other => "other",
        }
    }

    /// Largest storage binding the device was created with, in bytes (state chunks are cut to fit it).
    pub fn max_binding_bytes(&self) -> u64 {
        self.limits
            .max_storage_buffer_binding_size
            .min(self.limits.max_buffer_size)
    }
}
