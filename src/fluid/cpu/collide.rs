//! CPU twin of the collision part of shaders/stream_collide.wgsl: one cell's 19 population
//! deviations in, the post-collision deviations out. Pure functions, no storage.
//!
//! Notation: g_i = f_i - w_i rho_0, drho = sum g_i, j = sum c_i g_i, rho = rho_0 + drho, and the
//! velocity is the Guo half-force one, u = (j + F/2) / rho.
//!
//! A product added to a sum is fused (`mul_add`, rounded once), which Rust never does on its own:
//! a fifth of the kernel's instructions (BGK f32, 89 -> 72 a cell update). The lanes of
//! `collide_lanes.rs` fuse the same operations, so both stay equal to the bit on every instruction
//! set (`stream_collide::Isa` says why the vector rows need FMA); the WGSL kernels do not fuse.

use super::Real;
pub use crate::fluid::collision::Relaxation;
use crate::lattice::{C, CC, MOMENTS, MRT_BASIS, MRT_NORMS, MRT_ODD, OPPOSITE, Q, W};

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

/// Whether a body force has a non-zero component, so that the two-rate operators add its source
/// terms (the per-cell and chunked kernels branch on the same test, so they stay bit for bit alike).
#[inline(always)]
pub(crate) fn is_forced<T: Real>(force: [T; 3]) -> bool {
    force.iter().any(|f| *f != T::zero())
}

/// c_i . v over the non-zero components of c_i alone, in axis order, each +1 or -1 adding or
/// subtracting its component, as the WGSL kernels write it. A product with a zero component
/// (`0 * v_a`) cannot be folded away by the compiler (it is -0 or NaN for some v_a), so writing
/// the full product cost three multiplications and two additions per direction for one addition
/// at most. The value is that of the full product whenever it is not zero (it may differ in the
/// sign of a zero, which no later sum keeps) and v is finite.
#[inline(always)]
pub(crate) fn dot_c<T: Real>(i: usize, v: [T; 3]) -> T {
    let c = C[i];
    signed_sum([(c[0], v[0]), (c[1], v[1]), (c[2], v[2])]).unwrap_or_else(T::zero)
}

/// The sum of the terms `(sign, v)` whose sign is not 0, in order, each adding v for a sign of 1
/// and subtracting it otherwise; the first term is v or -v itself, and no term gives `None`.
/// Written out, not looped: with `i` a constant after inlining, the signs are constants even in a
/// dev build (opt-level 1), which keeps a loop and multiplied the components per lane and cell
/// (a third of a small coupled scene's time in the tests).
#[inline(always)]
fn signed_sum<T: Real>(terms: [(i32, T); 3]) -> Option<T> {
    let add = |sum: Option<T>, (sign, v): (i32, T)| match (sign, sum) {
        (0, s) => s,
        (1, None) => Some(v),
        (_, None) => Some(-v),
        (1, Some(s)) => Some(s + v),
        (_, Some(s)) => Some(s - v),
    };
    add(add(add(None, terms[0]), terms[1]), terms[2])
}

/// c_i c_i : P for a symmetric P ordered xx, yy, zz, xy, xz, yz: the diagonal terms, then twice
/// the off-diagonal ones, each over the non-zero products of c_i's components alone and in the
/// order of the full sum, for the reason and with the values of [`dot_c`].
#[inline(always)]
pub(crate) fn cc_dot<T: Real>(i: usize, p: [T; 6]) -> T {
    let s = CC[i];
    let diagonal = signed_sum([(s[0], p[0]), (s[1], p[1]), (s[2], p[2])]);
    let off = signed_sum([(s[3], p[3]), (s[4], p[4]), (s[5], p[5])]);
    match (diagonal, off) {
        (Some(d), Some(o)) => T::of(2.0).mul_add(o, d),
        (Some(d), None) => d,
        (None, Some(o)) => T::of(2.0) * o,
        (None, None) => T::zero(),
    }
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
        Relaxation::Mrt { .. } => {
            let rates = relax.mrt_rates().expect("an MRT relaxation has MRT rates");
            collide_mrt(g, &rates.map(T::of), rho0, force)
        }
    }
}

/// BGK / TRT with the Guo force split into its even and odd parts, each scaled by (1 - omega/2).
///
/// For a pair of opposite directions i, o with weight w and c_i . u = cu, the equilibria's even
/// and odd parts are e+ = w (a + 4.5 rho cu^2) with a = drho - 1.5 rho u . u, and e- = 3 w rho cu;
/// the relaxation -omega+ (g+ - e+) is formed as omega+ e+ - (omega+ / 2)(g_i + g_o), and the same
/// for the odd part, so that what does not depend on the direction is formed once a cell for each
/// of the two weights (`TwoRateWeight`):
///   even = base + cu (quad cu + 9 (1 - omega+/2) w c_i . F) - (omega+ / 2)(g_i + g_o),
///   odd = lin cu + 3 (1 - omega-/2) w c_i . F - (omega- / 2)(g_i - g_o),
/// with base = omega+ w a + (1 - omega+/2) w (-3 u . F), quad = omega+ w 4.5 rho and
/// lin = omega- w 3 rho. The lanes of `collide_lanes.rs` do the same operations in the same order;
/// the WGSL kernel keeps the form -omega+ (g+ - e+), equal up to rounding
/// (tests/gpu_kernel_parity.rs), since on a GPU the step waits on memory, not on arithmetic.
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
    let uu = u[2].mul_add(u[2], u[1].mul_add(u[1], u[0] * u[0]));
    let uf = u[2].mul_add(force[2], u[1].mul_add(force[1], u[0] * force[0]));
    let rates = TwoRateRates::new(wp, wm);

    // Without a body force the source terms are zeros, and are left out: adding them would change
    // no value but the sign of a zero.
    let forced = is_forced(force);
    let a = rho.mul_add(T::of(-1.5) * uu, drho);
    let suf = T::of(-3.0) * uf;
    let w0 = T::of(W[0]);
    g[0] = (-wp).mul_add((-w0).mul_add(a, g[0]), g[0]);
    if forced {
        g[0] = (rates.fp * w0).mul_add(suf, g[0]);
    }

    let mut i = 1;
    while i < Q {
        let o = OPPOSITE[i];
        let c = TwoRateWeight::new(&rates, T::of(W[i]), a, rho, suf, forced);
        let source = TwoRateSource::new(&rates, T::of(W[i]), dot_c(i, force));
        let cu = dot_c(i, u);
        let s = g[i] + g[o];
        let d = g[i] - g[o];
        let (even, odd) = if forced {
            (
                c.quad.mul_add(cu, source.even),
                c.lin.mul_add(cu, source.odd),
            )
        } else {
            (c.quad * cu, c.lin * cu)
        };
        let even = (-rates.hp).mul_add(s, cu.mul_add(even, c.base));
        let odd = (-rates.hm).mul_add(d, odd);
        g[i] = g[i] + even + odd;
        g[o] = g[o] + even - odd;
        i += 2;
    }
}

/// The rates of a two-rate collision as its pairs use them: omega / 2 and 1 - omega / 2 of the
/// even (p) and odd (m) parts.
#[derive(Clone, Copy)]
pub(crate) struct TwoRateRates<T> {
    pub wp: T,
    pub wm: T,
    pub hp: T,
    pub hm: T,
    pub fp: T,
    pub fm: T,
}

impl<T: Real> TwoRateRates<T> {
    #[inline(always)]
    pub fn new(wp: T, wm: T) -> Self {
        let half = T::of(0.5);
        let (hp, hm) = (half * wp, half * wm);
        TwoRateRates {
            wp,
            wm,
            hp,
            hm,
            fp: T::one() - hp,
            fm: T::one() - hm,
        }
    }
}

/// What the pairs of one weight w share in a cell (see [`collide_two_rate`]).
#[derive(Clone, Copy)]
pub(crate) struct TwoRateWeight<T> {
    pub base: T,
    pub quad: T,
    pub lin: T,
}

impl<T: Real> TwoRateWeight<T> {
    /// From the cell's a = drho - 1.5 rho u . u, rho and -3 u . F (`suf`, used when `forced`).
    #[inline(always)]
    pub fn new(r: &TwoRateRates<T>, w: T, a: T, rho: T, suf: T, forced: bool) -> Self {
        let mut base = (r.wp * w) * a;
        if forced {
            base = (r.fp * w).mul_add(suf, base);
        }
        TwoRateWeight {
            base,
            quad: (r.wp * w) * (T::of(4.5) * rho),
            lin: (r.wm * w) * (T::of(3.0) * rho),
        }
    }
}

/// The force's constant terms of one pair: 9 (1 - omega+/2) w c_i . F, the factor of cu in the
/// even part, and 3 (1 - omega-/2) w c_i . F in the odd part.
#[derive(Clone, Copy)]
pub(crate) struct TwoRateSource<T> {
    pub even: T,
    pub odd: T,
}

impl<T: Real> TwoRateSource<T> {
    #[inline(always)]
    pub fn new(r: &TwoRateRates<T>, w: T, cf: T) -> Self {
        TwoRateSource {
            even: ((T::of(9.0) * r.fp) * w) * cf,
            odd: ((T::of(3.0) * r.fm) * w) * cf,
        }
    }
}

/// The factors of Ladd's relaxed second moment: 1 + lambda of the traceless (shear) and trace
/// (bulk) parts of the non-equilibrium stress, and 1 + lambda / 2 of the force's.
#[derive(Clone, Copy)]
pub(crate) struct LaddRates<T> {
    shear: T,
    bulk: T,
    shear_f: T,
    bulk_f: T,
}

impl<T: Real> LaddRates<T> {
    #[inline(always)]
    pub fn new(ls: T, lb: T) -> Self {
        let half = T::of(0.5);
        LaddRates {
            shear: T::one() + ls,
            bulk: T::one() + lb,
            shear_f: T::one() + half * ls,
            bulk_f: T::one() + half * lb,
        }
    }

    /// One component of the post-collision second moment less rho c_s^2 I, from rho u u,
    /// the non-equilibrium stress, the force's u F + F u and the two trace thirds (zero off
    /// the diagonal), each term added to the sum before it in one fused multiply-add.
    #[inline(always)]
    pub fn post(&self, rho_uu: T, neq: T, uf: T, iso_n: T, iso_f: T) -> T {
        let sum = self.shear.mul_add(neq - iso_n, rho_uu);
        let sum = self.bulk.mul_add(iso_n, sum);
        let sum = self.shear_f.mul_add(uf - iso_f, sum);
        self.bulk_f.mul_add(iso_f, sum)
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
        let cc = CC[i];
        let v = g[i];
        for k in 0..6 {
            if cc[k] != 0 {
                // The diagonal terms add v itself (c_a^2 = 1), the off-diagonal ones c_a c_b v.
                p[k] = if k < 3 {
                    p[k] + v
                } else {
                    p[k] + T::of(cc[k] as f64) * v
                };
            }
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
        u[1].mul_add(force[0], u[0] * force[1]),
        u[2].mul_add(force[0], u[0] * force[2]),
        u[2].mul_add(force[1], u[1] * force[2]),
    ];
    // Non-equilibrium stress, split into trace and traceless parts.
    let mut neq = [T::zero(); 6];
    for k in 0..6 {
        let iso = if k < 3 { drho * third } else { T::zero() };
        neq[k] = (-rho).mul_add(uu[k], p[k] - iso);
    }
    let tr = neq[0] + neq[1] + neq[2];
    let tr_f = uf[0] + uf[1] + uf[2];
    let relaxed = LaddRates::new(ls, lb);
    // Post-collision second moment minus rho c_s^2 I.
    let mut post = [T::zero(); 6];
    for k in 0..6 {
        let (iso_n, iso_f) = if k < 3 {
            (tr * third, tr_f * third)
        } else {
            (T::zero(), T::zero())
        };
        post[k] = relaxed.post(rho * uu[k], neq[k], uf[k], iso_n, iso_f);
    }
    let post_tr = post[0] + post[1] + post[2];
    let js = [j[0] + force[0], j[1] + force[1], j[2] + force[2]];
    // The rebuild w_i [drho + 3 c_i . j* + 4.5 c_i c_i : P - 1.5 tr P], a pair of opposite
    // directions at a time: c_i c_i : P is the pair's, c_i . j* changes sign, so the pair shares
    // its even part and the odd part is added to one and subtracted from the other.
    let even0 = T::of(-1.5).mul_add(post_tr, drho);
    g[0] = T::of(W[0]) * even0;
    let mut i = 1;
    while i < Q {
        let o = OPPOSITE[i];
        let w = T::of(W[i]);
        let even = T::of(4.5).mul_add(cc_dot(i, post), even0);
        let odd = T::of(3.0) * dot_c(i, js);
        g[i] = w * (even + odd);
        g[o] = w * (even - odd);
        i += 2;
    }
}

/// The moments of w_i [d + 3 c.v + 4.5 c c : P - 1.5 tr P] in `MRT_BASIS`, for a symmetric P
/// ordered xx, yy, zz, xy, xz, yz. The equilibrium is (drho, rho u, rho u u), the Guo source
/// (0, F, u F + F u). Obtained by projecting that polynomial with M in exact rationals:
/// e = -11 d + 19 tr P, epsilon = 3 d - 11/2 tr P, q = -2/3 v, pi = -1/2 p and m = 0, the
/// BGK-equivalent equilibrium of d'Humieres et al. (2002). The test
/// `mrt_equilibrium_moments_are_the_projection_of_the_equilibrium` checks it against M applied
/// to `equilibrium`.
#[inline(always)]
pub fn mrt_equilibrium_moments<T: Real>(d: T, v: [T; 3], p: [T; 6]) -> [T; MOMENTS] {
    let tr = p[0] + p[1] + p[2];
    let two_thirds = T::of(2.0 / 3.0);
    let half = T::of(0.5);
    let pxx = T::of(3.0).mul_add(p[0], -tr);
    let pww = p[1] - p[2];
    [
        d,
        T::of(19.0).mul_add(tr, T::of(-11.0) * d),
        T::of(-5.5).mul_add(tr, T::of(3.0) * d),
        v[0],
        -two_thirds * v[0],
        v[1],
        -two_thirds * v[1],
        v[2],
        -two_thirds * v[2],
        pxx,
        -half * pxx,
        pww,
        -half * pww,
        p[3],
        p[5],
        p[4],
        T::zero(),
        T::zero(),
        T::zero(),
    ]
}

/// MRT with the d'Humieres et al. (2002) basis and the Guo force in moment space:
/// m* = m - S (m - m_eq) + (I - S/2) M F_guo, g* = g + M^-1 (m* - m), M^-1 = M^T D^-1.
/// `s` is the rate of every moment (`MrtRates::per_moment`); the conserved moments take
/// m* - m = (0, F) whatever their rate, as in the other operators. Each direction is paired with
/// its opposite, so even moments are sums over g_i + g_o and odd ones over g_i - g_o: half the
/// products of a dense 19 x 19 transform, with integer coefficients the compiler folds.
#[inline(always)]
pub fn collide_mrt<T: Real>(g: &mut [T; Q], s: &[T; MOMENTS], rho0: T, force: [T; 3]) {
    let half = T::of(0.5);
    let (drho, j) = moments(g);
    let rho = rho0 + drho;
    let v = [
        j[0] + half * force[0],
        j[1] + half * force[1],
        j[2] + half * force[2],
    ];
    let u = [v[0] / rho, v[1] / rho, v[2] / rho];
    let p_eq = [
        v[0] * u[0],
        v[1] * u[1],
        v[2] * u[2],
        v[0] * u[1],
        v[0] * u[2],
        v[1] * u[2],
    ];
    let p_src = [
        T::of(2.0) * u[0] * force[0],
        T::of(2.0) * u[1] * force[1],
        T::of(2.0) * u[2] * force[2],
        u[1].mul_add(force[0], u[0] * force[1]),
        u[2].mul_add(force[0], u[0] * force[2]),
        u[2].mul_add(force[1], u[1] * force[2]),
    ];
    let m_eq = mrt_equilibrium_moments(drho, v, p_eq);
    let m_src = mrt_equilibrium_moments(T::zero(), force, p_src);
    // Sums and differences over each (i, OPPOSITE[i]) pair; slot 0 holds the rest population.
    let mut sum = [T::zero(); Q];
    let mut diff = [T::zero(); Q];
    sum[0] = g[0];
    let mut i = 1;
    while i < Q {
        sum[i] = g[i] + g[OPPOSITE[i]];
        diff[i] = g[i] - g[OPPOSITE[i]];
        i += 2;
    }
    // a_k = (m*_k - m_k) / D_k.
    let mut a = [T::zero(); MOMENTS];
    for k in 0..MOMENTS {
        let dm = match k {
            0 => T::zero(),
            3 => force[0],
            5 => force[1],
            7 => force[2],
            _ => {
                let (from, first) = if MRT_ODD[k] { (&diff, 1) } else { (&sum, 0) };
                let mut m = T::zero();
                let mut i = first;
                while i < Q {
                    if MRT_BASIS[k][i] != 0 {
                        m = T::of(MRT_BASIS[k][i] as f64).mul_add(from[i], m);
                    }
                    i += if i == 0 { 1 } else { 2 };
                }
                (-s[k]).mul_add(m - m_eq[k], (T::one() - half * s[k]) * m_src[k])
            }
        };
        a[k] = dm * T::of(1.0 / MRT_NORMS[k] as f64);
    }
    // Back to populations: even moments add alike to i and its opposite, odd ones with opposite signs.
    let mut rest = g[0];
    for k in 0..MOMENTS {
        if !MRT_ODD[k] && MRT_BASIS[k][0] != 0 {
            rest = T::of(MRT_BASIS[k][0] as f64).mul_add(a[k], rest);
        }
    }
    g[0] = rest;
    let mut i = 1;
    while i < Q {
        let o = OPPOSITE[i];
        let mut even = T::zero();
        let mut odd = T::zero();
        for k in 0..MOMENTS {
            if MRT_BASIS[k][i] != 0 {
                let c = T::of(MRT_BASIS[k][i] as f64);
                if MRT_ODD[k] {
                    odd = c.mul_add(a[k], odd);
                } else {
                    even = c.mul_add(a[k], even);
                }
            }
        }
        g[i] = g[i] + even + odd;
        g[o] = g[o] + even - odd;
        i += 2;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::fluid::collision::MrtRates;

    fn random_state(seed: u64) -> [f64; Q] {
        let mut rng = crate::fluid::cpu::TestRng(seed);
        std::array::from_fn(|i| W[i] * (0.02 * (rng.uniform() - 0.5)))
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
            Relaxation::Mrt {
                s_nu: 1.25,
                rates: MrtRates::DHUMIERES_2002,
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
                // Pi), and MRT's equilibrium moments are its projection, so every operator must
                // reproduce it to round-off.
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

    /// The closed-form equilibrium moments are M applied to the quadratic equilibrium, to round-off
    /// of the 19-term sums (values of order 1e-2, so 1e-16 is a few ulps).
    #[test]
    fn mrt_equilibrium_moments_are_the_projection_of_the_equilibrium() {
        let u = [0.03, -0.02, 0.015];
        let drho = 0.012;
        let rho = 1.0 + drho;
        let geq: Vec<f64> = (0..Q).map(|i| equilibrium(i, drho, rho, u)).collect();
        let v = u.map(|x| rho * x);
        let p = [
            rho * u[0] * u[0],
            rho * u[1] * u[1],
            rho * u[2] * u[2],
            rho * u[0] * u[1],
            rho * u[0] * u[2],
            rho * u[1] * u[2],
        ];
        let closed = mrt_equilibrium_moments(drho, v, p);
        for k in 0..MOMENTS {
            let projected: f64 = (0..Q).map(|i| MRT_BASIS[k][i] as f64 * geq[i]).sum();
            assert!(
                (projected - closed[k]).abs() < 1e-16 * MRT_NORMS[k] as f64,
                "moment {k}: M g_eq = {projected}, closed form {}",
                closed[k]
            );
        }
    }

    /// With every rate 1/tau, MRT is BGK: M^-1 S M = I / tau. Equality to 1e-17 (deviations are of
    /// order 1e-3, so this is a few ulps of f64) checks M, M^-1, the equilibrium moments and the
    /// forcing together.
    #[test]
    fn mrt_with_every_rate_one_over_tau_is_bgk() {
        for (seed, tau) in [(1, 0.8), (2, 0.51), (3, 1.7)] {
            for f in [[0.0; 3], [2e-5, -1e-5, 3e-6]] {
                let mut a = random_state(seed);
                let mut b = a;
                let w = 1.0 / tau;
                collide(
                    &mut a,
                    &Relaxation::Mrt {
                        s_nu: w,
                        rates: MrtRates::all(w),
                    },
                    1.0,
                    f,
                );
                collide(
                    &mut b,
                    &Relaxation::TwoRate {
                        omega_plus: w,
                        omega_minus: w,
                    },
                    1.0,
                    f,
                );
                for i in 0..Q {
                    assert!(
                        (a[i] - b[i]).abs() < 1e-17,
                        "tau {tau}, direction {i}: MRT {} vs BGK {}",
                        a[i],
                        b[i]
                    );
                }
            }
        }
    }

    /// The shear rate alone sets the viscosity: the non-equilibrium shear stress of a state relaxes
    /// by the factor 1 - s_nu per collision whatever the other rates are, as it does in BGK with
    /// tau = 1/s_nu (nu = c_s^2 (1/s_nu - 1/2)); and the other rates leave it untouched. Checked
    /// on p_xy = sum c_x c_y g: its non-equilibrium part after a force-free collision is
    /// (1 - s_nu) times the one before, to round-off.
    #[test]
    fn mrt_shear_stress_relaxes_at_the_shear_rate_alone() {
        let s_nu = 1.25;
        let pxy = |g: &[f64; Q]| -> f64 { (0..Q).map(|i| (C[i][0] * C[i][1]) as f64 * g[i]).sum() };
        let pxy_neq = |g: &[f64; Q]| {
            let (drho, j) = moments(g);
            let rho = 1.0 + drho;
            pxy(g) - j[0] * j[1] / rho
        };
        for rates in [
            MrtRates::DHUMIERES_2002,
            MrtRates::all(0.3),
            MrtRates::all(1.9),
        ] {
            for seed in 0..5 {
                let mut g = random_state(seed);
                let before = pxy_neq(&g);
                collide(&mut g, &Relaxation::Mrt { s_nu, rates }, 1.0, [0.0; 3]);
                let after = pxy_neq(&g);
                assert!(
                    (after - (1.0 - s_nu) * before).abs() < 1e-17,
                    "{rates:?}: p_xy neq {before:e} -> {after:e}, want x{}",
                    1.0 - s_nu
                );
            }
        }
    }
}
