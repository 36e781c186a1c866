//! CPU twin of shaders/bounce_back_links.wgsl: interpolated bounce-back on every wall link and the
//! momentum-exchange force of each link.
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

use super::{Real, SharedMut};
use crate::fluid::{FluidError, Grid, Link, LinkForce, NO_UPSTREAM};
use crate::lattice::{C, OPPOSITE, Q, W};
use rayon::prelude::*;

pub fn bounce_back_links<T: Real>(
    grid: &Grid,
    links: &[Link],
    g: &mut [T],
    forces: &mut [LinkForce],
    rho0: T,
) {
    let n = grid.cells();
    assert_eq!(forces.len(), links.len(), "one force slot per link");
    let ptr = SharedMut::new(g.as_mut_ptr());
    links
        .par_iter()
        .zip(forces.par_iter_mut())
        .for_each(|(link, force)| {
            // SAFETY: links read only fluid cells and write only slot k of their own solid target, and
            // no two links share a (target, k) pair (x_f = target - c_i is unique), so reads and
            // writes never alias.
            let read = |i: usize, cell: u32| unsafe { *ptr.get().add(i * n + cell as usize) };
            let c = link.cell;
            let i = link.dir as usize;
            let k = OPPOSITE[i];
            let mut drho = T::zero();
            for d in 0..Q {
                drho = drho + read(d, c);
            }
            let rho = rho0 + drho;
            let ci = C[i];
            let cu = T::of(ci[0] as f64) * T::of(link.wall_velocity[0] as f64)
                + T::of(ci[1] as f64) * T::of(link.wall_velocity[1] as f64)
                + T::of(ci[2] as f64) * T::of(link.wall_velocity[2] as f64);
            let w = T::of(W[i]);
            let q = T::of(link.q as f64);
            let half = T::of(0.5);
            let two = T::of(2.0);
            let gi = read(i, c);
            let reflected = if q < half {
                let upstream = if link.upstream == NONE_UPSTREAM {
                    gi
                } else {
                    read(i, link.upstream)
                };
                let q_eff = if link.upstream == NONE_UPSTREAM {
                    half
                } else {
                    q
                };
                two * q_eff * gi + (T::one() - two * q_eff) * upstream - T::of(6.0) * w * rho * cu
            } else {
                let gk = read(k, c);
                gi / (two * q) + (two * q - T::one()) / (two * q) * gk
                    - T::of(3.0) * w * rho * cu / q
            };
            // SAFETY: see above; the target slot is owned by this link alone.
            unsafe { *ptr.get().add(k * n + link.target as usize) = reflected };
            // Momentum carried into the wall by g_i* and back out by the reflected population; see the
            // module comment for why the ambient term is at rho_0 and so drops out of the deviations.
            let m = (gi + reflected).as_f64();
            *force = [
                (m * ci[0] as f64) as f32,
                (m * ci[1] as f64) as f32,
                (m * ci[2] as f64) as f32,
                0.0,
            ];
        });
}

const NONE_UPSTREAM: u32 = NO_UPSTREAM;

/// Checks that every link is consistent with the lattice and the solid mask, so that the kernels
/// (which trust their input) never write out of bounds or into a fluid cell.
pub fn validate(grid: &Grid, solid: &[bool], links: &[Link]) -> Result<(), FluidError> {
    let n = grid.cells();
    let bad = |index: usize, reason: String| Err(FluidError::BadLink { index, reason });
    for (index, l) in links.iter().enumerate() {
        if l.cell as usize >= n || (l.dir as usize) == 0 || l.dir as usize >= Q {
            return bad(
                index,
                format!("cell {} or direction {} out of range", l.cell, l.dir),
            );
        }
        if solid[l.cell as usize] {
            return bad(index, format!("cell {} is solid", l.cell));
        }
        let c = C[l.dir as usize];
        let target = grid.offset(l.cell as usize, c);
        if l.target as usize != target || !solid[target] {
            return bad(
                index,
                format!("target {} should be the solid cell {target}", l.target),
            );
        }
        if l.upstream != NO_UPSTREAM {
            let up = grid.offset(l.cell as usize, [-c[0], -c[1], -c[2]]);
            if l.upstream as usize != up || solid[up] {
                return bad(
                    index,
                    format!("upstream {} should be the fluid cell {up}", l.upstream),
                );
            }
        }
        if !(l.q > 0.0 && l.q <= 1.0) {
            return bad(index, format!("q = {} must lie in (0, 1]", l.q));
        }
        if !l.wall_velocity.iter().all(|v| v.is_finite()) {
            return bad(index, "wall velocity is not finite".into());
        }
    }
    Ok(())
}
