//! One lattice streamed in place (`Streaming::InPlace`, the AA pattern): the CPU twin of the GPU's
//! in-place kernels. `Streaming::InPlace` in src/fluid/gpu/buffers.rs describes the two
//! arrangements a lattice alternates between: aligned, f*_i(x) at (x, i), and swapped, f*_i(x) at
//! (x + c_i, opposite(i)).
//!
//! A row at a time, in chunks of cells as the two-lattice kernel takes a row: each direction of a
//! chunk is read as one run from the slots of the arrangement the lattice is in, the chunk is
//! collided by the two-lattice kernel's lane-wise operators (with their thermal noise), whose lanes
//! give the values of the scalar operators of `collide` and the per-cell noise of
//! `fluctuations::add_noise` to the bit (`tests/fluid_cpu_fast_path.rs`), and each direction goes
//! back as one run into slots the chunk has just read. So a run in place gives the two-lattice
//! run's values to the bit (`tests/fluid_in_place.rs`), in half the memory, and writes only lines
//! it holds: a second lattice's stores first read each line they write (write-allocate), which
//! makes 3 x 19 values of traffic a cell update where this kernel moves 2 x 19.

use super::collide_lanes::{Chunk, ChunkCollision};
use super::stream_collide::{
    Isa, PREFETCH_AHEAD, StepNoise, WithOperator, count_set, prefetch_lines, source_rows,
    with_operator,
};
use super::{Real, SharedMut, stride_of};
use crate::fluid::{Grid, Relaxation};
use crate::lattice::{C, OPPOSITE, Q};
use rayon::prelude::*;

/// Where a lattice holds f*_i(x): the index of that value in the structure-of-arrays lattice.
/// One type per arrangement, so that the links of a two-lattice run (always aligned) compile to
/// the index they always had, with no test of the arrangement at each access.
pub trait Slots: Copy + Send + Sync {
    /// The index of f*_i(`cell`).
    fn at(&self, i: usize, cell: usize) -> usize;
    /// The indices of all 19 f*_i(`cell`), in direction order: `at` for each direction, which an
    /// arrangement may form more cheaply for one cell at once.
    #[inline(always)]
    fn of_cell(&self, cell: usize) -> [usize; Q] {
        std::array::from_fn(|i| self.at(i, cell))
    }
    /// `at(i, cell)` where `neighbour`, the cell at `cell` + c_i (wrapped), is known, as a link
    /// knows its target and its upstream cell: no coordinates to form.
    fn at_neighbour(&self, i: usize, cell: usize, neighbour: usize) -> usize;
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
    #[inline(always)]
    fn at_neighbour(&self, i: usize, cell: usize, _: usize) -> usize {
        self.at(i, cell)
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
    #[inline(always)]
    fn at_neighbour(&self, i: usize, _: usize, neighbour: usize) -> usize {
        OPPOSITE[i] * self.stride + neighbour
    }
    /// The cell's coordinates found once (one division) for its 19 neighbours, not once each:
    /// the moving links sum a cell's 19 populations for its density.
    #[inline(always)]
    fn of_cell(&self, cell: usize) -> [usize; Q] {
        let g = &self.grid;
        let [x, y, z] = g.coords(cell);
        // The coordinate one back, here and one on along an axis of `n` cells, wrapped.
        let around = |v: usize, n: usize| {
            [
                if v == 0 { n - 1 } else { v - 1 },
                v,
                if v + 1 == n { 0 } else { v + 1 },
            ]
        };
        let (xs, ys, zs) = (around(x, g.nx), around(y, g.ny), around(z, g.nz));
        let mut out = [0; Q];
        each!(i {
            let [cx, cy, cz] = C[i].map(|c| (c + 1) as usize);
            out[i] = OPPOSITE[i] * self.stride + g.index(xs[cx], ys[cy], zs[cz]);
        });
        out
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
/// A row of cells (fixed y and z) at a time, chunk by chunk (`row_in_place`): a cell's slots are
/// its own in either arrangement, so rows run in parallel, and a chunk reads all its slots before
/// it writes them. The operator is built once a step, as for the two-lattice kernel
/// (`stream_collide::with_operator`).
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
    T::stream_collide_in_place_full(grid, solid, g, swapped, relax, rho0, force, noise);
}

/// The body of [`stream_collide_in_place`], which each precision's [`Real`] impl calls.
#[expect(
    clippy::too_many_arguments,
    reason = "the inputs of `stream_collide_in_place`"
)]
pub(super) fn stream_collide_in_place_body<T: Real>(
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

/// The rows of [`stream_collide_in_place`], with its operator built and the chunk width `L`, in
/// parallel, each compiled for the instruction set the CPU has (`Isa`), as the two-lattice
/// kernel's rows are.
fn rows<T: Real, K: ChunkCollision<T>, const L: usize>(
    grid: &Grid,
    solid: &[bool],
    g: &mut [T],
    swapped: bool,
    op: &K,
) {
    let stride = stride_of(grid, g.len());
    let lattice = SharedMut::new(g.as_mut_ptr());
    let isa = Isa::detect();
    (0..grid.ny * grid.nz).into_par_iter().for_each(|row| {
        let g = lattice.get();
        // SAFETY (all three): `g` holds the Q * stride values of a lattice on `grid`, and the
        // slots of a row's cells are that row's alone in either arrangement, so no other task
        // touches them; `detect` found the instruction set on this CPU.
        match isa {
            Isa::Baseline => unsafe {
                row_in_place::<T, K, L>(grid, solid, g, stride, swapped, op, row)
            },
            #[cfg(target_arch = "x86_64")]
            Isa::Avx2 => unsafe {
                row_in_place_avx2::<T, K, L>(grid, solid, g, stride, swapped, op, row)
            },
            #[cfg(all(target_arch = "x86_64", not(debug_assertions)))]
            Isa::Avx512 => unsafe {
                row_in_place_avx512::<T, K, L>(grid, solid, g, stride, swapped, op, row)
            },
        }
    });
}

/// `row_in_place` compiled for one instruction set (`Isa`), as the two-lattice kernel's row is.
macro_rules! row_in_place_for {
    ($(#[$cfg:meta])* $name:ident, $features:literal) => {
        $(#[$cfg])*
        #[target_feature(enable = $features)]
        /// # Safety
        /// As `row_in_place`, on a CPU with these features.
        unsafe fn $name<T: Real, K: ChunkCollision<T>, const L: usize>(
            grid: &Grid,
            solid: &[bool],
            g: *mut T,
            stride: usize,
            swapped: bool,
            op: &K,
            row: usize,
        ) {
            // SAFETY: the caller's contract is this function's.
            unsafe { row_in_place::<T, K, L>(grid, solid, g, stride, swapped, op, row) };
        }
    };
}

row_in_place_for!(
    #[cfg(target_arch = "x86_64")]
    row_in_place_avx2,
    "avx2,fma"
);
row_in_place_for!(
    #[cfg(all(target_arch = "x86_64", not(debug_assertions)))]
    row_in_place_avx512,
    "avx512f"
);

/// Where the cells of one row read their populations, and so write them: f_i of cell x lies at
/// `read[i] + x - shift[i]`, with `x - shift[i]` wrapped into the row. Aligned: f*_i(x - c_i) at
/// (x - c_i, i), in the source row of direction i, the two-lattice kernel's pull; swapped: at
/// (x, opposite(i)), in the row itself, unshifted. Either way f*_i(x) goes where f_opposite(i)(x)
/// came from: aligned, (x + c_i, opposite(i)) is (x - c_opposite(i), opposite(i)); swapped,
/// (x, i) is (x, opposite(opposite(i))). So a cell writes exactly the slots it read.
struct RowSlots {
    read: [usize; Q],
    shift: [isize; Q],
    nx: usize,
}

impl RowSlots {
    #[inline(always)]
    fn of(grid: &Grid, stride: usize, swapped: bool, row: usize) -> Self {
        let nx = grid.nx;
        let mut shift = [0; Q];
        let read = if swapped {
            std::array::from_fn(|i| OPPOSITE[i] * stride + nx * row)
        } else {
            each!(i {
                shift[i] = C[i][0] as isize;
            });
            source_rows(grid, stride, row)
        };
        Self { read, shift, nx }
    }

    /// The index of f_i of cell `x` of the row.
    #[inline(always)]
    fn at(&self, i: usize, x: usize) -> usize {
        let s = x as isize - self.shift[i];
        let nx = self.nx as isize;
        let s = if s < 0 {
            s + nx
        } else if s >= nx {
            s - nx
        } else {
            s
        };
        self.read[i] + s as usize
    }
}

/// Streams and collides the fluid cells of row `row` (y = row % ny, z = row / ny) in place, a
/// chunk of `L` cells at a time, as the two-lattice kernel takes a row: whole chunks, the last one
/// overlapping the one before when the row is longer than a chunk but not a whole number of
/// them. A whole chunk with at most half its cells solid reads each direction as one run (at the
/// row's ends the lane that wraps alone), is collided by `op`, and is written back as one run
/// per direction into the slots it was read from (`RowSlots`), its solid cells and the cells
/// it shares with the chunk before first taking back what their slots hold; other chunks, and
/// rows shorter than a chunk, are read and written a cell at a time. Memory is read and written
/// in the lattice's order, the lines of the chunk `PREFETCH_AHEAD` cells on asked for ahead, and
/// each line a chunk writes is one it has just read (no write-allocate read, as a second
/// lattice's stores make).
///
/// # Safety
/// `g` points to a lattice of `Q * stride` values on `grid` (stride at least its cells) whose
/// slots of this row's cells no other thread touches meanwhile; `row < ny * nz`.
#[inline(always)]
unsafe fn row_in_place<T: Real, K: ChunkCollision<T>, const L: usize>(
    grid: &Grid,
    solid: &[bool],
    g: *mut T,
    stride: usize,
    swapped: bool,
    op: &K,
    row: usize,
) {
    let nx = grid.nx;
    let base = nx * row;
    let cells = &solid[base..base + nx];
    let solids = count_set(cells);
    if solids == nx {
        return;
    }
    let slots = RowSlots::of(grid, stride, swapped, row);
    let mut chunk: Chunk<T, L> = [[T::zero(); L]; Q];
    let mut x0 = 0;
    while x0 < nx {
        // This chunk's lanes hold cells start .. start + len; its own are x0 onwards, those
        // before (a last chunk's overlap) the chunk before's, already written.
        let start = if nx > L { x0.min(nx - L) } else { 0 };
        let len = L.min(nx);
        let mask = &cells[start..start + len];
        let own = x0 - start;
        let in_chunk = if solids == 0 { 0 } else { count_set(mask) };
        if solids > 0 && count_set(&mask[own..]) == len - own {
            x0 = start + len;
            continue;
        }
        if len == L && in_chunk <= L / 2 {
            let mut keep = [false; L];
            let kept = own > 0 || in_chunk > 0;
            if kept {
                for (l, k) in keep.iter_mut().enumerate() {
                    *k = l < own || mask[l];
                }
            }
            // SAFETY: the chunk's cells lie in this row, as the caller's contract has it.
            unsafe {
                whole_chunk(
                    &mut chunk,
                    g,
                    &slots,
                    op,
                    start,
                    base,
                    kept.then_some(&keep),
                )
            };
        } else {
            // SAFETY: as above.
            unsafe { cell_chunk(&mut chunk, g, &slots, op, start, len, own, mask, base) };
        }
        x0 = start + len;
    }
}

/// One whole chunk of `L` cells from `start` in place (see `row_in_place`); the cells that `keep`
/// marks, when given, are written with the values their slots hold.
///
/// # Safety
/// `g` points to the lattice `slots` index, whose slots of the row's cells start .. start + L
/// (`start + L <= nx`) no other thread touches meanwhile; `base` is the row's first cell.
#[inline(always)]
unsafe fn whole_chunk<T: Real, K: ChunkCollision<T>, const L: usize>(
    chunk: &mut Chunk<T, L>,
    g: *mut T,
    slots: &RowSlots,
    op: &K,
    start: usize,
    base: usize,
    keep: Option<&[bool; L]>,
) {
    // Only the row's first and last chunks have a lane that wraps: the others are gathered and
    // scattered with no test of it.
    let edge = start == 0 || start + L == slots.nx;
    // SAFETY (both): the caller's contract.
    unsafe {
        if edge {
            gather::<T, L, true>(chunk, g, slots, start);
        } else {
            gather::<T, L, false>(chunk, g, slots, start);
        }
    }
    // Kept lanes are computed from whatever their slots hold (every lane is computed alone) and
    // then take back those slots' values, bit for bit, to be written again: f*_i of a lane goes
    // where its f_opposite(i) was read, so it takes what the gather read there.
    let kept = keep.map(|keep| (keep, *chunk));
    op.apply(chunk, base + start);
    if let Some((keep, read_in)) = kept {
        for (l, _) in keep.iter().enumerate().filter(|(_, k)| **k) {
            for (i, ci) in chunk.iter_mut().enumerate() {
                ci[l] = read_in[OPPOSITE[i]][l];
            }
        }
    }
    // SAFETY: the slots gathered above.
    unsafe {
        if edge {
            scatter::<T, L, true>(chunk, g, slots, start);
        } else {
            scatter::<T, L, false>(chunk, g, slots, start);
        }
    }
}

/// Reads the whole chunk of `L` cells from `start` (see `whole_chunk`), each direction as one
/// run; with `EDGE` the chunk may be the row's first or last, whose lane that wraps is read
/// alone, without it the chunk must be neither.
///
/// # Safety
/// As `whole_chunk`.
#[inline(always)]
unsafe fn gather<T: Real, const L: usize, const EDGE: bool>(
    chunk: &mut Chunk<T, L>,
    g: *mut T,
    slots: &RowSlots,
    start: usize,
) {
    let (read, shift, nx) = (&slots.read, &slots.shift, slots.nx);
    let (first, last) = (EDGE && start == 0, EDGE && start + L == nx);
    debug_assert!(EDGE || (start != 0 && start + L != nx));
    each!(i {
        let from = (read[i] + start).wrapping_add_signed(-shift[i]);
        prefetch_lines::<T, L>(g.wrapping_add(from + PREFETCH_AHEAD), None);
        // SAFETY (the three copies): away from the row's ends the L values from `from` lie in
        // the row's run of direction i; a first chunk with shift 1 starts one value before the
        // row and a last with shift -1 ends one after it, so those copy L - 1 values and take
        // the lane that wraps from the row's other end.
        unsafe {
            if shift[i] == 1 && first {
                std::ptr::copy_nonoverlapping(g.add(from + 1), chunk[i][1..].as_mut_ptr(), L - 1);
                chunk[i][0] = *g.add(read[i] + nx - 1);
            } else if shift[i] == -1 && last {
                std::ptr::copy_nonoverlapping(g.add(from), chunk[i].as_mut_ptr(), L - 1);
                chunk[i][L - 1] = *g.add(read[i]);
            } else {
                std::ptr::copy_nonoverlapping(g.add(from), chunk[i].as_mut_ptr(), L);
            }
        }
    });
}

/// Writes the collided chunk back into the slots `gather` read it from: f*_i goes where
/// f_opposite(i) came from, with the same wrapped lane. `EDGE` as in `gather`.
///
/// # Safety
/// As `whole_chunk`.
#[inline(always)]
unsafe fn scatter<T: Real, const L: usize, const EDGE: bool>(
    chunk: &Chunk<T, L>,
    g: *mut T,
    slots: &RowSlots,
    start: usize,
) {
    let (read, shift, nx) = (&slots.read, &slots.shift, slots.nx);
    let (first, last) = (EDGE && start == 0, EDGE && start + L == nx);
    each!(i {
        let o = OPPOSITE[i];
        let to = (read[o] + start).wrapping_add_signed(-shift[o]);
        // SAFETY: the slots read above, as said there.
        unsafe {
            if shift[o] == 1 && first {
                std::ptr::copy_nonoverlapping(chunk[i][1..].as_ptr(), g.add(to + 1), L - 1);
                *g.add(read[o] + nx - 1) = chunk[i][0];
            } else if shift[o] == -1 && last {
                std::ptr::copy_nonoverlapping(chunk[i].as_ptr(), g.add(to), L - 1);
                *g.add(read[o]) = chunk[i][L - 1];
            } else {
                std::ptr::copy_nonoverlapping(chunk[i].as_ptr(), g.add(to), L);
            }
        }
    });
}

/// A chunk of `len` cells from `start` in place a cell at a time: mostly solid chunks and rows
/// shorter than a chunk (whose lanes past `len` are zeros, computed and dropped). Only the fluid
/// cells from lane `own` on are written.
///
/// # Safety
/// As `whole_chunk`, for the cells start .. start + len; `mask` holds their solid flags.
#[expect(
    clippy::too_many_arguments,
    reason = "the chunk, its lattice and where it lies; one call site, inlined"
)]
#[inline(always)]
unsafe fn cell_chunk<T: Real, K: ChunkCollision<T>, const L: usize>(
    chunk: &mut Chunk<T, L>,
    g: *mut T,
    slots: &RowSlots,
    op: &K,
    start: usize,
    len: usize,
    own: usize,
    mask: &[bool],
    base: usize,
) {
    for (i, ci) in chunk.iter_mut().enumerate() {
        for (l, v) in ci.iter_mut().enumerate() {
            // SAFETY: a slot of cell start + l of this row.
            *v = if l < len {
                unsafe { *g.add(slots.at(i, start + l)) }
            } else {
                T::zero()
            };
        }
    }
    op.apply(chunk, base + start);
    for l in (own..len).filter(|&l| !mask[l]) {
        for (i, ci) in chunk.iter().enumerate() {
            // SAFETY: as above.
            unsafe { *g.add(slots.at(OPPOSITE[i], start + l)) = ci[l] };
        }
    }
}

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

    /// A cell's 19 slots formed at once, and each formed from its neighbour, are its slots one
    /// by one, in both arrangements, for every cell of a grid whose every axis wraps (and one of
    /// two cells, where one back and one on are the same cell).
    #[test]
    fn a_cells_slots_at_once_or_from_its_neighbours_are_its_slots_one_by_one() {
        for grid in [Grid::new(5, 4, 3), Grid::new(2, 3, 1)] {
            let stride = super::super::direction_stride(grid.cells());
            let aligned = Aligned::new(grid, stride);
            let swapped = Swapped::new(grid, stride);
            for c in 0..grid.cells() {
                let one_by_one: [usize; Q] = std::array::from_fn(|i| swapped.at(i, c));
                assert_eq!(swapped.of_cell(c), one_by_one, "swapped, cell {c}");
                let one_by_one: [usize; Q] = std::array::from_fn(|i| aligned.at(i, c));
                assert_eq!(aligned.of_cell(c), one_by_one, "aligned, cell {c}");
                for (i, ci) in C.iter().enumerate() {
                    let next = grid.neighbours(c, *ci)[0];
                    assert_eq!(swapped.at_neighbour(i, c, next), swapped.at(i, c));
                    assert_eq!(aligned.at_neighbour(i, c, next), aligned.at(i, c));
                }
            }
        }
    }
}
