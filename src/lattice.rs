//! The D3Q19 velocity set: directions, weights, opposites and the speed of sound, and the
//! orthogonal moment basis of d'Humieres et al. (2002) that the MRT operator relaxes in.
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

/// The products c_a c_b of each direction's components, ordered xx, yy, zz, xy, xz, yz (the
/// order of a symmetric tensor's six components): a table, so that a kernel reads them as
/// constants instead of multiplying them per cell.
pub const CC: [[i32; 6]; Q] = component_products();

const fn component_products() -> [[i32; 6]; Q] {
    let mut cc = [[0; 6]; Q];
    let mut i = 0;
    while i < Q {
        let c = C[i];
        cc[i] = [
            c[0] * c[0],
            c[1] * c[1],
            c[2] * c[2],
            c[0] * c[1],
            c[0] * c[2],
            c[1] * c[2],
        ];
        i += 1;
    }
    cc
}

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

/// Number of moments of the MRT basis (one per direction: the basis is a change of variables).
pub const MOMENTS: usize = Q;

/// The D3Q19 moment basis of d'Humieres, Ginzburg, Krafczyk, Lallemand and Luo, Phil. Trans. R.
/// Soc. A 360 (2002) 437, D3Q19 section (their velocity order differs; the rows are their polynomials of
/// c_i evaluated on this module's `C`). `MRT_BASIS[k][i]` is moment k of direction i. Rows, with
/// c^2 = |c_i|^2:
///  0 rho = 1, 1 e = 19 c^2 - 30, 2 epsilon = (21 c^4 - 53 c^2 + 24) / 2,
///  3 j_x = c_x, 4 q_x = (5 c^2 - 9) c_x, 5 j_y, 6 q_y, 7 j_z, 8 q_z,
///  9 3p_xx = 3 c_x^2 - c^2, 10 3pi_xx = (3 c^2 - 5)(3 c_x^2 - c^2),
///  11 p_ww = c_y^2 - c_z^2, 12 pi_ww = (3 c^2 - 5)(c_y^2 - c_z^2),
///  13 p_xy = c_x c_y, 14 p_yz = c_y c_z, 15 p_xz = c_x c_z,
///  16 m_x = (c_y^2 - c_z^2) c_x, 17 m_y = (c_z^2 - c_x^2) c_y, 18 m_z = (c_x^2 - c_y^2) c_z.
/// The rows are mutually orthogonal, so the inverse is `MRT_BASIS^T` divided row-wise by
/// `MRT_NORMS` (checked in the tests below).
pub const MRT_BASIS: [[i32; Q]; MOMENTS] = mrt_basis();

/// `sum_i MRT_BASIS[k][i]^2`, the diagonal of M M^T (the paper's normalisation of each moment).
pub const MRT_NORMS: [i32; MOMENTS] = mrt_norms();

/// Moments of odd parity in c (j, q and m): `MRT_BASIS[k][OPPOSITE[i]] = -MRT_BASIS[k][i]`; the
/// others are even. The kernels pair each direction with its opposite on this split.
pub const MRT_ODD: [bool; MOMENTS] = [
    false, false, false, true, true, true, true, true, true, false, false, false, false, false,
    false, false, true, true, true,
];

const fn mrt_row(k: usize, c: [i32; 3]) -> i32 {
    let [x, y, z] = c;
    let c2 = x * x + y * y + z * z;
    match k {
        0 => 1,
        1 => 19 * c2 - 30,
        2 => (21 * c2 * c2 - 53 * c2 + 24) / 2,
        3 => x,
        4 => (5 * c2 - 9) * x,
        5 => y,
        6 => (5 * c2 - 9) * y,
        7 => z,
        8 => (5 * c2 - 9) * z,
        9 => 3 * x * x - c2,
        10 => (3 * c2 - 5) * (3 * x * x - c2),
        11 => y * y - z * z,
        12 => (3 * c2 - 5) * (y * y - z * z),
        13 => x * y,
        14 => y * z,
        15 => x * z,
        16 => (y * y - z * z) * x,
        17 => (z * z - x * x) * y,
        18 => (x * x - y * y) * z,
        _ => panic!("the D3Q19 basis has 19 moments"),
    }
}

const fn mrt_basis() -> [[i32; Q]; MOMENTS] {
    let mut m = [[0; Q]; MOMENTS];
    let mut k = 0;
    while k < MOMENTS {
        let mut i = 0;
        while i < Q {
            m[k][i] = mrt_row(k, C[i]);
            i += 1;
        }
        k += 1;
    }
    m
}

const fn mrt_norms() -> [i32; MOMENTS] {
    let m = mrt_basis();
    let mut d = [0; MOMENTS];
    let mut k = 0;
    while k < MOMENTS {
        let mut i = 0;
        while i < Q {
            d[k] += m[k][i] * m[k][i];
            i += 1;
        }
        k += 1;
    }
    d
}

/// Direction `i` as a floating-point vector.
#[inline]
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

    /// The rows of the MRT basis are orthogonal, have the paper's norms (d'Humieres et al. 2002,
    /// the diagonal of M M^T they list), and have the parity `MRT_ODD` states.
    #[test]
    fn mrt_basis_is_orthogonal_with_the_published_norms() {
        for k in 0..MOMENTS {
            for l in 0..k {
                let dot: i32 = (0..Q).map(|i| MRT_BASIS[k][i] * MRT_BASIS[l][i]).sum();
                assert_eq!(dot, 0, "rows {k} and {l}");
            }
            for i in 0..Q {
                let sign = if MRT_ODD[k] { -1 } else { 1 };
                assert_eq!(MRT_BASIS[k][OPPOSITE[i]], sign * MRT_BASIS[k][i], "row {k}");
            }
        }
        assert_eq!(
            MRT_NORMS,
            [
                19, 2394, 252, 10, 40, 10, 40, 10, 40, 36, 72, 12, 24, 4, 4, 4, 8, 8, 8
            ]
        );
    }

    /// M^T D^-1 is the inverse of M: M (M^T D^-1) = I exactly in rationals, checked in f64.
    #[test]
    fn mrt_basis_inverse_is_its_scaled_transpose() {
        for k in 0..MOMENTS {
            for l in 0..MOMENTS {
                let p: f64 = (0..Q)
                    .map(|i| MRT_BASIS[k][i] as f64 * MRT_BASIS[l][i] as f64 / MRT_NORMS[l] as f64)
                    .sum();
                assert!((p - kron(k, l)).abs() < 1e-15, "({k}, {l}) = {p}");
            }
        }
    }
}
