//! Checkpoints: everything a run needs to continue after an interruption, in one HDF5 file per
//! checkpoint, separate from the results file so that results stay small and a checkpoint can
//! be overwritten at every cadence.
//!
//! A checkpoint is written to `<path>.partial` and renamed over `<path>` only once complete,
//! checksummed and synced, so a run killed while writing keeps its previous checkpoint intact.
//!
//! A checkpoint is never trusted. Its first [`HEADER_BYTES`] bytes are an HDF5 user block (which
//! HDF5 and h5py skip) holding a text header: a magic line, the file's length and a 64-bit
//! checksum of every byte after the header. The header is canonical (zero-padded, nothing free
//! in it), so a changed byte anywhere in the file is found. [`read_checkpoint`] reads the raw file and checks the
//! length and the checksum before HDF5 sees a single byte: libhdf5 trusts its own metadata, and a
//! flipped byte in it can crash or hang the library. Then, inside the file, only fixed-size
//! numbers are read (the stored strings are for people: a damaged string length is how libhdf5
//! was made to allocate without bound), each attribute and dataset is checked for its type and
//! shape against the [`CheckpointLayout`] of the run before it is read, and every value read is
//! checked for range: the step, the scene (by checksum), finite and bounded populations, finite
//! body states.
//!
//! Layout: user block (header); root attributes `format` ("ciliasim-checkpoint", for people),
//! `format_version` (2), `step`, `time`, `size` (nx, ny, nz), `scene_digest`, `scene_text` (for
//! people); dataset `/populations` (q, nz, ny, nx) f64, the population deviations
//! structure-of-arrays in the fluid backend's order; datasets `/arrays/<name>` (1-D f64) for any
//! other state (solid node positions and velocities, ...).

use std::collections::BTreeMap;
use std::io::{Read, Seek, SeekFrom, Write};
use std::path::{Path, PathBuf};
use std::str::FromStr;

use hdf5::types::VarLenUnicode;
use hdf5::{File, FileBuilder, H5Type};

use super::digest::{Digest, digest};
use super::{Checkpoint, CheckpointLayout, CheckpointOut, HeldPopulations, OutputError};
use crate::fluid::{DirectionSlot, DirectionValues, Populations};
use ndarray::ArrayView3;

const FORMAT: &str = "ciliasim-checkpoint";
const FORMAT_VERSION: u32 = 2;
/// Bytes of the header before the HDF5 part: the HDF5 user block, whose size must be a power of
/// two of at least 512.
pub const HEADER_BYTES: u64 = 512;
const MAGIC: &str = "ciliasim checkpoint\n";
/// Bytes a checkpoint may hold besides its arrays: HDF5 metadata and the stored scene text.
const OVERHEAD_BYTES: u64 = 1 << 20;

fn header(length: u64, checksum: u64) -> [u8; HEADER_BYTES as usize] {
    let text = format!(
        "{MAGIC}format_version {FORMAT_VERSION}\nlength {length}\nchecksum {checksum:016x}\n\
         The checksum covers every byte after this {HEADER_BYTES}-byte header.\n"
    );
    let mut h = [0u8; HEADER_BYTES as usize];
    h[..text.len()].copy_from_slice(text.as_bytes());
    h
}

/// Writes `checkpoint` to `path`, replacing an earlier checkpoint there only once the new one is
/// complete.
pub fn write_checkpoint(path: &Path, checkpoint: &Checkpoint) -> Result<(), OutputError> {
    let cells = checkpoint
        .size
        .iter()
        .try_fold(1usize, |p, &n| p.checked_mul(n))
        .unwrap_or(0);
    if cells == 0
        || checkpoint.populations.is_empty()
        || !checkpoint.populations.len().is_multiple_of(cells)
    {
        return Err(OutputError::Length {
            path: path.to_path_buf(),
            object: "/populations (a whole number of directions times the cells)".into(),
            expected: cells.max(1) * 19,
            got: checkpoint.populations.len(),
        });
    }
    let mut held = HeldPopulations {
        populations: &checkpoint.populations,
        cells,
    };
    write_checkpoint_out(
        path,
        &mut CheckpointOut {
            step: checkpoint.step,
            time: checkpoint.time,
            size: checkpoint.size,
            populations: &mut held,
            arrays: &checkpoint.arrays,
            scene_text: &checkpoint.scene_text,
        },
    )
}

/// [`write_checkpoint`] with the populations streamed from their source one direction at a
/// time, each written into its slab of `/populations` as it comes: the file is the same, and
/// the host holds no copy of the lattice.
pub fn write_checkpoint_out(
    path: &Path,
    checkpoint: &mut CheckpointOut,
) -> Result<(), OutputError> {
    let cells = checkpoint
        .size
        .iter()
        .try_fold(1usize, |p, &n| p.checked_mul(n))
        .unwrap_or(0);
    let q = checkpoint.populations.directions();
    let values = cells
        .checked_mul(q)
        .filter(|&v| v > 0)
        .ok_or_else(|| OutputError::Length {
            path: path.to_path_buf(),
            object: "/populations (a whole number of directions times the cells)".into(),
            expected: cells.max(1) * 19,
            got: 0,
        })?;
    let mut partial = path.as_os_str().to_owned();
    partial.push(".partial");
    let partial = PathBuf::from(partial);
    let values = values + checkpoint.arrays.values().map(Vec::len).sum::<usize>();
    super::ensure_space(
        &partial,
        "the checkpoint",
        (values as u64 * 8)
            .saturating_add(checkpoint.scene_text.len() as u64)
            .saturating_add(OVERHEAD_BYTES),
    )?;
    let result = write_hdf5(&partial, path, checkpoint, q, cells).and_then(|()| seal(&partial));
    if let Err(e) = result {
        // A partial checkpoint is of no use and may fill the disk that made the write fail.
        let _ = std::fs::remove_file(&partial);
        return Err(e);
    }
    std::fs::rename(&partial, path).map_err(|source| OutputError::Io {
        path: path.to_path_buf(),
        action: "move the finished checkpoint into place at",
        source,
    })
}

fn write_hdf5(
    partial: &Path,
    path: &Path,
    checkpoint: &mut CheckpointOut,
    q: usize,
    cells: usize,
) -> Result<(), OutputError> {
    let write_err = |object: &str| {
        let partial = partial.to_path_buf();
        let object = object.to_string();
        move |source| OutputError::Write {
            path: partial,
            object,
            source,
        }
    };
    let text = |value: &str, field: &str| {
        VarLenUnicode::from_str(value).map_err(|_| OutputError::NulInString {
            path: path.to_path_buf(),
            field: field.to_string(),
        })
    };
    let file = FileBuilder::new()
        .with_fcpl(|p| p.userblock(HEADER_BYTES))
        .create(partial)
        .map_err(|source| OutputError::Open {
            path: partial.to_path_buf(),
            action: "create",
            source,
        })?;
    for (name, value) in [("format", FORMAT), ("scene_text", checkpoint.scene_text)] {
        let v = text(value, name)?;
        file.new_attr::<VarLenUnicode>()
            .create(name)
            .and_then(|a| a.write_scalar(&v))
            .map_err(write_err(name))?;
    }
    file.new_attr::<u32>()
        .create("format_version")
        .and_then(|a| a.write_scalar(&FORMAT_VERSION))
        .map_err(write_err("format_version"))?;
    for (name, value) in [
        ("step", checkpoint.step),
        ("scene_digest", digest(checkpoint.scene_text.as_bytes())),
    ] {
        file.new_attr::<u64>()
            .create(name)
            .and_then(|a| a.write_scalar(&value))
            .map_err(write_err(name))?;
    }
    file.new_attr::<f64>()
        .create("time")
        .and_then(|a| a.write_scalar(&checkpoint.time))
        .map_err(write_err("time"))?;
    file.new_attr::<u64>()
        .shape([3])
        .create("size")
        .and_then(|a| a.write_raw(&checkpoint.size.map(|n| n as u64)))
        .map_err(write_err("size"))?;
    let [nx, ny, nz] = checkpoint.size;
    // Stored as f64 whatever the run's precision; HDF5 widens f32 values exactly. One direction
    // at a time, each into its slab (i, .., .., ..).
    let populations = file
        .new_dataset::<f64>()
        .shape([q, nz, ny, nx])
        .create("populations")
        .map_err(write_err("/populations"))?;
    let mut written = 0;
    checkpoint.populations.each_direction(&mut |i, values| {
        if i != written || i >= q || values.len() != cells {
            return Err(OutputError::Length {
                path: path.to_path_buf(),
                object: format!(
                    "direction {i} of /populations (directions in order, one value a cell)"
                ),
                expected: cells,
                got: values.len(),
            });
        }
        let slab = (i, .., .., ..);
        match values {
            DirectionValues::F64(v) => ArrayView3::from_shape((nz, ny, nx), v)
                .map_err(|e| hdf5::Error::from(e.to_string()))
                .and_then(|a| populations.write_slice(a, slab)),
            DirectionValues::F32(v) => ArrayView3::from_shape((nz, ny, nx), v)
                .map_err(|e| hdf5::Error::from(e.to_string()))
                .and_then(|a| populations.write_slice(a, slab)),
        }
        .map_err(write_err(&format!("direction {i} of /populations")))?;
        written += 1;
        Ok(())
    })?;
    if written != q {
        return Err(OutputError::Length {
            path: path.to_path_buf(),
            object: "/populations (directions handed over)".into(),
            expected: q,
            got: written,
        });
    }
    if !checkpoint.arrays.is_empty() {
        let arrays = file.create_group("arrays").map_err(write_err("/arrays"))?;
        for (name, values) in checkpoint.arrays {
            if name.is_empty() || name.contains('/') || name == "." || name == ".." {
                return Err(OutputError::BadName {
                    path: path.to_path_buf(),
                    name: name.clone(),
                    reason: "checkpoint array names must be non-empty, without `/`, and not `.` or `..`",
                });
            }
            arrays
                .new_dataset::<f64>()
                .shape([values.len()])
                .create(name.as_str())
                .and_then(|d| d.write_raw(values))
                .map_err(write_err(&format!("/arrays/{name}")))?;
        }
    }
    file.close().map_err(|source| OutputError::Flush {
        path: partial.to_path_buf(),
        object: "the checkpoint".into(),
        source,
    })
}

/// Checksums the closed HDF5 file after its user block, writes the header into the block and
/// syncs the file to disk, so that the rename that follows publishes a complete checkpoint.
fn seal(partial: &Path) -> Result<(), OutputError> {
    let io = |action: &'static str| {
        let path = partial.to_path_buf();
        move |source| OutputError::Io {
            path,
            action,
            source,
        }
    };
    let mut f = std::fs::OpenOptions::new()
        .read(true)
        .write(true)
        .open(partial)
        .map_err(io("reopen to checksum"))?;
    let length = f.metadata().map_err(io("measure"))?.len();
    let sum = checksum_after_header(&mut f).map_err(io("checksum"))?;
    f.seek(SeekFrom::Start(0)).map_err(io("rewind"))?;
    f.write_all(&header(length, sum))
        .map_err(io("write the checksum header of"))?;
    f.sync_all().map_err(io("sync"))
}

/// Recomputes the header (length and checksum) of a checkpoint after it was edited in place,
/// for tools and tests. A resealed checkpoint passes the checksum but is still validated in full
/// against the run by [`read_checkpoint`]: the checksum detects damage, not intent.
pub fn reseal_checkpoint(path: &Path) -> Result<(), OutputError> {
    seal(path)
}

fn checksum_after_header(f: &mut std::fs::File) -> std::io::Result<u64> {
    f.seek(SeekFrom::Start(HEADER_BYTES))?;
    let mut d = Digest::default();
    let mut buf = vec![0u8; 1 << 20];
    loop {
        let n = f.read(&mut buf)?;
        if n == 0 {
            return Ok(d.finish());
        }
        d.update(&buf[..n]);
    }
}

/// The most bytes a checkpoint of `expected` can have.
fn max_length(expected: &CheckpointLayout) -> u64 {
    let cells = expected.size.iter().map(|&n| n as u64).product::<u64>();
    let values = cells
        .saturating_mul(expected.directions as u64)
        .saturating_add(expected.arrays.values().map(|&n| n as u64).sum())
        .saturating_add(
            expected
                .variable_arrays
                .values()
                .map(|&(n, _)| n as u64)
                .sum(),
        );
    HEADER_BYTES
        .saturating_add(values.saturating_mul(8))
        .saturating_add(expected.scene_text.len() as u64)
        .saturating_add(OVERHEAD_BYTES)
}

/// Checks the raw bytes of the checkpoint at `path`: header, length and checksum.
fn verify_raw(path: &Path, expected: &CheckpointLayout) -> Result<(), OutputError> {
    let io = |action: &'static str| {
        let path = path.to_path_buf();
        move |source| OutputError::Io {
            path,
            action,
            source,
        }
    };
    let damaged = |reason: String| OutputError::Damaged {
        path: path.to_path_buf(),
        reason,
    };
    let not_ours = |reason: String| OutputError::NotACheckpoint {
        path: path.to_path_buf(),
        reason,
    };
    let mut f = std::fs::File::open(path).map_err(io("open"))?;
    let length = f.metadata().map_err(io("measure"))?.len();
    let mut head = [0u8; HEADER_BYTES as usize];
    let got = f.read(&mut head).map_err(io("read the header of"))?;
    if !head.starts_with(MAGIC.as_bytes()) {
        return Err(not_ours(if head.starts_with(b"\x89HDF\r\n\x1a\n") {
            "it is an HDF5 file without a checkpoint header: a results file, or a checkpoint of format \
             version 1 from an older ciliasim, which this one cannot verify"
                .into()
        } else {
            "it does not start with the checkpoint header".into()
        }));
    }
    if (got as u64) < HEADER_BYTES || length < HEADER_BYTES {
        return Err(damaged(format!(
            "it is {length} bytes, shorter than its {HEADER_BYTES}-byte header (truncated)"
        )));
    }
    let text =
        std::str::from_utf8(&head[..head.iter().position(|&b| b == 0).unwrap_or(head.len())])
            .map_err(|_| damaged("its header is not text".into()))?;
    let field = |name: &str| {
        text.lines()
            .find_map(|l| l.strip_prefix(name)?.strip_prefix(' '))
            .ok_or_else(|| damaged(format!("its header has no `{name}` line")))
    };
    let version: u32 = field("format_version")?
        .parse()
        .map_err(|_| damaged("its header has an unreadable format_version".into()))?;
    if version != FORMAT_VERSION {
        return Err(not_ours(format!(
            "it has format version {version}, this ciliasim reads version {FORMAT_VERSION}"
        )));
    }
    let stated: u64 = field("length")?
        .parse()
        .map_err(|_| damaged("its header has an unreadable length".into()))?;
    let stored = u64::from_str_radix(field("checksum")?, 16)
        .map_err(|_| damaged("its header has an unreadable checksum".into()))?;
    // The header is canonical: any byte of it that differs from what these three numbers
    // produce was changed, so the whole file is covered, header included.
    if head != header(stated, stored) {
        return Err(damaged(
            "its header is not the one written (a byte changed)".into(),
        ));
    }
    if length != stated {
        return Err(damaged(format!(
            "it is {length} bytes but was written with {stated} ({})",
            if length < stated {
                "truncated"
            } else {
                "bytes were appended"
            }
        )));
    }
    let most = max_length(expected);
    if length > most {
        return Err(OutputError::Mismatch {
            path: path.to_path_buf(),
            reason: format!(
                "it is {length} bytes, but a checkpoint of this scene's lattice and bodies has at most {most}"
            ),
        });
    }
    let sum = checksum_after_header(&mut f).map_err(io("checksum"))?;
    if sum != stored {
        return Err(damaged(format!(
            "its checksum is {sum:016x} but {stored:016x} was written: some bytes changed on disk"
        )));
    }
    Ok(())
}

/// Reads a checkpoint written by [`write_checkpoint`] for a run of layout `expected`, refusing a
/// damaged file before HDF5 opens it and any content that does not fit `expected`.
pub fn read_checkpoint(
    path: &Path,
    expected: &CheckpointLayout,
) -> Result<Checkpoint, OutputError> {
    let open = open_checkpoint(path, expected)?;
    let [nx, ny, nz] = expected.size;
    let cells = nx * ny * nz;
    let mut populations = if expected.f32_populations {
        Populations::F32(vec![0.0; expected.directions * cells])
    } else {
        Populations::F64(vec![0.0; expected.directions * cells])
    };
    for i in 0..expected.directions {
        let r = i * cells..(i + 1) * cells;
        let slot = match &mut populations {
            Populations::F32(v) => DirectionSlot::F32(&mut v[r]),
            Populations::F64(v) => DirectionSlot::F64(&mut v[r]),
        };
        open.read_direction(i, slot)?;
    }
    Ok(Checkpoint {
        step: open.step,
        time: open.time,
        size: expected.size,
        populations,
        arrays: open.arrays,
        scene_text: expected.scene_text.clone(),
    })
}

/// A checkpoint opened for a run by [`open_checkpoint`]: its raw bytes, attributes and body
/// arrays read and checked against the run, its populations left in the file for
/// [`OpenCheckpoint::read_direction`] to read one direction at a time, so that a run resumes
/// without a host copy of the whole lattice.
pub struct OpenCheckpoint {
    pub step: u64,
    pub time: f64,
    /// The body arrays by name, checked finite.
    pub arrays: BTreeMap<String, Vec<f64>>,
    path: PathBuf,
    populations: hdf5::Dataset,
    /// Kept open for as long as the dataset is read.
    _file: File,
    directions: usize,
    bound: f64,
    cells: usize,
}

impl OpenCheckpoint {
    /// Reads direction `i` of the populations into `slot` (HDF5 rounds the stored f64 to
    /// nearest for an f32 slot, as the backend would) and checks every value finite and within
    /// the layout's population bound. A value outside leaves `slot` partly overwritten.
    pub fn read_direction(&self, i: usize, slot: DirectionSlot<'_>) -> Result<(), OutputError> {
        if i >= self.directions || slot.len() != self.cells {
            return Err(OutputError::Length {
                path: self.path.clone(),
                object: format!(
                    "direction {i} of /populations ({} directions)",
                    self.directions
                ),
                expected: self.cells,
                got: slot.len(),
            });
        }
        let read_err = |source| OutputError::Read {
            path: self.path.clone(),
            object: format!("direction {i} of /populations"),
            source,
        };
        let slab = (i, .., .., ..);
        let mut slot = slot;
        match &mut slot {
            DirectionSlot::F32(v) => {
                let a: ndarray::Array3<f32> =
                    self.populations.read_slice(slab).map_err(read_err)?;
                copy_standard(&a, v);
            }
            DirectionSlot::F64(v) => {
                let a: ndarray::Array3<f64> =
                    self.populations.read_slice(slab).map_err(read_err)?;
                copy_standard(&a, v);
            }
        }
        let bound = self.bound;
        if let Some((c, g)) = slot.values().first_outside(bound) {
            return Err(OutputError::Mismatch {
                path: self.path.clone(),
                reason: format!(
                    "population {i} of cell {c} is {g:e}, beyond the bound {bound:e} of a stable state"
                ),
            });
        }
        Ok(())
    }
}

/// Copies a read slab, which HDF5 hands back in C order, into `out` of the same length.
fn copy_standard<T: Copy>(a: &ndarray::Array3<T>, out: &mut [T]) {
    let values = a
        .as_slice()
        .expect("a slab read from HDF5 is in standard (C) order");
    out.copy_from_slice(values);
}

/// Opens a checkpoint written by [`write_checkpoint`] for a run of layout `expected`: refuses a
/// damaged file before HDF5 opens it, and checks everything in it against `expected` except the
/// population values, which [`OpenCheckpoint::read_direction`] checks as it reads them.
pub fn open_checkpoint(
    path: &Path,
    expected: &CheckpointLayout,
) -> Result<OpenCheckpoint, OutputError> {
    verify_raw(path, expected)?;
    let file = File::open(path).map_err(|source| OutputError::Open {
        path: path.to_path_buf(),
        action: "open",
        source,
    })?;
    let read_err = |object: &str| {
        let object = object.to_string();
        move |source| OutputError::Read {
            path: path.to_path_buf(),
            object,
            source,
        }
    };
    let mismatch = |reason: String| OutputError::Mismatch {
        path: path.to_path_buf(),
        reason,
    };
    // Type and shape of a stored object, compared before it is read.
    let fits = |object: &str,
                dtype: hdf5::Result<hdf5::Datatype>,
                shape: Vec<usize>,
                want: hdf5::types::TypeDescriptor,
                want_shape: &[usize]|
     -> Result<(), OutputError> {
        let got = dtype
            .and_then(|t| t.to_descriptor())
            .map_err(read_err(object))?;
        if got != want || shape != want_shape {
            return Err(mismatch(format!(
                "{object} is {got} of shape {shape:?}, expected {want} of shape {want_shape:?}"
            )));
        }
        Ok(())
    };
    let scalar = |name: &str, want: hdf5::types::TypeDescriptor, shape: &[usize]| {
        let a = file.attr(name).map_err(read_err(name))?;
        fits(name, a.dtype(), a.shape(), want, shape)?;
        Ok::<_, OutputError>(a)
    };

    let version: u32 = scalar("format_version", u32::type_descriptor(), &[])?
        .read_scalar()
        .map_err(read_err("format_version"))?;
    if version != FORMAT_VERSION {
        return Err(mismatch(format!(
            "its format_version attribute is {version}, its header says {FORMAT_VERSION}"
        )));
    }
    let size: Vec<u64> = scalar("size", u64::type_descriptor(), &[3])?
        .read_raw()
        .map_err(read_err("size"))?;
    let want_size = expected.size.map(|n| n as u64);
    if size != want_size {
        return Err(mismatch(format!(
            "its lattice is {size:?}, this scene's is {want_size:?}"
        )));
    }
    let scene: u64 = scalar("scene_digest", u64::type_descriptor(), &[])?
        .read_scalar()
        .map_err(read_err("scene_digest"))?;
    if scene != digest(expected.scene_text.as_bytes()) {
        return Err(mismatch(
            "it was written by a different scene text; resume with the scene file the run started from"
                .into(),
        ));
    }
    let step: u64 = scalar("step", u64::type_descriptor(), &[])?
        .read_scalar()
        .map_err(read_err("step"))?;
    if step > expected.max_step {
        return Err(mismatch(format!(
            "its step {step} is past the {} steps of this run",
            expected.max_step
        )));
    }
    let time: f64 = scalar("time", f64::type_descriptor(), &[])?
        .read_scalar()
        .map_err(read_err("time"))?;
    if time != step as f64 {
        return Err(mismatch(format!(
            "its time {time} is not its step {step} (one LB step is one time unit)"
        )));
    }

    let [nx, ny, nz] = expected.size;
    let ds = file
        .dataset("populations")
        .map_err(read_err("/populations"))?;
    fits(
        "/populations",
        ds.dtype(),
        ds.shape(),
        f64::type_descriptor(),
        &[expected.directions, nz, ny, nx],
    )?;

    let mut arrays = BTreeMap::new();
    let expected_count = expected.arrays.len() + expected.variable_arrays.len();
    let names: Vec<String> = if expected_count == 0 && !file.link_exists("arrays") {
        Vec::new()
    } else {
        let group = file.group("arrays").map_err(read_err("/arrays"))?;
        if group.len() as usize != expected_count {
            return Err(mismatch(format!(
                "it holds {} body arrays, this run has {expected_count}",
                group.len(),
            )));
        }
        let mut names = group.member_names().map_err(read_err("/arrays"))?;
        names.sort();
        let mut want: Vec<&String> = expected
            .arrays
            .keys()
            .chain(expected.variable_arrays.keys())
            .collect();
        want.sort();
        if names.iter().collect::<Vec<_>>() != want {
            return Err(mismatch(format!(
                "its body arrays are {names:?}, this run's are {want:?}"
            )));
        }
        for name in &names {
            let object = format!("/arrays/{name}");
            let d = group.dataset(name).map_err(read_err(&object))?;
            let length = match (
                expected.arrays.get(name),
                expected.variable_arrays.get(name),
            ) {
                (Some(&n), _) => n,
                (None, Some(&(most, record))) => {
                    // Sized by the stored state, within the run's bounds, before it is read.
                    let shape = d.shape();
                    match shape[..] {
                        [n] if n <= most && n % record.max(1) == 0 => n,
                        _ => {
                            return Err(mismatch(format!(
                                "{object} has shape {shape:?}, expected at most {most} values in \
                                 records of {record}"
                            )));
                        }
                    }
                }
                (None, None) => unreachable!("the names were compared above"),
            };
            fits(
                &object,
                d.dtype(),
                d.shape(),
                f64::type_descriptor(),
                &[length],
            )?;
            let values: Vec<f64> = d.read_raw().map_err(read_err(&object))?;
            if let Some(v) = values.iter().find(|v| !v.is_finite()) {
                return Err(mismatch(format!("{object} holds the non-finite value {v}")));
            }
            arrays.insert(name.clone(), values);
        }
        names
    };
    debug_assert_eq!(names.len(), arrays.len());
    Ok(OpenCheckpoint {
        step,
        time,
        arrays,
        path: path.to_path_buf(),
        populations: ds,
        _file: file,
        directions: expected.directions,
        bound: expected.population_bound,
        cells: nx * ny * nz,
    })
}
