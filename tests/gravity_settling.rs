//! A free shell particle settling under gravity in a fully periodic cube, a simple cubic array of
//! settling spheres, reaches the terminal velocity that the drag of the fixed array predicts, and
//! fluid plus particle keep zero total momentum in the periodic frame.
//!
//! The set-up is the R = 5 case of tests/coupling_drag.rs (L = 17, 642 vertices a sphere,
//! tau = 1, Ladd operator, f64), so that the drag error measured there carries over: the shell
//! (density 2, the default 1.4 cells thick) is free, the fluid has no body force of its own, and
//! g = 1e-4 along -y. Each node takes m (1 - rho_0 / rho_s) g, the particle
//! F_net = (rho_s - rho_0) V_s g; the fully periodic box gives -F_net back to the fluid, spread
//! over its N_fluid cells (the inside of the shell among them).
//!
//! The reference. Once settled nothing accelerates: the inside, moving with the shell, holds its
//! share N_in / N_fluid of the balancing force against the inner surface, so the fluid outside
//! pushes on the outer surface with F_out = F_net N_out / N_fluid, N_out the fluid cells outside
//! the shell's mid-surface. In the particle's frame this is the fixed array of coupling_drag.rs
//! driven by the same uniform force on the same cells, so F_out = (1 - c) 6 pi mu R K U, with U
//! the superficial velocity of the fluid relative to the particle (the flux of u - U_p through
//! the cells outside the mid-surface, over the box) and K = `sangani_acrivos_k(c)`. Hence
//! U_ref = F_out / ((1 - c) 6 pi mu R K).
//!
//! The transient. The slowest flow mode of the box decays like exp(-4 pi^2 nu t / L^2), an e-fold
//! in 44 steps (R^2 / nu = 150 steps), and the particle's own velocity relaxes in
//! m_eff / (6 pi mu R K) = 13 steps; measured, the velocity was within 0.5 % of its plateau by
//! step 200 and stayed there to step 3000. The average runs from step 400 (9 e-folds of the
//! slowest mode) to 2400, in which the particle travels 1.2 cells, so that its velocity's
//! variation with its position against the lattice (+-0.5 % measured) averages out.
//!
//! Tolerances. The fixed shell at exactly this resolution has K / K_ref - 1 = -4.75 % (measured,
//! tests/coupling_drag.rs: its hydrodynamic radius is about 0.19 cells short), so the settling
//! particle, if it has the same drag, settles at U / U_ref = 1 / (1 - 0.0475) = 1.050. Asserted
//! within 1 %: twice the +-0.5 % by which the velocity varies with the particle's position against
//! the lattice, which the window spans 1.2 times rather than a whole number of times (measured
//! 1.048). The force on the outer surface is asserted within 1 % of F_net N_out / N_fluid: the
//! sampled force varies by +-1.5 % with the position, 0.35 % over the 20 samples, with a margin
//! for the residual transient (measured -0.14 %). The total momentum may change by no more than
//! the f32 rounding of what fluid and particle exchange, summed over the steps: 2.5e-5 of the
//! particle's final momentum here. A balance spread over one fluid cell too many or too few
//! (F_net / N_fluid = 7e-6 a step) would exceed it at the first check, after 50 steps.

use ciliasim::lattice::{C, Q};
use ciliasim::scene::plan::BackendChoice;
use ciliasim::scene::{Plan, SceneSource};
use ciliasim::sim::{Simulation, open_backend};
use ciliasim::study::accuracy::sangani_acrivos_k;
use glam::DVec3;
use std::f64::consts::PI;

const L: usize = 17;
const R: f64 = 5.0;
const NU: f64 = 1.0 / 6.0;
const G: f64 = 1e-4;
const SETTLED: u64 = 400;
const STEPS: u64 = 2400;

fn simulation() -> Simulation {
    // Off the lattice's symmetry points, so the shell cuts cells generically.
    let scene = format!(
        r#"
[domain]
size = [{L}, {L}, {L}]
periodic = ["x", "y", "z"]
[fluid]
tau = 1.0
collision = "ladd"
[[particle]]
center = [8.8, 8.3, 8.6]
radius = {R}
subdivisions = 3
density = 2.0
[gravity]
g = [0.0, -{G}, 0.0]
[run]
steps = {STEPS}
backend = "cpu"
[output]
every = 0
"#
    );
    let plan = Plan::from_scene(&SceneSource::parse(&scene, "settling.toml").expect("parses"))
        .expect("the settling scene is valid");
    let fluid = open_backend(&plan, BackendChoice::Cpu).expect("CPU backend");
    Simulation::new(plan, fluid).expect("the particle builds")
}

/// Momentum of the fluid cells, the sum over cells of sum_i c_i g_i, in f64.
fn fluid_momentum(sim: &mut Simulation) -> DVec3 {
    let g = sim.fluid_mut().populations().expect("populations");
    let solid = sim.fluid().solid();
    let n = solid.len();
    let mut p = DVec3::ZERO;
    for i in 1..Q {
        let c = DVec3::new(C[i][0] as f64, C[i][1] as f64, C[i][2] as f64);
        let s: f64 = (0..n).filter(|&k| !solid[k]).map(|k| g[i * n + k]).sum();
        p += c * s;
    }
    p
}

fn body_momentum(sim: &Simulation) -> DVec3 {
    let net = &sim.solids().expect("a particle").particles()[0].network;
    net.velocities()
        .iter()
        .zip(net.masses())
        .map(|(v, m)| *v * *m)
        .sum()
}

/// The superficial velocity of the fluid relative to the particle along y (the flux of
/// u - U_p through the fluid cells outside the shell's mid-surface, over the box), and the
/// fluid cells outside that surface and in all.
fn relative_flux(sim: &mut Simulation) -> (f64, usize, usize) {
    let (center, velocity, mid) = {
        let solids = sim.solids().expect("a particle");
        let p = &solids.particles()[0];
        let s = solids.particle_states()[0];
        (s.center, s.velocity, p.radius - 0.5 * p.thickness)
    };
    let fields = sim.fields().expect("fields");
    let layout = sim.plan().layout.clone();
    let solid = sim.fluid().solid();
    let (mut flux, mut outside, mut fluid) = (0.0, 0, 0);
    for (cell, u) in fields.velocity.iter().enumerate() {
        if solid[cell] {
            continue;
        }
        fluid += 1;
        // The nearest periodic image of the centre.
        let d = (DVec3::from(layout.position(cell)) - center).to_array();
        let d = DVec3::from_array(d.map(|x| x - L as f64 * (x / L as f64).round()));
        if d.length() > mid {
            outside += 1;
            flux += u[1] - velocity.y;
        }
    }
    (flux / (L * L * L) as f64, outside, fluid)
}

#[test]
fn a_settling_shell_particle_reaches_the_terminal_velocity_of_a_periodic_array() {
    let mut sim = simulation();
    let weight = sim.solids().expect("a particle").excess_weight();
    let p0 = fluid_momentum(&mut sim) + body_momentum(&sim);
    let (mut bound, mut worst) = (0.0, 0.0_f64);
    let (mut u_sum, mut f_sum, mut expected_sum, mut samples) = (0.0, 0.0, 0.0, 0);
    let mut momentum_scale = 0.0_f64;
    for step in 1..=STEPS {
        sim.step()
            .expect("a settling particle in Stokes flow is stable");
        // The momentum fluid and particle exchange is rounded to f32 in the records it is read
        // back in (half an f32 ulp per component of every link force and node change, as in
        // tests/coupling_particles.rs); the weight and its balance are applied in f64 and cancel
        // to its rounding.
        let (forces, nodes) = sim.last_exchange().expect("coupled");
        bound += forces
            .iter()
            .map(|f| f.iter().map(|v| v.abs()).sum::<f64>())
            .chain(
                nodes
                    .iter()
                    .map(|e| e[..3].iter().map(|v| v.abs()).sum::<f64>()),
            )
            .sum::<f64>()
            * f32::EPSILON as f64
            / 2.0;
        if step % 50 == 0 {
            let transit = sim.coupling().expect("coupled").force_in_transit();
            let body = body_momentum(&sim);
            let p = fluid_momentum(&mut sim) + body + transit - p0;
            momentum_scale = momentum_scale.max(body.length());
            worst = worst.max(p.abs().max_element() / bound);
            assert!(
                p.abs().max_element() <= bound + 1e-12,
                "step {step}: the total momentum changed by {p:?}, bound {bound:e}"
            );
        }
        if step > SETTLED && step % 100 == 0 {
            let (u, outside, fluid) = relative_flux(&mut sim);
            let state = sim.solids().expect("a particle").particle_states()[0];
            u_sum += u;
            f_sum += state.hydrodynamic_force.y;
            expected_sum += -weight.y * outside as f64 / fluid as f64;
            samples += 1;
        }
    }
    let (u, f_out, expected) = (
        u_sum / samples as f64,
        f_sum / samples as f64,
        expected_sum / samples as f64,
    );
    let c = 4.0 / 3.0 * PI * R.powi(3) / (L * L * L) as f64;
    let u_ref = expected / ((1.0 - c) * 6.0 * PI * NU * R * sangani_acrivos_k(c));
    let ratio = u / u_ref;
    let expected_ratio = 1.0 / (1.0 - 0.0475);
    println!(
        "U = {u:.6e}, U_ref = {u_ref:.6e}, U / U_ref = {:.4}; F_out = {f_out:.6e}, expected {expected:.6e} \
         ({:+.3} %); worst momentum change / bound = {worst:.2e}, bound {bound:.2e}, particle momentum {momentum_scale:.3e}",
        ratio,
        100.0 * (f_out / expected - 1.0)
    );
    assert!(
        (ratio / expected_ratio - 1.0).abs() < 0.01,
        "U / U_ref = {ratio:.4}, the fixed shell's drag predicts {expected_ratio:.4}"
    );
    assert!(
        (f_out / expected - 1.0).abs() < 0.01,
        "the force on the outer surface {f_out:e} should balance F_net N_out / N_fluid = {expected:e}"
    );
}
