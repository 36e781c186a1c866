//! CPU twin of shaders/stream_collide.wgsl: the fused pull-stream and collide of every fluid cell.
//!
//! Cell x gathers g_i(x - c_i) from the post-collision lattice of the last step (solid neighbours
//! hold the reflected populations that `bounce_back_links` put there), collides, and stores the
//! result in the other lattice. Solid cells are left untouched. Parallel over (y, z) rows.
//!
//! For speed a row is processed in chunks of `L` cells along x: the sources of one direction
//! for consecutive cells are consecutive in the structure-of-arrays lattice, so each chunk is
//! gathered with 19 contiguous copies (only the two cells at the row ends need the periodic wrap),
//! collided by `collide_lanes.rs` in loops over lanes that the compiler vectorises, and stored
//! with the solid mask (solid cells are computed with their chunk and not stored); a whole chunk
//! of fluid cells skips the wrap and mask tests, and at a row's ends sets its wrapped lanes
//! alone. The next chunks' lines are prefetched, and the row loop is compiled for AVX2 with FMA
//! (and, in release builds, AVX-512) besides the build's baseline and picked at run time (`Isa`).
//! Each lane performs exactly the scalar operations of `collide::collide`, so the result is bit
//! for bit that of the per-cell formulation, which tests/fluid_cpu_fast_path.rs checks. This file
//! must not touch the arithmetic of the operator: `collide.rs` stays its one definition.

use super::collide::Relaxation;
use super::collide_lanes::{Chunk, ChunkCollision, Ladd, Mrt, TwoRate};
use super::{Real, SharedMut, stride_of};
use crate::fluid::fluctuations::{NoiseModes, add_noise_lanes};
use crate::fluid::{Grid, wrap};
use crate::lattice::{C, Q};
use rayon::prelude::*;

/// How `stream_collide` writes the destination lattice; the values stored are the same either way.
///
/// Non-temporal stores skip the read of each line that a cached store makes first
/// (write-allocate): 2 x 19 values of traffic a cell update instead of 3 x 19. Whether that pays
/// depends on the core. Measured with `cargo bench --bench fluid_throughput -- stores` (192^3 BGK,
/// the same kernel and values, only the stores differ): on the 2-core AMD EPYC Zen 3 (AVX2, KVM)
/// of the README's earlier measurements they halved the rate at every size and in both
/// precisions (f32 132 MLUPS cached, 67 streaming); on a 2-core AMD EPYC with AVX-512 (Zen 4, KVM)
/// they raised it (f32 133 -> 163, f64 62 -> 110); on an Intel core with AVX-512 they gained
/// 3-15 % in f32 on lattices of 1 GB and more. [`Stores::for_this_machine`] picks by that.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum Stores {
    /// Ordinary cached stores everywhere.
    #[default]
    Cached,
    /// Non-temporal stores wherever the layout allows them.
    Streaming,
}

/// A lattice of at least this many bytes is written with non-temporal stores where the core
/// takes them well ([`Stores::for_this_machine`]): below it a step's lattice may still be in the
/// caches when the next step reads it, which a non-temporal store would have sent to memory. On
/// the AVX-512 machine measured, a 67 MB lattice lost by them and from 311 MB on none did; in
/// between the noise decided, so the edge is a choice inside that range (README).
pub const STREAMING_MIN_BYTES: usize = 256 << 20;

impl Stores {
    /// The stores the CPU backend writes a lattice of `lattice_bytes` bytes with: non-temporal
    /// ones on an x86-64 core with AVX-512 (every core measured that has it gained by them, the
    /// one measured without lost half its rate) for lattices past the caches
    /// ([`STREAMING_MIN_BYTES`]), cached ones otherwise.
    pub fn for_this_machine(lattice_bytes: usize) -> Self {
        #[cfg(target_arch = "x86_64")]
        if lattice_bytes >= STREAMING_MIN_BYTES && std::arch::is_x86_feature_detected!("avx512f") {
            return Self::Streaming;
        }
        let _ = lattice_bytes;
        Self::Cached
    }

    /// Both kinds, as `ciliasim bench --stores` lists them.
    pub const ALL: [Self; 2] = [Self::Cached, Self::Streaming];

    /// The name `ciliasim bench --stores` takes.
    pub fn name(self) -> &'static str {
        match self {
            Self::Cached => "cached",
            Self::Streaming => "streaming",
        }
    }

    /// The kind named `word` ([`Stores::name`]), if any.
    pub fn from_name(word: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|s| s.name() == word)
    }
}

/// Streams and collides every fluid cell of `src` into `dst`, with cached stores.
pub fn stream_collide<T: Real>(
    grid: &Grid,
    solid: &[bool],
    src: &[T],
    dst: &mut [T],
    relax: &Relaxation,
    rho0: T,
    force: [T; 3],
) {
    stream_collide_storing(grid, solid, src, dst, relax, rho0, force, Stores::Cached);
}

/// [`stream_collide`] with the choice of stores made by the caller (benchmarks and the test that
/// both kinds store the same values).
#[expect(
    clippy::too_many_arguments,
    reason = "the kernel's inputs as in `stream_collide`, and the one choice that changes no result"
)]
pub fn stream_collide_storing<T: Real>(
    grid: &Grid,
    solid: &[bool],
    src: &[T],
    dst: &mut [T],
    relax: &Relaxation,
    rho0: T,
    force: [T; 3],
    stores: Stores,
) {
    T::stream_collide_full(grid, solid, src, dst, relax, rho0, force, stores, None);
}

/// The thermal noise of one step for [`stream_collide_with_noise`]: k_B T, the amplitudes of
/// the operator's modes and the step's key (`fluctuations::step_key`).
#[derive(Clone, Copy, Debug)]
pub struct StepNoise {
    pub kt: f64,
    pub modes: NoiseModes,
    pub key: u32,
}

/// [`stream_collide`], with thermal noise added to every fluid cell after its collision when
/// `noise` is given (`fluctuations::add_noise`, with the cell's pre-collision density).
#[expect(
    clippy::too_many_arguments,
    reason = "the kernel's inputs as in `stream_collide`, and the step's noise"
)]
pub fn stream_collide_with_noise<T: Real>(
    grid: &Grid,
    solid: &[bool],
    src: &[T],
    dst: &mut [T],
    relax: &Relaxation,
    rho0: T,
    force: [T; 3],
    noise: Option<&StepNoise>,
) {
    T::stream_collide_full(
        grid,
        solid,
        src,
        dst,
        relax,
        rho0,
        force,
        Stores::Cached,
        noise,
    );
}

/// The kernel behind [`Real::stream_collide_full`], which each precision's impl calls.
#[expect(
    clippy::too_many_arguments,
    reason = "the union of the public entry points' inputs"
)]
pub(super) fn stream_collide_full<T: Real>(
    grid: &Grid,
    solid: &[bool],
    src: &[T],
    dst: &mut [T],
    relax: &Relaxation,
    rho0: T,
    force: [T; 3],
    stores: Stores,
    noise: Option<&StepNoise>,
) {
    stride_of(grid, src.len());
    assert_eq!(
        dst.len(),
        src.len(),
        "the destination lattice should have the source's runs"
    );
    assert_eq!(
        solid.len(),
        grid.cells(),
        "solid mask should hold one flag per cell"
    );
    // The operator is chosen once here, not per cell, so the lane loops hold no branch.
    struct TwoLattices<'a, T> {
        grid: &'a Grid,
        solid: &'a [bool],
        src: &'a [T],
        dst: &'a mut [T],
        stores: Stores,
    }
    impl<T: Real> WithOperator<T> for TwoLattices<'_, T> {
        fn run<K: ChunkCollision<T>>(self, op: &K) {
            stream_collide_with(self.grid, self.solid, self.src, self.dst, op, self.stores);
        }
    }
    let lattices = TwoLattices {
        grid,
        solid,
        src,
        dst,
        stores,
    };
    with_operator(relax, rho0, force, noise, lattices);
}

/// What runs with the chunk operator [`with_operator`] builds: the two-lattice kernel here, a row
/// of the in-place kernel in `in_place.rs`.
pub(super) trait WithOperator<T: Real> {
    fn run<K: ChunkCollision<T>>(self, op: &K);
}

/// Builds the chunk operator of `relax` (wrapped in the step's thermal noise when there is some)
/// and hands it to `job`.
pub(super) fn with_operator<T: Real, J: WithOperator<T>>(
    relax: &Relaxation,
    rho0: T,
    force: [T; 3],
    noise: Option<&StepNoise>,
    job: J,
) {
    match *relax {
        Relaxation::TwoRate {
            omega_plus,
            omega_minus,
        } => {
            let op = TwoRate {
                omega_plus: T::of(omega_plus),
                omega_minus: T::of(omega_minus),
                rho0,
                force,
            };
            with_noise(op, noise, rho0, job);
        }
        Relaxation::Ladd {
            lambda_shear,
            lambda_bulk,
        } => {
            let op = Ladd {
                lambda_shear: T::of(lambda_shear),
                lambda_bulk: T::of(lambda_bulk),
                rho0,
                force,
            };
            with_noise(op, noise, rho0, job);
        }
        Relaxation::Mrt { .. } => {
            let rates = relax.mrt_rates().expect("an MRT relaxation has MRT rates");
            let op = Mrt {
                rates: rates.map(T::of),
                rho0,
                force,
            };
            with_noise(op, noise, rho0, job);
        }
    }
}

/// Runs `job` with operator `op`, wrapped in the thermal noise when there is some.
fn with_noise<T: Real, K: ChunkCollision<T>, J: WithOperator<T>>(
    op: K,
    noise: Option<&StepNoise>,
    rho0: T,
    job: J,
) {
    match noise {
        None => job.run(&op),
        Some(noise) => job.run(&Thermal {
            inner: op,
            kt: T::of(noise.kt),
            modes: noise.modes,
            key: noise.key,
            rho0,
        }),
    }
}

/// An operator followed by the thermal noise of each lane's cell, added lane-wise by
/// `fluctuations::add_noise_lanes`, whose lanes do the operations of its per-cell case.
struct Thermal<T, K> {
    inner: K,
    kt: T,
    modes: NoiseModes,
    key: u32,
    rho0: T,
}

impl<T: Real, K: ChunkCollision<T>> ChunkCollision<T> for Thermal<T, K> {
    #[inline(always)]
    fn apply<const L: usize>(&self, g: &mut Chunk<T, L>, cell0: usize) {
        // The density as the kernels form it: rho_0 + the sum of the deviations.
        let mut drho = [T::zero(); L];
        for gi in g.iter() {
            for l in 0..L {
                drho[l] = drho[l] + gi[l];
            }
        }
        let mut rho = [T::zero(); L];
        for l in 0..L {
            rho[l] = self.rho0 + drho[l];
        }
        self.inner.apply(g, cell0);
        add_noise_lanes(g, &rho, self.kt, &self.modes, self.key, cell0);
    }
}

/// The widest vector instruction set this CPU has, for the row loops of both kernels.
///
/// The operators' multiply-adds are fused (`mul_add`, rounded once), so the values are the same
/// for every set: an FMA instruction where the set has one, the C library's `fma` where it has
/// not. On a default x86-64 build (SSE2) that is a call per lane and operation, which made the
/// kernel ten times slower (BGK f32 at 48^3, test profile: 91-95 MLUPS before the fusion, 8-9
/// after it), so the AVX2 copy requires FMA as well and is compiled in every build, the tests'
/// included (on an x86-64 CPU without AVX2 and FMA, older ones and some low-power ones, the
/// kernels run that slow baseline, which [`Isa::described`] says). The AVX-512 copy (which
/// implies FMA) is compiled in release builds only: the row is generic over the operator, the
/// precision and the noise, so each set compiles 12 copies of it, and without the AVX-512 ones
/// the crate's dev build took 4.6 minutes instead of 8.1 on 2 cores.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(super) enum Isa {
    /// Whatever the build targets (SSE2 on a default x86-64 build).
    Baseline,
    /// AVX2 with FMA.
    #[cfg(target_arch = "x86_64")]
    Avx2,
    #[cfg(all(target_arch = "x86_64", not(debug_assertions)))]
    Avx512,
}

impl Isa {
    pub(super) fn detect() -> Self {
        #[cfg(all(target_arch = "x86_64", not(debug_assertions)))]
        if std::arch::is_x86_feature_detected!("avx512f") {
            return Isa::Avx512;
        }
        #[cfg(target_arch = "x86_64")]
        if std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma")
        {
            return Isa::Avx2;
        }
        Isa::Baseline
    }

    /// The kernels' instruction set in words, for the backend's description; on an x86-64 CPU
    /// without AVX2 and FMA it says that the fused multiply-adds are then calls of the C library.
    pub(super) fn described() -> &'static str {
        match Isa::detect() {
            Isa::Baseline if cfg!(target_arch = "x86_64") => {
                "no AVX2 and FMA: kernels about ten times slower"
            }
            Isa::Baseline => "baseline instructions",
            #[cfg(target_arch = "x86_64")]
            Isa::Avx2 => "AVX2 and FMA",
            #[cfg(all(target_arch = "x86_64", not(debug_assertions)))]
            Isa::Avx512 => "AVX-512",
        }
    }
}

/// Picks the chunk width: `L` cells with 64 bytes per direction, one cache line and one AVX-512
/// register, so 16 f32 or 8 f64. 16 f64 lanes measured a third slower in Ladd (its live values
/// no longer fit the registers), 8 f32 lanes half as fast as 16.
fn stream_collide_with<T: Real, K: ChunkCollision<T>>(
    grid: &Grid,
    solid: &[bool],
    src: &[T],
    dst: &mut [T],
    op: &K,
    stores: Stores,
) {
    if std::mem::size_of::<T>() == 4 {
        stream_collide_chunked::<T, K, 16>(grid, solid, src, dst, op, stores);
    } else {
        stream_collide_chunked::<T, K, 8>(grid, solid, src, dst, op, stores);
    }
}

fn stream_collide_chunked<T: Real, K: ChunkCollision<T>, const L: usize>(
    grid: &Grid,
    solid: &[bool],
    src: &[T],
    dst: &mut [T],
    op: &K,
    stores: Stores,
) {
    let streaming = streaming_stores::<T, L>(grid, dst, stores);
    let out = SharedMut::new(dst.as_mut_ptr());
    let isa = Isa::detect();
    (0..grid.ny * grid.nz).into_par_iter().for_each(|row| {
        match isa {
            Isa::Baseline => {
                stream_collide_row::<T, K, L>(grid, solid, src, out, op, row, streaming)
            }
            // SAFETY (both): `detect` found the instruction set on this CPU; the row contract is
            // that of `stream_collide_row`, which this task meets (one task per row).
            #[cfg(target_arch = "x86_64")]
            Isa::Avx2 => unsafe {
                stream_collide_row_avx2::<T, K, L>(grid, solid, src, out, op, row, streaming)
            },
            #[cfg(all(target_arch = "x86_64", not(debug_assertions)))]
            Isa::Avx512 => unsafe {
                stream_collide_row_avx512::<T, K, L>(grid, solid, src, out, op, row, streaming)
            },
        }
        if streaming {
            // Non-temporal stores are weakly ordered: fence them before this task's end makes
            // the row visible to whichever thread reads it next.
            fence_streaming_stores();
        }
    });
}

/// Whether this step writes its full chunks with non-temporal stores: on x86-64, when `stores`
/// asks for them and every chunk's 19 destination runs start on a cache line: the buffer does
/// (the CPU backend's `AlignedBuf`), and both the stride of its runs and the row length are
/// multiples of the chunk width `L` (64 bytes of values). Otherwise every store is an ordinary
/// one; the values stored are the same either way.
fn streaming_stores<T, const L: usize>(grid: &Grid, dst: &[T], stores: Stores) -> bool {
    stores == Stores::Streaming
        && cfg!(target_arch = "x86_64")
        && L * std::mem::size_of::<T>() == 64
        && (dst.as_ptr() as usize).is_multiple_of(64)
        && (dst.len() / Q).is_multiple_of(L)
        && grid.nx.is_multiple_of(L)
}

/// Whether `stream_collide_storing` with `stores` writes `dst` of this grid with non-temporal
/// stores (for tests that must know they reach that path, and for benchmarks to report it).
pub fn uses_streaming_stores<T: Real>(grid: &Grid, dst: &[T], stores: Stores) -> bool {
    if std::mem::size_of::<T>() == 4 {
        streaming_stores::<T, 16>(grid, dst, stores)
    } else {
        streaming_stores::<T, 8>(grid, dst, stores)
    }
}

#[inline(always)]
fn fence_streaming_stores() {
    #[cfg(target_arch = "x86_64")]
    // SAFETY: a store fence has no precondition.
    unsafe {
        std::arch::x86_64::_mm_sfence()
    };
}

/// `stream_collide_row` compiled for AVX2 and FMA: the lane loops run 8 f32 or 4 f64 lanes at a
/// time. Vector width changes no result: every lane still does its own scalar operations, and
/// the only fused ones are the operators' `mul_add` (Rust never fuses a multiply and an add on
/// its own).
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
fn stream_collide_row_avx2<T: Real, K: ChunkCollision<T>, const L: usize>(
    grid: &Grid,
    solid: &[bool],
    src: &[T],
    out: SharedMut<T>,
    op: &K,
    row: usize,
    streaming: bool,
) {
    stream_collide_row::<T, K, L>(grid, solid, src, out, op, row, streaming);
}

/// `stream_collide_row` compiled for AVX-512: a chunk is one register per direction.
#[cfg(all(target_arch = "x86_64", not(debug_assertions)))]
#[target_feature(enable = "avx512f")]
fn stream_collide_row_avx512<T: Real, K: ChunkCollision<T>, const L: usize>(
    grid: &Grid,
    solid: &[bool],
    src: &[T],
    out: SharedMut<T>,
    op: &K,
    row: usize,
    streaming: bool,
) {
    stream_collide_row::<T, K, L>(grid, solid, src, out, op, row, streaming);
}

/// Streams and collides the cells of row `row` (y = row % ny, z = row / ny) into the lattice behind
/// `out`, which must have the length of `src` and whose row `row` no other thread touches; with
/// `streaming`, as [`streaming_stores`] decided for that lattice.
#[inline(always)]
fn stream_collide_row<T: Real, K: ChunkCollision<T>, const L: usize>(
    grid: &Grid,
    solid: &[bool],
    src: &[T],
    out: SharedMut<T>,
    op: &K,
    row: usize,
    streaming: bool,
) {
    let nx = grid.nx;
    let stride = stride_of(grid, src.len());
    let src_row = source_rows(grid, stride, row);
    let base = nx * row;
    let dst_ptr = out.get() as *const T;
    let mut g: Chunk<T, L> = [[T::zero(); L]; Q];
    // A whole chunk takes the fluid chunks' path below, at the row's ends too, unless more than
    // half its cells are solid; a row without solid cells, as most are, is tested once. Only
    // the chunks that are mostly solid, and rows shorter than a chunk, take the general path (in
    // a row that crosses a body all chunks did once, a quarter of the deposition cell's rows).
    let fluid_row = !any_set(&solid[base..base + nx]);
    let mut x0 = 0;
    while x0 < nx {
        if x0 + L > nx && nx > L {
            // A row longer than a chunk but not a whole number of them ends with a whole chunk
            // that overlaps the one before it, instead of a short one: its copies and stores
            // then have a constant length (a short chunk's were calls of `memcpy` and one
            // scalar store per cell and direction: 5 % of the deposition cell's fluid step,
            // 60-cell rows). The cells it shares with the chunk before are computed again from
            // the same sources by the same operations, so they are stored again with the
            // values they already hold.
            x0 = nx - L;
        }
        let len = L.min(nx - x0);
        let cell0 = base + x0;
        let mask = &solid[cell0..cell0 + len];
        // A whole chunk with at most half its cells solid takes the fluid chunks' path too, its
        // solid cells keeping what they hold. The general path stores each fluid cell's 19
        // values one by one; this one reads each solid cell's 19 back instead and stores every
        // direction whole, which is cheaper up to half a chunk of solid cells.
        let solids = if fluid_row { 0 } else { count_set(mask) };
        if len == L && solids <= L / 2 {
            let ends = (x0 == 0, x0 + L == nx);
            // SAFETY: the chunk lies inside its row, which only this task writes, and `keep` is
            // its mask; the other conditions are those of `stream_collide_row` itself.
            unsafe {
                fluid_chunk(
                    &mut g,
                    src,
                    &src_row,
                    out,
                    op,
                    stride,
                    nx,
                    x0,
                    cell0,
                    ends,
                    (solids > 0).then_some(mask),
                    streaming,
                )
            };
            x0 += L;
            continue;
        }
        if solids < len {
            prefetch::<T, L>(
                src,
                (!streaming).then_some(dst_ptr),
                &src_row,
                stride,
                nx,
                x0,
                cell0,
            );
            gather(&mut g, src, &src_row, nx, x0, len);
            op.apply(&mut g, cell0);
            // SAFETY: the chunk's cells lie in this row, which only this task writes; with
            // `streaming` the lattice meets the alignment `streaming_stores` checked.
            unsafe { store(&g, out, stride, cell0, mask, streaming) };
        }
        x0 += L;
    }
}

/// The start of the source row of each direction for row `row` (y = row % ny, z = row / ny) of
/// a lattice whose runs are `stride` apart: direction i's row y - c_y, z - c_z, wrapped
/// periodically, in run i. The pull of both kernels reads a cell's f_i there, at x - c_x.
/// `wrap` compares where a remainder would divide (two divisions per direction and row were 7 %
/// of a 96^3 step), and the nine rows (c_y, c_z in {1, 0, -1}) are formed once for the 19
/// directions to pick from (what a row costs beyond its chunks fell from 764 to 627
/// instructions; callgrind, 48^3 f32 BGK on AVX2).
#[inline(always)]
pub(super) fn source_rows(grid: &Grid, stride: usize, row: usize) -> [usize; Q] {
    let (nx, ny, nz) = (grid.nx, grid.ny, grid.nz);
    let (y, z) = (row % ny, row / ny);
    let sy = [1i64, 0, -1].map(|c| wrap(y as i64 - c, ny));
    let sz = [1i64, 0, -1].map(|c| wrap(z as i64 - c, nz));
    let rows: [[usize; 3]; 3] = sz.map(|sz| sy.map(|sy| nx * (sy + ny * sz)));
    let mut src_row = [0usize; Q];
    each!(i {
        src_row[i] = i * stride + rows[(1 - C[i][2]) as usize][(1 - C[i][1]) as usize];
    });
    src_row
}

/// Streams and collides one whole chunk of `L` cells: each direction is one copy, and every cell
/// is stored, the cells that `keep` marks (solid ones) with the values they hold. The steps are
/// those of the general path in `stream_collide_row` (prefetch, gather, collide, store), written
/// out per direction with its c_x a constant and without bounds checks, which took more than a
/// third of the instructions of a step (callgrind, 96^3 f32 BGK on AVX2: 50 of 125 a cell update
/// were scalar index, test and branch instructions).
///
/// At a row's ends (`ends`: the chunk starts the row, ends it, or both) the copy of a direction
/// that wraps there reads one value just before or just after the row, which is not the cell's
/// source, and that lane is then given its wrapped source, as `gather` does: the first cell's
/// source for c_x = 1 is the row's last value, the last cell's for c_x = -1 its first. The first
/// and last chunks of a row took the general path before, half the chunks of a 60-cell row.
///
/// # Safety
/// `src` holds `Q * stride` values and `src_row` the starts of the chunk's source rows as
/// `stream_collide_row` computes them (rows of `nx` values); `out` points to a lattice of
/// `Q * stride` values whose cells `cell0 .. cell0 + L` no other thread touches meanwhile;
/// `x0 + L <= nx`, `ends` is `(x0 == 0, x0 + L == nx)`, and `keep`, when given, has `L` flags;
/// with `streaming`, the lattice meets the alignment that `streaming_stores` checked.
#[expect(
    clippy::too_many_arguments,
    reason = "the chunk, its lattices and where it lies; one call site, inlined"
)]
#[inline(always)]
unsafe fn fluid_chunk<T: Real, K: ChunkCollision<T>, const L: usize>(
    g: &mut Chunk<T, L>,
    src: &[T],
    src_row: &[usize; Q],
    out: SharedMut<T>,
    op: &K,
    stride: usize,
    nx: usize,
    x0: usize,
    cell0: usize,
    (first, last): (bool, bool),
    keep: Option<&[bool]>,
    streaming: bool,
) {
    // The copies that run one value past a row read inside `src`: before the row only with
    // c_x = 1, never in direction 0, so not before `src`; after it only with c_x = -1, never in
    // direction Q - 1, so not past `src` (see the safety comment of the copy).
    const { assert!(C[0][0] != 1 && C[Q - 1][0] != -1) };
    let s = src.as_ptr();
    let d = out.get();
    each!(i {
        // The source of cell x0 in direction i is x0 - c_x of its source row, which starts at
        // src_row[i] = i stride + (start of a row within the direction). Away from the row's
        // ends the chunk's L sources lie inside that row; a first chunk with c_x = 1 starts one
        // value before it, at src_row[i] - 1 >= i stride - 1 >= 0 (i >= 1 here); a last chunk
        // with c_x = -1 ends one value after it, at src_row[i] + nx <= i stride + cells <=
        // (i + 1) stride <= Q stride - 1 (i <= Q - 2 here).
        let from = (src_row[i] + x0).wrapping_add_signed(-(C[i][0] as isize));
        // As `prefetch` asks: the lines of the chunk `PREFETCH_AHEAD` cells on.
        prefetch_lines::<T, L>(
            s.wrapping_add(from + PREFETCH_AHEAD),
            (!streaming).then(|| d.wrapping_add(i * stride + cell0 + PREFETCH_AHEAD) as *const T),
        );
        // SAFETY: `from .. from + L` lies in `src`, as said above.
        unsafe { std::ptr::copy_nonoverlapping(s.add(from), g[i].as_mut_ptr(), L) };
        if C[i][0] == 1 && first {
            // SAFETY: the last value of the source row, inside `src`.
            g[i][0] = unsafe { *s.add(src_row[i] + nx - 1) };
            // As `prefetch` asks at a row's start: the wrapped source of the next row's first
            // cell.
            prefetch_wrapped(s.wrapping_add(src_row[i] + 2 * nx - 1));
        }
        if C[i][0] == -1 && last {
            // SAFETY: the first value of the source row, inside `src`.
            g[i][L - 1] = unsafe { *s.add(src_row[i]) };
        }
    });
    op.apply(g, cell0);
    if let Some(keep) = keep {
        // The lanes of the cells kept were computed from whatever their sources held (every
        // lane is computed alone, so no other lane saw them) and now take back the lattice's
        // values, bit for bit, to be stored again with the rest.
        for (l, _) in keep.iter().enumerate().filter(|(_, k)| **k) {
            for (i, gi) in g.iter_mut().enumerate() {
                // SAFETY: cell cell0 + l of direction i, inside the lattice and this task's.
                gi[l] = unsafe { *d.add(i * stride + cell0 + l) };
            }
        }
    }
    each!(i {
        // SAFETY: per the contract, i * stride + cell0 + L <= Q * stride, the cells are this
        // task's, and with `streaming` the run starts on a cache line.
        unsafe { store_run(&g[i], d.add(i * stride + cell0), streaming) };
    });
}

/// Writes one direction's run of `L` values of a chunk to `to`: with `streaming` as one whole
/// cache line by non-temporal stores, otherwise by ordinary ones.
///
/// # Safety
/// `to .. to + L` is writable and no other thread touches it meanwhile; with `streaming`, `L`
/// values of `T` are 64 bytes and `to` lies on a 64-byte boundary.
#[inline(always)]
unsafe fn store_run<T: Real, const L: usize>(from: &[T; L], to: *mut T, streaming: bool) {
    #[cfg(target_arch = "x86_64")]
    if streaming {
        use std::arch::x86_64::{__m128i, _mm_loadu_si128, _mm_stream_si128};
        let from = from.as_ptr() as *const __m128i;
        // SAFETY: per the contract the destination is one aligned 64-byte line; the run is read
        // as four unaligned 16-byte pieces.
        unsafe {
            let to = to as *mut __m128i;
            for k in 0..4 {
                _mm_stream_si128(to.add(k), _mm_loadu_si128(from.add(k)));
            }
        }
        return;
    }
    #[cfg(not(target_arch = "x86_64"))]
    let _ = streaming;
    // SAFETY: per the contract.
    unsafe { std::ptr::copy_nonoverlapping(from.as_ptr(), to, L) };
}

/// The flags as their bytes, for the counts and tests below, which vectorise over bytes.
#[inline(always)]
fn flag_bytes(flags: &[bool]) -> &[u8] {
    // SAFETY: a bool is one byte holding 0 or 1, so the flags read as bytes are valid u8s.
    unsafe { std::slice::from_raw_parts(flags.as_ptr() as *const u8, flags.len()) }
}

/// How many flags are set, as one sum over the flags' bytes.
#[inline(always)]
pub(super) fn count_set(flags: &[bool]) -> usize {
    flag_bytes(flags).iter().map(|&b| usize::from(b)).sum()
}

/// Whether any flag is set, as one OR over the flags' bytes (`contains` on a `bool` slice tested
/// them one by one: 6 instructions a cell of a 96^3 step).
#[inline(always)]
fn any_set(flags: &[bool]) -> bool {
    flag_bytes(flags).iter().fold(0u8, |acc, b| acc | b) != 0
}

/// Fills the chunk of cells x0 .. x0 + len with their streamed-in populations g_i(x - c_i), and
/// the lanes past `len` with zeros (they are computed but never stored).
#[inline(always)]
fn gather<T: Real, const L: usize>(
    g: &mut Chunk<T, L>,
    src: &[T],
    src_row: &[usize; Q],
    nx: usize,
    x0: usize,
    len: usize,
) {
    for i in 0..Q {
        let cx = C[i][0];
        let row = src_row[i];
        // Only the first cell of a row (pulling from x = -1) and the last (from x = nx) wrap.
        let lo = usize::from(cx == 1 && x0 == 0);
        let hi = if cx == -1 && x0 + len == nx {
            len - 1
        } else {
            len
        };
        let start = (row + x0 + lo).wrapping_add_signed(-(cx as isize));
        if lo == 0 && hi == L {
            g[i].copy_from_slice(&src[start..start + L]);
        } else if len == L && lo == 1 {
            g[i][1..].copy_from_slice(&src[start..start + L - 1]);
            g[i][0] = src[row + nx - 1];
        } else if len == L && hi == L - 1 {
            g[i][..L - 1].copy_from_slice(&src[start..start + L - 1]);
            g[i][L - 1] = src[row];
        } else {
            g[i][lo..hi].copy_from_slice(&src[start..start + (hi - lo)]);
            if lo == 1 {
                g[i][0] = src[row + nx - 1];
            }
            if hi < len {
                g[i][len - 1] = src[row];
            }
            g[i][len..].fill(T::zero());
        }
    }
}

/// How far ahead of the chunk being gathered the next sources are prefetched, in cells.
pub(super) const PREFETCH_AHEAD: usize = 32;

/// Asks for the source and destination lines of the chunk `PREFETCH_AHEAD` cells on, so that
/// their loads overlap the collision of this chunk: the 38 streams of the structure-of-arrays
/// lattice are more than the hardware prefetcher follows. Past the end of a row the addresses run
/// on into the next row in y, which is the row this task usually takes next. Destination lines
/// are asked for only when `dst` is given (not when they are written with non-temporal stores,
/// which need no read).
#[inline(always)]
fn prefetch<T, const L: usize>(
    src: &[T],
    dst: Option<*const T>,
    src_row: &[usize; Q],
    stride: usize,
    nx: usize,
    x0: usize,
    cell0: usize,
) {
    for i in 0..Q {
        // Wrapping arithmetic: a prefetch past the end of the lattice is harmless, a pointer
        // formed by `add` past it would not be.
        let s = src.as_ptr().wrapping_add(src_row[i] + x0 + PREFETCH_AHEAD);
        let d = dst.map(|d| d.wrapping_add(i * stride + cell0 + PREFETCH_AHEAD));
        prefetch_lines::<T, L>(s, d);
        if x0 == 0 && C[i][0] == 1 {
            // The wrapped source of the next row's first cell, x = nx - 1 of its source row:
            // the prefetches running along the rows reach it only after it is read (it was the
            // hottest load left, 7% of the time, and is gone with this).
            prefetch_wrapped(src.as_ptr().wrapping_add(src_row[i] + 2 * nx - 1));
        }
    }
}

/// Asks for the line of `w` in L2: the wrapped source a row's first cell reads.
#[inline(always)]
fn prefetch_wrapped<T>(w: *const T) {
    #[cfg(target_arch = "x86_64")]
    // SAFETY: prefetch never faults and reads nothing into the program.
    unsafe {
        std::arch::x86_64::_mm_prefetch::<{ std::arch::x86_64::_MM_HINT_T1 }>(w as *const i8)
    };
    #[cfg(not(target_arch = "x86_64"))]
    let _ = w;
}

/// Asks for every 64-byte line of one direction's run of `L` values: the sources at `s` into L2,
/// the destinations at `d`, when given, into L1. A run of f64 not aligned to a line (the sources
/// with c_x != 0 are one value off) spans three lines, not two, hence the last value's line.
///
/// Sources go to L2 only: on grids of 2^k cells per lattice plane the streams lie a multiple of
/// 4 KiB apart, so the nine directions without a y offset and the 19 destinations compete for one
/// L1 set of 12 ways; T1 measured a little faster than T0 (64^3, best of 5: f32 BGK 96 -> 102
/// MLUPS, f64 level). Destinations go to L1, where the stores need them (without their prefetch
/// f64 drops by a quarter).
#[inline(always)]
pub(super) fn prefetch_lines<T, const L: usize>(s: *const T, d: Option<*const T>) {
    #[cfg(target_arch = "x86_64")]
    {
        use std::arch::x86_64::{_MM_HINT_T0, _MM_HINT_T1, _mm_prefetch};
        let line = (64 / std::mem::size_of::<T>()).max(1);
        // SAFETY: prefetch never faults and reads nothing into the program; the addresses are
        // formed with wrapping arithmetic.
        unsafe {
            let mut l = 0;
            while l < L {
                _mm_prefetch::<_MM_HINT_T1>(s.wrapping_add(l) as *const i8);
                if let Some(d) = d {
                    _mm_prefetch::<_MM_HINT_T0>(d.wrapping_add(l) as *const i8);
                }
                l += line;
            }
            _mm_prefetch::<_MM_HINT_T1>(s.wrapping_add(L - 1) as *const i8);
            if let Some(d) = d {
                _mm_prefetch::<_MM_HINT_T0>(d.wrapping_add(L - 1) as *const i8);
            }
        }
    }
    #[cfg(not(target_arch = "x86_64"))]
    let _ = (s, d);
}

/// Writes the chunk's fluid cells (`mask` false) to the lattice behind `out`; a full chunk of
/// fluid cells with `streaming` as whole cache lines by non-temporal stores.
///
/// # Safety
/// `out` must point to a lattice of `Q * stride` values, `cell0 + mask.len() <= stride`, and no
/// other thread may touch those cells meanwhile. With `streaming`, `L` values of `T` must be 64
/// bytes and every `out + i * stride + cell0` must lie on a 64-byte boundary.
#[inline(always)]
unsafe fn store<T: Real, const L: usize>(
    g: &Chunk<T, L>,
    out: SharedMut<T>,
    stride: usize,
    cell0: usize,
    mask: &[bool],
    streaming: bool,
) {
    let p = out.get();
    let full = mask.len() == L && !mask.iter().any(|s| *s);
    if full {
        each!(i {
            // SAFETY: per the contract, i * stride + cell0 + L <= Q * stride, the range is ours,
            // and with `streaming` it starts on a cache line.
            unsafe { store_run(&g[i], p.add(i * stride + cell0), streaming) };
        });
    } else {
        for (l, s) in mask.iter().enumerate() {
            if !s {
                for i in 0..Q {
                    // SAFETY: as above, for the single cell cell0 + l.
                    unsafe { *p.add(i * stride + cell0 + l) = g[i][l] };
                }
            }
        }
    }
}
