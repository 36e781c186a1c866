//! The one error type of the output module. Every variant names the file and the operation
//! that failed, so that a message alone tells the user which file to look at and what to change.
//! Nothing here decides whether an error is fatal: the caller does.

use std::path::PathBuf;

/// The error type of the HDF5 library, or an uninhabited stand-in when the crate is built
/// without the `hdf5` feature (the variants that carry it then cannot occur).
#[cfg(feature = "hdf5")]
pub type Hdf5Error = hdf5::Error;
/// The error type of the HDF5 library, or an uninhabited stand-in when the crate is built
/// without the `hdf5` feature (the variants that carry it then cannot occur).
#[cfg(not(feature = "hdf5"))]
pub type Hdf5Error = std::convert::Infallible;

/// Errors from writing or reading results and checkpoints.
#[derive(Debug, thiserror::Error)]
pub enum OutputError {
    /// This build of ciliasim has no HDF5 support.
    #[error(
        "cannot write {path}: this ciliasim was built without HDF5 support; \
         rebuild with the default feature `hdf5` (needs libhdf5-dev and pkg-config)"
    )]
    Disabled { path: PathBuf },
    /// The field geometry cannot describe a lattice.
    #[error("invalid field geometry for {path}: {reason}")]
    InvalidGeometry { path: PathBuf, reason: String },
    /// The HDF5 file could not be created or opened.
    #[error(
        "cannot {action} HDF5 file {path}: {source}; check that the folder exists, is writable, \
         and that no other program holds the file open"
    )]
    Open {
        path: PathBuf,
        action: &'static str,
        source: Hdf5Error,
    },
    /// Creating or writing a group, dataset or attribute failed.
    #[error("cannot write {object} in {path}: {source}; check free disk space and quotas")]
    Write {
        path: PathBuf,
        object: String,
        source: Hdf5Error,
    },
    /// Reading a group, dataset or attribute failed.
    #[error(
        "cannot read {object} from {path}: {source}; the file may be incomplete or not written by ciliasim"
    )]
    Read {
        path: PathBuf,
        object: String,
        source: Hdf5Error,
    },
    /// Flushing written data to disk failed.
    #[error("cannot flush {path} to disk after writing {object}: {source}; check free disk space")]
    Flush {
        path: PathBuf,
        object: String,
        source: Hdf5Error,
    },
    /// An array handed to the writer does not match the geometry or its own declared shape.
    #[error(
        "{object} for {path} has {got} values but {expected} are needed; this is a bug in the caller"
    )]
    Length {
        path: PathBuf,
        object: String,
        expected: usize,
        got: usize,
    },
    /// A metadata string contains a NUL character, which HDF5 strings cannot hold.
    #[error(
        "metadata field `{field}` for {path} contains a NUL character; remove it from the scene or command line"
    )]
    NulInString { path: PathBuf, field: String },
    /// A snapshot for this step was already written.
    #[error("a snapshot of step {step} already exists in {path}; each step can be written once")]
    SnapshotExists { path: PathBuf, step: u64 },
    /// A body mesh record is inconsistent in itself or with the topology of the first record.
    #[error("cannot record body meshes in {path}: {reason}")]
    Mesh { path: PathBuf, reason: String },
    /// A series was appended with a row length different from its first row.
    #[error(
        "series {series} in {path} has rows of {expected} values, this row has {got}; keep the row length fixed"
    )]
    SeriesWidth {
        path: PathBuf,
        series: String,
        expected: usize,
        got: usize,
    },
    /// A group or dataset name is not usable.
    #[error("cannot use `{name}` as a name in {path}: {reason}")]
    BadName {
        path: PathBuf,
        name: String,
        reason: &'static str,
    },
    /// A plain file operation (sidecar, temporary file, rename) failed.
    #[error("cannot {action} {path}: {source}; check that the folder exists and is writable")]
    Io {
        path: PathBuf,
        action: &'static str,
        source: std::io::Error,
    },
    /// The fluid backend could not hand over its populations for a checkpoint.
    #[error("cannot read the fluid's populations for the checkpoint: {reason}")]
    Populations { reason: String },
    /// A file opened as a checkpoint is not a usable ciliasim checkpoint.
    #[error("{path} is not a usable ciliasim checkpoint: {reason}")]
    NotACheckpoint { path: PathBuf, reason: String },
    /// A checkpoint's bytes are not those that were written: truncated, or changed on disk.
    #[error(
        "checkpoint {path} is damaged: {reason}; it was not opened. Resume from an earlier copy, or \
         rerun from the start"
    )]
    Damaged { path: PathBuf, reason: String },
    /// A checkpoint is intact but does not fit the run that would resume from it.
    #[error("checkpoint {path} does not fit this run: {reason}")]
    Mismatch { path: PathBuf, reason: String },
    /// An output file would overwrite an input of the run.
    #[error(
        "refusing to write {path}: it is the run's input {input}; choose another output file (--out)"
    )]
    WouldOverwriteInput { path: PathBuf, input: PathBuf },
    /// An output file exists and the run was not asked to replace it.
    #[error(
        "the {what} {path} already exists; pass --force to replace it, or choose another --out"
    )]
    Exists { path: PathBuf, what: &'static str },
    /// An existing file to be replaced is held (locked) by another process, normally a live run.
    #[error(
        "{path} is in use by another process (a run still writing it holds its lock); it was left \
         untouched: wait for that run, or choose another --out"
    )]
    InUse { path: PathBuf },
    /// The disk or the file size limit cannot take the next record.
    #[error(
        "not enough room to write {object} to {path}: it needs about {needed} bytes with the reserve, \
         {available} are free (disk space or `ulimit -f`); nothing of it was written, so the file \
         holds every earlier record"
    )]
    NoSpace {
        path: PathBuf,
        object: String,
        needed: u64,
        available: u64,
    },
}
