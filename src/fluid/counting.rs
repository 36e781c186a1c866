//! A fluid backend that counts what is asked of it: the calls of every [`FluidSolver`] method that
//! moves data between the host and the backend, and the host's waits on the device. Tests wrap a
//! backend in it to show that a scene's step does only what the scene calls for (no field read-back
//! without field output, no moving-boundary exchange without bodies), by counting, not by timing.

use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};

use super::{Fields, FluidError, FluidSolver, Grid, GuardStats, HostWaits, Link, NodeChange};

/// Calls counted so far; shared between the wrapper and whoever holds a [`CountingFluid::counts`].
#[derive(Debug, Default)]
pub struct CallCounts {
    pub steps: AtomicU64,
    pub fields: AtomicU64,
    pub guard_stats: AtomicU64,
    pub populations: AtomicU64,
    pub set_populations: AtomicU64,
    pub link_forces: AtomicU64,
    pub set_links: AtomicU64,
    pub moving_boundaries: AtomicU64,
    pub moving_exchanges: AtomicU64,
    pub body_forces: AtomicU64,
}

/// The counts at one moment.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct CountSnapshot {
    pub steps: u64,
    pub fields: u64,
    pub guard_stats: u64,
    pub populations: u64,
    pub set_populations: u64,
    pub link_forces: u64,
    pub set_links: u64,
    pub moving_boundaries: u64,
    pub moving_exchanges: u64,
    pub body_forces: u64,
}

impl CallCounts {
    pub fn snapshot(&self) -> CountSnapshot {
        let r = |c: &AtomicU64| c.load(Ordering::Relaxed);
        CountSnapshot {
            steps: r(&self.steps),
            fields: r(&self.fields),
            guard_stats: r(&self.guard_stats),
            populations: r(&self.populations),
            set_populations: r(&self.set_populations),
            link_forces: r(&self.link_forces),
            set_links: r(&self.set_links),
            moving_boundaries: r(&self.moving_boundaries),
            moving_exchanges: r(&self.moving_exchanges),
            body_forces: r(&self.body_forces),
        }
    }
}

fn bump(c: &AtomicU64) {
    c.fetch_add(1, Ordering::Relaxed);
}

/// Forwards every call to the wrapped backend and counts it.
pub struct CountingFluid {
    inner: Box<dyn FluidSolver>,
    counts: Arc<CallCounts>,
}

impl CountingFluid {
    pub fn new(inner: Box<dyn FluidSolver>) -> Self {
        Self {
            inner,
            counts: Arc::default(),
        }
    }

    /// The counters, to read after the wrapper has been handed to a simulation.
    pub fn counts(&self) -> Arc<CallCounts> {
        self.counts.clone()
    }
}

impl FluidSolver for CountingFluid {
    fn describe(&self) -> String {
        self.inner.describe()
    }
    fn device(&self) -> String {
        self.inner.device()
    }
    fn precision(&self) -> &'static str {
        self.inner.precision()
    }
    fn grid(&self) -> Grid {
        self.inner.grid()
    }
    fn solid(&self) -> &[bool] {
        self.inner.solid()
    }
    fn set_links(&mut self, links: &[Link]) -> Result<(), FluidError> {
        bump(&self.counts.set_links);
        self.inner.set_links(links)
    }
    fn set_moving_boundary(
        &mut self,
        changes: &[NodeChange],
        links: Option<&[Link]>,
    ) -> Result<(), FluidError> {
        bump(&self.counts.moving_boundaries);
        self.inner.set_moving_boundary(changes, links)
    }
    fn moving_exchange(
        &mut self,
        forces: &mut Vec<[f64; 3]>,
        nodes: &mut Vec<[f64; 4]>,
    ) -> Result<(), FluidError> {
        bump(&self.counts.moving_exchanges);
        self.inner.moving_exchange(forces, nodes)
    }
    fn set_body_force(&mut self, force: [f64; 3]) {
        bump(&self.counts.body_forces);
        self.inner.set_body_force(force)
    }
    fn step(&mut self) -> Result<(), FluidError> {
        bump(&self.counts.steps);
        self.inner.step()
    }
    // The methods with defaults are forwarded too: a default here would hide the backend's own.
    fn finish(&mut self) -> Result<(), FluidError> {
        self.inner.finish()
    }
    fn set_overlap(&mut self, overlap: bool) {
        self.inner.set_overlap(overlap)
    }
    fn overlaps(&self) -> bool {
        self.inner.overlaps()
    }
    fn stored_populations_are_f32(&self) -> bool {
        self.inner.stored_populations_are_f32()
    }
    fn set_uniform_flow(&mut self, u: [f64; 3]) -> Result<(), FluidError> {
        bump(&self.counts.set_populations);
        self.inner.set_uniform_flow(u)
    }
    fn set_fluctuations(
        &mut self,
        fluctuations: Option<crate::fluid::fluctuations::Fluctuations>,
        next_step: u64,
    ) -> Result<(), FluidError> {
        self.inner.set_fluctuations(fluctuations, next_step)
    }
    fn link_forces(&mut self, out: &mut Vec<[f64; 3]>) -> Result<(), FluidError> {
        bump(&self.counts.link_forces);
        self.inner.link_forces(out)
    }
    fn fields(&mut self) -> Result<Fields, FluidError> {
        bump(&self.counts.fields);
        self.inner.fields()
    }
    fn guard_stats(&mut self) -> Result<GuardStats, FluidError> {
        bump(&self.counts.guard_stats);
        self.inner.guard_stats()
    }
    fn populations(&mut self) -> Result<Vec<f64>, FluidError> {
        bump(&self.counts.populations);
        self.inner.populations()
    }
    fn set_populations(&mut self, g: &[f64]) -> Result<(), FluidError> {
        bump(&self.counts.set_populations);
        self.inner.set_populations(g)
    }
    fn stored_populations(&mut self) -> Result<super::Populations, FluidError> {
        bump(&self.counts.populations);
        self.inner.stored_populations()
    }
    fn set_stored_populations(&mut self, g: &super::Populations) -> Result<(), FluidError> {
        bump(&self.counts.set_populations);
        self.inner.set_stored_populations(g)
    }
    fn visit_directions(
        &mut self,
        visit: &mut dyn FnMut(usize, super::DirectionValues<'_>) -> std::ops::ControlFlow<()>,
    ) -> Result<(), FluidError> {
        bump(&self.counts.populations);
        self.inner.visit_directions(visit)
    }
    fn load_directions(
        &mut self,
        fill: &mut dyn FnMut(usize, super::DirectionSlot<'_>) -> std::ops::ControlFlow<()>,
    ) -> Result<(), FluidError> {
        bump(&self.counts.set_populations);
        self.inner.load_directions(fill)
    }
    fn population_outside(&mut self, bound: f64) -> Result<Option<(usize, f64)>, FluidError> {
        bump(&self.counts.populations);
        self.inner.population_outside(bound)
    }
    fn host_waits(&self) -> HostWaits {
        self.inner.host_waits()
    }
    fn gpu_mut(&mut self) -> Option<&mut super::gpu::GpuFluid> {
        self.inner.gpu_mut()
    }
}
