//! The contact stage of a scene: the Morse forces on one shell particle from every cilium's
//! surface nodes and from the two channel walls, with the scratch buffers kept between calls.
//!
//! It gathers the outer particle nodes and the cilium surface nodes into flat point lists, runs
//! the cell-list search of [`MorseContact::add_pair_forces`] and scatters the forces back onto
//! the bodies' nodes. Particle-particle contact is not part of the thesis's experiments and is
//! not done here. It never moves a node.

use glam::DVec3;

use super::{CellList, ChannelWalls, Cilium, MorseContact, ShellParticle, SolidError};

/// Contact between one particle, the cilia and the walls of a channel box.
#[derive(Clone, Debug)]
pub struct ParticleContact {
    morse: MorseContact,
    /// The walls at y = 0 and y = `lengths[1]`; none when y is periodic.
    walls: Option<ChannelWalls>,
    cells: CellList,
    cilium_points: Vec<DVec3>,
    cilium_forces: Vec<DVec3>,
    particle_points: Vec<DVec3>,
    particle_forces: Vec<DVec3>,
}

impl ParticleContact {
    /// For a box of `lengths` (periodic along the axes marked), with walls at y = 0 and
    /// y = `lengths[1]` unless y is periodic.
    pub fn new(
        morse: MorseContact,
        lengths: [f64; 3],
        periodic: [bool; 3],
    ) -> Result<Self, SolidError> {
        Ok(Self {
            morse,
            walls: (!periodic[1]).then_some(ChannelWalls {
                bottom: 0.0,
                top: lengths[1],
            }),
            cells: CellList::new(lengths, periodic, morse.r0)?,
            cilium_points: Vec::new(),
            cilium_forces: Vec::new(),
            particle_points: Vec::new(),
            particle_forces: Vec::new(),
        })
    }

    /// Adds the contact forces at the current positions: onto `particle_force` (one entry per
    /// particle node) and onto `cilium_forces[c]` (one entry per node of cilium c). Returns the
    /// contact energy (pairs and walls).
    pub fn add_forces(
        &mut self,
        particle: &ShellParticle,
        cilia: &[Cilium],
        particle_force: &mut [DVec3],
        cilium_forces: &mut [Vec<DVec3>],
    ) -> Result<f64, SolidError> {
        particle
            .network
            .check_len("particle contact force", particle_force.len())?;
        if cilium_forces.len() != cilia.len() {
            return Err(SolidError::InvalidSpec {
                what: "contact force buffers",
                reason: format!("{} buffers for {} cilia", cilium_forces.len(), cilia.len()),
            });
        }
        self.cilium_points.clear();
        for (c, f) in cilia.iter().zip(cilium_forces.iter()) {
            c.network.check_len("cilium contact force", f.len())?;
            let x = c.network.positions();
            self.cilium_points
                .extend(c.surface.nodes().iter().map(|&i| x[i as usize]));
        }
        let x = particle.network.positions();
        self.particle_points.clear();
        self.particle_points
            .extend(particle.outer_nodes().map(|i| x[i]));
        self.cilium_forces.clear();
        self.cilium_forces
            .resize(self.cilium_points.len(), DVec3::ZERO);
        self.particle_forces.clear();
        self.particle_forces
            .resize(self.particle_points.len(), DVec3::ZERO);
        // Binned on the compact particle, queried by the cilium nodes, most of which are out of
        // its reach and skip the search.
        let mut energy = self.morse.add_pair_forces(
            &mut self.cells,
            &self.cilium_points,
            &self.particle_points,
            &mut self.cilium_forces,
            &mut self.particle_forces,
        )?;
        if let Some(walls) = &self.walls {
            energy +=
                self.morse
                    .add_wall_forces(walls, &self.particle_points, &mut self.particle_forces);
        }
        let mut k = 0;
        for (c, f) in cilia.iter().zip(cilium_forces.iter_mut()) {
            for &i in c.surface.nodes() {
                f[i as usize] += self.cilium_forces[k];
                k += 1;
            }
        }
        for (i, f) in particle.outer_nodes().zip(&self.particle_forces) {
            particle_force[i] += *f;
        }
        Ok(energy)
    }
}
