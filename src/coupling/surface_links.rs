//! The lattice links that cross the bodies' surfaces, found triangle by triangle.
//!
//! For each triangle, every lattice node within one cell of it is put on a side of its plane
//! ([`Triangle::outside`]); a link [p, p + c_i] between nodes on opposite sides crosses the plane
//! at q = d(p) / (d(p) - d(p + c_i)), and crosses the triangle if that point's barycentric weights
//! are inside it. The cost is the number of triangles times the nodes near each, never the grid.
//! That full scan ([`triangle_crossings`]) is the definition; the coupling runs the line scan of
//! `line_scan.rs`, which tests only the segments near each triangle with the same predicates
//! (`segment_crossings`) and gives the same crossings in the same order, and falls back to the
//! full scan for thin triangles. Every crossing, entering the body or leaving it, is kept per
//! (start cell, direction) with the smallest q: where triangles share an edge, or a cilium's foot
//! meets the wall, the nearest crossing is the link's. The crossings are merged in triangle order
//! within each of a fixed number of ranges of cells, so the link list is the same on every run of
//! the same geometry, whatever the threads. A crossing that enters a body from a fluid cell
//! becomes a link; one that leaves a body only marks its segment as cut, so that no link
//! interpolates across a surface (its upstream cell is then dropped).

use super::Owner;
use super::geometry::Triangle;
use crate::fluid::links::Layout;
use crate::fluid::prefetch_line;
use crate::lattice::{C, OPPOSITE, Q, velocity};
use glam::DVec3;
use rayon::prelude::*;

/// The smallest q a link is given: a wall closer than this to a fluid node is put at this
/// distance (the interpolated bounce-back stays defined down to q -> 0; the link record needs q > 0).
pub const Q_MIN: f32 = 1e-4;

/// One crossing of a lattice link with a triangle.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Crossing {
    /// Start cell and direction, packed as cell * 32 + direction.
    pub key: u64,
    pub q: f32,
    /// Whether the link enters the body (starts on the fluid side).
    pub entering: bool,
    pub owner: Owner,
}

impl Crossing {
    pub fn cell(&self) -> u32 {
        (self.key >> 5) as u32
    }

    pub fn dir(&self) -> usize {
        (self.key & 31) as usize
    }
}

pub fn key(cell: usize, dir: usize) -> u64 {
    ((cell as u64) << 5) | dir as u64
}

/// The box of lattice nodes around a triangle that a scan visits: its first node (lower corner,
/// integer-valued) and its extent. The inner nodes (all but the outer layer) are the start nodes
/// whose links can reach the triangle: within one cell (the longest |c_i| component) of its
/// bounding box. The outer layer is a halo whose sides are known but whose own links are not
/// followed, so no bounds checks are needed.
pub(super) fn scan_box(t: &Triangle) -> (DVec3, [usize; 3]) {
    let lo = t.p[0].min(t.p[1]).min(t.p[2]);
    let hi = t.p[0].max(t.p[1]).max(t.p[2]);
    let first = (lo - DVec3::splat(1.5)).ceil() - DVec3::ONE;
    let last = (hi + DVec3::splat(0.5)).floor() + DVec3::ONE;
    let dims = [0, 1, 2].map(|a| ((last[a] - first[a]) as i64 + 1).max(0) as usize);
    (first, dims)
}

/// The lattice cells of a segment's two ends, from its start corner along odd direction `i`:
/// `None` for an end beyond a walled face.
#[inline]
pub(super) fn segment_cells(layout: &Layout, corner: [i64; 3], i: usize) -> [Option<usize>; 2] {
    let end = [0, 1, 2].map(|a| corner[a] + C[i][a] as i64);
    [layout.cell_at(corner), layout.cell_at(end)]
}

/// The crossing of the segment from lattice node `corner` (its lower corner, integer-valued) along
/// odd direction `i` with triangle `t`, given the sides of its two ends: both links of the
/// segment, or nothing. `cells` gives the segment's [`segment_cells`], asked for only when it
/// crosses (the line scan keeps them with its segments). The one place the crossing is computed,
/// so that the full scan and the line scan (`line_scan.rs`) give the same crossings bit for bit.
#[inline]
#[allow(clippy::too_many_arguments)]
pub(super) fn segment_crossings(
    cells: impl FnOnce() -> [Option<usize>; 2],
    body: u32,
    t: &Triangle,
    project: &super::geometry::Projector,
    corner: DVec3,
    i: usize,
    (s0, d0): (bool, f64),
    (s1, d1): (bool, f64),
    out: &mut Vec<Crossing>,
) {
    if s0 == s1 {
        return;
    }
    let q = if d0 == d1 { 0.0 } else { d0 / (d0 - d1) };
    let q = q.clamp(0.0, 1.0);
    let c = DVec3::from(velocity(i));
    let p = corner + DVec3::splat(0.5);
    let x = p + c * q;
    let Some(w) = project.weights(x) else {
        return;
    };
    let owner = Owner {
        body,
        nodes: t.nodes,
        weights: w.map(|v| v as f32),
    };
    let [start, end] = cells();
    if let Some(start) = start {
        out.push(Crossing {
            key: key(start, i),
            q: (q as f32).max(Q_MIN),
            entering: s0,
            owner,
        });
    }
    if let Some(start) = end {
        out.push(Crossing {
            key: key(start, OPPOSITE[i]),
            q: ((1.0 - q) as f32).max(Q_MIN),
            entering: s1,
            owner,
        });
    }
}

/// Appends the crossings of every link near triangle `t` of body `body`, visiting every node of
/// its box: the reference the line scan is tested against, and its fallback. `sides` is scratch.
pub fn triangle_crossings(
    layout: &Layout,
    body: u32,
    t: &Triangle,
    sides: &mut Vec<(bool, f64)>,
    out: &mut Vec<Crossing>,
) {
    if t.is_degenerate() {
        return;
    }
    let (first, dims) = scan_box(t);
    if dims.iter().any(|&d| d < 3) {
        return;
    }
    let [ni, nj, nk] = dims;
    sides.clear();
    for c in 0..nk {
        for b in 0..nj {
            for a in 0..ni {
                let p = first + DVec3::new(a as f64, b as f64, c as f64) + DVec3::splat(0.5);
                sides.push(t.side(p));
            }
        }
    }
    let step = index_steps(ni, nj);
    let project = t.projector();
    // A node farther than the longest link (sqrt 2) from the plane crosses it along no link.
    let reach = t.normal.length() * std::f64::consts::SQRT_2;
    for c in 1..nk - 1 {
        for b in 1..nj - 1 {
            for a in 1..ni - 1 {
                let here = a + ni * (b + nj * c);
                let side0 = sides[here];
                if side0.1.abs() > reach {
                    continue;
                }
                let corner = first + DVec3::new(a as f64, b as f64, c as f64);
                // Each segment once, from its end in the odd direction (C lists every direction
                // followed by its opposite); both of its links are recorded.
                for i in (1..Q).step_by(2) {
                    let side1 = sides[here.wrapping_add_signed(step[i])];
                    let cells = || segment_cells(layout, corner.to_array().map(|v| v as i64), i);
                    segment_crossings(cells, body, t, &project, corner, i, side0, side1, out);
                }
            }
        }
    }
    debug_assert!(out.iter().all(|c| c.dir() < Q));
}

/// The change of a cell's index along each lattice velocity in a box whose rows hold `ni` cells
/// and whose layers `nj` rows (away from its faces, where nothing wraps).
pub(super) fn index_steps(ni: usize, nj: usize) -> [isize; Q] {
    std::array::from_fn(|i| {
        C[i][0] as isize + ni as isize * (C[i][1] as isize + nj as isize * C[i][2] as isize)
    })
}

/// The nearest crossing per (cell, direction), indexed per cell, kept in [`TABLE_PARTS`] parts by
/// ranges of cells: each part holds the crossings from its cells in first-seen order, and the
/// table lists them part after part.
///
/// Each cell holds the directions of the crossings kept from it, a bit each, and the position of
/// the last one in its part; each kept crossing holds that of the one kept before it from the same
/// cell, so a cell's crossings are a short list (a cell next to a surface has a few of its 18
/// links cut) that is walked only when the direction's bit is set. The index is as large as the
/// lattice (8 bytes a cell), but it is reached where the crossings are: they come triangle by
/// triangle, so the cells they start from, and those the assembly of the links asks about, are
/// near one another and their entries stay in the caches. A hash index of the crossings (twice
/// their count, the last version of this table) sent every probe to a random slot; on the
/// deposition cell the per-cell index took the inserts from 0.84-0.88 to 0.58-0.77 ms a step and
/// the assembly of the links from 1.05-1.33 to 0.77-1.01 ms (three alternated runs, 2 cores).
///
/// The parts are filled in parallel, each from the crossings of its own cells, which the callers
/// hand over already sorted by part ([`TablePartition::sort`]): inserted one after the other, the
/// 16 x 16 array's crossings took 19-21 ms a step on one thread while the other waited. Their
/// number is fixed, so the table, and the link list made from it, does not depend on the threads.
#[derive(Debug, Default)]
pub struct CrossingTable {
    /// Per cell: the position in its part's `unique` of the last crossing kept from it (or
    /// `NONE`) and the directions of the crossings kept from it, a bit each.
    head: Vec<CellEntry>,
    partition: TablePartition,
    parts: Vec<TablePart>,
}

/// The crossings kept from one range of cells.
#[derive(Debug, Default)]
struct TablePart {
    unique: Vec<Crossing>,
    /// Per kept crossing, its key and the position of the one kept before it from the same cell
    /// (or `NONE`): the lists are walked and the index cleared through these 16 bytes, not
    /// through the 48 of the crossings.
    entries: Vec<Entry>,
}

#[derive(Clone, Copy, Debug)]
struct CellEntry {
    last: u32,
    dirs: u32,
}

const EMPTY_CELL: CellEntry = CellEntry {
    last: NONE,
    dirs: 0,
};

#[derive(Clone, Copy, Debug)]
struct Entry {
    key: u64,
    next: u32,
}

const NONE: u32 = u32::MAX;

/// How many crossings ahead [`TablePart::insert_all`] prefetches the cell's entry.
const PREFETCH_AHEAD: usize = 16;

/// The parts of a [`CrossingTable`]: enough for two threads to share them evenly when the bodies
/// lie unevenly across the lattice, few enough that a small scene pays little to hand them out.
pub const TABLE_PARTS: usize = 16;

/// Which part of a [`CrossingTable`] a cell's crossings belong to: the cells in ranges of
/// 2^`shift`, the least power of two that makes at most [`TABLE_PARTS`] ranges (a shift, where a
/// division by the exact share took a fifth of the time of sorting the crossings by part).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct TablePartition {
    shift: u32,
}

impl TablePartition {
    /// The partition of a lattice of `cells` cells.
    pub fn of(cells: usize) -> Self {
        let mut shift = 0;
        while (cells >> shift) + usize::from(cells & ((1 << shift) - 1) != 0) > TABLE_PARTS {
            shift += 1;
        }
        Self { shift }
    }

    /// The cells of each part (the last may have fewer).
    fn cells(&self) -> usize {
        1 << self.shift
    }

    /// The part of the crossings from `cell`.
    pub fn part(&self, cell: u32) -> usize {
        (cell >> self.shift) as usize
    }

    /// Sorts `crossings` by part, keeping their order within each part, and returns where each
    /// part's run starts (and where the last ends). A list already in part order (a chunk of
    /// triangles mostly lies in one part) is left as it is; any other is sorted into `spare` by
    /// counting, and the two lists are swapped.
    pub fn sort(&self, crossings: &mut Vec<Crossing>, spare: &mut Vec<Crossing>) -> PartBounds {
        let mut starts = [0u32; TABLE_PARTS + 1];
        let mut in_order = true;
        let mut last = 0;
        for c in crossings.iter() {
            let p = self.part(c.cell());
            in_order &= p >= last;
            last = p;
            starts[p + 1] += 1;
        }
        for p in 0..TABLE_PARTS {
            starts[p + 1] += starts[p];
        }
        let bounds = PartBounds(starts);
        if !in_order {
            spare.clear();
            spare.resize(crossings.len(), Crossing::default());
            for c in crossings.iter() {
                let at = &mut starts[self.part(c.cell())];
                spare[*at as usize] = *c;
                *at += 1;
            }
            std::mem::swap(crossings, spare);
        }
        bounds
    }
}

/// Where each part's crossings start in a list that [`TablePartition::sort`] put in order, and
/// where the last part's end.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct PartBounds([u32; TABLE_PARTS + 1]);

impl PartBounds {
    /// Part `p`'s crossings in `sorted`.
    pub fn of<'a>(&self, sorted: &'a [Crossing], p: usize) -> &'a [Crossing] {
        &sorted[self.0[p] as usize..self.0[p + 1] as usize]
    }
}

impl CrossingTable {
    /// Empties the table and fills it for a lattice of `cells` cells (allocating its index on
    /// first use, or when the lattice changes) with the crossings `part(p)` hands over for each
    /// part p, in order: runs sorted by part with the partition [`CrossingTable::partition`] gives
    /// for `cells`. Each part first clears the index entries its last crossings used.
    pub fn fill<'a, I>(&mut self, cells: usize, part: impl Fn(usize) -> I + Sync)
    where
        I: Iterator<Item = &'a [Crossing]>,
    {
        let partition = TablePartition::of(cells);
        if self.head.len() != cells || self.partition != partition {
            self.head = vec![EMPTY_CELL; cells];
            self.partition = partition;
            for t in &mut self.parts {
                t.unique.clear();
                t.entries.clear();
            }
        }
        self.parts.resize_with(TABLE_PARTS, TablePart::default);
        self.head
            .par_chunks_mut(partition.cells())
            .zip(self.parts.par_iter_mut())
            .enumerate()
            .for_each(|(p, (head, t))| {
                let first = p * partition.cells();
                for e in &t.entries {
                    head[(e.key >> 5) as usize - first] = EMPTY_CELL;
                }
                t.unique.clear();
                t.entries.clear();
                for run in part(p) {
                    t.insert_all(head, first, run);
                }
            });
    }

    /// The partition the table is filled with for a lattice of `cells` cells.
    pub fn partition(cells: usize) -> TablePartition {
        TablePartition::of(cells)
    }

    /// Whether any crossing cuts the link (cell, dir). The cell must lie in the lattice.
    pub fn contains(&self, key: u64) -> bool {
        self.head[(key >> 5) as usize].dirs & (1 << (key & 31)) != 0
    }

    /// Asks for the index entry of `cell` ahead of a [`CrossingTable::contains`] of it (nothing
    /// for a cell beyond the lattice).
    #[inline]
    pub fn prefetch(&self, cell: usize) {
        if let Some(e) = self.head.get(cell) {
            prefetch_line(e);
        }
    }

    /// The kept crossings of part `p` (below [`TABLE_PARTS`]), in first-seen order; empty before
    /// the first fill.
    pub fn part(&self, p: usize) -> &[Crossing] {
        self.parts.get(p).map_or(&[], |t| &t.unique[..])
    }
}

impl TablePart {
    /// The position of the crossing kept for `key`, if any; `head` holds the entries of the cells
    /// from `first` on.
    #[inline]
    fn find(&self, head: &[CellEntry], first: usize, key: u64) -> Option<usize> {
        let cell = head[(key >> 5) as usize - first];
        if cell.dirs & (1 << (key & 31)) == 0 {
            return None;
        }
        let mut k = cell.last;
        while k != NONE {
            let at = k as usize;
            let e = self.entries[at];
            if e.key == key {
                return Some(at);
            }
            k = e.next;
        }
        None
    }

    /// Keeps `c` if it is the first crossing of its link or nearer than the one kept. The cell
    /// of `c` must lie in this part's range, whose entries `head` holds from cell `first` on.
    #[inline]
    fn insert(&mut self, head: &mut [CellEntry], first: usize, c: Crossing) {
        match self.find(head, first, c.key) {
            Some(at) => {
                let kept = &mut self.unique[at];
                if c.q < kept.q {
                    *kept = c;
                }
            }
            None => {
                let at = u32::try_from(self.unique.len())
                    .ok()
                    .filter(|&at| at != NONE)
                    .expect("fewer crossings than u32::MAX");
                let entry = &mut head[c.cell() as usize - first];
                self.entries.push(Entry {
                    key: c.key,
                    next: entry.last,
                });
                entry.last = at;
                entry.dirs |= 1 << c.dir();
                self.unique.push(c);
            }
        }
    }

    /// [`TablePart::insert`] of each of `crossings` in order, with the index entry of the
    /// crossing `PREFETCH_AHEAD` on asked for meanwhile (the result is that of the inserts).
    fn insert_all(&mut self, head: &mut [CellEntry], first: usize, crossings: &[Crossing]) {
        for (i, c) in crossings.iter().enumerate() {
            if let Some(ahead) = crossings.get(i + PREFETCH_AHEAD)
                && let Some(entry) = head.get((ahead.cell() as usize).wrapping_sub(first))
            {
                prefetch_line(entry);
            }
            self.insert(head, first, *c);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::super::test_rng::Mix;
    use super::*;

    /// A partition puts every cell of the lattice in one of at most [`TABLE_PARTS`] parts, and
    /// uses them all but a few: from an empty lattice to one of 2^32 cells, the largest a link's
    /// u32 cell can name.
    #[test]
    fn a_partition_spreads_every_lattice_over_at_most_the_parts() {
        for cells in [0usize, 1, 15, 16, 17, 1600, 360_000, 23_500_800, 1 << 32] {
            let p = TablePartition::of(cells);
            let parts = cells.div_ceil(p.cells());
            assert!(parts <= TABLE_PARTS, "{cells} cells in {parts} parts");
            assert!(
                cells < TABLE_PARTS || parts > TABLE_PARTS / 2,
                "{cells}: {parts}"
            );
            if cells > 0 {
                assert_eq!(p.part((cells - 1) as u32), parts - 1);
            }
        }
    }

    /// The table keeps, per key, the nearest crossing (the first of equally near ones), lists the
    /// keys of each part in the order they were first seen, and answers `contains` for exactly
    /// those keys: against a plain scan of 20,000 random crossings over 3,000 keys, handed over
    /// in several runs sorted by part; then again with other crossings on a smaller lattice of the
    /// same partition, so that what the first round left in the index must have been cleared.
    #[test]
    fn the_table_keeps_the_nearest_crossing_per_link_in_first_seen_order() {
        let mut rng = Mix(11);
        let owner = Owner {
            body: 0,
            nodes: [0, 1, 2],
            weights: [0.2, 0.3, 0.5],
        };
        let mut table = CrossingTable::default();
        for cells in [1500.0, 800.0] {
            let all: Vec<Crossing> = (0..20_000)
                .map(|_| Crossing {
                    key: key(
                        (rng.next() * cells) as usize,
                        1 + (rng.next() * 2.0) as usize,
                    ),
                    // Few distinct q, so that ties occur.
                    q: ((rng.next() * 8.0).floor() as f32 + 1.0) / 9.0,
                    entering: rng.next() < 0.5,
                    owner,
                })
                .collect();
            let partition = CrossingTable::partition(1600);
            // Runs as they come, which `sort` sorts into the spare list, and one already in part
            // order, which it leaves as it is.
            let mut runs: Vec<Vec<Crossing>> = all.chunks(3001).map(<[_]>::to_vec).collect();
            runs[1].sort_by_key(|c| partition.part(c.cell()));
            let mut want: Vec<Crossing> = Vec::new();
            for c in runs.concat().iter() {
                match want.iter_mut().find(|w| w.key == c.key) {
                    Some(w) if c.q < w.q => *w = *c,
                    Some(_) => {}
                    None => want.push(*c),
                }
            }
            let mut spare = Vec::new();
            let sorted: Vec<(Vec<Crossing>, PartBounds)> = runs
                .into_iter()
                .map(|mut run| {
                    let bounds = partition.sort(&mut run, &mut spare);
                    (run, bounds)
                })
                .collect();
            table.fill(1600, |p| sorted.iter().map(move |(s, b)| b.of(s, p)));
            for p in 0..TABLE_PARTS {
                let of_part: Vec<Crossing> = want
                    .iter()
                    .filter(|c| partition.part(c.cell()) == p)
                    .copied()
                    .collect();
                assert_eq!(table.part(p), &of_part[..], "part {p}");
            }
            // 13 parts of 128 cells: the crossings fill 12 in the first round, 7 in the second
            // (whose other parts must have been emptied, as checked above).
            let filled = (0..TABLE_PARTS).filter(|&p| !table.part(p).is_empty());
            assert_eq!(filled.count(), if cells > 1000.0 { 12 } else { 7 });
            for cell in 0..1600 {
                for dir in 0..4 {
                    let k = key(cell, dir);
                    assert_eq!(table.contains(k), want.iter().any(|w| w.key == k), "{k}");
                }
            }
        }
    }
}
