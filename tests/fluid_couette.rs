//! Plane Couette flow: a wall moving tangentially at U over a wall at rest gives the linear profile
//! u(y) = U (y - y_low) / (y_high - y_low).
//!
//! A linear profile has no second derivative, so the LB bulk reproduces it exactly, and bounce-back
//! with Ladd's moving-wall term closes it exactly at a half-way wall for every operator and tau. The
//! BFL interpolation is exact for linear profiles too: its linear interpolation along the link
//! reconstructs a linear field without error.

mod common;

use ciliasim::fluid::Collision;
use ciliasim::fluid::collision::TRT_MAGIC_POISEUILLE;
use common::*;

/// The wall speed, exactly representable in f32: `Link` carries the wall velocity in f32 (shared
/// with WGSL), so a speed like 0.01 would reach even the f64 backend rounded by 2.2e-8 relative.
const U: f64 = 1.0 / 128.0;

/// Round-off level: an exact discrete steady solution reached to 1e-14 per check interval.
const ROUND_OFF: f64 = 1e-10;

fn couette_error(ch: &mut Channel) -> f64 {
    run_to_steady(ch, 200, 1e-14, 400_000);
    let (y, u): (Vec<f64>, Vec<f64>) = ch.profile().into_iter().unzip();
    let exact: Vec<f64> = y.iter().map(|&y| U * (y - ch.y_low) / ch.width()).collect();
    max_relative(&u, &exact)
}

#[test]
fn half_way_couette_profile_is_linear_to_round_off_for_every_operator() {
    for c in [
        Collision::Bgk { tau: 0.7 },
        Collision::Bgk { tau: 1.5 },
        Collision::Trt {
            tau: 0.9,
            magic: TRT_MAGIC_POISEUILLE,
        },
        Collision::Ladd {
            lambda_shear: -1.2,
            lambda_bulk: -1.2,
        },
    ] {
        let mut ch = half_way_channel(2, 12, 2, c, [0.0; 3], [U, 0.0, 0.0]);
        let err = couette_error(&mut ch);
        println!("half-way Couette, {c:?}: max relative error {err:.3e}");
        assert!(
            err < ROUND_OFF,
            "{c:?}: error {err:e} should be round-off (< {ROUND_OFF:e})"
        );
    }
}

/// With a bulk eigenvalue other than the shear one, the O(u^2) content that bounce-back reflects
/// unchanged (Ladd's moving-wall term is linear in u_b) gives the node next to the moving wall a
/// normal-stress error whose trace the bulk eigenvalue turns into a density jump. That is a
/// compressibility error of order Ma^2 = 3 U^2 relative, and must stay within it.
#[test]
fn ladd_bulk_eigenvalue_perturbs_couette_only_at_order_mach_squared() {
    let mach2 = 3.0 * U * U;
    for lambda_bulk in [-0.5, -0.9, -1.6] {
        let c = Collision::Ladd {
            lambda_shear: -1.2,
            lambda_bulk,
        };
        let mut ch = half_way_channel(2, 12, 2, c, [0.0; 3], [U, 0.0, 0.0]);
        let err = couette_error(&mut ch);
        println!("half-way Couette, {c:?}: max relative error {err:.3e} (Ma^2 = {mach2:.2e})");
        assert!(
            err < mach2,
            "{c:?}: error {err:e} should be below Ma^2 = {mach2:e}"
        );
    }
}

#[test]
fn bfl_couette_profile_is_linear_to_round_off_at_q_one_quarter_and_seven_tenths() {
    for q in [0.25, 0.7] {
        let mut ch = bfl_channel(12, q, Collision::Bgk { tau: 0.8 }, [0.0; 3]);
        move_obstacle(&mut ch, 1, [U, 0.0, 0.0]);
        let err = couette_error(&mut ch);
        println!("BFL Couette, q = {q}: max relative error {err:.3e}");
        assert!(
            err < ROUND_OFF,
            "q = {q}: error {err:e} should be round-off (< {ROUND_OFF:e})"
        );
    }
}
