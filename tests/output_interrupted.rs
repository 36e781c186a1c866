//! A run that stops without `Recorder::finish` still leaves a readable results file holding
//! every record written before it stopped, with `status` still "running" so readers can tell.
//! Two ways of stopping: dropping the recorder (an error unwinding through the stepper), and the
//! process dying by a signal (SIGABRT here), which runs no destructor and no atexit handler, so
//! only what each call flushed can be on disk.
//!
//! HDF5 1.10 locks an open file with flock, and a child process inherits the descriptor (HDF5
//! does not open with O_CLOEXEC), so the two tests take `SERIAL`: otherwise the child spawned by
//! one test holds the lock on the other test's file while it runs, and that reopen fails.
#![cfg(feature = "hdf5")]

use std::path::Path;
use std::process::Command;

use anyhow::{Context, Result, ensure};
use ciliasim::output::{Diagnostics, FieldGeometry, Recorder, RunMetadata};
use hdf5::types::VarLenUnicode;

const GEOMETRY: FieldGeometry = FieldGeometry {
    size: [4, 3, 2],
    origin: [0.5, 0.5, 0.5],
    spacing: 1.0,
};
/// Set for the child process of the kill test; holds the path it writes.
const CHILD_ENV: &str = "CILIASIM_OUTPUT_KILLED_CHILD";
/// Keeps the tests of this file from overlapping (see the file comment).
static SERIAL: std::sync::Mutex<()> = std::sync::Mutex::new(());

fn row(i: u64) -> Diagnostics {
    Diagnostics {
        step: i,
        time: i as f64,
        mass: 24.0,
        momentum: [i as f64, 0.0, 0.0],
        max_speed: 0.1,
    }
}

/// Writes 5 diagnostics rows, one snapshot after the third, and 2 rows of a series.
fn write_partial_run(path: &Path) -> Result<Recorder> {
    let mut rec = Recorder::create(
        path,
        &RunMetadata {
            scene_text: "[domain]".into(),
            ..Default::default()
        },
        &GEOMETRY,
    )?;
    for i in 0..5 {
        rec.append_diagnostics(&row(i))?;
        if i == 2 {
            rec.write_snapshot(2, 2.0, &[1.0f64; 24], &[[0.5f64, 0.0, 0.0]; 24])?;
        }
    }
    rec.append_series("tips", "cilium_0", &[1.0, 2.0, 3.0])?;
    rec.append_series("tips", "cilium_0", &[4.0, 5.0, 6.0])?;
    Ok(rec)
}

fn check_partial_run(path: &Path) -> Result<()> {
    let file = hdf5::File::open(path).with_context(|| format!("reopen {}", path.display()))?;
    let steps = file.dataset("diagnostics/step")?.read_raw::<u64>()?;
    ensure!(steps == vec![0, 1, 2, 3, 4], "diagnostics/step = {steps:?}");
    let momentum = file.dataset("diagnostics/momentum")?;
    ensure!(
        momentum.shape() == vec![5, 3],
        "momentum shape {:?}",
        momentum.shape()
    );
    let density = file
        .dataset("fields/step_00000002/density")?
        .read_raw::<f64>()?;
    ensure!(density == vec![1.0; 24], "density {density:?}");
    let tips = file.dataset("tips/cilium_0")?.read_raw::<f64>()?;
    ensure!(tips == vec![1.0, 2.0, 3.0, 4.0, 5.0, 6.0], "tips {tips:?}");
    let status: VarLenUnicode = file.attr("status")?.read_scalar()?;
    ensure!(
        status.as_str() == "running",
        "status of an unfinished run: {}",
        status.as_str()
    );
    ensure!(
        path.with_extension("xmf").exists(),
        "the sidecar of the snapshot should exist"
    );
    Ok(())
}

#[test]
fn a_recorder_dropped_without_finish_leaves_every_row_readable() -> Result<()> {
    let _serial = SERIAL
        .lock()
        .unwrap_or_else(|poisoned| poisoned.into_inner());
    let dir = tempfile::tempdir()?;
    let path = dir.path().join("dropped.h5");
    drop(write_partial_run(&path)?);
    check_partial_run(&path)
}

#[test]
fn a_run_killed_after_its_last_write_leaves_every_row_readable() -> Result<()> {
    if let Some(path) = std::env::var_os(CHILD_ENV) {
        // Child: write, then die while the file is still open. SIGABRT, like SIGKILL, runs no
        // destructor and no atexit handler (HDF5 closes its files in one). Spawning `kill -KILL`
        // instead would hand the open HDF5 descriptor, and with it the file's lock, to the
        // `kill` process, racing the parent's reopen.
        let _rec = write_partial_run(Path::new(&path))?;
        std::process::abort();
    }
    let _serial = SERIAL
        .lock()
        .unwrap_or_else(|poisoned| poisoned.into_inner());
    let dir = tempfile::tempdir()?;
    let path = dir.path().join("killed.h5");
    let status = Command::new(std::env::current_exe()?)
        .args([
            "a_run_killed_after_its_last_write_leaves_every_row_readable",
            "--exact",
            "--nocapture",
        ])
        .env(CHILD_ENV, &path)
        .status()?;
    ensure!(
        !status.success(),
        "the child should have been killed, it exited with {status}"
    );
    check_partial_run(&path)
}
