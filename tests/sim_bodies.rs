//! Scenes with lattice-spring bodies: the stepper builds only the stages they call for, derives
//! the thesis's substep count and actuation period, records the bodies, and refuses bad bodies
//! with the key at fault.

use ciliasim::scene::plan::BackendChoice;
use ciliasim::scene::{Plan, SceneError, SceneSource};
use ciliasim::sim::{Simulation, Stage, open_backend};

/// The thesis's deposition cell (experiments.md, experiment D) at Sp = 3, A = 1.
const DEPOSITION: &str = r#"
[domain]
size = [60, 100, 60]
[fluid]
viscosity = 0.16666666666666666
[cilia]
pattern = { count = [2, 2], spacing = 30.0, origin = [15.0, 0.0, 15.0] }
[actuation]
sperm_number = 3.0
amplitude = 1.0
[[particle]]
center = [30.0, 50.0, 30.0]
[run]
periods = 1
"#;

/// One short cilium in a small box, driven hard enough to bend visibly within a few hundred steps.
const SMALL: &str = r#"
[domain]
size = [12, 20, 12]
[cilia]
pattern = { count = [1, 1], spacing = 12.0, origin = [6.0, 0.0, 6.0] }
length = 16.0
[actuation]
angular_frequency = 0.0
force = 0.02
[run]
steps = 300
backend = "cpu"
"#;

fn plan(text: &str) -> Result<Plan, SceneError> {
    Plan::from_scene(&SceneSource::parse(text, "bodies.toml")?)
}

#[test]
fn the_deposition_scene_takes_the_thesis_period_and_three_substeps() {
    let p = plan(DEPOSITION).expect("the deposition scene is valid");
    // experiments.md: Sp = 3 gives omega = 3.22e-4, a period of about 19,500 steps.
    let period = p
        .bodies
        .as_ref()
        .and_then(|b| b.period())
        .expect("driven cilia have a period");
    assert!((period - 19_500.0).abs() < 100.0, "period {period}");
    assert_eq!(p.steps, period.ceil() as u64);
    assert!(p.warnings.is_empty(), "{:?}", p.warnings);
    let fluid = open_backend(&p, BackendChoice::Cpu).expect("CPU backend");
    let sim = Simulation::new(p, fluid).expect("the bodies build");
    let solids = sim.solids().expect("the scene has bodies");
    assert_eq!(solids.cilia().len(), 4);
    assert_eq!(solids.particles().len(), 1);
    assert_eq!(solids.particles()[0].network.node_count(), 2 * 642);
    // The stiffest spring on the lightest cilium node bounds dt at 0.703; with the safety factor
    // 1/2 that is 3 substeps per fluid step (tests/solid_verlet.rs derives the bound).
    assert_eq!(solids.substeps().substeps, 3);
    assert_eq!(
        sim.stages(),
        vec![
            Stage::Coupling,
            Stage::Fluid,
            Stage::ForceSpreading,
            Stage::Solids,
            Stage::Contact,
            Stage::Diagnostics
        ]
    );
}

#[test]
fn uncoupled_bodies_say_so_and_skip_the_coupling_stages() {
    let p = plan(&DEPOSITION.replace("[run]", "[solid]\ncoupled = false\n[run]"))
        .expect("the scene is valid");
    assert!(
        p.warnings.iter().any(|w| w.contains("vacuum")),
        "moving in vacuum is stated: {:?}",
        p.warnings
    );
    let fluid = open_backend(&p, BackendChoice::Cpu).expect("CPU backend");
    let sim = Simulation::new(p, fluid).expect("the bodies build");
    assert_eq!(
        sim.stages(),
        vec![
            Stage::Fluid,
            Stage::Solids,
            Stage::Contact,
            Stage::Diagnostics
        ]
    );
}

#[test]
fn cilia_without_particles_run_no_contact_search() {
    let p = plan(SMALL).expect("valid");
    let fluid = open_backend(&p, BackendChoice::Cpu).expect("CPU backend");
    let sim = Simulation::new(p, fluid).expect("builds");
    assert_eq!(
        sim.stages(),
        vec![
            Stage::Coupling,
            Stage::Fluid,
            Stage::ForceSpreading,
            Stage::Solids,
            Stage::Diagnostics
        ]
    );
}

#[test]
fn a_driven_cilium_in_vacuum_bends_along_the_force_and_its_base_stays_anchored() {
    let p = plan(&SMALL.replace("[run]", "[solid]\ncoupled = false\n[run]")).expect("valid");
    let fluid = open_backend(&p, BackendChoice::Cpu).expect("CPU backend");
    let mut sim = Simulation::new(p, fluid).expect("builds");
    let base: Vec<_> = {
        let c = &sim.solids().expect("bodies").cilia()[0];
        c.base_nodes
            .iter()
            .map(|&i| c.network.positions()[i as usize])
            .collect()
    };
    let tip0 = sim.solids().expect("bodies").tip_positions();
    for _ in 0..300 {
        sim.step().expect("stable");
    }
    let solids = sim.solids().expect("bodies");
    let tip = solids.tip_positions();
    // A static force F = 0.02 on a cantilever of E I_nominal = 21.3, L = 16 deflects it by at most
    // F L^3 / (3 E I) = 1.28 (the lattice is stiffer, tests/solid_cilium.rs); undamped, the tip
    // oscillates between 0 and twice the static deflection.
    let dx = tip[0] - tip0[0];
    assert!(dx > 0.0 && dx < 2.0 * 1.28, "tip moved by {dx} along x");
    assert!(
        (tip[2] - tip0[2]).abs() < 1e-9,
        "no motion across the force"
    );
    let c = &solids.cilia()[0];
    for (k, &i) in c.base_nodes.iter().enumerate() {
        assert_eq!(
            c.network.positions()[i as usize],
            base[k],
            "anchored base node {i} moved"
        );
    }
}

#[test]
fn bad_bodies_are_refused_with_the_key() {
    let m = plan(&SMALL.replace("[cilia]\npattern = { count = [1, 1], spacing = 12.0, origin = [6.0, 0.0, 6.0] }\nlength = 16.0\n", ""))
        .expect_err("actuation without cilia")
        .to_string();
    assert!(m.contains("actuation") && m.contains("[cilia]"), "{m}");
    let m = plan(&format!(
        "{DEPOSITION}\n[[particle]]\ncenter = [30.0, 5.0, 30.0]\n"
    ))
    .expect_err("touches the wall")
    .to_string();
    assert!(m.contains("particle[1].center"), "{m}");
    let m = plan(&DEPOSITION.replace("[fluid]", "periodic = [\"x\", \"y\", \"z\"]\n[fluid]"))
        .expect_err("no walls")
        .to_string();
    assert!(m.contains("domain.periodic"), "{m}");
    let m = plan(
        &DEPOSITION
            .replace("length = 16.0", "")
            .replace("[cilia]\n", "[cilia]\nlength = 41.0\n"),
    )
    .expect_err("41 is not a multiple of 4/3")
    .to_string();
    assert!(m.contains("cilia"), "{m}");
    let m = plan(&DEPOSITION.replace(
        "sperm_number = 3.0",
        "sperm_number = 3.0\nangular_frequency = 0.1",
    ))
    .expect_err("both frequencies")
    .to_string();
    assert!(m.contains("actuation.sperm_number"), "{m}");
}

/// One particle alone in a fully periodic box, for the motion keys.
const LONE_PARTICLE: &str = r#"
[domain]
size = [16, 16, 16]
periodic = ["x", "y", "z"]
[[particle]]
center = [8.0, 8.0, 8.0]
radius = 4.0
subdivisions = 2
MOTION
[run]
steps = 4
backend = "cpu"
"#;

fn lone(motion: &str) -> Result<Plan, SceneError> {
    plan(&LONE_PARTICLE.replace("MOTION", motion))
}

#[test]
fn a_particle_may_sit_in_a_fully_periodic_box_with_no_contact_stage() {
    let p = lone("").expect("a particle alone needs no walls");
    let fluid = open_backend(&p, BackendChoice::Cpu).expect("cpu backend");
    let sim = Simulation::new(p, fluid).expect("bodies build");
    assert!(
        !sim.stages().contains(&Stage::Contact),
        "nothing to touch, so no contact search: {:?}",
        sim.stages()
    );
}

#[test]
fn a_fixed_particle_stays_put_and_a_prescribed_one_moves_at_its_velocity() {
    let run = |motion: &str| {
        let p = lone(motion).expect("valid motion");
        let fluid = open_backend(&p, BackendChoice::Cpu).expect("cpu backend");
        let mut sim = Simulation::new(p, fluid).expect("bodies build");
        for _ in 0..4 {
            sim.step().expect("step");
        }
        sim.solids().expect("bodies").particle_states()[0]
    };
    // The centre is a mass-weighted mean over 1284 nodes: round-off of a few 1e-14 at most.
    let tol = 1e-12;
    let fixed = run("motion = \"fixed\"");
    assert!(
        (fixed.center - glam::DVec3::splat(8.0)).length() < tol,
        "{:?}",
        fixed.center
    );
    assert_eq!(fixed.velocity.to_array(), [0.0; 3]);
    let towed = run("motion = \"prescribed\"\nvelocity = [0.01, 0.0, -0.02]");
    assert!((towed.center.x - 8.04).abs() < tol, "{:?}", towed.center);
    assert!((towed.center.z - 7.92).abs() < tol, "{:?}", towed.center);
    assert!(
        (towed.velocity.x - 0.01).abs() < tol,
        "{:?}",
        towed.velocity
    );
}

#[test]
fn bad_particle_motions_are_refused_with_the_key() {
    for (motion, key) in [
        ("motion = \"floating\"", "particle[0].motion"),
        ("motion = \"prescribed\"", "particle[0].velocity"),
        (
            "motion = \"prescribed\"\nvelocity = [nan, 0.0, 0.0]",
            "particle[0].velocity",
        ),
        (
            "motion = \"prescribed\"\nvelocity = [1e300, 0.0, 0.0]",
            "particle[0].velocity",
        ),
        (
            "motion = \"prescribed\"\nvelocity = [0.5, 0.0, 0.0]",
            "run.max_speed",
        ),
        (
            "motion = \"fixed\"\nvelocity = [0.01, 0.0, 0.0]",
            "particle[0].velocity",
        ),
        ("velocity = [0.01, 0.0, 0.0]", "particle[0].velocity"),
    ] {
        let m = lone(motion).expect_err(motion).to_string();
        assert!(
            m.contains(key) && m.contains("bodies.toml"),
            "{motion}: {m}"
        );
    }
}

/// The solid stage advances its bodies in parallel on large scenes (tens of thousands of nodes)
/// and one after the other on small ones; each body's substeps are its own, so both give the
/// same node positions, velocities and actuation work to the bit. The deposition cell's four
/// cilia and particle, driven and pushed by a fixed fluid force, over 40 steps of 3 substeps.
#[test]
fn bodies_advanced_in_parallel_match_one_after_the_other_bit_for_bit() {
    let p = plan(DEPOSITION).expect("the deposition scene is valid");
    let run = |parallel: bool| {
        let fluid = open_backend(&p, BackendChoice::Cpu).expect("CPU backend");
        let mut sim = Simulation::new(p.clone(), fluid).expect("the bodies build");
        let solids = sim.solids_mut().expect("the scene has bodies");
        assert!(
            !solids.parallel(),
            "3268 nodes are below the parallel threshold"
        );
        solids.set_parallel(parallel);
        for (b, f) in solids.fluid_forces_mut().iter_mut().enumerate() {
            for (i, v) in f.iter_mut().enumerate() {
                *v = glam::DVec3::new(1e-4, -2e-5 * b as f64, 3e-6 * (i % 7) as f64);
            }
        }
        for step in 0..40 {
            solids
                .advance(step as f64 * 400.0)
                .expect("the bodies advance");
        }
        let mut state: Vec<f64> = Vec::new();
        let networks = solids
            .cilia()
            .iter()
            .map(|c| &c.network)
            .chain(solids.particles().iter().map(|p| &p.network));
        for n in networks {
            state.extend(n.positions().iter().flat_map(|x| x.to_array()));
            state.extend(n.velocities().iter().flat_map(|v| v.to_array()));
        }
        state.extend_from_slice(solids.actuation_work());
        state
    };
    let (serial, parallel) = (run(false), run(true));
    assert_eq!(serial.len(), parallel.len());
    let differing = serial
        .iter()
        .zip(&parallel)
        .filter(|(a, b)| a.to_bits() != b.to_bits())
        .count();
    assert_eq!(
        differing,
        0,
        "{differing} of {} values differ",
        serial.len()
    );
    assert!(
        serial.iter().any(|v| *v != 0.0) && serial.last() != Some(&0.0),
        "the bodies should have moved and been worked on"
    );
}
