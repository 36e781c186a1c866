//! A scene's step does only what the scene calls for, shown by counting: the fluid backend is
//! wrapped in `CountingFluid`, the run loop's read-backs follow `Simulation::readbacks_due` (the
//! schedule `ciliasim run` uses), the solid stage counts its contact searches and the GPU device
//! its host waits. Every count here is exact: what is asserted is how many times something
//! happens, not how long it takes.

mod gpu_support;

use ciliasim::fluid::counting::{CallCounts, CountingFluid};
use ciliasim::scene::plan::BackendChoice;
use ciliasim::scene::{Plan, SceneSource};
use ciliasim::sim::{Simulation, Stage, open_backend};
use std::sync::Arc;

fn simulation(text: &str, backend: BackendChoice) -> (Simulation, Arc<CallCounts>) {
    let src = SceneSource::parse(text, "counters.toml").expect("scene parses");
    let plan = Plan::from_scene(&src).expect("scene is valid");
    let fluid = CountingFluid::new(open_backend(&plan, backend).expect("the backend opens"));
    let counts = fluid.counts();
    let sim = Simulation::new(plan, Box::new(fluid)).expect("the scene builds");
    (sim, counts)
}

/// The run loop's read-backs without the recorder: what `ciliasim run` asks of the fluid after
/// each step, up to (not including) the last step, whose whole-state check is the run's end.
fn run_until_last(sim: &mut Simulation) {
    let steps = sim.plan().steps;
    while sim.step_count() + 1 < steps {
        sim.step().expect("the scene steps");
        let due = sim.readbacks_due();
        assert!(!due.last);
        if due.snapshot {
            sim.diagnostics().expect("diagnostics");
        } else if due.guard {
            sim.guard().expect("guard");
        }
        assert!(!due.checkpoint, "these scenes write no checkpoints");
    }
}

fn channel(output: &str) -> String {
    format!(
        r#"
[domain]
size = [8, 10, 8]
[fluid]
tau = 0.9
body_force = [1e-6, 0.0, 0.0]
[run]
steps = 200
check_every = 50
[output]
every = 0
{output}
"#
    )
}

#[test]
fn a_scene_without_field_output_reads_no_fields_between_records() {
    let (mut sim, counts) = simulation(&channel(""), BackendChoice::Cpu);
    run_until_last(&mut sim);
    let c = counts.snapshot();
    assert_eq!(c.steps, 199);
    assert_eq!(
        c.fields, 0,
        "no field read-back without field output: {c:?}"
    );
    assert_eq!(c.populations, 0, "no population read-back: {c:?}");
    // The stability check at steps 50, 100 and 150: the guard's reduction, not the fields.
    assert_eq!(c.guard_stats, 3, "{c:?}");
    assert_eq!(
        (c.moving_boundaries, c.moving_exchanges, c.link_forces),
        (0, 0, 0)
    );
}

#[test]
fn field_output_reads_the_fields_at_its_cadence_and_nothing_else() {
    let (mut sim, counts) = simulation(&channel("fields_every = 40"), BackendChoice::Cpu);
    run_until_last(&mut sim);
    let c = counts.snapshot();
    // Snapshots at 40, 80, 120 and 160 read the fields; the checks at 50, 100 and 150 fall on
    // other steps and run the guard's reduction.
    assert_eq!(c.fields, 4, "{c:?}");
    assert_eq!(c.guard_stats, 3, "{c:?}");
    assert_eq!(c.populations, 0, "{c:?}");
}

fn particle_scene(periodic_y: bool, steps: u64) -> String {
    let periodic = if periodic_y {
        r#"["x", "y", "z"]"#
    } else {
        r#"["x", "z"]"#
    };
    format!(
        r#"
[domain]
size = [16, 16, 16]
periodic = {periodic}
[fluid]
tau = 1.0
body_force = [1e-6, 0.0, 0.0]
[[particle]]
center = [8.0, 8.0, 8.0]
radius = 3.0
[run]
steps = {steps}
check_every = 1000
[output]
every = 0
"#
    )
}

#[test]
fn a_particle_exchanges_with_the_fluid_once_a_step_and_searches_contacts_only_with_something_to_touch()
 {
    let steps = 20;
    // Periodic in every axis: nothing to touch, so no contact stage and no search.
    let (mut sim, counts) = simulation(&particle_scene(true, steps), BackendChoice::Cpu);
    assert!(
        !sim.stages().contains(&Stage::Contact),
        "{:?}",
        sim.stages()
    );
    run_until_last(&mut sim);
    let c = counts.snapshot();
    assert_eq!(c.moving_boundaries, steps - 1, "{c:?}");
    assert_eq!(c.moving_exchanges, steps - 1, "{c:?}");
    assert_eq!(c.fields, 0, "{c:?}");
    assert_eq!(sim.solids().expect("a particle").contact_searches(), 0);

    // Walls in y: velocity Verlet evaluates the forces once at the start and then once at the
    // end of every substep, and each evaluation searches the particle's contacts once.
    let (mut sim, _) = simulation(&particle_scene(false, steps), BackendChoice::Cpu);
    assert!(sim.stages().contains(&Stage::Contact), "{:?}", sim.stages());
    run_until_last(&mut sim);
    let solids = sim.solids().expect("a particle");
    let substeps = solids.substeps().substeps as u64;
    assert_eq!(solids.contact_searches(), 1 + (steps - 1) * substeps);
}

/// Without gravity a steady scene never touches the fluid's body force after it opens, and its
/// particles feel no weight; with gravity in a periodic box the force is set before the first
/// step and again only when the covered cells, which it is spread over, change in number; with
/// an oscillating force as well, once a step, by the oscillating stage alone.
#[test]
fn gravity_sets_the_fluid_force_only_when_its_cells_change_and_costs_nothing_when_off() {
    let steps = 100;
    let (mut sim, counts) = simulation(&particle_scene(true, steps), BackendChoice::Cpu);
    run_until_last(&mut sim);
    assert_eq!(counts.snapshot().body_forces, 0);
    assert_eq!(sim.gravity_balance(), [0.0; 3]);
    let solids = sim.solids().expect("a particle");
    assert_eq!(solids.excess_weight(), glam::DVec3::ZERO);

    let heavy = particle_scene(true, steps).replace(
        "radius = 3.0",
        "radius = 3.0\ndensity = 2.0\n[gravity]\ng = [0.0, -1e-3, 0.0]",
    );
    let (mut sim, counts) = simulation(&heavy, BackendChoice::Cpu);
    let mut changes = 0;
    let mut covered = None;
    while sim.step_count() + 1 < steps {
        sim.step().expect("the scene steps");
        let now = sim.coupling().expect("coupled").covered_cells();
        if covered != Some(now) {
            changes += 1;
        }
        covered = Some(now);
    }
    assert!(
        sim.gravity_balance()[1] > 0.0,
        "{:?}",
        sim.gravity_balance()
    );
    assert!(changes > 1, "the settling particle should cover new cells");
    assert_eq!(counts.snapshot().body_forces, changes);

    let oscillating = heavy.replace(
        "body_force = [1e-6, 0.0, 0.0]",
        "body_force = [1e-6, 0.0, 0.0]\nbody_force_omega = 0.05",
    );
    let (mut sim, counts) = simulation(&oscillating, BackendChoice::Cpu);
    run_until_last(&mut sim);
    assert_eq!(counts.snapshot().body_forces, steps - 1);
}

#[test]
fn cilia_without_a_particle_run_no_contact_search() {
    let mut text: toml::Value =
        toml::from_str(ciliasim::scene::DEFAULT_SCENE).expect("the default scene is TOML");
    let t = text.as_table_mut().expect("a table");
    t.remove("particle");
    t.remove("measurements");
    let run = t
        .get_mut("run")
        .and_then(|r| r.as_table_mut())
        .expect("[run]");
    run.remove("periods");
    run.insert("steps".into(), toml::Value::Integer(10));
    run.insert("backend".into(), "cpu".into());
    let out = t
        .get_mut("output")
        .and_then(|o| o.as_table_mut())
        .expect("[output]");
    for k in ["every", "fields_every", "bodies_every"] {
        out.insert(k.into(), toml::Value::Integer(0));
    }
    let text = toml::to_string(&text).expect("serialises");
    let (mut sim, counts) = simulation(&text, BackendChoice::Cpu);
    assert!(
        !sim.stages().contains(&Stage::Contact),
        "{:?}",
        sim.stages()
    );
    run_until_last(&mut sim);
    assert_eq!(sim.solids().expect("cilia").contact_searches(), 0);
    let c = counts.snapshot();
    assert_eq!((c.moving_boundaries, c.moving_exchanges), (9, 9), "{c:?}");
}

/// On the GPU a fluid-only scene that records nothing between its checks never waits for the
/// device to drain: its only waits bound the queue (each on a submission a few steps old). A
/// guard check then drains it once, which shows the counter sees drains at all.
#[test]
fn a_fluid_only_gpu_scene_never_drains_the_device_between_records() {
    if gpu_support::gpu_or_skip("a_fluid_only_gpu_scene_never_drains_the_device_between_records")
        .is_none()
    {
        return;
    }
    // The stability check comes after the steps counted here (every 1000 steps).
    let text = channel("").replace("check_every = 50", "check_every = 1000");
    let (mut sim, counts) = simulation(&text, BackendChoice::Gpu);
    let before = sim.fluid().host_waits();
    run_until_last(&mut sim);
    let during = sim.fluid().host_waits();
    assert_eq!(
        during.drains, before.drains,
        "no drain between records: {during:?}"
    );
    assert_eq!(during.exchanges, 0, "no bodies, no exchange: {during:?}");
    assert!(
        during.throttles <= 199,
        "at most one bounded wait a step: {during:?}"
    );
    let c = counts.snapshot();
    assert_eq!((c.fields, c.guard_stats, c.populations), (0, 0, 0), "{c:?}");
    sim.guard().expect("the guard runs");
    let after = sim.fluid().host_waits();
    assert!(
        after.drains > during.drains,
        "the guard's read-back waits: {after:?}"
    );
}
