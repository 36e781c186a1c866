//! One lattice streamed in place (`Streaming::InPlace`, the AA pattern): the CPU twin of the GPU's
//! in-place kernels. `Streaming::InPlace` in src/fluid/gpu/buffers.rs describes the two
//! arrangements a lattice alternates between: aligned, f*_i(x) at (x, i), and swapped, f*_i(x) at
//! (x + c_i, opposite(i)).
//!
//! Written for clarity rather than speed: a row at a time, each cell collided alone with the
//! scalar operators of `collide` and the per-cell noise of `fluctuations::add_noise`, which the
//! chunked two-lattice kernel matches to the bit (`tests/fluid_cpu_fast_path.rs`). So a run in place gives the
//! two-lattice run's values to the bit (`tests/fluid_in_place.rs`), in half the memory.

use super::collide::collide;
use super::stream_collide::StepNoise;
use super::{Real, SharedMut};
use crate::fluid::fluctuations::add_noise;
use crate::fluid::{Grid, Relaxation, wrap};
use crate::lattice::{C, OPPOSITE, Q};
use rayon::prelude::*;

/// Where a lattice holds f*_i(x): the index of that value in the structure-of-arrays lattice.
/// One type per arrangement, so that the links of a two-lattice run (always aligned) compile to
/// the index they always had, with no test of the arrangement at each access.
pub trait Slots: Copy + Send + Sync {
    /// The index of f*_i(`cell`).
    fn at(&self, i: usize, cell: usize) -> usize;
}

/// An aligned lattice: f*_i(x) at (x, i).
#[derive(Clone, Copy, Debug)]
pub struct Aligned {
    cells: usize,
}

impl Aligned {
    pub fn new(grid: Grid) -> Self {
        Self {
            cells: grid.cells(),
        }
    }
}

impl Slots for Aligned {
    #[inline(always)]
    fn at(&self, i: usize, cell: usize) -> usize {
        i * self.cells + cell
    }
}

/// A swapped lattice: f*_i(x) at (x + c_i, opposite(i)).
#[derive(Clone, Copy, Debug)]
pub struct Swapped {
    grid: Grid,
    cells: usize,
}

impl Swapped {
    pub fn new(grid: Grid) -> Self {
        Self {
            grid,
            cells: grid.cells(),
        }
    }
}

impl Slots for Swapped {
    #[inline(always)]
    fn at(&self, i: usize, cell: usize) -> usize {
        OPPOSITE[i] * self.cells + self.grid.offset(cell, C[i])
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
///
/// A row of cells (fixed y and z) at a time: each direction's values are copied in as one run of
/// the row (from the neighbouring row, shifted by c_i, when aligned; from the row itself when
/// swapped), collided a cell at a time, and copied out as runs, so that memory is read and written
/// in the lattice's own order. A row's slots are its own in either arrangement, so rows run in
/// parallel and a row reads all its slots before it writes any.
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
    // The first index of the run of direction i holding the row's f_i (sign -1) or receiving its
    // f*_i (sign +1), and the shift of x along it.
    let run = move |i: usize, y: usize, z: usize, sign: i64| -> (usize, i64) {
        let c = C[i];
        let yy = wrap(y as i64 + sign * c[1] as i64, ny);
        let zz = wrap(z as i64 + sign * c[2] as i64, nz);
        (nx * (yy + ny * zz), sign * c[0] as i64)
    };
    (0..ny * nz).into_par_iter().for_each_init(
        || vec![T::zero(); Q * nx],
        |buf, row| {
            let (y, z) = (row % ny, row / ny);
            let cells = &solid[nx * row..nx * (row + 1)];
            if cells.iter().all(|&s| s) {
                return;
            }
            // In: buf[i * nx + x] = f_i(x). Aligned: f*_i(x - c_i) at (x - c_i, i); swapped: at
            // (x, opposite(i)).
            for i in 0..Q {
                let out = &mut buf[i * nx..(i + 1) * nx];
                if swapped {
                    let base = OPPOSITE[i] * n + nx * row;
                    for (x, v) in out.iter_mut().enumerate() {
                        // SAFETY: the row's own slots (see above); in range.
                        *v = unsafe { *ptr.get().add(base + x) };
                    }
                } else {
                    let (start, dx) = run(i, y, z, -1);
                    let base = i * n + start;
                    for (x, v) in out.iter_mut().enumerate() {
                        let xs = wrap(x as i64 + dx, nx);
                        // SAFETY: as above.
                        *v = unsafe { *ptr.get().add(base + xs) };
                    }
                }
            }
            for (x, _) in cells.iter().enumerate().filter(|(_, s)| !**s) {
                let mut f: [T; Q] = std::array::from_fn(|i| buf[i * nx + x]);
                // The density as the kernels form it for the noise: rho_0 + the deviations in
                // order.
                let rho = rho0 + f.iter().fold(T::zero(), |s, &v| s + v);
                collide(&mut f, relax, rho0, force);
                if let Some(s) = noise {
                    add_noise(&mut f, rho, T::of(s.kt), &s.modes, s.key, x + nx * row);
                }
                for (i, v) in f.iter().enumerate() {
                    buf[i * nx + x] = *v;
                }
            }
            // Out: f*_i(x) to the slots read. Aligned: (x + c_i, opposite(i)); swapped: (x, i).
            for i in 0..Q {
                let values = &buf[i * nx..(i + 1) * nx];
                let fluid = values
                    .iter()
                    .zip(cells)
                    .enumerate()
                    .filter(|(_, (_, s))| !**s);
                if swapped {
                    let base = i * n + nx * row;
                    for (x, (v, _)) in fluid {
                        // SAFETY: as above.
                        unsafe { *ptr.get().add(base + x) = *v };
                    }
                } else {
                    let (start, dx) = run(i, y, z, 1);
                    let base = OPPOSITE[i] * n + start;
                    for (x, (v, _)) in fluid {
                        let xd = wrap(x as i64 + dx, nx);
                        // SAFETY: as above.
                        unsafe { *ptr.get().add(base + xd) = *v };
                    }
                }
            }
        },
    );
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
        let at: [&dyn Fn(usize, usize) -> usize; 2] =
            [&|i, c| Aligned::new(grid).at(i, c), &|i, c| {
                Swapped::new(grid).at(i, c)
            }];
        for at in at {
            let mut seen = vec![false; Q * n];
            for c in 0..n {
                for i in 0..Q {
                    let k = at(i, c);
                    assert!(!seen[k], "slot {k} holds two values");
                    seen[k] = true;
                }
            }
        }
        // A swapped lattice whose value at the slot of f*_i(c) is i * n + c.
        let swapped = Swapped::new(grid);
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
