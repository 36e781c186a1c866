//! CPU twin of shaders/bounce_back_links.wgsl: interpolated bounce-back on every wall link and the
//! momentum-exchange force of each link, for the fixed links (in place) and the moving links (in
//! two phases).
//!
//! Runs on the post-collision lattice, before streaming. For link (x_f, i) with opposite direction k
//! it writes the population that must arrive at x_f along k into the slot k of the solid cell
//! x_f + c_i, where the pull stream will fetch it. Bouzidi, Firdaouss and Lallemand (2001), in the
//! standard form (the thesis's eqs. 28-31 are typeset imperfectly), with Ladd's moving-wall term:
//!   q < 1/2:  f_k = 2q f_i*(x_f) + (1 - 2q) f_i*(x_f - c_i) - 2 w_i rho (c_i . u_b) / c_s^2
//!   q >= 1/2: f_k = f_i*(x_f) / (2q) + (2q - 1)/(2q) f_k*(x_f)  - w_i rho (c_i . u_b) / (q c_s^2)
//! The coefficients of each formula sum to one, so they hold unchanged for the deviations g.
//! Where x_f - c_i is not fluid (a gap one cell wide), the q < 1/2 branch falls back to half-way
//! bounce-back. The force on the wall is eq. 32 with the ambient term taken at the rest density:
//! (f_i* + f_k - 2 w_i rho_0) c_i = (g_i* + g_k) c_i. The ambient term only has to make a body at
//! rest in fluid at rest feel no force; the constant rho_0 does that (over a closed surface it sums
//! to zero), whereas the local rho(x_f) that eq. 32 prints would also subtract the pressure of the
//! flow and lose the pressure (form) drag.
//!
//! Fixed links target fixed solid cells, which no link reads, so each is applied in place. A
//! fixed link whose cell a moving body now covers is skipped (zero force), and one whose upstream
//! cell is covered falls back to half-way bounce-back, so the fixed list never has to change when
//! bodies move. Moving links may target fluid cells (a diagonal through a thin shell, whose far
//! end another link starts from), so every reflected population is computed before any is
//! stored; they are stored after the fixed links, so a moving link that shadows a fixed one with
//! the same (cell, direction) wins. Both take only [`CheckedLinks`].

use super::in_place::{Slots, assert_slots};
use super::{Real, SharedMut};
use crate::fluid::boundary::CheckedLinks;
use crate::fluid::{Grid, Link, LinkForce, NO_UPSTREAM, prefetch_line};
use crate::lattice::{C, OPPOSITE, Q, W};
use rayon::prelude::*;

/// The density deviation of `cell`, the sum of its 19 populations `read(i, cell)` in direction
/// order: the tests' reference for [`density_deviation_of`].
#[cfg(test)]
fn density_deviation<T: Real>(read: impl Fn(usize, u32) -> T, cell: u32) -> T {
    let mut drho = T::zero();
    for d in 0..Q {
        drho = drho + read(d, cell);
    }
    drho
}

/// The density deviation of `cell`, the sum of its 19 populations in direction order, with the
/// cell's 19 slots formed at once (`Slots::of_cell`) and `value` giving the lattice's value at an
/// index: forming each slot alone costs a swapped lattice a division a direction.
#[inline(always)]
fn density_deviation_of<T: Real, S: Slots>(value: impl Fn(usize) -> T, slots: &S, cell: u32) -> T {
    let mut drho = T::zero();
    for k in slots.of_cell(cell as usize) {
        drho = drho + value(k);
    }
    drho
}

/// The reflected population of one checked link and its momentum-exchange force, from the
/// post-collision lattice laid out as `slots` say, `value` giving its value at an index.
/// `upstream_fluid` says whether the link's upstream cell may be used; `drho` gives the density
/// deviation of the link's cell ([`density_deviation_of`]), asked for only when the wall moves
/// along c_i. The slots are found from the link's target and upstream cells (`at_neighbour`),
/// which a checked link holds as the true neighbours.
#[inline(always)]
fn reflect<T: Real, S: Slots>(
    link: &Link,
    upstream_fluid: bool,
    slots: &S,
    value: impl Fn(usize) -> T,
    drho: impl FnOnce() -> T,
    rho0: T,
) -> (T, LinkForce) {
    let c = link.cell as usize;
    let i = link.dir as usize;
    let k = OPPOSITE[i];
    let ci = C[i];
    let cu = T::of(ci[0] as f64) * T::of(link.wall_velocity[0] as f64)
        + T::of(ci[1] as f64) * T::of(link.wall_velocity[1] as f64)
        + T::of(ci[2] as f64) * T::of(link.wall_velocity[2] as f64);
    // The density enters only the moving-wall term. A wall at rest along c_i (every fixed wall
    // at rest) skips its 19 scattered loads: the term is then an exact zero, which leaves the
    // reflected value as it was (x - 0 = x).
    let rho = if cu == T::zero() { rho0 } else { rho0 + drho() };
    let w = T::of(W[i]);
    let q = T::of(link.q as f64);
    let half = T::of(0.5);
    let two = T::of(2.0);
    let gi = value(slots.at_neighbour(i, c, link.target as usize));
    let reflected = if q < half {
        // Without a fluid upstream cell the q < 1/2 branch degrades to half-way bounce-back.
        let (upstream, q_eff) = if upstream_fluid {
            (value(slots.at_neighbour(i, link.upstream as usize, c)), q)
        } else {
            (gi, half)
        };
        two * q_eff * gi + (T::one() - two * q_eff) * upstream - T::of(6.0) * w * rho * cu
    } else {
        let gk = if link.upstream != NO_UPSTREAM {
            value(slots.at_neighbour(k, c, link.upstream as usize))
        } else {
            value(slots.at(k, c))
        };
        gi / (two * q) + (two * q - T::one()) / (two * q) * gk - T::of(3.0) * w * rho * cu / q
    };
    // Momentum carried into the wall by g_i* and back out by the reflected population; see the
    // module comment for why the ambient term is at rho_0 and so drops out of the deviations.
    let m = (gi + reflected).as_f64();
    let force = [
        (m * ci[0] as f64) as f32,
        (m * ci[1] as f64) as f32,
        (m * ci[2] as f64) as f32,
        0.0,
    ];
    (reflected, force)
}

/// The fixed links, in place. `solid` is the mask of this step (fixed solids and covered cells);
/// `slots` says where the lattice holds each population (aligned, or swapped in place).
pub fn bounce_back_links<T: Real, S: Slots>(
    grid: &Grid,
    links: &CheckedLinks,
    solid: &[bool],
    g: &mut [T],
    slots: &S,
    forces: &mut [LinkForce],
    rho0: T,
) {
    let links = links.as_slice();
    check_fixed_inputs(grid, links.len(), forces.len(), solid, g.len(), slots);
    let ptr = SharedMut::new(g.as_mut_ptr());
    links
        .par_iter()
        .zip(forces.par_iter_mut())
        .for_each(|(link, force)| {
            // SAFETY: `link` is one of the checked fixed links, on the lattice checked above.
            *force = unsafe { fixed_link(link, solid, ptr, slots, rho0) };
        });
}

/// Asserts what the fixed links' kernels need: one force slot per link, one solid flag per cell
/// and a lattice laid out as `slots` say.
fn check_fixed_inputs<S: Slots>(
    grid: &Grid,
    links: usize,
    forces: usize,
    solid: &[bool],
    lattice: usize,
    slots: &S,
) {
    assert_eq!(forces, links, "one force slot per link");
    assert_eq!(solid.len(), grid.cells(), "one solid flag per cell");
    assert_slots(grid, lattice, slots);
}

/// Bounces back one fixed link in the lattice behind `ptr` and returns its force (none from a
/// cell that is solid this step).
///
/// # Safety
/// `link` must be one of a list of checked fixed links (`check_fixed_links`) on the lattice
/// behind `ptr`, laid out as `slots` say, of the grid `solid` masks, and no other thread may
/// bounce back the same link meanwhile. Checked fixed links read only fluid cells and write only
/// population k of their own fixed solid target, and no two share a (cell, direction) and so a
/// (target, k) pair; every population has one slot in either arrangement, so reads and writes
/// never alias. Indices were range-checked when the links were.
#[inline(always)]
unsafe fn fixed_link<T: Real, S: Slots>(
    link: &Link,
    solid: &[bool],
    ptr: SharedMut<T>,
    slots: &S,
    rho0: T,
) -> LinkForce {
    if solid[link.cell as usize] {
        return [0.0; 4];
    }
    // SAFETY: per the contract, the link's reads lie in the lattice and no thread writes them.
    let value = |k: usize| unsafe { *ptr.get().add(k) };
    let upstream_fluid = link.upstream != NO_UPSTREAM && !solid[link.upstream as usize];
    let drho = || density_deviation_of(value, slots, link.cell);
    let (reflected, f) = reflect(link, upstream_fluid, slots, value, drho, rho0);
    let k = OPPOSITE[link.dir as usize];
    let target = slots.at_neighbour(k, link.target as usize, link.cell as usize);
    // SAFETY: per the contract, the target slot is owned by this link alone.
    unsafe { *ptr.get().add(target) = reflected };
    f
}

/// Checked fixed links arranged for [`bounce_back_fixed_links`]: runs of half-way links at rest
/// along one direction from consecutive cells (the rows of cells beside a flat wall), and the
/// other links one by one. Built once, when the fixed links are set, from them alone.
#[derive(Clone, Debug, Default)]
pub struct FixedLinks {
    links: CheckedLinks,
    runs: Vec<WallRun>,
    rest: Vec<u32>,
}

/// Links `link + j stride` for j < `len`, along `dir` from cells `cell + j` into targets
/// `target + j`, each at q = 1/2 with the wall at rest.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
struct WallRun {
    link: u32,
    stride: u32,
    len: u32,
    dir: u32,
    cell: u32,
    target: u32,
}

/// Runs shorter than this are left to the link-by-link path.
const MIN_WALL_RUN: u32 = 4;

impl FixedLinks {
    /// `checked` arranged in runs.
    pub fn new(checked: CheckedLinks) -> Self {
        let mut plan = Self::default();
        let links = checked.as_slice();
        assert!(u32::try_from(links.len()).is_ok(), "a checked link list");
        let mut open: [Option<WallRun>; Q] = [None; Q];
        for (at, l) in links.iter().enumerate() {
            let at = at as u32;
            if l.q != 0.5 || l.wall_velocity != [0.0; 3] {
                plan.rest.push(at);
                continue;
            }
            let d = l.dir as usize;
            if let Some(r) = &mut open[d] {
                let stride_fits = if r.len == 1 {
                    at > r.link
                } else {
                    Some(at)
                        == r.len
                            .checked_mul(r.stride)
                            .and_then(|s| s.checked_add(r.link))
                };
                let next = |v: u32| v.checked_add(r.len);
                if stride_fits && Some(l.cell) == next(r.cell) && Some(l.target) == next(r.target) {
                    if r.len == 1 {
                        r.stride = at - r.link;
                    }
                    r.len += 1;
                    continue;
                }
                plan.close(open[d].take().expect("an open run"));
            }
            open[d] = Some(WallRun {
                link: at,
                stride: 1,
                len: 1,
                dir: l.dir,
                cell: l.cell,
                target: l.target,
            });
        }
        for r in open.into_iter().flatten() {
            plan.close(r);
        }
        plan.links = checked;
        plan
    }

    pub fn as_slice(&self) -> &[Link] {
        self.links.as_slice()
    }

    /// Keeps `r` as a run, or hands its links to the link-by-link path when it is short.
    fn close(&mut self, r: WallRun) {
        if r.len >= MIN_WALL_RUN {
            self.runs.push(r);
        } else {
            self.rest.extend((0..r.len).map(|j| r.link + j * r.stride));
        }
    }

    /// How many links the runs take.
    pub fn links_in_runs(&self) -> usize {
        self.runs.iter().map(|r| r.len as usize).sum()
    }
}

/// [`bounce_back_links`] of the links `links` arranges: the same populations and forces, with
/// each run of half-way links at rest a copy. For such a link the formula of q >= 1/2 is
/// g_i* / 1 + 0 g_k* - 0 = g_i*, which the run stores as it is (it can differ only in the sign
/// of a zero, where g_i* is a zero); on the 16 x 16 array's walls
/// (2.3 million links, all in runs) the link-by-link path spent two divisions, a load of g_k* and
/// of the link's 32 bytes on each.
pub fn bounce_back_fixed_links<T: Real, S: Slots>(
    grid: &Grid,
    links: &FixedLinks,
    solid: &[bool],
    g: &mut [T],
    slots: &S,
    forces: &mut [LinkForce],
    rho0: T,
) {
    let all = links.as_slice();
    check_fixed_inputs(grid, all.len(), forces.len(), solid, g.len(), slots);
    let plan = links;
    let ptr = SharedMut::new(g.as_mut_ptr());
    let force_ptr = SharedMut::new(forces.as_mut_ptr());
    plan.runs.par_iter().for_each(|r| {
        let i = r.dir as usize;
        let k = OPPOSITE[i];
        let ci = C[i].map(|v| v as f64);
        for j in 0..r.len {
            let cell = (r.cell + j) as usize;
            let at = (r.link + j * r.stride) as usize;
            let f = if solid[cell] {
                [0.0; 4]
            } else {
                // SAFETY: as in `bounce_back_links`: the run's links are checked fixed links
                // (`FixedLinks::new` made the run from them, link `at` from `cell` into
                // `target + j`), each reading its fluid cell and writing its own target slot.
                let target = (r.target + j) as usize;
                let gi = unsafe { *ptr.get().add(slots.at_neighbour(i, cell, target)) };
                unsafe { *ptr.get().add(slots.at_neighbour(k, target, cell)) = gi };
                let m = (gi + gi).as_f64();
                [
                    (m * ci[0]) as f32,
                    (m * ci[1]) as f32,
                    (m * ci[2]) as f32,
                    0.0,
                ]
            };
            // SAFETY: `FixedLinks::new` puts every link in one run or in the rest, once, so
            // `at` indexes the links (as many as the forces, asserted above) and is written by
            // this task alone.
            unsafe { *force_ptr.get().add(at) = f };
        }
    });
    plan.rest.par_iter().with_min_len(1024).for_each(|&at| {
        // SAFETY: the link is one of the checked fixed links (`FixedLinks::new` keeps them), on
        // the lattice checked above, and in the rest once.
        let f = unsafe { fixed_link(&all[at as usize], solid, ptr, slots, rho0) };
        // SAFETY: as above.
        unsafe { *force_ptr.get().add(at as usize) = f };
    });
}

/// The moving links, in two phases: all reflected populations into `reflected` (reused between
/// steps), then stored into their targets.
pub fn bounce_back_moving_links<T: Real, S: Slots>(
    grid: &Grid,
    links: &CheckedLinks,
    g: &mut [T],
    slots: &S,
    reflected: &mut Vec<T>,
    forces: &mut [LinkForce],
    rho0: T,
) {
    let links = links.as_slice();
    assert_eq!(forces.len(), links.len(), "one force slot per link");
    assert_slots(grid, g.len(), slots);
    reflected.resize(links.len(), T::zero());
    {
        let g: &[T] = g;
        let value = |k: usize| g[k];
        links
            .par_chunks(DENSITY_RUN)
            .zip(reflected.par_chunks_mut(DENSITY_RUN))
            .zip(forces.par_chunks_mut(DENSITY_RUN))
            .for_each(|((links, reflected), forces)| {
                let mut known = RecentDensities::new();
                for (j, ((link, r), f)) in links.iter().zip(reflected).zip(forces).enumerate() {
                    // The cell of the link DENSITY_AHEAD on, unless its density is kept: its 19
                    // populations lie in 19 arrays, most of them far from the caches.
                    if let Some(ahead) = links.get(j + DENSITY_AHEAD)
                        && !known.holds(ahead.cell)
                    {
                        for k in slots.of_cell(ahead.cell as usize) {
                            prefetch_line(&g[k]);
                        }
                    }
                    let sum = || density_deviation_of(value, slots, link.cell);
                    let drho = || known.of(link.cell, sum);
                    let upstream_fluid = link.upstream != NO_UPSTREAM;
                    (*r, *f) = reflect(link, upstream_fluid, slots, value, drho, rho0);
                }
            });
    }
    // Stored in parallel as well (serially, the scattered stores of the 16 x 16 array's 848,000
    // links took 12 ms a step).
    let ptr = SharedMut::new(g.as_mut_ptr());
    links
        .par_iter()
        .zip(reflected.par_iter())
        .with_min_len(8192)
        .for_each(|(link, r)| {
            let k = OPPOSITE[link.dir as usize];
            let target = slots.at_neighbour(k, link.target as usize, link.cell as usize);
            // SAFETY: checked moving links have distinct (cell, direction) pairs, so distinct
            // target slots (target, opposite direction), each written by one link alone; every
            // read of the lattice happened in the phase above; indices were range-checked with
            // the links.
            unsafe { *ptr.get().add(target) = *r };
        });
}

/// How many links ahead the reflection phase asks for the populations of a link's cell: on the
/// 16 x 16 array's 840,000 moving links, the links' stage went from 31.0-32.0 to 28.5-29.5 ms a
/// step (two threads, two alternated runs each).
const DENSITY_AHEAD: usize = 8;

/// Moving links per task of the reflection phase; each task keeps its own [`RecentDensities`].
const DENSITY_RUN: usize = 2048;

/// The density deviations of the cells most recently asked for, in a direct-mapped table of
/// [`DENSITY_SLOTS`] entries keyed by cell: a cell beside a moving surface has several
/// links, mostly close together in the list (it follows the surface's triangles), and each would
/// otherwise load the cell's 19 populations from 19 arrays again. A value found here is the one
/// the sum gave for that cell, so the result is the same to the bit.
struct RecentDensities<T> {
    cells: [u32; DENSITY_SLOTS],
    drho: [T; DENSITY_SLOTS],
}

/// Entries of [`RecentDensities`].
const DENSITY_SLOTS: usize = 64;

impl<T: Real> RecentDensities<T> {
    fn new() -> Self {
        RecentDensities {
            // No link has cell u32::MAX: a grid of 2^32 cells is far past what the memory
            // check admits.
            cells: [u32::MAX; DENSITY_SLOTS],
            drho: [T::zero(); DENSITY_SLOTS],
        }
    }

    /// Whether the table holds the density deviation of `cell`.
    #[inline(always)]
    fn holds(&self, cell: u32) -> bool {
        self.cells[cell as usize % DENSITY_SLOTS] == cell
    }

    /// The density deviation of `cell`, from the table or else from `sum` (then kept).
    #[inline(always)]
    fn of(&mut self, cell: u32, sum: impl FnOnce() -> T) -> T {
        let k = cell as usize % DENSITY_SLOTS;
        if self.cells[k] != cell {
            self.cells[k] = cell;
            self.drho[k] = sum();
        }
        self.drho[k]
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::fluid::boundary::MovingLinkChecker;
    use crate::fluid::cpu::TestRng;
    use crate::fluid::cpu::in_place::Aligned;

    /// The fixed links in runs give, to the bit, the populations and forces of the link-by-link
    /// path: on a channel between two flat walls (runs) with an obstacle (q < 1/2) and a moving
    /// lid (the link-by-link path), with two link cells covered by a body (zero force, nothing
    /// written), one of them inside a run. The populations are random and non-zero, so a run that
    /// read or wrote the wrong slot, or credited the wrong link, changes the result.
    #[test]
    fn fixed_links_in_runs_are_the_links_one_by_one() {
        let grid = Grid::new(20, 6, 5);
        let n = grid.cells();
        let mut fixed = vec![false; n];
        for x in 0..20 {
            for y in 0..6 {
                fixed[grid.index(x, y, 0)] = true;
                fixed[grid.index(x, y, 4)] = true;
            }
        }
        fixed[grid.index(9, 3, 2)] = true;
        let mut links = Vec::new();
        for cell in 0..n {
            if fixed[cell] {
                continue;
            }
            for (i, c) in C.iter().enumerate().skip(1) {
                let [target, up] = grid.neighbours(cell, *c);
                if !fixed[target] {
                    continue;
                }
                let (q, u) = match grid.coords(target)[2] {
                    0 => (0.5, [0.0; 3]),
                    4 => (0.5, [0.02, 0.0, 0.0]),
                    _ => (0.3, [0.0; 3]),
                };
                links.push(Link {
                    cell: cell as u32,
                    dir: i as u32,
                    upstream: if fixed[up] { NO_UPSTREAM } else { up as u32 },
                    target: target as u32,
                    wall_velocity: u,
                    q,
                });
            }
        }
        let checked = crate::fluid::boundary::check_fixed_links(&grid, &fixed, &links)
            .expect("valid fixed links");
        let arranged = FixedLinks::new(checked.clone());
        let bottom = links
            .iter()
            .filter(|l| grid.coords(l.target as usize)[2] == 0);
        assert!(
            arranged.links_in_runs() * 10 >= bottom.count() * 9,
            "the bottom wall's links are in runs: {} of {}",
            arranged.links_in_runs(),
            links.len()
        );
        let mut solid = fixed.clone();
        solid[grid.index(7, 2, 1)] = true;
        solid[grid.index(9, 3, 3)] = true;
        let mut rng = TestRng(5);
        // Runs apart by the backend's stride, so that the padding after each run is there too.
        let stride = crate::fluid::cpu::direction_stride(n);
        let g0: Vec<f64> = (0..Q * stride)
            .map(|_| 0.01 + 0.02 * rng.uniform())
            .collect();
        let slots = Aligned::new(grid, stride);
        let (mut want, mut got) = (g0.clone(), g0);
        let mut want_f = vec![[1.0f32; 4]; links.len()];
        let mut got_f = vec![[2.0f32; 4]; links.len()];
        bounce_back_links(&grid, &checked, &solid, &mut want, &slots, &mut want_f, 1.0);
        bounce_back_fixed_links(&grid, &arranged, &solid, &mut got, &slots, &mut got_f, 1.0);
        let bits = |f: &[[f32; 4]]| f.iter().map(|v| v.map(f32::to_bits)).collect::<Vec<_>>();
        assert_eq!(bits(&got_f), bits(&want_f), "forces");
        let differing = got
            .iter()
            .zip(&want)
            .filter(|(a, b)| a.to_bits() != b.to_bits())
            .count();
        assert_eq!(differing, 0, "{differing} populations differ");
    }

    /// The moving links with the densities of recent cells reused give, to the bit, the lattice
    /// and forces of every link summing its own cell's density: with densities kept and found,
    /// and with cells that evict each other from the table. Every wall moves, so every link needs
    /// the density, and the lattice is random, so a density taken from another cell changes the
    /// reflected value.
    #[test]
    fn reused_densities_give_each_link_its_own_cells_density() {
        let grid = Grid::new(16, 12, 20);
        let n = grid.cells();
        let mut rng = TestRng(7);
        let stride = crate::fluid::cpu::direction_stride(n);
        let g0: Vec<f64> = (0..Q * stride)
            .map(|_| 0.02 * (rng.uniform() - 0.5))
            .collect();
        // Groups of three cells, 64 apart, so that all three share one slot of the table: each
        // group's links go direction by direction through its cells, and every lookup after the
        // first evicts the one before, while the groups of cells that do not collide
        // (`spread` 1) find the densities of their earlier links kept.
        let mut used = vec![false; n];
        let mut links = Vec::new();
        for k in 0..400 {
            let spread = if k % 2 == 0 { 64 } else { 1 };
            let first = (k * 37) % (n - 2 * spread);
            let group = [first, first + spread, first + 2 * spread];
            if group.iter().any(|&c| used[c]) {
                continue;
            }
            for &c in &group {
                used[c] = true;
            }
            for d in [1usize, 4, 8, 11, 16] {
                for &cell in &group {
                    let c = C[d];
                    let up = grid.offset(cell, [-c[0], -c[1], -c[2]]);
                    links.push(Link {
                        cell: cell as u32,
                        dir: d as u32,
                        upstream: if rng.uniform() < 0.8 {
                            up as u32
                        } else {
                            NO_UPSTREAM
                        },
                        target: grid.offset(cell, c) as u32,
                        wall_velocity: [0.01, -0.02, 0.015]
                            .map(|v| (v * (rng.uniform() + 0.5)) as f32),
                        q: (0.05 + 0.95 * rng.uniform()) as f32,
                    });
                }
            }
        }
        assert!(
            links.len() > 2 * DENSITY_RUN,
            "the links span several tasks"
        );
        let solid = vec![false; n];
        let mut checked = CheckedLinks::default();
        MovingLinkChecker::default()
            .check(&grid, &solid, &links, &mut checked)
            .expect("valid moving links");
        let slots = Aligned::new(grid, stride);

        let mut g = g0.clone();
        let mut reflected = Vec::new();
        let mut forces = vec![[0.0f32; 4]; links.len()];
        bounce_back_moving_links(
            &grid,
            &checked,
            &mut g,
            &slots,
            &mut reflected,
            &mut forces,
            1.0,
        );

        let mut want = g0.clone();
        let read = |i: usize, cell: u32| g0[slots.at(i, cell as usize)];
        for (k, link) in links.iter().enumerate() {
            let drho = || density_deviation(read, link.cell);
            let value = |k: usize| g0[k];
            let (r, f) = reflect(link, link.upstream != NO_UPSTREAM, &slots, value, drho, 1.0);
            assert_eq!(
                f.map(f32::to_bits),
                forces[k].map(f32::to_bits),
                "force of link {k}"
            );
            want[slots.at(OPPOSITE[link.dir as usize], link.target as usize)] = r;
        }
        let differing = g
            .iter()
            .zip(&want)
            .filter(|(a, b)| a.to_bits() != b.to_bits())
            .count();
        assert_eq!(differing, 0, "{differing} populations differ");
    }
}
