//! On the CPU backend a coupled step leaves its stream-collide running on the thread pool while
//! the host reads the links' forces back, spreads them, advances the bodies and finds the next
//! links, and waits for it only where the lattice is next touched (the node changes of the next
//! step). The same operations run on the same values either way, so the overlapped run must give
//! the run without overlap to the bit, with one lattice or two. Each stream-collide left running
//! is waited for once, and the waits are counted and timed where the stage split shows them.

use ciliasim::fluid::HostWaits;
use ciliasim::fluid::gpu::Streaming;
use ciliasim::scene::plan::BackendChoice;
use ciliasim::scene::{Plan, SceneSource};
use ciliasim::sim::{Simulation, StageTimes, open_backend};

mod in_place_support;

/// Steps of the cilium and particle scene (0.6 of a beat at Sp = 3): enough for node changes on
/// both bodies.
const STEPS: u64 = 300;

/// What the two runs are compared on.
#[derive(Debug, PartialEq)]
struct Outcome {
    tip: Vec<f64>,
    center: [f64; 3],
    velocity: [f64; 3],
    populations: Vec<f64>,
    link_forces: Vec<[f64; 3]>,
    node_changes: usize,
}

/// The run's outcome, and its waits for the stream-collide with the stage split after its last
/// step (before the reads at the end wait for that step's).
fn run(streaming: Streaming, overlap: bool) -> (Outcome, HostWaits, StageTimes) {
    let source = SceneSource::parse(in_place_support::COUPLED, "overlap.toml").expect("parses");
    let mut plan = Plan::from_scene(&source).expect("valid");
    plan.streaming = streaming;
    plan.steps = STEPS;
    let fluid = open_backend(&plan, BackendChoice::Cpu).expect("the CPU backend opens");
    let mut sim = Simulation::new(plan.clone(), fluid).expect("builds");
    assert!(
        sim.fluid().overlaps(),
        "the CPU backend overlaps its steps by default"
    );
    sim.fluid_mut().set_overlap(overlap);
    assert_eq!(sim.fluid().overlaps(), overlap);
    let mut node_changes = 0;
    for step in 0..plan.steps {
        sim.step().expect("stable");
        let s = sim.coupling_stats().expect("coupled");
        node_changes += s.covered_now + s.uncovered_now;
        if step % 50 == 0 {
            // A read in the middle of the run waits for the stream-collide in flight.
            sim.guard().expect("the run stays stable");
        }
    }
    let (waits, times) = (sim.fluid().host_waits(), sim.stage_times());
    // The coupling's own split is of time inside its stage: its parts, one after the other
    // within each update, add up to no more than the stage, and each ran every step (a body
    // moves every step of the beat).
    let parts = sim.coupling_times().expect("coupled");
    assert_eq!(
        parts.updates, STEPS,
        "{streaming:?}, overlap {overlap}: {parts:?}"
    );
    assert!(
        parts.total() <= times.coupling,
        "{streaming:?}, overlap {overlap}: the parts {:?} against the stage's {:?}",
        parts.total(),
        times.coupling
    );
    for (name, d) in [
        ("checks", parts.checks),
        ("cover", parts.cover),
        ("line scan", parts.line_scan),
        ("table", parts.table),
        ("assembly", parts.assembly),
        ("join", parts.join),
    ] {
        assert!(
            d > std::time::Duration::ZERO,
            "{streaming:?}: no time in the {name}"
        );
    }
    let mut link_forces = Vec::new();
    sim.fluid_mut()
        .link_forces(&mut link_forces)
        .expect("the fixed links' forces");
    let solids = sim.solids().expect("bodies");
    let tip = solids.tip_positions();
    let states = solids.particle_states();
    let particle = &states[0];
    let outcome = Outcome {
        tip,
        center: particle.center.to_array(),
        velocity: particle.velocity.to_array(),
        populations: sim.fluid_mut().populations().expect("populations"),
        link_forces,
        node_changes,
    };
    (outcome, waits, times)
}

#[test]
fn the_overlapped_cpu_step_gives_the_step_without_overlap_bit_for_bit() {
    for streaming in [Streaming::TwoLattices, Streaming::InPlace] {
        let (overlapped, waits, times) = run(streaming, true);
        let (serial, serial_waits, serial_times) = run(streaming, false);
        // Every step's stream-collide but the last was waited for exactly once: by the next
        // step's node changes, or by the guard's read after the steps it follows.
        assert_eq!(waits.drains, STEPS - 1, "{streaming:?}: {waits:?}");
        assert_eq!(
            (waits.exchanges, waits.throttles),
            (0, 0),
            "{streaming:?}: the CPU has no device to read from or queue on: {waits:?}"
        );
        // The split holds the waits inside steps; the guard's are outside them.
        assert!(
            times.wait > std::time::Duration::ZERO && times.wait <= waits.waited,
            "{streaming:?}: the split's waits {:?}, all waits {:?}",
            times.wait,
            waits.waited
        );
        assert_eq!(
            serial_waits,
            HostWaits::default(),
            "{streaming:?}: without overlap nothing is left in flight to wait for"
        );
        assert_eq!(
            serial_times.wait,
            std::time::Duration::ZERO,
            "{streaming:?}"
        );
        assert!(
            overlapped.node_changes > 0,
            "{streaming:?}: the beat and the particle should cover and uncover cells"
        );
        // Not a tolerance: the same f32 operations on the same values in the same order.
        assert!(
            overlapped == serial,
            "{streaming:?}: the overlapped run differs (tip {:?} against {:?}, particle at {:?} \
             against {:?})",
            overlapped.tip,
            serial.tip,
            overlapped.center,
            serial.center
        );
    }
}
