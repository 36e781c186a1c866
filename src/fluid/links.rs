//! The solid mask and the wall links of a fixed geometry: walls on the faces of the box and fixed
//! obstacles (shapes). Moving solids build their links in `coupling` with the same [`Link`] record.
//!
//! Layout convention: the scene's box of n cells along an axis has nodes at 1/2, 3/2, ..., n - 1/2.
//! An axis with walls gets one extra solid layer on each side of the lattice to hold the reflected
//! populations of the wall links; the wall planes then sit exactly half-way, at 0 and n (q = 1/2).

use super::geometry::Shape;
use super::{Grid, Link, NO_UPSTREAM};
use crate::lattice::{C, Q};
use rayon::prelude::*;

/// How the scene's box maps onto the lattice.
#[derive(Clone, Debug, PartialEq)]
pub struct Layout {
    /// The lattice, solid layers included.
    pub grid: Grid,
    /// The scene's box size in cells.
    pub size: [usize; 3],
    /// Whether each axis is periodic (otherwise it is walled on both faces).
    pub periodic: [bool; 3],
    /// Velocity of the wall on the low and high face of each walled axis.
    pub wall_velocity: [[[f64; 3]; 2]; 3],
}

impl Layout {
    pub fn new(size: [usize; 3], periodic: [bool; 3], wall_velocity: [[[f64; 3]; 2]; 3]) -> Self {
        let pad = |a: usize| if periodic[a] { 0 } else { 2 };
        let grid = Grid::new(size[0] + pad(0), size[1] + pad(1), size[2] + pad(2));
        Self {
            grid,
            size,
            periodic,
            wall_velocity,
        }
    }

    fn pad(&self, a: usize) -> usize {
        if self.periodic[a] { 0 } else { 1 }
    }

    /// Scene position of the node of a lattice cell.
    pub fn position(&self, cell: usize) -> [f64; 3] {
        let c = self.grid.coords(cell);
        [0, 1, 2].map(|a| c[a] as f64 - self.pad(a) as f64 + 0.5)
    }

    /// Lattice cell of box cell (i, j, k) of the scene.
    pub fn cell_of(&self, ijk: [usize; 3]) -> usize {
        self.grid.index(
            ijk[0] + self.pad(0),
            ijk[1] + self.pad(1),
            ijk[2] + self.pad(2),
        )
    }

    /// Lattice cell of the node of box cell `ijk`, given as unwrapped integers: periodic axes wrap,
    /// and a cell beyond a walled face (inside the wall) is `None`.
    pub fn cell_at(&self, ijk: [i64; 3]) -> Option<usize> {
        let mut c = [0usize; 3];
        for a in 0..3 {
            let n = self.size[a] as i64;
            c[a] = if self.periodic[a] {
                super::wrap(ijk[a], n as usize)
            } else if (0..n).contains(&ijk[a]) {
                ijk[a] as usize
            } else {
                return None;
            };
        }
        Some(self.cell_of(c))
    }

    /// Which face wall a lattice cell belongs to, if any: (axis, 0 for low or 1 for high).
    pub fn face_of(&self, cell: usize) -> Option<(usize, usize)> {
        let c = self.grid.coords(cell);
        let dims = [self.grid.nx, self.grid.ny, self.grid.nz];
        (0..3).find_map(|a| {
            if self.periodic[a] {
                None
            } else if c[a] == 0 {
                Some((a, 0))
            } else if c[a] == dims[a] - 1 {
                Some((a, 1))
            } else {
                None
            }
        })
    }

    /// The point nearest `anchor` among the periodic images of `p`.
    pub fn nearest_image(&self, p: [f64; 3], anchor: [f64; 3]) -> [f64; 3] {
        [0, 1, 2].map(|a| {
            if self.periodic[a] {
                let l = self.size[a] as f64;
                p[a] - l * ((p[a] - anchor[a]) / l).round()
            } else {
                p[a]
            }
        })
    }
}

/// A fixed geometry turned into what a fluid backend needs.
#[derive(Clone, Debug)]
pub struct StaticWalls {
    pub solid: Vec<bool>,
    pub links: Vec<Link>,
    /// For each link, the obstacle it belongs to (`None` for a face wall), to add up forces per body.
    pub owner: Vec<Option<usize>>,
}

/// Builds the solid mask (face layers and every node inside an obstacle) and one link for every
/// (fluid cell, direction) whose neighbour is solid, in cell order and direction order.
///
/// Both passes go row by row (x lines) in parallel, and a cell's neighbours come from its
/// coordinates, with the wrap of [`super::wrap`]; a row with no solid cell in it or in the rows
/// around it is skipped whole. On the 16 x 16 array (23 million cells) the serial pass over the
/// cells, with two integer divisions for each of 18 neighbours of every cell, took 8 of the 20 s
/// of CPU time a one-step run took. The rows' links are joined in row order, so the list is the
/// one the serial pass made.
pub fn build_static_walls(layout: &Layout, shapes: &[Shape]) -> StaticWalls {
    let grid = layout.grid;
    let (nx, ny) = (grid.nx, grid.ny);
    let rows = grid.ny * grid.nz;
    let inside = |cell: usize| -> Option<usize> {
        let p = layout.position(cell);
        shapes
            .iter()
            .position(|s| s.contains(layout.nearest_image(p, s.anchor())))
    };
    let mut solid = vec![false; grid.cells()];
    if nx > 0 {
        solid
            .par_chunks_mut(nx)
            .enumerate()
            .for_each(|(row, flags)| {
                for (x, flag) in flags.iter_mut().enumerate() {
                    let c = row * nx + x;
                    *flag = layout.face_of(c).is_some() || inside(c).is_some();
                }
            });
    }
    let solid = solid;
    // A row gets links only if it or one of the eight rows around it holds a solid cell: in a
    // box walled on one axis, all but the two rows next to each wall skip the test of every cell.
    let row_solid: Vec<bool> = (0..rows)
        .into_par_iter()
        .map(|row| solid[row * nx..(row + 1) * nx].contains(&true))
        .collect();
    let near_solid = |y: usize, z: usize| {
        (-1..=1).any(|dz: i64| {
            (-1..=1).any(|dy: i64| {
                let (y, z) = (
                    super::wrap(y as i64 + dy, ny),
                    super::wrap(z as i64 + dz, grid.nz),
                );
                row_solid[y + ny * z]
            })
        })
    };
    let row_links = |row: usize| -> (Vec<Link>, Vec<Option<usize>>) {
        let (y, z) = (row % ny, row / ny);
        let mut links = Vec::new();
        let mut owner = Vec::new();
        if !near_solid(y, z) {
            return (links, owner);
        }
        for x in 0..nx {
            let cell = grid.index(x, y, z);
            if solid[cell] {
                continue;
            }
            let step = |d: [i32; 3]| {
                grid.index(
                    super::wrap(x as i64 + d[0] as i64, nx),
                    super::wrap(y as i64 + d[1] as i64, ny),
                    super::wrap(z as i64 + d[2] as i64, grid.nz),
                )
            };
            for (i, c) in C.iter().enumerate().skip(1) {
                let target = step(*c);
                debug_assert_eq!(target, grid.offset(cell, *c));
                if !solid[target] {
                    continue;
                }
                let up = step([-c[0], -c[1], -c[2]]);
                let upstream = if solid[up] { NO_UPSTREAM } else { up as u32 };
                let (q, velocity, who) = match layout.face_of(target) {
                    Some((axis, side)) if inside(target).is_none() => {
                        (0.5, layout.wall_velocity[axis][side], None)
                    }
                    _ => {
                        let k = inside(target).expect("a solid non-face cell lies in an obstacle");
                        let from = layout.nearest_image(layout.position(cell), shapes[k].anchor());
                        let to = [
                            from[0] + c[0] as f64,
                            from[1] + c[1] as f64,
                            from[2] + c[2] as f64,
                        ];
                        (
                            shapes[k].crossing(from, to).unwrap_or(0.5),
                            [0.0; 3],
                            Some(k),
                        )
                    }
                };
                links.push(Link {
                    cell: cell as u32,
                    dir: i as u32,
                    upstream,
                    target: target as u32,
                    wall_velocity: velocity.map(|v| v as f32),
                    q: q as f32,
                });
                owner.push(who);
            }
        }
        (links, owner)
    };
    let per_row: Vec<(Vec<Link>, Vec<Option<usize>>)> =
        (0..rows).into_par_iter().map(row_links).collect();
    let total: usize = per_row.iter().map(|(l, _)| l.len()).sum();
    let mut links = Vec::with_capacity(total);
    let mut owner = Vec::with_capacity(total);
    for (l, o) in per_row {
        links.extend(l);
        owner.extend(o);
    }
    debug_assert!(links.iter().all(|l| (l.dir as usize) < Q));
    StaticWalls {
        solid,
        links,
        owner,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The row-parallel build gives the serial definition's mask and links, in its order: every
    /// (fluid cell, direction) whose neighbour (by `Grid::offset`) is solid, cell by cell, on a
    /// box walled on y and periodic on x and z, with a sphere across the periodic x boundary and
    /// a cylinder, so that face links, obstacle links, wrapped neighbours and cells without an
    /// upstream all occur.
    #[test]
    fn the_row_parallel_build_is_the_serial_definition() {
        let layout = Layout::new([23, 17, 19], [true, false, true], [[[0.0; 3]; 2]; 3]);
        let shapes = [
            Shape::Sphere {
                center: [1.0, 8.0, 9.5],
                radius: 4.3,
            },
            Shape::Cylinder {
                point: [14.0, 0.0, 6.0],
                axis: [0.0, 1.0, 0.0],
                radius: 2.2,
            },
        ];
        let got = build_static_walls(&layout, &shapes);
        let grid = layout.grid;
        let inside = |cell: usize| {
            let p = layout.position(cell);
            shapes
                .iter()
                .position(|s| s.contains(layout.nearest_image(p, s.anchor())))
        };
        let solid: Vec<bool> = (0..grid.cells())
            .map(|c| layout.face_of(c).is_some() || inside(c).is_some())
            .collect();
        assert_eq!(got.solid, solid);
        let mut want = Vec::new();
        for cell in (0..grid.cells()).filter(|&c| !solid[c]) {
            for (i, c) in C.iter().enumerate().skip(1) {
                let target = grid.offset(cell, *c);
                if solid[target] {
                    let up = grid.offset(cell, [-c[0], -c[1], -c[2]]);
                    let upstream = if solid[up] { NO_UPSTREAM } else { up as u32 };
                    want.push((cell as u32, i as u32, target as u32, upstream));
                }
            }
        }
        let links: Vec<_> = got
            .links
            .iter()
            .map(|l| (l.cell, l.dir, l.target, l.upstream))
            .collect();
        assert_eq!(links, want);
        assert_eq!(got.owner.len(), want.len());
        let kinds = |f: &dyn Fn(&Link, &Option<usize>) -> bool| {
            got.links
                .iter()
                .zip(&got.owner)
                .filter(|(l, o)| f(l, o))
                .count()
        };
        assert!(kinds(&|_, o| o.is_none()) > 0, "face links");
        assert!(kinds(&|_, o| *o == Some(0)) > 0 && kinds(&|_, o| *o == Some(1)) > 0);
        assert!(
            kinds(&|l, _| l.upstream == NO_UPSTREAM) > 0,
            "links without upstream"
        );
        assert!(
            got.links.iter().any(|l| {
                let (a, b) = (grid.coords(l.cell as usize), grid.coords(l.target as usize));
                a[0].abs_diff(b[0]) > 1
            }),
            "links across the periodic x boundary"
        );
    }

    #[test]
    fn channel_walls_are_half_way_and_every_solid_neighbour_has_a_link() {
        let layout = Layout::new([4, 5, 3], [true, false, true], [[[0.0; 3]; 2]; 3]);
        let w = build_static_walls(&layout, &[]);
        // Each wall-adjacent fluid cell has 5 links into its wall: 4 x 3 cells on each of 2 walls.
        assert_eq!(w.links.len(), 2 * 4 * 3 * 5);
        assert!(w.links.iter().all(|l| l.q == 0.5));
        let p = layout.position(layout.cell_of([0, 0, 0]));
        assert_eq!(p, [0.5, 0.5, 0.5]);
    }
}
