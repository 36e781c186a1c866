//! CPU twin of shaders/update_moving_nodes.wgsl: the cells a moving body covered or uncovered
//! since the last step leave or rejoin the fluid, and what they carried is reported for the body.
//!
//! Runs on the post-collision lattice of the last step, with the solid mask as it was before these
//! changes, before any link. A covered cell reports the mass rho and momentum sum_i c_i f_i of its
//! fluid (the body takes them over); its populations are left as they are and never read again
//! while it stays covered. An uncovered cell is refilled with the equilibrium at the body's
//! velocity u_b and the mean density of its neighbours that were fluid before this step (rho_0 if
//! it has none), and reports minus the mass and momentum of the populations actually stored, so
//! that fluid plus bodies keep their momentum to the rounding of the stored values. The cells it
//! reads (fluid before the step) and writes (solid before the step) are disjoint, so the result
//! does not depend on the order of the changes. The mask itself is flipped afterwards by
//! `crate::fluid::boundary::apply_node_changes`. Checked changes only.

use super::Real;
use super::collide::equilibrium;
use super::in_place::{Slots, assert_slots};
use crate::fluid::{COVERED, Grid, NodeChange, NodeExchange};
use crate::lattice::{C, Q};

/// Applies `changes` (validated against `solid`) to the populations `g` and writes one exchange
/// per change into `exchange` (reused between steps).
pub fn update_moving_nodes<T: Real, S: Slots>(
    grid: &Grid,
    solid: &[bool],
    changes: &[NodeChange],
    g: &mut [T],
    slots: &S,
    exchange: &mut Vec<NodeExchange>,
    rho0: T,
) {
    assert_slots(grid, g.len(), slots);
    exchange.clear();
    let moments = |g: &[T], cell: usize| -> NodeExchange {
        let mut m = [T::zero(); 3];
        let mut drho = T::zero();
        for i in 0..Q {
            let v = g[slots.at(i, cell)];
            drho = drho + v;
            for a in 0..3 {
                m[a] = m[a] + T::of(C[i][a] as f64) * v;
            }
        }
        [
            m[0].as_f64() as f32,
            m[1].as_f64() as f32,
            m[2].as_f64() as f32,
            (rho0 + drho).as_f64() as f32,
        ]
    };
    for ch in changes {
        let cell = ch.cell as usize;
        if ch.kind == COVERED {
            exchange.push(moments(g, cell));
            continue;
        }
        let mut sum = T::zero();
        let mut count = 0u32;
        for c in C.iter().skip(1) {
            let nb = grid.offset(cell, *c);
            if !solid[nb] {
                let mut d = T::zero();
                for i in 0..Q {
                    d = d + g[slots.at(i, nb)];
                }
                sum = sum + d;
                count += 1;
            }
        }
        let drho = if count > 0 {
            sum / T::of(count as f64)
        } else {
            T::zero()
        };
        let u = [0, 1, 2].map(|a| T::of(ch.velocity[a] as f64));
        for i in 0..Q {
            g[slots.at(i, cell)] = equilibrium(i, drho, rho0 + drho, u);
        }
        let [mx, my, mz, m] = moments(g, cell);
        exchange.push([-mx, -my, -mz, -m]);
    }
}
