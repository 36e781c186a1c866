//! The stability guard of the stepper: the diagnostics of a step from the fields or from the
//! backend's own reduction, and the check of the whole state (fields and populations) that the
//! last step and every checkpoint pass.

use super::{BodyState, Diagnostics, SimError, Simulation};
use crate::fluid::Fields;

impl Simulation {
    /// Computes the diagnostics of the current step and stops the run if it is unstable:
    /// a non-finite density or velocity, a non-positive density, or a speed above the scene's limit.
    pub fn diagnostics(&mut self) -> Result<(Diagnostics, Fields), SimError> {
        let fields = self.fluid.fields()?;
        let mut mass = 0.0;
        let mut momentum = [0.0; 3];
        let mut max_speed: f64 = 0.0;
        let mut fastest = 0;
        let solid = self.fluid.solid();
        for (c, (rho, u)) in fields.density.iter().zip(&fields.velocity).enumerate() {
            if solid[c] {
                continue;
            }
            if !rho.is_finite() || !u.iter().all(|v| v.is_finite()) {
                let p = self.plan.layout.position(c);
                return Err(SimError::Unstable {
                    step: self.step,
                    cause: format!(
                        "density or velocity is not finite at ({:.1}, {:.1}, {:.1})",
                        p[0], p[1], p[2]
                    ),
                });
            }
            if *rho <= 0.0 {
                let p = self.plan.layout.position(c);
                return Err(SimError::Unstable {
                    step: self.step,
                    cause: format!(
                        "density {rho:.3e} is not positive at ({:.1}, {:.1}, {:.1})",
                        p[0], p[1], p[2]
                    ),
                });
            }
            mass += rho;
            for a in 0..3 {
                momentum[a] += rho * u[a];
            }
            let speed = (u[0] * u[0] + u[1] * u[1] + u[2] * u[2]).sqrt();
            if speed > max_speed {
                max_speed = speed;
                fastest = c;
            }
        }
        if max_speed > self.plan.max_speed {
            let p = self.plan.layout.position(fastest);
            return Err(SimError::Unstable {
                step: self.step,
                cause: format!(
                    "the fluid speed reached {max_speed:.3} at ({:.1}, {:.1}, {:.1}), above run.max_speed = {}",
                    p[0], p[1], p[2], self.plan.max_speed
                ),
            });
        }
        Ok((
            Diagnostics {
                step: self.step,
                mass,
                momentum,
                max_speed,
            },
            fields,
        ))
    }
}

impl Simulation {
    /// The diagnostics of the current step and the stability guard, from the backend's own
    /// reduction ([`crate::fluid::FluidSolver::guard_stats`]): on the GPU a few numbers per 256
    /// cells are read back instead of the fields, and the CPU reduces them without holding them.
    /// The same checks as [`Simulation::diagnostics`], with the same messages; use that one when
    /// the fields are needed anyway (a snapshot).
    pub fn guard(&mut self) -> Result<Diagnostics, SimError> {
        let g = self.fluid.guard_stats()?;
        let place = |c: usize| {
            let p = self.plan.layout.position(c);
            format!("({:.1}, {:.1}, {:.1})", p[0], p[1], p[2])
        };
        if let Some(c) = g.non_finite {
            return Err(SimError::Unstable {
                step: self.step,
                cause: format!("density or velocity is not finite at {}", place(c)),
            });
        }
        if g.fluid_cells > 0 && g.min_density <= 0.0 {
            return Err(SimError::Unstable {
                step: self.step,
                cause: format!(
                    "density {:.3e} is not positive at {}",
                    g.min_density,
                    place(g.lowest)
                ),
            });
        }
        if g.max_speed > self.plan.max_speed {
            return Err(SimError::Unstable {
                step: self.step,
                cause: format!(
                    "the fluid speed reached {:.3} at {}, above run.max_speed = {}",
                    g.max_speed,
                    place(g.fastest),
                    self.plan.max_speed
                ),
            });
        }
        Ok(Diagnostics {
            step: self.step,
            mass: g.mass,
            momentum: g.momentum,
            max_speed: g.max_speed,
        })
    }
}

/// The largest population deviation |g_i| = |f_i - w_i rho_0|, in units of rho_0, that a stable
/// state has. The equilibrium of a density rho and speed u deviates from w_i rho_0 by
/// w_i (rho - rho_0) + w_i rho (3 c.u + 9/2 (c.u)^2 - 3/2 u^2), which stays below 0.7 rho_0 in every
/// direction for rho below 2 rho_0 and u below the speed of sound; a deviation past rho_0 means
/// the lattice has blown up even where density and speed still look plausible.
pub const POPULATION_BOUND: f64 = 1.0;

/// The guard on every state a run keeps: its last step and each checkpoint.
impl Simulation {
    /// The stability guard over the whole state: the field checks of
    /// [`Simulation::diagnostics`] and every population finite and within [`POPULATION_BOUND`].
    pub fn check_state(&mut self) -> Result<(Diagnostics, Fields), SimError> {
        let checked = self.diagnostics()?;
        self.check_populations()?;
        Ok(checked)
    }

    /// Every population finite and within [`POPULATION_BOUND`], searched where the backend keeps
    /// them (in place, or direction by direction).
    fn check_populations(&mut self) -> Result<(), SimError> {
        let bound = POPULATION_BOUND * self.plan.rho0;
        let outside = self.fluid.population_outside(bound)?;
        self.population_error(outside)
    }

    /// [`Simulation::check_state`] with the field checks from the backend's reduction
    /// ([`Simulation::guard`]): the same checks and diagnostics without reading the fields back
    /// (the CPU reduces them without holding them, the GPU on the device), for a last step that
    /// records no snapshot.
    pub fn check_state_by_guard(&mut self) -> Result<Diagnostics, SimError> {
        let checked = self.guard()?;
        self.check_populations()?;
        Ok(checked)
    }

    /// A checkpoint of the current state, only if the state passes the whole stability guard
    /// (fields, populations, body states): an unstable state is never kept.
    pub fn checked_checkpoint(
        &mut self,
        scene_text: &str,
    ) -> Result<crate::output::Checkpoint, SimError> {
        let arrays = self.check_for_checkpoint()?;
        self.checkpoint_with(scene_text, arrays)
    }

    /// The whole stability guard on the state a checkpoint would keep: the field checks (by the
    /// backend's reduction, [`Simulation::guard`], so the GPU reads no fields back), every
    /// population (searched in place or direction by direction, no copy) and every body state.
    /// Returns the body states it checked, for the checkpoint to keep
    /// ([`Simulation::with_checkpoint_out`]).
    pub fn check_for_checkpoint(&mut self) -> Result<BodyState, SimError> {
        self.check_state_by_guard()?;
        let arrays = self.body_state();
        for (name, values) in &arrays {
            if let Some(v) = values.iter().find(|v| !v.is_finite()) {
                return Err(SimError::Unstable {
                    step: self.step,
                    cause: format!("the body state {name} holds the non-finite value {v}"),
                });
            }
        }
        Ok(arrays)
    }

    /// What a checkpoint of this run must hold, for [`crate::output::read_checkpoint`].
    pub fn checkpoint_layout(&self, scene_text: &str) -> crate::output::CheckpointLayout {
        let g = self.plan.layout.grid;
        let mut arrays: std::collections::BTreeMap<String, usize> = self
            .solids
            .as_ref()
            .map(|s| s.state().into_iter().map(|(n, v)| (n, v.len())).collect())
            .unwrap_or_default();
        let mut variable_arrays = std::collections::BTreeMap::new();
        if let Some(c) = &self.coupling {
            arrays.insert(
                "coupling_previous_forces".into(),
                c.coupling.previous_forces_len(),
            );
            // Eight values per covered cell, and no more cells than the lattice has.
            variable_arrays.insert("coupling_covered".into(), (8 * g.cells(), 8));
        }
        crate::output::CheckpointLayout {
            size: [g.nx, g.ny, g.nz],
            directions: crate::lattice::Q,
            arrays,
            variable_arrays,
            scene_text: scene_text.into(),
            max_step: self.plan.steps.max(self.step),
            population_bound: POPULATION_BOUND * self.plan.rho0,
            f32_populations: self.fluid.stored_populations_are_f32(),
        }
    }

    /// The unstable-state error for population `outside` (index and value), if there is one.
    fn population_error(&self, outside: Option<(usize, f64)>) -> Result<(), SimError> {
        let bound = POPULATION_BOUND * self.plan.rho0;
        let cells = self.plan.layout.grid.cells();
        match outside {
            None => Ok(()),
            Some((i, value)) => {
                let p = self.plan.layout.position(i % cells);
                Err(SimError::Unstable {
                    step: self.step,
                    cause: format!(
                        "population {} at ({:.1}, {:.1}, {:.1}) deviates from its rest value by {value:e}, \
                         beyond the bound {bound} of any state below twice the rest density and the speed of sound",
                        i / cells,
                        p[0],
                        p[1],
                        p[2],
                    ),
                })
            }
        }
    }
}
