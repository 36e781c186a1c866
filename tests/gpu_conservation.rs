//! Invariants and limits of the GPU backend: mass conservation in f32 over 10,000 steps, a grid
//! larger than one storage binding (split populations, 140^3 on lavapipe) against CPU f32, a grid
//! too large for the adapter refused with OutOfMemory, and the adapter report.

mod gpu_support;

use ciliasim::fluid::cpu::CpuFluid;
use ciliasim::fluid::geometry::Shape;
use ciliasim::fluid::gpu::{GpuFluid, PopulationLayout, list_adapters};
use ciliasim::fluid::links::{Layout, build_static_walls};
use ciliasim::fluid::{Collision, FluidError, FluidSetup, FluidSolver, Grid, Relaxation};
use gpu_support::{assert_close, gpu_or_skip, random_populations};

fn periodic(grid: Grid, collision: Collision, force: [f64; 3]) -> FluidSetup {
    FluidSetup {
        grid,
        solid: vec![false; grid.cells()],
        relaxation: Relaxation::from(collision),
        rho0: 1.0,
        body_force: force,
    }
}

fn mass(g: &[f64], cells: usize) -> f64 {
    cells as f64 + g.iter().sum::<f64>()
}

/// Collision conserves mass exactly in exact arithmetic and streaming only moves populations, so
/// in f32 the total mass changes only by round-off. Each step rounds each of the 19 n stored
/// deviations by at most 2^-24 |g| (|g| <= w eps ~ 1e-3 at the start and decaying), unbiased
/// round-to-nearest, so after N steps the drift is a random walk of size about
/// 2^-24 * 1e-3 * sqrt(19 n N) ~ 1.7e-6 for n = 16^3, N = 10^4; adding the rounding inside the
/// collision (a few operations per population) gives ~1e-5. Measured on lavapipe: 7e-7. The bound
/// 1e-4 on the total mass of 4096 (relative 2.4e-8) allows a margin of 10 over the estimate; a
/// systematic leak of one ulp per cell per step would give 2^-24 * 1e-3 * 19 n N ~ 5e-2 and fail it.
#[test]
fn mass_is_conserved_over_ten_thousand_f32_steps_in_a_periodic_box() {
    let Some(device) = gpu_or_skip("mass conservation") else {
        return;
    };
    let grid = Grid::new(16, 16, 16);
    let mut gpu = GpuFluid::with_device(
        device,
        periodic(grid, Collision::Bgk { tau: 0.7 }, [0.0; 3]),
    )
    .expect("GPU");
    let g0 = random_populations(grid.cells(), 0.02, 99);
    gpu.set_populations(&g0).expect("upload");
    let m0 = mass(&gpu.populations().expect("read"), grid.cells());
    let mut worst: f64 = 0.0;
    for _ in 0..10 {
        gpu.steps(1000).expect("steps");
        let m = mass(&gpu.populations().expect("read"), grid.cells());
        assert!(m.is_finite(), "mass became {m}");
        worst = worst.max((m - m0).abs());
    }
    eprintln!("mass drift over 10^4 steps: {worst:.3e} of {m0} (bound 1e-4)");
    assert!(
        worst < 1e-4,
        "mass drifted by {worst:.3e}, more than the f32 round-off bound 1e-4"
    );
}

/// 140^3 populations (2 x 208 MB) exceed lavapipe's 128 MiB storage binding, so they are split;
/// three steps with a sphere and a body force must agree with the CPU f32 backend everywhere.
/// Same-precision round-off after three steps stays below 1e-8 (see gpu_kernel_parity.rs).
#[test]
fn a_grid_larger_than_one_storage_binding_runs_split_and_matches_cpu_f32() {
    let Some(device) = gpu_or_skip("140^3 split lattice") else {
        return;
    };
    let layout = Layout::new([140, 140, 140], [true; 3], [[[0.0; 3]; 2]; 3]);
    let walls = build_static_walls(
        &layout,
        &[Shape::Sphere {
            center: [70.0, 70.0, 70.0],
            radius: 12.0,
        }],
    );
    let setup = FluidSetup {
        solid: walls.solid,
        ..periodic(
            layout.grid,
            Collision::Trt {
                tau: 0.8,
                magic: 0.1875,
            },
            [1e-5, 2e-6, 0.0],
        )
    };
    let mut gpu =
        GpuFluid::with_device(device, setup.clone()).expect("140^3 should fit when split");
    let binding = gpu.adapter_info().clone();
    eprintln!("140^3 on {binding}: {:?}", gpu.layout());
    let mut cpu = CpuFluid::<f32>::new(setup).expect("CPU");
    for s in [&mut gpu as &mut dyn FluidSolver, &mut cpu] {
        s.set_links(&walls.links).expect("links");
        for _ in 0..3 {
            s.step().expect("step");
        }
    }
    let (a, b) = (
        cpu.fields().expect("cpu fields"),
        gpu.fields().expect("gpu fields"),
    );
    let flat = |v: &[[f64; 3]]| v.iter().flatten().copied().collect::<Vec<f64>>();
    let grid = layout.grid;
    assert_close(
        "140^3 velocity",
        &flat(&a.velocity),
        &flat(&b.velocity),
        1e-8,
        |k| format!("cell {} {:?} axis {}", k / 3, grid.coords(k / 3), k % 3),
    );
    assert_close("140^3 density", &a.density, &b.density, 1e-8, |k| {
        format!("cell {k} {:?}", grid.coords(k))
    });
}

/// A lattice whose single direction exceeds the adapter's storage binding cannot be split further.
#[test]
fn a_grid_beyond_the_adapters_bindings_is_refused_with_out_of_memory() {
    let Some(device) = gpu_or_skip("out of memory") else {
        return;
    };
    let per_binding = device
        .limits()
        .max_storage_buffer_binding_size
        .min(device.limits().max_buffer_size);
    let nx = (per_binding / 4 / (64 * 64) + 1) as usize;
    if nx * 64 * 64 > 1 << 27 {
        eprintln!(
            "SKIPPED out of memory: this adapter's bindings ({per_binding} bytes) need a grid too large for a test"
        );
        return;
    }
    let grid = Grid::new(nx, 64, 64);
    assert!(PopulationLayout::plan(&grid, &device.limits().into()).is_err());
    match GpuFluid::with_device(
        device,
        periodic(grid, Collision::Bgk { tau: 1.0 }, [0.0; 3]),
    ) {
        Err(
            e @ FluidError::OutOfMemory {
                cells,
                needed,
                available,
            },
        ) => {
            eprintln!("refused as expected: {e}");
            assert_eq!(cells, grid.cells());
            assert_eq!(needed, grid.population_bytes(4));
            assert!(available < needed);
        }
        Err(other) => panic!("expected OutOfMemory, got {other}"),
        Ok(_) => panic!(
            "a grid of {} cells should not fit bindings of {per_binding} bytes",
            grid.cells()
        ),
    }
}

#[test]
fn the_backend_reports_its_adapter() {
    let Some(device) = gpu_or_skip("adapter report") else {
        return;
    };
    let gpu = GpuFluid::with_device(
        device,
        periodic(Grid::new(4, 4, 4), Collision::Bgk { tau: 1.0 }, [0.0; 3]),
    )
    .expect("GPU");
    let info = gpu.adapter_info();
    assert!(!info.name.is_empty() && !info.backend.is_empty());
    assert!(gpu.describe().contains(&info.name));
    let all = list_adapters();
    assert!(
        all.iter().any(|a| a.name == info.name),
        "the open adapter should be listed: {all:?}"
    );
    for a in &all {
        eprintln!("adapter: {a} software={}", a.software);
    }
    let l = gpu.device().limits();
    eprintln!(
        "limits: storage binding {} bytes, buffer {} bytes, {} storage buffers per stage",
        l.max_storage_buffer_binding_size,
        l.max_buffer_size,
        l.max_storage_buffers_per_shader_stage
    );
}

/// Many steps encoded in one submission (what `GpuFluid::steps` and the benches use) must give
/// bit for bit what one submission per step gives: wgpu must order the dispatches with barriers.
#[test]
fn batched_steps_equal_one_submission_per_step_bit_for_bit() {
    let Some(device) = gpu_or_skip("batched steps") else {
        return;
    };
    let layout = Layout::new([8, 10, 6], [true, false, true], [[[0.01, 0.0, 0.0]; 2]; 3]);
    let walls = build_static_walls(
        &layout,
        &[Shape::Sphere {
            center: [4.0, 5.0, 3.0],
            radius: 2.2,
        }],
    );
    let setup = FluidSetup {
        solid: walls.solid,
        ..periodic(
            layout.grid,
            Collision::Ladd {
                lambda_shear: -1.4,
                lambda_bulk: -1.0,
            },
            [1e-5, 0.0, 0.0],
        )
    };
    let mut one = GpuFluid::with_device(device, setup.clone()).expect("GPU");
    one.set_links(&walls.links).expect("links");
    for _ in 0..40 {
        one.step().expect("step");
    }
    let mut batched = GpuFluid::with_device(one.device().clone(), setup).expect("GPU");
    batched.set_links(&walls.links).expect("links");
    batched.steps(40).expect("steps");
    let (a, b) = (
        one.populations().expect("read"),
        batched.populations().expect("read"),
    );
    assert_close("batched vs single steps", &a, &b, 0.0, |k| {
        format!("population {k}")
    });
}

/// Past 65535 workgroups of 64 threads (4.19 million cells) the dispatch spreads over two
/// dimensions. 168^3 cells (4.7 million, three population buffers on lavapipe) at rest under a
/// body force F must all reach the same velocity: after k steps j* = k F in every cell, so
/// u = (j* - F/2) / rho = 1.5 F at k = 2 with rho = 1. A cell that no thread updated stays at rest.
#[test]
fn every_cell_of_a_grid_beyond_one_dispatch_dimension_is_updated() {
    let Some(device) = gpu_or_skip("two-dimensional dispatch") else {
        return;
    };
    let force = 1e-5;
    let grid = Grid::new(168, 168, 168);
    let setup = periodic(grid, Collision::Bgk { tau: 0.9 }, [force, 0.0, 0.0]);
    let mut gpu = GpuFluid::with_device(device, setup).expect("168^3 should fit when split");
    eprintln!("168^3: {:?}", gpu.layout());
    gpu.steps(2).expect("steps");
    let f = gpu.fields().expect("fields");
    // f32 rounding of j and rho: a few ulp of F.
    let bad: Vec<usize> = (0..grid.cells())
        .filter(|&c| {
            (f.velocity[c][0] - 1.5 * force).abs() > 1e-3 * force || f.velocity[c][1] != 0.0
        })
        .collect();
    assert!(
        bad.is_empty(),
        "{} cells did not reach u = 1.5 F; first: {:?}",
        bad.len(),
        bad.iter()
            .take(5)
            .map(|&c| (grid.coords(c), f.velocity[c]))
            .collect::<Vec<_>>()
    );
}
