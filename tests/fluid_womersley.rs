//! Womersley flow between two plates: a body force F0 cos(omega t) drives a channel of width H.
//! The periodic state solves du/dt = F0 cos(omega t) + nu d2u/dy2 with u = 0 at y = 0 and y = H:
//!   u(y, t) = Re[ F0/(i omega) (1 - cosh(k (y - H/2)) / cosh(k H/2)) e^{i omega t} ],
//!   k = sqrt(i omega / nu) = sqrt(omega / (2 nu)) (1 + i),
//! (substitute: i omega U = F0 + nu U'' and U(0) = U(H) = 0). Womersley number alpha = (H/2) sqrt(omega / nu).
//!
//! Timing of the Guo force: the collision of step n (the state at time t = n, after streaming) uses
//! the force set before the step, and `fields()` reports the half-force velocity (j + F/2)/rho of
//! that same time, so the force F0 cos(omega n) is set before the n-th step and the velocity read
//! after it is compared with u(y, n).
//!
//! Half-way walls with TRT at the magic parameter 3/16 are exact for the steady parabola, so what
//! remains is the error of the unsteady terms, second order in diffusive scaling (alpha, tau and
//! the velocity amplitude fixed while H doubles, so omega scales as 1/H^2). The claim is that the
//! measured order over H = 8, 16, 32 is at least 1.8 and the finest error follows from it.

mod common;

use ciliasim::fluid::collision::TRT_MAGIC_POISEUILLE;
use ciliasim::fluid::{Collision, FluidSolver};
use common::*;
use std::f64::consts::PI;

const ALPHA: f64 = 3.0;
const AMPLITUDE: f64 = 0.01;

#[derive(Clone, Copy)]
struct Complex(f64, f64);

impl Complex {
    fn mul(self, o: Complex) -> Complex {
        Complex(self.0 * o.0 - self.1 * o.1, self.0 * o.1 + self.1 * o.0)
    }
    fn div(self, o: Complex) -> Complex {
        let d = o.0 * o.0 + o.1 * o.1;
        Complex(
            (self.0 * o.0 + self.1 * o.1) / d,
            (self.1 * o.0 - self.0 * o.1) / d,
        )
    }
    fn cosh(self) -> Complex {
        Complex(self.0.cosh() * self.1.cos(), self.0.sinh() * self.1.sin())
    }
    fn scale(self, s: f64) -> Complex {
        Complex(self.0 * s, self.1 * s)
    }
}

/// The Womersley profile u(y, t) between plates at 0 and h.
fn womersley(y: f64, t: f64, h: f64, f0: f64, omega: f64, nu: f64) -> f64 {
    let k = Complex(1.0, 1.0).scale((omega / (2.0 * nu)).sqrt());
    let ratio = k.scale(y - h / 2.0).cosh().div(k.scale(h / 2.0).cosh());
    let amp = Complex(1.0 - ratio.0, -ratio.1)
        .div(Complex(0.0, omega))
        .scale(f0);
    amp.mul(Complex((omega * t).cos(), (omega * t).sin())).0
}

/// Largest error over one period (after `warm_up` periods) relative to the largest velocity.
fn womersley_error(h: usize) -> f64 {
    let collision = Collision::Trt {
        tau: 0.8,
        magic: TRT_MAGIC_POISEUILLE,
    };
    let nu = collision.viscosity();
    let hf = h as f64;
    let omega = nu * (2.0 * ALPHA / hf).powi(2);
    let f0 = AMPLITUDE * omega;
    let period = (2.0 * PI / omega).round() as usize;
    let mut ch = half_way_channel(1, h, 1, collision, [f0, 0.0, 0.0], [0.0; 3]);
    // Start from the analytic state at t = 0 so that only its non-equilibrium part is a transient;
    // 8 periods damp the slowest mode, exp(-nu pi^2 t / H^2), by exp(-8 * 2 pi * pi^2 / (4 alpha^2)) = 1e-6.
    let layout = ch.layout.clone();
    ch.fluid.set_equilibrium(
        |_| 1.0,
        |c| {
            [
                womersley(layout.position(c)[1], 0.0, hf, f0, omega, nu),
                0.0,
                0.0,
            ]
        },
    );
    let warm_up = 8 * period;
    let (mut worst, mut peak) = (0.0f64, 0.0f64);
    for n in 1..=warm_up + period {
        ch.fluid
            .set_body_force([f0 * (omega * n as f64).cos(), 0.0, 0.0]);
        ch.fluid.step().expect("CPU step");
        if n > warm_up {
            for (y, u) in ch.profile() {
                let exact = womersley(y, n as f64, hf, f0, omega, nu);
                worst = worst.max((u - exact).abs());
                peak = peak.max(exact.abs());
            }
        }
    }
    worst / peak
}

#[test]
fn womersley_flow_converges_at_second_order_to_the_analytic_oscillating_profile() {
    let hs = [8.0, 16.0, 32.0];
    let errs: Vec<f64> = hs.iter().map(|&h| womersley_error(h as usize)).collect();
    for (h, e) in hs.iter().zip(&errs) {
        println!(
            "Womersley alpha = {ALPHA}, TRT tau = 0.8, Lambda = 3/16, H = {h}: max error {e:.4e} of the peak velocity"
        );
    }
    let order = convergence_order(&hs, &errs);
    println!("Womersley: fitted order {order:.3}");
    assert!(
        order >= 1.8,
        "fitted order {order:.3} should be >= 1.8 (the scheme is second order)"
    );
}
