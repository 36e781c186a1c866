//! A damaged or edited checkpoint is refused with a clear error every time, and HDF5 never sees a
//! damaged one: truncations, appended bytes and flipped bytes anywhere in the file fail the
//! length and checksum of its header; edits made through HDF5 and resealed (a checksum is not a
//! signature) fail the checks of type, shape, step, scene and value range against the run's
//! layout. The untouched checkpoint is the only file accepted.
#![cfg(feature = "hdf5")]

use std::path::Path;

use anyhow::{Context, Result};
use ciliasim::output::{
    Checkpoint, CheckpointLayout, HEADER_BYTES, OutputError, read_checkpoint, reseal_checkpoint,
    write_checkpoint,
};

const SIZE: [usize; 3] = [6, 5, 4];
const CELLS: usize = 6 * 5 * 4;
/// Random byte flips tried (a seeded xorshift, so a failure names a reproducible position).
const FLIPS: usize = 300;

fn checkpoint() -> Checkpoint {
    Checkpoint {
        step: 600,
        time: 600.0,
        size: SIZE,
        populations: (0..19 * CELLS)
            .map(|i| ((i * 37 % 101) as f64 - 50.0) * 1e-5)
            .collect::<Vec<f64>>()
            .into(),
        arrays: [
            (
                "body_0_positions".to_string(),
                vec![1.0, 2.0, 3.0, 4.0, 5.0, 6.0],
            ),
            (
                "body_0_velocities".to_string(),
                vec![0.0, 0.1, 0.0, 0.0, -0.1, 0.0],
            ),
        ]
        .into_iter()
        .collect(),
        scene_text: "[domain]\nsize = [4, 3, 4]\n".into(),
    }
}

fn layout() -> CheckpointLayout {
    let ck = checkpoint();
    CheckpointLayout {
        size: SIZE,
        directions: 19,
        arrays: ck
            .arrays
            .iter()
            .map(|(k, v)| (k.clone(), v.len()))
            .collect(),
        variable_arrays: Default::default(),
        scene_text: ck.scene_text,
        max_step: 1000,
        population_bound: 1.0,
        f32_populations: false,
    }
}

#[derive(Default)]
struct Tally {
    cases: usize,
    refused: usize,
    accepted: usize,
}

impl Tally {
    /// Reads `path` and requires a refusal of one of the expected kinds, naming the file.
    fn refused(&mut self, path: &Path, what: &str, kinds: &[&str]) -> Result<()> {
        self.cases += 1;
        match read_checkpoint(path, &layout()) {
            Ok(_) => {
                self.accepted += 1;
                anyhow::bail!("{what}: the damaged checkpoint was accepted")
            }
            Err(e) => {
                let kind = match &e {
                    OutputError::Damaged { .. } => "damaged",
                    OutputError::NotACheckpoint { .. } => "not a checkpoint",
                    OutputError::Mismatch { .. } => "mismatch",
                    OutputError::Read { .. } => "read",
                    _ => "other",
                };
                anyhow::ensure!(
                    kinds.contains(&kind) && e.to_string().contains(&path.display().to_string()),
                    "{what}: refused as {kind} (expected {kinds:?}): {e}"
                );
                self.refused += 1;
                Ok(())
            }
        }
    }
}

/// Edits the checkpoint at `path` through HDF5, then reseals its checksum.
fn edit(path: &Path, f: impl FnOnce(&hdf5::File) -> hdf5::Result<()>) -> Result<()> {
    {
        let file = hdf5::File::open_rw(path)?;
        f(&file)?;
        file.close()?;
    }
    reseal_checkpoint(path).context("resealing")?;
    Ok(())
}

#[test]
fn every_truncation_flip_and_resealed_edit_of_a_checkpoint_is_refused() -> Result<()> {
    let dir = tempfile::tempdir()?;
    let good = dir.path().join("good.ckpt.h5");
    write_checkpoint(&good, &checkpoint())?;
    let bytes = std::fs::read(&good)?;
    let mut tally = Tally::default();
    assert_eq!(read_checkpoint(&good, &layout())?, checkpoint());
    tally.cases += 1;
    tally.accepted += 1;

    let case = dir.path().join("case.ckpt.h5");
    let n = bytes.len();
    for len in [0, 1, 100, 511, 512, 513, 2048, n / 3, n / 2, n - 8, n - 1] {
        std::fs::write(&case, &bytes[..len])?;
        tally.refused(
            &case,
            &format!("truncated to {len} bytes"),
            &["damaged", "not a checkpoint"],
        )?;
    }
    for extra in [1, 8, 4096] {
        let mut b = bytes.clone();
        b.extend(std::iter::repeat_n(0u8, extra));
        std::fs::write(&case, &b)?;
        tally.refused(&case, &format!("{extra} bytes appended"), &["damaged"])?;
    }
    let mut seed = 0x00C0_FFEE_u64;
    let mut next = || {
        seed ^= seed << 13;
        seed ^= seed >> 7;
        seed ^= seed << 17;
        seed
    };
    for k in 0..FLIPS {
        // A third of the flips land in the header, the rest anywhere in the HDF5 part.
        let at = if k % 3 == 0 {
            next() as usize % HEADER_BYTES as usize
        } else {
            HEADER_BYTES as usize + next() as usize % (n - HEADER_BYTES as usize)
        };
        let mask = (next() % 255 + 1) as u8;
        let mut b = bytes.clone();
        b[at] ^= mask;
        std::fs::write(&case, &b)?;
        tally.refused(
            &case,
            &format!("byte {at} xor {mask:#04x}"),
            &["damaged", "not a checkpoint"],
        )?;
    }

    // Edits through HDF5 with the checksum recomputed: each fails a check against the layout.
    type Edit = Box<dyn FnOnce(&hdf5::File) -> hdf5::Result<()>>;
    let edits: Vec<(&str, Edit)> = vec![
        (
            "step = 2^64 - 1",
            Box::new(|f| f.attr("step")?.write_scalar(&u64::MAX)),
        ),
        (
            "step = 0 with the populations of step 600",
            Box::new(|f| f.attr("step")?.write_scalar(&0u64)),
        ),
        (
            "time != step",
            Box::new(|f| f.attr("time")?.write_scalar(&1e300f64)),
        ),
        (
            "populations scaled by 1e300",
            Box::new(|f| {
                let d = f.dataset("populations")?;
                let v: Vec<f64> = d.read_raw()?;
                d.write_raw(&v.iter().map(|x| x * 1e300).collect::<Vec<_>>())
            }),
        ),
        (
            "a NaN population",
            Box::new(|f| {
                let d = f.dataset("populations")?;
                let mut v: Vec<f64> = d.read_raw()?;
                v[7] = f64::NAN;
                d.write_raw(&v)
            }),
        ),
        (
            "populations stored as f32",
            Box::new(|f| {
                let v: Vec<f64> = f.dataset("populations")?.read_raw()?;
                f.unlink("populations")?;
                f.new_dataset::<f32>()
                    .shape([19, 4, 5, 6])
                    .create("populations")?
                    .write_raw(&v.iter().map(|x| *x as f32).collect::<Vec<_>>())
            }),
        ),
        (
            "populations stored as int64",
            Box::new(|f| {
                f.unlink("populations")?;
                f.new_dataset::<i64>()
                    .shape([19, 4, 5, 6])
                    .create("populations")?
                    .write_raw(&vec![0i64; 19 * CELLS])
            }),
        ),
        (
            "a (19, 3000, 3000, 3000) chunked dataset in a small file",
            Box::new(|f| {
                f.unlink("populations")?;
                f.new_dataset::<f64>()
                    .chunk([1, 1, 100, 100])
                    .shape([19, 3000, 3000, 3000])
                    .create("populations")
                    .map(|_| ())
            }),
        ),
        (
            "size = [3000, 3000, 3000]",
            Box::new(|f| f.attr("size")?.write_raw(&[3000u64, 3000, 3000])),
        ),
        (
            "another scene",
            Box::new(|f| f.attr("scene_digest")?.write_scalar(&1u64)),
        ),
        (
            "format_version = 1",
            Box::new(|f| f.attr("format_version")?.write_scalar(&1u32)),
        ),
        (
            "step stored as f64",
            Box::new(|f| {
                f.delete_attr("step")?;
                f.new_attr::<f64>().create("step")?.write_scalar(&600.0f64)
            }),
        ),
        (
            "a body array removed",
            Box::new(|f| f.group("arrays")?.unlink("body_0_velocities")),
        ),
        (
            "a body array added",
            Box::new(|f| {
                f.group("arrays")?
                    .new_dataset::<f64>()
                    .shape([3])
                    .create("body_9_positions")?
                    .write_raw(&[0.0; 3])
            }),
        ),
        (
            "a body array of the wrong length",
            Box::new(|f| {
                let g = f.group("arrays")?;
                g.unlink("body_0_positions")?;
                g.new_dataset::<f64>()
                    .shape([1_000_000])
                    .create("body_0_positions")
                    .map(|_| ())
            }),
        ),
        (
            "an infinite body position",
            Box::new(|f| {
                f.group("arrays")?.dataset("body_0_positions")?.write_raw(&[
                    f64::INFINITY,
                    2.0,
                    3.0,
                    4.0,
                    5.0,
                    6.0,
                ])
            }),
        ),
    ];
    let edited = edits.len();
    for (what, f) in edits {
        std::fs::write(&case, &bytes)?;
        edit(&case, f).with_context(|| what.to_string())?;
        tally.refused(&case, what, &["mismatch"])?;
    }
    // The same edit without resealing is refused before HDF5 opens the file.
    std::fs::write(&case, &bytes)?;
    {
        let file = hdf5::File::open_rw(&case)?;
        file.attr("step")?.write_scalar(&0u64)?;
    }
    tally.refused(&case, "step edited, checksum left", &["damaged"])?;

    println!(
        "checkpoint corruption: {} cases ({} truncations, 3 appends, {FLIPS} byte flips, {edited} resealed edits, \
         1 unsealed edit, the original), {} refused, {} accepted",
        tally.cases, 11, tally.refused, tally.accepted
    );
    assert_eq!(tally.accepted, 1, "only the untouched checkpoint");
    assert_eq!(tally.refused, tally.cases - 1);
    Ok(())
}

/// A run's checkpoint as the run writes it (the populations streamed from the backend, one
/// direction at a time) is the same file, byte for byte, as one written from a held copy of the
/// same state; resuming reads it back direction by direction into a state equal to the one
/// written; and a resealed edit that puts a NaN in direction 11 is refused while it is read,
/// naming the population, not taken into the run.
#[test]
fn a_run_streams_its_checkpoint_and_refuses_a_bad_population_while_resuming() -> Result<()> {
    use ciliasim::output::{open_checkpoint, write_checkpoint_out};
    use ciliasim::scene::plan::BackendChoice;
    use ciliasim::scene::{Plan, SceneSource};
    use ciliasim::sim::{Simulation, open_backend};
    let text = "[domain]\nsize = [7, 5, 3]\n[fluid]\ntau = 0.8\nprecision = \"f32\"\n\
                body_force = [1e-5, 0.0, 0.0]\n[run]\nsteps = 20\n";
    let simulation = || -> Result<Simulation> {
        let src = SceneSource::parse(text, "stream.toml")?;
        let plan = Plan::from_scene(&src)?;
        let fluid = open_backend(&plan, BackendChoice::Cpu)?;
        Ok(Simulation::new(plan, fluid)?)
    };
    let mut sim = simulation()?;
    for _ in 0..5 {
        sim.step()?;
    }
    let dir = tempfile::tempdir()?;
    let (streamed, held) = (dir.path().join("s.ckpt.h5"), dir.path().join("h.ckpt.h5"));
    let arrays = sim.check_for_checkpoint()?;
    sim.with_checkpoint_out(text, &arrays, |ck| write_checkpoint_out(&streamed, ck))?;
    let copy = sim.checkpoint(text)?;
    write_checkpoint(&held, &copy)?;
    assert_eq!(std::fs::read(&streamed)?, std::fs::read(&held)?);

    let layout = sim.checkpoint_layout(text);
    let mut resumed = simulation()?;
    resumed.restore_from(&open_checkpoint(&streamed, &layout)?)?;
    assert_eq!(resumed.checkpoint(text)?, copy);

    let cells = copy.populations.len() / 19;
    edit(&streamed, |f| {
        let d = f.dataset("populations")?;
        let mut v: Vec<f64> = d.read_raw()?;
        v[11 * cells + 4] = f64::NAN;
        d.write_raw(&v)
    })?;
    let err = simulation()?
        .restore_from(&open_checkpoint(&streamed, &layout)?)
        .err()
        .context("a NaN population should be refused")?;
    assert!(err.to_string().contains("population 11 of cell 4"), "{err}");
    Ok(())
}
