//! The stream-collide kernel's workgroup size, chosen per adapter or by the scene, changes how the
//! adapter schedules the cells and nothing else: every size runs the same arithmetic on every
//! cell, so the populations after several steps are equal bit for bit. The lattice (23 x 11 x 7
//! = 1771 cells) is a multiple of no size, so every size ends on a partial workgroup, and it holds
//! a solid block so that the mask is read.

mod gpu_support;

use ciliasim::fluid::gpu::GpuFluid;
use ciliasim::fluid::gpu::workgroup::CANDIDATES;
use ciliasim::fluid::{FluidSetup, FluidSolver, Grid, Relaxation};

fn setup() -> FluidSetup {
    let grid = Grid::new(23, 11, 7);
    let mut solid = vec![false; grid.cells()];
    for z in 2..5 {
        for y in 3..7 {
            for x in 8..12 {
                solid[grid.index(x, y, z)] = true;
            }
        }
    }
    FluidSetup {
        grid,
        solid,
        relaxation: Relaxation::TwoRate {
            omega_plus: 1.6,
            omega_minus: 1.1,
        },
        rho0: 1.0,
        body_force: [2e-5, -1e-5, 0.0],
    }
}

#[test]
fn every_workgroup_size_gives_the_same_populations_bit_for_bit() {
    let test = "every_workgroup_size_gives_the_same_populations_bit_for_bit";
    let Some(mut device) = gpu_support::gpu_or_skip(test) else {
        return;
    };
    let mut reference: Option<(u32, Vec<f64>)> = None;
    for size in CANDIDATES {
        let mut fluid = GpuFluid::with_device(device, setup()).expect("the backend builds");
        fluid
            .set_stream_workgroup(size)
            .unwrap_or_else(|e| panic!("workgroup {size}: {e}"));
        assert_eq!(fluid.stream_workgroup(), size);
        fluid.set_uniform_flow([0.03, -0.01, 0.005]).expect("flow");
        for _ in 0..8 {
            fluid.step().expect("step");
        }
        let p = fluid.populations().expect("read-back");
        match &reference {
            None => reference = Some((size, p)),
            Some((first, r)) => {
                let differing = r.iter().zip(&p).filter(|(a, b)| a != b).count();
                assert_eq!(
                    differing,
                    0,
                    "workgroup {size} differs from {first} in {differing} of {} values",
                    p.len()
                );
            }
        }
        device = fluid.into_device();
    }
    let (_, r) = reference.expect("a size ran");
    // The run must have moved away from rest, or equality would say little.
    assert!(
        r.iter().any(|v| v.abs() > 1e-4),
        "the populations never left rest"
    );
}

#[test]
fn sizes_the_adapter_cannot_run_are_refused_and_change_nothing() {
    let test = "sizes_the_adapter_cannot_run_are_refused_and_change_nothing";
    let Some(device) = gpu_support::gpu_or_skip(test) else {
        return;
    };
    let limit = ciliasim::fluid::gpu::workgroup::limit(device.limits());
    let mut fluid = GpuFluid::with_device(device, setup()).expect("the backend builds");
    let before = fluid.stream_workgroup();
    for size in [0, 48, 16, limit.saturating_mul(2), u32::MAX] {
        let e = fluid
            .set_stream_workgroup(size)
            .expect_err(&format!("workgroup {size} should be refused"))
            .to_string();
        assert!(e.contains("power of two"), "{size}: {e}");
        assert_eq!(fluid.stream_workgroup(), before);
    }
    fluid.step().expect("the backend still steps");
}
