//! Brownian motion of a shell particle in the fluctuating fluid (study/brownian.rs): its
//! diffusion coefficient obeys the Einstein relation D zeta = k_B T with the friction zeta that
//! the same particle has when it settles through the same box (the fluctuation-dissipation
//! theorem for the particle relative to the fluid), and the ratio to Stokes-Einstein with the
//! finite-box correction of a simple cubic array (Sangani and Acrivos) is reported.
//!
//! Set-up: L = 12, R = 3 (solid fraction 0.065), shell density 2, tau = 1, Ladd, f64, kT = 1e-4.
//! The box's slowest shear mode decays in L^2 / (4 pi^2 nu) = 22 steps and the particle's
//! velocity in m / zeta = 6 steps, so the MSD is fitted from lag 66 (three box times: what the
//! slowest mode still owes the diffusion is e^-3 = 5 % of its share) to 132.
//!
//! Tolerance: 4 standard errors of D (batch means over 10 segments of 3000 steps, each some 20
//! times the longest lag, so nearly independent), plus the 5 % the fit window may miss of the
//! slowest mode's share. Measured in release: ratio 0.918 +- 0.059 over 20,000 steps with lags
//! 30-90 (before the window was moved past three box times); the longer study run of the README
//! (L = 16, R = 4, 150,000 steps) gives the ratio to a few per cent.

use ciliasim::study::brownian::{BrownianCase, measure};

#[test]
fn a_shell_particle_diffuses_as_the_einstein_relation_says() {
    let case = BrownianCase {
        box_size: 12,
        radius: 3.0,
        density: 2.0,
        kt: 1e-4,
        g: 1e-4,
        friction_steps: 1200,
        friction_settled: 400,
        warmup: 300,
        steps: 30_000,
        lags: (66, 132),
        batches: 10,
        seed: 3,
    };
    let r = measure(&case).expect("the runs are stable");
    println!("{r:#?}");
    let tol = 4.0 * r.einstein_ratio_err + 0.05;
    assert!(
        (r.einstein_ratio - 1.0).abs() < tol,
        "D zeta (1 + m_p / M_f) / kT = {:.3} +- {:.3}, expected 1 within {tol:.3}",
        r.einstein_ratio,
        r.einstein_ratio_err
    );
    // The statistics must be good enough for the check to mean something: a noise amplitude off
    // by a factor 1.5 in kT must fail it.
    assert!(
        tol < 0.5,
        "the standard error {} is too large",
        r.einstein_ratio_err
    );
}
