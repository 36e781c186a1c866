//! Single precision: the CPU backend in f32 stores populations as deviations from their rest
//! values (DESIGN.md, precision), so rounding is relative to the flow signal, not to rho_0 = 1.

mod common;

use ciliasim::fluid::cpu::{CpuFluid, Real};
use ciliasim::fluid::links::{Layout, build_static_walls};
use ciliasim::fluid::{Collision, FluidSetup, FluidSolver};
use common::{max_relative, poiseuille};

fn poiseuille_error<T: Real>(u_max: f64) -> f64 {
    let h = 16;
    let collision = Collision::Trt {
        tau: 0.8,
        magic: 3.0 / 16.0,
    };
    let nu = collision.viscosity();
    let f = 8.0 * nu * u_max / (h * h) as f64;
    let layout = Layout::new([1, h, 1], [true, false, true], [[[0.0; 3]; 2]; 3]);
    let walls = build_static_walls(&layout, &[]);
    let setup = FluidSetup {
        grid: layout.grid,
        solid: walls.solid.clone(),
        relaxation: collision.into(),
        rho0: 1.0,
        body_force: [f, 0.0, 0.0],
    };
    let mut fluid = CpuFluid::<T>::new(setup).expect("mask matches grid");
    fluid.set_links(&walls.links).expect("valid links");
    // The slowest mode decays as exp(-nu pi^2 t / H^2): 8000 steps damp it by exp(-31).
    for _ in 0..8_000 {
        fluid.step().expect("CPU step");
    }
    let fields = fluid.fields().expect("fields");
    let (mut num, mut exact) = (Vec::new(), Vec::new());
    for (c, u) in fields.velocity.iter().enumerate() {
        if !walls.solid[c] {
            num.push(u[0]);
            exact.push(poiseuille(layout.position(c)[1], 0.0, h as f64, f, nu));
        }
    }
    max_relative(&num, &exact)
}

/// Bound 1e-4 relative: f32 rounds each of the ~40 operations of a collision at 6e-8 relative to
/// |g| ~ u, and the errors of random sign accumulate over the viscous relaxation time
/// H^2 / nu ~ 2.6e3 steps as sqrt(2.6e3) * 40 * 6e-8 ~ 1.2e-4 at worst before the viscous damping
/// forgets them. Storing f = w rho_0 + g instead would round at 6e-8 of rho_0, i.e. 6e-3 of a
/// velocity of 1e-5, so this bound holds only because of the deviation storage.
#[test]
fn f32_poiseuille_error_is_relative_to_the_flow_not_to_the_rest_density() {
    for u_max in [1e-2, 1e-5] {
        let e64 = poiseuille_error::<f64>(u_max);
        let e32 = poiseuille_error::<f32>(u_max);
        println!(
            "Poiseuille H = 16, u_max = {u_max:e}: max relative error f64 {e64:.2e}, f32 {e32:.2e}"
        );
        assert!(
            e64 < 1e-10,
            "f64 should be exact to round-off at Lambda = 3/16: {e64:e}"
        );
        assert!(
            e32 < 1e-4,
            "f32 error {e32:e} at u_max = {u_max:e} beyond the deviation-storage bound 1e-4"
        );
    }
}
