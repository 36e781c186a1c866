//! The compute pipelines of the fluid backend, compiled once from the generated WGSL, and the
//! dispatch geometry they share. Holds no simulation state: the buffers they bind belong to
//! `GpuFluid`, which builds the bind groups by binding number ([`bind`]).

use super::buffers::{PopulationLayout, Streaming};
use super::codegen::{self, Arrangement, OperatorKind, WORKGROUP_SIZE};
use crate::fluid::{Grid, Relaxation};

/// The pipelines that touch populations come in pairs, indexed by the lattice the step starts
/// from: with two lattices both entries are one pipeline (bound to lattice 0 and to lattice 1);
/// in place they are the variants for an aligned and for a swapped lattice (`Arrangement::BOTH`).
pub struct Kernels {
    pub stream_collide: [wgpu::ComputePipeline; 2],
    /// Threads per workgroup of `stream_collide` (every other kernel has [`WORKGROUP_SIZE`]).
    pub stream_workgroup: u32,
    pub bounce_back_links: [wgpu::ComputePipeline; 2],
    pub reflect_moving_links: [wgpu::ComputePipeline; 2],
    pub scatter_moving_links: [wgpu::ComputePipeline; 2],
    pub update_moving_nodes: [wgpu::ComputePipeline; 2],
    pub apply_node_flags: wgpu::ComputePipeline,
    pub update_fields: [wgpu::ComputePipeline; 2],
    /// `align_in_place`, for an in-place lattice.
    pub align_in_place: Option<wgpu::ComputePipeline>,
}

pub fn operator_kind(relaxation: &Relaxation) -> OperatorKind {
    match relaxation {
        Relaxation::TwoRate { .. } => OperatorKind::TwoRate,
        Relaxation::Ladd { .. } => OperatorKind::Ladd,
        Relaxation::Mrt { .. } => OperatorKind::Mrt,
    }
}

fn module(device: &wgpu::Device, name: &str, source: String) -> wgpu::ShaderModule {
    device.create_shader_module(wgpu::ShaderModuleDescriptor {
        label: Some(name),
        source: wgpu::ShaderSource::Wgsl(source.into()),
    })
}

/// The pipeline of entry point `name` of `module`, its bind-group layout derived from the
/// bindings that entry point uses.
fn pipeline(
    device: &wgpu::Device,
    module: &wgpu::ShaderModule,
    name: &str,
    grid: &Grid,
) -> wgpu::ComputePipeline {
    // Keep in sync with the `override grid_*` constants of shaders/common.wgsl.
    let constants = [
        ("grid_nx", grid.nx as f64),
        ("grid_ny", grid.ny as f64),
        ("grid_nz", grid.nz as f64),
    ];
    device.create_compute_pipeline(&wgpu::ComputePipelineDescriptor {
        label: Some(name),
        layout: None,
        module,
        entry_point: Some(name),
        compilation_options: wgpu::PipelineCompilationOptions {
            constants: &constants,
            ..Default::default()
        },
        cache: None,
    })
}

/// `build(arrangement)` for the arrangements a lattice of `layout` takes: the aligned one twice
/// with two lattices, both in place.
fn per_arrangement<T: Clone>(
    layout: &PopulationLayout,
    mut build: impl FnMut(Arrangement) -> T,
) -> [T; 2] {
    match layout.streaming {
        Streaming::TwoLattices => {
            let one = build(Arrangement::Aligned);
            [one.clone(), one]
        }
        Streaming::InPlace => Arrangement::BOTH.map(build),
    }
}

impl Kernels {
    pub fn new(
        device: &wgpu::Device,
        grid: &Grid,
        layout: &PopulationLayout,
        relaxation: &Relaxation,
        stream_workgroup: u32,
    ) -> Self {
        let links = per_arrangement(layout, |a| {
            module(
                device,
                "bounce_back_links",
                codegen::bounce_back_links(layout, a),
            )
        });
        let nodes = per_arrangement(layout, |a| {
            module(
                device,
                "update_moving_nodes",
                codegen::update_moving_nodes(layout, a),
            )
        });
        let fields = per_arrangement(layout, |a| {
            module(device, "update_fields", codegen::update_fields(layout, a))
        });
        let both = |modules: &[wgpu::ShaderModule; 2], name: &str| {
            [0, 1].map(|k| pipeline(device, &modules[k], name, grid))
        };
        let align_in_place = (layout.streaming == Streaming::InPlace).then(|| {
            let m = module(device, "align_in_place", codegen::align_in_place(layout));
            pipeline(device, &m, "align_in_place", grid)
        });
        Self {
            stream_collide: Self::stream_collide(
                device,
                grid,
                layout,
                relaxation,
                false,
                stream_workgroup,
            ),
            stream_workgroup,
            bounce_back_links: both(&links, "bounce_back_links"),
            reflect_moving_links: both(&links, "reflect_moving_links"),
            scatter_moving_links: both(&links, "scatter_moving_links"),
            update_moving_nodes: both(&nodes, "update_moving_nodes"),
            apply_node_flags: pipeline(device, &nodes[0], "apply_node_flags", grid),
            update_fields: both(&fields, "update_fields"),
            align_in_place,
        }
    }
}

impl Kernels {
    /// The stream-collide pipelines of an operator, with thermal noise when `thermal`, in
    /// workgroups of `workgroup` threads.
    pub fn stream_collide(
        device: &wgpu::Device,
        grid: &Grid,
        layout: &PopulationLayout,
        relaxation: &Relaxation,
        thermal: bool,
        workgroup: u32,
    ) -> [wgpu::ComputePipeline; 2] {
        per_arrangement(layout, |a| {
            let stream = module(
                device,
                "stream_collide",
                codegen::stream_collide(layout, operator_kind(relaxation), thermal, workgroup, a),
            );
            pipeline(device, &stream, "stream_collide", grid)
        })
    }
}

/// Workgroup counts (x, y) covering `threads`; y is used only past the per-dimension limit, and the
/// kernels recover the linear index with `thread_index`.
pub fn dispatch_size(threads: u32, max_per_dimension: u32) -> (u32, u32) {
    dispatch_size_of(threads, max_per_dimension, WORKGROUP_SIZE)
}

/// [`dispatch_size`] for a kernel of `workgroup` threads per workgroup.
pub fn dispatch_size_of(threads: u32, max_per_dimension: u32, workgroup: u32) -> (u32, u32) {
    let groups = threads.div_ceil(workgroup).max(1);
    let x = groups.min(max_per_dimension);
    (x, groups.div_ceil(x))
}

/// A bind group of whole buffers at the given binding numbers (the `binding` constants of
/// `codegen`), for a pipeline whose layout holds exactly those bindings.
pub fn bind(
    device: &wgpu::Device,
    label: &str,
    pipeline: &wgpu::ComputePipeline,
    buffers: &[(u32, &wgpu::Buffer)],
) -> wgpu::BindGroup {
    let entries: Vec<wgpu::BindGroupEntry> = buffers
        .iter()
        .map(|(binding, b)| wgpu::BindGroupEntry {
            binding: *binding,
            resource: b.as_entire_binding(),
        })
        .collect();
    device.create_bind_group(&wgpu::BindGroupDescriptor {
        label: Some(label),
        layout: &pipeline.get_bind_group_layout(0),
        entries: &entries,
    })
}

/// A bind group whose entries are whole buffers at bindings 0, 1, 2, ...
pub fn bind_in_order(
    device: &wgpu::Device,
    label: &str,
    pipeline: &wgpu::ComputePipeline,
    buffers: &[&wgpu::Buffer],
) -> wgpu::BindGroup {
    let entries: Vec<wgpu::BindGroupEntry> = buffers
        .iter()
        .enumerate()
        .map(|(i, b)| wgpu::BindGroupEntry {
            binding: i as u32,
            resource: b.as_entire_binding(),
        })
        .collect();
    device.create_bind_group(&wgpu::BindGroupDescriptor {
        label: Some(label),
        layout: &pipeline.get_bind_group_layout(0),
        entries: &entries,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn dispatch_covers_every_thread_within_the_limit() {
        assert_eq!(dispatch_size(0, 65535), (1, 1));
        assert_eq!(dispatch_size(64, 65535), (1, 1));
        assert_eq!(dispatch_size(65, 65535), (2, 1));
        let (x, y) = dispatch_size(400 * 400 * 400, 65535);
        assert!(x <= 65535 && (x as u64 * y as u64 * 64) >= 64_000_000);
    }
}
