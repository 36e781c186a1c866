//! Mass conservation over long runs. Collision conserves mass exactly, streaming moves populations
//! without changing them, and bounce-back (half-way, fixed walls) returns each population that
//! leaves a cell across a link to the same cell: the total mass is an exact invariant of the scheme
//! and may change only by f64 round-off.
//!
//! Bound: populations are stored as deviations g = f - w rho_0, so every rounding is relative to
//! |g| <~ 0.05 here. A cell's collision rounds ~40 sums per step at unit roundoff 1.1e-16; even if
//! every error had one sign, 10^4 steps would move the mass of a cell by about
//! 10^4 * 40 * 1.1e-16 * 0.05 = 2e-12 relative to rho_0 = 1, and errors of random sign grow only
//! as the square root. The bound 1e-12 on the relative drift of the total is therefore generous for
//! round-off and orders of magnitude below any real leak (one population lost per step would be ~1e-4).

mod common;

use ciliasim::fluid::cpu::CpuFluid;
use ciliasim::fluid::links::{Layout, build_static_walls};
use ciliasim::fluid::{Collision, FluidSetup, FluidSolver};
use std::f64::consts::PI;

const STEPS: usize = 10_000;
const DRIFT_BOUND: f64 = 1e-12;

/// A smooth flow of a few Fourier modes with fixed pseudo-random phases, amplitude ~0.03.
fn smooth_flow(p: [f64; 3], l: f64) -> ([f64; 3], f64) {
    let k = 2.0 * PI / l;
    let (x, y, z) = (k * p[0], k * p[1], k * p[2]);
    let u = [
        0.03 * (y + 0.3).sin() * (2.0 * z + 1.1).cos() + 0.01 * (x + y + 0.7).sin(),
        0.02 * (z + 2.1).sin() + 0.015 * (2.0 * x + 0.4).cos() * (z + 0.2).sin(),
        0.025 * (x + 1.3).cos() * (y + 0.9).sin(),
    ];
    // A mean offset, so the deviation mass is not zero by symmetry.
    let drho = 0.002 + 0.01 * (x + 2.0 * y + 0.5).sin() * (z + 1.7).cos();
    (u, 1.0 + drho)
}

fn run_and_measure_drift(layout: &Layout, periodic_only: bool) -> f64 {
    let walls = build_static_walls(layout, &[]);
    assert_eq!(walls.links.is_empty(), periodic_only);
    let setup = FluidSetup {
        grid: layout.grid,
        solid: walls.solid.clone(),
        relaxation: Collision::Trt {
            tau: 0.7,
            magic: 0.25,
        }
        .into(),
        rho0: 1.0,
        body_force: [0.0; 3],
    };
    let mut fluid = CpuFluid::<f64>::new(setup).expect("mask matches grid");
    fluid.set_links(&walls.links).expect("valid links");
    let l = layout.size[0] as f64;
    fluid.set_equilibrium(
        |c| smooth_flow(layout.position(c), l).1,
        |c| smooth_flow(layout.position(c), l).0,
    );
    // The mass of the deviations, sum of g over fluid cells: adding it to N rho_0 (as `mass()` does)
    // would round its changes away at 1e-16 of the total and hide a drift.
    let deviation_mass = |fluid: &mut CpuFluid<f64>| {
        let g = fluid.populations().expect("populations");
        let n = layout.grid.cells();
        (0..g.len())
            .filter(|k| !walls.solid[k % n])
            .map(|k| g[k])
            .sum::<f64>()
    };
    let m0 = fluid.mass();
    let d0 = deviation_mass(&mut fluid);
    for _ in 0..STEPS {
        fluid.step().expect("CPU step");
    }
    let d1 = deviation_mass(&mut fluid);
    println!("  total mass {m0:.6}, deviation mass {d0:.6e} -> {d1:.6e}");
    let fields = fluid.fields().expect("fields");
    let still_moving = fields
        .velocity
        .iter()
        .map(|u| u[0].abs() + u[1].abs() + u[2].abs())
        .fold(0.0, f64::max);
    assert!(
        still_moving > 0.0 && d1.is_finite(),
        "the run should stay finite"
    );
    (d1 - d0).abs() / m0
}

#[test]
fn mass_is_conserved_to_round_off_over_ten_thousand_steps_in_a_periodic_box() {
    let layout = Layout::new([8, 8, 8], [true; 3], [[[0.0; 3]; 2]; 3]);
    let drift = run_and_measure_drift(&layout, true);
    println!("periodic 8^3, {STEPS} steps: relative mass drift {drift:.2e}");
    assert!(
        drift < DRIFT_BOUND,
        "relative mass drift {drift:e} should be f64 round-off (< {DRIFT_BOUND:e})"
    );
}

#[test]
fn mass_is_conserved_to_round_off_over_ten_thousand_steps_between_half_way_walls() {
    let layout = Layout::new([8, 8, 8], [true, false, true], [[[0.0; 3]; 2]; 3]);
    let drift = run_and_measure_drift(&layout, false);
    println!("8^3 between half-way walls, {STEPS} steps: relative mass drift {drift:.2e}");
    assert!(
        drift < DRIFT_BOUND,
        "relative mass drift {drift:e} should be f64 round-off (< {DRIFT_BOUND:e})"
    );
}
