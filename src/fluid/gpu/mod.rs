//! The wgpu fluid backend: the same LB step as `fluid::cpu`, in f32 deviations on a GPU or on a
//! software adapter (lavapipe).
//!
//! Files: `adapter` finds and opens a device; `buffers` plans how the populations are split over
//! storage bindings; `params` is the uniform; `codegen` writes the unrolled WGSL from the templates
//! in shaders/; `kernels` compiles the three pipelines; `exchange` holds the mapped staging areas.
//! [`GpuFluid`] owns one context created once (device, queue, pipelines, bind groups, staging
//! buffers) and ping-pongs two population lattices with two bind groups per kernel. It never falls
//! back to the CPU: without an adapter it fails with [`FluidError::NoAdapter`].

pub mod adapter;
pub mod bandwidth;
pub mod buffers;
pub mod codegen;
pub mod exchange;
pub mod guard;
pub mod kernels;
pub mod params;
mod transfers;
pub mod workgroup;

pub use adapter::{AdapterSummary, GpuDevice, hardware_gpu_present, list_adapters};
pub use buffers::{MemoryLimits, PopulationLayout};

use super::boundary::{
    CheckedLinks, MovingLinkChecker, apply_node_changes, check_fixed_links, validate_node_changes,
};
use super::fluctuations::{Fluctuations, step_key};
use super::{
    DirectionSlot, DirectionValues, Fields, FluidError, FluidSetup, FluidSolver, Grid, Link,
    NodeChange, Relaxation,
};
use crate::lattice::Q;
pub use buffers::{HALF_SCALE, Storage, Streaming};
use codegen::binding;
use exchange::{Download, LinkExchange, MovingExchange};
use kernels::{Kernels, bind, bind_in_order, dispatch_size, dispatch_size_of};
use params::FluidParams;
use std::ops::ControlFlow;

/// One kernel of the step, for running (and testing) the kernels one by one.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Kernel {
    /// `bounce_back_links` on the current lattice, in place.
    BounceBackLinks,
    /// `stream_collide` from the current lattice into the other one, which then becomes current.
    StreamCollide,
}

/// The GPU fluid backend.
///
/// `step` returns once the step is queued (at most `MAX_IN_FLIGHT` = 4 submissions wait ahead of
/// the GPU); every read-back waits for the queued work. GPU errors are reported by the next call.
pub struct GpuFluid {
    gpu: GpuDevice,
    grid: Grid,
    /// Solid now (fixed solids and the cells moving bodies cover), on the host.
    solid: Vec<bool>,
    /// The fixed solids alone, as set up.
    fixed_solid: Vec<bool>,
    relaxation: Relaxation,
    rho0: f64,
    body_force: [f64; 3],
    layout: PopulationLayout,
    params: FluidParams,
    params_buffer: wgpu::Buffer,
    /// The solid mask (one u32 flag per cell) that the kernels read; `apply_node_flags` keeps it
    /// equal to `solid`.
    solid_buffer: wgpu::Buffer,
    /// The ping-pong pair; `lattices[current]` holds the post-collision state of the last step.
    /// In place both are the one lattice, and `current` says how it holds that state: 0 aligned,
    /// 1 swapped (see [`Streaming::InPlace`]); a step flips it either way.
    lattices: [Vec<wgpu::Buffer>; 2],
    current: usize,
    kernels: Kernels,
    /// `stream_groups[k]` reads lattice k and writes lattice 1 - k.
    stream_groups: [wgpu::BindGroup; 2],
    /// `link_groups[k]` applies the links to lattice k.
    link_groups: [wgpu::BindGroup; 2],
    /// The bind group of `align_in_place`, for an in-place lattice.
    align_group: Option<wgpu::BindGroup>,
    links: LinkExchange,
    fields: Option<FieldBuffers>,
    download: Download,
    /// The device-side reduction of the stability guard, built on first use.
    guard: Option<guard::GuardReduction>,
    /// Submissions not yet known to be finished, oldest first; bounded by [`MAX_IN_FLIGHT`].
    in_flight: std::collections::VecDeque<wgpu::SubmissionIndex>,
    /// The moving boundary, once one was handed over.
    moving: Option<Moving>,
    checker: MovingLinkChecker,
    /// The moving links as last validated, kept to re-stage them when the buffers grow.
    moving_links: CheckedLinks,
    scratch: Vec<u32>,
    /// Thermal fluctuations, when on (the stream-collide pipeline is then the thermal one).
    fluctuations: Option<Fluctuations>,
    /// The index of the next step in the run, which keys its thermal draws.
    noise_step: u64,
    /// Whether a coupled step submits its stream-collide apart from the links and their
    /// read-back, so that the host's work on the forces overlaps it (see `coupled_step`).
    overlap: bool,
}

/// The stream-collide bind groups: `[k]` reads lattice k and writes lattice 1 - k (in place,
/// `[k]` binds the one lattice to the variant for arrangement k).
fn stream_groups(
    device: &wgpu::Device,
    pipelines: &[wgpu::ComputePipeline; 2],
    params_buffer: &wgpu::Buffer,
    solid_buffer: &wgpu::Buffer,
    lattices: &[Vec<wgpu::Buffer>; 2],
    streaming: Streaming,
) -> [wgpu::BindGroup; 2] {
    [0, 1].map(|k| {
        let mut b: Vec<&wgpu::Buffer> = vec![params_buffer, solid_buffer];
        b.extend(lattices[k].iter());
        if streaming == Streaming::TwoLattices {
            b.extend(lattices[1 - k].iter());
        }
        bind_in_order(device, "stream_collide", &pipelines[k], &b)
    })
}

/// The moving boundary's buffers and the bind groups of its kernels (one per lattice where the
/// kernel touches populations).
struct Moving {
    exchange: MovingExchange,
    reflect: [wgpu::BindGroup; 2],
    scatter: [wgpu::BindGroup; 2],
    nodes: [wgpu::BindGroup; 2],
    flags: wgpu::BindGroup,
}

/// How many step submissions may be queued ahead of the GPU. A stepper that never reads back
/// would otherwise queue work without bound; a few in flight keep the GPU busy while the CPU
/// records the next one.
const MAX_IN_FLIGHT: usize = 4;

/// The four field arrays `update_fields` writes, and their bind groups (one per lattice).
struct FieldBuffers {
    arrays: [wgpu::Buffer; 4],
    groups: [wgpu::BindGroup; 2],
}

impl GpuFluid {
    /// Opens the best adapter (see [`GpuDevice::open`]) and builds the backend on it.
    pub fn new(setup: FluidSetup) -> Result<Self, FluidError> {
        Self::with_device(GpuDevice::open()?, setup)
    }

    /// Builds the backend on an open device: a fluid at rest at the rest density.
    pub fn with_device(gpu: GpuDevice, setup: FluidSetup) -> Result<Self, FluidError> {
        Self::with_storage(gpu, setup, Storage::F32)
    }

    /// [`GpuFluid::with_device`] with the populations stored in `storage`, in two lattices.
    pub fn with_storage(
        gpu: GpuDevice,
        setup: FluidSetup,
        storage: Storage,
    ) -> Result<Self, FluidError> {
        Self::with_layout(gpu, setup, storage, Streaming::TwoLattices)
    }

    /// [`GpuFluid::with_device`] with the populations stored in `storage`, in the lattices
    /// `streaming` keeps.
    pub fn with_layout(
        gpu: GpuDevice,
        setup: FluidSetup,
        storage: Storage,
        streaming: Streaming,
    ) -> Result<Self, FluidError> {
        if storage == Storage::F16 && !gpu.shader_f16 {
            return Err(FluidError::Gpu(format!(
                "16-bit population storage needs the shader-f16 feature, which {} lacks; store \
                 the populations in f32",
                gpu.adapter.name
            )));
        }
        let grid = setup.grid;
        let n = grid.cells();
        if setup.solid.len() != n {
            return Err(FluidError::BadLength {
                what: "solid mask",
                got: setup.solid.len(),
                want: n,
            });
        }
        let limits = MemoryLimits::from(&gpu.limits);
        let layout = PopulationLayout::plan_streamed(&grid, &limits, storage, streaming)?;
        let device = &gpu.device;
        // Allocation failures of a grid that passed the plan (device memory smaller than the
        // bindings allow) surface here, as OutOfMemory with the same figures.
        let scope = device.push_error_scope(wgpu::ErrorFilter::OutOfMemory);
        use wgpu::BufferUsages as U;
        let lattice = |name: &str| -> Vec<wgpu::Buffer> {
            (0..layout.buffers)
                .map(|b| {
                    device.create_buffer(&wgpu::BufferDescriptor {
                        label: Some(&format!("{name} {b}")),
                        size: layout.buffer_bytes(b),
                        usage: U::STORAGE | U::COPY_DST | U::COPY_SRC,
                        mapped_at_creation: false,
                    })
                })
                .collect()
        };
        let lattices = match streaming {
            Streaming::TwoLattices => [lattice("lattice A"), lattice("lattice B")],
            Streaming::InPlace => {
                let one = lattice("lattice");
                [one.clone(), one]
            }
        };
        let oom = pollster::block_on(scope.pop());
        if oom.is_some() {
            let needed = streaming.copies() * (Q * n) as u64 * storage.value_bytes();
            return Err(FluidError::OutOfMemory {
                cells: n,
                needed,
                available: limits.population_capacity(streaming),
            });
        }
        let params = FluidParams::new(&grid, &setup.relaxation, setup.rho0, setup.body_force, 0);
        let params_buffer = device.create_buffer(&wgpu::BufferDescriptor {
            label: Some("fluid params"),
            size: std::mem::size_of::<FluidParams>() as u64,
            usage: U::UNIFORM | U::COPY_DST,
            mapped_at_creation: false,
        });
        gpu.queue
            .write_buffer(&params_buffer, 0, bytemuck::bytes_of(&params));
        let flags: Vec<u32> = setup.solid.iter().map(|&s| s as u32).collect();
        let solid_buffer = device.create_buffer(&wgpu::BufferDescriptor {
            label: Some("solid mask"),
            size: n as u64 * 4,
            usage: U::STORAGE | U::COPY_DST,
            mapped_at_creation: false,
        });
        gpu.queue
            .write_buffer(&solid_buffer, 0, bytemuck::cast_slice(&flags));
        let kernels = Kernels::new(
            device,
            &grid,
            &layout,
            &setup.relaxation,
            workgroup::default_for(&gpu.adapter),
        );
        let stream_groups = stream_groups(
            device,
            &kernels.stream_collide,
            &params_buffer,
            &solid_buffer,
            &lattices,
            streaming,
        );
        let align_group = kernels.align_in_place.as_ref().map(|p| {
            let mut b: Vec<&wgpu::Buffer> = vec![&params_buffer];
            b.extend(lattices[0].iter());
            bind_in_order(device, "align_in_place", p, &b)
        });
        let links = LinkExchange::new(device, 1);
        let link_groups = Self::link_groups(
            device,
            &kernels,
            &params_buffer,
            &solid_buffer,
            &links,
            &lattices,
        );
        gpu.check()?;
        Ok(Self {
            gpu,
            grid,
            fixed_solid: setup.solid.clone(),
            solid: setup.solid,
            relaxation: setup.relaxation,
            rho0: setup.rho0,
            body_force: setup.body_force,
            layout,
            params,
            params_buffer,
            solid_buffer,
            lattices,
            current: 0,
            kernels,
            stream_groups,
            link_groups,
            align_group,
            links,
            fields: None,
            download: Download::default(),
            guard: None,
            in_flight: std::collections::VecDeque::new(),
            moving: None,
            checker: MovingLinkChecker::default(),
            moving_links: CheckedLinks::default(),
            scratch: Vec::new(),
            fluctuations: None,
            noise_step: 0,
            overlap: true,
        })
    }

    /// The lattice buffers of lattice k at consecutive bindings from `first`.
    fn lattice_entries(
        lattice: &[wgpu::Buffer],
        first: u32,
    ) -> impl Iterator<Item = (u32, &wgpu::Buffer)> {
        lattice
            .iter()
            .enumerate()
            .map(move |(b, buf)| (first + b as u32, buf))
    }

    fn link_groups(
        device: &wgpu::Device,
        kernels: &Kernels,
        params: &wgpu::Buffer,
        solid: &wgpu::Buffer,
        links: &LinkExchange,
        lattices: &[Vec<wgpu::Buffer>; 2],
    ) -> [wgpu::BindGroup; 2] {
        [0, 1].map(|k| {
            let mut b = vec![
                (binding::PARAMS, params),
                (binding::LINKS, &links.links),
                (binding::LINK_FORCES, &links.forces),
                (binding::LINK_SOLID, solid),
            ];
            b.extend(Self::lattice_entries(&lattices[k], binding::LINK_LATTICE));
            bind(
                device,
                "bounce_back_links",
                &kernels.bounce_back_links[k],
                &b,
            )
        })
    }

    /// Buffers for the moving boundary, or larger ones, and the bind groups on them.
    fn build_moving(&self, links: usize, changes: usize) -> Result<Moving, FluidError> {
        let exchange = MovingExchange::new(&self.gpu, links, changes)?;
        let device = &self.gpu.device;
        let k = &self.kernels;
        let e = &exchange;
        let reflect = [0, 1].map(|l| {
            let mut b = vec![
                (binding::PARAMS, &self.params_buffer),
                (binding::MOVING_PARAMS, &e.params),
                (binding::MOVING_LINKS, &e.links),
                (binding::MOVING_FORCES, &e.forces),
                (binding::REFLECTED, &e.reflected),
            ];
            b.extend(Self::lattice_entries(
                &self.lattices[l],
                binding::LINK_LATTICE,
            ));
            bind(
                device,
                "reflect_moving_links",
                &k.reflect_moving_links[l],
                &b,
            )
        });
        let scatter = [0, 1].map(|l| {
            let mut b = vec![
                (binding::PARAMS, &self.params_buffer),
                (binding::MOVING_PARAMS, &e.params),
                (binding::MOVING_LINKS, &e.links),
                (binding::REFLECTED, &e.reflected),
            ];
            b.extend(Self::lattice_entries(
                &self.lattices[l],
                binding::LINK_LATTICE,
            ));
            bind(
                device,
                "scatter_moving_links",
                &k.scatter_moving_links[l],
                &b,
            )
        });
        let nodes = [0, 1].map(|l| {
            let mut b = vec![
                (binding::PARAMS, &self.params_buffer),
                (binding::NODES_MOVING_PARAMS, &e.params),
                (binding::NODE_CHANGES, &e.changes),
                (binding::NODE_EXCHANGE, &e.exchange),
                (binding::NODES_SOLID, &self.solid_buffer),
            ];
            b.extend(Self::lattice_entries(
                &self.lattices[l],
                binding::NODES_LATTICE,
            ));
            bind(device, "update_moving_nodes", &k.update_moving_nodes[l], &b)
        });
        let flags = bind(
            device,
            "apply_node_flags",
            &k.apply_node_flags,
            &[
                (binding::NODES_MOVING_PARAMS, &e.params),
                (binding::NODE_CHANGES, &e.changes),
                (binding::NODES_SOLID, &self.solid_buffer),
            ],
        );
        Ok(Moving {
            exchange,
            reflect,
            scatter,
            nodes,
            flags,
        })
    }

    /// Records `update_moving_nodes` and then `apply_node_flags` over the staged node changes.
    fn encode_node_changes(&self, pass: &mut wgpu::ComputePass<'_>, m: &Moving, current: usize) {
        let changes = m.exchange.change_count as u32;
        if changes == 0 {
            return;
        }
        let max = self.gpu.limits.max_compute_workgroups_per_dimension;
        let (x, y) = dispatch_size(changes, max);
        pass.set_pipeline(&self.kernels.update_moving_nodes[current]);
        pass.set_bind_group(0, &m.nodes[current], &[]);
        pass.dispatch_workgroups(x, y, 1);
        pass.set_pipeline(&self.kernels.apply_node_flags);
        pass.set_bind_group(0, &m.flags, &[]);
        pass.dispatch_workgroups(x, y, 1);
    }

    /// Records the moving-boundary part of a step (node changes when `with_changes`, the fixed
    /// and moving links) and the stream-collide into one pass.
    /// The kernels of a coupled step before its stream-collide: the node changes, the fixed and
    /// the moving links.
    fn encode_coupled_links(&self, pass: &mut wgpu::ComputePass<'_>, with_changes: bool) {
        let max = self.gpu.limits.max_compute_workgroups_per_dimension;
        let m = self
            .moving
            .as_ref()
            .expect("a coupled step has a moving boundary");
        let current = self.current;
        if with_changes {
            self.encode_node_changes(pass, m, current);
        }
        self.encode(pass, Kernel::BounceBackLinks, current);
        let links = m.exchange.link_count as u32;
        if links > 0 {
            let (x, y) = dispatch_size(links, max);
            pass.set_pipeline(&self.kernels.reflect_moving_links[current]);
            pass.set_bind_group(0, &m.reflect[current], &[]);
            pass.dispatch_workgroups(x, y, 1);
            pass.set_pipeline(&self.kernels.scatter_moving_links[current]);
            pass.set_bind_group(0, &m.scatter[current], &[]);
            pass.dispatch_workgroups(x, y, 1);
        }
    }

    /// Whether coupled steps overlap the host's work on the forces with the stream-collide.
    pub fn overlap(&self) -> bool {
        self.overlap
    }

    /// Overlaps (the default) or not; the device runs the same kernels in the same order either
    /// way, so the results are the same (`tests/gpu_coupled_parity.rs` holds them to the bit).
    pub fn set_overlap(&mut self, overlap: bool) {
        self.overlap = overlap;
    }

    /// One coupled step: the staged boundary's copies, the node changes, the fixed and moving
    /// links and the read-back copy of their forces, then the stream-collide.
    ///
    /// The host needs only the forces, which the links compute before streaming. With `overlap`
    /// the stream-collide is a submission of its own after the read-back's, so the read-back
    /// maps as soon as the links are done and the host spreads the forces, advances the bodies
    /// and finds the next links while the device streams; the next step's submission queues
    /// behind it. Without it, one submission holds everything and the read-back waits for the
    /// whole step.
    fn coupled_step(&mut self) -> Result<(), FluidError> {
        self.advance_noise();
        let mut enc = self.gpu.device.create_command_encoder(&Default::default());
        let moving = self
            .moving
            .as_mut()
            .expect("a coupled step has a moving boundary");
        if moving.exchange.reading() {
            // The last step's forces were never asked for: collect them, so the read-back
            // buffer is free for this step's.
            moving.exchange.finish_readback(&self.gpu)?;
        }
        let slot = moving.exchange.encode_upload(&mut enc);
        if slot.is_none() {
            // No boundary handed over since the last step: the same links, no node changes.
            moving.exchange.change_count = 0;
        }
        {
            let mut pass = enc.begin_compute_pass(&wgpu::ComputePassDescriptor {
                label: Some("coupled links"),
                timestamp_writes: None,
            });
            self.encode_coupled_links(&mut pass, slot.is_some());
            if !self.overlap {
                self.encode(&mut pass, Kernel::StreamCollide, self.current);
            }
        }
        let moving = self
            .moving
            .as_mut()
            .expect("a coupled step has a moving boundary");
        moving.exchange.encode_readback(&mut enc);
        let index = self.gpu.queue.submit([enc.finish()]);
        moving.exchange.after_submit(slot, index);
        if self.overlap {
            let mut enc = self.gpu.device.create_command_encoder(&Default::default());
            {
                let mut pass = enc.begin_compute_pass(&wgpu::ComputePassDescriptor {
                    label: Some("coupled stream-collide"),
                    timestamp_writes: None,
                });
                self.encode(&mut pass, Kernel::StreamCollide, self.current);
            }
            self.gpu.queue.submit([enc.finish()]);
        }
        self.current = 1 - self.current;
        self.gpu.check()
    }

    /// Applies a staged boundary's node changes at once, in a submission of their own (when a
    /// second boundary arrives before a step, as on a resume).
    fn flush_staged(&mut self) -> Result<(), FluidError> {
        let mut enc = self.gpu.device.create_command_encoder(&Default::default());
        let moving = self.moving.as_mut().expect("a boundary is staged");
        let slot = moving.exchange.encode_upload(&mut enc);
        {
            let m = self.moving.as_ref().expect("a boundary is staged");
            let mut pass = enc.begin_compute_pass(&Default::default());
            self.encode_node_changes(&mut pass, m, self.current);
        }
        let moving = self.moving.as_mut().expect("a boundary is staged");
        moving.exchange.encode_readback(&mut enc);
        let index = self.gpu.queue.submit([enc.finish()]);
        moving.exchange.after_submit(slot, index);
        moving.exchange.finish_readback(&self.gpu)
    }

    /// The adapter this backend runs on (name, backend, driver), e.g. for HDF5 attributes.
    pub fn adapter_info(&self) -> &AdapterSummary {
        self.gpu.adapter()
    }

    /// The device this backend runs on.
    pub fn device(&self) -> &GpuDevice {
        &self.gpu
    }

    /// Gives the device back, so that another lattice can be built on it without reopening it.
    pub fn into_device(self) -> GpuDevice {
        self.gpu
    }

    /// How the populations are split over storage buffers.
    pub fn layout(&self) -> &PopulationLayout {
        &self.layout
    }

    pub fn solid(&self) -> &[bool] {
        &self.solid
    }

    /// Threads per workgroup of the stream-collide kernel.
    pub fn stream_workgroup(&self) -> u32 {
        self.kernels.stream_workgroup
    }

    /// Runs the stream-collide kernel in workgroups of `size` threads from now on, a size checked
    /// against the device's limits (`workgroup::check`). The results are those of any other size.
    pub fn set_stream_workgroup(&mut self, size: u32) -> Result<(), FluidError> {
        workgroup::check(size, &self.gpu.limits)
            .map_err(|e| FluidError::Gpu(format!("{e} on {}", self.gpu.adapter.name)))?;
        if size != self.kernels.stream_workgroup {
            self.rebuild_stream_collide(self.fluctuations.is_some(), size);
        }
        self.gpu.check()
    }

    /// Compiles the stream-collide pipeline again (with noise when `thermal`, in workgroups of
    /// `size`) and binds it to the lattices.
    fn rebuild_stream_collide(&mut self, thermal: bool, size: u32) {
        let device = &self.gpu.device;
        self.kernels.stream_collide = Kernels::stream_collide(
            device,
            &self.grid,
            &self.layout,
            &self.relaxation,
            thermal,
            size,
        );
        self.kernels.stream_workgroup = size;
        self.stream_groups = stream_groups(
            device,
            &self.kernels.stream_collide,
            &self.params_buffer,
            &self.solid_buffer,
            &self.lattices,
            self.layout.streaming,
        );
    }

    pub fn relaxation(&self) -> Relaxation {
        self.relaxation
    }

    fn write_params(&mut self) {
        self.gpu
            .queue
            .write_buffer(&self.params_buffer, 0, bytemuck::bytes_of(&self.params));
    }

    fn encode(&self, pass: &mut wgpu::ComputePass<'_>, kernel: Kernel, current: usize) {
        let max = self.gpu.limits.max_compute_workgroups_per_dimension;
        match kernel {
            Kernel::BounceBackLinks => {
                if self.links.count() == 0 {
                    return;
                }
                let (x, y) = dispatch_size(self.links.count() as u32, max);
                pass.set_pipeline(&self.kernels.bounce_back_links[current]);
                pass.set_bind_group(0, &self.link_groups[current], &[]);
                pass.dispatch_workgroups(x, y, 1);
            }
            Kernel::StreamCollide => {
                let (x, y) =
                    dispatch_size_of(self.layout.cells, max, self.kernels.stream_workgroup);
                pass.set_pipeline(&self.kernels.stream_collide[current]);
                pass.set_bind_group(0, &self.stream_groups[current], &[]);
                pass.dispatch_workgroups(x, y, 1);
            }
        }
    }

    /// Runs a sequence of kernels in one submission (wgpu orders the dispatches of a pass and puts
    /// the barriers between them).
    pub fn run_kernels(&mut self, kernels: &[Kernel]) -> Result<(), FluidError> {
        if self.fluctuations.is_none() {
            return self.submit_kernels(kernels);
        }
        // Every step's draws have their own key in the uniform, which a write reaches only
        // between submissions: one submission per stream-collide.
        for part in kernels.split_inclusive(|k| *k == Kernel::StreamCollide) {
            if part.contains(&Kernel::StreamCollide) {
                self.advance_noise();
            }
            self.submit_kernels(part)?;
        }
        Ok(())
    }

    /// With fluctuations, writes the key of the next step's thermal draws to the uniform (before
    /// the submission of that step) and counts the step.
    fn advance_noise(&mut self) {
        if let Some(f) = self.fluctuations {
            self.params.noise_key = step_key(f.seed, self.noise_step);
            self.write_params();
            self.noise_step += 1;
        }
    }

    fn submit_kernels(&mut self, kernels: &[Kernel]) -> Result<(), FluidError> {
        let mut enc = self.gpu.device.create_command_encoder(&Default::default());
        {
            let mut pass = enc.begin_compute_pass(&wgpu::ComputePassDescriptor {
                label: Some("lb"),
                timestamp_writes: None,
            });
            let mut current = self.current;
            for &k in kernels {
                self.encode(&mut pass, k, current);
                if k == Kernel::StreamCollide {
                    current = 1 - current;
                }
            }
            self.current = current;
        }
        let index = self.gpu.queue.submit([enc.finish()]);
        self.in_flight.push_back(index);
        while self.in_flight.len() > MAX_IN_FLIGHT {
            let oldest = self.in_flight.pop_front().expect("the queue is not empty");
            adapter::WaitCounters::count(&self.gpu.waits.throttles);
            self.gpu
                .device
                .poll(wgpu::PollType::Wait {
                    submission_index: Some(oldest),
                    timeout: None,
                })
                .map_err(|e| FluidError::Gpu(format!("waiting for a step failed: {e}")))?;
        }
        self.gpu.check()
    }

    /// Advances `steps` LB steps in one submission; returns when they are queued, not finished.
    pub fn steps(&mut self, steps: usize) -> Result<(), FluidError> {
        let seq: Vec<Kernel> = (0..steps)
            .flat_map(|_| [Kernel::BounceBackLinks, Kernel::StreamCollide])
            .collect();
        self.run_kernels(&seq)
    }

    /// Blocks until the queued steps are done (for timing).
    pub fn finish(&mut self) -> Result<(), FluidError> {
        self.in_flight.clear();
        self.gpu.wait()
    }

    fn ensure_fields(&mut self) -> &FieldBuffers {
        if self.fields.is_none() {
            let device = &self.gpu.device;
            let arrays = [0, 1, 2, 3].map(|k| {
                device.create_buffer(&wgpu::BufferDescriptor {
                    label: Some(
                        [
                            "density deviation",
                            "velocity x",
                            "velocity y",
                            "velocity z",
                        ][k],
                    ),
                    size: self.layout.cells as u64 * 4,
                    usage: wgpu::BufferUsages::STORAGE | wgpu::BufferUsages::COPY_SRC,
                    mapped_at_creation: false,
                })
            });
            let groups = [0, 1].map(|k| {
                let mut b: Vec<&wgpu::Buffer> = vec![&self.params_buffer];
                b.extend(self.lattices[k].iter());
                b.extend(arrays.iter());
                bind_in_order(device, "update_fields", &self.kernels.update_fields[k], &b)
            });
            self.fields = Some(FieldBuffers { arrays, groups });
        }
        self.fields
            .as_ref()
            .expect("the field buffers were just created")
    }
}

/// Records the `update_fields` kernel on lattice `current` into the field arrays of `fb`.
fn record_update_fields(
    enc: &mut wgpu::CommandEncoder,
    kernels: &Kernels,
    fb: &FieldBuffers,
    current: usize,
    cells: u32,
    max_per_dimension: u32,
) {
    let mut pass = enc.begin_compute_pass(&Default::default());
    let (x, y) = dispatch_size(cells, max_per_dimension);
    pass.set_pipeline(&kernels.update_fields[current]);
    pass.set_bind_group(0, &fb.groups[current], &[]);
    pass.dispatch_workgroups(x, y, 1);
}

impl FluidSolver for GpuFluid {
    fn host_waits(&self) -> super::HostWaits {
        self.gpu.waits.read()
    }

    fn describe(&self) -> String {
        let kept = match self.layout.storage {
            Storage::F32 => "f32",
            Storage::F16 => "16-bit storage, f32 arithmetic",
        };
        let lattices = self.layout.streaming.described();
        format!("gpu ({kept}{lattices}, {})", self.gpu.adapter())
    }

    fn precision(&self) -> &'static str {
        // Collided in f32 either way; this is how the populations are kept.
        match self.layout.storage {
            Storage::F32 => "f32",
            Storage::F16 => "f16",
        }
    }

    fn device(&self) -> String {
        self.gpu.adapter().to_string()
    }

    fn solid(&self) -> &[bool] {
        &self.solid
    }

    fn grid(&self) -> Grid {
        self.grid
    }

    fn set_links(&mut self, links: &[Link]) -> Result<(), FluidError> {
        check_fixed_links(&self.grid, &self.fixed_solid, links)?;
        if links.len() > self.links.capacity() {
            self.links = LinkExchange::new(&self.gpu.device, links.len().next_power_of_two());
            self.link_groups = Self::link_groups(
                &self.gpu.device,
                &self.kernels,
                &self.params_buffer,
                &self.solid_buffer,
                &self.links,
                &self.lattices,
            );
        }
        self.links.upload(&self.gpu, links)?;
        self.params.link_count = links.len() as u32;
        self.write_params();
        self.gpu.check()
    }

    fn set_moving_boundary(
        &mut self,
        changes: &[NodeChange],
        links: Option<&[Link]>,
    ) -> Result<(), FluidError> {
        validate_node_changes(
            &self.grid,
            &self.solid,
            &self.fixed_solid,
            changes,
            &mut self.scratch,
        )?;
        // The device applies the changes at the start of the next step; the host mask takes them
        // now, to check the links against the mask they will meet.
        apply_node_changes(&mut self.solid, changes);
        if let Some(l) = links {
            self.checker
                .check(&self.grid, &self.solid, l, &mut self.moving_links)?;
        }
        if self.moving.as_ref().is_some_and(|m| m.exchange.staged()) {
            self.flush_staged()?;
        }
        let fits = self
            .moving
            .as_ref()
            .is_some_and(|m| m.exchange.fits(links.map(|l| l.len()), changes.len()));
        let mut restage = false;
        if !fits {
            if let Some(m) = self.moving.as_mut() {
                m.exchange.finish_readback(&self.gpu)?;
            }
            self.gpu.wait()?;
            let (lc, cc) = self.moving.as_ref().map_or((0, 0), |m| {
                (m.exchange.link_capacity(), m.exchange.change_capacity())
            });
            // Never below the old capacities: growing one list keeps the other's room.
            let want = self.build_moving(self.moving_links.len().max(lc), changes.len().max(cc))?;
            // New device buffers: the links in effect have to travel again.
            restage = links.is_none() && self.moving.is_some();
            self.moving = Some(want);
        }
        let moving = self.moving.as_mut().expect("built above");
        let staged_links = if restage {
            Some(self.moving_links.as_slice())
        } else {
            links.map(|_| self.moving_links.as_slice())
        };
        moving.exchange.stage(&self.gpu, staged_links, changes)?;
        Ok(())
    }

    fn moving_exchange(
        &mut self,
        forces: &mut Vec<[f64; 3]>,
        nodes: &mut Vec<[f64; 4]>,
    ) -> Result<(), FluidError> {
        forces.clear();
        nodes.clear();
        let Some(m) = self.moving.as_mut() else {
            return Ok(());
        };
        m.exchange.finish_readback(&self.gpu)?;
        let (f, e) = m.exchange.last();
        forces.extend(f.iter().map(|f| [f[0] as f64, f[1] as f64, f[2] as f64]));
        nodes.extend(e.iter().map(|e| e.map(|v| v as f64)));
        Ok(())
    }

    fn set_body_force(&mut self, force: [f64; 3]) {
        self.body_force = force;
        self.params.force = [force[0] as f32, force[1] as f32, force[2] as f32, 0.0];
        self.write_params();
    }

    fn gpu_mut(&mut self) -> Option<&mut GpuFluid> {
        Some(self)
    }

    fn step(&mut self) -> Result<(), FluidError> {
        if self.moving.is_some() {
            self.coupled_step()
        } else {
            self.steps(1)
        }
    }

    fn set_fluctuations(
        &mut self,
        fluctuations: Option<Fluctuations>,
        next_step: u64,
    ) -> Result<(), FluidError> {
        if let Some(f) = &fluctuations {
            f.check(self.rho0, &self.relaxation)
                .map_err(FluidError::Fluctuations)?;
        }
        if fluctuations.is_some() != self.fluctuations.is_some() {
            self.rebuild_stream_collide(fluctuations.is_some(), self.kernels.stream_workgroup);
        }
        self.fluctuations = fluctuations;
        self.params.noise_kt = fluctuations.map_or(0.0, |f| f.kt as f32);
        self.write_params();
        self.noise_step = next_step;
        self.gpu.check()
    }

    fn link_forces(&mut self, out: &mut Vec<[f64; 3]>) -> Result<(), FluidError> {
        self.links.download(&self.gpu, out)
    }

    fn fields(&mut self) -> Result<Fields, FluidError> {
        let n = self.layout.cells as u64;
        let max = self.gpu.limits.max_compute_workgroups_per_dimension;
        let current = self.current;
        self.ensure_fields();
        let fb = self.fields.as_ref().expect("field buffers exist");
        let staging = self.download.buffer(&self.gpu.device, 16 * n);
        let mut enc = self.gpu.device.create_command_encoder(&Default::default());
        record_update_fields(&mut enc, &self.kernels, fb, current, self.layout.cells, max);
        for (k, a) in fb.arrays.iter().enumerate() {
            enc.copy_buffer_to_buffer(a, 0, staging, k as u64 * 4 * n, 4 * n);
        }
        self.gpu.queue.submit([enc.finish()]);
        let cells = n as usize;
        let mut out = Fields {
            density: vec![self.rho0; cells],
            velocity: vec![[0.0; 3]; cells],
        };
        let (rho0, solid) = (self.rho0, &self.solid);
        self.download.read(&self.gpu, 16 * n, |v| {
            for c in 0..cells {
                if solid[c] {
                    continue;
                }
                out.density[c] = rho0 + v[c] as f64;
                out.velocity[c] = [
                    v[cells + c] as f64,
                    v[2 * cells + c] as f64,
                    v[3 * cells + c] as f64,
                ];
            }
        })?;
        Ok(out)
    }

    fn guard_stats(&mut self) -> Result<crate::fluid::GuardStats, FluidError> {
        let max = self.gpu.limits.max_compute_workgroups_per_dimension;
        let current = self.current;
        self.ensure_fields();
        if self.guard.is_none() {
            self.guard = Some(guard::GuardReduction::new(
                &self.gpu,
                self.layout.cells,
                self.rho0,
            ));
        }
        let fb = self.fields.as_ref().expect("field buffers exist");
        let reduction = self.guard.as_mut().expect("built above");
        let mut enc = self.gpu.device.create_command_encoder(&Default::default());
        record_update_fields(&mut enc, &self.kernels, fb, current, self.layout.cells, max);
        reduction.record(&self.gpu, &mut enc, &self.solid_buffer, &fb.arrays);
        self.gpu.queue.submit([enc.finish()]);
        let stats = reduction.read(&self.gpu, self.rho0)?;
        self.gpu.check()?;
        Ok(stats)
    }

    fn populations(&mut self) -> Result<Vec<f64>, FluidError> {
        self.read_populations()
    }

    fn set_populations(&mut self, g: &[f64]) -> Result<(), FluidError> {
        self.write_populations(g)
    }

    fn stored_populations(&mut self) -> Result<crate::fluid::Populations, FluidError> {
        // f32 holds both storages exactly: 16-bit values are deviations times a power of two.
        self.read_populations().map(crate::fluid::Populations::F32)
    }

    fn set_stored_populations(&mut self, g: &crate::fluid::Populations) -> Result<(), FluidError> {
        match g {
            crate::fluid::Populations::F64(v) => self.write_populations(v),
            crate::fluid::Populations::F32(v) => self.write_populations(v),
        }
    }

    fn visit_directions(
        &mut self,
        visit: &mut dyn FnMut(usize, DirectionValues<'_>) -> ControlFlow<()>,
    ) -> Result<(), FluidError> {
        self.visit_stored(visit)
    }

    fn load_directions(
        &mut self,
        fill: &mut dyn FnMut(usize, DirectionSlot<'_>) -> ControlFlow<()>,
    ) -> Result<(), FluidError> {
        self.load_stored(fill)
    }

    fn set_uniform_flow(&mut self, u: [f64; 3]) -> Result<(), FluidError> {
        self.store_uniform_flow(u)
    }
}
