//! The lattice links that cross the bodies' surfaces, found triangle by triangle.
//!
//! For each triangle, every lattice node within one cell of it is put on a side of its plane
//! ([`Triangle::outside`]); a link [p, p + c_i] between nodes on opposite sides crosses the plane
//! at q = d(p) / (d(p) - d(p + c_i)), and crosses the triangle if that point's barycentric weights
//! are inside it. The cost is the number of triangles times the nodes near each, never the grid.
//! Every crossing, entering the body or leaving it, is kept per (start cell, direction) with the
//! smallest q: where triangles share an edge, or a cilium's foot meets the wall, the nearest
//! crossing is the link's. The crossings are merged in triangle order, so the link list is the
//! same on every run of the same geometry. A crossing that enters a body from a fluid cell becomes
//! a link; one that leaves a body only marks its segment as cut, so that no link interpolates
//! across a surface (its upstream cell is then dropped).

use super::Owner;
use super::geometry::Triangle;
use crate::fluid::links::Layout;
use crate::lattice::{C, OPPOSITE, Q};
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
/// whose links can reach the triangle grown by `margin` on every side: within one cell (the
/// longest |c_i| component) of that grown box. The outer layer is a halo whose sides are known
/// but whose own links are not followed, so no bounds checks are needed.
fn scan_box(t: &Triangle, margin: f64) -> (DVec3, [usize; 3]) {
    let lo = t.p[0].min(t.p[1]).min(t.p[2]) - DVec3::splat(margin);
    let hi = t.p[0].max(t.p[1]).max(t.p[2]) + DVec3::splat(margin);
    let first = (lo - DVec3::splat(1.5)).ceil() - DVec3::ONE;
    let last = (hi + DVec3::splat(0.5)).floor() + DVec3::ONE;
    let dims = [0, 1, 2].map(|a| ((last[a] - first[a]) as i64 + 1).max(0) as usize);
    (first, dims)
}

/// The crossing of the segment from lattice node `corner` (its lower corner, integer-valued) along
/// odd direction `i` with triangle `t`, given the sides of its two ends: both links of the
/// segment, or nothing. The one place the crossing is computed, so that the full scan and the scan
/// of cached candidates give the same crossings bit for bit.
#[inline]
#[allow(clippy::too_many_arguments)]
fn segment_crossings(
    layout: &Layout,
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
    let ci = C[i];
    let c = DVec3::new(ci[0] as f64, ci[1] as f64, ci[2] as f64);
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
    let cell_of = |corner: DVec3| layout.cell_at(corner.to_array().map(|v| v as i64));
    if let Some(start) = cell_of(corner) {
        out.push(Crossing {
            key: key(start, i),
            q: (q as f32).max(Q_MIN),
            entering: s0,
            owner,
        });
    }
    if let Some(start) = cell_of(corner + c) {
        out.push(Crossing {
            key: key(start, OPPOSITE[i]),
            q: ((1.0 - q) as f32).max(Q_MIN),
            entering: s1,
            owner,
        });
    }
}

/// Appends the crossings of every link near triangle `t` of body `body`. `sides` is scratch.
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
    let (first, dims) = scan_box(t, 0.0);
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
                    segment_crossings(layout, body, t, &project, corner, i, side0, side1, out);
                }
            }
        }
    }
    debug_assert!(out.iter().all(|c| c.dir() < Q));
}

/// A lattice segment that may cross a triangle: its start node (lower corner, integer-valued) and
/// its odd direction.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Candidate {
    pub corner: [i32; 3],
    pub dir: u8,
}

/// Appends to `out`, in the order [`triangle_crossings`] visits them, every segment that can cross
/// any triangle whose corners lie within `margin` of those of `t`: such a triangle lies within
/// `margin` of `t` (each of its points is the same convex combination of corners moved by at
/// most `margin`), so a segment it crosses comes within `margin` of `t`'s plane and of `t`'s
/// bounding box. Those two necessary conditions select the candidates. `None` for a degenerate
/// triangle, whose plane says nothing: it must be scanned in full.
pub fn triangle_candidates(t: &Triangle, margin: f64, out: &mut Vec<Candidate>) -> Option<()> {
    if t.is_degenerate() {
        return None;
    }
    let (first, dims) = scan_box(t, margin);
    let lo = t.p[0].min(t.p[1]).min(t.p[2]) - DVec3::splat(margin);
    let hi = t.p[0].max(t.p[1]).max(t.p[2]) + DVec3::splat(margin);
    let n = t.normal.length();
    // The plane values are |normal| times distances; a relative 1e-9 covers their rounding.
    let band = n * margin + 1e-9 * n * (1.0 + t.p[0].length());
    for c in 1..dims[2].saturating_sub(1) {
        for b in 1..dims[1].saturating_sub(1) {
            for a in 1..dims[0].saturating_sub(1) {
                let corner = first + DVec3::new(a as f64, b as f64, c as f64);
                let p = corner + DVec3::splat(0.5);
                let d0 = t.plane_value(p);
                for i in (1..Q).step_by(2) {
                    let ci = C[i];
                    let e = p + DVec3::new(ci[0] as f64, ci[1] as f64, ci[2] as f64);
                    let d1 = t.plane_value(e);
                    let near_plane = (d0 <= band && d1 >= -band)
                        || (d0 >= -band && d1 <= band)
                        || d0.abs() <= band
                        || d1.abs() <= band;
                    let in_box = (0..3).all(|k| p[k].min(e[k]) <= hi[k] && p[k].max(e[k]) >= lo[k]);
                    if near_plane && in_box {
                        out.push(Candidate {
                            corner: corner.to_array().map(|v| v as i32),
                            dir: i as u8,
                        });
                    }
                }
            }
        }
    }
    Some(())
}

/// Appends the crossings of triangle `t` among `candidates` (from [`triangle_candidates`] for a
/// triangle whose corners have since moved by at most its margin): exactly what
/// [`triangle_crossings`] finds, in the same order.
pub fn candidate_crossings(
    layout: &Layout,
    body: u32,
    t: &Triangle,
    candidates: &[Candidate],
    out: &mut Vec<Crossing>,
) {
    if t.is_degenerate() {
        return;
    }
    let project = t.projector();
    let reach = t.normal.length() * std::f64::consts::SQRT_2;
    // The start nodes the full scan follows: the inner nodes of its box.
    let (first, dims) = scan_box(t, 0.0);
    let inner_lo = first + DVec3::ONE;
    let inner_hi =
        first + DVec3::new(dims[0] as f64, dims[1] as f64, dims[2] as f64) - DVec3::splat(2.0);
    for cand in candidates {
        let corner = DVec3::from_array(cand.corner.map(|v| v as f64));
        if corner.cmplt(inner_lo).any() || corner.cmpgt(inner_hi).any() {
            continue;
        }
        let p = corner + DVec3::splat(0.5);
        let side0 = t.side(p);
        if side0.1.abs() > reach {
            continue;
        }
        let i = cand.dir as usize;
        let ci = C[i];
        let side1 = t.side(p + DVec3::new(ci[0] as f64, ci[1] as f64, ci[2] as f64));
        segment_crossings(layout, body, t, &project, corner, i, side0, side1, out);
    }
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
    /// crossing [`PREFETCH_AHEAD`] on asked for meanwhile (the result is that of the inserts).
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
    use super::*;

    /// A small deterministic generator (splitmix64), so the test needs no dependency.
    struct Mix(u64);
    impl Mix {
        fn next(&mut self) -> f64 {
            self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
            let mut z = self.0;
            z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
            z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
            ((z ^ (z >> 31)) >> 11) as f64 / (1u64 << 53) as f64
        }
        fn unit(&mut self) -> DVec3 {
            DVec3::new(self.next(), self.next(), self.next()) * 2.0 - DVec3::ONE
        }
    }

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

    /// The candidates found for a triangle give exactly the crossings of a full scan, in the same
    /// order, for the triangle moved by anything up to the margin: on 2,000 random triangles of
    /// the size of a surface element (edges 0.5 to 2 cells), some on lattice planes and through
    /// lattice nodes (where the symbolic perturbation decides), each corner moved by up to the
    /// margin in a random direction. A candidate set that missed one crossing would fail here.
    #[test]
    fn cached_candidates_give_the_full_scan_exactly_within_the_margin() {
        let layout = Layout::new([16, 16, 16], [true; 3], [[[0.0; 3]; 2]; 3]);
        let mut rng = Mix(7);
        let (mut sides, mut full, mut cached, mut cands) =
            (Vec::new(), Vec::new(), Vec::new(), Vec::new());
        let margin = 0.25;
        let mut crossings = 0;
        for k in 0..2000 {
            let centre = DVec3::splat(8.0) + rng.unit() * 3.0;
            let size = 0.5 + 1.5 * rng.next();
            let mut p = [0, 1, 2].map(|_| centre + rng.unit() * size);
            if k % 4 == 0 {
                // On a lattice plane (z = const through node centres) with a corner on a node.
                for c in &mut p {
                    c.z = 8.5;
                }
                p[0] = p[0].floor() + DVec3::splat(0.5);
            }
            let t0 = Triangle::new(p, [0, 1, 2]);
            cands.clear();
            if triangle_candidates(&t0, margin, &mut cands).is_none() {
                continue;
            }
            for _ in 0..4 {
                let moved = p.map(|c| {
                    let d = rng.unit();
                    c + d.normalize_or_zero() * margin * rng.next()
                });
                let t = Triangle::new(moved, [0, 1, 2]);
                full.clear();
                cached.clear();
                triangle_crossings(&layout, 0, &t, &mut sides, &mut full);
                candidate_crossings(&layout, 0, &t, &cands, &mut cached);
                assert_eq!(full, cached, "triangle {k}: {p:?} moved to {moved:?}");
                crossings += full.len();
            }
        }
        assert!(crossings > 10_000, "the test saw {crossings} crossings");
    }
}
