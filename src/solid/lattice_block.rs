//! A block of cubic lattice-spring cells: nodes on a simple cubic grid, each joined to its 6
//! nearest and 12 next-nearest neighbours by springs of one constant k.
//!
//! With c = 0 this is the isotropic lattice spring model of the thesis (section 3.2): Lame
//! constants lambda = mu = k / dx, so Young's modulus E = 5k / (2 dx) and Poisson ratio 1/4.
//! Every spring has the full k, the surface ones included, as the thesis does. The block knows
//! nothing about where it sits or what is anchored; the cilium builder places and clamps it.

use glam::DVec3;

use super::{SolidError, SpringNetwork};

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

/// Builds a block with its first node at the origin and axes along x, y, z; every node has
/// mass `node_mass`, and none is anchored.
pub fn build_lattice_block(
    dims: [usize; 3],
    spacing: f64,
    stiffness: f64,
    node_mass: f64,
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
                network.add_node(x, node_mass, false)?;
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
                        network.add_spring(from, to, stiffness)?;
                    }
                }
            }
        }
    }
    Ok(LatticeBlock { network, ..block })
}
