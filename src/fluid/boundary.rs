//! Checks on what reaches a backend's boundary kernels: fixed links, moving links and node changes.
//!
//! The kernels (`bounce_back_links`, `update_moving_nodes`, on either backend) index the lattice
//! with the cells and directions they are given and trust them, so nothing reaches them unchecked:
//! links only as [`CheckedLinks`], which only the validators here build, and node changes only
//! after [`validate_node_changes`]. Every check costs time proportional to the list, never to the
//! grid. This file computes no physics.

use super::{FluidError, Grid, Link, NO_UPSTREAM, NodeChange, UNCOVERED, prefetch_line};
use crate::fluid::COVERED;
use crate::lattice::{C, Q};
use rayon::prelude::*;
use std::sync::atomic::{AtomicBool, AtomicU32, Ordering};

/// A link list that passed validation against the solid mask of the moment it was checked.
/// Constructed only by [`check_fixed_links`] and [`MovingLinkChecker::check`].
#[derive(Clone, Debug, Default)]
pub struct CheckedLinks {
    links: Vec<Link>,
}

impl CheckedLinks {
    pub fn as_slice(&self) -> &[Link] {
        &self.links
    }

    pub fn len(&self) -> usize {
        self.links.len()
    }

    pub fn is_empty(&self) -> bool {
        self.links.is_empty()
    }
}

fn bad(index: usize, reason: String) -> FluidError {
    FluidError::BadLink { index, reason }
}

/// The checks every link passes: its cell is fluid and in range, its direction one of the 18
/// moving ones, its target the true neighbour, its upstream the true opposite neighbour and fluid
/// (or [`NO_UPSTREAM`]), q in (0, 1] and a finite wall velocity. Whether the target may be fluid
/// is the caller's rule.
fn check_link(grid: &Grid, solid: &[bool], index: usize, l: &Link) -> Result<usize, FluidError> {
    let n = grid.cells();
    if l.cell as usize >= n || l.dir == 0 || l.dir as usize >= Q {
        return Err(bad(
            index,
            format!("cell {} or direction {} out of range", l.cell, l.dir),
        ));
    }
    if solid[l.cell as usize] {
        return Err(bad(index, format!("cell {} is solid", l.cell)));
    }
    let [target, up] = grid.neighbours(l.cell as usize, C[l.dir as usize]);
    if l.target as usize != target {
        return Err(bad(
            index,
            format!("target {} should be the neighbour {target}", l.target),
        ));
    }
    if l.upstream != NO_UPSTREAM && (l.upstream as usize != up || solid[up]) {
        return Err(bad(
            index,
            format!("upstream {} should be the fluid cell {up}", l.upstream),
        ));
    }
    if !(l.q > 0.0 && l.q <= 1.0) {
        return Err(bad(index, format!("q = {} must lie in (0, 1]", l.q)));
    }
    if !l.wall_velocity.iter().all(|v| v.is_finite()) {
        return Err(bad(index, "wall velocity is not finite".into()));
    }
    Ok(target)
}

/// Validates fixed links against the fixed solid mask: on top of the common checks, every target
/// is solid, so that the in-place kernel writes only into solid cells, and no two links share a
/// (cell, direction) (then no two share a target slot either).
pub fn check_fixed_links(
    grid: &Grid,
    solid: &[bool],
    links: &[Link],
) -> Result<CheckedLinks, FluidError> {
    let seen = direction_bits(grid.cells());
    for (index, l) in links.iter().enumerate() {
        let target = check_link(grid, solid, index, l)?;
        if !solid[target] {
            return Err(bad(
                index,
                format!("target {target} of a fixed link should be solid"),
            ));
        }
        if mark(&seen, l) {
            return Err(bad(
                index,
                format!(
                    "a second link from cell {} along direction {}",
                    l.cell, l.dir
                ),
            ));
        }
    }
    Ok(CheckedLinks {
        links: links.to_vec(),
    })
}

/// Validates moving links each step without allocating: the per-cell direction bits used to find
/// duplicates are kept between calls and cleared through the links that set them.
#[derive(Debug, Default)]
pub struct MovingLinkChecker {
    /// Per cell, the directions of the links seen in this check, a bit each; all zero between
    /// checks.
    seen: Vec<AtomicU32>,
}

impl MovingLinkChecker {
    /// Checks `links` against the mask after this step's node changes and stores them in `out`
    /// (reusing its allocation). A moving link's target may be fluid (a thin shell) or solid.
    pub fn check(
        &mut self,
        grid: &Grid,
        solid: &[bool],
        links: &[Link],
        out: &mut CheckedLinks,
    ) -> Result<(), FluidError> {
        let n = grid.cells();
        if self.seen.len() != n {
            self.seen = direction_bits(n);
        }
        let seen = &self.seen[..];
        // The checks of each link alone run in parallel, over blocks of links (from 4 blocks on;
        // fewer are not worth handing out); the first link that fails is the one reported, as a
        // single pass would. Blocks, because a parallel search item by item tests the shared
        // best match before every item (see `populations::first_outside`). Each link that
        // passes marks its direction in its cell's bits as it goes, so that a (cell, direction)
        // given twice shows in the same pass (a serial pass over every link after it was a
        // tenth of the deposition cell's coupling); only then does a serial pass look for the
        // first link that repeats one before it, the one a single pass would report.
        const BLOCK: usize = 1024;
        let repeated = AtomicBool::new(false);
        let failed = links
            .par_chunks(BLOCK)
            .enumerate()
            .with_min_len(4)
            .find_map_first(|(k, block)| {
                block.iter().enumerate().find_map(|(j, l)| {
                    // The duplicate bits of a link further on, and its upstream cell's mask
                    // entry: cache misses where they are read (`NO_UPSTREAM` asks for nothing).
                    if let Some(a) = block.get(j + CHECK_AHEAD) {
                        if let Some(b) = seen.get(a.cell as usize) {
                            prefetch_line(b);
                        }
                        if let Some(b) = solid.get(a.upstream as usize) {
                            prefetch_line(b);
                        }
                    }
                    if let Err(e) = check_link(grid, solid, k * BLOCK + j, l) {
                        return Some(e);
                    }
                    if mark(seen, l) {
                        repeated.store(true, Ordering::Relaxed);
                    }
                    None
                })
            });
        // Every mark set belongs to a link whose cell is in range; a search that stopped early
        // set fewer.
        let clear = || {
            links.par_chunks(BLOCK).with_min_len(4).for_each(|block| {
                for l in block {
                    if let Some(b) = seen.get(l.cell as usize) {
                        b.store(0, Ordering::Relaxed);
                    }
                }
            })
        };
        clear();
        if let Some(e) = failed {
            return Err(e);
        }
        if repeated.into_inner() {
            let first = links.iter().position(|l| mark(seen, l));
            clear();
            let index = first.expect("a repeated link is found again by a serial pass");
            let l = &links[index];
            return Err(bad(
                index,
                format!(
                    "a second moving link from cell {} along direction {}",
                    l.cell, l.dir
                ),
            ));
        }
        // Copied in parallel (the 16 x 16 array's 850,000 links are 27 MB a step).
        out.links.clear();
        out.links
            .par_extend(links.par_iter().copied().with_min_len(PARALLEL_COPY_MIN));
        Ok(())
    }
}

/// How many links ahead the moving links' check asks for what it reads at random. On the
/// deposition cell (one thread, three alternated runs, against stages it does not touch in the
/// same runs) the upload of the moving boundary, this check most of it, took a fifth less time.
const CHECK_AHEAD: usize = 8;

/// Links per task of a parallel copy (256 KiB).
const PARALLEL_COPY_MIN: usize = 8192;

/// Per-cell bits of the link directions seen, all clear, for `cells` cells.
fn direction_bits(cells: usize) -> Vec<AtomicU32> {
    (0..cells).map(|_| AtomicU32::new(0)).collect()
}

/// Marks the direction of link `l` (whose cell must be in range) in its cell's bits, and whether
/// it was marked already: a second link along the same (cell, direction).
fn mark(seen: &[AtomicU32], l: &Link) -> bool {
    let bit = 1 << l.dir;
    seen[l.cell as usize].fetch_or(bit, Ordering::Relaxed) & bit != 0
}

/// Validates node changes against the mask before they are applied: a covered cell is fluid now,
/// an uncovered one is covered by a body now (solid, but not fixed solid), the velocity is finite,
/// and no cell changes twice. `scratch` is reused for the duplicate search.
pub fn validate_node_changes(
    grid: &Grid,
    solid: &[bool],
    fixed_solid: &[bool],
    changes: &[NodeChange],
    scratch: &mut Vec<u32>,
) -> Result<(), FluidError> {
    let n = grid.cells();
    let bad = |index: usize, reason: String| Err(FluidError::BadNodeChange { index, reason });
    for (index, ch) in changes.iter().enumerate() {
        let c = ch.cell as usize;
        if c >= n {
            return bad(
                index,
                format!("cell {c} is outside the lattice of {n} cells"),
            );
        }
        if fixed_solid[c] {
            return bad(index, format!("cell {c} is a fixed solid"));
        }
        match ch.kind {
            COVERED if solid[c] => return bad(index, format!("cell {c} is already solid")),
            UNCOVERED if !solid[c] => return bad(index, format!("cell {c} is already fluid")),
            COVERED | UNCOVERED => {}
            k => return bad(index, format!("kind {k} is neither covered nor uncovered")),
        }
        if !ch.velocity[..3].iter().all(|v| v.is_finite()) {
            return bad(index, format!("the velocity at cell {c} is not finite"));
        }
    }
    scratch.clear();
    scratch.extend(changes.iter().map(|c| c.cell));
    scratch.sort_unstable();
    if let Some(w) = scratch.windows(2).find(|w| w[0] == w[1]) {
        let index = changes
            .iter()
            .position(|c| c.cell == w[0])
            .expect("the duplicate cell is in the list");
        return bad(index, format!("cell {} changes twice in one step", w[0]));
    }
    Ok(())
}

/// Flips the mask of every changed cell (after [`validate_node_changes`]).
pub fn apply_node_changes(solid: &mut [bool], changes: &[NodeChange]) {
    for ch in changes {
        solid[ch.cell as usize] = ch.kind == COVERED;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Valid moving links from every fluid cell of a 20^3 box with a solid block, in each of a
    /// few directions: more than four blocks of the parallel check.
    fn setup() -> (Grid, Vec<bool>, Vec<Link>) {
        let grid = Grid::new(20, 20, 20);
        let solid: Vec<bool> = (0..grid.cells())
            .map(|c| {
                let [x, y, z] = grid.coords(c);
                (5..9).contains(&x) && (5..9).contains(&y) && (5..9).contains(&z)
            })
            .collect();
        let mut links = Vec::new();
        for cell in (0..grid.cells()).filter(|&c| !solid[c]) {
            for dir in [1, 8, 13] {
                let c = C[dir];
                let up = grid.offset(cell, [-c[0], -c[1], -c[2]]);
                links.push(Link {
                    cell: cell as u32,
                    dir: dir as u32,
                    upstream: if solid[up] { NO_UPSTREAM } else { up as u32 },
                    target: grid.offset(cell, c) as u32,
                    wall_velocity: [0.01, 0.0, -0.02],
                    q: 0.25,
                });
            }
        }
        (grid, solid, links)
    }

    /// Fixed links into a solid plane pass; one given twice is reported at its second place.
    #[test]
    fn a_fixed_link_given_twice_is_refused_at_its_second_place() {
        let grid = Grid::new(6, 5, 4);
        let solid: Vec<bool> = (0..grid.cells()).map(|c| grid.coords(c)[0] == 0).collect();
        let dir = C
            .iter()
            .position(|&c| c == [-1, 0, 0])
            .expect("the -x direction");
        let links: Vec<Link> = (0..grid.cells())
            .filter(|&c| grid.coords(c)[0] == 1)
            .map(|cell| {
                let [target, up] = grid.neighbours(cell, C[dir]);
                Link {
                    cell: cell as u32,
                    dir: dir as u32,
                    upstream: up as u32,
                    target: target as u32,
                    wall_velocity: [0.0; 3],
                    q: 0.5,
                }
            })
            .collect();
        let checked = check_fixed_links(&grid, &solid, &links).unwrap();
        assert_eq!(checked.as_slice(), &links[..]);
        let mut twice = links.clone();
        twice.insert(7, links[3]);
        let err = check_fixed_links(&grid, &solid, &twice).unwrap_err();
        assert!(
            matches!(&err, FluidError::BadLink { index: 7, reason } if reason.contains("second")),
            "{err}"
        );
    }

    /// The first bad link is the one reported, with its reason, wherever it lies among the blocks
    /// of the parallel check and whatever bad links follow it; valid links pass and are stored.
    #[test]
    fn the_moving_link_check_reports_the_first_bad_link() {
        let (grid, solid, links) = setup();
        assert!(links.len() > 4 * 1024);
        let mut checker = MovingLinkChecker::default();
        let mut out = CheckedLinks::default();
        checker.check(&grid, &solid, &links, &mut out).unwrap();
        assert_eq!(out.as_slice(), &links[..]);
        type Corrupt = fn(&mut Link);
        let corruptions: [(&str, Corrupt); 6] = [
            ("should be the neighbour", |l| l.target += 1),
            ("should be the fluid cell", |l| {
                l.upstream = (l.upstream + 1) % 8000
            }),
            ("must lie in (0, 1]", |l| l.q = 0.0),
            ("must lie in (0, 1]", |l| l.q = f32::NAN),
            ("not finite", |l| l.wall_velocity[1] = f32::INFINITY),
            ("out of range", |l| l.dir = 19),
        ];
        for (first, later) in [
            (0, 1),
            (1023, 1024),
            (1024, 5000),
            (3000, 3001),
            (6000, 6001),
        ] {
            for (reason, corrupt) in corruptions {
                let mut bad = links.clone();
                if bad[first].upstream == NO_UPSTREAM && reason.contains("fluid cell") {
                    continue;
                }
                corrupt(&mut bad[first]);
                bad[later].q = 2.0;
                let err = checker.check(&grid, &solid, &bad, &mut out).unwrap_err();
                match err {
                    FluidError::BadLink { index, reason: r } => {
                        assert_eq!(index, first, "{reason}: {r}");
                        assert!(r.contains(reason), "link {first}: {r}");
                    }
                    other => panic!("link {first}: {other}"),
                }
            }
        }
        // A failed check leaves no marks behind: the valid list passes after it.
        checker.check(&grid, &solid, &links, &mut out).unwrap();
        // A duplicate (cell, direction) is found by the serial pass that follows, and the checker
        // holds no marks afterwards: the valid list passes again.
        let mut twice = links.clone();
        twice[4100] = twice[17];
        let err = checker.check(&grid, &solid, &twice, &mut out).unwrap_err();
        assert!(
            matches!(&err, FluidError::BadLink { index: 4100, reason } if reason.contains("second")),
            "{err}"
        );
        checker.check(&grid, &solid, &links, &mut out).unwrap();
        // A link from a solid cell.
        let inside = grid.index(6, 6, 6);
        let mut from_solid = links.clone();
        from_solid[2000].cell = inside as u32;
        let err = checker
            .check(&grid, &solid, &from_solid, &mut out)
            .unwrap_err();
        assert!(
            matches!(&err, FluidError::BadLink { index: 2000, reason } if reason.contains("solid")),
            "{err}"
        );
    }
}
