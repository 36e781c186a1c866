//! The host's copies of a lattice's populations for checkpoints and the whole-state check are
//! taken in the precision the backend stores them in, and lose nothing: CPU f64 and f32, GPU f32
//! and GPU 16-bit storage (on lavapipe in CI) each give back exactly what `populations` reads,
//! take back exactly what they gave, and find the first population outside the stability bound
//! where a plain scan of `populations` finds it. Direction by direction
//! (`visit_directions`, `load_directions`, what checkpoints stream through), they hand over and
//! take back the same values, in order, and stop where the caller breaks off.

mod gpu_support;

use ciliasim::fluid::cpu::CpuFluid;
use ciliasim::fluid::gpu::{GpuFluid, HALF_SCALE, Storage};
use ciliasim::fluid::{
    Collision, DirectionSlot, DirectionValues, FluidSetup, FluidSolver, Grid, Populations,
    Relaxation,
};
use gpu_support::{gpu_or_skip, random_populations};
use std::ops::ControlFlow;

/// An odd-sized periodic box, so that no copy lines up with a power of two.
fn setup() -> FluidSetup {
    let grid = Grid::new(7, 5, 3);
    FluidSetup {
        grid,
        solid: vec![false; grid.cells()],
        relaxation: Relaxation::from(Collision::Bgk { tau: 0.8 }),
        rho0: 1.0,
        body_force: [0.0; 3],
    }
}

/// The stability bound of `sim::checks::POPULATION_BOUND` at rho_0 = 1.
const BOUND: f64 = 1.0;

/// Checks one backend; `f32` says which copy it must give.
fn check(name: &str, fluid: &mut dyn FluidSolver, f32: bool) {
    let cells = fluid.grid().cells();
    fluid
        .set_populations(&random_populations(cells, 0.02, 11))
        .expect("set");
    // A few steps, so that the values are the backend's own arithmetic, not what was set.
    for _ in 0..3 {
        fluid.step().expect("step");
    }
    let read = fluid.populations().expect("read back");
    let stored = fluid.stored_populations().expect("stored copy");
    assert_eq!(
        matches!(stored, Populations::F32(_)),
        f32,
        "{name}: the copy's precision"
    );
    assert_eq!(
        fluid.stored_populations_are_f32(),
        f32,
        "{name}: what the checkpoint reader is told"
    );
    assert_eq!(
        stored.to_f64(),
        read,
        "{name}: the stored copy widens to the read-back"
    );
    assert_eq!(
        fluid.population_outside(BOUND).expect("search"),
        None,
        "{name}"
    );

    // Taken back unchanged, then with two values outside the bound: the first is reported.
    fluid.set_stored_populations(&stored).expect("set stored");
    assert_eq!(
        fluid.populations().expect("read"),
        read,
        "{name}: round trip"
    );
    let (first, later) = (4 * cells + 17, 9 * cells + 2);
    let mut bad = read.clone();
    bad[later] = f64::NAN;
    bad[first] = -1.5;
    fluid.set_populations(&bad).expect("set");
    let plain = fluid
        .populations()
        .expect("read")
        .iter()
        .position(|g| !(g.is_finite() && g.abs() <= BOUND));
    assert_eq!(plain, Some(first), "{name}: the plain scan");
    assert_eq!(
        fluid.population_outside(BOUND).expect("search"),
        Some((first, -1.5)),
        "{name}: the backend's search"
    );
    check_directions(name, fluid, &stored);
    fluid.set_populations(&bad).expect("set");
    // A copy of the wrong length is refused and changes nothing.
    let short = Populations::F32(vec![0.0; 19 * cells - 1]);
    assert!(fluid.set_stored_populations(&short).is_err(), "{name}");
    assert_eq!(
        fluid.population_outside(BOUND).expect("search"),
        Some((first, -1.5))
    );
}

/// Direction by direction, against the whole copy `stored` of the same lattice (which `check`
/// has put back): the visits hand over each direction of it in order in its precision and stop
/// where the visitor breaks; the loads take it back unchanged, and a load of other values
/// (every direction halved and shifted by its index) leaves exactly those values as the storage
/// rounds them.
fn check_directions(name: &str, fluid: &mut dyn FluidSolver, stored: &Populations) {
    let cells = fluid.grid().cells();
    fluid.set_stored_populations(stored).expect("set stored");
    let mut seen = Vec::new();
    fluid
        .visit_directions(&mut |i, values| {
            let same = match (values, stored) {
                (DirectionValues::F32(v), Populations::F32(w)) => {
                    v == &w[i * cells..(i + 1) * cells]
                }
                (DirectionValues::F64(v), Populations::F64(w)) => {
                    v == &w[i * cells..(i + 1) * cells]
                }
                _ => false,
            };
            assert!(
                same,
                "{name}: direction {i} as stored, in the stored precision"
            );
            seen.push(i);
            ControlFlow::Continue(())
        })
        .expect("visit");
    assert_eq!(
        seen,
        (0..19).collect::<Vec<_>>(),
        "{name}: every direction, in order"
    );
    seen.clear();
    fluid
        .visit_directions(&mut |i, _| {
            seen.push(i);
            if i == 6 {
                ControlFlow::Break(())
            } else {
                ControlFlow::Continue(())
            }
        })
        .expect("visit");
    assert_eq!(
        seen,
        (0..=6).collect::<Vec<_>>(),
        "{name}: the visit stops at the break"
    );

    // Loading what was stored changes nothing.
    let before = fluid.populations().expect("read");
    fluid
        .load_directions(&mut |i, slot| {
            let r = i * cells..(i + 1) * cells;
            match (slot, stored) {
                (DirectionSlot::F32(v), Populations::F32(w)) => v.copy_from_slice(&w[r]),
                (DirectionSlot::F64(v), Populations::F64(w)) => v.copy_from_slice(&w[r]),
                _ => panic!("{name}: the slot is in the stored precision"),
            }
            ControlFlow::Continue(())
        })
        .expect("load");
    assert_eq!(
        fluid.populations().expect("read"),
        before,
        "{name}: load of the same values"
    );

    // Other values, g / 2 + i / 1024, come back as the storage rounds them: to f32, and for
    // 16 bits to the nearest binary16 of 4096 times the value (the GPU's scale).
    let want = |i: usize, g: f64| g * 0.5 + i as f64 / 1024.0;
    fluid
        .load_directions(&mut |i, slot| {
            match slot {
                DirectionSlot::F32(v) => {
                    for (c, d) in v.iter_mut().enumerate() {
                        *d = want(i, before[i * cells + c]) as f32;
                    }
                }
                DirectionSlot::F64(v) => {
                    for (c, d) in v.iter_mut().enumerate() {
                        *d = want(i, before[i * cells + c]);
                    }
                }
            }
            ControlFlow::Continue(())
        })
        .expect("load");
    let after = fluid.populations().expect("read");
    for (k, (&a, &g)) in after.iter().zip(&before).enumerate() {
        let i = k / cells;
        let expect = match stored {
            Populations::F64(_) => want(i, g),
            Populations::F32(_) if name.ends_with("f16") => {
                let v = want(i, g) as f32 as f64;
                half::f16::from_f64(v * HALF_SCALE).to_f64() / HALF_SCALE
            }
            Populations::F32(_) => want(i, g) as f32 as f64,
        };
        assert_eq!(
            a,
            expect,
            "{name}: population {k} loaded, set {}",
            want(i, g)
        );
    }
    fluid.set_stored_populations(stored).expect("set stored");
}

#[test]
fn cpu_copies_are_in_the_stored_precision_and_exact() {
    check(
        "cpu f64",
        &mut CpuFluid::<f64>::new(setup()).expect("builds"),
        false,
    );
    check(
        "cpu f32",
        &mut CpuFluid::<f32>::new(setup()).expect("builds"),
        true,
    );
}

#[test]
fn gpu_copies_are_f32_and_exact_for_both_storages() {
    let Some(device) = gpu_or_skip("gpu population copies") else {
        return;
    };
    let mut f32 = GpuFluid::with_device(device.clone(), setup()).expect("builds");
    check("gpu f32", &mut f32, true);
    assert!(
        device.has_shader_f16(),
        "the adapter lacks shader-f16 (lavapipe and current GPUs have it)"
    );
    let mut f16 = GpuFluid::with_storage(device, setup(), Storage::F16).expect("builds");
    check("gpu f16", &mut f16, true);
}

/// Builds a fresh backend of one kind.
#[cfg(feature = "hdf5")]
type Maker = Box<dyn Fn() -> Box<dyn FluidSolver>>;

/// A checkpoint streamed from each backend direction by direction (what a run writes) holds
/// exactly the backend's stored copy, and a fresh backend loaded from the file one direction at
/// a time (what a resumed run does) holds exactly the same populations: CPU f64 and f32, GPU f32
/// and 16-bit storage, whose 105 cells make every odd direction start mid-word.
#[cfg(feature = "hdf5")]
#[test]
fn checkpoints_stream_out_of_and_back_into_every_backend_exactly() {
    let mut backends: Vec<(&str, Maker)> = vec![
        (
            "cpu f64",
            Box::new(|| Box::new(CpuFluid::<f64>::new(setup()).expect("builds"))),
        ),
        (
            "cpu f32",
            Box::new(|| Box::new(CpuFluid::<f32>::new(setup()).expect("builds"))),
        ),
    ];
    if let Some(device) = gpu_or_skip("gpu checkpoint streaming") {
        let d32 = device.clone();
        backends.push((
            "gpu f32",
            Box::new(move || {
                Box::new(GpuFluid::with_device(d32.clone(), setup()).expect("builds"))
            }),
        ));
        backends.push((
            "gpu f16",
            Box::new(move || {
                Box::new(
                    GpuFluid::with_storage(device.clone(), setup(), Storage::F16).expect("builds"),
                )
            }),
        ));
    }
    let dir = tempfile::tempdir().expect("temporary directory");
    let path = dir.path().join("stream.ckpt.h5");
    for (name, make) in &backends {
        let mut fluid = make();
        let cells = fluid.grid().cells();
        fluid
            .set_populations(&random_populations(cells, 0.02, 5))
            .expect("set");
        for _ in 0..3 {
            fluid.step().expect("step");
        }
        let stored = fluid.stored_populations().expect("stored copy");
        let grid = fluid.grid();
        let text = "[domain]\n";
        ciliasim::output::write_checkpoint_out(
            &path,
            &mut ciliasim::output::CheckpointOut {
                step: 3,
                time: 3.0,
                size: [grid.nx, grid.ny, grid.nz],
                populations: &mut ciliasim::sim::FluidPopulations(fluid.as_mut()),
                arrays: &Default::default(),
                scene_text: text,
            },
        )
        .expect("writes");
        let layout = ciliasim::output::CheckpointLayout {
            size: [grid.nx, grid.ny, grid.nz],
            directions: 19,
            scene_text: text.into(),
            max_step: 3,
            population_bound: BOUND,
            f32_populations: fluid.stored_populations_are_f32(),
            ..Default::default()
        };
        let held = ciliasim::output::read_checkpoint(&path, &layout).expect("reads");
        assert_eq!(
            held.populations, stored,
            "{name}: the file holds the stored copy"
        );

        let open = ciliasim::output::open_checkpoint(&path, &layout).expect("opens");
        let mut resumed = make();
        let mut failed = None;
        resumed
            .load_directions(&mut |i, slot| match open.read_direction(i, slot) {
                Ok(()) => ControlFlow::Continue(()),
                Err(e) => {
                    failed = Some(e);
                    ControlFlow::Break(())
                }
            })
            .expect("loads");
        assert!(failed.is_none(), "{name}: {failed:?}");
        assert_eq!(
            resumed.stored_populations().expect("stored copy"),
            stored,
            "{name}: loaded direction by direction"
        );
        // A slot of the wrong length is refused.
        let mut short = vec![0.0_f64; cells - 1];
        assert!(
            open.read_direction(0, DirectionSlot::F64(&mut short))
                .is_err(),
            "{name}"
        );
    }
}

/// The initial flow on the GPU in 16-bit storage, formed and written direction by direction (in
/// pairs: the 105 cells make every odd direction start mid-word), is the CPU's f64 equilibrium as
/// 16 bits store it (binary16 of 4096 times the deviation, to nearest), with zeros in the solid
/// cells: a pair written at the wrong offset or a direction formed from the wrong index moves
/// values by far more than a rounding.
#[test]
fn a_uniform_flow_in_16_bits_is_the_equilibrium_as_stored() {
    let Some(device) = gpu_or_skip("gpu 16-bit uniform flow") else {
        return;
    };
    let mut s = setup();
    for (c, solid) in s.solid.iter_mut().enumerate() {
        *solid = c % 7 == 3;
    }
    let u = [0.02, -0.01, 0.005];
    let mut cpu = CpuFluid::<f64>::new(s.clone()).expect("builds");
    cpu.set_uniform_flow(u).expect("flow");
    let mut gpu = GpuFluid::with_storage(device, s, Storage::F16).expect("builds");
    gpu.set_uniform_flow(u).expect("flow");
    let want: Vec<f64> = cpu
        .populations()
        .expect("read")
        .iter()
        .map(|&g| half::f16::from_f64(g * HALF_SCALE).to_f64() / HALF_SCALE)
        .collect();
    assert_eq!(gpu.populations().expect("read"), want);
}
