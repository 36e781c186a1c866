//! Thermal fluctuations: the fluctuating lattice Boltzmann equation of Adhikari, Stratford, Cates
//! and Wagner (Europhys. Lett. 71 (2005) 473) in the form of Dunweg, Schiller and Ladd (Phys.
//! Rev. E 76 (2007) 036704), for the BGK, TRT and Ladd operators.
//!
//! Every non-conserved mode m_k of a cell relaxes as m_k* = gamma_k m_k^neq + m_k^eq + phi_k r_k,
//! with r_k of zero mean and unit variance, and the fluctuation-dissipation theorem of the lattice
//! gas sets phi_k = sqrt(mu b_k (1 - gamma_k^2)), mu = rho k_B T / c_s^2, b_k the mode's norm in
//! the weighted inner product sum_i w_i a_i b_i. The modes need not be written down: with the
//! weighted-orthonormal modes e_k, the unweighted vectors v_k,i = sqrt(w_i) e_k,i are orthonormal,
//! so a vector z of 19 independent unit draws projected onto any of their subspaces is a set of
//! independent unit draws for those modes. The noise added to the populations is then
//!
//!   xi_i = sqrt(mu w_i) sum_groups sqrt(1 - gamma_g^2) (P_g z)_i,
//!
//! over groups of modes sharing one relaxation factor gamma_g = 1 - omega_g:
//! - BGK and TRT: the even part of z without its density component, and the odd part without its
//!   three momentum components (BGK: both at omega = 1/tau);
//! - Ladd: the traceless stress (gamma = 1 + lambda_shear), the trace of the stress (gamma = 1 +
//!   lambda_bulk) and the kinetic (ghost) modes, which the operator relaxes fully (gamma = 0).
//!
//! The conserved moments (density, momentum) receive no noise: mass and momentum are conserved
//! cell by cell to round-off. The ghost modes are thermalised too (Adhikari et al.), so the
//! equipartition <rho u_a^2> = k_B T holds at every wavelength, not only for long waves.
//!
//! Draws come from a counter-based hash of (seed, step, cell, direction), so the CPU twin and the
//! WGSL kernel add the same noise to the same population, a run is repeatable, and a run resumed
//! from a checkpoint continues with the draws of an uninterrupted one. Each draw is uniform with
//! unit variance (the theorem fixes only the first two moments; a uniform draw needs no logarithm
//! and is bit-identical in f32 on both backends).
//!
//! MRT is refused: its moments are orthogonal in the unweighted inner product, so its relaxation
//! matrix is not symmetric in the weighted one, and independent noise per moment would not obey
//! the theorem.

use super::Relaxation;
use crate::fluid::cpu::Real;
use crate::lattice::{C, OPPOSITE, Q, W};

/// Thermal fluctuations of a run: the thermal energy k_B T in lattice units and the seed of the
/// draws.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Fluctuations {
    /// k_B T in lattice units (mass lu^2 / step^2): the velocity variance per cell of a fluid at
    /// rest is k_B T / rho per component.
    pub kt: f64,
    pub seed: u32,
}

/// The largest k_B T accepted, relative to the rest density: the thermal speed per cell
/// sqrt(k_B T / rho) is then at most 0.1, a Mach number of 0.17 by itself, where the lattice's
/// quadratic equilibrium still holds to a few per cent; beyond it the fluctuations are no longer
/// small.
pub const MAX_KT_OVER_RHO: f64 = 1e-2;

impl Fluctuations {
    /// Checks k_B T against `rho0` and the operator: the amplitudes of the operator's modes, or
    /// the reason it is refused.
    pub fn check(&self, rho0: f64, relaxation: &Relaxation) -> Result<NoiseModes, String> {
        if !(self.kt.is_finite() && self.kt > 0.0) {
            return Err(format!("kT = {} must be positive and finite", self.kt));
        }
        if self.kt > MAX_KT_OVER_RHO * rho0 {
            return Err(format!(
                "kT = {} is more than {MAX_KT_OVER_RHO} times the rest density {rho0}: the \
                 thermal speed sqrt(kT / rho) would exceed 0.1, beyond small fluctuations",
                self.kt
            ));
        }
        NoiseModes::of(relaxation)
    }
}

/// sqrt(1 - gamma^2) of each group of modes (see the module documentation).
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum NoiseModes {
    /// BGK / TRT: the even and the odd non-conserved modes.
    TwoRate { even: f64, odd: f64 },
    /// Ladd: the traceless stress and the trace of the stress; the ghosts get 1.
    Ladd { shear: f64, bulk: f64 },
}

impl NoiseModes {
    /// The amplitudes of an operator, or why it cannot be thermalised.
    pub fn of(relaxation: &Relaxation) -> Result<Self, String> {
        // gamma = 1 - omega: 1 - gamma^2 = omega (2 - omega).
        let amp = |omega: f64| (omega * (2.0 - omega)).max(0.0).sqrt();
        match *relaxation {
            Relaxation::TwoRate {
                omega_plus,
                omega_minus,
            } => Ok(NoiseModes::TwoRate {
                even: amp(omega_plus),
                odd: amp(omega_minus),
            }),
            // gamma = 1 + lambda: omega = -lambda.
            Relaxation::Ladd {
                lambda_shear,
                lambda_bulk,
            } => Ok(NoiseModes::Ladd {
                shear: amp(-lambda_shear),
                bulk: amp(-lambda_bulk),
            }),
            Relaxation::Mrt { .. } => Err(
                "thermal fluctuations are implemented for the bgk, trt and ladd operators, not \
                 mrt: its moments are not orthogonal in the weighted inner product the \
                 fluctuation-dissipation theorem needs"
                    .into(),
            ),
        }
    }
}

/// A 32-bit integer hash with full avalanche (xor-shift and multiply rounds).
#[inline(always)]
pub fn hash32(mut x: u32) -> u32 {
    x ^= x >> 16;
    x = x.wrapping_mul(0x7feb_352d);
    x ^= x >> 15;
    x = x.wrapping_mul(0x846c_a68b);
    x ^= x >> 16;
    x
}

/// The key of the draws of one step (counted from 0 at the start of the run).
pub fn step_key(seed: u32, step: u64) -> u32 {
    hash32(hash32(hash32(seed ^ 0x9e37_79b9) ^ (step >> 32) as u32) ^ step as u32)
}

/// Odd multiplier that spreads the direction index over the hash's input.
pub const DIRECTION_STRIDE: u32 = 0x632b_e5ab;

/// sqrt(12): the scale that gives a uniform draw on (-1/2, 1/2) unit variance.
pub const UNIFORM_SCALE: f64 = 3.464_101_615_137_754_6;

/// A draw of zero mean and unit variance from a raw one: (2k + 1) / 2^24 - 1/2 with k the top 23
/// bits, exact in f32, times sqrt(12).
#[inline(always)]
pub fn unit_draw<T: Real>(r: u32) -> T {
    // Every operation is exact in f32: 2k + 1 < 2^24, a power of two, and a difference of two
    // multiples of 2^-24 below 1.
    let odd = T::of_u24(((r >> 9) << 1) | 1);
    (odd * T::of(1.0 / 16_777_216.0) - T::of(0.5)) * T::of(UNIFORM_SCALE)
}

/// Adds the thermal noise of cell `cell` in the step of `key` to its post-collision deviations
/// `g`, with `rho` the cell's density.
#[inline(always)]
pub fn add_noise<T: Real>(
    g: &mut [T; Q],
    rho: T,
    kt: T,
    modes: &NoiseModes,
    key: u32,
    cell: usize,
) {
    let mut lanes: [[T; 1]; Q] = std::array::from_fn(|i| [g[i]]);
    add_noise_lanes(&mut lanes, &[rho], kt, modes, key, cell);
    for i in 0..Q {
        g[i] = lanes[i][0];
    }
}

/// [`add_noise`] for `L` consecutive cells from `cell0` at once, population-major (`g[i][l]`),
/// in loops over lanes that the compiler vectorises. Every lane performs exactly the operations
/// of the one-lane case, so the noise is the same to the bit whatever `L`.
#[inline(always)]
pub fn add_noise_lanes<T: Real, const L: usize>(
    g: &mut [[T; L]; Q],
    rho: &[T; L],
    kt: T,
    modes: &NoiseModes,
    key: u32,
    cell0: usize,
) {
    // Cell indices enter the hash modulo 2^32 (a lattice of more cells would not fit a GPU
    // buffer's 32-bit index either).
    // Plain loops rather than `array::from_fn`, whose closures were left uninlined and kept the
    // draws from vectorising (12 % of a thermal step in one call).
    let mut base = [0u32; L];
    for (l, b) in base.iter_mut().enumerate() {
        *b = hash32(key ^ hash32((cell0 + l) as u32));
    }
    let mut z = [[T::zero(); L]; Q];
    for (i, zi) in z.iter_mut().enumerate() {
        let offset = (i as u32 + 1).wrapping_mul(DIRECTION_STRIDE);
        for l in 0..L {
            zi[l] = unit_draw(hash32(base[l].wrapping_add(offset)));
        }
    }
    let mut sw = [T::zero(); Q];
    for (i, w) in sw.iter_mut().enumerate() {
        *w = T::of(W[i].sqrt());
    }
    let cf = |i: usize, a: usize| T::of(C[i][a] as f64);
    // Components of z along the conserved modes: density and momentum.
    let mut s0 = [T::zero(); L];
    let mut s1 = [[T::zero(); L]; 3];
    for i in 0..Q {
        for l in 0..L {
            s0[l] = s0[l] + sw[i] * z[i][l];
        }
        for (a, s) in s1.iter_mut().enumerate() {
            let w = sw[i] * cf(i, a);
            for l in 0..L {
                s[l] = s[l] + w * z[i][l];
            }
        }
    }
    let three = T::of(3.0);
    let mut amp = [T::zero(); L];
    for l in 0..L {
        amp[l] = (three * rho[l] * kt).sqrt();
    }
    // 3 c_i . s1, the momentum part of direction i before its factor sqrt(w_i).
    let momentum = |i: usize, l: usize| {
        three * (cf(i, 0) * s1[0][l] + cf(i, 1) * s1[1][l] + cf(i, 2) * s1[2][l])
    };
    match *modes {
        NoiseModes::TwoRate { even, odd } => {
            let (even, odd) = (T::of(even), T::of(odd));
            let half = T::of(0.5);
            let mut xi = [[T::zero(); L]; Q];
            for (i, x) in xi.iter_mut().enumerate() {
                let o = OPPOSITE[i];
                for l in 0..L {
                    let ze = half * (z[i][l] + z[o][l]);
                    let zo = half * (z[i][l] - z[o][l]);
                    // The density component is even, the momentum components odd.
                    let pe = ze - sw[i] * s0[l];
                    let po = zo - sw[i] * momentum(i, l);
                    x[l] = amp[l] * sw[i] * (even * pe + odd * po);
                }
            }
            for i in 0..Q {
                for l in 0..L {
                    g[i][l] = g[i][l] + xi[i][l];
                }
            }
        }
        NoiseModes::Ladd { shear, bulk } => {
            let (shear, bulk) = (T::of(shear), T::of(bulk));
            // Components along the stress modes H_ab = c_a c_b - delta_ab / 3, whose weighted
            // norms are c_s^4 (delta_ac delta_bd + delta_ad delta_bc): xx, yy, zz, xy, yz, xz.
            let pairs = [(0, 0), (1, 1), (2, 2), (0, 1), (1, 2), (0, 2)];
            let hab = |i: usize, (a, b): (usize, usize)| {
                let d = if a == b { T::of(1.0 / 3.0) } else { T::zero() };
                cf(i, a) * cf(i, b) - d
            };
            let mut s2 = [[T::zero(); L]; 6];
            for i in 0..Q {
                for (k, p) in pairs.iter().enumerate() {
                    let w = sw[i] * hab(i, *p);
                    for l in 0..L {
                        s2[k][l] = s2[k][l] + w * z[i][l];
                    }
                }
            }
            let mut trace = [T::zero(); L];
            for l in 0..L {
                trace[l] = s2[0][l] + s2[1][l] + s2[2][l];
            }
            let two = T::of(2.0);
            for i in 0..Q {
                // Projection onto the stress modes: sqrt(w_i) sum_ab H_ab,i S_ab / (2 c_s^4),
                // each off-diagonal pair counted twice; onto their trace c^2 - 1:
                // sqrt(w_i) (c_i^2 - 1) tr S / (6 c_s^4).
                let c2 = cf(i, 0) * cf(i, 0) + cf(i, 1) * cf(i, 1) + cf(i, 2) * cf(i, 2);
                let mut coef = [T::zero(); 6];
                for (k, c) in coef.iter_mut().enumerate() {
                    let p = pairs[k];
                    let m = if p.0 == p.1 { T::one() } else { two };
                    *c = m * hab(i, p);
                }
                for l in 0..L {
                    let mut h = T::zero();
                    for k in 0..6 {
                        h = h + coef[k] * s2[k][l];
                    }
                    let stress = sw[i] * T::of(4.5) * h;
                    let trace_part = sw[i] * (c2 - T::one()) * trace[l] * T::of(1.5);
                    let ghost = z[i][l] - sw[i] * (s0[l] + momentum(i, l)) - stress;
                    g[i][l] = g[i][l]
                        + amp[l]
                            * sw[i]
                            * (ghost + shear * (stress - trace_part) + bulk * trace_part);
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::fluid::cpu::collide::{collide, moments};

    /// Noise conserves density and momentum: its sums against 1 and c_i vanish to round-off.
    #[test]
    fn noise_carries_no_mass_and_no_momentum() {
        let ops = [
            NoiseModes::TwoRate {
                even: 0.9,
                odd: 0.6,
            },
            NoiseModes::Ladd {
                shear: 0.95,
                bulk: 0.7,
            },
        ];
        for modes in ops {
            for cell in 0..200 {
                let mut g = [0.0f64; Q];
                add_noise(&mut g, 1.0, 1e-4, &modes, step_key(7, 3), cell);
                let (drho, j) = moments(&g);
                // The noise per population is about sqrt(3e-4 / 18) = 4e-3; f64 round-off on a
                // sum of 19 such terms is below 1e-17.
                assert!(drho.abs() < 1e-16, "{modes:?}: mass {drho}");
                for ja in j {
                    assert!(ja.abs() < 1e-16, "{modes:?}: momentum {ja}");
                }
                assert!(g.iter().any(|v| v.abs() > 1e-4), "the noise is not empty");
            }
        }
    }

    /// A single cell collided and thermalised over and over, with nothing streaming in, settles
    /// to the variance the theorem prescribes for its non-conserved part: with its density and
    /// momentum fixed, Var g_i = mu w_i (1 - w_i (1 + 3 |c_i|^2)), mu = 3 rho kT, whatever the
    /// rates. The draws of successive steps are independent; at omega = 1 so are the states, so
    /// the sample variance of N states has a relative standard error sqrt(2 / N) for Gaussian
    /// values (less for the sums of uniform draws here). At the TRT rates the states are
    /// correlated with factor gamma per step, which inflates that error by at most
    /// sqrt((1 + gamma^2) / (1 - gamma^2)); the tolerance is 5 of those standard errors.
    #[test]
    fn an_isolated_cell_reaches_the_variance_of_the_fluctuation_dissipation_theorem() {
        let kt = 1e-4;
        let cases = [
            (
                Relaxation::TwoRate {
                    omega_plus: 1.0,
                    omega_minus: 1.0,
                },
                0.0,
            ),
            (
                Relaxation::TwoRate {
                    omega_plus: 1.0 / 0.8,
                    omega_minus: 1.0 / (0.5 + 0.1875 / 0.3),
                },
                0.25f64.max((1.0f64 - 1.0 / (0.5 + 0.1875 / 0.3)).abs()),
            ),
            (
                Relaxation::Ladd {
                    lambda_shear: -1.4,
                    lambda_bulk: -0.8,
                },
                0.4,
            ),
        ];
        let n = 200_000;
        for (relax, gamma) in cases {
            let modes = NoiseModes::of(&relax).expect("thermalisable");
            let mut g = [0.0f64; Q];
            let mut sum2 = [0.0f64; Q];
            for step in 0..(n + 100) {
                collide(&mut g, &relax, 1.0, [0.0; 3]);
                let (drho, _) = moments(&g);
                add_noise(&mut g, 1.0 + drho, kt, &modes, step_key(1, step), 0);
                if step >= 100 {
                    for i in 0..Q {
                        sum2[i] += g[i] * g[i];
                    }
                }
            }
            let tol = 5.0
                * (2.0 / n as f64).sqrt()
                * ((1.0 + gamma * gamma) / (1.0 - gamma * gamma)).sqrt();
            for i in 0..Q {
                let c2 = (C[i][0] * C[i][0] + C[i][1] * C[i][1] + C[i][2] * C[i][2]) as f64;
                let expected = 3.0 * kt * W[i] * (1.0 - W[i] * (1.0 + 3.0 * c2));
                let measured = sum2[i] / n as f64;
                assert!(
                    (measured / expected - 1.0).abs() < tol,
                    "{relax:?}, direction {i}: variance {measured:.4e}, expected {expected:.4e} \
                     (relative tolerance {tol:.3})"
                );
            }
        }
    }

    #[test]
    fn draws_are_centred_with_unit_variance() {
        let n = 1 << 20;
        let (mut s, mut s2) = (0.0f64, 0.0f64);
        for k in 0..n {
            let z: f64 = unit_draw(hash32(k));
            s += z;
            s2 += z * z;
        }
        let (mean, var) = (s / n as f64, s2 / n as f64);
        // Standard errors: 1 / sqrt(n) = 1e-3 for the mean, sqrt(0.8 / n) = 9e-4 for the
        // variance (a uniform draw's fourth moment is 9/5); 5 of them.
        assert!(mean.abs() < 5e-3, "mean {mean}");
        assert!((var - 1.0).abs() < 5e-3, "variance {var}");
        // Exact in f32: the same draw in both precisions.
        for k in 0..1000 {
            let r = hash32(k);
            let a: f32 = unit_draw(r);
            let b: f64 = unit_draw(r);
            assert!((a as f64 - b).abs() < 4e-7, "draw {k}: {a} against {b}");
        }
    }

    #[test]
    fn mrt_and_hostile_temperatures_are_refused() {
        let mrt = Relaxation::Mrt {
            s_nu: 1.0,
            rates: crate::fluid::collision::MrtRates::DHUMIERES_2002,
        };
        let bgk = Relaxation::TwoRate {
            omega_plus: 1.0,
            omega_minus: 1.0,
        };
        let f = |kt| Fluctuations { kt, seed: 0 };
        assert!(f(1e-4).check(1.0, &mrt).unwrap_err().contains("mrt"));
        for bad in [0.0, -1e-4, f64::NAN, f64::INFINITY, 0.02] {
            assert!(f(bad).check(1.0, &bgk).is_err(), "kT = {bad}");
        }
        assert!(f(1e-4).check(1.0, &bgk).is_ok());
    }
}
