//! A scene's step does only what the scene calls for, shown by counting: the fluid backend is
//! wrapped in `CountingFluid`, the run loop is the library's (`sim::run::Run`, the loop of
//! `ciliasim run`) handing its records to a counting sink, the measurements count their velocity
//! samples, the solid stage its contact searches and the GPU device its host waits. Every count
//! here is exact: what is asserted is how many times something happens, not how long it takes.

mod gpu_support;

use ciliasim::fluid::Fields;
use ciliasim::fluid::counting::{CallCounts, CountSnapshot, CountingFluid};
use ciliasim::output::CheckpointOut;
use ciliasim::scene::plan::BackendChoice;
use ciliasim::scene::{Plan, SceneSource};
use ciliasim::sim::measure::{Measurements, PlaneRecord, SampleCounts, StepRecords};
use ciliasim::sim::run::{Outcome, Run, RunSink, SinkError};
use ciliasim::sim::{Diagnostics, Simulation, Stage, open_backend};
use std::sync::Arc;

fn simulation(text: &str, backend: BackendChoice) -> (Run, Arc<CallCounts>) {
    let src = SceneSource::parse(text, "counters.toml").expect("scene parses");
    let plan = Plan::from_scene(&src).expect("scene is valid");
    let fluid = CountingFluid::new(open_backend(&plan, backend).expect("the backend opens"));
    let counts = fluid.counts();
    let sim = Simulation::new(plan, Box::new(fluid)).expect("the scene builds");
    (Run::new(sim, text), counts)
}

/// A sink that counts the records it is handed, and the fluid's calls at every progress report
/// (which the loop makes every 50 steps and at the last, reading nothing back for it).
#[derive(Default)]
struct Tally {
    fluid: Arc<CallCounts>,
    setups: u64,
    diagnostics: u64,
    snapshots: u64,
    measurements: u64,
    bodies: u64,
    tracers: u64,
    meshes: u64,
    checkpoints: u64,
    planes: Vec<PlaneRecord>,
    at_progress: Vec<(u64, CountSnapshot)>,
}

impl Tally {
    fn of(fluid: &Arc<CallCounts>) -> Self {
        Self {
            fluid: fluid.clone(),
            ..Self::default()
        }
    }
}

impl RunSink for Tally {
    fn progress(&mut self, step: u64) {
        self.at_progress.push((step, self.fluid.snapshot()));
    }
    fn measurement_setup(&mut self, _: &Measurements) -> Result<(), SinkError> {
        self.setups += 1;
        Ok(())
    }
    fn diagnostics(&mut self, _: &Diagnostics) -> Result<(), SinkError> {
        self.diagnostics += 1;
        Ok(())
    }
    fn snapshot(&mut self, _: u64, _: &Fields) -> Result<(), SinkError> {
        self.snapshots += 1;
        Ok(())
    }
    fn measurements(&mut self, records: &StepRecords, _: &Measurements) -> Result<(), SinkError> {
        self.measurements += 1;
        self.planes.extend(records.planes.iter().cloned());
        Ok(())
    }
    fn bodies(&mut self, _: &Simulation) -> Result<(), SinkError> {
        self.bodies += 1;
        Ok(())
    }
    fn tracers(&mut self, _: u64, _: &[Vec<[f64; 3]>]) -> Result<(), SinkError> {
        self.tracers += 1;
        Ok(())
    }
    fn meshes(&mut self, _: &Simulation) -> Result<(), SinkError> {
        self.meshes += 1;
        Ok(())
    }
    fn checkpoint(&mut self, _: &mut CheckpointOut) -> Result<(), SinkError> {
        self.checkpoints += 1;
        Ok(())
    }
}

/// The library's run loop up to (not including) the last step, whose whole-state check is the
/// run's end.
fn run_until_last(run: &mut Run, counts: &Arc<CallCounts>) -> Tally {
    let mut tally = Tally::of(counts);
    let steps = run.simulation().plan().steps;
    while run.simulation().step_count() + 1 < steps {
        run.step(&mut tally).expect("the scene steps");
    }
    assert_eq!(tally.checkpoints, 0, "these scenes write no checkpoints");
    tally
}

/// The whole run, as `ciliasim run` runs it: the records of step 0, every step, the last check.
fn run_to_end(run: &mut Run, counts: &Arc<CallCounts>) -> Tally {
    let mut tally = Tally::of(counts);
    assert_eq!(
        run.run(&mut tally).expect("the scene runs"),
        Outcome::Completed
    );
    tally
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
    let (mut run, counts) = simulation(&channel(""), BackendChoice::Cpu);
    run_until_last(&mut run, &counts);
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

/// Diagnostics rows every 50 of 200 steps, at 0, 50, 100, 150 and 200, come from the guard's
/// reduction, not from the fields: five reductions (the row at 0, the checks at 50, 100 and 150
/// that give their rows, the last step's check that gives its row), no field read-back, and one
/// population search, the last step's.
#[test]
fn diagnostics_rows_read_no_fields() {
    let text = channel("").replace("every = 0", "every = 50");
    let (mut run, counts) = simulation(&text, BackendChoice::Cpu);
    let tally = run_to_end(&mut run, &counts);
    let c = counts.snapshot();
    assert_eq!(tally.diagnostics, 5);
    assert_eq!((c.fields, c.guard_stats, c.populations), (0, 5, 1), "{c:?}");
}

#[test]
fn field_output_reads_the_fields_at_its_cadence_and_nothing_else() {
    let (mut run, counts) = simulation(&channel("fields_every = 40"), BackendChoice::Cpu);
    run_until_last(&mut run, &counts);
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
    let (mut run, counts) = simulation(&particle_scene(true, steps), BackendChoice::Cpu);
    assert!(
        !run.stages().contains(&Stage::Contact),
        "{:?}",
        run.stages()
    );
    run_until_last(&mut run, &counts);
    let c = counts.snapshot();
    assert_eq!(c.moving_boundaries, steps - 1, "{c:?}");
    assert_eq!(c.moving_exchanges, steps - 1, "{c:?}");
    assert_eq!(c.fields, 0, "{c:?}");
    let sim = run.simulation();
    assert_eq!(sim.solids().expect("a particle").contact_searches(), 0);

    // Walls in y: velocity Verlet evaluates the forces once at the start and then once at the
    // end of every substep, and each evaluation searches the particle's contacts once.
    let (mut run, counts) = simulation(&particle_scene(false, steps), BackendChoice::Cpu);
    assert!(run.stages().contains(&Stage::Contact), "{:?}", run.stages());
    run_until_last(&mut run, &counts);
    let solids = run.simulation().solids().expect("a particle");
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
    let (mut run, counts) = simulation(&particle_scene(true, steps), BackendChoice::Cpu);
    run_until_last(&mut run, &counts);
    assert_eq!(counts.snapshot().body_forces, 0);
    let sim = run.simulation();
    assert_eq!(sim.gravity_balance(), [0.0; 3]);
    let solids = sim.solids().expect("a particle");
    assert_eq!(solids.excess_weight(), glam::DVec3::ZERO);

    let heavy = particle_scene(true, steps).replace(
        "radius = 3.0",
        "radius = 3.0\ndensity = 2.0\n[gravity]\ng = [0.0, -1e-3, 0.0]",
    );
    let (mut run, counts) = simulation(&heavy, BackendChoice::Cpu);
    let mut tally = Tally::of(&counts);
    let mut changes = 0;
    let mut covered = None;
    while run.simulation().step_count() + 1 < steps {
        run.step(&mut tally).expect("the scene steps");
        let now = run
            .simulation()
            .coupling()
            .expect("coupled")
            .covered_cells();
        if covered != Some(now) {
            changes += 1;
        }
        covered = Some(now);
    }
    let sim = run.simulation();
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
    let (mut run, counts) = simulation(&oscillating, BackendChoice::Cpu);
    run_until_last(&mut run, &counts);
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
    let (mut run, counts) = simulation(&text, BackendChoice::Cpu);
    assert!(
        !run.stages().contains(&Stage::Contact),
        "{:?}",
        run.stages()
    );
    run_until_last(&mut run, &counts);
    let sim = run.simulation();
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
    let (mut run, counts) = simulation(&text, BackendChoice::Gpu);
    let before = run.simulation().fluid().host_waits();
    run_until_last(&mut run, &counts);
    let during = run.simulation().fluid().host_waits();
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
    let mut sim = run.into_simulation();
    sim.guard().expect("the guard runs");
    let after = sim.fluid().host_waits();
    assert!(
        after.drains > during.drains,
        "the guard's read-back waits: {after:?}"
    );
    // A wait of the host on the device lasts longer than nothing, and it is timed.
    assert!(
        after.waited > during.waited,
        "the guard's wait is timed: {after:?}"
    );
}

/// A fluid-only scene on the CPU backend that records nothing reads nothing back between its
/// records: at every progress report (steps 50, 100 and 150; the loop reads nothing for them)
/// no call has moved data from the backend. At the end, the last step's whole-state check has run
/// the guard's reduction and searched the populations once each, and read no fields (the CPU
/// reduces them without holding them); the stability check (every 1000 steps) never came due in
/// 200 steps.
#[test]
fn a_fluid_only_cpu_run_reads_nothing_back_between_records() {
    let text = channel("").replace("check_every = 50", "check_every = 1000");
    let (mut run, counts) = simulation(&text, BackendChoice::Cpu);
    assert_eq!(run.stages(), vec![Stage::Fluid, Stage::Diagnostics]);
    let tally = run_to_end(&mut run, &counts);
    let steps: Vec<u64> = tally.at_progress.iter().map(|(n, _)| *n).collect();
    assert_eq!(steps, vec![50, 100, 150, 200]);
    for (n, c) in &tally.at_progress[..3] {
        let read = (
            c.fields,
            c.guard_stats,
            c.populations,
            c.link_forces,
            c.moving_exchanges,
        );
        assert_eq!(read, (0, 0, 0, 0, 0), "read back by step {n}: {c:?}");
        assert_eq!(c.steps, *n, "{c:?}");
    }
    let c = counts.snapshot();
    assert_eq!((c.fields, c.populations, c.guard_stats), (0, 1, 1), "{c:?}");
    assert_eq!((tally.diagnostics, tally.snapshots), (0, 0));
}

/// Without snapshots and diagnostics records the loop reads no fields at all: the stability check
/// every 50 steps of 200 is the guard's reduction, due at 200 / 50 = 4 steps, and the last of
/// them is the last step's whole-state check, which adds the population search.
#[test]
fn a_run_without_field_output_reads_no_fields() {
    let (mut run, counts) = simulation(&channel(""), BackendChoice::Cpu);
    let tally = run_to_end(&mut run, &counts);
    let c = counts.snapshot();
    assert_eq!(c.steps, 200);
    assert_eq!((c.fields, c.populations), (0, 1), "{c:?}");
    assert_eq!(c.guard_stats, 4, "{c:?}");
    assert_eq!(tally.diagnostics, 0);
}

/// Snapshots every 40 of 200 steps are due at 40, 80, 120, 160 and 200 (the last step is always
/// written): five snapshots and five field read-backs, the last shared with the last step's
/// whole-state check. The stability checks at 50, 100 and 150 run the guard's reduction; at 200 the
/// snapshot's fields give the check.
#[test]
fn a_step_reads_the_fields_once_for_the_snapshot_and_the_last_check() {
    let (mut run, counts) = simulation(&channel("fields_every = 40"), BackendChoice::Cpu);
    assert_eq!(
        run.stages(),
        vec![Stage::Fluid, Stage::Diagnostics, Stage::Snapshots]
    );
    let tally = run_to_end(&mut run, &counts);
    let c = counts.snapshot();
    assert_eq!(tally.snapshots, 5);
    assert_eq!(c.fields, 5, "{c:?}");
    assert_eq!(c.guard_stats, 3, "{c:?}");
    assert_eq!(c.populations, 1, "{c:?}");
}

/// One cilium beating in vacuum (uncoupled, so the steps are cheap) at a period of 30 steps,
/// in a fluid at rest, with `[measurements]` taking a velocity sample every 7 steps and the
/// `extra` planes or tracers that use them. 65 steps: two whole periods and part of a third.
fn measured_scene(extra: &str, output: &str) -> String {
    format!(
        r#"
[domain]
size = [12, 20, 12]
[cilia]
pattern = {{ count = [1, 1], spacing = 12.0, origin = [6.0, 0.0, 6.0] }}
length = 8.0
[actuation]
angular_frequency = 0.20943951023931953
force = 0.001
[solid]
coupled = false
[run]
steps = 65
backend = "cpu"
check_every = 1000
[measurements]
transient_periods = 0
fields_every = 7
{extra}
[output]
every = 0
{output}
"#
    )
}

/// Measurements without planes or tracers run neither sampling stage and read no fields for
/// them, although `measurements.fields_every` is set: the run reads no fields at all, its last
/// step's whole-state check being the guard's reduction and the population search.
#[test]
fn measurements_without_planes_or_tracers_read_no_fields() {
    let (mut run, counts) = simulation(&measured_scene("", "bodies_every = 0"), BackendChoice::Cpu);
    let stages = run.stages();
    assert!(stages.contains(&Stage::Measurements), "{stages:?}");
    for s in [Stage::PlaneAverages, Stage::Tracers, Stage::BodyRecords] {
        assert!(!stages.contains(&s), "{s:?} in {stages:?}");
    }
    let tally = run_to_end(&mut run, &counts);
    let m = run.measurements().expect("the scene measures");
    assert_eq!(m.samples(), SampleCounts::default());
    assert_eq!(m.periods().len(), 2, "periods ending at 30 and 60 steps");
    let c = counts.snapshot();
    assert_eq!((c.fields, c.populations, c.guard_stats), (0, 1, 1), "{c:?}");
    assert_eq!((tally.setups, tally.bodies, tally.tracers), (1, 0, 0));
}

/// With a plane and tracers, each sampling stage runs at exactly the steps
/// `measurements.fields_every = 7` makes due: 7, 14, ..., 63, floor(65 / 7) = 9 of them. Both
/// stages share one field read-back a step, and the last step (65, not a multiple of 7) reads
/// none for its whole-state check (the guard's reduction): 9 read-backs. Each period of 30
/// steps holds the samples at 7, 14, 21, 28 (the first) and 35, 42, 49, 56 (the second), so every cell of the
/// plane, all fluid since the cilium is not coupled, has 4 samples in each period's record. The
/// tracer positions are written with the body records (every 20 steps): at 20, 40 and 60; the
/// bodies also at step 0.
#[test]
fn planes_and_tracers_sample_at_their_cadence_with_one_read_back_a_step() {
    let extra = r#"
[[measurements.plane]]
normal = "y"
at = 10.0
[[measurements.tracers]]
normal = "y"
at = 12.0
spacing = 4.0
"#;
    let (mut run, counts) = simulation(
        &measured_scene(extra, "bodies_every = 20"),
        BackendChoice::Cpu,
    );
    let stages = run.stages();
    let records = &stages[stages
        .iter()
        .position(|s| *s == Stage::Diagnostics)
        .expect("listed")..];
    assert_eq!(
        records,
        [
            Stage::Diagnostics,
            Stage::Measurements,
            Stage::PlaneAverages,
            Stage::Tracers,
            Stage::BodyRecords
        ]
    );
    let tally = run_to_end(&mut run, &counts);
    let m = run.measurements().expect("the scene measures");
    let due = 65 / 7;
    assert_eq!(
        m.samples(),
        SampleCounts {
            planes: due,
            tracers: due
        }
    );
    let c = counts.snapshot();
    assert_eq!(c.fields, due, "{c:?}");
    assert_eq!(c.populations, 1, "{c:?}");
    let periods: Vec<u64> = tally.planes.iter().map(|p| p.period).collect();
    assert_eq!(periods, vec![1, 2]);
    for p in &tally.planes {
        assert_eq!(p.samples.len(), 12 * 12);
        assert!(
            p.samples.iter().all(|s| *s == 4.0),
            "period {}: {:?}",
            p.period,
            p.samples
        );
    }
    assert_eq!((tally.bodies, tally.tracers), (4, 3));
}
