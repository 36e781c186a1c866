//! A warm coupled step on the CPU allocates nothing: the solid stage, the coupling and the fluid
//! keep their scratch between steps. Counted exactly, by a global allocator that counts the
//! allocations made while a flag is up; the steps run inside a thread pool, as `ciliasim run`
//! runs them, so that the parallel loops hand out their work through the workers' own queues.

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

#[test]
fn a_warm_coupled_step_allocates_nothing() {
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(2)
        .build()
        .expect("a thread pool");
    pool.install(|| {
        let src = SceneSource::parse(SCENE, "allocations.toml").expect("parses");
        let plan = Plan::from_scene(&src).expect("the scene is valid");
        let fluid = open_backend(&plan, BackendChoice::Cpu).expect("CPU backend");
        let mut sim = Simulation::new(plan, fluid).expect("the bodies build");
        // Warm-up: the scratch lists grow to the lengths of this motion.
        for _ in 0..200 {
            sim.step().expect("the scene is stable");
        }
        COUNTING.store(true, Ordering::SeqCst);
        for _ in 0..50 {
            sim.step().expect("the scene is stable");
        }
        COUNTING.store(false, Ordering::SeqCst);
    });
    let n = ALLOCATIONS.load(Ordering::SeqCst);
    assert_eq!(n, 0, "{n} allocations in 50 warm steps");
    // The counter sees an allocation where there is one.
    COUNTING.store(true, Ordering::SeqCst);
    let v = std::hint::black_box(vec![0u8; 64]);
    COUNTING.store(false, Ordering::SeqCst);
    drop(v);
    assert_eq!(ALLOCATIONS.load(Ordering::SeqCst), 1);
}
