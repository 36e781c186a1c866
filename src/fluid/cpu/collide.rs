//! CPU twin of the collision part of shaders/stream_collide.wgsl: one cell's 19 population
//! deviations in, the post-collision deviations out. Pure functions, no storage.
//!
//! Notation: g_i = f_i - w_i rho_0, drho = sum g_i, j = sum c_i g_i, rho = rho_0 + drho, and the
//! velocity is the Guo half-force one, u = (j + F/2) / rho.

use super::Real;
pub use crate::fluid::collision::Relaxation;
use crate::lattice::{C, OPPOSITE, Q, W};

/// Density deviation and momentum of a cell.
#[inline(always)]
pub fn moments<T: Real>(g: &[T; Q]) -> (T, [T; 3]) {
    let mut drho = T::zero();
    let mut j = [T::zero(); 3];
    for i in 0..Q {
        drho = drho + g[i];
        for a in 0..3 {
            if C[i][a] != 0 {
                j[a] = j[a] + T::of(C[i][a] as f64) * g[i];
            }
        }
    }
    (drho, j)
}

/// Equilibrium deviation g_i^eq = w_i [drho + rho (3 c.u + 4.5 (c.u)^2 - 1.5 u^2)].
#[inline(always)]
pub fn equilibrium<T: Real>(i: usize, drho: T, rho: T, u: [T; 3]) -> T {
    let cu = dot_c(i, u);
    let uu = u[0] * u[0] + u[1] * u[1] + u[2] * u[2];
    T::of(W[i]) * (drho + rho * (T::of(3.0) * cu + T::of(4.5) * cu * cu - T::of(1.5) * uu))
}

#[inline(always)]
fn dot_c<T: Real>(i: usize, v: [T; 3]) -> T {
    let c = C[i];
    T::of(c[0] as f64) * v[0] + T::of(c[1] as f64) * v[1] + T::of(c[2] as f64) * v[2]
}

/// Collides one cell in place. `rho0` is the rest density the deviations are taken from.
#[inline(always)]
pub fn collide<T: Real>(g: &mut [T; Q], relax: &Relaxation, rho0: T, force: [T; 3]) {
    match *relax {
        Relaxation::TwoRate {
            omega_plus,
            omega_minus,
        } => collide_two_rate(g, T::of(omega_plus), T::of(omega_minus), rho0, force),
        Relaxation::Ladd {
            lambda_shear,
            lambda_bulk,
        } => collide_ladd(g, T::of(lambda_shear), T::of(lambda_bulk), rho0, force),
    }
}

/// BGK / TRT with the Guo force split into its even and odd parts, each scaled by (1 - omega/2).
#[inline(always)]
pub fn collide_two_rate<T: Real>(g: &mut [T; Q], wp: T, wm: T, rho0: T, force: [T; 3]) {
    let half = T::of(0.5);
    let (drho, j) = moments(g);
    let rho = rho0 + drho;
    let u = [
        (j[0] + half * force[0]) / rho,
        (j[1] + half * force[1]) / rho,
        (j[2] + half * force[2]) / rho,
    ];
    let uf = u[0] * force[0] + u[1] * force[1] + u[2] * force[2];
    let fp = T::one() - half * wp;
    let fm = T::one() - half * wm;

    let e0 = equilibrium(0, drho, rho, u);
    g[0] = g[0] - wp * (g[0] - e0) + fp * T::of(W[0]) * (T::of(-3.0) * uf);

    let mut i = 1;
    while i < Q {
        let o = OPPOSITE[i];
        let ei = equilibrium(i, drho, rho, u);
        let eo = equilibrium(o, drho, rho, u);
        let gp = half * (g[i] + g[o]);
        let gm = half * (g[i] - g[o]);
        let ep = half * (ei + eo);
        let em = half * (ei - eo);
        let w = T::of(W[i]);
        let cu = dot_c(i, u);
        let cf = dot_c(i, force);
        let s_even = w * (T::of(-3.0) * uf + T::of(9.0) * cu * cf);
        let s_odd = w * T::of(3.0) * cf;
        let even = -wp * (gp - ep) + fp * s_even;
        let odd = -wm * (gm - em) + fm * s_odd;
        g[i] = g[i] + even + odd;
        g[o] = g[o] + even - odd;
        i += 2;
    }
}

/// The Ladd operator (thesis eqs. 14-15) with a Guo-type force: the post-collision state is rebuilt
/// from drho, j* = j + F and the relaxed second moment, so the kinetic modes come out zero.
#[inline(always)]
pub fn collide_ladd<T: Real>(g: &mut [T; Q], ls: T, lb: T, rho0: T, force: [T; 3]) {
    let half = T::of(0.5);
    let third = T::of(1.0 / 3.0);
    let (drho, j) = moments(g);
    // Second moment of the deviations: Pi - rho_0 c_s^2 I. Order xx, yy, zz, xy, xz, yz.
    let mut p = [T::zero(); 6];
    for i in 1..Q {
        let c = C[i];
        let v = g[i];
        if c[0] != 0 {
            p[0] = p[0] + v;
        }
        if c[1] != 0 {
            p[1] = p[1] + v;
        }
        if c[2] != 0 {
            p[2] = p[2] + v;
        }
        if c[0] * c[1] != 0 {
            p[3] = p[3] + T::of((c[0] * c[1]) as f64) * v;
        }
        if c[0] * c[2] != 0 {
            p[4] = p[4] + T::of((c[0] * c[2]) as f64) * v;
        }
        if c[1] * c[2] != 0 {
            p[5] = p[5] + T::of((c[1] * c[2]) as f64) * v;
        }
    }
    let rho = rho0 + drho;
    let u = [
        (j[0] + half * force[0]) / rho,
        (j[1] + half * force[1]) / rho,
        (j[2] + half * force[2]) / rho,
    ];
    let uu = [
        u[0] * u[0],
        u[1] * u[1],
        u[2] * u[2],
        u[0] * u[1],
        u[0] * u[2],
        u[1] * u[2],
    ];
    let uf = [
        T::of(2.0) * u[0] * force[0],
        T::of(2.0) * u[1] * force[1],
        T::of(2.0) * u[2] * force[2],
        u[0] * force[1] + u[1] * force[0],
        u[0] * force[2] + u[2] * force[0],
        u[1] * force[2] + u[2] * force[1],
    ];
    // Non-equilibrium stress, split into trace and traceless parts.
    let mut neq = [T::zero(); 6];
    for k in 0..6 {
        let iso = if k < 3 { drho * third } else { T::zero() };
        neq[k] = p[k] - iso - rho * uu[k];
    }
    let tr = neq[0] + neq[1] + neq[2];
    let tr_f = uf[0] + uf[1] + uf[2];
    let shear = T::one() + ls;
    let bulk = T::one() + lb;
    let shear_f = T::one() + half * ls;
    let bulk_f = T::one() + half * lb;
    // Post-collision second moment minus rho c_s^2 I.
    let mut post = [T::zero(); 6];
    for k in 0..6 {
        let (iso_n, iso_f) = if k < 3 {
            (tr * third, tr_f * third)
        } else {
            (T::zero(), T::zero())
        };
        post[k] = rho * uu[k]
            + shear * (neq[k] - iso_n)
            + bulk * iso_n
            + shear_f * (uf[k] - iso_f)
            + bulk_f * iso_f;
    }
    let post_tr = post[0] + post[1] + post[2];
    let js = [j[0] + force[0], j[1] + force[1], j[2] + force[2]];
    for i in 0..Q {
        let c = C[i];
        let cf = |a: usize| T::of(c[a] as f64);
        let pcc = post[0] * cf(0) * cf(0)
            + post[1] * cf(1) * cf(1)
            + post[2] * cf(2) * cf(2)
            + T::of(2.0)
                * (post[3] * cf(0) * cf(1) + post[4] * cf(0) * cf(2) + post[5] * cf(1) * cf(2));
        let cj = dot_c(i, js);
        g[i] = T::of(W[i]) * (drho + T::of(3.0) * cj + T::of(4.5) * pcc - T::of(1.5) * post_tr);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn random_state(seed: u64) -> [f64; Q] {
        let mut s = seed;
        let mut g = [0.0; Q];
        for (i, v) in g.iter_mut().enumerate() {
            s = s
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            let r = ((s >> 11) as f64) / ((1u64 << 53) as f64) - 0.5;
            *v = W[i] * (0.02 * r);
        }
        g
    }

    fn rel_ops() -> Vec<Relaxation> {
        vec![
            Relaxation::TwoRate {
                omega_plus: 1.3,
                omega_minus: 1.3,
            },
            Relaxation::TwoRate {
                omega_plus: 0.7,
                omega_minus: 1.6,
            },
            Relaxation::Ladd {
                lambda_shear: -1.2,
                lambda_bulk: -0.8,
            },
        ]
    }

    /// Collisions conserve mass exactly and change momentum by exactly the body force.
    #[test]
    fn collision_conserves_mass_and_adds_the_body_force_to_momentum() {
        let f = [1e-4, -2e-4, 3e-5];
        for op in rel_ops() {
            for seed in 0..20 {
                let mut g = random_state(seed);
                let (m0, j0) = moments(&g);
                collide(&mut g, &op, 1.0, f);
                let (m1, j1) = moments(&g);
                assert!((m1 - m0).abs() < 1e-16, "{op:?}: mass {m0} -> {m1}");
                for a in 0..3 {
                    assert!((j1[a] - j0[a] - f[a]).abs() < 1e-16, "{op:?}: momentum {a}");
                }
            }
        }
    }

    /// An equilibrium state is a fixed point of every operator without force.
    #[test]
    fn equilibrium_is_a_fixed_point() {
        let u = [0.03, -0.02, 0.01];
        let drho = 0.01;
        let rho = 1.0 + drho;
        let mut g = [0.0f64; Q];
        for (i, v) in g.iter_mut().enumerate() {
            *v = equilibrium(i, drho, rho, u);
        }
        for op in rel_ops() {
            let mut h = g;
            collide(&mut h, &op, 1.0, [0.0; 3]);
            for i in 0..Q {
                // The quadratic equilibrium lies in the span the Ladd operator rebuilds from (rho, j,
                // Pi), so all three must reproduce it to round-off.
                assert!(
                    (h[i] - g[i]).abs() < 1e-16,
                    "{op:?}: direction {i} {} vs {}",
                    h[i],
                    g[i]
                );
            }
        }
    }

    /// With lambda = lambda_v = -1, Ladd's operator is BGK with tau = 1 (thesis, after eq. 15).
    #[test]
    fn ladd_with_unit_eigenvalues_equals_bgk_tau_one() {
        for seed in 0..10 {
            let mut a = random_state(seed);
            let mut b = a;
            let f = [2e-5, 0.0, -1e-5];
            collide(
                &mut a,
                &Relaxation::Ladd {
                    lambda_shear: -1.0,
                    lambda_bulk: -1.0,
                },
                1.0,
                f,
            );
            collide(
                &mut b,
                &Relaxation::TwoRate {
                    omega_plus: 1.0,
                    omega_minus: 1.0,
                },
                1.0,
                f,
            );
            for i in 0..Q {
                assert!(
                    (a[i] - b[i]).abs() < 1e-15,
                    "direction {i}: {} vs {}",
                    a[i],
                    b[i]
                );
            }
        }
    }
}
