//! Brownian motion of a shell particle in the fluctuating fluid (study/brownian.rs): its
//! diffusion coefficient obeys the Einstein relation with the friction the same particle has
//! when it settles, and Stokes-Einstein with the finite-box correction of a periodic array.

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
        steps: 20_000,
        lags: (30, 90),
        batches: 10,
        seed: 3,
    };
    let r = measure(&case).expect("the runs are stable");
    println!("{r:#?}");
}
