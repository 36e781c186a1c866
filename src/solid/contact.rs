//! Contact between bodies: the repulsive branch of a Morse potential between particle outer
//! nodes and cilium surface nodes, and between particle nodes and the channel walls
//! (thesis section 3.9).
//!
//! phi(r) = eps (1 - exp(-(r - r0)/kappa))^2 for r < r0 and zero beyond, so the force is
//! repulsive only and vanishes continuously at r0. Pair search goes through a [`CellList`]; no
//! all-pairs loop runs in the time step. Forces are added into the callers' per-node buffers;
//! nothing here moves a node.

use glam::DVec3;
use serde::Deserialize;

use super::{CellList, SolidError};

/// The repulsive Morse potential of the thesis: r0 = 1.8, eps = 0.005, kappa = 1 by default.
#[derive(Clone, Copy, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct MorseContact {
    /// Range r0: the potential and its force vanish at and beyond it.
    pub r0: f64,
    /// Strength eps.
    pub epsilon: f64,
    /// Width kappa.
    pub kappa: f64,
}

impl Default for MorseContact {
    fn default() -> Self {
        Self {
            r0: 1.8,
            epsilon: 0.005,
            kappa: 1.0,
        }
    }
}

/// The bottom and top walls of the channel, planes y = `bottom` and y = `top`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ChannelWalls {
    pub bottom: f64,
    pub top: f64,
}

impl MorseContact {
    /// phi(r).
    pub fn potential(&self, r: f64) -> f64 {
        if r >= self.r0 {
            return 0.0;
        }
        let s = 1.0 - (-(r - self.r0) / self.kappa).exp();
        self.epsilon * s * s
    }

    /// -dphi/dr = -2 (eps / kappa) (1 - e) e with e = exp(-(r - r0)/kappa): positive (pushing
    /// apart) for every r < r0, zero beyond.
    pub fn repulsion(&self, r: f64) -> f64 {
        if r >= self.r0 {
            return 0.0;
        }
        let e = (-(r - self.r0) / self.kappa).exp();
        -2.0 * self.epsilon / self.kappa * (1.0 - e) * e
    }

    /// Adds the pair forces between the points `a` and `b` into `force_a` and `force_b`
    /// (one entry per point) and returns the contact energy. `cells` is rebuilt on `b`, and
    /// points of `a` outside the reach of `b`'s bounding box skip the search, so `b` should be
    /// the compact set (a particle) and `a` the spread one (all cilia). A cell list with a cutoff
    /// below r0 would miss contacts and is refused.
    pub fn add_pair_forces(
        &self,
        cells: &mut CellList,
        a: &[DVec3],
        b: &[DVec3],
        force_a: &mut [DVec3],
        force_b: &mut [DVec3],
    ) -> Result<f64, SolidError> {
        if cells.cutoff() < self.r0 {
            return Err(SolidError::InvalidSpec {
                what: "contact search",
                reason: format!(
                    "cell list cutoff {} is below the Morse range r0 = {}",
                    cells.cutoff(),
                    self.r0
                ),
            });
        }
        if force_a.len() != a.len() || force_b.len() != b.len() {
            return Err(SolidError::InvalidSpec {
                what: "contact force buffers",
                reason: format!(
                    "{} and {} entries for {} and {} points",
                    force_a.len(),
                    force_b.len(),
                    a.len(),
                    b.len()
                ),
            });
        }
        let Some(reach) = cells.reach(b) else {
            return Ok(0.0);
        };
        // Most steps have no point of `a` near `b`: then not even the binning is needed.
        let Some(first) = a.iter().position(|p| cells.within_reach(*p, reach)) else {
            return Ok(0.0);
        };
        cells.rebuild(b);
        let mut energy = 0.0;
        for (i, &p) in a.iter().enumerate().skip(first) {
            if !cells.within_reach(p, reach) {
                continue;
            }
            cells.for_each_near(b, p, |j, d, r| {
                if r < self.r0 && r > 0.0 {
                    let f = d * (self.repulsion(r) / r);
                    force_a[i] += f;
                    force_b[j] -= f;
                    energy += self.potential(r);
                }
            });
        }
        Ok(energy)
    }

    /// Adds the wall forces on the points `a` (distance to each wall plane as r) into `force_a`
    /// and returns the wall contact energy.
    pub fn add_wall_forces(&self, walls: &ChannelWalls, a: &[DVec3], force_a: &mut [DVec3]) -> f64 {
        let mut energy = 0.0;
        for (p, f) in a.iter().zip(force_a.iter_mut()) {
            let below = p.y - walls.bottom;
            let above = walls.top - p.y;
            f.y += self.repulsion(below) - self.repulsion(above);
            energy += self.potential(below) + self.potential(above);
        }
        energy
    }
}
