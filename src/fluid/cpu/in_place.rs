//! One lattice streamed in place (`Streaming::InPlace`, the AA pattern): the CPU twin of the GPU's
//! in-place kernels. `Streaming::InPlace` in src/fluid/gpu/buffers.rs describes the two
//! arrangements a lattice alternates between: aligned, f*_i(x) at (x, i), and swapped, f*_i(x) at
//! (x + c_i, opposite(i)).
//!
//! Written for clarity rather than speed: a cell at a time, with the scalar operators of
//! `collide` and the per-cell noise of `fluctuations::add_noise`, which the chunked two-lattice
//! kernel matches to the bit (`tests/fluid_cpu_fast_path.rs`). So a run in place gives the
//! two-lattice run's values to the bit (`tests/fluid_in_place.rs`), in half the memory.

use super::collide::collide;
use super::stream_collide::StepNoise;
use super::{Real, SharedMut};
use crate::fluid::fluctuations::add_noise;
use crate::fluid::{Grid, Relaxation, wrap};
use crate::lattice::{C, OPPOSITE, Q};
use rayon::prelude::*;

/// Where a lattice holds f*_i(x): the index of that value in the structure-of-arrays lattice.
#[derive(Clone, Copy, Debug)]
pub struct Slots {
    grid: Grid,
    cells: usize,
    swapped: bool,
}

impl Slots {
    /// The slots of a lattice of `grid`, swapped or aligned (always aligned with two lattices).
    pub fn new(grid: Grid, swapped: bool) -> Self {
        Self {
            grid,
            cells: grid.cells(),
            swapped,
        }
    }

    /// The index of f*_i(`cell`).
    #[inline]
    pub fn at(&self, i: usize, cell: usize) -> usize {
        if self.swapped {
            OPPOSITE[i] * self.cells + self.grid.offset(cell, C[i])
        } else {
            i * self.cells + cell
        }
    }
}

/// The index of cell (x, y, z) + `sign` c_i, wrapped periodically.
#[inline(always)]
fn neighbour(grid: &Grid, [x, y, z]: [usize; 3], i: usize, sign: i64) -> usize {
    let c = C[i];
    grid.index(
        wrap(x as i64 + sign * c[0] as i64, grid.nx),
        wrap(y as i64 + sign * c[1] as i64, grid.ny),
        wrap(z as i64 + sign * c[2] as i64, grid.nz),
    )
}

/// One step in place: every fluid cell of `g` reads its f_i(x) from the slots of the arrangement
/// the lattice is in (`swapped`), collides (with the step's thermal noise when given) and writes
/// f*_i(x) back into the slots it read, which leaves the lattice in the other arrangement. Solid
/// cells are left alone.
#[expect(
    clippy::too_many_arguments,
    reason = "the inputs of the two-lattice kernel, with the arrangement in place of a second lattice"
)]
pub fn stream_collide_in_place<T: Real>(
    grid: &Grid,
    solid: &[bool],
    g: &mut [T],
    swapped: bool,
    relax: &Relaxation,
    rho0: T,
    force: [T; 3],
    noise: Option<&StepNoise>,
) {
    let n = grid.cells();
    assert_eq!(solid.len(), n, "one solid flag per cell");
    assert_eq!(g.len(), Q * n, "19 populations per cell");
    let ptr = SharedMut::new(g.as_mut_ptr());
    let (nx, ny, nz) = (grid.nx, grid.ny, grid.nz);
    // The index step of c_i, for the cells whose neighbours need no wrapping.
    let step: [isize; Q] = std::array::from_fn(|i| {
        let c = C[i].map(|v| v as isize);
        c[0] + nx as isize * (c[1] + ny as isize * c[2])
    });
    (0..ny * nz).into_par_iter().for_each(|row| {
        let (y, z) = (row % ny, row / ny);
        let inner_row = y > 0 && y + 1 < ny && z > 0 && z + 1 < nz;
        for x in 0..nx {
            let cell = x + nx * row;
            if solid[cell] {
                continue;
            }
            let at = [x, y, z];
            let inner = inner_row && x > 0 && x + 1 < nx;
            let shifted = |i: usize, sign: isize| {
                if inner {
                    (cell as isize + sign * step[i]) as usize
                } else {
                    neighbour(grid, at, i, sign as i64)
                }
            };
            // Aligned: f_i(x) = f*_i(x - c_i) at (x - c_i, i), and f*_i(x) goes to
            // (x + c_i, opposite(i)), which is where f_opposite(i)(x) was read. Swapped: both at
            // the cell's own (x, opposite(i)) and (x, i).
            let from = |i: usize| {
                if swapped {
                    OPPOSITE[i] * n + cell
                } else {
                    i * n + shifted(i, -1)
                }
            };
            let to = |i: usize| {
                if swapped {
                    i * n + cell
                } else {
                    OPPOSITE[i] * n + shifted(i, 1)
                }
            };
            let mut f = [T::zero(); Q];
            for (i, v) in f.iter_mut().enumerate() {
                // SAFETY: the cell reads and writes the same 19 slots, which belong to no other
                // cell in this arrangement (each f*_i(x) has one slot); indices are in range as
                // neighbours of an in-range cell.
                *v = unsafe { *ptr.get().add(from(i)) };
            }
            // The density as the kernels form it for the noise: rho_0 + the deviations in order.
            let rho = rho0 + f.iter().fold(T::zero(), |s, &v| s + v);
            collide(&mut f, relax, rho0, force);
            if let Some(s) = noise {
                add_noise(&mut f, rho, T::of(s.kt), &s.modes, s.key, cell);
            }
            for (i, v) in f.iter().enumerate() {
                // SAFETY: as above.
                unsafe { *ptr.get().add(to(i)) = *v };
            }
        }
    });
}

/// Turns a swapped lattice aligned, or an aligned one swapped: the slots (x, i) and
/// (x + c_i, opposite(i)) of each pair of opposite directions trade values, for every cell,
/// solid or not (the stored values move unchanged, whatever they hold).
pub fn align<T: Real>(grid: &Grid, g: &mut [T]) {
    let n = grid.cells();
    assert_eq!(g.len(), Q * n, "19 populations per cell");
    let ptr = SharedMut::new(g.as_mut_ptr());
    let (nx, ny) = (grid.nx, grid.ny);
    (0..ny * grid.nz).into_par_iter().for_each(|row| {
        let (y, z) = (row % ny, row / ny);
        for x in 0..nx {
            let cell = x + nx * row;
            for i in 1..Q {
                let o = OPPOSITE[i];
                if o < i {
                    continue;
                }
                let there = o * n + neighbour(grid, [x, y, z], i, 1);
                // SAFETY: the pair {(x, i), (x + c_i, o)} with i < o is this cell's alone: the
                // second slot is the first of no pair, and the second of only this one.
                unsafe { std::ptr::swap(ptr.get().add(i * n + cell), ptr.get().add(there)) };
            }
        }
    });
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Every f*_i(x) has one slot in either arrangement, and aligning a swapped lattice puts
    /// each value where the aligned arrangement keeps it; a second exchange swaps it back.
    #[test]
    fn both_arrangements_are_permutations_and_align_maps_one_onto_the_other() {
        let grid = Grid::new(5, 4, 3);
        let n = grid.cells();
        for swapped in [false, true] {
            let s = Slots::new(grid, swapped);
            let mut seen = vec![false; Q * n];
            for c in 0..n {
                for i in 0..Q {
                    let k = s.at(i, c);
                    assert!(!seen[k], "slot {k} holds two values");
                    seen[k] = true;
                }
            }
        }
        // A swapped lattice whose value at the slot of f*_i(c) is i * n + c.
        let swapped = Slots::new(grid, true);
        let mut g = vec![0.0f64; Q * n];
        for c in 0..n {
            for i in 0..Q {
                g[swapped.at(i, c)] = (i * n + c) as f64;
            }
        }
        let before = g.clone();
        align(&grid, &mut g);
        for (k, v) in g.iter().enumerate() {
            assert_eq!(*v, k as f64, "slot {k} after alignment");
        }
        align(&grid, &mut g);
        assert_eq!(g, before, "the exchange is its own inverse");
    }
}
