//! Each GPU kernel against its CPU twin in f64, on random valid inputs: random small deviations in
//! every cell of a small walled grid with a spherical obstacle, and random links (random q in (0, 1],
//! random wall velocities). One kernel per test, so a mismatch points at one WGSL file.
//!
//! Tolerance: both sides start from the same f32-representable inputs, so the difference is the
//! f32 round-off of one kernel. Outputs are of size <= 0.02 (ulp ~ 2e-9) but are formed from
//! rho = rho0 + drho ~ 1 (ulp 1.2e-7) times small velocities, and sums of 19 terms; a few roundings
//! of that size give a few 1e-9. The bound 3e-8 (a quarter ulp of 1) leaves a margin of about 4 over
//! the worst measured on lavapipe (3.4e-9 stream_collide, 7.8e-9 density) while a wrong coefficient,
//! sign or index shows up at >= 1e-5.

mod gpu_support;

use ciliasim::fluid::boundary::check_fixed_links;
use ciliasim::fluid::collision::{MrtRates, TRT_MAGIC_POISEUILLE};
use ciliasim::fluid::cpu::{bounce_back_links, stream_collide, update_fields};
use ciliasim::fluid::geometry::Shape;
use ciliasim::fluid::gpu::{GpuFluid, Kernel};
use ciliasim::fluid::links::{Layout, build_static_walls};
use ciliasim::fluid::{Collision, FluidSetup, FluidSolver, Link, NO_UPSTREAM, Relaxation};
use gpu_support::{Rng, assert_close, gpu_or_skip, population_index, random_populations};

const TOL: f64 = 3e-8;
const RHO0: f64 = 1.0;
const FORCE: [f64; 3] = [2e-5, -1e-5, 3e-6];

fn scene() -> (Layout, Vec<bool>, Vec<Link>) {
    let layout = Layout::new([10, 9, 8], [true, false, true], [[[0.0; 3]; 2]; 3]);
    let sphere = Shape::Sphere {
        center: [5.2, 4.6, 3.9],
        radius: 2.1,
    };
    let walls = build_static_walls(&layout, &[sphere]);
    let mut rng = Rng::new(7);
    let links = walls
        .links
        .iter()
        .map(|l| Link {
            q: (0.02 + 0.98 * rng.uniform()) as f32,
            wall_velocity: [
                rng.sym(0.02) as f32,
                rng.sym(0.02) as f32,
                rng.sym(0.02) as f32,
            ],
            ..*l
        })
        .collect();
    (layout, walls.solid, links)
}

fn setup(layout: &Layout, solid: &[bool], relaxation: Relaxation) -> FluidSetup {
    FluidSetup {
        grid: layout.grid,
        solid: solid.to_vec(),
        relaxation,
        rho0: RHO0,
        body_force: FORCE,
    }
}

/// `assert_close` over the populations of the fluid cells only: solid cells are untouched on
/// both sides of a stream-collide (the CPU output keeps the input there, the GPU's other lattice
/// holds zeros).
fn assert_fluid_cells_close(
    what: &str,
    grid: ciliasim::fluid::Grid,
    solid: &[bool],
    want: &[f64],
    got: &[f64],
    tol: f64,
) {
    let n = grid.cells();
    let fluid: Vec<usize> = (0..19 * n).filter(|k| !solid[k % n]).collect();
    let pick = |v: &[f64]| fluid.iter().map(|&k| v[k]).collect::<Vec<_>>();
    let at = population_index(grid);
    assert_close(what, &pick(want), &pick(got), tol, |k| at(fluid[k]));
}

fn operators() -> [Collision; 4] {
    [
        Collision::Bgk { tau: 0.8 },
        Collision::Trt {
            tau: 0.62,
            magic: TRT_MAGIC_POISEUILLE,
        },
        Collision::Ladd {
            lambda_shear: -1.3,
            lambda_bulk: -0.7,
        },
        Collision::Mrt {
            tau: 0.7,
            rates: MrtRates::DHUMIERES_2002,
        },
    ]
}

#[test]
fn stream_collide_matches_its_cpu_twin_for_every_operator() {
    let Some(mut device) = gpu_or_skip("stream_collide parity") else {
        return;
    };
    let (layout, solid, _) = scene();
    let grid = layout.grid;
    for op in operators() {
        let relax = Relaxation::from(op);
        let mut gpu =
            GpuFluid::with_device(device, setup(&layout, &solid, relax)).expect("GPU backend");
        let g = random_populations(grid.cells(), 0.05, 11);
        gpu.set_populations(&g).expect("upload");
        gpu.run_kernels(&[Kernel::StreamCollide])
            .expect("stream_collide");
        let got = gpu.populations().expect("read back");
        let mut want = g.clone();
        stream_collide::stream_collide(&grid, &solid, &g, &mut want, &relax, RHO0, FORCE);
        assert_fluid_cells_close(
            &format!("stream_collide {}", op.name()),
            grid,
            &solid,
            &want,
            &got,
            TOL,
        );
        device = gpu.into_device();
    }
}

#[test]
fn bounce_back_links_matches_its_cpu_twin_with_random_q_and_wall_velocities() {
    let Some(device) = gpu_or_skip("bounce_back_links parity") else {
        return;
    };
    let (layout, solid, links) = scene();
    assert!(links.iter().any(|l| l.q < 0.5) && links.iter().any(|l| l.q >= 0.5));
    assert!(
        links.iter().any(|l| l.upstream == NO_UPSTREAM)
            || links.iter().all(|l| l.upstream != NO_UPSTREAM)
    );
    let grid = layout.grid;
    let relax = Relaxation::from(operators()[0]);
    let mut gpu =
        GpuFluid::with_device(device, setup(&layout, &solid, relax)).expect("GPU backend");
    let g = random_populations(grid.cells(), 0.05, 23);
    gpu.set_populations(&g).expect("upload");
    gpu.set_links(&links).expect("links are valid");
    gpu.run_kernels(&[Kernel::BounceBackLinks])
        .expect("bounce_back_links");
    let got = gpu.populations().expect("read back");
    let mut forces_gpu = Vec::new();
    gpu.link_forces(&mut forces_gpu).expect("forces");

    let mut want = g.clone();
    let mut forces = vec![[0.0f32; 4]; links.len()];
    let checked = check_fixed_links(&grid, &solid, &links).expect("links are valid");
    let aligned = ciliasim::fluid::cpu::in_place::Aligned::new(grid, grid.cells());
    bounce_back_links::bounce_back_links(
        &grid,
        &checked,
        &solid,
        &mut want,
        &aligned,
        &mut forces,
        RHO0,
    );
    assert_close(
        "bounce_back_links populations",
        &want,
        &got,
        TOL,
        population_index(grid),
    );
    let flat = |f: &mut dyn Iterator<Item = f64>| f.collect::<Vec<f64>>();
    let want_f = flat(
        &mut forces
            .iter()
            .flat_map(|f| [f[0] as f64, f[1] as f64, f[2] as f64]),
    );
    let got_f = flat(&mut forces_gpu.iter().flat_map(|f| f.iter().copied()));
    // The CPU twin rounds its f64 force to f32 as well, so the same bound holds.
    assert_close("bounce_back_links forces", &want_f, &got_f, TOL, |k| {
        format!("link {} axis {}", k / 3, k % 3)
    });
}

#[test]
fn update_fields_matches_its_cpu_twin() {
    let Some(device) = gpu_or_skip("update_fields parity") else {
        return;
    };
    let (layout, solid, _) = scene();
    let grid = layout.grid;
    let relax = Relaxation::from(operators()[2]);
    let mut gpu =
        GpuFluid::with_device(device, setup(&layout, &solid, relax)).expect("GPU backend");
    let g = random_populations(grid.cells(), 0.05, 5);
    gpu.set_populations(&g).expect("upload");
    let got = gpu.fields().expect("fields");
    let want = update_fields::update_fields(&grid, &solid, &g, RHO0, FORCE);
    let at = |k: usize| format!("cell {k} {:?}", grid.coords(k % grid.cells()));
    assert_close(
        "update_fields density",
        &want.density,
        &got.density,
        TOL,
        at,
    );
    let flat = |v: &[[f64; 3]]| v.iter().flatten().copied().collect::<Vec<f64>>();
    assert_close(
        "update_fields velocity",
        &flat(&want.velocity),
        &flat(&got.velocity),
        TOL,
        |k| format!("cell {} {:?} axis {}", k / 3, grid.coords(k / 3), k % 3),
    );
}

/// The thermal stream-collide against its CPU twin: the same draws (the hash of seed, step and
/// cell) give the same noise, within the f32 round-off bound of the module docs (the noise per
/// population is about sqrt(3 kT w_i) ~ 1e-2 here, its roundings a few 1e-9). Noise drawn with a
/// wrong key, direction or amplitude differs by about 1e-3, which the second check shows is far
/// above the tolerance.
#[test]
fn thermal_stream_collide_matches_its_cpu_twin() {
    use ciliasim::fluid::cpu::stream_collide::StepNoise;
    use ciliasim::fluid::fluctuations::{Fluctuations, NoiseModes, step_key};
    let Some(mut device) = gpu_or_skip("thermal stream_collide parity") else {
        return;
    };
    let (layout, solid, _) = scene();
    let grid = layout.grid;
    let thermal = Fluctuations { kt: 1e-4, seed: 9 };
    // Step 7 of the run: the key depends on it.
    let step = 7;
    for op in &operators()[..3] {
        let relax = Relaxation::from(*op);
        let mut gpu =
            GpuFluid::with_device(device, setup(&layout, &solid, relax)).expect("GPU backend");
        let g = random_populations(grid.cells(), 0.05, 13);
        gpu.set_populations(&g).expect("upload");
        gpu.set_fluctuations(Some(thermal), step)
            .expect("the operator can be thermalised");
        gpu.run_kernels(&[Kernel::StreamCollide])
            .expect("stream_collide");
        let got = gpu.populations().expect("read back");
        let noise = StepNoise {
            kt: thermal.kt,
            modes: NoiseModes::of(&relax).expect("thermalisable"),
            key: step_key(thermal.seed, step),
        };
        let mut want = g.clone();
        stream_collide::stream_collide_with_noise(
            &grid,
            &solid,
            &g,
            &mut want,
            &relax,
            RHO0,
            FORCE,
            Some(&noise),
        );
        let mut plain = g.clone();
        stream_collide::stream_collide(&grid, &solid, &g, &mut plain, &relax, RHO0, FORCE);
        assert_fluid_cells_close(
            &format!("thermal stream_collide {}", op.name()),
            grid,
            &solid,
            &want,
            &got,
            TOL,
        );
        let n = grid.cells();
        let noise_size = (0..19 * n)
            .filter(|k| !solid[k % n])
            .map(|k| (want[k] - plain[k]).abs())
            .fold(0.0, f64::max);
        assert!(
            noise_size > 1e-3,
            "{}: the noise is only {noise_size}",
            op.name()
        );
        device = gpu.into_device();
    }
}

/// The initial uniform flow, built on the GPU direction by direction, equals the CPU's
/// equilibrium populations rounded to f32 (half an f32 ulp of values below 0.4: 3e-8 at most),
/// with zeros in the solid cells.
#[test]
fn a_uniform_flow_set_on_the_gpu_equals_the_cpu_equilibrium() {
    use ciliasim::fluid::cpu::CpuFluid;
    let Some(device) = gpu_or_skip("uniform flow parity") else {
        return;
    };
    let (layout, solid, _) = scene();
    let relax = Relaxation::from(operators()[0]);
    let u = [0.01, -0.003, 0.002];
    let mut gpu =
        GpuFluid::with_device(device, setup(&layout, &solid, relax)).expect("GPU backend");
    gpu.set_uniform_flow(u).expect("uniform flow");
    let mut cpu = CpuFluid::<f64>::new(setup(&layout, &solid, relax)).expect("CPU backend");
    cpu.set_uniform_flow(u).expect("uniform flow");
    let at = population_index(layout.grid);
    assert_close(
        "uniform flow",
        &cpu.populations().expect("CPU populations"),
        &gpu.populations().expect("GPU populations"),
        TOL,
        at,
    );
}

/// The stream-collide with 16-bit storage against its CPU twin in f64, from the same stored
/// inputs (the GPU's own read-back of what it stored). The outputs are rounded to f16 times 2^12
/// when stored: the deviations here reach 0.05 w_0 = 0.017, 68 once scaled, where f16 values are
/// 2^-4 apart, so the rounding is at most half that over 4096, 7.6e-6, plus the f32 round-off of
/// the kernel (3e-8). A wrong index, weight or scale is off by 1e-3 or more.
#[test]
fn stream_collide_with_16_bit_storage_matches_its_cpu_twin() {
    use ciliasim::fluid::gpu::Storage;
    let Some(mut device) = gpu_or_skip("16-bit stream_collide parity") else {
        return;
    };
    assert!(
        device.has_shader_f16(),
        "the adapter lacks shader-f16 (lavapipe and current GPUs have it)"
    );
    let (layout, solid, _) = scene();
    let grid = layout.grid;
    let tol = 7.7e-6;
    for op in operators() {
        let relax = Relaxation::from(op);
        let mut gpu = GpuFluid::with_storage(device, setup(&layout, &solid, relax), Storage::F16)
            .expect("GPU backend with 16-bit storage");
        gpu.set_populations(&random_populations(grid.cells(), 0.05, 17))
            .expect("upload");
        let g = gpu.populations().expect("the stored inputs");
        gpu.run_kernels(&[Kernel::StreamCollide])
            .expect("stream_collide");
        let got = gpu.populations().expect("read back");
        let mut want = g.clone();
        stream_collide::stream_collide(&grid, &solid, &g, &mut want, &relax, RHO0, FORCE);
        assert_fluid_cells_close(
            &format!("16-bit stream_collide {}", op.name()),
            grid,
            &solid,
            &want,
            &got,
            tol,
        );
        device = gpu.into_device();
    }
}
