//! The coupled scene of one actuated cilium and one free particle gives the same motion on the
//! GPU backend (moving links, node changes and the read-back of their forces through the staging
//! ring, on lavapipe in CI) as on the CPU backend in f32, after more than one beat.

mod gpu_support;

use ciliasim::scene::plan::BackendChoice;
use ciliasim::scene::{Plan, SceneSource};
use ciliasim::sim::{Simulation, open_backend};

/// configs/cilium_particle.toml, shortened to 1.2 beats (the period is 500 steps at Sp = 3).
const SCENE: &str = r#"
[domain]
size = [24, 28, 24]
periodic = ["x", "z"]
[fluid]
precision = "f32"
[cilia]
pattern = { count = [1, 1], spacing = 24.0, origin = [8.0, 0.0, 12.0] }
length = 16.0
width = 4.0
[actuation]
sperm_number = 3.0
amplitude = 1.0
[[particle]]
center = [17.0, 12.0, 12.0]
radius = 4.0
[run]
periods = 1.2
[output]
every = 0
"#;

struct Outcome {
    tip: Vec<f64>,
    center: [f64; 3],
    velocity: Vec<[f64; 3]>,
    covered_changes: usize,
}

fn run(plan: &Plan, choice: BackendChoice) -> Outcome {
    run_overlapped(plan, choice, None)
}

/// [`run`], with the GPU's overlap of the host's work and the stream-collide set when given.
fn run_overlapped(plan: &Plan, choice: BackendChoice, overlap: Option<bool>) -> Outcome {
    let fluid = open_backend(plan, choice).expect("backend opens");
    let mut sim = Simulation::new(plan.clone(), fluid).expect("builds");
    if let Some(overlap) = overlap {
        let fluid = sim.fluid_mut();
        assert!(fluid.gpu_mut().is_some(), "the GPU backend");
        assert!(fluid.overlaps(), "coupled GPU steps overlap by default");
        fluid.set_overlap(overlap);
        assert_eq!(fluid.overlaps(), overlap);
    }
    let mut covered_changes = 0;
    for _ in 0..plan.steps {
        sim.step().expect("stable");
        let s = sim.coupling_stats().expect("coupled");
        covered_changes += s.covered_now + s.uncovered_now;
    }
    let solids = sim.solids().expect("bodies");
    let tip = solids.tip_positions();
    let center = solids.particle_states()[0].center.to_array();
    let velocity = sim.fields().expect("fields").velocity;
    Outcome {
        tip,
        center,
        velocity,
        covered_changes,
    }
}

/// The largest fluid speed of the CPU run, and the largest differences of the two runs' fluid
/// velocities and particle centres.
fn differences(cpu: &Outcome, gpu: &Outcome) -> (f64, f64, f64) {
    let umax = cpu
        .velocity
        .iter()
        .flatten()
        .fold(0.0f64, |m, v| m.max(v.abs()));
    let worst_u = cpu
        .velocity
        .iter()
        .flatten()
        .zip(gpu.velocity.iter().flatten())
        .map(|(a, b)| (a - b).abs())
        .fold(0.0f64, f64::max);
    let worst_center = (0..3)
        .map(|a| (cpu.center[a] - gpu.center[a]).abs())
        .fold(0.0f64, f64::max);
    (umax, worst_u, worst_center)
}

#[test]
fn a_coupled_run_on_the_gpu_matches_the_cpu_run_after_a_beat() {
    if gpu_support::gpu_or_skip("a_coupled_run_on_the_gpu_matches_the_cpu_run_after_a_beat")
        .is_none()
    {
        return;
    }
    let plan = Plan::from_scene(&SceneSource::parse(SCENE, "parity.toml").expect("parses"))
        .expect("valid");
    let cpu = run(&plan, BackendChoice::Cpu);
    let gpu = run(&plan, BackendChoice::Gpu);
    let (umax, worst_u, worst_center) = differences(&cpu, &gpu);
    let worst_tip = cpu
        .tip
        .iter()
        .zip(&gpu.tip)
        .map(|(a, b)| (a - b).abs())
        .fold(0.0f64, f64::max);
    println!(
        "after {} steps: velocity {worst_u:.2e} of max|u| {umax:.2e}, tip {worst_tip:.2e}, \
         particle centre {worst_center:.2e}; {} node changes on the CPU, {} on the GPU",
        plan.steps, cpu.covered_changes, gpu.covered_changes
    );
    assert!(
        cpu.covered_changes > 0,
        "the beat should cover and uncover cells"
    );
    // Both backends run f32 populations; they differ in the order of f32 sums, a relative 1e-7 a
    // step, and the coupled run feeds each step's differences into the next through the bodies.
    // A slow, viscous beat does not amplify them much: measured 1.2e-6 max|u| and 1e-8 cells on
    // lavapipe. A lost node change or link moves the tip by 1e-2 cells and the flow by 1e-1
    // max|u|; 1e-4 max|u| and 1e-5 cells leave a hundredfold margin and still catch it.
    assert!(
        worst_u <= 1e-4 * umax,
        "worst velocity difference {worst_u:e} against max|u| {umax:e}"
    );
    assert!(worst_tip < 1e-5, "tip positions differ by {worst_tip:e}");
    assert!(
        worst_center < 1e-5,
        "particle centres differ by {worst_center:e}"
    );
}

/// A free particle settling under gravity through a thermal fluid, in a fully periodic box: the
/// gravity balance (a body force re-set on the backend as the covered cells change) and the
/// thermal draws of every coupled step reach the GPU as they reach the CPU. The thermal speed
/// sqrt(kT / rho) = 3e-3 is larger than the settling speed, so a step drawn with a wrong key, or
/// a balance not applied, would move the particle by 1e-3 cells and the flow by the thermal speed.
#[test]
fn a_thermal_settling_particle_on_the_gpu_matches_the_cpu_run() {
    if gpu_support::gpu_or_skip("a_thermal_settling_particle_on_the_gpu_matches_the_cpu_run")
        .is_none()
    {
        return;
    }
    let scene = r#"
[domain]
size = [16, 16, 16]
periodic = ["x", "y", "z"]
[fluid]
precision = "f32"
kt = 1e-5
noise_seed = 21
[[particle]]
center = [8.3, 8.6, 7.9]
radius = 4.0
density = 2.0
[gravity]
g = [0.0, -1e-4, 0.0]
[run]
steps = 300
[output]
every = 0
"#;
    let plan = Plan::from_scene(&SceneSource::parse(scene, "thermal_parity.toml").expect("parses"))
        .expect("valid");
    let cpu = run(&plan, BackendChoice::Cpu);
    let gpu = run(&plan, BackendChoice::Gpu);
    let (umax, worst_u, worst_center) = differences(&cpu, &gpu);
    println!(
        "after {} steps: velocity {worst_u:.2e} of max|u| {umax:.2e}, particle centre \
         {worst_center:.2e}; {} node changes on the CPU, {} on the GPU",
        plan.steps, cpu.covered_changes, gpu.covered_changes
    );
    // The same bounds as the beating cilium's above, for the same reason: f32 sums in another
    // order, fed back through the body for 300 steps.
    assert!(
        worst_u <= 1e-4 * umax,
        "worst velocity difference {worst_u:e} against max|u| {umax:e}"
    );
    assert!(
        worst_center < 1e-5,
        "particle centres differ by {worst_center:e}"
    );
}

/// The GPU overlaps the host's work on a step's forces (spreading, the solid substeps, the next
/// links) with that step's stream-collide, by submitting the stream-collide apart from the links
/// and their read-back. The device runs the same kernels in the same order either way, so the
/// overlapped run and the one-submission run agree to the bit: fluid, tip and particle, over
/// 300 steps of the cilium and particle scene (node changes included).
#[test]
fn the_overlapped_coupled_step_gives_the_one_submission_step_bit_for_bit() {
    let test = "the_overlapped_coupled_step_gives_the_one_submission_step_bit_for_bit";
    if gpu_support::gpu_or_skip(test).is_none() {
        return;
    }
    let mut plan = Plan::from_scene(&SceneSource::parse(SCENE, "overlap.toml").expect("parses"))
        .expect("valid");
    plan.steps = 300;
    let state = |o: Outcome| -> Vec<f64> {
        let mut v = o.tip;
        v.extend(o.center);
        v.extend(o.velocity.iter().flatten());
        v
    };
    let overlapped = run_overlapped(&plan, BackendChoice::Gpu, Some(true));
    assert!(
        overlapped.covered_changes > 0,
        "the run should cover and uncover cells"
    );
    let overlapped = state(overlapped);
    let single = state(run_overlapped(&plan, BackendChoice::Gpu, Some(false)));
    let differing = overlapped
        .iter()
        .zip(&single)
        .filter(|(a, b)| a.to_bits() != b.to_bits())
        .count();
    assert_eq!(
        differing,
        0,
        "{differing} of {} values differ",
        single.len()
    );
}
