//! CPU twin of shaders/stream_collide.wgsl: the fused pull-stream and collide of every fluid cell.
//!
//! Cell x gathers g_i(x - c_i) from the post-collision lattice of the last step (solid neighbours
//! hold the reflected populations that `bounce_back_links` put there), collides, and stores the
//! result in the other lattice. Solid cells are left untouched. Parallel over (y, z) rows.

use super::collide::{Relaxation, collide};
use super::{Real, SharedMut};
use crate::fluid::Grid;
use crate::lattice::{C, Q};
use rayon::prelude::*;

pub fn stream_collide<T: Real>(
    grid: &Grid,
    solid: &[bool],
    src: &[T],
    dst: &mut [T],
    relax: &Relaxation,
    rho0: T,
    force: [T; 3],
) {
    let (nx, ny, nz) = (grid.nx, grid.ny, grid.nz);
    let n = grid.cells();
    assert_eq!(
        src.len(),
        Q * n,
        "source lattice should hold 19 populations per cell"
    );
    assert_eq!(
        dst.len(),
        Q * n,
        "destination lattice should hold 19 populations per cell"
    );
    let out = SharedMut::new(dst.as_mut_ptr());
    (0..ny * nz).into_par_iter().for_each(|row| {
        let y = row % ny;
        let z = row / ny;
        // Row start of the source of each direction, wrapped periodically in y and z.
        let mut src_row = [0usize; Q];
        for i in 0..Q {
            let sy = (y as i64 - C[i][1] as i64).rem_euclid(ny as i64) as usize;
            let sz = (z as i64 - C[i][2] as i64).rem_euclid(nz as i64) as usize;
            src_row[i] = nx * (sy + ny * sz);
        }
        let base = nx * row;
        let mut g = [T::zero(); Q];
        for x in 0..nx {
            let cell = base + x;
            if solid[cell] {
                continue;
            }
            for i in 0..Q {
                let sx = match C[i][0] {
                    1 => {
                        if x == 0 {
                            nx - 1
                        } else {
                            x - 1
                        }
                    }
                    -1 => {
                        if x + 1 == nx {
                            0
                        } else {
                            x + 1
                        }
                    }
                    _ => x,
                };
                g[i] = src[i * n + src_row[i] + sx];
            }
            collide(&mut g, relax, rho0, force);
            for (i, v) in g.iter().enumerate() {
                // SAFETY: each cell index is written by exactly one row task.
                unsafe { *out.get().add(i * n + cell) = *v };
            }
        }
    });
}
