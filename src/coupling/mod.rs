//! The two-way coupling between the lattice-spring bodies and the fluid (thesis section 3.3).
//!
//! Each step, [`Coupling::update`] takes every body's closed surface at the start of the step
//! (node positions and velocities at time t) and produces what the fluid backend needs for the
//! step from t to t + 1:
//! - the cells the bodies covered or uncovered since the last step ([`NodeChange`], `cover.rs`),
//!   each with the body velocity at the cell and the surface point that owns it;
//! - the links that cross the surfaces (`surface_links.rs`), with q, the wall velocity
//!   interpolated from the triangle's nodes by barycentric weights, and those weights, kept here
//!   on the host beside the links.
//!
//! After the fluid step, [`Coupling::spread`] hands each link's momentum-exchange force, and the
//! momentum each node change moved, back onto the same nodes with the same weights (the 3-D form
//! of the thesis's eqs. 33-34), as forces held through the solid substeps of that step.
//!
//! Decisions, written down in the README:
//! - The wall velocity and the link geometry are those at the start of the step, t, with the
//!   velocities Verlet synchronises with the positions; the fluid force computed from them acts on
//!   the bodies through the step from t to t + 1, which they then take.
//! - The momentum exchange is the thesis's eq. 32 with the ambient term at rho_0 (see
//!   `fluid::cpu::bounce_back_links`), not the Galilean-invariant form of Wen et al. (2014): the
//!   moving-wall term of Ladd's bounce-back already carries the wall velocity, and with the
//!   node-change momenta charged to the bodies the total momentum of fluid plus bodies is
//!   conserved to the rounding of the link forces (tests/coupling_conservation.rs). Wen's
//!   correction matters for fast bodies crossing many cells, where Mach errors dominate anyway.
//! - A body must not move more than `max_step` (run.max_speed) cells in one step: a faster
//!   surface skips cells and its links lag it by more than the interpolation can mend.
//! - A link's start cell must be fluid and outside every body; where the nearest crossing is a
//!   fixed wall (a cilium's foot on the bottom wall) the fixed link keeps it.
//!
//! Nothing here runs fluid kernels or moves nodes.

mod cover;
mod exchange;
pub mod geometry;
pub mod line_scan;
pub mod surface_links;

/// Random geometry for the coupling's unit tests.
#[cfg(test)]
mod test_rng {
    use glam::DVec3;

    /// A small deterministic generator (splitmix64), so the tests need no dependency.
    pub struct Mix(pub u64);

    impl Mix {
        /// Uniform in [0, 1).
        pub fn next(&mut self) -> f64 {
            self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
            let mut z = self.0;
            z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
            z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
            ((z ^ (z >> 31)) >> 11) as f64 / (1u64 << 53) as f64
        }

        /// Uniform in the cube [-1, 1)^3.
        pub fn unit(&mut self) -> DVec3 {
            DVec3::new(self.next(), self.next(), self.next()) * 2.0 - DVec3::ONE
        }
    }
}

use crate::fluid::links::{Layout, StaticWalls};
use crate::fluid::{COVERED, Grid, Link, NO_UPSTREAM, NodeChange, UNCOVERED, prefetch_line};
use crate::lattice::C;
use cover::{ColumnHit, Covered, cover_body};
use geometry::Triangle;
use glam::DVec3;
use line_scan::{LineScratch, SegmentCache, triangle_crossings_by_lines};
use rayon::prelude::*;
use std::collections::HashMap;
use std::time::{Duration, Instant};
use surface_links::{Crossing, CrossingTable, PartBounds, TABLE_PARTS, index_steps, key};

/// A surface point: the three nodes of the triangle it lies on and its barycentric weights.
#[derive(Clone, Copy, Debug, PartialEq, Default)]
pub struct Owner {
    /// Index of the body in the list handed to [`Coupling::update`].
    pub body: u32,
    pub nodes: [u32; 3],
    pub weights: [f32; 3],
}

/// One body as the coupling sees it at the start of a step.
#[derive(Clone, Copy, Debug)]
pub struct BodySurface<'a> {
    pub positions: &'a [DVec3],
    pub velocities: &'a [DVec3],
    /// A closed surface, every triangle counter-clockwise seen from the fluid.
    pub triangles: &'a [[u32; 3]],
}

/// What can go wrong in the coupling.
#[derive(Debug, thiserror::Error)]
pub enum CouplingError {
    /// A surface point moved more than the allowed fraction of a cell in one step.
    #[error(
        "{body}: node {node} moved {moved:.3} cells in one step, more than run.max_speed = {limit}; \
         lower the driving force or the particle's speed, or refine the lattice"
    )]
    TooFast {
        body: String,
        node: usize,
        moved: f64,
        limit: f64,
    },
    /// A node position is not finite.
    #[error("{body}: node {node} is at a non-finite position")]
    NotFinite { body: String, node: usize },
    /// A body spans a periodic axis.
    #[error(
        "{body} spans {extent:.1} cells along the periodic axis {axis}, whose length is {length}: \
         a body must fit in the box with two cells to spare"
    )]
    TooLarge {
        body: String,
        axis: char,
        extent: f64,
        length: usize,
    },
    /// A triangle refers to a node the body does not have.
    #[error("{body}: triangle {triangle} refers to node {node}, the body has {nodes}")]
    BadTriangle {
        body: String,
        triangle: usize,
        node: u32,
        nodes: usize,
    },
}

/// Counts of the last update, for reports.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct CouplingStats {
    pub covered: usize,
    pub covered_now: usize,
    pub uncovered_now: usize,
    pub links: usize,
    /// Links dropped because a fixed wall was nearer.
    pub shadowed_by_walls: usize,
}

/// Wall-clock time in each part of [`Coupling::update`] since the coupling was built, for
/// reports: the split of the stepper's coupling stage.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct CouplingTimes {
    /// Updates timed (those in which some body moved).
    pub updates: u64,
    /// The nodes' checks (range, motion, extent) and the triangles at the new positions.
    pub checks: Duration,
    /// The covered cells and the node changes.
    pub cover: Duration,
    /// The crossings of every triangle (the line scan), sorted by the table's parts.
    pub line_scan: Duration,
    /// The table of nearest crossings filled.
    pub table: Duration,
    /// The links made from the kept crossings, run by run.
    pub assembly: Duration,
    /// The runs' links and owners joined into the step's lists.
    pub join: Duration,
}

impl CouplingTimes {
    /// The time spent between `earlier` and `self`, two readings of one coupling.
    pub fn since(&self, earlier: &CouplingTimes) -> CouplingTimes {
        CouplingTimes {
            updates: self.updates.saturating_sub(earlier.updates),
            checks: self.checks.saturating_sub(earlier.checks),
            cover: self.cover.saturating_sub(earlier.cover),
            line_scan: self.line_scan.saturating_sub(earlier.line_scan),
            table: self.table.saturating_sub(earlier.table),
            assembly: self.assembly.saturating_sub(earlier.assembly),
            join: self.join.saturating_sub(earlier.join),
        }
    }

    /// The parts added up.
    pub fn total(&self) -> Duration {
        self.checks + self.cover + self.line_scan + self.table + self.assembly + self.join
    }

    /// The parts in milliseconds per step over `steps` steps.
    pub fn report(&self, steps: u64) -> String {
        let per = |d: Duration| d.as_secs_f64() * 1e3 / steps.max(1) as f64;
        format!(
            "coupling per step: checks {:.3} ms, cover {:.3} ms, line scan {:.3} ms, table {:.3} \
             ms, assembly {:.3} ms, join {:.3} ms ({} of {steps} steps moved a body)",
            per(self.checks),
            per(self.cover),
            per(self.line_scan),
            per(self.table),
            per(self.assembly),
            per(self.join),
            self.updates
        )
    }
}

/// Covered cells of the last update, indexed per cell.
#[derive(Debug, Default)]
struct CoverState {
    /// Per cell: 0 when not covered, otherwise 1 + its index in `list` (during an update, with
    /// `NEXT` set, in the list being built).
    slot: Vec<u32>,
    list: Vec<(Covered, bool)>,
    next: Vec<Covered>,
}

const NEXT: u32 = 1 << 31;

/// Per chunk of triangles, kept between steps: its crossings (as found, then in the order of the
/// parts of the crossing table they go to, with a spare list to sort them in), the line scan's
/// scratch and each triangle's segments to test.
#[derive(Debug, Default)]
struct ChunkScratch {
    out: Vec<Crossing>,
    spare: Vec<Crossing>,
    bounds: PartBounds,
    lines: LineScratch,
    segments: Vec<SegmentCache>,
}

/// Bodies of at least this many triangles in all are covered in parallel. Below it one body after
/// the other: a parallel loop costs some tens of microseconds to hand out inside the thread pool
/// and 100-200 us from outside it (library callers, tests), more than small bodies take.
const PARALLEL_MIN_TRIANGLES: usize = 20_000;

/// Whether `cell` is fluid: neither a fixed solid nor covered by a body (`cover` is the cover's
/// per-cell slot, 0 when uncovered).
fn fluid_cell(fixed_solid: &[bool], cover: &[u32], cell: usize) -> bool {
    !fixed_solid[cell] && cover[cell] == 0
}

/// The links (with their owners) made from one run of kept crossings, and the crossings of that
/// run that a fixed wall nearer along the link shadows.
#[derive(Debug, Default)]
struct AssemblyRun {
    links: Vec<Link>,
    owners: Vec<Owner>,
    shadowed: usize,
}

/// Sets `out` to the lists `part` takes from each of `runs`, joined in order. The copies run in
/// parallel, each run into its own stretch of `out`: on the 16 x 16 array, whose 850,000 links
/// and their owners every step joins anew, 6.1-6.3 ms a step serially, 3.9-4.5 in parallel (two
/// threads). `out` keeps its length between steps, so that only the growth of the list is filled
/// before it is overwritten.
fn join_runs<T: Copy + Default + Send + Sync>(
    runs: &[AssemblyRun],
    part: impl Fn(&AssemblyRun) -> &[T] + Sync,
    out: &mut Vec<T>,
) {
    let total = runs.iter().map(|r| part(r).len()).sum();
    out.resize(total, T::default());
    copy_runs(runs, &part, out);
}

/// Copies the lists `part` takes from `runs` one after the other into `out`, which holds exactly
/// them: halves of the runs in parallel, down to [`JOIN_MIN_RUNS`] (no list of pieces to build).
fn copy_runs<T: Copy + Send + Sync>(
    runs: &[AssemblyRun],
    part: &(impl Fn(&AssemblyRun) -> &[T] + Sync),
    out: &mut [T],
) {
    if runs.len() <= JOIN_MIN_RUNS {
        let mut at = 0;
        for r in runs {
            let p = part(r);
            out[at..at + p.len()].copy_from_slice(p);
            at += p.len();
        }
        return;
    }
    let (left, right) = runs.split_at(runs.len() / 2);
    let (to_left, to_right) = out.split_at_mut(left.iter().map(|r| part(r).len()).sum());
    rayon::join(
        || copy_runs(left, part, to_left),
        || copy_runs(right, part, to_right),
    );
}

/// Runs copied by one task of [`copy_runs`]: a run holds the links of 2,048 crossings, about half
/// of which enter a body, so some 8,000 links (250 KiB) a task.
const JOIN_MIN_RUNS: usize = 8;

/// How many triangles ahead the line scan asks for a triangle's segment list, and how many
/// crossings ahead the link assembly asks for the upstream cell's entries. Each list and each
/// upstream entry was a cache miss where it was first read (a fifth of the line scan's samples
/// fell on the first read of a list). On the deposition cell (one thread, three alternated runs,
/// each stage against the cover and the table's fill in the same run, as the machine's speed
/// moved by a third between runs): the line scan 9-13 % faster, the assembly 15-20 %.
const SEGMENTS_AHEAD: usize = 6;
const UPSTREAM_AHEAD: usize = 8;

/// The coupling stage: owns its scratch between steps, so a step allocates nothing once warm.
pub struct Coupling {
    layout: Layout,
    fixed_solid: Vec<bool>,
    /// q of the fixed links into obstacles, by (cell, direction); face walls are at q = 1/2.
    obstacle_q: HashMap<u64, f32>,
    names: Vec<String>,
    /// Nodes of each body, for checking restored owners.
    node_counts: Vec<usize>,
    max_step: f64,
    triangles: Vec<Vec<Triangle>>,
    cover: CoverState,
    /// Per body, the column crossings and covered cells of its last cover.
    body_cover: Vec<(Vec<ColumnHit>, Vec<Covered>)>,
    chunks: Vec<ChunkScratch>,
    /// The chunks of triangles (body, first, end) the crossings are found in. Kept, like all
    /// scratch here.
    work: Vec<(u32, usize, usize)>,
    assembly: Vec<AssemblyRun>,
    /// The runs of crossings (table part, first, end) the links are assembled from. Kept.
    runs: Vec<(usize, usize, usize)>,
    table: CrossingTable,
    links: Vec<Link>,
    link_owners: Vec<Owner>,
    changes: Vec<NodeChange>,
    change_owners: Vec<Owner>,
    last_positions: Vec<Vec<DVec3>>,
    /// The unaveraged node forces of the last step, per body.
    previous: Vec<Vec<DVec3>>,
    links_changed: bool,
    stats: CouplingStats,
    times: CouplingTimes,
}

impl Coupling {
    /// For the lattice of `layout` with its fixed walls and the bodies given as (name for errors,
    /// node count); a node may move at most `max_step` cells per step.
    pub fn new(
        layout: &Layout,
        walls: &StaticWalls,
        bodies: Vec<(String, usize)>,
        max_step: f64,
    ) -> Self {
        let (names, node_counts): (Vec<String>, Vec<usize>) = bodies.into_iter().unzip();
        let obstacle_q = walls
            .links
            .iter()
            .zip(&walls.owner)
            .filter(|(_, o)| o.is_some())
            .map(|(l, _)| (key(l.cell as usize, l.dir as usize), l.q))
            .collect();
        let bodies = names.len();
        Self {
            layout: layout.clone(),
            fixed_solid: walls.solid.clone(),
            obstacle_q,
            names,
            node_counts,
            max_step,
            triangles: vec![Vec::new(); bodies],
            cover: CoverState {
                slot: vec![0; layout.grid.cells()],
                ..CoverState::default()
            },
            body_cover: Vec::new(),
            chunks: Vec::new(),
            work: Vec::new(),
            assembly: Vec::new(),
            runs: Vec::new(),
            table: CrossingTable::default(),
            links: Vec::new(),
            link_owners: Vec::new(),
            changes: Vec::new(),
            change_owners: Vec::new(),
            last_positions: vec![Vec::new(); bodies],
            previous: Vec::new(),
            links_changed: false,
            stats: CouplingStats::default(),
            times: CouplingTimes::default(),
        }
    }

    fn grid(&self) -> Grid {
        self.layout.grid
    }

    /// The node changes of the last update.
    pub fn changes(&self) -> &[NodeChange] {
        &self.changes
    }

    /// The links of the last update, or `None` when no body moved and the last links stand.
    pub fn links(&self) -> Option<&[Link]> {
        self.links_changed.then_some(&self.links[..])
    }

    /// The moving links in effect (those of the last update that rebuilt them) and the surface
    /// point each belongs to.
    pub fn current_links(&self) -> (&[Link], &[Owner]) {
        (&self.links, &self.link_owners)
    }

    pub fn stats(&self) -> CouplingStats {
        self.stats
    }

    /// The time in each part of the updates so far.
    pub fn times(&self) -> CouplingTimes {
        self.times
    }

    /// The cells the bodies cover now (after the last update or restore): solid for the fluid
    /// step that follows, besides the fixed solids.
    pub fn covered_cells(&self) -> usize {
        self.cover.list.len()
    }

    /// Rebuilds the node changes and links for the bodies at the start of a step.
    pub fn update(&mut self, bodies: &[BodySurface]) -> Result<(), CouplingError> {
        assert_eq!(bodies.len(), self.names.len(), "one surface per named body");
        let start = Instant::now();
        self.changes.clear();
        self.change_owners.clear();
        let mut moved = false;
        for (b, body) in bodies.iter().enumerate() {
            moved |= self.check_motion(b, body)?;
        }
        self.links_changed = moved;
        if !moved {
            self.stats.covered_now = 0;
            self.stats.uncovered_now = 0;
            return Ok(());
        }
        for (b, body) in bodies.iter().enumerate() {
            let tris = &mut self.triangles[b];
            tris.clear();
            tris.extend(
                body.triangles
                    .iter()
                    .map(|t| Triangle::new(t.map(|i| body.positions[i as usize]), *t)),
            );
        }
        let covering = Instant::now();
        self.times.checks += covering - start;
        self.update_cover(bodies);
        self.times.cover += covering.elapsed();
        self.update_links(bodies);
        self.times.updates += 1;
        Ok(())
    }

    /// Validates a body's positions and reports whether it moved since the last update.
    fn check_motion(&mut self, b: usize, body: &BodySurface) -> Result<bool, CouplingError> {
        let name = || self.names[b].clone();
        let n = body.positions.len();
        for (t, tri) in body.triangles.iter().enumerate() {
            if let Some(&node) = tri.iter().find(|&&i| i as usize >= n) {
                return Err(CouplingError::BadTriangle {
                    body: name(),
                    triangle: t,
                    node,
                    nodes: n,
                });
            }
        }
        if let Some(node) = body.positions.iter().position(|x| !x.is_finite()) {
            return Err(CouplingError::NotFinite { body: name(), node });
        }
        let last = &self.last_positions[b];
        if last.len() == n {
            let mut moved = false;
            for (node, (x, x0)) in body.positions.iter().zip(last).enumerate() {
                let d = (*x - *x0).length();
                if d > self.max_step {
                    return Err(CouplingError::TooFast {
                        body: name(),
                        node,
                        moved: d,
                        limit: self.max_step,
                    });
                }
                moved |= d > 0.0;
            }
            if !moved {
                return Ok(false);
            }
        }
        let lo = body
            .positions
            .iter()
            .fold(DVec3::INFINITY, |a, x| a.min(*x));
        let hi = body
            .positions
            .iter()
            .fold(DVec3::NEG_INFINITY, |a, x| a.max(*x));
        for a in 0..3 {
            let length = self.layout.size[a];
            if self.layout.periodic[a] && hi[a] - lo[a] > length as f64 - 2.0 {
                return Err(CouplingError::TooLarge {
                    body: name(),
                    axis: ['x', 'y', 'z'][a],
                    extent: hi[a] - lo[a],
                    length,
                });
            }
        }
        self.last_positions[b].clear();
        self.last_positions[b].extend_from_slice(body.positions);
        Ok(true)
    }

    #[inline]
    fn velocity_at(bodies: &[BodySurface], o: &Owner) -> DVec3 {
        let v = bodies[o.body as usize].velocities;
        (0..3)
            .map(|j| v[o.nodes[j] as usize] * o.weights[j] as f64)
            .sum()
    }

    fn update_cover(&mut self, bodies: &[BodySurface]) {
        // The bodies are covered in parallel on large scenes, each into its own scratch, and
        // joined in body order: the list a single pass over the bodies would make.
        if self.body_cover.len() < self.triangles.len() {
            self.body_cover
                .resize_with(self.triangles.len(), Default::default);
        }
        let triangles: usize = self.triangles.iter().map(Vec::len).sum();
        let (layout, fixed_solid) = (&self.layout, &self.fixed_solid);
        self.body_cover
            .par_iter_mut()
            .zip(self.triangles.par_iter())
            .enumerate()
            .with_min_len(if triangles >= PARALLEL_MIN_TRIANGLES {
                1
            } else {
                usize::MAX
            })
            .for_each(|(b, ((hits, covered), tris))| {
                covered.clear();
                cover_body(layout, fixed_solid, b as u32, tris, hits, covered);
            });
        let cs = &mut self.cover;
        cs.next.clear();
        for (_, covered) in &self.body_cover[..self.triangles.len()] {
            cs.next.extend_from_slice(covered);
        }
        // New coverings, and the cells still covered; a cell two bodies cover belongs to the
        // first.
        let mut kept = 0;
        for j in 0..cs.next.len() {
            let e = cs.next[j];
            let s = cs.slot[e.cell as usize];
            if s & NEXT != 0 {
                continue;
            }
            if s == 0 {
                self.changes.push(NodeChange {
                    cell: e.cell,
                    kind: COVERED,
                    pad: [0; 2],
                    velocity: [0.0; 4],
                });
                self.change_owners.push(e.owner);
            } else {
                cs.list[s as usize - 1].1 = true;
            }
            cs.next[kept] = e;
            cs.slot[e.cell as usize] = NEXT | (kept as u32 + 1);
            kept += 1;
        }
        cs.next.truncate(kept);
        for (e, still) in &cs.list {
            if !still {
                let u = Self::velocity_at(bodies, &e.owner);
                self.changes.push(NodeChange {
                    cell: e.cell,
                    kind: UNCOVERED,
                    pad: [0; 2],
                    velocity: [u.x as f32, u.y as f32, u.z as f32, 0.0],
                });
                self.change_owners.push(e.owner);
                cs.slot[e.cell as usize] = 0;
            }
        }
        cs.list.clear();
        for e in &cs.next {
            cs.slot[e.cell as usize] &= !NEXT;
            cs.list.push((*e, false));
        }
        self.stats.covered = cs.list.len();
        self.stats.covered_now = self.changes.iter().filter(|c| c.kind == COVERED).count();
        self.stats.uncovered_now = self.changes.len() - self.stats.covered_now;
    }

    fn is_fluid(&self, cell: usize) -> bool {
        fluid_cell(&self.fixed_solid, &self.cover.slot, cell)
    }

    /// The crossings of every triangle, found line by line (`line_scan.rs`) in parallel over
    /// fixed chunks of triangles, sorted by the table's parts, and merged in triangle order into
    /// the table of nearest crossings, its parts in parallel.
    fn update_links(&mut self, bodies: &[BodySurface]) {
        const CHUNK: usize = 256;
        let start = Instant::now();
        self.work.clear();
        for (b, tris) in self.triangles.iter().enumerate() {
            for from in (0..tris.len()).step_by(CHUNK) {
                let to = (from + CHUNK).min(tris.len());
                self.work.push((b as u32, from, to));
            }
        }
        let parts = self.work.len();
        if self.chunks.len() < parts {
            self.chunks.resize_with(parts, Default::default);
        }
        let (layout, triangles) = (&self.layout, &self.triangles);
        let cells = layout.grid.cells();
        let partition = CrossingTable::partition(cells);
        self.chunks[..parts]
            .par_iter_mut()
            .zip(self.work.par_iter())
            .for_each(|(scratch, &(body, from, to))| {
                scratch.out.clear();
                // A list found for another triangle is still a valid one (see
                // `triangle_crossings_by_lines`), so a chunk that changes keeps its lists.
                scratch.segments.resize_with(to - from, Default::default);
                for k in 0..to - from {
                    if let Some(ahead) = scratch.segments.get(k + SEGMENTS_AHEAD) {
                        ahead.prefetch();
                    }
                    let t = &triangles[body as usize][from + k];
                    let segments = &mut scratch.segments[k];
                    triangle_crossings_by_lines(
                        layout,
                        body,
                        t,
                        segments,
                        &mut scratch.lines,
                        &mut scratch.out,
                    );
                }
                scratch.bounds = partition.sort(&mut scratch.out, &mut scratch.spare);
            });
        let filling = Instant::now();
        self.times.line_scan += filling - start;
        let chunks = &self.chunks[..parts];
        self.table.fill(cells, |p| {
            chunks.iter().map(move |c| c.bounds.of(&c.out, p))
        });
        self.times.table += filling.elapsed();
        self.assemble_links(bodies);
    }

    /// Turns the kept crossings into the step's links, in the table's order: in parallel over
    /// fixed runs of crossings (within each part of the table), each into its own scratch, which
    /// are then joined in order, so the list is the one a single pass would make.
    fn assemble_links(&mut self, bodies: &[BodySurface]) {
        const RUN: usize = 2048;
        let start = Instant::now();
        self.runs.clear();
        for p in 0..TABLE_PARTS {
            let n = self.table.part(p).len();
            self.runs.extend(
                (0..n)
                    .step_by(RUN)
                    .map(|from| (p, from, (from + RUN).min(n))),
            );
        }
        let parts = self.runs.len();
        if self.assembly.len() < parts {
            self.assembly.resize_with(parts, Default::default);
        }
        let grid = self.layout.grid;
        let (fixed_solid, cover, table) = (&self.fixed_solid, &self.cover.slot, &self.table);
        let obstacle_q = &self.obstacle_q;
        let is_fluid = |cell: usize| fluid_cell(fixed_solid, cover, cell);
        let step = index_steps(grid.nx, grid.ny);
        self.assembly[..parts]
            .par_iter_mut()
            .zip(self.runs.par_iter())
            .with_min_len(2)
            .for_each(|(run, &(p, from, to))| {
                let crossings = &table.part(p)[from..to];
                run.links.clear();
                run.owners.clear();
                run.shadowed = 0;
                for (j, c) in crossings.iter().enumerate() {
                    // The upstream cell's entries of a crossing further on, which the table's
                    // `contains` and the cover are asked about below: its index step back
                    // (where it wraps, a wrong cell is asked for, which costs only the fetch).
                    if let Some(a) = crossings.get(j + UPSTREAM_AHEAD).filter(|a| a.entering) {
                        let up = (a.cell() as usize).wrapping_sub(step[a.dir()] as usize);
                        table.prefetch(up);
                        if let Some(s) = cover.get(up) {
                            prefetch_line(s);
                        }
                    }
                    let cell = c.cell() as usize;
                    if !c.entering || !is_fluid(cell) {
                        continue;
                    }
                    let i = c.dir();
                    let [target, up] = grid.neighbours(cell, C[i]);
                    if fixed_solid[target] {
                        let wall = obstacle_q.get(&c.key).copied().unwrap_or(0.5);
                        if wall <= c.q {
                            run.shadowed += 1;
                            continue;
                        }
                    }
                    let upstream = if is_fluid(up) && !table.contains(key(up, i)) {
                        up as u32
                    } else {
                        NO_UPSTREAM
                    };
                    let u = Self::velocity_at(bodies, &c.owner);
                    run.links.push(Link {
                        cell: cell as u32,
                        dir: i as u32,
                        upstream,
                        target: target as u32,
                        wall_velocity: [u.x as f32, u.y as f32, u.z as f32],
                        q: c.q,
                    });
                    run.owners.push(c.owner);
                }
            });
        let joining = Instant::now();
        self.times.assembly += joining - start;
        let runs = &self.assembly[..parts];
        self.stats.shadowed_by_walls = runs.iter().map(|r| r.shadowed).sum();
        join_runs(runs, |r| &r.links, &mut self.links);
        join_runs(runs, |r| &r.owners, &mut self.link_owners);
        self.stats.links = self.links.len();
        self.times.join += joining.elapsed();
    }

    /// Fluid cells whose neighbour along some direction is covered by a body but that have no
    /// link along it: each would pull a stale population out of the body. Empty when the covered
    /// cells and the links agree, as they must (tests/coupling_geometry.rs); for diagnosis.
    pub fn missing_links(&self) -> Vec<(usize, usize)> {
        let grid = self.grid();
        let linked: std::collections::HashSet<(u32, u32)> =
            self.links.iter().map(|l| (l.cell, l.dir)).collect();
        let mut missing = Vec::new();
        for (e, _) in &self.cover.list {
            for (i, ci) in C.iter().enumerate().skip(1) {
                let x = grid.offset(e.cell as usize, [-ci[0], -ci[1], -ci[2]]);
                if self.is_fluid(x) && !linked.contains(&(x as u32, i as u32)) {
                    missing.push((x, i));
                }
            }
        }
        missing
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The parallel join gives the runs' lists one after the other, as extending a list run by
    /// run does: over enough runs to split several times, of uneven lengths, some empty, into a
    /// list that first is longer than the result (it must shrink) and then shorter (it must grow).
    #[test]
    fn joined_runs_are_the_runs_in_order() {
        let runs: Vec<AssemblyRun> = (0..37u32)
            .map(|r| AssemblyRun {
                owners: (0..(r * 7919) % 23)
                    .map(|k| Owner {
                        body: r,
                        nodes: [k, 0, 0],
                        weights: [0.0; 3],
                    })
                    .collect(),
                ..AssemblyRun::default()
            })
            .collect();
        let want: Vec<Owner> = runs.iter().flat_map(|r| r.owners.clone()).collect();
        assert!(runs.iter().any(|r| r.owners.is_empty()) && want.len() > 100);
        for start in [want.len() + 50, 3] {
            let mut out = vec![Owner::default(); start];
            join_runs(&runs, |r| &r.owners, &mut out);
            assert_eq!(out, want, "joined into a list of {start}");
        }
    }
}
