//! The stability guard's reduction on the device (`shaders/guard_reduce.wgsl`): the fields are
//! computed into their device arrays as for a read-back, reduced to one partial per workgroup of
//! 4096 cells (256 threads of 16 cells), and only the partials (48 bytes per 4096 cells) are read
//! back and merged here. One cell a thread, the reduction took five stream-collide steps of a
//! 160^3 lattice on lavapipe, whose barriers are costly.

use super::GpuDevice;
use super::exchange::Download;
use crate::fluid::{FluidError, GuardStats};
use bytemuck::{Pod, Zeroable};

/// Threads per workgroup of the reduction (the shader's `@workgroup_size`).
pub const GUARD_WORKGROUP: u32 = 256;

/// Cells each thread folds before the workgroup's tree (the shader's `CELLS_PER_THREAD`).
pub const CELLS_PER_THREAD: u32 = 16;

/// Bytes of one workgroup's partial (the shader's `Partial`).
const PARTIAL_BYTES: u64 = 48;

#[repr(C)]
#[derive(Clone, Copy, Pod, Zeroable)]
struct GuardParams {
    cells: u32,
    rho0: f32,
    pad: [u32; 2],
}

/// The reduction pipeline and its buffers for one lattice.
pub struct GuardReduction {
    pipeline: wgpu::ComputePipeline,
    params: wgpu::Buffer,
    partials: wgpu::Buffer,
    groups: (u32, u32),
    download: Download,
}

impl GuardReduction {
    pub fn new(gpu: &GpuDevice, cells: u32, rho0: f64) -> Self {
        let device = &gpu.device;
        let module = device.create_shader_module(wgpu::ShaderModuleDescriptor {
            label: Some("guard_reduce"),
            source: wgpu::ShaderSource::Wgsl(
                include_str!("../../../shaders/guard_reduce.wgsl").into(),
            ),
        });
        let pipeline = device.create_compute_pipeline(&wgpu::ComputePipelineDescriptor {
            label: Some("guard_reduce"),
            layout: None,
            module: &module,
            entry_point: Some("guard_reduce"),
            compilation_options: Default::default(),
            cache: None,
        });
        let total = cells.div_ceil(GUARD_WORKGROUP * CELLS_PER_THREAD).max(1);
        let x = total.min(gpu.limits.max_compute_workgroups_per_dimension);
        let groups = (x, total.div_ceil(x));
        let params = GuardParams {
            cells,
            rho0: rho0 as f32,
            pad: [0; 2],
        };
        let params = {
            use wgpu::util::DeviceExt;
            device.create_buffer_init(&wgpu::util::BufferInitDescriptor {
                label: Some("guard params"),
                contents: bytemuck::bytes_of(&params),
                usage: wgpu::BufferUsages::UNIFORM,
            })
        };
        let partials = device.create_buffer(&wgpu::BufferDescriptor {
            label: Some("guard partials"),
            size: Self::partial_count(groups) * PARTIAL_BYTES,
            usage: wgpu::BufferUsages::STORAGE | wgpu::BufferUsages::COPY_SRC,
            mapped_at_creation: false,
        });
        Self {
            pipeline,
            params,
            partials,
            groups,
            download: Download::default(),
        }
    }

    fn partial_count(groups: (u32, u32)) -> u64 {
        groups.0 as u64 * groups.1 as u64
    }

    /// Records the reduction of `fields` (density deviation, velocity x, y, z) over the cells
    /// `solid` does not flag, and the copy of its partials into the download buffer.
    pub fn record(
        &mut self,
        gpu: &GpuDevice,
        enc: &mut wgpu::CommandEncoder,
        solid: &wgpu::Buffer,
        fields: &[wgpu::Buffer; 4],
    ) {
        let device = &gpu.device;
        let entries: Vec<wgpu::BindGroupEntry> = [&self.params, solid]
            .into_iter()
            .chain(fields.iter())
            .chain([&self.partials])
            .enumerate()
            .map(|(k, b)| wgpu::BindGroupEntry {
                binding: k as u32,
                resource: b.as_entire_binding(),
            })
            .collect();
        let group = device.create_bind_group(&wgpu::BindGroupDescriptor {
            label: Some("guard_reduce"),
            layout: &self.pipeline.get_bind_group_layout(0),
            entries: &entries,
        });
        {
            let mut pass = enc.begin_compute_pass(&Default::default());
            pass.set_pipeline(&self.pipeline);
            pass.set_bind_group(0, &group, &[]);
            pass.dispatch_workgroups(self.groups.0, self.groups.1, 1);
        }
        let bytes = Self::partial_count(self.groups) * PARTIAL_BYTES;
        let staging = self.download.buffer(device, bytes);
        enc.copy_buffer_to_buffer(&self.partials, 0, staging, 0, bytes);
    }

    /// Reads the partials back (after the submission of [`Self::record`]) and merges them in
    /// workgroup order, ties going to the lower cell as on the device.
    pub fn read(&self, gpu: &GpuDevice, rho0: f64) -> Result<GuardStats, FluidError> {
        let count = Self::partial_count(self.groups);
        let mut g = GuardStats {
            min_density: f64::INFINITY,
            max_speed: -1.0,
            ..GuardStats::default()
        };
        let mut sum_drho = 0.0;
        const NONE: u32 = u32::MAX;
        self.download.read(gpu, count * PARTIAL_BYTES, |v| {
            for p in v.chunks_exact(12) {
                let bits = |k: usize| p[k].to_bits();
                sum_drho += p[0] as f64;
                for a in 0..3 {
                    g.momentum[a] += p[1 + a] as f64;
                }
                g.fluid_cells += bits(9) as u64;
                if bits(5) != NONE && (p[4] as f64) > g.max_speed {
                    g.max_speed = p[4] as f64;
                    g.fastest = bits(5) as usize;
                }
                if bits(7) != NONE && (p[6] as f64) < g.min_density {
                    g.min_density = p[6] as f64;
                    g.lowest = bits(7) as usize;
                }
                if bits(8) != NONE {
                    let c = bits(8) as usize;
                    g.non_finite = Some(g.non_finite.map_or(c, |b| b.min(c)));
                }
            }
        })?;
        // Sum the deviations, then add the rest mass: f32 partial sums of rho itself would lose
        // the digits of a small mass change.
        let finite_cells = g.fluid_cells;
        g.mass = finite_cells as f64 * rho0 + sum_drho;
        g.max_speed = g.max_speed.max(0.0);
        Ok(g)
    }
}
