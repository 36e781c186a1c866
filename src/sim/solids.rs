//! The solid stage of the stepper: the cilia and particles of a scene, advanced by velocity
//! Verlet substeps within each fluid step, with tip actuation, the fluid's forces, the excess
//! weight of the free particles (only when the scene has gravity) and (only when the scene has
//! particles and something for them to touch) the Morse contact search.
//!
//! The excess weight m (1 - rho_0 / rho_s) g of a node (`crate::scene::gravity`) is the value the
//! particle's external-force buffer is reset to before each substep's contact forces, so that a
//! scene without gravity resets it to zero exactly as before and pays nothing.
//!
//! The fluid force of a step arrives per node from the coupling ([`SolidStage::fluid_forces_mut`])
//! and is held through every substep of that step. The stage owns its bodies and force buffers;
//! it records nothing itself and knows nothing of the lattice.

use crate::coupling::BodySurface;
use crate::scene::bodies::{BodiesPlan, ParticleMotion};
use crate::solid::{
    Cilium, ParticleContact, ShellParticle, SolidError, SpringNetwork, SubstepPlan, TipActuation,
    VERLET_SAFETY, build_cilia_array, build_shell, substeps_for_stability,
};
use glam::{DMat3, DVec3};
use rayon::prelude::*;

/// A stage of at least this many nodes advances its bodies in parallel (each body's substep is
/// its own, so the order changes no value). Below it the bodies run one after the other: each
/// parallel loop costs some tens of microseconds to hand out, more than a few small bodies take
/// (the deposition cell's 3268 nodes take about 0.3 ms a step in all).
pub const PARALLEL_MIN_NODES: usize = 20_000;

/// What one particle looks like at a record.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ParticleState {
    /// Centre of mass of the shell's nodes.
    pub center: DVec3,
    pub velocity: DVec3,
    /// Angular velocity of the shell's nodes about their centre of mass (I^-1 L).
    pub angular_velocity: DVec3,
    /// Total external force on the shell in the last substep: contact, excess weight and the fluid
    /// on both of its surfaces.
    pub force: DVec3,
    /// The force of the surrounding fluid on the particle (on its outer surface), in the last
    /// fluid step: the hydrodynamic force on the particle with the fluid it encloses.
    pub hydrodynamic_force: DVec3,
    /// The torque of the surrounding fluid about the centre.
    pub hydrodynamic_torque: DVec3,
}

/// The bodies of a scene and their integration.
pub struct SolidStage {
    cilia: Vec<Cilium>,
    particles: Vec<ShellParticle>,
    /// The velocity of each particle moved at a prescribed velocity (`None` for free and fixed
    /// ones, whose nodes the integrator moves or leaves clamped).
    prescribed: Vec<Option<DVec3>>,
    actuation: Option<TipActuation>,
    /// One contact stage per particle; empty without particles, so no search runs.
    contacts: Vec<ParticleContact>,
    /// Contact searches run so far (one per particle per substep), for tests that count stages.
    contact_searches: u64,
    substeps: SubstepPlan,
    cilium_forces: Vec<Vec<DVec3>>,
    particle_forces: Vec<Vec<DVec3>>,
    /// The excess weight of one node of each particle, which every node of it takes (the nodes
    /// share the mass equally): zero without gravity and for fixed or prescribed particles.
    node_weights: Vec<DVec3>,
    /// The fluid's force on every node of every body (cilia first, then particles) for the step
    /// being taken.
    fluid_forces: Vec<Vec<DVec3>>,
    node_stride: usize,
    /// The work the actuation has done on each cilium since the stage was built (or restored).
    actuation_work: Vec<f64>,
    /// Whether the bodies advance in parallel: from [`PARALLEL_MIN_NODES`], or as set.
    parallel: bool,
}

impl SolidStage {
    /// Builds the bodies of a plan in a box of `lengths` (walls at y = 0 and y = `lengths[1]`).
    pub fn new(
        plan: &BodiesPlan,
        lengths: [f64; 3],
        periodic: [bool; 3],
    ) -> Result<Self, SolidError> {
        let cilia = match &plan.cilia {
            Some((spec, pattern)) => build_cilia_array(spec, pattern)?,
            None => Vec::new(),
        };
        let mut particles = Vec::with_capacity(plan.particles.len());
        let mut prescribed = Vec::with_capacity(plan.particles.len());
        for p in &plan.particles {
            let mut shell = build_shell(&p.spec, DVec3::from_array(p.center))?;
            if p.motion != ParticleMotion::Free {
                shell.network.anchor_all();
            }
            prescribed.push(match p.motion {
                ParticleMotion::Prescribed(v) => Some(DVec3::from_array(v)),
                _ => None,
            });
            particles.push(shell);
        }
        // Contact needs something to touch: cilia, or walls (none when y is periodic).
        let contacts = if cilia.is_empty() && periodic[1] {
            Vec::new()
        } else {
            particles
                .iter()
                .map(|_| ParticleContact::new(plan.contact, lengths, periodic))
                .collect::<Result<Vec<_>, _>>()?
        };
        let networks: Vec<_> = cilia
            .iter()
            .map(|c| &c.network)
            .chain(particles.iter().map(|p| &p.network))
            .collect();
        let substeps = substeps_for_stability(&networks, VERLET_SAFETY, plan.substeps)?;
        let cilium_forces: Vec<Vec<DVec3>> = cilia
            .iter()
            .map(|c| vec![DVec3::ZERO; c.network.node_count()])
            .collect();
        let particle_forces: Vec<Vec<DVec3>> = particles
            .iter()
            .map(|p| vec![DVec3::ZERO; p.network.node_count()])
            .collect();
        let node_weights = particles
            .iter()
            .zip(&plan.particles)
            .map(|(shell, p)| match &plan.gravity {
                Some(g) if p.motion == ParticleMotion::Free => {
                    DVec3::from_array(g.node_force(shell.network.masses()[0], p.spec.density))
                }
                _ => DVec3::ZERO,
            })
            .collect();
        let fluid_forces = cilium_forces
            .iter()
            .chain(&particle_forces)
            .map(|f| vec![DVec3::ZERO; f.len()])
            .collect();
        let mut stage = Self {
            cilia,
            particles,
            prescribed,
            actuation: plan.actuation,
            contacts,
            contact_searches: 0,
            substeps,
            cilium_forces,
            particle_forces,
            node_weights,
            fluid_forces,
            node_stride: plan.node_stride,
            actuation_work: Vec::new(),
            parallel: false,
        };
        stage.actuation_work = vec![0.0; stage.cilia.len()];
        stage.parallel =
            stage.networks().map(|n| n.node_count()).sum::<usize>() >= PARALLEL_MIN_NODES;
        stage.external_forces(0.0)?;
        for (c, f) in stage.cilia.iter_mut().zip(&stage.cilium_forces) {
            c.network.refresh_forces(Some(f))?;
        }
        for (p, f) in stage.particles.iter_mut().zip(&stage.particle_forces) {
            p.network.refresh_forces(Some(f))?;
        }
        Ok(stage)
    }

    /// Whether the bodies advance in parallel (see [`PARALLEL_MIN_NODES`]).
    pub fn parallel(&self) -> bool {
        self.parallel
    }

    /// Advances the bodies in parallel or one after the other from now on, whatever their size
    /// (for tests and benchmarks: the values are the same either way).
    pub fn set_parallel(&mut self, parallel: bool) {
        self.parallel = parallel;
    }

    pub fn substeps(&self) -> SubstepPlan {
        self.substeps
    }

    /// Contact searches run so far (one per particle with contact per substep).
    pub fn contact_searches(&self) -> u64 {
        self.contact_searches
    }

    pub fn has_contact(&self) -> bool {
        !self.contacts.is_empty()
    }

    pub fn cilia(&self) -> &[Cilium] {
        &self.cilia
    }

    pub fn particles(&self) -> &[ShellParticle] {
        &self.particles
    }

    /// The particles, to set an initial state before the first step (the stored forces are
    /// re-evaluated at the start of the next substep's kick only through the next force
    /// evaluation, so change velocities, not positions).
    pub fn particles_mut(&mut self) -> &mut [ShellParticle] {
        &mut self.particles
    }

    /// The total excess weight of the particles (weight less buoyancy), what the nodes receive
    /// per unit time; zero without gravity.
    pub fn excess_weight(&self) -> DVec3 {
        self.node_weights
            .iter()
            .zip(&self.particle_forces)
            .map(|(w, f)| *w * f.len() as f64)
            .sum()
    }

    /// Actuation at time t, the excess weight and contact at the current positions, into the
    /// force buffers.
    fn external_forces(&mut self, t: f64) -> Result<(), SolidError> {
        for f in self.cilium_forces.iter_mut() {
            f.iter_mut().for_each(|v| *v = DVec3::ZERO);
        }
        for (f, w) in self.particle_forces.iter_mut().zip(&self.node_weights) {
            f.iter_mut().for_each(|v| *v = *w);
        }
        if let Some(a) = &self.actuation {
            for (c, f) in self.cilia.iter().zip(self.cilium_forces.iter_mut()) {
                a.add_tip_forces(t, &c.tip_nodes, f);
            }
        }
        for ((contact, p), f) in self
            .contacts
            .iter_mut()
            .zip(&self.particles)
            .zip(self.particle_forces.iter_mut())
        {
            contact.add_forces(p, &self.cilia, f, &mut self.cilium_forces)?;
            self.contact_searches += 1;
        }
        Ok(())
    }

    fn networks(&self) -> impl Iterator<Item = &SpringNetwork> {
        self.cilia
            .iter()
            .map(|c| &c.network)
            .chain(self.particles.iter().map(|p| &p.network))
    }

    /// Every body's spring network and the closed surface the fluid sees (its triangles), cilia
    /// first, then particles: the order of every per-body list of the run.
    pub fn bodies(&self) -> impl Iterator<Item = (&SpringNetwork, &[[u32; 3]])> {
        self.cilia
            .iter()
            .map(|c| (&c.network, &c.fluid_boundary[..]))
            .chain(
                self.particles
                    .iter()
                    .map(|p| (&p.network, &p.fluid_boundary[..])),
            )
    }

    /// Every body's closed surface at the current positions, cilia first, then particles, in
    /// place of what `out` held: what the fluid coupling builds its links on.
    pub fn surfaces_into<'a>(&'a self, out: &mut Vec<BodySurface<'a>>) {
        out.clear();
        out.extend(self.bodies().map(|(n, t)| BodySurface {
            positions: n.positions(),
            velocities: n.velocities(),
            triangles: t,
        }));
    }

    /// Names and node counts of the bodies, in the order of [`SolidStage::surfaces_into`].
    pub fn body_names(&self) -> Vec<(String, usize)> {
        let cilia = self.cilia.len();
        self.networks()
            .enumerate()
            .map(|(b, n)| {
                let name = if b < cilia {
                    format!("cilium {b}")
                } else {
                    format!("particle {}", b - cilia)
                };
                (name, n.node_count())
            })
            .collect()
    }

    /// The fluid's force on every node for the next [`SolidStage::advance`], one buffer per body
    /// in the order of [`SolidStage::surfaces_into`]; the coupling writes it after each fluid step.
    pub fn fluid_forces_mut(&mut self) -> &mut [Vec<DVec3>] {
        &mut self.fluid_forces
    }

    /// The fluid forces of the step being taken, per body (see [`SolidStage::fluid_forces_mut`]).
    pub fn fluid_forces(&self) -> &[Vec<DVec3>] {
        &self.fluid_forces
    }

    /// Advances every body from time t to t + 1 (one fluid step) in the planned substeps, with the
    /// fluid forces held. Each substep drifts all bodies first and evaluates the coupling forces at
    /// the new positions, so the scheme stays symplectic for the conservative contact forces.
    pub fn advance(&mut self, t: f64) -> Result<(), SolidError> {
        let cilia = self.cilia.len();
        for (b, f) in self.fluid_forces.iter().enumerate() {
            let net = if b < cilia {
                &mut self.cilia[b].network
            } else {
                &mut self.particles[b - cilia].network
            };
            net.set_held_forces(f)?;
        }
        let dt = self.substeps.dt;
        // One body per task when parallel; otherwise no task is split off, and the loops run in
        // order on this thread without touching the thread pool.
        let min_len = if self.parallel { 1 } else { usize::MAX };
        for s in 0..self.substeps.substeps {
            let actuation = &self.actuation;
            self.cilia
                .par_iter_mut()
                .zip(self.actuation_work.par_iter_mut())
                .with_min_len(min_len)
                .for_each(|(c, w)| {
                    let before = c.tip_position();
                    c.network.kick_drift(dt);
                    // The tip force is shared equally by the tip nodes, so its work is the total
                    // force on the mean tip displacement; the force changes over the drift, whose
                    // ends it was evaluated at (trapezoidal rule, second order like the
                    // integrator).
                    if let Some(a) = actuation {
                        let t0 = t + s as f64 * dt;
                        let force = (a.force_at(t0) + a.force_at(t0 + dt)) * 0.5;
                        *w += force.dot(c.tip_position() - before);
                    }
                });
            self.particles
                .par_iter_mut()
                .zip(self.prescribed.par_iter())
                .with_min_len(min_len)
                .for_each(|(p, v)| {
                    p.network.kick_drift(dt);
                    if let Some(v) = v {
                        p.network.translate_rigidly(*v, dt);
                    }
                });
            self.external_forces(t + (s + 1) as f64 * dt)?;
            // The first body (cilia first) whose kick fails is the one reported, either way.
            let kick = |(n, f): (&mut SpringNetwork, &Vec<DVec3>)| n.force_kick(dt, f).err();
            let failed = self
                .cilia
                .par_iter_mut()
                .map(|c| &mut c.network)
                .zip(self.cilium_forces.par_iter())
                .with_min_len(min_len)
                .find_map_first(kick)
                .or_else(|| {
                    self.particles
                        .par_iter_mut()
                        .map(|p| &mut p.network)
                        .zip(self.particle_forces.par_iter())
                        .with_min_len(min_len)
                        .find_map_first(kick)
                });
            if let Some(e) = failed {
                return Err(e);
            }
        }
        Ok(())
    }

    /// The work the actuation has done on each cilium since the stage was built or restored:
    /// the sum over the substeps of the tip force (mean of its values at the ends of the drift)
    /// on the tip's mean displacement.
    pub fn actuation_work(&self) -> &[f64] {
        &self.actuation_work
    }

    /// Tip positions of every cilium, flattened (x, y, z per cilium).
    pub fn tip_positions(&self) -> Vec<f64> {
        self.cilia
            .iter()
            .flat_map(|c| c.tip_position().to_array())
            .collect()
    }

    pub fn particle_states(&self) -> Vec<ParticleState> {
        let cilia = self.cilia.len();
        self.particles
            .iter()
            .zip(&self.particle_forces)
            .zip(&self.fluid_forces[cilia..])
            .map(|((p, contact), fluid)| {
                let net = &p.network;
                let center = net.center_of_mass();
                let velocity = net.center_of_mass_velocity();
                let outer = p.outer_nodes();
                let x = net.positions();
                ParticleState {
                    center,
                    velocity,
                    angular_velocity: angular_velocity(net, center, velocity),
                    force: contact.iter().chain(fluid).copied().sum(),
                    hydrodynamic_force: fluid[outer.clone()].iter().copied().sum(),
                    hydrodynamic_torque: outer.map(|i| (x[i] - center).cross(fluid[i])).sum(),
                }
            })
            .collect()
    }

    /// Every `node_stride`-th node position of body `b` (cilia first, then particles), flattened.
    pub fn sampled_nodes(&self, b: usize) -> Option<Vec<f64>> {
        if self.node_stride == 0 {
            return None;
        }
        let net = if b < self.cilia.len() {
            &self.cilia[b].network
        } else {
            &self.particles.get(b - self.cilia.len())?.network
        };
        Some(
            net.positions()
                .iter()
                .step_by(self.node_stride)
                .flat_map(|x| x.to_array())
                .collect(),
        )
    }

    /// Positions and velocities of every body (cilia first, then particles), flattened, for a
    /// checkpoint: `(name, values)` pairs.
    pub fn state(&self) -> Vec<(String, Vec<f64>)> {
        let nets = self
            .cilia
            .iter()
            .map(|c| &c.network)
            .chain(self.particles.iter().map(|p| &p.network));
        let mut out = Vec::new();
        for (b, net) in nets.enumerate() {
            out.push((
                format!("body_{b}_positions"),
                net.positions().iter().flat_map(|x| x.to_array()).collect(),
            ));
            out.push((
                format!("body_{b}_velocities"),
                net.velocities().iter().flat_map(|x| x.to_array()).collect(),
            ));
        }
        out
    }

    /// Restores the state saved by [`SolidStage::state`] at time `t`, and re-evaluates the forces
    /// there so the next substep starts as the interrupted run would have.
    pub fn restore(
        &mut self,
        t: f64,
        get: impl Fn(&str) -> Option<Vec<f64>>,
    ) -> Result<(), SolidError> {
        let cilia = self.cilia.len();
        let bodies = cilia + self.particles.len();
        for b in 0..bodies {
            let net = if b < cilia {
                &mut self.cilia[b].network
            } else {
                &mut self.particles[b - cilia].network
            };
            let n = net.node_count();
            let fetch = |what: &str| -> Result<Vec<DVec3>, SolidError> {
                let v = get(&format!("body_{b}_{what}")).unwrap_or_default();
                if v.len() != 3 * n {
                    return Err(SolidError::BadLength {
                        what: "checkpointed body state",
                        got: v.len() / 3,
                        want: n,
                    });
                }
                Ok(v.chunks_exact(3)
                    .map(|c| DVec3::new(c[0], c[1], c[2]))
                    .collect())
            };
            let x = fetch("positions")?;
            let v = fetch("velocities")?;
            net.set_positions(|i, _| x[i]);
            net.set_velocities(|i, _| v[i]);
        }
        for (p, v) in self.particles.iter_mut().zip(&self.prescribed) {
            if let Some(v) = v {
                // Anchored nodes restore at rest; a towed particle moves at its velocity.
                p.network.translate_rigidly(*v, 0.0);
            }
        }
        self.external_forces(t)?;
        for (c, f) in self.cilia.iter_mut().zip(&self.cilium_forces) {
            c.network.refresh_forces(Some(f))?;
        }
        for (p, f) in self.particles.iter_mut().zip(&self.particle_forces) {
            p.network.refresh_forces(Some(f))?;
        }
        Ok(())
    }

    /// Kinetic plus spring energy of all bodies.
    pub fn energy(&self) -> f64 {
        self.cilia
            .iter()
            .map(|c| c.network.energy())
            .chain(self.particles.iter().map(|p| p.network.energy()))
            .sum()
    }
}

/// The angular velocity I^-1 L of a network's nodes about their centre of mass; zero for a body
/// whose inertia tensor is singular (fewer than three nodes off a line).
fn angular_velocity(net: &SpringNetwork, center: DVec3, velocity: DVec3) -> DVec3 {
    let mut inertia = DMat3::ZERO;
    let mut momentum = DVec3::ZERO;
    for ((x, v), m) in net
        .positions()
        .iter()
        .zip(net.velocities())
        .zip(net.masses())
    {
        let r = *x - center;
        momentum += r.cross(*v - velocity) * *m;
        inertia += (DMat3::from_diagonal(DVec3::splat(r.length_squared()))
            - DMat3::from_cols(r * r.x, r * r.y, r * r.z))
            * *m;
    }
    if inertia.determinant().abs() > 0.0 {
        inertia.inverse() * momentum
    } else {
        DVec3::ZERO
    }
}
