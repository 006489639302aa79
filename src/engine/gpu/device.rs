//! Device set-up, once per run: adapter selection (ranked real GPUs first, software drivers last),
//! the limits the shader needs, the device with its uncaptured-error sink, the compute pipelines of
//! `shaders/step.wgsl`, and the default kernel.

use super::layout::{Dispatch, N_STORAGE_BUFFERS, STEP_WGSL, WG_SIZE, WORKGROUP_BYTES};
use super::plan::GpuKernel;
use super::GpuBackend;
use crate::engine::EngineError;
use std::sync::{Arc, Mutex};

/// Limits the shader needs, with the largest storage bindings and buffers the adapter allows.
fn required_limits(adapter: &wgpu::Limits) -> wgpu::Limits {
    let mut l = wgpu::Limits::downlevel_defaults();
    l.max_storage_buffers_per_shader_stage = N_STORAGE_BUFFERS;
    l.max_compute_workgroup_storage_size =
        l.max_compute_workgroup_storage_size.max(WORKGROUP_BYTES);
    l.max_compute_invocations_per_workgroup = l.max_compute_invocations_per_workgroup.max(WG_SIZE);
    l.max_compute_workgroup_size_x = l.max_compute_workgroup_size_x.max(WG_SIZE);
    l.max_storage_buffer_binding_size = adapter.max_storage_buffer_binding_size;
    l.max_buffer_size = adapter.max_buffer_size;
    l.max_compute_workgroups_per_dimension = adapter.max_compute_workgroups_per_dimension;
    l
}

/// Preference order of adapter kinds: real GPUs first, software rasterisers last.
fn rank(info: &wgpu::AdapterInfo) -> (u8, u8) {
    let kind = match info.device_type {
        wgpu::DeviceType::DiscreteGpu => 0,
        wgpu::DeviceType::IntegratedGpu => 1,
        wgpu::DeviceType::VirtualGpu => 2,
        wgpu::DeviceType::Other => 3,
        wgpu::DeviceType::Cpu => 4,
    };
    let api = match info.backend {
        wgpu::Backend::Vulkan | wgpu::Backend::Metal | wgpu::Backend::Dx12 => 0,
        _ => 1,
    };
    (kind, api)
}

pub(super) fn gpu_err(context: &str, e: impl std::fmt::Display) -> EngineError {
    EngineError::Gpu(format!("{context}: {e}"))
}

impl GpuBackend {
    /// Finds the best adapter that can run the shader (discrete, then integrated, ... then software;
    /// `WGPU_BACKEND` restricts the APIs searched), creates the device and compiles the pipelines.
    /// Without a usable adapter it returns `EngineError::Gpu("no GPU adapter found ...")` at once.
    pub fn new() -> Result<Self, EngineError> {
        let desc = wgpu::InstanceDescriptor::new_without_display_handle_from_env();
        let backends = desc.backends;
        let instance = wgpu::Instance::new(desc);
        let (adapter, info) = select_adapter(&instance, backends)?;
        let limits = required_limits(&adapter.limits());
        let (device, queue) = pollster::block_on(adapter.request_device(&wgpu::DeviceDescriptor {
            label: Some("gustsweep"),
            required_features: wgpu::Features::empty(),
            required_limits: limits.clone(),
            experimental_features: wgpu::ExperimentalFeatures::disabled(),
            memory_hints: wgpu::MemoryHints::Performance,
            trace: wgpu::Trace::Off,
        }))
        .map_err(|e| gpu_err(&format!("requesting a device on {}", info.name), e))?;
        let errors: Arc<Mutex<Vec<String>>> = Arc::new(Mutex::new(Vec::new()));
        let sink = Arc::clone(&errors);
        device.on_uncaptured_error(Arc::new(move |e: wgpu::Error| {
            if let Ok(mut v) = sink.lock() {
                v.push(e.to_string());
            }
        }));
        let scope = device.push_error_scope(wgpu::ErrorFilter::Validation);
        let module = device.create_shader_module(wgpu::ShaderModuleDescriptor {
            label: Some("step.wgsl"),
            source: wgpu::ShaderSource::Wgsl(STEP_WGSL.into()),
        });
        let storage = |binding: u32, read_only: bool| wgpu::BindGroupLayoutEntry {
            binding,
            visibility: wgpu::ShaderStages::COMPUTE,
            ty: wgpu::BindingType::Buffer {
                ty: wgpu::BufferBindingType::Storage { read_only },
                has_dynamic_offset: false,
                min_binding_size: None,
            },
            count: None,
        };
        let mut entries: Vec<wgpu::BindGroupLayoutEntry> =
            (0..9).map(|b| storage(b, true)).collect();
        entries.extend((9..12).map(|b| storage(b, false)));
        entries.push(wgpu::BindGroupLayoutEntry {
            binding: 12,
            visibility: wgpu::ShaderStages::COMPUTE,
            ty: wgpu::BindingType::Buffer {
                ty: wgpu::BufferBindingType::Uniform,
                has_dynamic_offset: true,
                min_binding_size: wgpu::BufferSize::new(std::mem::size_of::<Dispatch>() as u64),
            },
            count: None,
        });
        let layout = device.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
            label: Some("step"),
            entries: &entries,
        });
        let pl = device.create_pipeline_layout(&wgpu::PipelineLayoutDescriptor {
            label: Some("step"),
            bind_group_layouts: &[Some(&layout)],
            immediate_size: 0,
        });
        let pipeline = |entry: &str| {
            device.create_compute_pipeline(&wgpu::ComputePipelineDescriptor {
                label: Some(entry),
                layout: Some(&pl),
                module: &module,
                entry_point: Some(entry),
                compilation_options: wgpu::PipelineCompilationOptions::default(),
                cache: None,
            })
        };
        let (init, step, step_col, finish) = (
            pipeline("init"),
            pipeline("step"),
            pipeline("step_col"),
            pipeline("finish"),
        );
        if let Some(e) = pollster::block_on(scope.pop()) {
            return Err(gpu_err("compiling shaders/step.wgsl", e));
        }
        let kernel = kernel_from_env(&info)?;
        Ok(Self {
            device,
            queue,
            info,
            limits,
            layout,
            init,
            step,
            step_col,
            finish,
            kernel,
            errors,
        })
    }
}

/// The best adapter of `backends` that runs the shader (compute shaders and [`required_limits`]),
/// ranked by [`rank`]; the error lists the adapters seen.
fn select_adapter(
    instance: &wgpu::Instance,
    backends: wgpu::Backends,
) -> Result<(wgpu::Adapter, wgpu::AdapterInfo), EngineError> {
    let adapters = pollster::block_on(instance.enumerate_adapters(backends));
    let mut seen = Vec::new();
    let mut best: Option<(wgpu::Adapter, wgpu::AdapterInfo)> = None;
    for a in adapters {
        let info = a.get_info();
        seen.push(format!(
            "{} ({:?}, {:?})",
            info.name, info.backend, info.device_type
        ));
        let limits = a.limits();
        let compute = a
            .get_downlevel_capabilities()
            .flags
            .contains(wgpu::DownlevelFlags::COMPUTE_SHADERS);
        if !compute || !required_limits(&limits).check_limits(&limits) {
            continue;
        }
        if best.as_ref().is_none_or(|(_, b)| rank(&info) < rank(b)) {
            best = Some((a, info));
        }
    }
    let Some((adapter, info)) = best else {
        return Err(EngineError::Gpu(if seen.is_empty() {
            "no GPU adapter found (wgpu sees none; for the software Vulkan driver install \
             mesa-vulkan-drivers and libvulkan1)"
                .to_string()
        } else {
            format!(
                "no GPU adapter found that runs compute shaders with {N_STORAGE_BUFFERS} storage buffers \
                 (adapters seen: {})",
                seen.join(", ")
            )
        }));
    };
    Ok((adapter, info))
}

/// The kernel `GUSTSWEEP_GPU_KERNEL` names, else `column` on software drivers and `tiled` on GPUs.
fn kernel_from_env(info: &wgpu::AdapterInfo) -> Result<GpuKernel, EngineError> {
    let kernel = match std::env::var("GUSTSWEEP_GPU_KERNEL").as_deref() {
        Ok("tiled") => GpuKernel::Tiled,
        Ok("column") => GpuKernel::Column,
        Ok(other) => {
            return Err(EngineError::Gpu(format!(
                "GUSTSWEEP_GPU_KERNEL must be 'tiled' or 'column', got '{other}'"
            )))
        }
        Err(_) if info.device_type == wgpu::DeviceType::Cpu => GpuKernel::Column,
        Err(_) => GpuKernel::Tiled,
    };
    Ok(kernel)
}
