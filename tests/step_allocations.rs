//! A warm coupled step on the CPU allocates nothing but the task of its overlapped
//! stream-collide: the solid stage, the coupling and the fluid keep their scratch between steps.
//! Counted exactly, by a global allocator that counts the allocations made while a flag is up;
//! the steps run inside a thread pool, as `ciliasim run` runs them, so that the parallel loops
//! hand out their work through the workers' own queues.

use ciliasim::scene::plan::BackendChoice;
use ciliasim::scene::{Plan, SceneSource};
use ciliasim::sim::{Simulation, open_backend};
use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};

struct Counting;

static COUNTING: AtomicBool = AtomicBool::new(false);
static ALLOCATIONS: AtomicU64 = AtomicU64::new(0);

// SAFETY: every call is passed to the system allocator unchanged; only a counter is added.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        if COUNTING.load(Ordering::Relaxed) {
            ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
        }
        // SAFETY: the caller's contract is the system allocator's.
        unsafe { System.alloc(layout) }
    }

    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: as above.
        unsafe { System.dealloc(ptr, layout) }
    }

    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        if COUNTING.load(Ordering::Relaxed) {
            ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
        }
        // SAFETY: as above.
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static ALLOCATOR: Counting = Counting;

/// A beating cilium (a period of 157 steps) beside a free particle: every stage at work, the
/// covered cells and links changing each step. The warm-up of 200 steps, more than a beat, lets
/// the scratch lists grow to the lengths this motion needs.
const SCENE: &str = r#"
[domain]
size = [24, 28, 24]
[fluid]
tau = 1.0
collision = "ladd"
[cilia]
pattern = { count = [1, 1], spacing = 12.0, origin = [6.0, 0.0, 6.0] }
length = 16.0
width = 4.0
node_spacing = 1.3333333333333333
[actuation]
angular_frequency = 0.04
force = 1e-4
[[particle]]
center = [16.0, 20.0, 12.0]
radius = 4.0
subdivisions = 2
[run]
steps = 1000
backend = "cpu"
[output]
every = 0
"#;

/// The allocations of 50 warm coupled steps of [`SCENE`], with the CPU backend's overlap of the
/// stream-collide on or off.
fn warm_step_allocations(overlap: bool) -> u64 {
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(2)
        .build()
        .expect("a thread pool");
    pool.install(|| {
        let src = SceneSource::parse(SCENE, "allocations.toml").expect("parses");
        let plan = Plan::from_scene(&src).expect("the scene is valid");
        let fluid = open_backend(&plan, BackendChoice::Cpu).expect("CPU backend");
        let mut sim = Simulation::new(plan, fluid).expect("the bodies build");
        sim.fluid_mut().set_overlap(overlap);
        // Warm-up: the scratch lists grow to the lengths of this motion.
        for _ in 0..200 {
            sim.step().expect("the scene is stable");
        }
        let before = ALLOCATIONS.load(Ordering::SeqCst);
        COUNTING.store(true, Ordering::SeqCst);
        for _ in 0..50 {
            sim.step().expect("the scene is stable");
        }
        // The last step's stream-collide ends inside the count.
        sim.fluid_mut().finish().expect("the last step ends");
        COUNTING.store(false, Ordering::SeqCst);
        ALLOCATIONS.load(Ordering::SeqCst) - before
    })
}

/// Without the overlap a warm step allocates nothing; with it (the default), exactly one thing a
/// step: the box rayon puts the stream-collide's task in. Its channel and everything it reads
/// are kept from step to step.
#[test]
fn a_warm_coupled_step_allocates_nothing_but_its_overlapped_task() {
    let n = warm_step_allocations(false);
    assert_eq!(n, 0, "{n} allocations in 50 warm steps without the overlap");
    let n = warm_step_allocations(true);
    assert_eq!(
        n, 50,
        "{n} allocations in 50 warm overlapped steps, one a step expected"
    );
    // The counter sees an allocation where there is one.
    let before = ALLOCATIONS.load(Ordering::SeqCst);
    COUNTING.store(true, Ordering::SeqCst);
    let v = std::hint::black_box(vec![0u8; 64]);
    COUNTING.store(false, Ordering::SeqCst);
    drop(v);
    assert_eq!(ALLOCATIONS.load(Ordering::SeqCst) - before, 1);
}
