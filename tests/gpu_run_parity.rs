//! A whole run through the stepper on the GPU backend (`--backend gpu`) agrees with the CPU
//! backend: the initial flow handed over with `set_populations`, a moving wall, an oscillating
//! body force and a fixed cylinder all reach the GPU the way they reach the CPU.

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
    let plan = Plan::from_scene(&SceneSource::parse(SCENE, "parity.toml").expect("parses"))
        .expect("valid");
    let mut runs = Vec::new();
    for choice in [BackendChoice::Cpu, BackendChoice::Gpu] {
        let fluid = open_backend(&plan, choice).expect("backend opens");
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
    // Both backends run in f32 here; differences are the reordering of f32 sums, measured at a
    // few 1e-6 of max|u| in tests/gpu_scene_parity.rs, so 1e-4 max|u| has ample margin and still
    // fails on any missing input (a lost wall speed or force changes u at 1e-1 max|u|).
    assert!(
        worst <= 1e-4 * umax,
        "worst velocity difference {worst:e} against max|u| {umax:e}"
    );
    let worst_rho = cpu
        .density
        .iter()
        .zip(&gpu.density)
        .map(|(a, b)| (a - b).abs())
        .fold(0.0f64, f64::max);
    assert!(worst_rho < 1e-6, "worst density difference {worst_rho:e}");
}
