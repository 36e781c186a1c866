//! What the coupling hands the bodies after a fluid step, and what it carries from one step to
//! the next: the link forces and node-change momenta spread onto the nodes with their two-step
//! mean (`Coupling::spread`), and the state a checkpoint keeps of them and of the covered cells.

use super::cover::Covered;
use super::{Coupling, Owner};
use crate::fluid::{COVERED, NodeChange};
use glam::DVec3;

impl Coupling {
    /// Spreads the link forces of the last step (in the order of the links in effect) and the
    /// momenta of its node changes onto the nodes, and writes into `out[body][node]` the mean of
    /// that force and the last step's: the force the bodies take through the next solid substeps.
    ///
    /// Why the mean of two steps: the explicit exchange over-corrects a light surface (the
    /// thesis's shell, the faces of its cilium, whose nodes weigh about rho_0 per unit area): the
    /// fluid's answer to the wall's motion comes back a step later and larger, and the wall and
    /// the fluid next to it swing against each other with a sign that alternates every step and
    /// grows. The mean of two successive forces cancels that alternating part and leaves a force
    /// that varies over many steps unchanged, half a step late (Ladd 1994 averaged the same way
    /// for his particles). It keeps momentum: the bodies receive every force in two halves, so
    /// fluid plus bodies hold their momentum except for half of the last force, which is still in
    /// transit ([`Coupling::force_in_transit`]).
    ///
    /// `charge_changes = false` leaves the node changes out: for the cells covered when the bodies
    /// are first placed, whose fluid was never the bodies' to take.
    pub fn spread(
        &mut self,
        link_forces: &[[f64; 3]],
        node_exchange: &[[f64; 4]],
        charge_changes: bool,
        out: &mut [Vec<DVec3>],
    ) {
        if self.previous.len() != out.len() {
            self.previous = out.iter().map(|b| vec![DVec3::ZERO; b.len()]).collect();
        }
        for f in out.iter_mut() {
            f.iter_mut().for_each(|v| *v = DVec3::ZERO);
        }
        let mut add = |o: &Owner, f: DVec3| {
            let body = &mut out[o.body as usize];
            for j in 0..3 {
                body[o.nodes[j] as usize] += f * o.weights[j] as f64;
            }
        };
        for (o, f) in self.link_owners.iter().zip(link_forces) {
            add(o, DVec3::from_array(*f));
        }
        if charge_changes {
            for (o, e) in self.change_owners.iter().zip(node_exchange) {
                add(o, DVec3::new(e[0], e[1], e[2]));
            }
        }
        for (now, before) in out.iter_mut().zip(self.previous.iter_mut()) {
            for (f, p) in now.iter_mut().zip(before.iter_mut()) {
                let raw = *f;
                *f = (raw + *p) * 0.5;
                *p = raw;
            }
        }
    }

    /// Half of the last step's force on every body, which the bodies receive in the next step:
    /// the momentum between fluid and bodies that the two-step mean holds back.
    pub fn force_in_transit(&self) -> DVec3 {
        self.previous.iter().flatten().copied().sum::<DVec3>() * 0.5
    }

    /// The last step's forces on every node, flattened (x, y, z per node, body by body), for a
    /// checkpoint: the next step averages with them.
    pub fn previous_forces(&self) -> Vec<f64> {
        if self.previous.is_empty() {
            return vec![0.0; self.previous_forces_len()];
        }
        self.previous
            .iter()
            .flatten()
            .flat_map(|f| f.to_array())
            .collect()
    }

    /// The length of [`Coupling::previous_forces`]: three values per node of every body.
    pub fn previous_forces_len(&self) -> usize {
        3 * self.node_counts.iter().sum::<usize>()
    }

    /// Restores [`Coupling::previous_forces`].
    pub fn restore_previous_forces(&mut self, v: &[f64]) -> Result<(), String> {
        let total: usize = self.node_counts.iter().sum();
        if v.len() != 3 * total || !v.iter().all(|x| x.is_finite()) {
            return Err(format!(
                "the last forces hold {} values (finite: {}), the bodies need {}",
                v.len(),
                v.iter().all(|x| x.is_finite()),
                3 * total
            ));
        }
        let mut it = v.chunks_exact(3).map(|c| DVec3::new(c[0], c[1], c[2]));
        self.previous = self
            .node_counts
            .iter()
            .map(|&n| it.by_ref().take(n).collect())
            .collect();
        Ok(())
    }

    /// The covered cells, for a checkpoint: cell, body, three nodes and three weights per cell.
    pub fn state(&self) -> Vec<f64> {
        let mut v = Vec::with_capacity(8 * self.cover.list.len());
        for (e, _) in &self.cover.list {
            let o = &e.owner;
            v.push(e.cell as f64);
            v.push(o.body as f64);
            v.extend(o.nodes.map(|n| n as f64));
            v.extend(o.weights.map(|w| w as f64));
        }
        v
    }

    /// Restores the covered cells of a checkpoint and returns them as node changes for the fluid
    /// backend, whose mask starts from the fixed solids (their populations are left alone). The
    /// next update rebuilds every link.
    pub fn restore(&mut self, state: &[f64]) -> Result<&[NodeChange], String> {
        if !state.len().is_multiple_of(8) {
            return Err(format!(
                "the covered cells hold {} values, not a multiple of 8",
                state.len()
            ));
        }
        let cells = self.grid().cells();
        let whole = |v: f64, below: usize| -> Result<u32, String> {
            if v.fract() == 0.0 && v >= 0.0 && v < below as f64 {
                Ok(v as u32)
            } else {
                Err(format!("{v} is not an index below {below}"))
            }
        };
        for (e, _) in self.cover.list.drain(..) {
            self.cover.slot[e.cell as usize] = 0;
        }
        self.changes.clear();
        self.change_owners.clear();
        for r in state.chunks_exact(8) {
            let cell = whole(r[0], cells)?;
            if self.fixed_solid[cell as usize] || self.cover.slot[cell as usize] != 0 {
                return Err(format!(
                    "covered cell {cell} is fixed solid or listed twice"
                ));
            }
            let body = whole(r[1], self.names.len())?;
            let nodes = self.node_counts[body as usize];
            let owner = Owner {
                body,
                nodes: [
                    whole(r[2], nodes)?,
                    whole(r[3], nodes)?,
                    whole(r[4], nodes)?,
                ],
                weights: [r[5] as f32, r[6] as f32, r[7] as f32],
            };
            if !owner.weights.iter().all(|w| (0.0..=1.0).contains(w)) {
                return Err(format!(
                    "covered cell {cell} has weights {:?}",
                    owner.weights
                ));
            }
            self.cover.list.push((Covered { cell, owner }, false));
            self.cover.slot[cell as usize] = self.cover.list.len() as u32;
            self.changes.push(NodeChange {
                cell,
                kind: COVERED,
                pad: [0; 2],
                velocity: [0.0; 4],
            });
            self.change_owners.push(owner);
        }
        for l in &mut self.last_positions {
            l.clear();
        }
        Ok(&self.changes)
    }
}
