//! CPU twin of shaders/update_fields.wgsl: density and velocity from the post-collision lattice.
//!
//! Collision conserves mass and adds F to the momentum, so the physical (half-force) velocity of the
//! step is u = (sum_i c_i g_i* - F/2) / rho. Only called when output or coupling asks for fields.

use super::Real;
use super::collide::moments;
use crate::fluid::{Fields, Grid};
use crate::lattice::Q;
use rayon::prelude::*;

pub fn update_fields<T: Real>(
    grid: &Grid,
    solid: &[bool],
    g: &[T],
    rho0: f64,
    force: [f64; 3],
) -> Fields {
    let n = grid.cells();
    let (density, velocity): (Vec<f64>, Vec<[f64; 3]>) = (0..n)
        .into_par_iter()
        .map(|c| {
            if solid[c] {
                return (rho0, [0.0; 3]);
            }
            let mut local = [T::zero(); Q];
            for (i, v) in local.iter_mut().enumerate() {
                *v = g[i * n + c];
            }
            let (drho, j) = moments(&local);
            let rho = rho0 + drho.as_f64();
            let u = [0, 1, 2].map(|a| (j[a].as_f64() - 0.5 * force[a]) / rho);
            (rho, u)
        })
        .unzip();
    Fields { density, velocity }
}
