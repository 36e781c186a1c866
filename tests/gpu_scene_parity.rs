//! Whole scenes on a backend against the CPU f64 reference after a few hundred steps: a Poiseuille
//! channel between BFL walls at off-lattice planes, a Taylor-Green vortex started from equilibrium
//! populations, and a fixed sphere in a periodic box under a body force. Each scene is written once,
//! generic over the backend, and instantiated for the GPU (f32) and for the CPU in f32 (which needs
//! no adapter and shows what f32 alone costs).
//!
//! Tolerance: both backends under test store f32 deviations, so every step rounds each stored
//! population (relative 2^-24 ~ 6e-8) and every rho = rho0 + drho (absolute 6e-8). Collision
//! damps the non-conserved part of that noise within a few steps; the conserved part (mass,
//! momentum) adds up like a random walk, so after N ~ 300 steps the relative velocity error is
//! expected near sqrt(N) * 6e-8 * (a few operations) ~ 1e-6 to 1e-5. Measured on lavapipe: at
//! most 6.7e-6 of max |u| (sphere; CPU f32: 4.1e-6), so the GPU adds nothing beyond f32 itself.
//! We require |u - u_ref| <= 1e-4 max |u_ref| + 1e-9 (the absolute part for cells near rest), a
//! margin of about 15, and the same relative bound for density deviations and the total wall
//! force; a wrong kernel gives errors of order one.

mod gpu_support;

use ciliasim::fluid::collision::TRT_MAGIC_POISEUILLE;
use ciliasim::fluid::cpu::CpuFluid;
use ciliasim::fluid::geometry::Shape;
use ciliasim::fluid::links::{Layout, build_static_walls};
use ciliasim::fluid::{Collision, FluidSetup, FluidSolver, Link, Relaxation};
use gpu_support::{Backend, CpuF32, Gpu, assert_close};

struct Scene {
    name: &'static str,
    setup: FluidSetup,
    links: Vec<Link>,
    initial: Option<Vec<f64>>,
    steps: usize,
}

const REL_TOL: f64 = 1e-4;

fn poiseuille() -> Scene {
    let layout = Layout::new([4, 12, 4], [true, false, true], [[[0.0; 3]; 2]; 3]);
    // Walls at y = 1.3 and y = 10.7: q = 0.2 on both sides, off the lattice.
    let shapes = [
        Shape::HalfSpace {
            point: [0.0, 1.3, 0.0],
            normal: [0.0, 1.0, 0.0],
        },
        Shape::HalfSpace {
            point: [0.0, 10.7, 0.0],
            normal: [0.0, -1.0, 0.0],
        },
    ];
    let walls = build_static_walls(&layout, &shapes);
    assert!(
        walls.links.iter().any(|l| (l.q - 0.2).abs() < 1e-5),
        "walls should sit off the lattice"
    );
    let setup = FluidSetup {
        grid: layout.grid,
        solid: walls.solid,
        relaxation: Relaxation::from(Collision::Trt {
            tau: 0.8,
            magic: TRT_MAGIC_POISEUILLE,
        }),
        rho0: 1.0,
        body_force: [1e-5, 0.0, 0.0],
    };
    Scene {
        name: "poiseuille",
        setup,
        links: walls.links,
        initial: None,
        steps: 400,
    }
}

fn taylor_green() -> Scene {
    let (nx, ny, nz) = (24, 24, 4);
    let grid = ciliasim::fluid::Grid::new(nx, ny, nz);
    let setup = FluidSetup {
        grid,
        solid: vec![false; grid.cells()],
        relaxation: Relaxation::from(Collision::Ladd {
            lambda_shear: -1.25,
            lambda_bulk: -1.1,
        }),
        rho0: 1.0,
        body_force: [0.0; 3],
    };
    let u0 = 0.03;
    let k = 2.0 * std::f64::consts::PI / nx as f64;
    let mut cpu = CpuFluid::<f64>::new(setup.clone()).expect("CPU backend");
    cpu.set_equilibrium(
        |c| {
            let [x, y, _] = grid.coords(c).map(|v| v as f64);
            1.0 - 0.75 * u0 * u0 * ((2.0 * k * x).cos() + (2.0 * k * y).cos())
        },
        |c| {
            let [x, y, _] = grid.coords(c).map(|v| v as f64);
            [
                -u0 * (k * x).cos() * (k * y).sin(),
                u0 * (k * x).sin() * (k * y).cos(),
                0.0,
            ]
        },
    );
    // Round to f32 so that every backend starts from the same state.
    let g = cpu
        .populations()
        .expect("populations")
        .iter()
        .map(|v| *v as f32 as f64)
        .collect();
    Scene {
        name: "taylor-green",
        setup,
        links: Vec::new(),
        initial: Some(g),
        steps: 300,
    }
}

fn sphere_in_periodic_box() -> Scene {
    let layout = Layout::new([16, 16, 16], [true; 3], [[[0.0; 3]; 2]; 3]);
    let walls = build_static_walls(
        &layout,
        &[Shape::Sphere {
            center: [8.1, 7.9, 8.2],
            radius: 3.7,
        }],
    );
    let setup = FluidSetup {
        grid: layout.grid,
        solid: walls.solid,
        relaxation: Relaxation::from(Collision::Bgk { tau: 0.9 }),
        rho0: 1.0,
        body_force: [2e-5, 0.0, 0.0],
    };
    Scene {
        name: "sphere",
        setup,
        links: walls.links,
        initial: None,
        steps: 300,
    }
}

fn run(solver: &mut dyn FluidSolver, scene: &Scene) -> (ciliasim::fluid::Fields, [f64; 3]) {
    solver.set_links(&scene.links).expect("links are valid");
    if let Some(g) = &scene.initial {
        solver.set_populations(g).expect("initial populations");
    }
    for _ in 0..scene.steps {
        solver.step().expect("step");
    }
    let mut forces = Vec::new();
    solver.link_forces(&mut forces).expect("forces");
    let total = forces
        .iter()
        .fold([0.0; 3], |a, f| [a[0] + f[0], a[1] + f[1], a[2] + f[2]]);
    (solver.fields().expect("fields"), total)
}

fn parity<B: Backend>(scene: Scene) {
    let test = format!("{} on {}", scene.name, B::NAME);
    let Some(mut backend) = B::open(&test, scene.setup.clone()) else {
        return;
    };
    let mut reference = CpuFluid::<f64>::new(scene.setup.clone()).expect("CPU reference");
    let (want, want_force) = run(&mut reference, &scene);
    let (got, got_force) = run(backend.as_mut(), &scene);
    let grid = scene.setup.grid;
    let flat = |v: &[[f64; 3]]| v.iter().flatten().copied().collect::<Vec<f64>>();
    let u_ref = flat(&want.velocity);
    let u_max = u_ref.iter().fold(0.0f64, |m, v| m.max(v.abs()));
    assert!(
        u_max > 1e-5,
        "{test}: the scene should develop a flow (max |u| = {u_max})"
    );
    let at = |k: usize| format!("cell {} {:?} axis {}", k / 3, grid.coords(k / 3), k % 3);
    assert_close(
        &format!("{test}: velocity"),
        &u_ref,
        &flat(&got.velocity),
        REL_TOL * u_max + 1e-9,
        at,
    );
    let dev = |f: &ciliasim::fluid::Fields| f.density.iter().map(|r| r - 1.0).collect::<Vec<f64>>();
    let d_ref = dev(&want);
    let d_max = d_ref.iter().fold(0.0f64, |m, v| m.max(v.abs()));
    assert_close(
        &format!("{test}: density"),
        &d_ref,
        &dev(&got),
        REL_TOL * d_max + 1e-8,
        |k| format!("cell {k} {:?}", grid.coords(k)),
    );
    if !scene.links.is_empty() {
        let f_max = want_force.iter().fold(0.0f64, |m, v| m.max(v.abs()));
        assert_close(
            &format!("{test}: total wall force"),
            &want_force,
            &got_force,
            REL_TOL * f_max,
            |k| format!("axis {k}"),
        );
    }
}

#[test]
fn poiseuille_channel_with_off_lattice_bfl_walls_matches_cpu_f64_on_gpu() {
    parity::<Gpu>(poiseuille());
}

#[test]
fn poiseuille_channel_with_off_lattice_bfl_walls_matches_cpu_f64_on_cpu_f32() {
    parity::<CpuF32>(poiseuille());
}

#[test]
fn taylor_green_vortex_matches_cpu_f64_on_gpu() {
    parity::<Gpu>(taylor_green());
}

#[test]
fn taylor_green_vortex_matches_cpu_f64_on_cpu_f32() {
    parity::<CpuF32>(taylor_green());
}

#[test]
fn sphere_in_a_periodic_box_matches_cpu_f64_on_gpu() {
    parity::<Gpu>(sphere_in_periodic_box());
}

#[test]
fn sphere_in_a_periodic_box_matches_cpu_f64_on_cpu_f32() {
    parity::<CpuF32>(sphere_in_periodic_box());
}
