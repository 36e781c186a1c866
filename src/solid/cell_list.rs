//! A cell list for short-range pair searches in the channel: periodic along the axes the box
//! says, bounded along the others.
//!
//! Points are binned into cells at least one cutoff wide, so every pair closer than the cutoff
//! lies in the same or adjacent cells; a search visits 27 cells instead of all points. Along a
//! bounded axis points beyond the box are clamped into the edge cells, which keeps the search
//! exact (clamping never separates two cells' indices by more than their distance). Separations
//! along periodic axes use the minimum image, so the cutoff must be at most half the box there.
//! The list stores indices only; it owns no positions and computes no forces.

use glam::DVec3;

use super::SolidError;

/// End of a cell's list.
const EMPTY: u32 = u32::MAX;

/// Binned point indices over a box of `lengths`, periodic along the axes marked in `periodic`.
#[derive(Clone, Debug)]
pub struct CellList {
    lengths: DVec3,
    periodic: [bool; 3],
    cutoff: f64,
    dims: [usize; 3],
    /// First point of each cell (or [`EMPTY`]), a linked list through `next`. A rebuild resets
    /// only the cells it filled last time, so it costs O(points) however fine the grid: the
    /// channel box at the contact range has ~60,000 cells for ~2,000 surface nodes.
    head: Vec<u32>,
    next: Vec<u32>,
    filled: Vec<u32>,
}

/// Most cells a list allocates. A cutoff much smaller than the box would otherwise ask for
/// (box / cutoff)^3 cells; wider cells keep every search exact (a pair closer than the cutoff
/// still lies in the same or adjacent cells) and only visit a few more points.
const MAX_CELLS: usize = 1 << 21;

impl CellList {
    /// Checks that a list for searches within `cutoff` can be built over a box of `lengths`
    /// (periodic along the axes marked): a positive, finite cutoff and box, and a cutoff at most
    /// half of every periodic length, so that the minimum image is the only image in range. Scene
    /// validation calls this too, so that a scene the list would refuse is refused when checked.
    pub fn check_cutoff(
        lengths: [f64; 3],
        periodic: [bool; 3],
        cutoff: f64,
    ) -> Result<(), SolidError> {
        let invalid = |reason: String| SolidError::InvalidSpec {
            what: "cell list",
            reason,
        };
        if !(cutoff.is_finite() && cutoff > 0.0) {
            return Err(invalid(format!(
                "cutoff {cutoff} must be positive and finite"
            )));
        }
        for a in 0..3 {
            let l = lengths[a];
            if !(l.is_finite() && l > 0.0) {
                return Err(invalid(format!(
                    "box length {l} along axis {a} must be positive and finite"
                )));
            }
            if periodic[a] && cutoff > 0.5 * l {
                return Err(invalid(format!(
                    "cutoff {cutoff} exceeds half the periodic box length {l} along axis {a}"
                )));
            }
        }
        Ok(())
    }

    /// A list for searches within `cutoff` in the box [0, lengths) (periodic axes wrap).
    pub fn new(lengths: [f64; 3], periodic: [bool; 3], cutoff: f64) -> Result<Self, SolidError> {
        Self::check_cutoff(lengths, periodic, cutoff)?;
        // Cells per axis at least one cutoff wide, then coarsened evenly until the grid holds at
        // most MAX_CELLS cells; the float division saturates instead of overflowing.
        let mut dims = [0, 1, 2].map(|a| ((lengths[a] / cutoff).floor().min(1e9) as usize).max(1));
        while dims
            .iter()
            .try_fold(1usize, |p, &d| p.checked_mul(d))
            .is_none_or(|n| n > MAX_CELLS)
        {
            dims = dims.map(|d| d.div_ceil(2));
        }
        Ok(Self {
            lengths: DVec3::from_array(lengths),
            periodic,
            cutoff,
            dims,
            head: vec![EMPTY; dims.iter().product()],
            next: Vec::new(),
            filled: Vec::new(),
        })
    }

    pub fn cutoff(&self) -> f64 {
        self.cutoff
    }

    /// A box around `points` that every point within the cutoff of one of them lies in: centre
    /// and half extents of their bounding box grown by the cutoff. Along a periodic axis where
    /// the grown box would wrap onto itself the half extent is infinite (no pruning there).
    /// `None` for no points. Lets a search skip queries far from a compact set in O(1) each.
    pub fn reach(&self, points: &[DVec3]) -> Option<(DVec3, DVec3)> {
        let first = *points.first()?;
        let (lo, hi) = points
            .iter()
            .fold((first, first), |(lo, hi), p| (lo.min(*p), hi.max(*p)));
        let centre = (lo + hi) * 0.5;
        let mut half = (hi - lo) * 0.5 + DVec3::splat(self.cutoff);
        for a in 0..3 {
            if self.periodic[a] && half[a] >= 0.5 * self.lengths[a] {
                half[a] = f64::INFINITY;
            }
        }
        Some((centre, half))
    }

    /// Whether `query` lies inside a box from [`CellList::reach`] (minimum image on periodic axes).
    pub fn within_reach(&self, query: DVec3, reach: (DVec3, DVec3)) -> bool {
        let d = self.separation(query, reach.0).abs();
        d.x <= reach.1.x && d.y <= reach.1.y && d.z <= reach.1.z
    }

    fn cell_coord(&self, p: DVec3, a: usize) -> usize {
        let n = self.dims[a] as i64;
        // Integer wrap and clamp: a float rem_euclid per coordinate was the rebuild's main cost.
        let x = p[a] * (self.dims[a] as f64 / self.lengths[a]);
        // floor by truncation (`floor` too is a libm call on baseline x86-64).
        let t = x as i64;
        let c = if x < t as f64 { t - 1 } else { t };
        (if self.periodic[a] {
            c.rem_euclid(n)
        } else {
            c.clamp(0, n - 1)
        }) as usize
    }

    fn cell_index(&self, c: [usize; 3]) -> usize {
        c[0] + self.dims[0] * (c[1] + self.dims[1] * c[2])
    }

    /// Bins `points`; later searches refer to them by index.
    pub fn rebuild(&mut self, points: &[DVec3]) {
        for &c in &self.filled {
            self.head[c as usize] = EMPTY;
        }
        self.filled.clear();
        self.next.clear();
        for (i, p) in points.iter().enumerate() {
            let c = self.cell_index([0, 1, 2].map(|a| self.cell_coord(*p, a)));
            if self.head[c] == EMPTY {
                self.filled.push(c as u32);
            }
            self.next.push(self.head[c]);
            self.head[c] = i as u32;
        }
    }

    /// The separation `from - to` by the minimum image along periodic axes.
    pub fn separation(&self, from: DVec3, to: DVec3) -> DVec3 {
        let mut d = from - to;
        for a in 0..3 {
            if self.periodic[a] {
                let l = self.lengths[a];
                // Separations are nearly always within half a period, where nothing is done; one
                // period out costs one subtraction, without the libm `round` call. Beyond that
                // (a body that blew up far out of the box) one bounded formula: stepping one
                // period at a time would take |d| / L iterations, forever at 1e300.
                if d[a] > 0.5 * l {
                    d[a] -= l;
                } else if d[a] < -0.5 * l {
                    d[a] += l;
                }
                if d[a].abs() > 0.5 * l {
                    d[a] -= l * (d[a] / l).round();
                }
            }
        }
        d
    }

    /// Calls `visit(j, d, r)` for every binned point j (of `points`, the slice given to
    /// `rebuild`) with r = |d| < cutoff, where d = `query - points[j]` by the minimum image.
    pub fn for_each_near(
        &self,
        points: &[DVec3],
        query: DVec3,
        mut visit: impl FnMut(usize, DVec3, f64),
    ) {
        let centre = [0, 1, 2].map(|a| self.cell_coord(query, a));
        let mut near: [[usize; 3]; 3] = [[0; 3]; 3];
        let mut count = [0usize; 3];
        for a in 0..3 {
            let n = self.dims[a] as i64;
            for o in -1..=1_i64 {
                let c = centre[a] as i64 + o;
                let c = if self.periodic[a] {
                    c.rem_euclid(n)
                } else if c < 0 || c >= n {
                    continue;
                } else {
                    c
                } as usize;
                // Fewer than three cells along an axis would visit one twice.
                if !near[a][..count[a]].contains(&c) {
                    near[a][count[a]] = c;
                    count[a] += 1;
                }
            }
        }
        let cut2 = self.cutoff * self.cutoff;
        for &cz in &near[2][..count[2]] {
            for &cy in &near[1][..count[1]] {
                for &cx in &near[0][..count[0]] {
                    let c = self.cell_index([cx, cy, cz]);
                    let mut j = self.head[c];
                    while j != EMPTY {
                        let d = self.separation(query, points[j as usize]);
                        let r2 = d.length_squared();
                        if r2 < cut2 {
                            visit(j as usize, d, r2.sqrt());
                        }
                        j = self.next[j as usize];
                    }
                }
            }
        }
    }

    /// Every (i, j) with |a_i - b_j| < cutoff (minimum image), sorted; rebuilds on `b`.
    pub fn pairs_within(&mut self, a: &[DVec3], b: &[DVec3]) -> Vec<(usize, usize)> {
        self.rebuild(b);
        let mut pairs = Vec::new();
        for (i, &p) in a.iter().enumerate() {
            self.for_each_near(b, p, |j, _, _| pairs.push((i, j)));
        }
        pairs.sort_unstable();
        pairs
    }
}
