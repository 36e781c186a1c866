//! Plane Poiseuille flow driven by a body force between two walls, against the analytic parabola
//! u(y) = F/(2 nu) (y - y_low)(y_high - y).
//!
//! Half-way bounce-back reproduces the parabola exactly when the TRT combination
//! Lambda = (tau+ - 1/2)(tau- - 1/2) equals 3/16 (Ginzburg and d'Humieres 2003): for BGK that is
//! tau = 1/2 + sqrt(3)/4, for TRT any tau with the magic parameter 3/16. The interpolated walls of
//! Bouzidi, Firdaouss and Lallemand (2001) are second-order accurate for any q.
//!
//! The BFL channels (`common::bfl_channel`) place two Shape::HalfSpace planes off the lattice, each
//! at distance q from the nearest fluid row, inside a box walled in y whose face layers are never
//! reached by a fluid link; the box is periodic in x and z. Their width is m - 1 + 2q for m fluid
//! rows, so the resolutions are m = 8, 16, 32 at the same q rather than exact doublings of H.

mod common;

use ciliasim::fluid::Collision;
use ciliasim::fluid::collision::TRT_MAGIC_POISEUILLE;
use common::*;

/// Relative error of round-off level: the steady state is reached to 1e-13 per check interval and
/// the parabola is an exact discrete solution, so only f64 round-off and the residual transient remain.
const ROUND_OFF: f64 = 1e-10;

fn half_way_error(collision: Collision, h: usize) -> f64 {
    let nu = collision.viscosity();
    let u_max = 0.01;
    let f = 8.0 * nu * u_max / (h * h) as f64;
    let mut ch = half_way_channel(1, h, 1, collision, [f, 0.0, 0.0], [0.0; 3]);
    run_to_steady(&mut ch, 200, 1e-14, 200_000);
    let (y, u): (Vec<f64>, Vec<f64>) = ch.profile().into_iter().unzip();
    let exact: Vec<f64> = y
        .iter()
        .map(|&y| poiseuille(y, ch.y_low, ch.y_high, f, nu))
        .collect();
    max_relative(&u, &exact)
}

#[test]
fn half_way_bounce_back_poiseuille_is_exact_for_bgk_at_tau_half_plus_sqrt3_over_4() {
    let tau = 0.5 + 3f64.sqrt() / 4.0;
    let err = half_way_error(Collision::Bgk { tau }, 12);
    println!("BGK tau = {tau:.6}, H = 12: max relative error {err:.3e}");
    assert!(
        err < ROUND_OFF,
        "max relative error {err:e} should be round-off (< {ROUND_OFF:e})"
    );
}

#[test]
fn half_way_bounce_back_poiseuille_is_exact_for_trt_with_magic_three_sixteenths_at_any_tau() {
    for tau in [0.6, 1.0, 1.7] {
        let err = half_way_error(
            Collision::Trt {
                tau,
                magic: TRT_MAGIC_POISEUILLE,
            },
            12,
        );
        println!("TRT tau = {tau}, Lambda = 3/16, H = 12: max relative error {err:.3e}");
        assert!(
            err < ROUND_OFF,
            "tau = {tau}: max relative error {err:e} should be round-off (< {ROUND_OFF:e})"
        );
    }
}

/// L2 relative error of BFL Poiseuille with `m` fluid rows, both walls at distance q; the force is
/// scaled with the width so the peak velocity stays 0.01 (fixed Mach number) at fixed tau.
fn bfl_error(m: usize, q: f64, collision: Collision) -> (f64, f64) {
    let nu = collision.viscosity();
    let h = m as f64 - 1.0 + 2.0 * q;
    let f = 8.0 * nu * 0.01 / (h * h);
    let mut ch = bfl_channel(m, q, collision, [f, 0.0, 0.0]);
    run_to_steady(&mut ch, 200, 1e-13, 400_000);
    let (y, u): (Vec<f64>, Vec<f64>) = ch.profile().into_iter().unzip();
    let exact: Vec<f64> = y
        .iter()
        .map(|&y| poiseuille(y, ch.y_low, ch.y_high, f, nu))
        .collect();
    (h, l2_relative(&u, &exact))
}

fn bfl_order(q: f64) -> f64 {
    let collision = Collision::Bgk { tau: 0.8 };
    let (h, err): (Vec<f64>, Vec<f64>) = [8, 16, 32]
        .iter()
        .map(|&m| bfl_error(m, q, collision))
        .unzip();
    let order = convergence_order(&h, &err);
    for (h, e) in h.iter().zip(&err) {
        println!("BFL q = {q}, BGK tau = 0.8, H = {h:5.2}: L2 relative error {e:.4e}");
    }
    println!("BFL q = {q}: fitted order of convergence {order:.3}");
    order
}

/// BFL (2001) interpolation is second order in the grid spacing; 1.8 leaves room for the
/// higher-order terms at H = 8 without admitting a first-order scheme.
const BFL_MIN_ORDER: f64 = 1.8;

#[test]
fn bfl_poiseuille_converges_at_second_order_with_walls_at_q_one_quarter() {
    let order = bfl_order(0.25);
    assert!(
        order >= BFL_MIN_ORDER,
        "fitted order {order:.3} should be >= {BFL_MIN_ORDER} (BFL is second order)"
    );
}

#[test]
fn bfl_poiseuille_converges_at_second_order_with_walls_at_q_seven_tenths() {
    let order = bfl_order(0.7);
    assert!(
        order >= BFL_MIN_ORDER,
        "fitted order {order:.3} should be >= {BFL_MIN_ORDER} (BFL is second order)"
    );
}
