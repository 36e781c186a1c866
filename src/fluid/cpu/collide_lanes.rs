//! The operators of `collide.rs` applied to a chunk of `L` cells at once, for the chunked
//! `stream_collide`. Pure functions, no storage.
//!
//! Every function here is a line-by-line transcription of its scalar twin in `collide.rs`, with
//! each scalar statement turned into a loop over lanes and the loops over directions written out
//! (`each!`), so that C_i and w_i are constants and the compiler vectorises across lanes. The
//! operations and their order per lane are exactly the scalar ones (the dot products with c_i
//! are `collide::dot_c` itself), so a lane's result is bit for bit that of `collide::collide`. A change of the
//! physics goes into `collide.rs` (the twin of the WGSL shader) first and is then mirrored here;
//! the test tests/fluid_cpu_fast_path.rs compares the two.

use super::Real;
use super::collide::{
    LaddRates, TwoRateRates, TwoRateSource, TwoRateWeight, mrt_equilibrium_moments,
};
use crate::lattice::{C, CC, MOMENTS, MRT_BASIS, MRT_NORMS, MRT_ODD, OPPOSITE, Q, W};

/// One value per lane.
pub(crate) type Lanes<T, const L: usize> = [T; L];

/// One chunk of population deviations, direction-major like the lattice; `stream_collide` picks
/// the width `L`.
pub(crate) type Chunk<T, const L: usize> = [Lanes<T, L>; Q];

/// The array of `f(l)` over the lanes.
#[inline(always)]
fn lanes<T: Real, const L: usize>(f: impl Fn(usize) -> T) -> Lanes<T, L> {
    let mut r = [T::zero(); L];
    for l in 0..L {
        r[l] = f(l);
    }
    r
}

/// Twin of `collide::moments`.
#[inline(always)]
pub(crate) fn moments<T: Real, const L: usize>(g: &Chunk<T, L>) -> (Lanes<T, L>, [Lanes<T, L>; 3]) {
    let mut drho = [T::zero(); L];
    let mut j = [[T::zero(); L]; 3];
    each!(i {
        for l in 0..L {
            drho[l] = drho[l] + g[i][l];
        }
        for a in 0..3 {
            if C[i][a] != 0 {
                let c = T::of(C[i][a] as f64);
                for l in 0..L {
                    j[a][l] = j[a][l] + c * g[i][l];
                }
            }
        }
    });
    (drho, j)
}

/// `collide::dot_c` for one lane of a lane-wise vector.
#[inline(always)]
fn dot_c<T: Real, const L: usize>(i: usize, v: &[Lanes<T, L>; 3], l: usize) -> T {
    super::collide::dot_c(i, [v[0][l], v[1][l], v[2][l]])
}

/// `collide::dot_c` for a vector shared by all lanes.
#[inline(always)]
fn dot_c_uniform<T: Real>(i: usize, v: [T; 3]) -> T {
    super::collide::dot_c(i, v)
}

/// The Guo half-force velocity u = (j + F/2) / rho of every lane.
#[inline(always)]
fn velocity<T: Real, const L: usize>(
    j: &[Lanes<T, L>; 3],
    rho: &Lanes<T, L>,
    force: [T; 3],
) -> [Lanes<T, L>; 3] {
    let half = T::of(0.5);
    [
        lanes::<T, L>(|l| (j[0][l] + half * force[0]) / rho[l]),
        lanes::<T, L>(|l| (j[1][l] + half * force[1]) / rho[l]),
        lanes::<T, L>(|l| (j[2][l] + half * force[2]) / rho[l]),
    ]
}

/// Twin of `collide::collide_two_rate` (BGK / TRT with the Guo force); `FORCED` false is its
/// branch for a zero force, which leaves the source terms out. What the pairs of one weight share
/// is formed once a lane for each of the two weights, as the scalar form forms it per pair.
#[inline(always)]
fn collide_two_rate<T: Real, const L: usize, const FORCED: bool>(
    g: &mut Chunk<T, L>,
    wp: T,
    wm: T,
    rho0: T,
    force: [T; 3],
) {
    let (drho, j) = moments(g);
    let rho = lanes::<T, L>(|l| rho0 + drho[l]);
    let u = velocity(&j, &rho, force);
    let uu =
        lanes::<T, L>(|l| u[2][l].mul_add(u[2][l], u[1][l].mul_add(u[1][l], u[0][l] * u[0][l])));
    let uf =
        lanes::<T, L>(|l| u[2][l].mul_add(force[2], u[1][l].mul_add(force[1], u[0][l] * force[0])));
    let rates = TwoRateRates::new(wp, wm);
    let a = lanes::<T, L>(|l| rho[l].mul_add(T::of(-1.5) * uu[l], drho[l]));
    let suf = lanes::<T, L>(|l| T::of(-3.0) * uf[l]);

    let w0 = T::of(W[0]);
    for l in 0..L {
        let relaxed = (-wp).mul_add((-w0).mul_add(a[l], g[0][l]), g[0][l]);
        g[0][l] = if FORCED {
            (rates.fp * w0).mul_add(suf[l], relaxed)
        } else {
            relaxed
        };
    }

    // The two weights of the moving directions: 1/18 along the axes, 1/36 along the diagonals.
    const AXIS: usize = 1;
    const DIAGONAL: usize = 7;
    const { assert!(W[AXIS] != W[DIAGONAL] && C[DIAGONAL][0] != 0 && C[DIAGONAL][1] != 0) };
    // Called, not mapped over the two weights: `array::map` left its closure a function of its
    // own, compiled without the row's instruction set (its `mul_add` became calls of `fmaf`).
    let shared = [
        weight_terms::<T, L, FORCED>(&rates, T::of(W[AXIS]), &a, &rho, &suf),
        weight_terms::<T, L, FORCED>(&rates, T::of(W[DIAGONAL]), &a, &rho, &suf),
    ];

    each!(i in [1, 3, 5, 7, 9, 11, 13, 15, 17] {
        let o = OPPOSITE[i];
        let (base, quad, lin) = &shared[usize::from(W[i] == W[DIAGONAL])];
        let source = TwoRateSource::new(&rates, T::of(W[i]), dot_c_uniform(i, force));
        for l in 0..L {
            let cu = dot_c(i, &u, l);
            let s = g[i][l] + g[o][l];
            let d = g[i][l] - g[o][l];
            let (even, odd) = if FORCED {
                (quad[l].mul_add(cu, source.even), lin[l].mul_add(cu, source.odd))
            } else {
                (quad[l] * cu, lin[l] * cu)
            };
            let even = (-rates.hp).mul_add(s, cu.mul_add(even, base[l]));
            let odd = (-rates.hm).mul_add(d, odd);
            g[i][l] = g[i][l] + even + odd;
            g[o][l] = g[o][l] + even - odd;
        }
    });
}

/// `collide::TwoRateWeight` of every lane, for the pairs of weight `w`: (base, quad, lin).
#[inline(always)]
fn weight_terms<T: Real, const L: usize, const FORCED: bool>(
    rates: &TwoRateRates<T>,
    w: T,
    a: &Lanes<T, L>,
    rho: &Lanes<T, L>,
    suf: &Lanes<T, L>,
) -> (Lanes<T, L>, Lanes<T, L>, Lanes<T, L>) {
    let mut base = [T::zero(); L];
    let mut quad = [T::zero(); L];
    let mut lin = [T::zero(); L];
    for l in 0..L {
        let c = TwoRateWeight::new(rates, w, a[l], rho[l], suf[l], FORCED);
        base[l] = c.base;
        quad[l] = c.quad;
        lin[l] = c.lin;
    }
    (base, quad, lin)
}

/// Twin of `collide::collide_ladd` (Ladd's operator with a Guo-type force).
#[inline(always)]
fn collide_ladd<T: Real, const L: usize>(
    g: &mut Chunk<T, L>,
    ls: T,
    lb: T,
    rho0: T,
    force: [T; 3],
) {
    let third = T::of(1.0 / 3.0);
    let (drho, j) = moments(g);
    // Second moment of the deviations: Pi - rho_0 c_s^2 I. Order xx, yy, zz, xy, xz, yz.
    let mut p = [[T::zero(); L]; 6];
    each!(i in [1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14, 15, 16, 17, 18] {
        let cc = CC[i];
        each!(k in [0, 1, 2, 3, 4, 5] {
            if cc[k] != 0 {
                // The diagonal terms add v itself (c_a^2 = 1), the off-diagonal ones c_a c_b v.
                let s = T::of(cc[k] as f64);
                for l in 0..L {
                    p[k][l] = if k < 3 { p[k][l] + g[i][l] } else { p[k][l] + s * g[i][l] };
                }
            }
        });
    });
    let rho = lanes::<T, L>(|l| rho0 + drho[l]);
    let u = velocity(&j, &rho, force);
    let uu = [
        lanes::<T, L>(|l| u[0][l] * u[0][l]),
        lanes::<T, L>(|l| u[1][l] * u[1][l]),
        lanes::<T, L>(|l| u[2][l] * u[2][l]),
        lanes::<T, L>(|l| u[0][l] * u[1][l]),
        lanes::<T, L>(|l| u[0][l] * u[2][l]),
        lanes::<T, L>(|l| u[1][l] * u[2][l]),
    ];
    let two = T::of(2.0);
    let uf = [
        lanes::<T, L>(|l| two * u[0][l] * force[0]),
        lanes::<T, L>(|l| two * u[1][l] * force[1]),
        lanes::<T, L>(|l| two * u[2][l] * force[2]),
        lanes::<T, L>(|l| u[1][l].mul_add(force[0], u[0][l] * force[1])),
        lanes::<T, L>(|l| u[2][l].mul_add(force[0], u[0][l] * force[2])),
        lanes::<T, L>(|l| u[2][l].mul_add(force[1], u[1][l] * force[2])),
    ];
    // Non-equilibrium stress, split into trace and traceless parts.
    let mut neq = [[T::zero(); L]; 6];
    each!(k in [0, 1, 2, 3, 4, 5] {
        for l in 0..L {
            let iso = if k < 3 { drho[l] * third } else { T::zero() };
            neq[k][l] = (-rho[l]).mul_add(uu[k][l], p[k][l] - iso);
        }
    });
    let tr = lanes::<T, L>(|l| neq[0][l] + neq[1][l] + neq[2][l]);
    let tr_f = lanes::<T, L>(|l| uf[0][l] + uf[1][l] + uf[2][l]);
    let relaxed = LaddRates::new(ls, lb);
    // Post-collision second moment minus rho c_s^2 I.
    let mut post = [[T::zero(); L]; 6];
    each!(k in [0, 1, 2, 3, 4, 5] {
        for l in 0..L {
            let (iso_n, iso_f) = if k < 3 {
                (tr[l] * third, tr_f[l] * third)
            } else {
                (T::zero(), T::zero())
            };
            post[k][l] = relaxed.post(rho[l] * uu[k][l], neq[k][l], uf[k][l], iso_n, iso_f);
        }
    });
    let post_tr = lanes::<T, L>(|l| post[0][l] + post[1][l] + post[2][l]);
    let js = [
        lanes::<T, L>(|l| j[0][l] + force[0]),
        lanes::<T, L>(|l| j[1][l] + force[1]),
        lanes::<T, L>(|l| j[2][l] + force[2]),
    ];
    // The rebuild a pair of opposite directions at a time, as `collide::collide_ladd` does it.
    let even0 = lanes::<T, L>(|l| T::of(-1.5).mul_add(post_tr[l], drho[l]));
    let w0 = T::of(W[0]);
    for l in 0..L {
        g[0][l] = w0 * even0[l];
    }
    each!(i in [1, 3, 5, 7, 9, 11, 13, 15, 17] {
        let o = OPPOSITE[i];
        let w = T::of(W[i]);
        for l in 0..L {
            // Written out: `array::map` was left a call per lane and direction at opt-level 2.
            let p = [post[0][l], post[1][l], post[2][l], post[3][l], post[4][l], post[5][l]];
            let even = T::of(4.5).mul_add(super::collide::cc_dot(i, p), even0[l]);
            let odd = T::of(3.0) * dot_c(i, &js, l);
            g[i][l] = w * (even + odd);
            g[o][l] = w * (even - odd);
        }
    });
}

/// Twin of `collide::collide_mrt` (MRT with the d'Humieres et al. 2002 basis and the Guo force).
/// The equilibrium and source moments come from the scalar `mrt_equilibrium_moments`, lane by
/// lane, so that both paths share one definition of them.
#[inline(always)]
fn collide_mrt<T: Real, const L: usize>(
    g: &mut Chunk<T, L>,
    s: &[T; MOMENTS],
    rho0: T,
    force: [T; 3],
) {
    let half = T::of(0.5);
    let two = T::of(2.0);
    let (drho, j) = moments(g);
    let rho = lanes::<T, L>(|l| rho0 + drho[l]);
    let v = [
        lanes::<T, L>(|l| j[0][l] + half * force[0]),
        lanes::<T, L>(|l| j[1][l] + half * force[1]),
        lanes::<T, L>(|l| j[2][l] + half * force[2]),
    ];
    let u = [
        lanes::<T, L>(|l| v[0][l] / rho[l]),
        lanes::<T, L>(|l| v[1][l] / rho[l]),
        lanes::<T, L>(|l| v[2][l] / rho[l]),
    ];
    let mut m_eq = [[T::zero(); L]; MOMENTS];
    let mut m_src = [[T::zero(); L]; MOMENTS];
    for l in 0..L {
        let p_eq = [
            v[0][l] * u[0][l],
            v[1][l] * u[1][l],
            v[2][l] * u[2][l],
            v[0][l] * u[1][l],
            v[0][l] * u[2][l],
            v[1][l] * u[2][l],
        ];
        let p_src = [
            two * u[0][l] * force[0],
            two * u[1][l] * force[1],
            two * u[2][l] * force[2],
            u[1][l].mul_add(force[0], u[0][l] * force[1]),
            u[2][l].mul_add(force[0], u[0][l] * force[2]),
            u[2][l].mul_add(force[1], u[1][l] * force[2]),
        ];
        let e = mrt_equilibrium_moments(drho[l], [v[0][l], v[1][l], v[2][l]], p_eq);
        let f = mrt_equilibrium_moments(T::zero(), force, p_src);
        for k in 0..MOMENTS {
            m_eq[k][l] = e[k];
            m_src[k][l] = f[k];
        }
    }
    let mut sum = [[T::zero(); L]; Q];
    let mut diff = [[T::zero(); L]; Q];
    sum[0] = g[0];
    each!(i in [1, 3, 5, 7, 9, 11, 13, 15, 17] {
        let o = OPPOSITE[i];
        for l in 0..L {
            sum[i][l] = g[i][l] + g[o][l];
            diff[i][l] = g[i][l] - g[o][l];
        }
    });
    let mut a = [[T::zero(); L]; MOMENTS];
    each!(k {
        let inv_norm = T::of(1.0 / MRT_NORMS[k] as f64);
        match k {
            0 => {
                for l in 0..L {
                    a[k][l] = T::zero() * inv_norm;
                }
            }
            3 | 5 | 7 => {
                let f = force[(k - 3) / 2];
                for l in 0..L {
                    a[k][l] = f * inv_norm;
                }
            }
            _ => {
                let from = if MRT_ODD[k] { &diff } else { &sum };
                let mut m = [T::zero(); L];
                each!(i in [0, 1, 3, 5, 7, 9, 11, 13, 15, 17] {
                    if (i != 0 || !MRT_ODD[k]) && MRT_BASIS[k][i] != 0 {
                        let c = T::of(MRT_BASIS[k][i] as f64);
                        for l in 0..L {
                            m[l] = c.mul_add(from[i][l], m[l]);
                        }
                    }
                });
                let sk = s[k];
                let fk = T::one() - half * sk;
                for l in 0..L {
                    let dm = (-sk).mul_add(m[l] - m_eq[k][l], fk * m_src[k][l]);
                    a[k][l] = dm * inv_norm;
                }
            }
        }
    });
    let mut rest = g[0];
    each!(k {
        if !MRT_ODD[k] && MRT_BASIS[k][0] != 0 {
            let c = T::of(MRT_BASIS[k][0] as f64);
            for l in 0..L {
                rest[l] = c.mul_add(a[k][l], rest[l]);
            }
        }
    });
    g[0] = rest;
    each!(i in [1, 3, 5, 7, 9, 11, 13, 15, 17] {
        let o = OPPOSITE[i];
        let mut even = [T::zero(); L];
        let mut odd = [T::zero(); L];
        each!(k {
            if MRT_BASIS[k][i] != 0 {
                let c = T::of(MRT_BASIS[k][i] as f64);
                for l in 0..L {
                    if MRT_ODD[k] {
                        odd[l] = c.mul_add(a[k][l], odd[l]);
                    } else {
                        even[l] = c.mul_add(a[k][l], even[l]);
                    }
                }
            }
        });
        for l in 0..L {
            g[i][l] = g[i][l] + even[l] + odd[l];
            g[o][l] = g[o][l] + even[l] - odd[l];
        }
    });
}

/// A collision operator with its parameters fixed, applied to whole chunks. A trait with an
/// always-inlined method rather than a closure, so that the operator is compiled into each
/// instruction-set variant of the row loop (`stream_collide`) instead of being called from it.
pub(crate) trait ChunkCollision<T>: Sync {
    /// Collides the chunk whose first lane is cell `cell0` (lanes past the row's end hold zeros
    /// and are not stored).
    fn apply<const L: usize>(&self, g: &mut Chunk<T, L>, cell0: usize);
}

/// BGK / TRT: the rates omega_+ and omega_-, the rest density and the body force.
pub(crate) struct TwoRate<T> {
    pub(crate) omega_plus: T,
    pub(crate) omega_minus: T,
    pub(crate) rho0: T,
    pub(crate) force: [T; 3],
}

impl<T: Real> ChunkCollision<T> for TwoRate<T> {
    #[inline(always)]
    fn apply<const L: usize>(&self, g: &mut Chunk<T, L>, _cell0: usize) {
        let (wp, wm, rho0, force) = (self.omega_plus, self.omega_minus, self.rho0, self.force);
        if super::collide::is_forced(force) {
            collide_two_rate::<T, L, true>(g, wp, wm, rho0, force);
        } else {
            collide_two_rate::<T, L, false>(g, wp, wm, rho0, force);
        }
    }
}

/// Ladd's operator: the shear and bulk eigenvalues, the rest density and the body force.
pub(crate) struct Ladd<T> {
    pub(crate) lambda_shear: T,
    pub(crate) lambda_bulk: T,
    pub(crate) rho0: T,
    pub(crate) force: [T; 3],
}

impl<T: Real> ChunkCollision<T> for Ladd<T> {
    #[inline(always)]
    fn apply<const L: usize>(&self, g: &mut Chunk<T, L>, _cell0: usize) {
        collide_ladd(
            g,
            self.lambda_shear,
            self.lambda_bulk,
            self.rho0,
            self.force,
        );
    }
}

/// MRT: the rate of every moment, the rest density and the body force.
pub(crate) struct Mrt<T> {
    pub(crate) rates: [T; MOMENTS],
    pub(crate) rho0: T,
    pub(crate) force: [T; 3],
}

impl<T: Real> ChunkCollision<T> for Mrt<T> {
    #[inline(always)]
    fn apply<const L: usize>(&self, g: &mut Chunk<T, L>, _cell0: usize) {
        collide_mrt(g, &self.rates, self.rho0, self.force);
    }
}
