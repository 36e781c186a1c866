//! The run loop of a scene: its steps, and after each step the record stages the scene asks for,
//! at their cadences. [`record_stages`] derives the list of record stages from the scene once;
//! [`Run::step`] iterates exactly that list, so that what a run lists ([`Run::stages`]) is what
//! it does. Here it is decided, in one place, what is read back from the fluid after a step: at
//! most one field read-back per step, shared by every stage that needs the fields (the last
//! step's whole-state check, a snapshot, the velocity samples of the plane averages and tracers),
//! and nothing at all on a step that is due for no record.
//!
//! This module writes nothing: what is to be recorded goes to a [`RunSink`] (in `ciliasim run`
//! the HDF5 recorder and the progress bar; in tests a counter). Stop requests come from the sink
//! too; signals, files and the terminal are the caller's.

use super::measure::{Measurements, StepRecords};
use super::{Diagnostics, SimError, Simulation, Stage};
use crate::fluid::Fields;
use crate::output::CheckpointOut;
use crate::scene::Plan;

/// What a sink fails with: any error, kept whole as the source of the [`RunError`].
pub type SinkError = Box<dyn std::error::Error + Send + Sync + 'static>;

/// Where a run hands what it records. Each method takes one record; the run decides when.
pub trait RunSink {
    /// Whether the run is asked to stop before its next step; asked before every step. On `true`
    /// the run writes a checkpoint of its current state and ends.
    fn stop_requested(&mut self) -> bool {
        false
    }

    /// The step the run has just reached, after every step (nothing is read back for it).
    fn reached(&mut self, _step: u64) {}

    /// Progress, every [`PROGRESS_EVERY`] steps and at the last step (nothing is read back).
    fn progress(&mut self, _step: u64) {}

    /// The normalisation of the measurements and the planes and tracers they hold, once before
    /// the first step.
    fn measurement_setup(&mut self, measurements: &Measurements) -> Result<(), SinkError>;

    /// One row of whole-domain diagnostics.
    fn diagnostics(&mut self, diagnostics: &Diagnostics) -> Result<(), SinkError>;

    /// The density and velocity of every cell at `step`.
    fn snapshot(&mut self, step: u64, fields: &Fields) -> Result<(), SinkError>;

    /// The measurements a step produced (at least one record) and the averages so far.
    fn measurements(
        &mut self,
        records: &StepRecords,
        measurements: &Measurements,
    ) -> Result<(), SinkError>;

    /// One record of every body, as the simulation holds them.
    fn bodies(&mut self, sim: &Simulation) -> Result<(), SinkError>;

    /// The tracer positions of every seeded plane at `step`.
    fn tracers(&mut self, step: u64, planes: &[Vec<[f64; 3]>]) -> Result<(), SinkError>;

    /// One record of every body's surface mesh.
    fn meshes(&mut self, sim: &Simulation) -> Result<(), SinkError>;

    /// A checkpoint of the whole state, which has passed the stability guard; its populations
    /// stream from the fluid backend as they are written.
    fn checkpoint(&mut self, checkpoint: &mut CheckpointOut) -> Result<(), SinkError>;
}

/// Steps between [`RunSink::progress`] calls.
pub const PROGRESS_EVERY: u64 = 50;

/// How a run ended, when it did not fail.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Outcome {
    /// Every step of the scene ran.
    Completed,
    /// The sink asked to stop; a checkpoint of this step was written.
    Interrupted { step: u64 },
}

/// What a run can fail with. The messages name the step.
#[derive(Debug, thiserror::Error)]
pub enum RunError {
    /// A step failed.
    #[error("the run stopped at step {step}")]
    Step {
        step: u64,
        #[source]
        source: SimError,
    },
    /// The state after a step failed the stability guard, or a read-back failed.
    #[error(transparent)]
    Sim(#[from] SimError),
    /// A checkpoint was due (or a stop was asked for) but the state fails the guard: an unstable
    /// state is never kept.
    #[error("no checkpoint written: the state of step {step} fails the stability guard")]
    Unkept {
        step: u64,
        #[source]
        source: SimError,
    },
    /// The sink could not take a record.
    #[error("writing the {what} of step {step}")]
    Record {
        what: &'static str,
        step: u64,
        #[source]
        source: SinkError,
    },
    /// The sink could not take the description of the measurements.
    #[error("writing the description of the measurements")]
    Setup(#[source] SinkError),
}

/// The record stages a run of `plan` performs after each step, in the order it performs them.
/// Each is listed only when the scene asks for it; [`Stage::Diagnostics`] always is, since the
/// stability guard and the last step's check belong to every run.
pub fn record_stages(plan: &Plan) -> Vec<Stage> {
    let mut stages = vec![Stage::Diagnostics];
    if plan.fields_every > 0 {
        stages.push(Stage::Snapshots);
    }
    if let Some(m) = Measurements::planned(plan) {
        stages.push(Stage::Measurements);
        if !m.planes.is_empty() {
            stages.push(Stage::PlaneAverages);
        }
        if !m.tracers.is_empty() {
            stages.push(Stage::Tracers);
        }
    }
    if bodies_every(plan) > 0 {
        stages.push(Stage::BodyRecords);
    }
    if plan.meshes_every > 0 {
        stages.push(Stage::Meshes);
    }
    if plan.checkpoint_every > 0 {
        stages.push(Stage::Checkpoints);
    }
    stages
}

/// Steps between body records (0 without bodies).
fn bodies_every(plan: &Plan) -> u64 {
    plan.bodies.as_ref().map(|b| b.record_every).unwrap_or(0)
}

/// A run in progress: the simulation, its measurements, and the record stages it performs.
pub struct Run {
    /// The record stages, derived from the scene once ([`record_stages`]).
    records: Vec<Stage>,
    state: RunState,
}

/// What the record stages act on.
struct RunState {
    sim: Simulation,
    measurements: Option<Measurements>,
    scene_text: String,
}

impl Run {
    /// A run of `sim` from the step it stands at (0, or the step of a restored checkpoint).
    /// `scene_text` goes into every checkpoint, so that only this scene can resume from it.
    pub fn new(sim: Simulation, scene_text: &str) -> Self {
        let measurements = sim
            .solids()
            .and_then(|s| Measurements::new(sim.plan(), s, sim.step_count()));
        let records = record_stages(sim.plan());
        assert_eq!(
            records.contains(&Stage::Measurements),
            measurements.is_some(),
            "the measurement stage should be listed exactly when the scene's measurements are built"
        );
        Self {
            records,
            state: RunState {
                sim,
                measurements,
                scene_text: scene_text.into(),
            },
        }
    }

    /// Every stage of this run, in order: those of each step, then the record stages.
    pub fn stages(&self) -> Vec<Stage> {
        let mut s = self.state.sim.stages.clone();
        s.extend(&self.records);
        s
    }

    pub fn simulation(&self) -> &Simulation {
        &self.state.sim
    }

    /// The simulation, as the run left it.
    pub fn into_simulation(self) -> Simulation {
        self.state.sim
    }

    /// The measurements, when the scene takes any.
    pub fn measurements(&self) -> Option<&Measurements> {
        self.state.measurements.as_ref()
    }

    /// Runs to the scene's last step, or until the sink asks to stop: the records of the step the
    /// run starts at, then every step with its records.
    pub fn run(&mut self, sink: &mut dyn RunSink) -> Result<Outcome, RunError> {
        self.start(sink)?;
        while self.state.sim.step_count() < self.state.sim.plan().steps {
            if sink.stop_requested() {
                let step = self.state.sim.step_count();
                self.state.checkpoint(sink)?;
                return Ok(Outcome::Interrupted { step });
            }
            self.step(sink)?;
        }
        Ok(Outcome::Completed)
    }

    /// The records of the state the run starts in: the description of the measurements, and the
    /// diagnostics, body records and meshes when the scene records them at all.
    pub fn start(&mut self, sink: &mut dyn RunSink) -> Result<(), RunError> {
        let RunState {
            sim, measurements, ..
        } = &mut self.state;
        if let Some(m) = measurements {
            sink.measurement_setup(m).map_err(RunError::Setup)?;
        }
        let n = sim.step_count();
        for stage in &self.records {
            match stage {
                Stage::Diagnostics if sim.plan().diagnostics_every > 0 => {
                    // The guard's reduction gives the row: no fields are read back for it.
                    let d = sim.guard()?;
                    record(sink.diagnostics(&d), "diagnostics", n)?;
                }
                Stage::BodyRecords => record(sink.bodies(sim), "body records", n)?,
                Stage::Meshes => record(sink.meshes(sim), "body meshes", n)?,
                // The guard and the checkpoint have nothing new to check, snapshots start after
                // the first step, and the measurements start from the bodies as they are.
                _ => {}
            }
        }
        Ok(())
    }

    /// One step, then each record stage that is due after it.
    pub fn step(&mut self, sink: &mut dyn RunSink) -> Result<(), RunError> {
        let sim = &mut self.state.sim;
        let next = sim.step_count() + 1;
        sim.step()
            .map_err(|source| RunError::Step { step: next, source })?;
        let n = sim.step_count();
        let last = n == sim.plan().steps;
        sink.reached(n);
        let mut fields = StepFields::default();
        for &stage in &self.records {
            self.state.perform(stage, &mut fields, sink)?;
        }
        if n.is_multiple_of(PROGRESS_EVERY) || last {
            sink.progress(n);
        }
        Ok(())
    }
}

impl RunState {
    /// Performs one record stage after the step just taken, if the scene's cadence has it due.
    fn perform(
        &mut self,
        stage: Stage,
        fields: &mut StepFields,
        sink: &mut dyn RunSink,
    ) -> Result<(), RunError> {
        let RunState {
            sim, measurements, ..
        } = self;
        let n = sim.step_count();
        let due = sim.readbacks_due();
        match stage {
            Stage::Diagnostics => {
                // The last step is always checked, and with the populations too: a run must not
                // be reported as completed with a state that blew up after the last regular check.
                let diagnostics = if due.snapshot {
                    // The snapshot reads the fields anyway: the diagnostics come from them.
                    let (d, f) = if due.last {
                        sim.check_state()?
                    } else {
                        sim.diagnostics()?
                    };
                    fields.0 = Some(f);
                    Some(d)
                } else if due.last {
                    // No fields for it: the stages after this one read them if they need them.
                    Some(sim.check_state_by_guard()?)
                } else {
                    // The guard's reduction: on the GPU a few numbers come back, not the fields.
                    due.guard.then(|| sim.guard()).transpose()?
                };
                if due.diagnostics
                    && let Some(d) = diagnostics
                {
                    record(sink.diagnostics(&d), "diagnostics", n)?;
                }
            }
            Stage::Snapshots => {
                if due.snapshot {
                    let f = fields.get(sim)?;
                    record(sink.snapshot(n, f), "field snapshot", n)?;
                }
            }
            Stage::Measurements => {
                let m = measurements
                    .as_mut()
                    .expect("the measurement stage is built with measurements");
                let solids = sim.solids().expect("measurements are built with bodies");
                let records = m.after_step(n, solids);
                if records != StepRecords::default() {
                    record(sink.measurements(&records, m), "measurements", n)?;
                }
            }
            Stage::PlaneAverages | Stage::Tracers => {
                let m = measurements
                    .as_mut()
                    .expect("the sampling stages are built with measurements");
                if m.wants_fields(n) {
                    let f = fields.get(sim)?;
                    let (layout, solid) = (&sim.plan().layout, sim.fluid().solid());
                    if stage == Stage::PlaneAverages {
                        m.sample_planes(f, layout, solid);
                    } else {
                        m.advect_tracers(f, layout, solid);
                    }
                }
            }
            Stage::BodyRecords => {
                if sim.due(bodies_every(sim.plan())) {
                    record(sink.bodies(sim), "body records", n)?;
                    if let Some(m) = measurements
                        && !m.tracers().is_empty()
                    {
                        record(sink.tracers(n, m.tracers()), "tracers", n)?;
                    }
                }
            }
            Stage::Meshes => {
                // Like snapshots, meshes are written at the last step too, so that the sidecar's
                // last time shows the bodies over the last fluid snapshot.
                if sim.due(sim.plan().meshes_every) || due.last {
                    record(sink.meshes(sim), "body meshes", n)?;
                }
            }
            Stage::Checkpoints => {
                if due.checkpoint {
                    // The last stage: the step's fields have served, and are let go before the
                    // checkpoint's own checks run.
                    fields.0 = None;
                    self.checkpoint(sink)?;
                }
            }
            step => unreachable!("the step stage {step:?} is the simulation's, not a record stage"),
        }
        Ok(())
    }

    /// Writes a checkpoint of the current state through `sink`, if it passes the whole
    /// stability guard.
    fn checkpoint(&mut self, sink: &mut dyn RunSink) -> Result<(), RunError> {
        let step = self.sim.step_count();
        let arrays = self
            .sim
            .check_for_checkpoint()
            .map_err(|source| RunError::Unkept { step, source })?;
        let written = self
            .sim
            .with_checkpoint_out(&self.scene_text, &arrays, |ck| sink.checkpoint(ck));
        record(written, "checkpoint", step)
    }
}

/// The fields of the step just taken, read back at most once whatever the stages that use them.
#[derive(Default)]
struct StepFields(Option<Fields>);

impl StepFields {
    fn get(&mut self, sim: &mut Simulation) -> Result<&Fields, SimError> {
        if self.0.is_none() {
            self.0 = Some(sim.fields()?);
        }
        Ok(self.0.as_ref().expect("read just above"))
    }
}

/// The sink's result, with the record and the step it was for.
fn record(result: Result<(), SinkError>, what: &'static str, step: u64) -> Result<(), RunError> {
    result.map_err(|source| RunError::Record { what, step, source })
}
