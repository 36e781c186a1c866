//! Results output: an HDF5 file per run with metadata, diagnostics time series, field snapshots
//! and free-form series, plus an XDMF sidecar so that ParaView opens the snapshots as a time
//! series. Checkpoints for restarts live in their own files (see [`write_checkpoint`]).
//!
//! This module owns the file layout and nothing else: it knows no fluid backend, scene or
//! stepper. Callers hand it plain values ([`RunMetadata`], [`FieldGeometry`], [`Diagnostics`],
//! slices of densities and velocities). Everything written is flushed before the call returns,
//! so a run killed between two writes leaves a file readable up to its last record.
//!
//! Layout of a results file (`run.h5`):
//!
//! ```text
//! /                       attributes: format, format_version, version, backend, precision,
//!                         device, scene_name, started, command_line, scene_text,
//!                         status ("running" until finish), steps_completed, wall_seconds
//! /diagnostics/step       (N,)    u64
//! /diagnostics/time       (N,)    f64
//! /diagnostics/mass       (N,)    f64
//! /diagnostics/momentum   (N, 3)  f64
//! /diagnostics/max_speed  (N,)    f64
//! /fields                 attributes: size (nx, ny, nz), origin (x, y, z), spacing
//! /fields/step_XXXXXXXX   attributes: step, time
//!     density             (nz, ny, nx)     shuffle + deflate
//!     velocity            (nz, ny, nx, 3)  shuffle + deflate
//! /meshes/{step (N,) u64, time (N,) f64}              one row per [`Recorder::write_meshes`]
//! /meshes/body_B          attribute name; nodes (M,) u32, triangles (T, 3) u32, written once
//!     position (N, 3 M), velocity (N, 3 M), strain (N, M)  f64, one row per record
//! /<group>/<name>         (N, len) f64, from [`Recorder::append_series`]
//! ```
//!
//! A run uses it like this:
//!
//! ```no_run
//! # #[cfg(feature = "hdf5")]
//! # fn main() -> Result<(), ciliasim::output::OutputError> {
//! use ciliasim::output::{Diagnostics, FieldGeometry, Recorder, RunMetadata};
//! let geometry = FieldGeometry { size: [64, 32, 16], origin: [0.5; 3], spacing: 1.0 };
//! let mut rec = Recorder::create("run.h5".as_ref(), &RunMetadata::default(), &geometry)?;
//! let (density, velocity) = (vec![1.0f32; 64 * 32 * 16], vec![[0.0f32; 3]; 64 * 32 * 16]);
//! rec.append_diagnostics(&Diagnostics { step: 0, time: 0.0, mass: 1.0, momentum: [0.0; 3], max_speed: 0.0 })?;
//! rec.write_snapshot(0, 0.0, &density, &velocity)?; // also rewrites run.xmf
//! rec.append_series("tips", "cilium_0", &[0.0, 1.0, 2.0])?;
//! rec.finish(1, 0.5, "completed")?;
//! # Ok(())
//! # }
//! # #[cfg(not(feature = "hdf5"))]
//! # fn main() {}
//! ```
//!
//! Arrays are C order with x fastest, the order of the fluid grid (cell x + nx (y + ny z)).
//! The scene text is a variable-length string attribute: its characters live in the file's
//! global heap, not in the object header, so the 64 KiB header limit on attributes does not
//! apply (a test writes a 200 KiB scene).

#[cfg(feature = "hdf5")]
mod checkpoint;
#[cfg(feature = "hdf5")]
mod digest;
mod error;
mod files;
#[cfg(feature = "hdf5")]
mod meshes;
#[cfg(feature = "hdf5")]
mod xdmf;

#[cfg(feature = "hdf5")]
mod recorder;
#[cfg(not(feature = "hdf5"))]
mod recorder_disabled;
mod summary;

#[cfg(feature = "hdf5")]
pub use checkpoint::{
    HEADER_BYTES, OpenCheckpoint, open_checkpoint, read_checkpoint, reseal_checkpoint,
    write_checkpoint, write_checkpoint_out,
};
pub use error::OutputError;
pub use files::{RunFiles, SPACE_RESERVE, ensure_space, same_file, writable_bytes};
#[cfg(feature = "hdf5")]
pub use recorder::Recorder;
#[cfg(not(feature = "hdf5"))]
pub use recorder_disabled::{
    HEADER_BYTES, OpenCheckpoint, Recorder, open_checkpoint, read_checkpoint, reseal_checkpoint,
    write_checkpoint, write_checkpoint_out,
};
pub use summary::{RunRecord, read_run_record};

/// The state of a run at one step.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Checkpoint {
    pub step: u64,
    pub time: f64,
    /// Cells along x, y, z.
    pub size: [usize; 3],
    /// Population deviations, direction-major: population i of cell c at i * cells + c, in the
    /// precision the fluid backend keeps them in (the file stores f64 either way).
    pub populations: crate::fluid::Populations,
    /// Any further state, by name (a name is an HDF5 link name: no `/`).
    pub arrays: std::collections::BTreeMap<String, Vec<f64>>,
    /// The scene text of the run, so a restart can refuse a different scene. The file stores it
    /// and its checksum; [`read_checkpoint`] compares the checksum with the expected scene and,
    /// when they agree, returns the expected text here without reading the stored one.
    pub scene_text: String,
}

/// Where the populations of a checkpoint being written come from: one direction at a time, so
/// that the whole lattice is never copied on the host (a fluid backend lends its lattice in
/// place or reads it back direction by direction).
pub trait PopulationSource {
    /// Populations per cell.
    fn directions(&self) -> usize;
    /// Hands `take` the deviations of direction 0, 1, ... in turn (every cell, in the grid's
    /// order), stopping at the first error, its own or `take`'s.
    fn each_direction(
        &mut self,
        take: &mut dyn FnMut(usize, crate::fluid::DirectionValues<'_>) -> Result<(), OutputError>,
    ) -> Result<(), OutputError>;
}

/// A held copy of populations as a [`PopulationSource`]: `cells` values a direction.
pub struct HeldPopulations<'a> {
    pub populations: &'a crate::fluid::Populations,
    pub cells: usize,
}

impl PopulationSource for HeldPopulations<'_> {
    fn directions(&self) -> usize {
        self.populations.len() / self.cells.max(1)
    }

    fn each_direction(
        &mut self,
        take: &mut dyn FnMut(usize, crate::fluid::DirectionValues<'_>) -> Result<(), OutputError>,
    ) -> Result<(), OutputError> {
        for i in 0..self.directions() {
            take(i, self.populations.direction(i, self.cells))?;
        }
        Ok(())
    }
}

/// A [`Checkpoint`] as it is written: the same contents, with the populations streamed from a
/// [`PopulationSource`] instead of held.
pub struct CheckpointOut<'a> {
    pub step: u64,
    pub time: f64,
    /// Cells along x, y, z.
    pub size: [usize; 3],
    pub populations: &'a mut dyn PopulationSource,
    pub arrays: &'a std::collections::BTreeMap<String, Vec<f64>>,
    pub scene_text: &'a str,
}

/// What a checkpoint must hold to resume a given run; the reader refuses any other shape, type,
/// step or value range, and compares it before anything large is read.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct CheckpointLayout {
    /// Cells along x, y, z of the lattice.
    pub size: [usize; 3],
    /// Populations per cell.
    pub directions: usize,
    /// Every further array by name, with its length.
    pub arrays: std::collections::BTreeMap<String, usize>,
    /// Arrays whose length the state decides (the cells the bodies cover), by name: at most
    /// `.0` values, in whole records of `.1`.
    pub variable_arrays: std::collections::BTreeMap<String, (usize, usize)>,
    /// The scene text of the run; the checkpoint stores its checksum.
    pub scene_text: String,
    /// The latest step a checkpoint of this run can hold.
    pub max_step: u64,
    /// The largest population deviation |f_i - w_i rho_0| a stable state has.
    pub population_bound: f64,
    /// Read the populations into f32, for a backend that keeps them in f32 or 16 bits: half the
    /// memory of an f64 copy. An f64 file's values round to nearest, as the backend would round
    /// them; an f32 run's checkpoint holds f32 values and comes back unchanged.
    pub f32_populations: bool,
}

/// Who made a results file, with what, and from which scene. Written once, as root attributes.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct RunMetadata {
    /// ciliasim version (`CARGO_PKG_VERSION`).
    pub version: String,
    /// Fluid backend, for example "cpu" or "gpu".
    pub backend: String,
    /// Floating-point precision of the fluid backend, for example "f32".
    pub precision: String,
    /// Device description, for example the adapter name.
    pub device: String,
    /// Name of the scene (file stem or the name inside the scene).
    pub scene_name: String,
    /// The full scene text as read, so that a result can be rerun from its file alone.
    pub scene_text: String,
    /// Start time of the run, ISO 8601.
    pub started: String,
    /// The command line that started the run.
    pub command_line: String,
}

/// Where the lattice nodes of a snapshot sit in space.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FieldGeometry {
    /// Cells along x, y, z.
    pub size: [usize; 3],
    /// Position of the node of cell (0, 0, 0), x, y, z. The stepper passes 0.5 on each axis
    /// because lattice nodes sit at cell centres.
    pub origin: [f64; 3],
    /// Distance between neighbouring nodes, the same on every axis.
    pub spacing: f64,
}

impl FieldGeometry {
    /// Number of cells, the length a density slice must have.
    pub fn cells(&self) -> usize {
        self.size.iter().product()
    }

    /// Shape of a scalar field in the file and in XDMF: (nz, ny, nx), slowest axis first.
    pub fn shape_zyx(&self) -> [usize; 3] {
        [self.size[2], self.size[1], self.size[0]]
    }
}

/// One body's surface at one mesh record, as plain arrays: `triangles` index the per-node arrays,
/// and `nodes` says which node of the body each mesh node is. Every record of a run must give
/// the same bodies with the same `name`, `nodes` and `triangles`; only the per-node values move.
#[derive(Clone, Copy, Debug)]
pub struct BodyMesh<'a> {
    /// The body as the run names it, for example "cilium 0".
    pub name: &'a str,
    pub nodes: &'a [u32],
    /// Corners counter-clockwise seen from the fluid.
    pub triangles: &'a [[u32; 3]],
    pub positions: &'a [[f64; 3]],
    pub velocities: &'a [[f64; 3]],
    /// A scalar strain per node (the caller says which; ciliasim records the mean relative
    /// extension of the springs at the node).
    pub strain: &'a [f64],
}

/// One row of the diagnostics time series.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Diagnostics {
    pub step: u64,
    pub time: f64,
    /// Total fluid mass, lattice units.
    pub mass: f64,
    /// Total fluid momentum, x, y, z, lattice units.
    pub momentum: [f64; 3],
    /// Largest fluid speed on the lattice, lattice units.
    pub max_speed: f64,
}

/// Floating-point types a field snapshot can be written in. Sealed: only `f32` and `f64`,
/// the two types XDMF describes as `NumberType="Float"`.
#[cfg(feature = "hdf5")]
pub trait FieldScalar: hdf5::H5Type + Copy + sealed::Sealed {
    /// Bytes per value, the XDMF `Precision`.
    const PRECISION: usize;
}

/// Floating-point types a field snapshot can be written in (`f32` or `f64`).
#[cfg(not(feature = "hdf5"))]
pub trait FieldScalar: Copy + sealed::Sealed {
    /// Bytes per value, the XDMF `Precision`.
    const PRECISION: usize;
}

impl FieldScalar for f32 {
    const PRECISION: usize = 4;
}

impl FieldScalar for f64 {
    const PRECISION: usize = 8;
}

mod sealed {
    pub trait Sealed {}
    impl Sealed for f32 {}
    impl Sealed for f64 {}
}
