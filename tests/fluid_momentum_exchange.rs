//! Momentum exchange (thesis eq. 32) against the force balance of a steady channel: once nothing
//! changes, the walls must take out exactly the momentum the body force puts in, so the total
//! wall force equals the total body force F N_fluid (the force on the walls points along F).
//!
//! The balance is exact in the scheme (every population that leaves the fluid across a link is
//! accounted for by that link), so the tolerance comes from the two things that are not exact:
//! link forces are stored in f32 (`LinkForce`, shared with WGSL; relative rounding 6e-8 per link,
//! 1e-6 leaves room for the sum) and the residual transient of the steady state (run to 1e-13).

mod common;

use ciliasim::fluid::{Collision, FluidSolver};
use common::*;

/// f32 storage of each link force (unit roundoff 6e-8) plus the summation over the links.
const F32_FORCES: f64 = 1e-6;

fn check_balance(ch: &mut Channel, f: f64, what: &str) {
    run_to_steady(ch, 200, 1e-13, 400_000);
    let wall = ch.total_wall_force();
    let body = f * ch.fluid_cells() as f64;
    let rel = (wall[0] - body).abs() / body;
    println!(
        "{what}: wall force {:.10e}, body force {body:.10e}, relative difference {rel:.2e}",
        wall[0]
    );
    assert!(
        rel < F32_FORCES,
        "{what}: wall force {} vs body force {body}: {rel:e}",
        wall[0]
    );
    let cross = wall[1].abs().max(wall[2].abs()) / body;
    // The two walls push in opposite y directions with the fluid pressure; their sum cancels.
    assert!(
        cross < F32_FORCES,
        "{what}: net wall force across the channel {cross:e} of the body force"
    );
}

#[test]
fn steady_half_way_channel_walls_take_the_whole_body_force() {
    let f = 2e-6;
    for c in [
        Collision::Bgk { tau: 0.8 },
        Collision::Ladd {
            lambda_shear: -1.2,
            lambda_bulk: -0.7,
        },
    ] {
        let mut ch = half_way_channel(2, 16, 2, c, [f, 0.0, 0.0], [0.0; 3]);
        check_balance(&mut ch, f, &format!("half-way, {c:?}"));
    }
}

#[test]
fn steady_bfl_channel_walls_take_the_whole_body_force_at_q_one_quarter_and_seven_tenths() {
    let f = 2e-6;
    for q in [0.25, 0.7] {
        let mut ch = bfl_channel(16, q, Collision::Bgk { tau: 0.8 }, [f, 0.0, 0.0]);
        check_balance(&mut ch, f, &format!("BFL q = {q}"));
    }
}

/// Couette flow: the moving top wall (speed U) feels the viscous shear stress rho nu U / H against
/// its motion and the wall at rest the same stress along it. The linear profile is exact, so the
/// momentum exchange must give this stress to the precision of the f32 link forces; this also checks
/// the moving-wall term's contribution to the force.
#[test]
fn couette_walls_feel_the_viscous_shear_stress_rho_nu_u_over_h() {
    let u = 1.0 / 128.0;
    let (nx, h, nz) = (2, 12, 2);
    for c in [
        Collision::Bgk { tau: 0.8 },
        Collision::Trt {
            tau: 1.1,
            magic: 0.25,
        },
    ] {
        let mut ch = half_way_channel(nx, h, nz, c, [0.0; 3], [u, 0.0, 0.0]);
        run_to_steady(&mut ch, 200, 1e-14, 400_000);
        let mut forces = Vec::new();
        ch.fluid.link_forces(&mut forces).expect("forces");
        let grid = ch.layout.grid;
        let (mut top, mut bottom) = (0.0, 0.0);
        for (link, f) in ch.walls.links.iter().zip(&forces) {
            if grid.coords(link.target as usize)[1] == 0 {
                bottom += f[0]
            } else {
                top += f[0]
            }
        }
        let stress = ch.nu * u / h as f64 * (nx * nz) as f64;
        println!(
            "Couette, {c:?}: force on the top wall {top:.8e}, bottom {bottom:.8e}, rho nu U A / H = {stress:.8e}"
        );
        assert!(
            (top + stress).abs() < F32_FORCES * stress,
            "{c:?}: top wall force {top:e} vs {:e}",
            -stress
        );
        assert!(
            (bottom - stress).abs() < F32_FORCES * stress,
            "{c:?}: bottom wall force {bottom:e} vs {stress:e}"
        );
    }
}
