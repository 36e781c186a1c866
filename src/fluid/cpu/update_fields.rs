//! CPU twin of shaders/update_fields.wgsl: density and velocity from the post-collision lattice.
//!
//! Collision conserves mass and adds F to the momentum, so the physical (half-force) velocity of the
//! step is u = (sum_i c_i g_i* - F/2) / rho. Only called when output or coupling asks for fields.

use super::Real;
use super::collide::moments;
use crate::fluid::{Fields, Grid, GuardStats};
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
        .map(|c| cell_fields(n, solid, g, rho0, force, c))
        .unzip();
    Fields { density, velocity }
}

/// Cells whose density and velocity [`guard_stats`] forms at a time (1.5 MiB of them).
const GUARD_BLOCK: usize = 1 << 16;

/// The guard's reduction of the fields [`update_fields`] gives, without holding them: density and
/// velocity are formed in parallel a block of cells at a time and added in cell order, so the
/// result is `GuardStats::of_fields(&update_fields(..), solid)` to the bit, and the host holds 1.5
/// MiB instead of 32 bytes a cell.
pub fn guard_stats<T: Real>(
    grid: &Grid,
    solid: &[bool],
    g: &[T],
    rho0: f64,
    force: [f64; 3],
) -> GuardStats {
    let n = grid.cells();
    let mut block: Vec<(f64, [f64; 3])> = Vec::with_capacity(GUARD_BLOCK.min(n));
    let mut stats = GuardStats::start();
    for start in (0..n).step_by(GUARD_BLOCK) {
        let end = (start + GUARD_BLOCK).min(n);
        (start..end)
            .into_par_iter()
            .map(|c| cell_fields(n, solid, g, rho0, force, c))
            .collect_into_vec(&mut block);
        for (k, (rho, u)) in block.iter().enumerate() {
            stats.add(start + k, solid[start + k], *rho, *u);
        }
    }
    stats.finish()
}

/// Density and velocity of cell `c` of a lattice of `n` cells (rest density and no velocity in a
/// solid cell).
#[inline]
fn cell_fields<T: Real>(
    n: usize,
    solid: &[bool],
    g: &[T],
    rho0: f64,
    force: [f64; 3],
    c: usize,
) -> (f64, [f64; 3]) {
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
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The blocked reduction equals the reduction of the whole fields to the bit, on a lattice
    /// of several blocks and a part block, with solid cells, in both precisions; and it finds the
    /// first non-finite cell where that one does.
    #[test]
    fn the_blocked_guard_reduction_is_that_of_the_whole_fields() {
        let grid = Grid::new(61, 37, 70);
        let n = grid.cells();
        assert!(n > 2 * GUARD_BLOCK && !n.is_multiple_of(GUARD_BLOCK));
        let solid: Vec<bool> = (0..n).map(|c| c % 11 == 4).collect();
        let mut state = 7_u64;
        let mut next = || {
            state = state
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            ((state >> 11) as f64 / (1u64 << 53) as f64 - 0.5) * 0.02
        };
        let mut g64: Vec<f64> = (0..Q * n).map(|_| next()).collect();
        let force = [1e-5, -2e-5, 3e-6];
        for bad in [None, Some(3 * GUARD_BLOCK / 2 + 5)] {
            if let Some(c) = bad {
                g64[4 * n + c] = f64::NAN;
                g64[7 * n + c + 9] = f64::INFINITY;
            }
            let whole =
                GuardStats::of_fields(&update_fields(&grid, &solid, &g64, 1.0, force), &solid);
            assert_eq!(guard_stats(&grid, &solid, &g64, 1.0, force), whole);
            let g32: Vec<f32> = g64.iter().map(|&v| v as f32).collect();
            let whole =
                GuardStats::of_fields(&update_fields(&grid, &solid, &g32, 1.0, force), &solid);
            assert_eq!(guard_stats(&grid, &solid, &g32, 1.0, force), whole);
            // The bad cell is a fluid cell (98,309 = 2 mod 11), and the first of the two.
            assert_eq!(whole.non_finite, bad);
        }
    }
}
