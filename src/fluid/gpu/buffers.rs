//! How the population lattices are laid out in GPU memory, and whether a grid fits the adapter.
//!
//! Populations are f32 deviations, structure-of-arrays, direction-major, exactly as on the CPU
//! (population i of cell c at i * cells + c). Software adapters limit one storage binding to
//! 128 MiB (lavapipe), so one lattice is split into several buffers, each holding whole directions:
//! direction i lives in buffer i / D at element (i % D) * cells + c, with D directions per buffer.
//! This module plans the split from the adapter's limits; it allocates nothing.
//!
//! A run keeps either two lattices (a step pulls from one into the other) or one, which each step
//! overwrites in place ([`Streaming::InPlace`], the AA pattern): half the memory, so twice the grid
//! on the same card, for the same arithmetic.

use crate::fluid::{FluidError, Grid};
use crate::lattice::Q;

/// Bytes of one stored population value in f32.
pub const VALUE_BYTES: u64 = 4;

/// What the populations are stored in. Either way they are collided in f32.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum Storage {
    #[default]
    F32,
    /// IEEE binary16 of the deviations times [`HALF_SCALE`] (needs the adapter's `shader-f16`).
    F16,
}

/// The deviations are stored in f16 times 2^12: deviations of slow flows (1e-6 and up) then lie
/// in f16's normal range (from 6.1e-5), where it keeps 11 significant bits, while the largest a
/// lattice holds (the rest population's, below 1/3 of rho0 ~ 1) stays far below its 65504. A power
/// of two, so scaling loses nothing.
pub const HALF_SCALE: f64 = 4096.0;

impl Storage {
    pub fn value_bytes(self) -> u64 {
        match self {
            Storage::F32 => 4,
            Storage::F16 => 2,
        }
    }
}

/// How a step moves the populations between cells.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum Streaming {
    /// Pull from the last step's lattice into a second one; the two then trade places.
    #[default]
    TwoLattices,
    /// One lattice overwritten in place, the AA pattern of Bailey et al. (2009). Steps alternate
    /// between two ways of storing the post-collision populations f*_i(x):
    /// - aligned, at (x, i), as a two-lattice run stores them. A step from it reads (x - c_i, i),
    ///   the pull, and writes f*_i(x) to (x + c_i, opposite(i)), the slots it read;
    /// - swapped, at (x + c_i, opposite(i)). A step from it reads and writes the cell's own slots:
    ///   f_i(x) at (x, opposite(i)), f*_i(x) back to (x, i), which is aligned again.
    ///
    /// Every kernel that touches populations exists for both and reaches the same f*_i(x) through
    /// either, so the values are those of two lattices to the bit (`tests/gpu_in_place.rs`).
    InPlace,
}

impl Streaming {
    /// Population lattices the run keeps on the device.
    pub fn copies(self) -> u64 {
        match self {
            Streaming::TwoLattices => 2,
            Streaming::InPlace => 1,
        }
    }

    /// The lattices in words, for `check` and the backends' descriptions.
    pub fn words(self) -> &'static str {
        match self {
            Streaming::TwoLattices => "two lattices",
            Streaming::InPlace => "one lattice streamed in place",
        }
    }

    /// What a backend's description adds: nothing for the usual two lattices.
    pub fn described(self) -> String {
        match self {
            Streaming::TwoLattices => String::new(),
            Streaming::InPlace => format!(", {}", self.words()),
        }
    }

    /// Storage bindings a kernel needs for `buffers` population buffers a lattice: with two
    /// lattices stream_collide binds both plus the solid mask; update_fields binds one lattice and
    /// four field arrays (the links and the node changes bind one lattice and three arrays).
    fn bindings_needed(self, buffers: usize) -> u32 {
        match self {
            Streaming::TwoLattices => (2 * buffers + 1).max(buffers + 4) as u32,
            Streaming::InPlace => (buffers + 4) as u32,
        }
    }

    /// The most population buffers a lattice may use under `limit` storage bindings a stage.
    fn max_buffers(self, limit: u32) -> u64 {
        match self {
            Streaming::TwoLattices => (limit.saturating_sub(1) / 2).min(limit.saturating_sub(4)),
            Streaming::InPlace => limit.saturating_sub(4),
        }
        .into()
    }
}

/// The split of one lattice over storage buffers.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct PopulationLayout {
    pub cells: u32,
    /// D: directions held by each buffer (the last one may hold fewer).
    pub directions_per_buffer: usize,
    /// Number of storage buffers per lattice.
    pub buffers: usize,
    pub storage: Storage,
    pub streaming: Streaming,
}

/// The adapter limits the plan depends on (a subset of `wgpu::Limits`, so planning is testable
/// without a device).
#[derive(Clone, Copy, Debug)]
pub struct MemoryLimits {
    pub max_storage_buffer_binding_size: u64,
    pub max_buffer_size: u64,
    pub max_storage_buffers_per_shader_stage: u32,
}

impl MemoryLimits {
    /// Bytes one population buffer may hold. Element indices are u32 in the kernels, so bindings
    /// past 4 GiB would overflow them.
    pub fn per_binding(&self) -> u64 {
        self.max_storage_buffer_binding_size
            .min(self.max_buffer_size)
            .min(u32::MAX as u64)
    }

    /// What the storage bindings the kernels may use can hold for the lattices of `streaming`
    /// (two lattices: stream_collide binds both and the solid mask; one: update_fields binds it
    /// and four field arrays); a lattice never needs more than one binding per direction. This is the "available" figure of [`FluidError::OutOfMemory`].
    pub fn population_capacity(&self, streaming: Streaming) -> u64 {
        let max_buffers = streaming.max_buffers(self.max_storage_buffers_per_shader_stage);
        streaming.copies() * max_buffers.min(Q as u64) * self.per_binding()
    }
}

impl From<&wgpu::Limits> for MemoryLimits {
    fn from(l: &wgpu::Limits) -> Self {
        Self {
            max_storage_buffer_binding_size: l.max_storage_buffer_binding_size,
            max_buffer_size: l.max_buffer_size,
            max_storage_buffers_per_shader_stage: l.max_storage_buffers_per_shader_stage,
        }
    }
}

impl PopulationLayout {
    /// Plans the split of a grid stored in f32, or explains why it does not fit.
    pub fn plan(grid: &Grid, limits: &MemoryLimits) -> Result<Self, FluidError> {
        Self::plan_stored(grid, limits, Storage::F32)
    }

    /// Plans the split of a grid stored in `storage`, in two lattices.
    pub fn plan_stored(
        grid: &Grid,
        limits: &MemoryLimits,
        storage: Storage,
    ) -> Result<Self, FluidError> {
        Self::plan_streamed(grid, limits, storage, Streaming::TwoLattices)
    }

    /// Plans the split of a grid stored in `storage`, in the lattices `streaming` keeps.
    pub fn plan_streamed(
        grid: &Grid,
        limits: &MemoryLimits,
        storage: Storage,
        streaming: Streaming,
    ) -> Result<Self, FluidError> {
        let cells = grid.cells();
        let value = storage.value_bytes();
        let copies = streaming.copies();
        let per_direction = cells as u64 * value;
        let needed = copies * Q as u64 * per_direction;
        let per_binding = limits.per_binding();
        let available = limits.population_capacity(streaming);
        let oom = || FluidError::OutOfMemory {
            cells,
            needed,
            available,
        };
        if cells == 0 || cells as u64 >= u32::MAX as u64 {
            return Err(oom());
        }
        let fit = (per_binding / per_direction) as usize;
        if fit == 0 {
            return Err(oom());
        }
        let buffers = Q.div_ceil(fit.min(Q));
        let directions_per_buffer = Q.div_ceil(buffers);
        if streaming.bindings_needed(buffers) > limits.max_storage_buffers_per_shader_stage {
            // A direction cannot be split across bindings: what the bindings hold for this grid
            // is whole directions, `fit` to a binding, which is less than their raw capacity.
            let max_buffers = streaming.max_buffers(limits.max_storage_buffers_per_shader_stage);
            let directions = (max_buffers * fit as u64).min(Q as u64);
            return Err(FluidError::OutOfMemory {
                cells,
                needed,
                available: copies * directions * per_direction,
            });
        }
        Ok(Self {
            cells: cells as u32,
            directions_per_buffer,
            buffers,
            storage,
            streaming,
        })
    }

    /// (buffer, offset in units of `cells`) of direction i.
    pub fn slot(&self, i: usize) -> (usize, usize) {
        (
            i / self.directions_per_buffer,
            i % self.directions_per_buffer,
        )
    }

    /// Directions stored in buffer b.
    pub fn directions_in(&self, b: usize) -> std::ops::Range<usize> {
        let start = b * self.directions_per_buffer;
        start..(start + self.directions_per_buffer).min(Q)
    }

    /// Size in bytes of buffer b: its values, rounded up to whole 4-byte words (copies and
    /// writes move whole words).
    pub fn buffer_bytes(&self, b: usize) -> u64 {
        let values = self.directions_in(b).len() as u64 * self.cells as u64;
        (values * self.storage.value_bytes()).next_multiple_of(4)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn lavapipe() -> MemoryLimits {
        MemoryLimits {
            max_storage_buffer_binding_size: 128 << 20,
            max_buffer_size: u32::MAX as u64,
            max_storage_buffers_per_shader_stage: 16,
        }
    }

    #[test]
    fn small_grids_use_one_buffer_and_large_ones_split_by_whole_directions() {
        let l = PopulationLayout::plan(&Grid::new(64, 64, 64), &lavapipe()).expect("64^3 fits");
        assert_eq!((l.buffers, l.directions_per_buffer), (1, 19));
        let l = PopulationLayout::plan(&Grid::new(140, 140, 140), &lavapipe())
            .expect("140^3 fits split");
        assert_eq!(l.buffers, 2);
        assert!((0..l.buffers).all(|b| l.buffer_bytes(b) <= 128 << 20));
        let covered: usize = (0..l.buffers).map(|b| l.directions_in(b).len()).sum();
        assert_eq!(covered, Q);
    }

    #[test]
    fn a_grid_whose_single_direction_exceeds_a_binding_is_out_of_memory() {
        let err =
            PopulationLayout::plan(&Grid::new(400, 400, 400), &lavapipe()).expect_err("too big");
        match err {
            FluidError::OutOfMemory { cells, needed, .. } => {
                assert_eq!(cells, 64_000_000);
                assert_eq!(needed, 2 * 19 * 4 * 64_000_000);
            }
            other => panic!("expected OutOfMemory, got {other}"),
        }
    }

    /// 480 x 102 x 480 cells (the 16 x 16 cilia array): one direction (94 MB) fits a 128 MiB
    /// binding but two do not, so each of the 2 x 19 directions needs a binding of its own, more
    /// than 16 bindings allow. The error says what the bindings hold for this grid, whole
    /// directions (2 x 7 x 94 MB), less than it needs: never an "available" above "needed".
    #[test]
    fn a_grid_needing_more_bindings_than_the_adapter_has_reports_what_they_hold_for_it() {
        let grid = Grid::new(480, 102, 480);
        match PopulationLayout::plan(&grid, &lavapipe()).expect_err("too many bindings") {
            FluidError::OutOfMemory {
                needed, available, ..
            } => {
                let per_direction = grid.cells() as u64 * 4;
                assert_eq!(needed, 2 * 19 * per_direction);
                assert_eq!(available, 2 * 7 * per_direction);
                assert!(available < needed);
            }
            other => panic!("expected OutOfMemory, got {other}"),
        }
    }

    /// The same array in one lattice of 16-bit values: two directions (2 x 47 MB) fit a binding,
    /// so 10 buffers, and its kernels bind at most 14 storage buffers (update_fields: the lattice
    /// and four fields), within lavapipe's 16. In f32 one lattice still needs 19 buffers (23
    /// bindings), and its error counts one copy: 12 bindings of one direction each.
    #[test]
    fn in_place_16_bit_storage_holds_the_array_that_two_lattices_cannot() {
        let grid = Grid::new(480, 102, 480);
        let l =
            PopulationLayout::plan_streamed(&grid, &lavapipe(), Storage::F16, Streaming::InPlace)
                .expect("one 16-bit lattice fits");
        assert_eq!((l.buffers, l.directions_per_buffer), (10, 2));
        assert!(Streaming::InPlace.bindings_needed(l.buffers) <= 16);
        assert!((0..l.buffers).all(|b| l.buffer_bytes(b) <= 128 << 20));
        assert!(
            PopulationLayout::plan_stored(&grid, &lavapipe(), Storage::F16).is_err(),
            "two 16-bit lattices need 2 x 10 + 1 bindings"
        );
        let per_direction = grid.cells() as u64 * 4;
        match PopulationLayout::plan_streamed(&grid, &lavapipe(), Storage::F32, Streaming::InPlace)
        {
            Err(FluidError::OutOfMemory {
                needed, available, ..
            }) => {
                assert_eq!(needed, 19 * per_direction);
                assert_eq!(available, 12 * per_direction);
            }
            other => panic!("expected OutOfMemory, got {other:?}"),
        }
    }
}
