//! One lattice streamed in place (`Streaming::InPlace`, the AA pattern): the CPU twin of the GPU's
//! in-place kernels. `Streaming::InPlace` in src/fluid/gpu/buffers.rs describes the two
//! arrangements a lattice alternates between: aligned, f*_i(x) at (x, i), and swapped, f*_i(x) at
//! (x + c_i, opposite(i)).
//!
//! A row at a time: its 19 runs copied into a buffer, its fluid cells collided chunk by chunk by
//! the two-lattice kernel's lane-wise operators (with their thermal noise), whose lanes give the
//! values of the scalar operators of `collide` and the per-cell noise of
//! `fluctuations::add_noise` to the bit (`tests/fluid_cpu_fast_path.rs`), and the runs copied
//! back. So a run in place gives the two-lattice run's values to the bit
//! (`tests/fluid_in_place.rs`), in half the memory.

use super::collide_lanes::{Chunk, ChunkCollision};
use super::stream_collide::{Isa, StepNoise, WithOperator, with_operator};
use super::{Real, SharedMut, stride_of};
use crate::fluid::{Grid, Relaxation, wrap};
use crate::lattice::{C, OPPOSITE, Q};
use rayon::prelude::*;

/// Where a lattice holds f*_i(x): the index of that value in the structure-of-arrays lattice.
/// One type per arrangement, so that the links of a two-lattice run (always aligned) compile to
/// the index they always had, with no test of the arrangement at each access.
pub trait Slots: Copy + Send + Sync {
    /// The index of f*_i(`cell`).
    fn at(&self, i: usize, cell: usize) -> usize;
    /// The values of the lattice these slots lie in, for its users to assert: every slot of a
    /// cell of the grid is below it.
    fn lattice_len(&self) -> usize;
}

/// Asserts that a lattice of `len` values is laid out as `slots` say and holds 19 runs of at
/// least `grid`'s cells, so that every slot of a cell of the grid lies in it.
pub(super) fn assert_slots<S: Slots>(grid: &Grid, len: usize, slots: &S) {
    stride_of(grid, len);
    assert_eq!(len, slots.lattice_len(), "a lattice laid out as its slots");
}

/// An aligned lattice: f*_i(x) at (x, i), direction i's run starting at `i * stride`.
#[derive(Clone, Copy, Debug)]
pub struct Aligned {
    stride: usize,
}

impl Aligned {
    /// The aligned arrangement of a lattice on `grid` whose runs are `stride` values apart (at
    /// least the grid's cells: `super::direction_stride` in the CPU backend).
    pub fn new(grid: Grid, stride: usize) -> Self {
        assert!(
            stride >= grid.cells(),
            "runs at least a lattice's cells apart"
        );
        Self { stride }
    }
}

impl Slots for Aligned {
    #[inline(always)]
    fn at(&self, i: usize, cell: usize) -> usize {
        i * self.stride + cell
    }
    fn lattice_len(&self) -> usize {
        Q * self.stride
    }
}

/// A swapped lattice: f*_i(x) at (x + c_i, opposite(i)).
#[derive(Clone, Copy, Debug)]
pub struct Swapped {
    grid: Grid,
    stride: usize,
}

impl Swapped {
    /// The swapped arrangement of a lattice whose runs are `stride` values apart, as
    /// [`Aligned::new`].
    pub fn new(grid: Grid, stride: usize) -> Self {
        assert!(
            stride >= grid.cells(),
            "runs at least a lattice's cells apart"
        );
        Self { grid, stride }
    }
}

impl Slots for Swapped {
    #[inline(always)]
    fn at(&self, i: usize, cell: usize) -> usize {
        OPPOSITE[i] * self.stride + self.grid.neighbours(cell, C[i])[0]
    }
    fn lattice_len(&self) -> usize {
        Q * self.stride
    }
}

/// One step in place: every fluid cell of `g` reads its f_i(x) from the slots of the arrangement
/// the lattice is in (`swapped`), collides (with the step's thermal noise when given) and writes
/// f*_i(x) back into the slots it read, which leaves the lattice in the other arrangement. Solid
/// cells are left alone.
///
/// A row of cells (fixed y and z) at a time: each direction's values are copied in as one run of
/// the row (from the neighbouring row, shifted by c_i, when aligned; from the row itself when
/// swapped), collided chunk by chunk (`collide_row`), and copied out as runs, so that memory is
/// read and written in the lattice's own order. A row's slots are its own in either arrangement,
/// so rows run in parallel and a row reads all its slots before it writes any. The operator is
/// built once a step, as for the two-lattice kernel (`stream_collide::with_operator`).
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
    assert_eq!(solid.len(), grid.cells(), "one solid flag per cell");
    stride_of(grid, g.len());
    struct InPlace<'a, T> {
        grid: &'a Grid,
        solid: &'a [bool],
        g: &'a mut [T],
        swapped: bool,
    }
    impl<T: Real> WithOperator<T> for InPlace<'_, T> {
        fn run<K: ChunkCollision<T>>(self, op: &K) {
            // Chunks of 64 bytes a direction, as in the two-lattice kernel.
            if std::mem::size_of::<T>() == 4 {
                rows::<T, K, 16>(self.grid, self.solid, self.g, self.swapped, op);
            } else {
                rows::<T, K, 8>(self.grid, self.solid, self.g, self.swapped, op);
            }
        }
    }
    let step = InPlace {
        grid,
        solid,
        g,
        swapped,
    };
    with_operator(relax, rho0, force, noise, step);
}

/// The rows of [`stream_collide_in_place`], with its operator built and the chunk width `L`.
fn rows<T: Real, K: ChunkCollision<T>, const L: usize>(
    grid: &Grid,
    solid: &[bool],
    g: &mut [T],
    swapped: bool,
    op: &K,
) {
    let stride = stride_of(grid, g.len());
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
    let isa = Isa::detect();
    (0..ny * nz).into_par_iter().for_each_init(
        || vec![T::zero(); Q * nx],
        |buf, row| {
            let (y, z) = (row % ny, row / ny);
            let cells = &solid[nx * row..nx * (row + 1)];
            if cells.iter().all(|&s| s) {
                return;
            }
            // A row without solid cells moves each direction's run as whole copies: the run
            // shifted by c_x is the row's run but for one value that wraps.
            let fluid_row = !cells.contains(&true);
            // In: buf[i * nx + x] = f_i(x). Aligned: f*_i(x - c_i) at (x - c_i, i); swapped: at
            // (x, opposite(i)).
            for i in 0..Q {
                let out = &mut buf[i * nx..(i + 1) * nx];
                let (base, dx) = if swapped {
                    (OPPOSITE[i] * stride + nx * row, 0)
                } else {
                    let (start, dx) = run(i, y, z, -1);
                    (i * stride + start, dx)
                };
                // SAFETY: the run base .. base + nx is this row's alone (see above), in range.
                let from = unsafe { std::slice::from_raw_parts(ptr.get().add(base), nx) };
                shifted_copy(from, out, dx);
            }
            match isa {
                Isa::Baseline => collide_row::<T, K, L>(buf, nx, cells, nx * row, op),
                // SAFETY (both): `detect` found the instruction set on this CPU.
                #[cfg(target_arch = "x86_64")]
                Isa::Avx2 => unsafe { collide_row_avx2::<T, K, L>(buf, nx, cells, nx * row, op) },
                #[cfg(all(target_arch = "x86_64", not(debug_assertions)))]
                Isa::Avx512 => unsafe {
                    collide_row_avx512::<T, K, L>(buf, nx, cells, nx * row, op)
                },
            }
            // Out: f*_i(x) to the slots read. Aligned: (x + c_i, opposite(i)); swapped: (x, i).
            for i in 0..Q {
                let values = &buf[i * nx..(i + 1) * nx];
                let (base, dx) = if swapped {
                    (i * stride + nx * row, 0)
                } else {
                    let (start, dx) = run(i, y, z, 1);
                    (OPPOSITE[i] * stride + start, dx)
                };
                if fluid_row {
                    // SAFETY: as above.
                    let to = unsafe { std::slice::from_raw_parts_mut(ptr.get().add(base), nx) };
                    // The value of cell x goes to x + dx: the inverse of the copy by -dx.
                    shifted_copy(values, to, -dx);
                    continue;
                }
                let fluid = values
                    .iter()
                    .zip(cells)
                    .enumerate()
                    .filter(|(_, (_, s))| !**s);
                for (x, (v, _)) in fluid {
                    let xd = wrap(x as i64 + dx, nx);
                    // SAFETY: as above.
                    unsafe { *ptr.get().add(base + xd) = *v };
                }
            }
        },
    );
}

/// `to[x] = from[x + dx]` with x + dx wrapped into the row, for a shift dx of -1, 0 or 1: one
/// copy of the shared part and one value at the end that wraps.
#[inline(always)]
fn shifted_copy<T: Copy>(from: &[T], to: &mut [T], dx: i64) {
    let nx = from.len();
    debug_assert_eq!(to.len(), nx);
    match dx {
        0 => to.copy_from_slice(from),
        -1 => {
            to[0] = from[nx - 1];
            to[1..].copy_from_slice(&from[..nx - 1]);
        }
        1 => {
            to[..nx - 1].copy_from_slice(&from[1..]);
            to[nx - 1] = from[0];
        }
        _ => unreachable!("a lattice shift is -1, 0 or 1, not {dx}"),
    }
}

/// Collides the fluid cells of one row held in `buf` (`buf[i * nx + x]` is f_i of cell x, and
/// `first` the row's first cell) in place by `op`, the two-lattice kernel's lane-wise operator
/// (with the step's thermal noise when there is some), chunk by chunk as that kernel takes a row:
/// whole chunks, the last one overlapping the one before when the row is longer than a chunk but
/// not a whole number of them, or one short chunk padded with zeros when the row is shorter than
/// a chunk.
/// Every lane is collided alone, so solid cells, padding and the cells a last chunk shares with
/// the one before are computed from whatever they hold and not written back; a fluid cell's
/// values are those of the scalar `collide` and `add_noise` to the bit
/// (`tests/fluid_cpu_fast_path.rs`).
#[inline(always)]
fn collide_row<T: Real, K: ChunkCollision<T>, const L: usize>(
    buf: &mut [T],
    nx: usize,
    cells: &[bool],
    first: usize,
    op: &K,
) {
    let mut x0 = 0;
    while x0 < nx {
        // This chunk's cells are x0 .. end; it starts at `start`, before x0 for a last chunk
        // that overlaps the one before.
        let end = (x0 + L).min(nx);
        let start = if nx > L { end - L } else { x0 };
        let len = end - start;
        let mine = &cells[x0..end];
        if !mine.contains(&false) {
            x0 = end;
            continue;
        }
        let mut g: Chunk<T, L> = [[T::zero(); L]; Q];
        for (i, gi) in g.iter_mut().enumerate() {
            gi[..len].copy_from_slice(&buf[i * nx + start..i * nx + end]);
        }
        op.apply(&mut g, first + start);
        let lanes = x0 - start..len;
        if !mine.contains(&true) {
            for (i, gi) in g.iter().enumerate() {
                buf[i * nx + x0..i * nx + end].copy_from_slice(&gi[lanes.clone()]);
            }
        } else {
            for l in lanes.filter(|&l| !cells[start + l]) {
                for (i, gi) in g.iter().enumerate() {
                    buf[i * nx + start + l] = gi[l];
                }
            }
        }
        x0 = end;
    }
}

/// `collide_row` compiled for one instruction set (`Isa`), as the two-lattice kernel's row is.
macro_rules! collide_row_for {
    ($(#[$cfg:meta])* $name:ident, $features:literal) => {
        $(#[$cfg])*
        #[target_feature(enable = $features)]
        fn $name<T: Real, K: ChunkCollision<T>, const L: usize>(
            buf: &mut [T],
            nx: usize,
            cells: &[bool],
            first: usize,
            op: &K,
        ) {
            collide_row::<T, K, L>(buf, nx, cells, first, op);
        }
    };
}

collide_row_for!(
    #[cfg(target_arch = "x86_64")]
    collide_row_avx2,
    "avx2,fma"
);
collide_row_for!(
    #[cfg(all(target_arch = "x86_64", not(debug_assertions)))]
    collide_row_avx512,
    "avx512f"
);

/// Turns a swapped lattice aligned, or an aligned one swapped: the slots (x, i) and
/// (x + c_i, opposite(i)) of each pair of opposite directions trade values, for every cell,
/// solid or not (the stored values move unchanged, whatever they hold); the runs' padding beyond
/// the cells is left as it is.
pub fn align<T: Real>(grid: &Grid, g: &mut [T]) {
    let stride = stride_of(grid, g.len());
    let ptr = SharedMut::new(g.as_mut_ptr());
    let nx = grid.nx;
    (0..grid.ny * grid.nz).into_par_iter().for_each(|row| {
        for x in 0..nx {
            let cell = x + nx * row;
            for i in 1..Q {
                let o = OPPOSITE[i];
                if o < i {
                    continue;
                }
                let there = o * stride + grid.neighbours(cell, C[i])[0];
                // SAFETY: the pair {(x, i), (x + c_i, o)} with i < o is this cell's alone: the
                // second slot is the first of no pair, and the second of only this one.
                unsafe { std::ptr::swap(ptr.get().add(i * stride + cell), ptr.get().add(there)) };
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
        // Runs apart by the CPU backend's stride, with padding after each direction's cells.
        let stride = super::super::direction_stride(n);
        assert!(stride > n);
        let at: [&dyn Fn(usize, usize) -> usize; 2] =
            [&|i, c| Aligned::new(grid, stride).at(i, c), &|i, c| {
                Swapped::new(grid, stride).at(i, c)
            }];
        for at in at {
            let mut seen = vec![false; Q * stride];
            for c in 0..n {
                for i in 0..Q {
                    let k = at(i, c);
                    assert!(k % stride < n, "slot {k} lies in a run's padding");
                    assert!(!seen[k], "slot {k} holds two values");
                    seen[k] = true;
                }
            }
        }
        // A swapped lattice whose value at the slot of f*_i(c) is i * stride + c, and -1 in
        // the padding.
        let swapped = Swapped::new(grid, stride);
        let mut g = vec![-1.0f64; Q * stride];
        for c in 0..n {
            for i in 0..Q {
                g[swapped.at(i, c)] = (i * stride + c) as f64;
            }
        }
        let before = g.clone();
        align(&grid, &mut g);
        for (k, v) in g.iter().enumerate() {
            let want = if k % stride < n { k as f64 } else { -1.0 };
            assert_eq!(*v, want, "slot {k} after alignment");
        }
        align(&grid, &mut g);
        assert_eq!(g, before, "the exchange is its own inverse");
    }
}
