//! A block of cubic lattice-spring cells: nodes on a simple cubic grid, each joined to its 6
//! nearest and 12 next-nearest neighbours by springs of one constant k.
//!
//! With c = 0 this is the isotropic lattice spring model of the thesis (section 3.2): Lame
//! constants lambda = mu = k / dx, so Young's modulus E = 5k / (2 dx) and Poisson ratio 1/4.
//! By default every spring has the full k and every node the full mass rho dx^3, surface ones
//! included, as the thesis does ([`SurfaceWeighting::Uniform`]); each node then acts like a cube
//! dx^3 centred on it, so a body is elastically and inertially about dx wider than its outer
//! nodes. [`SurfaceWeighting::CellShared`] instead assembles the block from identical cubic cells:
//! a spring gets k times the fraction of the cells that would share it in the bulk (4 for an edge,
//! 2 for a face diagonal) and a node the share of rho dx^3 of its cells (8 in the bulk), so the
//! body's extent is that of its outer nodes. The block knows nothing about where it sits or what
//! is anchored; the cilium builder places and clamps it.

use glam::DVec3;
use serde::Deserialize;

use super::{SolidError, SpringNetwork};

/// How springs and masses on the surface of a block are weighted.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum SurfaceWeighting {
    /// Full k and full rho dx^3 everywhere: the thesis's model.
    #[default]
    Uniform,
    /// Springs and masses in proportion to the cells that share them: an assembly of cubic cells.
    CellShared,
}

/// The spring constant that gives a cubic lattice of spacing `dx` Young's modulus `youngs_modulus`:
/// k = 2 E dx / 5.
pub fn lattice_spring_constant(youngs_modulus: f64, dx: f64) -> f64 {
    2.0 * youngs_modulus * dx / 5.0
}

/// A block of `dims[0] x dims[1] x dims[2]` nodes and the map from grid index to node.
#[derive(Clone, Debug)]
pub struct LatticeBlock {
    pub network: SpringNetwork,
    pub dims: [usize; 3],
    pub spacing: f64,
}

impl LatticeBlock {
    /// Node index of grid point (i, j, l); i runs fastest.
    pub fn node(&self, i: usize, j: usize, l: usize) -> usize {
        i + self.dims[0] * (j + self.dims[1] * l)
    }
}

/// Builds a block with its first node at the origin and axes along x, y, z; a bulk node has mass
/// `node_mass` and a bulk spring the constant `stiffness`, surface ones as `weighting` says; no
/// node is anchored.
pub fn build_lattice_block(
    dims: [usize; 3],
    spacing: f64,
    stiffness: f64,
    node_mass: f64,
    weighting: SurfaceWeighting,
) -> Result<LatticeBlock, SolidError> {
    if dims.iter().any(|&d| d < 2) {
        return Err(SolidError::InvalidSpec {
            what: "lattice block",
            reason: format!("{dims:?} nodes: every side needs at least 2 nodes"),
        });
    }
    if !(spacing.is_finite() && spacing > 0.0) {
        return Err(SolidError::InvalidSpec {
            what: "lattice spacing",
            reason: format!("{spacing} must be positive"),
        });
    }
    let mut network = SpringNetwork::new();
    let [nx, ny, nz] = dims;
    for l in 0..nz {
        for j in 0..ny {
            for i in 0..nx {
                let x = DVec3::new(i as f64, j as f64, l as f64) * spacing;
                let share = match weighting {
                    SurfaceWeighting::Uniform => 1.0,
                    SurfaceWeighting::CellShared => {
                        let cells =
                            |v: usize, n: usize| if v == 0 || v == n - 1 { 1.0 } else { 2.0 };
                        cells(i, nx) * cells(j, ny) * cells(l, nz) / 8.0
                    }
                };
                network.add_node(x, node_mass * share, false)?;
            }
        }
    }
    let block = LatticeBlock {
        network,
        dims,
        spacing,
    };
    let mut network = block.network.clone();
    // Half of the 18 neighbour offsets, so that each pair is joined once: 3 axial, 6 face diagonals.
    const OFFSETS: [[i64; 3]; 9] = [
        [1, 0, 0],
        [0, 1, 0],
        [0, 0, 1],
        [1, 1, 0],
        [1, -1, 0],
        [1, 0, 1],
        [1, 0, -1],
        [0, 1, 1],
        [0, 1, -1],
    ];
    let inside = |v: i64, n: usize| v >= 0 && v < n as i64;
    for l in 0..nz {
        for j in 0..ny {
            for i in 0..nx {
                for o in OFFSETS {
                    let (a, b, c) = (i as i64 + o[0], j as i64 + o[1], l as i64 + o[2]);
                    if inside(a, nx) && inside(b, ny) && inside(c, nz) {
                        let from = block.node(i, j, l);
                        let to = block.node(a as usize, b as usize, c as usize);
                        let share = match weighting {
                            SurfaceWeighting::Uniform => 1.0,
                            SurfaceWeighting::CellShared => cell_share([i, j, l], o, dims),
                        };
                        network.add_spring(from, to, stiffness * share)?;
                    }
                }
            }
        }
    }
    Ok(LatticeBlock { network, ..block })
}

/// Fraction of its bulk cells that the spring from grid point `p` along offset `o` has inside a
/// block of `dims` nodes: an edge lies in up to 4 cells, a face diagonal in up to 2.
fn cell_share(p: [usize; 3], o: [i64; 3], dims: [usize; 3]) -> f64 {
    // Along an axis the spring spans, the cell's lower corner is fixed by the spring; along an
    // axis it does not span, the cell can lie on either side if the spring is interior there.
    let mut cells = 1.0;
    let mut bulk = 1.0;
    for a in 0..3 {
        if o[a] == 0 {
            bulk *= 2.0;
            let inner = p[a] > 0 && p[a] < dims[a] - 1;
            cells *= if inner { 2.0 } else { 1.0 };
        }
    }
    cells / bulk
}
