//! The wgpu fluid backend: the same LB step as `fluid::cpu`, in f32 deviations on a GPU or on a
//! software adapter (lavapipe).
//!
//! Files: `adapter` finds and opens a device; `buffers` plans how the populations are split over
//! storage bindings; `params` is the uniform; `codegen` writes the unrolled WGSL from the templates
//! in shaders/; `kernels` compiles the three pipelines; `exchange` holds the mapped staging areas.
//! [`GpuFluid`] owns one context created once (device, queue, pipelines, bind groups, staging
//! buffers) and ping-pongs two population lattices with two bind groups per kernel. It never falls
//! back to the CPU: without an adapter it fails with [`FluidError::NoAdapter`].
//!
//! This file holds the types; `construct` builds a [`GpuFluid`] and its bind groups, `step`
//! records and submits the kernels, `info` answers what it runs on and takes its settings,
//! `solver` is its `FluidSolver` impl, and `transfers` moves populations to and from the host.
//!
//! [`FluidError::NoAdapter`]: crate::fluid::FluidError::NoAdapter

pub mod adapter;
pub mod bandwidth;
pub mod buffers;
pub mod codegen;
mod construct;
pub mod exchange;
pub mod guard;
mod info;
pub mod kernels;
pub mod params;
mod solver;
mod step;
mod transfers;
pub mod workgroup;

pub use adapter::{AdapterSummary, GpuDevice, hardware_gpu_present, list_adapters};
pub use buffers::{MemoryLimits, PopulationLayout};

use super::boundary::{CheckedLinks, MovingLinkChecker};
use super::fluctuations::Fluctuations;
use super::{Grid, Relaxation};
pub use buffers::{HALF_SCALE, Storage, Streaming};
use exchange::{Download, LinkExchange, MovingExchange};
use kernels::Kernels;
use params::FluidParams;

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
