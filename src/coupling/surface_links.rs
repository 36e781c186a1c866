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
//! meets the wall, the nearest crossing is the link's. The crossings are merged in triangle order,
//! so the link list is the same on every run of the same geometry. A crossing that enters a body
//! from a fluid cell becomes a link; one that leaves a body only marks its segment as cut, so that
//! no link interpolates across a surface (its upstream cell is then dropped).

use super::Owner;
use super::geometry::Triangle;
use crate::fluid::links::Layout;
use crate::lattice::{C, OPPOSITE, Q, velocity};
use glam::DVec3;

/// The smallest q a link is given: a wall closer than this to a fluid node is put at this
/// distance (the interpolated bounce-back stays defined down to q -> 0; the link record needs q > 0).
pub const Q_MIN: f32 = 1e-4;

/// One crossing of a lattice link with a triangle.
#[derive(Clone, Copy, Debug, PartialEq)]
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
    let step: [isize; Q] = std::array::from_fn(|i| {
        C[i][0] as isize + ni as isize * (C[i][1] as isize + nj as isize * C[i][2] as isize)
    });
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

/// The nearest crossing per (cell, direction), in first-seen order, with a hash index.
///
/// The index is an open-addressing table whose slot holds the key beside the position of its
/// crossing, so that a probe touches one cache line; on the 16 x 16 array (2 million crossings a
/// step, a 64 MiB index) the inserts were the costliest serial part of the coupling, each a cache
/// miss, and [`CrossingTable::insert_all`] asks for the home slot of the crossing a few ahead so
/// that those misses overlap.
#[derive(Debug, Default)]
pub struct CrossingTable {
    slots: Vec<Slot>,
    unique: Vec<Crossing>,
}

#[derive(Clone, Copy, Debug)]
struct Slot {
    key: u64,
    index: u32,
}

const EMPTY: Slot = Slot {
    key: u64::MAX,
    index: 0,
};

/// How many crossings ahead [`CrossingTable::insert_all`] prefetches the home slot.
const PREFETCH_AHEAD: usize = 16;

impl CrossingTable {
    /// Empties the table for `expected` crossings, keeping its storage when it is large enough.
    pub fn reset(&mut self, expected: usize) {
        self.unique.clear();
        let want = (2 * expected.max(16)).next_power_of_two();
        if self.slots.len() < want {
            self.slots = vec![EMPTY; want];
        } else {
            self.slots.fill(EMPTY);
        }
    }

    /// The first slot probed for `key`.
    #[inline]
    fn home(&self, key: u64) -> usize {
        // Fibonacci hashing of the packed (cell, direction).
        (key.wrapping_mul(0x9E37_79B9_7F4A_7C15) >> 20) as usize & (self.slots.len() - 1)
    }

    fn slot_of(&self, key: u64) -> (usize, bool) {
        let mask = self.slots.len() - 1;
        let mut s = self.home(key);
        loop {
            match self.slots[s].key {
                k if k == EMPTY.key => return (s, false),
                k if k == key => return (s, true),
                _ => s = (s + 1) & mask,
            }
        }
    }

    /// Keeps `c` if it is the first crossing of its link or nearer than the one kept.
    pub fn insert(&mut self, c: Crossing) {
        if 2 * (self.unique.len() + 1) > self.slots.len() {
            self.grow();
        }
        let (s, found) = self.slot_of(c.key);
        if found {
            let kept = &mut self.unique[self.slots[s].index as usize];
            if c.q < kept.q {
                *kept = c;
            }
        } else {
            self.slots[s] = Slot {
                key: c.key,
                index: self.unique.len() as u32,
            };
            self.unique.push(c);
        }
    }

    /// [`CrossingTable::insert`] of each of `crossings` in order, with the home slot of the
    /// crossing `PREFETCH_AHEAD` on asked for meanwhile (the result is that of the inserts).
    pub fn insert_all(&mut self, crossings: &[Crossing]) {
        for (i, c) in crossings.iter().enumerate() {
            if let Some(ahead) = crossings.get(i + PREFETCH_AHEAD)
                && !self.slots.is_empty()
            {
                prefetch(&self.slots[self.home(ahead.key)]);
            }
            self.insert(*c);
        }
    }

    fn grow(&mut self) {
        let want = (self.slots.len() * 2).max(32);
        self.slots = vec![EMPTY; want];
        for (i, c) in self.unique.iter().enumerate() {
            let (s, _) = self.slot_of(c.key);
            self.slots[s] = Slot {
                key: c.key,
                index: i as u32,
            };
        }
    }

    /// Whether any crossing cuts the link (cell, dir).
    pub fn contains(&self, key: u64) -> bool {
        !self.slots.is_empty() && self.slot_of(key).1
    }

    /// The kept crossings in first-seen order.
    pub fn crossings(&self) -> &[Crossing] {
        &self.unique
    }
}

/// Asks for the cache line of `slot` ahead of its use; a hint with no effect on any value.
#[inline(always)]
fn prefetch(slot: &Slot) {
    #[cfg(target_arch = "x86_64")]
    // SAFETY: a prefetch reads nothing into the program and never faults.
    unsafe {
        std::arch::x86_64::_mm_prefetch::<{ std::arch::x86_64::_MM_HINT_T0 }>(
            slot as *const Slot as *const i8,
        );
    }
    #[cfg(not(target_arch = "x86_64"))]
    let _ = slot;
}

#[cfg(test)]
mod tests {
    use super::super::test_rng::Mix;
    use super::*;

    /// The table keeps, per key, the nearest crossing (the first of equally near ones), lists the
    /// keys in the order they were first seen, and answers `contains` for exactly those keys:
    /// against a plain scan of 20,000 random crossings over 3,000 keys, inserted through
    /// `insert_all` into a table reset too small, so that it grows on the way.
    #[test]
    fn the_table_keeps_the_nearest_crossing_per_link_in_first_seen_order() {
        let mut rng = Mix(11);
        let owner = Owner {
            body: 0,
            nodes: [0, 1, 2],
            weights: [0.2, 0.3, 0.5],
        };
        let all: Vec<Crossing> = (0..20_000)
            .map(|_| Crossing {
                key: key(
                    (rng.next() * 1500.0) as usize,
                    1 + (rng.next() * 2.0) as usize,
                ),
                // Few distinct q, so that ties occur.
                q: ((rng.next() * 8.0).floor() as f32 + 1.0) / 9.0,
                entering: rng.next() < 0.5,
                owner,
            })
            .collect();
        let mut want: Vec<Crossing> = Vec::new();
        for c in &all {
            match want.iter_mut().find(|w| w.key == c.key) {
                Some(w) if c.q < w.q => *w = *c,
                Some(_) => {}
                None => want.push(*c),
            }
        }
        let mut table = CrossingTable::default();
        table.reset(10);
        table.insert_all(&all);
        assert_eq!(table.crossings(), &want[..]);
        for cell in 0..1600 {
            for dir in 0..4 {
                let k = key(cell, dir);
                assert_eq!(table.contains(k), want.iter().any(|w| w.key == k), "{k}");
            }
        }
    }
}
