//! Decay of the two-dimensional Taylor-Green vortex in a periodic box,
//!   u = U0 exp(-2 nu k^2 t) (sin kx cos ky, -cos kx sin ky),  p = -rho U0^2/4 (cos 2kx + cos 2ky),
//! an exact solution of the incompressible Navier-Stokes equations, so the kinetic energy decays as
//! exp(-4 nu k^2 t). Fitting that rate measures the viscosity the scheme really has; every operator
//! must reproduce nu = c_s^2 (tau - 1/2).
//!
//! Tolerance 1 %: the LB shear mode has second-order dispersion, nu_eff / nu - 1 = O((k dx)^2),
//! with k dx = 2 pi / 32 = 0.2 here, and the Mach-number effects at U0 = 0.01 are O(1e-4).

mod common;

use ciliasim::fluid::cpu::CpuFluid;
use ciliasim::fluid::links::Layout;
use ciliasim::fluid::{Collision, FluidSetup, FluidSolver};
use common::slope;
use std::f64::consts::PI;

const U0: f64 = 0.01;
const VISCOSITY_TOLERANCE: f64 = 0.01;

/// The effective viscosity fitted from the energy decay over one e-folding of the velocity (from
/// a tenth of it on, after the start-up transient of the equilibrium initial state has died out).
fn fitted_viscosity(collision: Collision, l: usize) -> f64 {
    let layout = Layout::new([l, l, 1], [true; 3], [[[0.0; 3]; 2]; 3]);
    let n = layout.grid.cells();
    let setup = FluidSetup {
        grid: layout.grid,
        solid: vec![false; n],
        relaxation: collision.into(),
        rho0: 1.0,
        body_force: [0.0; 3],
    };
    let mut fluid = CpuFluid::<f64>::new(setup).expect("mask matches grid");
    let k = 2.0 * PI / l as f64;
    let nu = collision.viscosity();
    let at = |c: usize| {
        let p = layout.position(c);
        (k * p[0], k * p[1])
    };
    fluid.set_equilibrium(
        |c| {
            let (x, y) = at(c);
            1.0 - 3.0 * U0 * U0 / 4.0 * ((2.0 * x).cos() + (2.0 * y).cos())
        },
        |c| {
            let (x, y) = at(c);
            [U0 * x.sin() * y.cos(), -U0 * x.cos() * y.sin(), 0.0]
        },
    );
    let e_fold = 1.0 / (2.0 * nu * k * k);
    let (t0, t1) = ((0.1 * e_fold) as usize, e_fold as usize);
    let mut ts = Vec::new();
    let mut log_e = Vec::new();
    for t in 1..=t1 {
        fluid.step().expect("CPU step");
        if t >= t0 {
            let f = fluid.fields().expect("fields");
            let e: f64 = f
                .velocity
                .iter()
                .map(|u| u[0] * u[0] + u[1] * u[1] + u[2] * u[2])
                .sum();
            ts.push(t as f64);
            log_e.push(e.ln());
        }
    }
    -slope(&ts, &log_e) / (4.0 * k * k)
}

fn check(collision: Collision) {
    let nu = collision.viscosity();
    let nu_eff = fitted_viscosity(collision, 32);
    let rel = nu_eff / nu - 1.0;
    println!(
        "Taylor-Green 32 x 32, {collision:?}: nu = {nu:.6}, fitted {nu_eff:.6}, relative error {rel:+.3e}"
    );
    assert!(
        rel.abs() < VISCOSITY_TOLERANCE,
        "{collision:?}: viscosity error {rel:e} beyond 1 %"
    );
}

#[test]
fn taylor_green_energy_decay_gives_the_set_viscosity_to_one_percent_with_bgk() {
    check(Collision::Bgk { tau: 0.8 });
    check(Collision::Bgk { tau: 0.56 });
}

#[test]
fn taylor_green_energy_decay_gives_the_set_viscosity_to_one_percent_with_trt() {
    check(Collision::Trt {
        tau: 0.8,
        magic: 3.0 / 16.0,
    });
    check(Collision::Trt {
        tau: 0.56,
        magic: 0.25,
    });
}

#[test]
fn taylor_green_energy_decay_gives_the_set_viscosity_to_one_percent_with_ladd() {
    check(Collision::Ladd {
        lambda_shear: -1.0 / 0.8,
        lambda_bulk: -1.0,
    });
    check(Collision::Ladd {
        lambda_shear: -1.0 / 0.56,
        lambda_bulk: -0.8,
    });
}
