//! A whole run through the stepper on the GPU backend (`--backend gpu`) agrees with the CPU
//! backend: the initial flow handed over with `set_populations`, a moving wall, an oscillating
//! body force and a fixed cylinder all reach the GPU the way they reach the CPU; once with TRT and
//! once with MRT, whose rates travel in their own uniform fields.

mod gpu_support;

use ciliasim::scene::plan::BackendChoice;
use ciliasim::scene::{Plan, SceneSource};
use ciliasim::sim::{Simulation, open_backend};

const SCENE: &str = r#"
[domain]
size = [16, 12, 8]
[fluid]
tau = 0.9
collision = "trt"
precision = "f32"
initial_velocity = [0.004, 0.0, 0.001]
body_force = [2e-6, 0.0, 0.0]
body_force_omega = 0.02
[[wall]]
face = "y+"
velocity = [0.0, 0.0, 0.005]
[[obstacle]]
kind = "cylinder"
center = [8.0, 6.0, 4.0]
axis = [0.0, 0.0, 1.0]
radius = 2.5
"#;

#[test]
fn a_gpu_run_with_every_fluid_input_matches_the_cpu_run() {
    if gpu_support::gpu_or_skip("a_gpu_run_with_every_fluid_input_matches_the_cpu_run").is_none() {
        return;
    }
    check_run_parity(SCENE);
}

#[test]
fn a_gpu_mrt_run_with_every_fluid_input_matches_the_cpu_run() {
    if gpu_support::gpu_or_skip("a_gpu_mrt_run_with_every_fluid_input_matches_the_cpu_run")
        .is_none()
    {
        return;
    }
    // Rates away from the defaults, so that a rate lost or swapped on the way shows.
    check_run_parity(&SCENE.replace(
        "collision = \"trt\"",
        "collision = \"mrt\"\nmrt_s_e = 1.3\nmrt_s_q = 1.1\nmrt_s_pi = 1.5\nmrt_s_m = 1.7",
    ));
}

/// With thermal fluctuations both backends draw the same noise step after step: the thermal
/// velocities (sqrt(kT / rho) = 3e-3, as large as the flow) agree as closely as the flow does
/// without them, and a step drawn with a stale or wrong key would differ by the thermal speed.
#[test]
fn a_gpu_run_with_thermal_fluctuations_matches_the_cpu_run() {
    if gpu_support::gpu_or_skip("a_gpu_run_with_thermal_fluctuations_matches_the_cpu_run").is_none()
    {
        return;
    }
    check_run_parity(&SCENE.replace(
        "collision = \"trt\"",
        "collision = \"trt\"\nkt = 1e-5\nnoise_seed = 4",
    ));
}

fn plan_of(text: &str) -> Plan {
    Plan::from_scene(&SceneSource::parse(text, "parity.toml").expect("parses")).expect("valid")
}

/// 200 steps of `cpu_plan` on the CPU backend and of `gpu_plan` on the GPU backend: the worst
/// velocity difference over the CPU run's max|u|, and the worst density difference.
fn compare_runs(cpu_plan: &Plan, gpu_plan: &Plan) -> (f64, f64) {
    let mut runs = Vec::new();
    for (plan, choice) in [
        (cpu_plan, BackendChoice::Cpu),
        (gpu_plan, BackendChoice::Gpu),
    ] {
        let fluid = open_backend(plan, choice).expect("backend opens");
        let mut sim = Simulation::new(plan.clone(), fluid).expect("builds");
        for _ in 0..200 {
            sim.step().expect("stable");
        }
        runs.push(sim.diagnostics().expect("finite").1);
    }
    let (cpu, gpu) = (&runs[0], &runs[1]);
    let umax = cpu
        .velocity
        .iter()
        .flatten()
        .fold(0.0f64, |m, v| m.max(v.abs()));
    let worst = cpu
        .velocity
        .iter()
        .flatten()
        .zip(gpu.velocity.iter().flatten())
        .map(|(a, b)| (a - b).abs())
        .fold(0.0f64, f64::max);
    let worst_rho = cpu
        .density
        .iter()
        .zip(&gpu.density)
        .map(|(a, b)| (a - b).abs())
        .fold(0.0f64, f64::max);
    println!(
        "{}: worst velocity difference {:.2e} of max|u| {umax:.3e}, density {worst_rho:.2e}",
        cpu_plan.collision.name(),
        worst / umax
    );
    (worst / umax, worst_rho)
}

/// 200 steps of `scene` on the CPU and on the GPU backend, both f32, compared cell by cell.
fn check_run_parity(scene: &str) {
    let plan = plan_of(scene);
    let (worst, worst_rho) = compare_runs(&plan, &plan);
    // Both backends run in f32 here; differences are the reordering of f32 sums, measured at a
    // few 1e-6 of max|u| in tests/gpu_scene_parity.rs, so 1e-4 max|u| has ample margin and still
    // fails on any missing input (a lost wall speed or force changes u at 1e-1 max|u|).
    assert!(
        worst <= 1e-4,
        "worst velocity difference {worst:e} of max|u|"
    );
    assert!(worst_rho < 1e-6, "worst density difference {worst_rho:e}");
}

/// The same run with the GPU's populations stored in 16 bits, against the CPU in f32: what the
/// storage costs in accuracy, measured. Each stored deviation is rounded to f16 times 2^12 every
/// step; the flow's deviations (3 w c.u ~ 1e-3) are kept to about 2.4e-4 of themselves, 2e-7,
/// and the 19 of a cell add that into the velocity every step, a random walk over 200 steps
/// that the viscous decay bounds. Measured on lavapipe: 6.0e-4 of max|u| and 1.5e-6 in density;
/// the bounds 3e-3 and 5e-6 are five and three times that, while a storage that lost the scale
/// or the sign would be off by the whole flow.
#[test]
fn a_gpu_run_with_16_bit_storage_stays_close_to_the_f32_run() {
    if gpu_support::gpu_or_skip("a_gpu_run_with_16_bit_storage_stays_close_to_the_f32_run")
        .is_none()
    {
        return;
    }
    let cpu_plan = plan_of(SCENE);
    let gpu_plan = plan_of(&SCENE.replace("precision = \"f32\"", "precision = \"f16\""));
    let (worst, worst_rho) = compare_runs(&cpu_plan, &gpu_plan);
    assert!(
        worst <= 3e-3,
        "worst velocity difference {worst:e} of max|u|"
    );
    assert!(worst_rho < 5e-6, "worst density difference {worst_rho:e}");
}
