//! The CPU reference fluid backend, generic over f32 and f64, multi-threaded with rayon.
//!
//! Each kernel of the GPU backend has its twin here, in a file of the same name: `stream_collide`,
//! `bounce_back_links` and `update_fields`. This backend defines what the GPU must reproduce; it is
//! written for clarity first and speed second, and never depends on the GPU code. The one place
//! where speed shaped the code is the chunked `stream_collide` with its lane-wise operators
//! (`collide_lanes`), held to the scalar operators of `collide` to the bit by a test.

/// Runs `$body` once per listed direction with `$i` bound to it, so that every index into the
/// lattice constants is a literal the compiler folds (for the chunked kernel: `collide_lanes` and
/// `stream_collide`; defined before their modules so that both see it).
macro_rules! each {
    ($i:ident in [$($n:literal),*] $body:block) => {
        $( { let $i: usize = $n; $body } )*
    };
    ($i:ident $body:block) => {
        each!($i in [0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14, 15, 16, 17, 18] $body)
    };
}

pub mod aligned;
pub mod bounce_back_links;
pub mod collide;
mod collide_lanes;
pub mod in_place;
pub mod stream_collide;
pub mod update_fields;
pub mod update_moving_nodes;

/// A small deterministic generator for the unit tests of the kernels (64-bit LCG).
#[cfg(test)]
pub(crate) struct TestRng(pub u64);

#[cfg(test)]
impl TestRng {
    /// The next value, uniform in [0, 1).
    pub fn uniform(&mut self) -> f64 {
        self.0 = self
            .0
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        (self.0 >> 11) as f64 / (1u64 << 53) as f64
    }
}

use super::Relaxation;
use super::boundary::{
    CheckedLinks, MovingLinkChecker, apply_node_changes, check_fixed_links, validate_node_changes,
};
use super::fluctuations::{Fluctuations, NoiseModes, step_key};
use super::gpu::Streaming;
use super::populations::Widen;
use super::{DirectionSlot, DirectionValues, Populations};
use super::{
    Fields, FluidError, FluidSetup, FluidSolver, Grid, GuardStats, HostWaits, Link, LinkForce,
    NodeChange, NodeExchange,
};
use crate::lattice::{Q, W};
use aligned::AlignedBuf;
use in_place::{Aligned, Slots, Swapped};
use rayon::prelude::*;
use std::ops::ControlFlow;
use std::sync::Arc;
use std::sync::mpsc;
use std::time::Instant;
use stream_collide::Stores;

/// The floating-point types the CPU backend runs in.
pub trait Real:
    num_traits::Float + Send + Sync + Default + std::fmt::Debug + Widen + 'static
{
    const NAME: &'static str;
    /// `values`, held in this precision.
    fn stored(values: Vec<Self>) -> Populations;
    /// `values` lent as one direction's deviations, in this precision.
    fn direction(values: &[Self]) -> DirectionValues<'_>;
    /// `values` lent as room for one direction's deviations, in this precision.
    fn slot(values: &mut [Self]) -> DirectionSlot<'_>;
    fn of(x: f64) -> Self;
    fn as_f64(self) -> f64;
    /// An integer below 2^24, exactly (without a detour through f64, for vectorised loops).
    fn of_u24(x: u32) -> Self;
    /// The chunked stream-and-collide kernel in this precision, which every public entry point of
    /// [`stream_collide`] calls. A method of each impl rather than a generic function, so that
    /// the kernel is compiled once, here: from opt-level 2 up, a crate that calls a generic
    /// function of another compiles its own copy of it, and every test crate stepping a fluid
    /// compiled the kernel's 1.5 MB of machine code again.
    #[expect(
        clippy::too_many_arguments,
        reason = "the union of the public entry points' inputs"
    )]
    fn stream_collide_full(
        grid: &Grid,
        solid: &[bool],
        src: &[Self],
        dst: &mut [Self],
        relax: &Relaxation,
        rho0: Self,
        force: [Self; 3],
        stores: stream_collide::Stores,
        noise: Option<&stream_collide::StepNoise>,
    );

    /// The in-place kernel's one step in this precision (`in_place::stream_collide_in_place`),
    /// compiled once in the library like [`Real::stream_collide_full`]: as a generic function
    /// each test crate that steps a lattice in place compiled its own copies of its rows.
    #[expect(
        clippy::too_many_arguments,
        reason = "the in-place kernel's inputs as in `in_place::stream_collide_in_place`"
    )]
    fn stream_collide_in_place_full(
        grid: &Grid,
        solid: &[bool],
        g: &mut [Self],
        swapped: bool,
        relax: &Relaxation,
        rho0: Self,
        force: [Self; 3],
        noise: Option<&stream_collide::StepNoise>,
    );
}

/// The bodies of both impls' [`Real::stream_collide_full`] and
/// [`Real::stream_collide_in_place_full`].
macro_rules! stream_collide_full_in {
    ($t:ty) => {
        #[inline(never)]
        fn stream_collide_full(
            grid: &Grid,
            solid: &[bool],
            src: &[$t],
            dst: &mut [$t],
            relax: &Relaxation,
            rho0: $t,
            force: [$t; 3],
            stores: stream_collide::Stores,
            noise: Option<&stream_collide::StepNoise>,
        ) {
            stream_collide::stream_collide_full(
                grid, solid, src, dst, relax, rho0, force, stores, noise,
            );
        }

        #[inline(never)]
        fn stream_collide_in_place_full(
            grid: &Grid,
            solid: &[bool],
            g: &mut [$t],
            swapped: bool,
            relax: &Relaxation,
            rho0: $t,
            force: [$t; 3],
            noise: Option<&stream_collide::StepNoise>,
        ) {
            in_place::stream_collide_in_place_body(
                grid, solid, g, swapped, relax, rho0, force, noise,
            );
        }
    };
}

impl Real for f32 {
    const NAME: &'static str = "f32";
    fn stored(values: Vec<Self>) -> Populations {
        Populations::F32(values)
    }
    fn direction(values: &[Self]) -> DirectionValues<'_> {
        DirectionValues::F32(values)
    }
    fn slot(values: &mut [Self]) -> DirectionSlot<'_> {
        DirectionSlot::F32(values)
    }
    #[inline(always)]
    fn of(x: f64) -> Self {
        x as f32
    }
    #[inline(always)]
    fn as_f64(self) -> f64 {
        self as f64
    }
    #[inline(always)]
    fn of_u24(x: u32) -> Self {
        x as f32
    }
    stream_collide_full_in!(f32);
}

impl Real for f64 {
    const NAME: &'static str = "f64";
    fn stored(values: Vec<Self>) -> Populations {
        Populations::F64(values)
    }
    fn direction(values: &[Self]) -> DirectionValues<'_> {
        DirectionValues::F64(values)
    }
    fn slot(values: &mut [Self]) -> DirectionSlot<'_> {
        DirectionSlot::F64(values)
    }
    #[inline(always)]
    fn of(x: f64) -> Self {
        x
    }
    #[inline(always)]
    fn as_f64(self) -> f64 {
        self
    }
    #[inline(always)]
    fn of_u24(x: u32) -> Self {
        x as f64
    }
    stream_collide_full_in!(f64);
}

/// The CPU reference backend.
pub struct CpuFluid<T: Real> {
    grid: Grid,
    /// Solid now: the fixed solids and the cells moving bodies cover. Shared with the
    /// stream-collide in flight, if any; changed only when none is.
    solid: Arc<Vec<bool>>,
    /// A copy of `solid` that takes the next step's node changes first, so that the node
    /// changes and moving links handed over are checked against it while a stream-collide in
    /// flight still reads `solid`; equal to `solid` between calls.
    solid_ahead: Vec<bool>,
    /// The fixed solids alone, as set up.
    fixed_solid: Vec<bool>,
    relaxation: Relaxation,
    rho0: f64,
    body_force: [f64; 3],
    /// Post-collision deviations of the current step (structure-of-arrays), direction i from
    /// `i * stride` on ([`direction_stride`] with two lattices: a little more than the cells, so
    /// that the 19 runs of a chunk fall in different sets of the caches; the cells in place).
    /// Both lattices start on a cache line, so that a chunk's runs are whole lines.
    current: AlignedBuf<T>,
    /// The other half of the ping-pong pair (empty when streaming in place).
    next: AlignedBuf<T>,
    /// Two lattices, or `current` alone streamed in place.
    streaming: Streaming,
    /// In place: whether `current` is swapped (after an odd number of steps since it was last
    /// aligned); never with two lattices.
    swapped: bool,
    /// How a two-lattice step writes `next` ([`Stores::for_this_machine`] unless set).
    stores: Stores,
    /// Whether those stores are non-temporal ones here (`stores` asks for them and the layout
    /// allows them), found when `stores` is set, while `next` is at hand.
    streaming_stores: bool,
    links: bounce_back_links::FixedLinks,
    forces: Vec<LinkForce>,
    moving: CheckedLinks,
    moving_forces: Vec<LinkForce>,
    /// The reflected populations of the moving links, computed before any is stored.
    reflected: Vec<T>,
    node_exchange: Vec<NodeExchange>,
    /// Whether node changes were handed over since the last step; without them the next step
    /// reports none.
    changes_pending: bool,
    checker: MovingLinkChecker,
    scratch: Vec<u32>,
    /// Thermal fluctuations, when on, with the amplitudes of the operator's modes.
    fluctuations: Option<(Fluctuations, NoiseModes)>,
    /// The index of the next step in the run, which keys its thermal draws.
    noise_step: u64,
    /// Whether `step` leaves its stream-collide running on the thread pool (see
    /// [`FluidSolver::set_overlap`]).
    overlap: bool,
    /// Whether a stream-collide is in flight: it holds `current` and `next` (left empty here)
    /// and hands them back through `done` when it ends.
    in_flight: bool,
    /// Where the stream-collide in flight hands the lattices back (or its panic), kept from step
    /// to step so that a step allocates only the task itself.
    done: (
        mpsc::SyncSender<StreamCollided<T>>,
        mpsc::Receiver<StreamCollided<T>>,
    ),
    /// The waits for a stream-collide in flight so far, and their time (drains alone).
    waits: HostWaits,
}

/// What a stream-collide task hands back: the lattices, or the panic that ended it.
type StreamCollided<T> = std::thread::Result<Lattices<T>>;

/// The two lattices of a [`CpuFluid`], as a stream-collide in flight takes them and gives them
/// back (`current` the one it wrote).
struct Lattices<T: Real> {
    current: AlignedBuf<T>,
    next: AlignedBuf<T>,
}

/// Everything one stream-collide reads, owned, so that it can run on the thread pool while the
/// host goes on with its other work.
struct StreamCollide<T: Real> {
    grid: Grid,
    solid: Arc<Vec<bool>>,
    lattices: Lattices<T>,
    streaming: Streaming,
    swapped: bool,
    stores: Stores,
    relaxation: Relaxation,
    rho0: T,
    force: [T; 3],
    noise: Option<stream_collide::StepNoise>,
}

impl<T: Real> StreamCollide<T> {
    /// Streams and collides into the lattices' `current`, which then holds the new state.
    fn run(self) -> Lattices<T> {
        let Lattices {
            mut current,
            mut next,
        } = self.lattices;
        match self.streaming {
            Streaming::TwoLattices => {
                T::stream_collide_full(
                    &self.grid,
                    &self.solid,
                    &current,
                    &mut next,
                    &self.relaxation,
                    self.rho0,
                    self.force,
                    self.stores,
                    self.noise.as_ref(),
                );
                std::mem::swap(&mut current, &mut next);
            }
            Streaming::InPlace => {
                in_place::stream_collide_in_place(
                    &self.grid,
                    &self.solid,
                    &mut current,
                    self.swapped,
                    &self.relaxation,
                    self.rho0,
                    self.force,
                    self.noise.as_ref(),
                );
            }
        }
        Lattices { current, next }
    }
}

/// Waits for what `done` brings, running other tasks of the thread pool meanwhile when this
/// thread is one of its workers (the stream-collide's own rows among them), so that the wait
/// keeps its core busy; outside the pool it blocks.
fn wait_helping<R>(done: &mpsc::Receiver<R>) -> R {
    loop {
        match done.try_recv() {
            Ok(r) => return r,
            Err(mpsc::TryRecvError::Disconnected) => {
                unreachable!("a stream-collide task sends its lattices before it ends")
            }
            Err(mpsc::TryRecvError::Empty) => {}
        }
        match rayon::yield_now() {
            Some(rayon::Yield::Executed) => {}
            Some(rayon::Yield::Idle) => std::thread::yield_now(),
            None => {
                return done
                    .recv()
                    .expect("a stream-collide task sends its lattices before it ends");
            }
        }
    }
}

impl<T: Real> CpuFluid<T> {
    /// A fluid at rest at the rest density, in two lattices.
    pub fn new(setup: FluidSetup) -> Result<Self, FluidError> {
        Self::with_streaming(setup, Streaming::TwoLattices)
    }

    /// How a two-lattice step writes its lattice from now on (the values are the same either
    /// way; [`Stores::for_this_machine`] is the default). In place every store goes to a line the
    /// step has just read, so there is no write-allocate to skip and the choice changes nothing.
    pub fn set_stores(&mut self, stores: Stores) {
        self.settle();
        self.stores = stores;
        self.streaming_stores = self.streaming == Streaming::TwoLattices
            && stream_collide::uses_streaming_stores(&self.grid, &self.next, stores);
    }

    /// Whether a step writes its lattice with non-temporal stores: with two lattices, when
    /// [`CpuFluid::set_stores`] (or the default) asks for them and the layout allows them
    /// ([`stream_collide::uses_streaming_stores`]).
    pub fn uses_streaming_stores(&self) -> bool {
        self.streaming_stores
    }

    /// A fluid at rest at the rest density, in the lattices `streaming` keeps.
    pub fn with_streaming(setup: FluidSetup, streaming: Streaming) -> Result<Self, FluidError> {
        let n = setup.grid.cells();
        // In place, the rows are copied into a buffer and back, and the spaced runs measured 3-8 %
        // slower at 256^3 (BGK f32 83-91 against 91-94 MLUPS, four alternated pairs), so that
        // lattice keeps its runs the cells apart.
        let stride = match streaming {
            Streaming::TwoLattices => direction_stride(n),
            Streaming::InPlace => n,
        };
        if setup.solid.len() != n {
            return Err(FluidError::BadLength {
                what: "solid mask",
                got: setup.solid.len(),
                want: n,
            });
        }
        let mut fluid = Self {
            grid: setup.grid,
            fixed_solid: setup.solid.clone(),
            solid_ahead: setup.solid.clone(),
            solid: Arc::new(setup.solid),
            relaxation: setup.relaxation,
            rho0: setup.rho0,
            body_force: setup.body_force,
            current: AlignedBuf::zeroed(Q * stride),
            next: AlignedBuf::zeroed(match streaming {
                Streaming::TwoLattices => Q * stride,
                Streaming::InPlace => 0,
            }),
            streaming,
            swapped: false,
            stores: Stores::Cached,
            streaming_stores: false,
            links: bounce_back_links::FixedLinks::default(),
            forces: Vec::new(),
            moving: CheckedLinks::default(),
            moving_forces: Vec::new(),
            reflected: Vec::new(),
            node_exchange: Vec::new(),
            changes_pending: false,
            checker: MovingLinkChecker::default(),
            scratch: Vec::new(),
            fluctuations: None,
            noise_step: 0,
            overlap: true,
            in_flight: false,
            done: mpsc::sync_channel(1),
            waits: HostWaits::default(),
        };
        fluid.set_stores(Stores::for_this_machine(
            Q * stride * std::mem::size_of::<T>(),
        ));
        Ok(fluid)
    }

    /// Waits for the stream-collide in flight, if any, and takes its lattices back; a panic in
    /// it goes on here.
    fn settle(&mut self) {
        if !std::mem::take(&mut self.in_flight) {
            return;
        }
        let start = Instant::now();
        let done = wait_helping(&self.done.1);
        self.waits.drains += 1;
        self.waits.waited += start.elapsed();
        match done {
            Ok(lattices) => self.take_back(lattices),
            Err(panic) => std::panic::resume_unwind(panic),
        }
    }

    /// Holds the lattices a stream-collide gives back, `current` the one it wrote.
    fn take_back(&mut self, lattices: Lattices<T>) {
        self.current = lattices.current;
        self.next = lattices.next;
    }

    /// The fixed and the moving links on `current`, whose populations `slots` finds.
    fn bounce_back<S: Slots>(&mut self, slots: &S) {
        bounce_back_links::bounce_back_fixed_links(
            &self.grid,
            &self.links,
            &self.solid,
            &mut self.current,
            slots,
            &mut self.forces,
            T::of(self.rho0),
        );
        if !self.moving.is_empty() {
            bounce_back_links::bounce_back_moving_links(
                &self.grid,
                &self.moving,
                &mut self.current,
                slots,
                &mut self.reflected,
                &mut self.moving_forces,
                T::of(self.rho0),
            );
        }
    }

    /// The node changes on `current`, whose populations `slots` finds.
    fn update_nodes<S: Slots>(&mut self, changes: &[NodeChange], slots: &S) {
        update_moving_nodes::update_moving_nodes(
            &self.grid,
            &self.solid,
            changes,
            &mut self.current,
            slots,
            &mut self.node_exchange,
            T::of(self.rho0),
        );
    }

    /// The deviations of the fluid cells summed in f64, their populations found by `slots`.
    fn deviation_sum<S: Slots>(&self, slots: &S) -> f64 {
        let n = self.grid.cells();
        let mut dev = 0.0;
        for i in 0..Q {
            dev += (0..n)
                .filter(|&c| !self.solid[c])
                .map(|c| self.current[slots.at(i, c)].as_f64())
                .sum::<f64>();
        }
        dev
    }

    /// Values from one direction's run of the lattice to the next's.
    fn stride(&self) -> usize {
        self.current.len() / Q
    }

    /// Where an aligned lattice of this fluid holds its populations.
    fn aligned(&self) -> Aligned {
        Aligned::new(self.grid, self.stride())
    }

    /// Where a swapped lattice of this fluid holds its populations.
    fn swapped_slots(&self) -> Swapped {
        Swapped::new(self.grid, self.stride())
    }

    /// The lattice's populations in the layout of [`FluidSolver::populations`] (population i of
    /// cell c at i * cells + c), converted by `of`.
    fn compact<U>(&self, of: impl Fn(T) -> U) -> Vec<U> {
        let n = self.grid.cells();
        let mut out = Vec::with_capacity(Q * n);
        for run in self.current.chunks_exact(self.stride()) {
            out.extend(run[..n].iter().map(|&v| of(v)));
        }
        out
    }

    /// Overwrites the lattice with `g`, in the layout of [`FluidSolver::populations`], converted
    /// by `of`, if it holds 19 values a cell.
    fn fill_compact<S: Copy>(&mut self, g: &[S], of: impl Fn(S) -> T) -> Result<(), FluidError> {
        let n = self.grid.cells();
        if g.len() != Q * n {
            return Err(FluidError::BadLength {
                what: "populations",
                got: g.len(),
                want: Q * n,
            });
        }
        let stride = self.stride();
        for (run, values) in self.current.chunks_exact_mut(stride).zip(g.chunks_exact(n)) {
            for (d, s) in run.iter_mut().zip(values) {
                *d = of(*s);
            }
        }
        Ok(())
    }

    /// Brings a swapped lattice back to aligned, where the host's reads and writes expect
    /// population i of cell c at i * stride + c (one pass, at read-backs and uploads only).
    fn align(&mut self) {
        self.settle();
        if self.swapped {
            in_place::align(&self.grid, &mut self.current);
            self.swapped = false;
        }
    }

    /// Sets every fluid cell to the equilibrium of the given density and velocity fields.
    pub fn set_equilibrium(
        &mut self,
        density: impl Fn(usize) -> f64,
        velocity: impl Fn(usize) -> [f64; 3],
    ) {
        self.align();
        let n = self.grid.cells();
        let stride = self.stride();
        for c in 0..n {
            if self.solid[c] {
                continue;
            }
            let rho = density(c);
            let u = velocity(c).map(T::of);
            let drho = T::of(rho - self.rho0);
            for i in 0..Q {
                self.current[i * stride + c] = collide::equilibrium(i, drho, T::of(rho), u);
            }
        }
    }

    /// Total mass of the fluid cells, sum over cells of rho_0 + sum_i g_i, accumulated in f64.
    pub fn mass(&mut self) -> f64 {
        self.settle();
        let fluid = self.solid.iter().filter(|s| !**s).count() as f64;
        let dev = if self.swapped {
            self.deviation_sum(&self.swapped_slots())
        } else {
            self.deviation_sum(&self.aligned())
        };
        fluid * self.rho0 + dev
    }
}

impl<T: Real> FluidSolver for CpuFluid<T> {
    fn describe(&self) -> String {
        let lattices = self.streaming.described();
        let stores = if self.uses_streaming_stores() {
            ", non-temporal stores"
        } else {
            ""
        };
        format!(
            "cpu ({}{lattices}, {} threads, {}{stores})",
            T::NAME,
            rayon::current_num_threads(),
            stream_collide::Isa::described()
        )
    }

    fn precision(&self) -> &'static str {
        T::NAME
    }

    fn solid(&self) -> &[bool] {
        &self.solid
    }

    fn device(&self) -> String {
        format!("{} ({} threads)", cpu_model(), rayon::current_num_threads())
    }

    fn grid(&self) -> Grid {
        self.grid
    }

    fn set_links(&mut self, links: &[Link]) -> Result<(), FluidError> {
        self.settle();
        self.links = bounce_back_links::FixedLinks::new(check_fixed_links(
            &self.grid,
            &self.fixed_solid,
            links,
        )?);
        self.forces = vec![[0.0; 4]; links.len()];
        Ok(())
    }

    fn set_moving_boundary(
        &mut self,
        changes: &[NodeChange],
        links: Option<&[Link]>,
    ) -> Result<(), FluidError> {
        // Checked against the mask ahead while a stream-collide in flight may still read the
        // mask itself (the links' check was 13 ms of the 16 x 16 array's step); the populations
        // and the mask are changed once it is done.
        validate_node_changes(
            &self.grid,
            &self.solid_ahead,
            &self.fixed_solid,
            changes,
            &mut self.scratch,
        )?;
        apply_node_changes(&mut self.solid_ahead, changes);
        let checked = match links {
            Some(links) => self
                .checker
                .check(&self.grid, &self.solid_ahead, links, &mut self.moving)
                .map(|()| Some(links.len())),
            None => Ok(None),
        };
        self.settle();
        // Applied now rather than at the start of the step: the populations are the same
        // post-collision state either way. Applied even when the links fail their check, as
        // they were before the check was moved ahead.
        if self.swapped {
            self.update_nodes(changes, &self.swapped_slots());
        } else {
            self.update_nodes(changes, &self.aligned());
        }
        let solid =
            Arc::get_mut(&mut self.solid).expect("no stream-collide holds the mask once settled");
        apply_node_changes(solid, changes);
        self.changes_pending = true;
        if let Some(n) = checked? {
            self.moving_forces.resize(n, [0.0; 4]);
        }
        Ok(())
    }

    fn moving_exchange(
        &mut self,
        forces: &mut Vec<[f64; 3]>,
        nodes: &mut Vec<[f64; 4]>,
    ) -> Result<(), FluidError> {
        // Converted in parallel: on the 16 x 16 array (850,000 link forces) this stage took
        // 1.7-1.9 ms a step serially, 1.3-1.5 in parallel (two threads).
        forces.clear();
        forces.par_extend(
            self.moving_forces
                .par_iter()
                .with_min_len(8192)
                .map(|f| [f[0] as f64, f[1] as f64, f[2] as f64]),
        );
        nodes.clear();
        nodes.extend(self.node_exchange.iter().map(|e| e.map(|v| v as f64)));
        Ok(())
    }

    fn set_body_force(&mut self, force: [f64; 3]) {
        self.body_force = force;
    }

    fn step(&mut self) -> Result<(), FluidError> {
        self.settle();
        if !std::mem::take(&mut self.changes_pending) {
            self.node_exchange.clear();
        }
        if self.swapped {
            self.bounce_back(&self.swapped_slots());
        } else {
            self.bounce_back(&self.aligned());
        }
        let noise = self
            .fluctuations
            .map(|(f, modes)| stream_collide::StepNoise {
                kt: f.kt,
                modes,
                key: step_key(f.seed, self.noise_step),
            });
        let job = StreamCollide {
            grid: self.grid,
            solid: Arc::clone(&self.solid),
            lattices: Lattices {
                current: std::mem::replace(&mut self.current, AlignedBuf::zeroed(0)),
                next: std::mem::replace(&mut self.next, AlignedBuf::zeroed(0)),
            },
            streaming: self.streaming,
            swapped: self.swapped,
            stores: self.stores,
            relaxation: self.relaxation,
            rho0: T::of(self.rho0),
            force: self.body_force.map(T::of),
            noise,
        };
        if self.overlap {
            let send = self.done.0.clone();
            // The one allocation of a warm step: rayon's box for the task
            // (tests/step_allocations.rs).
            rayon::spawn(move || {
                let lattices = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| job.run()));
                // The channel holds one message, and a step waits for the last one before it
                // sends another, so this does not block; the fluid holds the receiver until it
                // has waited.
                let _ = send.send(lattices);
            });
            self.in_flight = true;
        } else {
            self.take_back(job.run());
        }
        if self.streaming == Streaming::InPlace {
            self.swapped = !self.swapped;
        }
        self.noise_step += 1;
        Ok(())
    }

    fn finish(&mut self) -> Result<(), FluidError> {
        self.settle();
        Ok(())
    }

    fn set_overlap(&mut self, overlap: bool) {
        self.overlap = overlap;
    }

    fn overlaps(&self) -> bool {
        self.overlap
    }

    fn host_waits(&self) -> HostWaits {
        self.waits
    }

    fn set_uniform_flow(&mut self, u: [f64; 3]) -> Result<(), FluidError> {
        let rho0 = self.rho0;
        self.set_equilibrium(|_| rho0, |_| u);
        Ok(())
    }

    fn set_fluctuations(
        &mut self,
        fluctuations: Option<Fluctuations>,
        next_step: u64,
    ) -> Result<(), FluidError> {
        self.settle();
        self.fluctuations = match fluctuations {
            None => None,
            Some(f) => {
                let modes = f
                    .check(self.rho0, &self.relaxation)
                    .map_err(FluidError::Fluctuations)?;
                Some((f, modes))
            }
        };
        self.noise_step = next_step;
        Ok(())
    }

    fn link_forces(&mut self, out: &mut Vec<[f64; 3]>) -> Result<(), FluidError> {
        out.clear();
        out.extend(
            self.forces
                .iter()
                .map(|f| [f[0] as f64, f[1] as f64, f[2] as f64]),
        );
        Ok(())
    }

    fn guard_stats(&mut self) -> Result<GuardStats, FluidError> {
        self.align();
        // Without the fields: 32 bytes a cell that the reduction does not need to hold.
        Ok(update_fields::guard_stats(
            &self.grid,
            &self.solid,
            &self.current,
            self.rho0,
            self.body_force,
        ))
    }

    fn fields(&mut self) -> Result<Fields, FluidError> {
        self.align();
        Ok(update_fields::update_fields(
            &self.grid,
            &self.solid,
            &self.current,
            self.rho0,
            self.body_force,
        ))
    }

    fn populations(&mut self) -> Result<Vec<f64>, FluidError> {
        self.align();
        Ok(self.compact(T::as_f64))
    }

    fn set_populations(&mut self, g: &[f64]) -> Result<(), FluidError> {
        self.align();
        self.fill_compact(g, T::of)
    }

    fn stored_populations(&mut self) -> Result<Populations, FluidError> {
        self.align();
        Ok(T::stored(self.compact(|v| v)))
    }

    fn set_stored_populations(&mut self, g: &Populations) -> Result<(), FluidError> {
        self.align();
        match g {
            Populations::F64(v) => self.fill_compact(v, T::of),
            Populations::F32(v) => self.fill_compact(v, |x| T::of(x as f64)),
        }
    }

    fn visit_directions(
        &mut self,
        visit: &mut dyn FnMut(usize, DirectionValues<'_>) -> ControlFlow<()>,
    ) -> Result<(), FluidError> {
        self.align();
        let (n, stride) = (self.grid.cells(), self.stride());
        for (i, run) in self.current.chunks_exact(stride).enumerate() {
            if visit(i, T::direction(&run[..n])).is_break() {
                return Ok(());
            }
        }
        Ok(())
    }

    fn load_directions(
        &mut self,
        fill: &mut dyn FnMut(usize, DirectionSlot<'_>) -> ControlFlow<()>,
    ) -> Result<(), FluidError> {
        self.align();
        let (n, stride) = (self.grid.cells(), self.stride());
        for (i, run) in self.current.chunks_exact_mut(stride).enumerate() {
            if fill(i, T::slot(&mut run[..n])).is_break() {
                return Ok(());
            }
        }
        Ok(())
    }
}

impl<T: Real> Drop for CpuFluid<T> {
    fn drop(&mut self) {
        // A stream-collide in flight holds the lattices: wait for it, so that their memory goes
        // with the fluid (a panic in it is not raised again while dropping).
        if std::mem::take(&mut self.in_flight) {
            let _ = wait_helping(&self.done.1);
        }
    }
}

/// Values from the start of one direction's run of a CPU lattice of `cells` cells to the next's:
/// the cells rounded up to a multiple of 1,024, plus 48. Direction i's run then starts 192 bytes
/// (f32) or 384 bytes (f64) further into a 4 KiB page than direction i - 1's, so the 19 loads
/// and 19 stores of a chunk, each at the same cell of its run, fall in 19 different sets of the
/// L1 and L2 caches. Runs exactly `cells` apart start at the same offset of a page whenever the
/// cells are a multiple of 1,024 (a cube whose edge is a multiple of 16, 256^3 say), and their
/// 38 streams then contend for the same few sets of each cache: BGK at 256^3 ran at 47-48 MLUPS
/// in f64 and 108-114 in f32 on 2 cores, against 62-69 and 134-140 with the runs spaced so
/// (three alternated pairs, AMD EPYC with AVX2; `ciliasim bench`). The padding, at most 1,071
/// values a direction, is never read as a cell and stays zero. A multiple of 16 values keeps
/// every run on a cache line in both precisions.
pub fn direction_stride(cells: usize) -> usize {
    const ROUND: usize = 1024;
    const SHIFT: usize = 48;
    cells
        .div_ceil(ROUND)
        .checked_mul(ROUND)
        .and_then(|c| c.checked_add(SHIFT))
        .expect("a lattice's cell count, which the scene's limits bound, fits usize with room")
}

/// The stride of a lattice `g` of `len` values on `grid` (the CPU backend's are
/// [`direction_stride`] apart, a test's may be the cells themselves), asserted to hold 19 runs
/// of at least the grid's cells.
pub fn stride_of(grid: &Grid, len: usize) -> usize {
    assert!(
        len.is_multiple_of(Q) && len / Q >= grid.cells(),
        "a lattice of 19 runs of at least {} cells, not {len} values",
        grid.cells()
    );
    len / Q
}

/// The processor's model name (Linux /proc/cpuinfo), or the architecture where that is unknown.
fn cpu_model() -> String {
    std::fs::read_to_string("/proc/cpuinfo")
        .ok()
        .and_then(|t| {
            t.lines()
                .find(|l| l.starts_with("model name"))
                .and_then(|l| l.split(':').nth(1))
                .map(|m| m.trim().to_string())
        })
        .unwrap_or_else(|| std::env::consts::ARCH.to_string())
}

/// The rest populations w_i rho_0, for turning deviations back into populations.
pub fn rest_population(i: usize, rho0: f64) -> f64 {
    W[i] * rho0
}

/// A raw pointer that rayon workers may share to write disjoint elements of one buffer.
#[derive(Clone, Copy)]
pub(crate) struct SharedMut<T>(*mut T);

impl<T> SharedMut<T> {
    pub(crate) fn new(p: *mut T) -> Self {
        Self(p)
    }
    /// The pointer; a method, so that closures capture the whole (Sync) wrapper, not the field.
    pub(crate) fn get(&self) -> *mut T {
        self.0
    }
}
// SAFETY: every user writes only elements no other worker touches in the same parallel region.
unsafe impl<T: Send> Send for SharedMut<T> {}
unsafe impl<T: Send> Sync for SharedMut<T> {}

#[cfg(test)]
mod tests {
    use super::*;

    /// The 19 runs of a lattice start in 19 different 64-byte sets of a 4 KiB page (the L1's
    /// sets, and the low bits of the L2's), each on a cache line, in both precisions: for cell
    /// counts that are multiples of 1,024, whose runs `cells` apart would all share one set, and
    /// for others; the padding stays below 1,072 values a run.
    #[test]
    fn the_runs_start_in_different_sets_of_a_page() {
        let counts = [
            1,
            125,
            1024,
            27 * 4096,
            192 * 192 * 192,
            256 * 256 * 256,
            480 * 102 * 480,
        ];
        for cells in counts {
            let stride = direction_stride(cells);
            assert!(
                stride >= cells && stride - cells < 1072,
                "{cells} cells: {stride}"
            );
            for size in [4usize, 8] {
                assert!(
                    (stride * size).is_multiple_of(64),
                    "{cells} cells of {size} bytes"
                );
                let mut sets: Vec<usize> = (0..Q).map(|i| i * stride * size % 4096 / 64).collect();
                sets.sort_unstable();
                sets.dedup();
                assert_eq!(sets.len(), Q, "{cells} cells of {size} bytes: {sets:?}");
            }
        }
    }

    /// A cell count whose stride would not fit a `usize` is refused, not wrapped.
    #[test]
    #[should_panic(expected = "fits usize")]
    fn a_cell_count_at_the_limit_of_usize_is_refused() {
        direction_stride(usize::MAX - 10);
    }
}
