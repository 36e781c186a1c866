//! Linear elastic analysis of a spring network about its current (unstressed) configuration:
//! the static response to small loads by conjugate gradients, and the lowest vibration modes by
//! inverse iteration.
//!
//! These are validation tools (cantilever deflection and vibration against beam theory, the
//! breathing mode of a shell); the time loop never calls them. Anchored nodes are fixed
//! displacements of zero throughout.

use glam::DVec3;

use super::{SolidError, SpringNetwork};

fn dot(a: &[DVec3], b: &[DVec3]) -> f64 {
    a.iter().zip(b).map(|(x, y)| x.dot(*y)).sum()
}

/// Solves K u = f for the displacement u under the load `load` (one per node) by conjugate
/// gradients, to a relative residual `tolerance`. K must be positive definite, that is the
/// network anchored against rigid motion.
pub fn solve_static(
    network: &SpringNetwork,
    load: &[DVec3],
    tolerance: f64,
    max_iterations: usize,
) -> Result<Vec<DVec3>, SolidError> {
    network.check_len("load", load.len())?;
    let n = network.node_count();
    let mut r: Vec<DVec3> = (0..n)
        .map(|i| {
            if network.is_anchored(i) {
                DVec3::ZERO
            } else {
                load[i]
            }
        })
        .collect();
    let mut u = vec![DVec3::ZERO; n];
    let mut p = r.clone();
    let mut kp = vec![DVec3::ZERO; n];
    let norm0 = dot(&r, &r).sqrt();
    if norm0 == 0.0 {
        return Ok(u);
    }
    let mut rr = dot(&r, &r);
    for _ in 0..max_iterations {
        network.apply_linear_stiffness(&p, &mut kp);
        let alpha = rr / dot(&p, &kp);
        for i in 0..n {
            u[i] += p[i] * alpha;
            r[i] -= kp[i] * alpha;
        }
        let rr_new = dot(&r, &r);
        if rr_new.sqrt() < tolerance * norm0 {
            return Ok(u);
        }
        let beta = rr_new / rr;
        rr = rr_new;
        for i in 0..n {
            p[i] = r[i] + p[i] * beta;
        }
    }
    Err(SolidError::NotConverged {
        what: "conjugate-gradient static solve",
        iterations: max_iterations,
        residual: rr.sqrt() / norm0,
    })
}

/// A vibration mode: angular frequency and mass-normalised shape.
#[derive(Clone, Debug)]
pub struct Mode {
    pub omega: f64,
    pub shape: Vec<DVec3>,
}

/// The lowest mode reachable from `start` by inverse iteration (K u_{n+1} = M u_n), kept
/// M-orthogonal to the modes in `deflate`. Degenerate partners of a deflated mode (the two
/// bending planes of a square beam) must be deflated too, or rounding lets them grow back.
pub fn lowest_mode(
    network: &SpringNetwork,
    start: &[DVec3],
    deflate: &[Mode],
    iterations: usize,
) -> Result<Mode, SolidError> {
    network.check_len("start vector", start.len())?;
    let m = network.masses();
    let n = network.node_count();
    let mdot = |a: &[DVec3], b: &[DVec3]| -> f64 {
        a.iter()
            .zip(b)
            .zip(m)
            .map(|((x, y), m)| m * x.dot(*y))
            .sum()
    };
    let mut u = start.to_vec();
    let project = |u: &mut Vec<DVec3>| {
        for mode in deflate {
            let c = mdot(u, &mode.shape);
            for (x, s) in u.iter_mut().zip(&mode.shape) {
                *x -= *s * c;
            }
        }
        let norm = mdot(u, u).sqrt();
        u.iter_mut().for_each(|x| *x /= norm);
    };
    project(&mut u);
    for _ in 0..iterations {
        let mu: Vec<DVec3> = (0..n).map(|i| u[i] * m[i]).collect();
        u = solve_static(network, &mu, 1e-11, 20 * n)?;
        project(&mut u);
    }
    let mut ku = vec![DVec3::ZERO; n];
    network.apply_linear_stiffness(&u, &mut ku);
    let omega = dot(&u, &ku).sqrt();
    Ok(Mode { omega, shape: u })
}
