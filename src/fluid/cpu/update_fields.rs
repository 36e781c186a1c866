//! CPU twin of shaders/update_fields.wgsl: density and velocity from the post-collision lattice.
//!
//! Collision conserves mass and adds F to the momentum, so the physical (half-force) velocity of the
//! step is u = (sum_i c_i g_i* - F/2) / rho. Only called when output or coupling asks for fields.

#[cfg(test)]
use super::collide::moments;
use super::collide_lanes::{Chunk, moments as lane_moments};
use super::{Real, stride_of};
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
    let stride = stride_of(grid, g.len());
    let mut density = vec![0.0; n];
    let mut velocity = vec![[0.0; 3]; n];
    density
        .par_chunks_mut(TASK_CELLS)
        .zip(velocity.par_chunks_mut(TASK_CELLS))
        .enumerate()
        .for_each(|(k, (rho, u))| {
            block_fields(stride, solid, g, rho0, force, k * TASK_CELLS, rho, u)
        });
    Fields { density, velocity }
}

/// Cells whose density and velocity [`guard_stats`] forms at a time (1.5 MiB of them).
const GUARD_BLOCK: usize = 1 << 16;

/// Cells a parallel task forms the fields of.
const TASK_CELLS: usize = 4096;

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
    let stride = stride_of(grid, g.len());
    let mut rho = vec![0.0; GUARD_BLOCK.min(n)];
    let mut u = vec![[0.0; 3]; GUARD_BLOCK.min(n)];
    let mut stats = GuardStats::start();
    for start in (0..n).step_by(GUARD_BLOCK) {
        let len = GUARD_BLOCK.min(n - start);
        rho[..len]
            .par_chunks_mut(TASK_CELLS)
            .zip(u[..len].par_chunks_mut(TASK_CELLS))
            .enumerate()
            .for_each(|(k, (rho, u))| {
                block_fields(
                    stride,
                    solid,
                    g,
                    rho0,
                    force,
                    start + k * TASK_CELLS,
                    rho,
                    u,
                )
            });
        for k in 0..len {
            stats.add(start + k, solid[start + k], rho[k], u[k]);
        }
    }
    stats.finish()
}

/// Cells whose moments [`block_fields`] forms together, as lanes: 16 f32 or f64 values of a
/// direction, which the compiler adds with vector instructions.
const LANES: usize = 16;

/// Density and velocity of cells `start .. start + rho.len()` of a lattice whose runs are `stride`
/// values apart into `rho` and `u` (rest density and no velocity in a solid cell).
///
/// The cells go `LANES` at a time: each direction's values of those cells are one run of the
/// structure-of-arrays lattice, and the moments are the chunked kernel's own
/// (`collide_lanes::moments`, whose every lane adds in the order of `collide::moments`), so a
/// cell's values are those of `cell_fields` (the tests' definition) to the bit. Cell by
/// cell, each cell's 19 loads lay a lattice plane apart, and forming the fields took 95 ns a cell
/// on the 16 x 16 array.
#[expect(
    clippy::too_many_arguments,
    reason = "the lattice, where the cells lie in it, and the two outputs"
)]
fn block_fields<T: Real>(
    stride: usize,
    solid: &[bool],
    g: &[T],
    rho0: f64,
    force: [f64; 3],
    start: usize,
    rho: &mut [f64],
    u: &mut [[f64; 3]],
) {
    debug_assert_eq!(rho.len(), u.len());
    for (k, (rho, u)) in rho.chunks_mut(LANES).zip(u.chunks_mut(LANES)).enumerate() {
        let c0 = start + k * LANES;
        let len = rho.len();
        let mut chunk: Chunk<T, LANES> = [[T::zero(); LANES]; Q];
        for (i, lanes) in chunk.iter_mut().enumerate() {
            lanes[..len].copy_from_slice(&g[i * stride + c0..i * stride + c0 + len]);
        }
        let (drho, j) = lane_moments(&chunk);
        for l in 0..len {
            if solid[c0 + l] {
                rho[l] = rho0;
                u[l] = [0.0; 3];
            } else {
                let r = rho0 + drho[l].as_f64();
                rho[l] = r;
                u[l] = [0, 1, 2].map(|a| (j[a][l].as_f64() - 0.5 * force[a]) / r);
            }
        }
    }
}

/// Density and velocity of cell `c` of a lattice whose runs are `stride` values apart (rest
/// density and no velocity in a solid cell): the definition [`block_fields`] is tested against.
#[cfg(test)]
fn cell_fields<T: Real>(
    stride: usize,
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
        *v = g[i * stride + c];
    }
    let (drho, j) = moments(&local);
    let rho = rho0 + drho.as_f64();
    let u = [0, 1, 2].map(|a| (j[a].as_f64() - 0.5 * force[a]) / rho);
    (rho, u)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// `len` population deviations in [-0.01, 0.01) from a linear congruential generator.
    fn deviations(len: usize, seed: u64) -> Vec<f64> {
        let mut rng = crate::fluid::cpu::TestRng(seed);
        (0..len).map(|_| (rng.uniform() - 0.5) * 0.02).collect()
    }

    /// The blocked reduction equals the reduction of the whole fields to the bit, on a lattice
    /// of several blocks and a part block, with solid cells, in both precisions; and it finds the
    /// first non-finite cell where that one does.
    #[test]
    fn the_blocked_guard_reduction_is_that_of_the_whole_fields() {
        let grid = Grid::new(61, 37, 70);
        let n = grid.cells();
        assert!(n > 2 * GUARD_BLOCK && !n.is_multiple_of(GUARD_BLOCK));
        let solid: Vec<bool> = (0..n).map(|c| c % 11 == 4).collect();
        let mut g64 = deviations(Q * n, 7);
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

    /// The fields formed 16 cells at a time are those of the cell-by-cell definition to the bit,
    /// in both precisions, on a lattice whose cell count is not a multiple of the lanes or of a
    /// task, with solid cells, a force, and a non-finite value, its runs padded as the CPU
    /// backend's are.
    #[test]
    fn the_fields_by_lanes_are_those_of_each_cell() {
        let grid = Grid::new(23, 19, 21);
        let n = grid.cells();
        assert!(!n.is_multiple_of(LANES) && n > 2 * TASK_CELLS);
        let stride = crate::fluid::cpu::direction_stride(n);
        let solid: Vec<bool> = (0..n).map(|c| c % 7 == 3).collect();
        let mut g64 = deviations(Q * stride, 11);
        g64[5 * stride + 4000] = f64::NAN;
        let force = [2e-5, 1e-6, -3e-5];
        let same = |a: f64, b: f64| a.to_bits() == b.to_bits();
        let check = |fields: Fields, each: &dyn Fn(usize) -> (f64, [f64; 3]), name: &str| {
            for c in 0..n {
                let (r, u) = each(c);
                assert!(
                    same(fields.density[c], r) && (0..3).all(|a| same(fields.velocity[c][a], u[a])),
                    "{name}: cell {c}"
                );
            }
        };
        let f64_fields = update_fields(&grid, &solid, &g64, 1.0, force);
        check(
            f64_fields,
            &|c| cell_fields(stride, &solid, &g64, 1.0, force, c),
            "f64",
        );
        let g32: Vec<f32> = g64.iter().map(|&v| v as f32).collect();
        let f32_fields = update_fields(&grid, &solid, &g32, 1.0, force);
        check(
            f32_fields,
            &|c| cell_fields(stride, &solid, &g32, 1.0, force, c),
            "f32",
        );
    }
}
