//! The fluid solver: what every backend (CPU reference, GPU) offers the stepper.
//!
//! A backend owns the populations of one lattice and advances them by one LB step: it applies the
//! boundary links (interpolated bounce-back with the moving-wall term and the momentum-exchange force
//! of each link) and then the fused stream-and-collide of the bulk. It knows nothing about scenes,
//! shapes or solids: walls reach it only as a solid mask and lists of [`Link`]s.
//!
//! Two kinds of boundary. Fixed walls (the faces of the box and fixed obstacles, built by
//! [`links`]) are set once with [`FluidSolver::set_links`] and stay on the device. Moving bodies
//! (built by `crate::coupling`) change every step: [`FluidSolver::set_moving_boundary`] hands
//! over the cells they covered or uncovered since the last step ([`NodeChange`]) and, when the
//! surfaces moved, their new links. A step then runs
//! 1. `update_moving_nodes`: a covered cell leaves the fluid and reports its momentum and mass; an
//!    uncovered cell is refilled with the equilibrium at the body's velocity and the mean density
//!    of its fluid neighbours, and reports minus what it received;
//! 2. `bounce_back_links` on the fixed links, in place (their targets are fixed solid cells);
//! 3. `bounce_back_links` on the moving links in two phases, every reflected population computed
//!    before any is stored, because a moving link's far end may be a fluid cell (a diagonal through
//!    a thin shell) that another link reads;
//! 4. the fused stream-and-collide.
//!
//! A moving link may shadow a fixed one with the same (cell, direction) when the body's surface is
//! nearer than the wall (a cilium's foot); it is applied after the fixed links and so wins.
//!
//! Populations are stored as deviations from their rest values, g_i = f_i - w_i rho_0, so that
//! single precision keeps the digits of the small flow signals (see DESIGN.md, precision).

pub mod boundary;
pub mod collision;
pub mod counting;
pub mod cpu;
pub mod fluctuations;
pub mod geometry;
pub mod gpu;
pub mod links;
pub mod populations;

pub use collision::{Collision, Relaxation};
pub use populations::{DirectionSlot, DirectionValues, Populations};

use crate::lattice::Q;
use std::ops::ControlFlow;

/// Dimensions of a lattice, including any solid layers that hold wall links.
/// Cell (x, y, z) has linear index x + nx (y + ny z); populations are stored structure-of-arrays,
/// direction-major: population i of cell c sits at i * cells + c wherever a backend hands them
/// over (the CPU backend holds each direction's run a little further apart inside, see
/// `cpu::direction_stride`).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Grid {
    pub nx: usize,
    pub ny: usize,
    pub nz: usize,
}

impl Grid {
    pub fn new(nx: usize, ny: usize, nz: usize) -> Self {
        Self { nx, ny, nz }
    }

    pub fn cells(&self) -> usize {
        self.nx * self.ny * self.nz
    }

    pub fn index(&self, x: usize, y: usize, z: usize) -> usize {
        x + self.nx * (y + self.ny * z)
    }

    pub fn coords(&self, cell: usize) -> [usize; 3] {
        let x = cell % self.nx;
        let yz = cell / self.nx;
        [x, yz % self.ny, yz / self.ny]
    }

    /// The cell reached from `cell` by the integer offset `d`, wrapping periodically on every axis.
    /// Walls are represented by solid cells, so the wrap is only ever taken on periodic axes.
    pub fn offset(&self, cell: usize, d: [i32; 3]) -> usize {
        let [x, y, z] = self.coords(cell);
        let w = |v: usize, dv: i32, n: usize| wrap(v as i64 + dv as i64, n);
        self.index(
            w(x, d[0], self.nx),
            w(y, d[1], self.ny),
            w(z, d[2], self.nz),
        )
    }

    /// The cells reached from `cell` by a lattice velocity `c` (components -1, 0 or 1) and by
    /// -c, wrapping periodically: [`Grid::offset`] of both, from one division of the index into
    /// coordinates and with the wrap of a unit step (a comparison an axis, no general case). The
    /// link checks and the link assembly ask for both ends of every link, each step.
    #[inline]
    pub fn neighbours(&self, cell: usize, c: [i32; 3]) -> [usize; 2] {
        debug_assert!(
            c.iter().all(|v| v.abs() <= 1),
            "a lattice velocity, not {c:?}"
        );
        let [x, y, z] = self.coords(cell);
        // Branch-free: the step's result is -1, n or in range, each mapped by a select.
        let up = |v: usize, d: i32, n: usize| {
            let t = v.wrapping_add_signed(d as isize);
            let t = if t == n { 0 } else { t };
            if t == usize::MAX { n - 1 } else { t }
        };
        let [cx, cy, cz] = c;
        [
            self.index(up(x, cx, self.nx), up(y, cy, self.ny), up(z, cz, self.nz)),
            self.index(
                up(x, -cx, self.nx),
                up(y, -cy, self.ny),
                up(z, -cz, self.nz),
            ),
        ]
    }

    /// Bytes of population storage for two copies (the ping-pong pair) at `bytes_per_value`.
    pub fn population_bytes(&self, bytes_per_value: usize) -> u64 {
        2 * Q as u64 * self.cells() as u64 * bytes_per_value as u64
    }
}

/// `v` wrapped periodically into 0..n (n > 0). Coordinates one period or less outside, which are
/// all the lattice's offsets make, wrap with a comparison; only farther ones pay for a division
/// (the coupling wraps every link end it finds, and the division was its costliest operation).
#[inline]
pub fn wrap(v: i64, n: usize) -> usize {
    let n = n as i64;
    if (0..n).contains(&v) {
        v as usize
    } else if (-n..0).contains(&v) {
        (v + n) as usize
    } else if (n..n.saturating_mul(2)).contains(&v) {
        (v - n) as usize
    } else {
        v.rem_euclid(n) as usize
    }
}

/// Asks for the cache line of `value` ahead of its use (x86-64; nothing elsewhere): a hint with no
/// effect on any value, for loops whose next loads are scattered (the coupling's table of
/// crossings, the moving links' populations).
#[inline(always)]
pub(crate) fn prefetch_line<T>(value: &T) {
    #[cfg(target_arch = "x86_64")]
    // SAFETY: a prefetch reads nothing into the program and never faults.
    unsafe {
        std::arch::x86_64::_mm_prefetch::<{ std::arch::x86_64::_MM_HINT_T0 }>(
            value as *const T as *const i8,
        );
    }
    #[cfg(not(target_arch = "x86_64"))]
    let _ = value;
}

/// What a fluid backend needs to start: the lattice, its solid cells, the operator and the rest density.
#[derive(Clone, Debug)]
pub struct FluidSetup {
    pub grid: Grid,
    /// One flag per cell; solid cells are neither collided nor streamed into.
    pub solid: Vec<bool>,
    pub relaxation: Relaxation,
    pub rho0: f64,
    pub body_force: [f64; 3],
}

/// Marks a [`Link`] whose upstream cell (x_f - c_i) is not fluid, so the q < 1/2 branch of the
/// interpolation cannot use it.
pub const NO_UPSTREAM: u32 = u32::MAX;

/// One lattice link that crosses a wall: fluid cell `cell`, direction `dir` pointing into the wall.
///
/// The population leaving `cell` along `dir` is reflected back into `cell` along the opposite
/// direction by the interpolated bounce-back of Bouzidi, Firdaouss and Lallemand (2001), with the
/// moving-wall term of Ladd (1994) for a wall moving at `wall_velocity`. The same record serves fixed
/// walls (zero velocity, q = 1/2 for half-way bounce-back) and moving solid surfaces.
///
/// Keep in sync with `struct Link` in shaders/common.wgsl.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, bytemuck::Pod, bytemuck::Zeroable)]
pub struct Link {
    /// Fluid cell x_f the link starts from.
    pub cell: u32,
    /// Direction i, pointing from the fluid cell into the wall.
    pub dir: u32,
    /// Cell x_f - c_i, or [`NO_UPSTREAM`] when that cell is not fluid.
    pub upstream: u32,
    /// Solid cell x_f + c_i whose slot of the opposite direction receives the reflected population,
    /// so that the stream step pulls it into x_f like any other neighbour.
    pub target: u32,
    /// Wall velocity u_b at the crossing point (x, y, z), lattice units.
    pub wall_velocity: [f32; 3],
    /// Fractional distance q in (0, 1] from the fluid cell to the wall along c_i.
    pub q: f32,
}

const _: () = assert!(std::mem::size_of::<Link>() == 32);
const _: () = assert!(std::mem::offset_of!(Link, wall_velocity) == 16);
const _: () = assert!(std::mem::offset_of!(Link, q) == 28);

/// A cell that a moving body covered or uncovered since the last step.
/// Keep in sync with `struct NodeChange` in shaders/common.wgsl (32 bytes; offsets asserted here).
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, bytemuck::Pod, bytemuck::Zeroable)]
pub struct NodeChange {
    pub cell: u32,
    /// [`COVERED`] or [`UNCOVERED`].
    pub kind: u32,
    pub pad: [u32; 2],
    /// Velocity of the body at the cell (x, y, z, unused): what an uncovered cell is refilled with.
    pub velocity: [f32; 4],
}

const _: () = assert!(std::mem::size_of::<NodeChange>() == 32);
const _: () = assert!(std::mem::offset_of!(NodeChange, velocity) == 16);

/// [`NodeChange::kind`] of a fluid cell that a body now covers.
pub const COVERED: u32 = 0;
/// [`NodeChange::kind`] of a covered cell that the body has left.
pub const UNCOVERED: u32 = 1;

/// What one node change took from the fluid and gave to the body that caused it: the momentum
/// (x, y, z) and the mass (w) of a covered cell's fluid, or minus what an uncovered cell was
/// refilled with. Keep in sync with `NodeExchange` in shaders/common.wgsl.
pub type NodeExchange = [f32; 4];

/// The wall force of one link for the last step, by momentum exchange (thesis eq. 32, ambient term at rho_0),
/// in lattice units (x, y, z, unused). Keep in sync with `LinkForce` in shaders/common.wgsl.
pub type LinkForce = [f32; 4];

/// How often, and how long, the host has waited for the backend's work in flight since the
/// backend was opened, by cause. The CPU backend's one piece of work in flight is a step's
/// stream-collide (with the overlap on): each wait for it is a drain, and while it waits the
/// thread runs the task's rows with the others.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct HostWaits {
    /// Waits for all submitted work: field, guard and population read-backs, `finish`, and on
    /// the CPU every wait for the stream-collide in flight (the next step's node changes too).
    pub drains: u64,
    /// Waits for one coupled step's read-back of the moving-boundary forces (one per coupled step).
    pub exchanges: u64,
    /// Waits that bound the queue: a step that would leave more than a few steps in flight waits
    /// for the oldest of them, never for the queue to empty.
    pub throttles: u64,
    /// The wall-clock time spent in all of them.
    pub waited: std::time::Duration,
}

/// What the stability guard and the diagnostics need of the fluid, reduced over its fluid cells.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct GuardStats {
    /// Fluid cells (not solid, not covered by a body).
    pub fluid_cells: u64,
    /// Total mass of the fluid cells.
    pub mass: f64,
    /// Total momentum rho u of the fluid cells.
    pub momentum: [f64; 3],
    /// The largest speed and its cell.
    pub max_speed: f64,
    pub fastest: usize,
    /// The smallest density and its cell.
    pub min_density: f64,
    pub lowest: usize,
    /// The first cell (lowest index) whose density or velocity is not finite.
    pub non_finite: Option<usize>,
}

impl GuardStats {
    /// The reduction of the fields on the host: what every backend must report.
    pub fn of_fields(fields: &Fields, solid: &[bool]) -> Self {
        let mut g = GuardStats::start();
        for (c, (rho, u)) in fields.density.iter().zip(&fields.velocity).enumerate() {
            g.add(c, solid[c], *rho, *u);
        }
        g.finish()
    }

    /// The empty reduction, before [`GuardStats::add`] takes the cells in order.
    pub fn start() -> Self {
        GuardStats {
            min_density: f64::INFINITY,
            max_speed: -1.0,
            ..GuardStats::default()
        }
    }

    /// Takes cell `c` (solid or not) with its density and velocity; cells must come in
    /// increasing order, so that the sums are those of [`GuardStats::of_fields`] to the bit.
    #[inline]
    pub fn add(&mut self, c: usize, solid: bool, rho: f64, u: [f64; 3]) {
        if solid {
            return;
        }
        self.fluid_cells += 1;
        if !rho.is_finite() || !u.iter().all(|v| v.is_finite()) {
            self.non_finite = Some(self.non_finite.map_or(c, |b: usize| b.min(c)));
            return;
        }
        self.mass += rho;
        for a in 0..3 {
            self.momentum[a] += rho * u[a];
        }
        let speed = (u[0] * u[0] + u[1] * u[1] + u[2] * u[2]).sqrt();
        if speed > self.max_speed {
            self.max_speed = speed;
            self.fastest = c;
        }
        if rho < self.min_density {
            self.min_density = rho;
            self.lowest = c;
        }
    }

    /// The reduction once every cell has been added.
    pub fn finish(mut self) -> Self {
        self.max_speed = self.max_speed.max(0.0);
        self
    }
}

/// Density and velocity of every cell (solid cells report rest density and zero velocity).
#[derive(Clone, Debug, Default)]
pub struct Fields {
    pub density: Vec<f64>,
    pub velocity: Vec<[f64; 3]>,
}

/// Errors a fluid backend reports.
#[derive(Debug, thiserror::Error)]
pub enum FluidError {
    /// The grid does not fit the memory a backend may use.
    #[error(
        "the grid of {cells} cells needs {needed} bytes of population storage but {available} bytes are available; \
         reduce [domain] size or use a backend with more memory"
    )]
    OutOfMemory {
        cells: usize,
        needed: u64,
        available: u64,
    },
    /// A link refers to a cell or direction outside the lattice.
    #[error("link {index} is invalid: {reason}")]
    BadLink { index: usize, reason: String },
    /// A node change does not match the solid mask.
    #[error("node change {index} is invalid: {reason}")]
    BadNodeChange { index: usize, reason: String },
    /// A buffer handed to the backend has the wrong length.
    #[error("{what} has {got} entries, the lattice needs {want}")]
    BadLength {
        what: &'static str,
        got: usize,
        want: usize,
    },
    /// No GPU adapter could be used.
    #[error("{0}")]
    NoAdapter(String),
    /// The GPU reported an error.
    #[error("GPU error: {0}")]
    Gpu(String),
    /// Thermal fluctuations cannot be run as asked.
    #[error("thermal fluctuations: {0}")]
    Fluctuations(String),
}

/// What a fluid backend offers the stepper. Values cross this interface in f64 whatever the
/// backend's own precision.
pub trait FluidSolver {
    /// A short description: backend, precision and device.
    fn describe(&self) -> String;
    /// The hardware it runs on: the CPU model and thread count, or the GPU adapter's name,
    /// backend, type and driver.
    fn device(&self) -> String;
    /// The precision the populations are stored and collided in ("f32" or "f64").
    fn precision(&self) -> &'static str;
    fn grid(&self) -> Grid;
    /// The solid flag of every cell: fixed solids and the cells moving bodies cover now.
    fn solid(&self) -> &[bool];
    /// Replaces the fixed links (walls and fixed obstacles), validated against the fixed solid
    /// mask. Forces reported afterwards are in the order of this list.
    fn set_links(&mut self, links: &[Link]) -> Result<(), FluidError>;
    /// The moving boundary for the next step: `changes` are applied to the post-collision state of
    /// the last step, and `links`, when given, replace the moving links (otherwise the last ones
    /// stay). Both are validated here, the links against the mask after the changes: every link
    /// starts in a fluid cell, points at its true neighbour, has a fluid upstream cell or none,
    /// q in (0, 1], a finite wall velocity, and no two share a (cell, direction).
    fn set_moving_boundary(
        &mut self,
        changes: &[NodeChange],
        links: Option<&[Link]>,
    ) -> Result<(), FluidError>;
    /// After a step: the momentum-exchange force on the body side of every moving link, and what
    /// every node change of that step exchanged, both in the order they were handed over.
    fn moving_exchange(
        &mut self,
        forces: &mut Vec<[f64; 3]>,
        nodes: &mut Vec<[f64; 4]>,
    ) -> Result<(), FluidError>;
    /// Sets the body force density (Guo scheme) applied uniformly from the next step on.
    fn set_body_force(&mut self, force: [f64; 3]);
    /// Advances one LB step: bounce-back links, then stream and collide. With the overlap on
    /// ([`FluidSolver::set_overlap`]) it may return once the links are done, their forces ready
    /// for [`FluidSolver::moving_exchange`] and [`FluidSolver::link_forces`], while the
    /// stream-collide goes on; every other call waits for it.
    fn step(&mut self) -> Result<(), FluidError>;
    /// Waits until the steps handed over are done (for timing them; every read waits anyway).
    fn finish(&mut self) -> Result<(), FluidError> {
        Ok(())
    }
    /// Lets a step's stream-collide run on while the host spreads its forces, advances the
    /// bodies and finds the next links (on by default where the backend can), or not. The same
    /// operations run on the same values either way, so the results are the same to the bit
    /// (tests/coupled_overlap.rs, tests/gpu_coupled_parity.rs).
    fn set_overlap(&mut self, _overlap: bool) {}
    /// Whether steps overlap as [`FluidSolver::set_overlap`] says.
    fn overlaps(&self) -> bool {
        false
    }
    /// Turns thermal fluctuations on (checked against the operator and the rest density) or off,
    /// from the next step on, which is step `next_step` of the run (0 for a run starting now, the
    /// checkpoint's step for a resumed one): it keys the draws.
    fn set_fluctuations(
        &mut self,
        fluctuations: Option<fluctuations::Fluctuations>,
        next_step: u64,
    ) -> Result<(), FluidError>;
    /// Momentum-exchange force on the wall of every link, computed during the last step.
    fn link_forces(&mut self, out: &mut Vec<[f64; 3]>) -> Result<(), FluidError>;
    /// Density and velocity of every cell after the last step.
    fn fields(&mut self) -> Result<Fields, FluidError>;
    /// The guard's reduction of the fields after the last step. By default from [`Self::fields`]
    /// on the host; a backend whose fields live elsewhere (the GPU) reduces them there and reads
    /// back only the result.
    fn guard_stats(&mut self) -> Result<GuardStats, FluidError> {
        let fields = self.fields()?;
        Ok(GuardStats::of_fields(&fields, self.solid()))
    }
    /// The population deviations g_i, structure-of-arrays, for parity checks and checkpoints.
    fn populations(&mut self) -> Result<Vec<f64>, FluidError>;
    /// Overwrites the population deviations (same layout as [`FluidSolver::populations`]).
    fn set_populations(&mut self, g: &[f64]) -> Result<(), FluidError>;
    /// The population deviations in the precision this backend stores them in (f32 for 16-bit
    /// storage, which widens to it exactly), for checkpoints: half the host memory of
    /// [`FluidSolver::populations`] for an f32 lattice, and nothing rounded.
    fn stored_populations(&mut self) -> Result<Populations, FluidError> {
        self.populations().map(Populations::F64)
    }
    /// Whether [`FluidSolver::stored_populations`] gives f32 (the backend keeps f32 or 16 bits).
    fn stored_populations_are_f32(&self) -> bool {
        matches!(self.precision(), "f32" | "f16")
    }
    /// Overwrites the population deviations from a copy in either precision (a checkpoint's).
    fn set_stored_populations(&mut self, g: &Populations) -> Result<(), FluidError> {
        match g {
            Populations::F64(v) => self.set_populations(v),
            Populations::F32(v) => {
                self.set_populations(&v.iter().map(|&x| x as f64).collect::<Vec<_>>())
            }
        }
    }
    /// Hands `visit` the population deviations of each direction in turn (i = 0, 1, ..., 18, in
    /// the cell order of [`FluidSolver::populations`]) in the precision the backend stores them
    /// in, until it breaks: a checkpoint is written from them without a copy of the whole lattice
    /// on the host. The CPU lends its lattice in place; the GPU reads one direction at a time
    /// through its staging buffer.
    fn visit_directions(
        &mut self,
        visit: &mut dyn FnMut(usize, DirectionValues<'_>) -> ControlFlow<()>,
    ) -> Result<(), FluidError>;
    /// Overwrites the population deviations direction by direction: `fill(i, slot)` writes
    /// direction i (in the layout of [`FluidSolver::visit_directions`]) into `slot`, for i = 0,
    /// 1, ..., 18, until it breaks. The CPU lends its lattice in place; the GPU holds one
    /// direction's values and stored bytes at a time (two directions' bytes for 16-bit storage
    /// of an odd cell count). A fill that breaks off leaves the lattice partly overwritten, for
    /// the caller to discard.
    fn load_directions(
        &mut self,
        fill: &mut dyn FnMut(usize, DirectionSlot<'_>) -> ControlFlow<()>,
    ) -> Result<(), FluidError>;
    /// The first population deviation (index in the layout of [`FluidSolver::populations`], and
    /// value) that is not finite or exceeds `bound` in magnitude: the whole-state check of a
    /// run's last step, searched direction by direction ([`FluidSolver::visit_directions`]), so
    /// that no copy of the whole lattice is made.
    fn population_outside(&mut self, bound: f64) -> Result<Option<(usize, f64)>, FluidError> {
        let cells = self.grid().cells();
        let mut found = None;
        self.visit_directions(&mut |i, values| match values.first_outside(bound) {
            Some((c, g)) => {
                found = Some((i * cells + c, g));
                ControlFlow::Break(())
            }
            None => ControlFlow::Continue(()),
        })?;
        Ok(found)
    }
    /// Sets every fluid cell to the equilibrium of the rest density moving at `u` (the initial
    /// flow of a scene), without the host holding all populations at once where the backend
    /// can avoid it.
    fn set_uniform_flow(&mut self, u: [f64; 3]) -> Result<(), FluidError>;
    /// The GPU backend itself, for its own settings (the workgroup size, its adapter); `None`
    /// for the others.
    fn gpu_mut(&mut self) -> Option<&mut gpu::GpuFluid> {
        None
    }
    /// How often, and how long, the host has waited for the backend's work in flight so far
    /// (zero for a backend that leaves none in flight).
    fn host_waits(&self) -> HostWaits {
        HostWaits::default()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The comparison wrap gives Euclid's remainder everywhere: near the period, far from it, and
    /// at the ends of i64 (where `v + n` or `v - n` would overflow if the range tests let them by).
    #[test]
    fn wrap_is_the_euclidean_remainder() {
        for n in [1usize, 2, 3, 7, 64] {
            let ni = n as i64;
            let near = -3 * ni..=3 * ni;
            let far = [
                i64::MIN,
                i64::MIN + 1,
                -1_000_003,
                1_000_003,
                i64::MAX - 1,
                i64::MAX,
            ];
            for v in near.chain(far) {
                assert_eq!(wrap(v, n), v.rem_euclid(ni) as usize, "v = {v}, n = {n}");
            }
        }
    }

    /// Offsets of a lattice direction, and long ones, wrap on every axis like the coordinates.
    #[test]
    fn offset_wraps_each_axis() {
        let g = Grid::new(5, 4, 3);
        for cell in 0..g.cells() {
            let [x, y, z] = g.coords(cell);
            for d in [[1, 0, 0], [-1, -1, 0], [0, 1, -1], [-1, 1, 1], [11, -9, 7]] {
                let want = g.index(
                    (x as i64 + d[0] as i64).rem_euclid(5) as usize,
                    (y as i64 + d[1] as i64).rem_euclid(4) as usize,
                    (z as i64 + d[2] as i64).rem_euclid(3) as usize,
                );
                assert_eq!(g.offset(cell, d), want, "cell {cell}, offset {d:?}");
            }
        }
    }

    /// Both neighbours along every lattice velocity are those of `offset`, on a grid whose
    /// axes include a single cell (where c and -c reach the cell itself) and two cells.
    #[test]
    fn neighbours_are_the_offsets_both_ways() {
        for g in [Grid::new(5, 4, 3), Grid::new(1, 2, 7)] {
            for cell in 0..g.cells() {
                for c in crate::lattice::C {
                    let back = [-c[0], -c[1], -c[2]];
                    assert_eq!(
                        g.neighbours(cell, c),
                        [g.offset(cell, c), g.offset(cell, back)],
                        "cell {cell}, velocity {c:?}"
                    );
                }
            }
        }
    }
}
