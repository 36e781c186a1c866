//! Static equilibrium by damped dynamics: the network is integrated with velocity Verlet under
//! fixed external loads and a viscous drag until the residual force vanishes.
//!
//! This is the nonlinear (large-deflection) counterpart of the linear solve in `linear.rs`, for
//! setting up prestressed states and for static validation. It is not a physical damping model
//! and the stepper must not use it for dynamics.

use glam::DVec3;

use super::{SolidError, SpringNetwork};

/// Controls of [`relax_static`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RelaxOptions {
    /// Time step; below the Verlet limit of the network.
    pub dt: f64,
    /// Drag rate gamma in F = -gamma m v. Near 2 omega_1 (critical damping of the slowest mode)
    /// converges fastest.
    pub damping_rate: f64,
    /// Stop when the largest residual force on a free node is below this.
    pub force_tolerance: f64,
    pub max_steps: usize,
}

/// What [`relax_static`] reached.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RelaxReport {
    pub steps: usize,
    /// Largest residual force on a free node at the end.
    pub residual: f64,
}

/// Relaxes `network` under the fixed `loads` (one per node) to a static equilibrium.
/// The drag is applied as an exact velocity decay exp(-gamma dt) after each substep, so that it
/// cannot destabilise the integration.
pub fn relax_static(
    network: &mut SpringNetwork,
    loads: &[DVec3],
    options: RelaxOptions,
) -> Result<RelaxReport, SolidError> {
    network.check_len("load", loads.len())?;
    network.refresh_forces(Some(loads))?;
    let decay = (-options.damping_rate * options.dt).exp();
    let mut residual = f64::INFINITY;
    for step in 0..options.max_steps {
        network.substep(options.dt, loads)?;
        network.velocities.iter_mut().for_each(|v| *v *= decay);
        if step % 16 == 0 {
            residual = max_free_force(network);
            if residual < options.force_tolerance {
                return Ok(RelaxReport {
                    steps: step + 1,
                    residual,
                });
            }
        }
    }
    Err(SolidError::NotConverged {
        what: "static relaxation",
        iterations: options.max_steps,
        residual,
    })
}

fn max_free_force(network: &SpringNetwork) -> f64 {
    (0..network.node_count())
        .filter(|&i| !network.anchored[i])
        .map(|i| network.forces[i].length())
        .fold(0.0, f64::max)
}
