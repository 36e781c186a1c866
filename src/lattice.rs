//! The D3Q19 velocity set: directions, weights, opposites and the speed of sound.
//!
//! This is the single source of the lattice constants. The WGSL kernels receive them from
//! here (the shader generator writes them out), so nothing in `shaders/` repeats them by hand.
//! Nothing in this module knows about grids, storage or collision operators.

/// Number of discrete velocities.
pub const Q: usize = 19;

/// Squared lattice speed of sound, c_s^2 = 1/3.
pub const CS2: f64 = 1.0 / 3.0;

/// Discrete velocities. Index 0 is the rest population; each moving direction is
/// followed by its opposite, so `OPPOSITE[i]` is `i + 1` for odd `i` and `i - 1` for even `i > 0`.
pub const C: [[i32; 3]; Q] = [
    [0, 0, 0],
    [1, 0, 0],
    [-1, 0, 0],
    [0, 1, 0],
    [0, -1, 0],
    [0, 0, 1],
    [0, 0, -1],
    [1, 1, 0],
    [-1, -1, 0],
    [1, -1, 0],
    [-1, 1, 0],
    [1, 0, 1],
    [-1, 0, -1],
    [1, 0, -1],
    [-1, 0, 1],
    [0, 1, 1],
    [0, -1, -1],
    [0, 1, -1],
    [0, -1, 1],
];

/// Rest weights: 1/3 for the rest population, 1/18 along the axes, 1/36 along the face diagonals.
pub const W: [f64; Q] = [
    1.0 / 3.0,
    1.0 / 18.0,
    1.0 / 18.0,
    1.0 / 18.0,
    1.0 / 18.0,
    1.0 / 18.0,
    1.0 / 18.0,
    1.0 / 36.0,
    1.0 / 36.0,
    1.0 / 36.0,
    1.0 / 36.0,
    1.0 / 36.0,
    1.0 / 36.0,
    1.0 / 36.0,
    1.0 / 36.0,
    1.0 / 36.0,
    1.0 / 36.0,
    1.0 / 36.0,
    1.0 / 36.0,
];

/// Index of the direction opposite to each direction.
pub const OPPOSITE: [usize; Q] = [
    0, 2, 1, 4, 3, 6, 5, 8, 7, 10, 9, 12, 11, 14, 13, 16, 15, 18, 17,
];

/// Direction `i` as a floating-point vector.
pub fn velocity(i: usize) -> [f64; 3] {
    let c = C[i];
    [c[0] as f64, c[1] as f64, c[2] as f64]
}

/// Length of direction `i` in lattice units (1 or sqrt 2).
pub fn speed(i: usize) -> f64 {
    let c = velocity(i);
    (c[0] * c[0] + c[1] * c[1] + c[2] * c[2]).sqrt()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn kron(a: usize, b: usize) -> f64 {
        if a == b { 1.0 } else { 0.0 }
    }

    #[test]
    fn weights_sum_to_one() {
        let s: f64 = W.iter().sum();
        assert!((s - 1.0).abs() < 1e-15, "sum of weights {s}");
    }

    #[test]
    fn odd_moments_vanish_and_opposites_are_opposite() {
        for i in 0..Q {
            let o = OPPOSITE[i];
            assert_eq!(OPPOSITE[o], i);
            assert_eq!(W[i], W[o]);
            for a in 0..3 {
                assert_eq!(C[i][a], -C[o][a]);
            }
        }
        for a in 0..3 {
            let m1: f64 = (0..Q).map(|i| W[i] * velocity(i)[a]).sum();
            assert!(m1.abs() < 1e-15);
            for b in 0..3 {
                for g in 0..3 {
                    let m3: f64 = (0..Q)
                        .map(|i| W[i] * velocity(i)[a] * velocity(i)[b] * velocity(i)[g])
                        .sum();
                    assert!(m3.abs() < 1e-15);
                }
            }
        }
    }

    /// Equation 7 of the thesis: sum_i w_i c_ia c_ib = c_s^2 delta_ab.
    #[test]
    fn second_moment_is_isotropic_with_cs2_one_third() {
        for a in 0..3 {
            for b in 0..3 {
                let m: f64 = (0..Q).map(|i| W[i] * velocity(i)[a] * velocity(i)[b]).sum();
                assert!((m - CS2 * kron(a, b)).abs() < 1e-15, "m[{a}{b}] = {m}");
            }
        }
    }

    /// Equation 8 of the thesis: the fourth moment is c_s^4 (d_ab d_gd + d_ag d_bd + d_ad d_bg).
    #[test]
    fn fourth_moment_is_isotropic() {
        for a in 0..3 {
            for b in 0..3 {
                for g in 0..3 {
                    for d in 0..3 {
                        let m: f64 = (0..Q)
                            .map(|i| {
                                let c = velocity(i);
                                W[i] * c[a] * c[b] * c[g] * c[d]
                            })
                            .sum();
                        let expect = CS2
                            * CS2
                            * (kron(a, b) * kron(g, d)
                                + kron(a, g) * kron(b, d)
                                + kron(a, d) * kron(b, g));
                        assert!(
                            (m - expect).abs() < 1e-15,
                            "m[{a}{b}{g}{d}] = {m}, want {expect}"
                        );
                    }
                }
            }
        }
    }

    #[test]
    fn directions_are_distinct_and_nearest_or_next_nearest() {
        for i in 0..Q {
            let n2: i32 = C[i].iter().map(|c| c * c).sum();
            assert!(n2 <= 2);
            for j in 0..i {
                assert_ne!(C[i], C[j]);
            }
        }
        assert_eq!(
            C.iter()
                .filter(|c| c.iter().map(|x| x * x).sum::<i32>() == 1)
                .count(),
            6
        );
        assert_eq!(
            C.iter()
                .filter(|c| c.iter().map(|x| x * x).sum::<i32>() == 2)
                .count(),
            12
        );
    }
}
