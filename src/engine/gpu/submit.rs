//! Submission of a batch: the batch-wide and per-chunk buffers and their bind group, the time loop of
//! each chunk encoded and dispatched in segments (two command buffers in flight, progress reported),
//! the outputs read back and decoded, and the device errors collected around it all.

use super::device::gpu_err;
use super::layout::{
    f32_of, BatchHeaderGpu, ColAux, Dispatch, RunOutputGpu, RunParamsGpu, StateLayout, WG_SIZE,
};
use super::plan::{
    check_batch, chunk_capacity, chunk_columns, columns, dispatch_uniforms,
    loop_iterations_per_step, plan_bytes, state_layout, steps_per_dispatch, GpuKernel,
};
use super::{GpuBackend, GpuStats};
use crate::engine::batch::{Batch, RunOutput};
use crate::engine::EngineError;
use std::sync::atomic::{AtomicUsize, Ordering};
use wgpu::util::DeviceExt;

/// A chunk's time loop is submitted in at most this many command buffers (progress granularity).
const PROGRESS_SEGMENTS: usize = 50;

fn bind(binding: u32, buf: &wgpu::Buffer) -> wgpu::BindGroupEntry<'_> {
    wgpu::BindGroupEntry {
        binding,
        resource: buf.as_entire_binding(),
    }
}

impl GpuBackend {
    /// Steps every run of the batch on the device (f32) and returns one output per run, in batch order.
    pub fn simulate(&self, batch: &Batch) -> Result<Vec<RunOutput>, EngineError> {
        self.simulate_with_stats(batch, None, None).map(|(o, _)| o)
    }

    /// As [`GpuBackend::simulate`], also returning how the batch was cut. `max_chunk_columns` caps the
    /// columns per chunk (tests use it to exercise chunking on small batches); `None`: as many as one
    /// storage binding holds. `progress`, when given, counts up to the number of runs as the device
    /// steps through the batch (in runs-equivalents: runs of a chunk times the fraction of its steps
    /// done), for a progress display on another thread.
    pub fn simulate_with_stats(
        &self,
        batch: &Batch,
        max_chunk_columns: Option<u32>,
        progress: Option<&AtomicUsize>,
    ) -> Result<(Vec<RunOutput>, GpuStats), EngineError> {
        check_batch(batch)?;
        let h = &batch.header;
        let kernel = self.kernel;
        let spd = steps_per_dispatch(batch, kernel);
        let per_step = loop_iterations_per_step(batch, kernel);
        if self.info.device_type == wgpu::DeviceType::Cpu && per_step > 65_535 {
            return Err(EngineError::Gpu(format!(
                "one step of these systems needs about {per_step} loop iterations per invocation, more than \
                 the 65,535 the software driver {} runs: use the CPU backend",
                self.info.name
            )));
        }
        if batch.runs.is_empty() {
            return Ok((
                Vec::new(),
                GpuStats {
                    kernel: Some(kernel),
                    steps_per_dispatch: spd,
                    ..GpuStats::default()
                },
            ));
        }
        let cols = columns(&batch.runs, kernel);
        let n_cols_total =
            u32::try_from(cols.len()).map_err(|_| EngineError::Gpu("too many runs".into()))?;
        // Chunk capacity: every per-column buffer within one storage binding, at most the dispatchable
        // workgroups, and a multiple of TILE.
        let cap = chunk_capacity(
            batch,
            kernel,
            n_cols_total,
            self.max_binding_bytes(),
            self.limits.max_compute_workgroups_per_dimension,
            max_chunk_columns,
        )?;
        let data: Vec<f32> = batch.data.iter().map(|&v| f32_of(v)).collect();
        if (data.len() as u64) * 4 > self.max_binding_bytes() {
            return Err(EngineError::Gpu(format!(
                "the system matrices need {} bytes, more than one storage binding ({} bytes)",
                data.len() * 4,
                self.max_binding_bytes()
            )));
        }
        let errors_before = self.take_errors();
        debug_assert!(errors_before.is_empty());
        let oom = self.device.push_error_scope(wgpu::ErrorFilter::OutOfMemory);
        let val = self.device.push_error_scope(wgpu::ErrorFilter::Validation);
        let result = self.run_chunks(batch, &cols, cap, spd, &data, kernel, progress);
        let val_err = pollster::block_on(val.pop());
        let oom_err = pollster::block_on(oom.pop());
        if let Some(e) = oom_err {
            return Err(gpu_err("out of device memory", e));
        }
        if let Some(e) = val_err {
            return Err(gpu_err("device error", e));
        }
        let late = self.take_errors();
        if !late.is_empty() {
            return Err(EngineError::Gpu(late.join("; ")));
        }
        let (outputs, chunks, dispatches) = result?;
        let stats = GpuStats {
            kernel: Some(kernel),
            columns: cols.len(),
            chunks,
            dispatches,
            steps_per_dispatch: spd,
        };
        debug_assert_eq!(outputs.len(), h.n_runs as usize);
        Ok((outputs, stats))
    }

    fn take_errors(&self) -> Vec<String> {
        self.errors
            .lock()
            .map(|mut v| std::mem::take(&mut *v))
            .unwrap_or_default()
    }

    fn buffer_init(&self, label: &str, bytes: &[u8], usage: wgpu::BufferUsages) -> wgpu::Buffer {
        // Zero-sized bindings are invalid: pad empty arrays to one 16-byte element.
        let pad = [0u8; 16];
        let contents = if bytes.is_empty() { &pad[..] } else { bytes };
        self.device
            .create_buffer_init(&wgpu::util::BufferInitDescriptor {
                label: Some(label),
                contents,
                usage,
            })
    }

    fn buffer(&self, label: &str, size: u64, usage: wgpu::BufferUsages) -> wgpu::Buffer {
        self.device.create_buffer(&wgpu::BufferDescriptor {
            label: Some(label),
            size: size.max(16).next_multiple_of(4),
            usage,
            mapped_at_creation: false,
        })
    }

    /// Uploads the batch once and steps it chunk by chunk; returns outputs, chunk and dispatch counts.
    #[allow(clippy::too_many_arguments)]
    fn run_chunks(
        &self,
        batch: &Batch,
        cols: &[Option<usize>],
        cap: u32,
        spd: u32,
        data: &[f32],
        kernel: GpuKernel,
        progress: Option<&AtomicUsize>,
    ) -> Result<(Vec<RunOutput>, usize, usize), EngineError> {
        let bound = self.bind_batch(batch, cap, spd, data, kernel)?;
        let mut outputs = vec![RunOutput::default(); batch.runs.len()];
        let (mut chunks, mut dispatches, mut runs_before) = (0usize, 0usize, 0usize);
        for chunk in cols.chunks(cap as usize) {
            let n = self.upload_chunk(&bound, batch, chunk)?;
            let groups = n.div_ceil(kernel.granule());
            let chunk_out_bytes = u64::from(n) * std::mem::size_of::<RunOutputGpu>() as u64;
            let chunk_runs = chunk.iter().flatten().count();
            let dims = ChunkDims {
                n,
                groups,
                out_bytes: chunk_out_bytes,
                runs: chunk_runs,
                runs_before,
            };
            let readback = self.submit_time_loop(&bound, &dims, progress)?;
            read_outputs(
                &bound.bufs.b_read,
                readback,
                chunk,
                chunk_out_bytes,
                &mut outputs,
            )?;
            runs_before += chunk_runs;
            chunks += 1;
            dispatches += bound.n_disp;
        }
        Ok((outputs, chunks, dispatches))
    }

    /// Creates the buffers of the batch (the batch-wide ones with their contents, the per-chunk ones
    /// sized for `cap` columns) and their bind group.
    fn bind_batch(
        &self,
        batch: &Batch,
        cap: u32,
        spd: u32,
        data: &[f32],
        kernel: GpuKernel,
    ) -> Result<Bound, EngineError> {
        use wgpu::BufferUsages as U;
        let h = &batch.header;
        let ro = U::STORAGE;
        let header = BatchHeaderGpu::of(h);
        let slot_mass: Vec<f32> = batch.slot_mass_kg.iter().map(|&v| f32_of(v)).collect();
        let mut subs = batch.mdfs.clone();
        subs.extend_from_slice(&batch.ctrls);
        // The plan's n_cols (the row stride of the state) is each chunk's column count; written per chunk.
        let (layout, off) = state_layout(batch, cap);
        let b_header = self.buffer_init("header", bytemuck::bytes_of(&header), ro);
        let b_data = self.buffer_init("data", bytemuck::cast_slice(data), ro);
        let b_route = self.buffer_init("route", bytemuck::cast_slice(&batch.route), ro);
        let b_mass = self.buffer_init("slot_mass", bytemuck::cast_slice(&slot_mass), ro);
        let b_plants = self.buffer_init("plants", bytemuck::cast_slice(&batch.plants), ro);
        let b_subs = if subs.is_empty() {
            self.buffer_init("subs", &[0u8; 40], ro)
        } else {
            self.buffer_init("subs", bytemuck::cast_slice(&subs), ro)
        };
        let b_plan = self.buffer_init("plan", &plan_bytes(&layout, &off, cap), ro | U::COPY_DST);
        // Step ranges, one uniform slot per dispatch (dynamic offsets).
        let align32 = self.limits.min_uniform_buffer_offset_alignment.max(16);
        let align = u64::from(align32);
        let align_us = align32 as usize;
        let n_disp = h.n_steps.div_ceil(spd) as usize;
        if (n_disp as u64) * align > u64::from(u32::MAX) {
            return Err(EngineError::Gpu(format!(
                "{} steps need {n_disp} dispatches, more than one uniform buffer of dynamic offsets addresses",
                h.n_steps
            )));
        }
        let uni = dispatch_uniforms(h.n_steps, spd, n_disp, align_us);
        let b_disp = self.buffer_init("dispatch", &uni, U::UNIFORM);
        // Per-chunk buffers, reused by every chunk.
        let capu = u64::from(cap);
        let b_runs = self.buffer(
            "runs",
            capu * std::mem::size_of::<RunParamsGpu>() as u64,
            U::STORAGE | U::COPY_DST,
        );
        let b_aux = self.buffer(
            "aux",
            capu * std::mem::size_of::<ColAux>() as u64,
            U::STORAGE | U::COPY_DST,
        );
        let b_stf = self.buffer(
            "state_f32",
            capu * u64::from(layout.n_f32_rows) * 4,
            U::STORAGE | U::COPY_DST,
        );
        let b_stu = self.buffer(
            "state_u32",
            capu * u64::from(layout.n_u32_rows) * 4,
            U::STORAGE | U::COPY_DST,
        );
        let out_bytes = capu * std::mem::size_of::<RunOutputGpu>() as u64;
        let b_out = self.buffer("outputs", out_bytes, U::STORAGE | U::COPY_SRC);
        let b_read = self.buffer("readback", out_bytes, U::MAP_READ | U::COPY_DST);
        let bufs = Buffers {
            b_header,
            b_data,
            b_route,
            b_mass,
            b_plants,
            b_subs,
            b_plan,
            b_disp,
            b_runs,
            b_aux,
            b_stf,
            b_stu,
            b_out,
            b_read,
        };
        let bg = self.bind_group(&bufs);
        Ok(Bound {
            bufs,
            bg,
            layout,
            off,
            kernel,
            spd,
            n_steps: h.n_steps,
            n_disp,
            align,
        })
    }

    /// The bind group of the batch's buffers (bindings 0-12 of step.wgsl; the dispatch uniform at a
    /// dynamic offset).
    fn bind_group(&self, b: &Buffers) -> wgpu::BindGroup {
        self.device.create_bind_group(&wgpu::BindGroupDescriptor {
            label: Some("step"),
            layout: &self.layout,
            entries: &[
                bind(0, &b.b_header),
                bind(1, &b.b_data),
                bind(2, &b.b_route),
                bind(3, &b.b_mass),
                bind(4, &b.b_plants),
                bind(5, &b.b_subs),
                bind(6, &b.b_runs),
                bind(7, &b.b_aux),
                bind(8, &b.b_plan),
                bind(9, &b.b_stf),
                bind(10, &b.b_stu),
                bind(11, &b.b_out),
                wgpu::BindGroupEntry {
                    binding: 12,
                    resource: wgpu::BindingResource::Buffer(wgpu::BufferBinding {
                        buffer: &b.b_disp,
                        offset: 0,
                        size: wgpu::BufferSize::new(std::mem::size_of::<Dispatch>() as u64),
                    }),
                },
            ],
        })
    }

    /// Writes a chunk's columns (runs and derived values) and its plan (`n_cols` = the chunk's column
    /// count); returns the column count.
    fn upload_chunk(
        &self,
        bound: &Bound,
        batch: &Batch,
        chunk: &[Option<usize>],
    ) -> Result<u32, EngineError> {
        // Columns: the run (padding repeats the tile's first run, or the last run) and its derived
        // values. The tiled kernel skips the controllers of tiles without a run that uses one.
        let (runs, aux) = chunk_columns(batch, chunk, bound.kernel);
        self.queue
            .write_buffer(&bound.bufs.b_runs, 0, bytemuck::cast_slice(&runs));
        self.queue
            .write_buffer(&bound.bufs.b_aux, 0, bytemuck::cast_slice(&aux));
        let n =
            u32::try_from(chunk.len()).map_err(|_| EngineError::Gpu("too many columns".into()))?;
        self.queue.write_buffer(
            &bound.bufs.b_plan,
            0,
            &plan_bytes(&bound.layout, &bound.off, n),
        );
        Ok(n)
    }

    /// Submits a chunk's time loop and waits for it; returns the channel of the readback mapping (queued
    /// with the last command buffer).
    fn submit_time_loop(
        &self,
        bound: &Bound,
        c: &ChunkDims,
        progress: Option<&AtomicUsize>,
    ) -> Result<Option<Readback>, EngineError> {
        let (n_disp, spd, n_steps) = (bound.n_disp, bound.spd, bound.n_steps);
        // The time loop goes to the queue in up to PROGRESS_SEGMENTS command buffers. Two are kept in
        // flight (no idle gaps on the device): after submitting one, the host waits for the one
        // before and reports progress. (Software drivers may execute a command buffer inside
        // `submit`; progress is then reported one segment late, still steadily.)
        let per_segment = n_disp.div_ceil(PROGRESS_SEGMENTS).max(1);
        let (chunk_runs, runs_before) = (c.runs, c.runs_before);
        let wait = |idx: wgpu::SubmissionIndex, d1: usize| -> Result<(), EngineError> {
            self.device
                .poll(wgpu::PollType::Wait {
                    submission_index: Some(idx),
                    timeout: None,
                })
                .map_err(|e| gpu_err("waiting for the device", e))?;
            if let Some(p) = progress {
                let steps_done = (d1 as u64 * u64::from(spd)).min(u64::from(n_steps));
                #[allow(clippy::cast_possible_truncation)]
                let runs_done =
                    (chunk_runs as u64 * steps_done / u64::from(n_steps.max(1))) as usize;
                p.store(runs_before + runs_done, Ordering::Relaxed);
            }
            Ok(())
        };
        let mut readback = None;
        let mut in_flight: Option<(wgpu::SubmissionIndex, usize)> = None;
        let mut d0 = 0;
        loop {
            let d1 = (d0 + per_segment).min(n_disp);
            let (first, last) = (d0 == 0, d1 == n_disp);
            let enc = self.encode_segment(bound, c, d0..d1, first, last);
            let idx = self.queue.submit([enc.finish()]);
            if last {
                let (tx, rx) = std::sync::mpsc::channel();
                bound
                    .bufs
                    .b_read
                    .map_async(wgpu::MapMode::Read, ..c.out_bytes, move |r| {
                        let _ = tx.send(r);
                    });
                readback = Some(rx);
            }
            if let Some((prev, prev_d1)) = in_flight.replace((idx, d1)) {
                wait(prev, prev_d1)?;
            }
            if last {
                break;
            }
            d0 = d1;
        }
        if let Some((idx, d1)) = in_flight {
            wait(idx, d1)?;
        }
        Ok(readback)
    }

    /// Encodes the dispatches `ds` of a chunk's time loop in one command buffer: the state cleared and
    /// `init` before the `first` segment, `finish` and the copy of the outputs to the readback buffer
    /// after the `last`.
    fn encode_segment(
        &self,
        bound: &Bound,
        c: &ChunkDims,
        ds: std::ops::Range<usize>,
        first: bool,
        last: bool,
    ) -> wgpu::CommandEncoder {
        let (b, bg, n) = (&bound.bufs, &bound.bg, c.n);
        let mut enc = self
            .device
            .create_command_encoder(&wgpu::CommandEncoderDescriptor {
                label: Some("sweep"),
            });
        if first {
            enc.clear_buffer(&b.b_stf, 0, None);
            enc.clear_buffer(&b.b_stu, 0, None);
        }
        {
            let mut pass = enc.begin_compute_pass(&wgpu::ComputePassDescriptor {
                label: Some("sweep"),
                timestamp_writes: None,
            });
            if first {
                pass.set_pipeline(&self.init);
                pass.set_bind_group(0, bg, &[0]);
                pass.dispatch_workgroups(n.div_ceil(WG_SIZE), 1, 1);
            }
            pass.set_pipeline(match bound.kernel {
                GpuKernel::Tiled => &self.step,
                GpuKernel::Column => &self.step_col,
            });
            for d in ds {
                #[allow(clippy::cast_possible_truncation)]
                let offset = (d as u64 * bound.align) as u32;
                pass.set_bind_group(0, bg, &[offset]);
                pass.dispatch_workgroups(c.groups, 1, 1);
            }
            if last {
                pass.set_pipeline(&self.finish);
                pass.set_bind_group(0, bg, &[0]);
                pass.dispatch_workgroups(n.div_ceil(WG_SIZE), 1, 1);
            }
        }
        if last {
            enc.copy_buffer_to_buffer(&b.b_out, 0, &b.b_read, 0, c.out_bytes);
        }
        enc
    }
}

/// Receives the result of mapping the readback buffer.
type Readback = std::sync::mpsc::Receiver<Result<(), wgpu::BufferAsyncError>>;

/// Every buffer bound to step.wgsl for one batch (named as their bindings), kept alive for the whole
/// batch: the batch-wide ones uploaded once, the per-chunk ones (`runs` to `read`) reused by every
/// chunk.
struct Buffers {
    b_header: wgpu::Buffer,
    b_data: wgpu::Buffer,
    b_route: wgpu::Buffer,
    b_mass: wgpu::Buffer,
    b_plants: wgpu::Buffer,
    b_subs: wgpu::Buffer,
    b_plan: wgpu::Buffer,
    b_disp: wgpu::Buffer,
    b_runs: wgpu::Buffer,
    b_aux: wgpu::Buffer,
    b_stf: wgpu::Buffer,
    b_stu: wgpu::Buffer,
    b_out: wgpu::Buffer,
    b_read: wgpu::Buffer,
}

/// A batch bound on the device: its buffers and bind group, the plan its chunks rewrite, and how its
/// time loop is cut into dispatches.
struct Bound {
    bufs: Buffers,
    bg: wgpu::BindGroup,
    /// State layout and per-system offsets of the plan (`n_cols` replaced per chunk).
    layout: StateLayout,
    off: Vec<u32>,
    kernel: GpuKernel,
    /// Steps per dispatch, steps of the run.
    spd: u32,
    n_steps: u32,
    /// Dispatches of the time loop; their uniform slots lie `align` bytes apart.
    n_disp: usize,
    align: u64,
}

/// One chunk of columns.
struct ChunkDims {
    /// Columns of the chunk.
    n: u32,
    /// Workgroups of one step dispatch.
    groups: u32,
    /// Bytes of the chunk's outputs.
    out_bytes: u64,
    /// Runs of the chunk (padding excluded), and of the chunks before it (for progress).
    runs: usize,
    runs_before: usize,
}

/// Waits for the readback mapping of a chunk, decodes its outputs into `outputs` (batch order) and
/// unmaps the buffer.
fn read_outputs(
    b_read: &wgpu::Buffer,
    readback: Option<Readback>,
    chunk: &[Option<usize>],
    chunk_out_bytes: u64,
    outputs: &mut [RunOutput],
) -> Result<(), EngineError> {
    readback
        .ok_or_else(|| EngineError::Internal("no readback was queued".into()))?
        .recv()
        .map_err(|e| gpu_err("reading results back", e))?
        .map_err(|e| gpu_err("reading results back", e))?;
    {
        let view = b_read
            .get_mapped_range(..chunk_out_bytes)
            .map_err(|e| gpu_err("reading results back", e))?;
        let outs: Vec<RunOutputGpu> = bytemuck::pod_collect_to_vec(&view[..]);
        for (c, o) in chunk.iter().zip(outs) {
            if let Some(r) = c {
                outputs[*r] = o.to_output();
            }
        }
    }
    b_read.unmap();
    Ok(())
}
