//! Building a [`GpuFluid`]: its buffers, pipelines and the bind groups that join them.

use super::codegen::binding;
use super::exchange::{Download, LinkExchange, MovingExchange};
use super::kernels::{Kernels, bind, bind_in_order};
use super::params::FluidParams;
use super::{
    FieldBuffers, GpuDevice, GpuFluid, MemoryLimits, Moving, PopulationLayout, Storage, Streaming,
    workgroup,
};
use crate::fluid::boundary::{CheckedLinks, MovingLinkChecker};
use crate::fluid::{FluidError, FluidSetup};
use crate::lattice::Q;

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

    pub(super) fn link_groups(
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
    pub(super) fn build_moving(&self, links: usize, changes: usize) -> Result<Moving, FluidError> {
        let exchange = MovingExchange::new(&self.gpu, links, changes)?;
        let device = &self.gpu.device;
        let k = &self.kernels;
        let e = &exchange;
        // One bind group per lattice (the two of a ping-pong pair, or the in-place lattice's two
        // arrangements): the kernel's own buffers, then the lattice's directions from `first`.
        let per_lattice = |label: &str,
                           pipelines: &[wgpu::ComputePipeline; 2],
                           own: &[(u32, &wgpu::Buffer)],
                           first: u32| {
            [0, 1].map(|l| {
                let mut b = own.to_vec();
                b.extend(Self::lattice_entries(&self.lattices[l], first));
                bind(device, label, &pipelines[l], &b)
            })
        };
        let reflect = per_lattice(
            "reflect_moving_links",
            &k.reflect_moving_links,
            &[
                (binding::PARAMS, &self.params_buffer),
                (binding::MOVING_PARAMS, &e.params),
                (binding::MOVING_LINKS, &e.links),
                (binding::MOVING_FORCES, &e.forces),
                (binding::REFLECTED, &e.reflected),
            ],
            binding::LINK_LATTICE,
        );
        let scatter = per_lattice(
            "scatter_moving_links",
            &k.scatter_moving_links,
            &[
                (binding::PARAMS, &self.params_buffer),
                (binding::MOVING_PARAMS, &e.params),
                (binding::MOVING_LINKS, &e.links),
                (binding::REFLECTED, &e.reflected),
            ],
            binding::LINK_LATTICE,
        );
        let nodes = per_lattice(
            "update_moving_nodes",
            &k.update_moving_nodes,
            &[
                (binding::PARAMS, &self.params_buffer),
                (binding::NODES_MOVING_PARAMS, &e.params),
                (binding::NODE_CHANGES, &e.changes),
                (binding::NODE_EXCHANGE, &e.exchange),
                (binding::NODES_SOLID, &self.solid_buffer),
            ],
            binding::NODES_LATTICE,
        );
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

    /// Compiles the stream-collide pipeline again (with noise when `thermal`, in workgroups of
    /// `size`) and binds it to the lattices.
    pub(super) fn rebuild_stream_collide(&mut self, thermal: bool, size: u32) {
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

    pub(super) fn ensure_fields(&mut self) -> &FieldBuffers {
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
