//! One lattice streamed in place (`fluid.streaming = "in-place"`, the AA pattern) gives the
//! values of two lattices to the bit, on lavapipe in CI: the same f32 (or 16-bit) arithmetic
//! reaches every f*_i(x) through another slot, so any difference is a slot read or written
//! wrongly, in the stream-collide of either arrangement, in the links, in the node changes, in the
//! fields or in the alignment before a read-back.
//!
//! Each scene runs an odd number of steps, so that the lattice is swapped when the fields are
//! read, then its populations are read (which aligns it) and it runs on for an even number of
//! steps from there, so that an aligned lattice after an odd step count is covered too.

mod gpu_support;

use ciliasim::fluid::gpu::Streaming;
use ciliasim::scene::plan::BackendChoice;
use ciliasim::scene::{Plan, SceneSource};
use ciliasim::sim::{Simulation, open_backend};

/// configs/cilium_particle.toml, shortened: one beating cilium and a free particle, with walls
/// (fixed links), moving links and node changes every few steps.
const COUPLED: &str = r#"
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
steps = 1
[output]
every = 0
"#;

/// A sphere held fixed in a periodic box driven by a body force, with thermal noise: links of
/// every q on both sides of 1/2, with and without an upstream fluid cell, and a wrap through
/// every face.
const SPHERE: &str = r#"
[domain]
size = [14, 12, 10]
periodic = ["x", "y", "z"]
[fluid]
tau = 0.7
collision = "trt"
precision = "f32"
body_force = [2e-5, 1e-5, -5e-6]
kt = 1e-6
noise_seed = 5
[[obstacle]]
kind = "sphere"
center = [6.3, 5.8, 4.6]
radius = 3.2
[run]
steps = 1
[output]
every = 0
"#;

/// What a run leaves to compare: fields, fluid populations, and the bodies' positions.
#[derive(Debug, PartialEq)]
struct State {
    density: Vec<f64>,
    velocity: Vec<[f64; 3]>,
    /// Every population of every fluid cell. Those of solid cells are left out: neither scheme
    /// reads them where no link wrote them, and they hold whatever their slot held last.
    fluid_populations: Vec<f64>,
    bodies: Vec<f64>,
}

fn state(sim: &mut Simulation) -> State {
    let f = sim.fields().expect("fields read back");
    let solid = sim.fluid().solid().to_vec();
    let g = sim
        .fluid_mut()
        .populations()
        .expect("populations read back");
    let n = solid.len();
    let fluid_populations = (0..g.len())
        .filter(|k| !solid[k % n])
        .map(|k| g[k])
        .collect();
    let bodies = sim.solids().map_or_else(Vec::new, |s| {
        let mut b = s.tip_positions();
        for p in s.particle_states() {
            b.extend(p.center.to_array());
        }
        b
    });
    State {
        density: f.density,
        velocity: f.velocity,
        fluid_populations,
        bodies,
    }
}

/// The states after `first` steps (odd) and after `first + then` steps, and the count of the
/// cells bodies covered or uncovered on the way.
fn run(plan: &Plan, streaming: Streaming, first: u64, then: u64) -> ([State; 2], usize) {
    let mut plan = plan.clone();
    plan.streaming = streaming;
    let fluid = open_backend(&plan, BackendChoice::Gpu).expect("the GPU backend opens");
    let mut sim = Simulation::new(plan, fluid).expect("builds");
    let mut changes = 0;
    let mut step = |sim: &mut Simulation| {
        sim.step().expect("stable");
        if let Some(s) = sim.coupling_stats() {
            changes += s.covered_now + s.uncovered_now;
        }
    };
    for _ in 0..first {
        step(&mut sim);
    }
    let a = state(&mut sim);
    for _ in 0..then {
        step(&mut sim);
    }
    ([a, state(&mut sim)], changes)
}

fn plan_of(scene: &str, precision: Option<&str>) -> Plan {
    let text = match precision {
        Some(p) => scene.replace("precision = \"f32\"", &format!("precision = \"{p}\"")),
        None => scene.to_string(),
    };
    Plan::from_scene(&SceneSource::parse(&text, "in_place.toml").expect("parses")).expect("valid")
}

/// The index and the two values of the first difference, for the failure message.
fn first_difference(a: &[f64], b: &[f64]) -> Option<(usize, f64, f64)> {
    a.iter()
        .zip(b)
        .enumerate()
        .find(|(_, (x, y))| x.to_bits() != y.to_bits())
        .map(|(k, (x, y))| (k, *x, *y))
}

fn assert_same(what: &str, two: &State, one: &State) {
    assert_eq!(
        two.fluid_populations.len(),
        one.fluid_populations.len(),
        "{what}: the two runs have different fluid cells"
    );
    if let Some(d) = first_difference(&two.fluid_populations, &one.fluid_populations) {
        panic!(
            "{what}: fluid population {} is {:e} with two lattices, {:e} in place",
            d.0, d.1, d.2
        );
    }
    if let Some(d) = first_difference(&two.density, &one.density) {
        panic!(
            "{what}: density of cell {} is {:e} against {:e}",
            d.0, d.1, d.2
        );
    }
    let (u2, u1): (Vec<f64>, Vec<f64>) = (
        two.velocity.iter().flatten().copied().collect(),
        one.velocity.iter().flatten().copied().collect(),
    );
    if let Some(d) = first_difference(&u2, &u1) {
        panic!(
            "{what}: velocity component {} is {:e} against {:e}",
            d.0, d.1, d.2
        );
    }
    if let Some(d) = first_difference(&two.bodies, &one.bodies) {
        panic!(
            "{what}: body coordinate {} is {:e} against {:e}",
            d.0, d.1, d.2
        );
    }
}

/// Runs `scene` both ways and holds them equal; returns the node changes of the run (`None`
/// when the test is skipped).
fn check(test: &str, scene: &str, precision: Option<&str>, first: u64, then: u64) -> Option<usize> {
    gpu_support::gpu_or_skip(test)?;
    let plan = plan_of(scene, precision);
    let (two, changes) = run(&plan, Streaming::TwoLattices, first, then);
    let (one, _) = run(&plan, Streaming::InPlace, first, then);
    let umax = two[1]
        .velocity
        .iter()
        .flatten()
        .fold(0.0f64, |m, v| m.max(v.abs()));
    println!("{test}: max|u| {umax:.2e} after {} steps", first + then);
    assert!(umax > 0.0, "the flow should move");
    assert_same(&format!("after {first} steps"), &two[0], &one[0]);
    assert_same(&format!("after {} steps", first + then), &two[1], &one[1]);
    Some(changes)
}

/// The coupled checks cover the node changes only if the beat covered and uncovered cells in the
/// steps compared.
fn assert_changes(changes: Option<usize>) {
    if let Some(c) = changes {
        assert!(
            c > 0,
            "the beat should cover and uncover cells within the steps compared"
        );
    }
}

#[test]
fn a_coupled_run_in_place_gives_the_two_lattice_run_bit_for_bit() {
    let changes = check(
        "a_coupled_run_in_place_gives_the_two_lattice_run_bit_for_bit",
        COUPLED,
        None,
        61,
        40,
    );
    assert_changes(changes);
}

#[test]
fn a_thermal_flow_past_a_sphere_in_place_gives_the_two_lattice_run_bit_for_bit() {
    check(
        "a_thermal_flow_past_a_sphere_in_place_gives_the_two_lattice_run_bit_for_bit",
        SPHERE,
        None,
        31,
        20,
    );
}

/// 16-bit storage converts on every load and store; in place it does so at other addresses.
/// (An adapter without shader-f16 fails to open the backend, with that reason: lavapipe, CI's
/// adapter, has it.)
#[test]
fn a_16_bit_coupled_run_in_place_gives_the_two_lattice_run_bit_for_bit() {
    let changes = check(
        "a_16_bit_coupled_run_in_place_gives_the_two_lattice_run_bit_for_bit",
        COUPLED,
        Some("f16"),
        61,
        40,
    );
    assert_changes(changes);
}

/// Populations written into a swapped lattice (as a checkpoint's load or an initial flow writes
/// them) land where a two-lattice run holds them: the lattice is aligned first, then written,
/// and the next step starts from aligned after an odd step count. Both runs take the two-lattice
/// run's populations after 7 steps and go on for 6; the fluid must agree bit for bit.
#[test]
fn populations_written_into_a_swapped_lattice_continue_the_two_lattice_run_bit_for_bit() {
    let test =
        "populations_written_into_a_swapped_lattice_continue_the_two_lattice_run_bit_for_bit";
    if gpu_support::gpu_or_skip(test).is_none() {
        return;
    }
    let plan = plan_of(SPHERE, None);
    let open = |streaming: Streaming| {
        let mut plan = plan.clone();
        plan.streaming = streaming;
        let fluid = open_backend(&plan, BackendChoice::Gpu).expect("the GPU backend opens");
        Simulation::new(plan, fluid).expect("builds")
    };
    let (mut two, mut one) = (open(Streaming::TwoLattices), open(Streaming::InPlace));
    for _ in 0..7 {
        two.step().expect("stable");
        one.step().expect("stable");
    }
    let g = two.fluid_mut().populations().expect("read back");
    // Perturbed, so that the write is seen: one lattice left as it was would not match.
    let g: Vec<f64> = g
        .iter()
        .enumerate()
        .map(|(k, v)| v + 1e-6 * ((k % 7) as f64 - 3.0))
        .collect();
    two.fluid_mut().set_populations(&g).expect("written");
    one.fluid_mut().set_populations(&g).expect("written");
    for _ in 0..6 {
        two.step().expect("stable");
        one.step().expect("stable");
    }
    assert_same(
        "6 steps after the write",
        &state(&mut two),
        &state(&mut one),
    );
}
