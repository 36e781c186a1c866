//! Checkpoints: everything a run needs to continue after an interruption, in one HDF5 file per
//! checkpoint, separate from the results file so that results stay small and a checkpoint can
//! be overwritten at every cadence.
//!
//! A checkpoint is written to `<path>.partial` and renamed over `<path>` only once complete and
//! closed, so a run killed while writing keeps its previous checkpoint intact. This module stores
//! and returns plain arrays; checking that a checkpoint fits the scene it restarts is the
//! stepper's job (the scene text is stored to make that check possible).
//!
//! Layout: root attributes `format` ("ciliasim-checkpoint"), `format_version`, `step`, `time`,
//! `size` (nx, ny, nz), `scene_text`; dataset `/populations` (q, nz, ny, nx), the population
//! deviations structure-of-arrays in the fluid backend's order; datasets `/arrays/<name>` (1-D)
//! for any other state (solid node positions and velocities, actuation phase, ...).

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::str::FromStr;

use hdf5::File;
use hdf5::types::VarLenUnicode;

use super::{Checkpoint, OutputError};

const FORMAT: &str = "ciliasim-checkpoint";
const FORMAT_VERSION: u32 = 1;

/// Writes `checkpoint` to `path`, replacing an earlier checkpoint there only once the new one is
/// complete.
pub fn write_checkpoint(path: &Path, checkpoint: &Checkpoint) -> Result<(), OutputError> {
    let cells: usize = checkpoint.size.iter().product();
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
    let q = checkpoint.populations.len() / cells;
    let mut partial = path.as_os_str().to_owned();
    partial.push(".partial");
    let partial = PathBuf::from(partial);

    let write_err = |object: &str| {
        let partial = partial.clone();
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

    let file = File::create(&partial).map_err(|source| OutputError::Open {
        path: partial.clone(),
        action: "create",
        source,
    })?;
    for (name, value) in [
        ("format", FORMAT),
        ("scene_text", checkpoint.scene_text.as_str()),
    ] {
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
    file.new_attr::<u64>()
        .create("step")
        .and_then(|a| a.write_scalar(&checkpoint.step))
        .map_err(write_err("step"))?;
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
    file.new_dataset::<f64>()
        .shape([q, nz, ny, nx])
        .create("populations")
        .and_then(|d| d.write_raw(&checkpoint.populations))
        .map_err(write_err("/populations"))?;
    if !checkpoint.arrays.is_empty() {
        let arrays = file.create_group("arrays").map_err(write_err("/arrays"))?;
        for (name, values) in &checkpoint.arrays {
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
        path: partial.clone(),
        object: "the checkpoint".into(),
        source,
    })?;
    std::fs::rename(&partial, path).map_err(|source| OutputError::Io {
        path: path.to_path_buf(),
        action: "move the finished checkpoint into place at",
        source,
    })
}

/// Reads a checkpoint written by [`write_checkpoint`].
pub fn read_checkpoint(path: &Path) -> Result<Checkpoint, OutputError> {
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
    let not_ours = |reason: String| OutputError::NotACheckpoint {
        path: path.to_path_buf(),
        reason,
    };

    let format: VarLenUnicode = file
        .attr("format")
        .and_then(|a| a.read_scalar())
        .map_err(|_| not_ours("it has no `format` attribute".into()))?;
    if format.as_str() != FORMAT {
        return Err(not_ours(format!(
            "its format is `{}`, expected `{FORMAT}`",
            format.as_str()
        )));
    }
    let version: u32 = file
        .attr("format_version")
        .and_then(|a| a.read_scalar())
        .map_err(read_err("format_version"))?;
    if version != FORMAT_VERSION {
        return Err(not_ours(format!(
            "it has format version {version}, this ciliasim reads version {FORMAT_VERSION}"
        )));
    }
    let step: u64 = file
        .attr("step")
        .and_then(|a| a.read_scalar())
        .map_err(read_err("step"))?;
    let time: f64 = file
        .attr("time")
        .and_then(|a| a.read_scalar())
        .map_err(read_err("time"))?;
    let size: Vec<u64> = file
        .attr("size")
        .and_then(|a| a.read_raw())
        .map_err(read_err("size"))?;
    let size: [usize; 3] = match size.as_slice() {
        [x, y, z] => [*x as usize, *y as usize, *z as usize],
        _ => {
            return Err(not_ours(format!(
                "its `size` has {} entries, expected 3",
                size.len()
            )));
        }
    };
    let scene_text: VarLenUnicode = file
        .attr("scene_text")
        .and_then(|a| a.read_scalar())
        .map_err(read_err("scene_text"))?;
    let populations_ds = file
        .dataset("populations")
        .map_err(read_err("/populations"))?;
    let shape = populations_ds.shape();
    if shape.len() != 4 || shape[1..] != [size[2], size[1], size[0]] {
        return Err(not_ours(format!(
            "/populations has shape {shape:?}, which does not match size {size:?}"
        )));
    }
    let populations: Vec<f64> = populations_ds
        .read_raw()
        .map_err(read_err("/populations"))?;
    let mut arrays = BTreeMap::new();
    if file.link_exists("arrays") {
        let group = file.group("arrays").map_err(read_err("/arrays"))?;
        for name in group.member_names().map_err(read_err("/arrays"))? {
            let object = format!("/arrays/{name}");
            let values: Vec<f64> = group
                .dataset(&name)
                .and_then(|d| d.read_raw())
                .map_err(read_err(&object))?;
            arrays.insert(name, values);
        }
    }
    Ok(Checkpoint {
        step,
        time,
        size,
        populations,
        arrays,
        scene_text: scene_text.as_str().to_string(),
    })
}
