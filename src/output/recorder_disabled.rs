//! [`Recorder`] in a build without the `hdf5` feature: the same API, whose `create` refuses
//! with [`OutputError::Disabled`] so that a run asked to write results says why it cannot,
//! instead of running without output. It must never pretend to have written anything.

use std::path::{Path, PathBuf};

use super::{
    BodyMesh, Checkpoint, CheckpointLayout, CheckpointOut, Diagnostics, FieldGeometry, FieldScalar,
    OutputError, RunMetadata,
};

/// Stand-in for the HDF5 results file; it cannot be created in this build.
pub struct Recorder {
    never: std::convert::Infallible,
}

impl Recorder {
    /// Always fails: this build has no HDF5 support.
    pub fn replace(
        path: &Path,
        meta: &RunMetadata,
        geometry: &FieldGeometry,
    ) -> Result<Recorder, OutputError> {
        Self::create(path, meta, geometry)
    }

    /// Always fails: this build has no HDF5 support.
    pub fn create(
        path: &Path,
        _meta: &RunMetadata,
        _geometry: &FieldGeometry,
    ) -> Result<Recorder, OutputError> {
        Err(OutputError::Disabled {
            path: PathBuf::from(path),
        })
    }

    pub fn path(&self) -> &Path {
        match self.never {}
    }

    pub fn xdmf_path(&self) -> &Path {
        match self.never {}
    }

    pub fn diagnostics_rows(&self) -> usize {
        match self.never {}
    }

    pub fn append_diagnostics(&mut self, _d: &Diagnostics) -> Result<(), OutputError> {
        match self.never {}
    }

    pub fn set_attributes(
        &mut self,
        _group: &str,
        _values: &[(&str, Vec<f64>)],
    ) -> Result<(), OutputError> {
        match self.never {}
    }

    pub fn write_meshes(
        &mut self,
        _step: u64,
        _time: f64,
        _meshes: &[BodyMesh],
    ) -> Result<(), OutputError> {
        match self.never {}
    }

    pub fn append_series(
        &mut self,
        _group: &str,
        _name: &str,
        _values: &[f64],
    ) -> Result<(), OutputError> {
        match self.never {}
    }

    pub fn write_snapshot<T: FieldScalar>(
        &mut self,
        _step: u64,
        _time: f64,
        _density: &[T],
        _velocity: &[[T; 3]],
    ) -> Result<(), OutputError> {
        match self.never {}
    }

    pub fn finish(
        self,
        _steps_done: u64,
        _wall_seconds: f64,
        _status: &str,
    ) -> Result<(), OutputError> {
        match self.never {}
    }
}

/// Bytes of the checksum header before the HDF5 part of a checkpoint (as with HDF5).
pub const HEADER_BYTES: u64 = 512;

/// Always fails: this build has no HDF5 support, so it cannot write checkpoints.
pub fn write_checkpoint(path: &Path, _checkpoint: &Checkpoint) -> Result<(), OutputError> {
    Err(OutputError::Disabled {
        path: PathBuf::from(path),
    })
}

/// Always fails: this build has no HDF5 support, so it cannot write checkpoints.
pub fn write_checkpoint_out(
    path: &Path,
    _checkpoint: &mut CheckpointOut,
) -> Result<(), OutputError> {
    Err(OutputError::Disabled {
        path: PathBuf::from(path),
    })
}

/// Stand-in for an opened checkpoint; none can be opened in this build.
pub struct OpenCheckpoint {
    pub step: u64,
    pub time: f64,
    pub arrays: std::collections::BTreeMap<String, Vec<f64>>,
    never: std::convert::Infallible,
}

impl OpenCheckpoint {
    pub fn read_direction(
        &self,
        _i: usize,
        _slot: crate::fluid::DirectionSlot<'_>,
    ) -> Result<(), OutputError> {
        match self.never {}
    }
}

/// Always fails: this build has no HDF5 support, so it cannot read checkpoints.
pub fn open_checkpoint(
    path: &Path,
    _expected: &CheckpointLayout,
) -> Result<OpenCheckpoint, OutputError> {
    Err(OutputError::Disabled {
        path: PathBuf::from(path),
    })
}

/// Always fails: this build has no HDF5 support, so it cannot read checkpoints.
pub fn read_checkpoint(
    path: &Path,
    _expected: &CheckpointLayout,
) -> Result<Checkpoint, OutputError> {
    Err(OutputError::Disabled {
        path: PathBuf::from(path),
    })
}

/// Always fails: this build has no HDF5 support, so it has no checkpoints to reseal.
pub fn reseal_checkpoint(path: &Path) -> Result<(), OutputError> {
    Err(OutputError::Disabled {
        path: PathBuf::from(path),
    })
}
