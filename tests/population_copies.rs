//! The host's copies of a lattice's populations for checkpoints and the whole-state check are
//! taken in the precision the backend stores them in, and lose nothing: CPU f64 and f32, GPU f32
//! and GPU 16-bit storage (on lavapipe in CI) each give back exactly what `populations` reads,
//! take back exactly what they gave, and find the first population outside the stability bound
//! where a plain scan of `populations` finds it.

mod gpu_support;

use ciliasim::fluid::cpu::CpuFluid;
use ciliasim::fluid::gpu::{GpuFluid, Storage};
use ciliasim::fluid::{Collision, FluidSetup, FluidSolver, Grid, Populations, Relaxation};
use gpu_support::{gpu_or_skip, random_populations};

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
    // A copy of the wrong length is refused and changes nothing.
    let short = Populations::F32(vec![0.0; 19 * cells - 1]);
    assert!(fluid.set_stored_populations(&short).is_err(), "{name}");
    assert_eq!(
        fluid.population_outside(BOUND).expect("search"),
        Some((first, -1.5))
    );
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
