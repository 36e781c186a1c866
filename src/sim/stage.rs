//! The stages of a run, and the one place that derives from a scene which of them it runs: those
//! of each step ([`step_stages`], what [`super::Simulation::step`] runs) and the record stages
//! after a step ([`super::run::record_stages`], what [`super::run::Run`] runs). It runs nothing.

use super::{run, solids};
use crate::scene::Plan;

/// A stage of a run: those of the time step ([`Simulation::step`](super::Simulation::step)), then the record stages that
/// follow a step at the scene's cadences ([`run::Run`]); [`Simulation::stages`](super::Simulation::stages) lists the ones a
/// scene runs.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Stage {
    /// Node changes and links of the moving surfaces at the start of the step, handed to the
    /// fluid backend (only with coupled bodies).
    Coupling,
    /// Giving the free particles' excess weight back to the fluid along the periodic axes of g, as
    /// a uniform body force over the fluid cells of the step (only with gravity along a periodic
    /// axis); added to the scene's body force.
    GravityBalance,
    /// Updating a time-dependent body force before each fluid step.
    OscillatingForce,
    /// Node changes, interpolated bounce-back on the fixed and moving links, and the fused
    /// stream-and-collide.
    Fluid,
    /// Reading the moving links' forces and the node changes' momenta back and spreading them
    /// onto the body nodes (only with coupled bodies).
    ForceSpreading,
    /// Velocity-Verlet substeps of the lattice-spring bodies, with the tip actuation and the
    /// fluid forces.
    Solids,
    /// The excess weight (weight less buoyancy) of the free particles, within the solid substeps
    /// (only with gravity).
    Gravity,
    /// The Morse contact search between particles, cilia and walls, within the solid substeps.
    Contact,
    /// The stability guard and the diagnostics records (at the scene's cadence), and the check of
    /// the whole state at the last step.
    Diagnostics,
    /// Reading fields back for snapshots (at the scene's cadence and at the last step).
    Snapshots,
    /// The period records and cilium shapes of `[measurements]`, from the bodies (every step,
    /// nothing read back).
    Measurements,
    /// Adding a velocity sample to the plane averages (at `measurements.fields_every`, reading
    /// the fields back).
    PlaneAverages,
    /// Advecting the tracers through a velocity sample (at `measurements.fields_every`, reading
    /// the fields back, once for both sampling stages).
    Tracers,
    /// The body records, and the tracer positions with them (at `output.bodies_every`).
    BodyRecords,
    /// The bodies' surface meshes (at `output.meshes_every` and at the last step).
    Meshes,
    /// A checkpoint of the whole state, checked first (at `output.checkpoint_every`).
    Checkpoints,
}

impl Stage {
    /// The stage's name, as listed by `ciliasim check` and at the start of a run.
    pub fn name(self) -> &'static str {
        match self {
            Stage::Coupling => "coupling",
            Stage::GravityBalance => "gravity balance",
            Stage::OscillatingForce => "oscillating force",
            Stage::Fluid => "fluid",
            Stage::ForceSpreading => "force spreading",
            Stage::Solids => "solids",
            Stage::Gravity => "gravity",
            Stage::Contact => "contact",
            Stage::Diagnostics => "diagnostics",
            Stage::Snapshots => "snapshots",
            Stage::Measurements => "measurements",
            Stage::PlaneAverages => "plane averages",
            Stage::Tracers => "tracers",
            Stage::BodyRecords => "body records",
            Stage::Meshes => "meshes",
            Stage::Checkpoints => "checkpoints",
        }
    }

    /// Whether this record stage reads the fluid's state back from the backend (fields,
    /// populations, or the guard's reduction) when it is due.
    pub fn reads_back(self) -> bool {
        matches!(
            self,
            Stage::Diagnostics
                | Stage::Snapshots
                | Stage::PlaneAverages
                | Stage::Tracers
                | Stage::Checkpoints
        )
    }

    /// The names of `stages`, in order, comma separated.
    pub fn list(stages: &[Stage]) -> String {
        stages
            .iter()
            .map(|s| s.name())
            .collect::<Vec<_>>()
            .join(", ")
    }
}

/// The stages of every step of `plan`, in order, with its bodies built (`solids`, when it has
/// any): what [`Simulation::step`](super::Simulation::step) runs.
pub fn step_stages(plan: &Plan, solids: Option<&solids::SolidStage>) -> Vec<Stage> {
    let coupled = solids.is_some() && plan.bodies.as_ref().is_some_and(|b| b.coupled);
    let gravity = plan.bodies.as_ref().and_then(|b| b.gravity);
    let mut stages = Vec::new();
    if coupled {
        stages.push(Stage::Coupling);
        // After the coupling: the cells the bodies cover in this step are known.
        if gravity.is_some_and(|g| g.is_balanced()) {
            stages.push(Stage::GravityBalance);
        }
    }
    if plan.body_force_omega != 0.0 {
        stages.push(Stage::OscillatingForce);
    }
    stages.push(Stage::Fluid);
    if coupled {
        stages.push(Stage::ForceSpreading);
    }
    if let Some(s) = solids {
        stages.push(Stage::Solids);
        if gravity.is_some() {
            stages.push(Stage::Gravity);
        }
        if s.has_contact() {
            stages.push(Stage::Contact);
        }
    }
    stages
}

/// Every stage a run of `plan` performs: those of each step, then the record stages after it.
pub fn run_stages(plan: &Plan, solids: Option<&solids::SolidStage>) -> Vec<Stage> {
    let mut s = step_stages(plan, solids);
    s.extend(run::record_stages(plan));
    s
}
