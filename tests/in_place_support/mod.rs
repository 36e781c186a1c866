//! Shared by the in-place tests (tests/gpu_in_place.rs, tests/fluid_in_place.rs): scenes, what a
//! run leaves to compare, and the comparison of a run in place with the two-lattice run, which
//! must agree to the bit. tests/coupled_overlap.rs runs its coupled scene as well.
#![allow(
    dead_code,
    reason = "each test binary uses its own subset of the helpers"
)]

use ciliasim::fluid::gpu::Streaming;
use ciliasim::scene::plan::BackendChoice;
use ciliasim::scene::{Plan, SceneSource};
use ciliasim::sim::{Simulation, open_backend};

/// configs/cilium_particle.toml, shortened: one beating cilium and a free particle, with walls
/// (fixed links), moving links and node changes every few steps.
pub const COUPLED: &str = r#"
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
pub const SPHERE: &str = r#"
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
pub struct State {
    pub density: Vec<f64>,
    pub velocity: Vec<[f64; 3]>,
    /// Every population of every fluid cell. Those of solid cells are left out: neither scheme
    /// reads them where no link wrote them, and they hold whatever their slot held last.
    pub fluid_populations: Vec<f64>,
    pub bodies: Vec<f64>,
}

pub fn state(sim: &mut Simulation) -> State {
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
pub fn run(
    plan: &Plan,
    backend: BackendChoice,
    streaming: Streaming,
    first: u64,
    then: u64,
) -> ([State; 2], usize) {
    let mut plan = plan.clone();
    plan.streaming = streaming;
    let fluid = open_backend(&plan, backend).expect("the backend opens");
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

pub fn plan_of(scene: &str, precision: Option<&str>) -> Plan {
    let text = match precision {
        Some(p) => scene.replace("precision = \"f32\"", &format!("precision = \"{p}\"")),
        None => scene.to_string(),
    };
    Plan::from_scene(&SceneSource::parse(&text, "in_place.toml").expect("parses")).expect("valid")
}

/// The index and the two values of the first difference, for the failure message.
pub fn first_difference(a: &[f64], b: &[f64]) -> Option<(usize, f64, f64)> {
    a.iter()
        .zip(b)
        .enumerate()
        .find(|(_, (x, y))| x.to_bits() != y.to_bits())
        .map(|(k, (x, y))| (k, *x, *y))
}

pub fn assert_same(what: &str, two: &State, one: &State) {
    assert_eq!(
        two.fluid_populations.len(),
        one.fluid_populations.len(),
        "{what}: the two runs have different fluid cells"
    );
    let flat = |v: &[[f64; 3]]| v.iter().flatten().copied().collect::<Vec<f64>>();
    let (u2, u1) = (flat(&two.velocity), flat(&one.velocity));
    for (name, a, b) in [
        (
            "fluid population",
            &two.fluid_populations,
            &one.fluid_populations,
        ),
        ("density of cell", &two.density, &one.density),
        ("velocity component", &u2, &u1),
        ("body coordinate", &two.bodies, &one.bodies),
    ] {
        if let Some((k, x, y)) = first_difference(a, b) {
            panic!("{what}: {name} {k} is {x:e} with two lattices, {y:e} in place");
        }
    }
}

/// Runs `scene` on `backend` both ways and holds them equal; returns the node changes of the
/// run.
pub fn check(
    test: &str,
    backend: BackendChoice,
    scene: &str,
    precision: Option<&str>,
    first: u64,
    then: u64,
) -> usize {
    let plan = plan_of(scene, precision);
    let (two, changes) = run(&plan, backend, Streaming::TwoLattices, first, then);
    let (one, _) = run(&plan, backend, Streaming::InPlace, first, then);
    let umax = two[1]
        .velocity
        .iter()
        .flatten()
        .fold(0.0f64, |m, v| m.max(v.abs()));
    println!("{test}: max|u| {umax:.2e} after {} steps", first + then);
    assert!(umax > 0.0, "the flow should move");
    assert_same(&format!("after {first} steps"), &two[0], &one[0]);
    assert_same(&format!("after {} steps", first + then), &two[1], &one[1]);
    changes
}

/// Populations written into a swapped lattice (as a checkpoint's load or an initial flow writes
/// them) land where a two-lattice run holds them: the lattice is aligned first, then written,
/// and the next step starts from aligned after an odd step count. Both runs take the two-lattice
/// run's populations after 7 steps, perturbed so that the write is seen, and go on for 6; the
/// fluid must agree bit for bit.
pub fn check_write(backend: BackendChoice, precision: Option<&str>) {
    let plan = plan_of(SPHERE, precision);
    let open = |streaming: Streaming| {
        let mut plan = plan.clone();
        plan.streaming = streaming;
        let fluid = open_backend(&plan, backend).expect("the backend opens");
        Simulation::new(plan, fluid).expect("builds")
    };
    let (mut two, mut one) = (open(Streaming::TwoLattices), open(Streaming::InPlace));
    for _ in 0..7 {
        two.step().expect("stable");
        one.step().expect("stable");
    }
    let g = two.fluid_mut().populations().expect("read back");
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
