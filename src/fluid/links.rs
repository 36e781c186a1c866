//! The solid mask and the wall links of a fixed geometry: walls on the faces of the box and fixed
//! obstacles (shapes). Moving solids build their links in `coupling` with the same [`Link`] record.
//!
//! Layout convention: the scene's box of n cells along an axis has nodes at 1/2, 3/2, ..., n - 1/2.
//! An axis with walls gets one extra solid layer on each side of the lattice to hold the reflected
//! populations of the wall links; the wall planes then sit exactly half-way, at 0 and n (q = 1/2).

use super::geometry::Shape;
use super::{Grid, Link, NO_UPSTREAM};
use crate::lattice::{C, Q};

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
/// (fluid cell, direction) whose neighbour is solid.
pub fn build_static_walls(layout: &Layout, shapes: &[Shape]) -> StaticWalls {
    let grid = layout.grid;
    let n = grid.cells();
    let inside = |cell: usize| -> Option<usize> {
        let p = layout.position(cell);
        shapes
            .iter()
            .position(|s| s.contains(layout.nearest_image(p, s.anchor())))
    };
    let solid: Vec<bool> = (0..n)
        .map(|c| layout.face_of(c).is_some() || inside(c).is_some())
        .collect();
    let mut links = Vec::new();
    let mut owner = Vec::new();
    for cell in 0..n {
        if solid[cell] {
            continue;
        }
        for (i, c) in C.iter().enumerate().skip(1) {
            let target = grid.offset(cell, *c);
            if !solid[target] {
                continue;
            }
            let up = grid.offset(cell, [-c[0], -c[1], -c[2]]);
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
