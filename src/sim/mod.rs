//! The stepper, assembled from a scene: only the stages a scene calls for are built and run.
//!
//! The list of [`Stage`]s built from the scene is the step itself: [`Simulation::step`] runs
//! exactly that list, in order, and [`run::Run`] runs the record stages after it (diagnostics,
//! snapshots, measurements, checkpoints), from the list [`run::record_stages`] derives once. A
//! fluid-only scene with fixed walls builds its links once, hands them to the backend and never
//! synchronises with it inside the time loop, except at the diagnostics and stability-check
//! cadence the scene asks for. A scene with coupled bodies runs, per step: the coupling (surfaces
//! at time t to node changes and links, handed to the backend), the fluid step, the force
//! read-back and its spreading onto the nodes, then the solid substeps that take the bodies to
//! t + 1 under those forces. With gravity, the free particles take their excess weight
//! within the substeps, and along the periodic axes of g the fluid takes the opposite force,
//! spread over its cells of that step, so that the periodic frame gains no momentum
//! (`crate::scene::gravity`). This module owns no numerics of its own: the fluid is a
//! [`FluidSolver`], the bodies a [`solids::SolidStage`], the moving boundary a [`Coupling`];
//! writing the records is the caller's ([`run::RunSink`]).

mod checks;
pub mod measure;
pub mod run;
pub mod solids;
mod stage;

pub use checks::POPULATION_BOUND;
pub use stage::{Stage, run_stages, step_stages};

use crate::coupling::{BodySurface, Coupling, CouplingError};
use crate::fluid::cpu::CpuFluid;
use crate::fluid::links::build_static_walls;
use crate::fluid::{DirectionValues, Fields, FluidError, FluidSetup, FluidSolver};
use crate::scene::Plan;
use crate::scene::plan::{BackendChoice, Precision};
use std::ops::ControlFlow;
use std::time::{Duration, Instant};

/// Wall-clock time spent in each stage of the step since the run started, for reports. The
/// host's waits for the fluid backend's work in flight ([`FluidSolver::host_waits`]) are taken
/// out of the stage they fall in and counted in `wait`, so that each stage holds its own work.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct StageTimes {
    pub steps: u64,
    /// Link finding and node changes on the host.
    pub coupling: Duration,
    /// Handing the moving boundary to the backend (validation, the moving links' check, staging
    /// for the GPU; on the CPU the node changes on the lattice).
    pub upload: Duration,
    /// The fluid step (on the GPU: recording and queueing it; on the CPU with the overlap: the
    /// links and the start of the stream-collide, whose rest runs beside the next stages).
    pub fluid: Duration,
    /// Reading the moving forces back and converting them.
    pub readback: Duration,
    pub spreading: Duration,
    pub solids: Duration,
    /// The host's waits for the backend's work in flight, in any stage: on the CPU for the
    /// stream-collide the last step left running (mostly before the node changes, in upload's
    /// place; the waiting thread runs its rows meanwhile), on the GPU for the device (the forces'
    /// read-back, the queue's bound, staging buffers).
    pub wait: Duration,
}

impl StageTimes {
    /// The time spent between `earlier` and `self`, two readings of one run.
    pub fn since(&self, earlier: &StageTimes) -> StageTimes {
        StageTimes {
            steps: self.steps.saturating_sub(earlier.steps),
            coupling: self.coupling.saturating_sub(earlier.coupling),
            upload: self.upload.saturating_sub(earlier.upload),
            fluid: self.fluid.saturating_sub(earlier.fluid),
            readback: self.readback.saturating_sub(earlier.readback),
            spreading: self.spreading.saturating_sub(earlier.spreading),
            solids: self.solids.saturating_sub(earlier.solids),
            wait: self.wait.saturating_sub(earlier.wait),
        }
    }

    /// The stages' times added up, the waits included.
    pub fn total(&self) -> Duration {
        self.coupling
            + self.upload
            + self.fluid
            + self.readback
            + self.spreading
            + self.solids
            + self.wait
    }

    /// One line per stage with milliseconds per step.
    pub fn report(&self) -> String {
        let per = |d: Duration| d.as_secs_f64() * 1e3 / self.steps.max(1) as f64;
        format!(
            "per step: coupling {:.3} ms, upload {:.3} ms, fluid {:.3} ms, readback {:.3} ms, \
             spreading {:.3} ms, solids {:.3} ms, wait {:.3} ms",
            per(self.coupling),
            per(self.upload),
            per(self.fluid),
            per(self.readback),
            per(self.spreading),
            per(self.solids),
            per(self.wait)
        )
    }

    /// Adds `elapsed`, a stage's wall-clock time in which the host waited `waited` for the
    /// backend, to `stage` (less the wait) and to the waits.
    fn add(stage: &mut Duration, wait: &mut Duration, elapsed: Duration, waited: Duration) {
        *stage += elapsed.saturating_sub(waited);
        *wait += waited.min(elapsed);
    }
}

/// The read-backs due after a step (see [`Simulation::readbacks_due`]).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Readbacks {
    /// The run's last step: its state is checked whole (`check_state`).
    pub last: bool,
    /// A diagnostics record is written.
    pub diagnostics: bool,
    /// A field snapshot is written: the fields are read back (and give the diagnostics).
    pub snapshot: bool,
    /// The guard's reduction runs (a few numbers back, not the fields): for the diagnostics or
    /// the stability check when no snapshot reads the fields anyway.
    pub guard: bool,
    /// A checkpoint is written (the populations are read back).
    pub checkpoint: bool,
}

/// What a run can fail with.
#[derive(Debug, thiserror::Error)]
pub enum SimError {
    /// The fluid backend failed.
    #[error(transparent)]
    Fluid(#[from] FluidError),
    /// A solid body could not be built or blew up. (The message carries the cause, so it is not
    /// also given as a source: error chains would print it twice.)
    #[error("solid bodies: {0}")]
    Solid(crate::solid::SolidError),
    /// The moving boundary between bodies and fluid could not be built.
    #[error("coupling the bodies to the fluid: {0}")]
    Coupling(CouplingError),
    /// A checkpoint does not belong to this scene.
    #[error("checkpoint cannot resume this run: {0}")]
    Checkpoint(String),
    /// The run became numerically unstable.
    #[error(
        "the run became unstable at step {step}: {cause}. Lower the driving (body force, wall speed), raise the \
         viscosity or refine the lattice"
    )]
    Unstable { step: u64, cause: String },
}

impl From<crate::solid::SolidError> for SimError {
    fn from(e: crate::solid::SolidError) -> Self {
        SimError::Solid(e)
    }
}

impl From<CouplingError> for SimError {
    fn from(e: CouplingError) -> Self {
        SimError::Coupling(e)
    }
}

/// Whole-domain diagnostics of one step.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Diagnostics {
    pub step: u64,
    /// Total mass of the fluid cells.
    pub mass: f64,
    /// Total momentum of the fluid cells (physical, half-force velocity times density).
    pub momentum: [f64; 3],
    /// Largest fluid speed.
    pub max_speed: f64,
}

/// The coupling stage and the buffers it exchanges with the fluid backend.
struct CouplingStage {
    coupling: Coupling,
    link_forces: Vec<[f64; 3]>,
    node_exchange: Vec<[f64; 4]>,
    /// False until the first fluid step after the bodies were placed (or restored): the cells
    /// covered then are the bodies' own volume, not fluid they took.
    charge_changes: bool,
    /// The bodies' surfaces handed to the coupling, kept empty between steps for its allocation.
    surfaces: Vec<BodySurface<'static>>,
}

/// An empty vector on the allocation of `v`, for surfaces borrowed for another lifetime: `collect`
/// from a vector's own `into_iter` reuses its buffer where the element layouts agree (the
/// standard library's in-place collection), and no element is carried over, so a step allocates
/// no list of surfaces once warm (`tests/step_allocations.rs`).
fn recycle<'b>(mut v: Vec<BodySurface<'_>>) -> Vec<BodySurface<'b>> {
    v.clear();
    v.into_iter()
        .map(|_| unreachable!("the vector is empty"))
        .collect()
}

/// The particles' excess weight given back to the fluid along the periodic axes of g.
struct GravityBalance {
    /// The total force on the fluid: minus the excess weight, along the balanced axes only.
    total: [f64; 3],
    /// Fluid cells without the bodies: the cells not fixed solid.
    fixed_fluid_cells: usize,
    /// The fluid cells the body force was last spread over (0 before the first step): the fixed
    /// fluid cells less those the bodies cover.
    cells: usize,
    /// `total` over `cells`: the body force density the balance adds.
    per_cell: [f64; 3],
}

/// The force of every moving link and the momentum and mass of every node change of one step.
pub type MovingExchange<'a> = (&'a [[f64; 3]], &'a [[f64; 4]]);

/// A fluid backend's lattice as the population source of a checkpoint being written: its
/// directions as [`FluidSolver::visit_directions`] hands them over.
pub struct FluidPopulations<'a>(pub &'a mut dyn FluidSolver);

/// The body states of a checkpoint by name (node positions and velocities, the coupling's
/// covered cells and last forces).
pub type BodyState = std::collections::BTreeMap<String, Vec<f64>>;

impl crate::output::PopulationSource for FluidPopulations<'_> {
    fn directions(&self) -> usize {
        crate::lattice::Q
    }

    fn each_direction(
        &mut self,
        take: &mut dyn FnMut(usize, DirectionValues<'_>) -> Result<(), crate::output::OutputError>,
    ) -> Result<(), crate::output::OutputError> {
        let mut failed = None;
        let read = self
            .0
            .visit_directions(&mut |i, values| match take(i, values) {
                Ok(()) => ControlFlow::Continue(()),
                Err(e) => {
                    failed = Some(e);
                    ControlFlow::Break(())
                }
            });
        if let Some(e) = failed {
            return Err(e);
        }
        read.map_err(|e| crate::output::OutputError::Populations {
            reason: e.to_string(),
        })
    }
}

/// One run in progress.
pub struct Simulation {
    plan: Plan,
    fluid: Box<dyn FluidSolver>,
    solids: Option<solids::SolidStage>,
    coupling: Option<CouplingStage>,
    /// Present when gravity acts along a periodic axis.
    balance: Option<GravityBalance>,
    /// The stages of one step, in order, as built from the scene.
    stages: Vec<Stage>,
    step: u64,
    times: StageTimes,
}

/// Opens the fluid backend a plan asks for, or the one given on the command line.
pub fn open_backend(
    plan: &Plan,
    choice: BackendChoice,
) -> Result<Box<dyn FluidSolver>, FluidError> {
    let walls = build_static_walls(&plan.layout, &plan.shapes);
    let setup = FluidSetup {
        grid: plan.layout.grid,
        solid: walls.solid.clone(),
        relaxation: plan.collision.into(),
        rho0: plan.rho0,
        body_force: plan.body_force_at(0.0),
    };
    let gpu_wanted = match choice {
        BackendChoice::Gpu => true,
        BackendChoice::Cpu => false,
        // A hardware GPU when there is one (and the scene does not ask for f64, which the GPU
        // lacks); otherwise the CPU backend, which ran 2 to 4 times faster than the software
        // adapter on 2 cores, even in f64 (README, throughput).
        BackendChoice::Auto => {
            plan.gpu_only()
                || (plan.precision != Some(Precision::F64)
                    && crate::fluid::gpu::hardware_gpu_present())
        }
    };
    let mut fluid: Box<dyn FluidSolver> = if gpu_wanted {
        if plan.precision == Some(Precision::F64) {
            return Err(FluidError::Gpu(
                "the GPU backend computes in f32; the scene asks for fluid.precision = \"f64\""
                    .into(),
            ));
        }
        use crate::fluid::gpu::{GpuDevice, GpuFluid, Storage};
        let storage = if plan.precision == Some(Precision::F16) {
            Storage::F16
        } else {
            Storage::F32
        };
        let mut gpu = GpuFluid::with_layout(GpuDevice::open()?, setup, storage, plan.streaming)?;
        if let Some(size) = plan.workgroup {
            gpu.set_stream_workgroup(size)?;
        }
        Box::new(gpu)
    } else {
        if plan.workgroup.is_some() {
            log::warn!(
                "fluid.workgroup sets the GPU's stream-collide kernel; this run is on the CPU \
                 backend, which has no workgroups"
            );
        }
        match plan.precision.unwrap_or(Precision::F64) {
            Precision::F64 => Box::new(CpuFluid::<f64>::with_streaming(setup, plan.streaming)?),
            Precision::F32 => Box::new(CpuFluid::<f32>::with_streaming(setup, plan.streaming)?),
            Precision::F16 => {
                return Err(FluidError::Gpu(
                    "16-bit population storage is a GPU option; the CPU backend stores f32 or f64"
                        .into(),
                ));
            }
        }
    };
    let u = plan.initial_velocity;
    if u != [0.0; 3] {
        fluid.set_uniform_flow(u)?;
    }
    fluid.set_links(&walls.links)?;
    if plan.fluctuations.is_some() {
        fluid.set_fluctuations(plan.fluctuations, 0)?;
    }
    Ok(fluid)
}

impl Simulation {
    /// Assembles the stepper: the bodies are built only when the scene has some, and coupled to
    /// the fluid unless the scene says not.
    pub fn new(plan: Plan, fluid: Box<dyn FluidSolver>) -> Result<Self, SimError> {
        let lengths = plan.layout.size.map(|n| n as f64);
        let solids = match &plan.bodies {
            Some(b) => Some(solids::SolidStage::new(b, lengths, plan.layout.periodic)?),
            None => None,
        };
        let coupled = plan.bodies.as_ref().is_some_and(|b| b.coupled);
        let gravity = plan.bodies.as_ref().and_then(|b| b.gravity);
        let mut balance = None;
        let coupling = match &solids {
            Some(s) if coupled => {
                let walls = build_static_walls(&plan.layout, &plan.shapes);
                if let Some(g) = gravity.filter(|g| g.is_balanced()) {
                    let weight = s.excess_weight();
                    balance =
                        Some(GravityBalance {
                            total: std::array::from_fn(|a| {
                                if g.balanced[a] { -weight[a] } else { 0.0 }
                            }),
                            fixed_fluid_cells: walls.solid.iter().filter(|s| !**s).count(),
                            cells: 0,
                            per_cell: [0.0; 3],
                        });
                }
                Some(CouplingStage {
                    coupling: Coupling::new(&plan.layout, &walls, s.body_names(), plan.max_speed),
                    link_forces: Vec::new(),
                    node_exchange: Vec::new(),
                    charge_changes: false,
                    surfaces: Vec::new(),
                })
            }
            _ => None,
        };
        let stages = step_stages(&plan, solids.as_ref());
        Ok(Self {
            plan,
            fluid,
            solids,
            coupling,
            balance,
            stages,
            step: 0,
            times: StageTimes::default(),
        })
    }

    /// The coupling stage, when the bodies are coupled.
    pub fn coupling(&self) -> Option<&Coupling> {
        self.coupling.as_ref().map(|c| &c.coupling)
    }

    /// The fluid backend.
    pub fn fluid(&self) -> &dyn FluidSolver {
        self.fluid.as_ref()
    }

    /// The fluid backend, to set an initial state before the first step.
    pub fn fluid_mut(&mut self) -> &mut dyn FluidSolver {
        self.fluid.as_mut()
    }

    /// What the moving boundary exchanged in the last step: the force of every moving link and the
    /// momentum and mass of every node change, as read back from the fluid backend.
    pub fn last_exchange(&self) -> Option<MovingExchange<'_>> {
        self.coupling
            .as_ref()
            .map(|c| (&c.link_forces[..], &c.node_exchange[..]))
    }

    /// Fluid cells next to a covered cell without a link to it (see
    /// [`Coupling::missing_links`]); empty without coupled bodies.
    pub fn missing_links(&self) -> Vec<(usize, usize)> {
        self.coupling
            .as_ref()
            .map(|c| c.coupling.missing_links())
            .unwrap_or_default()
    }

    /// Time spent per stage so far.
    pub fn stage_times(&self) -> StageTimes {
        self.times
    }

    /// Counts of the coupling's last update (covered cells, node changes, links), when coupled.
    pub fn coupling_stats(&self) -> Option<crate::coupling::CouplingStats> {
        self.coupling.as_ref().map(|c| c.coupling.stats())
    }

    /// The split of the coupling stage's time so far, for a scene with coupled bodies.
    pub fn coupling_times(&self) -> Option<crate::coupling::CouplingTimes> {
        self.coupling.as_ref().map(|c| c.coupling.times())
    }

    /// Everything needed to continue this run later: populations, step and body states, with a
    /// copy of the populations held (for tests and tools; a run writes its checkpoints through
    /// [`Simulation::with_checkpoint_out`], which holds none).
    pub fn checkpoint(&mut self, scene_text: &str) -> Result<crate::output::Checkpoint, SimError> {
        let arrays = self.body_state();
        self.checkpoint_with(scene_text, arrays)
    }

    /// [`Simulation::checkpoint`] keeping the body states `arrays`, already taken.
    fn checkpoint_with(
        &mut self,
        scene_text: &str,
        arrays: BodyState,
    ) -> Result<crate::output::Checkpoint, SimError> {
        let g = self.plan.layout.grid;
        Ok(crate::output::Checkpoint {
            step: self.step,
            time: self.step as f64,
            size: [g.nx, g.ny, g.nz],
            populations: self.fluid.stored_populations()?,
            arrays,
            scene_text: scene_text.into(),
        })
    }

    /// The body states a checkpoint keeps, by name.
    fn body_state(&self) -> BodyState {
        let mut arrays = std::collections::BTreeMap::new();
        if let Some(solids) = &self.solids {
            arrays.extend(solids.state());
        }
        if let Some(c) = &self.coupling {
            arrays.insert("coupling_covered".into(), c.coupling.state());
            arrays.insert(
                "coupling_previous_forces".into(),
                c.coupling.previous_forces(),
            );
        }
        arrays
    }

    /// Hands `write` this run's checkpoint with the populations streamed from the fluid backend
    /// one direction at a time ([`FluidSolver::visit_directions`]): what [`Simulation::checkpoint`]
    /// holds, without the copy of the lattice. `arrays` are the body states that
    /// [`Simulation::check_for_checkpoint`] checked just before.
    pub fn with_checkpoint_out<R>(
        &mut self,
        scene_text: &str,
        arrays: &BodyState,
        write: impl FnOnce(&mut crate::output::CheckpointOut) -> R,
    ) -> R {
        let g = self.plan.layout.grid;
        let mut source = FluidPopulations(self.fluid.as_mut());
        write(&mut crate::output::CheckpointOut {
            step: self.step,
            time: self.step as f64,
            size: [g.nx, g.ny, g.nz],
            populations: &mut source,
            arrays,
            scene_text,
        })
    }

    /// Continues from a checkpoint of the same scene, held in memory.
    pub fn restore(
        &mut self,
        ck: &crate::output::Checkpoint,
        scene_text: &str,
    ) -> Result<(), SimError> {
        if ck.scene_text != scene_text {
            return Err(SimError::Checkpoint(
                "it was written by a different scene text; resume with the scene file the run started from".into(),
            ));
        }
        let g = self.plan.layout.grid;
        if ck.size != [g.nx, g.ny, g.nz] {
            return Err(SimError::Checkpoint(format!(
                "its lattice is {:?}, this scene's is {:?}",
                ck.size,
                [g.nx, g.ny, g.nz]
            )));
        }
        self.fluid.set_stored_populations(&ck.populations)?;
        self.restore_rest(ck.step, &ck.arrays)
    }

    /// Continues from a checkpoint opened for this run's layout
    /// ([`crate::output::open_checkpoint`], which compared its scene and lattice): the
    /// populations go from the file into the backend one direction at a time, each checked as
    /// it is read, so the host never holds the whole lattice twice. A failure part way leaves the
    /// simulation unusable; it must be dropped.
    pub fn restore_from(&mut self, ck: &crate::output::OpenCheckpoint) -> Result<(), SimError> {
        let mut failed = None;
        self.fluid
            .load_directions(&mut |i, slot| match ck.read_direction(i, slot) {
                Ok(()) => ControlFlow::Continue(()),
                Err(e) => {
                    failed = Some(e);
                    ControlFlow::Break(())
                }
            })?;
        if let Some(e) = failed {
            return Err(SimError::Checkpoint(format!("{e}")));
        }
        self.restore_rest(ck.step, &ck.arrays)
    }

    /// The rest of a restore once the populations are in: the step, the noise's key, the body
    /// states and the coupling's covered cells and last forces.
    fn restore_rest(
        &mut self,
        step: u64,
        arrays: &std::collections::BTreeMap<String, Vec<f64>>,
    ) -> Result<(), SimError> {
        if self.plan.fluctuations.is_some() {
            // The draws of the steps to come are those an uninterrupted run would make.
            self.fluid.set_fluctuations(self.plan.fluctuations, step)?;
        }
        self.step = step;
        if let Some(b) = &mut self.balance {
            // Set again at the next step, for the cells the restored bodies cover.
            b.cells = 0;
        }
        if let Some(solids) = &mut self.solids {
            solids.restore(step as f64, |name| arrays.get(name).cloned())?;
        }
        if let Some(c) = &mut self.coupling {
            let state = arrays.get("coupling_covered").ok_or_else(|| {
                SimError::Checkpoint("it holds no covered cells of the coupled bodies".into())
            })?;
            let changes = c
                .coupling
                .restore(state)
                .map_err(|e| SimError::Checkpoint(format!("its covered cells: {e}")))?;
            // Covering leaves the populations alone: this only restores the mask.
            self.fluid.set_moving_boundary(changes, None)?;
            c.charge_changes = true;
            let previous = arrays.get("coupling_previous_forces").ok_or_else(|| {
                SimError::Checkpoint("it holds no last fluid forces of the coupled bodies".into())
            })?;
            c.coupling
                .restore_previous_forces(previous)
                .map_err(SimError::Checkpoint)?;
        }
        Ok(())
    }

    /// The solid stage, when the scene has bodies.
    pub fn solids(&self) -> Option<&solids::SolidStage> {
        self.solids.as_ref()
    }

    /// The solid stage, to set an initial state of the bodies before the first step.
    pub fn solids_mut(&mut self) -> Option<&mut solids::SolidStage> {
        self.solids.as_mut()
    }

    pub fn plan(&self) -> &Plan {
        &self.plan
    }

    pub fn step_count(&self) -> u64 {
        self.step
    }

    pub fn precision(&self) -> &'static str {
        self.fluid.precision()
    }

    pub fn device(&self) -> String {
        self.fluid.device()
    }

    pub fn backend_description(&self) -> String {
        self.fluid.describe()
    }

    /// The stepper's stages: those of every step, in order, then the record stages of a run that
    /// read the fluid back ([`Stage::reads_back`]), from the list [`run::Run`] iterates
    /// ([`run::Run::stages`] lists them all).
    pub fn stages(&self) -> Vec<Stage> {
        let mut s = self.stages.clone();
        s.extend(
            run::record_stages(&self.plan)
                .into_iter()
                .filter(|r| r.reads_back()),
        );
        s
    }

    /// Advances one LB step: runs the scene's stages in order.
    pub fn step(&mut self) -> Result<(), SimError> {
        let t = self.step as f64;
        for i in 0..self.stages.len() {
            let start = Instant::now();
            match self.stages[i] {
                Stage::Coupling => {
                    let (Some(c), Some(solids)) = (&mut self.coupling, &self.solids) else {
                        unreachable!("the coupling stage is built with bodies");
                    };
                    let mut surfaces = recycle(std::mem::take(&mut c.surfaces));
                    solids.surfaces_into(&mut surfaces);
                    let updated = c.coupling.update(&surfaces);
                    c.surfaces = recycle(surfaces);
                    updated?;
                    let mid = Instant::now();
                    self.times.coupling += mid - start;
                    let before = self.fluid.host_waits().waited;
                    self.fluid
                        .set_moving_boundary(c.coupling.changes(), c.coupling.links())?;
                    let waited = self.fluid.host_waits().waited.saturating_sub(before);
                    let times = &mut self.times;
                    StageTimes::add(&mut times.upload, &mut times.wait, mid.elapsed(), waited);
                }
                Stage::GravityBalance => {
                    let (Some(b), Some(c)) = (&mut self.balance, &self.coupling) else {
                        unreachable!("the balance is built with coupled bodies");
                    };
                    // Spread over exactly the cells the fluid step forces, so that the fluid
                    // takes the whole weight back; the count changes only when a cell is covered
                    // or uncovered.
                    let cells = b
                        .fixed_fluid_cells
                        .saturating_sub(c.coupling.covered_cells());
                    if cells != b.cells {
                        b.cells = cells;
                        b.per_cell = b.total.map(|f| f / cells.max(1) as f64);
                        if self.plan.body_force_omega == 0.0 {
                            self.fluid.set_body_force(self.fluid_body_force(t));
                        }
                    }
                }
                Stage::OscillatingForce => {
                    self.fluid.set_body_force(self.fluid_body_force(t));
                }
                Stage::Fluid => {
                    let before = self.fluid.host_waits().waited;
                    self.fluid.step()?;
                    let waited = self.fluid.host_waits().waited.saturating_sub(before);
                    let times = &mut self.times;
                    StageTimes::add(&mut times.fluid, &mut times.wait, start.elapsed(), waited);
                }
                Stage::ForceSpreading => {
                    let (Some(c), Some(solids)) = (&mut self.coupling, &mut self.solids) else {
                        unreachable!("the spreading stage is built with bodies");
                    };
                    let before = self.fluid.host_waits().waited;
                    self.fluid
                        .moving_exchange(&mut c.link_forces, &mut c.node_exchange)?;
                    let mid = Instant::now();
                    let waited = self.fluid.host_waits().waited.saturating_sub(before);
                    let times = &mut self.times;
                    StageTimes::add(&mut times.readback, &mut times.wait, mid - start, waited);
                    c.coupling.spread(
                        &c.link_forces,
                        &c.node_exchange,
                        c.charge_changes,
                        solids.fluid_forces_mut(),
                    );
                    c.charge_changes = true;
                    self.times.spreading += mid.elapsed();
                }
                Stage::Solids => {
                    let solids = self
                        .solids
                        .as_mut()
                        .expect("the solid stage is built with bodies");
                    solids.advance(t)?;
                    self.times.solids += start.elapsed();
                }
                // Weight and contact act inside the solid substeps.
                Stage::Gravity | Stage::Contact => {}
                record => unreachable!("the record stage {record:?} is the run's, not the step's"),
            }
        }
        self.step += 1;
        self.times.steps += 1;
        Ok(())
    }

    /// The body force density on the fluid in the step from t to t + 1: the scene's (steady, or
    /// F cos(omega t) at mid-step, where Guo's scheme evaluates it) plus the gravity balance.
    fn fluid_body_force(&self, t: f64) -> [f64; 3] {
        let f = self.plan.body_force_at(t + 0.5);
        match &self.balance {
            Some(b) => std::array::from_fn(|a| f[a] + b.per_cell[a]),
            None => f,
        }
    }

    /// The body force density the gravity balance adds to the fluid in the step being taken
    /// (zero without gravity along a periodic axis).
    pub fn gravity_balance(&self) -> [f64; 3] {
        self.balance.as_ref().map_or([0.0; 3], |b| b.per_cell)
    }

    /// What the run loop reads back after the step just taken, by the scene's cadences: the one
    /// schedule of [`run::Run`], so that tests can count what a scene makes it read.
    pub fn readbacks_due(&self) -> Readbacks {
        let p = &self.plan;
        let last = self.step == p.steps;
        let diagnostics = self.due(p.diagnostics_every);
        let snapshot = p.fields_every > 0 && (self.due(p.fields_every) || last);
        Readbacks {
            last,
            diagnostics,
            snapshot,
            guard: !snapshot && (diagnostics || self.due(p.check_every)),
            checkpoint: self.due(p.checkpoint_every),
        }
    }

    /// Whether this step is due for diagnostics, a stability check, or a snapshot.
    pub fn due(&self, every: u64) -> bool {
        every > 0 && self.step.is_multiple_of(every)
    }

    /// Density and velocity of every cell after the last step.
    pub fn fields(&mut self) -> Result<Fields, SimError> {
        Ok(self.fluid.fields()?)
    }
}
