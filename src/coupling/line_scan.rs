//! The crossings of one triangle found line by line, at a cost proportional to its area.
//!
//! [`triangle_crossings`] visits every lattice node of the triangle's bounding box and follows
//! its nine segments: for a surface element of about one cell, some thirty segments for each one
//! that crosses. Here, for each of the nine segment directions c, only the lattice lines along c
//! whose shadow (their projection along c) falls on the triangle's shadow are visited, and on
//! each line only the segments that come near the triangle's plane. Those segments are a superset,
//! by a margin far above rounding, of every segment the full scan finds crossing the triangle;
//! each is then tested with the full scan's own predicates in the same arithmetic
//! (`segment_crossings`), in the full scan's order, so the two give the same list bit for bit
//! (tested below on random triangles). The segments are kept with the triangle and only tested
//! again while its corners stay within a slack of where they were found, which bodies that move
//! a few thousandths of a cell a step do for tens of steps. A triangle too thin for the margin
//! argument is handed to the full scan. This file decides which segments to test, nothing else.

use super::geometry::{Triangle, ceil_int, floor_int};
use super::surface_links::{
    Crossing, scan_box, segment_cells, segment_crossings, triangle_crossings,
};
use crate::fluid::links::Layout;
use crate::lattice::{C, Q, velocity};
use glam::DVec3;

/// Scratch of [`triangle_crossings_by_lines`] for the full scan it hands thin triangles to,
/// kept between calls so that a step allocates nothing once warm.
#[derive(Debug, Default)]
pub struct LineScratch {
    sides: Vec<(bool, f64)>,
}

/// A triangle whose smallest altitude is below this fraction of its longest edge goes to the full
/// scan. Above it, the rounding of its barycentric weights stays below 1e-11 (relative error
/// 1e-16 times the ratio of edge to altitude), far inside the margin argued below.
const MIN_ALTITUDE: f64 = 1e-4;

/// The lattice lines along one odd direction c, in corner coordinates (a node's centre is its
/// corner + 1/2). A line is named by two integers (u, v) and its corners by an integer t:
/// `k[m] = t`, `k[v_axis] = v`, `k[r] = r_u u + r_t t`, and the segment from corner t along c
/// ends at corner `t + step`. The map `y -> (mu . y, y[v_axis])` sends every point of a line to
/// its (u, v) (for node centres, plus the image of the half-cell offset).
struct Lines {
    m: usize,
    v_axis: usize,
    r: usize,
    r_u: i64,
    r_t: i64,
    step: i64,
    mu: [f64; 3],
}

impl Lines {
    /// The lines along `c`, which has one or two non-zero components (a moving D3Q19 direction):
    /// along an axis a, t counts `k[a]` and (u, v) are the next two axes; along a diagonal of
    /// axes a < b, t counts `k[b]`, v is the third axis and `u = c_a k[a] - c_b k[b]`.
    const fn along(c: [i32; 3]) -> Self {
        let c = [c[0] as i64, c[1] as i64, c[2] as i64];
        let a = if c[0] != 0 {
            0
        } else if c[1] != 0 {
            1
        } else {
            2
        };
        let b = if a < 2 && c[a + 1] != 0 {
            a + 1
        } else if a == 0 && c[2] != 0 {
            2
        } else {
            3
        };
        assert!(
            c[0] == 0 || c[1] == 0 || c[2] == 0,
            "a moving D3Q19 direction"
        );
        if b == 3 {
            let (r, v_axis) = ((a + 1) % 3, (a + 2) % 3);
            let mut mu = [0.0; 3];
            mu[r] = 1.0;
            return Self {
                m: a,
                v_axis,
                r,
                r_u: 1,
                r_t: 0,
                step: c[a],
                mu,
            };
        }
        let mut mu = [0.0; 3];
        mu[a] = c[a] as f64;
        mu[b] = -c[b] as f64;
        Self {
            m: b,
            v_axis: 3 - a - b,
            r: a,
            r_u: c[a],
            r_t: c[a] * c[b],
            step: c[b],
            mu,
        }
    }

    fn map(&self, y: DVec3) -> [f64; 2] {
        let u = self.mu[0] * y.x + self.mu[1] * y.y + self.mu[2] * y.z;
        [u, y[self.v_axis]]
    }

    fn corner(&self, u: i64, v: i64, t: i64) -> [i64; 3] {
        let mut k = [0; 3];
        k[self.m] = t;
        k[self.v_axis] = v;
        k[self.r] = self.r_u * u + self.r_t * t;
        k
    }
}

/// The lines of the nine odd directions, `LINES[i / 2]` for direction i.
const LINES: [Lines; Q / 2] = {
    let mut i = 0;
    let mut out = [const {
        Lines {
            m: 0,
            v_axis: 0,
            r: 0,
            r_u: 0,
            r_t: 0,
            step: 0,
            mu: [0.0; 3],
        }
    }; Q / 2];
    while i < Q / 2 {
        out[i] = Lines::along(C[2 * i + 1]);
        i += 1;
    }
    out
};

/// A lattice segment the line scan keeps for testing: from the node of corner `corner` along
/// the odd direction `2 half + 1`, with the cells of its two ends (`NO_CELL` beyond a wall),
/// which the crossings it makes are keyed by.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
struct Segment {
    corner: [i64; 3],
    half: u32,
    cells: [u32; 2],
}

/// A segment end beyond a walled face.
const NO_CELL: u32 = u32::MAX;

impl Segment {
    /// The full scan's order: nodes x fastest, then the directions.
    fn order(&self) -> (i64, i64, i64, u32) {
        (self.corner[2], self.corner[1], self.corner[0], self.half)
    }
}

/// The segments that can cross one triangle while it stays near where it was when they were
/// found, kept between steps (see [`triangle_crossings_by_lines`]).
#[derive(Clone, Debug, Default)]
pub struct SegmentCache {
    /// The triangle's corners when the segments were found.
    at: [DVec3; 3],
    /// The margin they were found with; 0 for none found yet.
    margin: f64,
    /// Steps served since then.
    served: u32,
    segments: Vec<Segment>,
}

/// Bounds of the slack a candidate list is found with, in cells beyond the rounding margin:
/// a list serves while no corner of its triangle has moved farther. A wider one serves longer
/// but has more segments to test every step (the line scan's own, about 5 a triangle of the
/// deposition cell, grow by roughly the shadows' perimeter times twice the slack).
const SLACK_MIN: f64 = 1.0 / 64.0;
const SLACK_MAX: f64 = 0.25;
/// A new list's slack is this many steps of its triangle's motion while the last one served.
const SLACK_STEPS: f64 = 16.0;

/// Appends the crossings of every link near triangle `t` of body `body`: exactly those of
/// [`triangle_crossings`], in the same order.
///
/// The segments tested are found by lines (see below) with a margin of the rounding margin
/// `eps` plus a slack, and kept in `cache` with the triangle's corners. A triangle whose
/// corners have moved by at most d since then lies within d of the one they were found for (a
/// point of it is the same weighted mean of its corners), so while `eps` + d stays within the
/// margin every segment that can cross it is in the list, which is only tested again; beyond
/// that the list is found anew. What comes out never depends on when that happened: each kept
/// segment is tested with the full scan's own predicates in the same arithmetic, and only
/// those starting in the full scan's box are, in its order (the list is kept sorted).
///
/// Why the segments found include every crossing one: a segment the full scan keeps has a plane
/// side change and a crossing point x whose barycentric weights are at least -1e-9, so x lies
/// within 3e-9 times the longest edge of the triangle (plus rounding, for a triangle above
/// `MIN_ALTITUDE`). With `eps` = 1e-6 (1 + longest edge) the segment therefore passes within
/// `eps` of the triangle, and within the margin m of the triangle the list was found for: its
/// line's shadow lies within sqrt(2) m of that triangle's shadow (the map to (u, v) stretches by
/// sqrt(2) at most), which the edge test below allows for with 2 m, and the segment comes within
/// m of the plane, which bounds t. The tests there are computed differently from the full scan's
/// (incrementally), which only moves them by rounding, some 1e-13 against a margin of 1e-6.
pub fn triangle_crossings_by_lines(
    layout: &Layout,
    body: u32,
    t: &Triangle,
    cache: &mut SegmentCache,
    scratch: &mut LineScratch,
    out: &mut Vec<Crossing>,
) {
    if t.is_degenerate() {
        return;
    }
    let longest = [t.p[1] - t.p[0], t.p[2] - t.p[1], t.p[0] - t.p[2]]
        .iter()
        .map(|e| e.length())
        .fold(0.0, f64::max);
    let area2 = t.normal.length();
    if area2 < MIN_ALTITUDE * longest * longest {
        triangle_crossings(layout, body, t, &mut scratch.sides, out);
        return;
    }
    let (first, dims) = scan_box(t);
    if dims.iter().any(|&d| d < 3) {
        return;
    }
    // The start corners the full scan follows: the inner nodes of its box.
    let origin = [first.x as i64, first.y as i64, first.z as i64];
    let lo = [origin[0] + 1, origin[1] + 1, origin[2] + 1];
    let hi = [
        origin[0] + dims[0] as i64 - 2,
        origin[1] + dims[1] as i64 - 2,
        origin[2] + dims[2] as i64 - 2,
    ];
    let eps = 1e-6 * (1.0 + longest);
    let moved2 = (0..3)
        .map(|j| (t.p[j] - cache.at[j]).length_squared())
        .fold(0.0, f64::max);
    let room = cache.margin - eps;
    // Written so that a NaN finds the list anew.
    if !(room > 0.0 && moved2 <= room * room) {
        let slack = if cache.margin > 0.0 {
            let rate = moved2.sqrt() / f64::from(cache.served.max(1));
            (rate * SLACK_STEPS).clamp(SLACK_MIN, SLACK_MAX)
        } else {
            SLACK_MIN
        };
        cache.find(layout, t, eps + slack, area2, longest);
    }
    cache.served = cache.served.saturating_add(1);
    let project = t.projector();
    // A node farther than the longest link (sqrt 2) from the plane crosses it along no link.
    let reach = area2 * std::f64::consts::SQRT_2;
    for s in &cache.segments {
        let k = s.corner;
        if (0..3).any(|a| k[a] < lo[a] || k[a] > hi[a]) {
            continue;
        }
        let corner = DVec3::new(k[0] as f64, k[1] as f64, k[2] as f64);
        let p = corner + DVec3::splat(0.5);
        let side0 = t.side(p);
        if side0.1.abs() > reach {
            continue;
        }
        let i = 2 * s.half as usize + 1;
        let side1 = t.side(p + DVec3::from(velocity(i)));
        let cells = || s.cells.map(|c| (c != NO_CELL).then_some(c as usize));
        segment_crossings(cells, body, t, &project, corner, i, side0, side1, out);
    }
}

impl SegmentCache {
    /// Asks for the first cache lines of the segment list (a heap block of its own, cold after
    /// the stream-collide has passed through the caches) ahead of its test.
    pub fn prefetch(&self) {
        // Segments are 40 bytes: every other one starts a new 64-byte line, and a triangle of
        // the deposition cell has about six.
        for s in self.segments.iter().step_by(2).take(6) {
            crate::fluid::prefetch_line(s);
        }
    }

    /// Finds the segments that pass within `margin` of `t` (a superset, see
    /// [`triangle_crossings_by_lines`]) and starting in the box of every start corner of the
    /// triangles within `margin` of it, sorted in the full scan's order.
    fn find(&mut self, layout: &Layout, t: &Triangle, margin: f64, area2: f64, longest: f64) {
        let tri_lo = t.p[0].min(t.p[1]).min(t.p[2]);
        let tri_hi = t.p[0].max(t.p[1]).max(t.p[2]);
        // The full scan's box starts at the nodes whose centre lies within a cell of the
        // triangle's box (`scan_box`): corner k with k + 1/2 >= lo - 1 and k + 1/2 <= hi + 1.
        let lo = [0, 1, 2].map(|a| ceil_int(tri_lo[a] - 1.5 - margin));
        let hi = [0, 1, 2].map(|a| floor_int(tri_hi[a] + 0.5 + margin));
        let scan = TriangleScan {
            t,
            corners: [0, 1, 2].map(|j| t.p[j] - DVec3::splat(0.5)),
            h0: t.plane_value(DVec3::splat(0.5)),
            margin,
            slab: margin * area2,
            longest,
            lo,
            hi,
        };
        self.segments.clear();
        // One instance per direction, so that its axes are constants: a loop over `LINES`
        // indexed its arrays at run time and kept most of its values on the stack.
        scan.direction::<0>(&mut self.segments);
        scan.direction::<1>(&mut self.segments);
        scan.direction::<2>(&mut self.segments);
        scan.direction::<3>(&mut self.segments);
        scan.direction::<4>(&mut self.segments);
        scan.direction::<5>(&mut self.segments);
        scan.direction::<6>(&mut self.segments);
        scan.direction::<7>(&mut self.segments);
        scan.direction::<8>(&mut self.segments);
        self.segments.sort_unstable_by_key(Segment::order);
        for s in &mut self.segments {
            // Cell indices are 32-bit in the links; scenes keep a lattice to at most
            // `MAX_LATTICE_CELLS` = u32::MAX cells, so no cell is numbered `NO_CELL`.
            s.cells = segment_cells(layout, s.corner, 2 * s.half as usize + 1).map(|c| {
                c.map_or(NO_CELL, |c| {
                    u32::try_from(c).expect("lattice cells are numbered in u32")
                })
            });
        }
        self.at = t.p;
        self.margin = margin;
        self.served = 0;
    }
}

/// What the search of one triangle's segments shares between its directions.
struct TriangleScan<'a> {
    t: &'a Triangle,
    /// The triangle's corners less half a cell, in the lines' corner coordinates.
    corners: [DVec3; 3],
    /// The plane value at the node centre of corner 0.
    h0: f64,
    margin: f64,
    /// The margin in plane values (which are distances times |normal|).
    slab: f64,
    longest: f64,
    lo: [i64; 3],
    hi: [i64; 3],
}

impl TriangleScan<'_> {
    /// The segments along the odd direction `2 HALF + 1` that pass within the margin of the
    /// triangle, starting in the box.
    #[inline(always)]
    fn direction<const HALF: usize>(&self, out: &mut Vec<Segment>) {
        let lines = const { &LINES[HALF] };
        let Self {
            t,
            corners,
            h0,
            margin,
            slab,
            longest,
            lo,
            hi,
        } = *self;
        let n = t.normal;
        let s0 = lines.map(corners[0]);
        let s1 = lines.map(corners[1]);
        let s2 = lines.map(corners[2]);
        let e0 = [s1[0] - s0[0], s1[1] - s0[1]];
        let e1 = [s2[0] - s1[0], s2[1] - s1[1]];
        let e2 = [s0[0] - s2[0], s0[1] - s2[1]];
        let area = e0[0] * e1[1] - e0[1] * e1[0];
        // A shadow of (almost) no area is tested by its box alone: still a superset. Otherwise
        // each edge as a u + b v + c with (a, b) its inward normal, scaled by the shadow's
        // orientation; a point within 2 m of the shadow gives every edge at least -2 m |e|, and
        // |e| is at most |e_u| + |e_v|.
        let flat = area.abs() <= 1e-9 * longest * longest;
        let sign = area.signum();
        let edge = |e: [f64; 2], s: [f64; 2]| {
            let (a, b) = (-e[1] * sign, e[0] * sign);
            [
                a,
                b,
                2.0 * margin * (e[0].abs() + e[1].abs()) - (a * s[0] + b * s[1]),
            ]
        };
        let edges = [edge(e0, s0), edge(e1, s1), edge(e2, s2)];
        let (mut u_lo, mut u_hi, mut v_lo, mut v_hi) = (
            ceil_int(s0[0].min(s1[0]).min(s2[0]) - 2.0 * margin),
            floor_int(s0[0].max(s1[0]).max(s2[0]) + 2.0 * margin),
            ceil_int(s0[1].min(s1[1]).min(s2[1]) - 2.0 * margin),
            floor_int(s0[1].max(s1[1]).max(s2[1]) + 2.0 * margin),
        );
        v_lo = v_lo.max(lo[lines.v_axis]);
        v_hi = v_hi.min(hi[lines.v_axis]);
        if lines.r_t == 0 {
            u_lo = u_lo.max(lo[lines.r]);
            u_hi = u_hi.min(hi[lines.r]);
        }
        // Plane value along the lines: h0 + hu u + hv v at t = 0, g per unit t.
        let (hu, hv) = (n[lines.r] * lines.r_u as f64, n[lines.v_axis]);
        let g = n[lines.m] + n[lines.r] * lines.r_t as f64;
        // Half-open ranges: an inclusive range's iterator keeps a flag of its own, which cost
        // a fifth of the search. The ends are box coordinates, or shadow bounds that a triangle
        // near i64::MAX would need to reach.
        for v in v_lo..v_hi.saturating_add(1) {
            for u in u_lo..u_hi.saturating_add(1) {
                let (uf, vf) = (u as f64, v as f64);
                if !flat && edges.iter().any(|[a, b, c]| a * uf + b * vf + c < 0.0) {
                    continue;
                }
                // The box: t within [lo, hi] on axis m, and on axis r for a diagonal.
                let (mut t_lo, mut t_hi) = (lo[lines.m], hi[lines.m]);
                if lines.r_t != 0 {
                    let ku = lines.r_u * u;
                    let (a, b) = if lines.r_t > 0 {
                        (lo[lines.r] - ku, hi[lines.r] - ku)
                    } else {
                        (ku - hi[lines.r], ku - lo[lines.r])
                    };
                    t_lo = t_lo.max(a);
                    t_hi = t_hi.min(b);
                }
                // The segments [t, t + step] along which the plane value comes within `slab`
                // of zero.
                let h = h0 + hu * uf + hv * vf;
                if g == 0.0 {
                    if h.abs() > slab {
                        continue;
                    }
                } else {
                    let at = -h / g;
                    let w = slab / g.abs();
                    let (a, b) = if lines.step > 0 {
                        (at - w - 1.0, at + w)
                    } else {
                        (at - w, at + w + 1.0)
                    };
                    // Clamped to the box (one past it for an empty range) before the
                    // conversion: for a plane all but parallel to the lines, -h / g can lie
                    // far beyond any integer.
                    let (box_lo, box_hi) = (t_lo as f64, t_hi as f64);
                    t_lo = ceil_int(a.max(box_lo).min(box_hi + 1.0));
                    t_hi = floor_int(b.min(box_hi).max(box_lo - 1.0));
                }
                for tt in t_lo..t_hi.saturating_add(1) {
                    out.push(Segment {
                        corner: lines.corner(u, v, tt),
                        half: HALF as u32,
                        cells: [NO_CELL; 2],
                    });
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::super::test_rng::Mix;
    use super::*;

    /// Every line maps to one point: its corners, a step along c apart, map to its (u, v).
    #[test]
    fn each_direction_s_lines_are_parallel_to_it() {
        for (half, lines) in LINES.iter().enumerate() {
            let c = C[2 * half + 1].map(i64::from);
            let k0 = lines.corner(3, -2, 5);
            let k1 = lines.corner(3, -2, 5 + lines.step);
            assert_eq!(
                [0, 1, 2].map(|a| k1[a] - k0[a]),
                c,
                "direction {}",
                2 * half + 1
            );
            for k in [k0, k1] {
                let y = DVec3::new(k[0] as f64, k[1] as f64, k[2] as f64);
                assert_eq!(lines.map(y), [3.0, -2.0], "direction {}", 2 * half + 1);
            }
        }
    }

    /// A face of a cilium tilted 45 degrees whose normal has a z component of 1.6e-30 (rounding):
    /// along z the plane value changes by that per cell, so the t where it vanishes lies some
    /// 1e29 cells away, beyond every integer. The scan must neither overflow there nor differ
    /// from the full scan (the stability test's Sp = 3, A = 5 beat met this face).
    #[test]
    fn a_plane_all_but_parallel_to_a_lattice_line_is_scanned_like_the_full_scan() {
        let layout = Layout::new([24, 24, 24], [true, false, true], [[[0.0; 3]; 2]; 3]);
        let p = [
            DVec3::new(14.242640687119284, 7.071067811865475, 8.666666666666668),
            DVec3::new(14.242640687119286, 7.071067811865476, 10.0),
            DVec3::new(15.185449728701347, 8.013876853447538, 10.0),
        ];
        let t = Triangle::new(p, [0, 1, 2]);
        assert!(
            t.normal.z != 0.0 && t.normal.z.abs() < 1e-20,
            "{:?}",
            t.normal
        );
        let (mut full, mut lines) = (Vec::new(), Vec::new());
        triangle_crossings(&layout, 0, &t, &mut Vec::new(), &mut full);
        triangle_crossings_by_lines(
            &layout,
            0,
            &t,
            &mut SegmentCache::default(),
            &mut LineScratch::default(),
            &mut lines,
        );
        assert!(!full.is_empty());
        assert_eq!(full, lines);
    }

    /// The line scan gives exactly the crossings of the full scan, in the same order, on 4,000
    /// random triangles of the size of surface elements and larger (edges 0.3 to 6 cells): some
    /// in lattice planes and diagonal planes through lattice nodes (where the plane contains whole
    /// lattice lines and the symbolic perturbation decides), some with corners on nodes, some
    /// thin enough to go to the full scan. One segment missed, or one put out of order, fails.
    /// Each triangle is scanned with a list of its own and with the list of the one before,
    /// which lies cells away and must be found anew.
    #[test]
    fn the_line_scan_gives_the_full_scan_exactly() {
        let layout = Layout::new([24, 24, 24], [true, false, true], [[[0.0; 3]; 2]; 3]);
        let mut rng = Mix(5);
        let (mut sides, mut scratch) = (Vec::new(), LineScratch::default());
        let mut passed_on = SegmentCache::default();
        let (mut full, mut lines) = (Vec::new(), Vec::new());
        let mut crossings = 0;
        for k in 0..4000 {
            let centre = DVec3::new(12.0, 3.0 + 18.0 * rng.next(), 12.0) + rng.unit() * 4.0;
            let size = 0.3 + if k % 5 == 0 { 6.0 } else { 1.7 } * rng.next();
            let mut p = [0, 1, 2].map(|_| centre + rng.unit() * size);
            match k % 8 {
                // In a lattice plane through node centres.
                0 => p.iter_mut().for_each(|c| c.y = 8.5),
                // In the diagonal plane x - z = const through node centres.
                1 => p.iter_mut().for_each(|c| c.z = c.x - 3.0),
                // A corner on a node centre, another on a node's edge.
                2 => {
                    p[0] = p[0].floor() + DVec3::splat(0.5);
                    p[1].x = p[1].x.floor() + 0.5;
                }
                // Thin: the third corner almost on the first edge.
                3 => p[2] = p[0] + (p[1] - p[0]) * rng.next() + rng.unit() * 1e-6,
                _ => {}
            }
            let t = Triangle::new(p, [0, 1, 2]);
            full.clear();
            lines.clear();
            triangle_crossings(&layout, 0, &t, &mut sides, &mut full);
            let mut own = SegmentCache::default();
            triangle_crossings_by_lines(&layout, 0, &t, &mut own, &mut scratch, &mut lines);
            assert_eq!(full, lines, "triangle {k}: {p:?}");
            lines.clear();
            triangle_crossings_by_lines(&layout, 0, &t, &mut passed_on, &mut scratch, &mut lines);
            assert_eq!(full, lines, "triangle {k} with the last one's list: {p:?}");
            crossings += full.len();
        }
        assert!(crossings > 50_000, "the test saw {crossings} crossings");
    }
    /// A list serves a moving triangle as long as it holds every segment that can cross it: 120
    /// triangles (surface elements of 0.5 to 2.5 cells, a third of them across the periodic
    /// boundary x = 0, so that corners lie at negative coordinates) walk 150 steps each, their
    /// corners moving up to 0.01 cells a step and, one step in twenty, up to half a cell, and
    /// every step gives exactly the full scan's crossings. The lists must also have served:
    /// found again in fewer than one step in four, yet more than once per walk (the walks
    /// outrun them), so that both the kept and the renewed lists are what was compared.
    #[test]
    fn a_kept_list_gives_the_full_scan_exactly_while_its_triangle_moves() {
        let layout = Layout::new([24, 24, 24], [true, false, true], [[[0.0; 3]; 2]; 3]);
        let mut rng = Mix(11);
        let (mut sides, mut scratch) = (Vec::new(), LineScratch::default());
        let (mut full, mut lines) = (Vec::new(), Vec::new());
        let (walks, steps) = (120, 150);
        let (mut finds, mut crossings) = (0, 0);
        for w in 0..walks {
            let x = if w % 3 == 0 { 0.3 } else { 12.0 };
            let centre = DVec3::new(x, 4.0 + 16.0 * rng.next(), 12.0) + rng.unit() * 2.0;
            let size = 0.5 + 2.0 * rng.next();
            let mut p = [0, 1, 2].map(|_| centre + rng.unit() * size);
            let mut cache = SegmentCache::default();
            for step in 0..steps {
                let jump = if rng.next() < 0.05 { 0.5 } else { 0.01 };
                for c in &mut p {
                    *c += rng.unit() * (jump / 3f64.sqrt());
                }
                let t = Triangle::new(p, [0, 1, 2]);
                full.clear();
                lines.clear();
                triangle_crossings(&layout, 0, &t, &mut sides, &mut full);
                triangle_crossings_by_lines(&layout, 0, &t, &mut cache, &mut scratch, &mut lines);
                assert_eq!(full, lines, "walk {w}, step {step}: {p:?}");
                finds += usize::from(cache.served == 1);
                crossings += full.len();
            }
        }
        assert!(
            finds > walks && finds < walks * steps / 4,
            "{finds} lists found in {} steps",
            walks * steps
        );
        assert!(crossings > 50_000, "the test saw {crossings} crossings");
    }
}
