//! Round trip of a results file: what the Recorder writes, the hdf5 crate reads back exactly,
//! with the shapes and attributes documented in `src/output/mod.rs`.
#![cfg(feature = "hdf5")]

use anyhow::{Context, Result};
use ciliasim::fluid::DirectionValues;
use ciliasim::output::{
    Checkpoint, CheckpointLayout, CheckpointOut, Diagnostics, FieldGeometry, OutputError,
    PopulationSource, Recorder, RunMetadata, read_checkpoint, write_checkpoint,
    write_checkpoint_out,
};
use hdf5::types::VarLenUnicode;

fn meta(scene_text: &str) -> RunMetadata {
    RunMetadata {
        version: "0.1.0".into(),
        backend: "cpu".into(),
        precision: "f64".into(),
        device: "test machine".into(),
        scene_name: "roundtrip".into(),
        scene_text: scene_text.into(),
        started: "2026-12-14T08:00:00Z".into(),
        command_line: "ciliasim run roundtrip.toml".into(),
    }
}

const GEOMETRY: FieldGeometry = FieldGeometry {
    size: [4, 3, 2],
    origin: [0.5, 0.5, 0.5],
    spacing: 1.0,
};

fn diag(i: u64) -> Diagnostics {
    let f = i as f64;
    Diagnostics {
        step: 10 * i,
        time: 10.0 * f,
        mass: 24.0 + f * 1e-9,
        momentum: [f, -f, 0.5 * f],
        max_speed: 0.01 * f,
    }
}

/// Density and velocity whose every value encodes its cell and snapshot, so a transposed or
/// shifted write cannot pass.
fn fields(snapshot: usize) -> (Vec<f64>, Vec<[f64; 3]>) {
    let cells = GEOMETRY.cells();
    let density = (0..cells)
        .map(|c| 1.0 + 0.001 * c as f64 + snapshot as f64)
        .collect();
    let velocity = (0..cells)
        .map(|c| [c as f64, 100.0 + c as f64, -(c as f64) - snapshot as f64])
        .collect();
    (density, velocity)
}

fn string_attr(loc: &hdf5::Group, name: &str) -> Result<String> {
    let v: VarLenUnicode = loc
        .attr(name)?
        .read_scalar()
        .with_context(|| format!("attribute {name}"))?;
    Ok(v.as_str().to_string())
}

#[test]
fn diagnostics_snapshots_and_metadata_read_back_exactly() -> Result<()> {
    let dir = tempfile::tempdir()?;
    let path = dir.path().join("run.h5");
    let scene = "[domain]\nsize = [4, 3, 2]\n# ünïcode survives\n";
    let mut rec = Recorder::create(&path, &meta(scene), &GEOMETRY)?;
    for i in 0..5 {
        rec.append_diagnostics(&diag(i))?;
    }
    for s in 0..2 {
        let (d, v) = fields(s);
        rec.write_snapshot(100 * s as u64, 100.0 * s as f64, &d, &v)?;
    }
    rec.finish(200, 1.25, "completed")?;

    let file = hdf5::File::open(&path)?;
    let step = file.dataset("diagnostics/step")?;
    assert_eq!(step.shape(), vec![5]);
    assert_eq!(step.read_raw::<u64>()?, vec![0, 10, 20, 30, 40]);
    let momentum = file.dataset("diagnostics/momentum")?;
    assert_eq!(momentum.shape(), vec![5, 3]);
    let expected: Vec<f64> = (0..5).flat_map(|i| diag(i).momentum).collect();
    assert_eq!(momentum.read_raw::<f64>()?, expected);
    for (name, f) in [
        ("time", (|d: Diagnostics| d.time) as fn(Diagnostics) -> f64),
        ("mass", |d| d.mass),
        ("max_speed", |d| d.max_speed),
    ] {
        let values = file
            .dataset(&format!("diagnostics/{name}"))?
            .read_raw::<f64>()?;
        assert_eq!(
            values,
            (0..5).map(|i| f(diag(i))).collect::<Vec<_>>(),
            "diagnostics/{name}"
        );
    }

    for s in 0..2 {
        let group = file.group(&format!("fields/step_{:08}", 100 * s))?;
        assert_eq!(group.attr("step")?.read_scalar::<u64>()?, 100 * s as u64);
        assert_eq!(group.attr("time")?.read_scalar::<f64>()?, 100.0 * s as f64);
        let (d, v) = fields(s);
        let density = group.dataset("density")?;
        assert_eq!(density.shape(), vec![2, 3, 4]);
        assert_eq!(density.read_raw::<f64>()?, d);
        let velocity = group.dataset("velocity")?;
        assert_eq!(velocity.shape(), vec![2, 3, 4, 3]);
        assert_eq!(velocity.read_raw::<f64>()?, v.as_flattened());
        // Cell (x=3, y=1, z=0) sits at index 3 + 4 * 1 in grid order and at [0][1][3] in the file.
        let cell = velocity.read_slice_1d::<f64, _>((0, 1, 3, ..))?;
        assert_eq!(cell.to_vec(), vec![7.0, 107.0, -7.0 - s as f64]);
        if hdf5::filters::deflate_available() {
            assert!(
                density
                    .filters()
                    .iter()
                    .any(|f| matches!(f, hdf5::filters::Filter::Deflate(_))),
                "snapshots should be deflated when the library has deflate: {:?}",
                density.filters()
            );
        }
    }

    assert_eq!(string_attr(&file, "scene_text")?, scene);
    assert_eq!(string_attr(&file, "backend")?, "cpu");
    assert_eq!(string_attr(&file, "device")?, "test machine");
    assert_eq!(
        string_attr(&file, "command_line")?,
        "ciliasim run roundtrip.toml"
    );
    assert_eq!(string_attr(&file, "started")?, "2026-12-14T08:00:00Z");
    assert_eq!(string_attr(&file, "status")?, "completed");
    assert_eq!(string_attr(&file, "format")?, "ciliasim-results");
    assert_eq!(file.attr("steps_completed")?.read_scalar::<u64>()?, 200);
    assert_eq!(file.attr("wall_seconds")?.read_scalar::<f64>()?, 1.25);
    assert_eq!(
        file.group("fields")?.attr("size")?.read_raw::<u64>()?,
        vec![4, 3, 2]
    );
    Ok(())
}

#[test]
fn f32_snapshots_are_stored_as_f32() -> Result<()> {
    let dir = tempfile::tempdir()?;
    let path = dir.path().join("f32.h5");
    let mut rec = Recorder::create(&path, &meta(""), &GEOMETRY)?;
    let density = vec![1.5f32; GEOMETRY.cells()];
    let velocity = vec![[0.25f32, -0.5, 1e-7]; GEOMETRY.cells()];
    rec.write_snapshot(0, 0.0, &density, &velocity)?;
    drop(rec);
    let file = hdf5::File::open(&path)?;
    let ds = file.dataset("fields/step_00000000/velocity")?;
    assert_eq!(ds.dtype()?.size(), 4);
    assert_eq!(ds.read_raw::<f32>()?, velocity.as_flattened());
    Ok(())
}

/// HDF5 limits an object header, and so a compact attribute, to 64 KiB; a variable-length
/// string keeps its characters in the global heap, so a long scene still fits.
#[test]
fn a_scene_text_larger_than_the_64_kib_header_limit_is_stored_whole() -> Result<()> {
    let dir = tempfile::tempdir()?;
    let path = dir.path().join("big.h5");
    let scene: String = (0..10_000)
        .map(|i| format!("# line {i:05} of a long scene\n"))
        .collect();
    assert!(scene.len() > 200 * 1024);
    Recorder::create(&path, &meta(&scene), &GEOMETRY)?.finish(0, 0.0, "completed")?;
    let file = hdf5::File::open(&path)?;
    assert_eq!(string_attr(&file, "scene_text")?, scene);
    Ok(())
}

#[test]
fn series_grow_by_rows_of_fixed_length_in_nested_groups() -> Result<()> {
    let dir = tempfile::tempdir()?;
    let path = dir.path().join("series.h5");
    let mut rec = Recorder::create(&path, &meta(""), &GEOMETRY)?;
    for i in 0..3 {
        let x = i as f64;
        rec.append_series("particles/0", "position", &[x, 2.0 * x, 3.0 * x])?;
        rec.append_series("tips", "cilium_0", &[x, -x])?;
    }
    let err = rec
        .append_series("tips", "cilium_0", &[1.0])
        .expect_err("a shorter row should be refused");
    assert!(
        matches!(
            err,
            OutputError::SeriesWidth {
                expected: 2,
                got: 1,
                ..
            }
        ),
        "{err}"
    );
    let err = rec
        .append_series("fields", "x", &[1.0])
        .expect_err("/fields should be reserved");
    assert!(matches!(err, OutputError::BadName { .. }), "{err}");
    let err = rec
        .append_series("diagnostics", "step", &[1.0])
        .expect_err("diagnostics/step is taken");
    assert!(matches!(err, OutputError::BadName { .. }), "{err}");
    rec.finish(3, 0.0, "completed")?;

    let file = hdf5::File::open(&path)?;
    let pos = file.dataset("particles/0/position")?;
    assert_eq!(pos.shape(), vec![3, 3]);
    assert_eq!(
        pos.read_raw::<f64>()?,
        vec![0.0, 0.0, 0.0, 1.0, 2.0, 3.0, 2.0, 4.0, 6.0]
    );
    assert_eq!(file.dataset("tips/cilium_0")?.shape(), vec![3, 2]);
    Ok(())
}

#[test]
fn wrong_field_lengths_and_repeated_steps_are_refused() -> Result<()> {
    let dir = tempfile::tempdir()?;
    let path = dir.path().join("bad.h5");
    let mut rec = Recorder::create(&path, &meta(""), &GEOMETRY)?;
    let (d, v) = fields(0);
    let err = rec
        .write_snapshot(0, 0.0, &d[1..], &v)
        .expect_err("a short density should be refused");
    assert!(
        matches!(
            err,
            OutputError::Length {
                expected: 24,
                got: 23,
                ..
            }
        ),
        "{err}"
    );
    rec.write_snapshot(0, 0.0, &d, &v)?;
    let err = rec
        .write_snapshot(0, 0.0, &d, &v)
        .expect_err("a second snapshot of step 0 should be refused");
    assert!(
        matches!(err, OutputError::SnapshotExists { step: 0, .. }),
        "{err}"
    );
    let err = Recorder::create(&dir.path().join("run.xmf"), &meta(""), &GEOMETRY)
        .err()
        .context("a .xmf results path should be refused")?;
    assert!(matches!(err, OutputError::BadName { .. }), "{err}");
    let bad = FieldGeometry {
        size: [4, 0, 2],
        ..GEOMETRY
    };
    let err = Recorder::create(&dir.path().join("empty.h5"), &meta(""), &bad)
        .err()
        .context("empty axis")?;
    assert!(matches!(err, OutputError::InvalidGeometry { .. }), "{err}");
    Ok(())
}

#[test]
fn a_missing_folder_is_reported_with_the_file_name() -> Result<()> {
    let dir = tempfile::tempdir()?;
    let path = dir.path().join("no/such/folder/run.h5");
    let err = Recorder::create(&path, &meta(""), &GEOMETRY)
        .err()
        .context("create should fail")?;
    assert!(err.to_string().contains("no/such/folder/run.h5"), "{err}");
    Ok(())
}

#[test]
fn checkpoints_round_trip_and_replace_the_previous_one_whole() -> Result<()> {
    let dir = tempfile::tempdir()?;
    let path = dir.path().join("restart.h5");
    let cells = GEOMETRY.cells();
    let mut cp = Checkpoint {
        step: 1234,
        time: 1234.0,
        size: GEOMETRY.size,
        populations: (0..19 * cells)
            .map(|i| i as f64 * 1e-6 - 0.003)
            .collect::<Vec<f64>>()
            .into(),
        arrays: [("solid_positions".to_string(), vec![1.0, 2.0, 3.0])]
            .into_iter()
            .collect(),
        scene_text: "[domain]\n".into(),
    };
    let layout = CheckpointLayout {
        size: GEOMETRY.size,
        directions: 19,
        arrays: [("solid_positions".to_string(), 3)].into_iter().collect(),
        variable_arrays: Default::default(),
        scene_text: cp.scene_text.clone(),
        max_step: 10_000,
        population_bound: 1.0,
        f32_populations: false,
    };
    write_checkpoint(&path, &cp)?;
    assert_eq!(read_checkpoint(&path, &layout)?, cp);
    cp.step = 2000;
    cp.time = 2000.0;
    write_checkpoint(&path, &cp)?;
    assert_eq!(read_checkpoint(&path, &layout)?, cp);
    assert!(
        !dir.path().join("restart.h5.partial").exists(),
        "the partial file should be renamed away"
    );

    let results = dir.path().join("results.h5");
    Recorder::create(&results, &meta(""), &GEOMETRY)?.finish(0, 0.0, "completed")?;
    let err = read_checkpoint(&results, &layout)
        .err()
        .context("a results file is not a checkpoint")?;
    assert!(matches!(err, OutputError::NotACheckpoint { .. }), "{err}");
    Ok(())
}

/// A population source that hands over directions of `cells` values until it fails in the way
/// its fault says.
struct Faulty {
    cells: usize,
    fault: Fault,
}

#[derive(Clone, Copy, Debug)]
enum Fault {
    /// The source itself fails at this direction (a device lost while reading back).
    ErrsAt(usize),
    /// This direction comes one value short.
    ShortAt(usize),
    /// Only this many directions come at all.
    Stops(usize),
    /// A direction comes twice.
    Repeats(usize),
}

impl PopulationSource for Faulty {
    fn directions(&self) -> usize {
        19
    }

    fn each_direction(
        &mut self,
        take: &mut dyn FnMut(usize, DirectionValues<'_>) -> Result<(), OutputError>,
    ) -> Result<(), OutputError> {
        let values = vec![1.0e-3_f32; self.cells];
        for i in 0..19 {
            match self.fault {
                Fault::ErrsAt(k) if i == k => {
                    return Err(OutputError::Populations {
                        reason: "the device was lost".into(),
                    });
                }
                Fault::ShortAt(k) if i == k => take(i, DirectionValues::F32(&values[1..]))?,
                Fault::Stops(k) if i == k => return Ok(()),
                Fault::Repeats(k) if i == k => {
                    take(i, DirectionValues::F32(&values))?;
                    take(i, DirectionValues::F32(&values))?;
                }
                _ => take(i, DirectionValues::F32(&values))?,
            }
        }
        Ok(())
    }
}

/// A checkpoint whose populations fail on the way (the source errs part way, hands over a
/// direction one value short, too few directions, or one twice) is not kept: the error says
/// which, no partial file is left behind, and the checkpoint already at the path is untouched.
#[test]
fn a_checkpoint_whose_populations_fail_on_the_way_leaves_the_previous_one_whole() -> Result<()> {
    let dir = tempfile::tempdir()?;
    let path = dir.path().join("restart.h5");
    let cells = GEOMETRY.cells();
    let good = Checkpoint {
        step: 10,
        time: 10.0,
        size: GEOMETRY.size,
        populations: vec![2.0e-3_f32; 19 * cells].into(),
        arrays: Default::default(),
        scene_text: "[domain]\n".into(),
    };
    let layout = CheckpointLayout {
        size: GEOMETRY.size,
        directions: 19,
        scene_text: good.scene_text.clone(),
        max_step: 100,
        population_bound: 1.0,
        f32_populations: true,
        ..Default::default()
    };
    write_checkpoint(&path, &good)?;
    for (fault, says) in [
        (Fault::ErrsAt(7), "the device was lost"),
        (Fault::ShortAt(4), "direction 4 of /populations"),
        (Fault::Stops(18), "directions handed over"),
        (Fault::Repeats(2), "direction 2 of /populations"),
    ] {
        let err = write_checkpoint_out(
            &path,
            &mut CheckpointOut {
                step: 20,
                time: 20.0,
                size: GEOMETRY.size,
                populations: &mut Faulty { cells, fault },
                arrays: &Default::default(),
                scene_text: &good.scene_text,
            },
        )
        .err()
        .with_context(|| format!("{fault:?} should fail"))?;
        assert!(err.to_string().contains(says), "{fault:?}: {err}");
        assert!(
            !dir.path().join("restart.h5.partial").exists(),
            "{fault:?}: the partial file is removed"
        );
        assert_eq!(read_checkpoint(&path, &layout)?, good, "{fault:?}");
    }
    Ok(())
}

/// A checkpoint of an f32 run keeps its populations in f32 on the host and as f64 in the file
/// (what h5py and older readers expect). Read back in f32 they are the same values, read in f64
/// they are those values widened, and an f64 file read into f32 rounds each value to nearest. A
/// value beyond f32's range in the file (HDF5 turns it into infinity or the largest f32, never
/// into something small) is refused by the same bound as any other.
#[test]
fn f32_checkpoints_round_trip_exactly_and_refuse_values_beyond_f32() -> Result<()> {
    let dir = tempfile::tempdir()?;
    let path = dir.path().join("f32.ckpt.h5");
    let cells = GEOMETRY.cells();
    // Values that need all of f32's digits, so that any rounding on the way would show.
    let g32: Vec<f32> = (0..19 * cells)
        .map(|i| (i as f32 * 0.618_034).sin() * 1.0e-3 + 1.0e-9 * i as f32)
        .collect();
    let cp = Checkpoint {
        step: 40,
        time: 40.0,
        size: GEOMETRY.size,
        populations: g32.clone().into(),
        arrays: Default::default(),
        scene_text: "[domain]\n".into(),
    };
    let mut layout = CheckpointLayout {
        size: GEOMETRY.size,
        directions: 19,
        arrays: Default::default(),
        variable_arrays: Default::default(),
        scene_text: cp.scene_text.clone(),
        max_step: 100,
        population_bound: 1.0,
        f32_populations: true,
    };
    write_checkpoint(&path, &cp)?;
    assert_eq!(read_checkpoint(&path, &layout)?, cp, "read back in f32");
    let file = hdf5::File::open(&path)?;
    let stored = file.dataset("populations")?;
    assert_eq!(
        stored.dtype()?.to_descriptor()?,
        hdf5::types::TypeDescriptor::Float(hdf5::types::FloatSize::U8),
        "the file stores f64"
    );
    drop((stored, file));
    layout.f32_populations = false;
    let widened: Vec<f64> = g32.iter().map(|&v| v as f64).collect();
    assert_eq!(
        read_checkpoint(&path, &layout)?.populations,
        widened.into(),
        "read back in f64"
    );

    // An f64 checkpoint resumed by an f32 backend: each value rounded to nearest.
    let g64: Vec<f64> = (0..19 * cells)
        .map(|i| (i as f64 * 0.618_034).sin() * 1.0e-3)
        .collect();
    let cp64 = Checkpoint {
        populations: g64.clone().into(),
        ..cp.clone()
    };
    write_checkpoint(&path, &cp64)?;
    layout.f32_populations = true;
    let rounded: Vec<f32> = g64.iter().map(|&v| v as f32).collect();
    assert_eq!(read_checkpoint(&path, &layout)?.populations, rounded.into());

    // Hostile: values past f32's range in an otherwise valid file.
    for bad in [1.0e300, -1.0e39, f64::MAX] {
        let mut g = g64.clone();
        g[7 * cells + 3] = bad;
        let hostile = Checkpoint {
            populations: g.into(),
            ..cp.clone()
        };
        write_checkpoint(&path, &hostile)?;
        let err = read_checkpoint(&path, &layout)
            .err()
            .with_context(|| format!("{bad:e} should be refused"))?;
        assert!(
            matches!(err, OutputError::Mismatch { .. })
                && err.to_string().contains("population 7 of cell 3"),
            "{bad:e}: {err}"
        );
    }
    Ok(())
}
